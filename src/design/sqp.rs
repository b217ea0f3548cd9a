//! The design loop: a sequence of convex QPs solved by clarabel.
//!
//! At the current design `z` every scenario is simulated; forward finite differences
//! (one simulation per variable and scenario, in parallel with rayon) linearise the
//! nominal settle time, the final errors and the other constraint rows of
//! [`constraint_rows`]. The QP in the scaled step `d` (`z' = z + S d`, `S` the
//! variable scales) is
//!
//! ```text
//! min  gᵀ S d + ½ dᵀ B d + ρ Σ σ_r + μ w
//! s.t. c_r + J_r S d <= σ_r,  σ_r >= 0              (every scenario's rows, elastic)
//!      ±(e_s + J_e,s S d) / tol <= w                 (margin: worst final error)
//!      a_k · (z + S d) <= b_k                        (exact linear constraints)
//!      -Δ <= d_i <= Δ                                (trust region)
//! ```
//!
//! `B` is a damped-BFGS approximation of the Hessian of the Lagrangian (multipliers
//! from clarabel's duals); the slacks make every QP feasible, so a design that starts
//! infeasible is pulled towards feasibility by the exact `l1` penalty `ρ`. The step is
//! re-simulated and accepted when the merit `f + μ w + ρ Σ max(0, c_r)` falls by at
//! least a tenth of what the QP predicted; otherwise the trust region shrinks. The loop
//! stops when the nonlinear simulations meet every row and the step is small.
//!
//! clarabel reads only the upper triangle of `P`; the QP builder fills exactly that.

use super::admit::{all_or_first_failure, failure, Failed};
use super::metrics::{evaluate_held, Metrics};
use super::problem::{
    constraint_rows, linear_constraints, DesignVector, LinearConstraint, Problem, N_VARS,
    ROWS_PER_SCENARIO,
};
use super::target::Target;
use crate::conic::solve_conic;
use crate::error::{Error, SimError};
use crate::simulate::SimOptions;
use clarabel::algebra::CscMatrix;
use clarabel::solver::SupportedConeT;
use indicatif::ProgressBar;
use rayon::prelude::*;

/// Settings of the loop.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SqpSettings {
    /// Iteration limit (QP solves).
    pub max_iter: usize,
    /// Exact-penalty weight of a unit constraint violation, s.
    pub rho: f64,
    /// Weight of the worst final error (in units of `tol`) in the objective, s: a small
    /// margin term that centres the errors when the settle time does not mind.
    pub mu: f64,
    /// Initial trust-region radius, in variable scales.
    pub delta0: f64,
    /// Largest trust-region radius.
    pub delta_max: f64,
    /// Finite-difference step, as a fraction of each variable's scale.
    pub fd_step: f64,
    /// The loop stops when the design is feasible and the step is below this (scaled).
    pub step_tol: f64,
    /// Relative tolerance of the simulations.
    pub rtol: f64,
}

impl Default for SqpSettings {
    fn default() -> Self {
        SqpSettings {
            max_iter: 40,
            rho: 10.0,
            mu: 5.0e-3,
            delta0: 1.0,
            delta_max: 8.0,
            fd_step: 1.0e-2,
            step_tol: 2.0e-3,
            rtol: crate::simulate::DEFAULT_RTOL,
        }
    }
}

/// One iteration of the loop, for the report.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct IterRecord {
    /// Iteration number (from 1).
    pub iter: usize,
    /// Nominal settle time at the current design, s.
    pub objective: f64,
    /// Merit at the current design.
    pub merit: f64,
    /// Largest constraint row at the current design (`<= 0`: feasible).
    pub max_violation: f64,
    /// Trust-region radius used.
    pub delta: f64,
    /// Largest scaled step component.
    pub step: f64,
    /// Actual over predicted merit reduction.
    pub ratio: f64,
    /// Whether the step was accepted.
    pub accepted: bool,
    /// clarabel's solve time, s.
    pub qp_time_s: f64,
}

/// Work and outcome of the loop.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SqpStats {
    /// QP iterations of the loop.
    pub iterations: usize,
    /// clarabel solves.
    pub qp_solves: usize,
    /// clarabel's solve time of each QP, s.
    pub qp_solve_times_s: Vec<f64>,
    /// Interior-point iterations of each QP.
    pub qp_ip_iterations: Vec<u32>,
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Nonlinear simulations run.
    pub simulations: usize,
    /// Whether the loop met its stopping rule (feasible and small step).
    pub converged: bool,
    /// Why the loop stopped.
    pub reason: String,
    /// Per-iteration record.
    pub history: Vec<IterRecord>,
}

impl SqpStats {
    /// Total clarabel solve time, s.
    pub fn total_qp_time(&self) -> f64 {
        self.qp_solve_times_s.iter().sum()
    }

    pub(crate) fn absorb(&mut self, o: SqpStats) {
        self.iterations += o.iterations;
        self.qp_solves += o.qp_solves;
        self.qp_solve_times_s.extend(o.qp_solve_times_s);
        self.qp_ip_iterations.extend(o.qp_ip_iterations);
        self.accepted += o.accepted;
        self.rejected += o.rejected;
        self.simulations += o.simulations;
        self.converged = o.converged;
        self.reason = o.reason;
        let base = self.history.len();
        self.history.extend(o.history.into_iter().map(|mut h| {
            h.iter += base;
            h
        }));
    }
}

/// A design evaluated on every scenario.
#[derive(Debug, Clone)]
pub struct Point {
    /// The design vector.
    pub z: [f64; N_VARS],
    /// Metrics per scenario.
    pub metrics: Vec<Metrics>,
    /// Constraint rows, scenario-major.
    pub rows: Vec<f64>,
    /// Objective: nominal settle time (see [`objective`]).
    pub f: f64,
}

impl Point {
    /// Largest constraint row.
    pub fn max_violation(&self) -> f64 {
        self.rows.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    fn errs(&self, tol: f64) -> Vec<f64> {
        self.metrics
            .iter()
            .map(|m| m.centre_error() / tol)
            .collect()
    }
}

/// The objective of one nominal simulation: its settle time; when the load ends outside
/// the band (no settle time), the instant the throttle is closed, a continuous stand-in
/// that the penalty on the final error dominates anyway.
pub fn objective(m: &Metrics, target: &Target) -> f64 {
    m.settle_time
        .or(m.t_closed)
        .unwrap_or(target.horizon + LOCK_FALLBACK)
}

const LOCK_FALLBACK: f64 = 1.0;

/// Evaluates a design on every scenario (in parallel).
pub fn evaluate_point(
    problem: &Problem,
    z: &[f64; N_VARS],
    opts: &SimOptions,
) -> Result<Point, Failed> {
    let law = DesignVector::from_array(z).law(&problem.target);
    let runs: Vec<Result<Metrics, SimError>> = problem
        .scenarios
        .par_iter()
        .map(|s| evaluate_held(&s.rig, &law, &problem.target, problem.hold, opts).map(|r| r.0))
        .collect();
    let metrics = all_or_first_failure(runs, |k| k)?;
    Ok(point_of(problem, *z, metrics))
}

fn point_of(problem: &Problem, z: [f64; N_VARS], metrics: Vec<Metrics>) -> Point {
    let rows = metrics
        .iter()
        .flat_map(|m| constraint_rows(m, &problem.target, &problem.limits, &problem.margins))
        .collect();
    let f = objective(&metrics[0], &problem.target);
    Point {
        z,
        metrics,
        rows,
        f,
    }
}

/// Finite-difference linearisation at a point.
#[derive(Debug, Clone)]
struct Linearization {
    /// Objective gradient (unscaled variables).
    g: [f64; N_VARS],
    /// Row gradients.
    jr: Vec<[f64; N_VARS]>,
    /// Final-error gradients, in units of tol.
    je: Vec<[f64; N_VARS]>,
}

fn satisfies(lin: &[LinearConstraint], z: &[f64; N_VARS]) -> bool {
    lin.iter().all(|c| {
        let lhs: f64 = c.a.iter().zip(z).map(|(a, z)| a * z).sum();
        lhs <= c.b + 1e-12
    })
}

/// Slack, in the units of [`constraint_rows`], that a scenario keeps on every row it can
/// approach (final error, pressures, the closing deadline, the closing gap) to count as
/// *quiet* at a point: its final error within ±0.5 tol (the rows are `±e − 0.9`), its
/// pressures 0.4 bar inside the margins, its close 40 ms before the deadline and at least
/// 4 ms after the ramp down. The valve row is left out: while the close starts after the
/// ramp down (gap ≥ 4 ms), it is the linear function `u_creep t_c − ramp_close` of the
/// design, the same in every scenario and exact under a secant update.
///
/// A quiet scenario is not re-linearised by finite differences at the next point (seven
/// simulations saved); its rows' gradients are carried by a Broyden secant update from its
/// own simulated rows at the two points. Why that is safe: a quiet scenario is still
/// simulated at every trial point, so the merit that accepts or rejects a step is exact,
/// and it is re-linearised as soon as it leaves this slack; only the QP's model of rows
/// far from binding is approximate. Every design is then verified on every scenario at
/// the tight tolerance ([`super::design`]).
pub const QUIET_SLACK: f64 = 0.4;

/// Whether a scenario's rows (one scenario's slice of [`Point::rows`]) keep
/// [`QUIET_SLACK`] on every row it can approach.
pub fn quiet(rows: &[f64]) -> bool {
    rows.iter()
        .enumerate()
        .all(|(k, r)| k == VALVE_ROW || *r <= -QUIET_SLACK)
}

/// Index of the valve-speed row among a scenario's rows (see [`QUIET_SLACK`]).
const VALVE_ROW: usize = 4;

/// The secant (Broyden) update of a gradient `j` (unscaled) for a change `dc` of its
/// function over the step `dz`, in the scaled variables where the trust region is round.
fn secant(j: &mut [f64; N_VARS], dz: &[f64; N_VARS], dc: f64) {
    let s = DesignVector::scales();
    let sd: Vec<f64> = (0..N_VARS).map(|i| dz[i] / s[i]).collect();
    let ss: f64 = sd.iter().map(|x| x * x).sum();
    if ss <= 1e-300 {
        return;
    }
    let pred: f64 = (0..N_VARS).map(|i| j[i] * s[i] * sd[i]).sum();
    let r = (dc - pred) / ss;
    for i in 0..N_VARS {
        j[i] += r * sd[i] / s[i];
    }
}

/// The linearisation at `p`: finite differences for every scenario, or, given the
/// previous point and its linearisation, for the nominal rig and every scenario that is
/// not [`quiet`] at `p`, the others by [`secant`] updates.
fn linearize(
    problem: &Problem,
    p: &Point,
    opts: &SimOptions,
    fd_step: f64,
    sims: &mut usize,
    prev: Option<(&Point, &Linearization)>,
) -> Result<Linearization, Failed> {
    let scales = DesignVector::scales();
    let lin = linear_constraints(&problem.target);
    // Step per variable: forward unless that leaves the linear constraints.
    let steps: Vec<f64> = (0..N_VARS)
        .map(|i| {
            let h = fd_step * scales[i];
            let mut zp = p.z;
            zp[i] += h;
            if satisfies(&lin, &zp) {
                h
            } else {
                -h
            }
        })
        .collect();
    let ns = problem.scenarios.len();
    let rows_of = |s: usize| &p.rows[s * ROWS_PER_SCENARIO..(s + 1) * ROWS_PER_SCENARIO];
    let fresh: Vec<bool> = (0..ns)
        .map(|s| prev.is_none() || s == 0 || !quiet(rows_of(s)))
        .collect();
    let jobs: Vec<(usize, usize)> = (0..N_VARS)
        .flat_map(|i| (0..ns).filter(|&s| fresh[s]).map(move |s| (i, s)))
        .collect();
    let target = problem.target;
    let runs: Vec<Result<Metrics, SimError>> = jobs
        .par_iter()
        .map(|&(i, s)| {
            let mut z = p.z;
            z[i] += steps[i];
            let law = DesignVector::from_array(&z).law(&target);
            let rig = &problem.scenarios[s].rig;
            evaluate_held(rig, &law, &target, problem.hold, opts).map(|r| r.0)
        })
        .collect();
    let results = all_or_first_failure(runs, |k| jobs[k].1)?;
    *sims += jobs.len();
    let nr = ns * ROWS_PER_SCENARIO;
    let mut g = [0.0; N_VARS];
    let mut jr = vec![[0.0; N_VARS]; nr];
    let mut je = vec![[0.0; N_VARS]; ns];
    let tol = target.tol;
    if let Some((pp, pl)) = prev {
        let dz: [f64; N_VARS] = std::array::from_fn(|i| p.z[i] - pp.z[i]);
        for s in (0..ns).filter(|&s| !fresh[s]) {
            for k in 0..ROWS_PER_SCENARIO {
                let idx = s * ROWS_PER_SCENARIO + k;
                jr[idx] = pl.jr[idx];
                secant(&mut jr[idx], &dz, p.rows[idx] - pp.rows[idx]);
            }
            je[s] = pl.je[s];
            let de = (p.metrics[s].centre_error() - pp.metrics[s].centre_error()) / tol;
            secant(&mut je[s], &dz, de);
        }
    }
    let nf = fresh.iter().filter(|f| **f).count();
    let col: Vec<usize> = (0..ns)
        .scan(0usize, |k, s| {
            let c = *k;
            *k += usize::from(fresh[s]);
            Some(c)
        })
        .collect();
    for i in 0..N_VARS {
        let h = steps[i];
        let per = &results[i * nf..(i + 1) * nf];
        let m0 = &p.metrics[0];
        let m1 = &per[0];
        g[i] = match (m0.settle_time, m1.settle_time) {
            (Some(a), Some(b)) => (b - a) / h,
            _ => match (m0.t_closed, m1.t_closed) {
                (Some(a), Some(b)) => (b - a) / h,
                _ => 0.0,
            },
        };
        for s in (0..ns).filter(|&s| fresh[s]) {
            let m = &per[col[s]];
            let rows = constraint_rows(m, &target, &problem.limits, &problem.margins);
            for (k, r) in rows.iter().enumerate() {
                let idx = s * ROWS_PER_SCENARIO + k;
                jr[idx][i] = (r - p.rows[idx]) / h;
            }
            je[s][i] = (m.centre_error() - p.metrics[s].centre_error()) / (tol * h);
        }
    }
    Ok(Linearization { g, jr, je })
}

/// Merit of a point: objective, margin term and exact penalty.
fn merit(p: &Point, tol: f64, st: &SqpSettings) -> f64 {
    let w = p.errs(tol).iter().map(|e| e.abs()).fold(0.0, f64::max);
    let pen: f64 = p.rows.iter().map(|r| r.max(0.0)).sum();
    p.f + st.mu * w + st.rho * pen
}

/// The QP model of the merit at scaled step `d`.
fn model(
    p: &Point,
    l: &Linearization,
    b: &[[f64; N_VARS]; N_VARS],
    d: &[f64; N_VARS],
    tol: f64,
    st: &SqpSettings,
) -> f64 {
    let s = DesignVector::scales();
    let dz: Vec<f64> = (0..N_VARS).map(|i| s[i] * d[i]).collect();
    let dot = |a: &[f64; N_VARS]| -> f64 { a.iter().zip(&dz).map(|(x, y)| x * y).sum() };
    let mut q = 0.0;
    for i in 0..N_VARS {
        for j in 0..N_VARS {
            q += 0.5 * d[i] * b[i][j] * d[j];
        }
    }
    let errs = p.errs(tol);
    let w = errs
        .iter()
        .zip(&l.je)
        .map(|(e, j)| (e + dot(j)).abs())
        .fold(0.0, f64::max);
    let pen: f64 = p
        .rows
        .iter()
        .zip(&l.jr)
        .map(|(r, j)| (r + dot(j)).max(0.0))
        .sum();
    p.f + dot(&l.g) + q + st.mu * w + st.rho * pen
}

/// Solution of one QP.
struct QpOut {
    d: [f64; N_VARS],
    /// Duals of the nonlinear rows.
    lam: Vec<f64>,
    /// Duals of the margin rows (+, -) per scenario.
    nu: Vec<(f64, f64)>,
    time: f64,
    ip_iters: u32,
}

/// Builds and solves the QP of the module docs with clarabel.
fn solve_qp(
    problem: &Problem,
    p: &Point,
    l: &Linearization,
    b: &[[f64; N_VARS]; N_VARS],
    delta: f64,
    st: &SqpSettings,
) -> Result<QpOut, String> {
    let s = DesignVector::scales();
    let tol = problem.target.tol;
    let nr = p.rows.len();
    let ns = p.metrics.len();
    let nx = N_VARS + nr + 1;
    let iw = N_VARS + nr;
    // P: upper triangle of the d-block only.
    let mut pm = vec![vec![0.0; nx]; nx];
    for i in 0..N_VARS {
        for j in i..N_VARS {
            pm[i][j] = b[i][j];
        }
    }
    let mut q = vec![0.0; nx];
    for i in 0..N_VARS {
        q[i] = l.g[i] * s[i];
    }
    for qi in q.iter_mut().take(iw).skip(N_VARS) {
        *qi = st.rho;
    }
    q[iw] = st.mu;
    let mut a: Vec<Vec<f64>> = vec![];
    let mut rhs: Vec<f64> = vec![];
    // Nonlinear rows, elastic.
    for r in 0..nr {
        let mut row = vec![0.0; nx];
        for i in 0..N_VARS {
            row[i] = l.jr[r][i] * s[i];
        }
        row[N_VARS + r] = -1.0;
        a.push(row);
        rhs.push(-p.rows[r]);
    }
    // Slacks nonnegative.
    for r in 0..nr {
        let mut row = vec![0.0; nx];
        row[N_VARS + r] = -1.0;
        a.push(row);
        rhs.push(0.0);
    }
    // Margin rows.
    let errs = p.errs(tol);
    for (je, e) in l.je.iter().zip(&errs) {
        for sign in [1.0, -1.0] {
            let mut row = vec![0.0; nx];
            for i in 0..N_VARS {
                row[i] = sign * je[i] * s[i];
            }
            row[iw] = -1.0;
            a.push(row);
            rhs.push(-sign * e);
        }
    }
    // Exact linear constraints.
    for c in linear_constraints(&problem.target) {
        let mut row = vec![0.0; nx];
        for i in 0..N_VARS {
            row[i] = c.a[i] * s[i];
        }
        let lhs: f64 = c.a.iter().zip(&p.z).map(|(a, z)| a * z).sum();
        a.push(row);
        rhs.push((c.b - lhs).max(0.0));
    }
    // Trust region.
    for i in 0..N_VARS {
        for sign in [1.0, -1.0] {
            let mut row = vec![0.0; nx];
            row[i] = sign;
            a.push(row);
            rhs.push(delta);
        }
    }
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(finite(&q) && finite(&rhs) && a.iter().all(|r| finite(r)) && pm.iter().all(|r| finite(r)))
    {
        return Err("the linearisation is not finite (a simulation metric is NaN)".into());
    }
    let pc = CscMatrix::from(&pm);
    let ac = CscMatrix::from(&a);
    let cones = [SupportedConeT::NonnegativeConeT(a.len())];
    let sol = solve_conic(&pc, &q, &ac, &rhs, &cones, 200).map_err(|e| e.to_string())?;
    let mut d = [0.0; N_VARS];
    d.copy_from_slice(&sol.x[..N_VARS]);
    let lam = sol.z[..nr].to_vec();
    let off = 2 * nr;
    let nu = (0..ns)
        .map(|k| (sol.z[off + 2 * k], sol.z[off + 2 * k + 1]))
        .collect();
    Ok(QpOut {
        d,
        lam,
        nu,
        time: sol.solve_time,
        ip_iters: sol.iterations,
    })
}

/// Gradient of the Lagrangian in scaled variables for given multipliers.
fn lagrangian_grad(l: &Linearization, lam: &[f64], nu: &[(f64, f64)]) -> [f64; N_VARS] {
    let s = DesignVector::scales();
    let mut g = [0.0; N_VARS];
    for i in 0..N_VARS {
        let mut v = l.g[i];
        for (r, lr) in lam.iter().enumerate() {
            v += lr * l.jr[r][i];
        }
        for (k, (np, nm)) in nu.iter().enumerate() {
            v += (np - nm) * l.je[k][i];
        }
        g[i] = v * s[i];
    }
    g
}

/// Damped BFGS update (Powell) of `b` with step `sd` and gradient change `y`.
fn bfgs(b: &mut [[f64; N_VARS]; N_VARS], sd: &[f64; N_VARS], y: &[f64; N_VARS]) {
    let mut bs = [0.0; N_VARS];
    for i in 0..N_VARS {
        for j in 0..N_VARS {
            bs[i] += b[i][j] * sd[j];
        }
    }
    let sbs: f64 = sd.iter().zip(&bs).map(|(a, b)| a * b).sum();
    let sy: f64 = sd.iter().zip(y).map(|(a, b)| a * b).sum();
    if sbs <= 1e-300 {
        return;
    }
    let theta = if sy >= 0.2 * sbs {
        1.0
    } else {
        0.8 * sbs / (sbs - sy)
    };
    let mut r = [0.0; N_VARS];
    for i in 0..N_VARS {
        r[i] = theta * y[i] + (1.0 - theta) * bs[i];
    }
    let sr: f64 = sd.iter().zip(&r).map(|(a, b)| a * b).sum();
    if sr <= 1e-300 {
        return;
    }
    for i in 0..N_VARS {
        for j in 0..N_VARS {
            b[i][j] += r[i] * r[j] / sr - bs[i] * bs[j] / sbs;
        }
    }
    // Keep it symmetric and bounded away from singular.
    let old = *b;
    for (i, row) in b.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = 0.5 * (old[i][j] + old[j][i]);
        }
        row[i] = row[i].max(1e-9);
    }
}

/// Makes a design meet the exact linear constraints (the QP meets them only to its
/// tolerance): clamps openings, lengthens ramps to the valve's speed, orders triggers.
/// Values within the QP's tolerance of a bound are put on it, so a controller file says
/// `u = 1.0` and `ramp = 0.03` rather than `0.99999999994`.
pub fn repair(z: &mut [f64; N_VARS], target: &Target) {
    let t_c = target.t_c;
    let snap = |v: f64, bound: f64, eps: f64| if (v - bound).abs() <= eps { bound } else { v };
    z[0] = snap(z[0], 1.0, 1e-7).clamp(super::problem::U_CREEP_MIN, 1.0);
    z[1] = snap(z[1], z[0] * t_c, 1e-8);
    z[4] = snap(z[4], (z[0] - z[3]) * t_c, 1e-8);
    z[6] = snap(z[6], z[3] * t_c, 1e-8);
    z[3] = z[3].clamp(super::problem::U_CREEP_MIN, z[0]);
    z[2] = z[2].clamp(0.0, target.travel());
    z[5] = z[5].clamp(0.0, z[2]);
    z[1] = z[1].max(z[0] * t_c).clamp(0.0, target.horizon);
    z[4] = z[4].max((z[0] - z[3]) * t_c).clamp(0.0, target.horizon);
    z[6] = z[6].max(z[3] * t_c).clamp(0.0, target.horizon);
}

/// A feasible loop stops when [`STALL_STEPS`] accepted steps in a row each lower the merit
/// by less than this, s: 0.1 ms of nominal settle time, the last digit DESIGN.toml
/// reports it to, is no gain worth another pass over the scenarios (a tail of such steps
/// is the quasi-Newton model creeping along an active constraint).
pub const STALL_GAIN: f64 = 1.0e-4;
/// Accepted steps of less than [`STALL_GAIN`] in a row that stop the loop.
pub const STALL_STEPS: usize = 3;

/// Runs the loop from `z0`. A simulation failure at the start is an error naming the
/// scenario (status 2); one at a trial step only shrinks the trust region.
pub fn solve(
    problem: &Problem,
    z0: DesignVector,
    st: &SqpSettings,
    progress: Option<&ProgressBar>,
) -> Result<(DesignVector, Point, SqpStats), Error> {
    solve_warm(problem, z0, st, progress, &mut None)
}

/// The quasi-Newton curvature a loop ends with, to start the next round from: a round
/// that adds scenarios, or the polish at the tight tolerance, starts from the last
/// round's solution *and* its Hessian model instead of a scaled identity, so it does not
/// spend its first steps relearning the curvature of the same design variables.
pub type Curvature = [[f64; N_VARS]; N_VARS];

/// [`solve`], starting from `warm`'s curvature when there is one, and leaving the final
/// curvature there.
pub fn solve_warm(
    problem: &Problem,
    z0: DesignVector,
    st: &SqpSettings,
    progress: Option<&ProgressBar>,
    warm: &mut Option<Curvature>,
) -> Result<(DesignVector, Point, SqpStats), Error> {
    // The bar counts simulations; it is told after each batch how many ran since.
    let mut told = 0usize;
    let mut tell = |stats: &SqpStats| {
        if let Some(pb) = progress {
            pb.inc((stats.simulations - told) as u64);
        }
        told = stats.simulations;
    };
    let opts = SimOptions {
        rtol: st.rtol,
        ..Default::default()
    };
    let tol = problem.target.tol;
    let mut stats = SqpStats::default();
    let mut z = z0.to_array();
    repair(&mut z, &problem.target);
    let named = |f: Failed, during: &str| failure(&problem.scenarios[f.index], during, &f.error);
    let mut p = evaluate_point(problem, &z, &opts)
        .map_err(|f| named(f, "under the design loop's starting law"))?;
    stats.simulations += problem.scenarios.len();
    let mut lin = linearize(problem, &p, &opts, st.fd_step, &mut stats.simulations, None)
        .map_err(|f| named(f, "while the design loop linearises its starting law"))?;
    tell(&stats);
    let mut b = warm.unwrap_or_else(|| {
        let mut b = [[0.0; N_VARS]; N_VARS];
        for (i, row) in b.iter_mut().enumerate() {
            row[i] = 1e-3;
        }
        b
    });
    let mut delta = st.delta0;
    let mut small_gains = 0usize;
    stats.reason = "iteration limit".into();
    for it in 1..=st.max_iter {
        stats.iterations = it;
        let qp = match solve_qp(problem, &p, &lin, &b, delta, st) {
            Ok(q) => q,
            Err(e) => {
                stats.reason = e;
                break;
            }
        };
        stats.qp_solves += 1;
        stats.qp_solve_times_s.push(qp.time);
        stats.qp_ip_iterations.push(qp.ip_iters);
        let d = qp.d;
        let dn = d.iter().map(|x| x.abs()).fold(0.0, f64::max);
        let phi = merit(&p, tol, st);
        let pred = phi - model(&p, &lin, &b, &d, tol, st);
        let feasible = p.max_violation() <= 0.0;
        let mut rec = IterRecord {
            iter: it,
            objective: p.f,
            merit: phi,
            max_violation: p.max_violation(),
            delta,
            step: dn,
            ratio: f64::NAN,
            accepted: false,
            qp_time_s: qp.time,
        };
        if feasible && (dn < st.step_tol || pred < 1e-7) {
            stats.history.push(rec);
            stats.converged = true;
            stats.reason = "feasible and the step is small".into();
            break;
        }
        if pred <= 0.0 {
            stats.history.push(rec);
            stats.reason = "the QP predicts no further progress".into();
            break;
        }
        let sc = DesignVector::scales();
        let mut zn = p.z;
        for i in 0..N_VARS {
            zn[i] += sc[i] * d[i];
        }
        repair(&mut zn, &problem.target);
        let trial = evaluate_point(problem, &zn, &opts);
        stats.simulations += problem.scenarios.len();
        let mut accepted = false;
        if let Ok(trial) = trial {
            let ared = phi - merit(&trial, tol, st);
            let ratio = ared / pred;
            rec.ratio = ratio;
            if ratio >= 0.1 {
                let prev = Some((&p, &lin));
                match linearize(
                    problem,
                    &trial,
                    &opts,
                    st.fd_step,
                    &mut stats.simulations,
                    prev,
                ) {
                    Ok(nl) => {
                        let g_old = lagrangian_grad(&lin, &qp.lam, &qp.nu);
                        let g_new = lagrangian_grad(&nl, &qp.lam, &qp.nu);
                        let mut sd = [0.0; N_VARS];
                        let mut y = [0.0; N_VARS];
                        for i in 0..N_VARS {
                            sd[i] = (trial.z[i] - p.z[i]) / sc[i];
                            y[i] = g_new[i] - g_old[i];
                        }
                        bfgs(&mut b, &sd, &y);
                        small_gains = if ared < STALL_GAIN && trial.max_violation() <= 0.0 {
                            small_gains + 1
                        } else {
                            0
                        };
                        lin = nl;
                        p = trial;
                        accepted = true;
                        if ratio > 0.75 && dn > 0.9 * delta {
                            delta = (2.0 * delta).min(st.delta_max);
                        }
                    }
                    Err(_) => accepted = false,
                }
            }
        }
        rec.accepted = accepted;
        stats.history.push(rec);
        tell(&stats);
        if small_gains >= STALL_STEPS {
            stats.accepted += 1;
            stats.converged = true;
            stats.reason = "feasible and the merit stalls".into();
            break;
        }
        if accepted {
            stats.accepted += 1;
        } else {
            stats.rejected += 1;
            delta = 0.3 * dn.min(delta);
            if delta < 1e-4 {
                stats.converged = p.max_violation() <= 0.0;
                stats.reason = "trust region collapsed".into();
                break;
            }
        }
    }
    *warm = Some(b);
    Ok((DesignVector::from_array(&p.z), p, stats))
}

/// Runs [`solve_warm`] from `warm`'s curvature (which it updates) and then, if needed, a
/// few more iterations at a tighter tolerance; merges the statistics.
pub fn solve_and_polish_warm(
    problem: &Problem,
    z0: DesignVector,
    st: &SqpSettings,
    polish: Option<SqpSettings>,
    accept: impl Fn(&DesignVector) -> Result<bool, Error>,
    progress: Option<&ProgressBar>,
    warm: &mut Option<Curvature>,
) -> Result<(DesignVector, SqpStats), Error> {
    let (z, _, mut stats) = solve_warm(problem, z0, st, progress, warm)?;
    if accept(&z)? {
        return Ok((z, stats));
    }
    if let Some(pst) = polish {
        let (z2, _, s2) = solve_warm(problem, z, &pst, progress, warm)?;
        stats.absorb(s2);
        return Ok((z2, stats));
    }
    Ok((z, stats))
}
