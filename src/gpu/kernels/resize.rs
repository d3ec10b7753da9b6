//! Bilinear resize, align_corners = true (shaders/resize.wgsl).
use crate::gpu::{Gpu, Result, Tensor};

pub fn resize_bilinear(gpu: &Gpu, x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let _ = (gpu, x, h, w);
    todo!("kernels helper B")
}
