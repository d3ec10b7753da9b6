//! Host tensors: pooled f32 buffers for activations, and weights that stay where the checkpoint
//! put them (a memory-mapped f32 tensor is used in place; f16 / bf16 ones are widened a block
//! at a time inside the GEMM that reads them).

use std::borrow::Cow;
use std::sync::{Arc, OnceLock};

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
    /// Only the AMX tile copy (in `HostTensor::packed`): an uploaded f32 weight matrix is not
    /// kept twice. Its values read back as `hi + lo`, within 2⁻¹⁷ of the uploaded ones.
    Tiles,
}

/// A weight matrix in AMX tile layout, made on its first product.
pub struct PackedWeight {
    pub packed: super::amx::Packed,
    /// Held for its drop: the packed bytes count as live host memory.
    pub _live: Counted,
}

/// A tensor of the native CPU backend. Cloning shares the storage.
#[derive(Clone)]
pub struct HostTensor {
    pub(crate) store: Arc<Store>,
    pub(crate) shape: Vec<usize>,
    /// For weight matrices when the backend multiplies on AMX tiles: the tile-layout copy,
    /// filled on first use and shared by clones.
    pub(crate) packed: Option<Arc<OnceLock<PackedWeight>>>,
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
            packed: None,
        }
    }

    /// Lets the pages of a memory-mapped store go once its values live elsewhere (the packed
    /// copy): they are clean file pages, read back from the checkpoint if ever touched again,
    /// so resident memory holds the weight once, not twice.
    pub(crate) fn release_mapped_pages(&self) {
        let (map, start, bytes) = match &*self.store {
            Store::MappedF32 { map, start, len } => (map, *start, 4 * len),
            Store::Half {
                bits: HalfBits::Mapped { map, start, len },
                ..
            } => (map, *start, 2 * len),
            _ => return,
        };
        release_pages(map, start, bytes);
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
            Store::Tiles => "f32 (AMX tiles)",
        }
    }

    /// The tile copy a `Store::Tiles` tensor holds its values in.
    fn tiles(&self) -> &super::amx::Packed {
        let slot = self.packed.as_ref().and_then(|p| p.get());
        &slot
            .expect("a tiles-only tensor is packed when made")
            .packed
    }

    /// The values when they are stored as f32.
    pub fn f32_slice(&self) -> Option<&[f32]> {
        match &*self.store {
            Store::Buf(b) => Some(&b.data),
            Store::MappedF32 { map, start, len } => {
                Some(bytemuck::cast_slice(&map[*start..*start + 4 * len]))
            }
            Store::Half { .. } | Store::Tiles => None,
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
        if let Store::Tiles = &*self.store {
            let p = self.tiles();
            let mut v = vec![0f32; p.len * p.k];
            super::amx::unpack_rows(p, 0, p.len, &mut v);
            return Cow::Owned(v);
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
        scratch.resize((r1 - r0) * cols, 0.0);
        if let Store::Tiles = &*self.store {
            super::amx::unpack_rows(self.tiles(), r0, r1, scratch);
            return scratch;
        }
        let (bits, bf16) = self.half_bits().expect("16-bit storage");
        widen(&bits[r0 * cols..r1 * cols], bf16, scratch);
        scratch
    }
}

#[cfg(unix)]
fn release_pages(map: &Mmap, start: usize, bytes: usize) {
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) }.max(4096) as usize;
    let base = map.as_ptr() as usize;
    let from = (base + start).next_multiple_of(page);
    let to = (base + start + bytes) / page * page;
    if to > from {
        // SAFETY: the range lies inside the live read-only private mapping; MADV_DONTNEED on
        // it only drops clean pages, which later reads fault back in from the file.
        unsafe {
            libc::madvise(from as *mut libc::c_void, to - from, libc::MADV_DONTNEED);
        }
    }
}

#[cfg(not(unix))]
fn release_pages(_map: &Mmap, _start: usize, _bytes: usize) {}

pub fn widen(bits: &[u16], bf16: bool, dst: &mut [f32]) {
    if bf16 {
        simd::widen_bf16(bits, dst)
    } else {
        simd::widen_f16(bits, dst)
    }
}
