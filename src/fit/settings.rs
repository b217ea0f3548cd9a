//! What to fit and how: [`FitSettings`] and the solver [`Method`], checked once by
//! [`FitSettings::validate`] before any trace is read into a problem.
//!
//! The checks here need nothing but the settings themselves; those that need the start
//! rig (a log-scaled start must be positive, a bound must hold its start) stay with the
//! problem set-up in [`super::problem`].

use crate::error::InputError;
use crate::params::Rig;
use crate::trace::Channel;

/// Default relative tolerance of the simulations during the search. The residual runs
/// must be far more accurate than the sensors: at 1e-7 the model error on the test
/// traces is below 2e-4 of the noise level. The covariance and the score tests at the
/// optimum are taken on the same discrete problem (exact sensitivities of its steps; see
/// [`super::assess::FINAL_RTOL`] for why not a tighter one).
pub const DEFAULT_FIT_RTOL: f64 = 1e-7;

/// The solver. Stored under its one name (`lm`, `nelder-mead`); records of older runs
/// that spell it `levenberg-marquardt` read as `lm`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Method {
    /// Bounded Levenberg–Marquardt on the weighted residuals (the default).
    #[serde(rename = "lm", alias = "levenberg-marquardt")]
    LevenbergMarquardt,
    #[serde(rename = "nelder-mead")]
    /// argmin's Nelder–Mead on `½‖r‖²`, with restarts; derivative-free, slower.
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SelectMode {
    /// Each round ranks the candidates by a score statistic at the current optimum and
    /// fits only the best one or two (the default: a tenth of the fits).
    #[default]
    Screen,
    /// Each round fits every candidate (the forward selection before screening).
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
    /// short probe run ([`super::search::MULTISTART_PROBE_LM`] iterations) and the
    /// [`super::search::MULTISTART_FINISH`] best continue to convergence; the lowest cost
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
    /// How a structure selection searches (only read by `--select`).
    pub select_mode: SelectMode,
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

impl FitSettings {
    /// Checks everything that does not depend on the rig or the traces: the free list
    /// (known names, none twice), the bounds (of free parameters, finite, LO < HI), the
    /// tolerance, the noise levels, that profiled parameters are known and free.
    pub fn validate(&self) -> Result<(), SettingsError> {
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
                    "the bounds must be finite numbers with LO < HI".into(),
                ));
            }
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
