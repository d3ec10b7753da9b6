//! Aligning chunks into one world frame: confidence-weighted Sim(3) (Umeyama) and the authors SE(3) mode.
//!
//! Conventions (as VGGT): an extrinsic E = [R | t] is camera-from-world (x_cam = R·x_world + t),
//! intrinsics K are pinhole with zero skew, depth is the camera z. Everything here is host f64;
//! depth maps stay f32 as the model produces them.
//!
//! Two modes:
//! - [`Sim3`] fitted by [`fit_sim3_anchors`]: the anchor's depth is unprojected in chunk k and in
//!   the reference chunk, pixel by pixel, and a robust confidence-weighted Umeyama fit gives
//!   x_ref = s·R·x_k + t, applied to cameras, depths and points alike.
//! - The authors' released arithmetic ([`authors_pose_transform`], [`authors_apply_pose`],
//!   [`authors_depth_scale`]), kept for reproduction with its quirks.
//!   Where it departs from the paper: the paper aligns by SE(3) only, with no scale
//!   harmonisation; the released code also multiplies each chunk's depth by σ_k (the lower median
//!   of anchor-depth ratios, prediction to prediction) but leaves the camera translations at the
//!   chunk's own scale, and it left-multiplies T_k on camera-from-world matrices, which is a
//!   correct change of world only when A_r = A_k. Its multi-anchor Procrustes variant is not
//!   reproduced (inactive in the release); multiple anchors go through the Sim(3) mode.

use anyhow::{Result, bail, ensure};
use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector3};

use super::camera::{Camera, Intrinsics};

/// Camera-from-world [R | t].
pub type Extrinsic = Matrix3x4<f64>;
/// Pinhole intrinsics (fx, fy, cx, cy, zero skew).
pub type Intrinsic = Matrix3<f64>;

/// Builds an extrinsic from 12 row-major values (VGGT's [3, 4] layout).
pub fn extrinsic_from_row_major(v: &[f32]) -> Extrinsic {
    Extrinsic::from_fn(|r, c| v[r * 4 + c] as f64)
}

/// The 12 row-major values of an extrinsic.
pub fn extrinsic_to_row_major(e: &Extrinsic) -> [f32; 12] {
    std::array::from_fn(|i| e[(i / 4, i % 4)] as f32)
}

/// The alignment's nalgebra matrices of a camera (the fits are written in nalgebra; this is
/// where cameras enter them).
pub fn to_nalgebra(c: &Camera) -> (Extrinsic, Intrinsic) {
    let k = c.intrinsics.to_matrix();
    (
        Extrinsic::from_fn(|r, col| c.extrinsic[r][col]),
        Intrinsic::from_fn(|r, col| k[r][col]),
    )
}

/// A camera from the alignment's matrices; refuses a `K` with skew.
pub fn camera_from_nalgebra(e: &Extrinsic, k: &Intrinsic) -> Result<Camera> {
    Ok(Camera {
        extrinsic: std::array::from_fn(|r| std::array::from_fn(|col| e[(r, col)])),
        intrinsics: Intrinsics::from_matrix(&std::array::from_fn(|r| {
            std::array::from_fn(|col| k[(r, col)])
        }))?,
    })
}

fn vector(p: glam::DVec3) -> Vector3<f64> {
    Vector3::new(p.x, p.y, p.z)
}

/// A similarity transform x ↦ s·R·x + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    pub scale: f64,
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl Default for Sim3 {
    fn default() -> Self {
        Sim3::identity()
    }
}

impl Sim3 {
    pub fn identity() -> Sim3 {
        Sim3 {
            scale: 1.0,
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    pub fn transform_point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * x) + self.translation
    }

    pub fn inverse(&self) -> Sim3 {
        let rt = self.rotation.transpose();
        Sim3 {
            scale: 1.0 / self.scale,
            rotation: rt,
            translation: -(rt * self.translation) / self.scale,
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Sim3) -> Sim3 {
        Sim3 {
            scale: self.scale * other.scale,
            rotation: self.rotation * other.rotation,
            translation: self.scale * (self.rotation * other.translation) + self.translation,
        }
    }

    /// Re-expresses a camera-from-world extrinsic of the source world in the target world
    /// (x_tgt = s·R·x_src + t), with camera-frame lengths in target units so depth scales by s:
    /// x_cam' = s·x_cam = s·(R_c·x_src + t_c) = R_c·Rᵀ·(x_tgt − t) + s·t_c,
    /// hence E' = [R_c·Rᵀ | s·t_c − R_c·Rᵀ·t].
    pub fn transform_extrinsic(&self, e: &Extrinsic) -> Extrinsic {
        let rc = e.fixed_view::<3, 3>(0, 0).into_owned();
        let tc = e.fixed_view::<3, 1>(0, 3).into_owned();
        let r_new = rc * self.rotation.transpose();
        let t_new = self.scale * tc - r_new * self.translation;
        let mut out = Extrinsic::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_new);
        out.fixed_view_mut::<3, 1>(0, 3).copy_from(&t_new);
        out
    }

    /// Rotation angle of R in degrees.
    pub fn rotation_angle_deg(&self) -> f64 {
        rotation_angle_deg(&self.rotation)
    }
}

/// The angle of a rotation matrix, in degrees. atan2 of the skew part's norm over the trace
/// part, not acos of the trace: acos loses half the digits near 0°, where f32 round-off in a
/// stored rotation would read as ~0.02°.
pub fn rotation_angle_deg(r: &Matrix3<f64>) -> f64 {
    let sin = 0.5
        * Vector3::new(
            r[(2, 1)] - r[(1, 2)],
            r[(0, 2)] - r[(2, 0)],
            r[(1, 0)] - r[(0, 1)],
        )
        .norm();
    let cos = (r.trace() - 1.0) / 2.0;
    sin.atan2(cos).to_degrees()
}

/// Weighted Umeyama (1991): the least-squares s, R, t minimising Σ wᵢ‖dstᵢ − (s·R·srcᵢ + t)‖².
/// `with_scale = false` gives the rigid fit (s = 1). Errors on fewer than 3 weighted points, zero
/// total weight or a degenerate (collinear/coincident) source.
pub fn umeyama_weighted(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: &[f64],
    with_scale: bool,
) -> Result<Sim3> {
    ensure!(
        src.len() == dst.len() && src.len() == weights.len(),
        "umeyama: {} source points, {} targets, {} weights",
        src.len(),
        dst.len(),
        weights.len()
    );
    let mut wsum = 0.0;
    let mut used = 0usize;
    let mut mu_s = Vector3::zeros();
    let mut mu_d = Vector3::zeros();
    for ((s, d), &w) in src.iter().zip(dst).zip(weights) {
        if w > 0.0 {
            wsum += w;
            used += 1;
            mu_s += w * s;
            mu_d += w * d;
        }
    }
    ensure!(
        used >= 3 && wsum > 0.0 && wsum.is_finite(),
        "Sim(3) fit needs at least 3 weighted correspondences, got {used}"
    );
    mu_s /= wsum;
    mu_d /= wsum;
    let mut sigma_s = 0.0;
    let mut cov = Matrix3::zeros();
    for ((s, d), &w) in src.iter().zip(dst).zip(weights) {
        if w > 0.0 {
            let a = s - mu_s;
            let b = d - mu_d;
            sigma_s += w * a.norm_squared();
            cov += w * b * a.transpose();
        }
    }
    sigma_s /= wsum;
    cov /= wsum;
    ensure!(
        sigma_s > 0.0 && sigma_s.is_finite(),
        "Sim(3) fit: the source points all coincide"
    );
    let svd = cov.svd(true, true);
    let (u, v_t) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => bail!("Sim(3) fit: SVD failed"),
    };
    let d = svd.singular_values;
    // The second singular value vanishes iff the points are collinear: R is then undetermined.
    ensure!(
        d[1] > 1e-12 * d[0].max(f64::MIN_POSITIVE),
        "Sim(3) fit: the correspondences are collinear, rotation is undetermined"
    );
    let mut sign = Matrix3::identity();
    if (u.determinant() * v_t.determinant()) < 0.0 {
        sign[(2, 2)] = -1.0;
    }
    let rotation = u * sign * v_t;
    let scale = if with_scale {
        (d[0] * sign[(0, 0)] + d[1] * sign[(1, 1)] + d[2] * sign[(2, 2)]) / sigma_s
    } else {
        1.0
    };
    ensure!(
        scale > 0.0 && scale.is_finite(),
        "Sim(3) fit gave a non-positive scale {scale}"
    );
    let translation = mu_d - scale * (rotation * mu_s);
    Ok(Sim3 {
        scale,
        rotation,
        translation,
    })
}

/// Options of the robust fit.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sim3FitOptions {
    /// Re-weighting rounds after the robust start; 0 gives the plain weighted Umeyama fit.
    pub iterations: usize,
    /// Minimal-sample (3-point) hypotheses tried for the robust start.
    pub hypotheses: usize,
    /// Tukey biweight cut-off in robust standard deviations (1.4826·median residual).
    pub tukey_c: f64,
    /// Depths at or below this are invalid (as the authors' 1e-6).
    pub min_depth: f64,
    /// Use every `stride`-th pixel in both directions (1 = all).
    pub stride: usize,
    /// Fit the scale (Sim(3)); false gives SE(3).
    pub with_scale: bool,
}

impl Default for Sim3FitOptions {
    fn default() -> Self {
        Sim3FitOptions {
            iterations: 8,
            hypotheses: 64,
            tukey_c: 4.685,
            min_depth: 1e-6,
            stride: 1,
            with_scale: true,
        }
    }
}

/// The result of a robust fit, with diagnostics.
#[derive(Debug, Clone, Copy)]
pub struct Sim3Fit {
    pub transform: Sim3,
    /// Correspondences with valid depth and positive confidence.
    pub correspondences: usize,
    /// Of those, the ones within the final Tukey cut-off.
    pub inliers: usize,
    /// The robust residual scale (1.4826·median) at the end, in target units.
    pub residual_sigma: f64,
    pub rounds: usize,
}

fn median_in_place(v: &mut [f64]) -> f64 {
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

/// Residual scale of a candidate: the median residual over an evenly strided subset of at most
/// `LMEDS_POINTS` active correspondences (least median of squares, robust to < 50% outliers).
const LMEDS_POINTS: usize = 4096;

fn median_residual(
    t: &Sim3,
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    active: &[usize],
    buf: &mut Vec<f64>,
) -> f64 {
    let step = active.len().div_ceil(LMEDS_POINTS).max(1);
    buf.clear();
    buf.extend(
        active
            .iter()
            .step_by(step)
            .map(|&i| (dst[i] - t.transform_point(&src[i])).norm()),
    );
    median_in_place(buf)
}

/// A small deterministic generator (splitmix64) for the minimal samples, so a fit is the same
/// bytes on every run without threading an RNG through the API.
fn splitmix(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Robust weighted Sim(3): see [`fit_sim3_robust_from`] (no extra starting guesses).
pub fn fit_sim3_robust(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: &[f64],
    opts: &Sim3FitOptions,
) -> Result<Sim3Fit> {
    fit_sim3_robust_from(src, dst, weights, opts, &[])
}

/// Robust weighted Sim(3) in two stages.
/// 1. Start: of the plain weighted fit, `opts.hypotheses` fits on 3 random correspondences and
///    the caller's `guesses`, keep the one with the least median residual (LMedS). A plain
///    least-squares start is not enough: outliers biased to one side (depth over-estimates) drag
///    it so far that no reweighting recovers.
/// 2. Refine: rounds where each weight is multiplied by the Tukey biweight of its residual over
///    c·σ (σ = 1.4826·median residual), so gross outliers get weight 0 while the confidence still
///    ranks the inliers.
pub fn fit_sim3_robust_from(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    weights: &[f64],
    opts: &Sim3FitOptions,
    guesses: &[Sim3],
) -> Result<Sim3Fit> {
    let mut transform = umeyama_weighted(src, dst, weights, opts.with_scale)?;
    let active: Vec<usize> = (0..src.len()).filter(|&i| weights[i] > 0.0).collect();
    let mut buf = Vec::new();
    if opts.iterations > 0 {
        let mut best = median_residual(&transform, src, dst, &active, &mut buf);
        let mut candidates: Vec<Sim3> = guesses.to_vec();
        let mut state = 0x5EED_u64;
        for _ in 0..opts.hypotheses {
            let pick: [usize; 3] = std::array::from_fn(|_| {
                active[(splitmix(&mut state) % active.len() as u64) as usize]
            });
            let s3 = pick.map(|i| src[i]);
            let d3 = pick.map(|i| dst[i]);
            if let Ok(t) = umeyama_weighted(&s3, &d3, &[1.0; 3], opts.with_scale) {
                candidates.push(t);
            }
        }
        for c in candidates {
            let m = median_residual(&c, src, dst, &active, &mut buf);
            if m < best {
                best = m;
                transform = c;
            }
        }
    }
    let mut residuals = vec![0.0; active.len()];
    let mut w = weights.to_vec();
    let mut sigma = 0.0;
    let mut rounds = 0;
    let mut cut = f64::INFINITY;
    let extent = dst.iter().map(|p| p.norm()).fold(0.0, f64::max);
    for _ in 0..opts.iterations {
        for (r, &i) in residuals.iter_mut().zip(&active) {
            *r = (dst[i] - transform.transform_point(&src[i])).norm();
        }
        buf.clear();
        buf.extend_from_slice(&residuals);
        sigma = 1.4826 * median_in_place(&mut buf);
        // An exact fit leaves nothing to reweight.
        if sigma <= 1e-14 * (1.0 + extent) {
            break;
        }
        cut = opts.tukey_c * sigma;
        for (&r, &i) in residuals.iter().zip(&active) {
            let x = r / cut;
            w[i] = if x < 1.0 {
                weights[i] * (1.0 - x * x).powi(2)
            } else {
                0.0
            };
        }
        let next = umeyama_weighted(src, dst, &w, opts.with_scale)?;
        rounds += 1;
        let change = (next.scale - transform.scale).abs() / transform.scale
            + (next.rotation - transform.rotation).norm()
            + (next.translation - transform.translation).norm() / (1.0 + extent);
        transform = next;
        if change < 1e-12 {
            break;
        }
    }
    let inliers = active
        .iter()
        .filter(|&&i| (dst[i] - transform.transform_point(&src[i])).norm() <= cut)
        .count();
    Ok(Sim3Fit {
        transform,
        correspondences: active.len(),
        inliers,
        residual_sigma: sigma,
        rounds,
    })
}

/// One frame's dense geometry as a chunk predicts it.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    pub camera: Camera,
    /// [H, W] row-major.
    pub depth: &'a [f32],
    /// [H, W] row-major; `None` weighs every pixel 1.
    pub conf: Option<&'a [f32]>,
    pub height: usize,
    pub width: usize,
}

/// The same anchor frame as chunk k (`src`) and the reference chunk (`dst`) predict it.
#[derive(Debug, Clone, Copy)]
pub struct AnchorPair<'a> {
    pub src: DepthView<'a>,
    pub dst: DepthView<'a>,
}

/// Matched points: `src[i]` in chunk k's world corresponds to `dst[i]` in the reference world.
#[derive(Debug, Clone, Default)]
pub struct Correspondences {
    pub src: Vec<Vector3<f64>>,
    pub dst: Vec<Vector3<f64>>,
    pub weights: Vec<f64>,
}

/// Pixel-aligned correspondences of one or more anchors: the anchor's depth unprojected in the
/// source chunk and in the reference chunk at the same pixel, weighted by the product of the two
/// confidences. Pixels with an invalid depth (≤ min_depth or not finite) in either are skipped.
pub fn anchor_correspondences(
    pairs: &[AnchorPair],
    opts: &Sim3FitOptions,
) -> Result<Correspondences> {
    let stride = opts.stride.max(1);
    let mut src = Vec::new();
    let mut dst = Vec::new();
    let mut w = Vec::new();
    for (a, p) in pairs.iter().enumerate() {
        let (h, wd) = (p.src.height, p.src.width);
        ensure!(
            p.dst.height == h && p.dst.width == wd,
            "anchor {a}: the chunks predict {}×{} and {}×{} depth maps",
            h,
            wd,
            p.dst.height,
            p.dst.width
        );
        for v in [&p.src, &p.dst] {
            ensure!(
                v.depth.len() == h * wd && v.conf.is_none_or(|c| c.len() == h * wd),
                "anchor {a}: depth/confidence length does not match {h}×{wd}"
            );
        }
        for y in (0..h).step_by(stride) {
            for x in (0..wd).step_by(stride) {
                let i = y * wd + x;
                let (ds, dd) = (p.src.depth[i] as f64, p.dst.depth[i] as f64);
                if !(ds.is_finite() && dd.is_finite() && ds > opts.min_depth && dd > opts.min_depth)
                {
                    continue;
                }
                let cs = p.src.conf.map_or(1.0, |c| c[i] as f64);
                let cd = p.dst.conf.map_or(1.0, |c| c[i] as f64);
                let wi = cs * cd;
                if !(wi.is_finite() && wi > 0.0) {
                    continue;
                }
                src.push(vector(p.src.camera.unproject(x as f64, y as f64, ds)));
                dst.push(vector(p.dst.camera.unproject(x as f64, y as f64, dd)));
                w.push(wi);
            }
        }
    }
    Ok(Correspondences {
        src,
        dst,
        weights: w,
    })
}

/// The Sim(3) taking chunk k's world to the reference chunk's, from all anchors pooled.
pub fn fit_sim3_anchors(pairs: &[AnchorPair], opts: &Sim3FitOptions) -> Result<Sim3Fit> {
    ensure!(
        !pairs.is_empty(),
        "Sim(3) alignment needs at least one anchor"
    );
    let c = anchor_correspondences(pairs, opts)?;
    let guesses: Vec<Sim3> = pairs
        .iter()
        .filter_map(|p| anchor_pose_guess(p, opts))
        .collect();
    fit_sim3_robust_from(&c.src, &c.dst, &c.weights, opts, &guesses)
}

/// A starting guess from the anchor's two predicted poses and the median depth ratio: the same
/// camera seen in both worlds gives R = R_refᵀ·R_k, s = depth ratio and t from the centres.
fn anchor_pose_guess(p: &AnchorPair, opts: &Sim3FitOptions) -> Option<Sim3> {
    let mut ratios: Vec<f64> = p
        .src
        .depth
        .iter()
        .zip(p.dst.depth)
        .map(|(&a, &b)| (a as f64, b as f64))
        .filter(|&(a, b)| a > opts.min_depth && b > opts.min_depth && (b / a).is_finite())
        .map(|(a, b)| b / a)
        .collect();
    if ratios.is_empty() {
        return None;
    }
    let scale = if opts.with_scale {
        median_in_place(&mut ratios)
    } else {
        1.0
    };
    let r_src = to_nalgebra(&p.src.camera)
        .0
        .fixed_view::<3, 3>(0, 0)
        .into_owned();
    let r_dst = to_nalgebra(&p.dst.camera)
        .0
        .fixed_view::<3, 3>(0, 0)
        .into_owned();
    let rotation = r_dst.transpose() * r_src;
    let translation =
        vector(p.dst.camera.center()) - scale * (rotation * vector(p.src.camera.center()));
    Some(Sim3 {
        scale,
        rotation,
        translation,
    })
}

/// Promotes a 3×4 extrinsic to 4×4 with the [0 0 0 1] row.
pub fn to_homogeneous(e: &Extrinsic) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 4>(0, 0).copy_from(e);
    m
}

/// The authors' T_k = A_r·A_k⁻¹ (a general 4×4 inverse in f64), A_r the anchor's extrinsic in the
/// reference chunk and A_k in chunk k.
pub fn authors_pose_transform(a_ref: &Extrinsic, a_k: &Extrinsic) -> Result<Matrix4<f64>> {
    let inv = to_homogeneous(a_k)
        .try_inverse()
        .ok_or_else(|| anyhow::anyhow!("the anchor's extrinsic in chunk k is singular"))?;
    Ok(to_homogeneous(a_ref) * inv)
}

/// The authors' Ẽ_i = T_k·E_i: a *left* multiplication on the camera-from-world matrix, as the
/// released code does. For camera-from-world matrices a change of world frame is a right
/// multiplication (E·A_k⁻¹·A_r); the two agree only when A_r = A_k, which VGGT approximately
/// gives since the anchor is every chunk's first frame. Kept as-is to reproduce the paper.
pub fn authors_apply_pose(t: &Matrix4<f64>, e: &Extrinsic) -> Extrinsic {
    (t * to_homogeneous(e))
        .fixed_view::<3, 4>(0, 0)
        .into_owned()
}

/// The authors' depth scale σ_k: the *lower* median (PyTorch's `median`) of the f32 ratios
/// D_anchor^(ref)(x) / D_anchor^(k)(x) over pixels where both exceed 1e-6; 1 when none do.
/// Camera translations are not rescaled by it in the released code.
pub fn authors_depth_scale(anchor_depth_ref: &[f32], anchor_depth_k: &[f32]) -> Result<f32> {
    ensure!(
        anchor_depth_ref.len() == anchor_depth_k.len(),
        "anchor depth maps differ in size: {} vs {}",
        anchor_depth_ref.len(),
        anchor_depth_k.len()
    );
    let mut ratios: Vec<f32> = anchor_depth_ref
        .iter()
        .zip(anchor_depth_k)
        .filter(|(r, k)| **r > 1e-6 && **k > 1e-6)
        .map(|(r, k)| r / k)
        .collect();
    if ratios.is_empty() {
        return Ok(1.0);
    }
    let lower_mid = (ratios.len() - 1) / 2;
    let (_, m, _) = ratios.select_nth_unstable_by(lower_mid, |a, b| a.total_cmp(b));
    Ok(*m)
}
