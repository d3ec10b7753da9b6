//! [`Backend`] on the GPU: each method is one launcher in `gpu::kernels`.

use super::{Backend, Binary, Epilogue, QkNorm, Result, Rope, Unary};
use crate::gpu::kernels::{attention, conv, elementwise, layout, matmul, norm, reduce, resize};
use crate::gpu::{DType, Gpu, Tensor};

impl Backend for Gpu {
    type T = Tensor;

    fn name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }
    fn upload(&self, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        Tensor::from_f32(self, data, shape)
    }
    fn upload_weight(&self, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        if self.weights_f16() {
            Tensor::from_f32_as_f16(self, data, shape)
        } else {
            Tensor::from_f32(self, data, shape)
        }
    }
    fn download(&self, t: &Tensor) -> Result<Vec<f32>> {
        t.to_vec(self)
    }
    fn shape(&self, t: &Tensor) -> Vec<usize> {
        t.shape().to_vec()
    }
    fn reshape(&self, t: &Tensor, shape: &[usize]) -> Result<Tensor> {
        t.reshape(shape)
    }
    fn linear(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: Option<&Tensor>,
        e: Epilogue<'_, Tensor>,
    ) -> Result<Tensor> {
        matmul::linear(self, x, w, b, e)
    }
    fn layer_norm(
        &self,
        x: &Tensor,
        w: Option<&Tensor>,
        b: Option<&Tensor>,
        eps: f32,
    ) -> Result<Tensor> {
        norm::layer_norm(self, x, w, b, eps)
    }
    fn unary(&self, x: &Tensor, op: Unary) -> Result<Tensor> {
        elementwise::unary(self, x, op)
    }
    fn binary(&self, a: &Tensor, b: &Tensor, op: Binary) -> Result<Tensor> {
        elementwise::binary(self, a, b, op)
    }
    fn add_broadcast(&self, x: &Tensor, e: &Tensor) -> Result<Tensor> {
        elementwise::add_broadcast(self, x, e)
    }
    fn affine(&self, x: &Tensor, a: f32, b: f32) -> Result<Tensor> {
        elementwise::affine(self, x, a, b)
    }
    fn attention(
        &self,
        qkv: &Tensor,
        heads: usize,
        qk: Option<QkNorm<'_, Tensor>>,
        rope: Option<&Rope>,
    ) -> Result<Tensor> {
        attention::attention(self, qkv, heads, qk, rope)
    }
    fn conv2d(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Tensor> {
        conv::conv2d(self, x, w, b, stride, padding)
    }
    fn conv_transpose2d(&self, x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
        conv::conv_transpose2d(self, x, w, b)
    }
    fn resize_bilinear(&self, x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
        resize::resize_bilinear(self, x, h, w)
    }
    fn transpose12(&self, x: &Tensor) -> Result<Tensor> {
        layout::transpose12(self, x)
    }
    fn narrow1(&self, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
        layout::narrow1(self, x, start, len)
    }
    fn cat1(&self, parts: &[&Tensor]) -> Result<Tensor> {
        layout::cat1(self, parts)
    }
    fn cat_last(&self, parts: &[&Tensor]) -> Result<Tensor> {
        layout::cat_last(self, parts)
    }
    fn narrow_last(&self, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
        layout::narrow_last(self, x, start, len)
    }
    fn mean1(&self, x: &Tensor) -> Result<Tensor> {
        reduce::mean1(self, x)
    }
    fn l2_normalize(&self, x: &Tensor) -> Result<Tensor> {
        reduce::l2_normalize(self, x)
    }
    fn gram(&self, x: &Tensor) -> Result<Tensor> {
        reduce::gram(self, x)
    }
}

#[allow(dead_code)]
fn _dtype_used(_: DType) {}
