//! Merging chunks into chunk 0's world, frame by frame as each chunk finishes, so host memory
//! holds the result and chunk 0, never every chunk.

use anyhow::{Result, bail, ensure};
use serde::Serialize;

use super::model::ChunkPredictions;
use crate::geometry::align::{
    self, AnchorPair, DepthView, Sim3, Sim3FitOptions, extrinsic_from_row_major,
    extrinsic_to_row_major, intrinsic_from_row_major,
};

/// How chunks are brought into chunk 0's world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AlignMode {
    /// Robust confidence-weighted Sim(3) on the anchors' unprojected depth, applied to cameras,
    /// depths and points alike.
    Sim3,
    /// The released code: T_k = A_r·A_k⁻¹ left-multiplied on camera-from-world matrices, depth
    /// × the lower-median anchor-depth ratio, translations not rescaled (§11).
    Authors,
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

/// The merged result in chunk 0's world, indexed by input frame 0..N−1.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    pub frames: usize,
    pub h: usize,
    pub w: usize,
    /// `[N, 3, 4]` camera-from-world.
    pub extrinsic: Vec<f32>,
    /// The same cameras before the rounding to f32: the alignment composes in f64, as the
    /// authors' code does.
    pub extrinsic_f64: Vec<f64>,
    /// `[N, 3, 3]`.
    pub intrinsic: Vec<f32>,
    /// `[N, H, W]`.
    pub depth: Vec<f32>,
    /// `[N, H, W]`.
    pub depth_conf: Vec<f32>,
    /// `[N, H, W, 3]` point-head maps brought into chunk 0's world (Sim(3) mode, when the model
    /// ran the point head; the authors' scripts never use them).
    pub world_points: Option<Vec<f32>>,
    pub world_points_conf: Option<Vec<f32>>,
    /// The chunk each frame's outputs come from (0 for the anchors).
    pub source_chunk: Vec<usize>,
    /// The chunks as run, anchors first.
    pub chunks: Vec<Vec<usize>>,
    pub anchors: Vec<usize>,
    pub alignment: Vec<ChunkAlignment>,
    /// `[N, N]` descriptor cosine similarity, when the run partitioned.
    pub similarity: Option<Vec<f32>>,
}

impl Reconstruction {
    /// Frame `i`'s depth unprojected with its merged camera (the official unprojection:
    /// integer pixel grid, principal point from K), `[H, W, 3]`. Computed on demand: for
    /// thousands of frames the full map would double the result's size.
    pub fn points_from_depth(&self, i: usize) -> Vec<f32> {
        let hw = self.h * self.w;
        let e = extrinsic_from_row_major(&self.extrinsic[i * 12..(i + 1) * 12]);
        let k = intrinsic_from_row_major(&self.intrinsic[i * 9..(i + 1) * 9]);
        let d = &self.depth[i * hw..(i + 1) * hw];
        let mut out = Vec::with_capacity(hw * 3);
        for p in align::unproject_depth_map(&e, &k, d, self.h, self.w) {
            out.extend([p.x as f32, p.y as f32, p.z as f32]);
        }
        out
    }
}

fn view<'a>(p: &'a ChunkPredictions, j: usize) -> DepthView<'a> {
    let hw = p.h * p.w;
    DepthView {
        extrinsic: extrinsic_from_row_major(&p.extrinsic[j * 12..(j + 1) * 12]),
        intrinsic: intrinsic_from_row_major(&p.intrinsic[j * 9..(j + 1) * 9]),
        depth: &p.depth[j * hw..(j + 1) * hw],
        conf: Some(&p.depth_conf[j * hw..(j + 1) * hw]),
        height: p.h,
        width: p.w,
    }
}

/// Builds a [`Reconstruction`] from chunk 0 and then one chunk at a time.
pub struct Merger {
    mode: AlignMode,
    fit: Sim3FitOptions,
    anchors: Vec<usize>,
    reference_frames: Vec<usize>,
    reference: ChunkPredictions,
    out: Reconstruction,
    filled: Vec<bool>,
}

impl Merger {
    /// Starts from the reference chunk: its frames (anchors included) are copied unchanged.
    pub fn new(
        n: usize,
        anchors: &[usize],
        mode: AlignMode,
        fit: Sim3FitOptions,
        frames0: &[usize],
        p0: ChunkPredictions,
    ) -> Result<Merger> {
        p0.validate(frames0.len())?;
        ensure!(
            mode == AlignMode::Sim3 || anchors.len() == 1,
            "the authors' alignment is single-anchor, as released; use --align sim3 with {} anchors",
            anchors.len()
        );
        for a in anchors {
            ensure!(
                frames0.contains(a),
                "anchor {a} is missing from the reference chunk"
            );
        }
        let (h, w) = (p0.h, p0.w);
        let hw = h * w;
        let points = p0.world_points.is_some() && mode == AlignMode::Sim3;
        let points_conf = points && p0.world_points_conf.is_some();
        let mut m = Merger {
            mode,
            fit,
            anchors: anchors.to_vec(),
            reference_frames: frames0.to_vec(),
            out: Reconstruction {
                frames: n,
                h,
                w,
                extrinsic: vec![0.0; n * 12],
                extrinsic_f64: vec![0.0; n * 12],
                intrinsic: vec![0.0; n * 9],
                depth: vec![0.0; n * hw],
                depth_conf: vec![0.0; n * hw],
                world_points: points.then(|| vec![0.0; n * hw * 3]),
                world_points_conf: points_conf.then(|| vec![0.0; n * hw]),
                source_chunk: vec![usize::MAX; n],
                chunks: vec![frames0.to_vec()],
                anchors: anchors.to_vec(),
                alignment: Vec::new(),
                similarity: None,
            },
            filled: vec![false; n],
            reference: ChunkPredictions::default(),
        };
        for (j, &f) in frames0.iter().enumerate() {
            m.write(0, f, &p0, j, &|e| e, 1.0, &|p| p)?;
        }
        m.reference = p0;
        Ok(m)
    }

    #[allow(clippy::too_many_arguments)]
    fn write(
        &mut self,
        chunk: usize,
        f: usize,
        p: &ChunkPredictions,
        j: usize,
        pose: &dyn Fn(align::Extrinsic) -> align::Extrinsic,
        depth_scale: f32,
        point: &dyn Fn([f64; 3]) -> [f64; 3],
    ) -> Result<()> {
        let o = &mut self.out;
        ensure!(
            f < o.frames,
            "frame {f} is out of range for {} frames",
            o.frames
        );
        ensure!(
            (p.h, p.w) == (o.h, o.w),
            "chunk {chunk} predicts {}×{} maps, chunk 0 {}×{}",
            p.h,
            p.w,
            o.h,
            o.w
        );
        if self.filled[f] {
            bail!(
                "frame {f} is in chunk {} and chunk {chunk}: a frame other than the anchors must be in exactly one chunk",
                o.source_chunk[f]
            );
        }
        self.filled[f] = true;
        o.source_chunk[f] = chunk;
        let hw = o.h * o.w;
        let e = pose(extrinsic_from_row_major(&p.extrinsic[j * 12..(j + 1) * 12]));
        o.extrinsic[f * 12..(f + 1) * 12].copy_from_slice(&extrinsic_to_row_major(&e));
        for (row, out) in o.extrinsic_f64[f * 12..(f + 1) * 12]
            .chunks_exact_mut(4)
            .enumerate()
        {
            for (col, v) in out.iter_mut().enumerate() {
                *v = e[(row, col)];
            }
        }
        o.intrinsic[f * 9..(f + 1) * 9].copy_from_slice(&p.intrinsic[j * 9..(j + 1) * 9]);
        for (d, s) in o.depth[f * hw..(f + 1) * hw]
            .iter_mut()
            .zip(&p.depth[j * hw..(j + 1) * hw])
        {
            *d = s * depth_scale;
        }
        o.depth_conf[f * hw..(f + 1) * hw].copy_from_slice(&p.depth_conf[j * hw..(j + 1) * hw]);
        if let (Some(dst), Some(src)) = (&mut o.world_points, &p.world_points) {
            for (d, s) in dst[f * hw * 3..(f + 1) * hw * 3]
                .chunks_exact_mut(3)
                .zip(src[j * hw * 3..(j + 1) * hw * 3].chunks_exact(3))
            {
                let q = point([s[0] as f64, s[1] as f64, s[2] as f64]);
                d.copy_from_slice(&[q[0] as f32, q[1] as f32, q[2] as f32]);
            }
        }
        if let (Some(dst), Some(src)) = (&mut o.world_points_conf, &p.world_points_conf) {
            dst[f * hw..(f + 1) * hw].copy_from_slice(&src[j * hw..(j + 1) * hw]);
        }
        Ok(())
    }

    /// Aligns chunk `chunk` (frames in chunk order, anchors included) to chunk 0 and writes its
    /// non-anchor frames. The anchors' predictions here only serve the fit.
    pub fn add_chunk(
        &mut self,
        chunk: usize,
        frames: &[usize],
        p: &ChunkPredictions,
    ) -> Result<ChunkAlignment> {
        p.validate(frames.len())?;
        let pos = |list: &[usize], a: usize| list.iter().position(|&f| f == a);
        let mut pairs = Vec::new();
        for &a in &self.anchors {
            let (Some(jk), Some(j0)) = (pos(frames, a), pos(&self.reference_frames, a)) else {
                bail!("anchor {a} is missing from chunk {chunk}");
            };
            pairs.push(AnchorPair {
                src: view(p, jk),
                dst: view(&self.reference, j0),
            });
        }
        let alignment;
        match self.mode {
            AlignMode::Sim3 => {
                let fit = align::fit_sim3_anchors(&pairs, &self.fit)
                    .map_err(|e| anyhow::anyhow!("aligning chunk {chunk} to chunk 0: {e}"))?;
                let t: Sim3 = fit.transform;
                alignment = ChunkAlignment {
                    chunk,
                    scale: t.scale,
                    rotation_deg: t.rotation_angle_deg(),
                    translation: t.translation.into(),
                    correspondences: fit.correspondences,
                    inliers: fit.inliers,
                    residual_sigma: fit.residual_sigma,
                };
                for (j, &f) in frames.iter().enumerate() {
                    if self.anchors.contains(&f) {
                        continue;
                    }
                    self.write(
                        chunk,
                        f,
                        p,
                        j,
                        &|e| t.transform_extrinsic(&e),
                        t.scale as f32,
                        &|q| t.transform_point(&q.into()).into(),
                    )?;
                }
            }
            AlignMode::Authors => {
                let pair = &pairs[0];
                let tk = align::authors_pose_transform(&pair.dst.extrinsic, &pair.src.extrinsic)?;
                let sigma = align::authors_depth_scale(pair.dst.depth, pair.src.depth)?;
                let r = tk.fixed_view::<3, 3>(0, 0).into_owned();
                alignment = ChunkAlignment {
                    chunk,
                    scale: sigma as f64,
                    rotation_deg: align::rotation_angle_deg(&r),
                    translation: [tk[(0, 3)], tk[(1, 3)], tk[(2, 3)]],
                    correspondences: 0,
                    inliers: 0,
                    residual_sigma: 0.0,
                };
                for (j, &f) in frames.iter().enumerate() {
                    if self.anchors.contains(&f) {
                        continue;
                    }
                    self.write(
                        chunk,
                        f,
                        p,
                        j,
                        &|e| align::authors_apply_pose(&tk, &e),
                        sigma,
                        &|q| q,
                    )?;
                }
            }
        }
        self.out.chunks.push(frames.to_vec());
        self.out.alignment.push(alignment.clone());
        Ok(alignment)
    }

    /// The result, once every frame has been written.
    pub fn finish(self) -> Result<Reconstruction> {
        if let Some(f) = self.filled.iter().position(|&x| !x) {
            bail!("frame {f} is in no chunk");
        }
        Ok(self.out)
    }
}
