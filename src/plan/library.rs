//! Candidate runs: a start of the chambers, a valve direction, an initial position and a
//! parametrised throttle `sequence`, checked against the rig's limits.
//!
//! The sequence of a candidate is what a rig engineer would program for an
//! identification run: the throttle stays shut for `t_open` (with a `reversed` or
//! `exhausted` start the driving chamber fills against the locked load meanwhile, which
//! is what reveals the pneumatic dead volume), then opens to `u_open` as fast as the valve
//! allows, and closes again, as fast as the valve allows, when the load has travelled
//! `travel` (a position-triggered close, so the load is locked on the oil column until
//! the end of the log, which shows the oil's stiffness).
//!
//! Limits: the load stays `STROKE_MARGIN` away from the end stops, every ramp takes at
//! least `|du| t_c`, and the hydraulic pressures stay in `[p_min, p_max]` (the limits of
//! `design`, docs/design.md) on the fitted rig.

use crate::error::{Error, InputError};
use crate::experiment::{Experiment, Run};
use crate::law::{Law, SeqStep, Trigger};
use crate::model::{PH1, PH2, Y};
use crate::params::Rig;
use crate::simulate::{Chambers, SimOptions};

/// Distance the planned motion keeps from either end stop, as a share of the stroke.
pub const STROKE_MARGIN: f64 = 0.04;

/// The limits a planned run must respect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Full-stroke time of the throttle, s: an opening change `du` takes at least `|du| t_c`.
    pub t_c: f64,
    /// Lowest admissible hydraulic pressure, Pa absolute.
    pub p_min: f64,
    /// Highest admissible hydraulic pressure, Pa absolute.
    pub p_max: f64,
    /// Length of the log, s.
    pub t_end: f64,
    /// Sample rate of the log, Hz.
    pub rate_hz: f64,
}

/// One candidate run (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Candidate {
    /// How the pneumatic chambers stand at the start.
    pub chambers: Chambers,
    /// Directional valve, 1 or −1.
    pub valve: i8,
    /// Initial position, m.
    pub y0: f64,
    /// Time the throttle stays shut first, s.
    pub t_open: f64,
    /// Opening of the motion.
    pub u_open: f64,
    /// Travel before the position-triggered close, m (> 0).
    pub travel: f64,
}

/// The continuous parameters of a candidate that the local refinement moves, with the
/// box each must stay in (the discrete ones — chambers, valve — stay).
pub const CONTINUOUS: [&str; 4] = ["y0", "t_open", "u_open", "travel"];

impl Candidate {
    /// The continuous parameters, in [`CONTINUOUS`] order.
    pub fn vector(&self) -> [f64; 4] {
        [self.y0, self.t_open, self.u_open, self.travel]
    }

    /// The candidate with its continuous parameters replaced (clamped into their box).
    pub fn with_vector(&self, v: [f64; 4], rig: &Rig, lim: &Limits) -> Candidate {
        let (lo, hi) = self.bounds(rig, lim);
        let mut c = *self;
        c.y0 = v[0].clamp(lo[0], hi[0]);
        c.t_open = v[1].clamp(lo[1], hi[1]);
        c.u_open = v[2].clamp(lo[2], hi[2]);
        let (tlo, thi) = c.travel_range(rig);
        c.travel = v[3].clamp(tlo, thi.max(tlo));
        c
    }

    /// The box of the continuous parameters (travel: see [`Candidate::travel_range`]).
    pub fn bounds(&self, rig: &Rig, lim: &Limits) -> ([f64; 4], [f64; 4]) {
        let m = STROKE_MARGIN * rig.stroke;
        let (tlo, thi) = self.travel_range(rig);
        (
            [m, 0.0, 0.05, tlo],
            [rig.stroke - m, 0.5 * lim.t_end, 1.0, thi.max(tlo)],
        )
    }

    /// Travel the stroke leaves in the valve's direction from `y0`: from 1 % of the
    /// stroke to the far margin.
    pub fn travel_range(&self, rig: &Rig) -> (f64, f64) {
        let m = STROKE_MARGIN * rig.stroke;
        let room = if self.valve > 0 {
            rig.stroke - m - self.y0
        } else {
            self.y0 - m
        };
        (0.01 * rig.stroke, room)
    }

    /// The experiment file of the candidate.
    pub fn experiment(&self, lim: &Limits) -> Experiment {
        let dir = f64::from(self.valve);
        let steps = vec![
            SeqStep {
                trigger: Trigger::AtTime(self.t_open),
                u: self.u_open,
                ramp: self.u_open * lim.t_c,
            },
            SeqStep {
                trigger: Trigger::AtPosition(self.y0 + dir * self.travel),
                u: 0.0,
                ramp: self.u_open * lim.t_c,
            },
        ];
        Experiment {
            law: Law::Sequence {
                steps,
                t_c: Some(lim.t_c),
            },
            run: Run {
                y0: self.y0,
                valve: self.valve,
                t_end: lim.t_end,
                rate_hz: lim.rate_hz,
                chambers: self.chambers,
            },
            profile_path: None,
        }
    }

    /// Why the candidate breaks a limit on `rig`, or `None` when it respects all of them.
    /// A simulation that fails is a broken limit too (the run cannot be done).
    pub fn violation(&self, rig: &Rig, lim: &Limits) -> Result<Option<String>, Error> {
        let exp = self.experiment(lim);
        exp.law.validate()?;
        exp.validate(rig)?;
        let res = match exp.simulate(rig, &SimOptions::default()) {
            Ok(r) => r,
            Err(e) => return Ok(Some(format!("the run fails on the fitted rig: {e}"))),
        };
        let m = STROKE_MARGIN * rig.stroke * 0.5;
        for x in &res.samples.x {
            if x[Y] < m || x[Y] > rig.stroke - m {
                return Ok(Some(format!(
                    "the load comes within {:.1} mm of an end stop",
                    m * 1e3
                )));
            }
            for p in [x[PH1], x[PH2]] {
                if p < lim.p_min || p > lim.p_max {
                    return Ok(Some(format!(
                        "a hydraulic pressure of {p:.0} Pa leaves [{}, {}] Pa",
                        lim.p_min, lim.p_max
                    )));
                }
            }
        }
        Ok(None)
    }
}

/// The candidate library: every start of the chambers × both valve directions × two
/// initial positions × two waiting times × three openings × two travels (144 runs).
/// Candidates that break a limit are left out later ([`Candidate::violation`]).
pub fn library(rig: &Rig, lim: &Limits) -> Result<Vec<Candidate>, InputError> {
    let c = rig.stroke;
    let mut out = vec![];
    for chambers in Chambers::ALL {
        for valve in [1i8, -1] {
            let starts = if valve > 0 {
                [0.06 * c, 0.45 * c]
            } else {
                [0.94 * c, 0.55 * c]
            };
            for y0 in starts {
                for t_open in [0.05 * lim.t_end.min(2.0), 0.25 * lim.t_end] {
                    for u_open in [0.25, 0.6, 1.0] {
                        for share in [0.15, 0.6] {
                            let mut cand = Candidate {
                                chambers,
                                valve,
                                y0,
                                t_open,
                                u_open,
                                travel: 0.0,
                            };
                            let (lo, hi) = cand.travel_range(rig);
                            cand.travel = (share * hi).max(lo);
                            out.push(cand);
                        }
                    }
                }
            }
        }
    }
    Ok(out)
}
