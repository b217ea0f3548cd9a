//! The coordinates a parameter's population is modelled in: log-normal or normal.
//!
//! A fit works in log space only for the parameters that `crate::params` marks
//! log-scaled (strictly positive by their rule). An effect such as `air_fraction`,
//! `spool_tau` or `sensor_delay` is fitted linearly, because a rig may not have it (its
//! "off" value is 0, which a log cannot reach); across a fleet of rigs that all have it,
//! though, it is a magnitude bounded at zero whose spread is relative (5–20 %), and a
//! normal model of it has too light a lower and too heavy an upper tail: a rig in the
//! upper tail of a log-normal air content looks like an outlier to a normal population.
//!
//! So the population models log-normal:
//! - every log-scaled parameter;
//! - a parameter bounded below at zero (rule `NonNegative`, `Positive` or `FromBelow(0, _)`)
//!   when every rig that fitted it has an estimate above zero and at least
//!   [`LOG_MIN_SHARE`] of them clearly so, by [`LOG_MIN_Z`] standard errors or more (for
//!   those the error in `ln value`, `stderr/value`, is at most 1/[`LOG_MIN_Z`] and near
//!   Gaussian; the few poorly determined ones, a rig whose own fit is a mismatch say,
//!   carry little weight in either coordinate). One rig at zero (without the effect),
//!   or a fleet piled near zero (`g_leak` on tight rigs), keeps the parameter normal,
//!   with a note naming a rig.

use crate::error::InputError;
use crate::params::{Rig, Rule};

/// A bounded-at-zero parameter is log-normal across the fleet when every rig's estimate
/// is at least this many standard errors above zero.
pub const LOG_MIN_Z: f64 = 3.0;

/// The share of the rigs whose estimate must be [`LOG_MIN_Z`] standard errors above zero.
pub const LOG_MIN_SHARE: f64 = 0.9;

/// Whether a parameter is fitted in log space (its `log_scale` in `crate::params`).
pub fn log_scaled(name: &str) -> Result<bool, InputError> {
    Ok(Rig::info(name)?.log_scale)
}

/// Whether a parameter may be modelled log-normal across a fleet: log-scaled, or a
/// magnitude bounded below at zero (the module docs).
pub fn log_capable(name: &str) -> Result<bool, InputError> {
    let info = Rig::info(name)?;
    Ok(info.log_scale
        || matches!(info.rule, Rule::NonNegative | Rule::Positive)
        || matches!(info.rule, Rule::FromBelow(lo, _) if lo == 0.0))
}

/// The coordinates of `name`'s population from the rigs' `(rig, value, stderr)`: `Ok(true)`
/// log-normal; `Ok(false)` normal, with the reason when the parameter could have been
/// log-normal (the first rig whose estimate is not clearly above zero).
pub fn choose(
    name: &str,
    estimates: &[(&str, f64, f64)],
) -> Result<(bool, Option<String>), InputError> {
    if log_scaled(name)? {
        return Ok((true, None));
    }
    if !log_capable(name)? {
        return Ok((false, None));
    }
    let usable: Vec<&(&str, f64, f64)> = estimates
        .iter()
        .filter(|(_, v, s)| v.is_finite() && s.is_finite() && *s >= 0.0)
        .collect();
    let normal = |rig: &str, v: f64, s: f64, why: &str| {
        Ok((
            false,
            Some(format!(
                "{name} is modelled normal, not log-normal: {rig}'s estimate {} ± {} {why}",
                crate::numfmt::sig(v, 3),
                crate::numfmt::sig(s, 2)
            )),
        ))
    };
    if let Some(&&(rig, v, s)) = usable.iter().find(|e| e.1 <= 0.0) {
        return normal(rig, v, s, "is not above zero");
    }
    let vague: Vec<&&(&str, f64, f64)> = usable.iter().filter(|e| e.1 < LOG_MIN_Z * e.2).collect();
    let allowed = ((1.0 - LOG_MIN_SHARE) * usable.len() as f64 + 1e-9).floor() as usize;
    if vague.len() > allowed {
        let &&(rig, v, s) = vague[0];
        return normal(
            rig,
            v,
            s,
            &format!(
                "is not {LOG_MIN_Z} standard errors above zero, and {} of the {} rigs' are not",
                vague.len(),
                usable.len()
            ),
        );
    }
    Ok((true, None))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magnitudes_bounded_at_zero_are_log_normal_when_every_rig_has_them() {
        // log-scaled: always
        assert_eq!(choose("c_eta", &[("A", 0.0, 1.0)]).unwrap(), (true, None));
        // an effect every rig has, well determined
        let air = [("A", 1e-3, 1e-5), ("B", 1.2e-3, 2e-5)];
        assert_eq!(choose("air_fraction", &air).unwrap(), (true, None));
        // one rig without it, or not separated from zero: normal, naming the rig
        let (log, why) = choose("g_leak", &[("A", 2e-13, 1e-15), ("B", 0.0, 1e-15)]).unwrap();
        assert!(!log && why.unwrap().contains("B's estimate"));
        let (log, why) = choose("spool_tau", &[("A", 4e-3, 1e-4), ("C", 1e-4, 5e-5)]).unwrap();
        assert!(!log && why.unwrap().contains("C's"));
        // one vague rig in ten (a mismatch's 50 % error) does not: nine of ten are clear
        let mut ten: Vec<(&str, f64, f64)> = vec![("V", 1.4e-3, 7e-4)];
        ten.extend(std::iter::repeat_n(("A", 1e-3, 1e-5), 9));
        assert_eq!(choose("air_fraction", &ten).unwrap(), (true, None));
        ten[1] = ("W", 1e-3, 5e-4);
        assert!(!choose("air_fraction", &ten).unwrap().0);
        // a parameter that may be negative never is
        assert_eq!(choose("f_r", &[("A", 5.0, 0.1)]).unwrap(), (false, None));
        assert!(!log_capable("chi").unwrap() && log_capable("sensor_delay").unwrap());
    }
}
