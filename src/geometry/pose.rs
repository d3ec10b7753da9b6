//! Pose encoding (absT_quaR_FoV) ↔ extrinsic/intrinsic, and depth unprojection, as the official code.

/// Scalar-last quaternion (x, y, z, w) → row-major 3×3 rotation (`quat_to_mat`; dividing by
/// |q|² makes non-unit quaternions fine).
pub fn quat_to_mat(q: [f32; 4]) -> [f32; 9] {
    let [i, j, k, r] = q;
    let two_s = 2.0 / (i * i + j * j + k * k + r * r);
    [
        1.0 - two_s * (j * j + k * k),
        two_s * (i * j - k * r),
        two_s * (i * k + j * r),
        two_s * (i * j + k * r),
        1.0 - two_s * (i * i + k * k),
        two_s * (j * k - i * r),
        two_s * (i * k - j * r),
        two_s * (j * k + i * r),
        1.0 - two_s * (i * i + j * j),
    ]
}

/// `pose_encoding_to_extri_intri` for `S` encodings of 9 values and an `h × w` model input:
/// extrinsics `[S, 3, 4]` (camera-from-world, OpenCV) and intrinsics `[S, 3, 3]`
/// (f_y from fov_h = index 7, f_x from fov_w = index 8, principal point (w/2, h/2)).
pub fn pose_encoding_to_extri_intri(enc: &[f32], h: usize, w: usize) -> (Vec<f32>, Vec<f32>) {
    let s = enc.len() / 9;
    let mut ext = Vec::with_capacity(s * 12);
    let mut int = Vec::with_capacity(s * 9);
    for e in enc.chunks_exact(9) {
        let r = quat_to_mat([e[3], e[4], e[5], e[6]]);
        for row in 0..3 {
            ext.extend_from_slice(&r[row * 3..row * 3 + 3]);
            ext.push(e[row]);
        }
        let fy = (h as f32 / 2.0) / (e[7] / 2.0).tan();
        let fx = (w as f32 / 2.0) / (e[8] / 2.0).tan();
        int.extend_from_slice(&[
            fx,
            0.0,
            w as f32 / 2.0,
            0.0,
            fy,
            h as f32 / 2.0,
            0.0,
            0.0,
            1.0,
        ]);
    }
    (ext, int)
}

/// `unproject_depth_map_to_point_map`: depth `[S, H, W]`, extrinsics `[S, 3, 4]`, intrinsics
/// `[S, 3, 3]` → world points `[S, H, W, 3]`. Pixel (u, v) sits at integer coordinates (no +0.5);
/// camera coordinates are rounded to f32 and the inverse SE(3) is applied in f64, as the NumPy
/// reference does.
pub fn unproject_depth_map_to_point_map(
    depth: &[f32],
    extrinsics: &[f32],
    intrinsics: &[f32],
    h: usize,
    w: usize,
) -> Vec<f32> {
    let s = depth.len() / (h * w);
    let mut out = Vec::with_capacity(depth.len() * 3);
    for f in 0..s {
        let k = &intrinsics[f * 9..f * 9 + 9];
        let e = &extrinsics[f * 12..f * 12 + 12];
        let (fu, fv, cu, cv) = (k[0] as f64, k[4] as f64, k[2] as f64, k[5] as f64);
        let r = |i: usize, j: usize| e[i * 4 + j] as f64;
        let t = [e[3] as f64, e[7] as f64, e[11] as f64];
        // Closed-form inverse: R_c2w = Rᵀ, t_c2w = −Rᵀ t.
        let tw: Vec<f64> = (0..3)
            .map(|i| -(0..3).map(|j| r(j, i) * t[j]).sum::<f64>())
            .collect();
        for v in 0..h {
            for u in 0..w {
                let d = depth[(f * h + v) * w + u] as f64;
                let xc = [
                    ((u as f64 - cu) * d / fu) as f32 as f64,
                    ((v as f64 - cv) * d / fv) as f32 as f64,
                    d as f32 as f64,
                ];
                for (i, twi) in tw.iter().enumerate() {
                    let p: f64 = (0..3).map(|j| xc[j] * r(j, i)).sum::<f64>() + twi;
                    out.push(p as f32);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_pose_unprojects_to_camera_coordinates() {
        let enc = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.2, 1.4];
        let (e, k) = pose_encoding_to_extri_intri(&enc, 3, 5);
        assert_eq!(&e[..4], &[1.0, 0.0, 0.0, 0.0]);
        assert_eq!(k[2], 2.5);
        assert_eq!(k[5], 1.5);
        let depth = vec![2.0f32; 15];
        let p = unproject_depth_map_to_point_map(&depth, &e, &k, 3, 5);
        // Pixel (u=0, v=0): x = (0 − 2.5)·2/f_x.
        assert!((p[0] - (-2.5 * 2.0 / k[0])).abs() < 1e-6);
        assert!((p[2] - 2.0).abs() < 1e-7);
    }

    #[test]
    fn non_unit_quaternion_gives_a_rotation() {
        let r = quat_to_mat([0.2, -0.4, 0.1, 0.7]);
        for i in 0..3 {
            for j in 0..3 {
                let dot: f32 = (0..3).map(|k| r[i * 3 + k] * r[j * 3 + k]).sum();
                assert!((dot - if i == j { 1.0 } else { 0.0 }).abs() < 1e-5);
            }
        }
    }
}
