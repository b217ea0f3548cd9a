//! Score tests of the fixed parameters (docs/effects.md): the README's
//! `fit datasets/A/*.csv --free c_eta,v_h0,e_oil` holds rig A's `v_p0` (2.2e-5) at the
//! reference 2.0e-5 and must say so; with `v_p0` freed every interval holds rig A's
//! truth and nothing is flagged; on a right model with everything relevant free (rig B,
//! Coulomb friction included) no fixed parameter is flagged: no false alarm.

use pneuhyd::fit::{self, FitOutcome, FitSettings};
use pneuhyd::params::Rig;
use pneuhyd::trace::{read_trace, ReadOptions, Trace};
use std::path::Path;
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn csvs(rig: &str) -> Vec<std::path::PathBuf> {
    let mut p: Vec<_> = std::fs::read_dir(root().join("datasets").join(rig))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    p.sort();
    p
}

fn traces(rig: &str) -> Vec<Trace> {
    csvs(rig)
        .iter()
        .map(|p| read_trace(p, &ReadOptions::default()).unwrap())
        .collect()
}

fn fit_free(rig: &str, free: &[&str]) -> FitOutcome {
    let settings = FitSettings {
        free: free.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    };
    fit::fit(&Rig::reference(), &traces(rig), &settings, None).unwrap()
}

#[test]
fn the_readme_example_is_told_to_free_v_p0() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fit.json");
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("fit")
        .args(csvs("A"))
        .args(["--free", "c_eta,v_h0,e_oil", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        text.contains("fixing v_p0 at 2e-5 is not supported by the data; free it"),
        "{text}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let tests = v["score_tests"]
        .as_array()
        .expect("score_tests in FIT.json");
    assert_eq!(tests[0]["param"], "v_p0", "{tests:?}");
    // Freeing v_p0 takes thousands of noise variances off ‖r‖² (the misfit above the
    // noise is 2e4 here); a right value would give a χ²₁ draw.
    let stat = tests[0]["statistic"].as_f64().unwrap();
    assert!(stat > 1e3, "{stat}");
    assert!(tests[0]["p_value"].as_f64().unwrap() < tests[0]["alpha"].as_f64().unwrap());
    // v_p0 is all the fit lacks: freed, the residual variance would be at the noise.
    let rv = tests[0]["residual_variance_freed"].as_f64().unwrap();
    assert!(rv < fit::MISFIT_VARIANCE, "{rv}");
}

#[test]
fn with_v_p0_freed_every_interval_holds_rig_a_and_nothing_is_flagged() {
    let out = fit_free("A", &["c_eta", "v_h0", "v_p0", "e_oil"]);
    assert!(out.score_tests.is_empty(), "{:?}", out.score_tests);
    assert!(!out.warnings.iter().any(|w| w.contains("fixing")));
    let truth = Rig::from_toml_file(&root().join("datasets/rigs/A.toml")).unwrap();
    for (name, e) in &out.params {
        let t = truth.get(name).unwrap();
        assert!(
            e.ci95[0] <= t && t <= e.ci95[1],
            "{name} = {} [{}, {}], truth {t}",
            e.value,
            e.ci95[0],
            e.ci95[1]
        );
    }
}

#[test]
fn a_right_model_with_everything_relevant_free_raises_no_alarm() {
    let out = fit_free("B", &["c_eta", "v_h0", "v_p0", "e_oil", "f_c"]);
    assert!(out.score_tests.is_empty(), "{:?}", out.score_tests);
    assert!(!out.warnings.iter().any(|w| w.contains("fixing")));
}
