//! `VGGT` (`vggt/models/vggt.py`): the encoder, the aggregator and the camera, depth and point
//! heads, with the stages callable separately (cached DINO tokens, frame order given).

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Result, bail};

use super::Taps;
use super::aggregator::Aggregator;
use super::camera::CameraHead;
use super::config::Config;
use super::dino::Dino;
use super::dpt::DptHead;
use super::layers::{cat_frames, frame_chunks};
use super::weights::Weights;
use crate::ops::Backend;

#[derive(Debug, Clone)]
pub struct VggtOptions {
    /// Frames per DINO batch and per DPT batch (results do not depend on them).
    pub dino_chunk: usize,
    pub dpt_chunk: usize,
    /// Keep every aggregator layer, not only those the heads read.
    pub keep_all_layers: bool,
    /// Aggregator layers to keep besides the heads' (e.g. a track head's).
    pub also_keep: Vec<usize>,
    /// Refuse inputs whose largest intermediate tensor exceeds this (the device's buffer limit).
    pub max_tensor_bytes: Option<u64>,
}

impl Default for VggtOptions {
    fn default() -> Self {
        VggtOptions {
            dino_chunk: 8,
            dpt_chunk: 8,
            keep_all_layers: false,
            also_keep: Vec::new(),
            max_tensor_bytes: None,
        }
    }
}

pub struct Vggt<B: Backend> {
    pub cfg: Config,
    pub opts: VggtOptions,
    pub dino: Dino<B>,
    pub aggregator: Aggregator<B>,
    pub camera: CameraHead<B>,
    pub depth: DptHead<B>,
    pub point: DptHead<B>,
}

/// Backend tensors of one forward pass (batch B = 1 as in the official outputs).
pub struct Predictions<T> {
    pub frames: usize,
    pub h: usize,
    pub w: usize,
    /// `[S, Np, C]` normalised DINO patch tokens.
    pub patch_tokens: T,
    /// `(layer, [S, P, 2C])` for the kept layers.
    pub aggregated: Vec<(usize, T)>,
    /// Each `[1, S, 9]`, activated; the last is `pose_enc`.
    pub pose_enc_list: Vec<T>,
    /// `[S, H·W, 1]`, `[S, H·W]`, `[S, H·W, 3]`, `[S, H·W]`.
    pub depth: T,
    pub depth_conf: T,
    pub world_points: T,
    pub world_points_conf: T,
}

/// Host copies of a forward pass's tensors, as the model returns them (the cameras still
/// encoded; decoding them is geometry, done by the caller).
#[derive(Debug, Clone)]
pub struct HostOutputs {
    pub frames: usize,
    pub h: usize,
    pub w: usize,
    pub embed_dim: usize,
    pub patch_tokens: Vec<f32>,
    pub aggregated: Vec<(usize, Vec<usize>, Vec<f32>)>,
    /// `[iters, S, 9]`.
    pub pose_enc_list: Vec<f32>,
    pub iterations: usize,
    pub depth: Vec<f32>,
    pub depth_conf: Vec<f32>,
    pub world_points: Vec<f32>,
    pub world_points_conf: Vec<f32>,
}

impl HostOutputs {
    pub fn pose_enc(&self) -> &[f32] {
        let n = self.frames * 9;
        &self.pose_enc_list[self.pose_enc_list.len() - n..]
    }

    /// Tensors under the fixture's names and shapes (`expected.safetensors`), descriptors and
    /// the decoded cameras aside.
    pub fn named(&self) -> Vec<(String, Vec<usize>, Vec<f32>)> {
        let (s, h, w) = (self.frames, self.h, self.w);
        let np = self.patch_tokens.len() / (s * self.embed_dim);
        let mut v = vec![(
            "dino.patch_tokens".to_string(),
            vec![s, np, self.embed_dim],
            self.patch_tokens.clone(),
        )];
        for (i, shape, d) in &self.aggregated {
            let mut sh = vec![1];
            sh.extend_from_slice(shape);
            v.push((format!("aggregated_tokens.{i}"), sh, d.clone()));
        }
        v.push((
            "camera.pose_enc".into(),
            vec![1, s, 9],
            self.pose_enc().to_vec(),
        ));
        v.push((
            "camera.pose_enc_list".into(),
            vec![self.iterations, 1, s, 9],
            self.pose_enc_list.clone(),
        ));
        v.push(("depth".into(), vec![1, s, h, w, 1], self.depth.clone()));
        v.push((
            "depth_conf".into(),
            vec![1, s, h, w],
            self.depth_conf.clone(),
        ));
        v.push((
            "world_points".into(),
            vec![1, s, h, w, 3],
            self.world_points.clone(),
        ));
        v.push((
            "world_points_conf".into(),
            vec![1, s, h, w],
            self.world_points_conf.clone(),
        ));
        v
    }
}

impl<T> Predictions<T> {
    pub fn read_back<B: Backend<T = T>>(&self, b: &B) -> Result<HostOutputs> {
        let (s, h, w) = (self.frames, self.h, self.w);
        let mut pose = Vec::new();
        for p in &self.pose_enc_list {
            pose.extend(b.download(p)?);
        }
        Ok(HostOutputs {
            frames: s,
            h,
            w,
            embed_dim: *b.shape(&self.patch_tokens).last().unwrap(),
            patch_tokens: b.download(&self.patch_tokens)?,
            aggregated: self
                .aggregated
                .iter()
                .map(|(i, t)| Ok((*i, b.shape(t), b.download(t)?)))
                .collect::<Result<_>>()?,
            pose_enc_list: pose,
            iterations: self.pose_enc_list.len(),
            depth: b.download(&self.depth)?,
            depth_conf: b.download(&self.depth_conf)?,
            world_points: b.download(&self.world_points)?,
            world_points_conf: b.download(&self.world_points_conf)?,
        })
    }
}

impl<B: Backend> Vggt<B> {
    /// Builds every module from verified weights (uploads through `b.upload_weight`).
    pub fn new(b: &B, cfg: &Config, w: &Weights) -> Result<Self> {
        cfg.validate()?;
        Ok(Vggt {
            cfg: cfg.clone(),
            opts: VggtOptions::default(),
            dino: Dino::new(b, w, &cfg.dino)?,
            aggregator: Aggregator::new(b, w, &cfg.aggregator)?,
            camera: CameraHead::new(b, w, &cfg.camera)?,
            depth: DptHead::new(b, w, "depth_head", &cfg.depth)?,
            point: DptHead::new(b, w, "point_head", &cfg.point)?,
        })
    }

    /// Opens the checkpoint, verifies every key and shape, then uploads.
    pub fn load(b: &B, cfg: &Config, weights: &Path) -> Result<Self> {
        let w = Weights::open(weights, cfg)?;
        Self::new(b, cfg, &w)
    }

    /// Full-size model with seeded random weights (no checkpoint).
    pub fn random(b: &B, cfg: &Config, seed: u64) -> Result<Self> {
        Self::new(b, cfg, &Weights::random(cfg, seed))
    }

    fn layers_to_keep(&self) -> Vec<usize> {
        if self.opts.keep_all_layers {
            (0..self.cfg.aggregator.depth).collect()
        } else {
            let mut v = self.cfg.layers_needed();
            v.extend(
                self.opts
                    .also_keep
                    .iter()
                    .filter(|&&l| l < self.cfg.aggregator.depth),
            );
            v.sort_unstable();
            v.dedup();
            v
        }
    }

    /// Validates an image batch shape `[S, 3, H, W]`; returns (S, H, W).
    pub fn check_images(&self, shape: &[usize]) -> Result<(usize, usize, usize)> {
        let p = self.cfg.patch_size();
        if shape.len() != 4 || shape[1] != 3 {
            bail!("images must be [S, 3, H, W] (RGB in [0, 1]); got {shape:?}");
        }
        let (s, h, w) = (shape[0], shape[2], shape[3]);
        if s == 0 {
            bail!("no frames: images has shape {shape:?}; VGGT needs at least one frame");
        }
        if h == 0 || w == 0 || !h.is_multiple_of(p) || !w.is_multiple_of(p) {
            bail!(
                "image size {h}×{w} (H×W) is not a positive multiple of the patch size {p} in both dimensions (e.g. {}×{})",
                (h / p).max(1) * p,
                (w / p).max(1) * p
            );
        }
        self.check_sizes(s, h, w)?;
        Ok((s, h, w))
    }

    /// The largest intermediates of a forward pass, in bytes, against the device limit.
    pub fn check_sizes(&self, s: usize, h: usize, w: usize) -> Result<()> {
        let Some(limit) = self.opts.max_tensor_bytes else {
            return Ok(());
        };
        let p = self.cfg.patch_size();
        let np = (h / p) * (w / p);
        let a = &self.cfg.aggregator;
        let pa = np + a.patch_start_idx();
        let pd = np + 1 + self.cfg.dino.num_register_tokens;
        let dn = s.min(self.opts.dino_chunk.max(1));
        let hn = s.min(self.opts.dpt_chunk.max(1));
        let c = a.embed_dim;
        let dpt = &self.cfg.depth;
        let mlp = |m: f64| (c as f64 * m) as usize;
        let big = [
            ("the images", s * 3 * h * w),
            (
                "a DINO MLP activation",
                dn * pd * mlp(self.cfg.dino.mlp_ratio),
            ),
            ("the global-attention qkv", s * pa * 3 * c),
            ("an aggregator MLP activation", s * pa * mlp(a.mlp_ratio)),
            ("an aggregator layer output", s * pa * 2 * c),
            ("a DPT level-0 map", hn * dpt.out_channels[0] * 16 * np),
            ("a DPT fusion map", hn * dpt.features * 64 * np),
            (
                "the DPT full-resolution map",
                hn * (dpt.features / 2).max(dpt.head_features_2) * h * w,
            ),
        ];
        for (what, n) in big {
            let bytes = n as u64 * 4;
            if bytes > limit {
                bail!(
                    "{s} frame(s) of {h}×{w} need {what} of {bytes} bytes, more than the device allows per buffer ({limit} bytes); use fewer frames or smaller images"
                );
            }
        }
        Ok(())
    }

    /// DINO only: `[S, 3, H, W]` → normalised patch tokens `[S, Np, C]`, in frame batches.
    pub fn encode_frames(&self, b: &B, images: &B::T) -> Result<B::T> {
        self.encode_frames_taps(b, images, &mut Taps::off())
    }

    fn encode_frames_taps(&self, b: &B, images: &B::T, taps: &mut Taps<B::T>) -> Result<B::T> {
        self.check_images(&b.shape(images))?;
        let parts = frame_chunks(b, images, self.opts.dino_chunk)?;
        let single = parts.len() == 1;
        let outs = parts
            .iter()
            .map(|p| {
                if single {
                    self.dino.forward(b, p, taps)
                } else {
                    self.dino.forward(b, p, &mut Taps::off())
                }
            })
            .collect::<Result<Vec<_>>>()?;
        cat_frames(b, &outs)
    }

    /// Aggregator + heads from cached DINO tokens `[S, Np, C]` of `h × w` frames; frame 0 (the
    /// first given) is the reference.
    pub fn forward_from_tokens(
        &self,
        b: &B,
        tokens: &B::T,
        h: usize,
        w: usize,
    ) -> Result<Predictions<B::T>> {
        self.forward_from_tokens_taps(b, tokens, h, w, &mut Taps::off())
    }

    pub fn forward_from_tokens_taps(
        &self,
        b: &B,
        tokens: &B::T,
        h: usize,
        w: usize,
        taps: &mut Taps<B::T>,
    ) -> Result<Predictions<B::T>> {
        let sh = b.shape(tokens);
        let p = self.cfg.patch_size();
        if sh.is_empty() {
            bail!("patch tokens have no shape");
        }
        self.check_images(&[sh[0], 3, h, w])?;
        let (ph, pw) = (h / p, w / p);
        let s = sh[0];
        let keep = self.layers_to_keep();
        let aggregated = self.aggregator.forward(b, tokens, ph, pw, &keep, taps)?;
        let layer = |i: usize| -> &B::T {
            &aggregated
                .iter()
                .find(|(j, _)| *j == i)
                .expect("kept layer")
                .1
        };
        let last = layer(self.cfg.aggregator.depth - 1);
        let pose_enc_list = self.camera.forward(b, last, taps)?;
        let ps = self.cfg.aggregator.patch_start_idx();
        let mut chunked: BTreeMap<usize, Vec<B::T>> = BTreeMap::new();
        for &i in self
            .cfg
            .depth
            .intermediate_layer_idx
            .iter()
            .chain(&self.cfg.point.intermediate_layer_idx)
        {
            if let std::collections::btree_map::Entry::Vacant(e) = chunked.entry(i) {
                e.insert(frame_chunks(b, layer(i), self.opts.dpt_chunk)?);
            }
        }
        let nchunks = chunked.values().next().map_or(0, Vec::len);
        let run = |head: &DptHead<B>, taps: &mut Taps<B::T>| -> Result<(B::T, B::T)> {
            let mut vs = Vec::new();
            let mut cs = Vec::new();
            let l = head.cfg.intermediate_layer_idx;
            #[allow(clippy::needless_range_loop)] // k indexes four chunk lists at once
            for k in 0..nchunks {
                let ls = [
                    &chunked[&l[0]][k],
                    &chunked[&l[1]][k],
                    &chunked[&l[2]][k],
                    &chunked[&l[3]][k],
                ];
                let (v, c) = if nchunks == 1 {
                    head.forward(b, &ls, ps, h, w, taps)?
                } else {
                    head.forward(b, &ls, ps, h, w, &mut Taps::off())?
                };
                vs.push(v);
                cs.push(c);
            }
            Ok((cat_frames(b, &vs)?, cat_frames(b, &cs)?))
        };
        let (depth, depth_conf) = run(&self.depth, taps)?;
        let (world_points, world_points_conf) = run(&self.point, taps)?;
        Ok(Predictions {
            frames: s,
            h,
            w,
            patch_tokens: tokens.clone(),
            aggregated,
            pose_enc_list,
            depth,
            depth_conf,
            world_points,
            world_points_conf,
        })
    }

    /// The whole model on `[S, 3, H, W]` images in [0, 1].
    pub fn forward(&self, b: &B, images: &B::T) -> Result<Predictions<B::T>> {
        self.forward_taps(b, images, &mut Taps::off())
    }

    /// As [`Vggt::forward`], collecting the fixture's debug taps.
    pub fn forward_taps(
        &self,
        b: &B,
        images: &B::T,
        taps: &mut Taps<B::T>,
    ) -> Result<Predictions<B::T>> {
        let sh = b.shape(images);
        let (_, h, w) = self.check_images(&sh)?;
        let tokens = self.encode_frames_taps(b, images, taps)?;
        self.forward_from_tokens_taps(b, &tokens, h, w, taps)
    }
}
