//! Multi-head attention with qk-norm and 2-D RoPE (shaders/attention.wgsl).
use crate::gpu::{Gpu, Result, Tensor};
use crate::ops::{QkNorm, Rope};

pub fn attention(
    gpu: &Gpu,
    qkv: &Tensor,
    heads: usize,
    qk: Option<QkNorm<'_, Tensor>>,
    rope: Option<&Rope>,
) -> Result<Tensor> {
    let _ = (gpu, qkv, heads, qk, rope);
    todo!("attention kernel (kernels helper A)")
}
