//! `EfficientUpdateFormer` (`vggt/heads/track_modules/blocks.py`): time attention along each
//! track, and space attention through a few learned virtual tracks, predicting each track's
//! coordinate and feature update.
//!
//! Its blocks differ from the aggregator's: the residual adds to the *normalised* input
//! (`x = norm1(x); x = x + attn(x)`), and attention is `nn.MultiheadAttention` (one packed
//! `in_proj`, an `out_proj`, no qk-norm).

use anyhow::Result;

use super::super::config::TrackConfig;
use super::super::layers::{LayerNorm, Linear, load};
use super::super::weights::Weights;
use crate::ops::{Backend, Epilogue};

/// Token tensors here are `[batch, L, hidden]`.
struct Mlp<B: Backend> {
    fc1: Linear<B>,
    fc2: Linear<B>,
}

impl<B: Backend> Mlp<B> {
    fn new(b: &B, w: &Weights, p: &str) -> Result<Self> {
        Ok(Mlp {
            fc1: Linear::new(b, w, &format!("{p}.fc1"))?,
            fc2: Linear::new(b, w, &format!("{p}.fc2"))?,
        })
    }
    /// `x + fc2(gelu(fc1(h)))`.
    fn residual(&self, b: &B, h: &B::T, x: &B::T) -> Result<B::T> {
        let m = self.fc1.forward(b, h, Epilogue::Gelu)?;
        self.fc2.forward(
            b,
            &m,
            Epilogue::Residual {
                residual: x,
                gamma: None,
            },
        )
    }
}

/// `AttnBlock`: self-attention then MLP.
struct AttnBlock<B: Backend> {
    norm1: LayerNorm<B>,
    in_proj: Linear<B>,
    after: AfterAttention<B>,
    heads: usize,
}

/// What both blocks do after attention: `x + out_proj(a)`, then `x + mlp(norm2(x))`.
struct AfterAttention<B: Backend> {
    out_proj: Linear<B>,
    norm2: LayerNorm<B>,
    mlp: Mlp<B>,
}

impl<B: Backend> AfterAttention<B> {
    fn new(b: &B, w: &Weights, p: &str, attn: &str) -> Result<Self> {
        Ok(AfterAttention {
            out_proj: Linear::new(b, w, &format!("{p}.{attn}.out_proj"))?,
            norm2: LayerNorm::new(b, w, &format!("{p}.norm2"), 1e-5)?,
            mlp: Mlp::new(b, w, &format!("{p}.mlp"))?,
        })
    }
    /// `a` is the attention output, `x` the block's normalised input.
    fn forward(&self, b: &B, a: &B::T, x: &B::T) -> Result<B::T> {
        let x = self.out_proj.forward(
            b,
            a,
            Epilogue::Residual {
                residual: x,
                gamma: None,
            },
        )?;
        let h = self.norm2.forward(b, &x)?;
        self.mlp.residual(b, &h, &x)
    }
}

impl<B: Backend> AttnBlock<B> {
    fn new(b: &B, w: &Weights, p: &str, heads: usize) -> Result<Self> {
        Ok(AttnBlock {
            norm1: LayerNorm::new(b, w, &format!("{p}.norm1"), 1e-5)?,
            in_proj: Linear {
                weight: load(b, w, &format!("{p}.attn.in_proj_weight"))?,
                bias: Some(load(b, w, &format!("{p}.attn.in_proj_bias"))?),
            },
            after: AfterAttention::new(b, w, p, "attn")?,
            heads,
        })
    }
    fn forward(&self, b: &B, x: &B::T) -> Result<B::T> {
        let x = self.norm1.forward(b, x)?;
        let qkv = self.in_proj.forward(b, &x, Epilogue::None)?;
        // Self-attention as cross-attention of the sequence over itself: the tracker attends
        // within hundreds of short sequences (each track over its frames), which the
        // cross-attention kernels take in one launch, where the packed route launches per
        // sequence and head.
        let c = *b.shape(&x).last().expect("tokens have a width");
        let q = b.narrow_last(&qkv, 0, c)?;
        let kv = b.narrow_last(&qkv, c, 2 * c)?;
        let a = b.cross_attention(&q, &kv, self.heads)?;
        self.after.forward(b, &a, &x)
    }
}

/// `CrossAttnBlock`: attention of `x` over a normalised context, then MLP.
struct CrossAttnBlock<B: Backend> {
    norm1: LayerNorm<B>,
    norm_context: LayerNorm<B>,
    /// The first third of `in_proj` (queries) and the rest (keys, values).
    q_proj: Linear<B>,
    kv_proj: Linear<B>,
    after: AfterAttention<B>,
    heads: usize,
}

impl<B: Backend> CrossAttnBlock<B> {
    fn new(b: &B, w: &Weights, p: &str, heads: usize) -> Result<Self> {
        let (wt, shape) = w.get(&format!("{p}.cross_attn.in_proj_weight"))?;
        let (bias, _) = w.get(&format!("{p}.cross_attn.in_proj_bias"))?;
        let d = shape[1];
        Ok(CrossAttnBlock {
            norm1: LayerNorm::new(b, w, &format!("{p}.norm1"), 1e-5)?,
            norm_context: LayerNorm::new(b, w, &format!("{p}.norm_context"), 1e-5)?,
            q_proj: Linear {
                weight: b.upload_weight(&wt[..d * d], &[d, d])?,
                bias: Some(b.upload_weight(&bias[..d], &[d])?),
            },
            kv_proj: Linear {
                weight: b.upload_weight(&wt[d * d..], &[2 * d, d])?,
                bias: Some(b.upload_weight(&bias[d..], &[2 * d])?),
            },
            after: AfterAttention::new(b, w, p, "cross_attn")?,
            heads,
        })
    }
    fn forward(&self, b: &B, x: &B::T, context: &B::T) -> Result<B::T> {
        let x = self.norm1.forward(b, x)?;
        let c = self.norm_context.forward(b, context)?;
        let q = self.q_proj.forward(b, &x, Epilogue::None)?;
        let kv = self.kv_proj.forward(b, &c, Epilogue::None)?;
        let a = b.cross_attention(&q, &kv, self.heads)?;
        self.after.forward(b, &a, &x)
    }
}

/// One space step: virtual tracks attend to the points, to each other, then the points to them.
struct SpaceBlocks<B: Backend> {
    virtual2point: CrossAttnBlock<B>,
    virtual_self: AttnBlock<B>,
    point2virtual: CrossAttnBlock<B>,
}

pub struct UpdateFormer<B: Backend> {
    input_norm: LayerNorm<B>,
    input_transform: Linear<B>,
    output_norm: LayerNorm<B>,
    flow_head: Linear<B>,
    /// `virual_tracks` (sic) `[V, hidden]`, on the host: repeated over the frames per call.
    virtual_tracks: Option<Vec<f32>>,
    time_blocks: Vec<AttnBlock<B>>,
    space_blocks: Vec<SpaceBlocks<B>>,
    hidden: usize,
}

/// `[A, B, C]` → `[B, A, C]` from two `[.., X, Y]` → `[.., Y, X]` transposes.
fn swap01<B: Backend>(b: &B, x: &B::T) -> Result<B::T> {
    let s = b.shape(x);
    let (a, bb, c) = (s[0], s[1], s[2]);
    let t = b.transpose12(x)?; // [A, C, B]
    let t = b.reshape(&t, &[1, a * c, bb])?;
    let t = b.transpose12(&t)?; // [1, B, A·C]
    Ok(b.reshape(&t, &[bb, a, c])?)
}

/// Rows `start..start+len` of axis 0.
fn narrow0<B: Backend>(b: &B, x: &B::T, start: usize, len: usize) -> Result<B::T> {
    let s = b.shape(x);
    let inner: usize = s[1..].iter().product();
    let t = b.reshape(x, &[1, s[0], inner])?;
    let t = b.narrow1(&t, start, len)?;
    let mut sh = s.clone();
    sh[0] = len;
    Ok(b.reshape(&t, &sh)?)
}

/// Concatenation along axis 0.
fn cat0<B: Backend>(b: &B, parts: &[&B::T]) -> Result<B::T> {
    let flat = parts
        .iter()
        .map(|p| {
            let s = b.shape(p);
            let inner: usize = s[1..].iter().product();
            b.reshape(p, &[1, s[0], inner])
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let refs: Vec<&B::T> = flat.iter().collect();
    let t = b.cat1(&refs)?;
    let mut sh = b.shape(parts[0]);
    sh[0] = parts.iter().map(|p| b.shape(p)[0]).sum();
    Ok(b.reshape(&t, &sh)?)
}

impl<B: Backend> UpdateFormer<B> {
    pub fn new(b: &B, w: &Weights, p: &str, t: &TrackConfig) -> Result<Self> {
        let heads = t.num_heads;
        let time_blocks = (0..t.depth)
            .map(|i| AttnBlock::new(b, w, &format!("{p}.time_blocks.{i}"), heads))
            .collect::<Result<_>>()?;
        let (virtual_tracks, space_blocks) = if t.use_spaceatt {
            let blocks = (0..t.depth)
                .map(|i| {
                    Ok(SpaceBlocks {
                        virtual2point: CrossAttnBlock::new(
                            b,
                            w,
                            &format!("{p}.space_virtual2point_blocks.{i}"),
                            heads,
                        )?,
                        virtual_self: AttnBlock::new(
                            b,
                            w,
                            &format!("{p}.space_virtual_blocks.{i}"),
                            heads,
                        )?,
                        point2virtual: CrossAttnBlock::new(
                            b,
                            w,
                            &format!("{p}.space_point2virtual_blocks.{i}"),
                            heads,
                        )?,
                    })
                })
                .collect::<Result<_>>()?;
            (Some(w.get(&format!("{p}.virual_tracks"))?.0), blocks)
        } else {
            (None, Vec::new())
        };
        Ok(UpdateFormer {
            input_norm: LayerNorm::new(b, w, &format!("{p}.input_norm"), 1e-5)?,
            input_transform: Linear::new(b, w, &format!("{p}.input_transform"))?,
            output_norm: LayerNorm::new(b, w, &format!("{p}.output_norm"), 1e-5)?,
            flow_head: Linear::new(b, w, &format!("{p}.flow_head"))?,
            virtual_tracks,
            time_blocks,
            space_blocks,
            hidden: t.hidden_size,
        })
    }

    /// `x` `[N, S, D]` (track-major) → `[N, S, latent + 2]` (Δ coordinates, Δ features).
    pub fn forward(&self, b: &B, x: &B::T) -> Result<B::T> {
        let sh = b.shape(x);
        let (n, s) = (sh[0], sh[1]);
        let x = self.input_norm.forward(b, x)?;
        let init = self.input_transform.forward(b, &x, Epilogue::None)?;
        let mut tokens = init.clone();
        let nv = self
            .virtual_tracks
            .as_ref()
            .map_or(0, |v| v.len() / self.hidden);
        if let Some(v) = &self.virtual_tracks {
            let mut rep = Vec::with_capacity(nv * s * self.hidden);
            for row in v.chunks_exact(self.hidden) {
                for _ in 0..s {
                    rep.extend_from_slice(row);
                }
            }
            let virt = b.upload(&rep, &[nv, s, self.hidden])?;
            tokens = cat0(b, &[&tokens, &virt])?;
        }
        // The official loop runs a space step after time block i when
        // i % (time_depth / space_depth) == 0.
        let every = if self.space_blocks.is_empty() {
            usize::MAX
        } else {
            self.time_blocks.len() / self.space_blocks.len()
        };
        let mut j = 0;
        for (i, tb) in self.time_blocks.iter().enumerate() {
            tokens = tb.forward(b, &tokens)?;
            if j < self.space_blocks.len() && i % every == 0 {
                let sp = &self.space_blocks[j];
                let space = swap01(b, &tokens)?; // [S, N + V, hidden]
                let point = b.narrow1(&space, 0, n)?;
                let virt = b.narrow1(&space, n, nv)?;
                let virt = sp.virtual2point.forward(b, &virt, &point)?;
                let virt = sp.virtual_self.forward(b, &virt)?;
                let point = sp.point2virtual.forward(b, &point, &virt)?;
                let space = b.cat1(&[&point, &virt])?;
                tokens = swap01(b, &space)?;
                j += 1;
            }
        }
        if nv > 0 {
            tokens = narrow0(b, &tokens, 0, n)?;
        }
        let tokens = b.binary(&tokens, &init, crate::ops::Binary::Add)?;
        let tokens = self.output_norm.forward(b, &tokens)?;
        self.flow_head.forward(b, &tokens, Epilogue::None)
    }
}
