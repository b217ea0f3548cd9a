//! One law for a fleet (`design --fleet population.json`, docs/fleet.md): the fleet's
//! population (its centre rig, spreads and correlation from `calibrate --population`)
//! becomes the design's uncertainty, in the same form a fit's covariance takes
//! ([`FitCovariance`]): the scenarios are the population's sigma points (±2 spreads on
//! the corners of the whitened cube, which contains about 95 % of a Gaussian
//! population for an error near linear in the parameters), and `--monte-carlo N` draws N
//! rigs from it. Beside it, the law designed for the centre rig alone is run on the
//! same draws, so the report says what robustness to the fleet buys. `--check-rigs`
//! runs both laws on the rigs of a `synth --fleet` truth file instead: rigs of the
//! *true* population, not of the fitted one.

use super::metrics::{evaluate_held, Metrics};
use super::uncertainty::{FitCovariance, FitParam, Uncertainty};
use super::{design, monte_carlo, DesignRequest, MonteCarlo, VERIFY_RTOL};
use crate::error::{Error, InputError};
use crate::law::Law;
use crate::params::Rig;
use crate::population::coords;
use crate::population::json::PopulationFile;
use crate::simulate::SimOptions;
use crate::stats::median;
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::path::Path;

/// The centre rig and the population as a design uncertainty. The centre rig is the
/// population's `rig` (every parameter; the population ones at their centre).
pub fn uncertainty(pop: &PopulationFile, what: &str) -> Result<(Rig, Uncertainty), InputError> {
    let mut rig = Rig::reference();
    for (name, &v) in &pop.rig {
        if Rig::info(name).is_ok() {
            rig.set(name, v)
                .map_err(|e| InputError::new(format!("{what}: rig.{name}: {e}")))?;
        }
    }
    rig.validate().map_err(|e| e.context(what))?;
    let names = &pop.correlation.names;
    let mut params = vec![];
    for name in names {
        let q = pop.params.get(name).ok_or_else(|| {
            InputError::new(format!(
                "{what}: correlation names {name}, which params lacks"
            ))
        })?;
        // log-normal where the population step made it so (crate::population::coords):
        // never for a parameter that may be negative, always for a log-scaled one
        let (must, may) = (
            coords::log_scaled(name)?,
            coords::log_capable(name)? && q.mean > 0.0,
        );
        if (q.log_space && !may) || (must && !q.log_space) {
            return Err(InputError::new(format!(
                "{what}: params.{name}.log_space is {}, but {name} {}",
                q.log_space,
                if must {
                    "is always modelled log-normal"
                } else {
                    "cannot be log-normal here"
                }
            )));
        }
        let log = q.log_space;
        if !(q.sd.is_finite() && q.sd >= 0.0 && q.mean.is_finite()) {
            return Err(InputError::new(format!(
                "{what}: params.{name}: mean and sd must be finite, sd >= 0"
            )));
        }
        params.push(FitParam {
            name: name.clone(),
            value: q.mean,
            sigma: q.sd,
            log,
        });
    }
    let p = names.len();
    let m = &pop.correlation.matrix;
    if m.len() != p || m.iter().any(|r| r.len() != p) {
        return Err(InputError::new(format!(
            "{what}: correlation.matrix is not {p} × {p}"
        )));
    }
    let correlation = DMatrix::from_fn(p, p, |a, b| m[a][b]);
    let cov = FitCovariance {
        params,
        correlation,
        intervals: vec![],
        notes: vec![format!(
            "robust to the fleet's population ({} rigs, {} flagged and left out of it): {}",
            pop.rigs.len(),
            pop.outliers.len(),
            names.join(", ")
        )],
    };
    cov.factor().map_err(|e| e.context(what))?;
    Ok((rig, Uncertainty::Fit(cov)))
}

/// The law designed for the centre rig alone (no uncertainty, no Monte Carlo, no
/// baseline): what the fleet law is compared with.
pub fn centre_law(centre: &Rig, req: &DesignRequest) -> Result<Law, Error> {
    let mut alone = req.clone();
    alone.monte_carlo = 0;
    alone.baseline = false;
    Ok(design(centre, &Uncertainty::None, &alone)?.law)
}

/// The centre rig's own law ([`centre_law`]) run on the same `n` draws (seed) as the
/// fleet law's Monte-Carlo check.
pub fn nominal_fate(
    centre: &Rig,
    fleet: &Uncertainty,
    req: &DesignRequest,
    law: &Law,
) -> Result<MonteCarlo, Error> {
    let rigs = fleet.sample(centre, req.monte_carlo, req.seed)?;
    let opts = SimOptions {
        rtol: VERIFY_RTOL,
        ..Default::default()
    };
    monte_carlo(&rigs, law, &req.target, &opts)
}

/// The rigs of a `synth --fleet` truth file.
#[derive(Debug, Clone)]
pub struct TruthRigs {
    /// Each rig without a planted defect, by name: the base rig with its drawn values.
    pub rigs: Vec<(String, Rig)>,
    /// The rigs with a planted defect, left out (they are not of the population a fleet
    /// law is designed for).
    pub defective: Vec<String>,
}

/// The rigs of a `synth --fleet` truth file (`DIR/truth.json`, or the file itself): its
/// base rig with each rig's drawn values on top (see [`TruthRigs`]).
pub fn truth_rigs(path: &Path) -> Result<TruthRigs, InputError> {
    let file = if path.is_dir() {
        path.join("truth.json")
    } else {
        path.to_path_buf()
    };
    let what = format!("--check-rigs {}", file.display());
    let text = std::fs::read_to_string(&file)
        .map_err(|e| InputError::new(format!("{what}: cannot read: {e}")))?;
    let t: crate::synth::fleet::Truth = serde_json::from_str(&text).map_err(|e| {
        InputError::new(format!("{what}: not a truth file of `synth --fleet` ({e})"))
    })?;
    let mut rig0 = Rig::reference();
    for (name, &x) in &t.base {
        rig0.set(name, x)
            .map_err(|e| InputError::new(format!("{what}: base.{name}: {e}")))?;
    }
    let mut out = vec![];
    let mut defective = vec![];
    for (name, r) in &t.rigs {
        if !r.defects.is_empty() {
            defective.push(name.clone());
            continue;
        }
        let mut rig = rig0;
        for (p, &x) in &r.params {
            rig.set(p, x)
                .map_err(|e| InputError::new(format!("{what}: rigs.{name}.{p}: {e}")))?;
        }
        rig.validate()
            .map_err(|e| InputError::new(format!("{what}: rigs.{name}: {e}")))?;
        out.push((name.clone(), rig));
    }
    if out.is_empty() {
        return Err(InputError::new(format!(
            "{what}: no rig without a planted defect"
        )));
    }
    Ok(TruthRigs {
        rigs: out,
        defective,
    })
}

/// How one law fares on a set of rigs.
#[derive(Debug, Clone, PartialEq)]
pub struct LawOnRigs {
    /// Rigs run.
    pub rigs: usize,
    /// Rigs that end locked within `±tol` (and hold, with a hold).
    pub within_tol: usize,
    /// Rigs whose simulation failed (counted outside).
    pub failed: usize,
    /// Median of `|stop error|`, m.
    pub stop_error_median: f64,
    /// Stop error of largest magnitude, signed, m.
    pub stop_error_worst: f64,
    /// Median settle time over the rigs that settle, s (NaN when none does).
    pub settle_median: f64,
    /// Longest settle time over the rigs that settle, s.
    pub settle_worst: f64,
    /// Rigs outside the band at the horizon (no settle time).
    pub unsettled: usize,
}

impl LawOnRigs {
    /// The share within `±tol`.
    pub fn fraction(&self) -> f64 {
        self.within_tol as f64 / self.rigs.max(1) as f64
    }
}

/// Runs `law` on every rig (at the verifying tolerance, in parallel; the figures do not
/// depend on the thread count).
pub fn law_on_rigs(rigs: &[Rig], law: &Law, req: &DesignRequest) -> LawOnRigs {
    let opts = SimOptions {
        rtol: VERIFY_RTOL,
        ..Default::default()
    };
    let runs: Vec<Option<Metrics>> = rigs
        .par_iter()
        .map(|r| {
            evaluate_held(r, law, &req.target, req.hold, &opts)
                .ok()
                .map(|x| x.0)
        })
        .collect();
    let ms: Vec<&Metrics> = runs.iter().flatten().collect();
    let holds = |m: &Metrics| match req.hold {
        None => true,
        Some(t) => m.hold.is_some_and(|h| h.held + 1e-9 >= t),
    };
    let within = ms
        .iter()
        .filter(|m| m.final_error.abs() <= req.target.tol && m.locked && holds(m))
        .count();
    let settles: Vec<f64> = ms.iter().filter_map(|m| m.settle_time).collect();
    LawOnRigs {
        rigs: rigs.len(),
        within_tol: within,
        failed: rigs.len() - ms.len(),
        stop_error_median: median(&ms.iter().map(|m| m.final_error.abs()).collect::<Vec<_>>()),
        stop_error_worst: ms.iter().map(|m| m.final_error).fold(0.0, |a: f64, e| {
            if e.abs() > a.abs() {
                e
            } else {
                a
            }
        }),
        settle_median: median(&settles),
        settle_worst: settles.iter().copied().fold(f64::NAN, f64::max),
        unsettled: ms.len() - settles.len(),
    }
}

/// One line of [`LawOnRigs`] for the terminal: `196 of 200 (98.0 %) within ±tol, |stop
/// error| median 3.1 µm (worst +52 µm), settle time median 1.08 s (longest 1.21 s)`.
pub fn describe(r: &LawOnRigs) -> String {
    let um = |x: f64| crate::numfmt::sig(x * 1e6, 2);
    let mut s = format!(
        "{} of {} ({:.1} %) within ±tol, |stop error| median {} µm (worst {}{} µm), settle time median {} s (longest {} s)",
        r.within_tol,
        r.rigs,
        100.0 * r.fraction(),
        um(r.stop_error_median),
        if r.stop_error_worst >= 0.0 { "+" } else { "" },
        um(r.stop_error_worst),
        crate::numfmt::sig(r.settle_median, 3),
        crate::numfmt::sig(r.settle_worst, 3),
    );
    if r.unsettled > 0 {
        s.push_str(&format!(
            ", {} outside the band at the horizon",
            r.unsettled
        ));
    }
    if r.failed > 0 {
        s.push_str(&format!(", {} could not be simulated", r.failed));
    }
    s
}
