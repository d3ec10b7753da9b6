//! The pairwise best-swap local search, with the authors' exact semantics and arithmetic.
//!
//! Exactness: every quantity is formed with the same float64 operations in the same order as
//! `_utility_2opt_local_search`: `u_k(i)` starts as a left-to-right sum over the chunk's list
//! (numpy reduces the Fortran-ordered `U[:, C_k]` column by column), the gain is
//! `(row[a] + col[b]) − 2·U[F_a, G_b]`, the first maximum in row-major order wins, the swap
//! threshold is `> 1e-8`, and the update adds `U[:, g] − U[:, f]` (formed first, then added).
//!
//! Speed: a pair's block `U[F, G]` is gathered once into a dense |F|×|G| array, so each gain
//! matrix is a straight sweep; a swap patches one row and one column of it and the two `u_k` rows
//! in O(N). A pair whose two chunks have not changed since it was last exhausted cannot have a
//! gain now, so later passes skip it (exactly: it would find the same gains and stop again).
//!
//! When every sum the search forms is exact in float64 (δ of a symmetric float32 similarity
//! whose entries are all multiples of one small power of two: [`Score::sums_exact`]), the order
//! of the additions cannot change a single bit, and [`block_sums`] keeps only the sums
//! a pair reads, from its block, in O(|F| + |G|) per swap instead of O(N).

mod block_sums;

/// A score matrix the search maximises within chunks. `U` must have a zero diagonal.
pub trait Score {
    fn n(&self) -> usize;
    /// `U[i, j]`.
    fn at(&self, i: usize, j: usize) -> f64;
    /// `out[m] = U[i, cols[m]]`.
    fn gather(&self, i: usize, cols: &[u32], out: &mut [f64]);
    /// [`Score::gather`] for what may be a large share of row i's columns; `scratch` is the
    /// caller's, for a score that would rather form the whole row first.
    #[inline(always)]
    fn gather_many(&self, i: usize, cols: &[u32], out: &mut [f64], _scratch: &mut Vec<f64>) {
        self.gather(i, cols, out)
    }
    /// `out[m] = U[m, j]` for all m (column j).
    fn column(&self, j: usize, out: &mut [f64]);
    /// A lower bound on every entry of U (lets the search rule out a pair from its u_k alone).
    fn lower_bound(&self) -> f64;
    /// Whether every sum of up to `terms` entries of U, and every difference of two such sums,
    /// is exact in float64 whatever the order of the additions, and U is symmetric. Then the
    /// search may form the authors' `u_k` sums in any order and get the same bits.
    fn sums_exact(&self, _terms: usize) -> bool {
        false
    }
    /// The authors' update after f (in chunk 1) and g (in chunk 2) trade places:
    /// `u1 += U[:, g] − U[:, f]`, `u2 += U[:, f] − U[:, g]`. `buf` is scratch of length 2·N.
    #[inline(always)]
    fn swap_update(&self, g: usize, f: usize, u1: &mut [f64], u2: &mut [f64], buf: &mut [f64]) {
        let (colg, colf) = buf.split_at_mut(self.n());
        self.column(g, colg);
        self.column(f, colf);
        for (((a, b), &ug), &uf) in u1.iter_mut().zip(u2.iter_mut()).zip(&*colg).zip(&*colf) {
            *a += ug - uf;
            *b += uf - ug;
        }
    }
}

/// δ = 1 − max(s, 0) with a zero diagonal, computed from the float32 similarity on the fly
/// (exactly `1.0 - np.clip(sim, 0, None).astype(np.float64)`).
pub struct Dissimilarity<'a>(pub &'a super::Similarity);

#[inline(always)]
pub(crate) fn delta_of(s: f32) -> f64 {
    1.0 - (s.max(0.0) as f64)
}

impl Score for Dissimilarity<'_> {
    fn n(&self) -> usize {
        self.0.n()
    }
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f64 {
        if i == j {
            0.0
        } else {
            delta_of(self.0.get(i, j))
        }
    }
    #[inline(always)]
    fn gather(&self, i: usize, cols: &[u32], out: &mut [f64]) {
        let row = self.0.row(i);
        let out = &mut out[..cols.len()];
        assert!(cols.iter().all(|&c| (c as usize) < row.len()));
        #[cfg(target_arch = "x86_64")]
        if crate::ops::host::simd::features().avx512 {
            // SAFETY: the CPU has AVX-512F, every index is in the row, `out` is as long as `cols`.
            unsafe { gather_delta_avx512(row, cols, out) };
        } else {
            gather_delta(row, cols, out);
        }
        #[cfg(not(target_arch = "x86_64"))]
        gather_delta(row, cols, out);
        // The diagonal is rare in a gather (only when i is among cols); patch it afterwards.
        for (o, &c) in out.iter_mut().zip(cols) {
            if c as usize == i {
                *o = 0.0;
            }
        }
    }
    /// Many columns of one row: converting the whole row in one sequential, vectorised sweep
    /// and picking from the cache-resident result beats fetching scattered float32 entries of a
    /// row that is not in cache yet.
    #[inline(always)]
    fn gather_many(&self, i: usize, cols: &[u32], out: &mut [f64], scratch: &mut Vec<f64>) {
        let row = self.0.row(i);
        if cols.len() * DENSE_GATHER < row.len() {
            return self.gather(i, cols, out);
        }
        scratch.clear();
        scratch.extend(row.iter().map(|&s| delta_of(s)));
        scratch[i] = 0.0;
        for (o, &c) in out[..cols.len()].iter_mut().zip(cols) {
            *o = scratch[c as usize];
        }
    }
    fn lower_bound(&self) -> f64 {
        0.0
    }
    /// Every δ = 1 − max(s, 0) is a multiple of q, the unit in the last place of the smallest
    /// positive max(s, 0) (never above that of 1), and |δ| ≤ D = max(1, max s − 1). Every value
    /// the search forms (a sum of ≤ `terms` δ's, the difference of two, a gain) is then a
    /// multiple of q below (4·terms + 4)·D in magnitude: exact when that is under 2⁵³·q.
    fn sums_exact(&self, terms: usize) -> bool {
        if !self.0.is_symmetric() {
            return false;
        }
        let (min_pos, max) = self.0.value_range();
        let ulp_of_one = f32::EPSILON as f64;
        let q = if min_pos.is_finite() {
            f32_ulp(min_pos).min(ulp_of_one)
        } else {
            ulp_of_one
        };
        let d = (max as f64 - 1.0).max(1.0);
        (4.0 * terms as f64 + 4.0) * d <= q * (1u64 << 53) as f64
    }
    #[inline(always)]
    fn column(&self, j: usize, out: &mut [f64]) {
        for (o, &s) in out.iter_mut().zip(self.0.col(j)) {
            *o = delta_of(s);
        }
        out[j] = 0.0;
    }
    /// Fused: δ is formed from the float32 columns inside the update loop (no scratch rows), with
    /// the two diagonal entries (i = g, i = f) handled on their own so the values match exactly.
    #[inline(always)]
    fn swap_update(&self, g: usize, f: usize, u1: &mut [f64], u2: &mut [f64], _buf: &mut [f64]) {
        let (sg, sf) = (self.0.col(g), self.0.col(f));
        let run = |lo: usize, hi: usize, u1: &mut [f64], u2: &mut [f64]| {
            for i in lo..hi {
                let (ug, uf) = (delta_of(sg[i]), delta_of(sf[i]));
                u1[i] += ug - uf;
                u2[i] += uf - ug;
            }
        };
        let (a, b) = (g.min(f), g.max(f));
        run(0, a, u1, u2);
        run(a + 1, b, u1, u2);
        run(b + 1, sg.len(), u1, u2);
        for i in [a, b] {
            let ug = if i == g { 0.0 } else { delta_of(sg[i]) };
            let uf = if i == f { 0.0 } else { delta_of(sf[i]) };
            u1[i] += ug - uf;
            u2[i] += uf - ug;
        }
    }
}

/// A gather of at least one column in this many takes the whole row
/// ([`Score::gather_many`] of [`Dissimilarity`]).
const DENSE_GATHER: usize = 8;

/// The unit in the last place of a positive finite f32, as f64.
fn f32_ulp(x: f32) -> f64 {
    let e = ((x.to_bits() >> 23) & 0xff) as i32;
    // Subnormals (e = 0) share the spacing of the smallest normal binade.
    2f64.powi(e.max(1) - 127 - 23)
}

#[inline(always)]
fn gather_delta(row: &[f32], cols: &[u32], out: &mut [f64]) {
    for (o, &c) in out.iter_mut().zip(cols) {
        *o = delta_of(row[c as usize]);
    }
}

/// `out[m] = δ(row[cols[m]])` sixteen at a time: the compiler does not emit vector gathers for
/// this loop, and scalar loads leave the gather the slowest part of the search.
///
/// # Safety
/// The CPU must have AVX-512F, every `cols[m]` must index `row`, and `out` must be as long as
/// `cols`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gather_delta_avx512(row: &[f32], cols: &[u32], out: &mut [f64]) {
    use std::arch::x86_64::*;
    let zero = _mm512_setzero_ps();
    let one = _mm512_set1_pd(1.0);
    let full = cols.len() / 16 * 16;
    for m in (0..full).step_by(16) {
        // SAFETY: m + 16 ≤ cols.len() = out.len(), and every index is in the row (caller).
        unsafe {
            let idx = _mm512_loadu_si512(cols.as_ptr().add(m) as *const _);
            let v = _mm512_max_ps(
                _mm512_i32gather_ps::<4>(idx, row.as_ptr() as *const _),
                zero,
            );
            let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(v));
            let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(
                _mm512_castps_pd(v),
            )));
            _mm512_storeu_pd(out.as_mut_ptr().add(m), _mm512_sub_pd(one, lo));
            _mm512_storeu_pd(out.as_mut_ptr().add(m + 8), _mm512_sub_pd(one, hi));
        }
    }
    gather_delta(row, &cols[full..], &mut out[full..]);
}

/// A dense float64 score matrix (U′ = δ − εW of the refinement).
pub struct Dense {
    pub n: usize,
    pub u: Vec<f64>,
    /// Transpose, only when `u` is not exactly symmetric.
    pub ut: Option<Vec<f64>>,
}

impl Score for Dense {
    fn n(&self) -> usize {
        self.n
    }
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f64 {
        self.u[i * self.n + j]
    }
    #[inline(always)]
    fn gather(&self, i: usize, cols: &[u32], out: &mut [f64]) {
        let row = &self.u[i * self.n..(i + 1) * self.n];
        for (o, &c) in out.iter_mut().zip(cols) {
            *o = row[c as usize];
        }
    }
    fn lower_bound(&self) -> f64 {
        self.u.iter().copied().fold(0.0, f64::min)
    }
    #[inline(always)]
    fn column(&self, j: usize, out: &mut [f64]) {
        let src = match &self.ut {
            Some(t) => &t[j * self.n..(j + 1) * self.n],
            None => &self.u[j * self.n..(j + 1) * self.n],
        };
        out.copy_from_slice(src);
    }
}

/// What one search did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SearchStats {
    /// Swaps applied.
    pub swaps: usize,
    /// Outer passes run (the last one made no swap unless `iters` stopped it).
    pub passes: usize,
    /// The objective Σ_k Σ_{i<j∈C_k} U_ij after each pass (first entry: before the search).
    pub objective_per_pass: Vec<f64>,
}

/// Σ_k Σ_{i<j ∈ C_k} U_ij over anchor-free chunks.
pub fn objective<S: Score>(chunks: &[Vec<u32>], u: &S) -> f64 {
    let mut j = 0.0;
    for c in chunks {
        for a in 0..c.len() {
            for b in a + 1..c.len() {
                j += u.at(c[a] as usize, c[b] as usize);
            }
        }
    }
    j
}

/// `max_b (ra + cold[b]) − 2·block[b]`, the exact gain expression, with independent maxima
/// so the comparison chain does not serialise the sweep.
#[inline(always)]
fn row_max(ra: f64, cold: &[f64], block: &[f64]) -> f64 {
    // Eight lanes: one AVX-512 register. A maximum is exact, so the lanes' order is free.
    let mut m = [f64::NEG_INFINITY; 8];
    let (c8, b8) = (cold.chunks_exact(8), block.chunks_exact(8));
    let (cr, br) = (c8.remainder(), b8.remainder());
    for (c, b) in c8.zip(b8) {
        for l in 0..8 {
            let v = (ra + c[l]) - 2.0 * b[l];
            m[l] = if v > m[l] { v } else { m[l] };
        }
    }
    for (&c, &b) in cr.iter().zip(br) {
        let v = (ra + c) - 2.0 * b;
        m[0] = if v > m[0] { v } else { m[0] };
    }
    m.into_iter().fold(f64::NEG_INFINITY, f64::max)
}

/// The authors' pick: the first maximum gain `(rowd[a] + cold[b]) − 2·U[F_a, G_b]` in row-major
/// order, `row(a)` being `U[F_a, G]`, or `None` when it is not above the threshold.
#[inline(always)]
pub(super) fn best_swap<'a>(
    rowd: &[f64],
    cold: &[f64],
    row: impl Fn(usize) -> &'a [f64],
) -> Option<(usize, usize)> {
    let (mut best, mut ba) = (f64::NEG_INFINITY, 0usize);
    for (a, &ra) in rowd.iter().enumerate() {
        let m = row_max(ra, cold, row(a));
        if m > best {
            best = m;
            ba = a;
        }
    }
    if best.is_nan() || best <= SWAP_EPS {
        return None;
    }
    let ra = rowd[ba];
    let bb = cold
        .iter()
        .zip(row(ba))
        .position(|(&cb, &ub)| (ra + cb) - 2.0 * ub == best)
        .expect("the row maximum is attained in its row");
    Some((ba, bb))
}

/// Closes a pass: counts it, records J when asked, and says whether the search is over (the
/// pass made no swap).
pub(super) fn pass_ends_search<S: Score>(
    stats: &mut SearchStats,
    chunks: &[Vec<u32>],
    u: &S,
    track_objective: bool,
    improved: bool,
) -> bool {
    stats.passes += 1;
    if track_objective {
        stats.objective_per_pass.push(objective(chunks, u));
    }
    !improved
}

/// The swap threshold of the authors' code (`delta <= 1e-8` ends a pair).
pub const SWAP_EPS: f64 = 1e-8;

/// Runs the search in place on anchor-free chunks. `track_objective` records J after every pass
/// (an O(Σ|C_k|²) recount per pass, for tests and reports).
///
/// The body is compiled for AVX-512 and AVX2 as well and picked at run time: the gathers, the
/// δ conversions and the swap updates vectorise only with those instructions. The float64
/// operations are the same in every build (Rust never contracts a·b + c into an FMA), so the
/// swaps are too.
pub fn local_search<S: Score>(
    chunks: &mut [Vec<u32>],
    u: &S,
    iters: usize,
    track_objective: bool,
) -> SearchStats {
    local_search_with(chunks, u, iters, track_objective, Sums::Auto)
}

/// How the search keeps the chunk sums `u_k(i)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sums {
    /// From the pair blocks when [`Score::sums_exact`] allows, else as the authors do.
    Auto,
    /// As the authors do: all N of `u_k1` and `u_k2` after every swap.
    Tracked,
}

/// Whether [`local_search`] takes the block-sum route for these chunks.
pub fn block_sums_apply<S: Score>(chunks: &[Vec<u32>], u: &S) -> bool {
    u.sums_exact(chunks.iter().map(Vec::len).max().unwrap_or(0))
}

/// [`local_search`] with the bookkeeping chosen: both give the same bits wherever `Auto` takes
/// the block-sum route (the tests compare them).
pub fn local_search_with<S: Score>(
    chunks: &mut [Vec<u32>],
    u: &S,
    iters: usize,
    track_objective: bool,
    sums: Sums,
) -> SearchStats {
    let blocks = sums == Sums::Auto && block_sums_apply(chunks, u);
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx512vl,avx2")]
        unsafe fn avx512<S: Score>(
            c: &mut [Vec<u32>],
            u: &S,
            i: usize,
            t: bool,
            b: bool,
        ) -> SearchStats {
            search_body(c, u, i, t, b)
        }
        #[target_feature(enable = "avx2")]
        unsafe fn avx2<S: Score>(
            c: &mut [Vec<u32>],
            u: &S,
            i: usize,
            t: bool,
            b: bool,
        ) -> SearchStats {
            search_body(c, u, i, t, b)
        }
        let f = crate::ops::host::simd::features();
        if f.avx512 {
            // SAFETY: the CPU reports AVX-512F/VL.
            return unsafe { avx512(chunks, u, iters, track_objective, blocks) };
        }
        if f.avx2 {
            // SAFETY: the CPU reports AVX2.
            return unsafe { avx2(chunks, u, iters, track_objective, blocks) };
        }
    }
    search_body(chunks, u, iters, track_objective, blocks)
}

#[inline(always)]
fn search_body<S: Score>(
    chunks: &mut [Vec<u32>],
    u: &S,
    iters: usize,
    track_objective: bool,
    blocks: bool,
) -> SearchStats {
    let mut stats = SearchStats::default();
    if track_objective {
        stats.objective_per_pass.push(objective(chunks, u));
    }
    if iters == 0 || chunks.len() <= 1 {
        return stats;
    }
    if blocks {
        block_sums::run(chunks, u, iters, track_objective, &mut stats);
    } else {
        tracked_sums(chunks, u, iters, track_objective, &mut stats);
    }
    stats
}

/// The authors' bookkeeping: `u_k(i)` for every chunk and frame, both touched rows updated in
/// full after each swap.
#[inline(always)]
fn tracked_sums<S: Score>(
    chunks: &mut [Vec<u32>],
    u: &S,
    iters: usize,
    track_objective: bool,
    stats: &mut SearchStats,
) {
    let k = chunks.len();
    let n = u.n();
    let mut cu = vec![0f64; k * n];
    let mut colbuf = vec![0f64; n];
    for (ki, c) in chunks.iter().enumerate() {
        let row = &mut cu[ki * n..(ki + 1) * n];
        for &j in c {
            u.column(j as usize, &mut colbuf);
            for (r, &v) in row.iter_mut().zip(&colbuf) {
                *r += v;
            }
        }
    }
    let mut scratch = vec![0f64; 2 * n];
    let mut block: Vec<f64> = Vec::new();
    let mut rowd: Vec<f64> = Vec::new();
    let mut cold: Vec<f64> = Vec::new();
    // A pair's gains depend only on the two chunks' memberships (u_k changes only when chunk k
    // swaps), so a pair that ended without a gain stays without one until either chunk changes:
    // skipping it is exact. `version[k]` counts chunk k's swaps; `settled` holds the versions at
    // which a pair was last found exhausted.
    let mut version = vec![0u64; k];
    let u_lo = u.lower_bound();
    let mut settled = vec![u64::MAX; k * k * 2];

    for _pass in 0..iters {
        let mut improved = false;
        for k1 in 0..k.saturating_sub(1) {
            for k2 in k1 + 1..k {
                let key = (k1 * k + k2) * 2;
                if settled[key] == version[k1] && settled[key + 1] == version[k2] {
                    continue;
                }
                let (fl, gl) = (chunks[k1].len(), chunks[k2].len());
                if fl == 0 || gl == 0 {
                    continue;
                }
                // Every gain is fl(fl(row[a] + col[b]) − 2·U) ≤ fl(fl(max row + max col) − 2·U_lo)
                // (rounding is monotone), so when that bound is ≤ 1e-8 the pair would stop at
                // once: the same decision, without gathering its block.
                {
                    let (c1, c2) = (&cu[k1 * n..(k1 + 1) * n], &cu[k2 * n..(k2 + 1) * n]);
                    let mr = chunks[k1]
                        .iter()
                        .map(|&f| c2[f as usize] - c1[f as usize])
                        .fold(f64::NEG_INFINITY, f64::max);
                    let mc = chunks[k2]
                        .iter()
                        .map(|&g| c1[g as usize] - c2[g as usize])
                        .fold(f64::NEG_INFINITY, f64::max);
                    if (mr + mc) - 2.0 * u_lo <= SWAP_EPS {
                        settled[key] = version[k1];
                        settled[key + 1] = version[k2];
                        continue;
                    }
                }
                block.resize(fl * gl, 0.0);
                for a in 0..fl {
                    u.gather(
                        chunks[k1][a] as usize,
                        &chunks[k2],
                        &mut block[a * gl..(a + 1) * gl],
                    );
                }
                loop {
                    let (c1, c2) = (&cu[k1 * n..(k1 + 1) * n], &cu[k2 * n..(k2 + 1) * n]);
                    rowd.clear();
                    rowd.extend(chunks[k1].iter().map(|&f| c2[f as usize] - c1[f as usize]));
                    cold.clear();
                    cold.extend(chunks[k2].iter().map(|&g| c1[g as usize] - c2[g as usize]));
                    let Some((ba, bb)) = best_swap(&rowd, &cold, |a| &block[a * gl..(a + 1) * gl])
                    else {
                        settled[key] = version[k1];
                        settled[key + 1] = version[k2];
                        break;
                    };
                    let f = chunks[k1][ba];
                    let g = chunks[k2][bb];
                    chunks[k1][ba] = g;
                    chunks[k2][bb] = f;
                    let (lo, hi) = cu.split_at_mut(k2 * n);
                    let (c1, c2) = (&mut lo[k1 * n..(k1 + 1) * n], &mut hi[..n]);
                    u.swap_update(g as usize, f as usize, c1, c2, &mut scratch);
                    for a in 0..fl {
                        block[a * gl + bb] = u.at(chunks[k1][a] as usize, f as usize);
                    }
                    u.gather(g as usize, &chunks[k2], &mut block[ba * gl..(ba + 1) * gl]);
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
