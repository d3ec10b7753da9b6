//! `reconstruct`: token cache, chunk scheduling, alignment, merge.
//!
//! The whole DA-VGGT method over a [`ChunkModel`], the small interface a chunk run needs from the
//! model (`docs/pipeline.md` has the method step by step):
//! 1. encode every frame in mini-batches → [`TokenCache`] (f16 on the host, spilling to a
//!    temporary file past a budget) and one mean-pooled descriptor per frame;
//! 2. similarity → partition (phase 1) → the reference chunk 0 → soft pose propagation from its
//!    camera centres → refinement of chunks 1..K−1 (phase 3);
//! 3. every other chunk with the anchor at position 0 (chunk 0's results reused);
//! 4. alignment of each chunk to chunk 0 ([`AlignMode`]) and the merge, ordered by input frame,
//!    the anchors' outputs taken from chunk 0.
//!
//! The same stages also run apart, with files between them ([`stages`] over a [`work::WorkDir`]):
//! the plan, each chunk on its own (on many machines), the merge.
//!
//! The real model plugs in through [`VggtChunkModel`]; tests use `synthetic::SyntheticModel`, a
//! fake built from a known scene.

pub mod cache;
pub mod chunk_model;
pub mod frame_store;
pub mod merge;
pub mod options;
pub mod point_tracks;
pub mod progress;
pub mod run;
pub mod sources;
pub mod stages;
pub mod summary;
#[cfg(feature = "testing")]
pub mod synthetic;
pub mod vggt_chunk_model;
pub mod work;
pub mod workers;

pub use cache::{CacheStats, TokenCache, TokenDtype};
pub use chunk_model::{ChunkModel, ChunkTracks, EncodedFrames, run_chunk};
pub use frame_store::{FrameStore, FrameStoreStats};
pub use options::{AlignMode, PartitionMode, ReconstructOptions};
pub use progress::{Event, Stage};
pub use run::{
    ChunkLayout, Planned, RunRecord, StoredReconstruction, plan, reconstruct, reconstruct_on,
    reconstruct_stored, select_anchors,
};
pub use summary::Summary;
pub use vggt_chunk_model::{ChunkBackend, FrameSource, MemoryFrames, VggtChunkModel};
pub use workers::{ChunkDevices, ChunkWorker, DeviceReport, TokensOnly};
