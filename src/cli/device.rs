//! `--device auto|gpu|cpu` and the options that go with it, shared by every command that runs
//! the model.

use anyhow::Result;
use davggt::gpu::{is_software_adapter, list_adapters};
use davggt::ops::host::{Host, HostOptions, MatmulPrecision};
use davggt::{Gpu, GpuOptions};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceKind {
    /// A real GPU adapter when there is one, else the native CPU backend.
    Auto,
    /// The WGSL kernels on any adapter, software renderers (lavapipe) included.
    Gpu,
    /// The native CPU backend.
    Cpu,
}

/// `--cpu-matmul`: how the CPU backend multiplies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CpuMatmul {
    /// bf16x3 on AMX tiles where the CPU has them, else f32.
    Auto,
    /// f32 fused multiply-adds.
    F32,
    /// AMX tiles, f32 split into two bf16 and three products summed (about 16 significant
    /// bits per product).
    Bf16x3,
    /// AMX tiles on bf16-rounded values (the precision of bf16 autocast on GPUs).
    Bf16,
}

impl From<CpuMatmul> for MatmulPrecision {
    fn from(m: CpuMatmul) -> MatmulPrecision {
        match m {
            CpuMatmul::Auto => MatmulPrecision::Auto,
            CpuMatmul::F32 => MatmulPrecision::F32,
            CpuMatmul::Bf16x3 => MatmulPrecision::Bf16x3,
            CpuMatmul::Bf16 => MatmulPrecision::Bf16,
        }
    }
}

#[derive(clap::Args, Clone, Debug)]
pub struct DeviceArgs {
    /// Where the model runs. `auto` takes a real GPU adapter when there is one and the native
    /// CPU backend when the only adapters are software renderers (llvmpipe, SwiftShader, WARP)
    /// or there is none; `gpu` runs the WGSL kernels on any adapter; `cpu` the CPU backend.
    #[arg(long, value_enum, default_value_t = DeviceKind::Auto)]
    pub device: DeviceKind,
    /// Threads of the CPU backend (default: every core).
    #[arg(long, value_name = "N")]
    pub threads: Option<usize>,
    /// How the CPU backend's Linear layers multiply (default $DAVGGT_CPU_MATMUL, else auto).
    #[arg(long, value_enum, value_name = "MODE", env = "DAVGGT_CPU_MATMUL", default_value_t = CpuMatmul::Auto)]
    pub cpu_matmul: CpuMatmul,
    /// Keep weights in f16 (on the GPU where supported; on the CPU f32 weights are stored as
    /// f16, f16/bf16 checkpoints are used as they are), computing in f32.
    #[arg(long)]
    pub f16_weights: bool,
    /// Cap davggt's GPU memory (e.g. `6GiB`; default $DAVGGT_GPU_MEMORY, else none): past it
    /// the run stops with a clear error, as a device of that size would.
    #[arg(long, value_name = "SIZE")]
    pub gpu_memory: Option<String>,
    /// The adapter at this index of `list_adapters` (set by `--devices`, not a flag).
    #[arg(skip)]
    pub adapter_index: Option<usize>,
}

/// The backend a command runs on (one per process, so the size difference is no concern).
#[allow(clippy::large_enum_variant)]
pub enum Device {
    Gpu(Gpu),
    Cpu(Host),
}

/// `DAVGGT_ADAPTER`: the adapter to pick (a substring of its name or backend).
pub fn adapter_from_env() -> Option<String> {
    std::env::var("DAVGGT_ADAPTER")
        .ok()
        .filter(|s| !s.is_empty())
}

/// `DAVGGT_PROFILE=1`: a per-kernel (GPU) or per-op (CPU) time table.
pub fn profile_from_env() -> bool {
    std::env::var("DAVGGT_PROFILE").is_ok_and(|v| v == "1")
}

/// The GPU options the environment asks for: `DAVGGT_ADAPTER`, `DAVGGT_GPU_MEMORY` (when
/// `--gpu-memory` is not given) and `DAVGGT_PROFILE`.
pub fn gpu_options(gpu_memory: Option<&str>) -> Result<GpuOptions> {
    let (flag, value) = match gpu_memory {
        Some(v) => ("--gpu-memory", Some(v.to_string())),
        None => (
            "DAVGGT_GPU_MEMORY",
            std::env::var("DAVGGT_GPU_MEMORY")
                .ok()
                .filter(|v| !v.trim().is_empty()),
        ),
    };
    let memory_budget = value
        .as_deref()
        .map(davggt::gpu::parse_bytes)
        .transpose()
        .map_err(|e| anyhow::anyhow!("{flag}: {e}"))?;
    if memory_budget == Some(0) {
        anyhow::bail!("{flag} 0 would allow no GPU memory at all; leave it out for no limit");
    }
    Ok(GpuOptions {
        adapter: adapter_from_env(),
        memory_budget,
        profile: profile_from_env(),
        ..Default::default()
    })
}

/// What `--device auto` resolves to on this machine, and why.
pub fn auto_choice() -> (DeviceKind, String) {
    let wanted = adapter_from_env().map(|s| s.to_lowercase());
    let adapters: Vec<_> = list_adapters()
        .into_iter()
        .filter(|i| {
            wanted.as_ref().is_none_or(|w| {
                format!("{} ({:?})", i.name, i.backend)
                    .to_lowercase()
                    .contains(w)
            })
        })
        .collect();
    let names = |v: &[&wgpu::AdapterInfo]| {
        v.iter()
            .map(|i| format!("{} ({:?})", i.name, i.backend))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let (soft, real): (Vec<_>, Vec<_>) = adapters.iter().partition(|i| is_software_adapter(i));
    if !real.is_empty() {
        return (
            DeviceKind::Gpu,
            format!("a GPU adapter is present: {}", names(&real)),
        );
    }
    if soft.is_empty() {
        return (
            DeviceKind::Cpu,
            "no GPU adapter found: the native CPU backend".into(),
        );
    }
    (
        DeviceKind::Cpu,
        format!(
            "the only adapters are software renderers on the CPU ({}); the native CPU backend \
             does the same work faster (--device gpu forces the WGSL kernels on them)",
            names(&soft)
        ),
    )
}

impl DeviceArgs {
    /// `auto` resolved.
    pub fn kind(&self) -> DeviceKind {
        match self.device {
            DeviceKind::Auto => auto_choice().0,
            k => k,
        }
    }

    pub fn open(&self) -> Result<Device> {
        Ok(match self.kind() {
            DeviceKind::Cpu => {
                if self.gpu_memory.is_some() {
                    eprintln!("note: --gpu-memory applies to the GPU; the CPU backend ignores it");
                }
                Device::Cpu(self.host()?)
            }
            _ => Device::Gpu(self.gpu()?),
        })
    }

    pub fn host(&self) -> Result<Host> {
        if self.threads == Some(0) {
            anyhow::bail!("--threads must be at least 1");
        }
        Ok(Host::new(HostOptions {
            threads: self.threads,
            weights_f16: self.f16_weights,
            pool_bytes: None,
            profile: profile_from_env(),
            matmul: self.cpu_matmul.into(),
        })?)
    }

    /// The headless GPU, with f16 weight storage when asked and supported.
    pub fn gpu(&self) -> Result<Gpu> {
        let mut opts = gpu_options(self.gpu_memory.as_deref())?;
        opts.adapter_index = self.adapter_index;
        let gpu = Gpu::new_headless(opts)?;
        if self.f16_weights && !gpu.set_weights_f16(true) {
            eprintln!("note: this device has no f16 support; weights stay f32");
        }
        Ok(gpu)
    }
}
