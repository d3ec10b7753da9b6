//! Progress events: the pipeline reports them through a callback; the CLI draws them, tests
//! record them.

use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// DINO over all N frames, in mini-batches.
    Encode,
    /// Descriptors, similarity and the phase-1 partition.
    Partition,
    /// Aggregator + heads on the reference chunk 0.
    ReferenceChunk,
    /// Soft pose propagation and re-chunking of chunks 1..K−1.
    Refine,
    /// Every other chunk.
    Chunks,
    /// Alignment to chunk 0 and the merge.
    Merge,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Encode => "encode",
            Stage::Partition => "partition",
            Stage::ReferenceChunk => "reference_chunk",
            Stage::Refine => "refine",
            Stage::Chunks => "chunks",
            Stage::Merge => "merge",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Event {
    /// `total` units of work (frames for Encode, chunks for Chunks), if countable.
    Started {
        stage: Stage,
        total: u64,
    },
    /// `done` of the stage's units finished so far.
    Advanced {
        stage: Stage,
        done: u64,
    },
    Finished {
        stage: Stage,
        seconds: f64,
    },
    /// Something the user should read (e.g. the one-pass fallback).
    Note(String),
}
