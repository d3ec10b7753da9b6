//! The track head (`vggt/heads/track_head.py`): given query pixels in frame 0, each point's
//! position, visibility and confidence in every frame. A features-only DPT turns four
//! aggregator layers into feature maps at half resolution; `BaseTrackerPredictor` refines the
//! tracks over a correlation pyramid with its update transformer.

mod embed;
mod tracker;
mod update_former;

use std::path::Path;

use anyhow::{Result, bail};

pub use embed::{flow_embedding, pos_embed_at};
pub use tracker::{TrackOutputs, Tracker};

use super::Taps;
use super::config::{Activation, DptConfig, TrackConfig};
use super::dpt::DptHead;
use super::layers::{cat_frames, frame_chunks};
use super::vggt::Predictions;
use super::weights::Weights;
use crate::ops::Backend;

pub struct TrackHead<B: Backend> {
    pub cfg: TrackConfig,
    pub features: DptHead<B>,
    pub tracker: Tracker<B>,
    /// Frames per feature-extractor batch (results do not depend on it).
    pub dpt_chunk: usize,
}

impl<B: Backend> TrackHead<B> {
    pub fn new(b: &B, w: &Weights, cfg: &TrackConfig) -> Result<Self> {
        let dpt = DptConfig {
            dim_in: cfg.dim_in,
            patch_size: cfg.patch_size,
            // A features-only DPT has no output head; these two are never read.
            output_dim: 0,
            activation: Activation::Exp,
            features: cfg.features,
            out_channels: cfg.out_channels,
            intermediate_layer_idx: cfg.intermediate_layer_idx,
            head_features_2: 0,
        };
        Ok(TrackHead {
            cfg: cfg.clone(),
            features: DptHead::features_only(b, w, "track_head.feature_extractor", &dpt)?,
            tracker: Tracker::new(b, w, "track_head.tracker", cfg)?,
            dpt_chunk: 8,
        })
    }

    /// Opens a checkpoint holding `track_head.*` (a track-head file, or the whole
    /// `model.safetensors`), verifies the head's keys and shapes, then uploads.
    pub fn load(b: &B, cfg: &TrackConfig, path: &Path) -> Result<Self> {
        Self::new(b, &Weights::open_track(path, cfg)?, cfg)
    }

    pub fn random(b: &B, cfg: &TrackConfig, seed: u64) -> Result<Self> {
        Self::new(b, &Weights::random_track(cfg, seed), cfg)
    }

    /// Refuses query points the head cannot track: none, non-finite, or outside the `h × w`
    /// input image (`0 ≤ x ≤ w`, `0 ≤ y ≤ h`).
    pub fn check_queries(queries: &[[f32; 2]], h: usize, w: usize) -> Result<()> {
        if queries.is_empty() {
            bail!("no query points: give at least one (x, y) pixel of the first frame");
        }
        for (i, p) in queries.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                bail!(
                    "query point {i} ({}, {}) is not a finite number",
                    p[0],
                    p[1]
                );
            }
            if p[0] < 0.0 || p[1] < 0.0 || p[0] > w as f32 || p[1] > h as f32 {
                bail!(
                    "query point {i} ({}, {}) lies outside the {w}×{h} (W×H) model input image",
                    p[0],
                    p[1]
                );
            }
        }
        Ok(())
    }

    /// Tracks of `queries` (pixel `(x, y)` in frame 0) over the frames of a forward pass
    /// whose kept layers include this head's (`VggtOptions::also_keep`).
    pub fn forward(
        &self,
        b: &B,
        pred: &Predictions<B::T>,
        patch_start: usize,
        queries: &[[f32; 2]],
        taps: &mut Taps<B::T>,
    ) -> Result<TrackOutputs> {
        let (h, w, aggregated) = (pred.h, pred.w, &pred.aggregated);
        Self::check_queries(queries, h, w)?;
        let layer = |i: usize| -> Result<&B::T> {
            aggregated
                .iter()
                .find(|(j, _)| *j == i)
                .map(|(_, t)| t)
                .ok_or_else(|| anyhow::anyhow!("track head: aggregator layer {i} was not kept"))
        };
        let l = self.cfg.intermediate_layer_idx;
        let chunks = l
            .iter()
            .map(|&i| frame_chunks(b, layer(i)?, self.dpt_chunk))
            .collect::<Result<Vec<_>>>()?;
        let single = chunks[0].len() == 1;
        let mut maps = Vec::with_capacity(chunks[0].len());
        #[allow(clippy::needless_range_loop)] // k indexes four chunk lists at once
        for k in 0..chunks[0].len() {
            let ls = [&chunks[0][k], &chunks[1][k], &chunks[2][k], &chunks[3][k]];
            let mut off = Taps::off();
            let t = if single { &mut *taps } else { &mut off };
            maps.push(self.features.forward_features(
                b,
                &ls,
                patch_start,
                h,
                w,
                self.cfg.down_ratio,
                t,
            )?);
        }
        let fmaps = cat_frames(b, &maps)?;
        taps.put("track.feature_maps", &fmaps);
        self.tracker
            .forward(b, &fmaps, queries, self.cfg.iters, taps)
    }
}
