//! The single integration-test binary: wgpu and the rest are linked once, not once per test file.

mod common;

mod align;
mod authors_pipeline;
mod colmap_tracks;
mod devices;
mod early_checks;
mod exports;
mod fuzz;
mod gpu_core;
mod hub;
mod interrupts;
mod kernels_dense;
mod kernels_reduce;
mod kernels_spatial;
mod kernels_tracking;
mod layers;
mod memory_estimate;
mod model_errors;
mod model_parity;
mod partition;
mod pipeline;
mod preprocess;
mod reconstruct_cli;
mod render;
mod results_files;
mod shaders_validate;
mod slurm;
mod spill;
mod stages;
mod track_cli;
mod track_parity;
mod viewer;
