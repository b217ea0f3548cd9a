//! One test per defect D1–D13 of the fuzz campaign, on the reproducers found then (or
//! smaller ones). Each runs the release binary and checks the
//! robustness property of `tests/robust` (exit 0–3, one error line on failure, nothing
//! written on failure, no input modified, nothing left behind) plus what the defect was
//! about. The corpus of `tests/fuzz/corpus/` replays the same inputs through the fuzz
//! harnesses.

use crate::robust;

use robust::{run_checked, run_in, write_experiment, write_trace};
use std::path::Path;

fn sandbox() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

const PARKED: &str = "time_s,throttle_u,position_m\n0,0,0.5\n0.01,0,0.5\n0.02,0,0.5\n";

#[test]
fn d01_no_svd_panic_when_every_other_coordinate_is_on_a_bound() {
    let d = sandbox();
    std::fs::write(d.path().join("park.csv"), PARKED).unwrap();
    for free in ["c_eta", "m_r"] {
        let o = run_checked(
            d.path(),
            &["fit", "park.csv", "--free", free, "--out", "f.json"],
            &["f.json"],
            60,
        );
        assert_eq!(o.code, 0, "{}", o.stderr);
        std::fs::remove_file(d.path().join("f.json")).unwrap();
    }
    // Millisecond times under a time_s header: a 20 s "trace" of three samples.
    std::fs::write(
        d.path().join("ms.csv"),
        "time_s,throttle_u,position_m\n0,0,0.02\n10,0.5,0.02\n20,0.5,0.03\n",
    )
    .unwrap();
    run_checked(
        d.path(),
        &["fit", "ms.csv", "--free", "c_eta", "--out", "g.json"],
        &["g.json"],
        120,
    );
    // The shipped foreign export, its millisecond times mapped as seconds (which the
    // checks before a fit refuse, so skipped here: this is about the solver).
    let tsv = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/foreign_export.tsv");
    std::fs::copy(&tsv, d.path().join("foreign_export.tsv")).unwrap();
    let o = run_checked(
        d.path(),
        &[
            "fit",
            "foreign_export.tsv",
            "--free",
            "v_h0",
            "--map",
            "time=t:s,throttle=cmd,position=pos:mm",
            "--no-checks",
            "--out",
            "h.json",
            // Noise-free traces sit at the mismatch threshold; not what is tested here.
            "--fail-on",
            "not-converged",
        ],
        &["h.json"],
        120,
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
}

#[test]
fn d02_non_ascii_file_names_do_not_abort_the_batch() {
    let d = sandbox();
    let data = d.path().join("data");
    write_trace(&data, "A/run1.csv", "# rig = A\n");
    std::fs::write(data.join("笔记"), "notes").unwrap();
    std::fs::write(data.join("A/测量笔记.csv"), "# rig = A\n").unwrap();
    std::fs::write(data.join("A/x.笔记"), "notes").unwrap();
    let o = run_checked(
        d.path(),
        &["calibrate", "data", "--free", "c_eta", "--out", "out"],
        &["out"],
        120,
    );
    // The unreadable `测量笔记.csv` is an error row of rig A; the batch completes.
    assert_eq!(o.code, 3, "{}", o.stderr);
    let summary = std::fs::read_to_string(d.path().join("out/summary.csv")).unwrap();
    assert!(summary.contains("A/测量笔记.csv"), "{summary}");
    assert!(summary.contains("A/run1.csv"), "{summary}");
    assert!(!summary.contains("x.笔记"), "only *.csv files are traces");
}

#[test]
fn d03_a_typo_in_profile_metadata_is_an_error_naming_its_line() {
    let d = sandbox();
    std::fs::write(
        d.path().join("prof.csv"),
        "# y_trigger = 0.13O\n# t_c = 0.03\ntime_s,throttle_u\n0,0\n0.1,0.6\n",
    )
    .unwrap();
    std::fs::write(
        d.path().join("e.toml"),
        "[law]\nkind = \"profile\"\nprofile = \"prof.csv\"\n\n[run]\ny0 = 0.02\nt_end = 0.5\n",
    )
    .unwrap();
    let o = run_checked(
        d.path(),
        &["simulate", "--experiment", "e.toml", "--out", "t.csv"],
        &["t.csv"],
        60,
    );
    assert_eq!(o.code, 2);
    assert!(
        o.stderr
            .contains("prof.csv:1: metadata 'y_trigger' = '0.13O' is not a number"),
        "{}",
        o.stderr
    );
}

#[test]
fn d04_outputs_never_overwrite_their_inputs() {
    let d = sandbox();
    write_trace(d.path(), "T.csv", "");
    write_experiment(d.path(), "E.toml");
    std::os::unix::fs::symlink("T.csv", d.path().join("link.csv")).unwrap();
    for args in [
        &["fit", "T.csv", "--free", "c_eta", "--out", "T.csv"][..],
        &[
            "fit", "T.csv", "--free", "c_eta", "--out", "f.json", "--plot", "T.csv",
        ],
        &["fit", "T.csv", "--free", "c_eta", "--out", "link.csv"],
        &["fit", "T.csv", "--free", "c_eta", "--out", "./sub/../T.csv"],
        &[
            "fit", "T.csv", "--free", "c_eta", "--out", "f.json", "--plot", "f.json",
        ],
        &["simulate", "--experiment", "E.toml", "--out", "E.toml"],
        &[
            "synth",
            "--experiment",
            "E.toml",
            "--seed",
            "1",
            "--out",
            "E.toml",
        ],
        &[
            "simulate",
            "--experiment",
            "E.toml",
            "--rig",
            "T.csv",
            "--out",
            "T.csv",
        ],
    ] {
        std::fs::create_dir_all(d.path().join("sub")).unwrap();
        let o = run_checked(d.path(), args, &[], 60);
        assert_eq!(o.code, 2, "{args:?}: {}", o.stderr);
        assert!(o.stdout.is_empty(), "refused before the work: {}", o.stdout);
    }
}

#[test]
fn d05_an_unplugged_sensor_and_a_failed_fit_say_why_and_name_the_file() {
    let d = sandbox();
    let p = write_trace(d.path(), "z.csv", "");
    // Zero the p_h1 column (the fifth): an absolute pressure of 0 Pa everywhere.
    let text = std::fs::read_to_string(&p).unwrap();
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with('#') || line.starts_with("time_s") {
            out += line;
        } else {
            let mut f: Vec<&str> = line.split(',').collect();
            f[4] = "0";
            out += &f.join(",");
        }
        out.push('\n');
    }
    std::fs::write(&p, out).unwrap();
    let o = run_checked(
        d.path(),
        &["fit", "z.csv", "--free", "c_eta", "--out", "z.json"],
        &["z.json"],
        60,
    );
    assert_eq!(o.code, 2);
    assert!(
        o.stderr.contains("z.csv: channel 'p_h1' reads 0 Pa"),
        "{}",
        o.stderr
    );
}

#[test]
fn d06_sizes_from_the_user_are_bounded_with_a_message() {
    let d = sandbox();
    write_experiment(d.path(), "E.toml");
    std::fs::write(
        d.path().join("long.toml"),
        "[law]\nkind = \"speed\"\nu_p = 0.5\nt_a = 0.1\n\n[run]\ny0 = 0.02\nt_end = 2e4\n",
    )
    .unwrap();
    write_trace(d.path(), "T.csv", "");
    std::fs::create_dir(d.path().join("data")).unwrap();
    let cases: [(&[&str], &str); 6] = [
        (
            &[
                "design",
                "lead-table",
                "--t-c",
                "0.03",
                "--close-ramp",
                "1e9",
                "--out",
                "l.csv",
            ],
            "--close-ramp",
        ),
        (
            &[
                "design",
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
                "--out",
                "d.toml",
                "--monte-carlo",
                "18446744073709551615",
            ],
            "--monte-carlo 18446744073709551615: at most",
        ),
        (
            &["calibrate", "data", "--out", "out", "--jobs", "100000"],
            "--jobs 100000: at most",
        ),
        (
            &[
                "fit",
                "T.csv",
                "--free",
                "c_eta",
                "--out",
                "f.json",
                "--multistart",
                "1000000",
            ],
            "--multistart 1000000: at most",
        ),
        (
            &["simulate", "--experiment", "long.toml", "--out", "t.csv"],
            "samples",
        ),
        (
            &[
                "synth",
                "--experiment",
                "E.toml",
                "--seed",
                "1",
                "--rate",
                "1e9",
                "--out",
                "t.csv",
            ],
            "--rate",
        ),
    ];
    for (args, what) in cases {
        let o = run_checked(d.path(), args, &[], 30);
        assert_eq!(o.code, 2, "{args:?}: {}", o.stderr);
        assert!(o.stderr.contains(what), "{args:?}: {}", o.stderr);
    }
}

#[test]
fn d07_a_closed_or_full_stdout_keeps_the_exit_status_of_the_work() {
    let d = sandbox();
    write_trace(d.path(), "T.csv", "");
    let bin = robust::bin();
    for (redirect, warns) in [("| true", false), ("> /dev/full", true)] {
        let script = format!(
            "\"$0\" fit T.csv --free c_eta --out f.json --fail-on not-converged {redirect}; exit ${{PIPESTATUS[0]}}"
        );
        let o = std::process::Command::new("bash")
            .arg("-c")
            .arg(&script)
            .arg(&bin)
            .current_dir(d.path())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "{redirect}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert_eq!(
            stderr.contains("pneuhyd: warning: stdout"),
            warns,
            "{stderr}"
        );
        assert!(d.path().join("f.json").is_file());
        std::fs::remove_file(d.path().join("f.json")).unwrap();
    }
    // The status of a failed run survives a full stdout too.
    let o = std::process::Command::new("bash")
        .arg("-c")
        .arg("\"$0\" fit T.csv --free nope --out f.json > /dev/full")
        .arg(&bin)
        .current_dir(d.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn d07b_a_full_stderr_keeps_the_exit_status_of_the_work() {
    // `--verbose` writes its statistics to stderr, a bad flag writes its error there: with
    // stderr on a full device neither may panic (exit 101) or change the status.
    let d = sandbox();
    let exp = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/experiments/s1_speed.toml");
    let bin = robust::bin();
    for (args, code) in [
        (
            format!(
                "simulate --experiment {} --out t.csv --verbose",
                exp.display()
            ),
            0,
        ),
        ("simulate --experiment none.toml --out u.csv".to_string(), 2),
    ] {
        let o = std::process::Command::new("bash")
            .arg("-c")
            .arg(format!("\"$0\" {args} 2> /dev/full"))
            .arg(&bin)
            .current_dir(d.path())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(code), "{args}");
    }
    assert!(d.path().join("t.csv").is_file());
    assert!(!d.path().join("u.csv").exists());
}

/// A finished one-group batch in `d/out` (data in `d/data`).
fn small_batch(d: &Path) {
    write_trace(&d.join("data"), "A/run1.csv", "# rig = A\n");
    write_trace(&d.join("data"), "B/run1.csv", "# rig = B\n");
    let o = run_in(
        d,
        // Noise-free traces sit at the mismatch threshold; not what is tested here.
        &[
            "calibrate",
            "data",
            "--free",
            "c_eta",
            "--out",
            "out",
            "--fail-on",
            "not-converged",
        ],
        120,
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
}

#[test]
fn d08_report_survives_a_hand_edited_short_key() {
    let d = sandbox();
    small_batch(d.path());
    let p = d.path().join("out/groups/A/inputs.json");
    let text = std::fs::read_to_string(&p).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let key = v["key"].as_str().unwrap().to_string();
    for short in ["ab", "笔", ""] {
        std::fs::write(&p, text.replace(&key, short)).unwrap();
        let o = run_checked(
            d.path(),
            &[
                "report",
                "out",
                "--out",
                "merged",
                "--fail-on",
                "not-converged",
            ],
            &["merged"],
            60,
        );
        assert!(o.code == 0 || o.code == 2, "{}", o.stderr);
        let _ = std::fs::remove_dir_all(d.path().join("merged"));
    }
}

#[test]
fn d09_command_line_errors_are_one_line_naming_the_flag_and_help_is_unchanged() {
    let d = sandbox();
    for (args, flag) in [
        (&["fit", "--bogus"][..], "--bogus"),
        (
            &["calibrate", "x", "--out", "o", "--jobs", "many"],
            "--jobs",
        ),
        (&["fit", "T.csv", "--out", "f.json"], "--free"),
        (&["design", "--y0", "x"], "--y0"),
        (&["nosuchcommand"], "nosuchcommand"),
    ] {
        let o = run_checked(d.path(), args, &[], 10);
        assert_eq!(o.code, 2, "{args:?}");
        assert!(o.stderr.contains(flag), "{args:?}: {}", o.stderr);
        assert!(
            o.stderr.contains("--help"),
            "points to the help: {}",
            o.stderr
        );
    }
    let o = run_in(d.path(), &["fit", "--help"], 10);
    assert_eq!(o.code, 0);
    assert!(o.stdout.contains("--multistart") && o.stdout.lines().count() > 20);
    assert!(o.stderr.is_empty());
}

#[test]
fn d10_a_long_time_gap_and_a_fifo_are_refused_not_waited_for() {
    let d = sandbox();
    let p = write_trace(d.path(), "gap.csv", "");
    let text = std::fs::read_to_string(&p).unwrap();
    let mut out = String::new();
    let mut row = 0;
    for line in text.lines() {
        if line.starts_with('#') || line.starts_with("time_s") {
            out += line;
        } else {
            let (t, rest) = line.split_once(',').unwrap();
            let t: f64 = t.parse().unwrap();
            let t = if row >= 100 { t + 1000.0 } else { t };
            out += &format!("{t:?},{rest}");
            row += 1;
        }
        out.push('\n');
    }
    std::fs::write(&p, out).unwrap();
    let o = run_checked(
        d.path(),
        &["fit", "gap.csv", "--free", "c_eta", "--out", "f.json"],
        &["f.json"],
        30,
    );
    assert_eq!(o.code, 2);
    assert!(o.stderr.contains("a gap of"), "{}", o.stderr);
    let fifo = d.path().join("fifo.csv");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    for args in [
        &["fit", "fifo.csv", "--free", "c_eta", "--out", "f.json"][..],
        &["simulate", "--experiment", "fifo.csv", "--out", "t.csv"],
        &[
            "simulate",
            "--experiment",
            "x.toml",
            "--rig",
            "fifo.csv",
            "--out",
            "t.csv",
        ],
    ] {
        let o = run_checked(d.path(), args, &[], 20);
        assert_eq!(o.code, 2, "{args:?}: {}", o.stderr);
        assert!(o.stderr.contains("fifo.csv"), "{}", o.stderr);
    }
}

#[test]
fn d11_resume_rewrites_a_truncated_fit_json_and_drops_a_removed_rig() {
    let d = sandbox();
    small_batch(d.path());
    let fit = d.path().join("out/groups/B/FIT.json");
    let good = std::fs::read(&fit).unwrap();
    std::fs::write(&fit, &good[..good.len() / 2]).unwrap();
    let args = [
        "calibrate",
        "data",
        "--free",
        "c_eta",
        "--out",
        "out",
        "--resume",
        "--fail-on",
        "not-converged",
    ];
    let o = run_in(d.path(), &args, 120);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(o.stdout.contains("group A: skipped"), "{}", o.stdout);
    assert!(!o.stdout.contains("group B: skipped"), "{}", o.stdout);
    assert_eq!(
        std::fs::read(&fit).unwrap(),
        good,
        "FIT.json rewritten whole"
    );
    // Rig B removed from DIR: its group directory goes too.
    std::fs::remove_dir_all(d.path().join("data/B")).unwrap();
    let o = run_in(d.path(), &args, 120);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert!(!d.path().join("out/groups/B").exists());
    assert!(d.path().join("out/groups/A/FIT.json").is_file());
    let summary = std::fs::read_to_string(d.path().join("out/summary.csv")).unwrap();
    assert!(!summary.contains("B/run1.csv"));
}

#[test]
fn d12_inputs_are_never_silently_dropped_doubled_or_confused() {
    use std::os::unix::ffi::OsStrExt;
    let d = sandbox();
    let data = d.path().join("data");
    write_trace(&data, "A/run1.csv", "# rig = A\n");
    // OUTDIR inside DIR would hide rig A's traces: refused, nothing written.
    let o = run_checked(
        d.path(),
        &["calibrate", "data", "--free", "c_eta", "--out", "data/A"],
        &[],
        60,
    );
    assert_eq!(o.code, 2);
    assert!(
        o.stderr.contains("inside the input directory"),
        "{}",
        o.stderr
    );
    // One trace given twice to fit: refused (it would count twice).
    std::os::unix::fs::symlink("A/run1.csv", data.join("twin.csv")).unwrap();
    let o = run_checked(
        &data,
        &[
            "fit",
            "A/run1.csv",
            "twin.csv",
            "--free",
            "c_eta",
            "--out",
            "f.json",
        ],
        &[],
        60,
    );
    assert_eq!(o.code, 2);
    assert!(
        o.stderr.contains("the same file as A/run1.csv"),
        "{}",
        o.stderr
    );
    // In a batch, the link is an error row that names the file it repeats.
    let src = std::fs::read(data.join("A/run1.csv")).unwrap();
    std::fs::write(data.join(std::ffi::OsStr::from_bytes(b"a\xff.csv")), &src).unwrap();
    std::fs::write(
        data.join(std::ffi::OsStr::from_bytes(b"a\xfe.csv")),
        b"time_s\n",
    )
    .unwrap();
    let o = run_checked(
        d.path(),
        &["calibrate", "data", "--free", "c_eta", "--out", "out"],
        &["out"],
        120,
    );
    assert_eq!(o.code, 3, "{}", o.stderr);
    let summary = std::fs::read_to_string(d.path().join("out/summary.csv")).unwrap();
    assert!(
        summary.contains("twin.csv: the same file as A/run1.csv"),
        "{summary}"
    );
    assert!(
        summary.contains("a\\xff.csv") && summary.contains("a\\xfe.csv"),
        "{summary}"
    );
    assert!(!summary.contains('\u{fffd}'), "{summary}");
}

#[test]
fn d13_one_exit_status_table_and_output_failures_before_the_work() {
    let d = sandbox();
    write_experiment(d.path(), "E.toml");
    write_trace(d.path(), "T.csv", "");
    // A rig that cannot hold its load at t = 0: bad input (2) for simulate and fit alike.
    for args in [
        &[
            "simulate",
            "--experiment",
            "E.toml",
            "--set",
            "p_hc=1e5",
            "--out",
            "t.csv",
        ][..],
        &[
            "fit", "T.csv", "--free", "c_eta", "--set", "p_hc=1e5", "--out", "f.json",
        ],
    ] {
        let o = run_checked(d.path(), args, &[], 60);
        assert_eq!(o.code, 2, "{args:?}: {}", o.stderr);
        assert!(o.stderr.contains("precharge"), "{}", o.stderr);
    }
    // An output that cannot be written: 2, and found before the work (no summary line).
    let long = format!("{}.json", "x".repeat(260));
    for out in ["missing/dir/f.json", long.as_str()] {
        let o = run_checked(
            d.path(),
            &["fit", "T.csv", "--free", "c_eta", "--out", out],
            &[],
            60,
        );
        assert_eq!(o.code, 2, "{out}: {}", o.stderr);
        assert!(o.stdout.is_empty(), "{}", o.stdout);
    }
    // A name just under the limit works (the temporary file's name stays short).
    let ok = format!("{}.json", "y".repeat(250));
    let o = run_checked(
        d.path(),
        &[
            "fit",
            "T.csv",
            "--free",
            "c_eta",
            "--out",
            &ok,
            "--fail-on",
            "not-converged",
        ],
        &[&ok],
        60,
    );
    assert_eq!(o.code, 0, "{}", o.stderr);
    // The table is written down in one place and the code uses it.
    let doc =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/exit-status.md"))
            .unwrap();
    use pneuhyd::error::exit;
    for (code, words) in [
        (exit::OK, "the work was done"),
        (exit::PHYSICS, "the physics failed at run time"),
        (
            exit::BAD_INPUT,
            "bad input or an output that cannot be written",
        ),
        (exit::BATCH_PROBLEMS, "a batch"),
    ] {
        assert!(doc.contains(&format!("| {code} | {words}")), "{code}");
    }
    // Cavitation during the run (a heavy load braked hard on a low precharge) is the
    // physics failing at run time: exit 1, with the time and the cause.
    std::fs::write(
        d.path().join("stop.toml"),
        "[law]\nkind = \"positioning\"\nu_p = 1.0\nt_a = 0.05\nt_r = 1.0\nu_f = 1.0\n\
         t_f = 1.2\ny_op = 0.2\ntol = 5e-5\nt_c = 0.0\n\n[run]\ny0 = 0.02\nt_end = 2.5\n",
    )
    .unwrap();
    let o = run_checked(
        d.path(),
        &[
            "simulate",
            "--experiment",
            "stop.toml",
            "--set",
            "p_hc=3e5",
            "--set",
            "m_r=50",
            "--out",
            "c.csv",
        ],
        &[],
        60,
    );
    assert_eq!(o.code, exit::PHYSICS, "{}", o.stderr);
    assert!(o.stderr.contains("cavitate"), "{}", o.stderr);
}
