#[derive(clap::Args)]
pub struct Args {
    /// What to benchmark.
    #[arg(value_enum)]
    what: What,
    #[command(flatten)]
    device: super::device::DeviceArgs,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum What {
    /// GFLOP/s per kernel at VGGT shapes, upload/download GB/s.
    Kernels,
    /// Seconds, GFLOP/s and peak GPU bytes per VGGT stage.
    Model,
    /// Partition time and objective per method.
    Partition,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    match a.what {
        What::Kernels => super::bench_kernels::run(&a.device),
        What::Model => super::bench_model::run(&a.device),
        What::Partition => super::bench_partition::run(),
    }
}
