//! A batch read back from disk — one OUTDIR, or the OUTDIRs of all shards of a job
//! array — as the data that summary.csv and report.html are rendered from.
//!
//! Merging checks that the shards belong to one batch (same version, settings and group
//! list) and, unless partial output is asked for, that no group is missing.

use super::checks::{outliers, Outlier};
use super::group::GroupPlan;
use super::io::read_json;
use super::shard::Shard;
use super::store::{
    BatchSettings, Curves, GroupInputs, GroupResult, GroupStatus, Manifest, RowStatus, FORMAT,
};
use crate::error::InputError;
use crate::fit::{Gate, Warning};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One group's stored outputs.
#[derive(Debug, Clone)]
pub struct LoadedGroup {
    /// Its plan (id, directory, files).
    pub plan: GroupPlan,
    /// `inputs.json`.
    pub inputs: GroupInputs,
    /// `result.json`.
    pub result: GroupResult,
    /// `curves.json`.
    pub curves: Curves,
}

/// A batch read back from disk.
#[derive(Debug, Clone)]
pub struct Batch {
    /// pneuhyd version that ran it.
    pub version: String,
    /// Settings.
    pub settings: BatchSettings,
    /// SHA-256 of the settings' JSON.
    pub settings_sha256: String,
    /// Every group of the batch.
    pub all: Vec<GroupPlan>,
    /// The groups found, sorted by id.
    pub groups: Vec<LoadedGroup>,
    /// Ids of the batch's groups that are not in the given OUTDIRs (partial output only).
    pub missing: Vec<String>,
    /// Rigs that stand out among the fitted rigs.
    pub outliers: Vec<Outlier>,
}

impl Batch {
    /// Why the batch calls for exit status 3: `failed traces` when a trace failed (always),
    /// and the name of each gate of `fail_on` a rig trips; empty for exit status 0.
    pub fn exit_reasons(&self, fail_on: &[Gate]) -> Vec<String> {
        let mut why = vec![];
        if self
            .groups
            .iter()
            .flat_map(|g| &g.result.rows)
            .any(|r| r.status == RowStatus::Failed)
        {
            why.push("failed traces".to_string());
        }
        for gate in fail_on {
            let trips = self.groups.iter().any(|g| {
                let r = &g.result;
                let converged = r.status != GroupStatus::NotConverged;
                let row_warnings = r.rows.iter().flat_map(|row| row.warnings.iter());
                let all: Vec<Warning> = r.warnings.iter().chain(row_warnings).cloned().collect();
                r.status != GroupStatus::Failed
                    && r.status != GroupStatus::NoTraces
                    && gate.trips(converged, &all)
            });
            if trips {
                why.push(gate.name().to_string());
            }
        }
        why
    }

    /// Exit status the batch calls for under `fail_on` (see [`Batch::exit_reasons`]).
    pub fn exit_code(&self, fail_on: &[Gate]) -> i32 {
        if self.exit_reasons(fail_on).is_empty() {
            0
        } else {
            3
        }
    }

    /// Outlier descriptions of a group.
    pub fn outliers_of(&self, group: &str) -> Vec<&Outlier> {
        self.outliers.iter().filter(|o| o.group == group).collect()
    }
}

/// Reads the batch from `outdirs`. With `partial`, groups of the batch that are in none of
/// the OUTDIRs are listed in [`Batch::missing`]; without, they are an error naming them.
pub fn load(outdirs: &[PathBuf], partial: bool) -> Result<Batch, InputError> {
    let mut first: Option<(PathBuf, Manifest)> = None;
    let mut loaded: BTreeMap<String, LoadedGroup> = BTreeMap::new();
    for dir in outdirs {
        let mpath = dir.join("batch.json");
        if !mpath.is_file() {
            return Err(InputError::new(format!(
                "{}: no batch.json: not the output directory of a finished `pneuhyd calibrate` run",
                dir.display()
            )));
        }
        let m: Manifest = read_json(&mpath)?;
        if m.format != FORMAT {
            return Err(InputError::new(format!(
                "{}: written in output format {} by pneuhyd {}; this pneuhyd reads format {FORMAT}",
                mpath.display(),
                m.format,
                m.version
            )));
        }
        if let Some((fdir, f)) = &first {
            let what = if f.version != m.version {
                Some(format!("pneuhyd {} vs {}", f.version, m.version))
            } else if f.settings_sha256 != m.settings_sha256 {
                Some("different settings".to_string())
            } else if f.groups != m.groups {
                Some("different input traces".to_string())
            } else {
                None
            };
            if let Some(what) = what {
                return Err(InputError::new(format!(
                    "{} and {} are not shards of one batch ({what}); merge only the outputs of \
                     one calibrate command run with different --shard values",
                    fdir.display(),
                    dir.display()
                )));
            }
        }
        let plans: BTreeMap<&str, &GroupPlan> =
            m.groups.iter().map(|g| (g.id.as_str(), g)).collect();
        for id in &m.here {
            if loaded.contains_key(id) {
                continue;
            }
            let Some(plan) = plans.get(id.as_str()) else {
                return Err(InputError::new(format!(
                    "{}: lists group '{id}' that is not part of the batch",
                    mpath.display()
                )));
            };
            let g = load_group(dir, plan, &m)?;
            loaded.insert(id.clone(), g);
        }
        if first.is_none() {
            first = Some((dir.clone(), m));
        }
    }
    let Some((_, m)) = first else {
        return Err(InputError::new("no output directory given"));
    };
    let missing: Vec<String> = m
        .groups
        .iter()
        .filter(|g| !loaded.contains_key(&g.id))
        .map(|g| g.id.clone())
        .collect();
    if !partial && !missing.is_empty() {
        let n = m.shard.n;
        let mut shards: Vec<u64> = missing
            .iter()
            .map(|id| (1..=n).find(|&k| Shard { k, n }.owns(id)).unwrap_or(1))
            .collect();
        shards.sort();
        shards.dedup();
        let shown: Vec<String> = missing.iter().take(5).map(|s| format!("'{s}'")).collect();
        return Err(InputError::new(format!(
            "{} of {} groups are missing ({}{}); pass the OUTDIR of every shard (missing: shard {} of {n})",
            missing.len(),
            m.groups.len(),
            shown.join(", "),
            if missing.len() > 5 { ", ..." } else { "" },
            shards
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let groups: Vec<LoadedGroup> = loaded.into_values().collect();
    let mut values = vec![];
    for g in &groups {
        if g.result.status != GroupStatus::Fitted {
            continue;
        }
        if let Some(fit) = &g.result.fit {
            for p in &fit.params {
                if let Some(v) = p.value {
                    values.push((g.plan.id.clone(), p.name.clone(), v, p.ci95[0], p.ci95[1]));
                }
            }
        }
    }
    Ok(Batch {
        version: m.version,
        settings: m.settings,
        settings_sha256: m.settings_sha256,
        all: m.groups,
        groups,
        missing,
        outliers: outliers(&values),
    })
}

fn load_group(dir: &Path, plan: &GroupPlan, m: &Manifest) -> Result<LoadedGroup, InputError> {
    let gdir = dir.join("groups").join(&plan.dir);
    let incomplete = |why: String| {
        InputError::new(format!(
            "{}: group '{}' is incomplete ({why}); finish the batch with `pneuhyd calibrate ... --resume`",
            gdir.display(),
            plan.id
        ))
    };
    if !gdir.join("inputs.json").is_file() {
        return Err(incomplete("no inputs.json".into()));
    }
    let inputs: GroupInputs = read_json(&gdir.join("inputs.json"))?;
    if inputs.settings_sha256 != m.settings_sha256 || inputs.group != plan.id {
        return Err(incomplete(
            "left over from a run with other settings".into(),
        ));
    }
    let files: Vec<&String> = inputs.files.iter().map(|f| &f.file).collect();
    if files.len() != plan.files.len() || files.iter().zip(&plan.files).any(|(a, b)| *a != b) {
        return Err(incomplete("left over from a run with other traces".into()));
    }
    let result: GroupResult = read_json(&gdir.join("result.json"))?;
    let curves: Curves = read_json(&gdir.join("curves.json"))?;
    Ok(LoadedGroup {
        plan: plan.clone(),
        inputs,
        result,
        curves,
    })
}
