//! `pneuhyd plan` end to end: on four settled-start runs of rig A, whose fit
//! leaves `v_p0` undetermined, the planned run pins `v_p0` down once its synth trace is
//! fitted, and the predicted standard errors are those the refit achieves. The many-seed
//! version of the check is `tests/plan_acceptance.sh` (figures in BENCHMARKS.md).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const FREE: &str = "c_eta,v_h0,v_p0,e_oil";
const SETTLED: [&str; 4] = ["speed_u030", "speed_u060", "position_1", "retract_u060"];
/// True values of rig A (datasets/README.md).
const TRUTH: [(&str, f64); 4] = [
    ("c_eta", 260.0),
    ("v_h0", 3.5e-5),
    ("v_p0", 2.2e-5),
    ("e_oil", 8e8),
];

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn settled_traces() -> Vec<PathBuf> {
    SETTLED
        .iter()
        .map(|n| root().join(format!("datasets/A/{n}.csv")))
        .collect()
}

fn run_ok(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn fit(traces: &[PathBuf], out: &Path) -> Value {
    run_ok(
        bin()
            .arg("fit")
            .args(traces)
            .args(["--free", FREE, "--out"])
            .arg(out),
    );
    read_json(out)
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Fit of the four settled runs, once per test binary run.
fn fit4(dir: &Path) -> PathBuf {
    let p = dir.join("fit4.json");
    let f = fit(&settled_traces(), &p);
    // The premise: v_p0 is undetermined by settled starts.
    let v = &f["params"]["v_p0"];
    assert!(
        v["stderr"].as_f64().unwrap() / v["value"].as_f64().unwrap() > 0.5,
        "v_p0 should be undetermined by the settled runs: {v}"
    );
    p
}

#[test]
fn the_planned_run_pins_v_p0_and_the_predictions_hold() {
    let dir = tempfile::tempdir().unwrap();
    let fit4 = fit4(dir.path());
    let next = dir.path().join("NEXT.toml");
    let plan = dir.path().join("PLAN.json");
    run_ok(
        bin()
            .args(["plan", "--fit"])
            .arg(&fit4)
            .arg("--traces")
            .args(settled_traces())
            .args(["--target", "v_p0", "--out"])
            .arg(&next)
            .arg("--report")
            .arg(&plan),
    );
    let p = read_json(&plan);
    let runs = p["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 1);
    let run = &runs[0];
    assert!(run["duration_s"].as_f64().unwrap() <= 2.0);
    // Only a run that starts with the chambers away from their settled state shows the
    // fill of P1 against the locked load, the one signal that carries v_p0.
    assert_ne!(run["chambers"], "settled", "{run}");
    // Today's standard errors are FIT.json's (the information is rebuilt from the traces).
    let f4 = read_json(&fit4);
    for (name, _) in TRUTH {
        let now = run["predicted"][name]["stderr_now"].as_f64().unwrap();
        let fit_se = f4["params"][name]["stderr"].as_f64().unwrap();
        assert!(
            (now / fit_se - 1.0).abs() < 0.05,
            "{name}: stderr now {now} vs FIT.json {fit_se}"
        );
    }
    // The planned run on the true rig A, one noise seed, added to the fit.
    let synth = dir.path().join("next.csv");
    run_ok(
        bin()
            .args(["synth", "--rig"])
            .arg(root().join("datasets/rigs/A.toml"))
            .args(["--rig-name", "A", "--seed", "1801", "--experiment"])
            .arg(&next)
            .arg("--out")
            .arg(&synth),
    );
    let mut five = settled_traces();
    five.push(synth);
    let f5 = fit(&five, &dir.path().join("fit5.json"));
    for (name, truth) in TRUTH {
        let e = &f5["params"][name];
        let se = e["stderr"].as_f64().unwrap();
        let value = e["value"].as_f64().unwrap();
        // One seed: within 3 standard errors (a 95 % interval misses 1 seed in 20; the
        // coverage over 20 seeds is tests/plan_acceptance.sh's, in BENCHMARKS.md).
        assert!(
            (value - truth).abs() <= 3.0 * se,
            "{name}: {value} ± {se} misses the truth {truth}"
        );
        let predicted = run["predicted"][name]["stderr_after"].as_f64().unwrap();
        let ratio = predicted / se;
        assert!(
            (1.0 / 1.5..=1.5).contains(&ratio),
            "{name}: predicted stderr {predicted} vs achieved {se} (ratio {ratio})"
        );
    }
    let v = &f5["params"]["v_p0"];
    let rel = v["stderr"].as_f64().unwrap() / v["value"].as_f64().unwrap();
    assert!(rel <= 0.02, "v_p0 relative stderr {rel}");
    // NEXT.toml runs as it is.
    run_ok(
        bin()
            .args(["simulate", "--experiment"])
            .arg(&next)
            .arg("--out")
            .arg(dir.path().join("sim.csv")),
    );
}

/// A hand-written FIT.json with the given params and no traces.
fn hand_fit(dir: &Path, params: &str) -> PathBuf {
    let p = dir.join("hand.json");
    std::fs::write(&p, format!("{{\"params\": {{{params}}}}}")).unwrap();
    p
}

const NOISE: [&str; 10] = [
    "--noise",
    "position=5e-6",
    "--noise",
    "p_h1=500",
    "--noise",
    "p_h2=500",
    "--noise",
    "p_p1=500",
    "--noise",
    "p_p2=500",
];

fn plan_status(args: &[&str], dir: &Path) -> (i32, String, bool) {
    let out = dir.join("N.toml");
    let _ = std::fs::remove_file(&out);
    let o = bin()
        .arg("plan")
        .args(args)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        out.exists(),
    )
}

#[test]
fn a_structurally_unidentifiable_target_is_said_plainly() {
    // The gas constant and the air temperature enter the valve flow and the chamber
    // pressures only as their product R T: no run of any kind separates them.
    let dir = tempfile::tempdir().unwrap();
    let f = hand_fit(
        dir.path(),
        "\"r_gas\": {\"value\": 287.05, \"stderr\": null}, \"t_a_k\": {\"value\": 293.15, \"stderr\": null}",
    );
    let mut args = vec![
        "--fit",
        f.to_str().unwrap(),
        "--target",
        "t_a_k",
        "--refine-budget",
        "0",
    ];
    args.extend(NOISE);
    let (code, err, written) = plan_status(&args, dir.path());
    assert_eq!(code, 2, "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("no feasible run helps") && err.contains("t_a_k"),
        "{err}"
    );
    assert!(!written);
}

#[test]
fn bad_input_exits_2_with_one_line_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let f = hand_fit(
        dir.path(),
        "\"v_p0\": {\"value\": 2e-5, \"stderr\": 1e-5}, \"e_oil\": {\"value\": 8e8, \"stderr\": 1e7}",
    );
    let fs = f.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--fit", fs, "--target", "c_eta"], "--target c_eta"),
        (
            vec!["--fit", fs, "--criterion", "c", "--target", "v_p0,e_oil"],
            "--criterion c",
        ),
        (vec!["--fit", fs, "--runs", "0"], "--runs"),
        (vec!["--fit", fs, "--t-end", "0"], "--t-end"),
        (vec!["--fit", fs, "--criterion", "x"], "criterion"),
        (vec!["--fit", fs], "--noise"),
        (vec!["--fit", "/nonexistent/FIT.json"], "FIT.json"),
        (vec!["--fit", fs, "--noise", "velocity=1"], "--noise"),
    ];
    for (mut args, needle) in cases {
        if needle != "--noise" {
            args.extend(NOISE);
        }
        let (code, err, written) = plan_status(&args, dir.path());
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!written, "{args:?}");
    }
    // An output that is the input.
    let o = bin()
        .args(["plan", "--fit", fs, "--out", fs])
        .args(NOISE)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("refusing to overwrite"));
}

#[test]
fn k_runs_are_numbered_files_and_the_bytes_do_not_depend_on_threads() {
    let dir = tempfile::tempdir().unwrap();
    let f = hand_fit(
        dir.path(),
        "\"v_p0\": {\"value\": 2.2e-5, \"stderr\": 1e-5}, \"v_h0\": {\"value\": 3.5e-5, \"stderr\": 1e-6}",
    );
    let mut outs = vec![];
    for threads in ["1", "2"] {
        let sub = dir.path().join(threads);
        std::fs::create_dir(&sub).unwrap();
        run_ok(
            bin()
                .env("RAYON_NUM_THREADS", threads)
                .args(["plan", "--fit"])
                .arg(&f)
                .args(NOISE)
                .args([
                    "--runs",
                    "2",
                    "--t-end",
                    "1",
                    "--refine-budget",
                    "8",
                    "--out",
                ])
                .arg(sub.join("NEXT.toml"))
                .arg("--report")
                .arg(sub.join("PLAN.json")),
        );
        let mut bytes = vec![];
        for name in ["NEXT-1.toml", "NEXT-2.toml", "PLAN.json"] {
            let b = std::fs::read_to_string(sub.join(name)).unwrap();
            bytes.push(b.replace(sub.to_str().unwrap(), "DIR"));
        }
        assert!(!sub.join("NEXT.toml").exists());
        outs.push(bytes);
    }
    assert_eq!(outs[0], outs[1]);
    let p: Value = serde_json::from_str(&outs[0][2]).unwrap();
    let runs = p["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    // Information only adds: the second run never makes a standard error worse.
    for name in ["v_p0", "v_h0"] {
        let a = runs[0]["predicted"][name]["stderr_after"].as_f64().unwrap();
        let b = runs[1]["predicted"][name]["stderr_after"].as_f64().unwrap();
        let now = runs[0]["predicted"][name]["stderr_now"].as_f64().unwrap();
        assert!(
            b <= a * (1.0 + 1e-9) && a <= now * (1.0 + 1e-9),
            "{name}: {now} {a} {b}"
        );
        // Without traces, today's standard error is FIT.json's.
        let given = if name == "v_p0" { 1e-5 } else { 1e-6 };
        assert!((now / given - 1.0).abs() < 1e-9, "{name}: {now}");
    }
    for k in 1..=2 {
        run_ok(
            bin()
                .args(["simulate", "--experiment"])
                .arg(dir.path().join(format!("1/NEXT-{k}.toml")))
                .arg("--out")
                .arg(dir.path().join(format!("sim{k}.csv"))),
        );
    }
}
