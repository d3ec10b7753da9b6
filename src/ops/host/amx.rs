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

use crate::ops::shapes::ConvDims;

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
    /// The left (A) layout: a tile line is one row's 32 k-values; else the right (B) one, a
    /// line is a k pair of 16 columns.
    left: bool,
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
            left: false,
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
            let s = kk / 32;
            let (r, at) = if p.left {
                (cc, kk % 32)
            } else {
                ((kk % 32) / 2, 2 * cc + kk % 2)
            };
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
            left: true,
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

/// [`block`] for a row pair whose second tile is all padding (the last pair of a product of
/// `32·i + 16` rows or fewer, e.g. the camera head's one token per frame): the same products on
/// the first tile's accumulators in the same order, so its rows get the same bits, and half
/// the tile work. Rows 16–31 of the `c` block are left as they were.
///
/// # Safety
/// As [`block`].
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn block_half(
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
            asm!("tilezero tmm0", "tilezero tmm1", options(nostack, nomem));
        } else {
            asm!(
                "tileloadd tmm0, [{c0} + {sc}*1]",
                "tileloadd tmm1, [{c1} + {sc}*1]",
                c0 = in(reg) c, c1 = in(reg) c.add(16), sc = in(reg) sc,
                options(nostack, readonly),
            );
        }
        for s in 0..steps {
            let o = s * STEP;
            let (ah, bh) = (a_hi.add(o), b_hi.add(o));
            asm!(
                "tileloadd tmm4, [{a} + {st}*1]",
                "tileloadd tmm6, [{b} + {st}*1]",
                "tdpbf16ps tmm0, tmm4, tmm6",
                "tileloadd tmm7, [{b} + {st}*1 + 1024]",
                "tdpbf16ps tmm1, tmm4, tmm7",
                a = in(reg) ah, b = in(reg) bh, st = in(reg) 64usize, options(nostack, readonly),
            );
            match terms {
                Terms::One => {}
                Terms::SplitA => {
                    asm!(
                        "tileloadd tmm4, [{a} + {st}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        a = in(reg) a_lo.add(o), st = in(reg) 64usize, options(nostack, readonly),
                    );
                }
                Terms::Three => {
                    asm!(
                        "tileloadd tmm6, [{bl} + {st}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tileloadd tmm7, [{bl} + {st}*1 + 1024]",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tileloadd tmm4, [{al} + {st}*1]",
                        "tileloadd tmm6, [{bh} + {st}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tileloadd tmm7, [{bh} + {st}*1 + 1024]",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        bl = in(reg) b_lo.add(o), al = in(reg) a_lo.add(o), bh = in(reg) bh,
                        st = in(reg) 64usize, options(nostack, readonly),
                    );
                }
            }
        }
        asm!(
            "tilestored [{c0} + {sc}*1], tmm0",
            "tilestored [{c1} + {sc}*1], tmm1",
            c0 = in(reg) c, c1 = in(reg) c.add(16), sc = in(reg) sc, options(nostack),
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
                    // A pair whose second tile is all padding takes the half block.
                    let half = i * 32 + TILE >= a.len;
                    for j in j0..j1 {
                        let bo = (j * steps + s0) * STEP;
                        let run = if half { block_half } else { block };
                        run(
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

/// Packs a weight `w` `[m, k]` (row-major f32) as the A operand, for products where the weight
/// is on the left (a convolution's `W · patches`). `keep_lo` keeps the low halves.
pub fn pack_left_weight(w: &[f32], m: usize, k: usize, keep_lo: bool) -> Packed {
    let mut p = None;
    pack_activations(w, m, k, keep_lo, &mut p);
    p.unwrap()
}

/// Packs `p` `[k, n]` (k rows of n values, row stride `ld`) as the B operand into `out`,
/// reusing its lines when they are enough.
fn pack_right_kmajor(
    p: &[f32],
    ld: usize,
    k: usize,
    n: usize,
    with_lo: bool,
    out: &mut Option<Packed>,
) {
    let (pairs, steps) = (n.div_ceil(32), k.div_ceil(32));
    right_slot(out, pairs, steps, n, k, with_lo);
    let o = out.as_mut().unwrap();
    let lo = o.lo.as_mut().filter(|_| with_lo).map(|l| &mut l[..]);
    // SAFETY: AMX CPUs have AVX-512 (BW, VL).
    unsafe { interleave_rows(p, ld, k, n, steps, &mut o.hi, lo) };
}

/// The B layout from k-major rows: each k pair's two rows split into bf16 halves, then
/// interleaved as the tiles' (k, k + 1) pairs; rows past `k` and columns past `n` are zero.
/// One line is 16 columns of two rows: two vector loads, the rounding of [`split`] on 16 lanes
/// at once, and one 64-byte store per half (a scalar version of this was half of a DPT
/// head's convolution time).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
unsafe fn interleave_rows(
    p: &[f32],
    ld: usize,
    k: usize,
    n: usize,
    steps: usize,
    hi: &mut [Line],
    mut lo: Option<&mut [Line]>,
) {
    use std::arch::x86_64::*;
    let groups = n.div_ceil(32) * 2;
    let row = |kk: usize, c0: usize, mask: __mmask16| -> __m512 {
        if kk < k && mask != 0 {
            // SAFETY: the mask covers columns c0.. below n of row kk < k.
            unsafe { _mm512_maskz_loadu_ps(mask, p.as_ptr().add(kk * ld + c0)) }
        } else {
            _mm512_setzero_ps()
        }
    };
    for s in 0..steps {
        for r in 0..TILE {
            let k0 = s * 32 + 2 * r;
            for g in 0..groups {
                let c0 = g * TILE;
                let cols = n.saturating_sub(c0).min(TILE);
                let mask = ((1u32 << cols) - 1) as __mmask16;
                let (va, vb) = (row(k0, c0, mask), row(k0 + 1, c0, mask));
                let line = (g / 2 * steps + s) * STEP + g % 2 * TILE + r;
                // SAFETY: `line` is inside the operand's pairs × steps × STEP lines.
                unsafe { store_pair(va, vb, hi, lo.as_deref_mut(), line) };
            }
        }
    }
}

/// One right-operand line (and its low halves): 16 columns of rows k (`va`) and k + 1
/// (`vb`), split as [`split`] does on 16 lanes at once; lane c holds (k, c) in its low half
/// and (k + 1, c) in its high half.
///
/// # Safety
/// AVX-512 F/BW; `line` indexes `hi` (and `lo`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
unsafe fn store_pair(
    va: std::arch::x86_64::__m512,
    vb: std::arch::x86_64::__m512,
    hi: &mut [Line],
    lo: Option<&mut [Line]>,
    line: usize,
) {
    use std::arch::x86_64::*;
    /// [`bf16`] of 16 lanes, the result in each lane's high half (the low half zero): the
    /// bits of the bf16 value widened back to f32.
    #[inline]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl")]
    fn round(v: __m512) -> __m512i {
        let b = _mm512_castps_si512(v);
        let lsb = _mm512_and_si512(_mm512_srli_epi32::<16>(b), _mm512_set1_epi32(1));
        let r = _mm512_add_epi32(b, _mm512_add_epi32(lsb, _mm512_set1_epi32(0x7fff)));
        let r = _mm512_and_si512(r, _mm512_set1_epi32(0xffff_0000u32 as i32));
        let nan = _mm512_cmp_ps_mask::<_CMP_UNORD_Q>(v, v);
        _mm512_mask_mov_epi32(r, nan, _mm512_set1_epi32(0x7fc0_0000))
    }
    let pack = |a: __m512i, b: __m512i| _mm512_or_si512(_mm512_srli_epi32::<16>(a), b);
    let (ha, hb) = (round(va), round(vb));
    assert!(line < hi.len());
    // SAFETY: checked above; a line is 64 bytes.
    unsafe { _mm512_storeu_si512(hi.as_mut_ptr().add(line) as *mut _, pack(ha, hb)) };
    if let Some(lo) = lo {
        let la = round(_mm512_sub_ps(va, _mm512_castsi512_ps(ha)));
        let lb = round(_mm512_sub_ps(vb, _mm512_castsi512_ps(hb)));
        assert!(line < lo.len());
        // SAFETY: as above.
        unsafe { _mm512_storeu_si512(lo.as_mut_ptr().add(line) as *mut _, pack(la, lb)) };
    }
}

#[cfg(not(target_arch = "x86_64"))]
unsafe fn interleave_rows(
    _p: &[f32],
    _ld: usize,
    _k: usize,
    _n: usize,
    _steps: usize,
    _hi: &mut [Line],
    _lo: Option<&mut [Line]>,
) {
    unreachable!("AMX is x86-64 only")
}

thread_local! {
    static RIGHT_PACK: RefCell<Option<Packed>> = const { RefCell::new(None) };
}

/// `C[m×n] = A·P` for a left operand packed by [`pack_left_weight`] and `p` `[k, n]` (row
/// stride `ld`), on this thread alone (the caller parallelises over its blocks), `finish` as
/// in [`matmul`].
pub fn matmul_left(a: &Packed, p: &[f32], ld: usize, n: usize, precise: bool, finish: &Finish<'_>) {
    let k = a.k;
    debug_assert!(k == 0 || p.len() >= (k - 1) * ld + n);
    product_left(a, precise, finish, |with_lo, slot| {
        pack_right_kmajor(p, ld, k, n, with_lo, slot)
    });
}

/// `C = A·patches` for a convolution whose weight `a` was packed by [`pack_left_weight`]: the
/// patches of output rows `y0..y1` of one image `x` `[ci, h, w]` are gathered straight into
/// the right operand's tile layout (no f32 patch matrix between), on this thread alone.
pub fn conv_left(
    a: &Packed,
    x: &[f32],
    s: ConvDims,
    y0: usize,
    y1: usize,
    precise: bool,
    finish: &Finish<'_>,
) {
    debug_assert_eq!(a.k, s.ci * s.kh * s.kw);
    debug_assert!(x.len() >= s.ci * s.h * s.w);
    product_left(a, precise, finish, |with_lo, slot| {
        pack_patches_right(x, s, y0, y1, with_lo, slot)
    });
}

/// The products of a left operand with a right one that `pack` writes into this thread's
/// reused buffer (`pack(with_lo, slot)`).
fn product_left(
    a: &Packed,
    precise: bool,
    finish: &Finish<'_>,
    pack: impl FnOnce(bool, &mut Option<Packed>),
) {
    assert!(available(), "AMX tiles are not available");
    #[cfg(target_arch = "x86_64")]
    {
        let precise = precise && a.has_lo();
        let terms = if precise { Terms::Three } else { Terms::One };
        let mut slot = RIGHT_PACK.with(|cell| cell.borrow_mut().take());
        pack(precise, &mut slot);
        let b = slot.as_ref().unwrap();
        debug_assert_eq!(a.steps, b.steps);
        for i in (0..a.pairs).step_by(TASK_ROW_PAIRS) {
            for j in (0..b.pairs).step_by(TASK_COL_PAIRS) {
                let rows = i..(i + TASK_ROW_PAIRS).min(a.pairs);
                let cols = j..(j + TASK_COL_PAIRS).min(b.pairs);
                // SAFETY: AMX is available (checked above).
                unsafe { product_block(terms, a, b, rows, cols, finish) };
            }
        }
        RIGHT_PACK.with(|cell| *cell.borrow_mut() = slot);
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (a, precise, finish, pack);
    }
}

/// A right operand of `lines` lines (`pairs` column pairs, `steps` k-steps of a reduction of
/// `k`) in `out`, its buffers reused when they are large enough.
fn right_slot(
    out: &mut Option<Packed>,
    pairs: usize,
    steps: usize,
    len: usize,
    k: usize,
    with_lo: bool,
) {
    let lines = pairs * steps * STEP;
    let fits = out.as_ref().is_some_and(|o| {
        o.hi.len() >= lines && (!with_lo || o.lo.as_ref().is_some_and(|l| l.len() >= lines))
    });
    if !fits {
        *out = Some(Packed {
            hi: zeroed_lines(lines),
            lo: with_lo.then(|| zeroed_lines(lines)),
            pairs,
            steps,
            len,
            k,
            left: false,
        });
    }
    let o = out.as_mut().unwrap();
    (o.pairs, o.steps, o.len, o.k) = (pairs, steps, len, k);
}

/// The patches of output rows `y0..y1` of image `x` `[ci, h, w]` as the right operand: k is
/// (channel, kernel row, kernel column), a column is an output pixel, zeros outside the
/// input (padding) and past the reduction and the pixels.
fn pack_patches_right(
    x: &[f32],
    s: ConvDims,
    y0: usize,
    y1: usize,
    with_lo: bool,
    out: &mut Option<Packed>,
) {
    let np = (y1 - y0) * s.wo;
    let k = s.ci * s.kh * s.kw;
    let (pairs, steps) = (np.div_ceil(32), k.div_ceil(32));
    right_slot(out, pairs, steps, np, k, with_lo);
    let o = out.as_mut().unwrap();
    // For each group of 16 pixels and kernel tap: the offset of each pixel's input value in a
    // channel plane, and which pixels have one (the rest are padding).
    let taps = s.kh * s.kw;
    let groups = pairs * 2;
    let mut offsets = vec![[0i32; TILE]; groups * taps];
    let mut masks = vec![0u16; groups * taps];
    for g in 0..groups {
        for t in 0..taps {
            let (dy, dx) = (t / s.kw, t % s.kw);
            let (mut off, mut mask) = ([0i32; TILE], 0u16);
            for (c, o) in off.iter_mut().enumerate() {
                let p = g * TILE + c;
                if p >= np {
                    continue;
                }
                let (oy, ox) = (y0 + p / s.wo, p % s.wo);
                let iy = (oy * s.stride + dy) as isize - s.padding as isize;
                let ix = (ox * s.stride + dx) as isize - s.padding as isize;
                if (0..s.h as isize).contains(&iy) && (0..s.w as isize).contains(&ix) {
                    *o = (iy as usize * s.w + ix as usize) as i32;
                    mask |= 1 << c;
                }
            }
            offsets[g * taps + t] = off;
            masks[g * taps + t] = mask;
        }
    }
    let lo = o.lo.as_mut().filter(|_| with_lo).map(|l| &mut l[..]);
    // SAFETY: AMX CPUs have AVX-512 (F, BW, VL); every gathered offset lies inside a plane.
    unsafe {
        gather_rows(
            x,
            s.h * s.w,
            k,
            taps,
            steps,
            &offsets,
            &masks,
            &mut o.hi,
            lo,
        )
    };
}

/// [`interleave_rows`] for rows gathered by [`pack_patches_right`]'s offsets: row `kk` is
/// channel `kk / taps`, tap `kk % taps`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
#[allow(clippy::too_many_arguments)]
unsafe fn gather_rows(
    x: &[f32],
    plane: usize,
    k: usize,
    taps: usize,
    steps: usize,
    offsets: &[[i32; TILE]],
    masks: &[u16],
    hi: &mut [Line],
    mut lo: Option<&mut [Line]>,
) {
    use std::arch::x86_64::*;
    let groups = masks.len() / taps;
    let row = |kk: usize, g: usize| -> __m512 {
        if kk >= k {
            return _mm512_setzero_ps();
        }
        let (c, t) = (kk / taps, kk % taps);
        let at = g * taps + t;
        // SAFETY: the offsets of the set lanes lie inside channel c's plane.
        unsafe {
            let idx = _mm512_loadu_si512(offsets[at].as_ptr() as *const _);
            _mm512_mask_i32gather_ps::<4>(
                _mm512_setzero_ps(),
                masks[at],
                idx,
                x.as_ptr().add(c * plane) as *const _,
            )
        }
    };
    for s in 0..steps {
        for r in 0..TILE {
            let k0 = s * 32 + 2 * r;
            for g in 0..groups {
                let (va, vb) = (row(k0, g), row(k0 + 1, g));
                let line = (g / 2 * steps + s) * STEP + g % 2 * TILE + r;
                // SAFETY: `line` is inside the operand's pairs × steps × STEP lines.
                unsafe { store_pair(va, vb, hi, lo.as_deref_mut(), line) };
            }
        }
    }
}

#[cfg(not(target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)]
unsafe fn gather_rows(
    _x: &[f32],
    _plane: usize,
    _k: usize,
    _taps: usize,
    _steps: usize,
    _offsets: &[[i32; TILE]],
    _masks: &[u16],
    _hi: &mut [Line],
    _lo: Option<&mut [Line]>,
) {
    unreachable!("AMX is x86-64 only")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vector B packing equals the scalar [`split`] of every value, lane by lane, with
    /// zeros past k and n: odd sizes, ties in the rounding, NaN, negatives.
    #[test]
    fn right_packing_matches_the_scalar_split() {
        if !available() {
            eprintln!("SKIP: this CPU (or OS) offers no AMX bf16 tiles");
            return;
        }
        let (k, n, ld) = (37usize, 45usize, 50usize);
        let mut p: Vec<f32> = (0..k * ld)
            .map(|i| ((i as f32) * 0.37).sin() * 10f32.powi((i % 7) as i32 - 3))
            .collect();
        p[3] = f32::NAN;
        p[ld + 4] = f32::from_bits(0x3f80_8000); // a tie: rounds to even
        p[2 * ld + 5] = f32::from_bits(0x3f81_8000);
        p[3 * ld + 6] = -0.0;
        let mut out = None;
        // A smaller product first: the reused buffer must be fully rewritten.
        pack_right_kmajor(&p, ld, 5, 7, true, &mut out);
        pack_right_kmajor(&p, ld, k, n, true, &mut out);
        let o = out.unwrap();
        let steps = k.div_ceil(32);
        for c in 0..n.div_ceil(32) * 32 {
            for kk in 0..steps * 32 {
                let (pair, tile, cc) = (c / 32, (c % 32) / TILE, c % TILE);
                let (s, r, at) = (kk / 32, (kk % 32) / 2, 2 * cc + kk % 2);
                let line = (pair * steps + s) * STEP + tile * TILE + r;
                let (h, l) = if kk < k && c < n {
                    split(p[kk * ld + c])
                } else {
                    (0, 0)
                };
                assert_eq!(o.hi[line].0[at], h, "hi of k {kk}, column {c}");
                assert_eq!(
                    o.lo.as_ref().unwrap()[line].0[at],
                    l,
                    "lo of k {kk}, column {c}"
                );
            }
        }
    }
}
