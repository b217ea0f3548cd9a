//! `pneuhyd fit TRACE... --free NAME,NAME,... --out FIT.json`, with the trace
//! readers' flags, per-file metadata flags and `--job`.

use super::fit_flags;
use super::input::ReadArgs;
use super::job::{self, or_job, FitJob};
use super::meta_flags;
use super::outputs::{self, Output};
use super::{CmdResult, RigArgs};
use crate::error::{Error, InputError};
use crate::fit::{self, FitSettings, FitSettingsPatch};
use crate::limits;
use crate::trace::{ColumnMap, ReadOptions, Trace};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Args)]
#[command(
    after_help = "Trace files: CSV (trace columns such as time_s, position_mm, any delimiter; see --delimiter \
and the other dialect flags), NI TDMS, ASAM MDF4 and MATLAB .mat, chosen by extension or \
--format; --map names their channels. A job file (--job) holds any of these settings; flags \
override it. See docs/formats.md and docs/jobs.md.\n\nStatus (printed, and in FIT.json): \
ok; fitted-with-warnings (a parameter on a bound or not determined by the data, residuals above \
the noise, a fixed parameter the data contradict); mismatch (a \
trace the model does not explain: RMSE above 3x its noise); not-converged. Exit status: 0 \
done; 3 the fit has one of the --fail-on kinds (default mismatch,not-converged; FIT.json is \
written either way); 2 bad input (one line on stderr, nothing written); see docs/fit.md and \
docs/exit-status.md."
)]
pub struct FitArgs {
    /// Measured traces, fitted jointly: one rig, each trace replayed from its recorded
    /// throttle opening and its own fitted initial position. Metadata read: `valve` (1 or
    /// -1, default 1) and `chambers` (settled, the default; reversed: the log starts at
    /// the valve switch; exhausted: both chambers start at p_0) and `throttle_replay`
    /// (auto, the default: isolated jumps of the logged command are replayed as jumps at
    /// a command phase fitted per trace; zoh: from the sample that first logs the new
    /// value; midpoint: half a sample earlier; linear; docs/formats.md, "How a fit reads
    /// the throttle") and, for a trace that logs its supply pressure (p_s), `supply_replay`
    /// (auto, the default: the fit runs with the reading replayed as the supply and with
    /// the rig's modelled supply, and keeps the one with the lower BIC; logged; modelled;
    /// docs/formats.md, "How a fit reads the supply pressure"); set them with --valve,
    /// --chambers, --meta without editing the files. May come from --job.
    #[arg(value_name = "TRACE")]
    traces: Vec<PathBuf>,
    /// Settings from a job file (TOML: the flags' settings under their names, traces
    /// included; see docs/jobs.md). Flags given as well override the file.
    #[arg(long, value_name = "JOB.toml")]
    job: Option<PathBuf>,
    /// Output FIT.json (parameters with stderr and 95% intervals, correlation, RMSE per
    /// trace and channel, warnings, settings); written atomically, deterministic.
    /// Required (here or in --job).
    #[arg(long, value_name = "FIT.json")]
    out: Option<PathBuf>,
    /// Traces to check the fitted rig on (not fitted; only their initial position is).
    #[arg(long, value_name = "TRACE", num_args = 1..)]
    validate: Vec<PathBuf>,
    /// Write an SVG of measured vs model position and pressures, with residuals, per
    /// trace (written atomically).
    #[arg(long, value_name = "FIT.svg")]
    plot: Option<PathBuf>,
    /// Channel map for foreign files: CHANNEL=NAME[:UNIT],... where NAME is a CSV column,
    /// a TDMS or MDF4 `group/channel` (or just `channel` when unique) or a MAT
    /// `variable` or `struct/field`; UNIT as the trace CSV's column suffixes (s, ms; m, mm;
    /// m_s; pa, bar, barg). A binary file's own unit is used when UNIT is left out and
    /// checked against it when given (docs/formats.md).
    #[arg(long, value_name = "MAP")]
    map: Option<String>,
    #[command(flatten)]
    fit: FitSettingsPatch,
    /// Skip the plausibility checks of the traces before the fit (docs/formats.md, "Checks
    /// before a fit"): position within the stroke, pressures within 1 kPa–100 MPa absolute,
    /// times in seconds, motion in the valve's direction. Without this flag a trace that
    /// fails one is refused with exit 2 and a line naming the column and the likely fix.
    #[arg(long)]
    no_checks: bool,
    #[command(flatten)]
    read: ReadArgs,
    #[command(flatten)]
    meta: meta_flags::MetaArgs,
    #[command(flatten)]
    rig: RigArgs,
}

/// Refuses, before any work, outputs that would overwrite an input or each other, and a
/// trace given twice (it would count twice in the joint fit).
fn check_files(
    traces: &[PathBuf],
    validate: &[PathBuf],
    a: &FitArgs,
    out: &std::path::Path,
    plot: Option<&PathBuf>,
) -> Result<(), InputError> {
    let mut inputs: Vec<&std::path::Path> = traces.iter().map(PathBuf::as_path).collect();
    inputs.extend(validate.iter().map(PathBuf::as_path));
    inputs.extend(a.rig.rig.as_deref());
    inputs.extend(a.job.as_deref());
    let mut outputs = vec![Output {
        flag: "--out",
        path: out,
    }];
    if let Some(p) = plot {
        outputs.push(Output {
            flag: "--plot",
            path: p,
        });
    }
    outputs::check_files(&inputs, &outputs)?;
    outputs::check_distinct_inputs(&inputs)
}

pub fn run(a: FitArgs) -> CmdResult {
    let t0 = Instant::now();
    let job: FitJob = match &a.job {
        Some(p) => job::load(p)?,
        None => FitJob::default(),
    };
    let rig = job::start_rig(&a.rig, job.rig_file.as_deref(), job.rig.as_ref())?;
    let traces_given = or_job(&a.traces, &job.traces);
    if traces_given.is_empty() {
        return Err(InputError::new(
            "fit: give at least one TRACE (or `traces` in the --job file); see `pneuhyd fit --help`",
        )
        .into());
    }
    let out_path = a.out.clone().or(job.out.clone()).ok_or_else(|| {
        InputError::new("--out: give the FIT.json to write (or `out` in the --job file); see `pneuhyd fit --help`")
    })?;
    if a.fit
        .free
        .as_ref()
        .or(job.fit.free.as_ref())
        .is_none_or(|f| f.iter().all(|n| n.trim().is_empty()))
    {
        return Err(InputError::new(
            "--free: name the parameters to fit (or `free` in the --job file); see `pneuhyd fit --help`",
        )
        .into());
    }
    let settings = fit_flags::build(&FitSettings::default(), &job.fit, &a.fit)?;
    let gates = fit_flags::gates(&job.fit, &a.fit)?;
    settings
        .check_start(&crate::calibrate::rig_map(&rig), false)
        .map_err(fit_flags::settings_error)?;
    let map = a.map.clone().or(job.map.clone());
    let read_opts = ReadOptions {
        p_0: rig.p_0,
        map: match &map {
            Some(m) => ColumnMap::parse(m).map_err(|e| e.context("--map"))?,
            None => ColumnMap::empty(),
        },
        dialect: a.read.dialect(job.dialect.clone().unwrap_or_default())?,
        format: a.read.format(job.format)?,
    };
    let effects = fit::select::parse_effects(&settings.select)?;
    let validate = or_job(&a.validate, &job.validate);
    check_files(
        &traces_given,
        &validate,
        &a,
        &out_path,
        a.plot.as_ref().or(job.plot.as_ref()),
    )?;
    let mut all_paths = traces_given.clone();
    all_paths.extend(validate.iter().cloned());
    let meta = meta_flags::MetaArgs {
        valve: or_job(&a.meta.valve, &job.valve),
        chambers: or_job(&a.meta.chambers, &job.chambers),
        rig_name: or_job(&a.meta.rig_name, &job.rig_name),
        meta: or_job(&a.meta.meta, &job.meta),
    }
    .parse(&all_paths)?;
    let checks = !a.no_checks;
    let traces = meta_flags::read_traces(&traces_given, &read_opts, &meta, checks, rig.stroke)?;
    let validation = meta_flags::read_traces(&validate, &read_opts, &meta, checks, rig.stroke)?;
    settings
        .choose_traces(&traces)
        .map_err(fit_flags::settings_error)?;
    for t in traces.iter().chain(&validation) {
        crate::trace::limits::replay_span(t)?;
    }
    let rows: usize = traces.iter().chain(&validation).map(Trace::len).sum();
    limits::fit_size(rows, settings.free.len()).map_err(|e| e.context("fit"))?;
    crate::trace::limits::fit_memory(&traces, settings.free.len()).map_err(|e| e.context("fit"))?;
    for tr in validation.iter() {
        fit::replay_law(tr)?;
    }
    let pb =
        indicatif::ProgressBar::with_draw_target(None, indicatif::ProgressDrawTarget::stderr());
    pb.set_style(
        indicatif::ProgressStyle::with_template("{spinner} fit: {pos} simulations, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    let result = super::on_pool(|| {
        fit::fit_and_validate(&rig, &traces, &validation, &settings, &effects, Some(&pb))
    });
    pb.finish_and_clear();
    let out = result?;
    fit::write_fit_json(&out_path, &out)?;
    if let Some(p) = a.plot.as_ref().or(job.plot.as_ref()) {
        let fitted = fitted_rig(&rig, &out)?;
        let mut all = traces.clone();
        all.extend(validation.iter().cloned());
        let mut fits = out.traces.clone();
        fits.extend(out.validation.iter().cloned());
        fit::report::plot_fit(p, &fitted, &all, &fits, settings.sensor_offsets)?;
    }
    for e in &out.settings.excluded {
        say!("excluded from the fit: {e} (--exclude-trace)");
    }
    if !out.settings.weight.is_empty() {
        if let Ok(c) = settings.choose_traces(&traces) {
            for (t, w) in c.traces.iter().zip(&c.weights).filter(|(_, w)| **w != 1.0) {
                say!(
                    "weighted: {} by {w} (its noise variance divided by it; --weight)",
                    t.source
                );
            }
        }
    }
    let table = fit::select::table(&out.selection);
    if !table.is_empty() {
        say!("{}", table.trim_end_matches('\n'));
    }
    let text = fit::report::text(&out, Some(t0.elapsed().as_secs_f64()));
    say!("{}", text.trim_end_matches('\n'));
    if let Some(d) = &out.diagnosis {
        say!("{}", d.line());
    }
    say!("status: {}", out.status);
    let tripped: Vec<&str> = gates
        .iter()
        .filter(|g| g.trips(out.converged, &out.warnings))
        .map(|g| g.name())
        .collect();
    if tripped.is_empty() {
        Ok(0)
    } else {
        say!(
            "exit status 3: the fit has {} (--fail-on; see docs/exit-status.md)",
            tripped.join(", ")
        );
        Ok(3)
    }
}

fn fitted_rig(
    start: &crate::params::Rig,
    out: &fit::FitOutcome,
) -> Result<crate::params::Rig, Error> {
    let mut r = *start;
    for (k, v) in &out.rig {
        r.set(k, *v)?;
    }
    Ok(r)
}
