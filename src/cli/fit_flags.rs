//! The fit flags `fit` and `calibrate` share: one clap struct flattened into both, so the
//! names, value forms and defaults cannot drift apart; and the map from a settings field
//! (the library's [`SettingsError::field`]) to its flag.

use crate::error::InputError;
use crate::fit::{FitSettings, Gate, Method, SelectMode, SettingsError};
use clap::{Args, ValueEnum};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum MethodArg {
    /// Bounded Levenberg–Marquardt least squares (fast, the default).
    #[value(alias = "levenberg-marquardt")]
    Lm,
    /// Nelder–Mead simplex on the same cost (derivative-free, slower).
    NelderMead,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum SelectModeArg {
    /// Rank the candidates by their score statistic, fit the best one or two per round.
    Screen,
    /// Fit every candidate in every round.
    Full,
}

/// How the fit runs (shared by `fit` and `calibrate`; docs/fit.md).
#[derive(Debug, Args)]
pub struct FitFlags {
    /// Bounds of a free parameter in its SI unit, e.g. `--bounds e_oil=1e8:5e9`
    /// (repeatable). Default: start/100 .. start*100 (log-space parameters), start ±
    /// 100·scale otherwise.
    #[arg(long, value_name = "NAME=LO:HI", alias = "bound")]
    bounds: Vec<String>,
    /// Solver: Levenberg–Marquardt (lm) or Nelder–Mead; the uncertainty comes from the
    /// Jacobian at the optimum either way [default: lm].
    #[arg(long, value_enum)]
    method: Option<MethodArg>,
    /// Number of start points: the given start plus N-1 Halton points in a box of a
    /// decade (or one scale) around it, within the bounds. Each gets a short probe run,
    /// the two best continue to convergence, the lowest cost is kept (at most 1000)
    /// [default: 1].
    #[arg(long, value_name = "N")]
    multistart: Option<usize>,
    /// Seed of the multi-start points [default: 1].
    #[arg(long)]
    seed: Option<u64>,
    /// Trust the pressure sensors' absolute readings: do not eliminate an unknown
    /// constant offset per pressure channel and trace (by default each is eliminated,
    /// since real transducers read with offsets of the order of a kPa).
    #[arg(long)]
    absolute_pressures: bool,
    /// Profile-likelihood 95% interval of free parameters, `NAME[,NAME...]`
    /// (repeatable): the others are refitted on a grid of its values. Stored under
    /// "profiles" in FIT.json.
    #[arg(long, value_name = "NAME,...", value_delimiter = ',')]
    profile: Vec<String>,
    /// Noise level of a channel in SI (position in m, pressures in Pa), e.g.
    /// `--noise position=1e-5` (repeatable); channels not given are estimated from each
    /// trace (robust second differences, floored at the quantisation step).
    #[arg(long, value_name = "CHANNEL=SIGMA")]
    noise: Vec<String>,
    /// Relative tolerance of the simulations during the search [default: 1e-7].
    #[arg(long)]
    rtol: Option<f64>,
    /// Iteration limit of the solver (0: LM 200, Nelder–Mead 4000) [default: 0].
    #[arg(long, value_name = "N")]
    max_iters: Option<usize>,
    /// Choose the model structure: effects of a physical rig to consider on top of the
    /// --free base, comma-separated: air (air_fraction), spool (first-order, spool_tau),
    /// spool2 (second-order, spool_wn, spool_zeta; excludes spool), delay (sensor_delay),
    /// stribeck (f_s, v_st), leak (g_leak). Forward selection, candidates screened by
    /// their score statistic and the best fitted (see --select-mode); an effect is kept when it lowers the BIC and its likelihood ratio is
    /// significant at 1 %. The comparison table is printed (fit) or shown in the report
    /// (calibrate, per rig) and stored under "selection" in FIT.json; the chosen effects'
    /// parameters are fitted like the others. See docs/effects.md.
    #[arg(long, value_name = "EFFECT,...", value_delimiter = ',')]
    select: Vec<String>,
    /// How --select searches: screen (each round ranks the candidates by a score
    /// statistic at the current optimum and fits only the best one or two; stops when
    /// none passes its critical value) or full (fits every candidate each round: slower,
    /// the reference where the two would disagree, see docs/effects.md)
    /// [default: screen].
    #[arg(long, value_enum, value_name = "MODE")]
    select_mode: Option<SelectModeArg>,
    /// Exit with status 3 when any rig's fit has one of these, comma-separated: mismatch
    /// (a trace the model does not explain: RMSE above 3× its noise), bound (a parameter
    /// on a bound), undetermined (a parameter the data do not determine), not-converged,
    /// outlier (a rig off its fleet's population: calibrate --population, docs/fleet.md).
    /// The outputs are written either way; statuses in docs/exit-status.md
    /// [default: mismatch,not-converged].
    #[arg(long, value_name = "WHAT,...", value_delimiter = ',')]
    fail_on: Vec<String>,
}

/// The same settings read from a job file (each `None` when the file leaves it out).
#[derive(Debug, Default)]
pub struct JobFit<'a> {
    pub bounds: Option<&'a BTreeMap<String, [f64; 2]>>,
    pub method: Option<&'a String>,
    pub multistart: Option<usize>,
    pub seed: Option<u64>,
    pub absolute_pressures: Option<bool>,
    pub profile: Option<&'a Vec<String>>,
    pub noise: Option<&'a BTreeMap<String, f64>>,
    pub rtol: Option<f64>,
    pub max_iters: Option<usize>,
    pub select: Option<&'a Vec<String>>,
    pub select_mode: Option<&'a String>,
    pub fail_on: Option<&'a Vec<String>>,
}

/// The flag of a settings field (`max_iters` → `--max-iters`, `sensor_offsets` →
/// `--absolute-pressures`).
pub fn flag_of(field: &str) -> String {
    match field {
        "sensor_offsets" => "--absolute-pressures".into(),
        f => format!("--{}", f.replace('_', "-")),
    }
}

/// A settings error as the command line says it: the field named by its flag, and any
/// other setting the explanation names in backquotes (`` `free` ``) as its flag.
pub fn settings_error(e: SettingsError) -> InputError {
    let mut why = e.why.clone();
    for field in FIELDS {
        why = why.replace(&format!("`{field}`"), &flag_of(field));
    }
    InputError::new(format!(
        "{}{}: {why}",
        flag_of(e.field),
        e.value.map(|v| format!(" {v}")).unwrap_or_default()
    ))
}

/// Every settings field an error or hint may name (FitSettings' and the batch's).
pub const FIELDS: [&str; 14] = [
    "free",
    "bounds",
    "method",
    "multistart",
    "seed",
    "sensor_offsets",
    "profile",
    "noise",
    "rtol",
    "max_iters",
    "select",
    "select_mode",
    "set",
    "fail_on",
];

fn parse_bounds(s: &str) -> Result<(String, f64, f64), InputError> {
    let bad = || {
        InputError::new(format!(
            "--bounds '{s}': expected NAME=LO:HI, e.g. e_oil=1e8:5e9"
        ))
    };
    let (name, range) = s.split_once('=').ok_or_else(bad)?;
    let (lo, hi) = range.split_once(':').ok_or_else(bad)?;
    let num = |v: &str| -> Result<f64, InputError> {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| !x.is_nan())
            .ok_or_else(|| {
                InputError::new(format!("--bounds '{s}': '{}' is not a number", v.trim()))
            })
    };
    let (lo, hi) = (num(lo)?, num(hi)?);
    if lo >= hi {
        return Err(InputError::new(format!(
            "--bounds '{s}': the lower bound {lo} must be below the upper bound {hi}"
        )));
    }
    Ok((name.trim().to_string(), lo, hi))
}

fn parse_noise(s: &str) -> Result<(String, f64), InputError> {
    let (name, v) = s.split_once('=').ok_or_else(|| {
        InputError::new(format!(
            "--noise '{s}': expected CHANNEL=SIGMA, e.g. position=1e-5"
        ))
    })?;
    let v: f64 = v
        .trim()
        .parse()
        .map_err(|_| InputError::new(format!("--noise '{s}': '{}' is not a number", v.trim())))?;
    Ok((name.trim().to_string(), v))
}

/// A flag's values if given, else the job's.
fn or_job<T: Clone>(flag: &[T], job: Option<&Vec<T>>) -> Vec<T> {
    if flag.is_empty() {
        job.cloned().unwrap_or_default()
    } else {
        flag.to_vec()
    }
}

impl FitFlags {
    /// The fit settings: each flag given, else the job's value, else the default.
    pub fn settings(&self, free: Vec<String>, job: &JobFit) -> Result<FitSettings, InputError> {
        let d = FitSettings::default();
        let bounds = if self.bounds.is_empty() {
            job.bounds
                .iter()
                .flat_map(|b| b.iter())
                .map(|(n, [lo, hi])| (n.clone(), *lo, *hi))
                .collect()
        } else {
            self.bounds
                .iter()
                .map(|s| parse_bounds(s))
                .collect::<Result<_, _>>()?
        };
        let method = match (self.method, job.method) {
            (Some(MethodArg::Lm), _) => Method::LevenbergMarquardt,
            (Some(MethodArg::NelderMead), _) => Method::NelderMead,
            (None, Some(m)) => Method::from_name(m).ok_or_else(|| {
                InputError::new(format!(
                    "job file: method '{m}': expected {}",
                    Method::ALL.map(Method::name).join(" or ")
                ))
            })?,
            (None, None) => d.method,
        };
        let select_mode = match (self.select_mode, job.select_mode) {
            (Some(SelectModeArg::Screen), _) => SelectMode::Screen,
            (Some(SelectModeArg::Full), _) => SelectMode::Full,
            (None, Some(m)) => SelectMode::from_name(m).ok_or_else(|| {
                InputError::new(format!(
                    "job file: select_mode '{m}': expected {}",
                    SelectMode::ALL.map(SelectMode::name).join(" or ")
                ))
            })?,
            (None, None) => d.select_mode,
        };
        let noise = if self.noise.is_empty() {
            job.noise
                .iter()
                .flat_map(|n| n.iter())
                .map(|(k, v)| (k.clone(), *v))
                .collect()
        } else {
            self.noise
                .iter()
                .map(|s| parse_noise(s))
                .collect::<Result<_, _>>()?
        };
        // Each name once, in the order first given (as `--free`): 5000 repeats of a name
        // would each cost a profile of the fit.
        let mut profile: Vec<String> = Vec::new();
        for p in or_job(&self.profile, job.profile) {
            let p = p.trim();
            if !p.is_empty() && !profile.iter().any(|q| q == p) {
                profile.push(p.to_string());
            }
        }
        let s = FitSettings {
            free,
            bounds,
            method,
            multistart: self.multistart.or(job.multistart).unwrap_or(d.multistart),
            rtol: self.rtol.or(job.rtol).unwrap_or(d.rtol),
            max_iters: self.max_iters.or(job.max_iters).unwrap_or(d.max_iters),
            profile,
            noise,
            seed: self.seed.or(job.seed).unwrap_or(d.seed),
            sensor_offsets: !(self.absolute_pressures || job.absolute_pressures == Some(true)),
            select_mode,
        };
        s.validate().map_err(settings_error)?;
        crate::limits::count("--multistart", s.multistart, crate::limits::MAX_MULTISTART)?;
        Ok(s)
    }

    /// The effects of `--select` (checked), as named.
    pub fn select(&self, job: &JobFit) -> Result<Vec<String>, InputError> {
        let names: Vec<String> = or_job(&self.select, job.select)
            .into_iter()
            .map(|p| p.trim().to_string())
            .filter(|p| !p.is_empty())
            .collect();
        crate::fit::select::parse_effects(&names)?;
        Ok(names)
    }

    /// The gates of `--fail-on` (default: mismatch, not-converged).
    pub fn fail_on(&self, job: &JobFit) -> Result<Vec<Gate>, InputError> {
        let names = or_job(&self.fail_on, job.fail_on);
        if names.is_empty() {
            return Ok(Gate::DEFAULT.to_vec());
        }
        names
            .iter()
            .filter(|n| !n.trim().is_empty())
            .map(|n| {
                Gate::from_name(n).ok_or_else(|| {
                    InputError::new(format!(
                        "--fail-on: unknown '{}' (expected {})",
                        n.trim(),
                        Gate::ALL.map(Gate::name).join(", ")
                    ))
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cmd {
        #[command(flatten)]
        fit: FitFlags,
    }

    fn settings(args: &[&str], job: &JobFit) -> Result<FitSettings, InputError> {
        let cmd = Cmd::try_parse_from(std::iter::once("x").chain(args.iter().copied())).unwrap();
        cmd.fit.settings(vec!["c_eta".into()], job)
    }

    #[test]
    fn select_mode_comes_from_the_flag_then_the_job_then_the_default() {
        let none = JobFit::default();
        assert_eq!(
            settings(&[], &none).unwrap().select_mode,
            SelectMode::Screen
        );
        let full = "full".to_string();
        let job = JobFit {
            select_mode: Some(&full),
            ..JobFit::default()
        };
        assert_eq!(settings(&[], &job).unwrap().select_mode, SelectMode::Full);
        assert_eq!(
            settings(&["--select-mode", "screen"], &job)
                .unwrap()
                .select_mode,
            SelectMode::Screen
        );
        let bad = "sideways".to_string();
        let job = JobFit {
            select_mode: Some(&bad),
            ..JobFit::default()
        };
        let e = settings(&[], &job).unwrap_err().to_string();
        assert!(
            e.contains("select_mode 'sideways'") && e.contains("screen or full"),
            "{e}"
        );
        assert!(Cmd::try_parse_from(["x", "--select-mode", "sideways"]).is_err());
    }
}
