//! The partitioner against the authors' own results (shared/fixtures/partition), plus
//! invariants on random instances and the edge cases.

use std::path::Path;

use davggt::io::tensorfile;
use davggt::partition::{
    self, Descriptors, Dissimilarity, KRule, Method, PartitionConfig, Plan, RngKind, Score,
    Similarity, search, split,
};
use serde_json::Value;

use crate::common;

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

fn chunks_of(v: &Value) -> Vec<Vec<usize>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|c| {
            c.as_array()
                .unwrap()
                .iter()
                .map(|f| f.as_u64().unwrap() as usize)
                .collect()
        })
        .collect()
}

struct Set {
    sim: Similarity,
    positions_pred: Vec<[f64; 3]>,
    runs: Vec<Value>,
    reference: Value,
}

fn load_set(dir: &Path, name: &str) -> Set {
    let (t, _) = tensorfile::read(&dir.join(format!("{name}.safetensors"))).unwrap();
    let desc = &t["descriptors"];
    let (n, d) = (desc.shape[0], desc.shape[1]);
    let from_desc =
        Similarity::from_descriptors(Descriptors::new(desc.data.clone(), n, d).unwrap());
    let sim = match t.get("similarity") {
        Some(s) => {
            // The host similarity of the stored descriptors is the authors' matrix bit for bit.
            assert_eq!(s.shape, vec![n, n]);
            assert!(
                s.data
                    .iter()
                    .zip(from_desc.matrix())
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{name}: host similarity differs from the stored one"
            );
            Similarity::from_matrix(s.data.clone(), n).unwrap()
        }
        None => from_desc,
    };
    let p = &t["positions_pred"];
    assert_eq!(p.shape, vec![n, 3]);
    let positions_pred = p
        .data
        .chunks_exact(3)
        .map(|r| [r[0] as f64, r[1] as f64, r[2] as f64])
        .collect();
    let runs = common::json(&dir.join(format!("{name}.runs.json")));
    let all = common::json(&dir.join("reference.json"));
    let reference = all["sets"][name].clone();
    let want_sums = reference["similarity_row_sums_first8"].as_array().unwrap();
    for (i, w) in want_sums.iter().enumerate() {
        let got: f64 = sim.row(i).iter().map(|&v| v as f64).sum();
        assert!(
            rel(got, w.as_f64().unwrap()) < 1e-12,
            "{name}: similarity row {i} sums to {got}, reference {w}"
        );
    }
    Set {
        sim,
        positions_pred,
        runs: runs["runs"].as_array().unwrap().clone(),
        reference,
    }
}

fn check_set(name: &str) {
    let Some(dir) = common::fixtures("partition") else {
        return;
    };
    let set = load_set(&dir, name);
    let refs = set.reference["runs"].as_array().unwrap();
    assert_eq!(refs.len(), set.runs.len());
    let mut worst_j = 0f64;
    for (run, r) in set.runs.iter().zip(refs) {
        let c = run["chunk_size"].as_u64().unwrap() as usize;
        let seed = run["seed"].as_u64().unwrap();
        assert_eq!(r["chunk_size"].as_u64().unwrap() as usize, c);
        assert_eq!(r["seed"].as_u64().unwrap(), seed);
        let what = format!("{name} c={c} seed={seed}");
        let initial = chunks_of(&run["initial_chunks"]);
        // Our NumPy-compatible RNG reproduces the authors' initial split exactly.
        let n = set.sim.n();
        let k = split::num_chunks(n, c, KRule::Floor);
        assert_eq!(k, r["K"].as_u64().unwrap() as usize, "{what}: K");
        let perm = split::permutation(n, seed, RngKind::NumpyLegacy).unwrap();
        let ours = split::insert_anchor(&split::strip_anchor(&split::round_robin(&perm, k), 0), 0);
        assert_eq!(ours, initial, "{what}: numpy-legacy initial split");

        // The fixture similarities qualify for the block-sum search, so these runs check it.
        assert!(
            search::block_sums_apply(&split::strip_anchor(&initial, 0), &Dissimilarity(&set.sim)),
            "{what}: the block-sum search does not apply"
        );
        let cfg = PartitionConfig {
            chunk_size: c,
            seed,
            initial_split: Some(initial.clone()),
            ..Default::default()
        };
        let (plan, report) = partition::partition(&set.sim, &cfg).unwrap();
        assert_eq!(
            plan.chunks,
            chunks_of(&run["final_chunks"]),
            "{what}: final_chunks"
        );
        for (got, key) in [
            (report.objective_initial, "J_initial"),
            (report.objective, "J_final"),
            (report.objective_with_anchor, "J_final_with_anchor"),
            (report.diversity.mean, "chunk_diversity_mean"),
            (report.diversity.min, "chunk_diversity_min"),
            (report.diversity.max, "chunk_diversity_max"),
        ] {
            let want = r[key].as_f64().unwrap();
            worst_j = worst_j.max(rel(got, want));
            assert!(rel(got, want) < 1e-12, "{what}: {key} {got} vs {want}");
        }
        let std_want = r["chunk_diversity_std"].as_f64().unwrap();
        assert!(
            (report.diversity.std - std_want).abs() < 1e-12,
            "{what}: diversity std {} vs {std_want}",
            report.diversity.std
        );
        let sizes: Vec<usize> = r["chunk_sizes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(report.chunk_sizes, sizes, "{what}: chunk sizes");

        // Refinement from chunk 0's rows of positions_pred, in chunk-0 order.
        let pos0: Vec<[f64; 3]> = plan.chunks[0]
            .iter()
            .map(|&f| set.positions_pred[f])
            .collect();
        let pseudo =
            partition::refine::pseudo_positions(&set.sim, &plan.chunks[0], &pos0, cfg.gamma)
                .unwrap();
        for (f, want) in run["chunk0_pseudo_positions_first5"]
            .as_array()
            .unwrap()
            .iter()
            .enumerate()
        {
            for c in 0..3 {
                let w = want[c].as_f64().unwrap();
                assert!(
                    (pseudo[f][c] - w).abs() <= 1e-6 * w.abs().max(1e-3),
                    "{what}: pseudo position of frame {f}: {:?} vs {want}",
                    pseudo[f]
                );
            }
        }
        let (refined, rr) = partition::refine_with_positions(&set.sim, &plan, &pos0, &cfg).unwrap();
        assert_eq!(
            refined.chunks,
            chunks_of(&run["rechunked"]),
            "{what}: rechunked"
        );
        let rf = &r["refine"];
        let j_app = rf["J_appearance_after"].as_f64().unwrap();
        assert!(
            rel(rr.objective, j_app) < 1e-12,
            "{what}: J after refinement {} vs {j_app}",
            rr.objective
        );
        let info = rr.refine.unwrap();
        // τ, U′ and W go through float32 softmax and exp whose last bits numpy's SIMD kernels
        // and libm need not share (the README's float64 port moves τ by ~1e-6).
        let tau = rf["tau_used"].as_f64().unwrap();
        assert!(
            rel(info.tau, tau) < 1e-5,
            "{what}: tau {} vs {tau}",
            info.tau
        );
        for (got, key) in [
            (info.combined_before, "J_combined_remaining_before"),
            (info.combined_after, "J_combined_remaining_after"),
            (
                info.pose_proximity_before,
                "pose_proximity_remaining_before",
            ),
            (info.pose_proximity_after, "pose_proximity_remaining_after"),
        ] {
            let want = rf[key].as_f64().unwrap();
            assert!(rel(got, want) < 1e-6, "{what}: {key} {got} vs {want}");
        }
    }
    eprintln!(
        "{name}: {} runs bit-exact, worst J relative error {worst_j:.2e}",
        set.runs.len()
    );
}

#[test]
fn bit_exact_traj_n300() {
    check_set("traj_n300");
}
#[test]
fn bit_exact_traj_n1000() {
    check_set("traj_n1000");
}
#[test]
fn bit_exact_redundant_n1000() {
    check_set("redundant_n1000");
}
#[test]
fn bit_exact_traj_n3000() {
    check_set("traj_n3000");
}

/// Random unit descriptors with a shared component (similarities mostly positive, some negative).
fn random_sim(n: usize, d: usize, seed: u64) -> Similarity {
    let raw: Vec<f32> = common::rand_vec(n * d, seed)
        .iter()
        .enumerate()
        .map(|(i, v)| v + 0.4 * (((i % d) * 7 % 13) as f32 / 13.0))
        .collect();
    Similarity::from_descriptors(Descriptors::new(raw, n, d).unwrap())
}

fn check_plan(plan: &Plan, n: usize, balanced: bool) {
    let a = plan.anchor;
    let mut seen = vec![0usize; n];
    for c in &plan.chunks {
        assert_eq!(c[0], a, "anchor first in every chunk");
        assert_eq!(
            c.iter().filter(|&&f| f == a).count(),
            1,
            "anchor once per chunk"
        );
        for &f in &c[1..] {
            seen[f] += 1;
        }
    }
    for (f, &s) in seen.iter().enumerate() {
        if f != a {
            assert_eq!(s, 1, "frame {f} in exactly one chunk");
        }
    }
    if balanced {
        // Before the anchor was put everywhere, one chunk (the anchor's own) held it and the
        // others did not: with that chunk counted as is and the others less one, sizes differ
        // by at most one.
        let m: Vec<usize> = plan.chunks.iter().map(|c| c.len() - 1).collect();
        let ok = (0..m.len()).any(|o| {
            let s: Vec<usize> = m
                .iter()
                .enumerate()
                .map(|(k, &v)| v + usize::from(k == o))
                .collect();
            s.iter().max().unwrap() - s.iter().min().unwrap() <= 1
        });
        assert!(ok, "unbalanced sizes {m:?}");
    }
}

#[test]
fn invariants_on_random_instances() {
    for (case, &(n, d, c, anchor)) in [
        (97usize, 16usize, 10usize, 0usize),
        (150, 8, 25, 37),
        (64, 5, 7, 63),
        (211, 12, 30, 5),
    ]
    .iter()
    .enumerate()
    {
        let sim = random_sim(n, d, 100 + case as u64);
        for &k_rule in &[KRule::Floor, KRule::Ceil] {
            for method in Method::ALL {
                let cfg = PartitionConfig {
                    chunk_size: c,
                    seed: 7 + case as u64,
                    method,
                    anchor,
                    k_rule,
                    ..Default::default()
                };
                let (plan, rep) = partition::partition(&sim, &cfg).unwrap();
                let k = split::num_chunks(n, c, k_rule);
                assert_eq!(plan.chunks.len(), k);
                check_plan(&plan, n, true);
                // The reported J is a direct recount over the plan.
                let d = Dissimilarity(&sim);
                let mut j = 0.0;
                for ch in &plan.chunks {
                    let m: Vec<usize> = ch.iter().copied().filter(|&f| f != anchor).collect();
                    for x in 0..m.len() {
                        for y in x + 1..m.len() {
                            j += d.at(m[x], m[y]);
                        }
                    }
                }
                assert!(
                    rel(rep.objective, j) < 1e-12,
                    "J {} vs recount {j}",
                    rep.objective
                );
                if method == Method::Da {
                    assert!(rep.objective >= rep.objective_initial - 1e-9);
                }
            }
        }
    }
}

#[test]
fn objective_never_decreases_across_a_pass() {
    let sim = random_sim(180, 10, 3);
    let d = Dissimilarity(&sim);
    let perm = split::permutation(180, 1, RngKind::ChaCha).unwrap();
    let mut chunks = split::strip_anchor(&split::round_robin(&perm, 6), 0);
    let stats = partition::search::local_search(&mut chunks, &d, 10, true);
    assert!(stats.swaps > 0);
    assert_eq!(stats.objective_per_pass.len(), stats.passes + 1);
    for w in stats.objective_per_pass.windows(2) {
        assert!(
            w[1] >= w[0] - 1e-9,
            "J went down: {:?}",
            stats.objective_per_pass
        );
    }
    // Converged (the last pass made no swap) or stopped by the pass limit.
    assert!(stats.passes <= 10);
    // Every swap gains more than the threshold, so J rose by at least swaps × 1e-8.
    let gain = stats.objective_per_pass.last().unwrap() - stats.objective_per_pass[0];
    assert!(gain > stats.swaps as f64 * 1e-8);
}

#[test]
fn own_rng_matches_the_authors_objective() {
    let Some(dir) = common::fixtures("partition") else {
        return;
    };
    let set = load_set(&dir, "traj_n1000");
    for c in [50usize, 100] {
        let js: Vec<f64> = set.reference["runs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["chunk_size"].as_u64() == Some(c as u64))
            .map(|r| r["J_final"].as_f64().unwrap())
            .collect();
        let authors = js.iter().sum::<f64>() / js.len() as f64;
        for seed in [1u64, 2, 3] {
            let cfg = PartitionConfig {
                chunk_size: c,
                seed,
                ..Default::default()
            };
            let (plan, rep) = partition::partition(&set.sim, &cfg).unwrap();
            check_plan(&plan, 1000, true);
            let r = rel(rep.objective, authors);
            eprintln!(
                "traj_n1000 c={c} chacha seed {seed}: J {} vs authors' mean {authors} ({r:.1e})",
                rep.objective
            );
            assert!(r < 1e-4, "J {} vs authors' mean {authors}", rep.objective);
        }
    }
}

#[test]
fn edge_cases() {
    // N < 2c: one chunk with every frame, anchor first, no search, refinement a no-op.
    let sim = random_sim(60, 6, 9);
    let cfg = PartitionConfig::default();
    let (plan, rep) = partition::partition(&sim, &cfg).unwrap();
    assert_eq!(plan.chunks.len(), 1);
    assert_eq!(plan.chunks[0].len(), 60);
    assert_eq!(rep.swaps, 0);
    let pos0 = vec![[0.0; 3]; 60];
    let (p2, _) = partition::refine_with_positions(&sim, &plan, &pos0, &cfg).unwrap();
    assert_eq!(p2, plan);

    // K = 2: with chunk 0 frozen the refinement leaves the plan alone; with rechunk_all it runs.
    let sim = random_sim(120, 6, 10);
    let (plan, _) = partition::partition(&sim, &cfg).unwrap();
    assert_eq!(plan.chunks.len(), 2);
    let pos0: Vec<[f64; 3]> = plan.chunks[0]
        .iter()
        .map(|&f| [f as f64, 0.0, 0.0])
        .collect();
    let (p2, r2) = partition::refine_with_positions(&sim, &plan, &pos0, &cfg).unwrap();
    assert_eq!(p2, plan);
    assert_eq!(r2.swaps, 0);
    let all = PartitionConfig {
        rechunk_all: true,
        ..Default::default()
    };
    let (p3, r3) = partition::refine_with_positions(&sim, &plan, &pos0, &all).unwrap();
    check_plan(&p3, 120, true);
    let info = r3.refine.unwrap();
    assert!(info.combined_after >= info.combined_before);

    // N = 1.
    let one = Similarity::from_matrix(vec![1.0], 1).unwrap();
    let (plan, rep) = partition::partition(&one, &cfg).unwrap();
    assert_eq!(plan.chunks, vec![vec![0]]);
    assert_eq!(rep.objective, 0.0);

    // Duplicate descriptors: identical rows give δ = 0 between them; the search still balances
    // and keeps duplicates apart where it can.
    let mut raw = common::rand_vec(40 * 8, 11);
    let first: Vec<f32> = raw[..8].to_vec();
    for r in 1..20 {
        raw[r * 8..(r + 1) * 8].copy_from_slice(&first);
    }
    let dup = Similarity::from_descriptors(Descriptors::new(raw, 40, 8).unwrap());
    let (plan, _) = partition::partition(
        &dup,
        &PartitionConfig {
            chunk_size: 10,
            ..Default::default()
        },
    )
    .unwrap();
    check_plan(&plan, 40, true);

    // NaN in a descriptor or the similarity: a clear error.
    let mut raw = common::rand_vec(30 * 4, 12);
    raw[17] = f32::NAN;
    let err = Descriptors::new(raw, 30, 4).unwrap_err().to_string();
    assert!(
        err.contains("frame 4") && err.contains("non-finite"),
        "{err}"
    );
    let mut m = vec![0.5f32; 9];
    m[5] = f32::INFINITY;
    assert!(Similarity::from_matrix(m, 3).is_err());

    // Bad configurations.
    let sim = random_sim(30, 4, 13);
    for bad in [
        PartitionConfig {
            chunk_size: 0,
            ..Default::default()
        },
        PartitionConfig {
            anchor: 30,
            ..Default::default()
        },
        PartitionConfig {
            initial_split: Some(vec![(0..29).collect()]),
            ..Default::default()
        },
    ] {
        assert!(partition::partition(&sim, &bad).is_err());
    }
    // k-means needs descriptors.
    let (plan, _) = partition::partition(
        &Similarity::from_matrix(sim.matrix().to_vec(), 30).unwrap(),
        &PartitionConfig::default(),
    )
    .unwrap();
    assert_eq!(plan.chunks.len(), 1);
    assert!(
        partition::partition(
            &Similarity::from_matrix(sim.matrix().to_vec(), 30).unwrap(),
            &PartitionConfig {
                method: Method::Kmeans,
                ..Default::default()
            },
        )
        .is_err()
    );
}

/// Searches from the same seeded split with the authors' bookkeeping and with `Auto`.
fn both_bookkeepings(sim: &Similarity, k: usize, seed: u64) -> (Vec<Vec<u32>>, Vec<Vec<u32>>) {
    let d = Dissimilarity(sim);
    let perm = split::permutation(sim.n(), seed, RngKind::ChaCha).unwrap();
    let start = split::strip_anchor(&split::round_robin(&perm, k), 0);
    let (mut tracked, mut auto) = (start.clone(), start);
    let st = search::local_search_with(&mut tracked, &d, 5, true, search::Sums::Tracked);
    let sa = search::local_search_with(&mut auto, &d, 5, true, search::Sums::Auto);
    assert!(st.swaps > 0, "the instance must make the search swap");
    assert_eq!(st, sa, "swaps, passes and the objective per pass");
    (tracked, auto)
}

#[test]
fn block_sums_give_the_authors_swaps() {
    // Uneven chunk sizes (n not a multiple of k) and several chunk counts.
    for (n, d, k, seed) in [(181, 12, 6, 1), (240, 8, 3, 2), (317, 24, 9, 3)] {
        let sim = random_sim(n, d, seed);
        let perm = split::permutation(n, seed, RngKind::ChaCha).unwrap();
        let start = split::strip_anchor(&split::round_robin(&perm, k), 0);
        assert!(
            search::block_sums_apply(&start, &Dissimilarity(&sim)),
            "n={n}: the block-sum search should apply"
        );
        let (tracked, auto) = both_bookkeepings(&sim, k, seed);
        assert_eq!(tracked, auto, "n={n} k={k}: chunk lists");
    }
}

#[test]
fn block_sums_stand_aside_where_sums_would_round() {
    let sim = random_sim(120, 8, 4);
    let n = sim.n();
    let start = split::strip_anchor(&split::round_robin(&(0..n).collect::<Vec<_>>(), 4), 0);
    assert!(search::block_sums_apply(&start, &Dissimilarity(&sim)));
    // One tiny positive similarity puts δ's last bits far below the sums' unit in the last
    // place: sums of such δ's round, so their order matters and the authors' is kept.
    let mut m = sim.matrix().to_vec();
    m[5 * n + 7] = 1e-30;
    m[7 * n + 5] = 1e-30;
    let tiny = Similarity::from_matrix(m.clone(), n).unwrap();
    assert!(!search::block_sums_apply(&start, &Dissimilarity(&tiny)));
    // An asymmetric matrix: u_k1(g) is no longer a column sum of the block.
    m[5 * n + 7] = 0.25;
    m[7 * n + 5] = 0.5;
    let asym = Similarity::from_matrix(m, n).unwrap();
    assert!(!search::block_sums_apply(&start, &Dissimilarity(&asym)));
    // Both still search, and as the authors' bookkeeping does.
    for s in [&tiny, &asym] {
        let (tracked, auto) = both_bookkeepings(s, 4, 5);
        assert_eq!(tracked, auto);
    }
}

fn adapter(name: &str, device_type: davggt::wgpu::DeviceType) -> davggt::wgpu::AdapterInfo {
    davggt::wgpu::AdapterInfo {
        name: name.into(),
        vendor: 0,
        device: 0,
        device_type,
        device_pci_bus_id: String::new(),
        driver: String::new(),
        driver_info: String::new(),
        backend: davggt::wgpu::Backend::Vulkan,
        subgroup_min_size: 0,
        subgroup_max_size: 0,
        transient_saves_memory: None,
        limit_bucket: None,
    }
}

#[test]
fn the_similarity_runs_on_a_real_gpu_only() {
    use davggt::partition::{SimilarityBackend, SimilarityRoute, similarity_route};
    use davggt::wgpu::DeviceType;
    // Software adapters run the kernel on the CPU's cores: the host sgemm is faster there.
    for (name, kind) in [
        ("llvmpipe (LLVM 15.0.6, 256 bits)", DeviceType::Cpu),
        ("SwiftShader Device (Subzero)", DeviceType::Other),
        ("Microsoft Basic Render Driver", DeviceType::Other),
        ("Some software renderer", DeviceType::Cpu),
    ] {
        let a = adapter(name, kind);
        assert_eq!(
            similarity_route(Some(&a)),
            SimilarityRoute::HostF32,
            "{name}"
        );
    }
    for (name, kind) in [
        ("NVIDIA H100 80GB HBM3", DeviceType::DiscreteGpu),
        ("Intel(R) Arc(tm) Graphics", DeviceType::IntegratedGpu),
    ] {
        let a = adapter(name, kind);
        assert_eq!(
            similarity_route(Some(&a)),
            SimilarityRoute::GpuKernel,
            "{name}"
        );
    }
    assert_eq!(similarity_route(None), SimilarityRoute::HostF32);

    // What the backends compute follows the route.
    let raw = common::rand_vec(70 * 24, 11);
    let desc = Descriptors::new(raw, 70, 24).unwrap();
    let host = Similarity::from_descriptors_f32(desc.clone());
    let cpu = common::host();
    assert_eq!(
        cpu.similarity(desc.clone()).unwrap().matrix(),
        host.matrix()
    );
    if let Some(gpu) = common::gpu() {
        let got = gpu.similarity(desc.clone()).unwrap();
        match similarity_route(Some(&gpu.info)) {
            SimilarityRoute::HostF32 => assert_eq!(got.matrix(), host.matrix()),
            SimilarityRoute::GpuKernel => {
                let kernel = Similarity::from_descriptors_gpu(&gpu, desc).unwrap();
                assert_eq!(got.matrix(), kernel.matrix());
            }
        }
    }
}
