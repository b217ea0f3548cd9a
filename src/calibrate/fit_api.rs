//! The fitter as the calibrator runs it: its entry points, re-exported from
//! [`crate::fit`], so the batch code runs fits through one narrow surface (the fit's
//! vocabulary types it imports from `crate::fit` directly).

pub use crate::fit::select::parse_effects;
pub use crate::fit::selection::entry::select;
pub use crate::fit::{
    fit, replay, replay_fitted, write_fit_json, FitOutcome, FitSettings, TraceFit,
};
