//! `davggt run-chunk`: one or more chunks of a plan, each into `WORK/chunks/K.safetensors`. Chunk
//! jobs may run in any order, at the same time, on different machines sharing the work
//! directory; a chunk already done is skipped.

use std::path::PathBuf;

use anyhow::{Context, Result, bail, ensure};
use davggt::pipeline::MemoryFrames;
use davggt::pipeline::stages::{self, ChunkOutcome};
use davggt::pipeline::work::{ChunkState, WorkDir};

use super::chunk_model::with_chunk_model;
use super::device::DeviceArgs;
use super::model_args::ModelArgs;
use super::plan::model_identity;

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("which").required(true).args(["chunk", "chunks"])))]
pub struct Args {
    /// The work directory `davggt plan` wrote.
    work: PathBuf,
    /// The chunk to run (1..K−1; chunk 0 is run by the plan).
    #[arg(long)]
    chunk: Option<usize>,
    /// Several chunks, one after another: a list of numbers and ranges, e.g. `3,7-9`.
    #[arg(long, value_name = "LIST")]
    chunks: Option<String>,
    /// Run chunks again even when their result is there.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    device: DeviceArgs,
}

/// `3,7-9` → [3, 7, 8, 9], in the order given, each once.
pub fn parse_chunk_list(s: &str) -> Result<Vec<usize>> {
    let mut out: Vec<usize> = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |t: &str| -> Result<usize> {
            t.trim()
                .parse()
                .with_context(|| format!("--chunks {s:?}: {t:?} is not a chunk number"))
        };
        let range = match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                ensure!(a <= b, "--chunks {s:?}: the range {part} is empty");
                a..=b
            }
            None => {
                let a = num(part)?;
                a..=a
            }
        };
        for k in range {
            if !out.contains(&k) {
                out.push(k);
            }
        }
    }
    ensure!(!out.is_empty(), "--chunks {s:?} names no chunk");
    Ok(out)
}

pub fn run(a: Args) -> Result<()> {
    let work = WorkDir::new(&a.work);
    let m = work.read_manifest()?;
    let list = match (&a.chunk, &a.chunks) {
        (Some(k), _) => vec![*k],
        (None, Some(s)) => parse_chunk_list(s)?,
        (None, None) => bail!("give --chunk K or --chunks LIST"),
    };
    for &k in &list {
        m.chunk_frames(k)?;
    }
    if m.davggt_version != env!("CARGO_PKG_VERSION") {
        eprintln!(
            "note: the plan was made by davggt {}, this is {}: the chunks' bits may differ from a single run's",
            m.davggt_version,
            env!("CARGO_PKG_VERSION")
        );
    }
    let seed = m.provenance.options.seed;
    let identity = model_identity(&a.model, seed)?;
    m.provenance
        .model
        .check_same(&identity)
        .with_context(|| format!("{} was planned with another model", a.work.display()))?;
    let todo: Vec<usize> = list
        .iter()
        .copied()
        .filter(|&k| a.force || !matches!(work.chunk_state(k, &m), ChunkState::Done(_)))
        .collect();
    for k in list.iter().filter(|k| !todo.contains(k)) {
        println!(
            "chunk {k}: already done ({})",
            work.chunk_path(*k).display()
        );
    }
    if todo.is_empty() {
        return Ok(());
    }
    // The chunks' own photos are read through before the model is loaded.
    for &k in &todo {
        stages::check_inputs(&m, m.chunk_frames(k)?.iter().copied())
            .with_context(|| format!("{} cannot run chunk {k}", a.work.display()))?;
    }
    let cfg = a.model.config()?;
    let weights = a
        .model
        .weights(a.model.weights_file()?.as_deref(), seed, &cfg)?;
    // Chunks run from the planned tokens: the model needs the frames' size, not their pixels.
    let size = m.image_size;
    let source = MemoryFrames {
        h: size.height,
        w: size.width,
        images: Vec::new(),
    };
    let largest = todo
        .iter()
        .map(|&k| m.layout.chunks[k].len())
        .max()
        .unwrap_or(1);
    with_chunk_model(
        &a.device,
        &cfg,
        &weights,
        Box::new(source),
        largest,
        None,
        |model, device| {
            for &k in &todo {
                match stages::run_work_chunk(model, &work, &m, k, device, a.force)? {
                    ChunkOutcome::Ran { seconds } => println!(
                        "chunk {k}: {} frames in {seconds:.3} s → {}",
                        m.layout.chunks[k].len(),
                        work.chunk_path(k).display()
                    ),
                    ChunkOutcome::AlreadyDone => {
                        println!("chunk {k}: already done ({})", work.chunk_path(k).display())
                    }
                }
            }
            Ok(())
        },
    )
}
