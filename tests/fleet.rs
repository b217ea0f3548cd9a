//! Fleets as populations (`calibrate --population`, `synth --fleet`, docs/fleet.md).
//!
//! The estimator's statistics are checked on fleets simulated at the FIT.json level
//! (each rig's estimates drawn around its true values with its own covariance), where
//! hundreds of fleets cost a second; the whole chain (synth → calibrate → population)
//! on a small fleet end to end; the 40 × 4 figures of BENCHMARKS.md come from
//! `forty_rigs_end_to_end` (ignored here: run by `datasets_fleet/bench40.sh`).

use pneuhyd::population::{self, input::RigRecord, json::PopulationFile};
use pneuhyd::random::SplitMix64;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pneuhyd-fleet-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A FIT.json of a rig with these (value, stderr) and one correlation between the first
/// two parameters, on a real FIT.json's frame (so the reader sees every field a batch
/// writes).
fn fit_json(template: &Value, est: &[(&str, f64, f64)], rho01: f64) -> String {
    let mut v = template.clone();
    let mut params = serde_json::Map::new();
    for &(name, value, se) in est {
        let info = pneuhyd::params::Rig::info(name).unwrap();
        params.insert(
            name.into(),
            json!({"value": value, "stderr": se, "ci95": [value - 1.96 * se, value + 1.96 * se],
                   "unit": info.unit, "start": value, "log_space": info.log_scale,
                   "stderr_fitted": se, "bounds": [0.0, 1e30], "ci95_method": "linear"}),
        );
    }
    v["params"] = Value::Object(params);
    let names: Vec<&str> = est.iter().map(|e| e.0).collect();
    let p = names.len();
    let m: Vec<Vec<f64>> = (0..p)
        .map(|a| {
            (0..p)
                .map(|b| match (a, b) {
                    _ if a == b => 1.0,
                    (0, 1) | (1, 0) => rho01,
                    _ => 0.0,
                })
                .collect()
        })
        .collect();
    v["correlation"] = json!({"names": names, "matrix": m});
    v["status"] = json!("ok");
    v["converged"] = json!(true);
    serde_json::to_string(&v).unwrap()
}

fn template() -> Value {
    serde_json::from_str(&std::fs::read_to_string("fits/groups/A/FIT.json").unwrap()).unwrap()
}

/// The population of the acceptance fleets: (name, median, sd of ln), and each rig's
/// relative measurement error range.
const POP: [(&str, f64, f64); 4] = [
    ("c_eta", 300.0, 0.10),
    ("e_oil", 7e8, 0.20),
    ("v_h0", 4e-5, 0.05),
    ("air_fraction", 1e-3, 0.15),
];

/// One simulated fleet at the FIT.json level: 40 rigs, rigs 3, 17 and 29 planted
/// (air ×10, a leak, c_eta ×2); every rig fits g_leak too (≥ 0: a fit's bound).
fn simulated_fleet(seed: u64, tpl: &Value) -> Vec<RigRecord> {
    let mut g = SplitMix64(seed);
    (1..=40)
        .map(|k| {
            let mut est = vec![];
            // a rig's relative errors: from 0.2 % to 3 % of the value (a short or a
            // rich set of traces), e_oil and v_h0 correlated as in a real fit
            let rel = 0.002 + 0.028 * g.uniform();
            let (z1, z2) = (g.normal(), g.normal());
            let rho = 0.6;
            let e_oil_z = z1;
            let v_h0_z = rho * z1 + (1.0 - rho * rho).sqrt() * z2;
            for (name, median, sd) in POP {
                let mut truth = median * (sd * g.normal()).exp();
                if (k == 3 && name == "air_fraction") || (k == 29 && name == "c_eta") {
                    truth *= if name == "air_fraction" { 10.0 } else { 2.0 };
                }
                let z = match name {
                    "e_oil" => e_oil_z,
                    "v_h0" => v_h0_z,
                    _ => g.normal(),
                };
                est.push((name, truth * (1.0 + rel * z), truth * rel));
            }
            // order the correlated pair first
            est.swap(0, 1);
            est.swap(1, 2);
            let leak = if k == 17 { 2e-13 } else { 0.0 };
            let se = 1e-15;
            est.push(("g_leak", (leak + se * g.normal()).max(0.0), se));
            let text = fit_json(tpl, &est, rho);
            RigRecord {
                rig: format!("R{k:02}"),
                source: PathBuf::from(format!("R{k:02}/FIT.json")),
                fit: Ok(pneuhyd::fit::json::parse_fit_json(&text).unwrap()),
            }
        })
        .collect()
}

/// Over 60 simulated fleets of 40 rigs: each population mean inside its ci95 at about
/// its rate, each spread within 25 % of the truth in nearly every fleet (the sampling
/// error of a spread from 37 rigs is 12 %: 25 % is 2.1 of it), all three planted rigs
/// flagged in every fleet, at most one false flag in every fleet.
#[test]
fn estimator_statistics_on_simulated_fleets() {
    let tpl = template();
    let fleets = 60;
    let mut covered = BTreeMap::new();
    let mut sd_ok = BTreeMap::new();
    let mut sd_err: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    let mut sd_covered = BTreeMap::new();
    let mut false_flags = 0;
    let mut worst_false = 0;
    let mut missed = 0;
    for seed in 0..fleets {
        let recs = simulated_fleet(1000 + seed, &tpl);
        let p = population::estimate(&recs).unwrap();
        assert_eq!(p.method.covariance, "full");
        let all3 = ["R03", "R17", "R29"]
            .iter()
            .all(|w| p.outliers.iter().any(|o| o == w));
        if !all3 {
            // the sample spread of ln c_eta over the rigs of the population: a fleet
            // whose own draws spread wider hides a ×2 rig drawn low
            let ln: Vec<f64> = p
                .rigs
                .iter()
                .filter(|(r, _)| !["R03", "R17", "R29"].contains(&r.as_str()))
                .map(|(_, r)| r.params["c_eta"].own.ln())
                .collect();
            let m = ln.iter().sum::<f64>() / ln.len() as f64;
            let s =
                (ln.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (ln.len() - 1) as f64).sqrt();
            eprintln!(
                "fleet {seed}: flagged {:?}; R29's c_eta {} against the median {}, the others' sample sd of ln c_eta {s:.3}",
                p.outliers, p.rigs["R29"].params["c_eta"].own, p.params["c_eta"].mean
            );
            missed += 1;
            continue;
        }
        let named = |rig: &str| p.rigs[rig].outlier.parameters[0].name.clone();
        assert_eq!(named("R03"), "air_fraction");
        assert_eq!(named("R17"), "g_leak");
        assert_eq!(named("R29"), "c_eta");
        let f = p.outliers.len() - 3;
        false_flags += f;
        worst_false = worst_false.max(f);
        for (name, median, sd) in POP {
            let q = &p.params[name];
            // a parameter the population models normal has the log-normal's mean and
            // sd for its truth (none here: every rig has air above zero, so air_fraction
            // is log-normal too)
            let (t_mean, t_sd) = if q.log_space {
                (median, sd)
            } else {
                let m = median * (0.5 * sd * sd).exp();
                (m, m * ((sd * sd).exp() - 1.0).sqrt())
            };
            if q.mean_ci95[0] <= t_mean && t_mean <= q.mean_ci95[1] {
                *covered.entry(name).or_insert(0) += 1;
            }
            if (q.sd / t_sd - 1.0).abs() <= 0.25 {
                *sd_ok.entry(name).or_insert(0) += 1;
            }
            sd_err.entry(name).or_default().push(q.sd / t_sd - 1.0);
            if q.sd_ci95[0] <= t_sd && t_sd <= q.sd_ci95[1] {
                *sd_covered.entry(name).or_insert(0) += 1;
            }
            assert!(
                q.sd_ci95[0] <= q.sd && q.sd <= q.sd_ci95[1],
                "{name}: {} {:?}",
                q.sd,
                q.sd_ci95
            );
        }
    }
    eprintln!("mean ci95 coverage {covered:?}, sd within 25 % {sd_ok:?}, sd_ci95 coverage {sd_covered:?} of {fleets} fleets; {false_flags} false flags, at most {worst_false} in a fleet");
    for (name, e) in &mut sd_err {
        e.sort_by(f64::total_cmp);
        let n = e.len();
        let mean = e.iter().sum::<f64>() / n as f64;
        let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        eprintln!(
            "{name}: relative sd error median {:+.3}, mean {mean:+.3} ± {:.3} (se), worst {:+.3} / {:+.3}",
            e[n / 2],
            sd / (n as f64).sqrt(),
            e[0],
            e[n - 1]
        );
        // the spread is unbiased: its mean relative error within 3 standard errors of
        // zero (and of the slight downward bias every sd estimate has, E s < σ: 1/(4n),
        // under 1 % here)
        assert!(
            mean.abs() < 3.0 * sd / (n as f64).sqrt() + 0.01,
            "{name}: sd biased by {mean:+.3}"
        );
    }
    assert!(worst_false <= 1, "{worst_false} false flags in one fleet");
    // a ×2 rig drawn 2.5 spreads low is 4.4 spreads off: near the threshold
    assert!(
        missed <= 3,
        "{missed} of {fleets} fleets with a planted rig not flagged"
    );
    for (name, _, _) in POP {
        // 95 % of 60 is 57 ± 1.7 (binomial): 52 is 3 below
        assert!(
            covered[name] >= 52,
            "{name}: mean covered in {} of {fleets}",
            covered[name]
        );
        // the spread's likelihood interval at its rate (the same binomial slack)
        assert!(
            sd_covered[name] >= 52,
            "{name}: sd covered in {} of {fleets}",
            sd_covered[name]
        );
        // 25 % is 2.1 sampling errors of a spread from 37 rigs: 90 % of fleets
        assert!(
            sd_ok[name] >= 54,
            "{name}: sd within 25 % in {} of {fleets}",
            sd_ok[name]
        );
    }
}

/// A rig with poor data borrows from the fleet: its shrunk value lies inside the
/// population (within 3 of its spreads of the centre; not exactly at the centre, since
/// the rig's other parameters and the population's correlations still speak), its
/// interval is far narrower than its own, and its shrinkage says so; a rig with rich
/// data keeps its own.
#[test]
fn a_rig_with_poor_data_shrinks_towards_the_fleet() {
    let tpl = template();
    let mut recs = simulated_fleet(77, &tpl);
    // rig 5's c_eta known to ±50 %, rig 6's to ±0.01 %
    for (k, rel) in [(4usize, 0.5), (5, 1e-4)] {
        let f = recs[k].fit.as_mut().unwrap();
        let pe = f.params.get_mut("c_eta").unwrap();
        pe.stderr = pe.value * rel;
    }
    let p = population::estimate(&recs).unwrap();
    let median = p.params["c_eta"].mean;
    let poor = &p.rigs["R05"].params["c_eta"];
    let rich = &p.rigs["R06"].params["c_eta"];
    assert!(
        poor.shrinkage > 0.9 && rich.shrinkage < 0.01,
        "{} {}",
        poor.shrinkage,
        rich.shrinkage
    );
    let sd = p.params["c_eta"].sd;
    assert!(
        (poor.shrunk.ln() - median.ln()).abs() < 3.0 * sd,
        "{} {median}",
        poor.shrunk
    );
    // its interval: about the population's (±1.96 sd), not its own ±98 %
    let width = (poor.shrunk_ci95[1] / poor.shrunk_ci95[0]).ln();
    assert!(width < 4.2 * sd && width < 0.5, "{width}");
    assert!((rich.shrunk / rich.own - 1.0).abs() < 1e-3);
}

/// Bad input: one usable rig, failed fits, mismatched parameter sets: one line each,
/// nothing lost (every rig named in population.json or in the error).
#[test]
fn bad_fleets_get_one_line_and_lose_nothing() {
    let tpl = template();
    let mut recs = simulated_fleet(5, &tpl);
    // one rig: an error naming it
    let e = population::estimate(&recs[..1]).unwrap_err().to_string();
    assert!(e.contains("only one rig (R01)") && !e.contains('\n'), "{e}");
    // a failed rig and one without air_fraction
    recs[1].fit = Err("no FIT.json (its fit failed: see summary.csv)".into());
    recs[2].fit.as_mut().unwrap().params.remove("air_fraction");
    let p = population::estimate(&recs).unwrap();
    assert_eq!(p.excluded.len(), 1);
    assert_eq!(p.excluded[0].rig, "R02");
    assert_eq!(p.rigs.len() + p.excluded.len(), 40);
    assert!(!p.rigs["R03"].params.contains_key("air_fraction"));
    let with_air = p
        .rigs
        .values()
        .filter(|r| r.params.contains_key("air_fraction") && !r.outlier.flag)
        .count();
    assert_eq!(p.params["air_fraction"].n_rigs, with_air);
    assert!(
        p.notes
            .iter()
            .any(|n| n.contains("air_fraction is fitted on 38 of 39 rigs") && n.contains("R03")),
        "{:?}",
        p.notes
    );
    // rigs fitted with disjoint --free lists: nothing in common
    let mut a = simulated_fleet(6, &tpl);
    for (i, r) in a.iter_mut().enumerate() {
        let f = r.fit.as_mut().unwrap();
        let keep = if i % 2 == 0 {
            ["c_eta", "g_leak"]
        } else {
            ["e_oil", "v_h0"]
        };
        f.params.retain(|k, _| keep.contains(&k.as_str()));
    }
    let p = population::estimate(&a).unwrap();
    assert!(p.params.contains_key("c_eta") && p.params.contains_key("e_oil"));
    assert!(p
        .notes
        .iter()
        .any(|n| n.contains("c_eta is fitted on 20 of 40")));
}

/// Writes a calibrated-looking OUTDIR of `n` rigs from the simulated fleets.
fn write_outdir(dir: &Path, n: usize, tpl: &Value) {
    let mut k = 0;
    let mut seed = 0;
    while k < n {
        for r in simulated_fleet(9000 + seed, tpl) {
            if k == n {
                break;
            }
            let g = dir.join("groups").join(format!("G{k:05}"));
            std::fs::create_dir_all(&g).unwrap();
            let f = r.fit.unwrap();
            std::fs::write(
                g.join("FIT.json"),
                pneuhyd::fit::to_json_string(&f).unwrap(),
            )
            .unwrap();
            k += 1;
        }
        seed += 1;
    }
}

/// Scale: the population step reads 1000 FIT.json (of a real fit's size) and fits them
/// in seconds (≤ 5 s on an idle 2-core machine, BENCHMARKS.md; 20 s here, where the
/// test binary shares the cores); `--population-from` over two shard OUTDIRs gives the
/// same population.json as over one OUTDIR holding both.
#[test]
fn a_thousand_fit_files_and_shards() {
    let tpl = template();
    let base = tmp("thousand");
    let one = base.join("one");
    write_outdir(&one, 1000, &tpl);
    let t0 = std::time::Instant::now();
    let st = bin()
        .args(["calibrate", "--population-from"])
        .arg(&one)
        .arg("--out")
        .arg(base.join("pop1"))
        .status()
        .unwrap();
    let secs = t0.elapsed().as_secs_f64();
    assert_eq!(st.code(), Some(0));
    eprintln!("population of 1000 FIT.json: {secs:.2} s");
    assert!(secs < 20.0, "{secs} s");
    // shards: split the groups across two OUTDIRs
    let (s1, s2) = (base.join("s1/groups"), base.join("s2/groups"));
    std::fs::create_dir_all(&s1).unwrap();
    std::fs::create_dir_all(&s2).unwrap();
    for (i, e) in std::fs::read_dir(one.join("groups")).unwrap().enumerate() {
        let e = e.unwrap();
        let to = if i % 2 == 0 { &s1 } else { &s2 };
        std::fs::rename(e.path(), to.join(e.file_name())).unwrap();
    }
    let st = bin()
        .args(["calibrate", "--population-from"])
        .arg(base.join("s1"))
        .arg("--population-from")
        .arg(base.join("s2"))
        .arg("--out")
        .arg(base.join("pop2"))
        .status()
        .unwrap();
    assert_eq!(st.code(), Some(0));
    let a: PopulationFile = population::json::read(&base.join("pop1/population.json")).unwrap();
    let b: PopulationFile = population::json::read(&base.join("pop2/population.json")).unwrap();
    assert_eq!(a.params, b.params);
    assert_eq!(a.outliers, b.outliers);
    // the same rig in two OUTDIRs: one line, exit 2, nothing written
    let o = bin()
        .args(["calibrate", "--population-from"])
        .arg(base.join("s1"))
        .arg("--population-from")
        .arg(base.join("s1"))
        .arg("--out")
        .arg(base.join("pop3"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("is in both") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!base.join("pop3").exists());
    let _ = std::fs::remove_dir_all(&base);
}

fn fleet_cmd(out: &Path, n: usize, defects: &[&str], seed: u64, experiments: &[&str]) {
    let mut c = bin();
    c.args(["synth", "--fleet", &n.to_string()])
        .args([
            "--spread",
            "c_eta=0.1,e_oil=0.2,v_h0=0.05,air_fraction=0.15",
        ])
        .args(["--set", "air_fraction=1e-3", "--seed", &seed.to_string()]);
    for d in defects {
        c.args(["--defect", d]);
    }
    for e in experiments {
        c.arg("--experiment")
            .arg(format!("datasets/experiments/{e}.toml"));
    }
    let o = c.arg("--out").arg(out).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn calibrate_population(traces: &Path, out: &Path, extra: &[&str]) -> (i32, String) {
    let o = bin()
        .arg("calibrate")
        .arg(traces)
        .args([
            "--free",
            "c_eta,e_oil,v_h0,air_fraction,g_leak",
            "--set",
            "air_fraction=1e-3",
        ])
        .arg("--out")
        .arg(out)
        .arg("--population")
        .args(extra)
        .output()
        .unwrap();
    (
        o.status.code().unwrap(),
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr),
    )
}

/// End to end on a small fleet (10 rigs × 2 traces, three planted): synth, calibrate
/// with --population, the three flagged and named, `--fail-on outlier` exits 3; the
/// population step alone on the OUTDIR gives the same bytes. The damping defect is ×4
/// here: with two rigs flagged, a rig is checked against a spread estimated from 7
/// others (Student t with 6 degrees of freedom, Bonferroni over 5 parameters and 10
/// rigs), whose tails hide a ×2 or ×3 rig drawn low (the 40-rig fleets find ×2).
#[test]
fn small_fleet_end_to_end() {
    let base = tmp("e2e");
    let traces = base.join("traces");
    fleet_cmd(
        &traces,
        10,
        &["2:air_fraction*10", "5:g_leak=2e-13", "8:c_eta*4"],
        21,
        &["speed_u060", "valve_switch"],
    );
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(traces.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["outliers"], json!(["R02", "R05", "R08"]));
    let out = base.join("out");
    let (code, text) = calibrate_population(&traces, &out, &["--fail-on", "outlier"]);
    assert_eq!(code, 3, "{text}");
    let p = population::json::read(&out.join("population.json")).unwrap();
    assert_eq!(p.outliers, vec!["R02", "R05", "R08"], "{text}");
    assert_eq!(p.rigs["R02"].outlier.parameters[0].name, "air_fraction");
    assert_eq!(p.rigs["R05"].outlier.parameters[0].name, "g_leak");
    assert_eq!(p.rigs["R08"].outlier.parameters[0].name, "c_eta");
    assert!(
        text.contains("outlier R08") && text.contains("c_eta ×"),
        "{text}"
    );
    // the fleet page: one panel per population parameter, one row per flagged rig
    let page = std::fs::read_to_string(out.join("fleet.html")).unwrap();
    assert_eq!(page.matches("<svg").count(), p.params.len());
    assert_eq!(page.matches("<tr class=\"odd\">").count(), 3);
    // and the batch's report links to it, once, under its title
    let report = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert_eq!(report.matches("<a href=\"fleet.html\">").count(), 1);
    // the population step alone on the calibrated OUTDIR: the same bytes, exit 3 again
    let again = base.join("again");
    let o = bin()
        .args(["calibrate", "--population-from"])
        .arg(&out)
        .args(["--fail-on", "outlier", "--out"])
        .arg(&again)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3));
    assert_eq!(
        std::fs::read(out.join("population.json")).unwrap(),
        std::fs::read(again.join("population.json")).unwrap()
    );
    // one law for the fleet, checked on 10 drawn rigs beside the centre rig's own law
    let o = bin()
        .args(["design", "--fleet"])
        .arg(out.join("population.json"))
        .args([
            "--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5", "--t-c", "0.03",
        ])
        .args(["--horizon", "3", "--monte-carlo", "10", "--out"])
        .arg(base.join("law.toml"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        said.contains("fleet: this law stops") && said.contains("centre rig alone"),
        "{said}"
    );
    // a file that is not a population: one line, exit 2, nothing written
    let o = bin()
        .args(["design", "--fleet"])
        .arg(traces.join("truth.json"))
        .args([
            "--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5", "--t-c", "0.03",
        ])
        .args(["--horizon", "3", "--out"])
        .arg(base.join("law2.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("not a population.json") && err.lines().count() == 1,
        "{err}"
    );
    assert!(!base.join("law2.toml").exists());
    let _ = std::fs::remove_dir_all(&base);
}

/// The spreads of a fleet that also spreads what moves a stop behind a position
/// trigger: the spool lag and the sensor delay (20 % each, around 4 ms and 2 ms).
const STOP_SPREAD: &str =
    "c_eta=0.1,e_oil=0.2,v_h0=0.05,air_fraction=0.15,spool_tau=0.2,sensor_delay=0.2";
const STOP_BASE: [&str; 6] = [
    "--set",
    "air_fraction=1e-3",
    "--set",
    "spool_tau=4e-3",
    "--set",
    "sensor_delay=2e-3",
];

/// The count `K` of "stops K of N" after `after` in a line of `design`'s output.
fn stops(text: &str, after: &str) -> (usize, usize) {
    let line = text
        .lines()
        .find(|l| l.contains(after))
        .unwrap_or_else(|| panic!("{text}"));
    let rest = &line[line.find(after).unwrap() + after.len()..];
    let w: Vec<&str> = rest.split_whitespace().collect();
    (w[0].parse().unwrap(), w[2].parse().unwrap())
}

/// One law for the fleet, checked on fresh rigs of the *true* population: a fleet of 12
/// rigs × 2 traces that spreads the spool lag and the sensor delay as well as c_eta,
/// e_oil, v_h0 and the air content is calibrated (every spread parameter fitted, every
/// one of them log-normal in the population: all rigs have them above zero); `design
/// --fleet --check-rigs` runs its law on 40 fresh rigs that `synth` draws from the
/// spreads the fleet was drawn with (a 41st, with a planted defect, is left out). The
/// fleet law stops at least 38 of 40 (95 %) within ±tol; the law designed for the centre
/// rig alone, which ignores the spread of the spool lag and delay that move its stop,
/// stops fewer, with a larger median stop error. The full 40 × 4 fleet against 200 fresh
/// rigs is `datasets_fleet/fleet_law.sh` (BENCHMARKS.md). Also: `synth --fleet` into a
/// directory of a bigger fleet refuses and deletes nothing.
#[test]
fn the_fleet_law_on_fresh_rigs_of_the_true_population() {
    let base = tmp("law");
    let traces = base.join("traces");
    let o = bin()
        .args([
            "synth",
            "--fleet",
            "12",
            "--seed",
            "7",
            "--spread",
            STOP_SPREAD,
        ])
        .args(STOP_BASE)
        .args(["--experiment", "datasets/experiments/speed_u060.toml"])
        .args([
            "--experiment",
            "datasets/experiments/position_1.toml",
            "--out",
        ])
        .arg(&traces)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // the same directory for a smaller fleet: one line, exit 2, nothing deleted
    let o = bin()
        .args([
            "synth",
            "--fleet",
            "5",
            "--seed",
            "7",
            "--spread",
            "c_eta=0.1",
        ])
        .args([
            "--experiment",
            "datasets/experiments/speed_u060.toml",
            "--out",
        ])
        .arg(&traces)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.lines().count() == 1 && err.contains("would not rewrite"),
        "{err}"
    );
    assert!(traces.join("R12/position_1.csv").is_file());
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(traces.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth["rigs"].as_object().unwrap().len(), 12);
    // fresh rigs of the true population: the truth file alone (no experiment)
    let fresh = base.join("fresh");
    let o = bin()
        .args([
            "synth",
            "--fleet",
            "41",
            "--seed",
            "1007",
            "--spread",
            STOP_SPREAD,
        ])
        .args(STOP_BASE)
        .args(["--defect", "41:spool_tau*3", "--out"])
        .arg(&fresh)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read_dir(&fresh).unwrap().count(), 1);
    let out = base.join("out");
    let o = bin()
        .arg("calibrate")
        .arg(&traces)
        .args([
            "--free",
            "c_eta,e_oil,v_h0,air_fraction,spool_tau,sensor_delay",
        ])
        .args(STOP_BASE)
        .arg("--out")
        .arg(&out)
        .arg("--population")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p = population::json::read(&out.join("population.json")).unwrap();
    for name in ["air_fraction", "spool_tau", "sensor_delay", "c_eta"] {
        assert!(p.params[name].log_space, "{name}");
    }
    let o = bin()
        .args(["design", "--fleet"])
        .arg(out.join("population.json"))
        .args([
            "--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5", "--t-c", "0.03",
        ])
        .args(["--horizon", "3", "--check-rigs"])
        .arg(&fresh)
        .arg("--out")
        .arg(base.join("law.toml"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    eprintln!("{said}");
    // a file that is not a truth file: one line, exit 2, before any design, nothing written
    let o = bin()
        .args(["design", "--fleet"])
        .arg(out.join("population.json"))
        .args([
            "--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5", "--t-c", "0.03",
        ])
        .args(["--horizon", "3", "--check-rigs"])
        .arg(out.join("population.json"))
        .arg("--out")
        .arg(base.join("law2.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.lines().count() == 1 && err.contains("not a truth file of `synth --fleet`"),
        "{err}"
    );
    assert!(!base.join("law2.toml").exists());
    assert!(
        said.contains("(1 with a planted defect left out)"),
        "{said}"
    );
    let (fleet, n) = stops(&said, "  this law stops ");
    let (alone, n2) = stops(&said, "centre rig alone stops ");
    assert_eq!((n, n2), (40, 40));
    assert!(fleet >= 38, "{said}");
    assert!(alone < fleet, "{said}");
    let median = |who: &str| -> f64 {
        let l = said.lines().find(|l| l.contains(who)).unwrap();
        let r = &l[l.find("median ").unwrap() + 7..];
        r.split_whitespace().next().unwrap().parse().unwrap()
    };
    assert!(
        median("centre rig alone") > median("  this law stops"),
        "{said}"
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// The acceptance fleet: 40 rigs × 4 traces, spreads of 5–20 %, three planted rigs;
/// prints the figures BENCHMARKS.md quotes. About a minute of fitting: run by
/// `datasets_fleet/bench40.sh`, not by `cargo test`.
#[test]
#[ignore]
fn forty_rigs_end_to_end() {
    let seed: u64 = std::env::var("FLEET_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let base = tmp(&format!("forty-{seed}"));
    let traces = base.join("traces");
    fleet_cmd(
        &traces,
        40,
        &["3:air_fraction*10", "17:g_leak=2e-13", "29:c_eta*2"],
        seed,
        &["speed_u060", "position_1", "retract_u060", "valve_switch"],
    );
    let out = base.join("out");
    let t0 = std::time::Instant::now();
    let (code, text) = calibrate_population(&traces, &out, &[]);
    let secs = t0.elapsed().as_secs_f64();
    // 3: a rig's own fit is a mismatch (the per-rig fit's verdict, not the population's)
    assert!(code == 0 || code == 3, "{text}");
    if let Some(line) = text.lines().find(|l| l.contains(" traces in 40 groups")) {
        println!("batch: {line}");
    }
    let p = population::json::read(&out.join("population.json")).unwrap();
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(traces.join("truth.json")).unwrap()).unwrap();
    println!("seed {seed}: calibrate --population of 40 x 4 in {secs:.1} s");
    let mut ok = true;
    for (name, _, _) in POP {
        let q = &p.params[name];
        let t = &truth["population"][name];
        // the truth in the population's coordinates (normal: the log-normal's mean and sd)
        let (tm, ts) = if q.log_space {
            (t["median"].as_f64().unwrap(), t["sd_log"].as_f64().unwrap())
        } else {
            (
                t["mean_linear"].as_f64().unwrap(),
                t["sd_linear"].as_f64().unwrap(),
            )
        };
        let inside = q.mean_ci95[0] <= tm && tm <= q.mean_ci95[1];
        let sd_err = q.sd / ts - 1.0;
        ok &= inside && sd_err.abs() <= 0.25;
        println!(
            "{name}: mean {:.4e} [{:.4e}, {:.4e}] truth {tm:.4e} inside {inside}; sd {:.3e} [{:.3e}, {:.3e}] truth {ts:.3e} ({:+.1} %) {}",
            q.mean, q.mean_ci95[0], q.mean_ci95[1], q.sd, q.sd_ci95[0], q.sd_ci95[1], 100.0 * sd_err,
            if q.log_space { "log-normal" } else { "normal" }
        );
    }
    let planted = ["R03", "R17", "R29"];
    let false_flags: Vec<&String> = p
        .outliers
        .iter()
        .filter(|o| !planted.contains(&o.as_str()))
        .collect();
    println!("flagged {:?}; false flags {false_flags:?}", p.outliers);
    for o in &p.outliers {
        println!(
            "  {o}: {}",
            p.rigs[o]
                .outlier
                .parameters
                .iter()
                .map(|x| x.text.clone())
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    assert!(planted.iter().all(|r| p.outliers.iter().any(|o| o == r)));
    assert!(false_flags.len() <= 1);
    assert!(ok, "a mean outside its ci95 or an sd off by more than 25 %");
    let _ = std::fs::remove_dir_all(&base);
}
