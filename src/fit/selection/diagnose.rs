//! When a fit does not explain its traces, where the misfit sits and what it looks like:
//! the trace, channel and phase of the motion with the largest *structured* residual,
//! and the effect of the effects table (docs/effects.md) whose score test is largest
//! there — the effect to try with `--select`, never a geometry or a numerical constant.
//!
//! **Structured, not large.** White noise of any size averages out over a window; an
//! unmodelled effect leaves residuals that keep their sign over many samples. So each
//! phase of each channel is cut into windows of [`WINDOW`] samples, and its statistic is
//! the mean over the windows of `w · mean(r/σ)²` (`r/σ` the whitened residual): 1 for
//! white noise at the noise level whatever the window, `w` times the squared bias for a
//! residual that keeps its sign. It is the residual's low-frequency energy per sample in
//! units of the noise.
//!
//! **Phases** ([`Phase`]) come from the replayed command and the fitted states: the valve
//! switch (a run that starts from reversed or exhausted chambers, until the throttle
//! first opens), acceleration (the throttle open and the load's speed below 90 % of its
//! largest in that opening), creep (the throttle open at a steady speed), braking (the
//! command falling towards shut) and lock (the throttle shut after the load moved, the
//! oil column holding it).

use crate::fit::evaluation::problem::{Setup, TraceData};
pub use crate::fit::vocabulary::diagnosis::{Candidate, Diagnosis, Phase, Worst};
use crate::model::{Chambers, State, V};
use crate::trace::Channel;

/// Samples per window of the structure statistic: 20 ms at 1 kHz, shorter than any phase
/// worth naming, long enough that a bias of half the noise shows as 5.
pub const WINDOW: usize = 20;

/// The phase of each sample of a trace, from its replayed command and fitted states.
pub fn phases(td: &TraceData, states: &[State]) -> Vec<Phase> {
    let input = &td.input;
    let sched = crate::law::Schedule::new(input.knots.clone());
    let switch = input.chambers != Chambers::Settled;
    let n = input.times.len().min(states.len());
    let mut out = Vec::with_capacity(n);
    let mut opened = false;
    // The largest speed of the current opening (from the first open sample on).
    let mut k = 0;
    while k < n {
        let (u0, slope) = sched.eval(input.times[k]);
        if u0 <= 0.0 && slope <= 0.0 {
            out.push(if switch && !opened {
                Phase::ValveSwitch
            } else {
                Phase::Lock
            });
            k += 1;
            continue;
        }
        if slope < 0.0 {
            out.push(Phase::Braking);
            k += 1;
            continue;
        }
        // A stretch of open throttle without braking: acceleration until 90 % of its
        // largest speed, creep after.
        opened = true;
        let start = k;
        while k < n {
            let (u1, s1) = sched.eval(input.times[k]);
            if (u1 <= 0.0 && s1 <= 0.0) || s1 < 0.0 {
                break;
            }
            k += 1;
        }
        let top = states[start..k]
            .iter()
            .map(|x| x[V].abs())
            .fold(0.0, f64::max);
        let mut reached = false;
        for x in &states[start..k] {
            reached |= x[V].abs() >= 0.9 * top;
            out.push(if reached {
                Phase::Creep
            } else {
                Phase::Acceleration
            });
        }
    }
    out
}

/// The structure statistic of whitened residuals `z` (module doc).
fn structure(z: &[f64]) -> f64 {
    let windows = z.len() / WINDOW;
    if windows == 0 {
        return 0.0;
    }
    let w = WINDOW as f64;
    z.chunks_exact(WINDOW)
        .map(|c| {
            let m = c.iter().sum::<f64>() / w;
            w * m * m
        })
        .sum::<f64>()
        / windows as f64
}

/// The trace, channel and phase stretch of `setup` with the largest structured residual
/// under the fitted `states` (`None` without a stretch of [`WINDOW`] samples).
pub fn worst(setup: &Setup, states: &[Vec<State>]) -> Option<Worst> {
    let mut best: Option<Worst> = None;
    for (k, td) in setup.traces.iter().enumerate() {
        let ph = phases(td, &states[k]);
        for ch in &td.channels {
            let d = ch.raw_residuals(&states[k]);
            // Contiguous stretches of one phase, in the channel's samples.
            let mut i = 0;
            while i < ch.idx.len() {
                let p = ph[ch.idx[i]];
                let mut j = i;
                while j < ch.idx.len() && ph[ch.idx[j]] == p {
                    j += 1;
                }
                let z: Vec<f64> = d[i..j].iter().map(|v| v / ch.sigma).collect();
                let s = structure(&z);
                if s.is_finite() && best.as_ref().is_none_or(|b| s > b.structure) {
                    best = Some(Worst {
                        trace: td.source.clone(),
                        channel: ch.channel.name().to_string(),
                        phase: p,
                        t0: td.input.times[ch.idx[i]],
                        t1: td.input.times[ch.idx[j - 1]],
                        structure: s,
                    });
                }
                i = j;
            }
        }
    }
    best
}

/// The diagnosis of a fit at its optimum `theta` (fitted `states`) of `traces` under
/// `settings`: the worst structured residual and the score tests of the effects that
/// are off (the screen of `--select`, docs/effects.md). `None` when no stretch is long enough.
pub fn diagnose(
    setup: &Setup,
    states: &[Vec<State>],
    theta: &nalgebra::DVector<f64>,
    cost: f64,
    traces: &[crate::trace::Trace],
    settings: &crate::fit::vocabulary::settings::FitSettings,
) -> Result<Option<Diagnosis>, crate::error::Error> {
    let Some(worst) = worst(setup, states) else {
        return Ok(None);
    };
    let rig = setup.rig_at(theta).map_err(crate::error::Error::Input)?;
    let tail = &theta.as_slice()[setup.free.len()..];
    let mut candidates: Vec<Candidate> =
        super::select::score_off(&rig, tail, cost, traces, settings)?
            .into_iter()
            .map(|(e, sc)| Candidate {
                effect: e.name().to_string(),
                score: sc.statistic,
                crit: sc.crit,
            })
            .collect();
    // Ranked by the score over its critical value, not the raw score: effects have from
    // one parameter to one per trace (`drift`), and a statistic with more degrees of
    // freedom is larger by their number under no effect at all.
    candidates.sort_by(|a, b| (b.score / b.crit).total_cmp(&(a.score / a.crit)));
    let closest = candidates
        .first()
        .filter(|c| c.score > c.crit)
        .map(|c| c.effect.clone());
    Ok(Some(Diagnosis {
        worst,
        candidates,
        closest,
    }))
}

/// The fitted channel of a worst stretch, for the report's figure.
pub fn channel_of(w: &Worst) -> Option<Channel> {
    Channel::from_name(&w.channel)
}
