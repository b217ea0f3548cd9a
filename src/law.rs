//! Throttle laws (docs/model.md): their description ([`Law`]) and the run-time state machine
//! ([`LawState`]) that the simulation drives through time and position events.
//!
//! Every law is a piecewise-linear opening schedule plus triggers. The schedule's knots
//! are the law's kinks: the simulation ends a step on each. Triggers are either times or
//! positions; when one fires, the schedule is replaced by a ramp from the opening at
//! that instant, so the opening never jumps unless a ramp time of zero asks for it.

use crate::error::InputError;

/// A trigger of a law step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Trigger {
    /// Fires at this time from the start, s.
    AtTime(f64),
    /// Fires when the position passes this level in the direction of motion, m.
    AtPosition(f64),
}

/// One step of a `sequence` law.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SeqStep {
    /// What starts the step.
    pub trigger: Trigger,
    /// Target relative opening.
    pub u: f64,
    /// Time the opening takes to reach `u` from its value at the trigger, s.
    pub ramp: f64,
}

impl SeqStep {
    /// The step's keys of a `[[law.step]]` table, in file order: the trigger (`at_t` or
    /// `at_y`), `u`, `ramp`.
    pub fn params(&self) -> [(&'static str, f64); 3] {
        let trigger = match self.trigger {
            Trigger::AtTime(t) => ("at_t", t),
            Trigger::AtPosition(y) => ("at_y", y),
        };
        [trigger, ("u", self.u), ("ramp", self.ramp)]
    }
}

/// The sensor stop of a `positioning` or `profile` law: when it fires, the throttle
/// closes linearly to 0 over `t_c`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StopTrigger {
    /// Position level that fires the stop in the direction of motion, m.
    pub level: f64,
    /// Closing time, s.
    pub t_c: f64,
}

/// The parameters of a `positioning` law (docs/model.md, "Throttle laws"): a struct of
/// its own so that code reads `p.t_r` instead of spelling out all eight fields, and a
/// variant can be built from another (`Positioning { y_op, ..p }`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Positioning {
    /// Programmed opening of the fast phase.
    pub u_p: f64,
    /// Opening ramp time, s.
    pub t_a: f64,
    /// Start of the ramp down, s.
    pub t_r: f64,
    /// Creep opening.
    pub u_f: f64,
    /// End of the ramp down, s.
    pub t_f: f64,
    /// Target position, m.
    pub y_op: f64,
    /// Half width of the stop band, m.
    pub tol: f64,
    /// Closing time, s.
    pub t_c: f64,
}

/// A throttle law as described in an experiment file.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum Law {
    /// Eq. 3: ramp to `u_p` over `t_a`, then hold.
    Speed {
        /// Programmed opening.
        u_p: f64,
        /// Ramp time, s.
        t_a: f64,
    },
    /// Eq. 7 with the sensor stop.
    Positioning(Positioning),
    /// Piecewise-linear knots, held after the last, with an optional stop.
    Profile {
        /// Knots `(time, opening)`, times non-decreasing.
        knots: Vec<(f64, f64)>,
        /// Optional stop trigger.
        stop: Option<StopTrigger>,
    },
    /// Steps fired in order by time or position triggers.
    Sequence {
        /// The steps.
        steps: Vec<SeqStep>,
        /// Full-stroke time of the valve, for the speed check (optional).
        t_c: Option<f64>,
    },
}

impl Law {
    /// The law's kind name as in experiment files.
    pub fn kind(&self) -> &'static str {
        match self {
            Law::Speed { .. } => "speed",
            Law::Positioning(_) => "positioning",
            Law::Profile { .. } => "profile",
            Law::Sequence { .. } => "sequence",
        }
    }

    /// The law's scalar parameters by their experiment-file names (docs/model.md), in file
    /// order. A profile's knots and a sequence's steps are not scalars: see the variants
    /// (and [`SeqStep::params`]). Every writer of a law (the experiment TOML, the trace
    /// metadata, the design report) spells it out from this one list.
    pub fn params(&self) -> Vec<(&'static str, f64)> {
        match self {
            Law::Speed { u_p, t_a } => vec![("u_p", *u_p), ("t_a", *t_a)],
            Law::Positioning(p) => vec![
                ("u_p", p.u_p),
                ("t_a", p.t_a),
                ("t_r", p.t_r),
                ("u_f", p.u_f),
                ("t_f", p.t_f),
                ("y_op", p.y_op),
                ("tol", p.tol),
                ("t_c", p.t_c),
            ],
            Law::Profile { stop, .. } => stop
                .iter()
                .flat_map(|s| [("y_trigger", s.level), ("t_c", s.t_c)])
                .collect(),
            Law::Sequence { t_c, .. } => t_c.iter().map(|t| ("t_c", *t)).collect(),
        }
    }

    /// Checks the law's own rules (docs/model.md), naming the offending key.
    pub fn validate(&self) -> Result<(), InputError> {
        let unit = |name: &str, u: f64| -> Result<(), InputError> {
            if !(0.0..=1.0).contains(&u) || !u.is_finite() {
                Err(InputError::new(format!(
                    "law: '{name}' = {u} must lie in [0, 1]"
                )))
            } else {
                Ok(())
            }
        };
        let nonneg = |name: &str, v: f64| -> Result<(), InputError> {
            if !(v >= 0.0 && v.is_finite()) {
                Err(InputError::new(format!(
                    "law: '{name}' = {v} must be a finite number >= 0"
                )))
            } else {
                Ok(())
            }
        };
        match self {
            Law::Speed { u_p, t_a } => {
                unit("u_p", *u_p)?;
                if !(*t_a > 0.0 && t_a.is_finite()) {
                    return Err(InputError::new(format!("law: 't_a' = {t_a} must be > 0")));
                }
            }
            Law::Positioning(p) => {
                unit("u_p", p.u_p)?;
                unit("u_f", p.u_f)?;
                nonneg("tol", p.tol)?;
                nonneg("t_c", p.t_c)?;
                if !p.y_op.is_finite() {
                    return Err(InputError::new("law: 'y_op' must be finite"));
                }
                if !(0.0 < p.t_a && p.t_a <= p.t_r && p.t_r <= p.t_f && p.t_f.is_finite()) {
                    return Err(InputError::new(format!(
                        "law: need 0 < t_a <= t_r <= t_f, got t_a = {}, t_r = {}, t_f = {}",
                        p.t_a, p.t_r, p.t_f
                    )));
                }
            }
            Law::Profile { knots, stop } => {
                if knots.is_empty() {
                    return Err(InputError::new("law: the profile has no knots"));
                }
                for (i, &(t, u)) in knots.iter().enumerate() {
                    if !t.is_finite() || t < 0.0 {
                        return Err(InputError::new(format!(
                            "law: profile knot {}: time {t} must be finite and >= 0",
                            i + 1
                        )));
                    }
                    unit(&format!("throttle_u of knot {}", i + 1), u)?;
                    if i > 0 && t < knots[i - 1].0 {
                        return Err(InputError::new(format!(
                            "law: profile knot {}: time {t} goes backwards (previous {})",
                            i + 1,
                            knots[i - 1].0
                        )));
                    }
                }
                if let Some(s) = stop {
                    nonneg("t_c", s.t_c)?;
                    if !s.level.is_finite() {
                        return Err(InputError::new("law: stop trigger position must be finite"));
                    }
                }
            }
            Law::Sequence { steps, t_c } => {
                if steps.is_empty() {
                    return Err(InputError::new(
                        "law: a sequence needs at least one [[law.step]]",
                    ));
                }
                for (i, s) in steps.iter().enumerate() {
                    let n = i + 1;
                    unit(&format!("step {n}: u"), s.u)?;
                    nonneg(&format!("step {n}: ramp"), s.ramp)?;
                    match s.trigger {
                        Trigger::AtTime(t) => nonneg(&format!("step {n}: at_t"), t)?,
                        Trigger::AtPosition(y) if !y.is_finite() => {
                            return Err(InputError::new(format!(
                                "law: step {n}: at_y must be finite"
                            )))
                        }
                        _ => {}
                    }
                }
                if let Some(t) = t_c {
                    nonneg("t_c", *t)?;
                }
            }
        }
        Ok(())
    }

    /// Ramps faster than the throttle can move (`|du|` in less than `|du| t_c`).
    pub fn speed_warnings(&self) -> Vec<String> {
        let (t_c, ramps): (f64, Vec<(f64, f64, String)>) = match self {
            Law::Positioning(p) => (
                p.t_c,
                vec![
                    (p.u_p, p.t_a, "opening ramp".into()),
                    ((p.u_p - p.u_f).abs(), p.t_f - p.t_r, "ramp down".into()),
                ],
            ),
            Law::Profile {
                knots,
                stop: Some(s),
            } => (
                s.t_c,
                knots
                    .windows(2)
                    .enumerate()
                    .map(|(i, w)| {
                        (
                            (w[1].1 - w[0].1).abs(),
                            w[1].0 - w[0].0,
                            format!("profile segment {}", i + 1),
                        )
                    })
                    .collect(),
            ),
            Law::Sequence {
                steps,
                t_c: Some(t_c),
            } => {
                let mut prev = 0.0;
                let mut v = vec![];
                for (i, s) in steps.iter().enumerate() {
                    v.push(((s.u - prev).abs(), s.ramp, format!("step {}", i + 1)));
                    prev = s.u;
                }
                (*t_c, v)
            }
            _ => return vec![],
        };
        ramps
            .into_iter()
            .filter(|(du, dt, _)| *du > 1e-12 && *dt < du * t_c * (1.0 - 1e-9))
            .map(|(du, dt, what)| {
                format!("{what}: opening changes by {du:.3} in {dt:.4} s, faster than the throttle ({:.4} s)", du * t_c)
            })
            .collect()
    }

    /// Equivalent `sequence` steps for an extending positioning law (docs/model.md), used by
    /// tests and by the designer's baseline.
    pub fn positioning_as_sequence(&self) -> Option<Law> {
        match self {
            Law::Positioning(p) => Some(Law::Sequence {
                steps: vec![
                    SeqStep {
                        trigger: Trigger::AtTime(0.0),
                        u: p.u_p,
                        ramp: p.t_a,
                    },
                    SeqStep {
                        trigger: Trigger::AtTime(p.t_r),
                        u: p.u_f,
                        ramp: p.t_f - p.t_r,
                    },
                    SeqStep {
                        trigger: Trigger::AtPosition(p.y_op - p.tol),
                        u: 0.0,
                        ramp: p.t_c,
                    },
                ],
                t_c: Some(p.t_c),
            }),
            _ => None,
        }
    }
}

/// Removes knots that lie on the straight line through their neighbours, so a replayed
/// measured input (a knot per sample) leaves only its true kinks as integrator events.
pub fn merge_collinear(knots: &[(f64, f64)], tol: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::with_capacity(knots.len());
    for &k in knots {
        while out.len() >= 2 {
            let (a, b) = (out[out.len() - 2], out[out.len() - 1]);
            // b is redundant if it lies on the segment a -> k.
            let dt = k.0 - a.0;
            if dt <= 0.0 || b.0 <= a.0 || b.0 >= k.0 {
                break;
            }
            let interp = a.1 + (k.1 - a.1) * (b.0 - a.0) / dt;
            if (interp - b.1).abs() <= tol {
                out.pop();
            } else {
                break;
            }
        }
        if let Some(last) = out.last() {
            if last.0 == k.0 && last.1 == k.1 {
                continue;
            }
        }
        out.push(k);
    }
    // Trailing knots that only repeat the held value are no kinks.
    while out.len() >= 2 && out[out.len() - 1].1 == out[out.len() - 2].1 {
        out.pop();
    }
    out
}

/// A piecewise-linear schedule `u(t)`: linear between knots, constant outside.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    knots: Vec<(f64, f64)>,
}

impl Schedule {
    /// A schedule through the knots (times non-decreasing; equal times make a jump).
    pub fn new(knots: Vec<(f64, f64)>) -> Schedule {
        debug_assert!(!knots.is_empty());
        Schedule { knots }
    }

    /// Opening and its slope at `t`, right-continuous at knots.
    pub fn eval(&self, t: f64) -> (f64, f64) {
        let k = &self.knots;
        // Last knot with time <= t.
        let i = k.partition_point(|p| p.0 <= t);
        if i == 0 {
            return (k[0].1, 0.0);
        }
        if i == k.len() {
            return (k[i - 1].1, 0.0);
        }
        let (a, b) = (k[i - 1], k[i]);
        let slope = (b.1 - a.1) / (b.0 - a.0);
        (a.1 + slope * (t - a.0), slope)
    }

    /// The first knot time strictly after `t`.
    pub fn next_kink(&self, t: f64) -> Option<f64> {
        let i = self.knots.partition_point(|p| p.0 <= t);
        self.knots.get(i).map(|p| p.0)
    }
}

/// Run-time state of a law: the current schedule and the armed triggers.
#[derive(Debug, Clone)]
pub struct LawState {
    schedule: Schedule,
    steps: Vec<SeqStep>,
    next_step: usize,
    stop: Option<StopTrigger>,
    /// Direction of motion (`1` up, `-1` down) for position triggers.
    dir: f64,
    /// Time at which the stop trigger fired.
    pub t_stop: Option<f64>,
    /// Times and positions at which triggers fired, in order.
    pub fired: Vec<(f64, f64)>,
}

impl LawState {
    /// The initial state of a law run in the direction `valve` (1 up, -1 down).
    pub fn new(law: &Law, valve: i8) -> LawState {
        let dir = if valve >= 0 { 1.0 } else { -1.0 };
        let (schedule, steps, stop) = match law {
            Law::Speed { u_p, t_a } => {
                (Schedule::new(vec![(0.0, 0.0), (*t_a, *u_p)]), vec![], None)
            }
            Law::Positioning(p) => (
                Schedule::new(vec![
                    (0.0, 0.0),
                    (p.t_a, p.u_p),
                    (p.t_r, p.u_p),
                    (p.t_f, p.u_f),
                ]),
                vec![],
                Some(StopTrigger {
                    level: p.y_op - dir * p.tol,
                    t_c: p.t_c,
                }),
            ),
            Law::Profile { knots, stop } => {
                (Schedule::new(merge_collinear(knots, 1e-12)), vec![], *stop)
            }
            Law::Sequence { steps, .. } => (Schedule::new(vec![(0.0, 0.0)]), steps.clone(), None),
        };
        LawState {
            schedule,
            steps,
            next_step: 0,
            stop,
            dir,
            t_stop: None,
            fired: vec![],
        }
    }

    /// Opening and slope at `t` (right-continuous).
    pub fn u(&self, t: f64) -> (f64, f64) {
        let (u, s) = self.schedule.eval(t);
        (u.clamp(0.0, 1.0), s)
    }

    /// The next instant after `t` at which the law has a kink or a time trigger.
    pub fn next_time_event(&self, t: f64) -> f64 {
        let mut next = self.schedule.next_kink(t).unwrap_or(f64::INFINITY);
        if let Some(SeqStep {
            trigger: Trigger::AtTime(at),
            ..
        }) = self.steps.get(self.next_step)
        {
            if *at > t {
                next = next.min(*at);
            }
        }
        next
    }

    /// Armed position levels, as `(id, level)`: id 0 is the stop, id 1 the next step.
    pub fn position_triggers(&self) -> Vec<(usize, f64)> {
        let mut v = vec![];
        if self.t_stop.is_none() {
            if let Some(s) = self.stop {
                v.push((0, s.level));
            }
        }
        if let Some(SeqStep {
            trigger: Trigger::AtPosition(y),
            ..
        }) = self.steps.get(self.next_step)
        {
            v.push((1, *y));
        }
        v
    }

    /// Direction of motion for position triggers.
    pub fn direction(&self) -> f64 {
        self.dir
    }

    fn ramp_from_now(&mut self, t: f64, target: f64, ramp: f64) {
        let (u_now, _) = self.u(t);
        self.schedule = if ramp > 0.0 {
            Schedule::new(vec![(t, u_now), (t + ramp, target)])
        } else {
            Schedule::new(vec![(t, target)])
        };
    }

    /// Fires every trigger that is due at `(t, y)`: time triggers at or before `t`,
    /// position triggers already passed. Returns whether anything fired (the opening
    /// law changed, so the integration segment must restart).
    pub fn fire_due(&mut self, t: f64, y: f64) -> bool {
        let mut any = false;
        loop {
            if self.t_stop.is_none() {
                if let Some(s) = self.stop {
                    if self.dir * (y - s.level) >= 0.0 {
                        self.fire_stop(t, y);
                        any = true;
                        continue;
                    }
                }
            }
            let Some(step) = self.steps.get(self.next_step).copied() else {
                break;
            };
            let due = match step.trigger {
                Trigger::AtTime(at) => at <= t,
                Trigger::AtPosition(level) => self.dir * (y - level) >= 0.0,
            };
            if !due {
                break;
            }
            self.ramp_from_now(t, step.u, step.ramp);
            self.next_step += 1;
            self.fired.push((t, y));
            any = true;
        }
        any
    }

    fn fire_stop(&mut self, t: f64, y: f64) {
        let s = self.stop.expect("stop armed");
        self.ramp_from_now(t, 0.0, s.t_c);
        self.t_stop = Some(t);
        self.steps.clear();
        self.fired.push((t, y));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_is_piecewise_linear_and_right_continuous() {
        let s = Schedule::new(vec![(0.0, 0.0), (0.1, 0.5), (1.0, 0.5), (1.0, 0.2)]);
        assert_eq!(s.eval(-1.0), (0.0, 0.0));
        assert!((s.eval(0.05).0 - 0.25).abs() < 1e-15);
        assert_eq!(s.eval(1.0).0, 0.2);
        assert_eq!(s.eval(5.0), (0.2, 0.0));
        assert_eq!(s.next_kink(0.0), Some(0.1));
        assert_eq!(s.next_kink(0.1), Some(1.0));
        assert_eq!(s.next_kink(1.0), None);
    }

    #[test]
    fn collinear_knots_merge_to_true_kinks() {
        let mut knots: Vec<(f64, f64)> = (0..=1000)
            .map(|i| (i as f64 * 1e-3, (i as f64 * 1e-3 / 0.1).min(0.5)))
            .collect();
        knots.extend((1..=500).map(|i| (1.0 + i as f64 * 1e-3, 0.5)));
        let m = merge_collinear(&knots, 1e-12);
        assert_eq!(m.len(), 2, "{m:?}");
        assert!((m[0].0 - 0.0).abs() < 1e-15 && (m[1].0 - 0.05).abs() < 1e-12 && m[1].1 == 0.5);
    }

    #[test]
    fn positioning_stop_ramps_from_current_opening() {
        let law = crate::scenarios::s2_law();
        let mut st = LawState::new(&law, 1);
        assert_eq!(st.position_triggers(), vec![(0, 0.13 - 5e-5)]);
        assert!(!st.fire_due(0.5, 0.05));
        assert!(st.fire_due(1.1, 0.13));
        assert_eq!(st.t_stop, Some(1.1));
        let u0 = 0.75 + (0.1 - 0.75) * 0.5;
        assert!((st.u(1.1).0 - u0).abs() < 1e-12);
        assert!((st.u(1.115).0 - u0 * 0.5).abs() < 1e-12);
        assert_eq!(st.u(1.2).0, 0.0);
        assert!(st.position_triggers().is_empty());
    }

    #[test]
    fn sequence_arms_steps_in_order_and_fires_passed_triggers_at_once() {
        let law = Law::Sequence {
            steps: vec![
                SeqStep {
                    trigger: Trigger::AtTime(0.0),
                    u: 1.0,
                    ramp: 0.1,
                },
                SeqStep {
                    trigger: Trigger::AtPosition(0.05),
                    u: 0.2,
                    ramp: 0.0,
                },
                SeqStep {
                    trigger: Trigger::AtTime(0.01),
                    u: 0.4,
                    ramp: 0.0,
                },
            ],
            t_c: None,
        };
        let mut st = LawState::new(&law, 1);
        assert!(st.fire_due(0.0, 0.02));
        assert_eq!(st.next_time_event(0.0), 0.1);
        assert_eq!(st.position_triggers(), vec![(1, 0.05)]);
        // At 0.3 s the load passes 0.05: step 2 fires, and step 3 (at_t = 0.01, already
        // past) fires at once after it.
        assert!(st.fire_due(0.3, 0.05));
        assert_eq!(st.u(0.3).0, 0.4);
        assert_eq!(st.fired.len(), 3);
    }

    #[test]
    fn validation_names_the_rule() {
        let bad = Law::Positioning(Positioning {
            u_p: 0.75,
            t_a: 0.5,
            t_r: 0.2,
            u_f: 0.1,
            t_f: 1.2,
            y_op: 0.13,
            tol: 5e-5,
            t_c: 0.03,
        });
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("t_a <= t_r"));
        let bad = Law::Speed { u_p: 1.5, t_a: 0.1 };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("'u_p' = 1.5 must lie in [0, 1]"));
        let bad = Law::Profile {
            knots: vec![(0.0, 0.0), (1.0, 0.5), (0.5, 0.5)],
            stop: None,
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("goes backwards"));
    }

    #[test]
    fn speed_warning_for_fast_ramps() {
        // The paper's S2 law, opened fully in 10 ms.
        let Law::Positioning(s2) = crate::scenarios::s2_law() else {
            unreachable!("S2 is a positioning law")
        };
        let law = Law::Positioning(Positioning {
            u_p: 1.0,
            t_a: 0.01,
            ..s2
        });
        let w = law.speed_warnings();
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("opening ramp"));
    }
}
