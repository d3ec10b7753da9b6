//! Shape checks shared by the two host backends, so the plain-loop reference and the fast path
//! refuse the same inputs with the same messages.

use super::{OpError, Result, Rope};

pub fn err(op: &'static str, msg: String) -> OpError {
    OpError::Shape { op, msg }
}

/// `(rows, last axis)` of a shape viewed as a matrix.
pub fn rows_cols(shape: &[usize]) -> (usize, usize) {
    let c = *shape.last().unwrap_or(&1);
    let r = shape.iter().product::<usize>().checked_div(c).unwrap_or(0);
    (r, c)
}

fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// `x [.., k] · Wᵀ` with `W [n, k]`: `(m, k, n)`. `residual` is the residual's shape and the
/// LayerScale gamma's, when the epilogue has them.
pub fn linear(
    x: &[usize],
    w: &[usize],
    bias: Option<&[usize]>,
    residual: Option<(&[usize], Option<&[usize]>)>,
) -> Result<(usize, usize, usize)> {
    let (m, k) = rows_cols(x);
    if w.len() != 2 || w[1] != k {
        return Err(err("linear", format!("x {x:?} with weight {w:?}")));
    }
    let n = w[0];
    if let Some(b) = bias
        && numel(b) != n
    {
        return Err(err("linear", format!("bias {b:?} for {n} outputs")));
    }
    if let Some((r, gamma)) = residual {
        if numel(r) != m * n {
            return Err(err("linear", format!("residual {r:?} for [{m}, {n}]")));
        }
        if let Some(g) = gamma
            && numel(g) != n
        {
            return Err(err("linear", format!("gamma {g:?} for {n}")));
        }
    }
    Ok((m, k, n))
}

/// Packed `qkv [B, L, 3·C]` for `heads` heads: `(B, L, C, head_dim)`.
pub fn attention(
    qkv: &[usize],
    heads: usize,
    rope: Option<&Rope>,
) -> Result<(usize, usize, usize, usize)> {
    if qkv.len() != 3 || heads == 0 || !qkv[2].is_multiple_of(3 * heads) {
        return Err(err("attention", format!("qkv {qkv:?} with {heads} heads")));
    }
    let (bsz, l, c) = (qkv[0], qkv[1], qkv[2] / 3);
    let d = c / heads;
    if let Some(r) = rope
        && (r.positions.is_empty() || !d.is_multiple_of(4))
    {
        return Err(err("attention", format!("rope with head_dim {d}")));
    }
    Ok((bsz, l, c, d))
}

/// Sizes of one conv2d on NCHW with weight `[co, ci, kh, kw]`.
#[derive(Clone, Copy, Debug)]
pub struct ConvDims {
    pub n: usize,
    pub ci: usize,
    pub h: usize,
    pub w: usize,
    pub co: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: usize,
    pub padding: usize,
    pub ho: usize,
    pub wo: usize,
}

pub fn conv2d(
    x: &[usize],
    w: &[usize],
    bias: Option<&[usize]>,
    stride: usize,
    padding: usize,
) -> Result<ConvDims> {
    if x.len() != 4 || w.len() != 4 || w[1] != x[1] || stride == 0 {
        return Err(err("conv2d", format!("x {x:?} w {w:?} stride {stride}")));
    }
    let (n, ci, h, wd) = (x[0], x[1], x[2], x[3]);
    let (co, kh, kw) = (w[0], w[2], w[3]);
    if h + 2 * padding < kh || wd + 2 * padding < kw {
        return Err(err(
            "conv2d",
            format!("kernel {kh}x{kw} larger than padded input {h}x{wd}"),
        ));
    }
    if let Some(b) = bias
        && numel(b) != co
    {
        return Err(err("conv2d", format!("bias {b:?} for {co} outputs")));
    }
    Ok(ConvDims {
        n,
        ci,
        h,
        w: wd,
        co,
        kh,
        kw,
        stride,
        padding,
        ho: (h + 2 * padding - kh) / stride + 1,
        wo: (wd + 2 * padding - kw) / stride + 1,
    })
}

/// ConvTranspose2d with kernel = stride, weight `[ci, co, k, k]`: `(n, ci, h, w, co, k)`.
pub fn conv_transpose2d(
    x: &[usize],
    w: &[usize],
    bias: Option<&[usize]>,
) -> Result<(usize, usize, usize, usize, usize, usize)> {
    if x.len() != 4 || w.len() != 4 || w[0] != x[1] || w[2] != w[3] {
        return Err(err("conv_transpose2d", format!("x {x:?} w {w:?}")));
    }
    let co = w[1];
    if let Some(b) = bias
        && numel(b) != co
    {
        return Err(err(
            "conv_transpose2d",
            format!("bias {b:?} for {co} outputs"),
        ));
    }
    Ok((x[0], x[1], x[2], x[3], co, w[2]))
}

/// Same elements, new shape.
pub fn reshape(x: &[usize], shape: &[usize]) -> Result<()> {
    if numel(shape) != numel(x) {
        return Err(err("reshape", format!("{x:?} -> {shape:?}")));
    }
    Ok(())
}

/// NCHW resized to `ho × wo`.
pub fn resize(x: &[usize], ho: usize, wo: usize) -> Result<()> {
    if x.len() != 4 || ho == 0 || wo == 0 || x[2] == 0 || x[3] == 0 {
        return Err(err("resize_bilinear", format!("{x:?} -> {ho}x{wo}")));
    }
    Ok(())
}

/// `[A, B, C]` averaged over B: `(A, B, C)`.
pub fn mean1(x: &[usize]) -> Result<(usize, usize, usize)> {
    if x.len() != 3 || x[1] == 0 {
        return Err(err("mean1", format!("{x:?}")));
    }
    Ok((x[0], x[1], x[2]))
}

pub fn narrow1(x: &[usize], start: usize, len: usize) -> Result<()> {
    if x.len() < 2 || start + len > x[1] {
        return Err(err(
            "narrow1",
            format!("{x:?}[:, {start}..{}]", start + len),
        ));
    }
    Ok(())
}

pub fn narrow_last(x: &[usize], start: usize, len: usize) -> Result<()> {
    if start + len > rows_cols(x).1 {
        return Err(err(
            "narrow_last",
            format!("{x:?}[.., {start}..{}]", start + len),
        ));
    }
    Ok(())
}

/// The shape of the parts concatenated along axis 1.
pub fn cat1(parts: &[&[usize]]) -> Result<Vec<usize>> {
    let first = parts
        .first()
        .ok_or_else(|| err("cat1", "no parts".into()))?;
    if first.len() < 2 {
        return Err(err("cat1", format!("{first:?}")));
    }
    for p in parts {
        if p.len() != first.len() || p[0] != first[0] || p[2..] != first[2..] {
            return Err(err("cat1", format!("{first:?} with {p:?}")));
        }
    }
    let mut shape = first.to_vec();
    shape[1] = parts.iter().map(|p| p[1]).sum();
    Ok(shape)
}

/// The shape of the parts concatenated along the last axis.
pub fn cat_last(parts: &[&[usize]]) -> Result<Vec<usize>> {
    let first = parts
        .first()
        .ok_or_else(|| err("cat_last", "no parts".into()))?;
    if first.is_empty() {
        return Err(err("cat_last", format!("{first:?}")));
    }
    let lead = &first[..first.len() - 1];
    for p in parts {
        if p.len() != first.len() || &p[..p.len() - 1] != lead {
            return Err(err("cat_last", format!("{first:?} with {p:?}")));
        }
    }
    let mut shape = first.to_vec();
    *shape.last_mut().unwrap() = parts.iter().map(|p| *p.last().unwrap()).sum();
    Ok(shape)
}
