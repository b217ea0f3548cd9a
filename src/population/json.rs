//! `population.json`: the fleet's population, each rig's own and shrunk values and the
//! outlier flags (docs/fleet.md, "population.json"). Written atomically and
//! deterministically (sorted maps, shortest round-trip floats, nothing time- or
//! thread-dependent); read back by `design --fleet` and the report's fleet page.

use crate::error::InputError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The file's format version.
pub const FORMAT: u32 = 1;

/// One population parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PopParam {
    /// Population centre, in the parameter's unit: the median `exp(μ)` when
    /// `log_space`, else the mean.
    pub mean: f64,
    /// Population spread: the standard deviation of `ln(value)` when `log_space` (about
    /// the relative spread), else of the value, in its unit.
    pub sd: f64,
    /// 95 % interval of `mean` (Student t over the rigs that fitted it).
    pub mean_ci95: [f64; 2],
    /// 95 % interval of `sd` (restricted profile likelihood).
    pub sd_ci95: [f64; 2],
    /// Whether the population is log-normal in this parameter.
    pub log_space: bool,
    /// Unit of `mean`.
    pub unit: String,
    /// Rigs that fitted it and joined the population.
    pub n_rigs: usize,
    /// `1 − sd(shrunk values)/sd` over those rigs: near 0 the rigs' data determine their
    /// values, near 1 they borrow them from the fleet.
    pub shrinkage: f64,
}

/// The population's correlation (fitted coordinates).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PopCorrelation {
    /// Parameter names, in the matrix's order.
    pub names: Vec<String>,
    /// Correlation matrix (the identity when the population is fitted diagonal).
    pub matrix: Vec<Vec<f64>>,
}

/// One rig's value of one parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RigValue {
    /// The rig's own estimate (its FIT.json).
    pub own: f64,
    /// Its standard error.
    pub own_stderr: f64,
    /// The empirical-Bayes value: the rig's posterior mean under the population.
    pub shrunk: f64,
    /// 95 % interval of the shrunk value.
    pub shrunk_ci95: [f64; 2],
    /// How far the value moves from its own towards the population centre, 0 (not at
    /// all: the rig's data determine it) to 1 (all the way: the data say nothing).
    pub shrinkage: f64,
}

/// One parameter that makes a rig odd.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OddParam {
    /// Parameter name.
    pub name: String,
    /// The rig's value.
    pub own: f64,
    /// The population centre.
    pub population: f64,
    /// `own / population`.
    pub ratio: f64,
    /// Standardised distance from the population, own uncertainty included.
    pub z: f64,
    /// In words.
    pub text: String,
}

/// A rig's outlier check.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutlierCheck {
    /// Whether the rig is flagged.
    pub flag: bool,
    /// Its Mahalanobis `d²` (own uncertainty included).
    pub score: f64,
    /// Its tail probability (flagged below `threshold`).
    pub p_value: f64,
    /// What makes it odd (empty when not flagged).
    pub parameters: Vec<OddParam>,
}

/// One rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PopRig {
    /// Its FIT.json.
    pub source: String,
    /// Its fit's status.
    pub status: String,
    /// Its values of the population parameters it fitted.
    pub params: BTreeMap<String, RigValue>,
    /// The outlier check.
    pub outlier: OutlierCheck,
}

/// A rig left out, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Excluded {
    /// Rig id.
    pub rig: String,
    /// Its FIT.json.
    pub source: String,
    /// Why.
    pub why: String,
}

/// How the population was fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Method {
    /// `two-stage-em`.
    pub estimator: String,
    /// `full` or `diagonal`.
    pub covariance: String,
    /// EM iterations of the final fit.
    pub iterations: usize,
    /// Whether it converged.
    pub converged: bool,
    /// `leave-one-out` or `in-sample`.
    pub outlier_check: String,
    /// The p-value below which a rig is flagged.
    pub threshold: f64,
    /// Rounds of flag-and-refit.
    pub rounds: usize,
}

/// `population.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PopulationFile {
    /// [`FORMAT`].
    pub format: u32,
    /// pneuhyd version that wrote it.
    pub version: String,
    /// The population, per parameter.
    pub params: BTreeMap<String, PopParam>,
    /// Its correlation.
    pub correlation: PopCorrelation,
    /// Each usable rig.
    pub rigs: BTreeMap<String, PopRig>,
    /// The flagged rigs, sorted.
    pub outliers: Vec<String>,
    /// Rigs that could not join, with the reason.
    pub excluded: Vec<Excluded>,
    /// Notes (parameters fitted on some rigs only, ...), one line each.
    pub notes: Vec<String>,
    /// The population-centre rig: every rig parameter, the population ones at their
    /// centre (for `design --fleet`).
    pub rig: BTreeMap<String, f64>,
    /// How it was fitted.
    pub method: Method,
}

/// Writes population.json atomically (pretty, trailing newline).
pub fn write(path: &Path, p: &PopulationFile) -> Result<(), InputError> {
    let mut text = serde_json::to_string_pretty(p)
        .map_err(|e| InputError::new(format!("cannot serialise the population: {e}")))?;
    text.push('\n');
    crate::trace::write_atomic(path, text.as_bytes())
}

/// Reads a population.json, naming the file on error.
pub fn read(path: &Path) -> Result<PopulationFile, InputError> {
    let text = crate::input_file::read_text(path)
        .map_err(|e| InputError::new(format!("{}: cannot read: {e}", path.display())))?;
    let p: PopulationFile = serde_json::from_str(&text).map_err(|e| {
        InputError::new(format!(
            "{}: not a population.json: {}",
            path.display(),
            crate::params::one_line(&e.to_string())
        ))
    })?;
    if p.params.is_empty() || p.correlation.names.len() != p.params.len() {
        return Err(InputError::new(format!(
            "{}: population.json without parameters or with a correlation that does not name them",
            path.display()
        )));
    }
    Ok(p)
}
