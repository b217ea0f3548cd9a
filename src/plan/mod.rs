//! The next experiment: which run(s) most reduce what a fit does not know (docs/plan.md).
//!
//! [`plan`] conducts four steps, one module each:
//!
//! 1. [`information`] — the information in hand: the Fisher information of the traces
//!    already fitted, rebuilt by replaying them at the fitted rig (or, without traces, the
//!    inverse of FIT.json's covariance), and that of every candidate run, both through
//!    the fit's own residuals and Jacobian;
//! 2. [`library`] — the candidate runs (start of the chambers × valve × `y0` × a
//!    parametrised throttle `sequence`), within the rig's limits;
//! 3. [`convex`] — stage 1, the approximate design: weights over the library minimising
//!    the [`criterion`] (A/c: a clarabel second-order-cone program; D: Fedorov–Wynn),
//!    rounded to the requested number of runs by a greedy choice among the weighted
//!    candidates;
//! 4. [`refine`] — stage 2, a derivative-free pattern search on each chosen run's
//!    continuous parameters (`y0`, waiting time, opening, travel) against the criterion
//!    of the whole plan.
//!
//! The predictions are then recomputed with the fit's covariance-grade Jacobian, and
//! [`report`] writes the experiment files and PLAN.json.
//!
//! Determinism: the library, the search and every parallel map have a fixed order; the
//! result does not depend on the thread count.

pub mod convex;
pub mod criterion;
pub mod information;
pub mod library;
pub mod refine;
pub mod report;
pub mod robust;
pub mod samples;
pub mod sequential;

use crate::error::{Error, InputError};
use crate::experiment::Experiment;
use crate::fit::FitOutcome;
use crate::params::Rig;
use crate::trace::{Channel, Trace};
use criterion::{covariance, Criterion};
use information::{Context, Precision};
use library::{Candidate, Limits};
use nalgebra::DMatrix;
use rayon::prelude::*;
use robust::{RobustRequest, SampleSet};

/// Relative standard error above which a fitted parameter counts as poorly determined
/// (the default targets).
pub const POORLY_DETERMINED: f64 = 0.05;

/// Largest number of weighted candidates the rounding chooses among.
pub const SUPPORT_MAX: usize = 8;

/// What to plan.
#[derive(Debug, Clone)]
pub struct PlanRequest {
    /// Target parameters (`None`: those the fit determines poorly, else every free one).
    pub targets: Option<Vec<String>>,
    /// The criterion.
    pub criterion: Criterion,
    /// Number of runs to plan.
    pub runs: usize,
    /// The limits of a run.
    pub limits: Limits,
    /// Evaluations the local refinement may spend per run.
    pub refine_budget: usize,
}

/// Where the information in hand came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InfoSource {
    /// Replaying the fitted traces.
    Traces,
    /// Inverting FIT.json's covariance.
    Covariance,
}

impl InfoSource {
    /// Name in PLAN.json.
    pub fn name(self) -> &'static str {
        match self {
            InfoSource::Traces => "traces",
            InfoSource::Covariance => "covariance",
        }
    }
}

/// One planned run.
#[derive(Debug, Clone)]
pub struct PlannedRun {
    /// Its parameters.
    pub candidate: Candidate,
    /// Its experiment file.
    pub experiment: Experiment,
    /// Its information (relative coordinates, covariance-grade Jacobian).
    pub info: DMatrix<f64>,
    /// Information (relative) after this run and the runs before it.
    pub info_after: DMatrix<f64>,
    /// Covariance (relative) after this run and the runs before it.
    pub cov_after: DMatrix<f64>,
    /// Criterion of stage 1's choice before the refinement, and after it.
    pub criterion_before_refine: f64,
    /// Criterion after the refinement (screening Jacobian).
    pub criterion_after_refine: f64,
    /// Pattern-search evaluations spent.
    pub refine_evaluations: usize,
}

/// A plan.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The fitted rig and the coordinates.
    pub ctx: Context,
    /// The target indices into `ctx.free`.
    pub targets: Vec<usize>,
    /// Targets no feasible run can inform (left out of the criterion).
    pub unidentifiable: Vec<String>,
    /// Where the information in hand came from.
    pub source: InfoSource,
    /// The criterion.
    pub criterion: Criterion,
    /// Information in hand (relative).
    pub info_now: DMatrix<f64>,
    /// Covariance in hand (relative).
    pub cov_now: DMatrix<f64>,
    /// The runs, in order.
    pub runs: Vec<PlannedRun>,
    /// Stage 1: weights over the feasible library.
    pub weights: convex::Weights,
    /// The feasible candidates of the library.
    pub library: Vec<Candidate>,
    /// Candidates left out for breaking a limit.
    pub rejected: usize,
    /// Plain-words remarks (a run that barely helps, targets left out).
    pub remarks: Vec<String>,
    /// What the robust plan found over the samples (`None`: a nominal plan).
    pub robust: Option<RobustOutcome>,
}

/// A robust plan's view over the samples of today's uncertainty ([`robust`]).
#[derive(Debug, Clone)]
pub struct RobustOutcome {
    /// What was asked.
    pub request: RobustRequest,
    /// The library evaluated at every sample.
    pub set: SampleSet,
    /// The aggregate criterion (screening precision) of today's information.
    pub criterion_now: f64,
    /// Stage 1's relaxed optimum: the aggregate criterion at the shared weights.
    pub criterion_relaxed: f64,
    /// The aggregate criterion of the rounded plan (the whole runs, before the
    /// covariance-grade predictions); never below `criterion_relaxed` (docs/plan.md).
    pub criterion_rounded: f64,
    /// The aggregate criterion after the robust refinement (screening precision).
    pub criterion_refined: f64,
    /// `[lo, hi]` over the samples of every free parameter's standard error today,
    /// natural units.
    pub range_now: Vec<[f64; 2]>,
    /// The same after runs 1..k, for every k.
    pub ranges_after: Vec<Vec<[f64; 2]>>,
}

impl RobustOutcome {
    /// `hi / lo` of parameter `i`'s range after all runs.
    pub fn span_final(&self, i: usize) -> f64 {
        let r = self.ranges_after.last().map_or(self.range_now[i], |v| v[i]);
        r[1] / r[0]
    }
}

impl Plan {
    /// Relative stderr → natural units for parameter `i`.
    pub fn natural(&self, i: usize, rel_var: f64) -> f64 {
        rel_var.sqrt() * self.ctx.refs[i]
    }

    /// Covariance after all runs.
    pub fn cov_final(&self) -> &DMatrix<f64> {
        self.runs
            .last()
            .map(|r| &r.cov_after)
            .unwrap_or(&self.cov_now)
    }
}

/// The fitted rig, free parameters and noise levels of a fit (FIT.json), over `base`
/// (the rig a user gives; FIT.json's `rig` and `params` values override it). `noise`
/// overrides the noise levels the fit found, per channel.
pub fn context_from_fit(
    fit: &FitOutcome,
    base: &Rig,
    noise: &[(Channel, f64)],
) -> Result<Context, InputError> {
    if fit.params.is_empty() {
        return Err(InputError::new(
            "'params' is missing or empty: the fit has no free parameter to plan for",
        ));
    }
    let mut rig = *base;
    for (name, v) in &fit.rig {
        rig.set(name, *v).map_err(|e| e.context("rig"))?;
    }
    // Parameters fitted with one value per trace (`per_trace`, not the thermal law's
    // derived values): nuisances of each run, not shared coordinates.
    let per_trace: Vec<String> = fit
        .per_trace
        .iter()
        .filter(|(_, p)| p.kind == "per-trace")
        .map(|(n, _)| n.clone())
        .collect();
    let listed: Vec<String> = fit.settings.free.clone();
    let free: Vec<String> =
        if listed.len() == fit.params.len() && listed.iter().all(|n| fit.params.contains_key(n)) {
            listed
        } else {
            fit.params.keys().cloned().collect()
        };
    let free: Vec<String> = free
        .into_iter()
        .filter(|n| !per_trace.contains(n))
        .collect();
    if free.is_empty() {
        return Err(InputError::new(format!(
            "every free parameter of the fit is fitted per trace ({}): no shared parameter \
             for a next run to inform",
            per_trace.join(", ")
        )));
    }
    let mut trace_ratios: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for name in &per_trace {
        Rig::info(name).map_err(|e| e.context("per_trace"))?;
        let p = &fit.per_trace[name];
        let mean = p.mean;
        if !(mean.is_finite() && mean != 0.0) {
            return Err(InputError::new(format!(
                "per_trace.{name}: missing or non-numeric 'mean'"
            )));
        }
        rig.set(name, mean)
            .map_err(|e| e.context(&format!("per_trace.{name}")))?;
        for v in &p.traces {
            trace_ratios
                .entry(v.source.clone())
                .or_default()
                .push(v.value / mean);
        }
    }
    let mut values = vec![];
    let mut refs = vec![];
    for name in &free {
        let info = Rig::info(name).map_err(|e| e.context("params"))?;
        let v = fit.params[name].value;
        if !v.is_finite() {
            return Err(InputError::new(format!(
                "params.{name}: missing or non-numeric 'value'"
            )));
        }
        rig.set(name, v)
            .map_err(|e| e.context(&format!("params.{name}")))?;
        values.push(v);
        refs.push(Context::reference(info, v));
    }
    rig.validate().map_err(|e| e.context("the fitted rig"))?;
    // Noise per channel: the median over the fitted traces, overridden by `noise`.
    let mut levels: Vec<(Channel, f64)> = vec![];
    for c in Channel::FITTED {
        if let Some(&(_, s)) = noise.iter().rev().find(|(n, _)| *n == c) {
            levels.push((c, s));
            continue;
        }
        let mut v: Vec<f64> = fit
            .traces
            .iter()
            .filter_map(|t| t.noise.get(c.name()).copied())
            .filter(|s| s.is_finite() && *s > 0.0)
            .collect();
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        levels.push((c, v[v.len() / 2]));
    }
    if !levels.iter().any(|(c, _)| *c == Channel::Position) {
        return Err(InputError::new(
            "the fit records no noise level of the position (no 'traces' with 'noise'): \
             give the channels' noise levels with `noise` position=SIGMA,p_h1=SIGMA,...",
        ));
    }
    // Each fitted trace's own levels, but for the channels `noise` gives for all.
    let trace_noise: std::collections::BTreeMap<String, Vec<(Channel, f64)>> = fit
        .traces
        .iter()
        .map(|t| {
            let own = Channel::FITTED
                .into_iter()
                .filter(|c| !noise.iter().any(|(n, _)| n == c))
                .filter_map(|c| {
                    let s = *t.noise.get(c.name())?;
                    (s.is_finite() && s > 0.0).then_some((c, s))
                })
                .collect();
            (t.source.clone(), own)
        })
        .collect();
    let sensor_offsets = fit.settings.sensor_offsets;
    Ok(Context {
        trace_noise,
        oil_temp_c: default_oil_temp(fit, &rig),
        rig,
        free,
        values,
        refs,
        noise: levels,
        sensor_offsets,
        per_trace,
        trace_ratios,
    })
}

/// The planned runs' oil temperature when nobody names one: for a rig that follows the
/// temperature (a thermal fit), the mean of the fitted runs' temperatures (the fit's
/// per-run values record them), so the next run is planned for the morning the fit saw;
/// `None` for a rig that does not follow it, or a fit that records no temperature (then
/// [`Context::check_oil_temp`] asks for one).
fn default_oil_temp(fit: &FitOutcome, rig: &Rig) -> Option<f64> {
    if !crate::thermal::follows(rig) {
        return None;
    }
    let temps: Vec<f64> = fit
        .per_trace
        .values()
        .flat_map(|p| p.traces.iter().filter_map(|v| v.oil_temp_c))
        .collect();
    (!temps.is_empty()).then(|| temps.iter().sum::<f64>() / temps.len() as f64)
}

/// Relative standard errors and correlation of FIT.json, in `ctx.free` order.
fn fit_relative_covariance(fit: &FitOutcome, ctx: &Context) -> (Vec<f64>, DMatrix<f64>) {
    let se: Vec<f64> = ctx
        .free
        .iter()
        .enumerate()
        .map(|(i, n)| fit.params[n].stderr / ctx.refs[i])
        .collect();
    let names: Vec<&str> = ctx.free.iter().map(String::as_str).collect();
    (se, fit_correlation(fit, &names))
}

/// FIT.json's correlation of the parameters `names`, in that order: 1 on the diagonal, 0
/// where the file has no coefficient, NaN where it has an undetermined one.
fn fit_correlation(fit: &FitOutcome, names: &[&str]) -> DMatrix<f64> {
    let n = names.len();
    DMatrix::from_fn(n, n, |i, j| {
        if i == j {
            return 1.0;
        }
        fit.correlation.between(names[i], names[j]).unwrap_or(0.0)
    })
}

/// The information in hand: from `traces` replayed at the fitted rig (each from the `y0`
/// and command phase the fit found for it, matched by source, else its first position
/// sample and the phase its replay starts from), or without
/// traces from FIT.json's covariance. Scaled by `1/s²` when the fit's residual variance
/// `s²` exceeds 1 (a model that misses the data by more than the noise; the planned
/// runs are scaled alike).
pub fn information_now(
    fit: &FitOutcome,
    ctx: &Context,
    traces: &[Trace],
) -> Result<(DMatrix<f64>, InfoSource), Error> {
    information_now_at(fit, ctx, traces, Precision::Final)
}

/// [`information_now`] at a given precision (a robust plan's samples use the screening
/// one), at the rig and coordinates of `ctx` (a sample's, for a robust plan).
pub fn information_now_at(
    fit: &FitOutcome,
    ctx: &Context,
    traces: &[Trace],
    precision: Precision,
) -> Result<(DMatrix<f64>, InfoSource), Error> {
    if traces.is_empty() {
        let (se, corr) = fit_relative_covariance(fit, ctx);
        return Ok((
            information::information_from_covariance(&se, &corr),
            InfoSource::Covariance,
        ));
    }
    let fitted = |t: &Trace| {
        fit.traces
            .iter()
            .find(|f| f.source == t.source && f.y0.is_finite())
    };
    let y0s: Vec<f64> = traces
        .iter()
        .map(|t| fitted(t).map_or(t.position[0], |f| f.y0))
        .collect();
    let phases: Vec<Option<f64>> = traces
        .iter()
        .map(|t| fitted(t).map(|f| f.command_phase).filter(|p| p.is_finite()))
        .collect();
    // Each trace's command and logged supply read as the fit read them (its
    // `throttle_replay`, which may have come from a metadata override rather than the
    // file, and its `supply_replay`, which the fit chose by likelihood).
    let traces: Vec<Trace> = traces
        .iter()
        .map(|t| {
            let mut t = t.clone();
            if let Some(f) = fitted(&t).filter(|f| {
                crate::fit::replay::CommandReplay::NAMES.contains(&f.throttle_replay.as_str())
            }) {
                t.set_meta("throttle_replay", f.throttle_replay.as_str());
            }
            if let Some(f) = fitted(&t).filter(|f| {
                crate::fit::replay::SupplyReplay::NAMES.contains(&f.supply_replay.as_str())
            }) {
                let how = f.supply_replay.clone();
                t.set_meta(crate::fit::replay::SUPPLY_REPLAY_KEY, how);
            }
            t
        })
        .collect();
    let m = information::traces_information(ctx, &traces, &y0s, &phases, precision)?;
    Ok((m / misfit_scale(fit), InfoSource::Traces))
}

/// `max(s², 1)` of a fit (1 when it has none).
pub fn misfit_scale(fit: &FitOutcome) -> f64 {
    let s2 = fit.residual_variance;
    if s2.is_finite() && s2 > 1.0 {
        s2
    } else {
        1.0
    }
}

/// The default targets: free parameters with a relative standard error above
/// [`POORLY_DETERMINED`] (or none), else every free parameter.
pub fn default_targets(ctx: &Context, cov_now: &DMatrix<f64>) -> Vec<usize> {
    let poor: Vec<usize> = (0..ctx.p())
        .filter(|&i| {
            let se = cov_now[(i, i)].sqrt();
            se.is_nan() || se > POORLY_DETERMINED
        })
        .collect();
    if poor.is_empty() {
        (0..ctx.p()).collect()
    } else {
        poor
    }
}

/// The feasible candidates, their informations, and how many were left out.
type Library = (Vec<Candidate>, Vec<DMatrix<f64>>, usize);

/// Information of every candidate that respects the limits (screening precision), in
/// library order; the rest are counted.
fn library_information(ctx: &Context, lim: &Limits, scale: f64) -> Result<Library, Error> {
    let cands = library::library(&ctx.rig, lim)?;
    let evaluated: Vec<Result<Option<DMatrix<f64>>, Error>> = cands
        .par_iter()
        .map(|c| candidate_information(ctx, c, lim, Precision::Screening, scale))
        .collect();
    let mut keep = vec![];
    let mut infos = vec![];
    let mut rejected = 0;
    for (c, r) in cands.into_iter().zip(evaluated) {
        match r? {
            Some(m) => {
                keep.push(c);
                infos.push(m);
            }
            None => rejected += 1,
        }
    }
    Ok((keep, infos, rejected))
}

/// A candidate's information, or `None` when it breaks a limit (or cannot be replayed).
pub fn candidate_information(
    ctx: &Context,
    c: &Candidate,
    lim: &Limits,
    precision: Precision,
    scale: f64,
) -> Result<Option<DMatrix<f64>>, Error> {
    if c.violation(&ctx.rig, lim)?.is_some() {
        return Ok(None);
    }
    match information::experiment_information(ctx, &c.experiment(lim), precision) {
        Ok(m) => Ok(Some(m / scale)),
        Err(Error::Sim(_)) => Ok(None),
        Err(e) => Err(e),
    }
}

/// Plans `req.runs` runs for the fit `fit` (module docs). An impossible request — no
/// candidate within the limits, or no target that any feasible run informs — is an
/// [`Error::Input`] naming why.
pub fn plan(
    fit: &FitOutcome,
    ctx: Context,
    traces: &[Trace],
    req: &PlanRequest,
) -> Result<Plan, Error> {
    plan_with(fit, ctx, traces, req, None)
}

/// [`plan`] for the samples of today's uncertainty ([`robust`]): stage 1 and the
/// rounding optimise the expected or worst-case criterion over them, with weights
/// shared by every sample; stage 2 refines each run for the same aggregate over
/// [`robust::REFINE_SAMPLES`] of the samples. The predictions at the estimate are as
/// [`plan`]'s, and [`Plan::robust`] holds their ranges over the samples.
pub fn plan_robust(
    fit: &FitOutcome,
    ctx: Context,
    traces: &[Trace],
    req: &PlanRequest,
    robust: &RobustRequest,
) -> Result<Plan, Error> {
    plan_with(fit, ctx, traces, req, Some(robust))
}

fn plan_with(
    fit: &FitOutcome,
    ctx: Context,
    traces: &[Trace],
    req: &PlanRequest,
    robust: Option<&RobustRequest>,
) -> Result<Plan, Error> {
    ctx.check_oil_temp()?;
    let lim = req.limits;
    let scale = misfit_scale(fit);
    let named: Option<Vec<usize>> = match &req.targets {
        Some(names) => Some(
            names
                .iter()
                .map(|n| {
                    ctx.free.iter().position(|f| f == n).ok_or_else(|| {
                        let why = if ctx.per_trace.contains(n) {
                            "fitted per trace, so each run's own value is a nuisance of that \
                             run and no next run informs it; the shared parameters are"
                        } else {
                            "not a free parameter of the fit"
                        };
                        InputError::new(format!("`target` {n}: {why} ({})", ctx.free.join(", ")))
                    })
                })
                .collect::<Result<_, _>>()?,
        ),
        None => None,
    };
    if req.criterion == Criterion::C && named.as_ref().is_some_and(|t| t.len() != 1) {
        return Err(InputError::new(format!(
            "`criterion` c: the c-optimal design is for one target parameter, {} given \
             (use `criterion` a for several)",
            named.as_ref().map_or(0, Vec::len)
        ))
        .into());
    }
    let (info_now, source) = information_now(fit, &ctx, traces)?;
    let cov_now = covariance(&info_now);
    let mut targets = named.unwrap_or_else(|| default_targets(&ctx, &cov_now));
    if req.criterion == Criterion::C && targets.len() != 1 {
        return Err(InputError::new(format!(
            "`criterion` c: the c-optimal design is for one target parameter, {} given \
             (use `criterion` a for several)",
            targets.len()
        ))
        .into());
    }
    let (library, infos, rejected) = library_information(&ctx, &lim, scale)?;
    if library.is_empty() {
        return Err(InputError::new(format!(
            "no candidate run respects the limits (stroke margin, `p_min` {} Pa, `p_max` \
             {} Pa, `t_end` {} s) on the fitted rig",
            lim.p_min, lim.p_max, lim.t_end
        ))
        .into());
    }
    // Which targets can any feasible run inform at all?
    let mut all = info_now.clone();
    for f in &infos {
        all += f;
    }
    let cov_all = covariance(&all);
    let unidentifiable: Vec<String> = targets
        .iter()
        .filter(|&&t| !cov_all[(t, t)].is_finite())
        .map(|&t| ctx.free[t].clone())
        .collect();
    let mut remarks = vec![];
    if !ctx.per_trace.is_empty() {
        remarks.push(format!(
            "{} fitted per trace: each run's own value is a nuisance of that run (a planned \
             run's too, at the mean), so no run informs another's, and it is no target",
            ctx.per_trace.join(", ")
        ));
    }
    if let Some(t) = ctx.oil_temp_c {
        remarks.push(format!(
            "the planned runs at an oil temperature of {t} °C (c_eta {} N s/m by the fitted \
             law); `oil_temp` sets another",
            crate::numfmt::sig(crate::thermal::at_oil_temp(&ctx.rig, t).c_eta, 5)
        ));
    }
    if !unidentifiable.is_empty() {
        targets.retain(|&t| cov_all[(t, t)].is_finite());
        if targets.is_empty() {
            return Err(InputError::new(format!(
                "no feasible run helps: {} cannot be determined from the channels measured \
                 ({}) by any run of the library, even all of them together (structurally \
                 unidentifiable: only a combination with other free parameters enters the \
                 model); fix {} or measure more",
                unidentifiable.join(", "),
                ctx.noise
                    .iter()
                    .map(|(c, _)| c.name())
                    .collect::<Vec<_>>()
                    .join(", "),
                if unidentifiable.len() == 1 {
                    "it"
                } else {
                    "them"
                }
            ))
            .into());
        }
        remarks.push(format!(
            "no feasible run can determine {} (structurally unidentifiable from the channels \
             measured): planned for the other targets only",
            unidentifiable.join(", ")
        ));
    }
    let stage1 =
        |e: crate::conic::ConicError| Error::Numerical(format!("plan: stage 1 failed: {e}"));
    let (weights, chosen, robust_set) = match robust {
        None => {
            let weights = convex::optimal_weights(
                req.criterion,
                &info_now,
                &infos,
                &targets,
                req.runs as f64,
            )
            .map_err(stage1)?;
            let chosen = refine::round(
                req.criterion,
                &info_now,
                &infos,
                &weights.w,
                &targets,
                req.runs,
            );
            (weights, chosen, None)
        }
        Some(r) => {
            let drawn = samples::draw(fit, &ctx.free, r.samples);
            let goal = robust::Goal {
                criterion: req.criterion,
                aggregate: r.aggregate,
                targets: &targets,
                runs: req.runs,
            };
            let set = robust::evaluate(fit, &ctx, traces, drawn, &library, &lim, scale, goal)?;
            // Stage 1 over the shortlist at every sample; the weights then spread over
            // the library (zero off the shortlist).
            let short = set.weights(goal)?;
            let picked = refine::round_by(&short.w, req.runs, |ch| {
                r.aggregate.of(set.values(req.criterion, ch, &targets))
            });
            let mut w = vec![0.0; library.len()];
            for (j, &i) in set.candidates.iter().enumerate() {
                w[i] = short.w[j];
            }
            let weights = convex::Weights { w, ..short };
            (weights, picked, Some((*r, set)))
        }
    };
    // The chosen candidates as indices into the library (a robust plan's `chosen` index
    // its sample set's shortlist).
    let chosen_lib: Vec<usize> = match &robust_set {
        Some((_, set)) => chosen.iter().map(|&j| set.candidates[j]).collect(),
        None => chosen.clone(),
    };
    // Stage 2, run by run, the others held.
    let mut picked: Vec<(Candidate, DMatrix<f64>)> = chosen_lib
        .iter()
        .map(|&i| (library[i], infos[i].clone()))
        .collect();
    let mut refine_stats = vec![];
    // A robust plan's runs at every kept sample (from the library, replaced as refined).
    let mut at_samples: Vec<Vec<DMatrix<f64>>> = match &robust_set {
        Some((_, set)) => chosen
            .iter()
            .map(|&i| set.infos.iter().map(|row| row[i].clone()).collect())
            .collect(),
        None => vec![],
    };
    for k in 0..picked.len() {
        let mut others = info_now.clone();
        for (j, (_, f)) in picked.iter().enumerate() {
            if j != k {
                others += f;
            }
        }
        match &robust_set {
            None => {
                let r = refine::refine(
                    &ctx,
                    &picked[k].0,
                    &picked[k].1,
                    &others,
                    &targets,
                    req.criterion,
                    &lim,
                    scale,
                    req.refine_budget,
                )?;
                refine_stats.push((r.before, r.after, r.evaluations));
                picked[k] = (r.candidate, r.info);
            }
            Some((request, set)) => {
                // The aggregate over a subset of the samples, the other runs held.
                let held: Vec<&[DMatrix<f64>]> = at_samples
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != k)
                    .map(|(_, v)| v.as_slice())
                    .collect();
                let base = set.information_with(&held);
                let t0 = targets[0];
                let key: Vec<f64> = base
                    .iter()
                    .zip(&at_samples[k])
                    .zip(&set.ctxs)
                    .map(|((b, f), c)| covariance(&(b + f))[(t0, t0)].sqrt() * c.refs[t0])
                    .collect();
                let sub = set.refine_subset(&key);
                let with = |fs: &[DMatrix<f64>]| -> Vec<DMatrix<f64>> {
                    sub.iter().zip(fs).map(|(&s, f)| &base[s] + f).collect()
                };
                let value = |fs: &[DMatrix<f64>]| {
                    request
                        .aggregate
                        .of(with(fs).iter().zip(&sub).map(|(m, &s)| {
                            set.against_best(req.criterion, s, req.criterion.value(m, &targets))
                        }))
                };
                let start_sub: Vec<DMatrix<f64>> =
                    sub.iter().map(|&s| at_samples[k][s].clone()).collect();
                let before = value(&start_sub);
                type State = (DMatrix<f64>, Vec<DMatrix<f64>>);
                let (c, (f, _), after, evals) = refine::compass(
                    &ctx,
                    &lim,
                    (picked[k].0, (picked[k].1.clone(), start_sub), before),
                    req.refine_budget,
                    |c| -> Result<Option<(State, f64)>, Error> {
                        let Some(f) =
                            candidate_information(&ctx, c, &lim, Precision::Screening, scale)?
                        else {
                            return Ok(None);
                        };
                        let fs = set.run_information(c, &sub, &lim, scale)?;
                        let v = value(&fs);
                        Ok(Some(((f, fs), v)))
                    },
                )?;
                if c != picked[k].0 {
                    let all: Vec<usize> = (0..set.ctxs.len()).collect();
                    at_samples[k] = set.run_information(&c, &all, &lim, scale)?;
                }
                refine_stats.push((before, after, evals));
                picked[k] = (c, f);
            }
        }
    }
    // Covariance-grade predictions.
    let finals: Vec<Result<Option<DMatrix<f64>>, Error>> = picked
        .par_iter()
        .map(|(c, _)| candidate_information(&ctx, c, &lim, Precision::Final, scale))
        .collect();
    let mut runs = vec![];
    let mut m = info_now.clone();
    for (((c, _), f), (before, after, evals)) in picked.iter().zip(finals).zip(refine_stats) {
        let f = f?.ok_or_else(|| {
            Error::Numerical(
                "plan: a refined run cannot be replayed at the covariance tolerance".into(),
            )
        })?;
        m += &f;
        runs.push(PlannedRun {
            candidate: *c,
            experiment: c.experiment(&lim),
            info: f,
            cov_after: covariance(&m),
            info_after: m.clone(),
            criterion_before_refine: before,
            criterion_after_refine: after,
            refine_evaluations: evals,
        });
    }
    let robust = robust_set.map(|(request, set)| {
        let ranges = |k: usize| -> Vec<[f64; 2]> {
            let held: Vec<&[DMatrix<f64>]> = at_samples[..k].iter().map(Vec::as_slice).collect();
            let covs: Vec<DMatrix<f64>> =
                set.information_with(&held).iter().map(covariance).collect();
            (0..ctx.p()).map(|i| set.stderr_range(&covs, i)).collect()
        };
        let all: Vec<&[DMatrix<f64>]> = at_samples.iter().map(Vec::as_slice).collect();
        let agg = |chosen: &[usize]| {
            request
                .aggregate
                .of(set.values(req.criterion, chosen, &targets))
        };
        RobustOutcome {
            request,
            criterion_now: agg(&[]),
            criterion_relaxed: weights.value,
            criterion_rounded: agg(&chosen),
            criterion_refined: request.aggregate.of(set
                .information_with(&all)
                .iter()
                .enumerate()
                .map(|(s, m)| {
                    set.against_best(req.criterion, s, req.criterion.value(m, &targets))
                })),
            range_now: ranges(0),
            ranges_after: (1..=chosen.len()).map(ranges).collect(),
            set,
        }
    });
    if let Some(r) = &robust {
        let left_out = r.set.samples.points.len() - r.set.kept.len();
        if left_out > 0 {
            remarks.push(format!(
                "{left_out} of {} samples of today's uncertainty were left out: today's \
                 traces cannot be replayed there",
                r.set.samples.points.len()
            ));
        }
    }
    let mut plan = Plan {
        ctx,
        targets,
        unidentifiable,
        source,
        criterion: req.criterion,
        info_now,
        cov_now,
        runs,
        weights,
        library,
        rejected,
        remarks,
        robust,
    };
    let helps = plan.targets.iter().any(|&t| {
        let now = plan.cov_now[(t, t)];
        let after = plan.cov_final()[(t, t)];
        after.is_nan() || after.sqrt() < 0.95 * now.sqrt()
    });
    if !helps {
        plan.remarks.push(
            "no feasible run helps much: the planned runs reduce no target's standard error \
             by more than 5 %"
                .to_string(),
        );
    }
    Ok(plan)
}
