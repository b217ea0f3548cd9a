//! The trace writer: the simulated-trace layout (docs/model.md), written atomically.

use super::{Channel, Trace};
use crate::error::InputError;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The text of a trace file: `# key = value` metadata in order, a header of the SI
/// names of the channels present (fixed order `time_s, throttle_u, position_m,
/// velocity_m_s, p_h1_pa, p_h2_pa, p_p1_pa, p_p2_pa`), then one row per sample.
/// Numbers use `f64`'s shortest round-trip `Display`, so reading the text back gives
/// the same bits; a gap (`None`) is an empty field.
pub fn format_trace(trace: &Trace) -> String {
    let present: Vec<Channel> = Channel::ALL.into_iter().filter(|c| trace.has(*c)).collect();
    let mut out = String::new();
    for (k, v) in &trace.meta {
        if v.is_empty() {
            let _ = writeln!(out, "# {k} =");
        } else {
            let _ = writeln!(out, "# {k} = {v}");
        }
    }
    let header: Vec<String> = present.iter().map(|c| c.si_column()).collect();
    out.push_str(&header.join(","));
    out.push('\n');
    for i in 0..trace.len() {
        for (j, c) in present.iter().enumerate() {
            if j > 0 {
                out.push(',');
            }
            if let Some(v) = trace.value(*c, i) {
                let _ = write!(out, "{v}");
            }
        }
        out.push('\n');
    }
    out
}

/// Writes a trace file atomically: the text goes to a temporary file in the same
/// directory, is flushed to disk, then renamed over `path`, so a reader never sees a
/// partial file and a failure leaves no output behind. The trace is validated first
/// (see [`Trace::validate`]), so the file written can always be read back.
pub fn write_trace(path: &Path, trace: &Trace) -> Result<(), InputError> {
    trace.validate()?;
    write_atomic(path, format_trace(trace).as_bytes())
}

/// Atomic write of `bytes` to `path` (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), InputError> {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let shown = path.display().to_string();
    let Some(name) = path.file_name() else {
        return Err(InputError::for_file(shown, "not a file path"));
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let fail = |what: &str, e: std::io::Error| {
        InputError::for_file(shown.as_str(), format!("cannot {what}: {e}"))
    };
    let mut attempts = 0;
    let (tmp, mut file) = loop {
        attempts += 1;
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        // Named after the file, cut to at most 64 bytes on a character boundary, so that
        // a name near the file system's 255-byte limit leaves room for the suffix.
        let mut short = String::new();
        for c in name.to_string_lossy().chars() {
            if short.len() + c.len_utf8() > 64 {
                break;
            }
            short.push(c);
        }
        let tmp_name = format!(".{short}.{}.{n}.tmp", std::process::id());
        let tmp = dir.join(tmp_name);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
        {
            Ok(f) => break (tmp, f),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && attempts < 100 => continue,
            Err(e) => return Err(fail("create a temporary file", e)),
        }
    };
    let result = file
        .write_all(bytes)
        .and_then(|()| file.sync_all())
        .map_err(|e| fail("write", e));
    drop(file);
    let result = result.and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| fail("rename the temporary file", e))
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
