//! `reconstruct`: token cache, chunk scheduling, alignment, merge.
//!
//! The whole DA-VGGT story (da-vggt-algorithm.md §1, §6–§11) over a [`ChunkModel`], the small
//! interface a chunk run needs from the model:
//! 1. encode every frame in mini-batches → [`TokenCache`] (f16 on the host, spilling to a
//!    temporary file past a budget) and one mean-pooled descriptor per frame;
//! 2. similarity → partition (phase 1) → the reference chunk 0 → soft pose propagation from its
//!    camera centres → refinement of chunks 1..K−1 (phase 3);
//! 3. every other chunk with the anchor at position 0 (chunk 0's results reused);
//! 4. alignment of each chunk to chunk 0 ([`AlignMode`]) and the merge, ordered by input frame,
//!    the anchors' outputs taken from chunk 0.
//!
//! The real model plugs in through [`vggt::VggtChunkModel`]; tests use
//! [`synthetic::SyntheticModel`], a fake built from a known scene.

pub mod cache;
pub mod merge;
pub mod model;
pub mod progress;
pub mod run;
pub mod sources;
pub mod summary;
#[cfg(feature = "testing")]
pub mod synthetic;
pub mod vggt;

pub use cache::{CacheStats, TokenCache, TokenDtype};
pub use merge::{AlignMode, ChunkAlignment, Reconstruction};
pub use model::{ChunkModel, ChunkPredictions, EncodedFrames};
pub use progress::{Bars, Event, Stage};
pub use run::{PartitionMode, ReconstructOptions, reconstruct};
pub use summary::Summary;
