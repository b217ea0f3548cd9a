//! The fleet page (`OUTDIR/fleet.html`, written by `calibrate --population` beside
//! population.json): per parameter, every rig's estimate with its 95 % interval over the
//! population's density; the population table; the outlier table. Self-contained (inline
//! SVG drawn with plotters, as the batch report's plots), deterministic bytes.

use crate::error::InputError;
use crate::numfmt::sig;
use crate::plot::color;
use crate::population::json::PopulationFile;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn perr(e: impl std::fmt::Display) -> InputError {
    InputError::new(format!("fleet page: {e}"))
}

/// One parameter's panel: rig `k` on row `k + 1`, its estimate and 95 % interval (the
/// flagged rigs in the second colour), the population density scaled to the rows.
fn panel(pop: &PopulationFile, name: &str) -> Result<String, InputError> {
    let q = &pop.params[name];
    let rigs: Vec<(&String, f64, f64, f64, bool)> = pop
        .rigs
        .iter()
        .filter_map(|(r, v)| {
            v.params.get(name).map(|x| {
                let h = 1.96 * x.own_stderr;
                (r, x.own, x.own - h, x.own + h, v.outlier.flag)
            })
        })
        .collect();
    let n = rigs.len().max(1) as f64;
    // the population's 99.9 % range and the rigs' values
    let (lo_p, hi_p) = if q.log_space {
        (q.mean * (-3.3 * q.sd).exp(), q.mean * (3.3 * q.sd).exp())
    } else {
        (q.mean - 3.3 * q.sd, q.mean + 3.3 * q.sd)
    };
    let mut x0 = lo_p;
    let mut x1 = hi_p;
    for &(_, v, _, _, _) in &rigs {
        x0 = x0.min(v);
        x1 = x1.max(v);
    }
    if x1.partial_cmp(&x0) != Some(std::cmp::Ordering::Greater) {
        x1 = x0 + 1.0;
    }
    let pad = 0.05 * (x1 - x0);
    let (x0, x1) = (x0 - pad, x1 + pad);
    let density = |x: f64| -> f64 {
        if q.sd <= 0.0 {
            return 0.0;
        }
        if q.log_space {
            if x <= 0.0 {
                return 0.0;
            }
            let z = (x / q.mean).ln() / q.sd;
            (-0.5 * z * z).exp() / x
        } else {
            let z = (x - q.mean) / q.sd;
            (-0.5 * z * z).exp()
        }
    };
    let grid: Vec<f64> = (0..=200)
        .map(|i| x0 + (x1 - x0) * i as f64 / 200.0)
        .collect();
    let peak = grid.iter().map(|&x| density(x)).fold(0.0, f64::max);
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (640, 90 + 14 * rigs.len() as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(perr)?;
        let unit = if q.unit == "-" {
            String::new()
        } else {
            format!(" [{}]", q.unit)
        };
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{name}: rigs' estimates (95 %) and the population"),
                ("sans-serif", 14),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(x0..x1, 0.0..n + 1.0)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc(format!("{name}{unit}"))
            .y_desc("rig")
            .y_labels(0)
            .x_labels(6)
            .x_label_formatter(&|v| sig(*v, 3))
            .draw()
            .map_err(perr)?;
        if peak > 0.0 {
            chart
                .draw_series(LineSeries::new(
                    grid.iter().map(|&x| (x, density(x) / peak * n)),
                    color(2).stroke_width(2),
                ))
                .map_err(perr)?;
        }
        for (k, &(_, v, lo, hi, flag)) in rigs.iter().enumerate() {
            let y = k as f64 + 1.0;
            let c = if flag { color(1) } else { color(0) };
            chart
                .draw_series(LineSeries::new(
                    vec![(lo.max(x0), y), (hi.min(x1), y)],
                    c.stroke_width(2),
                ))
                .map_err(perr)?;
            chart
                .draw_series(std::iter::once(Circle::new((v, y), 3, c.filled())))
                .map_err(perr)?;
        }
        root.present().map_err(perr)?;
    }
    Ok(text)
}

/// Writes `out/fleet.html` atomically.
pub fn write(out: &Path, pop: &PopulationFile) -> Result<(), InputError> {
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>pneuhyd fleet</title>\
<style>body{{font-family:sans-serif;margin:1.5em;max-width:70em}}table{{border-collapse:collapse}}\
td,th{{border:1px solid #ccc;padding:2px 6px;text-align:left}}.odd{{color:#d55e00}}</style></head><body>\n\
<h1>Fleet: {} rigs, {} flagged</h1>\n<p>Two-stage EM with each rig's own uncertainty ({} covariance, {} iterations); \
outlier check {} at p &lt; {}. Method: docs/fleet.md. Blue: a rig and its 95 % interval; \
vermillion: a flagged rig; green: the population's density.</p>\n",
        pop.rigs.len(),
        pop.outliers.len(),
        pop.method.covariance,
        pop.method.iterations,
        pop.method.outlier_check,
        sig(pop.method.threshold, 2)
    );
    h.push_str("<h2>Population</h2>\n<table><tr><th>parameter</th><th>centre</th><th>95 %</th><th>spread</th><th>95 %</th><th>rigs</th><th>shrinkage</th></tr>\n");
    for (name, q) in &pop.params {
        let (c, s) = if q.log_space {
            ("median", "sd of ln")
        } else {
            ("mean", "sd")
        };
        let [mean, mean_lo, mean_hi, sd, sd_lo, sd_hi, shrinkage] = shown(q);
        let _ = writeln!(
            h,
            "<tr><td>{name}</td><td>{c} {mean} {}</td><td>[{mean_lo}, {mean_hi}]</td><td>{s} {sd}</td><td>[{sd_lo}, {sd_hi}]</td><td>{}</td><td>{shrinkage}</td></tr>",
            esc(&q.unit),
            q.n_rigs,
        );
    }
    h.push_str("</table>\n<h2>Outliers</h2>\n");
    if pop.outliers.is_empty() {
        h.push_str("<p>No rig is off the population.</p>\n");
    } else {
        h.push_str("<table><tr><th>rig</th><th>d²</th><th>p</th><th>what makes it odd</th></tr>\n");
        for r in &pop.outliers {
            let o = &pop.rigs[r].outlier;
            let why: Vec<String> = o.parameters.iter().map(|p| esc(&p.text)).collect();
            let _ = writeln!(
                h,
                "<tr class=\"odd\"><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(r),
                sig(o.score, 3),
                sig(o.p_value, 2),
                why.join("; ")
            );
        }
        h.push_str("</table>\n");
    }
    if !pop.excluded.is_empty() {
        h.push_str("<h2>Left out</h2>\n<ul>\n");
        for e in &pop.excluded {
            let _ = writeln!(h, "<li>{}: {}</li>", esc(&e.rig), esc(&e.why));
        }
        h.push_str("</ul>\n");
    }
    h.push_str("<h2>Distributions</h2>\n");
    for name in pop.params.keys() {
        h.push_str(&panel(pop, name)?);
        h.push('\n');
    }
    h.push_str("<h2>One law for the fleet</h2>\n<p>The fraction of the fleet a law stops inside the band: \
<code>pneuhyd design</code> on this population.json with a Monte-Carlo check (docs/fleet.md, \"One law for the fleet\").</p>\n</body></html>\n");
    crate::trace::write_atomic(&out.join("fleet.html"), h.as_bytes())?;
    link_from_report(out)
}

/// The paragraph report.html gets once the fleet page exists beside it.
const REPORT_LINK: &str = "<p><b>Fleet:</b> <a href=\"fleet.html\">the population of these \
rigs</a> (spreads, each rig's estimate against them, outliers; docs/fleet.md).</p>\n";

/// Adds the link to the fleet page under report.html's title (the report is written with
/// the batch, before the population step), once; a directory without a report (the
/// population of other directories' fits) is left as it is.
fn link_from_report(out: &Path) -> Result<(), InputError> {
    let path = out.join("report.html");
    let Ok(html) = std::fs::read_to_string(&path) else {
        return Ok(());
    };
    const TITLE: &str = "<h1>Calibration report</h1>\n";
    if html.contains(REPORT_LINK) || !html.contains(TITLE) {
        return Ok(());
    }
    let linked = html.replacen(TITLE, &format!("{TITLE}{REPORT_LINK}"), 1);
    crate::trace::write_atomic(&path, linked.as_bytes())
}
/// A population parameter's numbers with the digits each supports, as the fleet page and
/// the command line show them: centre, its 95 % interval, spread, its 95 % interval,
/// shrinkage (centres to 4 digits, spreads and shrinkage to 2).
pub fn shown(q: &crate::population::json::PopParam) -> [String; 7] {
    [
        sig(q.mean, 4),
        sig(q.mean_ci95[0], 4),
        sig(q.mean_ci95[1], 4),
        sig(q.sd, 2),
        sig(q.sd_ci95[0], 2),
        sig(q.sd_ci95[1], 2),
        sig(q.shrinkage, 2),
    ]
}

/// `calibrate --population` / `--population-from`: reads the FIT.json of the calibrated
/// OUTDIRs `from`, estimates the population and writes `out/population.json` and the
/// fleet page `out/fleet.html`; the population and the number of FIT.json read. Shared
/// by the CLI and the Python package.
pub fn estimate_and_write(
    from: &[std::path::PathBuf],
    out: &std::path::Path,
) -> Result<(PopulationFile, usize), InputError> {
    let records = crate::population::input::read_fleet(from)?;
    let p = crate::population::estimate(&records)?;
    std::fs::create_dir_all(out)
        .map_err(|e| InputError::new(format!("{}: cannot create: {e}", out.display())))?;
    crate::population::json::write(&out.join("population.json"), &p)?;
    write(out, &p)?;
    Ok((p, records.len()))
}
