//! Validation traces: how well a fitted rig reproduces traces it was not fitted to.

use super::quality;
use crate::error::{Error, InputError};
use crate::fit::evaluation::problem::{self, Evaluator, Setup, Y0_UNIT};
use crate::fit::intervals::uncertainty;
use crate::fit::solver::search::solve;
use crate::fit::vocabulary::records::TraceFit;
use crate::fit::vocabulary::settings::{FitSettings, Method};
use crate::params::Rig;
use crate::simulate::SimOptions;
use crate::trace::Trace;
use rayon::prelude::*;
use std::sync::atomic::AtomicU64;

/// How well a fitted rig reproduces traces it was not fitted to: only each trace's `y0`
/// (and, replayed `auto` with an isolated jump, its command phase: a property of the
/// logging, not of the rig) is fitted; RMSE and noise per channel as for fitted traces.
pub fn validate_traces(
    fitted: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
) -> Result<Vec<TraceFit>, Error> {
    settings.validate().map_err(InputError::from)?;
    let opts = SimOptions {
        rtol: settings.rtol,
        ..Default::default()
    };
    let failed = |e: problem::EvalError| Error::Input(InputError::new(format!("validation: {e}")));
    // Each trace is its own one-coordinate problem: side by side, returned (and the first
    // bad one named) in the given order.
    let one = |tr: &Trace| -> Result<TraceFit, Error> {
        // A fit of nothing but y0: every rig parameter fixed.
        let (mut setup, _) = Setup::new_y0_only(fitted, tr, &settings.noise, opts)?;
        if !settings.sensor_offsets {
            setup
                .traces
                .iter_mut()
                .for_each(|t| t.keep_absolute_pressures());
        }
        let sims = AtomicU64::new(0);
        let x0 = setup.theta0();
        // The start is checked once; the search begins with that run, and the assessment
        // with the search's run at its end (the fit's own hand-over, `fit::search`).
        let at_start = Evaluator::new(&setup, &sims, None)
            .nominal(&x0)
            .map_err(failed)?;
        let run = solve(
            Evaluator::new(&setup, &sims, None).with_nominal(at_start),
            &x0,
            Method::LevenbergMarquardt,
            0,
        )
        .map_err(|e| Error::Input(InputError::new(format!("validation: {e}"))))?;
        let ev = Evaluator::new(&setup, &sims, None);
        let ev = match &run.at_end {
            Some(n) if n.theta == run.theta => ev.with_nominal(std::sync::Arc::clone(n)),
            _ => ev,
        };
        let nom = ev.nominal(&run.theta).map_err(failed)?;
        // The y0 column from the sensitivities, as in a fit (differences only where
        // they do not cover the trace).
        let u = ev
            .jacobian(&run.theta, false, problem::FD_STEP)
            .ok()
            .map(|j| {
                // The eliminated pressure offsets cost degrees of freedom as in a fit.
                let n_offsets = setup.traces.iter().map(|t| t.n_offsets()).sum();
                uncertainty::with_eliminated(uncertainty::from_jacobian(&j, &nom.r), n_offsets)
            });
        let td = &setup.traces[0];
        let stats = quality::channel_stats(td, &nom.states[0]);
        Ok(quality::trace_fit(
            td,
            &stats,
            setup.y0_at(&run.theta, 0),
            u.as_ref().map_or(f64::NAN, |u| u.stderr[0] * Y0_UNIT),
            setup.phase_index(0).map(|i| {
                let se = u.as_ref().map_or(f64::NAN, |u| u.stderr[i]);
                (run.theta[i], se)
            }),
        ))
    };
    // Collected whole before the first error is taken, so the one named is the first in
    // the given order whatever the threads (rayon's own `Result` collect keeps whichever
    // failed first in time).
    let all: Vec<Result<TraceFit, Error>> = traces.par_iter().map(one).collect();
    all.into_iter().collect()
}
