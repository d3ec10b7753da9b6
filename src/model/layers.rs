//! Building blocks shared by the encoder, the aggregator and the heads.

use anyhow::Result;

use super::weights::Weights;
use crate::ops::{Backend, Epilogue, QkNorm, Rope, Unary};

/// Uploads one named weight (optionally reshaped, e.g. 1×1 conv weights used as Linear).
pub fn load<B: Backend>(b: &B, w: &Weights, name: &str) -> Result<B::T> {
    let shape = w.spec(name)?.shape.clone();
    load_as(b, w, name, &shape)
}

/// As [`load`], viewed with another shape of the same size. A checkpoint's bytes go to the
/// backend as they are mapped (a host backend uses them in place).
pub fn load_as<B: Backend>(b: &B, w: &Weights, name: &str, shape: &[usize]) -> Result<B::T> {
    match w.mapped(name)? {
        Some(m) => Ok(b.upload_mapped_weight(&m, shape)?),
        None => {
            let (data, _) = w.get(name)?;
            Ok(b.upload_weight(&data, shape)?)
        }
    }
}

pub struct Linear<B: Backend> {
    pub weight: B::T,
    pub bias: Option<B::T>,
}

impl<B: Backend> Linear<B> {
    pub fn new(b: &B, w: &Weights, prefix: &str) -> Result<Self> {
        Ok(Linear {
            weight: load(b, w, &format!("{prefix}.weight"))?,
            bias: Some(load(b, w, &format!("{prefix}.bias"))?),
        })
    }
    /// A 1×1 conv `[out, in, 1, 1]` applied as a Linear over channels-last tokens.
    pub fn from_conv1x1(b: &B, w: &Weights, prefix: &str) -> Result<Self> {
        let name = format!("{prefix}.weight");
        let s = w.spec(&name)?.shape.clone();
        Ok(Linear {
            weight: load_as(b, w, &name, &[s[0], s[1]])?,
            bias: Some(load(b, w, &format!("{prefix}.bias"))?),
        })
    }
    pub fn forward(&self, b: &B, x: &B::T, e: Epilogue<'_, B::T>) -> Result<B::T> {
        Ok(b.linear(x, &self.weight, self.bias.as_ref(), e)?)
    }
}

pub struct LayerNorm<B: Backend> {
    pub weight: B::T,
    pub bias: B::T,
    pub eps: f32,
}

impl<B: Backend> LayerNorm<B> {
    pub fn new(b: &B, w: &Weights, prefix: &str, eps: f32) -> Result<Self> {
        Ok(LayerNorm {
            weight: load(b, w, &format!("{prefix}.weight"))?,
            bias: load(b, w, &format!("{prefix}.bias"))?,
            eps,
        })
    }
    pub fn forward(&self, b: &B, x: &B::T) -> Result<B::T> {
        Ok(b.layer_norm(x, Some(&self.weight), Some(&self.bias), self.eps)?)
    }
}

pub struct Conv2d<B: Backend> {
    pub weight: B::T,
    pub bias: Option<B::T>,
    pub stride: usize,
    pub padding: usize,
}

impl<B: Backend> Conv2d<B> {
    pub fn new(
        b: &B,
        w: &Weights,
        prefix: &str,
        bias: bool,
        stride: usize,
        padding: usize,
    ) -> Result<Self> {
        Ok(Conv2d {
            weight: load(b, w, &format!("{prefix}.weight"))?,
            bias: if bias {
                Some(load(b, w, &format!("{prefix}.bias"))?)
            } else {
                None
            },
            stride,
            padding,
        })
    }
    pub fn forward(&self, b: &B, x: &B::T) -> Result<B::T> {
        Ok(b.conv2d(
            x,
            &self.weight,
            self.bias.as_ref(),
            self.stride,
            self.padding,
        )?)
    }
}

/// `vggt/layers/block.py` Block: pre-norm attention and MLP, each with LayerScale. Used for
/// the DINO blocks (no qk-norm), the aggregator's frame/global blocks (qk-norm + RoPE) and the
/// camera trunk (neither).
pub struct Block<B: Backend> {
    pub norm1: LayerNorm<B>,
    pub qkv: Linear<B>,
    pub qk_norm: Option<(LayerNorm<B>, LayerNorm<B>)>,
    pub proj: Linear<B>,
    pub ls1: B::T,
    pub norm2: LayerNorm<B>,
    pub fc1: Linear<B>,
    pub fc2: Linear<B>,
    pub ls2: B::T,
    pub heads: usize,
}

impl<B: Backend> Block<B> {
    pub fn new(
        b: &B,
        w: &Weights,
        prefix: &str,
        heads: usize,
        eps: f32,
        qk_norm: bool,
    ) -> Result<Self> {
        let p = |s: &str| format!("{prefix}.{s}");
        Ok(Block {
            norm1: LayerNorm::new(b, w, &p("norm1"), eps)?,
            qkv: Linear::new(b, w, &p("attn.qkv"))?,
            qk_norm: if qk_norm {
                // The q/k norms are torch-default LayerNorms (eps 1e-5) whatever the block's.
                Some((
                    LayerNorm::new(b, w, &p("attn.q_norm"), 1e-5)?,
                    LayerNorm::new(b, w, &p("attn.k_norm"), 1e-5)?,
                ))
            } else {
                None
            },
            proj: Linear::new(b, w, &p("attn.proj"))?,
            ls1: load(b, w, &p("ls1.gamma"))?,
            norm2: LayerNorm::new(b, w, &p("norm2"), eps)?,
            fc1: Linear::new(b, w, &p("mlp.fc1"))?,
            fc2: Linear::new(b, w, &p("mlp.fc2"))?,
            ls2: load(b, w, &p("ls2.gamma"))?,
            heads,
        })
    }

    /// `x` is `[batch, L, C]`; attention runs within each batch entry.
    pub fn forward(&self, b: &B, x: &B::T, rope: Option<&Rope>) -> Result<B::T> {
        let h = self.norm1.forward(b, x)?;
        let qkv = self.qkv.forward(b, &h, Epilogue::None)?;
        let qk = self.qk_norm.as_ref().map(|(q, k)| QkNorm {
            q_weight: &q.weight,
            q_bias: &q.bias,
            k_weight: &k.weight,
            k_bias: &k.bias,
            eps: q.eps,
        });
        let a = b.attention(&qkv, self.heads, qk, rope)?;
        let x = self.proj.forward(
            b,
            &a,
            Epilogue::Residual {
                residual: x,
                gamma: Some(&self.ls1),
            },
        )?;
        let h = self.norm2.forward(b, &x)?;
        let m = self.fc1.forward(b, &h, Epilogue::Gelu)?;
        self.fc2.forward(
            b,
            &m,
            Epilogue::Residual {
                residual: &x,
                gamma: Some(&self.ls2),
            },
        )
    }
}

/// Splits `x` `[S, ...]` into frame chunks of at most `chunk` (views where the backend can).
pub fn frame_chunks<B: Backend>(b: &B, x: &B::T, chunk: usize) -> Result<Vec<B::T>> {
    let shape = b.shape(x);
    let s = shape[0];
    let chunk = chunk.max(1);
    if s <= chunk {
        return Ok(vec![x.clone()]);
    }
    let inner: usize = shape[1..].iter().product();
    let flat = b.reshape(x, &[1, s, inner])?;
    let mut out = Vec::new();
    let mut start = 0;
    while start < s {
        let n = chunk.min(s - start);
        let part = b.narrow1(&flat, start, n)?;
        let mut sh = shape.clone();
        sh[0] = n;
        out.push(b.reshape(&part, &sh)?);
        start += n;
    }
    Ok(out)
}

/// Concatenates frame chunks back along axis 0.
pub fn cat_frames<B: Backend>(b: &B, parts: &[B::T]) -> Result<B::T> {
    if parts.len() == 1 {
        return Ok(parts[0].clone());
    }
    let flat: Vec<B::T> = parts
        .iter()
        .map(|p| {
            let sh = b.shape(p);
            let inner: usize = sh[1..].iter().product();
            b.reshape(p, &[1, sh[0], inner])
        })
        .collect::<std::result::Result<_, _>>()?;
    let refs: Vec<&B::T> = flat.iter().collect();
    let cat = b.cat1(&refs)?;
    let mut sh = b.shape(&parts[0]);
    sh[0] = parts.iter().map(|p| b.shape(p)[0]).sum();
    Ok(b.reshape(&cat, &sh)?)
}

pub fn relu<B: Backend>(b: &B, x: &B::T) -> Result<B::T> {
    Ok(b.unary(x, Unary::Relu)?)
}
