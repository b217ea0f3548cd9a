//! The baseline the design is compared with: the paper's `positioning` law (ramp up,
//! ramp down at a fixed time `t_r` to a creep `u_f`, sensor stop at `y_op - tol` with a
//! close over `t_c`), grid-searched for the fastest one that meets the tolerance on the
//! nominal rig — what a careful engineer tunes by hand.
//!
//! The grid (504 points): `u_p = 1` with the fastest opening ramp the
//! valve allows (`t_a = t_c`), creeps `u_f` in {0.03, 0.05, 0.07, 0.1}, ramp-down times
//! `t_f - t_r` in {`(u_p - u_f) t_c` (the valve's limit), 0.1 s, 0.25 s}, and 42 values of
//! `t_r` from `t_a` to the instant a full-open run reaches the band. The feasible `t_r`
//! of each (creep, ramp) pair ends where the load reaches the sensor still too fast, so
//! the grid's best is refined by bisection on `t_r` towards that edge (12 steps per
//! pair) — a stronger baseline than the grid alone, and the one a time-scheduled law
//! would be tuned to.

use super::metrics::{evaluate, Metrics};
use super::problem::{violations, Limits};
use super::target::{Target, OUTPUT_RATE_HZ};
use crate::error::{Error, SimError};
use crate::law::{Law, Positioning};
use crate::params::Rig;
use crate::simulate::{simulate, SimOptions};
use rayon::prelude::*;

/// Creep openings of the grid.
pub const CREEPS: [f64; 4] = [0.03, 0.05, 0.07, 0.1];
/// Number of ramp-down start times of the grid.
pub const N_T_R: usize = 42;
/// Bisection steps per (creep, ramp) pair.
pub const REFINE_STEPS: usize = 12;

/// How the search went.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BaselineSearch {
    /// Grid points simulated.
    pub grid_points: usize,
    /// Grid points that meet the tolerance on the nominal rig.
    pub grid_passing: usize,
    /// Simulations of the refinement.
    pub refinement_simulations: usize,
    /// Settle time of the best grid point before refinement, s.
    pub best_grid_settle_time: f64,
}

/// The fastest paper law found.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Baseline {
    /// The law (`positioning`).
    pub law: Law,
    /// Its metrics on the nominal rig (at the search tolerance).
    pub nominal: Metrics,
    /// Search statistics.
    pub search: BaselineSearch,
}

fn paper_law(target: &Target, u_f: f64, ramp: f64, t_r: f64) -> Law {
    let u_p = 1.0;
    let t_a = (u_p * target.t_c).max(1e-3);
    Law::Positioning(Positioning {
        u_p,
        t_a,
        t_r: t_r.max(t_a),
        u_f,
        t_f: t_r.max(t_a) + ramp,
        y_op: target.y_op,
        tol: target.tol,
        t_c: target.t_c,
    })
}

/// Time at which a run at full opening first reaches the band `y_op - dir tol`, if it
/// does before `t_end`.
pub fn time_to_band(
    rig: &Rig,
    target: &Target,
    t_end: f64,
    opts: &SimOptions,
) -> Result<Option<f64>, SimError> {
    let law = Law::Speed {
        u_p: 1.0,
        t_a: target.t_c.max(1e-3),
    };
    let times = crate::simulate::sample_times(t_end, OUTPUT_RATE_HZ);
    let r = simulate(rig, &law, target.start(), &times, opts)?;
    let dir = target.dir();
    let level = target.y_op - dir * target.tol;
    let s = &r.samples;
    for k in 1..s.t.len() {
        let (a, b) = (dir * (s.x[k - 1][0] - level), dir * (s.x[k][0] - level));
        if a < 0.0 && b >= 0.0 {
            let f = a / (a - b);
            return Ok(Some(s.t[k - 1] + f * (s.t[k] - s.t[k - 1])));
        }
        if k == 1 && a >= 0.0 {
            return Ok(Some(0.0));
        }
    }
    Ok(None)
}

/// A passing law with its ramp-down start and metrics.
type Candidate = (f64, Law, Metrics);

fn passes(m: &Metrics, target: &Target, limits: &Limits) -> bool {
    violations(m, target, limits).is_empty()
}

/// Grid-searches the paper's law on `rig` (see the module docs) with simulations at
/// `opts`; the bisection towards the edge of feasibility runs at `refine_opts` (the
/// verifying tolerance, so the baseline does not pass by integration error alone).
/// `None` when no grid point meets the tolerance.
pub fn search(
    rig: &Rig,
    target: &Target,
    limits: &Limits,
    opts: &SimOptions,
    refine_opts: &SimOptions,
) -> Result<Option<Baseline>, Error> {
    let Some(t_reach) = time_to_band(rig, target, target.horizon, opts)? else {
        return Ok(None);
    };
    let t_a = target.t_c.max(1e-3);
    let ramps = |u_f: f64| [(1.0 - u_f) * target.t_c, 0.1, 0.25];
    let t_hi = t_reach.max(t_a * 1.001);
    let t_rs: Vec<f64> = (0..N_T_R)
        .map(|k| t_a + (t_hi - t_a) * k as f64 / (N_T_R - 1) as f64)
        .collect();
    let mut jobs = vec![];
    for (ci, &u_f) in CREEPS.iter().enumerate() {
        for (ri, &ramp) in ramps(u_f).iter().enumerate() {
            for (ti, &t_r) in t_rs.iter().enumerate() {
                jobs.push((ci, ri, ti, paper_law(target, u_f, ramp, t_r)));
            }
        }
    }
    let grid: Vec<(usize, usize, usize, Option<Metrics>)> = jobs
        .par_iter()
        .map(|(ci, ri, ti, law)| {
            // A grid point whose simulation fails simply does not pass.
            let m = evaluate(rig, law, target, opts).ok().map(|r| r.0);
            (*ci, *ri, *ti, m)
        })
        .collect();
    let grid_points = grid.len();
    let ok = |m: &Option<Metrics>| m.as_ref().is_some_and(|m| passes(m, target, limits));
    let grid_passing = grid.iter().filter(|g| ok(&g.3)).count();
    if grid_passing == 0 {
        return Ok(None);
    }
    let settle = |m: &Metrics| m.settle_time.unwrap_or(f64::INFINITY);
    let best_grid = grid
        .iter()
        .filter(|g| ok(&g.3))
        .map(|g| settle(g.3.as_ref().unwrap()))
        .fold(f64::INFINITY, f64::min);
    // Refinement: per pair, bisect between the latest passing t_r and the next one.
    let pairs: Vec<(usize, usize)> = (0..CREEPS.len())
        .flat_map(|c| (0..3).map(move |r| (c, r)))
        .collect();
    let refined: Vec<(Option<Candidate>, usize)> = pairs
        .par_iter()
        .map(|&(ci, ri)| {
            let u_f = CREEPS[ci];
            let ramp = ramps(u_f)[ri];
            let row: Vec<&(usize, usize, usize, Option<Metrics>)> =
                grid.iter().filter(|g| g.0 == ci && g.1 == ri).collect();
            let mut best: Option<Candidate> = None;
            let mut consider = |t_r: f64, m: &Metrics| {
                if passes(m, target, limits)
                    && best.as_ref().is_none_or(|b| settle(m) < settle(&b.2))
                {
                    best = Some((t_r, paper_law(target, u_f, ramp, t_r), *m));
                }
            };
            for g in &row {
                if let Some(m) = &g.3 {
                    consider(t_rs[g.2], m);
                }
            }
            let mut sims = 0;
            let last_pass = row.iter().filter(|g| ok(&g.3)).map(|g| g.2).max();
            if let Some(k) = last_pass {
                if k + 1 < t_rs.len() {
                    let (mut lo, mut hi) = (t_rs[k], t_rs[k + 1]);
                    for _ in 0..REFINE_STEPS {
                        let mid = 0.5 * (lo + hi);
                        sims += 1;
                        match evaluate(rig, &paper_law(target, u_f, ramp, mid), target, refine_opts)
                        {
                            Ok((m, _)) if passes(&m, target, limits) => {
                                consider(mid, &m);
                                lo = mid;
                            }
                            _ => hi = mid,
                        }
                    }
                }
            }
            (best, sims)
        })
        .collect();
    let refinement_simulations = refined.iter().map(|r| r.1).sum();
    let best = refined
        .into_iter()
        .filter_map(|r| r.0)
        .min_by(|a, b| settle(&a.2).total_cmp(&settle(&b.2)));
    Ok(best.map(|(_, law, m)| Baseline {
        law,
        nominal: m,
        search: BaselineSearch {
            grid_points,
            grid_passing,
            refinement_simulations,
            best_grid_settle_time: best_grid,
        },
    }))
}
