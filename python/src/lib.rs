//! `pneuhyd._pneuhyd`: the Python face of the pneuhyd crate (PyO3). Every computation is
//! the Rust library's; this crate only converts arguments and results, releases the GIL
//! around simulations, fits and designs, and turns the library's errors into Python
//! exceptions that carry the CLI's one-line message.
//!
//! * [`inputs`] — rig and experiment from dicts or TOML paths, errors as exceptions;
//! * [`trace`] — the `Trace` class (numpy arrays, metadata, pandas);
//! * [`fit`] — `fit()` and the `FitResult` class;
//! * [`design`] — `design()`, the `Design` class, `calibrate()`.

use pyo3::prelude::*;

mod design;
mod fit;
mod inputs;
mod trace;

/// The extension module; `python/pneuhyd/__init__.py` re-exports it.
#[pymodule]
fn _pneuhyd(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<trace::PyTrace>()?;
    m.add_class::<fit::PyFitResult>()?;
    m.add_class::<design::PyDesign>()?;
    m.add_function(wrap_pyfunction!(trace::read_trace, m)?)?;
    m.add_function(wrap_pyfunction!(trace::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(trace::replay, m)?)?;
    m.add_function(wrap_pyfunction!(inputs::parameters, m)?)?;
    m.add_function(wrap_pyfunction!(fit::fit_traces, m)?)?;
    m.add_function(wrap_pyfunction!(design::design_law, m)?)?;
    m.add_function(wrap_pyfunction!(design::calibrate_dir, m)?)?;
    Ok(())
}
