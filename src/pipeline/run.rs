//! The pipeline proper: encode → partition → reference chunk → refine → chunks → merge.

use std::collections::BTreeMap;
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use serde::Serialize;

use super::cache::{TokenCache, TokenDtype};
use super::merge::{AlignMode, Merger};
use super::model::{ChunkModel, check_chunk};
use super::progress::{Event, Stage};
use super::summary::Summary;
use crate::geometry::align::Sim3FitOptions;
use crate::partition::{self, Descriptors, KRule, Method, PartitionConfig, RngKind, Similarity};
use crate::scene::{FramePrediction, Reconstruction, WorldFrame};

/// How frames are split into chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PartitionMode {
    /// DA-VGGT: balanced split + swap search, then pose-aware refinement of chunks 1..K−1.
    Da,
    /// The seeded balanced split alone.
    Random,
    /// Contiguous runs of frames.
    Sequential,
    /// Every K-th non-anchor frame.
    Strided,
    /// Balanced spherical k-means on the descriptors.
    Kmeans,
    /// One VGGT pass over all frames (the baseline that runs out of memory).
    None,
}

impl PartitionMode {
    pub fn name(self) -> &'static str {
        match self {
            PartitionMode::Da => "da",
            PartitionMode::Random => "random",
            PartitionMode::Sequential => "sequential",
            PartitionMode::Strided => "strided",
            PartitionMode::Kmeans => "kmeans",
            PartitionMode::None => "none",
        }
    }
}

#[derive(Debug, Clone)]
pub struct ReconstructOptions {
    pub partition: PartitionMode,
    /// c; K = max(1, ⌊N/c⌋) under the authors' rule.
    pub chunk_size: usize,
    pub k_rule: KRule,
    pub seed: u64,
    pub rng: RngKind,
    /// Outer passes of both swap searches.
    pub iters: usize,
    /// Softmax temperature of the soft pose propagation (pseudo camera centres).
    pub gamma: f64,
    /// Weight of the pose-proximity term in the re-chunking score U′ = δ − εW.
    pub epsilon: f64,
    /// Absolute τ of W = exp(−d/τ); `None` = the median pairwise pseudo-centre distance.
    pub tau: Option<f64>,
    /// Re-search every chunk, chunk 0 included, in the pose-aware refinement (chunk 0 is then
    /// run again when its frames changed) instead of freezing chunk 0 and its results.
    pub rechunk_all: bool,
    /// The primary anchor (position 0 of every chunk).
    pub anchor: usize,
    /// Anchors in total: the primary plus farthest-point picks on 1 − s, pooled in the Sim(3).
    pub anchors: usize,
    pub align: AlignMode,
    pub fit: Sim3FitOptions,
    /// Frames per `encode` call.
    pub encode_batch: usize,
    /// Host bytes of tokens kept in memory before spilling to a temporary file.
    pub token_budget_bytes: u64,
    /// f16 halves host memory; f32 makes `partition none` equal a direct VGGT call.
    pub token_dtype: TokenDtype,
}

impl Default for ReconstructOptions {
    fn default() -> Self {
        ReconstructOptions {
            partition: PartitionMode::Da,
            chunk_size: 50,
            k_rule: KRule::Floor,
            seed: 42,
            rng: RngKind::ChaCha,
            iters: 5,
            gamma: PartitionConfig::default().gamma,
            epsilon: PartitionConfig::default().epsilon,
            tau: PartitionConfig::default().tau,
            rechunk_all: PartitionConfig::default().rechunk_all,
            anchor: 0,
            anchors: 1,
            align: AlignMode::Sim3,
            fit: Sim3FitOptions::default(),
            encode_batch: 16,
            token_budget_bytes: 8 << 30,
            token_dtype: TokenDtype::F16,
        }
    }
}

impl ReconstructOptions {
    /// Frames in the largest VGGT pass a run of `n` frames makes: every frame in one pass, or
    /// the biggest of K = ⌊N/c⌋ balanced chunks (up to ⌈N/K⌉ frames) plus the anchors.
    pub fn largest_pass(&self, n: usize) -> usize {
        let k = partition::split::num_chunks(n, self.chunk_size.max(1), self.k_rule);
        if self.partition == PartitionMode::None || k <= 1 {
            n
        } else {
            (n.div_ceil(k) + self.anchors).min(n)
        }
    }
}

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

struct Clock<'a> {
    seconds: BTreeMap<String, f64>,
    peaks: BTreeMap<String, u64>,
    live_peak: Option<u64>,
    progress: &'a mut dyn FnMut(&Event),
}

impl Clock<'_> {
    fn start(&mut self, model: &mut dyn ChunkModel, stage: Stage, total: u64) -> Instant {
        model.reset_peak_gpu_bytes();
        (self.progress)(&Event::Started { stage, total });
        Instant::now()
    }
    /// The stage's device high-water mark (each stage is its own measurement window).
    fn peak(&mut self, model: &dyn ChunkModel, stage: Stage) {
        if let Some(b) = model.peak_gpu_bytes() {
            let e = self.peaks.entry(stage.name().to_string()).or_default();
            *e = (*e).max(b);
        }
        if let Some(b) = model.peak_live_gpu_bytes() {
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
    fn note(&mut self, notes: &mut Vec<String>, s: String) {
        (self.progress)(&Event::Note(s.clone()));
        notes.push(s);
    }
}

/// Runs DA-VGGT over all of the model's frames. `progress` receives every stage event.
pub fn reconstruct(
    model: &mut dyn ChunkModel,
    opts: &ReconstructOptions,
    progress: &mut dyn FnMut(&Event),
) -> Result<(Reconstruction, Summary)> {
    let t_all = Instant::now();
    let n = model.frames();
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
    let (h, w) = model.image_size();
    let mut clock = Clock {
        seconds: BTreeMap::new(),
        peaks: BTreeMap::new(),
        live_peak: None,
        progress,
    };
    let mut notes = Vec::new();

    // 1. DINO over every frame; tokens to the cache, descriptors kept.
    let t = clock.start(model, Stage::Encode, n as u64);
    let mut cache: Option<TokenCache> = None;
    let mut desc: Vec<f32> = Vec::new();
    let all: Vec<usize> = (0..n).collect();
    for batch in all.chunks(opts.encode_batch) {
        let enc = model
            .encode(batch)
            .with_context(|| format!("encoding frames {}..{}", batch[0], batch[batch.len() - 1]))?;
        ensure!(
            enc.patches > 0 && enc.dim > 0,
            "the encoder returned empty tokens"
        );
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
        model.release_device_memory();
        // The descriptor is the mean over the patch tokens, from the exact (f32) tokens.
        desc.extend(partition::mean_pool(&enc.tokens, enc.patches, enc.dim));
        clock.advance(Stage::Encode, (batch[batch.len() - 1] + 1) as u64);
    }
    let cache = cache.expect("n ≥ 1 frames were encoded");
    let dim = desc.len() / n;
    clock.peak(model, Stage::Encode);
    clock.finish(Stage::Encode, t);

    // 2. Similarity and the phase-1 partition.
    let t = clock.start(model, Stage::Partition, 1);
    let k = partition::split::num_chunks(n, opts.chunk_size, opts.k_rule);
    let single_pass = opts.partition == PartitionMode::None || k <= 1;
    let cfg = PartitionConfig {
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
    };
    let mut sim = None;
    let mut plan_chunks: Vec<Vec<usize>>;
    let mut objective = None;
    let anchors: Vec<usize>;
    if single_pass {
        if opts.partition != PartitionMode::None {
            clock.note(
                &mut notes,
                format!(
                    "{n} frames make fewer than two chunks of {} (K = {k}): one VGGT pass over all frames, no partitioning",
                    opts.chunk_size
                ),
            );
        }
        // Input order, the anchor first: with anchor 0 this is exactly a direct VGGT call.
        let mut c = vec![opts.anchor];
        c.extend((0..n).filter(|&f| f != opts.anchor));
        plan_chunks = vec![c];
        anchors = vec![opts.anchor];
    } else {
        let s = model.similarity(Descriptors::new(desc, n, dim)?)?;
        let (plan, report) = partition::partition(&s, &cfg)?;
        objective = Some(report.objective);
        anchors = select_anchors(&s, opts.anchor, opts.anchors);
        plan_chunks = plan.chunks.clone();
        sim = Some((s, plan));
    }
    if anchors.len() < opts.anchors && !single_pass {
        clock.note(
            &mut notes,
            format!("only {} anchor(s) available", anchors.len()),
        );
    }
    let mut run_chunks = with_extra_anchors(&plan_chunks, &anchors);
    let initial_chunks = run_chunks.clone();
    clock.peak(model, Stage::Partition);
    clock.finish(Stage::Partition, t);
    // The similarity's blocks are pooled; chunk runs should not carry them.
    model.release_device_memory();

    // 3. The reference chunk.
    let t = clock.start(model, Stage::ReferenceChunk, 1);
    let mut p0 =
        run_one(model, &cache, &run_chunks[0], (h, w)).context("running the reference chunk 0")?;
    model.release_device_memory();
    clock.peak(model, Stage::ReferenceChunk);
    clock.finish(Stage::ReferenceChunk, t);

    // 4. Soft pose propagation from chunk 0's camera centres and refinement of chunks 1..K−1
    //    (or of all chunks with `rechunk_all`).
    let mut tau = None;
    if let Some((s, plan)) = &sim
        && opts.partition == PartitionMode::Da
    {
        let t = clock.start(model, Stage::Refine, 1);
        let centres: Vec<[f64; 3]> = plan.chunks[0]
            .iter()
            .map(|f| {
                let j = run_chunks[0]
                    .iter()
                    .position(|g| g == f)
                    .expect("in chunk 0");
                p0[j].camera.center().to_array()
            })
            .collect();
        let (refined, report) = partition::refine_with_positions(s, plan, &centres, &cfg)?;
        ensure!(
            opts.rechunk_all || refined.chunks[0] == plan.chunks[0],
            "the refinement changed the frozen chunk 0"
        );
        objective = Some(report.objective);
        tau = report.refine.as_ref().map(|r| r.tau);
        plan_chunks = refined.chunks;
        run_chunks = with_extra_anchors(&plan_chunks, &anchors);
        clock.peak(model, Stage::Refine);
        clock.finish(Stage::Refine, t);
    }

    // 5. Every other chunk, merged into chunk 0's world as it finishes.
    let kk = run_chunks.len();
    let t = clock.start(model, Stage::Chunks, kk as u64);
    if run_chunks[0] != initial_chunks[0] {
        // Only with `rechunk_all`: the new chunk 0 is run again and becomes the reference, as the
        // authors' all-chunk path does. An unchanged chunk 0 would give the same bytes again.
        p0 = run_one(model, &cache, &run_chunks[0], (h, w))
            .context("running the re-chunked reference chunk 0")?;
        model.release_device_memory();
    }
    clock.advance(Stage::Chunks, 1);
    let mut merge_s = 0.0;
    let tm = Instant::now();
    let mut merger = Merger::new(n, &anchors, opts.align, opts.fit, &run_chunks[0], p0)?;
    merge_s += tm.elapsed().as_secs_f64();
    for (ci, frames) in run_chunks.iter().enumerate().skip(1) {
        let p = run_one(model, &cache, frames, (h, w))
            .with_context(|| format!("running chunk {ci}"))?;
        model.release_device_memory();
        let tm = Instant::now();
        merger.add_chunk(ci, frames, &p)?;
        merge_s += tm.elapsed().as_secs_f64();
        clock.advance(Stage::Chunks, ci as u64 + 1);
    }
    clock.peak(model, Stage::Chunks);
    clock.finish(Stage::Chunks, t);
    let t = clock.start(model, Stage::Merge, 1);
    let (frames, mut chunking) = merger.finish()?;
    chunking.similarity = sim.as_ref().map(|(s, _)| s.matrix().to_vec());
    let photos = (0..n).map(|i| model.photo(i)).collect::<Result<Vec<_>>>()?;
    let mut recon = Reconstruction::new(frames, photos);
    recon.world_frame = WorldFrame::Aligned(format!(
        "chunk 0's VGGT world: the camera of its first frame, the anchor frame {} (OpenCV axes: x right, y down, z forward), as VGGT predicts it; every other chunk aligned into it",
        anchors[0]
    ));
    recon.chunking = chunking;
    clock.finish(Stage::Merge, t);
    // Alignment ran inside the chunk loop; report it as its own stage and keep Chunks honest.
    *clock.seconds.entry(Stage::Merge.name().into()).or_default() += merge_s;
    if let Some(c) = clock.seconds.get_mut(Stage::Chunks.name()) {
        *c = (*c - merge_s).max(0.0);
    }

    let chunk_sizes: Vec<usize> = run_chunks.iter().map(Vec::len).collect();
    let summary = Summary {
        frames: n,
        image_size: [h, w],
        chunk_count: kk,
        initial_chunks,
        chunks: run_chunks.clone(),
        tau,
        frame_slots: chunk_sizes.iter().sum(),
        chunk_sizes,
        partition: opts.partition,
        align: opts.align,
        anchors: anchors.clone(),
        seed: opts.seed,
        single_pass,
        notes,
        objective,
        seconds: clock.seconds,
        total_seconds: t_all.elapsed().as_secs_f64(),
        peak_gpu_bytes: clock.peaks.values().copied().max(),
        peak_live_gpu_bytes: clock.live_peak,
        stage_peak_gpu_bytes: clock.peaks,
        token_cache: cache.stats(),
        alignment: recon.chunking.alignment.clone(),
    };
    Ok((recon, summary))
}

fn run_one(
    model: &mut dyn ChunkModel,
    cache: &TokenCache,
    frames: &[usize],
    size: (usize, usize),
) -> Result<Vec<FramePrediction>> {
    let tokens = cache.gather(frames)?;
    let p = model.run_chunk(&tokens)?;
    check_chunk(&p, frames.len(), size)?;
    Ok(p)
}
