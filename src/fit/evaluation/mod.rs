//! The problem and its evaluation: the weighted least-squares problem, a trace's
//! replay through the model, the noise levels, the per-trace schedule and the tall
//! matrix kernels the solver and the covariance share.

pub mod noise;
pub mod problem;
pub mod replay;
pub mod schedule;
pub(crate) mod tall;
pub(crate) mod tsqr;
