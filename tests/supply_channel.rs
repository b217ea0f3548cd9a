//! A trace's logged supply pressure (`p_s_pa`, docs/effects.md "Supply droop"): the
//! replay feeds the fed chamber from the rig's `p_a` minus the logged drop below the
//! channel's level at rest, instead of the modelled droop, so a drooping supply that was
//! measured needs no `supply_droop`; `synth --log-supply` writes it; the readers
//! and the checks refuse a supply that is no absolute pressure, naming file, line and
//! column.

use pneuhyd::experiment::Experiment;
use pneuhyd::fit::replay::ReplayInput;
use pneuhyd::fit::{self, FitOutcome, FitSettings};
use pneuhyd::model::{PH1, PP1};
use pneuhyd::params::Rig;
use pneuhyd::sensitivity::{self, Column, Curvature};
use pneuhyd::simulate::{SimOptions, Start};
use pneuhyd::synth::{synthesize, SynthOptions};
use pneuhyd::trace::{format_trace, Channel, Trace};
use std::path::Path;

/// A supply that droops 0.4 bar at choked flow, on the reference rig otherwise.
const DROOP: f64 = 4e4;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn drooping() -> Rig {
    let mut r = Rig::reference();
    r.supply_droop = DROOP;
    r
}

fn experiment(name: &str) -> Experiment {
    Experiment::from_file(&root().join(format!("datasets/experiments/{name}.toml"))).unwrap()
}

fn synth(rig: &Rig, name: &str, opts: &SynthOptions) -> Trace {
    let mut t = synthesize(rig, &experiment(name), opts).unwrap();
    t.source = format!("{name}.csv");
    t
}

fn worst(a: &[pneuhyd::model::State], b: &[pneuhyd::model::State], i: usize) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x[i] - y[i]).abs())
        .fold(0.0, f64::max)
}

/// [`worst`] over the samples before `t_end` of a run sampled at `times`.
fn worst_until(
    a: &[pneuhyd::model::State],
    b: &[pneuhyd::model::State],
    i: usize,
    times: &[f64],
    t_end: f64,
) -> f64 {
    let n = times.partition_point(|t| *t < t_end);
    worst(&a[..n], &b[..n], i)
}

/// The valve switch fills P1 from p_0 through a choked valve: the supply droops by
/// the full `DROOP` for some 5 ms. Logged by a perfect sensor, the supply replayed at the
/// samples is the logged one, and a replay on a **stiff** rig (no droop) fed from it
/// reproduces the drooping rig's pressures to the error of reading the supply linearly
/// between samples, which falls at least with the sample period (a 10 kHz log against a
/// 1 kHz one: at least 5 times smaller), where the stiff replay without the channel
/// misses by tens of kilopascals; with the channel, the rig's own
/// `supply_droop` does not act at all.
#[test]
fn the_logged_supply_replays_the_drooping_rig_on_a_stiff_one() {
    let truth = drooping();
    let exp = experiment("valve_switch");
    let sim = SimOptions {
        rtol: 1e-9,
        ..SimOptions::default()
    };
    let stiff = Rig::reference();
    let y0 = exp.run.y0;
    let mut misses = vec![];
    for rate in [1000.0, 10000.0] {
        let opts = SynthOptions {
            supply: true,
            rate_hz: Some(rate),
            ..SynthOptions::ideal()
        };
        let tr = synth(&truth, "valve_switch", &opts);
        let ps = tr.channel(Channel::Supply).expect("p_s logged").clone();
        let lowest = ps.iter().flatten().copied().fold(f64::INFINITY, f64::min);
        assert!(
            (truth.p_a - lowest - DROOP).abs() < 0.01 * DROOP,
            "choked fill: the supply droops by {} Pa",
            truth.p_a - lowest
        );
        let input = ReplayInput::from_trace(&tr).unwrap();
        let sched = input.supply.as_ref().expect("replayed supply");
        // The replay feeds from p_a minus the logged drop below the channel's level at
        // rest: a perfect sensor's level is p_a (no flow, no droop; within 20 Pa, the
        // back flow of a chamber pushed above the supply), so the replayed supply is the
        // logged one at every sample.
        for (k, &t) in input.times.iter().enumerate() {
            let logged = ps[k].unwrap();
            let replayed = truth.p_a - sched.eval(t).0;
            assert!(
                (replayed - logged).abs() <= 20.0,
                "sample {k}: {replayed} vs {logged}"
            );
        }
        // The plant under the logged command, as the replays see it.
        let exact = fit::replay_with(&truth, &without_supply(&tr), y0, &sim).unwrap();
        let fed = fit::replay_with(&stiff, &tr, y0, &sim).unwrap();
        let plain = fit::replay_with(&stiff, &without_supply(&tr), y0, &sim).unwrap();
        let (e, p) = (&exact.samples.x, &fed.samples.x);
        let (pp1, ph1) = (worst(e, p, PP1), worst(e, p, PH1));
        let miss = worst(e, &plain.samples.x, PP1);
        eprintln!(
            "{rate} Hz: p_p1 fed from the log {pp1:.2} Pa, stiff {miss:.0} Pa; p_h1 {ph1:.2} Pa"
        );
        assert!(miss > 100.0 * pp1, "{miss} vs {pp1}");
        // Over the fill (the first 30 ms), where the supply droops and bends.
        let fill = worst_until(e, p, PP1, &tr.time, 0.03);
        eprintln!("{rate} Hz: p_p1 over the fill {fill:.2} Pa");
        misses.push(fill);
        // The droop does not act where the supply is logged: the same bits.
        let again = fit::replay_with(&truth, &tr, y0, &sim).unwrap();
        assert_eq!(again.samples.x, fed.samples.x);
    }
    assert!(misses[0] < 200.0, "{misses:?}");
    // Measured 101 Pa and 14 Pa: the error of reading the bend of the fill's supply
    // linearly falls at least with the sample period.
    assert!(misses[1] < misses[0] / 5.0, "{misses:?}");
}

/// `simulate` of a drooping rig writes the supply at the valve, and its trace replayed on
/// a stiff rig is the simulation (to reading the supply linearly between samples).
#[test]
fn simulate_writes_the_supply_of_a_drooping_rig() {
    let truth = drooping();
    let exp = experiment("valve_switch");
    let res = exp.simulate(&truth, &SimOptions::default()).unwrap();
    let tr = pneuhyd::record::sim_trace("sim.csv", &truth, &exp.law, exp.run.start(), &res);
    let ps = tr.channel(Channel::Supply).expect("written");
    let lowest = ps.iter().flatten().copied().fold(f64::INFINITY, f64::min);
    assert!(
        (truth.p_a - lowest - DROOP).abs() < 0.01 * DROOP,
        "{lowest}"
    );
    let back =
        pneuhyd::trace::parse_trace(&format_trace(&tr), "sim.csv", &Default::default()).unwrap();
    assert_eq!(back.p_s, tr.p_s);
    let fed = fit::replay(&Rig::reference(), &back, exp.run.y0).unwrap();
    let err = worst(&res.samples.x, &fed.samples.x, PP1);
    assert!(err < 200.0, "{err}");
    let stiff =
        pneuhyd::record::sim_trace("s.csv", &Rig::reference(), &exp.law, exp.run.start(), &res);
    assert!(!stiff.has(Channel::Supply));
}

fn without_supply(tr: &Trace) -> Trace {
    let mut t = tr.clone();
    t.p_s = None;
    t
}

/// The analytic sensitivities of a replay fed from a logged supply against central
/// differences of frozen replays (the derivative of the discrete solution itself):
/// `supply_droop` has a zero column there (the logged drop is data), `p_a` moves the
/// fed port's level as without droop, and the others are as without a logged supply.
#[test]
fn sensitivities_under_a_logged_supply_match_frozen_differences() {
    let truth = drooping();
    let opts = SynthOptions {
        supply: true,
        ..SynthOptions::ideal()
    };
    let tr = synth(&truth, "valve_switch", &opts);
    let input = ReplayInput::from_trace(&tr).unwrap();
    let y0 = experiment("valve_switch").run.y0;
    let sim = SimOptions {
        rtol: 1e-8,
        ..SimOptions::default()
    };
    let names = ["c_eta", "e_oil", "v_p0", "p_a", "supply_droop", "s_np"];
    let cols: Vec<Column> = names.iter().map(|n| Column::Param(n.to_string())).collect();
    let start = Start::new(y0, input.valve).with_chambers(input.chambers);
    let run = sensitivity::run_supplied(
        &truth,
        &input.law(),
        input.supply.as_ref(),
        start,
        &input.times,
        &sim,
        &cols,
        Curvature::Central,
    )
    .unwrap();
    let (nominal, plan) = input.run_adaptive(&truth, y0, None, &sim).unwrap();
    assert_eq!(run.x, nominal.x, "the same steps as the nominal replay");
    for (j, name) in names.iter().enumerate() {
        let v = truth.get(name).unwrap();
        let h = 1e-6 * v.abs();
        let at = |dv: f64| {
            let mut r = truth;
            *r.get_mut(name).unwrap() = v + dv;
            input.run_frozen(&r, y0, None, &plan).unwrap().x
        };
        let (xp, xm) = (at(h), at(-h));
        let mut worst_err: f64 = 0.0;
        let mut scale: f64 = 0.0;
        for k in 0..run.samples() {
            let fd = (xp[k] - xm[k]) / (2.0 * h);
            let s = run.at(k, j);
            for i in 0..6 {
                worst_err = worst_err.max((fd[i] - s[i]).abs());
                scale = scale.max(fd[i].abs());
            }
        }
        eprintln!("{name}: largest |∂x/∂p| {scale:.3e}, worst error {worst_err:.3e}");
        if *name == "supply_droop" {
            assert_eq!(scale, 0.0, "the logged supply does not droop");
            assert!((0..run.samples()).all(|k| run.at(k, j).iter().all(|v| *v == 0.0)));
        } else {
            assert!(scale > 0.0, "{name}");
            assert!(worst_err <= 1e-4 * scale, "{name}: {worst_err} of {scale}");
        }
    }
}

fn fit_of(rig: &Rig, traces: &[Trace], free: &[&str]) -> FitOutcome {
    let settings = FitSettings {
        free: free.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    };
    fit::fit(rig, traces, &settings, None).unwrap()
}

/// The fit's note of how it read the logged supply (kind `supply`).
fn supply_note(out: &FitOutcome) -> &fit::Warning {
    let notes: Vec<&fit::Warning> = out
        .warnings
        .iter()
        .filter(|w| w.kind == fit::WarningKind::Supply)
        .collect();
    assert_eq!(notes.len(), 1, "{:?}", out.warnings);
    notes[0]
}

fn in_ci(out: &FitOutcome, truth: &Rig) {
    for (name, p) in &out.params {
        let t = truth.get(name).unwrap();
        eprintln!("{name}: {:.6e} in {:?}, truth {t:.6e}", p.value, p.ci95);
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{name}: {:?} misses {t}",
            p.ci95
        );
    }
}

/// Measured-like runs of the drooping rig (noise, offsets, quantisation, the supply
/// sensor's own offset and noise): the valve switch with its supply logged, fitted on a
/// rig with **no** droop, holds the truth inside every ci95 with its residuals at the
/// noise: the replay takes the supply reading as its input, smoothed at the bandwidth
/// its noise leaves (residual variance 0.99; 1.25 with the raw reading, whose noise the
/// chamber follows through the open valve), and the fit, which reads the channel both
/// ways, keeps the replay; the same run without its channel puts `v_p0` far off (the
/// stiff supply fills too fast), and with the logged droop turned into a rise (the
/// channel mirrored about `p_a`, a wrong-sign droop) the replayed residuals are flagged,
/// far above the right sign's, and read both ways the reading is not replayed and the
/// stiff fit is flagged. Next to runs without the channel the fitted `supply_droop` comes
/// from those and holds the truth.
#[test]
fn a_fit_with_the_logged_supply_needs_no_droop_and_a_wrong_sign_one_misfits() {
    let truth = drooping();
    let opts = |seed: u64| SynthOptions {
        seed,
        supply: true,
        ..SynthOptions::default()
    };
    let logged = synth(&truth, "valve_switch", &opts(41));
    let free = ["c_eta", "v_h0", "v_p0", "e_oil"];
    let start = Rig::reference();
    let with = fit_of(&start, std::slice::from_ref(&logged), &free);
    let stiff = fit_of(&start, &[without_supply(&logged)], &free);
    eprintln!(
        "residual variance with the channel {}, without it {}",
        with.residual_variance, stiff.residual_variance
    );
    // Without it the stiff supply's fill is too fast, and the dead volume takes it up:
    // v_p0 ends 9 % high on this seed, far outside its interval.
    let v_p0 = &stiff.params["v_p0"];
    eprintln!(
        "without the channel v_p0: {:.5e} in {:?}",
        v_p0.value, v_p0.ci95
    );
    assert!(v_p0.ci95[0] > truth.v_p0, "{:?}", v_p0.ci95);
    // The supply sensor's noise (500 Pa) would enter the fed chamber as an input the
    // model cannot tell from the plant; smoothed first, it leaves the residuals at the
    // noise (measured 0.99 on this seed, 1.25 raw; docs/effects.md).
    assert!(with.residual_variance <= 1.1, "{}", with.residual_variance);
    in_ci(&with, &truth);
    // Read both ways (`supply_replay = auto`), the replay wins by far: the stiff rig's
    // own supply cannot droop.
    assert_eq!(with.traces[0].supply_replay, "logged");
    let choice = supply_note(&with);
    assert!(
        choice.contains("is replayed") && choice.value.unwrap() > 100.0,
        "{choice}"
    );

    let mut mirrored = logged.clone();
    for p in mirrored.p_s.as_mut().unwrap().iter_mut().flatten() {
        *p = 2.0 * truth.p_a - *p;
    }
    // Replayed as it is (`supply_replay = logged`): measured 1.99 against the right
    // sign's 0.99, flagged as residuals above the noise.
    let mut forced = mirrored.clone();
    forced.set_meta("supply_replay", "logged");
    let wrong = fit_of(&start, &[forced], &free);
    eprintln!("wrong sign: residual variance {}", wrong.residual_variance);
    assert_eq!(wrong.traces[0].supply_replay, "logged");
    assert!(
        wrong.residual_variance > 1.7 * with.residual_variance,
        "{}",
        wrong.residual_variance
    );
    assert_ne!(wrong.status, fit::Verdict::Ok);
    // Read both ways, the wrong-sign reading loses to the stiff supply, which is the
    // run without its channel (v_p0 off, above): flagged all the same, and the note says
    // the reading was not replayed.
    let auto = fit_of(&start, &[mirrored], &free);
    assert_eq!(auto.traces[0].supply_replay, "modelled");
    assert_eq!(auto.residual_variance, stiff.residual_variance);
    assert_ne!(auto.status, fit::Verdict::Ok);
    assert!(supply_note(&auto).contains("is not replayed"));

    // Beside two runs without a channel, the droop is fitted from those.
    let mut all = vec![logged];
    for (i, e) in ["valve_switch", "speed_u100"].iter().enumerate() {
        let mut t = without_supply(&synth(&truth, e, &opts(42 + i as u64)));
        t.source = format!("{e}_{i}.csv");
        all.push(t);
    }
    let mut free = free.to_vec();
    free.push("supply_droop");
    let joint = fit_of(&start, &all, &free);
    eprintln!("joint: residual variance {}", joint.residual_variance);
    assert!(
        joint.residual_variance <= 1.2,
        "{}",
        joint.residual_variance
    );
    in_ci(&joint, &truth);
}

fn pneuhyd(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .args(args)
        .output()
        .unwrap()
}

/// `synth --log-supply` writes `p_s_pa`; a supply at or below 0 Pa is refused by the
/// reader naming file, line and column, and one in bar in a Pa column by the checks
/// naming file and column: exit 2, one line, nothing written.
#[test]
fn a_supply_that_is_no_absolute_pressure_exits_2_naming_the_column() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("droop.toml");
    std::fs::write(&rig, format!("supply_droop = {DROOP}\n")).unwrap();
    let csv = dir.path().join("vs.csv");
    let exp = root().join("datasets/experiments/valve_switch.toml");
    let o = pneuhyd(&[
        "synth",
        "--experiment",
        exp.to_str().unwrap(),
        "--rig",
        rig.to_str().unwrap(),
        "--log-supply",
        "--seed",
        "5",
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let header = text.lines().find(|l| !l.starts_with('#')).unwrap();
    assert!(header.ends_with(",p_s_pa"), "{header}");
    let tr = pneuhyd::trace::read_trace(&csv, &Default::default()).unwrap();
    assert!(tr.has(Channel::Supply));

    // Row 10 of the data with a negative supply; every value in bar.
    let lines: Vec<&str> = text.lines().collect();
    let first_data = lines.iter().position(|l| *l == header).unwrap() + 1;
    let negative: Vec<String> = lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if i == first_data + 9 {
                let (head, _) = l.rsplit_once(',').unwrap();
                format!("{head},-5000")
            } else {
                l.to_string()
            }
        })
        .collect();
    let mut in_bar = tr.clone();
    for p in in_bar.p_s.as_mut().unwrap().iter_mut().flatten() {
        *p /= 1e5;
    }
    let bad_neg = dir.path().join("neg.csv");
    std::fs::write(&bad_neg, negative.join("\n") + "\n").unwrap();
    let bad_bar = dir.path().join("bar.csv");
    std::fs::write(&bad_bar, format_trace(&in_bar)).unwrap();
    for (bad, wants) in [
        (
            &bad_neg,
            vec![format!(":{}: ", first_data + 10), "'p_s_pa'".into()],
        ),
        (&bad_bar, vec!["p_s_pa".into(), "p_s_bar".into()]),
    ] {
        let out = dir.path().join("fit.json");
        let o = pneuhyd(&[
            "fit",
            bad.to_str().unwrap(),
            "--free",
            "c_eta",
            "--out",
            out.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains(bad.to_str().unwrap()), "{err}");
        for w in wants {
            assert!(err.contains(&w), "{w}: {err}");
        }
        assert!(!out.exists());
    }
}
