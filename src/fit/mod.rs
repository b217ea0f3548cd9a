//! Parameter identification: which rig reproduces the measured traces, and how well each
//! fitted parameter is known.
//!
//! [`fit`] conducts a pipeline, one module a stage:
//! [`settings`] (what to fit, checked once) → [`problem`] (the weighted least-squares
//! problem) → [`search`] (solver and multi-start) → [`assess`] (covariance, intervals,
//! parameter warnings) → [`quality`] (per-trace residual statistics) → [`outcome`]
//! (FIT.json's types). The stages use:
//!
//! * [`lm`] — a bounded Levenberg–Marquardt least-squares solver (an argmin `Solver`);
//! * [`uncertainty`] — the linearised covariance, intervals and identifiability warnings;
//! * [`mod@replay`] — a trace's recorded throttle replayed through the model, with the
//!   frozen-step runs that free finite-difference Jacobians of step-selection noise;
//! * [`noise`] — the noise level of a channel estimated from the data;
//! * [`problem`] — the weighted least-squares problem (transform, residuals, Jacobian);
//! * [`multistart`], [`nm`], [`profile`] — start points, the Nelder–Mead driver, profile
//!   likelihood intervals;
//! * [`json`], [`report`] — FIT.json and the text report;
//! * [`select`] — structure selection among the effects of docs/effects.md (`--select`);
//! * [`whiteness`] — Ljung–Box per trace and channel, the coloured-residual covariance;
//! * [`verdict`] — structured warnings, the verdict of a fit, `--fail-on` gates, hints.
//! * [`leverage`] — each trace's share of the information about each rig parameter;
//! * [`between`] — the leave-one-trace-out (between-trace) covariance of a wrong model;
//! * [`score`] — score tests of the fixed parameters (is one held at a wrong value?).
//!
//! [`fit`] ties them together: every trace is replayed on one shared rig, each from its own
//! fitted initial position; the free parameters (in log space where they span decades) and
//! the initial positions minimise `½ Σ ((model − measured)/σ)²`; the covariance at the
//! optimum is `s² (JᵀJ)⁻¹` with the residual variance `s²`.
//!
//! Determinism: all randomness is seeded, all parallel work (rayon) is collected in a fixed
//! order, nothing depends on time; the outcome is identical for any thread count.

pub mod assess;
pub mod between;
pub mod diagnose;
pub mod json;
pub mod leverage;
pub mod lm;
pub mod misfit;
pub mod multistart;
pub mod nm;
pub mod noise;
pub mod outcome;
pub mod problem;
pub mod profile;
pub mod quality;
pub mod replay;
pub mod report;
pub mod schedule;
pub mod score;
pub mod search;
pub mod select;
pub mod settings;
mod tall;
mod tsqr;
pub mod uncertainty;
mod validate;
pub mod verdict;
pub mod whiteness;

pub use assess::{FINAL_FD_STEP, FINAL_RTOL, MISFIT_VARIANCE};
pub use json::{read_fit_json, to_json_string, write_fit_json};
pub use outcome::{
    Correlation, FitOutcome, ParamEstimate, Profile, SelectionRow, StartSummary, TraceFit,
};
pub use quality::MISFIT_RMSE;
pub use replay::{replay, replay_at, replay_fitted, replay_law, replay_with};
pub use search::{lm_ftol, MULTISTART_FINISH, MULTISTART_PROBE_LM, MULTISTART_PROBE_NM};
pub use settings::{
    Chosen, FitSettings, FitSettingsPatch, Method, SelectMode, SettingsError, SettingsRecord,
    DEFAULT_FIT_RTOL,
};
pub use validate::validate_traces;
pub use verdict::{Gate, Hint, Verdict, Warning, WarningKind};

use crate::error::{Error, InputError};
use crate::params::Rig;
use crate::simulate::SimOptions;
use crate::trace::Trace;
use problem::Setup;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// A fit as `pneuhyd fit` runs it, for every front end (the CLI and the Python package):
/// the joint fit of `traces` on `rig`, with the forward selection among `effects` when
/// any are given ([`select::select`]), then the fitted rig checked on the `validation`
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
        select::select(rig, traces, settings, effects, progress)?
    };
    if !validation.is_empty() {
        let fitted = out.laid_over(*rig)?;
        out.validation = validate_traces(&fitted, validation, settings)?;
    }
    Ok(out)
}

/// Identifies the free parameters of `rig` from `traces` (one shared rig; each trace
/// replayed from its own fitted `y0`), with uncertainty, warnings and per-trace quality.
/// `progress` (optional) counts simulations. Bad settings or traces, and a start rig
/// that cannot be replayed, are [`Error::Input`] (one line naming the cause); trial points
/// whose simulation fails are rejected by the solver, not fatal.
///
/// The pipeline: [`settings`] checked → [`problem::Setup`] built → [`search`] (solver,
/// multi-start) → [`assess`] (covariance, intervals, parameter warnings) → [`quality`]
/// (per-trace residual statistics) → [`profile`]s → [`outcome::FitOutcome`].
pub fn fit(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    settings.validate().map_err(InputError::from)?;
    let excluded = settings
        .choose_traces(traces)
        .map_err(InputError::from)?
        .excluded;
    let (setup, start_warnings) = problem_setup(rig, traces, settings)?;
    let mut warnings: Vec<Warning> = start_warnings
        .into_iter()
        .map(|t| Warning::new(WarningKind::Start, t))
        .collect();
    let sims = AtomicU64::new(0);
    let x0 = setup.theta0();
    let at_start = search::check_start(&setup, &x0, &sims, progress)?;

    let found = search::search(&setup, &x0, at_start, settings, &sims, progress)?;
    let win = found.winner();
    let a = assess::assess(&setup, win, settings, &sims, progress)?;
    warnings.extend(a.interval_warnings.iter().cloned());
    warnings.extend(a.colour_warnings.iter().cloned());
    warnings.extend(a.score_tests.iter().map(score::warning));
    if found.starts.len() > 1 {
        warnings.extend(search::multistart_warnings(&setup, &found, &a.u.stderr));
    }
    warnings.extend(assess::parameter_warnings(&setup, win, &a));
    let mut quality = quality::trace_fits(&setup, &a.nominal.states, &win.theta, &a.u.stderr);
    // Where one trace carries a misfit the others do not share, what they say without it.
    let without_trace = misfit::without_worst_trace(
        &setup,
        &win.theta,
        &a.nominal.r,
        settings,
        &sims,
        progress,
        &quality.warnings,
        &a.u.stderr,
        &a.trace_leverage,
    );
    warnings.extend(std::mem::take(&mut quality.warnings));
    if let Some(w) = &without_trace {
        warnings.push(w.warning(setup.traces.len()));
    }
    for (t, lev) in quality.traces.iter_mut().zip(&a.trace_leverage) {
        t.leverage = lev.clone();
    }

    let mut profiles = BTreeMap::new();
    for name in &settings.profile {
        let name = name.trim();
        let i = setup
            .free
            .iter()
            .position(|p| p.name == name)
            .expect("validated: profiled parameters are free");
        let pr = profile::profile(&setup, &sims, progress, &win.theta, i, &a.u, settings);
        if pr.ci95.iter().any(|v| v.is_nan()) {
            warnings.push(
                Warning::new(
                    WarningKind::Profile,
                    format!(
                        "the profile likelihood of {name} does not reach the 95% level on {} \
                         side(s) within the grid: the data do not bound it there",
                        pr.ci95.iter().filter(|v| v.is_nan()).count()
                    ),
                )
                .parameter(name),
            );
        }
        profiles.insert(name.to_string(), pr);
    }

    // A fit that does not explain its traces says where and what it misses.
    let flagged = a.u.s2 > MISFIT_VARIANCE
        || warnings
            .iter()
            .any(|w| matches!(w.kind, WarningKind::ChannelMisfit | WarningKind::Mismatch));
    let cost = 0.5 * a.nominal.r.norm_squared();
    let diagnosis = if flagged {
        diagnose::diagnose(
            &setup,
            &a.nominal.states,
            &win.theta,
            cost,
            traces,
            settings,
        )?
    } else {
        None
    };
    let fitted = setup.rig_at(&win.theta).map_err(Error::Input)?;
    let nf = setup.free.len();
    let status = Verdict::of(win.converged, &warnings);
    Ok(FitOutcome {
        status,
        correlation: Correlation {
            names: setup.free.iter().map(|p| p.name.clone()).collect(),
            matrix: (0..nf)
                .map(|r| (0..nf).map(|c| a.u.correlation[(r, c)]).collect())
                .collect(),
        },
        rmse_position_m: quality.rmse_position_m,
        converged: win.converged,
        reason: win.reason.clone(),
        traces: quality.traces,
        validation: vec![],
        warnings,
        iterations: win.iterations,
        simulations: sims.load(Ordering::Relaxed),
        settings: SettingsRecord {
            excluded,
            ..outcome::settings_record(settings, &setup)
        },
        version: env!("CARGO_PKG_VERSION").to_string(),
        rig: fitted
            .listed()
            .into_iter()
            .map(|(name, value)| (name.to_string(), value))
            .collect(),
        cost: 0.5 * a.nominal.r.norm_squared(),
        n_residuals: setup.m,
        dof: a.u.dof,
        residual_variance: a.u.s2,
        condition_number: a.u.condition_number,
        starts: found.summaries(&setup),
        profiles,
        params: a.params,
        selection: vec![],
        whiteness: a.whiteness,
        score_tests: a.score_tests,
        without_trace,
        diagnosis,
    })
}

/// The least-squares problem of `traces` under `settings` (sensor offsets eliminated or
/// kept as the settings say), with the set-up's warnings.
fn problem_setup(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
) -> Result<(Setup, Vec<String>), InputError> {
    let opts = SimOptions {
        rtol: settings.rtol,
        ..Default::default()
    };
    let chosen = settings.choose_traces(traces)?;
    let kept: Vec<Trace>;
    let fitted: &[Trace] = if chosen.excluded.is_empty() {
        traces
    } else {
        kept = chosen.traces.iter().map(|t| (*t).clone()).collect();
        &kept
    };
    let (mut setup, warnings) = Setup::new(
        rig,
        fitted,
        &settings.free,
        &settings.bounds,
        &settings.noise,
        opts,
    )?;
    // A weight w divides the trace's noise variance: σ → σ/√w for each of its channels,
    // so its residuals count w times as much in the cost and in the covariance.
    for (t, w) in setup.traces.iter_mut().zip(&chosen.weights) {
        if *w != 1.0 {
            t.channels.iter_mut().for_each(|c| c.sigma /= w.sqrt());
        }
    }
    if !settings.sensor_offsets {
        setup
            .traces
            .iter_mut()
            .for_each(|t| t.keep_absolute_pressures());
    }
    Ok((setup, warnings))
}
