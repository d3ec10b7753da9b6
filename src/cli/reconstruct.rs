//! `davggt reconstruct`: DA-VGGT over a folder of photos into a results directory.
//!
//! Every check that can fail cheaply (weights, output directory, images, model shapes) runs
//! before the long encode, so a typo never costs an hour of GPU time.

use std::io::IsTerminal;
use std::time::Instant;

use anyhow::Result;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::{self, Event};

use super::chunk_model::with_chunk_model;
use super::device::DeviceArgs;
use super::memory_check::check_run_memory;
use super::model_args::ModelArgs;
use super::pipeline_args::PipelineArgs;
use super::progress::Bars;
use super::results::ResultsArgs;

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
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
}

pub fn run(a: Args) -> Result<()> {
    // Cheap checks first.
    a.results.check()?;
    let cfg = a.model.config()?;
    let (pre, paths) = a.pipeline.checked_inputs(&a.images)?;
    let estimated_peak = check_run_memory(
        &a.device,
        &a.model,
        &cfg,
        &a.pipeline.options(),
        &pre,
        &paths,
    )?;
    // Last of them: on first use it downloads the weights from the Hub.
    let weights_file = a.model.weights_file()?;

    let t0 = Instant::now();
    let frames = PreprocessedFrames::load(&paths, &pre)?;
    let t_pre = t0.elapsed().as_secs_f64();
    let seed = a.pipeline.seed;
    let weights = a.model.weights(weights_file.as_deref(), seed, &cfg)?;
    let opts = a.pipeline.options();
    let largest = opts.largest_pass(paths.len());
    let mut on_event = progress_printer(a.no_progress);
    let (recon, mut summary) = with_chunk_model(
        &a.device,
        &cfg,
        &weights,
        Box::new(frames),
        largest,
        |m, _| pipeline::reconstruct(m, &opts, &mut on_event),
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
