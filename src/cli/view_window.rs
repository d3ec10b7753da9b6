//! `davggt view`'s window, a thin shell in the binary (the library owns no event loop): winit for
//! the window and its input, egui (drawn by egui-wgpu) for the few controls, and the library's
//! [`LiveScene`] and [`Navigator`] for everything seen. The window owns its instance, adapter and
//! device, since its surface decides which adapter can present; what it draws is what
//! `davggt::view::render_image` draws for the same view.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use winit::application::ApplicationHandler;
use winit::dpi::PhysicalSize;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Window, WindowId};

use davggt::view::navigation::DEGREES_PER_PIXEL;
use davggt::view::render::{DEPTH_FORMAT, Readback, begin_scene_pass};
use davggt::view::{ColorMode, LiveScene, Navigator, SceneData, Style, ViewChoice, png_bytes};

/// How the window starts and whether it takes a picture or times itself.
#[derive(Debug, Clone)]
pub struct WindowOptions {
    pub view: ViewChoice,
    /// The window's inner size in physical pixels.
    pub size: (u32, u32),
    pub point_size: f32,
    pub style: Style,
    /// After this long, the next frame's scene (without the controls) is written as a PNG.
    pub screenshot: Option<(Duration, PathBuf)>,
    /// Close the window once the screenshot is written.
    pub exit_after_screenshot: bool,
    /// Draw this many frames as fast as they come, turning the orbit a little each, print the
    /// frame times and close.
    pub timed_frames: Option<u32>,
    /// The adapter to use: a substring of its name or backend (as `DAVGGT_ADAPTER`).
    pub adapter: Option<String>,
}

/// Opens the window on `scene` and runs until it is closed (or the screenshot or timed frames
/// are done). Errors on the way (no display, no adapter that can present) come back as errors.
pub fn run(scene: SceneData, opts: WindowOptions) -> Result<()> {
    if opts.size.0 == 0 || opts.size.1 == 0 {
        bail!("the window must be at least 1×1 pixels");
    }
    let event_loop = EventLoop::new().context(
        "opening a window needs a display (an X11 DISPLAY or a Wayland WAYLAND_DISPLAY); \
         `davggt render` draws pictures without one",
    )?;
    let mut app = App {
        scene: Some(scene),
        opts,
        viewer: None,
        error: None,
    };
    event_loop
        .run_app(&mut app)
        .context("the window's event loop")?;
    match app.error {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

struct App {
    scene: Option<SceneData>,
    opts: WindowOptions,
    viewer: Option<Viewer>,
    error: Option<anyhow::Error>,
}

impl App {
    fn fail(&mut self, event_loop: &ActiveEventLoop, e: anyhow::Error) {
        self.error = Some(e);
        event_loop.exit();
    }
}

impl ApplicationHandler for App {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        let Some(scene) = self.scene.take() else {
            return;
        };
        match Viewer::open(event_loop, scene, &self.opts) {
            Ok(v) => {
                v.window.request_redraw();
                self.viewer = Some(v);
            }
            Err(e) => self.fail(event_loop, e),
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        let Some(v) = self.viewer.as_mut() else {
            return;
        };
        match v.on_event(&event) {
            Ok(Flow::Go) => {}
            Ok(Flow::Exit) => event_loop.exit(),
            Err(e) => self.fail(event_loop, e),
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        let Some(v) = self.viewer.as_mut() else {
            return;
        };
        if v.timed.is_some() {
            event_loop.set_control_flow(ControlFlow::Poll);
            v.window.request_redraw();
            return;
        }
        let now = Instant::now();
        if v.settle_at.is_some_and(|t| now >= t) {
            // The view has stopped moving: one frame with every point.
            v.settle_at = None;
            v.window.request_redraw();
        }
        let shot_due = v.screenshot.as_ref().map(|s| v.opened + s.0);
        if shot_due.is_some_and(|t| now >= t) {
            v.window.request_redraw();
        }
        let wake = [v.settle_at, shot_due.filter(|t| *t > now)]
            .into_iter()
            .flatten()
            .min();
        event_loop.set_control_flow(match wake {
            Some(t) => ControlFlow::WaitUntil(t),
            None => ControlFlow::Wait,
        });
    }
}

enum Flow {
    Go,
    Exit,
}

/// Frame times of a timed run.
struct Timed {
    /// Frames with every point, then as many while moving.
    frames: u32,
    /// Degrees the orbit turns each frame.
    step: f64,
    times: Vec<Duration>,
}

/// Frames within this long of the last move draw at most [`MOVING_POINTS`].
const SETTLE: Duration = Duration::from_millis(250);
/// The points drawn while the view moves: the most confident this many of those kept, so that a
/// software renderer still follows the pointer (lavapipe draws them in about a fifth of the time
/// a million take).
const MOVING_POINTS: usize = 200_000;

struct Viewer {
    window: Arc<Window>,
    surface: wgpu::Surface<'static>,
    device: wgpu::Device,
    queue: wgpu::Queue,
    adapter_name: String,
    config: wgpu::SurfaceConfiguration,
    depth: wgpu::TextureView,
    live: LiveScene,
    nav: Navigator,
    /// The style the controls ask for (applied before each frame).
    style: Style,
    point_size: f32,
    percentile: f64,
    look_at: usize,
    has_conf: bool,
    has_frame: bool,
    /// A style the scene refused (too many points for a buffer, say), shown in the controls.
    style_error: Option<String>,
    egui: egui::Context,
    egui_state: egui_winit::State,
    egui_renderer: egui_wgpu::Renderer,
    pointer: Option<(f64, f64)>,
    turning: bool,
    panning: bool,
    shift: bool,
    opened: Instant,
    screenshot: Option<(Duration, PathBuf)>,
    exit_after_screenshot: bool,
    timed: Option<Timed>,
    /// Until then the view counts as moving (fewer points drawn); then one full frame.
    settle_at: Option<Instant>,
    /// The last frame's drawing time, for the controls.
    last_frame: Duration,
}

/// The surface format: one without sRGB encoding, so that the colours written are the colours
/// shown, as in the PNG of `davggt render` (egui-wgpu also wants a linear target).
fn pick_format(caps: &wgpu::SurfaceCapabilities) -> Option<wgpu::TextureFormat> {
    use wgpu::TextureFormat as F;
    [F::Bgra8Unorm, F::Rgba8Unorm]
        .into_iter()
        .find(|f| caps.formats.contains(f))
}

impl Viewer {
    fn open(
        event_loop: &ActiveEventLoop,
        scene: SceneData,
        opts: &WindowOptions,
    ) -> Result<Viewer> {
        let title = format!("davggt view — {}", scene.dir.display());
        let window = Arc::new(
            event_loop
                .create_window(
                    Window::default_attributes()
                        .with_title(title)
                        .with_inner_size(PhysicalSize::new(opts.size.0, opts.size.1)),
                )
                .context("creating the window")?,
        );
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_with_display_handle(
            Box::new(window.clone()),
        ));
        let surface = instance
            .create_surface(window.clone())
            .context("creating a wgpu surface for the window")?;
        let adapter =
            pollster::block_on(pick_adapter(&instance, &surface, opts.adapter.as_deref()))?;
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("davggt view"),
            required_features: wgpu::Features::empty(),
            // The defaults cap buffers at 256 MiB: a big cloud needs what the adapter has.
            required_limits: adapter.limits(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .with_context(|| format!("opening a device on {}", info.name))?;
        let caps = surface.get_capabilities(&adapter);
        let Some(format) = pick_format(&caps) else {
            bail!(
                "the window's surface on {} offers no 8-bit unorm format (it offers {:?})",
                info.name,
                caps.formats
            );
        };
        let mut usage = wgpu::TextureUsages::RENDER_ATTACHMENT;
        if opts.screenshot.is_some() {
            if !caps.usages.contains(wgpu::TextureUsages::COPY_SRC) {
                bail!(
                    "--screenshot-after: the window's surface on {} cannot be read back \
                     (no COPY_SRC usage)",
                    info.name
                );
            }
            usage |= wgpu::TextureUsages::COPY_SRC;
        }
        let size = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage,
            format,
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: if opts.timed_frames.is_some() {
                wgpu::PresentMode::AutoNoVsync
            } else {
                wgpu::PresentMode::AutoVsync
            },
            desired_maximum_frame_latency: 2,
            alpha_mode: caps.alpha_modes[0],
            view_formats: vec![],
            ..surface
                .get_default_config(&adapter, size.width.max(1), size.height.max(1))
                .context("the window's surface does not work with this adapter")?
        };
        surface.configure(&device, &config);
        let depth = depth_view(&device, config.width, config.height);
        let has_conf = scene.points.conf.is_some();
        let has_frame = scene.points.frame.is_some();
        let nav = Navigator::new(&scene, opts.view, (config.width, config.height))?;
        let mut style = opts.style;
        if let ViewChoice::Camera(k) = opts.view {
            style.hide_frustum = Some(k);
        }
        let live = LiveScene::new(&device, format, scene, style)?;
        let egui = egui::Context::default();
        let max_side = device.limits().max_texture_dimension_2d as usize;
        let egui_state = egui_winit::State::new(
            egui.clone(),
            egui::ViewportId::ROOT,
            &window,
            Some(window.scale_factor() as f32),
            None,
            Some(max_side),
        );
        let egui_renderer = egui_wgpu::Renderer::new(&device, format, Default::default());
        let timed = opts.timed_frames.map(|n| Timed {
            frames: n,
            step: 360.0 / n as f64,
            times: Vec::new(),
        });
        Ok(Viewer {
            window,
            surface,
            device,
            queue,
            adapter_name: info.name,
            config,
            depth,
            nav,
            style,
            point_size: opts.point_size,
            percentile: opts.style.conf_percentile.unwrap_or(0.0),
            look_at: match opts.view {
                ViewChoice::Camera(k) => k,
                _ => 0,
            },
            has_conf,
            has_frame,
            style_error: None,
            live,
            egui,
            egui_state,
            egui_renderer,
            pointer: None,
            turning: false,
            panning: false,
            shift: false,
            opened: Instant::now(),
            screenshot: opts.screenshot.clone(),
            exit_after_screenshot: opts.exit_after_screenshot,
            timed,
            settle_at: None,
            last_frame: Duration::ZERO,
        })
    }

    fn size(&self) -> (u32, u32) {
        (self.config.width, self.config.height)
    }

    fn on_event(&mut self, event: &WindowEvent) -> Result<Flow> {
        let response = self.egui_state.on_window_event(&self.window, event);
        if response.repaint {
            self.window.request_redraw();
        }
        let mut flow = Flow::Go;
        let mut moved = false;
        match event {
            WindowEvent::CloseRequested => return Ok(Flow::Exit),
            WindowEvent::Resized(size) => {
                self.config.width = size.width.max(1);
                self.config.height = size.height.max(1);
                self.surface.configure(&self.device, &self.config);
                self.depth = depth_view(&self.device, self.config.width, self.config.height);
                self.window.request_redraw();
            }
            WindowEvent::RedrawRequested => return self.redraw(),
            WindowEvent::ModifiersChanged(m) => self.shift = m.state().shift_key(),
            WindowEvent::MouseInput { state, button, .. } => {
                let down = *state == ElementState::Pressed && !response.consumed;
                match button {
                    MouseButton::Left => self.turning = down,
                    MouseButton::Right | MouseButton::Middle => self.panning = down,
                    _ => {}
                }
            }
            WindowEvent::CursorMoved { position, .. } => {
                let p = (position.x, position.y);
                if let Some(last) = self.pointer {
                    let (dx, dy) = (p.0 - last.0, p.1 - last.1);
                    if self.panning || (self.turning && self.shift) {
                        self.nav.pan(dx, dy, self.size());
                        moved = true;
                    } else if self.turning {
                        self.nav.turn(dx, dy);
                        moved = true;
                    }
                }
                self.pointer = Some(p);
            }
            WindowEvent::CursorLeft { .. } => self.pointer = None,
            WindowEvent::MouseWheel { delta, .. } if !response.consumed => {
                let steps = match delta {
                    MouseScrollDelta::LineDelta(_, y) => *y as f64,
                    MouseScrollDelta::PixelDelta(p) => p.y / 40.0,
                };
                self.nav.zoom(0.85f64.powf(steps));
                moved = true;
            }
            WindowEvent::KeyboardInput { event, .. }
                if event.state == ElementState::Pressed && !response.consumed =>
            {
                flow = self.on_key(&event.logical_key);
                moved = true;
            }
            _ => {}
        }
        if moved {
            self.settle_at = Some(Instant::now() + SETTLE);
            self.window.request_redraw();
        }
        Ok(flow)
    }

    fn on_key(&mut self, key: &Key) -> Flow {
        match key.as_ref() {
            Key::Named(NamedKey::Escape) | Key::Character("q") => return Flow::Exit,
            Key::Character("f") => self.nav.fit(self.size()),
            Key::Character("n") | Key::Named(NamedKey::ArrowRight) => self.nav.next_camera(),
            Key::Character("p") | Key::Named(NamedKey::ArrowLeft) => self.nav.previous_camera(),
            Key::Character("+") | Key::Character("=") => {
                self.point_size = (self.point_size + 1.0).min(MAX_POINT_SIZE)
            }
            Key::Character("-") => self.point_size = (self.point_size - 1.0).max(1.0),
            Key::Character("c") => {
                self.style.color = match self.style.color {
                    ColorMode::Rgb if self.has_frame => ColorMode::Frame,
                    ColorMode::Rgb | ColorMode::Frame if self.has_conf => ColorMode::Confidence,
                    _ => ColorMode::Rgb,
                }
            }
            _ => {}
        }
        Flow::Go
    }

    /// The controls: colours, the confidence filter, point size, cameras.
    fn controls(&mut self, ui: &mut egui::Ui) {
        let drawn = self.live.drawn_points();
        let total = self.live.scene().points.len();
        egui::Window::new("davggt view")
            .default_pos([8.0, 8.0])
            .resizable(false)
            .show(ui.ctx(), |ui| {
                ui.horizontal(|ui| {
                    ui.label("colour");
                    ui.radio_value(&mut self.style.color, ColorMode::Rgb, "photo");
                    ui.add_enabled_ui(self.has_frame, |ui| {
                        ui.radio_value(&mut self.style.color, ColorMode::Frame, "frame");
                    });
                    ui.add_enabled_ui(self.has_conf, |ui| {
                        ui.radio_value(&mut self.style.color, ColorMode::Confidence, "confidence");
                    });
                });
                if self.has_conf {
                    let slider = egui::Slider::new(&mut self.percentile, 0.0..=100.0)
                        .text("confidence percentile");
                    if ui.add(slider).changed() {
                        self.style.conf_percentile = Some(self.percentile);
                    }
                }
                ui.add(
                    egui::Slider::new(&mut self.point_size, 1.0..=MAX_POINT_SIZE)
                        .step_by(1.0)
                        .text("point size (px)"),
                );
                ui.separator();
                let n = self.nav.frame_count();
                ui.label(match self.nav.through() {
                    Some(k) => format!("through camera {k} of {n}"),
                    None => format!("orbit ({n} cameras)"),
                });
                ui.horizontal(|ui| {
                    if ui.button("< previous (P)").clicked() {
                        self.nav.previous_camera();
                    }
                    if ui.button("next (N) >").clicked() {
                        self.nav.next_camera();
                    }
                    if ui.button("fit (F)").clicked() {
                        let size = (self.config.width, self.config.height);
                        self.nav.fit(size);
                    }
                });
                ui.horizontal(|ui| {
                    ui.add(egui::DragValue::new(&mut self.look_at).range(0..=n - 1));
                    if ui.button("look through camera").clicked() {
                        let _ = self.nav.look_through(self.look_at);
                    }
                });
                ui.separator();
                ui.label(format!(
                    "{drawn} of {total} points · {:.1} ms a frame · {}",
                    self.last_frame.as_secs_f64() * 1e3,
                    self.adapter_name
                ));
                ui.label("drag: turn · right drag or shift: pan · wheel: zoom · C: colours");
                if let Some(e) = &self.style_error {
                    ui.colored_label(egui::Color32::LIGHT_RED, e);
                }
            });
    }

    fn free_textures(&mut self, ids: &[egui::TextureId]) {
        for id in ids {
            self.egui_renderer.free_texture(id);
        }
    }

    fn redraw(&mut self) -> Result<Flow> {
        let start = Instant::now();
        if let Some(t) = &self.timed {
            self.nav.turn(-t.step / DEGREES_PER_PIXEL, 0.0);
        }

        let raw = self.egui_state.take_egui_input(&self.window);
        // A handle of its own (egui's context is shared): the controls borrow the viewer.
        let egui = self.egui.clone();
        let mut output = egui.run_ui(raw, |ui| self.controls(ui));
        // egui's textures change before its shapes are drawn; those it frees go after the frame.
        for (id, deltas) in output.textures_delta.set.drain() {
            for delta in &deltas {
                self.egui_renderer
                    .update_texture(&self.device, &self.queue, id, delta);
            }
        }
        let freed: Vec<_> = output.textures_delta.free.drain().collect();
        self.egui_state
            .handle_platform_output(&self.window, output.platform_output);
        let shapes = self.egui.tessellate(output.shapes, output.pixels_per_point);
        if output
            .viewport_output
            .get(&egui::ViewportId::ROOT)
            .is_some_and(|v| v.repaint_delay.is_zero())
        {
            self.window.request_redraw();
        }

        // The frustum looked through would frame the picture: it is left out, as in `render`.
        self.style.hide_frustum = self.nav.through();
        if self.style != self.live.style() && self.timed.is_none() {
            // A slider being dragged moves the picture as a drag of the view does.
            self.settle_at = Some(Instant::now() + SETTLE);
        }
        // A timed run's frames after the first 1 + N count as moving.
        let moving = match &self.timed {
            Some(t) => t.times.len() > t.frames as usize,
            None => self.settle_at.is_some_and(|t| Instant::now() < t),
        };
        self.live.set_point_budget(moving.then_some(MOVING_POINTS));
        if self.style != self.live.style() {
            match self.live.set_style(&self.device, self.style) {
                Ok(()) => self.style_error = None,
                Err(e) => {
                    self.style_error = Some(format!("{e:#}"));
                    self.style = self.live.style();
                }
            }
        }
        let size = self.size();
        let camera = self.nav.camera(size.0, size.1);
        self.live
            .set_view(&self.queue, &camera, size, self.point_size);

        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f)
            | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            wgpu::CurrentSurfaceTexture::Timeout | wgpu::CurrentSurfaceTexture::Occluded => {
                self.free_textures(&freed);
                return Ok(Flow::Go);
            }
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.free_textures(&freed);
                self.surface.configure(&self.device, &self.config);
                self.window.request_redraw();
                return Ok(Flow::Go);
            }
            wgpu::CurrentSurfaceTexture::Validation => {
                bail!("the window's surface refused the next frame (a validation error)")
            }
        };
        let view = frame.texture.create_view(&Default::default());
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = begin_scene_pass(&mut enc, &view, &self.depth);
            self.live.draw(&mut pass);
        }
        let shot_due = self
            .screenshot
            .as_ref()
            .is_some_and(|(after, _)| self.opened.elapsed() >= *after);
        // The copy comes before the controls are drawn: the screenshot is the scene alone.
        let readback = shot_due.then(|| Readback::record(&self.device, &mut enc, &frame.texture));

        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [size.0, size.1],
            pixels_per_point: output.pixels_per_point,
        };
        let extra = self.egui_renderer.update_buffers(
            &self.device,
            &self.queue,
            &mut enc,
            &shapes,
            &screen,
        );
        {
            let pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("controls"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Load,
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            self.egui_renderer
                .render(&mut pass.forget_lifetime(), &shapes, &screen);
        }
        self.queue
            .submit(extra.into_iter().chain(std::iter::once(enc.finish())));
        self.free_textures(&freed);
        let mut flow = Flow::Go;
        if let Some(r) = readback {
            let picture = r.finish(&self.device)?;
            let (_, path) = self.screenshot.take().expect("a screenshot was due");
            davggt::io::atomic::write_bytes(&path, &png_bytes(&picture)?)
                .with_context(|| format!("writing the screenshot {}", path.display()))?;
            println!(
                "wrote {} ({}×{}, {} of {} point(s) drawn, on {})",
                path.display(),
                picture.width(),
                picture.height(),
                self.live.drawn_points(),
                self.live.scene().points.len(),
                self.adapter_name
            );
            if self.exit_after_screenshot {
                flow = Flow::Exit;
            }
        }
        self.queue.present(frame);
        if self.timed.is_some() {
            // The frame counts as drawn once the device has finished it.
            self.device
                .poll(wgpu::PollType::wait_indefinitely())
                .context("waiting for the frame")?;
        }
        self.last_frame = start.elapsed();
        if let Some(t) = &mut self.timed {
            t.times.push(self.last_frame);
            let n = t.frames as usize;
            // The first frame, which builds the pipelines, is left out.
            let report = |times: &[Duration], points: usize, what: &str| {
                println!(
                    "{}",
                    frame_report(times, points, size, &self.adapter_name, what)
                )
            };
            if t.times.len() == 1 + n {
                report(&t.times[1..], self.live.drawn_points(), "every point");
            }
            if t.times.len() == 1 + 2 * n {
                report(&t.times[1 + n..], self.live.drawn_points(), "while moving");
                flow = Flow::Exit;
            }
        }
        Ok(flow)
    }
}

/// The largest point size the controls offer, in pixels.
const MAX_POINT_SIZE: f32 = 16.0;

/// The line a timed run prints for `times`.
fn frame_report(
    times: &[Duration],
    points: usize,
    size: (u32, u32),
    adapter: &str,
    what: &str,
) -> String {
    let mut ms: Vec<f64> = times.iter().map(|t| t.as_secs_f64() * 1e3).collect();
    if ms.is_empty() {
        return "no frames timed".into();
    }
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len() as f64;
    format!(
        "{} frames ({what}: {points} points) at {}×{} on {adapter}: mean {mean:.1} ms, \
         median {:.1} ms, worst {:.1} ms a frame",
        ms.len(),
        size.0,
        size.1,
        ms[ms.len() / 2],
        ms[ms.len() - 1]
    )
}

fn depth_view(device: &wgpu::Device, width: u32, height: u32) -> wgpu::TextureView {
    device
        .create_texture(&wgpu::TextureDescriptor {
            label: Some("view depth"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
        .create_view(&Default::default())
}

/// The adapter named (a substring of its name or backend) or the one wgpu prefers, either way
/// one that can present to `surface`.
async fn pick_adapter(
    instance: &wgpu::Instance,
    surface: &wgpu::Surface<'_>,
    want: Option<&str>,
) -> Result<wgpu::Adapter> {
    let Some(name) = want else {
        return instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: Some(surface),
                apply_limit_buckets: false,
            })
            .await
            .context("no GPU adapter can draw into this window");
    };
    let needle = name.to_lowercase();
    let mut names = Vec::new();
    for a in instance.enumerate_adapters(wgpu::Backends::all()).await {
        let info = a.get_info();
        let label = format!("{} ({:?})", info.name, info.backend);
        if label.to_lowercase().contains(&needle) && a.is_surface_supported(surface) {
            return Ok(a);
        }
        names.push(label);
    }
    bail!(
        "no adapter matching {name:?} can draw into this window (adapters: {})",
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join(", ")
        }
    )
}
