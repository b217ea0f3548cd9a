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

/// The fit settings of `fit` (FIT.json's typed `settings` record) for the free
/// parameters of `ctx`: their bounds, the noise levels given, the search tolerance.
pub fn refit_settings(fit: &FitOutcome, ctx: &Context) -> FitSettings {
    let st = &fit.settings;
    FitSettings {
        free: ctx.free.iter().chain(&ctx.per_trace).cloned().collect(),
        per_trace: ctx.per_trace.clone(),
        bounds: st
            .bounds
            .iter()
            .filter(|(n, _)| ctx.free.contains(n) || ctx.per_trace.contains(n))
            .map(|(n, b)| (n.clone(), b[0], b[1]))
            .collect(),
        noise: st.noise.iter().map(|(k, v)| (k.clone(), *v)).collect(),
        sensor_offsets: ctx.sensor_offsets,
        rtol: if st.rtol.is_finite() && st.rtol > 0.0 {
            st.rtol
        } else {
            FitSettings::default().rtol
        },
        ..FitSettings::default()
    }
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

/// The new runs `paths` with every folder replaced by the trace files in it (as
/// `calibrate` finds them: sorted, hidden entries and duplicate files skipped). `label`
/// names the setting in messages (the CLI's `--after`, Python's `after`).
pub fn expand_after(
    paths: &[std::path::PathBuf],
    label: &str,
) -> Result<Vec<std::path::PathBuf>, InputError> {
    let mut out = vec![];
    for p in paths {
        if p.is_dir() {
            let found =
                crate::calibrate::discover::discover(p, None).map_err(|e| e.context(label))?;
            if found.is_empty() {
                return Err(InputError::new(format!(
                    "{label} {}: the folder holds no trace file",
                    p.display()
                )));
            }
            out.extend(
                found
                    .into_iter()
                    .filter(|f| f.same_as.is_none())
                    .map(|f| f.path),
            );
        } else {
            out.push(p.clone());
        }
    }
    Ok(out)
}
