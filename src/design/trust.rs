//! The gate on the fit a robust design rests on (`design --robust FIT.json`).
//!
//! A design is only as good as its plant. The gate reads the fit's own verdict, the
//! `status` of FIT.json made no better than its typed warnings say
//! ([`crate::fit::verdict::WarningKind::verdict`], the one table `fit`, `calibrate`, the
//! report and the Python package use), and keeps no second copy of the fitter's checks:
//!
//! - `ok`: the design rests on it as it is;
//! - `fitted-with-warnings`: the design goes ahead and says so on its first line; the
//!   parameters the warnings name (on a bound, not determined) are taken as uncertain over
//!   their intervals, as undetermined ones always are ([`warned_parameters`]);
//! - `mismatch`, `not-converged`, `failed`: the values are not the rig's, so the design is
//!   refused unless forced (`--accept-fit-warnings`, `accept_fit_warnings=True`), and a
//!   forced design says so first.

use crate::fit::verdict::{Verdict, Warning, WarningKind};
use crate::fit::FitOutcome;
use crate::params::Rig;

/// How the command line forces a design past the gate.
pub const FORCE_FLAG: &str = "--accept-fit-warnings";

/// The verdict a design reads from a fit: its recorded status, made no better than its
/// typed warnings imply (a hand-edited `status` cannot hide a warning the file carries).
pub fn verdict(fit: &FitOutcome) -> Verdict {
    fit.status.max(Verdict::of(true, &fit.warnings))
}

/// The parameters a fit's warnings say are not sound (on a bound of the search, not
/// determined): a design takes them over their intervals rather than a Gaussian.
pub fn warned_parameters(fit: &FitOutcome) -> Vec<String> {
    let mut names: Vec<String> = fit
        .warnings
        .iter()
        .filter(|w| matches!(w.kind, WarningKind::Bound | WarningKind::Undetermined))
        .filter_map(|w| w.parameter.clone())
        .filter(|p| fit.params.contains_key(p))
        .collect();
    names.sort();
    names.dedup();
    names
}

/// The reasons behind a verdict, one short phrase each (a warning's parameter, trace or
/// kind), for the one-line messages.
fn reasons(fit: &FitOutcome) -> String {
    let phrase = |w: &Warning| {
        let kind = serde_json::to_value(w.kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        match (&w.parameter, &w.trace) {
            (Some(p), _) => format!("{kind} {p}"),
            (None, Some(t)) => format!("{kind} in {t}"),
            (None, None) => kind,
        }
    };
    let mut list: Vec<String> = Verdict::reasons(&fit.warnings).map(phrase).collect();
    if !fit.converged && list.is_empty() {
        list.push("the solver did not converge".into());
    }
    list.dedup();
    list.join(", ")
}

/// What to do about a refused fit, from its warnings' own hints first.
fn ways_out(fit: &FitOutcome, force: &str) -> String {
    let mut ways: Vec<String> = fit
        .warnings
        .iter()
        .filter(|w| w.kind.verdict() > Verdict::Ok)
        .filter_map(|w| w.hint.as_ref().map(ToString::to_string))
        .collect();
    ways.dedup();
    let v = verdict(fit);
    if v == Verdict::Mismatch {
        // The whole effects table, from its one list.
        let table: Vec<&str> = crate::fit::vocabulary::effects::Effect::ALL
            .iter()
            .map(|e| e.name())
            .collect();
        ways.push(format!(
            "refit with the rig's effects chosen by the data (`pneuhyd fit TRACES --free ... --select {}`, docs/effects.md), or leave out the trace the model does not explain",
            table.join(",")
        ));
    }
    if v == Verdict::NotConverged {
        ways.push("refit from several starts (--multistart) or other start values".into());
    }
    ways.push(format!("design anyway with {force}"));
    ways.join("; ")
}

/// The refusal of a fit whose verdict a design cannot rest on.
pub fn refusal(path: &str, fit: &FitOutcome, force: &str) -> String {
    format!(
        "--robust {path}: the fit's status is {} ({}), so its values are not the rig's and a law designed on them would not land on it; ways out: {}",
        verdict(fit),
        reasons(fit),
        ways_out(fit, force)
    )
}

/// The first line of a design on a fit that is not `ok` (`None` for an `ok` fit).
fn first_line(path: &str, fit: &FitOutcome, forced: bool, force: &str) -> Option<String> {
    let v = verdict(fit);
    if v == Verdict::Ok {
        return None;
    }
    let warned = warned_parameters(fit);
    let taken = if warned.is_empty() {
        String::new()
    } else {
        format!(
            "; {} taken as uncertain over their intervals",
            warned.join(", ")
        )
    };
    Some(if forced {
        format!(
            "FORCED with {force}: the fit {path} is {v} ({}); the design may not land on the rig{taken}",
            reasons(fit)
        )
    } else {
        format!("the fit {path} is {v} ({}){taken}", reasons(fit))
    })
}

/// What a robust design takes from a fit, for every front end alike (the command line,
/// the Python package).
#[derive(Debug, Clone)]
pub struct FittedBasis {
    /// The nominal rig: the base rig with the fit's values set.
    pub rig: Rig,
    /// The fit's verdict, as the gate read it.
    pub verdict: Verdict,
    /// The line a design report opens with when the fit is not `ok`.
    pub first_line: Option<String>,
    /// Whether that line is the note of a forced design.
    pub forced: bool,
}

/// The gate and the nominal rig (see the module docs): `base` with the fit's values set,
/// or the refusal when the verdict is worse than `fitted-with-warnings` and `accept` is
/// false. `force` names how the caller accepts ([`FORCE_FLAG`] on the command line, a
/// keyword in Python).
pub fn fitted_basis(
    path: &str,
    fit: &FitOutcome,
    base: Rig,
    accept: bool,
    force: &str,
) -> Result<FittedBasis, crate::error::InputError> {
    let v = verdict(fit);
    let forced = !v.designable();
    if forced && !accept {
        return Err(crate::error::InputError::new(refusal(path, fit, force)));
    }
    let rig =
        crate::rig_file::fitted_on(base, fit).map_err(|e| e.in_file(path).context("--robust"))?;
    Ok(FittedBasis {
        rig,
        verdict: v,
        first_line: first_line(path, fit, forced, force),
        forced,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::json::parse_fit_json;

    fn fit(extra: &str) -> FitOutcome {
        parse_fit_json(&format!(
            r#"{{"params": {{"c_eta": {{"value": 250.0, "stderr": 2.0, "ci95": [246, 254], "bounds": [10, 1000], "log_space": true}},
            "g_leak": {{"value": 4.0e-13, "stderr": 2e-14, "ci95": [3.6e-13, 4.4e-13], "bounds": [0, 1.4e-12]}}}},
            "rig": {{"c_eta": 250.0, "g_leak": 4.0e-13}}, "converged": true{extra}}}"#
        ))
        .unwrap()
    }

    #[test]
    fn an_ok_fit_with_a_tiny_parameter_mid_range_is_designed_on_as_it_is() {
        let f = fit(r#", "status": "ok", "residual_variance": 1.002"#);
        let b = fitted_basis("F.json", &f, Rig::reference(), false, FORCE_FLAG).unwrap();
        assert_eq!(
            (b.verdict, b.first_line, b.forced),
            (Verdict::Ok, None, false)
        );
        assert_eq!(b.rig.g_leak, 4.0e-13);
        // The design's uncertainty takes it as a Gaussian of its standard error: nothing
        // about a value of 4e-13 in bounds of 1.4e-12 is a bound or undetermined.
        let cov = crate::design::uncertainty::FitCovariance::from_fit(&f).unwrap();
        assert!(
            cov.intervals.is_empty() && cov.notes.is_empty(),
            "{:?}",
            cov.notes
        );
    }

    #[test]
    fn fitted_with_warnings_designs_with_a_first_line_and_takes_the_warned_over_intervals() {
        let f = fit(r#", "status": "fitted-with-warnings", "warnings": [
            {"kind": "bound", "parameter": "c_eta", "text": "c_eta sits at its upper bound"},
            {"kind": "correlated", "parameter": "g_leak", "text": "correlated"}]"#);
        let b = fitted_basis("F.json", &f, Rig::reference(), false, FORCE_FLAG).unwrap();
        let line = b.first_line.unwrap();
        assert!(!b.forced);
        assert!(
            line.contains("fitted-with-warnings")
                && line.contains("bound c_eta")
                && line.contains("c_eta taken as uncertain"),
            "{line}"
        );
        assert_eq!(warned_parameters(&f), ["c_eta"]);
    }

    #[test]
    fn a_mismatch_is_refused_unless_forced_and_a_hidden_warning_counts() {
        // The status says ok, but the file carries a mismatch: the warning wins.
        let f = fit(r#", "status": "ok", "warnings": [
            {"kind": "mismatch", "trace": "run3.csv", "text": "run3.csv is not explained"}]"#);
        assert_eq!(verdict(&f), Verdict::Mismatch);
        let e = fitted_basis("F.json", &f, Rig::reference(), false, FORCE_FLAG).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("status is mismatch")
                && msg.contains("mismatch in run3.csv")
                && msg.contains("--select")
                && msg.contains(FORCE_FLAG),
            "{msg}"
        );
        let b = fitted_basis("F.json", &f, Rig::reference(), true, FORCE_FLAG).unwrap();
        assert!(b.forced && b.first_line.unwrap().starts_with("FORCED with"));
    }

    #[test]
    fn a_fit_that_did_not_converge_is_refused() {
        let f = fit(r#", "status": "not-converged""#);
        let msg = fitted_basis("F.json", &f, Rig::reference(), false, "x=True")
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("not-converged") && msg.contains("x=True"),
            "{msg}"
        );
    }
}
