//! A synthetic scene and a fake [`ChunkModel`] built from it, for tests and pipeline benchmarks
//! without weights: known cameras and depth, returned by the fake the way VGGT returns them,
//! in the chunk's own world (the first frame's camera) at a per-chunk random scale.

use anyhow::{Result, ensure};
use nalgebra::{Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::chunk_model::{ChunkModel, EncodedFrames};
use crate::geometry::align::{
    Extrinsic, Intrinsic, Sim3, extrinsic_from_row_major, extrinsic_to_row_major,
};
use crate::geometry::camera::{self, Camera, FrameWindow, Intrinsics};
use crate::scene::{FramePrediction, ImageSize, Photo};

/// Ground truth: cameras on a loop around the origin, smooth positive depth maps.
#[derive(Debug, Clone)]
pub struct SyntheticScene {
    pub frames: usize,
    pub h: usize,
    pub w: usize,
    /// `[N, 3, 4]` camera-from-world in the global frame.
    pub extrinsic: Vec<f32>,
    pub intrinsic: Intrinsic,
    /// `[N, H, W]`.
    pub depth: Vec<f32>,
}

/// Token layout of the fake encoder: channel 0 carries the frame index (+i on patch 0, −i on
/// patch 1, so the descriptor mean cancels it; exact in f16 up to 2048), the rest a view feature
/// so that nearby cameras have similar descriptors.
pub const FAKE_PATCHES: usize = 4;
pub const FAKE_DIM: usize = 12;

impl SyntheticScene {
    pub fn new(frames: usize, h: usize, w: usize, seed: u64) -> SyntheticScene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut extrinsic = Vec::with_capacity(frames * 12);
        let mut depth = Vec::with_capacity(frames * h * w);
        for i in 0..frames {
            let a = std::f64::consts::TAU * i as f64 / frames.max(1) as f64 * 1.7;
            let c = Vector3::new(1.5 * a.cos(), 0.3 * (3.0 * a).sin(), 1.5 * a.sin());
            let look = Rotation3::from_scaled_axis(Vector3::new(
                0.1 * (rng.random::<f64>() - 0.5),
                -a + std::f64::consts::FRAC_PI_2,
                0.1 * (rng.random::<f64>() - 0.5),
            ))
            .into_inner();
            let t = -(look * c);
            let mut e = Extrinsic::zeros();
            e.fixed_view_mut::<3, 3>(0, 0).copy_from(&look);
            e.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
            extrinsic.extend(extrinsic_to_row_major(&e));
            let (p, q) = (rng.random::<f64>() * 3.0, rng.random::<f64>() * 3.0);
            for v in 0..h {
                for u in 0..w {
                    let d =
                        2.0 + 0.3 * (p + u as f64 * 0.7).sin() + 0.2 * (q + v as f64 * 0.5).cos();
                    depth.push(d as f32);
                }
            }
        }
        let f = 0.9 * w.max(h) as f64;
        let intrinsic = Intrinsic::new(
            f,
            0.0,
            w as f64 / 2.0,
            0.0,
            f,
            h as f64 / 2.0,
            0.0,
            0.0,
            1.0,
        );
        SyntheticScene {
            frames,
            h,
            w,
            extrinsic,
            intrinsic,
            depth,
        }
    }

    pub fn extrinsic(&self, i: usize) -> Extrinsic {
        extrinsic_from_row_major(&self.extrinsic[i * 12..(i + 1) * 12])
    }

    fn feature(&self, i: usize) -> [f32; FAKE_DIM - 1] {
        let (r, t) = (
            self.extrinsic(i).fixed_view::<3, 3>(0, 0).transpose(),
            self.extrinsic(i).column(3).into_owned(),
        );
        let c = -(r * t);
        std::array::from_fn(|k| {
            let w = 1.0 + k as f64 * 0.37;
            let v = match k % 3 {
                0 => (w * c.x + 0.3 * c.z).sin(),
                1 => (w * c.z - 0.2 * c.y).cos(),
                _ => (w * (c.x + c.z)).sin() * 0.5,
            };
            (v + 1.5) as f32
        })
    }
}

/// The fake model: `encode` emits [`FAKE_PATCHES`] × [`FAKE_DIM`] tokens per frame, `run_chunk`
/// reads the frame indices back from them and returns the ground truth re-expressed in the
/// chunk's world: x_chunk = (R₀·x + t₀)/s with (R₀, t₀) the first frame's camera and s a random
/// per-chunk scale, depth / s, with optional multiplicative depth noise.
pub struct SyntheticModel {
    pub scene: SyntheticScene,
    pub seed: u64,
    /// Relative depth noise (0 = exact).
    pub depth_noise: f64,
    /// Return point-head maps (the ground truth unprojected, in the chunk's world).
    pub with_points: bool,
    /// Pretend device bytes per frame slot, to exercise the peak accounting.
    pub bytes_per_frame: u64,
    /// Every chunk run, in order: its frames.
    pub calls: Vec<Vec<usize>>,
    /// Every encode call, in order.
    pub encoded: Vec<Vec<usize>>,
    peak: u64,
}

impl SyntheticModel {
    pub fn new(scene: SyntheticScene, seed: u64) -> Result<SyntheticModel> {
        ensure!(
            scene.frames <= 2048,
            "the synthetic model carries frame indices in f16 tokens: at most 2048 frames"
        );
        Ok(SyntheticModel {
            scene,
            seed,
            depth_noise: 0.0,
            with_points: true,
            bytes_per_frame: 1 << 20,
            calls: Vec::new(),
            encoded: Vec::new(),
            peak: 0,
        })
    }

    /// The Sim(3) taking the global world into the world of a chunk starting with `first`,
    /// at the chunk's scale 1/s.
    pub fn chunk_frame(&self, frames: &[usize]) -> Sim3 {
        let e = self.scene.extrinsic(frames[0]);
        let mut rng = ChaCha8Rng::seed_from_u64(chunk_hash(self.seed, frames));
        let s = 0.5 + 1.5 * rng.random::<f64>();
        Sim3 {
            scale: 1.0 / s,
            rotation: e.fixed_view::<3, 3>(0, 0).into_owned(),
            translation: e.fixed_view::<3, 1>(0, 3).into_owned() / s,
        }
    }
}

fn chunk_hash(seed: u64, frames: &[usize]) -> u64 {
    let mut h = seed ^ 0x9E37_79B9;
    for &f in frames {
        h = h.wrapping_mul(0x100_0000_01B3).wrapping_add(f as u64 + 1);
    }
    h
}

impl ChunkModel for SyntheticModel {
    fn frames(&self) -> usize {
        self.scene.frames
    }

    fn image_size(&self) -> ImageSize {
        ImageSize {
            width: self.scene.w,
            height: self.scene.h,
        }
    }

    fn encode(&mut self, frames: &[usize]) -> Result<EncodedFrames> {
        self.encoded.push(frames.to_vec());
        let mut tokens = Vec::with_capacity(frames.len() * FAKE_PATCHES * FAKE_DIM);
        for &f in frames {
            ensure!(f < self.scene.frames, "frame {f} out of range");
            let feat = self.scene.feature(f);
            for p in 0..FAKE_PATCHES {
                tokens.push(match p {
                    0 => f as f32,
                    1 => -(f as f32),
                    _ => 0.0,
                });
                tokens.extend(feat.iter().map(|v| v + 0.01 * p as f32));
            }
        }
        self.peak = self
            .peak
            .max(frames.len() as u64 * self.bytes_per_frame / 4);
        Ok(EncodedFrames {
            frames: frames.len(),
            patches: FAKE_PATCHES,
            dim: FAKE_DIM,
            tokens,
        })
    }

    fn run_chunk(&mut self, tokens: &EncodedFrames) -> Result<Vec<FramePrediction>> {
        ensure!(
            tokens.patches == FAKE_PATCHES && tokens.dim == FAKE_DIM,
            "not the synthetic model's tokens"
        );
        let per = FAKE_PATCHES * FAKE_DIM;
        let frames: Vec<usize> = (0..tokens.frames)
            .map(|j| tokens.tokens[j * per] as usize)
            .collect();
        self.calls.push(frames.clone());
        self.peak = self.peak.max(frames.len() as u64 * self.bytes_per_frame);
        let g = self.chunk_frame(&frames);
        let sc = &self.scene;
        let hw = sc.h * sc.w;
        let k: Vec<f32> = sc.intrinsic.transpose().iter().map(|&v| v as f32).collect();
        // Noise differs per chunk, as two VGGT passes disagree about the shared anchor.
        let mut rng = ChaCha8Rng::seed_from_u64(chunk_hash(self.seed, &frames) ^ 0xA5A5);
        let mut out = Vec::with_capacity(frames.len());
        for &f in &frames {
            let e = sc.extrinsic(f);
            let mut p = FramePrediction {
                width: sc.w,
                height: sc.h,
                camera: Camera::from_vggt(&extrinsic_to_row_major(&g.transform_extrinsic(&e)), &k)?,
                depth: Vec::with_capacity(hw),
                depth_conf: Vec::with_capacity(hw),
                world_points: self.with_points.then(Vec::new),
                world_points_conf: self.with_points.then(Vec::new),
            };
            let d = &sc.depth[f * hw..(f + 1) * hw];
            for &x in d {
                let n = if self.depth_noise > 0.0 {
                    1.0 + self.depth_noise * (2.0 * rng.random::<f64>() - 1.0)
                } else {
                    1.0
                };
                p.depth.push((x as f64 * g.scale * n) as f32);
                p.depth_conf.push(1.0 + (x as f64 * 3.1).sin().abs() as f32);
            }
            if let (Some(pts), Some(conf)) = (&mut p.world_points, &mut p.world_points_conf) {
                let truth = Camera {
                    extrinsic: std::array::from_fn(|r| std::array::from_fn(|c| e[(r, c)])),
                    intrinsics: Intrinsics {
                        fx: sc.intrinsic[(0, 0)],
                        fy: sc.intrinsic[(1, 1)],
                        cx: sc.intrinsic[(0, 2)],
                        cy: sc.intrinsic[(1, 2)],
                    },
                };
                for q in truth.unproject_depth_map(d, sc.w, sc.h) {
                    let q = g.transform_point(&Vector3::new(q.x, q.y, q.z));
                    pts.push([q.x as f32, q.y as f32, q.z as f32]);
                    conf.push(2.0);
                }
            }
            out.push(p);
        }
        Ok(out)
    }

    fn peak_gpu_bytes(&self) -> Option<u64> {
        Some(self.peak)
    }

    fn reset_peak_gpu_bytes(&mut self) {
        self.peak = 0;
    }
}

/// Stand-in predictions with VGGT's conventions, for driving the pipeline and the exports before
/// (or without) the model: every frame sees the plane `z = 3` of frame 0's camera frame, from a
/// camera turned by 0.1 rad per frame about the plane's point `(0, 0, 3)`; horizontal field of view
/// 60°, principal point `(W/2, H/2)`, confidence highest at the image centre. Frame 0's extrinsic is
/// the identity, as VGGT's.
pub fn synthetic_frame(
    index: usize,
    source: String,
    original_size: (u32, u32),
    model_size: (u32, u32),
    window: FrameWindow,
    colors: Vec<[u8; 3]>,
) -> (FramePrediction, Photo) {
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
    (
        FramePrediction {
            width: w as usize,
            height: h as usize,
            camera: Camera {
                extrinsic,
                intrinsics: k,
            },
            world_points_conf: Some(depth_conf.clone()),
            depth,
            depth_conf,
            world_points: Some(points),
        },
        Photo {
            source,
            original_size,
            window,
            colors,
        },
    )
}
