//! Robust planning: the criterion over samples of today's uncertainty
//! ([`super::samples`]), its expectation or its worst case.
//!
//! A nominal plan linearises the fit at today's estimate. Where that estimate is itself
//! poorly known, the information a run will bring — and so the standard errors it
//! promises — depends on where the truth lies. A robust plan evaluates the information
//! in hand and that of every candidate of the library at each sample, in each sample's
//! own relative coordinates (`Δvalue / value` at the sample: the criterion a fit would
//! report were the sample the truth), and chooses the runs for the mean of the criterion
//! over the samples ([`Aggregate::Expected`]) or for its largest value
//! ([`Aggregate::Minimax`]). Stage 1 keeps its convex relaxation: one set of weights,
//! shared by every sample ([`super::convex::robust_weights`]).
//!
//! The evaluations of the samples are independent: they run on the rayon pool as one
//! flat list of (sample, candidate) jobs in a fixed order, so the result does not depend
//! on the thread count.

use super::criterion::Criterion;
use super::information::{Context, Precision};
use super::library::{Candidate, Limits};
use super::samples::Samples;
use crate::error::{Error, InputError};
use crate::fit::FitOutcome;
use crate::params::Rig;
use crate::trace::Trace;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// How the criterion is taken over the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Aggregate {
    /// Its mean over the samples.
    Expected,
    /// Its largest value over the samples.
    Minimax,
}

impl Aggregate {
    /// The name on the command line and in PLAN.json.
    pub fn name(self) -> &'static str {
        match self {
            Aggregate::Expected => "expected",
            Aggregate::Minimax => "minimax",
        }
    }

    /// By its name.
    pub fn from_name(s: &str) -> Option<Aggregate> {
        match s {
            "expected" => Some(Aggregate::Expected),
            "minimax" => Some(Aggregate::Minimax),
            _ => None,
        }
    }

    /// The aggregate of per-sample values.
    pub fn of(self, values: impl IntoIterator<Item = f64>) -> f64 {
        let mut n = 0usize;
        let mut acc = match self {
            Aggregate::Expected => 0.0,
            Aggregate::Minimax => f64::NEG_INFINITY,
        };
        for v in values {
            n += 1;
            acc = match self {
                Aggregate::Expected => acc + v,
                Aggregate::Minimax => acc.max(v),
            };
        }
        match self {
            Aggregate::Expected if n > 0 => acc / n as f64,
            _ => acc,
        }
    }
}

/// What a robust plan asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RobustRequest {
    /// Mean or worst case.
    pub aggregate: Aggregate,
    /// Number of samples.
    pub samples: usize,
}

/// The library evaluated at every sample.
#[derive(Debug, Clone)]
pub struct SampleSet {
    /// The samples drawn (before any was left out).
    pub samples: Samples,
    /// Indices into `samples.points` of the samples kept (today's traces replay there).
    pub kept: Vec<usize>,
    /// Each kept sample's context (its values, its own reference scales).
    pub ctxs: Vec<Context>,
    /// The information in hand at each kept sample.
    pub info_now: Vec<DMatrix<f64>>,
    /// `infos[s][i]`: candidate `i`'s information at kept sample `s` (zero where the run
    /// fails to simulate at that sample).
    pub infos: Vec<Vec<DMatrix<f64>>>,
    /// (sample, candidate) pairs where the run fails to simulate.
    pub infeasible: usize,
}

impl SampleSet {
    /// The criterion at every kept sample of today's information plus the candidates
    /// `chosen` (repeats allowed).
    pub fn values(&self, criterion: Criterion, chosen: &[usize], targets: &[usize]) -> Vec<f64> {
        (0..self.ctxs.len())
            .map(|s| {
                let mut m = self.info_now[s].clone();
                for &i in chosen {
                    m += &self.infos[s][i];
                }
                criterion.value(&m, targets)
            })
            .collect()
    }

    /// `[lo, hi]` over the kept samples of parameter `i`'s standard error (natural units)
    /// from the relative covariances `covs` (one per kept sample). Samples where it is
    /// not finite make `hi` infinite.
    pub fn stderr_range(&self, covs: &[DMatrix<f64>], i: usize) -> [f64; 2] {
        let mut lo = f64::INFINITY;
        let mut hi: f64 = 0.0;
        for (c, ctx) in covs.iter().zip(&self.ctxs) {
            let v = c[(i, i)];
            let se = if v.is_finite() && v >= 0.0 {
                v.sqrt() * ctx.refs[i]
            } else {
                f64::INFINITY
            };
            lo = lo.min(se);
            hi = hi.max(se);
        }
        [lo, hi]
    }
}

/// The context of a sample: `ctx` with the free parameters at `point` (natural units) and
/// the reference scales of the sample's own values.
pub fn sample_context(ctx: &Context, point: &[f64]) -> Result<Context, InputError> {
    let mut out = ctx.clone();
    for (i, name) in ctx.free.iter().enumerate() {
        let info = Rig::info(name)?;
        out.rig.set(name, point[i])?;
        out.values[i] = point[i];
        out.refs[i] = Context::reference(info, point[i]);
    }
    out.rig.validate()?;
    Ok(out)
}

/// One job of the flat evaluation list: a sample's information in hand, or one
/// candidate's information there.
enum Job {
    Now(usize),
    Candidate(usize, usize),
}

/// A candidate's information at a sample ([`Precision::Sample`]), or `None` when the run
/// fails to simulate there. The limits are checked once, at the estimate, when the
/// library is built (a check per sample would cost a third more).
pub fn sample_information(
    ctx: &Context,
    c: &Candidate,
    lim: &Limits,
    scale: f64,
) -> Result<Option<DMatrix<f64>>, Error> {
    match super::information::experiment_information(ctx, &c.experiment(lim), Precision::Sample) {
        Ok(m) => Ok(Some(m / scale)),
        Err(Error::Sim(_)) => Ok(None),
        Err(e) => Err(e),
    }
}

/// Evaluates today's information and every candidate of `library` at every sample
/// ([`Precision::Sample`]), on the rayon pool. A sample at which the rig is not valid or
/// today's traces cannot be replayed is left out (counted by the caller from `kept`);
/// none left is an error.
pub fn evaluate(
    fit: &FitOutcome,
    ctx: &Context,
    traces: &[Trace],
    samples: Samples,
    library: &[Candidate],
    lim: &Limits,
    scale: f64,
) -> Result<SampleSet, Error> {
    let ctxs: Vec<Option<Context>> = samples
        .points
        .iter()
        .map(|pt| sample_context(ctx, pt).ok())
        .collect();
    let n = library.len();
    let jobs: Vec<Job> = (0..ctxs.len())
        .filter(|&s| ctxs[s].is_some())
        .flat_map(|s| std::iter::once(Job::Now(s)).chain((0..n).map(move |i| Job::Candidate(s, i))))
        .collect();
    let results: Vec<Result<Option<DMatrix<f64>>, Error>> = jobs
        .par_iter()
        .map(|job| match *job {
            Job::Now(s) => {
                let c = ctxs[s].as_ref().expect("filtered");
                match super::information_now_at(fit, c, traces, Precision::Sample) {
                    Ok((m, _)) => Ok(Some(m)),
                    Err(Error::Input(_) | Error::Sim(_)) => Ok(None),
                    Err(e) => Err(e),
                }
            }
            Job::Candidate(s, i) => {
                let c = ctxs[s].as_ref().expect("filtered");
                sample_information(c, &library[i], lim, scale)
            }
        })
        .collect();
    let p = ctx.p();
    let mut kept = vec![];
    let mut out_ctxs = vec![];
    let mut info_now = vec![];
    let mut infos = vec![];
    let mut infeasible = 0;
    let mut it = jobs.iter().zip(results);
    while let Some((Job::Now(s), now)) = it.next() {
        let now = now?;
        let mut row = Vec::with_capacity(n);
        let mut bad = 0;
        for _ in 0..n {
            let (_, r) = it.next().expect("n candidate jobs follow each sample");
            match r? {
                Some(m) => row.push(m),
                None => {
                    bad += 1;
                    row.push(DMatrix::zeros(p, p));
                }
            }
        }
        if let Some(m) = now {
            kept.push(*s);
            out_ctxs.push(ctxs[*s].clone().expect("filtered"));
            info_now.push(m);
            infos.push(row);
            infeasible += bad;
        }
    }
    if kept.is_empty() {
        return Err(InputError::new(
            "--robust: at none of the samples of today's uncertainty can the traces be \
             replayed (the fit's intervals reach rigs that do not run): plan without \
             --robust",
        )
        .into());
    }
    Ok(SampleSet {
        samples,
        kept,
        ctxs: out_ctxs,
        info_now,
        infos,
        infeasible,
    })
}

/// Factor between the ends of a predicted standard error's range over the samples above
/// which `plan` says it cannot promise a number.
pub const PROMISE_FACTOR: f64 = 3.0;

/// Widest span of a target's standard error over the refinement's samples that the
/// robust refinement may move to (unless its start already spans more): a little wider
/// than [`PROMISE_FACTOR`], so that the refinement may trade some of the promise's
/// sharpness for information, never its order of magnitude.
pub const REFINE_SPAN: f64 = 4.0;

/// Samples the robust local refinement evaluates each polled run at (evenly spread over
/// the kept samples): a library's worth of evaluations per sample would cost the
/// refinement 64 times the nominal one.
pub const REFINE_SAMPLES: usize = 8;

impl SampleSet {
    /// The kept samples the robust refinement uses: [`REFINE_SAMPLES`] of them (all when
    /// there are fewer), evenly spread in the rank of `key` (one value per kept sample)
    /// with both ends in, so that the subset spans what the full set spans.
    pub fn refine_subset(&self, key: &[f64]) -> Vec<usize> {
        let n = self.ctxs.len();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| key[a].total_cmp(&key[b]).then(a.cmp(&b)));
        let k = REFINE_SAMPLES.min(n);
        if k <= 1 {
            return order[..k].to_vec();
        }
        let mut out: Vec<usize> = (0..k).map(|j| order[j * (n - 1) / (k - 1)]).collect();
        out.dedup();
        out
    }

    /// The largest span `hi / lo` over the kept samples `which` of a target's standard
    /// error (natural units), for the informations `m[j]` at `which[j]`.
    pub fn target_span(&self, m: &[DMatrix<f64>], which: &[usize], targets: &[usize]) -> f64 {
        let covs: Vec<DMatrix<f64>> = m.iter().map(super::criterion::covariance).collect();
        targets
            .iter()
            .map(|&t| {
                let se = which
                    .iter()
                    .zip(&covs)
                    .map(|(&s, c)| c[(t, t)].sqrt() * self.ctxs[s].refs[t]);
                let (lo, hi) = se.fold((f64::INFINITY, 0.0_f64), |(l, h), v| {
                    if v.is_finite() {
                        (l.min(v), h.max(v))
                    } else {
                        (l, f64::INFINITY)
                    }
                });
                hi / lo
            })
            .fold(1.0, f64::max)
    }

    /// A run's information at the kept samples `which` (zero where it fails there).
    pub fn run_information(
        &self,
        c: &Candidate,
        which: &[usize],
        lim: &Limits,
        scale: f64,
    ) -> Result<Vec<DMatrix<f64>>, Error> {
        let p = self.info_now[0].nrows();
        which
            .par_iter()
            .map(|&s| {
                Ok(sample_information(&self.ctxs[s], c, lim, scale)?
                    .unwrap_or_else(|| DMatrix::zeros(p, p)))
            })
            .collect()
    }

    /// Today's information plus the runs' at each kept sample: `runs[j][s]` is run `j`'s
    /// information at kept sample `s`.
    pub fn information_with(&self, runs: &[&[DMatrix<f64>]]) -> Vec<DMatrix<f64>> {
        (0..self.ctxs.len())
            .map(|s| {
                let mut m = self.info_now[s].clone();
                for r in runs {
                    m += &r[s];
                }
                m
            })
            .collect()
    }
}
