//! What to fit and how: [`FitSettings`] and the solver [`Method`], checked once by
//! [`FitSettings::validate`] before any trace is read into a problem.
//!
//! The checks here need nothing but the settings themselves; those that need the start
//! rig (a log-scaled start must be positive, a bound must hold its start) stay with the
//! problem set-up in [`crate::fit::evaluation::problem`].

use super::verdict::Gate;
use crate::error::InputError;
use crate::params::Rig;
use crate::trace::Channel;
use std::collections::BTreeMap;

/// Default relative tolerance of the simulations during the search. The residual runs
/// must be far more accurate than the sensors: at 1e-7 the model error on the test
/// traces is below 2e-4 of the noise level. The covariance and the score tests at the
/// optimum are taken on the same discrete problem (exact sensitivities of its steps; see
/// [`crate::fit::intervals::uncertainty::FINAL_RTOL`] for why not a tighter one).
pub const DEFAULT_FIT_RTOL: f64 = 1e-7;

/// The solver. Stored under its one name (`lm`, `nelder-mead`); records of older runs
/// that spell it `levenberg-marquardt` read as `lm`.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
pub enum Method {
    /// Bounded Levenberg–Marquardt least squares (fast, the default).
    #[serde(rename = "lm", alias = "levenberg-marquardt")]
    #[value(name = "lm", alias = "levenberg-marquardt")]
    LevenbergMarquardt,
    /// Nelder–Mead simplex on the same cost (derivative-free, slower).
    #[serde(rename = "nelder-mead")]
    #[value(name = "nelder-mead")]
    NelderMead,
}

impl Method {
    /// The name on the command line (`lm`, `nelder-mead`).
    pub fn name(self) -> &'static str {
        match self {
            Method::LevenbergMarquardt => "lm",
            Method::NelderMead => "nelder-mead",
        }
    }

    /// Every method, in the order of the help texts.
    pub const ALL: [Method; 2] = [Method::LevenbergMarquardt, Method::NelderMead];

    /// The method of a name: `lm` or `nelder-mead` (and the older `levenberg-marquardt`).
    pub fn from_name(name: &str) -> Option<Method> {
        match name.trim() {
            "lm" | "levenberg-marquardt" => Some(Method::LevenbergMarquardt),
            "nelder-mead" => Some(Method::NelderMead),
            _ => None,
        }
    }

    /// The solver's iteration limit for a `max_iters` setting (0 = the method's default:
    /// LM 200 trial steps, Nelder–Mead 4000 iterations).
    pub fn iteration_limit(self, max_iters: usize) -> usize {
        match (self, max_iters) {
            (Method::LevenbergMarquardt, 0) => 200,
            (Method::NelderMead, 0) => 4000,
            (_, n) => n,
        }
    }
}

/// How `--select` searches the structures (docs/effects.md, "Structure selection").
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum SelectMode {
    /// Rank the candidates by their score statistic, fit the best one or two per round.
    #[default]
    Screen,
    /// Fit every candidate in every round.
    Full,
}

impl SelectMode {
    /// The name on the command line (`screen`, `full`).
    pub fn name(self) -> &'static str {
        match self {
            SelectMode::Screen => "screen",
            SelectMode::Full => "full",
        }
    }

    /// Every mode, in the order of the help texts.
    pub const ALL: [SelectMode; 2] = [SelectMode::Screen, SelectMode::Full];

    /// The mode of a name.
    pub fn from_name(name: &str) -> Option<SelectMode> {
        SelectMode::ALL
            .into_iter()
            .find(|m| m.name() == name.trim())
    }
}

/// What to fit and how: the one settings type of `fit`, `calibrate` (which embeds it in
/// its batch settings) and the Python binding. Serialised with the field names below;
/// every field has a default when read, so records of older runs still load.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct FitSettings {
    /// Free parameters (names of the rig's parameter table), in the order of the report.
    pub free: Vec<String>,
    /// Bounds `(name, lo, hi)` in natural units; free parameters without bounds get
    /// `start/100 .. start·100` (log-scaled) or `start ± 100·scale`, within their rule.
    /// Stored as `[{"name", "lo", "hi"}, ...]`.
    #[serde(with = "bounds_record")]
    pub bounds: Vec<(String, f64, f64)>,
    /// The solver.
    pub method: Method,
    /// Number of start points (0 and 1: only the given start). With several, each gets a
    /// short probe run ([`crate::fit::solver::search::MULTISTART_PROBE_LM`] iterations) and the
    /// [`crate::fit::solver::search::MULTISTART_FINISH`] best continue to convergence; the lowest cost
    /// wins (ties: the lower start index).
    pub multistart: usize,
    /// Relative tolerance of the simulations.
    pub rtol: f64,
    /// Iteration limit of the solver; 0 = the method's default (LM 200 trial steps,
    /// Nelder–Mead 4000 iterations).
    pub max_iters: usize,
    /// Parameters to compute a profile-likelihood interval for.
    pub profile: Vec<String>,
    /// Given noise levels `(channel, σ)` in SI (`position`, `p_h1`, ...); channels not
    /// named are estimated from each trace.
    pub noise: Vec<(String, f64)>,
    /// Seed of the multi-start points.
    pub seed: u64,
    /// Eliminate an unknown constant offset per pressure channel and trace (default):
    /// real transducers read with offsets of the order of a kPa. Off for traces whose
    /// sensors are known to be referenced, which keeps the absolute pressure levels.
    pub sensor_offsets: bool,
    /// How a structure selection searches (only read when `select` names effects).
    pub select_mode: SelectMode,
    /// Effects among which the model structure is selected (docs/effects.md: air,
    /// spool, spool2, delay, stribeck, leak); empty: the base structure only. Absent from
    /// the record when empty.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub select: Vec<String>,
    /// Traces left out of the fit: glob patterns on a trace's file name (or on its path
    /// when the pattern holds a `/`). See [`FitSettings::choose_traces`].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub exclude_trace: Vec<String>,
    /// Trace weights `(pattern, w)`, patterns as `exclude_trace`: a trace's residuals are
    /// multiplied by `√w`, i.e. its noise variance is divided by `w` (several matching
    /// patterns multiply). Sorted by pattern.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub weight: Vec<(String, f64)>,
    /// Free parameters that get one value per trace (docs/effects.md, "Per-trace
    /// parameters"): each must be in `free`, and the fit needs two traces or more.
    /// Absent from the record when empty.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub per_trace: Vec<String>,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            free: vec![],
            bounds: vec![],
            method: Method::LevenbergMarquardt,
            multistart: 1,
            rtol: DEFAULT_FIT_RTOL,
            max_iters: 0,
            profile: vec![],
            noise: vec![],
            seed: 1,
            sensor_offsets: true,
            select_mode: SelectMode::Screen,
            select: vec![],
            exclude_trace: vec![],
            weight: vec![],
            per_trace: vec![],
        }
    }
}

/// The stored form of the bounds: one `{name, lo, hi}` object per bound.
mod bounds_record {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Bound {
        name: String,
        lo: f64,
        hi: f64,
    }

    pub fn serialize<S: Serializer>(b: &[(String, f64, f64)], s: S) -> Result<S::Ok, S::Error> {
        b.iter()
            .map(|(name, lo, hi)| Bound {
                name: name.clone(),
                lo: *lo,
                hi: *hi,
            })
            .collect::<Vec<_>>()
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Vec<(String, f64, f64)>, D::Error> {
        Ok(Vec::<Bound>::deserialize(d)?
            .into_iter()
            .map(|b| (b.name, b.lo, b.hi))
            .collect())
    }
}

/// One bound `(name, lo, hi)` in natural units.
pub type Bound = (String, f64, f64);

/// The fit settings as a person gives them: every field optional, so a job file's values,
/// the flags over them and a base (the defaults of the command) combine field by field
/// ([`FitSettings::build`]). The one vocabulary of the fit settings:
///
/// - as `clap::Args` it is the fit flags of `fit` and `calibrate` (each field a flag,
///   `max_iters` as `--max-iters`, `absolute_pressures` as `--absolute-pressures`);
/// - as serde (`deny_unknown_fields`) it is the fit keys of a job file (docs/jobs.md),
///   and any map with the same keys: `bounds` as `NAME = [LO, HI]`, `noise` as
///   `CHANNEL = SIGMA`, `weight` as `PATTERN = W`, the lists as arrays;
/// - [`FitSettingsPatch::record`] turns effective settings back into a patch, from which
///   the job file a batch writes and its report's command line are made.
///
/// A new setting is a field here, its rule in [`FitSettings::build`] and its use.
#[derive(Debug, Clone, Default, PartialEq, clap::Args, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitSettingsPatch {
    /// Parameters to identify, comma-separated rig parameter names (docs/model.md), e.g.
    /// c_eta,v_h0,e_oil. Strictly positive ones are fitted in log space. Required on
    /// `fit` (here or in --job); on `calibrate` [default: c_eta,v_h0,v_p0,e_oil].
    #[arg(long, value_name = "NAME,NAME,...", value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub free: Option<Vec<String>>,
    /// Bounds of a free parameter in its SI unit, e.g. `--bounds e_oil=1e8:5e9`
    /// (repeatable). Default: start/100 .. start*100 (log-space parameters), start ±
    /// 100·scale otherwise.
    #[arg(long, value_name = "NAME=LO:HI", alias = "bound", value_parser = parse_bound)]
    #[serde(skip_serializing_if = "Option::is_none", with = "patch_tables::bounds")]
    pub bounds: Option<Vec<Bound>>,
    /// Solver; the uncertainty comes from the Jacobian at the optimum either way
    /// [default: lm].
    #[arg(long, value_enum)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<Method>,
    /// Number of start points: the given start plus N-1 Halton points in a box of a
    /// decade (or one scale) around it, within the bounds. Each gets a short probe run,
    /// the two best continue to convergence, the lowest cost is kept (at most 1000)
    /// [default: 1].
    #[arg(long, value_name = "N")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub multistart: Option<usize>,
    /// Seed of the multi-start points [default: 1].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Trust the pressure sensors' absolute readings: do not eliminate an unknown
    /// constant offset per pressure channel and trace (by default each is eliminated,
    /// since real transducers read with offsets of the order of a kPa).
    #[arg(long, num_args = 0, default_missing_value = "true")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub absolute_pressures: Option<bool>,
    /// Noise level of a channel in SI (position in m, pressures in Pa), e.g.
    /// `--noise position=1e-5` (repeatable); channels not given are estimated from each
    /// trace (robust second differences, floored at the quantisation step).
    #[arg(long, value_name = "CHANNEL=SIGMA", value_parser = parse_noise)]
    #[serde(skip_serializing_if = "Option::is_none", with = "patch_tables::values")]
    pub noise: Option<Vec<(String, f64)>>,
    /// Choose the model structure: effects of a physical rig to consider on top of the
    /// --free base, comma-separated: air (air_fraction), spool (first-order, spool_tau),
    /// spool2 (second-order, spool_wn, spool_zeta; excludes spool), delay (sensor_delay),
    /// stribeck (f_s, v_st), leak (g_leak), overlap (spool_overlap), supply
    /// (supply_droop), drift (c_eta fitted per trace), thermal (thermal_k_eta: c_eta
    /// follows each trace's `# oil_temp_c`; offered only where every trace has one;
    /// excludes drift). Forward selection, candidates screened by
    /// their score statistic and the best fitted (see --select-mode); an effect is kept
    /// when it lowers the BIC and its likelihood ratio is significant at 1 %. The
    /// comparison table is printed (fit) or shown in the report (calibrate, per rig) and
    /// stored under "selection" in FIT.json; the chosen effects' parameters are fitted
    /// like the others. See docs/effects.md.
    #[arg(long, value_name = "EFFECT,...", value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub select: Option<Vec<String>>,
    /// How --select searches: screen (each round ranks the candidates by a score
    /// statistic at the current optimum and fits only the best one or two; stops when
    /// none passes its critical value) or full (fits every candidate each round: slower,
    /// the reference where the two would disagree, see docs/effects.md)
    /// [default: screen].
    #[arg(long, value_enum, value_name = "MODE")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub select_mode: Option<SelectMode>,
    /// Exit with status 3 when any rig's fit has one of these, comma-separated: mismatch
    /// (a trace the model does not explain: RMSE above 3× its noise), bound (a parameter
    /// on a bound), undetermined (a parameter the data do not determine), not-converged,
    /// outlier (a rig off its fleet's population: calibrate --population, docs/fleet.md).
    /// The outputs are written either way; statuses in docs/exit-status.md
    /// [default: mismatch,not-converged].
    #[arg(long, value_name = "WHAT,...", value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fail_on: Option<Vec<String>>,
    /// Relative tolerance of the simulations during the search [default: 1e-7].
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// Iteration limit of the solver (0: LM 200, Nelder–Mead 4000) [default: 0].
    #[arg(long, value_name = "N")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_iters: Option<usize>,
    /// Profile-likelihood 95% interval of free parameters, `NAME[,NAME...]`
    /// (repeatable): the others are refitted on a grid of its values. Stored under
    /// "profiles" in FIT.json.
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<Vec<String>>,
    /// Leave traces out of the fit: a glob on the trace's file name (on its path when
    /// the pattern holds a '/'), e.g. `--exclude-trace 'valve_*.csv'` (repeatable). Each
    /// trace left out is named on stdout and under "excluded" in FIT.json
    /// (docs/fit.md, "Excluding and weighting traces").
    #[arg(long, value_name = "PATTERN")]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exclude_trace: Option<Vec<String>>,
    /// Weight of the traces a pattern matches (as --exclude-trace), `PATTERN=W` with
    /// W > 0 (repeatable): the trace's noise variance is divided by W (its residuals
    /// multiplied by √W), so W = 0.25 says "this trace is twice as noisy as it looks";
    /// the intervals follow from the weighted noise model (docs/fit.md).
    #[arg(long, value_name = "PATTERN=W", value_parser = parse_weight)]
    #[serde(skip_serializing_if = "Option::is_none", with = "patch_tables::values")]
    pub weight: Option<Vec<(String, f64)>>,
    /// Free parameters that get their own value in each trace, comma-separated, e.g.
    /// `--per-trace c_eta` for oil that warms from run to run. Each must be in --free
    /// and the fit needs two traces or more. FIT.json's "per_trace" gives each trace's
    /// value with its stderr and ci95, their mean and their spread; "params" holds the
    /// mean (docs/effects.md, "Per-trace parameters").
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub per_trace: Option<Vec<String>>,
}

/// A JSON value as the command line writes it (numbers as Rust prints an `f64` or an
/// integer, strings bare).
fn plain(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Number(n) if n.is_f64() => format!("{}", n.as_f64().unwrap_or(0.0)),
        v => v.to_string(),
    }
}

fn quote(s: &str) -> String {
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "-_.,=:+/@%".contains(c))
        && !s.is_empty()
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// `NAME=LO:HI`.
fn parse_bound(s: &str) -> Result<Bound, String> {
    let bad = || format!("expected NAME=LO:HI, e.g. e_oil=1e8:5e9, not '{s}'");
    let (name, range) = s.split_once('=').ok_or_else(bad)?;
    let (lo, hi) = range.split_once(':').ok_or_else(bad)?;
    let num = |v: &str| -> Result<f64, String> {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| !x.is_nan())
            .ok_or_else(|| format!("'{}' is not a number", v.trim()))
    };
    Ok((name.trim().to_string(), num(lo)?, num(hi)?))
}

/// `KEY=VALUE` with a number.
fn parse_value(s: &str, what: &str, example: &str) -> Result<(String, f64), String> {
    let (name, v) = s
        .split_once('=')
        .ok_or_else(|| format!("expected {what}, e.g. {example}, not '{s}'"))?;
    let v: f64 = v
        .trim()
        .parse()
        .map_err(|_| format!("'{}' is not a number", v.trim()))?;
    Ok((name.trim().to_string(), v))
}

fn parse_noise(s: &str) -> Result<(String, f64), String> {
    parse_value(s, "CHANNEL=SIGMA", "position=1e-5")
}

fn parse_weight(s: &str) -> Result<(String, f64), String> {
    // The pattern may hold '=' itself: the weight follows the last one.
    let (pat, w) = s
        .rsplit_once('=')
        .ok_or_else(|| format!("expected PATTERN=W, e.g. 'valve_*.csv=0.25', not '{s}'"))?;
    parse_value(&format!("{pat}={w}"), "PATTERN=W", "'valve_*.csv=0.25'")
        .map(|(_, v)| (pat.trim().to_string(), v))
}

/// The table forms of a job file: `NAME = [LO, HI]` and `KEY = NUMBER`, sorted by key.
mod patch_tables {
    pub mod bounds {
        use super::super::Bound;
        use serde::{Deserialize, Deserializer, Serialize, Serializer};
        use std::collections::BTreeMap;

        pub fn serialize<S: Serializer>(b: &Option<Vec<Bound>>, s: S) -> Result<S::Ok, S::Error> {
            b.as_ref()
                .map(|b| {
                    b.iter()
                        .map(|(n, lo, hi)| (n.clone(), [*lo, *hi]))
                        .collect::<BTreeMap<_, _>>()
                })
                .serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(
            d: D,
        ) -> Result<Option<Vec<Bound>>, D::Error> {
            Ok(Option::<BTreeMap<String, [f64; 2]>>::deserialize(d)?
                .map(|t| t.into_iter().map(|(n, [lo, hi])| (n, lo, hi)).collect()))
        }
    }

    pub mod values {
        use serde::{Deserialize, Deserializer, Serialize, Serializer};
        use std::collections::BTreeMap;

        pub fn serialize<S: Serializer>(
            v: &Option<Vec<(String, f64)>>,
            s: S,
        ) -> Result<S::Ok, S::Error> {
            v.as_ref()
                .map(|v| v.iter().cloned().collect::<BTreeMap<_, _>>())
                .serialize(s)
        }

        pub fn deserialize<'de, D: Deserializer<'de>>(
            d: D,
        ) -> Result<Option<Vec<(String, f64)>>, D::Error> {
            Ok(Option::<BTreeMap<String, f64>>::deserialize(d)?.map(|t| t.into_iter().collect()))
        }
    }
}

impl FitSettingsPatch {
    /// The names of its fields, in order: the keys of a job file's fit settings.
    pub fn keys() -> Vec<String> {
        use clap::Args;
        Self::augment_args(clap::Command::new("keys"))
            .get_arguments()
            .map(|a| a.get_id().to_string())
            .collect()
    }

    /// `self` with the fields it leaves out taken from `under`.
    pub fn over(&self, under: &FitSettingsPatch) -> FitSettingsPatch {
        macro_rules! pick {
            ($($f:ident),*) => {
                FitSettingsPatch { $($f: self.$f.clone().or_else(|| under.$f.clone())),* }
            };
        }
        pick!(
            free,
            bounds,
            method,
            multistart,
            seed,
            absolute_pressures,
            noise,
            select,
            select_mode,
            fail_on,
            rtol,
            max_iters,
            profile,
            exclude_trace,
            weight,
            per_trace
        )
    }

    /// The patch that reproduces `s`: what a batch writes as its job file and shows as
    /// its command line. The solver's settings are always written (a reader sees them
    /// without knowing the defaults); lists, tables and switches only when they say
    /// something, and the selection's mode only with a selection.
    pub fn record(s: &FitSettings) -> FitSettingsPatch {
        let some = |v: &Vec<String>| (!v.is_empty()).then(|| v.clone());
        FitSettingsPatch {
            free: Some(s.free.clone()),
            bounds: (!s.bounds.is_empty()).then(|| s.bounds.clone()),
            method: Some(s.method),
            multistart: Some(s.multistart),
            seed: Some(s.seed),
            absolute_pressures: (!s.sensor_offsets).then_some(true),
            noise: (!s.noise.is_empty()).then(|| s.noise.clone()),
            select: some(&s.select),
            select_mode: (!s.select.is_empty()).then_some(s.select_mode),
            fail_on: None,
            rtol: Some(s.rtol),
            max_iters: Some(s.max_iters),
            profile: some(&s.profile),
            exclude_trace: some(&s.exclude_trace),
            weight: (!s.weight.is_empty()).then(|| s.weight.clone()),
            per_trace: some(&s.per_trace),
        }
    }

    /// The patch as command-line arguments, in field order: each field given becomes its
    /// flag (the names come from the `clap::Args` derive, so they cannot drift from the
    /// parser), lists comma-joined where the flag takes them so and repeated otherwise,
    /// tables as `KEY=VALUE` or `NAME=LO:HI`, a switch alone. Numbers are written as Rust
    /// prints them (shortest form that reads back to the same value). See
    /// [`FitSettingsPatch::shell_line`] for the line as typed.
    pub fn command_line(&self) -> Vec<String> {
        use clap::Args;
        let cmd = Self::augment_args(clap::Command::new("patch"));
        let value = serde_json::to_value(self).expect("a patch serialises");
        let mut out = vec![];
        for arg in cmd.get_arguments() {
            let (Some(long), Some(v)) = (arg.get_long(), value.get(arg.get_id().as_str())) else {
                continue;
            };
            let flag = format!("--{long}");
            match v {
                serde_json::Value::Bool(true) => out.push(flag),
                serde_json::Value::Bool(false) | serde_json::Value::Null => {}
                serde_json::Value::Array(items) => {
                    let items: Vec<String> = items.iter().map(plain).collect();
                    if arg.get_value_delimiter().is_some() {
                        out.extend([flag, items.join(",")]);
                    } else {
                        for i in items {
                            out.extend([flag.clone(), i]);
                        }
                    }
                }
                serde_json::Value::Object(entries) => {
                    for (k, v) in entries {
                        let v = match v {
                            serde_json::Value::Array(r) => {
                                r.iter().map(plain).collect::<Vec<_>>().join(":")
                            }
                            v => plain(v),
                        };
                        out.extend([flag.clone(), format!("{k}={v}")]);
                    }
                }
                v => out.extend([flag, plain(v)]),
            }
        }
        out
    }

    /// [`FitSettingsPatch::command_line`] as a shell line: each argument single-quoted
    /// when a shell would expand or split it.
    pub fn shell_line(&self) -> String {
        self.command_line()
            .iter()
            .map(|a| quote(a))
            .collect::<Vec<_>>()
            .join(" ")
    }

    /// The gates of `fail_on` (default: [`Gate::DEFAULT`]), checked.
    pub fn gates(&self) -> Result<Vec<Gate>, SettingsError> {
        let Some(names) = &self.fail_on else {
            return Ok(Gate::DEFAULT.to_vec());
        };
        let names: Vec<&str> = names
            .iter()
            .map(|n| n.trim())
            .filter(|n| !n.is_empty())
            .collect();
        if names.is_empty() {
            return Ok(Gate::DEFAULT.to_vec());
        }
        names
            .into_iter()
            .map(|n| {
                Gate::from_name(n).ok_or_else(|| SettingsError {
                    field: "fail_on",
                    value: None,
                    why: format!(
                        "unknown '{n}' (expected {})",
                        Gate::ALL.map(Gate::name).join(", ")
                    ),
                })
            })
            .collect()
    }
}

/// FIT.json's `settings`: the effective settings of the fit (bounds resolved for every
/// free parameter, traces named) and the numerical constants behind its numbers. Its
/// fields are in alphabetical order, the order FIT.json has always had; those added
/// later are left out when empty, so a fit without them writes the same bytes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SettingsRecord {
    /// Effective bounds of each free parameter, `NAME: [LO, HI]`, natural units.
    pub bounds: BTreeMap<String, [f64; 2]>,
    /// Sources of the traces `exclude_trace` left out.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub excluded: Vec<String>,
    /// The `exclude_trace` patterns.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub exclude_trace: Vec<String>,
    /// Relative step of the finite differences during the search.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub fd_step: f64,
    /// Relative step of the finite differences at the optimum.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub final_fd_step: f64,
    /// Simulation tolerance at the optimum.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub final_rtol: f64,
    /// Free parameters, in order.
    pub free: Vec<String>,
    /// Iteration limit (0: the method's default).
    pub max_iters: usize,
    /// The solver.
    pub method: Method,
    /// Start points (at least 1).
    pub multistart: usize,
    /// Given noise levels by channel, SI.
    pub noise: BTreeMap<String, f64>,
    /// Profiled parameters.
    pub profile: Vec<String>,
    /// Simulation tolerance during the search.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub rtol: f64,
    /// Seed of the multi-start points.
    pub seed: u64,
    /// Whether a constant offset per pressure channel and trace was eliminated.
    pub sensor_offsets: bool,
    /// Sources of the traces fitted, in order.
    pub traces: Vec<String>,
    /// The `weight` patterns and weights.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub weight: BTreeMap<String, f64>,
    /// The free parameters fitted per trace.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub per_trace: Vec<String>,
}

impl Default for SettingsRecord {
    fn default() -> Self {
        let d = FitSettings::default();
        SettingsRecord {
            bounds: BTreeMap::new(),
            excluded: vec![],
            exclude_trace: vec![],
            fd_step: f64::NAN,
            final_fd_step: f64::NAN,
            final_rtol: f64::NAN,
            free: vec![],
            max_iters: d.max_iters,
            method: d.method,
            multistart: d.multistart,
            noise: BTreeMap::new(),
            profile: vec![],
            rtol: d.rtol,
            seed: d.seed,
            sensor_offsets: d.sensor_offsets,
            traces: vec![],
            weight: BTreeMap::new(),
            per_trace: vec![],
        }
    }
}

impl SettingsRecord {
    /// The record of settings `s`, with the effective bounds, the traces fitted and the
    /// numerical constants filled in by the caller.
    pub fn of(s: &FitSettings) -> SettingsRecord {
        SettingsRecord {
            exclude_trace: s.exclude_trace.clone(),
            free: s.free.clone(),
            max_iters: s.max_iters,
            method: s.method,
            multistart: s.multistart.max(1),
            noise: s.noise.iter().cloned().collect(),
            profile: s.profile.clone(),
            rtol: s.rtol,
            seed: s.seed,
            sensor_offsets: s.sensor_offsets,
            weight: s.weight.iter().cloned().collect(),
            per_trace: s.per_trace.clone(),
            ..SettingsRecord::default()
        }
    }
}

/// A setting that cannot be used: which field, with which value, and why.
///
/// The field is named as the setting is (`rtol`, `profile`, `noise`, `max_iters`, ...):
/// the library knows no flags. The command line maps the field to its flag (`cli/`);
/// [`std::fmt::Display`] here names the setting (`setting rtol = 1: must lie in (0, 0.1)`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("setting {field}{}: {why}", value.as_ref().map(|v| format!(" = {v}")).unwrap_or_default())]
pub struct SettingsError {
    /// The setting.
    pub field: &'static str,
    /// The offending value, when the message names it.
    pub value: Option<String>,
    /// What is wrong.
    pub why: String,
}

impl From<SettingsError> for InputError {
    fn from(e: SettingsError) -> InputError {
        InputError::new(e.to_string())
    }
}

/// The traces a fit uses ([`FitSettings::choose_traces`]).
#[derive(Debug, Default)]
pub struct Chosen<'t> {
    /// The traces fitted, in the given order.
    pub traces: Vec<&'t crate::trace::Trace>,
    /// The weight of each: the product of the `weight` patterns that match it (1 for
    /// none). The trace's noise variance is divided by it.
    pub weights: Vec<f64>,
    /// Sources of the traces left out, in the given order.
    pub excluded: Vec<String>,
}

/// A trace pattern of `exclude_trace` or `weight`, compiled.
fn trace_pattern(p: &str) -> Result<glob::Pattern, String> {
    if p.trim().is_empty() {
        return Err("the pattern is empty".into());
    }
    glob::Pattern::new(p.trim()).map_err(|e| format!("{} (at character {})", e.msg, e.pos + 1))
}

/// Whether a pattern designates the trace from `source`: its file name, or its whole
/// path when the pattern holds a `/`.
fn trace_matches(p: &glob::Pattern, source: &str) -> bool {
    let source = source.replace('\\', "/");
    if p.as_str().contains('/') {
        return p.matches(&source) || p.matches(source.trim_start_matches("./"));
    }
    p.matches(source.rsplit('/').next().unwrap_or(&source))
}

impl FitSettings {
    /// The settings of a run: `base` (the command's defaults), the job file's `job` over
    /// it, the command line's `flags` over both, field by field; then every rule that
    /// needs nothing but the settings ([`FitSettings::validate`]). The one place where
    /// given settings become effective ones, for the command line and the Python binding.
    pub fn build(
        base: &FitSettings,
        job: &FitSettingsPatch,
        flags: &FitSettingsPatch,
    ) -> Result<FitSettings, SettingsError> {
        let p = flags.over(job);
        p.gates()?;
        let names = |v: Vec<String>| -> Vec<String> {
            let mut out: Vec<String> = vec![];
            for n in v {
                let n = n.trim();
                if !n.is_empty() && !out.iter().any(|o| o == n) {
                    out.push(n.to_string());
                }
            }
            out
        };
        let mut s = base.clone();
        if let Some(v) = p.free {
            // Kept as given (a name twice is an error, not merged).
            s.free = v
                .into_iter()
                .map(|n| n.trim().to_string())
                .filter(|n| !n.is_empty())
                .collect();
        }
        if let Some(v) = p.bounds {
            s.bounds = v;
        }
        if let Some(v) = p.method {
            s.method = v;
        }
        if let Some(v) = p.multistart {
            s.multistart = v;
        }
        if let Some(v) = p.seed {
            s.seed = v;
        }
        if let Some(v) = p.absolute_pressures {
            s.sensor_offsets = !v;
        }
        if let Some(v) = p.noise {
            s.noise = v;
        }
        if let Some(v) = p.select {
            s.select = names(v);
        }
        if let Some(v) = p.select_mode {
            s.select_mode = v;
        }
        if let Some(v) = p.rtol {
            s.rtol = v;
        }
        if let Some(v) = p.max_iters {
            s.max_iters = v;
        }
        if let Some(v) = p.profile {
            s.profile = names(v);
        }
        if let Some(v) = p.exclude_trace {
            s.exclude_trace = names(v);
        }
        if let Some(mut v) = p.weight {
            v.sort_by(|a, b| a.0.cmp(&b.0));
            s.weight = v;
        }
        if let Some(v) = p.per_trace {
            s.per_trace = names(v);
        }
        s.validate_given()?;
        Ok(s)
    }

    /// Checks everything that does not depend on the rig or the traces: the free list
    /// (known names, none twice), the bounds (of free parameters, finite, LO < HI), the
    /// number of starts, the tolerance, the noise levels, that profiled parameters are
    /// known and free, the selection's effects (known, none of their parameters free),
    /// the trace patterns and weights.
    pub fn validate(&self) -> Result<(), SettingsError> {
        self.validate_fit()?;
        self.validate_per_trace()?;
        self.validate_selection(false)?;
        self.validate_traces()
    }

    /// [`FitSettings::validate`] and the rules that hold only for settings as a person
    /// gives them (not for the fits a selection runs with them): no effect to select
    /// among may have a parameter in `free`.
    pub fn validate_given(&self) -> Result<(), SettingsError> {
        self.validate()?;
        self.validate_selection(true)
    }

    fn validate_selection(&self, given: bool) -> Result<(), SettingsError> {
        use crate::fit::vocabulary::effects::Effect;
        for n in &self.select {
            let n = n.trim();
            let Some(e) = Effect::ALL.into_iter().find(|e| e.name() == n) else {
                return Err(SettingsError {
                    field: "select",
                    value: None,
                    why: format!(
                        "unknown effect '{n}'{} (expected {})",
                        crate::params::suggest(n, Effect::ALL.iter().map(|e| e.name())),
                        Effect::ALL.map(Effect::name).join(", ")
                    ),
                });
            };
            // A selection's own fits free the effects' parameters (and keep `select`), so
            // this rule holds for the settings as given, not for every fit run with them.
            let taken = e
                .params()
                .iter()
                .find(|p| self.free.iter().any(|f| f == *p));
            if let (true, Some(p)) = (given, taken) {
                return Err(SettingsError {
                    field: "select",
                    value: Some(n.to_string()),
                    why: format!("its parameter {p} is already in `free`"),
                });
            }
        }
        Ok(())
    }

    /// Each per-trace parameter is a known rig parameter, in `free`, named once, and not
    /// profiled (a profile is of one shared value).
    fn validate_per_trace(&self) -> Result<(), SettingsError> {
        for (i, n) in self.per_trace.iter().enumerate() {
            let err = |why: String| SettingsError {
                field: "per_trace",
                value: Some(n.clone()),
                why,
            };
            Rig::info(n).map_err(|e| err(e.what.clone()))?;
            if !self.free.iter().any(|f| f.trim() == n) {
                return Err(err(format!(
                    "{n} is not fitted: a per-trace parameter must be in `free` too"
                )));
            }
            if self.per_trace[..i].contains(n) {
                return Err(err("named twice".into()));
            }
            if self.profile.iter().any(|p| p.trim() == n) {
                return Err(err(format!(
                    "{n} has one value per trace, so it has no profile of one value"
                )));
            }
        }
        Ok(())
    }

    fn validate_traces(&self) -> Result<(), SettingsError> {
        let pattern = |field: &'static str, p: &str| {
            trace_pattern(p).map(|_| ()).map_err(|why| SettingsError {
                field,
                value: Some(p.to_string()),
                why,
            })
        };
        for p in &self.exclude_trace {
            pattern("exclude_trace", p)?;
        }
        for (p, w) in &self.weight {
            pattern("weight", p)?;
            if !(w.is_finite() && *w > 0.0) {
                return Err(SettingsError {
                    field: "weight",
                    value: Some(format!("{p}={w}")),
                    why: "the weight must be a finite number > 0 (leave a trace out with \
                          `exclude_trace`)"
                        .into(),
                });
            }
        }
        Ok(())
    }

    /// The rules that need the start rig: a parameter fitted in log space starts above
    /// 0, and (`bounds_hold_start`) each bound holds its parameter's start value
    /// (`calibrate` refuses such a start; `fit` moves it into the bounds and says so).
    pub fn check_start(
        &self,
        start: &BTreeMap<String, f64>,
        bounds_hold_start: bool,
    ) -> Result<(), SettingsError> {
        for name in &self.free {
            let name = name.trim();
            let (Ok(info), Some(&v)) = (Rig::info(name), start.get(name)) else {
                continue;
            };
            if info.log_scale && v <= 0.0 {
                return Err(SettingsError {
                    field: "free",
                    value: Some(name.to_string()),
                    why: format!(
                        "the start value {v} must be > 0 (the parameter is fitted in log \
                         space); give one with `set` {name}=VALUE"
                    ),
                });
            }
            for (bn, lo, hi) in &self.bounds {
                if bn.trim() != name {
                    continue;
                }
                let value = Some(format!("{name}={lo}:{hi}"));
                if info.log_scale && *lo <= 0.0 {
                    return Err(SettingsError {
                        field: "bounds",
                        value,
                        why: format!(
                            "{name} is fitted in log space, so its lower bound must be > 0"
                        ),
                    });
                }
                if bounds_hold_start && (v < *lo || v > *hi) {
                    return Err(SettingsError {
                        field: "bounds",
                        value,
                        why: format!("the start value {v} lies outside (change it with `set`)"),
                    });
                }
            }
        }
        Ok(())
    }

    /// Which of `traces` the fit uses and with which weight: [`Chosen`]. Excluding every
    /// trace is an error of the setting.
    pub fn choose_traces<'t>(
        &self,
        traces: &'t [crate::trace::Trace],
    ) -> Result<Chosen<'t>, SettingsError> {
        let compile = |p: &String| trace_pattern(p).ok();
        let exclude: Vec<glob::Pattern> = self.exclude_trace.iter().filter_map(compile).collect();
        let weights: Vec<(glob::Pattern, f64)> = self
            .weight
            .iter()
            .filter_map(|(p, w)| compile(p).map(|g| (g, *w)))
            .collect();
        let mut c = Chosen::default();
        for t in traces {
            if exclude.iter().any(|p| trace_matches(p, &t.source)) {
                c.excluded.push(t.source.clone());
                continue;
            }
            c.traces.push(t);
            c.weights.push(
                weights
                    .iter()
                    .filter(|(p, _)| trace_matches(p, &t.source))
                    .map(|(_, w)| w)
                    .product(),
            );
        }
        if c.traces.is_empty() && !traces.is_empty() {
            return Err(SettingsError {
                field: "exclude_trace",
                value: Some(self.exclude_trace.join(",")),
                why: format!("leaves none of the {} traces to fit", traces.len()),
            });
        }
        Ok(c)
    }

    /// The fit's own checks on the free list, bounds, starts, tolerance, noise, profiles.
    fn validate_fit(&self) -> Result<(), SettingsError> {
        let err = |field: &'static str, value: Option<String>, why: String| SettingsError {
            field,
            value,
            why,
        };
        if self.free.iter().all(|f| f.trim().is_empty()) {
            return Err(err(
                "free",
                None,
                "name at least one rig parameter to fit".into(),
            ));
        }
        for (i, n) in self.free.iter().enumerate() {
            let n = n.trim();
            if let Err(e) = Rig::info(n) {
                return Err(err("free", None, e.to_string()));
            }
            if self.free[..i].iter().any(|f| f.trim() == n) {
                return Err(err("free", None, format!("'{n}' is named twice")));
            }
        }
        for (name, lo, hi) in &self.bounds {
            let value = Some(format!("{name}={lo}:{hi}"));
            let name = name.trim();
            if let Err(e) = Rig::info(name) {
                return Err(err("bounds", value, e.to_string()));
            }
            if !self.free.iter().any(|f| f.trim() == name) {
                return Err(err(
                    "bounds",
                    value,
                    format!("'{name}' is not in `free` (only free parameters have bounds)"),
                ));
            }
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(err(
                    "bounds",
                    value,
                    "the lower bound must be below the upper bound (finite numbers, LO < HI)"
                        .into(),
                ));
            }
        }
        if self.multistart > crate::limits::MAX_MULTISTART {
            return Err(SettingsError {
                field: "multistart",
                value: Some(self.multistart.to_string()),
                why: format!(
                    "at most {} (a limit of pneuhyd, see docs/limits.md)",
                    crate::limits::MAX_MULTISTART
                ),
            });
        }
        if !(self.rtol > 0.0 && self.rtol < 0.1) {
            return Err(SettingsError {
                field: "rtol",
                value: Some(self.rtol.to_string()),
                why: "must lie in (0, 0.1)".into(),
            });
        }
        for (name, s) in &self.noise {
            if !Channel::FITTED.iter().any(|c| c.name() == name) {
                return Err(SettingsError {
                    field: "noise",
                    value: None,
                    why: format!(
                        "'{name}' is not a fitted channel ({})",
                        Channel::FITTED.map(|c| c.name()).join(", ")
                    ),
                });
            }
            if !(*s > 0.0 && s.is_finite()) {
                return Err(SettingsError {
                    field: "noise",
                    value: Some(format!("{name}={s}")),
                    why: "the noise level must be a finite number > 0".into(),
                });
            }
        }
        for name in &self.profile {
            let name = name.trim();
            if !self.free.iter().any(|f| f.trim() == name) {
                let why = match Rig::info(name) {
                    Err(e) => e.to_string(),
                    Ok(_) => format!("'{name}' is not a free parameter (add it to `free`)"),
                };
                return Err(SettingsError {
                    field: "profile",
                    value: None,
                    why,
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with(f: impl FnOnce(&mut FitSettings)) -> Result<(), SettingsError> {
        let mut s = FitSettings {
            free: vec!["c_eta".into(), "e_oil".into()],
            ..FitSettings::default()
        };
        f(&mut s);
        s.validate()
    }

    #[test]
    fn defaults_with_free_parameters_are_valid() {
        assert_eq!(with(|_| {}), Ok(()));
    }

    #[test]
    fn each_bad_setting_names_its_field() {
        let e = with(|s| s.rtol = 0.5).unwrap_err();
        assert_eq!((e.field, e.value.as_deref()), ("rtol", Some("0.5")));
        assert_eq!(e.to_string(), "setting rtol = 0.5: must lie in (0, 0.1)");
        let e = with(|s| s.noise = vec![("velocity".into(), 1e-6)]).unwrap_err();
        assert_eq!(e.field, "noise");
        let e = with(|s| s.noise = vec![("p_h1".into(), -1.0)]).unwrap_err();
        assert_eq!((e.field, e.value.as_deref()), ("noise", Some("p_h1=-1")));
        let e = with(|s| s.profile = vec!["v_h0".into()]).unwrap_err();
        assert_eq!(e.field, "profile");
        assert!(e.why.contains("not a free parameter"), "{e}");
        let e = with(|s| s.profile = vec!["no_such".into()]).unwrap_err();
        assert_eq!(e.field, "profile");
        assert!(!e.why.contains("not a free parameter"), "{e}");
        let e = with(|s| s.free.push("c_eta".into())).unwrap_err();
        assert_eq!(e.field, "free");
        let e = with(|s| s.bounds = vec![("v_h0".into(), 1e-6, 1e-4)]).unwrap_err();
        assert_eq!(e.field, "bounds");
        let e = with(|s| s.bounds = vec![("e_oil".into(), 2e9, 1e8)]).unwrap_err();
        assert_eq!(e.field, "bounds");
        assert!(
            !e.to_string().contains("--"),
            "the library names no flag: {e}"
        );
    }

    #[test]
    fn settings_round_trip_and_older_method_spelling_loads() {
        let s = FitSettings {
            free: vec!["c_eta".into(), "e_oil".into()],
            bounds: vec![("e_oil".into(), 1e8, 5e9)],
            method: Method::NelderMead,
            ..FitSettings::default()
        };
        let j = serde_json::to_string(&s).unwrap();
        assert!(j.contains(r#""method":"nelder-mead""#), "{j}");
        assert!(
            j.contains(r#""bounds":[{"name":"e_oil","lo":100000000.0,"hi":5000000000.0}]"#),
            "{j}"
        );
        assert_eq!(serde_json::from_str::<FitSettings>(&j).unwrap(), s);
        let old: FitSettings =
            serde_json::from_str(r#"{"free":["c_eta"],"method":"levenberg-marquardt"}"#).unwrap();
        assert_eq!(old.method, Method::LevenbergMarquardt);
        assert_eq!(old.rtol, DEFAULT_FIT_RTOL);
        assert_eq!(
            Method::from_name("levenberg-marquardt"),
            Some(Method::LevenbergMarquardt)
        );
        assert_eq!(Method::from_name("lm").map(Method::name), Some("lm"));
    }

    #[test]
    fn iteration_limits_default_per_method() {
        assert_eq!(Method::LevenbergMarquardt.iteration_limit(0), 200);
        assert_eq!(Method::NelderMead.iteration_limit(0), 4000);
        assert_eq!(Method::NelderMead.iteration_limit(7), 7);
    }
}
