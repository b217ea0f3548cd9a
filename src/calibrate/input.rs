//! How a batch's files are found, read and grouped: `--pattern`, `--group-by`,
//! `--format` and the CSV dialect. Part of the batch settings (so they are in the resume
//! key and the report), and left out of `batch.json` when all are the defaults, so a
//! batch of standard CSV files records exactly what it did before these options existed.

use crate::error::InputError;
use crate::trace::{Dialect, Format};

/// How traces are grouped into joint fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GroupBy {
    /// By the `rig` metadata each file declares; a file without it alone.
    #[default]
    Metadata,
    /// By the folder a file lies in (relative to DIR): a folder per rig, as labs store
    /// runs. Files directly in DIR are grouped by their metadata.
    Folder,
}

impl GroupBy {
    /// The name on the command line and in job files.
    pub fn name(self) -> &'static str {
        match self {
            GroupBy::Metadata => "metadata",
            GroupBy::Folder => "folder",
        }
    }

    /// Parses `--group-by`.
    pub fn parse(s: &str) -> Result<GroupBy, InputError> {
        match s.trim() {
            "metadata" => Ok(GroupBy::Metadata),
            "folder" => Ok(GroupBy::Folder),
            other => Err(InputError::new(format!(
                "--group-by '{}': expected metadata or folder",
                crate::trace::show(other)
            ))),
        }
    }
}

/// The input side of a batch's settings.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputSettings {
    /// File-name patterns (`--pattern`, glob syntax); empty = [`default_patterns`].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub patterns: Vec<String>,
    /// Grouping of the traces into fits.
    #[serde(skip_serializing_if = "is_metadata")]
    pub group_by: GroupBy,
    /// The reader for every file (`--format`); `None` = by each file's extension.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub format: Option<Format>,
    /// The CSV dialect.
    #[serde(skip_serializing_if = "Dialect::is_default")]
    pub dialect: Dialect,
}

fn is_metadata(g: &GroupBy) -> bool {
    *g == GroupBy::Metadata
}

/// `*.csv` plus the extensions of the binary readers (`*.tdms`, `*.mf4`, `*.mdf`, `*.mat`):
/// the files a batch picks up without `--pattern`.
pub fn default_patterns() -> Vec<String> {
    let mut p = vec!["*.csv".to_string()];
    for f in Format::ALL {
        if f != Format::Csv {
            p.extend(f.extensions().iter().map(|e| format!("*.{e}")));
        }
    }
    p
}

impl InputSettings {
    /// Whether every option is its default.
    pub fn is_default(&self) -> bool {
        *self == InputSettings::default()
    }

    /// The patterns in force.
    pub fn patterns_in_force(&self) -> Vec<String> {
        if self.patterns.is_empty() {
            default_patterns()
        } else {
            self.patterns.clone()
        }
    }

    /// The compiled patterns; a bad one is an error naming `--pattern`.
    pub fn matcher(&self) -> Result<Matcher, InputError> {
        let pats = self
            .patterns_in_force()
            .iter()
            .map(|p| {
                glob::Pattern::new(p).map_err(|e| {
                    InputError::new(format!(
                        "--pattern '{}': {} (at character {})",
                        crate::trace::show(p),
                        e.msg,
                        e.pos + 1
                    ))
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Matcher { pats })
    }

    /// Checks the options (each problem names its flag).
    pub fn validate(&self) -> Result<(), InputError> {
        self.matcher()?;
        self.dialect.validate()
    }
}

/// Compiled `--pattern`s. A pattern without `/` matches the file name, one with `/` the
/// path relative to DIR; letters match regardless of case (`*.CSV` is a CSV).
#[derive(Debug, Clone)]
pub struct Matcher {
    pats: Vec<glob::Pattern>,
}

impl Matcher {
    /// Whether the file at `rel` (relative, `/`-separated) is a trace of the batch.
    pub fn matches(&self, rel: &str) -> bool {
        let name = rel.rsplit('/').next().unwrap_or(rel);
        let opts = glob::MatchOptions {
            case_sensitive: false,
            require_literal_separator: true,
            require_literal_leading_dot: false,
        };
        self.pats.iter().any(|p| {
            let subject = if p.as_str().contains('/') { rel } else { name };
            p.matches_with(subject, opts)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_match_names_or_relative_paths_ignoring_case() {
        let m = InputSettings::default().matcher().unwrap();
        for yes in ["a.csv", "d/a.CSV", "x.tdms", "y.mf4", "z.mat"] {
            assert!(m.matches(yes), "{yes}");
        }
        for no in ["a.tsv", "a.txt", "summary.json"] {
            assert!(!m.matches(no), "{no}");
        }
        let s = InputSettings {
            patterns: vec!["*.tsv".into(), "rig?/run_*.txt".into()],
            ..InputSettings::default()
        };
        let m = s.matcher().unwrap();
        assert!(m.matches("A/x.tsv") && m.matches("rigB/run_1.txt"));
        assert!(!m.matches("rigB/sub/run_1.txt") && !m.matches("run_1.txt"));
        let bad = InputSettings {
            patterns: vec!["[a".into()],
            ..InputSettings::default()
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("--pattern '[a'"));
        assert!(InputSettings::default().is_default());
        assert_eq!(GroupBy::parse("folder").unwrap(), GroupBy::Folder);
        assert!(GroupBy::parse("rig").is_err());
    }
}
