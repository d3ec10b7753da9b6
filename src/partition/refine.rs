//! Soft pose propagation, spatial weights and the combined score of the re-chunking.

use super::search::{Dense, delta_of};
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
/// for an even count), by selection rather than a sort; floored at 1e-8; 1 when N < 2.
pub fn median_distance(p: &[[f64; 3]]) -> f64 {
    let n = p.len();
    let m = n * n.saturating_sub(1) / 2;
    if m == 0 {
        return 1.0;
    }
    let mut d = Vec::with_capacity(m);
    for i in 0..n {
        for j in i + 1..n {
            d.push(dist(&p[i], &p[j]));
        }
    }
    let mid = m / 2;
    let (_, &mut hi, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    let tau = if m % 2 == 1 {
        hi
    } else {
        // The lower middle is the largest of the part below `mid`.
        let lo = d[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo + hi) / 2.0
    };
    tau.max(1e-8)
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
