//! One set of metadata flags on every command that replays traces: the same retract run
//! without `# valve = -1` is refused by `fit`, `fit --validate`, `plan` and `check` alike
//! (exit 2, one line naming the file, the column and the valve), instead of being
//! replayed as an extend run, and each of them takes `--valve FILE:-1` or a pattern
//! (`--meta 'retract_*.csv:valve=-1'`) to say what the file does not.

use crate::cli::run_from;
use std::path::{Path, PathBuf};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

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
