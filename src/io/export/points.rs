//! The exported point cloud: which pixels become points (content pixels, valid depth, confidence
//! filter, random cap), shared by the PLY, GLB and COLMAP writers so they agree point for point.

use anyhow::{Result, bail};
use glam::DVec2;
use rand::SeedableRng;

use crate::geometry::camera;
use crate::scene::Reconstruction;

/// Where world points come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointSource {
    /// Unproject `depth` with the predicted cameras (the official demos and COLMAP export; the
    /// README's "usually more accurate"). Confidence: `depth_conf`.
    DepthUnprojection,
    /// The point head's `world_points`, with `world_points_conf`.
    PointHead,
}

/// Which points survive.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ConfFilter {
    /// Keep confidence ≥ the given percentile (0–100, numpy's linear interpolation) of all
    /// candidate pixels over all frames, as VGGT's demo `conf_thres`.
    Percentile(f64),
    /// Keep confidence ≥ this value.
    Absolute(f32),
    None,
}

/// VGGT's demo also drops confidence ≤ 1e-5 whatever the threshold.
const MIN_CONF: f32 = 1e-5;

/// Selected points, in selection order (frame, then row, then column).
#[derive(Clone, Debug, Default)]
pub struct PointCloud {
    pub xyz: Vec<[f64; 3]>,
    pub rgb: Vec<[u8; 3]>,
    pub conf: Vec<f32>,
    /// Frame index of each point.
    pub frame: Vec<u32>,
    /// Model pixel `(u, v)` each point came from.
    pub pixel: Vec<(u32, u32)>,
    /// The confidence threshold that was applied (after the percentile was resolved).
    pub threshold: Option<f32>,
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }
    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }
}

/// Settings of [`select_points`].
#[derive(Clone, Debug)]
pub struct PointSelection {
    pub source: PointSource,
    pub filter: ConfFilter,
    /// Drop pixels with depth ≤ this (or non-finite). VGGT's demo mask is `d > 1e-8`.
    pub min_depth: Option<f32>,
    /// Keep at most this many, chosen uniformly at random with `seed` (reproducible).
    pub max_points: Option<usize>,
    pub seed: u64,
}

/// numpy's `percentile(x, p)` (linear interpolation between order statistics); `values` is
/// reordered. `None` when empty.
pub fn percentile(values: &mut [f32], p: f64) -> Option<f32> {
    if values.is_empty() {
        return None;
    }
    let pos = (p / 100.0).clamp(0.0, 1.0) * (values.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let frac = pos - lo as f64;
    let cmp = |a: &f32, b: &f32| a.total_cmp(b);
    let (_, &mut a, rest) = values.select_nth_unstable_by(lo, cmp);
    if frac == 0.0 || rest.is_empty() {
        return Some(a);
    }
    let b = rest.iter().copied().min_by(cmp).unwrap();
    Some((a as f64 + frac * (b as f64 - a as f64)) as f32)
}

/// Is model pixel `(u, v)` (its centre) on the original photo rather than on padding?
pub(crate) fn on_photo(window: &camera::FrameWindow, original: (u32, u32), u: u32, v: u32) -> bool {
    let o = window.model_to_original(DVec2::new(u as f64 + 0.5, v as f64 + 0.5));
    o.x >= 0.0 && o.y >= 0.0 && o.x < original.0 as f64 && o.y < original.1 as f64
}

/// `values` (a model-size map, row-major) with the pixels on padding set to 0: they were
/// predicted for the white border, not for the photo.
pub(crate) fn zero_padding<'a>(
    values: &'a [f32],
    width: usize,
    photo: &crate::scene::Photo,
) -> std::borrow::Cow<'a, [f32]> {
    let off = |i: usize| {
        let (u, v) = ((i % width) as u32, (i / width) as u32);
        !on_photo(&photo.window, photo.original_size, u, v)
    };
    if !(0..values.len()).any(off) {
        return std::borrow::Cow::Borrowed(values);
    }
    let masked = values
        .iter()
        .enumerate()
        .map(|(i, &x)| if off(i) { 0.0 } else { x })
        .collect();
    std::borrow::Cow::Owned(masked)
}

/// The confidence of model pixel `(u, v)` of frame `fi` when it may become a point (on the photo,
/// valid depth and confidence under `sel`), before any threshold; `None` when it may not.
fn candidate_conf(
    recon: &Reconstruction,
    sel: &PointSelection,
    fi: usize,
    u: u32,
    v: u32,
) -> Option<f32> {
    let (f, photo) = (&recon.frames[fi], &recon.photos[fi]);
    let i = v as usize * f.width + u as usize;
    let c = match sel.source {
        PointSource::DepthUnprojection => f.depth_conf[i],
        PointSource::PointHead => f.world_points_conf.as_ref()?[i],
    };
    let d = f.depth[i];
    if !c.is_finite() || c <= MIN_CONF || !on_photo(&photo.window, photo.original_size, u, v) {
        return None;
    }
    if sel.source == PointSource::DepthUnprojection && !d.is_finite() {
        return None;
    }
    if let Some(m) = sel.min_depth
        && (d.is_nan() || d <= m)
    {
        return None;
    }
    if sel.source == PointSource::PointHead
        && f.world_points.as_ref()?[i].iter().any(|x| !x.is_finite())
    {
        return None;
    }
    Some(c)
}

/// Does model pixel `(u, v)` of frame `fi` pass the rule [`select_points`] applied, with the
/// threshold it resolved (`PointCloud::threshold`)? True for every selected pixel, and for the
/// pixels a `max_points` cap left out.
pub fn passes_selection(
    recon: &Reconstruction,
    sel: &PointSelection,
    threshold: Option<f32>,
    fi: usize,
    u: u32,
    v: u32,
) -> bool {
    candidate_conf(recon, sel, fi, u, v).is_some_and(|c| threshold.is_none_or(|t| c >= t))
}

/// Picks and computes the exported points. Pixels on padding never become points: they have no
/// original pixel to map back to.
pub fn select_points(recon: &Reconstruction, sel: &PointSelection) -> Result<PointCloud> {
    if let ConfFilter::Percentile(p) = sel.filter
        && !(0.0..=100.0).contains(&p)
    {
        bail!("confidence percentile must be within 0..=100, got {p}");
    }
    if sel.source == PointSource::PointHead
        && let Some((i, _)) = recon
            .frames
            .iter()
            .enumerate()
            .find(|(_, f)| f.world_points.is_none())
    {
        bail!("points from the point head were asked for, but frame {i} has no world_points");
    }
    // Candidates: (frame, pixel index, confidence).
    let mut cand: Vec<(u32, u32, f32)> = Vec::new();
    for fi in 0..recon.frames.len() {
        let f = &recon.frames[fi];
        let (w, h) = (f.width as u32, f.height as u32);
        for v in 0..h {
            for u in 0..w {
                if let Some(c) = candidate_conf(recon, sel, fi, u, v) {
                    cand.push((fi as u32, v * w + u, c));
                }
            }
        }
    }
    let threshold = match sel.filter {
        ConfFilter::Percentile(p) => {
            let mut confs: Vec<f32> = cand.iter().map(|c| c.2).collect();
            percentile(&mut confs, p)
        }
        ConfFilter::Absolute(t) => Some(t),
        ConfFilter::None => None,
    };
    if let Some(t) = threshold {
        cand.retain(|c| c.2 >= t);
    }
    if let Some(cap) = sel.max_points
        && cand.len() > cap
    {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(sel.seed);
        let mut keep = rand::seq::index::sample(&mut rng, cand.len(), cap).into_vec();
        keep.sort_unstable();
        cand = keep.into_iter().map(|i| cand[i]).collect();
    }

    let mut pc = PointCloud {
        threshold,
        ..Default::default()
    };
    for (fi, i, c) in cand {
        let f = &recon.frames[fi as usize];
        let w = f.width as u32;
        let (u, v) = (i % w, i / w);
        let x = match sel.source {
            PointSource::DepthUnprojection => f
                .camera
                .unproject(u as f64, v as f64, f.depth[i as usize] as f64)
                .to_array(),
            PointSource::PointHead => {
                f.world_points.as_ref().unwrap()[i as usize].map(|x| x as f64)
            }
        };
        pc.xyz.push(x);
        pc.rgb.push(recon.photos[fi as usize].colors[i as usize]);
        pc.conf.push(c);
        pc.frame.push(fi);
        pc.pixel.push((u, v));
    }
    Ok(pc)
}
