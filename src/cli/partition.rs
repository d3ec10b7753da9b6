//! `davggt partition`: split frames into diversity-aware chunks and write a plan.json.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use davggt::io::tensorfile;
use davggt::partition::{self, Descriptors, KRule, Method, PartitionConfig, Similarity};

use super::args::RngArg;
use serde_json::json;

/// Boxed so the subcommand enum stays small (its arguments are mostly paths and strings).
/// The pose-aware re-chunking's settings, with the authors' defaults (shared by `partition`
/// and `reconstruct`).
#[derive(clap::Args, Clone, Copy, Debug)]
pub struct PoseWeighting {
    /// Softmax temperature γ of the pose propagation: each frame outside chunk 0 gets the
    /// softmax(s/γ)-weighted mean of chunk 0's camera centres (the authors' default: 0.001).
    #[arg(long, default_value_t = PartitionConfig::default().gamma)]
    pub gamma: f64,
    /// Weight ε of the pose proximity in the re-chunking score δ − ε·exp(−d/τ) (the authors'
    /// default: 0.005).
    #[arg(long, default_value_t = PartitionConfig::default().epsilon)]
    pub epsilon: f64,
    /// Absolute τ of the pose proximity; default (the authors'): the median pairwise distance
    /// of the pseudo camera centres.
    #[arg(long)]
    pub tau: Option<f64>,
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    inner: Box<PartitionArgs>,
}

#[derive(clap::Args)]
struct PartitionArgs {
    /// Safetensors file with `descriptors` [N, d] (or a similarity [N, N], see --similarity-key).
    #[arg(long)]
    descriptors: PathBuf,
    /// Read this [N, N] similarity tensor from the file instead of computing it from descriptors.
    #[arg(long)]
    similarity_key: Option<String>,
    /// Name of the descriptor tensor.
    #[arg(long, default_value = "descriptors")]
    descriptors_key: String,
    /// c: target frames per chunk (K = max(1, ⌊N/c⌋), or ⌈N/c⌉ with --k-rule ceil).
    #[arg(long, default_value_t = PartitionConfig::default().chunk_size)]
    chunk_size: usize,
    /// Outer passes of the swap search (0 disables it).
    #[arg(long, default_value_t = PartitionConfig::default().iters)]
    iters: usize,
    #[arg(long, default_value_t = PartitionConfig::default().seed)]
    seed: u64,
    #[arg(long, value_enum, default_value_t = MethodArg::Da)]
    method: MethodArg,
    /// Frame put first in every chunk.
    #[arg(long, default_value_t = 0)]
    anchor: usize,
    #[arg(long, value_enum, default_value_t = KRuleArg::Floor)]
    k_rule: KRuleArg,
    /// Generator of the seeded split: chacha, or numpy (the authors' RandomState permutation).
    #[arg(long, value_enum, default_value_t = RngArg::Chacha)]
    rng: RngArg,
    /// Safetensors file with `positions_pred` [N, 3]: refine with chunk 0's rows of it.
    #[arg(long)]
    positions: Option<PathBuf>,
    #[arg(long, default_value = "positions_pred")]
    positions_key: String,
    /// Re-search every chunk in the refinement instead of freezing chunk 0.
    #[arg(long)]
    rechunk_all: bool,
    #[command(flatten)]
    pose: PoseWeighting,
    /// JSON list of chunk lists (anchor first), like `initial_chunks` in the fixtures.
    #[arg(long)]
    initial_split: Option<PathBuf>,
    /// Compute the similarity on the GPU.
    #[arg(long)]
    gpu: bool,
    #[arg(long, default_value = "plan.json")]
    out: PathBuf,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Da,
    Random,
    Sequential,
    Strided,
    Kmeans,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum KRuleArg {
    Floor,
    Ceil,
}

fn load_similarity(a: &PartitionArgs) -> Result<Similarity> {
    let (mut all, _) = tensorfile::read(&a.descriptors)?;
    let mut names: Vec<String> = all.keys().cloned().collect();
    names.sort();
    let key = match &a.similarity_key {
        Some(k) => Some(k.clone()),
        None if !all.contains_key(&a.descriptors_key) && all.contains_key("similarity") => {
            Some("similarity".to_string())
        }
        None => None,
    };
    if let Some(k) = key {
        let t = all.remove(&k).with_context(|| {
            format!(
                "{} has no tensor {k:?} (it has: {})",
                a.descriptors.display(),
                names.join(", ")
            )
        })?;
        if t.shape.len() != 2 || t.shape[0] != t.shape[1] {
            bail!("similarity {k:?} must be [N, N], got {:?}", t.shape);
        }
        return Ok(Similarity::from_matrix(t.data, t.shape[0])?);
    }
    let t = all.remove(&a.descriptors_key).with_context(|| {
        format!(
            "{} has no tensor {:?} (it has: {})",
            a.descriptors.display(),
            a.descriptors_key,
            names.join(", ")
        )
    })?;
    if t.shape.len() != 2 {
        bail!(
            "descriptors {:?} must be [N, d], got {:?}",
            a.descriptors_key,
            t.shape
        );
    }
    let desc = Descriptors::new(t.data, t.shape[0], t.shape[1])?;
    if a.gpu {
        let gpu = davggt::Gpu::new_headless(super::device::gpu_options(None)?)?;
        Ok(Similarity::from_descriptors_gpu(&gpu, desc)?)
    } else {
        Ok(Similarity::from_descriptors(desc))
    }
}

pub fn run(a: Args) -> Result<()> {
    let a = *a.inner;
    let t0 = Instant::now();
    let initial_split = match &a.initial_split {
        Some(p) => {
            let bytes = std::fs::read(p).with_context(|| format!("reading {}", p.display()))?;
            let v: Vec<Vec<usize>> = serde_json::from_slice(&bytes).with_context(|| {
                format!(
                    "{} is not a JSON list of chunk lists of frame indices",
                    p.display()
                )
            })?;
            Some(v)
        }
        None => None,
    };
    let sim = load_similarity(&a)?;
    let sim_s = t0.elapsed().as_secs_f64();
    let n = sim.n();
    let positions = match &a.positions {
        Some(p) => {
            let t = tensorfile::read_one(p, &a.positions_key)?;
            if t.shape != [n, 3] {
                bail!(
                    "{:?} in {} must be [{n}, 3], got {:?}",
                    a.positions_key,
                    p.display(),
                    t.shape
                );
            }
            let v: Vec<[f64; 3]> = t
                .data
                .chunks_exact(3)
                .map(|r| [r[0] as f64, r[1] as f64, r[2] as f64])
                .collect();
            Some(v)
        }
        None => None,
    };
    let cfg = PartitionConfig {
        chunk_size: a.chunk_size,
        iters: a.iters,
        seed: a.seed,
        method: match a.method {
            MethodArg::Da => Method::Da,
            MethodArg::Random => Method::Random,
            MethodArg::Sequential => Method::Sequential,
            MethodArg::Strided => Method::Strided,
            MethodArg::Kmeans => Method::Kmeans,
        },
        anchor: a.anchor,
        k_rule: match a.k_rule {
            KRuleArg::Floor => KRule::Floor,
            KRuleArg::Ceil => KRule::Ceil,
        },
        rng: a.rng.into(),
        rechunk_all: a.rechunk_all,
        gamma: a.pose.gamma,
        epsilon: a.pose.epsilon,
        tau: a.pose.tau,
        initial_split,
    };
    let (mut plan, mut report) = partition::partition(&sim, &cfg)?;
    let phase1 = report.clone();
    if let Some(p) = &positions {
        let pos0: Vec<[f64; 3]> = plan.chunks[0].iter().map(|&f| p[f]).collect();
        let (p2, r2) = partition::refine_with_positions(&sim, &plan, &pos0, &cfg)?;
        plan = p2;
        report = r2;
    }
    let d = &report.diversity;
    let out = json!({
        "chunks": plan.chunks,
        "anchor": plan.anchor,
        "objective": report.objective,
        "objective_with_anchor": report.objective_with_anchor,
        "objective_initial": phase1.objective_initial,
        "diversity": {"mean": d.mean, "std": d.std, "min": d.min, "max": d.max},
        "chunk_sizes": report.chunk_sizes,
        "method": plan.method.name(),
        "seed": plan.seed,
        "chunk_size": cfg.chunk_size,
        "k": plan.chunks.len(),
        "swaps": phase1.swaps,
        "passes": phase1.passes,
        "refine": report.refine.as_ref().map(|r| json!({
            "tau": r.tau,
            "swaps": report.swaps,
            "passes": report.passes,
            "combined_before": r.combined_before,
            "combined_after": r.combined_after,
            "pose_proximity_before": r.pose_proximity_before,
            "pose_proximity_after": r.pose_proximity_after,
        })),
        "timing_s": {
            "similarity": sim_s,
            "split": phase1.timing.split_s,
            "search": phase1.timing.search_s,
            "refine": if positions.is_some() { report.timing.total_s } else { 0.0 },
            "total": t0.elapsed().as_secs_f64(),
        },
    });
    let mut bytes = serde_json::to_vec_pretty(&out)?;
    bytes.push(b'\n');
    davggt::io::atomic::write_bytes(&a.out, &bytes)?;
    eprintln!(
        "{} frames → {} chunks, J = {:.6}, diversity {:.5} ± {:.5}, {} swaps in {} passes, {:.3} s → {}",
        n,
        plan.chunks.len(),
        report.objective,
        d.mean,
        d.std,
        phase1.swaps,
        phase1.passes,
        t0.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}
