//! Command-line interface. Each subcommand lives in its own module; this one
//! holds the options every command shares and maps errors to exit statuses.

use crate::error::{Error, InputError};
use crate::params::Rig;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[macro_use]
pub mod stdout;
mod bench;
mod calibrate;
mod check;
pub mod design;
mod export;
mod fit;
mod fit_flags;
mod input;
mod job;
mod meta_flags;
pub mod outputs;
mod plan;
mod population_flags;
mod report;
mod simulate;
mod synth;
mod synth_fleet;
mod units;
mod vocabulary;

/// Simulation, identification and throttle-law design for a pneumo-hydraulic actuator.
#[derive(Debug, Parser)]
#[command(
    name = "pneuhyd",
    version,
    about,
    long_about = None,
    after_help = "Exit status (every command): 0 done; 1 the physics failed at run time; \
2 bad input or an output that cannot be written (one line on stderr, nothing written); \
3 a batch completed with problems. See docs/exit-status.md and docs/limits.md."
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulate an experiment (throttle law + run) and write the trace CSV.
    Simulate(simulate::SimulateArgs),
    /// Identify rig parameters from measured traces, with uncertainty (FIT.json).
    Fit(fit::FitArgs),
    /// Time the standard scenarios S1, S2 and S2_60s (docs/model.md) on this machine.
    Bench(bench::BenchArgs),
    /// Design a throttle law (clarabel QPs) that reaches a target and locks within a tolerance.
    Design(Box<design::DesignArgs>),
    /// Emulate a measuring rig: a measured-like trace (sensor noise, offsets and
    /// quantisation; the rig's effects: spool lag, entrained air, sensor delay, Stribeck
    /// friction, leakage) of an experiment.
    Synth(synth::SynthArgs),
    /// Fit every trace under DIR, one joint fit per rig; write summary.csv, report.html and
    /// one FIT.json per rig (exit 3 if some traces failed or a rig has a --fail-on kind,
    /// by default a mismatch or a fit that did not converge).
    Calibrate(calibrate::CalibrateArgs),
    /// Merge the outputs of `calibrate --shard` runs into one summary.csv and report.html.
    Report(report::ReportArgs),
    /// Plan the next experiment: the run that most reduces what a fit leaves uncertain
    /// (docs/plan.md).
    Plan(Box<plan::PlanArgs>),
    /// Compare traces recorded with a designed law against the design (exit 3 when a
    /// stop lies outside the band).
    Check(check::CheckArgs),
    /// Export for other tools: an FMU of a rig, a fitted rig as a rig file, a designed law
    /// as PLC (ST) or C code (docs/export.md).
    Export(export::ExportArgs),
}

/// Options every command takes: the rig file and overrides.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct RigArgs {
    /// Rig parameter file (TOML, rig parameter names, docs/model.md; missing names take the
    /// reference rig), or a FIT.json of `fit`/`calibrate`: its fitted rig.
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
    /// Override one parameter, e.g. `--set c_eta=250` (repeatable, applied in order).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
}

impl RigArgs {
    /// The rig these options describe.
    pub fn load(&self) -> Result<Rig, InputError> {
        let mut rig = self.base()?;
        rig.apply_overrides(&self.set)?;
        Ok(rig)
    }

    /// The rig file (or the reference rig) before the `--set` overrides, for a command
    /// that sets other values first (a design on a fit).
    pub fn base(&self) -> Result<Rig, InputError> {
        match &self.rig {
            Some(p) => crate::rig_file::load(p),
            None => Ok(Rig::reference()),
        }
    }
}

/// Parses the command line, runs the command and returns the exit status
/// ([`crate::error::exit`]).
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => return command_line_error(&e),
    };
    let code = match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            warn(&format!(
                "pneuhyd: error: {}",
                crate::params::one_line(&e.to_string())
            ));
            e.exit_code()
        }
    };
    if let Some(w) = stdout::failure_warning() {
        warn(&w);
    }
    code
}

/// Runs a command's computation on a thread of rayon's pool, the calling thread waiting
/// for it once. Why: called from the main thread, every parallel phase (a fit has about a
/// hundred: residuals, Jacobians, their products) is handed to the pool while the main
/// thread sleeps until the phase is done, and each hand-off and wake-up costs tens of
/// microseconds on a virtual machine; run from a worker, the phases start and end among
/// the pool's own threads, the caller taking its share. Measured on rig A's 4-trace fit
/// (30 interleaved rounds): −3 % wall on 1 thread, −1 % on 2 (BENCHMARKS.md). Only the
/// computation, not the parsing of input: a worker's stack is Rust's default 2 MiB, the
/// main thread's 8 MiB.
fn on_pool<T: Send>(work: impl FnOnce() -> T + Send) -> T {
    rayon::scope(|_| work())
}

/// One line on stderr; a failing stderr is ignored (there is nowhere left to say it).
/// Every command writes its warnings and errors through here, never `eprintln!`, which
/// panics on a closed or full stderr (`2>/dev/full`) and would turn the work's exit
/// status into 101. The settings the library names in backquotes are said as this
/// command's flags ([`spell`]).
fn warn(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{}", spell(line));
}

/// Help and version go out as clap writes them (exit 0). Every other command-line error
/// becomes one line naming the flag, with clap's tip and where the help is (exit 2):
/// clap's own rendering takes 2–5 lines.
fn command_line_error(e: &clap::Error) -> i32 {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        return e.exit_code();
    }
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    warn(&format!("pneuhyd: error: {}", one_line_clap(e, &args)));
    crate::error::exit::BAD_INPUT
}

/// The subcommand path that `args` (program name first) name, e.g. `pneuhyd design
/// lead-table`: where the help for a bad flag is.
fn command_path(args: &[std::ffi::OsString]) -> String {
    running_command(args).0.join(" ")
}

/// The subcommand that `args` (program name first) name: its path and its clap command.
fn running_command(args: &[std::ffi::OsString]) -> (Vec<String>, clap::Command) {
    use clap::CommandFactory;
    let mut cmd = Cli::command();
    let mut path = vec!["pneuhyd".to_string()];
    for a in args.iter().skip(1) {
        let Some(a) = a.to_str() else { break };
        match cmd.find_subcommand(a) {
            Some(sub) => {
                path.push(a.to_string());
                let sub = sub.clone();
                cmd = sub;
            }
            None if a.starts_with('-') => continue,
            None => break,
        }
    }
    (path, cmd)
}

/// How the command line spells a setting the library names (`free`, `p_min`): as its
/// flag (`--free`, `--p-min`; [`fit_flags::flag_of`]).
pub fn spell_setting(field: &str) -> String {
    fit_flags::flag_of(field)
}

/// A library message with the settings it names in backquotes (`` `tol` ``) spelled as
/// flags: the fit settings, and the arguments of the command that `args` run (their clap
/// ids, `p_min` for `--p-min`), so the one table is clap's own. [`spell`] is this for
/// the process's own command line; tests give theirs.
#[cfg(test)]
pub(crate) fn spell_for(text: &str, args: &[std::ffi::OsString]) -> String {
    fit_flags::spell(text, &command_flags(args))
}

/// The arguments of the command that `args` run, each as (clap id, `--flag`).
fn command_flags(args: &[std::ffi::OsString]) -> Vec<(String, String)> {
    running_command(args)
        .1
        .get_arguments()
        .filter_map(|a| Some((a.get_id().to_string(), format!("--{}", a.get_long()?))))
        .collect()
}

/// `spell_for` for this process's command line: what every line the CLI prints (stdout's
/// [`stdout::line`], stderr's [`warn`]) goes through, so that a library text says the
/// flags of the command that printed it. The running command's flags are read once.
pub(crate) fn spell(text: &str) -> String {
    static FLAGS: std::sync::OnceLock<Vec<(String, String)>> = std::sync::OnceLock::new();
    if !text.contains('`') {
        return text.to_string();
    }
    let flags = FLAGS.get_or_init(|| {
        let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
        command_flags(&args)
    });
    fit_flags::spell(text, flags)
}

/// clap's message as one line: the error, its tips, and the command whose `--help`
/// explains the flags (`args`: the command line, program name first).
pub fn one_line_clap(e: &clap::Error, args: &[std::ffi::OsString]) -> String {
    let text = e.render().to_string();
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    let first = lines.next().unwrap_or("bad command line");
    let mut msg = first
        .strip_prefix("error:")
        .unwrap_or(first)
        .trim()
        .to_string();
    let command = command_path(args);
    let mut in_usage = false;
    for l in lines {
        if let Some(tip) = l.strip_prefix("tip:") {
            msg += &format!(" ({})", tip.trim());
        } else if l.starts_with("For more information") {
            continue;
        } else if l.starts_with("Usage:") {
            in_usage = true;
        } else if !in_usage {
            // The continuation of the error, e.g. the missing arguments.
            msg += &format!(" {l}");
        }
    }
    crate::params::one_line(&format!("{msg}; see `{command} --help`"))
}

fn dispatch(cli: Cli) -> CmdResult {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Synth(a) => synth::run(a),
        Command::Design(a) => design::run(*a),
        Command::Calibrate(a) => calibrate::run(a),
        Command::Report(a) => report::run(a),
        Command::Export(a) => export::run(a),
        Command::Plan(a) => plan::run(*a),
        Command::Check(a) => check::run(a),
    }
}

/// Result of a command: its exit status.
pub type CmdResult = Result<i32, Error>;
