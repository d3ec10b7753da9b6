//! What a reconstruction run can be asked to do, with every default in one place.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

use super::cache::TokenDtype;
use super::frame_store;
use crate::geometry::align::Sim3FitOptions;
use crate::model::Config;
use crate::model::memory::{self, MemoryEstimate, PassSizes, WeightStorage};
use crate::model::vggt::VggtOptions;
use crate::partition::{self, KRule, PartitionConfig, RngKind};
use crate::scene::ImageSize;

/// How chunks are brought into chunk 0's world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AlignMode {
    /// Robust confidence-weighted Sim(3) on the anchors' unprojected depth, applied to cameras,
    /// depths and points alike.
    Sim3,
    /// The released code: T_k = A_r·A_k⁻¹ left-multiplied on camera-from-world matrices, depth
    /// × the lower-median anchor-depth ratio, translations not rescaled.
    Authors,
}

/// How frames are split into chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PartitionMode {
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

impl PartitionMode {
    pub fn name(self) -> &'static str {
        match self {
            PartitionMode::Da => "da",
            PartitionMode::Random => "random",
            PartitionMode::Sequential => "sequential",
            PartitionMode::Strided => "strided",
            PartitionMode::Kmeans => "kmeans",
            PartitionMode::None => "none",
        }
    }
}

/// Serialised as a staged run records it: every field, so a later stage can tell a plan made
/// under other settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReconstructOptions {
    pub partition: PartitionMode,
    /// c; K = max(1, ⌊N/c⌋) under the authors' rule.
    pub chunk_size: usize,
    pub k_rule: KRule,
    pub seed: u64,
    pub rng: RngKind,
    /// Outer passes of both swap searches.
    pub iters: usize,
    /// Softmax temperature of the soft pose propagation (pseudo camera centres).
    pub gamma: f64,
    /// Weight of the pose-proximity term in the re-chunking score U′ = δ − εW.
    pub epsilon: f64,
    /// Absolute τ of W = exp(−d/τ); `None` = the median pairwise pseudo-centre distance.
    pub tau: Option<f64>,
    /// Re-search every chunk, chunk 0 included, in the pose-aware refinement (chunk 0 is then
    /// run again when its frames changed) instead of freezing chunk 0 and its results.
    pub rechunk_all: bool,
    /// The primary anchor (position 0 of every chunk).
    pub anchor: usize,
    /// Anchors in total: the primary plus farthest-point picks on 1 − s, pooled in the Sim(3).
    pub anchors: usize,
    pub align: AlignMode,
    pub fit: Sim3FitOptions,
    /// Frames per `encode` call.
    pub encode_batch: usize,
    /// Host bytes of tokens kept in memory before spilling to a temporary file.
    pub token_budget_bytes: u64,
    /// f16 halves host memory; f32 makes `partition none` equal a direct VGGT call.
    pub token_dtype: TokenDtype,
    /// Host bytes of merged per-frame predictions kept in memory before spilling to a file of
    /// `spill_dir`. Where a run keeps its frames changes no result, so a plan does not record it.
    #[serde(skip, default = "default_frame_budget")]
    pub frame_budget_bytes: u64,
    /// The folder of the frames' spill file; `None`: the system's temporary folder.
    #[serde(skip)]
    pub spill_dir: Option<PathBuf>,
    /// Whether the result keeps the N×N similarity (`chunking.similarity`: 4·N² bytes, 400 MB
    /// at 10,000 frames). When not, it is dropped once the partition is final, before the
    /// chunks run.
    #[serde(skip, default = "keep")]
    pub keep_similarity: bool,
}

fn keep() -> bool {
    true
}

/// The host memory a run may use by default (`--host-memory`), shared between the token cache
/// and the merged frames.
pub const DEFAULT_HOST_BUDGET_BYTES: u64 = 8 << 30;

fn default_frame_budget() -> u64 {
    DEFAULT_HOST_BUDGET_BYTES / 2
}

impl Default for ReconstructOptions {
    /// The partitioner's defaults (the authors'), a 16-frame encode batch, and the default host
    /// budget split evenly between the f16 token cache and the merged frames.
    fn default() -> Self {
        let p = PartitionConfig::default();
        ReconstructOptions {
            partition: PartitionMode::Da,
            chunk_size: p.chunk_size,
            k_rule: p.k_rule,
            seed: p.seed,
            rng: p.rng,
            iters: p.iters,
            gamma: p.gamma,
            epsilon: p.epsilon,
            tau: p.tau,
            rechunk_all: p.rechunk_all,
            anchor: p.anchor,
            anchors: 1,
            align: AlignMode::Sim3,
            fit: Sim3FitOptions::default(),
            encode_batch: 16,
            token_budget_bytes: DEFAULT_HOST_BUDGET_BYTES / 2,
            token_dtype: TokenDtype::F16,
            frame_budget_bytes: default_frame_budget(),
            spill_dir: None,
            keep_similarity: true,
        }
    }
}

impl ReconstructOptions {
    /// Frames in the largest VGGT pass a run of `n` frames makes: every frame in one pass, or
    /// the biggest of K = ⌊N/c⌋ balanced chunks (up to ⌈N/K⌉ frames) plus the anchors.
    pub fn largest_pass(&self, n: usize) -> usize {
        let k = partition::split::num_chunks(n, self.chunk_size.max(1), self.k_rule);
        if self.partition == PartitionMode::None || k <= 1 {
            n
        } else {
            (n.div_ceil(k) + self.anchors).min(n)
        }
    }

    /// The peak memory of a run of `n` frames of `size` from the sizes alone: the weights under
    /// `storage`, the largest stage of the largest pass, and, when the model shares the host's
    /// memory (`on_host`), what the pipeline itself keeps through the run: the token cache (up
    /// to its budget; the rest spills to disk), the decoded frames and the predictions held for
    /// the export.
    pub fn memory_estimate(
        &self,
        cfg: &Config,
        n: usize,
        size: ImageSize,
        storage: WeightStorage,
        on_host: bool,
    ) -> MemoryEstimate {
        let model = VggtOptions::default();
        let sizes = PassSizes {
            chunk_frames: self.largest_pass(n),
            encode_frames: self.encode_batch.min(n.max(1)),
            dino_chunk: model.dino_chunk,
            dpt_chunk: model.dpt_chunk,
            height: size.height,
            width: size.width,
        };
        let mut e = memory::estimate(cfg, &sizes, storage);
        if on_host {
            let hw = size.pixels() as u64;
            let (tokens, predictions) = self.host_demand(cfg, n, size);
            // u8 RGB per frame, held by the frame source and again by the photos.
            let frames = n as u64 * 3 * hw * 2;
            e.host = tokens.min(self.token_budget_bytes)
                + predictions.min(self.frame_budget_bytes)
                + self.host_working_set(cfg, n, size)
                + frames;
        }
        e
    }

    fn token_frame_bytes(&self, cfg: &Config, size: ImageSize) -> u64 {
        let p = cfg.patch_size().max(1);
        let np = (size.height / p) * (size.width / p);
        (np * cfg.aggregator.embed_dim) as u64 * self.token_dtype.bytes() as u64
    }

    /// Bytes of every frame's tokens (in the cache's dtype) and of every merged frame.
    fn host_demand(&self, cfg: &Config, n: usize, size: ImageSize) -> (u64, u64) {
        let keep_points = self.align == AlignMode::Sim3;
        (
            n as u64 * self.token_frame_bytes(cfg, size),
            n as u64 * frame_store::frame_bytes(size.pixels(), keep_points),
        )
    }

    /// What the host holds for one chunk whatever the budget: the largest pass's tokens
    /// gathered as f32, its predictions as the model returns them, and the reference chunk's
    /// predictions, which every other chunk is aligned to.
    pub fn host_working_set(&self, cfg: &Config, n: usize, size: ImageSize) -> u64 {
        let pass = self.largest_pass(n) as u64;
        let f32_tokens = self.token_frame_bytes(cfg, size) / self.token_dtype.bytes() as u64 * 4;
        pass * f32_tokens + self.merge_working_set(n, size)
    }

    /// What the merge holds for one chunk whatever the budget: a chunk's predictions as they
    /// were written and the reference chunk's.
    pub fn merge_working_set(&self, n: usize, size: ImageSize) -> u64 {
        let pass = self.largest_pass(n) as u64;
        pass * 2 * frame_store::frame_bytes(size.pixels(), true)
    }

    /// Splits a host budget of `budget` bytes: one chunk's working set first
    /// ([`Self::host_working_set`]), the rest between the token cache and the merged frames in
    /// proportion to what each would hold for all `n` frames. Refuses a budget below the working
    /// set, which no spilling can lower.
    pub fn split_host_budget(
        &mut self,
        budget: u64,
        cfg: &Config,
        n: usize,
        size: ImageSize,
    ) -> Result<()> {
        let ws = self.host_working_set(cfg, n, size);
        if budget < ws {
            bail!(
                "a host budget of {budget} bytes cannot hold one chunk's working set of {ws} bytes \
                 (the tokens and predictions of {} frame(s) of {}×{}, and the reference chunk's); \
                 allow at least {ws} bytes, or use smaller chunks (--chunk-size) or a smaller --size",
                self.largest_pass(n),
                size.width,
                size.height
            );
        }
        let rest = budget - ws;
        let (tokens, frames) = self.host_demand(cfg, n, size);
        let demand = tokens + frames;
        let token_share = if demand == 0 {
            rest / 2
        } else {
            (rest as u128 * tokens as u128 / demand as u128) as u64
        };
        self.token_budget_bytes = token_share;
        self.frame_budget_bytes = rest - token_share;
        Ok(())
    }
}
