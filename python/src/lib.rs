//! `pneuhyd._pneuhyd`: the Python face of the pneuhyd crate (PyO3). Every computation is
//! the Rust library's; this crate only converts arguments and results, releases the GIL
//! around simulations, fits and designs, and turns the library's errors into Python
//! exceptions that carry the CLI's one-line message. Every command of the CLI has a
//! function here under its name, with the CLI's defaults.
//!
//! * `inputs` — rig and experiment from dicts or TOML paths, errors as exceptions;
//! * `settings` — keyword arguments read as a job file's table;
//! * `cli` — the CLI's own flag logic, compiled in from `src/cli/`;
//! * `traces` — the `Trace` class (numpy arrays, metadata, pandas), `simulate`, `synth`;
//! * `fitting` — `fit()`, the `FitResult` and `FitWarning` classes;
//! * `batch` — `calibrate()` and `report()`;
//! * `designs` — `design()` and the `Design` class;
//! * `commands` — `plan()`, `check()`, `export_*()`;
//! * `vocabulary` — the tables `Status` and `WarningKind` are built from.

use pyo3::prelude::*;

// The library's modules under the names the CLI's sources use (`crate::fit`, ...), as the
// binary's `main.rs` names them, so that `cli` compiles here unchanged.
use pneuhyd::{calibrate, error, fit, input_file, params, rig_file, trace};

mod batch;
mod cli;
mod commands;
mod designs;
mod fitting;
mod inputs;
mod settings;
mod traces;
mod vocabulary;

/// The extension module; `python/pneuhyd/__init__.py` re-exports it.
#[pymodule]
fn _pneuhyd(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<traces::PyTrace>()?;
    m.add_class::<fitting::PyFitResult>()?;
    m.add_class::<fitting::PyFitWarning>()?;
    m.add_class::<designs::PyDesign>()?;
    m.add_function(wrap_pyfunction!(traces::read_trace, m)?)?;
    m.add_function(wrap_pyfunction!(traces::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(traces::replay, m)?)?;
    m.add_function(wrap_pyfunction!(inputs::parameters, m)?)?;
    m.add_function(wrap_pyfunction!(fitting::fit_traces, m)?)?;
    m.add_function(wrap_pyfunction!(designs::design_law, m)?)?;
    m.add_function(wrap_pyfunction!(designs::lead_table, m)?)?;
    m.add_function(wrap_pyfunction!(batch::calibrate_dir, m)?)?;
    m.add_function(wrap_pyfunction!(batch::report, m)?)?;
    m.add_function(wrap_pyfunction!(vocabulary::statuses, m)?)?;
    m.add_function(wrap_pyfunction!(vocabulary::warning_kinds, m)?)?;
    commands::register(m)?;
    Ok(())
}
