//! Running the groups of a batch: load and hash each group's traces, skip it when
//! `--resume` finds its outputs complete under the same content key, otherwise fit it, run
//! the batch's checks, and write its outputs — in parallel on a pool of `--jobs` threads.
//!
//! Failure is contained per trace and per group: an unreadable trace becomes an error row
//! and the rest of its group is fitted; a fit that returns an error or panics
//! (`catch_unwind`) fails only its own group. Results are collected in group order, and
//! every output is a pure function of the group's inputs and the settings, so the thread
//! count and the order in which groups finish never change a byte.

use super::checks;
use super::discover::Found;
use super::fit_api;
use super::fmt::round9;
use super::group::GroupPlan;
use super::io::{read_json, write_json, write_json_compact};
use super::store::{
    num, BatchSettings, ChannelCurve, Curves, FileInput, FitDigest, GroupInputs, GroupResult,
    GroupStatus, ParamDigest, Row, RowStatus, TraceCurves, FORMAT,
};
use crate::error::{Error, InputError};
use crate::fit::{Verdict, Warning, WarningKind};
use crate::hash::Sha256;
use crate::params::Rig;
use crate::trace::{formats::parse_bytes, Channel, ReadOptions, Trace};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

/// Most samples kept per trace for the report's plots.
pub const PLOT_POINTS: usize = 300;

/// What the batch needs to run a group.
pub struct Context<'a> {
    /// The start rig.
    pub rig: Rig,
    /// The settings.
    pub settings: &'a BatchSettings,
    /// SHA-256 of the settings' JSON.
    pub settings_sha256: String,
    /// How traces are read.
    pub read: ReadOptions,
    /// Metadata given beside the files, applied to each trace as it is read.
    pub overrides: Vec<crate::trace::overrides::Override>,
    /// `OUTDIR/groups`.
    pub groups_dir: &'a Path,
}

/// What happened to a group in this run.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupRun {
    /// Group id.
    pub id: String,
    /// Outcome.
    pub status: GroupStatus,
    /// Verdict on the rig.
    pub verdict: Verdict,
    /// Whether `--resume` skipped it (outputs unchanged from an earlier run).
    pub skipped: bool,
    /// Traces in the group.
    pub traces: usize,
    /// Rows with status error.
    pub errors: usize,
}

/// Runs `plans` on `jobs` threads; progress bars on stderr when `progress`.
pub fn run_groups(
    plans: &[&GroupPlan],
    found: &BTreeMap<String, Found>,
    ctx: &Context,
    jobs: usize,
    resume: bool,
    progress: bool,
) -> Result<Vec<GroupRun>, Error> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| Error::Resource(format!("cannot start {jobs} worker threads: {e}")))?;
    let multi = progress.then(MultiProgress::new);
    let overall = multi.as_ref().map(|m| {
        let pb = m.add(ProgressBar::new(plans.len() as u64));
        pb.set_style(
            ProgressStyle::with_template("groups {bar:30} {pos}/{len} [{elapsed}]")
                .expect("static template"),
        );
        pb
    });
    let results: Vec<Result<GroupRun, InputError>> = pool.install(|| {
        plans
            .par_iter()
            .map(|plan| {
                // The fitter counts simulations, whose total nobody knows beforehand: a
                // spinner with the count, never a bar of simulations over traces.
                let bar = multi.as_ref().map(|m| {
                    let pb = m.add(ProgressBar::no_length());
                    pb.set_style(
                        ProgressStyle::with_template(&format!(
                            "{{prefix:>12}} {{spinner}} {} trace(s): {{pos}} simulations {{msg}}",
                            plan.files.len()
                        ))
                        .expect("static template"),
                    );
                    pb.set_prefix(plan.id.chars().take(12).collect::<String>());
                    pb
                });
                let r = run_group(plan, found, ctx, resume, bar.as_ref());
                if let Some(b) = bar {
                    b.finish_and_clear();
                    if let Some(m) = &multi {
                        m.remove(&b);
                    }
                }
                if let Some(o) = &overall {
                    o.inc(1);
                }
                r
            })
            .collect()
    });
    if let Some(o) = overall {
        o.finish_and_clear();
    }
    results
        .into_iter()
        .map(|r| r.map_err(Error::Input))
        .collect()
}

/// A trace file read and hashed; parsed only when the group is not skipped.
struct Loaded {
    input: FileInput,
    /// Where the file lies (its extension picks the reader; TDMS and MDF4 reopen it).
    path: std::path::PathBuf,
    bytes: Result<Vec<u8>, String>,
}

fn load(found: &Found) -> Loaded {
    if let Some(first) = &found.same_as {
        return Loaded {
            path: found.path.clone(),
            input: FileInput {
                file: found.rel.clone(),
                sha256: String::new(),
                bytes: 0,
            },
            bytes: Err(format!(
                "{}: the same file as {first} (a link): fitted once, as {first}",
                found.rel
            )),
        };
    }
    match crate::input_file::read_bytes(&found.path) {
        Ok(b) => Loaded {
            path: found.path.clone(),
            input: FileInput {
                file: found.rel.clone(),
                sha256: crate::hash::sha256(&b),
                bytes: b.len() as u64,
            },
            bytes: Ok(b),
        },
        Err(e) => Loaded {
            path: found.path.clone(),
            input: FileInput {
                file: found.rel.clone(),
                sha256: String::new(),
                bytes: 0,
            },
            bytes: Err(format!("{}: cannot read the trace: {e}", found.rel)),
        },
    }
}

/// Parses a loaded file as a trace the fit can use (the trace reader's rules and
/// messages, with the relative path as the source), the batch's metadata overrides
/// applied.
fn parse(
    l: Loaded,
    read: &ReadOptions,
    overrides: &[crate::trace::overrides::Override],
) -> (FileInput, Result<Trace, String>) {
    let rel = [std::path::PathBuf::from(&l.input.file)];
    let trace = l.bytes.and_then(|bytes| {
        parse_bytes(&bytes, &l.path, &l.input.file, read)
            .and_then(|mut t| {
                crate::trace::overrides::apply(overrides, &rel, std::slice::from_mut(&mut t))
                    .map(|()| t)
            })
            .map_err(|e| e.to_string())
            .and_then(|t| usable(&t).map(|()| t))
    });
    (l.input, trace)
}

/// What a fit needs beyond a readable trace: the recorded throttle it replays, and valid
/// `valve` and `y0` metadata.
fn usable(t: &Trace) -> Result<(), String> {
    if !t.has(Channel::Throttle) {
        return Err(format!(
            "{}: no throttle_u column: a fit replays the recorded throttle opening",
            t.source
        ));
    }
    if t.channel(Channel::Throttle)
        .is_some_and(|u| u.iter().all(Option::is_none))
    {
        return Err(format!(
            "{}: column 'throttle_u' holds no values: a fit replays the recorded throttle opening",
            t.source
        ));
    }
    t.valve().map_err(|e| e.to_string())?;
    t.meta_f64("y0").map_err(|e| e.to_string())?;
    crate::trace::limits::replay_span(t).map_err(|e| e.to_string())?;
    Ok(())
}

/// The resume key of a group (see [`GroupInputs::key`]).
pub fn group_key(plan: &GroupPlan, settings_sha256: &str, files: &[FileInput]) -> String {
    let mut h = Sha256::new();
    h.field(b"pneuhyd calibrate group");
    h.field(&FORMAT.to_le_bytes());
    h.field(env!("CARGO_PKG_VERSION").as_bytes());
    h.field(settings_sha256.as_bytes());
    h.field(plan.id.as_bytes());
    h.field(plan.dir.as_bytes());
    for f in files {
        h.field(f.file.as_bytes());
        h.field(f.sha256.as_bytes());
    }
    h.hex()
}

fn run_group(
    plan: &GroupPlan,
    found: &BTreeMap<String, Found>,
    ctx: &Context,
    resume: bool,
    bar: Option<&ProgressBar>,
) -> Result<GroupRun, InputError> {
    let loaded: Vec<Loaded> = plan.files.iter().map(|f| load(&found[f])).collect();
    let files: Vec<FileInput> = loaded.iter().map(|l| l.input.clone()).collect();
    let inputs = GroupInputs {
        format: FORMAT,
        key: group_key(plan, &ctx.settings_sha256, &files),
        group: plan.id.clone(),
        settings_sha256: ctx.settings_sha256.clone(),
        version: env!("CARGO_PKG_VERSION").to_string(),
        files,
    };
    let dir = ctx.groups_dir.join(&plan.dir);
    if resume {
        if let Some(r) = complete(&dir, &inputs) {
            return Ok(summarize(&r, true));
        }
    }
    super::io::create_dir(&dir)?;
    // Invalidate first: until inputs.json is written again the group counts as not done.
    remove(&dir.join("inputs.json"))?;

    let mut rows: Vec<Row> = vec![];
    let mut good: Vec<Trace> = vec![];
    let mut plausibility: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for l in loaded {
        let (input, trace) = parse(l, &ctx.read, &ctx.overrides);
        let checked = trace.and_then(|t| {
            if ctx.settings.no_checks {
                return Ok(t);
            }
            let warnings =
                crate::trace::plausible::require(&t, ctx.rig.stroke).map_err(|e| e.to_string())?;
            plausibility.insert(t.source.clone(), warnings);
            Ok(t)
        });
        match checked {
            Ok(t) => good.push(t),
            Err(msg) => rows.push(error_row(&input, msg)),
        }
    }
    let inputs_by_file: BTreeMap<&str, &FileInput> =
        inputs.files.iter().map(|f| (f.file.as_str(), f)).collect();

    let mut result = GroupResult {
        format: FORMAT,
        group: plan.id.clone(),
        dir: plan.dir.clone(),
        rig: plan.rig.clone(),
        status: GroupStatus::NoTraces,
        verdict: Verdict::Failed,
        structure: None,
        reason: None,
        fit: None,
        warnings: vec![],
        rows: vec![],
    };
    let mut curves = Curves {
        format: FORMAT,
        traces: vec![],
    };
    let fit_path = dir.join("FIT.json");
    if good.is_empty() {
        result.reason = Some("no trace of this group could be read".into());
        remove(&fit_path)?;
    } else {
        let settings = ctx.settings.fit_settings();
        let samples: usize = good.iter().map(Trace::len).sum();
        let outcome = match (
            crate::limits::fit_size(samples, settings.free.len())
                .and_then(|()| crate::trace::limits::fit_memory(&good, settings.free.len())),
            fit_api::parse_effects(&ctx.settings.fit.select),
        ) {
            (Err(e), _) | (_, Err(e)) => Err(e.to_string()),
            (Ok(()), Ok(effects)) => contained("fit", || {
                if effects.is_empty() {
                    fit_api::fit(&ctx.rig, &good, &settings, bar)
                } else {
                    fit_api::select(&ctx.rig, &good, &settings, &effects, bar)
                }
            })
            .map_err(|e| e.to_string()),
        };
        match outcome {
            Err(why) => {
                remove(&fit_path)?;
                result.status = GroupStatus::Failed;
                // The fitter's message names the traces and the cause; said once.
                result
                    .warnings
                    .push(Warning::new(WarningKind::Failed, why.clone()));
                for t in &good {
                    let mut r = error_row(inputs_by_file[t.source.as_str()], String::new());
                    r.reason = Some(why.clone());
                    r.n_samples = Some(t.len());
                    rows.push(r);
                }
                result.reason = Some(why);
                curves.traces = good.iter().map(|t| trace_curves(t, None)).collect();
            }
            Ok(out) => {
                fit_api::write_fit_json(&fit_path, &out)?;
                let digest = digest(&out, &ctx.settings.fit.free);
                result.status = if out.converged {
                    GroupStatus::Fitted
                } else {
                    GroupStatus::NotConverged
                };
                if !out.converged {
                    result.reason = Some(out.reason.clone());
                    result.warnings.push(Warning::new(
                        WarningKind::NotConverged,
                        format!(
                            "the fit did not converge ({}); do not trust its values",
                            out.reason
                        ),
                    ));
                }
                result.structure = out
                    .selection
                    .iter()
                    .find(|s| s.chosen)
                    .map(|s| s.structure.clone());
                // Warnings that name a trace go to its row; the fitter's own mismatch
                // verdict is replaced by the batch's (same criterion, display units).
                let (per_trace, whole): (Vec<&Warning>, Vec<&Warning>) = out
                    .warnings
                    .iter()
                    .filter(|w| w.kind != WarningKind::Mismatch)
                    .partition(|w| w.trace.is_some());
                result.warnings.extend(whole.into_iter().cloned());
                let by_source: BTreeMap<&str, (&fit_api::TraceFit, &str)> = out
                    .traces
                    .iter()
                    .map(|t| (t.source.as_str(), (t, "fit")))
                    .chain(
                        out.validation
                            .iter()
                            .map(|t| (t.source.as_str(), (t, "validation"))),
                    )
                    .collect();
                let fitted = fitted_rig(&ctx.rig, &out.rig);
                let weights: BTreeMap<&str, f64> = settings
                    .choose_traces(&good)
                    .map(|c| {
                        c.traces
                            .iter()
                            .zip(c.weights)
                            .map(|(t, w)| (t.source.as_str(), w))
                            .collect()
                    })
                    .unwrap_or_default();
                for t in &good {
                    let tf = by_source.get(t.source.as_str());
                    let mut row = ok_row(inputs_by_file[t.source.as_str()], t, tf.copied());
                    if out.settings.excluded.contains(&t.source) {
                        row.role = Some("excluded".into());
                    }
                    row.weight = weights
                        .get(t.source.as_str())
                        .copied()
                        .filter(|w| *w != 1.0);
                    if !out.converged {
                        row.status = RowStatus::NotConverged;
                        row.reason = Some(format!("the fit did not converge: {}", out.reason));
                    }
                    row.warnings.extend(checks::trace_warnings(&row));
                    row.warnings.extend(
                        plausibility
                            .remove(&t.source)
                            .unwrap_or_default()
                            .into_iter()
                            .map(|w| Warning::new(WarningKind::Plausibility, w).trace(&t.source)),
                    );
                    row.warnings.extend(
                        per_trace
                            .iter()
                            .filter(|w| w.trace.as_deref() == Some(t.source.as_str()))
                            .map(|w| (*w).clone()),
                    );
                    row.status = row_verdict(out.converged, &result.warnings, &row.warnings);
                    let y0 = row.y0.unwrap_or(t.position[0]);
                    rows.push(row);
                    let sim = match &fitted {
                        Err(why) => Err(why.clone()),
                        Ok(rig) => {
                            contained("replay", || match tf {
                                // As the fit replayed it: its y0 and command phase.
                                Some((f, _)) if f.y0.is_finite() => {
                                    fit_api::replay_fitted(rig, t, f)
                                }
                                _ => fit_api::replay(rig, t, y0),
                            })
                            .map_err(|e| match e {
                                Contained::Failed(e) => {
                                    format!("the replay with the fitted rig failed: {e}")
                                }
                                panicked => panicked.to_string(),
                            })
                        }
                    };
                    curves.traces.push(match sim {
                        Ok(s) => trace_curves(t, Some(Ok(&s))),
                        Err(why) => trace_curves(t, Some(Err(why))),
                    });
                }
                result.fit = Some(digest);
            }
        }
    }
    rows.sort_by(|a, b| a.file.cmp(&b.file));
    curves.traces.sort_by(|a, b| a.file.cmp(&b.file));
    result.verdict = group_verdict(result.status, &result.warnings, &rows);
    result.rows = rows;
    write_json_compact(&dir.join("curves.json"), &curves)?;
    write_json(&dir.join("result.json"), &result)?;
    write_json(&dir.join("inputs.json"), &inputs)?;
    Ok(summarize(&result, false))
}

/// The group's stored result, if its outputs are complete under the same key.
fn complete(dir: &Path, inputs: &GroupInputs) -> Option<GroupResult> {
    let old: GroupInputs = read_json(&dir.join("inputs.json")).ok()?;
    if old != *inputs {
        return None;
    }
    let result: GroupResult = read_json(&dir.join("result.json")).ok()?;
    let _: Curves = read_json(&dir.join("curves.json")).ok()?;
    // Every output is read back, FIT.json too: a file cut short by a crash, a full disk
    // or a hand edit must be rewritten, not kept.
    let fit_ok = result.fit.is_none()
        || read_json::<serde_json::Value>(&dir.join("FIT.json")).is_ok_and(|v| v.is_object());
    (result.format == FORMAT && result.group == inputs.group && fit_ok).then_some(result)
}

/// The verdict on a trace of a fit that ran: its own warnings (mismatch) and its rig's
/// (a parameter on a bound or undetermined, no convergence).
fn row_verdict(converged: bool, group: &[Warning], row: &[Warning]) -> Verdict {
    let all: Vec<Warning> = group.iter().chain(row).cloned().collect();
    Verdict::of(converged, &all)
}

/// The verdict on a rig: failed without a fit, else the worst of its fit's and its
/// fitted traces' (a trace that could not be read is `failed` itself and counted apart;
/// the rig was fitted without it).
pub fn group_verdict(status: GroupStatus, warnings: &[Warning], rows: &[Row]) -> Verdict {
    match status {
        GroupStatus::Failed | GroupStatus::NoTraces => Verdict::Failed,
        GroupStatus::NotConverged => Verdict::NotConverged,
        GroupStatus::Fitted => rows
            .iter()
            .map(|r| r.status)
            .filter(|v| *v != Verdict::Failed)
            .chain([Verdict::of(true, warnings)])
            .max()
            .unwrap_or(Verdict::Ok),
    }
}

fn summarize(r: &GroupResult, skipped: bool) -> GroupRun {
    GroupRun {
        id: r.group.clone(),
        verdict: r.verdict,
        status: r.status,
        skipped,
        traces: r.rows.len(),
        errors: r
            .rows
            .iter()
            .filter(|r| r.status == RowStatus::Failed)
            .count(),
    }
}

fn remove(path: &Path) -> Result<(), InputError> {
    match std::fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(InputError::new(format!(
            "{}: cannot remove: {e}",
            path.display()
        ))),
    }
}

/// How a contained piece of work failed: its own error, or a panic (a bug of ours, which
/// must cost the batch one group, not the whole run).
#[derive(Debug)]
enum Contained<E> {
    Failed(E),
    Panicked { what: &'static str, message: String },
}

impl<E: std::fmt::Display> std::fmt::Display for Contained<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Contained::Failed(e) => write!(f, "{e}"),
            Contained::Panicked { what, message } => {
                write!(f, "internal error: the {what} panicked: {message}")
            }
        }
    }
}

/// Runs `work`, turning a panic into [`Contained::Panicked`].
fn contained<T, E>(
    what: &'static str,
    work: impl FnOnce() -> Result<T, E>,
) -> Result<T, Contained<E>> {
    match catch_unwind(AssertUnwindSafe(work)) {
        Ok(r) => r.map_err(Contained::Failed),
        Err(p) => Err(Contained::Panicked {
            what,
            message: panic_message(&p),
        }),
    }
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "(no message)".into()
    }
}

fn error_row(input: &FileInput, reason: String) -> Row {
    Row {
        file: input.file.clone(),
        sha256: input.sha256.clone(),
        bytes: input.bytes,
        status: RowStatus::Failed,
        role: None,
        weight: None,
        n_samples: None,
        y0: None,
        rmse: BTreeMap::new(),
        noise: BTreeMap::new(),
        sensor_offset: BTreeMap::new(),
        reason: Some(reason),
        warnings: vec![],
    }
}

fn ok_row(input: &FileInput, t: &Trace, tf: Option<(&fit_api::TraceFit, &str)>) -> Row {
    let conv = |m: &BTreeMap<String, f64>| m.iter().map(|(k, v)| (k.clone(), num(*v))).collect();
    let mut row = Row {
        file: input.file.clone(),
        sha256: input.sha256.clone(),
        bytes: input.bytes,
        status: RowStatus::Ok,
        role: None,
        weight: None,
        n_samples: Some(t.len()),
        y0: None,
        rmse: BTreeMap::new(),
        noise: BTreeMap::new(),
        sensor_offset: BTreeMap::new(),
        reason: None,
        warnings: vec![],
    };
    match tf {
        Some((tf, role)) => {
            row.role = Some(role.to_string());
            row.y0 = num(tf.y0);
            row.n_samples = Some(tf.n_samples);
            row.rmse = conv(&tf.rmse);
            row.noise = conv(&tf.noise);
            row.sensor_offset = conv(&tf.sensor_offset);
        }
        None => row.warnings.push(
            Warning::new(
                WarningKind::Other,
                format!("{}: the fitter reported nothing for this trace", t.source),
            )
            .trace(t.source.clone()),
        ),
    }
    row
}

fn digest(out: &fit_api::FitOutcome, free: &[String]) -> FitDigest {
    let mut names: Vec<&String> = free
        .iter()
        .filter(|n| out.params.contains_key(*n))
        .collect();
    names.extend(out.params.keys().filter(|k| !free.contains(k)));
    FitDigest {
        params: names
            .into_iter()
            .map(|n| {
                let p = &out.params[n];
                ParamDigest {
                    name: n.clone(),
                    value: num(p.value),
                    stderr: num(p.stderr),
                    ci95: [num(p.ci95[0]), num(p.ci95[1])],
                    unit: p.unit.clone(),
                    start: num(p.start),
                    log_space: p.log_space,
                }
            })
            .collect(),
        correlation_names: out.correlation.names.clone(),
        correlation: out
            .correlation
            .matrix
            .iter()
            .map(|r| r.iter().map(|x| num(*x)).collect())
            .collect(),
        rmse_position_m: num(out.rmse_position_m),
        converged: out.converged,
        reason: out.reason.clone(),
        iterations: out.iterations,
        simulations: out.simulations,
        version: out.version.clone(),
        selection: out.selection.clone(),
        per_trace: out.per_trace.clone(),
        diagnosis: out.diagnosis.clone(),
    }
}

/// The start rig with the fitted values applied (names the fitter reports).
fn fitted_rig(start: &Rig, fitted: &BTreeMap<String, f64>) -> Result<Rig, String> {
    let mut rig = *start;
    for (k, v) in fitted {
        rig.set(k, *v)
            .map_err(|e| format!("no simulation with the fitted rig: {e}"))?;
    }
    rig.validate()
        .map_err(|e| format!("no simulation with the fitted rig: {e}"))?;
    Ok(rig)
}

/// Indices of at most [`PLOT_POINTS`] evenly spread samples (first and last included).
pub fn plot_indices(n: usize) -> Vec<usize> {
    if n <= PLOT_POINTS {
        return (0..n).collect();
    }
    let m = PLOT_POINTS;
    (0..m).map(|k| k * (n - 1) / (m - 1)).collect()
}

fn trace_curves(
    t: &Trace,
    sim: Option<Result<&crate::simulate::SimResult, String>>,
) -> TraceCurves {
    let idx = plot_indices(t.len());
    let (sim, note) = match sim {
        None => (None, Some("no simulation: the fit failed".to_string())),
        Some(Err(why)) => (None, Some(why)),
        Some(Ok(s)) => (Some(s), None),
    };
    let channels = Channel::FITTED
        .iter()
        .filter(|c| t.has(**c))
        .filter_map(|&c| c.state_index().map(|k| (c, k)))
        .map(|(c, k)| ChannelCurve {
            name: c.name().to_string(),
            measured: idx.iter().map(|&i| t.value(c, i).map(round9)).collect(),
            simulated: match sim {
                None => vec![],
                Some(s) => idx
                    .iter()
                    .map(|&i| s.samples.x.get(i).map(|x| round9(x[k])).and_then(num))
                    .collect(),
            },
        })
        .collect();
    TraceCurves {
        file: t.source.clone(),
        t: idx.iter().map(|&i| t.time[i]).collect(),
        channels,
        note,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_is_contained_with_its_message_and_errors_pass_through() {
        let r: Result<(), Contained<String>> = contained("fit", || panic!("index out of range"));
        assert_eq!(
            r.unwrap_err().to_string(),
            "internal error: the fit panicked: index out of range"
        );
        let r: Result<(), Contained<String>> =
            contained("replay", || panic!("{} went wrong", "something"));
        assert_eq!(
            r.unwrap_err().to_string(),
            "internal error: the replay panicked: something went wrong"
        );
        let r: Result<(), Contained<String>> = contained("fit", || Err("no throttle".into()));
        assert!(matches!(r, Err(Contained::Failed(ref e)) if e == "no throttle"));
        assert_eq!(contained::<_, String>("fit", || Ok(3)).unwrap(), 3);
    }
}
