//! Dense kernels (elementwise, LayerNorm, linear, attention) against the CPU twin
//! (`davggt::ops::cpu::Cpu`), through the `Backend` trait on both sides.
//!
//! Tolerances are numpy.allclose-style (`|gpu − cpu| ≤ atol + rtol·|cpu|`), per kernel:
//! * elementwise: the GPU evaluates exp/log in f32 (WGSL allows a few ulp), erf by a 1.2e-7
//!   rational fit; the CPU reference is f64-exact then rounded. A few f32 ulp: rtol 4e-6 and an
//!   atol of 3e-7 for results near 0.
//! * LayerNorm: f32 two-pass statistics over up to 2051 values vs the f64 reference, so the
//!   normalised value is off by a few ulp of O(1) outputs (measured ≈ 2e-7): atol 2e-6,
//!   rtol 2e-6.
//! * linear: both sides accumulate K products in f32 in different orders; the rounding error
//!   grows like √K·ulp·|terms| (values in [-1, 1]): atol 2e-6·√K, rtol 1e-5.
//! * attention: scores are head_dim-long f32 dot products (as linear); softmax weights sum to 1
//!   and the output averages values in [-1, 1]; exp2 with the scale folded into q differs from
//!   the reference's exp by a few ulp of the score. Measured worst ≈ 3e-7 absolute: atol 2e-6,
//!   rtol 2e-5 (≈ 16 and 160 ulp of an O(1) value).

use davggt::gpu::kernels::attention::{Route, attention_via};
use davggt::gpu::{AdapterClass, DType, Gpu, GpuOptions, Tensor};
use davggt::ops::cpu::{Cpu, CpuTensor};
use davggt::ops::{Backend, Binary, Epilogue, QkNorm, Rope, Unary};

use crate::common;

fn gpu_class(class: AdapterClass) -> Option<Gpu> {
    common::gpu_with(GpuOptions {
        force_class: Some(class),
        ..Default::default()
    })
}

fn up(g: &Gpu, data: &[f32], shape: &[usize]) -> (Tensor, CpuTensor) {
    (
        g.upload(data, shape).unwrap(),
        Cpu.upload(data, shape).unwrap(),
    )
}

fn linear_tol(k: usize) -> (f32, f32) {
    (2e-6 * (k as f32).sqrt().max(1.0), 1e-5)
}

#[test]
fn unary_ops_match_cpu() {
    let Some(g) = common::gpu() else { return };
    let mut data: Vec<f32> = common::rand_vec(7 * 53, 11)
        .iter()
        .map(|v| v * 8.0)
        .collect();
    data[..8].copy_from_slice(&[0.0, -0.0, 1e-8, -1e-8, 0.4999, 0.5, -0.5001, 7.9]);
    let (x, xc) = up(&g, &data, &[7, 53]);
    for op in [
        Unary::Gelu,
        Unary::Relu,
        Unary::Silu,
        Unary::Exp,
        Unary::Expp1,
        Unary::InvLog,
    ] {
        let got = g.download(&g.unary(&x, op).unwrap()).unwrap();
        let want = Cpu.unary(&xc, op).unwrap();
        assert_eq!(g.shape(&g.unary(&x, op).unwrap()), vec![7, 53]);
        common::assert_close(&format!("{op:?}"), &got, &want.data, 3e-7, 4e-6);
    }
}

#[test]
fn binary_broadcast_affine_match_cpu() {
    let Some(g) = common::gpu() else { return };
    let (a, ac) = up(&g, &common::rand_vec(5 * 97, 1), &[5, 97]);
    let (b, bc) = up(&g, &common::rand_vec(5 * 97, 2), &[5, 97]);
    for op in [Binary::Add, Binary::Sub, Binary::Mul] {
        let got = g.download(&g.binary(&a, &b, op).unwrap()).unwrap();
        let want = Cpu.binary(&ac, &bc, op).unwrap();
        // One correctly rounded f32 operation on each side: identical bits.
        assert_eq!(got, *want.data, "{op:?}");
    }
    let (e, ec) = up(&g, &common::rand_vec(97, 3), &[1, 97]);
    let got = g.download(&g.add_broadcast(&a, &e).unwrap()).unwrap();
    assert_eq!(got, *Cpu.add_broadcast(&ac, &ec).unwrap().data);
    let got = g.download(&g.affine(&a, -1.75, 0.3).unwrap()).unwrap();
    // fma on the GPU vs a·x + b rounded twice on the CPU: within one ulp.
    common::assert_close(
        "affine",
        &got,
        &Cpu.affine(&ac, -1.75, 0.3).unwrap().data,
        1e-7,
        2e-7,
    );
    // Bad shapes are errors, not panics.
    let (c, _) = up(&g, &common::rand_vec(6, 4), &[2, 3]);
    assert!(g.binary(&a, &c, Binary::Add).is_err());
    let (e7, _) = up(&g, &common::rand_vec(7, 4), &[7]);
    assert!(g.add_broadcast(&a, &e7).is_err());
}

/// Tensors larger than one storage binding (forced small) and views at unaligned offsets.
#[test]
fn elementwise_and_norm_split_over_bindings() {
    let Some(g) = common::gpu_with(GpuOptions {
        max_binding_override: Some(4096),
        ..Default::default()
    }) else {
        return;
    };
    let n = 5003;
    let (a, ac) = up(&g, &common::rand_vec(n, 5), &[n]);
    let (b, bc) = up(&g, &common::rand_vec(n, 6), &[n]);
    assert!(
        a.bind(&g).is_err(),
        "the test tensor must exceed one binding"
    );
    let got = g.download(&g.binary(&a, &b, Binary::Mul).unwrap()).unwrap();
    assert_eq!(got, *Cpu.binary(&ac, &bc, Binary::Mul).unwrap().data);
    let got = g.download(&g.unary(&a, Unary::Gelu).unwrap()).unwrap();
    common::assert_close(
        "gelu split",
        &got,
        &Cpu.unary(&ac, Unary::Gelu).unwrap().data,
        3e-7,
        4e-6,
    );
    let (e, ec) = up(&g, &common::rand_vec(7, 7), &[7]);
    let (x, xc) = up(&g, &common::rand_vec(7 * 1001, 8), &[1001, 7]);
    let got = g.download(&g.add_broadcast(&x, &e).unwrap()).unwrap();
    assert_eq!(got, *Cpu.add_broadcast(&xc, &ec).unwrap().data);
    // A view starting mid-buffer (elem_shift ≠ 0).
    let v = x.narrow0(3, 997).unwrap();
    let vc = Cpu.upload(&xc.data[3 * 7..1000 * 7], &[997, 7]).unwrap();
    let got = g.download(&g.affine(&v, 2.0, 0.0).unwrap()).unwrap();
    assert_eq!(got, *Cpu.affine(&vc, 2.0, 0.0).unwrap().data);
    let (w, wc) = up(&g, &common::rand_vec(7, 9), &[7]);
    let got = g
        .download(&g.layer_norm(&v, Some(&w), None, 1e-6).unwrap())
        .unwrap();
    let want = Cpu.layer_norm(&vc, Some(&wc), None, 1e-6).unwrap();
    common::assert_close("layer_norm split", &got, &want.data, 2e-6, 2e-6);
}

#[test]
fn layer_norm_matches_cpu() {
    let Some(g) = common::gpu() else { return };
    for (rows, width) in [(1, 1), (7, 5), (53, 67), (3, 1024), (2, 2051)] {
        // An offset keeps the mean away from 0, as after a residual stream.
        let data: Vec<f32> = common::rand_vec(rows * width, width as u64)
            .iter()
            .map(|v| 3.0 * v + 0.7)
            .collect();
        let (x, xc) = up(&g, &data, &[rows, width]);
        let (w, wc) = up(&g, &common::rand_vec(width, 1), &[width]);
        let (b, bc) = up(&g, &common::rand_vec(width, 2), &[width]);
        for (eps, affine) in [(1e-6, true), (1e-5, false)] {
            let (gw, gb, cw, cb) = if affine {
                (Some(&w), Some(&b), Some(&wc), Some(&bc))
            } else {
                (None, None, None, None)
            };
            let got = g.download(&g.layer_norm(&x, gw, gb, eps).unwrap()).unwrap();
            let want = Cpu.layer_norm(&xc, cw, cb, eps).unwrap();
            common::assert_close(
                &format!("layer_norm {rows}x{width} affine={affine}"),
                &got,
                &want.data,
                2e-6,
                2e-6,
            );
        }
    }
    let (x, _) = up(&g, &common::rand_vec(10, 1), &[2, 5]);
    let (w, _) = up(&g, &common::rand_vec(4, 1), &[4]);
    assert!(g.layer_norm(&x, Some(&w), None, 1e-6).is_err());
}

/// All epilogue variants of one (M, K, N) on one GPU, against the CPU.
fn check_linear(g: &Gpu, m: usize, k: usize, n: usize, seed: u64, f16: bool) {
    let xd = common::rand_vec(m * k, seed);
    let wd = common::rand_vec(n * k, seed + 1);
    let bd = common::rand_vec(n, seed + 2);
    let rd = common::rand_vec(m * n, seed + 3);
    let gd = common::rand_vec(n, seed + 4);
    // x with two leading axes when it splits evenly.
    let xs: Vec<usize> = if m.is_multiple_of(2) {
        vec![2, m / 2, k]
    } else {
        vec![m, k]
    };
    let mut os = xs.clone();
    *os.last_mut().unwrap() = n;
    let (x, xc) = up(g, &xd, &xs);
    let w = if f16 {
        g.set_weights_f16(true);
        let w = g.upload_weight(&wd, &[n, k]).unwrap();
        g.set_weights_f16(false);
        assert_eq!(w.dtype(), DType::F16);
        w
    } else {
        g.upload_weight(&wd, &[n, k]).unwrap()
    };
    // The reference sees exactly the weights the GPU holds.
    let wq: Vec<f32> = if f16 {
        wd.iter()
            .map(|&v| half::f16::from_f32(v).to_f32())
            .collect()
    } else {
        wd.clone()
    };
    let wc = Cpu.upload(&wq, &[n, k]).unwrap();
    let (b, bc) = up(g, &bd, &[n]);
    let (r, rc) = up(g, &rd, &os);
    let (gm, gmc) = up(g, &gd, &[n]);
    let (atol, rtol) = linear_tol(k);
    let cases: [(&str, bool, u8); 5] = [
        ("none", true, 0),
        ("no-bias", false, 0),
        ("gelu", true, 1),
        ("residual+gamma", true, 2),
        ("residual", false, 3),
    ];
    for (name, with_bias, e) in cases {
        let (eg, ec) = match e {
            0 => (Epilogue::None, Epilogue::None),
            1 => (Epilogue::Gelu, Epilogue::Gelu),
            2 => (
                Epilogue::Residual {
                    residual: &r,
                    gamma: Some(&gm),
                },
                Epilogue::Residual {
                    residual: &rc,
                    gamma: Some(&gmc),
                },
            ),
            _ => (
                Epilogue::Residual {
                    residual: &r,
                    gamma: None,
                },
                Epilogue::Residual {
                    residual: &rc,
                    gamma: None,
                },
            ),
        };
        let y = g.linear(&x, &w, with_bias.then_some(&b), eg).unwrap();
        assert_eq!(g.shape(&y), os);
        let got = g.download(&y).unwrap();
        let want = Cpu.linear(&xc, &wc, with_bias.then_some(&bc), ec).unwrap();
        common::assert_close(
            &format!("linear {:?} m{m} k{k} n{n} {name} f16={f16}", g.class),
            &got,
            &want.data,
            atol,
            rtol,
        );
    }
}

/// A device of `class`, opened without subgroup operations when `no_subgroups`.
fn gpu_variant(class: AdapterClass, no_subgroups: bool) -> Option<Gpu> {
    common::gpu_with(GpuOptions {
        force_class: Some(class),
        no_subgroups,
        ..Default::default()
    })
}

fn linear_odd_shapes(class: AdapterClass, no_subgroups: bool) {
    let Some(g) = gpu_variant(class, no_subgroups) else {
        return;
    };
    linear_odd_shapes_on(&g, class);
}

fn linear_odd_shapes_on(g: &Gpu, class: AdapterClass) {
    assert_eq!(g.class, class);
    let mut seed = 100;
    // m = 1..11 take the few-rows kernels on CPU adapters (1, 2, 4 and 8 rows per workgroup,
    // with ragged last blocks; 11 takes linear_rls where subgroups run), 53 and 129 the
    // rows-per-lane ones: k = 68 and 384 read x and W as vec4s (linear_rls with subgroups,
    // linear_rlw without), 1, 3 and 67 as scalars.
    for m in [1, 3, 7, 11, 53, 129] {
        for k in [1, 3, 67, 68, 384] {
            for n in [1, 5, 97] {
                seed += 10;
                check_linear(g, m, k, n, seed, false);
            }
        }
    }
}

#[test]
fn linear_rows_per_lane_variant_odd_shapes() {
    linear_odd_shapes(AdapterClass::Cpu, false);
}

/// The rows-per-lane kernels written for adapters without subgroup operations.
#[test]
fn linear_rows_per_lane_variant_without_subgroups_odd_shapes() {
    linear_odd_shapes(AdapterClass::Cpu, true);
}

/// The GPU class: k = 68 and 384 take the register-tiled linear_gt, the others linear_tiled.
#[test]
fn linear_tiled_variant_odd_shapes() {
    linear_odd_shapes(AdapterClass::Gpu, false);
}

/// The GPU class with every Linear on the simple 64×64-tile kernel.
#[test]
fn linear_simple_tiled_variant_odd_shapes() {
    let Some(g) = common::gpu_with(GpuOptions {
        force_class: Some(AdapterClass::Gpu),
        simple_gpu_linear: true,
        ..Default::default()
    }) else {
        return;
    };
    linear_odd_shapes_on(&g, AdapterClass::Gpu);
}

/// For each `(k, n, f16 weights, kernel)`: an m-row Linear matches the reference and ran on
/// `kernel` (the device must profile).
fn check_linear_launches(g: &Gpu, m: usize, cases: &[(usize, usize, bool, &str)]) {
    for &(k, n, f16, kernel) in cases {
        if f16 && !g.has_f16() {
            continue;
        }
        let _ = g.profile();
        g.reset_profile();
        check_linear(g, m, k, n, 90 + k as u64, f16);
        let p = g.profile().unwrap();
        assert!(
            p.rows.iter().any(|r| r.kernel == kernel),
            "m = {m}, k = {k}, f16 = {f16}: {kernel} not launched: {:?}",
            p.rows.iter().map(|r| &r.kernel).collect::<Vec<_>>()
        );
    }
}

/// On the GPU class the register-tiled kernels run where x and W are aligned, linear_tiled
/// elsewhere and everywhere under `simple_gpu_linear`.
#[test]
fn linear_gpu_variants_are_each_launched() {
    for simple in [false, true] {
        let Some(g) = common::gpu_with(GpuOptions {
            force_class: Some(AdapterClass::Gpu),
            profile: true,
            simple_gpu_linear: simple,
            ..Default::default()
        }) else {
            return;
        };
        let gt = |name: &'static str| if simple { "matmul.linear_tiled" } else { name };
        let cases: &[(usize, usize, bool, &str)] = &[
            (67, 5, false, "matmul.linear_tiled"),
            (68, 131, false, gt("matmul.linear_gt")),
            (68, 5, true, gt("matmul.linear_gt16")),
        ];
        check_linear_launches(&g, 131, cases);
    }
}

#[test]
fn linear_f16_weights() {
    for (class, no_subgroups) in [
        (AdapterClass::Cpu, false),
        (AdapterClass::Cpu, true),
        (AdapterClass::Gpu, false),
    ] {
        let Some(g) = gpu_variant(class, no_subgroups) else {
            return;
        };
        if !g.has_f16() {
            eprintln!("SKIPPED: adapter has no SHADER_F16");
            return;
        }
        for (m, k, n, seed) in [
            (1, 3, 5, 1),
            (53, 67, 97, 2),
            (7, 384, 1, 3),
            (11, 67, 97, 5),
            (129, 1, 5, 4),
            // W as four f16 per load (linear_rlw16), with ragged rows and columns.
            (53, 68, 97, 6),
            (129, 384, 33, 7),
        ] {
            check_linear(&g, m, k, n, seed, true);
        }
    }
}

/// Each rows-per-lane variant on a CPU adapter is picked where its layout allows, so the odd-shape
/// tests above reach all of them.
#[test]
fn linear_rows_per_lane_variants_are_each_launched() {
    for no_subgroups in [false, true] {
        let Some((g, sub)) = common::cpu_class_profiled(no_subgroups) else {
            return;
        };
        assert!(!(no_subgroups && sub));
        if !no_subgroups && !sub {
            eprintln!("SKIPPED: linear_rls (adapter subgroups are not 8 lanes)");
            continue;
        }
        let (f32_w, f16_w) = if sub {
            ("matmul.linear_rls", "matmul.linear_rls16")
        } else {
            ("matmul.linear_rlw", "matmul.linear_rlw16")
        };
        let cases: &[(usize, usize, bool, &str)] = &[
            (67, 5, false, "matmul.linear_rl"),
            (68, 5, false, f32_w),
            (68, 5, true, f16_w),
        ];
        check_linear_launches(&g, 53, cases);
        // Unfused attention: S = Q·Kᵀ reads K along k (the vec4-W variant), P·V reads V in
        // place along columns (linear_rl4c); attention_matches_cpu_odd_shapes checks the values.
        let _ = g.profile();
        g.reset_profile();
        let (l, heads, d) = (37, 2, 8);
        let qkv = g
            .upload(
                &common::rand_vec(l * 3 * heads * d, 93),
                &[1, l, 3 * heads * d],
            )
            .unwrap();
        attention_via(&g, &qkv, heads, None, None, Route::Unfused).unwrap();
        let p = g.profile().unwrap();
        let softmax = if sub {
            "attention.softmax_rows_sg"
        } else {
            "attention.softmax_rows"
        };
        for kernel in [f32_w, "matmul.linear_rl4c", softmax] {
            assert!(
                p.rows.iter().any(|r| r.kernel == kernel),
                "attention: {kernel} not launched: {:?}",
                p.rows.iter().map(|r| &r.kernel).collect::<Vec<_>>()
            );
        }
        // x at an offset that is not a multiple of 4 keeps the scalar-x variant.
        g.reset_profile();
        let (m, k, n) = (60, 68, 7);
        let flat = g
            .upload(&common::rand_vec(1 + m * k, 91), &[1 + m * k])
            .unwrap();
        let view = flat.narrow0(1, m * k).unwrap().reshape(&[m, k]).unwrap();
        let (w, _) = up(&g, &common::rand_vec(n * k, 92), &[n, k]);
        g.linear(&view, &w, None, Epilogue::None).unwrap();
        let p = g.profile().unwrap();
        assert!(
            p.rows.iter().any(|r| r.kernel == "matmul.linear_rl"),
            "{:?}",
            p.rows
        );
    }
}

/// x, W, out and residual all larger than one (forced) binding: rows and columns both split.
#[test]
fn linear_split_over_bindings() {
    for class in [AdapterClass::Cpu, AdapterClass::Gpu] {
        let Some(g) = common::gpu_with(GpuOptions {
            max_binding_override: Some(64 << 10),
            force_class: Some(class),
            ..Default::default()
        }) else {
            return;
        };
        let (m, k, n) = (300, 67, 301);
        let (x, _) = up(&g, &common::rand_vec(m * k, 1), &[m, k]);
        assert!(x.bind(&g).is_err());
        check_linear(&g, m, k, n, 40, false);
        if g.has_f16() {
            check_linear(&g, m, 257, n, 50, true);
        }
    }
}

/// K = 4096 (and a ragged 4099) would cross Mesa 22.3's 65,535-trip loop cap in a design that
/// loops once per k; the result must still match.
#[test]
fn linear_long_k_loop_cap() {
    for class in [AdapterClass::Cpu, AdapterClass::Gpu] {
        let Some(g) = gpu_class(class) else { return };
        let (m, n) = (9, 17);
        for k in [4096, 4099] {
            let (x, xc) = up(&g, &common::rand_vec(m * k, 7), &[m, k]);
            let (w, wc) = up(&g, &common::rand_vec(n * k, 8), &[n, k]);
            let got = g
                .download(&g.linear(&x, &w, None, Epilogue::None).unwrap())
                .unwrap();
            let want = Cpu.linear(&xc, &wc, None, Epilogue::None).unwrap();
            let (atol, rtol) = linear_tol(k);
            common::assert_close(
                &format!("linear {class:?} k{k}"),
                &got,
                &want.data,
                atol,
                rtol,
            );
        }
    }
}

#[test]
fn linear_bad_shapes_are_errors() {
    let Some(g) = common::gpu() else { return };
    let (x, _) = up(&g, &common::rand_vec(12, 1), &[3, 4]);
    let (w, _) = up(&g, &common::rand_vec(15, 1), &[5, 3]);
    assert!(g.linear(&x, &w, None, Epilogue::None).is_err());
    let (w, _) = up(&g, &common::rand_vec(20, 1), &[5, 4]);
    let (b, _) = up(&g, &common::rand_vec(4, 1), &[4]);
    assert!(g.linear(&x, &w, Some(&b), Epilogue::None).is_err());
    let (r, _) = up(&g, &common::rand_vec(14, 1), &[2, 7]);
    let e = Epilogue::Residual {
        residual: &r,
        gamma: None,
    };
    assert!(g.linear(&x, &w, None, e).is_err());
}

struct AttnCase {
    b: usize,
    l: usize,
    heads: usize,
    d: usize,
    norm: bool,
    rope: bool,
}

fn check_attention(g: &Gpu, c: &AttnCase, seed: u64) {
    let cdim = c.heads * c.d;
    let qkv = common::rand_vec(c.b * c.l * 3 * cdim, seed);
    let (x, xc) = up(g, &qkv, &[c.b, c.l, 3 * cdim]);
    let params: Vec<(Tensor, CpuTensor)> = (0..4)
        .map(|i| {
            let v: Vec<f32> = common::rand_vec(c.d, seed + 10 + i)
                .iter()
                .map(|v| if i % 2 == 0 { 1.0 + 0.5 * v } else { 0.2 * v })
                .collect();
            up(g, &v, &[c.d])
        })
        .collect();
    let qn = || {
        c.norm.then(|| QkNorm {
            q_weight: &params[0].0,
            q_bias: &params[1].0,
            k_weight: &params[2].0,
            k_bias: &params[3].0,
            eps: 1e-6,
        })
    };
    let qnc = c.norm.then(|| QkNorm {
        q_weight: &params[0].1,
        q_bias: &params[1].1,
        k_weight: &params[2].1,
        k_bias: &params[3].1,
        eps: 1e-6,
    });
    // Fewer positions than tokens: positions repeat, as in global attention.
    let npos = c.l.div_ceil(2).max(1);
    let rope = c.rope.then(|| Rope {
        positions: (0..npos as u32)
            .map(|i| [i / 5, i % 5 + 3 * i / 7])
            .collect(),
        base: 100.0,
    });
    let want = Cpu.attention(&xc, c.heads, qnc, rope.as_ref()).unwrap();
    for route in [Route::Flash, Route::Unfused] {
        let got = attention_via(g, &x, c.heads, qn(), rope.as_ref(), route).unwrap();
        assert_eq!(g.shape(&got), vec![c.b, c.l, cdim]);
        common::assert_close(
            &format!(
                "attention {route:?} b{} l{} h{} d{} norm={} rope={}",
                c.b, c.l, c.heads, c.d, c.norm, c.rope
            ),
            &g.download(&got).unwrap(),
            &want.data,
            2e-6,
            2e-5,
        );
    }
}

#[test]
fn attention_matches_cpu_odd_shapes() {
    let Some(g) = common::gpu() else { return };
    attention_odd_shapes(&g);
}

/// The same without subgroup operations (the workgroup-tree softmax and linear_rlw on CPU
/// adapters).
#[test]
fn attention_without_subgroups_matches_cpu_odd_shapes() {
    let Some(g) = common::gpu_with(GpuOptions {
        no_subgroups: true,
        ..Default::default()
    }) else {
        return;
    };
    attention_odd_shapes(&g);
}

fn attention_odd_shapes(g: &Gpu) {
    let mut seed = 1;
    for (b, l, heads, d) in [
        (1, 1, 1, 8),
        (2, 5, 3, 8),
        (1, 37, 2, 64),
        (3, 13, 1, 128),
        (1, 70, 2, 16),
        // Two key chunks per sequence, three sequences per dispatch.
        (3, 2100, 1, 8),
    ] {
        for (norm, rope) in [(false, false), (true, true), (false, true)] {
            seed += 1;
            check_attention(
                g,
                &AttnCase {
                    b,
                    l,
                    heads,
                    d,
                    norm,
                    rope,
                },
                seed,
            );
        }
    }
    let (x, _) = up(g, &common::rand_vec(2 * 3 * 30, 1), &[2, 3, 30]);
    assert!(
        g.attention(&x, 4, None, None).is_err(),
        "30 = 3·C with C % 4 ≠ 0"
    );
}

/// 10,410 keys: one flash invocation looping over every key would run 1,300 steps of 8 keys
/// with inner loops, far past Mesa 22.3's 65,535 trips; the chunked kernel must still agree.
/// The keys are split into chunks of 2048 (several dispatches carrying the online-softmax state).
#[test]
fn attention_10410_keys_loop_cap() {
    let Some(g) = common::gpu() else { return };
    check_attention(
        &g,
        &AttnCase {
            b: 1,
            l: 10410,
            heads: 1,
            d: 64,
            norm: false,
            rope: true,
        },
        77,
    );
}

#[test]
fn kernels_are_deterministic() {
    for class in [AdapterClass::Cpu, AdapterClass::Gpu] {
        let Some(g) = gpu_class(class) else { return };
        let (x, _) = up(&g, &common::rand_vec(53 * 384, 1), &[53, 384]);
        let (w, _) = up(&g, &common::rand_vec(97 * 384, 2), &[97, 384]);
        let (qkv, _) = up(&g, &common::rand_vec(2 * 41 * 3 * 64, 3), &[2, 41, 192]);
        let run = || {
            let y = g.linear(&x, &w, None, Epilogue::Gelu).unwrap();
            let n = g.layer_norm(&y, None, None, 1e-6).unwrap();
            let a = g.attention(&qkv, 1, None, None).unwrap();
            (g.download(&n).unwrap(), g.download(&a).unwrap())
        };
        let (n1, a1) = run();
        let (n2, a2) = run();
        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&n1), bits(&n2), "{class:?} linear+layer_norm");
        assert_eq!(bits(&a1), bits(&a2), "{class:?} attention");
    }
}

/// x as a view at an offset: rows that start off a 16-byte boundary take the scalar-load
/// kernel, aligned ones the vec4 one (CPU adapters); both must match the reference.
#[test]
fn linear_on_views_at_any_offset() {
    let Some(g) = gpu_class(AdapterClass::Cpu) else {
        return;
    };
    let (m, k, n) = (130, 68, 37);
    for skip in [1, 2, 4, 5] {
        let rows = skip + m;
        let xd = common::rand_vec(rows * k, 60 + skip as u64);
        let wd = common::rand_vec(n * k, 61);
        // A flat view narrowed by `skip` elements: rows start at `skip` mod 4.
        let flat = g.upload(&xd, &[rows * k]).unwrap();
        let view = flat.narrow0(skip, m * k).unwrap().reshape(&[m, k]).unwrap();
        let w = g.upload_weight(&wd, &[n, k]).unwrap();
        let got = g
            .download(&g.linear(&view, &w, None, Epilogue::None).unwrap())
            .unwrap();
        let xc = CpuTensor::new(xd[skip..skip + m * k].to_vec(), &[m, k]).unwrap();
        let wc = CpuTensor::new(wd.clone(), &[n, k]).unwrap();
        let want = Cpu.linear(&xc, &wc, None, Epilogue::None).unwrap();
        let (atol, rtol) = linear_tol(k);
        common::assert_close(
            &format!("linear view +{skip}"),
            &got,
            &want.data,
            atol,
            rtol,
        );
    }
}
