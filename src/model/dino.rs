//! The DINOv2 ViT patch encoder (`aggregator.patch_embed`, `vggt/layers/vision_transformer.py`).

use anyhow::{Result, bail};

use super::Taps;
use super::config::DinoConfig;
use super::layers::{Block, LayerNorm};
use super::weights::Weights;
use crate::ops::Backend;

const IMAGENET_MEAN: [f64; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f64; 3] = [0.229, 0.224, 0.225];

/// The patch conv with the ImageNet normalisation folded in: conv(W, (x − m)/s) + b equals
/// conv(W/s, x) + (b − Σ W·m/s) exactly (no padding, so every tap sees a real pixel).
pub struct PatchEmbed<B: Backend> {
    pub weight: B::T,
    pub bias: B::T,
    pub patch: usize,
}

impl<B: Backend> PatchEmbed<B> {
    pub fn new(b: &B, w: &Weights, prefix: &str, patch: usize) -> Result<Self> {
        let (wt, shape) = w.get(&format!("{prefix}.weight"))?;
        let (bias, _) = w.get(&format!("{prefix}.bias"))?;
        let (co, ci, kh, kw) = (shape[0], shape[1], shape[2], shape[3]);
        if ci != 3 {
            bail!("{prefix}.weight has {ci} input channels, expected 3 (RGB)");
        }
        let mut wf = vec![0f32; wt.len()];
        let mut bf = vec![0f32; co];
        for o in 0..co {
            let mut shift = 0f64;
            for c in 0..3 {
                for k in 0..kh * kw {
                    let i = (o * ci + c) * kh * kw + k;
                    let v = wt[i] as f64;
                    wf[i] = (v / IMAGENET_STD[c]) as f32;
                    shift += v * IMAGENET_MEAN[c] / IMAGENET_STD[c];
                }
            }
            bf[o] = (bias[o] as f64 - shift) as f32;
        }
        // Kept f32 even when weights are stored f16: the folded values are not the checkpoint's
        // and would be rounded a second time.
        Ok(PatchEmbed {
            weight: b.upload(&wf, &shape)?,
            bias: b.upload(&bf, &[co])?,
            patch,
        })
    }

    /// `[S, 3, H, W]` in [0, 1] → `[S, Np, C]` (row-major patch grid).
    pub fn forward(&self, b: &B, images: &B::T) -> Result<B::T> {
        let y = b.conv2d(images, &self.weight, Some(&self.bias), self.patch, 0)?;
        let s = b.shape(&y);
        let y = b.reshape(&y, &[s[0], s[1], s[2] * s[3]])?;
        Ok(b.transpose12(&y)?)
    }
}

/// PyTorch's antialiased bicubic taps along one axis (Keys a = −0.5, support stretched by the
/// downscale factor, out-of-range taps dropped and the rest renormalised).
pub fn aa_bicubic_weights(inp: usize, out: usize) -> Vec<(usize, Vec<f64>)> {
    let cubic = |x: f64| -> f64 {
        let a = -0.5;
        let x = x.abs();
        if x < 1.0 {
            ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
        } else if x < 2.0 {
            (((x - 5.0) * x + 8.0) * x - 4.0) * a
        } else {
            0.0
        }
    };
    let scale = inp as f64 / out as f64;
    let support = if scale >= 1.0 { 2.0 * scale } else { 2.0 };
    let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
    let max_taps = (support.ceil() as usize) * 2 + 1;
    (0..out)
        .map(|i| {
            let center = scale * (i as f64 + 0.5);
            let xmin = ((center - support + 0.5).trunc().max(0.0)) as usize;
            let xmax = ((center + support + 0.5).trunc() as usize).min(inp);
            let size = xmax.saturating_sub(xmin).min(max_taps);
            let mut w: Vec<f64> = (0..size)
                .map(|j| cubic((j as f64 + xmin as f64 - center + 0.5) * invscale))
                .collect();
            let total: f64 = w.iter().sum();
            if total != 0.0 {
                w.iter_mut().for_each(|v| *v /= total);
            }
            (xmin, w)
        })
        .collect()
}

/// DINO's `interpolate_pos_encoding` for an input of `ph × pw` patches: the `[1 + g², C]` table
/// (cls entry first) → `[1 + ph·pw, C]`, identity only when the grid is unchanged and square.
pub fn interpolate_pos_embed(pos: &[f32], grid: usize, c: usize, ph: usize, pw: usize) -> Vec<f32> {
    if ph == grid && pw == grid {
        return pos.to_vec();
    }
    let wy = aa_bicubic_weights(grid, ph);
    let wx = aa_bicubic_weights(grid, pw);
    let src = &pos[c..];
    // Horizontal pass then vertical, in f64.
    let mut tmp = vec![0f64; grid * pw * c];
    for y in 0..grid {
        for (x, (x0, ws)) in wx.iter().enumerate() {
            let dst = &mut tmp[(y * pw + x) * c..(y * pw + x + 1) * c];
            for (j, &wj) in ws.iter().enumerate() {
                let s = &src[(y * grid + x0 + j) * c..(y * grid + x0 + j + 1) * c];
                for k in 0..c {
                    dst[k] += wj * s[k] as f64;
                }
            }
        }
    }
    let mut out = Vec::with_capacity((1 + ph * pw) * c);
    out.extend_from_slice(&pos[..c]);
    let mut row = vec![0f64; c];
    for (y0, ws) in wy.iter() {
        for x in 0..pw {
            row.iter_mut().for_each(|v| *v = 0.0);
            for (i, &wi) in ws.iter().enumerate() {
                let s = &tmp[((y0 + i) * pw + x) * c..((y0 + i) * pw + x + 1) * c];
                for k in 0..c {
                    row[k] += wi * s[k];
                }
            }
            out.extend(row.iter().map(|&v| v as f32));
        }
    }
    out
}

pub struct Dino<B: Backend> {
    pub cfg: DinoConfig,
    pub patch_embed: PatchEmbed<B>,
    /// Host copies: the per-shape position table and the per-frame prefix are built on the host.
    pub cls_token: Vec<f32>,
    pub register_tokens: Vec<f32>,
    pub pos_embed: Vec<f32>,
    pub blocks: Vec<Block<B>>,
    pub norm: LayerNorm<B>,
}

impl<B: Backend> Dino<B> {
    pub fn new(b: &B, w: &Weights, cfg: &DinoConfig) -> Result<Self> {
        let p = "aggregator.patch_embed";
        let blocks = (0..cfg.depth)
            .map(|i| {
                Block::new(
                    b,
                    w,
                    &format!("{p}.blocks.{i}"),
                    cfg.num_heads,
                    cfg.eps,
                    false,
                )
            })
            .collect::<Result<_>>()?;
        Ok(Dino {
            cfg: cfg.clone(),
            patch_embed: PatchEmbed::new(b, w, &format!("{p}.patch_embed.proj"), cfg.patch_size)?,
            cls_token: w.get(&format!("{p}.cls_token"))?.0,
            register_tokens: w.get(&format!("{p}.register_tokens"))?.0,
            pos_embed: w.get(&format!("{p}.pos_embed"))?.0,
            blocks,
            norm: LayerNorm::new(b, w, &format!("{p}.norm"), cfg.eps)?,
        })
    }

    /// `[S, 3, H, W]` → the final-normed patch tokens `[S, Np, C]` (`x_norm_patchtokens`).
    pub fn forward(&self, b: &B, images: &B::T, taps: &mut Taps<B::T>) -> Result<B::T> {
        let sh = b.shape(images);
        let (s, h, w) = (sh[0], sh[2], sh[3]);
        let (ph, pw) = (h / self.cfg.patch_size, w / self.cfg.patch_size);
        let c = self.cfg.embed_dim;
        let grid = self.cfg.img_size / self.cfg.patch_size;
        let x = self.patch_embed.forward(b, images)?;
        taps.put("dino.patch_embed_conv", &x);
        let pos = interpolate_pos_embed(&self.pos_embed, grid, c, ph, pw);
        if taps.on() {
            taps.put(
                "dino.pos_embed_interp",
                &b.upload(&pos, &[1, 1 + ph * pw, c])?,
            );
        }
        let pos_patch = b.upload(&pos[c..], &[ph * pw, c])?;
        let x = b.add_broadcast(&x, &pos_patch)?;
        let nreg = self.cfg.num_register_tokens;
        let mut prefix = Vec::with_capacity(s * (1 + nreg) * c);
        for _ in 0..s {
            prefix.extend(self.cls_token.iter().zip(&pos[..c]).map(|(a, p)| a + p));
            prefix.extend_from_slice(&self.register_tokens);
        }
        let prefix = b.upload(&prefix, &[s, 1 + nreg, c])?;
        let mut x = b.cat1(&[&prefix, &x])?;
        taps.put("dino.prepared_tokens", &x);
        for (i, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(b, &x, None)?;
            taps.put(format!("dino.block_out.{i}"), &x);
        }
        taps.put("dino.x_prenorm", &x);
        let x = self.norm.forward(b, &x)?;
        if taps.on() {
            let cls = b.narrow1(&x, 0, 1)?;
            taps.put("dino.cls_token_norm", &b.reshape(&cls, &[s, c])?);
            taps.put("dino.reg_tokens_norm", &b.narrow1(&x, 1, nreg)?);
        }
        Ok(b.narrow1(&x, 1 + nreg, ph * pw)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bicubic_identity_at_equal_size_and_partition_of_unity() {
        for (o, (x0, w)) in aa_bicubic_weights(37, 37).iter().enumerate() {
            let k = w.iter().position(|&v| v == 1.0).unwrap();
            assert_eq!(x0 + k, o);
            assert!(w.iter().filter(|&&v| v != 0.0).count() == 1);
        }
        for (inp, out) in [(37, 6), (37, 28), (37, 50), (5, 1)] {
            for (x0, w) in aa_bicubic_weights(inp, out) {
                assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                assert!(x0 + w.len() <= inp);
            }
        }
    }
}
