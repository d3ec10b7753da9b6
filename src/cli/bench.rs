#[derive(clap::Args)]
pub struct Args {
    /// What to benchmark.
    #[arg(value_enum)]
    what: What,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum What {
    Kernels,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    match a.what {
        What::Kernels => anyhow::bail!("kernel benchmark not written yet"),
    }
}
