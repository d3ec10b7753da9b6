//! The exported point cloud: which pixels become points (content pixels, valid depth, confidence
//! filter, random cap), shared by the PLY, GLB and COLMAP writers so they agree point for point.

use anyhow::{Context, Result, bail};
use glam::DVec2;
use rand::SeedableRng;

use super::order_stats;
use crate::geometry::camera;
use crate::scene::{FramePrediction, FrameRead, Photo, Reconstruction};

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

/// The confidence of model pixel `(u, v)` of frame `f` (from `photo`) when it may become a point
/// (on the photo, valid depth and confidence under `sel`), before any threshold; `None` when it
/// may not.
fn candidate_conf(
    f: &FramePrediction,
    photo: &Photo,
    sel: &PointSelection,
    u: u32,
    v: u32,
) -> Option<f32> {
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

/// Every candidate of a frame in selection order (row, then column): `(pixel index, confidence)`.
fn candidates<'a>(
    f: &'a FramePrediction,
    photo: &'a Photo,
    sel: &'a PointSelection,
) -> impl Iterator<Item = (u32, f32)> + 'a {
    let (w, h) = (f.width as u32, f.height as u32);
    (0..h).flat_map(move |v| {
        (0..w).filter_map(move |u| candidate_conf(f, photo, sel, u, v).map(|c| (v * w + u, c)))
    })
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
    passes_selection_in(&recon.frames[fi], &recon.photos[fi], sel, threshold, u, v)
}

/// [`passes_selection`] for one frame and its photo.
pub fn passes_selection_in(
    f: &FramePrediction,
    photo: &Photo,
    sel: &PointSelection,
    threshold: Option<f32>,
    u: u32,
    v: u32,
) -> bool {
    candidate_conf(f, photo, sel, u, v).is_some_and(|c| threshold.is_none_or(|t| c >= t))
}

/// Which points [`select_points`] keeps, decided from passes over the frames without holding
/// any frame's points: the resolved threshold, how many points each frame gives and, under a
/// cap, which.
#[derive(Clone, Debug)]
pub struct PointPlan {
    pub threshold: Option<f32>,
    /// Candidates at or over the threshold before each frame (prefix sums; one more entry than
    /// frames).
    passing_before: Vec<usize>,
    /// Under a cap: the kept indices among all passing candidates, ascending.
    keep: Option<Vec<usize>>,
    /// Points of each frame.
    pub per_frame: Vec<usize>,
}

impl PointPlan {
    /// Points in all.
    pub fn len(&self) -> usize {
        self.per_frame.iter().sum()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Decides the selection: the percentile by an exact streaming selection
/// ([`super::order_stats`]), then a count of the passing candidates per frame, then the cap's
/// random pick over them (the same draw as one list of every candidate would get).
pub fn plan_points<F: FrameRead>(
    recon: &Reconstruction<F>,
    sel: &PointSelection,
) -> Result<PointPlan> {
    if let ConfFilter::Percentile(p) = sel.filter
        && !(0.0..=100.0).contains(&p)
    {
        bail!("confidence percentile must be within 0..=100, got {p}");
    }
    let n = recon.frames.frame_count();
    let photo = |i: usize| {
        recon
            .photos
            .get(i)
            .with_context(|| format!("frame {i} has no photo"))
    };
    if sel.source == PointSource::PointHead {
        for i in 0..n {
            if recon.frames.read_frame(i)?.world_points.is_none() {
                bail!(
                    "points from the point head were asked for, but frame {i} has no world_points"
                );
            }
        }
    }
    let threshold = match sel.filter {
        ConfFilter::Percentile(p) => order_stats::streaming_percentile(
            &mut |feed| {
                for i in 0..n {
                    let f = recon.frames.read_frame(i)?;
                    candidates(&f, photo(i)?, sel).for_each(|(_, c)| feed(c));
                }
                Ok(())
            },
            p,
        )?,
        ConfFilter::Absolute(t) => Some(t),
        ConfFilter::None => None,
    };
    let mut passing_before = Vec::with_capacity(n + 1);
    passing_before.push(0);
    let mut passing = Vec::with_capacity(n);
    for i in 0..n {
        let f = recon.frames.read_frame(i)?;
        let k = candidates(&f, photo(i)?, sel)
            .filter(|&(_, c)| threshold.is_none_or(|t| c >= t))
            .count();
        passing.push(k);
        passing_before.push(passing_before[i] + k);
    }
    let total = passing_before[n];
    let keep = match sel.max_points {
        Some(cap) if total > cap => {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(sel.seed);
            let mut keep = rand::seq::index::sample(&mut rng, total, cap).into_vec();
            keep.sort_unstable();
            Some(keep)
        }
        _ => None,
    };
    let per_frame = match &keep {
        None => passing,
        Some(keep) => (0..n)
            .map(|i| {
                keep.partition_point(|&k| k < passing_before[i + 1])
                    - keep.partition_point(|&k| k < passing_before[i])
            })
            .collect(),
    };
    Ok(PointPlan {
        threshold,
        passing_before,
        keep,
        per_frame,
    })
}

/// The points frame `fi` (`f`, from `photo`) gives under `plan`, in selection order.
pub fn frame_points(
    plan: &PointPlan,
    sel: &PointSelection,
    fi: usize,
    f: &FramePrediction,
    photo: &Photo,
) -> PointCloud {
    let mut pc = PointCloud {
        threshold: plan.threshold,
        ..Default::default()
    };
    let first = plan.passing_before[fi];
    let kept: Option<&[usize]> = plan.keep.as_deref().map(|k| {
        let a = k.partition_point(|&x| x < first);
        let b = k.partition_point(|&x| x < plan.passing_before[fi + 1]);
        &k[a..b]
    });
    let mut next_kept = 0;
    let passing = candidates(f, photo, sel).filter(|&(_, c)| plan.threshold.is_none_or(|t| c >= t));
    for (j, (i, c)) in passing.enumerate() {
        if let Some(kept) = kept {
            if kept.get(next_kept) != Some(&(first + j)) {
                continue;
            }
            next_kept += 1;
        }
        let w = f.width as u32;
        let (u, v) = (i % w, i / w);
        let x = match sel.source {
            PointSource::DepthUnprojection => f
                .camera
                .unproject(u as f64, v as f64, f.depth[i as usize] as f64)
                .to_array(),
            PointSource::PointHead => {
                f.world_points.as_ref().expect("checked by the plan")[i as usize].map(|x| x as f64)
            }
        };
        pc.xyz.push(x);
        pc.rgb.push(photo.colors[i as usize]);
        pc.conf.push(c);
        pc.frame.push(fi as u32);
        pc.pixel.push((u, v));
    }
    pc
}

/// Picks and computes the exported points of every frame at once. Pixels on padding never
/// become points: they have no original pixel to map back to.
pub fn select_points<F: FrameRead>(
    recon: &Reconstruction<F>,
    sel: &PointSelection,
) -> Result<PointCloud> {
    let plan = plan_points(recon, sel)?;
    let mut pc = PointCloud {
        threshold: plan.threshold,
        ..Default::default()
    };
    for fi in 0..recon.frames.frame_count() {
        let f = recon.frames.read_frame(fi)?;
        let p = frame_points(&plan, sel, fi, &f, &recon.photos[fi]);
        pc.xyz.extend(p.xyz);
        pc.rgb.extend(p.rgb);
        pc.conf.extend(p.conf);
        pc.frame.extend(p.frame);
        pc.pixel.extend(p.pixel);
    }
    Ok(pc)
}
