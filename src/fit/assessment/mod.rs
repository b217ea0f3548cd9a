//! The verdict on a fit: the assessment of its intervals and parameters, the
//! misfit of the worst trace, the per-trace quality and the validation on held-out
//! traces.

pub mod assess;
pub mod misfit;
pub mod quality;
pub(crate) mod validate;
