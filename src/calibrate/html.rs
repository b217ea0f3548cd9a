//! `report.html`: one self-contained page (inline CSS and SVG; no script, no font, no
//! image file, no URL) that a person reads top-down:
//!
//! 1. the verdict and the problems in plain words (failed files, unconverged fits, model
//!    mismatch, rigs that stand out);
//! 2. an overview table of the rigs and the cross-rig comparison of every parameter
//!    (estimate and 95 % interval per rig, outliers in red);
//! 3. per rig: the parameter table with intervals and units, the correlation heat map,
//!    the per-trace RMSEs, measured vs simulated position and pressures with residuals;
//! 4. what it takes to reproduce the run: pneuhyd version, settings, input file hashes.

use super::batch::{Batch, LoadedGroup};
use super::fmt::{pct, sig, sig_opt};
use super::plots::{self, esc, Point};
use super::store::{GroupResult, GroupStatus, Row, RowStatus};
use crate::fit::{Verdict, WarningKind};
use crate::numfmt;
use crate::params::Rig;
use crate::trace::Channel;
use rayon::prelude::*;
use std::fmt::Write as _;

/// Most trace figures shown open per group; the rest are behind a "more" fold.
const OPEN_FIGURES: usize = 3;

/// The page's only style. Printed, every fold opens: `details::details-content` is the
/// slot a closed `<details>` hides its content in (Chromium 131 and later), and a
/// separate `@media print` block keeps the other print rules alive in a browser that
/// rejects that selector. No script: the report stays free of anything to run.
const CSS: &str = "body{font-family:sans-serif;margin:24px auto;max-width:1100px;color:#222;\
line-height:1.35}h1{font-size:24px}h2{font-size:19px;border-bottom:2px solid #ccd;\
padding-bottom:3px;margin-top:34px}h3{font-size:15px;margin:18px 0 6px}\
table{border-collapse:collapse;margin:6px 0 12px;font-size:13px}\
th,td{border:1px solid #ccd;padding:3px 7px;text-align:left;vertical-align:top}\
th{background:#eef}td.n{text-align:right;font-variant-numeric:tabular-nums}\
.ok{color:#161}.bad{color:#b00;font-weight:bold}.warn{color:#a50}\
.box{border:1px solid #ccd;background:#fafaff;padding:8px 14px;margin:10px 0}\
.box.problems{border-color:#e0b0b0;background:#fff7f7}ul{margin:4px 0}li{margin:2px 0}\
pre{background:#f4f4f4;padding:8px;font-size:12px;overflow-x:auto}\
code{font-size:12px}.small{font-size:12px;color:#555}details{margin:8px 0}\
summary{cursor:pointer;color:#225}figure{margin:8px 0}figcaption{font-size:13px;color:#333}\
@media print{body{max-width:none;margin:0}figure,tr{break-inside:avoid}}\
@media print{details::details-content{content-visibility:visible;display:block}}";

/// A verdict as a coloured word: green `ok`, amber `fitted-with-warnings`, red otherwise.
fn verdict_html(v: Verdict) -> String {
    let class = match v {
        Verdict::Ok => "ok",
        Verdict::FittedWithWarnings => "warn",
        _ => "bad",
    };
    format!("<span class=\"{class}\">{}</span>", v.word())
}

/// The rig's verdict, with the count of traces the model does not explain (its values
/// are then a best fit of the wrong model, not the rig's) and the structure chosen.
fn group_status_html(r: &GroupResult) -> String {
    let unexplained = r
        .rows
        .iter()
        .filter(|row| row.status == Verdict::Mismatch)
        .count();
    let mut s = verdict_html(r.verdict);
    if r.verdict == Verdict::Mismatch {
        let _ = write!(s, " ({unexplained} of {} traces)", r.rows.len());
    }
    if let Some(st) = &r.structure {
        let _ = write!(s, " <span class=\"small\">{}</span>", esc(st));
    }
    s
}

fn row_status_html(s: RowStatus) -> String {
    verdict_html(s)
}

fn anchor(g: &LoadedGroup) -> String {
    format!("g-{}", g.plan.dir)
}

fn title(g: &LoadedGroup) -> String {
    match &g.result.rig {
        Some(r) => format!("rig {}", esc(r)),
        None => format!("trace {} (no rig metadata)", esc(&g.plan.id)),
    }
}

/// The text of report.html.
pub fn report_html(b: &Batch) -> String {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>pneuhyd calibration report</title>\n<style>{CSS}</style>\n</head>\n<body>\n\
         <h1>Calibration report</h1>\n"
    );
    verdict(&mut h, b);
    overview(&mut h, b);
    comparison(&mut h, b);
    // Each group's section (its trace figures are most of the page's cost) is written
    // on its own worker and the sections are joined in group order: the same bytes for
    // any thread count, and no serial tail after the batch's fits.
    let sections: Vec<String> = b
        .groups
        .par_iter()
        .map(|g| {
            let mut s = String::new();
            group_section(&mut s, b, g);
            s
        })
        .collect();
    for s in sections {
        h.push_str(&s);
    }
    reproduce(&mut h, b);
    let _ = write!(
        h,
        "<p class=\"small\">Written by pneuhyd {}. This page is self-contained: no scripts, \
         no external resources.</p>\n</body>\n</html>\n",
        esc(&b.version)
    );
    h
}

fn verdict(h: &mut String, b: &Batch) {
    let rows: Vec<&Row> = b.groups.iter().flat_map(|g| &g.result.rows).collect();
    let counts = |of: &dyn Fn(Verdict) -> usize| {
        Verdict::ALL
            .iter()
            .map(|&v| format!("{} {}", of(v), v.word()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let groups = counts(&|v| b.groups.iter().filter(|g| g.result.verdict == v).count());
    let traces = counts(&|v| rows.iter().filter(|r| r.status == v).count());
    let _ = writeln!(
        h,
        "<p><b>{} traces in {} groups.</b> Groups: {groups}. Traces: {traces}. Free \
         parameters: {}{}.</p>",
        rows.len(),
        b.groups.len(),
        esc(&b.settings.fit.free.join(", ")),
        if b.settings.fit.select.is_empty() {
            String::new()
        } else {
            format!(
                "; effects selected per rig among {}",
                esc(&b.settings.fit.select.join(", "))
            )
        }
    );
    if !b.missing.is_empty() {
        let _ = writeln!(
            h,
            "<p class=\"box\">This report covers {} of the batch's {} groups (one shard); \
             <code>pneuhyd report</code> merges the outputs of all shards.</p>",
            b.groups.len(),
            b.all.len()
        );
    }
    // The problems, by kind, so that the first thing read is what needs action.
    let mut unusable: Vec<String> = vec![];
    let mut failed: Vec<String> = vec![];
    let mut mismatch: Vec<String> = vec![];
    let mut other: Vec<(String, Vec<String>)> = vec![];
    for g in &b.groups {
        let r = &g.result;
        let link = format!("<a href=\"#{}\">{}</a>", anchor(g), title(g));
        if matches!(r.status, GroupStatus::NotConverged | GroupStatus::Failed) {
            failed.push(format!(
                "{link}: {}{}",
                r.status.words(),
                r.reason
                    .as_ref()
                    .map(|x| format!(" — {}", esc(x)))
                    .unwrap_or_default()
            ));
        }
        for row in &r.rows {
            if row.status == RowStatus::Failed && r.status != GroupStatus::Failed {
                unusable.push(format!(
                    "<code>{}</code>: {}",
                    esc(&row.file),
                    esc(row.reason.as_deref().unwrap_or("unknown error"))
                ));
            }
            for w in row
                .warnings
                .iter()
                .filter(|w| w.kind == WarningKind::Mismatch)
            {
                mismatch.push(format!("{link}: {}", esc(&w.text)));
            }
        }
        // Listed above already: the failure or non-convergence, and the traces the model
        // does not explain (their per-channel residual warnings stay in the rig's own
        // section). Every other warning of the rig and of its other traces below.
        let others = r.warnings.iter().chain(
            r.rows
                .iter()
                .filter(|row| row.status != Verdict::Mismatch)
                .flat_map(|row| &row.warnings),
        );
        for w in others {
            if matches!(w.kind, WarningKind::NotConverged | WarningKind::Failed) {
                continue;
            }
            let w = esc(&w.text);
            match other.iter_mut().find(|(t, _)| *t == w) {
                Some((_, gs)) => gs.push(link.clone()),
                None => other.push((w, vec![link.clone()])),
            }
        }
    }
    let outl: Vec<String> = b.outliers.iter().map(|o| esc(&o.text)).collect();
    let other: Vec<String> = other
        .into_iter()
        .map(|(w, gs)| format!("{w} ({})", gs.join(", ")))
        .collect();
    let kinds = [
        ("Traces that could not be used", unusable),
        ("Fits that failed or did not converge", failed),
        ("Traces the model does not explain", mismatch),
        ("Rigs that stand out", outl),
        ("Other warnings", other),
    ];
    if kinds.iter().all(|k| k.1.is_empty()) {
        h.push_str("<div class=\"box\"><b class=\"ok\">No problems found.</b></div>\n");
        return;
    }
    h.push_str("<div class=\"box problems\">\n");
    for (what, items) in kinds {
        if items.is_empty() {
            continue;
        }
        let _ = writeln!(h, "<b>{what} ({})</b><ul>", items.len());
        for p in items {
            let _ = writeln!(h, "<li>{p}</li>");
        }
        h.push_str("</ul>\n");
    }
    h.push_str("</div>\n");
}

fn overview(h: &mut String, b: &Batch) {
    h.push_str(
        "<h2>Rigs at a glance</h2>\n<table>\n<tr><th>group</th><th>status</th>\
                <th>traces used</th><th>position RMSE [µm]</th>",
    );
    for p in &b.settings.fit.free {
        let unit = Rig::info(p).map(|i| i.unit).unwrap_or("");
        let _ = write!(h, "<th>{} [{}] ± 95 %</th>", esc(p), esc(unit));
    }
    h.push_str("</tr>\n");
    for g in &b.groups {
        let r = &g.result;
        let used = r
            .rows
            .iter()
            .filter(|x| x.status != RowStatus::Failed)
            .count();
        let outl = b.outliers_of(&g.plan.id);
        let _ = write!(
            h,
            "<tr><td><a href=\"#{}\">{}</a></td><td>{}</td><td class=\"n\">{used} of {}</td>\
             <td class=\"n\">{}</td>",
            anchor(g),
            esc(&g.plan.id),
            group_status_html(r),
            r.rows.len(),
            sig_opt(
                r.fit
                    .as_ref()
                    .and_then(|f| f.rmse_position_m)
                    .map(|x| x * 1e6),
                3
            )
        );
        for p in &b.settings.fit.free {
            let est = r
                .fit
                .as_ref()
                .and_then(|f| f.params.iter().find(|x| &x.name == p));
            let cell = match est {
                Some(e) => match (e.value, e.ci95) {
                    (Some(v), [Some(lo), Some(hi)]) => numfmt::value_pm(v, 0.5 * (hi - lo)),
                    (Some(v), _) => format!("{} (no interval)", sig(v, 4)),
                    _ => "n/a".into(),
                },
                None => String::new(),
            };
            let class = if outl.iter().any(|o| &o.param == p) {
                "n bad"
            } else {
                "n"
            };
            let _ = write!(h, "<td class=\"{class}\">{cell}</td>");
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table>\n");
}

fn comparison(h: &mut String, b: &Batch) {
    let with_fit: Vec<&LoadedGroup> = b.groups.iter().filter(|g| g.result.fit.is_some()).collect();
    if with_fit.is_empty() {
        return;
    }
    h.push_str(
        "<h2>Parameters across rigs</h2>\n<p class=\"small\">Each row is one group: the dot is \
         the estimate, the whisker its 95 % interval. Red: stands out among the rigs; hollow: \
         the fit did not converge. Dashed green: median of the rigs; dotted grey: start value.</p>\n",
    );
    for p in &b.settings.fit.free {
        let unit = Rig::info(p).map(|i| i.unit).unwrap_or("");
        let start = b.settings.rig.get(p).copied();
        let pts: Vec<Point> = with_fit
            .iter()
            .filter_map(|g| {
                let fit = g.result.fit.as_ref()?;
                let e = fit.params.iter().find(|x| &x.name == p)?;
                Some(Point {
                    group: g.plan.id.clone(),
                    value: e.value?,
                    ci: match e.ci95 {
                        [Some(lo), Some(hi)] => Some((lo, hi)),
                        _ => None,
                    },
                    outlier: b
                        .outliers
                        .iter()
                        .any(|o| o.group == g.plan.id && &o.param == p),
                    unconverged: g.result.status != GroupStatus::Fitted,
                })
            })
            .collect();
        let _ = writeln!(
            h,
            "<figure>{}</figure>",
            plots::comparison(p, unit, start, &pts)
        );
    }
}

fn group_section(h: &mut String, b: &Batch, g: &LoadedGroup) {
    let r = &g.result;
    let _ = writeln!(
        h,
        "<h2 id=\"{}\">{} — {}</h2>",
        anchor(g),
        title(g),
        group_status_html(r)
    );
    if let Some(fit) = &r.fit {
        let _ = writeln!(
            h,
            "<p class=\"small\">{} iterations, {} simulations; the optimiser stopped because: {}.</p>",
            fit.iterations,
            fit.simulations,
            esc(&fit.reason)
        );
    } else if let Some(why) = &r.reason {
        let _ = writeln!(h, "<p class=\"bad\">{}</p>", esc(why));
    }
    let mut warnings: Vec<String> = r.warnings.iter().map(|w| esc(&w.text)).collect();
    warnings.extend(b.outliers_of(&g.plan.id).iter().map(|o| esc(&o.text)));
    for row in &r.rows {
        warnings.extend(row.warnings.iter().map(|w| esc(&w.text)));
    }
    if !warnings.is_empty() {
        h.push_str("<ul class=\"warn\">\n");
        for w in warnings {
            let _ = writeln!(h, "<li>{w}</li>");
        }
        h.push_str("</ul>\n");
    }
    if let Some(fit) = &r.fit {
        selection_table(h, &fit.selection);
        if let Some(d) = &fit.diagnosis {
            diagnosis_section(h, g, d);
        }
    }
    if let Some(fit) = &r.fit {
        h.push_str(
            "<h3>Parameters</h3>\n<table>\n<tr><th>parameter</th><th>meaning</th>\
             <th>estimate</th><th>95 % interval</th><th>± (95 %)</th><th>std. error</th>\
             <th>start</th><th>unit</th></tr>\n",
        );
        for p in &fit.params {
            let meaning = Rig::info(&p.name).map(|i| i.meaning).unwrap_or("");
            let (ci, rel) = match (p.value, p.ci95) {
                (Some(v), [Some(lo), Some(hi)]) => (
                    {
                        let [lo, hi] = numfmt::interval(lo, hi, 4);
                        format!("{lo} … {hi}")
                    },
                    if v != 0.0 {
                        pct(0.5 * (hi - lo) / v.abs())
                    } else {
                        String::new()
                    },
                ),
                _ => ("not identifiable".into(), String::new()),
            };
            let _ = writeln!(
                h,
                "<tr><td><b>{}</b></td><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{ci}</td>\
                 <td class=\"n\">{rel}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
                esc(&p.name),
                esc(meaning),
                match (p.value, p.stderr) {
                    (Some(v), Some(se)) => numfmt::value_to(v, se),
                    (v, _) => sig_opt(v, 5),
                },
                p.stderr.map(|s| sig(s, 3)).unwrap_or_else(|| "∞".into()),
                sig_opt(p.start, 4),
                esc(&p.unit)
            );
        }
        h.push_str("</table>\n");
        per_trace_table(h, &fit.per_trace);
        if fit.correlation_names.len() >= 2 {
            let _ = write!(
                h,
                "<h3>Correlation of the estimates</h3>\n<figure>{}<figcaption>Near ±1: the \
                 traces fix mainly a combination of the two parameters.</figcaption></figure>\n",
                plots::heat_map(&fit.correlation_names, &fit.correlation)
            );
        }
    }
    traces_table(h, g);
    let figs: Vec<_> = g.curves.traces.iter().collect();
    if !figs.is_empty() {
        h.push_str("<h3>Measured and simulated</h3>\n");
        if r.fit.is_some() {
            h.push_str(
                "<p class=\"small\">Simulated: the trace's recorded throttle replayed with the \
                 fitted rig.</p>\n",
            );
        }
    }
    for (i, tc) in figs.iter().enumerate() {
        if i == OPEN_FIGURES {
            let _ = writeln!(
                h,
                "<details><summary>{} more traces</summary>",
                figs.len() - OPEN_FIGURES
            );
        }
        let note = tc
            .note
            .as_ref()
            .map(|n| format!(" — <span class=\"warn\">{}</span>", esc(n)))
            .unwrap_or_default();
        let _ = writeln!(
            h,
            "<figure><figcaption><code>{}</code>{note}</figcaption>{}</figure>",
            esc(&tc.file),
            plots::trace_figure(tc)
        );
    }
    if figs.len() > OPEN_FIGURES {
        h.push_str("</details>\n");
    }
}

/// Where a flagged fit misses: the diagnosis line and the residual figure of its worst
/// trace and channel, the phase of the motion marked (docs/effects.md, "When the model
/// still lacks something").
fn diagnosis_section(h: &mut String, g: &LoadedGroup, d: &crate::fit::diagnose::Diagnosis) {
    let _ = writeln!(h, "<h3>Diagnosis</h3>\n<p>{}</p>", esc(&d.line()));
    let tc = g
        .curves
        .traces
        .iter()
        .find(|tc| d.worst.trace.ends_with(&tc.file) || tc.file.ends_with(&d.worst.trace));
    if let Some(tc) = tc {
        let _ = writeln!(
            h,
            "<figure><figcaption><code>{}</code>: {} residual, the {} phase in the second \
             colour</figcaption>{}</figure>",
            esc(&tc.file),
            esc(&d.worst.channel),
            esc(d.worst.phase.name()),
            plots::diagnosis_figure(tc, d)
        );
    }
}

/// The structures `--select` compared for a rig, in the order fitted, the chosen one
/// marked (the same table `fit --select` prints): each candidate's score statistic, and
/// which candidates the screen left unfitted.
fn selection_table(h: &mut String, rows: &[crate::fit::SelectionRow]) {
    if rows.is_empty() {
        return;
    }
    h.push_str(
        "<h3>Structure selection</h3>\n<table>\n<tr><th>structure</th><th>k</th>\
         <th>cost</th><th>residual variance</th><th>AICc</th><th>BIC</th>\
         <th>likelihood ratio (1 % critical)</th><th>score (1 % critical)</th>\
         <th>chosen</th></tr>\n",
    );
    let pair = |v: f64, c: f64, d: usize| {
        if v.is_finite() {
            format!("{} ({})", sig(v, d), sig(c, 3))
        } else {
            String::new()
        }
    };
    let num = |v: f64, d: usize| {
        if v.is_finite() {
            sig(v, d)
        } else {
            String::new()
        }
    };
    for r in rows {
        let _ = writeln!(
            h,
            "<tr><td><code>{}</code></td><td class=\"n\">{}</td><td class=\"n\">{}</td>\
             <td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td>\
             <td class=\"n\">{}</td><td class=\"n\">{}</td><td>{}</td></tr>",
            esc(&r.structure),
            r.n_params,
            num(r.cost, 6),
            num(r.residual_variance, 4),
            num(r.aicc, 8),
            num(r.bic, 8),
            pair(r.lrt, r.lrt_crit_1pct, 4),
            pair(r.score, r.score_crit_1pct, 4),
            if r.chosen {
                "<b class=\"ok\">chosen</b>"
            } else if !r.fitted {
                "not fitted (screened)"
            } else if !r.at_optimum {
                "<span class=\"bad\">did not converge to its optimum: excluded</span>"
            } else {
                ""
            }
        );
    }
    h.push_str("</table>\n");
}

fn traces_table(h: &mut String, g: &LoadedGroup) {
    const CH: [Channel; 5] = Channel::FITTED;
    h.push_str("<h3>Traces</h3>\n<table>\n<tr><th>file</th><th>status</th><th>samples</th>");
    for c in CH {
        let (_, unit) = c.display_unit();
        let _ = write!(h, "<th>RMSE {c} [{unit}]</th>");
    }
    let (_, pu) = Channel::Position.display_unit();
    let _ = writeln!(
        h,
        "<th>noise position [{pu}]</th><th>pressure sensor offsets</th><th>note</th></tr>"
    );
    for row in &g.result.rows {
        let _ = write!(
            h,
            "<tr><td><code>{}</code>{}</td><td>{}</td><td class=\"n\">{}</td>",
            esc(&row.file),
            match (row.role.as_deref(), row.weight) {
                (Some("validation"), _) => " (validation)".to_string(),
                (Some("excluded"), _) => " (excluded from the fit)".to_string(),
                (_, Some(w)) => format!(" (weight {})", sig(w, 3)),
                _ => String::new(),
            },
            row_status_html(row.status),
            row.n_samples.map(|n| n.to_string()).unwrap_or_default()
        );
        for c in CH {
            let (k, _) = c.display_unit();
            let v = row.rmse.get(c.name()).copied().flatten();
            let _ = write!(
                h,
                "<td class=\"n\">{}</td>",
                v.map(|v| sig(v * k, 3)).unwrap_or_default()
            );
        }
        let (k, _) = Channel::Position.display_unit();
        let noise = row.noise.get(Channel::Position.name()).copied().flatten();
        let note = match (&row.reason, row.status) {
            (Some(r), RowStatus::Failed) => esc(r),
            _ => String::new(),
        };
        let _ = writeln!(
            h,
            "<td class=\"n\">{}</td><td>{}</td><td>{note}</td></tr>",
            noise.map(|v| sig(v * k, 3)).unwrap_or_default(),
            esc(&offsets_cell(row))
        );
    }
    h.push_str("</table>\n");
}

/// The constants the fit eliminated from a trace's pressure channels (measured − model):
/// a sensor kPa off is a mis-zeroed or drifting transducer, which the RMSEs cannot show.
/// In kPa, to the decimal place of the first significant digit of the largest standard
/// error `σ/√n` among them (σ the channel's noise level), so an offset within its noise
/// reads `0.00`: `p_h1 -1.64, p_h2 -1.33, p_p1 -0.14, p_p2 0.23 kPa`.
fn offsets_cell(row: &Row) -> String {
    let n = row.n_samples.unwrap_or(0).max(1) as f64;
    let mut stderr: f64 = 0.0;
    let mut values = vec![];
    for (c, v) in &row.sensor_offset {
        let Some(v) = *v else { continue };
        if let Some(sigma) = row.noise.get(c).copied().flatten() {
            stderr = stderr.max(sigma / n.sqrt());
        }
        values.push((c, v));
    }
    if values.is_empty() {
        return String::new();
    }
    let decimals = if stderr > 0.0 {
        (-(stderr / 1e3).log10().floor()).clamp(0.0, 6.0) as usize
    } else {
        3
    };
    let list: Vec<String> = values
        .iter()
        .map(|(c, v)| {
            let s = format!("{:.decimals$}", v / 1e3);
            // -0.00 is 0.00
            let s = if s
                .trim_start_matches('-')
                .chars()
                .all(|d| d == '0' || d == '.')
            {
                s.trim_start_matches('-').to_string()
            } else {
                s
            };
            format!("{c} {s}")
        })
        .collect();
    format!("{} kPa", list.join(", "))
}

fn reproduce(h: &mut String, b: &Batch) {
    let s = &b.settings;
    let mut cmd = format!(
        "pneuhyd calibrate DIR {}",
        crate::fit::FitSettingsPatch::record(&s.fit).shell_line()
    );
    let o = &s.overrides;
    for (flag, texts) in [
        ("--valve", &o.valve),
        ("--chambers", &o.chambers),
        ("--meta", &o.meta),
    ] {
        for t in texts {
            let _ = write!(cmd, " {flag} '{}'", t.replace('\'', r"'\''"));
        }
    }
    if let Some(m) = &s.map {
        let _ = write!(cmd, " --map '{m}'");
    }
    cmd.push_str(&input_flags(&s.input));
    let reference = Rig::reference();
    for (k, v) in &s.rig {
        if reference.get(k) != Some(*v) {
            let _ = write!(cmd, " --set {k}={v}");
        }
    }
    cmd.push_str(" --out OUTDIR");
    let _ = write!(
        h,
        "<h2>Reproducing this report</h2>\n<p>pneuhyd {}; settings SHA-256 <code>{}</code>. \
         The equivalent command (start values that differ from the reference rig as \
         <code>--set</code>):</p>\n<pre>{}</pre>\n<details><summary>settings (JSON)</summary>\
         <pre>{}</pre></details>\n",
        esc(&b.version),
        esc(&b.settings_sha256),
        esc(&cmd),
        esc(&serde_json::to_string_pretty(s).unwrap_or_default())
    );
    let _ = write!(
        h,
        "<p>Or rerun it from the job file written beside this report: \
         <code>pneuhyd calibrate DIR --out OUTDIR --job job.toml</code>.</p>\n\
         <details><summary>job.toml</summary><pre>{}</pre></details>\n",
        esc(&s.job_file())
    );
    h.push_str(
        "<details><summary>input files (SHA-256, check with <code>sha256sum</code>)</summary>\
         \n<table>\n<tr><th>group</th><th>file</th><th>bytes</th><th>SHA-256</th></tr>\n",
    );
    for g in &b.groups {
        for f in &g.inputs.files {
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td><code>{}</code></td><td class=\"n\">{}</td><td><code>{}</code></td></tr>",
                esc(&g.plan.id),
                esc(&f.file),
                f.bytes,
                if f.sha256.is_empty() { "unreadable" } else { &f.sha256 }
            );
        }
    }
    h.push_str("</table>\n<p class=\"small\">Group keys (resume): ");
    let keys: Vec<String> = b
        .groups
        .iter()
        .map(|g| {
            format!(
                "{} <code>{}</code>",
                esc(&g.plan.id),
                short_key(&g.inputs.key)
            )
        })
        .collect();
    h.push_str(&keys.join("; "));
    h.push_str("</p></details>\n");
}

/// The first 16 characters of a content key, for display. A key read back from a
/// hand-edited inputs.json may be shorter or hold any characters: cut on characters.
fn short_key(key: &str) -> String {
    key.chars().take(16).collect()
}

/// The `--pattern`, `--group-by`, `--format` and dialect flags of non-default input
/// settings, as they would be typed (so the command above reproduces the run).
fn input_flags(i: &super::input::InputSettings) -> String {
    let mut f = String::new();
    for p in &i.patterns {
        let _ = write!(f, " --pattern '{p}'");
    }
    if i.group_by != super::input::GroupBy::Metadata {
        let _ = write!(f, " --group-by {}", i.group_by.name());
    }
    if let Some(fmt) = i.format {
        let _ = write!(f, " --format {}", fmt.name());
    }
    let d = &i.dialect;
    if let Some(c) = d.delimiter {
        match c {
            '\t' => f.push_str(" --delimiter tab"),
            ' ' => f.push_str(" --delimiter space"),
            c => {
                let _ = write!(f, " --delimiter '{c}'");
            }
        }
    }
    if d.decimal_comma {
        f.push_str(" --decimal-comma");
    }
    if d.skip_lines > 0 {
        let _ = write!(f, " --skip-lines {}", d.skip_lines);
    }
    if let Some(c) = d.comment {
        let _ = write!(f, " --comment '{c}'");
    }
    if let Some(cols) = &d.columns {
        let _ = write!(f, " --columns {}", cols.join(","));
    }
    f
}

/// The values of each parameter that differs by trace, with their mean and spread
/// (docs/effects.md, "Per-trace parameters").
fn per_trace_table(
    h: &mut String,
    per: &std::collections::BTreeMap<String, crate::fit::vocabulary::records::PerTraceParam>,
) {
    for (name, p) in per {
        let _ = writeln!(
            h,
            "<h3>{} per trace ({})</h3>\n<table>\n<tr><th>trace</th><th>oil temperature</th>\
             <th>estimate</th><th>95 % interval</th><th>std. error</th><th>unit</th></tr>",
            esc(name),
            if p.kind == "thermal" {
                "thermal law"
            } else {
                "fitted per trace"
            }
        );
        for t in &p.traces {
            let [lo, hi] = numfmt::interval(t.ci95[0], t.ci95[1], 4);
            let _ = writeln!(
                h,
                "<tr><td>{}</td><td class=\"n\">{}</td><td class=\"n\">{}</td><td class=\"n\">{lo} … {hi}</td>\
                 <td class=\"n\">{}</td><td>{}</td></tr>",
                esc(&t.source),
                t.oil_temp_c.map_or("–".to_string(), |c| format!("{} °C", sig(c, 4))),
                numfmt::value_to(t.value, t.stderr),
                sig(t.stderr, 3),
                esc(&p.unit)
            );
        }
        let _ = writeln!(
            h,
            "</table>\n<p>mean {} ± {} {}; spread (sd across traces) {} ± {}; homogeneity χ² {} on {} dof (1 % critical {}).</p>",
            numfmt::value_to(p.mean, p.mean_stderr),
            sig(p.mean_stderr, 2),
            esc(&p.unit),
            sig(p.sd, 3),
            sig(p.sd_stderr, 2),
            sig(p.homogeneity, 4),
            p.homogeneity_dof,
            sig(p.homogeneity_crit_1pct, 4)
        );
    }
}
