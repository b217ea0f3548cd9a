//! A per-trace or thermal fit as a design sees it (docs/design.md, "A fit with per-trace
//! parameters"): the rig at the traces' mean, their spread an allowance around it.

use super::outcome::FitOutcome;
use crate::thermal::{factor, OIL_TEMP_KEY, T_REF_C};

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

/// A thermal fit as a design at oil temperature `t_c` °C sees it (docs/design.md, "A fit
/// with per-trace parameters"): `c_eta` (and `e_oil` where it follows the temperature too)
/// at `t_c` by the fitted law, its standard error and correlations those of
/// `ln c(T) = ln c_ref − k (T − T_ref)` to first order in the fit's covariance of
/// `c_ref` and `k`, the coefficient gone from `params`, `rig` and the correlations (a
/// design runs at one temperature), and no per-run record, so the runs' half range is no
/// drift allowance. An error (the reason, for the caller to prefix with the flag) where
/// the fit has no thermal law.
pub fn at_oil_temp(fit: &FitOutcome, t_c: f64) -> Result<FitOutcome, String> {
    let follows: Vec<(&str, &str)> = [("c_eta", "thermal_k_eta"), ("e_oil", "thermal_k_oil")]
        .into_iter()
        .filter(|(_, k)| fit.rig.get(*k).is_some_and(|v| *v != 0.0))
        .collect();
    if follows.is_empty() {
        return Err(format!(
            "the fit has no thermal law (thermal_k_eta and thermal_k_oil are 0), so it \
             knows the rig only at its runs' temperatures; refit with --select thermal on \
             traces that carry '# {OIL_TEMP_KEY} = ...' (docs/effects.md, \"Oil temperature\")"
        ));
    }
    let d = t_c - T_REF_C;
    let names = &fit.correlation.names;
    let rho = |a: &str, b: &str| -> f64 {
        let i = names.iter().position(|n| n == a);
        let j = names.iter().position(|n| n == b);
        match (i, j) {
            (Some(i), Some(j)) => fit
                .correlation
                .matrix
                .get(i)
                .and_then(|r| r.get(j))
                .copied()
                .filter(|r| r.is_finite())
                .unwrap_or(0.0),
            _ => 0.0,
        }
    };
    let mut out = fit.clone();
    for (base, k) in follows {
        let f = factor(fit.rig[k], t_c);
        if let Some(v) = fit.rig.get(base) {
            out.rig.insert(base.to_string(), v * f);
        }
        let sk = fit.params.get(k).map_or(0.0, |p| p.stderr).max(0.0);
        if let Some(p) = fit.params.get(base) {
            // Relative standard error of c(T): var(ln c) + d² var(k) − 2 d cov(ln c, k).
            let rc = (p.stderr / p.value).abs();
            let var = rc * rc + d * d * sk * sk - 2.0 * d * rho(base, k) * rc * sk;
            let sd = var.max(0.0).sqrt();
            let value = p.value * f;
            let e = out.params.get_mut(base).expect("cloned");
            e.value = value;
            e.stderr = value * sd;
            e.stderr_fitted = if e.log_space { sd } else { value * sd };
            e.ci95 = [value * (-1.96 * sd).exp(), value * (1.96 * sd).exp()];
            e.ci95_white = e.ci95;
            e.ci95_method = crate::fit::vocabulary::records::Ci95Method::ThermalLaw;
            // Its correlations with the others: cov(ln c(T), x) = cov(ln c, x) − d cov(k, x).
            if let Some(i) = names.iter().position(|n| n == base) {
                for (j, other) in names.iter().enumerate() {
                    if j == i || other == k || sd == 0.0 {
                        continue;
                    }
                    let r = (rho(base, other) * rc - d * rho(k, other) * sk) / sd;
                    let r = r.clamp(-1.0, 1.0);
                    if let Some(row) = out.correlation.matrix.get_mut(i) {
                        if let Some(c) = row.get_mut(j) {
                            *c = r;
                        }
                    }
                    if let Some(c) = out
                        .correlation
                        .matrix
                        .get_mut(j)
                        .and_then(|row| row.get_mut(i))
                    {
                        *c = r;
                    }
                }
            }
        }
        out.params.remove(k);
        out.rig.remove(k);
        out.per_trace.remove(base);
        out.correlation.remove(k);
    }
    Ok(out)
}
