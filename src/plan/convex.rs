//! Stage 1: the approximate (convex) design over the candidate library.
//!
//! Find weights `w_i ≥ 0`, `Σ w_i = R` (the number of runs to plan), minimising the
//! criterion of `M(w) = M₀ + Σ w_i F_i`, with `M₀` the information already in hand and
//! `F_i` the information of candidate `i` ([`super::information`]).
//!
//! * **A- and c-optimal: a second-order-cone program solved by clarabel** (Sagnol 2011,
//!   with the prior term added). Factor `F_i = L_i L_iᵀ`, `M₀ = L₀ L₀ᵀ`; then
//!
//!   ```text
//!   min Σ_i t_i   s.t.  Σ_i L_i Z_i = K,   ‖Z_i‖_F² ≤ t_i w_i (i ≥ 1),  ‖Z_0‖_F² ≤ t_0,
//!                       Σ w_i = R,  w ≥ 0
//!   ```
//!
//!   whose optimum is `tr(Kᵀ M(w)⁻¹ K)`; each `‖Z‖² ≤ t w` is the rotated cone
//!   `‖(2Z, t − w)‖ ≤ t + w`. Coordinates are first scaled so that `M₀ + mean F_i` has a
//!   unit diagonal (the criterion is invariant once `K` is scaled with them).
//! * **D_s-optimal: the Fedorov–Wynn vertex-direction algorithm** (Frank–Wolfe on the
//!   simplex): clarabel's PSD cone needs its `sdp` feature and a BLAS/LAPACK this build
//!   does not have, so `ln det` is minimised by moving weight towards the candidate of
//!   steepest descent (or, Wynn's removal step, away from the supported one of steepest
//!   ascent, when that descends faster) with an exact line search, until the Frank–Wolfe gap (a bound on
//!   the distance to the optimum) is below [`FW_GAP`]. The same routine, run on A, is a
//!   cross-check of the cone program (the test `fedorov_wynn_agrees_with_the_cone_program`).

use super::criterion::{target_covariance, Criterion};
use crate::design::sqp::solve_conic;
use clarabel::algebra::CscMatrix;
use clarabel::solver::SupportedConeT;
use nalgebra::{DMatrix, SymmetricEigen};

/// Relative Frank–Wolfe gap at which the vertex-direction algorithm stops.
pub const FW_GAP: f64 = 1e-5;

/// Iteration cap of the vertex-direction algorithm.
pub const FW_MAX_ITER: usize = 2000;

/// The approximate design.
#[derive(Debug, Clone)]
pub struct Weights {
    /// Weight of each candidate (sums to the number of runs).
    pub w: Vec<f64>,
    /// Criterion at the weights.
    pub value: f64,
    /// How they were found (`clarabel SOCP` or `Fedorov-Wynn`).
    pub method: &'static str,
    /// Interior-point iterations or vertex-direction steps.
    pub iterations: u32,
}

/// The information of a design.
pub fn design_information(m0: &DMatrix<f64>, f: &[DMatrix<f64>], w: &[f64]) -> DMatrix<f64> {
    let mut m = m0.clone();
    for (fi, wi) in f.iter().zip(w) {
        if *wi != 0.0 {
            m += fi * *wi;
        }
    }
    m
}

/// Stage 1 for `criterion` (see the module docs): clarabel's cone program for A and c,
/// Fedorov–Wynn for D.
pub fn optimal_weights(
    criterion: Criterion,
    m0: &DMatrix<f64>,
    f: &[DMatrix<f64>],
    targets: &[usize],
    runs: f64,
) -> Result<Weights, String> {
    match criterion {
        Criterion::A | Criterion::C => socp_weights(m0, f, targets, runs),
        Criterion::D => Ok(fedorov_wynn(criterion, m0, f, targets, runs)),
    }
}

/// A matrix factor `L` (p × r) with `L Lᵀ = m` for a positive semi-definite `m`
/// (eigen-decomposition; directions below 1e-12 of the largest are dropped).
fn factor(m: &DMatrix<f64>) -> DMatrix<f64> {
    let eig = SymmetricEigen::new(m.clone());
    let lmax = eig.eigenvalues.iter().cloned().fold(0.0_f64, f64::max);
    let cols: Vec<usize> = (0..m.nrows())
        .filter(|&k| eig.eigenvalues[k] > 1e-12 * lmax && lmax > 0.0)
        .collect();
    DMatrix::from_fn(m.nrows(), cols.len(), |i, j| {
        eig.eigenvectors[(i, cols[j])] * eig.eigenvalues[cols[j]].sqrt()
    })
}

/// The A/c cone program of the module docs.
pub fn socp_weights(
    m0: &DMatrix<f64>,
    f: &[DMatrix<f64>],
    targets: &[usize],
    runs: f64,
) -> Result<Weights, String> {
    let p = m0.nrows();
    let n = f.len();
    let k = targets.len();
    // Scaling: unit diagonal of M₀ + mean F.
    let mut avg = m0.clone();
    for fi in f {
        avg += fi * (runs / n as f64);
    }
    let s: Vec<f64> = (0..p)
        .map(|i| {
            let d = avg[(i, i)];
            if d > 0.0 {
                1.0 / d.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let scale = |m: &DMatrix<f64>| DMatrix::from_fn(p, p, |i, j| m[(i, j)] * s[i] * s[j]);
    let mut ls = vec![factor(&scale(m0))];
    ls.extend(f.iter().map(|fi| factor(&scale(fi))));
    // Scaled K: K' = S K (columns e_t scaled by s_t).
    // Variables: w (n), t (n + 1), then Z_i (r_i × k, column-major) for i = 0..=n.
    let nw = n;
    let nt = n + 1;
    let mut zoff = vec![0usize; n + 1];
    let mut nz = 0;
    for (i, l) in ls.iter().enumerate() {
        zoff[i] = nw + nt + nz;
        nz += l.ncols() * k;
    }
    let nx = nw + nt + nz;
    let (mut ri, mut ci, mut vi) = (vec![], vec![], vec![]);
    let mut b = vec![];
    let mut cones = vec![];
    let mut row = 0usize;
    // Σ_i L_i Z_i = K' (p·k rows, column by column).
    for (col, &target) in targets.iter().enumerate() {
        for r in 0..p {
            for (i, l) in ls.iter().enumerate() {
                for c in 0..l.ncols() {
                    let v = l[(r, c)];
                    if v != 0.0 {
                        ri.push(row);
                        ci.push(zoff[i] + col * l.ncols() + c);
                        vi.push(v);
                    }
                }
            }
            b.push(if r == target { s[r] } else { 0.0 });
            row += 1;
        }
    }
    // Σ w = R.
    for i in 0..n {
        ri.push(row);
        ci.push(i);
        vi.push(1.0);
    }
    b.push(runs);
    row += 1;
    cones.push(SupportedConeT::ZeroConeT(p * k + 1));
    // w ≥ 0.
    for i in 0..n {
        ri.push(row + i);
        ci.push(i);
        vi.push(-1.0);
        b.push(0.0);
    }
    row += n;
    cones.push(SupportedConeT::NonnegativeConeT(n));
    // Rotated cones: s = (t + w, t − w, 2 vec Z) = b − A x.
    for (i, l) in ls.iter().enumerate() {
        let t = nw + i;
        // First row: t + w (prior: t + 1).
        ri.push(row);
        ci.push(t);
        vi.push(-1.0);
        if i == 0 {
            b.push(1.0);
        } else {
            ri.push(row);
            ci.push(i - 1);
            vi.push(-1.0);
            b.push(0.0);
        }
        // Second row: t − w (prior: t − 1).
        ri.push(row + 1);
        ci.push(t);
        vi.push(-1.0);
        if i == 0 {
            b.push(-1.0);
        } else {
            ri.push(row + 1);
            ci.push(i - 1);
            vi.push(1.0);
            b.push(0.0);
        }
        let dim = l.ncols() * k;
        for z in 0..dim {
            ri.push(row + 2 + z);
            ci.push(zoff[i] + z);
            vi.push(-2.0);
            b.push(0.0);
        }
        cones.push(SupportedConeT::SecondOrderConeT(dim + 2));
        row += dim + 2;
    }
    let a = CscMatrix::new_from_triplets(row, nx, ri, ci, vi);
    let pm = CscMatrix::new_from_triplets(nx, nx, vec![], vec![], vec![]);
    let mut q = vec![0.0; nx];
    for qi in q.iter_mut().skip(nw).take(nt) {
        *qi = 1.0;
    }
    let sol = solve_conic(&pm, &q, &a, &b, &cones, 300)?;
    let mut w: Vec<f64> = sol.x[..n].iter().map(|v| v.max(0.0)).collect();
    let sum: f64 = w.iter().sum();
    if sum > 0.0 {
        w.iter_mut().for_each(|v| *v *= runs / sum);
    }
    let value = Criterion::A.value(&design_information(m0, f, &w), targets);
    Ok(Weights {
        w,
        value,
        method: "clarabel SOCP",
        iterations: sol.iterations,
    })
}

/// The directional derivative of the criterion at `m` towards adding information `fi`,
/// per unit weight: `−tr(G Kᵀ M⁻¹ F_i M⁻¹ K)` with `G = I` (A, c) or `(Kᵀ M⁻¹ K)⁻¹` (D).
fn derivative(minv_k: &DMatrix<f64>, g: &DMatrix<f64>, fi: &DMatrix<f64>) -> f64 {
    let x = minv_k.transpose() * fi * minv_k;
    -(g * x).trace()
}

/// The Fedorov–Wynn vertex-direction algorithm for any criterion (module docs).
pub fn fedorov_wynn(
    criterion: Criterion,
    m0: &DMatrix<f64>,
    f: &[DMatrix<f64>],
    targets: &[usize],
    runs: f64,
) -> Weights {
    let n = f.len();
    let p = m0.nrows();
    let kmat = DMatrix::from_fn(
        p,
        targets.len(),
        |i, j| if i == targets[j] { 1.0 } else { 0.0 },
    );
    let mut w = vec![runs / n as f64; n];
    let value = |w: &[f64]| criterion.value(&design_information(m0, f, w), targets);
    let mut v = value(&w);
    let mut iterations = 0;
    for it in 0..FW_MAX_ITER {
        iterations = it as u32 + 1;
        let m = design_information(m0, f, &w);
        let minv = super::criterion::pseudo_inverse(&m);
        let minv_k = &minv * &kmat;
        let kmk = target_covariance(&m, targets);
        let g = match criterion {
            Criterion::D => super::criterion::pseudo_inverse(&kmk),
            _ => DMatrix::identity(targets.len(), targets.len()),
        };
        let d: Vec<f64> = f.iter().map(|fi| derivative(&minv_k, &g, fi)).collect();
        let (best, dbest) =
            d.iter().enumerate().fold(
                (0, f64::INFINITY),
                |acc, (i, &x)| if x < acc.1 { (i, x) } else { acc },
            );
        // Frank–Wolfe gap: Σ w_i d_i − R d_best ≥ criterion − optimum (convexity).
        let gap: f64 = w.iter().zip(&d).map(|(a, b)| a * b).sum::<f64>() - runs * dbest;
        if gap <= FW_GAP * v.abs().max(1e-300) || !gap.is_finite() {
            break;
        }
        // Wynn's removal step (an "away" step): take weight from the supported candidate
        // of steepest ascent when that descends faster than adding the best one; it
        // removes weight that an earlier step put on a poor candidate, which plain
        // vertex steps only dilute.
        let (away, daway) = d.iter().enumerate().filter(|(i, _)| w[*i] > 0.0).fold(
            (best, f64::NEG_INFINITY),
            |acc, (i, &x)| if x > acc.1 { (i, x) } else { acc },
        );
        let wd: f64 = w.iter().zip(&d).map(|(a, b)| a * b).sum();
        let use_away = away != best && wd - runs * daway < runs * dbest - wd && w[away] < runs;
        let (a_max, dir): (f64, Vec<f64>) = if use_away {
            let mut dir = w.clone();
            dir[away] -= runs;
            (w[away] / (runs - w[away]), dir)
        } else {
            let mut dir: Vec<f64> = w.iter().map(|x| -x).collect();
            dir[best] += runs;
            (1.0, dir)
        };
        // Exact line search on α ∈ [0, α_max] for w ← w + α dir (golden section).
        let mix = |a: f64| -> Vec<f64> {
            w.iter()
                .zip(&dir)
                .map(|(wi, di)| (wi + a * di).max(0.0))
                .collect()
        };
        let (mut lo, mut hi) = (0.0_f64, a_max);
        let phi = 0.5 * (5f64.sqrt() - 1.0);
        let mut x1 = hi - phi * (hi - lo);
        let mut x2 = lo + phi * (hi - lo);
        let (mut f1, mut f2) = (value(&mix(x1)), value(&mix(x2)));
        for _ in 0..40 {
            if f1 <= f2 {
                hi = x2;
                x2 = x1;
                f2 = f1;
                x1 = hi - phi * (hi - lo);
                f1 = value(&mix(x1));
            } else {
                lo = x1;
                x1 = x2;
                f1 = f2;
                x2 = lo + phi * (hi - lo);
                f2 = value(&mix(x2));
            }
        }
        let a = if use_away && value(&mix(a_max)) <= f1.min(f2) {
            a_max
        } else {
            0.5 * (lo + hi)
        };
        let wn = mix(a);
        let vn = value(&wn);
        if vn >= v {
            break;
        }
        w = wn;
        v = vn;
    }
    Weights {
        w,
        value: v,
        method: "Fedorov-Wynn",
        iterations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small random-looking library on 3 parameters: rank-one informations.
    fn library() -> (DMatrix<f64>, Vec<DMatrix<f64>>) {
        let m0 = DMatrix::from_row_slice(3, 3, &[4.0, 0.5, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.01]);
        let dirs = [
            [1.0, 0.2, 0.0],
            [0.0, 1.0, 0.3],
            [0.1, 0.0, 1.0],
            [0.5, 0.5, 0.5],
            [0.0, 0.3, 2.0],
        ];
        let f = dirs
            .iter()
            .map(|d| {
                let v = nalgebra::DVector::from_row_slice(d);
                &v * v.transpose()
            })
            .collect();
        (m0, f)
    }

    #[test]
    fn fedorov_wynn_agrees_with_the_cone_program() {
        let (m0, f) = library();
        for targets in [vec![2], vec![1, 2], vec![0, 1, 2]] {
            let s = socp_weights(&m0, &f, &targets, 1.0).unwrap();
            let fw = fedorov_wynn(Criterion::A, &m0, &f, &targets, 1.0);
            assert!(
                (s.value - fw.value).abs() <= 1e-4 * s.value,
                "targets {targets:?}: SOCP {} vs Fedorov-Wynn {}",
                s.value,
                fw.value
            );
            assert!((s.w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            // No single candidate does better than the optimal mixture.
            for i in 0..f.len() {
                let mut w = vec![0.0; f.len()];
                w[i] = 1.0;
                let v = Criterion::A.value(&design_information(&m0, &f, &w), &targets);
                assert!(v >= s.value * (1.0 - 1e-6));
            }
        }
    }

    #[test]
    fn d_optimal_weights_beat_every_single_candidate() {
        let (m0, f) = library();
        let d = fedorov_wynn(Criterion::D, &m0, &f, &[0, 1, 2], 2.0);
        assert!((d.w.iter().sum::<f64>() - 2.0).abs() < 1e-9);
        for i in 0..f.len() {
            let mut w = vec![0.0; f.len()];
            w[i] = 2.0;
            let v = Criterion::D.value(&design_information(&m0, &f, &w), &[0, 1, 2]);
            assert!(v >= d.value - 1e-9);
        }
    }
}
