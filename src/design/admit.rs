//! Scenarios the model can run: a robust design is only as good as its worst scenario,
//! so a scenario whose simulation fails is never skipped in silence and never ends the
//! design with a bare integrator message.
//!
//! Before the QP loop every scenario runs the design's first simulations (the probe:
//! the full-opening run of the horizon check and the starting law). A scenario whose
//! probe fails is **pulled toward the nominal rig** along its own direction: its
//! uncertain parameters are moved to a fraction `f` of their distance from the nominal
//! values (in log space for a log-scaled parameter, so a sigma point stays on the line
//! of its Gaussian), and `f` is bisected to the largest value that simulates. The
//! design then covers the pulled point; the note says which scenario, with its
//! parameter values before and after, why it failed, and by how much it was pulled
//! (stdout, DESIGN.toml, DESIGN.json `uncertainty.pulled`). When no fraction down to
//! [`MIN_FRACTION`] simulates, the design stops with status 2 naming the scenario.
//!
//! Why pull rather than drop: a dropped corner is a direction the design silently does
//! not cover; the pulled point still constrains the law in that direction, as far as
//! the model can follow, and the report says how far that is.

use super::uncertainty::RigScenario;
use crate::error::{Error, InputError, SimError};
use crate::numfmt;
use crate::params::Rig;
use rayon::prelude::*;

/// Bisection steps on the fraction: the kept fraction is within `2^-10` (0.1 %) of the
/// largest one that simulates.
pub const PULL_BISECTIONS: usize = 10;

/// Smallest fraction of its distance a scenario is pulled to: below it the scenario is
/// the nominal rig for every purpose, and the design stops naming it instead.
pub const MIN_FRACTION: f64 = 1.0 / 1024.0;

/// A scenario that did not simulate and was pulled toward the nominal rig.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Pull {
    /// The scenario's name.
    pub scenario: String,
    /// The fraction of its distance from the nominal rig it keeps, in `(0, 1)`.
    pub fraction: f64,
    /// Its uncertain parameters as the uncertainty gave them.
    pub original: Vec<(String, f64)>,
    /// Its uncertain parameters after the pull (what the design uses).
    pub pulled: Vec<(String, f64)>,
    /// Why the original point did not simulate.
    pub reason: String,
}

impl Pull {
    /// The note of the report: which scenario, why, by how much, from where to where.
    pub fn note(&self) -> String {
        format!(
            "scenario '{}' ({}) does not simulate ({}): pulled toward the nominal rig to {} % of its distance ({}); the design covers the pulled point, not the original",
            self.scenario,
            list(&self.original),
            self.reason,
            numfmt::sig(100.0 * self.fraction, 2),
            list(&self.pulled)
        )
    }
}

/// `name = value, ...` with four significant digits: the parameter values of a
/// scenario in a message.
pub fn list(params: &[(String, f64)]) -> String {
    params
        .iter()
        .map(|(n, v)| format!("{n} = {}", numfmt::sig(*v, 4)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The error that ends a design on a scenario it cannot simulate (status 2): the
/// scenario by name and parameter values, what was being run, and why it failed.
pub fn failure(s: &RigScenario, during: &str, e: &SimError) -> Error {
    let params = if s.params.is_empty() {
        "the fitted or given values".to_string()
    } else {
        list(&s.params)
    };
    let during = if during.is_empty() {
        String::new()
    } else {
        format!(" {during}")
    };
    InputError::new(format!(
        "scenario '{}' ({params}) cannot be simulated{during}: {e}; narrow the uncertainty (`spread`, the fit's intervals) or check the rig (docs/design.md, \"Scenarios that do not simulate\")",
        s.name
    ))
    .into()
}

/// A scenario's simulation that failed inside a batch of them: the scenario's index
/// among the problem's scenarios, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Failed {
    /// Index of the scenario.
    pub index: usize,
    /// Why its simulation failed.
    pub error: SimError,
}

/// The results of a batch of simulations in order, or the failure of the first one
/// (in batch order, so the scenario named does not depend on the thread count);
/// `scenario_of(k)` is the scenario of the batch's `k`-th run.
pub fn all_or_first_failure<T>(
    results: Vec<Result<T, SimError>>,
    scenario_of: impl Fn(usize) -> usize,
) -> Result<Vec<T>, Failed> {
    let mut out = Vec::with_capacity(results.len());
    for (k, r) in results.into_iter().enumerate() {
        match r {
            Ok(t) => out.push(t),
            Err(error) => {
                return Err(Failed {
                    index: scenario_of(k),
                    error,
                })
            }
        }
    }
    Ok(out)
}

/// `v0` moved to fraction `f` of the way to `v`: geometrically for a log-scaled
/// parameter with both ends positive, linearly otherwise.
fn toward(name: &str, v0: f64, v: f64, f: f64) -> f64 {
    let log = Rig::info(name).is_ok_and(|i| i.log_scale) && v0 > 0.0 && v > 0.0;
    if log {
        v0 * (v / v0).powf(f)
    } else {
        v0 + f * (v - v0)
    }
}

/// The scenario's rig and parameter values at fraction `f` of its distance from
/// `nominal`, or `None` when that rig breaks a parameter rule.
fn at_fraction(nominal: &Rig, s: &RigScenario, f: f64) -> Option<(Rig, Vec<(String, f64)>)> {
    let mut rig = *nominal;
    let mut vals = vec![];
    for (name, v) in &s.params {
        let v0 = nominal.get(name)?;
        let x = toward(name, v0, *v, f);
        rig.set(name, x).ok()?;
        vals.push((name.clone(), x));
    }
    rig.validate().ok()?;
    Some((rig, vals))
}

/// A scenario's probe result, with its pulled rig and the pull when it was pulled.
type Admitted<T> = (T, Option<(Rig, Pull)>);

/// A probe that passed at a pulled point: its result, rig and parameter values.
type Probed<T> = (T, Rig, Vec<(String, f64)>);

/// Runs `probe` on every scenario (in parallel; the first is the nominal rig) and pulls
/// each one whose probe fails toward the nominal rig (see the module docs). Returns the
/// probe's result per scenario (of the pulled point where pulled) and the pulls, in
/// scenario order. The nominal rig's failure, or a scenario that does not simulate even
/// at [`MIN_FRACTION`], is an error naming it (status 2).
pub fn admit<T, P>(
    scenarios: &mut [RigScenario],
    probe: P,
) -> Result<(Vec<T>, Vec<Option<Pull>>), Error>
where
    T: Send,
    P: Fn(&Rig) -> Result<T, SimError> + Sync,
{
    let nominal = scenarios[0].rig;
    let first = probe(&nominal).map_err(|e| failure(&scenarios[0], "", &e))?;
    let rest: Vec<Result<Admitted<T>, Error>> = scenarios[1..]
        .par_iter()
        .map(|s| match probe(&s.rig) {
            Ok(t) => Ok((t, None)),
            Err(e) => pull(&nominal, s, &e, &probe).map(|(t, rig, p)| (t, Some((rig, p)))),
        })
        .collect();
    let mut results = vec![first];
    let mut pulls = vec![None];
    for (s, r) in scenarios[1..].iter_mut().zip(rest) {
        let (t, pulled) = r?;
        results.push(t);
        pulls.push(pulled.map(|(rig, p)| {
            s.rig = rig;
            s.params.clone_from(&p.pulled);
            p
        }));
    }
    Ok((results, pulls))
}

/// Bisects the fraction of a scenario whose probe failed with `e` (see the module docs).
fn pull<T, P>(
    nominal: &Rig,
    s: &RigScenario,
    e: &SimError,
    probe: &P,
) -> Result<(T, Rig, Pull), Error>
where
    P: Fn(&Rig) -> Result<T, SimError>,
{
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let mut best: Option<Probed<T>> = None;
    for _ in 0..PULL_BISECTIONS {
        let mid = 0.5 * (lo + hi);
        match at_fraction(nominal, s, mid)
            .and_then(|(rig, vals)| probe(&rig).ok().map(|t| (t, rig, vals)))
        {
            Some(ok) => {
                lo = mid;
                best = Some(ok);
            }
            None => hi = mid,
        }
    }
    match best {
        Some((t, rig, pulled)) if lo >= MIN_FRACTION => Ok((
            t,
            rig,
            Pull {
                scenario: s.name.clone(),
                fraction: lo,
                original: s.params.clone(),
                pulled,
                reason: e.to_string(),
            },
        )),
        _ => Err(failure(
            s,
            &format!(
                "(nor pulled toward the nominal rig to {} % of its distance)",
                numfmt::sig(100.0 * MIN_FRACTION, 1)
            ),
            e,
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(name: &str, params: &[(&str, f64)]) -> RigScenario {
        let mut rig = Rig::reference();
        for (n, v) in params {
            rig.set(n, *v).unwrap();
        }
        RigScenario {
            name: name.into(),
            rig,
            params: params.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        }
    }

    /// A probe that "fails to simulate" above a damping of 1000 N s/m.
    fn probe(rig: &Rig) -> Result<f64, SimError> {
        if rig.c_eta > 1000.0 {
            Err(SimError::NonPhysical {
                t: 0.5,
                why: "c_eta too high for this test".into(),
            })
        } else {
            Ok(rig.c_eta)
        }
    }

    #[test]
    fn a_failing_scenario_is_pulled_geometrically_to_the_edge_of_what_simulates() {
        // c_eta is log-scaled: from 300 toward 30,000 the edge 1000 lies at the fraction
        // ln(1000/300) / ln(100) = 0.2614 of the way, and the bisection keeps the largest
        // fraction below it within 2^-10. e_oil moves along by the same fraction.
        let mut sc = vec![
            scenario("nominal", &[]),
            scenario("fine", &[("c_eta", 400.0)]),
            scenario("stiff", &[("c_eta", 30_000.0), ("e_oil", 7e10)]),
        ];
        sc[0].params.clear();
        let (res, pulls) = admit(&mut sc, probe).unwrap();
        assert_eq!(res[..2], [300.0, 400.0]);
        assert!(pulls[0].is_none() && pulls[1].is_none());
        let p = pulls[2].as_ref().unwrap();
        let edge = (1000.0f64 / 300.0).ln() / 100.0f64.ln();
        assert!(
            p.fraction <= edge && p.fraction > edge - 1.0 / 1024.0,
            "{} vs {edge}",
            p.fraction
        );
        let c = sc[2].rig.c_eta;
        assert!(c <= 1000.0 && c > 990.0, "{c}");
        assert_eq!(res[2], c);
        let e_want = 7e8 * 100f64.powf(p.fraction);
        assert!((sc[2].rig.e_oil / e_want - 1.0).abs() < 1e-12);
        assert_eq!(sc[2].params, p.pulled);
        let note = p.note();
        assert!(
            note.starts_with("scenario 'stiff' (c_eta = 30000, e_oil = 7e10) does not simulate (non-physical state")
                && note.contains("pulled toward the nominal rig to 26 % of its distance (c_eta = 9"),
            "{note}"
        );
    }

    #[test]
    fn a_scenario_that_fails_next_to_the_nominal_rig_stops_the_design_naming_it() {
        let mut sc = vec![
            scenario("nominal", &[]),
            scenario("edge", &[("c_eta", 30_000.0)]),
        ];
        sc[0].params.clear();
        let always = |_: &Rig| -> Result<(), SimError> {
            Err(SimError::TooManySteps {
                t: 1.0,
                max_steps: 10,
            })
        };
        let e = admit(&mut sc, always).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(
            e.to_string().starts_with(
                "scenario 'nominal' (the fitted or given values) cannot be simulated: integrator exceeded"
            ),
            "{e}"
        );
        let only_nominal = |r: &Rig| -> Result<(), SimError> {
            if r.c_eta == 300.0 {
                Ok(())
            } else {
                Err(SimError::TooManySteps {
                    t: 1.0,
                    max_steps: 10,
                })
            }
        };
        let e = admit(&mut sc, only_nominal).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        let msg = e.to_string();
        assert!(
            msg.starts_with("scenario 'edge' (c_eta = 30000) cannot be simulated (nor pulled toward the nominal rig to 0.1 % of its distance): integrator exceeded 10 steps"),
            "{msg}"
        );
    }
}
