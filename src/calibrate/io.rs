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
    let text = crate::input_file::read_text(path)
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

/// The files a group directory may hold: what a run writes there.
const GROUP_FILES: [&str; 4] = ["FIT.json", "result.json", "curves.json", "inputs.json"];

/// Removes the group directories under `groups_dir` that this batch does not write
/// (`keep`): a rig removed from DIR, or a group now in another shard, must not leave an
/// old FIT.json that reads like a current result. Only a directory holding nothing but
/// a group's files (and temporary files of an interrupted write) is removed; anything
/// else is left alone.
pub fn prune_stale_groups(
    groups_dir: &Path,
    keep: &std::collections::BTreeSet<&str>,
) -> Result<(), InputError> {
    let Ok(entries) = std::fs::read_dir(groups_dir) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        if keep.contains(name) || !entry.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let dir = entry.path();
        let Ok(inner) = std::fs::read_dir(&dir) else {
            continue;
        };
        let files: Vec<std::ffi::OsString> = inner.flatten().map(|e| e.file_name()).collect();
        let ours = files.iter().all(|f| {
            f.to_str().is_some_and(|f| {
                GROUP_FILES.contains(&f) || (f.starts_with('.') && f.ends_with(".tmp"))
            })
        });
        if ours {
            std::fs::remove_dir_all(&dir).map_err(|e| {
                InputError::new(format!(
                    "{}: cannot remove the stale group directory: {e}",
                    dir.display()
                ))
            })?;
        }
    }
    Ok(())
}
