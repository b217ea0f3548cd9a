//! `pneuhyd calibrate DIR --free NAMES --out OUTDIR`: batch calibration.

use super::fit_flags::{self, settings_error};
use super::input::ReadArgs;
use super::job::{self, CalibrateJob};
use super::{CmdResult, RigArgs};
use crate::calibrate::input::{GroupBy, InputSettings};
use crate::calibrate::shard::Shard;
use crate::calibrate::{self, BatchSettings, Options};
use crate::error::InputError;
use crate::fit::{FitSettings, FitSettingsPatch, Verdict};
use clap::Args;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

/// Exit status: 0 every trace fitted and no rig has a `--fail-on` kind; 3 some traces
/// failed (unreadable, unusable, or their group's fit failed) or a rig has a `--fail-on`
/// kind (default: mismatch, not-converged) — the batch still completes and reports each
/// with its reason; 2 bad input (DIR missing or without
/// traces, bad --shard, unknown --free name, ...) or an unwritable OUTDIR, with one line
/// on stderr. The one table is `crate::error::exit` (docs/exit-status.md).
#[derive(Debug, Args)]
#[command(
    after_help = "Status of each trace and rig (report, summary.csv): ok; \
fitted-with-warnings (a parameter on a bound or not determined by the data, residuals above \
the noise, a fixed parameter the data contradict); mismatch (the \
model does not explain the trace: RMSE above 3x its noise); not-converged; failed. Exit \
status: 0 when every trace fitted and no rig has a --fail-on kind; 3 when some traces failed \
or a rig has one (default mismatch,not-converged; the batch completes and summary.csv says \
why for each trace); 2 on bad input or an output that cannot be written (one line on \
stderr); see docs/exit-status.md.\n\nOutputs (all written atomically): OUTDIR/summary.csv (one row \
per trace), OUTDIR/report.html (self-contained), OUTDIR/groups/<group>/FIT.json per group, \
OUTDIR/job.toml (the effective settings as a job file for --job), plus the records that \
--resume and `pneuhyd report` read (batch.json, groups/<group>/{result,curves,inputs}.json). \
See docs/calibrate.md, docs/formats.md (TDMS, MDF4, MAT, CSV dialects) and docs/jobs.md."
)]
pub struct CalibrateArgs {
    /// Directory searched recursively for trace files (--pattern; by default *.csv,
    /// *.tdms, *.mf4, *.mdf, *.mat). Traces with the same `rig` metadata are fitted
    /// jointly (--group-by metadata); a trace without it alone. May come from --job.
    #[arg(value_name = "DIR")]
    dir: Option<PathBuf>,
    /// Settings from a job file (TOML: the flags' settings under their names; see
    /// docs/jobs.md). Flags given as well override the file. Every run writes its
    /// effective settings as OUTDIR/job.toml, a job file that reproduces it.
    #[arg(long, value_name = "JOB.toml")]
    job: Option<PathBuf>,
    /// Output directory (created if needed). If it lies inside DIR it is not searched, so
    /// it may not be DIR nor a directory of DIR that holds traces. May come from --job.
    #[arg(long, value_name = "OUTDIR")]
    out: Option<PathBuf>,
    /// Column map for foreign exports, `CHANNEL=NAME[:UNIT],...` (as for `fit`; NAME is a
    /// column, a TDMS/MDF4 `group/channel` or a MAT `variable`/`struct/field`).
    #[arg(long, value_name = "MAP")]
    map: Option<String>,
    /// Which files under DIR are traces: a glob on the file name, or on the path
    /// relative to DIR when it contains '/' (repeatable; case-insensitive)
    /// [default: *.csv *.tdms *.mf4 *.mdf *.mat].
    #[arg(long, value_name = "GLOB")]
    pattern: Vec<String>,
    /// How traces are grouped into joint fits: metadata (the `rig` each file declares)
    /// or folder (one rig per folder under DIR; files directly in DIR by metadata)
    /// [default: metadata].
    #[arg(long, value_name = "HOW")]
    group_by: Option<String>,
    #[command(flatten)]
    fit: FitSettingsPatch,
    #[command(flatten)]
    meta: super::meta_flags::BatchMetaArgs,
    #[command(flatten)]
    read: ReadArgs,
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
    /// Skip the plausibility checks of each trace before the fit (docs/formats.md, "Checks
    /// before a fit"). Without this flag a trace whose position leaves the stroke, whose
    /// pressures lie outside 1 kPa–100 MPa absolute, whose times are not seconds or which
    /// moves against its valve is an error row naming the fix; the batch goes on.
    #[arg(long)]
    no_checks: bool,
    #[command(flatten)]
    rig: RigArgs,
    #[command(flatten)]
    population: super::population_flags::PopulationFlags,
}

fn traces(n: usize) -> String {
    if n == 1 {
        "1 trace".into()
    } else {
        format!("{n} traces")
    }
}

/// The batch options these arguments describe: each flag given, else the job file's
/// value, else the default.
fn options(a: &CalibrateArgs) -> Result<Options, InputError> {
    let job: CalibrateJob = match &a.job {
        Some(p) => job::load(p)?,
        None => CalibrateJob::default(),
    };
    let rig = job::start_rig(&a.rig, job.rig_file.as_deref(), job.rig.as_ref())?;
    let mut s = BatchSettings::new(vec![], &rig);
    let base = FitSettings {
        free: calibrate::DEFAULT_FREE
            .split(',')
            .map(String::from)
            .collect(),
        ..FitSettings::default()
    };
    s.fit = fit_flags::build(&base, &job.fit, &a.fit)?;
    let gates = fit_flags::gates(&job.fit, &a.fit)?;
    s.map = a.map.clone().or(job.map.clone());
    s.no_checks = a.no_checks;
    let base = job.input.clone().unwrap_or_default();
    s.input = InputSettings {
        patterns: if a.pattern.is_empty() {
            base.patterns
        } else {
            a.pattern.clone()
        },
        group_by: match &a.group_by {
            Some(g) => GroupBy::parse(g)?,
            None => base.group_by,
        },
        format: a.read.format(base.format)?,
        dialect: a.read.dialect(base.dialect)?,
    };
    s.check_fit().map_err(settings_error)?;
    s.validate()?;
    let shard = match &a.shard {
        Some(x) => Shard::parse(x)?,
        None => Shard::ALL,
    };
    let jobs = match a.jobs.or(job.jobs) {
        Some(0) => return Err(InputError::new("--jobs: must be at least 1")),
        Some(n) => crate::limits::count("--jobs", n, crate::limits::MAX_JOBS)?,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let dir = a.dir.clone().or(job.dir.clone()).ok_or_else(|| {
        InputError::new("calibrate: give the DIR of traces (or `dir` in the --job file); see `pneuhyd calibrate --help`")
    })?;
    let out = a.out.clone().or(job.out.clone()).ok_or_else(|| {
        InputError::new("--out: give the output directory (or `out` in the --job file); see `pneuhyd calibrate --help`")
    })?;
    if !dir.is_dir() {
        return Err(InputError::new(format!(
            "{}: no such directory (calibrate takes the directory that holds the traces)",
            dir.display()
        )));
    }
    super::outputs::check_out_dir(
        super::outputs::Output {
            flag: "--out",
            path: &out,
        },
        &dir,
    )?;
    s.overrides = crate::trace::overrides::OverrideTexts {
        valve: job::or_job(&a.meta.valve, &job.valve),
        chambers: job::or_job(&a.meta.chambers, &job.chambers),
        rig_name: vec![],
        meta: job::or_job(&a.meta.meta, &job.meta),
    };
    if !s.overrides.is_empty() {
        // Read against the batch's files here, so that a bad value names its flag.
        let found = calibrate::discover::discover_matching(&dir, Some(&out), &s.input.matcher()?)?;
        let rel: Vec<PathBuf> = found.iter().map(|f| PathBuf::from(&f.rel)).collect();
        let parsed = s
            .overrides
            .parse(&rel)
            .map_err(super::meta_flags::override_error)?;
        if parsed.iter().any(|o| o.key == "rig") {
            return Err(InputError::new(
                "--meta: calibrate groups the traces by their own `rig` metadata (or by folder, \
                 --group-by folder); it cannot be given on the command line",
            ));
        }
    }
    Ok(Options {
        dir,
        out,
        rig,
        settings: s,
        jobs,
        shard,
        resume: a.resume,
        progress: std::io::stderr().is_terminal(),
        fail_on: gates,
    })
}

pub fn run(a: CalibrateArgs) -> CmdResult {
    if let Some(r) = a.population.standalone(
        a.out.as_deref(),
        &super::fit_flags::gates(&FitSettingsPatch::default(), &a.fit)?,
    ) {
        return Ok(r?);
    }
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
                r.verdict.word(),
                traces(r.traces)
            );
        } else {
            say!(
                "group {}: {} ({}{errors})",
                r.id,
                r.verdict.word(),
                traces(r.traces)
            );
        }
    }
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
    let counts: Vec<String> = Verdict::ALL
        .iter()
        .map(|&v| {
            let n = out.runs.iter().filter(|r| r.verdict == v).count();
            format!("{n} {}", v.word())
        })
        .collect();
    say!(
        "{} in {} groups{share}: {}; {failed} traces failed{}",
        traces(n_traces),
        out.runs.len(),
        counts.join(", "),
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
            "exit status {}: {} (see summary.csv; the kinds that fail are set by --fail-on, docs/exit-status.md)",
            out.exit,
            out.exit_why.join(", ")
        );
    }
    Ok(a.population.after_fits(&opts.out, &opts.fail_on, out.exit))
}
