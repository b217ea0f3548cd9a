//! The command line's own flag logic, compiled into this crate from the CLI's sources
//! (`src/cli/`, which belongs to the `pneuhyd` binary, not to the library), so that a
//! Python keyword is read by the very code that reads the flag or job-file key of the
//! same name: the fit settings from a job table (`fit_flags`), the per-file metadata
//! overrides and the checks before a fit (`meta_flags`), the CSV dialect
//! (`input`), the output checks (`outputs`) and lengths and times with units
//! (`units`: `"20mm"`, `"30ms"`). Nothing here is a copy.

#![allow(dead_code)]

#[path = "../../src/cli/fit_flags.rs"]
pub mod fit_flags;
#[path = "../../src/cli/input.rs"]
pub mod input;
#[path = "../../src/cli/meta_flags.rs"]
pub mod meta_flags;
#[path = "../../src/cli/outputs.rs"]
pub mod outputs;
#[path = "../../src/cli/units.rs"]
pub mod units;

use pyo3::prelude::*;

thread_local! {
    static PENDING: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A warning the CLI prints on stderr, kept until `flush_warnings` raises it as a
/// Python `UserWarning` (so that a `warnings` filter set to "error" turns it into an
/// exception that propagates, as it would from Python code).
pub fn warn(line: &str) {
    PENDING.with(|p| p.borrow_mut().push(line.to_string()));
}

/// Issues the warnings kept by `warn` on this thread, in order.
pub fn flush_warnings(py: Python<'_>) -> PyResult<()> {
    let lines = PENDING.with(|p| std::mem::take(&mut *p.borrow_mut()));
    for line in lines {
        let line = line.strip_prefix("pneuhyd: warning: ").unwrap_or(&line);
        let msg = std::ffi::CString::new(line.replace('\0', " ")).unwrap_or_default();
        PyErr::warn(
            py,
            &py.get_type::<pyo3::exceptions::PyUserWarning>(),
            &msg,
            1,
        )?;
    }
    Ok(())
}

/// The fit flags with none given: the job table alone decides (the CLI's defaults for
/// what it leaves out).
pub fn no_fit_flags() -> fit_flags::FitFlags {
    use clap::Parser;
    #[derive(Parser)]
    struct NoFlags {
        #[command(flatten)]
        fit: fit_flags::FitFlags,
    }
    NoFlags::parse_from(["pneuhyd"]).fit
}
