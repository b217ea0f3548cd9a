//! A robust design survives its worst scenario: the scenarios of a wide fit simulate
//! (an over-damped spool among them), and a Monte-Carlo draw that cannot be simulated is
//! counted, not fatal (docs/design.md, "Scenarios that do not simulate").

use pneuhyd::design::target::Target;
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

#[test]
fn design_budgets_refuse_too_much_work_before_any_simulation() {
    use pneuhyd::design::uncertainty::parse_spread;
    let long = Target {
        horizon: 600.0,
        ..s2_target()
    };
    let mut req = DesignRequest::new(long);
    req.monte_carlo = 1000;
    let t = std::time::Instant::now();
    let e = design::design(&Rig::reference(), &Uncertainty::None, &req).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    let msg = e.to_string();
    assert!(
        msg.starts_with("`monte_carlo` 1000 x `horizon` 600 s = 600000 simulated s, above the budget of 300000 s")
            && msg.ends_with("at this horizon at most 500 draws"),
        "{msg}"
    );
    assert!(t.elapsed().as_secs_f64() < 0.5, "refused before simulating");
    // Scenarios x horizon: the 33 corners of five spreads over 600 s fit the budget,
    // one scenario more does not.
    assert!(pneuhyd::limits::design_work(33, 600.0, 0).is_ok());
    let e = pneuhyd::limits::design_work(34, 600.0, 0).unwrap_err();
    assert!(e.to_string().contains("shorten `horizon`"), "{e}");
    let e = design::design(
        &Rig::reference(),
        &Uncertainty::Spread(parse_spread("c_eta=0.1").unwrap()),
        &DesignRequest::new(Target {
            horizon: 601.0,
            ..s2_target()
        }),
    )
    .unwrap_err();
    assert!(e.to_string().contains("must lie in (0, 600]"), "{e}");
}

#[test]
fn a_long_horizon_plot_is_thinned_and_the_bar_counts_the_simulations() {
    let target = Target {
        horizon: 60.0,
        ..s2_target()
    };
    let bar = indicatif::ProgressBar::hidden();
    let said = std::sync::Mutex::new(vec![]);
    let say = |l: &str| said.lock().unwrap().push(l.to_string());
    let watch = design::Watch {
        bar: Some(&bar),
        say: Some(&say),
    };
    let d = design::design_watched(
        &Rig::reference(),
        &Uncertainty::None,
        &DesignRequest::new(target),
        watch,
    )
    .unwrap();
    // Probe (2), the loop's own count, a verification per round and the final one.
    assert!(
        bar.position() as usize >= d.sqp.simulations + 3,
        "{} vs {}",
        bar.position(),
        d.sqp.simulations
    );
    let svg = design::plot::design_svg(&d, false).unwrap();
    // 60,001 samples per curve unthinned (about 3 MB for this one rig); thinned, each of
    // the curves has at most 4000 points.
    assert!(svg.len() < 600_000, "{} bytes", svg.len());
    // The same design unwatched, bit for bit.
    let plain = design::design(
        &Rig::reference(),
        &Uncertainty::None,
        &DesignRequest::new(target),
    )
    .unwrap();
    assert_eq!(plain.law, d.law);
}
