//! Spatial kernels (conv2d, conv_transpose2d, bilinear resize, layout copies) against the CPU twin.
//!
//! Tolerances (numpy.allclose form, `|gpu − cpu| ≤ atol + rtol·|cpu|`):
//! - conv2d / conv_transpose2d: `atol = 4e-7·K`, `rtol = 1e-5`, K the reduction length
//!   (Cin·kh·kw, or Cin). Both sides sum K products of O(1) inputs in f32 in different orders;
//!   the partial sums grow like √K, so the rounding difference grows like K·ε: 4e-7·K is about 20×
//!   the expected K·ε/3 and still orders of magnitude below what a dropped term or a truncated
//!   loop gives (O(1) per term).
//! - f16 weights: the same, against the CPU given the same f16-rounded weights (the kernels
//!   convert to f32 and accumulate in f32).
//! - resize_bilinear: `rtol = 1e-5`, `atol = 1e-5 + 4·2⁻²⁴·2^⌈log₂ max(h, w)⌉`. The kernel
//!   splits the source coordinate i·(in−1)/(out−1) exactly in integers; the CPU twin rounds it to
//!   f32, so its blend fraction is off by up to half an ulp of the coordinate (≤ 2⁻²⁴·2^⌈log₂ in⌉),
//!   times a tap difference of up to 2 for data in [−1, 1], on each of the two axes.
//! - layout copies: bit-exact.

use davggt::GpuOptions;
use davggt::gpu::AdapterClass;
use davggt::ops::{Backend, cpu::Cpu};

use crate::common;

fn cpu() -> Cpu {
    Cpu
}

fn small_binding_gpu() -> Option<davggt::Gpu> {
    common::gpu_with(GpuOptions {
        max_binding_override: Some(1 << 16),
        ..Default::default()
    })
}

/// The adapter as it is, plus the same adapter forced to the other kernel class, so that both
/// the lavapipe-shaped kernels (conv_rls, or conv_rl without subgroups) and the GPU-shaped ones
/// are checked on every case; plus the CPU class opened without subgroup operations, where
/// conv_rls would run, so conv_rl is checked too.
fn both_classes(max_binding: Option<u64>) -> Vec<davggt::Gpu> {
    let Some(g) = common::gpu_with(GpuOptions {
        max_binding_override: max_binding,
        ..Default::default()
    }) else {
        return Vec::new();
    };
    let other = match g.class {
        AdapterClass::Cpu => AdapterClass::Gpu,
        AdapterClass::Gpu => AdapterClass::Cpu,
    };
    let h = common::gpu_with(GpuOptions {
        max_binding_override: max_binding,
        force_class: Some(other),
        ..Default::default()
    })
    .expect("the same adapter opens twice");
    let mut v = vec![g, h];
    if v.iter()
        .any(|g| g.class == AdapterClass::Cpu && g.features.contains(wgpu::Features::SUBGROUP))
    {
        v.push(
            common::gpu_with(GpuOptions {
                max_binding_override: max_binding,
                force_class: Some(AdapterClass::Cpu),
                no_subgroups: true,
                ..Default::default()
            })
            .expect("the same adapter opens without subgroups"),
        );
    }
    v
}

fn f16_round(v: &[f32]) -> Vec<f32> {
    v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect()
}

#[derive(Clone, Copy, Debug)]
struct ConvCase {
    n: usize,
    ci: usize,
    h: usize,
    w: usize,
    co: usize,
    k: usize,
    stride: usize,
    pad: usize,
    bias: bool,
}

fn conv_on<B: Backend>(
    be: &B,
    c: ConvCase,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    weights_f16: bool,
) -> Vec<f32> {
    let xt = be.upload(x, &[c.n, c.ci, c.h, c.w]).unwrap();
    let up = |d: &[f32], s: &[usize]| {
        if weights_f16 {
            be.upload_weight(d, s).unwrap()
        } else {
            be.upload(d, s).unwrap()
        }
    };
    let wt = up(w, &[c.co, c.ci, c.k, c.k]);
    let bt = c.bias.then(|| up(b, &[c.co]));
    let y = be.conv2d(&xt, &wt, bt.as_ref(), c.stride, c.pad).unwrap();
    let ho = (c.h + 2 * c.pad - c.k) / c.stride + 1;
    let wo = (c.w + 2 * c.pad - c.k) / c.stride + 1;
    assert_eq!(be.shape(&y), vec![c.n, c.co, ho, wo], "{c:?}");
    be.download(&y).unwrap()
}

fn check_conv(gpu: &davggt::Gpu, c: ConvCase, seed: u64, weights_f16: bool) -> f64 {
    let x = common::rand_vec(c.n * c.ci * c.h * c.w, seed);
    let w = common::rand_vec(c.co * c.ci * c.k * c.k, seed + 1);
    let b = common::rand_vec(c.co, seed + 2);
    let (wr, br) = if weights_f16 {
        (f16_round(&w), f16_round(&b))
    } else {
        (w.clone(), b.clone())
    };
    let want = conv_on(&cpu(), c, &x, &wr, &br, false);
    let got = conv_on(gpu, c, &x, &w, &b, weights_f16);
    let k = (c.ci * c.k * c.k) as f32;
    common::assert_close(
        &format!("conv2d {c:?} {:?}", gpu.class),
        &got,
        &want,
        4e-7 * k,
        1e-5,
    )
}

#[allow(clippy::too_many_arguments)]
fn cc(
    n: usize,
    ci: usize,
    h: usize,
    w: usize,
    co: usize,
    k: usize,
    stride: usize,
    pad: usize,
    bias: bool,
) -> ConvCase {
    ConvCase {
        n,
        ci,
        h,
        w,
        co,
        k,
        stride,
        pad,
        bias,
    }
}

#[test]
fn conv2d_matches_cpu_on_odd_shapes() {
    let cases = [
        cc(2, 3, 7, 9, 5, 3, 1, 1, true),      // 3×3 path, odd map, Cout < 8
        cc(1, 1, 1, 1, 1, 3, 1, 1, false),     // 1×1 map, single channel
        cc(1, 5, 7, 9, 11, 3, 2, 1, true),     // stride 2 on odd input: ⌈h/2⌉ × ⌈w/2⌉
        cc(1, 6, 1, 1, 3, 3, 2, 1, true),      // stride 2 on a 1×1 map
        cc(2, 6, 5, 7, 9, 1, 1, 0, true),      // 1×1 conv, Cin not a multiple of 4
        cc(1, 3, 28, 42, 10, 14, 14, 0, true), // DINO patch conv
        cc(1, 7, 1, 13, 3, 3, 1, 1, true),     // one row
        cc(1, 2, 6, 1, 17, 3, 1, 1, false),    // one column, Cout not a multiple of 8
        cc(3, 4, 4, 5, 8, 3, 1, 0, true),      // 3×3 without padding
        cc(1, 3, 7, 9, 4, 1, 2, 0, true),      // 1×1 with stride 2 (general kernel)
        cc(1, 9, 17, 19, 24, 3, 1, 1, true),   // several pixel runs per row and channel blocks
        // Cin a multiple of 4, ≥ 128 output channels (3×3/1) or ≥ 64: conv_rl on CPU adapters.
        cc(1, 8, 7, 9, 130, 3, 1, 1, true),
        cc(2, 12, 5, 7, 70, 1, 1, 0, true),
        cc(1, 4, 7, 9, 65, 3, 2, 1, true),
        cc(1, 16, 1, 1, 130, 3, 1, 1, false),
        cc(1, 4, 1, 19, 128, 3, 1, 1, true),
        cc(1, 8, 6, 1, 131, 3, 1, 1, true),
        cc(1, 8, 7, 9, 66, 1, 2, 0, true),
        cc(2, 20, 9, 37, 129, 3, 1, 1, true),
    ];
    for gpu in both_classes(None) {
        for (i, c) in cases.into_iter().enumerate() {
            check_conv(&gpu, c, 10 + i as u64 * 7, false);
        }
    }
}

#[test]
fn conv2d_f16_weights() {
    for gpu in both_classes(None) {
        if !gpu.set_weights_f16(true) {
            eprintln!("SKIPPED: adapter has no SHADER_F16");
            return;
        }
        for (i, c) in [
            cc(2, 5, 7, 9, 11, 3, 1, 1, true),
            cc(1, 6, 5, 7, 9, 1, 1, 0, true),
            cc(1, 5, 7, 9, 6, 3, 2, 1, false),
            cc(1, 8, 7, 9, 130, 3, 1, 1, true),
            cc(1, 12, 5, 7, 70, 1, 1, 0, false),
        ]
        .into_iter()
        .enumerate()
        {
            check_conv(&gpu, c, 100 + i as u64, true);
        }
        for (i, (ci, co, k)) in [(5, 6, 4), (8, 9, 4)].into_iter().enumerate() {
            let ct = CtCase {
                n: 1,
                ci,
                h: 3,
                w: 7,
                co,
                k,
                bias: true,
            };
            check_convt(&gpu, ct, 200 + i as u64, true);
        }
    }
}

/// Reductions that a design with one output per invocation and a loop over Cin·kh·kw would run
/// past Mesa 22.3's 65,535-iteration cap (73,728 and 66,000 steps), plus the two reduction-heavy
/// DPT shapes (3×3 over 1024 channels, 1×1 over 4096).
#[test]
fn conv2d_long_reductions() {
    for gpu in both_classes(None) {
        for (i, c) in [
            cc(1, 8192, 3, 4, 128, 3, 1, 1, true),
            cc(1, 66_000, 2, 3, 64, 1, 1, 0, true),
            cc(1, 1024, 5, 6, 128, 3, 1, 1, true),
            cc(1, 4096, 3, 5, 64, 1, 1, 0, false),
            cc(1, 1024, 5, 7, 65, 3, 2, 1, true),
        ]
        .into_iter()
        .enumerate()
        {
            check_conv(&gpu, c, 300 + i as u64, false);
        }
    }
}

#[derive(Clone, Copy, Debug)]
struct CtCase {
    n: usize,
    ci: usize,
    h: usize,
    w: usize,
    co: usize,
    k: usize,
    bias: bool,
}

fn convt_on<B: Backend>(
    be: &B,
    c: CtCase,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    weights_f16: bool,
) -> Vec<f32> {
    let xt = be.upload(x, &[c.n, c.ci, c.h, c.w]).unwrap();
    let up = |d: &[f32], s: &[usize]| {
        if weights_f16 {
            be.upload_weight(d, s).unwrap()
        } else {
            be.upload(d, s).unwrap()
        }
    };
    let wt = up(w, &[c.ci, c.co, c.k, c.k]);
    let bt = c.bias.then(|| up(b, &[c.co]));
    let y = be.conv_transpose2d(&xt, &wt, bt.as_ref()).unwrap();
    assert_eq!(be.shape(&y), vec![c.n, c.co, c.h * c.k, c.w * c.k]);
    be.download(&y).unwrap()
}

fn check_convt(gpu: &davggt::Gpu, c: CtCase, seed: u64, weights_f16: bool) -> f64 {
    let x = common::rand_vec(c.n * c.ci * c.h * c.w, seed);
    let w = common::rand_vec(c.ci * c.co * c.k * c.k, seed + 1);
    let b = common::rand_vec(c.co, seed + 2);
    let (wr, br) = if weights_f16 {
        (f16_round(&w), f16_round(&b))
    } else {
        (w.clone(), b.clone())
    };
    let want = convt_on(&cpu(), c, &x, &wr, &br, false);
    let got = convt_on(gpu, c, &x, &w, &b, weights_f16);
    common::assert_close(
        &format!("conv_transpose2d {c:?} {:?}", gpu.class),
        &got,
        &want,
        4e-7 * c.ci as f32,
        1e-5,
    )
}

#[test]
fn conv_transpose2d_matches_cpu() {
    let ct = |n, ci, h, w, co, k, bias| CtCase {
        n,
        ci,
        h,
        w,
        co,
        k,
        bias,
    };
    let cases = [
        ct(2, 5, 3, 7, 6, 2, true),
        ct(1, 3, 1, 1, 4, 4, true),
        ct(1, 9, 5, 3, 3, 4, false),
        ct(1, 1, 1, 9, 1, 2, true),
        ct(1, 13, 7, 5, 11, 4, true),
        ct(1, 700, 3, 2, 5, 2, true),
        // Cin a multiple of 4, ≥ 64 GEMM rows: conv_rl on CPU adapters.
        ct(1, 8, 5, 3, 16, 2, true),
        ct(2, 12, 7, 5, 11, 4, false),
        ct(1, 4, 1, 1, 9, 4, true),
        ct(1, 16, 3, 19, 40, 2, true),
    ];
    for gpu in both_classes(None) {
        for (i, c) in cases.iter().enumerate() {
            check_convt(&gpu, *c, 400 + i as u64, false);
        }
    }
}

fn resize_on<B: Backend>(be: &B, x: &[f32], s: [usize; 4], ho: usize, wo: usize) -> Vec<f32> {
    let t = be.upload(x, &s).unwrap();
    let y = be.resize_bilinear(&t, ho, wo).unwrap();
    assert_eq!(be.shape(&y), vec![s[0], s[1], ho, wo]);
    be.download(&y).unwrap()
}

fn check_resize(gpu: &davggt::Gpu, s: [usize; 4], ho: usize, wo: usize, seed: u64) {
    let x = common::rand_vec(s.iter().product(), seed);
    let want = resize_on(&cpu(), &x, s, ho, wo);
    let got = resize_on(gpu, &x, s, ho, wo);
    let coord_ulp = (s[2].max(s[3]).next_power_of_two() as f32) * 2f32.powi(-24);
    common::assert_close(
        &format!("resize {s:?} -> {ho}x{wo}"),
        &got,
        &want,
        1e-5 + 4.0 * coord_ulp,
        1e-5,
    );
}

#[test]
fn resize_bilinear_matches_cpu() {
    let Some(gpu) = common::gpu() else { return };
    let cases = [
        ([1, 3, 6, 8], 84, 112),  // DPT-like upsampling
        ([2, 2, 37, 37], 28, 28), // downsampling
        ([1, 1, 1, 1], 5, 4),     // from a single pixel
        ([1, 2, 5, 7], 1, 1),     // to a single pixel (source 0)
        ([1, 1, 1, 9], 3, 17),    // one input row
        ([1, 3, 7, 9], 7, 9),     // identity size
        ([1, 1, 4, 5], 1, 13),    // one output row
        ([1, 1, 9, 4], 18, 8),
        ([2, 20, 5, 7], 9, 4), // 40 planes: several per invocation, with a remainder    // exact 2× (int(2h), int(2w)) fusion size
    ];
    for (i, (s, ho, wo)) in cases.into_iter().enumerate() {
        check_resize(&gpu, s, ho, wo, 500 + i as u64);
    }
}

fn layout_ops<B: Backend>(be: &B, f16: bool) -> Vec<(String, Vec<f32>)> {
    let up = |d: &[f32], s: &[usize]| {
        if f16 {
            be.upload_weight(d, s).unwrap()
        } else {
            be.upload(d, s).unwrap()
        }
    };
    let mut out = Vec::new();
    let mut push = |name: &str, t: B::T| {
        let mut v = be.download(&t).unwrap();
        v.extend(be.shape(&t).iter().map(|&d| d as f32));
        out.push((name.to_string(), v));
    };
    for (i, s) in [[3, 7, 5], [1, 1, 9], [2, 9, 1], [1, 1, 1]]
        .iter()
        .enumerate()
    {
        let x = up(&common::rand_vec(s.iter().product(), 600 + i as u64), s);
        push(&format!("transpose12 {s:?}"), be.transpose12(&x).unwrap());
    }
    let x3 = up(&common::rand_vec(3 * 7 * 5, 610), &[3, 7, 5]);
    let x2 = up(&common::rand_vec(4 * 9, 611), &[4, 9]);
    let x4 = up(&common::rand_vec(2 * 5 * 3 * 3, 612), &[2, 5, 3, 3]);
    push("narrow1 3d", be.narrow1(&x3, 2, 4).unwrap());
    push("narrow1 2d", be.narrow1(&x2, 8, 1).unwrap());
    push("narrow1 4d", be.narrow1(&x4, 1, 3).unwrap());
    push("narrow1 all", be.narrow1(&x3, 0, 7).unwrap());
    push("narrow_last 3d", be.narrow_last(&x3, 1, 3).unwrap());
    push("narrow_last 2d", be.narrow_last(&x2, 0, 1).unwrap());
    let y3 = up(&common::rand_vec(3 * 2 * 5, 613), &[3, 2, 5]);
    let z3 = up(&common::rand_vec(15, 614), &[3, 1, 5]);
    push("cat1", be.cat1(&[&x3, &y3, &z3]).unwrap());
    push("cat1 single", be.cat1(&[&y3]).unwrap());
    let a = up(&common::rand_vec(3 * 7 * 2, 615), &[3, 7, 2]);
    let b = up(&common::rand_vec(3 * 7, 616), &[3, 7, 1]);
    push("cat_last", be.cat_last(&[&x3, &a, &b]).unwrap());
    out
}

#[test]
fn layout_copies_match_cpu_exactly() {
    let Some(gpu) = common::gpu() else { return };
    let want = layout_ops(&cpu(), false);
    let got = layout_ops(&gpu, false);
    for ((name, w), (_, g)) in want.iter().zip(&got) {
        assert_eq!(g, w, "{name}");
    }
    if gpu.set_weights_f16(true) {
        // f16 storage: the CPU sees the same rounded values, so the copies are still exact.
        let got = layout_ops(&gpu, true);
        for ((name, w), (_, g)) in want.iter().zip(&got) {
            let n = g.len();
            assert_eq!(g.len(), w.len(), "{name} f16");
            let w16 = f16_round(w);
            assert_eq!(g[..n], w16[..n], "{name} f16");
        }
    }
}

#[test]
fn layout_bad_input_is_an_error() {
    let Some(gpu) = common::gpu() else { return };
    let x = gpu.upload(&[0.0; 24], &[2, 3, 4]).unwrap();
    let y = gpu.upload(&[0.0; 8], &[2, 4]).unwrap();
    assert!(gpu.narrow1(&x, 2, 2).is_err());
    assert!(gpu.narrow_last(&x, 3, 2).is_err());
    assert!(gpu.cat1(&[&x, &y]).is_err());
    assert!(gpu.cat_last(&[&x, &y]).is_err());
    assert!(gpu.cat1(&[]).is_err());
    assert!(gpu.transpose12(&y).is_err());
    let w = gpu.upload(&[0.0; 9], &[1, 1, 3, 3]).unwrap();
    let x1 = gpu.upload(&[0.0; 4], &[1, 1, 2, 2]).unwrap();
    assert!(
        gpu.conv2d(&x1, &w, None, 1, 0).is_err(),
        "kernel larger than input"
    );
    assert!(gpu.conv2d(&x, &w, None, 1, 1).is_err(), "rank 3 input");
    assert!(gpu.conv2d(&x1, &w, None, 0, 1).is_err(), "stride 0");
    let b = gpu.upload(&[0.0; 2], &[2]).unwrap();
    assert!(gpu.conv2d(&x1, &w, Some(&b), 1, 1).is_err(), "bias length");
    assert!(gpu.resize_bilinear(&x1, 0, 3).is_err());
    assert!(gpu.conv_transpose2d(&x1, &x, None).is_err());
}

/// Every op on tensors bigger than one (forced 64 KiB) storage binding: the launchers must split
/// over images, channels, planes, row bands and row pieces.
#[test]
fn spatial_ops_split_over_small_bindings() {
    for gpu in both_classes(Some(1 << 16)) {
        let maxe = davggt::Tensor::max_binding_elems(&gpu, davggt::gpu::DType::F32);
        assert!(maxe < 16_384);
        // Images chunked (3 × 6240 elements), then Cin chunks accumulating, then Cout chunks
        // limited by the weights (140·130·9 elements); each also with enough output channels
        // for conv_rl.
        check_conv(&gpu, cc(3, 40, 12, 13, 9, 3, 1, 1, true), 700, false);
        check_conv(&gpu, cc(3, 40, 12, 13, 130, 3, 1, 1, true), 700, false);
        check_conv(&gpu, cc(1, 130, 11, 12, 140, 3, 1, 1, true), 701, false);
        check_conv(&gpu, cc(1, 132, 11, 12, 140, 3, 1, 1, true), 701, false);
        check_conv(&gpu, cc(2, 150, 11, 10, 20, 1, 1, 0, true), 702, false);
        check_conv(&gpu, cc(2, 152, 11, 10, 70, 1, 1, 0, true), 702, false);
        check_conv(&gpu, cc(1, 70, 15, 17, 12, 3, 2, 1, false), 703, false);
        check_conv(&gpu, cc(1, 72, 15, 17, 70, 3, 2, 1, false), 703, false);
        for co in [6, 16] {
            let ct = CtCase {
                n: 2,
                ci: 20,
                h: 30,
                w: 31,
                co,
                k: 2,
                bias: true,
            };
            check_convt(&gpu, ct, 704, false);
        }
    }
    let Some(gpu) = small_binding_gpu() else {
        return;
    };
    // Whole planes per chunk; then single planes split into bands of output rows (up and down).
    check_resize(&gpu, [2, 3, 20, 30], 90, 100, 705);
    check_resize(&gpu, [1, 1, 50, 60], 150, 170, 706);
    check_resize(&gpu, [1, 2, 200, 90], 150, 80, 707);
    // Layout copies: slabs, tiles of one slab, row blocks and pieces of one row.
    let c = cpu();
    for (i, s) in [[3usize, 100, 90], [1, 200, 130]].iter().enumerate() {
        let x = common::rand_vec(s.iter().product(), 710 + i as u64);
        let want = c.transpose12(&c.upload(&x, s).unwrap()).unwrap();
        let got = gpu.transpose12(&gpu.upload(&x, s).unwrap()).unwrap();
        assert_eq!(gpu.download(&got).unwrap(), *want.data, "transpose12 {s:?}");
    }
    let x = common::rand_vec(2 * 20_000, 720);
    let (xc, xg) = (
        c.upload(&x, &[2, 20_000]).unwrap(),
        gpu.upload(&x, &[2, 20_000]).unwrap(),
    );
    assert_eq!(
        gpu.download(&gpu.narrow_last(&xg, 100, 19_000).unwrap())
            .unwrap(),
        *c.narrow_last(&xc, 100, 19_000).unwrap().data
    );
    let y = common::rand_vec(2 * 3_000, 721);
    let (yc, yg) = (
        c.upload(&y, &[2, 3_000]).unwrap(),
        gpu.upload(&y, &[2, 3_000]).unwrap(),
    );
    assert_eq!(
        gpu.download(&gpu.cat_last(&[&xg, &yg]).unwrap()).unwrap(),
        *c.cat_last(&[&xc, &yc]).unwrap().data
    );
    let z = common::rand_vec(40 * 9 * 100, 722);
    let (zc, zg) = (
        c.upload(&z, &[40, 9, 100]).unwrap(),
        gpu.upload(&z, &[40, 9, 100]).unwrap(),
    );
    assert_eq!(
        gpu.download(&gpu.narrow1(&zg, 3, 5).unwrap()).unwrap(),
        *c.narrow1(&zc, 3, 5).unwrap().data
    );
    assert_eq!(
        gpu.download(&gpu.cat1(&[&zg, &zg]).unwrap()).unwrap(),
        *c.cat1(&[&zc, &zc]).unwrap().data
    );
}

/// Weights and inputs that are views starting at an odd element (conv_rl's vec4 weight view
/// must repack them).
#[test]
fn conv2d_on_unaligned_views() {
    use davggt::Tensor;
    use davggt::gpu::kernels::conv;
    let (ci, co, h, w) = (8, 70, 5, 7);
    for gpu in both_classes(None) {
        let xs = common::rand_vec(1 + ci * h * w, 900);
        let ws = common::rand_vec(3 + co * ci, 901);
        let xv = Tensor::from_f32(&gpu, &xs, &[xs.len()])
            .unwrap()
            .narrow0(1, ci * h * w)
            .unwrap()
            .reshape(&[1, ci, h, w])
            .unwrap();
        let wv = Tensor::from_f32(&gpu, &ws, &[ws.len()])
            .unwrap()
            .narrow0(3, co * ci)
            .unwrap()
            .reshape(&[co, ci, 1, 1])
            .unwrap();
        let got = conv::conv2d(&gpu, &xv, &wv, None, 1, 0)
            .unwrap()
            .to_vec(&gpu)
            .unwrap();
        let c = cpu();
        let want = c
            .conv2d(
                &c.upload(&xs[1..], &[1, ci, h, w]).unwrap(),
                &c.upload(&ws[3..], &[co, ci, 1, 1]).unwrap(),
                None,
                1,
                0,
            )
            .unwrap();
        common::assert_close(
            &format!("conv2d on views {:?}", gpu.class),
            &got,
            &want.data,
            4e-7 * ci as f32,
            1e-5,
        );
    }
}

/// On a CPU adapter whose subgroups are 8 lanes, the rows-per-lane convolution is conv_rls
/// (conv_subgroup.wgsl); opened without subgroups it is conv_rl. Both match the reference.
#[test]
fn conv_rows_per_lane_takes_the_subgroup_variant_where_it_can() {
    for no_subgroups in [false, true] {
        let Some((g, sub)) = common::cpu_class_profiled(no_subgroups) else {
            return;
        };
        let _ = g.profile();
        g.reset_profile();
        // conv_rl's 3×3 case: Cin % 4 == 0, 130 output channels, a ragged pixel block.
        check_conv(&g, cc(1, 8, 7, 9, 130, 3, 1, 1, true), 31, false);
        let p = g.profile().unwrap();
        let ran_subgroup = p.rows.iter().any(|r| r.kernel == "conv_subgroup");
        assert_eq!(
            ran_subgroup,
            sub && !no_subgroups,
            "no_subgroups = {no_subgroups}: {:?}",
            p.rows.iter().map(|r| &r.kernel).collect::<Vec<_>>()
        );
    }
}
