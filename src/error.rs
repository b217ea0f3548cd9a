//! Error types and the one exit-status table of every command ([`exit`]).
//!
//! Input errors (exit status 2) carry one line that says what is wrong and where;
//! simulation failures say at which time and why the integrator gave up. The table is
//! explained for users in `docs/exit-status.md`; every command takes its status from
//! here, so the two cannot drift apart.

use std::path::Path;

/// The exit statuses of `pneuhyd` (docs/exit-status.md). One table for every command.
pub mod exit {
    /// The work was done; every output was written.
    pub const OK: i32 = 0;
    /// The physics failed at run time: a simulation of a valid rig and experiment
    /// cavitated, left the physical domain after the start, or the integrator gave up.
    pub const PHYSICS: i32 = 1;
    /// Bad input (a file, a flag, a parameter, a size beyond its limit) or an output that
    /// cannot be written or would overwrite an input. Nothing was written.
    pub const BAD_INPUT: i32 = 2;
    /// A batch (`calibrate`, `report`) completed with problems: some traces failed or a
    /// fit did not converge; the summary says why for each.
    pub const BATCH_PROBLEMS: i32 = 3;
}

/// A problem with what the user gave us: a file, a flag, a parameter. Exit status 2.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct InputError {
    /// One-line message naming the place and the problem.
    pub message: String,
}

impl InputError {
    /// A new input error with the given message.
    pub fn new(message: impl Into<String>) -> Self {
        InputError {
            message: message.into(),
        }
    }

    /// Prefixes the message with a file name (unless it already starts with it).
    pub fn in_file(self, path: &Path) -> Self {
        let p = path.display().to_string();
        if self.message.starts_with(&p) {
            self
        } else {
            InputError::new(format!("{p}: {}", self.message))
        }
    }

    /// Prefixes the message with a context such as a flag or a table name.
    pub fn context(self, what: &str) -> Self {
        InputError::new(format!("{what}: {}", self.message))
    }
}

/// Why a simulation could not proceed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The step size fell below the floor (a singularity, or tolerances that cannot be met).
    #[error("integrator step size collapsed to {h:.3e} s at t = {t:.9} s ({why})")]
    StepCollapse {
        /// Time reached.
        t: f64,
        /// Last step size tried.
        h: f64,
        /// What made the steps fail.
        why: String,
    },
    /// More steps than the limit.
    #[error("integrator exceeded {max_steps} steps at t = {t:.6} s")]
    TooManySteps {
        /// Time reached.
        t: f64,
        /// The limit.
        max_steps: usize,
    },
    /// The state left the physical domain (for example a non-positive pressure).
    #[error("non-physical state at t = {t:.9} s: {why}")]
    NonPhysical {
        /// Time reached.
        t: f64,
        /// Which quantity.
        why: String,
    },
}

/// Any error of the toolkit; decides the exit status.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input: exit 2.
    #[error(transparent)]
    Input(#[from] InputError),
    /// A simulation failed.
    #[error("simulation failed: {0}")]
    Sim(#[from] SimError),
    /// An output that cannot be written (or a resource that cannot be had): exit 2, as
    /// bad input, since the user's output path or machine is what has to change.
    #[error("{0}")]
    Io(String),
}

impl Error {
    /// The process exit status for this error ([`exit`]).
    ///
    /// A simulation that is non-physical at its very start (t = 0: the precharge cannot
    /// hold the load) never ran: the rig or experiment as given is inconsistent, which is
    /// bad input, the same status `fit` gives for a start rig it cannot replay.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_) | Error::Io(_) => exit::BAD_INPUT,
            Error::Sim(e) if e.at_start() => exit::BAD_INPUT,
            Error::Sim(_) => exit::PHYSICS,
        }
    }
}

impl SimError {
    /// Whether the run failed before its first step (a non-physical initial state).
    pub fn at_start(&self) -> bool {
        matches!(self, SimError::NonPhysical { t, .. } if *t == 0.0)
    }
}
