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
    /// Describe a VGGT checkpoint and check it against the VGGT-1B layout.
    Inspect(cli::inspect::Args),
    /// Run VGGT on a batch of frames.
    Infer(cli::infer::Args),
    /// Load and preprocess images exactly as the official code does.
    Preprocess(cli::preprocess::Args),
    /// Split frames into diversity-aware chunks.
    Partition(cli::partition::Args),
    /// DA-VGGT over a folder of photos: cameras, depth, points, exports.
    Reconstruct(cli::reconstruct::Args),
    /// Benchmarks (kernels, model stages, partitioner).
    Bench(cli::bench::Args),
    /// Run the tiny VGGT fixture on this device and compare every output with the official one.
    Selftest(cli::selftest::Args),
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
    #[cfg(unix)]
    clean_up_on_interrupt();
    let result = match cli.command {
        Command::Info(a) => cli::info::run(a),
        Command::Inspect(a) => cli::inspect::run(a),
        Command::Infer(a) => cli::infer::run(a),
        Command::Preprocess(a) => cli::preprocess::run(a),
        Command::Partition(a) => cli::partition::run(a),
        Command::Reconstruct(a) => cli::reconstruct::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Selftest(a) => cli::selftest::run(a),
    };
    result.map_err(with_memory_advice)
}

/// SIGINT and SIGTERM remove what the run is writing (staging folders, temporary files, the
/// output's lock) and exit with the shell's code for the signal (130, 143). A SIGKILL cannot be
/// caught: the next run to the same output reclaims what it left.
#[cfg(unix)]
fn clean_up_on_interrupt() {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
        return;
    };
    std::thread::spawn(move || {
        if let Some(sig) = signals.forever().next() {
            davggt::io::atomic::remove_in_progress();
            eprintln!("interrupted: its temporary files and staging folders were removed");
            std::process::exit(128 + sig);
        }
    });
}

/// The library's out-of-memory error names the budget; the flags that set and avoid it are the
/// CLI's to name.
fn with_memory_advice(e: anyhow::Error) -> anyhow::Error {
    use davggt::gpu::GpuError;
    let is_oom = |g: Option<&GpuError>| matches!(g, Some(GpuError::OutOfMemory { .. }));
    let oom = e.chain().any(|c| {
        is_oom(c.downcast_ref::<GpuError>())
            || is_oom(
                c.downcast_ref::<davggt::ops::OpError>()
                    .and_then(|o| o.device_error())
                    .and_then(|d| d.downcast_ref::<GpuError>()),
            )
    });
    if oom {
        e.context(
            "davggt's GPU memory budget (--gpu-memory / DAVGGT_GPU_MEMORY) was exceeded; a \
             chunked run (--partition da with a smaller --chunk-size) bounds memory by the chunk",
        )
    } else {
        e
    }
}
