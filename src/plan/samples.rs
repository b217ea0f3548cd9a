//! Samples of today's uncertainty: the parameter values a robust plan must be good for.
//!
//! A fit's linearised covariance says how far the truth may be from the estimate only
//! where the cost is nearly quadratic over that distance. Where it is not — a parameter
//! the fit leaves undetermined (relative stderr of 50 % or more, or none), whose
//! linearised interval failed its check and was replaced by the likelihood one, or that
//! carries an interval or undetermined warning — the covariance is meaningless and the
//! samples come from the parameter's **profile (likelihood) interval** instead: stratified
//! over it (a Latin hypercube, one stratum per sample), log-uniformly when it is positive
//! and spans more than a factor of 2, uniformly otherwise, clipped to the fit's bounds.
//! The other parameters are drawn from the **covariance** of their block (a normal in
//! the fit's coordinates: log-normal for a log-space parameter), with their correlations;
//! the two groups are drawn independently (the correlation with an undetermined parameter
//! is a linearisation too). The draws are seeded ([`SEED`]): the same fit gives the same
//! samples.

use crate::fit::{Ci95Method, FitOutcome, WarningKind};
use crate::random::SplitMix64;
use nalgebra::DMatrix;

/// Seed of the draws.
pub const SEED: u64 = 0x005e_ed0f_9a11;

/// Default number of samples.
pub const DEFAULT_SAMPLES: usize = 48;

/// Fewest and most samples `plan --samples` accepts.
pub const SAMPLES_RANGE: (usize, usize) = (8, 256);

/// Relative stderr from which the covariance of a parameter counts as meaningless.
pub const UNSOUND_RELATIVE: f64 = 0.5;

/// Where a parameter's samples come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Spread {
    /// Stratified over its profile (likelihood) interval `[lo, hi]`, log-uniformly when
    /// `log`.
    Profile {
        /// Lower end, natural units.
        lo: f64,
        /// Upper end, natural units.
        hi: f64,
        /// Whether log-uniform.
        log: bool,
    },
    /// From the fit's covariance.
    Covariance,
}

impl Spread {
    /// Name in PLAN.json.
    pub fn name(&self) -> &'static str {
        match self {
            Spread::Profile { .. } => "profile",
            Spread::Covariance => "covariance",
        }
    }
}

/// The samples, in the order of the free parameters of the fit (`free`).
#[derive(Debug, Clone)]
pub struct Samples {
    /// Where each parameter's values come from.
    pub spread: Vec<Spread>,
    /// One point per sample: the free parameters' values, natural units.
    pub points: Vec<Vec<f64>>,
}

impl Samples {
    /// The parameters sampled from their profile intervals.
    pub fn profiled<'a>(&self, free: &'a [String]) -> Vec<&'a str> {
        free.iter()
            .zip(&self.spread)
            .filter(|(_, s)| matches!(s, Spread::Profile { .. }))
            .map(|(n, _)| n.as_str())
            .collect()
    }
}

/// Whether the fit's linearised covariance of `name` is meaningless (module docs).
pub fn unsound(fit: &FitOutcome, name: &str) -> bool {
    let e = &fit.params[name];
    let rel = e.stderr / e.value.abs();
    !(rel.is_finite() && rel < UNSOUND_RELATIVE)
        || e.ci95_method == Ci95Method::Likelihood
        || fit.warnings.iter().any(|w| {
            w.parameter.as_deref() == Some(name)
                && matches!(w.kind, WarningKind::Interval | WarningKind::Undetermined)
        })
}

/// The profile interval of an unsound parameter: FIT.json's `profiles` entry where it has
/// one, else its `ci95` (the likelihood interval when the linear one failed), each end
/// that is missing replaced by the bound; clipped to the bounds, widened to hold the
/// estimate.
fn profile_interval(fit: &FitOutcome, name: &str) -> (f64, f64) {
    let e = &fit.params[name];
    let (blo, bhi) = (e.bounds[0], e.bounds[1]);
    let ci = fit
        .profiles
        .get(name)
        .map(|p| p.ci95)
        .filter(|c| c.iter().any(|v| v.is_finite()))
        .unwrap_or(e.ci95);
    let pick = |v: f64, bound: f64| if v.is_finite() { v } else { bound };
    let mut lo = pick(ci[0], blo);
    let mut hi = pick(ci[1], bhi);
    if blo.is_finite() {
        lo = lo.max(blo);
    }
    if bhi.is_finite() {
        hi = hi.min(bhi);
    }
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        // Nothing usable: a factor of 10 either side of the estimate (or ±1 scale).
        let v = e.value;
        return if v > 0.0 {
            (v / 10.0, v * 10.0)
        } else {
            (v - 1.0, v + 1.0)
        };
    }
    (lo.min(e.value), hi.max(e.value))
}

/// `n` samples of the fit's uncertainty over its free parameters `free` (module docs).
pub fn draw(fit: &FitOutcome, free: &[String], n: usize) -> Samples {
    let mut rng = SplitMix64(SEED);
    let spread: Vec<Spread> = free
        .iter()
        .map(|name| {
            if unsound(fit, name) {
                let (lo, hi) = profile_interval(fit, name);
                Spread::Profile {
                    lo,
                    hi,
                    log: lo > 0.0 && hi / lo > 2.0,
                }
            } else {
                Spread::Covariance
            }
        })
        .collect();
    let p = free.len();
    let mut points = vec![vec![0.0; p]; n];
    // The profiled parameters: a Latin hypercube.
    for (i, s) in spread.iter().enumerate() {
        if let Spread::Profile { lo, hi, log } = *s {
            let mut strata: Vec<usize> = (0..n).collect();
            for k in (1..n).rev() {
                let j = (rng.next_u64() % (k as u64 + 1)) as usize;
                strata.swap(k, j);
            }
            for (pt, stratum) in points.iter_mut().zip(strata) {
                let u = (stratum as f64 + rng.uniform()) / n as f64;
                pt[i] = if log {
                    (lo.ln() + u * (hi.ln() - lo.ln())).exp()
                } else {
                    lo + u * (hi - lo)
                };
            }
        }
    }
    // The others: a correlated normal in the fit's coordinates.
    let sound: Vec<usize> = (0..p)
        .filter(|&i| spread[i] == Spread::Covariance)
        .collect();
    let k = sound.len();
    let names: Vec<&str> = sound.iter().map(|&i| free[i].as_str()).collect();
    // An undetermined coefficient samples as uncorrelated.
    let corr = super::fit_correlation(fit, &names).map(|v| if v.is_finite() { v } else { 0.0 });
    let l = corr
        .clone()
        .cholesky()
        .map(|c| c.l())
        .unwrap_or_else(|| DMatrix::identity(k, k));
    for pt in points.iter_mut() {
        let z: Vec<f64> = (0..k).map(|_| rng.normal()).collect();
        for (a, &i) in sound.iter().enumerate() {
            let x: f64 = (0..=a).map(|b| l[(a, b)] * z[b]).sum();
            let e = &fit.params[&free[i]];
            let v = if e.log_space && e.value > 0.0 {
                e.value * (x * e.stderr / e.value).exp()
            } else {
                e.value + x * e.stderr
            };
            let (blo, bhi) = (e.bounds[0], e.bounds[1]);
            let v = if blo.is_finite() { v.max(blo) } else { v };
            pt[i] = if bhi.is_finite() { v.min(bhi) } else { v };
        }
    }
    Samples { spread, points }
}
