//! Parameter identification (issue 4): which rig reproduces the measured traces, and how
//! well each fitted parameter is known.
//!
//! * [`lm`] — a bounded Levenberg–Marquardt least-squares solver (an argmin `Solver`);
//! * [`uncertainty`] — the linearised covariance, intervals and identifiability warnings;
//! * [`replay`] — a trace's recorded throttle replayed through the model, with the
//!   frozen-step runs that free finite-difference Jacobians of step-selection noise;
//! * [`noise`] — the noise level of a channel estimated from the data;
//! * [`problem`] — the weighted least-squares problem (transform, residuals, Jacobian);
//! * [`multistart`], [`nm`], [`profile`] — start points, the Nelder–Mead driver, profile
//!   likelihood intervals;
//! * [`json`], [`report`] — FIT.json and the text report.
//!
//! [`fit`] ties them together: every trace is replayed on one shared rig, each from its own
//! fitted initial position; the free parameters (in log space where they span decades) and
//! the initial positions minimise `½ Σ ((model − measured)/σ)²`; the covariance at the
//! optimum is `s² (JᵀJ)⁻¹` with the residual variance `s²`.
//!
//! Determinism: all randomness is seeded, all parallel work (rayon) is collected in a fixed
//! order, nothing depends on time; the outcome is identical for any thread count.

pub mod json;
pub mod lm;
pub mod multistart;
pub mod nm;
pub mod noise;
pub mod problem;
pub mod profile;
pub mod replay;
pub mod report;
pub mod uncertainty;

pub use json::{read_fit_json, to_json_string, write_fit_json};
pub use replay::{replay, replay_law, replay_with};

use crate::error::{Error, InputError};
use crate::params::Rig;
use crate::simulate::SimOptions;
use crate::trace::{Channel, Trace};
use json::nullable;
use nalgebra::DVector;
use problem::{Evaluator, Setup, Y0_UNIT};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};

/// Default relative tolerance of the simulations during the search. The residual runs
/// must be far more accurate than the sensors: at 1e-7 the model error on the test
/// traces is below 2e-4 of the noise level. The search Jacobian (forward frozen-step
/// differences) is then good to ~1e-3 relative, plenty for the solver; the covariance
/// uses a more precise one ([`FINAL_RTOL`]).
pub const DEFAULT_FIT_RTOL: f64 = 1e-7;

/// Relative tolerance of the runs behind the final Jacobian (the covariance). The
/// derivative of the discrete solution differs from the exact one by up to `~1e4·rtol`
/// relative on the lightly damped oil-column dynamics (measured on the test traces: 1.5e-3
/// at 1e-7, 1.6e-4 at 1e-8, 2e-5 at 1e-9), so 1e-10 gives a few 1e-6; central
/// differences remove the truncation error of forward ones (the ringing after a lock
/// makes the second derivative in `ln e_oil` large).
pub const FINAL_RTOL: f64 = 1e-10;

/// Central-difference step in θ of the final Jacobian.
pub const FINAL_FD_STEP: f64 = 1e-4;

/// Residual variance (in units of the noise variance) above which the fit warns that the
/// model does not explain the data. A right model gives 1 within the accuracy of the
/// noise estimates: each robust σ is good to about 3% (2000 samples), so the variance
/// pooled over a fit's channels to about 1.5%.
pub const MISFIT_VARIANCE: f64 = 1.1;

/// RMSE of a channel, in units of its noise level, above which the fit warns about that
/// trace and channel.
pub const MISFIT_RMSE: f64 = 1.25;

/// Levenberg–Marquardt iterations of each multi-start probe run.
pub const MULTISTART_PROBE_LM: usize = 15;

/// Nelder–Mead iterations of each multi-start probe run.
pub const MULTISTART_PROBE_NM: usize = 400;

/// How many of the best probe runs are continued to convergence.
pub const MULTISTART_FINISH: usize = 2;

/// The solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Method {
    /// Bounded Levenberg–Marquardt on the weighted residuals (the default).
    LevenbergMarquardt,
    /// argmin's Nelder–Mead on `½‖r‖²`, with restarts; derivative-free, slower.
    NelderMead,
}

impl Method {
    /// The name on the command line (`lm`, `nelder-mead`).
    pub fn name(self) -> &'static str {
        match self {
            Method::LevenbergMarquardt => "lm",
            Method::NelderMead => "nelder-mead",
        }
    }
}

/// What to fit and how.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSettings {
    /// Free parameters (names of SPEC §3), in the order of the report.
    pub free: Vec<String>,
    /// Bounds `(name, lo, hi)` in natural units; free parameters without bounds get
    /// `start/100 .. start·100` (log-scaled) or `start ± 100·scale`, within their rule.
    pub bounds: Vec<(String, f64, f64)>,
    /// The solver.
    pub method: Method,
    /// Number of start points (0 and 1: only the given start). With several, each gets a
    /// short probe run ([`MULTISTART_PROBE_LM`] iterations) and the
    /// [`MULTISTART_FINISH`] best continue to convergence; the lowest cost wins (ties: the
    /// lower start index).
    pub multistart: usize,
    /// Relative tolerance of the simulations.
    pub rtol: f64,
    /// Iteration limit of the solver; 0 = the method's default (LM 200 trial steps,
    /// Nelder–Mead 4000 iterations).
    pub max_iters: usize,
    /// Parameters to compute a profile-likelihood interval for.
    pub profile: Vec<String>,
    /// Given noise levels `(channel, σ)` in SI (`position`, `p_h1`, ...); channels not
    /// named are estimated from each trace.
    pub noise: Vec<(String, f64)>,
    /// Seed of the multi-start points.
    pub seed: u64,
    /// Eliminate an unknown constant offset per pressure channel and trace (default):
    /// real transducers read with offsets of the order of a kPa. Off for traces whose
    /// sensors are known to be referenced, which keeps the absolute pressure levels.
    pub sensor_offsets: bool,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            free: vec![],
            bounds: vec![],
            method: Method::LevenbergMarquardt,
            multistart: 1,
            rtol: DEFAULT_FIT_RTOL,
            max_iters: 0,
            profile: vec![],
            noise: vec![],
            seed: 1,
            sensor_offsets: true,
        }
    }
}

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParamEstimate {
    /// Fitted value (natural units).
    pub value: f64,
    /// Standard error in natural units (first order: `|dvalue/dθ|·stderr_θ`; for a
    /// log-scaled parameter `value·stderr_θ`). `null`/NaN when not determined.
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr: f64,
    /// 95% confidence interval, computed in θ (`θ ± t₀.₉₇₅·stderr_θ`) and mapped back,
    /// hence asymmetric for log-scaled parameters — unless the check of the linear
    /// approximation failed, see `ci95_method`.
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95: [f64; 2],
    /// SI unit.
    pub unit: String,
    /// Start value of the fit.
    pub start: f64,
    /// Whether the parameter was fitted in log space.
    pub log_space: bool,
    /// Standard error in θ (log space: a relative error).
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr_fitted: f64,
    /// Bounds used, natural units.
    #[serde(deserialize_with = "nullable::pair")]
    pub bounds: [f64; 2],
    /// How `ci95` was obtained: `"linear"` (from the covariance; checked against the
    /// cost at its ends) or `"likelihood"` (the linear one failed that check, so the ends
    /// are where the likelihood along the parameter, the others re-optimised to first
    /// order, reaches the 95% level; clipped to the bounds).
    pub ci95_method: String,
}

/// Correlation matrix of the fitted parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Correlation {
    /// Parameter names, in the order of the rows.
    pub names: Vec<String>,
    /// Correlation coefficients.
    #[serde(deserialize_with = "nullable::matrix")]
    pub matrix: Vec<Vec<f64>>,
}

/// How the fitted model reproduces one trace.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceFit {
    /// The trace's source (file path).
    pub source: String,
    /// Fitted initial position, m.
    pub y0: f64,
    /// Number of samples.
    pub n_samples: usize,
    /// Channel name → RMSE of model − measured, SI (m, Pa).
    #[serde(deserialize_with = "nullable::map")]
    pub rmse: BTreeMap<String, f64>,
    /// Channel name → noise level σ used as weight, SI.
    #[serde(deserialize_with = "nullable::map")]
    pub noise: BTreeMap<String, f64>,
    /// Standard error of `y0`, m.
    #[serde(deserialize_with = "nullable::f64")]
    pub y0_stderr: f64,
}

/// A profile-likelihood interval of one parameter.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Profile {
    /// Values of the parameter on the grid (natural units, ascending).
    pub values: Vec<f64>,
    /// `Δ = (‖r‖² − ‖r̂‖²)/s²` at each grid value, the others refitted.
    #[serde(deserialize_with = "nullable::vec")]
    pub delta: Vec<f64>,
    /// Where `Δ <= 3.84` (95%), natural units; `null`/NaN on a side the grid did not close.
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95: [f64; 2],
}

/// One start of a multi-start fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StartSummary {
    /// Start values of the free parameters, natural units.
    #[serde(deserialize_with = "nullable::vec")]
    pub start: Vec<f64>,
    /// Final values of the free parameters, natural units (`null` if the start failed).
    #[serde(deserialize_with = "nullable::vec")]
    pub values: Vec<f64>,
    /// Final cost `½‖r‖²` (`null` if the start could not be simulated).
    #[serde(deserialize_with = "nullable::f64")]
    pub cost: f64,
    /// Whether the solver converged.
    pub converged: bool,
    /// Solver iterations.
    pub iterations: u64,
}

/// The result of a fit (FIT.json).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitOutcome {
    /// Fitted parameters by name.
    pub params: BTreeMap<String, ParamEstimate>,
    /// Their correlation matrix.
    pub correlation: Correlation,
    /// RMSE of the position over all traces, m.
    #[serde(deserialize_with = "nullable::f64")]
    pub rmse_position_m: f64,
    /// Whether the solver met its convergence test.
    pub converged: bool,
    /// Why the solver stopped.
    pub reason: String,
    /// Per-trace fit quality.
    pub traces: Vec<TraceFit>,
    /// Per-trace quality on validation traces (not fitted; only their `y0` is).
    pub validation: Vec<TraceFit>,
    /// Everything the user should read before trusting the numbers.
    pub warnings: Vec<String>,
    /// Solver iterations of the winning start.
    pub iterations: u64,
    /// Simulations run in total (all starts, Jacobians, profiles).
    pub simulations: u64,
    /// The settings of the fit (effective bounds included).
    pub settings: serde_json::Value,
    /// pneuhyd version.
    pub version: String,
    /// The full fitted rig, every SPEC §3 name.
    pub rig: BTreeMap<String, f64>,
    /// Final cost `½ Σ ((model − measured)/σ)²`.
    pub cost: f64,
    /// Number of residuals (weighted samples).
    pub n_residuals: usize,
    /// Residual degrees of freedom `n − p` (p counts the `y0` of every trace too).
    pub dof: usize,
    /// Residual variance `s² = ‖r‖²/dof` in units of the noise variance: ≈ 1 when the
    /// model explains the data to the noise level.
    #[serde(deserialize_with = "nullable::f64")]
    pub residual_variance: f64,
    /// Condition number of the column-scaled Jacobian.
    #[serde(deserialize_with = "nullable::f64")]
    pub condition_number: f64,
    /// Multi-start runs, in start order.
    pub starts: Vec<StartSummary>,
    /// Profile-likelihood intervals by name.
    pub profiles: BTreeMap<String, Profile>,
}

/// Result of one solver run.
#[derive(Debug, Clone)]
pub(crate) struct RunResult {
    pub theta: DVector<f64>,
    pub cost: f64,
    pub converged: bool,
    pub reason: String,
    pub iterations: u64,
}

/// Relative cost-reduction tolerance of Levenberg–Marquardt for `m` residuals.
///
/// Near the optimum `cost ≈ m·s²/2`, and the predicted reduction of a step is
/// `½·d²·s²` where `d` is the distance to the optimum in standard errors (Mahalanobis
/// units, so correlations are accounted for). Stopping when both the actual and the
/// predicted relative reductions are below `1e-4/m` therefore stops within about 0.01
/// standard errors of the optimum: statistically exact, without chasing digits along
/// directions the data do not determine (at most 1e-8, at least 1e-15).
pub fn lm_ftol(m: usize) -> f64 {
    (1e-3 / m.max(1) as f64).clamp(1e-15, 1e-8)
}

/// Runs the chosen solver from full θ `x0` on `ev` (its active coordinates).
pub(crate) fn solve(
    ev: Evaluator<'_>,
    x0: &DVector<f64>,
    method: Method,
    max_iters: usize,
) -> Result<RunResult, String> {
    match method {
        Method::LevenbergMarquardt => {
            let lo = ev.reduce(&ev.setup.lower());
            let hi = ev.reduce(&ev.setup.upper());
            let opts = lm::LmOptions {
                max_iters: if max_iters == 0 {
                    200
                } else {
                    max_iters as u64
                },
                ftol: lm_ftol(ev.setup.m),
                lower: Some(lo),
                upper: Some(hi),
                max_step: Some(ev.reduce(&ev.setup.max_step())),
                extrapolate: true,
                ..Default::default()
            };
            let start = ev.reduce(x0);
            let mut template = ev.template.clone();
            for &i in &ev.active {
                template[i] = x0[i];
            }
            let active = ev.active.clone();
            let rep = lm::levenberg_marquardt(ev, start, &opts).map_err(|e| e.to_string())?;
            let mut theta = template;
            for (j, &i) in active.iter().enumerate() {
                theta[i] = rep.x[j];
            }
            Ok(RunResult {
                theta,
                cost: rep.cost,
                converged: rep.converged,
                reason: rep.reason,
                iterations: rep.iterations,
            })
        }
        Method::NelderMead => {
            nm::nelder_mead(ev, x0, if max_iters == 0 { 4000 } else { max_iters })
        }
    }
}

/// Identifies the free parameters of `rig` from `traces` (one shared rig; each trace
/// replayed from its own fitted `y0`), with uncertainty, warnings and per-trace quality.
/// `progress` (optional) counts simulations. Bad settings or traces, and a start rig
/// that cannot be replayed, are [`Error::Input`] (one line naming the cause); trial points
/// whose simulation fails are rejected by the solver, not fatal.
pub fn fit(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<FitOutcome, Error> {
    let opts = SimOptions {
        rtol: settings.rtol,
        ..Default::default()
    };
    let (mut setup, mut warnings) = Setup::new(
        rig,
        traces,
        &settings.free,
        &settings.bounds,
        &settings.noise,
        opts,
    )?;
    if !settings.sensor_offsets {
        setup
            .traces
            .iter_mut()
            .for_each(|t| t.keep_absolute_pressures());
    }
    for name in &settings.profile {
        if !setup.free.iter().any(|p| p.name == name.trim()) {
            Rig::info(name.trim()).map_err(|e| e.context("--profile"))?;
            return Err(InputError::new(format!(
                "--profile: '{}' is not a free parameter (add it to --free)",
                name.trim()
            ))
            .into());
        }
    }
    let sims = AtomicU64::new(0);
    let nf = setup.free.len();
    let x0 = setup.theta0();

    // The start must be simulable: that failure is the user's to see, not a rejected trial.
    Evaluator::new(&setup, &sims, progress)
        .nominal(&x0)
        .map_err(|e| {
            Error::Input(InputError::new(format!(
                "the start rig cannot be replayed: {e}"
            )))
        })?;

    let boxes: Vec<(f64, f64)> = setup
        .free
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let span = if p.log {
                multistart::LOG_SPAN
            } else {
                multistart::LIN_SPAN
            };
            ((x0[i] - span).max(p.lo), (x0[i] + span).min(p.hi))
        })
        .collect();
    let starts = multistart::start_points(&x0, &boxes, settings.multistart.max(1), settings.seed);
    // Multi-start in two stages: every start gets a short probe run; the most promising
    // ones (lowest cost) then run to convergence. A single start runs to convergence.
    let single = starts.len() == 1;
    let budget = if single {
        settings.max_iters
    } else {
        match settings.method {
            Method::LevenbergMarquardt => MULTISTART_PROBE_LM,
            Method::NelderMead => MULTISTART_PROBE_NM,
        }
    };
    let mut runs: Vec<Result<RunResult, String>> = starts
        .par_iter()
        .map(|s| {
            solve(
                Evaluator::new(&setup, &sims, progress),
                s,
                settings.method,
                budget,
            )
        })
        .collect();
    if !single {
        let mut order: Vec<usize> = (0..runs.len())
            .filter(|&i| runs[i].as_ref().is_ok_and(|r| r.cost.is_finite()))
            .collect();
        order.sort_by(|&a, &b| {
            let (ca, cb) = (
                runs[a].as_ref().unwrap().cost,
                runs[b].as_ref().unwrap().cost,
            );
            ca.total_cmp(&cb).then(a.cmp(&b))
        });
        let finish: Vec<usize> = order
            .into_iter()
            .take(MULTISTART_FINISH)
            .filter(|&i| !runs[i].as_ref().unwrap().converged)
            .collect();
        let finished: Vec<(usize, Result<RunResult, String>)> = finish
            .par_iter()
            .map(|&i| {
                let probe = runs[i].as_ref().unwrap();
                let r = solve(
                    Evaluator::new(&setup, &sims, progress),
                    &probe.theta,
                    settings.method,
                    settings.max_iters,
                )
                .map(|mut r| {
                    r.iterations += probe.iterations;
                    r
                });
                (i, r)
            })
            .collect();
        for (i, r) in finished {
            if r.is_ok() {
                runs[i] = r;
            }
        }
    }
    // Best cost; ties go to the lower index.
    let mut best: Option<usize> = None;
    for (i, r) in runs.iter().enumerate() {
        if let Ok(r) = r {
            if r.cost.is_finite() && best.is_none_or(|b| r.cost < runs[b].as_ref().unwrap().cost) {
                best = Some(i);
            }
        }
    }
    let Some(best) = best else {
        let why = runs
            .iter()
            .find_map(|r| r.as_ref().err().cloned())
            .unwrap_or_default();
        return Err(Error::Input(InputError::new(format!(
            "the fit failed: {why}"
        ))));
    };
    let start_summaries: Vec<StartSummary> = starts
        .iter()
        .zip(&runs)
        .map(|(s, r)| {
            let nat = |th: &DVector<f64>| -> Vec<f64> {
                setup
                    .free
                    .iter()
                    .enumerate()
                    .map(|(i, p)| p.from_theta(th[i]))
                    .collect()
            };
            match r {
                Ok(r) => StartSummary {
                    start: nat(s),
                    values: nat(&r.theta),
                    cost: r.cost,
                    converged: r.converged,
                    iterations: r.iterations,
                },
                Err(_) => StartSummary {
                    start: nat(s),
                    values: vec![f64::NAN; nf],
                    cost: f64::NAN,
                    converged: false,
                    iterations: 0,
                },
            }
        })
        .collect();
    let win = runs[best].clone().unwrap();

    // Uncertainty at the optimum from a precise Jacobian: central differences of
    // frozen runs on a tight-tolerance nominal run (accurate to ~1e-6, see FINAL_RTOL).
    let mut final_setup = setup.clone();
    final_setup.opts.rtol = settings.rtol.min(FINAL_RTOL);
    let ev = Evaluator::new(&final_setup, &sims, progress);
    let fail = |e: problem::EvalError| {
        Error::Input(InputError::new(format!(
            "the optimum cannot be replayed at rtol {:e}: {e}",
            final_setup.opts.rtol
        )))
    };
    let nom = ev.nominal(&win.theta).map_err(fail)?;
    let jac = ev
        .jacobian_full(&win.theta, true, FINAL_FD_STEP)
        .map_err(fail)?;
    let n_offsets: usize = setup.traces.iter().map(|t| t.n_offsets()).sum();
    let u = uncertainty::with_eliminated(uncertainty::from_jacobian(&jac, &nom.r), n_offsets);
    // Check each linearised interval against the likelihood along the parameter (on the
    // search tolerance, whose residuals are consistent with each other).
    let ev_work = Evaluator::new(&setup, &sims, progress);
    let r_work = ev_work.residuals(&win.theta).map_err(fail)?;
    let t = uncertainty::t_quantile_975(u.dof);
    let checks: Vec<profile::Checked> = (0..nf)
        .into_par_iter()
        .filter(|_| u.s2.is_finite())
        .map(|i| {
            // Each check has its own evaluator: a shared cache would make the number of
            // simulations depend on how the threads interleave.
            let ev = Evaluator::new(&setup, &sims, progress);
            profile::check_interval(&ev, &win.theta, &r_work, u.s2, &jac, i, u.stderr[i], t)
        })
        .collect();
    let mut params = BTreeMap::new();
    let mut values_nat = vec![];
    let mut ci_nat = vec![];
    for (i, p) in setup.free.iter().enumerate() {
        let th = win.theta[i];
        let se = u.stderr[i];
        let linear = profile::Checked {
            lo: f64::NAN,
            hi: f64::NAN,
            linear_ok: true,
            open: [false; 2],
            evaluations: 0,
        };
        let c = checks.get(i).unwrap_or(&linear);
        let (lo, hi) = if c.linear_ok || !u.s2.is_finite() {
            uncertainty::ci95(th, se, u.dof)
        } else {
            (c.lo, c.hi)
        };
        let ci = [p.from_theta(lo), p.from_theta(hi)];
        let v = p.from_theta(th);
        if !c.linear_ok && u.s2.is_finite() {
            let open: Vec<&str> = [("lower", c.open[0]), ("upper", c.open[1])]
                .iter()
                .filter(|x| x.1)
                .map(|x| x.0)
                .collect();
            warnings.push(format!(
                "the linearised 95% interval of {} is not reliable (the cost along {} is far \
                 from quadratic); its interval [{:.6e}, {:.6e}] follows the likelihood along \
                 the parameter instead{}",
                p.name,
                p.name,
                ci[0],
                ci[1],
                if open.is_empty() {
                    String::new()
                } else {
                    format!(
                        ", and reaches the {} bound: the data do not bound {} there",
                        open.join(" and "),
                        p.name
                    )
                }
            ));
        }
        values_nat.push(v);
        ci_nat.push((ci[0], ci[1]));
        params.insert(
            p.name.clone(),
            ParamEstimate {
                value: v,
                stderr: p.dvalue_dtheta(th).abs() * se,
                ci95: ci,
                unit: p.info.unit.to_string(),
                start: p.start,
                log_space: p.log,
                stderr_fitted: se,
                bounds: [p.bounds.0, p.bounds.1],
                ci95_method: if c.linear_ok || !u.s2.is_finite() {
                    "linear".into()
                } else {
                    "likelihood".into()
                },
            },
        );
    }
    if starts.len() > 1 {
        warnings.extend(multistart_warnings(&setup, &runs, best, &u.stderr));
    }
    let names = setup.theta_names();
    warnings.extend(uncertainty::identifiability_warnings(
        &names,
        &u,
        &values_nat,
        &ci_nat,
    ));
    for (i, p) in setup.free.iter().enumerate() {
        let th = win.theta[i];
        let w = 1e-6 * (p.hi - p.lo).abs().max(1.0);
        if th <= p.lo + w || th >= p.hi - w {
            let side = if th <= p.lo + w { "lower" } else { "upper" };
            warnings.push(format!(
                "{} = {:.6e} sits at its {side} bound: the best value may lie beyond it, \
                 and its interval is not reliable; widen --bounds {}",
                p.name,
                p.from_theta(th),
                p.name
            ));
        }
    }
    if !win.converged {
        warnings.push(format!("the solver did not converge: {}", win.reason));
    }
    let s2 = u.s2;
    if s2.is_finite() && s2 > MISFIT_VARIANCE {
        warnings.push(format!(
            "the residuals are {:.2} times the noise level (residual variance {s2:.3}): the \
             model does not describe the data to the noise (an unmodelled effect, or noise \
             that is not white); the intervals are scaled by it but assume the model is right",
            s2.sqrt()
        ));
    }

    // Per-trace quality.
    let mut traces_fit = vec![];
    let mut pos_sq = 0.0;
    let mut pos_n = 0usize;
    for (k, td) in setup.traces.iter().enumerate() {
        let x = &nom.states[k];
        let mut rmse = BTreeMap::new();
        let mut noise = BTreeMap::new();
        for ch in &td.channels {
            let d = ch.raw_residuals(x);
            let sq: f64 = d.iter().map(|v| v * v).sum();
            if ch.channel == Channel::Position {
                pos_sq += sq;
                pos_n += ch.idx.len();
            }
            let r = (sq / ch.idx.len() as f64).sqrt();
            rmse.insert(ch.channel.name().to_string(), r);
            noise.insert(ch.channel.name().to_string(), ch.sigma);
            if r > MISFIT_RMSE * ch.sigma {
                warnings.push(format!(
                    "{}: the {} residuals (RMSE {r:.3e}) are {:.2} times its noise level \
                     ({:.3e}): this channel is not fitted to the noise",
                    td.source,
                    ch.channel.name(),
                    r / ch.sigma,
                    ch.sigma
                ));
            }
        }
        traces_fit.push(TraceFit {
            source: td.source.clone(),
            y0: setup.y0_at(&win.theta, k),
            n_samples: td.n_samples,
            rmse,
            noise,
            y0_stderr: u.stderr[nf + k] * Y0_UNIT,
        });
    }

    // Profiles.
    let mut profiles = BTreeMap::new();
    for name in &settings.profile {
        let i = setup
            .free
            .iter()
            .position(|p| p.name == name.trim())
            .unwrap();
        let pr = profile::profile(&setup, &sims, progress, &win.theta, i, &u, settings);
        if pr.ci95.iter().any(|v| v.is_nan()) {
            warnings.push(format!(
                "the profile likelihood of {} does not reach the 95% level on {} side(s) \
                 within the grid: the data do not bound it there",
                name.trim(),
                pr.ci95.iter().filter(|v| v.is_nan()).count()
            ));
        }
        profiles.insert(name.trim().to_string(), pr);
    }

    let fitted = setup.rig_at(&win.theta).map_err(Error::Input)?;
    let rig_map = fitted
        .listed()
        .into_iter()
        .map(|(name, value)| (name.to_string(), value))
        .collect();
    let correlation = Correlation {
        names: setup.free.iter().map(|p| p.name.clone()).collect(),
        matrix: (0..nf)
            .map(|a| (0..nf).map(|b| u.correlation[(a, b)]).collect())
            .collect(),
    };
    Ok(FitOutcome {
        params,
        correlation,
        rmse_position_m: if pos_n > 0 {
            (pos_sq / pos_n as f64).sqrt()
        } else {
            f64::NAN
        },
        converged: win.converged,
        reason: win.reason.clone(),
        traces: traces_fit,
        validation: vec![],
        warnings,
        iterations: win.iterations,
        simulations: sims.load(Ordering::Relaxed),
        settings: settings_json(settings, &setup),
        version: env!("CARGO_PKG_VERSION").to_string(),
        rig: rig_map,
        cost: 0.5 * nom.r.norm_squared(),
        n_residuals: setup.m,
        dof: u.dof,
        residual_variance: s2,
        condition_number: u.condition_number,
        starts: start_summaries,
        profiles,
    })
}

/// Warns when another converged start ended at a clearly different point (more than 3
/// standard errors away in some parameter) with a statistically indistinguishable cost:
/// several minima the data cannot tell apart.
fn multistart_warnings(
    setup: &Setup,
    runs: &[Result<RunResult, String>],
    best: usize,
    stderr: &DVector<f64>,
) -> Vec<String> {
    let mut w = vec![];
    let b = runs[best].as_ref().unwrap();
    let nf = setup.free.len();
    let failed = runs.iter().filter(|r| r.is_err()).count();
    if failed > 0 {
        w.push(format!(
            "{failed} of {} start points could not be simulated or fitted",
            runs.len()
        ));
    }
    let s2 = 2.0 * b.cost / setup.m.max(1) as f64;
    for (i, r) in runs.iter().enumerate() {
        let Ok(r) = r else { continue };
        if i == best || !r.converged {
            continue;
        }
        // Δ(‖r‖²)/s² below the 95% point of χ²₁: statistically as good.
        let close = 2.0 * (r.cost - b.cost) <= 3.84 * s2.max(1e-300);
        let far: Vec<&str> = (0..nf)
            .filter(|&j| stderr[j].is_finite() && (r.theta[j] - b.theta[j]).abs() > 3.0 * stderr[j])
            .map(|j| setup.free[j].name.as_str())
            .collect();
        if close && !far.is_empty() {
            w.push(format!(
                "start {i} converged to a different point (in {}) with an equally good fit \
                 (cost {:.6e} vs {:.6e}): the minimum is not unique",
                far.join(", "),
                r.cost,
                b.cost
            ));
        }
    }
    w
}

fn settings_json(s: &FitSettings, setup: &Setup) -> serde_json::Value {
    let bounds: serde_json::Map<String, serde_json::Value> = setup
        .free
        .iter()
        .map(|p| (p.name.clone(), serde_json::json!([p.bounds.0, p.bounds.1])))
        .collect();
    let noise: serde_json::Map<String, serde_json::Value> = s
        .noise
        .iter()
        .map(|(k, v)| (k.clone(), serde_json::json!(v)))
        .collect();
    serde_json::json!({
        "free": setup.free.iter().map(|p| p.name.clone()).collect::<Vec<_>>(),
        "bounds": bounds,
        "method": s.method.name(),
        "multistart": s.multistart.max(1),
        "rtol": s.rtol,
        "max_iters": s.max_iters,
        "sensor_offsets": s.sensor_offsets,
        "profile": s.profile,
        "noise": noise,
        "seed": s.seed,
        "fd_step": problem::FD_STEP,
        "final_rtol": s.rtol.min(FINAL_RTOL),
        "final_fd_step": FINAL_FD_STEP,
        "traces": setup.traces.iter().map(|t| t.source.clone()).collect::<Vec<_>>(),
    })
}

/// How well a fitted rig reproduces traces it was not fitted to: only each trace's `y0`
/// is fitted (it is no rig parameter); RMSE and noise per channel as for fitted traces.
pub fn validate_traces(
    fitted: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
) -> Result<Vec<TraceFit>, Error> {
    let opts = SimOptions {
        rtol: settings.rtol,
        ..Default::default()
    };
    let mut out = vec![];
    for tr in traces {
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
        Evaluator::new(&setup, &sims, None)
            .nominal(&x0)
            .map_err(|e| Error::Input(InputError::new(format!("validation: {e}"))))?;
        let run = solve(
            Evaluator::new(&setup, &sims, None),
            &x0,
            Method::LevenbergMarquardt,
            0,
        )
        .map_err(|e| Error::Input(InputError::new(format!("validation: {e}"))))?;
        let ev = Evaluator::new(&setup, &sims, None);
        let nom = ev
            .nominal(&run.theta)
            .map_err(|e| Error::Input(InputError::new(format!("validation: {e}"))))?;
        let u = ev
            .jacobian_full(&run.theta, false, problem::FD_STEP)
            .ok()
            .map(|j| {
                // The eliminated pressure offsets cost degrees of freedom as in a fit.
                let n_offsets = setup.traces.iter().map(|t| t.n_offsets()).sum();
                uncertainty::with_eliminated(uncertainty::from_jacobian(&j, &nom.r), n_offsets)
            });
        let td = &setup.traces[0];
        let mut rmse = BTreeMap::new();
        let mut noise = BTreeMap::new();
        for ch in &td.channels {
            let d = ch.raw_residuals(&nom.states[0]);
            let sq: f64 = d.iter().map(|v| v * v).sum();
            rmse.insert(
                ch.channel.name().to_string(),
                (sq / ch.idx.len() as f64).sqrt(),
            );
            noise.insert(ch.channel.name().to_string(), ch.sigma);
        }
        out.push(TraceFit {
            source: td.source.clone(),
            y0: setup.y0_at(&run.theta, 0),
            n_samples: td.n_samples,
            rmse,
            noise,
            y0_stderr: u.map_or(f64::NAN, |u| u.stderr[0] * Y0_UNIT),
        });
    }
    Ok(out)
}
