//! What the optimum is worth: a precise Jacobian there, the covariance and its intervals
//! (each checked against the likelihood along the parameter), and the warnings about the
//! parameters (identifiability, bounds, convergence, misfit).

use crate::error::{Error, InputError, InputErrorKind};
use crate::fit::evaluation::problem::{EvalError, Evaluator, Nominal, Setup};
use crate::fit::intervals::between::{self, BetweenTrace};
use crate::fit::intervals::leverage::{Leverage, TraceInformation, TraceRows};
use crate::fit::intervals::profile;
use crate::fit::intervals::score::{self, ScoreTest};
use crate::fit::intervals::uncertainty::{self, Uncertainty};
use crate::fit::intervals::whiteness::{self, BlockWhiteness};
use crate::fit::solver::run::RunResult;
use crate::fit::vocabulary::records::{Ci95Method, ParamEstimate};
use crate::fit::vocabulary::settings::FitSettings;
use crate::fit::vocabulary::verdict::{Hint, Warning, WarningKind, MISFIT_VARIANCE};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::sync::atomic::AtomicU64;
use std::sync::Arc;

/// The optimum, assessed.
pub(crate) struct Assessment {
    /// The run at the optimum (its states give the per-trace quality).
    pub nominal: Arc<Nominal>,
    /// Covariance, standard errors, correlations and degrees of freedom.
    pub u: Uncertainty,
    /// The fitted parameters with their intervals, by name.
    pub params: BTreeMap<String, ParamEstimate>,
    /// Intervals whose linear approximation failed the likelihood check.
    pub interval_warnings: Vec<Warning>,
    /// Values of the free parameters, natural units, in `setup.free` order.
    pub values: Vec<f64>,
    /// Their 95% intervals, natural units.
    pub ci95: Vec<(f64, f64)>,
    /// Whiteness of the residuals per trace and channel.
    pub whiteness: Vec<BlockWhiteness>,
    /// Warnings about coloured residuals.
    pub colour_warnings: Vec<Warning>,
    /// Fixed parameters the data contradict (score tests).
    pub score_tests: Vec<ScoreTest>,
    /// Per trace, each rig parameter's share of its information in that trace.
    pub trace_leverage: Vec<BTreeMap<String, f64>>,
    /// The coloured-residual (sandwich) covariance of every θ coordinate, used where
    /// `coloured` (the per-trace values' intervals, [`super::per_trace`]).
    pub cov_c: nalgebra::DMatrix<f64>,
    /// Whether the residuals are coloured (the sandwich widens the intervals).
    pub coloured: bool,
}

/// Share of trace-channel blocks allowed to fail the 1 % Ljung–Box test before the fit
/// counts its residuals as coloured (chance alone fails 1 %; a few per cent more allow
/// for the quantisation and the noise estimates).
pub const COLOURED_SHARE: f64 = 0.05;

/// Uncertainty at the optimum `win`, on the search's own discrete problem (its
/// tolerance): the Jacobian from the forward sensitivities of the Rodas4 steps where they
/// cover every free parameter (exact for the discrete solution, `crate::sensitivity`),
/// else central differences of frozen runs (see [`FINAL_RTOL`](crate::fit::intervals::uncertainty::FINAL_RTOL) for why not a tighter
/// tolerance). The same runs give the score tests' columns.
pub(crate) fn assess(
    setup: &Setup,
    win: &RunResult,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
) -> Result<Assessment, Error> {
    let nf = setup.free.len();
    let ev = Evaluator::new(setup, sims, progress);
    // The search's own runs at the optimum, where its evaluator still held them: the
    // same setup, so the same runs.
    let ev = match &win.at_end {
        Some(n) if n.theta == win.theta => ev.with_nominal(Arc::clone(n)),
        _ => ev,
    };
    let fail = |e: EvalError| {
        Error::Input(
            InputError::new(format!("the optimum cannot be replayed: {e}"))
                .with_kind(InputErrorKind::NotReplayable),
        )
    };
    let nominal = ev.nominal(&win.theta).map_err(fail)?;
    let (jac, score_cols) = score::optimum_columns(&ev, &win.theta).map_err(fail)?;
    let n_offsets: usize = setup.traces.iter().map(|t| t.n_offsets()).sum();
    let u = uncertainty::with_eliminated(uncertainty::from_jacobian(&jac, &nominal.r), n_offsets);
    // Two independent halves follow the covariance: what the residuals' structure says
    // (whiteness, the sandwich, the score tests, the between-trace covariance) and the
    // interval checks (simulations along each parameter). Side by side, the first's
    // serial products hide among the second's runs.
    let (structure, checks) = rayon::join(
        || {
            residual_structure(
                setup, win, settings, sims, progress, &nominal, &jac, &u, score_cols,
            )
        },
        || {
            // Check each linearised interval against the likelihood along the parameter
            // (on the search tolerance, whose residuals are consistent with each other).
            let t = uncertainty::t_quantile_975(u.dof);
            (0..nf)
                .into_par_iter()
                .filter(|_| u.s2.is_finite())
                .map(|i| {
                    // Each check has its own evaluator: a shared cache would make the
                    // number of simulations depend on how the threads interleave.
                    let ev = Evaluator::new(setup, sims, progress);
                    let (r, se) = (&nominal.r, u.stderr[i]);
                    profile::check_interval(&ev, &win.theta, r, u.s2, &jac, i, se, t)
                })
                .collect::<Vec<profile::Checked>>()
        },
    );
    let t_b = uncertainty::t_quantile_975(structure.cov_b.as_ref().map_or(0, |b| b.dof));
    let t = uncertainty::t_quantile_975(u.dof);
    let mut params = BTreeMap::new();
    let mut interval_warnings = vec![];
    let mut between_used: Vec<(String, f64)> = vec![];
    let mut colour_warnings = vec![];
    let mut dominated_warnings = vec![];
    let mut values = vec![];
    let mut ci95 = vec![];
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
        let linear_used = c.linear_ok || !u.s2.is_finite();
        let (lo, hi) = if linear_used {
            uncertainty::ci95(th, se, u.dof)
        } else {
            (c.lo, c.hi)
        };
        let ci_white = [p.from_theta(lo), p.from_theta(hi)];
        let se_c = structure.cov_c[(i, i)].sqrt();
        let (clo, chi) = uncertainty::ci95(th, se_c, u.dof);
        let ci_c = [p.from_theta(clo.max(p.lo)), p.from_theta(chi.min(p.hi))];
        let use_c = structure.coloured && se_c.is_finite();
        let mut ci = if use_c {
            [ci_white[0].min(ci_c[0]), ci_white[1].max(ci_c[1])]
        } else {
            ci_white
        };
        let mut se_used = if use_c { se.max(se_c) } else { se };
        let se_b = structure.cov_b.as_ref().map_or(f64::NAN, |b| b.stderr(i));
        let ci_b = if se_b.is_nan() {
            [f64::NAN; 2]
        } else {
            [
                p.from_theta((th - t_b * se_b).max(p.lo)),
                p.from_theta((th + t_b * se_b).min(p.hi)),
            ]
        };
        // A dominated parameter has no between-trace variance (NaN), one along a
        // direction only one trace informs an infinite one: neither is a check, and
        // neither is a reason to report the whole bound range.
        let use_b = structure.wrong && se_b.is_finite() && (ci_b[0] < ci[0] || ci_b[1] > ci[1]);
        if use_b {
            ci = [ci[0].min(ci_b[0]), ci[1].max(ci_b[1])];
            se_used = se_used.max(se_b * t_b / t);
        }
        let width_ratio = (ci[1] - ci[0]) / (ci_white[1] - ci_white[0]);
        if use_b {
            between_used.push((p.name.clone(), width_ratio));
        }
        let v = p.from_theta(th);
        if !linear_used {
            let open: Vec<&str> = [("lower", c.open[0]), ("upper", c.open[1])]
                .iter()
                .filter(|x| x.1)
                .map(|x| x.0)
                .collect();
            interval_warnings.push(
                Warning::new(
                    WarningKind::Interval,
                    format!(
                "the linearised 95% interval of {} is not reliable (the cost along {} is far \
                 from quadratic); its interval [{}, {}] follows the likelihood along \
                 the parameter instead{}",
                p.name,
                p.name,
                crate::numfmt::interval(ci[0], ci[1], 4)[0],
                crate::numfmt::interval(ci[0], ci[1], 4)[1],
                if open.is_empty() {
                    String::new()
                } else {
                    format!(
                        ", and reaches the {} bound: the data do not bound {} there",
                        open.join(" and "),
                        p.name
                    )
                }
            ),
                )
                .parameter(p.name.clone()),
            );
        }
        values.push(v);
        ci95.push((ci[0], ci[1]));
        params.insert(
            p.name.clone(),
            ParamEstimate {
                value: v,
                stderr: p.dvalue_dtheta(th).abs() * se_used,
                ci95: ci,
                unit: p.info.unit.to_string(),
                start: p.start,
                log_space: p.log,
                stderr_fitted: se,
                bounds: [p.bounds.0, p.bounds.1],
                ci95_method: if use_b {
                    Ci95Method::BetweenTrace
                } else if use_c {
                    Ci95Method::Coloured
                } else if linear_used {
                    Ci95Method::Linear
                } else {
                    Ci95Method::Likelihood
                },
                stderr_coloured: p.dvalue_dtheta(th).abs() * se_c,
                ci95_coloured: ci_c,
                ci95_white: ci_white,
                stderr_between: p.dvalue_dtheta(th).abs() * se_b,
                ci95_between: ci_b,
                ci95_width_ratio: width_ratio,
            },
        );
        if let (true, Some(k)) = (structure.wrong, structure.leverage.dominant[i]) {
            dominated_warnings.push(dominated_warning(
                &p.name,
                &setup.traces[k].source,
                structure.leverage.share[k][i],
                width_ratio,
            ));
        }
    }
    if structure.coloured {
        let widest = setup
            .free
            .iter()
            .enumerate()
            .map(|(i, _)| (structure.cov_c[(i, i)] / u.cov[(i, i)]).sqrt())
            .filter(|x| x.is_finite())
            .fold(1.0, f64::max);
        colour_warnings.push(
            Warning::new(
                WarningKind::Coloured,
                format!(
                    "the residuals are not white in {} of {} trace channels (Ljung–Box, \
             1 %): the model leaves structure in them, and intervals that assume white \
             residuals would be too narrow; stderr and ci95 are from the coloured-residual \
             (sandwich) covariance where it is wider (up to {widest:.2} times)",
                    structure.n_coloured,
                    structure.white.len()
                ),
            )
            .value(widest),
        );
    }
    if !between_used.is_empty() {
        colour_warnings.push(between_warning(
            setup,
            &between_used,
            structure.cov_b.as_ref().map_or(&[][..], |b| &b.dropped[..]),
        ));
    }
    colour_warnings.extend(dominated_warnings);
    Ok(Assessment {
        cov_c: structure.cov_c,
        coloured: structure.coloured,
        nominal,
        u,
        params,
        interval_warnings,
        values,
        ci95,
        whiteness: structure.white,
        colour_warnings,
        score_tests: structure.score_tests,
        trace_leverage: structure
            .leverage
            .share
            .iter()
            .map(|s| {
                setup
                    .free
                    .iter()
                    .zip(s)
                    .map(|(p, &x)| (p.name.clone(), x))
                    .collect()
            })
            .collect(),
    })
}

/// What the residuals at the optimum say beyond their variance ([`assess`]).
struct ResidualStructure {
    /// Whiteness per trace and channel.
    white: Vec<BlockWhiteness>,
    /// The coloured-residual (sandwich) covariance.
    cov_c: nalgebra::DMatrix<f64>,
    /// Fixed parameters the data contradict.
    score_tests: Vec<ScoreTest>,
    /// Trace channels whose residuals are not white, and whether that makes them coloured.
    n_coloured: usize,
    coloured: bool,
    /// Coloured residuals or a misfit above the noise: the model is wrong.
    wrong: bool,
    /// Each trace's share of the information about each rig parameter.
    leverage: Leverage,
    /// The between-trace (leave-one-trace-out, CR2) covariance, where it exists.
    cov_b: Option<BetweenTrace>,
}

/// Whiteness, sandwich covariance, score tests and between-trace covariance at the
/// optimum (the half of [`assess`] that needs no simulation but the wrong model's refits).
#[allow(clippy::too_many_arguments)]
fn residual_structure(
    setup: &Setup,
    win: &RunResult,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
    nominal: &Nominal,
    jac: &nalgebra::DMatrix<f64>,
    u: &Uncertainty,
    score_cols: Option<score::ScoreColumns>,
) -> ResidualStructure {
    let nf = setup.free.len();
    let blocks = whiteness::blocks(setup);
    let white: Vec<BlockWhiteness> = blocks
        .par_iter()
        .map(|b| whiteness::block_whiteness(b, &nominal.r.as_slice()[b.start..b.start + b.len]))
        .collect();
    let bread = &u.cov / u.s2;
    let cov_c = whiteness::sandwich(jac, &nominal.r, &bread, &blocks, &white);
    let at = score::AtOptimum {
        jac,
        bread: &bread,
        r: &nominal.r,
        s2: u.s2,
        dof: u.dof,
        blocks: &blocks,
        white: &white,
    };
    let score_tests = score_cols.map_or_else(Vec::new, |c| score::score_tests(&at, c));
    let n_coloured = white.iter().filter(|w| !w.white).count();
    let coloured = (n_coloured as f64) > COLOURED_SHARE * white.len() as f64;
    // Who informs what, and the traces' disagreement (CR2 over the traces,
    // linearised), used where the fit says its model is wrong: coloured residuals or a
    // misfit above the noise.
    let rows = trace_rows(setup);
    let info = TraceInformation::new(jac, &nominal.r, nf, &rows);
    let leverage = Leverage::new(&info);
    let wrong = coloured || (u.s2.is_finite() && u.s2 > MISFIT_VARIANCE);
    let cov_b = between::covariance(&info, &leverage).map(|lin| {
        // A wrong model's leave-one-out moves are large: refit them (see `between`).
        let refit = wrong
            .then(|| {
                between::refit_covariance(
                    setup, &win.theta, settings, sims, progress, &info, &leverage, &rows,
                )
            })
            .flatten();
        between::combine(lin, refit)
    });
    ResidualStructure {
        white,
        cov_c,
        score_tests,
        n_coloured,
        coloured,
        wrong,
        leverage,
        cov_b,
    }
}

/// Each trace's rows in the residual vector and its own θ coordinates.
fn trace_rows(setup: &Setup) -> Vec<TraceRows> {
    setup
        .traces
        .iter()
        .enumerate()
        .map(|(k, t)| TraceRows {
            start: t.offset,
            len: t.len,
            nuisance_cols: setup.trace_coordinates(k),
        })
        .collect()
}

/// The note of a parameter one trace dominates ([`crate::fit::intervals::leverage`]) in a fit whose
/// intervals are otherwise widened to the traces' disagreement.
fn dominated_warning(name: &str, trace: &str, share: f64, width_ratio: f64) -> Warning {
    let without = if share >= 1.0 - 1e-6 {
        format!("without it the other traces do not determine {name}")
    } else {
        format!(
            "without it the variance of {name} would be {:.0} times larger",
            1.0 / (1.0 - share)
        )
    };
    Warning::new(
        WarningKind::Interval,
        format!(
            "{trace} carries {:.1} % of the information about {name} ({without}): the \
             traces cannot check each other on {name}, so it gets no between-trace \
             interval and keeps its noise-based ci95 ({width_ratio:.2} times the \
             white-noise width); a bias that trace shares with the model is not covered",
            100.0 * share
        ),
    )
    .parameter(name)
    .trace(trace)
    .value(share)
}

/// The warning of a fit whose intervals the traces' disagreement widened: which
/// parameters, by how much against the white-noise width, and which refits were left
/// out.
fn between_warning(setup: &Setup, used: &[(String, f64)], dropped: &[(usize, String)]) -> Warning {
    let widest = used.iter().map(|x| x.1).fold(1.0, f64::max);
    let names: Vec<String> = used.iter().map(|(n, r)| format!("{n} ({r:.1}×)")).collect();
    let left_out: Vec<String> = dropped
        .iter()
        .map(|(k, p)| {
            format!(
                "; the refit without {} was left out (it put {p} on a bound)",
                setup.traces[*k].source
            )
        })
        .collect();
    Warning::new(
        WarningKind::Interval,
        format!(
            "the traces disagree more than the noise explains (leave-one-trace-out \
             spread, CR2): the ci95 of {} are widened to the between-trace intervals \
             (width against the white-noise interval in brackets){}; a wrong model can \
             still be biased beyond them",
            names.join(", "),
            left_out.concat()
        ),
    )
    .value(widest)
}

/// What the user should doubt about the parameters: poorly determined or correlated
/// ones, values on a bound, a solver that did not converge, residuals above the noise.
pub(crate) fn parameter_warnings(setup: &Setup, win: &RunResult, a: &Assessment) -> Vec<Warning> {
    let mut warnings =
        uncertainty::identifiability_warnings(&setup.theta_names(), &a.u, &a.values, &a.ci95);
    // Per-trace values move together through the shared parameters, and each trace's with
    // what that trace alone separates it from: FIT.json's `per_trace` states their
    // uncertainty, a pair warning per trace would only repeat it.
    let per_trace: Vec<String> = setup
        .per_trace
        .iter()
        .map(|p| format!("{}[", p.name))
        .collect();
    warnings.retain(|w| {
        w.kind != crate::fit::vocabulary::verdict::WarningKind::Correlated
            || !per_trace.iter().any(|p| w.text.contains(p.as_str()))
    });
    for (i, p) in setup.free.iter().enumerate() {
        let th = win.theta[i];
        // θ is ln(value) or value/scale, so one relative width serves every parameter.
        let w = 1e-6 * (p.hi - p.lo).abs().max(1.0);
        if th <= p.lo + w || th >= p.hi - w {
            let lower = th <= p.lo + w;
            let side = if lower { "lower" } else { "upper" };
            let (dlo, dhi) = p.info.rule.domain();
            let bound = if lower { p.bounds.0 } else { p.bounds.1 };
            if (lower && bound <= dlo) || (!lower && bound >= dhi) {
                // A bound that is the physical limit: nothing lies beyond it to widen to.
                warnings.push(
                    Warning::new(
                        WarningKind::Limit,
                        format!(
                            "{} = {} is at its physical limit: the data show none of it, and \
                             its interval is one-sided there",
                            p.name,
                            crate::numfmt::sig(p.from_theta(th), 4),
                        ),
                    )
                    .parameter(p.name.clone())
                    .value(p.from_theta(th)),
                );
                continue;
            }
            let hint = Hint::WidenBounds {
                parameter: p.name.clone(),
            };
            warnings.push(
                Warning::new(
                    WarningKind::Bound,
                    format!(
                        "{} = {} sits at its {side} bound: the best value may lie beyond \
                         it, and its interval is not reliable; {hint}",
                        p.name,
                        crate::numfmt::sig(p.from_theta(th), 4),
                    ),
                )
                .parameter(p.name.clone())
                .value(p.from_theta(th))
                .hint(hint),
            );
        }
    }
    if !win.converged {
        warnings.push(Warning::new(
            WarningKind::NotConverged,
            format!("the solver did not converge: {}", win.reason),
        ));
    }
    let s2 = a.u.s2;
    if s2.is_finite() && s2 > MISFIT_VARIANCE {
        warnings.push(
            Warning::new(
                WarningKind::Misfit,
                format!(
            "the residuals are {:.2} times the noise level (residual variance {s2:.3}): the \
             model does not describe the data to the noise (an unmodelled effect, or noise \
             that is not white); the intervals are scaled by it but assume the model is right",
            s2.sqrt()
        ),
            )
            .value(s2),
        );
    }
    warnings
}
