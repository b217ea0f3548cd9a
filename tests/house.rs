//! Facts about the code's structure that reviews rely on: one
//! vocabulary of channels, one typed reader of FIT.json, docs that stand alone.
//!
//! Adding a channel: the lists the fitter, the batch checks, summary.csv, the report's
//! tables and plots use are `Channel::FITTED` / `Channel::PRESSURES` and the per-channel
//! methods (`state_index`, `display_unit`, `rmse_column`, `si_symbol`) in
//! `src/trace/mod.rs`. So adding a variant there (with its arms in those `match`es, which
//! the compiler demands) is the whole edit; the scan below keeps it so by failing on any
//! new hard-coded list of channel names in library code.

use pneuhyd::trace::Channel;
use std::path::Path;

/// Library source files (`src/**/*.rs`) with their text, test modules cut off.
fn library_sources() -> Vec<(String, String)> {
    fn walk(dir: &Path, out: &mut Vec<(String, String)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().collect();
        entries.sort_by_key(|e| e.path());
        for e in entries {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).unwrap();
                let code = match text.find("#[cfg(test)]") {
                    Some(i) => text[..i].to_string(),
                    None => text,
                };
                out.push((p.display().to_string(), code));
            }
        }
    }
    let mut out = vec![];
    walk(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), &mut out);
    out
}

#[test]
fn channel_names_are_spelled_only_by_the_channel_vocabulary() {
    // Two or more channel names as string literals in one file outside src/trace is a
    // list of channels written out again.
    let names: Vec<String> = Channel::ALL
        .iter()
        .map(|c| format!("\"{}\"", c.name()))
        .collect();
    let mut offenders = vec![];
    for (path, code) in library_sources() {
        if path.contains("/src/trace/") {
            continue;
        }
        let found: Vec<&String> = names.iter().filter(|n| code.contains(n.as_str())).collect();
        // simulate.rs names two chambers in its cavitation message; the FMU's variable
        // table names the model's states as FMI variables (`y`, `v`, `p_h1`, ...), a
        // vocabulary of its own that the FMI standard's users see.
        let exempt = ["src/simulate.rs", "src/export/fmu.rs"];
        if found.len() >= 2 && !exempt.iter().any(|e| path.ends_with(e)) {
            offenders.push(format!("{path}: {found:?}"));
        }
    }
    assert!(
        offenders.is_empty(),
        "channel lists outside Channel: {offenders:#?}"
    );
}

#[test]
fn every_fitted_channel_has_a_state_a_unit_and_a_summary_column() {
    for c in Channel::FITTED {
        assert!(c.is_fitted());
        assert!(c.state_index().is_some(), "{c}");
        assert!(!c.display_unit().1.is_empty(), "{c}");
        assert!(c.rmse_column().starts_with("rmse_"), "{c}");
    }
    for c in Channel::PRESSURES {
        assert!(c.is_pressure() && c.is_fitted(), "{c}");
    }
    // summary.csv's RMSE columns are the fitted channels, in their order.
    let summary =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/summary.csv"))
            .unwrap();
    let header: Vec<&str> = summary.lines().next().unwrap().split(',').collect();
    let rmse: Vec<&str> = header
        .iter()
        .copied()
        .filter(|h| h.starts_with("rmse_"))
        .collect();
    let expected: Vec<String> = Channel::FITTED.iter().map(|c| c.rmse_column()).collect();
    assert_eq!(rmse, expected);
}

#[test]
fn fit_json_is_read_by_one_typed_reader() {
    for (path, code) in library_sources() {
        assert!(
            !code.contains("serde_json::Value = serde_json::from_str"),
            "{path} walks a JSON document by hand"
        );
    }
    // design --robust reads the committed fits through it.
    let fit = Path::new(env!("CARGO_MANIFEST_DIR")).join("fits/groups/B/FIT.json");
    let typed = pneuhyd::fit::read_fit_json(&fit).unwrap();
    let cov = pneuhyd::design::FitCovariance::from_fit(&typed).unwrap();
    // Every fitted parameter is either in the covariance or taken over its interval.
    assert_eq!(cov.params.len() + cov.intervals.len(), typed.params.len());
}

#[test]
fn library_and_commands_never_print_with_the_panicking_macros() {
    // `println!` / `eprintln!` panic when the stream is closed or full (`2>/dev/full`,
    // `| head`): command output goes through `say!`, warnings and errors through
    // `cli::warn`, which drop a failed write and keep the exit status of the work.
    let mut offenders = vec![];
    for (path, code) in library_sources() {
        for mac in ["println!(", "eprintln!(", "print!(", "eprint!(", "dbg!("] {
            let hits = code
                .match_indices(mac)
                .filter(|(i, _)| {
                    // `eprintln!(` contains `println!(`; count each macro by its own name.
                    let before = code[..*i].chars().next_back();
                    !before.is_some_and(|c| c.is_alphanumeric() || c == '_')
                })
                .count();
            if hits > 0 {
                offenders.push(format!("{path}: {mac} x{hits}"));
            }
        }
    }
    assert!(offenders.is_empty(), "panicking prints: {offenders:#?}");
}

/// The fit's stages, bottom first (src/fit/mod.rs): a stage's code names only its own
/// folder (`super::`, which reaches no further) and the stages below it, by their stage
/// path, so the stages form a line with no import back up. A flat path (`crate::fit::problem`, the name the code
/// outside the fit uses) inside the fit would hide which stage it reaches, so it is
/// refused too.
#[test]
fn the_fit_stages_import_only_downwards() {
    const STAGES: [&str; 7] = [
        "vocabulary",
        "evaluation",
        "solver",
        "intervals",
        "assessment",
        "output",
        "selection",
    ];
    let mut offenders = vec![];
    for (path, code) in library_sources() {
        let Some(rest) = path.split("/src/fit/").nth(1) else {
            continue;
        };
        let Some(stage) = STAGES
            .iter()
            .position(|s| rest.starts_with(&format!("{s}/")))
        else {
            continue;
        };
        // Code, not comments: a doc comment may point the reader anywhere.
        let lines = code.lines().filter(|l| !l.trim_start().starts_with("//"));
        for line in lines {
            for (i, _) in line.match_indices("crate::fit::") {
                let name: String = line[i + "crate::fit::".len()..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                match STAGES.iter().position(|s| *s == name) {
                    Some(k) if k <= stage => {}
                    Some(_) => offenders.push(format!("{path}: up to {name}")),
                    None => offenders.push(format!("{path}: crate::fit::{name} names no stage")),
                }
            }
        }
    }
    assert!(offenders.is_empty(), "{offenders:#?}");
}

/// The top-level modules of the library (`src/X.rs`, `src/X/`) form floors: no module
/// reaches, through `crate::` paths in its code (comments and test modules aside), a
/// module that reaches back to it. A circle makes a module impossible to read or change
/// on its own; this fails on every pair that closes one and names it.
#[test]
fn no_module_reaches_one_that_reaches_back() {
    use std::collections::{BTreeMap, BTreeSet};
    let root = format!("{}/src/", env!("CARGO_MANIFEST_DIR"));
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let mut names = BTreeSet::new();
    let sources = library_sources();
    for (path, _) in &sources {
        let rest = path.strip_prefix(&root).unwrap();
        let top = rest.split('/').next().unwrap().trim_end_matches(".rs");
        names.insert(top.to_string());
    }
    for (path, code) in &sources {
        let rest = path.strip_prefix(&root).unwrap();
        let top = rest.split('/').next().unwrap().trim_end_matches(".rs");
        if top == "lib" || top == "main" {
            continue;
        }
        let lines = code.lines().filter(|l| !l.trim_start().starts_with("//"));
        for line in lines {
            for (i, _) in line.match_indices("crate::") {
                let name: String = line[i + "crate::".len()..]
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if name != top && names.contains(&name) {
                    graph.entry(top.to_string()).or_default().insert(name);
                }
            }
        }
    }
    // A path from `to` back to `from`, if any (depth first).
    fn reaches(graph: &BTreeMap<String, BTreeSet<String>>, from: &str, to: &str) -> bool {
        let (mut seen, mut stack) = (BTreeSet::new(), vec![from.to_string()]);
        while let Some(n) = stack.pop() {
            if n == to {
                return true;
            }
            if seen.insert(n.clone()) {
                stack.extend(graph.get(&n).into_iter().flatten().cloned());
            }
        }
        false
    }
    let mut circles = vec![];
    for (a, outs) in &graph {
        for b in outs {
            if reaches(&graph, b, a) {
                circles.push(format!("{a} -> {b} -> ... -> {a}"));
            }
        }
    }
    assert!(circles.is_empty(), "{circles:#?}");
}

/// The size limits sit below the readers that use them: `src/limits.rs` names no trace
/// (the checks that need one are `src/trace/limits.rs`), so the trace module and the
/// input files can both use its constants without a circle.
#[test]
fn the_limits_know_no_trace() {
    let (_, code) = library_sources()
        .into_iter()
        .find(|(p, _)| p.ends_with("/src/limits.rs"))
        .unwrap();
    assert!(!code.contains("crate::trace"), "src/limits.rs uses a trace");
}

/// Cargo.toml sets `autotests = false` so that the tests are one binary: a new
/// `tests/*.rs` file runs only if `tests/integration.rs` declares it, so this fails on a
/// file that would otherwise be silently skipped.
#[test]
fn every_test_file_is_a_module_of_the_integration_binary() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let root = std::fs::read_to_string(dir.join("integration.rs")).unwrap();
    let declared: std::collections::BTreeSet<&str> = root
        .lines()
        .filter_map(|l| l.trim().strip_prefix("mod ")?.strip_suffix(';'))
        .collect();
    let mut missing = vec![];
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if let Some(stem) = name.strip_suffix(".rs") {
            if stem != "integration" && !declared.contains(stem) {
                missing.push(name);
            }
        }
    }
    missing.sort();
    assert!(
        missing.is_empty(),
        "tests/integration.rs does not declare {missing:?}: add `mod NAME;` there"
    );
}
