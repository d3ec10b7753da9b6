//! Conv2d and kernel=stride transposed conv on NCHW (shaders/conv.wgsl).
use crate::gpu::{Gpu, Result, Tensor};

pub fn conv2d(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    padding: usize,
) -> Result<Tensor> {
    let _ = (gpu, x, w, b, stride, padding);
    todo!("kernels helper B")
}
pub fn conv_transpose2d(gpu: &Gpu, x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
    let _ = (gpu, x, w, b);
    todo!("kernels helper B")
}
