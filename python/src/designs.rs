//! `design()` and its `Design`: the CLI's `pneuhyd design` on the library, the GIL
//! released while it runs.

use crate::cli::{outputs, units};
use crate::inputs::{input_err, on_threads, rig_from, to_py};
use numpy::PyArray1;
use pneuhyd::design::fleet::LawOnRigs;
use pneuhyd::design::trust;
use pneuhyd::design::uncertainty::{parse_spread, read_fit_file};
use pneuhyd::design::{self as pdesign, report, DesignRequest, FitCovariance, Target};
use pneuhyd::design::{Design, Uncertainty};
use pneuhyd::law::Law;
use pneuhyd::simulate::Chambers;
use pneuhyd::trace::write_atomic;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A designed throttle law with its verification on every scenario.
#[pyclass(name = "Design", module = "pneuhyd")]
pub struct PyDesign {
    design: Design,
    /// `check_rigs`: the fleet law and the centre rig's own law on a truth file's rigs.
    fleet_check: Option<FleetCheck>,
}

/// What `design --fleet --check-rigs` prints: the truth file, how many of its rigs carry
/// a planted defect (left out), and how each law fares on the rest.
struct FleetCheck {
    truth: PathBuf,
    defective: Vec<String>,
    fleet: LawOnRigs,
    alone: LawOnRigs,
}

/// How a law fares on a set of rigs, as a dict (the library's `LawOnRigs` field names,
/// lengths in m and times in s) with `summary`, the line the CLI prints.
fn law_on_rigs_dict<'py>(py: Python<'py>, r: &LawOnRigs) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("rigs", r.rigs)?;
    d.set_item("within_tol", r.within_tol)?;
    d.set_item("fraction", r.fraction())?;
    d.set_item("failed", r.failed)?;
    d.set_item("stop_error_median", r.stop_error_median)?;
    d.set_item("stop_error_worst", r.stop_error_worst)?;
    d.set_item("settle_median", r.settle_median)?;
    d.set_item("settle_worst", r.settle_worst)?;
    d.set_item("unsettled", r.unsettled)?;
    d.set_item("summary", pneuhyd::design::fleet::describe(r))?;
    Ok(d)
}

/// A law as a dict: `kind`, its scalar parameters, and `steps` (list of dicts) for a
/// sequence, with the experiment file's key names.
fn law_dict<'py>(py: Python<'py>, law: &Law) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("kind", law.kind())?;
    for (k, v) in law.params() {
        d.set_item(k, v)?;
    }
    if let Law::Sequence { steps, .. } = law {
        let mut list = vec![];
        for s in steps {
            let e = PyDict::new(py);
            for (k, v) in s.params() {
                e.set_item(k, v)?;
            }
            list.push(e);
        }
        d.set_item("steps", list)?;
    }
    Ok(d)
}

#[pymethods]
impl PyDesign {
    /// The designed law (dict with the experiment file's keys).
    #[getter]
    fn law<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        law_dict(py, &self.design.law)
    }

    /// DESIGN.toml's text (an experiment file `simulate` runs).
    fn to_toml(&self) -> String {
        report::design_toml(&self.design)
    }

    /// DESIGN.json's text (the CLI's `--report`).
    fn report_json(&self) -> PyResult<String> {
        serde_json::to_string_pretty(&report::report_json(&self.design))
            .map_err(|e| PyValueError::new_err(format!("report: {e}")))
    }

    /// Every scenario's verifying run: list of dicts with `name`, `params`, `settle_time`,
    /// `final_error`, `locked`, `passes` and the arrays `t`, `u`, `y`, `v`.
    fn scenarios<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let d = &self.design;
        let target = d.request.target;
        let law = d.law.clone();
        let rigs: Vec<_> = d.scenarios.iter().map(|s| s.rig).collect();
        let runs = py.detach(|| {
            rigs.iter()
                .map(|r| pdesign::trace(r, &law, &target))
                .collect::<Result<Vec<_>, _>>()
        });
        let runs = runs.map_err(to_py)?;
        let mut out = vec![];
        for ((s, o), run) in d.scenarios.iter().zip(&d.outcomes).zip(runs) {
            let e = PyDict::new(py);
            e.set_item("name", &s.name)?;
            e.set_item("params", s.params.clone())?;
            e.set_item("settle_time", o.metrics.settle_time)?;
            e.set_item("final_error", o.metrics.final_error)?;
            e.set_item("locked", o.metrics.locked)?;
            e.set_item("passes", o.passes())?;
            let col = |f: fn(&(f64, f64, f64, f64)) -> f64| {
                PyArray1::from_vec(py, run.iter().map(f).collect())
            };
            e.set_item("t", col(|r| r.0))?;
            e.set_item("u", col(|r| r.1))?;
            e.set_item("y", col(|r| r.2))?;
            e.set_item("v", col(|r| r.3))?;
            out.push(e);
        }
        Ok(out)
    }

    /// With `check_rigs`: `truth` (the truth file), `defective` (the rigs with a planted
    /// defect, left out), and `fleet` and `alone`, how the fleet law and the law designed
    /// for the centre rig alone fare on the other rigs (dicts: `rigs`, `within_tol`,
    /// `fraction`, `failed`, `stop_error_median`, `stop_error_worst`, `settle_median`,
    /// `settle_worst`, `unsettled`, and `summary`, the CLI's line). None without it.
    #[getter]
    fn fleet_check<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(c) = &self.fleet_check else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("truth", &c.truth)?;
        d.set_item("defective", c.defective.clone())?;
        d.set_item("fleet", law_on_rigs_dict(py, &c.fleet)?)?;
        d.set_item("alone", law_on_rigs_dict(py, &c.alone)?)?;
        Ok(Some(d))
    }

    /// Nominal settle time, s (None if the load does not settle).
    #[getter]
    fn settle_time(&self) -> Option<f64> {
        self.design.nominal().settle_time
    }

    /// The final error of largest magnitude over the scenarios, m.
    #[getter]
    fn worst_final_error(&self) -> f64 {
        self.design.worst_final_error()
    }

    fn __repr__(&self) -> String {
        format!(
            "Design({} scenarios, nominal settle time {:?} s)",
            self.design.outcomes.len(),
            self.design.nominal().settle_time
        )
    }
}

/// Designs a throttle law from `y0` to `y_op` that locks within ±`tol` before
/// `horizon`: `pneuhyd design`. `spread` is a dict name → relative spread (or the CLI's
/// "NAME=REL,..." text; with `robust`, around the fitted values); `robust` a FIT.json path: the design's nominal rig is then
/// `rig` (default the reference) with the fit's values, and a fit the design cannot trust
/// (a misfit, coloured residuals, a parameter on a bound) is refused unless
/// `accept_fit_warnings=True`, as `pneuhyd design --robust` does. The GIL is released
/// while it runs.
#[pyfunction]
#[pyo3(name = "design", signature = (y0, y_op, tol, t_c, horizon, *, rig=None, spread=None, robust=None,
                    valve=None, chambers="settled", p_min=None, p_max=None, baseline=false,
                    monte_carlo=0, seed=1, threads=None, accept_fit_warnings=false,
                    out=None, report=None, plot=None, set=None, hold=None, no_drift=false,
                    fleet=None, check_rigs=None, oil_temp=None))]
#[allow(clippy::too_many_arguments)]
pub fn design_law(
    py: Python<'_>,
    y0: Bound<'_, PyAny>,
    y_op: Bound<'_, PyAny>,
    tol: Bound<'_, PyAny>,
    t_c: Bound<'_, PyAny>,
    horizon: Bound<'_, PyAny>,
    rig: Option<Bound<'_, PyAny>>,
    spread: Option<Bound<'_, PyAny>>,
    robust: Option<PathBuf>,
    valve: Option<i8>,
    chambers: &str,
    p_min: Option<f64>,
    p_max: Option<f64>,
    baseline: bool,
    monte_carlo: usize,
    seed: u64,
    threads: Option<usize>,
    accept_fit_warnings: bool,
    out: Option<PathBuf>,
    report: Option<PathBuf>,
    plot: Option<PathBuf>,
    set: Option<Vec<String>>,
    hold: Option<Bound<'_, PyAny>>,
    no_drift: bool,
    fleet: Option<PathBuf>,
    check_rigs: Option<PathBuf>,
    oil_temp: Option<f64>,
) -> PyResult<PyDesign> {
    if let Some(t) = oil_temp {
        pneuhyd::thermal::check_oil_temp(t)
            .map_err(|why| PyValueError::new_err(format!("oil_temp {t}: {why}")))?;
        if fleet.is_some() {
            return Err(PyValueError::new_err(format!(
                "oil_temp {t}: a fleet's population has no thermal law; give robust= the \
                 FIT.json of a fit with select thermal"
            )));
        }
    }
    if check_rigs.is_some() && fleet.is_none() {
        return Err(PyValueError::new_err(
            "check_rigs: only with fleet (it runs the fleet law on a truth file's rigs)",
        ));
    }
    if fleet.is_some() && (robust.is_some() || spread.as_ref().is_some_and(|s| !s.is_none())) {
        return Err(PyValueError::new_err(
            "fleet: not with robust or spread (the population gives the plant and its spread)",
        ));
    }
    if no_drift && robust.is_none() {
        return Err(PyValueError::new_err(
            "no_drift: only with robust (it leaves out the drift allowance of a robust design)",
        ));
    }
    let hold = hold
        .filter(|h| !h.is_none())
        .map(|h| quantity(&h, "hold", units::seconds))
        .transpose()?;
    let y0 = quantity(&y0, "y0", units::length)?;
    let y_op = quantity(&y_op, "y_op", units::length)?;
    let tol = quantity(&tol, "tol", units::length)?;
    let t_c = quantity(&t_c, "t_c", units::seconds)?;
    let horizon = quantity(&horizon, "horizon", units::seconds)?;
    let mut inputs: Vec<PathBuf> = robust.iter().cloned().collect();
    inputs.extend(fleet.iter().cloned());
    inputs.extend(check_rigs.iter().cloned());
    inputs.extend(
        rig.as_ref()
            .filter(|r| !r.is_none() && !r.is_instance_of::<PyDict>())
            .and_then(|r| r.extract::<PathBuf>().ok()),
    );
    let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
    let outs: Vec<outputs::Output> = [("out", &out), ("report", &report), ("plot", &plot)]
        .into_iter()
        .filter_map(|(flag, p)| p.as_deref().map(|path| outputs::Output { flag, path }))
        .collect();
    outputs::check_files(&inputs, &outs).map_err(input_err)?;
    let mut rig = rig_from(rig.as_ref())?;
    let mut fit_line: Option<(String, bool)> = None;
    let mut drift: Vec<(String, f64)> = vec![];
    let spread = match spread.filter(|s| !s.is_none()) {
        None => None,
        Some(s) => match s.extract::<String>() {
            Ok(text) => Some(parse_spread(&text).map_err(input_err)?),
            Err(_) => {
                let m: std::collections::BTreeMap<String, f64> = s.extract()?;
                let text: Vec<String> = m.iter().map(|(k, v)| format!("{k}={v}")).collect();
                Some(parse_spread(&text.join(",")).map_err(input_err)?)
            }
        },
    };
    // The plant as the CLI builds it: the rig (or the reference), the fitted rig of
    // `robust` on top, then `set` as the last word.
    let set = set.unwrap_or_default();
    let uncertainty = match (spread, robust) {
        _ if fleet.is_some() => {
            // The population's centre rig is the plant, `set` on top (`design --fleet`).
            let p = fleet.as_deref().unwrap_or_else(|| std::path::Path::new(""));
            let pop =
                pneuhyd::population::json::read(p).map_err(|e| input_err(e.context("fleet")))?;
            let (centre, u) =
                pneuhyd::design::fleet::uncertainty(&pop, &format!("fleet {}", p.display()))
                    .map_err(input_err)?;
            rig = centre;
            rig.apply_overrides(&set).map_err(input_err)?;
            rig.validate().map_err(input_err)?;
            u
        }
        (s, Some(p)) => {
            let fit = read_fit_file(&p).map_err(|e| input_err(e.context("robust")))?;
            // Per-trace and thermal fits: the rig at the traces' mean, or a thermal one at
            // the temperature asked for, as the CLI designs on it (docs/design.md).
            let fit = match oil_temp {
                Some(t) => {
                    pneuhyd::fit::output::design_view::at_oil_temp(&fit, t).map_err(|why| {
                        PyValueError::new_err(format!("oil_temp {t}: {}: {why}", p.display()))
                    })?
                }
                None => pneuhyd::fit::output::design_view::design_view(&fit),
            };
            let basis = trust::fitted_basis(
                &p.display().to_string(),
                &fit,
                rig,
                accept_fit_warnings,
                "accept_fit_warnings=True",
            )
            .map_err(input_err)?;
            rig = basis.rig;
            fit_line = basis.first_line.map(|l| (l, basis.forced));
            rig.apply_overrides(&set).map_err(input_err)?;
            rig.validate().map_err(input_err)?;
            let cov = FitCovariance::from_fit(&fit)
                .map_err(|e| input_err(e.in_file(&p).context("robust")))?;
            let mut spread = s.unwrap_or_default();
            if !no_drift {
                drift = pneuhyd::design::drift::allowances(&rig, &spread);
                drift.extend(pneuhyd::fit::output::design_view::allowances(&fit, &spread));
                spread.extend(drift.iter().cloned());
            }
            if spread.is_empty() {
                Uncertainty::Fit(cov)
            } else {
                Uncertainty::FitSpread(cov, spread)
            }
        }
        (s, None) => {
            rig.apply_overrides(&set).map_err(input_err)?;
            if let Some(t) = oil_temp {
                rig = pneuhyd::thermal::rig_at_requested(&rig, t).map_err(|why| {
                    PyValueError::new_err(format!(
                        "oil_temp {t}: {why}; give robust= the FIT.json of a fit with select \
                         thermal, or set the coefficients"
                    ))
                })?;
                // The design runs at that one temperature.
                (rig.thermal_k_eta, rig.thermal_k_oil) = (0.0, 0.0);
            }
            s.map_or(Uncertainty::None, Uncertainty::Spread)
        }
    };
    // The rigs of `check_rigs`, read before the design runs (as the CLI does).
    let checked = check_rigs
        .map(|p| pneuhyd::design::fleet::truth_rigs(&p).map(|t| (p, t)))
        .transpose()
        .map_err(input_err)?;
    let chambers = Chambers::from_name(chambers).ok_or_else(|| {
        PyValueError::new_err(format!(
            "chambers: '{chambers}' is not a start of the chambers ({})",
            Chambers::ALL.map(Chambers::name).join(", ")
        ))
    })?;
    let target = Target {
        y0,
        y_op,
        tol,
        t_c,
        horizon,
        valve: valve.unwrap_or(if y_op >= y0 { 1 } else { -1 }),
        chambers,
    };
    let mut req = DesignRequest::new(target);
    if let Some(p) = p_min {
        req.limits.p_min = p;
    }
    if let Some(p) = p_max {
        req.limits.p_max = p;
    }
    req.baseline = baseline;
    req.monte_carlo = monte_carlo;
    req.seed = seed;
    req.hold = hold;
    let d = py.detach(|| on_threads(threads, || pdesign::design(&rig, &uncertainty, &req)))?;
    let mut design = d.map_err(to_py)?;
    let fleet_check = match checked {
        None => None,
        Some((truth, t)) => {
            let rigs: Vec<pneuhyd::params::Rig> = t.rigs.iter().map(|r| r.1).collect();
            let (law, req) = (&design.law, &req);
            let (fleet, alone) = py
                .detach(|| {
                    on_threads(threads, || {
                        let centre = pneuhyd::design::fleet::centre_law(&rig, req)?;
                        Ok::<_, pneuhyd::error::Error>((
                            pneuhyd::design::fleet::law_on_rigs(&rigs, law, req),
                            pneuhyd::design::fleet::law_on_rigs(&rigs, &centre, req),
                        ))
                    })
                })?
                .map_err(to_py)?;
            Some(FleetCheck {
                truth,
                defective: t.defective,
                fleet,
                alone,
            })
        }
    };
    if !drift.is_empty() {
        design.notes.insert(0, pneuhyd::design::drift::note(&drift));
        design.drift = drift;
    }
    if let Some(t) = oil_temp {
        design.oil_temp_c = Some(t);
        design
            .notes
            .insert(0, pneuhyd::thermal::design_note(t, &rig));
    }
    match fit_line {
        Some((line, true)) => design.forced = Some(line),
        Some((line, false)) => design.notes.insert(0, line),
        None => {}
    }
    // Rendered before anything is written, as the CLI does.
    let json = report
        .as_ref()
        .map(|_| serde_json::to_string_pretty(&report::report_json(&design)))
        .transpose()
        .map_err(|e| PyValueError::new_err(format!("report: {e}")))?;
    let svg = match &plot {
        Some(_) => Some(pneuhyd::design::plot::design_svg(&design, true).map_err(to_py)?),
        None => None,
    };
    if let Some(p) = &out {
        write_atomic(p, report::design_toml(&design).as_bytes()).map_err(input_err)?;
    }
    if let (Some(p), Some(j)) = (&report, &json) {
        write_atomic(p, j.as_bytes()).map_err(input_err)?;
    }
    if let (Some(p), Some(s)) = (&plot, &svg) {
        write_atomic(p, s.as_bytes()).map_err(input_err)?;
    }
    Ok(PyDesign {
        design,
        fleet_check,
    })
}

/// The closing lead that stops the load at each target, for a grid of creep openings
/// and targets: `pneuhyd design lead-table` (its defaults when `creeps`, `targets` or
/// `close_ramp` are left out). Writes the CSV to `out` when given and returns its text.
#[pyfunction]
#[pyo3(signature = (t_c, *, out=None, rig=None, creeps=None, targets=None, close_ramp=None, valve=1, set=None))]
#[allow(clippy::too_many_arguments)]
pub fn lead_table(
    py: Python<'_>,
    t_c: f64,
    out: Option<PathBuf>,
    rig: Option<Bound<'_, PyAny>>,
    creeps: Option<Vec<f64>>,
    targets: Option<Vec<f64>>,
    close_ramp: Option<f64>,
    valve: i8,
    set: Option<Vec<String>>,
) -> PyResult<String> {
    use pneuhyd::design::lead_table::{lead_table, to_csv, LeadTableRequest};
    if let Some(o) = &out {
        let inputs: Vec<PathBuf> = rig
            .as_ref()
            .filter(|r| !r.is_none() && !r.is_instance_of::<PyDict>())
            .and_then(|r| r.extract().ok())
            .into_iter()
            .collect();
        let inputs: Vec<&std::path::Path> = inputs.iter().map(PathBuf::as_path).collect();
        crate::cli::outputs::check_out(&inputs, o).map_err(input_err)?;
    }
    let rig = crate::inputs::rig_with_set(rig.as_ref(), set.as_deref())?;
    let mut req = LeadTableRequest::defaults(&rig, t_c, valve);
    if let Some(c) = creeps.filter(|c| !c.is_empty()) {
        req.creeps = c;
    }
    if let Some(t) = targets.filter(|t| !t.is_empty()) {
        req.targets = t;
    }
    req.close_ramp = close_ramp;
    let rows = py.detach(|| lead_table(&rig, &req)).map_err(to_py)?;
    let text = to_csv(&rows, &req);
    if let Some(o) = &out {
        pneuhyd::trace::write_atomic(o, text.as_bytes()).map_err(input_err)?;
    }
    Ok(text)
}

/// A length or a time given as a number (SI) or as the CLI's text with a unit
/// (`"20mm"`, `"30ms"`), read by the CLI's own parser.
fn quantity(
    v: &Bound<'_, PyAny>,
    name: &str,
    parse: fn(&str) -> Result<f64, String>,
) -> PyResult<f64> {
    if let Ok(x) = v.extract::<f64>() {
        return Ok(x);
    }
    let text: String = v.extract().map_err(|_| {
        PyValueError::new_err(format!("{name}: expected a number or a text with a unit"))
    })?;
    parse(&text).map_err(|e| PyValueError::new_err(format!("{name} '{text}': {e}")))
}
