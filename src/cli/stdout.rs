//! The commands' standard output, which may be a closed pipe (`pneuhyd fit … | true`) or
//! a full device (`> /dev/full`).
//!
//! `println!` panics when a write fails, which would turn a finished fit into exit 101
//! and lose its status. Here a failed write is remembered and later lines are dropped;
//! [`super::main`] keeps the exit status of the work and warns once on stderr (except for
//! a closed pipe, whose reader has simply stopped listening).

use std::io::Write;
use std::sync::Mutex;

/// The first write failure of this process, if any.
static FAILURE: Mutex<Option<std::io::Error>> = Mutex::new(None);

/// Writes `text` and a newline to stdout, the settings a library text names in
/// backquotes said as flags ([`super::spell`]); a failure is recorded, never a panic.
pub fn line(text: &str) {
    let text = super::spell(text);
    let Ok(mut failure) = FAILURE.lock() else {
        return;
    };
    if failure.is_some() {
        return;
    }
    let mut out = std::io::stdout().lock();
    let r = out
        .write_all(text.as_bytes())
        .and_then(|()| out.write_all(b"\n"))
        .and_then(|()| out.flush());
    if let Err(e) = r {
        *failure = Some(e);
    }
}

/// The warning for a recorded stdout failure, `None` when all went well or the reader
/// closed the pipe.
pub fn failure_warning() -> Option<String> {
    let failure = FAILURE.lock().ok()?;
    let e = failure.as_ref()?;
    (e.kind() != std::io::ErrorKind::BrokenPipe)
        .then(|| format!("pneuhyd: warning: stdout: cannot write the summary lines: {e}"))
}

/// `say!(...)`: `println!` for command output, without its panic (see [`line`]).
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::cli::stdout::line(&format!($($arg)*))
    };
}
