//! `Plant` (the rig driven step by step from outside, as in the FMU and the controller
//! harness) against `simulate`: the same input gives the same run, within the
//! integration tolerance, and a valve switch through `set_valve` is the experiment
//! file's `chambers = "reversed"` start.

use pneuhyd::law::Law;
use pneuhyd::model::{Chambers, State};
use pneuhyd::params::Rig;
use pneuhyd::plant::Plant;
use pneuhyd::simulate::{sample_times, simulate, SimOptions, Start};

/// Largest position (m) and pressure (Pa) difference between two state sequences.
fn worst(a: &[State], b: &[State]) -> (f64, f64) {
    let mut dy: f64 = 0.0;
    let mut dp: f64 = 0.0;
    for (x, z) in a.iter().zip(b) {
        dy = dy.max((x[0] - z[0]).abs());
        for i in 2..6 {
            dp = dp.max((x[i] - z[i]).abs());
        }
    }
    (dy, dp)
}

/// Drives `plant` through the piecewise-linear opening `knots` on the 1 ms grid.
fn drive(plant: &mut Plant, times: &[f64], u: &[f64]) -> Vec<State> {
    let mut out = vec![*plant.state()];
    for k in 0..times.len() - 1 {
        let h = times[k + 1] - times[k];
        plant
            .advance(times[k + 1], u[k], (u[k + 1] - u[k]) / h)
            .unwrap();
        out.push(*plant.state());
    }
    out
}

#[test]
fn the_plant_under_a_sampled_s2_throttle_equals_simulate_of_the_same_profile() {
    let rig = Rig::reference();
    let opts = SimOptions::default();
    let times = sample_times(3.0, 1000.0);
    let s2 = simulate(
        &rig,
        &pneuhyd::scenarios::s2_law(),
        Start::new(0.02, 1),
        &times,
        &opts,
    )
    .unwrap();
    let knots: Vec<(f64, f64)> = times
        .iter()
        .copied()
        .zip(s2.samples.u.iter().copied())
        .collect();
    let profile = Law::Profile { knots, stop: None };
    let reference = simulate(&rig, &profile, Start::new(0.02, 1), &times, &opts).unwrap();
    let mut plant = Plant::new(&rig, Start::new(0.02, 1), &opts).unwrap();
    let run = drive(&mut plant, &times, &s2.samples.u);
    let (dy, dp) = worst(&run, &reference.samples.x);
    assert!(dy <= 1e-6 && dp <= 100.0, "dy {dy:e} m, dp {dp:e} Pa");
    // And the load ends locked where the law leaves it (docs/model.md, "The standard scenarios": 0.130137321 m).
    assert!((run.last().unwrap()[0] - 0.130137321).abs() < 2e-6);
}

#[test]
fn switching_the_valve_at_the_start_is_the_reversed_start() {
    let rig = Rig::reference();
    let opts = SimOptions::default();
    let times = sample_times(1.5, 1000.0);
    // Throttle shut for 0.3 s (the chambers refill against the locked load), then open.
    let u: Vec<f64> = times
        .iter()
        .map(|&t| ((t - 0.3) / 0.1).clamp(0.0, 0.5))
        .collect();
    let knots: Vec<(f64, f64)> = times.iter().copied().zip(u.iter().copied()).collect();
    let law = Law::Profile { knots, stop: None };
    let start = Start::new(0.3, -1).with_chambers(Chambers::Reversed);
    let reference = simulate(&rig, &law, start, &times, &opts).unwrap();
    let mut plant = Plant::new(&rig, Start::new(0.3, 1), &opts).unwrap();
    plant.set_valve(-1);
    assert_eq!(plant.valve(), -1);
    let run = drive(&mut plant, &times, &u);
    let (dy, dp) = worst(&run, &reference.samples.x);
    assert!(dy <= 1e-6 && dp <= 100.0, "dy {dy:e} m, dp {dp:e} Pa");
    // The load moved down (retract) once the throttle opened.
    assert!(run.last().unwrap()[0] < 0.25);
}
