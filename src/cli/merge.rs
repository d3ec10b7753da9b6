//! `davggt merge`: the last stage of a staged reconstruction. Every chunk's result aligned into
//! chunk 0's world and merged, then the exports and `summary.json`, as `reconstruct` writes
//! them.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use davggt::pipeline::FrameSource;
use davggt::pipeline::sources::PreprocessedFrames;
use davggt::pipeline::stages;
use davggt::pipeline::work::{WeightsIdentity, WorkDir};

use super::host_memory::HostMemoryArgs;
use super::reconstruct::progress_printer;
use super::results::ResultsArgs;

#[derive(clap::Args)]
pub struct Args {
    /// The work directory `davggt plan` wrote and `run-chunk` filled.
    work: PathBuf,
    #[command(flatten)]
    results: ResultsArgs,
    #[command(flatten)]
    host: HostMemoryArgs,
    /// No progress bars.
    #[arg(long)]
    no_progress: bool,
}

pub fn run(a: Args) -> Result<()> {
    a.results.check()?;
    a.host.bytes()?;
    let work = WorkDir::new(&a.work);
    let m = work.read_manifest()?;
    let frame_budget =
        a.host
            .frame_budget_for_merge(&m.provenance.options, m.frames, m.image_size)?;
    let bad = stages::unmerged_chunks(&work, &m);
    if !bad.is_empty() {
        bail!(
            "{} cannot be merged yet, nothing was written: {}",
            a.work.display(),
            bad.join("; ")
        );
    }
    let inputs = &m.provenance.inputs;
    stages::check_inputs(&m, 0..inputs.len())
        .with_context(|| format!("{} cannot be merged", a.work.display()))?;
    let t = Instant::now();
    let paths: Vec<PathBuf> = inputs.iter().map(|f| f.absolute.clone()).collect();
    let frames = PreprocessedFrames::load(&paths, &m.provenance.preprocess)?;
    ensure!(
        frames.size() == m.image_size,
        "the photos preprocess to {:?}, the plan's frames were {:?}",
        frames.size(),
        m.image_size
    );
    let photos = (0..inputs.len())
        .map(|i| {
            // Named as the user named it at plan time, as `reconstruct` names it.
            let mut p = frames.photo(i)?;
            p.source = inputs[i].path.clone();
            Ok(p)
        })
        .collect::<Result<Vec<_>>>()?;
    drop(frames);
    let t_pre = t.elapsed().as_secs_f64();
    if m.provenance.cwd != std::env::current_dir()?
        && inputs
            .iter()
            .any(|f| f.path != f.absolute.display().to_string())
    {
        eprintln!(
            "note: the photos were named relative to {}; the exports name them so",
            m.provenance.cwd.display()
        );
    }
    let mut on_event = progress_printer(a.no_progress);
    let (recon, mut summary) = stages::merge_work(&work, &m, photos, frame_budget, &mut on_event)?;
    summary.seconds.insert("preprocess".into(), t_pre);
    summary.total_seconds += t_pre;
    let random = matches!(m.provenance.model.weights, WeightsIdentity::Random { .. });
    a.results
        .write(&recon, summary, m.provenance.options.seed, None, random)
}
