//! What a fit's sensitivity column costs, in plain solves: the forward sensitivities of
//! `sensitivity::run_with` on the speed scenario S1 (the law a fit replays: no position
//! trigger) with 0, 1, 2, 4 and 8 rig-parameter columns, against the same run without
//! columns and against `simulate`. Prints the median wall time of each over repeated runs
//! (the runs of every column count interleaved, so a change of the machine's load hits
//! them alike) and the cost of one column in plain solves, for both curvature modes (the
//! covariance's central one, the search's forward one).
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
        for (slot, &k) in counts.iter().enumerate().skip(1) {
            let t = median(&mut by_count[slot]);
            println!(
                "  {k} columns: {:.3} ms, {:.3} plain solves per column",
                1e3 * t,
                (t - t0) / (k as f64 * t0)
            );
        }
    }
}
