//! The DPT head (`vggt/heads/dpt_head.py`): four aggregator layers → per-pixel values and
//! confidence, with RefineNet fusion and the UV sin/cos position embedding.

use anyhow::Result;

use super::Taps;
use super::config::{Activation, DptConfig};
use super::layers::{Conv2d, LayerNorm, Linear, load, relu};
use super::weights::Weights;
use crate::ops::{Backend, Binary, Epilogue, Unary};

/// `create_uv_grid` + `position_grid_to_embed`, ×0.1, channels-first `[c, h, w]`. The grid is
/// f32 (torch.linspace), the trigonometry f64 then rounded, as the reference.
pub fn uv_embed(c: usize, h: usize, w: usize, aspect: f64) -> Vec<f32> {
    let mut out = vec![0f32; c * h * w];
    uv_embed_into(&mut out, c, h, w, aspect);
    out
}

/// [`uv_embed`] into `out` (`c·h·w` values, every one written).
pub fn uv_embed_into(out: &mut [f32], c: usize, h: usize, w: usize, aspect: f64) {
    assert_eq!(out.len(), c * h * w, "uv embedding of {c}×{h}×{w}");
    let diag = (aspect * aspect + 1.0).sqrt();
    let span_x = aspect / diag;
    let span_y = 1.0 / diag;
    let lin = |span: f64, n: usize| -> Vec<f32> {
        let start = (-span * (n as f64 - 1.0) / n as f64) as f32;
        let end = (span * (n as f64 - 1.0) / n as f64) as f32;
        if n == 1 {
            return vec![start];
        }
        // torch.linspace's two-sided evaluation.
        let step = (end - start) / (n - 1) as f32;
        (0..n)
            .map(|i| {
                if i < n / 2 {
                    start + step * i as f32
                } else {
                    end - step * (n - 1 - i) as f32
                }
            })
            .collect()
    };
    let xs = lin(span_x, w);
    let ys = lin(span_y, h);
    let q = c / 4;
    let omega: Vec<f64> = (0..q)
        .map(|k| 1.0 / 100f64.powf(k as f64 / q as f64))
        .collect();
    // The first half of the channels depends on the column alone, the second on the row
    // alone: the trigonometry per column and per row, then broadcast (the same values as
    // per pixel, a thousandth of the calls at 518×392).
    let along = |coords: &[f32], k: usize| -> [Vec<f32>; 2] {
        let (sin, cos) = coords
            .iter()
            .map(|&t| {
                let a = t as f64 * omega[k];
                ((a.sin() as f32) * 0.1, (a.cos() as f32) * 0.1)
            })
            .unzip();
        [sin, cos]
    };
    out[4 * q * h * w..].fill(0.0);
    for k in 0..q {
        let [sx, cx] = along(&xs, k);
        let [sy, cy] = along(&ys, k);
        for (blk, vals) in [(0, &sx), (1, &cx)] {
            let plane = &mut out[(blk * q + k) * h * w..(blk * q + k + 1) * h * w];
            plane
                .chunks_exact_mut(w)
                .for_each(|r| r.copy_from_slice(vals));
        }
        for (blk, vals) in [(2, &sy), (3, &cy)] {
            let plane = &mut out[(blk * q + k) * h * w..(blk * q + k + 1) * h * w];
            for (r, &v) in plane.chunks_exact_mut(w).zip(vals.iter()) {
                r.fill(v);
            }
        }
    }
}

/// `ResidualConvUnit`: conv2(relu(conv1(relu(x)))) + relu(x) — the skip adds relu(x) because the
/// official in-place ReLU overwrites its input.
pub struct Rcu<B: Backend> {
    pub conv1: Conv2d<B>,
    pub conv2: Conv2d<B>,
}

impl<B: Backend> Rcu<B> {
    fn new(b: &B, w: &Weights, p: &str) -> Result<Self> {
        Ok(Rcu {
            conv1: Conv2d::new(b, w, &format!("{p}.conv1"), true, 1, 1)?,
            conv2: Conv2d::new(b, w, &format!("{p}.conv2"), true, 1, 1)?,
        })
    }
    fn forward(&self, b: &B, x: &B::T) -> Result<B::T> {
        let rx = relu(b, x)?;
        let h = self.conv1.forward(b, &rx)?;
        let h = relu(b, &h)?;
        let h = self.conv2.forward(b, &h)?;
        Ok(b.binary(&h, &rx, Binary::Add)?)
    }
}

/// `FeatureFusionBlock` (align_corners = True).
pub struct Fusion<B: Backend> {
    pub rcu1: Option<Rcu<B>>,
    pub rcu2: Rcu<B>,
    pub out_conv: Conv2d<B>,
}

impl<B: Backend> Fusion<B> {
    fn new(b: &B, w: &Weights, p: &str, residual: bool) -> Result<Self> {
        Ok(Fusion {
            rcu1: if residual {
                Some(Rcu::new(b, w, &format!("{p}.resConfUnit1"))?)
            } else {
                None
            },
            rcu2: Rcu::new(b, w, &format!("{p}.resConfUnit2"))?,
            out_conv: Conv2d::new(b, w, &format!("{p}.out_conv"), true, 1, 0)?,
        })
    }
    fn forward(&self, b: &B, a: &B::T, skip: Option<&B::T>, size: (usize, usize)) -> Result<B::T> {
        let mut y = a.clone();
        if let (Some(r), Some(s)) = (&self.rcu1, skip) {
            y = b.binary(&y, &r.forward(b, s)?, Binary::Add)?;
        }
        let y = self.rcu2.forward(b, &y)?;
        let y = b.resize_bilinear(&y, size.0, size.1)?;
        self.out_conv.forward(b, &y)
    }
}

pub struct DptHead<B: Backend> {
    pub cfg: DptConfig,
    pub name: String,
    pub norm: LayerNorm<B>,
    /// 1×1 projections applied as Linear on channels-last tokens.
    pub projects: Vec<Linear<B>>,
    pub resize0: (B::T, B::T),
    pub resize1: (B::T, B::T),
    pub resize3: Conv2d<B>,
    pub layer_rn: Vec<Conv2d<B>>,
    pub refinenet: Vec<Fusion<B>>,
    pub output_conv1: Conv2d<B>,
    /// `output_conv2.0` and `output_conv2.2`; absent in a features-only head.
    pub output_conv2: Option<(Conv2d<B>, Conv2d<B>)>,
    /// Whether the UV position embedding is added (the track head's extractor has none).
    pub pos_embed: bool,
}

impl<B: Backend> DptHead<B> {
    pub fn new(b: &B, w: &Weights, name: &str, cfg: &DptConfig) -> Result<Self> {
        Self::build(b, w, name, cfg, false)
    }

    /// A `feature_only` DPT without position embedding (the track head's feature extractor):
    /// `output_conv1` keeps the width and there is no `output_conv2`. Only `forward_features`
    /// runs on it.
    pub fn features_only(b: &B, w: &Weights, name: &str, cfg: &DptConfig) -> Result<Self> {
        Self::build(b, w, name, cfg, true)
    }

    fn build(b: &B, w: &Weights, name: &str, cfg: &DptConfig, features_only: bool) -> Result<Self> {
        let p = |s: &str| format!("{name}.{s}");
        let wb = |s: &str| -> Result<(B::T, B::T)> {
            Ok((
                load(b, w, &p(&format!("{s}.weight")))?,
                load(b, w, &p(&format!("{s}.bias")))?,
            ))
        };
        Ok(DptHead {
            cfg: cfg.clone(),
            name: name.to_string(),
            norm: LayerNorm::new(b, w, &p("norm"), 1e-5)?,
            projects: (0..4)
                .map(|i| Linear::from_conv1x1(b, w, &p(&format!("projects.{i}"))))
                .collect::<Result<_>>()?,
            resize0: wb("resize_layers.0")?,
            resize1: wb("resize_layers.1")?,
            resize3: Conv2d::new(b, w, &p("resize_layers.3"), true, 2, 1)?,
            layer_rn: (1..=4)
                .map(|i| Conv2d::new(b, w, &p(&format!("scratch.layer{i}_rn")), false, 1, 1))
                .collect::<Result<_>>()?,
            refinenet: (1..=4)
                .map(|i| Fusion::new(b, w, &p(&format!("scratch.refinenet{i}")), i != 4))
                .collect::<Result<_>>()?,
            output_conv1: Conv2d::new(b, w, &p("scratch.output_conv1"), true, 1, 1)?,
            output_conv2: if features_only {
                None
            } else {
                Some((
                    Conv2d::new(b, w, &p("scratch.output_conv2.0"), true, 1, 1)?,
                    Conv2d::new(b, w, &p("scratch.output_conv2.2"), true, 1, 0)?,
                ))
            },
            pos_embed: !features_only,
        })
    }

    /// Patch rows and columns of an `h × w` image.
    fn patch_grid(&self, h: usize, w: usize) -> (usize, usize) {
        (h / self.cfg.patch_size, w / self.cfg.patch_size)
    }

    /// The fused feature map after `output_conv1` (NCHW at 8× the patch grid).
    fn fused(
        &self,
        b: &B,
        layers: &[&B::T; 4],
        patch_start: usize,
        h: usize,
        w: usize,
        taps: &mut Taps<B::T>,
    ) -> Result<B::T> {
        let (ph, pw) = self.patch_grid(h, w);
        let aspect = w as f64 / h as f64;
        let name = &self.name;
        let mut feats = Vec::with_capacity(4);
        for (l, x) in layers.iter().enumerate() {
            let n = b.shape(x)[0];
            let x = b.narrow1(x, patch_start, ph * pw)?;
            let x = self.norm.forward(b, &x)?;
            let x = self.projects[l].forward(b, &x, Epilogue::None)?;
            let oc = self.cfg.out_channels[l];
            let x = b.transpose12(&x)?;
            let x = b.reshape(&x, &[n, oc, ph, pw])?;
            taps.put(format!("{name}.project.{l}"), &x);
            let x = if self.pos_embed {
                let pe = b.upload_with(&[oc, ph, pw], &|v| uv_embed_into(v, oc, ph, pw, aspect))?;
                b.add_broadcast(&x, &pe)?
            } else {
                x
            };
            let x = match l {
                0 => b.conv_transpose2d(&x, &self.resize0.0, Some(&self.resize0.1))?,
                1 => b.conv_transpose2d(&x, &self.resize1.0, Some(&self.resize1.1))?,
                2 => x,
                _ => self.resize3.forward(b, &x)?,
            };
            taps.put(format!("{name}.resize.{l}"), &x);
            feats.push(x);
        }
        let rn: Vec<B::T> = feats
            .iter()
            .zip(&self.layer_rn)
            .map(|(f, c)| c.forward(b, f))
            .collect::<Result<_>>()?;
        for (i, r) in rn.iter().enumerate() {
            taps.put(format!("{name}.layer{}_rn", i + 1), r);
        }
        let hw = |t: &B::T| {
            let s = b.shape(t);
            (s[2], s[3])
        };
        let f4 = self.refinenet[3].forward(b, &rn[3], None, hw(&rn[2]))?;
        taps.put(format!("{name}.refinenet4"), &f4);
        let f3 = self.refinenet[2].forward(b, &f4, Some(&rn[2]), hw(&rn[1]))?;
        taps.put(format!("{name}.refinenet3"), &f3);
        let f2 = self.refinenet[1].forward(b, &f3, Some(&rn[1]), hw(&rn[0]))?;
        taps.put(format!("{name}.refinenet2"), &f2);
        let (h1, w1) = hw(&rn[0]);
        let f1 = self.refinenet[0].forward(b, &f2, Some(&rn[0]), (2 * h1, 2 * w1))?;
        taps.put(format!("{name}.refinenet1"), &f1);
        let o = self.output_conv1.forward(b, &f1)?;
        taps.put(format!("{name}.output_conv1"), &o);
        Ok(o)
    }

    /// The features-only output: the fused map resized (bilinear, align_corners) to
    /// `⌊patch grid · patch_size / down_ratio⌋`, NCHW `[n, features, h', w']`.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_features(
        &self,
        b: &B,
        layers: &[&B::T; 4],
        patch_start: usize,
        h: usize,
        w: usize,
        down_ratio: usize,
        taps: &mut Taps<B::T>,
    ) -> Result<B::T> {
        let o = self.fused(b, layers, patch_start, h, w, taps)?;
        let ps = self.cfg.patch_size;
        let (ph, pw) = self.patch_grid(h, w);
        let ho = ph * ps / down_ratio.max(1);
        let wo = pw * ps / down_ratio.max(1);
        Ok(b.resize_bilinear(&o, ho, wo)?)
    }

    /// `layers[ℓ]` = aggregator output `[n, P, 2C]` for this head's level ℓ (n frames), image
    /// `h × w`. Returns (values `[n, h·w, od − 1]` activated, confidence `[n, h·w]`).
    pub fn forward(
        &self,
        b: &B,
        layers: &[&B::T; 4],
        patch_start: usize,
        h: usize,
        w: usize,
        taps: &mut Taps<B::T>,
    ) -> Result<(B::T, B::T)> {
        let Some((output_conv2_0, output_conv2_2)) = &self.output_conv2 else {
            anyhow::bail!("{}: a features-only DPT has no output head", self.name);
        };
        let o = self.fused(b, layers, patch_start, h, w, taps)?;
        let ps = self.cfg.patch_size;
        let (ph, pw) = self.patch_grid(h, w);
        let aspect = w as f64 / h as f64;
        let name = &self.name;
        let o = b.resize_bilinear(&o, ph * ps, pw * ps)?;
        let c2 = self.cfg.features / 2;
        let (fh, fw) = (ph * ps, pw * ps);
        let pe = b.upload_with(&[c2, fh, fw], &|v| uv_embed_into(v, c2, fh, fw, aspect))?;
        let o = b.add_broadcast(&o, &pe)?;
        taps.put(format!("{name}.output_conv2_in"), &o);
        let o = output_conv2_0.forward(b, &o)?;
        let o = relu(b, &o)?;
        let o = output_conv2_2.forward(b, &o)?;
        taps.put(format!("{name}.output_conv2_raw"), &o);
        let sh = b.shape(&o);
        let (n, od) = (sh[0], sh[1]);
        let v = b.narrow1(&o, 0, od - 1)?;
        let v = b.unary(
            &v,
            match self.cfg.activation {
                Activation::Exp => Unary::Exp,
                Activation::InvLog => Unary::InvLog,
            },
        )?;
        let v = b.reshape(&v, &[n, od - 1, h * w])?;
        let v = b.transpose12(&v)?;
        let c = b.narrow1(&o, od - 1, 1)?;
        let c = b.unary(&c, Unary::Expp1)?;
        let c = b.reshape(&c, &[n, h * w])?;
        Ok((v, c))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The separable [`uv_embed`] equals the embedding evaluated pixel by pixel, bit for bit.
    #[test]
    fn uv_embed_equals_the_per_pixel_formula() {
        for (c, h, w) in [(64usize, 7usize, 9usize), (18, 1, 5), (8, 4, 1)] {
            let aspect = w as f64 / h as f64;
            // Into a buffer of leftovers (a pooled one's contents are unspecified).
            let mut got = vec![f32::NAN; c * h * w];
            uv_embed_into(&mut got, c, h, w, aspect);
            assert_eq!(got, uv_embed(c, h, w, aspect));
            let diag = (aspect * aspect + 1.0).sqrt();
            let lin = |span: f64, n: usize, i: usize| -> f32 {
                let start = (-span * (n as f64 - 1.0) / n as f64) as f32;
                let end = (span * (n as f64 - 1.0) / n as f64) as f32;
                if n == 1 {
                    return start;
                }
                let step = (end - start) / (n - 1) as f32;
                if i < n / 2 {
                    start + step * i as f32
                } else {
                    end - step * (n - 1 - i) as f32
                }
            };
            let q = c / 4;
            for y in 0..h {
                for x in 0..w {
                    for k in 0..q {
                        let omega = 1.0 / 100f64.powf(k as f64 / q as f64);
                        let ax = lin(aspect / diag, w, x) as f64 * omega;
                        let ay = lin(1.0 / diag, h, y) as f64 * omega;
                        for (blk, v) in [ax.sin(), ax.cos(), ay.sin(), ay.cos()].iter().enumerate()
                        {
                            let at = ((blk * q + k) * h + y) * w + x;
                            assert_eq!(got[at], (*v as f32) * 0.1, "{c}×{h}×{w} at {at}");
                        }
                    }
                }
            }
            assert!(got[4 * q * h * w..].iter().all(|&v| v == 0.0));
        }
    }
}
