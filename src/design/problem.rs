//! The design problem: the target, the limits, the design vector and its `sequence`
//! law, the linear constraints on the vector and the nonlinear constraint rows made of
//! a run's [`Metrics`], and [`Problem`], what the loop optimises. What a run *is*
//! (settle time, final error, lock, pressure extremes) is [`super::metrics`]' job.

use super::metrics::Metrics;
use super::target::{Target, LOCK_MARGIN};
use super::uncertainty::RigScenario;
use crate::law::{Law, SeqStep, Trigger};

/// Default lower limit of the hydraulic pressures: 0.3 bar absolute, below which the
/// oil cavitates.
pub const DEFAULT_P_MIN: f64 = 0.3e5;
/// Default upper limit of the hydraulic pressures, Pa absolute. The rig table has no
/// rating; 100 bar is the nominal pressure of the compact hydraulic cylinders of this
/// size (bore 40 mm), far above what the 7 bar air drive can produce in steady motion,
/// so it only binds on the pressure peaks of a hard lock.
pub const DEFAULT_P_MAX: f64 = 100.0e5;
/// Limits of the hydraulic pressures, Pa absolute.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Limits {
    /// Lowest admissible pressure in either hydraulic chamber (cavitation).
    pub p_min: f64,
    /// Highest admissible pressure (the cylinder's rating).
    pub p_max: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            p_min: DEFAULT_P_MIN,
            p_max: DEFAULT_P_MAX,
        }
    }
}

/// What the loop optimises: one target, its limits and the scenarios.
#[derive(Debug, Clone)]
pub struct Problem<'a> {
    /// Target, tolerance, horizon, valve speed.
    pub target: Target,
    /// Pressure limits.
    pub limits: Limits,
    /// Margins kept inside the hard limits.
    pub margins: Margins,
    /// Scenarios; the first is the nominal rig, whose settle time is the objective.
    pub scenarios: &'a [RigScenario],
    /// The hold asked for after the lock, s (`design --hold`; `None`: none).
    pub hold: Option<f64>,
}

/// Number of design variables.
pub const N_VARS: usize = 7;

/// Names of the design variables, in the order of [`DesignVector::to_array`].
pub const VAR_NAMES: [&str; N_VARS] = [
    "u_fast",
    "ramp_open",
    "d_slow",
    "u_creep",
    "ramp_down",
    "lead",
    "ramp_close",
];

/// The design vector and the three-step `sequence` law it spells out:
///
/// 1. `at_t = 0`: open to `u_fast` over `ramp_open` (the fast phase);
/// 2. `at_y = y_op - dir d_slow`: ramp down to the creep opening `u_creep` over
///    `ramp_down`;
/// 3. `at_y = y_op - dir lead`: close over `ramp_close`.
///
/// Both phase changes are position-triggered, so a rig that runs faster or slower than
/// the nominal one slows down and closes at the same places: only the speed at the
/// close (set by `u_creep`) and the coast it causes differ between rigs. That is what
/// makes the law robust where the paper's time-scheduled ramp down is not.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DesignVector {
    /// Opening of the fast phase.
    pub u_fast: f64,
    /// Duration of the opening ramp, s.
    pub ramp_open: f64,
    /// Distance before the target at which the ramp down starts, m.
    pub d_slow: f64,
    /// Creep opening before the close.
    pub u_creep: f64,
    /// Duration of the ramp down to the creep opening, s.
    pub ramp_down: f64,
    /// Closing lead: distance before the target at which the close starts, m. It
    /// compensates the coast during the close and the oil compression.
    pub lead: f64,
    /// Duration of the close, s.
    pub ramp_close: f64,
}

impl DesignVector {
    /// The variables as an array (order of [`VAR_NAMES`]).
    pub fn to_array(&self) -> [f64; N_VARS] {
        [
            self.u_fast,
            self.ramp_open,
            self.d_slow,
            self.u_creep,
            self.ramp_down,
            self.lead,
            self.ramp_close,
        ]
    }

    /// The design vector of an array (order of [`VAR_NAMES`]).
    pub fn from_array(a: &[f64; N_VARS]) -> DesignVector {
        DesignVector {
            u_fast: a[0],
            ramp_open: a[1],
            d_slow: a[2],
            u_creep: a[3],
            ramp_down: a[4],
            lead: a[5],
            ramp_close: a[6],
        }
    }

    /// Typical magnitudes of the variables: the optimiser works in units of these, so
    /// one trust-region radius means a comparable change for each.
    pub fn scales() -> [f64; N_VARS] {
        [0.1, 0.01, 0.005, 0.05, 0.01, 2.0e-4, 0.005]
    }

    /// The `sequence` law of this design for a target.
    pub fn law(&self, target: &Target) -> Law {
        let dir = target.dir();
        Law::Sequence {
            steps: vec![
                SeqStep {
                    trigger: Trigger::AtTime(0.0),
                    u: self.u_fast,
                    ramp: self.ramp_open,
                },
                SeqStep {
                    trigger: Trigger::AtPosition(target.y_op - dir * self.d_slow),
                    u: self.u_creep,
                    ramp: self.ramp_down,
                },
                SeqStep {
                    trigger: Trigger::AtPosition(target.y_op - dir * self.lead),
                    u: 0.0,
                    ramp: self.ramp_close,
                },
            ],
            t_c: Some(target.t_c),
        }
    }
}

/// A linear constraint `a . z <= b` on the design vector, with its name.
#[derive(Debug, Clone, Copy)]
pub struct LinearConstraint {
    /// Coefficients.
    pub a: [f64; N_VARS],
    /// Bound.
    pub b: f64,
    /// What it expresses, for messages.
    pub name: &'static str,
}

/// Smallest creep opening the designer considers: below it the creep takes longer than
/// any useful horizon.
pub const U_CREEP_MIN: f64 = 0.005;

/// The constraints on the design vector that are exact without a simulation: openings
/// in `[0, 1]` (creep below the fast opening), programmed ramps no faster than the
/// valve (`ramp >= |du| t_c`), the close after the ramp down and within the travel.
pub fn linear_constraints(target: &Target) -> Vec<LinearConstraint> {
    let t_c = target.t_c;
    let travel = target.travel();
    let h = target.horizon;
    let mut v = vec![];
    let mut push =
        |a: [f64; N_VARS], b: f64, name: &'static str| v.push(LinearConstraint { a, b, name });
    push([1.0, 0., 0., 0., 0., 0., 0.], 1.0, "u_fast <= 1");
    push([-1.0, 0., 0., 1.0, 0., 0., 0.], 0.0, "u_creep <= u_fast");
    push(
        [0., 0., 0., -1.0, 0., 0., 0.],
        -U_CREEP_MIN,
        "u_creep >= 0.005",
    );
    push(
        [t_c, -1.0, 0., 0., 0., 0., 0.],
        0.0,
        "opening ramp no faster than the valve",
    );
    push(
        [t_c, 0., 0., -t_c, -1.0, 0., 0.],
        0.0,
        "ramp down no faster than the valve",
    );
    push(
        [0., 0., 0., t_c, 0., 0., -1.0],
        0.0,
        "close no faster than the valve",
    );
    push([0., 0., 0., 0., 0., -1.0, 0.], 0.0, "lead >= 0");
    push(
        [0., 0., -1.0, 0., 0., 1.0, 0.],
        0.0,
        "close after the ramp down",
    );
    push(
        [0., 0., 1.0, 0., 0., 0., 0.],
        travel,
        "ramp down within the travel",
    );
    push(
        [0., 1.0, 0., 0., 0., 0., 0.],
        h,
        "opening ramp within the horizon",
    );
    push(
        [0., 0., 0., 0., 1.0, 0., 0.],
        h,
        "ramp down within the horizon",
    );
    push([0., 0., 0., 0., 0., 0., 1.0], h, "close within the horizon");
    push([0., -1.0, 0., 0., 0., 0., 0.], 0.0, "opening ramp >= 0");
    push([0., 0., 0., 0., -1.0, 0., 0.], 0.0, "ramp down >= 0");
    push([0., 0., 0., 0., 0., 0., -1.0], 0.0, "close >= 0");
    v
}

/// Names of the nonlinear constraint rows of one scenario, in the order of
/// [`constraint_rows`].
pub const ROW_NAMES: [&str; ROWS_PER_SCENARIO] = [
    "final error <= +tol",
    "final error >= -tol",
    "hydraulic pressure >= p_min",
    "hydraulic pressure <= p_max",
    "ramps no faster than the valve",
    "throttle closed before the horizon",
    "close after the ramp down has ended",
];
/// Nonlinear constraint rows per scenario.
pub const ROWS_PER_SCENARIO: usize = 7;

/// Margins the optimiser keeps inside the hard limits, so that the design still meets
/// them on a tighter simulation and on rigs between the scenarios.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Margins {
    /// Fraction of `tol` kept free on each side of the final-error band.
    pub error: f64,
    /// Pressure margin, Pa.
    pub pressure: f64,
}

impl Default for Margins {
    fn default() -> Self {
        Margins {
            error: 0.1,
            pressure: 2.0e3,
        }
    }
}

/// The scaled nonlinear constraint values `c <= 0` of one scenario (order of
/// [`ROW_NAMES`]): final error in units of `tol`, pressures in bar, the valve excess in
/// units of `t_c`, the closing instant in units of 0.1 s, and the gap between the end
/// of the ramp down and the close in units of 10 ms.
///
/// The last row is what keeps the valve-speed row smooth: while the close starts after
/// the ramp down, it closes from `u_creep` and its rate is a linear function of the
/// design; once the close interrupts the ramp, it starts from a larger opening, the
/// rate jumps with the trigger timing, and the speed at the close depends on when the
/// rig got there — exactly the time dependence the position triggers are meant to
/// remove. Requiring the gap to be `>= 0` in every scenario gives the QP a constraint
/// with a nonzero gradient at that kink instead of a surprise after the step.
pub fn constraint_rows(
    m: &Metrics,
    target: &Target,
    limits: &Limits,
    margins: &Margins,
) -> [f64; ROWS_PER_SCENARIO] {
    let (lo, hi) = m.band_errors();
    let band = 1.0 - margins.error;
    let t_scale = target.t_c.max(0.01);
    let closed = match m.t_closed {
        Some(t) => (t + LOCK_MARGIN - target.horizon) / 0.1,
        None => 10.0,
    };
    [
        hi / target.tol - band,
        -lo / target.tol - band,
        (limits.p_min + margins.pressure - m.p_h_min_smooth) / 1e5,
        (m.p_h_max_smooth - limits.p_max + margins.pressure) / 1e5,
        m.valve_excess / t_scale,
        closed,
        m.close_gap.map(|g| -g / 0.01).unwrap_or(0.0),
    ]
}

/// A hard constraint a design fails on one simulation, with the values that show by how
/// much. Callers decide on the variant (the hint that goes with a failed design); the
/// text a person reads is its [`std::fmt::Display`], which is also how a report stores it.
#[derive(Debug, Clone, PartialEq)]
pub enum Violation {
    /// The final position lies outside `±tol` (both in m).
    FinalError {
        /// Final position minus target, m.
        error: f64,
        /// The tolerance, m.
        tol: f64,
    },
    /// The load is not locked at the horizon.
    NotLocked {
        /// Throttle opening at the horizon.
        opening: f64,
        /// Load speed at the horizon, m/s.
        speed: f64,
    },
    /// The load does not settle within `±tol` before the horizon.
    NotSettled,
    /// A hydraulic pressure falls below `p_min` (both in Pa).
    BelowPMin {
        /// Lowest hydraulic pressure, Pa.
        p: f64,
        /// The limit, Pa.
        p_min: f64,
    },
    /// A hydraulic pressure rises above `p_max` (both in Pa).
    AbovePMax {
        /// Highest hydraulic pressure, Pa.
        p: f64,
        /// The limit, Pa.
        p_max: f64,
    },
    /// A ramp is faster than the valve can move, by `excess` s.
    TooFast {
        /// How much faster, s.
        excess: f64,
    },
    /// The locked load leaves `±tol` before the hold asked for has passed.
    HoldShort {
        /// How long it holds after the lock, s.
        held: f64,
        /// The hold asked for, s.
        hold: f64,
        /// Position error at the lock, m.
        lock_error: f64,
        /// Creep speed of the locked load, m/s.
        creep: f64,
    },
    /// A hold was asked for, but the throttle never closes.
    NoLock,
    /// The simulation failed (its error, in words).
    SimulationFailed(String),
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Violation::FinalError { error, tol } => write!(
                f,
                "final error {:+.4} mm outside ±tol = ±{:.4} mm",
                error * 1e3,
                tol * 1e3
            ),
            Violation::NotLocked { opening, speed } => write!(
                f,
                "load not locked at the horizon (opening {opening:.3}, speed {speed:.2e} m/s)"
            ),
            Violation::NotSettled => f.write_str("not settled before the horizon"),
            Violation::BelowPMin { p, p_min } => write!(
                f,
                "hydraulic pressure {:.3} bar below p_min = {:.3} bar",
                p / 1e5,
                p_min / 1e5
            ),
            Violation::AbovePMax { p, p_max } => write!(
                f,
                "hydraulic pressure {:.3} bar above p_max = {:.3} bar",
                p / 1e5,
                p_max / 1e5
            ),
            Violation::TooFast { excess } => {
                write!(f, "a ramp is {excess:.2e} s faster than the valve allows")
            }
            Violation::HoldShort {
                held,
                hold,
                lock_error,
                creep,
            } => write!(
                f,
                "the load holds ±tol only {} s after the lock, not the {hold} s of the hold asked for (lock error {:+.4} mm, creep {:+.1} µm/s)",
                crate::numfmt::sig(*held, 3),
                lock_error * 1e3,
                creep * 1e6
            ),
            Violation::NoLock => f.write_str("no lock to hold: the throttle never closes"),
            Violation::SimulationFailed(e) => write!(f, "simulation failed: {e}"),
        }
    }
}

/// Stored as its text (a report's `violations` are the sentences a person reads).
impl serde::Serialize for Violation {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// The hard constraints of a design on one simulation, with no margins: those that fail
/// (empty: the law meets them all).
pub fn violations(m: &Metrics, target: &Target, limits: &Limits) -> Vec<Violation> {
    violations_held(m, target, limits, None)
}

/// [`violations`], and with a hold of `hold` s: the load within `±tol` from the lock to
/// `hold` after it.
pub fn violations_held(
    m: &Metrics,
    target: &Target,
    limits: &Limits,
    hold: Option<f64>,
) -> Vec<Violation> {
    let mut v = vec![];
    if m.final_error.abs() > target.tol {
        v.push(Violation::FinalError {
            error: m.final_error,
            tol: target.tol,
        });
    }
    if !m.locked {
        v.push(Violation::NotLocked {
            opening: m.final_opening,
            speed: m.final_speed,
        });
    }
    if m.settle_time.is_none_or(|t| t > target.horizon) {
        v.push(Violation::NotSettled);
    }
    if m.p_h_min < limits.p_min {
        v.push(Violation::BelowPMin {
            p: m.p_h_min,
            p_min: limits.p_min,
        });
    }
    if m.p_h_max > limits.p_max {
        v.push(Violation::AbovePMax {
            p: m.p_h_max,
            p_max: limits.p_max,
        });
    }
    if m.valve_excess > 1e-9 {
        v.push(Violation::TooFast {
            excess: m.valve_excess,
        });
    }
    if let Some(t) = hold.filter(|t| *t > 0.0) {
        match m.hold {
            Some(h) if h.held + 1e-9 < t => v.push(Violation::HoldShort {
                held: h.held,
                hold: t,
                lock_error: h.lock_error,
                creep: h.creep,
            }),
            Some(_) => {}
            None => v.push(Violation::NoLock),
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::Chambers;

    #[test]
    fn design_vector_round_trips_and_spells_three_steps() {
        let d = DesignVector {
            u_fast: 1.0,
            ramp_open: 0.03,
            d_slow: 0.004,
            u_creep: 0.3,
            ramp_down: 0.021,
            lead: 2e-4,
            ramp_close: 0.009,
        };
        assert_eq!(DesignVector::from_array(&d.to_array()), d);
        let target = Target {
            y0: 0.02,
            y_op: 0.13,
            tol: 5e-5,
            t_c: 0.03,
            horizon: 2.0,
            valve: 1,
            chambers: Chambers::Settled,
        };
        let Law::Sequence { steps, .. } = d.law(&target) else {
            panic!()
        };
        assert_eq!(steps[1].trigger, Trigger::AtPosition(0.126));
        assert_eq!(steps[2].trigger, Trigger::AtPosition(0.13 - 2e-4));
        assert!(d.law(&target).speed_warnings().is_empty());
        let z = d.to_array();
        for c in linear_constraints(&target) {
            let lhs: f64 = c.a.iter().zip(&z).map(|(a, z)| a * z).sum();
            assert!(lhs <= c.b + 1e-12, "{}", c.name);
        }
    }
}
