//! The Nelder–Mead alternative: argmin's [`NelderMead`] on the same weighted cost
//! `½‖r‖²` (bounds by projection plus a penalty, failed simulations as a huge cost), with
//! restarts, and the uncertainty from a final Jacobian like any other fit.
//!
//! Stopping: a run ends when the standard deviation of the cost over the simplex falls
//! below `1e-4·s²` (`s² = 2·cost/n`, the residual variance: a cost spread that small moves
//! the parameters by about 1% of their standard error). A simplex can collapse before it
//! reaches the minimum, so the search restarts from the best point with a fresh simplex
//! until a restart gains less than `1e-3·s²` (at most 6 runs).

use super::run::RunResult;
use super::run::SolveError;
use crate::fit::evaluation::problem::{Evaluator, FAILED_COST, Y0_UNIT};
use argmin::core::{CostFunction, Error, Executor, State, TerminationReason};
use argmin::solver::neldermead::NelderMead;
use nalgebra::DVector;

struct Cost<'e, 'a>(&'e Evaluator<'a>);

impl CostFunction for Cost<'_, '_> {
    type Param = DVector<f64>;
    type Output = f64;
    fn cost(&self, x: &DVector<f64>) -> Result<f64, Error> {
        self.0.cost(x)
    }
}

/// Nelder–Mead from full θ `x0` on the active coordinates of `ev`.
pub(crate) fn nelder_mead(
    ev: Evaluator<'_>,
    x0: &DVector<f64>,
    max_iters: usize,
) -> Result<RunResult, SolveError> {
    let nf = ev.setup.free.len();
    let mut x = ev.reduce(x0);
    let n = x.len();
    let m = ev.setup.m.max(1) as f64;
    let mut cost = ev.cost(&x).map_err(SolveError::solver)?;
    if cost >= FAILED_COST {
        return Err(SolveError::StartNotSimulated);
    }
    // Initial simplex edges: 10% for parameters, 0.05 mm for y0.
    let edge: Vec<f64> = ev
        .active
        .iter()
        .map(|&i| if i < nf { 0.1 } else { 0.05e-3 / Y0_UNIT })
        .collect();
    let mut iters = 0u64;
    let mut converged = false;
    let mut reason = String::new();
    for restart in 0..6 {
        let left = (max_iters as u64).saturating_sub(iters);
        if left == 0 {
            reason = format!("not converged: iteration limit ({max_iters}) reached");
            converged = false;
            break;
        }
        let scale = 1.0 / (1.0 + restart as f64);
        let mut simplex = vec![x.clone()];
        for (j, e) in edge.iter().enumerate() {
            let mut v = x.clone();
            v[j] += e * scale;
            simplex.push(v);
        }
        let s2 = 2.0 * cost / m;
        let sd_tol = (1e-4 * s2).max(1e-300);
        let solver = NelderMead::new(simplex)
            .with_sd_tolerance(sd_tol)
            .map_err(SolveError::solver)?;
        let res = Executor::new(Cost(&ev), solver)
            .configure(|s| s.max_iters(left))
            .run()
            .map_err(SolveError::solver)?;
        let st = res.state();
        iters += st.get_iter();
        let c = st.get_best_cost();
        let Some(p) = st.get_best_param().cloned() else {
            return Err(SolveError::NoPoint);
        };
        let gain = cost - c;
        let done_here = matches!(
            st.get_termination_reason(),
            Some(TerminationReason::SolverConverged)
        );
        if c < cost {
            x = p;
            cost = c;
        }
        if !done_here {
            reason = format!("not converged: iteration limit ({max_iters}) reached");
            converged = false;
            break;
        }
        converged = true;
        reason = format!(
            "converged (Nelder-Mead): cost spread below {sd_tol:.3e} after {} restart(s)",
            restart
        );
        if gain < 1e-3 * s2 {
            break;
        }
        if restart == 5 {
            reason = "not converged: Nelder-Mead restarts kept improving the cost".into();
            converged = false;
        }
    }
    let _ = n;
    // Project onto the bounds (the penalty keeps the optimum inside or on them).
    let th = ev.full(&x);
    let lo = ev.setup.lower();
    let hi = ev.setup.upper();
    let th = DVector::from_iterator(th.len(), (0..th.len()).map(|i| th[i].clamp(lo[i], hi[i])));
    let cost = 0.5 * ev.residuals(&th)?.norm_squared();
    Ok(RunResult {
        at_end: ev.cached(&th),
        theta: th,
        cost,
        converged,
        reason,
        iterations: iters,
    })
}
