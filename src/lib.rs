//! davggt: VGGT (Visual Geometry Grounded Transformer) on hand-written WGSL kernels, scaled to
//! thousands of photos with diversity-aware view partitioning (DA-VGGT).
//!
//! Layers, each using only those above it:
//! 1. [`gpu`]: device (ours or the caller's), tensors, allocator, kernels.
//! 2. [`ops`]: the operations VGGT is made of, on the CPU (reference) and the GPU.
//! 3. [`model`]: VGGT's modules as plain structs built from a config and a weight map.
//! 4. [`geometry`]: host-side cameras, unprojection, SE(3)/Sim(3) alignment.
//! 5. [`partition`]: descriptors, similarity, the diversity-aware swap search.
//! 6. [`io`]: image loading and preprocessing; exports.
//! 7. [`pipeline`]: `reconstruct`, the whole story.

pub mod bench;
pub mod geometry;
pub mod gpu;
pub mod io;
pub mod model;
pub mod ops;
pub mod partition;
pub mod pipeline;

pub use gpu::{Gpu, GpuOptions, Tensor};
pub use wgpu;
