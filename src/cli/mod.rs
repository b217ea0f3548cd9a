//! Command-line interface (SPEC §5). Each subcommand lives in its own module; this one
//! holds the options every command shares and maps errors to exit statuses.

use crate::error::{Error, InputError};
use crate::params::Rig;
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

mod bench;
mod fit;
mod simulate;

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
}

/// Options every command takes: the rig file and overrides.
#[derive(Debug, Clone, Args)]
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
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Fit(a) => fit::run(a),
        Command::Bench(a) => bench::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pneuhyd: error: {e}");
            e.exit_code()
        }
    }
}

/// Result of a command: its exit status.
pub type CmdResult = Result<i32, Error>;
