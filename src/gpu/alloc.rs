//! Every GPU buffer davggt makes comes from here. Freed buffers go back to a pool keyed by size
//! class and usage, so a forward pass that runs twice allocates nothing the second time, and the
//! counters give current and peak bytes for a run.

use std::collections::HashMap;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Buffer usages davggt distinguishes in its pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BufferKind {
    /// Tensor storage: STORAGE | COPY_SRC | COPY_DST.
    Storage,
    /// Kernel parameters: UNIFORM | COPY_DST.
    Uniform,
    /// Readback staging: MAP_READ | COPY_DST.
    Readback,
}

impl BufferKind {
    fn usage(self) -> wgpu::BufferUsages {
        use wgpu::BufferUsages as U;
        match self {
            BufferKind::Storage => U::STORAGE | U::COPY_SRC | U::COPY_DST,
            BufferKind::Uniform => U::UNIFORM | U::COPY_DST,
            BufferKind::Readback => U::MAP_READ | U::COPY_DST,
        }
    }
}

/// Sizes are rounded up to one of four classes per power of two (at most 25% slack), so buffers
/// of nearby sizes can be reused for each other.
pub fn size_class(bytes: u64) -> u64 {
    let bytes = bytes.max(256);
    let p = 63 - (bytes - 1).leading_zeros() as u64; // 2^p < bytes <= 2^(p+1)
    let step = (1u64 << p) / 4;
    let class = bytes.div_ceil(step) * step;
    class.max(256)
}

/// Byte counters. `live` is what tensors hold now; `device` is everything allocated from the
/// device (live + pooled); the peaks are the high-water marks since the last reset.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoryStats {
    pub live_bytes: u64,
    pub peak_live_bytes: u64,
    pub device_bytes: u64,
    pub peak_device_bytes: u64,
    pub live_buffers: u64,
    pub allocations: u64,
    pub reuses: u64,
}

pub struct Allocator {
    device: wgpu::Device,
    max_buffer_size: u64,
    pool: Mutex<HashMap<(BufferKind, u64), Vec<wgpu::Buffer>>>,
    live: AtomicU64,
    peak_live: AtomicU64,
    device_bytes: AtomicU64,
    peak_device: AtomicU64,
    live_buffers: AtomicU64,
    allocations: AtomicU64,
    reuses: AtomicU64,
    /// Device bytes allowed (0: no budget). Emulates a smaller device, or keeps davggt inside
    /// the share of memory an embedding application grants it.
    budget: AtomicU64,
}

/// A buffer on loan from the allocator; it goes back to the pool when dropped.
pub struct GpuBuffer {
    buffer: Option<wgpu::Buffer>,
    kind: BufferKind,
    class: u64,
    alloc: std::sync::Arc<Allocator>,
}

impl GpuBuffer {
    pub fn raw(&self) -> &wgpu::Buffer {
        self.buffer.as_ref().expect("buffer present until drop")
    }
    /// Size of the underlying buffer (the size class, not the requested bytes).
    pub fn size(&self) -> u64 {
        self.class
    }
}

impl Drop for GpuBuffer {
    fn drop(&mut self) {
        if let Some(b) = self.buffer.take() {
            self.alloc.give_back(self.kind, self.class, b);
        }
    }
}

impl Allocator {
    pub fn new(device: wgpu::Device, max_buffer_size: u64) -> Allocator {
        Allocator {
            device,
            max_buffer_size,
            pool: Mutex::new(HashMap::new()),
            live: AtomicU64::new(0),
            peak_live: AtomicU64::new(0),
            device_bytes: AtomicU64::new(0),
            peak_device: AtomicU64::new(0),
            live_buffers: AtomicU64::new(0),
            allocations: AtomicU64::new(0),
            reuses: AtomicU64::new(0),
            budget: AtomicU64::new(0),
        }
    }

    /// Caps the bytes this allocator may hold on the device (`None`: no cap), checked when a
    /// storage buffer is allocated. A request that
    /// would cross it first frees pooled buffers, then fails with [`GpuError::OutOfMemory`].
    ///
    /// [`GpuError::OutOfMemory`]: super::GpuError::OutOfMemory
    pub fn set_budget(&self, bytes: Option<u64>) {
        self.budget.store(bytes.unwrap_or(0), Ordering::Relaxed);
    }

    pub fn budget(&self) -> Option<u64> {
        Some(self.budget.load(Ordering::Relaxed)).filter(|&b| b > 0)
    }

    /// Takes a buffer of at least `bytes` from the pool, or allocates one.
    pub fn take(
        self: &std::sync::Arc<Self>,
        kind: BufferKind,
        bytes: u64,
        what: &str,
    ) -> Result<GpuBuffer, super::GpuError> {
        let mut class = size_class(bytes);
        if class > self.max_buffer_size {
            // The class rounding must not push a buffer that fits over the device limit.
            class = bytes.div_ceil(256) * 256;
            if class > self.max_buffer_size {
                return Err(super::GpuError::BufferTooLarge {
                    what: what.to_string(),
                    bytes,
                    limit: self.max_buffer_size,
                });
            }
        }
        let reused = self
            .pool
            .lock()
            .unwrap()
            .get_mut(&(kind, class))
            .and_then(|v| v.pop());
        let buffer = match reused {
            Some(b) => {
                self.reuses.fetch_add(1, Ordering::Relaxed);
                b
            }
            None => {
                // Storage is what lives in device memory; staging and parameter buffers are
                // host-side or tiny.
                if let Some(budget) = self.budget().filter(|_| kind == BufferKind::Storage) {
                    if self.device_bytes.load(Ordering::Relaxed) + class > budget {
                        self.trim();
                    }
                    let live = self.live.load(Ordering::Relaxed);
                    if live + class > budget {
                        return Err(super::GpuError::OutOfMemory {
                            what: what.to_string(),
                            bytes: class,
                            live,
                            budget,
                        });
                    }
                }
                self.allocations.fetch_add(1, Ordering::Relaxed);
                let d = self.device_bytes.fetch_add(class, Ordering::Relaxed) + class;
                self.peak_device.fetch_max(d, Ordering::Relaxed);
                self.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(what),
                    size: class,
                    usage: kind.usage(),
                    mapped_at_creation: false,
                })
            }
        };
        let l = self.live.fetch_add(class, Ordering::Relaxed) + class;
        self.peak_live.fetch_max(l, Ordering::Relaxed);
        self.live_buffers.fetch_add(1, Ordering::Relaxed);
        Ok(GpuBuffer {
            buffer: Some(buffer),
            kind,
            class,
            alloc: self.clone(),
        })
    }

    fn give_back(&self, kind: BufferKind, class: u64, b: wgpu::Buffer) {
        self.live.fetch_sub(class, Ordering::Relaxed);
        self.live_buffers.fetch_sub(1, Ordering::Relaxed);
        self.pool
            .lock()
            .unwrap()
            .entry((kind, class))
            .or_default()
            .push(b);
    }

    pub fn stats(&self) -> MemoryStats {
        MemoryStats {
            live_bytes: self.live.load(Ordering::Relaxed),
            peak_live_bytes: self.peak_live.load(Ordering::Relaxed),
            device_bytes: self.device_bytes.load(Ordering::Relaxed),
            peak_device_bytes: self.peak_device.load(Ordering::Relaxed),
            live_buffers: self.live_buffers.load(Ordering::Relaxed),
            allocations: self.allocations.load(Ordering::Relaxed),
            reuses: self.reuses.load(Ordering::Relaxed),
        }
    }

    /// Starts a new measurement window: peaks restart from the current values.
    pub fn reset_peaks(&self) {
        self.peak_live
            .store(self.live.load(Ordering::Relaxed), Ordering::Relaxed);
        self.peak_device
            .store(self.device_bytes.load(Ordering::Relaxed), Ordering::Relaxed);
    }

    /// Frees every pooled (unused) buffer back to the driver. The handles are dropped, not
    /// destroyed: launches recorded but not yet submitted may still read a buffer whose tensor
    /// is gone, and wgpu keeps it alive until that work is done.
    pub fn trim(&self) {
        let mut pool = self.pool.lock().unwrap();
        for ((_, class), bufs) in pool.drain() {
            self.device_bytes
                .fetch_sub(class * bufs.len() as u64, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::size_class;

    #[test]
    fn size_classes_cover_and_bound_slack() {
        for bytes in [
            1u64,
            255,
            256,
            257,
            1000,
            4096,
            5000,
            1 << 20,
            (1 << 20) + 1,
            123_456_789,
        ] {
            let c = size_class(bytes);
            assert!(c >= bytes, "{bytes} -> {c}");
            assert!(
                c <= (bytes.max(256) as f64 * 1.25) as u64 + 1,
                "{bytes} -> {c}"
            );
        }
    }
}
