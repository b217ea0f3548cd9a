//! `fit()` and its `FitResult`: the CLI's `pneuhyd fit` with the same settings, the same
//! outcome (`to_json()` is FIT.json) and the GIL released while it runs.

use crate::cli::fit_flags::{self, settings_error};
use crate::cli::job::{or_job, FitJob};
use crate::cli::{meta_flags, outputs};
use crate::inputs::{input_err, on_threads, to_py};
use crate::settings::{job_of, read_args, take, take_bool};
use crate::traces::PyTrace;
use numpy::PyArray2;
use pneuhyd::error::InputError;
use pneuhyd::fit::{self, FitOutcome, FitSettings, Gate};
use pneuhyd::limits;
use pneuhyd::params::Rig;
use pneuhyd::trace::overrides::{self, Override};
use pneuhyd::trace::{read_trace, ColumnMap, ReadOptions, Trace};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The outcome of a fit (what FIT.json holds).
#[pyclass(name = "FitResult", module = "pneuhyd")]
pub struct PyFitResult {
    pub outcome: FitOutcome,
    /// The `fail_on` kinds the fit has (what makes `pneuhyd fit` exit with status 3).
    pub tripped: Vec<Gate>,
}

#[pymethods]
impl PyFitResult {
    /// Fitted parameters: name → {"value", "stderr", "ci95": (lo, hi), "unit"}.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, p) in &self.outcome.params {
            let e = PyDict::new(py);
            e.set_item("value", p.value)?;
            e.set_item("stderr", p.stderr)?;
            e.set_item("ci95", (p.ci95[0], p.ci95[1]))?;
            e.set_item("unit", &p.unit)?;
            e.set_item("ci95_method", p.ci95_method.word())?;
            d.set_item(name, e)?;
        }
        Ok(d)
    }

    /// Correlation of the fitted parameters: {"names": [...], "matrix": ndarray}.
    #[getter]
    fn correlation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.outcome.correlation;
        let d = PyDict::new(py);
        d.set_item("names", c.names.clone())?;
        d.set_item("matrix", PyArray2::from_vec2(py, &c.matrix)?)?;
        Ok(d)
    }

    /// Everything to read before trusting the numbers: `FitWarning`s with a typed `kind`
    /// (`pneuhyd.WarningKind`), the `parameter`, `trace` and `channel` concerned (or
    /// None), the number behind it (`value`), the advised change (`hint`) and `message`.
    #[getter]
    fn warnings(&self, py: Python<'_>) -> PyResult<Vec<PyFitWarning>> {
        self.outcome
            .warnings
            .iter()
            .map(|w| PyFitWarning::of(py, w))
            .collect()
    }

    /// The fit's verdict (`pneuhyd.Status`, a str enum: "ok", "fitted-with-warnings",
    /// "mismatch", "not-converged", "failed"), from the library's one table of what each
    /// warning kind implies: FIT.json's `status`.
    #[getter]
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        enum_member(py, "Status", self.outcome.status.word())
    }

    /// The `fail_on` kinds this fit has (`mismatch`, `bound`, `undetermined`,
    /// `not-converged`): why `pneuhyd fit` with the same settings exits with status 3.
    #[getter]
    fn failed_on(&self) -> Vec<&'static str> {
        self.tripped.iter().map(|g| g.name()).collect()
    }

    /// The exit status `pneuhyd fit` ends with on this fit: 0, or 3 when it has a
    /// `fail_on` kind.
    #[getter]
    fn exit_status(&self) -> i32 {
        if self.tripped.is_empty() {
            0
        } else {
            pneuhyd::error::exit::BATCH_PROBLEMS
        }
    }

    /// The structures compared by `select` (empty without it), as the table `pneuhyd fit`
    /// prints.
    fn selection_table(&self) -> String {
        fit::select::table(&self.outcome.selection)
    }

    /// Whether the solver met its convergence test.
    #[getter]
    fn converged(&self) -> bool {
        self.outcome.converged
    }

    /// The full fitted rig (every parameter name → value), usable as `rig=`.
    #[getter]
    fn rig(&self) -> BTreeMap<String, f64> {
        self.outcome.rig.clone()
    }

    /// Residual variance in units of the noise variance (≈ 1 for a right model).
    #[getter]
    fn residual_variance(&self) -> f64 {
        self.outcome.residual_variance
    }

    /// RMSE of the position over all traces, m.
    #[getter]
    fn rmse_position_m(&self) -> f64 {
        self.outcome.rmse_position_m
    }

    /// Per-trace quality: list of dicts with `source`, the fitted `y0` (and
    /// `y0_stderr`), `n_samples`, `rmse` and `noise` (channel → SI value), and
    /// `sensor_offset` (pressure channel → its eliminated offset, measured − model, Pa).
    #[getter]
    fn traces<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.outcome
            .traces
            .iter()
            .map(|t| {
                let d = PyDict::new(py);
                d.set_item("source", &t.source)?;
                d.set_item("y0", t.y0)?;
                d.set_item("y0_stderr", t.y0_stderr)?;
                d.set_item("n_samples", t.n_samples)?;
                d.set_item("rmse", t.rmse.clone())?;
                d.set_item("noise", t.noise.clone())?;
                d.set_item("sensor_offset", t.sensor_offset.clone())?;
                Ok(d)
            })
            .collect()
    }

    /// FIT.json's text, byte for byte what `pneuhyd fit --out` writes.
    fn to_json(&self) -> PyResult<String> {
        let mut s = fit::to_json_string(&self.outcome).map_err(input_err)?;
        s.push('\n');
        Ok(s)
    }

    /// The text report `pneuhyd fit` prints.
    fn report(&self) -> String {
        fit::report::text(&self.outcome, None)
    }

    /// Writes FIT.json atomically.
    fn write(&self, path: PathBuf) -> PyResult<()> {
        fit::write_fit_json(&path, &self.outcome).map_err(input_err)
    }

    fn __repr__(&self) -> String {
        let names: Vec<&str> = self.outcome.params.keys().map(|s| s.as_str()).collect();
        format!(
            "FitResult({}, status={}, residual_variance={:.4})",
            names.join(", "),
            self.outcome.status.word(),
            self.outcome.residual_variance
        )
    }
}

/// A member of the Python enum `pneuhyd.NAME` by its value (the enums are built in
/// `pneuhyd/__init__.py` from the library's tables, `crate::vocabulary`).
pub fn enum_member<'py>(py: Python<'py>, name: &str, value: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("pneuhyd")?.getattr(name)?.call1((value,))
}

/// One warning of a fit: FIT.json's warning object, typed.
#[pyclass(name = "FitWarning", module = "pneuhyd", frozen)]
pub struct PyFitWarning {
    kind: Py<PyAny>,
    #[pyo3(get)]
    parameter: Option<String>,
    #[pyo3(get)]
    trace: Option<String>,
    #[pyo3(get)]
    channel: Option<String>,
    #[pyo3(get)]
    value: Option<f64>,
    #[pyo3(get)]
    hint: Option<String>,
    #[pyo3(get)]
    message: String,
}

impl PyFitWarning {
    fn of(py: Python<'_>, w: &fit::Warning) -> PyResult<PyFitWarning> {
        Ok(PyFitWarning {
            kind: enum_member(py, "WarningKind", crate::vocabulary::kind_word(w.kind))?.unbind(),
            parameter: w.parameter.clone(),
            trace: w.trace.clone(),
            channel: w.channel.clone(),
            value: w.value,
            hint: w.hint.as_ref().map(|h| h.to_string()),
            message: w.text.clone(),
        })
    }
}

#[pymethods]
impl PyFitWarning {
    /// What the warning is about (`pneuhyd.WarningKind`, a str enum).
    #[getter]
    fn kind(&self, py: Python<'_>) -> Py<PyAny> {
        self.kind.clone_ref(py)
    }

    /// The status this kind of warning makes a fit at least (`pneuhyd.Status`).
    #[getter]
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let word: String = self.kind.bind(py).getattr("value")?.extract()?;
        enum_member(py, "Status", crate::vocabulary::kind_verdict(&word).word())
    }

    fn __str__(&self) -> String {
        self.message.clone()
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let kind: String = self.kind.bind(py).getattr("value")?.extract()?;
        Ok(format!("FitWarning({kind}: {})", self.message))
    }
}

/// The traces of `items` (paths, read as `pneuhyd fit` reads them, or `Trace`s), each
/// with the path the metadata overrides designate it by (a `Trace`'s `source`).
fn traces_from(items: &Bound<'_, PyAny>) -> PyResult<Vec<(PathBuf, Option<Trace>)>> {
    let mut out = vec![];
    for item in items.try_iter()? {
        let item = item?;
        if let Ok(t) = item.cast::<PyTrace>() {
            let t = t.borrow().inner.clone();
            out.push((PathBuf::from(&t.source), Some(t)));
            continue;
        }
        let path: PathBuf = item.extract().map_err(|_| {
            PyValueError::new_err("traces: each item must be a path or a pneuhyd.Trace")
        })?;
        out.push((path, None));
    }
    Ok(out)
}

/// Reads the traces (paths read side by side as `pneuhyd fit` reads them; `Trace`s taken
/// as they are), applies the metadata overrides and runs the checks before a fit.
fn read_all(
    items: &[(PathBuf, Option<Trace>)],
    opts: &ReadOptions,
    meta: &[Override],
    checks: bool,
    stroke: f64,
) -> Result<Vec<Trace>, InputError> {
    if items.iter().all(|(_, t)| t.is_none()) {
        let paths: Vec<PathBuf> = items.iter().map(|(p, _)| p.clone()).collect();
        return meta_flags::read_traces(&paths, opts, meta, checks, stroke);
    }
    let paths: Vec<PathBuf> = items.iter().map(|(p, _)| p.clone()).collect();
    let mut traces = items
        .iter()
        .map(|(p, t)| match t {
            Some(t) => Ok(t.clone()),
            None => read_trace(p, opts),
        })
        .collect::<Result<Vec<_>, _>>()?;
    overrides::apply(meta, &paths, &mut traces)?;
    if checks {
        for t in &traces {
            for w in pneuhyd::trace::plausible::require(t, stroke)? {
                crate::cli::warn(&format!("pneuhyd: warning: {w}"));
            }
        }
    }
    Ok(traces)
}

/// The job keywords over the job file's (`kw`, `file`), as the flags stand over a job
/// file: each given keyword replaces the file's value. The fit settings stay apart (the
/// two patches go to `FitSettings::build`).
fn over_file(kw: FitJob, file: &FitJob) -> FitJob {
    FitJob {
        fit: kw.fit,
        traces: or_job(&kw.traces, &file.traces),
        validate: or_job(&kw.validate, &file.validate),
        out: kw.out.or(file.out.clone()),
        plot: kw.plot.or(file.plot.clone()),
        map: kw.map.or(file.map.clone()),
        rig_file: kw.rig_file.or(file.rig_file.clone()),
        rig: kw.rig.or(file.rig.clone()),
        format: kw.format.or(file.format),
        dialect: kw.dialect.or(file.dialect.clone()),
        valve: or_job(&kw.valve, &file.valve),
        chambers: or_job(&kw.chambers, &file.chambers),
        rig_name: or_job(&kw.rig_name, &file.rig_name),
        meta: or_job(&kw.meta, &file.meta),
    }
}

/// `rig=` as a job key: a dict is the job's `rig` values, a path its `rig_file`.
pub fn rig_keyword(kw: &Bound<'_, PyDict>) -> PyResult<()> {
    if let Some(r) = kw.get_item("rig")?.filter(|r| !r.is_none()) {
        if !r.is_instance_of::<PyDict>() {
            let p: PathBuf = r.extract().map_err(|_| {
                PyValueError::new_err(
                    "rig: expected a dict of parameters or the path of a rig TOML file or FIT.json",
                )
            })?;
            kw.del_item("rig")?;
            kw.set_item("rig_file", p)?;
        }
    }
    Ok(())
}

/// Identifies the `free` parameters from `traces` (paths or `Trace`s, one shared rig):
/// `pneuhyd fit` with the same settings. Every other keyword is a key of a fit job file
/// (docs/jobs.md) under its name, with its default; see the module docs of
/// `crate::settings`. The GIL is released while it runs.
#[pyfunction]
#[pyo3(name = "fit", signature = (traces=None, free=None, *, validate=None, threads=None, **settings))]
pub fn fit_traces(
    py: Python<'_>,
    traces: Option<Bound<'_, PyAny>>,
    free: Option<Bound<'_, PyAny>>,
    validate: Option<Bound<'_, PyAny>>,
    threads: Option<usize>,
    settings: Option<Bound<'_, PyDict>>,
) -> PyResult<PyFitResult> {
    let kw = match settings {
        Some(d) => d.copy()?,
        None => PyDict::new(py),
    };
    if let Some(f) = free {
        kw.set_item("free", f)?;
    }
    rig_keyword(&kw)?;
    let read = read_args(&kw)?;
    let checks = !take_bool(&kw, "no_checks")?;
    let set: Vec<String> = take(&kw, "set")?.unwrap_or_default();
    let (given, file): (FitJob, FitJob) = job_of(&kw, "fit")?;
    let job = over_file(given, &file);
    let rig: Rig = crate::cli::job::job_rig(job.rig_file.as_deref(), job.rig.as_ref(), &set)
        .map_err(input_err)?;
    if job
        .fit
        .free
        .as_ref()
        .or(file.fit.free.as_ref())
        .is_none_or(|f| f.iter().all(|n| n.trim().is_empty()))
    {
        return Err(PyValueError::new_err(
            "free: name the parameters to fit (or `free` in the job file)",
        ));
    }
    let fit_settings =
        fit_flags::build(&FitSettings::default(), &file.fit, &job.fit).map_err(input_err)?;
    let gates = fit_flags::gates(&file.fit, &job.fit).map_err(input_err)?;
    fit_settings
        .check_start(&pneuhyd::calibrate::rig_map(&rig), false)
        .map_err(|e| input_err(settings_error(e)))?;
    let opts = ReadOptions {
        p_0: rig.p_0,
        map: match &job.map {
            Some(m) => ColumnMap::parse(m).map_err(|e| input_err(e.context("--map")))?,
            None => ColumnMap::empty(),
        },
        dialect: read
            .dialect(job.dialect.clone().unwrap_or_default())
            .map_err(input_err)?,
        format: read.format(job.format).map_err(input_err)?,
    };
    let effects = fit::select::parse_effects(&fit_settings.select).map_err(input_err)?;
    let given = match traces.filter(|t| !t.is_none()) {
        Some(t) if t.is_instance_of::<PyString>() => {
            return Err(PyValueError::new_err(
                "traces: expected a list of paths or Traces, not one string",
            ))
        }
        Some(t) => traces_from(&t)?,
        None => job.traces.iter().map(|p| (p.clone(), None)).collect(),
    };
    if given.is_empty() {
        return Err(PyValueError::new_err(
            "traces: give at least one trace (or `traces` in the job file)",
        ));
    }
    let checked = match validate.filter(|v| !v.is_none()) {
        Some(v) => traces_from(&v)?,
        None => job.validate.iter().map(|p| (p.clone(), None)).collect(),
    };
    check_files(&given, &checked, &job)?;
    let all_paths: Vec<PathBuf> = given
        .iter()
        .chain(&checked)
        .map(|(p, _)| p.clone())
        .collect();
    let meta = meta_flags::MetaArgs {
        valve: job.valve.clone(),
        chambers: job.chambers.clone(),
        rig_name: job.rig_name.clone(),
        meta: job.meta.clone(),
    }
    .parse(&all_paths)
    .map_err(input_err)?;
    // Read and checked with the GIL released too: the checks walk every sample.
    let read = py.detach(|| -> Result<_, InputError> {
        let fitted = read_all(&given, &opts, &meta, checks, rig.stroke)?;
        let validation = read_all(&checked, &opts, &meta, checks, rig.stroke)?;
        Ok((fitted, validation))
    });
    crate::cli::flush_warnings(py)?;
    let (fitted, validation) = read.map_err(input_err)?;
    fit_settings
        .choose_traces(&fitted)
        .map_err(|e| input_err(settings_error(e)))?;
    for t in fitted.iter().chain(&validation) {
        pneuhyd::trace::limits::replay_span(t).map_err(input_err)?;
    }
    let rows: usize = fitted.iter().chain(&validation).map(Trace::len).sum();
    limits::fit_size(rows, fit_settings.free.len()).map_err(|e| input_err(e.context("fit")))?;
    pneuhyd::trace::limits::fit_memory(&fitted, fit_settings.free.len())
        .map_err(|e| input_err(e.context("fit")))?;
    for tr in &validation {
        fit::replay_law(tr).map_err(input_err)?;
    }
    let outcome = py.detach(|| {
        on_threads(threads, || {
            fit::fit_and_validate(&rig, &fitted, &validation, &fit_settings, &effects, None)
        })
    })?;
    let outcome = outcome.map_err(to_py)?;
    if let Some(p) = &job.out {
        fit::write_fit_json(p, &outcome).map_err(input_err)?;
    }
    if let Some(p) = &job.plot {
        let on = pneuhyd::rig_file::fitted_on(rig, &outcome).map_err(input_err)?;
        let mut all = fitted.clone();
        all.extend(validation.iter().cloned());
        let mut fits = outcome.traces.clone();
        fits.extend(outcome.validation.iter().cloned());
        fit::report::plot_fit(p, &on, &all, &fits, fit_settings.sensor_offsets).map_err(to_py)?;
    }
    let tripped = gates
        .into_iter()
        .filter(|g| g.trips(outcome.converged, &outcome.warnings))
        .collect();
    Ok(PyFitResult { outcome, tripped })
}

/// As `pneuhyd fit`: outputs (`out`, `plot`) that would overwrite an input or each other,
/// and a trace file given twice, are refused before any work.
fn check_files(
    given: &[(PathBuf, Option<Trace>)],
    checked: &[(PathBuf, Option<Trace>)],
    job: &FitJob,
) -> PyResult<()> {
    let mut inputs: Vec<&Path> = given
        .iter()
        .chain(checked)
        .filter(|(_, t)| t.is_none())
        .map(|(p, _)| p.as_path())
        .collect();
    inputs.extend(job.rig_file.as_deref());
    let mut outs = vec![];
    if let Some(p) = &job.out {
        outs.push(outputs::Output {
            flag: "out",
            path: p,
        });
    }
    if let Some(p) = &job.plot {
        outs.push(outputs::Output {
            flag: "plot",
            path: p,
        });
    }
    outputs::check_files(&inputs, &outs).map_err(input_err)?;
    outputs::check_distinct_inputs(&inputs).map_err(input_err)
}
