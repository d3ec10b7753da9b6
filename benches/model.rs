//! `cargo bench --bench model`: the code of `davggt bench model`, one frame at 518×392 unless the
//! same variables say otherwise: `DAVGGT_BENCH_FRAMES`, `DAVGGT_BENCH_SIZE`,
//! `DAVGGT_BENCH_REPEAT`, `DAVGGT_BENCH_TRACK`, `DAVGGT_BENCH_F16`, `DAVGGT_BENCH_REFERENCE`.

mod common;

use anyhow::Result;
use davggt::bench::model::{self, ModelOptions};

fn main() -> Result<()> {
    let opts = ModelOptions::from_vars(|k| std::env::var(k).ok())?;
    let flag = |k: &str| std::env::var(k).is_ok_and(|v| v == "1");
    if flag("DAVGGT_BENCH_REFERENCE") {
        return model::reference(&opts);
    }
    let f16 = flag("DAVGGT_BENCH_F16");
    match common::real_gpu() {
        Some(g) => {
            if f16 && !g.set_weights_f16(true) {
                eprintln!("note: this device has no f16 support; weights stay f32");
            }
            model::gpu(&g, &opts)
        }
        None => model::host(&common::host(f16)?, &opts),
    }
}
