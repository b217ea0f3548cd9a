//! The records a stage of the fit hands up, as FIT.json holds them: a fitted parameter
//! ([`ParamEstimate`]), the correlation, a trace's fit ([`TraceFit`]), a profile and a
//! start of the multi-start. Plain data with lenient defaults (NaN for numbers), below
//! every stage so that the stage that fills one needs nothing above it; the whole
//! outcome that gathers them is `FitOutcome`, in the output stage.

use super::nullable;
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
    /// How `ci95` was obtained ([`Ci95Method`]).
    pub ci95_method: Ci95Method,
    /// Standard error from the coloured-residual (sandwich) covariance, natural units.
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr_coloured: f64,
    /// 95% interval from the coloured-residual covariance (`θ ± t·stderr`, mapped back).
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95_coloured: [f64; 2],
    /// The white-noise interval (`ci95` unless `ci95_method` is
    /// [`Coloured`](Ci95Method::Coloured) or [`BetweenTrace`](Ci95Method::BetweenTrace)).
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95_white: [f64; 2],
    /// Standard error from the traces' disagreement (jackknife over the traces, see
    /// [`crate::fit::intervals::between`]), natural units; `null` when one trace dominates the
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

/// How a parameter's `ci95` was obtained, as FIT.json spells it (`"linear"`, ...).
/// Readers decide on the variant, never on the word: the word is only what FIT.json
/// writes and what a person reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Ci95Method {
    /// From the covariance, checked against the cost at its ends.
    #[serde(rename = "linear")]
    Linear,
    /// The linear interval failed that check, so the ends are where the likelihood along
    /// the parameter (the others re-optimised to first order) reaches the 95 % level;
    /// clipped to the bounds.
    #[serde(rename = "likelihood")]
    Likelihood,
    /// The residuals are not white (see [`crate::fit::intervals::whiteness`]): `stderr`
    /// and `ci95` are the wider of the white ones and the coloured-residual sandwich's.
    #[serde(rename = "coloured")]
    Coloured,
    /// The model is flagged as wrong and the traces disagree more than the noise
    /// explains (see [`crate::fit::intervals::between`]): the widest of the three.
    #[serde(rename = "between-trace")]
    BetweenTrace,
    /// A parameter fitted per trace (or through the oil temperature): the interval of
    /// the mean over the traces.
    #[serde(rename = "per-trace mean")]
    PerTraceMean,
    /// A thermal fit's parameter at a named oil temperature (`design --oil-temp`): the
    /// fitted law's value there, its interval from the law's covariance.
    #[serde(rename = "thermal law")]
    ThermalLaw,
    /// Not known: a record not filled by the fit's uncertainty stage (written as `""`),
    /// or a word this version does not know, read from another version's FIT.json.
    #[default]
    #[serde(rename = "", other)]
    Unknown,
}

impl Ci95Method {
    /// The word FIT.json writes for it.
    pub fn word(self) -> &'static str {
        match self {
            Ci95Method::Linear => "linear",
            Ci95Method::Likelihood => "likelihood",
            Ci95Method::Coloured => "coloured",
            Ci95Method::BetweenTrace => "between-trace",
            Ci95Method::PerTraceMean => "per-trace mean",
            Ci95Method::ThermalLaw => "thermal law",
            Ci95Method::Unknown => "",
        }
    }
}

impl std::fmt::Display for Ci95Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.word())
    }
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

impl Correlation {
    /// The record without parameter `name` (its name, row and column), where it is there:
    /// a view of the fit that drops a coordinate (a design at one temperature drops the
    /// thermal coefficient).
    pub fn remove(&mut self, name: &str) {
        let Some(i) = self.names.iter().position(|n| n == name) else {
            return;
        };
        self.names.remove(i);
        if i < self.matrix.len() {
            self.matrix.remove(i);
        }
        for row in &mut self.matrix {
            if i < row.len() {
                row.remove(i);
            }
        }
    }

    /// The coefficient of parameters `a` and `b` as stored (NaN where undetermined), if
    /// both are among the names and in the matrix.
    pub fn between(&self, a: &str, b: &str) -> Option<f64> {
        let pos = |n: &str| self.names.iter().position(|x| x == n);
        let (i, j) = (pos(a)?, pos(b)?);
        self.matrix.get(i)?.get(j).copied()
    }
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
    /// How the trace's logged supply pressure was read: `logged` (replayed as the
    /// supply) or `modelled` (left out of the replay, the rig's modelled supply instead;
    /// docs/formats.md, "How a fit reads the supply pressure"); empty where the trace
    /// logs no supply, and in FIT.json files written before this field existed (they
    /// replayed it).
    pub supply_replay: String,
    /// Rig parameter name → this trace's share of the information about it (see
    /// [`crate::fit::intervals::leverage`]): without the trace its variance would grow by `1/(1 − s)`. A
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
            ci95_method: Ci95Method::Unknown,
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
            supply_replay: String::new(),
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

/// One trace's value of a per-trace parameter. Its `value`, `stderr` and `ci95` are
/// declared as [`ParamEstimate`]'s: FIT.json spells both records flat, field by field.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TraceValue {
    /// The trace's source.
    pub source: String,
    /// The run's oil temperature, °C, where the trace has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oil_temp_c: Option<f64>,
    /// The value the trace's run sees, natural units.
    #[serde(deserialize_with = "nullable::f64")]
    pub value: f64,
    /// Its standard error.
    #[serde(deserialize_with = "nullable::f64")]
    pub stderr: f64,
    /// Its 95 % interval (in log space for a log-scaled parameter, mapped back).
    #[serde(deserialize_with = "nullable::pair")]
    pub ci95: [f64; 2],
}

impl Default for TraceValue {
    fn default() -> Self {
        TraceValue {
            source: String::new(),
            oil_temp_c: None,
            value: f64::NAN,
            stderr: f64::NAN,
            ci95: [f64::NAN; 2],
        }
    }
}

/// A parameter with one value per trace: FIT.json's `per_trace.NAME`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PerTraceParam {
    /// `per-trace` (one fitted value per trace) or `thermal` (the thermal law at each
    /// run's oil temperature).
    pub kind: String,
    /// SI unit.
    pub unit: String,
    /// Every trace's value, in trace order.
    pub traces: Vec<TraceValue>,
    /// Mean over the traces.
    #[serde(deserialize_with = "nullable::f64")]
    pub mean: f64,
    /// Its standard error.
    #[serde(deserialize_with = "nullable::f64")]
    pub mean_stderr: f64,
    /// Its 95 % interval.
    #[serde(deserialize_with = "nullable::pair")]
    pub mean_ci95: [f64; 2],
    /// Spread: the standard deviation of the values across the traces.
    #[serde(deserialize_with = "nullable::f64")]
    pub sd: f64,
    /// Standard error of the spread (delta method; the noise's share of it).
    #[serde(deserialize_with = "nullable::f64")]
    pub sd_stderr: f64,
    /// Half the range of the values over their mean: the relative allowance `design`
    /// takes around the mean.
    #[serde(deserialize_with = "nullable::f64")]
    pub half_range_rel: f64,
    /// Wald statistic of "every trace has the same value".
    #[serde(deserialize_with = "nullable::f64")]
    pub homogeneity: f64,
    /// Its degrees of freedom (`n − 1`).
    pub homogeneity_dof: usize,
    /// Its 1 % critical value.
    #[serde(deserialize_with = "nullable::f64")]
    pub homogeneity_crit_1pct: f64,
}

impl Default for PerTraceParam {
    fn default() -> Self {
        PerTraceParam {
            kind: String::new(),
            unit: String::new(),
            traces: vec![],
            mean: f64::NAN,
            mean_stderr: f64::NAN,
            mean_ci95: [f64::NAN; 2],
            sd: f64::NAN,
            sd_stderr: f64::NAN,
            half_range_rel: f64::NAN,
            homogeneity: f64::NAN,
            homogeneity_dof: 0,
            homogeneity_crit_1pct: f64::NAN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Ci95Method;

    #[test]
    fn the_interval_method_is_written_as_its_word_and_read_back() {
        use Ci95Method::*;
        for m in [
            Linear,
            Likelihood,
            Coloured,
            BetweenTrace,
            PerTraceMean,
            ThermalLaw,
            Unknown,
        ] {
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.word()));
            assert_eq!(serde_json::from_str::<Ci95Method>(&json).unwrap(), m);
        }
        // Another version's word reads as not known, not as an error that loses the file.
        assert_eq!(
            serde_json::from_str::<Ci95Method>("\"bootstrap\"").unwrap(),
            Unknown
        );
    }
}
