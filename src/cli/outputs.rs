//! Output paths, checked before any work is done.
//!
//! Every output is written atomically (a temporary file, then a rename), so a failed run
//! never leaves half a file. What atomicity cannot prevent is checked here, up front:
//! - an output that *is* an input (`fit T.csv --out T.csv`, the same file through another
//!   path or a link: same device and inode) would replace the data it was computed from;
//! - an output directory that is the input tree, or lies inside it and holds traces
//!   (`calibrate DIR --out DIR/A`), would hide those traces from the batch (the search
//!   skips OUTDIR) and mix the outputs with the data;
//! - two outputs of one command naming the same file (`--out F --plot F`) would leave only
//!   the last;
//! - a name the file system cannot take (longer than 255 bytes, a missing or read-only
//!   directory) would fail only after all the work is done.
//!
//! Each is an [`InputError`] (exit 2) naming the flag and the path; nothing is written.

use crate::error::InputError;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Longest file name (one path component) Linux file systems take, in bytes (NAME_MAX).
pub const NAME_MAX: usize = 255;

/// An output a command will write: the flag that names it and the path.
#[derive(Debug, Clone, Copy)]
pub struct Output<'a> {
    /// The flag, e.g. `--out`, or `OUTDIR`.
    pub flag: &'a str,
    /// The path given.
    pub path: &'a Path,
}

/// Device and inode of an existing file (links followed).
fn identity(p: &Path) -> Option<(u64, u64)> {
    std::fs::metadata(p).ok().map(|m| (m.dev(), m.ino()))
}

/// The directory an output goes into (`.` for a bare name).
fn parent_of(p: &Path) -> &Path {
    match p.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// `p` made absolute with every existing ancestor resolved (links, `..`), for comparing
/// paths that need not exist yet.
pub fn resolved(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    let mut rest = Vec::new();
    let mut cur = p;
    loop {
        match (cur.file_name(), cur.parent()) {
            (Some(name), Some(parent)) => {
                rest.push(name.to_os_string());
                let parent = if parent.as_os_str().is_empty() {
                    Path::new(".")
                } else {
                    parent
                };
                if let Ok(c) = parent.canonicalize() {
                    let mut out = c;
                    out.extend(rest.iter().rev());
                    return out;
                }
                cur = parent;
            }
            _ => return p.to_path_buf(),
        }
    }
}

/// Checks file outputs against each other and against the command's input files
/// (see the module docs).
pub fn check_files(inputs: &[&Path], outputs: &[Output]) -> Result<(), InputError> {
    let input_ids: Vec<((u64, u64), &Path)> = inputs
        .iter()
        .filter_map(|p| identity(p).map(|id| (id, *p)))
        .collect();
    let mut seen: Vec<(PathBuf, &str)> = Vec::new();
    for o in outputs {
        let shown = o.path.display();
        let Some(name) = o.path.file_name() else {
            return Err(InputError::new(format!(
                "{} {shown}: not a file name",
                o.flag
            )));
        };
        check_name_length(o, name)?;
        if o.path.is_dir() {
            return Err(InputError::new(format!(
                "{} {shown}: is a directory, not a file",
                o.flag
            )));
        }
        if let Some(id) = identity(o.path) {
            if let Some((_, input)) = input_ids.iter().find(|(i, _)| *i == id) {
                return Err(InputError::new(format!(
                    "{} {shown}: is the input {}; refusing to overwrite an input (choose another output name)",
                    o.flag,
                    input.display()
                )));
            }
        }
        let dir = parent_of(o.path);
        check_directory(o, dir)?;
        let full = resolved(o.path);
        if let Some((_, other)) = seen.iter().find(|(p, _)| *p == full) {
            return Err(InputError::new(format!(
                "{} {shown}: the same file as {other}; give each output its own name",
                o.flag
            )));
        }
        seen.push((full, o.flag));
    }
    Ok(())
}

/// [`check_files`] for a command with one output file, named by `--out`.
pub fn check_out(inputs: &[&Path], out: &Path) -> Result<(), InputError> {
    check_files(
        inputs,
        &[Output {
            flag: "--out",
            path: out,
        }],
    )
}

/// Refuses input files that are one file reached twice (the same name twice, two
/// overlapping globs, a link): a trace counted twice in a joint fit would shrink every
/// standard error by √2.
pub fn check_distinct_inputs(inputs: &[&Path]) -> Result<(), InputError> {
    let mut seen: Vec<((u64, u64), &Path)> = Vec::new();
    for p in inputs {
        let Some(id) = identity(p) else { continue };
        if let Some((_, first)) = seen.iter().find(|(i, _)| *i == id) {
            return Err(InputError::new(format!(
                "{}: the same file as {}, given twice; each input is used once",
                p.display(),
                first.display()
            )));
        }
        seen.push((id, p));
    }
    Ok(())
}

/// Checks an output directory against the input tree `input_dir`: refused when it is
/// that tree, lies inside it and holds traces, or cannot be created.
pub fn check_out_dir(o: Output, input_dir: &Path) -> Result<(), InputError> {
    let shown = o.path.display();
    if let Some(name) = o.path.file_name() {
        check_name_length(&o, name)?;
    }
    if o.path.exists() && !o.path.is_dir() {
        return Err(InputError::new(format!(
            "{} {shown}: exists and is not a directory",
            o.flag
        )));
    }
    let (out, tree) = (resolved(o.path), resolved(input_dir));
    if out == tree {
        return Err(InputError::new(format!(
            "{} {shown}: is the input directory; the outputs would be mixed with the traces (choose another output directory)",
            o.flag
        )));
    }
    if out.starts_with(&tree) {
        // An OUTDIR inside DIR is skipped by the search (docs/calibrate.md), which is
        // right for a directory of outputs and wrong for one that holds traces.
        if let Some(trace) = first_trace(o.path, o.path) {
            return Err(InputError::new(format!(
                "{} {shown}: lies inside the input directory {} and holds the trace {}, which the batch would skip (choose an output directory without traces)",
                o.flag,
                input_dir.display(),
                trace.display()
            )));
        }
    }
    // The nearest existing ancestor must take a new entry.
    let mut anc = o.path;
    while !anc.exists() {
        anc = match anc.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
    }
    check_directory(&o, anc)
}

/// The first `*.csv` under `dir` other than the batch's own `summary.csv` at its top.
fn first_trace(dir: &Path, top: &Path) -> Option<PathBuf> {
    let mut entries: Vec<_> = std::fs::read_dir(dir).ok()?.flatten().collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let p = e.path();
        let ft = e.file_type().ok()?;
        if ft.is_dir() {
            if let Some(t) = first_trace(&p, top) {
                return Some(t);
            }
        } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv"))
            && !(dir == top && e.file_name() == "summary.csv")
        {
            return Some(p);
        }
    }
    None
}

fn check_name_length(o: &Output, name: &std::ffi::OsStr) -> Result<(), InputError> {
    if name.len() > NAME_MAX {
        return Err(InputError::new(format!(
            "{} {}: the file name has {} bytes, more than the {NAME_MAX} a file system takes",
            o.flag,
            o.path.display(),
            name.len()
        )));
    }
    Ok(())
}

/// `dir` exists, is a directory and takes a new file (probed with a temporary file).
fn check_directory(o: &Output, dir: &Path) -> Result<(), InputError> {
    let shown = o.path.display();
    if !dir.is_dir() {
        return Err(InputError::new(format!(
            "{} {shown}: the directory {} does not exist",
            o.flag,
            dir.display()
        )));
    }
    let probe = dir.join(format!(".pneuhyd-probe.{}.tmp", std::process::id()));
    match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
    {
        Ok(_) => {
            let _ = std::fs::remove_file(&probe);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Ok(()),
        Err(e) => Err(InputError::new(format!(
            "{} {shown}: cannot write in {}: {e}",
            o.flag,
            dir.display()
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out<'a>(flag: &'a str, path: &'a Path) -> Output<'a> {
        Output { flag, path }
    }

    #[test]
    fn an_output_that_is_an_input_or_another_output_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let t = d.path().join("T.csv");
        std::fs::write(&t, "x").unwrap();
        let link = d.path().join("L.csv");
        std::os::unix::fs::symlink(&t, &link).unwrap();
        let e = check_files(&[&t], &[out("--out", &t)]).unwrap_err();
        assert!(e.to_string().starts_with("--out "), "{e}");
        assert!(
            e.to_string().contains("refusing to overwrite an input"),
            "{e}"
        );
        // Through a link, and through `..`.
        assert!(check_files(&[&t], &[out("--out", &link)]).is_err());
        let dotted = d.path().join("sub/../T.csv");
        std::fs::create_dir(d.path().join("sub")).unwrap();
        assert!(check_files(&[&t], &[out("--plot", &dotted)]).is_err());
        let f = d.path().join("F.json");
        let e = check_files(&[&t], &[out("--out", &f), out("--plot", &f)]).unwrap_err();
        assert!(e.to_string().contains("the same file as --out"), "{e}");
        assert!(check_files(&[&t], &[out("--out", &f)]).is_ok());
        assert_eq!(std::fs::read(&t).unwrap(), b"x");
        assert!(!f.exists(), "the check writes nothing");
    }

    #[test]
    fn names_too_long_and_missing_directories_are_refused_up_front() {
        let d = tempfile::tempdir().unwrap();
        let long = d.path().join("x".repeat(256));
        let e = check_files(&[], &[out("--out", &long)]).unwrap_err();
        assert!(e.to_string().contains("256 bytes"), "{e}");
        assert!(check_files(&[], &[out("--out", &d.path().join("x".repeat(255)))]).is_ok());
        let e = check_files(&[], &[out("--out", &d.path().join("no/f.csv"))]).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
    }

    #[test]
    fn an_output_directory_inside_the_input_tree_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let data = d.path().join("data");
        std::fs::create_dir_all(data.join("A")).unwrap();
        std::fs::write(data.join("A/run1.csv"), "t").unwrap();
        let e = check_out_dir(out("--out", &data), &data).unwrap_err();
        assert!(e.to_string().contains("is the input directory"), "{e}");
        let e = check_out_dir(out("--out", &data.join("A")), &data).unwrap_err();
        assert!(e.to_string().contains("holds the trace"), "{e}");
        // A directory of outputs inside DIR is fine: the search skips it.
        std::fs::create_dir_all(data.join("fits")).unwrap();
        std::fs::write(data.join("fits/summary.csv"), "file").unwrap();
        assert!(check_out_dir(out("--out", &data.join("fits")), &data).is_ok());
        assert!(check_out_dir(out("--out", &data.join("new/deeper")), &data).is_ok());
        assert!(check_out_dir(out("--out", &d.path().join("fits")), &data).is_ok());
        assert!(check_out_dir(out("--out", &d.path().join("a/b/c")), &data).is_ok());
    }
}
