//! The camera head (`vggt/heads/camera_head.py`): iterative adaLN-modulated refinement of the
//! camera token of the last aggregator layer.

use anyhow::Result;

use super::Taps;
use super::config::CameraConfig;
use super::layers::{Block, LayerNorm, Linear};
use super::weights::Weights;
use crate::ops::{Backend, Binary, Epilogue, Unary};

pub struct CameraHead<B: Backend> {
    pub cfg: CameraConfig,
    pub trunk: Vec<Block<B>>,
    pub token_norm: LayerNorm<B>,
    pub trunk_norm: LayerNorm<B>,
    pub empty_pose_tokens: Vec<f32>,
    pub embed_pose: Linear<B>,
    pub pose_ln_modulation: Linear<B>,
    pub fc1: Linear<B>,
    pub fc2: Linear<B>,
}

impl<B: Backend> CameraHead<B> {
    pub fn new(b: &B, w: &Weights, cfg: &CameraConfig) -> Result<Self> {
        let p = "camera_head";
        Ok(CameraHead {
            cfg: cfg.clone(),
            trunk: (0..cfg.trunk_depth)
                .map(|i| Block::new(b, w, &format!("{p}.trunk.{i}"), cfg.num_heads, 1e-5, false))
                .collect::<Result<_>>()?,
            token_norm: LayerNorm::new(b, w, &format!("{p}.token_norm"), 1e-5)?,
            trunk_norm: LayerNorm::new(b, w, &format!("{p}.trunk_norm"), 1e-5)?,
            empty_pose_tokens: w.get(&format!("{p}.empty_pose_tokens"))?.0,
            embed_pose: Linear::new(b, w, &format!("{p}.embed_pose"))?,
            pose_ln_modulation: Linear::new(b, w, &format!("{p}.poseLN_modulation.1"))?,
            fc1: Linear::new(b, w, &format!("{p}.pose_branch.fc1"))?,
            fc2: Linear::new(b, w, &format!("{p}.pose_branch.fc2"))?,
        })
    }

    /// Last aggregator layer `[S, P, 2C]` → the activated pose encoding of every iteration,
    /// each `[1, S, 9]`.
    pub fn forward(&self, b: &B, last: &B::T, taps: &mut Taps<B::T>) -> Result<Vec<B::T>> {
        let sh = b.shape(last);
        let (s, d) = (sh[0], sh[2]);
        let tok = b.narrow1(last, 0, 1)?;
        let tok = b.reshape(&tok, &[1, s, d])?;
        let t = self.token_norm.forward(b, &tok)?;
        taps.put("camera.pose_tokens_normed", &t);
        // adaln_norm has no parameters; its input never changes across iterations.
        let tn = b.layer_norm(&t, None, None, 1e-6)?;
        let empty: Vec<f32> = (0..s)
            .flat_map(|_| self.empty_pose_tokens.clone())
            .collect();
        let empty = b.upload(&empty, &[1, s, 9])?;
        let mut raw: Option<B::T> = None;
        let mut list = Vec::new();
        for _ in 0..self.cfg.num_iterations {
            // The feedback is the un-activated running encoding.
            let e = self
                .embed_pose
                .forward(b, raw.as_ref().unwrap_or(&empty), Epilogue::None)?;
            let e = b.unary(&e, Unary::Silu)?;
            let m = self.pose_ln_modulation.forward(b, &e, Epilogue::None)?;
            let shift = b.narrow_last(&m, 0, d)?;
            let scale = b.narrow_last(&m, d, d)?;
            let gate = b.narrow_last(&m, 2 * d, d)?;
            let y = b.binary(&tn, &b.affine(&scale, 1.0, 1.0)?, Binary::Mul)?;
            let y = b.binary(&y, &shift, Binary::Add)?;
            let y = b.binary(&gate, &y, Binary::Mul)?;
            let mut x = b.binary(&y, &t, Binary::Add)?;
            for blk in &self.trunk {
                x = blk.forward(b, &x, None)?;
            }
            let x = self.trunk_norm.forward(b, &x)?;
            let h = self.fc1.forward(b, &x, Epilogue::Gelu)?;
            let delta = self.fc2.forward(b, &h, Epilogue::None)?;
            taps.put("camera.pose_delta", &delta);
            let r = match &raw {
                None => delta,
                Some(r) => b.binary(r, &delta, Binary::Add)?,
            };
            taps.put("camera.pose_enc_preact", &r);
            let tq = b.narrow_last(&r, 0, 7)?;
            let fov = b.unary(&b.narrow_last(&r, 7, 2)?, Unary::Relu)?;
            list.push(b.cat_last(&[&tq, &fov])?);
            raw = Some(r);
        }
        Ok(list)
    }
}
