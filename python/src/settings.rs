//! Keyword arguments as a job file: `fit(**settings)` and `calibrate(**settings)` take
//! the keys of the job file of the same command (docs/jobs.md), under the same names. The
//! fit settings among them are read into the library's `FitSettingsPatch` (serde, the
//! type the job file's fit keys and the command line's fit flags are), the command's own
//! keys into the CLI's job type (`crate::cli::job::FitJob`, `CalibrateJob`), each key on
//! its own, so an unknown or mistyped keyword gets the job file's own error. A `job=`
//! path loads a job file first (`crate::cli::job::load`, as `--job` reads it); the
//! keywords stand over it as flags do: their patch is `FitSettings::build`'s `flags`, the
//! file's its `job`. The CSV-dialect flags (`delimiter`, `decimal_comma`, `skip_lines`,
//! `comment`, `columns`, `format`) are taken flat, as on the command line, and applied by
//! the CLI's own code (`crate::cli::input::ReadArgs`).

use crate::cli::input::ReadArgs;
use crate::cli::job::{self, Job};
use crate::inputs::{input_err, to_toml};
use pneuhyd::fit::FitSettingsPatch;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use std::path::PathBuf;

/// Keys the command line takes as comma-separated lists (`--free a,b`): a Python string
/// is split on its commas, as the flag's value is.
const COMMA_LISTS: [&str; 5] = ["free", "profile", "select", "fail_on", "per_trace"];

/// Keys whose job value is a list of per-file strings (`--valve [FILE:]V`, repeatable): a
/// single value (a string, or the integer valve) is a list of one.
const REPEATED: [&str; 5] = ["valve", "chambers", "rig_name", "meta", "exclude_trace"];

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

/// The keywords in `kw` and the job file `kw["job"]` (if given; else `T::default()`):
/// `(keywords, file)`, each a job of type `T` whose `fit` is its fit-settings patch.
/// `None` values count as not given. `what` names the function in errors.
pub fn job_of<T>(kw: &Bound<'_, PyDict>, what: &str) -> PyResult<(T, T)>
where
    T: Job + Default,
{
    let file: Option<PathBuf> = take(kw, "job")?;
    let from_file = match &file {
        Some(p) => job::load::<T>(p).map_err(input_err)?,
        None => T::default(),
    };
    let keys = FitSettingsPatch::keys();
    let mut fit = toml::Table::new();
    let mut own = toml::Table::new();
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
        if keys.contains(&key) {
            fit.insert(key, v);
        } else {
            own.insert(key, v);
        }
    }
    let bad = |key: &str, e: toml::de::Error| {
        let at = if key.is_empty() {
            String::new()
        } else {
            format!("`{key}`: ")
        };
        PyValueError::new_err(format!(
            "{what}: {at}{}",
            pneuhyd::params::one_line(e.message())
        ))
    };
    // Each key on its own, as a job file's are read, so that an error names its key.
    for (k, v) in fit.iter() {
        let one: toml::Table = [(k.clone(), v.clone())].into_iter().collect();
        one.try_into::<FitSettingsPatch>().map_err(|e| bad(k, e))?;
    }
    for (k, v) in own.iter() {
        let one: toml::Table = [(k.clone(), v.clone())].into_iter().collect();
        one.try_into::<T>().map_err(|e| bad(k, e))?;
    }
    let mut given: T = own.try_into().map_err(|e| bad("", e))?;
    *given.fit_mut() = fit.try_into().map_err(|e| bad("", e))?;
    // Relative paths given as keywords are the caller's (the working directory's); those
    // of a job file were made relative to its folder when it was read.
    Ok((given, from_file))
}
