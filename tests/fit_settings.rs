//! `--exclude-trace` and `--weight`, fit settings like the others (one field of the
//! settings patch each): a trace left out is as if it had not been given (the same
//! numbers), and is named on stdout and in FIT.json; a weight divides a trace's noise
//! variance, so a weight on every trace scales the residual variance and leaves the
//! estimates and their intervals where they were (the intervals are scaled by the
//! residual variance the data show); bad values are one line naming the flag.

use crate::cli::run_from;
use std::path::Path;
use std::process::Command;

const A: &str = "datasets/A/speed_u060.csv";
const B: &str = "datasets/A/speed_u100.csv";

fn fit(args: &[&str], out: &Path) -> (serde_json::Value, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("fit")
        .args(args)
        .args(["--free", "c_eta,v_h0", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let json = serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap();
    (json, String::from_utf8_lossy(&o.stdout).into_owned())
}

fn param(f: &serde_json::Value, name: &str, field: &str) -> f64 {
    f["params"][name][field].as_f64().unwrap()
}

#[test]
fn an_excluded_trace_is_as_if_not_given_and_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (alone, _) = fit(&[A], &dir.path().join("alone.json"));
    let (without, stdout) = fit(
        &[A, B, "--exclude-trace", "*_u100.csv"],
        &dir.path().join("without.json"),
    );
    assert!(
        stdout.contains("excluded from the fit: datasets/A/speed_u100.csv"),
        "{stdout}"
    );
    assert_eq!(
        without["settings"]["excluded"],
        serde_json::json!([B]),
        "{}",
        without["settings"]
    );
    assert_eq!(without["settings"]["traces"], serde_json::json!([A]));
    assert_eq!(without["traces"].as_array().unwrap().len(), 1);
    // The same problem: the same numbers, bit for bit.
    assert_eq!(without["params"], alone["params"]);
    assert_eq!(without["cost"], alone["cost"]);
}

#[test]
fn a_weight_divides_the_noise_variance_and_the_intervals_stay_honest() {
    let dir = tempfile::tempdir().unwrap();
    let (plain, _) = fit(&[A, B], &dir.path().join("plain.json"));
    let (all4, stdout) = fit(&[A, B, "--weight", "*.csv=4"], &dir.path().join("w4.json"));
    assert!(
        stdout.contains("weighted: datasets/A/speed_u060.csv by 4"),
        "{stdout}"
    );
    assert_eq!(
        all4["settings"]["weight"],
        serde_json::json!({"*.csv": 4.0})
    );
    // Every trace 4× as precise as its estimated noise: the noise levels used are
    // halved, the residual variance (in units of the assumed noise) is 4× larger, and
    // the optimum and its interval do not move.
    let ratio =
        all4["residual_variance"].as_f64().unwrap() / plain["residual_variance"].as_f64().unwrap();
    assert!(
        (ratio - 4.0).abs() < 1e-6,
        "residual variance ratio {ratio}"
    );
    let sigma = |f: &serde_json::Value| f["traces"][0]["noise"]["position"].as_f64().unwrap();
    assert!((sigma(&plain) / sigma(&all4) - 2.0).abs() < 1e-9);
    for p in ["c_eta", "v_h0"] {
        let (v0, v4) = (param(&plain, p, "value"), param(&all4, p, "value"));
        let (s0, s4) = (param(&plain, p, "stderr"), param(&all4, p, "stderr"));
        assert!((v4 - v0).abs() <= 1e-9 * v0.abs(), "{p}: {v0} vs {v4}");
        assert!((s4 / s0 - 1.0).abs() < 1e-6, "{p}: stderr {s0} vs {s4}");
    }
    // Weighting one trace down moves the joint estimate towards the other trace's own.
    let (only_a, _) = fit(&[A], &dir.path().join("a.json"));
    let (light_b, _) = fit(
        &[A, B, "--weight", "speed_u100.csv=0.01"],
        &dir.path().join("lb.json"),
    );
    let c = |f: &serde_json::Value| param(f, "c_eta", "value");
    assert!(
        (c(&light_b) - c(&only_a)).abs() < (c(&plain) - c(&only_a)).abs(),
        "c_eta: both {}, B light {}, A alone {}",
        c(&plain),
        c(&light_b),
        c(&only_a)
    );
}

#[test]
fn bad_patterns_and_weights_are_one_line_naming_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("f.json");
    let o = out.to_str().unwrap();
    for (extra, flag) in [
        (vec!["--weight", "a.csv=0"], "--weight"),
        (vec!["--weight", "a.csv=-2"], "--weight"),
        (vec!["--weight", "a.csv=heavy"], "--weight"),
        (vec!["--weight", "a.csv"], "--weight"),
        (vec!["--exclude-trace", "[a"], "--exclude-trace"),
        (vec!["--exclude-trace", "*.csv"], "--exclude-trace"),
    ] {
        let mut args = vec!["pneuhyd", "fit", A, B, "--free", "c_eta", "--out", o];
        args.extend(extra.iter().copied());
        let e = run_from(&args).unwrap_err();
        assert_eq!(e.exit_code(), 2, "{extra:?}: {e}");
        assert_eq!(e.to_string().lines().count(), 1, "{e}");
        assert!(e.to_string().contains(flag), "{extra:?}: {e}");
        assert!(!out.exists(), "{extra:?} wrote an output");
    }
}
