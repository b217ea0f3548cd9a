//! A trace's metadata given beside the file instead of edited into it: for every trace or
//! for those a FILE names (`FILE:VALUE`, `FILE:KEY=VALUE`; FILE a path as given, a file
//! name, or a shell pattern such as `retract_*.csv`). They take precedence over the
//! file's own metadata. The command line's `--valve`, `--chambers`, `--rig-name` and
//! `--meta`, and a calibration batch's settings, are read into [`Override`]s here, so
//! every command that replays traces applies them alike (the CLI maps the [`Kind`]s to
//! its flags).

use super::{show, Trace};
use crate::error::InputError;
use crate::model::Chambers;
use std::path::{Path, PathBuf};

/// What an override sets, and how it is written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `[FILE:]1` or `[FILE:]-1`: the `valve` metadata.
    Valve,
    /// `[FILE:]settled|reversed|exhausted`: the `chambers` metadata.
    Chambers,
    /// `[FILE:]NAME`: the `rig` metadata.
    RigName,
    /// `[FILE:]KEY=VALUE`: any metadata.
    Meta,
}

impl Kind {
    /// The setting's name (the CLI maps it to its flag).
    pub fn name(self) -> &'static str {
        match self {
            Kind::Valve => "valve",
            Kind::Chambers => "chambers",
            Kind::RigName => "rig_name",
            Kind::Meta => "meta",
        }
    }
}

/// One metadata value.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Override {
    /// The trace it applies to (as given, a file name or a pattern); `None` = every trace.
    pub file: Option<String>,
    /// Metadata key (`valve`, `chambers`, `rig`, ...).
    pub key: String,
    /// Its value.
    pub value: String,
}

/// An override that cannot be read: its setting, its text, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{} '{}': {why}", kind.name(), show(text))]
pub struct OverrideError {
    /// The setting.
    pub kind: Kind,
    /// The text as given.
    pub text: String,
    /// What is wrong.
    pub why: String,
}

/// Whether `name` designates the trace at `path`: the path as given, its file name, or a
/// shell pattern (`*`, `?`, `[...]`) matching either.
pub fn designates(name: &str, path: &Path) -> bool {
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

/// Reads one override of `kind` from `text`, against the traces it may name.
pub fn parse(kind: Kind, text: &str, traces: &[PathBuf]) -> Result<Override, OverrideError> {
    let (file, v) = split_file(text, traces);
    let bad = |why: String| OverrideError {
        kind,
        text: text.to_string(),
        why,
    };
    let make = |key: &str, value: &str| Override {
        file: file.map(String::from),
        key: key.to_string(),
        value: value.trim().to_string(),
    };
    match kind {
        Kind::Valve => match v.trim() {
            "1" | "+1" => Ok(make("valve", "1")),
            "-1" => Ok(make("valve", "-1")),
            _ => Err(bad(
                "expected [FILE:]1 (extend) or [FILE:]-1 (retract), FILE one of the traces".into(),
            )),
        },
        Kind::Chambers => match Chambers::from_name(v.trim()) {
            Some(_) => Ok(make("chambers", v)),
            None => Err(bad(format!(
                "expected [FILE:]{}",
                Chambers::ALL.map(Chambers::name).join(", [FILE:]")
            ))),
        },
        Kind::RigName => {
            if v.trim().is_empty() || v.contains(['\n', '\r']) {
                Err(bad("expected [FILE:]NAME with a non-empty NAME".into()))
            } else {
                Ok(make("rig", v))
            }
        }
        Kind::Meta => {
            let Some((k, val)) = v.split_once('=') else {
                return Err(bad(
                    "expected [FILE:]KEY=VALUE, e.g. run2.csv:valve=-1".into()
                ));
            };
            let k = k.trim();
            if k.is_empty() || k.contains(['\n', '\r']) || val.contains(['\n', '\r']) {
                return Err(bad("the key is empty or a line break is in it".into()));
            }
            Ok(make(k, val))
        }
    }
}

/// The overrides of a batch or a command: the texts of each kind, in the order valve,
/// chambers, rig name, meta (a later one wins where they set the same key).
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OverrideTexts {
    /// `[FILE:]1|-1` values.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub valve: Vec<String>,
    /// `[FILE:]settled|reversed|exhausted` values.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub chambers: Vec<String>,
    /// `[FILE:]NAME` values.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rig_name: Vec<String>,
    /// `[FILE:]KEY=VALUE` values.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub meta: Vec<String>,
}

impl OverrideTexts {
    /// Whether none is given.
    pub fn is_empty(&self) -> bool {
        *self == OverrideTexts::default()
    }

    /// Every text read against the traces it may name, in order.
    pub fn parse(&self, traces: &[PathBuf]) -> Result<Vec<Override>, OverrideError> {
        let kinds = [
            (Kind::Valve, &self.valve),
            (Kind::Chambers, &self.chambers),
            (Kind::RigName, &self.rig_name),
            (Kind::Meta, &self.meta),
        ];
        kinds
            .into_iter()
            .flat_map(|(k, texts)| texts.iter().map(move |t| (k, t)))
            .map(|(k, t)| parse(k, t, traces))
            .collect()
    }
}

/// Sets the overrides on the traces read from `paths` (same order), in order (a later
/// one wins), and checks that the values make sense.
pub fn apply(
    overrides: &[Override],
    paths: &[PathBuf],
    traces: &mut [Trace],
) -> Result<(), InputError> {
    for o in overrides {
        for (p, t) in paths.iter().zip(traces.iter_mut()) {
            if o.file.as_deref().is_none_or(|name| designates(name, p)) {
                t.set_meta(o.key.clone(), o.value.clone());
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
        let texts = OverrideTexts {
            valve: vec!["-1".into(), "b:1.csv:1".into()],
            chambers: vec!["a.csv:reversed".into()],
            rig_name: vec!["R:7".into()],
            meta: vec!["d/a.csv:y0=0.03".into()],
        };
        let o = texts.parse(&paths).unwrap();
        let mut traces = vec![Trace::new("a", vec![0.0], vec![0.0]); 2];
        apply(&o, &paths, &mut traces).unwrap();
        assert_eq!(traces[0].valve().unwrap(), -1);
        assert_eq!(traces[1].valve().unwrap(), 1);
        assert_eq!(traces[0].chambers().unwrap(), Chambers::Reversed);
        assert_eq!(traces[1].chambers().unwrap(), Chambers::Settled);
        // "R" names no trace, so "R:7" is the rig name of every trace.
        assert_eq!(traces[1].meta("rig"), Some("R:7"));
        assert_eq!(traces[0].meta("y0"), Some("0.03"));
        let e = parse(Kind::Valve, "2", &paths).unwrap_err();
        assert_eq!(e.kind, Kind::Valve);
        let e = parse(Kind::Chambers, "sideways", &paths).unwrap_err();
        assert_eq!(e.kind, Kind::Chambers);
        assert!(parse(Kind::Meta, "novalue", &paths).is_err());
        // Patterns designate by file name or path.
        assert!(designates("retract_*.csv", Path::new("A/retract_u060.csv")));
        assert!(!designates("retract_*.csv", Path::new("A/speed_u060.csv")));
    }
}
