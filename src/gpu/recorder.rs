//! Kernel launches are recorded into one pending command encoder and submitted together (a forward
//! pass is a few thousand dispatches; one submit each would cost more than the work on small
//! shapes). Parameters go into slots of a pooled uniform buffer, one slot per launch.

use std::sync::{Arc, Mutex};

use super::alloc::{Allocator, BufferKind, GpuBuffer};

const ARENA_BYTES: u64 = 64 * 1024;
/// Launches per submit: bounds how much work (and how many arena slots) one submit holds.
const MAX_PENDING: usize = 512;

struct Pending {
    encoder: Option<wgpu::CommandEncoder>,
    launches: usize,
    arenas: Vec<GpuBuffer>,
    cursor: u64,
}

pub(crate) struct Recorder {
    pending: Mutex<Pending>,
    alloc: Arc<Allocator>,
    slot: u64,
}

impl Recorder {
    pub fn new(device: &wgpu::Device, alloc: Arc<Allocator>) -> Recorder {
        let slot = device.limits().min_uniform_buffer_offset_alignment.max(16) as u64;
        Recorder {
            pending: Mutex::new(Pending {
                encoder: None,
                launches: 0,
                arenas: Vec::new(),
                cursor: 0,
            }),
            alloc,
            slot,
        }
    }

    /// Records one dispatch. `storage` are (buffer, byte offset, byte size) in the kernel's
    /// binding order; `params` is the uniform block (may be empty when the kernel has none).
    #[allow(clippy::too_many_arguments)] // one dispatch's full description; internal
    pub fn launch(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        compiled: &super::pipeline::CompiledKernel,
        label: &str,
        storage: &[(&wgpu::Buffer, u64, u64)],
        params: Option<&[u8]>,
        workgroups: [u32; 3],
    ) -> Result<(), super::GpuError> {
        let mut p = self.pending.lock().unwrap();
        if p.launches >= MAX_PENDING {
            Self::submit(&mut p, queue);
        }
        let mut entries: Vec<wgpu::BindGroupEntry> = storage
            .iter()
            .enumerate()
            .map(|(i, (buf, off, size))| wgpu::BindGroupEntry {
                binding: i as u32,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: buf,
                    offset: *off,
                    size: std::num::NonZeroU64::new(*size),
                }),
            })
            .collect();
        let param_slot;
        if let Some(bytes) = params {
            let need = (bytes.len() as u64).div_ceil(self.slot) * self.slot;
            if p.arenas.is_empty() || p.cursor + need > ARENA_BYTES {
                let a = self
                    .alloc
                    .take(BufferKind::Uniform, ARENA_BYTES, "kernel params")?;
                p.arenas.push(a);
                p.cursor = 0;
            }
            let arena = p.arenas.last().unwrap();
            let mut padded = bytes.to_vec();
            padded.resize(need as usize, 0);
            queue.write_buffer(arena.raw(), p.cursor, &padded);
            param_slot = (arena.raw().clone(), p.cursor, need);
            p.cursor += need;
            entries.push(wgpu::BindGroupEntry {
                binding: storage.len() as u32,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &param_slot.0,
                    offset: param_slot.1,
                    size: std::num::NonZeroU64::new(param_slot.2),
                }),
            });
        }
        let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout: &compiled.layout,
            entries: &entries,
        });
        let enc = p.encoder.get_or_insert_with(|| {
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("davggt"),
            })
        });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(label),
                timestamp_writes: None,
            });
            pass.set_pipeline(&compiled.pipeline);
            pass.set_bind_group(0, &bind, &[]);
            pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
        }
        p.launches += 1;
        Ok(())
    }

    /// Records a buffer-to-buffer copy in launch order.
    #[allow(clippy::too_many_arguments)]
    pub fn copy(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        src: &wgpu::Buffer,
        src_off: u64,
        dst: &wgpu::Buffer,
        dst_off: u64,
        bytes: u64,
    ) {
        let mut p = self.pending.lock().unwrap();
        if p.launches >= MAX_PENDING {
            Self::submit(&mut p, queue);
        }
        let enc = p.encoder.get_or_insert_with(|| {
            device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("davggt"),
            })
        });
        enc.copy_buffer_to_buffer(src, src_off, dst, dst_off, bytes);
        p.launches += 1;
    }

    fn submit(p: &mut Pending, queue: &wgpu::Queue) {
        if let Some(enc) = p.encoder.take() {
            queue.submit([enc.finish()]);
        }
        p.launches = 0;
        // Arena slots were written for this submit; they go back to the pool now. A later
        // write_buffer to the same arena is ordered after this submission by the queue.
        p.arenas.clear();
        p.cursor = 0;
    }

    pub fn flush(&self, _device: &wgpu::Device, queue: &wgpu::Queue) {
        let mut p = self.pending.lock().unwrap();
        Self::submit(&mut p, queue);
    }
}
