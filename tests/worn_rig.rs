//! A worn, warm rig (datasets_worn/E, its card datasets_worn/README.md): 3 % spool
//! overlap, a supply drooping 0.25 bar at choked flow, a leaky lock, and oil that warms
//! from 24 to 32 °C over six runs, so that c_eta falls by 5.4 % (docs/effects.md,
//! "Per-trace parameters" and "Oil temperature").
//!
//! On rig E (each run's oil temperature in its header) and on the same runs without a
//! temperature record, `fit --select` over the extended table explains the traces
//! (residual variance at most 1.1), holds every true parameter and every run's true c_eta
//! inside its ci95, and `design --robust --hold 1` from that fit stops within ±tol on the
//! rig and on five copies of it (the coldest and the warmest run, a leak 20 % up and down,
//! warm oil with the larger leak) and still holds there 1 s later. Plus the bad inputs of
//! `--per-trace`, of the thermal coefficients and of an oil temperature.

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

/// Rig E's truth (datasets_worn/E.toml).
fn truth() -> pneuhyd::params::Rig {
    pneuhyd::params::Rig::from_toml_file(&root().join("datasets_worn/E.toml")).unwrap()
}

/// The true c_eta of a run at `t` °C.
fn c_eta_at(t: f64) -> f64 {
    pneuhyd::thermal::at_oil_temp(&truth(), t).c_eta
}

/// Every `cargo run --release -- synth` line of datasets_worn/regenerate.sh, run in this
/// process into `dir` (the `--out` file name kept), gives the committed trace byte for
/// byte.
#[test]
fn the_worn_dataset_regenerates_byte_for_byte() {
    let script = std::fs::read_to_string(root().join("datasets_worn/regenerate.sh")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut n = 0;
    for line in script.lines() {
        let Some(rest) = line.trim().strip_prefix("cargo run --release -- ") else {
            continue;
        };
        let mut args: Vec<String> = rest.split_whitespace().map(String::from).collect();
        for a in args.iter_mut() {
            if a.ends_with(".toml") {
                *a = s(&root().join(&*a)).to_string();
            }
        }
        let i = args.iter().position(|a| a == "--out").unwrap() + 1;
        let committed = root().join(&args[i]);
        let out = dir.path().join(committed.file_name().unwrap());
        args[i] = s(&out).to_string();
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_eq!(run(&argv), 0, "{line}");
        assert!(
            std::fs::read(&out).unwrap() == std::fs::read(&committed).unwrap(),
            "{} differs from what\n{line}\nwrites",
            committed.display()
        );
        n += 1;
    }
    assert_eq!(n, RUNS.len());
}

/// The six runs of rig E in `dir`, with their `# oil_temp_c` line (`temperatures`) or
/// without it (the same samples: a rig whose logger records no temperature).
fn traces(dir: &Path, temperatures: bool) -> Vec<PathBuf> {
    RUNS.iter()
        .map(|(name, _)| {
            let text = std::fs::read_to_string(root().join(format!("datasets_worn/E/{name}.csv")))
                .unwrap();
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
    let per = &out.per_trace["c_eta"];
    assert_eq!(per.kind, if temperatures { "thermal" } else { "per-trace" });
    let mut mean = 0.0;
    for (v, (name, t)) in per.traces.iter().zip(RUNS) {
        assert!(v.source.ends_with(&format!("{name}.csv")));
        assert_eq!(v.oil_temp_c, temperatures.then_some(t));
        let c = c_eta_at(t);
        mean += c / RUNS.len() as f64;
        assert!(
            v.ci95[0] <= c && c <= v.ci95[1],
            "{name}: c_eta {:?} misses {c}",
            v.ci95
        );
    }
    assert!(per.mean_ci95[0] <= mean && mean <= per.mean_ci95[1]);
    assert!(per.homogeneity > per.homogeneity_crit_1pct);
    if !temperatures {
        let p = &out.params["c_eta"];
        assert_eq!((p.value, p.ci95), (per.mean, per.mean_ci95));
    }

    // The design, at the runs' mean with their spread as an allowance.
    let design = d.join("d.toml");
    let report = d.join("d.json");
    let args = [
        "design",
        "--robust",
        s(&fit),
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
        "--hold",
        "1",
        "--out",
        s(&design),
        "--report",
        s(&report),
    ];
    assert_eq!(run(&args), 0);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let drift = json["uncertainty"]["drift"].to_string();
    assert!(
        drift.contains("c_eta") && drift.contains("g_leak"),
        "{drift}"
    );
    let rig = root().join("datasets_worn/E.toml");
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
}

#[test]
fn rig_e_with_its_oil_temperatures_is_explained_by_the_thermal_law_and_its_design_holds() {
    accept(true);
}

#[test]
fn rig_e_without_a_temperature_record_is_explained_by_a_drift_and_its_design_holds() {
    accept(false);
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
    let e = |n: &str| root().join(format!("datasets_worn/E/{n}.csv"));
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
