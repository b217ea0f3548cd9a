//! Finding the traces of a batch: every file under DIR that `--pattern` matches (by
//! default `*.csv` and the binary readers' extensions), in sorted order, and the `rig`
//! each one declares.
//!
//! Files are named by their path relative to DIR with `/` separators, so outputs do not
//! depend on where DIR lies or on the platform. Hidden entries (`.name`) are skipped, and
//! so are the output directory when it lies inside DIR and any other directory holding a
//! `batch.json` (the output of an earlier run or of another shard: its summary.csv is no
//! trace).
//! Symbolic links to files are followed; links to directories are not (no cycles).
//! Every other entry whose name matches is a candidate too, whatever it is: a FIFO, a
//! socket, a device or a dangling link named `*.csv` is listed, so that the reader's
//! refusal ("not a regular file", "No such file") becomes its error row instead of the
//! file silently missing from the batch. Nothing here opens such an entry: the metadata
//! scans read regular files only (a FIFO would block them).
//! A file reached twice (a link to another trace, a hard link) is fitted once: the later
//! name in sorted order becomes an error row that names the first, so a trace never
//! counts twice in a joint fit (which would shrink its standard errors by √2).
//!
//! A name that is not valid UTF-8 is shown with each invalid byte as `\xNN` (and a
//! backslash as `\\`), so two such names never look alike (`a\xff.csv`, `a\xfe.csv`)
//! and the name is cut only at character boundaries.
//!
//! The `rig` is read by a light scan of the metadata lines (the same rules as the trace
//! reader: `# key = value` lines before the header, BOM and CR ignored), which works even
//! on a file the reader rejects — so a broken file is reported with the rig it belongs to,
//! and every shard can group the whole batch without parsing every trace.

use super::input::Matcher;
use crate::error::InputError;
use crate::trace::Format;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// A candidate trace file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// Path relative to DIR, `/`-separated: the file's name in every output.
    pub rel: String,
    /// Where to read it.
    pub path: PathBuf,
    /// The `# rig = X` metadata value, if the file declares a non-empty one.
    pub rig: Option<String>,
    /// The earlier (in sorted order) name of the same file, when this one is a second
    /// way to reach it (a link): not read again.
    pub same_as: Option<String>,
}

/// Walks `dir` for the files a batch reads by default (`*.csv` and the binary readers'
/// extensions, compared case-insensitively), skipping hidden entries and `exclude` (the
/// output directory), sorted by relative path.
pub fn discover(dir: &Path, exclude: Option<&Path>) -> Result<Vec<Found>, InputError> {
    let matcher = super::input::InputSettings::default().matcher()?;
    discover_matching(dir, exclude, &matcher)
}

/// [`discover`] for the files `matcher` accepts (`--pattern`).
pub fn discover_matching(
    dir: &Path,
    exclude: Option<&Path>,
    matcher: &Matcher,
) -> Result<Vec<Found>, InputError> {
    let meta = std::fs::metadata(dir).map_err(|e| {
        InputError::for_file(
            dir.display().to_string(),
            format!("cannot read the directory: {e}"),
        )
    })?;
    if !meta.is_dir() {
        return Err(InputError::for_file(
            dir.display().to_string(),
            "not a directory (calibrate takes the directory that holds the traces)",
        ));
    }
    // An exclusion that does not exist (yet) excludes nothing.
    let exclude = exclude.and_then(|p| p.canonicalize().ok());
    let mut out = Vec::new();
    walk(dir, "", exclude.as_deref(), matcher, &mut out)?;
    out.sort_by(|a, b| a.rel.cmp(&b.rel));
    mark_repeats(&mut out);
    for f in &mut out {
        // Only a regular file is opened: a FIFO would block the scan.
        if !f.path.is_file() {
            continue;
        }
        f.rig = match Format::of_path(&f.path) {
            Format::Csv => scan_rig(&f.path),
            binary => scan_binary_rig(&f.path, binary),
        };
    }
    Ok(out)
}

/// Sets [`Found::same_as`] on every file whose device and inode an earlier one has.
fn mark_repeats(found: &mut [Found]) {
    use std::os::unix::fs::MetadataExt;
    let mut seen: std::collections::HashMap<(u64, u64), String> = Default::default();
    for f in found.iter_mut() {
        let Ok(m) = std::fs::metadata(&f.path) else {
            continue; // unreadable: the reader reports it
        };
        match seen.entry((m.dev(), m.ino())) {
            std::collections::hash_map::Entry::Occupied(first) => {
                f.same_as = Some(first.get().clone())
            }
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(f.rel.clone());
            }
        }
    }
}

/// A file name as text: valid UTF-8 as it is (a backslash doubled), each invalid byte
/// as `\xNN`. Injective, so distinct names stay distinct in every output.
pub fn name_text(name: &std::ffi::OsStr) -> String {
    use std::os::unix::ffi::OsStrExt;
    let mut s = String::new();
    for chunk in name.as_bytes().utf8_chunks() {
        for c in chunk.valid().chars() {
            if c == '\\' {
                s.push_str("\\\\");
            } else {
                s.push(c);
            }
        }
        for b in chunk.invalid() {
            s.push_str(&format!("\\x{b:02x}"));
        }
    }
    s
}

fn walk(
    dir: &Path,
    prefix: &str,
    exclude: Option<&Path>,
    matcher: &Matcher,
    out: &mut Vec<Found>,
) -> Result<(), InputError> {
    if let (Some(ex), Ok(c)) = (exclude, dir.canonicalize()) {
        if c == ex {
            return Ok(());
        }
    }
    let entries = std::fs::read_dir(dir).map_err(|e| {
        InputError::for_file(
            dir.display().to_string(),
            format!("cannot read the directory: {e}"),
        )
    })?;
    for entry in entries {
        let entry = entry.map_err(|e| {
            InputError::for_file(
                dir.display().to_string(),
                format!("cannot read the directory: {e}"),
            )
        })?;
        let os_name = entry.file_name();
        let name = name_text(&os_name);
        if name.starts_with('.') {
            continue;
        }
        let path = entry.path();
        let rel = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}/{name}")
        };
        let ft = entry.file_type().map_err(|e| {
            InputError::for_file(path.display().to_string(), format!("cannot stat: {e}"))
        })?;
        if ft.is_dir() {
            if path.join("batch.json").is_file() {
                continue;
            }
            walk(&path, &rel, exclude, matcher, out)?;
        } else if matcher.matches(&rel) && !(ft.is_symlink() && path.is_dir()) {
            out.push(Found {
                rel,
                path,
                rig: None,
                same_as: None,
            });
        }
    }
    Ok(())
}

/// The `rig` metadata of a TDMS, MDF4 or MAT file (its reader's metadata), if any.
fn scan_binary_rig(path: &Path, format: Format) -> Option<String> {
    let meta = crate::trace::formats::scan_meta(path, format)?;
    let v = meta.into_iter().find(|(k, _)| k == "rig")?.1;
    (!v.trim().is_empty()).then(|| v.trim().to_string())
}

/// The value of the first `# rig = X` metadata line before the header, trimmed; `None` if
/// absent, empty or the file cannot be read. Reads only the metadata lines.
pub fn scan_rig(path: &Path) -> Option<String> {
    let file = std::fs::File::open(path).ok()?;
    // Metadata is a few lines; a "line" of megabytes is not metadata.
    let mut reader = BufReader::new(file.take(1 << 20));
    let mut raw = Vec::new();
    let mut first = true;
    loop {
        raw.clear();
        if reader.read_until(b'\n', &mut raw).ok()? == 0 {
            return None;
        }
        let mut line = String::from_utf8_lossy(&raw).into_owned();
        if first {
            if let Some(s) = line.strip_prefix('\u{feff}') {
                line = s.to_string();
            }
            first = false;
        }
        let t = line.trim();
        if t.is_empty() {
            continue;
        }
        let body = t.strip_prefix('#')?;
        if let Some((k, v)) = body.split_once('=') {
            if k.trim() == "rig" {
                let v = v.trim();
                return (!v.is_empty()).then(|| v.to_string());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_follows_the_reader_rules() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        std::fs::write(
            &p,
            "\u{feff}# valve = 1\r\n\n#  rig =  R 7 \r\ntime_s,position_m\n",
        )
        .unwrap();
        assert_eq!(scan_rig(&p).as_deref(), Some("R 7"));
        std::fs::write(&p, "# valve = 1\ntime_s\n# rig = late\n").unwrap();
        assert_eq!(scan_rig(&p), None);
        std::fs::write(&p, "# rig =\ntime_s\n").unwrap();
        assert_eq!(scan_rig(&p), None);
        std::fs::write(&p, b"# rig = X\n\xff\xfe garbage").unwrap();
        assert_eq!(scan_rig(&p).as_deref(), Some("X"));
    }

    #[test]
    fn walk_is_sorted_recursive_and_skips_hidden_and_output() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        for f in [
            "b.csv",
            "a.CSV",
            "sub/c.csv",
            ".hidden.csv",
            "x.txt",
            "out/summary.csv",
        ] {
            let p = d.join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, "time_s,position_m\n").unwrap();
        }
        // A dangling link and a FIFO that match are listed (their reader refuses them, as
        // error rows); a link to a directory is not followed.
        std::os::unix::fs::symlink(d.join("gone.csv"), d.join("dangling.csv")).unwrap();
        std::os::unix::fs::symlink(d.join("sub"), d.join("dirlink.csv")).unwrap();
        let fifo = std::process::Command::new("mkfifo")
            .arg(d.join("pipe.csv"))
            .status()
            .is_ok_and(|s| s.success());
        let found = discover(d, Some(&d.join("out"))).unwrap();
        let rels: Vec<&str> = found.iter().map(|f| f.rel.as_str()).collect();
        let mut want = vec!["a.CSV", "b.csv", "dangling.csv", "sub/c.csv"];
        if fifo {
            want.insert(3, "pipe.csv");
        }
        assert_eq!(rels, want);
        assert!(discover(&d.join("missing"), None).is_err());
    }
}
