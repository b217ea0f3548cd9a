//! The command line's own flag logic, compiled into this crate from the CLI's sources
//! (`src/cli/`, which belongs to the `pneuhyd` binary, not to the library), so that a
//! Python keyword is read by the very code that reads the flag or job-file key of the
//! same name. The vocabularies themselves are the library's (the fit settings are
//! `pneuhyd::fit::FitSettingsPatch` and `FitSettings::build`, the metadata overrides
//! `pneuhyd::trace::overrides`), and Python calls them directly; what is compiled in
//! here is only what the library does not hold:
//!
//! * `job` — the job files (`job=`) and their key types, which the keywords are read
//!   into, so that a keyword is a job key with the job file's own error;
//! * `fit_flags` — a settings error named by its flag (used by `meta_flags`' errors and
//!   the batch's settings checks, so Python's messages are the CLI's);
//! * `meta_flags` — reading traces with the overrides applied and the checks before a
//!   fit, warnings kept for Python (`warn`);
//! * `input` — the CSV-dialect flags; `outputs` — the output checks;
//! * `units` — lengths and times with units (`"20mm"`, `"30ms"`).
//!
//! Nothing here is a copy.

#![allow(dead_code)]

#[path = "../../src/cli/fit_flags.rs"]
pub mod fit_flags;
#[path = "../../src/cli/input.rs"]
pub mod input;
#[path = "../../src/cli/job.rs"]
pub mod job;
#[path = "../../src/cli/meta_flags.rs"]
pub mod meta_flags;
#[path = "../../src/cli/outputs.rs"]
pub mod outputs;
#[path = "../../src/cli/units.rs"]
pub mod units;

use pyo3::prelude::*;

/// How Python spells a setting the library names (`free`, `sensor_offsets`): as its
/// keyword in backquotes, which is its job-file key (`` `free` ``,
/// `` `absolute_pressures` ``; [`fit_flags::keyword_of`]), as the library writes the
/// settings whose keyword is their name (`` `tol` ``).
pub fn spell_setting(field: &str) -> String {
    format!("`{}`", fit_flags::keyword_of(field))
}

thread_local! {
    static PENDING: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// A warning the CLI prints on stderr (the settings it names spelled as keywords), kept until `flush_warnings` raises it as a
/// Python `UserWarning` (so that a `warnings` filter set to "error" turns it into an
/// exception that propagates, as it would from Python code).
pub fn warn(line: &str) {
    let line = fit_flags::spell(line, &[]);
    PENDING.with(|p| p.borrow_mut().push(line));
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

/// The command line's rig options, as `job::start_rig` (compiled in with the job module)
/// names them. Python never calls it: its `rig=`/`set=` keywords are the job's
/// `rig`/`rig_file` keys, read by `job::job_rig`, which this type's `load` is too.
pub struct RigArgs {
    /// `--rig FILE`.
    pub rig: Option<std::path::PathBuf>,
    /// `--set NAME=VALUE` values.
    pub set: Vec<String>,
}

impl RigArgs {
    /// The rig file (or the reference rig) with the `--set` values over it.
    pub fn load(&self) -> Result<pneuhyd::params::Rig, pneuhyd::error::InputError> {
        job::job_rig(self.rig.as_deref(), None, &self.set)
    }
}
