//! `design --hold`: a leaky lock that must still hold. The derived creep rate of a locked
//! load (docs/design.md, "Holding a leaky lock") against the simulation; a hold no stop
//! can meet refused with the best hold named; and the chain on a leaky rig: synth traces,
//! a fit that frees the leak, `design --robust --hold 1`, the law on the rig and on five
//! perturbed copies, measured by `pneuhyd check`, which must see every stop within ±tol
//! and still holding 1 s after the lock.

use crate::cli::{run, run_from, s};
use pneuhyd::design::creep::{best_hold, creep_rate};
use pneuhyd::law::Law;
use pneuhyd::model::Y;
use pneuhyd::params::Rig;
use pneuhyd::simulate::{sample_times, simulate, SimOptions, Start};

/// A load at rest with the throttle shut creeps at the derived rate: the slope of the
/// simulated position over [1, 3] s (after the start's transient) within 1 % of it, for
/// both valve positions, with and without Coulomb friction, for two leaks.
#[test]
fn the_derived_creep_rate_is_the_simulated_one() {
    for (g, f_c) in [(1e-13, 0.0), (1e-13, 20.0), (3e-13, 20.0)] {
        for valve in [1i8, -1] {
            let mut rig = Rig::reference();
            rig.g_leak = g;
            rig.f_c = f_c;
            let shut = Law::Speed {
                u_p: 0.0,
                t_a: 0.01,
            };
            let times = sample_times(3.0, 100.0);
            let opts = SimOptions {
                rtol: 1e-8,
                ..Default::default()
            };
            let r = simulate(&rig, &shut, Start::new(0.25, valve), &times, &opts).unwrap();
            let y = |t: f64| r.samples.x[(t * 100.0).round() as usize][Y];
            let slope = (y(3.0) - y(1.0)) / 2.0;
            let v = creep_rate(&rig, valve);
            assert!(
                (slope - v).abs() <= 0.01 * v.abs(),
                "g_leak {g}, f_c {f_c}, valve {valve}: simulated {slope}, derived {v}"
            );
            assert!(
                v * f64::from(valve) > 0.0,
                "it creeps the way the valve drives"
            );
        }
    }
}

/// A leak that creeps across the band faster than the hold: exit 2, one line that says how
/// long the best stop holds, nothing written.
#[test]
fn a_hold_no_stop_can_meet_is_refused_with_the_best_hold() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.toml");
    let e = run_from([
        "pneuhyd",
        "design",
        "--set",
        "g_leak=4e-13",
        "--y0",
        "0.02",
        "--y-op",
        "0.13",
        "--tol",
        "5e-5",
        "--t-c",
        "0.03",
        "--horizon",
        "3",
        "--hold",
        "1",
        "--out",
        s(&out),
    ])
    .unwrap_err();
    let msg = e.to_string();
    let mut rig = Rig::reference();
    rig.g_leak = 4e-13;
    let best = best_hold(creep_rate(&rig, 1), 5e-5);
    assert_eq!(e.exit_code(), 2, "{msg}");
    assert!(
        !msg.contains('\n') && msg.contains("--hold 1 s cannot be met"),
        "{msg}"
    );
    assert!(
        msg.contains(&pneuhyd::numfmt::sig(best, 3)),
        "{best}: {msg}"
    );
    assert!(!out.exists());
}

const RUNS: [&str; 4] = ["speed_u030", "speed_u060", "position_1", "throttle_steps"];

/// The chain on a rig with a leak (g_leak 1e-13: 38 µm/s of creep, 38 µm of a ±50 µm band
/// per second of hold) and Coulomb friction.
#[test]
fn a_robust_hold_holds_on_the_rig_and_on_five_perturbed_copies() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rig = d.join("leaky.toml");
    std::fs::write(&rig, "g_leak = 1e-13\nf_c = 10.0\nc_eta = 280.0\n").unwrap();
    let mut traces = vec![];
    for (i, name) in RUNS.iter().enumerate() {
        let out = d.join(format!("{name}.csv"));
        let exp = format!("datasets/experiments/{name}.toml");
        let seed = (201 + i).to_string();
        let args = [
            "synth",
            "--experiment",
            &exp,
            "--rig",
            s(&rig),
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
        "c_eta,v_h0,v_p0,e_oil,f_c,g_leak",
        "--out",
        s(&fit),
    ]);
    assert_eq!(run(&args), 0);
    // The leak is fitted; the copies below (±10 % c_eta, ±20 % leak, a softer oil) are
    // drift after the fit, so the design spreads them on top of its intervals.
    let out = pneuhyd::fit::read_fit_json(&fit).unwrap();
    assert!(out.params.iter().any(|(n, _)| n.as_str() == "g_leak"));

    let design = d.join("d.toml");
    let report = d.join("d.json");
    let args = [
        "design",
        "--robust",
        s(&fit),
        "--spread",
        "c_eta=0.1,g_leak=0.2,e_oil=0.2",
        "--y0",
        "0.05",
        "--y-op",
        "0.2",
        "--tol",
        "5e-5",
        "--t-c",
        "0.03",
        "--horizon",
        "2.5",
        "--hold",
        "1",
        "--out",
        s(&design),
        "--report",
        s(&report),
    ];
    assert_eq!(run(&args), 0);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    for sc in json["scenarios"].as_array().unwrap() {
        let rate = sc["creep_rate_m_s"].as_f64().unwrap();
        assert!(rate > 0.0 && sc["hold_s"].as_f64().unwrap() >= 1.0, "{sc}");
        // The run shows at most the derived (steady) rate: the chambers refill after the
        // stop, so the creep starts slower.
        let sim = sc["creep_simulated_m_s"].as_f64().unwrap();
        assert!(sim > 0.7 * rate && sim <= 1.01 * rate, "{sim} vs {rate}");
    }
    // The stop is pre-biased against the creep: short of the target at the lock.
    let lock = json["scenarios"][0]["lock_error_m"].as_f64().unwrap();
    assert!(lock < -5e-6, "{lock}");

    for (name, set) in [
        ("nominal", None),
        ("c_eta_lo", Some("c_eta=252")),
        ("c_eta_hi", Some("c_eta=308")),
        ("leak_hi", Some("g_leak=1.2e-13")),
        ("leak_lo", Some("g_leak=0.8e-13")),
        ("oil_soft", Some("e_oil=5.6e8")),
    ] {
        let log = d.join(format!("law_{name}.csv"));
        let mut args = vec![
            "synth",
            "--experiment",
            s(&design),
            "--rig",
            s(&rig),
            "--seed",
            "7",
        ];
        if let Some(kv) = set {
            args.extend(["--set", kv]);
        }
        args.extend(["--out", s(&log)]);
        assert_eq!(run(&args), 0);
        // check: stop within ±tol at the lock and still within 1 s later (exit 0).
        assert_eq!(run(&["check", s(&design), s(&log)]), 0, "{name}");
        let tr = pneuhyd::trace::read_trace(&log, &Default::default()).unwrap();
        let p = pneuhyd::design::check::Prediction::from_file(&design).unwrap();
        let a = pneuhyd::design::check::achieved(&tr, &p).unwrap();
        let h = a.hold.unwrap();
        assert!(
            h.holds && h.held >= 1.0 && h.lock_error.abs() <= 5e-5,
            "{name}: {h:?}"
        );
    }
}
