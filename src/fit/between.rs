//! How much do the traces disagree? A leave-one-trace-out jackknife of the fitted rig
//! parameters: linearised at the optimum for every fit, refitted for a fit flagged as
//! wrong.
//!
//! **Why.** A model that is nearly right (a first-order spool fitted to a second-order
//! one) is not only left with coloured residuals: it is *biased*. Rig D fitted with the
//! first-order spool puts `e_oil` at 5.5e8 for a true 9e8 (the fit trades the oil's
//! stiffness for more air), and the coloured-residual (sandwich) interval, which
//! measures how the noise moves the estimate, stays narrow around the wrong value: a
//! linearised variance cannot cover a bias. What a wrong model does show is traces that
//! want different parameters: refitted without `position_1`, that `e_oil` goes to 3.9e9,
//! without `speed_u100` to 2e10, without any other run it stays at 5.5e8. The spread of
//! leave-one-trace-out estimates is the between-trace variance; with a right model it is
//! the noise's variance again (the jackknife is consistent), with a wrong one it grows
//! with the disagreement.
//!
//! **Linearised (every fit).** Refitting once per trace would multiply the fit's cost by
//! the number of traces. At the optimum, leaving trace `t` out moves the rig parameters by one
//! Gauss–Newton step, `δ_t = (H − H_t)⁻¹ s_t`, where `H_t` is the information of trace
//! `t` about the rig parameters with its own initial position profiled out (`J_gᵀJ_g −
//! J_gᵀj_y j_yᵀJ_g / j_yᵀj_y` over its rows), `H = Σ H_t`, and `s_t = J_gᵀ r` over its
//! rows (its score; `Σ s_t = 0` at the optimum). The jackknife covariance is
//! `(g − 1)/g Σ_t (δ_t − δ̄)(δ_t − δ̄)ᵀ` with `g` traces, and its intervals use Student's
//! t with `g − 1` degrees of freedom. A parameter that only one trace informs (`v_p0`
//! and the valve-switch run) makes `H − H_t` singular: its between-trace variance is
//! infinite — the other traces cannot check it.
//!
//! **Refitted, where the fit says its model is wrong.** The linearisation holds for a right
//! model, whose leave-one-out moves are small. A wrong model's are not: on rig D fitted
//! with the first-order spool, the one-step estimate put the between-trace ci95 of
//! `e_oil` at [3.6e8, 8.2e8] around 5.4e8, while the refits without single traces go to
//! 3.8e9, 2.5e10 and 2.6e10: the cost valley along air against oil stiffness is curved,
//! and one Gauss–Newton step stays near its floor. So when [`super::assess`] flags the
//! model as wrong, `refit_covariance` refits each leave-one-trace-out problem from the
//! optimum (one LM run each, a few iterations from a warm start, the traces in parallel)
//! and the jackknife uses those estimates. A right model never pays for it.
//!
//! Where it is used is decided in [`super::assess`]: only when the fit already says the
//! model is wrong (coloured residuals or a residual variance above the noise), so the
//! intervals of a right model keep their white-noise width.

use super::problem::{Evaluator, Setup};
use super::search::solve;
use super::settings::FitSettings;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::sync::atomic::AtomicU64;

/// Relative eigenvalue cutoff of the leave-one-out information `H − H_t` (scaled to a
/// unit diagonal): below it a direction counts as not informed without trace `t`.
const RCOND: f64 = 1e-10;

/// The rows of one trace in the residual vector and its `y0` column.
pub struct TraceRows {
    /// First residual.
    pub start: usize,
    /// Number of residuals.
    pub len: usize,
    /// Column of its initial position in the Jacobian.
    pub y0_col: usize,
}

/// The between-trace (leave-one-trace-out jackknife) covariance of the first `nf`
/// Jacobian columns (the rig parameters), in fitted coordinates. `inf` on the diagonal
/// of a parameter that one trace alone informs; `None` with fewer than three traces.
pub fn covariance(
    jac: &DMatrix<f64>,
    r: &DVector<f64>,
    nf: usize,
    traces: &[TraceRows],
) -> Option<DMatrix<f64>> {
    let g = traces.len();
    if g < 3 || nf == 0 {
        return None;
    }
    let mut infos = vec![];
    let mut scores = vec![];
    for t in traces {
        let jg = jac.view((t.start, 0), (t.len, nf));
        let jy = jac.view((t.start, t.y0_col), (t.len, 1));
        let rt = r.rows(t.start, t.len);
        let mut h = jg.tr_mul(&jg);
        let hy = jg.tr_mul(&jy);
        let yy = jy.norm_squared();
        if yy > 0.0 {
            h -= &hy * hy.transpose() / yy;
        }
        infos.push(h);
        scores.push(jg.tr_mul(&rt));
    }
    let total: DMatrix<f64> = infos.iter().fold(DMatrix::zeros(nf, nf), |a, h| a + h);
    let mut uninformed = vec![false; nf];
    let mut deltas = vec![];
    for (h, s) in infos.iter().zip(&scores) {
        let m = &total - h;
        let d: Vec<f64> = (0..nf)
            .map(|i| {
                let v = m[(i, i)];
                if v > 0.0 {
                    v.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        let ms = DMatrix::from_fn(nf, nf, |i, j| m[(i, j)] / (d[i] * d[j]));
        let eig = ms.symmetric_eigen();
        let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
        let mut delta = DVector::zeros(nf);
        let ss = DVector::from_fn(nf, |i, _| s[i] / d[i]);
        for k in 0..nf {
            let v = eig.eigenvectors.column(k);
            let lam = eig.eigenvalues[k];
            if lam > RCOND * top && lam > 0.0 {
                delta += v * (v.dot(&ss) / lam);
            } else {
                for i in 0..nf {
                    if v[i] * v[i] > 1e-8 {
                        uninformed[i] = true;
                    }
                }
            }
        }
        deltas.push(DVector::from_fn(nf, |i, _| delta[i] / d[i]));
    }
    let mut cov = jackknife(&deltas);
    for (i, &u) in uninformed.iter().enumerate() {
        if u {
            cov[(i, i)] = f64::INFINITY;
        }
    }
    Some(cov)
}

/// The jackknife covariance `(g − 1)/g Σ (x_t − x̄)(x_t − x̄)ᵀ` of `g` leave-one-out
/// estimates (or moves; only their spread counts).
fn jackknife(xs: &[DVector<f64>]) -> DMatrix<f64> {
    let g = xs.len();
    let nf = xs[0].len();
    let mean = xs.iter().fold(DVector::zeros(nf), |a, x| a + x) / g as f64;
    xs.iter().fold(DMatrix::zeros(nf, nf), |a, x| {
        let e = x - &mean;
        a + &e * e.transpose()
    }) * ((g - 1) as f64 / g as f64)
}

/// The between-trace covariance of the rig parameters from **refits**: each trace left
/// out in turn, the rest refitted by the fit's own solver from the optimum `theta`
/// (fitted coordinates; the left-out trace's `y0` dropped). `None` with fewer than three
/// traces or when a refit fails (the caller keeps the linearised estimate). The refits
/// run in parallel and are collected in trace order, so the result does not depend on
/// the thread count.
pub(crate) fn refit_covariance(
    setup: &Setup,
    theta: &DVector<f64>,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
) -> Option<DMatrix<f64>> {
    let g = setup.traces.len();
    let nf = setup.free.len();
    if g < 3 || nf == 0 {
        return None;
    }
    let estimates: Vec<Option<DVector<f64>>> = (0..g)
        .into_par_iter()
        .map(|k| {
            let sub = setup.without_trace(k);
            let x0 = setup.theta_without_trace(theta, k);
            let run = solve(
                Evaluator::new(&sub, sims, progress),
                &x0,
                settings.method,
                settings.max_iters,
            )
            .ok()?;
            run.cost
                .is_finite()
                .then(|| run.theta.rows(0, nf).into_owned())
        })
        .collect();
    let estimates: Option<Vec<DVector<f64>>> = estimates.into_iter().collect();
    Some(jackknife(&estimates?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::splitmix64;

    fn normals(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        let mut u = || ((splitmix64(&mut s) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        (0..n)
            .map(|_| (-2.0 * u().ln()).sqrt() * (std::f64::consts::TAU * u()).cos())
            .collect()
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
                y0_col: 1 + k,
            });
            at += d.len();
        }
        let beta = (j.transpose() * &j).try_inverse().unwrap() * j.transpose() * &y;
        // Residuals model − measured (as the fit's); the jackknife needs only their sign
        // convention to match the Jacobian's.
        let r = &j * &beta - &y;
        (j, r, rows, beta[0])
    }

    #[test]
    fn agrees_with_white_noise_and_grows_when_the_traces_disagree() {
        let g = 10;
        let n = 200;
        let xs: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
        // Right model: y = 2 x + c_k + noise. The jackknife variance of the slope is
        // about the white one, σ² / Σ_k Σ_i (x_i - x̄)² (= 1 / (g n / 12) for σ = 1).
        let mut ratios = vec![];
        for seed in 0..20u64 {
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
            let cov = covariance(&j, &r, 1, &rows).unwrap();
            let white = 1.0 / xs.iter().map(|x| (x - 0.5).powi(2)).sum::<f64>() / g as f64;
            ratios.push(cov[(0, 0)] / white);
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!((mean - 1.0).abs() < 0.2, "mean ratio {mean}: {ratios:?}");
        // Wrong model: each trace has its own slope 2 ± 0.5 (a mismatch the common slope
        // cannot follow). The white variance knows nothing of it; the jackknife's is about
        // the spread of the slopes over g, 0.25 / 10 here, far above the white 0.006.
        let data: Vec<Vec<(f64, f64)>> = (0..g)
            .map(|k| {
                let b = 2.0 + if k % 2 == 0 { 0.5 } else { -0.5 };
                let e = normals(n, 7 + k as u64);
                xs.iter().zip(e).map(|(&x, e)| (x, b * x + e)).collect()
            })
            .collect();
        let (j, r, rows, b) = slope_fit(&data);
        let cov = covariance(&j, &r, 1, &rows).unwrap();
        assert!((b - 2.0).abs() < 0.2, "{b}");
        assert!(
            cov[(0, 0)] > 0.5 * 0.25 / g as f64,
            "between-trace variance {}",
            cov[(0, 0)]
        );
    }

    #[test]
    fn a_parameter_only_one_trace_informs_has_no_between_trace_bound() {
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
        let cov = covariance(&j, &r, 1, &rows).unwrap();
        assert!(cov[(0, 0)].is_infinite());
        assert!(covariance(&j, &r, 1, &rows[..2]).is_none());
    }
}
