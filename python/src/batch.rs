//! `calibrate()` and `report()`: the CLI's `pneuhyd calibrate` and `pneuhyd report` on
//! the library, the GIL released while they run. `calibrate`'s keywords are the keys of
//! a calibrate job file (`crate::settings`), so the same settings give the same bytes
//! in every output as the command line.

use crate::cli::fit_flags::{settings_error, JobFit};
use crate::cli::outputs;
use crate::fitting::rig_keyword;
use crate::inputs::{input_err, to_py};
use crate::settings::{job_of, read_args, take, take_bool};
use pneuhyd::calibrate::input::{GroupBy, InputSettings};
use pneuhyd::calibrate::shard::Shard;
use pneuhyd::calibrate::{self, BatchSettings, Options};
use pneuhyd::error::InputError;
use pneuhyd::fit::Gate;
use pneuhyd::job::{self, CalibrateJob};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::PathBuf;

/// The fit table of a calibrate job, as the CLI hands it to its fit flags.
fn job_fit(job: &CalibrateJob) -> JobFit<'_> {
    JobFit {
        bounds: job.bounds.as_ref(),
        method: job.method.as_ref(),
        multistart: job.multistart,
        seed: job.seed,
        absolute_pressures: job.absolute_pressures,
        profile: job.profile.as_ref(),
        noise: job.noise.as_ref(),
        rtol: job.rtol,
        max_iters: job.max_iters,
        select: job.select.as_ref(),
        select_mode: job.select_mode.as_ref(),
        fail_on: job.fail_on.as_ref(),
    }
}

/// A list keyword that may be given as one string (`pattern="*.tsv"`).
fn strings(kw: &Bound<'_, PyDict>, key: &str) -> PyResult<Vec<String>> {
    match kw.get_item(key)?.filter(|v| !v.is_none()) {
        None => Ok(vec![]),
        Some(v) if v.is_instance_of::<PyString>() => {
            kw.del_item(key)?;
            Ok(vec![v.extract()?])
        }
        Some(_) => Ok(take(kw, key)?.unwrap_or_default()),
    }
}

/// The batch options of `pneuhyd calibrate DIR --out OUT` with these keywords as its
/// flags (each keyword given, else the job file's value, else the default).
fn options(
    dir: Option<PathBuf>,
    out: Option<PathBuf>,
    kw: &Bound<'_, PyDict>,
) -> PyResult<Options> {
    rig_keyword(kw)?;
    let read = read_args(kw)?;
    let no_checks = take_bool(kw, "no_checks")?;
    let resume = take_bool(kw, "resume")?;
    let shard: Option<String> = take(kw, "shard")?;
    let set: Vec<String> = take(kw, "set")?.unwrap_or_default();
    let pattern = strings(kw, "pattern")?;
    let group_by: Option<String> = take(kw, "group_by")?;
    let job: CalibrateJob = job_of(kw, "calibrate")?;
    let rig = job::job_rig(job.rig_file.as_deref(), job.rig.as_ref(), &set).map_err(input_err)?;
    let free = match &job.free {
        Some(f) => f.clone(),
        None => calibrate::DEFAULT_FREE
            .split(',')
            .map(String::from)
            .collect(),
    };
    let jf = job_fit(&job);
    let flags = crate::cli::no_fit_flags();
    let mut s = BatchSettings::new(vec![], &rig);
    s.fit = flags.settings(free, &jf).map_err(input_err)?;
    s.select = flags.select(&jf).map_err(input_err)?;
    let gates = flags.fail_on(&jf).map_err(input_err)?;
    s.map = job.map.clone();
    s.no_checks = no_checks;
    let base = job.input.clone().unwrap_or_default();
    s.input = InputSettings {
        patterns: if pattern.is_empty() {
            base.patterns
        } else {
            pattern
        },
        group_by: match &group_by {
            Some(g) => GroupBy::parse(g).map_err(input_err)?,
            None => base.group_by,
        },
        format: read.format(base.format).map_err(input_err)?,
        dialect: read.dialect(base.dialect).map_err(input_err)?,
    };
    s.check_fit().map_err(|e| input_err(settings_error(e)))?;
    s.validate().map_err(input_err)?;
    let shard = match &shard {
        Some(x) => Shard::parse(x).map_err(input_err)?,
        None => Shard::ALL,
    };
    let jobs = match job.jobs {
        Some(0) => return Err(PyValueError::new_err("jobs: must be at least 1")),
        Some(n) => {
            pneuhyd::limits::count("jobs", n, pneuhyd::limits::MAX_JOBS).map_err(input_err)?
        }
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let dir = dir.or(job.dir.clone()).ok_or_else(|| {
        PyValueError::new_err("calibrate: give the dir of traces (or `dir` in the job file)")
    })?;
    let out = out.or(job.out.clone()).ok_or_else(|| {
        PyValueError::new_err("out: give the output directory (or `out` in the job file)")
    })?;
    if !dir.is_dir() {
        return Err(input_err(InputError::new(format!(
            "{}: no such directory (calibrate takes the directory that holds the traces)",
            dir.display()
        ))));
    }
    outputs::check_out_dir(
        outputs::Output {
            flag: "out",
            path: &out,
        },
        &dir,
    )
    .map_err(input_err)?;
    Ok(Options {
        dir,
        out,
        rig,
        settings: s,
        jobs,
        shard,
        resume,
        progress: false,
        fail_on: gates,
    })
}

/// Fits every trace under `dir`, one joint fit per rig, and writes `out/summary.csv`,
/// `out/report.html`, `out/job.toml` and one FIT.json per group: `pneuhyd calibrate`.
/// Every other keyword is a flag of `pneuhyd calibrate` under its job-file name
/// (docs/jobs.md): the fit settings (`free`, `select`, `fail_on`, ...), `jobs`, `map`,
/// `rig`/`set`, `job`, and `pattern`, `group_by`, `format`, `delimiter`, ...,
/// `no_checks`, `resume`, `shard`. Returns a dict with `exit` (0, or 3 when some traces
/// failed or a rig has a `fail_on` kind), `exit_why` and `groups` (id, status, verdict,
/// traces, errors, skipped). The GIL is released while it runs.
#[pyfunction]
#[pyo3(name = "calibrate", signature = (dir=None, out=None, **settings))]
pub fn calibrate_dir<'py>(
    py: Python<'py>,
    dir: Option<PathBuf>,
    out: Option<PathBuf>,
    settings: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let kw = match settings {
        Some(d) => d.copy()?,
        None => PyDict::new(py),
    };
    let opts = options(dir, out, &kw)?;
    let outcome = py.detach(|| calibrate::calibrate(&opts)).map_err(to_py)?;
    let d = PyDict::new(py);
    d.set_item("exit", outcome.exit)?;
    d.set_item("exit_why", outcome.exit_why.clone())?;
    let mut groups = vec![];
    for r in &outcome.runs {
        let g = PyDict::new(py);
        g.set_item("id", &r.id)?;
        g.set_item("status", r.status.words())?;
        g.set_item(
            "verdict",
            crate::fitting::enum_member(py, "Status", r.verdict.word())?,
        )?;
        g.set_item("traces", r.traces)?;
        g.set_item("errors", r.errors)?;
        g.set_item("skipped", r.skipped)?;
        groups.push(g);
    }
    d.set_item("groups", groups)?;
    d.set_item("total_groups", outcome.total_groups)?;
    Ok(d)
}

/// Merges the outputs of `calibrate(shard=...)` runs into one summary.csv and
/// report.html: `pneuhyd report`. Returns the exit status (0; 3 when some traces failed,
/// a rig has a `fail_on` kind or, with `partial`, a shard is missing).
#[pyfunction]
#[pyo3(signature = (outdirs, *, out=None, partial=false, fail_on=None))]
pub fn report(
    py: Python<'_>,
    outdirs: Vec<PathBuf>,
    out: Option<PathBuf>,
    partial: bool,
    fail_on: Option<Vec<String>>,
) -> PyResult<i32> {
    if outdirs.is_empty() {
        return Err(PyValueError::new_err(
            "outdirs: give at least one calibrate output directory",
        ));
    }
    let gates = match fail_on.filter(|f| !f.is_empty()) {
        None => Gate::DEFAULT.to_vec(),
        Some(names) => {
            let jf = JobFit {
                fail_on: Some(&names),
                ..JobFit::default()
            };
            crate::cli::no_fit_flags().fail_on(&jf).map_err(input_err)?
        }
    };
    let batch = calibrate::report::load(&outdirs, partial).map_err(input_err)?;
    let out = out.unwrap_or_else(|| outdirs[0].clone());
    py.detach(|| calibrate::report::write(&batch, &out))
        .map_err(input_err)?;
    let mut code = batch.exit_code(&gates);
    if !batch.missing.is_empty() {
        code = pneuhyd::error::exit::BATCH_PROBLEMS;
    }
    Ok(code)
}
