//! LayerNorm (shaders/norm.wgsl).
use crate::gpu::{Gpu, Result, Tensor};

pub fn layer_norm(
    gpu: &Gpu,
    x: &Tensor,
    w: Option<&Tensor>,
    b: Option<&Tensor>,
    eps: f32,
) -> Result<Tensor> {
    let _ = (gpu, x, w, b, eps);
    todo!("layer_norm kernel (kernels helper A)")
}
