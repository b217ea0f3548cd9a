//! What one solver run ends with, whichever solver ran (Levenberg–Marquardt through the
//! search, Nelder–Mead), a point or why there is none: below both, so that neither
//! imports the other for it.

use crate::fit::evaluation::problem::{EvalError, Nominal};
use nalgebra::DVector;
use std::sync::Arc;

/// Result of one solver run.
#[derive(Debug, Clone)]
pub(crate) struct RunResult {
    pub theta: DVector<f64>,
    pub cost: f64,
    pub converged: bool,
    pub reason: String,
    pub iterations: u64,
    /// The runs at `theta` where the solver's evaluator still held them: the assessment
    /// starts from them instead of simulating the optimum again.
    pub at_end: Option<Arc<Nominal>>,
}

/// Why one solver run gave no point. The runs of a multi-start keep it beside the others'
/// results; a search in which every run failed says the first one's reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(crate) enum SolveError {
    /// Nelder–Mead's start point cannot be simulated (its cost is the failure cost).
    #[error("the start point cannot be simulated")]
    StartNotSimulated,
    /// The model cannot be evaluated at the run's end point.
    #[error("{0}")]
    Evaluation(EvalError),
    /// The solver (argmin's LM or Nelder–Mead) stopped with an error of its own, in its
    /// words: argmin's error is an `anyhow` value, which cannot be cloned with the runs.
    #[error("{0}")]
    Solver(String),
    /// Nelder–Mead ended without a best point.
    #[error("Nelder-Mead returned no point")]
    NoPoint,
}

impl From<EvalError> for SolveError {
    fn from(e: EvalError) -> SolveError {
        SolveError::Evaluation(e)
    }
}

impl SolveError {
    /// argmin's error, kept as its words.
    pub(crate) fn solver(e: argmin::core::Error) -> SolveError {
        SolveError::Solver(e.to_string())
    }
}
