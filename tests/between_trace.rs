//! Between-trace intervals that cannot explode (docs/effects.md, "When the traces
//! disagree"). Six runs of an emulated rig D (second-order spool, air, 2 ms delay,
//! Coulomb friction), made here with `synth`: four speed and positioning runs, one
//! stepped run and the one valve-switch run, the only one that informs `v_p0`. Fitted
//! with a first-order spool (a nearly right model), the fit is flagged and its intervals
//! are widened to the traces' disagreement. The leave-one-out estimate without the
//! valve-switch run has no `v_p0`; before, its refit ran `v_p0` to a bound and took the
//! parameters correlated with it along, so that `v_p0`'s ci95 was its bounds
//! ([2e-7, 2e-3], 12600 times the white-noise width) and `e_oil`'s [1.2e7, 7e10]. This
//! fit is far from the noise (residual variance 3.1): `e_oil`'s interval stays wide
//! (the runs without the stepped one want a very different oil), but it is the traces'
//! disagreement, not a lost parameter's bounds.

use pneuhyd::fit::{self, FitSettings, WarningKind};
use pneuhyd::params::Rig;
use pneuhyd::trace::{read_trace, ReadOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// `synth` of rig D's experiment `name` with `seed` (as `datasets/regenerate.sh`).
fn synth(dir: &Path, name: &str, seed: u64) -> PathBuf {
    let out = dir.join(format!("{name}.csv"));
    let o = Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("synth")
        .arg("--rig")
        .arg(root().join("datasets/rigs/D.toml"))
        .arg("--rig-name")
        .arg("D")
        .arg("--experiment")
        .arg(root().join(format!("datasets/experiments/{name}.toml")))
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

#[test]
fn a_run_that_alone_informs_a_parameter_does_not_blow_up_the_intervals() {
    let dir = std::env::temp_dir().join(format!("pneuhyd_between_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let runs = [
        ("speed_u030", 401),
        ("speed_u100", 403),
        ("position_1", 404),
        ("retract_u060", 406),
        ("valve_switch", 408),
        ("throttle_steps", 409),
    ];
    let traces: Vec<_> = runs
        .iter()
        .map(|&(n, seed)| read_trace(&synth(&dir, n, seed), &ReadOptions::default()).unwrap())
        .collect();
    let mut rig = Rig::reference();
    rig.air_fraction = 2e-4;
    rig.sensor_delay = 5e-4;
    rig.spool_tau = 2e-3;
    let settings = FitSettings {
        free: "c_eta,v_h0,v_p0,e_oil,f_c,air_fraction,sensor_delay,spool_tau"
            .split(',')
            .map(String::from)
            .collect(),
        bounds: vec![
            ("air_fraction".into(), 0.0, 0.05),
            ("sensor_delay".into(), 0.0, 0.05),
            ("spool_tau".into(), 0.0, 0.1),
        ],
        ..Default::default()
    };
    let out = fit::fit(&rig, &traces, &settings, None).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    // The fit is flagged (so its intervals are widened where the traces disagree).
    assert!(out.warnings.iter().any(|w| w.kind == WarningKind::Coloured));
    // v_p0: the valve-switch run carries all of its information, so no leave-one-out
    // estimate checks it; it keeps the coloured-residual interval (not its bounds, not
    // exploded), and a note names the run and the parameter. Whether that interval holds
    // the truth is not promised: a bias the run shares with the wrong model is not
    // covered (docs/effects.md, "What cannot explode"), so it is not asserted.
    let v = &out.params["v_p0"];
    let valve_switch = out
        .traces
        .iter()
        .find(|t| t.source.ends_with("valve_switch.csv"))
        .unwrap();
    let share = valve_switch.leverage["v_p0"];
    assert!(share > 0.99, "{:?}", valve_switch.leverage);
    assert!(v.ci95_between[0].is_nan(), "{:?}", v.ci95_between);
    assert_eq!(v.ci95, v.ci95_coloured);
    assert!(
        v.ci95_width_ratio < 100.0 && v.ci95[0] > v.bounds[0] && v.ci95[1] < v.bounds[1],
        "{:?} ({} times white)",
        v.ci95,
        v.ci95_width_ratio
    );
    let note = out
        .warnings
        .iter()
        .find(|w| w.kind == WarningKind::Interval && w.parameter.as_deref() == Some("v_p0"))
        .expect("a note on v_p0");
    assert!(
        note.trace.as_deref().unwrap().ends_with("valve_switch.csv"),
        "{note:?}"
    );
    // Nothing is its bound box, and the truths the traces do check stay inside.
    for (name, p) in &out.params {
        assert!(
            p.ci95[0] > p.bounds[0] || p.ci95[1] < p.bounds[1],
            "{name}: ci95 {:?} is its bounds",
            p.ci95
        );
        let ratio = (p.ci95[1] - p.ci95[0]) / (p.ci95_white[1] - p.ci95_white[0]);
        assert!((p.ci95_width_ratio - ratio).abs() <= 1e-9 * ratio, "{name}");
    }
    for (name, truth) in [("c_eta", 280.0), ("v_h0", 3.8e-5), ("e_oil", 9e8)] {
        let p = &out.params[name];
        assert!(
            p.ci95[0] <= truth && truth <= p.ci95[1],
            "{name}: truth {truth} outside {:?} ({})",
            p.ci95,
            p.ci95_method
        );
    }
    // The parameters the other runs do check are widened to their disagreement, and the
    // warning gives the widths against the white-noise interval.
    let c = &out.params["c_eta"];
    assert_eq!(c.ci95_method, pneuhyd::fit::Ci95Method::BetweenTrace);
    let w = out
        .warnings
        .iter()
        .find(|w| w.text.contains("traces disagree"))
        .expect("the between-trace warning");
    assert!(
        w.text.contains("c_eta (") && w.text.contains("×)"),
        "{}",
        w.text
    );
    assert!(w.value.unwrap() >= c.ci95_width_ratio);
}
