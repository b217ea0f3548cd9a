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
/// traces is below 2e-4 of the noise level. The search Jacobian (forward frozen-step
/// differences) is then good to ~1e-3 relative, plenty for the solver; the covariance
/// uses a more precise one ([`super::assess::FINAL_RTOL`]).
pub const DEFAULT_FIT_RTOL: f64 = 1e-7;

/// The solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Method {
    /// Bounded Levenberg–Marquardt on the weighted residuals (the default).
    LevenbergMarquardt,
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

/// What to fit and how.
#[derive(Debug, Clone, PartialEq)]
pub struct FitSettings {
    /// Free parameters (names of the rig's parameter table), in the order of the report.
    pub free: Vec<String>,
    /// Bounds `(name, lo, hi)` in natural units; free parameters without bounds get
    /// `start/100 .. start·100` (log-scaled) or `start ± 100·scale`, within their rule.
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
        }
    }
}

/// A setting that cannot be used: which field, with which value, and why.
///
/// The field is named as the setting is (`rtol`, `profile`, `noise`, ...), which is also
/// the name of `fit`'s flag; [`std::fmt::Display`] renders the one-line message the
/// command line prints (`--rtol 1: must lie in (0, 0.1)`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--{field}{}: {why}", value.as_ref().map(|v| format!(" {v}")).unwrap_or_default())]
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
    /// Checks everything that does not depend on the rig or the traces: the tolerance,
    /// the noise levels, that profiled parameters are known and free.
    pub fn validate(&self) -> Result<(), SettingsError> {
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
                    Ok(_) => format!("'{name}' is not a free parameter (add it to --free)"),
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
        assert_eq!(e.to_string(), "--rtol 0.5: must lie in (0, 0.1)");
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
    }

    #[test]
    fn iteration_limits_default_per_method() {
        assert_eq!(Method::LevenbergMarquardt.iteration_limit(0), 200);
        assert_eq!(Method::NelderMead.iteration_limit(0), 4000);
        assert_eq!(Method::NelderMead.iteration_limit(7), 7);
    }
}
