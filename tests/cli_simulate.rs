//! The `simulate` and `bench` commands end to end: a good run writes a readable trace;
//! every kind of bad input exits 2 with one line naming the problem and leaves no file.

use std::path::{Path, PathBuf};
use std::process::Command;

const S2: &str = "[law]\nkind = \"positioning\"\nu_p = 0.75\nt_a = 0.1\nt_r = 1.0\nu_f = 0.1\nt_f = 1.2\ny_op = 0.13\ntol = 5e-5\nt_c = 0.03\n\n[run]\ny0 = 0.02\nvalve = 1\nt_end = 3.0\n";

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Runs `simulate` and returns (status, stderr, whether the output exists).
fn simulate(dir: &Path, exp: &Path, extra: &[&str]) -> (i32, String, bool) {
    let out = dir.join("out.csv");
    let _ = std::fs::remove_file(&out);
    let o = bin()
        .arg("simulate")
        .arg("--experiment")
        .arg(exp)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        out.exists(),
    )
}

#[test]
fn simulate_writes_the_trace_of_spec_4() {
    let dir = tempfile::tempdir().unwrap();
    let exp = write(dir.path(), "s2.toml", S2);
    let (code, err, exists) = simulate(dir.path(), &exp, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(exists);
    let tr = pneuhyd::trace::read_trace(&dir.path().join("out.csv"), &Default::default()).unwrap();
    assert_eq!(tr.len(), 3001);
    assert_eq!(tr.time[1000], 1.0);
    assert!((tr.position[1000] - 0.104581567).abs() < 1e-6);
    // Every channel, but the supply of a rig whose supply does not droop.
    for c in pneuhyd::trace::Channel::ALL {
        assert_eq!(tr.has(c), c != pneuhyd::trace::Channel::Supply, "{c}");
    }
    assert_eq!(tr.meta("law"), Some("positioning"));
    assert_eq!(tr.meta("valve"), Some("1"));
    assert_eq!(tr.meta("y0"), Some("0.02"));
    assert_eq!(tr.meta("rig.c_eta"), Some("300"));
    // Same input, same bytes.
    let first = std::fs::read(dir.path().join("out.csv")).unwrap();
    simulate(dir.path(), &exp, &[]);
    assert_eq!(first, std::fs::read(dir.path().join("out.csv")).unwrap());
}

/// One line on stdout saying what was written, where the rod ended and
/// when the sensor stop fired, with the numbers of the trace itself.
#[test]
fn simulate_prints_a_one_line_summary() {
    let dir = tempfile::tempdir().unwrap();
    let exp = write(dir.path(), "s2.toml", S2);
    let out = dir.path().join("s2.csv");
    let o = bin()
        .args(["simulate", "--experiment"])
        .arg(&exp)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8(o.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "{text}");
    let tr = pneuhyd::trace::read_trace(&out, &Default::default()).unwrap();
    let y_mm = tr.position.last().unwrap() * 1e3;
    assert!(
        text.starts_with(&format!(
            "{}: 3001 samples over 0 .. 3 s; final position ",
            out.display()
        )),
        "{text}"
    );
    // The final position to a µm, and the stop of a positioning run between its
    // approach and the end of the run.
    let shown: f64 = text
        .split("final position ")
        .nth(1)
        .unwrap()
        .split(" mm")
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((shown - y_mm).abs() < 1e-3, "{text}");
    let stop: f64 = text
        .split("sensor stop at t = ")
        .nth(1)
        .unwrap()
        .trim_end()
        .trim_end_matches(" s")
        .parse()
        .unwrap();
    assert!(stop > 0.1 && stop < 3.0, "{text}");
    // The sensor stop fires at y_op = 130 mm on the way up; the throttle closes within
    // t_c, so the rod comes to rest a little beyond it.
    assert!(y_mm > 130.0 && y_mm < 131.0, "{text}");
}

#[test]
fn bad_inputs_exit_2_with_one_line_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    write(
        d,
        "backwards.csv",
        "time_s,throttle_u\n0,0\n0.5,0.5\n0.4,0.6\n",
    );
    let profile_backwards =
        "[law]\nkind = \"profile\"\nprofile = \"backwards.csv\"\n[run]\ny0 = 0.02\nt_end = 1\n";
    let profile_missing =
        "[law]\nkind = \"profile\"\nprofile = \"nowhere.csv\"\n[run]\ny0 = 0.02\nt_end = 1\n";
    let cases: Vec<(&str, String, Vec<&str>, &str)> = vec![
        (
            "malformed",
            "[law\nkind = 1".into(),
            vec![],
            "malformed TOML",
        ),
        (
            "ta_gt_tr",
            S2.replace("t_r = 1.0", "t_r = 0.05"),
            vec![],
            "t_a <= t_r",
        ),
        (
            "u_out",
            S2.replace("u_p = 0.75", "u_p = 1.5"),
            vec![],
            "'u_p' = 1.5 must lie in [0, 1]",
        ),
        (
            "y0_out",
            S2.replace("y0 = 0.02", "y0 = 0.7"),
            vec![],
            "'y0' = 0.7 lies outside the stroke",
        ),
        (
            "unknown_key",
            S2.replace("tol =", "toll ="),
            vec![],
            "unknown key 'toll'",
        ),
        (
            "unknown_param",
            S2.to_string(),
            vec!["--set", "c_etta=10"],
            "unknown parameter 'c_etta' (did you mean 'c_eta'?)",
        ),
        (
            "invalid_param",
            S2.to_string(),
            vec!["--set", "v_h0=-1"],
            "parameter 'v_h0' = -1: must be > 0",
        ),
        (
            "not_number",
            S2.to_string(),
            vec!["--set", "e_oil=lots"],
            "'lots' is not a number",
        ),
        (
            "profile_missing",
            profile_missing.into(),
            vec![],
            "nowhere.csv: cannot read profile file",
        ),
        (
            "profile_backwards",
            profile_backwards.into(),
            vec![],
            "backwards.csv:4: column 'time_s': time 0.4 goes backwards",
        ),
        (
            "valve",
            S2.replace("valve = 1", "valve = 2"),
            vec![],
            "'valve' = 2 must be 1 (extend) or -1 (retract)",
        ),
        (
            "chambers",
            S2.replace("valve = 1", "valve = 1\nchambers = \"switched\""),
            vec![],
            "run: 'chambers' = \"switched\" is not a start of the chambers",
        ),
    ];
    for (name, text, extra, want) in cases {
        let exp = write(d, &format!("{name}.toml"), &text);
        let (code, err, exists) = simulate(d, &exp, &extra);
        assert_eq!(code, 2, "{name}: exit {code}, stderr {err}");
        assert!(err.contains(want), "{name}: stderr {err:?} lacks {want:?}");
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{name}: more than one line: {err}"
        );
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(!exists, "{name}: output file left behind");
    }
    // A rig file that is not TOML, and one with an unknown name.
    let exp = write(d, "ok.toml", S2);
    let rig = write(d, "rig.toml", "c_eta = 300\nstrok = 0.4\n");
    let (code, err, _) = simulate(d, &exp, &["--rig", rig.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        err.contains("rig.toml")
            && err.contains("unknown parameter 'strok' (did you mean 'stroke'?)"),
        "{err}"
    );
    // The output folder does not exist: an error, not a panic.
    let o = bin()
        .args([
            "simulate",
            "--experiment",
            exp.to_str().unwrap(),
            "--out",
            "/nonexistent/dir/x.csv",
        ])
        .output()
        .unwrap();
    assert_ne!(o.status.code(), Some(0));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}

#[test]
fn profile_with_trigger_stops_the_load() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A replayed command: a knot every millisecond, ramp then hold.
    let mut prof = String::from("# y_trigger = 0.1\n# t_c = 0.02\ntime_s,throttle_u\n");
    for k in 0..=3000 {
        let t = k as f64 * 1e-3;
        prof += &format!("{t},{}\n", (t / 0.1).min(1.0) * 0.6);
    }
    write(d, "prof.csv", &prof);
    let exp = write(
        d,
        "p.toml",
        "[law]\nkind = \"profile\"\nprofile = \"prof.csv\"\n[run]\ny0 = 0.02\nt_end = 3\n",
    );
    let (code, err, _) = simulate(d, &exp, &["--verbose"]);
    assert_eq!(code, 0, "{err}");
    let tr = pneuhyd::trace::read_trace(&d.join("out.csv"), &Default::default()).unwrap();
    let y_end = *tr.position.last().unwrap();
    assert!(y_end > 0.1 && y_end < 0.101, "stopped at {y_end}");
    // The collinear knots were merged: few steps despite 3001 knots.
    let steps: usize = err.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(steps < 1000, "{steps} steps for a replayed profile: {err}");
}

#[test]
fn bench_json_has_every_scenario() {
    let o = bin()
        .args(["bench", "--json", "--repeat", "3"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let names: Vec<&str> = v["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["S1", "S2", "S2_60s"]);
    // S2_60s rests for 57 s after the lock: a handful of steps more than S2 (rest detection).
    let steps = |i: usize| v["scenarios"][i]["steps"].as_u64().unwrap();
    assert!(steps(2) > steps(1) && steps(2) < steps(1) + 30, "{v}");
    for s in v["scenarios"].as_array().unwrap() {
        assert!(
            s["median_us"].as_f64().unwrap() > 0.0
                && s["steps"].as_u64().unwrap() > 10
                && s["rhs"].as_u64().unwrap() > 60
        );
    }
}
