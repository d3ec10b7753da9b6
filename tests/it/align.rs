//! Chunk alignment: the robust Sim(3) on synthetic scenes with known ground truth, and the
//! authors' released SE(3) + median-depth arithmetic on hand-checkable cases.

use davggt::geometry::align::{
    AnchorPair, DepthView, Extrinsic, Intrinsic, Sim3, Sim3FitOptions, authors_apply_pose,
    authors_depth_scale, authors_pose_transform, camera_from_nalgebra, fit_sim3_anchors,
    fit_sim3_robust, rotation_angle_deg, umeyama_weighted,
};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The library's camera centre, in the alignment's matrices.
fn camera_center(e: &Extrinsic) -> Vector3<f64> {
    let c = camera_from_nalgebra(e, &Intrinsic::identity())
        .unwrap()
        .center();
    Vector3::new(c.x, c.y, c.z)
}

/// The library's unprojection of pixel column `u`, row `v`, in the alignment's matrices.
fn unproject_pixel(e: &Extrinsic, k: &Intrinsic, u: usize, v: usize, d: f64) -> Vector3<f64> {
    let p = camera_from_nalgebra(e, k)
        .unwrap()
        .unproject(u as f64, v as f64, d);
    Vector3::new(p.x, p.y, p.z)
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller: no distribution crate needed.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Matrix3<f64> {
    let axis = Vector3::new(gauss(rng), gauss(rng), gauss(rng)).normalize();
    let angle = rng.random::<f64>() * max_angle;
    Rotation3::from_scaled_axis(axis * angle).into_inner()
}

fn random_sim3(rng: &mut ChaCha8Rng) -> Sim3 {
    Sim3 {
        scale: 0.3 + 2.5 * rng.random::<f64>(),
        rotation: random_rotation(rng, std::f64::consts::PI),
        translation: Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * 3.0,
    }
}

fn extrinsic(r: &Matrix3<f64>, t: &Vector3<f64>) -> Extrinsic {
    let mut e = Extrinsic::zeros();
    e.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    e.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    e
}

fn rot(e: &Extrinsic) -> Matrix3<f64> {
    e.fixed_view::<3, 3>(0, 0).into_owned()
}

fn trans(e: &Extrinsic) -> Vector3<f64> {
    e.fixed_view::<3, 1>(0, 3).into_owned()
}

const H: usize = 37;
const W: usize = 53;

fn intrinsic() -> Intrinsic {
    Matrix3::new(
        48.0,
        0.0,
        W as f64 / 2.0,
        0.0,
        47.0,
        H as f64 / 2.0,
        0.0,
        0.0,
        1.0,
    )
}

/// A ground-truth frame: camera looking roughly at the origin, depth of a smooth bumpy surface.
struct GtFrame {
    e: Extrinsic,
    depth: Vec<f32>,
}

fn gt_frame(rng: &mut ChaCha8Rng) -> GtFrame {
    let r = random_rotation(rng, 0.6);
    let c = Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * 0.8;
    let t = -(r * c);
    let (a, b, z0) = (
        rng.random::<f64>(),
        rng.random::<f64>(),
        2.0 + rng.random::<f64>(),
    );
    let depth = (0..H * W)
        .map(|i| {
            let (v, u) = ((i / W) as f64, (i % W) as f64);
            (z0 + 0.4 * (a * u / 5.0).sin() + 0.3 * (b * v / 4.0).cos() + 0.01 * u) as f32
        })
        .collect();
    GtFrame {
        e: extrinsic(&r, &t),
        depth,
    }
}

/// The anchor as a chunk whose world is `to_global⁻¹` of the global one predicts it: camera
/// re-expressed, depth in chunk units, multiplicative noise, and `outliers` of the pixels replaced
/// by arbitrary depths (with a plausible confidence, so only robustness can reject them).
fn observe(
    gt: &GtFrame,
    to_global: &Sim3,
    noise: f64,
    outliers: f64,
    rng: &mut ChaCha8Rng,
) -> (Extrinsic, Vec<f32>, Vec<f32>) {
    let (e, depth, conf, _) = observe_marked(gt, to_global, noise, outliers, rng);
    (e, depth, conf)
}

/// As [`observe`], also returning which pixels are outliers.
fn observe_marked(
    gt: &GtFrame,
    to_global: &Sim3,
    noise: f64,
    outliers: f64,
    rng: &mut ChaCha8Rng,
) -> (Extrinsic, Vec<f32>, Vec<f32>, Vec<bool>) {
    let to_chunk = to_global.inverse();
    let e = to_chunk.transform_extrinsic(&gt.e);
    let mut depth = Vec::with_capacity(gt.depth.len());
    let mut conf = Vec::with_capacity(gt.depth.len());
    let mut bad = Vec::with_capacity(gt.depth.len());
    for &d in &gt.depth {
        let d = d as f64 * to_chunk.scale;
        let outlier = rng.random::<f64>() < outliers;
        bad.push(outlier);
        if outlier {
            depth.push((d * (0.2 + 3.0 * rng.random::<f64>())) as f32);
        } else {
            depth.push((d * (1.0 + noise * gauss(rng))) as f32);
        }
        conf.push((1.0 + 4.0 * rng.random::<f64>()) as f32);
    }
    (e, depth, conf, bad)
}

fn view<'a>(e: Extrinsic, depth: &'a [f32], conf: &'a [f32]) -> DepthView<'a> {
    DepthView {
        camera: camera_from_nalgebra(&e, &intrinsic()).unwrap(),
        depth,
        conf: Some(conf),
        height: H,
        width: W,
    }
}

fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| Vector3::new(gauss(rng), gauss(rng), gauss(rng)))
        .collect()
}

#[test]
fn unproject_pixel_follows_the_official_formula() {
    // fx = 2, fy = 4, cx = 1, cy = 0.5; pixel column 3, row 2, depth 2:
    // x_cam = ((3 − 1)·2/2, (2 − 0.5)·2/4, 2) = (2, 0.75, 2).
    let k = Matrix3::new(2.0, 0.0, 1.0, 0.0, 4.0, 0.5, 0.0, 0.0, 1.0);
    // R = 90° about z: (x, y, z) ↦ (−y, x, z); t = (1, 1, 1).
    let r = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let e = extrinsic(&r, &Vector3::new(1.0, 1.0, 1.0));
    // world = Rᵀ(x_cam − t) = Rᵀ(1, −0.25, 1); Rᵀ: (x, y, z) ↦ (y, −x, z) → (−0.25, −1, 1).
    let p = unproject_pixel(&e, &k, 3, 2, 2.0);
    assert!((p - Vector3::new(-0.25, -1.0, 1.0)).norm() < 1e-15, "{p}");
    // The camera centre −Rᵀt = −(1, −1, 1).
    let c = camera_center(&e);
    assert!((c - Vector3::new(-1.0, 1.0, -1.0)).norm() < 1e-15, "{c}");
}

#[test]
fn umeyama_recovers_an_exact_sim3() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..20 {
        let g = random_sim3(&mut rng);
        let src = random_points(&mut rng, 7);
        let dst: Vec<_> = src.iter().map(|p| g.transform_point(p)).collect();
        let w: Vec<f64> = (0..7).map(|_| 0.1 + rng.random::<f64>()).collect();
        let f = umeyama_weighted(&src, &dst, &w, true).unwrap();
        assert!((f.scale - g.scale).abs() < 1e-10 * g.scale);
        assert!((f.rotation - g.rotation).norm() < 1e-10);
        assert!((f.translation - g.translation).norm() < 1e-9);
        // Rigid mode on a rigid transform recovers it too, with s = 1.
        let rigid = Sim3 { scale: 1.0, ..g };
        let dst: Vec<_> = src.iter().map(|p| rigid.transform_point(p)).collect();
        let f = umeyama_weighted(&src, &dst, &w, false).unwrap();
        assert_eq!(f.scale, 1.0);
        assert!((f.rotation - g.rotation).norm() < 1e-10);
    }
}

#[test]
fn umeyama_integer_weights_equal_duplicated_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let src = random_points(&mut rng, 9);
    let dst = random_points(&mut rng, 9); // no exact solution: weights matter
    let reps: Vec<usize> = (0..9).map(|i| 1 + i % 4).collect();
    let w: Vec<f64> = reps.iter().map(|&r| r as f64).collect();
    let weighted = umeyama_weighted(&src, &dst, &w, true).unwrap();
    let (mut s2, mut d2) = (Vec::new(), Vec::new());
    for i in 0..9 {
        for _ in 0..reps[i] {
            s2.push(src[i]);
            d2.push(dst[i]);
        }
    }
    let ones = vec![1.0; s2.len()];
    let dup = umeyama_weighted(&s2, &d2, &ones, true).unwrap();
    assert!((weighted.scale - dup.scale).abs() < 1e-12);
    assert!((weighted.rotation - dup.rotation).norm() < 1e-12);
    assert!((weighted.translation - dup.translation).norm() < 1e-12);
    // A reflection is never returned.
    assert!((weighted.rotation.determinant() - 1.0).abs() < 1e-12);
}

#[test]
fn umeyama_rejects_degenerate_input() {
    let p = |x: f64| Vector3::new(x, 2.0 * x, -x);
    let line = vec![p(0.0), p(1.0), p(2.0), p(3.0)];
    assert!(umeyama_weighted(&line, &line, &[1.0; 4], true).is_err());
    let two = vec![p(0.0), Vector3::new(0.0, 1.0, 0.0)];
    assert!(umeyama_weighted(&two, &two, &[1.0; 2], true).is_err());
    let tri = vec![p(0.0), p(1.0), Vector3::new(0.0, 1.0, 0.0)];
    assert!(umeyama_weighted(&tri, &tri, &[0.0; 3], true).is_err());
    assert!(umeyama_weighted(&tri, &tri[..2], &[1.0; 3], true).is_err());
}

#[test]
fn sim3_transform_of_an_extrinsic_keeps_pixels_and_scales_depth() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let k = intrinsic();
    for _ in 0..50 {
        let g = random_sim3(&mut rng);
        let e = extrinsic(
            &random_rotation(&mut rng, 3.0),
            &Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)),
        );
        let e2 = g.transform_extrinsic(&e);
        // The camera centre moves with the world.
        let c = g.transform_point(&camera_center(&e));
        assert!((camera_center(&e2) - c).norm() < 1e-10 * (1.0 + c.norm()));
        // A point's camera coordinates scale by s: same pixel, depth × s.
        let x = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng));
        let cam = rot(&e) * x + trans(&e);
        let cam2 = rot(&e2) * g.transform_point(&x) + trans(&e2);
        assert!((cam2 - g.scale * cam).norm() < 1e-10 * (1.0 + cam2.norm()));
        // Unprojecting the scaled depth in the new frame gives the transformed point.
        if cam.z > 0.1 {
            let pix = k * (cam / cam.z);
            let (u, v) = (pix.x.round() as usize, pix.y.round() as usize);
            let p1 = g.transform_point(&unproject_pixel(&e, &k, u, v, cam.z));
            let p2 = unproject_pixel(&e2, &k, u, v, g.scale * cam.z);
            assert!((p1 - p2).norm() < 1e-9 * (1.0 + p1.norm()));
        }
        // Composition and inverse agree with point maps.
        let h = random_sim3(&mut rng);
        let gh = g.compose(&h);
        assert!((gh.transform_point(&x) - g.transform_point(&h.transform_point(&x))).norm() < 1e-9);
        let back = g.inverse().transform_point(&g.transform_point(&x));
        assert!((back - x).norm() < 1e-10);
    }
}

#[derive(Debug, Default)]
struct Errors {
    rot_deg: f64,
    center_rel: f64,
    scale_rel: f64,
}

impl Errors {
    fn max(&mut self, o: &Errors) {
        self.rot_deg = self.rot_deg.max(o.rot_deg);
        self.center_rel = self.center_rel.max(o.center_rel);
        self.scale_rel = self.scale_rel.max(o.scale_rel);
    }
}

/// A reference chunk and 4 other chunks, each in its own random Sim(3) frame. The anchor is
/// observed by all with noise and outliers; 3 other frames per chunk are exact in their chunk.
/// Aligns every chunk to the reference and measures the non-anchor cameras against the ground
/// truth expressed in the reference chunk's frame. Returns the worst errors of the fit under
/// test and of an oracle: the plain weighted Umeyama fit on the true inliers only, the best the
/// noise allows.
fn run_scene(seed: u64, noise: f64, outliers: f64, opts: &Sim3FitOptions) -> (Errors, Errors) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let anchor = gt_frame(&mut rng);
    let ref_to_global = random_sim3(&mut rng);
    let (er, dr, cr, bad_r) = observe_marked(&anchor, &ref_to_global, noise, outliers, &mut rng);
    let global_to_ref = ref_to_global.inverse();
    let mut worst = Errors::default();
    let mut worst_oracle = Errors::default();
    for _chunk in 0..4 {
        let to_global = random_sim3(&mut rng);
        let (ek, dk, ck, bad_k) = observe_marked(&anchor, &to_global, noise, outliers, &mut rng);
        let pair = AnchorPair {
            src: view(ek, &dk, &ck),
            dst: view(er, &dr, &cr),
        };
        let fit = fit_sim3_anchors(&[pair], opts).unwrap().transform;
        // The oracle: outliers' confidence set to 0, then no robustness.
        let clean = |c: &[f32], bad: &[bool]| -> Vec<f32> {
            c.iter()
                .zip(bad)
                .map(|(&c, &b)| if b { 0.0 } else { c })
                .collect()
        };
        let (ck0, cr0) = (clean(&ck, &bad_k), clean(&cr, &bad_r));
        let oracle_pair = AnchorPair {
            src: view(ek, &dk, &ck0),
            dst: view(er, &dr, &cr0),
        };
        let plain = Sim3FitOptions {
            iterations: 0,
            ..*opts
        };
        let oracle = fit_sim3_anchors(&[oracle_pair], &plain).unwrap().transform;
        let truth = global_to_ref.compose(&to_global);
        let frames: Vec<GtFrame> = (0..3).map(|_| gt_frame(&mut rng)).collect();
        for (t, out) in [(fit, &mut worst), (oracle, &mut worst_oracle)] {
            let mut e = Errors {
                scale_rel: (t.scale - truth.scale).abs() / truth.scale,
                ..Errors::default()
            };
            for f in &frames {
                let in_chunk = to_global.inverse().transform_extrinsic(&f.e);
                let aligned = t.transform_extrinsic(&in_chunk);
                let expected = global_to_ref.transform_extrinsic(&f.e);
                let r_err = rotation_angle_deg(&(rot(&aligned) * rot(&expected).transpose()));
                // Relative to the anchor's distance to the scene, in reference units.
                let extent = global_to_ref.scale * 2.5;
                let c_err = (camera_center(&aligned) - camera_center(&expected)).norm() / extent;
                e.rot_deg = e.rot_deg.max(r_err);
                e.center_rel = e.center_rel.max(c_err);
            }
            out.max(&e);
        }
    }
    (worst, worst_oracle)
}

fn report(what: &str, e: &Errors) {
    eprintln!(
        "{what}: rotation {:.4}°, camera centre {:.2e} of the scene distance, scale {:.2e}",
        e.rot_deg, e.center_rel, e.scale_rel
    );
}

#[test]
fn sim3_recovers_the_global_frame_from_noisy_chunks_with_outliers() {
    let opts = Sim3FitOptions::default();
    // 1% multiplicative depth noise, 15% gross outliers (biased: depth × U(0.2, 3.2)).
    let (e, oracle) = run_scene(10, 0.01, 0.15, &opts);
    report("sim3, 1% noise, 15% outliers", &e);
    report("oracle (true inliers, plain Umeyama)", &oracle);
    // Within a small factor of what the noise allows, and small in absolute terms.
    assert!(
        e.rot_deg <= 1.5 * oracle.rot_deg + 1e-6,
        "{e:?} vs {oracle:?}"
    );
    assert!(
        e.center_rel <= 1.5 * oracle.center_rel + 1e-6,
        "{e:?} vs {oracle:?}"
    );
    assert!(
        e.scale_rel <= 1.5 * oracle.scale_rel + 1e-6,
        "{e:?} vs {oracle:?}"
    );
    assert!(
        e.rot_deg < 0.25 && e.center_rel < 8e-3 && e.scale_rel < 2e-3,
        "{e:?}"
    );

    // Noise-free with outliers: exact up to f32 depth rounding.
    let (e, _) = run_scene(11, 0.0, 0.15, &opts);
    report("sim3, exact depths, 15% outliers", &e);
    assert!(
        e.rot_deg < 1e-4 && e.center_rel < 1e-6 && e.scale_rel < 1e-6,
        "{e:?}"
    );
}

#[test]
fn robust_start_and_reweighting_are_what_reject_the_outliers() {
    let plain = Sim3FitOptions {
        iterations: 0,
        ..Sim3FitOptions::default()
    };
    let robust = Sim3FitOptions::default();
    let (p, _) = run_scene(12, 0.01, 0.25, &plain);
    let (r, oracle) = run_scene(12, 0.01, 0.25, &robust);
    report("25% outliers per chunk (44% of pairs), plain Umeyama", &p);
    report("25% outliers per chunk (44% of pairs), robust", &r);
    report("25% outliers per chunk (44% of pairs), oracle", &oracle);
    assert!(
        r.scale_rel <= 1.5 * oracle.scale_rel + 1e-6,
        "{r:?} vs {oracle:?}"
    );
    assert!(
        r.rot_deg <= 1.5 * oracle.rot_deg + 1e-6,
        "{r:?} vs {oracle:?}"
    );
    assert!(p.scale_rel > 0.1, "plain fit unexpectedly good: {p:?}");
}

#[test]
fn robust_fit_reports_inliers() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let g = random_sim3(&mut rng);
    let src = random_points(&mut rng, 400);
    let mut dst: Vec<_> = src.iter().map(|p| g.transform_point(p)).collect();
    for d in dst.iter_mut().take(60) {
        *d += Vector3::new(5.0, -4.0, 3.0) * (1.0 + rng.random::<f64>());
    }
    for d in dst.iter_mut().skip(60) {
        *d += Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 1e-3;
    }
    let fit = fit_sim3_robust(&src, &dst, &vec![1.0; 400], &Sim3FitOptions::default()).unwrap();
    assert_eq!(fit.correspondences, 400);
    assert!(
        (330..=340).contains(&fit.inliers),
        "inliers {}",
        fit.inliers
    );
    assert!((fit.transform.scale - g.scale).abs() < 1e-3 * g.scale);
}

#[test]
fn several_anchors_are_pooled_in_one_fit() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let a1 = gt_frame(&mut rng);
    let a2 = gt_frame(&mut rng);
    let ref_to_global = random_sim3(&mut rng);
    let to_global = random_sim3(&mut rng);
    let truth = ref_to_global.inverse().compose(&to_global);
    let (er1, dr1, cr1) = observe(&a1, &ref_to_global, 0.005, 0.0, &mut rng);
    let (er2, dr2, cr2) = observe(&a2, &ref_to_global, 0.005, 0.0, &mut rng);
    let (ek1, mut dk1, ck1) = observe(&a1, &to_global, 0.005, 0.0, &mut rng);
    let (ek2, dk2, ck2) = observe(&a2, &to_global, 0.005, 0.0, &mut rng);
    // The first anchor's depth is valid at two pixels only: alone it cannot determine a Sim(3).
    for (i, d) in dk1.iter_mut().enumerate() {
        if i != 5 && i != 700 {
            *d = 0.0;
        }
    }
    let p1 = AnchorPair {
        src: view(ek1, &dk1, &ck1),
        dst: view(er1, &dr1, &cr1),
    };
    let p2 = AnchorPair {
        src: view(ek2, &dk2, &ck2),
        dst: view(er2, &dr2, &cr2),
    };
    let opts = Sim3FitOptions::default();
    let err = fit_sim3_anchors(&[p1], &opts).unwrap_err();
    assert!(err.to_string().contains("at least 3"), "{err}");
    let pooled = fit_sim3_anchors(&[p1, p2], &opts).unwrap();
    assert_eq!(pooled.correspondences, 2 + H * W);
    let alone = fit_sim3_anchors(&[p2], &opts).unwrap();
    assert_eq!(alone.correspondences, H * W);
    for f in [pooled, alone] {
        assert!((f.transform.scale - truth.scale).abs() < 2e-3 * truth.scale);
        assert!(rotation_angle_deg(&(f.transform.rotation * truth.rotation.transpose())) < 0.2);
    }
    // Mismatched map sizes are an error, not a panic.
    let bad = AnchorPair {
        src: DepthView {
            height: H - 1,
            ..view(ek2, &dk2, &ck2)
        },
        dst: view(er2, &dr2, &cr2),
    };
    assert!(fit_sim3_anchors(&[bad], &opts).is_err());
    assert!(fit_sim3_anchors(&[], &opts).is_err());
    // No valid depth at all: a clear error.
    let zeros = vec![0.0f32; H * W];
    let none = AnchorPair {
        src: view(ek2, &zeros, &ck2),
        dst: view(er2, &dr2, &cr2),
    };
    assert!(fit_sim3_anchors(&[none], &opts).is_err());
}

#[test]
fn authors_pose_transform_on_a_hand_checked_case() {
    // A_r = [Rz(90°) | (1, 2, 3)], A_k = [I | (0, 0, 1)].
    // A_k⁻¹ = [I | (0, 0, −1)], so T = A_r·A_k⁻¹ = [Rz | Rz·(0, 0, −1) + (1, 2, 3)] = [Rz | (1, 2, 2)].
    // E_i = [I | (4, 5, 6)]: T·E_i = [Rz | Rz·(4, 5, 6) + (1, 2, 2)] = [Rz | (−5, 4, 6) + (1, 2, 2)]
    //      = [Rz | (−4, 6, 8)].
    let rz = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let a_r = extrinsic(&rz, &Vector3::new(1.0, 2.0, 3.0));
    let a_k = extrinsic(&Matrix3::identity(), &Vector3::new(0.0, 0.0, 1.0));
    let t = authors_pose_transform(&a_r, &a_k).unwrap();
    let e_i = extrinsic(&Matrix3::identity(), &Vector3::new(4.0, 5.0, 6.0));
    let out = authors_apply_pose(&t, &e_i);
    assert!((rot(&out) - rz).norm() < 1e-15);
    assert!(
        (trans(&out) - Vector3::new(-4.0, 6.0, 8.0)).norm() < 1e-15,
        "{out}"
    );
    // The anchor itself maps onto A_r.
    assert!((authors_apply_pose(&t, &a_k) - a_r).norm() < 1e-15);
    // The correct change of world for camera-from-world matrices is the right product
    // E_i·A_k⁻¹·A_r: A_k⁻¹·A_r = [Rz | (1, 2, 3) + (0, 0, −1)] = [Rz | (1, 2, 2)], and
    // E_i·[Rz | (1, 2, 2)] = [Rz | (1, 2, 2) + (4, 5, 6)] = [Rz | (5, 7, 8)]. The released code's
    // left form gives (−4, 6, 8) instead: the quirk is reproduced, not fixed.
    assert!((trans(&out) - Vector3::new(5.0, 7.0, 8.0)).norm() > 1.0);
    // When the anchor predictions coincide (A_r = A_k), both forms are the identity.
    let same = authors_pose_transform(&a_k, &a_k).unwrap();
    assert!((authors_apply_pose(&same, &e_i) - e_i).norm() < 1e-15);
}

#[test]
fn authors_pose_transform_matches_the_closed_form() {
    // Independent check on random poses: A_k⁻¹ = [Rₖᵀ | −Rₖᵀtₖ], so
    // T·E_i = [R_r Rₖᵀ R_i | R_r Rₖᵀ t_i + t_r − R_r Rₖᵀ tₖ].
    let mut rng = ChaCha8Rng::seed_from_u64(20);
    for _ in 0..20 {
        let mk = |rng: &mut ChaCha8Rng| {
            extrinsic(
                &random_rotation(rng, 3.0),
                &Vector3::new(gauss(rng), gauss(rng), gauss(rng)),
            )
        };
        let (a_r, a_k, e_i) = (mk(&mut rng), mk(&mut rng), mk(&mut rng));
        let out = authors_apply_pose(&authors_pose_transform(&a_r, &a_k).unwrap(), &e_i);
        let rt = rot(&a_r) * rot(&a_k).transpose();
        let exp_r = rt * rot(&e_i);
        let exp_t = rt * trans(&e_i) + trans(&a_r) - rt * trans(&a_k);
        assert!((rot(&out) - exp_r).norm() < 1e-12);
        assert!((trans(&out) - exp_t).norm() < 1e-12);
    }
}

#[test]
fn authors_depth_scale_is_the_lower_median_of_valid_ratios() {
    // Ratios ref/k over valid pixels: 2/1 = 2, 3/1 = 3, 1/1 = 1, 8/2 = 4 → sorted 1, 2, 3, 4;
    // the lower of the two middle values is 2 (NumPy would give 2.5). Pixels where either depth
    // is ≤ 1e-6 are skipped (0 in ref; 1e-7 in k; NaN in ref).
    let d_ref = [2.0f32, 3.0, 0.0, 1.0, 5.0, 8.0, f32::NAN];
    let d_k = [1.0f32, 1.0, 7.0, 1.0, 1e-7, 2.0, 1.0];
    assert_eq!(authors_depth_scale(&d_ref, &d_k).unwrap(), 2.0);
    // Odd count: the plain median.
    assert_eq!(
        authors_depth_scale(&[1.0, 9.0, 4.0], &[1.0, 1.0, 1.0]).unwrap(),
        4.0
    );
    // No valid pixel: σ = 1.
    assert_eq!(authors_depth_scale(&[0.0, 1.0], &[1.0, 0.0]).unwrap(), 1.0);
    assert!(authors_depth_scale(&[1.0], &[1.0, 2.0]).is_err());
}
