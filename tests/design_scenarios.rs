//! A robust design survives its worst scenario: the scenarios of a wide fit simulate
//! (an over-damped spool among them), and a Monte-Carlo draw that cannot be simulated is
//! counted, not fatal (docs/design.md, "Scenarios that do not simulate").

use pneuhyd::design::problem::Target;
use pneuhyd::design::{self, DesignRequest, FitCovariance, Uncertainty};
use pneuhyd::params::Rig;
use pneuhyd::simulate::{Chambers, SimOptions};
use std::path::Path;

/// Rig D of the datasets (second-order spool, air, delay, friction).
fn rig_d() -> Rig {
    Rig::from_toml_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/rigs/D.toml"))
        .unwrap()
}

fn s2_target() -> Target {
    Target {
        y0: 0.02,
        y_op: 0.13,
        tol: 5e-5,
        t_c: 0.03,
        horizon: 3.0,
        valve: 1,
        chambers: Chambers::Settled,
    }
}

/// A hand-written FIT.json with a wide spool: its ±2σ corners put the spool at
/// wn = 420 rad/s (linear in wn) with zeta = 1.1 e = 2.99 (log-scaled), an over-damped
/// spool. Its closed form `exp(-zeta wn s) cosh(mu s)` overflowed to NaN 0.6 s into a
/// command piece, so every full-opening run of that corner ended in a collapsed step and
/// the design in exit 1.
const WIDE_SPOOL_FIT: &str = r#"{"params": {
  "c_eta": {"value": 280.0, "stderr": 14.0, "ci95": [252, 308]},
  "e_oil": {"value": 9.0e8, "stderr": 2.7e8, "ci95": [4.7e8, 1.6e9]},
  "spool_wn": {"value": 300.0, "stderr": 60.0, "ci95": [182, 418]},
  "spool_zeta": {"value": 1.1, "stderr": 0.55, "ci95": [0.4, 3.0]}}}"#;

#[test]
fn a_wide_fit_with_an_overdamped_corner_designs_on_every_corner_unpulled() {
    let fit = FitCovariance::from_json_str(WIDE_SPOOL_FIT).unwrap();
    let d = design::design(
        &rig_d(),
        &Uncertainty::Fit(fit),
        &DesignRequest::new(s2_target()),
    )
    .expect("the wide fit designs");
    assert_eq!(d.outcomes.len(), 17, "nominal + 16 corners");
    assert!(d.pulled.is_empty(), "{:?}", d.pulled);
    let od = d
        .outcomes
        .iter()
        .find(|o| {
            let get = |n: &str| o.params.iter().find(|p| p.0 == n).map(|p| p.1);
            get("spool_zeta").is_some_and(|z| z > 2.9) && get("spool_wn").is_some_and(|w| w > 400.0)
        })
        .expect("an over-damped, fast-spool corner");
    assert!(
        od.passes() && od.metrics.final_error.abs() <= 5e-5 && od.metrics.locked,
        "{}: {:?}",
        od.name,
        od.violations
    );
    assert!(d.outcomes.iter().all(|o| o.passes()));
}

#[test]
fn a_monte_carlo_draw_that_cannot_be_simulated_is_counted_outside_the_band() {
    // The second rig cannot start (the precharge cannot hold the load: a hydraulic
    // pressure at or below zero at rest), the first is the reference rig.
    let mut broken = Rig::reference();
    broken.p_hc = 1.0e5;
    let law = pneuhyd::scenarios::s2_law();
    let target = Target {
        horizon: 3.0,
        ..s2_target()
    };
    let mc = design::monte_carlo(
        &[Rig::reference(), broken],
        &law,
        &target,
        &SimOptions::default(),
    )
    .unwrap();
    assert_eq!((mc.draws, mc.failed_simulations), (2, 1), "{mc:?}");
    assert!(mc.within_tol <= 1);
}
