//! The plan's outputs: the experiment file of each run and PLAN.json (docs/plan.md).

use super::criterion::correlation;
use super::Plan;
use nalgebra::DMatrix;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// Relative standard error of today's estimate from which it counts as undetermined: a
/// percentage of it would promise the precision of an unknown value, so `plan` states
/// such a target's predictions in absolute terms only.
pub const UNDETERMINED_RELATIVE: f64 = 0.5;

/// The experiment file of run `k` (0-based) of `n`: `out` itself for one run, else
/// `STEM-<k+1>.EXT` next to it.
pub fn run_path(out: &Path, k: usize, n: usize) -> PathBuf {
    if n == 1 {
        return out.to_path_buf();
    }
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match out.extension() {
        Some(e) => format!("{stem}-{}.{}", k + 1, e.to_string_lossy()),
        None => format!("{stem}-{}", k + 1),
    };
    out.with_file_name(name)
}

/// A number for JSON (`null` when not finite).
fn num(x: f64) -> Value {
    if x.is_finite() {
        json!(x)
    } else {
        Value::Null
    }
}

fn matrix(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| Value::Array((0..m.ncols()).map(|j| num(m[(i, j)])).collect()))
            .collect(),
    )
}

/// The experiment TOML of each run, with a comment header saying what it is for.
pub fn run_tomls(plan: &Plan) -> Vec<String> {
    plan.runs
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let mut s = format!(
                "# planned by pneuhyd {} plan (run {} of {}): criterion {}, targets {}\n",
                env!("CARGO_PKG_VERSION"),
                k + 1,
                plan.runs.len(),
                plan.criterion.name(),
                plan.targets
                    .iter()
                    .map(|&t| plan.ctx.free[t].as_str())
                    .collect::<Vec<_>>()
                    .join(",")
            );
            if let Some(t) = plan.ctx.oil_temp_c {
                // The run's temperature is the rig's state, not the experiment's: said
                // here so that whoever runs it logs it (`synth --oil-temp` emulates it).
                s += &format!("# planned for an oil temperature of {t} °C\n");
            }
            s += &r.experiment.to_toml();
            s
        })
        .collect()
}

/// PLAN.json; `paths` are the experiment files as written, `fit` the FIT.json read.
pub fn plan_json(plan: &Plan, paths: &[PathBuf], fit: &Path) -> Value {
    let ctx = &plan.ctx;
    let names = &ctx.free;
    let now: serde_json::Map<String, Value> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let v = plan.cov_now[(i, i)];
            (
                n.clone(),
                json!({
                    "value": num(ctx.values[i]),
                    "stderr": num(plan.natural(i, v)),
                    "relative_stderr": num(v.sqrt()),
                }),
            )
        })
        .collect();
    let corr_now = correlation(&plan.cov_now);
    let runs: Vec<Value> = plan
        .runs
        .iter()
        .zip(paths)
        .enumerate()
        .map(|(k, (r, path))| {
            let predicted: serde_json::Map<String, Value> = names
                .iter()
                .enumerate()
                .map(|(i, n)| {
                    let a = r.cov_after[(i, i)];
                    let mut entry = json!({
                            "stderr_now": num(plan.natural(i, plan.cov_now[(i, i)])),
                            "stderr_after": num(plan.natural(i, a)),
                            "relative_stderr_after": num(a.sqrt()),
                            // Whether today's estimate is determined, so that a relative
                            // figure means something (the CLI prints none otherwise).
                            "estimate_determined":
                                plan.cov_now[(i, i)].sqrt() < UNDETERMINED_RELATIVE,
                    });
                    if let Some(rb) = &plan.robust {
                        let [lo, hi] = rb.ranges_after[k][i];
                        entry["stderr_after_range"] = json!([num(lo), num(hi)]);
                    }
                    (n.clone(), entry)
                })
                .collect();
            let corr_after = correlation(&r.cov_after);
            let mut changes = vec![];
            for i in 0..names.len() {
                for j in 0..i {
                    changes.push(json!({
                        "pair": [names[j], names[i]],
                        "now": num(corr_now[(i, j)]),
                        "after": num(corr_after[(i, j)]),
                    }));
                }
            }
            let c = &r.candidate;
            json!({
                "experiment": path.display().to_string(),
                "duration_s": r.experiment.run.t_end,
                "chambers": c.chambers.name(),
                "valve": c.valve,
                "y0_m": c.y0,
                "t_open_s": c.t_open,
                "u_open": c.u_open,
                "travel_m": c.travel,
                "predicted": predicted,
                "correlations_after": {"names": names, "matrix": matrix(&corr_after)},
                "correlation_changes": changes,
                "criterion_after": num(plan.criterion.value(&r.info_after, &plan.targets)),
                "refinement": {
                    "criterion_before": num(r.criterion_before_refine),
                    "criterion_after": num(r.criterion_after_refine),
                    "evaluations": r.refine_evaluations,
                },
            })
        })
        .collect();
    let mut support: Vec<(usize, f64)> = plan
        .weights
        .w
        .iter()
        .cloned()
        .enumerate()
        .filter(|(_, w)| *w > 1e-3)
        .collect();
    support.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
    let lim = plan.runs.first().map(|r| r.experiment.run);
    let robust = plan.robust.as_ref().map(|rb| {
        let spread: serde_json::Map<String, Value> = names
            .iter()
            .zip(&rb.set.samples.spread)
            .enumerate()
            .map(|(i, (n, sp))| {
                let mut v = json!({
                    "from": sp.name(),
                    "stderr_now_range": [num(rb.range_now[i][0]), num(rb.range_now[i][1])],
                });
                if let super::samples::Spread::Profile { lo, hi, log } = *sp {
                    v["interval"] = json!([num(lo), num(hi)]);
                    v["log_uniform"] = json!(log);
                }
                (n.clone(), v)
            })
            .collect();
        json!({
            "aggregate": rb.request.aggregate.name(),
            "samples": rb.set.samples.points.len(),
            "samples_used": rb.set.kept.len(),
            "seed": super::samples::SEED,
            "parameters": spread,
            "infeasible_at_samples": rb.set.infeasible,
            "screening_samples": rb.set.screened.len(),
            "shortlist": rb.set.candidates.len(),
            "criterion_now": num(rb.criterion_now),
            "criterion_relaxed": num(rb.criterion_relaxed),
            "criterion_rounded": num(rb.criterion_rounded),
            "criterion_refined": num(rb.criterion_refined),
        })
    });
    json!({
        "fit": fit.display().to_string(),
        "version": env!("CARGO_PKG_VERSION"),
        "criterion": plan.criterion.name(),
        "targets": plan.targets.iter().map(|&t| names[t].clone()).collect::<Vec<_>>(),
        "unidentifiable": plan.unidentifiable,
        "information_from": plan.source.name(),
        "remarks": plan.remarks,
        "oil_temp_c": plan.ctx.oil_temp_c,
        "now": now,
        "correlations_now": {"names": names, "matrix": matrix(&corr_now)},
        "criterion_now": num(plan.criterion.value(&plan.info_now, &plan.targets)),
        "noise": plan.ctx.noise.iter().map(|(c, s)| (c.name().to_string(), json!(s))).collect::<serde_json::Map<_, _>>(),
        "stage1": {
            "method": plan.weights.method,
            "iterations": plan.weights.iterations,
            "criterion": num(plan.weights.value),
            "library_size": plan.library.len() + plan.rejected,
            "rejected_by_limits": plan.rejected,
            "support": support.iter().map(|&(i, w)| json!({"weight": w, "candidate": plan.library[i]})).collect::<Vec<_>>(),
        },
        "rate_hz": lim.map(|r| r.rate_hz),
        "robust": robust,
        "runs": runs,
    })
}
