//! `davggt reconstruct`: DA-VGGT over a folder of photos into a results directory.
//!
//! Every check that can fail cheaply (weights, output directory, images, model shapes) runs
//! before the long encode, so a typo never costs an hour of GPU time.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use davggt::geometry::align::Sim3FitOptions;
use davggt::io::export::{self, ConfFilter, ExportOptions, WorldFrame};
use davggt::io::images;
use davggt::io::preprocess::{PreprocessMode, PreprocessOptions};
use davggt::model::{Config, Vggt, Weights};
use davggt::ops::Backend;
use davggt::ops::host::Host;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::vggt::{MemoryProbe, VggtChunkModel};
use davggt::pipeline::{self, AlignMode, Bars, Event, PartitionMode, ReconstructOptions, Summary};

use super::device::{Device, DeviceArgs};
use super::infer::{load_config, load_weights};

/// The environment variable naming the checkpoint when `--weights` is not given.
pub const WEIGHTS_ENV: &str = "DAVGGT_WEIGHTS";

const WEIGHTS_ADVICE: &str = "the official VGGT weights are `model.safetensors` of the Hugging \
Face model `facebook/VGGT-1B` (https://huggingface.co/facebook/VGGT-1B, about 5.03 GB, f32; \
non-commercial licence, CC BY-NC 4.0 per the model card; a commercial variant \
`facebook/VGGT-1B-Commercial` is gated). Download it, then pass `--weights PATH` or set \
DAVGGT_WEIGHTS=PATH (or run with `--random-weights` to try the pipeline without them)";

#[derive(clap::Args)]
pub struct Args {
    /// Image files and/or directories of images.
    #[arg(required = true, num_args = 1..)]
    images: Vec<String>,
    /// Checkpoint (safetensors with the official key names); default $DAVGGT_WEIGHTS.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Seeded random weights of the configured shapes instead of a checkpoint.
    #[arg(long, conflicts_with = "weights")]
    random_weights: bool,
    /// Model description (`vggt-golden-config/1`); default VGGT-1B.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Results directory.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing non-empty results directory.
    #[arg(long)]
    overwrite: bool,
    #[arg(long, value_enum, default_value_t = PartitionMode::Da)]
    partition: PartitionMode,
    /// Frames per chunk (c); K = ⌊N / c⌋ chunks.
    #[arg(long, default_value_t = 50)]
    chunk_size: usize,
    /// Seed of the partition, of the point subsampling and of `--random-weights`.
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// Outer passes of the swap searches.
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// The primary anchor frame (input index), at position 0 of every chunk.
    #[arg(long, default_value_t = 0)]
    anchor: usize,
    /// Anchors in total (farthest-point picks on dissimilarity), pooled in the Sim(3) fit.
    #[arg(long, default_value_t = 1)]
    anchors: usize,
    #[arg(long, value_enum, default_value_t = AlignArg::Sim3)]
    align: AlignArg,
    /// Preprocessing mode (the official `crop` or `pad`).
    #[arg(long, value_enum, default_value_t = PreprocessMode::Crop)]
    mode: PreprocessMode,
    /// Model input side (a multiple of 14; 518 officially).
    #[arg(long, default_value_t = 518)]
    size: usize,
    #[command(flatten)]
    device: DeviceArgs,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Keep points at or above this confidence percentile (0 keeps all).
    #[arg(long, default_value_t = 50.0)]
    conf_percentile: f64,
    /// Subsample the point cloud to at most this many points.
    #[arg(long)]
    max_points: Option<usize>,
    /// Also write COLMAP `sparse/0/*.bin`.
    #[arg(long)]
    colmap_binary: bool,
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum AlignArg {
    /// Confidence-weighted robust Sim(3) on the anchors' depth (rotation, translation, scale).
    Sim3,
    /// The released code's arithmetic (for reproducing the paper).
    Authors,
}

/// The checkpoint to use, or the advice on where to get it.
fn weights_path(a: &Args) -> Result<Option<PathBuf>> {
    if a.random_weights {
        return Ok(None);
    }
    let p = match &a.weights {
        Some(p) => p.clone(),
        None => match std::env::var_os(WEIGHTS_ENV) {
            Some(p) if !p.is_empty() => PathBuf::from(p),
            _ => bail!("no VGGT weights given: {WEIGHTS_ADVICE}"),
        },
    };
    if !p.is_file() {
        bail!(
            "weights file {} does not exist (or is not a file): {WEIGHTS_ADVICE}",
            p.display()
        );
    }
    Ok(Some(p))
}

fn check_out_dir(out: &Path, overwrite: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!("output {} exists and is not a directory", out.display());
    }
    let non_empty = std::fs::read_dir(out)
        .with_context(|| format!("reading {}", out.display()))?
        .next()
        .is_some();
    if non_empty && !overwrite {
        bail!(
            "output directory {} exists and is not empty; pass --overwrite to replace it",
            out.display()
        );
    }
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    // Cheap checks first.
    let weights_file = weights_path(&a)?;
    check_out_dir(&a.out, a.overwrite)?;
    if !(0.0..=100.0).contains(&a.conf_percentile) {
        bail!(
            "--conf-percentile {} is not within 0–100",
            a.conf_percentile
        );
    }
    let pre = PreprocessOptions {
        mode: a.mode,
        size: a.size,
    };
    pre.validate()?;
    let cfg = load_config(a.config.as_deref())?;
    let paths = images::discover(&a.images)?;
    if a.anchor >= paths.len() {
        bail!(
            "--anchor {} is out of range for {} image(s)",
            a.anchor,
            paths.len()
        );
    }

    let t0 = Instant::now();
    let frames = Arc::new(PreprocessedFrames::load(&paths, &pre)?);
    let t_pre = t0.elapsed().as_secs_f64();
    let weights = load_weights(weights_file.as_deref(), a.random_weights, a.seed, &cfg)?;
    let (recon, mut summary) = match a.device.open()? {
        Device::Cpu(host) => {
            let profiled = host.clone();
            let r = go::<Host>(host, &a, &cfg, &weights, frames.clone(), None)?;
            if let Some(p) = profiled.profile_report() {
                eprintln!("{p}");
            }
            r
        }
        Device::Gpu(gpu) => {
            let limit = gpu.limits.max_buffer_size;
            let profiled = gpu.clone();
            let r = go(gpu, &a, &cfg, &weights, frames.clone(), Some(limit))?;
            if let Some(p) = profiled.profile() {
                eprintln!("{}", p.report());
            }
            r
        }
    };
    drop(weights);
    summary.seconds.insert("preprocess".into(), t_pre);

    let t = Instant::now();
    let rec = to_export(&recon, &frames)?;
    drop(recon);
    let opts = ExportOptions {
        conf_filter: if a.conf_percentile > 0.0 {
            ConfFilter::Percentile(a.conf_percentile)
        } else {
            ConfFilter::None
        },
        max_points: a.max_points,
        colmap_binary: a.colmap_binary,
        seed: a.seed,
        overwrite: a.overwrite,
        ..ExportOptions::default()
    };
    let written = match export::export_all(&rec, &a.out, &opts) {
        Ok(w) => w,
        Err(e) => {
            // The long run is done: its figures are still worth reading.
            eprint!("{}", summary.to_text());
            let hint = if a.random_weights {
                " (random weights predict arbitrary cameras; a real checkpoint is needed for usable exports)"
            } else {
                ""
            };
            return Err(e.context(format!(
                "exporting into {}: nothing was written{hint}",
                a.out.display()
            )));
        }
    };
    summary
        .seconds
        .insert("export".into(), t.elapsed().as_secs_f64());
    summary.total_seconds = t0.elapsed().as_secs_f64();
    davggt::io::atomic::write_bytes(&a.out.join("summary.json"), summary.to_json().as_bytes())?;

    if a.json {
        println!("{}", summary.to_json());
    } else {
        print!("{}", summary.to_text());
        println!(
            "wrote {} file(s), {} point(s) to {}",
            written.files.len() + 1,
            written.points,
            a.out.display()
        );
    }
    Ok(())
}

fn go<B: Backend + MemoryProbe>(
    backend: B,
    a: &Args,
    cfg: &Config,
    weights: &Weights,
    frames: Arc<PreprocessedFrames>,
    limit: Option<u64>,
) -> Result<(pipeline::Reconstruction, Summary)> {
    let mut model = Vggt::new(&backend, cfg, weights)?;
    model.opts.max_tensor_bytes = limit;
    let (h, w) = davggt::pipeline::vggt::FrameSource::size(&*frames);
    // The largest pass, refused now rather than after the encode: every frame in one pass, or
    // the biggest of K = ⌊N/c⌋ balanced chunks (up to ⌈N/K⌉ frames) plus the anchors.
    let n = paths_len(&frames);
    let opts_k = ReconstructOptions::default().k_rule;
    let k = davggt::partition::split::num_chunks(n, a.chunk_size.max(1), opts_k);
    let per_pass = if a.partition == PartitionMode::None || k <= 1 {
        n
    } else {
        (n.div_ceil(k) + a.anchors).min(n)
    };
    model.check_sizes(per_pass, h, w)?;
    let mut chunk_model = VggtChunkModel::new(backend, model, Box::new(frames))?;
    let opts = ReconstructOptions {
        partition: a.partition,
        chunk_size: a.chunk_size,
        seed: a.seed,
        iters: a.iters,
        anchor: a.anchor,
        anchors: a.anchors,
        align: match a.align {
            AlignArg::Sim3 => AlignMode::Sim3,
            AlignArg::Authors => AlignMode::Authors,
        },
        fit: Sim3FitOptions::default(),
        ..ReconstructOptions::default()
    };
    let hidden = a.no_progress || !std::io::stderr().is_terminal();
    let mut bars = Bars::new(hidden);
    let mut on_event = |e: &Event| {
        // Hidden bars drop their notes; the user still reads them.
        if let (true, Event::Note(n)) = (hidden, e) {
            eprintln!("note: {n}");
        }
        bars.handle(e);
    };
    pipeline::reconstruct(&mut chunk_model, &opts, &mut on_event)
}

fn paths_len(frames: &PreprocessedFrames) -> usize {
    frames.infos().len()
}

/// The merged result as the exporters' host arrays, in input order.
fn to_export(
    r: &pipeline::Reconstruction,
    frames: &PreprocessedFrames,
) -> Result<export::Reconstruction> {
    let hw = r.h * r.w;
    let mut out = Vec::with_capacity(r.frames);
    for (i, info) in frames.infos().iter().enumerate().take(r.frames) {
        let e = &r.extrinsic[i * 12..(i + 1) * 12];
        let k = &r.intrinsic[i * 9..(i + 1) * 9];
        let mut extrinsic = [[0f64; 4]; 3];
        for (row, x) in extrinsic.iter_mut().enumerate() {
            for (col, v) in x.iter_mut().enumerate() {
                *v = e[row * 4 + col] as f64;
            }
        }
        let mut intrinsic = [[0f64; 3]; 3];
        for (row, x) in intrinsic.iter_mut().enumerate() {
            for (col, v) in x.iter_mut().enumerate() {
                *v = k[row * 3 + col] as f64;
            }
        }
        let world_points = r.world_points.as_ref().map(|p| {
            p[i * hw * 3..(i + 1) * hw * 3]
                .chunks_exact(3)
                .map(|v| [v[0], v[1], v[2]])
                .collect()
        });
        let world_points_conf = r
            .world_points_conf
            .as_ref()
            .map(|c| c[i * hw..(i + 1) * hw].to_vec());
        out.push(export::Frame {
            source: info.path.display().to_string(),
            original_size: (info.original_size[0] as u32, info.original_size[1] as u32),
            model_size: (r.w as u32, r.h as u32),
            window: frames.window(i),
            extrinsic,
            intrinsic,
            depth: r.depth[i * hw..(i + 1) * hw].to_vec(),
            depth_conf: r.depth_conf[i * hw..(i + 1) * hw].to_vec(),
            world_points,
            world_points_conf,
            colors: frames.colors(i),
        });
    }
    if out.len() != frames.infos().len() {
        bail!(
            "the pipeline returned {} frames for {} images",
            out.len(),
            frames.infos().len()
        );
    }
    let mut rec = export::Reconstruction::new(out);
    let anchor = r.anchors.first().copied().unwrap_or(0);
    rec.world_frame = WorldFrame::Aligned(format!(
        "chunk 0's VGGT world: the camera of its first frame, the anchor frame {anchor} (OpenCV axes: x right, y down, z forward), as VGGT predicts it; every other chunk aligned into it"
    ));
    Ok(rec)
}
