//! Command-line interface (SPEC §5). Each subcommand lives in its own module; this one
//! holds the options every command shares and maps errors to exit statuses.

use crate::error::{Error, InputError};
use crate::params::Rig;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

mod bench;
mod calibrate;
pub mod design;
mod fit;
mod input;
mod meta_flags;
mod report;
mod simulate;
mod synth;

/// Simulation, identification and throttle-law design for a pneumo-hydraulic actuator.
#[derive(Debug, Parser)]
#[command(name = "pneuhyd", version, about, long_about = None)]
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
    /// Time the standard scenarios S1 and S2 (SPEC §6) on this machine.
    Bench(bench::BenchArgs),
    /// Design a throttle law (clarabel QPs) that reaches a target and locks within a tolerance.
    Design(Box<design::DesignArgs>),
    /// Emulate a measuring rig: a measured-like trace (sensor noise, offsets and
    /// quantisation; optional spool lag, entrained air, sensor delay) of an experiment.
    Synth(synth::SynthArgs),
    /// Fit every trace under DIR, one joint fit per rig; write summary.csv, report.html and
    /// one FIT.json per rig (exit 3 if some traces failed).
    Calibrate(calibrate::CalibrateArgs),
    /// Merge the outputs of `calibrate --shard` runs into one summary.csv and report.html.
    Report(report::ReportArgs),
}

/// Options every command takes: the rig file and overrides.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct RigArgs {
    /// Rig parameter file (TOML, names of SPEC §3); missing names take the reference rig.
    #[arg(long, value_name = "FILE")]
    pub rig: Option<PathBuf>,
    /// Override one parameter, e.g. `--set c_eta=250` (repeatable, applied in order).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub set: Vec<String>,
}

impl RigArgs {
    /// The rig these options describe.
    pub fn load(&self) -> Result<Rig, InputError> {
        let mut rig = match &self.rig {
            Some(p) => Rig::from_toml_file(p)?,
            None => Rig::reference(),
        };
        rig.apply_overrides(&self.set)?;
        Ok(rig)
    }
}

/// Parses the command line, runs the command and returns the exit status.
pub fn main() -> i32 {
    let result = dispatch(Cli::parse());
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pneuhyd: error: {e}");
            e.exit_code()
        }
    }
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
    }
}

/// Runs a command line (`args[0]` the program name) in this process, for tests that
/// replay documented commands; a malformed command line is an [`InputError`].
pub fn run_from<I, T>(args: I) -> CmdResult
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = Cli::try_parse_from(args)
        .map_err(|e| InputError::new(crate::params::one_line(&e.to_string())))?;
    dispatch(cli)
}

/// Result of a command: its exit status.
pub type CmdResult = Result<i32, Error>;
