//! Using pneuhyd as a library: simulate the paper's positioning law, emulate a measured
//! trace of it on a rig with other parameters, fit the damping back from that trace, and
//! design a law that stops within the band on the fitted rig.
//!
//! `cargo run --release --example library_use`

use pneuhyd::design::{design, DesignRequest, Target, Uncertainty};
use pneuhyd::fit::{fit, FitSettings};
use pneuhyd::model::Y;
use pneuhyd::params::Rig;
use pneuhyd::scenarios::s2_law;
use pneuhyd::simulate::{sample_times, simulate, Chambers, SimOptions, Start};
use pneuhyd::trace::{read_trace, ReadOptions};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // 1. Simulate: the paper's law (S2) on the reference rig.
    let rig = Rig::reference();
    let run = simulate(
        &rig,
        &s2_law(),
        Start::new(0.02, 1),
        &sample_times(3.0, 1000.0),
        &SimOptions::default(),
    )?;
    println!(
        "S2: stop fired at {:.4} s, load locked at {:.6} m ({:+.1} µm from 0.13 m)",
        run.t_stop.unwrap_or(f64::NAN),
        run.final_state[Y],
        (run.final_state[Y] - 0.13) * 1e6
    );

    // 2. Fit: rig A's damping and hydraulic dead volume from two of its measured traces.
    let truth = Rig::from_toml_file(Path::new("datasets/rigs/A.toml"))?;
    let opts = ReadOptions::for_rig(&truth);
    let traces = ["speed_u060.csv", "position_1.csv"]
        .iter()
        .map(|f| read_trace(&Path::new("datasets/A").join(f), &opts))
        .collect::<Result<Vec<_>, _>>()?;
    let mut start = truth;
    start.c_eta = 200.0;
    start.v_h0 = 5e-5;
    let settings = FitSettings {
        free: vec!["c_eta".into(), "v_h0".into()],
        ..FitSettings::default()
    };
    let out = fit(&start, &traces, &settings, None)?;
    for (name, p) in &out.params {
        println!(
            "fit: {name} = {:.6e} ± {:.1e} {} (truth {:.6e})",
            p.value,
            p.stderr,
            p.unit,
            truth.get(name).unwrap_or(f64::NAN)
        );
    }

    // 3. Design: a law that stops within ±50 µm of 0.13 m on the fitted rig.
    let fitted = {
        let mut r = truth;
        for (name, p) in &out.params {
            r.set(name, p.value)?;
        }
        r
    };
    let target = Target {
        y0: 0.02,
        y_op: 0.13,
        tol: 5e-5,
        t_c: 0.03,
        horizon: 3.0,
        valve: 1,
        chambers: Chambers::Settled,
    };
    let d = design(&fitted, &Uncertainty::None, &DesignRequest::new(target))?;
    let m = &d.outcomes[0].metrics;
    println!(
        "design: settles at {:.3} s, final error {:+.1} µm",
        m.settle_time.unwrap_or(f64::NAN),
        m.final_error * 1e6
    );
    Ok(())
}
