//! `pneuhyd calibrate DIR --free NAMES --out OUTDIR`: batch calibration (SPEC §5).

use super::{CmdResult, RigArgs};
use crate::calibrate::shard::Shard;
use crate::calibrate::store::GroupStatus;
use crate::calibrate::{self, BatchSettings, Bound, Options};
use crate::error::InputError;
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

/// Exit status: 0 every trace fitted in a converged fit; 3 some traces failed (unreadable,
/// unusable, or their group's fit failed) or a group's fit did not converge — the batch
/// still completes and reports each with its reason; 2 bad input (DIR missing or without
/// traces, bad --shard, unknown --free name, ...) or an unwritable OUTDIR, with one line
/// on stderr. The one table is `crate::error::exit` (docs/exit-status.md).
#[derive(Debug, Args)]
#[command(
    after_help = "Exit status: 0 when every trace fitted in a converged fit; 3 when \
some traces failed or a group did not converge (the batch completes and summary.csv says \
why for each trace); 2 on bad input or an output that cannot be written (one line on \
stderr); see docs/exit-status.md.\n\nOutputs (all written atomically): OUTDIR/summary.csv (one row \
per trace), OUTDIR/report.html (self-contained), OUTDIR/groups/<group>/FIT.json per group, \
plus the records that --resume and `pneuhyd report` read (batch.json, \
groups/<group>/{result,curves,inputs}.json). See docs/calibrate.md."
)]
pub struct CalibrateArgs {
    /// Directory searched recursively for trace files (*.csv, SPEC §4). Traces with the
    /// same `# rig = NAME` metadata are fitted jointly; a trace without it alone.
    #[arg(value_name = "DIR")]
    dir: PathBuf,
    /// Parameters to fit, comma-separated (names of SPEC §3); the others stay at the rig's
    /// values.
    #[arg(long, value_name = "NAMES", default_value = calibrate::DEFAULT_FREE)]
    free: String,
    /// Output directory (created if needed). If it lies inside DIR it is not searched, so
    /// it may not be DIR nor a directory of DIR that holds traces.
    #[arg(long, value_name = "OUTDIR")]
    out: PathBuf,
    /// Bound a free parameter, `NAME=LO:HI` in SI units (repeatable).
    #[arg(long = "bound", value_name = "NAME=LO:HI")]
    bounds: Vec<String>,
    /// Optimisation method of the fitter: levenberg-marquardt or nelder-mead.
    #[arg(long, value_name = "METHOD", default_value_t = calibrate::fit_defaults().method)]
    method: String,
    /// Number of starts of the fitter per group.
    #[arg(long, value_name = "N", default_value_t = calibrate::fit_defaults().multistart)]
    multistart: usize,
    /// Relative tolerance of the fit (the fitter's rtol).
    #[arg(long, value_name = "RTOL", default_value_t = calibrate::fit_defaults().rtol)]
    rtol: f64,
    /// Iteration limit of the fitter per group (0: the fitter's own default, 100 for
    /// Levenberg–Marquardt and 4000 for Nelder–Mead).
    #[arg(long, value_name = "N", default_value_t = calibrate::fit_defaults().max_iters)]
    max_iters: usize,
    /// Free parameters to profile (comma-separated).
    #[arg(long, value_name = "NAMES")]
    profile: Option<String>,
    /// Column map for foreign exports, `CHANNEL=COLUMN[:UNIT],...` (as for `fit`).
    #[arg(long, value_name = "MAP")]
    map: Option<String>,
    /// Groups fitted in parallel [default: the number of CPU cores; at most 256]. The
    /// outputs do not depend on it.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Run only a stable share of the groups: K of N (1-based), for a cluster job array
    /// (Slurm --array=1-N: --shard $SLURM_ARRAY_TASK_ID/N; Kubernetes indexed jobs:
    /// --shard $((JOB_COMPLETION_INDEX+1))/N). Give each shard its own OUTDIR and merge
    /// them with `pneuhyd report`.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// Skip groups whose outputs in OUTDIR are complete and whose input files, settings
    /// and pneuhyd version are unchanged (content hashes), so an interrupted batch
    /// continues where it stopped. The outputs are the same as without it.
    #[arg(long)]
    resume: bool,
    #[command(flatten)]
    rig: RigArgs,
}

fn traces(n: usize) -> String {
    if n == 1 {
        "1 trace".into()
    } else {
        format!("{n} traces")
    }
}

fn names(s: &str) -> Vec<String> {
    s.split(',')
        .map(str::trim)
        .filter(|n| !n.is_empty())
        .map(String::from)
        .collect()
}

fn parse_bound(s: &str) -> Result<Bound, InputError> {
    let bad = || {
        InputError::new(format!(
            "--bound '{s}': expected NAME=LO:HI, e.g. c_eta=50:2000"
        ))
    };
    let (name, range) = s.split_once('=').ok_or_else(bad)?;
    let (lo, hi) = range.split_once(':').ok_or_else(bad)?;
    let num = |x: &str| x.trim().parse::<f64>().map_err(|_| bad());
    Ok(Bound {
        name: name.trim().to_string(),
        lo: num(lo)?,
        hi: num(hi)?,
    })
}

/// The batch options these arguments describe.
fn options(a: &CalibrateArgs) -> Result<Options, InputError> {
    let rig = a.rig.load()?;
    let mut s = BatchSettings::new(names(&a.free), &rig);
    s.bounds = a
        .bounds
        .iter()
        .map(|b| parse_bound(b))
        .collect::<Result<_, _>>()?;
    s.method = a.method.clone();
    s.multistart = a.multistart;
    s.rtol = a.rtol;
    s.max_iters = a.max_iters;
    if let Some(p) = &a.profile {
        s.profile = names(p);
    }
    s.map = a.map.clone();
    s.validate()?;
    let shard = match &a.shard {
        Some(x) => Shard::parse(x)?,
        None => Shard::ALL,
    };
    let jobs = match a.jobs {
        Some(0) => return Err(InputError::new("--jobs: must be at least 1")),
        Some(n) => crate::limits::count("--jobs", n, crate::limits::MAX_JOBS)?,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    crate::limits::count("--multistart", a.multistart, crate::limits::MAX_MULTISTART)?;
    if !a.dir.is_dir() {
        return Err(InputError::new(format!(
            "{}: no such directory (calibrate takes the directory that holds the traces)",
            a.dir.display()
        )));
    }
    super::outputs::check_out_dir(
        super::outputs::Output {
            flag: "--out",
            path: &a.out,
        },
        &a.dir,
    )?;
    Ok(Options {
        dir: a.dir.clone(),
        out: a.out.clone(),
        rig,
        settings: s,
        jobs,
        shard,
        resume: a.resume,
        progress: std::io::stderr().is_terminal(),
    })
}

pub fn run(a: CalibrateArgs) -> CmdResult {
    let opts = options(&a)?;
    let t0 = Instant::now();
    let out = calibrate::calibrate(&opts)?;
    let mut skipped = 0;
    for r in &out.runs {
        let errors = if r.errors > 0 {
            format!(", {} failed", r.errors)
        } else {
            String::new()
        };
        if r.skipped {
            skipped += 1;
            say!(
                "group {}: skipped, inputs and settings unchanged ({}; {}{errors})",
                r.id,
                r.status.words(),
                traces(r.traces)
            );
        } else {
            say!(
                "group {}: {} ({}{errors})",
                r.id,
                r.status.words(),
                traces(r.traces)
            );
        }
    }
    let count = |s: GroupStatus| out.runs.iter().filter(|r| r.status == s).count();
    let n_traces: usize = out.runs.iter().map(|r| r.traces).sum();
    let failed: usize = out.runs.iter().map(|r| r.errors).sum();
    let share = if opts.shard.n > 1 {
        format!(
            " (shard {}: {} of {} groups)",
            opts.shard,
            out.runs.len(),
            out.total_groups
        )
    } else {
        String::new()
    };
    say!(
        "{} in {} groups{share}: {} fitted, {} not converged, {} failed, {} without a readable trace; {failed} traces failed{}",
        traces(n_traces),
        out.runs.len(),
        count(GroupStatus::Fitted),
        count(GroupStatus::NotConverged),
        count(GroupStatus::Failed),
        count(GroupStatus::NoTraces),
        if opts.resume {
            format!("; resume: {skipped} groups skipped")
        } else {
            String::new()
        }
    );
    say!(
        "wrote {0}/summary.csv, {0}/report.html, {0}/groups/*/FIT.json in {1:.1} s (wall) on {2} threads",
        opts.out.display(),
        t0.elapsed().as_secs_f64(),
        opts.jobs
    );
    if out.exit != 0 {
        say!(
            "exit status {}: some traces failed or a fit did not converge (see summary.csv)",
            out.exit
        );
    }
    Ok(out.exit)
}
