//! The GPU context: a wgpu device and queue (ours or the caller's), the limits that shape every
//! kernel launch, the allocator and the pipeline cache.

use std::sync::Arc;

use super::alloc::Allocator;
use super::pipeline::PipelineCache;
use super::recorder::Recorder;

/// Errors from the GPU layer. Every variant says what was asked and what the device allows.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no GPU adapter found{0}; on a machine without a GPU install Mesa's Vulkan driver (apt-get install mesa-vulkan-drivers)"
    )]
    NoAdapter(String),
    #[error("requesting the device failed: {0}")]
    RequestDevice(String),
    #[error("the device lacks required feature(s): {0}")]
    MissingFeatures(String),
    #[error("the device limit {name} is {have}, davggt needs at least {need}")]
    LimitTooLow {
        name: &'static str,
        have: u64,
        need: u64,
    },
    #[error(
        "buffer of {bytes} bytes for {what} exceeds the device's max_buffer_size of {limit} bytes"
    )]
    BufferTooLarge {
        what: String,
        bytes: u64,
        limit: u64,
    },
    #[error(
        "out of GPU memory: {what} needs {bytes} more bytes with {live} in use, over the \
         {budget}-byte budget; fewer frames per pass (smaller chunks) need less"
    )]
    OutOfMemory {
        what: String,
        bytes: u64,
        live: u64,
        budget: u64,
    },
    #[error("shape error in {op}: {msg}")]
    Shape { op: &'static str, msg: String },
    #[error("GPU validation error: {0}")]
    Validation(String),
    #[error("waiting for the GPU failed: {0}")]
    Poll(String),
    #[error("mapping a buffer for readback failed: {0}")]
    Map(String),
}

pub type Result<T> = std::result::Result<T, GpuError>;

/// Whether the adapter is a real GPU or a CPU implementation (lavapipe). Kernel launchers pick
/// their variant from this: GPU-style workgroup tiling is the wrong design on a CPU rasteriser.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdapterClass {
    Gpu,
    Cpu,
}

/// Options for [`Gpu::new_headless`].
#[derive(Debug, Clone, Default)]
pub struct GpuOptions {
    /// Substring of the adapter name or backend to pick (case-insensitive); `None`: wgpu's
    /// default choice.
    pub adapter: Option<String>,
    /// The adapter at this position of [`list_adapters`] (taking precedence over `adapter`):
    /// the only way to tell apart two adapters of the same name.
    pub adapter_index: Option<usize>,
    /// Cap the storage-binding size below the device's (tests use this to exercise the split
    /// paths on small tensors).
    pub max_binding_override: Option<u64>,
    /// Force a kernel class instead of the one implied by the adapter type.
    pub force_class: Option<AdapterClass>,
    /// Cap davggt's device memory (bytes). Allocations past it fail with a clear error instead
    /// of the driver's.
    pub memory_budget: Option<u64>,
    /// Time every kernel launch (see [`Gpu::profile`]); it serialises the queue.
    pub profile: bool,
    /// Open the device without subgroup operations even where the adapter has them (the tests
    /// use this to run the kernels written for devices without them).
    pub no_subgroups: bool,
    /// On the GPU class, run every Linear on the simple 64×64-tile kernel instead of the
    /// register-tiled one (the tests and `bench kernels` compare the two).
    pub simple_gpu_linear: bool,
}

/// Parses a byte size: a plain number, or one with a suffix K/M/G/T (powers of 1000) or
/// KiB/MiB/GiB/TiB (powers of 1024), case-insensitive; fractions allowed (`1.5GiB`).
pub fn parse_bytes(s: &str) -> std::result::Result<u64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let value: f64 = num
        .parse()
        .map_err(|_| format!("{s:?} is not a size (e.g. 6GiB, 512MiB, 8000000000)"))?;
    let mult = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1.0,
        "k" | "kb" => 1e3,
        "m" | "mb" => 1e6,
        "g" | "gb" => 1e9,
        "t" | "tb" => 1e12,
        "kib" => 1024.0,
        "mib" => 1024.0 * 1024.0,
        "gib" => 1024.0 * 1024.0 * 1024.0,
        "tib" => 1024.0 * 1024.0 * 1024.0 * 1024.0,
        u => {
            return Err(format!(
                "{s:?}: unknown unit {u:?} (K, M, G, T, KiB, MiB, GiB, TiB)"
            ));
        }
    };
    Ok((value * mult).round() as u64)
}

/// The limits the kernels plan around.
#[derive(Debug, Clone, Copy)]
pub struct KernelLimits {
    pub max_buffer_size: u64,
    pub max_storage_binding: u64,
    pub storage_offset_alignment: u64,
    pub max_workgroups_per_dim: u32,
    pub max_workgroup_storage: u32,
    pub max_invocations_per_workgroup: u32,
    pub max_storage_buffers_per_stage: u32,
}

/// One device, queue and everything davggt keeps per device. Cheap to clone (all `Arc`s).
#[derive(Clone)]
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub features: wgpu::Features,
    pub limits: KernelLimits,
    pub class: AdapterClass,
    /// See [`GpuOptions::simple_gpu_linear`].
    pub simple_gpu_linear: bool,
    pub alloc: Arc<Allocator>,
    pub(crate) pipelines: Arc<PipelineCache>,
    pub(crate) recorder: Arc<Recorder>,
    weights_f16: Arc<std::sync::atomic::AtomicBool>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu")
            .field("adapter", &self.info.name)
            .field("backend", &self.info.backend)
            .field("class", &self.class)
            .finish()
    }
}

/// Features davggt uses when present; none is required.
pub fn optional_features() -> wgpu::Features {
    wgpu::Features::SHADER_F16
        | wgpu::Features::SUBGROUP
        | wgpu::Features::TIMESTAMP_QUERY
        | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS
}

/// Every adapter wgpu can see (all backends), without opening a device. Blocking.
pub fn list_adapters() -> Vec<wgpu::AdapterInfo> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::all(),
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    });
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()))
        .into_iter()
        .map(|a| a.get_info())
        .collect()
}

/// `0: name (backend), 1: …` for an error naming the adapters there are.
fn numbered_adapters(adapters: &[wgpu::Adapter]) -> String {
    if adapters.is_empty() {
        return "none".into();
    }
    let infos: Vec<_> = adapters.iter().map(|a| a.get_info()).collect();
    numbered_adapter_names(&infos)
}

/// `0: name (backend), 1: …`: the adapters with their indices into [`list_adapters`].
pub fn numbered_adapter_names(infos: &[wgpu::AdapterInfo]) -> String {
    infos
        .iter()
        .enumerate()
        .map(|(i, a)| format!("{i}: {} ({:?})", a.name, a.backend))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Whether an adapter is a software renderer running on the CPU (Mesa's llvmpipe/lavapipe,
/// SwiftShader, Microsoft's WARP), where the native CPU backend does the same work faster.
pub fn is_software_adapter(info: &wgpu::AdapterInfo) -> bool {
    let name = info.name.to_lowercase();
    info.device_type == wgpu::DeviceType::Cpu
        || [
            "llvmpipe",
            "lavapipe",
            "swiftshader",
            "microsoft basic render",
            "warp",
        ]
        .iter()
        .any(|s| name.contains(s))
}

/// The smallest limits davggt's kernels are written against.
const MIN_STORAGE_BINDING: u64 = 16 << 20;
const MIN_STORAGE_BUFFERS: u32 = 8;

impl Gpu {
    /// Creates its own instance, adapter and device (headless; no surface, no event loop). This is
    /// a blocking convenience; embedders use [`Gpu::from_device`].
    pub fn new_headless(options: GpuOptions) -> Result<Gpu> {
        pollster::block_on(Self::new_headless_async(options))
    }

    pub async fn new_headless_async(options: GpuOptions) -> Result<Gpu> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::all(),
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let want = options.adapter.clone().filter(|s| !s.is_empty());
        let adapter = match (&want, options.adapter_index) {
            (_, Some(index)) => {
                let mut adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
                if index >= adapters.len() {
                    return Err(GpuError::NoAdapter(format!(
                        " at index {index} (available: {})",
                        numbered_adapters(&adapters)
                    )));
                }
                adapters.swap_remove(index)
            }
            (Some(name), None) => {
                let needle = name.to_lowercase();
                let adapters = instance.enumerate_adapters(wgpu::Backends::all()).await;
                let mut names = Vec::new();
                let mut found = None;
                for a in adapters {
                    let info = a.get_info();
                    let label = format!("{} ({:?})", info.name, info.backend);
                    if label.to_lowercase().contains(&needle) && found.is_none() {
                        found = Some(a);
                    }
                    names.push(label);
                }
                found.ok_or_else(|| {
                    GpuError::NoAdapter(format!(
                        " matching {name:?} (available: {})",
                        if names.is_empty() {
                            "none".to_string()
                        } else {
                            names.join(", ")
                        }
                    ))
                })?
            }
            (None, None) => instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                })
                .await
                .map_err(|e| GpuError::NoAdapter(format!(" ({e})")))?,
        };
        let mut features = adapter.features() & optional_features();
        if options.no_subgroups {
            features.remove(wgpu::Features::SUBGROUP);
        }
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("davggt"),
                required_features: features,
                // The defaults cap buffers at 256 MiB; VGGT needs what the adapter really has.
                required_limits: adapter.limits(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| GpuError::RequestDevice(e.to_string()))?;
        let mut gpu = Self::wrap(
            device,
            queue,
            adapter.get_info(),
            options.max_binding_override,
            options.profile,
        )?;
        if let Some(c) = options.force_class {
            gpu.class = c;
        }
        gpu.simple_gpu_linear = options.simple_gpu_linear;
        gpu.alloc.set_budget(options.memory_budget);
        Ok(gpu)
    }

    /// Wraps a device and queue the caller created (embedding in another wgpu application).
    /// davggt needs no optional feature; it checks the limits its kernels assume and names the
    /// first one that is too low.
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
    ) -> Result<Gpu> {
        Self::wrap(device, queue, info, None, false)
    }

    fn wrap(
        device: wgpu::Device,
        queue: wgpu::Queue,
        info: wgpu::AdapterInfo,
        max_binding_override: Option<u64>,
        profile: bool,
    ) -> Result<Gpu> {
        let l = device.limits();
        let check = |name: &'static str, have: u64, need: u64| {
            if have < need {
                Err(GpuError::LimitTooLow { name, have, need })
            } else {
                Ok(())
            }
        };
        check(
            "max_storage_buffer_binding_size",
            l.max_storage_buffer_binding_size,
            MIN_STORAGE_BINDING,
        )?;
        check(
            "max_storage_buffers_per_shader_stage",
            l.max_storage_buffers_per_shader_stage as u64,
            MIN_STORAGE_BUFFERS as u64,
        )?;
        check(
            "max_compute_invocations_per_workgroup",
            l.max_compute_invocations_per_workgroup as u64,
            256,
        )?;
        let mut max_storage_binding = l.max_storage_buffer_binding_size.min(l.max_buffer_size);
        if let Some(o) = max_binding_override {
            max_storage_binding = max_storage_binding.min(o);
        }
        let align = l.min_storage_buffer_offset_alignment as u64;
        // Bindings are cut at aligned offsets, so the usable size is a multiple of the alignment.
        max_storage_binding -= max_storage_binding % align.max(4);
        let limits = KernelLimits {
            max_buffer_size: l.max_buffer_size,
            max_storage_binding,
            storage_offset_alignment: align,
            max_workgroups_per_dim: l.max_compute_workgroups_per_dimension,
            max_workgroup_storage: l.max_compute_workgroup_storage_size,
            max_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
            max_storage_buffers_per_stage: l.max_storage_buffers_per_shader_stage,
        };
        let class = if info.device_type == wgpu::DeviceType::Cpu {
            AdapterClass::Cpu
        } else {
            AdapterClass::Gpu
        };
        let features = device.features();
        let alloc = Arc::new(Allocator::new(device.clone(), limits.max_buffer_size));
        let recorder = Arc::new(Recorder::new(&device, alloc.clone(), profile));
        Ok(Gpu {
            device,
            queue,
            info,
            features,
            limits,
            class,
            simple_gpu_linear: false,
            alloc,
            pipelines: Arc::new(PipelineCache::default()),
            recorder,
            weights_f16: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        })
    }

    /// Whether weights uploaded through `Backend::upload_weight` are kept as f16 (halving weight
    /// memory; kernels still compute in f32).
    pub fn weights_f16(&self) -> bool {
        self.weights_f16.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Keep weights in f16 storage where the adapter supports it. Returns whether it is on.
    pub fn set_weights_f16(&self, on: bool) -> bool {
        let on = on && self.has_f16();
        self.weights_f16
            .store(on, std::sync::atomic::Ordering::Relaxed);
        on
    }

    pub fn has_f16(&self) -> bool {
        self.features.contains(wgpu::Features::SHADER_F16)
    }

    /// Per-kernel wall time since the last reset, when `DAVGGT_PROFILE=1` was set at start-up.
    pub fn profile(&self) -> Option<super::recorder::Profile> {
        self.recorder.profile()
    }

    pub fn reset_profile(&self) {
        self.recorder.reset_profile()
    }

    /// Submits everything recorded so far (kernel launches are batched into one encoder).
    pub fn flush(&self) {
        self.recorder.flush(&self.device, &self.queue);
    }

    /// Submits and blocks until the GPU is idle. Blocking helper: not for a caller's render thread.
    pub fn sync(&self) -> Result<()> {
        self.flush();
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Poll(e.to_string()))
    }

    /// A human-readable report of the adapter, features and the limits that matter.
    pub fn describe(&self) -> String {
        let i = &self.info;
        let l = &self.limits;
        let mut s = String::new();
        s += &format!("adapter:   {}\n", i.name);
        s += &format!("backend:   {:?}\n", i.backend);
        s += &format!(
            "type:      {:?} (kernels: {:?} variants)\n",
            i.device_type, self.class
        );
        s += &format!("driver:    {} {}\n", i.driver, i.driver_info);
        s += &format!("vendor:    0x{:04x} device 0x{:04x}\n", i.vendor, i.device);
        let f = [
            ("shader-f16", wgpu::Features::SHADER_F16),
            ("subgroups", wgpu::Features::SUBGROUP),
            ("timestamps", wgpu::Features::TIMESTAMP_QUERY),
        ];
        let feats: Vec<String> = f
            .iter()
            .map(|(n, bit)| {
                format!(
                    "{n}={}",
                    if self.features.contains(*bit) {
                        "yes"
                    } else {
                        "no"
                    }
                )
            })
            .collect();
        s += &format!("features:  {}\n", feats.join(" "));
        s += &format!("max_buffer_size:                 {}\n", l.max_buffer_size);
        s += &format!(
            "max_storage_buffer_binding_size: {}\n",
            l.max_storage_binding
        );
        s += &format!(
            "min_storage_buffer_offset_align: {}\n",
            l.storage_offset_alignment
        );
        s += &format!(
            "max_workgroups_per_dimension:    {}\n",
            l.max_workgroups_per_dim
        );
        s += &format!(
            "max_workgroup_storage_size:      {}\n",
            l.max_workgroup_storage
        );
        s += &format!(
            "max_invocations_per_workgroup:   {}\n",
            l.max_invocations_per_workgroup
        );
        s += &format!(
            "max_storage_buffers_per_stage:   {}\n",
            l.max_storage_buffers_per_stage
        );
        s
    }
}
