//! `reconstruct --align authors --rng numpy` against the authors' own 3-D evaluation path run on
//! the tiny fixture model (`pipeline/` fixture): the chunk lists before and after the pose-aware
//! re-chunking must be equal, every merged tensor within its tolerance, on the GPU and the CPU
//! backends. The run uses the CLI's defaults for every setting the authors' script exposes, so a
//! default that drifted from theirs fails here too.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};
use serde_json::Value;

use crate::common;

struct Fixture {
    images: PathBuf,
    config: PathBuf,
    weights: PathBuf,
    expected: Value,
    tolerances: Value,
    tensors: Vec<u8>,
}

fn fixture() -> Option<Fixture> {
    let p = common::fixtures("pipeline")?;
    let (config, weights) = common::tiny()?;
    let tensors = p.join("expected.safetensors");
    Some(Fixture {
        images: p.join("images"),
        config,
        weights,
        expected: common::json(&p.join("expected.json")),
        tolerances: common::json(&p.join("tolerances.json")),
        tensors: std::fs::read(&tensors).unwrap_or_else(|e| panic!("{}: {e}", tensors.display())),
    })
}

/// Tensors by name: shape and values as f64.
type Tensors = HashMap<String, (Vec<usize>, Vec<f64>)>;

/// Every tensor of a safetensors file as f64, with its shape.
fn tensors_f64(bytes: &[u8]) -> Tensors {
    let st = SafeTensors::deserialize(bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, v)| {
            let data = match v.dtype() {
                Dtype::F64 => bytemuck::pod_collect_to_vec::<u8, f64>(v.data()),
                Dtype::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(v.data())
                    .into_iter()
                    .map(f64::from)
                    .collect(),
                d => panic!("{name}: unexpected dtype {d:?}"),
            };
            (name, (v.shape().to_vec(), data))
        })
        .collect()
}

fn chunk_lists(v: &Value) -> Vec<Vec<u64>> {
    v.as_array()
        .unwrap_or_else(|| panic!("not a list of chunks: {v}"))
        .iter()
        .map(|c| {
            c.as_array()
                .unwrap()
                .iter()
                .map(|f| f.as_u64().unwrap())
                .collect()
        })
        .collect()
}

/// The largest `|a − e| / (atol + rtol·|e|)` (numpy.allclose form; ≤ 1 passes) and its index.
fn worst_ratio(actual: &[f64], expected: &[f64], atol: f64, rtol: f64) -> (f64, usize) {
    assert_eq!(actual.len(), expected.len());
    let mut worst = (0.0, 0);
    for (i, (&a, &e)) in actual.iter().zip(expected).enumerate() {
        let r = (a - e).abs() / (atol + rtol * e.abs());
        let r = if r.is_nan() { f64::INFINITY } else { r };
        if r > worst.0 {
            worst = (r, i);
        }
    }
    worst
}

/// `davggt reconstruct` on the fixture's photos with the authors' settings; `cpu` picks the CPU
/// backend. Returns the summary and the dumped tensors.
fn run(fx: &Fixture, out: &Path, cpu: bool, extra: &[&str]) -> (Value, Tensors) {
    let chunk_size = fx.expected["chunk_size"].as_u64().unwrap().to_string();
    let dump = out.with_extension("safetensors");
    let mut cmd = common::davggt_cmd();
    cmd.arg("reconstruct")
        .arg(&fx.images)
        .arg("--config")
        .arg(&fx.config)
        .arg("--weights")
        .arg(&fx.weights)
        .arg("--out")
        .arg(out)
        .arg("--dump")
        .arg(&dump)
        .args(["--align", "authors", "--rng", "numpy", "--chunk-size"])
        .arg(&chunk_size)
        .args(["--no-progress", "--json"]);
    cmd.args(["--device", if cpu { "cpu" } else { "gpu" }]);
    cmd.args(extra);
    let o = cmd.output().expect("running davggt");
    assert!(
        o.status.success(),
        "davggt failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary: Value = serde_json::from_slice(&o.stdout).expect("--json prints the summary");
    let written = common::json(&out.join("summary.json"));
    assert_eq!(written["chunks"], summary["chunks"]);
    assert_eq!(written["initial_chunks"], summary["initial_chunks"]);
    let bytes = std::fs::read(&dump).unwrap();
    // The cameras in f64, as the authors' merge holds them.
    let st = SafeTensors::deserialize(&bytes).unwrap();
    for name in ["extrinsic", "intrinsic"] {
        assert_eq!(st.tensor(name).unwrap().dtype(), Dtype::F64, "{name}");
    }
    (summary, tensors_f64(&bytes))
}

fn check(fx: &Fixture, backend: &str, summary: &Value, got: &Tensors) {
    // The fixture's settings are the authors' released defaults; the run above passed none of
    // them, so they are the CLI's defaults under `--align authors`.
    let s = &fx.expected["settings"];
    assert_eq!(s["rechunk_remaining_only"], true);
    assert_eq!(s["n_anchors"], 1);
    assert!(s["tau"].is_null(), "the fixture was made with τ = auto");

    let n = fx.expected["images"].as_array().unwrap().len();
    assert_eq!(summary["frames"], n as u64);
    let hw = &fx.expected["model_size_hw"];
    assert_eq!(
        [
            &summary["image_size"]["height"],
            &summary["image_size"]["width"]
        ],
        [&hw[0], &hw[1]],
        "{backend}: model input size"
    );
    assert_eq!(
        chunk_lists(&summary["initial_chunks"]),
        chunk_lists(&fx.expected["initial_chunks"]),
        "{backend}: chunks after the first swap search"
    );
    assert_eq!(
        chunk_lists(&summary["chunks"]),
        chunk_lists(&fx.expected["final_chunks"]),
        "{backend}: chunks after the pose-aware re-chunking"
    );
    // τ is a distance between camera centres, so it inherits the extrinsics' tolerance.
    let tol = &fx.tolerances["tensors"];
    let (tau, tau_e) = (
        summary["tau"].as_f64().expect("τ in the summary"),
        fx.expected["tau"].as_f64().unwrap(),
    );
    let (r, _) = worst_ratio(
        &[tau],
        &[tau_e],
        tol["extrinsic"]["atol"].as_f64().unwrap(),
        tol["extrinsic"]["rtol"].as_f64().unwrap(),
    );
    eprintln!("{backend}: tau {tau} vs {tau_e}: {r:.4} of tolerance");
    assert!(r <= 1.0, "{backend}: τ {tau} vs {tau_e}");

    let expected = tensors_f64(&fx.tensors);
    let mut names: Vec<&String> = expected.keys().collect();
    names.sort();
    for name in names {
        let (shape_e, e) = &expected[name];
        let (shape, a) = got
            .get(name)
            .unwrap_or_else(|| panic!("{backend}: the dump has no {name}"));
        assert_eq!(shape, shape_e, "{backend}: {name} shape");
        let t = &tol[name.as_str()];
        let (atol, rtol) = (t["atol"].as_f64().unwrap(), t["rtol"].as_f64().unwrap());
        let (r, at) = worst_ratio(a, e, atol, rtol);
        eprintln!(
            "{backend}: {name}: worst {r:.4} of tolerance (atol {atol:e}, rtol {rtol:e}) at {at}: {} vs {}",
            a[at], e[at]
        );
        assert!(
            r <= 1.0,
            "{backend}: {name}[{at}] is {} expected {} ({r:.2}× tolerance)",
            a[at],
            e[at]
        );
    }
}

#[test]
fn authors_pipeline_on_the_cpu() {
    let Some(fx) = fixture() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (summary, got) = run(&fx, &tmp.path().join("cpu"), true, &[]);
    margin_report("cpu", &fx, &got);
    check(&fx, "cpu", &summary, &got);
}

/// `--rechunk all` (the authors' Python default) re-searches chunk 0 too: still every frame
/// once, the anchor first in every chunk, balanced sizes, and a full set of outputs.
#[test]
fn authors_rechunk_all_keeps_every_frame_once() {
    let Some(fx) = fixture() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (summary, got) = run(&fx, &tmp.path().join("all"), true, &["--rechunk", "all"]);
    let n = fx.expected["images"].as_array().unwrap().len() as u64;
    let chunks = chunk_lists(&summary["chunks"]);
    assert_eq!(chunks.len(), fx.expected["K"].as_u64().unwrap() as usize);
    let mut seen: Vec<u64> = chunks.iter().flat_map(|c| c[1..].iter().copied()).collect();
    seen.extend(chunks[0].first().copied());
    seen.sort();
    assert_eq!(seen, (0..n).collect::<Vec<_>>(), "{chunks:?}");
    assert!(chunks.iter().all(|c| c[0] == 0), "anchor first: {chunks:?}");
    let sizes: Vec<usize> = chunks.iter().map(Vec::len).collect();
    assert!(
        sizes.iter().max().unwrap() - sizes.iter().min().unwrap() <= 1,
        "{sizes:?}"
    );
    for name in [
        "extrinsic",
        "intrinsic",
        "depth",
        "depth_conf",
        "similarity",
    ] {
        let (_, v) = &got[name];
        assert!(!v.is_empty() && v.iter().all(|x| x.is_finite()), "{name}");
    }
}

#[test]
fn authors_pipeline_on_the_gpu() {
    if common::gpu().is_none() {
        return;
    }
    let Some(fx) = fixture() else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let (summary, got) = run(&fx, &tmp.path().join("gpu"), false, &[]);
    margin_report("gpu", &fx, &got);
    check(&fx, "gpu", &summary, &got);
}

// ---- How close the swap decisions come to flipping ---------------------------------------------

use davggt::partition::{
    self as part, Dissimilarity, PartitionConfig, RngKind, Score, Similarity, refine,
};

/// The closest call of a swap search, replayed step by step with the authors' rules: at every
/// step of every chunk pair, how far the best gain is from the next-best candidate and from the
/// 1e-8 threshold. A perturbation of the score smaller than a quarter of this (each gain moves
/// by at most four score entries' worth… see `gain_bound`) cannot change any decision.
#[derive(Debug, Clone, Copy)]
struct Margin {
    /// min over swaps of best − runner-up, over the candidates that give another partition.
    argmax: f64,
    /// min over decisions of |best − 1e-8| (swap or stop).
    threshold: f64,
    /// Swaps whose best gain another candidate equals up to rounding because it gives the same
    /// frames together with the two chunks' labels exchanged (in chunks of two: a↔c and b↔d
    /// of {a, b}, {c, d}): the row-major first maximum picks, i.e. the last bits of the sums.
    label_ties: usize,
    /// The largest |best − tied| among those (0: exactly equal sums).
    label_tie_gap: f64,
}

fn replay_margins<S: Score>(chunks: &mut [Vec<u32>], u: &S, iters: usize) -> Margin {
    let mut m = Margin {
        argmax: f64::INFINITY,
        threshold: f64::INFINITY,
        label_ties: 0,
        label_tie_gap: 0.0,
    };
    // The unordered frame sets of the two chunks after trading positions a and b.
    let after = |fl: &[u32], gl: &[u32], a: usize, b: usize| {
        let (mut x, mut y) = (fl.to_vec(), gl.to_vec());
        x[a] = gl[b];
        y[b] = fl[a];
        x.sort_unstable();
        y.sort_unstable();
        let mut pair = [x, y];
        pair.sort();
        pair
    };
    let k = chunks.len();
    let sum = |c: &[u32], f: u32| c.iter().map(|&g| u.at(f as usize, g as usize)).sum::<f64>();
    for _ in 0..iters {
        let mut improved = false;
        for k1 in 0..k {
            for k2 in k1 + 1..k {
                loop {
                    let (fl, gl) = (chunks[k1].clone(), chunks[k2].clone());
                    let mut gains = Vec::new();
                    for (a, &f) in fl.iter().enumerate() {
                        for (b, &g) in gl.iter().enumerate() {
                            let d = (sum(&gl, f) - sum(&fl, f)) + (sum(&fl, g) - sum(&gl, g))
                                - 2.0 * u.at(f as usize, g as usize);
                            gains.push((d, a, b));
                        }
                    }
                    let (best, a, b) =
                        gains
                            .iter()
                            .copied()
                            .fold(
                                (f64::NEG_INFINITY, 0, 0),
                                |x, y| if y.0 > x.0 { y } else { x },
                            );
                    m.threshold = m.threshold.min((best - part::search::SWAP_EPS).abs());
                    if best <= part::search::SWAP_EPS {
                        break;
                    }
                    let chosen = after(&fl, &gl, a, b);
                    let mut tied = false;
                    for &(d, a2, b2) in &gains {
                        if (a2, b2) == (a, b) {
                            continue;
                        }
                        if after(&fl, &gl, a2, b2) == chosen {
                            tied = true;
                            m.label_tie_gap = m.label_tie_gap.max((best - d).abs());
                        } else {
                            m.argmax = m.argmax.min(best - d);
                        }
                    }
                    m.label_ties += usize::from(tied);
                    chunks[k1][a] = gl[b];
                    chunks[k2][b] = fl[a];
                    improved = true;
                }
            }
        }
        if !improved {
            break;
        }
    }
    m
}

/// Both phases from a similarity and the merged cameras (chunk 0's frames carry chunk 0's own
/// predictions): the chunk lists, τ, and the margins of each phase.
struct Replay {
    initial: Vec<Vec<usize>>,
    fin: Vec<Vec<usize>>,
    tau: f64,
    phase1: Margin,
    phase3: Margin,
}

fn replay(sim: &[f64], extrinsic: &[f64], n: usize, chunk_size: usize) -> Replay {
    let s = Similarity::from_matrix(sim.iter().map(|&v| v as f32).collect(), n).unwrap();
    let cfg = PartitionConfig {
        chunk_size,
        rng: RngKind::NumpyLegacy,
        ..PartitionConfig::default()
    };
    let (plan, _) = part::partition(&s, &cfg).unwrap();
    let centre = |f: usize| -> [f64; 3] {
        let e = &extrinsic[f * 12..(f + 1) * 12];
        std::array::from_fn(|i| -(0..3).map(|j| e[j * 4 + i] * e[j * 4 + 3]).sum::<f64>())
    };
    let positions: Vec<[f64; 3]> = plan.chunks[0].iter().map(|&f| centre(f)).collect();
    let (refined, report) = part::refine_with_positions(&s, &plan, &positions, &cfg).unwrap();
    let tau = report.refine.unwrap().tau;

    // The same two searches, replayed for their margins (and checked against the library's).
    let k = plan.chunks.len();
    let perm = part::split::permutation(n, cfg.seed, cfg.rng).unwrap();
    let mut c1 = part::split::strip_anchor(&part::split::round_robin(&perm, k), cfg.anchor);
    let phase1 = replay_margins(&mut c1, &Dissimilarity(&s), cfg.iters);
    assert_eq!(part::split::insert_anchor(&c1, cfg.anchor), plan.chunks);
    let pseudo = refine::pseudo_positions(&s, &plan.chunks[0], &positions, cfg.gamma).unwrap();
    let u = refine::combined_score(&s, &pseudo, tau, cfg.epsilon);
    let phase3 = replay_margins(&mut c1[1..], &u, cfg.iters);
    assert_eq!(part::split::insert_anchor(&c1, cfg.anchor), refined.chunks);
    Replay {
        initial: plan.chunks,
        fin: refined.chunks,
        tau,
        phase1,
        phase3,
    }
}

/// The fixture's own similarity and cameras through the partitioner: its chunk lists and τ come
/// back, and the margins say how much float error the decisions can take.
#[test]
fn the_fixtures_partition_from_its_own_similarity_and_cameras() {
    let Some(fx) = fixture() else {
        return;
    };
    let t = tensors_f64(&fx.tensors);
    let n = fx.expected["images"].as_array().unwrap().len();
    let c = fx.expected["chunk_size"].as_u64().unwrap() as usize;
    let r = replay(&t["similarity"].1, &t["extrinsic"].1, n, c);
    let as_u64 = |v: &[Vec<usize>]| -> Vec<Vec<u64>> {
        v.iter()
            .map(|c| c.iter().map(|&f| f as u64).collect())
            .collect()
    };
    assert_eq!(
        as_u64(&r.initial),
        chunk_lists(&fx.expected["initial_chunks"])
    );
    assert_eq!(as_u64(&r.fin), chunk_lists(&fx.expected["final_chunks"]));
    let tau_e = fx.expected["tau"].as_f64().unwrap();
    eprintln!(
        "fixture data: tau {} vs {tau_e} ({:.2e} rel); phase 1 {:?}; phase 3 {:?}",
        r.tau,
        (r.tau - tau_e).abs() / tau_e,
        r.phase1,
        r.phase3
    );
    // τ is a distance between camera centres: the extrinsics' tolerance.
    let tol = &fx.tolerances["tensors"]["extrinsic"];
    let (ratio, _) = worst_ratio(
        &[r.tau],
        &[tau_e],
        tol["atol"].as_f64().unwrap(),
        tol["rtol"].as_f64().unwrap(),
    );
    assert!(ratio <= 1.0, "τ {} vs {tau_e}", r.tau);
}

/// The largest entry-wise difference between two score matrices over the off-diagonal pairs.
fn max_score_diff<S: Score, T: Score>(a: &S, b: &T) -> f64 {
    let n = a.n();
    let mut m = 0f64;
    for i in 0..n {
        for j in 0..n {
            if i != j {
                m = m.max((a.at(i, j) - b.at(i, j)).abs());
            }
        }
    }
    m
}

/// Prints, for this backend's run, the margins of its swap decisions next to the most that its
/// differences from the fixture (similarity, and U′ through the cameras) can move a gain: a gain
/// is a signed sum of at most 4L + 2 score entries for chunks of L frames, a difference of two
/// gains of twice that.
fn margin_report(backend: &str, fx: &Fixture, got: &Tensors) {
    let t = tensors_f64(&fx.tensors);
    let n = fx.expected["images"].as_array().unwrap().len();
    let c = fx.expected["chunk_size"].as_u64().unwrap() as usize;
    let ours = replay(&got["similarity"].1, &got["extrinsic"].1, n, c);
    let theirs = replay(&t["similarity"].1, &t["extrinsic"].1, n, c);
    let sim =
        |v: &[f64]| Similarity::from_matrix(v.iter().map(|&x| x as f32).collect(), n).unwrap();
    let (so, st) = (sim(&got["similarity"].1), sim(&t["similarity"].1));
    let d1 = max_score_diff(&Dissimilarity(&so), &Dissimilarity(&st));
    let score3 = |s: &Similarity, r: &Replay, e: &[f64]| {
        let centre = |f: usize| -> [f64; 3] {
            let e = &e[f * 12..(f + 1) * 12];
            std::array::from_fn(|i| -(0..3).map(|j| e[j * 4 + i] * e[j * 4 + 3]).sum::<f64>())
        };
        let pos: Vec<[f64; 3]> = r.initial[0].iter().map(|&f| centre(f)).collect();
        let cfg = PartitionConfig::default();
        let p = refine::pseudo_positions(s, &r.initial[0], &pos, cfg.gamma).unwrap();
        refine::combined_score(s, &p, r.tau, cfg.epsilon)
    };
    let d3 = max_score_diff(
        &score3(&so, &ours, &got["extrinsic"].1),
        &score3(&st, &theirs, &t["extrinsic"].1),
    );
    let l = ours.fin.iter().map(|c| c.len() - 1).max().unwrap_or(0);
    let terms = (4 * l + 2) as f64;
    for (phase, m, d) in [("1", ours.phase1, d1), ("3", ours.phase3, d3)] {
        eprintln!(
            "{backend}: phase {phase} swap decisions: margin to the runner-up {:.3e}, to the 1e-8 threshold {:.3e}, \
             {} label tie(s) (gap {:.1e}); score differs from the fixture's by ≤ {d:.3e}, moving a gain by ≤ {:.3e} ({} margin)",
            m.argmax,
            m.threshold,
            m.label_ties,
            m.label_tie_gap,
            terms * d,
            if m.argmax > 2.0 * terms * d && m.threshold > terms * d {
                "inside the"
            } else {
                "BEYOND the"
            }
        );
    }
}
