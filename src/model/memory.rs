//! A run's peak memory from its sizes alone: the resident weights plus the largest set of
//! tensors one forward stage holds at once, so a run that cannot fit is refused before a weight
//! is read or a frame decoded.
//!
//! The terms follow the forward pass as written: a transformer block holds its input, the
//! normed input, `qkv`, the attention output, the residual sum, the second norm, the MLP hidden
//! and its output until it returns (the names are shadowed, not dropped); the aggregator holds
//! the previous layer's output, the frame block's output and every kept layer; a DPT head keeps
//! every level it made until it returns, and the full-resolution maps dominate it. What is left
//! out (biases, norms' statistics, the camera head, uniform buffers) is small beside these.

use super::config::{Config, DptConfig};
use super::weights::{expected_keys, is_ignored_key};

/// How the backend stores the weights it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightStorage {
    /// Every weight at 4 bytes a value.
    F32,
    /// Every weight at 2 bytes a value (the GPU's `--f16-weights`).
    F16,
    /// Matrices at 2 bytes, vectors and token tables at 4 (the CPU backend with an f16 / bf16
    /// checkpoint, or `--f16-weights`).
    F16Matrices,
}

/// The sizes a forward pass is run at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PassSizes {
    /// Frames in the largest aggregator + heads pass (a chunk with its anchors).
    pub chunk_frames: usize,
    /// Frames per encoder call (the pipeline's encode batch).
    pub encode_frames: usize,
    /// Frames per DINO batch and per DPT batch inside one call.
    pub dino_chunk: usize,
    pub dpt_chunk: usize,
    /// Model input height and width.
    pub height: usize,
    pub width: usize,
}

/// Bytes, by what holds them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoryEstimate {
    pub weights: u64,
    /// The encoder stage: a batch of images, DINO on one mini-batch, the batch's tokens.
    pub encoder: u64,
    /// The aggregator over one chunk, with the chunk's tokens.
    pub aggregator: u64,
    /// The heads over one chunk: the kept layers, one DPT batch, the outputs so far.
    pub heads: u64,
    /// Host memory beside the model's that lives through the run (the token cache, the decoded
    /// frames, the predictions kept for the export); counted where it shares the budget.
    pub host: u64,
}

impl MemoryEstimate {
    /// The largest stage's working set.
    pub fn activations(&self) -> u64 {
        self.encoder.max(self.aggregator).max(self.heads)
    }

    /// Weights + the largest stage, which is what the device holds at its high-water mark.
    pub fn device_peak(&self) -> u64 {
        self.weights + self.activations()
    }

    /// [`MemoryEstimate::device_peak`] plus the run's host-side memory.
    pub fn total(&self) -> u64 {
        self.device_peak() + self.host
    }
}

/// Bytes the model's weights take under `storage` (the track head, never loaded, left out).
pub fn weight_bytes(cfg: &Config, storage: WeightStorage) -> u64 {
    expected_keys(cfg)
        .iter()
        .filter(|s| !is_ignored_key(&s.name))
        .map(|s| {
            let half = match storage {
                WeightStorage::F32 => false,
                WeightStorage::F16 => true,
                WeightStorage::F16Matrices => crate::ops::host::Host::is_matrix(&s.shape),
            };
            s.numel() as u64 * if half { 2 } else { 4 }
        })
        .sum()
}

/// The estimate of one model's forward stages at `sizes` (host-side memory left at 0 for the
/// caller to add).
pub fn estimate(cfg: &Config, sizes: &PassSizes, storage: WeightStorage) -> MemoryEstimate {
    const F32: u64 = 4;
    let p = cfg.patch_size().max(1);
    let np = ((sizes.height / p) * (sizes.width / p)) as u64;
    let hw = (sizes.height * sizes.width) as u64;
    let s = sizes.chunk_frames.max(1) as u64;
    let a = &cfg.aggregator;
    let c = a.embed_dim as u64;
    let mlp = |ratio: f64, dim: u64| (dim as f64 * ratio) as u64;

    // A block at its MLP's second product: eight C-wide tensors (input, norm, qkv as three,
    // attention, residual, norm, output) and the hidden layer.
    let block = |dim: u64, ratio: f64| 8 * dim + mlp(ratio, dim);

    let d = &cfg.dino;
    let cd = d.embed_dim as u64;
    let eb = sizes.encode_frames.max(1) as u64;
    let dn = eb.min(sizes.dino_chunk.max(1) as u64);
    let pd = np + 1 + d.num_register_tokens as u64;
    let images = 3 * hw;
    // The batch's images (and their mini-batch copies when split), DINO's block on one
    // mini-batch with the previous block's output, and the tokens made (then concatenated).
    let split = if eb > dn { 2 } else { 1 };
    let encoder = split * eb * images + dn * pd * (cd + block(cd, d.mlp_ratio)) + 2 * eb * np * cd;

    let pa = np + a.patch_start_idx() as u64;
    let l = s * pa;
    let kept = cfg.layers_needed().len() as u64;
    let tokens = s * np * c;
    // The last global block: the previous layer's output and the frame block's beside the
    // block's own set, and every kept layer but the one being made.
    let aggregator = tokens + l * (c + block(c, a.mlp_ratio)) + l * 2 * c * kept.saturating_sub(1);

    let hn = s.min(sizes.dpt_chunk.max(1) as u64);
    let dpt_layers = {
        let mut v: Vec<usize> = cfg
            .depth
            .intermediate_layer_idx
            .iter()
            .chain(&cfg.point.intermediate_layer_idx)
            .copied()
            .collect();
        v.sort_unstable();
        v.dedup();
        v.len() as u64
    };
    // Split into DPT batches, the head layers are copied.
    let copies = if s > hn { dpt_layers * l * 2 * c } else { 0 };
    let heads_out = |h: &DptConfig| (h.output_dim as u64) * hw;
    let head = |h: &DptConfig| dpt_frame(h, np, hw) * hn + hw * (h.features as u64 / 2);
    // The depth head's outputs are held while the point head runs; its own outputs grow to the
    // whole chunk and are then concatenated.
    let heads = tokens
        + kept * l * 2 * c
        + copies
        + (s * heads_out(&cfg.depth) + 2 * s * heads_out(&cfg.point) + head(&cfg.point))
            .max(s * heads_out(&cfg.depth) + head(&cfg.depth));

    MemoryEstimate {
        weights: weight_bytes(cfg, storage),
        encoder: encoder * F32,
        aggregator: aggregator * F32,
        heads: heads * F32,
        host: 0,
    }
}

/// Floats one frame holds in a DPT head at its last step: the four resized levels, their
/// `layer_rn` maps, the fusion maps, `output_conv1`, and the full-resolution maps.
fn dpt_frame(h: &DptConfig, np: u64, hw: u64) -> u64 {
    let f = h.features as u64;
    let oc = h.out_channels.map(|c| c as u64);
    let od = h.output_dim as u64;
    let levels = 16 * np * (oc[0] + 2 * f) + 4 * np * (oc[1] + 2 * f) + np * (oc[2] + 2 * f);
    let coarse = np / 4 * (oc[3] + f);
    let fine = 64 * np * (f + f / 2);
    // Resized and offset (F/2 each), the two convolutions' hidden maps, the raw output, the
    // activated values in three steps and the confidence in two.
    let full = hw * (f + 2 * h.head_features_2 as u64 + od + 3 * (od - 1) + 2);
    levels + coarse + fine + full
}
