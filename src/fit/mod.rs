//! Parameter identification: which rig reproduces the measured traces, and how well each
//! fitted parameter is known.
//!
//! The stages are sub-folders, each importing only those below it (a line, no import
//! back up; `git grep -n "crate::fit::" src/fit` shows every cross-stage path):
//!
//! 1. [`vocabulary`] — what every stage speaks: the [`settings`] (checked once), the
//!    [`verdict`] (warning kinds, gates, hints), the effects `select` may add, the records
//!    each stage fills ([`TraceFit`], [`ParamEstimate`], ...) and how their NaNs read back
//!    from JSON;
//! 2. [`evaluation`] — the weighted least-squares [`problem`] (transform, residuals,
//!    Jacobian), a trace's [`mod@replay`] through the model with the frozen-step runs, the
//!    [`noise`] levels, the per-trace [`schedule`], the tall-matrix kernels;
//! 3. [`solver`] — [`lm`] (a bounded Levenberg–Marquardt argmin `Solver`), [`nm`]
//!    (Nelder–Mead), the [`multistart`] points and the [`search`] that runs them;
//! 4. [`intervals`] — the linearised covariance and intervals ([`uncertainty`]), the
//!    between-trace covariance of a wrong model ([`between`]), [`profile`] likelihoods,
//!    each trace's [`leverage`], residual [`whiteness`], the [`score`] tests of the fixed
//!    parameters;
//! 5. [`assessment`] — the verdict on one optimum: intervals and parameter warnings
//!    ([`assess`]), the worst trace's [`misfit`], per-trace [`quality`], validation;
//! 6. [`output`] — FIT.json's [`outcome`], its reader and writer ([`json`]), the text
//!    [`report`];
//! 7. [`selection`] — a single fit of one structure ([`fit`], the stages in order) and
//!    the structure selection among the effects of docs/effects.md that runs it
//!    ([`select`]).
//!
//! This module only names them: the modules keep their flat paths (`fit::problem`,
//! `fit::lm`) for the code outside the fit.
//!
//! [`fit`] ties them together: every trace is replayed on one shared rig, each from its own
//! fitted initial position; the free parameters (in log space where they span decades) and
//! the initial positions minimise `½ Σ ((model − measured)/σ)²`; the covariance at the
//! optimum is `s² (JᵀJ)⁻¹` with the residual variance `s²`.
//!
//! Determinism: all randomness is seeded, all parallel work (rayon) is collected in a fixed
//! order, nothing depends on time; the outcome is identical for any thread count.

pub mod assessment;
pub mod evaluation;
pub mod intervals;
pub mod output;
pub mod selection;
pub mod solver;
pub mod vocabulary;
use assessment::validate;
pub use assessment::{assess, misfit, quality};
pub use evaluation::{noise, problem, replay, schedule};
pub use intervals::{between, leverage, profile, score, uncertainty, whiteness};
pub use output::{json, outcome, report};
pub use selection::{diagnose, select};
pub use solver::{lm, multistart, nm, search};
pub use vocabulary::{settings, verdict};

pub use json::{read_fit_json, to_json_string, write_fit_json};
pub use outcome::{
    Ci95Method, Correlation, FitOutcome, ParamEstimate, Profile, SelectionRow, StartSummary,
    TraceFit,
};
pub use quality::MISFIT_RMSE;
pub use replay::{replay, replay_at, replay_fitted, replay_law, replay_with};
pub use search::{lm_ftol, MULTISTART_FINISH, MULTISTART_PROBE_LM, MULTISTART_PROBE_NM};
pub use settings::{
    Chosen, FitSettings, FitSettingsPatch, Method, SelectMode, SettingsError, SettingsRecord,
    DEFAULT_FIT_RTOL,
};
pub use uncertainty::{FINAL_FD_STEP, FINAL_RTOL};
pub use validate::validate_traces;
pub use verdict::MISFIT_VARIANCE;
pub use verdict::{Gate, Hint, Verdict, Warning, WarningKind};

pub use selection::entry::fit;

use crate::error::Error;
use crate::params::Rig;
use crate::trace::Trace;

/// A fit as `pneuhyd fit` runs it, for every front end (the CLI and the Python package):
/// the joint fit of `traces` on `rig`, with the forward selection among `effects` when
/// any are given ([`selection::entry::select`]), then the fitted rig checked on the `validation`
/// traces (only their `y0` fitted; [`validate_traces`]).
pub fn fit_and_validate(
    rig: &Rig,
    traces: &[Trace],
    validation: &[Trace],
    settings: &FitSettings,
    effects: &[select::Effect],
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    let mut out = if effects.is_empty() {
        fit(rig, traces, settings, progress)?
    } else {
        selection::entry::select(rig, traces, settings, effects, progress)?
    };
    if !validation.is_empty() {
        let fitted = out.laid_over(*rig)?;
        out.validation = validate_traces(&fitted, validation, settings)?;
    }
    Ok(out)
}
