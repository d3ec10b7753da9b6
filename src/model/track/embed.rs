//! The tracker's fixed embeddings, computed on the host: the 2-D sin/cos position embedding
//! sampled at the query points, and the flow embedding of each track's displacement.

use crate::ops::tracking::{Padding, bilinear_taps};

/// `get_2d_sincos_pos_embed(dim, (h, w))` at integer pixel `(x, y)`: channels
/// `[sin(x·ω), cos(x·ω), sin(y·ω), cos(y·ω)]` with `ω_k = 10000^(−k/(dim/4))`, in f64 and then
/// rounded, as the official code (its frequencies are f64). The official code names the
/// x half "h"; the values are what count.
fn grid_embedding(dim: usize, x: usize, y: usize, out: &mut [f32]) {
    let q = dim / 4;
    for k in 0..q {
        let omega = 1.0 / 10000f64.powf(k as f64 / q as f64);
        let (ax, ay) = (x as f64 * omega, y as f64 * omega);
        out[k] = ax.sin() as f32;
        out[q + k] = ax.cos() as f32;
        out[2 * q + k] = ay.sin() as f32;
        out[3 * q + k] = ay.cos() as f32;
    }
}

/// The position embedding of an `h × w` feature map sampled bilinearly (border padding) at
/// each point `(x, y)` in feature-map pixels → `[points, dim]`. Sampling interpolates the
/// embedding's grid values; it is not the embedding evaluated at the point.
pub fn pos_embed_at(dim: usize, h: usize, w: usize, points: &[[f32; 2]]) -> Vec<f32> {
    let mut out = vec![0f32; points.len() * dim];
    let mut corner = vec![0f32; dim];
    for (p, o) in points.iter().zip(out.chunks_exact_mut(dim)) {
        for (idx, wt) in bilinear_taps(p[0], p[1], h, w, Padding::Border)
            .into_iter()
            .flatten()
        {
            grid_embedding(dim, idx % w, idx / w, &mut corner);
            for (a, &v) in o.iter_mut().zip(&corner) {
                *a += wt * v;
            }
        }
    }
    out
}

/// `get_2d_embedding(flow, c, cat_coords = False)` followed by the flow divided by
/// `max_scale`, twice: `[sin(fx·d₀), cos(fx·d₀), sin(fx·d₁), …]` (c values) then the same for
/// fy, then `fx/s, fy/s, fx/s, fy/s`, where `d_k = 2k · (1000 / c)` (linear frequencies, as the
/// official code). Products in f32 as there; `sin`/`cos` of them in f64, rounded.
pub fn flow_embedding(flows: &[[f32; 2]], c: usize, max_scale: f32) -> Vec<f32> {
    let width = 2 * c + 4;
    let step = 1000.0f32 / c as f32;
    let mut out = vec![0f32; flows.len() * width];
    for (f, o) in flows.iter().zip(out.chunks_exact_mut(width)) {
        for (axis, &v) in f.iter().enumerate() {
            for k in 0..c / 2 {
                let a = (v * ((2 * k) as f32 * step)) as f64;
                o[axis * c + 2 * k] = a.sin() as f32;
                o[axis * c + 2 * k + 1] = a.cos() as f32;
            }
        }
        let (sx, sy) = (f[0] / max_scale, f[1] / max_scale);
        o[2 * c..].copy_from_slice(&[sx, sy, sx, sy]);
    }
    out
}
