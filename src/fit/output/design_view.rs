//! A per-trace or thermal fit as a design sees it (docs/design.md, "A fit with per-trace
//! parameters"): the rig at the traces' mean, their spread an allowance around it.

use super::outcome::FitOutcome;

/// The fit as a design sees it (docs/design.md, "A fit with per-trace parameters"): a law
/// is designed for the rig at the **mean** of the traces' values, and their spread is an
/// allowance around it ([`allowances`]). A per-trace parameter already has its mean in
/// `params` and `rig`; a thermal one has its value at 40 °C there, which is replaced by
/// the mean over the runs, and its coefficient (which needs a run's temperature a
/// design does not have) leaves `params`, `rig` and the correlation matrix.
pub fn design_view(fit: &FitOutcome) -> FitOutcome {
    let mut out = fit.clone();
    for (name, p) in &fit.per_trace {
        if p.kind != "thermal" {
            continue;
        }
        if let Some(e) = out.params.get_mut(name) {
            e.value = p.mean;
            e.stderr = p.mean_stderr;
            e.ci95 = p.mean_ci95;
            e.ci95_white = p.mean_ci95;
            e.ci95_method = crate::fit::vocabulary::records::Ci95Method::PerTraceMean;
        }
        out.rig.insert(name.clone(), p.mean);
        let k = match name.as_str() {
            "c_eta" => "thermal_k_eta",
            _ => "thermal_k_oil",
        };
        out.params.remove(k);
        out.rig.remove(k);
        out.correlation.remove(k);
    }
    out
}

/// The allowance of each parameter that differs by trace, `(name, relative half-width)`:
/// half the range of its traces' values over their mean, so that the box around the
/// mean holds every trace's value. Parameters `spread` names keep the user's value.
pub fn allowances(fit: &FitOutcome, spread: &[(String, f64)]) -> Vec<(String, f64)> {
    fit.per_trace
        .iter()
        .filter(|(n, p)| p.half_range_rel.is_finite() && !spread.iter().any(|(s, _)| s == *n))
        .map(|(n, p)| (n.clone(), p.half_range_rel))
        .collect()
}
