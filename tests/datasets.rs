//! The shipped datasets (datasets/README.md): every trace under `datasets/`
//! regenerates byte for byte from the commands of `datasets/regenerate.sh`, which the
//! dataset card `datasets/README.md` documents; the card's parameter table is the rigs'.
//!
//! The commands are parsed out of the script and run in this process through the same
//! command-line parser as the binary, so what is tested is exactly what is documented.

use crate::cli;

use pneuhyd::params::{Rig, PARAMS};
use pneuhyd::trace::{read_trace, ReadOptions};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

const PREFIX: &str = "cargo run --release -- ";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The `cargo run --release -- ...` lines of the script, as argument lists.
fn commands() -> Vec<(String, Vec<String>)> {
    let script = std::fs::read_to_string(root().join("datasets/regenerate.sh")).unwrap();
    script
        .lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix(PREFIX)
                .map(|rest| (l.trim().to_string(), rest))
        })
        .map(|(line, rest)| {
            let args: Vec<String> = rest.split_whitespace().map(String::from).collect();
            assert!(
                !rest.contains(['"', '\'', '$', '\\', '*']),
                "keep regenerate.sh free of shell syntax on command lines: {line}"
            );
            (line, args)
        })
        .collect()
}

fn value_of<'a>(args: &'a [String], flag: &str) -> &'a str {
    let i = args
        .iter()
        .position(|a| a == flag)
        .unwrap_or_else(|| panic!("{flag} in {args:?}"));
    &args[i + 1]
}

/// Every CSV file under `datasets/` except the experiment and rig folders.
fn committed_traces() -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for dir in std::fs::read_dir(root().join("datasets")).unwrap() {
        let dir = dir.unwrap().path();
        if !dir.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&dir).unwrap() {
            let f = f.unwrap().path();
            if f.extension().is_some_and(|e| e == "csv") {
                let rel = f.strip_prefix(root()).unwrap();
                out.insert(rel.to_string_lossy().replace('\\', "/"));
            }
        }
    }
    out
}

#[test]
fn every_trace_regenerates_byte_for_byte() {
    let cmds = commands();
    assert!(cmds.len() >= 21, "{} commands", cmds.len());
    let tmp = tempfile::tempdir().unwrap();
    let mut outs = BTreeSet::new();
    for (line, args) in &cmds {
        assert_eq!(args[0], "synth", "{line}");
        let committed = value_of(args, "--out").to_string();
        assert!(outs.insert(committed.clone()), "{committed} written twice");
        let fresh = tmp.path().join(committed.replace('/', "_"));
        // Paths in the script are relative to the repository root.
        let argv: Vec<String> = std::iter::once("pneuhyd".to_string())
            .chain(args.iter().enumerate().map(|(i, a)| {
                if i > 0 && args[i - 1] == "--out" {
                    fresh.display().to_string()
                } else if a.starts_with("datasets/") {
                    root().join(a).display().to_string()
                } else {
                    a.clone()
                }
            }))
            .collect();
        match cli::run_from(&argv) {
            Ok(0) => {}
            other => panic!("{line}: {other:?}"),
        }
        let want = std::fs::read(root().join(&committed)).unwrap();
        let got = std::fs::read(&fresh).unwrap();
        if want != got {
            let (w, g) = (
                String::from_utf8_lossy(&want),
                String::from_utf8_lossy(&got),
            );
            let (n, (a, b)) = w
                .lines()
                .zip(g.lines())
                .enumerate()
                .find(|(_, (a, b))| a != b)
                .unwrap_or((w.lines().count().min(g.lines().count()), ("<end>", "<end>")));
            panic!(
                "{committed} differs from its regeneration at line {}: committed '{a}', \
                 regenerated '{b}' (if the change is intended, run sh datasets/regenerate.sh \
                 and say why in the commit)",
                n + 1
            );
        }
    }
    assert_eq!(
        outs,
        committed_traces(),
        "traces without a command, or commands without a trace"
    );
    // Each reads back as a measured trace of its rig.
    for (_, args) in &cmds {
        let tr = read_trace(
            &root().join(value_of(args, "--out")),
            &ReadOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(tr.meta("rig"), Some(value_of(args, "--rig-name")));
        assert_eq!(tr.meta("synthetic"), Some("true"));
        // 2 s at 1 kHz, or as long as the experiment runs (rig E's position_hold: 3.5 s).
        let exp = pneuhyd::experiment::Experiment::from_file(
            &root().join(value_of(args, "--experiment")),
        )
        .unwrap();
        let samples = (exp.run.t_end * exp.run.rate_hz).round() as usize + 1;
        assert!(tr.len() == samples && tr.throttle.is_some() && tr.velocity.is_none());
    }
}

#[test]
fn the_card_documents_every_command_and_the_true_parameters() {
    let card = std::fs::read_to_string(root().join("datasets/README.md")).unwrap();
    for (line, _) in commands() {
        assert!(
            card.contains(&line),
            "datasets/README.md lacks the command\n{line}"
        );
    }
    // The parameter table: `| name | unit | reference | A | B | C | D | E |`.
    let rigs: Vec<Rig> = ["A", "B", "C", "D", "E"]
        .iter()
        .map(|r| Rig::from_toml_file(&root().join(format!("datasets/rigs/{r}.toml"))).unwrap())
        .collect();
    let reference = Rig::reference();
    for p in PARAMS {
        let row = card
            .lines()
            .find(|l| l.starts_with(&format!("| {} |", p.name)))
            .unwrap_or_else(|| panic!("no row for '{}' in the card's parameter table", p.name));
        let cells: Vec<f64> = row
            .split('|')
            .skip(3)
            .take(6)
            .map(|c| {
                let c = c.trim().trim_matches('*');
                c.parse().unwrap_or_else(|_| panic!("'{c}' in {row}"))
            })
            .collect();
        let want: Vec<f64> = std::iter::once(&reference)
            .chain(&rigs)
            .map(|r| r.get(p.name).unwrap())
            .collect();
        assert_eq!(cells, want, "{row}");
    }
}

#[test]
fn the_datasets_stay_under_five_megabytes() {
    fn size(p: &PathBuf) -> u64 {
        if p.is_dir() {
            std::fs::read_dir(p)
                .unwrap()
                .map(|e| size(&e.unwrap().path()))
                .sum()
        } else {
            std::fs::metadata(p).unwrap().len()
        }
    }
    let total = size(&root().join("datasets"));
    assert!(total < 5_000_000, "datasets/ holds {total} bytes");
}
