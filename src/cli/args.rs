//! Command-line spellings of the library's option enums, shared by the subcommands. The library
//! takes plain values; these carry the help texts and map onto them.

use davggt::io::preprocess::PreprocessMode;
use davggt::partition::RngKind;
use davggt::pipeline::PartitionMode;

/// How an image is fitted to the model's input (the official `mode` argument).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Width becomes `size`; portraits keep their centred `size` rows.
    Crop,
    /// Longest side becomes `size`; padded with white to `size × size`.
    Pad,
}

impl From<ModeArg> for PreprocessMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Crop => PreprocessMode::Crop,
            ModeArg::Pad => PreprocessMode::Pad,
        }
    }
}

/// How frames are split into chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PartitionArg {
    /// DA-VGGT: balanced split + swap search, then pose-aware refinement of chunks 1..K−1.
    Da,
    /// The seeded balanced split alone.
    Random,
    /// Contiguous runs of frames.
    Sequential,
    /// Every K-th non-anchor frame.
    Strided,
    /// Balanced spherical k-means on the descriptors.
    Kmeans,
    /// One VGGT pass over all frames (the baseline that runs out of memory).
    None,
}

impl From<PartitionArg> for PartitionMode {
    fn from(p: PartitionArg) -> Self {
        match p {
            PartitionArg::Da => PartitionMode::Da,
            PartitionArg::Random => PartitionMode::Random,
            PartitionArg::Sequential => PartitionMode::Sequential,
            PartitionArg::Strided => PartitionMode::Strided,
            PartitionArg::Kmeans => PartitionMode::Kmeans,
            PartitionArg::None => PartitionMode::None,
        }
    }
}

/// Generator of the initial random split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RngArg {
    /// ChaCha8 (`seed_from_u64`).
    Chacha,
    /// NumPy's legacy `RandomState` (MT19937), as the authors' code.
    Numpy,
}

impl From<RngArg> for RngKind {
    fn from(r: RngArg) -> Self {
        match r {
            RngArg::Chacha => RngKind::ChaCha,
            RngArg::Numpy => RngKind::NumpyLegacy,
        }
    }
}
