//! The pipeline as three stages with files between them, so the chunks can run on many
//! machines: [`plan_work`] (everything up to the final chunk 0), [`run_work_chunk`] (one other
//! chunk, in any order, concurrently) and [`merge_work`] (alignment and merge). They call the
//! stage functions `reconstruct` calls, on values read back bit for bit, so the exports are
//! `reconstruct`'s byte for byte.

use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};

use super::chunk_model::{self, ChunkModel};
use super::frame_store::FrameStore;
use super::options::ReconstructOptions;
use super::progress::{Event, Stage};
use super::run::{self, Reporter, StoredReconstruction};
use super::summary::Summary;
use super::work::{ChunkMeta, ChunkState, FORMAT, Manifest, Provenance, WorkDir};
use crate::scene::Photo;

/// The plan already in `work` when it is one of `provenance` (the device aside: a plan
/// repeated on another device is the same plan); `None` when there is none or `force` replaces
/// it. Another plan is refused unless `force`, so a typo does not discard finished chunks.
pub fn existing_plan(
    work: &WorkDir,
    provenance: &Provenance,
    force: bool,
) -> Result<Option<Manifest>> {
    if force || !work.manifest_path().exists() {
        return Ok(None);
    }
    let old = work
        .read_manifest()
        .map_err(|e| e.context("pass --force to replace it"))?;
    let same = Provenance {
        device: old.provenance.device.clone(),
        ..provenance.clone()
    };
    if old.provenance == same {
        return Ok(Some(old));
    }
    bail!(
        "{} holds a plan of other inputs, model or settings; pass --force to replace it (its chunk results then count as stale)",
        work.root().display()
    )
}

/// The plan stage: frames, descriptors, partition, chunk 0 (saved as its result), soft poses,
/// refinement; every chunk's tokens, then `plan.json` last. Any earlier `plan.json` is removed
/// first, so an interrupted plan leaves no plan to run rather than an old one beside new
/// tokens.
pub fn plan_work(
    model: &mut dyn ChunkModel,
    provenance: Provenance,
    work: &WorkDir,
    progress: &mut dyn FnMut(&Event),
) -> Result<Manifest> {
    work.remove_manifest()?;
    let opts = &provenance.options;
    let planned = run::plan(model, opts, progress)?;
    let layout = &planned.layout;
    let token_sha256 = layout
        .chunks
        .iter()
        .enumerate()
        .map(|(k, frames)| {
            let tokens = planned.cache.gather(frames)?;
            work.write_tokens(k, &tokens, opts.token_dtype)
        })
        .collect::<Result<Vec<_>>>()?;
    let n = provenance.inputs.len();
    let similarity_sha256 = planned
        .similarity
        .as_ref()
        .map(|s| work.write_similarity(s, n))
        .transpose()?;
    let plan_id = Manifest::compute_plan_id(
        &provenance,
        layout,
        &token_sha256,
        similarity_sha256.as_deref(),
    );
    let reference = ChunkMeta {
        format: FORMAT.into(),
        plan_id: plan_id.clone(),
        chunk: 0,
        frames: layout.chunks[0].clone(),
        device: provenance.device.clone(),
        seconds: planned
            .record
            .seconds
            .get(Stage::ReferenceChunk.name())
            .copied()
            .unwrap_or(0.0),
        peak_gpu_bytes: planned
            .record
            .peaks
            .get(Stage::ReferenceChunk.name())
            .copied(),
        peak_live_gpu_bytes: None,
    };
    work.write_chunk(&reference, &planned.reference)?;
    let manifest = Manifest {
        format: FORMAT.into(),
        davggt_version: env!("CARGO_PKG_VERSION").into(),
        plan_id,
        frames: n,
        image_size: planned.image_size,
        layout: planned.layout.clone(),
        token_sha256,
        similarity_sha256,
        record: planned.record.clone(),
        provenance,
    };
    work.write_manifest(&manifest)?;
    Ok(manifest)
}

/// Refuses a work directory whose inputs no longer are the plan's: every input's size (a
/// stat), and the content of `hashed` (input indices) in full.
pub fn check_inputs(m: &Manifest, hashed: impl IntoIterator<Item = usize>) -> Result<()> {
    for f in &m.provenance.inputs {
        f.check_size()?;
    }
    for i in hashed {
        m.provenance.inputs[i].check_content()?;
    }
    Ok(())
}

/// What a chunk job did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ChunkOutcome {
    Ran {
        seconds: f64,
    },
    /// A result of this plan was already there.
    AlreadyDone,
}

/// Runs chunk `k` from its planned tokens and writes its result, unless a result of this plan
/// is there already (`force` runs it again). The model must be the plan's (the caller checks
/// its identity); its frames' photos must be unchanged.
pub fn run_work_chunk(
    model: &mut dyn ChunkModel,
    work: &WorkDir,
    m: &Manifest,
    k: usize,
    device: &str,
    force: bool,
) -> Result<ChunkOutcome> {
    let frames = m.chunk_frames(k)?.to_vec();
    if !force && matches!(work.chunk_state(k, m), ChunkState::Done(_)) {
        return Ok(ChunkOutcome::AlreadyDone);
    }
    check_inputs(m, frames.iter().copied())?;
    let tokens = work.read_tokens(k, &m.token_sha256[k], frames.len())?;
    model.reset_peak_gpu_bytes();
    let t = Instant::now();
    let p = chunk_model::run_chunk(model, &tokens, &frames)
        .with_context(|| format!("running chunk {k}"))?;
    let seconds = t.elapsed().as_secs_f64();
    let meta = ChunkMeta {
        format: FORMAT.into(),
        plan_id: m.plan_id.clone(),
        chunk: k,
        frames,
        device: device.to_string(),
        seconds,
        peak_gpu_bytes: model.peak_gpu_bytes(),
        peak_live_gpu_bytes: model.peak_live_gpu_bytes(),
    };
    work.write_chunk(&meta, &p)?;
    Ok(ChunkOutcome::Ran { seconds })
}

/// Every chunk whose result is missing or stale, in words; empty when all can be merged.
pub fn unmerged_chunks(work: &WorkDir, m: &Manifest) -> Vec<String> {
    (0..m.chunks())
        .filter_map(|k| match work.chunk_state(k, m) {
            ChunkState::Done(_) => None,
            ChunkState::Missing => Some(format!(
                "chunk {k} is missing ({})",
                work.chunk_path(k).display()
            )),
            ChunkState::Stale(why) => Some(format!("chunk {k} is stale: {why}")),
        })
        .collect()
}

/// The merge stage: every chunk result of the plan, aligned into chunk 0's world, with
/// `photos` (one per input frame), and the run's summary (the plan's and the chunks' figures
/// with the merge's). Refuses, naming each, when a chunk is missing or stale. Merged frames past
/// `frame_budget_bytes` spill to an anonymous file of the work directory.
pub fn merge_work(
    work: &WorkDir,
    m: &Manifest,
    photos: Vec<Photo>,
    frame_budget_bytes: u64,
    progress: &mut dyn FnMut(&Event),
) -> Result<(StoredReconstruction, Summary)> {
    let bad = unmerged_chunks(work, m);
    if !bad.is_empty() {
        bail!(
            "{} cannot be merged yet: {}",
            work.root().display(),
            bad.join("; ")
        );
    }
    ensure!(
        photos.len() == m.frames,
        "{} photos for a plan of {} frames",
        photos.len(),
        m.frames
    );
    let opts: &ReconstructOptions = &m.provenance.options;
    let mut rep = Reporter::new(m.record.clone(), progress);
    for k in 1..m.chunks() {
        if let ChunkState::Done(meta) = work.chunk_state(k, m) {
            let s = &mut rep.record;
            *s.seconds.entry(Stage::Chunks.name().into()).or_default() += meta.seconds;
            s.add_peaks(Stage::Chunks, meta.peak_gpu_bytes, meta.peak_live_gpu_bytes);
            if meta.device != m.provenance.device {
                rep.note(format!(
                    "chunk {k} ran on {}, the plan on {}: their bits may differ from one device's run",
                    meta.device, m.provenance.device
                ));
            }
        }
    }
    let t = Instant::now();
    let reference = work.read_chunk(0, m)?;
    let store = FrameStore::new(
        m.frames,
        frame_budget_bytes,
        Some(work.root().to_path_buf()),
    );
    let (merger, _) = run::align_chunks(&m.layout, opts, store, reference, &mut |k, _| {
        work.read_chunk(k, m)
    })?;
    let aligned = t.elapsed().as_secs_f64();
    let merged = run::finish_merge(&mut rep, merger, None)?;
    *rep.record
        .seconds
        .entry(Stage::Merge.name().into())
        .or_default() += aligned;
    let similarity = m
        .similarity_sha256
        .as_deref()
        .map(|sha| work.read_similarity(sha))
        .transpose()?;
    let recon = run::assemble(merged, &m.layout, similarity, photos);
    let total = rep.record.seconds.values().sum();
    let summary = run::summarize(rep.record, &m.layout, opts, &recon, m.image_size, total);
    Ok((recon, summary))
}
