//! How much do the traces disagree? A between-trace covariance of the fitted rig
//! parameters: the traces as clusters, each trace's leave-one-out move scaled as CR2
//! (Bell–McCaffrey) scales it, with Student's t on `g' − 1` degrees of freedom, made
//! bounded by the traces' leverage ([`super::leverage`]). Its leave-one-out estimates
//! are linearised at the optimum for every fit and refitted for a fit flagged as wrong.
//!
//! **Why.** A model that is nearly right (a first-order spool fitted to a second-order
//! one) is not only left with coloured residuals: it is *biased*. Rig D fitted with the
//! first-order spool puts `e_oil` at 5.5e8 for a true 9e8 (the fit trades the oil's
//! stiffness for more air), and the coloured-residual (sandwich) interval, which
//! measures how the noise moves the estimate, stays narrow around the wrong value: a
//! linearised variance cannot cover a bias. What a wrong model does show is traces that
//! want different parameters: refitted without `position_1`, that `e_oil` goes to 3.9e9,
//! without `speed_u100` to 2e10, without any other run it stays at 5.5e8.
//!
//! **Which estimator, and why CR2.** Write `H = Σ_t H_t` for the information about the
//! rig parameters and `s_t` for trace `t`'s score, each trace's own nuisances profiled
//! out, and `λ` for trace `t`'s share of the information along a direction (the
//! eigenvalues of `H^(−1/2) H_t H^(−1/2)`). To first order the small-sample
//! cluster-robust covariances differ in how much they inflate each trace's term
//! `H^(−1/2) s_t` along such a direction: by 1 (CV0, the infinitesimal jackknife over
//! traces), by `(1 − λ)^(−1/2)` (CV2, Bell–McCaffrey) or by `(1 − λ)^(−1)` (CV3, the
//! delete-one jackknife). The leave-one-out move `δ_t` carries CV3's inflation, so CV2's
//! term is `(1 − λ)^(1/2) δ_t`; along parameter `i` the share is the trace's leverage
//! `s_t,i`, and the covariance is `V = (g/g') Σ_t D_t δ_t δ_tᵀ D_t` with `D_t =
//! diag((1 − s_t,i)^(1/2))`, over the `g'` of `g` traces whose move is used (the left-out
//! refits' part filled in by the others' mean). Under a right model it is unbiased for
//! the noise's variance (the working-model property that makes CR2 the standard
//! small-sample choice); the jackknife's `(g − 1)/g Σ δ_t²` is unbiased only for equal
//! shares and overstates the variance as they grow uneven. Measured on rig D's nearly right model over the same noise seeds
//! (`datasets/coverage_d.sh`, BENCHMARKS.md "Between-trace intervals: CR2"): CR2 and the
//! jackknife both hold the truth of c_eta, v_h0, v_p0, e_oil and f_c in every seed, and
//! CR2's intervals are 2.5 times the coloured-residual width at the median where the
//! jackknife's were 3.9 times; CR2 misses `air_fraction`, whose bias every trace shares,
//! by a few per cent of its half-width in a quarter of the seeds (the warning says a
//! wrong model can be biased beyond its intervals). Bell–McCaffrey's Satterthwaite
//! degrees of freedom are not used: with the uneven leverage of a rig's runs (the stepped
//! run holds most of `e_oil`'s information) they fall to 1–2 and give intervals wider
//! than the jackknife's (4.3 times the coloured width at the median on the same fits).
//! Every CR estimator's weak point is a share near 1, where CV3's inflation is unbounded
//! and CV2 has nothing left to compare: dropping the one valve-switch run leaves `v_p0`
//! without data; its refit ran to a bound and took every correlated parameter along
//! (`e_oil` [1.2e7, 7e10], `v_p0` exactly its bounds, 12600 times the white-noise width,
//! while the sandwich held the truth). So:
//!
//! - A parameter that one trace informs for 90 % or more ([`super::leverage`]) gets no
//!   between-trace variance (NaN): the others cannot check it. The leave-one-out
//!   estimate without that trace holds it at the fit's value (so that the refit cannot
//!   run it to a bound and take its correlated partners along); the others leave it
//!   free, so that a parameter correlated with it is not credited with information it
//!   takes. Every remaining parameter's leave-one-out variance is then at most about ten
//!   times its full-data one. The dominated parameter's interval stays the white,
//!   coloured or likelihood one ([`crate::fit::assessment::assess`] says which, in a warning naming the
//!   trace).
//! - A refit that lands on a bound of a parameter (where the fit is not on it) is never
//!   averaged in: its move says where the box is, not where the data are. It is named.
//! - A direction of the remaining parameters that no other trace informs gives its
//!   parameters an infinite variance: no bound rather than a wrong one.
//!
//! Its intervals use t with `g' − 1` degrees of freedom.
//!
//! **Linearised (every fit)** the moves are one Gauss–Newton step, `δ_t = (H − H_t)⁻¹
//! s_t` (the parameters `t` dominates held), and cost no simulation. **Refitted, where the
//! fit says its model is wrong** ([`crate::fit::assessment::assess`]: coloured residuals or a residual
//! variance above the noise): the linearisation holds for a right model, whose
//! leave-one-out moves are small, not for a wrong one (on rig D with the first-order
//! spool one Gauss–Newton step put the between-trace ci95 of `e_oil` at [3.6e8, 8.2e8]
//! around 5.4e8 while the refits go to 3.8e9, 2.5e10 and 2.6e10), so each
//! leave-one-trace-out problem is refitted from the optimum (one LM run each,
//! warm-started, the traces in parallel) and the larger of the two variances is used. A
//! right model never pays for the refits.

use super::leverage::{pseudo_inverse, Leverage, TraceInformation, RCOND};
use crate::fit::evaluation::problem::{Evaluator, FreeParam, Setup};
use crate::fit::solver::search::solve;
use crate::fit::vocabulary::settings::FitSettings;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::sync::atomic::AtomicU64;

pub use super::leverage::TraceRows;

/// A between-trace covariance.
#[derive(Debug, Clone)]
pub struct BetweenTrace {
    /// `nf × nf`, fitted coordinates. NaN in the rows and columns of a dominated
    /// parameter (no between-trace variance); `inf` on the diagonal of a parameter along
    /// a direction that only one trace informs.
    pub cov: DMatrix<f64>,
    /// Degrees of freedom of its t quantile: the traces whose move is used, minus one.
    pub dof: usize,
    /// Traces whose refit was left out, each with the parameter it put on a bound.
    pub dropped: Vec<(usize, String)>,
}

impl BetweenTrace {
    /// Standard error of parameter `i` in fitted coordinates (NaN when it has none).
    pub fn stderr(&self, i: usize) -> f64 {
        let v = self.cov[(i, i)];
        if v.is_nan() {
            f64::NAN
        } else {
            v.max(0.0).sqrt()
        }
    }
}

/// The rig parameters a leave-one-out estimate without trace `t` holds at the fit's
/// values: the ones `t` dominates (no other trace determines them).
fn held_without(lev: &Leverage, t: usize) -> Vec<usize> {
    (0..lev.dominant.len())
        .filter(|&i| lev.dominant[i] == Some(t))
        .collect()
}

/// The linearised leave-one-out moves of the undominated parameters `keep`: per trace
/// `t`, `δ_t = (H − H_t)⁺ s_t` over every parameter but the ones `t` dominates (held:
/// the others stay free, so that a parameter correlated with a dominated one is not
/// credited with the information its partner takes), restricted to `keep`; and the
/// kept parameters (positions in `keep`) along a direction that some `H − H_t` does not
/// inform.
fn linear_moves(
    info: &TraceInformation,
    lev: &Leverage,
    keep: &[usize],
) -> (Vec<DVector<f64>>, Vec<usize>) {
    let nf = lev.dominant.len();
    let total = info.total();
    let mut lost = vec![];
    let mut moves = vec![];
    for (t, (h, s)) in info.info.iter().zip(&info.score).enumerate() {
        let held = held_without(lev, t);
        let free: Vec<usize> = (0..nf).filter(|i| !held.contains(i)).collect();
        let n = free.len();
        let m = DMatrix::from_fn(n, n, |a, b| {
            total[(free[a], free[b])] - h[(free[a], free[b])]
        });
        let sf = DVector::from_fn(n, |a, _| s[free[a]]);
        let d = pseudo_inverse(&m) * sf;
        let at = |i: usize| free.iter().position(|&j| j == i);
        for a in uninformed(&m) {
            if let Some(pos) = keep.iter().position(|&i| i == free[a]) {
                lost.push(pos);
            }
        }
        moves.push(DVector::from_fn(keep.len(), |a, _| {
            at(keep[a]).map_or(0.0, |p| d[p])
        }));
    }
    lost.sort_unstable();
    lost.dedup();
    (moves, lost)
}

/// The coordinates of `m` (symmetric, positive semi-definite) along a direction it does
/// not inform (an eigenvalue below [`RCOND`] of the largest, at a unit diagonal); none
/// for a matrix with a non-finite entry (its moves are NaN already).
fn uninformed(m: &DMatrix<f64>) -> Vec<usize> {
    let n = m.nrows();
    if !m.iter().all(|x| x.is_finite()) {
        return vec![];
    }
    let d: Vec<f64> = (0..n)
        .map(|i| {
            if m[(i, i)] > 0.0 {
                m[(i, i)].sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let eig = DMatrix::from_fn(n, n, |i, j| m[(i, j)] / (d[i] * d[j])).symmetric_eigen();
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let mut out = vec![];
    for j in 0..n {
        if eig.eigenvalues[j] <= RCOND * top || eig.eigenvalues[j] <= 0.0 {
            let v = eig.eigenvectors.column(j);
            out.extend((0..n).filter(|&i| v[i] * v[i] > 1e-8));
        }
    }
    out
}

/// `(g/g') Σ_t D_t δ_t (D_t δ_t)ᵀ` over the `g'` used moves `δ_t` (of traces `traces`,
/// among `g`: the left-out refits' part of the sum filled in by the others' mean), with
/// `D_t = diag((1 − s_t,i)^½)` from trace `t`'s share `s_t,i` of each kept parameter's
/// information: the CR2 (Bell–McCaffrey) covariance to first order (see the module
/// documentation), in the `nf × nf` layout: NaN for the parameters not in `keep`, `inf`
/// on the diagonal of the `lost` ones (positions in `keep`).
fn cr2(
    nf: usize,
    g: usize,
    keep: &[usize],
    moves: &[DVector<f64>],
    traces: &[usize],
    lev: &Leverage,
    lost: &[usize],
) -> DMatrix<f64> {
    let k = keep.len();
    let v = moves
        .iter()
        .zip(traces)
        .fold(DMatrix::zeros(k, k), |a, (x, &t)| {
            let e = DVector::from_fn(k, |i, _| {
                let s = lev.share[t][keep[i]];
                x[i] * if s.is_finite() {
                    (1.0 - s).max(0.0).sqrt()
                } else {
                    1.0
                }
            });
            a + &e * e.transpose()
        })
        * (g as f64 / moves.len().max(1) as f64);
    let mut cov = DMatrix::from_element(nf, nf, f64::NAN);
    for a in 0..k {
        for b in 0..k {
            cov[(keep[a], keep[b])] = v[(a, b)];
        }
    }
    for &a in lost {
        cov[(keep[a], keep[a])] = f64::INFINITY;
    }
    cov
}

/// The between-trace covariance from the linearised leave-one-out moves (every fit).
/// `None` with fewer than three traces or when every parameter is dominated.
pub fn covariance(info: &TraceInformation, lev: &Leverage) -> Option<BetweenTrace> {
    let g = info.info.len();
    let nf = lev.dominant.len();
    let keep = lev.undominated();
    if g < 3 || keep.is_empty() {
        return None;
    }
    let (moves, lost) = linear_moves(info, lev, &keep);
    let traces: Vec<usize> = (0..g).collect();
    Some(BetweenTrace {
        cov: cr2(nf, g, &keep, &moves, &traces, lev, &lost),
        dof: g - 1,
        dropped: vec![],
    })
}

/// Which bound of its search box a parameter's fitted coordinate `th` sits on, if any:
/// within `1e-6` of the box width (at least 1), the test of the fit's own bound warning.
pub fn at_bound(p: &FreeParam, th: f64) -> Option<&'static str> {
    let w = 1e-6 * (p.hi - p.lo).abs().max(1.0);
    if th <= p.lo + w {
        Some("lower")
    } else if th >= p.hi - w {
        Some("upper")
    } else {
        None
    }
}

/// The between-trace covariance from **refits**: each trace left out in turn, the rest
/// refitted by the fit's own solver from the optimum `theta` (fitted coordinates; the
/// left-out trace's own coordinates, its `y0` and command phase, dropped:
/// [`Setup::theta_without_trace`]; the dominated rig
/// parameters held). A refit that lands on a bound is left out and named; `None` when a
/// refit fails or fewer than three remain (the caller keeps the linearised estimate).
/// The refits run in parallel and are collected in trace order, so the result does not
/// depend on the thread count.
#[allow(clippy::too_many_arguments)]
pub(crate) fn refit_covariance(
    setup: &Setup,
    theta: &DVector<f64>,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
    info: &TraceInformation,
    lev: &Leverage,
    rows: &[TraceRows],
) -> Option<BetweenTrace> {
    let g = setup.traces.len();
    let nf = setup.free.len();
    let keep = lev.undominated();
    if g < 3 || keep.is_empty() || rows.len() != g {
        return None;
    }
    let moves: Vec<Result<DVector<f64>, Option<String>>> = (0..g)
        .into_par_iter()
        .map(|k| {
            let sub = setup.without_trace(k);
            let x0 = setup.theta_without_trace(theta, k);
            if x0.len() != sub.n_theta() {
                return Err(None);
            }
            let held = held_without(lev, k);
            let mut ev = Evaluator::new(&sub, sims, progress);
            ev.template = x0.clone();
            ev.active.retain(|i| !held.contains(i));
            let run = solve(ev, &x0, settings.method, settings.max_iters).map_err(|_| None)?;
            if !run.cost.is_finite() {
                return Err(None);
            }
            for &i in &keep {
                let p = &setup.free[i];
                if let Some(side) = at_bound(p, run.theta[i]) {
                    if at_bound(p, theta[i]) != Some(side) {
                        return Err(Some(p.name.clone()));
                    }
                }
            }
            Ok(DVector::from_fn(keep.len(), |a, _| {
                run.theta[keep[a]] - theta[keep[a]]
            }))
        })
        .collect();
    let mut used = vec![];
    let mut used_k = vec![];
    let mut dropped = vec![];
    for (k, m) in moves.into_iter().enumerate() {
        match m {
            Ok(d) => {
                used.push(d);
                used_k.push(k);
            }
            Err(Some(name)) => dropped.push((k, name)),
            Err(None) => return None,
        }
    }
    if used.len() < 3 {
        return None;
    }
    // The directions one trace alone informs are as lost as in the linearised estimate.
    let (_, lost) = linear_moves(info, lev, &keep);
    Some(BetweenTrace {
        cov: cr2(nf, g, &keep, &used, &used_k, lev, &lost),
        dof: used.len() - 1,
        dropped,
    })
}

/// The refitted estimate where there is one, its variances raised to the linearised ones
/// (the linearisation can see a disagreement a refit's local minimum misses), with the
/// refits' degrees of freedom.
pub fn combine(linear: BetweenTrace, refit: Option<BetweenTrace>) -> BetweenTrace {
    match refit {
        None => linear,
        Some(mut r) => {
            for i in 0..r.cov.nrows() {
                let l = linear.cov[(i, i)];
                if l.is_infinite() || l > r.cov[(i, i)] {
                    r.cov[(i, i)] = l;
                }
            }
            r
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::SplitMix64;

    fn normals(n: usize, seed: u64) -> Vec<f64> {
        let mut g = SplitMix64(seed);
        (0..n).map(|_| g.normal()).collect()
    }

    /// A common slope `b` and one intercept per trace (the `y0`), fitted by least squares:
    /// the Jacobian, the residuals at the optimum and the trace rows.
    fn slope_fit(data: &[Vec<(f64, f64)>]) -> (DMatrix<f64>, DVector<f64>, Vec<TraceRows>, f64) {
        let g = data.len();
        let m: usize = data.iter().map(|d| d.len()).sum();
        let mut j = DMatrix::zeros(m, 1 + g);
        let mut y = DVector::zeros(m);
        let mut rows = vec![];
        let mut at = 0;
        for (k, d) in data.iter().enumerate() {
            for (i, &(x, v)) in d.iter().enumerate() {
                j[(at + i, 0)] = x;
                j[(at + i, 1 + k)] = 1.0;
                y[at + i] = v;
            }
            rows.push(TraceRows {
                start: at,
                len: d.len(),
                nuisance_cols: vec![1 + k],
            });
            at += d.len();
        }
        let beta = (j.transpose() * &j).try_inverse().unwrap() * j.transpose() * &y;
        // Residuals model − measured (as the fit's); the estimate needs only their sign
        // convention to match the Jacobian's.
        let r = &j * &beta - &y;
        (j, r, rows, beta[0])
    }

    fn between(j: &DMatrix<f64>, r: &DVector<f64>, nf: usize, rows: &[TraceRows]) -> BetweenTrace {
        let info = TraceInformation::new(j, r, nf, rows);
        covariance(&info, &Leverage::new(&info)).unwrap()
    }

    #[test]
    fn agrees_with_white_noise_and_grows_when_the_traces_disagree() {
        let g = 10;
        let n = 200;
        let xs: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
        // Right model: y = 2 x + c_k + noise. With equal traces CR2 is unbiased
        // for the white variance of the slope, σ² / Σ_k Σ_i (x_i - x̄)² (= 1 / (g n / 12)
        // for σ = 1): the mean ratio over 40 seeds is 1 within its sampling error (each
        // ratio is about χ²₉ / 9, so the mean's standard deviation is √(2/9)/√40 = 0.075).
        let mut ratios = vec![];
        for seed in 0..40u64 {
            let data: Vec<Vec<(f64, f64)>> = (0..g)
                .map(|k| {
                    let e = normals(n, 100 * seed + k as u64);
                    xs.iter()
                        .zip(e)
                        .map(|(&x, e)| (x, 2.0 * x + k as f64 + e))
                        .collect()
                })
                .collect();
            let (j, r, rows, _) = slope_fit(&data);
            let b = between(&j, &r, 1, &rows);
            assert_eq!(b.dof, g - 1);
            let white = 1.0 / xs.iter().map(|x| (x - 0.5).powi(2)).sum::<f64>() / g as f64;
            ratios.push(b.cov[(0, 0)] / white);
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!((mean - 1.0).abs() < 0.25, "mean ratio {mean}: {ratios:?}");
        // Wrong model: each trace has its own slope 2 ± 0.5 (a mismatch the common slope
        // cannot follow). The white variance knows nothing of it; the between-trace one is
        // about the spread of the slopes over g, 0.25 / 10 here, far above the white 0.006.
        let data: Vec<Vec<(f64, f64)>> = (0..g)
            .map(|k| {
                let b = 2.0 + if k % 2 == 0 { 0.5 } else { -0.5 };
                let e = normals(n, 7 + k as u64);
                xs.iter().zip(e).map(|(&x, e)| (x, b * x + e)).collect()
            })
            .collect();
        let (j, r, rows, b) = slope_fit(&data);
        let cov = between(&j, &r, 1, &rows).cov;
        assert!((b - 2.0).abs() < 0.2, "{b}");
        assert!(
            cov[(0, 0)] > 0.5 * 0.25 / g as f64,
            "between-trace variance {}",
            cov[(0, 0)]
        );
    }

    #[test]
    fn a_parameter_only_one_trace_informs_has_no_between_trace_variance() {
        // Slope informed by trace 0 only (the others have x = 0).
        let n = 50;
        let data: Vec<Vec<(f64, f64)>> = (0..4)
            .map(|k| {
                let e = normals(n, k as u64);
                (0..n)
                    .map(|i| {
                        let x = if k == 0 { i as f64 / n as f64 } else { 0.0 };
                        (x, x + e[i])
                    })
                    .collect()
            })
            .collect();
        let (j, r, rows, _) = slope_fit(&data);
        let info = TraceInformation::new(&j, &r, 1, &rows);
        let lev = Leverage::new(&info);
        assert_eq!(lev.dominant[0], Some(0));
        // Every parameter dominated: nothing to compute.
        assert!(covariance(&info, &lev).is_none());
        let info2 = TraceInformation::new(&j, &r, 1, &rows[..2]);
        assert!(covariance(&info2, &Leverage::new(&info2)).is_none());
    }

    #[test]
    fn a_dominated_parameter_does_not_widen_the_others() {
        // Two slopes: `a` on x in every trace, `b` on x² in trace 0 only and strongly
        // correlated with `a` there. A leave-one-out estimate without trace 0 loses `b`;
        // were `b` free, it would take `a` along. Here `b` is dominated (no variance),
        // held without trace 0 and free without any other, and `a`'s between-trace
        // variance stays near its white one over 40 seeds: the mean ratio is 1 within its
        // sampling error (about √(2/5)/√40 = 0.1 for χ²₅ / 5 ratios; holding `b` in every
        // estimate instead gave 0.74, short by the information `b` takes from `a`).
        let g = 6;
        let n = 200;
        let mut ratios = vec![];
        for seed in 0..40u64 {
            let m = g * n;
            let mut j = DMatrix::zeros(m, 2 + g);
            let mut y = DVector::zeros(m);
            let mut rows = vec![];
            for k in 0..g {
                let e = normals(n, 1000 * seed + k as u64);
                for (i, noise) in e.iter().enumerate() {
                    let x = i as f64 / n as f64;
                    let row = k * n + i;
                    j[(row, 0)] = x;
                    if k == 0 {
                        j[(row, 1)] = x * x;
                    }
                    j[(row, 2 + k)] = 1.0;
                    y[row] = x + noise;
                }
                rows.push(TraceRows {
                    start: k * n,
                    len: n,
                    nuisance_cols: vec![2 + k],
                });
            }
            let beta = (j.transpose() * &j).try_inverse().unwrap() * j.transpose() * &y;
            let r = &j * &beta - &y;
            let info = TraceInformation::new(&j, &r, 2, &rows);
            let lev = Leverage::new(&info);
            assert_eq!(lev.dominant, vec![None, Some(0)]);
            let b = covariance(&info, &lev).unwrap();
            assert!(b.cov[(1, 1)].is_nan());
            // The white variance of `a` (`b` free, as in the fit), (H⁻¹)_aa.
            let white = info.total().try_inverse().unwrap()[(0, 0)];
            ratios.push(b.cov[(0, 0)] / white);
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!((mean - 1.0).abs() < 0.2, "mean ratio {mean}: {ratios:?}");
    }
}
