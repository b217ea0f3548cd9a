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
//! shared by every sample ([`super::convex::Stage1::weights`]).
//!
//! **Each sample against its own yardstick.** A sample's criterion is divided by (for D,
//! less) the criterion there of the library's best plan at that sample
//! ([`SampleSet::against_best`]): for A and c the inverse of the plan's efficiency at
//! the sample. Without it the samples do not count alike: a parameter drawn over four
//! decades has relative variances eight decades apart, and the mean is the criterion of
//! its few smallest values. With it the plan is good wherever the truth may lie. Scaling
//! a sample's information by a constant scales (for D, shifts) its criterion, so stage 1
//! is the same convex program on scaled matrices ([`SampleSet::weights`]).
//!
//! The evaluations of the samples are independent: they run on the rayon pool as one
//! flat list of (sample, candidate) jobs in a fixed order, so the result does not depend
//! on the thread count.

pub use super::criterion::Aggregate;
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
    /// `infos[s][j]`: the information of candidate `candidates[j]` at kept sample `s`
    /// (zero where the run fails to simulate at that sample).
    pub infos: Vec<Vec<DMatrix<f64>>>,
    /// The candidates evaluated at every kept sample (indices into the library): the
    /// shortlist of [`evaluate`]'s screening.
    pub candidates: Vec<usize>,
    /// (sample, candidate) pairs evaluated where the run fails to simulate.
    pub infeasible: usize,
    /// Indices into the kept samples of those the whole library was evaluated at.
    pub screened: Vec<usize>,
    /// Each kept sample's yardstick ([`SampleSet::normalise`]): the criterion there of the
    /// best plan of the library's own (its best candidate, repeated for every run).
    pub best: Vec<f64>,
}

impl SampleSet {
    /// Sets each kept sample's yardstick [`SampleSet::best`]: the criterion of today's
    /// information plus `runs` repeats of the library's best candidate at that sample.
    pub fn normalise(&mut self, criterion: Criterion, targets: &[usize], runs: usize) {
        self.best = (0..self.ctxs.len())
            .map(|s| {
                self.infos[s]
                    .iter()
                    .map(|f| criterion.value(&(&self.info_now[s] + f * runs as f64), targets))
                    .filter(|v| v.is_finite())
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
    }

    /// Criterion value `v` at kept sample `s` against the sample's yardstick: for A and c
    /// the ratio `v / best` (the inverse of the plan's efficiency there against the
    /// library's best), for D (a log-determinant) the difference `v − best` (the log of
    /// the inverse D-efficiency, times the number of targets). So every sample counts
    /// alike in the mean, whatever the scale of its own criterion (module docs).
    pub fn against_best(&self, criterion: Criterion, s: usize, v: f64) -> f64 {
        let b = self.best.get(s).copied().unwrap_or(f64::NAN);
        if !b.is_finite() {
            return v;
        }
        match criterion {
            Criterion::A | Criterion::C => v / b,
            Criterion::D => v - b,
        }
    }

    /// The factor that scales kept sample `s`'s information so that the criterion of the
    /// scaled matrix is [`SampleSet::against_best`] of the unscaled one (what stage 1's
    /// program is given): `best` for A and c, `exp(best / |T|)` for D.
    pub fn yardstick_scale(&self, criterion: Criterion, s: usize, n_targets: usize) -> f64 {
        let b = self.best.get(s).copied().unwrap_or(f64::NAN);
        if !b.is_finite() {
            return 1.0;
        }
        match criterion {
            Criterion::A | Criterion::C => b,
            Criterion::D => (b / n_targets.max(1) as f64).exp(),
        }
    }

    /// The criterion, against each sample's yardstick ([`SampleSet::against_best`]), at
    /// every kept sample of today's information plus the candidates `chosen` (repeats
    /// allowed).
    pub fn values(&self, criterion: Criterion, chosen: &[usize], targets: &[usize]) -> Vec<f64> {
        (0..self.ctxs.len())
            .map(|s| {
                let mut m = self.info_now[s].clone();
                for &i in chosen {
                    m += &self.infos[s][i];
                }
                self.against_best(criterion, s, criterion.value(&m, targets))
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

/// Kept samples the whole library is evaluated at before the rest see only a shortlist
/// of it ([`evaluate`]).
pub const SCREEN_SAMPLES: usize = 16;

/// Candidates the shortlist holds (the screening samples' own best among them).
pub const SHORTLIST: usize = 24;

/// What the robust plan optimises: what [`evaluate`]'s screening needs to shortlist.
#[derive(Debug, Clone, Copy)]
pub struct Goal<'a> {
    /// The criterion.
    pub criterion: Criterion,
    /// Mean or worst case.
    pub aggregate: Aggregate,
    /// Target indices into the free parameters.
    pub targets: &'a [usize],
    /// Runs to plan.
    pub runs: usize,
}

/// The information of the candidates `cands` (indices into `library`) at each of the
/// samples `which` (contexts `ctxs`), on the rayon pool as one flat list of jobs in a
/// fixed order: `out[j][k]` for sample `which[j]` and candidate `cands[k]`, `None` where
/// the run fails there.
fn library_at(
    ctxs: &[Context],
    which: &[usize],
    library: &[Candidate],
    cands: &[usize],
    lim: &Limits,
    scale: f64,
) -> Result<Vec<Vec<Option<DMatrix<f64>>>>, Error> {
    let jobs: Vec<(usize, usize)> = which
        .iter()
        .flat_map(|&s| cands.iter().map(move |&i| (s, i)))
        .collect();
    let results: Vec<Result<Option<DMatrix<f64>>, Error>> = jobs
        .par_iter()
        .map(|&(s, i)| sample_information(&ctxs[s], &library[i], lim, scale))
        .collect();
    let mut out = vec![];
    let mut it = results.into_iter();
    for _ in which {
        out.push(
            it.by_ref()
                .take(cands.len())
                .collect::<Result<Vec<_>, _>>()?,
        );
    }
    Ok(out)
}

/// Evaluates today's information at every sample and the library there
/// ([`Precision::Sample`]), on the rayon pool. A sample at which the rig is not valid or
/// today's traces cannot be replayed is left out (counted by the caller from `kept`);
/// none left is an error.
///
/// **Screening.** With more than [`SCREEN_SAMPLES`] kept samples, the whole library is
/// evaluated at [`SCREEN_SAMPLES`] of them (spread evenly over the rank of today's
/// criterion there, both ends in), and only a shortlist of [`SHORTLIST`] candidates at
/// the others: each screening sample's own best candidate, then the heaviest of stage
/// 1's weights over the screening samples, then the best by the aggregate of one
/// candidate alone. A candidate that no screening sample favours, that the relaxed
/// program over them leaves out and that does badly alone is not what the plan will
/// choose; the 64 × 144 evaluations of the whole library would cost 2.6 times as much.
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    fit: &FitOutcome,
    ctx: &Context,
    traces: &[Trace],
    samples: Samples,
    library: &[Candidate],
    lim: &Limits,
    scale: f64,
    goal: Goal,
) -> Result<SampleSet, Error> {
    let ctxs: Vec<Option<Context>> = samples
        .points
        .iter()
        .map(|pt| sample_context(ctx, pt).ok())
        .collect();
    let nows: Vec<Result<Option<DMatrix<f64>>, Error>> = ctxs
        .par_iter()
        .map(|c| match c {
            None => Ok(None),
            Some(c) => match super::information_now_at(fit, c, traces, Precision::Sample) {
                Ok((m, _)) => Ok(Some(m)),
                Err(Error::Input(_) | Error::Sim(_)) => Ok(None),
                Err(e) => Err(e),
            },
        })
        .collect();
    let mut kept = vec![];
    let mut out_ctxs = vec![];
    let mut info_now = vec![];
    for (s, (c, now)) in ctxs.into_iter().zip(nows).enumerate() {
        if let (Some(c), Some(m)) = (c, now?) {
            kept.push(s);
            out_ctxs.push(c);
            info_now.push(m);
        }
    }
    if kept.is_empty() {
        return Err(InputError::new(
            "`robust`: at none of the samples of today's uncertainty can the traces be \
             replayed (the fit's intervals reach rigs that do not run): plan without \
             `robust`",
        )
        .into());
    }
    let n = kept.len();
    let p = ctx.p();
    let zero = || DMatrix::zeros(p, p);
    let key: Vec<f64> = info_now
        .iter()
        .map(|m| goal.criterion.value(m, goal.targets))
        .collect();
    let screen = spread_subset(&key, SCREEN_SAMPLES);
    let all: Vec<usize> = (0..library.len()).collect();
    let screened = library_at(&out_ctxs, &screen, library, &all, lim, scale)?;
    let mut infeasible = 0;
    let mut rows: Vec<Option<Vec<DMatrix<f64>>>> = vec![None; n];
    let mut unwrap_row = |row: Vec<Option<DMatrix<f64>>>| -> Vec<DMatrix<f64>> {
        row.into_iter()
            .map(|m| {
                m.unwrap_or_else(|| {
                    infeasible += 1;
                    zero()
                })
            })
            .collect()
    };
    let screened: Vec<Vec<DMatrix<f64>>> = screened.into_iter().map(&mut unwrap_row).collect();
    let shortlist = if screen.len() == n {
        all
    } else {
        let mut sub = SampleSet {
            samples: samples.clone(),
            kept: screen.iter().map(|&s| kept[s]).collect(),
            ctxs: screen.iter().map(|&s| out_ctxs[s].clone()).collect(),
            info_now: screen.iter().map(|&s| info_now[s].clone()).collect(),
            infos: screened.clone(),
            candidates: all,
            infeasible: 0,
            best: vec![],
            screened: vec![],
        };
        sub.normalise(goal.criterion, goal.targets, goal.runs);
        sub.shortlist(goal)?
    };
    for (j, &s) in screen.iter().enumerate() {
        rows[s] = Some(shortlist.iter().map(|&i| screened[j][i].clone()).collect());
    }
    let rest: Vec<usize> = (0..n).filter(|s| rows[*s].is_none()).collect();
    let others = library_at(&out_ctxs, &rest, library, &shortlist, lim, scale)?;
    for (&s, row) in rest.iter().zip(others) {
        rows[s] = Some(unwrap_row(row));
    }
    let mut set = SampleSet {
        samples,
        kept,
        ctxs: out_ctxs,
        info_now,
        infos: rows
            .into_iter()
            .map(|r| r.expect("every kept sample evaluated"))
            .collect(),
        candidates: shortlist,
        infeasible,
        best: vec![],
        screened: screen,
    };
    set.normalise(goal.criterion, goal.targets, goal.runs);
    Ok(set)
}

/// `k` of the indices `0..key.len()` (all when there are no more), evenly spread in the
/// rank of `key` with both ends in, so that the subset spans what the full set spans.
pub fn spread_subset(key: &[f64], k: usize) -> Vec<usize> {
    let n = key.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| key[a].total_cmp(&key[b]).then(a.cmp(&b)));
    let k = k.min(n);
    if k <= 1 {
        return order[..k].to_vec();
    }
    let mut out: Vec<usize> = (0..k).map(|j| order[j * (n - 1) / (k - 1)]).collect();
    out.dedup();
    out.sort_unstable();
    out
}

impl SampleSet {
    /// Stage 1 over the samples and the evaluated candidates: the shared weights of
    /// [`super::convex::Stage1::weights`] for the criterion against each sample's
    /// yardstick (the sample's information scaled by [`SampleSet::yardstick_scale`]);
    /// one weight per entry of [`SampleSet::candidates`].
    pub fn weights(&self, goal: Goal) -> Result<super::convex::Weights, Error> {
        let k: Vec<f64> = (0..self.ctxs.len())
            .map(|s| self.yardstick_scale(goal.criterion, s, goal.targets.len()))
            .collect();
        let now: Vec<DMatrix<f64>> = self.info_now.iter().zip(&k).map(|(m, k)| m * *k).collect();
        let fs: Vec<Vec<DMatrix<f64>>> = self
            .infos
            .iter()
            .zip(&k)
            .map(|(row, k)| row.iter().map(|f| f * *k).collect())
            .collect();
        super::convex::Stage1 {
            criterion: goal.criterion,
            aggregate: goal.aggregate,
            m0: &now,
            f: &fs,
            targets: goal.targets,
        }
        .weights(goal.runs as f64)
        .map_err(|e| Error::Numerical(format!("plan: stage 1 failed: {e}")))
    }

    /// The shortlist of [`evaluate`]'s screening, from a set holding the whole library at
    /// the screening samples: indices into [`SampleSet::candidates`], in ascending order.
    fn shortlist(&self, goal: Goal) -> Result<Vec<usize>, Error> {
        let nc = self.candidates.len();
        let rep = |i: usize| vec![i; goal.runs];
        let mut list: Vec<usize> = vec![];
        let add = |i: usize, list: &mut Vec<usize>| {
            if list.len() < SHORTLIST && !list.contains(&i) {
                list.push(i);
            }
        };
        // Each screening sample's own best.
        for s in 0..self.ctxs.len() {
            let best = (0..nc)
                .map(|i| {
                    let m = &self.info_now[s] + &self.infos[s][i] * goal.runs as f64;
                    (i, goal.criterion.value(&m, goal.targets))
                })
                .filter(|(_, v)| v.is_finite())
                .fold(None, |acc: Option<(usize, f64)>, (i, v)| match acc {
                    Some((_, b)) if b <= v => acc,
                    _ => Some((i, v)),
                });
            if let Some((i, _)) = best {
                add(i, &mut list);
            }
        }
        // The heaviest weights of the relaxed program over the screening samples.
        let w = self.weights(goal)?.w;
        let mut by_weight: Vec<usize> = (0..nc).filter(|&i| w[i] > 1e-6).collect();
        by_weight.sort_by(|&a, &b| w[b].total_cmp(&w[a]).then(a.cmp(&b)));
        for &i in by_weight.iter().take(super::SUPPORT_MAX) {
            add(i, &mut list);
        }
        // The best alone.
        let alone: Vec<f64> = (0..nc)
            .map(|i| {
                goal.aggregate
                    .of(self.values(goal.criterion, &rep(i), goal.targets))
            })
            .collect();
        let mut by_alone: Vec<usize> = (0..nc).collect();
        by_alone.sort_by(|&a, &b| alone[a].total_cmp(&alone[b]).then(a.cmp(&b)));
        for i in by_alone {
            add(i, &mut list);
        }
        list.sort_unstable();
        Ok(list)
    }
}

/// Factor between the ends of a predicted standard error's range over the samples above
/// which `plan` says it cannot promise a number.
pub const PROMISE_FACTOR: f64 = 3.0;

/// Samples the robust local refinement evaluates each polled run at (evenly spread over
/// the kept samples): a library's worth of evaluations per sample would cost the
/// refinement 64 times the nominal one.
pub const REFINE_SAMPLES: usize = 8;

impl SampleSet {
    /// The kept samples the robust refinement uses: [`REFINE_SAMPLES`] of them (all when
    /// there are fewer), evenly spread in the rank of `key` (one value per kept sample)
    /// with both ends in ([`spread_subset`]).
    pub fn refine_subset(&self, key: &[f64]) -> Vec<usize> {
        spread_subset(key, REFINE_SAMPLES)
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
