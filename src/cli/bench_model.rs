//! `davggt bench model`: seconds, GFLOP/s and peak GPU bytes per VGGT stage, VGGT-1B with
//! seeded random weights at 518×392.
//!
//! Environment: `DAVGGT_BENCH_FRAMES` (comma list, default `1`; e.g. `1,4`),
//! `DAVGGT_BENCH_SIZE=HxW` (default `392x518`),
//! `DAVGGT_BENCH_F16=1` (f16 weights on the GPU), `DAVGGT_BENCH_CPU=1` (the CPU reference
//! backend instead of the GPU), `DAVGGT_PROFILE=1` (a per-kernel time table after each stage;
//! every launch then waits for the previous one, so stage times grow a little).

use std::time::Instant;

use anyhow::Result;
use davggt::model::{Config, Taps, Vggt, flops};
use davggt::ops::Backend;
use davggt::ops::cpu::Cpu;
use davggt::{Gpu, GpuOptions};

/// The official PyTorch model on this machine's CPU (2 threads, f32), seconds per frame at
/// 518×392 (issue 3): encoder, alternating blocks, each DPT head.
const OFFICIAL_CPU_PER_FRAME: [(&str, f64); 4] = [
    ("encoder", 2.8),
    ("aggregator", 6.1),
    ("depth head", 1.4),
    ("point head", 1.4),
];

struct Hooks<'a> {
    sync: &'a dyn Fn() -> Result<()>,
    reset_peak: &'a dyn Fn(),
    peak: &'a dyn Fn() -> Option<u64>,
    /// The per-kernel table since the last call (DAVGGT_PROFILE=1), then reset.
    profile: &'a dyn Fn() -> Option<String>,
}

pub fn run() -> Result<()> {
    let frames: Vec<usize> = std::env::var("DAVGGT_BENCH_FRAMES")
        .unwrap_or_else(|_| "1".into())
        .split(',')
        .map(|s| s.trim().parse())
        .collect::<std::result::Result<_, _>>()
        .map_err(|e| anyhow::anyhow!("DAVGGT_BENCH_FRAMES: {e}"))?;
    let flag = |k: &str| std::env::var(k).is_ok_and(|v| v == "1");
    if flag("DAVGGT_BENCH_CPU") {
        let h = Hooks {
            sync: &|| Ok(()),
            reset_peak: &|| {},
            peak: &|| None,
            profile: &|| None,
        };
        return bench(&Cpu, &h, &frames);
    }
    let gpu = Gpu::new_headless(GpuOptions::default())?;
    if flag("DAVGGT_BENCH_F16") && !gpu.set_weights_f16(true) {
        println!("note: no f16 support on this device; weights stay f32");
    }
    let g2 = gpu.clone();
    let g3 = gpu.clone();
    let g4 = gpu.clone();
    let g5 = gpu.clone();
    let h = Hooks {
        sync: &move || Ok(g2.sync()?),
        reset_peak: &move || g3.alloc.reset_peaks(),
        peak: &move || Some(g4.memory().peak_live_bytes),
        profile: &move || {
            let p = g5.profile()?;
            g5.reset_profile();
            Some(p.report())
        },
    };
    bench(&gpu, &h, &frames)
}

/// `DAVGGT_BENCH_SIZE=HxW` (default 392x518, the size); multiples of 14.
fn size() -> Result<(usize, usize)> {
    let v = std::env::var("DAVGGT_BENCH_SIZE").unwrap_or_else(|_| "392x518".into());
    let bad = || anyhow::anyhow!("DAVGGT_BENCH_SIZE={v}: expected HxW, multiples of 14");
    let (a, b) = v.split_once('x').ok_or_else(bad)?;
    let (h, w): (usize, usize) = (
        a.trim().parse().map_err(|_| bad())?,
        b.trim().parse().map_err(|_| bad())?,
    );
    if h == 0 || w == 0 || h % 14 != 0 || w % 14 != 0 {
        return Err(bad());
    }
    Ok((h, w))
}

fn bench<B: Backend>(b: &B, hk: &Hooks<'_>, frames: &[usize]) -> Result<()> {
    let cfg = Config::vggt_1b();
    println!("backend: {}", b.name());
    let t = Instant::now();
    let model = Vggt::random(b, &cfg, 0)?;
    (hk.sync)()?;
    println!(
        "VGGT-1B random weights (seed 0) built and uploaded in {:.1} s; weights resident: {}",
        t.elapsed().as_secs_f64(),
        (hk.peak)().map_or("n/a".into(), |p| format!("{:.2} GB", p as f64 / 1e9))
    );
    // Warm-up on a small input so shader compilation is not timed.
    let (h, w) = size()?;
    let official_size = (h, w) == (392, 518);
    {
        let x = b.upload(&vec![0.5; 3 * 28 * 42], &[1, 3, 28, 42])?;
        let t = Instant::now();
        let _ = model.forward(b, &x)?;
        (hk.sync)()?;
        let _ = (hk.profile)();
        println!(
            "warm-up (1 frame 28×42, compiles kernels): {:.1} s",
            t.elapsed().as_secs_f64()
        );
    }
    for &s in frames {
        let data: Vec<f32> = (0..s * 3 * h * w)
            .map(|i| ((i * 2654435761) % 1000) as f32 / 1000.0)
            .collect();
        let x = b.upload(&data, &[s, 3, h, w])?;
        (hk.sync)()?;
        let (ph, pw) = (h / 14, w / 14);
        let mut rows: Vec<(&str, f64, f64, Option<u64>)> = Vec::new();
        let mut stage =
            |name: &'static str, fl: f64, f: &mut dyn FnMut() -> Result<()>| -> Result<()> {
                (hk.reset_peak)();
                let t = Instant::now();
                f()?;
                (hk.sync)()?;
                let secs = t.elapsed().as_secs_f64();
                // Printed as it happens: a full-size stage takes minutes on lavapipe.
                eprintln!("  [{s} frame(s)] {name}: {secs:.2} s");
                if let Some(table) = (hk.profile)() {
                    eprintln!("{table}");
                }
                rows.push((name, secs, fl, (hk.peak)()));
                Ok(())
            };
        let mut tokens = None;
        stage("encoder", flops::encoder(&cfg, s, h, w), &mut || {
            tokens = Some(model.encode_frames(b, &x)?);
            Ok(())
        })?;
        let tokens = tokens.unwrap();
        let keep = cfg.layers_needed();
        let mut layers = Vec::new();
        stage("aggregator", flops::aggregator(&cfg, s, h, w), &mut || {
            layers = model
                .aggregator
                .forward(b, &tokens, ph, pw, &keep, &mut Taps::off())?;
            Ok(())
        })?;
        let layer = |i: usize| &layers.iter().find(|(j, _)| *j == i).unwrap().1;
        stage("camera head", flops::camera(&cfg, s), &mut || {
            model
                .camera
                .forward(b, layer(cfg.aggregator.depth - 1), &mut Taps::off())?;
            Ok(())
        })?;
        let ps = cfg.aggregator.patch_start_idx();
        for (name, head) in [("depth head", &model.depth), ("point head", &model.point)] {
            let l = head.cfg.intermediate_layer_idx;
            stage(name, flops::dpt(&head.cfg, s, h, w), &mut || {
                head.forward(
                    b,
                    &[layer(l[0]), layer(l[1]), layer(l[2]), layer(l[3])],
                    ps,
                    h,
                    w,
                    &mut Taps::off(),
                )?;
                Ok(())
            })?;
        }
        println!("\n{s} frame(s) of {w}×{h} (W×H):");
        println!(
            "  {:<12} {:>9} {:>10} {:>9} {:>12} {:>14}",
            "stage", "seconds", "GFLOP", "GFLOP/s", "peak bytes", "vs official CPU"
        );
        let mut total = 0.0;
        for (name, secs, fl, peak) in &rows {
            total += secs;
            // The official times are for 518×392 only.
            let official = OFFICIAL_CPU_PER_FRAME
                .iter()
                .filter(|_| official_size)
                .find(|(n, _)| n == name)
                .map(|(_, t)| t * s as f64);
            println!(
                "  {:<12} {:>9.3} {:>10.1} {:>9.2} {:>12} {:>14}",
                name,
                secs,
                fl / 1e9,
                fl / 1e9 / secs,
                peak.map_or("n/a".into(), |p| p.to_string()),
                official.map_or("-".into(), |o| format!("{:.2}× ({o:.1} s)", secs / o)),
            );
        }
        if official_size {
            let official_total = if s == 1 { 11.8 } else { 49.0 * s as f64 / 4.0 };
            println!(
                "  {:<12} {:>9.3}   (official CPU {official_total:.1} s: ratio {:.2}×)",
                "total",
                total,
                total / official_total
            );
        } else {
            println!("  {:<12} {:>9.3}", "total", total);
        }
    }
    Ok(())
}
