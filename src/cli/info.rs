//! `davggt info`: which backend `--device auto` takes and why, the CPU backend, every adapter,
//! and the chosen adapter's limits.

use davggt::Gpu;
use davggt::gpu::{is_software_adapter, list_adapters};
use davggt::ops::Backend;
use davggt::ops::host::{Host, HostOptions};

use super::device::{DeviceKind, auto_choice};

#[derive(clap::Args)]
pub struct Args {
    /// Adapter to pick (substring of name or backend); default: $DAVGGT_ADAPTER or wgpu's choice.
    #[arg(long)]
    adapter: Option<String>,
}

/// The wgpu backends this binary was compiled with, by name.
fn built_backends() -> String {
    let b = wgpu::Instance::enabled_backend_features();
    let names: Vec<&str> = [
        (wgpu::Backends::VULKAN, "vulkan"),
        (wgpu::Backends::METAL, "metal"),
        (wgpu::Backends::DX12, "dx12"),
        (wgpu::Backends::GL, "gl"),
        (wgpu::Backends::BROWSER_WEBGPU, "webgpu"),
    ]
    .into_iter()
    .filter(|(flag, _)| b.contains(*flag))
    .map(|(_, name)| name)
    .collect();
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let (kind, why) = auto_choice();
    let kind = match kind {
        DeviceKind::Cpu => "cpu",
        _ => "gpu",
    };
    println!("--device auto: {kind} ({why})");
    println!("gpu backends built in: {}", built_backends());
    println!("cpu backend: {}", Host::new(HostOptions::default())?.name());
    let adapters = list_adapters();
    if adapters.is_empty() {
        println!("adapters:  none");
    }
    for i in &adapters {
        println!(
            "adapter:   {} ({:?}, {:?}){}",
            i.name,
            i.backend,
            i.device_type,
            if is_software_adapter(i) {
                " — software renderer"
            } else {
                ""
            }
        );
    }
    let mut opts = super::device::gpu_options(None)?;
    if a.adapter.is_some() {
        opts.adapter = a.adapter;
    }
    match Gpu::new_headless(opts) {
        Ok(gpu) => {
            println!("\n--device gpu uses:");
            print!("{}", gpu.describe());
        }
        Err(e) => println!("\n--device gpu: {e}"),
    }
    Ok(())
}
