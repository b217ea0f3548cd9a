//! What a fit's sensitivity column costs, in plain solves: the forward sensitivities of
//! `sensitivity::run_with` on the speed scenario S1 (the law a fit replays: no position
//! trigger) with 0, 1, 2, 4 and 8 rig-parameter columns, against the same run without
//! columns and against `simulate`. Prints the median wall time of each over repeated runs
//! (the runs of every column count interleaved, so a change of the machine's load hits
//! them alike) and the cost of one column in plain solves, for the curvature modes (the
//! covariance's central one and the search's forward one), also in `simulate`s, and the
//! cost of each column after the first (which carries the stages' Jacobians all columns
//! share).
//!
//! `cargo bench -p pneuhyd-benches --bench columns` (BENCHMARKS.md, "What a sensitivity
//! column costs").

use pneuhyd::scenarios::s1;
use pneuhyd::sensitivity::{run_with, Column, Curvature};
use pneuhyd::simulate::{simulate, SimOptions};
use std::hint::black_box;
use std::time::Instant;

const NAMES: [&str; 8] = [
    "c_eta", "v_h0", "v_p0", "e_oil", "f_c", "m_r", "s_nh", "p_a",
];

fn main() {
    let sc = s1();
    let times = sc.times();
    let opts = SimOptions {
        rtol: 1e-7,
        ..Default::default()
    };
    // `COLUMNS_ONLY=k` (with `COLUMNS_CURVATURE=central|forward`, default forward) runs
    // only `run_with` with the first `k` columns, 20 times, and `COLUMNS_ONLY=sim` only
    // `simulate`: for instruction counts (`valgrind --tool=callgrind`), where the
    // difference between two counts is what the extra columns cost.
    if std::env::var("COLUMNS_HASH").is_ok() {
        hash_outputs();
        return;
    }
    if let Ok(only) = std::env::var("COLUMNS_ONLY") {
        let curvature = match std::env::var("COLUMNS_CURVATURE").as_deref() {
            Ok("central") => Curvature::Central,
            _ => Curvature::Forward,
        };
        for _ in 0..20 {
            if only == "sim" {
                black_box(simulate(&sc.rig, &sc.law, sc.start, &times, &opts).unwrap());
                continue;
            }
            let k: usize = only.parse().expect("COLUMNS_ONLY: a column count or sim");
            let cols: Vec<Column> = NAMES[..k]
                .iter()
                .map(|n| Column::Param(n.to_string()))
                .collect();
            black_box(
                run_with(&sc.rig, &sc.law, sc.start, &times, &opts, &cols, curvature).unwrap(),
            );
        }
        return;
    }
    let counts = [0usize, 1, 2, 4, 8];
    let reps = 15;
    for curvature in [Curvature::Central, Curvature::Forward] {
        let mut plain = vec![];
        let mut by_count: Vec<Vec<f64>> = vec![vec![]; counts.len()];
        for _ in 0..reps {
            let t = Instant::now();
            black_box(simulate(&sc.rig, &sc.law, sc.start, &times, &opts).unwrap());
            plain.push(t.elapsed().as_secs_f64());
            for (slot, &k) in counts.iter().enumerate() {
                let cols: Vec<Column> = NAMES[..k]
                    .iter()
                    .map(|n| Column::Param(n.to_string()))
                    .collect();
                let t = Instant::now();
                black_box(
                    run_with(&sc.rig, &sc.law, sc.start, &times, &opts, &cols, curvature).unwrap(),
                );
                by_count[slot].push(t.elapsed().as_secs_f64());
            }
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let t_sim = median(&mut plain);
        let t0 = median(&mut by_count[0]);
        println!(
            "{curvature:?}: simulate {:.3} ms, run_with without columns {:.3} ms",
            1e3 * t_sim,
            1e3 * t0
        );
        let t1 = median(&mut by_count[1].clone());
        for (slot, &k) in counts.iter().enumerate().skip(1) {
            let t = median(&mut by_count[slot]);
            // Against `run_with` without columns, against `simulate`, and each column
            // after the first against `simulate` (the first carries the stages'
            // Jacobians, which every further column shares).
            let after_first = if k > 1 {
                format!(
                    "; each after the first {:.3} simulates",
                    (t - t1) / ((k - 1) as f64 * t_sim)
                )
            } else {
                String::new()
            };
            println!(
                "  {k} columns: {:.3} ms, per column {:.3} plain solves, {:.3} simulates{after_first}",
                1e3 * t,
                (t - t0) / (k as f64 * t0),
                (t - t0) / (k as f64 * t_sim),
            );
        }
    }
}

/// `COLUMNS_HASH=1`: a hash of every bit `run_with` returns (states and columns) on S1,
/// S1 with Stribeck friction and S1 with air, a spool, a delay and leakage, for both curvatures, with 0, 1 and 8 columns and the
/// delay's and `y0`'s: two builds whose hashes agree compute the same numbers.
fn hash_outputs() {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let mut scs = vec![s1()];
    let mut fr = s1();
    fr.rig.f_c = 60.0;
    fr.rig.f_s = Some(90.0);
    scs.push(fr);
    let mut fx = s1();
    fx.rig.air_fraction = 2e-3;
    fx.rig.spool_tau = 3e-3;
    fx.rig.sensor_delay = 1e-3;
    fx.rig.g_leak = 1e-13;
    scs.push(fx);
    let opts = SimOptions {
        rtol: 1e-7,
        ..Default::default()
    };
    for sc in &scs {
        let times = sc.times();
        for curvature in [Curvature::Central, Curvature::Forward] {
            for k in [0, 1, 8] {
                let mut cols: Vec<Column> = NAMES[..k]
                    .iter()
                    .map(|n| Column::Param(n.to_string()))
                    .collect();
                if k == 8 {
                    cols.push(Column::Param("sensor_delay".into()));
                    cols.push(Column::Param("spool_tau".into()));
                    cols.push(Column::Y0);
                }
                let r =
                    run_with(&sc.rig, &sc.law, sc.start, &times, &opts, &cols, curvature).unwrap();
                for v in r.x.iter().chain(&r.s) {
                    for c in v.iter() {
                        c.to_bits().hash(&mut h);
                    }
                }
                r.stats.steps.hash(&mut h);
            }
        }
    }
    println!("{:016x}", h.finish());
}
