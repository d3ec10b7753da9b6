//! Token mean, L2 normalisation and the N×N similarity (Gram) matrix (shaders/reduce.wgsl).
use crate::gpu::{Gpu, Result, Tensor};

pub fn mean1(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    let _ = (gpu, x);
    todo!("partition helper")
}
pub fn l2_normalize(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    let _ = (gpu, x);
    todo!("partition helper")
}
pub fn gram(gpu: &Gpu, x: &Tensor) -> Result<Tensor> {
    let _ = (gpu, x);
    todo!("partition helper")
}

pub fn gram_block(
    gpu: &Gpu,
    x: &Tensor,
    row0: usize,
    rows: usize,
    col0: usize,
    cols: usize,
    out: &Tensor,
) -> Result<()> {
    let _ = (gpu, x, row0, rows, col0, cols, out);
    todo!()
}
