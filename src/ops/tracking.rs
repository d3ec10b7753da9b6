//! The operations only the track head needs: bilinear sampling of channels-last maps at
//! arbitrary points (PyTorch's `grid_sample` with `align_corners = True`, as the official code
//! calls it), correlation windows sampled around each track, 2×2 average pooling, and
//! cross-attention (queries and keys from different sequences).
//!
//! These are the host references. [`crate::ops::Backend`] exposes each one with a default that
//! downloads its operands, runs the reference and uploads the result, so every backend runs the
//! track head; a backend with a kernel overrides the method.

use super::Result;
use super::shapes::err;

/// What a bilinear tap outside the map reads (`grid_sample`'s `padding_mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Padding {
    /// Out-of-range corners read zero (the correlation windows).
    Zeros,
    /// The coordinate is clamped into the map first (feature and position-embedding samples).
    Border,
}

/// A coordinate as `grid_sample(align_corners = True)` sees it after the official
/// `bilinear_sampler`'s normalisation: unchanged, except on an axis of size 1, where every
/// coordinate lands on the single pixel (its normalisation divides by `max(size − 1, 1)`).
fn source_coord(x: f32, size: usize, padding: Padding) -> f32 {
    if size == 1 {
        return 0.0;
    }
    match padding {
        Padding::Zeros => x,
        Padding::Border => x.clamp(0.0, (size - 1) as f32),
    }
}

/// The four corner taps of a bilinear sample of an `h × w` map at `(x, y)`: `(pixel index,
/// weight)` in `grid_sample`'s order (nw, ne, sw, se); corners outside the map are `None`.
pub fn bilinear_taps(
    x: f32,
    y: f32,
    h: usize,
    w: usize,
    padding: Padding,
) -> [Option<(usize, f32)>; 4] {
    let x = source_coord(x, w, padding);
    let y = source_coord(y, h, padding);
    let x0 = x.floor();
    let y0 = y.floor();
    let (x1, y1) = (x0 + 1.0, y0 + 1.0);
    let wts = [
        (x1 - x) * (y1 - y),
        (x - x0) * (y1 - y),
        (x1 - x) * (y - y0),
        (x - x0) * (y - y0),
    ];
    let corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)];
    let mut out = [None; 4];
    for (k, &(cx, cy)) in corners.iter().enumerate() {
        if cx >= 0.0 && cy >= 0.0 && cx < w as f32 && cy < h as f32 && wts[k].is_finite() {
            out[k] = Some((cy as usize * w + cx as usize, wts[k]));
        }
    }
    out
}

fn check_map(op: &'static str, map: &[usize]) -> Result<(usize, usize, usize, usize)> {
    if map.len() != 4 || map.contains(&0) {
        return Err(err(
            op,
            format!("map must be a non-empty [B, H, W, C]; got {map:?}"),
        ));
    }
    Ok((map[0], map[1], map[2], map[3]))
}

fn check_len(op: &'static str, what: &str, data: &[f32], shape: &[usize]) -> Result<()> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(err(
            op,
            format!("{what} has {} values for shape {shape:?}", data.len()),
        ));
    }
    Ok(())
}

/// Shapes of [`sample_points`]: `(B, H, W, C, P)`.
pub fn sample_points_shapes(
    map: &[usize],
    points: &[usize],
) -> Result<(usize, usize, usize, usize, usize)> {
    let (b, h, w, c) = check_map("sample_points", map)?;
    if points.len() != 3 || points[0] != b || points[2] != 2 {
        return Err(err(
            "sample_points",
            format!("points must be [{b}, P, 2] for map {map:?}; got {points:?}"),
        ));
    }
    Ok((b, h, w, c, points[1]))
}

/// Bilinear samples of `map` `[B, H, W, C]` at `points` `[B, P, 2]` (pixel `(x, y)`, pixel
/// centres at integers) → `[B, P, C]`.
pub fn sample_points(
    map: &[f32],
    map_shape: &[usize],
    points: &[f32],
    points_shape: &[usize],
    padding: Padding,
) -> Result<Vec<f32>> {
    let (b, h, w, c, p) = sample_points_shapes(map_shape, points_shape)?;
    check_len("sample_points", "map", map, map_shape)?;
    check_len("sample_points", "points", points, points_shape)?;
    let mut out = vec![0f32; b * p * c];
    for bi in 0..b {
        let base = &map[bi * h * w * c..(bi + 1) * h * w * c];
        for pi in 0..p {
            let (x, y) = (points[(bi * p + pi) * 2], points[(bi * p + pi) * 2 + 1]);
            let o = &mut out[(bi * p + pi) * c..(bi * p + pi + 1) * c];
            for (idx, wt) in bilinear_taps(x, y, h, w, padding).into_iter().flatten() {
                for (oc, &v) in o.iter_mut().zip(&base[idx * c..(idx + 1) * c]) {
                    *oc += wt * v;
                }
            }
        }
    }
    Ok(out)
}

/// The offsets of a `(2r + 1)²` correlation window in the official order: window element
/// `k = a·(2r + 1) + b` samples `(x + a − r, y + b − r)`. (The official delta grid stacks
/// `meshgrid(dy, dx, indexing = "ij")` as (x, y), so the slow index moves x.)
pub fn window_offset(k: usize, radius: usize) -> (f32, f32) {
    let side = 2 * radius + 1;
    (
        (k / side) as f32 - radius as f32,
        (k % side) as f32 - radius as f32,
    )
}

/// Shapes of [`corr_windows`]: `(S, H, W, C, N)`.
pub fn corr_windows_shapes(
    map: &[usize],
    feats: &[usize],
    coords: &[usize],
) -> Result<(usize, usize, usize, usize, usize)> {
    let (s, h, w, c) = check_map("corr_windows", map)?;
    if feats.len() != 3 || feats[1] != s || feats[2] != c {
        return Err(err(
            "corr_windows",
            format!("track features must be [N, {s}, {c}] for map {map:?}; got {feats:?}"),
        ));
    }
    let n = feats[0];
    if coords != [n, s, 2] {
        return Err(err(
            "corr_windows",
            format!("coordinates must be [{n}, {s}, 2]; got {coords:?}"),
        ));
    }
    Ok((s, h, w, c, n))
}

/// The correlation of each track's feature with one pyramid level, sampled in a window around
/// the track: `out[n, s, k] = ⟨feats[n, s], bilinear(map[s], coords[n, s]·scale + offset_k)⟩ / √C`
/// with zero padding, offsets from [`window_offset`]. `map` `[S, H, W, C]`, `feats` `[N, S, C]`,
/// `coords` `[N, S, 2]` → `[N, S, (2r + 1)²]`. Bilinear sampling is linear, so this equals the
/// official order (the whole correlation volume, then sampled).
#[allow(clippy::too_many_arguments)]
pub fn corr_windows(
    map: &[f32],
    map_shape: &[usize],
    feats: &[f32],
    feats_shape: &[usize],
    coords: &[f32],
    coords_shape: &[usize],
    radius: usize,
    scale: f32,
) -> Result<Vec<f32>> {
    let (s, h, w, c, n) = corr_windows_shapes(map_shape, feats_shape, coords_shape)?;
    check_len("corr_windows", "map", map, map_shape)?;
    check_len("corr_windows", "track features", feats, feats_shape)?;
    check_len("corr_windows", "coordinates", coords, coords_shape)?;
    let win = (2 * radius + 1) * (2 * radius + 1);
    let inv = 1.0 / (c as f32).sqrt();
    let mut out = vec![0f32; n * s * win];
    for ni in 0..n {
        for si in 0..s {
            let row = ni * s + si;
            let f = &feats[row * c..(row + 1) * c];
            let level = &map[si * h * w * c..(si + 1) * h * w * c];
            let (cx, cy) = (coords[row * 2] * scale, coords[row * 2 + 1] * scale);
            for k in 0..win {
                let (dx, dy) = window_offset(k, radius);
                let mut acc = 0f64;
                for (idx, wt) in bilinear_taps(cx + dx, cy + dy, h, w, Padding::Zeros)
                    .into_iter()
                    .flatten()
                {
                    let dot: f64 = f
                        .iter()
                        .zip(&level[idx * c..(idx + 1) * c])
                        .map(|(&a, &b)| a as f64 * b as f64)
                        .sum();
                    acc += wt as f64 * dot;
                }
                out[row * win + k] = acc as f32 * inv;
            }
        }
    }
    Ok(out)
}

/// The output shape of [`avg_pool2`]: `[B, ⌊H/2⌋, ⌊W/2⌋, C]`.
pub fn avg_pool2_shape(shape: &[usize]) -> Result<Vec<usize>> {
    let (b, h, w, c) = check_map("avg_pool2", shape)?;
    let (ho, wo) = (h / 2, w / 2);
    if ho == 0 || wo == 0 {
        return Err(err(
            "avg_pool2",
            format!("a {h}×{w} map is too small to pool by 2"),
        ));
    }
    Ok(vec![b, ho, wo, c])
}

/// 2×2 average pooling with stride 2 of `[B, H, W, C]` → `[B, ⌊H/2⌋, ⌊W/2⌋, C]` (an odd last
/// row or column is dropped, as `F.avg_pool2d`).
pub fn avg_pool2(map: &[f32], shape: &[usize]) -> Result<(Vec<f32>, Vec<usize>)> {
    let (b, h, w, c) = check_map("avg_pool2", shape)?;
    check_len("avg_pool2", "map", map, shape)?;
    let out_shape = avg_pool2_shape(shape)?;
    let (ho, wo) = (out_shape[1], out_shape[2]);
    let mut out = vec![0f32; b * ho * wo * c];
    for bi in 0..b {
        for y in 0..ho {
            for x in 0..wo {
                let at = |yy: usize, xx: usize| ((bi * h + yy) * w + xx) * c;
                let (p00, p01, p10, p11) = (
                    at(2 * y, 2 * x),
                    at(2 * y, 2 * x + 1),
                    at(2 * y + 1, 2 * x),
                    at(2 * y + 1, 2 * x + 1),
                );
                let o = ((bi * ho + y) * wo + x) * c;
                for ci in 0..c {
                    out[o + ci] =
                        (map[p00 + ci] + map[p01 + ci] + map[p10 + ci] + map[p11 + ci]) / 4.0;
                }
            }
        }
    }
    Ok((out, out_shape))
}

/// Shapes of [`cross_attention`]: `(B, Lq, Lk, C, head_dim)`.
pub fn cross_attention_shapes(
    q: &[usize],
    kv: &[usize],
    heads: usize,
) -> Result<(usize, usize, usize, usize, usize)> {
    if q.len() != 3 || kv.len() != 3 || heads == 0 || !q[2].is_multiple_of(heads) {
        return Err(err(
            "cross_attention",
            format!("q {q:?} with {heads} heads"),
        ));
    }
    let (b, lq, c) = (q[0], q[1], q[2]);
    if kv[0] != b || kv[2] != 2 * c || kv[1] == 0 {
        return Err(err(
            "cross_attention",
            format!(
                "kv must be [{b}, Lk ≥ 1, {}] for q {q:?}; got {kv:?}",
                2 * c
            ),
        ));
    }
    Ok((b, lq, kv[1], c, c / heads))
}

/// `softmax(q·kᵀ/√d)·v` per head: `q` `[B, Lq, C]`, `kv` `[B, Lk, 2C]` (keys then values, each
/// with heads contiguous) → `[B, Lq, C]`, heads concatenated in order.
pub fn cross_attention(
    q: &[f32],
    q_shape: &[usize],
    kv: &[f32],
    kv_shape: &[usize],
    heads: usize,
) -> Result<Vec<f32>> {
    let (b, lq, lk, c, d) = cross_attention_shapes(q_shape, kv_shape, heads)?;
    check_len("cross_attention", "q", q, q_shape)?;
    check_len("cross_attention", "kv", kv, kv_shape)?;
    let scale = 1.0 / (d as f32).sqrt();
    let mut out = vec![0f32; b * lq * c];
    let mut scores = vec![0f32; lk];
    for bi in 0..b {
        for h in 0..heads {
            for i in 0..lq {
                let qr = &q[(bi * lq + i) * c + h * d..(bi * lq + i) * c + (h + 1) * d];
                let mut mx = f32::NEG_INFINITY;
                for (j, sc) in scores.iter_mut().enumerate() {
                    let kr = &kv[(bi * lk + j) * 2 * c + h * d..][..d];
                    let dot: f32 = qr.iter().zip(kr).map(|(a, b)| a * b).sum();
                    *sc = dot * scale;
                    mx = mx.max(*sc);
                }
                let mut sum = 0f64;
                for sc in scores.iter_mut() {
                    *sc = (*sc - mx).exp();
                    sum += *sc as f64;
                }
                let inv = (1.0 / sum) as f32;
                let o = &mut out[(bi * lq + i) * c + h * d..(bi * lq + i) * c + (h + 1) * d];
                for (j, &p) in scores.iter().enumerate() {
                    let vr = &kv[(bi * lk + j) * 2 * c + c + h * d..][..d];
                    for (oo, &v) in o.iter_mut().zip(vr) {
                        *oo += p * inv * v;
                    }
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ops::Backend;
    use crate::ops::cpu::Cpu;

    fn lcg(n: usize, seed: u64) -> Vec<f32> {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// A map whose channel c holds `a_c·x + b_c·y + c` at pixel (x, y).
    fn affine_map(h: usize, w: usize, c: usize) -> Vec<f32> {
        let mut m = vec![0f32; h * w * c];
        for y in 0..h {
            for x in 0..w {
                for k in 0..c {
                    m[(y * w + x) * c + k] = (k + 1) as f32 * x as f32 - 0.5 * y as f32 + k as f32;
                }
            }
        }
        m
    }

    #[test]
    fn bilinear_samples_reproduce_an_affine_map_and_pad_as_grid_sample() {
        let (h, w, c) = (9, 13, 3);
        let m = affine_map(h, w, c);
        let pts = [
            [0.0f32, 0.0],
            [3.25, 4.5],
            [12.0, 8.0],
            [11.9, 0.1],
            [-2.0, 4.0],
            [5.0, 20.0],
        ];
        let flat: Vec<f32> = pts.concat();
        let border = sample_points(
            &m,
            &[1, h, w, c],
            &flat,
            &[1, pts.len(), 2],
            Padding::Border,
        )
        .unwrap();
        let zeros =
            sample_points(&m, &[1, h, w, c], &flat, &[1, pts.len(), 2], Padding::Zeros).unwrap();
        let f = |x: f32, y: f32, k: usize| (k + 1) as f32 * x - 0.5 * y + k as f32;
        for (i, p) in pts.iter().enumerate() {
            let (cx, cy) = (p[0].clamp(0.0, 12.0), p[1].clamp(0.0, 8.0));
            for k in 0..c {
                let b = border[i * c + k];
                assert!((b - f(cx, cy, k)).abs() < 1e-4, "border {p:?} {k}: {b}");
                if i < 4 {
                    assert!((zeros[i * c + k] - f(p[0], p[1], k)).abs() < 1e-4);
                }
            }
        }
        // Outside by whole pixels: zero padding reads nothing.
        assert!(zeros[4 * c..].iter().all(|&v| v == 0.0));
        // Half a pixel out: half the weight.
        let one = vec![1f32; h * w];
        let z = sample_points(
            &one,
            &[1, h, w, 1],
            &[-0.5, 2.0],
            &[1, 1, 2],
            Padding::Zeros,
        )
        .unwrap();
        assert_eq!(z, vec![0.5]);
        // An axis of size 1 reads its one pixel wherever the point is.
        let row: Vec<f32> = (0..w).map(|x| x as f32).collect();
        let s =
            sample_points(&row, &[1, 1, w, 1], &[4.5, 7.0], &[1, 1, 2], Padding::Zeros).unwrap();
        assert_eq!(s, vec![4.5]);
    }

    #[test]
    fn correlation_windows_follow_the_official_order_and_scale() {
        // One channel of ones on an affine map: each window element is the map at its point / 1.
        let (h, w) = (11, 14);
        let m = affine_map(h, w, 1);
        let (s, n, r) = (2, 3, 2);
        let feats = vec![1f32; n * s];
        let coords: Vec<f32> = (0..n * s)
            .flat_map(|i| [6.0 + 0.3 * i as f32, 5.0 - 0.2 * i as f32])
            .collect();
        let map2: Vec<f32> = m.iter().chain(m.iter()).copied().collect();
        let scale = 0.75;
        let out = corr_windows(
            &map2,
            &[s, h, w, 1],
            &feats,
            &[n, s, 1],
            &coords,
            &[n, s, 2],
            r,
            scale,
        )
        .unwrap();
        let win = (2 * r + 1) * (2 * r + 1);
        for row in 0..n * s {
            for k in 0..win {
                // Element k moves x by k / (2r+1) − r and y by k % (2r+1) − r.
                let x = coords[row * 2] * scale + (k / (2 * r + 1)) as f32 - r as f32;
                let y = coords[row * 2 + 1] * scale + (k % (2 * r + 1)) as f32 - r as f32;
                let want = x - 0.5 * y;
                assert!((out[row * win + k] - want).abs() < 1e-4, "{row} {k}");
            }
        }
        // With C channels the dot product is divided by √C.
        let c = 4;
        let mc: Vec<f32> = lcg(h * w * c, 3);
        let fc = lcg(c, 4);
        let o = corr_windows(
            &mc,
            &[1, h, w, c],
            &fc,
            &[1, 1, c],
            &[5.0, 6.0],
            &[1, 1, 2],
            0,
            1.0,
        )
        .unwrap();
        let at = (6 * w + 5) * c;
        let dot: f32 = (0..c).map(|k| mc[at + k] * fc[k]).sum();
        assert!((o[0] - dot / 2.0).abs() < 1e-5);
    }

    #[test]
    fn pooling_drops_an_odd_edge() {
        let (h, w) = (5, 3);
        let m: Vec<f32> = (0..h * w).map(|i| i as f32).collect();
        let (o, shape) = avg_pool2(&m, &[1, h, w, 1]).unwrap();
        assert_eq!(shape, vec![1, 2, 1, 1]);
        assert_eq!(
            o,
            vec![
                (0.0 + 1.0 + 3.0 + 4.0) / 4.0,
                (6.0 + 7.0 + 9.0 + 10.0) / 4.0
            ]
        );
        assert!(avg_pool2(&[1.0], &[1, 1, 1, 1]).is_err());
    }

    #[test]
    fn cross_attention_over_the_same_sequence_is_self_attention() {
        let (b, l, c, heads) = (2, 5, 12, 3);
        let qkv = lcg(b * l * 3 * c, 9);
        let mut q = Vec::new();
        let mut kv = Vec::new();
        for row in qkv.chunks_exact(3 * c) {
            q.extend_from_slice(&row[..c]);
            kv.extend_from_slice(&row[c..]);
        }
        let got = cross_attention(&q, &[b, l, c], &kv, &[b, l, 2 * c], heads).unwrap();
        let cpu = Cpu;
        let t = cpu.upload(&qkv, &[b, l, 3 * c]).unwrap();
        let want = cpu
            .download(&cpu.attention(&t, heads, None, None).unwrap())
            .unwrap();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
        // Different lengths, and a single key: every query gets that key's value.
        let kv1 = lcg(2 * c, 5);
        let one = cross_attention(&q[..l * c], &[1, l, c], &kv1, &[1, 1, 2 * c], heads).unwrap();
        for row in one.chunks_exact(c) {
            assert_eq!(row, &kv1[c..]);
        }
        assert!(cross_attention(&q, &[b, l, c], &kv, &[b, l, c], heads).is_err());
    }
}
