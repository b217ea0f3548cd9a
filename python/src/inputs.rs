//! Arguments as Python gives them (dicts, paths, None) turned into the library's types,
//! and the library's errors turned into Python exceptions with the CLI's message.

use pneuhyd::error::{Error, InputError};
use pneuhyd::experiment::Experiment;
use pneuhyd::params::{Rig, PARAMS};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use std::path::{Path, PathBuf};

/// A library error as a Python exception: bad input is `ValueError`, a failed
/// simulation or numerical method (or a result that cannot be rendered) `RuntimeError`,
/// an output that cannot be written or worker threads that cannot be started `OSError`. The message is
/// the one the CLI prints after `pneuhyd: error: `.
pub fn to_py(e: Error) -> PyErr {
    // The settings the library names, as Python's keywords (`sensor_offsets` is
    // `absolute_pressures`).
    let msg = crate::cli::fit_flags::spell(&e.to_string(), &[]);
    match e {
        Error::Input(_) => PyValueError::new_err(msg),
        Error::Sim(_) | Error::Numerical(_) | Error::Render(_) => PyRuntimeError::new_err(msg),
        Error::Io(_) | Error::Resource(_) => PyOSError::new_err(msg),
    }
}

/// An input error as `ValueError`.
pub fn input_err(e: InputError) -> PyErr {
    to_py(Error::Input(e))
}

/// The rig: `None` = the reference rig; a dict of rig parameter names (docs/model.md) → values (missing names keep
/// the reference value, each value checked by its rule); or a TOML file path.
pub fn rig_from(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Rig> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Rig::reference());
    };
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut rig = Rig::reference();
        for (k, v) in d.iter() {
            let name: String = k.extract()?;
            let value: f64 = v.extract().map_err(|_| {
                PyValueError::new_err(format!("rig: parameter '{name}' must be a number"))
            })?;
            rig.set(&name, value)
                .map_err(|e| input_err(e.context("rig")))?;
        }
        rig.validate().map_err(|e| input_err(e.context("rig")))?;
        return Ok(rig);
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        PyValueError::new_err("rig: expected a dict of parameters or the path of a rig TOML file")
    })?;
    pneuhyd::rig_file::load(&path).map_err(input_err)
}

/// The rig of `rig_from` with the CLI's `--set NAME=VALUE` overrides over it, in order.
pub fn rig_with_set(obj: Option<&Bound<'_, PyAny>>, set: Option<&[String]>) -> PyResult<Rig> {
    let mut rig = rig_from(obj)?;
    rig.apply_overrides(set.unwrap_or_default())
        .map_err(|e| input_err(e.context("set")))?;
    Ok(rig)
}

/// The experiment: a dict shaped like the TOML file (`{"law": {...}, "run": {...}}`,
/// profile paths relative to the working directory) or an experiment TOML path. A dict
/// is written as TOML and parsed by the same reader as the file, so both take the same
/// keys and give the same messages.
/// The path is returned with it, so that later checks can name the file as the CLI does.
pub fn experiment_from(obj: &Bound<'_, PyAny>) -> PyResult<(Experiment, Option<PathBuf>)> {
    if let Ok(d) = obj.cast::<PyDict>() {
        let value = to_toml(d.as_any(), "experiment")?;
        let text = toml::to_string(&value)
            .map_err(|e| PyValueError::new_err(format!("experiment: {e}")))?;
        return Experiment::from_str_in(&text, Path::new("."))
            .map(|e| (e, None))
            .map_err(|e| input_err(e.context("experiment")));
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        PyValueError::new_err("experiment: expected a dict or the path of an experiment TOML file")
    })?;
    let exp = Experiment::from_file(&path).map_err(input_err)?;
    Ok((exp, Some(path)))
}

/// A Python value (dict, list, str, int, float, bool) as a TOML value.
pub fn to_toml(obj: &Bound<'_, PyAny>, at: &str) -> PyResult<toml::Value> {
    if obj.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        return Ok(toml::Value::Integer(obj.extract()?));
    }
    if obj.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(obj.extract()?));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut t = toml::Table::new();
        for (k, v) in d.iter() {
            let key: String = k.extract()?;
            let here = format!("{at}.{key}");
            t.insert(key, to_toml(&v, &here)?);
        }
        return Ok(toml::Value::Table(t));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut items = vec![];
        for (i, v) in obj.try_iter()?.enumerate() {
            items.push(to_toml(&v?, &format!("{at}[{i}]"))?);
        }
        return Ok(toml::Value::Array(items));
    }
    Err(PyValueError::new_err(format!(
        "{at}: {} is not a TOML value (use dict, list, str, int, float or bool)",
        obj.get_type().name()?
    )))
}

/// The rig parameter table (docs/model.md) as a list of dicts with `name`,
/// `unit`, `meaning` and the reference value `default`, straight from the library's table.
#[pyfunction]
pub fn parameters(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    let reference = Rig::reference();
    PARAMS
        .iter()
        .map(|p| {
            let d = PyDict::new(py);
            d.set_item("name", p.name)?;
            d.set_item("unit", p.unit)?;
            d.set_item("meaning", p.meaning)?;
            d.set_item("default", reference.get(p.name))?;
            Ok(d)
        })
        .collect()
}

/// Runs `f` on a rayon pool of `threads` workers (`None`: rayon's global pool, sized by
/// `RAYON_NUM_THREADS` or the core count).
pub fn on_threads<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> PyResult<T> {
    match threads {
        None => Ok(f()),
        Some(0) => Err(PyValueError::new_err("threads: must be at least 1")),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("threads: {e}")))?;
            Ok(pool.install(f))
        }
    }
}
