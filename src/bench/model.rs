//! `davggt bench model`: seconds, GFLOP/s and peak bytes per VGGT stage (GPU: live device bytes;
//! CPU: live tensor bytes, and the process's peak RSS per frame count), VGGT-1B with seeded
//! random weights, at 518×392 unless told otherwise. A backend started with `DAVGGT_PROFILE=1`
//! also prints a per-kernel time table after each stage (on the GPU every launch then waits for
//! the previous one, so stage times grow a little).

use std::time::Instant;

use anyhow::Result;

use crate::gpu::Gpu;
use crate::model::{Config, Taps, TrackHead, Vggt, flops};
use crate::ops::Backend;
use crate::ops::cpu::Cpu;
use crate::ops::host::Host;

#[derive(Clone, Debug)]
pub struct ModelOptions {
    /// Frame counts to run, in order (e.g. `[1, 4]`).
    pub frames: Vec<usize>,
    /// Input `(H, W)`, multiples of 14.
    pub size: (usize, usize),
    /// Runs of each frame count: the first pays the first touch of fresh buffers, later ones show
    /// the steady state of a long reconstruction.
    pub repeat: usize,
    /// Query points for VGGT-1B's track head (random weights) after the other heads; 0: none.
    pub track_queries: usize,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self {
            frames: vec![1],
            size: (392, 518),
            repeat: 1,
            track_queries: 0,
        }
    }
}

impl ModelOptions {
    /// The options from variables named as the `DAVGGT_BENCH_*` environment of `davggt bench
    /// model` and `cargo bench` (`get` looks one up; the library reads no environment itself):
    /// `DAVGGT_BENCH_FRAMES` (comma list), `DAVGGT_BENCH_SIZE` (`HxW`), `DAVGGT_BENCH_REPEAT`,
    /// `DAVGGT_BENCH_TRACK` (query points for the track head; 0 or unset: no track head).
    pub fn from_vars(get: impl Fn(&str) -> Option<String>) -> Result<ModelOptions> {
        let d = ModelOptions::default();
        let frames = match get("DAVGGT_BENCH_FRAMES") {
            Some(v) => parse_frames(&v).map_err(|e| anyhow::anyhow!("DAVGGT_BENCH_FRAMES: {e}"))?,
            None => d.frames,
        };
        let size = match get("DAVGGT_BENCH_SIZE") {
            Some(v) => parse_size(&v).map_err(|e| anyhow::anyhow!("DAVGGT_BENCH_SIZE={v}: {e}"))?,
            None => d.size,
        };
        let repeat = get("DAVGGT_BENCH_REPEAT")
            .and_then(|v| v.parse().ok())
            .unwrap_or(d.repeat);
        let track_queries = match get("DAVGGT_BENCH_TRACK") {
            Some(v) => v.trim().parse().map_err(|_| {
                anyhow::anyhow!("DAVGGT_BENCH_TRACK={v}: expected a number of query points")
            })?,
            None => d.track_queries,
        };
        Ok(ModelOptions {
            frames,
            size,
            repeat,
            track_queries,
        })
    }
}

/// A comma list of frame counts, e.g. `1,4`.
pub fn parse_frames(v: &str) -> std::result::Result<Vec<usize>, std::num::ParseIntError> {
    v.split(',').map(|s| s.trim().parse()).collect()
}

/// `HxW`, both multiples of 14.
pub fn parse_size(v: &str) -> Result<(usize, usize)> {
    let bad = || anyhow::anyhow!("expected HxW, multiples of 14");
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

/// The official PyTorch model on this machine's CPU (2 threads, f32), seconds per frame at
/// 518×392: encoder, alternating blocks, each DPT head.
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

/// The official model's whole forward on the same CPU at 518×392, by frame count (8 frames: an
/// upper bound).
const OFFICIAL_CPU_TOTAL: [(usize, f64); 3] = [(1, 11.8), (4, 49.3), (8, 143.0)];

/// The process's peak resident set (Linux `VmHWM`), in bytes.
fn peak_rss_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Restarts the peak-RSS counter at the current RSS (Linux; a no-op elsewhere).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// On the plain-loop reference backend.
pub fn reference(opts: &ModelOptions) -> Result<()> {
    let h = Hooks {
        sync: &|| Ok(()),
        reset_peak: &|| {},
        peak: &|| None,
        profile: &|| None,
    };
    bench(&Cpu, &h, opts)
}

/// On the native CPU backend.
pub fn host(host: &Host, opts: &ModelOptions) -> Result<()> {
    let (h2, h3, h4) = (host.clone(), host.clone(), host.clone());
    let h = Hooks {
        sync: &|| Ok(()),
        reset_peak: &move || h2.reset_peak(),
        peak: &move || Some(h3.memory().peak_live_bytes),
        profile: &move || h4.profile_report(),
    };
    bench(host, &h, opts)
}

/// On the WGSL kernels.
pub fn gpu(gpu: &Gpu, opts: &ModelOptions) -> Result<()> {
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
    bench(gpu, &h, opts)
}

fn bench<B: Backend>(b: &B, hk: &Hooks<'_>, opts: &ModelOptions) -> Result<()> {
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
    let track = if opts.track_queries > 0 {
        let t = cfg.track.clone().expect("VGGT-1B has a track head");
        Some(TrackHead::random(b, &t, 0)?)
    } else {
        None
    };
    // Warm-up on a small input so shader compilation is not timed.
    let (h, w) = opts.size;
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
    let repeat = opts.repeat.max(1);
    let runs: Vec<(usize, usize)> = opts
        .frames
        .iter()
        .flat_map(|&s| (0..repeat).map(move |r| (s, r)))
        .collect();
    for &(s, run) in &runs {
        let data: Vec<f32> = (0..s * 3 * h * w)
            .map(|i| ((i * 2654435761) % 1000) as f32 / 1000.0)
            .collect();
        let x = b.upload(&data, &[s, 3, h, w])?;
        drop(data);
        (hk.sync)()?;
        reset_peak_rss();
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
        let mut keep = cfg.layers_needed();
        if let Some(t) = &track {
            keep.extend(t.cfg.intermediate_layer_idx);
            keep.sort_unstable();
            keep.dedup();
        }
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
        if let Some(head) = &track {
            let t = &head.cfg;
            let l = t.intermediate_layer_idx;
            let mut fmaps = None;
            stage(
                "track feats",
                flops::track_features(t, s, h, w),
                &mut || {
                    fmaps = Some(head.features.forward_features(
                        b,
                        &[layer(l[0]), layer(l[1]), layer(l[2]), layer(l[3])],
                        ps,
                        h,
                        w,
                        t.down_ratio,
                        &mut Taps::off(),
                    )?);
                    Ok(())
                },
            )?;
            let fmaps = fmaps.unwrap();
            // An even grid of queries over the frame.
            let side = (opts.track_queries as f64).sqrt().ceil() as usize;
            let queries: Vec<[f32; 2]> = (0..opts.track_queries)
                .map(|i| {
                    let (r, c) = (i / side, i % side);
                    [
                        (c as f32 + 0.5) * w as f32 / side as f32,
                        (r as f32 + 0.5) * h as f32 / side as f32,
                    ]
                })
                .collect();
            stage(
                "tracker",
                flops::tracker(t, s, opts.track_queries),
                &mut || {
                    head.tracker
                        .forward(b, &fmaps, &queries, t.iters, &mut Taps::off())?;
                    Ok(())
                },
            )?;
        }
        println!(
            "\n{s} frame(s) of {w}×{h} (W×H){}:",
            if repeat > 1 {
                format!(", run {} of {repeat}", run + 1)
            } else {
                String::new()
            }
        );
        if let Some(rss) = peak_rss_bytes() {
            println!("  peak RSS over these stages: {rss} bytes");
        }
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
        let official_total = OFFICIAL_CPU_TOTAL
            .iter()
            .find(|(n, _)| *n == s && official_size)
            .map(|(_, t)| *t);
        println!(
            "  frames/s: {:.3} (sum of stage times {:.3} s)",
            s as f64 / total,
            total
        );
        if let Some(official_total) = official_total {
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
