//! The whole chain on a rig logged by its own controller, as an engineer runs it: six runs
//! of rig D's effects (second-order spool, entrained air, 2 ms sensor delay, Coulomb
//! friction) made by `synth --log-phase controller` (each logged step acts at the sample
//! where it first appears), a stepped run and a valve-switch run among them; `fit
//! --select` with default settings; `design --robust FIT.json` without a force flag; the
//! law on the rig and on five perturbed copies (c_eta ±10 %, the spool 20 % slower, the
//! delay +0.5 ms, the air doubled), measured with `pneuhyd check`.
//!
//! What must hold: the fit explains the traces (residual variance ≤ 1.1), every physical
//! truth lies inside its ci95, the ci95 half-widths are within 5 % (c_eta), 15 % (v_h0,
//! v_p0, f_c) and 30 % (e_oil), the design is not refused, and the law stops within its
//! ±50 µm band on the rig and on every copy. The fit pins the rig to a fraction of a per
//! cent, and a rig that drifts after its fit is outside the fit's intervals by
//! construction: the design's default drift allowance of the effects (docs/design.md,
//! "Drift after the fit") covers the copies without a `--spread`.
//! `datasets/chain_controller_log.sh` is the same chain with more seeds and its timings.

use crate::cli::{run, s};
use std::path::Path;

const RUNS: [&str; 6] = [
    "speed_u030",
    "speed_u060",
    "position_1",
    "throttle_steps",
    "valve_switch",
    "retract_u060",
];

#[test]
fn a_controller_logged_rig_is_fitted_designed_for_and_stopped_within_its_band() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rig = "datasets/rigs/D.toml";
    let mut traces = vec![];
    for (i, name) in RUNS.iter().enumerate() {
        let out = d.join(format!("{name}.csv"));
        let exp = format!("datasets/experiments/{name}.toml");
        let seed = (101 + i).to_string();
        let args = [
            "synth",
            "--experiment",
            &exp,
            "--rig",
            rig,
            "--log-phase",
            "controller",
            "--seed",
            &seed,
            "--out",
            s(&out),
        ];
        assert_eq!(run(&args), 0);
        traces.push(out);
    }
    let fit = d.join("fit.json");
    let mut args = vec!["fit"];
    args.extend(traces.iter().map(|p| s(p)));
    args.extend([
        "--free",
        "c_eta,v_h0,v_p0,e_oil,f_c",
        "--select",
        "air,spool,spool2,delay,stribeck,leak",
        "--out",
        s(&fit),
    ]);
    assert_eq!(run(&args), 0);
    let out = pneuhyd::fit::read_fit_json(&fit).unwrap();
    assert!(out.residual_variance <= 1.1, "{}", out.residual_variance);
    let truth = pneuhyd::params::Rig::from_toml_file(Path::new(rig)).unwrap();
    let limits = [
        ("c_eta", 0.05),
        ("v_h0", 0.15),
        ("v_p0", 0.15),
        ("f_c", 0.15),
        ("e_oil", 0.30),
    ];
    for (name, p) in &out.params {
        let t = truth.get(name).unwrap();
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{name}: truth {t} outside {:?}",
            p.ci95
        );
        if let Some((_, lim)) = limits.iter().find(|l| l.0 == name) {
            let half = (p.ci95[1] - p.ci95[0]) / 2.0 / p.value.abs();
            assert!(half <= *lim, "{name}: half-width {half} above {lim}");
        }
    }
    // Every command phase is recovered: a controller logs at φ = 0.
    let stepped: Vec<_> = out.traces.iter().filter(|t| t.command_jumps > 0).collect();
    assert!(!stepped.is_empty(), "the stepped run has isolated jumps");
    for t in stepped {
        let (phi, se) = (t.command_phase, t.command_phase_stderr);
        assert!(
            phi.is_finite() && phi <= 3.0 * se.max(1e-3),
            "{}: φ = {phi} ± {se}",
            t.source
        );
    }

    let design = d.join("d.toml");
    let report = d.join("d.json");
    let args = [
        "design",
        "--robust",
        s(&fit),
        "--report",
        s(&report),
        "--y0",
        "0.05",
        "--y-op",
        "0.2",
        "--tol",
        "5e-5",
        "--t-c",
        "0.03",
        "--horizon",
        "4",
        "--out",
        s(&design),
    ];
    assert_eq!(run(&args), 0, "the design is not refused");
    // The default drift allowance covers the fitted rig's effects (docs/design.md).
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let drift = &j["uncertainty"]["drift"];
    for (name, rel) in [
        ("spool_wn", 0.2),
        ("sensor_delay", 0.25),
        ("air_fraction", 1.0),
    ] {
        assert_eq!(drift[name].as_f64(), Some(rel), "{drift}");
    }
    for (name, set) in [
        ("nominal", None),
        ("c_eta_lo", Some("c_eta=252")),
        ("c_eta_hi", Some("c_eta=308")),
        ("slow_spool", Some("spool_wn=176")),
        ("delay", Some("sensor_delay=0.0025")),
        ("air2", Some("air_fraction=0.003")),
    ] {
        let log = d.join(format!("law_{name}.csv"));
        let mut args = vec![
            "synth",
            "--experiment",
            s(&design),
            "--rig",
            rig,
            "--seed",
            "7",
        ];
        if let Some(kv) = set {
            args.extend(["--set", kv]);
        }
        args.extend(["--out", s(&log)]);
        assert_eq!(run(&args), 0);
        assert_eq!(
            run(&["check", s(&design), s(&log)]),
            0,
            "{name}: the stop leaves the band"
        );
    }
}
