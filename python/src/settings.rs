//! Keyword arguments as a job table: `fit(**settings)` and `calibrate(**settings)` take
//! the keys of the job file of the same command (docs/jobs.md), under the same names, and
//! read them with the same serde type (`pneuhyd::job::FitJob`, `CalibrateJob`), so an
//! unknown or mistyped keyword gets the job file's own error and every default is the
//! command line's. A `job=` path loads a job file first; the keywords override it, as
//! flags do. The CSV-dialect flags (`delimiter`, `decimal_comma`, `skip_lines`,
//! `comment`, `columns`, `format`) are taken flat, as on the command line, and applied by
//! the CLI's own code (`crate::cli::input::ReadArgs`).

use crate::cli::input::ReadArgs;
use crate::inputs::{input_err, to_toml};
use pneuhyd::job::{self, Resolve};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::path::PathBuf;

/// Keys the command line takes as comma-separated lists (`--free a,b`): a Python string
/// is split on its commas, as the flag's value is.
const COMMA_LISTS: [&str; 4] = ["free", "profile", "select", "fail_on"];

/// Keys whose job value is a list of per-file strings (`--valve [FILE:]V`, repeatable): a
/// single value (a string, or the integer valve) is a list of one.
const REPEATED: [&str; 4] = ["valve", "chambers", "rig_name", "meta"];

/// The CSV-dialect and reader flags, taken out of `kw` (each `None` if not given).
pub fn read_args(kw: &Bound<'_, PyDict>) -> PyResult<ReadArgs> {
    let take = |k: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
        let v = kw.get_item(k)?;
        kw.del_item(k).ok();
        Ok(v.filter(|v| !v.is_none()))
    };
    let text = |v: Option<Bound<'_, PyAny>>, k: &str| -> PyResult<Option<String>> {
        v.map(|v| {
            v.extract::<String>()
                .map_err(|_| PyValueError::new_err(format!("{k}: expected a string")))
        })
        .transpose()
    };
    let columns = match take("columns")? {
        None => None,
        Some(v) if v.is_instance_of::<PyString>() => Some(v.extract::<String>()?),
        Some(v) => Some(
            v.extract::<Vec<String>>()
                .map_err(|_| {
                    PyValueError::new_err("columns: expected a list of names or NAME,NAME,...")
                })?
                .join(","),
        ),
    };
    Ok(ReadArgs {
        format: text(take("format")?, "format")?,
        delimiter: text(take("delimiter")?, "delimiter")?,
        decimal_comma: match take("decimal_comma")? {
            Some(v) => v.extract()?,
            None => false,
        },
        skip_lines: take("skip_lines")?.map(|v| v.extract()).transpose()?,
        comment: text(take("comment")?, "comment")?,
        columns,
    })
}

/// A flag that takes no value in the job file (`no_checks`, `resume`), taken out of `kw`.
pub fn take_bool(kw: &Bound<'_, PyDict>, key: &str) -> PyResult<bool> {
    let v = kw.get_item(key)?;
    kw.del_item(key).ok();
    match v.filter(|v| !v.is_none()) {
        Some(v) => v
            .extract()
            .map_err(|_| PyValueError::new_err(format!("{key}: expected True or False"))),
        None => Ok(false),
    }
}

/// Any other keyword taken out of `kw`.
pub fn take<'py, T: pyo3::conversion::FromPyObjectOwned<'py>>(
    kw: &Bound<'py, PyDict>,
    key: &str,
) -> PyResult<Option<T>> {
    let v = kw.get_item(key)?;
    kw.del_item(key).ok();
    match v.filter(|v| !v.is_none()) {
        Some(v) => v.extract::<T>().map(Some).map_err(|e| {
            let e: PyErr = e.into();
            PyValueError::new_err(format!("{key}: {e}"))
        }),
        None => Ok(None),
    }
}

/// The job of type `T` the keywords in `kw` describe, over the job file `kw["job"]` if
/// given (read as `--job` reads it). `None` values count as not given. `what` names the
/// function in errors.
pub fn job_of<T>(kw: &Bound<'_, PyDict>, what: &str) -> PyResult<T>
where
    T: DeserializeOwned + Serialize + Resolve + Default,
{
    let file: Option<PathBuf> = take(kw, "job")?;
    let mut table = match &file {
        Some(p) => {
            let j: T = job::load(p).map_err(input_err)?;
            match toml::Value::try_from(&j) {
                Ok(toml::Value::Table(t)) => t,
                _ => toml::Table::new(),
            }
        }
        None => toml::Table::new(),
    };
    for (k, v) in kw.iter() {
        if v.is_none() {
            continue;
        }
        let key: String = k.extract()?;
        let v = if COMMA_LISTS.contains(&key.as_str()) && v.is_instance_of::<PyString>() {
            let s: String = v.extract()?;
            toml::Value::Array(
                s.split(',')
                    .map(|x| toml::Value::String(x.trim().to_string()))
                    .collect(),
            )
        } else if REPEATED.contains(&key.as_str())
            && (v.is_instance_of::<PyString>() || v.extract::<i64>().is_ok())
        {
            toml::Value::Array(vec![toml::Value::String(v.str()?.to_string())])
        } else if REPEATED.contains(&key.as_str()) {
            let items: Vec<Bound<'_, PyAny>> =
                v.try_iter()?.collect::<PyResult<_>>().map_err(|_| {
                    PyValueError::new_err(format!("{key}: expected a string or a list of strings"))
                })?;
            toml::Value::Array(
                items
                    .iter()
                    .map(|x| x.str().map(|s| toml::Value::String(s.to_string())))
                    .collect::<PyResult<_>>()?,
            )
        } else {
            to_toml(&v, &key)?
        };
        table.insert(key, v);
    }
    let job: T = toml::Value::Table(table)
        .try_into()
        .map_err(|e: toml::de::Error| {
            PyValueError::new_err(format!(
                "{what}: {}",
                pneuhyd::params::one_line(e.message())
            ))
        })?;
    // Relative paths given as keywords are the caller's (the working directory's); those
    // of a job file were made relative to its folder when it was read, so the merged
    // table is not resolved again.
    Ok(job)
}
