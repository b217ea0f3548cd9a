//! `--valve`, `--chambers`, `--rig-name` and `--meta`: a trace's metadata given on the
//! command line instead of edited into the file, for every trace or for those FILE names
//! (`FILE:VALUE`, `FILE:KEY=VALUE`; FILE a path as given, a file name, or a shell pattern
//! such as `retract_*.csv`). They take precedence over the file's own metadata. The
//! values are read and applied by the library ([`crate::trace::overrides`]); this module
//! holds the flags and names them in errors.
//!
//! Every command that replays traces (`fit` and its `--validate`, `plan`, `check`,
//! `calibrate`) takes the same flags ([`MetaArgs`], one definition; `calibrate` all but
//! `--rig-name`, since it groups by the files' own `rig`) and reads its traces through
//! [`read_traces`] (`calibrate` through the batch, which applies them alike): the flags
//! applied, then the same plausibility checks (the motion in the valve's direction among
//! them), so a retract run without `# valve = -1` is named and refused by each of them
//! alike instead of being replayed as an extend run.

use crate::error::InputError;
use crate::trace::overrides::{Override, OverrideError, OverrideTexts};
use crate::trace::{read_trace, show, ReadOptions, Trace};
use rayon::prelude::*;
use std::path::PathBuf;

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
    /// The texts, as the library reads them.
    pub fn texts(&self) -> OverrideTexts {
        OverrideTexts {
            valve: self.valve.clone(),
            chambers: self.chambers.clone(),
            rig_name: self.rig_name.clone(),
            meta: self.meta.clone(),
        }
    }

    /// The flags parsed against the traces they may name.
    pub fn parse(&self, traces: &[PathBuf]) -> Result<Vec<Override>, InputError> {
        self.texts().parse(traces).map_err(override_error)
    }
}

/// The metadata flags of `calibrate`: those of [`MetaArgs`] but `--rig-name` (a batch
/// groups its traces by their own `rig` before any is read; see docs/calibrate.md).
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct BatchMetaArgs {
    /// Directional-valve position of the runs, `[FILE:]1` (extend) or `[FILE:]-1`
    /// (retract): for every trace, or for those FILE names (its path relative to DIR,
    /// its file name, or a pattern like `retract_*.csv`); overrides the file's `valve`
    /// metadata (repeatable). Part of the batch's settings: a change refits every group.
    #[arg(long, value_name = "[FILE:]V", allow_hyphen_values = true)]
    pub valve: Vec<String>,
    /// How the pneumatic chambers stood at the start, `[FILE:]settled|reversed|exhausted`
    /// (as --valve; overrides `chambers` metadata).
    #[arg(long, value_name = "[FILE:]NAME")]
    pub chambers: Vec<String>,
    /// Any metadata but `rig`, `[FILE:]KEY=VALUE` (e.g. `'retract_*.csv:valve=-1'`),
    /// applied after --valve and --chambers (repeatable).
    #[arg(long, value_name = "[FILE:]KEY=VALUE")]
    pub meta: Vec<String>,
}

/// An override error as this front end says it: the setting named by its flag or
/// keyword ([`super::spell_setting`]).
pub fn override_error(e: OverrideError) -> InputError {
    InputError::new(format!(
        "{} '{}': {}",
        super::spell_setting(e.kind.name()),
        show(&e.text),
        e.why
    ))
}

/// Reads `paths` side by side (the errors taken in file order, so the first bad file is
/// named whatever the threads), applies the metadata flags, and runs the plausibility
/// checks before any replay unless `checks` is false; the checks' warnings go to
/// stderr. `stroke` is the rig's, for the position check.
pub fn read_traces(
    paths: &[PathBuf],
    opts: &ReadOptions,
    meta: &[Override],
    checks: bool,
    stroke: f64,
) -> Result<Vec<Trace>, InputError> {
    let read: Vec<Result<Trace, InputError>> =
        paths.par_iter().map(|p| read_trace(p, opts)).collect();
    let mut traces: Vec<Trace> = read.into_iter().collect::<Result<_, _>>()?;
    crate::trace::overrides::apply(meta, paths, &mut traces)?;
    if checks {
        for t in &traces {
            for w in crate::trace::plausible::require(t, stroke)? {
                super::warn(&format!("pneuhyd: warning: {w}"));
            }
        }
    }
    Ok(traces)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_bad_value_names_its_flag() {
        let paths = vec![PathBuf::from("d/a.csv")];
        for (args, flag) in [
            (
                MetaArgs {
                    valve: vec!["2".into()],
                    ..MetaArgs::default()
                },
                format!("{} '2'", super::super::spell_setting("valve")),
            ),
            (
                MetaArgs {
                    chambers: vec!["a.csv:sideways".into()],
                    ..MetaArgs::default()
                },
                format!(
                    "{} 'a.csv:sideways'",
                    super::super::spell_setting("chambers")
                ),
            ),
            (
                MetaArgs {
                    meta: vec!["novalue".into()],
                    ..MetaArgs::default()
                },
                format!("{} 'novalue'", super::super::spell_setting("meta")),
            ),
        ] {
            let e = args.parse(&paths).unwrap_err().to_string();
            assert!(e.starts_with(&flag), "{e}");
        }
    }
}
