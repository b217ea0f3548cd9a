//! Reading a user's input file: a regular file of bounded size, or an error that says
//! why not.
//!
//! `std::fs::read` on a FIFO blocks until a writer appears (forever, for a fit started
//! by mistake on a named pipe), on `/dev/zero` it never ends, and on a huge file it
//! allocates all of it. Every reader of user files goes through [`read_bytes`] or
//! [`read_text`] ([`read_input`] with the error that names the file), so each of these is
//! refused with one line naming the file.

use crate::error::InputError;
use crate::limits::MAX_INPUT_BYTES;
use std::path::Path;

/// Why an input file could not be read; the message has no file name (callers prefix it
/// with the file and what it was to be, e.g. "cannot read the trace").
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadFailure(pub String);

impl std::fmt::Display for ReadFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The bytes of `path`, which must be a regular file (links followed) of at most
/// [`MAX_INPUT_BYTES`].
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, ReadFailure> {
    let meta = std::fs::metadata(path).map_err(|e| ReadFailure(e.to_string()))?;
    if meta.is_dir() {
        return Err(ReadFailure("is a directory, not a file".into()));
    }
    if !meta.is_file() {
        return Err(ReadFailure(
            "not a regular file (a pipe, socket or device is not read: it could block or never end)"
                .into(),
        ));
    }
    if meta.len() > MAX_INPUT_BYTES {
        return Err(ReadFailure(format!(
            "{} bytes, more than the {} MB pneuhyd reads (docs/limits.md)",
            meta.len(),
            MAX_INPUT_BYTES >> 20
        )));
    }
    let bytes = std::fs::read(path).map_err(|e| ReadFailure(e.to_string()))?;
    // The file may have grown between the check and the read.
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(ReadFailure(format!(
            "more than the {} MB pneuhyd reads (docs/limits.md)",
            MAX_INPUT_BYTES >> 20
        )));
    }
    Ok(bytes)
}

/// The text of `path` (see [`read_bytes`]); invalid UTF-8 is an error naming the line.
pub fn read_text(path: &Path) -> Result<String, ReadFailure> {
    let bytes = read_bytes(path)?;
    String::from_utf8(bytes).map_err(|e| {
        let ok = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = ok.iter().filter(|b| **b == b'\n').count() + 1;
        ReadFailure(format!("line {line}: not valid UTF-8 text"))
    })
}

/// The text of the user's `what` file `path` (`"rig file"`, `"the job file"`, ...), or
/// the one-line error that names the file: `FILE: cannot read WHAT: why`.
pub fn read_input(path: &Path, what: &str) -> Result<String, InputError> {
    read_text(path).map_err(|e| {
        InputError::for_file(
            path.display().to_string(),
            format!("cannot read {what}: {e}"),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fifo_and_a_directory_are_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe.csv");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            let e = read_bytes(&fifo).unwrap_err();
            assert!(e.0.contains("not a regular file"), "{e}");
        }
        assert!(read_bytes(dir.path()).unwrap_err().0.contains("directory"));
        let f = dir.path().join("t.txt");
        std::fs::write(&f, b"ok\n\xff").unwrap();
        assert_eq!(read_text(&f).unwrap_err().0, "line 2: not valid UTF-8 text");
    }
}
