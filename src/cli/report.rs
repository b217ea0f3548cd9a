//! `pneuhyd report OUTDIR...`: merge the outputs of calibrate shards into one summary and
//! report.

use super::CmdResult;
use crate::calibrate::report;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
#[command(
    after_help = "Exit status: 0 when every trace fitted and no rig has a --fail-on \
kind; 3 when some traces failed or a rig has one (default mismatch,not-converged, as for \
calibrate); 2 when an OUTDIR is not a finished calibrate \
output, the OUTDIRs are not shards of one batch, a shard is missing, or an output cannot be \
written (docs/exit-status.md).\n\nThe merged \
summary.csv and report.html are byte for byte what one unsharded calibrate run writes."
)]
pub struct ReportArgs {
    /// Output directories of `pneuhyd calibrate` (typically one per --shard K/N of one
    /// batch: same DIR, settings and pneuhyd version).
    #[arg(value_name = "OUTDIR", required = true)]
    outdirs: Vec<PathBuf>,
    /// Where to write summary.csv and report.html [default: the first OUTDIR].
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Write a report of the groups present even if some shards are missing (exit 3).
    #[arg(long)]
    partial: bool,
    /// Exit with status 3 when any rig has one of these, comma-separated: mismatch,
    /// bound, undetermined, not-converged (as `calibrate --fail-on`; docs/exit-status.md)
    /// [default: mismatch,not-converged].
    #[arg(long, value_name = "WHAT,...", value_delimiter = ',')]
    fail_on: Vec<String>,
}

pub fn run(a: ReportArgs) -> CmdResult {
    // The same gates and message as fit's and calibrate's --fail-on.
    let gates = crate::fit::FitSettingsPatch {
        fail_on: Some(a.fail_on.clone()),
        ..Default::default()
    }
    .gates()
    .map_err(super::fit_flags::settings_error)?;
    let batch = report::load(&a.outdirs, a.partial)?;
    let out = a.out.clone().unwrap_or_else(|| a.outdirs[0].clone());
    report::write(&batch, &out)?;
    let traces: usize = batch.groups.iter().map(|g| g.result.rows.len()).sum();
    say!(
        "merged {} groups ({traces} traces) from {} output directories into {}/summary.csv and {}/report.html",
        batch.groups.len(),
        a.outdirs.len(),
        out.display(),
        out.display()
    );
    let mut code = batch.exit_code(&gates);
    if !batch.missing.is_empty() {
        say!(
            "partial: {} of {} groups missing",
            batch.missing.len(),
            batch.all.len()
        );
        code = 3;
    }
    Ok(code)
}
