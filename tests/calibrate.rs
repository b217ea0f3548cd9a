//! `pneuhyd calibrate` and `pneuhyd report` end to end on small simulated batches: a batch
//! with broken inputs completes and reports each with its reason (exit 3); outputs do not
//! depend on --jobs, on --resume after an interruption, or on sharding + report; bad input
//! exits 2 and writes nothing.
//!
//! The fits are real: the traces are simulations with seeded white noise, so a group
//! simulated with the reference rig converges in a few iterations from the reference
//! start, while group C, simulated with ten times the damping and a much softer oil,
//! cannot converge within the `--max-iters 10` budget the broken-batch test gives every
//! group: a genuinely non-converging group.

use crate::common;

use common::tree;
use pneuhyd::law::Law;
use pneuhyd::params::Rig;
use pneuhyd::record::sim_trace;
use pneuhyd::simulate::{sample_times, simulate, SimOptions, Start};
use pneuhyd::trace::{format_trace, write_trace, Channel};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

/// Writes a short simulated trace (speed law, 0.4 s at 200 Hz) with the given metadata.
fn trace(path: &Path, rig: &Rig, u_p: f64, meta: &[(&str, &str)]) {
    let law = Law::Speed { u_p, t_a: 0.1 };
    let start = Start::new(0.02, 1);
    let res = simulate(
        rig,
        &law,
        start,
        &sample_times(0.4, 200.0),
        &SimOptions::default(),
    )
    .unwrap();
    let mut tr = sim_trace("sim", rig, &law, start, &res);
    // Measured-like: white noise of 5 µm and 500 Pa (a fixed-seed generator per trace, so
    // the batch is the same on every run).
    let mut seed = (u_p * 1e6) as u64 ^ 0x9e37_79b9_7f4a_7c15;
    let mut gauss = move || {
        let mut uni = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (uni(), uni());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    };
    for y in tr.position.iter_mut().skip(1) {
        *y += 5e-6 * gauss();
    }
    for c in [Channel::PH1, Channel::PH2, Channel::PP1, Channel::PP2] {
        if let Some(Some(col)) = tr.channel_slot_mut(c) {
            for p in col.iter_mut().flatten() {
                *p += 500.0 * gauss();
            }
        }
    }
    tr.velocity = None;
    for (k, v) in meta {
        tr.set_meta(*k, *v);
    }
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_trace(path, &tr).unwrap();
}

/// The batch of acceptance point 2 plus good groups around it.
fn batch(dir: &Path) {
    let reference = Rig::reference();
    let mut damped = reference;
    damped.c_eta = 3000.0;
    damped.e_oil = 2.0e8;
    trace(&dir.join("A/run1.csv"), &reference, 0.5, &[("rig", "A")]);
    trace(&dir.join("A/run2.csv"), &reference, 0.8, &[("rig", "A")]);
    trace(&dir.join("B/run1.csv"), &reference, 0.6, &[("rig", "B")]);
    trace(&dir.join("C/run1.csv"), &damped, 0.7, &[("rig", "C")]);
    trace(&dir.join("lone.csv"), &reference, 0.4, &[]);
    trace(&dir.join("E/run1.csv"), &reference, 0.3, &[("rig", "E")]);
    // Corrupt: a malformed value in rig A's third trace; A must still be fitted.
    std::fs::create_dir_all(dir.join("bad")).unwrap();
    std::fs::write(
        dir.join("bad/corrupt.csv"),
        "# rig = A\ntime_s,throttle_u,position_m\n0,0,0.02\n0.005,0.1,abc\n",
    )
    .unwrap();
    std::fs::write(dir.join("bad/empty.csv"), "").unwrap();
    // Backwards timestamp, a group (D) of its own with nothing readable.
    let mut text = String::new();
    let src = dir.join("A/run1.csv");
    let t = pneuhyd::trace::read_trace(&src, &Default::default()).unwrap();
    let mut t2 = t.clone();
    t2.set_meta("rig", "D");
    for line in format_trace(&t2).lines() {
        // Swap the times of two data rows by rewriting one row's time.
        if line.starts_with("0.05,") {
            text.push_str(&line.replacen("0.05,", "0.04,", 1));
        } else {
            text.push_str(line);
        }
        text.push('\n');
    }
    std::fs::write(dir.join("bad/backwards.csv"), text).unwrap();
}

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

fn calibrate(dir: &Path, out: &Path, extra: &[&str]) -> Run {
    let o = bin()
        .arg("calibrate")
        .arg(dir)
        .args(["--free", "c_eta,e_oil", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    Run {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

fn summary(out: &Path) -> Vec<BTreeMap<String, String>> {
    let mut rdr = csv::Reader::from_path(out.join("summary.csv")).unwrap();
    let header: Vec<String> = rdr.headers().unwrap().iter().map(String::from).collect();
    rdr.records()
        .map(|r| {
            header
                .iter()
                .cloned()
                .zip(r.unwrap().iter().map(String::from))
                .collect()
        })
        .collect()
}

fn setup() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    batch(&data);
    (tmp, data)
}

#[test]
fn broken_inputs_are_reported_and_the_batch_completes_with_exit_3() {
    let (tmp, data) = setup();
    let out = tmp.path().join("out");
    let r = calibrate(&data, &out, &["--jobs", "2", "--max-iters", "10"]);
    assert_eq!(r.code, 3, "{}\n{}", r.stdout, r.stderr);
    let rows = summary(&out);
    let by_file: BTreeMap<&str, &BTreeMap<String, String>> =
        rows.iter().map(|r| (r["file"].as_str(), r)).collect();
    let files: Vec<&str> = rows.iter().map(|r| r["file"].as_str()).collect();
    assert_eq!(
        files,
        [
            "A/run1.csv",
            "A/run2.csv",
            "B/run1.csv",
            "C/run1.csv",
            "E/run1.csv",
            "bad/backwards.csv",
            "bad/corrupt.csv",
            "bad/empty.csv",
            "lone.csv"
        ]
    );
    let status = |f: &str| by_file[f]["status"].as_str();
    let reason = |f: &str| by_file[f]["reason"].as_str();
    for f in [
        "A/run1.csv",
        "A/run2.csv",
        "B/run1.csv",
        "E/run1.csv",
        "lone.csv",
    ] {
        assert_eq!(status(f), "ok", "{f}: {:?}", by_file[f]);
        assert!(!by_file[f]["c_eta"].is_empty() && !by_file[f]["rmse_position_m"].is_empty());
    }
    // The corrupt file is in rig A's group but takes no part in its fit.
    assert_eq!(by_file["bad/corrupt.csv"]["group"], "A");
    assert_eq!(by_file["bad/corrupt.csv"]["rig"], "A");
    assert_eq!(status("bad/corrupt.csv"), "failed");
    assert!(
        reason("bad/corrupt.csv").contains("bad/corrupt.csv:4")
            && reason("bad/corrupt.csv").contains("position_m"),
        "{}",
        reason("bad/corrupt.csv")
    );
    assert!(by_file["bad/corrupt.csv"]["c_eta"].is_empty());
    assert_eq!(status("bad/empty.csv"), "failed");
    assert!(
        reason("bad/empty.csv").contains("no header row"),
        "{}",
        reason("bad/empty.csv")
    );
    assert_eq!(status("bad/backwards.csv"), "failed");
    assert_eq!(by_file["bad/backwards.csv"]["group"], "D");
    assert!(
        reason("bad/backwards.csv").contains("strictly increase"),
        "{}",
        reason("bad/backwards.csv")
    );
    assert_eq!(status("C/run1.csv"), "not-converged");
    assert!(
        reason("C/run1.csv").contains("did not converge"),
        "{}",
        reason("C/run1.csv")
    );
    // Rig C stopped far from its damping: its residuals are far above the noise.
    assert!(
        by_file["C/run1.csv"]["warnings"].contains("not fitted to the noise"),
        "{}",
        by_file["C/run1.csv"]["warnings"]
    );
    assert!(!by_file["A/run1.csv"]["warnings"].contains("does not explain"));
    // Per group outputs: FIT.json where a fit ran, none where nothing was readable.
    assert!(out.join("groups/A/FIT.json").is_file());
    assert!(out.join("groups/C/FIT.json").is_file());
    assert!(!out.join("groups/D/FIT.json").exists());
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("groups/A/FIT.json")).unwrap())
            .unwrap();
    assert!(fit["params"]["c_eta"]["ci95"].is_array() && fit["converged"] == true);
    assert!(fit["correlation"]["matrix"].is_array() && fit["rmse_position_m"].is_number());
    // The report says the same things in words, and is self-contained.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    for needle in [
        "bad/corrupt.csv",
        "no header row",
        "strictly increase",
        "did not converge",
        "<svg",
    ] {
        assert!(html.contains(needle), "report lacks {needle}");
    }
    for banned in ["http://", "https://", "src=", "url(", "@import"] {
        assert!(!html.contains(banned), "report contains {banned}");
    }
    assert!(r.stdout.contains("group C: not-converged"), "{}", r.stdout);
    assert!(r.stdout.contains("exit status 3"), "{}", r.stdout);
}

#[test]
fn outputs_do_not_depend_on_the_number_of_jobs() {
    let (tmp, data) = setup();
    let (o1, o2) = (tmp.path().join("o1"), tmp.path().join("o2"));
    assert_eq!(calibrate(&data, &o1, &["--jobs", "1"]).code, 3);
    assert_eq!(calibrate(&data, &o2, &["--jobs", "2"]).code, 3);
    let (t1, t2) = (tree(&o1), tree(&o2));
    assert_eq!(t1.keys().collect::<Vec<_>>(), t2.keys().collect::<Vec<_>>());
    for (k, v) in &t1 {
        assert!(v == &t2[k], "{k} differs between --jobs 1 and --jobs 2");
    }
    assert!(t1.contains_key("summary.csv") && t1.contains_key("report.html"));
}

#[test]
fn resume_after_an_interruption_gives_the_same_bytes_and_skips_unchanged_groups() {
    let (tmp, data) = setup();
    let out = tmp.path().join("out");
    assert_eq!(calibrate(&data, &out, &[]).code, 3);
    let full = tree(&out);
    // Interrupted while group A was being written, before the batch-wide outputs.
    for f in [
        "groups/A/inputs.json",
        "groups/A/result.json",
        "summary.csv",
        "report.html",
    ] {
        std::fs::remove_file(out.join(f)).unwrap();
    }
    let r = calibrate(&data, &out, &["--resume"]);
    assert_eq!(r.code, 3, "{}", r.stderr);
    assert!(r.stdout.contains("group A: ok"), "{}", r.stdout);
    assert!(
        r.stdout
            .contains("group B: skipped, inputs and settings unchanged"),
        "{}",
        r.stdout
    );
    assert!(
        r.stdout.contains("resume: 6 groups skipped"),
        "{}",
        r.stdout
    );
    assert_eq!(
        tree(&out),
        full,
        "resumed outputs differ from the uninterrupted run"
    );
    // A changed input refits only its own group.
    let p = data.join("E/run1.csv");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        text.replacen("# rig = E", "# rig = E\n# note = edited", 1),
    )
    .unwrap();
    let r = calibrate(&data, &out, &["--resume"]);
    assert!(r.stdout.contains("group E: ok"), "{}", r.stdout);
    assert!(
        r.stdout.contains("resume: 6 groups skipped"),
        "{}",
        r.stdout
    );
    // Other settings refit everything.
    let r = calibrate(&data, &out, &["--resume", "--max-iters", "7"]);
    assert!(
        r.stdout.contains("resume: 0 groups skipped"),
        "{}",
        r.stdout
    );
}

#[test]
fn shards_merged_by_report_equal_the_unsharded_run() {
    let (tmp, data) = setup();
    let whole = tmp.path().join("whole");
    let (s1, s2) = (tmp.path().join("s1"), tmp.path().join("s2"));
    assert_eq!(calibrate(&data, &whole, &[]).code, 3);
    let r1 = calibrate(&data, &s1, &["--shard", "1/2"]);
    let r2 = calibrate(&data, &s2, &["--shard", "2/2"]);
    assert!(r1.code == 0 || r1.code == 3, "{}", r1.stderr);
    assert!(r2.code == 0 || r2.code == 3, "{}", r2.stderr);
    // Both shards hold groups, and together all of them once.
    let groups = |d: &Path| -> Vec<String> {
        std::fs::read_dir(d.join("groups"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect()
    };
    let (g1, g2) = (groups(&s1), groups(&s2));
    assert!(!g1.is_empty() && !g2.is_empty(), "{g1:?} {g2:?}");
    assert_eq!(g1.len() + g2.len(), groups(&whole).len());
    // A shard's own report says it is partial.
    let part = std::fs::read_to_string(s1.join("report.html")).unwrap();
    assert!(part.contains("one shard"));
    // One shard alone does not merge.
    let o = bin().arg("report").arg(&s1).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing"));
    let merged = tmp.path().join("merged");
    let o = bin()
        .arg("report")
        .arg(&s1)
        .arg(&s2)
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in ["summary.csv", "report.html"] {
        assert!(
            std::fs::read(merged.join(f)).unwrap() == std::fs::read(whole.join(f)).unwrap(),
            "merged {f} differs from the unsharded run"
        );
    }
    // Group outputs are the same files as well.
    let w = tree(&whole.join("groups"));
    let mut both = tree(&s1.join("groups"));
    both.extend(tree(&s2.join("groups")));
    assert!(
        w == both,
        "group outputs of the shards differ from the unsharded run"
    );
}

#[test]
fn bad_input_exits_2_with_one_line_and_writes_nothing() {
    let (tmp, data) = setup();
    let empty = tmp.path().join("nothing");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), "x").unwrap();
    let cases: Vec<(PathBuf, Vec<&str>, &str)> = vec![
        (tmp.path().join("missing"), vec![], "no such directory"),
        (data.clone(), vec!["--shard", "3/2"], "--shard"),
        (data.clone(), vec!["--shard", "x"], "--shard"),
        (
            data.clone(),
            vec!["--free", "c_etta"],
            "did you mean 'c_eta'",
        ),
        (data.clone(), vec!["--jobs", "0"], "--jobs"),
        (data.clone(), vec!["--bound", "c_eta=5:1"], "--bound"),
        (data.clone(), vec!["--bound", "e_oil=1:2"], "not in --free"),
        (data.clone(), vec!["--set", "c_eta=-1"], "c_eta"),
        (empty.clone(), vec![], "no *.csv"),
    ];
    for (i, (dir, extra, needle)) in cases.into_iter().enumerate() {
        let out = tmp.path().join(format!("out{i}"));
        let mut args = extra.clone();
        // --free given last wins in clap, so the bad-name case passes its own.
        if !extra.contains(&"--free") {
            args.extend(["--free", "c_eta"]);
        }
        let o = bin()
            .arg("calibrate")
            .arg(&dir)
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    let o = bin().arg("report").arg(tmp.path()).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("batch.json"));
}

#[test]
fn a_clean_batch_exits_0() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data");
    trace(
        &data.join("r1.csv"),
        &Rig::reference(),
        0.5,
        &[("rig", "X")],
    );
    trace(
        &data.join("r2.csv"),
        &Rig::reference(),
        0.9,
        &[("rig", "X")],
    );
    let out = data.join("fits"); // inside DIR: must not be searched on the second run
    let r = calibrate(&data, &out, &[]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    let r = calibrate(&data, &out, &["--resume"]);
    assert_eq!(r.code, 0, "{}\n{}", r.stdout, r.stderr);
    assert!(r.stdout.contains("2 traces in 1 groups"), "{}", r.stdout);
    let rows = summary(&out);
    assert_eq!(rows.len(), 2);
    assert!(rows
        .iter()
        .all(|r| r["status"] == "ok" && r["group"] == "X"));
}
