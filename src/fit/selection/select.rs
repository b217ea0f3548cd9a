//! Structure selection (`fit --select EFFECT,...`): which effects of a physical rig
//! (docs/effects.md) the data ask for.
//!
//! **Search.** Forward selection from the `--free` base: each round considers every
//! structure that adds one not yet chosen effect (`spool` and `spool2` exclude each other), in
//! parallel with rayon, each started from the current best fit's values with the new
//! effect's parameters at a small "on" value ([`Effect::start`]); `--select-mode full`
//! fits them all, the default screens them first (below); the best candidate is
//! kept if the criteria below accept it, and the next round starts from it. With `E`
//! effects that is at most `E + (E-1) + ...` fits, against `2^E` for all subsets.
//!
//! **Pairs.** A forward path of single effects misses two effects that only help
//! together (signatures that cancel: a slight spool overlap narrows the port, a slight
//! leak bypasses it; `tests/select.rs`). So a round that accepts no single effect takes
//! a pair step: every pair of its candidates (`spool` and `spool2` excluded) is a
//! candidate adding both, fitted (`full`) or screened and fitted (`screen`) like single
//! candidates and accepted by the same criteria, with the pair's degrees of freedom; the
//! rows are marked `pair`. The screen scores a pair by its joint score
//! (`score::block_score`) with its one-parameter effects nearly off
//! ([`Effect::start_nearly_off`]; a two-parameter effect at its start): the pair's
//! signature is the small difference of two larger ones, linear only near "off", and
//! from two "on" starts the step overshoots (the test pair scores 0 there, 51.7 nearly
//! off against a fitted likelihood ratio of 51.7). Its critical value is χ² with the
//! pair's parameters, conservative for one-sided ones (`pair_crit`). Three effects
//! that only help all together are still missed.
//!
//! **Ties.** Two candidates of one round whose BICs differ by less than 2 are not told
//! apart by the data (Kass & Raftery's "not worth more than a bare mention"); the one with
//! fewer parameters is kept (`simplest_within_tie`).
//!
//! **Screening** (`--select-mode screen`, the default). Fitting every candidate of a
//! round is most of a selection's time, and a round keeps at most one. So each candidate
//! is first scored at the current optimum, at the cost of one nominal run and one
//! sensitivity Jacobian: the structure `best + e` is linearised at `best`'s optimum (its
//! rig parameters, initial positions and command phases) with `e` at its small "on"
//! start ([`Effect::start`]), and the Gauss–Newton step of `min ‖r + J δ‖` over every
//! coordinate predicts the candidate's cost; the score statistic is the likelihood ratio
//! it predicts, `‖r_best‖² − ‖r_predicted‖²` (residuals in units of the noise, so this is
//! the Lagrange-multiplier statistic `(j̃ᵀr)²/j̃ᵀj̃` of [`crate::fit::intervals::score`], taken from the
//! "on" side). Why there and not at "off": an effect switched off sits at a boundary
//! where the plain score is uninformative or undefined (`spool_tau = 0` removes the spool
//! state, so there is no derivative to take; `spool_wn = 0` is no spool at all; `g_leak`
//! and `air_fraction` at 0 are on their bounds), while a small "on" value is where the
//! candidate's own search starts, so the prediction is the first step that search would
//! take. The test is **one-sided** for the one-parameter effects off at 0 (air, spool,
//! delay, leak): a step that takes the parameter below 0 points to the parent, the
//! statistic is 0, and under "effect absent" it is distributed as the mixture
//! `½χ²₀ + ½χ²₁`, 1 % critical value 5.41 ([`crate::fit::intervals::score::ONE_SIDED_CRIT_1PCT`]);
//! spool2 and stribeck (two parameters, interior at their start) use χ²₂, 9.21.
//! Candidates whose score passes are fitted in order of score, the best one, and the
//! second beside it when its score is within [`SECOND_FIT_SHARE`] of the first's (a close
//! race a linear prediction may rank wrongly; two fits run side by side on two cores);
//! the best fitted by BIC is accepted by exactly the criteria below, else the next passing
//! ones are fitted; the selection stops when no candidate passes its screen or none that
//! passes is accepted. Every candidate keeps its score in the table; those not fitted are
//! marked so. A fitted candidate is searched as in the full mode, so a structure both
//! modes choose has the same fit, to the bit. Where the two can disagree: the screen
//! ranks by a linear prediction, so when two candidates would both be accepted, the
//! screen takes the better fitted of the one or two it ranks first, the full mode the
//! lowest BIC of all (docs/effects.md, "Structure selection").
//!
//! **What candidates skip.** Candidates are searched only (no covariance, no
//! between-trace intervals, no profiles, no score tests of fixed parameters): the
//! chosen structure alone gets the full fit.
//!
//! **A candidate above its base.** A structure that adds an effect contains the one it
//! extends (the effect switched off), so at its optimum its cost is never higher. A
//! search that ends higher (rig A's `base+spool2` at 50543 against 36024, from a start
//! with the spool on at 4 ms) is stuck, not a result: it is searched again from the
//! parent's optimum with the effect nearly off ([`Effect::start_nearly_off`]), where it
//! starts at the parent's cost and can only go down. If it still ends higher it is marked
//! as not at its optimum and never chosen: either the search is stuck, or the effect's
//! bounds keep it from switching off (`spool_wn` at most 1e4 rad/s leaves a lag and a
//! resonance the base does not have; rig A's `base+spool2` ends at its bounds, 36129
//! against 36025). Either way it is no better structure, and the table says so.
//!
//! **Criteria.** The residuals are weighted by the channels' noise levels, estimated
//! from the data independently of the model, so `-2 ln L = ‖r‖² + const` with `k` the
//! number of fitted coordinates (rig parameters, initial positions and eliminated
//! offsets, `k = n - dof`). Reported for every structure: AICc
//! `= ‖r‖² + 2k + 2k(k+1)/(n-k-1)`, BIC `= ‖r‖² + k ln n`, and for each accepted step the
//! likelihood-ratio statistic `‖r_parent‖² - ‖r‖²` (χ² with `Δk` degrees of freedom when
//! the effect is absent). A candidate is **accepted when it lowers the BIC and the
//! likelihood ratio exceeds the 1 % critical value**. Why BIC rather than AICc decides:
//! with 10⁴–10⁵ residuals AICc's penalty of 2 per parameter admits an absent effect with
//! probability P(χ²₁ > 2) ≈ 16 % per candidate (AIC is efficient for prediction, not
//! consistent for structure), BIC's `ln n` ≈ 11 keeps that below 0.1 %; a real effect
//! lowers `‖r‖²` by thousands. AICc is in the table for comparison.

use crate::error::{Error, InputError, InputErrorKind};
use crate::fit::intervals::score::EffectScore;
use crate::fit::intervals::whiteness::chi2_crit_1pct;
use crate::fit::output::outcome::{FitOutcome, SelectionRow};
pub use crate::fit::vocabulary::effects::{parse_effects, Effect};
use crate::fit::vocabulary::settings::{FitSettings, SelectMode};
use crate::params::Rig;
use crate::trace::Trace;
use rayon::prelude::*;
use std::sync::atomic::AtomicU64;

/// One fitted structure: the optimum of its search (no covariance: only the chosen
/// structure gets the full fit with its intervals, which is what keeps the selection fast).
struct Fitted {
    effects: Vec<Effect>,
    /// `½‖r‖²` at the optimum.
    cost: f64,
    /// Fitted coordinates: free parameters, initial positions, eliminated offsets.
    k: usize,
    /// Residuals.
    n: usize,
    converged: bool,
    /// The rig at the optimum (the next round starts from it).
    rig: Rig,
    /// Searched a second time (see the module docs).
    refitted: bool,
    /// θ after the rig parameters at the optimum: initial positions and command phases
    /// (where a candidate's screen is taken).
    tail: Vec<f64>,
}

impl Fitted {
    /// Searches the optimum of one structure.
    fn search(
        rig: &Rig,
        traces: &[Trace],
        settings: &FitSettings,
        effects: Vec<Effect>,
        progress: Option<&indicatif::ProgressBar>,
    ) -> Result<Fitted, Error> {
        let (setup, _) = super::single::problem_setup(rig, traces, settings)?;
        let sims = AtomicU64::new(0);
        let x0 = setup.theta0();
        let at_start = crate::fit::solver::search::check_start(&setup, &x0, &sims, progress)?;
        let found =
            crate::fit::solver::search::search(&setup, &x0, at_start, settings, &sims, progress)?;
        let win = found.winner();
        let n_offsets: usize = setup.traces.iter().map(|t| t.n_offsets()).sum();
        Ok(Fitted {
            effects,
            cost: win.cost,
            k: setup.n_theta() + n_offsets,
            n: setup.m,
            converged: win.converged,
            rig: setup.rig_at(&win.theta).map_err(Error::Input)?,
            refitted: false,
            tail: win.theta.as_slice()[setup.free.len()..].to_vec(),
        })
    }

    /// Whether this structure ended above `parent`, the structure it extends: beyond the
    /// cost's own roughness (an adaptive replay's cost is rough at ~1e-8 relative), which
    /// no optimum of a nested structure can.
    fn above(&self, parent: &Fitted) -> bool {
        self.cost > parent.cost * (1.0 + 1e-6) + 1e-6
    }

    /// `‖r‖²`.
    fn chi2(&self) -> f64 {
        2.0 * self.cost
    }
    fn bic(&self) -> f64 {
        self.chi2() + self.k as f64 * (self.n as f64).ln()
    }
    fn aicc(&self) -> f64 {
        let (n, k) = (self.n as f64, self.k as f64);
        self.chi2() + 2.0 * k + 2.0 * k * (k + 1.0) / (n - k - 1.0)
    }
    fn row(&self, parent: Option<&Fitted>) -> SelectionRow {
        let names: Vec<&str> = self.effects.iter().map(|e| e.name()).collect();
        let (lrt, crit) = match parent {
            Some(p) => (
                p.chi2() - self.chi2(),
                chi2_crit_1pct(self.k.saturating_sub(p.k).max(1)),
            ),
            None => (f64::NAN, f64::NAN),
        };
        SelectionRow {
            structure: structure_name(&self.effects),
            effects: names.iter().map(|s| s.to_string()).collect(),
            cost: self.cost,
            residual_variance: self.chi2() / (self.n - self.k) as f64,
            n_params: self.k,
            n_residuals: self.n,
            aicc: self.aicc(),
            bic: self.bic(),
            lrt,
            lrt_crit_1pct: crit,
            converged: self.converged,
            chosen: false,
            refitted: self.refitted,
            at_optimum: parent.is_none_or(|p| !self.above(p)),
            fitted: true,
            score: f64::NAN,
            score_crit_1pct: f64::NAN,
            predicted_cost: f64::NAN,
            pair: false,
        }
    }
}

/// BIC difference under which two structures are not told apart: Kass & Raftery's
/// "not worth more than a bare mention" (a Bayes factor below e ≈ 2.7).
const BIC_TIE: f64 = 2.0;

/// The round's structure to keep, given the lowest-BIC one (`winner`, an index into
/// `round`): a structure with fewer parameters whose BIC is within [`BIC_TIE`] of it, and
/// which passes the criteria against `parent` too, is kept instead (the fewest
/// parameters, then the lower BIC). Rig C's first round: `base+spool2` (over-damped,
/// `spool_zeta` 2, i.e. two real lags) beat `base+spool` by 1.4 while the air that rig
/// also has was still missing; the first-order spool is the truth there.
fn simplest_within_tie(round: &[Fitted], winner: usize, parent: &Fitted) -> usize {
    let best_bic = round[winner].bic();
    let passes = |f: &Fitted| {
        f.bic() < parent.bic()
            && parent.chi2() - f.chi2() > chi2_crit_1pct(f.k.saturating_sub(parent.k).max(1))
    };
    round
        .iter()
        .enumerate()
        .filter(|(_, f)| f.bic() - best_bic < BIC_TIE && f.k < round[winner].k && passes(f))
        .min_by(|a, b| a.1.k.cmp(&b.1.k).then(a.1.bic().total_cmp(&b.1.bic())))
        .map_or(winner, |(i, _)| i)
}

/// `base` or `base+air+spool2...`.
fn structure_name(effects: &[Effect]) -> String {
    let names: Vec<&str> = effects.iter().map(|e| e.name()).collect();
    if names.is_empty() {
        "base".into()
    } else {
        format!("base+{}", names.join("+"))
    }
}

/// The settings of a structure: the base's free list and bounds plus the effects'.
fn settings_for(base: &FitSettings, effects: &[Effect]) -> FitSettings {
    let mut s = base.clone();
    for e in effects {
        for p in e.per_trace() {
            if !s.free.iter().any(|f| f == p) {
                s.free.push(p.to_string());
            }
            if !s.per_trace.iter().any(|f| f == p) {
                s.per_trace.push(p.to_string());
            }
        }
        for p in e.params() {
            if !s.free.iter().any(|f| f == p) {
                s.free.push(p.to_string());
            }
        }
        for &(name, lo, hi) in e.default_bounds() {
            if !s.bounds.iter().any(|b| b.0 == name) {
                s.bounds.push((name.to_string(), lo, hi));
            }
        }
    }
    s
}

/// What a round of the forward selection leaves: its rows (in candidate order) and the
/// structure it accepts, if any.
struct Round {
    rows: Vec<SelectionRow>,
    accepted: Option<Fitted>,
}

/// What a candidate adds to the structure it extends: one effect, or two at the pair
/// step (see the module docs, "Pairs").
type Added = Vec<Effect>;

/// What every candidate's search and screen reads beside the structure it extends: the
/// selection's traces, settings and progress bar.
#[derive(Clone, Copy)]
struct Selection<'a> {
    traces: &'a [Trace],
    settings: &'a FitSettings,
    progress: Option<&'a indicatif::ProgressBar>,
}

/// The structure `best + add`, its start (`best`'s optimum with the added effects at
/// their "on" values, [`Effect::start`]) and its settings: where a candidate's search
/// and its screen begin.
fn candidate_start(
    best: &Fitted,
    add: &[Effect],
    settings: &FitSettings,
) -> (Vec<Effect>, Rig, FitSettings) {
    let mut structure = best.effects.clone();
    structure.extend_from_slice(add);
    let mut r = best.rig;
    for e in add {
        e.start(&mut r);
    }
    let s = settings_for(settings, &structure);
    (structure, r, s)
}

/// The pairs of the round's candidates `tried` that can be in one structure, in the order
/// of `--select` (the pair step's candidates).
fn pairs_of(tried: &[Effect]) -> Vec<Added> {
    let mut out = vec![];
    for (i, &a) in tried.iter().enumerate() {
        for &b in &tried[i + 1..] {
            if !a.excludes(b) {
                out.push(vec![a, b]);
            }
        }
    }
    out
}

/// Searches the structure `best + add` from `best`'s optimum with the added effects at
/// their start values, and a second time with them nearly off when the first ends above
/// `best` (see the module docs). `None` when its start cannot be replayed: not a
/// structure the data can have (a bad setting would have failed the base fit already).
fn fit_candidate(
    best: &Fitted,
    add: &[Effect],
    sel: Selection<'_>,
) -> Result<Option<Fitted>, Error> {
    let (structure, r, s) = candidate_start(best, add, sel.settings);
    let first = Fitted::search(&r, sel.traces, &s, structure.clone(), sel.progress);
    let out = match first {
        Ok(f) if f.above(best) => {
            let mut r = best.rig;
            for e in add {
                e.start_nearly_off(&mut r);
            }
            let again = Fitted::search(&r, sel.traces, &s, structure, sel.progress);
            // The better of the two searches, marked as searched twice.
            match again {
                Ok(mut g) if g.cost < f.cost => {
                    g.refitted = true;
                    Ok(g)
                }
                _ => Ok(Fitted {
                    refitted: true,
                    ..f
                }),
            }
        }
        other => other,
    };
    match out {
        Ok(f) => Ok(Some(f)),
        Err(Error::Input(e)) if e.kind == InputErrorKind::NotReplayable => Ok(None),
        Err(e) => Err(e),
    }
}

/// The best of the fitted candidates `fits` by BIC among those at their optimum, if it
/// passes the criteria against `best` (see the module docs).
fn accept(best: &Fitted, fits: Vec<Fitted>) -> Option<Fitted> {
    let round: Vec<Fitted> = fits.into_iter().filter(|f| !f.above(best)).collect();
    let lowest = round
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.bic().total_cmp(&b.1.bic()))
        .map(|(i, _)| i)?;
    let keep = simplest_within_tie(&round, lowest, best);
    let winner = round.into_iter().nth(keep)?;
    let lrt = best.chi2() - winner.chi2();
    let crit = chi2_crit_1pct(winner.k.saturating_sub(best.k).max(1));
    (winner.bic() < best.bic() && lrt > crit).then_some(winner)
}

/// `work` on every candidate side by side, in the order of `tried`, those it keeps
/// (`Some`) with what they add; the first error in that order, whatever the threads.
fn each_candidate<T: Send>(
    tried: &[Added],
    work: impl Fn(&[Effect]) -> Result<Option<T>, Error> + Sync,
) -> Result<Vec<(Added, T)>, Error> {
    let done: Vec<Result<Option<T>, Error>> = tried.par_iter().map(|e| work(e)).collect();
    let mut out = vec![];
    for (e, r) in tried.iter().zip(done) {
        if let Some(t) = r? {
            out.push((e.clone(), t));
        }
    }
    Ok(out)
}

/// A round of `--select-mode full`: every candidate fitted, in parallel.
fn full_round(best: &Fitted, tried: &[Added], sel: Selection<'_>) -> Result<Round, Error> {
    let round: Vec<Fitted> = each_candidate(tried, |e| fit_candidate(best, e, sel))?
        .into_iter()
        .map(|(_, f)| f)
        .collect();
    let rows = round
        .iter()
        .map(|f| SelectionRow {
            pair: f.effects.len() > best.effects.len() + 1,
            ..f.row(Some(best))
        })
        .collect();
    Ok(Round {
        rows,
        accepted: accept(best, round),
    })
}

/// The screen of candidate `add` at `best`'s optimum: the structure `best + add` with
/// the added effects at their start values and every other θ coordinate at `best`'s
/// optimum. `Ok(None)` when that point cannot be replayed.
fn screen_candidate(
    best: &Fitted,
    add: &[Effect],
    sel: Selection<'_>,
) -> Result<Option<Screened>, Error> {
    let (_, mut r, s) = candidate_start(best, add, sel.settings);
    if add.len() > 1 {
        // A pair is scored where its one-parameter effects are nearly off (module docs,
        // "Pairs"); a two-parameter effect (interior at its start) where its own screen is.
        for e in add.iter().filter(|e| e.params().len() == 1) {
            e.start_nearly_off(&mut r);
        }
    }
    let (setup, _) = super::single::problem_setup(&r, sel.traces, &s)?;
    let mut theta = setup.theta0();
    let nf = setup.free.len();
    // `best`'s initial positions, phases and per-trace values; a candidate that makes
    // a parameter per-trace appends its values (at `best`'s shared value) after them.
    if theta.len() >= nf + best.tail.len() {
        theta.as_mut_slice()[nf..nf + best.tail.len()].copy_from_slice(&best.tail);
    }
    // An effect's coordinates. A per-trace parameter's n columns span its shared
    // column: the test of splitting it has n − 1 degrees of freedom, which is what the
    // index list's length tells the score (the values of traces 2..n; the statistic
    // itself takes every column).
    let index = |e: &Effect| -> Vec<usize> {
        let mut v: Vec<usize> = e
            .params()
            .iter()
            .filter_map(|p| setup.free.iter().position(|f| f.name == *p))
            .collect();
        for p in e.per_trace() {
            if let Some(pp) = setup.per_trace.iter().position(|f| f.name == *p) {
                v.extend((1..setup.traces.len()).map(|k| setup.per_trace_index(pp, k)));
            }
        }
        v
    };
    let block: Vec<usize> = add.iter().flat_map(index).collect();
    // A one-parameter effect is off at 0 (module docs, "Screening").
    let one_sided: Vec<usize> = add
        .iter()
        .filter(|e| e.params().len() == 1)
        .flat_map(index)
        .collect();
    let sims = AtomicU64::new(0);
    let ev = crate::fit::evaluation::problem::Evaluator::new(&setup, &sims, sel.progress);
    let n_offsets: usize = setup.traces.iter().map(|t| t.n_offsets()).sum();
    // A start that cannot be replayed is dropped as the full mode drops it; a screen
    // that fails after that (a Jacobian run) leaves the candidate unscored, and it is
    // fitted rather than passed over.
    if ev.nominal(&theta).is_err() {
        return Ok(None);
    }
    let scored = match add {
        [e] => crate::fit::intervals::score::effect_score(
            &ev,
            &theta,
            best.cost,
            &block,
            e.params().len() == 1,
        ),
        _ => crate::fit::intervals::score::block_score(
            &ev,
            &theta,
            best.cost,
            &one_sided,
            pair_crit(&block),
        ),
    };
    let sc = scored.unwrap_or(EffectScore {
        statistic: f64::NAN,
        crit: f64::NAN,
        predicted_cost: f64::NAN,
    });
    Ok(Some((sc, setup.n_theta() + n_offsets, setup.m)))
}

/// The score test of every effect of the table that is off at a fit's optimum (`rig`,
/// with the θ coordinates after the rig parameters `tail` and cost `cost`): the screen
/// of [`screen_candidate`], for a fit's diagnosis ([`super::diagnose`]). An effect is
/// off when none of its parameters is free and each has the reference rig's value; one
/// that excludes an effect that is on, or whose screen cannot run, is left out.
pub(crate) fn score_off(
    rig: &Rig,
    tail: &[f64],
    cost: f64,
    traces: &[Trace],
    settings: &FitSettings,
) -> Result<Vec<(Effect, EffectScore)>, Error> {
    let reference = Rig::reference();
    let is_on = |e: Effect| {
        e.params().iter().any(|p| {
            let set = match *p {
                // f_s follows f_c until it is set apart from it.
                "f_s" => rig.f_s.is_some(),
                _ => rig.get(p) != reference.get(p),
            };
            set || settings.free.iter().any(|f| f == p)
        }) || e
            .per_trace()
            .iter()
            .any(|p| settings.per_trace.iter().any(|f| f == p))
    };
    let on: Vec<Effect> = Effect::ALL.into_iter().filter(|&e| is_on(e)).collect();
    let off: Vec<Effect> = Effect::ALL
        .into_iter()
        .filter(|&e| !is_on(e) && !on.iter().any(|&o| o.excludes(e) || e.excludes(o)))
        .collect();
    let best = Fitted {
        effects: vec![],
        cost,
        k: 0,
        n: 0,
        converged: true,
        rig: *rig,
        refitted: false,
        tail: tail.to_vec(),
    };
    let singles: Vec<Vec<Effect>> = off.iter().map(|&e| vec![e]).collect();
    let scored = each_candidate(&singles, |add| {
        Ok(screen_candidate(
            &best,
            add,
            Selection {
                traces,
                settings,
                progress: None,
            },
        )
        .ok()
        .flatten())
    })?;
    Ok(scored
        .into_iter()
        .filter(|(_, (sc, _, _))| sc.statistic.is_finite())
        .map(|(add, (sc, _, _))| (add[0], sc))
        .collect())
}

/// A candidate's screen: its score, its fitted coordinates `k` and residuals `n`.
type Screened = (EffectScore, usize, usize);

/// The 1 % critical value of a pair's joint score: χ² with the pair's parameters. Where
/// a parameter is one-sided (off at 0) the statistic's null distribution is a mixture
/// of χ²s with fewer degrees of freedom (¼χ²₀ + ½χ²₁ + ¼χ²₂ for two orthogonal
/// one-sided parameters, whose tail beyond χ²₂'s 1 % point is 0.37 %), so this is
/// conservative.
fn pair_crit(block: &[usize]) -> f64 {
    chi2_crit_1pct(block.len().max(1))
}

/// Of two candidates that pass the screen, the second is fitted beside the first when
/// its score is at least this fraction of the first's: a close race, which the
/// linearised prediction may rank wrongly.
pub const SECOND_FIT_SHARE: f64 = 0.5;

/// A round of `--select-mode screen` (see the module docs, "Screening").
fn screen_round(best: &Fitted, tried: &[Added], sel: Selection<'_>) -> Result<Round, Error> {
    let scored: Vec<(Added, EffectScore, usize, usize)> =
        each_candidate(tried, |e| screen_candidate(best, e, sel))?
            .into_iter()
            .map(|(e, (sc, k, n))| (e, sc, k, n))
            .collect();
    // Passing candidates, highest score first (ties: the order of --select).
    let mut order: Vec<usize> = (0..scored.len())
        .filter(|&i| {
            let sc = &scored[i].1;
            sc.statistic > sc.crit || sc.statistic.is_nan()
        })
        .collect();
    order.sort_by(|&a, &b| {
        scored[b]
            .1
            .statistic
            .total_cmp(&scored[a].1.statistic)
            .then(a.cmp(&b))
    });
    let mut fitted: Vec<(usize, SelectionRow)> = vec![];
    let mut accepted = None;
    let mut pos = 0;
    while pos < order.len() {
        let top = scored[order[pos]].1.statistic;
        let mut batch = vec![order[pos]];
        if let Some(&next) = order.get(pos + 1) {
            if scored[next].1.statistic >= SECOND_FIT_SHARE * top {
                batch.push(next);
            }
        }
        pos += batch.len();
        let fits: Vec<Result<Option<Fitted>, Error>> = batch
            .par_iter()
            .map(|&i| fit_candidate(best, &scored[i].0, sel))
            .collect();
        let mut this = vec![];
        for (&i, f) in batch.iter().zip(fits) {
            if let Some(f) = f? {
                fitted.push((i, f.row(Some(best))));
                this.push(f);
            }
        }
        if let Some(w) = accept(best, this) {
            accepted = Some(w);
            break;
        }
    }
    let rows = scored
        .iter()
        .enumerate()
        .map(|(i, (e, sc, k, n))| {
            let mut row = match fitted.iter().find(|(j, _)| *j == i) {
                Some((_, r)) => r.clone(),
                None => {
                    let mut effects = best.effects.clone();
                    effects.extend_from_slice(e);
                    unfitted_row(&effects, *k, *n)
                }
            };
            row.pair = e.len() > 1;
            row.score = sc.statistic;
            row.score_crit_1pct = sc.crit;
            row.predicted_cost = sc.predicted_cost;
            row
        })
        .collect();
    Ok(Round { rows, accepted })
}

/// The row of a candidate that was screened and not fitted.
fn unfitted_row(effects: &[Effect], k: usize, n: usize) -> SelectionRow {
    SelectionRow {
        structure: structure_name(effects),
        effects: effects.iter().map(|e| e.name().to_string()).collect(),
        cost: f64::NAN,
        residual_variance: f64::NAN,
        n_params: k,
        n_residuals: n,
        aicc: f64::NAN,
        bic: f64::NAN,
        lrt: f64::NAN,
        lrt_crit_1pct: f64::NAN,
        converged: false,
        chosen: false,
        refitted: false,
        at_optimum: true,
        fitted: false,
        score: f64::NAN,
        score_crit_1pct: f64::NAN,
        predicted_cost: f64::NAN,
        pair: false,
    }
}

/// Fits the base structure and forward-selects among `effects` (see the module
/// documentation). Returns the chosen structure's fit with the `selection` table filled
/// (every structure fitted, in the order fitted) and a line in its warnings naming the
/// choice.
pub fn select_with(
    rig: &Rig,
    traces: &[Trace],
    settings: &FitSettings,
    effects: &[Effect],
    progress: Option<&indicatif::ProgressBar>,
    diagnoser: Option<super::single::Diagnoser<'_>>,
) -> Result<FitOutcome, Error> {
    for e in effects {
        if let Some(p) = e
            .params()
            .iter()
            .find(|p| settings.free.iter().any(|f| f == *p))
        {
            return Err(Error::Input(InputError::new(format!(
                "`select` {}: its parameter {p} is already in `free`",
                e.name()
            ))));
        }
    }
    // What the traces cannot support is not offered, and the fit says so in one line.
    let mut not_offered = vec![];
    let effects: Vec<Effect> = effects
        .iter()
        .copied()
        .filter(|&e| match unsupported(e, traces, settings) {
            Some(why) => {
                not_offered.push(why);
                false
            }
            None => true,
        })
        .collect();
    let effects = &effects[..];
    let base = Fitted::search(rig, traces, settings, vec![], progress)?;
    let sel = Selection {
        traces,
        settings,
        progress,
    };
    let mut rows = vec![base.row(None)];
    let mut best = base;
    loop {
        let tried: Vec<Effect> = effects
            .iter()
            .copied()
            .filter(|e| !best.effects.contains(e) && !best.effects.iter().any(|b| b.excludes(*e)))
            .collect();
        if tried.is_empty() {
            break;
        }
        let round_of = |cands: &[Added]| match settings.select_mode {
            SelectMode::Full => full_round(&best, cands, sel),
            SelectMode::Screen => screen_round(&best, cands, sel),
        };
        let singles: Vec<Added> = tried.iter().map(|&e| vec![e]).collect();
        let mut round = round_of(&singles)?;
        // The pair step: no single effect is accepted, so two that only help together
        // are looked for (module docs, "Pairs").
        if round.accepted.is_none() {
            let pairs = pairs_of(&tried);
            if !pairs.is_empty() {
                let p = round_of(&pairs)?;
                round.rows.extend(p.rows);
                round.accepted = p.accepted;
            }
        }
        rows.extend(round.rows);
        match round.accepted {
            Some(w) => best = w,
            None => break,
        }
    }
    if let Some((swapped, row)) = swap_exclusive(&best, effects, sel)? {
        rows.push(row);
        if let Some(w) = swapped {
            best = w;
        }
    }
    let chosen = structure_name(&best.effects);
    for r in rows.iter_mut() {
        r.chosen = r.structure == chosen;
    }
    // The chosen structure's full fit (intervals, warnings, per-trace quality), from its
    // optimum: the search there takes a step or two.
    let chosen_settings = settings_for(settings, &best.effects);
    let mut out =
        super::single::fit_with(&best.rig, traces, &chosen_settings, progress, diagnoser)?;
    // The chosen structure's fit started from the selection's optimum; its record keeps
    // the start the user gave (and the effects' "on" values), as job.toml and the
    // report's plots do, so that a reproduced run starts where this one did.
    let mut start = *rig;
    for e in &best.effects {
        e.start(&mut start);
    }
    for (name, p) in out.params.iter_mut() {
        if let Some(v) = start.get(name) {
            p.start = v;
        }
    }
    let fitted = rows.iter().filter(|r| r.fitted).count();
    let pairs = rows.iter().filter(|r| r.pair && !r.fitted).count();
    let screened = match (rows.len() - fitted - pairs, pairs) {
        (0, 0) => String::new(),
        (n, 0) => format!(" ({n} more screened by their score statistic and not fitted)"),
        (n, p) => format!(
            " ({n} more and {p} pair{} screened by their score statistic and not fitted)",
            if p == 1 { "" } else { "s" }
        ),
    };
    out.warnings.insert(
        0,
        crate::fit::vocabulary::verdict::Warning::new(
            crate::fit::vocabulary::verdict::WarningKind::Selection,
            format!(
                "structure selection: {chosen} chosen from {fitted} fitted structure{}{screened} \
                 (lowest BIC, each added effect significant at 1 % by the likelihood ratio)",
                if fitted == 1 { "" } else { "s" }
            ),
        ),
    );
    for (i, why) in not_offered.into_iter().enumerate() {
        out.warnings.insert(
            1 + i,
            crate::fit::vocabulary::verdict::Warning::new(
                crate::fit::vocabulary::verdict::WarningKind::Selection,
                why,
            ),
        );
    }
    out.selection = rows;
    Ok(out)
}

/// The last step of a forward path: a chosen effect that excludes another of the table
/// (`drift`/`thermal`) was never compared with it on the final
/// structure, only in the round that chose it, when other effects were still missing
/// (on rig E, `drift` soaks up part of the missing leak per trace and wins that round;
/// with the leak in, `thermal` explains the same with five parameters fewer). So the
/// final structure is fitted once more with each such effect replaced by the one it
/// excludes; the swap is kept when its BIC is lower by more than [`BIC_TIE`] (`Some` of
/// it), and its row is in the table either way.
fn swap_exclusive(
    best: &Fitted,
    effects: &[Effect],
    sel: Selection<'_>,
) -> Result<Option<(Option<Fitted>, SelectionRow)>, Error> {
    for (i, &e) in best.effects.iter().enumerate() {
        // Only the per-trace pair: the spools' choice is made by the tie rule of its
        // round, and the committed selections keep their tables.
        if !matches!(e, Effect::Drift | Effect::Thermal) {
            continue;
        }
        let Some(&alt) = effects.iter().find(|a| e.excludes(**a)) else {
            continue;
        };
        let mut structure = best.effects.clone();
        structure[i] = alt;
        // The replaced effect switched off (drift: its per-trace values go with its
        // setting), the alternative at its start.
        let mut r = best.rig;
        if e == Effect::Thermal {
            r.thermal_k_eta = 0.0;
        }
        alt.start(&mut r);
        let s = settings_for(sel.settings, &structure);
        let f = match Fitted::search(&r, sel.traces, &s, structure, sel.progress) {
            Ok(f) => f,
            Err(Error::Input(e)) if e.kind == InputErrorKind::NotReplayable => continue,
            Err(e) => return Err(e),
        };
        let row = f.row(None);
        let better = f.converged && f.bic() < best.bic() - BIC_TIE;
        return Ok(Some((better.then_some(f), row)));
    }
    Ok(None)
}

/// Why effect `e` cannot be offered on these traces, if it cannot: `thermal` needs an oil
/// temperature in every trace, `drift` two traces or more and its parameter not already
/// per-trace.
fn unsupported(e: Effect, traces: &[Trace], settings: &FitSettings) -> Option<String> {
    match e {
        Effect::Thermal => {
            let without: Vec<&str> = traces
                .iter()
                .filter(|t| !matches!(crate::thermal::trace_oil_temp(t), Ok(Some(_))))
                .map(|t| t.source.as_str())
                .collect();
            (!without.is_empty()).then(|| {
                format!(
                    "`select` thermal: not offered, {} of {} traces carry no oil temperature \
                     ('# {} = ...', first {}); the run-to-run drift of c_eta is `drift`",
                    without.len(),
                    traces.len(),
                    crate::thermal::OIL_TEMP_KEY,
                    without[0]
                )
            })
        }
        Effect::Drift if traces.len() < 2 => {
            Some("`select` drift: not offered, one trace has nothing to drift against".into())
        }
        Effect::Drift if settings.per_trace.iter().any(|p| p == "c_eta") => {
            Some("`select` drift: not offered, c_eta is already fitted per trace".into())
        }
        _ => None,
    }
}

/// A number of the table, `-` where there is none (a row screened and not fitted).
fn num(v: f64, prec: usize) -> String {
    if v.is_finite() {
        format!("{v:.prec$}")
    } else {
        "-".into()
    }
}

/// The selection table as text (empty without a selection).
pub fn table(rows: &[SelectionRow]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let mut s = format!(
        "{:<32} {:>5} {:>14} {:>9} {:>14} {:>14} {:>11} {:>15}  chosen\n",
        "structure", "k", "cost", "res.var", "AICc", "BIC", "LR (1% crit)", "score (1% crit)"
    );
    let pair = |v: f64, c: f64| {
        if v.is_nan() {
            String::from("-")
        } else {
            format!("{v:.1} ({c:.1})")
        }
    };
    for r in rows {
        s += &format!(
            "{:<32} {:>5} {:>14} {:>9} {:>14} {:>14} {:>11} {:>15}  {}\n",
            r.structure,
            r.n_params,
            num(r.cost, 1),
            num(r.residual_variance, 4),
            num(r.aicc, 1),
            num(r.bic, 1),
            pair(r.lrt, r.lrt_crit_1pct),
            pair(r.score, r.score_crit_1pct),
            row_mark(r)
        );
    }
    s
}

/// The last column of a selection row: chosen, or why a row is no result.
pub fn row_mark(r: &SelectionRow) -> &'static str {
    if r.chosen {
        "*"
    } else if !r.fitted && r.pair {
        "pair, not fitted (screened)"
    } else if !r.fitted {
        "not fitted (screened)"
    } else if !r.at_optimum {
        "did not converge to its optimum (above the structure it extends from two starts: stuck, or held on by its bounds): excluded"
    } else {
        ""
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effects_parse_with_suggestions_and_exclude_each_other() {
        let e = parse_effects(&["air".into(), "spool2".into(), "air".into()]).unwrap();
        assert_eq!(e, vec![Effect::Air, Effect::Spool2]);
        let err = parse_effects(&["stribek".into()]).unwrap_err().to_string();
        assert!(
            err.contains("unknown effect 'stribek'") && err.contains("'stribeck'"),
            "{err}"
        );
        assert!(Effect::Spool.excludes(Effect::Spool2) && !Effect::Air.excludes(Effect::Delay));
        // Every effect's parameters are rig parameters, and its start turns it on.
        for e in Effect::ALL {
            let mut rig = Rig::reference();
            e.start(&mut rig);
            rig.validate().unwrap();
            assert!(
                e.params().iter().any(|p| !rig.is_off(p)) || !e.per_trace().is_empty(),
                "{e:?}"
            );
        }
        assert!(Effect::Drift.excludes(Effect::Thermal));
    }
}
