//! Elementwise loops written branch-free so LLVM vectorises them, compiled three times (AVX-512,
//! AVX2+FMA, baseline) and picked at run time: the binary stays portable and still uses the
//! widest vectors the CPU has. `exp` and `erf` are polynomial, not libm calls, because a call
//! inside the loop stops vectorisation and softmax / GELU run on hundreds of millions of values.

/// Defines `pub fn $name(args)` that dispatches to AVX-512 / AVX2 builds of `$inner`.
macro_rules! multiversion {
    ($(#[$m:meta])* pub fn $name:ident($($a:ident: $t:ty),*) $(-> $r:ty)? => $inner:ident) => {
        $(#[$m])*
        pub fn $name($($a: $t),*) $(-> $r)? {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn avx512($($a: $t),*) $(-> $r)? { $inner($($a),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($a: $t),*) $(-> $r)? { $inner($($a),*) }
                let f = features();
                if f.avx512 {
                    // SAFETY: the CPU reports AVX-512F/VL.
                    return unsafe { avx512($($a),*) };
                }
                if f.avx2 {
                    // SAFETY: the CPU reports AVX2 and FMA.
                    return unsafe { avx2($($a),*) };
                }
            }
            $inner($($a),*)
        }
    };
}

#[derive(Clone, Copy)]
pub struct Features {
    pub avx512: bool,
    pub avx2: bool,
}

pub fn features() -> Features {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static F: OnceLock<Features> = OnceLock::new();
        *F.get_or_init(|| Features {
            avx512: std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl"),
            avx2: std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"),
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Features {
            avx512: false,
            avx2: false,
        }
    }
}

/// The vector extension the elementwise loops use, for reports.
pub fn isa() -> &'static str {
    let f = features();
    if f.avx512 {
        "AVX-512"
    } else if f.avx2 {
        "AVX2"
    } else if cfg!(target_arch = "aarch64") {
        "NEON"
    } else {
        "baseline SIMD"
    }
}

/// exp(x) in f32 to about 2 ulp for x in [−87, 88] (Cephes `expf`), 0 below, +∞-safe above.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // 1.5·2²³: adding it rounds to an integer held in the low mantissa bits.
    const MAGIC: f32 = 12_582_912.0;
    let x = x.clamp(-87.3, 88.7);
    let t = x * LOG2E + MAGIC;
    let n = t - MAGIC;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 0.166_666_65;
    p = p * r + 0.5;
    let p = p * r * r + r + 1.0;
    let bits = (t.to_bits().wrapping_sub(MAGIC.to_bits()) as i32).wrapping_add(127) << 23;
    let scale = f32::from_bits(bits as u32);
    // Below −87.3 the scale would be a subnormal the bit trick cannot build: flush to 0 as the
    // true value (< 1.2e−38) nearly is.
    if x <= -87.3 { 0.0 } else { p * scale }
}

/// erf in f32 to about 1e-7 absolute: the Maclaurin series for |x| < 0.5, else the
/// Chebyshev-fitted erfc of Numerical Recipes (fractional error < 1.2e-7). The same formula as
/// the GPU's `erf_f32`, with both branches computed and one selected so the loop vectorises.
#[inline(always)]
pub fn erf_f32(x: f32) -> f32 {
    let z = x.abs();
    let x2 = x * x;
    let s = 1.0
        + x2 * (-1.0 / 3.0
            + x2 * (1.0 / 10.0 + x2 * (-1.0 / 42.0 + x2 * (1.0 / 216.0 + x2 * (-1.0 / 1320.0)))));
    let small = std::f32::consts::FRAC_2_SQRT_PI * x * s;
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.265_512_2
        + t * (1.000_023_7
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_204
                                + t * (1.488_515_9 + t * (-0.822_152_2 + t * 0.170_872_77))))))));
    let erfc = t * exp_f32(-z * z + poly);
    let large = (1.0 - erfc).copysign(x);
    if z < 0.5 { small } else { large }
}

#[inline(always)]
pub fn gelu_f32(v: f32) -> f32 {
    0.5 * v * (1.0 + erf_f32(v * std::f32::consts::FRAC_1_SQRT_2))
}

#[inline(always)]
fn gelu_inner(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = gelu_f32(*v);
    }
}

multiversion!(
    /// GELU (exact erf form) in place.
    pub fn gelu_slice(x: &mut [f32]) => gelu_inner
);

#[inline(always)]
fn bias_gelu_inner(x: &mut [f32], bias: &[f32]) {
    for (v, b) in x.iter_mut().zip(bias) {
        *v = gelu_f32(*v + *b);
    }
}

multiversion!(
    /// `x = gelu(x + bias)` over one row.
    pub fn bias_gelu_row(x: &mut [f32], bias: &[f32]) => bias_gelu_inner
);

#[inline(always)]
fn add_inner(x: &mut [f32], y: &[f32]) {
    for (v, b) in x.iter_mut().zip(y) {
        *v += *b;
    }
}

multiversion!(
    /// `x += y`.
    pub fn add_assign(x: &mut [f32], y: &[f32]) => add_inner
);

#[inline(always)]
fn residual_inner(x: &mut [f32], bias: Option<&[f32]>, gamma: Option<&[f32]>, res: &[f32]) {
    match (bias, gamma) {
        (Some(b), Some(g)) => {
            for i in 0..x.len() {
                x[i] = res[i] + g[i] * (x[i] + b[i]);
            }
        }
        (Some(b), None) => {
            for i in 0..x.len() {
                x[i] = res[i] + (x[i] + b[i]);
            }
        }
        (None, Some(g)) => {
            for i in 0..x.len() {
                x[i] = res[i] + g[i] * x[i];
            }
        }
        (None, None) => {
            for i in 0..x.len() {
                x[i] += res[i];
            }
        }
    }
}

multiversion!(
    /// `x = res + gamma ⊙ (x + bias)` over one row (LayerScale residual).
    pub fn residual_row(x: &mut [f32], bias: Option<&[f32]>, gamma: Option<&[f32]>, res: &[f32]) => residual_inner
);

#[inline(always)]
fn exp_sub_inner(x: &mut [f32], m: f32) -> f32 {
    // Sixteen partial sums: a single accumulator would serialise the loop on the add latency.
    let mut acc = [0f32; 16];
    let mut chunks = x.chunks_exact_mut(16);
    for c in &mut chunks {
        for i in 0..16 {
            let e = exp_f32(c[i] - m);
            c[i] = e;
            acc[i] += e;
        }
    }
    let mut s = 0.0;
    for v in chunks.into_remainder() {
        let e = exp_f32(*v - m);
        *v = e;
        s += e;
    }
    s + acc.iter().sum::<f32>()
}

multiversion!(
    /// `x = exp(x − m)` in place; returns the sum.
    pub fn exp_sub_sum(x: &mut [f32], m: f32) -> f32 => exp_sub_inner
);

#[inline(always)]
fn max_inner(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 16];
    let mut chunks = x.chunks_exact(16);
    for c in &mut chunks {
        for i in 0..16 {
            acc[i] = acc[i].max(c[i]);
        }
    }
    let mut m = f32::NEG_INFINITY;
    for &v in chunks.remainder() {
        m = m.max(v);
    }
    acc.iter().fold(m, |a, &b| a.max(b))
}

multiversion!(
    /// The largest element (−∞ for an empty slice).
    pub fn max(x: &[f32]) -> f32 => max_inner
);

#[inline(always)]
fn scale_inner(x: &mut [f32], s: f32) {
    for v in x.iter_mut() {
        *v *= s;
    }
}

multiversion!(
    /// `x *= s`.
    pub fn scale(x: &mut [f32], s: f32) => scale_inner
);

#[inline(always)]
fn layer_norm_inner(x: &[f32], w: Option<&[f32]>, b: Option<&[f32]>, eps: f32, out: &mut [f32]) {
    // Two passes (mean, then centred squares) in 16 partial sums: as accurate as the f64
    // reference to ~1e-7 relative for rows of a few thousand, and vectorised.
    let n = x.len() as f32;
    let mut acc = [0f32; 16];
    let mut chunks = x.chunks_exact(16);
    for c in &mut chunks {
        for i in 0..16 {
            acc[i] += c[i];
        }
    }
    let mut s: f32 = chunks.remainder().iter().sum();
    s += acc.iter().sum::<f32>();
    let mean = s / n;
    let mut acc = [0f32; 16];
    let mut chunks = x.chunks_exact(16);
    for c in &mut chunks {
        for i in 0..16 {
            let d = c[i] - mean;
            acc[i] += d * d;
        }
    }
    let mut q: f32 = chunks
        .remainder()
        .iter()
        .map(|v| (v - mean) * (v - mean))
        .sum();
    q += acc.iter().sum::<f32>();
    let inv = 1.0 / (q / n + eps).sqrt();
    match (w, b) {
        (Some(w), Some(b)) => {
            for i in 0..x.len() {
                out[i] = (x[i] - mean) * inv * w[i] + b[i];
            }
        }
        (Some(w), None) => {
            for i in 0..x.len() {
                out[i] = (x[i] - mean) * inv * w[i];
            }
        }
        (None, Some(b)) => {
            for i in 0..x.len() {
                out[i] = (x[i] - mean) * inv + b[i];
            }
        }
        (None, None) => {
            for i in 0..x.len() {
                out[i] = (x[i] - mean) * inv;
            }
        }
    }
}

multiversion!(
    /// LayerNorm of one row into `out`.
    pub fn layer_norm_row(x: &[f32], w: Option<&[f32]>, b: Option<&[f32]>, eps: f32, out: &mut [f32]) => layer_norm_inner
);

#[inline(always)]
fn widen_f16_inner(src: &[u16], dst: &mut [f32]) {
    for (d, &h) in dst.iter_mut().zip(src) {
        *d = f16_bits_to_f32(h);
    }
}

/// IEEE half → single, branch-free (normals, subnormals, zeros, inf and NaN).
#[inline(always)]
pub fn f16_bits_to_f32(h: u16) -> f32 {
    let h = h as u32;
    let sign = (h & 0x8000) << 16;
    let em = h & 0x7fff;
    // Normals and subnormals: shift into place and rescale by 2^112 (the exponent bias gap),
    // which also normalises subnormals exactly.
    let v = f32::from_bits(em << 13) * f32::from_bits(0x7780_0000);
    // Inf / NaN: exponent all ones.
    let special = f32::from_bits((em << 13) | 0x7f80_0000);
    let mag = if em >= 0x7c00 { special } else { v };
    f32::from_bits(mag.to_bits() | sign)
}

multiversion!(
    /// f16 bit patterns widened to f32.
    pub fn widen_f16(src: &[u16], dst: &mut [f32]) => widen_f16_inner
);

#[inline(always)]
fn widen_bf16_inner(src: &[u16], dst: &mut [f32]) {
    for (d, &h) in dst.iter_mut().zip(src) {
        *d = f32::from_bits((h as u32) << 16);
    }
}

multiversion!(
    /// bf16 bit patterns widened to f32.
    pub fn widen_bf16(src: &[u16], dst: &mut [f32]) => widen_bf16_inner
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_matches_libm() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let want = (x as f64).exp();
            let got = exp_f32(x) as f64;
            worst = worst.max(((got - want) / want).abs());
            x += 0.0137;
        }
        assert!(worst < 4e-7, "relative error {worst}");
        assert_eq!(exp_f32(-200.0), 0.0);
        assert!(exp_f32(0.0) == 1.0);
    }

    #[test]
    fn erf_matches_the_reference() {
        let mut x = -6.0f32;
        while x < 6.0 {
            let want = crate::ops::cpu::erf(x as f64);
            assert!((erf_f32(x) as f64 - want).abs() < 2.5e-7, "erf({x})");
            x += 0.00731;
        }
    }

    #[test]
    fn f16_widening_is_exact_for_every_bit_pattern() {
        let src: Vec<u16> = (0..=u16::MAX).collect();
        let mut dst = vec![0f32; src.len()];
        widen_f16(&src, &mut dst);
        for (&h, &d) in src.iter().zip(&dst) {
            let want = half::f16::from_bits(h).to_f32();
            assert!(
                want.to_bits() == d.to_bits() || (want.is_nan() && d.is_nan()),
                "{h:#x}: {d} vs {want}"
            );
        }
    }
}
