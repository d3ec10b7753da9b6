//! Initial splits, anchor insertion and the ablation baselines.

use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::{Rng, SeedableRng};

use super::{KRule, PartitionError, RngKind};

/// Number of chunks: the authors' `max(1, ⌊N/c⌋)` or the paper's `⌈N/c⌉`.
pub fn num_chunks(n: usize, chunk_size: usize, rule: KRule) -> usize {
    match rule {
        KRule::Floor => (n / chunk_size).max(1),
        KRule::Ceil => n.div_ceil(chunk_size).max(1),
    }
}

/// A seeded permutation of `0..n`.
pub fn permutation(n: usize, seed: u64, rng: RngKind) -> Result<Vec<usize>, PartitionError> {
    let mut p: Vec<usize> = (0..n).collect();
    match rng {
        RngKind::ChaCha => {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            for i in (1..n).rev() {
                let j = bounded(&mut r, i as u64) as usize;
                p.swap(i, j);
            }
        }
        RngKind::NumpyLegacy => {
            let seed = u32::try_from(seed).map_err(|_| {
                PartitionError::Input(format!(
                    "the numpy-compatible RNG takes seeds below 2^32, got {seed}"
                ))
            })?;
            let mut mt = Mt19937::new(seed);
            for i in (1..n).rev() {
                let j = mt.interval(i as u32) as usize;
                p.swap(i, j);
            }
        }
    }
    Ok(p)
}

/// Uniform in `[0, max]` by rejection (unbiased).
fn bounded(r: &mut ChaCha8Rng, max: u64) -> u64 {
    let range = max + 1;
    let zone = u64::MAX - (u64::MAX - range + 1) % range;
    loop {
        let v = r.next_u64();
        if v <= zone {
            return v % range;
        }
    }
}

/// NumPy's legacy `RandomState` generator: MT19937 with `init_genrand` seeding, and the masked
/// rejection `random_interval` its `shuffle` uses. Reproduces `RandomState(seed).permutation(n)`.
struct Mt19937 {
    mt: [u32; 624],
    idx: usize,
}

impl Mt19937 {
    fn new(seed: u32) -> Mt19937 {
        let mut mt = [0u32; 624];
        mt[0] = seed;
        for i in 1..624 {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Mt19937 { mt, idx: 624 }
    }

    fn next_u32(&mut self) -> u32 {
        if self.idx >= 624 {
            for i in 0..624 {
                let y = (self.mt[i] & 0x8000_0000) | (self.mt[(i + 1) % 624] & 0x7fff_ffff);
                let mut v = self.mt[(i + 397) % 624] ^ (y >> 1);
                if y & 1 == 1 {
                    v ^= 0x9908_b0df;
                }
                self.mt[i] = v;
            }
            self.idx = 0;
        }
        let mut y = self.mt[self.idx];
        self.idx += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^= y >> 18;
        y
    }

    fn interval(&mut self, max: u32) -> u32 {
        if max == 0 {
            return 0;
        }
        let mut mask = max;
        mask |= mask >> 1;
        mask |= mask >> 2;
        mask |= mask >> 4;
        mask |= mask >> 8;
        mask |= mask >> 16;
        loop {
            let v = self.next_u32() & mask;
            if v <= max {
                return v;
            }
        }
    }
}

/// Round-robin over `order` into `k` chunks (the authors' "append to the first smallest chunk").
pub fn round_robin(order: &[usize], k: usize) -> Vec<Vec<usize>> {
    let mut chunks = vec![Vec::new(); k];
    for (i, &f) in order.iter().enumerate() {
        chunks[i % k].push(f);
    }
    chunks
}

/// Balanced sizes of `n` frames in `k` chunks: the first `n mod k` get one more.
pub fn balanced_sizes(n: usize, k: usize) -> Vec<usize> {
    (0..k).map(|i| n / k + usize::from(i < n % k)).collect()
}

/// Contiguous runs of balanced sizes.
pub fn sequential(n: usize, k: usize) -> Vec<Vec<usize>> {
    let mut start = 0;
    balanced_sizes(n, k)
        .into_iter()
        .map(|s| {
            let c: Vec<usize> = (start..start + s).collect();
            start += s;
            c
        })
        .collect()
}

/// The authors' strided `step` split: the non-anchor frames in order, chunk b taking every K-th
/// one starting at the b-th.
pub fn strided(n: usize, k: usize, anchor: usize) -> Vec<Vec<usize>> {
    let order: Vec<usize> = (0..n).filter(|&f| f != anchor).collect();
    round_robin(&order, k)
}

/// Removes the anchor from every chunk (keeping the order of the rest).
pub fn strip_anchor(chunks: &[Vec<usize>], anchor: usize) -> Vec<Vec<u32>> {
    chunks
        .iter()
        .map(|c| {
            c.iter()
                .filter(|&&f| f != anchor)
                .map(|&f| f as u32)
                .collect()
        })
        .collect()
}

/// Puts the anchor at position 0 of every (anchor-free) chunk.
pub fn insert_anchor(chunks: &[Vec<u32>], anchor: usize) -> Vec<Vec<usize>> {
    chunks
        .iter()
        .map(|c| {
            let mut v = Vec::with_capacity(c.len() + 1);
            v.push(anchor);
            v.extend(c.iter().map(|&f| f as usize).filter(|&f| f != anchor));
            v
        })
        .collect()
}

/// Checks a caller-given split: frames in range, every frame but the anchor exactly once.
pub fn validate_split(
    chunks: &[Vec<usize>],
    n: usize,
    anchor: usize,
) -> Result<(), PartitionError> {
    if chunks.is_empty() {
        return Err(PartitionError::Input(
            "the initial split has no chunks".into(),
        ));
    }
    let mut seen = vec![0u32; n];
    for (k, c) in chunks.iter().enumerate() {
        for &f in c {
            if f >= n {
                return Err(PartitionError::Input(format!(
                    "initial split: chunk {k} has frame {f}, but there are only {n} frames"
                )));
            }
            if f != anchor {
                seen[f] += 1;
            }
        }
    }
    for (f, &c) in seen.iter().enumerate() {
        if f != anchor && c != 1 {
            return Err(PartitionError::Input(format!(
                "initial split: frame {f} appears {c} times (every frame but the anchor must appear exactly once)"
            )));
        }
    }
    Ok(())
}

/// Spherical k-means on L2-normalised descriptors (k-means++ seeding, Lloyd iterations on cosine
/// similarity), then a capacity-constrained assignment so chunks have balanced sizes: pairs
/// (frame, centre) are taken in decreasing similarity, each frame goes to the first centre that
/// still has room.
pub fn kmeans(desc: &super::Descriptors, k: usize, seed: u64) -> Vec<Vec<usize>> {
    let (n, d) = (desc.n, desc.d);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dot = |a: &[f32], b: &[f32]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(&x, &y)| x as f64 * y as f64)
            .sum::<f64>()
    };
    let uniform = |r: &mut ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    // k-means++ on the cosine distance 1 − s.
    let mut centres: Vec<Vec<f32>> = Vec::with_capacity(k);
    let first = bounded(&mut rng, n as u64 - 1) as usize;
    centres.push(desc.row(first).to_vec());
    let mut dmin: Vec<f64> = (0..n)
        .map(|i| (1.0 - dot(desc.row(i), &centres[0])).max(0.0))
        .collect();
    while centres.len() < k {
        let total: f64 = dmin.iter().map(|v| v * v).sum();
        let pick = if total <= 0.0 {
            bounded(&mut rng, n as u64 - 1) as usize
        } else {
            let mut t = uniform(&mut rng) * total;
            let mut p = n - 1;
            for (i, v) in dmin.iter().enumerate() {
                t -= v * v;
                if t <= 0.0 {
                    p = i;
                    break;
                }
            }
            p
        };
        centres.push(desc.row(pick).to_vec());
        let c = centres.last().unwrap();
        for (i, dm) in dmin.iter_mut().enumerate() {
            *dm = dm.min((1.0 - dot(desc.row(i), c)).max(0.0));
        }
    }
    let mut assign = vec![0usize; n];
    for _ in 0..10 {
        let mut changed = false;
        for (i, a) in assign.iter_mut().enumerate() {
            let x = desc.row(i);
            let best = (0..k)
                .map(|c| (c, dot(x, &centres[c])))
                .fold((0, f64::NEG_INFINITY), |b, v| if v.1 > b.1 { v } else { b })
                .0;
            if best != *a {
                *a = best;
                changed = true;
            }
        }
        let mut sums = vec![vec![0f64; d]; k];
        let mut counts = vec![0usize; k];
        for (i, &a) in assign.iter().enumerate() {
            counts[a] += 1;
            for (s, &v) in sums[a].iter_mut().zip(desc.row(i)) {
                *s += v as f64;
            }
        }
        for c in 0..k {
            if counts[c] == 0 {
                continue;
            }
            let norm = sums[c].iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            centres[c] = sums[c].iter().map(|v| (v / norm) as f32).collect();
        }
        if !changed {
            break;
        }
    }
    let mut pairs: Vec<(f64, usize, usize)> = Vec::with_capacity(n * k);
    for i in 0..n {
        for (c, centre) in centres.iter().enumerate() {
            pairs.push((dot(desc.row(i), centre), i, c));
        }
    }
    pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut room = balanced_sizes(n, k);
    let mut done = vec![false; n];
    let mut chunks = vec![Vec::new(); k];
    for (_, i, c) in pairs {
        if !done[i] && room[c] > 0 {
            done[i] = true;
            room[c] -= 1;
            chunks[c].push(i);
        }
    }
    for c in &mut chunks {
        c.sort_unstable();
    }
    chunks
}
