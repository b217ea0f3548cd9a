//! What a fit says about a parameter that differs from trace to trace (docs/effects.md,
//! "Per-trace parameters"): FIT.json's `per_trace`.
//!
//! Two kinds of fit make one: a parameter fitted with one value per trace (`per_trace`,
//! each value a θ coordinate of its own trace, [`crate::fit::evaluation::problem::Setup::per_trace`]), and
//! `c_eta` / `e_oil` under the thermal law ([`crate::thermal`]), whose value in each run
//! follows from the shared value at 40 °C and the coefficient. For each, every trace's
//! value (the one its run sees) gets a standard error and a 95 % interval from the fit's
//! covariance by the delta method, and so do their **mean** and their **spread** (the
//! sample standard deviation across the traces). The **homogeneity** statistic is the
//! Wald test that every trace has the same value, χ² with `n − 1` degrees of freedom:
//! the question `--select drift` asks by a score test before the fit.
//!
//! **Which covariance.** The white-noise one, or where the residuals are coloured the
//! wider of it and the sandwich (as for the shared parameters). A per-trace value has no
//! between-trace interval: its trace alone informs it (its leverage is 1), so leaving the
//! trace out leaves nothing to compare with, which is the rule the shared parameters
//! follow where one trace holds 90 % of their information. The traces' disagreement is
//! what the per-trace values *are*: the spread reports it. Conversely the shared
//! parameters' between-trace interval is computed with the per-trace values profiled out
//! of each trace (they are its own coordinates), so a drift the fit has taken in no
//! longer widens them.

use super::uncertainty::{t_quantile_975, Uncertainty};
use super::whiteness::chi2_crit_1pct;
use crate::fit::evaluation::problem::{FreeParam, Setup};
use crate::fit::vocabulary::records::{Correlation, ParamEstimate, PerTraceParam, TraceValue};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// One quantity's value in each trace and its gradient in θ (each a sparse row).
struct Rows {
    values: Vec<f64>,
    grads: Vec<Vec<(usize, f64)>>,
    log: bool,
}

/// The parameters of `setup` that differ by trace at θ `th`: the per-trace ones, and
/// `c_eta` / `e_oil` where the thermal law moves them (a coefficient free or non-zero, the
/// traces with temperatures).
fn varying(setup: &Setup, th: &DVector<f64>) -> Vec<(String, &'static str, Rows)> {
    let nt = setup.traces.len();
    let Ok(shared) = setup.rig_at(th) else {
        return vec![];
    };
    let mut out = vec![];
    let free_index = |name: &str| setup.free.iter().position(|p| p.name == name);
    for (x, k_name) in [("c_eta", "thermal_k_eta"), ("e_oil", "thermal_k_oil")] {
        let per = setup.per_trace.iter().position(|p| p.name == x);
        let k_free = free_index(k_name);
        let thermal = k_free.is_some() || shared.get(k_name).is_some_and(|k| k != 0.0);
        let with_temps = setup.traces.iter().all(|t| t.oil_temp.is_some());
        if per.is_none() && !(thermal && with_temps) {
            continue;
        }
        // The value's own coordinate: its per-trace ones, or its shared free one; none for
        // a fixed value the thermal law moves (no uncertainty of its own, but the
        // coefficient's).
        let own = match per {
            Some(pp) => Some((None, &setup.per_trace[pp])),
            None => free_index(x).map(|i| (Some(i), &setup.free[i])),
        };
        let log = match own {
            Some((_, p)) => p.log,
            None => match crate::params::Rig::info(x) {
                Ok(info) => info.log_scale,
                Err(_) => continue,
            },
        };
        let mut rows = Rows {
            values: vec![],
            grads: vec![],
            log,
        };
        for k in 0..nt {
            let Ok(run) = setup.rig_for(th, k) else {
                return vec![];
            };
            let v = run.get(x).unwrap_or(f64::NAN);
            let mut grad = vec![];
            if let Some((xi, p)) = own {
                let i = match (xi, per) {
                    (Some(i), _) => i,
                    (None, Some(pp)) => setup.per_trace_index(pp, k),
                    (None, None) => unreachable!("one of the two"),
                };
                // d(run value)/dθ_i: the value's own derivative times the thermal factor,
                // which is run value / value.
                let own_value = p.from_theta(th[i]);
                let g = if own_value != 0.0 { v / own_value } else { 1.0 };
                grad.push((i, p.dvalue_dtheta(th[i]) * g));
            }
            if thermal && with_temps {
                grad.extend(thermal_grad(setup, k_free, k, v));
            }
            rows.values.push(v);
            rows.grads.push(grad);
        }
        let kind = if per.is_some() {
            "per-trace"
        } else {
            "thermal"
        };
        out.push((x.to_string(), kind, rows));
    }
    for (pp, p) in setup.per_trace.iter().enumerate() {
        if p.name == "c_eta" || p.name == "e_oil" {
            continue;
        }
        let mut rows = Rows {
            values: vec![],
            grads: vec![],
            log: p.log,
        };
        for k in 0..nt {
            let i = setup.per_trace_index(pp, k);
            rows.values.push(p.from_theta(th[i]));
            rows.grads.push(vec![(i, p.dvalue_dtheta(th[i]))]);
        }
        out.push((p.name.clone(), "per-trace", rows));
    }
    out
}

/// `∂v/∂θ` of a run value `v` through a free thermal coefficient (θ index `k_free`).
fn thermal_grad(setup: &Setup, k_free: Option<usize>, k: usize, v: f64) -> Vec<(usize, f64)> {
    let (Some(i), Some(t)) = (k_free, setup.traces[k].oil_temp) else {
        return vec![];
    };
    let scale = setup.free[i].info.scale;
    vec![(i, -(t - crate::thermal::T_REF_C) * v * scale)]
}

/// `aᵀ C b` of two sparse rows.
fn quad(c: &DMatrix<f64>, a: &[(usize, f64)], b: &[(usize, f64)]) -> f64 {
    a.iter()
        .map(|&(i, x)| b.iter().map(|&(j, y)| x * c[(i, j)] * y).sum::<f64>())
        .sum()
}

/// The sum of sparse rows with weights.
fn combine(rows: &[Vec<(usize, f64)>], w: &[f64]) -> Vec<(usize, f64)> {
    let mut out: BTreeMap<usize, f64> = BTreeMap::new();
    for (r, &wk) in rows.iter().zip(w) {
        for &(i, x) in r {
            *out.entry(i).or_default() += wk * x;
        }
    }
    out.into_iter().collect()
}

/// The covariances a variance is taken from: the white one, and where `coloured` also the
/// sandwich (the wider is used).
pub(crate) struct Covariances<'a> {
    /// The white-noise covariance of every θ coordinate.
    pub white: &'a DMatrix<f64>,
    /// The sandwich covariance.
    pub coloured: &'a DMatrix<f64>,
    /// Whether the residuals are coloured.
    pub use_coloured: bool,
}

impl Covariances<'_> {
    fn var(&self, a: &[(usize, f64)]) -> f64 {
        let w = quad(self.white, a, a);
        if self.use_coloured {
            let c = quad(self.coloured, a, a);
            if c.is_finite() {
                return w.max(c);
            }
        }
        w
    }
}

/// A 95 % interval of `v` with standard error `se` (in log space for a log-scaled value).
fn interval(v: f64, se: f64, log: bool, t: f64) -> [f64; 2] {
    if log && v > 0.0 {
        let h = t * se / v;
        [v * (-h).exp(), v * h.exp()]
    } else {
        [v - t * se, v + t * se]
    }
}

/// FIT.json's `per_trace` of the fit of `setup` at θ `th` (empty for a fit without
/// a parameter that differs by trace).
pub(crate) fn estimates(
    setup: &Setup,
    th: &DVector<f64>,
    u: &Uncertainty,
    cov: &Covariances<'_>,
) -> BTreeMap<String, PerTraceParam> {
    let t = t_quantile_975(u.dof);
    let nt = setup.traces.len();
    let mut out = BTreeMap::new();
    for (name, kind, rows) in varying(setup, th) {
        let unit = crate::params::Rig::info(&name).map_or("", |i| i.unit);
        let n = nt as f64;
        let traces: Vec<TraceValue> = (0..nt)
            .map(|k| {
                let v = rows.values[k];
                let se = cov.var(&rows.grads[k]).sqrt();
                TraceValue {
                    source: setup.traces[k].source.clone(),
                    oil_temp_c: setup.traces[k].oil_temp,
                    value: v,
                    stderr: se,
                    ci95: interval(v, se, rows.log, t),
                }
            })
            .collect();
        let mean = rows.values.iter().sum::<f64>() / n;
        let g_mean = combine(&rows.grads, &vec![1.0 / n; nt]);
        let mean_se = cov.var(&g_mean).sqrt();
        let dev: Vec<f64> = rows.values.iter().map(|v| v - mean).collect();
        let sd = if nt > 1 {
            (dev.iter().map(|d| d * d).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            f64::NAN
        };
        let sd_se = if sd > 0.0 {
            let w: Vec<f64> = dev.iter().map(|d| d / ((n - 1.0) * sd)).collect();
            cov.var(&combine(&rows.grads, &w)).sqrt()
        } else {
            f64::NAN
        };
        let (lo, hi) = rows
            .values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        // Wald test of equal values: the differences to the first trace.
        let homogeneity = if nt > 1 {
            let d =
                DVector::from_iterator(nt - 1, (1..nt).map(|k| rows.values[k] - rows.values[0]));
            let diff: Vec<Vec<(usize, f64)>> = (1..nt)
                .map(|k| {
                    combine(
                        &[rows.grads[k].clone(), rows.grads[0].clone()],
                        &[1.0, -1.0],
                    )
                })
                .collect();
            let v = DMatrix::from_fn(nt - 1, nt - 1, |a, b| {
                let w = quad(cov.white, &diff[a], &diff[b]);
                if cov.use_coloured {
                    w.max(quad(cov.coloured, &diff[a], &diff[b]))
                } else {
                    w
                }
            });
            v.pseudo_inverse(1e-12)
                .map(|vi| (d.transpose() * vi * &d)[(0, 0)])
                .unwrap_or(f64::NAN)
        } else {
            f64::NAN
        };
        out.insert(
            name,
            PerTraceParam {
                kind: kind.into(),
                unit: unit.into(),
                traces,
                mean,
                mean_stderr: mean_se,
                mean_ci95: interval(mean, mean_se, rows.log, t),
                sd,
                sd_stderr: sd_se,
                half_range_rel: 0.5 * (hi - lo) / mean.abs(),
                homogeneity,
                homogeneity_dof: nt.saturating_sub(1),
                homogeneity_crit_1pct: chi2_crit_1pct(nt.saturating_sub(1).max(1)),
            },
        );
    }
    out
}

/// The `params` entry of a per-trace parameter: its mean over the traces (the value the
/// fitted rig has), with the mean's standard error and interval.
pub(crate) fn mean_estimate(p: &FreeParam, est: &PerTraceParam) -> ParamEstimate {
    ParamEstimate {
        value: est.mean,
        stderr: est.mean_stderr,
        ci95: est.mean_ci95,
        unit: p.info.unit.to_string(),
        start: p.start,
        log_space: p.log,
        stderr_fitted: if p.log {
            est.mean_stderr / est.mean
        } else {
            est.mean_stderr / p.info.scale
        },
        bounds: [p.bounds.0, p.bounds.1],
        ci95_method: crate::fit::vocabulary::records::Ci95Method::PerTraceMean,
        stderr_coloured: f64::NAN,
        ci95_coloured: [f64::NAN; 2],
        ci95_white: est.mean_ci95,
        stderr_between: f64::NAN,
        ci95_between: [f64::NAN; 2],
        ci95_width_ratio: 1.0,
    }
}

/// FIT.json's correlation matrix: the shared free parameters' (as the covariance has
/// them), then each per-trace parameter's mean (in θ units: its log for a log-scaled
/// one), so that `design --robust` draws the mean with its correlations.
pub(crate) fn correlation(setup: &Setup, th: &DVector<f64>, u: &Uncertainty) -> Correlation {
    let nf = setup.free.len();
    let nt = setup.traces.len();
    let mut names: Vec<String> = setup.free.iter().map(|p| p.name.clone()).collect();
    let mut rows: Vec<Vec<(usize, f64)>> = (0..nf).map(|i| vec![(i, 1.0)]).collect();
    for (pp, p) in setup.per_trace.iter().enumerate() {
        names.push(p.name.clone());
        // θ of the mean: d ln(mean) = Σ v_k dθ_k / (n mean) for a log-scaled value.
        let vals: Vec<f64> = (0..nt)
            .map(|k| p.from_theta(th[setup.per_trace_index(pp, k)]))
            .collect();
        let mean = vals.iter().sum::<f64>() / nt as f64;
        rows.push(
            (0..nt)
                .map(|k| {
                    let i = setup.per_trace_index(pp, k);
                    let d = p.dvalue_dtheta(th[i]) / nt as f64;
                    (i, if p.log { d / mean } else { d / p.info.scale })
                })
                .collect(),
        );
    }
    let n = names.len();
    let matrix = (0..n)
        .map(|r| {
            (0..n)
                .map(|c| {
                    if r < nf && c < nf {
                        return u.correlation[(r, c)];
                    }
                    let v = quad(&u.cov, &rows[r], &rows[c]);
                    let d = (quad(&u.cov, &rows[r], &rows[r]) * quad(&u.cov, &rows[c], &rows[c]))
                        .sqrt();
                    if d > 0.0 && d.is_finite() {
                        v / d
                    } else if r == c {
                        1.0
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect();
    Correlation { names, matrix }
}
