//! Honest intervals under a remaining mismatch (docs/effects.md, "Whiteness
//! and honest intervals"; one seed here, `datasets/coverage_d.sh` runs 50). Rig D has a second-order spool; fitted with the
//! first-order `spool` instead, the residuals are close to the noise but coloured and
//! the fit is biased (`e_oil` near 5.4e8 for a true 9e8). The white-noise interval of
//! `e_oil` then excludes the truth by dozens of its widths; the reported `ci95` must not:
//! the fit flags its model as wrong and widens the intervals to the leave-one-trace-out
//! refits' spread, and says so in a warning.

use pneuhyd::fit::{self, FitSettings, WarningKind};
use pneuhyd::params::Rig;
use pneuhyd::trace::{read_trace, ReadOptions};
use std::path::Path;

#[test]
fn a_nearly_right_model_widens_its_intervals_to_the_truth() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/D");
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    paths.sort();
    let traces: Vec<_> = paths
        .iter()
        .map(|p| read_trace(p, &ReadOptions::default()).unwrap())
        .collect();
    // The start of `datasets/coverage_d.sh`'s "nearly" structure.
    let mut rig = Rig::reference();
    rig.air_fraction = 2e-4;
    rig.sensor_delay = 5e-4;
    rig.spool_tau = 2e-3;
    let free = "c_eta,v_h0,v_p0,e_oil,f_c,air_fraction,sensor_delay,spool_tau";
    let settings = FitSettings {
        free: free.split(',').map(String::from).collect(),
        bounds: vec![
            ("air_fraction".into(), 0.0, 0.05),
            ("sensor_delay".into(), 0.0, 0.05),
            ("spool_tau".into(), 0.0, 0.1),
        ],
        ..Default::default()
    };
    let out = fit::fit(&rig, &traces, &settings, None).unwrap();
    // Rig D's truth (datasets/rigs/D.toml).
    let truth = [
        ("c_eta", 280.0),
        ("v_h0", 3.8e-5),
        ("v_p0", 2.3e-5),
        ("e_oil", 9e8),
    ];
    for (name, t) in truth {
        let p = &out.params[name];
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{name}: truth {t} outside ci95 {:?} ({})",
            p.ci95,
            p.ci95_method
        );
    }
    // The bias is real: the white-noise interval of e_oil misses the truth, so the
    // widening above is what covers it, and the fit says why.
    let e = &out.params["e_oil"];
    assert!(e.ci95_white[1] < 9e8, "white ci95 {:?}", e.ci95_white);
    assert_eq!(e.ci95_method, pneuhyd::fit::Ci95Method::BetweenTrace);
    assert!(out
        .warnings
        .iter()
        .any(|w| w.kind == WarningKind::Interval && w.text.contains("traces disagree")));
    assert!(out.warnings.iter().any(|w| w.kind == WarningKind::Coloured));
    // Honest and useful: the widening is where the traces disagree, not everywhere. Over
    // the free parameters the median ci95 is at most 3 times as wide as the
    // coloured-residual one (the between-trace covariance is CR2: the jackknife's
    // inflation of the high-leverage runs gave 3.7 on this seed), and each parameter's
    // recorded width ratio is its ci95 against its white interval. Over many seeds:
    // BENCHMARKS.md, "Between-trace intervals: CR2".
    let width = |c: [f64; 2]| c[1] - c[0];
    let mut against_coloured: Vec<f64> = out
        .params
        .values()
        .map(|p| width(p.ci95) / width(p.ci95_coloured))
        .collect();
    against_coloured.sort_by(f64::total_cmp);
    let median = against_coloured[against_coloured.len() / 2];
    eprintln!("ci95 / coloured widths {against_coloured:?}");
    assert!(median <= 3.0, "ci95 / coloured widths {against_coloured:?}");
    for (name, p) in &out.params {
        let ratio = width(p.ci95) / width(p.ci95_white);
        assert!(
            (p.ci95_width_ratio - ratio).abs() <= 1e-9 * ratio,
            "{name}: {} vs {ratio}",
            p.ci95_width_ratio
        );
        assert!(
            ratio >= 1.0 - 1e-12,
            "{name}: narrower than white ({ratio})"
        );
    }
    // v_p0: only the valve-switch run informs it (docs/effects.md, "When the traces
    // disagree"), so it has no between-trace interval, keeps the coloured one (which
    // holds its truth above) and a note names that run.
    let v = &out.params["v_p0"];
    let valve_switch = out
        .traces
        .iter()
        .find(|t| t.source.ends_with("valve_switch.csv"))
        .unwrap();
    let share = valve_switch.leverage["v_p0"];
    assert!(share >= 0.9, "{:?}", valve_switch.leverage);
    assert!(v.ci95_between[0].is_nan() && v.stderr_between.is_nan());
    assert_eq!(v.ci95_method, pneuhyd::fit::Ci95Method::Coloured);
    assert!(out.warnings.iter().any(|w| w.kind == WarningKind::Interval
        && w.parameter.as_deref() == Some("v_p0")
        && w.trace
            .as_deref()
            .is_some_and(|t| t.ends_with("valve_switch.csv"))));
}
