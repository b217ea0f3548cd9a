//! Sequential planning: refit with the runs done since the fit, then plan the next one
//! (`plan --after`, docs/plan.md, "The loop").
//!
//! The refit is the fit a user would run by hand on today's traces and the new ones: the
//! same free parameters, bounds, noise levels, tolerance and treatment of the sensors'
//! offsets as FIT.json records, from the same start (each free parameter's `start`), over
//! the rest of FIT.json's rig. Starting from the start and not from today's estimate
//! matters when today's estimate is far off: it is the point the new runs are meant to
//! correct.

use super::information::Context;
use crate::error::{Error, InputError};
use crate::fit::{FitOutcome, FitSettings};
use crate::trace::Trace;
use serde_json::Value;

/// The fit settings of `fit` (FIT.json's `settings` record) for the free parameters of
/// `ctx`.
pub fn refit_settings(fit: &FitOutcome, ctx: &Context) -> FitSettings {
    let st = &fit.settings;
    let pairs = |v: Option<&Value>| -> Vec<(String, f64, f64)> {
        match v {
            // {"name": [lo, hi], ...}
            Some(Value::Object(m)) => m
                .iter()
                .filter_map(|(k, b)| {
                    let b = b.as_array()?;
                    Some((k.clone(), b.first()?.as_f64()?, b.get(1)?.as_f64()?))
                })
                .collect(),
            // [{"name": .., "lo": .., "hi": ..}, ...]
            Some(Value::Array(a)) => a
                .iter()
                .filter_map(|b| {
                    Some((
                        b.get("name")?.as_str()?.to_string(),
                        b.get("lo")?.as_f64()?,
                        b.get("hi")?.as_f64()?,
                    ))
                })
                .collect(),
            _ => vec![],
        }
    };
    let noise: Vec<(String, f64)> = match st.get("noise") {
        Some(Value::Object(m)) => m
            .iter()
            .filter_map(|(k, v)| Some((k.clone(), v.as_f64()?)))
            .collect(),
        Some(Value::Array(a)) => a
            .iter()
            .filter_map(|p| {
                let p = p.as_array()?;
                Some((p.first()?.as_str()?.to_string(), p.get(1)?.as_f64()?))
            })
            .collect(),
        _ => vec![],
    };
    let mut s = FitSettings {
        free: ctx.free.clone(),
        bounds: pairs(st.get("bounds"))
            .into_iter()
            .filter(|(n, _, _)| ctx.free.contains(n))
            .collect(),
        noise,
        sensor_offsets: ctx.sensor_offsets,
        ..FitSettings::default()
    };
    if let Some(r) = st.get("rtol").and_then(Value::as_f64) {
        s.rtol = r;
    }
    s
}

/// Refits `fit` with `traces` (today's and the new ones), from the fit's start over its
/// rig (module docs).
pub fn refit(fit: &FitOutcome, ctx: &Context, traces: &[Trace]) -> Result<FitOutcome, Error> {
    let mut start = ctx.rig;
    for name in &ctx.free {
        let v = fit.params[name].start;
        if v.is_finite() {
            start
                .set(name, v)
                .map_err(|e| e.context(&format!("params.{name}.start")))?;
        }
    }
    let settings = refit_settings(fit, ctx);
    settings
        .validate()
        .map_err(|e| InputError::new(format!("the fit's settings: {e}")))?;
    crate::fit::fit(&start, traces, &settings, None)
}
