//! Copies that change layout: transpose, narrow, concatenate (shaders/layout.wgsl).
use crate::gpu::{Gpu, Result, Tensor};

pub fn transpose12(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    let _ = (gpu, x);
    todo!("kernels helper B")
}
pub fn narrow1(gpu: &Gpu, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
    let _ = (gpu, x, start, len);
    todo!("kernels helper B")
}
pub fn cat1(gpu: &Gpu, parts: &[&Tensor]) -> Result<Tensor> {
    let _ = (gpu, parts);
    todo!("kernels helper B")
}
pub fn cat_last(gpu: &Gpu, parts: &[&Tensor]) -> Result<Tensor> {
    let _ = (gpu, parts);
    todo!("kernels helper B")
}
pub fn narrow_last(gpu: &Gpu, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
    let _ = (gpu, x, start, len);
    todo!("kernels helper B")
}
