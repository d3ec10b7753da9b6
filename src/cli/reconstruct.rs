//! `davggt reconstruct`: DA-VGGT over a folder of photos into a results directory.
//!
//! Every check that can fail cheaply (weights, output directory, images, model shapes) runs
//! before the long encode, so a typo never costs an hour of GPU time.

use std::io::IsTerminal;
use std::time::Instant;

use anyhow::Result;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::{self, ChunkDevices, ChunkWorker, Event};

use super::chunk_model::open_chunk_worker;
use super::chunk_model::{TrackerSpec, with_chunk_model};
use super::device::{DeviceArgs, DeviceKind};
use super::devices::DevicesArgs;
use super::host_memory::{HostMemoryArgs, spill_dir_for};
use super::memory_check::check_run_memory;
use super::model_args::ModelArgs;
use super::pipeline_args::PipelineArgs;
use super::progress::Bars;
use super::results::ResultsArgs;
use super::track_args::TrackArgs;
use davggt::pipeline::point_tracks::{TrackFilter, grid_queries, join_chunk_tracks};

#[derive(clap::Args)]
pub struct Args {
    /// Image files and/or directories of images.
    #[arg(required = true, num_args = 1..)]
    images: Vec<String>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    results: ResultsArgs,
    #[command(flatten)]
    pipeline: PipelineArgs,
    #[command(flatten)]
    device: DeviceArgs,
    #[command(flatten)]
    devices: DevicesArgs,
    #[command(flatten)]
    host: HostMemoryArgs,
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
    /// Also follow a grid of points of the anchor frame through every chunk with VGGT's track
    /// head, and add them to the COLMAP model as multi-view tracks beside the geometric ones.
    #[arg(long)]
    tracks: bool,
    /// Points per side of that grid (`--tracks`).
    #[arg(long, default_value_t = 16, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=64))]
    track_grid: usize,
    /// Least visibility probability of a tracked observation (`--tracks`).
    #[arg(long, default_value_t = TrackFilter::default().min_vis)]
    track_min_vis: f32,
    /// Least confidence probability of a tracked observation (`--tracks`).
    #[arg(long, default_value_t = TrackFilter::default().min_conf)]
    track_min_conf: f32,
    #[command(flatten)]
    track: TrackArgs,
}

pub fn run(a: Args) -> Result<()> {
    // Cheap checks first.
    a.results.check()?;
    let cfg = a.model.config()?;
    if a.track.given() && !a.tracks {
        anyhow::bail!("--track-config, --track-weights and --track-iters apply with --tracks");
    }
    let filter = TrackFilter {
        min_vis: a.track_min_vis,
        min_conf: a.track_min_conf,
    };
    for (name, v) in [
        ("--track-min-vis", filter.min_vis),
        ("--track-min-conf", filter.min_conf),
    ] {
        if !(0.0..=1.0).contains(&v) {
            anyhow::bail!("{name} {v} is not a probability in [0, 1]");
        }
    }
    let track_cfg = if a.tracks {
        Some(a.track.config(&cfg)?)
    } else {
        None
    };
    let chosen = a.devices.chosen(&a.device)?.unwrap_or_default();
    if a.tracks && chosen.len() > 1 {
        anyhow::bail!("--tracks runs on one device; it does not go with several --devices yet");
    }
    // Each device of `--devices` is the GPU on that adapter; the first runs every stage.
    let on_adapter = |adapter: usize| DeviceArgs {
        device: DeviceKind::Gpu,
        adapter_index: Some(adapter),
        ..a.device.clone()
    };
    let main_device = chosen
        .first()
        .map_or_else(|| a.device.clone(), |d| on_adapter(d.adapter));
    let (pre, paths) = a.pipeline.checked_inputs(&a.images)?;
    let mut opts = a.pipeline.options();
    a.host.apply(&mut opts, &cfg, &pre, &paths)?;
    opts.spill_dir = Some(spill_dir_for(&a.results.out));
    // Only the dump writes the similarity out.
    opts.keep_similarity = a.results.dump.is_some();
    let estimated_peak = check_run_memory(&main_device, &a.model, &cfg, &opts, &pre, &paths)?;
    // Last of them: on first use it downloads the weights from the Hub.
    let weights_file = a.model.weights_file()?;

    let t0 = Instant::now();
    let frames = PreprocessedFrames::load(&paths, &pre)?;
    let t_pre = t0.elapsed().as_secs_f64();
    let seed = a.pipeline.seed;
    let weights = a.model.weights(weights_file.as_deref(), seed, &cfg)?;
    let tracker = match track_cfg {
        Some(t) => Some(TrackerSpec {
            weights: a.track.weights(&t, weights_file.as_deref(), seed)?,
            queries: grid_queries(davggt::pipeline::FrameSource::size(&frames), a.track_grid),
            cfg: t,
        }),
        None => None,
    };
    let tracking = tracker.is_some();
    let largest = opts.largest_pass(paths.len());
    let mut on_event = progress_printer(a.no_progress);
    let (n, size) = (paths.len(), davggt::pipeline::FrameSource::size(&frames));
    // Workers borrow the configuration and the weights from their threads.
    let (worker_cfg, worker_weights) = (&cfg, &weights);
    let (recon, mut summary) = with_chunk_model(
        &main_device,
        &cfg,
        &weights,
        Box::new(frames),
        largest,
        tracker,
        |m, _| {
            let devices = (chosen.len() > 1).then(|| ChunkDevices {
                main: chosen[0].name.clone(),
                others: chosen[1..]
                    .iter()
                    .map(|d| {
                        let device = on_adapter(d.adapter);
                        ChunkWorker {
                            name: d.name.clone(),
                            open: Box::new(move || {
                                open_chunk_worker(
                                    &device,
                                    worker_cfg,
                                    worker_weights,
                                    n,
                                    size,
                                    largest,
                                )
                            }),
                        }
                    })
                    .collect(),
            });
            let (mut recon, summary) =
                pipeline::reconstruct_stored(m, devices, &opts, &mut on_event)?;
            if tracking {
                recon.point_tracks = join_chunk_tracks(&summary.chunks, &m.chunk_tracks(), filter);
                let obs: usize = recon
                    .point_tracks
                    .iter()
                    .map(|t| t.observations.len())
                    .sum();
                eprintln!(
                    "track head: {} of {} grid points kept in two or more frames ({obs} observations)",
                    recon.point_tracks.len(),
                    a.track_grid * a.track_grid
                );
            }
            Ok((recon, summary))
        },
    )?;
    drop(weights);
    summary.seconds.insert("preprocess".into(), t_pre);
    summary.estimated_peak_bytes = estimated_peak;
    a.results
        .write(&recon, summary, seed, Some(t0), a.model.random_weights)
}

/// The progress bars (hidden with `--no-progress` or off a terminal, where notes are printed
/// as they come).
pub fn progress_printer(no_progress: bool) -> impl FnMut(&Event) {
    let hidden = no_progress || !std::io::stderr().is_terminal();
    let mut bars = Bars::new(hidden);
    move |e: &Event| {
        // Hidden bars drop their notes; the user still reads them.
        if let (true, Event::Note(n)) = (hidden, e) {
            eprintln!("note: {n}");
        }
        bars.handle(e);
    }
}
