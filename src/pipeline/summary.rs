//! The run's summary: what a user reads at the end and what `--json` prints.

use std::collections::BTreeMap;

use serde::Serialize;

use super::cache::CacheStats;
use super::frame_store::FrameStoreStats;
use super::options::{AlignMode, PartitionMode};
use super::workers::DeviceReport;
use crate::scene::{ChunkAlignment, ImageSize};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub frames: usize,
    /// The model input size of every frame.
    pub image_size: ImageSize,
    /// K, the number of chunks run.
    pub chunk_count: usize,
    /// The chunks after the first swap search (input indices, anchors first), before the
    /// pose-aware refinement.
    pub initial_chunks: Vec<Vec<usize>>,
    /// The chunks as run (input indices, anchors first).
    pub chunks: Vec<Vec<usize>>,
    /// τ of the refinement's pose weights, when it ran.
    pub tau: Option<f64>,
    /// Chunk sizes as run, anchors included.
    pub chunk_sizes: Vec<usize>,
    /// VGGT frame slots processed in total (Σ chunk sizes).
    pub frame_slots: usize,
    pub partition: PartitionMode,
    pub align: AlignMode,
    pub anchors: Vec<usize>,
    pub seed: u64,
    /// True when everything ran as one VGGT pass (`--partition none`, or too few frames).
    pub single_pass: bool,
    /// Why, in words, when the run did something other than asked (e.g. the one-pass fallback).
    pub notes: Vec<String>,
    /// J (total intra-chunk dissimilarity) of the final partition, when one was searched.
    pub objective: Option<f64>,
    pub seconds: BTreeMap<String, f64>,
    pub total_seconds: f64,
    /// Device high-water mark over the whole run (weights included), when the model counts it.
    pub peak_gpu_bytes: Option<u64>,
    /// The high-water mark of live tensors (weights included, idle pooled buffers not): the
    /// least a `--gpu-memory` budget must allow.
    pub peak_live_gpu_bytes: Option<u64>,
    /// The high-water mark of each stage.
    pub stage_peak_gpu_bytes: BTreeMap<String, u64>,
    /// The peak the sizes alone predicted before the run (weights and the largest stage, plus
    /// the host-side memory on the CPU backend), shown beside the measured one. Not in the
    /// JSON: a staged run, which never estimates, writes the same `summary.json`.
    #[serde(skip)]
    pub estimated_peak_bytes: Option<u64>,
    pub token_cache: CacheStats,
    /// Where the merged per-frame predictions were kept: memory, or the spill file past the
    /// host budget.
    pub frame_store: FrameStoreStats,
    pub alignment: Vec<ChunkAlignment>,
    /// What each device did in the chunk stage and its peak, when the chunks ran on several.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub devices: Vec<DeviceReport>,
}

impl Summary {
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a summary always serialises")
    }

    /// A few human lines: the headline, the notes, the figures.
    pub fn to_text(&self) -> String {
        let mut s = self.headline();
        for n in &self.notes {
            s += &format!("note: {n}\n");
        }
        s + &self.figures_text()
    }

    /// [`Summary::to_text`] without the notes, for a caller that showed them as they came.
    pub fn to_text_without_notes(&self) -> String {
        self.headline() + &self.figures_text()
    }

    fn headline(&self) -> String {
        format!(
            "{} frames ({}×{}), {} chunk(s) {:?}, partition {}, align {}\n",
            self.frames,
            self.image_size.width,
            self.image_size.height,
            self.chunk_count,
            self.chunk_sizes,
            self.partition.name(),
            match self.align {
                AlignMode::Sim3 => "sim3",
                AlignMode::Authors => "authors",
            }
        )
    }

    fn figures_text(&self) -> String {
        let mut s = String::new();
        for (k, v) in &self.seconds {
            s += &format!("  {k:<16} {v:>9.3} s\n");
        }
        s += &format!("  {:<16} {:>9.3} s\n", "total", self.total_seconds);
        if let Some(b) = self.peak_gpu_bytes {
            s += &format!("peak GPU memory: {:.1} MiB", b as f64 / (1 << 20) as f64);
            if let Some(l) = self.peak_live_gpu_bytes {
                s += &format!(" ({:.1} MiB in live tensors)", l as f64 / (1 << 20) as f64);
            }
            if let Some(e) = self.estimated_peak_bytes {
                s += &format!("; estimated {:.1} MiB", e as f64 / (1 << 20) as f64);
            }
            s += "\n";
        } else if let Some(e) = self.estimated_peak_bytes {
            s += &format!(
                "estimated peak memory: {:.1} MiB\n",
                e as f64 / (1 << 20) as f64
            );
        }
        for d in &self.devices {
            s += &format!("  {}: chunks {:?}", d.name, d.chunks);
            if let Some(b) = d.peak_gpu_bytes {
                s += &format!(", peak {:.1} MiB", b as f64 / (1 << 20) as f64);
            }
            s += "\n";
        }
        if self.token_cache.frames_spilled > 0 {
            s += &format!(
                "token cache: {} frame(s) spilled to disk ({:.1} MiB)\n",
                self.token_cache.frames_spilled,
                self.token_cache.bytes_spilled as f64 / (1 << 20) as f64
            );
        }
        if self.frame_store.frames_spilled > 0 {
            s += &format!(
                "merged frames: {} spilled to disk ({:.1} MiB), read back one at a time\n",
                self.frame_store.frames_spilled,
                self.frame_store.bytes_spilled as f64 / (1 << 20) as f64
            );
        }
        s
    }
}
