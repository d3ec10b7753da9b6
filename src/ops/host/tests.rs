//! Every fast path of the native CPU backend against the plain loops of [`Cpu`], on shapes that
//! are not multiples of any block (task grids, query and key blocks, pixel blocks, SIMD
//! widths).

use std::sync::Arc;

use super::*;
use crate::ops::cpu::{Cpu, CpuTensor};

/// The f32 route: these tests hold it to f32 tolerances; the AMX routes have their own below.
fn host(threads: usize) -> Host {
    host_with(threads, MatmulPrecision::F32)
}

fn host_with(threads: usize, matmul: MatmulPrecision) -> Host {
    Host::new(HostOptions {
        threads: Some(threads),
        matmul,
        ..Default::default()
    })
    .unwrap()
}

fn rand(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

fn both(h: &Host, data: &[f32], shape: &[usize]) -> (HostTensor, CpuTensor) {
    (
        h.upload(data, shape).unwrap(),
        Cpu.upload(data, shape).unwrap(),
    )
}

/// `|a − b| ≤ atol + rtol·|b|` everywhere; returns the worst fraction of the bound.
fn close(label: &str, got: &[f32], want: &[f32], atol: f32, rtol: f32) -> f32 {
    assert_eq!(got.len(), want.len(), "{label}: length");
    let mut worst = 0f32;
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let bound = atol + rtol * w.abs();
        let e = (g - w).abs();
        assert!(
            e <= bound,
            "{label}: element {i}: {g} vs {w} (|diff| {e} > {bound})"
        );
        worst = worst.max(e / bound);
    }
    worst
}

fn check(label: &str, h: &Host, got: &HostTensor, want: &CpuTensor, atol: f32, rtol: f32) {
    assert_eq!(got.shape(), want.shape.as_slice(), "{label}: shape");
    close(label, &h.download(got).unwrap(), &want.data, atol, rtol);
}

#[test]
fn linear_every_epilogue_on_odd_shapes() {
    let h = host(2);
    for (m, k, n) in [
        (1, 5, 1),
        (3, 67, 9),
        (67, 300, 515),
        (130, 64, 67),
        (200, 33, 1100),
    ] {
        let x = rand(m * k, 1);
        let w = rand(n * k, 2);
        let b = rand(n, 3);
        let r = rand(m * n, 4);
        let g = rand(n, 5);
        let (xh, xc) = both(&h, &x, &[m, k]);
        let (wh, wc) = both(&h, &w, &[n, k]);
        let (bh, bc) = both(&h, &b, &[n]);
        let (rh, rc) = both(&h, &r, &[m, n]);
        let (gh, gc) = both(&h, &g, &[n]);
        let atol = 2e-6 * (k as f32).sqrt();
        for bias in [false, true] {
            let (bh, bc) = if bias {
                (Some(&bh), Some(&bc))
            } else {
                (None, None)
            };
            let cases: [(&str, Epilogue<HostTensor>, Epilogue<CpuTensor>); 4] = [
                ("none", Epilogue::None, Epilogue::None),
                ("gelu", Epilogue::Gelu, Epilogue::Gelu),
                (
                    "residual",
                    Epilogue::Residual {
                        residual: &rh,
                        gamma: None,
                    },
                    Epilogue::Residual {
                        residual: &rc,
                        gamma: None,
                    },
                ),
                (
                    "layerscale",
                    Epilogue::Residual {
                        residual: &rh,
                        gamma: Some(&gh),
                    },
                    Epilogue::Residual {
                        residual: &rc,
                        gamma: Some(&gc),
                    },
                ),
            ];
            for (name, eh, ec) in cases {
                let got = h.linear(&xh, &wh, bh, eh).unwrap();
                let want = Cpu.linear(&xc, &wc, bc, ec).unwrap();
                check(
                    &format!("linear {m}x{k}x{n} {name} bias={bias}"),
                    &h,
                    &got,
                    &want,
                    atol,
                    1e-5,
                );
            }
        }
    }
}

#[test]
fn linear_results_do_not_depend_on_the_thread_count() {
    let (m, k, n) = (97, 130, 700);
    let x = rand(m * k, 6);
    let w = rand(n * k, 7);
    let outs: Vec<Vec<f32>> = [1, 2, 3]
        .iter()
        .map(|&t| {
            let h = host(t);
            let xh = h.upload(&x, &[m, k]).unwrap();
            let wh = h.upload(&w, &[n, k]).unwrap();
            h.download(&h.linear(&xh, &wh, None, Epilogue::Gelu).unwrap())
                .unwrap()
        })
        .collect();
    assert_eq!(outs[0], outs[1]);
    assert_eq!(outs[0], outs[2]);
}

/// Weights in 16 bits (kept owned as f16, or mapped from a file as f16 / bf16) give the
/// reference's result on the same rounded values.
#[test]
fn linear_with_16_bit_weights_owned_and_mapped() {
    let (m, k, n) = (45, 99, 301);
    let x = rand(m * k, 8);
    let w = rand(n * k, 9);
    let b = rand(n, 10);
    for (label, dtype) in [("f16", WeightDType::F16), ("bf16", WeightDType::Bf16)] {
        let bits: Vec<u16> = w
            .iter()
            .map(|&v| match dtype {
                WeightDType::F16 => half::f16::from_f32(v).to_bits(),
                _ => half::bf16::from_f32(v).to_bits(),
            })
            .collect();
        let rounded: Vec<f32> = bits
            .iter()
            .map(|&v| match dtype {
                WeightDType::F16 => half::f16::from_bits(v).to_f32(),
                _ => half::bf16::from_bits(v).to_f32(),
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.bin");
        // Two bytes of padding first: the tensor starts 2-byte aligned, not 4.
        let mut bytes = vec![0u8, 0];
        bytes.extend(bits.iter().flat_map(|v| v.to_le_bytes()));
        std::fs::write(&path, &bytes).unwrap();
        let map =
            Arc::new(unsafe { memmap2::Mmap::map(&std::fs::File::open(&path).unwrap()) }.unwrap());
        let mapped = MappedWeight {
            map: &map,
            start: 2,
            end: bytes.len(),
            dtype,
        };
        let h = host(2);
        let wh = h.upload_mapped_weight(&mapped, &[n, k]).unwrap();
        assert_eq!(wh.storage_kind(), format!("{label} (mapped)"));
        let xh = h.upload(&x, &[m, k]).unwrap();
        let bh = h.upload(&b, &[n]).unwrap();
        let want = Cpu
            .linear(
                &Cpu.upload(&x, &[m, k]).unwrap(),
                &Cpu.upload(&rounded, &[n, k]).unwrap(),
                Some(&Cpu.upload(&b, &[n]).unwrap()),
                Epilogue::None,
            )
            .unwrap();
        let got = h.linear(&xh, &wh, Some(&bh), Epilogue::None).unwrap();
        check(&format!("mapped {label}"), &h, &got, &want, 2e-5, 1e-5);
        if dtype == WeightDType::F16 {
            let h16 = Host::new(HostOptions {
                threads: Some(2),
                weights_f16: true,
                ..Default::default()
            })
            .unwrap();
            let before = h16.memory().live_bytes;
            let wo = h16.upload_weight(&w, &[n, k]).unwrap();
            assert_eq!(wo.storage_kind(), "f16");
            assert_eq!(h16.memory().live_bytes - before, 2 * (n * k) as u64);
            let got = h16
                .linear(
                    &h16.upload(&x, &[m, k]).unwrap(),
                    &wo,
                    Some(&h16.upload(&b, &[n]).unwrap()),
                    Epilogue::None,
                )
                .unwrap();
            check("owned f16", &h16, &got, &want, 2e-5, 1e-5);
        }
    }
    // f32 in place.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("w32.bin");
    let bytes: Vec<u8> = w.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&path, &bytes).unwrap();
    let map =
        Arc::new(unsafe { memmap2::Mmap::map(&std::fs::File::open(&path).unwrap()) }.unwrap());
    let h = host(2);
    let wh = h
        .upload_mapped_weight(
            &MappedWeight {
                map: &map,
                start: 0,
                end: bytes.len(),
                dtype: WeightDType::F32,
            },
            &[n, k],
        )
        .unwrap();
    assert_eq!(wh.storage_kind(), "f32 (mapped)");
    assert_eq!(h.download(&wh).unwrap(), w);
}

#[test]
fn attention_blocked_softmax_matches_the_reference() {
    let h = host(2);
    // L = 1100 takes two key blocks and a short last query block; L = 1 and 7 one of each.
    for (bsz, l, heads, d, qk, rope) in [
        (1, 1, 2, 8, false, false),
        (2, 7, 3, 8, true, true),
        (1, 70, 2, 16, true, true),
        (1, 1100, 2, 12, false, false),
        (2, 1100, 1, 8, true, true),
    ] {
        let c = heads * d;
        let qkv = rand(bsz * l * 3 * c, l as u64);
        let (xh, xc) = both(&h, &qkv, &[bsz, l, 3 * c]);
        let p: Vec<Vec<f32>> = (0..4).map(|i| rand(d, 20 + i)).collect();
        let ph: Vec<HostTensor> = p.iter().map(|v| h.upload(v, &[d]).unwrap()).collect();
        let pc: Vec<CpuTensor> = p.iter().map(|v| Cpu.upload(v, &[d]).unwrap()).collect();
        // Fewer positions than tokens: global attention repeats each frame's positions.
        let r = Rope {
            positions: (0..(l as u32).div_ceil(2).max(1))
                .map(|i| [i / 5, i % 5 + 1])
                .collect(),
            base: 100.0,
        };
        let (nh, nc) = if qk {
            (
                Some(QkNorm {
                    q_weight: &ph[0],
                    q_bias: &ph[1],
                    k_weight: &ph[2],
                    k_bias: &ph[3],
                    eps: 1e-5,
                }),
                Some(QkNorm {
                    q_weight: &pc[0],
                    q_bias: &pc[1],
                    k_weight: &pc[2],
                    k_bias: &pc[3],
                    eps: 1e-5,
                }),
            )
        } else {
            (None, None)
        };
        let rope = rope.then_some(&r);
        let got = h.attention(&xh, heads, nh, rope).unwrap();
        let want = Cpu.attention(&xc, heads, nc, rope).unwrap();
        check(
            &format!("attention b{bsz} l{l} h{heads} d{d} qk={qk}"),
            &h,
            &got,
            &want,
            2e-5,
            1e-4,
        );
    }
}

#[test]
fn conv2d_kernels_strides_and_padding() {
    let h = host(2);
    for (n, ci, hh, ww, co, k, stride, pad) in [
        (1, 3, 28, 42, 5, 14, 14, 0),
        (2, 7, 9, 11, 5, 3, 1, 1),
        (1, 6, 13, 601, 3, 3, 1, 1),
        (1, 5, 10, 13, 4, 3, 2, 1),
        (2, 9, 7, 5, 11, 1, 1, 0),
        (1, 4, 6, 8, 3, 1, 2, 0),
        (1, 2, 5, 5, 2, 5, 1, 2),
    ] {
        let x = rand(n * ci * hh * ww, 30);
        let w = rand(co * ci * k * k, 31);
        let b = rand(co, 32);
        let (xh, xc) = both(&h, &x, &[n, ci, hh, ww]);
        let (wh, wc) = both(&h, &w, &[co, ci, k, k]);
        let (bh, bc) = both(&h, &b, &[co]);
        for bias in [false, true] {
            let got = h
                .conv2d(&xh, &wh, bias.then_some(&bh), stride, pad)
                .unwrap();
            let want = Cpu
                .conv2d(&xc, &wc, bias.then_some(&bc), stride, pad)
                .unwrap();
            check(
                &format!("conv {ci}->{co} k{k} s{stride} p{pad} {hh}x{ww}"),
                &h,
                &got,
                &want,
                1e-5 * ((ci * k * k) as f32).sqrt(),
                1e-5,
            );
        }
    }
    let x = h.upload(&[0.0; 2 * 3 * 4], &[1, 2, 3, 4]).unwrap();
    let w = h.upload(&[0.0; 3 * 5 * 25], &[3, 5, 5, 5]).unwrap();
    assert!(h.conv2d(&x, &w, None, 1, 0).is_err());
}

#[test]
fn conv_transpose2d_matches_the_reference() {
    let h = host(2);
    for (n, ci, hh, ww, co, k) in [(1, 3, 5, 7, 4, 2), (2, 5, 3, 600, 3, 4), (1, 4, 2, 2, 2, 3)] {
        let x = rand(n * ci * hh * ww, 40);
        let w = rand(ci * co * k * k, 41);
        let b = rand(co, 42);
        let (xh, xc) = both(&h, &x, &[n, ci, hh, ww]);
        let (wh, wc) = both(&h, &w, &[ci, co, k, k]);
        let (bh, bc) = both(&h, &b, &[co]);
        let got = h.conv_transpose2d(&xh, &wh, Some(&bh)).unwrap();
        let want = Cpu.conv_transpose2d(&xc, &wc, Some(&bc)).unwrap();
        check(
            &format!("convT {ci}->{co} k{k} {hh}x{ww}"),
            &h,
            &got,
            &want,
            1e-5,
            1e-5,
        );
    }
}

#[test]
fn elementwise_norm_layout_and_reductions() {
    let h = host(3);
    let shape = [3, 7, 45];
    let n: usize = shape.iter().product();
    let x = rand(n, 50);
    let y = rand(n, 51);
    let (xh, xc) = both(&h, &x, &shape);
    let (yh, yc) = both(&h, &y, &shape);
    // Wide enough that GELU's inputs cover both erf branches and the tails.
    let wide: Vec<f32> = x.iter().map(|v| v * 6.0).collect();
    let (wh, wc) = both(&h, &wide, &shape);
    for op in [
        Unary::Gelu,
        Unary::Relu,
        Unary::Silu,
        Unary::Exp,
        Unary::Expp1,
        Unary::InvLog,
    ] {
        let got = h.unary(&wh, op).unwrap();
        let want = Cpu.unary(&wc, op).unwrap();
        check(&format!("{op:?}"), &h, &got, &want, 1e-6, 1e-6);
    }
    for op in [Binary::Add, Binary::Sub, Binary::Mul] {
        let got = h.binary(&xh, &yh, op).unwrap();
        assert_eq!(
            h.download(&got).unwrap(),
            *Cpu.binary(&xc, &yc, op).unwrap().data
        );
    }
    let e = rand(7 * 45, 52);
    let (eh, ec) = both(&h, &e, &[7, 45]);
    assert_eq!(
        h.download(&h.add_broadcast(&xh, &eh).unwrap()).unwrap(),
        *Cpu.add_broadcast(&xc, &ec).unwrap().data
    );
    // Many parallel chunks, none a multiple of the broadcast length.
    let big = rand(7 * 10_001, 57);
    let small = rand(7, 58);
    let (bh, bc) = both(&h, &big, &[10_001, 7]);
    let (sh7, sc7) = both(&h, &small, &[7]);
    assert_eq!(
        h.download(&h.add_broadcast(&bh, &sh7).unwrap()).unwrap(),
        *Cpu.add_broadcast(&bc, &sc7).unwrap().data
    );
    assert_eq!(
        h.download(&h.affine(&xh, -1.5, 0.25).unwrap()).unwrap(),
        *Cpu.affine(&xc, -1.5, 0.25).unwrap().data
    );
    // LayerNorm with and without parameters, on rows wider than one SIMD block plus a tail.
    let lw = rand(45, 53);
    let lb = rand(45, 54);
    let (lwh, lwc) = both(&h, &lw, &[45]);
    let (lbh, lbc) = both(&h, &lb, &[45]);
    let shifted: Vec<f32> = x.iter().map(|v| v * 3.0 + 20.0).collect();
    let (sh, sc) = both(&h, &shifted, &shape);
    for (wp, bp) in [(true, true), (false, false), (true, false)] {
        let got = h
            .layer_norm(&sh, wp.then_some(&lwh), bp.then_some(&lbh), 1e-6)
            .unwrap();
        let want = Cpu
            .layer_norm(&sc, wp.then_some(&lwc), bp.then_some(&lbc), 1e-6)
            .unwrap();
        check("layer_norm", &h, &got, &want, 1e-5, 1e-5);
    }
    let exact = |label: &str, a: &HostTensor, b: &CpuTensor| {
        assert_eq!(a.shape(), b.shape.as_slice(), "{label}");
        assert_eq!(h.download(a).unwrap(), *b.data, "{label}");
    };
    exact(
        "transpose12",
        &h.transpose12(&xh).unwrap(),
        &Cpu.transpose12(&xc).unwrap(),
    );
    exact(
        "narrow1",
        &h.narrow1(&xh, 2, 4).unwrap(),
        &Cpu.narrow1(&xc, 2, 4).unwrap(),
    );
    exact(
        "narrow_last",
        &h.narrow_last(&xh, 5, 31).unwrap(),
        &Cpu.narrow_last(&xc, 5, 31).unwrap(),
    );
    exact(
        "cat1",
        &h.cat1(&[&xh, &yh]).unwrap(),
        &Cpu.cat1(&[&xc, &yc]).unwrap(),
    );
    exact(
        "cat_last",
        &h.cat_last(&[&xh, &yh, &xh]).unwrap(),
        &Cpu.cat_last(&[&xc, &yc, &xc]).unwrap(),
    );
    exact("mean1", &h.mean1(&xh).unwrap(), &Cpu.mean1(&xc).unwrap());
    exact(
        "l2_normalize",
        &h.l2_normalize(&xh).unwrap(),
        &Cpu.l2_normalize(&xc).unwrap(),
    );
    let g = rand(37 * 19, 55);
    let (gh, gc) = both(&h, &g, &[37, 19]);
    check(
        "gram",
        &h,
        &h.gram(&gh).unwrap(),
        &Cpu.gram(&gc).unwrap(),
        1e-5,
        1e-5,
    );
    let img = rand(2 * 3 * 5 * 7, 56);
    let (ih, ic) = both(&h, &img, &[2, 3, 5, 7]);
    for (ho, wo) in [(11, 13), (1, 1), (5, 7), (3, 2)] {
        check(
            &format!("resize {ho}x{wo}"),
            &h,
            &h.resize_bilinear(&ih, ho, wo).unwrap(),
            &Cpu.resize_bilinear(&ic, ho, wo).unwrap(),
            1e-6,
            1e-6,
        );
    }
}

#[test]
fn the_pool_reuses_buffers_across_a_forward_step() {
    let h = host(2);
    let x = h.upload(&rand(64 * 32, 60), &[64, 32]).unwrap();
    let w = h.upload(&rand(48 * 32, 61), &[48, 32]).unwrap();
    drop(h.linear(&x, &w, None, Epilogue::None).unwrap());
    let before = h.memory().reuses;
    drop(h.linear(&x, &w, None, Epilogue::None).unwrap());
    assert!(h.memory().reuses > before, "{:?}", h.memory());
    assert!(h.memory().peak_live_bytes >= (64 * 32 + 48 * 32 + 64 * 48) * 4);
}

/// AMX tests run where the CPU has the tiles; elsewhere they say so and check only the refusal.
fn amx_host(matmul: MatmulPrecision) -> Option<Host> {
    if !amx::available() {
        eprintln!("SKIP: this CPU (or OS) offers no AMX bf16 tiles");
        let e = Host::new(HostOptions {
            matmul,
            ..Default::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("AMX"), "{e}");
        return None;
    }
    Some(host_with(2, matmul))
}

/// `Σ_k |x|·|w|` per output: what a product's rounding errors scale with.
fn magnitude(x: &[f32], w: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let abs = |v: &[f32]| v.iter().map(|a| a.abs()).collect::<Vec<_>>();
    let (xa, wa) = (abs(x), abs(w));
    Cpu.linear(
        &Cpu.upload(&xa, &[m, k]).unwrap(),
        &Cpu.upload(&wa, &[n, k]).unwrap(),
        None,
        Epilogue::None,
    )
    .unwrap()
    .data
    .to_vec()
}

/// Worst `|got − want| / (rel·S + abs)` over the outputs; panics past 1.
fn within_scaled(label: &str, got: &[f32], want: &[f32], s: &[f32], rel: f32, abs: f32) -> f32 {
    let mut worst = 0f32;
    for i in 0..want.len() {
        let bound = rel * s[i] + abs;
        let e = (got[i] - want[i]).abs();
        assert!(
            e <= bound,
            "{label}: element {i}: {} vs {} (|diff| {e} > {bound})",
            got[i],
            want[i]
        );
        worst = worst.max(e / bound);
    }
    worst
}

#[test]
fn amx_linear_every_epilogue_on_odd_shapes() {
    let Some(h3) = amx_host(MatmulPrecision::Bf16x3) else {
        return;
    };
    let h1 = amx_host(MatmulPrecision::Bf16).unwrap();
    // Odd sizes on every axis, and past one task (128 rows × 512 columns) and one slab (256 k).
    for (m, k, n) in [
        (33, 45, 70),
        (67, 300, 515),
        (130, 1, 33),
        (200, 531, 1100),
        (32, 32, 32),
    ] {
        let x = rand(m * k, 11);
        let w = rand(n * k, 12);
        let b = rand(n, 13);
        let r = rand(m * n, 14);
        let g = rand(n, 15);
        let s = magnitude(&x, &w, m, k, n);
        let (xc, wc, bc, rc, gc) = (
            Cpu.upload(&x, &[m, k]).unwrap(),
            Cpu.upload(&w, &[n, k]).unwrap(),
            Cpu.upload(&b, &[n]).unwrap(),
            Cpu.upload(&r, &[m, n]).unwrap(),
            Cpu.upload(&g, &[n]).unwrap(),
        );
        let mut worst_err = [0f32; 2];
        for (hi, h) in [&h3, &h1].into_iter().enumerate() {
            // bf16x3 drops terms below 2⁻¹⁶ of each product; bf16 rounds both factors to 8 bits.
            let rel = if hi == 0 {
                2f32.powi(-15)
            } else {
                2f32.powi(-7)
            };
            let xh = h.upload(&x, &[m, k]).unwrap();
            let wh = h.upload_weight(&w, &[n, k]).unwrap();
            let bh = h.upload(&b, &[n]).unwrap();
            let rh = h.upload(&r, &[m, n]).unwrap();
            let gh = h.upload(&g, &[n]).unwrap();
            let cases: [(&str, Epilogue<HostTensor>, Epilogue<CpuTensor>); 3] = [
                ("gelu", Epilogue::Gelu, Epilogue::Gelu),
                ("none", Epilogue::None, Epilogue::None),
                (
                    "layerscale",
                    Epilogue::Residual {
                        residual: &rh,
                        gamma: Some(&gh),
                    },
                    Epilogue::Residual {
                        residual: &rc,
                        gamma: Some(&gc),
                    },
                ),
            ];
            for (name, eh, ec) in cases {
                let got = h
                    .download(&h.linear(&xh, &wh, Some(&bh), eh).unwrap())
                    .unwrap();
                let want = Cpu.linear(&xc, &wc, Some(&bc), ec).unwrap().data.to_vec();
                let label = format!("{} linear {m}x{k}x{n} {name}", h.matmul_precision().name());
                // GELU's slope stays below 1.13; |γ| ≤ 1.
                within_scaled(&label, &got, &want, &s, 1.2 * rel, 1e-6 * (k as f32).sqrt());
                let e = got
                    .iter()
                    .zip(&want)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0f32, f32::max);
                worst_err[hi] = worst_err[hi].max(e);
            }
        }
        // The split must buy its precision: bf16x3 far closer than bf16 alone.
        if k >= 32 {
            assert!(
                worst_err[0] * 30.0 < worst_err[1],
                "{m}x{k}x{n}: bf16x3 worst {} vs bf16 {}",
                worst_err[0],
                worst_err[1]
            );
        }
    }
}

#[test]
fn amx_weights_mapped_bf16_f16_and_few_rows() {
    let Some(h) = amx_host(MatmulPrecision::Bf16x3) else {
        return;
    };
    let (m, k, n) = (45, 77, 70);
    let x = rand(m * k, 21);
    let w = rand(n * k, 22);
    for dtype in [WeightDType::Bf16, WeightDType::F16, WeightDType::F32] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.bin");
        let (bytes, rounded): (Vec<u8>, Vec<f32>) = match dtype {
            WeightDType::F32 => (w.iter().flat_map(|v| v.to_le_bytes()).collect(), w.clone()),
            WeightDType::Bf16 => {
                let b: Vec<half::bf16> = w.iter().map(|&v| half::bf16::from_f32(v)).collect();
                (
                    b.iter().flat_map(|v| v.to_bits().to_le_bytes()).collect(),
                    b.iter().map(|v| v.to_f32()).collect(),
                )
            }
            WeightDType::F16 => {
                let b: Vec<half::f16> = w.iter().map(|&v| half::f16::from_f32(v)).collect();
                (
                    b.iter().flat_map(|v| v.to_bits().to_le_bytes()).collect(),
                    b.iter().map(|v| v.to_f32()).collect(),
                )
            }
        };
        std::fs::write(&path, &bytes).unwrap();
        let map =
            Arc::new(unsafe { memmap2::Mmap::map(&std::fs::File::open(&path).unwrap()) }.unwrap());
        let mapped = MappedWeight {
            map: &map,
            start: 0,
            end: bytes.len(),
            dtype,
        };
        let wh = h.upload_mapped_weight(&mapped, &[n, k]).unwrap();
        let want = Cpu
            .linear(
                &Cpu.upload(&x, &[m, k]).unwrap(),
                &Cpu.upload(&rounded, &[n, k]).unwrap(),
                None,
                Epilogue::None,
            )
            .unwrap()
            .data
            .to_vec();
        let s = magnitude(&x, &rounded, m, k, n);
        let before = h.memory().live_bytes;
        let got = h
            .download(
                &h.linear(&h.upload(&x, &[m, k]).unwrap(), &wh, None, Epilogue::None)
                    .unwrap(),
            )
            .unwrap();
        let label = format!("mapped {dtype:?}");
        within_scaled(
            &label,
            &got,
            &want,
            &s,
            2f32.powi(-15),
            1e-6 * (k as f32).sqrt(),
        );
        let packed = wh.packed.as_ref().unwrap().get().is_some();
        // f16 weights keep their footprint on the f32 route; bf16 and f32 ones are packed
        // (bf16 without low halves: exact), and the packed bytes are counted.
        assert_eq!(packed, dtype != WeightDType::F16, "{label}: packed");
        if packed {
            let lines = n.div_ceil(32) * k.div_ceil(32) * 32;
            let halves = if dtype == WeightDType::Bf16 { 1 } else { 2 };
            assert!(
                h.memory().live_bytes >= before + (64 * lines * halves) as u64,
                "{label}: counted"
            );
        } else {
            close(&label, &got, &want, 2e-5, 1e-5);
        }
        // The f32 values are still there after packing (the mapped pages come back from the file).
        assert_eq!(
            h.download(&wh).unwrap(),
            rounded,
            "{label}: values after packing"
        );
    }
    // An uploaded f32 matrix is held only as tiles; its values read back within 2⁻¹⁷.
    let wh = h.upload_weight(&w, &[n, k]).unwrap();
    assert_eq!(wh.storage_kind(), "f32 (AMX tiles)");
    let back = h.download(&wh).unwrap();
    for (i, (&b, &v)) in back.iter().zip(&w).enumerate() {
        assert!(
            (b - v).abs() <= v.abs() * 2f32.powi(-17),
            "value {i}: {b} vs {v}"
        );
    }
    // Fewer rows than a tile pair still take the tiles (there is no f32 copy).
    let x1 = &x[..5 * k];
    let got = h
        .download(
            &h.linear(&h.upload(x1, &[5, k]).unwrap(), &wh, None, Epilogue::None)
                .unwrap(),
        )
        .unwrap();
    let want = Cpu
        .linear(
            &Cpu.upload(x1, &[5, k]).unwrap(),
            &Cpu.upload(&w, &[n, k]).unwrap(),
            None,
            Epilogue::None,
        )
        .unwrap()
        .data
        .to_vec();
    let s = magnitude(x1, &w, 5, k, n);
    within_scaled(
        "5 rows",
        &got,
        &want,
        &s,
        2f32.powi(-16),
        2e-6 * (k as f32).sqrt(),
    );
}

#[test]
fn amx_conv2d_kernels_strides_and_padding() {
    let Some(h3) = amx_host(MatmulPrecision::Bf16x3) else {
        return;
    };
    let h1 = amx_host(MatmulPrecision::Bf16).unwrap();
    // Odd channel counts (tile rows), blocks of output rows that do not fill a tile, the 1×1
    // route that reads the input in place, strides and padding.
    for (n, ci, hh, ww, co, k, stride, pad) in [
        (2, 7, 9, 11, 5, 3, 1, 1),
        (1, 6, 13, 601, 35, 3, 1, 1),
        (1, 5, 10, 13, 4, 3, 2, 1),
        (2, 40, 7, 75, 33, 1, 1, 0),
        (1, 4, 6, 8, 3, 1, 2, 0),
        (1, 3, 28, 42, 5, 14, 14, 0),
    ] {
        let x = rand(n * ci * hh * ww, 40);
        let w = rand(co * ci * k * k, 41);
        let b = rand(co, 42);
        let abs = |v: &[f32]| v.iter().map(|a| a.abs()).collect::<Vec<_>>();
        let s = Cpu
            .conv2d(
                &Cpu.upload(&abs(&x), &[n, ci, hh, ww]).unwrap(),
                &Cpu.upload(&abs(&w), &[co, ci, k, k]).unwrap(),
                None,
                stride,
                pad,
            )
            .unwrap()
            .data
            .to_vec();
        let want = Cpu
            .conv2d(
                &Cpu.upload(&x, &[n, ci, hh, ww]).unwrap(),
                &Cpu.upload(&w, &[co, ci, k, k]).unwrap(),
                Some(&Cpu.upload(&b, &[co]).unwrap()),
                stride,
                pad,
            )
            .unwrap()
            .data
            .to_vec();
        for (h, rel) in [(&h3, 2f32.powi(-15)), (&h1, 2f32.powi(-7))] {
            let wh = h.upload_weight(&w, &[co, ci, k, k]).unwrap();
            let got = h
                .conv2d(
                    &h.upload(&x, &[n, ci, hh, ww]).unwrap(),
                    &wh,
                    Some(&h.upload(&b, &[co]).unwrap()),
                    stride,
                    pad,
                )
                .unwrap();
            assert!(
                wh.packed.as_ref().unwrap().get().is_some(),
                "conv weight packed"
            );
            let label = format!(
                "{} conv {ci}->{co} k{k} s{stride} p{pad} {hh}x{ww}",
                h.matmul_precision().name()
            );
            let got = h.download(&got).unwrap();
            within_scaled(
                &label,
                &got,
                &want,
                &s,
                rel,
                1e-6 * ((ci * k * k) as f32).sqrt(),
            );
            // Each image alone gives the same bits as within the batch: frames batched
            // differently must not change a result.
            let per = co * got.len() / (n * co);
            for img in 0..n {
                let xi = &x[img * ci * hh * ww..(img + 1) * ci * hh * ww];
                let alone = h
                    .conv2d(
                        &h.upload(xi, &[1, ci, hh, ww]).unwrap(),
                        &wh,
                        Some(&h.upload(&b, &[co]).unwrap()),
                        stride,
                        pad,
                    )
                    .unwrap();
                let alone = h.download(&alone).unwrap();
                assert!(
                    alone == got[img * per..(img + 1) * per],
                    "{label}: image {img} alone differs from the batch"
                );
            }
        }
    }
}
