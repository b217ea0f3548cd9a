use pneuhyd::scenarios::{s1, s2};
use pneuhyd::simulate::*;
fn main() {
    let rtol: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(DEFAULT_RTOL);
    let opts = SimOptions {
        rtol,
        ..Default::default()
    };
    for sc in [s1(), s2()] {
        let times = sc.times();
        let mut v: Vec<f64> = (0..300)
            .map(|_| {
                let t0 = std::time::Instant::now();
                let r = simulate(&sc.rig, &sc.law, sc.start, &times, &opts).unwrap();
                std::hint::black_box(r);
                t0.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        v.sort_by(f64::total_cmp);
        let r = simulate(&sc.rig, &sc.law, sc.start, &times, &opts).unwrap();
        println!(
            "{} median {:.1} us min {:.1} steps {} rej {} rhs {}",
            sc.name, v[150], v[0], r.stats.steps, r.stats.rejected, r.stats.rhs
        );
    }
}
