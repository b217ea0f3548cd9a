//! Reading a fleet: every `groups/<rig>/FIT.json` under one or several calibrated
//! OUTDIRs (a whole batch, or the shards of one), in parallel, in a stable order.
//!
//! A rig whose fit failed or did not converge is kept in the list with the reason it
//! cannot join the population (its values are not the rig's); a rig with a mismatch
//! joins (its values are a fit of the wrong model, which is what an odd rig looks like:
//! the outlier check decides). Nothing is dropped without a line.

use crate::error::InputError;
use crate::fit::{FitOutcome, Verdict};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// One rig's record as read.
#[derive(Debug, Clone)]
pub struct RigRecord {
    /// The rig's group id (its directory under `groups/`).
    pub rig: String,
    /// The FIT.json read (or that would have been).
    pub source: PathBuf,
    /// The fit, or why there is none usable.
    pub fit: Result<FitOutcome, String>,
}

/// The group directories of an OUTDIR, sorted.
fn group_dirs(out: &Path) -> Result<Vec<PathBuf>, InputError> {
    let groups = out.join("groups");
    let rd = std::fs::read_dir(&groups).map_err(|e| {
        InputError::new(format!(
            "{}: cannot read ({e}); the population step reads a calibrated OUTDIR's groups/*/FIT.json",
            groups.display()
        ))
    })?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    Ok(v)
}

/// Every rig of the OUTDIRs, sorted by rig id. A rig id found in two OUTDIRs is an
/// error naming both (shards hold disjoint groups).
pub fn read_fleet(outdirs: &[PathBuf]) -> Result<Vec<RigRecord>, InputError> {
    let mut dirs: Vec<(String, PathBuf)> = vec![];
    for out in outdirs {
        for d in group_dirs(out)? {
            let id = d
                .file_name()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            dirs.push((id, d));
        }
    }
    dirs.sort_by(|a, b| a.0.cmp(&b.0));
    for w in dirs.windows(2) {
        if w[0].0 == w[1].0 {
            return Err(InputError::new(format!(
                "rig {} is in both {} and {}: the OUTDIRs of one population must hold disjoint rigs (the shards of one batch)",
                w[0].0,
                w[0].1.display(),
                w[1].1.display()
            )));
        }
    }
    let records = dirs
        .par_iter()
        .map(|(id, d)| {
            let source = d.join("FIT.json");
            let fit = if !source.is_file() {
                Err("no FIT.json (its fit failed: see summary.csv)".to_string())
            } else {
                match crate::fit::json::read_fit_json(&source) {
                    Err(e) => Err(e.to_string()),
                    Ok(f) => match f.status {
                        Verdict::Failed | Verdict::NotConverged => Err(format!(
                            "its fit is {}: its values are not the rig's",
                            f.status.word()
                        )),
                        _ => Ok(f),
                    },
                }
            };
            RigRecord {
                rig: id.clone(),
                source,
                fit,
            }
        })
        .collect();
    Ok(records)
}
