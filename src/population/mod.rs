//! A fleet of rigs as a population (`calibrate --population`, docs/fleet.md): from every
//! rig's FIT.json (estimates and covariance), the population's mean, spread and
//! correlation by the global two-stage EM, each rig's empirical-Bayes (shrunk) values,
//! and the rigs the population does not explain.
//!
//! One job per module:
//! - [`input`]: read the FIT.json files of one or several OUTDIRs (shards);
//! - [`coords`]: whether a parameter's population is log-normal or normal;
//! - [`em`]: the two-stage EM with each rig's measurement error;
//! - [`outliers`]: the leave-one-rig-out Mahalanobis check and the refit without the
//!   flagged rigs;
//! - [`spread`]: the restricted profile-likelihood interval of a spread;
//! - [`stats`]: the distribution functions they need;
//! - [`json`]: the file population.json.
//!
//! Coordinates ([`coords`]): a parameter that `crate::params` marks log-scaled, or a
//! magnitude bounded at zero that every rig has clearly above zero, is modelled as
//! log-normal across the fleet (the EM works on `ln value`, a rig's standard error
//! becoming `stderr/value`); the others as normal.

pub mod coords;
pub mod em;
pub mod input;
pub mod json;
pub mod outliers;
pub mod spread;
pub mod stats;

use crate::error::InputError;
use crate::params::Rig;
use em::Obs;
use input::RigRecord;
use json::{
    Excluded, Method, OddParam, OutlierCheck, PopCorrelation, PopParam, PopRig, PopulationFile,
    RigValue,
};
use nalgebra::{DMatrix, DVector};
use std::collections::BTreeMap;

/// A standardised distance from the population above which a parameter is named as one
/// that makes a flagged rig odd.
pub const NAME_Z: f64 = 3.0;

/// A parameter joins the population when at least this share of the usable rigs (and
/// two) fitted it; rarer ones are an effect only some rigs have.
pub const MIN_SHARE: f64 = 0.5;

/// The population is fitted with a full covariance when every pair of its parameters
/// was fitted together on at least `max(FULL_MIN, FULL_PER_PARAM · p)` rigs, else with
/// a diagonal one (a full covariance of p parameters from fewer rigs is mostly noise).
pub const FULL_MIN: usize = 10;
/// See [`FULL_MIN`].
pub const FULL_PER_PARAM: usize = 3;

/// One usable rig: its id, record and observation.
struct Usable<'a> {
    rec: &'a RigRecord,
    fit: &'a crate::fit::FitOutcome,
    obs: Obs,
}

/// The rig's estimates of `names` in fitted coordinates (a parameter it did not fit, or
/// fitted without a finite standard error, or a log-scaled one at or below zero, is
/// missing), with their covariance from its correlation.
fn observe(fit: &crate::fit::FitOutcome, names: &[String], logs: &[bool]) -> Obs {
    let mut idx = vec![];
    let mut y = vec![];
    let mut sd = vec![];
    for (k, name) in names.iter().enumerate() {
        let Some(pe) = fit.params.get(name) else {
            continue;
        };
        let (v, s) = (pe.value, pe.stderr);
        if !v.is_finite() || !s.is_finite() || s < 0.0 || (logs[k] && v <= 0.0) {
            continue;
        }
        idx.push(k);
        if logs[k] {
            y.push(v.ln());
            sd.push(s / v);
        } else {
            y.push(v);
            sd.push(s);
        }
    }
    let c = DMatrix::from_fn(idx.len(), idx.len(), |a, b| {
        if a == b {
            // a zero error (a value the fit pinned) gets a floor of 1e-9 relative
            return (sd[a] * sd[a]).max((1e-9 * y[a].abs()).powi(2)).max(1e-300);
        }
        let r = fit
            .correlation
            .between(&names[idx[a]], &names[idx[b]])
            .unwrap_or(0.0);
        let r = if r.is_finite() {
            r.clamp(-1.0, 1.0)
        } else {
            0.0
        };
        r * sd[a] * sd[b]
    });
    Obs {
        idx,
        y: DVector::from_vec(y),
        c,
    }
}

fn to_native(x: f64, log: bool) -> f64 {
    if log {
        x.exp()
    } else {
        x
    }
}

fn list(v: &[String]) -> String {
    const SHOW: usize = 8;
    if v.len() <= SHOW {
        v.join(", ")
    } else {
        format!("{}, ... ({} in all)", v[..SHOW].join(", "), v.len())
    }
}

/// The population of a fleet read by [`input::read_fleet`]. Errors (one line): fewer than
/// two usable rigs, no parameter fitted on enough of them, an unknown parameter name.
pub fn estimate(records: &[RigRecord]) -> Result<PopulationFile, InputError> {
    let mut excluded = vec![];
    let mut notes = vec![];
    let mut ok: Vec<(&RigRecord, &crate::fit::FitOutcome)> = vec![];
    for r in records {
        match &r.fit {
            Ok(f) => ok.push((r, f)),
            Err(why) => excluded.push(Excluded {
                rig: r.rig.clone(),
                source: r.source.display().to_string(),
                why: why.clone(),
            }),
        }
    }
    if ok.len() < 2 {
        let why = if records.is_empty() {
            "no rig found".to_string()
        } else if ok.is_empty() {
            format!("none of the {} rigs has a usable fit", records.len())
        } else {
            format!("only one rig ({}) has a usable fit", ok[0].0.rig)
        };
        return Err(InputError::new(format!(
            "population: {why}; a population needs at least two rigs (the per-rig fits are unchanged)"
        )));
    }
    // which parameters: fitted (free) on enough rigs
    let mut count: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for (r, f) in &ok {
        for name in f.params.keys() {
            count.entry(name.clone()).or_default().push(r.rig.clone());
        }
    }
    let n_ok = ok.len();
    let need = ((MIN_SHARE * n_ok as f64).ceil() as usize).max(2);
    let mut names = vec![];
    let mut rare: Vec<(String, Vec<String>)> = vec![];
    for (name, rigs) in &count {
        Rig::info(name).map_err(|e| InputError::new(format!("population: {e}")))?;
        if rigs.len() >= need {
            names.push(name.clone());
            if rigs.len() < n_ok {
                let lacking: Vec<String> = ok
                    .iter()
                    .filter(|(r, _)| !rigs.contains(&r.rig))
                    .map(|(r, _)| r.rig.clone())
                    .collect();
                notes.push(format!(
                    "{name} is fitted on {} of {n_ok} rigs; the others ({}) say nothing about it (missing, not zero)",
                    rigs.len(),
                    list(&lacking)
                ));
            }
        } else {
            notes.push(format!(
                "{name} is fitted on {} of {n_ok} rigs ({}): too few for a population of it; a rig that has it as an effect is flagged",
                rigs.len(),
                list(rigs)
            ));
            rare.push((name.clone(), rigs.clone()));
        }
    }
    if names.is_empty() {
        return Err(InputError::new(format!(
            "population: no parameter is fitted on at least {need} of the {n_ok} usable rigs (the rigs were fitted with different --free lists)"
        )));
    }
    let mut logs: Vec<bool> = vec![];
    for name in &names {
        let est: Vec<(&str, f64, f64)> = ok
            .iter()
            .filter_map(|(r, f)| {
                f.params
                    .get(name)
                    .map(|pe| (r.rig.as_str(), pe.value, pe.stderr))
            })
            .collect();
        let (log, why) = coords::choose(name, &est)?;
        logs.push(log);
        notes.extend(why);
    }
    let p = names.len();
    let mut usable: Vec<Usable> = vec![];
    for (r, f) in &ok {
        let obs = observe(f, &names, &logs);
        if obs.idx.is_empty() {
            excluded.push(Excluded {
                rig: r.rig.clone(),
                source: r.source.display().to_string(),
                why: format!(
                    "it fitted none of {} with a finite standard error",
                    names.join(", ")
                ),
            });
            continue;
        }
        usable.push(Usable {
            rec: r,
            fit: f,
            obs,
        });
    }
    let obs: Vec<Obs> = usable.iter().map(|u| u.obs.clone()).collect();
    if !outliers::covers(&obs, p) {
        return Err(InputError::new(format!(
            "population: some of {} have a finite standard error on fewer than two rigs; no population can be fitted",
            names.join(", ")
        )));
    }
    let mut pair_min = usize::MAX;
    for a in 0..p {
        for b in a..p {
            let c = obs
                .iter()
                .filter(|o| o.idx.contains(&a) && o.idx.contains(&b))
                .count();
            pair_min = pair_min.min(c);
        }
    }
    let full = p > 1 && pair_min >= FULL_MIN.max(FULL_PER_PARAM * p);
    if p > 1 && !full {
        notes.push(format!(
            "the population's covariance is fitted diagonal: {pair_min} rigs fit every pair of its {p} parameters, fewer than the {} a full one needs",
            FULL_MIN.max(FULL_PER_PARAM * p)
        ));
    }
    let sc = outliers::screen(&obs, p, full);
    let fit = &sc.fit;
    let kept: Vec<usize> = (0..obs.len()).filter(|&i| !sc.scores[i].flag).collect();
    let kept_obs: Vec<Obs> = kept.iter().map(|&i| obs[i].clone()).collect();
    let post = em::posteriors(&obs, &fit.mu, &fit.omega);

    // population parameters
    let t_of = |n: usize| stats::t_quantile(0.975, (n.max(2) - 1) as f64);
    let mut params = BTreeMap::new();
    for (k, name) in names.iter().enumerate() {
        let with: Vec<usize> = kept
            .iter()
            .copied()
            .filter(|&i| obs[i].idx.contains(&k))
            .collect();
        let nk = with.len();
        let sd = fit.omega[(k, k)].sqrt();
        let half = t_of(nk) * fit.v_mu[(k, k)].sqrt();
        let (ys, cs): (Vec<f64>, Vec<f64>) = with
            .iter()
            .map(|&i| {
                let a = obs[i].idx.iter().position(|&j| j == k).unwrap();
                (obs[i].y[a], obs[i].c[(a, a)])
            })
            .unzip();
        let sd_ci95 = spread::sd_interval(&ys, &cs);
        let ms: Vec<f64> = with.iter().map(|&i| post[i].0[k]).collect();
        let mm = ms.iter().sum::<f64>() / nk.max(1) as f64;
        let sd_m =
            (ms.iter().map(|m| (m - mm).powi(2)).sum::<f64>() / (nk.max(2) - 1) as f64).sqrt();
        let unit = Rig::info(name)
            .map(|i| i.unit.to_string())
            .unwrap_or_default();
        params.insert(
            name.clone(),
            PopParam {
                mean: to_native(fit.mu[k], logs[k]),
                sd,
                mean_ci95: [
                    to_native(fit.mu[k] - half, logs[k]),
                    to_native(fit.mu[k] + half, logs[k]),
                ],
                sd_ci95,
                log_space: logs[k],
                unit,
                n_rigs: nk,
                shrinkage: if sd > 0.0 {
                    (1.0 - sd_m / sd).clamp(0.0, 1.0)
                } else {
                    1.0
                },
            },
        );
    }
    let matrix = (0..p)
        .map(|a| {
            (0..p)
                .map(|b| fit.omega[(a, b)] / (fit.omega[(a, a)] * fit.omega[(b, b)]).sqrt())
                .collect()
        })
        .collect();

    // rigs
    let mut rigs = BTreeMap::new();
    let mut flagged = vec![];
    for (i, u) in usable.iter().enumerate() {
        let o = &u.obs;
        let (m, s) = &post[i];
        let ci = em::spd_inverse(&o.c).unwrap_or_else(|| DMatrix::zeros(o.idx.len(), o.idx.len()));
        let mut values = BTreeMap::new();
        for (a, &k) in o.idx.iter().enumerate() {
            // m = (I - W) μ + W y with W = S Eᵀ C⁻¹: the data's weight on this parameter
            let w: f64 = (0..o.idx.len())
                .map(|b| s[(k, o.idx[b])] * ci[(b, a)])
                .sum();
            let half = 1.959_963_985 * s[(k, k)].sqrt();
            let pe = &u.fit.params[&names[k]];
            values.insert(
                names[k].clone(),
                RigValue {
                    own: pe.value,
                    own_stderr: pe.stderr,
                    shrunk: to_native(m[k], logs[k]),
                    shrunk_ci95: [
                        to_native(m[k] - half, logs[k]),
                        to_native(m[k] + half, logs[k]),
                    ],
                    shrinkage: (1.0 - w).clamp(0.0, 1.0),
                },
            );
        }
        let scr = &sc.scores[i];
        let mut odd: Vec<OddParam> = vec![];
        let mut flag = scr.flag;
        if flag {
            let mut zs: Vec<(usize, f64, f64)> = scr
                .z
                .iter()
                .map(|&(k, r, v)| (k, r, r / v.sqrt()))
                .collect();
            zs.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()).then(a.0.cmp(&b.0)));
            let named: Vec<&(usize, f64, f64)> = zs
                .iter()
                .enumerate()
                .filter(|(j, z)| *j == 0 || z.2.abs() >= NAME_Z)
                .map(|(_, z)| z)
                .collect();
            for &&(k, r, z) in &named {
                let own = u.fit.params[&names[k]].value;
                let centre = to_native(fit.mu[k], logs[k]);
                let ratio = if logs[k] { r.exp() } else { own / centre };
                let unit = match params[&names[k]].unit.as_str() {
                    "-" => String::new(),
                    u => format!(" {u}"),
                };
                let text = if logs[k] {
                    format!(
                        "{} ×{} of the population's median (z = {})",
                        names[k],
                        crate::numfmt::sig(ratio, 3),
                        crate::numfmt::sig(z, 2)
                    )
                } else {
                    format!(
                        "{} {}{unit} against the population's {}{unit}, ×{} (z = {})",
                        names[k],
                        crate::numfmt::sig(own, 3),
                        crate::numfmt::sig(centre, 3),
                        crate::numfmt::sig(ratio, 3),
                        crate::numfmt::sig(z, 2)
                    )
                };
                odd.push(OddParam {
                    name: names[k].clone(),
                    own,
                    population: centre,
                    ratio,
                    z,
                    text,
                });
            }
        }
        // an effect only a few rigs fit, present on this one
        for (name, holders) in &rare {
            if !holders.contains(&u.rec.rig) {
                continue;
            }
            let Some(pe) = u.fit.params.get(name) else {
                continue;
            };
            let mut reference = Rig::reference();
            let present = reference.set(name, pe.value).is_ok()
                && !reference.is_off(name)
                && Rig::info(name).is_ok_and(|i| i.effect);
            if present {
                flag = true;
                odd.push(OddParam {
                    name: name.clone(),
                    own: pe.value,
                    population: f64::NAN,
                    ratio: f64::NAN,
                    z: f64::NAN,
                    text: format!(
                        "{name} = {}{}: an effect only {} of the {n_ok} rigs have",
                        crate::numfmt::sig(pe.value, 3),
                        if pe.unit == "-" || pe.unit.is_empty() {
                            String::new()
                        } else {
                            format!(" {}", pe.unit)
                        },
                        holders.len()
                    ),
                });
            }
        }
        if flag {
            flagged.push(u.rec.rig.clone());
        }
        rigs.insert(
            u.rec.rig.clone(),
            PopRig {
                source: u.rec.source.display().to_string(),
                status: u.fit.status.word().to_string(),
                params: values,
                outlier: OutlierCheck {
                    flag,
                    score: scr.d2,
                    p_value: scr.p_value,
                    parameters: odd,
                },
            },
        );
    }
    flagged.sort();
    if kept_obs.len() * 2 < obs.len() {
        notes.push(format!(
            "{} of {} rigs are off the population: the fleet has no common population (check the rigs' settings)",
            obs.len() - kept_obs.len(),
            obs.len()
        ));
    }
    // the population-centre rig
    let mut rig = usable[0].fit.rig.clone();
    for (k, name) in names.iter().enumerate() {
        rig.insert(name.clone(), to_native(fit.mu[k], logs[k]));
    }
    Ok(PopulationFile {
        format: json::FORMAT,
        version: env!("CARGO_PKG_VERSION").to_string(),
        params,
        correlation: PopCorrelation {
            names: names.clone(),
            matrix,
        },
        rigs,
        outliers: flagged,
        excluded,
        notes,
        rig,
        method: Method {
            estimator: "two-stage-em".into(),
            covariance: if full { "full" } else { "diagonal" }.into(),
            iterations: fit.iterations,
            converged: fit.converged,
            outlier_check: if obs.len() <= outliers::LOO_MAX {
                "leave-one-out"
            } else {
                "in-sample"
            }
            .into(),
            threshold: sc.threshold,
            rounds: sc.rounds,
        },
    })
}
