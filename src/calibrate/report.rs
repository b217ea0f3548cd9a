//! The batch-wide outputs: summary.csv and report.html, written from a [`Batch`] read
//! back from one OUTDIR or the OUTDIRs of all shards of a job array ([`load`]).
//!
//! `calibrate` itself ends by calling [`load`] and [`write()`] on its own OUTDIR, and
//! `pneuhyd report` calls them on several; both therefore produce the same bytes for the
//! same groups, which is what makes a sharded run merge into exactly the unsharded output.

pub use super::batch::{load, Batch, LoadedGroup};
use super::io::write_atomic;
use crate::error::InputError;
use std::path::Path;

/// Writes `out/summary.csv` and `out/report.html` (atomically) for the batch.
pub fn write(batch: &Batch, out: &Path) -> Result<(), InputError> {
    super::io::create_dir(out)?;
    write_atomic(
        &out.join("summary.csv"),
        super::summary::summary_csv(batch).as_bytes(),
    )?;
    write_atomic(
        &out.join("report.html"),
        super::html::report_html(batch).as_bytes(),
    )?;
    Ok(())
}
