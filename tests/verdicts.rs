//! Verdicts that gate (docs/fit.md, "Statuses"): a rig the model does not explain is `mismatch`
//! in summary.csv, result.json, FIT.json and the report, and the exit status is 3 under
//! the default `--fail-on` (mismatch, not-converged) of `calibrate`, `report` and `fit`;
//! `--fail-on not-converged` lets the same outputs exit 0.
//!
//! Rig C of the datasets has entrained air and a spool lag that the base model lacks, so
//! with the base structure every one of its traces is far above its noise (RMSE > 3σ).

use crate::cli;

use std::path::Path;

const FREE: &str = "c_eta,v_h0,v_p0,e_oil,f_c";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn run(args: &[&str]) -> i32 {
    let argv: Vec<String> = std::iter::once("pneuhyd")
        .chain(args.iter().copied())
        .map(String::from)
        .collect();
    cli::run_from(&argv).unwrap_or_else(|e| panic!("{args:?}: {e}"))
}

#[test]
fn rig_c_is_a_mismatch_and_gates_calibrate_and_report() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("data/C");
    std::fs::create_dir_all(&data).unwrap();
    for e in std::fs::read_dir(root().join("datasets/C")).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, data.join(p.file_name().unwrap())).unwrap();
    }
    let data = tmp.path().join("data");
    let out = tmp.path().join("out");
    let (d, o) = (data.to_str().unwrap(), out.to_str().unwrap());
    assert_eq!(run(&["calibrate", d, "--free", FREE, "--out", o]), 3);

    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let mut rdr = csv::Reader::from_reader(csv.as_bytes());
    let status = rdr
        .headers()
        .unwrap()
        .iter()
        .position(|h| h == "status")
        .unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), 8);
    for r in &rows {
        assert_eq!(&r[status], "mismatch", "{r:?}");
    }
    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("groups/C/result.json")).unwrap())
            .unwrap();
    assert_eq!(result["status"], "fitted");
    assert_eq!(result["verdict"], "mismatch");
    for r in result["rows"].as_array().unwrap() {
        assert!(
            r["warnings"]
                .as_array()
                .unwrap()
                .iter()
                .any(|w| w["kind"] == "mismatch" && w["trace"] == r["file"]),
            "{r}"
        );
    }
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("groups/C/FIT.json")).unwrap())
            .unwrap();
    assert_eq!(fit["status"], "mismatch");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(
        html.contains("mismatch</span> (8 of 8 traces)"),
        "report lacks the verdict"
    );
    assert!(html.contains("Groups: 0 ok, 0 fitted-with-warnings, 1 mismatch"));
    assert!(
        !html.contains("<span class=\"ok\">ok</span>"),
        "a trace shows a green ok"
    );

    // The same outputs under another gate: nothing refitted (--resume), exit 0.
    assert_eq!(
        run(&[
            "calibrate",
            d,
            "--free",
            FREE,
            "--out",
            o,
            "--resume",
            "--fail-on",
            "not-converged"
        ]),
        0
    );
    assert_eq!(run(&["report", o]), 3);
    assert_eq!(run(&["report", o, "--fail-on", "not-converged"]), 0);
    // `bound` trips exactly when a parameter of the fit sits on a bound.
    let on_bound = result["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w["kind"] == "bound");
    assert_eq!(
        run(&["report", o, "--fail-on", "bound"]),
        if on_bound { 3 } else { 0 }
    );
}

#[test]
fn fit_gates_its_exit_status_the_same_way() {
    let tmp = tempfile::tempdir().unwrap();
    let trace = root().join("datasets/C/speed_u060.csv");
    let t = trace.to_str().unwrap();
    let out = tmp.path().join("fit.json");
    let o = out.to_str().unwrap();
    assert_eq!(run(&["fit", t, "--free", "c_eta", "--out", o]), 3);
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(fit["status"], "mismatch");
    assert!(fit["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w["kind"] == "mismatch"));
    assert_eq!(
        run(&[
            "fit",
            t,
            "--free",
            "c_eta",
            "--out",
            o,
            "--fail-on",
            "not-converged"
        ]),
        0
    );
}

/// One verdict everywhere: on every fit the main job wrote (fits/), the status in
/// FIT.json is the one the warning table gives, the row of summary.csv says the same, and
/// `design --robust`'s gate reads that status and acts on it (a designable verdict is
/// designed on, anything worse refused).
#[test]
fn fit_json_calibrate_and_the_design_gate_agree_on_every_fit_of_the_datasets() {
    use pneuhyd::design::trust;
    use pneuhyd::fit::verdict::Verdict;
    let summary = std::fs::read_to_string(root().join("fits/summary.csv")).unwrap();
    let groups = root().join("fits/groups");
    let mut seen = 0;
    for entry in std::fs::read_dir(&groups).unwrap() {
        let dir = entry.unwrap().path();
        let path = dir.join("FIT.json");
        let fit = pneuhyd::fit::read_fit_json(&path).unwrap();
        let group = dir.file_name().unwrap().to_str().unwrap();
        assert_eq!(
            fit.status,
            Verdict::of(fit.converged, &fit.warnings),
            "{group}: FIT.json's status is not its warnings' verdict"
        );
        assert_eq!(trust::verdict(&fit), fit.status, "{group}");
        let gate = trust::fitted_basis(
            "FIT.json",
            &fit,
            pneuhyd::params::Rig::reference(),
            false,
            trust::FORCE_FLAG,
        );
        assert_eq!(gate.is_ok(), fit.status.designable(), "{group}");
        if let Ok(b) = gate {
            assert_eq!(b.first_line.is_some(), fit.status != Verdict::Ok, "{group}");
        }
        // summary.csv: the worst verdict among the rig's fitted traces is the rig's.
        let mut rows = csv::Reader::from_reader(summary.as_bytes());
        let worst = rows
            .records()
            .map(Result::unwrap)
            .filter(|r| &r[1] == group && &r[5] == "fit")
            .map(|r| {
                Verdict::ALL
                    .into_iter()
                    .find(|v| v.word() == &r[3])
                    .unwrap_or_else(|| panic!("{group}: status {}", &r[3]))
            })
            .max();
        assert_eq!(worst, Some(fit.status), "{group}: summary.csv");
        seen += 1;
    }
    // One group per rig of the dataset card (datasets/rigs/*.toml).
    let rigs = std::fs::read_dir(root().join("datasets/rigs"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "toml")
        })
        .count();
    assert_eq!(seen, rigs);
}
