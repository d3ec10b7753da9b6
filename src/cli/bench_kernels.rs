//! `davggt bench kernels`: [`davggt::bench::kernels`] on the default adapter, or with
//! `--device cpu` (or `auto` on a machine without a GPU) [`davggt::bench::host`], the native CPU
//! backend's ops. `DAVGGT_BENCH_QUICK=1` skips the largest attention (10,410 tokens: minutes on
//! lavapipe); `DAVGGT_BENCH_ONLY=linear,conv` runs only those sections (`linear`, `attention`,
//! `conv`, `tracking`, `transfers`, `sgemm`).

use davggt::bench::kernels::KernelOptions;

use super::device::{DeviceArgs, DeviceKind};

pub fn run(device: &DeviceArgs) -> anyhow::Result<()> {
    if device.kind() == DeviceKind::Cpu {
        return davggt::bench::host::run(&device.host()?);
    }
    let quick = std::env::var("DAVGGT_BENCH_QUICK").is_ok_and(|v| !v.is_empty() && v != "0");
    let only = std::env::var("DAVGGT_BENCH_ONLY")
        .map(|v| {
            v.split(',')
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .collect()
        })
        .unwrap_or_default();
    davggt::bench::kernels::run(&KernelOptions {
        quick,
        only,
        gpu: super::device::gpu_options(None)?,
    })
}
