//! The wgpu side of the viewer: pipelines for points (squares or single pixels) and frustum
//! lines, drawn into a render pass the caller owns (a window's surface) or into an offscreen
//! texture read back as an RGBA8 image. The device and queue are always the caller's.

use anyhow::{Context, Result, bail};
use glam::Mat4;
use wgpu::util::DeviceExt;

use super::camera::ViewCamera;
use super::scene_data::SceneData;
use super::style::{Drawing, Style, Vertex, frustum_depth};

/// The depth attachment every pass the renderer draws into must have.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// The offscreen target: the colours go to the PNG unchanged (no sRGB encoding).
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Behind everything: a dark grey-blue, far from any frustum colour.
pub const BACKGROUND: [u8; 4] = [20, 20, 26, 255];

const SHADER: &str = include_str!("../../shaders/view.wgsl");

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct ViewUniform {
    clip_from_world: [f32; 16],
    viewport: [f32; 2],
    point_size: f32,
    _pad: f32,
}

/// The pipelines, built once per target format.
pub struct Renderer {
    squares: wgpu::RenderPipeline,
    pixels: wgpu::RenderPipeline,
    lines: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
}

/// A [`Drawing`] on the device, with its view uniform.
pub struct GpuDrawing {
    points: Option<wgpu::Buffer>,
    point_count: u32,
    /// The points drawn: a range of the uploaded ones (a viewer whose points are in confidence
    /// order filters them by moving its start).
    point_range: std::ops::Range<u32>,
    lines: Option<wgpu::Buffer>,
    line_vertices: u32,
    uniform: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    point_size: f32,
}

const ATTRIBUTES: [wgpu::VertexAttribute; 2] =
    wgpu::vertex_attr_array![0 => Float32x3, 1 => Unorm8x4];

fn vertex_layout(step_mode: wgpu::VertexStepMode) -> wgpu::VertexBufferLayout<'static> {
    wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<Vertex>() as u64,
        step_mode,
        attributes: &ATTRIBUTES,
    }
}

impl Renderer {
    /// Pipelines drawing into `color_format` with a [`DEPTH_FORMAT`] depth attachment.
    pub fn new(device: &wgpu::Device, color_format: wgpu::TextureFormat) -> Renderer {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("view.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view uniform"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("view"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let make = |entry: &str, step: wgpu::VertexStepMode, topology| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(entry),
                layout: Some(&pipeline_layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    buffers: &[Some(vertex_layout(step))],
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    cull_mode: None,
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(true),
                    depth_compare: Some(wgpu::CompareFunction::Less),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some("fs_color"),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: color_format,
                        blend: None,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        use wgpu::PrimitiveTopology as T;
        use wgpu::VertexStepMode as S;
        Renderer {
            squares: make("vs_square", S::Instance, T::TriangleStrip),
            pixels: make("vs_vertex", S::Vertex, T::PointList),
            lines: make("vs_vertex", S::Vertex, T::LineList),
            layout,
        }
    }

    /// Uploads `drawing`'s vertices. Refuses a drawing larger than the device's buffers.
    pub fn upload(&self, device: &wgpu::Device, drawing: &Drawing) -> Result<GpuDrawing> {
        let max = device.limits().max_buffer_size;
        let buffer = |what: &str, v: &[Vertex]| -> Result<Option<wgpu::Buffer>> {
            if v.is_empty() {
                return Ok(None);
            }
            let bytes = std::mem::size_of_val(v) as u64;
            if bytes > max || v.len() > u32::MAX as usize {
                bail!(
                    "{} {what} need {bytes} bytes, more than this device's largest buffer \
                     ({max} bytes); filter them (--conf-percentile) to draw them",
                    v.len()
                );
            }
            Ok(Some(device.create_buffer_init(
                &wgpu::util::BufferInitDescriptor {
                    label: Some(what),
                    contents: bytemuck::cast_slice(v),
                    usage: wgpu::BufferUsages::VERTEX,
                },
            )))
        };
        let uniform = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view uniform"),
            size: std::mem::size_of::<ViewUniform>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view uniform"),
            layout: &self.layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        Ok(GpuDrawing {
            points: buffer("points", &drawing.points)?,
            point_count: drawing.points.len() as u32,
            point_range: 0..drawing.points.len() as u32,
            lines: buffer("frustum vertices", &drawing.lines)?,
            line_vertices: drawing.lines.len() as u32,
            uniform,
            bind_group,
            point_size: 1.0,
        })
    }

    /// Sets the view for the next [`Renderer::draw`] of `d`: the clip matrix, the target's size
    /// in pixels and the points' size in pixels (1: single pixels).
    pub fn set_view(
        &self,
        queue: &wgpu::Queue,
        d: &mut GpuDrawing,
        clip_from_world: Mat4,
        target_size: (u32, u32),
        point_size: f32,
    ) {
        d.point_size = point_size;
        let u = ViewUniform {
            clip_from_world: clip_from_world.to_cols_array(),
            viewport: [target_size.0 as f32, target_size.1 as f32],
            point_size,
            _pad: 0.0,
        };
        queue.write_buffer(&d.uniform, 0, bytemuck::bytes_of(&u));
    }

    /// Records `d` into the caller's pass (a colour target of this renderer's format and a
    /// [`DEPTH_FORMAT`] depth attachment).
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, d: &GpuDrawing) {
        pass.set_bind_group(0, &d.bind_group, &[]);
        if let Some(b) = &d.lines {
            pass.set_pipeline(&self.lines);
            pass.set_vertex_buffer(0, b.slice(..));
            pass.draw(0..d.line_vertices, 0..1);
        }
        if let Some(b) = &d.points {
            pass.set_vertex_buffer(0, b.slice(..));
            if d.point_size <= 1.0 {
                pass.set_pipeline(&self.pixels);
                pass.draw(d.point_range.clone(), 0..1);
            } else {
                pass.set_pipeline(&self.squares);
                pass.draw(0..4, d.point_range.clone());
            }
        }
    }

    /// Draws `d` into an offscreen `width × height` texture (this renderer must be built for
    /// [`OFFSCREEN_FORMAT`]) and reads it back. Every GPU resource it makes is freed on return.
    pub fn render_offscreen(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        d: &GpuDrawing,
        width: u32,
        height: u32,
    ) -> Result<image::RgbaImage> {
        let max = device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            bail!("a {width}×{height} picture is outside this device's 1–{max} pixels per side");
        }
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = |format, usage, label| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let color = texture(
            OFFSCREEN_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            "view colour",
        );
        let depth = texture(
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            "view depth",
        );
        let color_view = color.create_view(&Default::default());
        let depth_view = depth.create_view(&Default::default());
        let mut enc = device.create_command_encoder(&Default::default());
        {
            let mut pass = begin_scene_pass(&mut enc, &color_view, &depth_view);
            self.draw(&mut pass, d);
        }
        let readback = Readback::record(device, &mut enc, &color);
        queue.submit([enc.finish()]);
        readback.finish(device)
    }
}

/// A render pass for [`Renderer::draw`]: `color` cleared to [`BACKGROUND`], `depth` (of
/// [`DEPTH_FORMAT`]) cleared to the far plane and not kept.
pub fn begin_scene_pass<'e>(
    enc: &'e mut wgpu::CommandEncoder,
    color: &wgpu::TextureView,
    depth: &wgpu::TextureView,
) -> wgpu::RenderPass<'e> {
    let bg = |c: u8| c as f64 / 255.0;
    enc.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some("view"),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: color,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color {
                    r: bg(BACKGROUND[0]),
                    g: bg(BACKGROUND[1]),
                    b: bg(BACKGROUND[2]),
                    a: 1.0,
                }),
                store: wgpu::StoreOp::Store,
            },
        })],
        depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
            view: depth,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Discard,
            }),
            stencil_ops: None,
        }),
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    })
}

/// A colour texture's copy into a buffer, recorded in the caller's encoder, read back as an RGBA8
/// image once the commands are submitted.
pub struct Readback {
    buffer: wgpu::Buffer,
    width: u32,
    height: u32,
    padded_row: u32,
    /// The texture stores blue first (a window's surface): swapped to RGBA on reading.
    bgra: bool,
}

impl Readback {
    /// Records the copy of `texture` (4 bytes a pixel, RGBA or BGRA; it must allow `COPY_SRC`).
    pub fn record(
        device: &wgpu::Device,
        enc: &mut wgpu::CommandEncoder,
        texture: &wgpu::Texture,
    ) -> Readback {
        let (width, height) = (texture.width(), texture.height());
        // Rows of a texture→buffer copy start at multiples of 256 bytes.
        let padded_row = (width * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view readback"),
            size: padded_row as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded_row),
                    rows_per_image: Some(height),
                },
            },
            texture.size(),
        );
        let bgra = matches!(
            texture.format(),
            wgpu::TextureFormat::Bgra8Unorm | wgpu::TextureFormat::Bgra8UnormSrgb
        );
        Readback {
            buffer,
            width,
            height,
            padded_row,
            bgra,
        }
    }

    /// Waits for the copy (its commands must have been submitted) and reads the image.
    pub fn finish(self, device: &wgpu::Device) -> Result<image::RgbaImage> {
        let slice = self.buffer.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .context("waiting for the render")?;
        rx.recv()
            .context("reading the render back")?
            .context("reading the render back")?;
        let row = (self.width * 4) as usize;
        let mut pixels = Vec::with_capacity(row * self.height as usize);
        {
            let mapped = slice
                .get_mapped_range()
                .context("reading the render back")?;
            for r in mapped.chunks_exact(self.padded_row as usize) {
                pixels.extend_from_slice(&r[..row]);
            }
        }
        self.buffer.unmap();
        if self.bgra {
            for p in pixels.chunks_exact_mut(4) {
                p.swap(0, 2);
            }
        }
        Ok(image::RgbaImage::from_raw(self.width, self.height, pixels)
            .expect("width × height × 4 bytes"))
    }
}

impl GpuDrawing {
    /// How many points were uploaded.
    pub fn point_count(&self) -> u32 {
        self.point_count
    }

    /// Draws only the uploaded points `range` (clamped to those uploaded) from now on.
    pub fn set_point_range(&mut self, range: std::ops::Range<u32>) {
        let end = range.end.min(self.point_count);
        self.point_range = range.start.min(end)..end;
    }
}

/// Where a picture is taken from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewChoice {
    /// Through frame K's own camera.
    Camera(usize),
    /// Around the scene's centre, azimuth and elevation in degrees (see [`ViewCamera::orbit`]).
    Orbit { azimuth: f64, elevation: f64 },
    /// [`ViewCamera::preview`].
    Preview,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    pub view: ViewChoice,
    /// `None`: frame K's photo size for [`ViewChoice::Camera`], else [`DEFAULT_SIZE`].
    pub size: Option<(u32, u32)>,
    /// Side of a point's square in pixels (1: single pixels).
    pub point_size: f32,
    pub style: Style,
}

/// The size of orbit and preview pictures when none is asked for.
pub const DEFAULT_SIZE: (u32, u32) = (960, 720);

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            view: ViewChoice::Preview,
            size: None,
            point_size: 2.0,
            style: Style::default(),
        }
    }
}

impl RenderOptions {
    /// The camera and picture size these options give for `scene`.
    pub fn camera(&self, scene: &SceneData) -> Result<ViewCamera> {
        let size = |default: (u32, u32)| self.size.unwrap_or(default);
        Ok(match self.view {
            ViewChoice::Camera(k) => {
                let Some(cam) = scene.cameras.get(k) else {
                    bail!(
                        "camera {k} does not exist: {} lists frames 0–{}",
                        scene.dir.join("cameras.json").display(),
                        scene.cameras.len() - 1
                    );
                };
                let (w, h) = size((cam.width, cam.height));
                ViewCamera::through(cam, w, h)
            }
            ViewChoice::Orbit { azimuth, elevation } => {
                let (w, h) = size(DEFAULT_SIZE);
                ViewCamera::orbit(
                    &scene.cameras[0],
                    super::camera::Bounds::of_scene(scene),
                    azimuth,
                    elevation,
                    w,
                    h,
                )
            }
            ViewChoice::Preview => {
                let (w, h) = size(DEFAULT_SIZE);
                ViewCamera::preview(scene, w, h)
            }
        })
    }
}

/// One picture of `scene` on the caller's device: the drawing, the camera, the offscreen render
/// and the read-back. Device errors (out of memory, validation) come back as errors.
pub fn render_image(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    scene: &SceneData,
    opts: &RenderOptions,
) -> Result<image::RgbaImage> {
    if !(opts.point_size.is_finite() && opts.point_size >= 1.0) {
        bail!("the point size {} is not at least 1 pixel", opts.point_size);
    }
    let camera = opts.camera(scene)?;
    let mut style = opts.style;
    if let ViewChoice::Camera(k) = opts.view {
        style.hide_frustum = Some(k);
    }
    let bounds = super::camera::Bounds::of_scene(scene);
    let drawing = Drawing::build(scene, &style, frustum_depth(bounds.radius))?;
    let (near, far) = camera.depth_range(drawing.positions());
    let size = (camera.pinhole.width, camera.pinhole.height);

    let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let invalid = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let renderer = Renderer::new(device, OFFSCREEN_FORMAT);
    let picture = renderer.upload(device, &drawing).and_then(|mut d| {
        renderer.set_view(
            queue,
            &mut d,
            camera.clip_from_world(near, far),
            size,
            opts.point_size,
        );
        renderer.render_offscreen(device, queue, &d, size.0, size.1)
    });
    if let Some(e) = pollster::block_on(invalid.pop()) {
        bail!("the render failed on the GPU: {e}");
    }
    if let Some(e) = pollster::block_on(oom.pop()) {
        bail!("the render ran out of GPU memory: {e}");
    }
    picture
}

/// `image` as PNG bytes.
pub fn png_bytes(image: &image::RgbaImage) -> Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut out, image::ImageFormat::Png)
        .context("encoding the PNG")?;
    Ok(out.into_inner())
}
