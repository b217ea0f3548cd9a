//! `--valve`, `--chambers`, `--rig-name` and `--meta`: a trace's metadata given on the
//! command line instead of edited into the file, for every trace or for those FILE names
//! (`FILE:VALUE`, `FILE:KEY=VALUE`; FILE a path as given, a file name, or a shell pattern
//! such as `retract_*.csv`). They take precedence over the file's own metadata.
//!
//! Every command that replays traces (`fit` and its `--validate`, `plan`, `check`) takes
//! the same flags ([`MetaArgs`], one definition) and reads its traces through
//! [`read_traces`]: the flags applied, then the same plausibility checks (the motion in
//! the valve's direction among them), so a retract run without `# valve = -1` is named
//! and refused by each of them alike instead of being replayed as an extend run.

use crate::error::InputError;
use crate::model::Chambers;
use crate::trace::{read_trace, show, ReadOptions, Trace};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The metadata flags, as every trace-reading command takes them.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct MetaArgs {
    /// Directional-valve position of the runs, `[FILE:]1` (extend) or `[FILE:]-1`
    /// (retract): for every trace, or for those FILE names (its path as given, its file
    /// name, or a pattern like `retract_*.csv`); overrides the file's `valve` metadata
    /// (repeatable).
    #[arg(long, value_name = "[FILE:]V", allow_hyphen_values = true)]
    pub valve: Vec<String>,
    /// How the pneumatic chambers stood at the start, `[FILE:]settled|reversed|exhausted`
    /// (as --valve; overrides `chambers` metadata).
    #[arg(long, value_name = "[FILE:]NAME")]
    pub chambers: Vec<String>,
    /// Rig name recorded with the traces, `[FILE:]NAME` (as --valve; overrides `rig`).
    #[arg(long, value_name = "[FILE:]NAME")]
    pub rig_name: Vec<String>,
    /// Any metadata, `[FILE:]KEY=VALUE` (e.g. `run2.tdms:valve=-1`,
    /// `'retract_*.csv:valve=-1'`), applied after --valve, --chambers and --rig-name
    /// (repeatable).
    #[arg(long, value_name = "[FILE:]KEY=VALUE")]
    pub meta: Vec<String>,
}

impl MetaArgs {
    /// The flags parsed against the traces they may name.
    pub fn parse(&self, traces: &[PathBuf]) -> Result<Vec<MetaFlag>, InputError> {
        parse(
            &self.valve,
            &self.chambers,
            &self.rig_name,
            &self.meta,
            traces,
        )
    }
}

/// Reads `paths` side by side (the errors taken in file order, so the first bad file is
/// named whatever the threads), applies the metadata flags, and runs the plausibility
/// checks before any replay unless `checks` is false; the checks' warnings go to
/// stderr. `stroke` is the rig's, for the position check.
pub fn read_traces(
    paths: &[PathBuf],
    opts: &ReadOptions,
    meta: &[MetaFlag],
    checks: bool,
    stroke: f64,
) -> Result<Vec<Trace>, InputError> {
    let read: Vec<Result<Trace, InputError>> =
        paths.par_iter().map(|p| read_trace(p, opts)).collect();
    let mut traces: Vec<Trace> = read.into_iter().collect::<Result<_, _>>()?;
    apply(meta, paths, &mut traces)?;
    if checks {
        for t in &traces {
            for w in crate::trace::plausible::require(t, stroke)? {
                super::warn(&format!("pneuhyd: warning: {w}"));
            }
        }
    }
    Ok(traces)
}

/// One metadata value from the command line.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MetaFlag {
    /// The flag as written (for messages), e.g. `--valve run2.csv:-1`.
    pub flag: String,
    /// The trace it applies to (as given on the command line, or its file name); `None`
    /// = every trace.
    pub file: Option<String>,
    /// Metadata key (`valve`, `chambers`, `rig`, ...).
    pub key: String,
    /// Its value.
    pub value: String,
}

/// Whether `name` (from a flag) designates the trace at `path`: the path as given, its
/// file name, or a shell pattern (`*`, `?`, `[...]`) matching either.
fn designates(name: &str, path: &Path) -> bool {
    if path.as_os_str() == name || path.file_name().is_some_and(|f| f == name) {
        return true;
    }
    if !name.contains(['*', '?', '[']) {
        return false;
    }
    glob::Pattern::new(name).is_ok_and(|pat| {
        pat.matches_path(path)
            || path
                .file_name()
                .is_some_and(|f| pat.matches_path(Path::new(f)))
    })
}

/// Splits `[FILE:]REST` where FILE must designate one of `traces` (so a value may itself
/// contain ':'); without such a prefix the whole text is REST, for every trace.
fn split_file<'a>(s: &'a str, traces: &[PathBuf]) -> (Option<&'a str>, &'a str) {
    for (i, _) in s.match_indices(':') {
        let file = &s[..i];
        if traces.iter().any(|p| designates(file, p)) {
            return (Some(file), &s[i + 1..]);
        }
    }
    (None, s)
}

/// Parses the values of `--valve`, `--chambers`, `--rig-name` and `--meta` against the
/// traces they may name; each bad value is an error naming its flag.
pub fn parse(
    valve: &[String],
    chambers: &[String],
    rig_name: &[String],
    meta: &[String],
    traces: &[PathBuf],
) -> Result<Vec<MetaFlag>, InputError> {
    let mut out = Vec::new();
    let make = |flag: &str, s: &str, key: &str, value: &str, file: Option<&str>| MetaFlag {
        flag: format!("{flag} {s}"),
        file: file.map(String::from),
        key: key.to_string(),
        value: value.trim().to_string(),
    };
    for s in valve {
        let (file, v) = split_file(s, traces);
        if !matches!(v.trim(), "1" | "-1" | "+1") {
            return Err(InputError::new(format!(
                "--valve '{}': expected [FILE:]1 (extend) or [FILE:]-1 (retract), FILE one of the traces",
                show(s)
            )));
        }
        let v = if v.trim() == "+1" { "1" } else { v };
        out.push(make("--valve", s, "valve", v, file));
    }
    for s in chambers {
        let (file, v) = split_file(s, traces);
        if Chambers::from_name(v.trim()).is_none() {
            return Err(InputError::new(format!(
                "--chambers '{}': expected [FILE:]{}",
                show(s),
                Chambers::ALL.map(Chambers::name).join(", [FILE:]")
            )));
        }
        out.push(make("--chambers", s, "chambers", v, file));
    }
    for s in rig_name {
        let (file, v) = split_file(s, traces);
        if v.trim().is_empty() || v.contains(['\n', '\r']) {
            return Err(InputError::new(format!(
                "--rig-name '{}': expected [FILE:]NAME with a non-empty NAME",
                show(s)
            )));
        }
        out.push(make("--rig-name", s, "rig", v, file));
    }
    for s in meta {
        let (file, kv) = split_file(s, traces);
        let Some((k, v)) = kv.split_once('=') else {
            return Err(InputError::new(format!(
                "--meta '{}': expected [FILE:]KEY=VALUE, e.g. run2.csv:valve=-1",
                show(s)
            )));
        };
        let k = k.trim();
        if k.is_empty() || k.contains(['\n', '\r']) || v.contains(['\n', '\r']) {
            return Err(InputError::new(format!(
                "--meta '{}': the key is empty or a line break is in it",
                show(s)
            )));
        }
        out.push(make("--meta", s, k, v, file));
    }
    Ok(out)
}

/// Sets the flags' metadata on the traces read from `paths` (same order), in the order
/// the flags were given (a later flag wins), and checks that the values make sense.
pub fn apply(
    flags: &[MetaFlag],
    paths: &[PathBuf],
    traces: &mut [Trace],
) -> Result<(), InputError> {
    for f in flags {
        for (p, t) in paths.iter().zip(traces.iter_mut()) {
            if f.file.as_deref().is_none_or(|name| designates(name, p)) {
                t.set_meta(f.key.clone(), f.value.clone());
            }
        }
    }
    for t in traces.iter() {
        t.valve()?;
        t.chambers()?;
        t.meta_f64("y0")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_apply_to_all_or_to_the_named_file() {
        let paths = vec![PathBuf::from("d/a.csv"), PathBuf::from("d/b:1.csv")];
        let flags = parse(
            &["-1".into(), "b:1.csv:1".into()],
            &["a.csv:reversed".into()],
            &["R:7".into()],
            &["d/a.csv:y0=0.03".into()],
            &paths,
        )
        .unwrap();
        let mut traces = vec![Trace::new("a", vec![0.0], vec![0.0]); 2];
        apply(&flags, &paths, &mut traces).unwrap();
        assert_eq!(traces[0].valve().unwrap(), -1);
        assert_eq!(traces[1].valve().unwrap(), 1);
        assert_eq!(traces[0].chambers().unwrap(), Chambers::Reversed);
        assert_eq!(traces[1].chambers().unwrap(), Chambers::Settled);
        // "R" names no trace, so "R:7" is the rig name of every trace.
        assert_eq!(traces[1].meta("rig"), Some("R:7"));
        assert_eq!(traces[0].meta("y0"), Some("0.03"));
        for (v, c) in [("2", ""), ("", "sideways")] {
            let e = parse(
                &[v.to_string()]
                    .into_iter()
                    .filter(|s| !s.is_empty())
                    .collect::<Vec<_>>(),
                &[c.to_string()]
                    .into_iter()
                    .filter(|s| !s.is_empty())
                    .collect::<Vec<_>>(),
                &[],
                &[],
                &paths,
            )
            .unwrap_err();
            assert!(e.to_string().starts_with("--"), "{e}");
        }
        assert!(parse(&[], &[], &[], &["novalue".into()], &paths).is_err());
    }
}
