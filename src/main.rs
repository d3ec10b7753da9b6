use clap::{Parser, Subcommand};

mod cli;

/// davggt: VGGT 3D reconstruction on WGSL kernels, scaled with diversity-aware partitioning.
#[derive(Parser)]
#[command(name = "davggt", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the GPU adapter, backend, driver, features and limits.
    Info(cli::info::Args),
    /// Benchmarks (kernels, model stages, partitioner).
    Bench(cli::bench::Args),
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("DAVGGT_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Bench(a) => cli::bench::run(a),
    }
}
