//! Designs that land on the real rig. The design's plant carries the rig's
//! effects (spool, air, delay), `--spread` takes effect parameters and combines with
//! `--robust`, a fit whose verdict is worse than fitted-with-warnings is refused (exit
//! 2) unless `--accept-fit-warnings` (then the reports say so first), a parameter the fit does not determine is taken over its
//! interval, and `pneuhyd check` measures traces recorded with the law against the
//! design (exit 3 outside the band). The heavy chain (fit --select, 50 seeds) is
//! `datasets/design_land.sh`, its figures in BENCHMARKS.md.

use crate::cli::s;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn pneuhyd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .args(args)
        .output()
        .expect("run pneuhyd")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pneuhyd_design_rig_{}_{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `pneuhyd fit` of every trace of `datasets/RIG` with `--free FREE`, FIT.json to `out`.
fn fit_dataset(rig: &str, free: &str, out: &Path) -> Output {
    let mut traces: Vec<String> = std::fs::read_dir(root().join("datasets").join(rig))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .map(|p| p.to_string_lossy().into_owned())
        .collect();
    traces.sort();
    let mut args = vec!["fit"];
    args.extend(traces.iter().map(String::as_str));
    args.extend(["--free", free, "--out", s(out)]);
    pneuhyd(&args)
}

const D_TARGET: [&str; 10] = [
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
];

/// Stop errors (µm) of the `check` table's rows, and its exit status.
fn check(design: &Path, traces: &[PathBuf]) -> (Vec<f64>, i32, String) {
    let mut args = vec!["check", s(design)];
    args.extend(traces.iter().map(|p| s(p)));
    let o = pneuhyd(&args);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let errs = out
        .lines()
        .filter(|l| l.contains(".csv"))
        .map(|l| l.split_whitespace().nth(1).unwrap().parse::<f64>().unwrap())
        .collect();
    (errs, o.status.code().unwrap(), out)
}

fn predicted_error_um(design: &Path) -> f64 {
    let text = std::fs::read_to_string(design).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("final_error_m = "))
        .unwrap();
    line["final_error_m = ".len()..].parse::<f64>().unwrap() * 1e6
}

fn synth(design: &Path, sets: &[&str], seed: u64, out: &Path) {
    let rig = root().join("datasets/rigs/D.toml");
    let seed = seed.to_string();
    let mut args = vec![
        "synth",
        "--experiment",
        s(design),
        "--rig",
        s(&rig),
        "--seed",
        &seed,
        "--out",
        s(out),
    ];
    for x in sets {
        args.extend(["--set", x]);
    }
    let o = pneuhyd(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Rig D (second-order spool, air, 2 ms delay) with the spread of the issue over the
/// effects: the law stops in the band on the nominal rig and on the four drifted rigs,
/// `check` reads the stop within 5 µm of the design's prediction on the nominal rig, and
/// a rig far outside the spread (the spool three times slower) is caught with exit 3.
#[test]
fn rig_d_law_lands_on_drifted_rigs_and_check_measures_it() {
    let dir = tmp("d");
    let design = dir.join("d.toml");
    let rig = root().join("datasets/rigs/D.toml");
    let mut args = vec!["design", "--rig", s(&rig)];
    args.extend(D_TARGET);
    args.extend([
        "--spread",
        "spool_wn=0.2,sensor_delay=0.25,c_eta=0.1,air_fraction=1",
        "--out",
        s(&design),
    ]);
    let o = pneuhyd(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let variants: [(&str, &[&str]); 6] = [
        ("nominal", &[]),
        ("spool 20 % slower", &["spool_wn=176"]),
        ("delay +0.5 ms", &["sensor_delay=0.0025"]),
        ("c_eta -10 %", &["c_eta=252"]),
        ("c_eta +10 %", &["c_eta=308"]),
        ("air doubled", &["air_fraction=0.003"]),
    ];
    for (k, (name, sets)) in variants.iter().enumerate() {
        let tr = dir.join(format!("v{k}.csv"));
        synth(&design, sets, 1 + k as u64, &tr);
        let (errs, code, out) = check(&design, std::slice::from_ref(&tr));
        assert_eq!(code, 0, "{name}: {out}");
        assert!(errs[0].abs() <= 50.0, "{name}: stop error {} µm", errs[0]);
        if k == 0 {
            let pred = predicted_error_um(&design);
            assert!(
                (errs[0] - pred).abs() <= 5.0,
                "check {} µm vs the design's {pred} µm",
                errs[0]
            );
        }
    }
    let slow = dir.join("slow.csv");
    synth(&design, &["spool_wn=73"], 9, &slow);
    let (errs, code, out) = check(&design, &[slow]);
    assert_eq!(code, 3, "{out}");
    assert!(errs[0].abs() > 50.0 && out.contains("NO"), "{out}");
}

/// The gate reads the fit's own verdict. The base-model fit of rig C does not explain its
/// traces (status `mismatch`): refused with exit 2, one line naming the verdict, its
/// reasons and the ways out; forced with --accept-fit-warnings, the first line says so. A
/// fit that is only `fitted-with-warnings` (rig A with v_p0 held 10 % off: residual
/// variance 1.28, the score test asks to free v_p0) is designed on without force, and the
/// design's first line says what the fit is.
#[test]
fn a_mismatched_fit_is_refused_unless_forced_and_a_warned_one_is_noted() {
    let dir = tmp("gate");
    // Rig C fitted with the base model only (no --select). The committed fits/ fit C
    // with its effects, so the mismatched fit is made here.
    let fit = dir.join("c_base.json");
    let o = fit_dataset("C", "c_eta,v_h0,v_p0,e_oil,f_c", &fit);
    // exit 3: the default --fail-on gates on the mismatch, and FIT.json is written.
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let status = pneuhyd::fit::read_fit_json(&fit).unwrap().status;
    assert_eq!(status, pneuhyd::fit::verdict::Verdict::Mismatch);
    let out = dir.join("c.toml");
    let target = [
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
    ];
    let mut args = vec!["design", "--robust", s(&fit), "--out", s(&out)];
    args.extend(target);
    let o = pneuhyd(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    for want in [
        "status is mismatch",
        "mismatch in ",
        "--select",
        "--accept-fit-warnings",
    ] {
        assert!(err.contains(want), "missing '{want}': {err}");
    }
    assert!(!out.exists(), "nothing written on refusal");
    // Forced: the design says so first. Under the base model the traces disagree so much
    // that no law holds the band on every rig the fit allows: one line, exit 2, and still
    // nothing written.
    args.push("--accept-fit-warnings");
    let o = pneuhyd(&args);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        format!("{stdout}{err}")
            .lines()
            .next()
            .unwrap()
            .contains("FORCED"),
        "{stdout}{err}"
    );
    assert!(
        matches!(o.status.code(), Some(0) | Some(2)),
        "{stdout}{err}"
    );
    if o.status.code() == Some(2) {
        assert!(err.contains("no throttle law found"), "{err}");
        assert!(!out.exists(), "nothing written when no law is found");
    }
    // A fitted-with-warnings fit: designed on without force, its verdict on the first
    // line of stdout and among DESIGN.toml's notes.
    let fit_a = dir.join("a_held.json");
    let o = fit_dataset("A", "c_eta,v_h0,e_oil", &fit_a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let held = pneuhyd::fit::read_fit_json(&fit_a).unwrap();
    assert_eq!(
        held.status,
        pneuhyd::fit::verdict::Verdict::FittedWithWarnings,
        "{:?}",
        held.warnings
    );
    let out = dir.join("a.toml");
    let mut args = vec!["design", "--robust", s(&fit_a), "--out", s(&out)];
    args.extend(target);
    let o = pneuhyd(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let first = stdout.lines().next().unwrap();
    assert!(
        first.contains("is fitted-with-warnings") && !first.contains("FORCED"),
        "{stdout}"
    );
    let toml = std::fs::read_to_string(&out).unwrap();
    assert!(toml.contains("is fitted-with-warnings"), "{toml}");
}

/// `check` refuses bad input with one line and exit 2: a file that is not a design, a
/// missing trace.
#[test]
fn check_bad_input_is_one_line_exit_2() {
    let dir = tmp("bad");
    let not_design = root().join("examples/experiments/s2_positioning.toml");
    let tr = dir.join("none.csv");
    for (args, want) in [
        (vec!["check", s(&not_design), s(&tr)], "[design]"),
        (
            vec!["check", s(&dir.join("missing.toml")), s(&tr)],
            "missing.toml",
        ),
    ] {
        let o = pneuhyd(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(want), "{err}");
    }
}
