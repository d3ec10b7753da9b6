//! Elementwise kernels (shaders/elementwise.wgsl).
use crate::gpu::{Gpu, Result, Tensor};
use crate::ops::{Binary, Unary};

pub fn unary(gpu: &Gpu, x: &Tensor, op: Unary) -> Result<Tensor> {
    let _ = (gpu, x, op);
    todo!("kernels helper A")
}
pub fn binary(gpu: &Gpu, a: &Tensor, b: &Tensor, op: Binary) -> Result<Tensor> {
    let _ = (gpu, a, b, op);
    todo!("kernels helper A")
}
pub fn add_broadcast(gpu: &Gpu, x: &Tensor, e: &Tensor) -> Result<Tensor> {
    let _ = (gpu, x, e);
    todo!("kernels helper A")
}
pub fn affine(gpu: &Gpu, x: &Tensor, a: f32, b: f32) -> Result<Tensor> {
    let _ = (gpu, x, a, b);
    todo!("kernels helper A")
}
