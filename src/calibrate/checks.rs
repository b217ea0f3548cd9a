//! The batch's own plain-words checks of a fit, on top of the fitter's warnings: the things
//! a person should not have to spot in a table of numbers.
//!
//! - Model mismatch per trace: a channel's RMSE well above its measurement noise means the
//!   model cannot reproduce the trace with any values of the free parameters — typical of
//!   entrained air, unmodelled friction or a leak. Flagged when the RMSE exceeds
//!   [`MISMATCH_RATIO`] times the noise estimate and a floor below which no sensor
//!   resolves ([`floor`]), so a perfect fit of noise-free data is not flagged.
//! - Parameters are not checked again here: the fitter's own warnings (carried into the
//!   group's list) already name a parameter that is not identifiable, poorly determined
//!   (95 % interval wider than the value), on a bound, or strongly correlated with another.
//! - Across rigs (report time, needs every group): [`outliers`].

use super::fmt::sig;
use super::store::Row;
use crate::fit::{Warning, WarningKind};
use crate::stats::median;
use crate::trace::Channel;

/// RMSE / noise ratio above which a trace is flagged as not explained by the model (the
/// fitter's own criterion, [`crate::fit::verdict::is_mismatch`]).
pub use crate::fit::verdict::MISMATCH_RATIO;

/// Robust z-score above which a rig's value is reported as an outlier among the rigs.
pub const OUTLIER_Z: f64 = 3.5;

/// RMSE floor of a channel (by name), SI: 1 µm for the position, 100 Pa for pressures.
pub fn floor(channel: &str) -> f64 {
    crate::fit::verdict::mismatch_floor(channel)
}

/// The unit and scale a channel (by name, as the records store it) is shown in: (factor
/// from SI, unit); see [`Channel::display_unit`]. A name no channel has is shown in SI.
pub fn display_unit(channel: &str) -> (f64, &'static str) {
    Channel::from_name(channel).map_or((1.0, ""), Channel::display_unit)
}

/// Mismatch warning of one trace (at most one, naming every channel concerned).
pub fn trace_warnings(row: &Row) -> Vec<Warning> {
    // Position first, then the pressures in file order, then anything else the fitter adds.
    let order = |c: &str| Channel::FITTED.iter().position(|o| o.name() == c);
    let mut channels: Vec<&String> = row.rmse.keys().collect();
    channels.sort_by_key(|c| (order(c).unwrap_or(Channel::FITTED.len()), *c));
    let mut bad = vec![];
    for ch in channels {
        let Some(rmse) = row.rmse[ch] else { continue };
        let noise = row.noise.get(ch).copied().flatten();
        if crate::fit::verdict::is_mismatch(ch, rmse, noise) {
            let (k, unit) = display_unit(ch);
            let against = match noise {
                Some(n) if n >= floor(ch) => format!(
                    "is {}× the measurement noise of {} {unit}",
                    sig(rmse / n, 2),
                    sig(n * k, 3)
                ),
                _ => format!("with noise below {} {unit}", sig(floor(ch) * k, 3)),
            };
            bad.push(format!("{ch} RMSE {} {unit} {against}", sig(rmse * k, 3)));
        }
    }
    if bad.is_empty() {
        return vec![];
    }
    vec![Warning::new(
        WarningKind::Mismatch,
        format!(
            "{}: the model does not explain this trace: {}; look for entrained air, \
             unmodelled friction or a leak (fit --select), the units of the columns or the \
             valve sign",
            row.file,
            bad.join(", ")
        ),
    )
    .trace(row.file.clone())]
}

/// One rig's estimate of one parameter for [`outliers`]: `(group, param, value, ci_lo,
/// ci_hi)`.
pub type Estimate = (String, String, f64, Option<f64>, Option<f64>);

/// A rig whose value of a parameter stands out among the rigs.
#[derive(Debug, Clone, PartialEq)]
pub struct Outlier {
    /// Group id.
    pub group: String,
    /// Parameter.
    pub param: String,
    /// Plain-words description.
    pub text: String,
}

/// Outliers among groups: for each parameter and each group, the robust z-score of its
/// value against the *other* groups (median and 1.4826·MAD), with at least three others.
/// A group is an outlier when |z| > [`OUTLIER_Z`] and its 95 % interval does not contain
/// the others' median.
pub fn outliers(values: &[Estimate]) -> Vec<Outlier> {
    let mut out = vec![];
    let mut params: Vec<&str> = values.iter().map(|v| v.1.as_str()).collect();
    params.sort();
    params.dedup();
    for p in params {
        let rows: Vec<&Estimate> = values.iter().filter(|v| v.1 == p).collect();
        if rows.len() < 4 {
            continue;
        }
        for (i, r) in rows.iter().enumerate() {
            let others: Vec<f64> = rows
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, o)| o.2)
                .collect();
            let med = median(&others);
            let mad = 1.4826 * crate::stats::mad(&others, med);
            let inside = matches!((r.3, r.4), (Some(lo), Some(hi)) if lo <= med && med <= hi);
            if inside {
                continue;
            }
            let z = if mad > 0.0 {
                (r.2 - med) / mad
            } else if r.2 != med {
                f64::INFINITY.copysign(r.2 - med)
            } else {
                0.0
            };
            if z.abs() > OUTLIER_Z {
                out.push(Outlier {
                    group: r.0.clone(),
                    param: p.to_string(),
                    text: format!(
                        "{}: {p} = {} stands out among the rigs (median of the others {}, {})",
                        r.0,
                        sig(r.2, 4),
                        sig(med, 4),
                        if z.is_finite() {
                            format!("robust z = {:.1}", z)
                        } else {
                            "the others agree exactly".to_string()
                        }
                    ),
                });
            }
        }
    }
    out.sort_by(|a, b| (&a.group, &a.param).cmp(&(&b.group, &b.param)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn mismatch_needs_ratio_and_floor() {
        let row = |rmse: f64, noise: f64| Row {
            file: "a.csv".into(),
            sha256: String::new(),
            bytes: 0,
            status: super::super::store::RowStatus::Ok,
            role: None,
            weight: None,
            n_samples: None,
            y0: None,
            rmse: BTreeMap::from([("position".to_string(), Some(rmse))]),
            noise: BTreeMap::from([("position".to_string(), Some(noise))]),
            sensor_offset: BTreeMap::new(),
            reason: None,
            warnings: vec![],
        };
        assert!(trace_warnings(&row(2e-6, 1e-6)).is_empty());
        assert!(trace_warnings(&row(2e-7, 1e-9)).is_empty()); // below the floor
        let w = trace_warnings(&row(5e-5, 2e-6));
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("position RMSE 50.0 µm is 25× the measurement noise")
                && w[0].kind == WarningKind::Mismatch
                && w[0].trace.as_deref() == Some("a.csv"),
            "{}",
            w[0]
        );
    }

    #[test]
    fn one_odd_rig_stands_out() {
        let mut v = vec![];
        for (g, x) in [
            ("A", 7.0e8),
            ("B", 7.1e8),
            ("C", 6.9e8),
            ("D", 7.05e8),
            ("E", 2.0e8),
        ] {
            v.push((
                g.to_string(),
                "e_oil".to_string(),
                x,
                Some(x * 0.99),
                Some(x * 1.01),
            ));
        }
        let o = outliers(&v);
        assert_eq!(o.len(), 1, "{o:?}");
        assert_eq!(o[0].group, "E");
        assert!(outliers(&v[..3]).is_empty());
    }
}
