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

pub fn run(a: Args) -> anyhow::Result<()> {
    let (kind, why) = auto_choice();
    let kind = match kind {
        DeviceKind::Cpu => "cpu",
        _ => "gpu",
    };
    println!("--device auto: {kind} ({why})");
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
