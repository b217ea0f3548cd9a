//! The search for the optimum: one solver run, and the multi-start around it: every
//! start gets a short probe run, the most promising continue to convergence, the lowest
//! cost wins.

use super::lm;
use super::multistart;
use super::nm;
use super::run::RunResult;
pub(crate) use super::run::SolveError;
use crate::error::{Error, InputError, InputErrorKind};
use crate::fit::evaluation::problem::{Evaluator, Nominal, Setup};
use crate::fit::vocabulary::records::StartSummary;
use crate::fit::vocabulary::settings::{FitSettings, Method};
use crate::fit::vocabulary::verdict::{Warning, WarningKind};
use nalgebra::DVector;
use rayon::prelude::*;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

/// Levenberg–Marquardt iterations of each multi-start probe run.
pub const MULTISTART_PROBE_LM: usize = 15;

/// Nelder–Mead iterations of each multi-start probe run.
pub const MULTISTART_PROBE_NM: usize = 400;

/// How many of the best probe runs are continued to convergence.
pub const MULTISTART_FINISH: usize = 2;

/// Relative cost-reduction tolerance of Levenberg–Marquardt for `m` residuals.
///
/// Near the optimum `cost ≈ m·s²/2`, and the predicted reduction of a step is
/// `½·d²·s²` where `d` is the distance to the optimum in standard errors (Mahalanobis
/// units, so correlations are accounted for). Stopping when both the actual and the
/// predicted relative reductions are below `1e-3/m` (at most 1e-8, at least 1e-15)
/// therefore stops on a step of at most `√(1e-3) ≈ 0.03` standard errors (0.019 for the
/// 36,000 residuals of rig A's 4-trace fit, where the 1e-8 cap applies): statistically
/// exact, without chasing digits along directions the data do not determine. Measured
/// (BENCHMARKS.md, "LM's evaluations and serial share"): that fit stops within 2.5e-7
/// standard errors of where a 100× tighter tolerance stops, and a rounding-level change of
/// the step moves the committed fits by less than 1e-7 standard errors.
pub fn lm_ftol(m: usize) -> f64 {
    (1e-3 / m.max(1) as f64).clamp(1e-15, 1e-8)
}

/// The relative rise of the cost that LM's `ftol` test may take for the replays' own noise
/// ([`lm::LmOptions::cost_noise`]): ten times [`lm_ftol`]. A rise of `10·ftol·cost` is a
/// move of at most `√(2·10·1e-3/m · m/2) = 0.1` standard errors (with `cost ≈ m·s²/2`),
/// and the rejected trial that shows it predicted less than `ftol` (0.03 standard errors)
/// from the current point: nothing either way that the covariance could tell. Measured
/// on rig A's 4-trace fit: its last accepted point was followed by five rejected trials
/// whose cost rose by 1.28–1.32e-8 relative against an `ftol` of 1e-8, until λ had grown
/// 2.7e8-fold; the point, hence the fit, is the same.
pub fn lm_cost_noise(m: usize) -> f64 {
    10.0 * lm_ftol(m)
}

/// Runs the chosen solver from full θ `x0` on `ev` (its active coordinates).
///
/// Command phases (docs/formats.md, "How a fit reads the throttle") are released only
/// once the rest has converged with them held at their values in `x0`: the second run
/// starts at the first one's optimum, so the fit never ends above the one with the
/// phases fixed. Released from the start, a phase took a nearly right model elsewhere:
/// rig D's traces fitted with a first-order spool went with the stepped run's phase to
/// 0.02 and `e_oil` to 12 GPa, at a residual variance of 2.36 where the phase held at the
/// midpoint gives 2.15. A right model's phase moves by a fraction of a sample from the
/// held optimum, a few iterations more.
pub(crate) fn solve(
    ev: Evaluator<'_>,
    x0: &DVector<f64>,
    method: Method,
    max_iters: usize,
) -> Result<RunResult, SolveError> {
    let setup = ev.setup;
    let phases: Vec<usize> = (0..setup.traces.len())
        .filter_map(|k| setup.phase_index(k))
        .filter(|i| ev.active.contains(i))
        .collect();
    if phases.is_empty() || phases.len() == ev.active.len() {
        return solve_once(ev, x0, method, max_iters);
    }
    let held = solve_once(ev.holding(&phases, x0.clone()), x0, method, max_iters)?;
    let ev = match &held.at_end {
        Some(n) if n.theta == held.theta => ev.with_nominal(Arc::clone(n)),
        _ => ev,
    };
    let mut run = solve_once(ev, &held.theta, method, max_iters)?;
    run.iterations += held.iterations;
    Ok(run)
}

/// One run of the chosen solver from full θ `x0` on `ev`'s active coordinates.
fn solve_once(
    ev: Evaluator<'_>,
    x0: &DVector<f64>,
    method: Method,
    max_iters: usize,
) -> Result<RunResult, SolveError> {
    let limit = method.iteration_limit(max_iters);
    match method {
        Method::LevenbergMarquardt => {
            let opts = lm::LmOptions {
                max_iters: limit as u64,
                ftol: lm_ftol(ev.setup.m),
                cost_noise: lm_cost_noise(ev.setup.m),
                lower: Some(ev.reduce(&ev.setup.lower())),
                upper: Some(ev.reduce(&ev.setup.upper())),
                max_step: Some(ev.reduce(&ev.setup.max_step())),
                extrapolate: true,
                // The fit's covariance comes from its own, precise Jacobian.
                final_jacobian: false,
                ..Default::default()
            };
            let start = ev.reduce(x0);
            let rep = lm::levenberg_marquardt(ev, start, &opts).map_err(SolveError::solver)?;
            let theta = rep.problem.full(&rep.x);
            Ok(RunResult {
                at_end: rep.problem.cached(&theta),
                theta,
                cost: rep.cost,
                converged: rep.converged,
                reason: rep.reason,
                iterations: rep.iterations,
            })
        }
        Method::NelderMead => nm::nelder_mead(ev, x0, limit),
    }
}

/// Every start of a search and how it ended.
pub(crate) struct Search {
    /// Start points (full θ), in start order.
    pub starts: Vec<DVector<f64>>,
    /// Their runs (a probe continued to convergence where it was among the best).
    pub runs: Vec<Result<RunResult, SolveError>>,
    /// Index of the winning run.
    pub best: usize,
}

impl Search {
    /// The winning run.
    pub fn winner(&self) -> &RunResult {
        self.runs[self.best]
            .as_ref()
            .expect("the best run succeeded")
    }

    /// One summary per start, in natural units.
    pub fn summaries(&self, setup: &Setup) -> Vec<StartSummary> {
        let nf = setup.free.len();
        let nat = |th: &DVector<f64>| -> Vec<f64> {
            setup
                .free
                .iter()
                .enumerate()
                .map(|(i, p)| p.from_theta(th[i]))
                .collect()
        };
        self.starts
            .iter()
            .zip(&self.runs)
            .map(|(s, r)| match r {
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
            })
            .collect()
    }
}

/// Checks that the start `x0` can be simulated: that failure is the user's to see (a bad
/// start rig or trace), not a trial point the solver rejects.
pub(crate) fn check_start(
    setup: &Setup,
    x0: &DVector<f64>,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<Arc<Nominal>, Error> {
    Evaluator::new(setup, sims, progress)
        .nominal(x0)
        .map_err(|e| {
            Error::Input(
                InputError::new(format!("the start rig cannot be replayed: {e}"))
                    .with_kind(InputErrorKind::NotReplayable),
            )
        })
}

/// Runs the search from the start `x0` (and `settings.multistart − 1` seeded points
/// around it). `at_start` is [`check_start`]'s runs at `x0`: the search from `x0` begins
/// with them instead of simulating the point again. Fails only when no start could be
/// fitted at all.
pub(crate) fn search(
    setup: &Setup,
    x0: &DVector<f64>,
    at_start: Arc<Nominal>,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<Search, Error> {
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
    let starts = multistart::start_points(x0, &boxes, settings.multistart.max(1), settings.seed);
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
    let mut runs: Vec<Result<RunResult, SolveError>> = starts
        .par_iter()
        .map(|s| {
            let ev = Evaluator::new(setup, sims, progress);
            // Each start has its own evaluator (a shared cache would make the number of
            // simulations depend on how the threads interleave); the given start's may
            // begin with the check's runs, whatever the threads.
            let ev = if s == x0 {
                ev.with_nominal(Arc::clone(&at_start))
            } else {
                ev
            };
            // A probe does not keep its end point's runs: with up to 1000 starts they
            // would all be held at once (the runs of every trace, per start).
            solve(ev, s, settings.method, budget).map(|mut r| {
                if !single {
                    r.at_end = None;
                }
                r
            })
        })
        .collect();
    if !single {
        finish_best(setup, settings, sims, progress, &mut runs);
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
        // Never an empty reason: a run that "succeeded" at a non-finite cost says so.
        let why = runs
            .iter()
            .find_map(|r| r.as_ref().err().map(ToString::to_string))
            .filter(|w| !w.trim().is_empty())
            .unwrap_or_else(|| {
                "every start ended at a non-finite cost (a residual overflows: check the \
                 traces' channels and `noise` levels)"
                    .to_string()
            });
        return Err(Error::Input(InputError::new(format!(
            "the fit of {} failed: {why}",
            sources(setup)
        ))));
    };
    // Only the winner's runs go on to the assessment.
    for (i, r) in runs.iter_mut().enumerate() {
        if let (true, Ok(r)) = (i != best, r) {
            r.at_end = None;
        }
    }
    Ok(Search { starts, runs, best })
}

/// The traces of a fit as named in messages: the first three sources, then a count.
fn sources(setup: &Setup) -> String {
    let mut s: Vec<&str> = setup
        .traces
        .iter()
        .take(3)
        .map(|t| t.source.as_str())
        .collect();
    let more = format!("{} more", setup.traces.len().saturating_sub(3));
    if setup.traces.len() > 3 {
        s.push(&more);
    }
    s.join(", ")
}

/// Continues the [`MULTISTART_FINISH`] lowest-cost probe runs to convergence.
fn finish_best(
    setup: &Setup,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
    runs: &mut [Result<RunResult, SolveError>],
) {
    let cost = |i: usize| runs[i].as_ref().map_or(f64::NAN, |r| r.cost);
    let mut order: Vec<usize> = (0..runs.len()).filter(|&i| cost(i).is_finite()).collect();
    order.sort_by(|&a, &b| cost(a).total_cmp(&cost(b)).then(a.cmp(&b)));
    let finish: Vec<usize> = order
        .into_iter()
        .take(MULTISTART_FINISH)
        .filter(|&i| runs[i].as_ref().is_ok_and(|r| !r.converged))
        .collect();
    let finished: Vec<(usize, Result<RunResult, SolveError>)> = finish
        .par_iter()
        .map(|&i| {
            let probe = runs[i].as_ref().expect("finite cost: a run");
            let r = solve(
                Evaluator::new(setup, sims, progress),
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

/// Warns when another converged start ended at a clearly different point (more than 3
/// standard errors away in some parameter) with a statistically indistinguishable cost:
/// several minima the data cannot tell apart.
pub(crate) fn multistart_warnings(
    setup: &Setup,
    search: &Search,
    stderr: &DVector<f64>,
) -> Vec<Warning> {
    let (runs, best) = (&search.runs, search.best);
    let mut w = vec![];
    let b = search.winner();
    let nf = setup.free.len();
    let failed = runs.iter().filter(|r| r.is_err()).count();
    if failed > 0 {
        w.push(Warning::new(
            WarningKind::Multistart,
            format!(
                "{failed} of {} start points could not be simulated or fitted",
                runs.len()
            ),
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
            w.push(Warning::new(
                WarningKind::Multistart,
                format!(
                    "start {i} converged to a different point (in {}) with an equally good fit \
                 (cost {:.6e} vs {:.6e}): the minimum is not unique",
                    far.join(", "),
                    r.cost,
                    b.cost
                ),
            ));
        }
    }
    w
}
