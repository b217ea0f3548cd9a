//! Command timing as part of the fit (docs/formats.md, "How a fit reads the throttle"):
//! where inside its sample period a logged jump of the throttle command acted is a
//! property of the logging set-up, which `auto` estimates per trace as the command phase
//! φ (the jump at `t_k − φ·Δt`, `t_k` the first sample logging the new value).
//!
//! The traces are made with `synth`'s own effects (rig D of the datasets: second-order
//! spool, entrained air, 2 ms sensor delay, Coulomb friction) and its logging options
//! (`--log-phase`): jumps on the sample instants as a controller logs them (φ = 0), at
//! mid-sample (φ = 0.5) and at a random phase. The yardstick is the residual variance of
//! the true model (the true rig, `y0` and φ) on the same traces: a fit cannot do better
//! than the truth by more than its few parameters' worth, and a wrong command timing
//! does visibly worse.

use nalgebra::DVector;
use pneuhyd::experiment::Experiment;
use pneuhyd::fit::problem::{Evaluator, Setup, Y0_UNIT};
use pneuhyd::fit::{fit, FitOutcome, FitSettings, WarningKind, FINAL_FD_STEP};
use pneuhyd::law::{Law, SeqStep, Trigger};
use pneuhyd::params::Rig;
use pneuhyd::simulate::SimOptions;
use pneuhyd::synth::{synthesize, LogPhase, SynthOptions};
use pneuhyd::trace::Trace;
use std::path::Path;
use std::sync::atomic::AtomicU64;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn rig(name: &str) -> Rig {
    Rig::from_toml_file(&root().join(format!("datasets/rigs/{name}.toml"))).unwrap()
}

fn experiment(name: &str) -> Experiment {
    Experiment::from_file(&root().join(format!("datasets/experiments/{name}.toml"))).unwrap()
}

/// The runs of a stepped rig log: the throttle steps (three isolated jumps, then a
/// position-triggered close) and a speed run (ramps only: no phase of its own).
const RUNS: [&str; 2] = ["throttle_steps", "speed_u060"];

/// The runs on `rig`, logged at `phase`, with default sensors; the truth's `y0` per run.
fn traces(rig: &Rig, phase: LogPhase, seed: u64) -> (Vec<Trace>, Vec<f64>) {
    let mut out = vec![];
    let mut y0 = vec![];
    for (i, name) in RUNS.iter().enumerate() {
        let exp = experiment(name);
        let opts = SynthOptions {
            seed: seed + i as u64,
            log_phase: Some(phase),
            ..SynthOptions::default()
        };
        let mut tr = synthesize(rig, &exp, &opts).unwrap();
        tr.source = format!("{name}.csv");
        out.push(tr);
        y0.push(exp.run.y0);
    }
    (out, y0)
}

/// The parameters the command timing biases (the spool's and the oil column's) and two
/// it does not.
fn free() -> Vec<String> {
    ["c_eta", "v_h0", "e_oil", "spool_wn", "spool_zeta"]
        .map(String::from)
        .into()
}

/// The phase `synth` logged a trace at (`# daq.command_phase`).
fn logged_phase(tr: &Trace) -> f64 {
    tr.meta("daq.command_phase").unwrap().parse().unwrap()
}

/// Residual variance of the true model on `traces` replayed as their metadata say: the
/// true rig, the run's `y0` and the logged phase, the fit's residuals and degrees of
/// freedom (its free parameters, the nuisances, the eliminated offsets).
fn true_variance(truth: &Rig, traces: &[Trace], y0: &[f64]) -> f64 {
    let opts = SimOptions {
        rtol: pneuhyd::fit::DEFAULT_FIT_RTOL,
        ..Default::default()
    };
    let (setup, _) = Setup::new(truth, traces, &free(), &[], &[], opts).unwrap();
    let mut th = setup.theta0();
    let nf = setup.free.len();
    for (k, tr) in traces.iter().enumerate() {
        th[nf + k] = y0[k] / Y0_UNIT;
        if let Some(i) = setup.phase_index(k) {
            th[i] = logged_phase(tr);
        }
    }
    let sims = AtomicU64::new(0);
    let r = Evaluator::new(&setup, &sims, None).residuals(&th).unwrap();
    let offsets: usize = setup.traces.iter().map(|t| t.n_offsets()).sum();
    r.norm_squared() / (setup.m - setup.n_theta() - offsets) as f64
}

/// A fit from a start 10-20 % off the truth, default settings.
fn fit_from_off(truth: &Rig, traces: &[Trace]) -> FitOutcome {
    let mut start = *truth;
    start.c_eta *= 1.1;
    start.v_h0 *= 0.85;
    start.e_oil *= 0.8;
    start.spool_wn *= 1.15;
    start.spool_zeta *= 0.9;
    let settings = FitSettings {
        free: free(),
        ..FitSettings::default()
    };
    fit(&start, traces, &settings, None).unwrap()
}

/// The stepped run's record in a fit.
fn stepped(out: &FitOutcome) -> &pneuhyd::fit::TraceFit {
    out.traces
        .iter()
        .find(|t| t.source == "throttle_steps.csv")
        .unwrap()
}

/// Fits `auto` and checks the acceptance: the residual variance of the truth within 2 %,
/// φ inside its 95 % interval, that interval narrow enough to tell a controller's log
/// from a mid-sample one, and the speed run without a phase.
fn auto_recovers(phase: LogPhase, seed: u64, what: &str) -> f64 {
    let truth = rig("D");
    let (trs, y0) = traces(&truth, phase, seed);
    let phi = logged_phase(&trs[0]);
    let s2_true = true_variance(&truth, &trs, &y0);
    let out = fit_from_off(&truth, &trs);
    assert!(out.converged, "{what}: {}", out.reason);
    let ratio = out.residual_variance / s2_true;
    let st = stepped(&out);
    eprintln!(
        "{what}: logged φ {phi:.4}, fitted {:.4} ± {:.4}; residual variance {:.4} against the \
         truth's {s2_true:.4} (ratio {ratio:.4}); spool_wn {:.1}",
        st.command_phase,
        st.command_phase_stderr,
        out.residual_variance,
        out.params["spool_wn"].value
    );
    assert!((ratio - 1.0).abs() <= 0.02, "{what}: ratio {ratio}");
    assert_eq!(st.throttle_replay, "auto");
    assert_eq!(st.command_jumps, 3, "{what}");
    let se = st.command_phase_stderr;
    assert!(
        se.is_finite() && se > 0.0 && se < 0.05,
        "{what}: stderr {se}"
    );
    assert!(
        (st.command_phase - phi).abs() <= 1.96 * se + 1e-9,
        "{what}: φ {} ± {se} misses {phi}",
        st.command_phase
    );
    // A run without an isolated jump has no phase to fit.
    let speed = out
        .traces
        .iter()
        .find(|t| t.source == "speed_u060.csv")
        .unwrap();
    assert!(speed.command_phase.is_nan() && speed.command_jumps == 0);
    // Every physical truth inside its interval.
    for (name, p) in &out.params {
        let v = truth.get(name).unwrap();
        assert!(
            p.ci95[0] <= v && v <= p.ci95[1],
            "{what}: {name} = {v} outside {:?}",
            p.ci95
        );
    }
    ratio
}

#[test]
fn auto_fits_a_controllers_log_to_the_truth() {
    auto_recovers(LogPhase::Fixed(0.0), 2801, "controller (φ = 0)");
}

#[test]
fn auto_fits_a_mid_sample_log_to_the_truth() {
    auto_recovers(LogPhase::Fixed(0.5), 2811, "mid-sample (φ = 0.5)");
}

#[test]
fn auto_fits_a_log_at_a_random_phase_to_the_truth() {
    // The first seed from 2821 whose random phase is neither convention above: well
    // inside (0, 1) and away from the midpoint.
    let neither = |phi: f64| phi > 0.1 && phi < 0.9 && (phi - 0.5).abs() > 0.1;
    let seed = (2821..)
        .find(|&s| neither(LogPhase::Random.phase(s)))
        .unwrap();
    auto_recovers(LogPhase::Random, seed, "random phase");
}

#[test]
fn zoh_fits_a_controllers_log_as_well_as_the_truth_and_midpoint_does_not() {
    let truth = rig("D");
    let (mut trs, y0) = traces(&truth, LogPhase::Fixed(0.0), 2831);
    for t in &mut trs {
        t.set_meta("throttle_replay", "zoh");
    }
    let s2_true = true_variance(&truth, &trs, &y0);
    let zoh = fit_from_off(&truth, &trs);
    let ratio = zoh.residual_variance / s2_true;
    let st = stepped(&zoh);
    assert_eq!(
        (st.throttle_replay.as_str(), st.command_phase),
        ("zoh", 0.0)
    );
    assert!(
        st.command_phase_stderr.is_nan(),
        "a fixed phase has no stderr"
    );
    assert!((ratio - 1.0).abs() <= 0.02, "zoh: ratio {ratio}");
    // The failure mode of the midpoint assumption on a controller's log: half a sample
    // off at every jump. The stepped run's position residuals leave the noise, the
    // residual variance rises, and the spool's frequency is pulled off to pay for it.
    for t in &mut trs {
        t.set_meta("throttle_replay", "midpoint");
    }
    let mid = fit_from_off(&truth, &trs);
    let sm = stepped(&mid);
    assert_eq!(
        (sm.throttle_replay.as_str(), sm.command_phase),
        ("midpoint", 0.5)
    );
    let pos = |t: &pneuhyd::fit::TraceFit| t.rmse["position"] / t.noise["position"];
    fn wn(o: &FitOutcome) -> &pneuhyd::fit::ParamEstimate {
        &o.params["spool_wn"]
    }
    eprintln!(
        "controller log: zoh s² {:.4} (stepped position RMSE/σ {:.2}, spool_wn {:.1} ± {:.1}); \
         midpoint s² {:.4} (RMSE/σ {:.2}, spool_wn {:.1} ± {:.1}); truth s² {s2_true:.4}, \
         spool_wn {}",
        zoh.residual_variance,
        pos(st),
        wn(&zoh).value,
        wn(&zoh).stderr,
        mid.residual_variance,
        pos(sm),
        wn(&mid).value,
        wn(&mid).stderr,
        truth.spool_wn
    );
    assert!(
        mid.residual_variance > 1.2 * s2_true,
        "midpoint s² {} against the truth's {s2_true}",
        mid.residual_variance
    );
    assert!(pos(sm) > 1.5 * pos(st), "{} vs {}", pos(sm), pos(st));
    // The spool pays for it: off the truth by more than 3 standard errors of the right
    // replay's fit (the misfit's own interval widens to say it is unsure), and the fit
    // says it does not explain the data.
    assert!(
        (wn(&mid).value - truth.spool_wn).abs() > 3.0 * wn(&zoh).stderr,
        "midpoint's spool_wn {} against zoh's ± {}",
        wn(&mid).value,
        wn(&zoh).stderr
    );
    let misfit = |o: &FitOutcome| {
        o.warnings.iter().any(|w| {
            matches!(
                w.kind,
                WarningKind::Misfit | WarningKind::ChannelMisfit | WarningKind::Mismatch
            )
        })
    };
    assert!(!misfit(&zoh), "{:?}", zoh.warnings);
    assert!(misfit(&mid), "{:?}", mid.warnings);
    // The misfit stays with its trace: a warning names the stepped run and its channel,
    // the window where it is worst, and the one-verdict table makes the fit
    // fitted-with-warnings (its residual variance is above the noise), not ok.
    let named = mid.warnings.iter().find(|w| {
        w.kind == WarningKind::ChannelMisfit
            && w.trace.as_deref() == Some(sm.source.as_str())
            && w.text.contains("worst from")
    });
    assert!(named.is_some(), "{:?}", mid.warnings);
    assert_ne!(mid.status, pneuhyd::fit::verdict::Verdict::Ok);
}

/// The command phase's sensitivity column against central differences of frozen
/// replays (the oracle of tests/sensitivity.rs), on the three spools: none (the opening
/// jumps: a jump of the state sensitivity), first order and second order (the opening
/// is continuous: a spool column). Each at a phase inside (0, 1), with jumps up and down.
#[test]
fn the_phase_column_agrees_with_central_differences_on_every_spool() {
    let opts = SimOptions {
        rtol: 1e-10,
        ..Default::default()
    };
    // Steps up and one down small enough for a rig without a spool (rig A's oil column
    // cavitates under the throttle_steps run's 0.6 → 0.2), shut by a ramp at 0.13 m.
    let at = |t: f64, u: f64| SeqStep {
        trigger: Trigger::AtTime(t),
        u,
        ramp: 0.0,
    };
    let mut exp = experiment("throttle_steps");
    exp.law = Law::Sequence {
        steps: vec![
            at(0.1005, 0.3),
            at(0.5005, 0.5),
            at(0.9005, 0.4),
            SeqStep {
                trigger: Trigger::AtPosition(0.13),
                u: 0.0,
                ramp: 0.03,
            },
        ],
        t_c: None,
    };
    for (name, rig) in [("A", rig("A")), ("C", rig("C")), ("D", rig("D"))] {
        let tr = synthesize(
            &rig,
            &exp,
            &SynthOptions {
                seed: 7,
                log_phase: Some(LogPhase::Fixed(0.3)),
                ..SynthOptions::default()
            },
        )
        .unwrap();
        let free = ["c_eta", "e_oil"].map(String::from);
        let (setup, _) =
            Setup::new(&rig, std::slice::from_ref(&tr), &free, &[], &[], opts).unwrap();
        let i = setup.phase_index(0).expect("the steps are isolated jumps");
        let mut th: DVector<f64> = setup.theta0();
        th[setup.free.len()] = 0.02 / Y0_UNIT;
        th[i] = 0.3;
        let sims = AtomicU64::new(0);
        let ev = Evaluator::new(&setup, &sims, None);
        let sens = ev.jacobian_sensitivity(&th).unwrap().expect("covered");
        let col = |h: f64| {
            ev.jacobian_full(&th, true, h)
                .unwrap()
                .column(i)
                .into_owned()
        };
        let (fd, fd3, fd_3) = (
            col(FINAL_FD_STEP),
            col(FINAL_FD_STEP / 3.0),
            col(FINAL_FD_STEP * 3.0),
        );
        let s = sens.column(i).into_owned();
        let norm = fd.norm();
        let rel = (&s - &fd).norm() / norm;
        let spread = (&fd - &fd3).norm().max((&fd - &fd_3).norm()) / norm;
        // The column is no small one: half a sample moves the residuals by many σ.
        let largest = (0..sens.ncols())
            .map(|j| sens.column(j).norm())
            .fold(0.0, f64::max);
        eprintln!(
            "rig {name}: phase column {rel:.2e} from central differences (their spread \
             {spread:.2e}); its norm {norm:.3e}, {:.2e} of the largest",
            norm / largest
        );
        assert!(norm > 10.0, "rig {name}: the phase moves nothing ({norm})");
        assert!(rel <= 1e-6_f64.max(2.0 * spread), "rig {name}: {rel:e}");
        // A sign or a factor lost is far outside.
        assert!(rel < 1e-3, "rig {name}: {rel:e}");
    }
}

#[test]
fn synth_moves_the_steps_onto_the_phase_and_a_controller_logs_the_new_value_at_once() {
    let rig = rig("D");
    let exp = experiment("throttle_steps");
    let log = |phase: LogPhase| {
        let opts = SynthOptions {
            log_phase: Some(phase),
            ..SynthOptions::ideal()
        };
        synthesize(&rig, &exp, &opts).unwrap()
    };
    // The first step: 0.6 at 0.1005 s in the experiment, so the first DAQ instant at or
    // after it is 0.101 s (sample 101).
    let u = |tr: &Trace, k: usize| tr.throttle.as_ref().unwrap()[k].unwrap();
    let ctl = log(LogPhase::Fixed(0.0));
    assert_eq!((u(&ctl, 100), u(&ctl, 101)), (0.0, 0.6));
    assert_eq!(ctl.meta("law.step1.at_t"), Some("0.101"), "{:?}", ctl.meta);
    let mid = log(LogPhase::Fixed(0.5));
    assert_eq!((u(&mid, 100), u(&mid, 101)), (0.0, 0.6));
    assert_eq!(mid.meta("daq.command_phase"), Some("0.5"));
    // The random phase is one per trace, from the seed, and the noise does not depend on it.
    let a = LogPhase::Random.phase(1);
    assert_eq!(a, LogPhase::Random.phase(1));
    assert_ne!(a, LogPhase::Random.phase(2));
    for bad in ["-0.1", "1", "later", "nan"] {
        let e = LogPhase::parse(bad).unwrap_err().to_string();
        assert!(e.starts_with(&format!("`log_phase` {bad}:")), "{e}");
    }
    assert_eq!(LogPhase::parse("controller").unwrap(), LogPhase::Fixed(0.0));
}

#[test]
fn the_command_line_makes_a_controllers_log_and_fits_it_as_told() {
    use crate::cli::run_from;
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).display().to_string();
    let rig = root().join("datasets/rigs/D.toml").display().to_string();
    let exp = root()
        .join("datasets/experiments/throttle_steps.toml")
        .display()
        .to_string();
    let synth = |phase: &str, out: &str| {
        run_from([
            "pneuhyd",
            "synth",
            "--rig",
            &rig,
            "--experiment",
            &exp,
            "--seed",
            "3",
            "--log-phase",
            phase,
            "--out",
            &p(out),
        ])
    };
    assert_eq!(synth("controller", "steps.csv").unwrap(), 0);
    // A phase outside [0, 1): exit 2, one line naming the flag, nothing written.
    let e = synth("1.5", "bad.csv").unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.message.starts_with("--log-phase 1.5:"), "{e}");
    assert!(!dir.path().join("bad.csv").exists());
    // zoh for this one file, through --meta, and the default auto: both say so per trace.
    let fit = |extra: &[&str], out: &str| {
        let mut argv = vec![
            "pneuhyd".to_string(),
            "fit".into(),
            p("steps.csv"),
            "--rig".into(),
            rig.clone(),
            "--free".into(),
            "c_eta,e_oil,spool_wn".into(),
            "--out".into(),
            p(out),
        ];
        argv.extend(extra.iter().map(|s| s.to_string()));
        assert_eq!(run_from(&argv).unwrap(), 0);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p(out)).unwrap()).unwrap();
        v["traces"][0].clone()
    };
    let meta = format!("{}:throttle_replay=zoh", p("steps.csv"));
    let zoh = fit(&["--meta", &meta], "zoh.json");
    assert_eq!(zoh["throttle_replay"], "zoh");
    assert_eq!(zoh["command_phase"], 0.0);
    assert!(zoh["command_phase_stderr"].is_null());
    assert_eq!(zoh["command_jumps"], 3);
    let auto = fit(&[], "auto.json");
    assert_eq!(auto["throttle_replay"], "auto");
    let (phi, se) = (
        auto["command_phase"].as_f64().unwrap(),
        auto["command_phase_stderr"].as_f64().unwrap(),
    );
    assert!(
        phi <= 1.96 * se && se < 0.05,
        "{phi} ± {se} for a controller's log"
    );
}

/// A misfit stays with its trace: a controller's log replayed at mid-sample misfits only
/// the stepped run (the other runs' commands are ramps, where half a sample is nothing),
/// and the fit reports what the other runs say without it. Refitted without the stepped
/// run they fit to the noise, and the spool frequency the misfit pulled off comes back
/// toward the truth by more than two of the joint fit's standard errors.
#[test]
fn the_refit_without_the_misfit_trace_shows_the_others_at_the_noise() {
    let truth = rig("D");
    let runs = ["throttle_steps", "speed_u060", "speed_u100", "position_1"];
    let mut trs = vec![];
    for (i, name) in runs.iter().enumerate() {
        let opts = SynthOptions {
            seed: 5101 + i as u64,
            log_phase: Some(LogPhase::Fixed(0.0)),
            ..SynthOptions::default()
        };
        let mut tr = synthesize(&truth, &experiment(name), &opts).unwrap();
        tr.source = format!("{name}.csv");
        tr.set_meta("throttle_replay", "midpoint");
        trs.push(tr);
    }
    let out = fit_from_off(&truth, &trs);
    let w = out
        .without_trace
        .as_ref()
        .unwrap_or_else(|| panic!("no refit without a trace: {:?}", out.warnings));
    eprintln!("{w:?}");
    assert_eq!(w.trace, "throttle_steps.csv");
    assert_eq!(w.channel, "position");
    assert!(w.ratio > pneuhyd::fit::MISFIT_RMSE, "{w:?}");
    // The others at the noise without it (three runs' worth of residuals: a variance
    // estimate good to about ±1 %), and better than in the joint fit, which bends the
    // rig to the stepped run.
    assert!(
        (w.residual_variance - 1.0).abs() < 0.03,
        "{}",
        w.residual_variance
    );
    assert!(w.residual_variance <= w.others_residual_variance, "{w:?}");
    // The parameters the stepped run pulled move back toward the truth (measured on
    // this seed: v_h0 4.57e-5 -> 3.87e-5 for a true 3.8e-5, e_oil 8.32e8 -> 8.89e8 for
    // 9e8, spool_wn 217.6 -> 221.1 for 220), each beyond two white-noise standard errors.
    for name in ["spool_wn", "v_h0", "e_oil"] {
        assert!(
            w.moved.iter().any(|m| m.parameter == name),
            "{name} not among the moves: {w:?}"
        );
    }
    for m in &w.moved {
        let t = truth.get(&m.parameter).unwrap();
        assert!(
            (m.without - t).abs() < (m.value - t).abs(),
            "{m:?} for a true {t}"
        );
    }
    // A warning says it, named with the trace, and it does not change the verdict.
    let said = out
        .warnings
        .iter()
        .find(|x| x.kind == WarningKind::WithoutTrace)
        .unwrap();
    assert_eq!(said.trace.as_deref(), Some("throttle_steps.csv"));
    assert!(said.text.contains("spool_wn"), "{}", said.text);
}
