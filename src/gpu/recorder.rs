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
    /// `DAVGGT_PROFILE=1`: every launch is submitted and waited for on its own, and its wall
    /// time is added to its kernel's row. Slow (no batching), but it says where time goes on
    /// adapters without timestamp queries inside passes (lavapipe).
    profile: Option<Mutex<Profile>>,
}

/// Per-kernel launch counts and wall seconds, in first-launch order.
#[derive(Default, Clone, Debug)]
pub struct Profile {
    pub rows: Vec<ProfileRow>,
}

#[derive(Clone, Debug)]
pub struct ProfileRow {
    pub kernel: String,
    pub launches: u64,
    pub workgroups: u64,
    pub seconds: f64,
}

impl Profile {
    fn add(&mut self, kernel: &str, workgroups: u64, seconds: f64) {
        match self.rows.iter_mut().find(|r| r.kernel == kernel) {
            Some(r) => {
                r.launches += 1;
                r.workgroups += workgroups;
                r.seconds += seconds;
            }
            None => self.rows.push(ProfileRow {
                kernel: kernel.to_string(),
                launches: 1,
                workgroups,
                seconds,
            }),
        }
    }

    /// A table sorted by time, largest first.
    pub fn report(&self) -> String {
        let total: f64 = self.rows.iter().map(|r| r.seconds).sum();
        let mut rows = self.rows.clone();
        rows.sort_by(|a, b| b.seconds.total_cmp(&a.seconds));
        let mut s = format!(
            "{:<28} {:>9} {:>12} {:>10} {:>6}\n",
            "kernel", "launches", "workgroups", "seconds", "share"
        );
        for r in rows {
            s += &format!(
                "{:<28} {:>9} {:>12} {:>10.3} {:>5.1}%\n",
                r.kernel,
                r.launches,
                r.workgroups,
                r.seconds,
                100.0 * r.seconds / total.max(1e-12)
            );
        }
        s += &format!("{:<28} {:>9} {:>12} {:>10.3}\n", "total", "", "", total);
        s
    }
}

impl Recorder {
    pub fn new(device: &wgpu::Device, alloc: Arc<Allocator>, profile: bool) -> Recorder {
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
            profile: profile.then(|| Mutex::new(Profile::default())),
        }
    }

    pub fn profile(&self) -> Option<Profile> {
        self.profile.as_ref().map(|p| p.lock().unwrap().clone())
    }

    pub fn reset_profile(&self) {
        if let Some(p) = &self.profile {
            *p.lock().unwrap() = Profile::default();
        }
    }

    fn profile_step(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        p: &mut Pending,
        label: &str,
        groups: u64,
    ) {
        if let Some(prof) = &self.profile {
            let t = std::time::Instant::now();
            Self::submit(p, queue);
            let _ = device.poll(wgpu::PollType::wait_indefinitely());
            prof.lock()
                .unwrap()
                .add(label, groups, t.elapsed().as_secs_f64());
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
        let groups = workgroups.iter().map(|&g| g as u64).product();
        self.profile_step(device, queue, &mut p, label, groups);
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
        self.profile_step(device, queue, &mut p, "copy_buffer", 0);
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
