//! The `tracking` section of `davggt bench kernels`: the track head's operations at VGGT-1B's
//! track-head shapes (128 channels at half the 518×392 input, 4 levels of radius-4 windows,
//! hidden 384 over 8 heads), each as its kernel and as the round trip every backend without a
//! kernel takes (download the operands, run the host reference, upload the result).

use super::rand;
use crate::gpu::Gpu;
use crate::ops::{Backend, Padding, tracking};

const FRAMES: usize = 4;
const POINTS: usize = 256;
const CHANNELS: usize = 128;
const MAP: (usize, usize) = (196, 259);
const RADIUS: usize = 4;
const LEVELS: usize = 4;
const HIDDEN: usize = 384;
const HEADS: usize = 8;
const VIRTUAL: usize = 64;

fn row(label: &str, kernel: f64, round_trip: f64) {
    println!(
        "  {label:<44} kernel {kernel:>8.4} s   round trip {round_trip:>8.4} s   {:>6.1}x",
        round_trip / kernel
    );
}

/// Times every tracking operation both ways, then the sum one tracker iteration pays.
pub fn run(gpu: &Gpu) -> anyhow::Result<()> {
    println!(
        "tracking  S = {FRAMES} frames, N = {POINTS} tracks, C = {CHANNELS} at {}x{}, radius {RADIUS}, {LEVELS} levels",
        MAP.0, MAP.1
    );
    let best = |f: &mut dyn FnMut() -> anyhow::Result<()>| super::best_of(gpu, 3, f);
    let (h, w, c) = (MAP.0, MAP.1, CHANNELS);
    let mut pyramid = vec![gpu.upload(&rand(FRAMES * h * w * c, 30), &[FRAMES, h, w, c])?];
    let (mut pool_k, mut pool_r) = (0.0, 0.0);
    for _ in 1..LEVELS {
        let prev = pyramid.last().expect("level 0").clone();
        pool_k += best(&mut || {
            gpu.avg_pool2(&prev)?;
            Ok(())
        })?;
        pool_r += best(&mut || {
            let (o, s) = tracking::avg_pool2(&gpu.download(&prev)?, &gpu.shape(&prev))?;
            gpu.upload(&o, &s)?;
            Ok(())
        })?;
        pyramid.push(gpu.avg_pool2(&prev)?);
    }
    row("avg_pool2, the pyramid (once per call)", pool_k, pool_r);

    let frame0 = gpu.upload(&rand(h * w * c, 31), &[1, h, w, c])?;
    let pts: Vec<f32> = rand(POINTS * 2, 32)
        .iter()
        .enumerate()
        .map(|(i, v)| (v * 0.5 + 0.5) * if i % 2 == 0 { w } else { h } as f32)
        .collect();
    let qpts = gpu.upload(&pts, &[1, POINTS, 2])?;
    row(
        "sample_points, the queries (once per call)",
        best(&mut || {
            gpu.sample_points(&frame0, &qpts, Padding::Border)?;
            Ok(())
        })?,
        best(&mut || {
            let (ms, ps) = (gpu.shape(&frame0), gpu.shape(&qpts));
            let o = tracking::sample_points(
                &gpu.download(&frame0)?,
                &ms,
                &gpu.download(&qpts)?,
                &ps,
                Padding::Border,
            )?;
            gpu.upload(&o, &[1, POINTS, c])?;
            Ok(())
        })?,
    );

    let feats = gpu.upload(&rand(POINTS * FRAMES * c, 33), &[POINTS, FRAMES, c])?;
    let coords: Vec<f32> = (0..POINTS * FRAMES)
        .flat_map(|i| [pts[(i / FRAMES) * 2], pts[(i / FRAMES) * 2 + 1]])
        .collect();
    let coords = gpu.upload(&coords, &[POINTS, FRAMES, 2])?;
    let side = 2 * RADIUS + 1;
    let (mut corr_k, mut corr_r) = (0.0, 0.0);
    for (lvl, map) in pyramid.iter().enumerate() {
        let scale = 1.0 / (1u32 << lvl) as f32;
        corr_k += best(&mut || {
            gpu.corr_windows(map, &feats, &coords, RADIUS, scale)?;
            Ok(())
        })?;
        corr_r += best(&mut || {
            let (ms, fs, cs) = (gpu.shape(map), gpu.shape(&feats), gpu.shape(&coords));
            let o = tracking::corr_windows(
                &gpu.download(map)?,
                &ms,
                &gpu.download(&feats)?,
                &fs,
                &gpu.download(&coords)?,
                &cs,
                RADIUS,
                scale,
            )?;
            gpu.upload(&o, &[POINTS, FRAMES, side * side])?;
            Ok(())
        })?;
    }
    row("corr_windows, all levels (every iteration)", corr_k, corr_r);

    // The space step's two cross-attentions: virtual tracks to points and back, per frame.
    let (mut attn_k, mut attn_r) = (0.0, 0.0);
    for (lq, lk) in [(VIRTUAL, POINTS), (POINTS, VIRTUAL)] {
        let q = gpu.upload(&rand(FRAMES * lq * HIDDEN, 34), &[FRAMES, lq, HIDDEN])?;
        let kv = gpu.upload(
            &rand(FRAMES * lk * 2 * HIDDEN, 35),
            &[FRAMES, lk, 2 * HIDDEN],
        )?;
        attn_k += best(&mut || {
            gpu.cross_attention(&q, &kv, HEADS)?;
            Ok(())
        })?;
        attn_r += best(&mut || {
            let (qs, ks) = (gpu.shape(&q), gpu.shape(&kv));
            let o = tracking::cross_attention(
                &gpu.download(&q)?,
                &qs,
                &gpu.download(&kv)?,
                &ks,
                HEADS,
            )?;
            gpu.upload(&o, &qs)?;
            Ok(())
        })?;
    }
    row(
        "cross_attention, one space step (both ways)",
        attn_k,
        attn_r,
    );
    row(
        "one iteration (corr_windows + one space step)",
        corr_k + attn_k,
        corr_r + attn_r,
    );
    Ok(())
}
