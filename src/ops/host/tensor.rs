//! Host tensors: pooled f32 buffers for activations, and weights that stay where the checkpoint
//! put them (a memory-mapped f32 tensor is used in place; f16 / bf16 ones are widened a block
//! at a time inside the GEMM that reads them).

use std::borrow::Cow;
use std::sync::Arc;

use memmap2::Mmap;

use super::pool::{Counted, PoolBuf};
use super::simd;

/// 16-bit weight bits, mapped from the checkpoint or owned.
pub enum HalfBits {
    Mapped {
        map: Arc<Mmap>,
        start: usize,
        len: usize,
    },
    Owned(Vec<u16>),
}

impl HalfBits {
    pub fn bits(&self) -> &[u16] {
        match self {
            // Alignment was checked when the tensor was made.
            HalfBits::Mapped { map, start, len } => {
                bytemuck::cast_slice(&map[*start..*start + 2 * len])
            }
            HalfBits::Owned(v) => v,
        }
    }
}

pub enum Store {
    Buf(PoolBuf),
    MappedF32 {
        map: Arc<Mmap>,
        start: usize,
        len: usize,
    },
    Half {
        bits: HalfBits,
        bf16: bool,
        /// Held for its drop: owned bits count as live host memory until then.
        _live: Option<Counted>,
    },
}

/// A tensor of the native CPU backend. Cloning shares the storage.
#[derive(Clone)]
pub struct HostTensor {
    pub(crate) store: Arc<Store>,
    pub(crate) shape: Vec<usize>,
}

impl std::fmt::Debug for HostTensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "HostTensor({:?}, {})", self.shape, self.storage_kind())
    }
}

impl HostTensor {
    pub(crate) fn from_buf(buf: PoolBuf, shape: &[usize]) -> HostTensor {
        debug_assert_eq!(buf.data.len(), shape.iter().product::<usize>());
        HostTensor {
            store: Arc::new(Store::Buf(buf)),
            shape: shape.to_vec(),
        }
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// `f32`, `f32 (mapped)`, `f16 (mapped)`, `bf16`…: where and how the values are held.
    pub fn storage_kind(&self) -> &'static str {
        match &*self.store {
            Store::Buf(_) => "f32",
            Store::MappedF32 { .. } => "f32 (mapped)",
            Store::Half {
                bits: HalfBits::Mapped { .. },
                bf16: false,
                ..
            } => "f16 (mapped)",
            Store::Half {
                bits: HalfBits::Mapped { .. },
                bf16: true,
                ..
            } => "bf16 (mapped)",
            Store::Half { bf16: false, .. } => "f16",
            Store::Half { bf16: true, .. } => "bf16",
        }
    }

    /// The values when they are stored as f32.
    pub fn f32_slice(&self) -> Option<&[f32]> {
        match &*self.store {
            Store::Buf(b) => Some(&b.data),
            Store::MappedF32 { map, start, len } => {
                Some(bytemuck::cast_slice(&map[*start..*start + 4 * len]))
            }
            Store::Half { .. } => None,
        }
    }

    /// The 16-bit storage, `(bits, is_bf16)`, when the tensor has one.
    pub fn half_bits(&self) -> Option<(&[u16], bool)> {
        match &*self.store {
            Store::Half { bits, bf16, .. } => Some((bits.bits(), *bf16)),
            _ => None,
        }
    }

    /// The values as f32, widened (a copy) when stored in 16 bits.
    pub fn values(&self) -> Cow<'_, [f32]> {
        if let Some(s) = self.f32_slice() {
            return Cow::Borrowed(s);
        }
        let (bits, bf16) = self.half_bits().expect("16-bit storage");
        let mut v = vec![0f32; bits.len()];
        widen(bits, bf16, &mut v);
        Cow::Owned(v)
    }

    /// Rows `r0..r1` of a 2-D-viewed tensor `[rows, cols]` as f32, widening into `scratch` when
    /// stored in 16 bits.
    pub(crate) fn rows<'a>(
        &'a self,
        cols: usize,
        r0: usize,
        r1: usize,
        scratch: &'a mut Vec<f32>,
    ) -> &'a [f32] {
        if let Some(s) = self.f32_slice() {
            return &s[r0 * cols..r1 * cols];
        }
        let (bits, bf16) = self.half_bits().expect("16-bit storage");
        scratch.resize((r1 - r0) * cols, 0.0);
        widen(&bits[r0 * cols..r1 * cols], bf16, scratch);
        scratch
    }
}

pub fn widen(bits: &[u16], bf16: bool, dst: &mut [f32]) {
    if bf16 {
        simd::widen_bf16(bits, dst)
    } else {
        simd::widen_f16(bits, dst)
    }
}
