//! `pneuhyd simulate --experiment EXP.toml --out TRACE.csv`.

use super::outputs::{self, Output};
use super::{CmdResult, RigArgs};
use crate::error::Error;
use crate::experiment::Experiment;
use crate::record::sim_trace;
use crate::simulate::SimOptions;
use crate::trace::write_trace;
use clap::Args;
use std::path::PathBuf;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Experiment file: a [law] table (kind = speed | positioning | profile | sequence,
    /// with the law's parameters) and a [run] table (y0, valve, t_end, rate_hz, and
    /// chambers = "settled" (default) | "reversed" (the log starts at the valve switch) |
    /// "exhausted" (both chambers at p_0)).
    #[arg(long, value_name = "EXP.toml")]
    experiment: PathBuf,
    /// Output trace (CSV, SI columns); written atomically. On success one line on stdout
    /// names it with its samples, the final position and the sensor-stop instant.
    #[arg(long, value_name = "TRACE.csv")]
    out: PathBuf,
    /// Relative tolerance of the integrator.
    #[arg(long, default_value_t = crate::simulate::DEFAULT_RTOL)]
    rtol: f64,
    /// Print the integrator's work counts and the events to stderr.
    #[arg(long)]
    verbose: bool,
    /// Run the rig at this oil temperature, °C (in [-40, 150]): c_eta and e_oil moved by
    /// the rig's thermal_k_eta and thermal_k_oil (a thermal fit's FIT.json has them; a rig
    /// without them is refused), the temperature written as `# oil_temp_c`. See
    /// docs/effects.md, "Oil temperature".
    #[arg(long, value_name = "CELSIUS", allow_negative_numbers = true)]
    oil_temp: Option<f64>,
    #[command(flatten)]
    rig: RigArgs,
}

/// The one line printed on success: what was written, where the rod ended, when the
/// sensor stop fired (`s2.csv: 3001 samples over 0 .. 3 s; final position 130.01 mm;
/// sensor stop at t = 1.07 s`).
fn summary(out: &str, trace: &crate::trace::Trace, t_stop: Option<f64>) -> String {
    use crate::numfmt::{quantity, sig};
    let (first, last) = (
        trace.time.first().copied().unwrap_or(f64::NAN),
        trace.time.last().copied().unwrap_or(f64::NAN),
    );
    let y = trace.position.last().copied().unwrap_or(f64::NAN);
    let stop = match t_stop {
        Some(t) => format!("sensor stop at t = {} s", sig(t, 6)),
        None => "no sensor stop".to_string(),
    };
    format!(
        "{out}: {} samples over {} .. {} s; final position {}; {stop}",
        trace.len(),
        sig(first, 6),
        sig(last, 6),
        quantity(y, 6, "m"),
    )
}

/// Refuses an output that would overwrite the experiment, its profile or the rig file.
fn check_files(a: &SimulateArgs, exp: &Experiment) -> Result<(), crate::error::InputError> {
    let mut inputs = vec![a.experiment.as_path()];
    inputs.extend(exp.profile_path.as_deref());
    inputs.extend(a.rig.rig.as_deref());
    outputs::check_files(
        &inputs,
        &[Output {
            flag: "--out",
            path: &a.out,
        }],
    )
}

pub fn run(a: SimulateArgs) -> CmdResult {
    let loaded = a.rig.load()?;
    let rig = match a.oil_temp {
        None => loaded,
        Some(t) => crate::thermal::rig_at_requested(&loaded, t)
            .map_err(|why| crate::error::InputError::new(format!("--oil-temp {t}: {why}")))?,
    };
    let exp = Experiment::from_file(&a.experiment)?;
    exp.validate(&rig).map_err(|e| e.in_file(&a.experiment))?;
    check_files(&a, &exp)?;
    if !(a.rtol > 0.0 && a.rtol < 0.1) {
        return Err(crate::error::InputError::new(format!(
            "--rtol {}: must lie in (0, 0.1)",
            a.rtol
        ))
        .into());
    }
    for w in exp.law.speed_warnings() {
        super::warn(&format!(
            "pneuhyd: warning: {}: {w}",
            a.experiment.display()
        ));
    }
    let opts = SimOptions {
        rtol: a.rtol,
        ..Default::default()
    };
    let res = exp.simulate(&rig, &opts).map_err(Error::Sim)?;
    let mut trace = sim_trace(
        &a.out.display().to_string(),
        &rig,
        &exp.law,
        exp.run.start(),
        &res,
    );
    if let Some(t) = a.oil_temp {
        trace
            .meta
            .push((crate::thermal::OIL_TEMP_KEY.into(), format!("{t}")));
    }
    write_trace(&a.out, &trace)?;
    say!(
        "{}",
        summary(&a.out.display().to_string(), &trace, res.t_stop)
    );
    if a.verbose {
        let s = res.stats;
        super::warn(&format!(
            "steps {} (rejected {}), rhs {}, jacobians {}",
            s.steps, s.rejected, s.rhs, s.jac
        ));
        for e in &res.events {
            super::warn(&format!(
                "event {:?} at t = {:.9} s, y = {:.9} m",
                e.kind, e.t, e.y
            ));
        }
    }
    Ok(0)
}
