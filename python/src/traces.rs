//! The `Trace` class: a trace (docs/formats.md) in SI units, with its channels as numpy arrays
//! (gaps as NaN), its metadata as a dict and `to_pandas()`; `read_trace` and `simulate`.

use crate::inputs::{experiment_from, input_err, rig_from, to_py};
use numpy::PyArray1;
use pneuhyd::error::Error;
use pneuhyd::record::sim_trace;
use pneuhyd::simulate::SimOptions;
use pneuhyd::trace::{format_trace, read_trace as read_trace_file, write_trace};
use pneuhyd::trace::{Channel, ColumnMap, ReadOptions, Trace};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// One trace (SI units, pressures absolute). Channels: `time`, `position` (always),
/// `throttle`, `velocity`, `p_h1`, `p_h2`, `p_p1`, `p_p2` (None when absent; NaN where
/// a sample was not measured).
#[pyclass(name = "Trace", module = "pneuhyd")]
pub struct PyTrace {
    pub inner: Trace,
}

fn column<'py>(py: Python<'py>, tr: &Trace, c: Channel) -> Option<Bound<'py, PyArray1<f64>>> {
    let v: Vec<f64> = match c {
        Channel::Time => tr.time.clone(),
        Channel::Position => tr.position.clone(),
        _ => tr
            .channel(c)?
            .iter()
            .map(|x| x.unwrap_or(f64::NAN))
            .collect(),
    };
    Some(PyArray1::from_vec(py, v))
}

fn optional(obj: Option<Bound<'_, PyAny>>) -> PyResult<Option<Vec<Option<f64>>>> {
    match obj.filter(|o| !o.is_none()) {
        None => Ok(None),
        Some(o) => {
            let v: Vec<f64> = o.extract()?;
            Ok(Some(
                v.into_iter()
                    .map(|x| if x.is_nan() { None } else { Some(x) })
                    .collect(),
            ))
        }
    }
}

#[pymethods]
impl PyTrace {
    /// A trace from arrays (SI units; NaN = not measured in an optional channel),
    /// checked as the reader checks a file.
    #[new]
    #[pyo3(signature = (time, position, *, throttle=None, velocity=None, p_h1=None, p_h2=None, p_p1=None, p_p2=None, meta=None, source="<python>".to_string()))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        time: Vec<f64>,
        position: Vec<f64>,
        throttle: Option<Bound<'_, PyAny>>,
        velocity: Option<Bound<'_, PyAny>>,
        p_h1: Option<Bound<'_, PyAny>>,
        p_h2: Option<Bound<'_, PyAny>>,
        p_p1: Option<Bound<'_, PyAny>>,
        p_p2: Option<Bound<'_, PyAny>>,
        meta: Option<Bound<'_, PyDict>>,
        source: String,
    ) -> PyResult<Self> {
        let mut tr = Trace::new(source, time, position);
        tr.throttle = optional(throttle)?;
        tr.velocity = optional(velocity)?;
        tr.p_h1 = optional(p_h1)?;
        tr.p_h2 = optional(p_h2)?;
        tr.p_p1 = optional(p_p1)?;
        tr.p_p2 = optional(p_p2)?;
        if let Some(m) = meta {
            for (k, v) in m.iter() {
                tr.set_meta(k.extract::<String>()?, v.str()?.to_string());
            }
        }
        tr.validate().map_err(input_err)?;
        Ok(PyTrace { inner: tr })
    }

    /// Where the trace came from (the file path for a trace read from a file).
    #[getter]
    fn source(&self) -> String {
        self.inner.source.clone()
    }

    /// The `# key = value` metadata lines, in file order.
    #[getter]
    fn meta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in &self.inner.meta {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// Names of the channels present, in the column order of a written trace.
    #[getter]
    fn channels(&self) -> Vec<&'static str> {
        Channel::ALL
            .into_iter()
            .filter(|c| self.inner.has(*c))
            .map(|c| c.name())
            .collect()
    }

    /// Sample times, s.
    #[getter]
    fn time<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::Time)
    }
    /// Position, m.
    #[getter]
    fn position<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::Position)
    }
    /// Relative throttle opening 0–1 (None if absent).
    #[getter]
    fn throttle<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::Throttle)
    }
    /// Velocity, m/s (None if absent).
    #[getter]
    fn velocity<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::Velocity)
    }
    /// Pressure in H1, Pa absolute (None if absent).
    #[getter]
    fn p_h1<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::PH1)
    }
    /// Pressure in H2, Pa absolute (None if absent).
    #[getter]
    fn p_h2<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::PH2)
    }
    /// Pressure in P1, Pa absolute (None if absent).
    #[getter]
    fn p_p1<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::PP1)
    }
    /// Pressure in P2, Pa absolute (None if absent).
    #[getter]
    fn p_p2<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        column(py, &self.inner, Channel::PP2)
    }

    /// A pandas DataFrame with one SI column per channel (`time_s`, `position_m`, ...)
    /// and the metadata in `.attrs`. Needs pandas.
    fn to_pandas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pandas = py.import("pandas").map_err(|_| {
            pyo3::exceptions::PyImportError::new_err(
                "Trace.to_pandas needs pandas (pip install pandas)",
            )
        })?;
        let data = PyDict::new(py);
        for c in Channel::ALL {
            if let Some(a) = column(py, &self.inner, c) {
                data.set_item(c.si_column(), a)?;
            }
        }
        let df = pandas.call_method1("DataFrame", (data,))?;
        df.getattr("attrs")?
            .call_method1("update", (self.meta(py)?,))?;
        Ok(df)
    }

    /// The trace as CSV text, exactly as `write` would write it.
    fn to_csv(&self) -> String {
        format_trace(&self.inner)
    }

    /// Writes the trace (trace CSV, SI columns; docs/formats.md) atomically.
    fn write(&self, path: PathBuf) -> PyResult<()> {
        write_trace(&path, &self.inner).map_err(input_err)
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Trace({:?}, {} samples, channels {})",
            self.inner.source,
            self.inner.len(),
            self.channels().join(", ")
        )
    }
}

/// Reads a trace CSV (docs/formats.md). `map` is the CLI's `--map` (CHANNEL=COLUMN[:UNIT],...);
/// `barg` columns use the rig's `p_0`. Raises ValueError with the CLI's message.
#[pyfunction]
#[pyo3(signature = (path, map=None, rig=None))]
pub fn read_trace(
    path: PathBuf,
    map: Option<String>,
    rig: Option<Bound<'_, PyAny>>,
) -> PyResult<PyTrace> {
    let rig = rig_from(rig.as_ref())?;
    let opts = read_options(&rig, map.as_deref())?;
    let inner = read_trace_file(&path, &opts).map_err(input_err)?;
    Ok(PyTrace { inner })
}

/// Read options as the CLI builds them from `--rig` and `--map`.
pub fn read_options(rig: &pneuhyd::params::Rig, map: Option<&str>) -> PyResult<ReadOptions> {
    Ok(ReadOptions {
        p_0: rig.p_0,
        map: match map {
            Some(m) => ColumnMap::parse(m).map_err(|e| input_err(e.context("--map")))?,
            None => ColumnMap::empty(),
        },
        ..ReadOptions::for_rig(rig)
    })
}

/// Simulates an experiment (dict or TOML path) on a rig (dict, TOML path or None for the
/// reference rig): the trace `pneuhyd simulate` writes. The GIL is released meanwhile.
#[pyfunction]
#[pyo3(signature = (experiment, rig=None, rtol=pneuhyd::simulate::DEFAULT_RTOL, source=None, *, out=None, set=None, oil_temp=None))]
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    py: Python<'_>,
    experiment: Bound<'_, PyAny>,
    rig: Option<Bound<'_, PyAny>>,
    rtol: f64,
    source: Option<String>,
    out: Option<PathBuf>,
    set: Option<Vec<String>>,
    oil_temp: Option<f64>,
) -> PyResult<PyTrace> {
    let rig_file: Option<PathBuf> = rig
        .as_ref()
        .filter(|r| !r.is_none() && !r.is_instance_of::<PyDict>())
        .and_then(|r| r.extract().ok());
    let rig = crate::inputs::rig_with_set(rig.as_ref(), set.as_deref())?;
    let rig = match oil_temp {
        None => rig,
        Some(t) => pneuhyd::thermal::rig_at_requested(&rig, t)
            .map_err(|why| PyValueError::new_err(format!("oil_temp {t}: {why}")))?,
    };
    let (exp, path) = experiment_from(&experiment)?;
    exp.validate(&rig).map_err(|e| {
        input_err(match &path {
            Some(p) => e.in_file(p),
            None => e.context("experiment"),
        })
    })?;
    if let Some(o) = &out {
        let mut inputs: Vec<&std::path::Path> = path.iter().map(PathBuf::as_path).collect();
        inputs.extend(exp.profile_path.as_deref());
        inputs.extend(rig_file.as_deref());
        crate::cli::outputs::check_files(
            &inputs,
            &[crate::cli::outputs::Output {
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
    let source = source.unwrap_or_else(|| match &out {
        Some(o) => o.display().to_string(),
        None => "<python>".to_string(),
    });
    if !(rtol > 0.0 && rtol < 0.1) {
        return Err(PyValueError::new_err(format!(
            "--rtol {rtol}: must lie in (0, 0.1)"
        )));
    }
    let opts = SimOptions {
        rtol,
        ..Default::default()
    };
    let res = py
        .detach(|| exp.simulate(&rig, &opts))
        .map_err(|e| to_py(Error::Sim(e)))?;
    let mut inner = sim_trace(&source, &rig, &exp.law, exp.run.start(), &res);
    if let Some(t) = oil_temp {
        inner
            .meta
            .push((pneuhyd::thermal::OIL_TEMP_KEY.into(), format!("{t}")));
    }
    if let Some(o) = &out {
        write_trace(o, &inner).map_err(input_err)?;
    }
    Ok(PyTrace { inner })
}

/// The model's run under a trace's recorded throttle (what the fit compares with the
/// measurement): from `y0` (default: the trace's `# y0`, else its first position), with
/// the trace's valve and chambers, sampled at the trace's times. GIL released.
#[pyfunction]
#[pyo3(signature = (trace, rig=None, y0=None))]
pub fn replay(
    py: Python<'_>,
    trace: &Bound<'_, PyAny>,
    rig: Option<Bound<'_, PyAny>>,
    y0: Option<f64>,
) -> PyResult<PyTrace> {
    let rig = rig_from(rig.as_ref())?;
    let tr = match trace.cast::<PyTrace>() {
        Ok(t) => t.borrow().inner.clone(),
        Err(_) => {
            let path: PathBuf = trace.extract()?;
            read_trace_file(&path, &ReadOptions::for_rig(&rig)).map_err(input_err)?
        }
    };
    let law = pneuhyd::fit::replay_law(&tr).map_err(input_err)?;
    let start = pneuhyd::simulate::Start::new(0.0, tr.valve().map_err(input_err)?)
        .with_chambers(tr.chambers().map_err(input_err)?);
    let y0 = match y0 {
        Some(y) => y,
        None => tr
            .meta_f64("y0")
            .map_err(input_err)?
            .unwrap_or(tr.position[0]),
    };
    let res = py
        .detach(|| pneuhyd::fit::replay(&rig, &tr, y0))
        .map_err(|e| to_py(Error::Sim(e)))?;
    let start = pneuhyd::simulate::Start { y0, ..start };
    let mut out = sim_trace(&format!("{} (model)", tr.source), &rig, &law, start, &res);
    let t0 = tr.time[0];
    for t in out.time.iter_mut() {
        *t += t0;
    }
    Ok(PyTrace { inner: out })
}
