//! The one door to clarabel: a cone program `min ½xᵀPx + qᵀx` subject to `Ax + s = b`,
//! `s` in a product of cones, solved quietly, with typed errors.
//!
//! Two rooms solve cone programs: `design`'s sequence of QPs (docs/design.md) and `plan`'s
//! approximate experiment design (docs/plan.md, "Stage 1, convex"). Both go through
//! [`solve_conic`], so the solver's settings, its status handling and the shape of its
//! failures live in one place. clarabel reads only the upper triangle of `P`: callers
//! build exactly that.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// Why a cone program has no solution to offer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConicError {
    /// clarabel refused its settings (a programming error on our side).
    #[error("clarabel refused its settings: {0}")]
    Settings(String),
    /// clarabel refused the problem data (dimensions of `P`, `A`, `b` and the cones that
    /// do not agree, or data that are not finite).
    #[error("clarabel refused the problem: {0}")]
    Setup(String),
    /// The interior-point method stopped without a solution: primal or dual infeasible,
    /// the iteration or time limit, numerical trouble.
    #[error("clarabel stopped with status {status:?} after {iterations} iterations")]
    NotSolved {
        /// clarabel's status at termination.
        status: SolverStatus,
        /// Interior-point iterations taken.
        iterations: u32,
    },
}

/// The primal and dual solution of a cone program.
#[derive(Debug, Clone)]
pub struct ConicSolution {
    /// The primal solution.
    pub x: Vec<f64>,
    /// The dual solution (one multiplier per row of `A`).
    pub z: Vec<f64>,
    /// Interior-point iterations taken.
    pub iterations: u32,
    /// clarabel's own solve time, seconds.
    pub solve_time: f64,
}

/// Solves the cone program quietly within `max_iter` interior-point iterations. "Solved"
/// and "almost solved" (clarabel's reduced-accuracy tolerances met) are solutions; any
/// other status is [`ConicError::NotSolved`].
pub fn solve_conic(
    p: &CscMatrix<f64>,
    q: &[f64],
    a: &CscMatrix<f64>,
    b: &[f64],
    cones: &[SupportedConeT<f64>],
    max_iter: u32,
) -> Result<ConicSolution, ConicError> {
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(max_iter)
        .build()
        .map_err(|e| ConicError::Settings(format!("{e:?}")))?;
    let mut solver = DefaultSolver::new(p, q, a, b, cones, settings)
        .map_err(|e| ConicError::Setup(e.to_string()))?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(ConicSolution {
            x: sol.x.clone(),
            z: sol.z.clone(),
            iterations: sol.iterations,
            solve_time: sol.solve_time,
        }),
        status => Err(ConicError::NotSolved {
            status,
            iterations: sol.iterations,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `min x₀ + x₁` with `x ≥ 1` componentwise: the optimum is (1, 1).
    #[test]
    fn a_small_lp_is_solved() {
        let p = CscMatrix::new_from_triplets(2, 2, vec![], vec![], vec![]);
        let a = CscMatrix::new_from_triplets(2, 2, vec![0, 1], vec![0, 1], vec![-1.0, -1.0]);
        let sol = solve_conic(
            &p,
            &[1.0, 1.0],
            &a,
            &[-1.0, -1.0],
            &[SupportedConeT::NonnegativeConeT(2)],
            50,
        )
        .unwrap();
        assert!((sol.x[0] - 1.0).abs() < 1e-7 && (sol.x[1] - 1.0).abs() < 1e-7);
    }

    /// `min x` with `x ≥ 1` and `x ≤ 0`: infeasible, a typed error and not a panic.
    #[test]
    fn an_infeasible_program_is_a_typed_error() {
        let p = CscMatrix::new_from_triplets(1, 1, vec![], vec![], vec![]);
        let a = CscMatrix::new_from_triplets(2, 1, vec![0, 1], vec![0, 0], vec![-1.0, 1.0]);
        let e = solve_conic(
            &p,
            &[1.0],
            &a,
            &[-1.0, 0.0],
            &[SupportedConeT::NonnegativeConeT(2)],
            50,
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                ConicError::NotSolved {
                    status: SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible,
                    ..
                }
            ),
            "{e:?}"
        );
    }

    /// Dimensions that do not agree are refused at setup.
    #[test]
    fn mismatched_dimensions_are_refused_at_setup() {
        let p = CscMatrix::new_from_triplets(1, 1, vec![], vec![], vec![]);
        let a = CscMatrix::new_from_triplets(1, 1, vec![0], vec![0], vec![1.0]);
        let e = solve_conic(
            &p,
            &[1.0, 2.0],
            &a,
            &[0.0],
            &[SupportedConeT::NonnegativeConeT(1)],
            50,
        )
        .unwrap_err();
        assert!(matches!(e, ConicError::Setup(_)), "{e:?}");
    }
}
