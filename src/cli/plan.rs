//! `pneuhyd plan`: the command-line face of [`crate::plan`].
//!
//! Outputs are checked before the work starts and written through a temporary file and a
//! rename once everything is rendered, so a failed run leaves no output file.

use super::input::ReadArgs;
use super::outputs::{self, Output};
use super::CmdResult;
pub use super::RigArgs;
use crate::design::problem::{DEFAULT_P_MAX, DEFAULT_P_MIN};
use crate::error::{Error, InputError};
use crate::fit::read_fit_json;
use crate::limits;
use crate::plan::criterion::Criterion;
use crate::plan::library::Limits;
use crate::plan::robust::{Aggregate, RobustRequest, PROMISE_FACTOR};
use crate::plan::samples::{DEFAULT_SAMPLES, SAMPLES_RANGE};
use crate::plan::{self, report, PlanRequest};
use crate::trace::{Channel, ColumnMap, ReadOptions, Trace};
use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Plan the next experiment(s): which run most reduces the uncertainty a fit leaves.
#[derive(Args, Debug, Clone)]
#[command(
    long_about = "Plan the next experiment (docs/plan.md): from a fit's rig and the \
information it already has (the Fisher information of the fitted traces, rebuilt by \
replaying --traces at the fitted rig; without --traces the inverse of FIT.json's \
covariance), choose the run(s) that most reduce the uncertainty of the target parameters. \
The search space is the run start (settled, reversed, exhausted), y0, the valve direction \
and a throttle `sequence` (shut for a while, open to a level as fast as the valve allows, \
close on a position trigger), within the stroke, --t-c and [--p-min, --p-max]. Stage 1 \
weights a candidate library (A/c-optimal: a clarabel second-order-cone program; D-optimal: \
the Fedorov-Wynn algorithm); stage 2 refines the chosen runs' parameters by a compass \
search.\n\n\
Writes NEXT.toml (--out; with --runs K > 1, NEXT-1.toml ... NEXT-K.toml), experiment files \
that `pneuhyd simulate` and `pneuhyd synth` run as they are, and optionally PLAN.json \
(--report): the predicted standard error of every free parameter now and after each run, \
the correlations after, each run's duration. A target that no run can determine from the \
channels measured is named; when no target can be helped, plan exits with status 2 and \
says why.\n\n\
--robust plans for today's uncertainty instead of today's estimate: the criterion is \
evaluated at --samples points (from the fit's profile intervals where its linearised \
covariance means nothing, from its covariance elsewhere), each sample's against the best \
plan of the library there, and its mean (expected) or worst case (minimax) is optimised, \
with weights shared by the samples; PLAN.json then \
gives every predicted standard error's range over the samples, and stdout says when a \
range spans more than a factor of 3. --after NEXT.csv (or a folder of new runs) first \
refits with the new runs, then plans the next one (docs/plan.md, \"The loop\")."
)]
pub struct PlanArgs {
    /// The fit to plan for: FIT.json of `pneuhyd fit` (its rig, free parameters, noise
    /// levels and covariance).
    #[arg(long, value_name = "FIT.json")]
    pub fit: PathBuf,
    /// The traces that fit used: their information is rebuilt by replaying them at the
    /// fitted rig (more precise than FIT.json's covariance, which is used without them).
    #[arg(long, num_args = 1.., value_name = "TRACE")]
    pub traces: Vec<PathBuf>,
    /// Output experiment file (NEXT.toml; NEXT-1.toml ... with --runs > 1).
    #[arg(long, value_name = "NEXT.toml")]
    pub out: PathBuf,
    /// Also write PLAN.json: predicted standard errors now and after each run, correlations,
    /// durations, stage 1's weights.
    #[arg(long, value_name = "PLAN.json")]
    pub report: Option<PathBuf>,
    /// Target parameters, NAME,... (free parameters of the fit) [default: those the fit
    /// determines to worse than 5 %, else all free ones].
    #[arg(long, value_delimiter = ',', value_name = "NAME,...")]
    pub target: Vec<String>,
    /// Design criterion: a (sum of the targets' relative variances), c (one target's
    /// variance) or d (log det of the targets' covariance).
    #[arg(long, default_value = "a", value_parser = parse_criterion, value_name = "a|c|d")]
    pub criterion: Criterion,
    /// Length of each planned log, s.
    #[arg(long = "t-end", default_value_t = 2.0, value_name = "S", value_parser = super::units::seconds)]
    pub t_end: f64,
    /// Number of runs to plan.
    #[arg(long, default_value_t = 1, value_name = "K")]
    pub runs: usize,
    /// Full-stroke time of the throttle, s: an opening change du takes at least |du| t_c.
    #[arg(long = "t-c", default_value_t = 0.03, value_name = "S", value_parser = super::units::seconds)]
    pub t_c: f64,
    /// Lowest admissible hydraulic pressure, Pa absolute (as `design`).
    #[arg(long = "p-min", default_value_t = DEFAULT_P_MIN, value_name = "PA")]
    pub p_min: f64,
    /// Highest admissible hydraulic pressure, Pa absolute (as `design`).
    #[arg(long = "p-max", default_value_t = DEFAULT_P_MAX, value_name = "PA")]
    pub p_max: f64,
    /// Sample rate of the planned logs, Hz.
    #[arg(long = "rate-hz", default_value_t = 1000.0, value_name = "HZ")]
    pub rate_hz: f64,
    /// Noise level of a channel, CHANNEL=SIGMA (SI; repeatable), over the median the fit
    /// found on its traces; needed when FIT.json records none.
    #[arg(long, value_name = "CHANNEL=SIGMA")]
    pub noise: Vec<String>,
    /// Candidate evaluations the local refinement may spend per run (0: none).
    #[arg(long = "refine-budget", default_value_t = 24, value_name = "N")]
    pub refine_budget: usize,
    /// Channel map for the --traces, as `fit --map` (CHANNEL=NAME[:UNIT],...;
    /// docs/formats.md).
    #[arg(long, value_name = "MAP")]
    pub map: Option<String>,
    #[command(flatten)]
    /// How the --traces are read (as `fit`).
    pub read: ReadArgs,
    #[command(flatten)]
    /// The --traces' metadata given on the command line (as `fit`).
    pub meta: super::meta_flags::MetaArgs,
    /// Skip the plausibility checks of the --traces (as `fit --no-checks`; docs/formats.md,
    /// "Checks before a fit"): without it a trace moving against its valve, or outside the
    /// stroke, is refused with exit 2 before it is replayed.
    #[arg(long)]
    pub no_checks: bool,
    /// Plan for today's uncertainty, not its estimate: the criterion's mean over the
    /// samples (`expected`, the default when the flag has no value) or its worst case
    /// (`minimax`); the local refinement then follows the same aggregate over 8 of the
    /// samples (docs/plan.md, "Robust planning").
    #[arg(long, value_name = "expected|minimax", num_args = 0..=1,
          default_missing_value = "expected", value_parser = parse_aggregate)]
    pub robust: Option<Aggregate>,
    /// Number of samples of today's uncertainty for --robust (8 to 256).
    #[arg(long, default_value_t = DEFAULT_SAMPLES, value_name = "N")]
    pub samples: usize,
    /// Oil temperature of the planned runs, °C (in [-40, 150]), for a fit whose rig
    /// follows it (a thermal fit: c_eta, and e_oil where fitted, by their law at that
    /// temperature) [default: the mean of the fitted runs' temperatures]. Refused for a
    /// rig that does not follow the temperature (docs/plan.md).
    #[arg(long = "oil-temp", value_name = "CELSIUS")]
    pub oil_temp: Option<f64>,
    /// New runs done since the fit (trace files, or folders of them): refit with the
    /// --traces and these, then plan the next run from the refit (docs/plan.md, "The
    /// loop"). Needs --traces.
    #[arg(long, num_args = 1.., value_name = "NEXT.csv|DIR")]
    pub after: Vec<PathBuf>,
    /// With --after: also write the refit (FIT.json), for the next round's --fit.
    #[arg(long = "fit-out", value_name = "FIT.json")]
    pub fit_out: Option<PathBuf>,
    #[command(flatten)]
    /// Rig file and overrides for what FIT.json does not record.
    pub rig: RigArgs,
}

fn parse_aggregate(s: &str) -> Result<Aggregate, String> {
    Aggregate::from_name(s)
        .ok_or_else(|| format!("'{s}' is not a robust criterion (expected, minimax)"))
}

fn parse_criterion(s: &str) -> Result<Criterion, String> {
    Criterion::from_name(s).ok_or_else(|| format!("'{s}' is not a criterion (a, c, d)"))
}

fn parse_noise(s: &str) -> Result<(Channel, f64), InputError> {
    let (name, v) = s.split_once('=').ok_or_else(|| {
        InputError::new(format!(
            "--noise '{s}': expected CHANNEL=SIGMA (e.g. p_h1=500)"
        ))
    })?;
    let c = Channel::from_name(name.trim())
        .filter(|c| c.is_fitted())
        .ok_or_else(|| {
            InputError::new(format!(
                "--noise '{s}': '{}' is not a fitted channel ({})",
                name.trim(),
                Channel::FITTED.map(Channel::name).join(", ")
            ))
        })?;
    let v: f64 = v
        .trim()
        .parse()
        .map_err(|_| InputError::new(format!("--noise '{s}': '{}' is not a number", v.trim())))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(InputError::new(format!("--noise '{s}': SIGMA must be > 0")));
    }
    Ok((c, v))
}

fn positive(flag: &str, v: f64) -> Result<f64, InputError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(InputError::new(format!("{flag} {v}: must be a number > 0")))
    }
}

/// Runs `pneuhyd plan`; returns the exit status.
pub fn run(a: PlanArgs) -> CmdResult {
    let t0 = Instant::now();
    if a.runs == 0 {
        return Err(InputError::new("--runs 0: plan at least one run").into());
    }
    limits::count("--runs", a.runs, limits::MAX_PLAN_RUNS)?;
    let lim = Limits {
        t_c: positive("--t-c", a.t_c)?,
        p_min: positive("--p-min", a.p_min)?,
        p_max: positive("--p-max", a.p_max)?,
        t_end: positive("--t-end", a.t_end)?,
        rate_hz: positive("--rate-hz", a.rate_hz)?,
    };
    if lim.p_min >= lim.p_max {
        return Err(InputError::new(format!(
            "--p-min {} must be below --p-max {}",
            lim.p_min, lim.p_max
        ))
        .into());
    }
    limits::plan_samples(lim.t_end, lim.rate_hz)?;
    if a.robust.is_some() && !(SAMPLES_RANGE.0..=SAMPLES_RANGE.1).contains(&a.samples) {
        return Err(InputError::new(format!(
            "--samples {}: must lie in {}..={}",
            a.samples, SAMPLES_RANGE.0, SAMPLES_RANGE.1
        ))
        .into());
    }
    if !a.after.is_empty() && a.traces.is_empty() {
        return Err(InputError::new(
            "--after: the refit needs today's traces too: give them with --traces",
        )
        .into());
    }
    if a.fit_out.is_some() && a.after.is_empty() {
        return Err(InputError::new("--fit-out: only with --after (it writes the refit)").into());
    }
    let after = crate::plan::sequential::expand_after(&a.after, "--after")?;
    let paths: Vec<PathBuf> = (0..a.runs)
        .map(|k| report::run_path(&a.out, k, a.runs))
        .collect();
    check_files(&a, &paths, &after)?;
    let noise: Vec<(Channel, f64)> = a
        .noise
        .iter()
        .map(|s| parse_noise(s))
        .collect::<Result<_, _>>()?;
    let base = a.rig.load()?;
    let fit = read_fit_json(&a.fit)?;
    let ctx = plan::context_from_fit(&fit, &base, &noise).map_err(|e| e.in_file(&a.fit))?;
    let mut all_paths = a.traces.clone();
    all_paths.extend(after.iter().cloned());
    let traces = read_traces(&a, &all_paths, &ctx.rig)?;
    let (fit, ctx, refit) = if after.is_empty() {
        (fit, ctx, None)
    } else {
        let t1 = Instant::now();
        let refit = super::on_pool(|| plan::sequential::refit(&fit, &ctx, &traces))?;
        let ctx1 = plan::context_from_fit(&refit, &base, &noise)?;
        let json = crate::fit::to_json_string(&refit)?;
        say!(
            "after: refitted with {} new run(s) ({} traces, {:.1} s): {}",
            after.len(),
            traces.len(),
            t1.elapsed().as_secs_f64(),
            refit_summary(&fit, &refit, &ctx1.free)
        );
        (refit, ctx1, Some(json))
    };
    let ctx = match a.oil_temp {
        Some(t) => ctx.with_oil_temp(t)?,
        None => ctx,
    };
    let n_samples: usize = traces.iter().map(Trace::len).sum();
    limits::fit_size(n_samples, ctx.p())?;
    crate::trace::limits::fit_memory(&traces, ctx.p())?;
    let req = PlanRequest {
        targets: if a.target.is_empty() {
            None
        } else {
            Some(a.target.iter().map(|s| s.trim().to_string()).collect())
        },
        criterion: a.criterion,
        runs: a.runs,
        limits: lim,
        refine_budget: a.refine_budget,
    };
    let plan = super::on_pool(|| match a.robust {
        None => plan::plan(&fit, ctx, &traces, &req),
        Some(aggregate) => plan::plan_robust(
            &fit,
            ctx,
            &traces,
            &req,
            &RobustRequest {
                aggregate,
                samples: a.samples,
            },
        ),
    })?;
    // Render everything, then write.
    let tomls = report::run_tomls(&plan);
    let json = a
        .report
        .as_ref()
        .map(|_| serde_json::to_string_pretty(&report::plan_json(&plan, &paths, &a.fit)))
        .transpose()
        .map_err(|e| Error::Render(format!("--report: {e}")))?;
    for (p, t) in paths.iter().zip(&tomls) {
        crate::trace::write_atomic(p, t.as_bytes())?;
    }
    if let (Some(p), Some(j)) = (&a.report, &json) {
        crate::trace::write_atomic(p, format!("{j}\n").as_bytes())?;
    }
    if let (Some(p), Some(j)) = (&a.fit_out, &refit) {
        crate::trace::write_atomic(p, format!("{j}\n").as_bytes())?;
    }
    let names = &plan.ctx.free;
    say!(
        "plan: {} run(s), criterion {}{} on {} ({} candidates, {} beyond the limits; stage 1 {}); {:.1} s",
        plan.runs.len(),
        plan.criterion.name(),
        plan.robust.as_ref().map_or(String::new(), |r| format!(
            " ({} over {} samples of today's uncertainty)",
            r.request.aggregate.name(),
            r.set.kept.len()
        )),
        plan.targets.iter().map(|&t| names[t].as_str()).collect::<Vec<_>>().join(","),
        plan.library.len() + plan.rejected,
        plan.rejected,
        plan.weights.method,
        t0.elapsed().as_secs_f64()
    );
    for (k, (r, p)) in plan.runs.iter().zip(&paths).enumerate() {
        let c = &r.candidate;
        say!(
            "run {}: {} start, valve {:+}, y0 {:.4} m, shut {:.3} s, open {:.3}, close after {:.4} m, {} s -> {}",
            k + 1,
            c.chambers.name(),
            c.valve,
            c.y0,
            c.t_open,
            c.u_open,
            c.travel,
            r.experiment.run.t_end,
            p.display()
        );
    }
    let last = plan.cov_final();
    for (i, n) in names.iter().enumerate() {
        // A percentage is of today's estimate: where that estimate is itself not
        // determined (relative stderr of 50 % or more) the percentage would promise a
        // precision of an unknown value, so only the absolute figures are printed.
        let now = plan.cov_now[(i, i)].sqrt();
        let (abs_now, abs_after) = (
            plan.natural(i, plan.cov_now[(i, i)]),
            plan.natural(i, last[(i, i)]),
        );
        let range = plan.robust.as_ref().map_or(String::new(), |r| {
            let [lo, hi] = r.ranges_after.last().map_or(r.range_now[i], |v| v[i]);
            format!(" [{lo:.3e}, {hi:.3e} over the samples]")
        });
        if now < crate::plan::report::UNDETERMINED_RELATIVE {
            say!(
                "  {n:<12} stderr now {abs_now:.3e} ({:.3} %), after {abs_after:.3e} ({:.3} %){range}",
                100.0 * now,
                100.0 * last[(i, i)].sqrt()
            );
        } else {
            say!(
                "  {n:<12} stderr now {abs_now:.3e}, after {abs_after:.3e}{range} (today's estimate is undetermined, ±{:.0} %: no percentage of it is promised)",
                100.0 * now
            );
        }
    }
    if let Some(r) = &plan.robust {
        let wide: Vec<&str> = plan
            .targets
            .iter()
            .filter(|&&t| {
                let span = r.span_final(t);
                span.is_nan() || span > PROMISE_FACTOR
            })
            .map(|&t| names[t].as_str())
            .collect();
        if !wide.is_empty() {
            let profiled = r.set.samples.profiled(names);
            let unknown = if profiled.is_empty() {
                wide.join(", ")
            } else {
                profiled.join(", ")
            };
            say!(
                "the stderr after the plan spans more than a factor of {PROMISE_FACTOR} over the samples for {}: the fit does not know {unknown} well enough to promise a number: run 1 first, then plan again",
                wide.join(", ")
            );
        }
    }
    for r in &plan.remarks {
        super::warn(&format!("pneuhyd: warning: {r}"));
    }
    Ok(0)
}

/// The --traces, read as `fit` reads them (reader, dialect, channel map, the metadata
/// flags, the plausibility checks).
fn read_traces(
    a: &PlanArgs,
    paths: &[PathBuf],
    rig: &crate::params::Rig,
) -> Result<Vec<Trace>, InputError> {
    let opts = ReadOptions {
        p_0: rig.p_0,
        map: match &a.map {
            Some(m) => ColumnMap::parse(m).map_err(|e| e.context("--map"))?,
            None => ColumnMap::empty(),
        },
        dialect: a.read.dialect(Default::default())?,
        format: a.read.format(None)?,
    };
    let meta = a.meta.parse(paths)?;
    super::meta_flags::read_traces(paths, &opts, &meta, !a.no_checks, rig.stroke)
}

/// One line on what the refit changed: each free parameter's value and stderr before
/// and after.
fn refit_summary(
    before: &crate::fit::FitOutcome,
    after: &crate::fit::FitOutcome,
    free: &[String],
) -> String {
    free.iter()
        .filter_map(|n| {
            let (b, a) = (before.params.get(n)?, after.params.get(n)?);
            Some(format!(
                "{n} {:.4e} ± {:.2e} -> {:.4e} ± {:.2e}",
                b.value, b.stderr, a.value, a.stderr
            ))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// Refuses, before the work, outputs that would overwrite an input or each other.
fn check_files(a: &PlanArgs, paths: &[PathBuf], after: &[PathBuf]) -> Result<(), InputError> {
    let mut inputs: Vec<&Path> = vec![a.fit.as_path()];
    inputs.extend(a.traces.iter().map(PathBuf::as_path));
    inputs.extend(after.iter().map(PathBuf::as_path));
    inputs.extend(a.rig.rig.as_deref());
    outputs::check_distinct_inputs(
        &a.traces
            .iter()
            .chain(after)
            .map(PathBuf::as_path)
            .collect::<Vec<_>>(),
    )?;
    let mut outs: Vec<Output> = paths
        .iter()
        .map(|p| Output {
            flag: "--out",
            path: p,
        })
        .collect();
    if let Some(r) = &a.report {
        outs.push(Output {
            flag: "--report",
            path: r,
        });
    }
    if let Some(r) = &a.fit_out {
        outs.push(Output {
            flag: "--fit-out",
            path: r,
        });
    }
    outputs::check_files(&inputs, &outs)
}
