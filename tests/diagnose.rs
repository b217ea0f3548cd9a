//! The diagnosis of a fit that does not explain its traces (docs/effects.md, "When the
//! model still lacks something"): on emulated rigs with an effect left out of the fit it
//! names the trace, channel and phase of the motion where the residual keeps its sign,
//! and the left-out effect by its score test; a right model gets none. The phases of a
//! run follow its command and its fitted states.

use pneuhyd::experiment::Experiment;
use pneuhyd::fit::diagnose::{phases, Diagnosis, Phase};
use pneuhyd::fit::problem::TraceData;
use pneuhyd::fit::{self, FitOutcome, FitSettings};
use pneuhyd::params::Rig;
use pneuhyd::synth::{synthesize, SynthOptions};
use pneuhyd::trace::Trace;
use std::path::Path;

const FREE: [&str; 4] = ["c_eta", "v_h0", "v_p0", "e_oil"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn experiment(name: &str) -> Experiment {
    Experiment::from_file(&root().join(format!("datasets/experiments/{name}.toml"))).unwrap()
}

/// Measured-like runs of `rig` (the default sensors), one seed each.
fn runs(rig: &Rig, names: &[&str], seed: u64) -> Vec<Trace> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let opts = SynthOptions {
                seed: seed + i as u64,
                ..SynthOptions::default()
            };
            let mut t = synthesize(rig, &experiment(n), &opts).unwrap();
            t.source = format!("{n}.csv");
            t
        })
        .collect()
}

fn fit_of(traces: &[Trace], free: &[&str]) -> FitOutcome {
    let settings = FitSettings {
        free: free.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    };
    fit::fit(&Rig::reference(), traces, &settings, None).unwrap()
}

fn diagnosis(out: &FitOutcome) -> &Diagnosis {
    let d = out
        .diagnosis
        .as_ref()
        .expect("a flagged fit has a diagnosis");
    eprintln!("{}", d.line());
    d
}

/// 3 % spool overlap, fitted without `overlap`: the port opens later than the command
/// says, so the residual keeps its sign where the command moves through small openings
/// (the ramp up of an acceleration or the closing of a braking), and of the effects that
/// are off the overlap scores highest, far above its critical value.
#[test]
fn a_left_out_overlap_is_named_with_the_phase_it_acts_in() {
    let mut rig = Rig::reference();
    rig.spool_overlap = 0.03;
    let tr = runs(
        &rig,
        &["speed_u030", "speed_u060", "position_1", "retract_u060"],
        7,
    );
    let out = fit_of(&tr, &FREE);
    let d = diagnosis(&out);
    assert_eq!(d.closest.as_deref(), Some("overlap"));
    assert!(
        matches!(d.worst.phase, Phase::Acceleration | Phase::Braking),
        "{:?}",
        d.worst.phase
    );
    assert!(d.worst.structure > 100.0, "{}", d.worst.structure);
    // Far ahead of every effect of the rig, by score over critical value; `drift` (a
    // value per run) takes in any misfit that differs between runs, as the overlap's
    // does between openings, and is only asked to rank below it.
    let ratio = |c: &pneuhyd::fit::diagnose::Candidate| c.score / c.crit;
    let top = &d.candidates[0];
    for c in d.candidates.iter().skip(1) {
        let bound = if c.effect == "drift" { 1.0 } else { 10.0 };
        assert!(ratio(top) > bound * ratio(c), "{:?}", d.candidates);
    }
    // Never a geometry or a numerical constant: only effects of the table.
    let names: Vec<&str> = fit::select::Effect::ALL.iter().map(|e| e.name()).collect();
    assert!(d
        .candidates
        .iter()
        .all(|c| names.contains(&c.effect.as_str())));
    assert!(!d
        .candidates
        .iter()
        .any(|c| c.effect == "overlap" && c.score <= c.crit));
}

/// A supply drooping 0.4 bar at choked flow, fitted without `supply`: the misfit is in
/// the valve switch (the fill from p_0 is the only time the valve chokes), and `supply`
/// is named. With `supply_droop` freed (the right model) the fit explains its traces and
/// has no diagnosis.
#[test]
fn a_left_out_supply_droop_is_named_in_the_valve_switch_and_a_right_model_has_none() {
    let mut rig = Rig::reference();
    rig.supply_droop = 4e4;
    let tr = runs(
        &rig,
        &["speed_u060", "valve_switch", "position_1", "retract_u060"],
        9,
    );
    let out = fit_of(&tr, &FREE);
    let d = diagnosis(&out);
    assert_eq!(d.closest.as_deref(), Some("supply"));
    assert_eq!(d.worst.trace, "valve_switch.csv");
    assert_eq!(d.worst.phase, Phase::ValveSwitch);
    // The library names the setting; the command line says `--select` (docs/calibrate.md).
    assert!(d.line().contains("try `select` supply"), "{}", d.line());
    let mut free = FREE.to_vec();
    free.push("supply_droop");
    let right = fit_of(&tr, &free);
    assert!(right.residual_variance <= fit::MISFIT_VARIANCE);
    assert_eq!(right.diagnosis, None);
}

fn phase_order(name: &str) -> (Vec<Phase>, Vec<Phase>, Trace) {
    let rig = Rig::reference();
    let tr = runs(&rig, &[name], 3).remove(0);
    let td = TraceData::new(&tr, &[]).unwrap();
    let y0 = experiment(name).run.y0;
    let states = fit::replay(&rig, &tr, y0).unwrap().samples.x;
    let ph = phases(&td, &states);
    assert_eq!(ph.len(), tr.len());
    let mut order: Vec<Phase> = vec![];
    for p in &ph {
        if order.last() != Some(p) {
            order.push(*p);
        }
    }
    (ph, order, tr)
}

/// The phases of a run from its command and its replay. The valve switch: the swing of
/// the chambers against the locked load until the throttle opens at 0.4 s, then the load
/// speeding up and a steady speed. Rig A's positioning run: the ramp up, full speed,
/// the command falling (the load passes its stop level on the way down to the approach
/// opening, so the closing follows at once) and the lock to the end.
#[test]
fn the_phases_of_a_run_follow_its_command_and_its_states() {
    let (ph, order, tr) = phase_order("valve_switch");
    assert_eq!(
        order,
        [Phase::ValveSwitch, Phase::Acceleration, Phase::Creep]
    );
    let first_open = ph.iter().position(|p| *p != Phase::ValveSwitch).unwrap();
    assert!(
        (tr.time[first_open] - 0.4).abs() <= 1e-3 + 1e-12,
        "{}",
        tr.time[first_open]
    );
    let (ph, order, tr) = phase_order("position_1");
    assert_eq!(
        order,
        [
            Phase::Acceleration,
            Phase::Creep,
            Phase::Braking,
            Phase::Lock
        ]
    );
    // The ramp up lasts t_a = 0.1 s at most; the lock holds to the end.
    let creep = ph.iter().position(|p| *p == Phase::Creep).unwrap();
    assert!(tr.time[creep] <= 0.1 + 1e-9, "{}", tr.time[creep]);
    assert_eq!(ph.last(), Some(&Phase::Lock));
}

/// `fit` prints the diagnosis as one line and writes it to FIT.json; `calibrate`'s report
/// shows it with the residual figure of the worst trace.
#[test]
fn the_diagnosis_is_one_stdout_line_a_fit_json_object_and_a_report_figure() {
    let dir = tempfile::tempdir().unwrap();
    let mut rig = Rig::reference();
    rig.supply_droop = 4e4;
    let batch = dir.path().join("rig");
    std::fs::create_dir(&batch).unwrap();
    let mut paths = vec![];
    for t in runs(&rig, &["speed_u060", "valve_switch"], 9) {
        let mut t = t;
        t.set_meta("rig", "worn");
        let p = batch.join(&t.source);
        pneuhyd::trace::write_trace(&p, &t).unwrap();
        paths.push(p);
    }
    let json = dir.path().join("fit.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("fit")
        .args(&paths)
        .args(["--free", "c_eta,v_h0,v_p0,e_oil", "--out"])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = stdout
        .lines()
        .filter(|l| l.starts_with("diagnosis:"))
        .collect();
    assert_eq!(lines.len(), 1, "{stdout}");
    assert!(lines[0].contains("valve_switch.csv"), "{}", lines[0]);
    // The command line says the library's setting as its flag.
    assert!(lines[0].contains("try --select supply"), "{}", lines[0]);
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["diagnosis"]["closest"], "supply");
    assert_eq!(v["diagnosis"]["worst"]["phase"], "valve-switch");
    let out = dir.path().join("cal");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("calibrate")
        .arg(&batch)
        .args(["--free", "c_eta,v_h0,v_p0,e_oil", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        o.status.code().is_some(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let at = html
        .find("<h3>Diagnosis</h3>")
        .expect("a diagnosis section");
    let section = &html[at..];
    // The report, which Python writes byte for byte the same, keeps the library's words.
    assert!(section.contains("try `select` supply"));
    let fig = section.find("<figure>").unwrap();
    assert!(section[fig..].starts_with("<figure><figcaption><code>"));
    assert!(section[fig..fig + 4000].contains("<svg"), "a figure");
}
