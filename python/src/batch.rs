//! `calibrate()` and `report()`: the CLI's `pneuhyd calibrate` and `pneuhyd report` on
//! the library, the GIL released while they run. `calibrate`'s keywords are the keys of
//! a calibrate job file (`crate::settings`), so the same settings give the same bytes
//! in every output as the command line.

use crate::cli::fit_flags::{self, settings_error};
use crate::cli::job::{or_job, CalibrateJob};
use crate::cli::meta_flags;
use crate::cli::outputs;
use crate::fitting::rig_keyword;
use crate::inputs::{input_err, to_py};
use crate::settings::{job_of, read_args, take, take_bool};
use pneuhyd::calibrate::input::{GroupBy, InputSettings};
use pneuhyd::calibrate::shard::Shard;
use pneuhyd::calibrate::{self, BatchSettings, Options};
use pneuhyd::error::InputError;
use pneuhyd::fit::{FitSettings, FitSettingsPatch, Gate};
use pneuhyd::trace::overrides::OverrideTexts;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::PathBuf;

/// The job keywords over the job file's (`kw`, `file`), as the flags stand over a job
/// file: each given keyword replaces the file's value. The fit settings stay apart (the
/// two patches go to `FitSettings::build`).
fn over_file(kw: CalibrateJob, file: &CalibrateJob) -> CalibrateJob {
    CalibrateJob {
        fit: kw.fit,
        dir: kw.dir.or(file.dir.clone()),
        out: kw.out.or(file.out.clone()),
        map: kw.map.or(file.map.clone()),
        jobs: kw.jobs.or(file.jobs),
        rig_file: kw.rig_file.or(file.rig_file.clone()),
        rig: kw.rig.or(file.rig.clone()),
        input: kw.input.or(file.input.clone()),
        valve: or_job(&kw.valve, &file.valve),
        chambers: or_job(&kw.chambers, &file.chambers),
        meta: or_job(&kw.meta, &file.meta),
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
    let (given, file): (CalibrateJob, CalibrateJob) = job_of(kw, "calibrate")?;
    let job = over_file(given, &file);
    let rig = crate::cli::job::job_rig(job.rig_file.as_deref(), job.rig.as_ref(), &set)
        .map_err(input_err)?;
    let mut s = BatchSettings::new(vec![], &rig);
    let base = FitSettings {
        free: calibrate::DEFAULT_FREE
            .split(',')
            .map(String::from)
            .collect(),
        ..FitSettings::default()
    };
    s.fit = fit_flags::build(&base, &file.fit, &job.fit).map_err(input_err)?;
    let gates = fit_flags::gates(&file.fit, &job.fit).map_err(input_err)?;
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
    s.overrides = OverrideTexts {
        valve: job.valve.clone(),
        chambers: job.chambers.clone(),
        rig_name: vec![],
        meta: job.meta.clone(),
    };
    if !s.overrides.is_empty() {
        // Read against the batch's files here, as the CLI does, so that a bad value is
        // named before any work.
        let found = calibrate::discover::discover_matching(
            &dir,
            Some(&out),
            &s.input.matcher().map_err(input_err)?,
        )
        .map_err(input_err)?;
        let rel: Vec<PathBuf> = found.iter().map(|f| PathBuf::from(&f.rel)).collect();
        let parsed = s
            .overrides
            .parse(&rel)
            .map_err(|e| input_err(meta_flags::override_error(e)))?;
        if parsed.iter().any(|o| o.key == "rig") {
            return Err(input_err(InputError::new(
                "meta: calibrate groups the traces by their own `rig` metadata (or by folder, \
                 group_by=\"folder\"); it cannot be given as a keyword",
            )));
        }
    }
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
    let population = take_bool(&kw, "population")?;
    // One OUTDIR, several comma-separated (as the flag), or a list.
    let population_from: Vec<PathBuf> = match kw.get_item("population_from")? {
        Some(v) if v.is_instance_of::<PyString>() => {
            kw.del_item("population_from")?;
            let text: String = v.extract()?;
            text.split(',').map(PathBuf::from).collect()
        }
        Some(v) if !v.is_none() && v.extract::<PathBuf>().is_ok() => {
            kw.del_item("population_from")?;
            vec![v.extract()?]
        }
        _ => take(&kw, "population_from")?.unwrap_or_default(),
    };
    if !population_from.is_empty() {
        // `--population-from`: no fits, the gates from `fail_on` alone, as the CLI.
        let given = FitSettingsPatch {
            fail_on: take(&kw, "fail_on")?,
            ..FitSettingsPatch::default()
        };
        let gates = fit_flags::gates(&FitSettingsPatch::default(), &given).map_err(input_err)?;
        let out = out.ok_or_else(|| {
            PyValueError::new_err(
                "population_from: give out, the directory population.json is written to",
            )
        })?;
        let d = PyDict::new(py);
        let (exit, why) = population_step(py, &population_from, &out, &gates, &d)?;
        d.set_item("exit", exit)?;
        d.set_item("exit_why", why)?;
        return Ok(d);
    }
    let opts = options(dir, out, &kw)?;
    let outcome = py.detach(|| calibrate::calibrate(&opts)).map_err(to_py)?;
    let d = PyDict::new(py);
    let mut exit = outcome.exit;
    let mut exit_why = outcome.exit_why.clone();
    if population {
        match population_step(
            py,
            std::slice::from_ref(&opts.out),
            &opts.out,
            &opts.fail_on,
            &d,
        ) {
            Ok((code, why)) => {
                exit = exit.max(code);
                exit_why.extend(why);
            }
            // As the CLI: the fits stay written, the population's error is a warning.
            Err(e) if e.is_instance_of::<PyValueError>(py) => {
                crate::cli::warn(&e.value(py).to_string());
                crate::cli::flush_warnings(py)?;
                d.set_item("population", py.None())?;
                if opts.fail_on.contains(&Gate::Outlier) {
                    exit = exit.max(3);
                    exit_why.push("outlier (the population could not be estimated)".into());
                }
            }
            Err(e) => return Err(e),
        }
    }
    d.set_item("exit", exit)?;
    d.set_item("exit_why", exit_why)?;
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

/// The population step (`--population`, `--population-from`, docs/fleet.md): reads the
/// FIT.json under `from`, writes `out/population.json` and `out/fleet.html`, sets
/// `d["population"]` to population.json's content and warns of the rigs left out and
/// the notes, as the CLI does on stderr. Returns the exit status the gates call for (3
/// with `outlier` among them and a rig flagged) and why.
fn population_step(
    py: Python<'_>,
    from: &[PathBuf],
    out: &std::path::Path,
    gates: &[Gate],
    d: &Bound<'_, PyDict>,
) -> PyResult<(i32, Vec<String>)> {
    let (p, _) = py
        .detach(|| pneuhyd::calibrate::fleet_page::estimate_and_write(from, out))
        .map_err(input_err)?;
    for e in &p.excluded {
        crate::cli::warn(&format!("population: rig {} left out: {}", e.rig, e.why));
    }
    for note in &p.notes {
        crate::cli::warn(&format!("population: {note}"));
    }
    crate::cli::flush_warnings(py)?;
    let text =
        serde_json::to_string(&p).map_err(|e| PyValueError::new_err(format!("population: {e}")))?;
    d.set_item(
        "population",
        py.import("json")?.call_method1("loads", (text,))?,
    )?;
    if gates.contains(&Gate::Outlier) && !p.outliers.is_empty() {
        let why = format!(
            "outlier ({} of {} rigs; fail_on outlier, docs/fleet.md)",
            p.outliers.len(),
            p.rigs.len()
        );
        return Ok((3, vec![why]));
    }
    Ok((0, vec![]))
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
            let given = FitSettingsPatch {
                fail_on: Some(names),
                ..FitSettingsPatch::default()
            };
            fit_flags::gates(&FitSettingsPatch::default(), &given).map_err(input_err)?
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
