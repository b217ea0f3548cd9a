//! `pneuhyd synth --experiment EXP.toml --out TRACE.csv --seed N`: a measured-like trace
//! from the rig emulator (see [`crate::synth`]).

use super::{CmdResult, RigArgs};
use crate::error::InputError;
use crate::experiment::Experiment;
use crate::synth::{synthesize, LogPhase, SynthOptions};
use crate::trace::write_trace;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Experiment file: a [law] table and a [run] table (y0, valve, t_end, rate_hz,
    /// chambers), as for `simulate`. With --fleet, repeatable: every rig runs each
    /// (none: truth.json only, the rigs for `design --fleet --check-rigs`).
    #[arg(long, value_name = "EXP.toml")]
    experiment: Vec<PathBuf>,
    /// Output trace (trace CSV, pressures in Pa); written atomically. With --fleet, the
    /// fleet's directory.
    #[arg(long, value_name = "TRACE.csv")]
    out: PathBuf,
    #[command(flatten)]
    fleet: crate::cli::synth_fleet::FleetFlags,
    /// Seed of every random number in the trace: the same inputs and seed give the
    /// same bytes.
    #[arg(long, value_name = "N")]
    seed: u64,
    /// Rig name written as `# rig = NAME` (the group key of `calibrate`); default: the
    /// rig file's name without its extension, none without --rig.
    #[arg(long, value_name = "NAME")]
    rig_name: Option<String>,
    /// DAQ rate, Hz; default: the experiment's rate_hz.
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    rate: Option<f64>,
    /// Standard deviation of the position sensor's noise, m.
    #[arg(
        long,
        value_name = "M",
        default_value_t = 5e-6,
        allow_negative_numbers = true
    )]
    position_noise: f64,
    /// Resolution of the position sensor, m (0 = none).
    #[arg(
        long,
        value_name = "M",
        default_value_t = 1e-6,
        allow_negative_numbers = true
    )]
    position_step: f64,
    /// Standard deviation of the pressure sensors' noise, Pa.
    #[arg(
        long,
        value_name = "PA",
        default_value_t = 500.0,
        allow_negative_numbers = true
    )]
    pressure_noise: f64,
    /// Standard deviation of each pressure sensor's offset, drawn once per trace, Pa.
    #[arg(
        long,
        value_name = "PA",
        default_value_t = 1000.0,
        allow_negative_numbers = true
    )]
    pressure_offset: f64,
    /// Resolution of the pressure sensors, Pa (0 = none).
    #[arg(
        long,
        value_name = "PA",
        default_value_t = 1.0,
        allow_negative_numbers = true
    )]
    pressure_step: f64,
    /// Resolution of the logged throttle command (0 = none).
    #[arg(
        long,
        value_name = "U",
        default_value_t = 1e-5,
        allow_negative_numbers = true
    )]
    throttle_step: f64,
    /// Channels to leave out, comma-separated: throttle, velocity, p_h1, p_h2, p_p1,
    /// p_p2, p_s.
    #[arg(long, value_name = "CHANNELS", value_delimiter = ',')]
    drop: Vec<String>,
    /// Also write the plant's velocity (noise-free) as velocity_m_s; a real rig has no
    /// velocity sensor, so it is left out by default.
    #[arg(long)]
    velocity: bool,
    /// Also log the supply pressure at the valve as p_s_pa (the rig's p_a, drooped by the
    /// valve's flow where supply_droop > 0), with the pressure sensors' noise, offset and
    /// step. A fit replays it as the trace's supply (docs/effects.md, "Supply droop").
    #[arg(long)]
    log_supply: bool,
    /// Relative tolerance of the plant's integration.
    #[arg(long, default_value_t = crate::simulate::DEFAULT_RTOL)]
    rtol: f64,
    /// Where the commanded jumps (sequence steps with ramp = 0 at at_t) fall in the DAQ's
    /// sample period, as a logging set-up puts them: each is moved to PHI of a period
    /// before the first sample at or after its at_t and logged from that sample on.
    /// `controller` (0: the jump on the sample instant, logged there, as a controller
    /// logs its own output), `midpoint` (0.5), `random` (one phase per trace, from the
    /// seed) or a number in [0, 1). Written as `# daq.command_phase`. Default: the
    /// experiment's own instants. See docs/formats.md, "How a fit reads the throttle".
    #[arg(long, value_name = "PHI")]
    log_phase: Option<String>,
    /// The run's oil temperature, °C (in [-40, 150]): written as `# oil_temp_c`, and the
    /// plant runs with c_eta and e_oil at that temperature by the rig's thermal_k_eta and
    /// thermal_k_oil (reference 40 °C; without them the temperature is only recorded).
    /// See docs/effects.md, "Oil temperature".
    #[arg(long, value_name = "CELSIUS", allow_negative_numbers = true)]
    oil_temp: Option<f64>,
    #[command(flatten)]
    rig: RigArgs,
}

impl SynthArgs {
    /// The emulator's settings these flags describe.
    fn options(&self) -> Result<SynthOptions, InputError> {
        let drop = SynthOptions::drop_channels(&self.drop).map_err(|e| e.context("--drop"))?;
        let rig_name = self.rig_name.clone().or_else(|| {
            self.rig
                .rig
                .as_ref()
                .and_then(|p| p.file_stem())
                .map(|s| s.to_string_lossy().into_owned())
        });
        Ok(SynthOptions {
            seed: self.seed,
            rig_name,
            rate_hz: self.rate,
            position_noise: self.position_noise,
            position_step: self.position_step,
            pressure_noise: self.pressure_noise,
            pressure_offset: self.pressure_offset,
            pressure_step: self.pressure_step,
            throttle_step: self.throttle_step,
            drop,
            velocity: self.velocity,
            supply: self.log_supply,
            rtol: self.rtol,
            log_phase: self.log_phase.as_deref().map(LogPhase::parse).transpose()?,
            oil_temp_c: self.oil_temp,
        })
    }
}

pub fn run(a: SynthArgs) -> CmdResult {
    let rig = a.rig.load()?;
    let opts = a.options()?;
    if let Some(r) = a.fleet.run(&rig, &a.experiment, &a.out, &opts) {
        return r;
    }
    let [experiment] = a.experiment.as_slice() else {
        return Err(InputError::new(
            "--experiment: give one experiment (several only with --fleet)",
        )
        .into());
    };
    let exp = Experiment::from_file(experiment)?;
    exp.validate(&rig).map_err(|e| e.in_file(experiment))?;
    crate::limits::samples("--rate", exp.run.t_end, opts.rate_for(&exp))?;
    let mut inputs = vec![experiment.as_path()];
    inputs.extend(exp.profile_path.as_deref());
    inputs.extend(a.rig.rig.as_deref());
    super::outputs::check_files(
        &inputs,
        &[super::outputs::Output {
            flag: "--out",
            path: &a.out,
        }],
    )?;
    for w in exp.law.speed_warnings() {
        super::warn(&format!("pneuhyd: warning: {}: {w}", experiment.display()));
    }
    let mut trace = synthesize(&rig, &exp, &opts)?;
    trace.source = a.out.display().to_string();
    write_trace(&a.out, &trace)?;
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::Channel;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        a: SynthArgs,
    }

    /// The flags of a run of experiment `e.toml` into `o.csv` with seed `seed`, then
    /// `more`.
    fn parse(seed: &str, more: &[&str]) -> SynthArgs {
        let base = [
            "x",
            "--experiment",
            "e.toml",
            "--out",
            "o.csv",
            "--seed",
            seed,
        ];
        Wrap::parse_from(base.iter().chain(more)).a
    }

    #[test]
    fn flag_defaults_are_the_library_defaults() {
        let o = parse("4", &[]).options().unwrap();
        assert_eq!(
            o,
            SynthOptions {
                seed: 4,
                ..SynthOptions::default()
            }
        );
    }

    #[test]
    fn drop_names_are_checked_and_rig_name_defaults_to_the_file_stem() {
        let o = parse(
            "1",
            &["--rig", "datasets/rigs/B.toml", "--drop", "p_h1,P_H2"],
        )
        .options()
        .unwrap();
        assert_eq!(o.drop, vec![Channel::PH1, Channel::PH2]);
        assert_eq!(o.rig_name.as_deref(), Some("B"));
        let e = parse("1", &["--drop", "p_hl"])
            .options()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown channel 'p_hl'") && e.contains("did you mean"),
            "{e}"
        );
    }
}
