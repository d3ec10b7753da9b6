//! `davggt bench kernels`: GFLOP/s of the dense kernels at VGGT shapes on the default adapter,
//! next to the CPU's own sgemm (matrixmultiply), plus upload/download GB/s. The native CPU
//! backend's ops are in [`super::host`].

use std::time::Instant;

use super::rand;
use crate::gpu::kernels::attention::{Route, attention_via, route};
use crate::gpu::{AdapterClass, Gpu, GpuOptions, Tensor};
use crate::ops::{Backend, Epilogue};

#[derive(Clone, Debug, Default)]
pub struct KernelOptions {
    /// Skip the largest attention (10,410 tokens: minutes on lavapipe).
    pub quick: bool,
    /// Run only these sections (`linear`, `attention`, `conv`, `tracking`, `transfers`,
    /// `sgemm`); empty
    /// runs all.
    pub only: Vec<String>,
    /// The adapter (and profiling, memory budget) to open.
    pub gpu: GpuOptions,
}

/// Best wall time of `reps` runs of `f` (each ends with a sync), after one warm-up run that
/// also pays the shader JIT.
fn time(gpu: &Gpu, reps: usize, warm: bool, mut f: impl FnMut()) -> anyhow::Result<f64> {
    if warm {
        f();
        gpu.sync()?;
    }
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        f();
        gpu.sync()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}

fn bench_linear(gpu: &Gpu, label: &str, shapes: &[(usize, usize, usize)]) -> anyhow::Result<()> {
    for &(m, k, n) in shapes {
        let x = gpu.upload(&rand(m * k, 1), &[m, k])?;
        let w = gpu.upload_weight(&rand(n * k, 2), &[n, k])?;
        let b = gpu.upload(&rand(n, 3), &[n])?;
        // A warm-up run per shape pays the JIT and the first touch of fresh buffers (page
        // faults dominate a cold run on lavapipe); then the best of three.
        let secs = time(gpu, 3, true, || {
            gpu.linear(&x, &w, Some(&b), Epilogue::None)
                .expect("linear");
        })?;
        let gflop = 2.0 * (m * k * n) as f64 / 1e9;
        println!(
            "  linear {label:<22} {m:>5} x {k:>4} -> {n:>4}: {:>8.3} s {:>7.1} GFLOP/s",
            secs,
            gflop / secs
        );
    }
    Ok(())
}

/// The section names [`KernelOptions::only`] takes.
pub const SECTIONS: &[&str] = &[
    "linear",
    "attention",
    "conv",
    "tracking",
    "transfers",
    "sgemm",
];

/// The kernels on the default headless adapter.
pub fn run(opts: &KernelOptions) -> anyhow::Result<()> {
    let quick = opts.quick;
    for s in &opts.only {
        anyhow::ensure!(
            SECTIONS.contains(&s.as_str()),
            "no benchmark section {s:?} (sections: {})",
            SECTIONS.join(", ")
        );
    }
    let on = |s: &str| opts.only.is_empty() || opts.only.iter().any(|o| o == s);
    let gpu = Gpu::new_headless(opts.gpu.clone())?;
    println!(
        "adapter: {} ({:?}, {:?} kernels)",
        gpu.info.name, gpu.info.backend, gpu.class
    );
    let shapes: Vec<(usize, usize, usize)> = [1041usize, 4164]
        .iter()
        .flat_map(|&m| [(m, 1024, 3072), (m, 1024, 4096), (m, 4096, 1024)])
        .collect();

    if on("linear") {
        println!(
            "linear  Y = X·Wᵀ + b, f32 weights ({:?} variant)",
            gpu.class
        );
        // Few rows: the camera head (m = frames) and small inputs.
        let few: Vec<(usize, usize, usize)> = [1usize, 4, 11, 32, 53, 64, 100, 128]
            .iter()
            .map(|&m| (m, 1024, 4096))
            .collect();
        bench_linear(&gpu, "f32 few rows", &few)?;
        bench_linear(&gpu, "f32", &shapes)?;
        if gpu.set_weights_f16(true) {
            println!("linear, f16 weights");
            bench_linear(&gpu, "f16 weights", &shapes[..3])?;
            gpu.set_weights_f16(false);
        }
        let other = match gpu.class {
            AdapterClass::Cpu => AdapterClass::Gpu,
            AdapterClass::Gpu => AdapterClass::Cpu,
        };
        let g2 = Gpu::new_headless(GpuOptions {
            force_class: Some(other),
            ..opts.gpu.clone()
        })?;
        println!("linear, the other variant ({other:?}) on the same adapter");
        bench_linear(&g2, &format!("{other:?} variant"), &shapes[..1])?;
        drop(g2);
        // The GPU class's simple 64×64-tile kernel beside its register-tiled one.
        let g3 = Gpu::new_headless(GpuOptions {
            force_class: Some(AdapterClass::Gpu),
            simple_gpu_linear: true,
            ..opts.gpu.clone()
        })?;
        println!("linear, the GPU class's 64x64-tile kernel (linear_tiled)");
        let simple: &[(usize, usize, usize)] = match gpu.class {
            AdapterClass::Gpu => &shapes,
            AdapterClass::Cpu => &shapes[..1],
        };
        bench_linear(&g3, "Gpu 64x64 tiles", simple)?;
        drop(g3);
    }
    if on("attention") {
        println!("attention  16 heads x 64, FLOPs = 4·L²·d·heads");
        let lens: &[usize] = if quick {
            &[1041, 4164]
        } else {
            &[1041, 4164, 10410]
        };
        for &l in lens {
            let heads = 16;
            let d = 64;
            let qkv = gpu.upload(&rand(l * 3 * heads * d, 4), &[1, l, 3 * heads * d])?;
            let default = route(&gpu, l);
            let mut routes = vec![default];
            if default != Route::Flash {
                routes.push(Route::Flash);
            }
            for r in routes {
                // The small size warms the pipelines; the big ones run once (minutes on lavapipe).
                let secs = time(&gpu, 1, l == lens[0], || {
                    attention_via(&gpu, &qkv, heads, None, None, r).expect("attention");
                })?;
                // Under DAVGGT_PROFILE=1, where the time went (warm-up and timed run together).
                if let Some(p) = gpu.profile() {
                    gpu.reset_profile();
                    print!("{}", p.report());
                }
                let gflop = 4.0 * (l * l * d * heads) as f64 / 1e9;
                let tag = if r == default { "(default route)" } else { "" };
                println!(
                    "  attention {:<8} L = {l:>5}: {:>8.3} s {:>7.2} GFLOP/s {tag}",
                    format!("{r:?}"),
                    secs,
                    gflop / secs
                );
            }
        }
    }
    if on("conv") {
        bench_conv(&gpu)?;
    }
    if on("tracking") {
        super::tracking::run(&gpu)?;
    }
    if on("transfers") {
        println!("transfers, 256 MiB");
        let n = 64 << 20;
        let host = rand(n, 5);
        let t = Tensor::from_f32(&gpu, &host, &[n])?;
        gpu.sync()?;
        drop(t);
        let t0 = Instant::now();
        let t = Tensor::from_f32(&gpu, &host, &[n])?;
        gpu.sync()?;
        let up = t0.elapsed().as_secs_f64();
        let _ = t.to_vec(&gpu)?;
        let t0 = Instant::now();
        let back = t.to_vec(&gpu)?;
        let down = t0.elapsed().as_secs_f64();
        anyhow::ensure!(back == host, "download differs from upload");
        let gb = (n * 4) as f64 / 1e9;
        println!("  upload   {:>6.2} GB/s", gb / up);
        println!("  download {:>6.2} GB/s", gb / down);
    }
    if on("sgemm") {
        println!("CPU sgemm (matrixmultiply, davggt::ops::cpu::matmul_nt)");
        for &(m, k, n) in &shapes[..3] {
            let a = rand(m * k, 6);
            let b = rand(n * k, 7);
            let _ = crate::ops::cpu::matmul_nt(&a, &b, m, k, n);
            let t0 = Instant::now();
            let _ = crate::ops::cpu::matmul_nt(&a, &b, m, k, n);
            let secs = t0.elapsed().as_secs_f64();
            println!(
                "  sgemm {m:>5} x {k:>4} -> {n:>4}: {:>8.3} s {:>7.1} GFLOP/s",
                secs,
                2.0 * (m * k * n) as f64 / 1e9 / secs
            );
        }
    }
    Ok(())
}

/// The DPT heads' convolutions, the same shapes as the CPU backend's table.
fn bench_conv(gpu: &Gpu) -> anyhow::Result<()> {
    println!("conv  (the DPT heads' shapes)");
    for (ci, co, k, hh, ww) in super::DPT_CONVS {
        let x = gpu.upload(&rand(ci * hh * ww, 20), &[1, ci, hh, ww])?;
        let w = gpu.upload_weight(&rand(co * ci * k * k, 21), &[co, ci, k, k])?;
        let b = gpu.upload(&rand(co, 22), &[co])?;
        let secs = time(gpu, 1, true, || {
            gpu.conv2d(&x, &w, Some(&b), 1, k / 2).expect("conv");
        })?;
        let gflop = 2.0 * (ci * co * k * k * hh * ww) as f64 / 1e9;
        println!(
            "  conv2d {k}x{k} {ci}->{co} at {hh}x{ww}: {secs:>8.3} s {:>7.1} GFLOP/s",
            gflop / secs
        );
    }
    Ok(())
}
