//! The main job on the shipped datasets (README.md, docs/calibrate.md): `calibrate datasets --free c_eta,v_h0,v_p0,e_oil,f_c --select
//! air,spool,spool2,delay,stribeck,leak,overlap,supply,drift,thermal --out fits`, run in this process.
//!
//! - It exits 0 under the default `--fail-on mismatch,not-converged`: no rig is a
//!   mismatch once each is fitted with the effects its data choose.
//! - The exact-model rigs A and B keep the base structure; rig C (entrained air, a
//!   first-order spool) gets `air` and `spool`; rig D (a second-order spool, air, a 2 ms
//!   sensor delay, friction) `spool2`, `air` and `delay`; the worn, warm rig E (a spool
//!   overlap, a drooping supply, a leak, oil warming run by run, each run's temperature in
//!   its header) `overlap`, `leak`, `supply` and `thermal`. (C, D and E are not
//!   explained by the base model alone; with `--select` they must be, so that is what is
//!   asserted.)
//! - For every rig, every true parameter of the dataset card (`datasets/rigs/*.toml`),
//!   the chosen effects' included, lies inside its reported interval widened to 99.9 %
//!   (3.29 instead of 1.96 standard errors on each side), and at most five of the 35
//!   truths lie outside the 95 % intervals (a calibrated estimator exceeds that about one
//!   time in a hundred); no trace is a mismatch. One seed cannot test a 95 % rate: with
//!   35 intervals all of them cover only one time in six. On the shipped seed rig D's
//!   `e_oil` is 2.3 standard errors high (and `air_fraction`, correlated −0.86 with it,
//!   2 low); the 95 % rate itself is measured over 50 seeds by
//!   `datasets/coverage_d.sh` (BENCHMARKS.md, "Effects, structure selection and intervals": 94–100 %).
//! - The committed `fits/` is this run's output, byte for byte.

use crate::cli;

use pneuhyd::params::Rig;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const FREE: &str = "c_eta,v_h0,v_p0,e_oil,f_c";
const SELECT: &str = "air,spool,spool2,delay,stribeck,leak,overlap,supply,drift,thermal";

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
fn main_job_selects_each_rigs_effects_recovers_the_card_truths_and_reproduces_fits() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fits");
    let argv: Vec<String> = [
        "pneuhyd",
        "calibrate",
        root().join("datasets").to_str().unwrap(),
        "--free",
        FREE,
        "--select",
        SELECT,
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec();
    assert_eq!(cli::run_from(&argv).unwrap(), 0);

    let mut outside95 = vec![];
    for rig in ["A", "B", "C", "D", "E"] {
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
            let v = p["value"].as_f64().unwrap();
            let widen = 3.29 / 1.96;
            let (lo999, hi999) = (v - (v - lo) * widen, v + (hi - v) * widen);
            if !(lo999 <= t && t <= hi999) {
                outside.push(name.to_string());
            }
            if !(lo <= t && t <= hi) {
                outside95.push(format!("{rig} {name}"));
            }
        }
        let rows = v["rows"].as_array().unwrap();
        let n_traces = match rig {
            "D" => 9,
            "E" => 6,
            _ => 8,
        };
        assert_eq!(rows.len(), n_traces, "{rig}: {} traces", rows.len());
        assert!(
            outside.is_empty(),
            "rig {rig}: truth outside the 99.9 % interval of {outside:?}"
        );
        assert_ne!(v["verdict"], "mismatch", "rig {rig}");
        for r in rows {
            assert_ne!(r["status"], "mismatch", "rig {rig}: {}", r["file"]);
            assert!(
                !r["warnings"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .any(|w| w["kind"] == "mismatch"),
                "rig {rig}: {}",
                r["file"]
            );
        }
        let structure = v["structure"].as_str().unwrap_or_default().to_string();
        let effects: Vec<&str> = structure.split('+').skip(1).collect();
        let mut sorted = effects.clone();
        sorted.sort();
        let want: &[&str] = match rig {
            "C" => &["air", "spool"],
            "D" => &["air", "delay", "spool2"],
            "E" => &["leak", "overlap", "supply", "thermal"],
            _ => &[],
        };
        assert_eq!(sorted, want, "rig {rig}: structure {structure}");
        assert!(structure.starts_with("base"), "rig {rig}: {structure}");
    }
    eprintln!("truths outside their 95 % intervals: {outside95:?}");
    assert!(outside95.len() <= 5, "{outside95:?}");

    // The report shows each rig's structure and its comparison table.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_eq!(html.matches("<h3>Structure selection</h3>").count(), 5);
    assert!(html.contains("0 mismatch"));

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
             calibrate datasets --free {FREE} --select {SELECT} --out fits` and commit it",
            name.display()
        );
    }
}
