//! The pipeline proper: encode → partition → reference chunk → refine → chunks → merge.

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{Context, Result, ensure};

use super::cache::TokenCache;
use super::chunk_model::{ChunkModel, check_chunk};
use super::merge::Merger;
use super::options::{PartitionMode, ReconstructOptions};
use super::progress::{Event, Stage};
use super::summary::Summary;
use crate::partition::{self, Descriptors, Method, PartitionConfig, Similarity};
use crate::scene::{Chunking, FramePrediction, Reconstruction, WorldFrame};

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

/// The run's bookkeeping: the model, the stage clock and device peaks, the notes, and the
/// progress callback every stage reports to.
struct Run<'a> {
    model: &'a mut dyn ChunkModel,
    opts: &'a ReconstructOptions,
    seconds: BTreeMap<String, f64>,
    peaks: BTreeMap<String, u64>,
    live_peak: Option<u64>,
    notes: Vec<String>,
    progress: &'a mut dyn FnMut(&Event),
}

impl Run<'_> {
    fn start(&mut self, stage: Stage, total: u64) -> Instant {
        self.model.reset_peak_gpu_bytes();
        (self.progress)(&Event::Started { stage, total });
        Instant::now()
    }
    /// The stage's device high-water mark (each stage is its own measurement window).
    fn peak(&mut self, stage: Stage) {
        if let Some(b) = self.model.peak_gpu_bytes() {
            let e = self.peaks.entry(stage.name().to_string()).or_default();
            *e = (*e).max(b);
        }
        if let Some(b) = self.model.peak_live_gpu_bytes() {
            self.live_peak = Some(self.live_peak.unwrap_or(0).max(b));
        }
    }
    fn advance(&mut self, stage: Stage, done: u64) {
        (self.progress)(&Event::Advanced { stage, done });
    }
    fn finish(&mut self, stage: Stage, t: Instant) {
        let seconds = t.elapsed().as_secs_f64();
        *self.seconds.entry(stage.name().to_string()).or_default() += seconds;
        (self.progress)(&Event::Finished { stage, seconds });
    }
    fn note(&mut self, s: String) {
        (self.progress)(&Event::Note(s.clone()));
        self.notes.push(s);
    }
    /// One chunk through the aggregator and heads from cached tokens, checked.
    fn run_chunk(&mut self, cache: &TokenCache, frames: &[usize]) -> Result<Vec<FramePrediction>> {
        let tokens = cache.gather(frames)?;
        let p = self.model.run_chunk(&tokens)?;
        check_chunk(&p, frames.len(), self.model.image_size())?;
        // As the authors' `empty_cache`: each chunk starts from the weights alone.
        self.model.release_device_memory();
        Ok(p)
    }
}

/// Every frame encoded: the token cache and one mean-pooled descriptor per frame.
struct Encoded {
    cache: TokenCache,
    /// `[N, dim]`.
    descriptors: Vec<f32>,
}

/// The chunks to run and what chose them.
struct ChunkPlan {
    single_pass: bool,
    /// The chunks as run (anchors first).
    chunks: Vec<Vec<usize>>,
    /// The chunks after the first search, before the pose-aware refinement.
    initial: Vec<Vec<usize>>,
    anchors: Vec<usize>,
    /// The similarity and the partition it gave, when the run partitioned.
    partition: Option<(Similarity, partition::Plan)>,
    objective: Option<f64>,
    tau: Option<f64>,
}

/// Runs DA-VGGT over all of the model's frames. `progress` receives every stage event.
pub fn reconstruct(
    model: &mut dyn ChunkModel,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(&Event),
) -> Result<(Reconstruction, Summary)> {
    let t_all = Instant::now();
    let n = model.frames();
    check_options(opts, n)?;
    let mut run = Run {
        model,
        opts,
        seconds: BTreeMap::new(),
        peaks: BTreeMap::new(),
        live_peak: None,
        notes: Vec::new(),
        progress,
    };
    let encoded = encode(&mut run, n)?;
    let mut plan = plan_chunks(&mut run, &encoded, n)?;
    let mut p0 = reference_chunk(&mut run, &encoded.cache, &plan)?;
    refine(&mut run, &mut plan, &p0)?;
    let (frames, chunking) = other_chunks(&mut run, &encoded.cache, &plan, &mut p0, n)?;
    let recon = assemble(&mut run, frames, chunking, &plan)?;
    let summary = summarize(run, &plan, &encoded, &recon, n, t_all);
    Ok((recon, summary))
}

fn check_options(opts: &ReconstructOptions, n: usize) -> Result<()> {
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
        });
        c.put(batch, &enc)?;
        // As the authors' `empty_cache`: each batch starts from the weights alone, so the
        // device peak is one batch's, whatever N.
        run.model.release_device_memory();
        // The descriptor is the mean over the patch tokens, from the exact (f32) tokens.
        descriptors.extend(partition::mean_pool(&enc.tokens, enc.patches, enc.dim));
        run.advance(Stage::Encode, (batch[batch.len() - 1] + 1) as u64);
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
    let mut plan = ChunkPlan {
        single_pass,
        chunks: Vec::new(),
        initial: Vec::new(),
        anchors: Vec::new(),
        partition: None,
        objective: None,
        tau: None,
    };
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
        plan.anchors = vec![opts.anchor];
        vec![c]
    } else {
        let dim = encoded.descriptors.len() / n;
        let s = run
            .model
            .similarity(Descriptors::new(encoded.descriptors.clone(), n, dim)?)?;
        let (p, report) = partition::partition(&s, &partition_config(opts))?;
        plan.objective = Some(report.objective);
        plan.anchors = select_anchors(&s, opts.anchor, opts.anchors);
        let chunks = p.chunks.clone();
        plan.partition = Some((s, p));
        chunks
    };
    if plan.anchors.len() < opts.anchors && !single_pass {
        run.note(format!("only {} anchor(s) available", plan.anchors.len()));
    }
    plan.chunks = with_extra_anchors(&plan_chunks, &plan.anchors);
    plan.initial = plan.chunks.clone();
    run.peak(Stage::Partition);
    run.finish(Stage::Partition, t);
    // The similarity's blocks are pooled; chunk runs should not carry them.
    run.model.release_device_memory();
    Ok(plan)
}

/// 3. The reference chunk 0.
fn reference_chunk(
    run: &mut Run,
    cache: &TokenCache,
    plan: &ChunkPlan,
) -> Result<Vec<FramePrediction>> {
    let t = run.start(Stage::ReferenceChunk, 1);
    let p0 = run
        .run_chunk(cache, &plan.chunks[0])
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
            let j = plan.chunks[0]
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
    plan.objective = Some(report.objective);
    plan.tau = report.refine.as_ref().map(|r| r.tau);
    plan.chunks = with_extra_anchors(&refined.chunks, &plan.anchors);
    run.peak(Stage::Refine);
    run.finish(Stage::Refine, t);
    Ok(())
}

/// 5. Every other chunk, merged into chunk 0's world as it finishes (chunk 0 again first when
///    the refinement changed it).
fn other_chunks(
    run: &mut Run,
    cache: &TokenCache,
    plan: &ChunkPlan,
    p0: &mut Vec<FramePrediction>,
    n: usize,
) -> Result<(Vec<FramePrediction>, Chunking)> {
    let opts = run.opts;
    let kk = plan.chunks.len();
    let t = run.start(Stage::Chunks, kk as u64);
    if plan.chunks[0] != plan.initial[0] {
        // Only with `rechunk_all`: the new chunk 0 is run again and becomes the reference, as the
        // authors' all-chunk path does. An unchanged chunk 0 would give the same bytes again.
        *p0 = run
            .run_chunk(cache, &plan.chunks[0])
            .context("running the re-chunked reference chunk 0")?;
    }
    run.advance(Stage::Chunks, 1);
    let mut merge_s = 0.0;
    let tm = Instant::now();
    let mut merger = Merger::new(
        n,
        &plan.anchors,
        opts.align,
        opts.fit,
        &plan.chunks[0],
        std::mem::take(p0),
    )?;
    merge_s += tm.elapsed().as_secs_f64();
    for (ci, frames) in plan.chunks.iter().enumerate().skip(1) {
        let p = run
            .run_chunk(cache, frames)
            .with_context(|| format!("running chunk {ci}"))?;
        let tm = Instant::now();
        merger.add_chunk(ci, frames, &p)?;
        merge_s += tm.elapsed().as_secs_f64();
        run.advance(Stage::Chunks, ci as u64 + 1);
    }
    run.peak(Stage::Chunks);
    run.finish(Stage::Chunks, t);
    let t = run.start(Stage::Merge, 1);
    let merged = merger.finish()?;
    run.finish(Stage::Merge, t);
    // Alignment ran inside the chunk loop; report it as its own stage and keep Chunks honest.
    *run.seconds.entry(Stage::Merge.name().into()).or_default() += merge_s;
    if let Some(c) = run.seconds.get_mut(Stage::Chunks.name()) {
        *c = (*c - merge_s).max(0.0);
    }
    Ok(merged)
}

/// The merged frames with their photos, in chunk 0's world.
fn assemble(
    run: &mut Run,
    frames: Vec<FramePrediction>,
    mut chunking: Chunking,
    plan: &ChunkPlan,
) -> Result<Reconstruction> {
    chunking.similarity = plan.partition.as_ref().map(|(s, _)| s.matrix().to_vec());
    let photos = (0..frames.len())
        .map(|i| run.model.photo(i))
        .collect::<Result<Vec<_>>>()?;
    let mut recon = Reconstruction::new(frames, photos);
    recon.world_frame = WorldFrame::Aligned(format!(
        "chunk 0's VGGT world: the camera of its first frame, the anchor frame {} (OpenCV axes: x right, y down, z forward), as VGGT predicts it; every other chunk aligned into it",
        plan.anchors[0]
    ));
    recon.chunking = chunking;
    Ok(recon)
}

fn summarize(
    run: Run,
    plan: &ChunkPlan,
    encoded: &Encoded,
    recon: &Reconstruction,
    n: usize,
    t_all: Instant,
) -> Summary {
    let opts = run.opts;
    let size = run.model.image_size();
    let chunk_sizes: Vec<usize> = plan.chunks.iter().map(Vec::len).collect();
    Summary {
        frames: n,
        image_size: size,
        chunk_count: plan.chunks.len(),
        initial_chunks: plan.initial.clone(),
        chunks: plan.chunks.clone(),
        tau: plan.tau,
        frame_slots: chunk_sizes.iter().sum(),
        chunk_sizes,
        partition: opts.partition,
        align: opts.align,
        anchors: plan.anchors.clone(),
        seed: opts.seed,
        single_pass: plan.single_pass,
        notes: run.notes,
        objective: plan.objective,
        seconds: run.seconds,
        total_seconds: t_all.elapsed().as_secs_f64(),
        peak_gpu_bytes: run.peaks.values().copied().max(),
        peak_live_gpu_bytes: run.live_peak,
        stage_peak_gpu_bytes: run.peaks,
        token_cache: encoded.cache.stats(),
        alignment: recon.chunking.alignment.clone(),
    }
}
