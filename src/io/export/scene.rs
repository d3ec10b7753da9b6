//! What the pipeline hands the exporters: per-frame predictions as host arrays, plus the
//! statement of the world frame and the unit.

use anyhow::{Result, bail};

use crate::geometry::camera::{self, FrameWindow, Intrinsics, Mat3x4};

/// One frame's predictions. Every map is row-major at the model input size `model_size = (W, H)`:
/// element `v·W + u` is pixel column `u`, row `v`.
#[derive(Clone, Debug)]
pub struct Frame {
    /// The photo as the user named it (a path). `transforms.json` writes it as `file_path`;
    /// COLMAP's `images.txt` uses its file name.
    pub source: String,
    /// Original photo size `(w, h)`.
    pub original_size: (u32, u32),
    /// Model input size `(W, H)`.
    pub model_size: (u32, u32),
    /// Original photo ↔ model input (see [`FrameWindow`]).
    pub window: FrameWindow,
    /// Camera-from-world `[R | t]`, OpenCV axes, row-major.
    pub extrinsic: Mat3x4,
    /// `K` at the model input, index convention (VGGT: `cx = W/2`, `cy = H/2`), row-major.
    pub intrinsic: [[f64; 3]; 3],
    /// Depth (z in the camera frame) `[H·W]`.
    pub depth: Vec<f32>,
    /// Depth confidence `[H·W]` (VGGT: `1 + exp(·)`, so ≥ 1).
    pub depth_conf: Vec<f32>,
    /// Point-head world points `[H·W]`, in the same world frame as the extrinsics.
    pub world_points: Option<Vec<[f32; 3]>>,
    /// Point-head confidence `[H·W]`.
    pub world_points_conf: Option<Vec<f32>>,
    /// Colours of the model input `[H·W]`, sRGB.
    pub colors: Vec<[u8; 3]>,
}

/// Which world frame the extrinsics and points are in.
#[derive(Clone, Debug, PartialEq)]
pub enum WorldFrame {
    /// VGGT's own: the first frame's camera (OpenCV axes) is the world.
    FirstCamera,
    /// Aligned by the pipeline (e.g. DA-VGGT chunks merged by Sim(3)); the text says into what.
    Aligned(String),
}

impl WorldFrame {
    pub fn describe(&self) -> String {
        match self {
            WorldFrame::FirstCamera => "the camera of frame 0 (OpenCV axes: x right, y down, z \
                forward); frame 0's extrinsic is the identity"
                .to_string(),
            WorldFrame::Aligned(s) => s.clone(),
        }
    }
}

/// A reconstruction to export.
#[derive(Clone, Debug)]
pub struct Reconstruction {
    pub frames: Vec<Frame>,
    pub world_frame: WorldFrame,
    /// What one world unit is. VGGT's is arbitrary (normalised by the training data), not metres.
    pub units: String,
}

pub const VGGT_UNITS: &str = "arbitrary (VGGT's predicted scale; not metric)";

impl Reconstruction {
    pub fn new(frames: Vec<Frame>) -> Self {
        Self {
            frames,
            world_frame: WorldFrame::FirstCamera,
            units: VGGT_UNITS.to_string(),
        }
    }

    /// Checks every shape and convention the exporters rely on, naming the frame at fault.
    pub fn validate(&self) -> Result<()> {
        if self.frames.is_empty() {
            bail!("reconstruction has no frames");
        }
        for (i, f) in self.frames.iter().enumerate() {
            f.validate()
                .map_err(|e| e.context(format!("frame {i} ({})", f.source)))?;
        }
        Ok(())
    }
}

impl Frame {
    pub fn pixels(&self) -> usize {
        self.model_size.0 as usize * self.model_size.1 as usize
    }

    pub fn intrinsics(&self) -> Result<Intrinsics> {
        Intrinsics::from_matrix(&self.intrinsic)
    }

    /// Intrinsics on the original photo, index convention.
    pub fn intrinsics_original(&self) -> Result<Intrinsics> {
        Ok(self.window.intrinsics_to_original(&self.intrinsics()?))
    }

    fn validate(&self) -> Result<()> {
        let (w, h) = self.model_size;
        let (ow, oh) = self.original_size;
        if w == 0 || h == 0 || ow == 0 || oh == 0 {
            bail!("empty size: model {w}×{h}, original {ow}×{oh}");
        }
        let n = self.pixels();
        let check = |name: &str, len: usize| -> Result<()> {
            if len != n {
                bail!("{name} has {len} values, expected H·W = {h}·{w} = {n}");
            }
            Ok(())
        };
        check("depth", self.depth.len())?;
        check("depth_conf", self.depth_conf.len())?;
        check("colors", self.colors.len())?;
        match (&self.world_points, &self.world_points_conf) {
            (Some(p), Some(c)) => {
                check("world_points", p.len())?;
                check("world_points_conf", c.len())?;
            }
            (None, None) => {}
            _ => bail!("world_points and world_points_conf must be given together"),
        }
        if self.extrinsic.iter().flatten().any(|v| !v.is_finite()) {
            bail!("extrinsic has a non-finite entry");
        }
        let (defect, det) = camera::rotation_defect(camera::rotation(&self.extrinsic));
        // f32 predictions through VGGT's quat_to_mat are orthonormal to ~1e-6.
        if defect > 1e-3 || det <= 0.0 {
            bail!(
                "extrinsic rotation is not a rotation (|RᵀR − I| = {defect:.3e}, det = {det:.6})"
            );
        }
        self.intrinsics()?;
        self.window.validate()?;
        Ok(())
    }
}

/// Stand-in predictions with VGGT's conventions, for driving the pipeline and the exports before
/// (or without) the model: every frame sees the plane `z = 3` of frame 0's camera frame, from a
/// camera turned by 0.1 rad per frame about the plane's point `(0, 0, 3)`; horizontal field of view
/// 60°, principal point `(W/2, H/2)`, confidence highest at the image centre. Frame 0's extrinsic is
/// the identity, as VGGT's.
#[cfg(feature = "testing")]
pub fn synthetic_frame(
    index: usize,
    source: String,
    original_size: (u32, u32),
    model_size: (u32, u32),
    window: FrameWindow,
    colors: Vec<[u8; 3]>,
) -> Frame {
    use glam::{DMat3, DVec3};
    let (w, h) = model_size;
    let angle = 0.1 * index as f64;
    let target = DVec3::new(0.0, 0.0, 3.0);
    let c2w_r = DMat3::from_rotation_y(angle);
    let centre = target - 3.0 * (c2w_r * DVec3::Z);
    let r = c2w_r.transpose();
    let extrinsic = camera::compose(r, -(r * centre));
    let f = (w as f64 / 2.0) / (30f64.to_radians()).tan();
    let k = Intrinsics {
        fx: f,
        fy: f,
        cx: w as f64 / 2.0,
        cy: h as f64 / 2.0,
    };
    let n = w as usize * h as usize;
    let mut depth = Vec::with_capacity(n);
    let mut depth_conf = Vec::with_capacity(n);
    let mut points = Vec::with_capacity(n);
    for v in 0..h {
        for u in 0..w {
            let ray = c2w_r * k.unproject_to_camera(u as f64, v as f64, 1.0);
            // Camera-frame z of the ray's hit with the world plane z = 3; rays nearly parallel
            // to the plane are clamped far away.
            let d = ((target.z - centre.z) / ray.z.max(0.05)).min(100.0);
            let x = centre + d * ray;
            let r2 =
                ((u as f64 - k.cx) / w as f64).powi(2) + ((v as f64 - k.cy) / h as f64).powi(2);
            depth.push(d as f32);
            depth_conf.push((1.0 + 4.0 * (-4.0 * r2).exp()) as f32);
            points.push([x.x as f32, x.y as f32, x.z as f32]);
        }
    }
    let colors = if colors.len() == n {
        colors
    } else {
        vec![[128, 128, 128]; n]
    };
    Frame {
        source,
        original_size,
        model_size,
        window,
        extrinsic,
        intrinsic: k.to_matrix(),
        world_points_conf: Some(depth_conf.clone()),
        depth,
        depth_conf,
        world_points: Some(points),
        colors,
    }
}
