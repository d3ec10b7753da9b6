//! Multi-head attention as blocked online softmax (the FlashAttention recurrence): for each
//! block of 256 queries, key blocks of at most 1024 are scored with one small GEMM, the running
//! max and sum are updated, and `P·V` accumulates into the block's output. No `L×L` matrix is
//! ever held, so global attention over many frames needs memory linear in the tokens.

use std::sync::Arc;

use rayon::prelude::*;

use super::gemm::{SyncPtr, sgemm, with_scratch};
use super::pool::BufferPool;
use super::simd;
use crate::ops::Rope;

/// LayerNorm parameters for q and k (the aggregator's qk-norm), as f32 slices.
pub struct QkNormRef<'a> {
    pub q_weight: &'a [f32],
    pub q_bias: &'a [f32],
    pub k_weight: &'a [f32],
    pub k_bias: &'a [f32],
    pub eps: f32,
}

/// Queries per task and the most keys scored at once: 256×1024 scores (1 MiB) stay in L2. A
/// sweep of 32–256 × 256–2048 on L = 1041 / 4164 (one core, while another build shared the
/// machine) ranged 44–92 GFLOP/s, this corner at the top; most corners were within 10% of it.
const QUERY_BLOCK: usize = 256;
const MAX_KEY_BLOCK: usize = 1024;

/// cos / sin of VGGT's 2-D RoPE per distinct position: `[P][2][d/4]` (row half, column half),
/// angles rounded to f32 before the sine as the reference does.
fn rope_table(rope: &Rope, d: usize) -> (Vec<f32>, Vec<f32>) {
    let half = d / 2;
    let quarter = half / 2;
    let mut cos = Vec::with_capacity(rope.positions.len() * half);
    let mut sin = Vec::with_capacity(rope.positions.len() * half);
    for &[row, col] in &rope.positions {
        for p in [row, col] {
            for k in 0..quarter {
                let inv_freq = 1.0 / (rope.base as f64).powf(2.0 * k as f64 / half as f64);
                let theta = (p as f64 * inv_freq) as f32;
                let (s, c) = theta.sin_cos();
                cos.push(c);
                sin.push(s);
            }
        }
    }
    (cos, sin)
}

/// Rotates one head vector with the table row for its position.
fn rope_apply(v: &mut [f32], cos: &[f32], sin: &[f32]) {
    let half = v.len() / 2;
    let quarter = half / 2;
    for h in 0..2 {
        let s = &mut v[h * half..(h + 1) * half];
        let (c, sn) = (
            &cos[h * quarter..(h + 1) * quarter],
            &sin[h * quarter..(h + 1) * quarter],
        );
        for k in 0..quarter {
            let a = s[k];
            let b = s[k + quarter];
            s[k] = a * c[k] - b * sn[k];
            s[k + quarter] = b * c[k] + a * sn[k];
        }
    }
}

/// `qkv` `[bsz, l, 3·heads·d]` → `out` `[bsz, l, heads·d]`.
#[allow(clippy::too_many_arguments)]
pub fn attention(
    qkv: &[f32],
    bsz: usize,
    l: usize,
    heads: usize,
    d: usize,
    qk: Option<&QkNormRef<'_>>,
    rope: Option<&Rope>,
    out: &mut [f32],
    bufs: &Arc<BufferPool>,
) {
    let c = heads * d;
    let c3 = 3 * c;
    let per_head = l * d;
    let n_bh = bsz * heads;
    let table = rope.map(|r| rope_table(r, d));
    let scale = 1.0 / (d as f32).sqrt();
    // Heads gathered into contiguous [bsz·heads][l][d] planes: q normed, rotated and scaled,
    // k normed and rotated, v as is.
    let mut q = bufs.take(n_bh * per_head);
    let mut k = bufs.take(n_bh * per_head);
    let mut v = bufs.take(n_bh * per_head);
    q.data
        .par_chunks_mut(per_head)
        .zip(k.data.par_chunks_mut(per_head))
        .zip(v.data.par_chunks_mut(per_head))
        .enumerate()
        .for_each(|(bh, ((qp, kp), vp))| {
            let (bi, h) = (bh / heads, bh % heads);
            let mut tmp = vec![0f32; d];
            for i in 0..l {
                let row = &qkv[(bi * l + i) * c3..(bi * l + i + 1) * c3];
                let (qr, kr, vr) = (
                    &mut qp[i * d..(i + 1) * d],
                    &mut kp[i * d..(i + 1) * d],
                    &mut vp[i * d..(i + 1) * d],
                );
                qr.copy_from_slice(&row[h * d..(h + 1) * d]);
                kr.copy_from_slice(&row[c + h * d..c + (h + 1) * d]);
                vr.copy_from_slice(&row[2 * c + h * d..2 * c + (h + 1) * d]);
                if let Some(n) = qk {
                    simd::layer_norm_row(qr, Some(n.q_weight), Some(n.q_bias), n.eps, &mut tmp);
                    qr.copy_from_slice(&tmp);
                    simd::layer_norm_row(kr, Some(n.k_weight), Some(n.k_bias), n.eps, &mut tmp);
                    kr.copy_from_slice(&tmp);
                }
                if let (Some((cos, sin)), Some(r)) = (&table, rope) {
                    let p = i % r.positions.len();
                    let (cs, sn) = (
                        &cos[p * d / 2..(p + 1) * d / 2],
                        &sin[p * d / 2..(p + 1) * d / 2],
                    );
                    rope_apply(qr, cs, sn);
                    rope_apply(kr, cs, sn);
                }
                simd::scale(qr, scale);
            }
        });
    let n_kb = l.div_ceil(MAX_KEY_BLOCK).max(1);
    let qbs = QUERY_BLOCK;
    let kb = l.div_ceil(n_kb).max(1);
    let n_qb = l.div_ceil(qbs);
    let dst = SyncPtr(out.as_mut_ptr());
    let (q, k, v) = (&q.data, &k.data, &v.data);
    (0..n_bh * n_qb).into_par_iter().for_each(|t| {
        let (bh, qb) = (t / n_qb, t % n_qb);
        let (bi, h) = (bh / heads, bh % heads);
        let q0 = qb * qbs;
        let nq = qbs.min(l - q0);
        let base = bh * per_head;
        with_scratch(|scratch| {
            scratch.resize(nq * kb + nq * d, 0.0);
            let (s, o) = scratch.split_at_mut(nq * kb);
            let mut row_max = [f32::NEG_INFINITY; QUERY_BLOCK];
            let mut row_sum = [0f32; QUERY_BLOCK];
            let mut k0 = 0;
            while k0 < l {
                let nk = kb.min(l - k0);
                // SAFETY: q rows q0..q0+nq, k rows k0..k0+nk of this head's plane; s holds nq×nk.
                unsafe {
                    sgemm(
                        nq,
                        nk,
                        d,
                        s.as_mut_ptr(),
                        nk,
                        false,
                        q.as_ptr().add(base + q0 * d),
                        d,
                        1,
                        k.as_ptr().add(base + k0 * d),
                        1,
                        d,
                    );
                }
                for i in 0..nq {
                    let srow = &mut s[i * nk..(i + 1) * nk];
                    let m_new = row_max[i].max(simd::max(srow));
                    let sum = simd::exp_sub_sum(srow, m_new);
                    if k0 == 0 {
                        row_sum[i] = sum;
                    } else {
                        let corr = simd::exp_f32(row_max[i] - m_new);
                        row_sum[i] = row_sum[i] * corr + sum;
                        if corr != 1.0 {
                            simd::scale(&mut o[i * d..(i + 1) * d], corr);
                        }
                    }
                    row_max[i] = m_new;
                }
                // SAFETY: s is nq×nk, v rows k0..k0+nk, o is nq×d.
                unsafe {
                    sgemm(
                        nq,
                        d,
                        nk,
                        o.as_mut_ptr(),
                        d,
                        k0 != 0,
                        s.as_ptr(),
                        nk,
                        1,
                        v.as_ptr().add(base + k0 * d),
                        d,
                        1,
                    );
                }
                k0 += nk;
            }
            for i in 0..nq {
                let inv = 1.0 / row_sum[i];
                let orow = &o[i * d..(i + 1) * d];
                // SAFETY: the output row segment of query q0+i, head h belongs to this task.
                let dst_row = unsafe {
                    std::slice::from_raw_parts_mut(dst.at((bi * l + q0 + i) * c + h * d), d)
                };
                for (o, &x) in dst_row.iter_mut().zip(orow) {
                    *o = x * inv;
                }
            }
        });
    });
}
