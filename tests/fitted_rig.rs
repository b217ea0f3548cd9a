//! A fitted rig is a rig: every command that takes `--rig` takes a FIT.json as its fitted
//! rig, and `export rig` writes that rig as TOML, which reads back as the same rig and
//! simulates to the same bytes.

use crate::cli::{run, run_from, s};
use std::path::Path;

const FIT: &str = "fits/groups/C/FIT.json";

#[test]
fn a_fit_json_is_a_rig_for_every_command_and_exports_as_the_same_rig() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let toml = d.join("c.toml");
    assert_eq!(run(&["export", "rig", "--fit", FIT, "--out", s(&toml)]), 0);
    let fitted = pneuhyd::fit::read_fit_json(Path::new(FIT)).unwrap();
    let exported = pneuhyd::params::Rig::from_toml_file(&toml).unwrap();
    for (k, v) in &fitted.rig {
        assert_eq!(exported.get(k), Some(*v), "{k}");
    }
    // The fitted rig of rig C has a spool lag and air: an effect the reference lacks.
    assert!(exported.spool_tau > 0.0 && exported != pneuhyd::params::Rig::reference());

    let exp = "examples/experiments/s2_positioning.toml";
    let (a, b) = (d.join("a.csv"), d.join("b.csv"));
    assert_eq!(
        run(&[
            "simulate",
            "--experiment",
            exp,
            "--rig",
            FIT,
            "--out",
            s(&a)
        ]),
        0
    );
    assert_eq!(
        run(&[
            "simulate",
            "--experiment",
            exp,
            "--rig",
            s(&toml),
            "--out",
            s(&b)
        ]),
        0
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

    let synth = d.join("synth.csv");
    assert_eq!(
        run(&[
            "synth",
            "--experiment",
            exp,
            "--rig",
            FIT,
            "--seed",
            "1",
            "--out",
            s(&synth)
        ]),
        0
    );
    let lead = d.join("lead.csv");
    assert_eq!(
        run(&[
            "design",
            "lead-table",
            "--rig",
            FIT,
            "--t-c",
            "0.03",
            "--creeps",
            "0.2",
            "--targets",
            "0.2",
            "--out",
            s(&lead)
        ]),
        0
    );
    let design = d.join("d.toml");
    assert_eq!(
        run(&[
            "design",
            "--rig",
            FIT,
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
            s(&design)
        ]),
        0
    );
}

#[test]
fn export_rig_refuses_bad_input_and_its_own_input_as_output() {
    let dir = tempfile::tempdir().unwrap();
    let fit = dir.path().join("F.json");
    std::fs::copy(FIT, &fit).unwrap();
    let bytes = std::fs::read(&fit).unwrap();
    let e = run_from([
        "pneuhyd",
        "export",
        "rig",
        "--fit",
        s(&fit),
        "--out",
        s(&fit),
    ])
    .unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(
        e.to_string().contains("refusing to overwrite an input"),
        "{e}"
    );
    assert_eq!(std::fs::read(&fit).unwrap(), bytes);
    let out = dir.path().join("r.toml");
    let e = run_from([
        "pneuhyd",
        "export",
        "rig",
        "--fit",
        "datasets/README.md",
        "--out",
        s(&out),
    ])
    .unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("not a FIT.json"), "{e}");
    assert!(!out.exists());
}
