//! The robustness contract of every command, as a checkable property (docs/exit-status.md):
//! for any input, the exit status is 0, 1, 2 or 3; a failure (1, 2) leaves exactly one
//! `pneuhyd: error:` line on stderr (warnings aside) and writes nothing; no input file is
//! modified; no temporary or partial file is left behind. Shared by the defect tests and
//! the fuzz harnesses.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The release binary under test; `PNEUHYD_BIN` replaces it (to show that a test fails
/// on a binary that has the defect).
pub fn bin() -> PathBuf {
    std::env::var_os("PNEUHYD_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_pneuhyd")))
}

/// What a run of the binary did.
#[derive(Debug)]
pub struct Outcome {
    /// Exit status (-1 when killed by a signal).
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

/// Runs `pneuhyd ARGS` in `cwd` under `timeout` seconds (coreutils `timeout`, which
/// exits 124 when the limit is hit, so a hang fails the property).
pub fn run_in(cwd: &Path, args: &[&str], timeout_s: u32) -> Outcome {
    let o = Command::new("timeout")
        .arg("-s")
        .arg("KILL")
        .arg(timeout_s.to_string())
        .arg(bin())
        .args(args)
        .current_dir(cwd)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run pneuhyd");
    Outcome {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// Every file under `dir` (recursively) with its bytes.
pub fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(d: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        let Ok(rd) = std::fs::read_dir(d) else { return };
        for e in rd.flatten() {
            let p = e.path();
            let Ok(ft) = e.file_type() else { continue };
            if ft.is_dir() {
                walk(&p, out);
            } else if ft.is_file() {
                out.insert(p.clone(), std::fs::read(&p).unwrap_or_default());
            } else {
                // links, FIFOs: recorded by name only
                out.insert(p, Vec::new());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, &mut out);
    out
}

/// Checks the property for one run: `before`/`after` are snapshots of the sandbox, and
/// `outputs` the paths the command may create when it succeeds (files, or directories
/// whose whole content is output).
pub fn check(
    o: &Outcome,
    before: &BTreeMap<PathBuf, Vec<u8>>,
    after: &BTreeMap<PathBuf, Vec<u8>>,
    outputs: &[PathBuf],
) -> Result<(), String> {
    let ctx = || {
        format!(
            "exit {}\nstderr: {}\nstdout: {}",
            o.code, o.stderr, o.stdout
        )
    };
    if !(0..=3).contains(&o.code) {
        return Err(format!(
            "exit status outside 0..=3 (101 = panic, 124/137 = hang)\n{}",
            ctx()
        ));
    }
    if o.stderr.contains("panicked") {
        return Err(format!("a panic message on stderr\n{}", ctx()));
    }
    let lines: Vec<&str> = o
        .stderr
        .lines()
        .filter(|l| !l.starts_with("pneuhyd: warning:"))
        .collect();
    let failed = o.code == 1 || o.code == 2;
    if failed {
        if lines.len() != 1 || !lines[0].starts_with("pneuhyd: error: ") {
            return Err(format!(
                "a failure must leave one error line on stderr\n{}",
                ctx()
            ));
        }
        if lines[0].trim_end().ends_with(':') {
            return Err(format!(
                "an error line that ends before its reason\n{}",
                ctx()
            ));
        }
    } else if !lines.is_empty() {
        return Err(format!("stderr lines on success\n{}", ctx()));
    }
    for (p, bytes) in before {
        match after.get(p) {
            None => return Err(format!("input {} was removed\n{}", p.display(), ctx())),
            Some(b) if b != bytes => {
                return Err(format!("input {} was modified\n{}", p.display(), ctx()))
            }
            _ => {}
        }
    }
    for p in after.keys().filter(|p| !before.contains_key(*p)) {
        let allowed = !failed && outputs.iter().any(|o| p == o || p.starts_with(o));
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if name.ends_with(".tmp") || !allowed {
            return Err(format!("file left behind: {}\n{}", p.display(), ctx()));
        }
    }
    Ok(())
}

/// Runs `args` in the sandbox `dir` and checks the property; returns the outcome.
pub fn run_checked(dir: &Path, args: &[&str], outputs: &[&str], timeout_s: u32) -> Outcome {
    let before = snapshot(dir);
    let o = run_in(dir, args, timeout_s);
    let after = snapshot(dir);
    let outs: Vec<PathBuf> = outputs.iter().map(|p| dir.join(p)).collect();
    if let Err(e) = check(&o, &before, &after, &outs) {
        panic!("pneuhyd {}: {e}", args.join(" "));
    }
    o
}

/// A small experiment file (speed law, 0.3 s at 1 kHz) named `name` in `dir`.
pub fn write_experiment(dir: &Path, name: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(
        &p,
        "[law]\nkind = \"speed\"\nu_p = 0.5\nt_a = 0.1\n\n[run]\ny0 = 0.02\nt_end = 0.3\n",
    )
    .unwrap();
    p
}

/// A simulated trace (`simulate` of [`write_experiment`]) at `dir/name`, with extra
/// metadata lines put first (e.g. `# rig = A`).
pub fn write_trace(dir: &Path, name: &str, meta: &str) -> PathBuf {
    let exp = write_experiment(dir, ".exp.toml");
    let tmp = dir.join(".sim.csv");
    let o = Command::new(bin())
        .args(["simulate", "--experiment"])
        .arg(&exp)
        .arg("--out")
        .arg(&tmp)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&tmp).unwrap();
    let p = dir.join(name);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, format!("{meta}{text}")).unwrap();
    std::fs::remove_file(&tmp).unwrap();
    std::fs::remove_file(&exp).unwrap();
    p
}
