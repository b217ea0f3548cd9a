//! Inputs checked as inputs (docs/limits.md, docs/formats.md "Checks before a fit"): a
//! constant pressure channel gets the range check of any channel; FIT.json's correlation
//! and residual variance must be possible numbers; `plan`'s candidate size and a joint
//! fit's Jacobian have budgets refused up front with the budget named; `--profile` names
//! are taken once; `check`'s `[design]` table is validated like `design`'s flags.

use crate::robust;

use robust::{run_in, Outcome};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Exit 2 with one error line containing each of `want`.
fn refused(o: &Outcome, want: &[&str]) {
    assert_eq!(o.code, 2, "{o:?}");
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{o:?}");
    for w in want {
        assert!(lines[0].contains(w), "expected '{w}' in {}", lines[0]);
    }
}

/// Dataset A's speed run with the column `column` set to `value` in every row.
fn with_constant(dir: &Path, name: &str, column: &str, value: &str) {
    let text = std::fs::read_to_string(repo("datasets/A/speed_u060.csv")).unwrap();
    let mut col = None;
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with('#') {
        } else if col.is_none() {
            col = line.split(',').position(|c| c == column);
        } else {
            let mut cells: Vec<&str> = line.split(',').collect();
            cells[col.unwrap()] = value;
            out += &cells.join(",");
            out.push('\n');
            continue;
        }
        out += line;
        out.push('\n');
    }
    std::fs::write(dir.join(name), out).unwrap();
}

#[test]
fn a_constant_pressure_outside_the_range_is_refused_like_any_other() {
    let d = tempfile::tempdir().unwrap();
    for (value, shown) in [("-5e5", "-500000 Pa"), ("1e12", "1e12 Pa")] {
        with_constant(d.path(), "t.csv", "p_h2_pa", value);
        let o = run_in(
            d.path(),
            &["fit", "t.csv", "--free", "c_eta", "--out", "f.json"],
            60,
        );
        refused(
            &o,
            &[
                "t.csv",
                "'p_h2_pa'",
                "is constant at",
                shown,
                "1 kPa .. 100 MPa",
            ],
        );
        assert!(!d.path().join("f.json").exists());
    }
}

/// An edit of a FIT.json's JSON.
type Edit = Box<dyn Fn(&mut serde_json::Value)>;

/// B's FIT.json (a real fit of the shipped batch) as JSON, edited by `f`.
fn fit_json(dir: &Path, f: impl Fn(&mut serde_json::Value)) -> PathBuf {
    let text = std::fs::read_to_string(repo("fits/groups/B/FIT.json")).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    f(&mut v);
    let p = dir.join("FIT.json");
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
    p
}

#[test]
fn plan_refuses_an_impossible_fit_and_candidates_beyond_its_budget_at_once() {
    let d = tempfile::tempdir().unwrap();
    let plan = |extra: &[&str]| {
        let mut a = vec!["plan", "--fit", "FIT.json", "--out", "NEXT.toml"];
        a.extend_from_slice(extra);
        let o = run_in(d.path(), &a, 60);
        assert!(!d.path().join("NEXT.toml").exists(), "{o:?}");
        o
    };
    let n = {
        fit_json(d.path(), |_| {});
        let text = std::fs::read_to_string(d.path().join("FIT.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["correlation"]["names"].as_array().unwrap().len()
    };
    assert!(n >= 2, "B's fit has correlated parameters");
    let cases: [(&str, Edit); 4] = [
        (
            "outside [-1, 1]",
            Box::new(|v| {
                v["correlation"]["matrix"][0][1] = 1.7.into();
                v["correlation"]["matrix"][1][0] = 1.7.into();
            }),
        ),
        (
            "symmetric",
            Box::new(|v| v["correlation"]["matrix"][0][1] = 0.123.into()),
        ),
        (
            "must be > 0",
            Box::new(|v| v["residual_variance"] = (-1.0).into()),
        ),
        (
            "a diagonal entry must be 1",
            Box::new(|v| v["correlation"]["matrix"][0][0] = 0.5.into()),
        ),
    ];
    for (why, edit) in cases {
        fit_json(d.path(), edit);
        refused(&plan(&[]), &["FIT.json", why]);
    }
    // Its own budget: refused before any simulation, with the budget named.
    fit_json(d.path(), |_| {});
    for flags in [
        &["--t-end", "1000"][..],
        &["--rate-hz", "100000", "--t-end", "10"][..],
    ] {
        let t0 = Instant::now();
        refused(
            &plan(flags),
            &["samples per candidate run", "100000", "docs/limits.md"],
        );
        assert!(
            t0.elapsed().as_secs_f64() < 5.0,
            "{flags:?}: refused up front"
        );
    }
}

#[test]
fn profile_names_are_taken_once_as_free_ones_are() {
    let d = tempfile::tempdir().unwrap();
    std::fs::copy(repo("datasets/A/speed_u060.csv"), d.path().join("t.csv")).unwrap();
    let names = vec!["c_eta"; 5000].join(",");
    let t0 = Instant::now();
    let o = run_in(
        d.path(),
        &[
            "fit",
            "t.csv",
            "--free",
            "c_eta",
            "--profile",
            &names,
            "--out",
            "f.json",
        ],
        120,
    );
    assert_eq!(o.code, 0, "{o:?}");
    let secs = t0.elapsed().as_secs_f64();
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.path().join("f.json")).unwrap()).unwrap();
    let profiles = v["profiles"].as_object().unwrap();
    assert_eq!(profiles.keys().collect::<Vec<_>>(), ["c_eta"], "{secs} s");
    assert!(secs < 30.0, "5000 repeats of one name took {secs} s");
}

/// A DESIGN.toml as `design` writes it ([run] and [design]), with `edit` applied to the
/// [design] lines.
fn design_toml(dir: &Path, run: &str, design: &str) -> PathBuf {
    let p = dir.join("D.toml");
    std::fs::write(
        &p,
        format!(
            "[law]\nkind = \"speed\"\nu_p = 0.6\nt_a = 0.1\n\n[run]\ny0 = 0.02\n{run}\nt_end = 2.0\n\
             rate_hz = 1000.0\n\n[design]\nfinal_error_m = 1e-6\nvalve = 1\n{design}\n"
        ),
    )
    .unwrap();
    p
}

#[test]
fn check_refuses_a_design_table_that_no_design_writes() {
    let d = tempfile::tempdir().unwrap();
    std::fs::copy(repo("datasets/A/speed_u060.csv"), d.path().join("t.csv")).unwrap();
    let check = || run_in(d.path(), &["check", "D.toml", "t.csv"], 60);
    // A valid table is compared (0 or 3 by the stop).
    design_toml(
        d.path(),
        "valve = 1",
        "y_op = 0.1\ntol = 5e-5\novershoot_m = 0.0",
    );
    let o = check();
    assert!(o.code == 0 || o.code == 3, "{o:?}");
    for (run, design, why) in [
        ("valve = 1", "y_op = 0.1\ntol = 1e308", "outside the stroke"),
        ("valve = 1", "y_op = 10.0\ntol = 5e-5", "outside the stroke"),
        (
            "valve = -1",
            "y_op = 0.1\ntol = 5e-5",
            "contradicts [run] valve = -1",
        ),
        (
            "valve = 1",
            "y_op = 0.1\ntol = 5e-5\novershoot_m = -0.001",
            "overshoot_m",
        ),
    ] {
        design_toml(d.path(), run, design);
        refused(&check(), &["D.toml", why]);
    }
}

/// `n` copies of the first `rows` data rows of dataset A's speed run, as rig `rig`.
fn short_traces(dir: &Path, rig: &str, n: usize, rows: usize) {
    let text = std::fs::read_to_string(repo("datasets/A/speed_u060.csv")).unwrap();
    let mut head = format!("# rig = {rig}\n");
    let mut data = 0;
    for line in text.lines() {
        if line.starts_with("# rig") {
            continue;
        }
        if !line.starts_with('#') && !line.starts_with("time_s") {
            data += 1;
            if data > rows {
                break;
            }
        }
        head += line;
        head.push('\n');
    }
    std::fs::create_dir_all(dir).unwrap();
    for k in 0..n {
        std::fs::write(dir.join(format!("{rig}_{k:04}.csv")), &head).unwrap();
    }
}

/// 1000 traces of 150 samples in one rig: refused up front with the Jacobian's budget
/// named, in `fit` and as that rig's rows in `calibrate`, whose other rig is fitted.
#[test]
fn a_joint_fit_of_many_short_traces_is_refused_up_front_with_its_budget() {
    let d = tempfile::tempdir().unwrap();
    let data = d.path().join("data");
    short_traces(&data.join("many"), "M", 1000, 150);
    short_traces(&data.join("one"), "S", 1, 400);
    let t0 = Instant::now();
    let o = run_in(
        d.path(),
        &["calibrate", "data", "--free", "c_eta", "--out", "out"],
        120,
    );
    let secs = t0.elapsed().as_secs_f64();
    assert_eq!(o.code, 3, "{o:?}");
    assert!(secs < 30.0, "calibrate took {secs} s");
    let mut rdr = csv::Reader::from_path(d.path().join("out/summary.csv")).unwrap();
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    let col = |k: &str| header.iter().position(|h| h == k).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    let many: Vec<&csv::StringRecord> = rows.iter().filter(|r| &r[col("group")] == "M").collect();
    assert_eq!(many.len(), 1000);
    assert!(many.iter().all(|r| &r[col("status")] == "failed"));
    let why = &many[0][col("reason")];
    assert!(why.contains("Jacobian") && why.contains("192 MB"), "{why}");
    let one = rows.iter().find(|r| &r[col("group")] == "S").unwrap();
    assert_ne!(&one[col("status")], "failed", "{one:?}");
    // `fit` on the same traces says the same before it starts.
    let files: Vec<String> = (0..1000)
        .map(|k| format!("data/many/M_{k:04}.csv"))
        .collect();
    let mut args: Vec<&str> = vec!["fit"];
    args.extend(files.iter().map(String::as_str));
    args.extend(["--free", "c_eta", "--out", "f.json"]);
    let t0 = Instant::now();
    let o = run_in(d.path(), &args, 60);
    refused(&o, &["Jacobian", "192 MB", "docs/limits.md"]);
    assert!(t0.elapsed().as_secs_f64() < 10.0);
}
