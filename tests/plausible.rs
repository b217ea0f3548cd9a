//! The plausibility checks before a fit (docs/formats.md, "Checks before a fit"): every
//! shipped trace passes; the usual slips (millimetres in `position_m`, bar in `_pa`,
//! milliseconds in `time_s`, a retract run without `# valve = -1`) make `fit` exit 2 with
//! one line naming the column and the fix, and nothing written; `--no-checks` skips them;
//! in `calibrate` such a trace is its own error row and the batch goes on.

use pneuhyd::params::Rig;
use pneuhyd::trace::plausible::{check, Severity};
use pneuhyd::trace::{read_trace, ReadOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

const GOOD: &str = "datasets/A/speed_u060.csv";

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// `GOOD` with the values of `column` mapped by `f` (header and metadata kept).
fn edited(dir: &Path, name: &str, column: &str, f: impl Fn(f64) -> f64) -> PathBuf {
    let text = std::fs::read_to_string(repo(GOOD)).unwrap();
    let mut out = String::new();
    let mut col = None;
    for line in text.lines() {
        if line.starts_with('#') {
            out.push_str(line);
        } else if col.is_none() {
            col = Some(line.split(',').position(|c| c == column).expect("column"));
            out.push_str(line);
        } else {
            let k = col.unwrap();
            let cells: Vec<String> = line
                .split(',')
                .enumerate()
                .map(|(i, c)| {
                    if i == k {
                        format!("{}", f(c.parse().unwrap()))
                    } else {
                        c.to_string()
                    }
                })
                .collect();
            out.push_str(&cells.join(","));
        }
        out.push('\n');
    }
    let p = dir.join(name);
    std::fs::write(&p, out).unwrap();
    p
}

/// `GOOD` with its `# valve = 1` line made `# valve = -1`.
fn wrong_valve(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(repo(GOOD)).unwrap();
    assert!(text.contains("# valve = 1\n"));
    let p = dir.join("wrong_valve.csv");
    std::fs::write(&p, text.replace("# valve = 1\n", "# valve = -1\n")).unwrap();
    p
}

fn fit(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("fit")
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn every_shipped_trace_passes_the_checks() {
    let stroke = Rig::reference().stroke;
    let mut n = 0;
    for rig in ["A", "B", "C", "D"] {
        let mut files: Vec<PathBuf> = std::fs::read_dir(repo(&format!("datasets/{rig}")))
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        files.sort();
        for f in files {
            let t = read_trace(&f, &ReadOptions::default()).unwrap();
            let findings = check(&t, stroke);
            assert!(
                findings.iter().all(|f| f.severity == Severity::Warning),
                "{findings:?}"
            );
            n += 1;
        }
    }
    assert!(n >= 32, "{n} traces");
}

#[test]
fn each_slip_exits_2_with_one_line_naming_the_column_and_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases = [
        (
            edited(d, "mm.csv", "position_m", |y| y * 1000.0),
            "column 'position_m'",
            "millimetres? name the column position_mm",
        ),
        (
            edited(d, "bar.csv", "p_p1_pa", |p| p / 1e5),
            "column 'p_p1_pa'",
            "bar? name the column p_p1_bar (absolute) or p_p1_barg (gauge)",
        ),
        (
            edited(d, "gauge.csv", "p_p2_pa", |p| p - 1.013e5),
            "column 'p_p2_pa'",
            "gauge pressures? give them absolute, or in bar gauge as p_p2_barg",
        ),
        (
            edited(d, "ms.csv", "time_s", |t| t * 1000.0),
            "column 'time_s'",
            "milliseconds? name the column time_ms",
        ),
        (
            wrong_valve(d),
            "the position rises by",
            "an extend run? set `# valve = 1` in the file",
        ),
    ];
    let out = d.join("FIT.json");
    for (trace, column, fix) in &cases {
        let (code, err) = fit(&[
            trace.as_os_str(),
            "--free".as_ref(),
            "c_eta".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        assert_eq!(code, Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(&trace.display().to_string()), "{err}");
        assert!(err.contains(column) && err.contains(fix), "{err}");
        assert!(err.contains("--no-checks"), "{err}");
        assert!(!out.exists());
        // --no-checks gets past them: the next problem is the unknown parameter (or, for
        // the 2000 "s" trace, the replay's limit on a trace's span).
        let (code, err) = fit(&[
            trace.as_os_str(),
            "--no-checks".as_ref(),
            "--free".as_ref(),
            "c_etta".as_ref(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        assert_eq!(code, Some(2), "{err}");
        assert!(!err.contains(fix) && !err.contains("--no-checks"), "{err}");
        assert!(err.contains("c_etta") || err.contains("spans"), "{err}");
    }
    // A retract run logged without its valve metadata.
    let retract = repo("datasets/A/retract_u060.csv");
    let text = std::fs::read_to_string(&retract).unwrap();
    let p = d.join("retract_no_valve.csv");
    std::fs::write(&p, text.replace("# valve = -1\n", "")).unwrap();
    let (code, err) = fit(&[
        p.as_os_str(),
        "--free".as_ref(),
        "c_eta".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("falls by") && err.contains("add `# valve = -1` to the file"),
        "{err}"
    );
    // --valve fixes it without editing the file: the check sees the metadata flags.
    let (code, err) = fit(&[
        p.as_os_str(),
        "--valve".as_ref(),
        "-1".as_ref(),
        "--free".as_ref(),
        "c_etta".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("c_etta"), "{err}");
}

#[test]
fn in_a_batch_an_implausible_trace_is_its_own_error_row() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    std::fs::copy(repo(GOOD), data.join("good.csv")).unwrap();
    edited(&data, "mm.csv", "position_m", |y| y * 1000.0);
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .args(["calibrate", "--free", "c_eta", "--jobs", "1", "--out"])
        .arg(&out)
        .arg(&data)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    // A trace in error makes the batch exit 3 (docs/exit-status.md), never 2.
    assert_eq!(o.status.code(), Some(3), "{err}");
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    let row = |name: &str| {
        summary
            .lines()
            .find(|l| l.contains(name))
            .unwrap_or_else(|| panic!("{name} in {summary}"))
            .to_string()
    };
    let bad = row("mm.csv");
    assert!(bad.contains(",failed,"), "{bad}");
    assert!(
        bad.contains("millimetres? name the column position_mm"),
        "{bad}"
    );
    let good = row("good.csv");
    assert!(!good.contains("millimetres"), "{good}");
    assert!(out.join("groups").is_dir());
}
