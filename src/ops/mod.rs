//! The operations VGGT is made of, behind one trait with three implementations: [`cpu::Cpu`]
//! (plain host loops, the numerical reference every kernel and every model stage is checked
//! against), [`host::Host`] (the native CPU backend: threaded, SIMD GEMMs, blocked attention,
//! weights used in place) and the GPU's WGSL kernels (implemented in `gpu`, which builds on this
//! layer). The model code in `model/` is written once, generic over [`Backend`].
//!
//! Layout conventions: row-major; "tokens" are `[batch, len, channels]`; images and feature maps
//! are NCHW; Linear weights are PyTorch's `[out, in]`; Conv2d weights `[out, in, kh, kw]`;
//! ConvTranspose2d weights `[in, out, k, k]`.

pub mod cpu;
mod error;
pub mod host;
pub mod shapes;
pub mod tracking;

use std::sync::Arc;

pub use error::{OpError, Result};
pub use tracking::Padding;

/// Elementwise functions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unary {
    /// Exact (erf) GELU, `nn.GELU()`'s default.
    Gelu,
    Relu,
    Silu,
    Exp,
    /// `1 + exp(x)`: VGGT's confidence activation "expp1".
    Expp1,
    /// `sign(x) · expm1(|x|)`: VGGT's point activation "inv_log".
    InvLog,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Binary {
    Add,
    Sub,
    Mul,
}

/// What a linear layer does after `x·Wᵀ + b`.
#[derive(Clone, Copy)]
pub enum Epilogue<'a, T> {
    None,
    Gelu,
    /// `residual + gamma ⊙ (x·Wᵀ + b)` (LayerScale residual; `gamma` is `[out]`, or absent for a
    /// plain residual add). `residual` has the output's shape.
    Residual {
        residual: &'a T,
        gamma: Option<&'a T>,
    },
}

/// LayerNorm over head_dim applied to q and k inside attention (the aggregator's qk-norm).
#[derive(Clone, Copy)]
pub struct QkNorm<'a, T> {
    pub q_weight: &'a T,
    pub q_bias: &'a T,
    pub k_weight: &'a T,
    pub k_bias: &'a T,
    pub eps: f32,
}

/// VGGT's 2-D rotary embedding. Token `l` of a sequence uses `positions[l % positions.len()]`
/// as (row, column): global attention repeats each frame's positions, frame attention uses them
/// once. The first half of each head rotates with the row, the second with the column;
/// rotate-half pairs `(k, k + d/4)` inside each half; `θ_k = p · base^(−k/(d/4))`.
#[derive(Debug, Clone)]
pub struct Rope {
    pub positions: Vec<[u32; 2]>,
    pub base: f32,
}

/// How a checkpoint tensor is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightDType {
    F32,
    F16,
    Bf16,
}

impl WeightDType {
    pub fn bytes(self) -> usize {
        match self {
            WeightDType::F32 => 4,
            WeightDType::F16 | WeightDType::Bf16 => 2,
        }
    }
}

/// A tensor's little-endian bytes inside a memory-mapped checkpoint, so a backend that computes
/// from host memory can use them in place instead of copying.
pub struct MappedWeight<'a> {
    pub map: &'a Arc<memmap2::Mmap>,
    /// Byte range inside `map` (its length is `numel · dtype.bytes()`, checked by the reader).
    pub start: usize,
    pub end: usize,
    pub dtype: WeightDType,
}

impl MappedWeight<'_> {
    pub fn bytes(&self) -> &[u8] {
        &self.map[self.start..self.end]
    }
    pub fn numel(&self) -> usize {
        (self.end - self.start) / self.dtype.bytes()
    }
    /// The values widened to f32.
    pub fn to_f32(&self) -> Vec<f32> {
        let b = self.bytes();
        match self.dtype {
            WeightDType::F32 => b
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            WeightDType::F16 => b
                .chunks_exact(2)
                .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
            WeightDType::Bf16 => b
                .chunks_exact(2)
                .map(|c| half::bf16::from_le_bytes([c[0], c[1]]).to_f32())
                .collect(),
        }
    }
}

/// A backend's memory accounting, where it has any: device high-water marks (the GPU) and
/// returning pooled buffers between stages (the GPU and the CPU backend).
pub trait DeviceMemory {
    /// Peak device bytes since the last reset, pooled buffers included.
    fn peak_bytes(&self) -> Option<u64> {
        None
    }
    /// Peak bytes held by live tensors since the last reset (without the idle pool).
    fn peak_live_bytes(&self) -> Option<u64> {
        None
    }
    fn reset_peak(&self) {}
    /// Returns pooled buffers to the driver (or the allocator).
    fn trim(&self) {}
}

impl DeviceMemory for cpu::Cpu {}

/// Host memory is not device memory: the GPU figures stay empty, and the pool is trimmed
/// between chunks so idle buffers do not pile up in RSS.
impl DeviceMemory for host::Host {
    fn reset_peak(&self) {
        host::Host::reset_peak(self);
    }
    fn trim(&self) {
        host::Host::trim(self);
    }
}

/// Everything the VGGT forward pass needs. Every method validates shapes and returns a clear
/// error; none panics on bad input.
pub trait Backend {
    type T: Clone;

    fn name(&self) -> String;
    fn upload(&self, data: &[f32], shape: &[usize]) -> Result<Self::T>;
    /// Upload values that `fill` writes (every element of the slice it gets), for a large
    /// computed constant: a host backend writes them straight into its own buffer instead
    /// of a temporary the size of the tensor.
    fn upload_with(&self, shape: &[usize], fill: &dyn Fn(&mut [f32])) -> Result<Self::T> {
        let mut v = vec![0f32; shape.iter().product()];
        fill(&mut v);
        self.upload(&v, shape)
    }
    /// Upload a weight; a backend may keep it in a smaller storage type (f16 on the GPU when
    /// asked for), computing in f32 regardless.
    fn upload_weight(&self, data: &[f32], shape: &[usize]) -> Result<Self::T> {
        self.upload(data, shape)
    }
    /// Upload a weight from a memory-mapped checkpoint; a host backend may use the bytes in
    /// place. The default widens to f32 and calls [`Backend::upload_weight`].
    fn upload_mapped_weight(&self, w: &MappedWeight<'_>, shape: &[usize]) -> Result<Self::T> {
        self.upload_weight(&w.to_f32(), shape)
    }
    fn download(&self, t: &Self::T) -> Result<Vec<f32>>;
    fn shape(&self, t: &Self::T) -> Vec<usize>;
    /// Same elements, new shape (no copy where the backend can avoid one).
    fn reshape(&self, t: &Self::T, shape: &[usize]) -> Result<Self::T>;

    /// `x·Wᵀ + b` over the last axis of `x` (`[.., in]` → `[.., out]`), then the epilogue.
    fn linear(
        &self,
        x: &Self::T,
        w: &Self::T,
        b: Option<&Self::T>,
        epilogue: Epilogue<'_, Self::T>,
    ) -> Result<Self::T>;
    /// LayerNorm over the last axis; weight and bias are optional (`adaln_norm` has neither).
    fn layer_norm(
        &self,
        x: &Self::T,
        w: Option<&Self::T>,
        b: Option<&Self::T>,
        eps: f32,
    ) -> Result<Self::T>;
    fn unary(&self, x: &Self::T, op: Unary) -> Result<Self::T>;
    /// Same-shape elementwise `a op b`.
    fn binary(&self, a: &Self::T, b: &Self::T, op: Binary) -> Result<Self::T>;
    /// `x + e` where `e`'s elements repeat over `x`'s leading axes (`x.numel()` is a multiple of
    /// `e.numel()`): position embeddings added to every frame.
    fn add_broadcast(&self, x: &Self::T, e: &Self::T) -> Result<Self::T>;
    /// `a · x + b` with scalars.
    fn affine(&self, x: &Self::T, a: f32, b: f32) -> Result<Self::T>;

    /// Multi-head self-attention from a packed qkv projection. `qkv` is `[B, L, 3·C]` with
    /// features laid out `[3][heads][head_dim]`; the result is `[B, L, C]` with heads
    /// concatenated in order (ready for `proj`). Optional qk LayerNorm, then optional RoPE, then
    /// softmax(q·kᵀ/√head_dim)·v.
    fn attention(
        &self,
        qkv: &Self::T,
        heads: usize,
        qk_norm: Option<QkNorm<'_, Self::T>>,
        rope: Option<&Rope>,
    ) -> Result<Self::T>;

    /// Conv2d on NCHW, weight `[out, in, kh, kw]`, symmetric zero padding.
    fn conv2d(
        &self,
        x: &Self::T,
        w: &Self::T,
        b: Option<&Self::T>,
        stride: usize,
        padding: usize,
    ) -> Result<Self::T>;
    /// ConvTranspose2d with kernel = stride, padding 0 (weight `[in, out, k, k]`).
    fn conv_transpose2d(&self, x: &Self::T, w: &Self::T, b: Option<&Self::T>) -> Result<Self::T>;
    /// Bilinear resize of NCHW to `(h, w)`, align_corners = true.
    fn resize_bilinear(&self, x: &Self::T, h: usize, w: usize) -> Result<Self::T>;

    /// `[A, B, C]` → `[A, C, B]` (tokens ↔ channels-first maps).
    fn transpose12(&self, x: &Self::T) -> Result<Self::T>;
    /// Copies `x[:, start..start+len, ..]` for `x` of rank ≥ 2.
    fn narrow1(&self, x: &Self::T, start: usize, len: usize) -> Result<Self::T>;
    /// Concatenates along axis 1 (all other axes equal), rank ≥ 2.
    fn cat1(&self, parts: &[&Self::T]) -> Result<Self::T>;
    /// Concatenates along the last axis.
    fn cat_last(&self, parts: &[&Self::T]) -> Result<Self::T>;
    /// Copies `x[.., start..start+len]` along the last axis.
    fn narrow_last(&self, x: &Self::T, start: usize, len: usize) -> Result<Self::T>;

    /// Mean over axis 1 of `[A, B, C]` → `[A, C]`.
    fn mean1(&self, x: &Self::T) -> Result<Self::T>;
    /// Rows divided by `max(‖row‖₂, 1e-12)` (F.normalize).
    fn l2_normalize(&self, x: &Self::T) -> Result<Self::T>;
    /// `x · xᵀ` for `x` `[N, d]` → `[N, N]` (cosine similarity of normalised rows).
    fn gram(&self, x: &Self::T) -> Result<Self::T>;
    // The track head's operations. The defaults run the host reference on downloaded operands
    // (`ops::tracking`); a backend with kernels for them overrides these.

    /// Bilinear samples of a channels-last `map` `[B, H, W, C]` at pixel `points` `[B, P, 2]`
    /// (`grid_sample`, align_corners = true) → `[B, P, C]`.
    fn sample_points(&self, map: &Self::T, points: &Self::T, padding: Padding) -> Result<Self::T> {
        let (ms, ps) = (self.shape(map), self.shape(points));
        let (b, _, _, c, p) = tracking::sample_points_shapes(&ms, &ps)?;
        let out = tracking::sample_points(
            &self.download(map)?,
            &ms,
            &self.download(points)?,
            &ps,
            padding,
        )?;
        self.upload(&out, &[b, p, c])
    }

    /// One pyramid level's correlation windows around each track (see
    /// [`tracking::corr_windows`]): `map` `[S, H, W, C]`, `feats` `[N, S, C]`, `coords`
    /// `[N, S, 2]` (level-0 pixels, multiplied by `scale`) → `[N, S, (2r + 1)²]`.
    fn corr_windows(
        &self,
        map: &Self::T,
        feats: &Self::T,
        coords: &Self::T,
        radius: usize,
        scale: f32,
    ) -> Result<Self::T> {
        let (ms, fs, cs) = (self.shape(map), self.shape(feats), self.shape(coords));
        let (s, _, _, _, n) = tracking::corr_windows_shapes(&ms, &fs, &cs)?;
        let out = tracking::corr_windows(
            &self.download(map)?,
            &ms,
            &self.download(feats)?,
            &fs,
            &self.download(coords)?,
            &cs,
            radius,
            scale,
        )?;
        self.upload(&out, &[n, s, (2 * radius + 1) * (2 * radius + 1)])
    }

    /// 2×2 average pooling, stride 2, of `[B, H, W, C]`.
    fn avg_pool2(&self, map: &Self::T) -> Result<Self::T> {
        let (out, shape) = tracking::avg_pool2(&self.download(map)?, &self.shape(map))?;
        self.upload(&out, &shape)
    }

    /// Multi-head attention of `q` `[B, Lq, C]` over `kv` `[B, Lk, 2C]` (keys then values)
    /// → `[B, Lq, C]`.
    fn cross_attention(&self, q: &Self::T, kv: &Self::T, heads: usize) -> Result<Self::T> {
        let (qs, ks) = (self.shape(q), self.shape(kv));
        tracking::cross_attention_shapes(&qs, &ks, heads)?;
        let out =
            tracking::cross_attention(&self.download(q)?, &qs, &self.download(kv)?, &ks, heads)?;
        self.upload(&out, &qs)
    }
}
