//! The swap search with the chunk sums taken from the pair blocks: the same swaps as the
//! authors' bookkeeping wherever [`Score::sums_exact`] holds, without its O(N) work per swap.
//!
//! A pair (k1, k2) reads `u_k1` and `u_k2` only at its own frames F = C_k1 and G = C_k2. Two of
//! those four sums are the row and column sums of the block `U[F, G]` it gathers anyway
//! (`u_k2(f) = Σ_b U[f, G_b]`, and by symmetry `u_k1(g) = Σ_a U[F_a, g]`); the other two, a
//! chunk's sums at its own frames, are kept per chunk. A swap changes one row and one column of
//! the block, so all four move in O(|F| + |G|). Because every such sum is exact in float64
//! (the caller checked), the different order of additions gives the same bits as the authors'
//! left-to-right sums and running updates, and so the same gains, swaps and results.
//!
//! The blocks of chunk k1's row of pairs are one slab `U[C_k1, C_k1+1 ∪ … ∪ C_K−1]`, filled one
//! score row at a time: each row of U is then read once while in cache, where pair-by-pair
//! gathers would return to the same |C_k1| rows for every pair.

use super::{Score, SearchStats, best_swap, pass_ends_search};

/// Runs up to `iters` passes on anchor-free chunks (at least two), recording into `stats`.
#[inline(always)]
pub(super) fn run<S: Score>(
    chunks: &mut [Vec<u32>],
    u: &S,
    iters: usize,
    track_objective: bool,
    stats: &mut SearchStats,
) {
    let k = chunks.len();
    let mut scratch: Vec<f64> = Vec::new();
    // own[k][a] = u_k(C_k[a]), in the chunk's list order.
    let mut own: Vec<Vec<f64>> = chunks
        .iter()
        .map(|c| {
            c.iter()
                .map(|&f| {
                    scratch.resize(c.len(), 0.0);
                    u.gather(f as usize, c, &mut scratch);
                    exact_sum(&scratch)
                })
                .collect()
        })
        .collect();
    let mut slab: Vec<f64> = Vec::new();
    let mut wide: Vec<f64> = Vec::new();
    let mut cols: Vec<u32> = Vec::new();
    let mut off = vec![0usize; k];
    let mut newcol: Vec<f64> = Vec::new();
    let (mut x, mut y) = (Vec::new(), Vec::new());
    let (mut rowd, mut cold) = (Vec::new(), Vec::new());
    // As in the tracked search: a pair found exhausted stays so until one of its chunks swaps.
    let mut version = vec![0u64; k];
    let mut settled = vec![u64::MAX; k * k * 2];

    for _pass in 0..iters {
        let mut improved = false;
        for k1 in 0..k - 1 {
            // The slab is filled at the first pair of the row that needs a block: a chunk after
            // k1 changes only in its own pair with k1, so until then every list is current.
            let mut slab_filled = false;
            for k2 in k1 + 1..k {
                let key = (k1 * k + k2) * 2;
                if settled[key] == version[k1] && settled[key + 1] == version[k2] {
                    continue;
                }
                let (fl, gl) = (chunks[k1].len(), chunks[k2].len());
                if fl == 0 || gl == 0 {
                    continue;
                }
                if !slab_filled {
                    slab_filled = true;
                    cols.clear();
                    for kk in k2..k {
                        off[kk] = cols.len();
                        cols.extend_from_slice(&chunks[kk]);
                    }
                    let w = cols.len();
                    slab.resize(fl * w, 0.0);
                    for (row, &f) in slab.chunks_exact_mut(w).zip(&chunks[k1]) {
                        u.gather_many(f as usize, &cols, row, &mut wide);
                    }
                }
                let w = cols.len();
                let o = off[k2];
                let seg = |a: usize| a * w + o..a * w + o + gl;
                // x[a] = u_k2(F_a), y[b] = u_k1(G_b).
                x.clear();
                y.clear();
                y.resize(gl, 0.0);
                for a in 0..fl {
                    let r = &slab[seg(a)];
                    x.push(exact_sum(r));
                    for (yb, &v) in y.iter_mut().zip(r) {
                        *yb += v;
                    }
                }
                let (lo, hi) = own.split_at_mut(k2);
                let (own1, own2) = (&mut lo[k1], &mut hi[0]);
                loop {
                    rowd.clear();
                    rowd.extend(x.iter().zip(own1.iter()).map(|(&xa, &oa)| xa - oa));
                    cold.clear();
                    cold.extend(y.iter().zip(own2.iter()).map(|(&yb, &ob)| yb - ob));
                    let Some((ba, bb)) = best_swap(&rowd, &cold, |a| &slab[seg(a)]) else {
                        settled[key] = version[k1];
                        settled[key + 1] = version[k2];
                        break;
                    };
                    let (f, g) = (chunks[k1][ba], chunks[k2][bb]);
                    let ufg = slab[ba * w + o + bb];
                    chunks[k1][ba] = g;
                    chunks[k2][bb] = f;
                    cols[o + bb] = f;
                    // Column bb: U[F_a, g] becomes U[F'_a, f] (U[f, F'_a] by symmetry: one row).
                    newcol.resize(fl, 0.0);
                    u.gather(f as usize, &chunks[k1], &mut newcol);
                    for (a, &new) in newcol.iter().enumerate() {
                        let old = std::mem::replace(&mut slab[a * w + o + bb], new);
                        if a != ba {
                            x[a] += new - old;
                            own1[a] += old - new;
                        }
                    }
                    // g's sum over its new chunk is f's column without f; f's over its new
                    // chunk is f's row without g.
                    own1[ba] = y[bb] - ufg;
                    own2[bb] = x[ba] - ufg;
                    y[bb] = exact_sum(&newcol);
                    // Row ba: U[f, G_b] becomes U[g, G'_b], here and in every later block.
                    scratch.clear();
                    scratch.extend_from_slice(&slab[seg(ba)]);
                    u.gather_many(
                        g as usize,
                        &cols[o..],
                        &mut slab[ba * w + o..(ba + 1) * w],
                        &mut wide,
                    );
                    let newrow = &slab[seg(ba)];
                    for (b, (&old, &new)) in scratch.iter().zip(newrow).enumerate() {
                        if b != bb {
                            y[b] += new - old;
                            own2[b] += old - new;
                        }
                    }
                    x[ba] = exact_sum(newrow);
                    version[k1] += 1;
                    version[k2] += 1;
                    stats.swaps += 1;
                    improved = true;
                }
            }
        }
        if pass_ends_search(stats, chunks, u, track_objective, improved) {
            break;
        }
    }
}

/// A sum in eight independent lanes (it vectorises): only for values whose sums are exact.
#[inline(always)]
fn exact_sum(v: &[f64]) -> f64 {
    let mut lanes = [0f64; 8];
    let c8 = v.chunks_exact(8);
    let rest: f64 = c8.remainder().iter().sum();
    for c in c8 {
        for l in 0..8 {
            lanes[l] += c[l];
        }
    }
    lanes.iter().sum::<f64>() + rest
}
