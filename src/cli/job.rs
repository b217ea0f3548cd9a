//! Job files (`calibrate --job JOB.toml`, `fit --job JOB.toml`): the settings of a run in
//! one file, so that a lab reruns the same calibration every week with one command.
//!
//! A job file holds what the flags hold, under the settings' names (`max_iters` for
//! `--max-iters`); every key is optional and a flag given on the command line overrides
//! the file's value. The fit settings are the library's [`FitSettingsPatch`] (the same
//! type the flags are), the other keys are the command's own ([`CalibrateJob`],
//! [`FitJob`]). Paths in a job file are relative to the job file's folder. Unknown keys
//! are an error naming the file and the key, so a misspelt setting is never ignored.
//! `calibrate` writes the effective settings of every run as `OUTDIR/job.toml`
//! ([`crate::calibrate::BatchSettings::job_file`]), which is such a file:
//! `calibrate DIR --out OUTDIR2 --job OUTDIR/job.toml` reproduces the run. See
//! docs/jobs.md.

use crate::calibrate::input::InputSettings;
use crate::error::InputError;
use crate::fit::FitSettingsPatch;
use crate::trace::{Dialect, Format};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A `calibrate` job: the fit settings and the batch's own keys.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrateJob {
    /// The fit settings (read from the keys of [`FitSettingsPatch`]).
    #[serde(skip)]
    pub fit: FitSettingsPatch,
    /// The directory of traces (the DIR argument).
    pub dir: Option<PathBuf>,
    /// `--out`.
    pub out: Option<PathBuf>,
    /// `--map`.
    pub map: Option<String>,
    /// `--jobs` (does not change the outputs).
    pub jobs: Option<usize>,
    /// `--rig FILE`.
    pub rig_file: Option<PathBuf>,
    /// Start values of rig parameters, applied over `rig_file` (as `--set`).
    pub rig: Option<BTreeMap<String, f64>>,
    /// `--pattern`, `--group-by`, `--format` and the CSV dialect.
    pub input: Option<InputSettings>,
    /// `--valve [FILE:]V` values.
    pub valve: Vec<String>,
    /// `--chambers [FILE:]NAME` values.
    pub chambers: Vec<String>,
    /// `--meta [FILE:]KEY=VALUE` values.
    pub meta: Vec<String>,
}

/// A `fit` job: the fit settings and the fit's own keys.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitJob {
    /// The fit settings (read from the keys of [`FitSettingsPatch`]).
    #[serde(skip)]
    pub fit: FitSettingsPatch,
    /// The traces fitted jointly.
    pub traces: Vec<PathBuf>,
    /// `--validate`.
    pub validate: Vec<PathBuf>,
    /// `--out`.
    pub out: Option<PathBuf>,
    /// `--plot`.
    pub plot: Option<PathBuf>,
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

/// A job type: its own keys beside the fit settings, and its paths.
pub trait Job: serde::de::DeserializeOwned {
    /// Where the fit settings go.
    fn fit_mut(&mut self) -> &mut FitSettingsPatch;
    /// Makes the relative paths relative to `base`.
    fn resolve(&mut self, base: &Path);
}

/// Reads a job file: TOML whose fit keys are a [`FitSettingsPatch`] and whose other keys
/// are `T`'s, its relative paths resolved against its folder. A key of neither, or a
/// value of the wrong type, is an error naming the file, the line and the key.
pub fn load<T: Job>(path: &Path) -> Result<T, InputError> {
    let file = path.display().to_string();
    let text = crate::input_file::read_input(path, "the job file")?;
    let bad = |e: &dyn std::fmt::Display| {
        InputError::for_file(file.clone(), crate::params::one_line(&e.to_string()))
    };
    let table: toml::Table = toml::from_str(&text).map_err(|e| bad(&e))?;
    let keys = FitSettingsPatch::keys();
    let (fit, own): (toml::Table, toml::Table) =
        table.into_iter().partition(|(k, _)| keys.contains(k));
    let at = |key: &str, e: &dyn std::fmt::Display| {
        let line = text
            .lines()
            .position(|l| {
                let l = l.trim_start();
                l.strip_prefix(key)
                    .is_some_and(|r| r.trim_start().starts_with('='))
                    || l.starts_with(&format!("[{key}]"))
            })
            .map(|i| i + 1);
        let what = format!("`{key}`: {}", crate::params::one_line(&e.to_string()));
        match line {
            Some(n) => InputError::at_line(file.clone(), n, what),
            None => InputError::for_file(file.clone(), what),
        }
    };
    // Each key on its own first, so that an error names its key and line.
    for (k, v) in fit.iter() {
        let one: toml::Table = [(k.clone(), v.clone())].into_iter().collect();
        if let Err(e) = one.try_into::<FitSettingsPatch>() {
            return Err(at(k, &e));
        }
    }
    for (k, v) in own.iter() {
        let one: toml::Table = [(k.clone(), v.clone())].into_iter().collect();
        if let Err(e) = one.try_into::<T>() {
            return Err(at(k, &e));
        }
    }
    let mut job: T = own.try_into().map_err(|e| bad(&e))?;
    *job.fit_mut() = fit.try_into().map_err(|e| bad(&e))?;
    job.resolve(path.parent().unwrap_or(Path::new("")));
    Ok(job)
}

fn rebase(p: &mut PathBuf, base: &Path) {
    if p.is_relative() {
        *p = base.join(&*p);
    }
}

impl Job for CalibrateJob {
    fn fit_mut(&mut self) -> &mut FitSettingsPatch {
        &mut self.fit
    }

    fn resolve(&mut self, base: &Path) {
        for p in [&mut self.dir, &mut self.out, &mut self.rig_file]
            .into_iter()
            .flatten()
        {
            rebase(p, base);
        }
    }
}

impl Job for FitJob {
    fn fit_mut(&mut self) -> &mut FitSettingsPatch {
        &mut self.fit
    }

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

/// The start rig of a command: `--rig`/`--set` when `--rig` is given or the job names
/// none, else the job's rig file and values with `--set` over them.
pub fn start_rig(
    args: &super::RigArgs,
    rig_file: Option<&Path>,
    values: Option<&BTreeMap<String, f64>>,
) -> Result<crate::params::Rig, InputError> {
    if args.rig.is_some() || (rig_file.is_none() && values.is_none()) {
        return args.load();
    }
    job_rig(rig_file, values, &args.set)
}

/// A flag's values if given, else the job's.
pub fn or_job<T: Clone>(flag: &[T], job: &[T]) -> Vec<T> {
    if flag.is_empty() {
        job.to_vec()
    } else {
        flag.to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrate::BatchSettings;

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
        assert_eq!(e.line(), Some(2), "{e}");
        std::fs::write(&p, "rtol = \"small\"\n").unwrap();
        let e = load::<CalibrateJob>(&p).unwrap_err().to_string();
        assert!(e.contains("rtol"), "{e}");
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
        s.fit.weight = vec![("valve_*.csv".into(), 0.25)];
        s.input.patterns = vec!["*.tsv".into()];
        s.input.dialect.decimal_comma = true;
        s.input.dialect.delimiter = Some('\t');
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("job.toml");
        std::fs::write(&p, s.job_file()).unwrap();
        let j: CalibrateJob = load(&p).unwrap();
        let back =
            crate::fit::FitSettings::build(&s.fit, &FitSettingsPatch::default(), &j.fit).unwrap();
        assert_eq!(back, s.fit);
        assert_eq!(j.fit, FitSettingsPatch::record(&s.fit));
        assert_eq!(j.input.as_ref(), Some(&s.input));
        assert_eq!(j.rig.as_ref(), Some(&s.rig));
    }
}
