//! What a batch leaves on disk, besides the user-facing FIT.json, summary.csv and
//! report.html: the records that `--resume` and `pneuhyd report` read back.
//!
//! ```text
//! OUTDIR/batch.json                 the batch: settings, shard, every group of the batch
//! OUTDIR/groups/<g>/FIT.json        the fitter's output for the group (when it ran)
//! OUTDIR/groups/<g>/result.json     status, plain-words warnings, one row per trace
//! OUTDIR/groups/<g>/curves.json     measured and simulated channels for the plots
//! OUTDIR/groups/<g>/inputs.json     content key: written last, so its presence with a
//!                                   matching key means the group's outputs are complete
//! ```
//!
//! Non-finite numbers (an infinite standard error, say) are stored as `null`: JSON has no
//! infinity, and the report shows them as "not identifiable" or "n/a".

use super::group::GroupPlan;
use crate::fit::{FitSettings, SelectionRow, Verdict, Warning};

fn failed() -> Verdict {
    Verdict::Failed
}
use super::shard::Shard;
use std::collections::BTreeMap;

/// Version of the layout above; a record of another version is not resumed or merged.
pub const FORMAT: u32 = 1;

/// A number that may be non-finite, as stored.
pub fn num(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Everything besides the traces that decides a group's result: hashed into the resume
/// key, shown in the report so a run can be reproduced, and checked equal across shards.
///
/// The fit settings are `fit`'s own [`FitSettings`] (the effects to select among
/// included), flattened into the record (so a batch.json keeps `free`, `bounds`,
/// `method`, ... at its top level, and one from an older run, with `"method":
/// "levenberg-marquardt"`, still loads).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BatchSettings {
    /// The fit of each group.
    #[serde(flatten)]
    pub fit: FitSettings,
    /// Column map for foreign files, if given.
    pub map: Option<String>,
    /// How files are found, read and grouped (patterns, grouping, format, the CSV
    /// dialect); absent from the JSON when all are defaults.
    #[serde(
        default,
        skip_serializing_if = "super::input::InputSettings::is_default"
    )]
    pub input: super::input::InputSettings,
    /// `--no-checks`: fit traces that fail the plausibility checks
    /// ([`crate::trace::plausible`]); absent from the JSON when the checks run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub no_checks: bool,
    /// Metadata given beside the files (`valve`, `chambers`, any key but `rig`, for every
    /// trace or those a FILE pattern names; [`crate::trace::overrides`]), applied to each
    /// trace as it is read, before the checks and the fit; absent from the JSON when none
    /// is given.
    #[serde(
        default,
        skip_serializing_if = "crate::trace::overrides::OverrideTexts::is_empty"
    )]
    pub overrides: crate::trace::overrides::OverrideTexts,
    /// The start rig: every parameter (start values of the free ones, fixed values of the
    /// others).
    pub rig: BTreeMap<String, f64>,
}

/// `OUTDIR/batch.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    /// [`FORMAT`].
    pub format: u32,
    /// pneuhyd version that wrote it.
    pub version: String,
    /// The batch settings.
    pub settings: BatchSettings,
    /// SHA-256 of the settings' JSON.
    pub settings_sha256: String,
    /// The shard this OUTDIR holds.
    pub shard: Shard,
    /// Every group of the whole batch (all shards), sorted by id.
    pub groups: Vec<GroupPlan>,
    /// Ids of the groups this OUTDIR holds.
    pub here: Vec<String>,
}

/// One input file of a group.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FileInput {
    /// Relative path.
    pub file: String,
    /// SHA-256 of its bytes (empty if it could not be read).
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
}

/// `groups/<g>/inputs.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupInputs {
    /// [`FORMAT`].
    pub format: u32,
    /// The resume key: SHA-256 over version, settings, group and every file's name and
    /// content hash.
    pub key: String,
    /// Group id.
    pub group: String,
    /// SHA-256 of the settings' JSON.
    pub settings_sha256: String,
    /// pneuhyd version.
    pub version: String,
    /// The files.
    pub files: Vec<FileInput>,
}

/// Outcome of a group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupStatus {
    /// The fit converged.
    Fitted,
    /// The fit ran but did not converge.
    NotConverged,
    /// The fit returned an error or panicked.
    Failed,
    /// No trace of the group could be read.
    NoTraces,
}

impl GroupStatus {
    /// Words for the report.
    pub fn words(self) -> &'static str {
        match self {
            GroupStatus::Fitted => "fitted",
            GroupStatus::NotConverged => "did not converge",
            GroupStatus::Failed => "fit failed",
            GroupStatus::NoTraces => "no readable trace",
        }
    }
}

/// Verdict on a trace: `ok`, `fitted-with-warnings` (its rig's fit has a parameter on a
/// bound or not determined), `mismatch` (the model does not explain this trace),
/// `not-converged` (its rig's fit did not converge), `failed` (unreadable, unusable, or
/// its rig's fit failed). Records of older runs (`not_converged`, `error`) still read.
pub type RowStatus = Verdict;

/// One trace of a group, as reported.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// Relative path.
    pub file: String,
    /// SHA-256 of its bytes.
    pub sha256: String,
    /// Size in bytes.
    pub bytes: u64,
    /// Verdict.
    pub status: RowStatus,
    /// `fit` or `validation` when the fitter used it, `excluded` when the settings'
    /// `exclude_trace` left it out.
    pub role: Option<String>,
    /// Its weight in the fit when not 1 (the settings' `weight`: its noise variance
    /// divided by it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight: Option<f64>,
    /// Samples.
    pub n_samples: Option<usize>,
    /// Initial position used by the fit, m.
    pub y0: Option<f64>,
    /// Channel -> RMSE in SI.
    pub rmse: BTreeMap<String, Option<f64>>,
    /// Channel -> estimated measurement noise in SI.
    pub noise: BTreeMap<String, Option<f64>>,
    /// Pressure channel -> its sensor's constant offset the fit eliminated, Pa (FIT.json's
    /// `sensor_offset`; empty with `--absolute-pressures` and in older records).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub sensor_offset: BTreeMap<String, Option<f64>>,
    /// Why the trace failed (status error / not_converged).
    pub reason: Option<String>,
    /// Warnings about this trace (the batch's mismatch check, the fitter's per-channel
    /// ones).
    pub warnings: Vec<Warning>,
}

/// One fitted parameter, as reported.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParamDigest {
    /// Name.
    pub name: String,
    /// Estimate, SI.
    pub value: Option<f64>,
    /// Standard error (`None`: not identifiable / not finite).
    pub stderr: Option<f64>,
    /// 95 % confidence interval.
    pub ci95: [Option<f64>; 2],
    /// SI unit.
    pub unit: String,
    /// Start value.
    pub start: Option<f64>,
    /// Whether the fit worked in log space.
    pub log_space: bool,
}

/// The part of a FitOutcome that the report shows.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitDigest {
    /// Free parameters, in `--free` order.
    pub params: Vec<ParamDigest>,
    /// Names of the correlation matrix.
    pub correlation_names: Vec<String>,
    /// Correlation matrix.
    pub correlation: Vec<Vec<Option<f64>>>,
    /// Pooled position RMSE, m.
    pub rmse_position_m: Option<f64>,
    /// Whether the optimiser converged.
    pub converged: bool,
    /// Why it stopped.
    pub reason: String,
    /// Iterations.
    pub iterations: u64,
    /// Simulations.
    pub simulations: u64,
    /// Fitter version.
    pub version: String,
    /// The structure selection (`--select`): every structure fitted, in the order fitted.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub selection: Vec<SelectionRow>,
    /// Parameters that differ by trace (FIT.json's `per_trace`).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub per_trace:
        std::collections::BTreeMap<String, crate::fit::vocabulary::records::PerTraceParam>,
    /// Where a flagged fit misses and the effect closest to it (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnosis: Option<crate::fit::diagnose::Diagnosis>,
}

/// `groups/<g>/result.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GroupResult {
    /// [`FORMAT`].
    pub format: u32,
    /// Group id.
    pub group: String,
    /// Directory name.
    pub dir: String,
    /// Rig name (`None` for an ungrouped trace).
    pub rig: Option<String>,
    /// Outcome.
    pub status: GroupStatus,
    /// The verdict on the rig: the worst of its traces' and its fit's (see
    /// [`crate::fit::verdict`]).
    #[serde(default = "failed")]
    pub verdict: Verdict,
    /// The structure fitted: `base`, or `base+EFFECT+...` chosen by `--select`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub structure: Option<String>,
    /// Why the fit failed or did not converge.
    pub reason: Option<String>,
    /// The fit, if it ran.
    pub fit: Option<FitDigest>,
    /// Warnings about the group as a whole (the fitter's that name no trace; those that
    /// do are in their trace's row).
    pub warnings: Vec<Warning>,
    /// One row per trace, sorted by file.
    pub rows: Vec<Row>,
}

/// One channel of a trace for plotting (downsampled).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChannelCurve {
    /// Channel name (`position`, `p_h1`, ...).
    pub name: String,
    /// Measured values, SI (`None`: not measured at that sample).
    pub measured: Vec<Option<f64>>,
    /// Simulated with the fitted rig, SI (empty if there is no simulation).
    pub simulated: Vec<Option<f64>>,
}

/// Plot data of one trace.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TraceCurves {
    /// Relative path.
    pub file: String,
    /// Sample times, s (the selected samples).
    pub t: Vec<f64>,
    /// Channels present.
    pub channels: Vec<ChannelCurve>,
    /// Why there is no simulated curve, if there is none.
    pub note: Option<String>,
}

/// `groups/<g>/curves.json`.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Curves {
    /// [`FORMAT`].
    pub format: u32,
    /// One entry per readable trace, sorted by file.
    pub traces: Vec<TraceCurves>,
}
