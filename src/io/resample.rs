//! Pillow's `Image.resize(..., BICUBIC)` on 8-bit interleaved pixels, reproduced bit for bit.
//!
//! The official loader resizes with Pillow, and the model is sensitive to a single 8-bit level
//! (≈ 0.004 ≫ the 1e-4 numerics target), so "a good bicubic" is not enough: the weights, their
//! fixed-point quantisation, the order of the passes, the rounding of the 8-bit intermediate and
//! the rule for skipping a pass all have to be Pillow's.
//!
//! Pillow's scheme, as implemented here:
//! - Keys cubic, a = −0.5, support 2; when downscaling the support widens by the scale and the
//!   filter argument shrinks by it (antialiasing). Window bounds are truncated (C `(int)`) after
//!   adding 0.5, and clamped to the image.
//! - Weights are computed in f64, normalised to sum 1, then quantised to
//!   `PRECISION_BITS` = 22 fractional bits, rounding half away from zero.
//! - Accumulation is in i32 starting from half an output unit; the result is shifted right
//!   (arithmetic) and clamped to 0..=255.
//! - Two passes through an 8-bit intermediate: horizontal first (on only the rows the vertical
//!   pass reads), except that Pillow 13 goes vertical first when the height shrinks by more than
//!   twice as many pixels as the width ([`vertical_first`]); a pass whose size and box are
//!   unchanged is skipped.

/// Pillow: 8 bits for the result, 2 for the overshoot of negative lobes and the sign.
const PRECISION_BITS: u32 = 32 - 8 - 2;
const BICUBIC_SUPPORT: f64 = 2.0;

/// Keys' cubic convolution kernel with a = −0.5. The expression order matters: the weights are
/// quantised afterwards, and a last-bit difference in f64 can move a fixed-point weight by one.
fn bicubic_filter(x: f64) -> f64 {
    const A: f64 = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * A
    } else {
        0.0
    }
}

/// Fixed-point filter taps for every output position along one axis.
#[derive(Debug, Clone)]
pub struct Coefficients {
    /// Taps per output position (the widest window); unused taps are zero.
    pub ksize: usize,
    /// (first input index, number of taps) per output position.
    pub bounds: Vec<(usize, usize)>,
    /// `bounds.len() × ksize` weights with 22 fractional bits.
    pub weights: Vec<i32>,
}

/// The taps mapping input range `[in0, in1)` (Pillow's box, in input pixels) of an axis of
/// `in_size` pixels onto `out_size` output pixels.
pub fn precompute_coeffs(in_size: usize, in0: f32, in1: f32, out_size: usize) -> Coefficients {
    // Pillow keeps the box in f32 and only then widens to f64.
    let scale = f64::from(in1 - in0) / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = BICUBIC_SUPPORT * filterscale;
    let ksize = support.ceil() as usize * 2 + 1;
    let inv_filterscale = 1.0 / filterscale;

    let mut bounds = Vec::with_capacity(out_size);
    let mut weights = vec![0i32; out_size * ksize];
    let mut taps = vec![0f64; ksize];
    for xx in 0..out_size {
        let center = f64::from(in0) + (xx as f64 + 0.5) * scale;
        // C's `(int)` truncates toward zero; `as i64` does the same.
        let xmin = ((center - support + 0.5) as i64).max(0);
        let xmax = ((center + support + 0.5) as i64).min(in_size as i64);
        let n = (xmax - xmin).max(0) as usize;
        let mut sum = 0.0;
        for (x, t) in taps.iter_mut().enumerate().take(n) {
            let w = bicubic_filter(((x as i64 + xmin) as f64 - center + 0.5) * inv_filterscale);
            *t = w;
            sum += w;
        }
        let row = &mut weights[xx * ksize..xx * ksize + n];
        for (q, &t) in row.iter_mut().zip(&taps[..n]) {
            let t = if sum != 0.0 { t / sum } else { t };
            let fixed = t * f64::from(1u32 << PRECISION_BITS);
            *q = if t < 0.0 {
                (fixed - 0.5) as i32
            } else {
                (fixed + 0.5) as i32
            };
        }
        bounds.push((xmin as usize, n));
    }
    Coefficients {
        ksize,
        bounds,
        weights,
    }
}

#[inline]
fn clip8(acc: i32) -> u8 {
    (acc >> PRECISION_BITS).clamp(0, 255) as u8
}

const HALF: i32 = 1 << (PRECISION_BITS - 1);

/// Horizontal pass over input rows `rows` (the output has `rows.len()` rows).
fn resample_horizontal(
    src: &[u8],
    width: usize,
    channels: usize,
    rows: std::ops::Range<usize>,
    c: &Coefficients,
) -> Vec<u8> {
    let out_w = c.bounds.len();
    let mut out = vec![0u8; rows.len() * out_w * channels];
    let mut acc = vec![0i32; channels];
    for (oy, y) in rows.enumerate() {
        let src_row = &src[y * width * channels..(y + 1) * width * channels];
        let out_row = &mut out[oy * out_w * channels..(oy + 1) * out_w * channels];
        for (xx, &(xmin, n)) in c.bounds.iter().enumerate() {
            let k = &c.weights[xx * c.ksize..xx * c.ksize + n];
            acc.fill(HALF);
            let window = &src_row[xmin * channels..(xmin + n) * channels];
            for (px, &w) in window.chunks_exact(channels).zip(k) {
                for (a, &v) in acc.iter_mut().zip(px) {
                    *a += i32::from(v) * w;
                }
            }
            for (o, &a) in out_row[xx * channels..(xx + 1) * channels]
                .iter_mut()
                .zip(&acc)
            {
                *o = clip8(a);
            }
        }
    }
    out
}

/// Vertical pass; `row_offset` is the input row that `src`'s first row stands for.
fn resample_vertical(
    src: &[u8],
    width: usize,
    channels: usize,
    row_offset: usize,
    c: &Coefficients,
) -> Vec<u8> {
    let stride = width * channels;
    let out_h = c.bounds.len();
    let mut out = vec![0u8; out_h * stride];
    let mut acc = vec![0i32; stride];
    for (yy, &(ymin, n)) in c.bounds.iter().enumerate() {
        let k = &c.weights[yy * c.ksize..yy * c.ksize + n];
        acc.fill(HALF);
        // Row-major accumulation: the same sums as Pillow's per-pixel loop (integer addition is
        // exact and in the same tap order), but cache friendly.
        for (y, &w) in (ymin - row_offset..ymin - row_offset + n).zip(k) {
            for (a, &v) in acc.iter_mut().zip(&src[y * stride..(y + 1) * stride]) {
                *a += i32::from(v) * w;
            }
        }
        for (o, &a) in out[yy * stride..(yy + 1) * stride].iter_mut().zip(&acc) {
            *o = clip8(a);
        }
    }
    out
}

/// `Image.resize((out_w, out_h), BICUBIC)` of a `width × height` image with `channels`
/// interleaved 8-bit channels (each channel independent, as Pillow treats RGB).
pub fn resize_bicubic(
    src: &[u8],
    width: usize,
    height: usize,
    channels: usize,
    out_w: usize,
    out_h: usize,
) -> Vec<u8> {
    resize_bicubic_box(
        src,
        width,
        height,
        channels,
        out_w,
        out_h,
        [0.0, 0.0, width as f32, height as f32],
    )
}

/// `Image.resize(size, BICUBIC, box=(x0, y0, x1, y1))`: the box (input pixels, may be
/// fractional) is the region resampled onto the whole output.
///
/// Panics if `src` is not `width × height × channels` long or a size is zero (callers validate).
pub fn resize_bicubic_box(
    src: &[u8],
    width: usize,
    height: usize,
    channels: usize,
    out_w: usize,
    out_h: usize,
    region: [f32; 4],
) -> Vec<u8> {
    assert_eq!(src.len(), width * height * channels, "pixel buffer size");
    assert!(
        out_w > 0 && out_h > 0 && width > 0 && height > 0,
        "empty image"
    );
    let need_horizontal = out_w != width || region[0] != 0.0 || region[2] != width as f32;
    let need_vertical = out_h != height || region[1] != 0.0 || region[3] != height as f32;

    let horiz = precompute_coeffs(width, region[0], region[2], out_w);
    let vert = precompute_coeffs(height, region[1], region[3], out_h);

    if !need_horizontal && !need_vertical {
        return src.to_vec();
    }
    if need_horizontal && need_vertical && vertical_first(width, height, out_w, out_h) {
        let tmp = resample_vertical(src, width, channels, 0, &vert);
        let rows = 0..out_h;
        return resample_horizontal(&tmp, width, channels, rows, &horiz);
    }
    if need_horizontal {
        // Pillow only resamples the rows the vertical pass will read.
        let (rows, offset) = if need_vertical {
            let first = vert.bounds[0].0;
            let &(ymin, n) = vert.bounds.last().expect("out_h > 0");
            (first..ymin + n, first)
        } else {
            (0..height, 0)
        };
        let tmp = resample_horizontal(src, width, channels, rows, &horiz);
        if need_vertical {
            resample_vertical(&tmp, out_w, channels, offset, &vert)
        } else {
            tmp
        }
    } else {
        resample_vertical(src, width, channels, 0, &vert)
    }
}

/// Pillow 13's pass order when both axes are resampled: vertical first when the height shrinks
/// by more than twice as many pixels as the width does (the cheaper order for tall reductions).
/// The 8-bit intermediate makes the order visible in the output. Read off Pillow 13.0.0's
/// `ImagingResample` and confirmed on 400 random shapes and the fixture's portrait.
pub fn vertical_first(width: usize, height: usize, out_w: usize, out_h: usize) -> bool {
    let dh = height as i64 - out_h as i64;
    let dw = width as i64 - out_w as i64;
    dh > 0 && dh > 2 * dw
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_sum_to_one_in_fixed_point() {
        for &(i, o) in &[
            (779, 518),
            (512, 518),
            (7, 3),
            (3, 7),
            (1, 5),
            (5, 1),
            (1280, 518),
        ] {
            let c = precompute_coeffs(i, 0.0, i as f32, o);
            for (xx, &(_, n)) in c.bounds.iter().enumerate() {
                let s: i64 = c.weights[xx * c.ksize..xx * c.ksize + n]
                    .iter()
                    .map(|&w| i64::from(w))
                    .sum();
                // Each of ≤ ksize weights rounds by ≤ 0.5.
                assert!(
                    (s - (1 << PRECISION_BITS)).abs() <= c.ksize as i64,
                    "{i}->{o} at {xx}: {s}"
                );
            }
        }
    }
}
