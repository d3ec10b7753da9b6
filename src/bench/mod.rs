//! The benchmarks behind `davggt bench` and `cargo bench`, so that both run the same code. They
//! print their tables to stdout; what to run is passed in as options (the callers read the
//! `DAVGGT_BENCH_*` variables), so nothing here depends on the environment or the command line.

pub mod host;
pub mod kernels;
pub mod model;
pub mod partition;
pub mod tracking;

/// The DPT heads' convolutions as (in channels, out channels, kernel, height, width): a 3×3
/// and a 1×1 at the first fusion level, the last 3×3 at full resolution.
const DPT_CONVS: [(usize, usize, usize, usize, usize); 3] = [
    (256, 256, 3, 112, 148),
    (256, 256, 1, 112, 148),
    (128, 128, 3, 392, 518),
];

/// Deterministic inputs in [-1, 1) (xorshift), the same on every run and every machine.
fn rand(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Best wall time of `reps` runs of `f` (each ends with a sync), after a warm-up run that also
/// pays the shader JIT.
fn best_of(
    gpu: &crate::gpu::Gpu,
    reps: usize,
    f: &mut dyn FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<f64> {
    f()?;
    gpu.sync()?;
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = std::time::Instant::now();
        f()?;
        gpu.sync()?;
        best = best.min(t.elapsed().as_secs_f64());
    }
    Ok(best)
}
