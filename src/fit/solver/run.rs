//! What one solver run ends with, whichever solver ran (Levenberg–Marquardt through the
//! search, Nelder–Mead): below both, so that neither imports the other for it.

use crate::fit::evaluation::problem::Nominal;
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
