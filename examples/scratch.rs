use pneuhyd::law::Law;
use pneuhyd::params::Rig;
use pneuhyd::simulate::*;
fn main() {
    let rig = Rig::reference();
    let rtol: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1e-6);
    let opts = SimOptions {
        rtol,
        ..Default::default()
    };
    let times = sample_times(3.0, 1000.0);
    let s1 = Law::Speed { u_p: 0.5, t_a: 0.1 };
    let t0 = std::time::Instant::now();
    let r = simulate(&rig, &s1, Start { y0: 0.02, valve: 1 }, &times, &opts).unwrap();
    let el = t0.elapsed();
    let x = r.final_state;
    println!("S1 {:?} {:?}", r.stats, el);
    println!(
        "y(1) {:.9} (ref 0.077285875) y(3) {:.9} (ref 0.197856797)",
        r.samples.x[1000][0], r.samples.x[3000][0]
    );
    println!(
        "v {:.9} ph1 {:.1} ph2 {:.1} pp1 {:.1} pp2 {:.1}",
        x[1], x[2], x[3], x[4], x[5]
    );
    let s2 = Law::Positioning {
        u_p: 0.75,
        t_a: 0.1,
        t_r: 1.0,
        u_f: 0.1,
        t_f: 1.2,
        y_op: 0.13,
        tol: 5e-5,
        t_c: 0.03,
    };
    let t0 = std::time::Instant::now();
    let r = simulate(&rig, &s2, Start { y0: 0.02, valve: 1 }, &times, &opts).unwrap();
    let el = t0.elapsed();
    println!("S2 {:?} {:?}", r.stats, el);
    println!(
        "y(1) {:.9} (ref 0.104581567) t_op {:?} (ref 2.419694442) yfinal {:.9} (ref 0.130137321)",
        r.samples.x[1000][0], r.t_stop, r.final_state[0]
    );
}
