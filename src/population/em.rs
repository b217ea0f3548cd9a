//! The global two-stage estimator: each rig's estimate `y_i` (in fitted coordinates:
//! the logarithm of a log-scaled parameter) is the rig's true value `θ_i` seen through
//! its own measurement error, `y_i ~ N(θ_i, C_i)`, with `C_i` the rig's covariance from
//! its FIT.json; the rigs' true values are drawn from the population,
//! `θ_i ~ N(μ, Ω)`. EM (Steimer et al. 1984; Davidian & Giltinan 1995, §5.3) finds
//! `μ` and `Ω`:
//!
//! - E-step: each rig's posterior `θ_i | y_i ~ N(m_i, S_i)`,
//!   `S_i = (Ω⁻¹ + Eᵢᵀ C_i⁻¹ Eᵢ)⁻¹`, `m_i = S_i (Ω⁻¹ μ + Eᵢᵀ C_i⁻¹ y_i)`, where `Eᵢ`
//!   picks the parameters the rig fitted (a rig that did not fit one simply says nothing
//!   about it: missing data, not a zero);
//! - M-step: `μ = mean m_i`, `Ω = mean[(m_i − μ)(m_i − μ)ᵀ + S_i] + V_μ`, where
//!   `V_μ = (Σ Eᵢᵀ (Ω_OO + C_i)⁻¹ Eᵢ)⁻¹` is the covariance of `μ`. Adding it is the
//!   restricted-likelihood (REML) correction: with exact rigs (`C_i = 0`) the fixed point
//!   is `Ω = S/(n − 1)`, the unbiased sample covariance, where plain ML gives `S/n`
//!   (each entry of `V_μ` is weighted by the share of the rigs that fitted both of its
//!   parameters, so a parameter fitted on `n_k` rigs gets `S_k/(n_k − 1)`).
//!
//! The `m_i` are the rigs' empirical-Bayes (shrunk) values. With a diagonal `Ω` (too
//! few rigs for a full one) the off-diagonal terms of the M-step are dropped.

use nalgebra::{DMatrix, DVector};

/// One rig's estimate as the estimator sees it.
#[derive(Debug, Clone)]
pub struct Obs {
    /// Which population parameters this rig fitted (indices into the parameter list).
    pub idx: Vec<usize>,
    /// Its estimates of them, in fitted coordinates.
    pub y: DVector<f64>,
    /// Their covariance (the rig's measurement error), in fitted coordinates.
    pub c: DMatrix<f64>,
}

/// The population fit.
#[derive(Debug, Clone)]
pub struct EmFit {
    /// Population mean, fitted coordinates.
    pub mu: DVector<f64>,
    /// Population covariance, fitted coordinates.
    pub omega: DMatrix<f64>,
    /// Covariance of `mu`.
    pub v_mu: DMatrix<f64>,
    /// EM iterations taken.
    pub iterations: usize,
    /// Whether the relative change fell below the tolerance.
    pub converged: bool,
}

/// Most EM iterations.
pub const MAX_ITERS: usize = 2000;
/// Convergence: largest change of `μ` and `√diag Ω`, relative to `√diag Ω`.
const TOL: f64 = 1e-9;

/// The inverse of a symmetric positive-definite matrix (Cholesky), or of it with a
/// relative ridge of 1e-12 on the diagonal when it is singular to rounding.
pub fn spd_inverse(m: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    if let Some(c) = m.clone().cholesky() {
        return Some(c.inverse());
    }
    let scale = (0..m.nrows()).map(|i| m[(i, i)].abs()).fold(0.0, f64::max);
    let mut r = m.clone();
    for i in 0..m.nrows() {
        r[(i, i)] += 1e-12 * scale.max(f64::MIN_POSITIVE);
    }
    r.cholesky().map(|c| c.inverse())
}

fn sub(m: &DMatrix<f64>, idx: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(idx.len(), idx.len(), |a, b| m[(idx[a], idx[b])])
}

/// Each rig's posterior (mean, covariance) under the population `(mu, omega)`.
pub fn posteriors(
    obs: &[Obs],
    mu: &DVector<f64>,
    omega: &DMatrix<f64>,
) -> Vec<(DVector<f64>, DMatrix<f64>)> {
    let w = spd_inverse(omega).expect("a population covariance is positive definite");
    let wmu = &w * mu;
    obs.iter()
        .map(|o| {
            let ci = spd_inverse(&o.c).unwrap_or_else(|| DMatrix::zeros(o.idx.len(), o.idx.len()));
            let mut prec = w.clone();
            let mut b = wmu.clone();
            let ciy = &ci * &o.y;
            for (a, &ia) in o.idx.iter().enumerate() {
                b[ia] += ciy[a];
                for (bb, &ib) in o.idx.iter().enumerate() {
                    prec[(ia, ib)] += ci[(a, bb)];
                }
            }
            let s = spd_inverse(&prec).expect("a posterior precision is positive definite");
            let m = &s * b;
            (m, s)
        })
        .collect()
}

/// The covariance of the mean: `(Σ Eᵢᵀ (Ω_OO + C_i)⁻¹ Eᵢ)⁻¹`; a parameter no rig
/// fitted has an infinite variance.
pub fn mean_covariance(obs: &[Obs], omega: &DMatrix<f64>) -> DMatrix<f64> {
    let p = omega.nrows();
    let mut info = DMatrix::zeros(p, p);
    for o in obs {
        let v = sub(omega, &o.idx) + &o.c;
        if let Some(vi) = spd_inverse(&v) {
            for (a, &ia) in o.idx.iter().enumerate() {
                for (b, &ib) in o.idx.iter().enumerate() {
                    info[(ia, ib)] += vi[(a, b)];
                }
            }
        }
    }
    spd_inverse(&info).unwrap_or_else(|| DMatrix::from_diagonal_element(p, p, f64::INFINITY))
}

/// A start: each parameter's mean and variance over the rigs that fitted it (a floor of
/// 1e-6 of the squared mean, or 1e-12, keeps Ω positive definite).
fn start(obs: &[Obs], p: usize) -> (DVector<f64>, DMatrix<f64>) {
    let mut mu = DVector::zeros(p);
    let mut var = DVector::zeros(p);
    for k in 0..p {
        let v: Vec<f64> = obs
            .iter()
            .filter_map(|o| o.idx.iter().position(|&i| i == k).map(|a| o.y[a]))
            .collect();
        let n = v.len().max(1) as f64;
        let m = v.iter().sum::<f64>() / n;
        let s2 = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
        mu[k] = m;
        var[k] = s2.max(1e-6 * m * m).max(1e-24);
    }
    (mu, DMatrix::from_diagonal(&var))
}

/// The EM of the module docs from a start (`None`: the moments of the estimates).
/// `full`: a full Ω, else a diagonal one. Every parameter must be fitted by at least
/// two rigs (the caller checks).
pub fn em(
    obs: &[Obs],
    p: usize,
    full: bool,
    from: Option<(&DVector<f64>, &DMatrix<f64>)>,
) -> EmFit {
    let (mut mu, mut omega) = match from {
        Some((m, o)) => (m.clone(), o.clone()),
        None => start(obs, p),
    };
    let n = obs.len() as f64;
    // the share of the rigs that fitted both of a pair: the REML term of a pair is
    // theirs (a rig without a parameter has no error of the mean in its posterior)
    let mut share = DMatrix::zeros(p, p);
    for o in obs {
        for &a in &o.idx {
            for &b in &o.idx {
                share[(a, b)] += 1.0 / n;
            }
        }
    }
    let mut converged = false;
    let mut iterations = 0;
    let mut v_mu = mean_covariance(obs, &omega);
    for it in 1..=MAX_ITERS {
        iterations = it;
        let post = posteriors(obs, &mu, &omega);
        let new_mu = post.iter().fold(DVector::zeros(p), |a, (m, _)| a + m) / n;
        let mut new_omega = DMatrix::zeros(p, p);
        for (m, s) in &post {
            let d = m - &new_mu;
            new_omega += &d * d.transpose() + s;
        }
        new_omega /= n;
        v_mu = mean_covariance(obs, &omega);
        new_omega += v_mu.component_mul(&share);
        if !full {
            new_omega = DMatrix::from_diagonal(&new_omega.diagonal());
        }
        new_omega = (&new_omega + new_omega.transpose()) * 0.5;
        let mut change: f64 = 0.0;
        for k in 0..p {
            let s = new_omega[(k, k)].sqrt().max(1e-300);
            change = change
                .max((new_mu[k] - mu[k]).abs() / s)
                .max((s - omega[(k, k)].sqrt()).abs() / s);
        }
        mu = new_mu;
        omega = new_omega;
        if change < TOL {
            converged = true;
            break;
        }
    }
    EmFit {
        mu,
        omega,
        v_mu,
        iterations,
        converged,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::SplitMix64;

    /// Rigs drawn from a known population with known measurement errors: the REML EM
    /// finds the mean within its interval, the spread within its sampling error, and
    /// with exact rigs its Ω is the unbiased sample covariance.
    #[test]
    fn em_recovers_a_known_population_and_is_the_sample_covariance_for_exact_rigs() {
        let mut g = SplitMix64(7);
        let (mu, sd, rho) = ([1.0, -2.0], [0.3, 0.1], 0.6);
        let n = 400;
        let mut obs = vec![];
        for i in 0..n {
            let (a, b) = (g.normal(), g.normal());
            let t0 = mu[0] + sd[0] * a;
            let t1 = mu[1] + sd[1] * (rho * a + (1.0 - rho * rho).sqrt() * b);
            // measurement errors of every size: from negligible to the spread itself
            let e = 0.3 * (i % 4) as f64 / 3.0;
            let c = DMatrix::from_diagonal(&DVector::from_vec(vec![
                (e * sd[0]).powi(2) + 1e-12,
                (e * sd[1]).powi(2) + 1e-12,
            ]));
            let y = DVector::from_vec(vec![
                t0 + e * sd[0] * g.normal(),
                t1 + e * sd[1] * g.normal(),
            ]);
            obs.push(Obs {
                idx: vec![0, 1],
                y,
                c,
            });
        }
        let f = em(&obs, 2, true, None);
        assert!(f.converged);
        for k in 0..2 {
            let se = f.v_mu[(k, k)].sqrt();
            assert!((f.mu[k] - mu[k]).abs() < 3.0 * se, "mean {k}");
            // the sd of an sd estimate is about sd/sqrt(2n): 3.5 % here, so 12 % is 3.4 of them
            assert!(
                (f.omega[(k, k)].sqrt() / sd[k] - 1.0).abs() < 0.12,
                "sd {k}"
            );
        }
        let r = f.omega[(0, 1)] / (f.omega[(0, 0)] * f.omega[(1, 1)]).sqrt();
        assert!((r - rho).abs() < 0.1, "{r}");

        // exact rigs: Ω = S/(n-1)
        let ys = [0.3, 1.1, -0.4, 0.9, 0.2];
        let exact: Vec<Obs> = ys
            .iter()
            .map(|&y| Obs {
                idx: vec![0],
                y: DVector::from_element(1, y),
                c: DMatrix::from_element(1, 1, 1e-14),
            })
            .collect();
        let f = em(&exact, 1, true, None);
        let m = ys.iter().sum::<f64>() / 5.0;
        let s2 = ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / 4.0;
        assert!((f.mu[0] - m).abs() < 1e-9);
        assert!(
            (f.omega[(0, 0)] / s2 - 1.0).abs() < 1e-6,
            "{}",
            f.omega[(0, 0)] / s2
        );
    }

    /// A rig that did not fit a parameter is missing data: the other parameter's
    /// population is what the complete rigs alone give when the two are independent.
    #[test]
    fn a_rig_without_a_parameter_says_nothing_about_it() {
        let obs = vec![
            Obs {
                idx: vec![0, 1],
                y: DVector::from_vec(vec![1.0, 5.0]),
                c: DMatrix::identity(2, 2) * 1e-10,
            },
            Obs {
                idx: vec![0, 1],
                y: DVector::from_vec(vec![2.0, 7.0]),
                c: DMatrix::identity(2, 2) * 1e-10,
            },
            Obs {
                idx: vec![0, 1],
                y: DVector::from_vec(vec![3.0, 6.0]),
                c: DMatrix::identity(2, 2) * 1e-10,
            },
            Obs {
                idx: vec![0],
                y: DVector::from_vec(vec![2.5]),
                c: DMatrix::identity(1, 1) * 1e-10,
            },
        ];
        let f = em(&obs, 2, false, None);
        assert!((f.mu[0] - 2.125).abs() < 1e-6, "{}", f.mu[0]);
        assert!((f.mu[1] - 6.0).abs() < 1e-6, "{}", f.mu[1]);
        // and its spread is the three complete rigs' unbiased variance, 1
        assert!((f.omega[(1, 1)] - 1.0).abs() < 1e-5, "{}", f.omega[(1, 1)]);
    }
}
