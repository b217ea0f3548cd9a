//! Trust gates on the fit a robust design rests on (`design --robust FIT.json`).
//!
//! A design is only as good as its plant. A fit whose residuals are well above the
//! noise, or not white, has left an effect of the rig out of its model: its parameters
//! are biased beyond their intervals, and a law designed on it misses the band on the rig
//! it was fitted to (issue 11: +377 µm on rig C from the base-model fit). A parameter
//! sitting on a bound of the fit (not on a physical limit) is not where the data want it.
//! [`flags`] names each of these from the typed FIT.json ([`FitOutcome`]); a design
//! ([`fitted_basis`], the CLI and the Python package alike) refuses a flagged fit unless
//! `--accept-fit-warnings` (`accept_fit_warnings=True`), and then says so first.
//!
//! The thresholds are the fitter's own ([`MISFIT_VARIANCE`], [`COLOURED_SHARE`]), so a
//! fit that `pneuhyd fit` warns about is exactly a fit that `design` refuses.

use crate::fit::assess::COLOURED_SHARE;
use crate::fit::{FitOutcome, MISFIT_VARIANCE};
use crate::params::{Rig, Rule};

/// One reason not to trust a fit, with its name (as in the messages) and the numbers.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FitFlag {
    /// Short name: `residual variance`, `whiteness` or `on a bound`.
    pub flag: &'static str,
    /// What exactly, with the numbers.
    pub detail: String,
}

impl std::fmt::Display for FitFlag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.flag, self.detail)
    }
}

/// The physical limits of a parameter (its rule's ends), where a bound is not a flag: a
/// friction of zero at the bound 0 is a rig without friction, not a fit held back.
fn physical_limits(name: &str) -> (f64, f64) {
    match Rig::info(name).map(|i| i.rule) {
        Ok(Rule::NonNegative) | Ok(Rule::Positive) => (0.0, f64::INFINITY),
        Ok(Rule::Between(lo, hi)) | Ok(Rule::FromBelow(lo, hi)) => (lo, hi),
        _ => (f64::NEG_INFINITY, f64::INFINITY),
    }
}

/// Why the fit does not explain its traces, or holds a parameter at a bound of the search
/// (empty: nothing to refuse). Numbers a hand-written FIT.json leaves out (no residual
/// variance, no whiteness record, no bounds) raise no flag.
pub fn flags(fit: &FitOutcome) -> Vec<FitFlag> {
    let mut out = vec![];
    let s2 = fit.residual_variance;
    if s2.is_finite() && s2 > MISFIT_VARIANCE {
        out.push(FitFlag {
            flag: "residual variance",
            detail: format!(
                "{s2:.3} times the noise variance (above {MISFIT_VARIANCE}): the model does not describe the traces to the noise"
            ),
        });
    }
    let n = fit.whiteness.len();
    let failed = fit.whiteness.iter().filter(|w| !w.white).count();
    if n > 0 && failed as f64 > COLOURED_SHARE * n as f64 {
        out.push(FitFlag {
            flag: "whiteness",
            detail: format!(
                "the residuals are not white in {failed} of {n} trace channels (Ljung-Box, 1 %): the model leaves structure in them"
            ),
        });
    }
    for (name, p) in &fit.params {
        let [lo, hi] = p.bounds;
        let v = p.value;
        if !(lo.is_finite() && hi.is_finite() && v.is_finite() && hi > lo) {
            continue;
        }
        // The fitter's test, in its working coordinate (log space for log-scaled ones).
        let th = |x: f64| if p.log_space && x > 0.0 { x.ln() } else { x };
        let (tlo, thi, tv) = (th(lo), th(hi), th(v));
        let w = 1e-6 * (thi - tlo).abs().max(1.0);
        let (plo, phi) = physical_limits(name);
        let side = if tv <= tlo + w && lo > plo {
            "lower"
        } else if tv >= thi - w && hi < phi {
            "upper"
        } else {
            continue;
        };
        out.push(FitFlag {
            flag: "on a bound",
            detail: format!(
                "{name} = {} sits at its {side} bound ({}): the data want it beyond, so its value and interval are not what the rig has (widen --bounds {name} and refit)",
                crate::numfmt::sig(v, 4),
                crate::numfmt::sig(if side == "lower" { lo } else { hi }, 4)
            ),
        });
    }
    out
}

/// How the command line forces a design past the gates.
pub const FORCE_FLAG: &str = "--accept-fit-warnings";

/// The refusal: every flag, and the ways forward (`force` names how the caller designs
/// anyway: [`FORCE_FLAG`] on the command line, a keyword in Python).
pub fn refusal(path: &str, flags: &[FitFlag]) -> String {
    refusal_forced_by(path, flags, FORCE_FLAG)
}

/// [`refusal`] with the caller's way of forcing.
pub fn refusal_forced_by(path: &str, flags: &[FitFlag], force: &str) -> String {
    format!(
        "--robust {path}: the fit is flagged ({}), so a law designed on it would not land on the rig; ways out: refit with the rig's effects chosen by the data (`pneuhyd fit TRACES --free ... --select air,spool,spool2,delay,stribeck,leak`, docs/effects.md), record more or longer experiments (docs/calibrate.md), or design anyway with {force}",
        flags
            .iter()
            .map(|f| f.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    )
}

/// The first line of a report of a design forced past the gates.
fn forced_line_by(path: &str, flags: &[FitFlag], force: &str) -> String {
    format!(
        "FORCED with {force}: the fit {path} is flagged ({}); the design may not land on the rig",
        flags.iter().map(|f| f.flag).collect::<Vec<_>>().join(", ")
    )
}

/// What a robust design takes from a fit, for every front end alike (the command line,
/// the Python package): the nominal rig is `base` with the fit's values set, and a flagged
/// fit is refused unless `accept` (then the returned line heads the design's report).
/// `force` names how the caller accepts (see [`refusal_forced_by`]).
pub fn fitted_basis(
    path: &str,
    fit: &FitOutcome,
    mut base: Rig,
    accept: bool,
    force: &str,
) -> Result<(Rig, Option<String>), crate::error::InputError> {
    let fl = flags(fit);
    let forced = if fl.is_empty() {
        None
    } else if accept {
        Some(forced_line_by(path, &fl, force))
    } else {
        return Err(crate::error::InputError::new(refusal_forced_by(
            path, &fl, force,
        )));
    };
    for (k, v) in &fit.rig {
        base.set(k, *v)
            .map_err(|e| e.in_file(path).context("--robust"))?;
    }
    Ok((base, forced))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::json::parse_fit_json;

    fn fit(extra: &str) -> FitOutcome {
        parse_fit_json(&format!(
            r#"{{"params": {{"c_eta": {{"value": 250.0, "stderr": 2.0, "ci95": [246, 254], "bounds": [10, 1000], "log_space": true}},
            "f_c": {{"value": 0.0, "stderr": 0.002, "ci95": [0, 0.004], "bounds": [0, 1000]}}}}{extra}}}"#
        ))
        .unwrap()
    }

    #[test]
    fn a_clean_fit_and_a_physical_limit_raise_no_flag() {
        assert!(flags(&fit(r#", "residual_variance": 1.002"#)).is_empty());
    }

    #[test]
    fn misfit_colour_and_bounds_are_flagged_by_name() {
        let f = fit(
            r#", "residual_variance": 127.4, "whiteness": [{"white": false}, {"white": true}]"#,
        );
        let names: Vec<_> = flags(&f).iter().map(|f| f.flag).collect();
        assert_eq!(names, ["residual variance", "whiteness"]);
        let mut f = fit("");
        f.params.get_mut("c_eta").unwrap().value = 1000.0;
        let fl = flags(&f);
        assert_eq!(fl.len(), 1);
        assert!(fl[0].detail.contains("c_eta") && fl[0].detail.contains("upper"));
        let msg = refusal("FIT.json", &fl);
        assert!(
            msg.contains("on a bound")
                && msg.contains("--select")
                && msg.contains("--accept-fit-warnings")
        );
    }
}
