//! `fit()` and its `FitResult`: the CLI's `pneuhyd fit` with the same settings, the same
//! outcome (`to_json()` is FIT.json) and the GIL released while it runs.

use crate::inputs::{input_err, on_threads, rig_from, to_py};
use crate::trace::{read_options, PyTrace};
use numpy::PyArray2;
use pneuhyd::fit::{self, FitOutcome, FitSettings, Method};
use pneuhyd::params::Rig;
use pneuhyd::trace::{read_trace, Trace};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// The outcome of a fit (what FIT.json holds).
#[pyclass(name = "FitResult", module = "pneuhyd")]
pub struct PyFitResult {
    outcome: FitOutcome,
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
            e.set_item("ci95_method", &p.ci95_method)?;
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

    /// Everything to read before trusting the numbers.
    #[getter]
    fn warnings(&self) -> Vec<String> {
        self.outcome
            .warnings
            .iter()
            .map(|w| w.to_string())
            .collect()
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
            "FitResult({}, converged={}, residual_variance={:.4})",
            names.join(", "),
            self.outcome.converged,
            self.outcome.residual_variance
        )
    }
}

fn method(name: &str) -> PyResult<Method> {
    match name {
        "lm" => Ok(Method::LevenbergMarquardt),
        "nelder-mead" => Ok(Method::NelderMead),
        _ => Err(PyValueError::new_err(format!(
            "method: '{name}' is not a solver (lm, nelder-mead)"
        ))),
    }
}

/// Traces given as paths (read as `pneuhyd fit` reads them) or `Trace` objects.
fn traces_from(items: &Bound<'_, PyAny>, rig: &Rig, map: Option<&str>) -> PyResult<Vec<Trace>> {
    let opts = read_options(rig, map)?;
    let mut out = vec![];
    for item in items.try_iter()? {
        let item = item?;
        if let Ok(t) = item.cast::<PyTrace>() {
            out.push(t.borrow().inner.clone());
            continue;
        }
        let path: PathBuf = item.extract().map_err(|_| {
            PyValueError::new_err("traces: each item must be a path or a pneuhyd.Trace")
        })?;
        out.push(read_trace(&path, &opts).map_err(input_err)?);
    }
    Ok(out)
}

/// Identifies the `free` parameters from `traces` (paths or `Trace`s, one shared rig):
/// `pneuhyd fit` with the same settings. The GIL is released while it runs.
#[pyfunction]
#[pyo3(name = "fit", signature = (traces, free, *, rig=None, bounds=None, method="lm", multistart=1, seed=1,
                    absolute_pressures=false, validate=None, profile=None, noise=None,
                    rtol=fit::DEFAULT_FIT_RTOL, max_iters=0, map=None, threads=None))]
#[allow(clippy::too_many_arguments)]
pub fn fit_traces(
    py: Python<'_>,
    traces: Bound<'_, PyAny>,
    free: Vec<String>,
    rig: Option<Bound<'_, PyAny>>,
    bounds: Option<BTreeMap<String, (f64, f64)>>,
    method: &str,
    multistart: usize,
    seed: u64,
    absolute_pressures: bool,
    validate: Option<Bound<'_, PyAny>>,
    profile: Option<Vec<String>>,
    noise: Option<BTreeMap<String, f64>>,
    rtol: f64,
    max_iters: usize,
    map: Option<String>,
    threads: Option<usize>,
) -> PyResult<PyFitResult> {
    let rig = rig_from(rig.as_ref())?;
    let settings = FitSettings {
        free: free.iter().map(|s| s.trim().to_string()).collect(),
        bounds: bounds
            .unwrap_or_default()
            .into_iter()
            .map(|(k, (lo, hi))| (k, lo, hi))
            .collect(),
        method: self::method(method)?,
        multistart,
        rtol,
        max_iters,
        profile: profile.unwrap_or_default(),
        noise: noise.unwrap_or_default().into_iter().collect(),
        seed,
        sensor_offsets: !absolute_pressures,
        // The Python fit does not select effects (no `select` yet), so the selection's
        // mode has no effect; the default keeps FIT.json's settings record the CLI's.
        select_mode: Default::default(),
        ..Default::default()
    };
    let traces = traces_from(&traces, &rig, map.as_deref())?;
    let validation = match validate {
        Some(v) if !v.is_none() => traces_from(&v, &rig, map.as_deref())?,
        _ => vec![],
    };
    for tr in &validation {
        fit::replay_law(tr).map_err(input_err)?;
    }
    let outcome = py.detach(|| {
        on_threads(threads, || -> Result<FitOutcome, pneuhyd::error::Error> {
            let mut out = fit::fit(&rig, &traces, &settings, None)?;
            if !validation.is_empty() {
                let mut fitted = rig;
                for (k, v) in &out.rig {
                    fitted.set(k, *v)?;
                }
                out.validation = fit::validate_traces(&fitted, &validation, &settings)?;
            }
            Ok(out)
        })
    })?;
    Ok(PyFitResult {
        outcome: outcome.map_err(to_py)?,
    })
}
