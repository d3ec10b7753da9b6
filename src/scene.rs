//! The host side's vocabulary, shared by the model's read-back, the pipeline's merge and every
//! exporter: a [`Camera`], one frame's [`FramePrediction`], the [`Photo`] it came from (with its
//! [`FrameWindow`] to the model input), and a [`Reconstruction`] of many frames.
//!
//! Every map is row-major at the frame's model input size: element `v·width + u` is pixel
//! column `u`, row `v`.

use std::borrow::Cow;

use anyhow::{Context, Result, bail, ensure};
use serde::Serialize;

pub use crate::geometry::camera::{Camera, FrameWindow, Intrinsics, Mat3x4};
use crate::geometry::{camera, pose};
use crate::model::HostOutputs;

/// A model input size, named so neither order is assumed (JSON: `{"width": …, "height": …}`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ImageSize {
    pub width: usize,
    pub height: usize,
}

impl ImageSize {
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }
}

/// One frame's predictions at the model input.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePrediction {
    /// Model input width and height: the size of every map below.
    pub width: usize,
    pub height: usize,
    pub camera: Camera,
    /// Depth (z in the camera frame) `[H·W]`.
    pub depth: Vec<f32>,
    /// Depth confidence `[H·W]` (VGGT: `1 + exp(·)`, so ≥ 1).
    pub depth_conf: Vec<f32>,
    /// Point-head world points `[H·W]`, in the same world as the camera, when the head ran.
    pub world_points: Option<Vec<[f32; 3]>>,
    /// Point-head confidence `[H·W]`.
    pub world_points_conf: Option<Vec<f32>>,
}

impl FramePrediction {
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// The depth map unprojected with the frame's camera (VGGT's unprojection: integer pixel
    /// grid, principal point from K), `[H·W]`.
    pub fn points_from_depth(&self) -> Vec<glam::DVec3> {
        self.camera
            .unproject_depth_map(&self.depth, self.width, self.height)
    }

    /// Checks every map's length and the camera.
    pub fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        let e = &self.camera.extrinsic;
        if e.iter().flatten().any(|v| !v.is_finite()) {
            bail!("extrinsic has a non-finite entry");
        }
        let (defect, det) = camera::rotation_defect(camera::rotation(e));
        // f32 predictions through VGGT's quat_to_mat are orthonormal to ~1e-6.
        if defect > 1e-3 || det <= 0.0 {
            bail!(
                "extrinsic rotation is not a rotation (|RᵀR − I| = {defect:.3e}, det = {det:.6})"
            );
        }
        Intrinsics::from_matrix(&self.camera.intrinsics.to_matrix())?;
        Ok(())
    }

    /// Checks every map's length against `width × height`, so consumers can index without
    /// panicking.
    pub fn check_lengths(&self) -> Result<()> {
        let (w, h) = (self.width, self.height);
        ensure!(w > 0 && h > 0, "empty {w}×{h} prediction");
        let n = self.pixels();
        let check = |name: &str, len: usize| -> Result<()> {
            if len != n {
                bail!("{name} has {len} values, expected H·W = {h}·{w} = {n}");
            }
            Ok(())
        };
        check("depth", self.depth.len())?;
        check("depth_conf", self.depth_conf.len())?;
        match (&self.world_points, &self.world_points_conf) {
            (Some(p), Some(c)) => {
                check("world_points", p.len())?;
                check("world_points_conf", c.len())?;
            }
            (None, None) => {}
            _ => bail!("world_points and world_points_conf must be given together"),
        }
        Ok(())
    }
}

/// The photo a frame came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Photo {
    /// As the user named it (a path). `transforms.json` writes it as `file_path`; COLMAP's
    /// `images.txt` uses its file name.
    pub source: String,
    /// Photo size `(width, height)` after EXIF orientation.
    pub original_size: (u32, u32),
    /// Original photo ↔ model input.
    pub window: FrameWindow,
    /// Colours of the model input `[H·W]`, sRGB.
    pub colors: Vec<[u8; 3]>,
}

impl Photo {
    /// A frame given as a tensor: the model input is the photo, coloured mid-grey.
    pub fn unnamed(index: usize, width: usize, height: usize) -> Photo {
        Photo {
            source: format!("frame_{index:04}"),
            original_size: (width as u32, height as u32),
            window: FrameWindow::IDENTITY,
            colors: vec![[128, 128, 128]; width * height],
        }
    }
}

/// Which world frame the cameras and points are in.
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

/// What the alignment of one chunk found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChunkAlignment {
    pub chunk: usize,
    /// s of the Sim(3), or the authors' depth factor σ_k.
    pub scale: f64,
    /// Angle of the rotation part (Sim(3): R; authors: the rotation block of T_k).
    pub rotation_deg: f64,
    pub translation: [f64; 3],
    /// Sim(3) only: anchor pixels used, inliers at the end, robust residual σ.
    pub correspondences: usize,
    pub inliers: usize,
    pub residual_sigma: f64,
}

/// How a chunked run produced the frames; empty for a reconstruction built by other means.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Chunking {
    /// The chunk each frame's outputs come from (0 for the anchors).
    pub source_chunk: Vec<usize>,
    /// The chunks as run, anchors first.
    pub chunks: Vec<Vec<usize>>,
    pub anchors: Vec<usize>,
    pub alignment: Vec<ChunkAlignment>,
    /// Each frame's camera-from-world as the alignment composed it in f64, before the rounding
    /// to VGGT's f32 precision that [`FramePrediction::camera`] holds (the authors' arithmetic
    /// is f64).
    pub extrinsics_f64: Vec<Mat3x4>,
    /// `[N, N]` descriptor cosine similarity, when the run partitioned.
    pub similarity: Option<Vec<f32>>,
}

/// Per-frame predictions read one frame at a time: all in memory (a `Vec`), or a store that
/// keeps some on disk and reads each back when asked. Exporters go through this, so a scene
/// never needs every frame in memory at once.
pub trait FrameRead {
    fn frame_count(&self) -> usize;
    /// Frame `i`: borrowed when it is in memory, read back when it is not.
    fn read_frame(&self, i: usize) -> Result<Cow<'_, FramePrediction>>;
}

impl FrameRead for Vec<FramePrediction> {
    fn frame_count(&self) -> usize {
        self.len()
    }
    fn read_frame(&self, i: usize) -> Result<Cow<'_, FramePrediction>> {
        match self.get(i) {
            Some(f) => Ok(Cow::Borrowed(f)),
            None => bail!("frame {i} is out of range for {} frames", self.len()),
        }
    }
}

/// Many frames in one world, in input order: what the pipeline returns and the exporters write.
/// `F` holds the frames: in memory by default, or a store that spills them to disk.
#[derive(Clone, Debug, PartialEq)]
pub struct Reconstruction<F = Vec<FramePrediction>> {
    pub frames: F,
    /// `photos[i]` is the photo of `frames[i]`.
    pub photos: Vec<Photo>,
    pub world_frame: WorldFrame,
    /// What one world unit is. VGGT's is arbitrary (normalised by the training data), not metres.
    pub units: String,
    pub chunking: Chunking,
    /// Points followed through the frames by the track head (empty unless asked for).
    pub point_tracks: Vec<PointTrack>,
}

/// A point followed through frames by the track head: sub-pixel observations in model-input
/// pixels (pixel centres at integers), at most one per frame, the first being the query in the
/// frame it was chosen in.
#[derive(Debug, Clone, PartialEq)]
pub struct PointTrack {
    /// `(frame, [x, y])`.
    pub observations: Vec<(u32, [f32; 2])>,
}

pub const VGGT_UNITS: &str = "arbitrary (VGGT's predicted scale; not metric)";

impl<F: FrameRead> Reconstruction<F> {
    /// The same scene over other frame storage.
    pub fn with_frames<G>(self, frames: G) -> Reconstruction<G> {
        Reconstruction {
            frames,
            photos: self.photos,
            world_frame: self.world_frame,
            units: self.units,
            chunking: self.chunking,
            point_tracks: self.point_tracks,
        }
    }

    /// Every frame read into memory.
    pub fn to_in_memory(&self) -> Result<Reconstruction> {
        let frames = (0..self.frames.frame_count())
            .map(|i| Ok(self.frames.read_frame(i)?.into_owned()))
            .collect::<Result<Vec<_>>>()?;
        Ok(Reconstruction {
            frames,
            photos: self.photos.clone(),
            world_frame: self.world_frame.clone(),
            units: self.units.clone(),
            chunking: self.chunking.clone(),
            point_tracks: self.point_tracks.clone(),
        })
    }

    /// Checks the shapes of frame `i` against its photo, naming the frame at fault.
    pub fn validate_frame(&self, i: usize, f: &FramePrediction) -> Result<()> {
        let p = self
            .photos
            .get(i)
            .with_context(|| format!("frame {i} has no photo"))?;
        let check = || -> Result<()> {
            f.validate()?;
            let (ow, oh) = p.original_size;
            if ow == 0 || oh == 0 {
                bail!("empty photo size {ow}×{oh}");
            }
            if p.colors.len() != f.pixels() {
                bail!(
                    "colors has {} values, expected H·W = {}·{} = {}",
                    p.colors.len(),
                    f.height,
                    f.width,
                    f.pixels()
                );
            }
            p.window.validate()
        };
        check().map_err(|e| e.context(format!("frame {i} ({})", p.source)))
    }

    /// The counts the exporters rely on: at least one frame, one photo per frame.
    pub fn validate_counts(&self) -> Result<()> {
        let n = self.frames.frame_count();
        if n == 0 {
            bail!("reconstruction has no frames");
        }
        if self.photos.len() != n {
            bail!(
                "reconstruction has {n} frames but {} photos",
                self.photos.len()
            );
        }
        Ok(())
    }
}

impl Reconstruction {
    /// Frames in VGGT's own world (the first camera's), with their photos.
    pub fn new(frames: Vec<FramePrediction>, photos: Vec<Photo>) -> Self {
        Self {
            frames,
            photos,
            world_frame: WorldFrame::FirstCamera,
            units: VGGT_UNITS.to_string(),
            chunking: Chunking::default(),
            point_tracks: Vec::new(),
        }
    }

    /// Each frame with its photo.
    pub fn iter(&self) -> impl Iterator<Item = (&FramePrediction, &Photo)> {
        self.frames.iter().zip(&self.photos)
    }

    /// Checks every shape and convention the exporters rely on, naming the frame at fault.
    pub fn validate(&self) -> Result<()> {
        self.validate_counts()?;
        for (i, f) in self.frames.iter().enumerate() {
            self.validate_frame(i, f)?;
        }
        Ok(())
    }
}

/// The frames of one forward pass: cameras decoded from the last pose encoding, the point-head
/// maps included.
pub fn frame_predictions(o: &HostOutputs) -> Result<Vec<FramePrediction>> {
    split_frames(
        o.pose_enc(),
        &o.depth,
        &o.depth_conf,
        &o.world_points,
        &o.world_points_conf,
        (o.h, o.w),
    )
}

/// Frames from VGGT's batched host arrays: pose encodings `[S, 9]`, depth and confidences
/// `[S, H, W]`, point maps `[S, H, W, 3]`.
pub fn split_frames(
    pose_enc: &[f32],
    depth: &[f32],
    depth_conf: &[f32],
    world_points: &[f32],
    world_points_conf: &[f32],
    (h, w): (usize, usize),
) -> Result<Vec<FramePrediction>> {
    let s = pose_enc.len() / 9;
    let hw = h * w;
    ensure!(
        pose_enc.len() == s * 9
            && depth.len() == s * hw
            && depth_conf.len() == s * hw
            && world_points.len() == s * hw * 3
            && world_points_conf.len() == s * hw,
        "the model returned outputs of the wrong sizes for {s} frames of {h}×{w}"
    );
    let (extrinsic, intrinsic) = pose::pose_encoding_to_extri_intri(pose_enc, h, w);
    (0..s)
        .map(|j| {
            Ok(FramePrediction {
                width: w,
                height: h,
                camera: Camera::from_vggt(
                    &extrinsic[j * 12..(j + 1) * 12],
                    &intrinsic[j * 9..(j + 1) * 9],
                )?,
                depth: depth[j * hw..(j + 1) * hw].to_vec(),
                depth_conf: depth_conf[j * hw..(j + 1) * hw].to_vec(),
                world_points: Some(
                    world_points[j * hw * 3..(j + 1) * hw * 3]
                        .chunks_exact(3)
                        .map(|p| [p[0], p[1], p[2]])
                        .collect(),
                ),
                world_points_conf: Some(world_points_conf[j * hw..(j + 1) * hw].to_vec()),
            })
        })
        .collect()
}

/// Every tensor of the official outputs under the fixture's names and shapes: the model's own
/// plus the decoded `camera.extrinsic` `[1, S, 3, 4]`, `camera.intrinsic` `[1, S, 3, 3]` and
/// `world_points_from_depth` `[S, H, W, 3]` (the official unprojection, f32 camera coordinates).
pub fn fixture_tensors(o: &HostOutputs) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let (s, h, w) = (o.frames, o.h, o.w);
    let (extrinsic, intrinsic) = pose::pose_encoding_to_extri_intri(o.pose_enc(), h, w);
    let from_depth = pose::unproject_depth_map_to_point_map(&o.depth, &extrinsic, &intrinsic, h, w);
    let mut v = o.named();
    v.push(("camera.extrinsic".into(), vec![1, s, 3, 4], extrinsic));
    v.push(("camera.intrinsic".into(), vec![1, s, 3, 3], intrinsic));
    v.push((
        "world_points_from_depth".into(),
        vec![s, h, w, 3],
        from_depth,
    ));
    v
}
