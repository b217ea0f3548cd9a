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

use super::criterion::{target_covariance, Aggregate, Criterion};
use crate::conic::{solve_conic, ConicError};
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
) -> Result<Weights, ConicError> {
    let f = [f.to_vec()];
    Stage1 {
        criterion,
        aggregate: Aggregate::Expected,
        m0: std::slice::from_ref(m0),
        f: &f,
        targets,
    }
    .weights(runs)
}

/// Stage 1 over samples (module docs, "Robust"): the criterion, its aggregate over the
/// samples `s`, each sample's information in hand `M₀,s` (`m0[s]`) and candidate
/// informations `F_s,i` (`f[s][i]`), and the target parameters. Every routine of the
/// stage reads these five together.
#[derive(Debug, Clone, Copy)]
pub struct Stage1<'a> {
    /// The criterion of each sample's information.
    pub criterion: Criterion,
    /// How the samples' criteria are combined.
    pub aggregate: Aggregate,
    /// Each sample's information in hand.
    pub m0: &'a [DMatrix<f64>],
    /// Each sample's candidate informations.
    pub f: &'a [Vec<DMatrix<f64>>],
    /// The target parameters (rows of the information).
    pub targets: &'a [usize],
}

impl Stage1<'_> {
    /// One set of weights shared by every sample, summing to `runs`, minimising the
    /// aggregate over `s` of the criterion of `M₀,s + Σ w_i F_s,i`. With one sample and
    /// [`Aggregate::Expected`] it is [`optimal_weights`].
    pub fn weights(&self, runs: f64) -> Result<Weights, ConicError> {
        match self.criterion {
            Criterion::A | Criterion::C => socp_weights(self, runs),
            Criterion::D => Ok(fedorov_wynn(self, runs)),
        }
    }

    /// The aggregate criterion of the weights `w` over the samples.
    pub fn value(&self, w: &[f64]) -> f64 {
        self.aggregate.of(self.values(w))
    }

    /// Each sample's criterion at the weights `w`.
    fn values<'s>(&'s self, w: &'s [f64]) -> impl Iterator<Item = f64> + 's {
        self.m0.iter().zip(self.f).map(move |(m, fs)| {
            self.criterion
                .value(&design_information(m, fs, w), self.targets)
        })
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

/// Triplets of a sparse matrix being built row by row, with its right-hand side.
#[derive(Default)]
struct Rows {
    ri: Vec<usize>,
    ci: Vec<usize>,
    vi: Vec<f64>,
    b: Vec<f64>,
}

impl Rows {
    fn push(&mut self, row: usize, col: usize, v: f64) {
        self.ri.push(row);
        self.ci.push(col);
        self.vi.push(v);
    }
}

/// The A/c cone program of the module docs, over the samples (one sample: the nominal
/// program).
fn socp_weights(stage: &Stage1, runs: f64) -> Result<Weights, ConicError> {
    let Stage1 {
        aggregate,
        m0,
        f,
        targets,
        ..
    } = *stage;
    let ns = m0.len();
    let p = m0[0].nrows();
    let n = f[0].len();
    let k = targets.len();
    // Per sample: the scaling (unit diagonal of M₀ + mean F) and the factors.
    let mut scales = vec![];
    let mut factors = vec![];
    for (m0s, fs) in m0.iter().zip(f) {
        let mut avg = m0s.clone();
        for fi in fs {
            avg += fi * (runs / n as f64);
        }
        let (s, _) = super::criterion::equilibrate(&avg);
        let scale = |m: &DMatrix<f64>| DMatrix::from_fn(p, p, |i, j| m[(i, j)] * s[i] * s[j]);
        let mut ls = vec![factor(&scale(m0s))];
        ls.extend(fs.iter().map(|fi| factor(&scale(fi))));
        scales.push(s);
        factors.push(ls);
    }
    // Variables: w (n), t_s,i (ns·(n + 1)), τ (minimax only), then Z_s,i (r_s,i × k,
    // column-major).
    let nw = n;
    let nt = ns * (n + 1);
    let tau = nw + nt;
    let ntau = usize::from(aggregate == Aggregate::Minimax);
    let mut zoff = vec![vec![0usize; n + 1]; ns];
    let mut nz = 0;
    for (s, ls) in factors.iter().enumerate() {
        for (i, l) in ls.iter().enumerate() {
            zoff[s][i] = nw + nt + ntau + nz;
            nz += l.ncols() * k;
        }
    }
    let nx = nw + nt + ntau + nz;
    let t_of = |s: usize, i: usize| nw + s * (n + 1) + i;
    let mut a = Rows::default();
    let mut cones = vec![];
    let mut row = 0usize;
    // Σ_i L_s,i Z_s,i = K'_s (p·k rows per sample, column by column).
    for (s, ls) in factors.iter().enumerate() {
        for (col, &target) in targets.iter().enumerate() {
            for r in 0..p {
                for (i, l) in ls.iter().enumerate() {
                    for c in 0..l.ncols() {
                        let v = l[(r, c)];
                        if v != 0.0 {
                            a.push(row, zoff[s][i] + col * l.ncols() + c, v);
                        }
                    }
                }
                a.b.push(if r == target { scales[s][r] } else { 0.0 });
                row += 1;
            }
        }
    }
    // Σ w = R.
    for i in 0..n {
        a.push(row, i, 1.0);
    }
    a.b.push(runs);
    row += 1;
    cones.push(SupportedConeT::ZeroConeT(ns * p * k + 1));
    // w ≥ 0; minimax: τ − Σ_i t_s,i ≥ 0 for every sample.
    for i in 0..n {
        a.push(row + i, i, -1.0);
        a.b.push(0.0);
    }
    row += n;
    if aggregate == Aggregate::Minimax {
        for s in 0..ns {
            a.push(row, tau, -1.0);
            for i in 0..=n {
                a.push(row, t_of(s, i), 1.0);
            }
            a.b.push(0.0);
            row += 1;
        }
    }
    cones.push(SupportedConeT::NonnegativeConeT(n + ntau * ns));
    // Rotated cones: s = (t + w, t − w, 2 vec Z) = b − A x (today's term: w = 1).
    for (s, ls) in factors.iter().enumerate() {
        for (i, l) in ls.iter().enumerate() {
            let t = t_of(s, i);
            a.push(row, t, -1.0);
            if i == 0 {
                a.b.push(1.0);
            } else {
                a.push(row, i - 1, -1.0);
                a.b.push(0.0);
            }
            a.push(row + 1, t, -1.0);
            if i == 0 {
                a.b.push(-1.0);
            } else {
                a.push(row + 1, i - 1, 1.0);
                a.b.push(0.0);
            }
            let dim = l.ncols() * k;
            for z in 0..dim {
                a.push(row + 2 + z, zoff[s][i] + z, -2.0);
                a.b.push(0.0);
            }
            cones.push(SupportedConeT::SecondOrderConeT(dim + 2));
            row += dim + 2;
        }
    }
    let am = CscMatrix::new_from_triplets(row, nx, a.ri, a.ci, a.vi);
    let pm = CscMatrix::new_from_triplets(nx, nx, vec![], vec![], vec![]);
    let mut q = vec![0.0; nx];
    match aggregate {
        Aggregate::Expected => {
            for qi in q.iter_mut().skip(nw).take(nt) {
                *qi = 1.0 / ns as f64;
            }
        }
        Aggregate::Minimax => q[tau] = 1.0,
    }
    let sol = solve_conic(&pm, &q, &am, &a.b, &cones, 300)?;
    let mut w: Vec<f64> = sol.x[..n].iter().map(|v| v.max(0.0)).collect();
    let sum: f64 = w.iter().sum();
    if sum > 0.0 {
        w.iter_mut().for_each(|v| *v *= runs / sum);
    }
    let value = stage.value(&w);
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

/// Sharpness of the smooth maximum the vertex-direction algorithm follows for
/// [`Aggregate::Minimax`]: `(1/β) ln Σ_s exp(β u_s)` exceeds `max_s u_s` by at most
/// `ln(S)/β` (with `u_s` the log of the A/c criterion, or the D criterion itself, a
/// log already: 0.04 for 64 samples, 4 % of a variance).
pub const MINIMAX_BETA: f64 = 100.0;

/// Per-sample criterion values and derivatives towards each candidate at weights `w`.
fn sample_derivatives(
    criterion: Criterion,
    m0: &DMatrix<f64>,
    f: &[DMatrix<f64>],
    w: &[f64],
    targets: &[usize],
) -> (f64, Vec<f64>) {
    let p = m0.nrows();
    let kmat = DMatrix::from_fn(
        p,
        targets.len(),
        |i, j| if i == targets[j] { 1.0 } else { 0.0 },
    );
    let m = design_information(m0, f, w);
    let minv = super::criterion::pseudo_inverse(&m);
    let minv_k = &minv * &kmat;
    let kmk = target_covariance(&m, targets);
    let g = match criterion {
        Criterion::D => super::criterion::pseudo_inverse(&kmk),
        _ => DMatrix::identity(targets.len(), targets.len()),
    };
    (
        criterion.value_of(&kmk),
        f.iter().map(|fi| derivative(&minv_k, &g, fi)).collect(),
    )
}

/// The smooth maximum of [`MINIMAX_BETA`] of per-sample values `u` (already logged).
fn smooth_max(u: &[f64]) -> (f64, Vec<f64>) {
    let umax = u.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    if !umax.is_finite() {
        return (umax, vec![1.0 / u.len() as f64; u.len()]);
    }
    let e: Vec<f64> = u
        .iter()
        .map(|x| (MINIMAX_BETA * (x - umax)).exp())
        .collect();
    let sum: f64 = e.iter().sum();
    (
        umax + sum.ln() / MINIMAX_BETA,
        e.iter().map(|x| x / sum).collect(),
    )
}

/// The value of [`smooth_objective`] alone (the line search's).
fn smooth_value(stage: &Stage1, w: &[f64]) -> f64 {
    let v = stage.values(w);
    match stage.aggregate {
        Aggregate::Expected => Aggregate::Expected.of(v),
        Aggregate::Minimax => {
            let logged = stage.criterion != Criterion::D;
            let u: Vec<f64> = v.map(|x| if logged { x.ln() } else { x }).collect();
            smooth_max(&u).0
        }
    }
}

/// The smooth objective the vertex-direction algorithm descends, and its gradient in the
/// weights: the mean of the criterion over the samples, or the smooth maximum of
/// [`MINIMAX_BETA`] (one sample, expected: the criterion itself).
fn smooth_objective(stage: &Stage1, w: &[f64]) -> (f64, Vec<f64>) {
    let Stage1 {
        criterion,
        aggregate,
        m0,
        f,
        targets,
    } = *stage;
    let per: Vec<(f64, Vec<f64>)> = m0
        .iter()
        .zip(f)
        .map(|(m, fs)| sample_derivatives(criterion, m, fs, w, targets))
        .collect();
    let n = w.len();
    let ns = per.len() as f64;
    match aggregate {
        Aggregate::Expected => {
            let v = per.iter().map(|(v, _)| v).sum::<f64>() / ns;
            let d = (0..n)
                .map(|i| per.iter().map(|(_, d)| d[i]).sum::<f64>() / ns)
                .collect();
            (v, d)
        }
        Aggregate::Minimax => {
            let logged = criterion != Criterion::D;
            let u: Vec<f64> = per
                .iter()
                .map(|(v, _)| if logged { v.ln() } else { *v })
                .collect();
            let (v, pi) = smooth_max(&u);
            let d = (0..n)
                .map(|i| {
                    per.iter()
                        .zip(&pi)
                        .map(|((vs, ds), ps)| ps * if logged { ds[i] / vs } else { ds[i] })
                        .sum()
                })
                .collect();
            (v, d)
        }
    }
}

/// The Fedorov–Wynn vertex-direction algorithm for any criterion (module docs), over the
/// samples (one sample, expected: the nominal algorithm).
fn fedorov_wynn(stage: &Stage1, runs: f64) -> Weights {
    let n = stage.f[0].len();
    let mut w = vec![runs / n as f64; n];
    let value = |w: &[f64]| smooth_value(stage, w);
    let mut v = value(&w);
    let mut iterations = 0;
    for it in 0..FW_MAX_ITER {
        iterations = it as u32 + 1;
        let (_, d) = smooth_objective(stage, &w);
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
        value: stage.value(&w),
        w,
        method: "Fedorov-Wynn",
        iterations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::refine::round_by;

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

    /// The library "at another truth": every candidate's sensitivity to parameter 2
    /// scaled by `g` (as a dead volume that is larger or smaller than estimated scales the
    /// fill's sensitivity to it), today's information alike.
    fn library_at(g: f64) -> (DMatrix<f64>, Vec<DMatrix<f64>>) {
        let (m0, f) = library();
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&[1.0, 1.0, g]));
        (&d * m0 * &d, f.iter().map(|fi| &d * fi * &d).collect())
    }

    fn samples() -> (Vec<DMatrix<f64>>, Vec<Vec<DMatrix<f64>>>) {
        [0.05, 0.3, 1.0, 3.0, 12.0]
            .iter()
            .map(|&g| library_at(g))
            .unzip()
    }

    #[test]
    fn fedorov_wynn_agrees_with_the_cone_program() {
        let (m0, f) = library();
        for targets in [vec![2], vec![1, 2], vec![0, 1, 2]] {
            let s = optimal_weights(Criterion::A, &m0, &f, &targets, 1.0).unwrap();
            let one = Stage1 {
                criterion: Criterion::A,
                aggregate: Aggregate::Expected,
                m0: std::slice::from_ref(&m0),
                f: std::slice::from_ref(&f),
                targets: &targets,
            };
            let fw = fedorov_wynn(&one, 1.0);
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
        let d = optimal_weights(Criterion::D, &m0, &f, &[0, 1, 2], 2.0).unwrap();
        assert!((d.w.iter().sum::<f64>() - 2.0).abs() < 1e-9);
        for i in 0..f.len() {
            let mut w = vec![0.0; f.len()];
            w[i] = 2.0;
            let v = Criterion::D.value(&design_information(&m0, &f, &w), &[0, 1, 2]);
            assert!(v >= d.value - 1e-9);
        }
    }

    /// The relaxation with weights shared by the samples (docs/plan.md, "Robust"): any
    /// whole-run plan is a feasible point of it, so its optimum bounds every rounded
    /// plan's aggregate criterion from below; and no shared design can do better, on
    /// average or in the worst case, than each sample's own optimum there, so the
    /// aggregate of the per-sample optima bounds it from below in turn.
    #[test]
    fn the_shared_weight_relaxation_bounds_the_rounded_plan() {
        let (m0s, fs) = samples();
        for aggregate in [Aggregate::Expected, Aggregate::Minimax] {
            for (criterion, targets) in [
                (Criterion::A, vec![2]),
                (Criterion::A, vec![1, 2]),
                (Criterion::D, vec![0, 1, 2]),
            ] {
                let stage = Stage1 {
                    criterion,
                    aggregate,
                    m0: &m0s,
                    f: &fs,
                    targets: &targets,
                };
                for runs in [1usize, 2, 3] {
                    let r = runs as f64;
                    let relaxed = stage.weights(r).unwrap();
                    assert!((relaxed.w.iter().sum::<f64>() - r).abs() < 1e-9);
                    let rounded = round_by(&relaxed.w, runs, |chosen| {
                        let mut w = vec![0.0; fs[0].len()];
                        chosen.iter().for_each(|&i| w[i] += 1.0);
                        stage.value(&w)
                    });
                    let mut w = vec![0.0; fs[0].len()];
                    rounded.iter().for_each(|&i| w[i] += 1.0);
                    let v_round = stage.value(&w);
                    // D values are logs (may be negative): compare on an absolute scale; the
                    // smooth maximum may miss the minimax optimum by ln(S)/β.
                    let tol = if criterion == Criterion::D {
                        2e-3 + (m0s.len() as f64).ln() / MINIMAX_BETA
                    } else {
                        2e-3 * relaxed.value.abs()
                    };
                    let what = format!("{aggregate:?} {criterion:?} {targets:?} R={runs}");
                    assert!(
                        relaxed.value <= v_round + tol,
                        "{what}: relaxed {} above rounded {v_round}",
                        relaxed.value
                    );
                    let own: Vec<f64> = m0s
                        .iter()
                        .zip(&fs)
                        .map(|(m, f)| {
                            let alone = Stage1 {
                                aggregate: Aggregate::Expected,
                                m0: std::slice::from_ref(m),
                                f: std::slice::from_ref(f),
                                ..stage
                            };
                            alone.weights(r).unwrap().value
                        })
                        .collect();
                    let floor = aggregate.of(own.iter().cloned());
                    assert!(
                        relaxed.value >= floor - tol,
                        "{what}: relaxed {} below the per-sample optima's {floor}",
                        relaxed.value
                    );
                }
            }
        }
    }

    /// The minimax design is no worse in the worst case than the expected one, and the
    /// expected design no worse on average than the minimax one: each optimises its own
    /// aggregate.
    #[test]
    fn each_aggregate_wins_on_its_own_terms() {
        let (m0s, fs) = samples();
        for (criterion, targets) in [(Criterion::A, vec![2]), (Criterion::D, vec![0, 1, 2])] {
            let stage = |aggregate| Stage1 {
                criterion,
                aggregate,
                m0: &m0s,
                f: &fs,
                targets: &targets,
            };
            let e = stage(Aggregate::Expected).weights(1.0).unwrap();
            let m = stage(Aggregate::Minimax).weights(1.0).unwrap();
            let at = |w: &[f64], a| stage(a).value(w);
            let tol = |v: f64| 2e-3 * v.abs().max(1.0) + (m0s.len() as f64).ln() / MINIMAX_BETA;
            let (ee, em) = (at(&e.w, Aggregate::Expected), at(&e.w, Aggregate::Minimax));
            let (me, mm) = (at(&m.w, Aggregate::Expected), at(&m.w, Aggregate::Minimax));
            assert!(mm <= em + tol(em), "{criterion:?}: worst case {mm} vs {em}");
            assert!(ee <= me + tol(me), "{criterion:?}: mean {ee} vs {me}");
        }
    }
}
