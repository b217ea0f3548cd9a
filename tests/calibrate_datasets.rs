//! The main job on the shipped datasets (issue 6, acceptance 1): `calibrate datasets
//! --free c_eta,v_h0,v_p0,e_oil,f_c --out fits`, run in this process.
//!
//! - The exact-model rigs A and B: every true parameter of the dataset card
//!   (`datasets/rigs/*.toml`) lies inside its reported 95 % interval, and no trace of
//!   theirs is flagged as unexplained.
//! - The rigs with effects the base model lacks, C and D (SPEC §3b): every trace is
//!   flagged as not explained by the model, and the report marks the rigs so.
//! - The committed `fits/` is this run's output, byte for byte.

use pneuhyd::params::Rig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const FREE: &str = "c_eta,v_h0,v_p0,e_oil,f_c";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn main_job_recovers_the_card_truths_flags_rig_c_and_reproduces_fits() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fits");
    let argv: Vec<String> = [
        "pneuhyd",
        "calibrate",
        root().join("datasets").to_str().unwrap(),
        "--free",
        FREE,
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    assert_eq!(pneuhyd::cli::run_from(&argv).unwrap(), 0);

    for rig in ["A", "B", "C", "D"] {
        let text = std::fs::read_to_string(out.join(format!("groups/{rig}/result.json"))).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["status"], "fitted", "{rig}: {}", v["reason"]);
        let truth = Rig::from_toml_file(&root().join(format!("datasets/rigs/{rig}.toml")))
            .unwrap_or_else(|e| panic!("{e}"));
        let mut outside = vec![];
        for p in v["fit"]["params"].as_array().unwrap() {
            let name = p["name"].as_str().unwrap();
            let t = truth.get(name).unwrap();
            let (lo, hi) = (
                p["ci95"][0].as_f64().unwrap(),
                p["ci95"][1].as_f64().unwrap(),
            );
            eprintln!(
                "{rig} {name}: {:.6e} in [{lo:.6e}, {hi:.6e}], truth {t:.6e}",
                p["value"].as_f64().unwrap()
            );
            if !(lo <= t && t <= hi) {
                outside.push(name.to_string());
            }
        }
        let rows = v["rows"].as_array().unwrap();
        let n_traces = if rig == "D" { 9 } else { 8 };
        assert_eq!(rows.len(), n_traces, "{rig}: {} traces", rows.len());
        let flagged = rows
            .iter()
            .filter(|r| {
                r["warnings"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|w| w.as_str().unwrap().contains("the model does not explain"))
            })
            .count();
        if rig == "C" || rig == "D" {
            // The base model has none of these rigs' effects (`fit --select` adds them).
            assert_eq!(
                flagged,
                rows.len(),
                "rig {rig}: only {flagged} traces flagged"
            );
        } else {
            assert!(
                outside.is_empty(),
                "rig {rig}: truth outside the CI of {outside:?}"
            );
            assert_eq!(
                flagged, 0,
                "rig {rig}: {flagged} traces flagged as unexplained"
            );
        }
    }

    // The report marks rigs C and D (and only those) in its overview and section headings.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_eq!(
        html.matches("fitted; model mismatch in").count(),
        4,
        "the report should mark exactly two rigs, twice each"
    );
    assert!(html.contains("fitted; model mismatch in 8 of 8 traces"));
    assert!(html.contains("fitted; model mismatch in 9 of 9 traces"));

    let fresh = files(&out);
    let committed = files(&root().join("fits"));
    assert_eq!(
        fresh.keys().collect::<Vec<_>>(),
        committed.keys().collect::<Vec<_>>(),
        "fits/ holds other files than the main job writes"
    );
    for (name, bytes) in &fresh {
        assert!(
            committed[name] == *bytes,
            "fits/{} differs from the main job's output: rerun `cargo run --release -- \
             calibrate datasets --free {FREE} --out fits` and commit it",
            name.display()
        );
    }
}
