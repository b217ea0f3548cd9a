//! The rig driven from outside, one communication step at a time: the simulator inside
//! the FMU (`fmu/`) and the closed-loop harness of the exported controller code.
//!
//! [`crate::simulate`] runs a throttle *law* that the library knows. Here the caller
//! decides the opening step by step (a co-simulation master, a PLC program), so each
//! [`Plant::advance`] integrates one piece with the opening linear in time, by the same
//! Rodas4, the same segment system and the same end-stop events and rule as `simulate`:
//! a run with the opening a co-simulation master interpolates from a trace's throttle
//! column is the same numerical problem as the fit's replay of that trace.

use crate::error::SimError;
use crate::integrator::{Advance, Integrator};
use crate::model::{Model, Motion, State, Y};
use crate::params::Rig;
use crate::simulate::{
    checked_initial_state, hit_end_stop, initial_motion, tolerances, Ev, Events, Segment,
    SimOptions, Start,
};
use crate::spool::{Spool, SpoolPiece, SpoolState};

/// The rig under an external throttle command (see the module docs).
#[derive(Debug, Clone)]
pub struct Plant {
    model: Model,
    x: State,
    t: f64,
    motion: Motion,
    integ: Integrator<6>,
}

impl Plant {
    /// The rig at rest at `start` (the default initial state for its chambers), `t = 0`.
    /// An error if the precharge cannot hold the load in static balance.
    pub fn new(rig: &Rig, start: Start, opts: &SimOptions) -> Result<Plant, SimError> {
        let model = Model::new(*rig, start.valve);
        let x = checked_initial_state(&model, start.y0, start.chambers)?;
        Ok(Plant {
            model,
            x,
            t: 0.0,
            motion: initial_motion(start.y0, rig.stroke, start.valve),
            integ: Integrator::new(tolerances(rig, opts), 1e-4),
        })
    }

    /// Current time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Current state `(y, v, p_h1, p_h2, p_p1, p_p2)`, SI, pressures absolute.
    pub fn state(&self) -> &State {
        &self.x
    }

    /// The directional valve (`1` extend, `-1` retract).
    pub fn valve(&self) -> i8 {
        self.model.valve
    }

    /// Switches the directional valve from now on (the chambers start to fill and
    /// exhaust from the pressures they have).
    pub fn set_valve(&mut self, valve: i8) {
        let valve = if valve >= 0 { 1 } else { -1 };
        if valve != self.model.valve {
            self.model = Model::new(self.model.rig, valve);
            // Held on a stop: whether it stays held is decided by the force from now on.
            if self.motion != Motion::Free {
                self.motion = hit_end_stop(&self.model, &mut self.x, self.motion == Motion::AtTop);
            }
        }
    }

    /// Integrates to `t_end` with the opening `u0 + slope (t - t_now)` (clamped to
    /// [0, 1]); end stops are located and applied on the way. Returns the end-stop
    /// contacts and releases as `(t, y, hit)` (`hit` false for a release).
    pub fn advance(
        &mut self,
        t_end: f64,
        u0: f64,
        slope: f64,
    ) -> Result<Vec<(f64, f64, bool)>, SimError> {
        let t0 = self.t;
        let c = self.model.rig.stroke;
        let mut contacts = vec![];
        while self.t < t_end {
            // The opening is the input as given: the FMU's user drives the valve, so a
            // spool lag of the rig is not applied here (see docs/export.md).
            // A spool overlap is the port's, so it acts on the input, and its kink is a
            // step boundary as in a simulation.
            let opening = SpoolPiece::new(Spool::Direct, t0, u0, slope, SpoolState::SEATED)
                .with_edge(self.model.rig.spool_overlap);
            let t_seg = opening.next_contact(self.t, t_end).map_or(t_end, |c| c.0);
            let seg = Segment {
                model: &self.model,
                opening,
                motion: self.motion,
                supply: None,
            };
            let list = match self.motion {
                Motion::Free => vec![Ev::Top(c), Ev::Bottom],
                Motion::AtTop => vec![Ev::Release(-1.0)],
                Motion::AtBottom => vec![Ev::Release(1.0)],
            };
            let events = Events {
                model: &self.model,
                list,
            };
            let r =
                self.integ
                    .advance(&seg, &mut self.t, &mut self.x, t_seg, &events, &mut |_| {})?;
            if !self.x.iter().all(|v| v.is_finite()) {
                return Err(SimError::NonPhysical {
                    t: self.t,
                    why: "state is not finite".into(),
                });
            }
            if let Advance::Event(k) = r {
                match events.list[k] {
                    Ev::Top(_) | Ev::Bottom => {
                        let top = matches!(events.list[k], Ev::Top(_));
                        self.motion = hit_end_stop(&self.model, &mut self.x, top);
                        contacts.push((self.t, self.x[Y], true));
                    }
                    _ => {
                        self.motion = Motion::Free;
                        contacts.push((self.t, self.x[Y], false));
                    }
                }
            }
        }
        Ok(contacts)
    }
}
