//! The closing-lead table a controller looks up: for a creep opening `u` and a target
//! position `y_op`, the lead `L` such that starting the close at `y_op - dir L` (while
//! creeping at `u`, steady) stops the load at `y_op`.
//!
//! The lead is the coast during the close (about `v t_close / 2`) plus the oil
//! compression as the locked column takes the load, and it depends on the creep speed
//! and, through the chamber volumes, on the position along the stroke. Each entry is
//! found on the full nonlinear model: the load starts at rest far enough before the
//! target to reach its steady creep speed, and the lead is corrected by the final error
//! until it is below 0.1 µm (a fixed-point iteration: the coast barely depends on where
//! the close starts).

use super::target::OUTPUT_RATE_HZ;
use crate::error::{Error, InputError};
use crate::law::{Law, SeqStep, Trigger};
use crate::model::{V, Y};
use crate::params::Rig;
use crate::simulate::{sample_times, simulate, SimOptions, Start};
use rayon::prelude::*;

/// What table to make.
#[derive(Debug, Clone, PartialEq)]
pub struct LeadTableRequest {
    /// Creep openings, in (0, 1].
    pub creeps: Vec<f64>,
    /// Target positions, m.
    pub targets: Vec<f64>,
    /// Full-stroke time of the throttle, s.
    pub t_c: f64,
    /// Closing time; `None`: the fastest the valve allows, `u t_c`.
    pub close_ramp: Option<f64>,
    /// Directional valve.
    pub valve: i8,
    /// Relative tolerance of the simulations.
    pub rtol: f64,
}

impl LeadTableRequest {
    /// Default grids: creeps 0.05–1, nine targets from 10 % to 90 % of the stroke.
    pub fn defaults(rig: &Rig, t_c: f64, valve: i8) -> LeadTableRequest {
        LeadTableRequest {
            creeps: vec![0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0],
            targets: (1..=9).map(|k| rig.stroke * k as f64 / 10.0).collect(),
            t_c,
            close_ramp: None,
            valve,
            rtol: super::VERIFY_RTOL,
        }
    }
}

/// One entry of the table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LeadRow {
    /// Creep opening.
    pub u_creep: f64,
    /// Target position, m.
    pub target_m: f64,
    /// Closing lead, m: start closing at `target - dir lead`.
    pub lead_m: f64,
    /// Steady creep speed before the close, m/s.
    pub creep_speed_m_s: f64,
    /// Closing time used, s.
    pub close_ramp_s: f64,
    /// Final error left with this lead, m.
    pub final_error_m: f64,
    /// Where the run started (at rest), m.
    pub start_m: f64,
}

fn check(rig: &Rig, req: &LeadTableRequest) -> Result<(), InputError> {
    if req.creeps.is_empty() || req.targets.is_empty() {
        return Err(InputError::new(
            "lead-table: needs at least one creep opening and one target",
        ));
    }
    for &u in &req.creeps {
        if !(u > 0.0 && u <= 1.0) {
            return Err(InputError::new(format!(
                "lead-table: creep opening {u} must lie in (0, 1]"
            )));
        }
    }
    for &y in &req.targets {
        if !(y > 0.0 && y < rig.stroke) {
            return Err(InputError::new(format!(
                "lead-table: target {y} m lies outside the stroke (0, {}) m",
                rig.stroke
            )));
        }
    }
    if !(req.t_c >= 0.0 && req.t_c.is_finite()) {
        return Err(InputError::new(format!(
            "lead-table: --t-c = {} must be >= 0",
            req.t_c
        )));
    }
    if let Some(r) = req.close_ramp {
        if !(r >= 0.0 && r.is_finite()) {
            return Err(InputError::new(format!(
                "lead-table: --close-ramp = {r} must be >= 0"
            )));
        }
        // Each run lasts about twice the close plus a second of run-in, sampled at
        // OUTPUT_RATE_HZ: bounded like every other sample count.
        crate::limits::samples("lead-table: --close-ramp", 2.0 * r + 1.0, OUTPUT_RATE_HZ)?;
    }
    if req.valve != 1 && req.valve != -1 {
        return Err(InputError::new(format!(
            "lead-table: --valve = {} must be 1 or -1",
            req.valve
        )));
    }
    Ok(())
}

fn law(u: f64, t_c: f64, trigger: f64, close: f64) -> Law {
    Law::Sequence {
        steps: vec![
            SeqStep {
                trigger: Trigger::AtTime(0.0),
                u,
                ramp: (u * t_c).max(1e-3),
            },
            SeqStep {
                trigger: Trigger::AtPosition(trigger),
                u: 0.0,
                ramp: close,
            },
        ],
        t_c: Some(t_c),
    }
}

/// Steady creep speed at opening `u` from mid-stroke (0.5 s run), m/s.
fn creep_speed(rig: &Rig, u: f64, t_c: f64, valve: i8, opts: &SimOptions) -> Result<f64, Error> {
    let y0 = if valve > 0 {
        0.1 * rig.stroke
    } else {
        0.9 * rig.stroke
    };
    let start = Start::new(y0, valve);
    let l = Law::Speed {
        u_p: u,
        t_a: (u * t_c).max(1e-3),
    };
    let r = simulate(rig, &l, start, &sample_times(0.5, 100.0), opts)?;
    Ok(r.final_state[V].abs())
}

/// Computes the table (entries in parallel), creep-major.
pub fn lead_table(rig: &Rig, req: &LeadTableRequest) -> Result<Vec<LeadRow>, Error> {
    check(rig, req)?;
    let opts = SimOptions {
        rtol: req.rtol,
        ..Default::default()
    };
    let dir = if req.valve > 0 { 1.0 } else { -1.0 };
    let speeds: Vec<f64> = req
        .creeps
        .par_iter()
        .map(|&u| creep_speed(rig, u, req.t_c, req.valve, &opts))
        .collect::<Result<_, _>>()?;
    for (u, v) in req.creeps.iter().zip(&speeds) {
        if *v < 1e-5 {
            return Err(InputError::new(format!(
                "lead-table: at creep opening {u} the load does not move ({v:.2e} m/s)"
            ))
            .into());
        }
    }
    let jobs: Vec<(usize, f64)> = (0..req.creeps.len())
        .flat_map(|i| req.targets.iter().map(move |&y| (i, y)))
        .collect();
    jobs.par_iter()
        .map(|&(i, target)| {
            let u = req.creeps[i];
            let v = speeds[i];
            let close = req.close_ramp.unwrap_or(u * req.t_c);
            let mut lead = 0.5 * v * close;
            // Run-in: long enough to settle at the creep speed (0.25 s) plus the lead.
            let want = v * 0.25 + 2.0 * lead + 1e-3;
            let start = if dir > 0.0 {
                (target - want).max(0.0)
            } else {
                (target + want).min(rig.stroke)
            };
            let t_end = (target - start).abs() / v + close + 0.4;
            let times = sample_times(t_end, OUTPUT_RATE_HZ);
            let mut err = f64::NAN;
            for _ in 0..8 {
                let l = law(u, req.t_c, target - dir * lead, close);
                let r = simulate(rig, &l, Start::new(start, req.valve), &times, &opts)?;
                err = r.final_state[Y] - target;
                if err.abs() < 1e-7 {
                    break;
                }
                lead += dir * err;
            }
            Ok(LeadRow {
                u_creep: u,
                target_m: target,
                lead_m: lead,
                creep_speed_m_s: v,
                close_ramp_s: close,
                final_error_m: err,
                start_m: start,
            })
        })
        .collect()
}

/// The table as CSV, with metadata lines that say how to use it.
pub fn to_csv(rows: &[LeadRow], req: &LeadTableRequest) -> String {
    let mut s = String::new();
    s += "# pneuhyd design lead-table: start closing at target - dir * lead_m while creeping steadily at u_creep\n";
    s += &format!("# valve = {}\n# t_c = {}\n", req.valve, req.t_c);
    s += "u_creep,target_m,lead_m,creep_speed_m_s,close_ramp_s,final_error_m,start_m\n";
    for r in rows {
        s += &format!(
            "{},{},{:.9e},{:.6e},{},{:.3e},{}\n",
            r.u_creep,
            r.target_m,
            r.lead_m,
            r.creep_speed_m_s,
            r.close_ramp_s,
            r.final_error_m,
            r.start_m
        );
    }
    s
}
