//! `davggt bench partition`: partition time at N = 300 … 10,000 next to the authors' numpy
//! implementation, and J / time per method on the fixture sets.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};

use crate::partition::{
    self, Descriptors, Dissimilarity, Method, PartitionConfig, Score, Similarity, split,
};

#[derive(Clone, Debug)]
pub struct PartitionOptions {
    /// The partition fixture sets (`shared/fixtures/partition`); the method table is skipped
    /// when the folder is missing.
    pub fixtures: PathBuf,
    /// The GPU for the similarity, if one opens with these options.
    pub gpu: crate::GpuOptions,
}

impl Default for PartitionOptions {
    /// The fixtures beside the checkout this was built from.
    fn default() -> Self {
        Self {
            fixtures: PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../shared/fixtures/partition"),
            gpu: Default::default(),
        }
    }
}

/// The authors' mean `random_balanced_ls_revsim_split` wall time per (N, c), from the fixture
/// README (numpy 2.4.6, one thread, on this machine kind).
const AUTHORS_S: &[(usize, usize, f64)] = &[
    (300, 50, 0.016),
    (300, 100, 0.013),
    (1000, 50, 0.143),
    (1000, 100, 0.166),
    (3000, 50, 1.467),
    (3000, 100, 1.854),
];

/// Trajectory-like synthetic descriptors: a common component, a smooth drift along the frame
/// index and per-frame noise, L2-normalised (similarities mostly in 0.3–0.95 like DINO's).
fn synthetic(n: usize, d: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let common: Vec<f64> = (0..d).map(|_| next()).collect();
    let mut drift: Vec<f64> = (0..d).map(|_| next()).collect();
    let mut out = Vec::with_capacity(n * d);
    for _ in 0..n {
        for v in drift.iter_mut() {
            *v = 0.98 * *v + 0.2 * next();
        }
        for k in 0..d {
            out.push((common[k] + 0.8 * drift[k] + 0.5 * next()) as f32);
        }
    }
    out
}

/// CPU time of the calling thread (the search is single-threaded): the machine is shared, so
/// wall time alone mostly measures the other tenants. `CLOCK_THREAD_CPUTIME_ID` is exact to the
/// nanosecond, where the scheduler's statistics advance by ticks.
fn thread_cpu_s() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec for the call to fill.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } != 0 {
        return f64::NAN;
    }
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

pub fn run(opts: &PartitionOptions) -> Result<()> {
    let gpu = crate::Gpu::new_headless(opts.gpu.clone()).ok();
    match &gpu {
        Some(g) => println!("GPU: {} ({:?})", g.info.name, g.info.backend),
        None => println!("GPU: none (similarity on the host only)"),
    }
    println!("\n== partition time on synthetic descriptors (d = 1024), method da, 5 passes ==");
    println!(
        "(part_cpu: CPU seconds of the single search thread; ratio = authors' numpy s / part_cpu)"
    );
    println!(
        "{:>6} {:>4} {:>4} {:>9} {:>9} {:>9} {:>9} {:>9} {:>7} {:>9} {:>9} {:>7}",
        "N",
        "c",
        "K",
        "sim_cpu_s",
        "sim_gpu_s",
        "part_wall",
        "part_cpu",
        "refine_s",
        "swaps",
        "J",
        "authors_s",
        "ratio"
    );
    for &n in &[300usize, 1000, 3000, 10_000] {
        let d = 1024;
        let raw = synthetic(n, d, n as u64);
        let t = Instant::now();
        let desc = Descriptors::new(raw.clone(), n, d)?;
        let sim = Similarity::from_descriptors(desc.clone());
        let sim_cpu = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let fast = Similarity::from_descriptors_f32(desc.clone());
        let sim_f32 = t.elapsed().as_secs_f64();
        let worst = fast
            .matrix()
            .iter()
            .zip(sim.matrix())
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        println!(
            "  N={n}: host similarity f64-accumulate {sim_cpu:.3} s, f32 sgemm {sim_f32:.3} s (max diff {worst:.1e})"
        );
        // Chunks of c = 50 or 100 hold at most 2c − 1 frames.
        let sums = if Dissimilarity(&sim).sums_exact(199) {
            "from the blocks"
        } else {
            "as the authors do"
        };
        println!("  N={n}: the search keeps its chunk sums {sums}");
        let sim_gpu = match &gpu {
            Some(g) if n >= 3000 => {
                let t = Instant::now();
                let s = partition::similarity_host(g, &desc)?;
                let dt = t.elapsed().as_secs_f64();
                let worst = s
                    .iter()
                    .zip(sim.matrix())
                    .map(|(a, b)| (a - b).abs())
                    .fold(0f32, f32::max);
                eprintln!("  GPU similarity N={n}: max |gpu − cpu| = {worst:.2e}");
                Some(dt)
            }
            _ => None,
        };
        for &c in &[50usize, 100] {
            let cfg = PartitionConfig {
                chunk_size: c,
                ..Default::default()
            };
            let cpu0 = thread_cpu_s();
            let (plan, rep) = partition::partition(&sim, &cfg)?;
            let part_cpu = thread_cpu_s() - cpu0;
            let pos0: Vec<[f64; 3]> = plan.chunks[0]
                .iter()
                .map(|&f| [f as f64 * 0.1, (f as f64 * 0.05).sin(), 0.0])
                .collect();
            let (_, rr) = partition::refine_with_positions(&sim, &plan, &pos0, &cfg)?;
            let authors = AUTHORS_S.iter().find(|a| a.0 == n && a.1 == c).map(|a| a.2);
            // The similarity a pipeline on this adapter computes.
            let picked = match (
                partition::similarity_route(gpu.as_ref().map(|g| &g.info)),
                sim_gpu,
            ) {
                (partition::SimilarityRoute::GpuKernel, Some(t)) => t,
                _ => sim_f32,
            };
            println!(
                "{:>6} {:>4} {:>4} {:>9.3} {:>9} {:>9.4} {:>9.4} {:>9.3} {:>7} {:>9.1} {:>9} {:>7}",
                n,
                c,
                plan.chunks.len(),
                sim_cpu,
                sim_gpu.map_or("-".into(), |v| format!("{v:.3}")),
                rep.timing.total_s,
                part_cpu,
                rr.timing.total_s,
                rep.swaps,
                rep.objective,
                authors.map_or("-".into(), |v| format!("{v:.3}")),
                authors.map_or("-".into(), |v| format!("{:.0}x", v / part_cpu)),
            );
            if n == 10_000 {
                println!(
                    "        N = 10,000, c = {c}: similarity (this adapter's pick, wall) + partition (cpu) = {:.3} s",
                    picked + part_cpu
                );
            }
        }
    }
    fixture_runs(&opts.fixtures)?;
    fixture_methods(&opts.fixtures)
}

/// The authors' own runs: each fixture run's initial split searched on its similarity (the
/// results are the authors', bit for bit), timed against that run's `ls_s` (their local search)
/// and `wall_s` (the whole `random_balanced_ls_revsim_split` call).
fn fixture_runs(dir: &Path) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    let reference: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("reference.json")).context("reading reference.json")?,
    )?;
    println!("\n== the authors' runs (their initial splits, 5 seeds; best of 3 per run) ==");
    println!("(tracked_cpu: the same search keeping the sums as the authors do, for comparison)");
    println!(
        "{:<16} {:>4} {:>7} {:>11} {:>10} {:>10} {:>10} {:>8} {:>8}",
        "set", "c", "sums", "tracked_cpu", "ours_cpu", "authors_ls", "authors_s", "x ls", "x wall"
    );
    for set in ["traj_n300", "traj_n1000", "redundant_n1000", "traj_n3000"] {
        let desc = crate::io::tensorfile::read_one(
            &dir.join(format!("{set}.safetensors")),
            "descriptors",
        )?;
        let (n, d) = (desc.shape[0], desc.shape[1]);
        let sim = Similarity::from_descriptors(Descriptors::new(desc.data, n, d)?);
        let runs: serde_json::Value = serde_json::from_slice(
            &std::fs::read(dir.join(format!("{set}.runs.json")))
                .with_context(|| format!("reading {set}.runs.json"))?,
        )?;
        let refs = reference["sets"][set]["runs"]
            .as_array()
            .context("reference.json: no runs")?;
        let runs = runs["runs"].as_array().context("runs.json: no runs")?;
        for c in [50u64, 100] {
            let (mut ours, mut tracked, mut ls, mut wall, mut sums) = (0.0, 0.0, 0.0, 0.0, "");
            for (run, r) in runs.iter().zip(refs) {
                if run["chunk_size"].as_u64() != Some(c) {
                    continue;
                }
                let initial: Vec<Vec<usize>> =
                    serde_json::from_value(run["initial_chunks"].clone())?;
                let start = split::strip_anchor(&initial, 0);
                let score = Dissimilarity(&sim);
                sums = if partition::search::block_sums_apply(&start, &score) {
                    "block"
                } else {
                    "tracked"
                };
                let best_of_3 = |how| {
                    let mut best = f64::INFINITY;
                    for _ in 0..3 {
                        let mut chunks = start.clone();
                        let t = thread_cpu_s();
                        partition::search::local_search_with(&mut chunks, &score, 5, false, how);
                        best = best.min(thread_cpu_s() - t);
                    }
                    best
                };
                ours += best_of_3(partition::search::Sums::Auto);
                tracked += best_of_3(partition::search::Sums::Tracked);
                ls += r["ls_s"].as_f64().unwrap_or(f64::NAN);
                wall += r["wall_s"].as_f64().unwrap_or(f64::NAN);
            }
            println!(
                "{:<16} {:>4} {:>7} {:>11.4} {:>10.4} {:>10.3} {:>10.3} {:>7.1}x {:>7.1}x",
                set,
                c,
                sums,
                tracked,
                ours,
                ls,
                wall,
                ls / ours,
                wall / ours
            );
        }
    }
    Ok(())
}

fn fixture_methods(dir: &Path) -> Result<()> {
    if !dir.exists() {
        println!(
            "\n(fixtures not found at {}: skipping the method table)",
            dir.display()
        );
        return Ok(());
    }
    let reference: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.join("reference.json")).context("reading reference.json")?,
    )?;
    println!(
        "\n== methods on the fixture sets (5 seeds, ChaCha RNG; authors' da J for comparison) =="
    );
    println!(
        "{:<16} {:>4} {:<11} {:>12} {:>10} {:>9} {:>12} {:>9}",
        "set", "c", "method", "J mean", "div std", "cpu_s", "authors J", "rel diff"
    );
    let seeds = [42u64, 123, 456, 789, 1024];
    for set in ["traj_n300", "traj_n1000", "redundant_n1000", "traj_n3000"] {
        let path = dir.join(format!("{set}.safetensors"));
        let desc = crate::io::tensorfile::read_one(&path, "descriptors")?;
        let (n, d) = (desc.shape[0], desc.shape[1]);
        let sim = Similarity::from_descriptors(Descriptors::new(desc.data, n, d)?);
        for c in [50usize, 100] {
            let runs = reference["sets"][set]["runs"].as_array().unwrap();
            let js: Vec<f64> = runs
                .iter()
                .filter(|r| r["chunk_size"].as_u64() == Some(c as u64))
                .map(|r| r["J_final"].as_f64().unwrap())
                .collect();
            let authors = js.iter().sum::<f64>() / js.len() as f64;
            for m in Method::ALL {
                let (mut j, mut t, mut sd) = (0.0, 0.0, 0.0);
                for &seed in &seeds {
                    let cfg = PartitionConfig {
                        chunk_size: c,
                        seed,
                        method: m,
                        ..Default::default()
                    };
                    let c0 = thread_cpu_s();
                    let (_, rep) = partition::partition(&sim, &cfg)?;
                    j += rep.objective;
                    t += thread_cpu_s() - c0;
                    sd += rep.diversity.std;
                }
                let k = seeds.len() as f64;
                let (j, t, sd) = (j / k, t / k, sd / k);
                println!(
                    "{:<16} {:>4} {:<11} {:>12.3} {:>10.5} {:>9.4} {:>12} {:>9}",
                    set,
                    c,
                    m.name(),
                    j,
                    sd,
                    t,
                    if m == Method::Da {
                        format!("{authors:.3}")
                    } else {
                        "".into()
                    },
                    if m == Method::Da {
                        format!("{:.1e}", (j - authors) / authors)
                    } else {
                        "".into()
                    },
                );
            }
        }
    }
    Ok(())
}
