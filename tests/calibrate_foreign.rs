//! Batches as labs store them (docs/formats.md):
//! - a folder per rig of `.tsv` exports with a preamble, foreign column names and decimal
//!   commas calibrates with `--group-by folder --pattern '*.tsv' --map ... --skip-lines
//!   ... --decimal-comma` into one joint fit per folder, equal to the CSV batch;
//! - `--job JOB.toml` reproduces the flag-driven run byte for byte, flags override it,
//!   and the job every run writes (`OUTDIR/job.toml`) reruns it;
//! - bad TDMS, MDF4 and MAT files exit 2 with one line naming file and channel, and in a
//!   batch they are flagged while the rest completes (exit 3).

use crate::cli::s;
use crate::common;

use common::{make_trace, runs, tree, Rng};
use pneuhyd::params::Rig;
use pneuhyd::trace::{format_trace, write_trace};
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

fn run(args: &[&str]) -> (i32, String, String) {
    let o = bin().args(args).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

const TSV_MAP: &str = "time=Zeit,throttle=Ventil,position=Weg,p_h1=PH1,p_h2=PH2,p_p1=PP1,p_p2=PP2";
const FREE: &str = "c_eta,e_oil";

/// Two rigs, two short runs each: `csv/<rig>/runN.csv` with `# rig` metadata, and the
/// same samples as a logger exports them, `tsv/<rig>/runN.tsv`: a three-line preamble,
/// no metadata, German column names, tabs and decimal commas.
fn batches(root: &Path) -> (PathBuf, PathBuf) {
    let (csv, tsv) = (root.join("csv"), root.join("tsv"));
    let mut rng = Rng(1313);
    for (rig_name, rig) in [("A", Rig::reference()), ("B", common::truth())] {
        for (k, r) in runs().iter().take(2).enumerate() {
            let mut t = make_trace(&rig, r, 0.6, &mut rng, true);
            t.set_meta("rig", rig_name);
            let p = csv.join(rig_name).join(format!("run{}.csv", k + 1));
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            write_trace(&p, &t).unwrap();
            let text = format_trace(&t);
            let mut out =
                String::from("DAQ-Logger 3.2 export\r\nDate: 15.12.2026\r\nChannels: 7\r\n");
            out.push_str("Zeit\tVentil\tWeg\tPH1\tPH2\tPP1\tPP2\r\n");
            for line in text.lines().filter(|l| !l.starts_with('#')).skip(1) {
                out.push_str(&line.replace(',', "\t").replace('.', ","));
                out.push_str("\r\n");
            }
            let q = tsv.join(rig_name).join(format!("run{}.tsv", k + 1));
            std::fs::create_dir_all(q.parent().unwrap()).unwrap();
            std::fs::write(q, out).unwrap();
        }
    }
    (csv, tsv)
}

fn tsv_flags() -> Vec<&'static str> {
    vec![
        "--free",
        FREE,
        "--group-by",
        "folder",
        "--pattern",
        "*.tsv",
        "--map",
        TSV_MAP,
        "--skip-lines",
        "3",
        "--decimal-comma",
        "--jobs",
        "2",
    ]
}

fn fit_json(out: &Path, group: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("groups").join(group).join("FIT.json"))
        .unwrap_or_else(|e| panic!("{group}: {e}"));
    serde_json::from_str(&text).unwrap()
}

#[test]
fn a_folder_per_rig_of_tsv_exports_fits_like_the_csv_batch() {
    let tmp = tempfile::tempdir().unwrap();
    let (csv, tsv) = batches(tmp.path());
    let (out_csv, out_tsv) = (tmp.path().join("out_csv"), tmp.path().join("out_tsv"));
    let (code, _, err) = run(&["calibrate", s(&csv), "--free", FREE, "--out", s(&out_csv)]);
    assert_eq!(code, 0, "{err}");
    // As a new user tried it: the .tsv files are not found without --pattern.
    let (code, _, err) = run(&["calibrate", s(&tsv), "--free", FREE, "--out", s(&out_tsv)]);
    assert_eq!(code, 2);
    assert!(
        err.contains("no *.csv") && err.contains("--pattern"),
        "{err}"
    );
    assert!(!out_tsv.exists());
    let mut args = vec!["calibrate", s(&tsv), "--out", s(&out_tsv)];
    args.extend(tsv_flags());
    let (code, stdout, err) = run(&args);
    assert_eq!(code, 0, "{stdout}\n{err}");
    // One joint fit per folder, two traces each, equal to the CSV batch's: the same
    // samples, so the same estimates, intervals and correlations to the bit.
    for g in ["A", "B"] {
        let (a, b) = (fit_json(&out_csv, g), fit_json(&out_tsv, g));
        for key in ["params", "correlation", "rmse_position_m", "converged"] {
            assert_eq!(a[key], b[key], "group {g}: {key}");
        }
        assert_eq!(b["traces"].as_array().unwrap().len(), 2, "group {g}");
    }
    let groups: Vec<String> = std::fs::read_dir(out_tsv.join("groups"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(groups.len(), 2, "{groups:?}");
    // The report's command line reproduces the input options.
    let html = std::fs::read_to_string(out_tsv.join("report.html")).unwrap();
    for f in [
        "--group-by folder",
        "--pattern ",
        "*.tsv",
        "--skip-lines 3",
        "--decimal-comma",
    ] {
        assert!(html.contains(f), "report lacks {f}");
    }
}

#[test]
fn a_job_file_reproduces_the_flag_driven_run_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, tsv) = batches(tmp.path());
    let flags = tmp.path().join("flags");
    let mut args = vec!["calibrate", s(&tsv), "--out", s(&flags)];
    args.extend(tsv_flags());
    let (code, _, err) = run(&args);
    assert_eq!(code, 0, "{err}");

    // The lab's weekly job: paths relative to the job file.
    let job = tmp.path().join("weekly.toml");
    std::fs::write(
        &job,
        format!(
            "dir = \"tsv\"\nout = \"job\"\nfree = [\"c_eta\", \"e_oil\"]\nmap = \"{TSV_MAP}\"\njobs = 1\n\
             [input]\npatterns = [\"*.tsv\"]\ngroup_by = \"folder\"\n\
             [input.dialect]\nskip_lines = 3\ndecimal_comma = true\n"
        ),
    )
    .unwrap();
    let (code, _, err) = run(&["calibrate", "--job", s(&job)]);
    assert_eq!(code, 0, "{err}");
    let (a, b) = (tree(&flags), tree(&tmp.path().join("job")));
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (k, v) in &a {
        assert!(
            *v == b[k],
            "{k} differs between the flag-driven and the job run"
        );
    }
    assert!(a.contains_key("job.toml"));

    // The job every run writes reruns it, byte for byte.
    let rerun = tmp.path().join("rerun");
    let recorded = flags.join("job.toml");
    let (code, _, err) = run(&[
        "calibrate",
        s(&tsv),
        "--out",
        s(&rerun),
        "--job",
        s(&recorded),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        tree(&rerun) == a,
        "rerunning OUTDIR/job.toml changed the outputs"
    );

    // Flags override the file.
    let over = tmp.path().join("over");
    let (code, _, err) = run(&[
        "calibrate",
        "--job",
        s(&job),
        "--out",
        s(&over),
        "--free",
        "c_eta",
    ]);
    assert_eq!(code, 0, "{err}");
    let batch: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(over.join("batch.json")).unwrap()).unwrap();
    assert_eq!(batch["settings"]["free"], serde_json::json!(["c_eta"]));
    assert_eq!(batch["settings"]["input"]["group_by"], "folder");

    // A misspelt key is an error naming the file and the key, and nothing is written.
    std::fs::write(
        &job,
        "dir = \"tsv\"\nout = \"bad\"\nfree = [\"c_eta\"]\ngroupby = \"folder\"\n",
    )
    .unwrap();
    let (code, _, err) = run(&["calibrate", "--job", s(&job)]);
    assert_eq!(code, 2);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("weekly.toml") && err.contains("groupby"),
        "{err}"
    );
    assert!(!tmp.path().join("bad").exists());
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/formats")
        .join(name)
}

/// Each format's bad file: one line on stderr naming file and channel, exit 2, nothing
/// written; in a batch with a good file of the format it is flagged, the rest is fitted
/// and the batch exits 3.
#[test]
fn bad_files_exit_2_alone_and_are_flagged_in_a_batch() {
    let cases = [
        (
            "twin_waveform.tdms",
            "bad_truncated.tdms",
            "position=Rig T/Position:mm,throttle=Rig T/Command,p_h1=Rig T/P_H1:bar",
            "channel 'Rig T/Position'",
        ),
        (
            "twin.mf4",
            "bad_missing_channel.mf4",
            "position=slow/pos,throttle=cmd,p_h1=P_H1",
            "channel 'position'",
        ),
        (
            "twin_struct.mat",
            "bad_string.mat",
            "time=run/t,position=run/pos_mm:mm,throttle=run/u,p_h1=run/p_h1:bar",
            "channel 'position' ('run/pos_mm')",
        ),
    ];
    let tmp = tempfile::tempdir().unwrap();
    for (good, bad, map, channel) in cases {
        let out = tmp.path().join(format!("{bad}.json"));
        let (code, _, err) = run(&[
            "fit",
            s(&fixture(bad)),
            "--free",
            FREE,
            "--map",
            map,
            "--out",
            s(&out),
        ]);
        assert_eq!(code, 2, "{bad}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{bad}: {err}");
        assert!(err.contains(bad) && err.contains(channel), "{bad}: {err}");
        assert!(!out.exists());

        let dir = tmp.path().join(format!("batch_{bad}"));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(fixture(good), dir.join(good)).unwrap();
        std::fs::copy(fixture(bad), dir.join(bad)).unwrap();
        let out = tmp.path().join(format!("out_{bad}"));
        let (code, stdout, err) = run(&[
            "calibrate",
            s(&dir),
            "--free",
            FREE,
            "--map",
            map,
            "--out",
            s(&out),
        ]);
        assert_eq!(code, 3, "{bad}: {stdout}\n{err}");
        let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
        let row = |f: &str| {
            summary
                .lines()
                .find(|l| l.starts_with(f))
                .unwrap_or_else(|| panic!("{f} not in {summary}"))
                .to_string()
        };
        assert!(
            row(bad).contains(",failed,") && row(bad).contains(channel),
            "{}",
            row(bad)
        );
        // Fitted (its own verdict: e_oil is hardly determined by one short trace).
        assert!(
            row(good).contains(",ok,") || row(good).contains(",fitted-with-warnings,"),
            "{}",
            row(good)
        );
    }
}

/// `fit` takes a file's valve, chambers and rig from flags, for every trace or one.
#[test]
fn fit_metadata_flags_override_the_files() {
    let tmp = tempfile::tempdir().unwrap();
    let mut rng = Rng(7);
    let retract = &runs()[2];
    let mut t = make_trace(&Rig::reference(), retract, 0.6, &mut rng, true);
    // A logger export knows nothing of the valve: drop the metadata.
    t.meta.clear();
    let p = tmp.path().join("retract.csv");
    write_trace(&p, &t).unwrap();
    let fit = |extra: &[&str]| {
        let out = tmp.path().join("fit.json");
        let mut args = vec!["fit", s(&p), "--free", "c_eta", "--out", s(&out)];
        args.extend(extra);
        let (code, stdout, err) = run(&args);
        (
            code,
            stdout,
            err,
            std::fs::read_to_string(&out).unwrap_or_default(),
        )
    };
    let rmse = |json: &str| -> f64 {
        let v: serde_json::Value = serde_json::from_str(json).unwrap();
        v["rmse_position_m"].as_f64().unwrap()
    };
    // The checks before a fit see a retract log replayed as an extend run and refuse it
    // (docs/formats.md, "Checks before a fit") ...
    let (code, _, err, _) = fit(&[]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("add `# valve = -1`"), "{err}");
    // ... and, fitted anyway, it cannot be explained (a mismatch: exit 3 under the default
    // --fail-on) ...
    let (code, _, err, wrong) = fit(&["--no-checks"]);
    assert_eq!(code, 3, "{err}");
    // ... told it is a retract run (for all files, then by file name), it is.
    let (code, _, err, right) = fit(&["--valve", "-1"]);
    assert_eq!(code, 0, "{err}");
    let (_, _, _, by_name) = fit(&["--valve", "retract.csv:-1", "--rig-name", "Bench 2"]);
    assert!(
        rmse(&right) < 3e-5 && rmse(&wrong) > 10.0 * rmse(&right),
        "{} {}",
        rmse(&wrong),
        rmse(&right)
    );
    assert_eq!(rmse(&by_name), rmse(&right));
    let (code, _, err, _) = fit(&["--valve", "2"]);
    assert_eq!(code, 2);
    assert!(err.contains("--valve '2'"), "{err}");
}

/// `fit --job` reproduces the flag-driven fit byte for byte; flags override the file.
#[test]
fn a_fit_job_reproduces_the_flag_driven_fit() {
    let tmp = tempfile::tempdir().unwrap();
    let trace = fixture("twin_waveform.tdms");
    let map = "position=Rig T/Position:mm,throttle=Rig T/Command,p_h1=Rig T/P_H1:bar";
    let by_flags = tmp.path().join("flags.json");
    let (code, _, err) = run(&[
        "fit",
        s(&trace),
        "--free",
        FREE,
        "--map",
        map,
        "--valve",
        "1",
        "--out",
        s(&by_flags),
    ]);
    assert_eq!(code, 0, "{err}");
    let job = tmp.path().join("fit.toml");
    std::fs::write(
        &job,
        format!(
            "traces = [{:?}]\nfree = [\"c_eta\", \"e_oil\"]\nmap = \"{map}\"\nvalve = [\"1\"]\nout = \"job.json\"\n",
            s(&trace)
        ),
    )
    .unwrap();
    let (code, _, err) = run(&["fit", "--job", s(&job)]);
    assert_eq!(code, 0, "{err}");
    let a = std::fs::read(&by_flags).unwrap();
    assert!(
        a == std::fs::read(tmp.path().join("job.json")).unwrap(),
        "FIT.json differs"
    );
    // A flag overrides the job's value.
    let over = tmp.path().join("over.json");
    let (code, _, err) = run(&[
        "fit",
        "--job",
        s(&job),
        "--free",
        "c_eta",
        "--out",
        s(&over),
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&over).unwrap()).unwrap();
    assert_eq!(v["params"].as_object().unwrap().len(), 1);
}
