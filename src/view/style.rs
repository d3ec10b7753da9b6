//! What is drawn and in which colours: the points that pass the confidence filter, coloured by
//! their own colour, their frame or their confidence, and each camera's wire frustum.

use anyhow::{Result, bail};
use bytemuck::{Pod, Zeroable};
use glam::DVec3;

use super::scene_data::{FrameCamera, SceneData};

/// One vertex as the shader reads it: a position and an RGBA8 colour (16 bytes).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    pub position: [f32; 3],
    pub color: [u8; 4],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ColorMode {
    /// Each point's colour from the photo.
    #[default]
    Rgb,
    /// The colour of the frame the point came from ([`frame_color`]), as its frustum.
    Frame,
    /// Confidence rank among the drawn points, dark blue (lowest) to yellow (highest).
    Confidence,
}

#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Style {
    pub color: ColorMode,
    /// Points below this percentile (0–100, numpy's linear interpolation) of confidence are not
    /// drawn; `None` draws every point.
    pub conf_percentile: Option<f64>,
    /// A frame whose frustum is left out (the one looked through: its frustum would frame the
    /// picture).
    pub hide_frustum: Option<usize>,
}

/// The vertices of one picture: points (one per point) and frustum lines (pairs).
#[derive(Debug, Clone, Default)]
pub struct Drawing {
    pub points: Vec<Vertex>,
    pub lines: Vec<Vertex>,
    /// The confidence threshold the filter resolved to.
    pub threshold: Option<f32>,
}

/// A colour per frame, distinct for neighbours: hues a golden angle apart, saturated and bright.
pub fn frame_color(frame: usize) -> [u8; 3] {
    let h = (frame as f64 * 0.618_033_988_749_895).fract() * 6.0;
    let (s, v) = (0.8, 1.0);
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let q = |t: f64| ((t + m) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

/// Viridis at five stops, linearly interpolated: `t` in [0, 1].
fn confidence_color(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let s = t.clamp(0.0, 1.0) * 4.0;
    let i = (s.floor() as usize).min(3);
    let f = s - i as f64;
    let c = |k: usize| (STOPS[i][k] + f * (STOPS[i + 1][k] - STOPS[i][k])).round() as u8;
    [c(0), c(1), c(2)]
}

/// The depth at which frustums are drawn: a tenth of the scene's radius.
pub fn frustum_depth(bounds_radius: f64) -> f64 {
    0.1 * bounds_radius
}

/// A frustum's 8 edges (apex to each corner, and the rim) at `depth` in front of the camera.
/// The corners are the photo's outer pixel edges, `(−0.5, −0.5)` to `(W − 0.5, H − 0.5)`.
pub fn frustum_edges(cam: &FrameCamera, depth: f64) -> [(DVec3, DVec3); 8] {
    let k = cam.intrinsic;
    let (fx, s, cx, fy, cy) = (k[0][0], k[0][1], k[0][2], k[1][1], k[1][2]);
    let (w, h) = (cam.width as f64, cam.height as f64);
    let corner = |u: f64, v: f64| {
        let y = (v - cy) / fy;
        let x = (u - cx - s * y) / fx;
        cam.to_world(DVec3::new(x * depth, y * depth, depth))
    };
    let c = [
        corner(-0.5, -0.5),
        corner(w - 0.5, -0.5),
        corner(w - 0.5, h - 0.5),
        corner(-0.5, h - 0.5),
    ];
    let apex = cam.center();
    [
        (apex, c[0]),
        (apex, c[1]),
        (apex, c[2]),
        (apex, c[3]),
        (c[0], c[1]),
        (c[1], c[2]),
        (c[2], c[3]),
        (c[3], c[0]),
    ]
}

impl Drawing {
    /// The points and frustums of `scene` in `style`; frustums at `frustum_depth`.
    pub fn build(scene: &SceneData, style: &Style, frustum_depth: f64) -> Result<Drawing> {
        let pts = &scene.points;
        let file = scene.dir.join("points.ply");
        let conf = pts.conf.as_deref();
        let needs_conf = style.conf_percentile.is_some() || style.color == ColorMode::Confidence;
        if needs_conf && conf.is_none() {
            bail!(
                "{} has no confidence property: it cannot be filtered or coloured by confidence",
                file.display()
            );
        }
        if style.color == ColorMode::Frame && pts.frame.is_none() {
            bail!(
                "{} has no frame property: it cannot be coloured by frame",
                file.display()
            );
        }
        let threshold = match (style.conf_percentile, conf) {
            (Some(p), Some(c)) => confidence_threshold(c, p)?,
            _ => None,
        };
        let keep: Vec<usize> = (0..pts.len())
            .filter(|&i| match (threshold, conf) {
                // NaN compares false: a point of unknown confidence is not above any threshold.
                (Some(t), Some(c)) => c[i] >= t,
                _ => true,
            })
            .collect();
        let ranks = match (style.color, conf) {
            (ColorMode::Confidence, Some(c)) => Some(ranks_of(&keep, c)),
            _ => None,
        };
        let points = keep
            .iter()
            .enumerate()
            .map(|(j, &i)| {
                let rgb = match style.color {
                    ColorMode::Rgb => pts.rgb[i],
                    ColorMode::Frame => frame_color(pts.frame.as_ref().unwrap()[i] as usize),
                    ColorMode::Confidence => confidence_color(ranks.as_ref().unwrap()[j]),
                };
                Vertex {
                    position: pts.xyz[i],
                    color: [rgb[0], rgb[1], rgb[2], 255],
                }
            })
            .collect();
        let mut lines = Vec::with_capacity(scene.cameras.len() * 16);
        for (f, cam) in scene.cameras.iter().enumerate() {
            if style.hide_frustum == Some(f) {
                continue;
            }
            let [r, g, b] = frame_color(f);
            for (a, b2) in frustum_edges(cam, frustum_depth) {
                for p in [a, b2] {
                    lines.push(Vertex {
                        position: p.as_vec3().to_array(),
                        color: [r, g, b, 255],
                    });
                }
            }
        }
        Ok(Drawing {
            points,
            lines,
            threshold,
        })
    }

    /// Every vertex position, for the depth range of a view.
    pub fn positions(&self) -> impl Iterator<Item = DVec3> + '_ {
        self.points
            .iter()
            .chain(&self.lines)
            .map(|v| glam::Vec3::from_array(v.position).as_dvec3())
    }
}

/// The confidence at percentile `p` (0–100, numpy's linear interpolation) of `conf`: points
/// at or above it pass the filter. `None` for no points.
pub fn confidence_threshold(conf: &[f32], p: f64) -> Result<Option<f32>> {
    if !(0.0..=100.0).contains(&p) {
        bail!("the confidence percentile {p} is not within 0–100");
    }
    let mut v = conf.to_vec();
    Ok(crate::io::export::points::percentile(&mut v, p))
}

/// Each kept point's confidence rank in [0, 1] (ties share the lowest rank).
fn ranks_of(keep: &[usize], conf: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..keep.len()).collect();
    order.sort_by(|&a, &b| conf[keep[a]].total_cmp(&conf[keep[b]]));
    let denom = (keep.len().max(2) - 1) as f64;
    let mut rank = vec![0.0; keep.len()];
    let mut first = 0;
    for (pos, &j) in order.iter().enumerate() {
        if pos > 0 && conf[keep[j]].total_cmp(&conf[keep[order[pos - 1]]]).is_gt() {
            first = pos;
        }
        rank[j] = first as f64 / denom;
    }
    rank
}
