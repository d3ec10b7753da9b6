//! `davggt plan`: the first stage of a staged reconstruction. Everything before the other
//! chunks (frames, descriptors, partition, the reference chunk 0, soft poses, refinement) into a
//! work directory that `run-chunk` and `merge` read.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::stages;
use davggt::pipeline::work::{InputFile, ModelIdentity, Provenance, WeightsIdentity, WorkDir};

use super::chunk_model::with_chunk_model;
use super::device::DeviceArgs;
use super::memory_check::check_run_memory;
use super::model_args::ModelArgs;
use super::pipeline_args::PipelineArgs;
use super::reconstruct::progress_printer;
use super::results::check_creatable;

#[derive(clap::Args)]
pub struct Args {
    /// Image files and/or directories of images.
    #[arg(required = true, num_args = 1..)]
    images: Vec<String>,
    /// The work directory (on a filesystem every chunk job can read and write).
    #[arg(long)]
    work: PathBuf,
    /// Replace a plan of other inputs or settings (its chunk results become stale), or plan
    /// again a plan that is already there.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    pipeline: PipelineArgs,
    #[command(flatten)]
    device: DeviceArgs,
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
}

/// The model's identity: the description it was read from and the weights' digest.
pub fn model_identity(model: &ModelArgs, seed: u64) -> Result<ModelIdentity> {
    let cfg = model.config()?;
    let source = match &model.config {
        Some(p) => std::path::absolute(p)?.display().to_string(),
        None => "VGGT-1B (built in)".to_string(),
    };
    let weights = match model.weights_file()? {
        Some(p) => WeightsIdentity::checkpoint(&p)?,
        None => WeightsIdentity::Random { seed },
    };
    Ok(ModelIdentity::new(source, &cfg, weights))
}

pub fn run(a: Args) -> Result<()> {
    check_creatable(&a.work, "--work")?;
    let cfg = a.model.config()?;
    let (pre, paths) = a.pipeline.checked_inputs(&a.images)?;
    check_run_memory(
        &a.device,
        &a.model,
        &cfg,
        &a.pipeline.options(),
        &pre,
        &paths,
    )?;
    // Last of the cheap checks: on first use it downloads the weights from the Hub.
    let weights_file = a.model.weights_file()?;
    let opts = a.pipeline.options();
    let seed = a.pipeline.seed;
    let provenance = Provenance {
        cwd: std::env::current_dir()?,
        inputs: paths
            .iter()
            .map(|p| InputFile::read(p))
            .collect::<Result<_>>()?,
        model: model_identity(&a.model, seed)?,
        preprocess: pre,
        options: opts.clone(),
        device: String::new(),
    };
    let work = WorkDir::new(&a.work);
    if let Some(m) = stages::existing_plan(&work, &provenance, a.force)? {
        println!(
            "{} already holds this plan ({} chunks); nothing to do (--force plans again)",
            a.work.display(),
            m.chunks()
        );
        return Ok(());
    }

    let t0 = Instant::now();
    let frames = PreprocessedFrames::load(&paths, &pre)?;
    let t_pre = t0.elapsed().as_secs_f64();
    let weights = a.model.weights(weights_file.as_deref(), seed, &cfg)?;
    let largest = opts.largest_pass(paths.len());
    let mut on_event = progress_printer(a.no_progress);
    let m = with_chunk_model(
        &a.device,
        &cfg,
        &weights,
        Box::new(frames),
        largest,
        None,
        |model, device| {
            let provenance = Provenance {
                device: device.to_string(),
                ..provenance
            };
            stages::plan_work(model, provenance, &work, &mut on_event)
        },
    )?;
    let kk = m.chunks();
    println!(
        "planned {} frames in {kk} chunk(s) {:?} into {} (preprocess {t_pre:.3} s, total {:.3} s); chunk 0 is done",
        m.frames,
        m.layout.chunks.iter().map(Vec::len).collect::<Vec<_>>(),
        a.work.display(),
        t0.elapsed().as_secs_f64()
    );
    if kk > 1 {
        println!(
            "next: davggt run-chunk {} --chunk K for K in 1..{}, then davggt merge {} --out RESULTS",
            a.work.display(),
            kk - 1,
            a.work.display()
        );
    } else {
        println!("next: davggt merge {} --out RESULTS", a.work.display());
    }
    Ok(())
}
