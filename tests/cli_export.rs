//! `pneuhyd export`: the FMU archive's layout and determinism, and bad input (one
//! message naming the flag or file, exit status 2, no output file).

use crate::cli::{run_from, Failure};
use std::io::Read;
use std::path::Path;

fn run(args: &[&str]) -> Result<i32, Failure> {
    let mut v = vec!["pneuhyd"];
    v.extend_from_slice(args);
    run_from(v)
}

fn input_error(args: &[&str]) -> String {
    let e = run(args).expect_err("must fail");
    assert_eq!(e.exit_code(), 2, "{e}");
    let msg = e.to_string();
    assert_eq!(msg.lines().count(), 1, "{msg}");
    msg
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn the_fmu_archive_has_the_standard_layout_and_the_same_bytes_every_time() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib.so");
    std::fs::write(&lib, b"stand-in for libpneuhyd_fmu.so").unwrap();
    let (a, b) = (dir.path().join("a.fmu"), dir.path().join("b.fmu"));
    for out in [&a, &b] {
        let code = run(&[
            "export",
            "fmu",
            "--set",
            "c_eta=250",
            "--y0",
            "0.1",
            "--library",
            s(&lib),
            "--out",
            s(out),
        ]);
        assert_eq!(code.unwrap(), 0);
    }
    let bytes = std::fs::read(&a).unwrap();
    assert_eq!(bytes, std::fs::read(&b).unwrap());
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).unwrap();
    let names: Vec<String> = zip.file_names().map(|n| n.unwrap().into_owned()).collect();
    for want in [
        "modelDescription.xml",
        "binaries/linux64/pneuhyd_rig.so",
        "resources/model.toml",
        "documentation/index.html",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} in {names:?}");
    }
    let mut so = vec![];
    zip.by_name("binaries/linux64/pneuhyd_rig.so")
        .unwrap()
        .read_to_end(&mut so)
        .unwrap();
    assert_eq!(so, b"stand-in for libpneuhyd_fmu.so");
    let mut toml = String::new();
    zip.by_name("resources/model.toml")
        .unwrap()
        .read_to_string(&mut toml)
        .unwrap();
    let (rig, start) = pneuhyd::export::fmu::read_model_toml(&toml).unwrap();
    assert_eq!(rig.c_eta, 250.0);
    assert_eq!(start.y0, 0.1);
    let mut xml = String::new();
    zip.by_name("modelDescription.xml")
        .unwrap()
        .read_to_string(&mut xml)
        .unwrap();
    assert!(
        xml.contains("name=\"c_eta\"") && xml.contains("<Real start=\"250.0\" unit=\"N s/m\"/>")
    );
}

#[test]
fn the_fmu_takes_the_fitted_rig_of_a_fit_json() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib.so");
    std::fs::write(&lib, b"x").unwrap();
    let out = dir.path().join("a.fmu");
    let fit = "fits/groups/A/FIT.json";
    assert_eq!(
        run(&[
            "export",
            "fmu",
            "--fit",
            fit,
            "--library",
            s(&lib),
            "--out",
            s(&out)
        ])
        .unwrap(),
        0
    );
    let fitted = pneuhyd::fit::read_fit_json(Path::new(fit)).unwrap();
    let mut zip = zip::ZipArchive::new(std::fs::File::open(&out).unwrap()).unwrap();
    let mut toml = String::new();
    zip.by_name("resources/model.toml")
        .unwrap()
        .read_to_string(&mut toml)
        .unwrap();
    let (rig, _) = pneuhyd::export::fmu::read_model_toml(&toml).unwrap();
    for (k, v) in &fitted.rig {
        assert_eq!(rig.get(k), Some(*v), "{k}");
    }
}

#[test]
fn bad_export_input_names_the_flag_or_file_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.fmu");
    let o = s(&out);
    let missing = dir.path().join("missing.so");
    let msg = input_error(&["export", "fmu", "--library", s(&missing), "--out", o]);
    assert!(
        msg.starts_with("--library") && msg.contains("missing.so"),
        "{msg}"
    );
    let lib = dir.path().join("lib.so");
    std::fs::write(&lib, b"x").unwrap();
    let l = s(&lib);
    assert!(
        input_error(&["export", "fmu", "--library", l, "--y0", "0.7", "--out", o])
            .starts_with("--y0 0.7")
    );
    assert!(
        input_error(&["export", "fmu", "--library", l, "--valve", "2", "--out", o])
            .starts_with("--valve 2")
    );
    assert!(input_error(&[
        "export",
        "fmu",
        "--library",
        l,
        "--chambers",
        "full",
        "--out",
        o
    ])
    .starts_with("--chambers 'full'"));
    assert!(input_error(&[
        "export",
        "fmu",
        "--library",
        l,
        "--set",
        "m_r=-1",
        "--out",
        o
    ])
    .contains("'m_r'"));
    let msg = input_error(&[
        "export",
        "fmu",
        "--fit",
        "datasets/README.md",
        "--library",
        l,
        "--out",
        o,
    ]);
    assert!(
        msg.starts_with("datasets/README.md: not a FIT.json"),
        "{msg}"
    );
    assert!(!out.exists());
    let st = dir.path().join("x.st");
    let msg = input_error(&[
        "export",
        "st",
        "examples/experiments/s2_positioning.toml",
        "--out",
        s(&st),
    ]);
    assert!(
        msg.starts_with("examples/experiments/s2_positioning.toml: law: kind 'positioning'"),
        "{msg}"
    );
    let design = dir.path().join("d.toml");
    std::fs::write(&design, "[law]\nkind = \"sequence\"\n[[law.step]]\nat_t = 0.0\nu = 0.5\nramp = 0.1\n[run]\ny0 = 0.02\nt_end = 1.0\n").unwrap();
    let msg = input_error(&["export", "c", s(&design), "--name", "1law", "--out", s(&st)]);
    assert!(msg.starts_with("--name '1law'"), "{msg}");
    assert!(!st.exists());
    assert_eq!(
        run(&["export", "c", s(&design), "--out", s(&st)]).unwrap(),
        0
    );
}
