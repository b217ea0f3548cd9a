//! `plan --robust` and `plan --after` end to end (docs/plan.md, "Robust planning" and
//! "The loop"), on `synth` rigs whose four settled-start runs leave the dead volume
//! `v_p0` undetermined and today's estimate of it 5–64× off the truth:
//!
//! * the robust plan keeps ≥ 80 % of the c-efficiency (the target's variance at the true
//!   parameters) of the plan an oracle that knows the truth makes there, and no less than
//!   the nominal plan where the estimate is 10× off or more (both are printed);
//! * the refit with the planned run, one noise seed, achieves a `v_p0` stderr inside
//!   PLAN.json's `stderr_after_range`, a range at most 4× wide (the other parameters'
//!   within 1.5× of theirs);
//! * where today's estimate is sound (within 2 stderr of the truth, by a covariance that
//!   means something), the nominal `stderr_after` is within 1.5× of what the refit
//!   achieves;
//! * stdout says it cannot promise a number exactly when the range spans more than 3×;
//! * the shared-weight relaxation's optimum bounds the rounded plan's criterion;
//! * the loop (`plan --after`) reaches a target stderr in at most one run more than the
//!   oracle needs.

use pneuhyd::experiment::Experiment;
use pneuhyd::fit::read_fit_json;
use pneuhyd::plan::criterion::Criterion;
use pneuhyd::plan::information::{experiment_information, Context, Precision};
use pneuhyd::plan::library::Limits;
use pneuhyd::plan::robust::sample_context;
use pneuhyd::plan::{self, PlanRequest};
use pneuhyd::trace::{read_trace, ReadOptions, Trace};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

const FREE: [&str; 4] = ["c_eta", "v_h0", "v_p0", "e_oil"];
const SETTLED: [&str; 4] = ["speed_u030", "speed_u060", "position_1", "retract_u060"];
/// Samples of the tests' robust plans (the low end of the useful 32–64).
const SAMPLES: &str = "32";

/// A synth rig: its rig file, overrides, the truth of the four free parameters, the
/// overrides the fit needs for what is not free, the noise seed of its settled runs.
struct SynthRig {
    name: &'static str,
    rig: &'static str,
    set: &'static [&'static str],
    truth: [f64; 4],
    fit_set: &'static [&'static str],
    seed: u64,
}

const RIGS: [SynthRig; 3] = [
    SynthRig {
        name: "A",
        rig: "datasets/rigs/A.toml",
        set: &[],
        truth: [260.0, 3.5e-5, 2.2e-5, 8e8],
        fit_set: &[],
        seed: 2,
    },
    SynthRig {
        name: "B",
        rig: "datasets/rigs/B.toml",
        set: &[],
        truth: [220.0, 4.5e-5, 1.8e-5, 6.5e8],
        fit_set: &["--set", "f_c=25"],
        seed: 1,
    },
    SynthRig {
        name: "A, v_p0 = 7e-6",
        rig: "datasets/rigs/A.toml",
        set: &["--set", "v_p0=7e-6"],
        truth: [260.0, 3.5e-5, 7e-6, 8e8],
        fit_set: &[],
        seed: 1,
    },
];

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run_ok(cmd: &mut Command) -> String {
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn synth(r: &SynthRig, exp: &Path, seed: u64, out: &Path) {
    run_ok(
        bin()
            .args(["synth", "--rig"])
            .arg(root().join(r.rig))
            .args(r.set)
            .arg("--experiment")
            .arg(exp)
            .args(["--seed", &seed.to_string(), "--out"])
            .arg(out),
    );
}

/// The rig's four settled-start runs.
fn settled(r: &SynthRig, dir: &Path) -> Vec<PathBuf> {
    SETTLED
        .iter()
        .map(|e| {
            let out = dir.join(format!("{e}.csv"));
            let exp = root().join(format!("datasets/experiments/{e}.toml"));
            synth(r, &exp, r.seed * 100 + e.len() as u64, &out);
            out
        })
        .collect()
}

fn fit(r: &SynthRig, traces: &[PathBuf], out: &Path) -> Value {
    run_ok(
        bin()
            .arg("fit")
            .args(traces)
            .args(["--free", &FREE.join(",")])
            .args(r.fit_set)
            .arg("--out")
            .arg(out),
    );
    read_json(out)
}

/// `plan --robust` for v_p0; returns PLAN.json and stdout.
fn plan_robust(
    r: &SynthRig,
    fit: &Path,
    traces: &[PathBuf],
    extra: &[&str],
    out: &Path,
) -> (Value, String) {
    let report = out.with_extension("json");
    let stdout = run_ok(
        bin()
            .args(["plan", "--fit"])
            .arg(fit)
            .arg("--traces")
            .args(traces)
            .args(["--target", "v_p0", "--robust", "--samples", SAMPLES])
            .args(r.fit_set)
            .args(extra)
            .arg("--out")
            .arg(out)
            .arg("--report")
            .arg(&report),
    );
    (read_json(&report), stdout)
}

fn read_traces(paths: &[PathBuf]) -> Vec<Trace> {
    paths
        .iter()
        .map(|p| read_trace(p, &ReadOptions::default()).unwrap())
        .collect()
}

fn limits() -> Limits {
    Limits {
        t_c: 0.03,
        p_min: pneuhyd::design::problem::DEFAULT_P_MIN,
        p_max: pneuhyd::design::problem::DEFAULT_P_MAX,
        t_end: 2.0,
        rate_hz: 1000.0,
    }
}

fn request(runs: usize) -> PlanRequest {
    PlanRequest {
        targets: Some(vec!["v_p0".into()]),
        criterion: Criterion::A,
        runs,
        limits: limits(),
        refine_budget: 24,
    }
}

/// The fitted context and the one at the truth.
fn contexts(r: &SynthRig, fit_path: &Path) -> (pneuhyd::fit::FitOutcome, Context, Context) {
    let f = read_fit_json(fit_path).unwrap();
    let mut base = pneuhyd::params::Rig::reference();
    if r.name == "B" {
        base.set("f_c", 25.0).unwrap();
    }
    let ctx = plan::context_from_fit(&f, &base, &[]).unwrap();
    let names: Vec<&str> = ctx.free.iter().map(String::as_str).collect();
    assert_eq!(names, FREE);
    let truth = sample_context(&ctx, &r.truth).unwrap();
    (f, ctx, truth)
}

/// The variance of v_p0 (natural units²) at the truth after today's traces and `exps`.
fn variance_at_truth(
    f: &pneuhyd::fit::FitOutcome,
    truth: &Context,
    traces: &[Trace],
    exps: &[Experiment],
) -> f64 {
    let (mut m, _) = plan::information_now(f, truth, traces).unwrap();
    let scale = plan::misfit_scale(f);
    for e in exps {
        m += experiment_information(truth, e, Precision::Final).unwrap() / scale;
    }
    let v = Criterion::A.value(&m, &[2]);
    v * truth.refs[2] * truth.refs[2]
}

/// What one rig's robust plan promised and what it achieved (one noise seed).
struct Assessed {
    /// Today's estimate of v_p0 over the truth (or its inverse), ≥ 1.
    off: f64,
    /// c-efficiency at the truth against the oracle's plan, robust and nominal.
    eff_robust: f64,
    eff_nominal: f64,
    /// PLAN.json's v_p0 `stderr_after_range` and the refit's v_p0 stderr.
    range: (f64, f64),
    achieved: f64,
    /// PLAN.json's nominal v_p0 `stderr_after`.
    nominal_after: f64,
    /// Deviations from what the plan promised, in words.
    failed: Vec<String>,
}

/// Rig `r`'s settled runs with noise seed `seed` (the rig's own: `r.seed`), fitted; the
/// robust plan for v_p0; the planned run synthesised on the true rig with seed
/// `next_seed` and refitted; the efficiencies at the truth. `None` where the seed's fit
/// does not meet the premise (an estimate 3–100x off).
fn assess(r: &SynthRig, seed: u64, next_seed: u64) -> Option<Assessed> {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let r = &SynthRig { seed, ..*r };
    let traces = settled(r, d);
    let fit_path = d.join("fit.json");
    let f = fit(r, &traces, &fit_path);
    let est = f["params"]["v_p0"]["value"].as_f64().unwrap();
    let off = (est / r.truth[2]).max(r.truth[2] / est);
    if !(3.0..=100.0).contains(&off) {
        return None;
    }
    let mut failed = vec![];
    let next = d.join("NEXT.toml");
    let (p, stdout) = plan_robust(r, &fit_path, &traces, &[], &next);
    // The relaxation: whole runs are a feasible point of the shared-weight program,
    // so its optimum is no larger than the rounded plan's aggregate criterion (up to
    // the interior-point method's tolerance).
    let rb = &p["robust"];
    let relaxed = rb["criterion_relaxed"].as_f64().unwrap();
    let rounded = rb["criterion_rounded"].as_f64().unwrap();
    if relaxed > rounded * (1.0 + 1e-4) {
        failed.push(format!(
            "rig {}: relaxed {relaxed} above rounded {rounded}",
            r.name
        ));
    }
    assert!(rounded < rb["criterion_now"].as_f64().unwrap());
    assert_eq!(rb["parameters"]["v_p0"]["from"], "profile", "{rb}");
    assert_eq!(rb["parameters"]["e_oil"]["from"], "covariance", "{rb}");
    let pred = &p["runs"][0]["predicted"];
    let range = pred["v_p0"]["stderr_after_range"].as_array().unwrap();
    let (lo, hi) = (range[0].as_f64().unwrap(), range[1].as_f64().unwrap());
    if hi / lo > 4.0 {
        failed.push(format!("rig {}: range [{lo}, {hi}] wider than 4x", r.name));
    }
    // The plain-words line appears exactly when the range spans more than 3x.
    assert_eq!(
        stdout.contains("well enough to promise a number: run 1 first"),
        hi / lo > 3.0,
        "rig {}: {stdout}",
        r.name
    );
    // The refit with the planned run on the true rig.
    let ran = d.join("next.csv");
    synth(r, &next, next_seed, &ran);
    let mut five = traces.clone();
    five.push(ran);
    let f5 = fit(r, &five, &d.join("fit5.json"));
    let achieved = f5["params"]["v_p0"]["stderr"].as_f64().unwrap();
    if !(lo <= achieved && achieved <= hi) {
        failed.push(format!(
            "rig {}: achieved v_p0 stderr {achieved} outside [{lo}, {hi}]",
            r.name
        ));
    }
    // The other parameters, sampled from their covariance: the refit's stderr within
    // 1.5x of the range over the samples (their predictions lean on v_p0 too, which
    // is why a nominal figure can miss: see the sound rig below).
    for name in FREE {
        if rb["parameters"][name]["from"] != "covariance" {
            continue;
        }
        let range = pred[name]["stderr_after_range"].as_array().unwrap();
        let (a, b) = (range[0].as_f64().unwrap(), range[1].as_f64().unwrap());
        let got = f5["params"][name]["stderr"].as_f64().unwrap();
        if !(a / 1.5 <= got && got <= 1.5 * b) {
            failed.push(format!(
                "rig {}: {name}'s achieved stderr {got} vs range [{a}, {b}] (nominal {})",
                r.name, pred[name]["stderr_after"]
            ));
        }
    }
    // Efficiency at the truth against the oracle's plan, nominal beside.
    let (fo, ctx, truth) = contexts(r, &fit_path);
    let tr = read_traces(&traces);
    let oracle = plan::plan(&fo, truth.clone(), &tr, &request(1)).unwrap();
    let nominal = plan::plan(&fo, ctx, &tr, &request(1)).unwrap();
    let robust_exp = Experiment::from_file(&next).unwrap();
    let v_oracle = variance_at_truth(&fo, &truth, &tr, &[oracle.runs[0].experiment.clone()]);
    let v_robust = variance_at_truth(&fo, &truth, &tr, &[robust_exp]);
    let v_nominal = variance_at_truth(&fo, &truth, &tr, &[nominal.runs[0].experiment.clone()]);
    let (eff_robust, eff_nominal) = (v_oracle / v_robust, v_oracle / v_nominal);
    // At least 80 % of the oracle's efficiency, and no worse than the nominal plan where
    // the estimate is 10x off or more.
    if eff_robust < 0.8 || (off >= 10.0 && eff_robust < eff_nominal) {
        failed.push(format!(
            "rig {}: robust efficiency {eff_robust} (nominal {eff_nominal})",
            r.name
        ));
    }
    Some(Assessed {
        off,
        eff_robust,
        eff_nominal,
        range: (lo, hi),
        achieved,
        nominal_after: pred["v_p0"]["stderr_after"].as_f64().unwrap(),
        failed,
    })
}

fn describe(name: &str, a: &Assessed) -> String {
    let (lo, hi) = a.range;
    format!(
        "rig {name}: estimate {:.1}x off; efficiency robust {:.3}, nominal {:.3}; v_p0 \
         stderr range [{lo:.3e}, {hi:.3e}] ({:.2}x), achieved {:.3e}, nominal {:.3e}",
        a.off,
        a.eff_robust,
        a.eff_nominal,
        hi / lo,
        a.achieved,
        a.nominal_after
    )
}

#[test]
fn robust_plans_hold_their_promises_on_three_far_off_rigs() {
    let mut table = vec![];
    let mut failed: Vec<String> = vec![];
    for r in &RIGS {
        let a = assess(r, r.seed, 4242).unwrap_or_else(|| {
            panic!(
                "rig {}: the premise is an estimate 3-100x off the truth",
                r.name
            )
        });
        table.push(describe(r.name, &a));
        failed.extend(a.failed);
    }
    for line in &table {
        println!("{line}");
    }
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}

/// The same over six noise seeds of the settled runs and of the planned run (seeds whose
/// fit does not leave the estimate 3-100x off are skipped and counted): how often the
/// achieved stderr lies in the range, the range is at most 4x wide, the efficiency is at
/// least 0.8 and at least the nominal plan's (BENCHMARKS.md, "Robust planning"; measured:
/// 13, 13, 15 and 11 of 15). Slow (15-18 plans): `-- --ignored`.
#[test]
#[ignore]
fn robust_plans_over_noise_seeds() {
    let (mut total, mut held, mut narrow, mut efficient, mut beats) = (0, 0, 0, 0, 0);
    for r in &RIGS {
        for k in 0..6u64 {
            let seed = r.seed + 10 * (k + 1);
            match assess(r, seed, 4242 + k) {
                None => println!("rig {} seed {seed}: premise not met, skipped", r.name),
                Some(a) => {
                    total += 1;
                    let (lo, hi) = a.range;
                    held += usize::from(lo <= a.achieved && a.achieved <= hi);
                    narrow += usize::from(hi / lo <= 4.0);
                    efficient += usize::from(a.eff_robust >= 0.8);
                    beats += usize::from(a.eff_robust >= a.eff_nominal);
                    println!("seed {seed}: {}", describe(r.name, &a));
                    for f in &a.failed {
                        println!("    {f}");
                    }
                }
            }
        }
    }
    println!(
        "of {total}: achieved inside the range {held}, range within 4x {narrow}, efficiency \
         >= 0.8 {efficient}, robust >= nominal {beats}"
    );
    // The range is a prediction over today's uncertainty, not a certainty: it holds (and
    // is within 4x) on at least four (rig, seed) pairs in five; the efficiency floor
    // holds on all.
    assert!(total >= 12, "only {total} seeds meet the premise");
    assert!(5 * held >= 4 * total && 5 * narrow >= 4 * total);
    assert_eq!(efficient, total);
}

/// Where today's estimate is sound (every parameter's covariance meaningful and within 2
/// stderr of the truth: rig A with a valve-switch run beside the settled ones), the
/// nominal prediction of every parameter is within 1.5x of what the refit achieves.
#[test]
fn nominal_predictions_hold_where_the_estimate_is_sound() {
    let r = &RIGS[0];
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut traces = settled(r, d);
    let vs = d.join("valve_switch.csv");
    synth(
        r,
        &root().join("datasets/experiments/valve_switch.toml"),
        77,
        &vs,
    );
    traces.push(vs);
    let fit_path = d.join("fit.json");
    let f = fit(r, &traces, &fit_path);
    for (i, name) in FREE.iter().enumerate() {
        let e = &f["params"][name];
        let (v, se) = (e["value"].as_f64().unwrap(), e["stderr"].as_f64().unwrap());
        assert!(
            (v - r.truth[i]).abs() <= 2.0 * se && se < 0.5 * v.abs(),
            "the premise: {name} = {v} ± {se} is sound (truth {})",
            r.truth[i]
        );
    }
    let next = d.join("NEXT.toml");
    let report = d.join("PLAN.json");
    run_ok(
        bin()
            .args(["plan", "--fit"])
            .arg(&fit_path)
            .arg("--traces")
            .args(&traces)
            .args(["--criterion", "d", "--target", &FREE.join(","), "--out"])
            .arg(&next)
            .arg("--report")
            .arg(&report),
    );
    let p = read_json(&report);
    let ran = d.join("next.csv");
    synth(r, &next, 4343, &ran);
    traces.push(ran);
    let f5 = fit(r, &traces, &d.join("fit5.json"));
    for name in FREE {
        let nominal = p["runs"][0]["predicted"][name]["stderr_after"]
            .as_f64()
            .unwrap();
        let got = f5["params"][name]["stderr"].as_f64().unwrap();
        let ratio = nominal / got;
        assert!(
            (1.0 / 1.5..=1.5).contains(&ratio),
            "{name}: nominal prediction {nominal} vs achieved {got}"
        );
    }
}

/// The loop of docs/plan.md: plan, run (synth on the true rig), refit and plan again
/// (`--after`) until v_p0 is known to 1 %; an oracle planning at the truth needs `k`
/// runs for it (its predicted variance at the truth), the loop at most `k + 1`.
#[test]
fn the_loop_reaches_the_target_within_one_run_of_the_oracle() {
    let r = &RIGS[2];
    let target = 0.01 * r.truth[2];
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let traces = settled(r, d);
    let fit0 = d.join("fit0.json");
    fit(r, &traces, &fit0);
    // The oracle.
    let (fo, _, truth) = contexts(r, &fit0);
    let tr = read_traces(&traces);
    let mut oracle_runs = None;
    for k in 1..=3 {
        let o = plan::plan(&fo, truth.clone(), &tr, &request(k)).unwrap();
        let exps: Vec<Experiment> = o.runs.iter().map(|r| r.experiment.clone()).collect();
        if variance_at_truth(&fo, &truth, &tr, &exps).sqrt() <= target {
            oracle_runs = Some(k);
            break;
        }
    }
    let oracle_runs = oracle_runs.expect("the oracle reaches 1 % within 3 runs");
    // The loop.
    let mut fit_now = fit0;
    let mut done: Vec<PathBuf> = vec![];
    let next = d.join("NEXT-0.toml");
    plan_robust(r, &fit_now, &traces, &[], &next);
    let mut next = next;
    let mut reached = None;
    for k in 1..=oracle_runs + 1 {
        let ran = d.join(format!("run{k}.csv"));
        synth(r, &next, 5000 + k as u64, &ran);
        let refit = d.join(format!("fit{k}.json"));
        let mut today = traces.clone();
        today.extend(done.iter().cloned());
        let out = d.join(format!("NEXT-{k}.toml"));
        let (_, stdout) = plan_robust(
            r,
            &fit_now,
            &today,
            &[
                "--after",
                ran.to_str().unwrap(),
                "--fit-out",
                refit.to_str().unwrap(),
            ],
            &out,
        );
        assert!(
            stdout.contains("after: refitted with 1 new run(s)"),
            "{stdout}"
        );
        let f = read_json(&refit);
        let e = &f["params"]["v_p0"];
        let (v, se) = (e["value"].as_f64().unwrap(), e["stderr"].as_f64().unwrap());
        done.push(ran);
        if se <= target {
            assert!(
                (v - r.truth[2]).abs() <= 3.0 * se,
                "the loop's v_p0 {v} ± {se} misses the truth {}",
                r.truth[2]
            );
            reached = Some(k);
            break;
        }
        fit_now = refit;
        next = out;
    }
    let reached = reached
        .unwrap_or_else(|| panic!("the loop did not reach 1 % within {} runs", oracle_runs + 1));
    println!("loop: {reached} run(s) to v_p0 ±1 %, the oracle {oracle_runs}");
    assert!(reached <= oracle_runs + 1);
}

/// The robust plan's samples are evaluated at the simulator's default tolerance: on the
/// candidate that matters (the planned run) its criterion is within 1 % of the
/// screening tolerance's.
#[test]
fn sample_precision_moves_a_candidate_little() {
    let r = &RIGS[0];
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let traces = settled(r, d);
    let fit_path = d.join("fit.json");
    fit(r, &traces, &fit_path);
    let (fo, ctx, truth) = contexts(r, &fit_path);
    let tr = read_traces(&traces);
    let nominal = plan::plan(&fo, ctx, &tr, &request(1)).unwrap();
    let exp = &nominal.runs[0].experiment;
    for c in [&nominal.ctx, &truth] {
        let (m0, _) = plan::information_now_at(&fo, c, &tr, Precision::Screening).unwrap();
        let (m0s, _) = plan::information_now_at(&fo, c, &tr, Precision::Sample).unwrap();
        let a = experiment_information(c, exp, Precision::Screening).unwrap();
        let b = experiment_information(c, exp, Precision::Sample).unwrap();
        let va = Criterion::A.value(&(m0 + a), &[2]);
        let vb = Criterion::A.value(&(m0s + b), &[2]);
        assert!(
            (vb / va - 1.0).abs() < 0.01,
            "screening {va} vs sample {vb}"
        );
    }
}

#[test]
fn bad_robust_and_after_flags_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let fit = d.join("fit.json");
    std::fs::write(
        &fit,
        "{\"params\": {\"v_p0\": {\"value\": 2e-5, \"stderr\": 1e-4}}}",
    )
    .unwrap();
    let out = d.join("N.toml");
    for (args, says) in [
        (vec!["--robust", "--samples", "3"], "--samples 3"),
        (vec!["--robust", "sometimes"], "sometimes"),
        (vec!["--after", "x.csv"], "--after"),
        (vec!["--fit-out", "f.json"], "--fit-out"),
    ] {
        let o = bin()
            .args(["plan", "--fit"])
            .arg(&fit)
            .args(&args)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(!out.exists());
    }
}

/// The same fit gives the same robust plan, byte for byte, on one thread or two: the
/// samples are seeded and their evaluations collected in a fixed order.
#[test]
fn a_robust_plan_does_not_depend_on_the_thread_count() {
    let r = &RIGS[0];
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let traces = settled(r, d);
    let fit_path = d.join("fit.json");
    fit(r, &traces, &fit_path);
    let mut outs = vec![];
    for threads in ["1", "2"] {
        let next = d.join(format!("NEXT-{threads}.toml"));
        let report = d.join("PLAN.json");
        run_ok(
            bin()
                .env("RAYON_NUM_THREADS", threads)
                .args(["plan", "--fit"])
                .arg(&fit_path)
                .arg("--traces")
                .args(&traces)
                .args(["--target", "v_p0", "--robust", "minimax", "--samples", "8"])
                .args(["--refine-budget", "8", "--out"])
                .arg(&next)
                .arg("--report")
                .arg(&report),
        );
        let json = std::fs::read_to_string(&report).unwrap();
        // The experiment path differs by name only.
        let json = json.replace(&format!("NEXT-{threads}.toml"), "NEXT.toml");
        outs.push((std::fs::read(&next).unwrap(), json));
    }
    assert!(outs[0] == outs[1], "one thread and two differ");
    let p: Value = serde_json::from_str(&outs[0].1).unwrap();
    assert_eq!(p["robust"]["aggregate"], "minimax");
}
