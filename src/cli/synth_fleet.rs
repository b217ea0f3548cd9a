//! The fleet flags of `synth` (`--fleet N --spread NAME=REL,... --defect K:NAME*F`): a
//! fleet of emulated rigs, one folder of traces each, and its truth file
//! (`crate::synth::fleet`, docs/fleet.md).

use super::CmdResult;
use crate::error::InputError;
use crate::params::Rig;
use crate::synth::fleet::{write_fleet, FleetSpec};
use crate::synth::SynthOptions;
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct FleetFlags {
    /// Emulate a fleet of N rigs instead of one trace: --out is a directory that gets
    /// one folder per rig (R01, R02, ...) with a trace of each --experiment (named after
    /// its file, `# rig = R01`), and truth.json (every rig's drawn values, the planted
    /// defects, the population). --seed seeds every draw and trace. See docs/fleet.md.
    #[arg(long, value_name = "N")]
    fleet: Option<usize>,
    /// With --fleet: the population's log-normal spreads, NAME=REL,...: each rig's
    /// value is the base rig's (--rig/--set; the median) times exp(REL·z), z standard
    /// normal (REL is the sd of ln value, about the relative spread).
    #[arg(long, value_name = "NAME=REL,...", value_delimiter = ',')]
    spread: Vec<String>,
    /// With --fleet: a planted defect, K:NAME*FACTOR (rig K's drawn value times FACTOR)
    /// or K:NAME=VALUE (set), K from 1 (repeatable): `3:air_fraction*10`,
    /// `17:g_leak=2e-13`, `29:c_eta*2`.
    #[arg(long, value_name = "K:NAME*F")]
    defect: Vec<String>,
}

impl FleetFlags {
    /// The fleet, when `--fleet` is given (`None` otherwise, or an error when its
    /// companions are given without it).
    pub fn run(
        &self,
        base: &Rig,
        experiments: &[PathBuf],
        out: &Path,
        sensors: &SynthOptions,
    ) -> Option<CmdResult> {
        let Some(n) = self.fleet else {
            if !self.spread.is_empty() || !self.defect.is_empty() {
                return Some(Err(InputError::new(
                    "--spread and --defect go with --fleet N",
                )
                .into()));
            }
            return None;
        };
        Some(self.write(n, base, experiments, out, sensors))
    }

    fn write(
        &self,
        n: usize,
        base: &Rig,
        experiments: &[PathBuf],
        out: &Path,
        sensors: &SynthOptions,
    ) -> CmdResult {
        let spec = FleetSpec::from_files(
            n,
            &self.spread,
            &self.defect,
            base,
            experiments,
            out,
            sensors,
        )?;
        let truth = write_fleet(&spec, out)?;
        if spec.experiments.is_empty() {
            say!(
                "wrote {}/truth.json: {n} rigs, no traces (no --experiment); {} with planted defects",
                out.display(),
                truth.outliers.len()
            );
            return Ok(0);
        }
        say!(
            "wrote {} rigs × {} traces under {} and {}/truth.json ({} with planted defects: {})",
            n,
            spec.experiments.len(),
            out.display(),
            out.display(),
            truth.outliers.len(),
            if truth.outliers.is_empty() {
                "none".to_string()
            } else {
                truth.outliers.join(", ")
            }
        );
        Ok(0)
    }
}
