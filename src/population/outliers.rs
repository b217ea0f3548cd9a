//! Which rigs the population does not explain.
//!
//! A rig's score is its Mahalanobis distance from the population **with its own
//! uncertainty included**: `d² = rᵀ (Ω + C_i + V_μ)⁻¹ r`, `r = y_i − μ` over the
//! parameters it fitted, where `μ, Ω` are fitted **without** that rig (a leave-one-rig-out
//! predictive check: a rig cannot hide by pulling the population towards itself) and
//! `V_μ` is the mean's uncertainty. For exact rigs `d²` is Hotelling's T² of a new
//! observation, so its tail is that of `F(k, m − k)` (`k` parameters, `m` rigs in the
//! fit); that is the p-value used (χ²ₖ above [`LOO_MAX`] rigs, where the population is
//! fitted once and each rig scored in-sample, its own weight in the fit being at most
//! 1 %).
//!
//! A rig odd in one parameter only is diluted in a `d²` over all of them, so each
//! parameter is also tested alone: `t_j = r_j / √V_jj` against Student's t with `m − 1`
//! degrees of freedom (the normal above [`LOO_MAX`]), Bonferroni over the `k`
//! parameters. With a diagonal population (too few rigs for a full covariance) the
//! parameters are modelled independent and the per-parameter test is the only one; with
//! a full one the rig's p-value is twice the smaller of the two (Bonferroni over the two
//! tests). A rig is flagged when its p-value is below `ALPHA / n` (Bonferroni over the
//! `n` rigs: a fleet without odd rigs gets a false flag in at most 5 % of fleets). The
//! flagged rigs are left out and the population refitted until the flags no longer
//! change (an aerated rig would otherwise widen the spread enough to hide a second odd
//! one).

use super::em::{em, spd_inverse, EmFit, Obs};
use super::stats::{chi2_sf, f_sf, t2_sf};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Family-wise false-flag rate of a fleet without odd rigs.
pub const ALPHA: f64 = 0.05;

/// Up to this many rigs every rig is scored against a fit without it; above, in-sample.
pub const LOO_MAX: usize = 100;

/// Rounds of flag-and-refit at most.
const MAX_ROUNDS: usize = 20;

/// One rig's score.
#[derive(Debug, Clone)]
pub struct Score {
    /// `d²`.
    pub d2: f64,
    /// Its tail probability.
    pub p_value: f64,
    /// The residual `y − μ` (fitted coordinates) and its predictive variances, per
    /// parameter the rig fitted.
    pub z: Vec<(usize, f64, f64)>,
    /// Whether the p-value is below the threshold.
    pub flag: bool,
}

/// The screened population.
#[derive(Debug, Clone)]
pub struct Screened {
    /// The population fitted on the rigs not flagged.
    pub fit: EmFit,
    /// Each rig's score, in input order.
    pub scores: Vec<Score>,
    /// The threshold on the p-value.
    pub threshold: f64,
    /// Rounds of flag-and-refit taken.
    pub rounds: usize,
}

fn score(o: &Obs, f: &EmFit, m: usize, out_of_sample: bool, full: bool, threshold: f64) -> Score {
    let k = o.idx.len();
    let r = DVector::from_fn(k, |a, _| o.y[a] - f.mu[o.idx[a]]);
    let mut v = DMatrix::from_fn(k, k, |a, b| f.omega[(o.idx[a], o.idx[b])]) + &o.c;
    if out_of_sample {
        v += DMatrix::from_fn(k, k, |a, b| f.v_mu[(o.idx[a], o.idx[b])]);
    }
    let d2 = spd_inverse(&v).map_or(f64::INFINITY, |vi| (r.transpose() * vi * &r)[(0, 0)]);
    let omnibus = if out_of_sample && m > k + 1 {
        let (kf, mf) = (k as f64, m as f64);
        f_sf(d2 * (mf - kf) / (kf * (mf - 1.0)), kf, mf - kf)
    } else {
        chi2_sf(d2, k)
    };
    let single = (0..k)
        .map(|a| {
            let t = r[a] / v[(a, a)].sqrt();
            if out_of_sample && m > 2 {
                t2_sf(t, (m - 1) as f64)
            } else {
                chi2_sf(t * t, 1)
            }
        })
        .fold(1.0, f64::min)
        * k as f64;
    let p_value = if full {
        2.0 * omnibus.min(single)
    } else {
        single
    }
    .min(1.0);
    let z = (0..k).map(|a| (o.idx[a], r[a], v[(a, a)])).collect();
    Score {
        d2,
        p_value,
        z,
        flag: p_value < threshold,
    }
}

/// Fits the population and flags the rigs it does not explain (module docs). `obs` are
/// the usable rigs; every parameter is fitted by at least two of them.
pub fn screen(obs: &[Obs], p: usize, full: bool) -> Screened {
    let n = obs.len();
    let threshold = ALPHA / n as f64;
    let mut flags = vec![false; n];
    let mut rounds = 0;
    loop {
        rounds += 1;
        let keep: Vec<Obs> = obs
            .iter()
            .zip(&flags)
            .filter(|(_, &f)| !f)
            .map(|(o, _)| o.clone())
            .collect();
        let fit = em(&keep, p, full, None);
        let m = keep.len();
        let loo = n <= LOO_MAX;
        let scores: Vec<Score> = (0..n)
            .into_par_iter()
            .map(|i| {
                if flags[i] {
                    score(&obs[i], &fit, m, true, full, threshold)
                } else if loo && m > 2 {
                    let others: Vec<Obs> = obs
                        .iter()
                        .enumerate()
                        .filter(|&(j, _)| j != i && !flags[j])
                        .map(|(_, o)| o.clone())
                        .collect();
                    if !covers(&others, p) {
                        return score(&obs[i], &fit, m, false, full, threshold);
                    }
                    let f = em(&others, p, full, Some((&fit.mu, &fit.omega)));
                    score(&obs[i], &f, m - 1, true, full, threshold)
                } else {
                    score(&obs[i], &fit, m, false, full, threshold)
                }
            })
            .collect();
        let new: Vec<bool> = scores.iter().map(|s| s.flag).collect();
        // more than half flagged: no population to speak of; keep the last clean fit
        let too_many = new.iter().filter(|&&f| f).count() * 2 > n;
        if new == flags || too_many || rounds >= MAX_ROUNDS || !covers_kept(obs, &new, p) {
            return Screened {
                fit,
                scores,
                threshold,
                rounds,
            };
        }
        flags = new;
    }
}

/// Whether every parameter is fitted by at least two of these rigs.
pub fn covers(obs: &[Obs], p: usize) -> bool {
    (0..p).all(|k| obs.iter().filter(|o| o.idx.contains(&k)).count() >= 2)
}

fn covers_kept(obs: &[Obs], flags: &[bool], p: usize) -> bool {
    let keep: Vec<Obs> = obs
        .iter()
        .zip(flags)
        .filter(|(_, &f)| !f)
        .map(|(o, _)| o.clone())
        .collect();
    covers(&keep, p)
}
