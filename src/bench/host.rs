//! `davggt bench kernels --device cpu`: GFLOP/s of the native CPU backend's ops at VGGT shapes,
//! with the plain `matrixmultiply` sgemm (the reference backend's) beside them in the same run.

use std::time::Instant;

use super::rand;
use crate::ops::host::{Host, HostOptions};
use crate::ops::{Backend, Epilogue, QkNorm, Rope};

/// Best of three after a warm-up run (the warm-up pays the first touch of pooled buffers).
fn best(mut f: impl FnMut()) -> f64 {
    f();
    (0..3)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn line(what: &str, secs: f64, flop: f64) {
    println!(
        "  {what:<46} {secs:>8.4} s {:>8.1} GFLOP/s",
        flop / 1e9 / secs
    );
}

/// The ops on `host`, the linears also with f16 weights on a second backend of as many threads.
pub fn run(host: &Host) -> anyhow::Result<()> {
    println!("backend: {}", host.name());
    let shapes: Vec<(usize, usize, usize)> = [1041usize, 4164]
        .iter()
        .flat_map(|&m| [(m, 1024, 3072), (m, 1024, 4096), (m, 4096, 1024)])
        .collect();
    let h16 = Host::new(HostOptions {
        threads: Some(host.threads()),
        weights_f16: true,
        ..Default::default()
    })?;
    println!("linear  Y = X·Wᵀ + b (then the reference sgemm, matrixmultiply, same shape)");
    for &(m, k, n) in &shapes {
        let (xs, ws, bs) = (rand(m * k, 1), rand(n * k, 2), rand(n, 3));
        for (label, b) in [("f32 weights", host), ("f16 weights", &h16)] {
            let x = b.upload(&xs, &[m, k])?;
            let w = b.upload_weight(&ws, &[n, k])?;
            let bias = b.upload(&bs, &[n])?;
            let secs = best(|| {
                b.linear(&x, &w, Some(&bias), Epilogue::None)
                    .expect("linear");
            });
            line(
                &format!("linear {label} {m:>5} x {k:>4} -> {n:>4}"),
                secs,
                2.0 * (m * k * n) as f64,
            );
        }
        let secs = best(|| {
            let _ = crate::ops::cpu::matmul_nt(&xs, &ws, m, k, n);
        });
        line(
            &format!("sgemm (matrixmultiply) {m:>5} x {k:>4} -> {n:>4}"),
            secs,
            2.0 * (m * k * n) as f64,
        );
    }
    for m in [1usize, 4, 32] {
        let (k, n) = (1024, 4096);
        let x = host.upload(&rand(m * k, 4), &[m, k])?;
        let w = host.upload_weight(&rand(n * k, 5), &[n, k])?;
        let secs = best(|| {
            host.linear(&x, &w, None, Epilogue::Gelu).expect("linear");
        });
        line(
            &format!("linear few rows {m:>5} x {k:>4} -> {n:>4} + GELU"),
            secs,
            2.0 * (m * k * n) as f64,
        );
    }
    println!("attention  16 heads × 64, qk-norm + RoPE (blocked online softmax)");
    let (heads, d) = (16usize, 64usize);
    let c = heads * d;
    let p: Vec<_> = (0..4)
        .map(|i| host.upload(&rand(d, 10 + i), &[d]))
        .collect::<Result<_, _>>()?;
    for (frames, l) in [(1usize, 1041usize), (1, 4164), (8, 1041)] {
        let qkv = host.upload(&rand(frames * l * 3 * c, 9), &[frames, l, 3 * c])?;
        let rope = Rope {
            positions: (0..l as u32).map(|i| [i / 37, i % 37]).collect(),
            base: 100.0,
        };
        let secs = best(|| {
            host.attention(
                &qkv,
                heads,
                Some(QkNorm {
                    q_weight: &p[0],
                    q_bias: &p[1],
                    k_weight: &p[2],
                    k_bias: &p[3],
                    eps: 1e-5,
                }),
                Some(&rope),
            )
            .expect("attention");
        });
        line(
            &format!("attention {frames} x L = {l}"),
            secs,
            4.0 * (frames * l * l * c) as f64,
        );
    }
    println!("conv  (the DPT heads' shapes)");
    for (ci, co, k, hh, ww) in super::DPT_CONVS {
        let x = host.upload(&rand(ci * hh * ww, 20), &[1, ci, hh, ww])?;
        let w = host.upload_weight(&rand(co * ci * k * k, 21), &[co, ci, k, k])?;
        let b = host.upload(&rand(co, 22), &[co])?;
        let secs = best(|| {
            host.conv2d(&x, &w, Some(&b), 1, k / 2).expect("conv");
        });
        line(
            &format!("conv2d {k}x{k} {ci}->{co} at {hh}x{ww}"),
            secs,
            2.0 * (ci * co * k * k * hh * ww) as f64,
        );
    }
    let x = host.upload(&rand(256 * 28 * 37, 23), &[1, 256, 28, 37])?;
    let w = host.upload_weight(&rand(256 * 256 * 16, 24), &[256, 256, 4, 4])?;
    let secs = best(|| {
        host.conv_transpose2d(&x, &w, None).expect("convT");
    });
    line(
        "conv_transpose2d ×4 256->256 from 28x37",
        secs,
        2.0 * (256 * 256 * 16 * 28 * 37) as f64,
    );
    Ok(())
}
