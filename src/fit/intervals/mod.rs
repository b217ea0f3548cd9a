//! The uncertainty at the optimum: the linearised covariance and intervals, the
//! between-trace covariance, profile likelihoods, leverage, residual whiteness and the
//! score tests of the fixed parameters.

pub mod between;
pub mod leverage;
pub mod per_trace;
pub mod profile;
pub mod score;
pub mod uncertainty;
pub mod whiteness;
