//! `davggt bench model [--device auto|gpu|cpu] [--threads N] [--f16-weights]`:
//! [`davggt::bench::model`], VGGT-1B with seeded random weights, stage by stage.
//!
//! Environment: `DAVGGT_BENCH_FRAMES` (comma list, default `1`; e.g. `1,4`),
//! `DAVGGT_BENCH_SIZE=HxW` (default `392x518`),
//! `DAVGGT_BENCH_REPEAT=N` (each frame count N times: the first run pays the first touch of
//! fresh buffers, later ones show the steady state of a long reconstruction),
//! `DAVGGT_BENCH_TRACK=N` (VGGT-1B's track head too, random weights, on an even grid of N
//! query points: its feature extractor and its tracker as two more stages),
//! `DAVGGT_BENCH_F16=1` (same as `--f16-weights`), `DAVGGT_BENCH_REFERENCE=1` (the plain-loop
//! reference backend), `DAVGGT_PROFILE=1` (GPU: a per-kernel time table after each stage;
//! every launch then waits for the previous one, so stage times grow a little).

use anyhow::Result;
use davggt::bench::model::{self, ModelOptions};

use super::device::{Device, DeviceArgs};

pub fn run(device: &DeviceArgs) -> Result<()> {
    let opts = ModelOptions::from_vars(|k| std::env::var(k).ok())?;
    let flag = |k: &str| std::env::var(k).is_ok_and(|v| v == "1");
    if flag("DAVGGT_BENCH_REFERENCE") {
        return model::reference(&opts);
    }
    let mut device = device.clone();
    device.f16_weights |= flag("DAVGGT_BENCH_F16");
    match device.open()? {
        Device::Gpu(g) => model::gpu(&g, &opts),
        Device::Cpu(host) => model::host(&host, &opts),
    }
}
