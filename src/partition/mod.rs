//! DA-VGGT partitioning: descriptors, dissimilarity, balanced swap search, refinement.
//!
//! This decides which frames VGGT sees together. It follows the authors' released code
//! (`da_partitioning --rechunk_remaining_only`; `docs/pipeline.md` states it step by step)
//! and reproduces its results bit for bit from the same similarity and initial split.
//!
//! # Using it
//! ```no_run
//! use davggt::partition::{self, Descriptors, PartitionConfig, Similarity};
//! # fn main() -> Result<(), partition::PartitionError> {
//! # let (data, n, d) = (vec![0f32; 4], 2, 2);
//! // 1. Descriptors [N, d] (the mean of each frame's normalised DINO patch tokens:
//! //    `partition::descriptors(&backend, &tokens)` on the GPU), then the N×N similarity,
//! //    on the host or, with a real GPU, through `Similarity::from_descriptors_gpu`.
//! let sim = Similarity::from_descriptors(Descriptors::new(data, n, d)?);
//! // 2. Phase 1: seeded balanced split + swap search on δ = 1 − max(s, 0).
//! let cfg = PartitionConfig::default(); // c = 50, 5 passes, seed 42, anchor 0, K = ⌊N/c⌋
//! let (plan, report) = partition::partition(&sim, &cfg)?;
//! // 3. Run VGGT on plan.chunks[0] (anchor first); its camera centres −Rᵀt, in chunk-0 order:
//! let centres: Vec<[f64; 3]> = vec![[0.0; 3]; plan.chunks[0].len()];
//! // 4. Phase 3: soft pose propagation and re-chunking of chunks 1..K−1 (chunk 0 frozen).
//! let (plan, report) = partition::refine_with_positions(&sim, &plan, &centres, &cfg)?;
//! # let _ = report; Ok(()) }
//! ```
//! Every chunk of a [`Plan`] starts with the anchor; every other frame is in exactly one chunk;
//! chunk sizes (anchor excluded) differ by at most one for the seeded splits.
//!
//! # Exactness and speed
//! All search arithmetic is float64 in the authors' order ([`search`]); the initial split can
//! come from the caller (`initial_split`), from NumPy's legacy MT19937 (`RngKind::NumpyLegacy`,
//! identical to `RandomState(seed).permutation`) or from ChaCha8 (the default). The gain matrix
//! of a chunk pair is a dense sweep over a cache-resident slab. Where every chunk sum is exact
//! in float64 (δ of a symmetric similarity whose entries share a small enough unit, as real
//! descriptors' do), the sums come from the pair blocks in O(c) per swap; elsewhere the
//! per-frame chunk sums `u_k(i)` are updated in O(N) per swap, as the authors do.

pub mod refine;
pub mod search;
mod similarity;
pub mod split;

use std::time::Instant;

pub use search::{Dense, Dissimilarity, Score, SearchStats};
pub use similarity::{
    Descriptors, Similarity, SimilarityBackend, SimilarityRoute, descriptors, mean_pool,
    similarity_host, similarity_route,
};

/// Errors of the partitioner: bad input (with what was wrong) or a GPU failure.
#[derive(Debug, thiserror::Error)]
pub enum PartitionError {
    #[error("{0}")]
    Input(String),
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
}

pub type Result<T> = std::result::Result<T, PartitionError>;

/// How frames are split into chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// DA-VGGT: seeded balanced split, then the swap search on δ (the authors' `da_partitioning`).
    Da,
    /// The seeded balanced split alone (`random_partitioning`).
    Random,
    /// Contiguous runs of frames.
    Sequential,
    /// Every K-th non-anchor frame (the authors' `step` split).
    Strided,
    /// Balanced spherical k-means on the descriptors (the paper's K-means baseline).
    Kmeans,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Da => "da",
            Method::Random => "random",
            Method::Sequential => "sequential",
            Method::Strided => "strided",
            Method::Kmeans => "kmeans",
        }
    }
    pub const ALL: [Method; 5] = [
        Method::Da,
        Method::Random,
        Method::Sequential,
        Method::Strided,
        Method::Kmeans,
    ];
}

/// The number-of-chunks rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KRule {
    /// `K = max(1, ⌊N/c⌋)`: the authors' code (chunks may exceed c; N < 2c gives one chunk).
    Floor,
    /// `K = ⌈N/c⌉`: the paper (chunks hold at most c frames plus the anchor).
    Ceil,
}

/// The generator of the seeded permutation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RngKind {
    /// ChaCha8 seeded with `seed_from_u64(seed)`.
    ChaCha,
    /// NumPy's `RandomState(seed).permutation(N)` (MT19937): the authors' exact splits.
    NumpyLegacy,
}

/// Everything that shapes a partition. `Default` is the authors' released configuration.
#[derive(Debug, Clone)]
pub struct PartitionConfig {
    /// c, the `--chunk_size` argument.
    pub chunk_size: usize,
    /// Outer passes of the swap search (both phases); 0 disables the search.
    pub iters: usize,
    pub seed: u64,
    pub method: Method,
    /// The frame put first in every chunk.
    pub anchor: usize,
    pub k_rule: KRule,
    pub rng: RngKind,
    /// Re-search all chunks in the refinement (the Python default) instead of freezing chunk 0
    /// (`--rechunk_remaining_only`, the scripts' setting and ours).
    pub rechunk_all: bool,
    /// Softmax temperature of the pose propagation.
    pub gamma: f64,
    /// Weight of −W in U′.
    pub epsilon: f64,
    /// Absolute τ; `None` = the median pairwise pseudo-position distance.
    pub tau: Option<f64>,
    /// Start the search from this split (chunk lists; the anchor may be present and is moved to
    /// the front) instead of a seeded one. Only for `Method::Da` and `Method::Random`.
    pub initial_split: Option<Vec<Vec<usize>>>,
}

impl Default for PartitionConfig {
    fn default() -> Self {
        PartitionConfig {
            chunk_size: 50,
            iters: 5,
            seed: 42,
            method: Method::Da,
            anchor: 0,
            k_rule: KRule::Floor,
            rng: RngKind::ChaCha,
            rechunk_all: false,
            gamma: 0.001,
            epsilon: 0.005,
            tau: None,
            initial_split: None,
        }
    }
}

/// A partition: chunk lists in order, the anchor first in each.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Plan {
    pub chunks: Vec<Vec<usize>>,
    pub anchor: usize,
    pub method: Method,
    pub seed: u64,
}

/// Spread of the per-chunk diversity (mean δ over a chunk's anchor-free pairs) over the chunks
/// that have at least one pair.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Diversity {
    pub mean: f64,
    /// Population standard deviation (numpy's default).
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub per_chunk: Vec<f64>,
}

/// The refinement's own figures.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct RefineReport {
    pub tau: f64,
    /// Σ U′ over the anchor-free pairs of the re-searched chunks, before and after.
    pub combined_before: f64,
    pub combined_after: f64,
    /// Σ W over the same pairs (lower = spatially more dispersed chunks).
    pub pose_proximity_before: f64,
    pub pose_proximity_after: f64,
}

#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Timing {
    pub split_s: f64,
    pub search_s: f64,
    /// Pseudo positions, τ and U′ (refinement only).
    pub score_s: f64,
    pub total_s: f64,
}

/// What a partition achieved and cost.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Report {
    /// J = Σ_k Σ_{i<j ∈ C_k, i,j ≠ anchor} δ_ij (float64): what the search maximises.
    pub objective: f64,
    /// J counting the pairs with the anchor too.
    pub objective_with_anchor: f64,
    /// J of the split the search started from.
    pub objective_initial: f64,
    pub diversity: Diversity,
    /// Chunk sizes with the anchor.
    pub chunk_sizes: Vec<usize>,
    pub swaps: usize,
    pub passes: usize,
    /// The search's objective after each pass (first: before), on its own score (δ or U′).
    pub objective_per_pass: Vec<f64>,
    pub refine: Option<RefineReport>,
    pub timing: Timing,
}

fn check_common(sim: &Similarity, cfg: &PartitionConfig) -> Result<()> {
    if cfg.chunk_size == 0 {
        return Err(PartitionError::Input("chunk size must be ≥ 1".into()));
    }
    if cfg.anchor >= sim.n() {
        return Err(PartitionError::Input(format!(
            "anchor frame {} is out of range for {} frames",
            cfg.anchor,
            sim.n()
        )));
    }
    Ok(())
}

/// Phase 1: the initial split of `cfg.method`, then (for `Method::Da`) the swap search on δ.
pub fn partition(sim: &Similarity, cfg: &PartitionConfig) -> Result<(Plan, Report)> {
    let t0 = Instant::now();
    check_common(sim, cfg)?;
    let n = sim.n();
    let anchor = cfg.anchor;
    let k = split::num_chunks(n, cfg.chunk_size, cfg.k_rule);
    let initial: Vec<Vec<usize>> = match (&cfg.initial_split, cfg.method) {
        (Some(s), Method::Da | Method::Random) => {
            split::validate_split(s, n, anchor)?;
            s.clone()
        }
        (Some(_), m) => {
            return Err(PartitionError::Input(format!(
                "an initial split only applies to methods da and random, not {}",
                m.name()
            )));
        }
        (None, Method::Da | Method::Random) => {
            let perm = split::permutation(n, cfg.seed, cfg.rng)?;
            split::round_robin(&perm, k)
        }
        (None, Method::Sequential) => split::sequential(n, k),
        (None, Method::Strided) => split::strided(n, k, anchor),
        (None, Method::Kmeans) => {
            let desc = sim.descriptors().ok_or_else(|| {
                PartitionError::Input(
                    "k-means needs descriptors, not only a similarity matrix".into(),
                )
            })?;
            split::kmeans(desc, k, cfg.seed)
        }
    };
    let mut chunks = split::strip_anchor(&initial, anchor);
    let split_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let d = Dissimilarity(sim);
    let objective_initial = search::objective(&chunks, &d);
    let stats = if cfg.method == Method::Da {
        search::local_search(&mut chunks, &d, cfg.iters, false)
    } else {
        SearchStats::default()
    };
    let search_s = t1.elapsed().as_secs_f64();
    let plan = Plan {
        chunks: split::insert_anchor(&chunks, anchor),
        anchor,
        method: cfg.method,
        seed: cfg.seed,
    };
    let mut report = report_for(sim, &plan);
    report.objective_initial = objective_initial;
    report.swaps = stats.swaps;
    report.passes = stats.passes;
    report.objective_per_pass = stats.objective_per_pass;
    report.timing = Timing {
        split_s,
        search_s,
        score_s: 0.0,
        total_s: t0.elapsed().as_secs_f64(),
    };
    Ok((plan, report))
}

/// Phase 3: soft pose propagation from chunk 0's camera centres (`positions0[i]` for
/// `plan.chunks[0][i]`, anchor included), U′ = δ − εW, and the swap search again on chunks
/// 1..K−1 (chunk 0 frozen) or on all chunks (`cfg.rechunk_all`). With K ≤ 1 (or K = 2 and chunk
/// 0 frozen) or `iters = 0` the plan comes back unchanged.
pub fn refine_with_positions(
    sim: &Similarity,
    plan: &Plan,
    positions0: &[[f64; 3]],
    cfg: &PartitionConfig,
) -> Result<(Plan, Report)> {
    let t0 = Instant::now();
    let n = sim.n();
    let anchor = plan.anchor;
    if anchor >= n {
        return Err(PartitionError::Input(format!(
            "the plan's anchor {anchor} is out of range for {n} frames"
        )));
    }
    split::validate_split(&plan.chunks, n, anchor)?;
    let chunk0 = plan.chunks.first().cloned().unwrap_or_default();
    let pseudo = refine::pseudo_positions(sim, &chunk0, positions0, cfg.gamma)?;
    let tau = match cfg.tau {
        Some(t) if t > 0.0 && t.is_finite() => t,
        Some(t) => return Err(PartitionError::Input(format!("tau must be > 0, got {t}"))),
        None => refine::median_distance(&pseudo),
    };
    let stripped = split::strip_anchor(&plan.chunks, anchor);
    let first = usize::from(!cfg.rechunk_all);
    let searched = first.min(stripped.len());
    let k_search = stripped.len() - searched;
    let active = cfg.iters > 0 && k_search > 1;
    let fly = refine::Combined {
        sim,
        p: &pseudo,
        tau,
        epsilon: cfg.epsilon,
    };
    // The dense matrix is about twice as fast to search (each entry's exp is taken once) but
    // holds 8·N² bytes; past this size the entries are formed where they are read. Both give
    // the same bits.
    let dense = (n * n * 8 <= DENSE_SCORE_BYTES)
        .then(|| refine::combined_score(sim, &pseudo, tau, cfg.epsilon));
    let score_s = t0.elapsed().as_secs_f64();
    let proximity = |chunks: &[Vec<u32>]| {
        let mut s = 0.0;
        for c in chunks {
            for a in 0..c.len() {
                for b in a + 1..c.len() {
                    s += refine::pose_weight(&pseudo, c[a] as usize, c[b] as usize, tau);
                }
            }
        }
        s
    };
    let mut chunks = stripped.clone();
    let prox_before = proximity(&chunks[searched..]);
    let t1 = Instant::now();
    let (before, stats, after) = match &dense {
        Some(d) => refine_search(&mut chunks[searched..], d, cfg.iters, active),
        None => refine_search(&mut chunks[searched..], &fly, cfg.iters, active),
    };
    let search_s = t1.elapsed().as_secs_f64();
    let prox_after = proximity(&chunks[searched..]);
    let out = Plan {
        chunks: split::insert_anchor(&chunks, anchor),
        anchor,
        method: plan.method,
        seed: plan.seed,
    };
    let mut report = report_for(sim, &out);
    report.objective_initial = search::objective(&stripped, &Dissimilarity(sim));
    report.swaps = stats.swaps;
    report.passes = stats.passes;
    report.objective_per_pass = stats.objective_per_pass;
    report.refine = Some(RefineReport {
        tau,
        combined_before: before,
        combined_after: after,
        pose_proximity_before: prox_before,
        pose_proximity_after: prox_after,
    });
    report.timing = Timing {
        split_s: 0.0,
        search_s,
        score_s,
        total_s: t0.elapsed().as_secs_f64(),
    };
    Ok((out, report))
}

/// The refinement's dense score when it takes at most this many bytes (N ≤ 5,792).
const DENSE_SCORE_BYTES: usize = 256 << 20;

/// The objective before, the search (when `active`) and the objective after, on score `u`.
fn refine_search<S: Score>(
    chunks: &mut [Vec<u32>],
    u: &S,
    iters: usize,
    active: bool,
) -> (f64, SearchStats, f64) {
    let before = search::objective(chunks, u);
    let stats = if active {
        search::local_search(chunks, u, iters, false)
    } else {
        SearchStats::default()
    };
    (before, stats, search::objective(chunks, u))
}

/// J, J with the anchor, the diversity spread and the chunk sizes of a plan, counted directly.
pub fn report_for(sim: &Similarity, plan: &Plan) -> Report {
    let d = Dissimilarity(sim);
    let stripped = split::strip_anchor(&plan.chunks, plan.anchor);
    let mut per_chunk = Vec::new();
    let mut with_anchor = 0.0;
    for c in &stripped {
        let j = search::objective(std::slice::from_ref(c), &d);
        let pairs = c.len() * c.len().saturating_sub(1) / 2;
        if pairs > 0 {
            per_chunk.push(j / pairs as f64);
        }
        with_anchor += c
            .iter()
            .map(|&f| d.at(plan.anchor, f as usize))
            .sum::<f64>();
    }
    let objective = search::objective(&stripped, &d);
    let diversity = if per_chunk.is_empty() {
        Diversity::default()
    } else {
        let m = per_chunk.iter().sum::<f64>() / per_chunk.len() as f64;
        let var = per_chunk.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / per_chunk.len() as f64;
        Diversity {
            mean: m,
            std: var.sqrt(),
            min: per_chunk.iter().copied().fold(f64::INFINITY, f64::min),
            max: per_chunk.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            per_chunk,
        }
    };
    Report {
        objective,
        objective_with_anchor: objective + with_anchor,
        diversity,
        chunk_sizes: plan.chunks.iter().map(Vec::len).collect(),
        ..Default::default()
    }
}
