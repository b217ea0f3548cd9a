//! Running the `pneuhyd` binary from a test: the commands (`src/cli/`) are the binary's
//! own modules, not library API, so tests reach them the way a user does.
#![allow(dead_code)]

use std::fmt;
use std::process::Command;

/// A command that exited non-zero: its status and the one line it wrote on stderr.
#[derive(Debug)]
pub struct Failure {
    /// The exit status.
    pub code: i32,
    /// stderr without the `pneuhyd: error: ` prefix and the newline.
    pub message: String,
}

impl Failure {
    /// The exit status, as the library's `Error::exit_code` gave it.
    pub fn exit_code(&self) -> i32 {
        self.code
    }
}

impl fmt::Display for Failure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

/// Runs `pneuhyd ARGS` (the first element of `argv` is the program name, as for
/// `std::env::args`, and is skipped). Exit 0 and 3 are results (`Ok`), as the library's
/// `run_from` returned them; 1 and 2 are failures with their message.
pub fn run_from<I, T>(argv: I) -> Result<i32, Failure>
where
    I: IntoIterator<Item = T>,
    T: AsRef<std::ffi::OsStr>,
{
    let mut args = argv.into_iter();
    let _program = args.next();
    let out = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .args(args)
        .output()
        .expect("run the pneuhyd binary");
    let code = out.status.code().expect("pneuhyd ended by a signal");
    if code == 0 || code == 3 {
        return Ok(code);
    }
    let err = String::from_utf8_lossy(&out.stderr);
    let line = err
        .lines()
        .find(|l| l.starts_with("pneuhyd: error: "))
        .unwrap_or_else(|| err.lines().last().unwrap_or(""));
    let message = line
        .strip_prefix("pneuhyd: error: ")
        .unwrap_or(line)
        .to_string();
    Err(Failure { code, message })
}

/// Runs `pneuhyd ARGS` and returns its exit status (0 or 3); any other exit fails the
/// test with the command and its message.
pub fn run(args: &[&str]) -> i32 {
    let mut v = vec!["pneuhyd"];
    v.extend_from_slice(args);
    run_from(v).unwrap_or_else(|e| panic!("{args:?}: {e}"))
}

/// A path as a command-line argument (the tests' temporary paths are UTF-8).
pub fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}
