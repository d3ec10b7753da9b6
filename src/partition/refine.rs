//! Soft pose propagation, spatial weights and the combined score of the re-chunking.

use super::search::{Dense, Score, delta_of};
use super::{PartitionError, Similarity};

/// Pseudo camera centres for all N frames: chunk 0's frames keep their own centre; every other
/// frame gets `Σ_a softmax_a(s_ta / γ) p_a` over chunk 0's list (anchor included).
///
/// The softmax is evaluated as numpy evaluates it on the float32 similarity: `s / float32(γ)`,
/// the row maximum subtracted, `exp`, a left-to-right float32 normaliser in chunk-0 order, then
/// float64 weights times float64 positions.
pub fn pseudo_positions(
    sim: &Similarity,
    chunk0: &[usize],
    positions0: &[[f64; 3]],
    gamma: f64,
) -> Result<Vec<[f64; 3]>, PartitionError> {
    let n = sim.n();
    if chunk0.len() != positions0.len() {
        return Err(PartitionError::Input(format!(
            "chunk 0 has {} frames but {} positions were given",
            chunk0.len(),
            positions0.len()
        )));
    }
    if chunk0.is_empty() {
        return Err(PartitionError::Input("chunk 0 is empty".into()));
    }
    if let Some(p) = positions0
        .iter()
        .position(|p| p.iter().any(|v| !v.is_finite()))
    {
        return Err(PartitionError::Input(format!(
            "the position of chunk 0's frame {} is not finite",
            chunk0[p]
        )));
    }
    if gamma.is_nan() || gamma <= 0.0 {
        return Err(PartitionError::Input(format!(
            "gamma must be > 0, got {gamma}"
        )));
    }
    let mut out = vec![[0f64; 3]; n];
    let mut in0 = vec![false; n];
    for (&f, p) in chunk0.iter().zip(positions0) {
        if f >= n {
            return Err(PartitionError::Input(format!(
                "chunk 0 has frame {f} ≥ N = {n}"
            )));
        }
        out[f] = *p;
        in0[f] = true;
    }
    let g32 = gamma as f32;
    let mut w = vec![0f32; chunk0.len()];
    for t in 0..n {
        if in0[t] {
            continue;
        }
        let row = sim.row(t);
        let mut m = f32::NEG_INFINITY;
        for (wj, &a) in w.iter_mut().zip(chunk0) {
            *wj = row[a] / g32;
            m = m.max(*wj);
        }
        let mut sum = 0f32;
        for wj in w.iter_mut() {
            *wj = (*wj - m).exp();
            sum += *wj;
        }
        let mut p = [0f64; 3];
        for (&wj, pa) in w.iter().zip(positions0) {
            let wn = (wj / sum) as f64;
            for (pc, &ac) in p.iter_mut().zip(pa) {
                *pc += wn * ac;
            }
        }
        out[t] = p;
    }
    Ok(out)
}

#[inline(always)]
fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    ((dx * dx + dy * dy) + dz * dz).sqrt()
}

/// τ = the median of ‖p_i − p_j‖ over i < j (numpy's median: the mean of the two middle values
/// for an even count), floored at 1e-8; 1 when N < 2.
///
/// The N(N − 1)/2 distances are not held (400 MB at N = 10,000): they are recomputed in a few
/// passes that narrow each middle rank down to its exact value ([`pair_order_stats`]).
pub fn median_distance(p: &[[f64; 3]]) -> f64 {
    let n = p.len();
    let m = (n * n.saturating_sub(1) / 2) as u64;
    if m == 0 {
        return 1.0;
    }
    let mid = m / 2;
    let ranks = if m % 2 == 1 {
        vec![mid]
    } else {
        vec![mid - 1, mid]
    };
    let v = pair_order_stats(p, &ranks);
    let tau = if m % 2 == 1 {
        v[0]
    } else {
        (v[0] + v[1]) / 2.0
    };
    tau.max(1e-8)
}

/// Candidates a selection keeps in memory once a rank's prefix narrows to at most this many
/// distances (64 MB of keys: every distance up to N = 4,096); above it, the next 16 key bits
/// are counted instead.
const COLLECT_AT_MOST: u64 = 1 << 23;

/// The key of `x` in `f64::total_cmp` order.
#[inline(always)]
fn order_key(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | (1 << 63) }
}

#[inline(always)]
fn from_order_key(k: u64) -> f64 {
    f64::from_bits(if k >> 63 == 1 { k & !(1 << 63) } else { !k })
}

/// The values at the given 0-based ranks (in `f64::total_cmp` order) of the distances
/// `‖p_i − p_j‖`, i < j, without holding them: each pass recomputes every distance and, per
/// rank, either counts the next 16 bits of the keys that share the rank's known prefix or, once
/// at most [`COLLECT_AT_MOST`] keys share it, keeps those and selects among them. At most four
/// counting passes and one collecting pass; the answer is the exact order statistic.
pub fn pair_order_stats(p: &[[f64; 3]], ranks: &[u64]) -> Vec<f64> {
    pair_order_stats_collecting(p, ranks, COLLECT_AT_MOST)
}

/// [`pair_order_stats`], collecting once at most `collect_at_most` keys share a rank's prefix.
fn pair_order_stats_collecting(p: &[[f64; 3]], ranks: &[u64], collect_at_most: u64) -> Vec<f64> {
    let n = p.len();
    let total = (n * n.saturating_sub(1) / 2) as u64;
    assert!(ranks.iter().all(|&r| r < total), "rank out of range");
    struct Target {
        prefix: u64,
        bits: u32,
        rank: u64,
        count: u64,
        value: Option<f64>,
    }
    let mut targets: Vec<Target> = ranks
        .iter()
        .map(|&rank| Target {
            prefix: 0,
            bits: 0,
            rank,
            count: total,
            value: None,
        })
        .collect();
    let for_each_key = |f: &mut dyn FnMut(u64)| {
        for i in 0..n {
            for j in i + 1..n {
                f(order_key(dist(&p[i], &p[j])));
            }
        }
    };
    let matches = |t: &Target, k: u64| t.bits == 0 || k >> (64 - t.bits) == t.prefix;
    while targets.iter().any(|t| t.value.is_none()) {
        let collect: Vec<bool> = targets
            .iter()
            .map(|t| t.value.is_none() && t.count <= collect_at_most)
            .collect();
        // Ranks that share a prefix share one collection (both middle ranks, mostly).
        let shared: Vec<Option<usize>> = (0..targets.len())
            .map(|ti| {
                (0..ti).find(|&tj| {
                    collect[tj]
                        && collect[ti]
                        && targets[tj].bits == targets[ti].bits
                        && targets[tj].prefix == targets[ti].prefix
                })
            })
            .collect();
        let mut kept: Vec<Vec<u64>> = targets.iter().map(|_| Vec::new()).collect();
        let mut hist: Vec<Vec<u64>> = targets
            .iter()
            .zip(&collect)
            .map(|(t, &c)| {
                if t.value.is_none() && !c {
                    vec![0; 1 << 16]
                } else {
                    Vec::new()
                }
            })
            .collect();
        for_each_key(&mut |k| {
            for (ti, t) in targets.iter().enumerate() {
                if t.value.is_some() || shared[ti].is_some() || !matches(t, k) {
                    continue;
                }
                if collect[ti] {
                    kept[ti].push(k);
                } else {
                    hist[ti][((k >> (48 - t.bits)) & 0xffff) as usize] += 1;
                }
            }
        });
        for (ti, t) in targets.iter_mut().enumerate() {
            if t.value.is_some() {
                continue;
            }
            if collect[ti] {
                let keys = &mut kept[shared[ti].unwrap_or(ti)];
                let r = t.rank as usize;
                let (_, &mut k, _) = keys.select_nth_unstable(r);
                t.value = Some(from_order_key(k));
                continue;
            }
            let mut r = t.rank;
            let (bin, c) = hist[ti]
                .iter()
                .enumerate()
                .find_map(|(bin, &c)| {
                    if r < c {
                        Some((bin, c))
                    } else {
                        r -= c;
                        None
                    }
                })
                .expect("the rank lies among the counted distances");
            t.prefix = (t.prefix << 16) | bin as u64;
            t.bits += 16;
            t.rank = r;
            t.count = c;
            if t.bits == 64 {
                t.value = Some(from_order_key(t.prefix));
            }
        }
    }
    targets.into_iter().map(|t| t.value.unwrap()).collect()
}

/// `W_ij = exp(−‖p_i − p_j‖ / τ)`, zero diagonal.
#[inline]
pub fn pose_weight(p: &[[f64; 3]], i: usize, j: usize, tau: f64) -> f64 {
    if i == j {
        0.0
    } else {
        (-dist(&p[i], &p[j]) / tau).exp()
    }
}

/// U′ = δ − ε·W formed entry by entry where the search reads it, from the float32 similarity
/// and the pseudo positions: the same bits as [`combined_score`]'s dense matrix without its
/// 8·N² bytes (800 MB at N = 10,000).
pub struct Combined<'a> {
    pub sim: &'a Similarity,
    pub p: &'a [[f64; 3]],
    pub tau: f64,
    pub epsilon: f64,
}

impl Combined<'_> {
    /// U′[i, j] for i ≠ j, exactly as [`combined_score`] forms it; `s` is `sim[i, j]`.
    #[inline(always)]
    fn entry(&self, s: f32, i: usize, j: usize) -> f64 {
        delta_of(s) - self.epsilon * (-dist(&self.p[i], &self.p[j]) / self.tau).exp()
    }
}

impl Score for Combined<'_> {
    fn n(&self) -> usize {
        self.sim.n()
    }
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f64 {
        if i == j {
            0.0
        } else {
            self.entry(self.sim.get(i, j), i, j)
        }
    }
    #[inline(always)]
    fn gather(&self, i: usize, cols: &[u32], out: &mut [f64]) {
        let row = self.sim.row(i);
        for (o, &c) in out.iter_mut().zip(cols) {
            let j = c as usize;
            *o = if j == i {
                0.0
            } else {
                self.entry(row[j], i, j)
            };
        }
    }
    /// Every δ is at least δ(max s) and every ε·W at most ε (W ≤ 1); rounding is monotone, so
    /// every entry as formed is at least δ(max s) − ε as formed. Any lower bound keeps the
    /// search's decisions; a tight one lets it skip more pairs.
    fn lower_bound(&self) -> f64 {
        let (_, max) = self.sim.value_range();
        (delta_of(max) - self.epsilon).min(0.0)
    }
    #[inline(always)]
    fn column(&self, j: usize, out: &mut [f64]) {
        for (i, (o, &s)) in out.iter_mut().zip(self.sim.col(j)).enumerate() {
            *o = if i == j { 0.0 } else { self.entry(s, i, j) };
        }
    }
}

/// U′ = δ − ε·W as a dense float64 matrix (zero diagonal).
pub fn combined_score(sim: &Similarity, p: &[[f64; 3]], tau: f64, epsilon: f64) -> Dense {
    let n = sim.n();
    let mut u = vec![0f64; n * n];
    for i in 0..n {
        let row = sim.row(i);
        let out = &mut u[i * n..(i + 1) * n];
        for j in 0..n {
            if j != i {
                out[j] = delta_of(row[j]) - epsilon * (-dist(&p[i], &p[j]) / tau).exp();
            }
        }
    }
    let ut = (!sim.is_symmetric()).then(|| {
        let mut t = vec![0f64; n * n];
        for i in 0..n {
            for j in 0..n {
                t[j * n + i] = u[i * n + j];
            }
        }
        t
    });
    Dense { n, u, ut }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::partition::{Descriptors, search};

    /// numpy's median of the upper-triangle distances, from every distance held and sorted.
    fn median_sorted(p: &[[f64; 3]]) -> f64 {
        let mut d = Vec::new();
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                d.push(dist(&p[i], &p[j]));
            }
        }
        if d.is_empty() {
            return 1.0;
        }
        d.sort_by(f64::total_cmp);
        let m = d.len();
        let t = if m % 2 == 1 {
            d[m / 2]
        } else {
            (d[m / 2 - 1] + d[m / 2]) / 2.0
        };
        t.max(1e-8)
    }

    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn median_distance_equals_the_sorted_median() {
        for (n, dup) in [
            (0usize, 1usize),
            (1, 1),
            (2, 1),
            (3, 1),
            (4, 2),
            (7, 1),
            (64, 3),
            (301, 1),
        ] {
            let mut r = lcg(n as u64);
            let distinct: Vec<[f64; 3]> = (0..n.div_ceil(dup))
                .map(|_| [r() * 4.0 - 2.0, r() * 1e-3, r() * 100.0])
                .collect();
            // Repeated positions give runs of equal distances (zeros among them).
            let p: Vec<[f64; 3]> = (0..n).map(|i| distinct[i / dup]).collect();
            assert_eq!(
                median_distance(&p).to_bits(),
                median_sorted(&p).to_bits(),
                "n = {n}, dup = {dup}"
            );
        }
        // Every distance equal: the prefix never narrows below the whole set.
        let same = vec![[1.5, -2.0, 0.25]; 40];
        assert_eq!(median_distance(&same), 1e-8);
    }

    #[test]
    fn order_stats_count_past_the_collect_limit() {
        // 1,600 points: 1,279,200 distances; points on a few spots make whole bins of equal
        // keys.
        let n = 1600;
        let mut r = lcg(7);
        let spots: Vec<[f64; 3]> = (0..5).map(|_| [r(), r(), r()]).collect();
        let p: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                if i % 3 == 0 {
                    spots[i % 5]
                } else {
                    [r(), r(), r()]
                }
            })
            .collect();
        let mut d = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                d.push(dist(&p[i], &p[j]));
            }
        }
        d.sort_by(f64::total_cmp);
        let m = d.len() as u64;
        let ranks = [0, 1, m / 3, m / 2 - 1, m / 2, m - 1];
        // No collection (every key counted to its last bit), a collection after one or two
        // counting passes, and the whole set collected at once.
        for limit in [0, 1 << 10, 1 << 16, COLLECT_AT_MOST] {
            let got = pair_order_stats_collecting(&p, &ranks, limit);
            for (&rank, g) in ranks.iter().zip(got) {
                assert_eq!(
                    g.to_bits(),
                    d[rank as usize].to_bits(),
                    "rank {rank}, limit {limit}"
                );
            }
        }
        assert_eq!(median_distance(&p).to_bits(), median_sorted(&p).to_bits());
    }

    #[test]
    fn combined_score_on_the_fly_equals_the_dense_matrix() {
        let (n, d) = (97, 16);
        let mut r = lcg(3);
        let raw: Vec<f32> = (0..n * d).map(|_| (r() * 2.0 - 0.6) as f32).collect();
        let sym = Similarity::from_descriptors(Descriptors::new(raw, n, d).unwrap());
        // A supplied matrix asymmetric in its last bits takes the transposed columns.
        let mut m = sym.matrix().to_vec();
        m[5 * n + 9] = f32::from_bits(m[5 * n + 9].to_bits() + 1);
        let asym = Similarity::from_matrix(m, n).unwrap();
        for sim in [&sym, &asym] {
            let p: Vec<[f64; 3]> = (0..n).map(|_| [r(), r() * 3.0, -r()]).collect();
            let tau = median_distance(&p);
            let dense = combined_score(sim, &p, tau, 0.005);
            let fly = Combined {
                sim,
                p: &p,
                tau,
                epsilon: 0.005,
            };
            let cols: Vec<u32> = (0..n as u32).rev().collect();
            let (mut a, mut b) = (vec![0f64; n], vec![0f64; n]);
            for i in 0..n {
                for j in 0..n {
                    assert_eq!(dense.at(i, j).to_bits(), fly.at(i, j).to_bits());
                }
                dense.gather(i, &cols, &mut a);
                fly.gather(i, &cols, &mut b);
                assert_eq!(a, b);
                dense.column(i, &mut a);
                fly.column(i, &mut b);
                assert_eq!(a, b);
            }
            assert!(fly.lower_bound() <= dense.lower_bound());
            // The same search on both gives the same chunks and the same objective.
            let start: Vec<Vec<u32>> = (0..4)
                .map(|k| (0..n as u32).filter(|f| f % 4 == k).collect())
                .collect();
            let (mut c1, mut c2) = (start.clone(), start);
            let s1 = search::local_search(&mut c1, &dense, 5, true);
            let s2 = search::local_search(&mut c2, &fly, 5, true);
            assert!(s1.swaps > 0);
            assert_eq!(c1, c2);
            assert_eq!(s1, s2);
        }
    }
}
