//! davggt: VGGT (Visual Geometry Grounded Transformer) on hand-written WGSL kernels, scaled to
//! thousands of photos with diversity-aware view partitioning (DA-VGGT).
//!
//! Layers, each using only those above it (`ARCHITECTURE.md` has the map):
//! 1. [`ops`]: the operations VGGT is made of, behind [`ops::Backend`], with the plain-loop
//!    reference and the native CPU backend.
//! 2. [`gpu`]: the GPU backend: device (ours or the caller's), tensors, allocator, kernels.
//! 3. [`geometry`]: host-side cameras, pose decoding, SE(3)/Sim(3) alignment.
//! 4. [`model`]: VGGT's modules as plain structs built from a config and a weight map.
//! 5. [`scene`]: the host vocabulary: camera, frame predictions, photos, reconstruction.
//! 6. [`partition`]: descriptors, similarity, the diversity-aware swap search.
//! 7. [`io`]: image loading and preprocessing; exports.
//! 8. [`pipeline`]: `reconstruct`, the whole method, reporting progress as events.
//! 9. [`view`]: a results folder drawn headless (points and camera frustums) on the caller's
//!    wgpu device.

pub mod bench;
pub mod geometry;
pub mod gpu;
pub mod io;
pub mod model;
pub mod ops;
pub mod partition;
pub mod pipeline;
pub mod scene;
pub mod view;

pub use gpu::{Gpu, GpuOptions, Tensor};
pub use wgpu;
