//! The track head's kernels (shaders/tracking.wgsl) against their host references in
//! `davggt::ops::tracking`, through the `Backend` trait on both sides, on both adapter classes.
//!
//! Tolerances (numpy.allclose form, `|gpu − cpu| ≤ atol + rtol·|cpu|`), data in [−1, 1]:
//! - avg_pool2: bit-exact (the same four f32 sums in the same order, then a division by 4).
//! - sample_points: the kernel sums the same (up to four) products in the reference's order,
//!   both in f32; a compiler may fuse a product into its sum, which moves each of the ≤ 4
//!   roundings by at most half an ulp of an O(1) term: atol 4·2⁻²⁴, rtol 1e-6.
//! - corr_windows: the bilinear weights are the reference's bits (the kernel computes each
//!   coordinate as the reference does); the C-long dots are summed in f32 against the
//!   reference's f64, and the taps' weights sum to at most 1, so the error is one C-term f32
//!   dot's, over √C: atol 4e-7·C/√C (the spatial tests' 4e-7·K bound, about 20× the expected
//!   K·ε/3), rtol 1e-5.
//! - cross_attention: as the dense attention test (head_dim-long f32 dots, an online softmax
//!   whose weights sum to 1 over values in [−1, 1]): atol 2e-6, rtol 2e-5.

use davggt::gpu::{AdapterClass, Gpu, GpuOptions, Tensor};
use davggt::ops::cpu::{Cpu, CpuTensor};
use davggt::ops::{Backend, Padding};

use crate::common;

/// The adapter forced to each kernel class, profiling (so the tests see which entry point ran),
/// optionally with a small storage-binding limit.
fn both_classes(max_binding: Option<u64>) -> Vec<Gpu> {
    [AdapterClass::Cpu, AdapterClass::Gpu]
        .into_iter()
        .filter_map(|class| {
            common::gpu_with(GpuOptions {
                force_class: Some(class),
                max_binding_override: max_binding,
                profile: true,
                ..Default::default()
            })
        })
        .collect()
}

/// `data` uploaded one element into a larger buffer, so its binding starts at an element shift
/// that is not a multiple of 4 (the vec4 entry points must not take it).
fn misaligned(g: &Gpu, data: &[f32], shape: &[usize]) -> Tensor {
    let mut padded = vec![0.5f32];
    padded.extend_from_slice(data);
    let flat = g.upload(&padded, &[padded.len()]).unwrap();
    flat.narrow0(1, data.len()).unwrap().reshape(shape).unwrap()
}

/// Asserts `kernel` ran since the last call and returns its number of launches.
fn assert_launched(g: &Gpu, kernel: &str, label: &str) -> u64 {
    let p = g.profile().expect("profiling is on");
    g.reset_profile();
    let row = p.rows.iter().find(|r| r.kernel == kernel);
    let names: Vec<&String> = p.rows.iter().map(|r| &r.kernel).collect();
    row.unwrap_or_else(|| panic!("{label}: {kernel} not launched: {names:?}"))
        .launches
}

/// Points that probe every edge of an `h × w` map: inside at random, on integer pixels, exactly
/// on the last pixel and its edges, just outside each border, far outside, and a coordinate a
/// hair below 0 (whose window offsets round onto integers).
fn probe_points(h: usize, w: usize, seed: u64) -> Vec<f32> {
    let (wf, hf) = (w as f32, h as f32);
    let mut p = vec![
        0.0,
        0.0,
        wf - 1.0,
        hf - 1.0,
        wf - 1.0,
        0.0,
        0.0,
        hf - 1.0,
        wf - 1.5,
        hf - 0.5,
        -0.5,
        0.25,
        wf - 0.25,
        hf * 0.5,
        -1.0,
        -1.0,
        wf,
        hf,
        -1.0e6,
        3.0,
        2.0,
        1.0e6,
        -1.0e-8,
        -1.0e-8,
        (wf - 1.0) * (1.0 - 1.0e-7),
        3.0,
        2.0,
        3.0,
    ];
    for (i, r) in common::rand_vec(22, seed).into_iter().enumerate() {
        // Spread over the map and a margin of 3 pixels around it.
        let extent = if i % 2 == 0 { wf } else { hf };
        p.push((r * 0.5 + 0.5) * (extent + 6.0) - 3.0);
    }
    p
}

#[test]
fn sample_points_match_the_reference_on_odd_shapes() {
    for g in both_classes(None) {
        for &(b, h, w, c) in &[
            (2, 13, 9, 7),
            (1, 13, 9, 32),
            (2, 1, 9, 5),
            (1, 13, 1, 4),
            (1, 1, 1, 3),
        ] {
            let map = common::rand_vec(b * h * w * c, 11 + c as u64);
            let mut pts = Vec::new();
            for bi in 0..b {
                pts.extend(probe_points(h, w, 7 + bi as u64));
            }
            let p = pts.len() / (2 * b);
            for padding in [Padding::Border, Padding::Zeros] {
                let label = format!("{:?} sample_points {b}×{h}×{w}×{c} {padding:?}", g.class);
                let want = Cpu
                    .sample_points(
                        &Cpu.upload(&map, &[b, h, w, c]).unwrap(),
                        &Cpu.upload(&pts, &[b, p, 2]).unwrap(),
                        padding,
                    )
                    .unwrap();
                let got = g
                    .sample_points(
                        &g.upload(&map, &[b, h, w, c]).unwrap(),
                        &g.upload(&pts, &[b, p, 2]).unwrap(),
                        padding,
                    )
                    .unwrap();
                assert_eq!(g.shape(&got), vec![b, p, c], "{label}");
                let got = g.download(&got).unwrap();
                let want = Cpu.download(&want).unwrap();
                assert!(got.iter().all(|v| v.is_finite()), "{label}: not finite");
                common::assert_close(&label, &got, &want, 4.0 / (1u32 << 24) as f32, 1e-6);
                assert_launched(&g, "tracking.sample_points", &label);
            }
        }
    }
}

/// More workgroups than one dispatch dimension holds (65,535 × 64 outputs), and batches split
/// over several bindings.
#[test]
fn sample_points_spread_and_split_large_launches() {
    let Some(g) = common::gpu_with(GpuOptions {
        profile: true,
        ..Default::default()
    }) else {
        return;
    };
    let (h, w, c) = (3, 2, 128);
    let p = 65_535 * 64 / c + 5;
    let map = common::rand_vec(h * w * c, 3);
    let pts: Vec<f32> = common::rand_vec(p * 2, 4)
        .into_iter()
        .map(|v| v * 2.0 + 1.0)
        .collect();
    let want = Cpu
        .sample_points(
            &Cpu.upload(&map, &[1, h, w, c]).unwrap(),
            &Cpu.upload(&pts, &[1, p, 2]).unwrap(),
            Padding::Zeros,
        )
        .unwrap();
    let got = g
        .sample_points(
            &g.upload(&map, &[1, h, w, c]).unwrap(),
            &g.upload(&pts, &[1, p, 2]).unwrap(),
            Padding::Zeros,
        )
        .unwrap();
    common::assert_close(
        "sample_points, spread over y",
        &g.download(&got).unwrap(),
        &Cpu.download(&want).unwrap(),
        4.0 / (1u32 << 24) as f32,
        1e-6,
    );
    let rows = g.profile().unwrap().rows;
    let row = rows
        .iter()
        .find(|r| r.kernel == "tracking.sample_points")
        .unwrap();
    assert!(row.workgroups > 65_535, "{rows:?}");
}

/// Checks one shape at three pyramid scales; returns the launches each call took.
fn corr_case(g: &Gpu, s: usize, h: usize, w: usize, c: usize, radius: usize, align: bool) -> u64 {
    let n = probe_points(h, w, 0).len() / 2;
    let map = common::rand_vec(s * h * w * c, 21 + c as u64);
    let feats = common::rand_vec(n * s * c, 22);
    // Track n of frame s: probe point n of a per-frame probe set, so every frame sees edges.
    let mut coords = Vec::with_capacity(n * s * 2);
    let per_frame: Vec<Vec<f32>> = (0..s)
        .map(|si| probe_points(h, w, 30 + si as u64))
        .collect();
    for ni in 0..n {
        for pf in &per_frame {
            coords.extend_from_slice(&pf[ni * 2..ni * 2 + 2]);
        }
    }
    let side = 2 * radius + 1;
    let mut launches = 0;
    for scale in [1.0f32, 0.5, 0.25] {
        let label = format!(
            "{:?} corr_windows S{s} {h}×{w}×{c} r{radius} scale {scale}{}",
            g.class,
            if align { "" } else { " misaligned" }
        );
        // Coordinates are in level-0 pixels: scale them up so the level sees the probes.
        let level0: Vec<f32> = coords.iter().map(|v| v / scale).collect();
        let want = Cpu
            .corr_windows(
                &Cpu.upload(&map, &[s, h, w, c]).unwrap(),
                &Cpu.upload(&feats, &[n, s, c]).unwrap(),
                &Cpu.upload(&level0, &[n, s, 2]).unwrap(),
                radius,
                scale,
            )
            .unwrap();
        let (gm, gf) = if align {
            (
                g.upload(&map, &[s, h, w, c]).unwrap(),
                g.upload(&feats, &[n, s, c]).unwrap(),
            )
        } else {
            (
                misaligned(g, &map, &[s, h, w, c]),
                misaligned(g, &feats, &[n, s, c]),
            )
        };
        let got = g
            .corr_windows(
                &gm,
                &gf,
                &g.upload(&level0, &[n, s, 2]).unwrap(),
                radius,
                scale,
            )
            .unwrap();
        assert_eq!(g.shape(&got), vec![n, s, side * side], "{label}");
        let got = g.download(&got).unwrap();
        let atol = 4e-7 * (c as f32).sqrt();
        common::assert_close(&label, &got, &Cpu.download(&want).unwrap(), atol, 1e-5);
        let kernel = if align && c.is_multiple_of(4) {
            "tracking.corr_windows4"
        } else {
            "tracking.corr_windows"
        };
        launches = assert_launched(g, kernel, &label);
    }
    launches
}

#[test]
fn corr_windows_match_the_reference_on_odd_shapes() {
    for g in both_classes(None) {
        for &(s, h, w, c, r) in &[
            (3, 13, 9, 7, 3),
            (2, 13, 9, 32, 3),
            (1, 13, 9, 32, 0),
            (2, 9, 13, 12, 2),
            (1, 1, 9, 8, 1),
            (2, 13, 1, 5, 2),
        ] {
            corr_case(&g, s, h, w, c, r, true);
        }
        corr_case(&g, 2, 13, 9, 32, 3, false);
    }
}

/// A binding too small for two frames' maps: one launch per frame, each at its own offset.
#[test]
fn corr_windows_split_frames_over_bindings() {
    for g in both_classes(Some(1 << 14)) {
        assert_eq!(corr_case(&g, 3, 13, 9, 32, 3, true), 3);
        assert_eq!(corr_case(&g, 3, 19, 29, 7, 1, true), 3);
    }
}

#[test]
fn avg_pool2_is_the_reference_bit_for_bit() {
    for g in both_classes(None) {
        for &(b, h, w, c) in &[(2, 13, 9, 7), (3, 4, 6, 32), (1, 2, 3, 1), (2, 3, 2, 5)] {
            let x = common::rand_vec(b * h * w * c, 40 + c as u64);
            let want = Cpu
                .avg_pool2(&Cpu.upload(&x, &[b, h, w, c]).unwrap())
                .unwrap();
            let got = g.avg_pool2(&g.upload(&x, &[b, h, w, c]).unwrap()).unwrap();
            let label = format!("{:?} avg_pool2 {b}×{h}×{w}×{c}", g.class);
            assert_eq!(g.shape(&got), Cpu.shape(&want), "{label}");
            assert_eq!(
                g.download(&got).unwrap(),
                Cpu.download(&want).unwrap(),
                "{label}"
            );
            let kernel = if c.is_multiple_of(4) {
                "tracking.avg_pool2_4"
            } else {
                "tracking.avg_pool2"
            };
            assert_launched(&g, kernel, &label);
        }
    }
    // Batches split over bindings.
    for g in both_classes(Some(1 << 14)) {
        let (b, h, w, c) = (5, 13, 9, 16);
        let x = common::rand_vec(b * h * w * c, 47);
        let want = Cpu
            .avg_pool2(&Cpu.upload(&x, &[b, h, w, c]).unwrap())
            .unwrap();
        let got = g.avg_pool2(&misaligned(&g, &x, &[b, h, w, c])).unwrap();
        assert_eq!(g.download(&got).unwrap(), Cpu.download(&want).unwrap());
        assert!(assert_launched(&g, "tracking.avg_pool2", "misaligned avg_pool2") > 1);
        let got = g.avg_pool2(&g.upload(&x, &[b, h, w, c]).unwrap()).unwrap();
        assert_eq!(g.download(&got).unwrap(), Cpu.download(&want).unwrap());
        assert!(assert_launched(&g, "tracking.avg_pool2_4", "split avg_pool2") > 1);
    }
}

#[derive(Debug, Clone, Copy)]
struct AttnCase {
    b: usize,
    lq: usize,
    lk: usize,
    heads: usize,
    d: usize,
}

/// Checks one case; returns the launches it took.
fn attn_case(g: &Gpu, a: AttnCase, align: bool) -> u64 {
    let c = a.heads * a.d;
    let q = common::rand_vec(a.b * a.lq * c, 51 + a.d as u64);
    let kv = common::rand_vec(a.b * a.lk * 2 * c, 52 + a.lk as u64);
    let (qs, ks) = ([a.b, a.lq, c], [a.b, a.lk, 2 * c]);
    let want = Cpu
        .cross_attention(
            &Cpu.upload(&q, &qs).unwrap(),
            &Cpu.upload(&kv, &ks).unwrap(),
            a.heads,
        )
        .unwrap();
    let (gq, gkv) = if align {
        (g.upload(&q, &qs).unwrap(), g.upload(&kv, &ks).unwrap())
    } else {
        (misaligned(g, &q, &qs), misaligned(g, &kv, &ks))
    };
    let got = g.cross_attention(&gq, &gkv, a.heads).unwrap();
    let label = format!(
        "{:?} cross_attention {a:?}{}",
        g.class,
        if align { "" } else { " misaligned" }
    );
    assert_eq!(g.shape(&got), qs.to_vec(), "{label}");
    common::assert_close(
        &label,
        &g.download(&got).unwrap(),
        &Cpu.download(&want).unwrap(),
        2e-6,
        2e-5,
    );
    let kernel = if align && a.d.is_multiple_of(4) {
        "tracking.cross_attention4"
    } else {
        "tracking.cross_attention"
    };
    assert_launched(g, kernel, &label)
}

#[test]
fn cross_attention_matches_the_reference_on_odd_shapes() {
    let cases = [
        AttnCase {
            b: 2,
            lq: 5,
            lk: 7,
            heads: 3,
            d: 8,
        },
        AttnCase {
            b: 1,
            lq: 9,
            lk: 1,
            heads: 2,
            d: 12,
        },
        AttnCase {
            b: 3,
            lq: 1,
            lk: 13,
            heads: 8,
            d: 8,
        },
        AttnCase {
            b: 2,
            lq: 70,
            lk: 33,
            heads: 2,
            d: 5,
        },
        AttnCase {
            b: 1,
            lq: 67,
            lk: 130,
            heads: 8,
            d: 48,
        },
        AttnCase {
            b: 1,
            lq: 3,
            lk: 6,
            heads: 1,
            d: 128,
        },
        AttnCase {
            b: 2,
            lq: 8,
            lk: 4,
            heads: 3,
            d: 4,
        },
    ];
    for g in both_classes(None) {
        for a in cases {
            attn_case(&g, a, true);
        }
        attn_case(&g, cases[0], false);
        attn_case(&g, cases[1], false);
        attn_case(&g, cases[6], false);
    }
}

/// Batches split over bindings.
#[test]
fn cross_attention_splits_batches_over_bindings() {
    for g in both_classes(Some(1 << 14)) {
        let a = AttnCase {
            b: 5,
            lq: 21,
            lk: 37,
            heads: 4,
            d: 8,
        };
        assert!(attn_case(&g, a, true) > 1);
    }
}

/// The GPU refuses what the reference refuses, with the reference's words.
#[test]
fn bad_shapes_are_refused_as_the_reference_refuses_them() {
    let Some(g) = common::gpu() else { return };
    let z = |shape: &[usize]| vec![0.25f32; shape.iter().product()];
    let same =
        |what: &str, cpu: davggt::ops::Result<CpuTensor>, gpu: davggt::ops::Result<Tensor>| {
            let (ce, ge) = (cpu.expect_err("cpu refuses"), gpu.expect_err("gpu refuses"));
            assert_eq!(ce.to_string(), ge.to_string(), "{what}");
        };
    let (m, pts) = ([2, 5, 4, 3], [3, 6, 2]);
    same(
        "sample_points",
        Cpu.sample_points(
            &Cpu.upload(&z(&m), &m).unwrap(),
            &Cpu.upload(&z(&pts), &pts).unwrap(),
            Padding::Zeros,
        ),
        g.sample_points(
            &g.upload(&z(&m), &m).unwrap(),
            &g.upload(&z(&pts), &pts).unwrap(),
            Padding::Zeros,
        ),
    );
    let (f, co) = ([4, 2, 5], [4, 2, 2]);
    same(
        "corr_windows",
        Cpu.corr_windows(
            &Cpu.upload(&z(&m), &m).unwrap(),
            &Cpu.upload(&z(&f), &f).unwrap(),
            &Cpu.upload(&z(&co), &co).unwrap(),
            1,
            1.0,
        ),
        g.corr_windows(
            &g.upload(&z(&m), &m).unwrap(),
            &g.upload(&z(&f), &f).unwrap(),
            &g.upload(&z(&co), &co).unwrap(),
            1,
            1.0,
        ),
    );
    let thin = [1, 1, 7, 3];
    same(
        "avg_pool2",
        Cpu.avg_pool2(&Cpu.upload(&z(&thin), &thin).unwrap()),
        g.avg_pool2(&g.upload(&z(&thin), &thin).unwrap()),
    );
    let (q, kv) = ([2, 3, 8], [2, 4, 8]);
    same(
        "cross_attention",
        Cpu.cross_attention(
            &Cpu.upload(&z(&q), &q).unwrap(),
            &Cpu.upload(&z(&kv), &kv).unwrap(),
            2,
        ),
        g.cross_attention(
            &g.upload(&z(&q), &q).unwrap(),
            &g.upload(&z(&kv), &kv).unwrap(),
            2,
        ),
    );
}
