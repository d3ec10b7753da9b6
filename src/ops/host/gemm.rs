//! Dense products on the host through the `gemm` crate (AVX-512 / AVX2 / NEON micro-kernels
//! chosen at run time), and the Linear layer built on it. On a 2-core AVX-512 CPU, `bench
//! kernels --device cpu` measured this Linear at 1.06–1.49× `matrixmultiply`'s AVX-512 sgemm
//! over VGGT's six Linear shapes, and single-threaded `gemm` at 148–159 GFLOP/s against
//! `matrixmultiply`'s 82–133.
//!
//! A Linear is split into tasks of output columns (and rows, when there are few columns), one
//! single-threaded GEMM each: the task's block of the weight is read in place (or widened from
//! f16 / bf16 into a per-thread scratch), and the epilogue runs on the block while it is still
//! in cache.
//!
//! Products of at most 32 rows against a weight (the camera head's one token per frame) skip
//! the crate on CPUs with FMA: it packs the weight block on every call, which for a few rows
//! costs more than the product. Their own route streams each weight row once and sums as the
//! crate does, so the bits are the same. On a 2-core Zen 3 VM (AVX2) it took VGGT-1B's camera
//! head from 0.47–0.59 s to 0.11–0.18 s at 1 frame, 0.55–0.66 s to 0.19–0.21 s at 8 and
//! 0.79 s to 0.66 s at 32 (33 frames, on the crate: 0.75–0.79 s either way).

use std::cell::RefCell;

use rayon::prelude::*;

use super::amx;
use super::simd;
use super::tensor::HostTensor;

/// A pointer shared by tasks that write disjoint parts of one output.
#[derive(Clone, Copy)]
pub struct SyncPtr(pub *mut f32);
// SAFETY: every user writes disjoint elements and joins before the buffer is read.
unsafe impl Send for SyncPtr {}
unsafe impl Sync for SyncPtr {}

impl SyncPtr {
    /// The pointer `i` elements in (a method, so closures capture the whole `SyncPtr`).
    ///
    /// # Safety
    /// As `pointer::add`.
    pub unsafe fn at(self, i: usize) -> *mut f32 {
        unsafe { self.0.add(i) }
    }
}

/// Longest reduction one `gemm` call gets. The crate picks its own k blocking from m and n
/// too (a fixed 512 for outputs of at most 64×64, a cache model above), so the order in which
/// an element's products are summed would depend on how many rows share the call; cut into
/// pieces of at most this length, the crate keeps each piece whole and the order depends on k
/// alone. Frames batched differently then give the same bits.
const K_PIECE: usize = 512;

/// `dst[i, j] (+)= Σ_p a[i·a_rs + p·a_cs] · b[p·b_rs + j·b_cs]` for an `m×n` destination with
/// row stride `ldd`. An element's value depends only on its row of `a`, its column of `b` and
/// k, not on m or n.
///
/// # Safety
/// Every index the shapes and strides describe must lie inside its allocation, and `dst` must
/// not alias `a` or `b`.
#[allow(clippy::too_many_arguments)]
pub unsafe fn sgemm(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    ldd: usize,
    accumulate: bool,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    b_rs: usize,
    b_cs: usize,
) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                unsafe { std::slice::from_raw_parts_mut(dst.add(i * ldd), n) }.fill(0.0);
            }
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if m <= FEW_ROWS && k > 2 && a_cs == 1 && b_rs == 1 && few_rows_supported() {
        // SAFETY: the CPU has AVX2 and FMA, a_cs = b_rs = 1, and this function's contract
        // bounds every element the route reads and writes.
        unsafe { sgemm_few_rows(m, n, k, dst, ldd, accumulate, a, a_rs, b, b_cs) };
        return;
    }
    // The crate sums a lone row or column (its matrix-vector route) and outputs of at most
    // 16×16 (its dot-product route) in other orders than its matrix route. Such a product is
    // grown into a matrix one: a lone column repeated (stride 0), rows of zeros added (a
    // copy of `a`), computed into a scratch block. (k ≤ 2 has a route of its own whatever
    // the shape, so it needs nothing.)
    let n2 = n.max(2);
    let m2 = if m.max(2) * n2 <= 256 {
        256 / n2 + 1
    } else {
        m.max(2)
    };
    if k > 2 && (m2 != m || n2 != n) {
        let (mut a2, a2_rs, a2_cs) = (Vec::new(), a_rs, a_cs);
        let (a2_ptr, a2_rs, a2_cs) = if m == 1 && m2 == 2 {
            (a, 0, a2_cs)
        } else if m2 == m {
            (a, a2_rs, a2_cs)
        } else {
            a2.resize(m2 * k, 0.0);
            for i in 0..m {
                for (p, v) in a2[i * k..(i + 1) * k].iter_mut().enumerate() {
                    *v = unsafe { *a.add(i * a_rs + p * a_cs) };
                }
            }
            (a2.as_ptr(), k, 1)
        };
        let b_cs2 = if n == 1 { 0 } else { b_cs };
        let mut tmp = vec![0.0f32; m2 * n2];
        if accumulate {
            for i in 0..m {
                for j in 0..n {
                    tmp[i * n2 + j] = unsafe { *dst.add(i * ldd + j) };
                }
            }
        }
        unsafe {
            sgemm_pieces(
                m2,
                n2,
                k,
                tmp.as_mut_ptr(),
                n2,
                accumulate,
                a2_ptr,
                a2_rs,
                a2_cs,
                b,
                b_rs,
                b_cs2,
            )
        };
        for i in 0..m {
            for j in 0..n {
                unsafe { *dst.add(i * ldd + j) = tmp[i * n2 + j] };
            }
        }
        return;
    }
    unsafe { sgemm_pieces(m, n, k, dst, ldd, accumulate, a, a_rs, a_cs, b, b_rs, b_cs) }
}

/// [`sgemm`] for k ≥ 1 and a product the crate runs on its matrix route, k in pieces of
/// equal length (at most [`K_PIECE`]), each added to the last.
#[allow(clippy::too_many_arguments)]
unsafe fn sgemm_pieces(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    ldd: usize,
    accumulate: bool,
    a: *const f32,
    a_rs: usize,
    a_cs: usize,
    b: *const f32,
    b_rs: usize,
    b_cs: usize,
) {
    let piece = k.div_ceil(k.div_ceil(K_PIECE));
    for p0 in (0..k).step_by(piece) {
        let kp = piece.min(k - p0);
        unsafe {
            gemm::gemm(
                m,
                n,
                kp,
                dst,
                1,
                ldd as isize,
                accumulate || p0 > 0,
                a.add(p0 * a_cs),
                a_cs as isize,
                a_rs as isize,
                b.add(p0 * b_rs),
                b_cs as isize,
                b_rs as isize,
                1.0f32,
                1.0f32,
                false,
                false,
                false,
                gemm::Parallelism::None,
            )
        }
    }
}

/// Products of at most this many rows (the camera head's tokens: one per frame) take
/// [`sgemm_few_rows`] when both operands run along k.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
const FEW_ROWS: usize = 32;

/// Whether [`sgemm_few_rows`] can run here: it sums as the crate's fused (FMA) kernels do,
/// which are the ones the crate picks when the CPU has FMA.
#[cfg(target_arch = "x86_64")]
fn few_rows_supported() -> bool {
    super::simd::features().avx2
}

/// [`sgemm`] for a few rows of `a` (rows along k) against columns of `b` that also run along
/// k (a Linear's weight rows), without the crate. The crate packs the weight block for every
/// call, which for a few rows costs more than the product: this route streams each weight row
/// once. It forms every element exactly as the crate's matrix route does, so a row's bits do
/// not depend on how many rows share the call: per piece of k (as [`sgemm_pieces`] cuts it),
/// one fused multiply-add chain from zero in k order, then added to the destination (or
/// stored, for the first piece of a product that does not accumulate).
///
/// Eight output columns at a time: an 8 × 8 block of the eight weight rows is loaded row by
/// row and transposed in registers, so that lane c of vector q holds `b[j0 + c]` at depth
/// p + q and each lane carries one element's chain.
///
/// # Safety
/// As [`sgemm`] with `a_cs = b_rs = 1`; the CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn sgemm_few_rows(
    m: usize,
    n: usize,
    k: usize,
    dst: *mut f32,
    ldd: usize,
    accumulate: bool,
    a: *const f32,
    a_rs: usize,
    b: *const f32,
    b_cs: usize,
) {
    use std::arch::x86_64::*;
    const G: usize = 8;
    let piece = k.div_ceil(k.div_ceil(K_PIECE));
    let full = n / 8 * 8;
    unsafe {
        for j0 in (0..full).step_by(8) {
            let w = |c: usize| b.add((j0 + c) * b_cs);
            for p0 in (0..k).step_by(piece) {
                let p1 = (p0 + piece).min(k);
                // Rows in groups of G, whose chains stay in registers; after the first group
                // the block's weights come from L1.
                for g0 in (0..m).step_by(G) {
                    let rows = G.min(m - g0);
                    let x = |i: usize| a.add((g0 + i) * a_rs);
                    let mut acc = [_mm256_setzero_ps(); G];
                    let mut p = p0;
                    while p + 8 <= p1 {
                        let r = [
                            _mm256_loadu_ps(w(0).add(p)),
                            _mm256_loadu_ps(w(1).add(p)),
                            _mm256_loadu_ps(w(2).add(p)),
                            _mm256_loadu_ps(w(3).add(p)),
                            _mm256_loadu_ps(w(4).add(p)),
                            _mm256_loadu_ps(w(5).add(p)),
                            _mm256_loadu_ps(w(6).add(p)),
                            _mm256_loadu_ps(w(7).add(p)),
                        ];
                        let t = transpose8(r);
                        for (i, acc) in acc.iter_mut().enumerate().take(rows) {
                            let xi = x(i).add(p);
                            for (q, tq) in t.iter().enumerate() {
                                *acc = _mm256_fmadd_ps(_mm256_set1_ps(*xi.add(q)), *tq, *acc);
                            }
                        }
                        p += 8;
                    }
                    while p < p1 {
                        let col = _mm256_setr_ps(
                            *w(0).add(p),
                            *w(1).add(p),
                            *w(2).add(p),
                            *w(3).add(p),
                            *w(4).add(p),
                            *w(5).add(p),
                            *w(6).add(p),
                            *w(7).add(p),
                        );
                        for (i, acc) in acc.iter_mut().enumerate().take(rows) {
                            *acc = _mm256_fmadd_ps(_mm256_set1_ps(*x(i).add(p)), col, *acc);
                        }
                        p += 1;
                    }
                    for (i, acc) in acc.iter().enumerate().take(rows) {
                        let d = dst.add((g0 + i) * ldd + j0);
                        let v = if accumulate || p0 > 0 {
                            _mm256_add_ps(_mm256_loadu_ps(d), *acc)
                        } else {
                            *acc
                        };
                        _mm256_storeu_ps(d, v);
                    }
                }
            }
        }
        for j in full..n {
            let w = b.add(j * b_cs);
            for i in 0..m {
                let x = a.add(i * a_rs);
                let d = dst.add(i * ldd + j);
                for p0 in (0..k).step_by(piece) {
                    let mut acc = 0.0f32;
                    for p in p0..(p0 + piece).min(k) {
                        acc = (*x.add(p)).mul_add(*w.add(p), acc);
                    }
                    *d = if accumulate || p0 > 0 { *d + acc } else { acc };
                }
            }
        }
    }
}

/// The transpose of an 8 × 8 block held as eight row vectors.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
fn transpose8(r: [std::arch::x86_64::__m256; 8]) -> [std::arch::x86_64::__m256; 8] {
    use std::arch::x86_64::*;
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let s0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let s1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let s2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let s3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let s4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let s5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let s6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let s7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(s0, s4),
        _mm256_permute2f128_ps::<0x20>(s1, s5),
        _mm256_permute2f128_ps::<0x20>(s2, s6),
        _mm256_permute2f128_ps::<0x20>(s3, s7),
        _mm256_permute2f128_ps::<0x31>(s0, s4),
        _mm256_permute2f128_ps::<0x31>(s1, s5),
        _mm256_permute2f128_ps::<0x31>(s2, s6),
        _mm256_permute2f128_ps::<0x31>(s3, s7),
    ]
}

/// What follows `x·Wᵀ` in a Linear.
#[derive(Clone, Copy)]
pub enum Epi<'a> {
    None,
    Gelu,
    Residual {
        residual: &'a [f32],
        gamma: Option<&'a [f32]>,
    },
}

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` with this thread's scratch buffer.
pub fn with_scratch<R>(f: impl FnOnce(&mut Vec<f32>) -> R) -> R {
    SCRATCH.with(|s| f(&mut s.borrow_mut()))
}

/// Task grid for an `m×n` output on `threads` threads: `(rows per task, columns per task)`.
fn grid(m: usize, n: usize, threads: usize) -> (usize, usize) {
    let want = 4 * threads.max(1);
    let nb = 256usize.min(n.max(1));
    let col_tasks = n.div_ceil(nb);
    if col_tasks >= want || m <= 64 {
        return (m.max(1), nb);
    }
    let row_tasks = want.div_ceil(col_tasks);
    let mb = m.div_ceil(row_tasks).max(64);
    (mb, nb)
}

/// `out[m×n] = epilogue(x[m×k]·Wᵀ + b)` with `w` `[n, k]` in f32 or 16-bit storage.
#[allow(clippy::too_many_arguments)]
pub fn linear(
    x: &[f32],
    m: usize,
    k: usize,
    w: &HostTensor,
    n: usize,
    bias: Option<&[f32]>,
    epi: Epi<'_>,
    out: &mut [f32],
    threads: usize,
) {
    debug_assert_eq!(x.len(), m * k);
    debug_assert_eq!(out.len(), m * n);
    let (mb, nb) = grid(m, n, threads);
    let row_tasks = m.div_ceil(mb);
    let col_tasks = n.div_ceil(nb);
    let dst = SyncPtr(out.as_mut_ptr());
    (0..row_tasks * col_tasks).into_par_iter().for_each(|t| {
        let (ri, ci) = (t / col_tasks, t % col_tasks);
        let (r0, r1) = (ri * mb, ((ri + 1) * mb).min(m));
        let (c0, c1) = (ci * nb, ((ci + 1) * nb).min(n));
        with_scratch(|scratch| {
            let wb = w.rows(k, c0, c1, scratch);
            let d = dst;
            // SAFETY: the block [r0..r1) × [c0..c1) of `out` is this task's alone; `wb` holds
            // (c1 − c0) rows of k weights and `x` rows r0..r1 of k values.
            unsafe {
                sgemm(
                    r1 - r0,
                    c1 - c0,
                    k,
                    d.at(r0 * n + c0),
                    n,
                    false,
                    x.as_ptr().add(r0 * k),
                    k,
                    1,
                    wb.as_ptr(),
                    1,
                    k,
                );
            }
            for r in r0..r1 {
                // SAFETY: as above; one row segment of this task's block.
                let row = unsafe { std::slice::from_raw_parts_mut(d.at(r * n + c0), c1 - c0) };
                finish_row(row, r, c0, n, bias, epi);
            }
        });
    });
}

/// The epilogue on `row`, columns `c0..` of output row `r` (of `n` columns).
fn finish_row(row: &mut [f32], r: usize, c0: usize, n: usize, bias: Option<&[f32]>, epi: Epi<'_>) {
    let c1 = c0 + row.len();
    let b = bias.map(|b| &b[c0..c1]);
    match epi {
        Epi::None => {
            if let Some(b) = b {
                simd::add_assign(row, b);
            }
        }
        Epi::Gelu => match b {
            Some(b) => simd::bias_gelu_row(row, b),
            None => simd::gelu_slice(row),
        },
        Epi::Residual { residual, gamma } => simd::residual_row(
            row,
            b,
            gamma.map(|g| &g[c0..c1]),
            &residual[r * n + c0..r * n + c1],
        ),
    }
}

/// [`linear`] on AMX tiles with the weight already in tile layout (see [`amx`]); `precise`
/// asks for the bf16x3 sum. Runs on the current thread pool.
#[allow(clippy::too_many_arguments)]
pub fn linear_amx(
    x: &[f32],
    m: usize,
    k: usize,
    w: &amx::Packed,
    precise: bool,
    n: usize,
    bias: Option<&[f32]>,
    epi: Epi<'_>,
    out: &mut [f32],
) {
    debug_assert_eq!(out.len(), m * n);
    debug_assert_eq!(w.len, n);
    let dst = SyncPtr(out.as_mut_ptr());
    amx::matmul(x, m, k, w, precise, &|r0, c0, rows, cols, block, ld| {
        let d = dst;
        for i in 0..rows {
            // SAFETY: each task finishes its own block of rows × columns of `out`.
            let row = unsafe { std::slice::from_raw_parts_mut(d.at((r0 + i) * n + c0), cols) };
            row.copy_from_slice(&block[i * ld..i * ld + cols]);
            finish_row(row, r0 + i, c0, n, bias, epi);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain-loop `a[m×k] · b[k×n]` (both row-major) in f64.
    fn reference(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                let s: f64 = (0..k)
                    .map(|p| a[i * k + p] as f64 * b[p * n + j] as f64)
                    .sum();
                out[i * n + j] = s as f32;
            }
        }
        out
    }

    /// `len` values in [−1, 1), the same for the same seed.
    fn rand(len: usize, seed: u64) -> Vec<f32> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// Rows r0..r1 of `a` (row-major, k columns) times `b` (element (p, j) at
    /// `p·b_rs + j·b_cs`) through [`sgemm`], into a destination that starts at `start(row, j)`.
    #[allow(clippy::too_many_arguments)]
    fn rows_times(
        a: &[f32],
        k: usize,
        (r0, r1): (usize, usize),
        b: &[f32],
        (b_rs, b_cs): (usize, usize),
        n: usize,
        accumulate: bool,
        start: impl Fn(usize, usize) -> f32,
    ) -> Vec<f32> {
        assert!(r1 * k <= a.len() && (k - 1) * b_rs + (n - 1) * b_cs < b.len());
        let mut out: Vec<f32> = (0..(r1 - r0) * n)
            .map(|e| start(r0 + e / n, e % n))
            .collect();
        // SAFETY: the assertion above bounds every index of a and b; out is (r1−r0)×n.
        unsafe {
            sgemm(
                r1 - r0,
                n,
                k,
                out.as_mut_ptr(),
                n,
                accumulate,
                a.as_ptr().add(r0 * k),
                k,
                1,
                b.as_ptr(),
                b_rs,
                b_cs,
            )
        };
        out
    }

    #[test]
    fn sgemm_rows_do_not_depend_on_the_batch() {
        // Shapes of every route the crate has: matrix-vector (one row or column), dot products
        // (outputs of at most 16×16), its small-matrix and cache-model blockings (k past 512),
        // and k ≤ 2.
        for (m, k, n) in [
            (70, 768, 16),
            (9, 1500, 3),
            (5, 100, 1),
            (130, 513, 37),
            (3, 2, 5),
            (65, 4100, 70),
        ] {
            let a = rand(m * k, (m * k) as u64);
            let b = rand(k * n, (k * n) as u64 + 1);
            let run = |r0: usize, r1: usize, accumulate: bool| {
                rows_times(&a, k, (r0, r1), &b, (n, 1), n, accumulate, |_, _| 0.5)
            };
            let all = run(0, m, false);
            let want = reference(&a, &b, m, k, n);
            for (i, (g, w)) in all.iter().zip(&want).enumerate() {
                let tol = 1e-5 * (k as f32).sqrt() * (1.0 + w.abs());
                assert!((g - w).abs() <= tol, "{m}×{k}×{n} [{i}]: {g} vs {w}");
            }
            let acc = run(0, m, true);
            for (x, y) in acc.iter().zip(&all) {
                assert!(
                    (x - (y + 0.5)).abs() <= 1e-5 * (1.0 + y.abs()),
                    "{m}×{k}×{n} accumulate"
                );
            }
            // Every row alone and in uneven sub-batches: the same bits as in the whole batch.
            for (r0, r1) in [
                (0, 1),
                (m - 1, m),
                (m / 3, m),
                (1.min(m - 1), (m / 2).max(2).min(m)),
            ] {
                let part = run(r0, r1, false);
                assert!(
                    part == all[r0 * n..r1 * n],
                    "{m}×{k}×{n}: rows {r0}..{r1} alone differ from the batch"
                );
            }
        }
    }

    /// A few rows against a Linear's weight (both operands along k) take their own route on
    /// CPUs with FMA; each row must still be the bits it is in a batch of many rows (the
    /// crate's matrix route), stored or accumulated, in whole 8-column blocks and the tail.
    #[test]
    fn a_few_rows_are_the_bits_of_a_batch() {
        const ROWS: usize = 70;
        // The destination's start value at (row, column), the same whichever rows share a call.
        let start = |i: usize, j: usize| 0.25 * ((i + 2 * j) % 5) as f32;
        for (k, n) in [
            (3, 5),
            (7, 8),
            (100, 13),
            (513, 37),
            (1100, 300),
            (2048, 17),
        ] {
            let a = rand(ROWS * k, (k * n) as u64);
            let w = rand(n * k, (k * n) as u64 + 7);
            // w is n×k row-major: element (p, j) of the right operand at p + j·k.
            let run = |r0: usize, r1: usize, accumulate: bool| {
                rows_times(&a, k, (r0, r1), &w, (1, k), n, accumulate, start)
            };
            let all = run(0, ROWS, false);
            for i in 0..ROWS {
                for j in 0..n {
                    let want: f64 = (0..k)
                        .map(|p| a[i * k + p] as f64 * w[j * k + p] as f64)
                        .sum();
                    let got = all[i * n + j] as f64;
                    let tol = 1e-5 * (k as f64).sqrt() * (1.0 + want.abs());
                    assert!(
                        (got - want).abs() <= tol,
                        "{k}×{n} [{i}, {j}]: {got} vs {want}"
                    );
                }
            }
            for accumulate in [false, true] {
                let batch = run(0, ROWS, accumulate);
                for m in 1..=FEW_ROWS + 1 {
                    for r0 in [0, 3, ROWS - m] {
                        let part = run(r0, r0 + m, accumulate);
                        let same = part
                            .iter()
                            .zip(&batch[r0 * n..(r0 + m) * n])
                            .all(|(x, y)| x.to_bits() == y.to_bits());
                        assert!(
                            same,
                            "{k}×{n}, rows {r0}..{} alone (accumulate {accumulate}) differ from the batch",
                            r0 + m
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn task_grid_covers_small_and_wide_outputs() {
        assert_eq!(grid(1, 9, 2), (1, 9));
        assert_eq!(grid(1041, 4096, 2), (1041, 256));
        let (mb, nb) = grid(1041, 64, 2);
        assert_eq!(nb, 64);
        assert!((64..1041).contains(&mb));
    }
}
