//! The drift a robust design from a fit allows by default: how far a physical rig's
//! effect parameters move between the calibration and the use of a law.
//!
//! A fit pins a rig as it was on the day of its traces, often to a fraction of a per cent.
//! The effects are the parameters that do not stay there: a spool's lag follows the
//! temperature of its oil and its wear, a sensor's delay the controller's cycle and bus
//! load, the entrained air the oil's recent history (it comes out at rest and goes back
//! in with churning), a seal's leak the oil's viscosity (laminar, so ∝ 1/μ: 10 K warmer
//! oil leaks about a quarter more). A design that covers only the fit's intervals covers
//! a rig that will not be there next week. So `design --robust FIT.json` spreads every
//! effect that is on in the fitted rig by its allowance below, around the fitted value
//! (the corners of the box, as `--spread` does), unless `--spread` names the parameter
//! (its value wins) or `--no-drift` turns the allowance off. The base parameters
//! (`c_eta`, volumes, the oil's modulus) are left to the fit's intervals and to
//! `--spread`: a warm-oil c_eta is a per-morning question for `--spread c_eta=...`.

use crate::params::Rig;

/// The default drift allowances: (parameter, relative half-width, why).
pub const DRIFT: [(&str, f64, &str); 5] = [
    (
        "spool_tau",
        0.2,
        "a spool's lag follows its oil's temperature and its wear",
    ),
    (
        "spool_wn",
        0.2,
        "a spool's bandwidth follows its oil's temperature and its wear",
    ),
    (
        "sensor_delay",
        0.25,
        "the reading's delay moves with the controller's cycle and bus load",
    ),
    (
        "air_fraction",
        1.0,
        "entrained air comes out at rest and goes back in with churning (0 to twice the fit)",
    ),
    (
        "g_leak",
        0.25,
        "a laminar leak goes as 1/viscosity: about a quarter more for 10 K warmer oil",
    ),
];

/// The allowances that apply to `rig` (the fitted plant): every entry of [`DRIFT`] whose
/// parameter is on (non-zero) in it and that `spread` does not name.
pub fn allowances(rig: &Rig, spread: &[(String, f64)]) -> Vec<(String, f64)> {
    DRIFT
        .iter()
        .filter(|(name, _, _)| rig.get(name).is_some_and(|v| v != 0.0))
        .filter(|(name, _, _)| !spread.iter().any(|(n, _)| n == name))
        .map(|(name, rel, _)| (name.to_string(), *rel))
        .collect()
}

/// The note a design with a drift allowance carries (stdout, DESIGN.toml, DESIGN.json),
/// naming the settings in backquotes: the command line says their flags on stdout, the
/// files keep the words both front ends write.
pub fn note(drift: &[(String, f64)]) -> String {
    format!(
        "drift allowance after the fit: {} around the fitted values (docs/design.md, \"Drift after the fit\"; `spread` NAME=REL overrides one, `no_drift` turns it off)",
        drift
            .iter()
            .map(|(n, r)| format!("{n} ±{} %", crate::numfmt::sig(100.0 * r, 3)))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_effects_that_are_on_and_unnamed_drift() {
        let mut rig = Rig::reference();
        assert!(allowances(&rig, &[]).is_empty());
        rig.spool_wn = 220.0;
        rig.air_fraction = 1e-3;
        let a = allowances(&rig, &[("air_fraction".into(), 0.5)]);
        assert_eq!(a, vec![("spool_wn".to_string(), 0.2)]);
        for (name, rel, _) in DRIFT {
            assert!(Rig::info(name).is_ok() && rel > 0.0);
        }
    }
}
