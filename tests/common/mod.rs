//! Exact-model synthetic traces for the fit tests: throttle profiles with knots on the
//! 1 kHz sample grid (so that the replay reproduces the input exactly), simulated on a
//! known rig, with seeded Gaussian noise (SplitMix64 + Box–Muller).
#![allow(dead_code)]

use pneuhyd::law::Law;
use pneuhyd::params::Rig;
use pneuhyd::record::sim_trace;
use pneuhyd::simulate::{sample_times, simulate, Chambers, SimOptions, Start};
use pneuhyd::trace::Trace;

/// SplitMix64 with Box–Muller normals: the crate's own generator.
pub use pneuhyd::random::SplitMix64 as Rng;

/// Sensor noise levels (standard deviations): a 10 µm position sensor and pressure
/// transducers with 2 kPa (20 mbar) noise.
pub const SIGMA_POS: f64 = 1e-5;
pub const SIGMA_P: f64 = 2e3;

/// The rig the synthetic data come from (every fitted value differs from the reference).
pub fn truth() -> Rig {
    let mut r = Rig::reference();
    r.c_eta = 380.0;
    r.v_h0 = 5.2e-5;
    r.v_p0 = 2.6e-5;
    r.e_oil = 9.0e8;
    r
}

/// Piecewise-linear opening through `(t, u)` corners, sampled on the 1 kHz grid.
fn corners(pts: &[(f64, f64)], t_end: f64) -> Vec<(f64, f64)> {
    sample_times(t_end, 1000.0)
        .into_iter()
        .map(|t| {
            let i = pts.partition_point(|p| p.0 <= t);
            let u = if i == 0 {
                pts[0].1
            } else if i == pts.len() {
                pts[i - 1].1
            } else {
                let (a, b) = (pts[i - 1], pts[i]);
                a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0)
            };
            (t, u)
        })
        .collect()
}

/// One experiment: valve, y0 and the throttle corners.
pub struct Run {
    pub name: &'static str,
    pub valve: i8,
    pub y0: f64,
    pub corners: Vec<(f64, f64)>,
    /// How the pneumatic chambers stand at the start.
    pub chambers: Chambers,
}

/// Four 2 s runs: a fast extend with a lock, a slow extend, a retract with a speed change
/// and a lock, and two short pulses.
pub fn runs() -> Vec<Run> {
    vec![
        Run {
            name: "a_fast_lock.csv",
            valve: 1,
            y0: 0.02,
            corners: vec![(0.0, 0.0), (0.1, 1.0), (1.2, 1.0), (1.23, 0.0)],
            chambers: Chambers::Settled,
        },
        Run {
            name: "b_slow.csv",
            valve: 1,
            y0: 0.20,
            corners: vec![(0.0, 0.0), (0.05, 0.4), (1.5, 0.4), (1.6, 0.0)],
            chambers: Chambers::Settled,
        },
        Run {
            name: "c_retract.csv",
            valve: -1,
            y0: 0.45,
            corners: vec![
                (0.0, 0.0),
                (0.1, 0.7),
                (1.0, 0.7),
                (1.02, 0.3),
                (1.6, 0.3),
                (1.63, 0.0),
            ],
            chambers: Chambers::Settled,
        },
        Run {
            name: "d_pulses.csv",
            valve: 1,
            y0: 0.30,
            corners: vec![
                (0.0, 0.0),
                (0.1, 0.0),
                (0.15, 0.8),
                (0.5, 0.8),
                (0.53, 0.0),
                (1.0, 0.0),
                (1.05, 0.5),
                (1.4, 0.5),
                (1.43, 0.0),
            ],
            chambers: Chambers::Settled,
        },
    ]
}

/// Exact model trace of `run` on `rig` (all channels but velocity) with noise from `rng`
/// (`noise = false`: exact values).
pub fn make_trace(rig: &Rig, run: &Run, t_end: f64, rng: &mut Rng, noise: bool) -> Trace {
    let knots = corners(&run.corners, t_end);
    let times = sample_times(t_end, 1000.0);
    let law = Law::Profile { knots, stop: None };
    let start = Start::new(run.y0, run.valve).with_chambers(run.chambers);
    let opts = SimOptions {
        rtol: 1e-10,
        ..Default::default()
    };
    let res = simulate(rig, &law, start, &times, &opts).unwrap();
    let mut tr = sim_trace(run.name, rig, &law, start, &res);
    tr.velocity = None;
    if noise {
        for y in tr.position.iter_mut() {
            *y += SIGMA_POS * rng.normal();
        }
        for ch in [&mut tr.p_h1, &mut tr.p_h2, &mut tr.p_p1, &mut tr.p_p2] {
            for v in ch.as_mut().unwrap().iter_mut() {
                *v = v.map(|p| p + SIGMA_P * rng.normal());
            }
        }
    }
    tr
}

/// A log that starts as the valve switches to extend (chambers settled for retract),
/// the throttle shut for 0.3 s, then a run at 0.6 closed at 1.2 s.
pub fn valve_switch_run() -> Run {
    Run {
        name: "e_valve_switch.csv",
        valve: 1,
        y0: 0.05,
        corners: vec![(0.0, 0.0), (0.3, 0.0), (0.4, 0.6), (1.2, 0.6), (1.23, 0.0)],
        chambers: Chambers::Reversed,
    }
}

/// The four noisy traces of `runs()` on `rig` with noise seed `seed`.
pub fn traces(rig: &Rig, seed: u64) -> Vec<Trace> {
    let mut rng = Rng(seed);
    runs()
        .iter()
        .map(|r| make_trace(rig, r, 2.0, &mut rng, true))
        .collect()
}

pub fn free4() -> Vec<String> {
    ["c_eta", "v_h0", "v_p0", "e_oil"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// Every file under `dir` (relative path -> bytes), for byte-for-byte comparisons of
/// output directories.
pub fn tree(dir: &std::path::Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    use std::collections::BTreeMap;
    use std::path::Path;
    fn walk(base: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}
