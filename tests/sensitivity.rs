//! Issue #17, acceptance 1: the fit's Jacobian from the forward sensitivities
//! (`pneuhyd::sensitivity`, internal differentiation of the Rodas4 steps) against the
//! oracle the fit used so far: central differences of frozen replays at rtol 1e-10
//! (`Evaluator::jacobian_full(.., true, FINAL_FD_STEP)`), on every trace of every dataset
//! rig with the parameters the README's main job frees there (its FIT.json says which),
//! at the committed optimum, and on the effects the selection may add (Stribeck, leak).
//!
//! The measure is the one of the issue: per column, `‖J_sens − J_fd‖ / ‖J_fd‖` over all
//! the trace's rows, at most 1e-6. The oracle itself is good to ~1e-8 here (its central
//! step 1e-4 in θ, the frozen replays' grid moved by events and spool contacts), so a
//! wrong term (a missing jump, a lost spool derivative, a delay sign) fails by orders.

use nalgebra::DVector;
use pneuhyd::fit::problem::{Evaluator, Setup};
use pneuhyd::fit::FINAL_FD_STEP;
use pneuhyd::params::Rig;
use pneuhyd::simulate::SimOptions;
use pneuhyd::trace::{read_trace, ReadOptions, Trace};
use std::path::Path;
use std::sync::atomic::AtomicU64;

const ACCEPT: f64 = 1e-6;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The committed fit of a dataset rig: its rig, free set, traces and their `y0`.
struct Committed {
    rig: Rig,
    free: Vec<String>,
    traces: Vec<Trace>,
    y0: Vec<f64>,
}

fn committed(group: &str) -> Committed {
    let path = root().join(format!("fits/groups/{group}/FIT.json"));
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut rig = Rig::reference();
    for (k, v) in fit["rig"].as_object().unwrap() {
        rig.set(k, v.as_f64().unwrap()).unwrap();
    }
    let free = fit["settings"]["free"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let mut traces = vec![];
    let mut y0 = vec![];
    for t in fit["traces"].as_array().unwrap() {
        let src = t["source"].as_str().unwrap();
        traces
            .push(read_trace(&root().join("datasets").join(src), &ReadOptions::default()).unwrap());
        y0.push(t["y0"].as_f64().unwrap());
    }
    Committed {
        rig,
        free,
        traces,
        y0,
    }
}

/// Worst per-column relative disagreement over every trace, with a report line per
/// (trace, column) above a tenth of the acceptance.
fn agreement(c: &Committed, what: &str) -> f64 {
    let opts = SimOptions {
        rtol: 1e-10,
        ..Default::default()
    };
    let (setup, _) = Setup::new(&c.rig, &c.traces, &c.free, &[], &[], opts).unwrap();
    let mut th: DVector<f64> = setup.theta0();
    let nf = setup.free.len();
    for (k, y0) in c.y0.iter().enumerate() {
        th[nf + k] = y0 / pneuhyd::fit::problem::Y0_UNIT;
    }
    let sims = AtomicU64::new(0);
    let ev = Evaluator::new(&setup, &sims, None);
    let fd = ev.jacobian_full(&th, true, FINAL_FD_STEP).unwrap();
    let sens = ev
        .jacobian_sensitivity(&th)
        .unwrap()
        .unwrap_or_else(|| panic!("{what}: the sensitivities do not cover the problem"));
    let names = setup.theta_names();
    let mut worst: f64 = 0.0;
    for td in &setup.traces {
        for (j, name) in names.iter().enumerate() {
            let a = fd.view((td.offset, j), (td.len, 1));
            let b = sens.view((td.offset, j), (td.len, 1));
            let norm = a.norm();
            if norm == 0.0 {
                assert_eq!(b.norm(), 0.0, "{what} {} {name}", td.source);
                continue;
            }
            let rel = (a - b).norm() / norm;
            if rel > 0.1 * ACCEPT {
                eprintln!("{what} {} {name}: {rel:.2e}", td.source);
            }
            worst = worst.max(rel);
        }
    }
    eprintln!("{what}: worst per-column disagreement {worst:.2e}");
    worst
}

#[test]
fn sensitivities_agree_with_central_differences_on_rigs_a_and_b() {
    for g in ["A", "B"] {
        let w = agreement(&committed(g), g);
        assert!(w <= ACCEPT, "rig {g}: {w:e}");
    }
}

#[test]
fn sensitivities_agree_with_central_differences_on_rig_c_air_and_first_order_spool() {
    let w = agreement(&committed("C"), "C");
    assert!(w <= ACCEPT, "rig C: {w:e}");
}

#[test]
fn sensitivities_agree_with_central_differences_on_rig_d_second_order_spool_and_delay() {
    let w = agreement(&committed("D"), "D");
    assert!(w <= ACCEPT, "rig D: {w:e}");
}

#[test]
fn sensitivities_agree_with_central_differences_on_stribeck_and_leak() {
    // The effects the selection may add beyond the committed fits: a Stribeck curve and
    // a leak, freed with the base parameters on rig C's traces.
    let mut c = committed("C");
    c.rig.set("f_s", 30.0).unwrap();
    c.rig.set("v_st", 0.02).unwrap();
    c.rig.set("g_leak", 2e-13).unwrap();
    c.free.extend(["f_s", "v_st", "g_leak"].map(String::from));
    let w = agreement(&c, "C+stribeck+leak");
    assert!(w <= ACCEPT, "stribeck, leak: {w:e}");
}

#[test]
fn debug_steps() {
    let c = committed(&std::env::var("GROUP").unwrap());
    let opts = SimOptions {
        rtol: 1e-10,
        ..Default::default()
    };
    let (setup, _) = Setup::new(&c.rig, &c.traces, &c.free, &[], &[], opts).unwrap();
    let mut th: DVector<f64> = setup.theta0();
    let nf = setup.free.len();
    for (k, y0) in c.y0.iter().enumerate() {
        th[nf + k] = y0 / pneuhyd::fit::problem::Y0_UNIT;
    }
    let sims = AtomicU64::new(0);
    let ev = Evaluator::new(&setup, &sims, None);
    let sens = ev.jacobian_sensitivity(&th).unwrap().unwrap();
    let names = setup.theta_names();
    let fds: Vec<_> = [1e-3, 3e-4, 1e-4, 3e-5]
        .iter()
        .map(|&st| ev.jacobian_full(&th, true, st).unwrap())
        .collect();
    for td in &setup.traces {
        for (j, name) in names.iter().enumerate().take(nf) {
            let b = sens.view((td.offset, j), (td.len, 1));
            let n = b.norm();
            let rels: Vec<String> = fds
                .iter()
                .map(|fd| {
                    format!(
                        "{:.1e}",
                        (fd.view((td.offset, j), (td.len, 1)) - b).norm() / n
                    )
                })
                .collect();
            eprintln!(
                "{:24} {name:12} norm {n:.2e} rel(1e-3,3e-4,1e-4,3e-5) {}",
                td.source.rsplit('/').next().unwrap(),
                rels.join(" ")
            );
        }
    }
}
