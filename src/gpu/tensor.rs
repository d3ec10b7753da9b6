//! GPU tensors: a pooled buffer, an element offset, a shape and a dtype. Views share the buffer.

use std::sync::Arc;

use super::alloc::{BufferKind, GpuBuffer};
use super::{Gpu, GpuError, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    F32,
    /// IEEE half, storage only (kernels compute in f32). Needs `SHADER_F16`.
    F16,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 => 2,
        }
    }
}

#[derive(Clone)]
pub struct Tensor {
    buf: Arc<GpuBuffer>,
    /// Offset of element 0 in elements of `dtype`.
    offset: usize,
    shape: Vec<usize>,
    dtype: DType,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Tensor({:?}, {:?}, offset {})",
            self.shape, self.dtype, self.offset
        )
    }
}

/// A storage binding for a kernel: a byte range of a buffer starting at an aligned offset, plus
/// the element shift the kernel must add (views need not start at an aligned offset).
pub struct Binding<'a> {
    pub buffer: &'a wgpu::Buffer,
    pub byte_offset: u64,
    pub byte_size: u64,
    pub elem_shift: u32,
}

impl Tensor {
    /// Allocates an uninitialised tensor.
    pub fn empty(gpu: &Gpu, shape: &[usize], dtype: DType) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let bytes = ((n.max(1) * dtype.size()) as u64).div_ceil(4) * 4;
        let buf = gpu.alloc.take(BufferKind::Storage, bytes, "tensor")?;
        Ok(Tensor {
            buf: Arc::new(buf),
            offset: 0,
            shape: shape.to_vec(),
            dtype,
        })
    }

    /// Allocates a zero-filled tensor.
    pub fn zeros(gpu: &Gpu, shape: &[usize], dtype: DType) -> Result<Tensor> {
        let t = Self::empty(gpu, shape, dtype)?;
        let bytes = (t.numel() * dtype.size()).div_ceil(4) * 4;
        let mut enc = gpu.device.create_command_encoder(&Default::default());
        enc.clear_buffer(t.buf.raw(), 0, Some(bytes as u64));
        gpu.flush();
        gpu.queue.submit([enc.finish()]);
        Ok(t)
    }

    pub fn from_f32(gpu: &Gpu, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        check_len("from_f32", data.len(), shape)?;
        let t = Self::empty(gpu, shape, DType::F32)?;
        // Launches already recorded must run before this write becomes visible to later ones,
        // and write_buffer executes ahead of the next submit: flush first.
        gpu.flush();
        if !data.is_empty() {
            gpu.queue
                .write_buffer(t.buf.raw(), 0, bytemuck::cast_slice(data));
        }
        Ok(t)
    }

    /// Uploads f32 host data as f16 storage (rounded to nearest even).
    pub fn from_f32_as_f16(gpu: &Gpu, data: &[f32], shape: &[usize]) -> Result<Tensor> {
        check_len("from_f32_as_f16", data.len(), shape)?;
        if !gpu.has_f16() {
            return Err(GpuError::MissingFeatures(
                "SHADER_F16 (for f16 tensor storage)".into(),
            ));
        }
        let t = Self::empty(gpu, shape, DType::F16)?;
        let mut h: Vec<half::f16> = data.iter().map(|&x| half::f16::from_f32(x)).collect();
        if h.len() % 2 == 1 {
            h.push(half::f16::ZERO);
        }
        gpu.flush();
        if !h.is_empty() {
            gpu.queue
                .write_buffer(t.buf.raw(), 0, bytemuck::cast_slice(&h));
        }
        Ok(t)
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    pub fn dims(&self) -> usize {
        self.shape.len()
    }
    pub fn dim(&self, i: usize) -> usize {
        self.shape[i]
    }
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    pub fn dtype(&self) -> DType {
        self.dtype
    }
    pub fn offset(&self) -> usize {
        self.offset
    }
    pub fn buffer(&self) -> &wgpu::Buffer {
        self.buf.raw()
    }
    pub fn byte_len(&self) -> u64 {
        (self.numel() * self.dtype.size()) as u64
    }

    /// Same memory, new shape (element count must match).
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        check_len("reshape", self.numel(), shape)?;
        Ok(Tensor {
            shape: shape.to_vec(),
            ..self.clone()
        })
    }

    /// A view of rows `start..start+len` along axis 0 (no copy).
    pub fn narrow0(&self, start: usize, len: usize) -> Result<Tensor> {
        if self.shape.is_empty() || start + len > self.shape[0] {
            return Err(GpuError::Shape {
                op: "narrow0",
                msg: format!("rows {start}..{} of {:?}", start + len, self.shape),
            });
        }
        let row: usize = self.shape[1..].iter().product();
        let mut shape = self.shape.clone();
        shape[0] = len;
        Ok(Tensor {
            offset: self.offset + start * row,
            shape,
            ..self.clone()
        })
    }

    /// The binding for elements `[first, first+count)` of this tensor (relative to the view).
    /// Fails when the range is over the device's storage-binding limit; launchers that handle
    /// large tensors split their work so each piece's range fits.
    pub fn bind_elems(&self, gpu: &Gpu, first: usize, count: usize) -> Result<Binding<'_>> {
        let es = self.dtype.size() as u64;
        let align = gpu.limits.storage_offset_alignment.max(4);
        let start_b = (self.offset + first) as u64 * es;
        let aligned = start_b - start_b % align;
        let end_b = (self.offset + first + count.max(1)) as u64 * es;
        let size = (end_b - aligned).div_ceil(4) * 4;
        let size = size.min(self.buf.size() - aligned);
        if size > gpu.limits.max_storage_binding {
            return Err(GpuError::Shape {
                op: "bind",
                msg: format!(
                    "binding of {size} bytes exceeds the storage-binding limit of {} bytes (tensor {:?})",
                    gpu.limits.max_storage_binding, self.shape
                ),
            });
        }
        Ok(Binding {
            buffer: self.buf.raw(),
            byte_offset: aligned,
            byte_size: size,
            elem_shift: ((start_b - aligned) / es) as u32,
        })
    }

    /// The whole view as one binding.
    pub fn bind(&self, gpu: &Gpu) -> Result<Binding<'_>> {
        self.bind_elems(gpu, 0, self.numel())
    }

    /// Largest element count a single binding of this dtype may cover (minus alignment slack).
    pub fn max_binding_elems(gpu: &Gpu, dtype: DType) -> usize {
        ((gpu.limits.max_storage_binding - gpu.limits.storage_offset_alignment)
            / dtype.size() as u64) as usize
    }

    /// Copies the tensor to the host as f32 (blocking helper).
    pub fn to_vec(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        let es = self.dtype.size() as u64;
        let start = self.offset as u64 * es;
        let bytes = self.byte_len();
        if bytes == 0 {
            return Ok(Vec::new());
        }
        // copy_buffer_to_buffer needs 4-byte aligned offsets and sizes.
        let a_start = start - start % 4;
        let a_end = (start + bytes).div_ceil(4) * 4;
        let len = a_end - a_start;
        let staging = gpu.alloc.take(BufferKind::Readback, len, "readback")?;
        gpu.recorder.copy(
            &gpu.device,
            &gpu.queue,
            self.buf.raw(),
            a_start,
            staging.raw(),
            0,
            len,
        );
        gpu.flush();
        let slice = staging.raw().slice(0..len);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        gpu.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Poll(e.to_string()))?;
        rx.recv()
            .map_err(|e| GpuError::Map(e.to_string()))?
            .map_err(|e| GpuError::Map(e.to_string()))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| GpuError::Map(e.to_string()))?;
            let skip = (start - a_start) as usize;
            let raw = &view[skip..skip + bytes as usize];
            match self.dtype {
                DType::F32 => bytemuck::pod_collect_to_vec::<u8, f32>(raw),
                DType::F16 => bytemuck::pod_collect_to_vec::<u8, half::f16>(raw)
                    .into_iter()
                    .map(|h| h.to_f32())
                    .collect(),
            }
        };
        staging.raw().unmap();
        Ok(out)
    }
}

fn check_len(op: &'static str, n: usize, shape: &[usize]) -> Result<()> {
    let want: usize = shape.iter().product();
    if n != want {
        return Err(GpuError::Shape {
            op,
            msg: format!("{n} elements for shape {shape:?} ({want})"),
        });
    }
    Ok(())
}
