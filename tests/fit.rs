//! Identification end to end (docs/fit.md) on exact-model synthetic traces (see
//! `tests/common/mod.rs`): recovery with honest intervals, far starts, an unmodelled
//! effect, Jacobian accuracy, determinism across thread counts, bad input, the CLI.
//!
//! Ignored (run with `cargo test --release --test integration fit:: -- --ignored --nocapture`):
//! the coverage calibration over 24 noise seeds and the speed measurement.

use crate::common;

use common::{free4, runs, traces, truth, Rng};
use pneuhyd::error::Error;
use pneuhyd::fit::problem::{Evaluator, Setup};
use pneuhyd::fit::{self, FitOutcome, FitSettings, Method};
use pneuhyd::params::Rig;
use pneuhyd::simulate::SimOptions;
use pneuhyd::trace::Trace;
use std::process::Command;
use std::sync::atomic::AtomicU64;

fn settings(free: &[&str]) -> FitSettings {
    FitSettings {
        free: free.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    }
}

fn check_recovery(out: &FitOutcome, truth: &Rig, tight: &[&str]) {
    for (name, p) in &out.params {
        let t = truth.get(name).unwrap();
        let rel = p.value / t - 1.0;
        println!(
            "{name}: fitted {:.6e}  truth {t:.6e}  error {:+.3}%  ci95 [{:.6e}, {:.6e}]",
            p.value,
            rel * 100.0,
            p.ci95[0],
            p.ci95[1]
        );
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{name}: truth {t} outside [{}, {}]",
            p.ci95[0],
            p.ci95[1]
        );
        if tight.contains(&name.as_str()) {
            assert!(rel.abs() < 0.02, "{name}: {:.3}% off", rel * 100.0);
        }
    }
}

/// Fits the four parameters to traces whose pressure sensors have no offset, telling the
/// fitter so; prints the report and requires convergence.
fn fit_offset_free(traces: &[Trace]) -> FitOutcome {
    let s = FitSettings {
        free: free4(),
        sensor_offsets: false,
        ..Default::default()
    };
    let out = fit::fit(&Rig::reference(), traces, &s, None).unwrap();
    print!("{}", fit::report::text(&out, None));
    assert!(out.converged, "{}", out.reason);
    out
}

/// Acceptance 1: exact-model traces of a rig with known parameters, realistic noise
/// (10 µm, 2 kPa), fitted from the reference rig.
#[test]
fn recovers_known_rig_within_intervals() {
    let truth = truth();
    let tr = traces(&truth, 1);
    // These traces' pressure sensors have no offset (white noise only), and the fit is
    // told so: the absolute pressure levels then inform v_h0 too. The offset-eliminating
    // default is exercised by the datasets (whose sensors do have offsets) and below.
    let out = fit_offset_free(&tr);
    check_recovery(&out, &truth, &["c_eta", "v_h0", "e_oil"]);
    // The noise levels were estimated, not given: close to the true ones.
    for t in &out.traces {
        let sp = t.noise["position"];
        assert!((sp / common::SIGMA_POS - 1.0).abs() < 0.1, "{sp}");
        let sh = t.noise["p_h1"];
        assert!((sh / common::SIGMA_P - 1.0).abs() < 0.1, "{sh}");
        assert!(t.rmse["position"] < 1.1 * common::SIGMA_POS);
    }
    assert!((out.residual_variance - 1.0).abs() < 0.05);
    // v_p0 has almost no effect on these channels: the output says so.
    assert!(
        out.warnings.iter().any(|w| w.contains("v_p0")),
        "{:?}",
        out.warnings
    );
    // FIT.json holds the keys of docs/model.md, "FIT.json", and the full rig.
    let v: serde_json::Value = serde_json::from_str(&fit::to_json_string(&out).unwrap()).unwrap();
    for k in [
        "params",
        "correlation",
        "rmse_position_m",
        "converged",
        "traces",
        "warnings",
        "settings",
        "version",
    ] {
        assert!(v.get(k).is_some(), "missing {k}");
    }
    // Every parameter of docs/model.md, "Rig parameters"; the effects only where on (none here).
    assert_eq!(out.rig.len(), truth.listed().len());
    assert_eq!(
        out.rig.len(),
        pneuhyd::params::PARAMS.iter().filter(|p| !p.effect).count()
    );
    // Non-finite numbers (v_p0's standard error) are written as null and read back.
    let text = fit::to_json_string(&out).unwrap();
    let back: FitOutcome = serde_json::from_str(&text).unwrap();
    assert_eq!(fit::to_json_string(&back).unwrap(), text);
    assert_eq!(out.correlation.names, free4());
}

/// The runs above start from settled chambers (docs/model.md) and leave v_p0 open. A log that
/// starts at the valve switch (`# chambers = reversed`, written by `sim_trace` and read
/// back by the replay) sees P1 fill against the locked load, and that pins v_p0 down.
#[test]
fn a_run_from_the_valve_switch_determines_v_p0() {
    let truth = truth();
    let mut tr = traces(&truth, 1);
    let mut rng = Rng(77);
    let switch = common::make_trace(&truth, &common::valve_switch_run(), 2.0, &mut rng, true);
    assert_eq!(switch.meta("chambers"), Some("reversed"));
    tr.push(switch);
    let out = fit_offset_free(&tr);
    check_recovery(&out, &truth, &["c_eta", "v_h0", "v_p0", "e_oil"]);
    let (_, p) = out
        .params
        .iter()
        .find(|(n, _)| n.as_str() == "v_p0")
        .unwrap();
    assert!(
        p.stderr / p.value < 0.01,
        "v_p0 only to {:.2}%",
        100.0 * p.stderr / p.value
    );
    assert!(
        !out.warnings.iter().any(|w| w.contains("v_p0")),
        "{:?}",
        out.warnings
    );
    assert!((out.residual_variance - 1.0).abs() < 0.05);
}

/// Acceptance 3: every free parameter ×3 or ÷3 away from the truth; multi-start finds it.
#[test]
fn multistart_finds_truth_from_far_away() {
    let truth = truth();
    let tr = traces(&truth, 1);
    let mut start = Rig::reference();
    start.c_eta = truth.c_eta * 3.0;
    start.v_h0 = truth.v_h0 / 3.0;
    start.v_p0 = truth.v_p0 * 3.0;
    start.e_oil = truth.e_oil / 3.0;
    let s = FitSettings {
        free: free4(),
        multistart: 8,
        sensor_offsets: false,
        ..Default::default()
    };
    let out = fit::fit(&start, &tr, &s, None).unwrap();
    println!(
        "multistart: {} iterations (winner), {} simulations",
        out.iterations, out.simulations
    );
    for st in &out.starts {
        println!("  start {:?} -> cost {:.4}", st.start, st.cost);
    }
    assert!(out.converged, "{}", out.reason);
    assert_eq!(out.starts.len(), 8);
    check_recovery(&out, &truth, &["c_eta", "v_h0", "e_oil"]);
}

/// Acceptance 5: an unmodelled effect. Entrained air lowers the effective bulk modulus,
/// and its amount changes from run to run (air is drawn in and dissolves again), so each
/// trace is generated with its own `e_oil` (9e8, 4.5e8, 1.4e9, 6e8 Pa) while the fit must
/// explain all four with one shared rig. No single rig reproduces them: the fit must
/// finish, report the larger misfit per trace and channel, and say what is poorly
/// determined.
#[test]
fn unmodelled_entrained_air_is_reported_honestly() {
    let mut rng = Rng(5);
    let moduli = [9.0e8, 2.5e8, 1.6e9, 1.2e8];
    let tr: Vec<Trace> = runs()
        .iter()
        .zip(moduli)
        .map(|(run, e)| {
            let mut rig = truth();
            rig.e_oil = e;
            common::make_trace(&rig, run, 2.0, &mut rng, true)
        })
        .collect();
    let s = FitSettings {
        free: free4(),
        ..Default::default()
    };
    let out = fit::fit(&Rig::reference(), &tr, &s, None).unwrap();
    print!("{}", fit::report::text(&out, None));
    assert!(
        out.residual_variance > fit::MISFIT_VARIANCE,
        "{}",
        out.residual_variance
    );
    // The misfit is reported per trace and channel, in SI, larger than the noise.
    let worst = out
        .traces
        .iter()
        .flat_map(|t| t.rmse.iter().map(move |(c, r)| r / t.noise[c]))
        .fold(0.0, f64::max);
    assert!(worst > 1.5, "{worst}");
    let w = out
        .warnings
        .iter()
        .map(|w| w.to_string())
        .collect::<Vec<_>>()
        .join("\n");
    assert!(w.contains("times the noise level"), "{w}");
    assert!(w.contains("this channel is not fitted to the noise"), "{w}");
    assert!(w.contains("v_p0"), "{w}");
    // Everything stays finite where it should.
    for (n, p) in &out.params {
        assert!(p.value.is_finite(), "{n}");
    }
    assert!(out.rmse_position_m.is_finite());
}

/// Jacobian accuracy: the covariance Jacobian (central differences of frozen-step runs at
/// rtol 1e-10) agrees with a tighter reference (central, rtol 1e-11) to 1e-5 relative on
/// every informative column, in the 2-norm (the one that enters JᵀJ) and entry-wise; the
/// working Jacobian of the search (forward, rtol 1e-7) to 2e-3. Differences of independent
/// adaptive runs (what a generic FD over an ODE solver does) are shown for contrast.
#[test]
fn jacobian_agrees_with_tight_reference() {
    let truth = truth();
    let tr = traces(&truth, 3);
    let sims = AtomicU64::new(0);
    let setup = |rtol: f64| {
        Setup::new(
            &truth,
            &tr,
            &free4(),
            &[],
            &[],
            SimOptions {
                rtol,
                ..Default::default()
            },
        )
        .unwrap()
        .0
    };
    let s_ref = setup(1e-11);
    let th = s_ref.theta0();
    let j_ref = Evaluator::new(&s_ref, &sims, None)
        .jacobian_full(&th, true, fit::FINAL_FD_STEP)
        .unwrap();
    let s_fin = setup(fit::FINAL_RTOL);
    let j_fin = Evaluator::new(&s_fin, &sims, None)
        .jacobian_full(&th, true, fit::FINAL_FD_STEP)
        .unwrap();
    let s_work = setup(fit::DEFAULT_FIT_RTOL);
    let j_work = Evaluator::new(&s_work, &sims, None)
        .jacobian_full(&th, false, fit::problem::FD_STEP)
        .unwrap();
    let names = s_ref.theta_names();
    let big = (0..j_ref.ncols())
        .map(|k| j_ref.column(k).norm())
        .fold(0.0, f64::max);
    let mut checked = 0;
    for (k, name) in names.iter().enumerate() {
        let c = j_ref.column(k);
        let err2 = |j: &nalgebra::DMatrix<f64>| (j.column(k) - c).norm() / c.norm();
        let errm = |j: &nalgebra::DMatrix<f64>| (j.column(k) - c).amax() / c.amax();
        println!(
            "{:<22} |col| {:.2e}: final {:.1e} (max {:.1e}), working {:.1e}",
            name,
            c.norm() / big,
            err2(&j_fin),
            errm(&j_fin),
            err2(&j_work)
        );
        // v_p0 hardly moves any channel: its column is 1e-6 of the largest, pure
        // rounding noise, and carries no information.
        if c.norm() < 1e-3 * big {
            continue;
        }
        checked += 1;
        assert!(err2(&j_fin) < 1e-5, "{name}: {:e}", err2(&j_fin));
        assert!(errm(&j_fin) < 1e-5, "{name}: {:e}", errm(&j_fin));
        assert!(err2(&j_work) < 2e-3, "{name}: {:e}", err2(&j_work));
    }
    assert_eq!(checked, 7, "c_eta, v_h0, e_oil and four y0 columns");
    // Contrast: forward differences of independent adaptive runs at rtol 1e-8.
    let rig = truth;
    let opts = SimOptions {
        rtol: 1e-8,
        ..Default::default()
    };
    let td = &s_ref.traces[0];
    let h = 1e-4;
    let mut rp = rig;
    rp.e_oil *= f64::exp(h);
    let y0 = s_ref.y0_at(&th, 0);
    let (a, _) = td.input.run_adaptive(&rig, y0, None, &opts).unwrap();
    let (b, _) = td.input.run_adaptive(&rp, y0, None, &opts).unwrap();
    let mut ra = vec![0.0; td.len];
    let mut rb = vec![0.0; td.len];
    td.residuals_into(&a.x, &mut ra);
    td.residuals_into(&b.x, &mut rb);
    let col = j_ref.column(3).rows(td.offset, td.len).into_owned();
    let naive = nalgebra::DVector::from_iterator(td.len, (0..td.len).map(|i| (rb[i] - ra[i]) / h));
    let e_naive = (&naive - &col).norm() / col.norm();
    let e_fin = (j_fin.column(3).rows(td.offset, td.len) - &col).norm() / col.norm();
    println!("e_oil column of trace 1: adaptive-run differences {e_naive:.1e}, frozen {e_fin:.1e}");
    assert!(e_naive > 10.0 * e_fin);
}

/// Same input, same bytes: the fit inside 1- and 2-thread pools (multi-start included,
/// so the parallel start points, Jacobian columns and traces are all exercised).
#[test]
fn outcome_is_identical_for_any_thread_count() {
    let truth = truth();
    let tr: Vec<Trace> = traces(&truth, 4).into_iter().take(2).collect();
    let s = FitSettings {
        free: vec!["c_eta".into(), "e_oil".into()],
        multistart: 3,
        ..Default::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| fit::fit(&Rig::reference(), &tr, &s, None).unwrap())
    };
    let a = fit::to_json_string(&run(1)).unwrap();
    let b = fit::to_json_string(&run(2)).unwrap();
    assert!(a == b, "FIT.json differs between 1 and 2 threads");
    // And it reads back.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("FIT.json");
    let out: FitOutcome = serde_json::from_str(&a).unwrap();
    fit::write_fit_json(&p, &out).unwrap();
    let back = fit::read_fit_json(&p).unwrap();
    assert_eq!(fit::to_json_string(&back).unwrap(), a);
}

/// argmin's Nelder–Mead on the same cost reaches the Levenberg–Marquardt optimum.
#[test]
fn nelder_mead_agrees_with_levenberg_marquardt() {
    let truth = truth();
    let tr: Vec<Trace> = traces(&truth, 6).into_iter().take(2).collect();
    let lm = fit::fit(&Rig::reference(), &tr, &settings(&["c_eta", "e_oil"]), None).unwrap();
    let s = FitSettings {
        method: Method::NelderMead,
        ..settings(&["c_eta", "e_oil"])
    };
    let nm = fit::fit(&Rig::reference(), &tr, &s, None).unwrap();
    println!(
        "LM: {} iterations, {} simulations; NM: {} iterations, {} simulations, {}",
        lm.iterations, lm.simulations, nm.iterations, nm.simulations, nm.reason
    );
    assert!(nm.converged, "{}", nm.reason);
    for n in ["c_eta", "e_oil"] {
        let (a, b) = (&lm.params[n], &nm.params[n]);
        // Within a tenth of a standard error of each other.
        assert!(
            (a.value - b.value).abs() < 0.1 * a.stderr,
            "{n}: LM {} NM {} (stderr {})",
            a.value,
            b.value,
            a.stderr
        );
    }
    assert!(nm.cost <= lm.cost + 1e-3 * (1.0 + lm.cost / lm.n_residuals as f64));
}

/// Profile likelihood of e_oil: close to the linearised interval on this well-posed fit.
#[test]
fn profile_likelihood_interval() {
    let truth = truth();
    let tr: Vec<Trace> = traces(&truth, 7).into_iter().take(2).collect();
    let s = FitSettings {
        profile: vec!["e_oil".into()],
        ..settings(&["c_eta", "e_oil"])
    };
    let out = fit::fit(&Rig::reference(), &tr, &s, None).unwrap();
    let p = &out.profiles["e_oil"];
    let lin = out.params["e_oil"].ci95;
    println!("profile {:?} linear {:?}", p.ci95, lin);
    assert!(p.ci95[0] < out.params["e_oil"].value && out.params["e_oil"].value < p.ci95[1]);
    for k in 0..2 {
        let w = lin[1] - lin[0];
        assert!(
            (p.ci95[k] - lin[k]).abs() < 0.2 * w,
            "{:?} vs {:?}",
            p.ci95,
            lin
        );
    }
    assert!(p.values.windows(2).all(|w| w[0] < w[1]));
}

fn input_error(r: Result<FitOutcome, Error>) -> String {
    match r {
        Err(Error::Input(e)) => e.to_string(),
        Err(e) => panic!("not an input error: {e}"),
        Ok(_) => panic!("accepted bad input"),
    }
}

#[test]
fn bad_input_is_an_input_error_with_a_clear_message() {
    let truth = truth();
    let mut rng = Rng(9);
    let tr = vec![common::make_trace(&truth, &runs()[1], 0.3, &mut rng, true)];
    let rig = Rig::reference();
    let e = input_error(fit::fit(&rig, &tr, &settings(&["c_etta"]), None));
    assert!(
        e.contains("unknown parameter 'c_etta'") && e.contains("c_eta"),
        "{e}"
    );
    let e = input_error(fit::fit(&rig, &tr, &settings(&["c_eta", "c_eta"]), None));
    assert!(e.contains("named twice"), "{e}");
    // The library names the setting (the command line maps it to its flag).
    let e = input_error(fit::fit(&rig, &tr, &settings(&[]), None));
    assert!(e.contains("setting free"), "{e}");
    let mut no_u = tr[0].clone();
    no_u.source = "runs/no_throttle.csv".into();
    no_u.throttle = None;
    let e = input_error(fit::fit(&rig, &[no_u], &settings(&["c_eta"]), None));
    assert!(
        e.starts_with("runs/no_throttle.csv: no throttle_u column"),
        "{e}"
    );
    for (lo, hi) in [(500.0, 200.0), (300.0, 300.0)] {
        let s = FitSettings {
            bounds: vec![("c_eta".into(), lo, hi)],
            ..settings(&["c_eta"])
        };
        let e = input_error(fit::fit(&rig, &tr, &s, None));
        assert!(
            e.contains("setting bounds = c_eta") && e.contains("LO < HI"),
            "{e}"
        );
    }
    let s = FitSettings {
        bounds: vec![("e_oil".into(), 1e8, 1e9)],
        ..settings(&["c_eta"])
    };
    let e = input_error(fit::fit(&rig, &tr, &s, None));
    assert!(e.contains("not in `free`"), "{e}");
    let s = FitSettings {
        bounds: vec![("e_oil".into(), -1.0, 1e9)],
        ..settings(&["e_oil"])
    };
    let e = input_error(fit::fit(&rig, &tr, &s, None));
    assert!(e.contains("log space"), "{e}");
    let s = FitSettings {
        profile: vec!["v_h0".into()],
        ..settings(&["c_eta"])
    };
    let e = input_error(fit::fit(&rig, &tr, &s, None));
    assert!(e.contains("setting profile") && e.contains("v_h0"), "{e}");
    let s = FitSettings {
        noise: vec![("p_h9".into(), 1.0)],
        ..settings(&["c_eta"])
    };
    let e = input_error(fit::fit(&rig, &tr, &s, None));
    assert!(e.contains("setting noise"), "{e}");
    // A start value outside the bounds is moved in, with a warning.
    let s = FitSettings {
        bounds: vec![("c_eta".into(), 320.0, 500.0)],
        ..settings(&["c_eta"])
    };
    let out = fit::fit(&rig, &tr, &s, None).unwrap();
    assert!(out
        .warnings
        .iter()
        .any(|w| w.contains("outside its bounds")));
    assert_eq!(out.params["c_eta"].start, 320.0);
}

// ----------------------------------------------------------------------------- CLI

fn write_traces(dir: &std::path::Path, tr: &[Trace]) -> Vec<std::path::PathBuf> {
    tr.iter()
        .map(|t| {
            let p = dir.join(&t.source);
            pneuhyd::trace::write_trace(&p, t).unwrap();
            p
        })
        .collect()
}

#[test]
fn cli_fit_writes_json_plot_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let tr: Vec<Trace> = traces(&truth(), 8).into_iter().take(3).collect();
    let paths = write_traces(d, &tr);
    let out = d.join("FIT.json");
    let svg = d.join("FIT.svg");
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("fit")
        .args(&paths[..2])
        .args(["--free", "c_eta,e_oil", "--out"])
        .arg(&out)
        .arg("--validate")
        .arg(&paths[2])
        .arg("--plot")
        .arg(&svg)
        .args(["--bounds", "e_oil=1e8:5e9", "--set", "c_eta=250"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.is_empty(),
        "progress must be hidden off a terminal: {stderr}"
    );
    for s in [
        "parameter",
        "c_eta",
        "e_oil",
        "N s/m",
        "RMSE",
        "simulations",
        "wall time",
    ] {
        assert!(stdout.contains(s), "missing {s} in\n{stdout}");
    }
    let fit: FitOutcome = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(fit.traces.len(), 2);
    assert_eq!(fit.validation.len(), 1);
    assert_eq!(fit.params["c_eta"].start, 250.0);
    assert_eq!(fit.params["e_oil"].bounds, [1e8, 5e9]);
    assert!(fit.validation[0].rmse["position"] < 2.0 * common::SIGMA_POS);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("position residual"));
    // Deterministic bytes.
    let first = std::fs::read(&out).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("fit")
        .args(&paths[..2])
        .args(["--free", "c_eta,e_oil", "--out"])
        .arg(&out)
        .arg("--validate")
        .arg(&paths[2])
        .args(["--bounds", "e_oil=1e8:5e9", "--set", "c_eta=250"])
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .unwrap();
    assert!(o.status.success());
    assert_eq!(first, std::fs::read(&out).unwrap());
}

#[test]
fn cli_fit_bad_input_exits_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut rng = Rng(3);
    let mut tr = common::make_trace(&truth(), &runs()[0], 0.2, &mut rng, true);
    let good = write_traces(d, std::slice::from_ref(&tr))[0].clone();
    tr.throttle = None;
    tr.source = "no_u.csv".into();
    let no_u = write_traces(d, &[tr])[0].clone();
    let out = d.join("FIT.json");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--free".into(), "c_etta".into()],
            "unknown parameter 'c_etta'",
        ),
        (
            vec![
                "--free".into(),
                "c_eta".into(),
                "--bounds".into(),
                "c_eta=5:1".into(),
            ],
            "lower bound",
        ),
        (
            vec![
                "--free".into(),
                "c_eta".into(),
                "--bounds".into(),
                "c_eta=1".into(),
            ],
            "expected NAME=LO:HI",
        ),
        (
            vec!["--free".into(), "c_eta".into(), no_u.display().to_string()],
            "no throttle_u column",
        ),
        (
            vec![
                "--free".into(),
                "c_eta".into(),
                "--set".into(),
                "e_oil=-1".into(),
            ],
            "e_oil",
        ),
        (
            vec![
                "--free".into(),
                "c_eta".into(),
                d.join("missing.csv").display().to_string(),
            ],
            "missing.csv",
        ),
    ];
    for (args, needle) in cases {
        let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
            .arg("fit")
            .arg(&good)
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} left an output");
    }
}

// ------------------------------------------------------------------ ignored: measured

/// Acceptance 2: coverage of the 95% intervals over 24 noise seeds (`CAL_SEEDS=N` for
/// more). Prints the figure per parameter; requires at least 90%. `CAL_VALVE_SWITCH=1`
/// adds the valve-switch run to each seed's traces, the case where v_p0 is well
/// determined.
#[test]
#[ignore]
fn calibration_of_intervals_over_noise_seeds() {
    let truth = truth();
    let n: u64 = std::env::var("CAL_SEEDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24);
    let with_switch = std::env::var("CAL_VALVE_SWITCH").is_ok_and(|v| v == "1");
    let names = free4();
    let mut hits = vec![0usize; names.len()];
    let mut rel_err: Vec<Vec<f64>> = vec![vec![]; names.len()];
    for seed in 0..n {
        let mut tr = traces(&truth, 1000 + seed);
        if with_switch {
            let mut rng = Rng(5000 + seed);
            let run = common::valve_switch_run();
            tr.push(common::make_trace(&truth, &run, 2.0, &mut rng, true));
        }
        let s = FitSettings {
            free: free4(),
            ..Default::default()
        };
        let out = fit::fit(&Rig::reference(), &tr, &s, None).unwrap();
        for (k, name) in names.iter().enumerate() {
            let p = &out.params[name];
            let t = truth.get(name).unwrap();
            if p.ci95[0] <= t && t <= p.ci95[1] {
                hits[k] += 1;
            }
            rel_err[k].push((p.value / t - 1.0) / (p.stderr / p.value));
        }
    }
    for (k, name) in names.iter().enumerate() {
        let z = &rel_err[k];
        let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
        let mean = z.iter().sum::<f64>() / z.len() as f64;
        println!(
            "{name}: ci95 covers the truth in {}/{n} fits ({:.0}%); error/stderr: mean \
             {mean:+.2}, rms {rms:.2}",
            hits[k],
            100.0 * hits[k] as f64 / n as f64
        );
    }
    for (k, name) in names.iter().enumerate() {
        assert!(hits[k] as f64 >= 0.9 * n as f64, "{name}: {}/{n}", hits[k]);
    }
}

/// Acceptance 4: the 4-parameter, 4-trace fit (2 s of 1 kHz data each). Prints wall
/// time, simulations and iterations (timings are not asserted).
#[test]
#[ignore]
fn speed_of_the_four_trace_fit() {
    let truth = truth();
    let tr = traces(&truth, 1);
    let s = FitSettings {
        free: free4(),
        ..Default::default()
    };
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..5 {
        let t0 = std::time::Instant::now();
        let out = fit::fit(&Rig::reference(), &tr, &s, None).unwrap();
        best = best.min(t0.elapsed().as_secs_f64());
        last = Some(out);
    }
    let out = last.unwrap();
    println!(
        "4 parameters, 4 traces x {} samples, {} threads: best wall time {best:.3} s of 5; \
         {} iterations, {} simulations",
        tr[0].len(),
        rayon::current_num_threads(),
        out.iterations,
        out.simulations
    );
}

/// The default eliminates a constant offset per pressure channel: offsets of several kPa
/// added to every pressure sensor leave the estimates within their intervals.
#[test]
fn pressure_sensor_offsets_are_eliminated() {
    let truth = truth();
    let mut tr = traces(&truth, 1);
    for (k, t) in tr.iter_mut().enumerate() {
        for (j, c) in [
            pneuhyd::trace::Channel::PH1,
            pneuhyd::trace::Channel::PH2,
            pneuhyd::trace::Channel::PP1,
            pneuhyd::trace::Channel::PP2,
        ]
        .into_iter()
        .enumerate()
        {
            let off = 3000.0 * (((k * 4 + j) % 5) as f64 - 2.0);
            if let Some(Some(col)) = t.channel_slot_mut(c) {
                col.iter_mut().flatten().for_each(|p| *p += off);
            }
        }
    }
    let s = FitSettings {
        free: free4(),
        ..Default::default()
    };
    let out = fit::fit(&Rig::reference(), &tr, &s, None).unwrap();
    assert!(out.converged, "{}", out.reason);
    check_recovery(&out, &truth, &["c_eta", "e_oil"]);
    assert!(out.residual_variance < 1.1, "{}", out.residual_variance);
}
