//! `pneuhyd bench`: the figure a user checks on their own machine — median wall time
//! per simulation of the standard scenarios, with the integrator's work counts.

use super::CmdResult;
use crate::scenarios::{self, Scenario};
use crate::simulate::{simulate, SimOptions};
use clap::Args;
use std::time::Instant;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Relative tolerance of the integrator.
    #[arg(long, default_value_t = crate::simulate::DEFAULT_RTOL)]
    rtol: f64,
    /// Timed repetitions per scenario (the median is reported; at most 100000).
    #[arg(long, default_value_t = 200)]
    repeat: usize,
    /// Print JSON `{"scenarios": [{"name", "median_us", "steps", "rhs"}, ...]}`.
    #[arg(long)]
    json: bool,
}

#[derive(serde::Serialize)]
struct Row {
    name: String,
    median_us: f64,
    min_us: f64,
    steps: usize,
    rejected: usize,
    rhs: usize,
    jac: usize,
    rtol: f64,
}

pub fn run(a: BenchArgs) -> CmdResult {
    crate::limits::count("--repeat", a.repeat, crate::limits::MAX_REPEAT)?;
    if !(a.rtol > 0.0 && a.rtol < 0.1) {
        return Err(crate::error::InputError::new(format!(
            "--rtol {}: must lie in (0, 0.1)",
            a.rtol
        ))
        .into());
    }
    let opts = SimOptions {
        rtol: a.rtol,
        ..Default::default()
    };
    let mut rows = vec![];
    for sc in [scenarios::s1(), scenarios::s2(), scenarios::s2_60s()] {
        rows.push(time_scenario(&sc, &opts, a.repeat.max(1))?);
    }
    if a.json {
        say!("{}", serde_json::json!({ "scenarios": rows }));
    } else {
        say!(
            "{:<7} {:>11} {:>9} {:>7} {:>6} {:>7}",
            "",
            "median µs",
            "min µs",
            "steps",
            "rej",
            "rhs"
        );
        for r in &rows {
            say!(
                "{:<7} {:>11.1} {:>9.1} {:>7} {:>6} {:>7}",
                r.name,
                r.median_us,
                r.min_us,
                r.steps,
                r.rejected,
                r.rhs
            );
        }
        say!(
            "rtol = {:e}, {} repetitions, output at 1 kHz",
            a.rtol,
            a.repeat
        );
    }
    Ok(0)
}

fn time_scenario(
    sc: &Scenario,
    opts: &SimOptions,
    repeat: usize,
) -> Result<Row, crate::error::Error> {
    let times = sc.times();
    let first = simulate(&sc.rig, &sc.law, sc.start, &times, opts)?;
    let mut us: Vec<f64> = (0..repeat)
        .map(|_| {
            let t0 = Instant::now();
            let r = simulate(&sc.rig, &sc.law, sc.start, &times, opts);
            let el = t0.elapsed().as_secs_f64() * 1e6;
            std::hint::black_box(r.ok());
            el
        })
        .collect();
    us.sort_by(f64::total_cmp);
    Ok(Row {
        name: sc.name.into(),
        median_us: us[us.len() / 2],
        min_us: us[0],
        steps: first.stats.steps,
        rejected: first.stats.rejected,
        rhs: first.stats.rhs,
        jac: first.stats.jac,
        rtol: opts.rtol,
    })
}
