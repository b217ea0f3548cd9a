//! The result of a fit as FIT.json holds it: [`FitOutcome`] and its parts. Plain data,
//! serialised and read back by [`super::json`]; nothing here computes.
//!
//! Reading is lenient: every field has a default (NaN for numbers, "none" for lists), so
//! a FIT.json from an older version, or one a person wrote by hand with just `params`
//! (`value` and `stderr` or `ci95`) and `correlation`, reads into the same type; whoever
//! needs a field checks it (see `design`'s use of a fit's covariance).

use super::assess::FINAL_FD_STEP;
use super::json::nullable;
use super::problem::{self, Setup};
use super::settings::{FitSettings, SettingsRecord};
use super::verdict::{Verdict, Warning};
use std::collections::BTreeMap;

/// One fitted parameter.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ParamEstimate {
    /// Fitted value (natural units).
    #[serde(deserialize_with = "nullable::f64")]
    pub value: f64,
    /// Standard error in natural units (first order: `|dvalue/dθ|·stderr_θ`; for a
    /// log-scaled parameter `value·stderr_θ`). `null`/NaN when not determined.
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr: f64,
    /// 95% confidence interval, computed in θ (`θ ± t₀.₉₇₅·stderr_θ`) and mapped back,
    /// hence asymmetric for log-scaled parameters — unless the check of the linear
    /// approximation failed, see `ci95_method`.
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95: [f64; 2],
    /// SI unit.
    pub unit: String,
    /// Start value of the fit.
    #[serde(deserialize_with = "nullable::f64")]
    pub start: f64,
    /// Whether the parameter was fitted in log space.
    pub log_space: bool,
    /// Standard error in θ (log space: a relative error).
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr_fitted: f64,
    /// Bounds used, natural units.
    #[serde(deserialize_with = "nullable::pair")]
    pub bounds: [f64; 2],
    /// How `ci95` was obtained: `"linear"` (from the covariance; checked against the
    /// cost at its ends) or `"likelihood"` (the linear one failed that check, so the ends
    /// are where the likelihood along the parameter, the others re-optimised to first
    /// order, reaches the 95% level; clipped to the bounds), or `"coloured"` (the
    /// residuals are not white, see [`super::whiteness`]: `stderr` and `ci95` are the
    /// wider of the white ones and the coloured-residual sandwich's), or
    /// `"between-trace"` (the model is flagged as wrong and the traces disagree more than
    /// the noise explains, see [`super::between`]: the widest of the three).
    pub ci95_method: String,
    /// Standard error from the coloured-residual (sandwich) covariance, natural units.
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr_coloured: f64,
    /// 95% interval from the coloured-residual covariance (`θ ± t·stderr`, mapped back).
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95_coloured: [f64; 2],
    /// The white-noise interval (`ci95` unless `ci95_method` is `"coloured"` or
    /// `"between-trace"`).
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95_white: [f64; 2],
    /// Standard error from the traces' disagreement (jackknife over the traces, see
    /// [`super::between`]), natural units; `null` when one trace dominates the
    /// parameter, `inf` when it lies along a direction only one trace informs.
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr_between: f64,
    /// 95% interval from it (Student's t with one degree of freedom less than the
    /// traces it uses); NaN when one trace dominates the parameter (see `leverage`).
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95_between: [f64; 2],
    /// Width of `ci95` over the width of `ci95_white`: how much the residuals' structure
    /// and the traces' disagreement widened the interval (1 for a white-noise interval).
    #[serde(deserialize_with = "nullable::f64")]
    pub ci95_width_ratio: f64,
}

/// Correlation matrix of the fitted parameters.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Correlation {
    /// Parameter names, in the order of the rows.
    pub names: Vec<String>,
    /// Correlation coefficients.
    #[serde(deserialize_with = "nullable::matrix")]
    pub matrix: Vec<Vec<f64>>,
}

/// How the fitted model reproduces one trace.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TraceFit {
    /// The trace's source (file path).
    pub source: String,
    /// Fitted initial position, m.
    #[serde(deserialize_with = "nullable::f64")]
    pub y0: f64,
    /// Number of samples.
    pub n_samples: usize,
    /// Channel name → RMSE of model − measured, SI (m, Pa).
    #[serde(deserialize_with = "nullable::map")]
    pub rmse: BTreeMap<String, f64>,
    /// Channel name → noise level σ used as weight, SI.
    #[serde(deserialize_with = "nullable::map")]
    pub noise: BTreeMap<String, f64>,
    /// Standard error of `y0`, m.
    #[serde(deserialize_with = "nullable::f64")]
    pub y0_stderr: f64,
    /// Pressure channel name → its sensor's estimated constant offset, Pa: measured −
    /// model averaged over the channel's samples at the optimum, the constant the fit
    /// eliminates from that channel's residuals. Only channels whose offset the fit
    /// eliminates appear (empty with `--absolute-pressures`); FIT.json files written
    /// before this field existed read as empty.
    #[serde(deserialize_with = "nullable::map")]
    pub sensor_offset: BTreeMap<String, f64>,
    /// How the logged command was replayed (the trace's `# throttle_replay`: `auto`,
    /// `zoh`, `midpoint` or `linear`, docs/formats.md); empty in FIT.json files written
    /// before this field existed (they replayed `midpoint`, then called `auto`).
    pub throttle_replay: String,
    /// Number of isolated jumps of the logged command the replay put at
    /// `command_phase`.
    pub command_jumps: usize,
    /// The command phase φ of the isolated jumps: each acts φ of its sample period
    /// before the first sample that logs the new value. Fitted for `auto`, 0 for `zoh`,
    /// 0.5 for `midpoint`; `null` without an isolated jump or for `linear`.
    #[serde(deserialize_with = "nullable::f64")]
    pub command_phase: f64,
    /// Standard error of a fitted `command_phase` (`null` where it was fixed or absent).
    #[serde(deserialize_with = "nullable::f64")]
    pub command_phase_stderr: f64,
    /// Rig parameter name → this trace's share of the information about it (see
    /// [`super::leverage`]): without the trace its variance would grow by `1/(1 − s)`. A
    /// parameter one trace informs for 90 % or more gets no between-trace interval.
    #[serde(deserialize_with = "nullable::map")]
    pub leverage: BTreeMap<String, f64>,
}

/// A profile-likelihood interval of one parameter.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Profile {
    /// Values of the parameter on the grid (natural units, ascending).
    pub values: Vec<f64>,
    /// `Δ = (‖r‖² − ‖r̂‖²)/s²` at each grid value, the others refitted.
    #[serde(deserialize_with = "nullable::vec")]
    pub delta: Vec<f64>,
    /// Where `Δ <= 3.84` (95%), natural units; `null`/NaN on a side the grid did not close.
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95: [f64; 2],
}

/// One start of a multi-start fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct StartSummary {
    /// Start values of the free parameters, natural units.
    #[serde(deserialize_with = "nullable::vec")]
    pub start: Vec<f64>,
    /// Final values of the free parameters, natural units (`null` if the start failed).
    #[serde(deserialize_with = "nullable::vec")]
    pub values: Vec<f64>,
    /// Final cost `½‖r‖²` (`null` if the start could not be simulated).
    #[serde(deserialize_with = "nullable::f64")]
    pub cost: f64,
    /// Whether the solver converged.
    pub converged: bool,
    /// Solver iterations.
    pub iterations: u64,
}

/// The result of a fit (FIT.json).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FitOutcome {
    /// The verdict: `ok`, `fitted-with-warnings` (a parameter on a bound or not
    /// determined), `mismatch` (a trace the model does not explain), `not-converged`
    /// (see [`super::verdict`]).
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
    pub whiteness: Vec<super::whiteness::BlockWhiteness>,
    /// Fixed parameters the score test flags as contradicted by the data, most
    /// significant first (see [`super::score`]; absent from FIT.json when none is).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub score_tests: Vec<super::score::ScoreTest>,
    /// The refit without the trace that carries the largest channel misfit, when others
    /// fit to the noise (see [`super::misfit::WithoutTrace`]; absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub without_trace: Option<super::misfit::WithoutTrace>,
    /// Where a fit that does not explain its traces misses and the effect closest to it
    /// (see [`super::diagnose`]; absent from FIT.json when the fit is not flagged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnosis: Option<super::diagnose::Diagnosis>,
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

/// One structure fitted by `--select` (see [`super::select`]).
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
    /// [`super::select`]): the likelihood ratio its Gauss–Newton step predicts, in units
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
            .map(|p| (p.name.clone(), [p.bounds.0, p.bounds.1]))
            .collect(),
        free: setup.free.iter().map(|p| p.name.clone()).collect(),
        fd_step: problem::FD_STEP,
        final_rtol: s.rtol,
        final_fd_step: FINAL_FD_STEP,
        traces: setup.traces.iter().map(|t| t.source.clone()).collect(),
        ..SettingsRecord::of(s)
    }
}

const NAN2: [f64; 2] = [f64::NAN; 2];

impl Default for ParamEstimate {
    fn default() -> Self {
        ParamEstimate {
            value: f64::NAN,
            stderr: f64::NAN,
            ci95: NAN2,
            unit: String::new(),
            start: f64::NAN,
            log_space: false,
            stderr_fitted: f64::NAN,
            bounds: NAN2,
            ci95_method: String::new(),
            stderr_coloured: f64::NAN,
            ci95_coloured: NAN2,
            ci95_white: NAN2,
            stderr_between: f64::NAN,
            ci95_between: NAN2,
            ci95_width_ratio: f64::NAN,
        }
    }
}

impl Default for TraceFit {
    fn default() -> Self {
        TraceFit {
            source: String::new(),
            y0: f64::NAN,
            n_samples: 0,
            rmse: BTreeMap::new(),
            noise: BTreeMap::new(),
            y0_stderr: f64::NAN,
            sensor_offset: BTreeMap::new(),
            throttle_replay: String::new(),
            command_jumps: 0,
            command_phase: f64::NAN,
            command_phase_stderr: f64::NAN,
            leverage: BTreeMap::new(),
        }
    }
}

impl Default for Profile {
    fn default() -> Self {
        Profile {
            values: vec![],
            delta: vec![],
            ci95: NAN2,
        }
    }
}

impl Default for StartSummary {
    fn default() -> Self {
        StartSummary {
            start: vec![],
            values: vec![],
            cost: f64::NAN,
            converged: false,
            iterations: 0,
        }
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
            diagnosis: None,
        }
    }
}
