//! One module per subcommand: its clap arguments and its `run`.

pub mod args;
pub mod bench;
pub mod bench_kernels;
pub mod bench_model;
pub mod bench_partition;
pub mod chunk_model;
pub mod device;
pub mod hub;
pub mod infer;
pub mod info;
pub mod inspect;
pub mod log_format;
pub mod memory_check;
pub mod merge;
pub mod model_args;
pub mod partition;
pub mod pipeline_args;
pub mod plan;
pub mod preprocess;
pub mod progress;
pub mod reconstruct;
pub mod render;
pub mod results;
pub mod run_chunk;
pub mod selftest;
