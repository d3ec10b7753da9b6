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

/// `dst[i, j] (+)= Σ_p a[i·a_rs + p·a_cs] · b[p·b_rs + j·b_cs]` for an `m×n` destination with
/// row stride `ldd`.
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
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            ldd as isize,
            accumulate,
            a,
            a_cs as isize,
            a_rs as isize,
            b,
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

    #[test]
    fn task_grid_covers_small_and_wide_outputs() {
        assert_eq!(grid(1, 9, 2), (1, 9));
        assert_eq!(grid(1041, 4096, 2), (1041, 256));
        let (mb, nb) = grid(1041, 64, 2);
        assert_eq!(nb, 64);
        assert!((64..1041).contains(&mb));
    }
}
