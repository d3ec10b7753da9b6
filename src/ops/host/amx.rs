//! Linear layers on Intel AMX tiles: bf16 products accumulated in f32 by `TDPBF16PS`, about
//! 16× the FMA throughput of AVX-512 f32 on one core (3.1 TFLOP/s measured on a Sapphire Rapids
//! core against 150–160 GFLOP/s for f32 `gemm`).
//!
//! f32 accuracy is kept by splitting each f32 into two bf16 values, `x ≈ hi + lo` (16 of f32's
//! 24 significand bits), and summing three products, `hi·hi + hi·lo + lo·hi`: the dropped
//! `lo·lo` term and the split's remainder are each below 2⁻¹⁶ of the product, so a product
//! keeps about 16 bits where bf16 alone keeps 8. This is PyTorch's "bf16x3" matmul precision.
//! bf16 weights are exact in bf16 and need only `hi·w + lo·w`.
//!
//! Both operands are packed once into the tile layout: 64-byte aligned lines, each tile's 16
//! lines contiguous (a strided tile load that crosses cache lines or hits few L1 sets costs
//! several times a contiguous one), two tiles side by side per k-step of 32. Weights are
//! packed on first use and kept; activations are packed per call, a small share of the work.
//!
//! The kernel holds a 32×32 output block in four tiles (the four accumulators, two A tiles and
//! two B tiles fill the eight registers) and interleaves loads and products: tiles are not
//! renamed, so a load into a tile the previous product still reads stalls until it finishes.
//! Output blocks of 512 rows × 256 columns are tasks; inside a task the k range is walked in
//! slabs of 8 k-steps so one row pair's A slab (32 KiB) stays in L1 while it meets every column
//! pair, and the task's f32 accumulators (512 KiB) and both slabs stay in L2. Memory here
//! streams at 10–18 GB/s a core, so a slab must carry as much work as L2 allows: the task's
//! products grow with rows × columns, its slab bytes with rows + columns.

use std::cell::RefCell;
use std::sync::OnceLock;

use rayon::prelude::*;

/// One 64-byte line: 32 bf16 values.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
pub struct Line(pub [u16; 32]);

/// Lines per tile (16 rows of 64 bytes).
const TILE: usize = 16;
/// Lines per k-step of a pair of tiles.
const STEP: usize = 2 * TILE;
/// Row pairs (of 32 rows) per task.
const TASK_ROW_PAIRS: usize = 16;
/// Column pairs (of 32 columns) per task.
const TASK_COL_PAIRS: usize = 8;
/// k-steps (of 32) per slab.
const SLAB: usize = 8;

/// Whether this CPU and kernel let the process use AMX bf16 tiles. Asks Linux for the tile
/// state once (`arch_prctl(ARCH_REQ_XCOMP_PERM)`); any refusal means no.
pub fn available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(detect)
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn detect() -> bool {
    use std::arch::x86_64::{__cpuid_count, _xgetbv};
    if __cpuid_count(0, 0).eax < 7 {
        return false;
    }
    let leaf7 = __cpuid_count(7, 0);
    let amx_bf16 = leaf7.edx & (1 << 22) != 0;
    let amx_tile = leaf7.edx & (1 << 24) != 0;
    let osxsave = __cpuid_count(1, 0).ecx & (1 << 27) != 0;
    if !(amx_bf16 && amx_tile && osxsave) {
        return false;
    }
    // SAFETY: OSXSAVE is set, so XGETBV is enabled.
    let xcr0 = unsafe { _xgetbv(0) };
    if xcr0 & (0b11 << 17) != 0b11 << 17 {
        return false;
    }
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: a plain system call with integer arguments.
    let r = unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        )
    };
    r == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn detect() -> bool {
    false
}

/// bf16 nearest to `x` (ties to even); NaN stays NaN.
#[inline(always)]
fn bf16(x: f32) -> u16 {
    let b = x.to_bits();
    let rounded = (b.wrapping_add(0x7fff + ((b >> 16) & 1)) >> 16) as u16;
    if x.is_nan() { 0x7fc0 } else { rounded }
}

#[inline(always)]
fn widen(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

/// `(hi, lo)` with `hi + lo` the nearest 16-significant-bit value to `x`.
#[inline(always)]
fn split(x: f32) -> (u16, u16) {
    let hi = bf16(x);
    (hi, bf16(x - widen(hi)))
}

/// An operand in tile layout: `[pair][k-step][tile 0 | tile 1]`, 16 lines per tile.
pub struct Packed {
    hi: Vec<Line>,
    /// The low halves, when the operand keeps 16 bits.
    lo: Option<Vec<Line>>,
    /// Pairs of 32 rows (A) or columns (B).
    pairs: usize,
    /// k-steps of 32.
    steps: usize,
    /// Rows (A) or columns (B), and the reduction length, before padding.
    pub len: usize,
    pub k: usize,
}

/// `lines` zeroed lines, backed by huge pages where the kernel allows: the products walk
/// operands of tens of megabytes, and with 4 KiB pages the TLB misses cost more than the loads.
fn zeroed_lines(lines: usize) -> Vec<Line> {
    if lines == 0 {
        return Vec::new();
    }
    let layout = std::alloc::Layout::array::<Line>(lines).expect("packed operand size");
    // SAFETY: the layout is non-zero; all-zero bytes are a valid `Line`; the Vec takes the
    // allocation with the same layout (capacity = length = `lines`).
    unsafe {
        let p = std::alloc::alloc_zeroed(layout) as *mut Line;
        if p.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        super::pool::advise_huge_pages(p as usize, lines * 64);
        Vec::from_raw_parts(p, lines, lines)
    }
}

impl Packed {
    fn zeroed(len: usize, k: usize, with_lo: bool) -> Packed {
        let pairs = len.div_ceil(32);
        let steps = k.div_ceil(32);
        let lines = pairs * steps * STEP;
        Packed {
            hi: zeroed_lines(lines),
            lo: with_lo.then(|| zeroed_lines(lines)),
            pairs,
            steps,
            len,
            k,
        }
    }

    /// Bytes held.
    pub fn bytes(&self) -> u64 {
        let lines = self.hi.len() + self.lo.as_ref().map_or(0, Vec::len);
        64 * lines as u64
    }

    pub fn has_lo(&self) -> bool {
        self.lo.is_some()
    }
}

/// A raw pointer to lines that tasks fill in disjoint parts.
#[derive(Clone, Copy)]
struct LinesPtr(*mut Line);
// SAFETY: every user writes disjoint lines and joins before the buffer is read.
unsafe impl Send for LinesPtr {}
unsafe impl Sync for LinesPtr {}

/// Packs the weight `w` `[n, k]` (rows `c0..c1` given by `rows(c0, c1)` as f32) as the B
/// operand. `keep_lo` keeps the low halves (f32 weights); bf16 weights are exact without.
pub fn pack_weight(
    n: usize,
    k: usize,
    keep_lo: bool,
    rows: &(dyn Fn(usize, usize) -> Vec<f32> + Sync),
) -> Packed {
    let mut p = Packed::zeroed(n, k, keep_lo);
    let (steps, hi, lo) = (
        p.steps,
        LinesPtr(p.hi.as_mut_ptr()),
        p.lo.as_mut().map(|l| LinesPtr(l.as_mut_ptr())),
    );
    (0..p.pairs).into_par_iter().for_each(|pair| {
        let c0 = pair * 32;
        let c1 = (c0 + 32).min(n);
        let vals = rows(c0, c1);
        let (hi, lo) = (hi, lo);
        for (ci, col) in vals.chunks_exact(k).enumerate() {
            let (tile, c) = (ci / TILE, ci % TILE);
            for s in 0..steps {
                let base = (pair * steps + s) * STEP + tile * TILE;
                for r in 0..TILE {
                    for e in 0..2 {
                        let kk = s * 32 + 2 * r + e;
                        if kk >= k {
                            continue;
                        }
                        let (h, l) = split(col[kk]);
                        // SAFETY: `base + r` is inside this pair's lines, which only this
                        // task writes.
                        unsafe {
                            (*hi.0.add(base + r)).0[2 * c + e] = h;
                            if let Some(lo) = lo {
                                (*lo.0.add(base + r)).0[2 * c + e] = l;
                            }
                        }
                    }
                }
            }
        }
    });
    p
}

/// Rows `c0..c1` of the packed weight back as f32 (`hi + lo`: within 2⁻¹⁷ of each original
/// value, exact for bf16 weights), for the few products that do not run on tiles.
pub fn unpack_rows(p: &Packed, c0: usize, c1: usize, out: &mut [f32]) {
    let k = p.k;
    debug_assert_eq!(out.len(), (c1 - c0) * k);
    for (ci, col) in out.chunks_exact_mut(k).enumerate() {
        let c = c0 + ci;
        let (pair, tile, cc) = (c / 32, (c % 32) / TILE, c % TILE);
        for (kk, v) in col.iter_mut().enumerate() {
            let (s, r, at) = (kk / 32, (kk % 32) / 2, 2 * cc + kk % 2);
            let line = (pair * p.steps + s) * STEP + tile * TILE + r;
            *v = widen(p.hi[line].0[at]) + p.lo.as_ref().map_or(0.0, |lo| widen(lo[line].0[at]));
        }
    }
}

thread_local! {
    static A_PACK: RefCell<Option<Packed>> = const { RefCell::new(None) };
    static C_SCRATCH: RefCell<Vec<CLine>> = const { RefCell::new(Vec::new()) };
}

/// 16 f32 accumulators, 64-byte aligned.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
struct CLine([f32; 16]);

/// Packs activations `x` `[m, k]` as the A operand into `p`, reusing its lines when they are
/// enough (every line in use is rewritten, padding included, so nothing needs zeroing): a
/// transformer block alternates k = 1024 and 4096, and a fresh buffer per call cost 5% of a
/// forward in page faults.
fn pack_activations(x: &[f32], m: usize, k: usize, with_lo: bool, p: &mut Option<Packed>) {
    let (pairs, steps) = (m.div_ceil(32), k.div_ceil(32));
    let lines = pairs * steps * STEP;
    let fits = p.as_ref().is_some_and(|p| {
        p.hi.len() >= lines && (!with_lo || p.lo.as_ref().is_some_and(|l| l.len() >= lines))
    });
    if !fits {
        let old = p.as_ref().map_or(0, |p| p.hi.len());
        let grown = lines.max(old);
        *p = Some(Packed {
            hi: zeroed_lines(grown),
            lo: with_lo.then(|| zeroed_lines(grown)),
            pairs,
            steps,
            len: m,
            k,
        });
    }
    let p = p.as_mut().unwrap();
    (p.pairs, p.steps, p.len, p.k) = (pairs, steps, m, k);
    let hi = LinesPtr(p.hi.as_mut_ptr());
    let lo =
        p.lo.as_mut()
            .filter(|_| with_lo)
            .map(|l| LinesPtr(l.as_mut_ptr()));
    (0..pairs * 2).into_par_iter().for_each(|tile_row| {
        let (hi, lo) = (hi, lo);
        let (pair, tile) = (tile_row / 2, tile_row % 2);
        for r in 0..TILE {
            let row = pair * 32 + tile * TILE + r;
            for s in 0..steps {
                let line = (pair * steps + s) * STEP + tile * TILE + r;
                let k0 = s * 32;
                let n = if row < m {
                    k.saturating_sub(k0).min(32)
                } else {
                    0
                };
                let src = if n > 0 {
                    &x[row * k + k0..row * k + k0 + n]
                } else {
                    &[][..]
                };
                // SAFETY: each line belongs to one (pair, tile, row) and so to one task; AMX
                // CPUs have AVX-512 (BW, VL).
                unsafe {
                    split_line(
                        src,
                        &mut (*hi.0.add(line)).0,
                        lo.map(|lo| &mut (*lo.0.add(line)).0),
                    );
                }
            }
        }
    });
}

/// One line of A: `src` (up to 32 values, zero past its end) as bf16 halves.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
unsafe fn split_line(src: &[f32], h: &mut [u16; 32], l: Option<&mut [u16; 32]>) {
    let mut v = [0f32; 32];
    v[..src.len()].copy_from_slice(src);
    match l {
        Some(l) => {
            for ((hv, lv), &x) in h.iter_mut().zip(l.iter_mut()).zip(&v) {
                (*hv, *lv) = split(x);
            }
        }
        None => {
            for (hv, &x) in h.iter_mut().zip(&v) {
                *hv = bf16(x);
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn split_line(_src: &[f32], _h: &mut [u16; 32], _l: Option<&mut [u16; 32]>) {
    unreachable!("AMX is x86-64 only")
}

#[repr(C, align(64))]
struct TileConfig {
    palette: u8,
    start_row: u8,
    reserved: [u8; 14],
    colsb: [u16; 16],
    rows: [u8; 16],
}

/// Loads the tile shapes (eight tiles of 16 rows × 64 bytes) for this thread.
#[cfg(target_arch = "x86_64")]
unsafe fn configure_tiles() {
    let mut c = TileConfig {
        palette: 1,
        start_row: 0,
        reserved: [0; 14],
        colsb: [0; 16],
        rows: [0; 16],
    };
    for t in 0..8 {
        c.colsb[t] = 64;
        c.rows[t] = TILE as u8;
    }
    // SAFETY: the caller checked `available()`; the config is 64 bytes and aligned.
    unsafe { std::arch::asm!("ldtilecfg [{}]", in(reg) &c, options(nostack)) };
}

/// Returns the tiles to their initial state, so a context switch saves no tile data.
#[cfg(target_arch = "x86_64")]
unsafe fn release_tiles() {
    unsafe { std::arch::asm!("tilerelease", options(nostack, nomem)) };
}

/// Which products a block sums.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Terms {
    /// `hi·hi`: bf16 precision.
    One,
    /// `(hi + lo)·w`: exact bf16 weights.
    SplitA,
    /// `hi·hi + hi·lo + lo·hi`.
    Three,
}

/// Accumulates `C[32×32] (+)= A(pair i)·B(pair j)ᵀ` over k-steps `s0..s1` into `c` (row
/// stride `ldc` floats).
///
/// # Safety
/// AMX is available and configured on this thread; the pointers cover the pairs' lines and a
/// 32×32 block of `c`.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn block(
    terms: Terms,
    a_hi: *const Line,
    a_lo: *const Line,
    b_hi: *const Line,
    b_lo: *const Line,
    steps: usize,
    c: *mut f32,
    ldc: usize,
    first: bool,
) {
    use std::arch::asm;
    let sc = ldc * 4;
    unsafe {
        if first {
            asm!(
                "tilezero tmm0",
                "tilezero tmm1",
                "tilezero tmm2",
                "tilezero tmm3",
                options(nostack, nomem)
            );
        } else {
            asm!(
                "tileloadd tmm0, [{c0} + {sc}*1]",
                "tileloadd tmm1, [{c1} + {sc}*1]",
                "tileloadd tmm2, [{c2} + {sc}*1]",
                "tileloadd tmm3, [{c3} + {sc}*1]",
                c0 = in(reg) c, c1 = in(reg) c.add(16), c2 = in(reg) c.add(16 * ldc),
                c3 = in(reg) c.add(16 * ldc + 16), sc = in(reg) sc, options(nostack, readonly),
            );
        }
        for s in 0..steps {
            let o = s * STEP;
            let (ah, bh) = (a_hi.add(o), b_hi.add(o));
            // hi·hi: each A tile meets both B tiles, loads interleaved with the products.
            asm!(
                "tileloadd tmm4, [{a} + {st}*1]",
                "tileloadd tmm6, [{b} + {st}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tileloadd tmm7, [{b} + {st}*1 + 1024]",
                "tdpbf16ps tmm1, tmm4, tmm7",
                "tileloadd tmm5, [{a} + {st}*1 + 1024]",
                "tdpbf16ps tmm2, tmm5, tmm6",
                "tdpbf16ps tmm3, tmm5, tmm7",
                a = in(reg) ah, b = in(reg) bh, st = in(reg) 64usize, options(nostack, readonly),
            );
            match terms {
                Terms::One => {}
                Terms::SplitA => {
                    // lo·w, with w still in tmm6 / tmm7.
                    asm!(
                        "tileloadd tmm4, [{a} + {st}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tileloadd tmm5, [{a} + {st}*1 + 1024]",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        a = in(reg) a_lo.add(o), st = in(reg) 64usize, options(nostack, readonly),
                    );
                }
                Terms::Three => {
                    // hi·lo with A's hi still in tmm4 / tmm5, then lo·hi.
                    asm!(
                        "tileloadd tmm6, [{bl} + {st}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tileloadd tmm7, [{bl} + {st}*1 + 1024]",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        "tileloadd tmm4, [{al} + {st}*1]",
                        "tileloadd tmm6, [{bh} + {st}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tileloadd tmm7, [{bh} + {st}*1 + 1024]",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tileloadd tmm5, [{al} + {st}*1 + 1024]",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        bl = in(reg) b_lo.add(o), al = in(reg) a_lo.add(o), bh = in(reg) bh,
                        st = in(reg) 64usize, options(nostack, readonly),
                    );
                }
            }
        }
        asm!(
            "tilestored [{c0} + {sc}*1], tmm0",
            "tilestored [{c1} + {sc}*1], tmm1",
            "tilestored [{c2} + {sc}*1], tmm2",
            "tilestored [{c3} + {sc}*1], tmm3",
            c0 = in(reg) c, c1 = in(reg) c.add(16), c2 = in(reg) c.add(16 * ldc),
            c3 = in(reg) c.add(16 * ldc + 16), sc = in(reg) sc, options(nostack),
        );
    }
}

/// Moves a finished block out: `(first row, first column, rows, columns, block, row stride)`.
pub type Finish<'a> = dyn Fn(usize, usize, usize, usize, &[f32], usize) + Sync + 'a;

/// `out[m×n] = finish(r0, c0, block)` of `x[m×k]·Wᵀ` with `w` packed by [`pack_weight`]:
/// the products of each output block of at most 512 rows × 256 columns land in a per-thread
/// f32 block of row stride `ld`, and `finish(r0, c0, rows, cols, block, ld)` moves them out
/// (adding the epilogue) while they are in cache. `three` asks for the three-product sum when
/// the weight kept its low halves (else `hi·hi`, or `(hi + lo)·w` for exact bf16 weights).
///
/// Must run inside the thread pool the work should use; panics when AMX is unavailable.
pub fn matmul(x: &[f32], m: usize, k: usize, w: &Packed, precise: bool, finish: &Finish<'_>) {
    assert!(available(), "AMX tiles are not available");
    assert_eq!(w.k, k, "packed weight has k = {}, activations {k}", w.k);
    debug_assert_eq!(x.len(), m * k);
    #[cfg(target_arch = "x86_64")]
    {
        let terms = match (precise, w.has_lo()) {
            (false, _) => Terms::One,
            (true, false) => Terms::SplitA,
            (true, true) => Terms::Three,
        };
        // Taken out of the cell, not borrowed: a thread waiting on the parallel loops below may
        // run another caller's product.
        let mut slot = A_PACK.with(|cell| cell.borrow_mut().take());
        {
            pack_activations(x, m, k, terms != Terms::One, &mut slot);
            let a = slot.as_ref().unwrap();
            let row_tasks = a.pairs.div_ceil(TASK_ROW_PAIRS);
            let col_tasks = w.pairs.div_ceil(TASK_COL_PAIRS);
            (0..row_tasks * col_tasks).into_par_iter().for_each(|t| {
                let (ti, tj) = (t / col_tasks, t % col_tasks);
                let rows = ti * TASK_ROW_PAIRS..((ti + 1) * TASK_ROW_PAIRS).min(a.pairs);
                let cols = tj * TASK_COL_PAIRS..((tj + 1) * TASK_COL_PAIRS).min(w.pairs);
                // SAFETY: AMX is available (checked above).
                unsafe { product_block(terms, a, w, rows, cols, finish) };
            });
        }
        A_PACK.with(|cell| *cell.borrow_mut() = slot);
    }
}

/// `C = A·Bᵀ` for row pairs `rows` of `a` and column pairs `cols` of `b`, into this thread's
/// accumulator block, then `finish` on it. No parallel loop inside: the tile state and the
/// scratch are this thread's.
///
/// # Safety
/// AMX is available; `a` and `b` share their k-steps.
#[cfg(target_arch = "x86_64")]
unsafe fn product_block(
    terms: Terms,
    a: &Packed,
    b: &Packed,
    rows: std::ops::Range<usize>,
    cols: std::ops::Range<usize>,
    finish: &Finish<'_>,
) {
    debug_assert_eq!(a.steps, b.steps);
    let steps = a.steps;
    let (i0, i1, j0, j1) = (rows.start, rows.end, cols.start, cols.end);
    let a_hi = a.hi.as_ptr();
    let a_lo = a.lo.as_ref().map_or(a_hi, |l| l.as_ptr());
    let b_hi = b.hi.as_ptr();
    let b_lo = b.lo.as_ref().map_or(b_hi, |l| l.as_ptr());
    let ld = (j1 - j0) * 32;
    C_SCRATCH.with(|cs| {
        let mut cs = cs.borrow_mut();
        let need = (i1 - i0) * 32 * ld / 16;
        if cs.len() < need {
            cs.resize(need, CLine([0.0; 16]));
        }
        let c = cs.as_mut_ptr() as *mut f32;
        // SAFETY: every pointer stays inside the packed operands (pairs × steps × STEP lines)
        // and the scratch block; the caller guarantees AMX.
        unsafe {
            configure_tiles();
            for s0 in (0..steps).step_by(SLAB) {
                let ns = SLAB.min(steps - s0);
                for i in i0..i1 {
                    let ao = (i * steps + s0) * STEP;
                    for j in j0..j1 {
                        let bo = (j * steps + s0) * STEP;
                        block(
                            terms,
                            a_hi.add(ao),
                            a_lo.add(ao),
                            b_hi.add(bo),
                            b_lo.add(bo),
                            ns,
                            c.add((i - i0) * 32 * ld + (j - j0) * 32),
                            ld,
                            s0 == 0,
                        );
                    }
                }
            }
            release_tiles();
        }
        let r0 = i0 * 32;
        let c0 = j0 * 32;
        let nr = (i1 * 32).min(a.len) - r0;
        let nc = (j1 * 32).min(b.len) - c0;
        // SAFETY: the scratch holds `need × 16` initialised floats.
        let block = unsafe { std::slice::from_raw_parts(c, need * 16) };
        finish(r0, c0, nr, nc, block, ld);
    });
}
