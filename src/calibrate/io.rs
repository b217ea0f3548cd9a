//! Atomic file output for the batch: every file is written to a temporary sibling, flushed
//! and renamed, so an interrupted batch never leaves a half-written file that `--resume`
//! or `report` could mistake for a result.

use crate::error::InputError;
use std::path::Path;

/// Writes `bytes` to `path` atomically (temporary file in the same directory + rename):
/// the trace writer's atomic write, shared by every command.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), InputError> {
    crate::trace::write_atomic(path, bytes)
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
