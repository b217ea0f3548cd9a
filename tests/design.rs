//! Acceptance tests of `pneuhyd design` (docs/design.md): S2's target with a parameter spread,
//! every constraint on the nonlinear simulation of every scenario, the robust design on a
//! fit's covariance checked by Monte Carlo, the design's wall time, infeasible requests,
//! and the CLI (`run`) with its outputs and the lead table.

use crate::cli;

use pneuhyd::design::metrics::{metrics, opening_history};
use pneuhyd::design::problem::Limits;
use pneuhyd::design::target::{Target, LOCK_SPEED};
use pneuhyd::design::uncertainty::parse_spread;
use pneuhyd::design::{self, report, Design, DesignRequest, FitCovariance, Uncertainty};
use pneuhyd::error::Error;
use pneuhyd::experiment::Experiment;
use pneuhyd::model::{PH1, PH2, PP1, V, Y};
use pneuhyd::params::Rig;
use pneuhyd::simulate::{sample_times, simulate, Chambers, SimOptions};
use std::sync::OnceLock;
use std::time::Instant;

/// S2's target (docs/model.md, "The standard scenarios") with the horizon of S2's run.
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

const SPREAD: &str = "c_eta=0.15,s_nh=0.05,e_oil=0.3";

/// The S2 design with the spread and the baseline, computed once for the tests below.
fn s2_design() -> &'static Design {
    static D: OnceLock<Design> = OnceLock::new();
    D.get_or_init(|| {
        let mut req = DesignRequest::new(s2_target());
        req.baseline = true;
        let u = Uncertainty::Spread(parse_spread(SPREAD).unwrap());
        design::design(&Rig::reference(), &u, &req).expect("S2 design succeeds")
    })
}

/// Acceptance 1a: every scenario ends locked within ±tol.
#[test]
fn s2_every_scenario_ends_locked_within_tol() {
    let d = s2_design();
    assert_eq!(d.outcomes.len(), 9, "nominal + 8 corners");
    for o in &d.outcomes {
        let m = &o.metrics;
        assert!(
            m.final_error.abs() <= 5e-5 && m.locked,
            "{}: error {:e}, locked {}",
            o.name,
            m.final_error,
            m.locked
        );
        assert!(o.passes(), "{}: {:?}", o.name, o.violations);
    }
    println!(
        "design: nominal settle {:.4} s, worst final error {:+.2} µm, {} QPs",
        d.nominal().settle_time.unwrap(),
        d.worst_final_error() * 1e6,
        d.sqp.qp_solves
    );
}

/// Acceptance 1b: the nominal settle time is within 3 % of the grid-searched baseline's
/// (or better).
#[test]
fn s2_nominal_settle_time_matches_or_beats_the_baseline() {
    let d = s2_design();
    let b = d.baseline.as_ref().expect("baseline asked for");
    assert!(b.law.is_some(), "the grid search finds a paper law");
    let base = b.scenarios[0]
        .metrics
        .settle_time
        .expect("baseline settles on the nominal rig");
    assert!(
        b.scenarios[0].passes(),
        "baseline meets the tolerance on the nominal rig"
    );
    let ours = d.nominal().settle_time.unwrap();
    println!(
        "settle time: design {ours:.4} s, baseline {base:.4} s ({:+.2} %)",
        100.0 * (ours / base - 1.0)
    );
    assert!(ours <= 1.03 * base, "design {ours} vs baseline {base}");
}

/// Acceptance 1c: the report shows the baseline failing scenarios that the design passes.
#[test]
fn s2_report_shows_baseline_failing_where_design_passes() {
    let d = s2_design();
    let j = report::report_json(d);
    let fails = j["baseline"]["fails_where_design_passes"]
        .as_array()
        .unwrap();
    assert!(!fails.is_empty(), "{}", j["baseline"]);
    for f in fails {
        let name = f.as_str().unwrap();
        let bs = j["baseline"]["scenarios"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap();
        assert_eq!(bs["passes"], false);
        let ds = j["scenarios"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == name)
            .unwrap();
        assert_eq!(ds["passes"], true);
    }
    println!("baseline fails where the design passes: {fails:?}");
    // The report carries the figures docs/design.md names.
    for key in [
        "nominal_settle_time_s",
        "worst_final_error_m",
        "peak_pressure_pa",
        "min_pressure_pa",
    ] {
        assert!(j["summary"][key].is_number(), "{key}");
    }
    assert!(j["qp"]["iterations"].as_u64().unwrap() >= 1);
    assert_eq!(
        j["qp"]["clarabel_solve_times_s"].as_array().unwrap().len() as u64,
        j["qp"]["qp_solves"].as_u64().unwrap()
    );
}

/// A cycle that begins at the valve switch (`--chambers reversed`): the design accounts
/// for P1 still filling, DESIGN.toml says how the run starts, and the rig (simulated from
/// that file at a tight tolerance) ends locked within tol. It settles later than from
/// settled chambers, by about the time P1 takes to fill (tens of ms), not more.
#[test]
fn design_from_the_valve_switch_accounts_for_the_filling_chamber() {
    let target = Target {
        chambers: Chambers::Reversed,
        ..s2_target()
    };
    let rig = Rig::reference();
    let d = design::design(&rig, &Uncertainty::None, &DesignRequest::new(target)).unwrap();
    let settled =
        design::design(&rig, &Uncertainty::None, &DesignRequest::new(s2_target())).unwrap();
    let exp = Experiment::from_str_in(&report::design_toml(&d), std::path::Path::new("."))
        .expect("DESIGN.toml parses");
    assert_eq!(exp.run.chambers, Chambers::Reversed);
    let times = sample_times(target.horizon, 10_000.0);
    let opts = SimOptions {
        rtol: 1e-7,
        ..Default::default()
    };
    let r = simulate(&rig, &exp.law, exp.run.start(), &times, &opts).unwrap();
    assert_eq!(
        r.samples.x[0][PP1], rig.p_0,
        "the run starts at the valve switch"
    );
    let end = r.final_state;
    assert!(
        (end[Y] - target.y_op).abs() <= target.tol && end[V].abs() < LOCK_SPEED,
        "ends at {} m, v {} m/s",
        end[Y],
        end[V]
    );
    let (late, early) = (
        d.nominal().settle_time.unwrap(),
        settled.nominal().settle_time.unwrap(),
    );
    println!("settle time from the valve switch {late:.4} s, from settled chambers {early:.4} s");
    assert!(
        late > early && late < early + 0.1,
        "from the valve switch {late} s vs settled {early} s"
    );
}

/// Acceptance 2: every constraint holds on the nonlinear simulation of every scenario,
/// checked independently of the designer's own metrics: the DESIGN.toml text is parsed
/// back and simulated at a tighter tolerance (rtol 1e-7) with 10 kHz output.
#[test]
fn every_constraint_holds_on_every_scenario() {
    let d = s2_design();
    let t = s2_target();
    let limits = Limits::default();
    let exp = Experiment::from_str_in(&report::design_toml(d), std::path::Path::new("."))
        .expect("DESIGN.toml parses");
    assert_eq!(exp.run.t_end, t.horizon);
    assert!(
        exp.law.speed_warnings().is_empty(),
        "{:?}",
        exp.law.speed_warnings()
    );
    let times = sample_times(t.horizon, 10_000.0);
    let opts = SimOptions {
        rtol: 1e-7,
        ..Default::default()
    };
    for s in &d.scenarios {
        let r = simulate(&s.rig, &exp.law, exp.run.start(), &times, &opts).unwrap();
        let name = &s.name;
        // 0 <= u <= 1, and every ramp no faster than the valve.
        assert!(
            r.samples.u.iter().all(|u| (0.0..=1.0).contains(u)),
            "{name}: opening outside [0, 1]"
        );
        for ramp in opening_history(&exp.law, &r) {
            let du = (ramp.u1 - ramp.u0).abs();
            assert!(
                ramp.t1 - ramp.t0 >= du * t.t_c * (1.0 - 1e-9),
                "{name}: ramp {ramp:?} faster than the valve"
            );
        }
        // Hydraulic pressures within [p_min, p_max].
        let lo = r
            .samples
            .x
            .iter()
            .map(|x| x[PH1].min(x[PH2]))
            .fold(f64::INFINITY, f64::min);
        let hi = r
            .samples
            .x
            .iter()
            .map(|x| x[PH1].max(x[PH2]))
            .fold(0.0, f64::max);
        assert!(
            lo >= limits.p_min && hi <= limits.p_max,
            "{name}: pressures {lo}..{hi}"
        );
        // Final position within ±tol, load locked, settled before the horizon.
        let f = r.final_state;
        assert!(
            (f[Y] - t.y_op).abs() <= t.tol,
            "{name}: final error {:e}",
            f[Y] - t.y_op
        );
        assert!(
            *r.samples.u.last().unwrap() == 0.0 && f[V].abs() <= LOCK_SPEED,
            "{name}: not locked"
        );
        let m = metrics(&exp.law, &r, &t);
        assert!(
            m.settle_time.is_some_and(|ts| ts < t.horizon),
            "{name}: not settled"
        );
        // The designer's verifying simulation agrees with this one.
        let o = d.outcomes.iter().find(|o| &o.name == name).unwrap();
        assert!(
            (o.metrics.final_error - m.final_error).abs() < 1e-6,
            "{name}"
        );
    }
}

/// A fit of a dataset rig, written by hand: a rig with less damping, a larger throttle
/// and softer oil than the reference, with correlated estimates (damping and throttle
/// area both set the speed) and one linear-space parameter (Coulomb friction).
const FIT_JSON: &str = r#"{
  "params": {
    "c_eta": {"value": 270.0, "stderr": 20.0, "ci95": [232.0, 314.0]},
    "s_nh":  {"value": 4.1e-6, "stderr": 6.0e-8, "ci95": [3.98e-6, 4.22e-6]},
    "e_oil": {"value": 6.0e8, "stderr": 9.0e7, "ci95": [4.4e8, 8.0e8]},
    "f_c":   {"value": 5.0, "stderr": 2.0, "ci95": [1.1, 8.9]}
  },
  "correlation": {
    "names": ["c_eta", "s_nh", "e_oil", "f_c"],
    "matrix": [[1.0, 0.6, -0.1, 0.3], [0.6, 1.0, -0.2, 0.4], [-0.1, -0.2, 1.0, 0.0], [0.3, 0.4, 0.0, 1.0]]
  },
  "rmse_position_m": 1.2e-5,
  "converged": true
}"#;

/// Acceptance 3: with --robust on a fit, at least 95 % of 100 Monte-Carlo rigs drawn
/// from the covariance (log-normal for the positive parameters) end within tol.
#[test]
fn robust_fit_design_holds_for_95_percent_of_monte_carlo_rigs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("FIT.json");
    std::fs::write(&path, FIT_JSON).unwrap();
    let fit = FitCovariance::from_json_file(&path).unwrap();
    let u = Uncertainty::Fit(fit);
    let target = Target {
        horizon: 2.0,
        ..s2_target()
    };
    let d =
        design::design(&Rig::reference(), &u, &DesignRequest::new(target)).expect("robust design");
    assert_eq!(
        d.nominal_rig.c_eta, 270.0,
        "the nominal rig takes the fit's values"
    );
    assert_eq!(d.outcomes.len(), 17, "nominal + 16 sigma-point corners");
    // Draws independent of the design's scenarios (another seed than any default).
    let rigs = u.sample(&Rig::reference(), 100, 20_261_205).unwrap();
    let mc = design::monte_carlo(
        &rigs,
        &d.law,
        &target,
        &SimOptions {
            rtol: 1e-6,
            ..Default::default()
        },
    )
    .unwrap();
    println!(
        "monte carlo: {}/{} within tol, worst final error {:+.2} µm; nominal settle {:.4} s",
        mc.within_tol,
        mc.draws,
        mc.worst_final_error * 1e6,
        d.nominal().settle_time.unwrap()
    );
    assert!(mc.within_tol >= 95, "{mc:?}");
}

/// Acceptance 4 (measured, not asserted): one design's wall time on this machine, with
/// the QP count and clarabel's solve times. Other tests run in parallel, so this is an
/// upper bound; `cargo test --release --test integration design:: -- --test-threads=1` isolates it.
#[test]
fn timing_of_one_design() {
    let u = Uncertainty::Spread(parse_spread(SPREAD).unwrap());
    let t0 = Instant::now();
    let d = design::design(&Rig::reference(), &u, &DesignRequest::new(s2_target())).unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let j = report::report_json(&d);
    println!(
        "one design (9 scenarios, horizon 3 s): {wall:.3} s wall on {} threads; {} QPs, clarabel {:.2} ms in total ({:.3} ms max); {} simulations",
        rayon::current_num_threads(),
        d.sqp.qp_solves,
        d.sqp.total_qp_time() * 1e3,
        d.sqp.qp_solve_times_s.iter().copied().fold(0.0, f64::max) * 1e3,
        d.sqp.simulations
    );
    assert!(j["qp"]["qp_solves"].as_u64().unwrap() > 0);
    assert!(j["timing_s"]["design_s"].is_number());
}

fn input_error(r: Result<Design, Error>) -> String {
    match r {
        Err(e @ Error::Input(_)) => {
            assert_eq!(e.exit_code(), 2);
            e.to_string()
        }
        Err(e) => panic!("expected an input error, got {e}"),
        Ok(_) => panic!("expected an input error, got a design"),
    }
}

/// Acceptance 5: infeasible requests get a message naming the constraint (exit 2).
#[test]
fn infeasible_requests_name_the_constraint() {
    let rig = Rig::reference();
    let u = Uncertainty::Spread(parse_spread(SPREAD).unwrap());
    let run = |t: Target| design::design(&rig, &u, &DesignRequest::new(t));
    let m = input_error(run(Target {
        y_op: 0.6,
        ..s2_target()
    }));
    assert!(
        m.contains("outside the stroke") && m.contains("within ±tol"),
        "{m}"
    );
    let m = input_error(run(Target {
        horizon: 0.5,
        ..s2_target()
    }));
    assert!(
        m.contains("`horizon`") && m.contains("too short") && m.contains("before the horizon"),
        "{m}"
    );
    // Barely too short: the load reaches the band, but not with time to lock.
    let m = input_error(run(Target {
        horizon: 1.0,
        ..s2_target()
    }));
    assert!(
        m.contains("`horizon`") && m.contains("must be closed"),
        "{m}"
    );
    let m = input_error(run(Target {
        tol: 1e-7,
        ..s2_target()
    }));
    assert!(
        m.contains("`tol`") && m.contains("below what the limits allow"),
        "{m}"
    );
    let m = input_error(run(Target {
        valve: -1,
        ..s2_target()
    }));
    assert!(m.contains("`valve`"), "{m}");
    // A pressure floor above what the oil holds at rest before the throttle opens.
    let mut req = DesignRequest::new(Target {
        horizon: 2.0,
        ..s2_target()
    });
    req.limits.p_min = 2.1e5;
    let m = input_error(design::design(&rig, &Uncertainty::None, &req));
    assert!(m.contains("p_min") && m.contains("at rest"), "{m}");
}

/// A binding pressure limit: the deceleration transient of the fastest stop pulls H2 to
/// about 1.86 bar; with p_min = 1.9 bar the designer finds gentler ramps that hold it
/// (checked on a 10 kHz simulation at rtol 1e-7).
#[test]
fn binding_pressure_floor_is_met() {
    let target = Target {
        horizon: 2.0,
        ..s2_target()
    };
    let mut req = DesignRequest::new(target);
    req.limits.p_min = 1.9e5;
    let d = design::design(&Rig::reference(), &Uncertainty::None, &req)
        .expect("feasible with gentler ramps");
    let times = sample_times(target.horizon, 10_000.0);
    let r = simulate(
        &d.nominal_rig,
        &d.law,
        target.start(),
        &times,
        &SimOptions {
            rtol: 1e-7,
            ..Default::default()
        },
    )
    .unwrap();
    let lo = r
        .samples
        .x
        .iter()
        .map(|x| x[PH1].min(x[PH2]))
        .fold(f64::INFINITY, f64::min);
    assert!(lo >= 1.9e5, "p_h min {lo}");
    assert!((r.final_state[Y] - target.y_op).abs() <= target.tol);
    println!(
        "p_min = 1.9 bar: nominal settle {:.4} s, min pressure {:.4} bar",
        d.nominal().settle_time.unwrap(),
        lo / 1e5
    );
}

/// The CLI: `run` writes DESIGN.toml (an experiment `simulate` runs), DESIGN.json and the
/// SVG; a bad request exits 2 and writes nothing.
/// `pneuhyd design` from 0.02 m to `y_op` (tol 50 µm, t_c 30 ms, horizon 2 s) into
/// `out`, with `extra` flags.
fn design_argv<'a>(y_op: &'a str, out: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "pneuhyd",
        "design",
        "--y0",
        "0.02",
        "--y-op",
        y_op,
        "--tol",
        "5e-5",
        "--t-c",
        "0.03",
        "--horizon",
        "2",
        "--out",
        out,
    ];
    v.extend_from_slice(extra);
    v
}

#[test]
fn cli_writes_runnable_outputs_and_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let rig = p("rig.toml");
    std::fs::write(&rig, "[rig]\nc_eta = 300\n").unwrap();
    let (toml, json, svg) = (p("DESIGN.toml"), p("DESIGN.json"), p("design.svg"));
    let a = design_argv(
        "0.13",
        &toml,
        &[
            "--rig",
            &rig,
            "--set",
            "m_r=5.0",
            "--report",
            &json,
            "--plot",
            &svg,
            "--spread",
            SPREAD,
            "--baseline",
            "--monte-carlo",
            "20",
        ],
    );
    assert_eq!(cli::run_from(a).unwrap(), 0);
    let exp = Experiment::from_file(std::path::Path::new(&toml)).unwrap();
    let r = exp
        .simulate(&Rig::reference(), &SimOptions::default())
        .unwrap();
    assert!((r.final_state[Y] - 0.13).abs() <= 5e-5);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(j["baseline"]["found"].as_bool().unwrap());
    assert_eq!(j["monte_carlo"]["draws"], 20);
    let s = std::fs::read_to_string(&svg).unwrap();
    assert!(s.contains("<svg") && s.contains("final approach"), "svg");

    // Infeasible: exit 2, one message, no output file.
    let bad = p("BAD.toml");
    let a = design_argv("0.7", &bad, &[]);
    let e = cli::run_from(a).unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("stroke"), "{e}");
    assert!(!std::path::Path::new(&bad).exists());
    // Bad flags name the flag.
    let a = design_argv("0.13", &bad, &["--spread", "c_etta=0.1"]);
    let e = cli::run_from(a).unwrap_err();
    assert!(
        e.to_string().contains("--spread") && e.to_string().contains("c_eta"),
        "{e}"
    );
    let missing = p("missing.json");
    let a = design_argv("0.13", &bad, &["--robust", &missing]);
    assert!(cli::run_from(a)
        .unwrap_err()
        .to_string()
        .contains("cannot read fit file"));
    // Missing required flags are clap errors; the sub-subcommand lifts them.
    assert_eq!(
        cli::run_from(["pneuhyd", "design", "--y0", "0.02"])
            .unwrap_err()
            .exit_code(),
        2
    );
    let help = std::process::Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .args(["design", "--help"])
        .output()
        .unwrap();
    assert!(help.status.success());
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("lead-table") && help.contains("--spread") && help.contains("--p-min"),
        "{help}"
    );
}

/// `pneuhyd design lead-table`: leads that stop the load at the target.
#[test]
fn lead_table_leads_stop_the_load_at_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("leads.csv").display().to_string();
    let a = [
        "pneuhyd",
        "design",
        "lead-table",
        "--t-c",
        "0.03",
        "--out",
        &out,
        "--creeps",
        "0.05,0.3,1",
        "--targets",
        "0.13,0.4",
    ];
    assert_eq!(cli::run_from(a).unwrap(), 0);
    let text = std::fs::read_to_string(&out).unwrap();
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("u_creep"))
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 6);
    let mut by_creep = vec![];
    for r in &rows {
        let (u, lead, v, err) = (r[0], r[2], r[3], r[5]);
        assert!(err.abs() < 1e-6, "{r:?}");
        // The lead is about the coast v t_close / 2 (plus a little compression).
        let coast = 0.5 * v * u * 0.03;
        assert!(lead > 0.5 * coast && lead < 2.0 * coast + 1e-5, "{r:?}");
        if r[1] == 0.13 {
            by_creep.push(lead);
        }
    }
    assert!(
        by_creep.windows(2).all(|w| w[0] < w[1]),
        "leads grow with the creep: {by_creep:?}"
    );
    // Bad input names the problem.
    let a = [
        "pneuhyd",
        "design",
        "lead-table",
        "--t-c",
        "0.03",
        "--out",
        &out,
        "--creeps",
        "1.5",
    ];
    assert!(cli::run_from(a).unwrap_err().to_string().contains("(0, 1]"));
}
