//! Linear layers and matmuls (shaders/matmul.wgsl).
use crate::gpu::{Gpu, Result, Tensor};
use crate::ops::Epilogue;

pub fn linear(
    gpu: &Gpu,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    e: Epilogue<'_, Tensor>,
) -> Result<Tensor> {
    let _ = (gpu, x, w, b, e);
    todo!("matmul kernel (kernels helper A)")
}
