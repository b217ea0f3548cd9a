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

/// Worst per-column relative disagreement over every trace and column, beyond what the
/// oracle itself is sure of.
///
/// The oracle is not exact either: a column the data hardly see (`v_p0` on a run from
/// settled chambers, 1e-6 of the trace's largest column) is dominated by the rounding
/// noise of the frozen replays (∝ 1/step), and where a stage passes a kink of the valve's
/// flow law (`z_lam`, `b`) the discrete solution has a kink in θ that gives the central
/// difference an O(step) error. So each column is held to `max(1e-6, 2 ‖J_fd(h) −
/// J_fd(s)‖)` over `s = 3h, h/3, h/10` (relative to its norm, `h` = FINAL_FD_STEP):
/// the oracle's own spread across steps (a noise ∝ 1/h shows against 3h, an O(h) kink
/// error against both). A third kind needs `h/10`: on a run with a valve switch, the
/// `v_p0` column's central differences scatter without converging (rig B's
/// valve_switch, measured: 3.8e-5, 2.2e-5, 1.7e-5, 2.1e-5, 9e-7, 1.2e-5, 1.2e-5 from the
/// sensitivities at h = 1e-3 … 1e-6), which `3h` and `h/3` alone showed as 5e-6.
/// Reported separately; a wrong term (a lost spool derivative was 1e-1 with a spread of
/// 1e-8) fails either way.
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
    let fd3 = ev.jacobian_full(&th, true, FINAL_FD_STEP / 3.0).unwrap();
    let fd_3 = ev.jacobian_full(&th, true, FINAL_FD_STEP * 3.0).unwrap();
    let fd10 = ev.jacobian_full(&th, true, FINAL_FD_STEP / 10.0).unwrap();
    let sens = ev
        .jacobian_sensitivity(&th)
        .unwrap()
        .unwrap_or_else(|| panic!("{what}: the sensitivities do not cover the problem"));
    let names = setup.theta_names();
    let (mut worst, mut worst_outright, mut n_cols, mut n_limited): (f64, f64, usize, usize) =
        (0.0, 0.0, 0, 0);
    for td in &setup.traces {
        let col =
            |m: &nalgebra::DMatrix<f64>, j: usize| m.view((td.offset, j), (td.len, 1)).into_owned();
        let largest = (0..names.len())
            .map(|j| col(&fd, j).norm())
            .fold(0.0, f64::max);
        for (j, name) in names.iter().enumerate() {
            let (a, a3, a_3, a10, b) = (
                col(&fd, j),
                col(&fd3, j),
                col(&fd_3, j),
                col(&fd10, j),
                col(&sens, j),
            );
            let norm = a.norm();
            if norm == 0.0 {
                assert_eq!(b.norm(), 0.0, "{what} {} {name}", td.source);
                continue;
            }
            n_cols += 1;
            let rel = (&a - &b).norm() / norm;
            let spread = (&a - &a3)
                .norm()
                .max((&a - &a_3).norm())
                .max((&a - &a10).norm())
                / norm;
            if rel <= ACCEPT {
                worst_outright = worst_outright.max(rel);
            } else {
                n_limited += 1;
                eprintln!(
                    "{what} {} {name}: {rel:.2e}, oracle spread {spread:.2e}, column {:.1e} of the trace's largest",
                    td.source.rsplit('/').next().unwrap(),
                    norm / largest
                );
            }
            worst = worst.max(rel / (ACCEPT + 2.0 * spread));
        }
    }
    eprintln!(
        "{what}: {n_cols} columns, {} within 1e-6 (worst {worst_outright:.1e}), {n_limited} \
         within the oracle's spread; worst ratio to the allowance {worst:.2}",
        n_cols - n_limited
    );
    worst
}

#[test]
fn sensitivities_agree_with_central_differences_on_rigs_a_and_b() {
    for g in ["A", "B"] {
        let w = agreement(&committed(g), g);
        assert!(w <= 1.0, "rig {g}: {w:e}");
    }
}

#[test]
fn sensitivities_agree_with_central_differences_on_rig_c_air_and_first_order_spool() {
    let w = agreement(&committed("C"), "C");
    assert!(w <= 1.0, "rig C: {w:e}");
}

#[test]
fn sensitivities_agree_with_central_differences_on_rig_d_second_order_spool_and_delay() {
    let w = agreement(&committed("D"), "D");
    assert!(w <= 1.0, "rig D: {w:e}");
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
    assert!(w <= 1.0, "stribeck, leak: {w:e}");
}

#[test]
fn sensitivities_agree_with_central_differences_on_overlap_and_supply_droop() {
    // A 3 % spool overlap (its crossings are segment boundaries, behind rig C's
    // first-order spool and rig D's second-order one) and a supply drooping 0.25 bar at
    // choked flow, freed with the committed fits' parameters.
    for g in ["C", "D"] {
        let mut c = committed(g);
        c.rig.set("spool_overlap", 0.03).unwrap();
        c.rig.set("supply_droop", 2.5e4).unwrap();
        c.free
            .extend(["spool_overlap", "supply_droop"].map(String::from));
        let w = agreement(&c, &format!("{g}+overlap+supply"));
        assert!(w <= 1.0, "rig {g}, overlap, supply: {w:e}");
    }
}

#[test]
fn sensitivities_agree_with_central_differences_on_every_base_parameter() {
    // The sensitivities must cover "every parameter": beyond the ones the committed fits
    // free, every base parameter of the table freed at once on rig A's committed fit and
    // all eight of its traces (end stops, a valve switch, settled and switched chambers),
    // each column against the central differences as in the other tests. This is where
    // `stroke` (the end stops' position and the reset onto them), `p_hc` and the areas
    // (the initial balance), `p_a`, `p_0` (the valve's supply and exhaust) and the gas
    // constants are differentiated through a whole replay, not only through `∂f/∂p`.
    // Measured: 175 columns, 114 within 1e-6, the rest within the oracle's own spread
    // (worst ratio 0.59). `p_hc` raises both hydraulic pressures together, which the
    // pressure sensors' eliminated offsets absorb: its column is 1e-13 of the largest,
    // the oracle's rounding noise, so it is held only to that noise.
    let mut c = committed("A");
    for info in pneuhyd::params::PARAMS {
        if !info.effect && !c.free.iter().any(|f| f == info.name) {
            c.free.push(info.name.to_string());
        }
    }
    let w = agreement(&c, "A, every base parameter");
    assert!(w <= 1.0, "every base parameter: {w:e}");
}

/// Setup and θ of a committed fit at relative tolerance `rtol`, with `extra` freed too.
fn at_optimum(c: &Committed, rtol: f64, extra: &[&str]) -> (Setup, DVector<f64>) {
    let opts = SimOptions {
        rtol,
        ..Default::default()
    };
    let mut free = c.free.clone();
    free.extend(extra.iter().map(|s| s.to_string()));
    let (setup, _) = Setup::new(&c.rig, &c.traces, &free, &[], &[], opts).unwrap();
    let mut th: DVector<f64> = setup.theta0();
    let nf = setup.free.len();
    for (k, y0) in c.y0.iter().enumerate() {
        th[nf + k] = y0 / pneuhyd::fit::problem::Y0_UNIT;
    }
    (setup, th)
}

/// Worst per-column relative difference `‖a − b‖ / ‖b‖`, trace by trace.
fn worst_column(setup: &Setup, a: &nalgebra::DMatrix<f64>, b: &nalgebra::DMatrix<f64>) -> f64 {
    let mut worst: f64 = 0.0;
    for td in &setup.traces {
        for j in 0..a.ncols() {
            let va = a.view((td.offset, j), (td.len, 1));
            let vb = b.view((td.offset, j), (td.len, 1));
            if vb.norm() > 0.0 {
                worst = worst.max((va - vb).norm() / vb.norm());
            }
        }
    }
    worst
}

#[test]
fn search_jacobian_is_the_sensitivities_with_a_forward_curvature() {
    // The search's Jacobian (`Evaluator::jacobian(.., false, FD_STEP)`, as LM calls it)
    // at the search's rtol comes from the sensitivities with the step Jacobian's
    // derivative taken one-sided (relative step 1e-5): that term is then good to ~1e-5
    // relative, so the columns agree with the central-curvature sensitivities to well
    // within 1e-4; and with the forward differences the search used before (θ step h =
    // 1e-4) as far as those are sure of themselves: their error (truncation O(h), rounding
    // noise O(1/h)) shows in their change from h to h/2, and each column is held to 3×
    // that change plus 1e-6 of the trace's largest column (a column the data hardly see,
    // `v_p0` on a run from settled chambers at 4e-7 of the largest, differs by a few
    // 1e-2 of itself: 1e-8 of the Jacobian, nothing an LM step can feel).
    let c = committed("A");
    let (setup, th) = at_optimum(&c, pneuhyd::fit::DEFAULT_FIT_RTOL, &[]);
    let sims = AtomicU64::new(0);
    let ev = Evaluator::new(&setup, &sims, None);
    let h = pneuhyd::fit::problem::FD_STEP;
    let search = ev.jacobian(&th, false, h).unwrap();
    // Without the nominal runs to check them against (plan's samples), the same
    // sensitivity runs give the same Jacobian, bit for bit.
    assert_eq!(ev.jacobian_sensitivity_only(&th).unwrap().unwrap(), search);
    let exact = ev.jacobian_sensitivity(&th).unwrap().unwrap();
    let fd = ev.jacobian_full(&th, false, h).unwrap();
    let fd2 = ev.jacobian_full(&th, false, h / 2.0).unwrap();
    let w_exact = worst_column(&setup, &search, &exact);
    let (mut w_fd, mut worst_ratio): (f64, f64) = (0.0, 0.0);
    for td in &setup.traces {
        let largest = (0..fd.ncols())
            .map(|j| fd.view((td.offset, j), (td.len, 1)).norm())
            .fold(0.0, f64::max);
        for j in 0..search.ncols() {
            let col = |m: &nalgebra::DMatrix<f64>| m.view((td.offset, j), (td.len, 1)).into_owned();
            let (a, f, f2) = (col(&search), col(&fd), col(&fd2));
            if f.norm() == 0.0 {
                continue;
            }
            let rel = (&a - &f).norm() / f.norm();
            let spread = (&f - &f2).norm() / f.norm();
            w_fd = w_fd.max(rel);
            if rel > 1e-6 + 3.0 * spread {
                // Reported; held to the allowance below.
                eprintln!(
                    "{} {}: {rel:.1e}, FD spread {spread:.1e}, column {:.1e} of the largest",
                    td.source.rsplit('/').next().unwrap(),
                    setup.theta_names()[j],
                    f.norm() / largest
                );
            }
            let allowance = 1e-6 * largest / f.norm() + 3.0 * spread;
            worst_ratio = worst_ratio.max(rel / allowance);
        }
    }
    eprintln!(
        "search Jacobian against central curvature {w_exact:.1e}; against forward FD {w_fd:.1e} \
         (worst ratio to the FD's allowance {worst_ratio:.2})"
    );
    assert!(w_exact < 1e-4, "{w_exact:e}");
    assert!(
        w_exact > 0.0,
        "the forward curvature is a different computation"
    );
    assert!(worst_ratio <= 1.0, "{worst_ratio:e}");
}

#[test]
fn sensitivities_agree_with_central_differences_on_the_flow_law_parameters() {
    // `chi` and `z_lam` reshape the valve's flow function (its exponents, the critical
    // ratio, the linear branch), the adiabatic exponent also the chambers' equations:
    // freed with rig A's committed parameters, their columns are the sensitivities', and
    // they agree with the central differences as every other column does. The `y0` and
    // base columns are checked again with them.
    let mut c = committed("A");
    c.free.extend(["chi", "z_lam"].map(String::from));
    let w = agreement(&c, "A+chi+z_lam");
    assert!(w <= 1.0, "chi, z_lam: {w:e}");
    // The oracle is poor on `z_lam` at its usual step: the linear branch's slope
    // `1/(1 − z_lam)` has a curvature of order `1/(1 − z_lam)² = 1e6`, so the central
    // difference at h = 1e-4 is off by ~(h/(1 − z_lam))²/6 ≈ 1e-3 relative. It converges
    // to the sensitivities as h² (measured: 1.2e-3, 1.2e-5, 1.4e-6 at h, h/10, h/30 on
    // every trace but the valve switch, whose h/30 column meets the oracle's own noise
    // floor at 6e-6): at h/10 within a fiftieth, at h/30 within a 150th of the h error.
    let (setup, th) = at_optimum(&c, 1e-10, &[]);
    let sims = AtomicU64::new(0);
    let ev = Evaluator::new(&setup, &sims, None);
    let sens = ev.jacobian_sensitivity(&th).unwrap().unwrap();
    let j = setup
        .theta_names()
        .iter()
        .position(|n| n == "z_lam")
        .unwrap();
    let rel_at = |h: f64| {
        let fd = ev.jacobian_full(&th, true, h).unwrap();
        setup
            .traces
            .iter()
            .map(|td| {
                let a = fd.view((td.offset, j), (td.len, 1));
                let b = sens.view((td.offset, j), (td.len, 1));
                (a - b).norm() / a.norm()
            })
            .collect::<Vec<f64>>()
    };
    let (r1, r10, r30) = (
        rel_at(FINAL_FD_STEP),
        rel_at(FINAL_FD_STEP / 10.0),
        rel_at(FINAL_FD_STEP / 30.0),
    );
    let show = |r: &[f64]| {
        r.iter()
            .map(|v| format!("{v:.1e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    eprintln!(
        "z_lam against central differences at h: {}; h/10: {}; h/30: {}",
        show(&r1),
        show(&r10),
        show(&r30)
    );
    for k in 0..r1.len() {
        assert!(
            r10[k] < r1[k] / 50.0 && r30[k] < r1[k] / 150.0,
            "trace {k}: {} {} {}",
            r1[k],
            r10[k],
            r30[k]
        );
    }
}

/// The cost of the sensitivity runs alone: rig A's four traces of the
/// held-out-style fit (`speed_u030`, `speed_u060`, `position_1`, `valve_switch`) at the
/// committed rig, the search's five columns (`c_eta`, `v_h0`, `v_p0`, `e_oil`, `y0`)
/// with the forward curvature at the search's rtol, then the covariance's (central
/// curvature, rtol 1e-10), each 4-trace Jacobian `REPS` times. Ignored: it measures and
/// checks only that the runs succeed (`SENS_COST=Forward` or `Central` runs one kind alone). Instruction counts (BENCHMARKS.md) come from
/// `valgrind --tool=callgrind --toggle-collect='pneuhyd::sensitivity::run_with*'` on the
/// integration binary with `--ignored --exact sensitivity::cost_of_the_sensitivity_runs`.
#[test]
#[ignore]
fn cost_of_the_sensitivity_runs() {
    use pneuhyd::sensitivity::{run_with, Column, Curvature};
    const REPS: usize = 3;
    let rig = committed("A").rig;
    let traces: Vec<Trace> = ["speed_u030", "speed_u060", "position_1", "valve_switch"]
        .iter()
        .map(|n| {
            let path = root().join(format!("datasets/A/{n}.csv"));
            read_trace(&path, &ReadOptions::default()).unwrap()
        })
        .collect();
    let free: Vec<String> = ["c_eta", "v_h0", "v_p0", "e_oil"].map(String::from).into();
    let cols: Vec<Column> = free
        .iter()
        .map(|n| Column::Param(n.clone()))
        .chain([Column::Y0])
        .collect();
    for (curvature, rtol) in [
        (Curvature::Forward, pneuhyd::fit::DEFAULT_FIT_RTOL),
        (Curvature::Central, 1e-10),
    ] {
        // `SENS_COST=Forward` (or `Central`) measures that one alone.
        if std::env::var("SENS_COST").is_ok_and(|v| v != format!("{curvature:?}")) {
            continue;
        }
        let opts = SimOptions {
            rtol,
            ..Default::default()
        };
        let (setup, _) = Setup::new(&rig, &traces, &free, &[], &[], opts).unwrap();
        let th = setup.theta0();
        let t0 = std::time::Instant::now();
        let mut steps = 0;
        for _ in 0..REPS {
            for (k, td) in setup.traces.iter().enumerate() {
                let input = &td.input;
                let start = pneuhyd::simulate::Start::new(setup.y0_at(&th, k), input.valve)
                    .with_chambers(input.chambers);
                let run = run_with(
                    &rig,
                    &input.law(),
                    start,
                    &input.times,
                    &setup.opts,
                    &cols,
                    curvature,
                )
                .unwrap();
                assert_eq!(run.samples(), input.times.len());
                steps += run.stats.steps;
            }
        }
        eprintln!(
            "{curvature:?} rtol {rtol:e}: {:.2} ms per 4-trace Jacobian, {} steps per trace",
            t0.elapsed().as_secs_f64() * 1e3 / REPS as f64,
            steps / (4 * REPS)
        );
    }
}
