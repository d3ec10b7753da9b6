//! The track head against the official `TrackHead` on the tiny model (`vggt-track` fixture):
//! every output and first-iteration tap on the CPU reference, the native CPU backend and the
//! GPU; the same with the query points permuted; other frame counts (shapes, frame 0).

use std::collections::HashMap;

use davggt::io::tensorfile::{self, HostTensor};
use davggt::model::{Config, Taps, TrackConfig, TrackHead, TrackOutputs, Vggt};
use davggt::ops::Backend;
use davggt::ops::cpu::Cpu;

use crate::common;

struct Fixture {
    cfg: Config,
    tcfg: TrackConfig,
    weights: std::path::PathBuf,
    head: std::path::PathBuf,
    inputs: HashMap<String, HostTensor>,
    expected: HashMap<String, HostTensor>,
    tol: serde_json::Value,
}

fn fixture() -> Option<Fixture> {
    let dir = common::fixtures("vggt-track")?;
    let (tcfg, base) = TrackConfig::from_json_file(&dir.join("config.json")).unwrap();
    let (cfg_path, weights) = base.expect("the fixture names its base model");
    let cfg = Config::from_json_file(&cfg_path).unwrap();
    tcfg.validate(cfg.aggregator.depth, cfg.patch_size())
        .unwrap();
    Some(Fixture {
        cfg,
        tcfg,
        weights,
        head: dir.join("track_head.safetensors"),
        inputs: tensorfile::read(&dir.join("inputs.safetensors")).unwrap().0,
        expected: tensorfile::read(&dir.join("expected.safetensors"))
            .unwrap()
            .0,
        tol: common::json(&dir.join("tolerances.json")),
    })
}

impl Fixture {
    fn tol(&self, name: &str) -> (f32, f32) {
        let t = &self.tol["tensors"][name];
        assert!(t.is_object(), "no tolerance for {name}");
        (
            t["atol"].as_f64().unwrap() as f32,
            t["rtol"].as_f64().unwrap() as f32,
        )
    }
    fn queries(&self) -> Vec<[f32; 2]> {
        self.inputs["query_points"]
            .data
            .chunks_exact(2)
            .map(|p| [p[0], p[1]])
            .collect()
    }
}

/// The aggregator on `images` (`[S, 3, H, W]`), then the head on `queries`.
fn run<B: Backend>(
    b: &B,
    fx: &Fixture,
    images: &HostTensor,
    queries: &[[f32; 2]],
    taps: &mut Taps<B::T>,
) -> TrackOutputs {
    let mut model = Vggt::load(b, &fx.cfg, &fx.weights).unwrap();
    model.opts.also_keep = fx.tcfg.intermediate_layer_idx.to_vec();
    let head = TrackHead::load(b, &fx.tcfg, &fx.head).unwrap();
    let x = b.upload(&images.data, &images.shape).unwrap();
    let pred = model.forward(b, &x).unwrap();
    head.forward(b, &pred, fx.cfg.aggregator.patch_start_idx(), queries, taps)
        .unwrap()
}

fn outputs(o: &TrackOutputs) -> Vec<(&'static str, Vec<f32>)> {
    vec![
        ("track", o.track.clone()),
        ("track_iters", o.track_iters.clone()),
        ("vis", o.vis.clone()),
        (
            "conf",
            o.conf.clone().expect("the fixture predicts confidence"),
        ),
    ]
}

fn check_all<B: Backend>(b: &B, fx: &Fixture, label: &str) {
    let mut taps = Taps::collect();
    let out = run(b, fx, &fx.inputs["images"], &fx.queries(), &mut taps);
    let mut worst = Vec::new();
    for (name, data) in outputs(&out) {
        let want = &fx.expected[name];
        let (atol, rtol) = fx.tol(name);
        worst.push((
            name.to_string(),
            common::assert_close(&format!("{label} {name}"), &data, &want.data, atol, rtol),
        ));
    }
    let got: HashMap<String, Vec<f32>> = taps
        .0
        .take()
        .unwrap()
        .into_iter()
        .map(|(k, t)| (k, b.download(&t).unwrap()))
        .collect();
    let mut tapped = 0;
    for (name, want) in &fx.expected {
        if !name.starts_with("track.") {
            continue;
        }
        let data = got
            .get(name)
            .unwrap_or_else(|| panic!("{label}: no tap for {name}"));
        let (atol, rtol) = fx.tol(name);
        worst.push((
            name.clone(),
            common::assert_close(&format!("{label} {name}"), data, &want.data, atol, rtol),
        ));
        tapped += 1;
    }
    assert_eq!(tapped, 5, "{label}: taps compared");
    // Frame 0 is the query, exactly.
    let q = fx.queries();
    for (i, p) in q.iter().enumerate() {
        assert_eq!(
            [out.track[i * 2], out.track[i * 2 + 1]],
            *p,
            "{label}: frame 0 point {i}"
        );
    }
    worst.sort_by(|a, b| b.1.partial_cmp(&a.1).unwrap());
    eprintln!("{label}: worst fractions of tolerance: {worst:?}");
}

#[test]
fn track_fixture_cpu_every_output_and_tap() {
    let Some(fx) = fixture() else { return };
    check_all(&Cpu, &fx, "cpu");
}

#[test]
fn track_fixture_host_every_output_and_tap() {
    let Some(fx) = fixture() else { return };
    check_all(&common::host(), &fx, "host");
}

#[test]
fn track_fixture_gpu_every_output_and_tap() {
    let Some(fx) = fixture() else { return };
    let Some(g) = common::gpu() else { return };
    check_all(&g, &fx, "gpu");
}

/// Tracks are per point: permuting the queries permutes every output the same way.
#[test]
fn permuted_queries_give_permuted_tracks() {
    let Some(fx) = fixture() else { return };
    let q = fx.queries();
    let n = q.len();
    // A fixed permutation that moves every point (a stride coprime with n).
    let perm: Vec<usize> = (0..n).map(|i| (i * 7 + 3) % n).collect();
    let pq: Vec<[f32; 2]> = perm.iter().map(|&i| q[i]).collect();
    let out = run(
        &common::host(),
        &fx,
        &fx.inputs["images"],
        &pq,
        &mut Taps::off(),
    );
    let s = out.frames;
    let per_point = |v: &[f32], k: usize, frames: usize| -> Vec<f32> {
        // Reorder the expected [.., S, N, k] as the permutation does.
        let blocks = v.len() / (frames * n * k);
        let mut o = Vec::with_capacity(v.len());
        for bl in 0..blocks {
            for si in 0..frames {
                for &pi in &perm {
                    let at = ((bl * frames + si) * n + pi) * k;
                    o.extend_from_slice(&v[at..at + k]);
                }
            }
        }
        o
    };
    for (name, data) in outputs(&out) {
        let k = if name.starts_with("track") { 2 } else { 1 };
        let want = per_point(&fx.expected[name].data, k, s);
        let (atol, rtol) = fx.tol(name);
        common::assert_close(&format!("permuted {name}"), &data, &want, atol, rtol);
    }
}

/// Two and five frames (the fixture's frames, one repeated): every output has its shape, frame
/// 0 is the query, everything is finite and the probabilities are in (0, 1).
#[test]
fn other_frame_counts_have_their_shapes_and_frame_0_is_the_query() {
    let Some(fx) = fixture() else { return };
    let imgs = &fx.inputs["images"];
    let per = imgs.data.len() / imgs.shape[0];
    let q = fx.queries();
    let n = q.len();
    for order in [vec![0usize, 1], vec![0, 2, 1, 2, 0]] {
        let s = order.len();
        let mut data = Vec::with_capacity(s * per);
        for &f in &order {
            data.extend_from_slice(&imgs.data[f * per..(f + 1) * per]);
        }
        let mut shape = imgs.shape.clone();
        shape[0] = s;
        let images = HostTensor { shape, data };
        let out = run(&common::host(), &fx, &images, &q, &mut Taps::off());
        assert_eq!((out.frames, out.points), (s, n));
        assert_eq!(out.track.len(), s * n * 2);
        assert_eq!(out.track_iters.len(), fx.tcfg.iters * s * n * 2);
        assert_eq!(out.vis.len(), s * n);
        let conf = out.conf.as_ref().unwrap();
        assert_eq!(conf.len(), s * n);
        for (i, p) in q.iter().enumerate() {
            assert_eq!(
                [out.track[i * 2], out.track[i * 2 + 1]],
                *p,
                "{s} frames: point {i}"
            );
        }
        assert!(out.track.iter().all(|v| v.is_finite()));
        assert!(out.vis.iter().chain(conf).all(|&v| v > 0.0 && v < 1.0));
    }
}

/// Bad query points are named: none, NaN, outside the image.
#[test]
fn bad_query_points_are_refused() {
    for (q, needle) in [
        (vec![], "no query points"),
        (vec![[f32::NAN, 3.0]], "not a finite number"),
        (
            vec![[1.0, 2.0], [-0.5, 3.0]],
            "query point 1 (-0.5, 3) lies outside the 112×84",
        ),
        (vec![[113.0, 3.0]], "outside"),
    ] {
        let e = TrackHead::<Cpu>::check_queries(&q, 84, 112).unwrap_err();
        assert!(e.to_string().contains(needle), "{e}");
    }
}
