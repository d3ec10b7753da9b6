//! The alternating-attention aggregator (`vggt/models/aggregator.py`) from DINO patch tokens.

use anyhow::{Result, bail};

use super::Taps;
use super::config::AggregatorConfig;
use super::layers::Block;
use super::weights::Weights;
use crate::ops::{Backend, Rope};

pub struct Aggregator<B: Backend> {
    pub cfg: AggregatorConfig,
    /// `[1, 2, 1, C]` and `[1, 2, nreg, C]` host copies: slot 0 for frame 0, slot 1 otherwise.
    pub camera_token: Vec<f32>,
    pub register_token: Vec<f32>,
    pub frame_blocks: Vec<Block<B>>,
    pub global_blocks: Vec<Block<B>>,
}

/// RoPE positions of one frame: (0, 0) for the special tokens, (row + 1, col + 1) for patches.
pub fn rope_positions(special: usize, ph: usize, pw: usize) -> Vec<[u32; 2]> {
    let mut p = vec![[0u32, 0u32]; special];
    for y in 0..ph {
        for x in 0..pw {
            p.push([y as u32 + 1, x as u32 + 1]);
        }
    }
    p
}

impl<B: Backend> Aggregator<B> {
    pub fn new(b: &B, w: &Weights, cfg: &AggregatorConfig) -> Result<Self> {
        let stack = |name: &str| -> Result<Vec<Block<B>>> {
            (0..cfg.depth)
                .map(|i| {
                    Block::new(
                        b,
                        w,
                        &format!("aggregator.{name}.{i}"),
                        cfg.num_heads,
                        cfg.eps,
                        cfg.qk_norm,
                    )
                })
                .collect()
        };
        Ok(Aggregator {
            cfg: cfg.clone(),
            camera_token: w.get("aggregator.camera_token")?.0,
            register_token: w.get("aggregator.register_token")?.0,
            frame_blocks: stack("frame_blocks")?,
            global_blocks: stack("global_blocks")?,
        })
    }

    /// Patch tokens `[S, Np, C]` (frame 0 = reference) → the kept layer outputs
    /// `(i, [S, P, 2C])` = frame-block output ‖ global-block output.
    pub fn forward(
        &self,
        b: &B,
        patch_tokens: &B::T,
        ph: usize,
        pw: usize,
        keep: &[usize],
        taps: &mut Taps<B::T>,
    ) -> Result<Vec<(usize, B::T)>> {
        let sh = b.shape(patch_tokens);
        let c = self.cfg.embed_dim;
        if sh.len() != 3 || sh[1] != ph * pw || sh[2] != c || sh[0] == 0 {
            bail!(
                "aggregator input {sh:?} is not [S ≥ 1, {}, {c}] for a {ph}×{pw} patch grid",
                ph * pw
            );
        }
        let s = sh[0];
        let nreg = self.cfg.num_register_tokens;
        let special = 1 + nreg;
        let p = special + ph * pw;
        let mut sp = Vec::with_capacity(s * special * c);
        for f in 0..s {
            let slot = usize::from(f > 0);
            sp.extend_from_slice(&self.camera_token[slot * c..(slot + 1) * c]);
            sp.extend_from_slice(&self.register_token[slot * nreg * c..(slot + 1) * nreg * c]);
        }
        let sp = b.upload(&sp, &[s, special, c])?;
        let mut x = b.cat1(&[&sp, patch_tokens])?;
        taps.put("aggregator.tokens_in", &x);
        let positions = rope_positions(special, ph, pw);
        if taps.on() {
            let flat: Vec<f32> = (0..s)
                .flat_map(|_| positions.iter().flat_map(|q| [q[0] as f32, q[1] as f32]))
                .collect();
            taps.put("aggregator.rope_pos", &b.upload(&flat, &[s, p, 2])?);
        }
        let rope = Rope {
            positions,
            base: self.cfg.rope_freq,
        };
        let mut out = Vec::new();
        for i in 0..self.cfg.depth {
            let f = self.frame_blocks[i].forward(b, &x, Some(&rope))?;
            let g = b.reshape(&f, &[1, s * p, c])?;
            let g = self.global_blocks[i].forward(b, &g, Some(&rope))?;
            x = b.reshape(&g, &[s, p, c])?;
            if keep.contains(&i) {
                out.push((i, b.cat_last(&[&f, &x])?));
            }
        }
        Ok(out)
    }
}
