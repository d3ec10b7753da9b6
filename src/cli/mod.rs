//! One module per subcommand: its clap arguments and its `run`.

pub mod args;
pub mod bench;
pub mod bench_kernels;
pub mod bench_model;
pub mod bench_partition;
pub mod device;
pub mod hub;
pub mod infer;
pub mod info;
pub mod inspect;
pub mod log_format;
pub mod model_args;
pub mod partition;
pub mod preprocess;
pub mod progress;
pub mod reconstruct;
pub mod render;
pub mod selftest;
