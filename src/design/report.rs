//! The outputs of a design: DESIGN.toml, an experiment file that
//! `pneuhyd simulate` runs as the rig would, and DESIGN.json, the numbers a reviewer
//! needs to trust it — settle time and final error per scenario and in the worst case,
//! pressure extremes, the QP loop's work and clarabel's solve times, and the baseline.

use super::{Design, ScenarioOutcome};
use crate::law::Law;
use serde_json::{json, Value};

/// DESIGN.toml: comment lines that say what the law is for, then the experiment.
pub fn design_toml(d: &Design) -> String {
    let t = &d.request.target;
    let n = d.nominal();
    let mut s = String::new();
    if let Some(f) = &d.forced {
        s += &format!("# {f}\n");
    }
    s += "# pneuhyd design: position-triggered sequence law (docs/design.md)\n";
    s += &format!(
        "# target y0 = {} m -> y_op = {} m, tol = {} m, t_c = {} s, horizon = {} s\n",
        t.y0, t.y_op, t.tol, t.t_c, t.horizon
    );
    s += &format!(
        "# scenarios: {} ({}); nominal settle time {} s, worst final error {:+.4} mm\n",
        d.outcomes.len(),
        d.uncertainty_kind,
        n.settle_time
            .map(|x| format!("{x:.4}"))
            .unwrap_or("-".into()),
        d.worst_final_error() * 1e3
    );
    for note in &d.notes {
        s += &format!("# note: {note}\n");
    }
    s += "# steps: open fast; ramp down to the creep at a position; close at a lead before y_op\n";
    s += &d.experiment().to_toml();
    s += &prediction_toml(d);
    s
}

/// The `[design]` table of DESIGN.toml: the target and what the design predicts on the
/// nominal rig and in the worst scenario, so that `pneuhyd check` can compare traces
/// recorded with the law against it (`simulate` and `export` ignore the table).
fn prediction_toml(d: &Design) -> String {
    let t = &d.request.target;
    let n = d.nominal();
    let mut s = String::from("\n[design]\n");
    s += &format!(
        "y_op = {:?}\ntol = {:?}\nvalve = {}\n",
        t.y_op, t.tol, t.valve
    );
    s += &format!("final_error_m = {:?}\n", n.final_error);
    if let Some(ts) = n.settle_time {
        s += &format!("settle_time_s = {ts:?}\n");
    }
    s += &format!("overshoot_m = {:?}\n", n.overshoot);
    s += &format!("worst_final_error_m = {:?}\n", d.worst_final_error());
    if let Some(ts) = d.worst_settle_time() {
        s += &format!("worst_settle_time_s = {ts:?}\n");
    }
    if let (Some(hold), Some(h)) = (d.request.hold, n.hold) {
        s += &format!("hold_s = {hold:?}\n");
        if let Some(tc) = n.t_closed {
            s += &format!("lock_time_s = {tc:?}\n");
        }
        s += &format!("lock_error_m = {:?}\n", h.lock_error);
        s += &format!("hold_end_error_m = {:?}\n", h.end_error);
        let rate = d.outcomes[0].creep_rate.unwrap_or(0.0);
        s += &format!("creep_rate_m_s = {rate:?}\n");
        if let Some((w, _)) = d.worst_hold() {
            s += &format!("worst_hold_s = {w:?}\n");
        }
    }
    s
}

fn metrics_json(o: &ScenarioOutcome) -> Value {
    let mut v = metrics_json_plain(o);
    if let (Some(rate), Value::Object(map)) = (o.creep_rate, &mut v) {
        map.insert("creep_rate_m_s".into(), json!(rate));
        if let Some(h) = o.metrics.hold {
            map.insert("creep_simulated_m_s".into(), json!(h.creep));
            map.insert("lock_error_m".into(), json!(h.lock_error));
            map.insert("hold_end_error_m".into(), json!(h.end_error));
            map.insert("hold_s".into(), json!(h.held));
            map.insert("hold_extrapolated".into(), json!(h.extrapolated));
        }
    }
    v
}

fn metrics_json_plain(o: &ScenarioOutcome) -> Value {
    let m = &o.metrics;
    json!({
        "name": o.name,
        "params": o.params.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "settle_time_s": m.settle_time,
        "final_error_m": m.final_error,
        "final_speed_m_s": m.final_speed,
        "locked": m.locked,
        "p_h_min_pa": m.p_h_min,
        "p_h_max_pa": m.p_h_max,
        "t_close_s": m.t_close,
        "u_at_close": m.u_at_close,
        "t_closed_s": m.t_closed,
        "valve_excess_s": m.valve_excess,
        "overshoot_m": m.overshoot,
        "passes": o.passes(),
        "violations": o.violations,
    })
}

fn summary(outs: &[ScenarioOutcome]) -> Value {
    let worst_err = outs
        .iter()
        .map(|o| o.metrics.final_error)
        .fold(0.0f64, |a, e| if e.abs() > a.abs() { e } else { a });
    let worst_settle = outs
        .iter()
        .map(|o| o.metrics.settle_time)
        .try_fold(0.0f64, |a, t| t.map(|t| a.max(t)));
    json!({
        "nominal_settle_time_s": outs.first().and_then(|o| o.metrics.settle_time),
        "worst_settle_time_s": worst_settle,
        "worst_final_error_m": worst_err,
        "peak_pressure_pa": outs.iter().map(|o| o.metrics.p_h_max).fold(f64::NEG_INFINITY, f64::max),
        "min_pressure_pa": outs.iter().map(|o| o.metrics.p_h_min).fold(f64::INFINITY, f64::min),
        "all_pass": outs.iter().all(|o| o.passes()),
        "failing": outs.iter().filter(|o| !o.passes()).map(|o| o.name.clone()).collect::<Vec<_>>(),
    })
}

/// The law as JSON (steps with their triggers).
pub fn law_json(law: &Law) -> Value {
    let mut o = serde_json::Map::new();
    o.insert("kind".into(), json!(law.kind()));
    for (k, v) in law.params() {
        o.insert(k.into(), json!(v));
    }
    if let Law::Sequence { steps, t_c } = law {
        o.insert("t_c".into(), json!(t_c));
        let steps: Vec<Value> = steps
            .iter()
            .map(|s| {
                Value::Object(
                    s.params()
                        .iter()
                        .map(|&(k, v)| (k.into(), json!(v)))
                        .collect(),
                )
            })
            .collect();
        o.insert("steps".into(), Value::Array(steps));
    }
    Value::Object(o)
}

fn uncertainty_json(d: &Design) -> Value {
    let mut u = json!({
        "kind": d.uncertainty_kind,
        "scenarios": d.outcomes.len(),
        "designed_for": d.designed_for,
        "pulled": d.pulled,
    });
    if let (false, Value::Object(map)) = (d.drift.is_empty(), &mut u) {
        let drift: serde_json::Map<String, Value> =
            d.drift.iter().map(|(n, r)| (n.clone(), json!(r))).collect();
        map.insert("drift".into(), Value::Object(drift));
    }
    u
}

fn request_json(d: &Design) -> Value {
    let mut r = json!({
        "target": d.request.target,
        "limits": d.request.limits,
        "margins": d.request.margins,
        "sqp": d.request.sqp,
    });
    if let (Some(t), Value::Object(map)) = (d.oil_temp_c, &mut r) {
        map.insert("oil_temp_c".into(), json!(t));
    }
    if let (Some(h), Value::Object(map)) = (d.request.hold, &mut r) {
        map.insert("hold_s".into(), json!(h));
        map.insert(
            "hold_definition".into(),
            json!("the load within ±tol from the lock (the throttle shut) to hold_s after it, on the run simulated hold_s past the horizon; hold_s per scenario is the time to the first exit, extrapolated with the steady creep rate when the run ends inside the band"),
        );
        if let Some((w, name)) = d.worst_hold() {
            map.insert("worst_hold_s".into(), json!(w));
            map.insert("worst_hold_scenario".into(), json!(name));
        }
    }
    r
}

/// DESIGN.json.
pub fn report_json(d: &Design) -> Value {
    let s = &d.sqp;
    let base = d.baseline.as_ref().map(|b| {
        let design_passes: Vec<&String> = d
            .outcomes
            .iter()
            .filter(|o| o.passes())
            .map(|o| &o.name)
            .collect();
        let fails = b.failing();
        json!({
            "found": b.law.is_some(),
            "law": b.law.as_ref().map(law_json),
            "search": b.search,
            "summary": summary(&b.scenarios),
            "scenarios": b.scenarios.iter().map(metrics_json).collect::<Vec<_>>(),
            "fails_where_design_passes": fails.iter().filter(|f| design_passes.contains(f)).collect::<Vec<_>>(),
        })
    });
    json!({
        "forced": d.forced,
        "notes": d.notes,
        "request": request_json(d),
        "uncertainty": uncertainty_json(d),
        "nominal_rig": d.nominal_rig,
        "law": law_json(&d.law),
        "design_vector": d.vector,
        "summary": summary(&d.outcomes),
        "scenarios": d.outcomes.iter().map(metrics_json).collect::<Vec<_>>(),
        "qp": {
            "iterations": s.iterations,
            "qp_solves": s.qp_solves,
            "accepted_steps": s.accepted,
            "rejected_steps": s.rejected,
            "simulations": s.simulations,
            "converged": s.converged,
            "stop_reason": s.reason,
            "clarabel_solve_times_s": s.qp_solve_times_s,
            "clarabel_total_s": s.total_qp_time(),
            "clarabel_ip_iterations": s.qp_ip_iterations,
            "history": s.history,
        },
        "timing_s": d.timing,
        "baseline": base,
        "monte_carlo": d.monte_carlo,
        "settle_time_definition": "earliest t after which |y - y_op| <= tol up to the horizon, on the cubic Hermite interpolant of the 1 kHz position and velocity samples (verifying simulation, rtol 1e-6)",
    })
}
