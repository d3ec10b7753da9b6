//! A results folder drawn again and again as its style changes: the interactive viewer's
//! drawing, on the caller's device and into the caller's render pass.
//!
//! The points are held in confidence order, so that the confidence filter is where the drawn
//! range starts: moving the percentile slider changes two numbers, not a million vertices. Only
//! a change of colours (and of the filter while points are coloured by their confidence rank
//! among those drawn) builds and uploads the vertices again.

use std::ops::Range;

use anyhow::{Result, bail};
use glam::DVec3;

use super::camera::{Bounds, ViewCamera};
use super::render::{GpuDrawing, Renderer};
use super::scene_data::{Points, SceneData};
use super::style::{ColorMode, Drawing, Style, Vertex, confidence_threshold, frustum_depth};

pub struct LiveScene {
    /// The scene with its points sorted by confidence, ascending; points whose confidence is not
    /// a number come last.
    scene: SceneData,
    /// How many points have a confidence that is a number (all of them without confidences).
    with_conf: usize,
    bounds: Bounds,
    renderer: Renderer,
    drawing: GpuDrawing,
    /// The frustum vertices uploaded, for the depth range.
    lines: Vec<Vertex>,
    /// The style the upload was built for.
    built: Style,
    style: Style,
    /// Indices into `scene.points` of the points that pass the filter.
    kept: Range<usize>,
    /// At most this many points drawn (the most confident of those kept), for quick frames
    /// while the view moves.
    budget: Option<usize>,
}

impl LiveScene {
    /// Takes `scene` (its points are reordered) and uploads it in `style` for a colour target of
    /// `color_format` with a [`super::render::DEPTH_FORMAT`] depth attachment.
    pub fn new(
        device: &wgpu::Device,
        color_format: wgpu::TextureFormat,
        mut scene: SceneData,
        style: Style,
    ) -> Result<LiveScene> {
        // Before the sort: the bounds sample a big cloud with a stride, and the frustums' size
        // comes from them, as in `render_image` of the scene as read.
        let bounds = Bounds::of_scene(&scene);
        let with_conf = sort_by_confidence(&mut scene.points);
        let renderer = Renderer::new(device, color_format);
        let (drawing, lines) = upload(&renderer, device, &scene, &style, bounds)?;
        let mut live = LiveScene {
            scene,
            with_conf,
            bounds,
            renderer,
            drawing,
            lines,
            built: style,
            style,
            kept: 0..0,
            budget: None,
        };
        live.set_style(device, style)?;
        Ok(live)
    }

    /// The scene as held (points in confidence order).
    pub fn scene(&self) -> &SceneData {
        &self.scene
    }

    pub fn style(&self) -> Style {
        self.style
    }

    /// How many points are drawn.
    pub fn drawn_points(&self) -> usize {
        self.drawn().len()
    }

    /// How many points pass the confidence filter.
    pub fn kept_points(&self) -> usize {
        self.kept.len()
    }

    /// The points drawn: indices into [`LiveScene::scene`]'s points. Those kept by the filter,
    /// the most confident `budget` of them when a budget is set.
    pub fn drawn(&self) -> Range<usize> {
        match self.budget {
            Some(b) if b < self.kept.len() => self.kept.end - b..self.kept.end,
            _ => self.kept.clone(),
        }
    }

    /// Draws at most `budget` points from now on (`None`: all those kept): the most confident,
    /// which stand for the cloud while the view moves on a device too slow for all of them.
    pub fn set_point_budget(&mut self, budget: Option<usize>) {
        self.budget = budget;
        self.update_range();
    }

    /// The uploaded points to draw for [`LiveScene::drawn`].
    fn update_range(&mut self) {
        let drawn = self.drawn();
        // Coloured by confidence rank, the upload holds the kept points alone (the filter was
        // applied to rank among them); otherwise it holds every point.
        let offset = match self.built.color {
            ColorMode::Confidence => self.kept.start,
            _ => 0,
        };
        self.drawing
            .set_point_range((drawn.start - offset) as u32..(drawn.end - offset) as u32);
    }

    /// Changes what is drawn: the filter alone moves the drawn range; colours, the hidden
    /// frustum, or the filter while colouring by confidence rank upload the vertices again.
    pub fn set_style(&mut self, device: &wgpu::Device, style: Style) -> Result<()> {
        let has_conf = self.scene.points.conf.is_some();
        if style.conf_percentile.is_some() && !has_conf {
            bail!(
                "{} has no confidence property: it cannot be filtered by confidence",
                self.scene.dir.join("points.ply").display()
            );
        }
        let kept = self.kept_range(style.conf_percentile)?;
        let ranks_change = style.color == ColorMode::Confidence
            && style.conf_percentile != self.built.conf_percentile;
        let needs_upload = style.color != self.built.color
            || style.hide_frustum != self.built.hide_frustum
            || ranks_change;
        if needs_upload {
            let (drawing, lines) =
                upload(&self.renderer, device, &self.scene, &style, self.bounds)?;
            self.drawing = drawing;
            self.lines = lines;
            self.built = style;
        }
        self.kept = kept;
        self.style = style;
        self.update_range();
        Ok(())
    }

    /// The points at or above percentile `p` of confidence: a range, as they are sorted. The same
    /// points as [`Drawing::build`] keeps (a point whose confidence is not a number never passes).
    fn kept_range(&self, p: Option<f64>) -> Result<Range<usize>> {
        let n = self.scene.points.len();
        let (Some(p), Some(conf)) = (p, self.scene.points.conf.as_deref()) else {
            return Ok(0..n);
        };
        let end = self.with_conf;
        Ok(match confidence_threshold(conf, p)? {
            Some(t) if !t.is_nan() => conf[..end].partition_point(|&c| c < t)..end,
            _ => end..end,
        })
    }

    /// Sets the camera and point size (pixels) for the next [`LiveScene::draw`] into a target of
    /// `size` pixels; the depth range holds every point drawn and every frustum.
    pub fn set_view(
        &mut self,
        queue: &wgpu::Queue,
        camera: &ViewCamera,
        size: (u32, u32),
        point_size: f32,
    ) {
        let points = self.scene.points.xyz[self.drawn()].iter();
        let positions = points
            .chain(self.lines.iter().map(|v| &v.position))
            .map(|p| glam::Vec3::from_array(*p).as_dvec3());
        let (near, far) = camera.depth_range(positions);
        self.renderer.set_view(
            queue,
            &mut self.drawing,
            camera.clip_from_world(near, far),
            size,
            point_size,
        );
    }

    /// Records the points and frustums into the caller's pass.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>) {
        self.renderer.draw(pass, &self.drawing);
    }

    /// A picture as the last [`LiveScene::set_view`] set it up (the renderer must have been built
    /// for [`super::render::OFFSCREEN_FORMAT`]).
    pub fn render_offscreen(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        size: (u32, u32),
    ) -> Result<image::RgbaImage> {
        self.renderer
            .render_offscreen(device, queue, &self.drawing, size.0, size.1)
    }

    /// The scene's centre, for embedding apps placing their own camera.
    pub fn centre(&self) -> DVec3 {
        self.bounds.centre
    }
}

fn upload(
    renderer: &Renderer,
    device: &wgpu::Device,
    scene: &SceneData,
    style: &Style,
    bounds: Bounds,
) -> Result<(GpuDrawing, Vec<Vertex>)> {
    // Without confidence colours the filter is the drawn range: every point is uploaded.
    let upload_style = Style {
        conf_percentile: match style.color {
            ColorMode::Confidence => style.conf_percentile,
            _ => None,
        },
        ..*style
    };
    let drawing = Drawing::build(scene, &upload_style, frustum_depth(bounds.radius))?;
    let gpu = renderer.upload(device, &drawing)?;
    Ok((gpu, drawing.lines))
}

/// Sorts `points` by confidence, ascending, those whose confidence is not a number last; returns
/// how many have a number. Points without confidences stay as they are.
fn sort_by_confidence(points: &mut Points) -> usize {
    let Some(conf) = points.conf.as_deref() else {
        return points.len();
    };
    let mut order: Vec<u32> = (0..points.len() as u32).collect();
    order.sort_by(|&a, &b| {
        let (a, b) = (conf[a as usize], conf[b as usize]);
        a.is_nan().cmp(&b.is_nan()).then(a.total_cmp(&b))
    });
    let with_conf = conf.iter().filter(|c| !c.is_nan()).count();
    fn pick<T: Copy>(v: &[T], order: &[u32]) -> Vec<T> {
        order.iter().map(|&i| v[i as usize]).collect()
    }
    *points = Points {
        xyz: pick(&points.xyz, &order),
        rgb: pick(&points.rgb, &order),
        conf: points.conf.as_deref().map(|c| pick(c, &order)),
        frame: points.frame.as_deref().map(|f| pick(f, &order)),
    };
    with_conf
}
