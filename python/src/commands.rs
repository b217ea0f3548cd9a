//! `synth()`, `check()`, `plan()` and the exports: the CLI's `pneuhyd synth`, `check`,
//! `plan` and `export fmu|st|c|rig` on the library, with the CLI's defaults. Outputs are
//! checked against the inputs before any work and written atomically, as the CLI does.

use crate::cli::{meta_flags, outputs};
use crate::inputs::{experiment_from, input_err, on_threads, rig_from, rig_with_set, to_py};
use crate::traces::PyTrace;
use pneuhyd::design::check::{achieved, Prediction};
use pneuhyd::error::InputError;
use pneuhyd::experiment::Experiment;
use pneuhyd::export::{fitted_rig_toml, machine::Machine, Language};
use pneuhyd::fit::read_fit_json;
use pneuhyd::model::Chambers;
use pneuhyd::params::Rig;
use pneuhyd::plan::{self, criterion::Criterion, library::Limits, report as plan_report};
use pneuhyd::simulate::Start;
use pneuhyd::synth::fleet::{write_fleet, FleetSpec};
use pneuhyd::synth::{synthesize, LogPhase, SynthOptions};
use pneuhyd::trace::{write_atomic, write_trace, Channel, ColumnMap, ReadOptions, Trace};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Adds this module's functions to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(synth, m)?)?;
    m.add_function(wrap_pyfunction!(check, m)?)?;
    m.add_function(wrap_pyfunction!(plan_next, m)?)?;
    m.add_function(wrap_pyfunction!(export_st, m)?)?;
    m.add_function(wrap_pyfunction!(export_c, m)?)?;
    m.add_function(wrap_pyfunction!(export_rig, m)?)?;
    m.add_function(wrap_pyfunction!(export_fmu, m)?)?;
    Ok(())
}

/// The path of `rig=` when it is one (for output checks and names).
fn rig_path(rig: Option<&Bound<'_, PyAny>>) -> Option<PathBuf> {
    rig.filter(|r| !r.is_none() && !r.is_instance_of::<PyDict>())
        .and_then(|r| r.extract().ok())
}

/// A measured-like trace of an experiment from the rig emulator: `pneuhyd synth`
/// (sensor noise, offsets and quantisation, the rig's effects). Every keyword left out
/// takes the CLI's default (`SynthOptions::default()`); `out` also writes the trace.
/// With `fleet=N` (`synth --fleet N`, docs/fleet.md): `experiment` is one experiment
/// file or a list of them, `out` the fleet's directory (one folder of traces per rig and
/// truth.json), `spread` the population's log-normal spreads and `defect` the planted
/// defects; returns the truth file's content as a dict. A fleet without an experiment
/// writes only truth.json (the rigs' drawn values), as `synth --fleet N` without
/// `--experiment` does.
#[pyfunction]
#[pyo3(signature = (experiment=None, *, seed, out=None, rig=None, rig_name=None, rate=None,
                    position_noise=None, position_step=None, pressure_noise=None,
                    pressure_offset=None, pressure_step=None, throttle_step=None, drop=None,
                    velocity=false, rtol=None, log_phase=None, set=None, fleet=None,
                    spread=None, defect=None, oil_temp=None, log_supply=false))]
#[allow(clippy::too_many_arguments)]
pub fn synth<'py>(
    py: Python<'py>,
    experiment: Option<Bound<'py, PyAny>>,
    seed: u64,
    out: Option<PathBuf>,
    rig: Option<Bound<'_, PyAny>>,
    rig_name: Option<String>,
    rate: Option<f64>,
    position_noise: Option<f64>,
    position_step: Option<f64>,
    pressure_noise: Option<f64>,
    pressure_offset: Option<f64>,
    pressure_step: Option<f64>,
    throttle_step: Option<f64>,
    drop: Option<Vec<String>>,
    velocity: bool,
    rtol: Option<f64>,
    log_phase: Option<Bound<'_, PyAny>>,
    set: Option<Vec<String>>,
    fleet: Option<usize>,
    spread: Option<Bound<'_, PyAny>>,
    defect: Option<Bound<'_, PyAny>>,
    oil_temp: Option<f64>,
    log_supply: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let rig_file = rig_path(rig.as_ref());
    let rig = rig_with_set(rig.as_ref(), set.as_deref())?;
    let spread = spread_texts(spread.as_ref())?;
    let defect = string_list(defect.as_ref(), "defect")?;
    let d = SynthOptions::default();
    let log_phase = match log_phase.filter(|l| !l.is_none()) {
        None => None,
        Some(l) => Some(LogPhase::parse(&l.str()?.to_string()).map_err(input_err)?),
    };
    let opts = SynthOptions {
        seed,
        rig_name: rig_name.or_else(|| {
            rig_file
                .as_ref()
                .and_then(|p| p.file_stem())
                .map(|s| s.to_string_lossy().into_owned())
        }),
        rate_hz: rate,
        position_noise: position_noise.unwrap_or(d.position_noise),
        position_step: position_step.unwrap_or(d.position_step),
        pressure_noise: pressure_noise.unwrap_or(d.pressure_noise),
        pressure_offset: pressure_offset.unwrap_or(d.pressure_offset),
        pressure_step: pressure_step.unwrap_or(d.pressure_step),
        throttle_step: throttle_step.unwrap_or(d.throttle_step),
        drop: SynthOptions::drop_channels(&drop.unwrap_or_default())
            .map_err(|e| input_err(e.context("drop")))?,
        velocity,
        supply: log_supply,
        rtol: rtol.unwrap_or(d.rtol),
        log_phase,
        oil_temp_c: oil_temp,
    };
    let Some(n) = fleet else {
        if !spread.is_empty() || !defect.is_empty() {
            return Err(PyValueError::new_err("spread and defect go with fleet=N"));
        }
        let experiment = experiment.filter(|e| !e.is_none()).ok_or_else(|| {
            PyValueError::new_err("experiment: give one experiment (none only with fleet)")
        })?;
        return synth_one(py, &experiment, out, &rig, rig_file, &opts);
    };
    let out = out.ok_or_else(|| {
        PyValueError::new_err("out: with fleet, give the directory the fleet is written to")
    })?;
    let experiments: Vec<PathBuf> = match experiment.filter(|e| !e.is_none()) {
        None => vec![],
        Some(e) => match e.extract::<PathBuf>() {
            Ok(p) => vec![p],
            Err(_) => e.extract().map_err(|_| {
            PyValueError::new_err(
                "experiment: with fleet, an experiment file or a list of them (each rig's trace is named after its file)",
            )
        })?,
        },
    };
    let spec = FleetSpec::from_files(n, &spread, &defect, &rig, &experiments, &out, &opts)
        .map_err(to_py)?;
    let truth = py.detach(|| write_fleet(&spec, &out)).map_err(to_py)?;
    let text =
        serde_json::to_string(&truth).map_err(|e| PyValueError::new_err(format!("truth: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A list keyword given as one string or a list of strings (`None`: empty).
fn string_list(v: Option<&Bound<'_, PyAny>>, name: &str) -> PyResult<Vec<String>> {
    match v.filter(|v| !v.is_none()) {
        None => Ok(vec![]),
        Some(v) => match v.extract::<String>() {
            Ok(s) => Ok(vec![s]),
            Err(_) => v.extract().map_err(|_| {
                PyValueError::new_err(format!("{name}: expected a string or a list of strings"))
            }),
        },
    }
}

/// `spread` as the CLI's `NAME=REL` items: a dict name → REL, or the text
/// "NAME=REL,..." (or a list of such items).
fn spread_texts(v: Option<&Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    if let Some(d) = v.and_then(|v| v.cast::<PyDict>().ok()) {
        let m: BTreeMap<String, f64> = d.extract()?;
        return Ok(m.iter().map(|(k, v)| format!("{k}={v}")).collect());
    }
    Ok(string_list(v, "spread")?
        .iter()
        .flat_map(|s| s.split(',').map(String::from))
        .collect())
}

/// One trace of one experiment (`synth` without `fleet`).
fn synth_one<'py>(
    py: Python<'py>,
    experiment: &Bound<'py, PyAny>,
    out: Option<PathBuf>,
    rig: &Rig,
    rig_file: Option<PathBuf>,
    opts: &SynthOptions,
) -> PyResult<Bound<'py, PyAny>> {
    let (exp, exp_path) = experiment_from(experiment)?;
    exp.validate(rig).map_err(|e| {
        input_err(match &exp_path {
            Some(p) => e.in_file(p),
            None => e.context("experiment"),
        })
    })?;
    pneuhyd::limits::samples("rate", exp.run.t_end, opts.rate_for(&exp)).map_err(input_err)?;
    if let Some(o) = &out {
        let mut inputs: Vec<&Path> = exp_path.iter().map(PathBuf::as_path).collect();
        inputs.extend(exp.profile_path.as_deref());
        inputs.extend(rig_file.as_deref());
        outputs::check_files(
            &inputs,
            &[outputs::Output {
                flag: "out",
                path: o,
            }],
        )
        .map_err(input_err)?;
    }
    for w in exp.law.speed_warnings() {
        crate::cli::warn(&format!("experiment: {w}"));
    }
    crate::cli::flush_warnings(py)?;
    let mut trace = py.detach(|| synthesize(rig, &exp, opts)).map_err(to_py)?;
    if let Some(o) = &out {
        trace.source = o.display().to_string();
        write_trace(o, &trace).map_err(input_err)?;
    }
    Ok(Bound::new(py, PyTrace { inner: trace })?.into_any())
}

/// Reads `paths` as the CLI's trace-reading commands do (the metadata overrides, then
/// the checks before a replay unless `no_checks`), raising their warnings.
#[allow(clippy::too_many_arguments)]
fn read_with_meta(
    py: Python<'_>,
    paths: &[PathBuf],
    opts: &ReadOptions,
    valve: Vec<String>,
    chambers: Vec<String>,
    rig_name: Vec<String>,
    meta: Vec<String>,
    no_checks: bool,
    stroke: f64,
) -> PyResult<Vec<Trace>> {
    let flags = meta_flags::MetaArgs {
        valve,
        chambers,
        rig_name,
        meta,
    }
    .parse(paths)
    .map_err(input_err)?;
    let traces = meta_flags::read_traces(paths, opts, &flags, !no_checks, stroke);
    crate::cli::flush_warnings(py)?;
    traces.map_err(input_err)
}

/// A per-file metadata keyword (`valve=-1`, `valve=["retract_*.csv:-1"]`) as the
/// repeated flag's values.
fn meta_values(v: Option<Bound<'_, PyAny>>) -> PyResult<Vec<String>> {
    let Some(v) = v.filter(|v| !v.is_none()) else {
        return Ok(vec![]);
    };
    if v.is_instance_of::<pyo3::types::PyString>() || v.extract::<i64>().is_ok() {
        return Ok(vec![v.str()?.to_string()]);
    }
    v.try_iter()?.map(|x| Ok(x?.str()?.to_string())).collect()
}

/// Compares traces recorded with a designed law with the design: `pneuhyd check`.
/// Returns a dict with `prediction` (y_op, tol, final_error, worst_final_error,
/// settle_time, overshoot), `traces` (per trace: source, stop_error, rest_noise,
/// settle_time, overshoot, within) and `exit` (0, or 3 when a stop lies outside ±tol).
#[pyfunction]
#[pyo3(signature = (design, traces, *, rig=None, no_checks=false, valve=None, chambers=None,
                    rig_name=None, meta=None, set=None))]
#[allow(clippy::too_many_arguments)]
pub fn check<'py>(
    py: Python<'py>,
    design: PathBuf,
    traces: Vec<PathBuf>,
    rig: Option<Bound<'py, PyAny>>,
    no_checks: bool,
    valve: Option<Bound<'py, PyAny>>,
    chambers: Option<Bound<'py, PyAny>>,
    rig_name: Option<Bound<'py, PyAny>>,
    meta: Option<Bound<'py, PyAny>>,
    set: Option<Vec<String>>,
) -> PyResult<Bound<'py, PyDict>> {
    if traces.is_empty() {
        return Err(PyValueError::new_err("traces: give at least one trace"));
    }
    let p = Prediction::from_file(&design).map_err(input_err)?;
    let stroke = rig_with_set(rig.as_ref(), set.as_deref())?.stroke;
    let traces = read_with_meta(
        py,
        &traces,
        &ReadOptions::default(),
        meta_values(valve)?,
        meta_values(chambers)?,
        meta_values(rig_name)?,
        meta_values(meta)?,
        no_checks,
        stroke,
    )?;
    let rows = traces
        .iter()
        .map(|tr| achieved(tr, &p))
        .collect::<Result<Vec<_>, InputError>>()
        .map_err(input_err)?;
    let d = PyDict::new(py);
    let pred = PyDict::new(py);
    pred.set_item("y_op", p.y_op)?;
    pred.set_item("tol", p.tol)?;
    pred.set_item("final_error", p.final_error)?;
    pred.set_item("worst_final_error", p.worst_final_error)?;
    pred.set_item("settle_time", p.settle_time)?;
    pred.set_item("overshoot", p.overshoot)?;
    d.set_item("prediction", pred)?;
    let mut list = vec![];
    for a in &rows {
        let r = PyDict::new(py);
        r.set_item("source", &a.source)?;
        r.set_item("stop_error", a.stop_error)?;
        r.set_item("rest_noise", a.rest_noise)?;
        r.set_item("settle_time", a.settle_time)?;
        r.set_item("overshoot", a.overshoot)?;
        r.set_item("within", a.within)?;
        list.push(r);
    }
    d.set_item("traces", list)?;
    let outside = rows.iter().any(|a| !a.within);
    d.set_item(
        "exit",
        if outside {
            pneuhyd::error::exit::BATCH_PROBLEMS
        } else {
            0
        },
    )?;
    Ok(d)
}

fn positive(name: &str, v: f64) -> PyResult<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(PyValueError::new_err(format!(
            "{name} {v}: must be a number > 0"
        )))
    }
}

/// Plans the next experiment(s) from a fit: `pneuhyd plan`, with its defaults. Writes
/// `out` (with `runs` > 1, `NEXT-1.toml` ...) and `report` (PLAN.json) when given, and
/// returns a dict with `experiments` (the TOML texts, experiment files `simulate` and
/// `synth` run), `paths` and `plan` (PLAN.json's content as a JSON string).
#[pyfunction]
#[pyo3(name = "plan", signature = (fit, out, *, traces=None, report=None, target=None, criterion="a",
                    t_end=2.0, runs=1, t_c=0.03, p_min=pneuhyd::design::problem::DEFAULT_P_MIN,
                    p_max=pneuhyd::design::problem::DEFAULT_P_MAX, rate_hz=1000.0, noise=None,
                    refine_budget=24, map=None, rig=None, no_checks=false, valve=None,
                    chambers=None, rig_name=None, meta=None, threads=None, set=None, robust=None,
                    samples=pneuhyd::plan::samples::DEFAULT_SAMPLES, after=None, fit_out=None,
                    oil_temp=None, **read))]
#[allow(clippy::too_many_arguments)]
pub fn plan_next<'py>(
    py: Python<'py>,
    fit: PathBuf,
    out: PathBuf,
    traces: Option<Vec<PathBuf>>,
    report: Option<PathBuf>,
    target: Option<Vec<String>>,
    criterion: &str,
    t_end: f64,
    runs: usize,
    t_c: f64,
    p_min: f64,
    p_max: f64,
    rate_hz: f64,
    noise: Option<BTreeMap<String, f64>>,
    refine_budget: usize,
    map: Option<String>,
    rig: Option<Bound<'py, PyAny>>,
    no_checks: bool,
    valve: Option<Bound<'py, PyAny>>,
    chambers: Option<Bound<'py, PyAny>>,
    rig_name: Option<Bound<'py, PyAny>>,
    meta: Option<Bound<'py, PyAny>>,
    threads: Option<usize>,
    set: Option<Vec<String>>,
    robust: Option<Bound<'py, PyAny>>,
    samples: usize,
    after: Option<Vec<PathBuf>>,
    fit_out: Option<PathBuf>,
    oil_temp: Option<f64>,
    read: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    use pneuhyd::plan::robust::{Aggregate, RobustRequest};
    use pneuhyd::plan::samples::SAMPLES_RANGE;
    // `robust=True` is the flag without a value (`expected`), as on the command line.
    let robust = match robust.filter(|r| !r.is_none()) {
        None => None,
        Some(r) if r.is_instance_of::<pyo3::types::PyBool>() => {
            r.extract::<bool>()?.then_some(Aggregate::Expected)
        }
        Some(r) => {
            let name: String = r.extract().map_err(|_| {
                PyValueError::new_err("robust: expected True, \"expected\" or \"minimax\"")
            })?;
            Some(Aggregate::from_name(name.trim()).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "robust: '{name}' is not a robust criterion (expected, minimax)"
                ))
            })?)
        }
    };
    if robust.is_some() && !(SAMPLES_RANGE.0..=SAMPLES_RANGE.1).contains(&samples) {
        return Err(PyValueError::new_err(format!(
            "samples {samples}: must lie in {}..={}",
            SAMPLES_RANGE.0, SAMPLES_RANGE.1
        )));
    }
    let after = after.unwrap_or_default();
    let read = match read {
        Some(kw) => {
            let kw = kw.copy()?;
            let r = crate::settings::read_args(&kw)?;
            if let Some((k, _)) = kw.iter().next() {
                return Err(PyValueError::new_err(format!(
                    "plan: unexpected keyword {k} (the reading keywords are format, delimiter, decimal_comma, skip_lines, comment, columns)"
                )));
            }
            r
        }
        None => crate::cli::input::ReadArgs::default(),
    };
    let criterion = Criterion::from_name(criterion).ok_or_else(|| {
        PyValueError::new_err(format!(
            "criterion: '{criterion}' is not a criterion (a, c, d)"
        ))
    })?;
    if runs == 0 {
        return Err(PyValueError::new_err("runs 0: plan at least one run"));
    }
    pneuhyd::limits::count("runs", runs, pneuhyd::limits::MAX_PLAN_RUNS).map_err(input_err)?;
    let lim = Limits {
        t_c: positive("t_c", t_c)?,
        p_min: positive("p_min", p_min)?,
        p_max: positive("p_max", p_max)?,
        t_end: positive("t_end", t_end)?,
        rate_hz: positive("rate_hz", rate_hz)?,
    };
    if lim.p_min >= lim.p_max {
        return Err(PyValueError::new_err(format!(
            "p_min {} must be below p_max {}",
            lim.p_min, lim.p_max
        )));
    }
    pneuhyd::limits::plan_samples(lim.t_end, lim.rate_hz).map_err(input_err)?;
    let traces = traces.unwrap_or_default();
    if !after.is_empty() && traces.is_empty() {
        return Err(PyValueError::new_err(
            "after: the refit needs today's traces too: give them with traces",
        ));
    }
    if fit_out.is_some() && after.is_empty() {
        return Err(PyValueError::new_err(
            "fit_out: only with after (it writes the refit)",
        ));
    }
    let after = pneuhyd::plan::sequential::expand_after(&after, "after").map_err(input_err)?;
    let paths: Vec<PathBuf> = (0..runs)
        .map(|k| plan_report::run_path(&out, k, runs))
        .collect();
    let rig_file = rig_path(rig.as_ref());
    let mut inputs: Vec<&Path> = vec![fit.as_path()];
    inputs.extend(traces.iter().map(PathBuf::as_path));
    inputs.extend(after.iter().map(PathBuf::as_path));
    inputs.extend(rig_file.as_deref());
    outputs::check_distinct_inputs(
        &traces
            .iter()
            .chain(&after)
            .map(PathBuf::as_path)
            .collect::<Vec<_>>(),
    )
    .map_err(input_err)?;
    let mut outs: Vec<outputs::Output> = paths
        .iter()
        .map(|p| outputs::Output {
            flag: "out",
            path: p,
        })
        .collect();
    if let Some(r) = &report {
        outs.push(outputs::Output {
            flag: "report",
            path: r,
        });
    }
    if let Some(r) = &fit_out {
        outs.push(outputs::Output {
            flag: "fit_out",
            path: r,
        });
    }
    outputs::check_files(&inputs, &outs).map_err(input_err)?;
    let mut sigmas: Vec<(Channel, f64)> = vec![];
    for (name, v) in noise.unwrap_or_default() {
        let c = Channel::from_name(name.trim())
            .filter(|c| c.is_fitted())
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "noise: '{name}' is not a fitted channel ({})",
                    Channel::FITTED.map(Channel::name).join(", ")
                ))
            })?;
        if !(v.is_finite() && v > 0.0) {
            return Err(PyValueError::new_err(format!(
                "noise {name}={v}: SIGMA must be > 0"
            )));
        }
        sigmas.push((c, v));
    }
    let base: Rig = rig_with_set(rig.as_ref(), set.as_deref())?;
    let fitted = read_fit_json(&fit).map_err(input_err)?;
    let ctx =
        plan::context_from_fit(&fitted, &base, &sigmas).map_err(|e| input_err(e.in_file(&fit)))?;
    let opts = ReadOptions {
        p_0: ctx.rig.p_0,
        map: match &map {
            Some(m) => ColumnMap::parse(m).map_err(|e| input_err(e.context("map")))?,
            None => ColumnMap::empty(),
        },
        dialect: read.dialect(Default::default()).map_err(input_err)?,
        format: read.format(None).map_err(input_err)?,
    };
    let mut all_paths = traces.clone();
    all_paths.extend(after.iter().cloned());
    let traces = read_with_meta(
        py,
        &all_paths,
        &opts,
        meta_values(valve)?,
        meta_values(chambers)?,
        meta_values(rig_name)?,
        meta_values(meta)?,
        no_checks,
        ctx.rig.stroke,
    )?;
    // With `after`: refitted on today's traces and the new runs, then planned from the
    // refit, as `plan --after` does.
    let (fitted, ctx, refit) = if after.is_empty() {
        (fitted, ctx, None)
    } else {
        let refit = py
            .detach(|| on_threads(threads, || plan::sequential::refit(&fitted, &ctx, &traces)))?
            .map_err(to_py)?;
        let ctx1 = plan::context_from_fit(&refit, &base, &sigmas).map_err(input_err)?;
        let json = pneuhyd::fit::to_json_string(&refit).map_err(input_err)?;
        (refit, ctx1, Some(json))
    };
    let ctx = match oil_temp {
        Some(t) => ctx.with_oil_temp(t).map_err(input_err)?,
        None => ctx,
    };
    let n_samples: usize = traces.iter().map(Trace::len).sum();
    pneuhyd::limits::fit_size(n_samples, ctx.p()).map_err(input_err)?;
    pneuhyd::trace::limits::fit_memory(&traces, ctx.p()).map_err(input_err)?;
    let req = plan::PlanRequest {
        targets: target.map(|t| t.iter().map(|s| s.trim().to_string()).collect()),
        criterion,
        runs,
        limits: lim,
        refine_budget,
    };
    let planned = py
        .detach(|| {
            on_threads(threads, || match robust {
                None => plan::plan(&fitted, ctx, &traces, &req),
                Some(aggregate) => plan::plan_robust(
                    &fitted,
                    ctx,
                    &traces,
                    &req,
                    &RobustRequest { aggregate, samples },
                ),
            })
        })?
        .map_err(to_py)?;
    let tomls = plan_report::run_tomls(&planned);
    let json = serde_json::to_string_pretty(&plan_report::plan_json(&planned, &paths, &fit))
        .map_err(|e| PyValueError::new_err(format!("report: {e}")))?;
    for (p, t) in paths.iter().zip(&tomls) {
        write_atomic(p, t.as_bytes()).map_err(input_err)?;
    }
    if let Some(r) = &report {
        write_atomic(r, format!("{json}\n").as_bytes()).map_err(input_err)?;
    }
    if let (Some(p), Some(j)) = (&fit_out, &refit) {
        write_atomic(p, format!("{j}\n").as_bytes()).map_err(input_err)?;
    }
    for r in &planned.remarks {
        crate::cli::warn(r);
    }
    crate::cli::flush_warnings(py)?;
    let d = PyDict::new(py);
    d.set_item("experiments", tomls)?;
    d.set_item("paths", paths)?;
    d.set_item("plan", json)?;
    Ok(d)
}

/// `export st` / `export c`: the designed law of `design` as code in `lang`.
fn export_law(design: &Path, out: &Path, name: Option<String>, lang: Language) -> PyResult<String> {
    outputs::check_out(&[design], out).map_err(input_err)?;
    let exp = Experiment::from_file(design).map_err(input_err)?;
    let source = design.display().to_string();
    let machine =
        Machine::from_experiment(&exp, &source).map_err(|e| input_err(e.in_file(design)))?;
    let name = name.unwrap_or_else(|| lang.default_name().to_string());
    if let Some(why) = lang.name_problem(&name, &machine) {
        return Err(PyValueError::new_err(format!("name '{name}': {why}")));
    }
    let text = lang.render(&machine, &name);
    pneuhyd::calibrate::io::write_atomic(out, text.as_bytes()).map_err(input_err)?;
    Ok(text)
}

/// The designed `sequence` law of DESIGN.toml as an IEC 61131-3 Structured Text function
/// block: `pneuhyd export st` (default name FB_PneuhydLaw). Returns the text written.
#[pyfunction]
#[pyo3(signature = (design, out, *, name=None))]
pub fn export_st(design: PathBuf, out: PathBuf, name: Option<String>) -> PyResult<String> {
    export_law(&design, &out, name, Language::St)
}

/// The designed `sequence` law of DESIGN.toml as a header-only C99 file: `pneuhyd
/// export c` (default prefix pneuhyd_law). Returns the text written.
#[pyfunction]
#[pyo3(signature = (design, out, *, name=None))]
pub fn export_c(design: PathBuf, out: PathBuf, name: Option<String>) -> PyResult<String> {
    export_law(&design, &out, name, Language::C)
}

/// The fitted rig of a FIT.json as a rig TOML: `pneuhyd export rig`. Returns the text.
#[pyfunction]
pub fn export_rig(fit: PathBuf, out: PathBuf) -> PyResult<String> {
    outputs::check_out(&[&fit], &out).map_err(input_err)?;
    let outcome = read_fit_json(&fit).map_err(input_err)?;
    let (text, _) = fitted_rig_toml(&fit.display().to_string(), &outcome)
        .map_err(|e| input_err(e.in_file(&fit)))?;
    pneuhyd::calibrate::io::write_atomic(&out, text.as_bytes()).map_err(input_err)?;
    Ok(text)
}

/// The FMU library beside the `pneuhyd` executable on PATH (where `cargo build --release
/// -p pneuhyd-fmu` puts it), as the CLI looks for it beside itself.
fn library_path(given: Option<PathBuf>) -> PyResult<PathBuf> {
    if let Some(p) = given {
        return Ok(p);
    }
    let found = std::env::var_os("PATH").and_then(|path| {
        std::env::split_paths(&path)
            .map(|d| d.join("libpneuhyd_fmu.so"))
            .find(|p| p.is_file() && p.with_file_name("pneuhyd").is_file())
    });
    found.ok_or_else(|| {
        PyValueError::new_err(
            "library: libpneuhyd_fmu.so not found beside a pneuhyd on PATH: build it with `cargo build --release -p pneuhyd-fmu` or give library=\"FILE.so\"",
        )
    })
}

/// An FMI 2.0 co-simulation FMU of a rig (`rig`, or the fitted rig of `fit` with `rig`'s
/// values under it): `pneuhyd export fmu`, with its defaults (y0 0.02 m, valve 1,
/// chambers settled). Returns the number of bytes written.
#[pyfunction]
#[pyo3(signature = (out, *, rig=None, fit=None, y0=0.02, valve=1, chambers="settled", library=None, set=None))]
#[allow(clippy::too_many_arguments)]
pub fn export_fmu(
    out: PathBuf,
    rig: Option<Bound<'_, PyAny>>,
    fit: Option<PathBuf>,
    y0: f64,
    valve: i8,
    chambers: &str,
    library: Option<PathBuf>,
    set: Option<Vec<String>>,
) -> PyResult<usize> {
    let lib_path = library_path(library)?;
    let rig_file = rig_path(rig.as_ref());
    let mut inputs: Vec<&Path> = fit.iter().map(PathBuf::as_path).collect();
    inputs.extend(rig_file.as_deref());
    inputs.push(&lib_path);
    outputs::check_out(&inputs, &out).map_err(input_err)?;
    let base = rig_from(rig.as_ref())?;
    let (mut rig, source) = match &fit {
        Some(p) => {
            let outcome = read_fit_json(p).map_err(input_err)?;
            let r = pneuhyd::rig_file::fitted_on(base, &outcome)
                .map_err(|e| input_err(e.in_file(p)))?;
            (r, p.display().to_string())
        }
        None => (
            base,
            rig_file.map_or("the reference rig".to_string(), |p| p.display().to_string()),
        ),
    };
    // `set` as the last word, over the fitted rig (as `--set` over `--fit`).
    rig.apply_overrides(set.as_deref().unwrap_or_default())
        .map_err(|e| input_err(e.context("set")))?;
    rig.validate().map_err(input_err)?;
    if valve != 1 && valve != -1 {
        return Err(PyValueError::new_err(format!(
            "valve {valve}: must be 1 or -1"
        )));
    }
    if !(y0 >= 0.0 && y0 <= rig.stroke) {
        return Err(PyValueError::new_err(format!(
            "y0 {y0}: lies outside the stroke [0, {}] (m)",
            rig.stroke
        )));
    }
    let chambers = Chambers::from_name(chambers).ok_or_else(|| {
        PyValueError::new_err(format!(
            "chambers '{chambers}': not a start of the chambers ({})",
            Chambers::ALL.map(Chambers::name).join(", ")
        ))
    })?;
    let binary =
        pneuhyd::export::library::read_fmu_binary(&lib_path, "library").map_err(input_err)?;
    let start = Start::new(y0, valve).with_chambers(chambers);
    let bytes =
        pneuhyd::export::fmu::fmu_archive(&rig, start, &source, &binary).map_err(input_err)?;
    pneuhyd::calibrate::io::write_atomic(&out, &bytes).map_err(input_err)?;
    Ok(bytes.len())
}
