//! `pneuhyd export`: the FMU archive's layout and determinism, and bad input (one
//! message naming the flag or file, exit status 2, no output file).

use crate::cli::{run_from, s, Failure};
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

/// A real x86-64 ELF shared object, built by gcc, that exports the FMI 2.0 co-simulation
/// functions except `leave_out` (stubs: the archive's tests do not load it; FMPy loads
/// the real library in python/tests/test_fmu.py).
fn stub_library(dir: &Path, leave_out: Option<&str>) -> std::path::PathBuf {
    let c = dir.join("stub.c");
    let body: String = pneuhyd::export::library::FMI2_CO_SIMULATION
        .iter()
        .filter(|f| Some(**f) != leave_out)
        .map(|f| format!("void {f}(void) {{}}\n"))
        .collect();
    std::fs::write(&c, body).unwrap();
    let so = dir.join(if leave_out.is_some() {
        "partial.so"
    } else {
        "lib.so"
    });
    let ok = std::process::Command::new("gcc")
        .args(["-shared", "-fPIC", "-o"])
        .arg(&so)
        .arg(&c)
        .status()
        .expect("gcc runs (it is on the machine; .ci/python.sh installs it otherwise)");
    assert!(ok.success());
    so
}

#[test]
fn the_fmu_archive_has_the_standard_layout_and_the_same_bytes_every_time() {
    let dir = tempfile::tempdir().unwrap();
    let lib = stub_library(dir.path(), None);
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
    assert_eq!(so, std::fs::read(&lib).unwrap());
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
    let lib = stub_library(dir.path(), None);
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
    let lib = stub_library(dir.path(), None);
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

#[test]
fn an_fmu_binary_must_be_a_shared_object_exporting_the_fmi_functions() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.fmu");
    let o = s(&out);
    let text = dir.path().join("passwd.so");
    std::fs::write(&text, "root:x:0:0:root:/root:/bin/bash\n").unwrap();
    let msg = input_error(&["export", "fmu", "--library", s(&text), "--out", o]);
    assert!(msg.contains("not an ELF shared object"), "{msg}");
    let partial = stub_library(dir.path(), Some("fmi2DeSerializeFMUstate"));
    let msg = input_error(&["export", "fmu", "--library", s(&partial), "--out", o]);
    assert!(
        msg.contains("does not export 1 of the 34") && msg.contains("fmi2DeSerializeFMUstate"),
        "{msg}"
    );
    // A device is refused by the input rules before a byte is read.
    let msg = input_error(&["export", "fmu", "--library", "/dev/zero", "--out", o]);
    assert!(msg.contains("not a regular file"), "{msg}");
    assert!(!out.exists());
}

#[test]
fn an_export_never_replaces_its_input_not_even_through_a_link() {
    let dir = tempfile::tempdir().unwrap();
    let design = dir.path().join("D.toml");
    let text = "[law]\nkind = \"sequence\"\n[[law.step]]\nat_t = 0.0\nu = 0.5\nramp = 0.1\n[run]\ny0 = 0.02\nt_end = 1.0\n";
    std::fs::write(&design, text).unwrap();
    let link = dir.path().join("link.toml");
    std::os::unix::fs::symlink(&design, &link).unwrap();
    for lang in ["st", "c"] {
        for out in [&design, &link] {
            let msg = input_error(&["export", lang, s(&design), "--out", s(out)]);
            assert!(msg.contains("refusing to overwrite an input"), "{msg}");
        }
    }
    assert_eq!(std::fs::read_to_string(&design).unwrap(), text);
    let lib = stub_library(dir.path(), None);
    let lib_bytes = std::fs::read(&lib).unwrap();
    let rig = dir.path().join("R.toml");
    std::fs::write(&rig, "c_eta = 250.0\n").unwrap();
    let fit = dir.path().join("F.json");
    std::fs::copy("fits/groups/A/FIT.json", &fit).unwrap();
    let fit_bytes = std::fs::read(&fit).unwrap();
    let l = s(&lib);
    for (flag, input) in [("--rig", &rig), ("--fit", &fit)] {
        let msg = input_error(&[
            "export",
            "fmu",
            flag,
            s(input),
            "--library",
            l,
            "--out",
            s(input),
        ]);
        assert!(msg.contains("refusing to overwrite an input"), "{msg}");
    }
    let msg = input_error(&["export", "fmu", "--library", l, "--out", l]);
    assert!(msg.contains("refusing to overwrite an input"), "{msg}");
    assert_eq!(std::fs::read_to_string(&rig).unwrap(), "c_eta = 250.0\n");
    assert_eq!(std::fs::read(&fit).unwrap(), fit_bytes);
    assert_eq!(std::fs::read(&lib).unwrap(), lib_bytes);
}

#[test]
fn st_names_follow_iec_61131_3_and_long_sequences_get_wide_counters() {
    let dir = tempfile::tempdir().unwrap();
    let design = dir.path().join("d.toml");
    std::fs::write(&design, "[law]\nkind = \"sequence\"\n[[law.step]]\nat_t = 0.0\nu = 0.5\nramp = 0.1\n[run]\ny0 = 0.02\nt_end = 1.0\n").unwrap();
    let st = dir.path().join("x.st");
    for kw in [
        "IF", "VAR", "WHILE", "AND", "MOD", "FUNCTION", "RETURN", "end_if", "enable",
    ] {
        let msg = input_error(&["export", "st", s(&design), "--name", kw, "--out", s(&st)]);
        assert!(msg.starts_with(&format!("--name '{kw}'")), "{msg}");
    }
    assert!(!st.exists());
    let short = pneuhyd::export::machine::Machine::new(&steps(3), 1, None, "t");
    let text = pneuhyd::export::st::structured_text(&short, "FB_Law");
    assert!(
        text.contains("next_step : INT") && !text.contains("DINT"),
        "{text}"
    );
    // 40,000 steps: next_step counts up to N_STEPS, past INT's 32,767.
    let long = pneuhyd::export::machine::Machine::new(&steps(40_000), 1, None, "t");
    let text = pneuhyd::export::st::structured_text(&long, "FB_Law");
    assert!(text.contains("next_step : DINT") && text.contains("N_STEPS : DINT := 40000"));
    let c = pneuhyd::export::c::header(&long, "law");
    assert!(c.contains("long next_step"), "{}", &c[..c.len().min(2000)]);
}

fn steps(n: usize) -> Vec<pneuhyd::law::SeqStep> {
    (0..n)
        .map(|i| pneuhyd::law::SeqStep {
            trigger: pneuhyd::law::Trigger::AtTime(i as f64 * 1e-3),
            u: 0.5,
            ramp: 0.0,
        })
        .collect()
}

#[test]
fn the_fmu_library_defines_exactly_the_listed_fmi_functions() {
    let src = std::fs::read_to_string("fmu/src/c_api.rs").unwrap();
    let defined: std::collections::BTreeSet<&str> = src
        .split("extern \"C\" fn ")
        .skip(1)
        .filter_map(|rest| rest.split('(').next())
        .filter(|name| name.starts_with("fmi2"))
        .collect();
    let listed: std::collections::BTreeSet<&str> = pneuhyd::export::library::FMI2_CO_SIMULATION
        .iter()
        .copied()
        .collect();
    assert_eq!(defined, listed);
}
