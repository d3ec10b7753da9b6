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
    /// Follow points of the first photo through the others (VGGT's track head).
    Track(cli::track::Args),
    /// Draw a results folder (points and camera frustums) into a PNG, headless.
    Render(cli::render::Args),
    /// Look at a results folder in a window: points, camera frustums, orbit, the view through
    /// each camera, a live confidence filter.
    View(cli::view::Args),
    /// Staged reconstruction, first stage: everything before the other chunks, into a work
    /// directory.
    Plan(cli::plan::Args),
    /// Staged reconstruction: run chunks of a plan (in any order, on any machine).
    RunChunk(cli::run_chunk::Args),
    /// Staged reconstruction, last stage: align and merge the chunks, then export.
    Merge(cli::merge::Args),
    /// Benchmarks (kernels, model stages, partitioner).
    Bench(cli::bench::Args),
    /// Run the tiny VGGT fixture on this device and compare every output with the official one.
    Selftest(cli::selftest::Args),
}

/// Set to 1 for a stack trace under an error's message (`RUST_BACKTRACE` alone does not print
/// one: a user error is a message, not a crash).
const BACKTRACE_ENV: &str = "DAVGGT_BACKTRACE";

fn main() -> std::process::ExitCode {
    let want_trace = std::env::var_os(BACKTRACE_ENV).is_some_and(|v| !v.is_empty() && v != "0");
    if want_trace {
        // SAFETY: first thing in main, before any other thread exists.
        unsafe { std::env::set_var("RUST_LIB_BACKTRACE", "1") };
    }
    if device_select_can_only_complain() {
        // SAFETY: as above, no other thread yet.
        unsafe { std::env::set_var("NODEVICE_SELECT", "1") };
    }
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("DAVGGT_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .event_format(cli::log_format::Plain)
        .init();
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", error_text(&e, want_trace));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Mesa's Vulkan device-select layer (an implicit layer every Mesa install enables) asks the
/// Wayland compositor which GPU is the default, and without a runtime directory prints
/// "error: XDG_RUNTIME_DIR is invalid or not set" (twice per instance) to our stderr. It only
/// reorders adapters, which davggt chooses itself (`--adapter`, `DAVGGT_ADAPTER`), so where it
/// can only complain it is switched off, unless the user set its own variables.
fn device_select_can_only_complain() -> bool {
    let runtime_dir_ok = std::env::var_os("XDG_RUNTIME_DIR")
        .is_some_and(|d| !d.is_empty() && std::path::Path::new(&d).is_dir());
    !runtime_dir_ok
        && std::env::var_os("NODEVICE_SELECT").is_none()
        && std::env::var_os("MESA_VK_DEVICE_SELECT").is_none()
}

/// `error: message` and one `caused by:` line per cause; the trace only when asked for.
fn error_text(e: &anyhow::Error, with_trace: bool) -> String {
    let mut s = format!("error: {e}");
    for cause in e.chain().skip(1) {
        s += &format!("\n  caused by: {cause}");
    }
    if with_trace {
        s += &format!("\n\nstack backtrace:\n{}", e.backtrace());
    }
    s
}

fn run() -> anyhow::Result<()> {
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
        Command::Render(a) => cli::render::run(a),
        Command::View(a) => cli::view::run(a),
        Command::Track(a) => cli::track::run(a),
        Command::Plan(a) => cli::plan::run(a),
        Command::RunChunk(a) => cli::run_chunk::run(a),
        Command::Merge(a) => cli::merge::run(a),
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
