//! A single fit of one model structure: the stages in order, from the settings checked
//! to the outcome ([`fit_with`]). Structure selection ([`super::select`]) runs it on each
//! structure it keeps; the front ends reach it through [`super::entry`], with the diagnosis.

use crate::error::{Error, InputError};
use crate::fit::assessment::{assess, misfit, quality};
use crate::fit::evaluation::problem::Setup;
use crate::fit::intervals::{per_trace, profile, score};
use crate::fit::output::outcome::{self, FitOutcome};
use crate::fit::solver::search;
use crate::fit::vocabulary::settings::{FitSettings, SettingsRecord};
use crate::fit::vocabulary::verdict::{Verdict, Warning, WarningKind, MISFIT_VARIANCE};
use crate::params::Rig;
use crate::simulate::SimOptions;
use crate::trace::Trace;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// Where a flagged fit misses, from its setup, fitted states, optimum, cost and settings
/// (see [`fit_with`]).
pub type Diagnose<'a> = dyn Fn(
        &Setup,
        &[Vec<crate::model::State>],
        &nalgebra::DVector<f64>,
        f64,
        &FitSettings,
    ) -> Result<Option<crate::fit::vocabulary::diagnosis::Diagnosis>, Error>
    + 'a;

/// A [`Diagnose`] as the fit borrows it.
pub type Diagnoser<'a> = &'a Diagnose<'a>;

/// Identifies the free parameters of `rig` from `traces` (one shared rig; each trace
/// replayed from its own fitted `y0`), with uncertainty, warnings and per-trace quality.
/// `progress` (optional) counts simulations. Bad settings or traces, and a start rig
/// that cannot be replayed, are [`Error::Input`] (one line naming the cause); trial points
/// whose simulation fails are rejected by the solver, not fatal.
///
/// The pipeline: the [`FitSettings`] checked → [`Setup`] built → [`search`] (solver,
/// multi-start) → [`assess`] (covariance, intervals, parameter warnings) → [`quality`]
/// (per-trace residual statistics) → [`profile`]s → [`outcome::FitOutcome`].
///
/// `diagnoser`, where given, is asked where a flagged fit misses (FIT.json `diagnosis`);
/// [`super::entry::fit`] gives the one of [`super::diagnose`], which reuses the
/// selection's screen and so sits above this file.
pub fn fit_with(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    progress: Option<&indicatif::ProgressBar>,
    diagnoser: Option<Diagnoser<'_>>,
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
    let diagnosis = match diagnoser {
        Some(d) if flagged => d(&setup, &a.nominal.states, &win.theta, cost, settings)?,
        _ => None,
    };
    let fitted = setup.rig_at(&win.theta).map_err(Error::Input)?;
    let status = Verdict::of(win.converged, &warnings);
    let per_trace = per_trace::estimates(
        &setup,
        &win.theta,
        &a.u,
        &per_trace::Covariances {
            white: &a.u.cov,
            coloured: &a.cov_c,
            use_coloured: a.coloured,
        },
    );
    let mut params = a.params;
    for p in &setup.per_trace {
        if let Some(est) = per_trace.get(&p.name) {
            params.insert(p.name.clone(), per_trace::mean_estimate(p, est));
        }
    }
    Ok(FitOutcome {
        status,
        correlation: per_trace::correlation(&setup, &win.theta, &a.u),
        per_trace,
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
        params,
        selection: vec![],
        whiteness: a.whiteness,
        score_tests: a.score_tests,
        without_trace,
        diagnosis,
    })
}

/// The least-squares problem of `traces` under `settings` (sensor offsets eliminated or
/// kept as the settings say), with the set-up's warnings.
pub(crate) fn problem_setup(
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
    let (mut setup, warnings) = Setup::new_per_trace(
        rig,
        fitted,
        &settings.free,
        &settings.per_trace,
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
