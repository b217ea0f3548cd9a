//! The metrics of one nonlinear simulation of a law (settle time, final error, lock,
//! pressure extremes, valve speed) that the constraints and the objective are made of.
//!
//! Everything the optimiser, the baseline search and the acceptance tests judge a law
//! by is computed here, from one function ([`evaluate`]), so that the design loop, the
//! report and the tests cannot disagree about what "settled" or "locked" means.

use super::target::{Target, LOCK_MARGIN, LOCK_SPEED, OUTPUT_RATE_HZ};
use crate::error::SimError;
use crate::law::Law;
use crate::model::{State, PH1, PH2, V, Y};
use crate::params::Rig;
use crate::simulate::{simulate, EventKind, SimOptions, SimResult};

/// One linear ramp of the opening: from `u0` at `t0` to `u1` at `t1`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Ramp {
    /// Start time, s.
    pub t0: f64,
    /// Opening at the start.
    pub u0: f64,
    /// End time, s.
    pub t1: f64,
    /// Target opening.
    pub u1: f64,
}

impl Ramp {
    /// The opening this ramp commands at `t`.
    pub fn at(&self, t: f64) -> f64 {
        if t >= self.t1 {
            self.u1
        } else if t <= self.t0 {
            self.u0
        } else {
            self.u0 + (self.u1 - self.u0) * (t - self.t0) / (self.t1 - self.t0)
        }
    }

    /// How much faster than the valve this ramp is, s: `|du| t_c - duration` (`<= 0`
    /// when the valve can follow).
    pub fn valve_excess(&self, t_c: f64) -> f64 {
        (self.u1 - self.u0).abs() * t_c - (self.t1 - self.t0)
    }
}

/// The opening as it ran: the ramps started by the triggers at their firing times. A
/// ramp interrupted by the next trigger keeps its rate, so checking each ramp's rate
/// checks the whole opening history.
pub fn opening_history(law: &Law, result: &SimResult) -> Vec<Ramp> {
    let mut ramps = vec![];
    let mut cur = Ramp {
        t0: 0.0,
        u0: 0.0,
        t1: 0.0,
        u1: 0.0,
    };
    let mut push = |cur: &mut Ramp, t: f64, u: f64, dur: f64| {
        let u_now = cur.at(t);
        *cur = Ramp {
            t0: t,
            u0: u_now,
            t1: t + dur,
            u1: u,
        };
        ramps.push(*cur);
    };
    match law {
        Law::Sequence { steps, .. } => {
            let fired = result.events.iter().filter(|e| e.kind == EventKind::Step);
            for (step, ev) in steps.iter().zip(fired) {
                push(&mut cur, ev.t, step.u, step.ramp);
            }
        }
        Law::Positioning(p) => {
            let t_stop = result.t_stop;
            let before = |t: f64| t_stop.is_none_or(|s| t < s);
            push(&mut cur, 0.0, p.u_p, p.t_a);
            if before(p.t_r) {
                push(&mut cur, p.t_r, p.u_f, p.t_f - p.t_r);
            }
            if let Some(s) = t_stop {
                push(&mut cur, s, 0.0, p.t_c);
            }
        }
        Law::Speed { u_p, t_a } => push(&mut cur, 0.0, *u_p, *t_a),
        Law::Profile { knots, stop } => {
            // Knots as ramps (only for the valve check and the final opening).
            for w in knots.windows(2) {
                if result.t_stop.is_some_and(|s| w[0].0 >= s) {
                    break;
                }
                let seg = Ramp {
                    t0: w[0].0,
                    u0: w[0].1,
                    t1: w[1].0,
                    u1: w[1].1,
                };
                cur = seg;
                push(&mut cur, seg.t0, seg.u1, seg.t1 - seg.t0);
            }
            if let (Some(s), Some(st)) = (result.t_stop, stop) {
                push(&mut cur, s, 0.0, st.t_c);
            }
        }
    }
    ramps
}

/// What one simulation of a law says about the design's constraints and objective.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Settle time, s (see [`settle_time`]); `None` when the load is outside the band
    /// at the horizon.
    pub settle_time: Option<f64>,
    /// Final error `y(horizon) - y_op`, m.
    pub final_error: f64,
    /// Speed at the horizon, m/s.
    pub final_speed: f64,
    /// Opening at the horizon.
    pub final_opening: f64,
    /// Throttle closed and `|v| <= LOCK_SPEED` at the horizon.
    pub locked: bool,
    /// Lowest hydraulic pressure of the run (either chamber), Pa.
    pub p_h_min: f64,
    /// Highest hydraulic pressure of the run, Pa.
    pub p_h_max: f64,
    /// Smooth lower bound of `p_h_min` (see [`soft_extreme`]), Pa: what the optimiser
    /// constrains.
    pub p_h_min_smooth: f64,
    /// Smooth upper bound of `p_h_max`, Pa.
    pub p_h_max_smooth: f64,
    /// When the close started (the last step, or the sensor stop), s.
    pub t_close: Option<f64>,
    /// Opening when the close started.
    pub u_at_close: f64,
    /// When the throttle reached zero, s.
    pub t_closed: Option<f64>,
    /// Largest `|du| t_c - duration` of the opening's ramps, s (`<= 0`: the valve can
    /// follow the law).
    pub valve_excess: f64,
    /// Time from the end of the ramp before the close to the start of the close, s
    /// (negative: the close interrupted that ramp). `None` without a close.
    pub close_gap: Option<f64>,
    /// Largest excursion of the sampled (sensor) position beyond `y_op` in the direction
    /// of motion, m (0: never past the target).
    pub overshoot: f64,
    /// The hold after the lock, when the design asks for one (`design --hold`) and the
    /// throttle closed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hold: Option<HoldMetrics>,
}

/// How the load held the band after the lock (`design --hold T`): the lock is the
/// instant the throttle is shut (`t_closed`); the run is simulated to `T` past the
/// horizon, so the window `[t_closed, t_closed + T]` is always inside it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HoldMetrics {
    /// Position error at the lock, m.
    pub lock_error: f64,
    /// Position error `T` after the lock, m.
    pub end_error: f64,
    /// Time from the lock until the load first leaves `±tol`, s; when it does not leave
    /// the band within the simulated run, the run's span after the lock plus the time the
    /// steady creep needs to cross what is left of the band (see `extrapolated`).
    pub held: f64,
    /// Whether `held` goes beyond the simulated run (the load was still in the band at
    /// its end).
    pub extrapolated: bool,
    /// The creep speed the simulation shows: the slope of the position from
    /// `LOCK_MARGIN` after the lock to the end of the run, m/s.
    pub creep: f64,
}

impl Metrics {
    /// The lowest and highest position errors the band must hold: the final error, and
    /// with a hold also the errors at the lock and `T` after it. The creep is monotone,
    /// so these ends bound the whole window.
    pub fn band_errors(&self) -> (f64, f64) {
        match self.hold {
            None => (self.final_error, self.final_error),
            Some(h) => {
                let e = [self.final_error, h.lock_error, h.end_error];
                (
                    e.iter().copied().fold(f64::INFINITY, f64::min),
                    e.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                )
            }
        }
    }

    /// The error the design's margin term centres in the band: the final error, and with
    /// a hold the middle of the window's errors, so a creeping stop is pre-biased by half
    /// its creep (docs/design.md, "Holding a leaky lock").
    pub fn centre_error(&self) -> f64 {
        let (lo, hi) = self.band_errors();
        0.5 * (lo + hi)
    }
}

impl Metrics {
    /// Metrics of a run whose simulation failed: nothing settled, nothing locked,
    /// numbers not available (NaN, `null` in JSON).
    pub fn failed() -> Metrics {
        Metrics {
            settle_time: None,
            final_error: f64::NAN,
            final_speed: f64::NAN,
            final_opening: f64::NAN,
            locked: false,
            p_h_min: f64::NAN,
            p_h_max: f64::NAN,
            p_h_min_smooth: f64::NAN,
            p_h_max_smooth: f64::NAN,
            t_close: None,
            u_at_close: f64::NAN,
            t_closed: None,
            valve_excess: f64::NAN,
            close_gap: None,
            overshoot: f64::NAN,
            hold: None,
        }
    }
}

/// Settle time of a run: the earliest instant `t_s` such that `|y(t) - y_op| <= tol`
/// for every `t` in `[t_s, T]`, `T` the last output time (the horizon).
///
/// `y(t)` is the piecewise-cubic Hermite interpolant of the simulated positions *and
/// velocities* at the output samples (1 kHz), so the interpolant is C¹, accurate to
/// fourth order, and catches excursions of the oil-column ringing between samples
/// (each interval's cubic is checked at its stationary points). The instant is found by
/// bisection on the last interval that leaves the band, so it varies continuously with
/// the design — finite differences of it are meaningful. `None` when `y(T)` itself is
/// outside the band; `Some(t_0)` when the run never leaves the band.
pub fn settle_time(t: &[f64], x: &[State], y_op: f64, tol: f64) -> Option<f64> {
    let n = t.len().min(x.len());
    if n == 0 || (x[n - 1][Y] - y_op).abs() > tol {
        return None;
    }
    let outside = |y: f64| (y - y_op).abs() > tol;
    for k in (0..n - 1).rev() {
        let h = t[k + 1] - t[k];
        if h <= 0.0 {
            continue;
        }
        let c = Hermite::new(x[k][Y], x[k][V] * h, x[k + 1][Y], x[k + 1][V] * h);
        // Candidates: interval ends and stationary points, sorted in s.
        let mut cand = vec![0.0];
        cand.extend(c.stationary());
        cand.push(1.0);
        let last_out = cand.iter().rposition(|&s| outside(c.eval(s)));
        let Some(j) = last_out else { continue };
        if j + 1 == cand.len() {
            // The right end is outside: only possible for the final sample, excluded.
            return Some(t[k + 1]);
        }
        let (mut a, mut b) = (cand[j], cand[j + 1]);
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if outside(c.eval(m)) {
                a = m;
            } else {
                b = m;
            }
        }
        return Some(t[k] + b * h);
    }
    Some(t[0])
}

/// A cubic Hermite segment on `s` in `[0, 1]` with end values and scaled slopes.
struct Hermite {
    y0: f64,
    m0: f64,
    y1: f64,
    m1: f64,
}

impl Hermite {
    fn new(y0: f64, m0: f64, y1: f64, m1: f64) -> Hermite {
        Hermite { y0, m0, y1, m1 }
    }

    fn eval(&self, s: f64) -> f64 {
        let s2 = s * s;
        let s3 = s2 * s;
        (2.0 * s3 - 3.0 * s2 + 1.0) * self.y0
            + (s3 - 2.0 * s2 + s) * self.m0
            + (-2.0 * s3 + 3.0 * s2) * self.y1
            + (s3 - s2) * self.m1
    }

    /// Roots of the derivative inside `(0, 1)`, ascending.
    fn stationary(&self) -> Vec<f64> {
        let a = 6.0 * self.y0 + 3.0 * self.m0 - 6.0 * self.y1 + 3.0 * self.m1;
        let b = -6.0 * self.y0 - 4.0 * self.m0 + 6.0 * self.y1 - 2.0 * self.m1;
        let c = self.m0;
        let mut r = vec![];
        let scale = a.abs().max(b.abs()).max(c.abs());
        if scale == 0.0 {
            return r;
        }
        if a.abs() <= 1e-12 * scale {
            if b != 0.0 {
                r.push(-c / b);
            }
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc >= 0.0 {
                let sq = disc.sqrt();
                let q = -0.5 * (b + b.signum() * sq);
                if q != 0.0 {
                    r.push(q / a);
                    r.push(c / q);
                } else {
                    r.push(-b / (2.0 * a));
                }
            }
        }
        r.retain(|s| *s > 0.0 && *s < 1.0);
        r.sort_by(f64::total_cmp);
        r
    }
}

/// Extreme of a sampled signal, refined by the parabola through the extreme sample and
/// its neighbours (continuous in the design, and closer to the true peak of the ringing
/// than the sample).
fn refined_extreme(values: &[f64], max: bool) -> f64 {
    let sign = if max { 1.0 } else { -1.0 };
    let mut k = 0;
    for (i, v) in values.iter().enumerate() {
        if sign * v > sign * values[k] {
            k = i;
        }
    }
    let f = values[k];
    if k == 0 || k + 1 >= values.len() {
        return f;
    }
    let (a, c) = (values[k - 1], values[k + 1]);
    let curv = a - 2.0 * f + c;
    if sign * curv < 0.0 {
        let peak = f - (c - a) * (c - a) / (8.0 * curv);
        if sign * (peak - f) >= 0.0 {
            return peak;
        }
    }
    f
}

/// Scale of the soft extremes, Pa: samples more than a few of these above the minimum
/// do not count.
pub const SOFT_EXTREME_SCALE: f64 = 1.0e3;

/// Kreisselmeier–Steinhauser aggregate of the samples: `-s ln Σ exp(-(p_k)/s)` for the
/// minimum (`max = false`), the mirror image for the maximum; `s` =
/// [`SOFT_EXTREME_SCALE`].
///
/// Why: the minimum over a run is the minimum over many troughs of the oil-column
/// ringing; which trough is lowest switches as the design changes, and the sampled
/// minimum wobbles with the trough's phase against the 1 kHz grid, so finite
/// differences of it are noise. The aggregate over *fixed* sample times is a smooth
/// function of the design, always on the safe side of the sampled extreme (by at most
/// `s ln(n)`, in practice `s ln` of the number of troughs near the extreme), and is what
/// the optimiser constrains; the hard check uses the refined extreme.
pub fn soft_extreme(values: &[f64], max: bool) -> f64 {
    let sign = if max { 1.0 } else { -1.0 };
    let s = SOFT_EXTREME_SCALE;
    let m = values
        .iter()
        .map(|v| sign * v)
        .fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return sign * m;
    }
    let sum: f64 = values.iter().map(|v| ((sign * v - m) / s).exp()).sum();
    sign * (m + s * sum.ln())
}

/// Metrics of a finished simulation of `law` for `target`.
pub fn metrics(law: &Law, result: &SimResult, target: &Target) -> Metrics {
    let s = &result.samples;
    let last = result.final_state;
    let final_error = last[Y] - target.y_op;
    let ramps = opening_history(law, result);
    let t_end = s.t.last().copied().unwrap_or(target.horizon);
    let final_opening = ramps.last().map(|r| r.at(t_end)).unwrap_or(0.0);
    // The close is the last ramp to zero, if the law ended with one.
    let close = ramps.last().filter(|r| r.u1 == 0.0 && r.t0 > 0.0).copied();
    let t_close = close.map(|r| r.t0);
    let close_gap = match (close, ramps.len()) {
        (Some(c), n) if n >= 2 => Some(c.t0 - ramps[n - 2].t1),
        _ => None,
    };
    let t_closed = close.map(|r| r.t1);
    let valve_excess = if target.t_c > 0.0 {
        ramps
            .iter()
            .map(|r| r.valve_excess(target.t_c))
            .fold(f64::NEG_INFINITY, f64::max)
    } else {
        ramps
            .iter()
            .map(|r| if r.t1 == r.t0 { 0.0 } else { -(r.t1 - r.t0) })
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let lows: Vec<f64> = s.x.iter().map(|x| x[PH1].min(x[PH2])).collect();
    let highs: Vec<f64> = s.x.iter().map(|x| x[PH1].max(x[PH2])).collect();
    let (p_h_min, p_h_max, p_h_min_smooth, p_h_max_smooth) = if lows.is_empty() {
        let (a, b) = (last[PH1].min(last[PH2]), last[PH1].max(last[PH2]));
        (a, b, a, b)
    } else {
        (
            refined_extreme(&lows, false),
            refined_extreme(&highs, true),
            soft_extreme(&lows, false),
            soft_extreme(&highs, true),
        )
    };
    let locked =
        final_opening == 0.0 && t_closed.is_some_and(|t| t <= t_end) && last[V].abs() <= LOCK_SPEED;
    Metrics {
        settle_time: settle_time(&s.t, &s.x, target.y_op, target.tol),
        final_error,
        final_speed: last[V],
        final_opening,
        locked,
        p_h_min,
        p_h_max,
        p_h_min_smooth,
        p_h_max_smooth,
        t_close,
        u_at_close: close.map(|r| r.u0).unwrap_or(final_opening),
        t_closed,
        valve_excess: if valve_excess.is_finite() {
            valve_excess
        } else {
            0.0
        },
        close_gap,
        overshoot: overshoot(&s.x, target),
        hold: None,
    }
}

/// Position error at `t` on the samples (linear between them), m.
fn error_at(t: &[f64], x: &[State], at: f64, y_op: f64) -> f64 {
    let k = t.partition_point(|&s| s <= at);
    if k == 0 {
        return x[0][Y] - y_op;
    }
    if k >= t.len() {
        return x[t.len() - 1][Y] - y_op;
    }
    let (t0, t1) = (t[k - 1], t[k]);
    let w = if t1 > t0 { (at - t0) / (t1 - t0) } else { 0.0 };
    x[k - 1][Y] + w * (x[k][Y] - x[k - 1][Y]) - y_op
}

/// The hold metrics of a run simulated `hold` past the horizon (see [`HoldMetrics`]);
/// `None` when the throttle never closed. `rate` is the derived steady creep
/// ([`super::creep::creep_rate`]), for the extrapolation past the run's end.
pub fn hold_metrics(
    result: &SimResult,
    t_closed: Option<f64>,
    target: &Target,
    hold: f64,
    rate: f64,
) -> Option<HoldMetrics> {
    let tc = t_closed?;
    let s = &result.samples;
    let (t, x) = (&s.t, &s.x);
    let n = t.len().min(x.len());
    if n < 2 {
        return None;
    }
    let (t, x) = (&t[..n], &x[..n]);
    let (y_op, tol) = (target.y_op, target.tol);
    let lock_error = error_at(t, x, tc, y_op);
    let end_error = error_at(t, x, tc + hold, y_op);
    let t_end = t[n - 1];
    let k0 = t.partition_point(|&s| s <= tc);
    let exit = if lock_error.abs() > tol {
        Some(tc)
    } else {
        (k0..n).find(|&k| (x[k][Y] - y_op).abs() > tol).map(|k| {
            // Linear between the last sample inside and the first outside.
            let (ya, yb) = (x[k - 1][Y] - y_op, x[k][Y] - y_op);
            let edge = tol * yb.signum();
            let w = if yb != ya {
                (edge - ya) / (yb - ya)
            } else {
                0.0
            };
            t[k - 1] + w.clamp(0.0, 1.0) * (t[k] - t[k - 1])
        })
    };
    let from = tc + LOCK_MARGIN;
    let creep = if t_end > from + 1e-3 {
        (x[n - 1][Y] - y_op - error_at(t, x, from, y_op)) / (t_end - from)
    } else {
        0.0
    };
    let (held, extrapolated) = match exit {
        Some(te) => (te - tc, false),
        None => {
            let e = x[n - 1][Y] - y_op;
            let left = if rate > 0.0 {
                (tol - e) / rate
            } else if rate < 0.0 {
                (tol + e) / -rate
            } else {
                f64::INFINITY
            };
            (t_end - tc + left.max(0.0), true)
        }
    };
    Some(HoldMetrics {
        lock_error,
        end_error,
        held,
        extrapolated,
        creep,
    })
}

/// Largest `dir (y - y_op)` over the samples, at least 0.
pub fn overshoot(x: &[State], target: &Target) -> f64 {
    x.iter()
        .map(|x| target.dir() * (x[Y] - target.y_op))
        .fold(0.0, f64::max)
}

/// Simulates `law` on `rig` for `target` (output at [`OUTPUT_RATE_HZ`] to the horizon)
/// and computes its metrics.
pub fn evaluate(
    rig: &Rig,
    law: &Law,
    target: &Target,
    opts: &SimOptions,
) -> Result<(Metrics, SimResult), SimError> {
    let r = simulate(rig, law, target.start(), &target.times(), opts)?;
    Ok((metrics(law, &r, target), r))
}

/// [`evaluate`] with a hold of `hold` s after the lock (`None`: none, the same run as
/// [`evaluate`]): the run goes on `hold` past the horizon at the same output rate; the
/// metrics of the horizon are those of the run cut there, and [`Metrics::hold`] says how
/// the load held. The result returned is the whole run.
pub fn evaluate_held(
    rig: &Rig,
    law: &Law,
    target: &Target,
    hold: Option<f64>,
    opts: &SimOptions,
) -> Result<(Metrics, SimResult), SimError> {
    let Some(hold) = hold.filter(|h| *h > 0.0) else {
        return evaluate(rig, law, target, opts);
    };
    let mut times = target.times();
    let n_h = times.len();
    let h0 = times[n_h - 1];
    let rate = OUTPUT_RATE_HZ;
    let extra = (hold * rate).ceil() as usize;
    times.extend((1..=extra).map(|k| h0 + k as f64 / rate));
    let r = simulate(rig, law, target.start(), &times, opts)?;
    let head = SimResult {
        samples: crate::simulate::Samples {
            t: r.samples.t[..n_h].to_vec(),
            u: r.samples.u[..n_h.min(r.samples.u.len())].to_vec(),
            x: r.samples.x[..n_h].to_vec(),
        },
        stats: r.stats,
        t_stop: r.t_stop.filter(|t| *t <= h0),
        final_state: r.samples.x[n_h - 1],
        events: r.events.iter().filter(|e| e.t <= h0).cloned().collect(),
    };
    let mut m = metrics(law, &head, target);
    let creep = super::creep::creep_rate(rig, target.valve);
    m.hold = hold_metrics(&r, m.t_closed, target, hold, creep);
    Ok((m, r))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(ts: &[f64], f: impl Fn(f64) -> (f64, f64)) -> Vec<State> {
        ts.iter()
            .map(|&t| {
                let (y, v) = f(t);
                State::new(y, v, 0.0, 0.0, 0.0, 0.0)
            })
            .collect()
    }

    #[test]
    fn settle_time_of_a_ramp_is_the_band_entry() {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
        // y = min(t, 0.5) approached linearly: enters y_op - tol = 0.49 at t = 0.49.
        let x = line(&t, |t| if t < 0.5 { (t, 1.0) } else { (0.5, 0.0) });
        let ts = settle_time(&t, &x, 0.5, 0.01).unwrap();
        assert!((ts - 0.49).abs() < 1e-9, "{ts}");
        assert_eq!(settle_time(&t, &x, 0.8, 0.01), None);
    }

    #[test]
    fn settle_time_catches_excursions_between_samples() {
        // y = 0.02 sin(2 pi 5 t) e^{-t}: peaks between samples of 0.03 s spacing.
        let t: Vec<f64> = (0..=200).map(|k| k as f64 * 0.03).collect();
        let w = 2.0 * std::f64::consts::PI * 5.0;
        let x = line(&t, |t| {
            let e = (-t).exp();
            (
                0.02 * (w * t).sin() * e,
                0.02 * e * (w * (w * t).cos() - (w * t).sin()),
            )
        });
        let ts = settle_time(&t, &x, 0.0, 0.005).unwrap();
        // Envelope 0.02 e^{-t} = 0.005 at t = ln 4 = 1.386; the last peak above the band
        // lies shortly before.
        assert!(ts > 1.1 && ts < 1.45, "{ts}");
    }
}
