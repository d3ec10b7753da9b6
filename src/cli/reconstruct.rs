//! `davggt reconstruct`: DA-VGGT over a folder of photos into a results directory.
//!
//! Every check that can fail cheaply (weights, output directory, images, model shapes) runs
//! before the long encode, so a typo never costs an hour of GPU time.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use davggt::geometry::align::Sim3FitOptions;
use davggt::io::export::{self, ColmapTracks, ConfFilter, ExportOptions};
use davggt::io::images;
use davggt::io::preprocess::PreprocessOptions;
use davggt::io::tensorfile::{self, TensorData};
use davggt::model::{Config, Vggt, Weights};
use davggt::ops::host::Host;
use davggt::partition::PartitionConfig;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::{self, AlignMode, Event, ReconstructOptions, Summary, TokenDtype};
use davggt::pipeline::{ChunkBackend, FrameSource, VggtChunkModel};
use davggt::scene::{FramePrediction, Reconstruction};

use super::args::{ModeArg, PartitionArg, RngArg};
use super::device::{Device, DeviceArgs};
use super::model_args::ModelArgs;
use super::progress::Bars;

#[derive(clap::Args)]
pub struct Args {
    /// Image files and/or directories of images.
    #[arg(required = true, num_args = 1..)]
    images: Vec<String>,
    #[command(flatten)]
    model: ModelArgs,
    /// Results directory.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing non-empty results directory.
    #[arg(long)]
    overwrite: bool,
    #[arg(long, value_enum, default_value_t = PartitionArg::Da)]
    partition: PartitionArg,
    /// Frames per chunk (c); K = ⌊N / c⌋ chunks.
    #[arg(long, default_value_t = PartitionConfig::default().chunk_size)]
    chunk_size: usize,
    /// Seed of the partition, of the point subsampling and of `--random-weights` (the
    /// authors' default: 42).
    #[arg(long, default_value_t = PartitionConfig::default().seed)]
    seed: u64,
    /// Generator of the initial random split. `numpy` is NumPy's legacy MT19937
    /// `RandomState(seed).permutation`, the authors' split exactly; with `--align authors` it
    /// reproduces their partition.
    #[arg(long, value_enum, default_value_t = RngArg::Chacha)]
    rng: RngArg,
    /// Outer passes of both swap searches; 0 disables them (the authors' default: 5).
    #[arg(long, default_value_t = PartitionConfig::default().iters)]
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
    #[arg(long, value_enum, default_value_t = ModeArg::Crop)]
    mode: ModeArg,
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
    /// COLMAP observations: `geometric` links each point to the pixels of other frames whose
    /// predicted depth agrees (multi-view tracks, for `colmap bundle_adjuster`); `none` observes
    /// each point once, by the frame it came from.
    #[arg(long, value_enum, default_value_t = ColmapTracksArg::Geometric)]
    colmap_tracks: ColmapTracksArg,
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ColmapTracksArg {
    /// Multi-view tracks where the predicted depths agree.
    Geometric,
    /// One observation per point, by its own frame.
    None,
}

impl From<ColmapTracksArg> for ColmapTracks {
    fn from(a: ColmapTracksArg) -> Self {
        match a {
            ColmapTracksArg::Geometric => ColmapTracks::Geometric,
            ColmapTracksArg::None => ColmapTracks::SourceFrame,
        }
    }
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

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RechunkArg {
    /// Chunks 1..K−1 only; chunk 0 and its results are kept.
    Remaining,
    /// Every chunk, chunk 0 included.
    All,
}

/// The checkpoint to use, or the advice on where to get it.
/// Debug builds only, for the interruption tests: `DAVGGT_TEST_EXPORT_PAUSE_MS=N` pauses the
/// export N ms after its first file, announcing it on stderr, so a test can signal the process
/// while the staging folder exists.
fn test_pause() -> impl FnMut(&Path) -> Result<()> {
    let pause_ms: Option<u64> = if cfg!(debug_assertions) {
        std::env::var("DAVGGT_TEST_EXPORT_PAUSE_MS")
            .ok()
            .and_then(|v| v.parse().ok())
    } else {
        None
    };
    let mut first = true;
    move |file: &Path| {
        if let Some(ms) = pause_ms
            && std::mem::take(&mut first)
        {
            eprintln!("test hook: export paused after {}", file.display());
            std::thread::sleep(std::time::Duration::from_millis(ms));
        }
        Ok(())
    }
}

/// Whether `path` can be created: its nearest existing ancestor must be a folder this user may
/// write in. Checked before the model runs, so a typo costs nothing.
fn check_creatable(path: &Path, flag: &str) -> Result<()> {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut anc = abs.parent();
    while let Some(p) = anc {
        if p.exists() {
            if !p.is_dir() {
                bail!(
                    "{flag} {}: cannot be created, {} is a file",
                    path.display(),
                    p.display()
                );
            }
            #[cfg(unix)]
            {
                use std::os::unix::ffi::OsStrExt;
                let c = std::ffi::CString::new(p.as_os_str().as_bytes())?;
                // SAFETY: a NUL-terminated path; access only reads it.
                if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } != 0 {
                    bail!(
                        "{flag} {}: cannot be created, {} is not writable",
                        path.display(),
                        p.display()
                    );
                }
            }
            return Ok(());
        }
        anc = p.parent();
    }
    Ok(())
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
    check_out_dir(&a.out, a.overwrite)?;
    check_creatable(&a.out, "--out")?;
    if let Some(d) = &a.dump {
        if d.is_dir() {
            bail!("--dump {} is a folder; give a file path", d.display());
        }
        check_creatable(d, "--dump")?;
    }
    if !(0.0..=100.0).contains(&a.conf_percentile) {
        bail!(
            "--conf-percentile {} is not within 0–100",
            a.conf_percentile
        );
    }
    let pre = PreprocessOptions {
        mode: a.mode.into(),
        size: a.size,
    };
    pre.validate()?;
    let cfg = a.model.config()?;
    let paths = images::discover(&a.images)?;
    if a.anchor >= paths.len() {
        bail!(
            "--anchor {} is out of range for {} image(s)",
            a.anchor,
            paths.len()
        );
    }
    // Last of them: on first use it downloads the weights from the Hub.
    let weights_file = a.model.weights_file()?;

    let t0 = Instant::now();
    let frames = PreprocessedFrames::load(&paths, &pre)?;
    let t_pre = t0.elapsed().as_secs_f64();
    let weights = a.model.weights(weights_file.as_deref(), a.seed, &cfg)?;
    // The run's own GPU draws the preview; a CPU run opens an adapter for it afterwards.
    let mut preview_gpu = None;
    let (recon, mut summary) = match a.device.open()? {
        Device::Cpu(host) => {
            let profiled = host.clone();
            let r = go::<Host>(host, &a, &cfg, &weights, frames, None)?;
            if let Some(p) = profiled.profile_report() {
                eprintln!("{p}");
            }
            r
        }
        Device::Gpu(gpu) => {
            preview_gpu = Some(gpu.clone());
            let limit = gpu.limits.max_buffer_size;
            let profiled = gpu.clone();
            let r = go(gpu, &a, &cfg, &weights, frames, Some(limit))?;
            if let Some(p) = profiled.profile() {
                eprintln!("{}", p.report());
            }
            r
        }
    };
    drop(weights);
    summary.seconds.insert("preprocess".into(), t_pre);

    let t = Instant::now();
    let dump = a.dump.as_ref().map(|_| dump_tensors(&recon));
    let opts = ExportOptions {
        conf_filter: if a.conf_percentile > 0.0 {
            ConfFilter::Percentile(a.conf_percentile)
        } else {
            ConfFilter::None
        },
        max_points: a.max_points,
        colmap_binary: a.colmap_binary,
        colmap_tracks: a.colmap_tracks.into(),
        seed: a.seed,
        overwrite: a.overwrite,
        ..ExportOptions::default()
    };
    let written = match export::export_all_with(&recon, &a.out, &opts, &mut test_pause()) {
        Ok(w) => w,
        Err(e) => {
            // The long run is done: its figures are still worth reading.
            eprint!("{}", summary.to_text_without_notes());
            let hint = if a.model.random_weights {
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
    for n in &written.notes {
        eprintln!("note: {n}");
    }
    summary.notes.extend(written.notes.iter().cloned());
    for r in &written.reclaimed {
        eprintln!("note: removed {r}, left beside the output by an interrupted run");
    }
    if let (Some(path), Some(tensors)) = (&a.dump, dump) {
        let mut meta = std::collections::BTreeMap::new();
        meta.insert("generator".into(), "davggt reconstruct".into());
        tensorfile::write_typed(path, &tensors, &meta)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    summary
        .seconds
        .insert("export".into(), t.elapsed().as_secs_f64());
    let t = Instant::now();
    // A picture to check the run by is worth a try, never a failed run.
    let preview = match super::render::write_preview(&a.out, preview_gpu.as_ref()) {
        Ok(name) => Some(name),
        Err(e) => {
            let note = format!("{} was not drawn: {e:#}", super::render::PREVIEW_FILE);
            eprintln!("note: {note}");
            summary.notes.push(note);
            None
        }
    };
    drop(preview_gpu);
    summary
        .seconds
        .insert("preview".into(), t.elapsed().as_secs_f64());
    summary.total_seconds = t0.elapsed().as_secs_f64();
    let mut doc = serde_json::to_value(&summary).context("serialising the summary")?;
    doc["preview"] = preview.into();
    let doc = serde_json::to_string_pretty(&doc).context("serialising the summary")?;
    davggt::io::atomic::write_bytes(&a.out.join("summary.json"), doc.as_bytes())?;

    if a.json {
        println!("{doc}");
    } else {
        print!("{}", summary.to_text_without_notes());
        println!(
            "wrote {} file(s), {} point(s) to {}",
            written.files.len() + 1 + usize::from(preview.is_some()),
            written.points,
            a.out.display()
        );
    }
    Ok(())
}

fn go<B: ChunkBackend>(
    backend: B,
    a: &Args,
    cfg: &Config,
    weights: &Weights,
    frames: PreprocessedFrames,
    limit: Option<u64>,
) -> Result<(Reconstruction, Summary)> {
    let mut model = Vggt::new(&backend, cfg, weights)?;
    model.opts.max_tensor_bytes = limit;
    let size = frames.size();
    let (h, w) = (size.height, size.width);
    let n = frames.len();
    let opts = ReconstructOptions {
        partition: a.partition.into(),
        chunk_size: a.chunk_size,
        seed: a.seed,
        iters: a.iters,
        rng: a.rng.into(),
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
    // The largest pass is refused now rather than after the encode.
    model.check_sizes(opts.largest_pass(n), h, w)?;
    let mut chunk_model = VggtChunkModel::new(backend, model, Box::new(frames))?;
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
fn dump_tensors(r: &Reconstruction) -> Vec<(String, Vec<usize>, TensorData)> {
    let n = r.frames.len();
    let (h, w) = (r.frames[0].height, r.frames[0].width);
    let all = |f: &dyn Fn(&FramePrediction) -> &[f32]| -> Vec<f32> {
        r.frames.iter().flat_map(|p| f(p).iter().copied()).collect()
    };
    let mut t = vec![
        (
            "extrinsic".to_string(),
            vec![n, 3, 4],
            TensorData::F64(
                r.chunking
                    .extrinsics_f64
                    .iter()
                    .flatten()
                    .flatten()
                    .copied()
                    .collect(),
            ),
        ),
        (
            "intrinsic".to_string(),
            vec![n, 3, 3],
            TensorData::F64(
                r.frames
                    .iter()
                    .flat_map(|p| p.camera.intrinsics.to_matrix().into_iter().flatten())
                    .collect(),
            ),
        ),
        (
            "depth".to_string(),
            vec![n, h, w],
            TensorData::F32(all(&|p| &p.depth)),
        ),
        (
            "depth_conf".to_string(),
            vec![n, h, w],
            TensorData::F32(all(&|p| &p.depth_conf)),
        ),
    ];
    if let Some(s) = &r.chunking.similarity {
        t.push((
            "similarity".to_string(),
            vec![n, n],
            TensorData::F32(s.clone()),
        ));
    }
    t
}
