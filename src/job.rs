//! Job files (`calibrate --job JOB.toml`, `fit --job JOB.toml`): the settings of a run in
//! one file, so that a lab reruns the same calibration every week with one command.
//!
//! A job file holds what the flags hold, under the flags' names (`max_iters` for
//! `--max-iters`); every key is optional and a flag given on the command line overrides
//! the file's value. Paths in a job file are relative to the job file's folder. Unknown
//! keys are an error naming the file and the key, so a misspelt setting is never ignored.
//! `calibrate` writes the effective settings of every run as `OUTDIR/job.toml`, which is
//! such a file: `calibrate DIR --out OUTDIR2 --job OUTDIR/job.toml` reproduces the run.
//! See docs/jobs.md.

use crate::calibrate::input::InputSettings;
use crate::calibrate::BatchSettings;
use crate::error::InputError;
use crate::trace::{Dialect, Format};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A `calibrate` job.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrateJob {
    /// The directory of traces (the DIR argument).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dir: Option<PathBuf>,
    /// `--out`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out: Option<PathBuf>,
    /// `--free`, in order.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub free: Option<Vec<String>>,
    /// `--bounds NAME=LO:HI`, as `NAME = [LO, HI]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bounds: Option<BTreeMap<String, [f64; 2]>>,
    /// `--method`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
    /// `--multistart`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub multistart: Option<usize>,
    /// `--seed`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// `--absolute-pressures`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub absolute_pressures: Option<bool>,
    /// `--noise CHANNEL=SIGMA`, as `CHANNEL = SIGMA`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<BTreeMap<String, f64>>,
    /// `--select`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub select: Option<Vec<String>>,
    /// `--select-mode`: screen or full.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub select_mode: Option<String>,
    /// `--fail-on` (does not change the outputs, only the exit status).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fail_on: Option<Vec<String>>,
    /// `--rtol`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// `--max-iters`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_iters: Option<usize>,
    /// `--profile`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub profile: Option<Vec<String>>,
    /// `--map`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map: Option<String>,
    /// `--jobs` (does not change the outputs).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub jobs: Option<usize>,
    /// `--rig FILE`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig_file: Option<PathBuf>,
    /// Start values of rig parameters, applied over `rig_file` (as `--set`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig: Option<BTreeMap<String, f64>>,
    /// `--pattern`, `--group-by`, `--format` and the CSV dialect.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input: Option<InputSettings>,
}

/// A `fit` job.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitJob {
    /// The traces fitted jointly.
    pub traces: Vec<PathBuf>,
    /// `--validate`.
    pub validate: Vec<PathBuf>,
    /// `--out`.
    pub out: Option<PathBuf>,
    /// `--plot`.
    pub plot: Option<PathBuf>,
    /// `--free`.
    pub free: Option<Vec<String>>,
    /// `--bounds NAME=LO:HI`, as `NAME = [LO, HI]`.
    pub bounds: Option<BTreeMap<String, [f64; 2]>>,
    /// `--method`: lm or nelder-mead.
    pub method: Option<String>,
    /// `--multistart`.
    pub multistart: Option<usize>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// `--absolute-pressures`.
    pub absolute_pressures: Option<bool>,
    /// `--profile`.
    pub profile: Option<Vec<String>>,
    /// `--noise CHANNEL=SIGMA`, as `CHANNEL = SIGMA`.
    pub noise: Option<BTreeMap<String, f64>>,
    /// `--select`.
    pub select: Option<Vec<String>>,
    /// `--select-mode`: screen or full.
    pub select_mode: Option<String>,
    /// `--fail-on`.
    pub fail_on: Option<Vec<String>>,
    /// `--rtol`.
    pub rtol: Option<f64>,
    /// `--max-iters`.
    pub max_iters: Option<usize>,
    /// `--map`.
    pub map: Option<String>,
    /// `--rig FILE`.
    pub rig_file: Option<PathBuf>,
    /// Rig parameter values (as `--set`).
    pub rig: Option<BTreeMap<String, f64>>,
    /// `--format`.
    pub format: Option<Format>,
    /// The CSV dialect (`--delimiter`, ...).
    pub dialect: Option<Dialect>,
    /// `--valve [FILE:]V` values.
    pub valve: Vec<String>,
    /// `--chambers [FILE:]NAME` values.
    pub chambers: Vec<String>,
    /// `--rig-name [FILE:]NAME` values.
    pub rig_name: Vec<String>,
    /// `--meta [FILE:]KEY=VALUE` values.
    pub meta: Vec<String>,
}

/// Reads a job file: TOML of type `T`, its relative paths resolved against its folder.
pub fn load<T: serde::de::DeserializeOwned + Resolve>(path: &Path) -> Result<T, InputError> {
    let text = crate::input_file::read_text(path).map_err(|e| {
        InputError::for_file(
            path.display().to_string(),
            format!("cannot read the job file: {e}"),
        )
    })?;
    let mut job: T = toml::from_str(&text).map_err(|e| {
        InputError::for_file(
            path.display().to_string(),
            crate::params::one_line(&e.to_string()),
        )
    })?;
    let base = path.parent().unwrap_or(Path::new(""));
    job.resolve(base);
    Ok(job)
}

/// Paths in a job file are relative to the file's folder.
pub trait Resolve {
    /// Makes the relative paths relative to `base`.
    fn resolve(&mut self, base: &Path);
}

fn rebase(p: &mut PathBuf, base: &Path) {
    if p.is_relative() {
        *p = base.join(&*p);
    }
}

impl Resolve for CalibrateJob {
    fn resolve(&mut self, base: &Path) {
        for p in [&mut self.dir, &mut self.out, &mut self.rig_file]
            .into_iter()
            .flatten()
        {
            rebase(p, base);
        }
    }
}

impl Resolve for FitJob {
    fn resolve(&mut self, base: &Path) {
        for p in self
            .traces
            .iter_mut()
            .chain(self.validate.iter_mut())
            .chain(
                [&mut self.out, &mut self.plot, &mut self.rig_file]
                    .into_iter()
                    .flatten(),
            )
        {
            rebase(p, base);
        }
    }
}

/// The start rig a job names: `rig_file` (else the reference rig), its `[rig]` values
/// over it, then the command line's `--set` overrides over both. (Used when `--rig` is
/// not given; `--rig` replaces the job's rig entirely.)
pub fn job_rig(
    rig_file: Option<&Path>,
    values: Option<&BTreeMap<String, f64>>,
    set: &[String],
) -> Result<crate::params::Rig, InputError> {
    let mut rig = match rig_file {
        Some(p) => crate::rig_file::load(p)?,
        None => crate::params::Rig::reference(),
    };
    for (k, v) in values.into_iter().flatten() {
        rig.set(k, *v).map_err(|e| e.context("job file, [rig]"))?;
    }
    rig.apply_overrides(set)?;
    Ok(rig)
}

/// `NAME = [LO, HI]` tables as bounds.
pub fn bounds_of(t: &BTreeMap<String, [f64; 2]>) -> Vec<(String, f64, f64)> {
    t.iter()
        .map(|(n, [lo, hi])| (n.clone(), *lo, *hi))
        .collect()
}

/// The job file that reproduces a batch with these settings (locations left out: the
/// same job runs on next week's folder). Written as `OUTDIR/job.toml`.
pub fn record(s: &BatchSettings) -> String {
    let job = CalibrateJob {
        free: Some(s.fit.free.clone()),
        bounds: (!s.fit.bounds.is_empty()).then(|| {
            s.fit
                .bounds
                .iter()
                .map(|(n, lo, hi)| (n.clone(), [*lo, *hi]))
                .collect()
        }),
        method: Some(s.fit.method.name().to_string()),
        multistart: Some(s.fit.multistart),
        seed: Some(s.fit.seed),
        absolute_pressures: (!s.fit.sensor_offsets).then_some(true),
        noise: (!s.fit.noise.is_empty()).then(|| s.fit.noise.iter().cloned().collect()),
        rtol: Some(s.fit.rtol),
        max_iters: Some(s.fit.max_iters),
        profile: (!s.fit.profile.is_empty()).then(|| s.fit.profile.clone()),
        select: (!s.select.is_empty()).then(|| s.select.clone()),
        select_mode: (!s.select.is_empty()).then(|| s.fit.select_mode.name().to_string()),
        map: s.map.clone(),
        input: (!s.input.is_default()).then(|| s.input.clone()),
        rig: Some(s.rig.clone()),
        ..CalibrateJob::default()
    };
    let body = toml::to_string(&job).expect("a job serialises");
    format!(
        "# pneuhyd calibrate job: the effective settings of this run. Rerun with\n\
         #   pneuhyd calibrate DIR --out OUTDIR --job job.toml\n\
         # (flags given with it override these values; see docs/jobs.md)\n{body}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_and_bad_types_name_the_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("job.toml");
        std::fs::write(&p, "free = [\"c_eta\"]\nmultistarts = 2\n").unwrap();
        let e = load::<CalibrateJob>(&p).unwrap_err();
        assert_eq!(e.file(), Some(p.display().to_string().as_str()), "{e}");
        assert!(
            e.to_string().contains("job.toml") && e.to_string().contains("multistarts"),
            "{e}"
        );
        std::fs::write(&p, "rtol = \"small\"\n").unwrap();
        assert!(load::<CalibrateJob>(&p)
            .unwrap_err()
            .to_string()
            .contains("rtol"));
        std::fs::write(&p, "dir = \"traces\"\n[input]\ngroup_by = \"folder\"\n").unwrap();
        let j = load::<CalibrateJob>(&p).unwrap();
        assert_eq!(j.dir.unwrap(), dir.path().join("traces"));
        assert_eq!(
            j.input.unwrap().group_by,
            crate::calibrate::input::GroupBy::Folder
        );
    }

    #[test]
    fn a_recorded_job_reads_back_to_the_same_settings() {
        let mut s = BatchSettings::new(
            vec!["c_eta".into(), "e_oil".into()],
            &crate::params::Rig::reference(),
        );
        s.fit.bounds = vec![("c_eta".into(), 50.0, 2000.0)];
        s.input.patterns = vec!["*.tsv".into()];
        s.input.dialect.decimal_comma = true;
        s.input.dialect.delimiter = Some('\t');
        let text = record(&s);
        let j: CalibrateJob = toml::from_str(&text).unwrap();
        assert_eq!(j.free.as_ref(), Some(&s.fit.free));
        assert_eq!(bounds_of(j.bounds.as_ref().unwrap()), s.fit.bounds);
        assert_eq!(j.input.as_ref(), Some(&s.input));
        assert_eq!(j.rig.as_ref(), Some(&s.rig));
        assert_eq!(j.rtol, Some(s.fit.rtol));
    }
}
