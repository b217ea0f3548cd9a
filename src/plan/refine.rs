//! From stage 1's weights to runs, and stage 2: the local refinement of each run.
//!
//! **Rounding.** The weights say which candidates an optimal mixture uses; a rig runs
//! whole experiments. [`round`] picks the runs one at a time, each the candidate among
//! the [`super::SUPPORT_MAX`] heaviest that most improves the criterion given the runs
//! already picked (a candidate may be picked twice).
//!
//! **Refinement.** [`refine`] moves a picked run's continuous parameters (`y0`, the
//! waiting time, the opening, the travel; the start of the chambers and the valve stay) by
//! a compass search: poll ± a step along each parameter (scaled to its box), move to the
//! best improving poll point, halve the steps when none improves, stop at
//! [`MIN_STEP`] or the evaluation budget. Derivative-free on purpose: a position trigger
//! that fires a sample earlier or an event structure that changes makes the criterion a
//! piecewise-smooth function of the sequence parameters, whose finite-difference
//! gradient (what an SQP would need) would be dominated by those kinks. Each poll round's
//! evaluations run in parallel and are compared in a fixed order.

use super::criterion::Criterion;
use super::information::{Context, Precision};
use super::library::{Candidate, Limits, CONTINUOUS};
use crate::error::Error;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// Smallest compass step, as a share of each parameter's box.
pub const MIN_STEP: f64 = 1.0 / 32.0;

/// First compass step, as a share of each parameter's box.
pub const FIRST_STEP: f64 = 0.25;

/// Picks `runs` candidates from the weights (module docs); indices into the library.
pub fn round(
    criterion: Criterion,
    m0: &DMatrix<f64>,
    f: &[DMatrix<f64>],
    w: &[f64],
    targets: &[usize],
    runs: usize,
) -> Vec<usize> {
    round_by(w, runs, |chosen| {
        let mut m = m0.clone();
        for &i in chosen {
            m += &f[i];
        }
        criterion.value(&m, targets)
    })
}

/// [`round`] for any criterion of a list of chosen candidates (repeats allowed): the
/// robust plan rounds on the aggregate over its samples.
pub fn round_by(w: &[f64], runs: usize, value: impl Fn(&[usize]) -> f64) -> Vec<usize> {
    let mut order: Vec<usize> = (0..w.len()).collect();
    order.sort_by(|&a, &b| w[b].total_cmp(&w[a]).then(a.cmp(&b)));
    order.truncate(super::SUPPORT_MAX.max(1));
    let mut picked: Vec<usize> = vec![];
    for _ in 0..runs {
        let best = order
            .iter()
            .map(|&i| {
                picked.push(i);
                let v = value(&picked);
                picked.pop();
                (i, v)
            })
            .fold((order[0], f64::INFINITY), |acc, (i, v)| {
                if v < acc.1 {
                    (i, v)
                } else {
                    acc
                }
            });
        picked.push(best.0);
    }
    picked
}

/// The outcome of refining one run.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The refined run.
    pub candidate: Candidate,
    /// Its information (screening precision).
    pub info: DMatrix<f64>,
    /// Criterion of the plan with the run as picked.
    pub before: f64,
    /// Criterion of the plan with the refined run.
    pub after: f64,
    /// Candidates evaluated.
    pub evaluations: usize,
}

/// Compass search on `start`'s continuous parameters (module docs), the information of
/// the rest of the plan `others` held.
#[allow(clippy::too_many_arguments)]
pub fn refine(
    ctx: &Context,
    start: &Candidate,
    start_info: &DMatrix<f64>,
    others: &DMatrix<f64>,
    targets: &[usize],
    criterion: Criterion,
    lim: &Limits,
    scale: f64,
    budget: usize,
) -> Result<Refined, Error> {
    let value = |f: &DMatrix<f64>| criterion.value(&(others + f), targets);
    let before = value(start_info);
    let (candidate, info, after, evaluations) = compass(
        ctx,
        lim,
        (*start, start_info.clone(), before),
        budget,
        |c| {
            Ok(
                super::candidate_information(ctx, c, lim, Precision::Screening, scale)?.map(|f| {
                    let v = value(&f);
                    (f, v)
                }),
            )
        },
    )?;
    Ok(Refined {
        candidate,
        info,
        before,
        after,
        evaluations,
    })
}

/// The compass search of the module docs from `start` (the candidate, what `eval` knows
/// of it, its criterion), within `budget` evaluations: `eval` gives a polled
/// candidate's state and criterion, `None` when it breaks a limit. Returns the best
/// candidate, its state, its criterion and the evaluations spent.
pub fn compass<T: Send>(
    ctx: &Context,
    lim: &Limits,
    start: (Candidate, T, f64),
    budget: usize,
    eval: impl Fn(&Candidate) -> Result<Option<(T, f64)>, Error> + Sync,
) -> Result<(Candidate, T, f64, usize), Error> {
    let mut best = start;
    let mut step = FIRST_STEP;
    let mut evaluations = 0;
    while step >= MIN_STEP && evaluations < budget {
        let (lo, hi) = best.0.bounds(&ctx.rig, lim);
        let x = best.0.vector();
        let mut polls = vec![];
        for k in 0..CONTINUOUS.len() {
            for sign in [1.0, -1.0] {
                let mut v = x;
                v[k] += sign * step * (hi[k] - lo[k]);
                let c = best.0.with_vector(v, &ctx.rig, lim);
                if c != best.0 && !polls.contains(&c) {
                    polls.push(c);
                }
            }
        }
        polls.truncate(budget - evaluations);
        evaluations += polls.len();
        let results: Vec<Result<Option<(T, f64)>, Error>> = polls.par_iter().map(&eval).collect();
        let mut improved = false;
        for (c, r) in polls.iter().zip(results) {
            if let Some((f, v)) = r? {
                if v < best.2 * (1.0 - 1e-9) {
                    best = (*c, f, v);
                    improved = true;
                }
            }
        }
        if !improved {
            step *= 0.5;
        }
    }
    Ok((best.0, best.1, best.2, evaluations))
}
