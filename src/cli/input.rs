//! Flags that say how trace files are read, shared by `fit` and `calibrate`: the reader
//! (`--format`) and the CSV dialect (`--delimiter`, `--decimal-comma`, `--skip-lines`,
//! `--comment`, `--columns`). Each flag overrides the same setting of a job file.

use crate::error::InputError;
use crate::trace::{Dialect, Format};
use clap::Args;

#[derive(Debug, Clone, Default, Args)]
pub struct ReadArgs {
    /// Reader for every trace: csv, tdms (NI LabVIEW), mdf4 (ASAM MDF 4, .mf4) or mat
    /// (MATLAB level 5: -v6, -v7) [default: by extension: .tdms, .mf4/.mdf, .mat;
    /// anything else is CSV]. See docs/formats.md.
    #[arg(long, value_name = "FORMAT")]
    pub format: Option<String>,
    /// CSV field delimiter: one character, or tab, comma, semicolon, space, pipe
    /// [default: the most frequent of ',', ';' and tab in the header row].
    #[arg(long, value_name = "CHAR")]
    pub delimiter: Option<String>,
    /// CSV numbers use a decimal comma (`0,125`); the delimiter must then be another
    /// character (';' or tab, detected or given).
    #[arg(long)]
    pub decimal_comma: bool,
    /// Skip the first N lines of each CSV file (a logger's preamble) before metadata,
    /// header and data; messages still count lines from the top of the file.
    #[arg(long, value_name = "N")]
    pub skip_lines: Option<usize>,
    /// Lines starting with CHAR are comments, skipped anywhere in a CSV file (e.g. % or
    /// ;). `#` lines are always metadata (`# key = value`) or comments.
    #[arg(long, value_name = "CHAR")]
    pub comment: Option<String>,
    /// Column names of a CSV file without a header row, in file order (trace names
    /// such as time_s,position_mm, or any names with --map).
    #[arg(long, value_name = "NAME,NAME,...")]
    pub columns: Option<String>,
}

impl ReadArgs {
    /// The reader these flags ask for, else `base` (a job file's).
    pub fn format(&self, base: Option<Format>) -> Result<Option<Format>, InputError> {
        match &self.format {
            Some(f) => Format::from_name(f).map(Some),
            None => Ok(base),
        }
    }

    /// `base` (a job file's dialect, or the default) with these flags applied over it.
    pub fn dialect(&self, base: Dialect) -> Result<Dialect, InputError> {
        let mut d = base;
        if let Some(s) = &self.delimiter {
            d.delimiter = Some(Dialect::parse_delimiter(s)?);
        }
        if self.decimal_comma {
            d.decimal_comma = true;
        }
        if let Some(n) = self.skip_lines {
            d.skip_lines = n;
        }
        if let Some(c) = &self.comment {
            d.comment = Some(Dialect::parse_comment(c)?);
        }
        if let Some(c) = &self.columns {
            d.columns = Some(Dialect::parse_columns(c)?);
        }
        d.validate()?;
        Ok(d)
    }
}
