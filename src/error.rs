//! Error types and the one exit-status table of every command ([`exit`]).
//!
//! Input errors (exit status 2) carry one line that says what is wrong and where;
//! simulation failures say at which time and why the integrator gave up. The table is
//! explained for users in `docs/exit-status.md`; every command takes its status from
//! here, so the two cannot drift apart.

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

/// Where in the user's input a problem is: the file, the line and column in it, and the
/// key (parameter, metadata key, channel, column or setting name) it is about. Each part
/// is optional: a flag has no file, a binary trace has channels but no lines.
///
/// Modelled on rust-csv's `Position`: code and tests read the place from here instead of
/// searching the message. The message shows `file:line: ` in front (see
/// [`InputError`]); the column and the key are named in words by the message itself
/// (`column 'p_h1_bar'`, `parameter 'c_eta'`), which reads better than a bare number.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Place {
    /// The file, as the message names it (the path as given, or a trace's source).
    pub file: Option<String>,
    /// The line in the file, from 1 (physical lines, metadata and skipped lines counted).
    pub line: Option<usize>,
    /// The column: in a table file (CSV, profile) the field, from 1.
    pub column: Option<usize>,
    /// The name the problem is about: a parameter, a metadata key, a column or channel
    /// name, a table key.
    pub key: Option<String>,
}

impl Place {
    /// The place "in `file`".
    pub fn file(file: impl Into<String>) -> Place {
        Place {
            file: Some(file.into()),
            ..Place::default()
        }
    }

    /// The place "line `line` of `file`".
    pub fn line(file: impl Into<String>, line: usize) -> Place {
        Place {
            line: Some(line),
            ..Place::file(file)
        }
    }

    /// The place "the name `key`" (a parameter, metadata key, channel; no file yet).
    pub fn key(key: impl Into<String>) -> Place {
        Place {
            key: Some(key.into()),
            ..Place::default()
        }
    }

    /// This place, at column (field) `column`.
    pub fn with_column(self, column: usize) -> Place {
        Place {
            column: Some(column),
            ..self
        }
    }

    /// This place, about the name `key`.
    pub fn with_key(self, key: impl Into<String>) -> Place {
        Place {
            key: Some(key.into()),
            ..self
        }
    }

    /// What the message shows in front of the problem: `file:line: `, `file: `,
    /// `line N: ` or nothing.
    fn prefix(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (&self.file, self.line) {
            (Some(file), Some(line)) => write!(f, "{file}:{line}: "),
            (Some(file), None) => write!(f, "{file}: "),
            (None, Some(line)) => write!(f, "line {line}: "),
            (None, None) => Ok(()),
        }
    }
}

/// What kind of problem an [`InputError`] is, for code that decides on it (modelled on
/// rust-csv's `ErrorKind`): callers match on the kind, never on the message's words.
/// Most errors are only shown to the user and stay [`Other`](InputErrorKind::Other).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum InputErrorKind {
    /// Any problem no caller decides on: the message says what it is.
    #[default]
    Other,
    /// The model cannot replay the traces: at the fit's start rig, at its optimum, or a
    /// trace with no throttle value at all. Structure selection drops such a candidate
    /// instead of failing.
    NotReplayable,
}

/// A problem with what the user gave us: a file, a flag, a parameter. Exit status 2.
///
/// Shown as one line: the [`context`](InputError::context) labels, the place's
/// `file:line: ` and what is wrong, e.g. `run1.csv:7: column 'time_s': 'x' is not a
/// number`. The parts stay apart so that code and tests can ask where (`e.line()`)
/// without parsing the text.
///
/// ```
/// use pneuhyd::trace::{parse_trace, ReadOptions};
///
/// let text = "time_s,position_m\n0,0.02\n0.001,0.02x\n";
/// let e = parse_trace(text, "run1.csv", &ReadOptions::default()).unwrap_err();
/// assert_eq!((e.file(), e.line()), (Some("run1.csv"), Some(3)));
/// assert_eq!((e.column(), e.key()), (Some(2), Some("position_m")));
/// assert_eq!(
///     e.to_string(),
///     "run1.csv:3: column 'position_m': '0.02x' is not a number"
/// );
/// ```
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InputError {
    /// Where the problem is, if the reader knows (the innermost place: the profile
    /// file's line, not the experiment file that names the profile). Boxed, as rust-csv
    /// boxes its error, so that a `Result<_, InputError>` stays small on the happy path.
    pub place: Option<Box<Place>>,
    /// What is wrong, in words, without the place's `file:line: ` prefix.
    pub what: String,
    /// Outer labels the error was found within, outermost first: a flag (`--robust`)
    /// or a file around the file of the place (an experiment around its profile).
    pub context: Vec<String>,
    /// What kind of problem it is, for callers that decide on it ([`InputErrorKind`]).
    pub kind: InputErrorKind,
}

impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for c in &self.context {
            write!(f, "{c}: ")?;
        }
        if let Some(p) = &self.place {
            p.prefix(f)?;
        }
        f.write_str(&self.what)
    }
}

impl std::error::Error for InputError {}

impl InputError {
    /// A new input error with the given message and no place (the message names it).
    pub fn new(what: impl Into<String>) -> Self {
        InputError {
            what: what.into(),
            ..InputError::default()
        }
    }

    /// An input error at `place`.
    pub fn at(place: Place, what: impl Into<String>) -> Self {
        InputError {
            place: Some(Box::new(place)),
            ..InputError::new(what)
        }
    }

    /// An input error about the file `file` as a whole (`file: what`).
    pub fn for_file(file: impl Into<String>, what: impl Into<String>) -> Self {
        InputError::at(Place::file(file), what)
    }

    /// An input error at line `line` of `file` (`file:line: what`).
    pub fn at_line(file: impl Into<String>, line: usize, what: impl Into<String>) -> Self {
        InputError::at(Place::line(file, line), what)
    }

    /// An input error about the name `key` (a parameter, a metadata key, a channel);
    /// the message names the key itself, [`InputError::in_file`] adds the file.
    pub fn at_key(key: impl Into<String>, what: impl Into<String>) -> Self {
        InputError::at(Place::key(key), what)
    }

    /// This error, of the kind `kind`.
    pub fn with_kind(mut self, kind: InputErrorKind) -> Self {
        self.kind = kind;
        self
    }

    /// This error, at column (field) `column` of its place.
    pub fn with_column(mut self, column: usize) -> Self {
        self.place = Some(Box::new(self.place_or_default().with_column(column)));
        self
    }

    /// This error, about the name `key`.
    pub fn with_key(mut self, key: impl Into<String>) -> Self {
        self.place = Some(Box::new(self.place_or_default().with_key(key)));
        self
    }

    /// Places the error in the file `path` (a path, or a trace's source name): does
    /// nothing if it is placed there already (its outermost context is that file, or it
    /// has no context and its place is in that file), fills the place's file if it has
    /// none, and otherwise (the place is in another file, or the error has a context)
    /// puts the file in front as the outermost context. Decided on the place and the
    /// contexts, never on the message's words: a message that names a file in its text
    /// is given that file as its place ([`InputError::for_file`]).
    pub fn in_file(mut self, path: impl AsRef<std::path::Path>) -> Self {
        let p = path.as_ref().display().to_string();
        let placed = match self.context.first() {
            Some(outer) => *outer == p,
            None => self.file() == Some(p.as_str()),
        };
        if placed {
            return self;
        }
        if self.context.is_empty() && self.file().is_none() {
            let place = self.place_or_default();
            self.place = Some(Box::new(Place {
                file: Some(p),
                ..place
            }));
        } else {
            self.context.insert(0, p);
        }
        self
    }

    /// Puts a context such as a flag or a table name in front (`what: message`).
    pub fn context(mut self, what: &str) -> Self {
        self.context.insert(0, what.to_string());
        self
    }

    /// The place, taken out (an empty one if none).
    fn place_or_default(&mut self) -> Place {
        self.place.take().map(|p| *p).unwrap_or_default()
    }

    /// The file of the place, if known.
    pub fn file(&self) -> Option<&str> {
        self.place.as_ref()?.file.as_deref()
    }

    /// The line of the place, if known (from 1).
    pub fn line(&self) -> Option<usize> {
        self.place.as_ref()?.line
    }

    /// The column (field) of the place, if known (from 1).
    pub fn column(&self) -> Option<usize> {
        self.place.as_ref()?.column
    }

    /// The name the error is about, if known.
    pub fn key(&self) -> Option<&str> {
        self.place.as_ref()?.key.as_deref()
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
    /// An output that cannot be written: exit 2, as bad input, since the user's output
    /// path is what has to change.
    #[error("{0}")]
    Io(String),
    /// A resource the machine would not give (the worker threads of `--jobs`): exit 2,
    /// as bad input, since the request or the machine is what has to change.
    #[error("{0}")]
    Resource(String),
    /// A numerical method failed on a problem built from valid input (the plan's conic
    /// stage, a planned run that cannot be replayed at the covariance tolerance): exit 2,
    /// as bad input, since nothing was written and the request has to change (fewer
    /// targets, other limits, another fit).
    #[error("{0}")]
    Numerical(String),
    /// A result the tool could not render or serialise (the plot's drawing backend, a
    /// JSON report): exit 2, checked before anything is written.
    #[error("{0}")]
    Render(String),
}

impl Error {
    /// The process exit status for this error ([`exit`]).
    ///
    /// A simulation that is non-physical at its very start (t = 0: the precharge cannot
    /// hold the load) never ran: the rig or experiment as given is inconsistent, which is
    /// bad input, the same status `fit` gives for a start rig it cannot replay.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input(_)
            | Error::Io(_)
            | Error::Resource(_)
            | Error::Numerical(_)
            | Error::Render(_) => exit::BAD_INPUT,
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn the_message_shows_the_place_in_front_and_the_parts_stay_apart() {
        let e = InputError::at_line("run.csv", 7, "column 'time_s': 'x' is not a number")
            .with_column(1)
            .with_key("time_s");
        assert_eq!(
            e.to_string(),
            "run.csv:7: column 'time_s': 'x' is not a number"
        );
        assert_eq!(
            (e.file(), e.line(), e.column(), e.key()),
            (Some("run.csv"), Some(7), Some(1), Some("time_s"))
        );
        assert_eq!(e.what, "column 'time_s': 'x' is not a number");
        assert_eq!(InputError::for_file("a.toml", "x").to_string(), "a.toml: x");
        assert_eq!(InputError::new("x").to_string(), "x");
        // A key alone shows nothing in front: the message names the key in words.
        let k = InputError::at_key("c_eta", "parameter 'c_eta' = -1: must be > 0");
        assert_eq!(k.to_string(), "parameter 'c_eta' = -1: must be > 0");
        assert_eq!(k.key(), Some("c_eta"));
    }

    #[test]
    fn in_file_fills_the_place_once_and_nests_another_file_as_context() {
        let k =
            InputError::at_key("c_eta", "parameter 'c_eta': bad").in_file(Path::new("rig.toml"));
        assert_eq!(k.to_string(), "rig.toml: parameter 'c_eta': bad");
        assert_eq!((k.file(), k.key()), (Some("rig.toml"), Some("c_eta")));
        // The same file again: unchanged, also as the outermost context.
        assert_eq!(k.clone().in_file(Path::new("rig.toml")), k);
        let placed = InputError::for_file("rig.toml", "bad");
        assert_eq!(placed.clone().in_file(Path::new("rig.toml")), placed);
        let outer = InputError::at_line("prof.csv", 3, "bad").in_file(Path::new("exp.toml"));
        assert_eq!(outer.clone().in_file(Path::new("exp.toml")), outer);
        // A message that merely spells a file is not placed in it: the place decides.
        let text = InputError::new("rig.toml: bad").in_file(Path::new("rig.toml"));
        assert_eq!(text.file(), Some("rig.toml"));
        // The place lies in another file: that place stays, the outer file goes in front.
        let inner = InputError::at_line("prof.csv", 3, "bad").in_file(Path::new("exp.toml"));
        assert_eq!(inner.to_string(), "exp.toml: prof.csv:3: bad");
        assert_eq!((inner.file(), inner.line()), (Some("prof.csv"), Some(3)));
        // A context stays outside the file it was given in.
        let c = InputError::at_key("f_c", "x").context("job file, [rig]");
        assert_eq!(
            c.clone().in_file(Path::new("job.toml")).to_string(),
            "job.toml: job file, [rig]: x"
        );
        assert_eq!(
            c.context("--robust").to_string(),
            "--robust: job file, [rig]: x"
        );
        assert_eq!(
            InputError::new("x").in_file(Path::new("a.csv")),
            InputError::for_file("a.csv", "x")
        );
    }

    #[test]
    fn every_error_takes_its_status_from_the_one_table() {
        let sim = |t| SimError::NonPhysical {
            t,
            why: "p_h1 <= 0".into(),
        };
        for (e, code) in [
            (Error::Input(InputError::new("x")), exit::BAD_INPUT),
            (Error::Io("x".into()), exit::BAD_INPUT),
            (Error::Resource("x".into()), exit::BAD_INPUT),
            (Error::Numerical("x".into()), exit::BAD_INPUT),
            (Error::Render("x".into()), exit::BAD_INPUT),
            (Error::Sim(sim(0.0)), exit::BAD_INPUT),
            (Error::Sim(sim(0.5)), exit::PHYSICS),
        ] {
            assert_eq!(e.exit_code(), code, "{e:?}");
        }
        // The message is the variant's words, nothing in front.
        assert_eq!(Error::Numerical("plan: x".into()).to_string(), "plan: x");
    }

    #[test]
    fn the_kind_stays_through_places_and_contexts() {
        let e = InputError::new("the optimum cannot be replayed: x")
            .with_kind(InputErrorKind::NotReplayable)
            .in_file(Path::new("a.csv"))
            .context("--select");
        assert_eq!(e.kind, InputErrorKind::NotReplayable);
        assert_eq!(InputError::new("x").kind, InputErrorKind::Other);
    }
}
