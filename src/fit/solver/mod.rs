//! The search: the bounded Levenberg–Marquardt solver, the Nelder–Mead driver, the
//! multi-start points and the search that runs them on the problem.

pub mod lm;
pub mod multistart;
pub mod nm;
pub(crate) mod run;
pub mod search;
