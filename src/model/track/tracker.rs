//! `BaseTrackerPredictor` (`vggt/heads/track_modules/base_track_predictor.py`): iterative
//! refinement of query tracks over a feature-map pyramid.
//!
//! Layout: tracks are kept track-major (`[N, S, ·]`), the order the update transformer reads;
//! feature maps channels-last (`[S, H, W, C]`) so a point sample reads contiguous channels.
//! Coordinates live on the host (a few floats per track and frame); the feature work runs on
//! the backend.

use anyhow::{Result, bail};

use super::super::Taps;
use super::super::config::TrackConfig;
use super::super::layers::{LayerNorm, Linear};
use super::super::weights::Weights;
use super::embed::{flow_embedding, pos_embed_at};
use super::update_former::UpdateFormer;
use crate::ops::{Backend, Binary, Epilogue, Padding};

/// Tracks of `points` query points over `frames` frames, in input-image pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackOutputs {
    pub frames: usize,
    pub points: usize,
    /// `[S, N, 2]`: the last iteration's positions `(x, y)`; frame 0 holds the queries.
    pub track: Vec<f32>,
    /// `[iters, S, N, 2]`: every iteration's positions.
    pub track_iters: Vec<f32>,
    pub iterations: usize,
    /// `[S, N]` after a sigmoid.
    pub vis: Vec<f32>,
    /// `[S, N]` after a sigmoid (absent when the head predicts no confidence).
    pub conf: Option<Vec<f32>>,
}

pub struct Tracker<B: Backend> {
    cfg: TrackConfig,
    fmap_norm: LayerNorm<B>,
    corr_fc1: Linear<B>,
    corr_fc2: Linear<B>,
    /// `query_ref_token` `[2, D]` (frame 0, other frames), on the host.
    query_ref_token: Vec<f32>,
    former: UpdateFormer<B>,
    /// `GroupNorm(1, latent)` on `[rows, latent]`: a LayerNorm over the channels.
    ffeat_norm: LayerNorm<B>,
    ffeat_updater: Linear<B>,
    vis_predictor: Linear<B>,
    conf_predictor: Option<Linear<B>>,
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// `[N, S]` → `[S, N]`.
fn track_major_to_frame_major(v: &[f32], n: usize, s: usize, k: usize) -> Vec<f32> {
    let mut out = vec![0f32; v.len()];
    for ni in 0..n {
        for si in 0..s {
            out[(si * n + ni) * k..(si * n + ni + 1) * k]
                .copy_from_slice(&v[(ni * s + si) * k..(ni * s + si + 1) * k]);
        }
    }
    out
}

impl<B: Backend> Tracker<B> {
    pub fn new(b: &B, w: &Weights, p: &str, cfg: &TrackConfig) -> Result<Self> {
        Ok(Tracker {
            cfg: cfg.clone(),
            fmap_norm: LayerNorm::new(b, w, &format!("{p}.fmap_norm"), 1e-5)?,
            corr_fc1: Linear::new(b, w, &format!("{p}.corr_mlp.fc1"))?,
            corr_fc2: Linear::new(b, w, &format!("{p}.corr_mlp.fc2"))?,
            query_ref_token: w.get(&format!("{p}.query_ref_token"))?.0,
            former: UpdateFormer::new(b, w, &format!("{p}.updateformer"), cfg)?,
            ffeat_norm: LayerNorm::new(b, w, &format!("{p}.ffeat_norm"), 1e-5)?,
            ffeat_updater: Linear::new(b, w, &format!("{p}.ffeat_updater.0"))?,
            vis_predictor: Linear::new(b, w, &format!("{p}.vis_predictor.0"))?,
            conf_predictor: if cfg.predict_conf {
                Some(Linear::new(b, w, &format!("{p}.conf_predictor.0"))?)
            } else {
                None
            },
        })
    }

    /// `fmaps` NCHW `[S, C, H', W']` (the feature extractor's output), `queries` pixel `(x, y)`
    /// in frame 0 of the input images, `iters` refinement steps.
    pub fn forward(
        &self,
        b: &B,
        fmaps: &B::T,
        queries: &[[f32; 2]],
        iters: usize,
        taps: &mut Taps<B::T>,
    ) -> Result<TrackOutputs> {
        let t = &self.cfg;
        let sh = b.shape(fmaps);
        if sh.len() != 4 || sh[1] != t.features {
            bail!(
                "tracker: feature maps must be [S, {}, H, W]; got {sh:?}",
                t.features
            );
        }
        let (s, c, hh, ww) = (sh[0], sh[1], sh[2], sh[3]);
        let n = queries.len();
        if n == 0 || iters == 0 {
            bail!("tracker: needs at least one query point and one iteration");
        }
        // LayerNorm over channels, channels-last.
        let x = b.reshape(fmaps, &[s, c, hh * ww])?;
        let x = b.transpose12(&x)?;
        let x = self.fmap_norm.forward(b, &x)?;
        let mut pyramid = vec![b.reshape(&x, &[s, hh, ww, c])?];
        for lvl in 1..t.corr_levels {
            let prev = pyramid.last().expect("level 0");
            let ps = b.shape(prev);
            if ps[1] < 2 || ps[2] < 2 {
                bail!(
                    "tracker: a {hh}×{ww} feature map is too small for {} correlation levels (level {lvl} would be empty); use larger images",
                    t.corr_levels
                );
            }
            pyramid.push(b.avg_pool2(prev)?);
        }
        let stride = t.stride as f32;
        let q: Vec<[f32; 2]> = queries
            .iter()
            .map(|p| [p[0] / stride, p[1] / stride])
            .collect();
        // Query features: frame 0's normalised map sampled at the queries (border padding).
        let frame0 = {
            let flat = b.reshape(&pyramid[0], &[1, s, hh * ww * c])?;
            let f = b.narrow1(&flat, 0, 1)?;
            b.reshape(&f, &[1, hh, ww, c])?
        };
        let qpts = b.upload(&q.concat(), &[1, n, 2])?;
        let qfeat = b.download(&b.sample_points(&frame0, &qpts, Padding::Border)?)?;
        let mut feats_host = Vec::with_capacity(n * s * c);
        for row in qfeat.chunks_exact(c) {
            for _ in 0..s {
                feats_host.extend_from_slice(row);
            }
        }
        let mut track_feats = b.upload(&feats_host, &[n, s, c])?;
        // What every iteration adds to the transformer input: the position embedding at the
        // query and the query (frame 0) or reference (other frames) token.
        let d = t.transformer_dim();
        let pos = pos_embed_at(d, hh, ww, &q);
        let mut add = vec![0f32; n * s * d];
        for ni in 0..n {
            for si in 0..s {
                let tok = &self.query_ref_token[if si == 0 { 0 } else { d }..][..d];
                let o = &mut add[(ni * s + si) * d..(ni * s + si + 1) * d];
                for ((a, &p), &k) in o.iter_mut().zip(&pos[ni * d..(ni + 1) * d]).zip(tok) {
                    *a = p + k;
                }
            }
        }
        let add = b.upload(&add, &[n, s, d])?;
        let mut coords: Vec<[f32; 2]> = (0..n).flat_map(|ni| vec![q[ni]; s]).collect();
        let mut track_iters = Vec::with_capacity(iters * s * n * 2);
        for it in 0..iters {
            let flat: Vec<f32> = coords.concat();
            let coords_t = b.upload(&flat, &[n, s, 2])?;
            let mut levels = Vec::with_capacity(t.corr_levels);
            for (lvl, map) in pyramid.iter().enumerate() {
                let scale = 1.0 / (1u32 << lvl) as f32;
                levels.push(b.corr_windows(map, &track_feats, &coords_t, t.corr_radius, scale)?);
            }
            let refs: Vec<&B::T> = levels.iter().collect();
            let corr = b.cat_last(&refs)?;
            let corr_mlp = self.corr_fc1.forward(b, &corr, Epilogue::Gelu)?;
            let corr_mlp = self.corr_fc2.forward(b, &corr_mlp, Epilogue::None)?;
            let flows: Vec<[f32; 2]> = (0..n * s)
                .map(|r| {
                    let (p, q0) = (coords[r], coords[r - r % s]);
                    [p[0] - q0[0], p[1] - q0[1]]
                })
                .collect();
            let flow_emb = b.upload(
                &flow_embedding(&flows, t.features / 2, t.max_scale),
                &[n, s, t.features + 4],
            )?;
            let input = b.cat_last(&[&flow_emb, &corr_mlp, &track_feats])?;
            if it == 0 {
                taps.put("track.iter0.corr", &corr);
                taps.put("track.iter0.corr_mlp", &corr_mlp);
            }
            let x = b.binary(&input, &add, Binary::Add)?;
            if it == 0 {
                taps.put("track.iter0.transformer_input", &x);
            }
            let delta = self.former.forward(b, &x)?;
            if it == 0 {
                taps.put("track.iter0.delta", &delta);
            }
            let dc = b.download(&b.narrow_last(&delta, 0, 2)?)?;
            let df = b.narrow_last(&delta, 2, c)?;
            let df = self.ffeat_norm.forward(b, &df)?;
            let upd = self.ffeat_updater.forward(b, &df, Epilogue::Gelu)?;
            track_feats = b.binary(&upd, &track_feats, Binary::Add)?;
            for (r, p) in coords.iter_mut().enumerate() {
                if r % s == 0 {
                    // Frame 0 stays the query.
                    *p = q[r / s];
                } else {
                    p[0] += dc[r * 2];
                    p[1] += dc[r * 2 + 1];
                }
            }
            let scaled: Vec<f32> = coords
                .iter()
                .flat_map(|p| [p[0] * stride, p[1] * stride])
                .collect();
            track_iters.extend(track_major_to_frame_major(&scaled, n, s, 2));
        }
        let head = |l: &Linear<B>| -> Result<Vec<f32>> {
            let logits = b.download(&l.forward(b, &track_feats, Epilogue::None)?)?;
            let v: Vec<f32> = logits.into_iter().map(sigmoid).collect();
            Ok(track_major_to_frame_major(&v, n, s, 1))
        };
        let vis = head(&self.vis_predictor)?;
        let conf = self.conf_predictor.as_ref().map(head).transpose()?;
        let last = track_iters[(iters - 1) * s * n * 2..].to_vec();
        Ok(TrackOutputs {
            frames: s,
            points: n,
            track: last,
            track_iters,
            iterations: iters,
            vis,
            conf,
        })
    }
}
