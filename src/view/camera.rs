//! The camera a picture is taken with: a pose in OpenCV axes (x right, y down, z forward), a
//! pinhole with integer pixel centres, and the matrix that takes world points to wgpu's clip
//! space so that a point lands on the pixel `K [R|t] X` names.

use glam::{DMat3, DMat4, DVec2, DVec3, DVec4, Mat4};

use super::scene_data::{FrameCamera, SceneData};

/// Pinhole intrinsics for an image of `width × height` pixels. Pixel `i` covers `[i − 0.5,
/// i + 0.5)`: its centre is at the integer `i` (VGGT's and `cameras.json`'s convention; COLMAP's
/// centres at `i + 0.5` are `cx − 0.5` here).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub skew: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Pinhole {
    /// The same camera on an image of another size: the photo's extent maps onto the new one.
    pub fn resized(&self, width: u32, height: u32) -> Pinhole {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        Pinhole {
            fx: self.fx * sx,
            fy: self.fy * sy,
            skew: self.skew * sx,
            // Edges, not centres, scale: the centre of pixel i sits at i + 0.5 from the edge.
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            width,
            height,
        }
    }

    /// The same camera on an image of another size, its photo scaled alike on both axes to fit
    /// and centred (a window of another shape shows the photo's view undistorted, with margins).
    pub fn fitted(&self, width: u32, height: u32) -> Pinhole {
        let s = f64::min(
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        let ox = 0.5 * (width as f64 - s * self.width as f64);
        let oy = 0.5 * (height as f64 - s * self.height as f64);
        Pinhole {
            fx: self.fx * s,
            fy: self.fy * s,
            skew: self.skew * s,
            cx: (self.cx + 0.5) * s + ox - 0.5,
            cy: (self.cy + 0.5) * s + oy - 0.5,
            width,
            height,
        }
    }

    /// A centred camera with square pixels and a vertical field of view of `fov_y` radians.
    pub fn centred(width: u32, height: u32, fov_y: f64) -> Pinhole {
        let f = 0.5 * height as f64 / (0.5 * fov_y).tan();
        Pinhole {
            fx: f,
            fy: f,
            skew: 0.0,
            cx: 0.5 * width as f64 - 0.5,
            cy: 0.5 * height as f64 - 0.5,
            width,
            height,
        }
    }
}

/// A pose and a pinhole: what a render is seen through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCamera {
    /// Camera-from-world rotation (rows: the camera's x, y, z axes in world coordinates).
    pub rotation: DMat3,
    pub translation: DVec3,
    pub pinhole: Pinhole,
}

/// A sphere holding the scene: where orbits look and how far they stand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub centre: DVec3,
    pub radius: f64,
}

/// The vertical field of view of orbit and preview views.
pub const ORBIT_FOV_Y_DEGREES: f64 = 50.0;

impl Bounds {
    /// The box spanning the 1st to 99th percentile of the points on each axis (a few stray
    /// points far out would otherwise shrink the scene to a dot) and every camera centre.
    pub fn of_scene(scene: &SceneData) -> Bounds {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        let pts = &scene.points.xyz;
        if !pts.is_empty() {
            // A strided sample is plenty for percentiles and keeps a huge cloud cheap.
            let step = (pts.len() / 200_000).max(1);
            for axis in 0..3 {
                let mut v: Vec<f32> = pts
                    .iter()
                    .step_by(step)
                    .map(|p| p[axis])
                    .filter(|x| x.is_finite())
                    .collect();
                if v.is_empty() {
                    continue;
                }
                let a = crate::io::export::points::percentile(&mut v, 1.0).unwrap() as f64;
                let b = crate::io::export::points::percentile(&mut v, 99.0).unwrap() as f64;
                lo[axis] = lo[axis].min(a);
                hi[axis] = hi[axis].max(b);
            }
        }
        for c in &scene.cameras {
            let c = c.center();
            lo = lo.min(c);
            hi = hi.max(c);
        }
        if !lo.is_finite() || !hi.is_finite() {
            return Bounds {
                centre: DVec3::ZERO,
                radius: 1.0,
            };
        }
        let radius = 0.5 * (hi - lo).length();
        Bounds {
            centre: 0.5 * (lo + hi),
            // A single point or camera still needs room around it.
            radius: if radius > 1e-9 { radius } else { 1.0 },
        }
    }
}

impl ViewCamera {
    /// Through frame `cam`'s own camera, on an image of `width × height` (its photo's size gives
    /// pixel for pixel the photo's projection).
    pub fn through(cam: &FrameCamera, width: u32, height: u32) -> ViewCamera {
        let mut v = ViewCamera::through_photo(cam);
        v.pinhole = v.pinhole.resized(width, height);
        v
    }

    /// Through frame `cam`'s camera on a `width × height` image, the photo fitted undistorted
    /// ([`Pinhole::fitted`]).
    pub fn through_fitted(cam: &FrameCamera, width: u32, height: u32) -> ViewCamera {
        let mut v = ViewCamera::through_photo(cam);
        v.pinhole = v.pinhole.fitted(width, height);
        v
    }

    /// Through frame `cam`'s camera at its photo's size.
    fn through_photo(cam: &FrameCamera) -> ViewCamera {
        let k = cam.intrinsic;
        let photo = Pinhole {
            fx: k[0][0],
            fy: k[1][1],
            skew: k[0][1],
            cx: k[0][2],
            cy: k[1][2],
            width: cam.width,
            height: cam.height,
        };
        ViewCamera {
            rotation: cam.rotation,
            translation: cam.translation,
            pinhole: photo,
        }
    }

    /// Looking at `bounds.centre` from azimuth `az` and elevation `el` (degrees), far enough
    /// that the bounding sphere fits the picture. The orbit's frame is the reference camera's:
    /// azimuth 0 and elevation 0 look along its viewing direction, positive azimuth turns
    /// towards its right, positive elevation rises above it (towards its −y, "up" in a photo).
    pub fn orbit(
        reference: &FrameCamera,
        bounds: Bounds,
        az: f64,
        el: f64,
        width: u32,
        height: u32,
    ) -> ViewCamera {
        let distance = fit_distance(bounds, width, height);
        ViewCamera::orbit_at(reference, bounds.centre, distance, az, el, width, height)
    }

    /// Looking at `target` from `distance` away, at azimuth `az` and elevation `el` (degrees)
    /// in the reference camera's frame as [`ViewCamera::orbit`] has them.
    pub fn orbit_at(
        reference: &FrameCamera,
        target: DVec3,
        distance: f64,
        az: f64,
        el: f64,
        width: u32,
        height: u32,
    ) -> ViewCamera {
        let frame = OrbitFrame::of(reference);
        let dir = frame.direction(az, el);
        let pinhole = Pinhole::centred(width, height, ORBIT_FOV_Y_DEGREES.to_radians());
        let eye = target - distance * dir;
        let z = dir;
        let mut x = frame.down.cross(z);
        if x.length() < 1e-9 {
            // Straight up or down: the reference's right stays right.
            x = frame.right;
        }
        let x = x.normalize();
        let y = z.cross(x);
        let rotation = DMat3::from_cols(x, y, z).transpose();
        ViewCamera {
            rotation,
            translation: -(rotation * eye),
            pinhole,
        }
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        -(self.rotation.transpose() * self.translation)
    }

    /// The picture written as `preview.png`: above and behind the first camera, looking at the
    /// scene's centre.
    pub fn preview(scene: &SceneData, width: u32, height: u32) -> ViewCamera {
        ViewCamera::orbit(
            &scene.cameras[0],
            Bounds::of_scene(scene),
            PREVIEW_AZIMUTH,
            PREVIEW_ELEVATION,
            width,
            height,
        )
    }

    pub fn to_camera(&self, x: DVec3) -> DVec3 {
        self.rotation * x + self.translation
    }

    /// The pixel (integer centres) a world point projects to, `None` behind the camera.
    pub fn project(&self, x: DVec3) -> Option<DVec2> {
        let c = self.to_camera(x);
        if c.z <= 0.0 {
            return None;
        }
        let p = &self.pinhole;
        Some(DVec2::new(
            (p.fx * c.x + p.skew * c.y) / c.z + p.cx,
            p.fy * c.y / c.z + p.cy,
        ))
    }

    /// World → wgpu clip space, depth `near` → 0 and `far` → 1. Framebuffer pixel `i` covers
    /// `[i, i + 1)`, so the pinhole's integer centres move by half a pixel; framebuffer y points
    /// down as OpenCV's does, NDC y up.
    pub fn clip_from_world(&self, near: f64, far: f64) -> Mat4 {
        let p = &self.pinhole;
        let (w, h) = (p.width as f64, p.height as f64);
        let a = far / (far - near);
        let clip_from_camera = DMat4::from_cols(
            DVec4::new(2.0 * p.fx / w, 0.0, 0.0, 0.0),
            DVec4::new(2.0 * p.skew / w, -2.0 * p.fy / h, 0.0, 0.0),
            DVec4::new(
                2.0 * (p.cx + 0.5) / w - 1.0,
                1.0 - 2.0 * (p.cy + 0.5) / h,
                a,
                1.0,
            ),
            DVec4::new(0.0, 0.0, -a * near, 0.0),
        );
        let r = self.rotation;
        let camera_from_world = DMat4::from_cols(
            r.x_axis.extend(0.0),
            r.y_axis.extend(0.0),
            r.z_axis.extend(0.0),
            self.translation.extend(1.0),
        );
        (clip_from_camera * camera_from_world).as_mat4()
    }

    /// Near and far planes holding every point given (camera depths), with a little room; the
    /// near plane stays within 10⁴ of the far one so depth testing keeps its precision.
    pub fn depth_range(&self, points: impl Iterator<Item = DVec3>) -> (f64, f64) {
        let (mut zmin, mut zmax) = (f64::INFINITY, 0f64);
        for x in points {
            let z = self.to_camera(x).z;
            if z > 0.0 && z.is_finite() {
                zmin = zmin.min(z);
                zmax = zmax.max(z);
            }
        }
        if zmax <= 0.0 {
            return (0.01, 1.0);
        }
        let far = zmax * 1.01;
        (f64::max(zmin * 0.5, far * 1e-4), far)
    }
}

/// The axes orbits turn about: a reference camera's right, down and forward in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrbitFrame {
    pub right: DVec3,
    pub down: DVec3,
    pub forward: DVec3,
}

impl OrbitFrame {
    pub fn of(reference: &FrameCamera) -> OrbitFrame {
        let r = reference.rotation;
        OrbitFrame {
            right: r.row(0),
            down: r.row(1),
            forward: r.row(2),
        }
    }

    /// The unit viewing direction at azimuth `az` and elevation `el` (degrees).
    pub fn direction(&self, az: f64, el: f64) -> DVec3 {
        let (az, el) = (az.to_radians(), el.to_radians());
        let level = az.cos() * self.forward + az.sin() * self.right;
        (el.cos() * level + el.sin() * self.down).normalize()
    }

    /// The azimuth and elevation (degrees) of viewing direction `dir`: the inverse of
    /// [`OrbitFrame::direction`].
    pub fn angles(&self, dir: DVec3) -> (f64, f64) {
        let d = dir.normalize();
        let el = d.dot(self.down).clamp(-1.0, 1.0).asin();
        let az = d.dot(self.right).atan2(d.dot(self.forward));
        (az.to_degrees(), el.to_degrees())
    }
}

/// How far from `bounds.centre` an orbit of a `width × height` picture stands for the bounding
/// sphere to fit: the half-angle of the narrower side decides it.
pub fn fit_distance(bounds: Bounds, width: u32, height: u32) -> f64 {
    let pinhole = Pinhole::centred(width, height, ORBIT_FOV_Y_DEGREES.to_radians());
    let half = (0.5 * width.min(height) as f64 / pinhole.fy).atan();
    bounds.radius / half.sin()
}

/// The preview's azimuth (degrees): along the first camera's view.
pub const PREVIEW_AZIMUTH: f64 = 0.0;
/// The preview's elevation (degrees): above the first camera, looking down at the scene.
pub const PREVIEW_ELEVATION: f64 = 30.0;
