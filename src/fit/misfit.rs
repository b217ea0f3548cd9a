//! Where a trace's misfit sits: the window of a channel's residuals with the largest
//! mean square, and what the trace does there (a jump of the command, a change of it,
//! the throttle closing onto the lock, the valve switch at the start), so that a
//! misfit warning names the trace, the channel, the time window and its cause instead
//! of only a ratio over the whole run.
//!
//! The window is a tenth of the trace (at least 20 samples): short enough to point at
//! one event of a run, long enough that noise alone does not choose it (its mean square
//! over 20+ samples of white noise stays within a factor of about 2 of σ²).

use super::problem::TraceData;
use super::replay::ReplayInput;
use crate::model::Chambers;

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
