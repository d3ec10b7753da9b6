//! Host buffers recycled by size. A forward pass allocates the same few shapes over and over
//! (every block of a stack has the same activations); handing freed buffers back instead of
//! returning them to the allocator removes the page faults that made the plain backend spend a
//! third of its time in the kernel. A request takes the smallest idle buffer that holds it and is
//! at most twice its size, so a stage with new shapes (the DPT heads after the aggregator) runs in
//! the pages the stages before it touched instead of faulting in fresh ones.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

#[derive(Debug, Default, Clone, Copy)]
pub struct HostMemoryStats {
    /// Bytes of live tensors (weights in host memory included, 16-bit ones at 2 bytes a value;
    /// weights mapped from the checkpoint file excluded: the page cache holds them).
    pub live_bytes: u64,
    pub peak_live_bytes: u64,
    /// Bytes held idle for reuse.
    pub pooled_bytes: u64,
    pub reuses: u64,
    pub fresh: u64,
    /// Bytes of the buffers that came fresh from the allocator (each costs page faults).
    pub fresh_bytes: u64,
}

/// A reused buffer may be this many times larger than the request.
const MAX_OVERSIZE: usize = 2;

#[derive(Default)]
struct State {
    /// Idle buffers by their full length (every element initialised).
    free: BTreeMap<usize, Vec<Vec<f32>>>,
    stats: HostMemoryStats,
}

pub struct BufferPool {
    state: Mutex<State>,
    /// Most idle bytes kept; past it freed buffers go back to the allocator.
    cap_bytes: u64,
}

impl BufferPool {
    pub fn new(cap_bytes: u64) -> Arc<BufferPool> {
        Arc::new(BufferPool {
            state: Mutex::new(State::default()),
            cap_bytes,
        })
    }

    /// A buffer of exactly `len` floats with unspecified (but initialised) contents.
    pub fn take(self: &Arc<Self>, len: usize) -> PoolBuf {
        let reused = {
            let mut s = self.state.lock().unwrap();
            let fit = s
                .free
                .range(len..=len.saturating_mul(MAX_OVERSIZE))
                .next()
                .map(|(&full, _)| full);
            let v = fit.and_then(|full| {
                let list = s.free.get_mut(&full)?;
                let v = list.pop();
                if list.is_empty() {
                    s.free.remove(&full);
                }
                v
            });
            let held = v.as_ref().map_or(len, |v| v.len());
            let bytes = (held * 4) as u64;
            s.stats.live_bytes += bytes;
            s.stats.peak_live_bytes = s.stats.peak_live_bytes.max(s.stats.live_bytes);
            if v.is_some() {
                s.stats.pooled_bytes -= bytes;
                s.stats.reuses += 1;
            } else {
                s.stats.fresh += 1;
                s.stats.fresh_bytes += bytes;
            }
            v
        };
        let data = match reused {
            Some(mut v) => {
                let full = v.len();
                v.truncate(len);
                return PoolBuf {
                    data: v,
                    full,
                    pool: Some(self.clone()),
                };
            }
            None => fresh(len),
        };
        PoolBuf {
            data,
            full: len,
            pool: Some(self.clone()),
        }
    }

    /// A buffer of `len` zeros.
    pub fn take_zeroed(self: &Arc<Self>, len: usize) -> PoolBuf {
        let mut b = self.take(len);
        b.data.fill(0.0);
        b
    }

    /// Counts a tensor that is not pooled (weights) as live until it is dropped.
    pub fn adopt(self: &Arc<Self>, data: Vec<f32>) -> PoolBuf {
        let mut s = self.state.lock().unwrap();
        s.stats.live_bytes += (data.len() * 4) as u64;
        s.stats.peak_live_bytes = s.stats.peak_live_bytes.max(s.stats.live_bytes);
        drop(s);
        PoolBuf {
            full: data.len(),
            data,
            pool: Some(self.clone()),
        }
    }

    /// Counts `bytes` held outside the pool (16-bit weights) as live until the guard drops.
    pub fn count(self: &Arc<Self>, bytes: u64) -> Counted {
        let mut s = self.state.lock().unwrap();
        s.stats.live_bytes += bytes;
        s.stats.peak_live_bytes = s.stats.peak_live_bytes.max(s.stats.live_bytes);
        Counted {
            pool: self.clone(),
            bytes,
        }
    }

    /// Takes back a buffer whose first `full` elements were initialised when it was made.
    fn give_back(&self, mut data: Vec<f32>, full: usize) {
        debug_assert!(full >= data.len() && full <= data.capacity());
        // SAFETY: elements `..full` were written when the buffer was made (`fresh` zeroes them,
        // `adopt` takes an initialised vector) and truncating an `f32` vector leaves them as
        // they were.
        unsafe { data.set_len(full) };
        let bytes = (full * 4) as u64;
        let mut s = self.state.lock().unwrap();
        s.stats.live_bytes -= bytes;
        if s.stats.pooled_bytes + bytes <= self.cap_bytes && full > 0 {
            s.stats.pooled_bytes += bytes;
            s.free.entry(full).or_default().push(data);
        }
    }

    pub fn stats(&self) -> HostMemoryStats {
        self.state.lock().unwrap().stats
    }

    pub fn reset_peak(&self) {
        let mut s = self.state.lock().unwrap();
        s.stats.peak_live_bytes = s.stats.live_bytes;
    }

    /// Frees every idle buffer.
    pub fn trim(&self) {
        let mut s = self.state.lock().unwrap();
        s.free.clear();
        s.stats.pooled_bytes = 0;
    }
}

/// A zeroed buffer. It comes from calloc, so its pages cost nothing until written; large ones
/// are marked for transparent huge pages first, which turns 512 page faults (each zeroing 4 KiB
/// in the kernel) into one and spares the GEMMs TLB misses. In a `perf` profile of `bench model`
/// (weight upload plus one frame) the kernel's page zeroing was 17% of the samples.
pub fn fresh(len: usize) -> Vec<f32> {
    let v = vec![0f32; len];
    advise_huge_pages(v.as_ptr() as usize, len * 4);
    v
}

#[cfg(target_os = "linux")]
pub(crate) fn advise_huge_pages(addr: usize, bytes: usize) {
    const HUGE: usize = 2 << 20;
    let start = addr.next_multiple_of(HUGE);
    let end = (addr + bytes) / HUGE * HUGE;
    if end > start {
        // SAFETY: the range lies inside a live allocation; MADV_HUGEPAGE only changes how the
        // kernel backs it (an error, e.g. THP disabled, leaves it as it was).
        unsafe {
            libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
pub(crate) fn advise_huge_pages(_addr: usize, _bytes: usize) {}

/// Live bytes of a tensor the pool does not hold; released when dropped.
pub struct Counted {
    pool: Arc<BufferPool>,
    bytes: u64,
}

impl Drop for Counted {
    fn drop(&mut self) {
        self.pool.state.lock().unwrap().stats.live_bytes -= self.bytes;
    }
}

/// A buffer that returns to its pool when dropped. `data` may be shorter than the buffer it
/// came from; only its length is the tensor's.
pub struct PoolBuf {
    pub data: Vec<f32>,
    /// The buffer's initialised length (at least `data.len()`), restored when it goes back.
    full: usize,
    pool: Option<Arc<BufferPool>>,
}

impl PoolBuf {
    /// A buffer outside any pool.
    pub fn unpooled(data: Vec<f32>) -> PoolBuf {
        PoolBuf {
            full: data.len(),
            data,
            pool: None,
        }
    }
}

impl Drop for PoolBuf {
    fn drop(&mut self) {
        if let Some(p) = self.pool.take() {
            p.give_back(std::mem::take(&mut self.data), self.full);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_are_reused_by_size_and_counted() {
        let p = BufferPool::new(1 << 20);
        let a = p.take(100);
        let ptr = a.data.as_ptr();
        assert_eq!(p.stats().live_bytes, 400);
        drop(a);
        assert_eq!(p.stats().live_bytes, 0);
        assert_eq!(p.stats().pooled_bytes, 400);
        let b = p.take(100);
        assert_eq!(b.data.as_ptr(), ptr);
        assert_eq!(p.stats().reuses, 1);
        let c = p.take(101);
        assert_ne!(c.data.as_ptr(), ptr);
        assert_eq!(p.stats().peak_live_bytes, 804);
        assert_eq!(p.stats().fresh_bytes, 804);
        drop((b, c));
        // A smaller request takes the smallest idle buffer that holds it (the 100, not the
        // 101), at its own length, and the buffer goes back whole.
        let d = p.take(60);
        assert_eq!(d.data.as_ptr(), ptr);
        assert_eq!(d.data.len(), 60);
        assert_eq!(p.stats().live_bytes, 400);
        drop(d);
        let e = p.take(100);
        assert_eq!(e.data.as_ptr(), ptr);
        assert_eq!(e.data.len(), 100);
        drop(e);
        // Past twice the request, a buffer is not used.
        let f = p.take(40);
        assert_ne!(f.data.as_ptr(), ptr);
        assert_eq!(p.stats().fresh_bytes, 804 + 160);
        drop(f);
        p.trim();
        assert_eq!(p.stats().pooled_bytes, 0);
        // Past the cap, freed buffers are not kept.
        let small = BufferPool::new(100);
        drop(small.take(1000));
        assert_eq!(small.stats().pooled_bytes, 0);
    }
}
