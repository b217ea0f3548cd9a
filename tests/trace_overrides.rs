//! One set of metadata flags on every command that replays traces: the same retract run
//! without `# valve = -1` is refused by `fit`, `fit --validate`, `plan` and `check` alike
//! (exit 2, one line naming the file, the column and the valve), and by `calibrate` as a
//! failed trace of its batch (the batch goes on, exit 3), instead of being replayed as an
//! extend run; each of them takes `--valve FILE:-1` or a pattern (`--meta
//! 'retract_*.csv:valve=-1'`) to say what the file does not. `report` replays nothing: it
//! shows the batch's overrides in its command and job file.

use crate::cli::{run_from, s};
use std::path::{Path, PathBuf};

fn refused(args: &[&str]) -> String {
    let mut v = vec!["pneuhyd"];
    v.extend_from_slice(args);
    let e = run_from(v).expect_err("must refuse the retract run");
    assert_eq!(e.exit_code(), 2, "{args:?}: {e}");
    let msg = e.to_string();
    assert_eq!(msg.lines().count(), 1, "{msg}");
    assert!(
        msg.contains("retract_nometa.csv") && msg.contains("valve = 1 (extend)"),
        "{args:?}: {msg}"
    );
    msg
}

fn accepted(args: &[&str]) -> i32 {
    let mut v = vec!["pneuhyd"];
    v.extend_from_slice(args);
    run_from(v).unwrap_or_else(|e| panic!("{args:?}: {e}"))
}

/// A copy of `src` without its `# valve = ...` line.
fn without_valve(src: &Path, dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(src).unwrap();
    let out = dir.join("retract_nometa.csv");
    let kept: String = text
        .lines()
        .filter(|l| !l.starts_with("# valve"))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(kept.len() < text.len(), "the source names its valve");
    std::fs::write(&out, kept).unwrap();
    out
}

#[test]
fn every_trace_reading_command_refuses_a_retract_run_without_its_valve_and_takes_the_flags() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let retract = without_valve(Path::new("datasets/A/retract_u060.csv"), d);
    let r = s(&retract);
    let out = d.join("f.json");
    let o = s(&out);
    let fit = "fits/groups/A/FIT.json";
    let speed = "datasets/A/speed_u060.csv";

    refused(&["fit", r, "--free", "c_eta", "--out", o]);
    refused(&["fit", speed, "--validate", r, "--free", "c_eta", "--out", o]);
    let next = d.join("next.toml");
    let n = s(&next);
    refused(&[
        "plan", "--fit", fit, "--traces", r, "--target", "v_h0", "--out", n,
    ]);
    assert!(
        !out.exists() && !next.exists(),
        "nothing written on refusal"
    );

    assert_eq!(
        accepted(&[
            "fit",
            r,
            "--free",
            "c_eta",
            "--valve",
            "retract_nometa.csv:-1",
            "--out",
            o
        ]),
        0
    );
    let pattern = ["--meta", "retract_*.csv:valve=-1"];
    let mut args = vec!["fit", speed, "--validate", r, "--free", "c_eta", "--out", o];
    args.extend(pattern);
    assert_eq!(accepted(&args), 0);
    let mut args = vec![
        "plan", "--fit", fit, "--traces", r, "--target", "v_h0", "--out", n,
    ];
    args.extend(pattern);
    assert_eq!(accepted(&args), 0);

    // check: a retract law, run on the emulated rig, its log stripped of the valve.
    let design = d.join("d.toml");
    assert_eq!(
        accepted(&[
            "design",
            "--y0",
            "0.45",
            "--y-op",
            "0.3",
            "--tol",
            "5e-5",
            "--t-c",
            "0.03",
            "--horizon",
            "3",
            "--out",
            s(&design)
        ]),
        0
    );
    let run = d.join("run.csv");
    assert_eq!(
        accepted(&[
            "synth",
            "--experiment",
            s(&design),
            "--seed",
            "1",
            "--out",
            s(&run)
        ]),
        0
    );
    let stripped = without_valve(&run, d);
    refused(&["check", s(&design), s(&stripped)]);
    let mut args = vec!["check", s(&design), s(&stripped)];
    args.extend(pattern);
    assert!(matches!(accepted(&args), 0 | 3));
}

/// Lengths and times take units, and a bare value that is implausible in SI gets the
/// hint of the unit a person most likely meant, naming the flag.
#[test]
fn design_flags_take_units_and_hint_at_millimetres_and_milliseconds() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.toml");
    let o = s(&out);
    let base = |y0: &'static str, tc: &'static str| {
        vec![
            "pneuhyd",
            "design",
            "--y0",
            y0,
            "--y-op",
            "0.13",
            "--tol",
            "5e-5",
            "--t-c",
            tc,
            "--horizon",
            "3",
            "--out",
            o,
        ]
    };
    let e = run_from(base("20", "0.03")).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    let msg = e.to_string();
    assert!(
        msg.starts_with("--y0 20:") && msg.contains("millimetres? write 20mm"),
        "{msg}"
    );
    let e = run_from(base("0.02", "30")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.starts_with("--t-c 30:") && msg.contains("milliseconds? write 30ms"),
        "{msg}"
    );
    let e = run_from(base("20xx", "0.03")).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("--y0") && e.to_string().contains("not a unit of length"));
    assert!(!out.exists());
    // The same design in units and in SI: the same bytes.
    assert_eq!(run_from(base("20mm", "30ms")).unwrap(), 0);
    let with_units = std::fs::read(&out).unwrap();
    assert_eq!(run_from(base("0.02", "0.03")).unwrap(), 0);
    assert_eq!(std::fs::read(&out).unwrap(), with_units);
}

/// `calibrate` applies the same overrides to the traces of its batch, before the checks
/// and the fit: without them the metadata-less retract run fails (named, exit 3), with a
/// pattern it is fitted as the retract run it is; the override is part of the batch's
/// settings (its hash, job.toml, the report's command), so a changed override refits.
#[test]
fn calibrate_and_report_take_the_same_overrides() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let traces = d.join("traces");
    std::fs::create_dir(&traces).unwrap();
    without_valve(Path::new("datasets/A/retract_u060.csv"), &traces);
    let out = d.join("out");
    let (t, o) = (s(&traces), s(&out));
    let base = ["calibrate", t, "--free", "c_eta", "--out", o, "--jobs", "1"];

    // Without the override: the trace is a failed row naming the valve.
    assert_eq!(accepted(&base), 3);
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(
        summary.contains("retract_nometa.csv") && summary.contains("valve = 1 (extend)"),
        "{summary}"
    );
    let sha = |p: &Path| {
        let b: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("batch.json")).unwrap()).unwrap();
        b["settings_sha256"].as_str().unwrap().to_string()
    };
    let before = sha(&out);

    // With a pattern: fitted as a retract run; the override is in the settings.
    let mut args = base.to_vec();
    args.extend(["--meta", "retract_*.csv:valve=-1", "--resume"]);
    assert_eq!(accepted(&args), 0);
    assert_ne!(
        sha(&out),
        before,
        "a changed override changes the settings' hash"
    );
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("groups/A/FIT.json")).unwrap())
            .unwrap();
    assert_eq!(fit["traces"][0]["source"], "retract_nometa.csv");
    let job = std::fs::read_to_string(out.join("job.toml")).unwrap();
    assert!(
        job.contains(r#"meta = ["retract_*.csv:valve=-1"]"#),
        "{job}"
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("--meta &#39;retract_*.csv:valve=-1&#39;")
            || html.contains("--meta 'retract_*.csv:valve=-1'"),
        "the report's command names the override"
    );

    // The written job file reproduces the batch, override included.
    let again = d.join("again");
    assert_eq!(
        accepted(&[
            "calibrate",
            t,
            "--out",
            s(&again),
            "--job",
            s(&out.join("job.toml")),
            "--jobs",
            "1"
        ]),
        0
    );
    assert_eq!(sha(&again), sha(&out));

    // `report` merges the stored batch: the same report, the same exit status.
    let merged = d.join("merged");
    assert_eq!(accepted(&["report", o, "--out", s(&merged)]), 0);
    assert_eq!(
        std::fs::read(merged.join("report.html")).unwrap(),
        std::fs::read(out.join("report.html")).unwrap()
    );

    // A bad value names its flag, before any work.
    let mut bad = base.to_vec();
    bad.extend(["--valve", "retract_*.csv:2"]);
    let e = run_from(std::iter::once("pneuhyd").chain(bad)).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(
        e.to_string().starts_with("--valve 'retract_*.csv:2'"),
        "{e}"
    );
}
