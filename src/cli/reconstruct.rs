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
use davggt::io::tensorfile::{self, TensorData};
use davggt::model::{Config, Vggt, Weights};
use davggt::ops::Backend;
use davggt::ops::host::Host;
use davggt::partition::RngKind;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::vggt::{MemoryProbe, VggtChunkModel};
use davggt::pipeline::{
    self, AlignMode, Bars, Event, PartitionMode, ReconstructOptions, Summary, TokenDtype,
};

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
    /// Seed of the partition, of the point subsampling and of `--random-weights` (the
    /// authors' default: 42).
    #[arg(long, default_value_t = 42)]
    seed: u64,
    /// Generator of the initial random split. `numpy` is NumPy's legacy MT19937
    /// `RandomState(seed).permutation`, the authors' split exactly; with `--align authors` it
    /// reproduces their partition.
    #[arg(long, value_enum, default_value_t = RngArg::Chacha)]
    rng: RngArg,
    /// Outer passes of both swap searches; 0 disables them (the authors' default: 5).
    #[arg(long, default_value_t = 5)]
    iters: usize,
    #[command(flatten)]
    pose: super::partition::PoseWeighting,
    /// Which chunks the pose-aware re-chunking searches: `remaining` freezes chunk 0 and reuses
    /// its results (the authors' scripts: `--rechunk_remaining_only`); `all` re-searches every
    /// chunk and runs chunk 0 again when its frames changed (their Python default).
    #[arg(long, value_enum, default_value_t = RechunkArg::Remaining)]
    rechunk: RechunkArg,
    /// The primary anchor frame (input index), at position 0 of every chunk. The authors'
    /// anchor selection (`select_anchors(N, 1, ...)`, any mode) is frame 0, the default.
    #[arg(long, default_value_t = 0)]
    anchor: usize,
    /// Anchors in total (farthest-point picks on dissimilarity), pooled in the Sim(3) fit.
    /// `--align authors` takes one, as released.
    #[arg(long, default_value_t = 1)]
    anchors: usize,
    #[arg(long, value_enum, default_value_t = AlignArg::Sim3)]
    align: AlignArg,
    /// Also write the merged `extrinsic` [N, 3, 4] and `intrinsic` [N, 3, 3] (f64, model
    /// pixels), `depth` and `depth_conf` [N, H, W] and the descriptor `similarity` [N, N] (when
    /// the run partitioned) to this safetensors file.
    #[arg(long, value_name = "FILE.safetensors")]
    dump: Option<PathBuf>,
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

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum AlignArg {
    /// Confidence-weighted robust Sim(3) on the anchors' depth (rotation, translation, scale).
    Sim3,
    /// The released DA-VGGT code end to end (for reproducing the paper): T_k = A_r·A_k⁻¹ on
    /// the left of the camera-from-world matrices, depth × the lower-median anchor-depth ratio,
    /// translations unscaled, f32 token cache. Add `--rng numpy` for the authors' split.
    Authors,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum RngArg {
    /// ChaCha8 (`seed_from_u64`).
    Chacha,
    /// NumPy's legacy `RandomState` (MT19937), as the authors' code.
    Numpy,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RechunkArg {
    /// Chunks 1..K−1 only; chunk 0 and its results are kept.
    Remaining,
    /// Every chunk, chunk 0 included.
    All,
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
    let dump = a.dump.as_ref().map(|_| dump_tensors(&recon));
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
    if let (Some(path), Some(tensors)) = (&a.dump, dump) {
        let mut meta = std::collections::BTreeMap::new();
        meta.insert("generator".into(), "davggt reconstruct".into());
        tensorfile::write_typed(path, &tensors, &meta)
            .with_context(|| format!("writing {}", path.display()))?;
    }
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
        rng: match a.rng {
            RngArg::Chacha => RngKind::ChaCha,
            RngArg::Numpy => RngKind::NumpyLegacy,
        },
        gamma: a.pose.gamma,
        epsilon: a.pose.epsilon,
        tau: a.pose.tau,
        rechunk_all: a.rechunk == RechunkArg::All,
        anchor: a.anchor,
        anchors: a.anchors,
        align: match a.align {
            AlignArg::Sim3 => AlignMode::Sim3,
            AlignArg::Authors => AlignMode::Authors,
        },
        fit: Sim3FitOptions::default(),
        // The authors keep the patch tokens at full precision between the DINO pass and the
        // chunks; the f16 cache's rounding would show in every chunk's output.
        token_dtype: if a.align == AlignArg::Authors {
            TokenDtype::F32
        } else {
            ReconstructOptions::default().token_dtype
        },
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

/// The merged arrays under the names and shapes of the authors' merged outputs: cameras in
/// f64 (the alignment's own precision), maps in f32.
fn dump_tensors(r: &pipeline::Reconstruction) -> Vec<(String, Vec<usize>, TensorData)> {
    let (n, h, w) = (r.frames, r.h, r.w);
    let mut t = vec![
        (
            "extrinsic".to_string(),
            vec![n, 3, 4],
            TensorData::F64(r.extrinsic_f64.clone()),
        ),
        (
            "intrinsic".to_string(),
            vec![n, 3, 3],
            TensorData::F64(r.intrinsic.iter().map(|&v| v as f64).collect()),
        ),
        (
            "depth".to_string(),
            vec![n, h, w],
            TensorData::F32(r.depth.clone()),
        ),
        (
            "depth_conf".to_string(),
            vec![n, h, w],
            TensorData::F32(r.depth_conf.clone()),
        ),
    ];
    if let Some(s) = &r.similarity {
        t.push((
            "similarity".to_string(),
            vec![n, n],
            TensorData::F32(s.clone()),
        ));
    }
    t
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
