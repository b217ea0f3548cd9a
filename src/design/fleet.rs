//! One law for a fleet (`design --fleet population.json`, docs/fleet.md): the fleet's
//! population (its centre rig, spreads and correlation from `calibrate --population`)
//! becomes the design's uncertainty, in the same form a fit's covariance takes
//! ([`FitCovariance`]): the scenarios are the population's sigma points (±2 spreads on
//! the corners of the whitened cube, which contains about 95 % of a Gaussian
//! population for an error near linear in the parameters), and `--monte-carlo N` draws N
//! rigs from it. Beside it, the law designed for the centre rig alone is run on the
//! same draws, so the report says what robustness to the fleet buys.

use super::uncertainty::{FitCovariance, FitParam, Uncertainty};
use super::{design, monte_carlo, DesignRequest, MonteCarlo, VERIFY_RTOL};
use crate::error::{Error, InputError};
use crate::params::Rig;
use crate::population::json::PopulationFile;
use crate::simulate::SimOptions;
use nalgebra::DMatrix;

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
        let log = Rig::info(name)?.log_scale && q.mean > 0.0;
        if log != q.log_space {
            return Err(InputError::new(format!(
                "{what}: params.{name}.log_space is {}, but pneuhyd models {name} {}",
                q.log_space,
                if log { "log-normal" } else { "normal" }
            )));
        }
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

/// The law designed for the centre rig alone, run on the same `n` draws (seed) as the
/// fleet law's Monte-Carlo check.
pub fn nominal_fate(
    centre: &Rig,
    fleet: &Uncertainty,
    req: &DesignRequest,
) -> Result<MonteCarlo, Error> {
    let mut alone = req.clone();
    alone.monte_carlo = 0;
    alone.baseline = false;
    let d = design(centre, &Uncertainty::None, &alone)?;
    let rigs = fleet.sample(centre, req.monte_carlo, req.seed)?;
    let opts = SimOptions {
        rtol: VERIFY_RTOL,
        ..Default::default()
    };
    monte_carlo(&rigs, &d.law, &req.target, &opts)
}
