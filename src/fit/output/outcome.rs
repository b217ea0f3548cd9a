//! The result of a fit as FIT.json holds it: [`FitOutcome`] and its parts. Plain data,
//! serialised and read back by [`super::json`]; nothing here computes.
//!
//! Reading is lenient: every field has a default (NaN for numbers, "none" for lists), so
//! a FIT.json from an older version, or one a person wrote by hand with just `params`
//! (`value` and `stderr` or `ci95`) and `correlation`, reads into the same type; whoever
//! needs a field checks it (see `design`'s use of a fit's covariance).

use crate::fit::evaluation::problem::{self, Setup};
use crate::fit::intervals::uncertainty::FINAL_FD_STEP;
use crate::fit::vocabulary::nullable;
pub use crate::fit::vocabulary::records::{
    Ci95Method, Correlation, ParamEstimate, Profile, StartSummary, TraceFit,
};
use crate::fit::vocabulary::settings::{FitSettings, SettingsRecord};
use crate::fit::vocabulary::verdict::{Verdict, Warning};
use std::collections::BTreeMap;

/// The result of a fit (FIT.json).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FitOutcome {
    /// The verdict: `ok`, `fitted-with-warnings` (a parameter on a bound or not
    /// determined), `mismatch` (a trace the model does not explain), `not-converged`
    /// (see [`crate::fit::vocabulary::verdict`]).
    pub status: Verdict,
    /// Fitted parameters by name.
    pub params: BTreeMap<String, ParamEstimate>,
    /// Their correlation matrix (`null` is read as none).
    #[serde(deserialize_with = "nullable::or_default")]
    pub correlation: Correlation,
    /// RMSE of the position over all traces, m.
    #[serde(deserialize_with = "nullable::f64")]
    pub rmse_position_m: f64,
    /// Whether the solver met its convergence test.
    pub converged: bool,
    /// Why the solver stopped.
    pub reason: String,
    /// Per-trace fit quality.
    pub traces: Vec<TraceFit>,
    /// Per-trace quality on validation traces (not fitted; only their `y0` is).
    pub validation: Vec<TraceFit>,
    /// Everything the user should read before trusting the numbers, as structured
    /// values (kind, parameter, trace, channel, number, hint, text).
    pub warnings: Vec<Warning>,
    /// Solver iterations of the winning start.
    pub iterations: u64,
    /// Simulations run in total (all starts, Jacobians, profiles).
    pub simulations: u64,
    /// The settings of the fit (effective bounds included; `null` reads as none).
    #[serde(deserialize_with = "nullable::or_default")]
    pub settings: SettingsRecord,
    /// pneuhyd version.
    pub version: String,
    /// The full fitted rig, every parameter name.
    pub rig: BTreeMap<String, f64>,
    /// Final cost `½ Σ ((model − measured)/σ)²`.
    #[serde(deserialize_with = "nullable::f64")]
    pub cost: f64,
    /// Number of residuals (weighted samples).
    pub n_residuals: usize,
    /// Residual degrees of freedom `n − p` (p counts the `y0` of every trace too).
    pub dof: usize,
    /// Residual variance `s² = ‖r‖²/dof` in units of the noise variance: ≈ 1 when the
    /// model explains the data to the noise level.
    #[serde(deserialize_with = "nullable::f64")]
    pub residual_variance: f64,
    /// Condition number of the column-scaled Jacobian.
    #[serde(deserialize_with = "nullable::f64")]
    pub condition_number: f64,
    /// Multi-start runs, in start order.
    pub starts: Vec<StartSummary>,
    /// Profile-likelihood intervals by name.
    pub profiles: BTreeMap<String, Profile>,
    /// Structure selection (`fit --select`): every structure fitted, in the order fitted
    /// (absent from FIT.json without `--select`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub selection: Vec<SelectionRow>,
    /// Whiteness of the residuals per trace and channel (Ljung–Box, sandwich bandwidth).
    pub whiteness: Vec<crate::fit::intervals::whiteness::BlockWhiteness>,
    /// Fixed parameters the score test flags as contradicted by the data, most
    /// significant first (see [`crate::fit::intervals::score`]; absent from FIT.json when none is).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub score_tests: Vec<crate::fit::intervals::score::ScoreTest>,
    /// The refit without the trace that carries the largest channel misfit, when others
    /// fit to the noise (see [`crate::fit::assessment::misfit::WithoutTrace`]; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub without_trace: Option<crate::fit::assessment::misfit::WithoutTrace>,
    /// Parameters that differ by trace (`per_trace`, or `c_eta`/`e_oil` under the thermal
    /// law): each trace's value, their mean and spread (see
    /// [`crate::fit::intervals::per_trace`]; absent when none does).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub per_trace: BTreeMap<String, crate::fit::vocabulary::records::PerTraceParam>,
    /// Where a fit that does not explain its traces misses and the effect closest to it
    /// (see [`crate::fit::selection::diagnose`]; absent from FIT.json when the fit is not
    /// flagged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnosis: Option<crate::fit::vocabulary::diagnosis::Diagnosis>,
}

impl FitOutcome {
    /// `base` with this fit's `rig` values set on it (every parameter the fit lists, its
    /// effects among them), not validated: the one place a fitted rig is laid over
    /// another (`crate::rig_file::fitted_on` is this, for those who hold a rig file).
    pub fn laid_over(
        &self,
        mut base: crate::params::Rig,
    ) -> Result<crate::params::Rig, crate::error::InputError> {
        for (name, value) in &self.rig {
            base.set(name, *value)?;
        }
        Ok(base)
    }
}

/// One structure fitted by `--select` (see [`crate::fit::selection::select`]).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SelectionRow {
    /// `base`, or `base+EFFECT+...` in the order the effects were added.
    pub structure: String,
    /// The effects on top of the base.
    pub effects: Vec<String>,
    /// Cost `½‖r‖²` at its optimum.
    #[serde(deserialize_with = "nullable::f64")]
    pub cost: f64,
    /// Residual variance (1 = the noise level).
    #[serde(deserialize_with = "nullable::f64")]
    pub residual_variance: f64,
    /// Fitted coordinates `k` (parameters, initial positions, eliminated offsets).
    pub n_params: usize,
    /// Residuals `n`.
    pub n_residuals: usize,
    /// `‖r‖² + 2k + 2k(k+1)/(n-k-1)`.
    #[serde(deserialize_with = "nullable::f64")]
    pub aicc: f64,
    /// `‖r‖² + k ln n`.
    #[serde(deserialize_with = "nullable::f64")]
    pub bic: f64,
    /// Likelihood ratio `‖r_parent‖² - ‖r‖²` against the structure it extends (`null`
    /// for the base).
    #[serde(deserialize_with = "nullable::f64")]
    pub lrt: f64,
    /// The 1 % critical value of χ² for the added parameters.
    #[serde(deserialize_with = "nullable::f64")]
    pub lrt_crit_1pct: f64,
    /// Whether its fit converged.
    pub converged: bool,
    /// Whether it is the structure chosen.
    pub chosen: bool,
    /// Whether its search was run a second time, from the structure it extends with the
    /// new effect nearly off, because the first ended above that structure's cost.
    #[serde(default)]
    pub refitted: bool,
    /// Whether it ended at an optimum: `false` when even the second search ended above
    /// the cost of the structure it extends, which a nested structure cannot have at its
    /// optimum. Such a row is shown as not at its optimum and never chosen.
    #[serde(default = "yes")]
    pub at_optimum: bool,
    /// Whether its structure was searched at all: `false` for a candidate the screen
    /// (`--select-mode screen`) ranked below those fitted in its round, whose cost, AICc,
    /// BIC and likelihood ratio are then `null`. Rows of older FIT.json files, which
    /// fitted every candidate, read as fitted.
    #[serde(default = "yes")]
    pub fitted: bool,
    /// The candidate's score statistic at the optimum of the structure it extends (see
    /// [`crate::fit::selection::select`]): the likelihood ratio its Gauss–Newton step predicts, in units
    /// of the noise variance like `lrt`; 0 when the score points towards "off"; `null`
    /// for the base and under `--select-mode full`.
    #[serde(deserialize_with = "nullable::f64")]
    pub score: f64,
    /// The 1 % critical value the score is compared with (the one-sided mixture
    /// `½χ²₀ + ½χ²₁` for a one-parameter effect off at a bound, χ² with the added
    /// parameters otherwise); `null` where `score` is.
    #[serde(deserialize_with = "nullable::f64")]
    pub score_crit_1pct: f64,
    /// The cost `½‖r‖²` the score predicts at the candidate's optimum (`null` where
    /// `score` is).
    #[serde(deserialize_with = "nullable::f64")]
    pub predicted_cost: f64,
    /// Whether the row adds two effects at once: the pair step, taken when no single
    /// effect of its round is accepted (two effects that only help together; see
    /// [`crate::fit::selection::select`]). Its `score` is the pair's joint score.
    pub pair: bool,
}

fn yes() -> bool {
    true
}

/// The settings record of FIT.json: the effective settings (bounds resolved, traces
/// named) and the numerical constants behind the numbers.
pub(crate) fn settings_record(s: &FitSettings, setup: &Setup) -> SettingsRecord {
    SettingsRecord {
        bounds: setup
            .free
            .iter()
            .chain(&setup.per_trace)
            .map(|p| (p.name.clone(), [p.bounds.0, p.bounds.1]))
            .collect(),
        free: setup
            .free
            .iter()
            .chain(&setup.per_trace)
            .map(|p| p.name.clone())
            .collect(),
        fd_step: problem::FD_STEP,
        final_rtol: s.rtol,
        final_fd_step: FINAL_FD_STEP,
        traces: setup.traces.iter().map(|t| t.source.clone()).collect(),
        ..SettingsRecord::of(s)
    }
}

impl Default for FitOutcome {
    fn default() -> Self {
        FitOutcome {
            status: Verdict::Ok,
            params: BTreeMap::new(),
            correlation: Correlation::default(),
            rmse_position_m: f64::NAN,
            converged: false,
            reason: String::new(),
            traces: vec![],
            validation: vec![],
            warnings: vec![],
            iterations: 0,
            simulations: 0,
            settings: SettingsRecord::default(),
            version: String::new(),
            rig: BTreeMap::new(),
            cost: f64::NAN,
            n_residuals: 0,
            dof: 0,
            residual_variance: f64::NAN,
            condition_number: f64::NAN,
            starts: vec![],
            profiles: BTreeMap::new(),
            selection: vec![],
            whiteness: vec![],
            score_tests: vec![],
            without_trace: None,
            per_trace: BTreeMap::new(),
            diagnosis: None,
        }
    }
}
