//! Error types. Input errors (exit status 2) carry one line that says what is wrong and
//! where; simulation failures say at which time and why the integrator gave up.

use std::path::Path;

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
    /// An I/O failure writing outputs.
    #[error("{0}")]
    Io(String),
}

impl Error {
    /// The process exit status for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_) => 2,
            Error::Sim(_) => 1,
            Error::Io(_) => 1,
        }
    }
}
