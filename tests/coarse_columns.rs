//! The search's coarse sensitivity columns (`Curvature::Coarse`, a trapezoidal step of
//! the sensitivity equation on the integrator's own steps) against the exact ones: they
//! share the nominal run bit for bit, and they approach the exact columns at second
//! order as the steps shrink. What they are off by at the search's tolerance, and why
//! no fit uses them: BENCHMARKS.md, "Coarse columns for the search".

use pneuhyd::scenarios::s1;
use pneuhyd::sensitivity::{run_with, Column, Curvature};
use pneuhyd::simulate::SimOptions;

/// Largest difference over the samples and components between the coarse and the exact
/// column `name` on S1 at `rtol`, relative to the exact column's largest magnitude in
/// each component; and whether the two runs' states agree bit for bit.
fn coarse_error(name: &str, rtol: f64) -> (f64, bool) {
    let sc = s1();
    let times = sc.times();
    let opts = SimOptions {
        rtol,
        ..Default::default()
    };
    let cols = [Column::Param(name.into())];
    let run = |c| run_with(&sc.rig, &sc.law, sc.start, &times, &opts, &cols, c).unwrap();
    let (exact, coarse) = (run(Curvature::Forward), run(Curvature::Coarse));
    let mut worst = 0.0_f64;
    for i in 0..6 {
        let big = (0..exact.samples())
            .map(|k| exact.at(k, 0)[i].abs())
            .fold(0.0, f64::max);
        if big == 0.0 {
            continue;
        }
        for k in 0..exact.samples() {
            worst = worst.max((exact.at(k, 0)[i] - coarse.at(k, 0)[i]).abs() / big);
        }
    }
    (worst, exact.x == coarse.x)
}

#[test]
fn coarse_columns_converge_at_second_order() {
    // Rodas4's steps shrink by about (100)^(1/5) ≈ 2.5 per factor 100 of rtol, so a
    // second-order error falls about 6×; a first-order one (or a wrong term, which does
    // not fall at all) about 2.5×.
    for name in ["c_eta", "e_oil", "v_h0"] {
        let (loose, same_loose) = coarse_error(name, 1e-7);
        let (tight, same_tight) = coarse_error(name, 1e-9);
        assert!(same_loose && same_tight, "{name}: the nominal run moved");
        assert!(
            tight < loose / 4.0,
            "{name}: coarse error {loose:.2e} at rtol 1e-7, {tight:.2e} at 1e-9"
        );
        assert!(
            tight < 0.03,
            "{name}: coarse error {tight:.2e} at rtol 1e-9"
        );
    }
}
