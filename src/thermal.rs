//! Oil that warms run by run (docs/effects.md, "Oil temperature"): the rig's viscous
//! damping and, optionally, its oil's bulk modulus follow the oil temperature of each run,
//!
//! ```text
//! c_eta(T) = c_eta · exp(−thermal_k_eta (T − T_ref))
//! e_oil(T) = e_oil · exp(−thermal_k_oil (T − T_ref))
//! ```
//!
//! so the rig's `c_eta` and `e_oil` are their values at the reference temperature
//! [`T_REF_C`] and a run at `T` °C is simulated on [`at_oil_temp`]. Why exponential: an oil's
//! viscosity falls by a nearly constant fraction per kelvin over the tens of kelvin a
//! rig's oil moves through (the Andrade/Reynolds law `μ ∝ exp(−k T)`), the damping of a
//! rod in its oil-filled seals is proportional to it, and the form keeps both positive for
//! any `k`. Why 40 °C: mineral oils are graded by their viscosity at 40 °C (ISO 3448), so
//! a fitted `c_eta` is the damping at the temperature the oil's data sheet quotes.
//!
//! The temperature is a property of the run (the trace's `# oil_temp_c`), not of the rig
//! file: the model's equations are unchanged, the run's rig is. A trace without a
//! temperature runs at the rig's values unless the rig follows the temperature, which
//! needs one.

use crate::error::InputError;
use crate::params::Rig;
use crate::trace::Trace;

/// The reference oil temperature of `c_eta` and `e_oil` under the thermal law, °C.
pub const T_REF_C: f64 = 40.0;

pub use crate::params::THERMAL_K_RULE as K_RULE;

/// The oil temperatures a trace may give, °C (outside: a slip of the unit, such as
/// kelvin, or a broken sensor).
pub const OIL_TEMP_RANGE_C: (f64, f64) = (-40.0, 150.0);

/// The metadata key (and column name) of a run's oil temperature (the trace's own).
pub use crate::trace::OIL_TEMP_KEY;

/// Factor `exp(−k (T − T_ref))` of a coefficient `k` at `t_c` °C.
pub fn factor(k: f64, t_c: f64) -> f64 {
    (-k * (t_c - T_REF_C)).exp()
}

/// Whether `rig` follows the oil temperature (a coefficient is non-zero).
pub fn follows(rig: &Rig) -> bool {
    rig.thermal_k_eta != 0.0 || rig.thermal_k_oil != 0.0
}

/// The rig a run at oil temperature `t_c` °C sees: `c_eta` and `e_oil` moved by the thermal
/// law, everything else as `rig` (the coefficients kept, so the result still names them).
pub fn at_oil_temp(rig: &Rig, t_c: f64) -> Rig {
    let mut r = *rig;
    r.c_eta *= factor(rig.thermal_k_eta, t_c);
    r.e_oil *= factor(rig.thermal_k_oil, t_c);
    r
}

/// The run's rig: [`at_oil_temp`] where the trace has a temperature, `rig` where it has
/// none and the rig does not follow one; an error naming the trace where the rig follows
/// the temperature and the trace has none.
pub fn run_rig(rig: &Rig, t_c: Option<f64>, source: &str) -> Result<Rig, InputError> {
    match t_c {
        Some(t) => Ok(at_oil_temp(rig, t)),
        None if follows(rig) => Err(InputError::for_file(
            source,
            format!(
                "no oil temperature ('# {OIL_TEMP_KEY} = ...' or a column '{OIL_TEMP_KEY}'), \
                 but the rig's c_eta/e_oil follow it (thermal_k_eta = {}, thermal_k_oil = {}; \
                 docs/effects.md, \"Oil temperature\")",
                rig.thermal_k_eta, rig.thermal_k_oil
            ),
        )
        .with_key(OIL_TEMP_KEY)),
        None => Ok(*rig),
    }
}

/// The oil temperature of a trace, °C (`# oil_temp_c`), checked to be a number within
/// [`OIL_TEMP_RANGE_C`]; `None` without one.
pub fn trace_oil_temp(trace: &Trace) -> Result<Option<f64>, InputError> {
    let Some(t) = trace.meta_f64(OIL_TEMP_KEY)? else {
        return Ok(None);
    };
    check_oil_temp(t).map_err(|why| {
        InputError::for_file(
            &*trace.source,
            format!("metadata '{OIL_TEMP_KEY}' = {t}: {why}"),
        )
        .with_key(OIL_TEMP_KEY)
    })?;
    Ok(Some(t))
}

/// A rig file's rig at a requested oil temperature (`simulate` and `design` with
/// `oil_temp`): [`at_oil_temp`] after [`check_oil_temp`]; the reason, for the caller to
/// prefix with its spelling of the setting, where `t` is out of range or the rig has no
/// thermal law to move it there. `design` then zeroes the coefficients itself (it runs at
/// that one temperature).
pub fn rig_at_requested(rig: &Rig, t: f64) -> Result<Rig, String> {
    check_oil_temp(t)?;
    if !follows(rig) {
        return Err(
            "the rig has no thermal law (thermal_k_eta and thermal_k_oil are 0), \
                    so no temperature moves it (docs/effects.md, \"Oil temperature\")"
                .into(),
        );
    }
    Ok(at_oil_temp(rig, t))
}

/// The design's note for a law designed at oil temperature `t` °C on `rig` (the rig at
/// that temperature), as DESIGN.json's notes and both front ends say it.
pub fn design_note(t: f64, rig: &Rig) -> String {
    format!(
        "designed for the rig at oil temperature {t} °C: c_eta {} N s/m, e_oil {} Pa",
        crate::numfmt::sig(rig.c_eta, 5),
        crate::numfmt::sig(rig.e_oil, 4)
    )
}

/// Checks an oil temperature in °C.
pub fn check_oil_temp(t: f64) -> Result<(), String> {
    let (lo, hi) = OIL_TEMP_RANGE_C;
    if t.is_finite() && (lo..=hi).contains(&t) {
        Ok(())
    } else {
        Err(format!(
            "an oil temperature in °C must lie in [{lo}, {hi}] (kelvin? subtract 273.15)"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_law_is_one_at_the_reference_and_falls_with_a_positive_coefficient() {
        let mut rig = Rig::reference();
        rig.thermal_k_eta = 0.02;
        rig.thermal_k_oil = 0.004;
        let at_ref = at_oil_temp(&rig, T_REF_C);
        assert_eq!((at_ref.c_eta, at_ref.e_oil), (rig.c_eta, rig.e_oil));
        let warm = at_oil_temp(&rig, 50.0);
        assert!((warm.c_eta / rig.c_eta - (-0.2f64).exp()).abs() < 1e-15);
        assert!((warm.e_oil / rig.e_oil - (-0.04f64).exp()).abs() < 1e-15);
        // Without coefficients a temperature changes nothing, and no temperature is fine.
        let plain = Rig::reference();
        assert_eq!(at_oil_temp(&plain, 25.0), plain);
        assert_eq!(run_rig(&plain, None, "t.csv").unwrap(), plain);
        let e = run_rig(&rig, None, "t.csv").unwrap_err();
        assert_eq!((e.file(), e.key()), (Some("t.csv"), Some(OIL_TEMP_KEY)));
        assert!(check_oil_temp(300.0).unwrap_err().contains("kelvin"));
        assert!(check_oil_temp(f64::NAN).is_err() && check_oil_temp(25.0).is_ok());
    }

    /// A logged `oil_temp_c` column gives the run its mean; a header line and a column
    /// together, or a value that is no number, are refused naming the column.
    #[test]
    fn an_oil_temperature_column_gives_its_mean() {
        use crate::trace::{parse_trace, ReadOptions};
        let text = "time_s,position_m,oil_temp_c\n0,0.02,27.0\n0.001,0.02,\n0.002,0.02,28.0\n";
        let tr = parse_trace(text, "t.csv", &ReadOptions::default()).unwrap();
        assert_eq!(trace_oil_temp(&tr).unwrap(), Some(27.5));
        let twice = format!("# oil_temp_c = 27\n{text}");
        let e = parse_trace(&twice, "t.csv", &ReadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("given twice"), "{e}");
        let bad = text.replace("28.0", "warm");
        let e = parse_trace(&bad, "t.csv", &ReadOptions::default()).unwrap_err();
        assert!(e.to_string().contains("'warm' is not a number"), "{e}");
        let kelvin = text.replace("27.0", "300.0").replace("28.0", "301.0");
        let tr = parse_trace(&kelvin, "t.csv", &ReadOptions::default()).unwrap();
        assert!(trace_oil_temp(&tr)
            .unwrap_err()
            .to_string()
            .contains("kelvin"));
    }

    #[test]
    fn a_coefficient_outside_its_rule_is_refused_by_name() {
        let mut rig = Rig::reference();
        let e = rig.set("thermal_k_eta", 0.3).unwrap_err();
        assert_eq!(e.key(), Some("thermal_k_eta"));
        assert!(
            e.to_string().contains("strictly between -0.2 and 0.2"),
            "{e}"
        );
        rig.set("thermal_k_oil", -0.01).unwrap();
        assert!(rig.is_off("thermal_k_eta") && !rig.is_off("thermal_k_oil"));
    }
}
