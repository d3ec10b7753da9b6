//! Camera conventions for exports: camera-to-world, quaternions, OpenCV ↔ OpenGL axes, projection,
//! and the mapping of intrinsics from the model's input back to the original photo.
//!
//! Conventions (VGGT's own):
//! - An extrinsic is camera-from-world `[R | t]` in OpenCV axes (x right, y down, z forward):
//!   `x_cam = R·x_world + t`; the camera centre is `−Rᵀt`.
//! - Intrinsics are `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, zero skew. VGGT's `K` is at the model
//!   input size with `cx = W/2`, `cy = H/2`, and it is used with **integer pixel indices** (pixel `u`
//!   has its centre at `u`): this module calls that the *index convention*. COLMAP and nerfstudio put
//!   the centre of pixel `u` at `u + 0.5` (the *edge convention*, where pixel `u` covers `[u, u+1)`).
//! - All host math is f64: a world point 10⁴ units away still projects to well under 1e-3 px.

use anyhow::{Result, bail};
use glam::{DMat3, DVec2, DVec3};
use serde::{Deserialize, Serialize};

/// A 3×4 matrix in row-major order, as VGGT's extrinsics are stored.
pub type Mat3x4 = [[f64; 4]; 3];
/// A 4×4 matrix in row-major order (JSON exports write rows).
pub type Mat4 = [[f64; 4]; 4];

/// `R` of a row-major `[R | t]`.
pub fn rotation(ext: &Mat3x4) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(ext[0][0], ext[1][0], ext[2][0]),
        DVec3::new(ext[0][1], ext[1][1], ext[2][1]),
        DVec3::new(ext[0][2], ext[1][2], ext[2][2]),
    )
}

/// `t` of a row-major `[R | t]`.
pub fn translation(ext: &Mat3x4) -> DVec3 {
    DVec3::new(ext[0][3], ext[1][3], ext[2][3])
}

/// Row-major `[R | t]` from its parts.
pub fn compose(r: DMat3, t: DVec3) -> Mat3x4 {
    let mut m = [[0.0; 4]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        let ri = r.row(i);
        *row = [ri.x, ri.y, ri.z, t[i]];
    }
    m
}

/// Camera-to-world `[Rᵀ | −Rᵀt]` of a camera-from-world extrinsic (closed-form SE(3) inverse).
pub fn camera_to_world(ext: &Mat3x4) -> Mat3x4 {
    let rt = rotation(ext).transpose();
    compose(rt, -(rt * translation(ext)))
}

/// The camera centre in world coordinates, `−Rᵀt`.
pub fn camera_center(ext: &Mat3x4) -> DVec3 {
    -(rotation(ext).transpose() * translation(ext))
}

/// `R·x + t`.
pub fn world_to_camera(ext: &Mat3x4, x: DVec3) -> DVec3 {
    rotation(ext) * x + translation(ext)
}

/// `Rᵀ(x − t)`.
pub fn camera_to_world_point(ext: &Mat3x4, x_cam: DVec3) -> DVec3 {
    rotation(ext).transpose() * (x_cam - translation(ext))
}

/// Pads a 3×4 to a homogeneous 4×4.
pub fn to_homogeneous(m: &Mat3x4) -> Mat4 {
    [m[0], m[1], m[2], [0.0, 0.0, 0.0, 1.0]]
}

/// Largest `|RᵀR − I|` entry, and the determinant: how far a matrix is from a rotation.
pub fn rotation_defect(r: DMat3) -> (f64, f64) {
    let e = r.transpose() * r - DMat3::IDENTITY;
    let worst = e
        .to_cols_array()
        .iter()
        .fold(0.0f64, |a, &v| a.max(v.abs()));
    (worst, r.determinant())
}

/// Unit quaternion `[w, x, y, z]` (COLMAP order, Hamilton, `w ≥ 0`) of a rotation matrix.
///
/// Shepperd's method: take the largest of the four squared components as the pivot so that no
/// division is by a small number; works for any rotation including 180° turns. A slightly
/// non-orthonormal input (f32 predictions) gives the nearest unit quaternion after normalisation.
pub fn rotation_to_quat_wxyz(r: DMat3) -> [f64; 4] {
    let m = |i: usize, j: usize| r.col(j)[i];
    let trace = m(0, 0) + m(1, 1) + m(2, 2);
    let q = if trace >= m(0, 0).max(m(1, 1)).max(m(2, 2)) {
        let s = 2.0 * (1.0 + trace).sqrt();
        [
            0.25 * s,
            (m(2, 1) - m(1, 2)) / s,
            (m(0, 2) - m(2, 0)) / s,
            (m(1, 0) - m(0, 1)) / s,
        ]
    } else if m(0, 0) >= m(1, 1) && m(0, 0) >= m(2, 2) {
        let s = 2.0 * (1.0 + m(0, 0) - m(1, 1) - m(2, 2)).sqrt();
        [
            (m(2, 1) - m(1, 2)) / s,
            0.25 * s,
            (m(0, 1) + m(1, 0)) / s,
            (m(0, 2) + m(2, 0)) / s,
        ]
    } else if m(1, 1) >= m(2, 2) {
        let s = 2.0 * (1.0 + m(1, 1) - m(0, 0) - m(2, 2)).sqrt();
        [
            (m(0, 2) - m(2, 0)) / s,
            (m(0, 1) + m(1, 0)) / s,
            0.25 * s,
            (m(1, 2) + m(2, 1)) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + m(2, 2) - m(0, 0) - m(1, 1)).sqrt();
        [
            (m(1, 0) - m(0, 1)) / s,
            (m(0, 2) + m(2, 0)) / s,
            (m(1, 2) + m(2, 1)) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// Rotation matrix of a quaternion `[w, x, y, z]` (Hamilton; normalised implicitly, as VGGT's
/// `quat_to_mat`).
pub fn quat_wxyz_to_rotation(q: [f64; 4]) -> DMat3 {
    let [w, x, y, z] = q;
    let s = 2.0 / (w * w + x * x + y * y + z * z);
    // Rows as written in the spec; glam wants columns, hence the transpose.
    DMat3::from_cols(
        DVec3::new(
            1.0 - s * (y * y + z * z),
            s * (x * y - z * w),
            s * (x * z + y * w),
        ),
        DVec3::new(
            s * (x * y + z * w),
            1.0 - s * (x * x + z * z),
            s * (y * z - x * w),
        ),
        DVec3::new(
            s * (x * z - y * w),
            s * (y * z + x * w),
            1.0 - s * (x * x + y * y),
        ),
    )
    .transpose()
}

/// Camera-to-world in OpenGL camera axes (x right, y up, z backward), as nerfstudio's
/// `transform_matrix`: the OpenCV camera-to-world with its y and z columns negated. The world frame
/// itself is unchanged.
pub fn camera_to_world_opengl(ext: &Mat3x4) -> Mat4 {
    let mut c2w = to_homogeneous(&camera_to_world(ext));
    for row in c2w.iter_mut().take(3) {
        row[1] = -row[1];
        row[2] = -row[2];
    }
    c2w
}

/// World point from an OpenCV-axes world (VGGT: frame 0's camera, y down, z forward) to glTF's
/// y-up, −z-forward convention: a 180° turn about x, `(x, −y, −z)`. It is a proper rotation, so
/// handedness is kept and frame 0 looks down glTF's −z.
pub fn opencv_to_gltf(p: DVec3) -> DVec3 {
    DVec3::new(p.x, -p.y, -p.z)
}

/// Pinhole intrinsics, zero skew.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// From a row-major 3×3 `K`; refuses skew, a bad last row and non-positive or non-finite focals.
    pub fn from_matrix(k: &[[f64; 3]; 3]) -> Result<Self> {
        if k.iter().flatten().any(|v| !v.is_finite()) {
            bail!("intrinsic matrix has a non-finite entry: {k:?}");
        }
        let tol = 1e-9 * (k[0][0].abs() + 1.0);
        if k[0][1].abs() > tol || k[1][0].abs() > tol || k[2] != [0.0, 0.0, 1.0] {
            bail!("intrinsic matrix must be [[fx,0,cx],[0,fy,cy],[0,0,1]] (no skew), got {k:?}");
        }
        if k[0][0] <= 0.0 || k[1][1] <= 0.0 {
            bail!("intrinsic focal lengths must be positive, got {k:?}");
        }
        Ok(Self {
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
        })
    }

    pub fn to_matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The same camera with pixel centres at `index + 0.5` (COLMAP, nerfstudio): the principal
    /// point moves by half a pixel, focals are unchanged.
    pub fn to_edge_convention(&self) -> Self {
        Self {
            cx: self.cx + 0.5,
            cy: self.cy + 0.5,
            ..*self
        }
    }

    /// Pixel of a camera-frame point; `None` behind (or on) the camera plane.
    pub fn project_camera_point(&self, x: DVec3) -> Option<DVec2> {
        // NaN depth is behind the camera too.
        if x.z.is_nan() || x.z <= 0.0 {
            return None;
        }
        Some(DVec2::new(
            self.fx * x.x / x.z + self.cx,
            self.fy * x.y / x.z + self.cy,
        ))
    }

    /// Camera-frame point at pixel `(u, v)` and depth `d` (z), as VGGT's unprojection.
    pub fn unproject_to_camera(&self, u: f64, v: f64, d: f64) -> DVec3 {
        DVec3::new((u - self.cx) * d / self.fx, (v - self.cy) * d / self.fy, d)
    }
}

/// A pinhole camera: camera-from-world `[R | t]` (OpenCV axes, row-major, f64) and `K` at the
/// model input (index convention). The host side's one camera type: VGGT's flat f32 arrays and
/// the alignment's nalgebra matrices are converted to and from it where they enter and leave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub extrinsic: Mat3x4,
    pub intrinsics: Intrinsics,
}

impl Camera {
    /// From VGGT's row-major `[3, 4]` extrinsic and `[3, 3]` intrinsic (f32, widened exactly);
    /// refuses a `K` with skew or a bad last row.
    pub fn from_vggt(extrinsic: &[f32], intrinsic: &[f32]) -> Result<Camera> {
        if extrinsic.len() != 12 || intrinsic.len() != 9 {
            bail!(
                "a camera needs 12 extrinsic and 9 intrinsic values, got {} and {}",
                extrinsic.len(),
                intrinsic.len()
            );
        }
        let e = std::array::from_fn(|r| std::array::from_fn(|c| extrinsic[r * 4 + c] as f64));
        let k = std::array::from_fn(|r| std::array::from_fn(|c| intrinsic[r * 3 + c] as f64));
        Ok(Camera {
            extrinsic: e,
            intrinsics: Intrinsics::from_matrix(&k)?,
        })
    }

    /// VGGT's row-major `[3, 4]` extrinsic and `[3, 3]` intrinsic, rounded to f32.
    pub fn to_vggt(&self) -> ([f32; 12], [f32; 9]) {
        let k = self.intrinsics.to_matrix();
        (
            std::array::from_fn(|i| self.extrinsic[i / 4][i % 4] as f32),
            std::array::from_fn(|i| k[i / 3][i % 3] as f32),
        )
    }

    /// The same camera with every entry rounded to f32, the precision VGGT predicts in.
    pub fn rounded_to_f32(&self) -> Camera {
        let r = |v: f64| v as f32 as f64;
        Camera {
            extrinsic: self.extrinsic.map(|row| row.map(r)),
            intrinsics: Intrinsics {
                fx: r(self.intrinsics.fx),
                fy: r(self.intrinsics.fy),
                cx: r(self.intrinsics.cx),
                cy: r(self.intrinsics.cy),
            },
        }
    }

    /// The camera centre in world coordinates, `−Rᵀt`.
    pub fn center(&self) -> DVec3 {
        camera_center(&self.extrinsic)
    }

    /// World point of pixel `(u, v)` (integer index convention, as VGGT) at depth `d`.
    pub fn unproject(&self, u: f64, v: f64, d: f64) -> DVec3 {
        unproject(&self.intrinsics, &self.extrinsic, u, v, d)
    }

    /// A row-major `width × height` depth map unprojected pixel by pixel.
    pub fn unproject_depth_map(&self, depth: &[f32], width: usize, height: usize) -> Vec<DVec3> {
        debug_assert_eq!(depth.len(), width * height);
        let mut out = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                out.push(self.unproject(u as f64, v as f64, depth[v * width + u] as f64));
            }
        }
        out
    }

    /// Pixel and depth of a world point; `None` behind the camera.
    pub fn project(&self, x_world: DVec3) -> Option<(DVec2, f64)> {
        project(&self.intrinsics, &self.extrinsic, x_world)
    }
}

/// Projects a world point with `K [R | t]`: `(pixel, depth)`; `None` behind the camera.
pub fn project(k: &Intrinsics, ext: &Mat3x4, x_world: DVec3) -> Option<(DVec2, f64)> {
    let xc = world_to_camera(ext, x_world);
    k.project_camera_point(xc).map(|p| (p, xc.z))
}

/// World point of pixel `(u, v)` at depth `d`: VGGT's `unproject_depth_map_to_point_map` for one
/// pixel, in f64.
pub fn unproject(k: &Intrinsics, ext: &Mat3x4, u: f64, v: f64, d: f64) -> DVec3 {
    camera_to_world_point(ext, k.unproject_to_camera(u, v, d))
}

/// The map between an original photo and the model input it became: an axis-aligned scale plus
/// offset in **continuous pixel coordinates with the edge convention** (pixel `i` covers
/// `[i, i+1)`; its centre is `i + 0.5`):
///
/// `x_model = scale_x · x_original + offset_x`, `y_model = scale_y · y_original + offset_y`.
///
/// This is exact for Pillow's resampler, which maps output centre `o + 0.5` to input coordinate
/// `(o + 0.5)·in/out`. For the official preprocessing (resize `w×h → rw×rh`, then a crop of
/// `crop_x, crop_y` resized pixels off the top-left, then `pad_x, pad_y` of padding on the top-left):
/// `scale_x = rw / w`, `offset_x = pad_x − crop_x` (likewise y); see [`FrameWindow::from_resize`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameWindow {
    pub scale_x: f64,
    pub scale_y: f64,
    pub offset_x: f64,
    pub offset_y: f64,
}

impl FrameWindow {
    /// The model input is the photo itself.
    pub const IDENTITY: Self = Self {
        scale_x: 1.0,
        scale_y: 1.0,
        offset_x: 0.0,
        offset_y: 0.0,
    };

    /// Original `(w, h)` resized to `resized (rw, rh)`, then `crop (cx, cy)` resized pixels cut off
    /// the left/top, then `pad (px, py)` pixels added on the left/top (any batch padding included).
    pub fn from_resize(
        original: (u32, u32),
        resized: (u32, u32),
        crop: (u32, u32),
        pad: (u32, u32),
    ) -> Self {
        Self {
            scale_x: resized.0 as f64 / original.0 as f64,
            scale_y: resized.1 as f64 / original.1 as f64,
            offset_x: pad.0 as f64 - crop.0 as f64,
            offset_y: pad.1 as f64 - crop.1 as f64,
        }
    }

    pub fn validate(&self) -> Result<()> {
        let v = [self.scale_x, self.scale_y, self.offset_x, self.offset_y];
        if v.iter().any(|x| !x.is_finite()) || self.scale_x <= 0.0 || self.scale_y <= 0.0 {
            bail!("frame window must have finite offsets and positive scales, got {self:?}");
        }
        Ok(())
    }

    /// Edge-convention original coordinates → model coordinates.
    pub fn original_to_model(&self, p: DVec2) -> DVec2 {
        DVec2::new(
            self.scale_x * p.x + self.offset_x,
            self.scale_y * p.y + self.offset_y,
        )
    }

    /// Edge-convention model coordinates → original coordinates.
    pub fn model_to_original(&self, p: DVec2) -> DVec2 {
        DVec2::new(
            (p.x - self.offset_x) / self.scale_x,
            (p.y - self.offset_y) / self.scale_y,
        )
    }

    /// Index-convention model pixel → index-convention original coordinates.
    pub fn model_index_to_original_index(&self, u: f64, v: f64) -> DVec2 {
        self.model_to_original(DVec2::new(u + 0.5, v + 0.5)) - DVec2::splat(0.5)
    }

    /// The rectangle `[x0, y0, x1, y1]` (edge convention, model pixels) the photo occupies; the rest
    /// of the model input is padding (or, after a crop, the photo extends beyond it).
    pub fn content_rect_model(&self, original: (u32, u32)) -> [f64; 4] {
        let a = self.original_to_model(DVec2::ZERO);
        let b = self.original_to_model(DVec2::new(original.0 as f64, original.1 as f64));
        [a.x, a.y, b.x, b.y]
    }

    /// Intrinsics at the model input (index convention) → the same camera on the original photo
    /// (index convention). Composes `K` with the window's inverse: `fx' = fx / scale_x`,
    /// `cx' = (cx + 0.5 − offset_x) / scale_x − 0.5`.
    ///
    /// VGGT's `demo_colmap.py` instead scales the focals and then forces the principal point to
    /// the photo's centre; that drops half a pixel and any off-centre crop, so its points do not
    /// project back onto the pixels they came from. Here they do, exactly.
    pub fn intrinsics_to_original(&self, k: &Intrinsics) -> Intrinsics {
        Intrinsics {
            fx: k.fx / self.scale_x,
            fy: k.fy / self.scale_y,
            cx: (k.cx + 0.5 - self.offset_x) / self.scale_x - 0.5,
            cy: (k.cy + 0.5 - self.offset_y) / self.scale_y - 0.5,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rot(axis: DVec3, angle: f64) -> DMat3 {
        DMat3::from_axis_angle(axis.normalize(), angle)
    }

    #[test]
    fn quaternion_round_trip_including_half_turns() {
        let cases = [
            rot(DVec3::X, 0.0),
            rot(DVec3::new(1.0, 2.0, 3.0), 0.7),
            rot(DVec3::X, std::f64::consts::PI),
            rot(DVec3::Y, std::f64::consts::PI),
            rot(DVec3::Z, std::f64::consts::PI),
            rot(DVec3::new(1.0, 1.0, 0.0), std::f64::consts::PI),
            rot(DVec3::new(-0.3, 0.2, 0.9), 3.0),
        ];
        for r in cases {
            let q = rotation_to_quat_wxyz(r);
            assert!(q[0] >= 0.0);
            let back = quat_wxyz_to_rotation(q);
            let d = (back - r)
                .to_cols_array()
                .iter()
                .fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(d < 1e-12, "{r:?} → {q:?} → {back:?}");
            // Against glam's own conversion (xyzw): the same rotation, w first here.
            let g = glam::DQuat::from_mat3(&r);
            let s = if g.w < 0.0 { -1.0 } else { 1.0 };
            let gq = [s * g.w, s * g.x, s * g.y, s * g.z];
            for i in 0..4 {
                assert!((gq[i] - q[i]).abs() < 1e-9, "{gq:?} vs {q:?}");
            }
        }
    }

    #[test]
    fn window_maps_intrinsics_consistently() {
        let w = FrameWindow::from_resize((640, 480), (518, 389), (0, 0), (0, 3));
        let k = Intrinsics {
            fx: 400.0,
            fy: 410.0,
            cx: 259.0,
            cy: 196.0,
        };
        let ko = w.intrinsics_to_original(&k);
        let xc = DVec3::new(0.3, -0.2, 2.0);
        let pm = k.project_camera_point(xc).unwrap();
        let po = ko.project_camera_point(xc).unwrap();
        let via = w.model_index_to_original_index(pm.x, pm.y);
        assert!((via - po).length() < 1e-12);
    }
}
