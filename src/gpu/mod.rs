//! The GPU backend: the wgpu device, tensors, allocator, WGSL kernels, and the [`crate::ops::Backend`]
//! implementation over them. Knows wgpu and WGSL, nothing about VGGT.

mod alloc;
mod backend;
mod context;
pub mod kernels;
mod pipeline;
mod recorder;
pub use recorder::{Profile, ProfileRow};
mod tensor;

pub use alloc::{BufferKind, GpuBuffer, MemoryStats, size_class};
pub use context::{
    AdapterClass, Gpu, GpuError, GpuOptions, KernelLimits, Result, is_software_adapter,
    list_adapters, numbered_adapter_names, optional_features, parse_bytes,
};
pub use pipeline::{Access, Kernel};
pub use tensor::{Binding, DType, Tensor};

impl Gpu {
    /// Records one kernel dispatch (submitted with the next flush/sync/readback).
    /// `storage` must match `kernel.storage` in order; `params` is the uniform block.
    pub fn launch(
        &self,
        kernel: &Kernel,
        constants: &[(&str, f64)],
        storage: &[&Binding<'_>],
        params: &[u8],
        workgroups: [u32; 3],
    ) -> Result<()> {
        self.launch_with_defines(kernel, constants, "", storage, params, workgroups)
    }

    /// As [`Gpu::launch`], with source text prepended to the kernel (e.g. `enable f16;` or
    /// `alias wtype = f16;` for a storage-type variant).
    pub fn launch_with_defines(
        &self,
        kernel: &Kernel,
        constants: &[(&str, f64)],
        defines: &str,
        storage: &[&Binding<'_>],
        params: &[u8],
        workgroups: [u32; 3],
    ) -> Result<()> {
        if storage.len() != kernel.storage.len() {
            return Err(GpuError::Validation(format!(
                "kernel {} takes {} storage bindings, got {}",
                kernel.name,
                kernel.storage.len(),
                storage.len()
            )));
        }
        let max = self.limits.max_workgroups_per_dim;
        if workgroups.iter().any(|&w| w > max) {
            return Err(GpuError::Validation(format!(
                "kernel {}: {workgroups:?} workgroups exceeds {max} per dimension",
                kernel.name
            )));
        }
        if workgroups.contains(&0) {
            return Ok(());
        }
        let compiled = self.pipelines.get(&self.device, kernel, constants, defines);
        let st: Vec<(&wgpu::Buffer, u64, u64)> = storage
            .iter()
            .map(|b| (b.buffer, b.byte_offset, b.byte_size))
            .collect();
        self.recorder.launch(
            &self.device,
            &self.queue,
            &compiled,
            kernel.name,
            &st,
            kernel.has_params.then_some(params),
            workgroups,
        )
    }

    /// Spreads `groups` workgroups over x and y so no dimension exceeds the device limit.
    /// Kernels recover the linear index as `wid.x + wid.y * nwg.x`.
    pub fn grid(&self, groups: u32) -> [u32; 3] {
        let max = self.limits.max_workgroups_per_dim;
        if groups <= max {
            [groups, 1, 1]
        } else {
            let y = groups.div_ceil(max);
            [groups.div_ceil(y), y, 1]
        }
    }

    pub fn memory(&self) -> MemoryStats {
        self.alloc.stats()
    }
}
