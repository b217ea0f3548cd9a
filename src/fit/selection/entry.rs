//! The fit's two entry points, each with the diagnosis of a fit that does not explain
//! its traces ([`super::diagnose`]): a single structure ([`fit`]) and the structure
//! selection ([`select()`]). They sit above both, because the diagnosis scores the
//! effects that are off with the selection's own screen.

use super::{diagnose, select, single};
use crate::error::Error;
use crate::fit::evaluation::problem::Setup;
use crate::fit::output::outcome::FitOutcome;
use crate::fit::vocabulary::effects::Effect;
use crate::fit::vocabulary::settings::FitSettings;
use crate::model::State;
use crate::params::Rig;
use crate::trace::Trace;
use nalgebra::DVector;

/// Identifies the free parameters of `rig` from `traces` (see [`single::fit_with`]),
/// with the diagnosis where the fit is flagged.
pub fn fit(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    single::fit_with(rig, traces, settings, progress, Some(&*diagnosis(traces)))
}

/// The structure selection among `effects` (see [`select::select_with`]), its chosen
/// structure's fit with the diagnosis where that fit is flagged.
pub fn select(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    effects: &[Effect],
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    select::select_with(
        rig,
        traces,
        settings,
        effects,
        progress,
        // Called with the chosen structure's own settings (its effects freed), from which
        // the diagnosis scores the effects it left off.
        Some(&*diagnosis(traces)),
    )
}

/// The diagnosis of a flagged fit of `traces` that both entry points hand down.
fn diagnosis(traces: &[Trace]) -> Box<single::Diagnose<'_>> {
    Box::new(
        move |setup: &Setup,
              states: &[Vec<State>],
              theta: &DVector<f64>,
              cost: f64,
              s: &FitSettings| {
            diagnose::diagnose(setup, states, theta, cost, traces, s)
        },
    )
}
