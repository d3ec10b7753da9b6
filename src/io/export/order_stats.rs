//! numpy's `percentile` (linear interpolation) over values read in passes, without holding them:
//! an exact selection of the two order statistics it interpolates between.
//!
//! Each value maps to a `u32` key whose unsigned order is `f32::total_cmp`'s (the order
//! [`super::points::percentile`] sorts by, NaNs and signed zeros included), so equal keys are
//! equal bits. One pass counts the values by the key's top 16 bits, which finds the bin holding
//! rank k (and the one holding rank k + 1); a second pass counts the low 16 bits inside those
//! bins, which pins both ranks to a key, hence to the exact value. Memory: two or three tables
//! of 65,536 counts, whatever the number of values.

use anyhow::Result;

const BINS: usize = 1 << 16;

/// Feeds every value to its argument, once per call.
pub type ValuePass<'a> = dyn FnMut(&mut dyn FnMut(f32)) -> Result<()> + 'a;

/// The key of `x` in `f32::total_cmp` order.
pub fn order_key(x: f32) -> u32 {
    let b = x.to_bits();
    if b >> 31 == 1 { !b } else { b | 0x8000_0000 }
}

/// The value of an [`order_key`].
pub fn from_order_key(k: u32) -> f32 {
    f32::from_bits(if k >> 31 == 1 { k & 0x7fff_ffff } else { !k })
}

/// Where rank `r` (0-based) falls in `hist`: the bin and its rank inside the bin.
fn locate(hist: &[u64], mut r: u64) -> (usize, u64) {
    for (bin, &c) in hist.iter().enumerate() {
        if r < c {
            return (bin, r);
        }
        r -= c;
    }
    unreachable!("rank within the counted values")
}

/// `values` is called to feed every value to its argument, once per pass (two passes); it must
/// feed the same values each time (their order does not matter). Equal bit for bit to
/// [`super::points::percentile`] on the same values; `None` when there are none.
pub fn streaming_percentile(values: &mut ValuePass, p: f64) -> Result<Option<f32>> {
    let mut high = vec![0u64; BINS];
    let mut n = 0u64;
    values(&mut |x| {
        high[(order_key(x) >> 16) as usize] += 1;
        n += 1;
    })?;
    if n == 0 {
        return Ok(None);
    }
    let pos = (p / 100.0).clamp(0.0, 1.0) * (n - 1) as f64;
    let lo = pos.floor() as u64;
    let frac = pos - lo as f64;
    let want_next = frac != 0.0 && lo + 1 < n;
    let (bin_a, rank_a) = locate(&high, lo);
    let (bin_b, rank_b) = if want_next {
        locate(&high, lo + 1)
    } else {
        (bin_a, rank_a)
    };
    let mut low_a = vec![0u64; BINS];
    let mut low_b = if bin_b != bin_a {
        vec![0u64; BINS]
    } else {
        Vec::new()
    };
    values(&mut |x| {
        let k = order_key(x);
        let bin = (k >> 16) as usize;
        if bin == bin_a {
            low_a[(k & 0xffff) as usize] += 1;
        } else if bin == bin_b {
            low_b[(k & 0xffff) as usize] += 1;
        }
    })?;
    let value = |bin: usize, low: &[u64], rank: u64| {
        let (l, _) = locate(low, rank);
        from_order_key(((bin as u32) << 16) | l as u32)
    };
    let a = value(bin_a, &low_a, rank_a);
    if !want_next {
        return Ok(Some(a));
    }
    let b = if bin_b == bin_a {
        value(bin_a, &low_a, rank_b)
    } else {
        value(bin_b, &low_b, rank_b)
    };
    Ok(Some((a as f64 + frac * (b as f64 - a as f64)) as f32))
}
