//! The pipeline proper: encode → partition → reference chunk → refine → chunks → merge.
//!
//! [`reconstruct`] runs every stage in one process. The same stages also run apart, with files
//! between them (`super::stages`): [`plan`] up to the final chunk 0, [`run_chunk`] for each
//! other chunk, [`align_chunks`] and [`finish_merge`] for the merge, [`assemble`] and
//! [`summarize`] after it. Both routes call these functions, so they give the same bytes.

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use serde::{Deserialize, Serialize};

use super::cache::{CacheStats, TokenCache};
use super::chunk_model::{ChunkModel, run_chunk};
use super::frame_store::FrameStore;
use super::merge::Merger;
use super::options::{PartitionMode, ReconstructOptions};
use super::progress::{Event, Stage};
use super::summary::Summary;
use super::workers::{ChunkDevices, DeviceReport, with_devices};
use crate::partition::{self, Descriptors, Method, PartitionConfig, Similarity};
use crate::scene::{Chunking, FramePrediction, ImageSize, Photo, Reconstruction, WorldFrame};

/// Farthest-point sampling on δ = 1 − s, seeded at the primary anchor (the authors'
/// `select_anchors(..., "fps_sim")`): each next anchor maximises its least dissimilarity to the
/// anchors so far; ties go to the lowest frame index.
pub fn select_anchors(sim: &Similarity, primary: usize, count: usize) -> Vec<usize> {
    let n = sim.n();
    let mut chosen = vec![primary];
    let mut nearest: Vec<f64> = (0..n).map(|j| 1.0 - sim.get(primary, j) as f64).collect();
    while chosen.len() < count.min(n) {
        let mut best = None;
        for j in 0..n {
            if chosen.contains(&j) {
                continue;
            }
            if best.is_none_or(|b: usize| nearest[j] > nearest[b]) {
                best = Some(j);
            }
        }
        let b = best.expect("fewer anchors than frames");
        chosen.push(b);
        for (j, d) in nearest.iter_mut().enumerate() {
            *d = d.min(1.0 - sim.get(b, j) as f64);
        }
    }
    chosen
}

/// The chunks as run: the partition's chunks with the extra anchors removed from wherever they
/// are and put right after the primary anchor in every chunk.
fn with_extra_anchors(chunks: &[Vec<usize>], anchors: &[usize]) -> Vec<Vec<usize>> {
    chunks
        .iter()
        .map(|c| {
            let mut out = vec![c[0]];
            out.extend_from_slice(&anchors[1..]);
            out.extend(c[1..].iter().copied().filter(|f| !anchors.contains(f)));
            out
        })
        .collect()
}

/// What the stages measured and said, kept apart from the model so that a staged run can carry
/// it from one process to the next.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Wall-clock seconds per stage.
    pub seconds: BTreeMap<String, f64>,
    /// Device high-water mark per stage.
    pub peaks: BTreeMap<String, u64>,
    pub live_peak: Option<u64>,
    pub notes: Vec<String>,
    pub token_cache: CacheStats,
    /// What each device did in the chunk stage, when the chunks ran on several.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub devices: Vec<DeviceReport>,
}

impl RunRecord {
    /// Adds a stage's peaks (each stage is its own measurement window).
    pub fn add_peaks(&mut self, stage: Stage, peak: Option<u64>, live_peak: Option<u64>) {
        if let Some(b) = peak {
            let e = self.peaks.entry(stage.name().to_string()).or_default();
            *e = (*e).max(b);
        }
        if let Some(b) = live_peak {
            self.live_peak = Some(self.live_peak.unwrap_or(0).max(b));
        }
    }
}

/// The record and the progress callback every stage reports to.
pub struct Reporter<'a> {
    pub record: RunRecord,
    progress: &'a mut dyn FnMut(&Event),
}

impl<'a> Reporter<'a> {
    pub fn new(record: RunRecord, progress: &'a mut dyn FnMut(&Event)) -> Self {
        Reporter { record, progress }
    }
    pub fn start(&mut self, stage: Stage, total: u64) -> Instant {
        (self.progress)(&Event::Started { stage, total });
        Instant::now()
    }
    pub fn advance(&mut self, stage: Stage, done: u64) {
        (self.progress)(&Event::Advanced { stage, done });
    }
    pub fn finish(&mut self, stage: Stage, t: Instant) {
        let seconds = t.elapsed().as_secs_f64();
        *self
            .record
            .seconds
            .entry(stage.name().to_string())
            .or_default() += seconds;
        (self.progress)(&Event::Finished { stage, seconds });
    }
    pub fn note(&mut self, s: String) {
        (self.progress)(&Event::Note(s.clone()));
        self.record.notes.push(s);
    }
}

/// The model and the options beside the reporter: what the stages that run the model share.
struct Run<'a> {
    model: &'a mut dyn ChunkModel,
    opts: &'a ReconstructOptions,
    rep: Reporter<'a>,
}

impl Run<'_> {
    fn start(&mut self, stage: Stage, total: u64) -> Instant {
        self.model.reset_peak_gpu_bytes();
        self.rep.start(stage, total)
    }
    /// The stage's device high-water mark (each stage is its own measurement window).
    fn peak(&mut self, stage: Stage) {
        let (p, l) = (
            self.model.peak_gpu_bytes(),
            self.model.peak_live_gpu_bytes(),
        );
        self.rep.record.add_peaks(stage, p, l);
    }
    fn finish(&mut self, stage: Stage, t: Instant) {
        self.rep.finish(stage, t);
    }
    fn note(&mut self, s: String) {
        self.rep.note(s);
    }
}

fn run_cached_chunk(
    model: &mut dyn ChunkModel,
    cache: &TokenCache,
    frames: &[usize],
) -> Result<Vec<FramePrediction>> {
    run_chunk(model, &cache.gather(frames)?, frames)
}

/// Every frame encoded: the token cache and one mean-pooled descriptor per frame.
struct Encoded {
    cache: TokenCache,
    /// `[N, dim]`.
    descriptors: Vec<f32>,
}

/// The chunks to run and what chose them: what the plan decides and every later stage reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChunkLayout {
    /// True when everything runs as one VGGT pass.
    pub single_pass: bool,
    /// The chunks as run (anchors first).
    pub chunks: Vec<Vec<usize>>,
    /// The chunks after the first search, before the pose-aware refinement.
    pub initial: Vec<Vec<usize>>,
    pub anchors: Vec<usize>,
    /// J of the final partition, when one was searched.
    pub objective: Option<f64>,
    pub tau: Option<f64>,
}

/// The layout and, when the run partitioned, the similarity and the partition it gave (which
/// the refinement searches from).
struct ChunkPlan {
    layout: ChunkLayout,
    partition: Option<(Similarity, partition::Plan)>,
}

/// Everything before the other chunks: the final layout, chunk 0's final predictions and the
/// token cache the other chunks read.
pub struct Planned {
    pub layout: ChunkLayout,
    /// `[N, N]` descriptor cosine similarity, when the run partitioned.
    pub similarity: Option<Vec<f32>>,
    /// Chunk 0's predictions, in chunk order: the reference every other chunk aligns to.
    pub reference: Vec<FramePrediction>,
    pub cache: TokenCache,
    pub record: RunRecord,
    pub image_size: ImageSize,
}

/// A reconstruction whose merged frames are in a [`FrameStore`]: in memory up to the run's
/// budget, read back from disk past it.
pub type StoredReconstruction = Reconstruction<FrameStore>;

/// Runs DA-VGGT over all of the model's frames. `progress` receives every stage event.
pub fn reconstruct(
    model: &mut dyn ChunkModel,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(&Event),
) -> Result<(Reconstruction, Summary)> {
    reconstruct_on(model, None, opts, progress)
}

/// [`reconstruct`], with the chunks after the reference chunk run on `devices` at once when
/// given (`model` being the first of them): the same bytes out as on `model` alone.
pub fn reconstruct_on(
    model: &mut dyn ChunkModel,
    devices: Option<ChunkDevices>,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(&Event),
) -> Result<(Reconstruction, Summary)> {
    let (recon, summary) = reconstruct_stored(model, devices, opts, progress)?;
    Ok((recon.to_in_memory()?, summary))
}

/// [`reconstruct_on`], the merged frames left in their store (spilled to disk past
/// `opts.frame_budget_bytes`), for exports that read them one at a time.
pub fn reconstruct_stored(
    model: &mut dyn ChunkModel,
    devices: Option<ChunkDevices>,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(&Event),
) -> Result<(StoredReconstruction, Summary)> {
    let t_all = Instant::now();
    let n = model.frames();
    check_options(opts, n)?;
    let mut run = Run {
        model,
        opts,
        rep: Reporter::new(RunRecord::default(), progress),
    };
    let (encoded, mut plan, mut p0) = plan_stages(&mut run, n)?;
    if !opts.keep_similarity {
        plan.partition = None;
    }
    let layout = &plan.layout;
    let kk = layout.chunks.len();
    let t = run.start(Stage::Chunks, kk as u64);
    final_reference(&mut run, &encoded.cache, layout, &mut p0)?;
    run.rep.advance(Stage::Chunks, 1);
    let (model, rep, cache) = (&mut *run.model, &mut run.rep, &encoded.cache);
    let store = || FrameStore::new(n, opts.frame_budget_bytes, opts.spill_dir.clone());
    let (merger, merge_s) = match devices {
        None => align_chunks(layout, opts, store(), p0, &mut |ci, frames| {
            let p = run_cached_chunk(model, cache, frames)
                .with_context(|| format!("running chunk {ci}"))?;
            rep.advance(Stage::Chunks, ci as u64 + 1);
            Ok(p)
        })?,
        Some(devices) => {
            let (aligned, reports) =
                with_devices(model, devices, cache, &layout.chunks, |ordered| {
                    align_chunks(layout, opts, store(), p0, &mut |ci, _| {
                        let p = ordered
                            .get(ci)
                            .with_context(|| format!("running chunk {ci}"))?;
                        rep.advance(Stage::Chunks, ci as u64 + 1);
                        Ok(p)
                    })
                })?;
            for r in &reports {
                rep.record
                    .add_peaks(Stage::Chunks, r.peak_gpu_bytes, r.peak_live_gpu_bytes);
            }
            rep.record.devices = reports;
            aligned
        }
    };
    run.peak(Stage::Chunks);
    run.finish(Stage::Chunks, t);
    let merged = finish_merge(&mut run.rep, merger, Some(merge_s))?;
    let photos = photos(run.model, n)?;
    // Moved out rather than copied: at N frames it is N² values.
    let similarity = plan.partition.map(|(s, _)| s.into_matrix());
    let recon = assemble(merged, layout, similarity, photos);
    run.rep.record.token_cache = encoded.cache.stats();
    let size = run.model.image_size();
    let total = t_all.elapsed().as_secs_f64();
    let summary = summarize(run.rep.record, layout, opts, &recon, size, total);
    Ok((recon, summary))
}

/// Every stage up to the other chunks: encode, partition, the reference chunk 0 and the
/// refinement, with chunk 0 run again when the refinement changed it (`rechunk_all`).
pub fn plan(
    model: &mut dyn ChunkModel,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(&Event),
) -> Result<Planned> {
    let n = model.frames();
    check_options(opts, n)?;
    let mut run = Run {
        model,
        opts,
        rep: Reporter::new(RunRecord::default(), progress),
    };
    let (encoded, plan, mut p0) = plan_stages(&mut run, n)?;
    if plan.layout.chunks[0] != plan.layout.initial[0] {
        let t = run.start(Stage::ReferenceChunk, 1);
        final_reference(&mut run, &encoded.cache, &plan.layout, &mut p0)?;
        run.peak(Stage::ReferenceChunk);
        run.finish(Stage::ReferenceChunk, t);
    }
    run.rep.record.token_cache = encoded.cache.stats();
    Ok(Planned {
        similarity: plan.partition.map(|(s, _)| s.into_matrix()),
        layout: plan.layout,
        reference: p0,
        cache: encoded.cache,
        record: run.rep.record,
        image_size: run.model.image_size(),
    })
}

fn plan_stages(run: &mut Run, n: usize) -> Result<(Encoded, ChunkPlan, Vec<FramePrediction>)> {
    let encoded = encode(run, n)?;
    let mut plan = plan_chunks(run, &encoded, n)?;
    let p0 = reference_chunk(run, &encoded.cache, &plan.layout)?;
    refine(run, &mut plan, &p0)?;
    Ok((encoded, plan, p0))
}

/// Checks the options against `n` frames before any work.
pub fn check_options(opts: &ReconstructOptions, n: usize) -> Result<()> {
    ensure!(n >= 1, "no frames to reconstruct");
    ensure!(opts.chunk_size >= 1, "--chunk-size must be at least 1");
    ensure!(
        opts.anchor < n,
        "anchor frame {} is out of range for {n} frames",
        opts.anchor
    );
    ensure!(opts.anchors >= 1, "at least one anchor is needed");
    ensure!(
        opts.encode_batch >= 1,
        "the encode batch must be at least 1"
    );
    Ok(())
}

/// 1. DINO over every frame in mini-batches: tokens to the cache, descriptors kept.
fn encode(run: &mut Run, n: usize) -> Result<Encoded> {
    let t = run.start(Stage::Encode, n as u64);
    let mut cache: Option<TokenCache> = None;
    let mut descriptors: Vec<f32> = Vec::new();
    let all: Vec<usize> = (0..n).collect();
    for batch in all.chunks(run.opts.encode_batch) {
        let enc = run
            .model
            .encode(batch)
            .with_context(|| format!("encoding frames {}..{}", batch[0], batch[batch.len() - 1]))?;
        ensure!(
            enc.patches > 0 && enc.dim > 0,
            "the encoder returned empty tokens"
        );
        let opts = run.opts;
        let c = cache.get_or_insert_with(|| {
            TokenCache::with_dtype(
                n,
                enc.patches,
                enc.dim,
                opts.token_budget_bytes,
                opts.token_dtype,
            )
            .spilling_into(opts.spill_dir.clone())
        });
        c.put(batch, &enc)?;
        // As the authors' `empty_cache`: each batch starts from the weights alone, so the
        // device peak is one batch's, whatever N.
        run.model.release_device_memory();
        // The descriptor is the mean over the patch tokens, from the exact (f32) tokens.
        descriptors.extend(partition::mean_pool(&enc.tokens, enc.patches, enc.dim));
        run.rep
            .advance(Stage::Encode, (batch[batch.len() - 1] + 1) as u64);
    }
    let cache = cache.expect("n ≥ 1 frames were encoded");
    run.peak(Stage::Encode);
    run.finish(Stage::Encode, t);
    Ok(Encoded { cache, descriptors })
}

fn partition_config(opts: &ReconstructOptions) -> PartitionConfig {
    PartitionConfig {
        chunk_size: opts.chunk_size,
        iters: opts.iters,
        seed: opts.seed,
        method: match opts.partition {
            PartitionMode::Da => Method::Da,
            PartitionMode::Random => Method::Random,
            PartitionMode::Strided => Method::Strided,
            PartitionMode::Kmeans => Method::Kmeans,
            PartitionMode::Sequential | PartitionMode::None => Method::Sequential,
        },
        anchor: opts.anchor,
        k_rule: opts.k_rule,
        rng: opts.rng,
        rechunk_all: opts.rechunk_all,
        gamma: opts.gamma,
        epsilon: opts.epsilon,
        tau: opts.tau,
        initial_split: None,
    }
}

/// 2. Similarity and the phase-1 partition (or one pass over every frame).
fn plan_chunks(run: &mut Run, encoded: &Encoded, n: usize) -> Result<ChunkPlan> {
    let opts = run.opts;
    let t = run.start(Stage::Partition, 1);
    let k = partition::split::num_chunks(n, opts.chunk_size, opts.k_rule);
    let single_pass = opts.partition == PartitionMode::None || k <= 1;
    let mut layout = ChunkLayout {
        single_pass,
        chunks: Vec::new(),
        initial: Vec::new(),
        anchors: Vec::new(),
        objective: None,
        tau: None,
    };
    let mut searched = None;
    let plan_chunks = if single_pass {
        if opts.partition != PartitionMode::None {
            run.note(format!(
                "{n} frames make fewer than two chunks of {} (K = {k}): one VGGT pass over all frames, no partitioning",
                opts.chunk_size
            ));
        }
        // Input order, the anchor first: with anchor 0 this is exactly a direct VGGT call.
        let mut c = vec![opts.anchor];
        c.extend((0..n).filter(|&f| f != opts.anchor));
        layout.anchors = vec![opts.anchor];
        vec![c]
    } else {
        let dim = encoded.descriptors.len() / n;
        let s = run
            .model
            .similarity(Descriptors::new(encoded.descriptors.clone(), n, dim)?)?;
        let (p, report) = partition::partition(&s, &partition_config(opts))?;
        layout.objective = Some(report.objective);
        layout.anchors = select_anchors(&s, opts.anchor, opts.anchors);
        let chunks = p.chunks.clone();
        searched = Some((s, p));
        chunks
    };
    if layout.anchors.len() < opts.anchors && !single_pass {
        run.note(format!("only {} anchor(s) available", layout.anchors.len()));
    }
    layout.chunks = with_extra_anchors(&plan_chunks, &layout.anchors);
    layout.initial = layout.chunks.clone();
    run.peak(Stage::Partition);
    run.finish(Stage::Partition, t);
    // The similarity's blocks are pooled; chunk runs should not carry them.
    run.model.release_device_memory();
    Ok(ChunkPlan {
        layout,
        partition: searched,
    })
}

/// 3. The reference chunk 0.
fn reference_chunk(
    run: &mut Run,
    cache: &TokenCache,
    layout: &ChunkLayout,
) -> Result<Vec<FramePrediction>> {
    let t = run.start(Stage::ReferenceChunk, 1);
    let p0 = run_cached_chunk(run.model, cache, &layout.chunks[0])
        .context("running the reference chunk 0")?;
    run.peak(Stage::ReferenceChunk);
    run.finish(Stage::ReferenceChunk, t);
    Ok(p0)
}

/// 4. Soft pose propagation from chunk 0's camera centres and refinement of chunks 1..K−1 (or
///    of every chunk with `rechunk_all`); DA-VGGT only.
fn refine(run: &mut Run, plan: &mut ChunkPlan, p0: &[FramePrediction]) -> Result<()> {
    let opts = run.opts;
    let Some((s, partition)) = &plan.partition else {
        return Ok(());
    };
    if opts.partition != PartitionMode::Da {
        return Ok(());
    }
    let t = run.start(Stage::Refine, 1);
    let centres: Vec<[f64; 3]> = partition.chunks[0]
        .iter()
        .map(|f| {
            let j = plan.layout.chunks[0]
                .iter()
                .position(|g| g == f)
                .expect("in chunk 0");
            p0[j].camera.center().to_array()
        })
        .collect();
    let (refined, report) =
        partition::refine_with_positions(s, partition, &centres, &partition_config(opts))?;
    ensure!(
        opts.rechunk_all || refined.chunks[0] == partition.chunks[0],
        "the refinement changed the frozen chunk 0"
    );
    plan.layout.objective = Some(report.objective);
    plan.layout.tau = report.refine.as_ref().map(|r| r.tau);
    plan.layout.chunks = with_extra_anchors(&refined.chunks, &plan.layout.anchors);
    run.peak(Stage::Refine);
    run.finish(Stage::Refine, t);
    Ok(())
}

/// Chunk 0 run again when the refinement changed its frames (only with `rechunk_all`): the new
/// chunk 0 becomes the reference, as the authors' all-chunk path does. An unchanged chunk 0 would
/// give the same bytes again, so it is kept.
fn final_reference(
    run: &mut Run,
    cache: &TokenCache,
    layout: &ChunkLayout,
    p0: &mut Vec<FramePrediction>,
) -> Result<()> {
    if layout.chunks[0] != layout.initial[0] {
        *p0 = run_cached_chunk(run.model, cache, &layout.chunks[0])
            .context("running the re-chunked reference chunk 0")?;
    }
    Ok(())
}

/// Where a chunk's predictions come from: `(chunk index, its frames)` → the predictions in
/// chunk order.
pub type ChunkSource<'a> = dyn FnMut(usize, &[usize]) -> Result<Vec<FramePrediction>> + 'a;

/// 5. Chunk 0's predictions and then every other chunk as `chunk(index, frames)` delivers it
///    (run here, or read from a file), each aligned into chunk 0's world as it arrives, so host
///    memory holds the result and chunk 0, never every chunk. Returns the merger, to be
///    finished, and the seconds spent aligning.
pub fn align_chunks(
    layout: &ChunkLayout,
    opts: &ReconstructOptions,
    store: FrameStore,
    reference: Vec<FramePrediction>,
    chunk: &mut ChunkSource,
) -> Result<(Merger, f64)> {
    let tm = Instant::now();
    let mut merger = Merger::new(
        store,
        &layout.anchors,
        opts.align,
        opts.fit,
        &layout.chunks[0],
        reference,
    )?;
    let mut merge_s = tm.elapsed().as_secs_f64();
    for (ci, frames) in layout.chunks.iter().enumerate().skip(1) {
        let p = chunk(ci, frames)?;
        let tm = Instant::now();
        merger.add_chunk(ci, frames, &p)?;
        merge_s += tm.elapsed().as_secs_f64();
    }
    Ok((merger, merge_s))
}

/// 6. The merge: every frame in input order. `aligned_in_chunks` is the alignment time spent
///    inside the chunk loop, reported as the merge's rather than the chunks'.
pub fn finish_merge(
    rep: &mut Reporter,
    merger: Merger,
    aligned_in_chunks: Option<f64>,
) -> Result<(FrameStore, Chunking)> {
    let t = rep.start(Stage::Merge, 1);
    let merged = merger.finish()?;
    rep.finish(Stage::Merge, t);
    if let Some(merge_s) = aligned_in_chunks {
        let seconds = &mut rep.record.seconds;
        *seconds.entry(Stage::Merge.name().into()).or_default() += merge_s;
        if let Some(c) = seconds.get_mut(Stage::Chunks.name()) {
            *c = (*c - merge_s).max(0.0);
        }
    }
    Ok(merged)
}

/// Every frame's photo, as the model's frame source gives it.
fn photos(model: &dyn ChunkModel, n: usize) -> Result<Vec<Photo>> {
    (0..n).map(|i| model.photo(i)).collect()
}

/// 7. The merged frames with their photos, in chunk 0's world.
pub fn assemble(
    (frames, mut chunking): (FrameStore, Chunking),
    layout: &ChunkLayout,
    similarity: Option<Vec<f32>>,
    photos: Vec<Photo>,
) -> StoredReconstruction {
    chunking.similarity = similarity;
    let mut recon = Reconstruction::new(Vec::new(), photos).with_frames(frames);
    recon.world_frame = WorldFrame::Aligned(format!(
        "chunk 0's VGGT world: the camera of its first frame, the anchor frame {} (OpenCV axes: x right, y down, z forward), as VGGT predicts it; every other chunk aligned into it",
        layout.anchors[0]
    ));
    recon.chunking = chunking;
    recon
}

/// The run's figures and what it did.
pub fn summarize(
    record: RunRecord,
    layout: &ChunkLayout,
    opts: &ReconstructOptions,
    recon: &StoredReconstruction,
    image_size: ImageSize,
    total_seconds: f64,
) -> Summary {
    let chunk_sizes: Vec<usize> = layout.chunks.iter().map(Vec::len).collect();
    Summary {
        frames: recon.frames.len(),
        frame_store: recon.frames.stats(),
        image_size,
        chunk_count: layout.chunks.len(),
        initial_chunks: layout.initial.clone(),
        chunks: layout.chunks.clone(),
        tau: layout.tau,
        frame_slots: chunk_sizes.iter().sum(),
        chunk_sizes,
        partition: opts.partition,
        align: opts.align,
        anchors: layout.anchors.clone(),
        seed: opts.seed,
        single_pass: layout.single_pass,
        notes: record.notes,
        objective: layout.objective,
        seconds: record.seconds,
        total_seconds,
        peak_gpu_bytes: record.peaks.values().copied().max(),
        peak_live_gpu_bytes: record.live_peak,
        stage_peak_gpu_bytes: record.peaks,
        estimated_peak_bytes: None,
        token_cache: record.token_cache,
        alignment: recon.chunking.alignment.clone(),
        devices: record.devices,
    }
}
