//! Batch calibration (`pneuhyd calibrate`, `pneuhyd report`): fit every trace under a
//! directory, one joint fit per rig, and write a summary and a report a person can trust.
//!
//! One job per module:
//! - [`input`]: which files (`--pattern`), how they are read (`--format`, CSV dialect)
//!   and grouped (`--group-by`);
//! - [`discover`]: find the matching traces under DIR (sorted) and the `rig` each declares;
//! - [`group`]: group them into fits (one per rig or folder; an ungrouped trace alone);
//! - [`shard`]: the stable share of the groups for `--shard K/N`;
//! - [`crate::hash`] (shared with the FMU export): SHA-256 (input hashes, resume keys)
//!   and FNV-1a (shards);
//! - [`run`]: load, hash, fit (in parallel, panics contained per group), check and write
//!   each group's outputs;
//! - [`checks`]: plain-words warnings (model mismatch, identifiability, outliers);
//! - [`store`]: the records on disk that `--resume` and `report` read back;
//! - [`batch`]: read one or several OUTDIRs back (shards merged) into a [`batch::Batch`];
//! - [`report`]: write the batch-wide outputs from it;
//! - [`summary`], [`html`], [`plots`]: summary.csv, report.html and its inline SVG.
//!
//! The single-rig fitter is run only through `fit_api` (its entry points: fit, select,
//! replay, write FIT.json). The fit's vocabulary (settings, warnings, verdicts and the
//! mismatch criterion, gates) is imported from [`crate::fit`] directly, as every reader
//! of a fit's outcome does.

pub mod batch;
pub mod checks;
pub mod discover;
mod fit_api;
pub mod fleet_page;
pub mod fmt;
pub mod group;
pub mod html;
pub mod input;
pub mod io;
pub mod plots;
pub mod report;
pub mod run;
pub mod shard;
pub mod store;
pub mod summary;

use crate::error::{Error, InputError};
use crate::fit::{FitSettingsPatch, SettingsError};
use crate::params::Rig;
use crate::trace::{ColumnMap, ReadOptions};
use fit_api::FitSettings;
use shard::Shard;
use std::collections::BTreeMap;
use std::path::PathBuf;
pub use store::BatchSettings;

/// The default `--free` list: the parameters a lab calibrates on each rig.
pub const DEFAULT_FREE: &str = "c_eta,v_h0,v_p0,e_oil";

impl BatchSettings {
    /// Settings with the fitter's defaults for everything but the free list and the rig.
    pub fn new(free: Vec<String>, rig: &Rig) -> BatchSettings {
        BatchSettings {
            fit: FitSettings {
                free,
                ..FitSettings::default()
            },
            map: None,
            input: input::InputSettings::default(),
            no_checks: false,
            overrides: Default::default(),
            rig: rig_map(rig),
        }
    }

    /// The fit settings' own checks ([`FitSettings::validate`]) and those that need the
    /// start rig (a bound must hold its parameter's start value), naming the field.
    pub fn check_fit(&self) -> Result<(), SettingsError> {
        self.fit.validate_given()?;
        self.fit.check_start(&self.rig, true)
    }

    /// Checks names, bounds, effects and the reading settings; every problem is one line
    /// naming the setting.
    pub fn validate(&self) -> Result<(), InputError> {
        self.check_fit()?;
        if let Some(m) = &self.map {
            ColumnMap::parse(m).map_err(|e| e.context("--map"))?;
        }
        self.input.validate()
    }

    /// The fitter's settings.
    fn fit_settings(&self) -> FitSettings {
        self.fit.clone()
    }

    /// The job file that reproduces a batch with these settings (locations left out: the
    /// same job runs on next week's folder), written as `OUTDIR/job.toml`: the fit
    /// settings as [`FitSettingsPatch::record`] gives them, then the batch's own keys.
    pub fn job_file(&self) -> String {
        #[derive(serde::Serialize)]
        struct Job<'a> {
            #[serde(flatten)]
            fit: FitSettingsPatch,
            #[serde(flatten)]
            overrides: &'a crate::trace::overrides::OverrideTexts,
            #[serde(skip_serializing_if = "Option::is_none")]
            map: Option<&'a String>,
            rig: &'a BTreeMap<String, f64>,
            #[serde(skip_serializing_if = "Option::is_none")]
            input: Option<&'a input::InputSettings>,
        }
        let job = Job {
            fit: FitSettingsPatch::record(&self.fit),
            overrides: &self.overrides,
            map: self.map.as_ref(),
            rig: &self.rig,
            input: (!self.input.is_default()).then_some(&self.input),
        };
        let body = toml::to_string(&job).expect("a job serialises");
        format!(
            "# pneuhyd calibrate job: the effective settings of this run. Rerun with\n\
             #   pneuhyd calibrate DIR --out OUTDIR --job job.toml\n\
             # (flags given with it override these values; see docs/jobs.md)\n{body}"
        )
    }

    /// SHA-256 of the settings' compact JSON.
    pub fn sha256(&self) -> String {
        crate::hash::sha256(
            serde_json::to_string(self)
                .expect("settings serialise")
                .as_bytes(),
        )
    }
}

/// The fitter's default settings (free list empty, reference rig), for help texts.
pub fn fit_defaults() -> BatchSettings {
    BatchSettings::new(vec![], &Rig::reference())
}

/// Every parameter of a rig by name.
pub fn rig_map(rig: &Rig) -> BTreeMap<String, f64> {
    rig.listed()
        .into_iter()
        .map(|(name, value)| (name.to_string(), value))
        .collect()
}

/// A calibration batch to run.
#[derive(Debug, Clone)]
pub struct Options {
    /// Directory searched (recursively) for traces (see [`input`]).
    pub dir: PathBuf,
    /// Output directory.
    pub out: PathBuf,
    /// The start rig.
    pub rig: Rig,
    /// Fit settings.
    pub settings: BatchSettings,
    /// Worker threads.
    pub jobs: usize,
    /// The share of the groups to run.
    pub shard: Shard,
    /// Skip groups whose outputs are complete under the same content key.
    pub resume: bool,
    /// Progress bars on stderr.
    pub progress: bool,
    /// What makes the exit status 3 besides failed traces (`--fail-on`).
    pub fail_on: Vec<crate::fit::Gate>,
}

/// What a batch run did.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Each group run here, in id order.
    pub runs: Vec<run::GroupRun>,
    /// Groups in the whole batch (all shards).
    pub total_groups: usize,
    /// The batch as written.
    pub batch: report::Batch,
    /// Exit status: 0 every trace fitted and no rig has a `fail_on` kind, 3 otherwise.
    pub exit: i32,
    /// Why the exit status is 3 (`failed traces`, the gates tripped), empty for 0.
    pub exit_why: Vec<String>,
}

/// Runs a batch (see the module docs) and writes its outputs under `opts.out`.
pub fn calibrate(opts: &Options) -> Result<Outcome, Error> {
    let s = &opts.settings;
    s.validate()?;
    if opts.jobs == 0 {
        return Err(InputError::new("--jobs: must be at least 1").into());
    }
    if s.rig != rig_map(&opts.rig) {
        return Err(InputError::new("settings and rig disagree (internal)").into());
    }
    let read = ReadOptions {
        p_0: opts.rig.p_0,
        map: match &s.map {
            Some(m) => ColumnMap::parse(m)?,
            None => ColumnMap::empty(),
        },
        dialect: s.input.dialect.clone(),
        format: s.input.format,
    };
    let matcher = s.input.matcher()?;
    let found = discover::discover_matching(&opts.dir, Some(&opts.out), &matcher)?;
    if found.is_empty() {
        return Err(InputError::new(format!(
            "{}: no {} trace files found (searched recursively; choose the files with --pattern)",
            opts.dir.display(),
            crate::trace::join_or(&s.input.patterns_in_force())
        ))
        .into());
    }
    let overrides = s
        .overrides
        .parse(
            &found
                .iter()
                .map(|f| PathBuf::from(&f.rel))
                .collect::<Vec<_>>(),
        )
        .map_err(|e| InputError::new(e.to_string()))?;
    if let Some(o) = overrides.iter().find(|o| o.key == "rig") {
        return Err(InputError::new(format!(
            "metadata `rig` = '{}': a batch groups its traces by the files' own `rig` \
             (or by folder, `group_by`), so it cannot be given beside them",
            crate::trace::show(&o.value)
        ))
        .into());
    }
    let plans = group::plan_by(&found, s.input.group_by);
    let mine: Vec<&group::GroupPlan> = plans.iter().filter(|g| opts.shard.owns(&g.id)).collect();
    let groups_dir = opts.out.join("groups");
    io::create_dir(&groups_dir)?;
    let settings_sha256 = s.sha256();
    let ctx = run::Context {
        rig: opts.rig,
        settings: s,
        settings_sha256: settings_sha256.clone(),
        read,
        overrides,
        groups_dir: &groups_dir,
    };
    let by_rel: BTreeMap<String, discover::Found> =
        found.into_iter().map(|f| (f.rel.clone(), f)).collect();
    let runs = run::run_groups(&mine, &by_rel, &ctx, opts.jobs, opts.resume, opts.progress)?;
    io::prune_stale_groups(&groups_dir, &mine.iter().map(|g| g.dir.as_str()).collect())?;
    let manifest = store::Manifest {
        format: store::FORMAT,
        version: env!("CARGO_PKG_VERSION").to_string(),
        settings: s.clone(),
        settings_sha256,
        shard: opts.shard,
        groups: plans.clone(),
        here: mine.iter().map(|g| g.id.clone()).collect(),
    };
    io::write_json(&opts.out.join("batch.json"), &manifest)?;
    io::write_atomic(&opts.out.join("job.toml"), s.job_file().as_bytes())?;
    let batch = report::load(std::slice::from_ref(&opts.out), opts.shard.n > 1)?;
    report::write(&batch, &opts.out)?;
    let exit_why = batch.exit_reasons(&opts.fail_on);
    Ok(Outcome {
        runs,
        total_groups: plans.len(),
        batch,
        exit: if exit_why.is_empty() { 0 } else { 3 },
        exit_why,
    })
}
