//! `fit --select` on the shipped datasets (docs/effects.md): the selection
//! finds the effects each rig has (D: a spool model, air and the delay; C: air and the
//! first-order spool), fits them to the noise and recovers the physical parameters
//! within their intervals; on the exact-model rigs A and B it keeps the base structure.
//! The FIT.json of a selection carries the table and the chosen effects' parameters.
//! Rigs C and D are checked on the main job's own FIT.json (committed under `fits/`,
//! proven current by `tests/calibrate_datasets.rs`); A and B are selected here.

use pneuhyd::fit::{self, select, FitOutcome, FitSettings};
use pneuhyd::params::Rig;
use pneuhyd::trace::{read_trace, ReadOptions, Trace};
use std::path::Path;

const BASE: [&str; 5] = ["c_eta", "v_h0", "v_p0", "e_oil", "f_c"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn traces(rig: &str, only: Option<&[&str]>) -> Vec<Trace> {
    let mut paths: Vec<_> = std::fs::read_dir(root().join("datasets").join(rig))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "csv")
                && only.is_none_or(|o| o.iter().any(|n| p.file_stem().unwrap() == *n))
        })
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| read_trace(p, &ReadOptions::default()).unwrap())
        .collect()
}

fn run_select(rig: &str, only: Option<&[&str]>) -> FitOutcome {
    let settings = FitSettings {
        free: BASE.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    };
    let effects = select::parse_effects(
        &["air", "spool", "spool2", "delay", "stribeck", "leak"].map(String::from),
    )
    .unwrap();
    let out = pneuhyd::fit::selection::entry::select(
        &Rig::reference(),
        &traces(rig, only),
        &settings,
        &effects,
        None,
    )
    .unwrap_or_else(|e| panic!("{rig}: {e}"));
    eprint!("{rig}:\n{}", select::table(&out.selection));
    out
}

/// A structure that extends another contains it, so no row at its optimum has a negative
/// likelihood ratio against its parent: a row that does is marked as not at its optimum
/// and is never chosen (the rows the table used to show as plain results).
fn no_row_ends_above_its_parent_as_a_result(rig: &str, out: &FitOutcome) {
    for r in &out.selection {
        // The selection's own tolerance, on ‖r‖² = 2 × cost: the cost's roughness.
        let above = r.lrt.is_finite() && r.lrt < -2e-6 * (r.cost.abs() + r.lrt.abs()) - 2e-6;
        if above {
            assert!(!r.at_optimum && !r.chosen && r.refitted, "{rig}: {r:?}");
            assert!(select::row_mark(r).contains("did not converge to its optimum"));
        } else {
            assert!(r.at_optimum, "{rig}: {r:?}");
        }
    }
}

fn chosen(out: &FitOutcome) -> Vec<String> {
    let rows: Vec<_> = out.selection.iter().filter(|r| r.chosen).collect();
    assert_eq!(rows.len(), 1, "exactly one chosen structure");
    rows[0].effects.clone()
}

/// Residual variance at most 2 (noise level 1), and the four physical parameters within
/// their interval (widened to 99.9 % for one seed) and within 5 / 15 / 25 / 20 % of the truth.
fn check_recovery(rig: &str, out: &FitOutcome) {
    let truth = Rig::from_toml_file(&root().join(format!("datasets/rigs/{rig}.toml"))).unwrap();
    assert!(out.converged, "{rig}: {}", out.reason);
    assert!(
        out.residual_variance <= 2.0,
        "{rig}: residual variance {}",
        out.residual_variance
    );
    for (name, tol) in [
        ("c_eta", 0.05),
        ("v_h0", 0.15),
        ("v_p0", 0.25),
        ("e_oil", 0.20),
    ] {
        let p = &out.params[name];
        let t = truth.get(name).unwrap();
        eprintln!(
            "{rig} {name}: {:.6e} in [{:.6e}, {:.6e}], truth {t:.6e}",
            p.value, p.ci95[0], p.ci95[1]
        );
        assert!(
            (p.value / t - 1.0).abs() < tol,
            "{rig} {name}: {} vs {t}",
            p.value
        );
        // One seed: the interval widened to 99.9 % (see tests/calibrate_datasets.rs for
        // why a single seed cannot test the 95 % rate; datasets/coverage_d.sh measures
        // it over 50 seeds).
        let widen = 3.29 / 1.96;
        let (lo, hi) = (
            p.value - (p.value - p.ci95[0]) * widen,
            p.value + (p.ci95[1] - p.value) * widen,
        );
        assert!(
            lo <= t && t <= hi,
            "{rig} {name}: [{lo}, {hi}] (ci95 {:?}) misses {t}",
            p.ci95
        );
    }
}

/// The main job's selection of a rig, from the committed `fits/` (which
/// `tests/calibrate_datasets.rs` proves to be byte for byte what the main job writes
/// today): the same `--select` on the same traces, so it is not fitted a second time.
fn main_job_fit(rig: &str) -> FitOutcome {
    fit::read_fit_json(&root().join(format!("fits/groups/{rig}/FIT.json")))
        .unwrap_or_else(|e| panic!("{rig}: {e}"))
}

#[test]
fn selection_finds_rig_d_s_spool_air_and_delay() {
    let out = main_job_fit("D");
    no_row_ends_above_its_parent_as_a_result("D", &out);
    let c = chosen(&out);
    assert!(c.contains(&"air".to_string()), "{c:?}");
    assert!(c.contains(&"delay".to_string()), "{c:?}");
    assert!(c.iter().any(|e| e.starts_with("spool")), "{c:?}");
    assert!(
        !c.contains(&"leak".to_string()) && !c.contains(&"stribeck".to_string()),
        "{c:?}"
    );
    check_recovery("D", &out);
    // The chosen effects' parameters are fitted like the others.
    for p in ["air_fraction", "sensor_delay"] {
        assert!(out.params.contains_key(p), "{p} not in params");
    }
    // FIT.json holds the table and reads back.
    let text = fit::to_json_string(&out).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let rows = v["selection"].as_array().unwrap();
    assert!(rows.len() >= 7);
    for k in [
        "structure",
        "cost",
        "residual_variance",
        "aicc",
        "bic",
        "n_params",
        "chosen",
        "refitted",
        "at_optimum",
    ] {
        assert!(rows[0].get(k).is_some(), "selection row lacks {k}");
    }
    let back: FitOutcome = serde_json::from_str(&text).unwrap();
    assert_eq!(fit::to_json_string(&back).unwrap(), text);
    assert_eq!(back.selection.len(), out.selection.len());
    // With the right structure the residuals are white again, so the intervals are the
    // white-noise ones.
    let coloured = out.whiteness.iter().filter(|w| !w.white).count();
    assert!(
        coloured * 20 <= out.whiteness.len(),
        "{coloured} coloured channels"
    );
}

#[test]
fn selection_finds_rig_c_s_air_and_first_order_spool() {
    let out = main_job_fit("C");
    no_row_ends_above_its_parent_as_a_result("C", &out);
    let mut c = chosen(&out);
    c.sort();
    assert_eq!(c, vec!["air".to_string(), "spool".to_string()]);
    check_recovery("C", &out);
}

#[test]
fn selection_keeps_the_base_structure_on_exact_model_rigs() {
    // Four runs of each (the speeds, a positioning and the valve switch: every channel
    // and start kind), to keep the test short.
    let only: &[&str] = &["speed_u030", "speed_u100", "position_1", "valve_switch"];
    for rig in ["A", "B"] {
        let out = run_select(rig, Some(only));
        no_row_ends_above_its_parent_as_a_result(rig, &out);
        let c = chosen(&out);
        assert!(c.is_empty(), "{rig}: chose {c:?}");
        let truth = Rig::from_toml_file(&root().join(format!("datasets/rigs/{rig}.toml"))).unwrap();
        for name in ["c_eta", "v_h0", "e_oil"] {
            let p = &out.params[name];
            let t = truth.get(name).unwrap();
            assert!(
                p.ci95[0] <= t && t <= p.ci95[1],
                "{rig} {name}: {:?} misses {t}",
                p.ci95
            );
        }
    }
}

#[test]
fn bad_select_names_exit_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fit.json");
    let tr = root().join("datasets/A/speed_u030.csv");
    for (args, want) in [
        (vec!["--select", "stribek"], "unknown effect 'stribek'"),
        (
            vec!["--select", "air", "--free", "c_eta,air_fraction"],
            "already in --free",
        ),
    ] {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_pneuhyd"));
        cmd.arg("fit").arg(&tr).arg("--out").arg(&out);
        if !args.contains(&"--free") {
            cmd.args(["--free", "c_eta"]);
        }
        let o = cmd.args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(want) && err.trim_end().lines().count() == 1,
            "{args:?}: {err}"
        );
        assert!(!out.exists());
    }
}

/// Rig A's full selection had `base+spool2` at a cost 40 % above the base with no word
/// about it: now it is searched again from the base's optimum and, still above (its
/// bounds keep the spool from switching off), marked and excluded. (The screened main
/// job no longer fits it: its score does not pass.)
#[test]
fn rig_a_s_stuck_candidate_is_marked_not_shown_as_a_result() {
    let settings = FitSettings {
        free: BASE.iter().map(|s| s.to_string()).collect(),
        select_mode: fit::SelectMode::Full,
        ..Default::default()
    };
    let effects = select::parse_effects(&["spool2".to_string()]).unwrap();
    let out = pneuhyd::fit::selection::entry::select(
        &Rig::reference(),
        &traces("A", None),
        &settings,
        &effects,
        None,
    )
    .unwrap();
    let stuck = out
        .selection
        .iter()
        .find(|r| r.structure == "base+spool2")
        .unwrap();
    assert!(
        stuck.refitted && !stuck.at_optimum && !stuck.chosen,
        "{stuck:?}"
    );
    no_row_ends_above_its_parent_as_a_result("A", &out);
}

/// The effects the README's main job selects among.
const MAIN_JOB_EFFECTS: [&str; 6] = ["air", "spool", "spool2", "delay", "stribeck", "leak"];

/// The selection of `traces` in one mode, among `effects`.
fn select_in(traces: &[Trace], mode: fit::SelectMode, effects: &[&str]) -> FitOutcome {
    let settings = FitSettings {
        free: BASE.iter().map(|s| s.to_string()).collect(),
        select_mode: mode,
        ..Default::default()
    };
    let names: Vec<String> = effects.iter().map(|s| s.to_string()).collect();
    let effects = select::parse_effects(&names).unwrap();
    pneuhyd::fit::selection::entry::select(&Rig::reference(), traces, &settings, &effects, None)
        .unwrap()
}

/// The screened selection against the full one on one rig: the same structure, every
/// estimate within 0.1 of its standard error of the full selection's, fewer structures
/// fitted, and every candidate's score in the table.
fn screen_agrees_with_full(rig: &str, traces: &[Trace]) -> FitOutcome {
    screen_agrees_with_full_among(rig, traces, &MAIN_JOB_EFFECTS).1
}

/// [`screen_agrees_with_full`] among `effects`; returns both selections (full, screen).
fn screen_agrees_with_full_among(
    rig: &str,
    traces: &[Trace],
    effects: &[&str],
) -> (FitOutcome, FitOutcome) {
    let full = select_in(traces, fit::SelectMode::Full, effects);
    let screen = select_in(traces, fit::SelectMode::Screen, effects);
    eprint!(
        "{rig} full:\n{}{rig} screen:\n{}",
        select::table(&full.selection),
        select::table(&screen.selection)
    );
    assert_eq!(chosen(&screen), chosen(&full), "{rig}");
    assert_eq!(
        screen.params.keys().collect::<Vec<_>>(),
        full.params.keys().collect::<Vec<_>>()
    );
    for (name, f) in &full.params {
        let s = &screen.params[name];
        assert!(
            (s.value - f.value).abs() <= 0.1 * f.stderr,
            "{rig} {name}: screen {} vs full {} ± {}",
            s.value,
            f.value,
            f.stderr
        );
    }
    no_row_ends_above_its_parent_as_a_result(rig, &screen);
    // The full mode fits every row and scores none; the screen scores every candidate
    // and leaves the unfitted rows without a cost.
    assert!(full.selection.iter().all(|r| r.fitted && r.score.is_nan()));
    let fitted = screen.selection.iter().filter(|r| r.fitted).count();
    assert!(fitted < full.selection.len(), "{rig}: {fitted} fitted");
    for r in &screen.selection[1..] {
        assert!(r.score.is_finite() && r.score >= 0.0, "{rig}: {r:?}");
        assert!(r.score_crit_1pct > 5.0, "{rig}: {r:?}");
        assert_eq!(r.fitted, r.cost.is_finite(), "{rig}: {r:?}");
        // Every structure the screen fitted, the full mode fitted the same way.
        if r.fitted {
            let f = full
                .selection
                .iter()
                .find(|f| f.structure == r.structure)
                .unwrap_or_else(|| panic!("{rig}: {} not in the full table", r.structure));
            assert_eq!(f.cost, r.cost, "{rig}: {}", r.structure);
        }
    }
    // The unfitted rows' missing numbers are `null` in FIT.json and read back.
    let text = fit::to_json_string(&screen).unwrap();
    let back: FitOutcome = serde_json::from_str(&text).unwrap();
    assert_eq!(fit::to_json_string(&back).unwrap(), text);
    assert!(back.selection.iter().any(|r| !r.fitted && r.cost.is_nan()));
    // The chosen structure's own scores passed: the path was screened, not guessed.
    for r in screen
        .selection
        .iter()
        .filter(|r| r.chosen && r.lrt.is_finite())
    {
        assert!(r.score > r.score_crit_1pct, "{rig}: {r:?}");
    }
    (full, screen)
}

const FOUR: [&str; 4] = ["speed_u030", "speed_u100", "position_1", "valve_switch"];

#[test]
fn screened_selection_agrees_with_the_full_one_on_rigs_c_and_d() {
    for rig in ["C", "D"] {
        screen_agrees_with_full(rig, &traces(rig, Some(&FOUR)));
    }
}

/// An emulated rig with the two effects neither dataset has, leakage and Stribeck
/// friction (`synth`, seed 7): both modes find both.
#[test]
fn screened_selection_agrees_with_the_full_one_on_a_leaking_sticking_rig() {
    let dir = tempfile::tempdir().unwrap();
    let rig = dir.path().join("E.toml");
    std::fs::write(
        &rig,
        "c_eta = 290.0\nv_h0 = 3.9e-5\nv_p0 = 2.2e-5\ne_oil = 8.0e8\nf_c = 15.0\n\
         f_s = 60.0\nv_st = 0.005\ng_leak = 3e-13\n",
    )
    .unwrap();
    let mut tr = vec![];
    for e in FOUR {
        let out = dir.path().join(format!("{e}.csv"));
        let exp = root().join(format!("datasets/experiments/{e}.toml"));
        tr.push(synth_one(&exp, &rig, &out, 7));
    }
    let mut c = chosen(&screen_agrees_with_full("E", &tr));
    c.sort();
    assert_eq!(c, vec!["leak".to_string(), "stribeck".to_string()]);
}

/// A worn rig: 3 % spool overlap, a supply drooping 0.25 bar at choked flow and a leak,
/// emulated (`synth`) on six runs, one of them a positioning run that holds the load
/// locked for over 2 s. The selection over the whole table, the new effects included,
/// finds exactly those three and explains the traces (residual variance at most 1.1);
/// every true parameter lies inside its ci95 at the stated 95 % (one seed: widened to
/// 99.9 % as in `check_recovery`). Measured on this build: `base+overlap+leak+supply`,
/// residual variance 0.995, every truth inside its plain ci95, 11.2 s for the whole
/// selection on 2 loaded cores.
#[test]
fn selection_finds_a_worn_rig_s_overlap_drooping_supply_and_leak() {
    let dir = tempfile::tempdir().unwrap();
    let truth = "c_eta = 290.0\nf_c = 12.0\nv_h0 = 4.1e-5\nv_p0 = 2.1e-5\ne_oil = 8.0e8\n\
                 g_leak = 2e-13\nspool_overlap = 0.03\nsupply_droop = 2.5e4\n";
    let rig = dir.path().join("worn.toml");
    std::fs::write(&rig, truth).unwrap();
    let hold = dir.path().join("position_hold.toml");
    let position_1 =
        std::fs::read_to_string(root().join("datasets/experiments/position_1.toml")).unwrap();
    std::fs::write(&hold, position_1.replace("t_end = 2.0", "t_end = 3.5")).unwrap();
    let mut experiments: Vec<_> = [
        "speed_u030",
        "speed_u060",
        "speed_u100",
        "retract_u060",
        "valve_switch",
    ]
    .iter()
    .map(|e| root().join(format!("datasets/experiments/{e}.toml")))
    .collect();
    experiments.push(hold);
    let mut tr = vec![];
    for (i, e) in experiments.iter().enumerate() {
        let out = dir.path().join(format!("{i}.csv"));
        tr.push(synth_one(e, &rig, &out, 501 + i as u64));
    }
    let settings = FitSettings {
        free: BASE.iter().map(|s| s.to_string()).collect(),
        ..Default::default()
    };
    let all: Vec<String> = select::Effect::ALL
        .iter()
        .map(|e| e.name().to_string())
        .collect();
    let effects = select::parse_effects(&all).unwrap();
    let out =
        pneuhyd::fit::selection::entry::select(&Rig::reference(), &tr, &settings, &effects, None)
            .unwrap();
    eprint!("worn:\n{}", select::table(&out.selection));
    let mut c = chosen(&out);
    c.sort();
    assert_eq!(c, ["leak", "overlap", "supply"].map(String::from));
    assert!(out.converged, "{}", out.reason);
    assert!(out.residual_variance <= 1.1, "{}", out.residual_variance);
    let truth = Rig::from_toml_str(truth).unwrap();
    for (name, p) in &out.params {
        let t = truth.get(name).unwrap();
        let widen = 3.29 / 1.96;
        let (lo, hi) = (
            p.value - (p.value - p.ci95[0]) * widen,
            p.value + (p.ci95[1] - p.value) * widen,
        );
        eprintln!(
            "worn {name}: {:.6e} in {:?}, truth {t:.6e}",
            p.value, p.ci95
        );
        assert!(lo <= t && t <= hi, "{name}: [{lo}, {hi}] misses {t}");
    }
}

/// The trace `synth` writes to `out` for `experiment` on the rig file `rig` with `seed`,
/// read back.
fn synth_one(experiment: &Path, rig: &Path, out: &Path, seed: u64) -> Trace {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
        .arg("synth")
        .arg("--experiment")
        .arg(experiment)
        .arg("--rig")
        .arg(rig)
        .arg("--out")
        .arg(out)
        .args(["--seed", &seed.to_string()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    read_trace(out, &ReadOptions::default()).unwrap()
}

/// Traces of `experiments` (datasets/experiments) emulated by `synth` on the rig `truth`
/// (a rig file's text), seeds `seed`, `seed + 1`, ...
fn synth_traces(dir: &Path, truth: &str, experiments: &[&str], seed: u64) -> Vec<Trace> {
    let rig = dir.join("truth.toml");
    std::fs::write(&rig, truth).unwrap();
    let mut tr = vec![];
    for (i, e) in experiments.iter().enumerate() {
        let out = dir.join(format!("{e}.csv"));
        let exp = root().join(format!("datasets/experiments/{e}.toml"));
        tr.push(synth_one(&exp, &rig, &out, seed + i as u64));
    }
    tr
}

/// Two effects that only help together: a slight spool overlap (0.0076 % of the travel)
/// narrows the throttle's port, a slight leak (2.2e-14 m³/(s Pa)) bypasses it, so in the
/// speed runs the two move the speed in opposite directions and their signatures mostly
/// cancel: what is left is their difference (the overlap's share grows with the closing
/// `1 − u`, the leak's with `1/u`). The premise is checked on the full selection's own
/// fits: alone, neither passes its likelihood ratio at 1 % nor lowers the BIC; together
/// they do, by far. Forward selection of single effects stops at the base there; the
/// pair step (screened by the pair's joint score in the default mode, every pair fitted
/// in the full one) finds the pair, both modes agree to 0.1 standard errors, and the
/// truth lies in the pair's intervals.
#[test]
fn the_pair_step_finds_two_effects_that_only_help_together() {
    let dir = tempfile::tempdir().unwrap();
    let truth = "c_eta = 290.0\nv_h0 = 3.9e-5\nv_p0 = 2.2e-5\ne_oil = 8.0e8\nf_c = 15.0\n\
                 g_leak = 2.2e-14\nspool_overlap = 7.6e-5\n";
    let tr = synth_traces(
        dir.path(),
        truth,
        &["speed_u030", "speed_u060", "speed_u100", "valve_switch"],
        11,
    );
    let effects = ["air", "spool", "delay", "leak", "overlap"];
    let (full, screen) = screen_agrees_with_full_among("P", &tr, &effects);
    let row = |structure: &str| {
        full.selection
            .iter()
            .find(|r| r.structure == structure)
            .unwrap_or_else(|| panic!("{structure} not fitted"))
    };
    let base = row("base");
    for single in ["base+leak", "base+overlap"] {
        let r = row(single);
        assert!(r.fitted && !r.pair, "{r:?}");
        assert!(
            r.lrt < r.lrt_crit_1pct && r.bic > base.bic,
            "{single} alone passes: {r:?}"
        );
    }
    let pair = row("base+leak+overlap");
    assert!(pair.pair && pair.chosen, "{pair:?}");
    assert!(
        pair.lrt > 3.0 * pair.lrt_crit_1pct && pair.bic < base.bic - 10.0,
        "{pair:?}"
    );
    // No single effect of the first round is accepted, in either mode (the pair step
    // is what finds them).
    assert!(full
        .selection
        .iter()
        .all(|r| !(r.chosen && !r.pair && r.effects.len() == 1)));
    // The screen scored the pair (its joint score) and fitted it; it fitted no single
    // effect of the first round, whose scores did not pass.
    let s = screen
        .selection
        .iter()
        .find(|r| r.structure == "base+leak+overlap")
        .unwrap();
    assert!(
        s.pair && s.fitted && s.chosen && s.score > s.score_crit_1pct,
        "{s:?}"
    );
    for r in screen.selection.iter().filter(|r| r.effects.len() == 1) {
        assert!(!r.fitted && r.score < r.score_crit_1pct, "{r:?}");
    }
    // Every pair of the round has its score in the table.
    let pairs = screen
        .selection
        .iter()
        .filter(|r| r.pair && r.effects.len() == 2);
    assert_eq!(pairs.clone().count(), 10);
    assert!(pairs.clone().all(|r| r.score.is_finite()));
    let truth = Rig::from_toml_str(truth).unwrap();
    for name in ["g_leak", "spool_overlap"] {
        let p = &screen.params[name];
        let t = truth.get(name).unwrap();
        eprintln!("P {name}: {:.4e} in {:?}, truth {t:.4e}", p.value, p.ci95);
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{name}: {:?} misses {t}",
            p.ci95
        );
    }
}
