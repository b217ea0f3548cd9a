//! Where a trace's misfit sits: the window of a channel's residuals with the largest
//! mean square, and what the trace does there (a jump of the command, a change of it,
//! the throttle closing onto the lock, the valve switch at the start), so that a
//! misfit warning names the trace, the channel, the time window and its cause instead
//! of only a ratio over the whole run.
//!
//! The window is a tenth of the trace (at least 20 samples): short enough to point at
//! one event of a run, long enough that noise alone does not choose it (its mean square
//! over 20+ samples of white noise stays within a factor of about 2 of σ²).

use crate::fit::evaluation::problem::{Evaluator, Setup, TraceData};
use crate::fit::evaluation::replay::ReplayInput;
use crate::fit::solver::search::solve;
use crate::fit::vocabulary::settings::FitSettings;
use crate::fit::vocabulary::verdict::{Warning, WarningKind};
use crate::model::Chambers;
use crate::numfmt::sig;
use nalgebra::DVector;
use std::collections::BTreeMap;
use std::sync::atomic::AtomicU64;

/// The worst window of one channel's residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Start and end, s from the trace's first sample.
    pub t0: f64,
    /// End, s.
    pub t1: f64,
    /// RMS of the residuals in the window over the channel's noise level.
    pub ratio: f64,
    /// What the trace does in it (empty: nothing the replay knows of).
    pub holds: Vec<&'static str>,
}

impl Window {
    /// ` (worst from 1.230 s to 1.480 s, 4.1× the noise there: a jump of the command)`.
    pub fn describe(&self) -> String {
        let what = if self.holds.is_empty() {
            String::new()
        } else {
            format!(": {}", self.holds.join(", "))
        };
        format!(
            " (worst from {:.3} s to {:.3} s, {:.1}× the noise there{what})",
            self.t0, self.t1, self.ratio
        )
    }
}

/// The worst window of residuals `d` (SI, at the sample indices `idx` of `td`) against
/// noise `sigma`; `None` for a channel too short to have one.
pub fn worst_window(td: &TraceData, idx: &[usize], d: &[f64], sigma: f64) -> Option<Window> {
    let n = d.len();
    let w = (n / 10).max(20);
    if n < w || sigma.is_nan() || sigma <= 0.0 {
        return None;
    }
    let sq: Vec<f64> = d.iter().map(|v| (v / sigma).powi(2)).collect();
    let mut sum: f64 = sq[..w].iter().sum();
    let (mut best, mut at) = (sum, 0);
    for i in w..n {
        sum += sq[i] - sq[i - w];
        if sum > best {
            best = sum;
            at = i + 1 - w;
        }
    }
    let times = &td.input.times;
    let (t0, t1) = (times[idx[at]], times[idx[at + w - 1]]);
    Some(Window {
        t0,
        t1,
        ratio: (best / w as f64).sqrt(),
        holds: holds(&td.input, t0, t1),
    })
}

/// What the replayed run does within `[t0, t1]`.
fn holds(input: &ReplayInput, t0: f64, t1: f64) -> Vec<&'static str> {
    let mut out = vec![];
    let inside = |t: f64| t >= t0 && t <= t1;
    if input.jumps.iter().any(|j| inside(j.t_after)) {
        out.push("a jump of the command");
    }
    let mut closes = false;
    let mut changes = false;
    for pair in input.knots.windows(2) {
        let ((ta, ua), (tb, ub)) = (pair[0], pair[1]);
        if tb < t0 || ta > t1 || ua == ub {
            continue;
        }
        changes = true;
        if ub <= 1e-9 && ua > ub {
            closes = true;
        }
    }
    if closes {
        out.push("the throttle closing onto the lock");
    } else if changes && out.is_empty() {
        out.push("a change of the command");
    }
    if input.chambers == Chambers::Reversed && t0 <= 0.05 {
        out.push("the valve switch at the start");
    }
    out
}

/// What the other traces say without the one that carries the misfit: the fit refitted
/// from its optimum with that trace left out (FIT.json `without_trace`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WithoutTrace {
    /// The trace left out: the one whose channel misfit is the largest.
    pub trace: String,
    /// Its worst channel, and that channel's RMSE over its noise level.
    pub channel: String,
    /// RMSE / noise of that channel in the joint fit.
    pub ratio: f64,
    /// Residual variance (noise units) of the other traces in the joint fit, and in the
    /// refit without the trace; both over the same residuals and degrees of freedom.
    pub others_residual_variance: f64,
    /// The refit's residual variance.
    pub residual_variance: f64,
    /// Parameters the left-out trace alone informs (all but [`HELD_SHARE`] of their
    /// information): held at the joint fit's values, since the others cannot determine
    /// them. A parameter the others inform only weakly stays free: the refit asks what
    /// they say, however loosely.
    pub held: Vec<String>,
    /// Parameters that move by more than [`MOVE_SE`] white-noise standard errors of the
    /// joint fit without the trace, largest move first: the pull of that trace beyond
    /// what its share of the noise explains.
    pub moved: Vec<Moved>,
}

/// One parameter's move when the misfit trace is left out.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Moved {
    /// The parameter.
    pub parameter: String,
    /// Its value in the joint fit.
    pub value: f64,
    /// Its value without the trace.
    pub without: f64,
    /// The move in the joint fit's white-noise standard errors (in the fit's own
    /// coordinate: logarithmic for a log-scaled parameter).
    pub z: f64,
}

/// A move that large is reported: beyond what the noise of a trace's share of the data
/// moves an estimate (a leave-one-out move of a consistent trace is well within one
/// white-noise standard error unless that trace dominates the parameter). The joint
/// fit's reported intervals may be wider (coloured residuals, the traces' disagreement):
/// the move is measured against the noise, since the question is whether this trace
/// pulls the rig beyond it.
pub const MOVE_SE: f64 = 2.0;

/// A parameter whose information lies in the left-out trace for more than this share is
/// held in the refit: the other traces' share (below 0.1 %) leaves it to the noise.
pub const HELD_SHARE: f64 = 0.999;

/// The refit without the trace whose channel misfit is largest, when some traces are
/// flagged and at least one other fits to the noise (`None` otherwise, or when the
/// refit fails). `misfit_warnings` are the per-trace quality warnings; `stderr` the
/// white-noise standard errors of θ, `leverage` each trace's share of each parameter's
/// information.
#[allow(clippy::too_many_arguments)]
pub(crate) fn without_worst_trace(
    setup: &Setup,
    theta: &DVector<f64>,
    r: &DVector<f64>,
    settings: &FitSettings,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
    misfit_warnings: &[Warning],
    stderr: &DVector<f64>,
    leverage: &[BTreeMap<String, f64>],
) -> Option<WithoutTrace> {
    let g = setup.traces.len();
    let flagged = |w: &&Warning| w.kind == WarningKind::ChannelMisfit;
    let (source, channel, ratio) = misfit_warnings
        .iter()
        .filter(flagged)
        .filter_map(|w| Some((w.trace.clone()?, w.channel.clone()?, w.value?)))
        .max_by(|a, b| a.2.total_cmp(&b.2))?;
    let clean = setup
        .traces
        .iter()
        .filter(|t| {
            !misfit_warnings
                .iter()
                .filter(flagged)
                .any(|w| w.trace.as_deref() == Some(t.source.as_str()))
        })
        .count();
    let k = setup.traces.iter().position(|t| t.source == source)?;
    if g < 2 || clean == 0 {
        return None;
    }
    let held: Vec<usize> = setup
        .free
        .iter()
        .enumerate()
        .filter(|(_, p)| {
            leverage
                .get(k)
                .and_then(|l| l.get(&p.name))
                .is_some_and(|&s| s >= HELD_SHARE)
        })
        .map(|(i, _)| i)
        .collect();
    let sub = setup.without_trace(k);
    let x0 = setup.theta_without_trace(theta, k);
    if x0.len() != sub.n_theta() {
        return None;
    }
    let mut ev = Evaluator::new(&sub, sims, progress);
    ev.template = x0.clone();
    ev.active.retain(|i| !held.contains(i));
    let n_active = ev.active.len();
    let run = solve(ev, &x0, settings.method, settings.max_iters).ok()?;
    if !run.cost.is_finite() {
        return None;
    }
    // The same residuals and degrees of freedom for both figures: the other traces' rows
    // less the coordinates the refit moves (the sensor offsets are eliminated in both).
    let n_offsets: usize = sub.traces.iter().map(|t| t.n_offsets()).sum();
    let dof = sub.m.saturating_sub(n_active + n_offsets).max(1) as f64;
    let own = &setup.traces[k];
    let others_sq: f64 = r
        .iter()
        .enumerate()
        .filter(|(i, _)| *i < own.offset || *i >= own.offset + own.len)
        .map(|(_, v)| v * v)
        .sum();
    let mut moved: Vec<Moved> = setup
        .free
        .iter()
        .enumerate()
        .filter(|(i, _)| !held.contains(i))
        .filter(|(i, _)| stderr[*i].is_finite() && stderr[*i] > 0.0)
        .filter_map(|(i, p)| {
            let (value, without) = (p.from_theta(theta[i]), p.from_theta(run.theta[i]));
            let z = (run.theta[i] - theta[i]) / stderr[i];
            (z.abs() > MOVE_SE).then(|| Moved {
                parameter: p.name.clone(),
                value,
                without,
                z,
            })
        })
        .collect();
    moved.sort_by(|a, b| b.z.abs().total_cmp(&a.z.abs()));
    Some(WithoutTrace {
        trace: source,
        channel,
        ratio,
        others_residual_variance: others_sq / dof,
        residual_variance: 2.0 * run.cost / dof,
        held: held.iter().map(|&i| setup.free[i].name.clone()).collect(),
        moved,
    })
}

impl WithoutTrace {
    /// The warning that reports it beside the misfit it explains.
    pub fn warning(&self, n_traces: usize) -> Warning {
        let moves = if self.moved.is_empty() {
            format!(
                "no parameter moves by more than {MOVE_SE} standard errors: the misfit \
                 does not pull the estimates"
            )
        } else {
            let list: Vec<String> = self
                .moved
                .iter()
                .map(|m| {
                    format!(
                        "{} {} → {} ({:+.1} se)",
                        m.parameter,
                        sig(m.value, 4),
                        sig(m.without, 4),
                        m.z
                    )
                })
                .collect();
            format!("it moves {}", list.join(", "))
        };
        let held = if self.held.is_empty() {
            String::new()
        } else {
            format!(
                " ({} held: only this trace informs {})",
                self.held.join(", "),
                if self.held.len() == 1 { "it" } else { "them" }
            )
        };
        Warning::new(
            WarningKind::WithoutTrace,
            format!(
                "without {} (its {} residuals are {:.2} times the noise, the largest misfit), \
                 the other {} traces fit to a residual variance of {} (they have {} in the \
                 joint fit){held}; {moves}. Leave the trace out or weight it down if the \
                 cause is in that run",
                self.trace,
                self.channel,
                self.ratio,
                n_traces - 1,
                sig(self.residual_variance, 4),
                sig(self.others_residual_variance, 4),
            ),
        )
        .trace(self.trace.clone())
        .channel(self.channel.clone())
        .value(self.residual_variance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::Trace;

    #[test]
    fn the_window_finds_a_burst_and_names_the_jump_inside_it() {
        // 2 s at 1 kHz; the command jumps from 0.2 to 0.6 at 1.0 s.
        let n = 2001;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let mut tr = Trace::new("run.csv", t.clone(), vec![0.02; n]);
        let u: Vec<Option<f64>> = t
            .iter()
            .map(|&x| Some(if x < 1.0 { 0.2 } else { 0.6 }))
            .collect();
        *tr.channel_slot_mut(crate::trace::Channel::Throttle)
            .unwrap() = Some(u);
        let td = TraceData::new(&tr, &[("position".into(), 1e-6)]).unwrap();
        let idx: Vec<usize> = (0..n).collect();
        // White-ish residuals of 1 σ, and 5 σ over 0.98–1.06 s.
        let d: Vec<f64> = t
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                if (0.98..1.06).contains(&x) {
                    5e-6 * s
                } else {
                    1e-6 * s
                }
            })
            .collect();
        let w = worst_window(&td, &idx, &d, 1e-6).unwrap();
        assert!(w.t0 <= 1.0 && w.t1 >= 1.0, "{w:?}");
        assert!(w.ratio > 2.0, "{w:?}");
        assert!(w.holds.contains(&"a jump of the command"), "{w:?}");
        assert!(w.describe().contains("a jump of the command"));
        // Too short a channel has no window.
        assert!(worst_window(&td, &idx[..10], &d[..10], 1e-6).is_none());
    }
}
