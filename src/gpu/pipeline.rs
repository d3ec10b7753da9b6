//! Compiled compute pipelines, keyed by kernel name, entry point and override constants.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// How a kernel uses one storage binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    Read,
    ReadWrite,
}

/// A WGSL kernel family: one file in `shaders/`, one entry point, an explicit binding layout
/// (storage buffers in order, then one uniform buffer of parameters at the next binding).
#[derive(Debug, Clone, Copy)]
pub struct Kernel {
    pub name: &'static str,
    pub source: &'static str,
    pub entry: &'static str,
    pub storage: &'static [Access],
    /// Whether binding `storage.len()` is a uniform parameter block.
    pub has_params: bool,
}

pub(crate) struct CompiledKernel {
    pub pipeline: wgpu::ComputePipeline,
    pub layout: wgpu::BindGroupLayout,
}

#[derive(Default)]
pub(crate) struct PipelineCache {
    map: Mutex<HashMap<String, Arc<CompiledKernel>>>,
}

impl PipelineCache {
    pub fn get(
        &self,
        device: &wgpu::Device,
        kernel: &Kernel,
        constants: &[(&str, f64)],
        defines: &str,
    ) -> Arc<CompiledKernel> {
        let mut key = format!("{}::{}", kernel.name, kernel.entry);
        for (k, v) in constants {
            key += &format!(";{k}={v}");
        }
        if !defines.is_empty() {
            key += "|";
            key += defines;
        }
        if let Some(c) = self.map.lock().unwrap().get(&key) {
            return c.clone();
        }
        let mut entries: Vec<wgpu::BindGroupLayoutEntry> = kernel
            .storage
            .iter()
            .enumerate()
            .map(|(i, a)| wgpu::BindGroupLayoutEntry {
                binding: i as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage {
                        read_only: *a == Access::Read,
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        if kernel.has_params {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding: kernel.storage.len() as u32,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some(kernel.name),
            entries: &entries,
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some(kernel.name),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let source = if defines.is_empty() {
            kernel.source.to_string()
        } else {
            format!("{defines}\n{}", kernel.source)
        };
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(kernel.name),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        });
        let consts: Vec<(&str, f64)> = constants.to_vec();
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(kernel.name),
            layout: Some(&pl),
            module: &module,
            entry_point: Some(kernel.entry),
            compilation_options: wgpu::PipelineCompilationOptions {
                constants: &consts,
                zero_initialize_workgroup_memory: false,
            },
            cache: None,
        });
        let c = Arc::new(CompiledKernel { pipeline, layout });
        self.map.lock().unwrap().insert(key, c.clone());
        c
    }
}
