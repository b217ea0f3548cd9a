//! A worn, warm rig (datasets/E, its rows in the card datasets/README.md): 3 % spool
//! overlap, a supply drooping 0.25 bar at choked flow (logged on one run, `p_s_pa` of
//! speed_u100), a leaky lock, and oil that warms from 24 to 32 °C over six runs, so that
//! c_eta falls by 5.4 % (docs/effects.md, "Per-trace parameters", "Oil temperature" and
//! "A measured supply"). That its traces regenerate byte for byte is `datasets::`'s test.
//!
//! On rig E (each run's oil temperature in its header) and on the same runs without a
//! temperature record, `fit --select` over the extended table explains the traces
//! (residual variance at most 1.1), holds every true parameter and every run's true c_eta
//! inside its ci95, and `design --robust --hold 1` from that fit stops within ±tol on the
//! rig and on five copies of it (the coldest and the warmest run, a leak 20 % up and down,
//! warm oil with the larger leak) and still holds there 1 s later. Plus the bad inputs of
//! `--per-trace`, of the thermal coefficients, of an oil temperature and of how to read a
//! logged supply (`supply_replay`).

use crate::cli::{run, s};
use crate::robust::{run_in, Outcome};
use pneuhyd::fit::read_fit_json;
use std::path::{Path, PathBuf};
use std::time::Instant;

const RUNS: [(&str, f64); 6] = [
    ("speed_u030", 24.0),
    ("speed_u060", 25.6),
    ("speed_u100", 27.2),
    ("retract_u060", 28.8),
    ("valve_switch", 30.4),
    ("position_hold", 32.0),
];

/// The extended table: the effects of a physical rig, the worn rig's and the warm oil's.
const TABLE: &str = "air,spool,spool2,delay,stribeck,leak,overlap,supply,drift,thermal";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Rig E's truth (datasets/rigs/E.toml).
fn truth() -> pneuhyd::params::Rig {
    pneuhyd::params::Rig::from_toml_file(&root().join("datasets/rigs/E.toml")).unwrap()
}

/// The positioning every design of this file asks for (docs/design.md): from 50 mm to
/// 200 mm within ±50 µm, with a 30 ms lead over a 2.5 s horizon.
const TARGET: [&str; 10] = [
    "--y0",
    "0.05",
    "--y-op",
    "0.2",
    "--tol",
    "5e-5",
    "--t-c",
    "0.03",
    "--horizon",
    "2.5",
];

/// The true c_eta of a run at `t` °C.
fn c_eta_at(t: f64) -> f64 {
    pneuhyd::thermal::at_oil_temp(&truth(), t).c_eta
}

/// The six runs of rig E in `dir`, with their `# oil_temp_c` line (`temperatures`) or
/// without it (the same samples: a rig whose logger records no temperature).
fn traces(dir: &Path, temperatures: bool) -> Vec<PathBuf> {
    RUNS.iter()
        .map(|(name, _)| {
            let text =
                std::fs::read_to_string(root().join(format!("datasets/E/{name}.csv"))).unwrap();
            let kept: String = text
                .lines()
                .filter(|l| temperatures || !l.starts_with("# oil_temp_c"))
                .map(|l| format!("{l}\n"))
                .collect();
            assert_eq!(kept.len() < text.len(), !temperatures);
            let p = dir.join(format!("{name}.csv"));
            std::fs::write(&p, kept).unwrap();
            p
        })
        .collect()
}

/// The acceptance chain on rig E's runs, with or without their temperatures: the
/// selection over the extended table (its wall time printed, BENCHMARKS.md), its truths,
/// and the design that holds on the rig and its five copies.
fn accept(temperatures: bool) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let tr = traces(d, temperatures);
    let fit = d.join("fit.json");
    let mut args = vec!["fit"];
    args.extend(tr.iter().map(|p| s(p)));
    args.extend([
        "--free",
        "c_eta,v_h0,v_p0,e_oil,f_c",
        "--select",
        TABLE,
        "--out",
        s(&fit),
    ]);
    let t0 = Instant::now();
    assert_eq!(run(&args), 0);
    eprintln!(
        "worn rig E (temperatures: {temperatures}): selection over the extended table in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    let out = read_fit_json(&fit).unwrap();
    let chosen: Vec<&str> = out
        .selection
        .iter()
        .find(|r| r.chosen)
        .map(|r| r.effects.iter().map(String::as_str).collect())
        .unwrap();
    // With temperatures the thermal law (one coefficient), without them one c_eta per
    // run; the worn rig's three effects either way.
    let mut want = vec![
        "overlap",
        "leak",
        "supply",
        if temperatures { "thermal" } else { "drift" },
    ];
    want.sort();
    let mut got = chosen.clone();
    got.sort();
    assert_eq!(got, want, "{}", pneuhyd::fit::select::table(&out.selection));
    assert!(
        out.residual_variance <= 1.1,
        "residual variance {}",
        out.residual_variance
    );
    let truth = truth();
    for (name, p) in &out.params {
        // Without temperatures, c_eta in `params` is the runs' mean (checked below).
        if name == "c_eta" && !temperatures {
            continue;
        }
        let t = truth.get(name).unwrap();
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{name}: {:?} misses {t}",
            p.ci95
        );
    }
    // The fastest speed run logs its supply, which droops there by some 23 Pa under a
    // 500 Pa sensor: read both ways, the rig's modelled supply (the fitted droop law)
    // explains the traces better than the replayed reading, and the note says so.
    for t in &out.traces {
        let logs = t.source.ends_with("speed_u100.csv");
        assert_eq!(
            t.supply_replay,
            if logs { "modelled" } else { "" },
            "{}",
            t.source
        );
    }
    let note: Vec<_> = out
        .warnings
        .iter()
        .filter(|w| w.kind == pneuhyd::fit::WarningKind::Supply)
        .collect();
    assert!(
        note.len() == 1 && note[0].contains("is not replayed") && note[0].value.unwrap() > 10.0,
        "{note:?}"
    );
    let per = &out.per_trace["c_eta"];
    assert_eq!(per.kind, if temperatures { "thermal" } else { "per-trace" });
    let mut mean = 0.0;
    let mut misses = vec![];
    for (v, (name, t)) in per.traces.iter().zip(RUNS) {
        assert!(v.source.ends_with(&format!("{name}.csv")));
        assert_eq!(v.oil_temp_c, temperatures.then_some(t));
        let c = c_eta_at(t);
        mean += c / RUNS.len() as f64;
        if !(v.ci95[0] <= c && c <= v.ci95[1]) {
            misses.push(format!("{name}: c_eta {:?} misses {c}", v.ci95));
        }
    }
    // Each run's c_eta inside its ci95, by the thermal law (±0.02 %) as by one value
    // per run (±0.1–0.3 %). Both need the logged run's supply read as the fit chose
    // (above): replayed, its reading's noise put the thermal values 4–13 standard errors
    // off on most of 30 seeds (docs/effects.md, "A measured supply").
    assert!(misses.is_empty(), "{misses:?}");
    assert!(per.mean_ci95[0] <= mean && mean <= per.mean_ci95[1]);
    assert!(per.homogeneity > per.homogeneity_crit_1pct);
    if !temperatures {
        let p = &out.params["c_eta"];
        assert_eq!((p.value, p.ci95), (per.mean, per.mean_ci95));
    }

    // The design, at the runs' mean with their spread as an allowance.
    let design = d.join("d.toml");
    let report = d.join("d.json");
    let mut args = vec!["design", "--robust", s(&fit)];
    args.extend(TARGET);
    args.extend(["--hold", "1", "--out", s(&design), "--report", s(&report)]);
    assert_eq!(run(&args), 0);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let drift = json["uncertainty"]["drift"].to_string();
    assert!(
        drift.contains("c_eta") && drift.contains("g_leak"),
        "{drift}"
    );
    let rig = root().join("datasets/rigs/E.toml");
    for (name, temp, set) in [
        ("the rig at the morning's mean", "28.0", None),
        ("the coldest run", "24.0", None),
        ("the warmest run", "32.0", None),
        ("a leak 20 % up", "28.0", Some("g_leak=1.2e-13")),
        ("a leak 20 % down", "28.0", Some("g_leak=0.8e-13")),
        (
            "warm oil and the larger leak",
            "32.0",
            Some("g_leak=1.2e-13"),
        ),
    ] {
        let log = d.join("law.csv");
        let mut args = vec![
            "synth",
            "--experiment",
            s(&design),
            "--rig",
            s(&rig),
            "--oil-temp",
            temp,
            "--seed",
            "7",
        ];
        if let Some(kv) = set {
            args.extend(["--set", kv]);
        }
        args.extend(["--out", s(&log)]);
        assert_eq!(run(&args), 0);
        assert_eq!(run(&["check", s(&design), s(&log)]), 0, "{name}");
        let tr = pneuhyd::trace::read_trace(&log, &Default::default()).unwrap();
        let p = pneuhyd::design::check::Prediction::from_file(&design).unwrap();
        let a = pneuhyd::design::check::achieved(&tr, &p).unwrap();
        let h = a.hold.unwrap();
        assert!(
            h.holds && h.held >= 1.0 && h.lock_error.abs() <= 5e-5,
            "{name}: {h:?}"
        );
    }
    oil_temp_design(d, &fit, &out, &rig, temperatures);
}

/// `design --oil-temp 20` from the thermal fit: the rig at 20 °C (colder than any run,
/// so the damping beyond the morning's range) by the fitted law, its c_eta in DESIGN.json's
/// nominal rig and the temperature in its request, no half-range allowance of c_eta; the
/// law stops within ±tol on the rig at 20 °C and holds 1 s. From the drift fit (no
/// thermal law) and for a temperature in kelvin the flag is refused in one line.
fn oil_temp_design(
    d: &Path,
    fit: &Path,
    out: &pneuhyd::fit::FitOutcome,
    rig: &Path,
    thermal: bool,
) {
    let design = d.join("cold.toml");
    let report = d.join("cold.json");
    let args = |t: &'static str| -> Vec<&str> {
        let mut a = vec!["design", "--robust", s(fit), "--oil-temp", t];
        a.extend(TARGET);
        a.extend(["--hold", "1", "--out", "cold.toml", "--report", "cold.json"]);
        a
    };
    let refused_here = |t: &'static str, want: &[&str]| {
        refused(&run_in(d, &args(t), 300), want, &design);
        assert!(!report.exists());
    };
    refused_here("300", &["--oil-temp 300", "kelvin?"]);
    if !thermal {
        refused_here(
            "20",
            &["--oil-temp 20", "no thermal law", "--select thermal"],
        );
        return;
    }
    let o = run_in(d, &args("20"), 600);
    assert_eq!(o.code, 0, "{o:?}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["request"]["oil_temp_c"], 20.0);
    let fitted =
        out.params["c_eta"].value * (-out.params["thermal_k_eta"].value * (20.0 - 40.0)).exp();
    let nominal = json["nominal_rig"]["c_eta"].as_f64().unwrap();
    assert!(
        (nominal / fitted - 1.0).abs() < 1e-12,
        "{nominal} against {fitted}"
    );
    assert!((nominal / c_eta_at(20.0) - 1.0).abs() < 0.005, "{nominal}");
    assert_eq!(json["nominal_rig"]["thermal_k_eta"], 0.0);
    let drift = json["uncertainty"]["drift"].to_string();
    assert!(!drift.contains("c_eta"), "{drift}");
    let log = d.join("cold.csv");
    let sa = [
        "synth",
        "--experiment",
        s(&design),
        "--rig",
        s(rig),
        "--oil-temp",
        "20",
        "--seed",
        "8",
        "--out",
        s(&log),
    ];
    assert_eq!(run(&sa), 0);
    assert_eq!(run(&["check", s(&design), s(&log)]), 0);
    let tr = pneuhyd::trace::read_trace(&log, &Default::default()).unwrap();
    let p = pneuhyd::design::check::Prediction::from_file(&design).unwrap();
    let h = pneuhyd::design::check::achieved(&tr, &p)
        .unwrap()
        .hold
        .unwrap();
    assert!(
        h.holds && h.held >= 1.0 && h.lock_error.abs() <= 5e-5,
        "at 20 °C: {h:?}"
    );
}

#[test]
fn rig_e_with_its_oil_temperatures_is_explained_by_the_thermal_law_and_its_design_holds() {
    accept(true);
}

#[test]
fn rig_e_without_a_temperature_record_is_explained_by_a_drift_and_its_design_holds() {
    accept(false);
}

/// `src` with `extra` Pa of seeded normal noise added to its `p_s_pa` column (rounded to
/// the sensor's 1 Pa step), written to `dst`: a supply sensor noisier than the others.
fn noisier_supply(src: &Path, dst: &Path, extra: f64, seed: u64) {
    let text = std::fs::read_to_string(src).unwrap();
    let mut rng = pneuhyd::synth::noise::Rng::new(seed);
    let mut col = None;
    let mut out = String::new();
    for line in text.lines() {
        if line.starts_with('#') {
            out += line;
        } else if col.is_none() {
            col = line.split(',').position(|c| c == "p_s_pa");
            out += line;
        } else {
            let c = col.expect("a p_s_pa column");
            let cells: Vec<String> = line
                .split(',')
                .enumerate()
                .map(|(i, v)| {
                    if i == c {
                        let p: f64 = v.parse().unwrap();
                        format!("{}", (p + extra * rng.normal()).round())
                    } else {
                        v.to_string()
                    }
                })
                .collect();
            out += &cells.join(",");
        }
        out.push('\n');
    }
    assert!(col.is_some(), "{} has no p_s_pa", src.display());
    std::fs::write(dst, out).unwrap();
}

/// `fit` of `traces` with `--free free` and `extra` arguments; its FIT.json, after it
/// exited 0.
fn fit_json(
    dir: &Path,
    traces: &[PathBuf],
    free: &str,
    extra: &[&str],
) -> pneuhyd::fit::FitOutcome {
    let out = dir.join("fit.json");
    let mut args = vec!["fit"];
    args.extend(traces.iter().map(|p| s(p)));
    args.extend(["--free", free]);
    args.extend_from_slice(extra);
    args.extend(["--out", s(&out)]);
    assert_eq!(run(&args), 0, "{args:?}");
    read_fit_json(&out).unwrap()
}

/// Every fitted parameter's truth (`c_eta` at `c_eta`) inside its ci95.
fn truths_inside(out: &pneuhyd::fit::FitOutcome, c_eta: f64, what: &str) {
    let truth = truth();
    for (name, p) in &out.params {
        let t = if name == "c_eta" {
            c_eta
        } else {
            truth.get(name).unwrap()
        };
        eprintln!(
            "{what}: {name} {:.6e} in {:?}, truth {t:.6e}",
            p.value, p.ci95
        );
        assert!(
            p.ci95[0] <= t && t <= p.ci95[1],
            "{what}: {name} {:?} misses {t}",
            p.ci95
        );
    }
}

/// A run whose supply pressure was logged, fitted alone (the overlap and the leak at
/// their truths, the base parameters free, no droop). The fit reads the reading both ways
/// (`supply_replay = auto`, docs/formats.md) and keeps the better:
///
/// - rig E's valve switch with its supply logged (the choked fill droops it by the full
///   25 kPa for a few ms) is replayed, smoothed at the bandwidth its noise leaves, and
///   fits at the noise with every truth, c_eta at the run's temperature, inside its ci95;
/// - the dataset's logged speed run (a droop of some 23 Pa under a 500 Pa sensor) runs
///   on the modelled supply: c_eta, v_h0, e_oil and f_c inside their ci95 (a speed run
///   does not determine `v_p0`).
///
/// With a supply sensor ten times noisier (5 kPa), replayed anyway
/// (`supply_replay = logged`), the input noise shows: the run alone is flagged (residual
/// variance above 1.1, a channel misfit); in the six-run fit the droop, c_eta, the thermal
/// law and v_p0 keep the truth inside their ci95 and the fit names the noisy run as the
/// one whose removal helps. Read both ways, the noisy reading is left out: the speed run
/// fits as without it, the valve switch (whose droop the rig without droop cannot make) is
/// flagged, and the six runs hold every run's c_eta inside its ci95.
#[test]
fn a_logged_supply_fits_at_the_noise_and_a_noisy_one_is_flagged() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let speed = root().join("datasets/E/speed_u100.csv");
    let switch = dir.join("valve_switch_logged.csv");
    let exp = root().join("datasets/experiments/valve_switch.toml");
    let rig = root().join("datasets/rigs/E.toml");
    let args = [
        "synth",
        "--rig",
        s(&rig),
        "--rig-name",
        "E",
        "--experiment",
        s(&exp),
        "--oil-temp",
        "30.4",
        "--log-supply",
        "--seed",
        "605",
        "--out",
        s(&switch),
    ];
    assert_eq!(run(&args), 0);
    let fixed = ["--set", "spool_overlap=0.03", "--set", "g_leak=1e-13"];
    let base = "c_eta,v_h0,v_p0,e_oil,f_c";
    // sqrt(500² + 4975²) = 5000 Pa.
    let extra = (5000.0f64.powi(2) - 500.0f64.powi(2)).sqrt();
    let logged = ["--meta", "supply_replay=logged"];
    let mut without_reading;
    for (name, src, temp, chosen) in [
        ("valve_switch", &switch, 30.4, "logged"),
        ("speed_u100", &speed, 27.2, "modelled"),
    ] {
        let what = format!("{name} alone, supply sensor 500 Pa");
        let mut out = fit_json(dir, std::slice::from_ref(src), base, &fixed);
        without_reading = out.clone();
        eprintln!(
            "{what}: residual variance {}, supply {}",
            out.residual_variance, out.traces[0].supply_replay
        );
        assert_eq!(out.traces[0].supply_replay, chosen, "{what}");
        assert!(
            out.residual_variance <= 1.1,
            "{what}: {}",
            out.residual_variance
        );
        if name == "speed_u100" {
            let v_p0 = out.params.remove("v_p0").unwrap();
            eprintln!(
                "{what}: v_p0 {:.3e} in {:?} (not determined by the run)",
                v_p0.value, v_p0.ci95
            );
        }
        truths_inside(&out, c_eta_at(temp), &what);

        let noisy = dir.join(format!("{name}_noisy.csv"));
        noisier_supply(src, &noisy, extra, 29);
        let what = format!("{name} alone, supply sensor 5 kPa");
        let mut forced = fixed.to_vec();
        forced.extend(logged);
        let out = fit_json(dir, std::slice::from_ref(&noisy), base, &forced);
        eprintln!(
            "{what}, replayed: residual variance {}",
            out.residual_variance
        );
        assert!(
            out.residual_variance > 1.1,
            "{what}: {}",
            out.residual_variance
        );
        assert_ne!(out.status, pneuhyd::fit::Verdict::Ok, "{what}");
        assert!(
            out.warnings
                .iter()
                .any(|w| w.kind == pneuhyd::fit::WarningKind::ChannelMisfit),
            "{what}: {:?}",
            out.warnings
        );
        // Read both ways, the noisy reading is not replayed. The speed run then fits as
        // without the channel; the valve switch, on a rig fitted without droop, cannot
        // explain its supply's choked droop and is flagged (a fixed parameter the score
        // test contradicts), not passed with a wrong interval.
        let auto = fit_json(dir, std::slice::from_ref(&noisy), base, &fixed);
        eprintln!("{what}, read both ways: {:?}", auto.warnings);
        assert_eq!(auto.traces[0].supply_replay, "modelled", "{what}");
        if name == "valve_switch" {
            assert_ne!(auto.status, pneuhyd::fit::Verdict::Ok, "{what}");
        } else {
            assert_eq!(auto.residual_variance, without_reading.residual_variance);
        }
    }
    let six = traces(dir, true);
    let i = RUNS.iter().position(|r| r.0 == "speed_u100").unwrap();
    noisier_supply(&six[i].clone(), &six[i], extra, 31);
    let six_free = "c_eta,v_h0,v_p0,e_oil,f_c,spool_overlap,g_leak,supply_droop,thermal_k_eta";
    let mut out = fit_json(dir, &six, six_free, &logged);
    let what = "six runs, supply sensor 5 kPa, replayed";
    eprintln!("{what}: residual variance {}", out.residual_variance);
    assert!(out.residual_variance <= 1.1, "{}", out.residual_variance);
    out.params
        .retain(|n, _| ["supply_droop", "c_eta", "thermal_k_eta", "v_p0"].contains(&n.as_str()));
    assert_eq!(out.params.len(), 4);
    truths_inside(&out, truth().c_eta, what);
    assert!(
        out.warnings
            .iter()
            .any(|w| w.kind == pneuhyd::fit::WarningKind::WithoutTrace
                && w.trace
                    .as_deref()
                    .is_some_and(|t| t.ends_with("speed_u100.csv"))),
        "{what}: {:?}",
        out.warnings
    );
    // Read both ways, the noisy reading is left out and the six runs fit as rig E's
    // dataset does (its reading is left out there too), every run's c_eta inside.
    let auto = fit_json(dir, &six, six_free, &[]);
    let how: Vec<&str> = auto
        .traces
        .iter()
        .map(|t| t.supply_replay.as_str())
        .collect();
    assert_eq!(
        how.iter().filter(|h| !h.is_empty()).collect::<Vec<_>>(),
        [&"modelled"]
    );
    assert!(auto.residual_variance <= 1.1, "{}", auto.residual_variance);
    for v in &auto.per_trace["c_eta"].traces {
        let c = c_eta_at(v.oil_temp_c.unwrap());
        assert!(
            v.ci95[0] <= c && c <= v.ci95[1],
            "{}: {:?} misses {c}",
            v.source,
            v.ci95
        );
    }
}

/// Exit 2 with one error line containing each of `want`, and nothing written at `out`.
fn refused(o: &Outcome, want: &[&str], out: &Path) {
    assert_eq!(o.code, 2, "{o:?}");
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{o:?}");
    for w in want {
        assert!(lines[0].contains(w), "expected '{w}' in {}", lines[0]);
    }
    assert!(!out.exists(), "{} written", out.display());
}

#[test]
fn bad_per_trace_and_thermal_inputs_are_refused_in_one_line() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let e = |n: &str| root().join(format!("datasets/E/{n}.csv"));
    let a = root().join("datasets/A/speed_u060.csv");
    let (e1, e2, a) = (e("speed_u060"), e("valve_switch"), a);
    let (e1, e2, a) = (s(&e1), s(&e2), s(&a));
    let out = dir.join("f.json");
    let fit = |extra: &[&str]| {
        let mut args = vec!["fit"];
        args.extend_from_slice(extra);
        args.extend(["--out", "f.json"]);
        run_in(dir, &args, 120)
    };
    // --per-trace: an unknown name (with its suggestion), a parameter not fitted, a
    // single trace, a profile of a per-trace parameter.
    refused(
        &fit(&[e1, e2, "--free", "c_eta", "--per-trace", "c_etta"]),
        &["--per-trace", "c_etta", "did you mean 'c_eta'"],
        &out,
    );
    refused(
        &fit(&[e1, e2, "--free", "c_eta", "--per-trace", "e_oil"]),
        &["--per-trace", "e_oil is not fitted"],
        &out,
    );
    refused(
        &fit(&[e1, "--free", "c_eta", "--per-trace", "c_eta"]),
        &["per_trace = c_eta", "two traces or more"],
        &out,
    );
    refused(
        &fit(&[
            e1,
            e2,
            "--free",
            "c_eta",
            "--per-trace",
            "c_eta",
            "--profile",
            "c_eta",
        ]),
        &["--per-trace", "no profile"],
        &out,
    );
    // The thermal coefficients: outside their rule, and fitted on a trace without an
    // oil temperature.
    refused(
        &fit(&[e1, "--free", "c_eta", "--set", "thermal_k_eta=0.5"]),
        &["thermal_k_eta", "strictly between -0.2 and 0.2"],
        &out,
    );
    refused(
        &fit(&[e1, a, "--free", "c_eta,thermal_k_eta"]),
        &["speed_u060.csv", "no oil temperature", "thermal_k_eta"],
        &out,
    );
    // A rig that follows the temperature cannot replay a run without one.
    refused(
        &fit(&[a, "--free", "c_eta", "--set", "thermal_k_eta=0.01"]),
        &["speed_u060.csv", "oil_temp_c", "thermal_k_eta = 0.01"],
        &out,
    );
    // How to read a logged supply: a choice that is none of the three.
    let logged = root().join("datasets/E/speed_u100.csv");
    refused(
        &fit(&[
            s(&logged),
            "--free",
            "c_eta",
            "--meta",
            "supply_replay=both",
        ]),
        &[
            "speed_u100.csv",
            "supply_replay",
            "'both'",
            "auto, logged or modelled",
        ],
        &out,
    );
    // An oil temperature that is no °C (kelvin), in a trace and on synth.
    let text = std::fs::read_to_string(e1).unwrap();
    let kelvin = dir.join("kelvin.csv");
    std::fs::write(
        &kelvin,
        text.replace("# oil_temp_c = 25.6", "# oil_temp_c = 298.75"),
    )
    .unwrap();
    refused(
        &fit(&[s(&kelvin), "--free", "c_eta"]),
        &["kelvin.csv", "oil_temp_c", "kelvin?"],
        &out,
    );
    let synth_out = dir.join("s.csv");
    let exp = root().join("datasets/experiments/speed_u060.toml");
    refused(
        &run_in(
            dir,
            &[
                "synth",
                "--experiment",
                s(&exp),
                "--oil-temp",
                "300",
                "--seed",
                "1",
                "--out",
                "s.csv",
            ],
            60,
        ),
        &["--oil-temp 300", "kelvin?"],
        &synth_out,
    );
    // --select thermal on traces without a temperature: not offered, in one line.
    let o = run_in(
        dir,
        &[
            "fit", a, "--free", "c_eta", "--select", "thermal", "--out", "f.json",
        ],
        120,
    );
    assert_eq!(o.code, 0, "{o:?}");
    let lines: Vec<&str> = o
        .stdout
        .lines()
        .filter(|l| l.contains("--select thermal: not offered"))
        .collect();
    assert_eq!(lines.len(), 1, "{}", o.stdout);
    assert!(lines[0].contains("no oil temperature"), "{}", lines[0]);
}

/// `simulate --oil-temp 20` runs rig E with c_eta moved to 20 °C by its thermal law: the
/// same samples as the rig with that c_eta set and the law off, and the temperature in
/// the trace's header. A rig without a thermal law and a temperature in kelvin are
/// refused in one line, nothing written.
#[test]
fn simulate_runs_the_rig_at_an_oil_temperature() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let rig = root().join("datasets/rigs/E.toml");
    let exp = root().join("datasets/experiments/speed_u060.toml");
    let (warm, set) = (dir.join("at20.csv"), dir.join("set.csv"));
    let c20 = format!("c_eta={}", c_eta_at(20.0));
    let sim = |extra: &[&str], out: &Path| {
        let mut a = vec!["simulate", "--rig", s(&rig), "--experiment", s(&exp)];
        a.extend_from_slice(extra);
        a.extend(["--out", s(out)]);
        run(&a)
    };
    assert_eq!(sim(&["--oil-temp", "20"], &warm), 0);
    assert_eq!(sim(&["--set", &c20, "--set", "thermal_k_eta=0"], &set), 0);
    let read = |p: &Path| pneuhyd::trace::read_trace(p, &Default::default()).unwrap();
    let (a, b) = (read(&warm), read(&set));
    assert_eq!(a.meta("oil_temp_c"), Some("20"));
    assert_eq!(a.position, b.position);
    assert_eq!(a.p_h1, b.p_h1);
    let out = dir.join("x.csv");
    let e = s(&exp);
    let a_rig = root().join("datasets/rigs/A.toml");
    for (args, want) in [
        (
            vec![
                "simulate",
                "--rig",
                s(&rig),
                "--experiment",
                e,
                "--oil-temp",
                "300",
                "--out",
                "x.csv",
            ],
            vec!["--oil-temp 300", "kelvin?"],
        ),
        (
            vec![
                "simulate",
                "--rig",
                s(&a_rig),
                "--experiment",
                e,
                "--oil-temp",
                "20",
                "--out",
                "x.csv",
            ],
            vec!["--oil-temp 20", "no thermal law"],
        ),
    ] {
        refused(&run_in(dir, &args, 60), &want, &out);
    }
}

/// `design --rig E.toml --oil-temp 20` designs for the rig file's rig moved to 20 °C by
/// its own thermal law (DESIGN.json's nominal rig has c_eta(20 °C) and the law off, its
/// request the temperature); a rig file without a thermal law is refused in one line,
/// nothing written.
#[test]
fn design_from_a_rig_file_at_an_oil_temperature() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let e = root().join("datasets/rigs/E.toml");
    let a = root().join("datasets/rigs/A.toml");
    fn args(rig: &Path) -> Vec<&str> {
        let mut a = vec!["design", "--rig", s(rig), "--oil-temp", "20"];
        a.extend(TARGET);
        a.extend(["--out", "d.toml", "--report", "d.json"]);
        a
    }
    refused(
        &run_in(dir, &args(&a), 120),
        &["--oil-temp 20", "no thermal law"],
        &dir.join("d.toml"),
    );
    let o = run_in(dir, &args(&e), 300);
    assert_eq!(o.code, 0, "{o:?}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("d.json")).unwrap()).unwrap();
    assert_eq!(json["request"]["oil_temp_c"], 20.0);
    assert_eq!(json["nominal_rig"]["c_eta"].as_f64(), Some(c_eta_at(20.0)));
    assert_eq!(json["nominal_rig"]["thermal_k_eta"], 0.0);
}

/// `plan` from rig E's two fits. From the thermal fit it plans the next run at the
/// morning's mean temperature (28 °C; `--oil-temp` sets another) and says so in the
/// experiment file; the information it rebuilds from the six runs gives every parameter
/// FIT.json's standard error, and the run it plans, emulated at 28 °C and fitted with the
/// six, ends at the standard errors it predicted (within 5 %). From the drift fit (one c_eta per run)
/// each run's c_eta is a nuisance of that run: `f_c`'s standard error today is the fit's
/// (0.3 %), where sharing c_eta across the runs made it 0.05 %, and c_eta is no target.
/// A temperature for the drift fit and c_eta as its target are refused in one line.
#[test]
fn plans_from_rig_e_give_each_run_its_own_damping() {
    let d = tempfile::tempdir().unwrap();
    let dir = d.path();
    let shared = "c_eta,v_h0,v_p0,e_oil,f_c,spool_overlap,g_leak,supply_droop";
    for thermal in [true, false] {
        let six = traces(dir, thermal);
        let (free, extra) = if thermal {
            (format!("{shared},thermal_k_eta"), vec![])
        } else {
            (shared.to_string(), vec!["--per-trace", "c_eta"])
        };
        let fit = fit_json(dir, &six, &free, &extra);
        let fit_path = dir.join(format!("fit_{thermal}.json"));
        std::fs::rename(dir.join("fit.json"), &fit_path).unwrap();
        let next = dir.join(format!("next_{thermal}.toml"));
        let report = dir.join(format!("plan_{thermal}.json"));
        let mut args = vec!["plan", "--fit", s(&fit_path), "--traces"];
        args.extend(six.iter().map(|p| s(p)));
        args.extend(["--out", s(&next), "--report", s(&report)]);
        assert_eq!(run(&args), 0, "{args:?}");
        let plan: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
        let now = plan["now"].as_object().unwrap();
        assert_eq!(now.contains_key("c_eta"), thermal, "{now:?}");
        for (name, e) in now {
            let want = fit.params[name].stderr;
            let got = e["stderr"].as_f64().unwrap();
            eprintln!("thermal {thermal}: {name} stderr now {got:.4e}, the fit's {want:.4e}");
            // The fitted runs replayed with their own noise levels, as the fit weighed
            // them: within 0.4 % (with the channels' median levels spool_overlap's came
            // out 7.7 % below).
            assert!(
                (got / want - 1.0).abs() < 0.01,
                "thermal {thermal}: {name} stderr now {got}, the fit's {want}"
            );
        }
        let remarks = plan["remarks"].to_string();
        if thermal {
            assert_eq!(plan["oil_temp_c"], 28.0);
            assert!(remarks.contains("oil temperature of 28 °C"), "{remarks}");
            let text = std::fs::read_to_string(&next).unwrap();
            assert!(
                text.contains("# planned for an oil temperature of 28 °C"),
                "{text}"
            );
            // The planned run as the rig logs it at 28 °C, fitted with the six.
            let log = dir.join("next.csv");
            let rig = root().join("datasets/rigs/E.toml");
            let synth = [
                "synth",
                "--experiment",
                s(&next),
                "--rig",
                s(&rig),
                "--oil-temp",
                "28",
                "--seed",
                "11",
                "--out",
                s(&log),
            ];
            assert_eq!(run(&synth), 0);
            let mut seven = six.clone();
            seven.push(log);
            let after = fit_json(dir, &seven, &free, &[]);
            for (name, e) in plan["runs"][0]["predicted"].as_object().unwrap() {
                let want = e["stderr_after"].as_f64().unwrap();
                let got = after.params[name].stderr;
                eprintln!("{name}: stderr after {got:.4e}, predicted {want:.4e}");
                assert!(
                    (got / want - 1.0).abs() < 0.06,
                    "{name}: stderr after {got}, predicted {want}"
                );
            }
        } else {
            assert!(plan["oil_temp_c"].is_null());
            assert!(remarks.contains("c_eta fitted per trace"), "{remarks}");
            let f_c = now["f_c"]["relative_stderr"].as_f64().unwrap();
            assert!(f_c > 0.002, "f_c {f_c}");
            let refused_plan = |extra: &[&str], want: &[&str]| {
                let mut a = vec!["plan", "--fit", s(&fit_path), "--out", "n.toml"];
                a.extend_from_slice(extra);
                refused(&run_in(dir, &a, 120), want, &dir.join("n.toml"));
            };
            refused_plan(&["--oil-temp", "20"], &["--oil-temp 20", "does not follow"]);
            refused_plan(
                &["--target", "c_eta"],
                &["--target c_eta", "fitted per trace"],
            );
        }
    }
}
