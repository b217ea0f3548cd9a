//! What a design is asked for: the [`Target`] (where the load starts and must stop, how
//! precisely, how soon) and the constants that say when a run counts as locked and how
//! finely it is sampled. Below both the metrics of a run ([`super::metrics`]) and the
//! design problem ([`super::problem`]), which each read them.

use crate::simulate::{sample_times, Chambers, Start};

/// Speed below which a load with a closed throttle counts as locked, m/s. The oil
/// column rings after the lock; at 1 mm/s its position amplitude is about 1 µm, a
/// fiftieth of the tolerances the designer is asked for.
pub const LOCK_SPEED: f64 = 1.0e-3;
/// Time the throttle must be closed before the horizon, s: the oil-column ringing
/// (about 150 Hz, damping ratio a few per cent) needs about this long to fall below
/// [`LOCK_SPEED`] after a valve-speed-limited close.
pub const LOCK_MARGIN: f64 = 0.1;
/// Output rate of the simulations that the metrics are computed from, Hz.
pub const OUTPUT_RATE_HZ: f64 = 1000.0;

/// Where the load starts and must stop, how precisely, how soon, and how fast the
/// throttle can move.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Target {
    /// Initial position, m.
    pub y0: f64,
    /// Target position, m.
    pub y_op: f64,
    /// Half width of the band the load must settle in, m.
    pub tol: f64,
    /// Full-stroke time of the throttle, s: a change `du` of the opening takes at least
    /// `|du| t_c`.
    pub t_c: f64,
    /// Horizon: the load must be settled and locked before this time, s.
    pub horizon: f64,
    /// Directional valve, `1` extend (upward), `-1` retract.
    pub valve: i8,
    /// How the pneumatic chambers stand when the law starts (`settled`, the default, or
    /// `reversed` for a cycle that begins at the valve switch).
    pub chambers: Chambers,
}

impl Target {
    /// Direction of motion, `1.0` up or `-1.0` down.
    pub fn dir(&self) -> f64 {
        if self.valve >= 0 {
            1.0
        } else {
            -1.0
        }
    }

    /// Distance to travel, m (positive).
    pub fn travel(&self) -> f64 {
        self.dir() * (self.y_op - self.y0)
    }

    /// The start of the runs.
    pub fn start(&self) -> Start {
        Start::new(self.y0, self.valve).with_chambers(self.chambers)
    }

    /// Output times of every evaluation: `OUTPUT_RATE_HZ` from 0 to the horizon.
    pub fn times(&self) -> Vec<f64> {
        sample_times(self.horizon, OUTPUT_RATE_HZ)
    }
}
