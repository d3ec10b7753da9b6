//! `cargo bench --bench kernels`: the code of `davggt bench kernels`, quick unless
//! `DAVGGT_BENCH_QUICK=0` (the largest attention takes minutes on a software renderer).

mod common;

use davggt::bench::kernels::KernelOptions;

fn main() -> anyhow::Result<()> {
    let quick = std::env::var("DAVGGT_BENCH_QUICK").map_or(true, |v| !v.is_empty() && v != "0");
    if common::real_gpu().is_some() {
        davggt::bench::kernels::run(&KernelOptions {
            quick,
            ..Default::default()
        })
    } else {
        davggt::bench::host::run(&common::host(false)?)
    }
}
