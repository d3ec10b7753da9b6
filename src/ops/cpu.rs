//! The CPU reference backend: straightforward f32 loops (f64 where a reduction's order would
//! otherwise make the reference noisier than the kernels it judges), with `matrixmultiply` for
//! the dense products so the reference stays usable at real sizes.

use std::sync::Arc;

use super::shapes::{self, err as shape_err, rows_cols};
use super::{Backend, Binary, Epilogue, QkNorm, Result, Rope, Unary};

/// The CPU reference backend.
#[derive(Debug, Clone, Copy, Default)]
pub struct Cpu;

#[derive(Clone, Debug)]
pub struct CpuTensor {
    pub data: Arc<Vec<f32>>,
    pub shape: Vec<usize>,
}

impl CpuTensor {
    pub fn new(data: Vec<f32>, shape: &[usize]) -> Result<CpuTensor> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(shape_err(
                "tensor",
                format!("{} elements for shape {shape:?}", data.len()),
            ));
        }
        Ok(CpuTensor {
            data: Arc::new(data),
            shape: shape.to_vec(),
        })
    }
    pub fn numel(&self) -> usize {
        self.data.len()
    }
}

/// `C[m×n] = A[m×k] · B` where B is given as `[n, k]` (transposed), i.e. `A·Bᵀ`.
pub fn matmul_nt(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let mut c = vec![0f32; m * n];
    if m == 0 || n == 0 {
        return c;
    }
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            k as isize,
            1,
            b.as_ptr(),
            1,
            k as isize,
            0.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
    c
}

/// `C[m×n] = A[m×k] · B[k×n]`.
pub fn matmul_nn(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
    let mut c = vec![0f32; m * n];
    if m == 0 || n == 0 {
        return c;
    }
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            k as isize,
            1,
            b.as_ptr(),
            n as isize,
            1,
            0.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
    c
}

/// erf-form GELU in f64 (the reference should not be the noisy side of a comparison).
pub fn gelu(x: f32) -> f32 {
    let x = x as f64;
    (0.5 * x * (1.0 + erf(x / std::f64::consts::SQRT_2))) as f32
}

/// erf to ~1e-15 (W. J. Cody's rational approximations are overkill here; this is the
/// Abramowitz–Stegun 7.1.26-free series/continued-fraction split, accurate to double precision).
pub fn erf(x: f64) -> f64 {
    if x.abs() < 2.5 {
        // Maclaurin series: converges quickly for |x| < 2.5.
        let mut sum = x;
        let mut term = x;
        let x2 = x * x;
        let mut n = 0.0;
        loop {
            n += 1.0;
            term *= -x2 / n;
            let add = term / (2.0 * n + 1.0);
            sum += add;
            if add.abs() <= 1e-17 * sum.abs() || n > 200.0 {
                break;
            }
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    } else {
        // Continued fraction for erfc, evaluated backwards (Lentz is unnecessary at this depth).
        let ax = x.abs();
        let mut f = 0.0;
        for k in (1..60).rev() {
            f = (k as f64 / 2.0) / (ax + f);
        }
        let erfc = (-ax * ax).exp() / (std::f64::consts::PI.sqrt() * (ax + f));
        (1.0 - erfc).copysign(x)
    }
}

pub fn apply_unary(x: f32, op: Unary) -> f32 {
    match op {
        Unary::Gelu => gelu(x),
        Unary::Relu => x.max(0.0),
        Unary::Silu => x / (1.0 + (-x).exp()),
        Unary::Exp => x.exp(),
        Unary::Expp1 => 1.0 + x.exp(),
        Unary::InvLog => x.signum() * x.abs().exp_m1(),
    }
}

/// LayerNorm of one row, statistics in f64.
pub fn layer_norm_row(x: &[f32], w: Option<&[f32]>, b: Option<&[f32]>, eps: f32, out: &mut [f32]) {
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    let inv = 1.0 / (var + eps as f64).sqrt();
    for i in 0..x.len() {
        let mut y = ((x[i] as f64 - mean) * inv) as f32;
        if let Some(w) = w {
            y *= w[i];
        }
        if let Some(b) = b {
            y += b[i];
        }
        out[i] = y;
    }
}

/// Applies VGGT's 2-D RoPE in place to one head vector of dimension `d` at position (row, col).
pub fn rope_head(v: &mut [f32], row: u32, col: u32, base: f32) {
    let d = v.len();
    let half = d / 2;
    let quarter = half / 2;
    for (h, p) in [(0usize, row), (1usize, col)] {
        let s = &mut v[h * half..(h + 1) * half];
        for k in 0..quarter {
            let inv_freq = 1.0 / (base as f64).powf(2.0 * k as f64 / half as f64);
            let theta = (p as f64 * inv_freq) as f32;
            let (sn, cs) = theta.sin_cos();
            let a = s[k];
            let b = s[k + quarter];
            s[k] = a * cs - b * sn;
            s[k + quarter] = b * cs + a * sn;
        }
    }
}

/// Source rows (or columns) and weight of output coordinate `o` of a bilinear resize from `inp`
/// to `out` samples, align_corners = true.
pub fn bilinear_tap(o: usize, out: usize, inp: usize) -> (usize, usize, f32) {
    let s = if out > 1 {
        o as f32 * (inp as f32 - 1.0) / (out as f32 - 1.0)
    } else {
        0.0
    };
    let i0 = (s.floor() as usize).min(inp - 1);
    let i1 = (i0 + 1).min(inp - 1);
    (i0, i1, s - i0 as f32)
}

/// Mean over axis 1 of `[a, b, c]` into `out` `[a, c]`, summed in f64 in token order.
pub fn mean1_into(x: &[f32], a: usize, b: usize, c: usize, out: &mut [f32]) {
    let mut acc = vec![0f64; c];
    for i in 0..a {
        acc.fill(0.0);
        for j in 0..b {
            for (s, &v) in acc.iter_mut().zip(&x[(i * b + j) * c..(i * b + j + 1) * c]) {
                *s += v as f64;
            }
        }
        for (o, s) in out[i * c..(i + 1) * c].iter_mut().zip(&acc) {
            *o = (s / b as f64) as f32;
        }
    }
}

/// Rows of width `c` divided by `max(‖row‖₂, 1e-12)` (norm in f64).
pub fn l2_normalize_into(x: &[f32], c: usize, out: &mut [f32]) {
    if c == 0 {
        return;
    }
    for (row, o) in x.chunks_exact(c).zip(out.chunks_exact_mut(c)) {
        let n = row
            .iter()
            .map(|&v| (v as f64).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(1e-12);
        for (o, &v) in o.iter_mut().zip(row) {
            *o = (v as f64 / n) as f32;
        }
    }
}

fn t(data: Vec<f32>, shape: Vec<usize>) -> CpuTensor {
    CpuTensor {
        data: Arc::new(data),
        shape,
    }
}

impl Backend for Cpu {
    type T = CpuTensor;

    fn name(&self) -> String {
        "cpu-reference".into()
    }
    fn upload(&self, data: &[f32], shape: &[usize]) -> Result<CpuTensor> {
        CpuTensor::new(data.to_vec(), shape)
    }
    fn download(&self, x: &CpuTensor) -> Result<Vec<f32>> {
        Ok(x.data.as_ref().clone())
    }
    fn shape(&self, x: &CpuTensor) -> Vec<usize> {
        x.shape.clone()
    }
    fn reshape(&self, x: &CpuTensor, shape: &[usize]) -> Result<CpuTensor> {
        shapes::reshape(&x.shape, shape)?;
        Ok(CpuTensor {
            data: x.data.clone(),
            shape: shape.to_vec(),
        })
    }

    fn linear(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        b: Option<&CpuTensor>,
        epilogue: Epilogue<'_, CpuTensor>,
    ) -> Result<CpuTensor> {
        let residual = match &epilogue {
            Epilogue::Residual { residual, gamma } => {
                Some((residual.shape.as_slice(), gamma.map(|g| g.shape.as_slice())))
            }
            _ => None,
        };
        let (m, k, n) =
            shapes::linear(&x.shape, &w.shape, b.map(|b| b.shape.as_slice()), residual)?;
        let mut y = matmul_nt(&x.data, &w.data, m, k, n);
        if let Some(b) = b {
            for r in 0..m {
                for j in 0..n {
                    y[r * n + j] += b.data[j];
                }
            }
        }
        match epilogue {
            Epilogue::None => {}
            Epilogue::Gelu => y.iter_mut().for_each(|v| *v = gelu(*v)),
            Epilogue::Residual { residual, gamma } => {
                for r in 0..m {
                    for j in 0..n {
                        let g = gamma.map_or(1.0, |g| g.data[j]);
                        y[r * n + j] = residual.data[r * n + j] + g * y[r * n + j];
                    }
                }
            }
        }
        let mut shape = x.shape.clone();
        *shape.last_mut().unwrap() = n;
        Ok(t(y, shape))
    }

    fn layer_norm(
        &self,
        x: &CpuTensor,
        w: Option<&CpuTensor>,
        b: Option<&CpuTensor>,
        eps: f32,
    ) -> Result<CpuTensor> {
        let (r, c) = rows_cols(&x.shape);
        for p in [w, b].into_iter().flatten() {
            if p.numel() != c {
                return Err(shape_err(
                    "layer_norm",
                    format!("param {:?} for width {c}", p.shape),
                ));
            }
        }
        let mut out = vec![0f32; r * c];
        for i in 0..r {
            layer_norm_row(
                &x.data[i * c..(i + 1) * c],
                w.map(|w| w.data.as_slice()),
                b.map(|b| b.data.as_slice()),
                eps,
                &mut out[i * c..(i + 1) * c],
            );
        }
        Ok(t(out, x.shape.clone()))
    }

    fn unary(&self, x: &CpuTensor, op: Unary) -> Result<CpuTensor> {
        Ok(t(
            x.data.iter().map(|&v| apply_unary(v, op)).collect(),
            x.shape.clone(),
        ))
    }

    fn binary(&self, a: &CpuTensor, b: &CpuTensor, op: Binary) -> Result<CpuTensor> {
        if a.shape != b.shape {
            return Err(shape_err(
                "binary",
                format!("{:?} vs {:?}", a.shape, b.shape),
            ));
        }
        let f = |x: f32, y: f32| match op {
            Binary::Add => x + y,
            Binary::Sub => x - y,
            Binary::Mul => x * y,
        };
        Ok(t(
            a.data
                .iter()
                .zip(b.data.iter())
                .map(|(&x, &y)| f(x, y))
                .collect(),
            a.shape.clone(),
        ))
    }

    fn add_broadcast(&self, x: &CpuTensor, e: &CpuTensor) -> Result<CpuTensor> {
        let n = e.numel();
        if n == 0 || !x.numel().is_multiple_of(n) {
            return Err(shape_err(
                "add_broadcast",
                format!("{:?} + {:?}", x.shape, e.shape),
            ));
        }
        Ok(t(
            x.data
                .iter()
                .enumerate()
                .map(|(i, &v)| v + e.data[i % n])
                .collect(),
            x.shape.clone(),
        ))
    }

    fn affine(&self, x: &CpuTensor, a: f32, b: f32) -> Result<CpuTensor> {
        Ok(t(
            x.data.iter().map(|&v| a * v + b).collect(),
            x.shape.clone(),
        ))
    }

    fn attention(
        &self,
        qkv: &CpuTensor,
        heads: usize,
        qk_norm: Option<QkNorm<'_, CpuTensor>>,
        rope: Option<&Rope>,
    ) -> Result<CpuTensor> {
        let (bsz, l, c, d) = shapes::attention(&qkv.shape, heads, rope)?;
        let c3 = 3 * c;
        let scale = 1.0 / (d as f32).sqrt();
        let mut out = vec![0f32; bsz * l * c];
        for bi in 0..bsz {
            for h in 0..heads {
                // Gather q, k, v for this head: [l, d] each.
                let mut q = vec![0f32; l * d];
                let mut k = vec![0f32; l * d];
                let mut v = vec![0f32; l * d];
                for i in 0..l {
                    let row = &qkv.data[(bi * l + i) * c3..(bi * l + i + 1) * c3];
                    q[i * d..(i + 1) * d].copy_from_slice(&row[h * d..(h + 1) * d]);
                    k[i * d..(i + 1) * d].copy_from_slice(&row[c + h * d..c + (h + 1) * d]);
                    v[i * d..(i + 1) * d].copy_from_slice(&row[2 * c + h * d..2 * c + (h + 1) * d]);
                }
                if let Some(n) = &qk_norm {
                    let mut tmp = vec![0f32; d];
                    for i in 0..l {
                        layer_norm_row(
                            &q[i * d..(i + 1) * d],
                            Some(&n.q_weight.data),
                            Some(&n.q_bias.data),
                            n.eps,
                            &mut tmp,
                        );
                        q[i * d..(i + 1) * d].copy_from_slice(&tmp);
                        layer_norm_row(
                            &k[i * d..(i + 1) * d],
                            Some(&n.k_weight.data),
                            Some(&n.k_bias.data),
                            n.eps,
                            &mut tmp,
                        );
                        k[i * d..(i + 1) * d].copy_from_slice(&tmp);
                    }
                }
                if let Some(r) = rope {
                    for i in 0..l {
                        let [py, px] = r.positions[i % r.positions.len()];
                        rope_head(&mut q[i * d..(i + 1) * d], py, px, r.base);
                        rope_head(&mut k[i * d..(i + 1) * d], py, px, r.base);
                    }
                }
                let mut s = matmul_nt(&q, &k, l, d, l);
                for i in 0..l {
                    let row = &mut s[i * l..(i + 1) * l];
                    let mx = row.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b * scale));
                    let mut sum = 0f64;
                    for x in row.iter_mut() {
                        *x = (*x * scale - mx).exp();
                        sum += *x as f64;
                    }
                    let inv = (1.0 / sum) as f32;
                    row.iter_mut().for_each(|x| *x *= inv);
                }
                let o = matmul_nn(&s, &v, l, l, d);
                for i in 0..l {
                    out[(bi * l + i) * c + h * d..(bi * l + i) * c + (h + 1) * d]
                        .copy_from_slice(&o[i * d..(i + 1) * d]);
                }
            }
        }
        Ok(t(out, vec![bsz, l, c]))
    }

    fn conv2d(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        b: Option<&CpuTensor>,
        stride: usize,
        padding: usize,
    ) -> Result<CpuTensor> {
        let s = shapes::conv2d(
            &x.shape,
            &w.shape,
            b.map(|b| b.shape.as_slice()),
            stride,
            padding,
        )?;
        let (n, ci, h, wd, co, kh, kw) = (s.n, s.ci, s.h, s.w, s.co, s.kh, s.kw);
        let (ho, wo) = (s.ho, s.wo);
        // im2col then one matmul per image: [co, ci·kh·kw] × [ci·kh·kw, ho·wo].
        let kk = ci * kh * kw;
        let mut out = vec![0f32; n * co * ho * wo];
        for img in 0..n {
            let mut col = vec![0f32; kk * ho * wo];
            for c in 0..ci {
                for dy in 0..kh {
                    for dx in 0..kw {
                        let r = (c * kh + dy) * kw + dx;
                        for oy in 0..ho {
                            let iy = (oy * stride + dy) as isize - padding as isize;
                            if iy < 0 || iy >= h as isize {
                                continue;
                            }
                            for ox in 0..wo {
                                let ix = (ox * stride + dx) as isize - padding as isize;
                                if ix < 0 || ix >= wd as isize {
                                    continue;
                                }
                                col[r * ho * wo + oy * wo + ox] =
                                    x.data[((img * ci + c) * h + iy as usize) * wd + ix as usize];
                            }
                        }
                    }
                }
            }
            let y = matmul_nn(&w.data, &col, co, kk, ho * wo);
            let dst = &mut out[img * co * ho * wo..(img + 1) * co * ho * wo];
            dst.copy_from_slice(&y);
            if let Some(b) = b {
                for o in 0..co {
                    dst[o * ho * wo..(o + 1) * ho * wo]
                        .iter_mut()
                        .for_each(|v| *v += b.data[o]);
                }
            }
        }
        Ok(t(out, vec![n, co, ho, wo]))
    }

    fn conv_transpose2d(
        &self,
        x: &CpuTensor,
        w: &CpuTensor,
        b: Option<&CpuTensor>,
    ) -> Result<CpuTensor> {
        let (n, ci, h, wd, co, k) =
            shapes::conv_transpose2d(&x.shape, &w.shape, b.map(|b| b.shape.as_slice()))?;
        let (ho, wo) = (h * k, wd * k);
        let mut out = vec![0f32; n * co * ho * wo];
        for img in 0..n {
            for o in 0..co {
                for y in 0..h {
                    for xx in 0..wd {
                        for dy in 0..k {
                            for dx in 0..k {
                                let mut acc = b.map_or(0.0, |b| b.data[o]);
                                for i in 0..ci {
                                    acc += x.data[((img * ci + i) * h + y) * wd + xx]
                                        * w.data[((i * co + o) * k + dy) * k + dx];
                                }
                                out[((img * co + o) * ho + y * k + dy) * wo + xx * k + dx] = acc;
                            }
                        }
                    }
                }
            }
        }
        Ok(t(out, vec![n, co, ho, wo]))
    }

    fn resize_bilinear(&self, x: &CpuTensor, ho: usize, wo: usize) -> Result<CpuTensor> {
        shapes::resize(&x.shape, ho, wo)?;
        let (n, c, h, w) = (x.shape[0], x.shape[1], x.shape[2], x.shape[3]);
        let src = bilinear_tap;
        let mut out = vec![0f32; n * c * ho * wo];
        for p in 0..n * c {
            let plane = &x.data[p * h * w..(p + 1) * h * w];
            for oy in 0..ho {
                let (y0, y1, fy) = src(oy, ho, h);
                for ox in 0..wo {
                    let (x0, x1, fx) = src(ox, wo, w);
                    let top = plane[y0 * w + x0] * (1.0 - fx) + plane[y0 * w + x1] * fx;
                    let bot = plane[y1 * w + x0] * (1.0 - fx) + plane[y1 * w + x1] * fx;
                    out[p * ho * wo + oy * wo + ox] = top * (1.0 - fy) + bot * fy;
                }
            }
        }
        Ok(t(out, vec![n, c, ho, wo]))
    }

    fn transpose12(&self, x: &CpuTensor) -> Result<CpuTensor> {
        if x.shape.len() != 3 {
            return Err(shape_err("transpose12", format!("{:?}", x.shape)));
        }
        let (a, b, c) = (x.shape[0], x.shape[1], x.shape[2]);
        let mut out = vec![0f32; a * b * c];
        for i in 0..a {
            for j in 0..b {
                for k in 0..c {
                    out[(i * c + k) * b + j] = x.data[(i * b + j) * c + k];
                }
            }
        }
        Ok(t(out, vec![a, c, b]))
    }

    fn narrow1(&self, x: &CpuTensor, start: usize, len: usize) -> Result<CpuTensor> {
        shapes::narrow1(&x.shape, start, len)?;
        let a = x.shape[0];
        let b = x.shape[1];
        let inner: usize = x.shape[2..].iter().product();
        let mut out = Vec::with_capacity(a * len * inner);
        for i in 0..a {
            out.extend_from_slice(&x.data[(i * b + start) * inner..(i * b + start + len) * inner]);
        }
        let mut shape = x.shape.clone();
        shape[1] = len;
        Ok(t(out, shape))
    }

    fn cat1(&self, parts: &[&CpuTensor]) -> Result<CpuTensor> {
        let shapes: Vec<&[usize]> = parts.iter().map(|p| p.shape.as_slice()).collect();
        let shape = shapes::cat1(&shapes)?;
        let (a, total) = (shape[0], shape[1]);
        let inner: usize = shape[2..].iter().product();
        let mut out = Vec::with_capacity(a * total * inner);
        for i in 0..a {
            for p in parts {
                let b = p.shape[1];
                out.extend_from_slice(&p.data[i * b * inner..(i + 1) * b * inner]);
            }
        }
        Ok(t(out, shape))
    }

    fn cat_last(&self, parts: &[&CpuTensor]) -> Result<CpuTensor> {
        let shapes: Vec<&[usize]> = parts.iter().map(|p| p.shape.as_slice()).collect();
        let shape = shapes::cat_last(&shapes)?;
        let (r, total) = rows_cols(&shape);
        let mut out = Vec::with_capacity(r * total);
        for i in 0..r {
            for p in parts {
                let c = *p.shape.last().unwrap();
                out.extend_from_slice(&p.data[i * c..(i + 1) * c]);
            }
        }
        Ok(t(out, shape))
    }

    fn narrow_last(&self, x: &CpuTensor, start: usize, len: usize) -> Result<CpuTensor> {
        shapes::narrow_last(&x.shape, start, len)?;
        let (r, c) = rows_cols(&x.shape);
        let mut out = Vec::with_capacity(r * len);
        for i in 0..r {
            out.extend_from_slice(&x.data[i * c + start..i * c + start + len]);
        }
        let mut shape = x.shape.clone();
        *shape.last_mut().unwrap() = len;
        Ok(t(out, shape))
    }

    fn mean1(&self, x: &CpuTensor) -> Result<CpuTensor> {
        let (a, b, c) = shapes::mean1(&x.shape)?;
        let mut out = vec![0f32; a * c];
        mean1_into(&x.data, a, b, c, &mut out);
        Ok(t(out, vec![a, c]))
    }

    fn l2_normalize(&self, x: &CpuTensor) -> Result<CpuTensor> {
        let (r, c) = rows_cols(&x.shape);
        let mut out = vec![0f32; r * c];
        l2_normalize_into(&x.data, c, &mut out);
        Ok(t(out, x.shape.clone()))
    }

    fn gram(&self, x: &CpuTensor) -> Result<CpuTensor> {
        if x.shape.len() != 2 {
            return Err(shape_err("gram", format!("{:?}", x.shape)));
        }
        let (n, d) = (x.shape[0], x.shape[1]);
        Ok(t(matmul_nt(&x.data, &x.data, n, d, n), vec![n, n]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erf_matches_known_values() {
        for (x, want) in [
            (0.0, 0.0),
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (3.0, 0.999_977_909_503_001_4),
            (-1.5, -0.966_105_146_475_310_7),
        ] {
            assert!(
                (erf(x) - want).abs() < 1e-13,
                "erf({x}) = {} want {want}",
                erf(x)
            );
        }
    }

    #[test]
    fn rope_position_zero_is_identity() {
        let mut v: Vec<f32> = (0..64).map(|i| i as f32).collect();
        let orig = v.clone();
        rope_head(&mut v, 0, 0, 100.0);
        assert_eq!(v, orig);
    }
}
