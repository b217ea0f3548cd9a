//! Atomic file output for the batch: every file is written to a temporary sibling, flushed
//! and renamed, so an interrupted batch never leaves a half-written file that `--resume`
//! or `report` could mistake for a result. (The trace writer has its own private copy;
//! this one is kept here so the calibrate module does not reach into `trace`.)

use crate::error::InputError;
use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Writes `bytes` to `path` atomically (temporary file in the same directory + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), InputError> {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let shown = path.display();
    let name = path
        .file_name()
        .ok_or_else(|| InputError::new(format!("{shown}: not a file path")))?;
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let fail =
        |what: &str, e: std::io::Error| InputError::new(format!("{shown}: cannot {what}: {e}"));
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".{}.{n}.tmp", std::process::id()));
    let tmp = dir.join(tmp_name);
    let result = std::fs::File::create(&tmp)
        .and_then(|mut f| {
            f.write_all(bytes)?;
            f.sync_all()
        })
        .map_err(|e| fail("write", e))
        .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| fail("rename into place", e)));
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes a value as pretty JSON (with a final newline) atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), InputError> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| InputError::new(format!("{}: cannot encode: {e}", path.display())))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Writes a value as compact JSON (with a final newline) atomically: for bulky data.
pub fn write_json_compact<T: serde::Serialize>(path: &Path, value: &T) -> Result<(), InputError> {
    let mut text = serde_json::to_string(value)
        .map_err(|e| InputError::new(format!("{}: cannot encode: {e}", path.display())))?;
    text.push('\n');
    write_atomic(path, text.as_bytes())
}

/// Reads a JSON file, with a one-line message naming the file on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::new(format!("{}: cannot read: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| {
        InputError::new(format!(
            "{}: not a valid pneuhyd output ({e})",
            path.display()
        ))
    })
}

/// Creates a directory and its parents, as an input error naming it on failure.
pub fn create_dir(path: &Path) -> Result<(), InputError> {
    std::fs::create_dir_all(path).map_err(|e| {
        InputError::new(format!(
            "{}: cannot create the directory: {e}",
            path.display()
        ))
    })
}
