//! Frame descriptors and the N×N cosine similarity.
//!
//! The similarity is kept as the authors keep it: an N×N float32 matrix, row-major. The search
//! turns it into δ = 1 − max(s, 0) in float64 on the fly, so only 4·N² bytes are ever stored.

use super::PartitionError;
use crate::gpu::{DType, Gpu, Tensor};
use crate::ops::Backend;

/// Rows whose norm is within this of 1 are taken as already normalised and used bit for bit:
/// `F.normalize` of a unit row only moves last bits, and keeping them lets stored normalised
/// descriptors (the fixtures') reproduce the authors' similarity exactly.
const UNIT_NORM_SLACK: f64 = 1e-6;

/// Rows per host/GPU block when the similarity is produced block by block.
const HOST_BLOCK_ROWS: usize = 256;

/// A task of the float32 host similarity: a block of the upper triangle this large (512 × 2048
/// ran fastest at N = 10,000 of the sizes tried, 128 to 512 rows).
const F32_TILE_ROWS: usize = 512;
const F32_TILE_COLS: usize = 2048;

/// L2-normalised frame descriptors `[n, d]`, row-major.
#[derive(Debug, Clone)]
pub struct Descriptors {
    pub n: usize,
    pub d: usize,
    pub data: Vec<f32>,
}

impl Descriptors {
    /// Validates (finite, shape) and L2-normalises `x / max(‖x‖, 1e-12)` (F.normalize), keeping
    /// rows that already have unit norm unchanged.
    pub fn new(data: Vec<f32>, n: usize, d: usize) -> Result<Descriptors, PartitionError> {
        if n == 0 || d == 0 {
            return Err(PartitionError::Input(format!(
                "descriptors must be [N, d] with N, d ≥ 1, got [{n}, {d}]"
            )));
        }
        if data.len() != n * d {
            return Err(PartitionError::Input(format!(
                "descriptors: {} values for shape [{n}, {d}]",
                data.len()
            )));
        }
        let mut data = data;
        for (i, row) in data.chunks_exact_mut(d).enumerate() {
            if let Some(k) = row.iter().position(|v| !v.is_finite()) {
                return Err(PartitionError::Input(format!(
                    "descriptor of frame {i} has a non-finite value ({}) at column {k}",
                    row[k]
                )));
            }
            let norm = row
                .iter()
                .map(|&v| (v as f64) * (v as f64))
                .sum::<f64>()
                .sqrt();
            if (norm - 1.0).abs() > UNIT_NORM_SLACK {
                let nn = norm.max(1e-12);
                for v in row.iter_mut() {
                    *v = (*v as f64 / nn) as f32;
                }
            }
        }
        Ok(Descriptors { n, d, data })
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.d..(i + 1) * self.d]
    }
}

/// Descriptors of frames from their DINO patch tokens `[frames, patches, channels]` (the
/// final-LayerNorm'd `x_norm_patchtokens`) on whichever backend holds the tokens: the mean over
/// the patches `[frames, channels]`, and its L2 normalisation.
pub fn descriptors<B: Backend>(
    backend: &B,
    patch_tokens: &B::T,
) -> crate::ops::Result<(B::T, B::T)> {
    let z = backend.mean1(patch_tokens)?;
    let n = backend.l2_normalize(&z)?;
    Ok((z, n))
}

/// The mean over the patches of host tokens `[frames, patches, dim]`, accumulated in f64:
/// `[frames, dim]`.
pub fn mean_pool(tokens: &[f32], patches: usize, dim: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(tokens.len() / patches.max(1));
    for f in tokens.chunks_exact(patches * dim) {
        let mut m = vec![0f64; dim];
        for p in f.chunks_exact(dim) {
            for (a, &v) in m.iter_mut().zip(p) {
                *a += v as f64;
            }
        }
        out.extend(m.iter().map(|&a| (a / patches as f64) as f32));
    }
    out
}

/// Where a backend computes the N×N similarity of the descriptors: on the host (float32
/// sgemm) by default.
pub trait SimilarityBackend {
    fn similarity(&self, d: Descriptors) -> super::Result<Similarity> {
        Ok(Similarity::from_descriptors_f32(d))
    }
}

impl SimilarityBackend for crate::ops::cpu::Cpu {}

impl SimilarityBackend for crate::ops::host::Host {
    /// On this backend's own threads (`--threads`).
    fn similarity(&self, d: Descriptors) -> super::Result<Similarity> {
        Ok(self.run(|| Similarity::from_descriptors_f32(d)))
    }
}

/// Which similarity a pipeline on this adapter (`None`: a CPU backend) computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimilarityRoute {
    /// [`Similarity::from_descriptors_f32`].
    HostF32,
    /// [`Similarity::from_descriptors_gpu`].
    GpuKernel,
}

/// A software adapter (llvmpipe/lavapipe, SwiftShader, WARP) runs the Gram kernel on the same
/// CPU cores, several times slower than the host sgemm, so only a real GPU gets the kernel.
pub fn similarity_route(adapter: Option<&wgpu::AdapterInfo>) -> SimilarityRoute {
    match adapter {
        Some(info) if !crate::gpu::is_software_adapter(info) => SimilarityRoute::GpuKernel,
        _ => SimilarityRoute::HostF32,
    }
}

impl SimilarityBackend for Gpu {
    fn similarity(&self, d: Descriptors) -> super::Result<Similarity> {
        match similarity_route(Some(&self.info)) {
            SimilarityRoute::GpuKernel => Similarity::from_descriptors_gpu(self, d),
            SimilarityRoute::HostF32 => Ok(Similarity::from_descriptors_f32(d)),
        }
    }
}

/// The cosine similarity `s_ij = ẑ_i · ẑ_j` as an N×N float32 matrix.
#[derive(Debug, Clone)]
pub struct Similarity {
    n: usize,
    s: Vec<f32>,
    /// The transpose, kept only when the matrix is not exactly symmetric: the search reads
    /// columns (`U[:, g]` in the authors' update), and a supplied matrix may be asymmetric in its
    /// last bits.
    st: Option<Vec<f32>>,
    descriptors: Option<Descriptors>,
    /// The smallest positive entry and the largest entry, found on first use.
    range: std::sync::OnceLock<(f32, f32)>,
}

impl Similarity {
    /// A precomputed `[n, n]` similarity (row-major). Values must be finite.
    pub fn from_matrix(data: Vec<f32>, n: usize) -> Result<Similarity, PartitionError> {
        if n == 0 {
            return Err(PartitionError::Input(
                "the similarity matrix is empty".into(),
            ));
        }
        if data.len() != n * n {
            return Err(PartitionError::Input(format!(
                "similarity: {} values for an [{n}, {n}] matrix",
                data.len()
            )));
        }
        if let Some(p) = data.iter().position(|v| !v.is_finite()) {
            return Err(PartitionError::Input(format!(
                "similarity[{}, {}] is not finite ({})",
                p / n,
                p % n,
                data[p]
            )));
        }
        let symmetric = (0..n).all(|i| (i + 1..n).all(|j| data[i * n + j] == data[j * n + i]));
        let st = (!symmetric).then(|| {
            let mut t = vec![0f32; n * n];
            for i in 0..n {
                for j in 0..n {
                    t[j * n + i] = data[i * n + j];
                }
            }
            t
        });
        Ok(Similarity {
            n,
            s: data,
            st,
            descriptors: None,
            range: Default::default(),
        })
    }

    /// The similarity of (normalised) descriptors on the host: float64 dot products rounded to
    /// float32 (the fixtures' `float32(float64(D) @ float64(D).T)`), upper triangle computed and
    /// mirrored so the matrix is exactly symmetric.
    pub fn from_descriptors(desc: Descriptors) -> Similarity {
        let (n, d) = (desc.n, desc.d);
        let x64: Vec<f64> = desc.data.iter().map(|&v| v as f64).collect();
        let mut s = vec![0f32; n * n];
        let mut block = Vec::new();
        for r0 in (0..n).step_by(HOST_BLOCK_ROWS) {
            let rows = HOST_BLOCK_ROWS.min(n - r0);
            let cols = n - r0;
            block.clear();
            block.resize(rows * cols, 0f64);
            // SAFETY: the pointers and strides describe in-bounds row-major blocks of x64 and
            // `block` (rows × d, cols × d read transposed, rows × cols).
            unsafe {
                matrixmultiply::dgemm(
                    rows,
                    d,
                    cols,
                    1.0,
                    x64.as_ptr().add(r0 * d),
                    d as isize,
                    1,
                    x64.as_ptr().add(r0 * d),
                    1,
                    d as isize,
                    0.0,
                    block.as_mut_ptr(),
                    cols as isize,
                    1,
                );
            }
            for i in 0..rows {
                for j in i..cols {
                    s[(r0 + i) * n + r0 + j] = block[i * cols + j] as f32;
                }
            }
        }
        mirror_upper(&mut s, n);
        Similarity {
            n,
            s,
            st: None,
            descriptors: Some(desc),
            range: Default::default(),
        }
    }

    /// As [`Similarity::from_descriptors`] with float32 accumulation (the host's batch-invariant
    /// sgemm, in tiles of the upper triangle spread over the cores): entries may differ from the
    /// float64 path in the last bit, and do not depend on the tiling or the number of threads.
    pub fn from_descriptors_f32(desc: Descriptors) -> Similarity {
        use rayon::prelude::*;
        let (n, d) = (desc.n, desc.d);
        let x = &desc.data;
        let mut s = vec![0f32; n * n];
        let out = crate::ops::host::gemm::SyncPtr(s.as_mut_ptr());
        let tiles: Vec<(usize, usize)> = (0..n)
            .step_by(F32_TILE_ROWS)
            .flat_map(|r0| (r0..n).step_by(F32_TILE_COLS).map(move |c0| (r0, c0)))
            .collect();
        tiles.par_iter().for_each(|&(r0, c0)| {
            let (rows, cols) = (F32_TILE_ROWS.min(n - r0), F32_TILE_COLS.min(n - c0));
            // SAFETY: rows r0.. and r0.. of x are in bounds (rows × d each, the second read
            // transposed); the tiles are disjoint blocks of `s` (row stride n), and every task
            // ends before `s` is read.
            unsafe {
                crate::ops::host::gemm::sgemm(
                    rows,
                    cols,
                    d,
                    out.at(r0 * n + c0),
                    n,
                    false,
                    x.as_ptr().add(r0 * d),
                    d,
                    1,
                    x.as_ptr().add(c0 * d),
                    1,
                    d,
                );
            }
        });
        mirror_upper(&mut s, n);
        Similarity {
            n,
            s,
            st: None,
            descriptors: Some(desc),
            range: Default::default(),
        }
    }

    /// The similarity of descriptors computed on the GPU ([`similarity_host`]).
    pub fn from_descriptors_gpu(
        gpu: &Gpu,
        desc: Descriptors,
    ) -> Result<Similarity, PartitionError> {
        let s = similarity_host(gpu, &desc)?;
        Ok(Similarity {
            n: desc.n,
            s,
            st: None,
            descriptors: Some(desc),
            range: Default::default(),
        })
    }

    pub fn n(&self) -> usize {
        self.n
    }
    #[inline]
    pub fn get(&self, i: usize, j: usize) -> f32 {
        self.s[i * self.n + j]
    }
    #[inline]
    pub fn row(&self, i: usize) -> &[f32] {
        &self.s[i * self.n..(i + 1) * self.n]
    }
    /// Column `j` as a contiguous slice (the row of the transpose).
    #[inline]
    pub fn col(&self, j: usize) -> &[f32] {
        match &self.st {
            Some(t) => &t[j * self.n..(j + 1) * self.n],
            None => self.row(j),
        }
    }
    pub fn is_symmetric(&self) -> bool {
        self.st.is_none()
    }
    pub fn matrix(&self) -> &[f32] {
        &self.s
    }
    /// The row-major `[N, N]` matrix, without a copy.
    pub fn into_matrix(self) -> Vec<f32> {
        self.s
    }
    /// `(smallest positive entry, largest entry)`; the first is `f32::INFINITY` when no entry is
    /// positive. The search reads it to know whether its sums are exact (see `search`).
    pub fn value_range(&self) -> (f32, f32) {
        *self.range.get_or_init(|| {
            self.s
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                    (if v > 0.0 { lo.min(v) } else { lo }, hi.max(v))
                })
        })
    }
    /// The descriptors it was built from, when it was (k-means needs them).
    pub fn descriptors(&self) -> Option<&Descriptors> {
        self.descriptors.as_ref()
    }
}

/// Copies the upper triangle onto the lower one, in square tiles: a plain transpose loop would
/// write a new cache line of the lower triangle for every value (seconds at N = 10,000).
fn mirror_upper(s: &mut [f32], n: usize) {
    const T: usize = 64;
    for i0 in (0..n).step_by(T) {
        for j0 in (i0..n).step_by(T) {
            for i in i0..(i0 + T).min(n) {
                for j in j0.max(i + 1)..(j0 + T).min(n) {
                    s[j * n + i] = s[i * n + j];
                }
            }
        }
    }
}

/// The N×N similarity of descriptors on the GPU, streamed to the host block by block: each
/// block of rows is a `[rows, n − row0]` Gram launch over the upper triangle (one binding per
/// block, so N = 10,000 never needs a 400 MB binding), read back while the next block computes,
/// then mirrored. The result is exactly symmetric.
pub fn similarity_host(gpu: &Gpu, desc: &Descriptors) -> Result<Vec<f32>, PartitionError> {
    use crate::gpu::kernels::reduce;
    let (n, d) = (desc.n, desc.d);
    let x = Tensor::from_f32(gpu, &desc.data, &[n, d])?;
    let max_elems = Tensor::max_binding_elems(gpu, DType::F32).min(16 << 20);
    let rows_per_block = (max_elems / n).clamp(1, n);
    let mut s = vec![0f32; n * n];
    let mut pending: Option<(usize, usize, Tensor)> = None;
    let mut r0 = 0;
    while r0 < n || pending.is_some() {
        let next = if r0 < n {
            let rows = rows_per_block.min(n - r0);
            let cols = n - r0;
            let out = Tensor::empty(gpu, &[rows, cols], DType::F32)?;
            reduce::gram_block(gpu, &x, r0, rows, r0, cols, &out)?;
            gpu.flush();
            let blk = (r0, rows, out);
            r0 += rows;
            Some(blk)
        } else {
            None
        };
        if let Some((b0, rows, t)) = pending.take() {
            let v = t.to_vec(gpu)?;
            let cols = n - b0;
            for i in 0..rows {
                let dst = (b0 + i) * n + b0;
                s[dst + i..dst + cols].copy_from_slice(&v[i * cols + i..(i + 1) * cols]);
            }
        }
        pending = next;
    }
    mirror_upper(&mut s, n);
    Ok(s)
}
