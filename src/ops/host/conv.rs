//! Convolutions as GEMMs on packed patches. Output pixels are cut into blocks of whole rows; a
//! task packs its block's patches (`[ci·kh·kw, pixels]`, a few MB, in cache) and multiplies
//! the weight matrix into the output in place. 1×1 convolutions read the input directly, and
//! the transposed convolution (kernel = stride) is one GEMM per block followed by a scatter.

use rayon::prelude::*;

use super::amx;
use super::gemm::{SyncPtr, sgemm, with_scratch};
use crate::ops::shapes::ConvDims;

/// Output pixels per task, at least one whole row.
fn rows_per_block(wo: usize) -> usize {
    (512 / wo.max(1)).max(1)
}

/// One output block: image `img`, output rows `y0..y1`, its input image `xi`.
struct RowBlock<'a> {
    img: usize,
    y0: usize,
    y1: usize,
    xi: &'a [f32],
}

/// Runs `f` on every block of whole output rows of every image, in parallel; the blocks cut
/// each image's output pixels into disjoint column ranges, so each task owns its outputs.
fn for_each_row_block(x: &[f32], s: ConvDims, f: impl Fn(RowBlock<'_>) + Sync) {
    let rb = rows_per_block(s.wo);
    let blocks = s.ho.div_ceil(rb);
    (0..s.n * blocks).into_par_iter().for_each(|t| {
        let (img, blk) = (t / blocks, t % blocks);
        let plane = s.ci * s.h * s.w;
        f(RowBlock {
            img,
            y0: blk * rb,
            y1: ((blk + 1) * rb).min(s.ho),
            xi: &x[img * plane..(img + 1) * plane],
        })
    });
}

/// `out[n, co, ho, wo] = W[co, ci·kh·kw] · patches + b`.
pub fn conv2d(x: &[f32], w: &[f32], b: Option<&[f32]>, s: ConvDims, out: &mut [f32]) {
    let (ho, wo) = (s.ho, s.wo);
    let hw_out = ho * wo;
    let kk = s.ci * s.kh * s.kw;
    let direct = s.kh == 1 && s.kw == 1 && s.stride == 1 && s.padding == 0;
    let dst = SyncPtr(out.as_mut_ptr());
    for_each_row_block(x, s, |RowBlock { img, y0, y1, xi }| {
        let np = (y1 - y0) * wo;
        let p0 = y0 * wo;
        let d = dst;
        // SAFETY: this task writes columns p0..p0+np of every output channel of image `img`.
        let out_ptr = unsafe { d.at(img * s.co * hw_out + p0) };
        if direct {
            // SAFETY: x rows are the ci input planes (stride h·w); columns p0..p0+np exist.
            unsafe {
                sgemm(
                    s.co,
                    np,
                    s.ci,
                    out_ptr,
                    hw_out,
                    false,
                    w.as_ptr(),
                    kk,
                    1,
                    xi.as_ptr().add(p0),
                    s.h * s.w,
                    1,
                );
            }
        } else {
            with_scratch(|col| {
                col.resize(kk * np, 0.0);
                pack_patches(xi, s, wo, y0, y1, col);
                // SAFETY: col is kk×np; the weight is co×kk.
                unsafe {
                    sgemm(
                        s.co,
                        np,
                        kk,
                        out_ptr,
                        hw_out,
                        false,
                        w.as_ptr(),
                        kk,
                        1,
                        col.as_ptr(),
                        np,
                        1,
                    );
                }
            });
        }
        if let Some(b) = b {
            for (o, &bo) in b.iter().enumerate() {
                // SAFETY: as above, one channel's segment of this block.
                let seg = unsafe { std::slice::from_raw_parts_mut(out_ptr.add(o * hw_out), np) };
                seg.iter_mut().for_each(|v| *v += bo);
            }
        }
    });
}

/// [`conv2d`] on AMX tiles with the weight `[co, ci·kh·kw]` packed by
/// [`amx::pack_left_weight`]; `precise` asks for the bf16x3 sum.
pub fn conv2d_amx(
    x: &[f32],
    w: &amx::Packed,
    b: Option<&[f32]>,
    s: ConvDims,
    precise: bool,
    out: &mut [f32],
) {
    let hw_out = s.ho * s.wo;
    let direct = s.kh == 1 && s.kw == 1 && s.stride == 1 && s.padding == 0;
    let dst = SyncPtr(out.as_mut_ptr());
    for_each_row_block(x, s, |RowBlock { img, y0, y1, xi }| {
        let np = (y1 - y0) * s.wo;
        let p0 = y0 * s.wo;
        let finish = |r0: usize, c0: usize, rows: usize, cols: usize, block: &[f32], ld: usize| {
            let d = dst;
            for i in 0..rows {
                let o = r0 + i;
                // SAFETY: this task writes columns p0..p0+np of every output channel of image
                // `img`; the block covers channels r0.. and columns c0.. of them.
                let seg = unsafe {
                    std::slice::from_raw_parts_mut(d.at((img * s.co + o) * hw_out + p0 + c0), cols)
                };
                seg.copy_from_slice(&block[i * ld..i * ld + cols]);
                if let Some(b) = b {
                    seg.iter_mut().for_each(|v| *v += b[o]);
                }
            }
        };
        if direct {
            amx::matmul_left(w, &xi[p0..], s.h * s.w, np, precise, &finish);
        } else {
            amx::conv_left(w, xi, s, y0, y1, precise, &finish);
        }
    });
}

/// Patches of output rows `y0..y1` as `[ci·kh·kw, (y1−y0)·wo]`, zeros outside the input.
fn pack_patches(x: &[f32], s: ConvDims, wo: usize, y0: usize, y1: usize, col: &mut [f32]) {
    let np = (y1 - y0) * wo;
    let pad = s.padding as isize;
    for c in 0..s.ci {
        let plane = &x[c * s.h * s.w..(c + 1) * s.h * s.w];
        for dy in 0..s.kh {
            for dx in 0..s.kw {
                let r = (c * s.kh + dy) * s.kw + dx;
                let dst = &mut col[r * np..(r + 1) * np];
                for oy in y0..y1 {
                    let seg = &mut dst[(oy - y0) * wo..(oy - y0 + 1) * wo];
                    let iy = (oy * s.stride + dy) as isize - pad;
                    if iy < 0 || iy >= s.h as isize {
                        seg.fill(0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * s.w..(iy as usize + 1) * s.w];
                    // Output columns whose input column lies inside the row.
                    let first = (pad - dx as isize).max(0) as usize;
                    let first = first.div_ceil(s.stride).min(wo);
                    let last = ((s.w as isize + pad - dx as isize - 1).max(-1) + 1) as usize;
                    let last = last.div_ceil(s.stride).min(wo).max(first);
                    seg[..first].fill(0.0);
                    seg[last..].fill(0.0);
                    let ix0 = (first * s.stride + dx) as isize - pad;
                    if s.stride == 1 {
                        let ix0 = ix0 as usize;
                        seg[first..last].copy_from_slice(&src[ix0..ix0 + (last - first)]);
                    } else {
                        for (j, v) in seg[first..last].iter_mut().enumerate() {
                            *v = src[ix0 as usize + j * s.stride];
                        }
                    }
                }
            }
        }
    }
}

/// ConvTranspose2d with kernel = stride = `k`, no padding: weight `[ci, co, k, k]`.
#[allow(clippy::too_many_arguments)]
pub fn conv_transpose2d(
    x: &[f32],
    w: &[f32],
    b: Option<&[f32]>,
    n: usize,
    ci: usize,
    h: usize,
    wd: usize,
    co: usize,
    k: usize,
    out: &mut [f32],
) {
    let (ho, wo) = (h * k, wd * k);
    let rows = co * k * k;
    let rb = rows_per_block(wd);
    let blocks = h.div_ceil(rb);
    let dst = SyncPtr(out.as_mut_ptr());
    (0..n * blocks).into_par_iter().for_each(|t| {
        let (img, blk) = (t / blocks, t % blocks);
        let (y0, y1) = (blk * rb, ((blk + 1) * rb).min(h));
        let np = (y1 - y0) * wd;
        let xi = &x[img * ci * h * wd..(img + 1) * ci * h * wd];
        with_scratch(|y| {
            y.resize(rows * np, 0.0);
            // Y[(o, dy, dx), p] = Σ_i W[i, (o, dy, dx)] · X[i, p]: the weight read transposed.
            // SAFETY: W is ci×rows, X's block is ci×np with row stride h·wd, Y is rows×np.
            unsafe {
                sgemm(
                    rows,
                    np,
                    ci,
                    y.as_mut_ptr(),
                    np,
                    false,
                    w.as_ptr(),
                    1,
                    rows,
                    xi.as_ptr().add(y0 * wd),
                    h * wd,
                    1,
                );
            }
            let d = dst;
            for o in 0..co {
                let bo = b.map_or(0.0, |b| b[o]);
                for dy in 0..k {
                    for dx in 0..k {
                        let r = (o * k + dy) * k + dx;
                        let src = &y[r * np..(r + 1) * np];
                        for yy in y0..y1 {
                            let oy = yy * k + dy;
                            // SAFETY: output row oy of channel o belongs to this block's rows.
                            let orow = unsafe {
                                std::slice::from_raw_parts_mut(
                                    d.at(((img * co + o) * ho + oy) * wo),
                                    wo,
                                )
                            };
                            let s = &src[(yy - y0) * wd..(yy - y0 + 1) * wd];
                            for (xx, &v) in s.iter().enumerate() {
                                orow[xx * k + dx] = v + bo;
                            }
                        }
                    }
                }
            }
        });
    });
}
