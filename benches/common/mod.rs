//! The backend a bench runs on. A bench has no command line, so this is what `--device auto`
//! picks: the WGSL kernels on a real GPU adapter, the native CPU backend when the only adapter is
//! a software renderer (which runs the same work slower) or there is none.

use davggt::gpu::is_software_adapter;
use davggt::ops::host::{Host, HostOptions};
use davggt::{Gpu, GpuOptions};

/// The headless GPU, unless its adapter is a software renderer.
pub fn real_gpu() -> Option<Gpu> {
    Gpu::new_headless(GpuOptions::default())
        .ok()
        .filter(|g| !is_software_adapter(&g.info))
}

/// The native CPU backend on every core; `DAVGGT_PROFILE=1` adds up time per op, as in the CLI.
pub fn host(weights_f16: bool) -> anyhow::Result<Host> {
    Ok(Host::new(HostOptions {
        weights_f16,
        profile: std::env::var("DAVGGT_PROFILE").is_ok_and(|v| v == "1"),
        ..Default::default()
    })?)
}
