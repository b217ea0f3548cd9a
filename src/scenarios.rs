//! The standard scenarios of docs/model.md, shared by tests, benchmarks and `pneuhyd bench`.

use crate::law::{Law, Positioning};
use crate::params::Rig;
use crate::simulate::{sample_times, Start};

/// A named simulation setup on the reference rig.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// Short name (`S1`, `S2`, `S2_60s`).
    pub name: &'static str,
    /// The rig.
    pub rig: Rig,
    /// The law.
    pub law: Law,
    /// Start.
    pub start: Start,
    /// End time, s.
    pub t_end: f64,
}

impl Scenario {
    /// Output times at 1 kHz.
    pub fn times(&self) -> Vec<f64> {
        sample_times(self.t_end, 1000.0)
    }
}

/// S1: speed control at half opening.
pub fn s1() -> Scenario {
    Scenario {
        name: "S1",
        rig: Rig::reference(),
        law: Law::Speed { u_p: 0.5, t_a: 0.1 },
        start: Start::new(0.02, 1),
        t_end: 3.0,
    }
}

/// The paper's positioning law of S2.
pub fn s2_law() -> Law {
    Law::Positioning(Positioning {
        u_p: 0.75,
        t_a: 0.1,
        t_r: 1.0,
        u_f: 0.1,
        t_f: 1.2,
        y_op: 0.13,
        tol: 5e-5,
        t_c: 0.03,
    })
}

/// S2: positioning with the sensor stop and a 30 ms closing.
pub fn s2() -> Scenario {
    Scenario {
        name: "S2",
        rig: Rig::reference(),
        law: s2_law(),
        start: Start::new(0.02, 1),
        t_end: 3.0,
    }
}

/// S2 run on to 60 s: the same positioning, then 57 s with the load locked at rest, the
/// case of long `design` horizons and logs (rest detection, docs/model.md).
pub fn s2_60s() -> Scenario {
    Scenario {
        name: "S2_60s",
        t_end: 60.0,
        ..s2()
    }
}
