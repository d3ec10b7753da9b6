//! Merging chunks into chunk 0's world, frame by frame as each chunk finishes, so host memory
//! holds chunk 0 and the merged frames the [`FrameStore`]'s budget allows, never every chunk.

use anyhow::{Result, bail, ensure};

use super::frame_store::FrameStore;
use super::options::AlignMode;
use crate::geometry::align::{self, AnchorPair, DepthView, Sim3, Sim3FitOptions};
use crate::geometry::camera::Camera;
use crate::scene::{ChunkAlignment, Chunking, FramePrediction};

fn view(p: &FramePrediction) -> DepthView<'_> {
    DepthView {
        camera: p.camera,
        depth: &p.depth,
        conf: Some(&p.depth_conf),
        height: p.height,
        width: p.width,
    }
}

/// Builds a [`Reconstruction`] from chunk 0 and then one chunk at a time.
pub struct Merger {
    mode: AlignMode,
    fit: Sim3FitOptions,
    anchors: Vec<usize>,
    reference_frames: Vec<usize>,
    reference: Vec<FramePrediction>,
    /// Sim(3) mode keeps the point-head maps (brought into chunk 0's world); the authors'
    /// scripts never use them.
    keep_points: bool,
    frames: FrameStore,
    /// `(height, width)` of the maps, which every chunk must share.
    map_size: Option<(usize, usize)>,
    chunking: Chunking,
}

impl Merger {
    /// Starts from the reference chunk: its frames (anchors included) are copied unchanged. The
    /// merged frames go into `frames`, a store for every frame of the run.
    pub fn new(
        frames: FrameStore,
        anchors: &[usize],
        mode: AlignMode,
        fit: Sim3FitOptions,
        frames0: &[usize],
        p0: Vec<FramePrediction>,
    ) -> Result<Merger> {
        ensure!(
            p0.len() == frames0.len(),
            "the model returned {} frames for a chunk of {}",
            p0.len(),
            frames0.len()
        );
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
        let n = frames.len();
        let mut m = Merger {
            mode,
            fit,
            anchors: anchors.to_vec(),
            reference_frames: frames0.to_vec(),
            reference: Vec::new(),
            keep_points: mode == AlignMode::Sim3,
            frames,
            map_size: p0.first().map(|p| (p.height, p.width)),
            chunking: Chunking {
                source_chunk: vec![usize::MAX; n],
                chunks: vec![frames0.to_vec()],
                anchors: anchors.to_vec(),
                alignment: Vec::new(),
                extrinsics_f64: vec![[[0.0; 4]; 3]; n],
                similarity: None,
            },
        };
        for (&f, p) in frames0.iter().zip(&p0) {
            m.write(0, f, p, &|e| e, 1.0, &|p| p)?;
        }
        m.reference = p0;
        Ok(m)
    }

    fn write(
        &mut self,
        chunk: usize,
        f: usize,
        p: &FramePrediction,
        pose: &dyn Fn(align::Extrinsic) -> align::Extrinsic,
        depth_scale: f32,
        point: &dyn Fn([f64; 3]) -> [f64; 3],
    ) -> Result<()> {
        let n = self.frames.len();
        ensure!(f < n, "frame {f} is out of range for {n} frames");
        let (h, w) = *self.map_size.get_or_insert((p.height, p.width));
        ensure!(
            (p.height, p.width) == (h, w),
            "chunk {chunk} predicts {}×{} maps, chunk 0 {h}×{w}",
            p.height,
            p.width,
        );
        if self.frames.contains(f) {
            bail!(
                "frame {f} is in chunk {} and chunk {chunk}: a frame other than the anchors must be in exactly one chunk",
                self.chunking.source_chunk[f]
            );
        }
        self.chunking.source_chunk[f] = chunk;
        let (e, k) = align::to_nalgebra(&p.camera);
        let e = pose(e);
        let aligned = align::camera_from_nalgebra(&e, &k)?;
        self.chunking.extrinsics_f64[f] = aligned.extrinsic;
        let keep_points = self.keep_points;
        self.frames.put(
            f,
            FramePrediction {
                width: p.width,
                height: p.height,
                // The alignment composes in f64; the frame keeps VGGT's f32 precision.
                camera: Camera {
                    intrinsics: p.camera.intrinsics,
                    ..aligned.rounded_to_f32()
                },
                depth: p.depth.iter().map(|d| d * depth_scale).collect(),
                depth_conf: p.depth_conf.clone(),
                world_points: p.world_points.as_ref().filter(|_| keep_points).map(|w| {
                    w.iter()
                        .map(|s| {
                            let q = point([s[0] as f64, s[1] as f64, s[2] as f64]);
                            [q[0] as f32, q[1] as f32, q[2] as f32]
                        })
                        .collect()
                }),
                world_points_conf: p
                    .world_points_conf
                    .as_ref()
                    .filter(|_| keep_points && p.world_points.is_some())
                    .cloned(),
            },
        )?;
        Ok(())
    }

    /// Aligns chunk `chunk` (frames in chunk order, anchors included) to chunk 0 and writes its
    /// non-anchor frames. The anchors' predictions here only serve the fit.
    pub fn add_chunk(
        &mut self,
        chunk: usize,
        frames: &[usize],
        p: &[FramePrediction],
    ) -> Result<ChunkAlignment> {
        ensure!(
            p.len() == frames.len(),
            "the model returned {} frames for a chunk of {}",
            p.len(),
            frames.len()
        );
        let pos = |list: &[usize], a: usize| list.iter().position(|&f| f == a);
        let mut pairs = Vec::new();
        for &a in &self.anchors {
            let (Some(jk), Some(j0)) = (pos(frames, a), pos(&self.reference_frames, a)) else {
                bail!("anchor {a} is missing from chunk {chunk}");
            };
            pairs.push(AnchorPair {
                src: view(&p[jk]),
                dst: view(&self.reference[j0]),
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
                for (pj, &f) in p.iter().zip(frames) {
                    if self.anchors.contains(&f) {
                        continue;
                    }
                    self.write(
                        chunk,
                        f,
                        pj,
                        &|e| t.transform_extrinsic(&e),
                        t.scale as f32,
                        &|q| t.transform_point(&q.into()).into(),
                    )?;
                }
            }
            AlignMode::Authors => {
                let pair = &pairs[0];
                let (a_ref, _) = align::to_nalgebra(&pair.dst.camera);
                let (a_k, _) = align::to_nalgebra(&pair.src.camera);
                let tk = align::authors_pose_transform(&a_ref, &a_k)?;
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
                for (pj, &f) in p.iter().zip(frames) {
                    if self.anchors.contains(&f) {
                        continue;
                    }
                    self.write(
                        chunk,
                        f,
                        pj,
                        &|e| align::authors_apply_pose(&tk, &e),
                        sigma,
                        &|q| q,
                    )?;
                }
            }
        }
        self.chunking.chunks.push(frames.to_vec());
        self.chunking.alignment.push(alignment.clone());
        Ok(alignment)
    }

    /// The merged frames in input order, once every frame has been written; photos are the
    /// caller's to attach.
    pub fn finish(self) -> Result<(FrameStore, Chunking)> {
        if let Some(f) = self.frames.first_missing() {
            bail!("frame {f} is in no chunk");
        }
        Ok((self.frames, self.chunking))
    }
}
