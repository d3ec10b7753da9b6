//! The partitioner against the authors' own results (shared/fixtures/partition), plus
//! invariants on random instances and the edge cases.
mod common;

use std::path::Path;

use davggt::io::tensorfile;
use davggt::partition::{
    self, Descriptors, Dissimilarity, KRule, Method, PartitionConfig, Plan, RngKind, Score,
    Similarity, split,
};
use serde_json::Value;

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
    let from_desc = Similarity::from_descriptors(Descriptors::new(desc.data.clone(), n, d).unwrap());
    let sim = match t.get("similarity") {
        Some(s) => {
            // The host similarity of the stored descriptors is the authors' matrix bit for bit.
            assert_eq!(s.shape, vec![n, n]);
            assert!(
                s.data.iter().zip(from_desc.matrix()).all(|(a, b)| a.to_bits() == b.to_bits()),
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
    let runs: Value =
        serde_json::from_slice(&std::fs::read(dir.join(format!("{name}.runs.json"))).unwrap())
            .unwrap();
    let all: Value =
        serde_json::from_slice(&std::fs::read(dir.join("reference.json")).unwrap()).unwrap();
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
        let ours = split::insert_anchor(
            &split::strip_anchor(&split::round_robin(&perm, k), 0),
            0,
        );
        assert_eq!(ours, initial, "{what}: numpy-legacy initial split");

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
        let pos0: Vec<[f64; 3]> = plan.chunks[0].iter().map(|&f| set.positions_pred[f]).collect();
        let pseudo = partition::refine::pseudo_positions(&set.sim, &plan.chunks[0], &pos0, cfg.gamma)
            .unwrap();
        for (f, want) in run["chunk0_pseudo_positions_first5"].as_array().unwrap().iter().enumerate() {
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
        assert!(rel(info.tau, tau) < 1e-5, "{what}: tau {} vs {tau}", info.tau);
        for (got, key) in [
            (info.combined_before, "J_combined_remaining_before"),
            (info.combined_after, "J_combined_remaining_after"),
            (info.pose_proximity_before, "pose_proximity_remaining_before"),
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
