//! [`Backend`] on the GPU: each method is one launcher in `gpu::kernels`.

use super::kernels::{
    attention, conv, elementwise, layout, matmul, norm, reduce, resize, tracking,
};
use super::{Gpu, GpuError, Tensor};
use crate::ops::{
    Backend, Binary, DeviceMemory, Epilogue, OpError, Padding, QkNorm, Result, Rope, Unary,
};

impl DeviceMemory for Gpu {
    fn peak_bytes(&self) -> Option<u64> {
        Some(self.memory().peak_device_bytes)
    }
    fn peak_live_bytes(&self) -> Option<u64> {
        Some(self.memory().peak_live_bytes)
    }
    fn reset_peak(&self) {
        self.alloc.reset_peaks();
    }
    fn trim(&self) {
        self.alloc.trim();
    }
}

/// Shape errors keep their kind; every other GPU error is the device's.
impl From<GpuError> for OpError {
    fn from(e: GpuError) -> Self {
        match e {
            GpuError::Shape { op, msg } => OpError::Shape { op, msg },
            e => OpError::Device(Box::new(e)),
        }
    }
}

impl Backend for Gpu {
    type T = Tensor;

    fn name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }
    fn upload(&self, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        Ok(Tensor::from_f32(self, data, shape)?)
    }
    fn upload_weight(&self, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        if self.weights_f16() {
            Ok(Tensor::from_f32_as_f16(self, data, shape)?)
        } else {
            Ok(Tensor::from_f32(self, data, shape)?)
        }
    }
    fn download(&self, t: &Tensor) -> Result<Vec<f32>> {
        Ok(t.to_vec(self)?)
    }
    fn shape(&self, t: &Tensor) -> Vec<usize> {
        t.shape().to_vec()
    }
    fn reshape(&self, t: &Tensor, shape: &[usize]) -> Result<Tensor> {
        Ok(t.reshape(shape)?)
    }
    fn linear(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: Option<&Tensor>,
        e: Epilogue<'_, Tensor>,
    ) -> Result<Tensor> {
        Ok(matmul::linear(self, x, w, b, e)?)
    }
    fn layer_norm(
        &self,
        x: &Tensor,
        w: Option<&Tensor>,
        b: Option<&Tensor>,
        eps: f32,
    ) -> Result<Tensor> {
        Ok(norm::layer_norm(self, x, w, b, eps)?)
    }
    fn unary(&self, x: &Tensor, op: Unary) -> Result<Tensor> {
        Ok(elementwise::unary(self, x, op)?)
    }
    fn binary(&self, a: &Tensor, b: &Tensor, op: Binary) -> Result<Tensor> {
        Ok(elementwise::binary(self, a, b, op)?)
    }
    fn add_broadcast(&self, x: &Tensor, e: &Tensor) -> Result<Tensor> {
        Ok(elementwise::add_broadcast(self, x, e)?)
    }
    fn affine(&self, x: &Tensor, a: f32, b: f32) -> Result<Tensor> {
        Ok(elementwise::affine(self, x, a, b)?)
    }
    fn attention(
        &self,
        qkv: &Tensor,
        heads: usize,
        qk: Option<QkNorm<'_, Tensor>>,
        rope: Option<&Rope>,
    ) -> Result<Tensor> {
        Ok(attention::attention(self, qkv, heads, qk, rope)?)
    }
    fn conv2d(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: Option<&Tensor>,
        stride: usize,
        padding: usize,
    ) -> Result<Tensor> {
        Ok(conv::conv2d(self, x, w, b, stride, padding)?)
    }
    fn conv_transpose2d(&self, x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Result<Tensor> {
        Ok(conv::conv_transpose2d(self, x, w, b)?)
    }
    fn resize_bilinear(&self, x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
        Ok(resize::resize_bilinear(self, x, h, w)?)
    }
    fn transpose12(&self, x: &Tensor) -> Result<Tensor> {
        Ok(layout::transpose12(self, x)?)
    }
    fn narrow1(&self, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
        Ok(layout::narrow1(self, x, start, len)?)
    }
    fn cat1(&self, parts: &[&Tensor]) -> Result<Tensor> {
        Ok(layout::cat1(self, parts)?)
    }
    fn cat_last(&self, parts: &[&Tensor]) -> Result<Tensor> {
        Ok(layout::cat_last(self, parts)?)
    }
    fn narrow_last(&self, x: &Tensor, start: usize, len: usize) -> Result<Tensor> {
        Ok(layout::narrow_last(self, x, start, len)?)
    }
    fn mean1(&self, x: &Tensor) -> Result<Tensor> {
        Ok(reduce::mean1(self, x)?)
    }
    fn l2_normalize(&self, x: &Tensor) -> Result<Tensor> {
        Ok(reduce::l2_normalize(self, x)?)
    }
    fn gram(&self, x: &Tensor) -> Result<Tensor> {
        Ok(reduce::gram(self, x)?)
    }
    fn sample_points(&self, map: &Tensor, points: &Tensor, padding: Padding) -> Result<Tensor> {
        Ok(tracking::sample_points(self, map, points, padding)?)
    }
    fn corr_windows(
        &self,
        map: &Tensor,
        feats: &Tensor,
        coords: &Tensor,
        radius: usize,
        scale: f32,
    ) -> Result<Tensor> {
        Ok(tracking::corr_windows(
            self, map, feats, coords, radius, scale,
        )?)
    }
    fn avg_pool2(&self, map: &Tensor) -> Result<Tensor> {
        Ok(tracking::avg_pool2(self, map)?)
    }
    fn cross_attention(&self, q: &Tensor, kv: &Tensor, heads: usize) -> Result<Tensor> {
        Ok(tracking::cross_attention(self, q, kv, heads)?)
    }
}
