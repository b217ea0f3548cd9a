//! The fitter as the calibrator sees it: the names it uses, re-exported from
//! [`crate::fit`], so the batch code depends on one narrow surface.

pub use crate::fit::select::{parse_effects, select};
pub use crate::fit::{
    fit, replay, replay_fitted, write_fit_json, FitOutcome, FitSettings, TraceFit,
};
