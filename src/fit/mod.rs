//! Parameter identification: a bounded Levenberg–Marquardt least-squares solver ([`lm`])
//! and the linearised uncertainty analysis of its result ([`uncertainty`]).
//!
//! The two are separate because the solver only needs residuals and a Jacobian, while the
//! uncertainty analysis only needs the Jacobian and residuals at the optimum; either can be
//! used (and tested) without the other.

pub mod lm;
pub mod uncertainty;
