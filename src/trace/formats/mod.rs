//! Trace files as rigs record them: NI TDMS, ASAM MDF4 and MATLAB `.mat`, besides the
//! trace CSV (docs/model.md).
//!
//! Each binary reader only lists what the file holds, as named signals with their units,
//! time bases and the file's metadata (a `RawFile`); `assemble` (in `assemble.rs`) then turns that into a [`Trace`] by one set of rules for every format:
//! channels by `--map` or by their standard names, units checked against the file's own unit
//! properties, and channels on other time bases resampled onto the position's. So the
//! three readers cannot drift apart in how they bind, convert or complain.
//!
//! Which reader reads a file: `--format`, else the file's extension ([`Format::of_path`]);
//! anything that is not a known binary extension is read as CSV, as before.

mod assemble;
mod guard;
mod mat;
mod mdf4;
mod tdms;

#[cfg(test)]
mod tests;

use super::{ReadOptions, Trace};
use crate::error::InputError;
use std::path::Path;

/// A trace file format the loader reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Delimited text (docs/model.md), with the [`super::Dialect`] options.
    Csv,
    /// NI TDMS (LabVIEW, NI DAQ loggers).
    Tdms,
    /// ASAM MDF version 4 (`.mf4`).
    Mdf4,
    /// MATLAB `.mat`, level 5 (MATLAB's `-v6` and `-v7`).
    Mat,
}

impl Format {
    /// Every format, in the order of `--format`'s help.
    pub const ALL: [Format; 4] = [Format::Csv, Format::Tdms, Format::Mdf4, Format::Mat];

    /// The name used by `--format` and in job files.
    pub fn name(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Tdms => "tdms",
            Format::Mdf4 => "mdf4",
            Format::Mat => "mat",
        }
    }

    /// File extensions (lower case, without the dot) read with this format by default.
    pub fn extensions(self) -> &'static [&'static str] {
        match self {
            Format::Csv => &["csv", "tsv", "txt"],
            Format::Tdms => &["tdms"],
            Format::Mdf4 => &["mf4", "mdf"],
            Format::Mat => &["mat"],
        }
    }

    /// The format named `s` (`--format`), or a one-line error listing the names.
    pub fn from_name(s: &str) -> Result<Format, InputError> {
        Format::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                InputError::new(format!(
                    "`format` '{}': expected {}",
                    super::show(s),
                    Format::ALL.map(Format::name).join(", ")
                ))
            })
    }

    /// The format a file's extension says (ASCII case-insensitive); CSV for any other.
    pub fn of_path(path: &Path) -> Format {
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        Format::ALL
            .into_iter()
            .find(|f| *f != Format::Csv && f.extensions().contains(&ext.as_str()))
            .unwrap_or(Format::Csv)
    }
}

/// The samples of one signal in a file, before it is bound to a channel.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Signal {
    /// The name a map uses: `group/channel` (TDMS, MDF4), `variable` or
    /// `struct/field` (MAT).
    pub name: String,
    /// The values, or why the signal is not a numeric vector (a string, a matrix, ...).
    pub values: Result<Vec<f64>, String>,
    /// The unit the file states for it (TDMS `unit_string`, MDF4 unit), if any.
    pub unit: Option<String>,
    /// The signal's own time base, if the file gives it one.
    pub time: TimeBase,
}

/// Where a signal's sample times come from.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum TimeBase {
    /// None of its own: the mapped time channel gives it.
    Unstated,
    /// Waveform timing: sample `k` at `start + k * step` seconds (TDMS `wf_start_offset`,
    /// `wf_increment`).
    Uniform {
        /// Time of sample 0, s.
        start: f64,
        /// Sampling interval, s.
        step: f64,
    },
    /// The signal at this index of [`RawFile::signals`] (an MDF4 group's master channel).
    Master(usize),
}

/// What a binary reader found in a file.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct RawFile {
    /// Every numeric or non-numeric signal, in file order.
    pub signals: Vec<Signal>,
    /// Metadata `key = value` pairs found in the file (TDMS properties, the MDF4 header's
    /// common properties, MAT scalars and strings).
    pub meta: Vec<(String, String)>,
}

/// Reads a trace file: CSV (docs/model.md) or, by `opts.format` or the extension, TDMS, MDF4
/// or MAT (see [this module](self)). Every problem is an [`InputError`] whose one-line
/// message names the file and the line and column (CSV) or the channel (binary formats),
/// so a user can fix the file.
pub fn read_trace(path: &Path, opts: &ReadOptions) -> Result<Trace, InputError> {
    let source = path.display().to_string();
    let format = opts.format.unwrap_or_else(|| Format::of_path(path));
    if format == Format::Csv {
        return super::read::read_trace_csv(path, opts);
    }
    let bytes = crate::input_file::read_bytes(path)
        .map_err(|e| InputError::for_file(&*source, format!("cannot read the trace: {e}")))?;
    parse_binary(format, &bytes, path, &source, opts)
}

/// Parses the bytes of a trace file already read (calibrate hashes them first); `path`
/// is where they came from, `source` names the file in messages.
pub fn parse_bytes(
    bytes: &[u8],
    path: &Path,
    source: &str,
    opts: &ReadOptions,
) -> Result<Trace, InputError> {
    let format = opts.format.unwrap_or_else(|| Format::of_path(path));
    if format == Format::Csv {
        let text = std::str::from_utf8(bytes).map_err(|e| {
            let ok = &bytes[..e.valid_up_to()];
            let line = ok.iter().filter(|b| **b == b'\n').count() + 1;
            InputError::at_line(source, line, "not valid UTF-8 text")
        })?;
        return super::read::parse_trace(text, source, opts);
    }
    parse_binary(format, bytes, path, source, opts)
}

fn parse_binary(
    format: Format,
    bytes: &[u8],
    path: &Path,
    source: &str,
    opts: &ReadOptions,
) -> Result<Trace, InputError> {
    let raw = load_raw(format, bytes, path, source, opts)?;
    assemble::assemble(raw, format, source, opts)
}

fn load_raw(
    format: Format,
    bytes: &[u8],
    path: &Path,
    source: &str,
    opts: &ReadOptions,
) -> Result<RawFile, InputError> {
    // Each reader checks the sizes the file declares against its budget first; the
    // barrier catches what a third-party parser still panics on (guard.rs).
    match format {
        Format::Tdms => guard::barrier("TDMS", "tdms", source, || {
            tdms::read(bytes, path, source, opts)
        }),
        Format::Mdf4 => guard::barrier("MDF4", "mdf4-rs", source, || mdf4::read(bytes, source)),
        Format::Mat => guard::barrier("MAT", "MAT", source, || mat::read(bytes, source)),
        Format::Csv => unreachable!("CSV is read as text"),
    }
}

/// The metadata a binary file carries, for grouping a batch without binding channels
/// (`None` if it cannot be read: the trace reader then says why).
pub fn scan_meta(path: &Path, format: Format) -> Option<Vec<(String, String)>> {
    if format == Format::Csv {
        return None;
    }
    let bytes = crate::input_file::read_bytes(path).ok()?;
    let source = path.display().to_string();
    load_raw(format, &bytes, path, &source, &ReadOptions::default())
        .ok()
        .map(|r| r.meta)
}
