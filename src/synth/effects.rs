//! The effects of a real rig that the fitted model of SPEC §1 does not have, and the
//! pieces that let the unchanged simulator emulate them:
//!
//! - **spool lag**: the throttle spool follows its command `u_cmd` with a first-order
//!   lag, `tau du_s/dt = u_cmd - u_s`, `u_s(0) = u_cmd(0)`. For a piecewise-linear
//!   command the solution is exact in closed form ([`spool_lag`]); it is replayed to the
//!   plant as a `profile` law on knots dense enough that the chord error stays below
//!   [`LAG_TOL`]. The trace records the *command*, as a rig's data logger does.
//! - **sensor delay**: every sensor reports the plant `d` seconds late,
//!   `y_meas(t) = y(t - d)` (`y(0)` for `t < d`), and the controller's position triggers
//!   act on the delayed reading, so the stop fires late by up to `d`.
//! - **entrained air**: a pressure-dependent bulk modulus, see
//!   [`crate::model::EntrainedAir`].
//!
//! A law's position triggers make the command depend on the plant's motion. With a lag
//! or a delay the command is therefore found by causal iteration ([`realise_command`],
//! [`detect_fire`]): simulate under the command as known so far, find the first instant
//! at which the controller's reading passes an armed trigger, fire it there, repeat. Up
//! to that instant the plant saw exactly the command of the previous pass, so each pass
//! fixes one more trigger and the loop ends after one pass per fired trigger.

use crate::law::{Law, LawState, Schedule};
use crate::model::{State, V, Y};

/// Largest deviation of the replayed spool opening from the exact lagged opening.
pub const LAG_TOL: f64 = 1e-6;
/// Largest knot spacing of the replayed spool opening, s.
pub const LAG_H_MAX: f64 = 1e-3;

/// The opening of a spool that follows the piecewise-linear command `cmd` (knots
/// `(t, u)`, times non-decreasing, equal times a jump, held after the last) with the
/// first-order lag `tau du_s/dt = u_cmd - u_s`, starting at rest on the first knot.
///
/// On a command segment `u_cmd = a + b s` (`s` from the segment's start) the solution is
///
/// ```text
/// u_s(s) = a + b (s - tau) + C exp(-s / tau),    C = u_s(0) - a + b tau
/// ```
///
/// The returned knots sample it exactly; their spacing `h` keeps the chord error
/// `h^2 |u_s''| / 8 = h^2 |C| exp(-s/tau) / (8 tau^2)` below [`LAG_TOL`] (and `h` below
/// [`LAG_H_MAX`]) while the transient `|C| exp(-s/tau)` exceeds [`LAG_TOL`]; after that
/// the segment is linear to within the tolerance. `tau = 0` returns the command.
pub fn spool_lag(cmd: &[(f64, f64)], tau: f64) -> Vec<(f64, f64)> {
    if tau <= 0.0 || cmd.is_empty() {
        return cmd.to_vec();
    }
    let mut us = cmd[0].1;
    let mut out = vec![(cmd[0].0, us)];
    for w in cmd.windows(2) {
        let ((t0, a), (t1, b)) = (w[0], w[1]);
        let len = t1 - t0;
        if len <= 0.0 {
            // A jump of the command: the spool cannot follow it at once.
            continue;
        }
        let slope = (b - a) / len;
        let c = us - a + slope * tau;
        let value = |s: f64| a + slope * (s - tau) + c * (-s / tau).exp();
        let mut s = 0.0;
        loop {
            let amp = c.abs() * (-s / tau).exp();
            if amp <= LAG_TOL {
                break;
            }
            s += (tau * (8.0 * LAG_TOL / amp).sqrt()).min(LAG_H_MAX);
            if s >= len {
                break;
            }
            out.push((t0 + s, value(s).clamp(0.0, 1.0)));
        }
        us = value(len);
        out.push((t1, us.clamp(0.0, 1.0)));
    }
    out
}

/// The throttle command of a law as piecewise-linear knots up to `t_end`, given the
/// position triggers that have fired so far, and what is still armed after them.
#[derive(Debug, Clone, PartialEq)]
pub struct Command {
    /// Knots `(t, u)` from 0 to `t_end`; equal times are a jump.
    pub knots: Vec<(f64, f64)>,
    /// Position levels still armed after the last fire.
    pub armed: Vec<f64>,
    /// Since when they are armed, s.
    pub t_arm: f64,
    /// Direction of motion of the position triggers (`1` up, `-1` down).
    pub dir: f64,
}

impl Command {
    /// The command at `t` (right-continuous).
    pub fn at(&self, t: f64) -> f64 {
        Schedule::new(self.knots.clone()).eval(t).0
    }

    /// The command at each of `times`.
    pub fn sample(&self, times: &[f64]) -> Vec<f64> {
        let s = Schedule::new(self.knots.clone());
        times.iter().map(|&t| s.eval(t).0.clamp(0.0, 1.0)).collect()
    }
}

/// Runs a law's state machine (the controller) through time with its position triggers
/// fired at the given instants `fires` (`(t, measured y)`, in order) and no others.
pub fn realise_command(law: &Law, valve: i8, fires: &[(f64, f64)], t_end: f64) -> Command {
    let mut st = LawState::new(law, valve);
    let dir = st.direction();
    // A reading that passes no position level: time events fire time triggers only.
    let not_due = -dir * f64::INFINITY;
    let mut knots: Vec<(f64, f64)> = vec![];
    let mut push = |k: (f64, f64)| {
        if knots.last() != Some(&k) {
            knots.push(k);
        }
    };
    let mut t = 0.0;
    let mut t_arm = 0.0;
    let mut next_fire = 0;
    if st.fire_due(0.0, not_due) {
        t_arm = 0.0;
    }
    loop {
        while next_fire < fires.len() && fires[next_fire].0 <= t {
            if st.fire_due(t, fires[next_fire].1) {
                t_arm = t;
            }
            next_fire += 1;
        }
        let (u, slope) = st.u(t);
        push((t, u));
        if t >= t_end {
            break;
        }
        let mut next = st.next_time_event(t).min(t_end);
        if let Some(f) = fires.get(next_fire) {
            next = next.min(f.0);
        }
        // The opening reached on the current linear piece (the left value at `next`):
        // the schedule's own knot value unless the schedule jumps there.
        let left = (u + slope * (next - t)).clamp(0.0, 1.0);
        let at_next = st.u(next).0;
        push((
            next,
            if (left - at_next).abs() <= 1e-12 {
                at_next
            } else {
                left
            },
        ));
        t = next;
        if st.fire_due(t, not_due) {
            t_arm = t;
        }
    }
    Command {
        knots,
        armed: st.position_triggers().into_iter().map(|(_, l)| l).collect(),
        t_arm,
        dir,
    }
}

/// Cubic Hermite interpolation of the position from `(y, v)` at both ends of a step.
fn hermite(t0: f64, x0: &State, t1: f64, x1: &State, t: f64) -> f64 {
    let h = t1 - t0;
    let s = (t - t0) / h;
    let (s2, s3) = (s * s, s * s * s);
    (2.0 * s3 - 3.0 * s2 + 1.0) * x0[Y]
        + (s3 - 2.0 * s2 + s) * h * x0[V]
        + (-2.0 * s3 + 3.0 * s2) * x1[Y]
        + (s3 - s2) * h * x1[V]
}

/// The first instant `t` in `[cmd.t_arm, t_end]` at which the controller's delayed
/// reading `y(t - delay)` passes one of the armed levels, with that reading, from a
/// simulation sampled at `times` (sorted, from 0; dense enough that a cubic Hermite
/// through `(y, v)` is exact to well below a micrometre).
pub fn detect_fire(
    times: &[f64],
    states: &[State],
    cmd: &Command,
    delay: f64,
    t_end: f64,
) -> Option<(f64, f64)> {
    if cmd.armed.is_empty() || times.is_empty() {
        return None;
    }
    let g = |y: f64| {
        cmd.armed
            .iter()
            .map(|&l| cmd.dir * (y - l))
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let tau_arm = (cmd.t_arm - delay).max(0.0);
    let i0 = times.partition_point(|&t| t <= tau_arm).max(1) - 1;
    let y_at = |i: usize, t: f64| {
        if i + 1 < times.len() && times[i + 1] > times[i] {
            hermite(times[i], &states[i], times[i + 1], &states[i + 1], t)
        } else {
            states[i][Y]
        }
    };
    let y_arm = y_at(i0, tau_arm.clamp(times[i0], *times.last().unwrap()));
    if g(y_arm) >= 0.0 {
        return Some((cmd.t_arm, y_arm));
    }
    let mut lo = tau_arm;
    for i in i0..times.len() - 1 {
        let (ta, tb) = (times[i], times[i + 1]);
        if tb <= ta || tb <= lo {
            continue;
        }
        if g(states[i + 1][Y]) < 0.0 {
            lo = tb;
            continue;
        }
        // Bisection on the Hermite cubic, keeping g(hi) >= 0.
        let (mut a, mut b) = (lo.max(ta), tb);
        let mut y_b = states[i + 1][Y];
        for _ in 0..200 {
            let m = 0.5 * (a + b);
            if m <= a || m >= b {
                break;
            }
            let ym = hermite(ta, &states[i], tb, &states[i + 1], m);
            if g(ym) >= 0.0 {
                b = m;
                y_b = ym;
            } else {
                a = m;
            }
        }
        let t = b + delay;
        return (t <= t_end).then_some((t, y_b));
    }
    None
}

/// `x` rounded to the nearest multiple of `step` (`step = 0`: unchanged), computed as
/// `k / (1 / step)` when `1 / step` is a whole number so that decimal steps give short
/// decimal output (`1e-6` gives `0.020027`, not `0.020027000000000002`).
pub fn quantise(x: f64, step: f64) -> f64 {
    if step <= 0.0 {
        return x;
    }
    let k = (x / step).round();
    let inv = (1.0 / step).round();
    if inv >= 1.0 && (inv * step - 1.0).abs() < 1e-12 {
        k / inv
    } else {
        k * step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_gap(a: &[(f64, f64)], exact: impl Fn(f64) -> f64, t_end: f64) -> f64 {
        let s = Schedule::new(a.to_vec());
        (0..=20_000)
            .map(|i| {
                let t = t_end * i as f64 / 20_000.0;
                (s.eval(t).0 - exact(t)).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn spool_lag_is_the_exact_first_order_response() {
        let tau = 0.01;
        // A step to 0.8 at t = 0.1.
        let step = vec![(0.0, 0.0), (0.1, 0.0), (0.1, 0.8), (0.5, 0.8)];
        let lag = spool_lag(&step, tau);
        let exact = |t: f64| {
            if t < 0.1 {
                0.0
            } else {
                0.8 * (1.0 - (-(t - 0.1) / tau).exp())
            }
        };
        assert!(max_gap(&lag, exact, 0.5) < 2.0 * LAG_TOL);
        // A ramp: 0 -> 1 over 0.2 s, then held; the lag trails by tau on the ramp.
        let ramp = vec![(0.0, 0.0), (0.2, 1.0), (0.6, 1.0)];
        let lag = spool_lag(&ramp, tau);
        let b = 5.0;
        let on_ramp = |t: f64| b * (t - tau) + b * tau * (-t / tau).exp();
        let at_top = on_ramp(0.2);
        let exact = |t: f64| {
            if t <= 0.2 {
                on_ramp(t)
            } else {
                1.0 + (at_top - 1.0) * (-(t - 0.2) / tau).exp()
            }
        };
        assert!(max_gap(&lag, exact, 0.6) < 2.0 * LAG_TOL);
        // Knots where the transient lives, none once it has died out.
        assert!(lag.len() > 100 && lag.len() < 2000, "{} knots", lag.len());
    }

    #[test]
    fn spool_lag_reduces_to_the_command_as_tau_goes_to_zero() {
        let cmd = vec![
            (0.0, 0.0),
            (0.1, 0.6),
            (1.0, 0.6),
            (1.2, 0.1),
            (1.5, 0.1),
            (1.5, 0.0),
            (2.0, 0.0),
        ];
        assert_eq!(spool_lag(&cmd, 0.0), cmd);
        let command = Schedule::new(cmd.clone());
        let mut prev = f64::INFINITY;
        for tau in [1e-2, 1e-3, 1e-4, 1e-6] {
            let lag = Schedule::new(spool_lag(&cmd, tau));
            // Away from the jump at 1.5 s the gap is the ramp slope times tau.
            let gap = (0..=2000)
                .map(|i| i as f64 * 1e-3)
                .filter(|t| !(1.5..1.5 + 30.0 * tau).contains(t))
                .map(|t| (lag.eval(t).0 - command.eval(t).0).abs())
                .fold(0.0, f64::max);
            assert!(gap <= 6.0 * tau + 3.0 * LAG_TOL, "tau {tau}: gap {gap}");
            assert!(gap < prev);
            prev = gap;
        }
    }

    #[test]
    fn command_of_a_positioning_law_with_a_fire() {
        let law = crate::scenarios::s2_law();
        let none = realise_command(&law, 1, &[], 3.0);
        assert_eq!(
            none.knots,
            vec![(0.0, 0.0), (0.1, 0.75), (1.0, 0.75), (1.2, 0.1), (3.0, 0.1)]
        );
        assert_eq!(none.armed, vec![0.13 - 5e-5]);
        let fired = realise_command(&law, 1, &[(2.0, 0.13)], 3.0);
        assert_eq!(
            fired.knots,
            vec![
                (0.0, 0.0),
                (0.1, 0.75),
                (1.0, 0.75),
                (1.2, 0.1),
                (2.0, 0.1),
                (2.03, 0.0),
                (3.0, 0.0)
            ]
        );
        assert!(fired.armed.is_empty());
        // A fire during the ramp down closes from the opening of that instant.
        let early = realise_command(&law, 1, &[(1.1, 0.13)], 3.0);
        assert!((early.at(1.1) - 0.425).abs() < 1e-12);
        assert_eq!(early.at(1.2), 0.0);
    }

    #[test]
    fn detection_finds_the_crossing_and_applies_the_delay() {
        // y = 0.02 + 0.1 t sampled every 1 ms with v = 0.1.
        let times: Vec<f64> = (0..=1000).map(|i| i as f64 * 1e-3).collect();
        let states: Vec<State> = times
            .iter()
            .map(|&t| State::new(0.02 + 0.1 * t, 0.1, 0.0, 0.0, 0.0, 0.0))
            .collect();
        let cmd = Command {
            knots: vec![(0.0, 0.5)],
            armed: vec![0.05],
            t_arm: 0.0,
            dir: 1.0,
        };
        let (t, y) = detect_fire(&times, &states, &cmd, 0.0, 1.0).unwrap();
        assert!(
            (t - 0.3).abs() < 1e-12 && y >= 0.05 && y - 0.05 < 1e-13,
            "{t} {y}"
        );
        let (t, _) = detect_fire(&times, &states, &cmd, 0.002, 1.0).unwrap();
        assert!((t - 0.302).abs() < 1e-12, "{t}");
        // Armed after the level was passed: fires at once.
        let late = Command {
            t_arm: 0.5,
            ..cmd.clone()
        };
        let (t, y) = detect_fire(&times, &states, &late, 0.0, 1.0).unwrap();
        assert_eq!(t, 0.5);
        assert!((y - 0.07).abs() < 1e-12);
        // Never reached.
        let high = Command {
            armed: vec![0.5],
            ..cmd
        };
        assert!(detect_fire(&times, &states, &high, 0.0, 1.0).is_none());
    }

    #[test]
    fn quantiser_honours_the_step() {
        assert_eq!(quantise(0.020_027_4, 1e-6), 0.020027);
        assert_eq!(format!("{}", quantise(0.020_027_4, 1e-6)), "0.020027");
        assert_eq!(quantise(534_900.500_1, 1.0), 534_901.0);
        assert_eq!(quantise(0.3, 0.0), 0.3);
        let q = 0.5 / (1u64 << 19) as f64;
        for x in [0.0, 0.1234567, 0.4999, 1e-7] {
            let v = quantise(x, q);
            assert!((v / q - (v / q).round()).abs() == 0.0 && (v - x).abs() <= 0.5 * q);
        }
    }
}
