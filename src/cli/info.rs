use davggt::{Gpu, GpuOptions};

#[derive(clap::Args)]
pub struct Args {
    /// Adapter to pick (substring of name or backend); default: $DAVGGT_ADAPTER or wgpu's choice.
    #[arg(long)]
    adapter: Option<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let gpu = Gpu::new_headless(GpuOptions {
        adapter: a.adapter,
        ..Default::default()
    })?;
    print!("{}", gpu.describe());
    Ok(())
}
