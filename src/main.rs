//! The `pneuhyd` command-line tool; see `pneuhyd --help`.
//!
//! The commands (`cli/`) belong to the binary, not to the library's API. They name the
//! library's modules as `crate::…`, as the library's own code does, through the imports
//! below.

use pneuhyd::{
    calibrate, design, error, experiment, export, fit, job, law, limits, model, numfmt, params,
    plan, record, scenarios, simulate, synth, trace,
};

mod cli;

fn main() {
    std::process::exit(cli::main());
}
