//! The report's figures as SVG text, to be inlined in the HTML (no files, no network).
//!
//! Time series (measured vs simulated, residuals) are drawn with plotters' SVG backend into
//! a `String`; the correlation heat map and the cross-rig comparison are plain SVG written
//! here, because they are tables of shapes rather than charts with axes to fit. Every
//! figure is a pure function of the stored numbers, so the same batch gives the same bytes.

use super::fmt::sig;
use super::store::{ChannelCurve, TraceCurves};
use crate::plot::legend;
use crate::stats::median;
use crate::trace::Channel;
use plotters::prelude::*;
use std::fmt::Write as _;

/// Removes the one namespace URL plotters writes: inline SVG in HTML does not need it, and
/// the report then contains no URL at all (the render test checks that).
fn inline(svg: String) -> String {
    svg.replacen(" xmlns=\"http://www.w3.org/2000/svg\"", "", 1)
}

/// Escapes text for HTML and SVG.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '&' => out.push_str("&amp;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// Consecutive runs of measured points, so that gaps are not bridged by a line.
fn runs(t: &[f64], v: &[Option<f64>], scale: f64) -> Runs {
    let mut out: Runs = vec![];
    let mut cur = vec![];
    for (t, v) in t.iter().zip(v) {
        match v {
            Some(v) if v.is_finite() => cur.push((*t, v * scale)),
            _ => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return None;
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        (lo.abs() * 0.05).max(1e-9)
    };
    Some((lo - pad, hi + pad))
}

/// Per series colour index: the measured curve's light colour and the simulated one's
/// dark colour of the same hue.
const COLOURS: [(RGBColor, RGBColor); 5] = [
    (RGBColor(140, 170, 230), RGBColor(20, 50, 140)),
    (RGBColor(240, 160, 150), RGBColor(170, 30, 30)),
    (RGBColor(150, 210, 150), RGBColor(20, 120, 40)),
    (RGBColor(220, 180, 240), RGBColor(110, 40, 150)),
    (RGBColor(240, 200, 120), RGBColor(170, 100, 0)),
];

/// Measured − simulated per sample of a channel (`None` where either is missing), less
/// the mean over the samples where `offset_free` (a pressure channel, whose constant
/// sensor offset the fits eliminate).
fn residuals(c: &ChannelCurve, offset_free: bool) -> Vec<Option<f64>> {
    let mut r: Vec<Option<f64>> = c
        .measured
        .iter()
        .zip(&c.simulated)
        .map(|(m, s)| Some((*m)? - (*s)?))
        .collect();
    let fin: Vec<f64> = r.iter().flatten().copied().collect();
    if offset_free && !fin.is_empty() {
        let mean = fin.iter().sum::<f64>() / fin.len() as f64;
        r.iter_mut().flatten().for_each(|x| *x -= mean);
    }
    r
}

type Res<T> = Result<T, Box<dyn std::error::Error>>;

/// Polyline pieces of one signal (split at gaps).
type Runs = Vec<Vec<(f64, f64)>>;

struct Panel<'a> {
    title: String,
    y_desc: &'a str,
    /// (label, colour index, measured runs, simulated runs)
    series: Vec<(String, usize, Runs, Runs)>,
}

/// A panel's chart frame, legend rows and data polylines (`None`: the panel has no data).
struct Layout<'a> {
    frame: legend::Frame<'a>,
    entries: Vec<legend::Entry>,
    lines: Vec<Vec<(f64, f64)>>,
}

fn layout<'a>(p: &'a Panel, x: (f64, f64)) -> Option<Layout<'a>> {
    let all = p
        .series
        .iter()
        .flat_map(|s| s.2.iter().chain(s.3.iter()))
        .flat_map(|r| r.iter().map(|pt| pt.1));
    let (y0, y1) = range(all)?;
    Some(Layout {
        frame: legend::Frame {
            caption: &p.title,
            caption_size: 14,
            y_label_area: 64,
            x,
            y: (y0, y1),
        },
        entries: p
            .series
            .iter()
            .filter(|s| !s.0.is_empty())
            .map(|s| legend::Entry {
                label: s.0.clone(),
                color: COLOURS[s.1 % 5].1,
                width: 2,
            })
            .collect(),
        lines: p
            .series
            .iter()
            .flat_map(|s| s.2.iter().chain(s.3.iter()).cloned())
            .collect(),
    })
}

/// The legend placement of a panel of `dim` px with at least `min_room` px right of its
/// plot (`None`: no legend).
fn placement(l: &Layout, dim: (u32, u32), min_room: u32) -> Res<Option<(u32, legend::Rect)>> {
    if l.entries.is_empty() {
        return Ok(None);
    }
    Ok(Some(legend::place(
        &l.frame, dim, &l.entries, &l.lines, min_room,
    )?))
}

/// Draws panel `p` on `area` with `room` px kept free right of the plot (the room the
/// figure's widest outside legend needs, so that the stacked time axes line up).
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    p: &Panel,
    x: (f64, f64),
    room: u32,
) -> Res<()>
where
    DB::ErrorType: 'static,
{
    let Some(l) = layout(p, x) else {
        area.draw(&Text::new(
            format!("{}: no data", p.title),
            (60, 20),
            ("sans-serif", 13),
        ))?;
        return Ok(());
    };
    let placed = placement(&l, area.dim_in_pixel(), room)?;
    let mut chart = l.frame.build(area, placed.map_or(room, |p| p.0))?;
    chart
        .configure_mesh()
        .x_desc("time [s]")
        .y_desc(p.y_desc)
        .label_style(("sans-serif", 11))
        .max_light_lines(0)
        .bold_line_style(RGBColor(232, 232, 232))
        .draw()?;
    for (_, ci, meas, sim) in &p.series {
        let (mc, sc) = COLOURS[ci % 5];
        for run in meas {
            chart.draw_series(LineSeries::new(run.clone(), mc.stroke_width(3)))?;
        }
        for run in sim {
            chart.draw_series(LineSeries::new(run.clone(), sc.stroke_width(1)))?;
        }
    }
    if let Some((_, r)) = placed {
        legend::draw(area, r, &l.entries)?;
    }
    Ok(())
}

/// The figure of one trace: position, pressures, position residual and pressure
/// residuals against time (the panels of the channels it has).
pub fn trace_figure(tc: &TraceCurves) -> String {
    let mut buf = String::new();
    match draw_trace(&mut buf, tc) {
        Ok(()) => inline(buf),
        Err(e) => format!(
            "<p class=\"warn\">figure not drawn: {}</p>",
            esc(&e.to_string())
        ),
    }
}

fn draw_trace(buf: &mut String, tc: &TraceCurves) -> Res<()> {
    let Some(x) = range(tc.t.iter().copied()) else {
        return Err("the trace has no samples".into());
    };
    let x = (tc.t[0], x.1.max(tc.t[0] + 1e-9));
    let ch = |name: &str| tc.channels.iter().find(|c| c.name == name);
    let pressures: Vec<&ChannelCurve> = Channel::PRESSURES
        .iter()
        .filter_map(|c| ch(c.name()))
        .collect();
    let mut panels = vec![];
    if let Some(pos) = ch(Channel::Position.name()) {
        panels.push(Panel {
            title: "position (light: measured, dark: simulated)".into(),
            y_desc: "y [mm]",
            series: vec![(
                "".into(),
                0,
                runs(&tc.t, &pos.measured, 1e3),
                runs(&tc.t, &pos.simulated, 1e3),
            )],
        });
        if !pos.simulated.is_empty() {
            let resid: Vec<Option<f64>> = pos
                .measured
                .iter()
                .zip(&pos.simulated)
                .map(|(m, s)| Some((*m)? - (*s)?))
                .collect();
            panels.push(Panel {
                title: "position residual (measured − simulated)".into(),
                y_desc: "Δy [µm]",
                series: vec![("".into(), 0, vec![], runs(&tc.t, &resid, 1e6))],
            });
        }
    }
    if !pressures.is_empty() {
        panels.insert(
            1.min(panels.len()),
            Panel {
                title: "pressures (light: measured, dark: simulated)".into(),
                y_desc: "p [bar abs]",
                series: pressures
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        (
                            c.name.clone(),
                            i + 1,
                            runs(&tc.t, &c.measured, 1e-5),
                            runs(&tc.t, &c.simulated, 1e-5),
                        )
                    })
                    .collect(),
            },
        );
    }
    // Pressure residuals, measured − simulated less each channel's mean over the plotted
    // samples: the batch's fits eliminate a constant sensor offset per pressure channel
    // and trace, and this is (to the sampling of the plot) that offset.
    let with_sim: Vec<&&ChannelCurve> = pressures
        .iter()
        .filter(|c| !c.simulated.is_empty())
        .collect();
    if !with_sim.is_empty() {
        panels.push(Panel {
            title: "pressure residuals (measured − simulated, sensor offsets eliminated)".into(),
            y_desc: "Δp [kPa]",
            series: with_sim
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let r = residuals(c, true);
                    (c.name.clone(), i + 1, vec![], runs(&tc.t, &r, 1e-3))
                })
                .collect(),
        });
    }
    if panels.is_empty() {
        return Err("no channel to plot".into());
    }
    let h = 230 * panels.len() as u32;
    let root = SVGBackend::with_string(buf, (860, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len(), 1));
    // The room the widest outside legend needs, kept on every panel: one time axis.
    let mut room = 0;
    for (a, p) in areas.iter().zip(&panels) {
        if let Some(l) = layout(p, x) {
            room = room.max(placement(&l, a.dim_in_pixel(), 0)?.map_or(0, |p| p.0));
        }
    }
    for (a, p) in areas.iter().zip(&panels) {
        draw_panel(a, p, x, room)?;
    }
    root.present()?;
    Ok(())
}

/// The residual of a flagged fit's worst channel over its trace, the stretch with the
/// largest structured residual (its phase of the motion) drawn over it in a second
/// colour: the figure of [`crate::fit::diagnose::Diagnosis`]. Pressures are shown less
/// their mean, as in [`trace_figure`] (the fit eliminates a constant sensor offset).
pub fn diagnosis_figure(tc: &TraceCurves, d: &crate::fit::diagnose::Diagnosis) -> String {
    let mut buf = String::new();
    match draw_diagnosis(&mut buf, tc, d) {
        Ok(()) => inline(buf),
        Err(e) => format!(
            "<p class=\"warn\">figure not drawn: {}</p>",
            esc(&e.to_string())
        ),
    }
}

fn draw_diagnosis(
    buf: &mut String,
    tc: &TraceCurves,
    d: &crate::fit::diagnose::Diagnosis,
) -> Res<()> {
    let w = &d.worst;
    let c = tc
        .channels
        .iter()
        .find(|c| c.name == w.channel && !c.simulated.is_empty())
        .ok_or("the worst channel has no simulated curve")?;
    let channel = Channel::from_name(&c.name).ok_or("unknown channel")?;
    let (factor, unit) = channel.display_unit();
    let r = residuals(c, channel.is_pressure());
    let Some(t_first) = tc.t.first().copied() else {
        return Err("the trace has no samples".into());
    };
    let inside: Vec<Option<f64>> =
        tc.t.iter()
            .zip(&r)
            .map(|(t, v)| (*v).filter(|_| (w.t0..=w.t1).contains(&(t - t_first))))
            .collect();
    let x = range(tc.t.iter().copied()).ok_or("the trace has no samples")?;
    let y_desc = format!("Δ{} [{unit}]", c.name);
    let panel = Panel {
        title: format!("{} residual (measured − simulated)", c.name),
        y_desc: &y_desc,
        series: vec![
            ("whole run".into(), 0, vec![], runs(&tc.t, &r, factor)),
            (
                format!(
                    "{} phase, {:.1}× white noise's structure",
                    w.phase.name(),
                    w.structure
                ),
                1,
                vec![],
                runs(&tc.t, &inside, factor),
            ),
        ],
    };
    let root = SVGBackend::with_string(buf, (860, 260)).into_drawing_area();
    root.fill(&WHITE)?;
    let room = layout(&panel, x)
        .map(|l| placement(&l, root.dim_in_pixel(), 0))
        .transpose()?
        .flatten()
        .map_or(0, |p| p.0);
    draw_panel(&root, &panel, (x.0, x.1.max(x.0 + 1e-9)), room)?;
    root.present()?;
    Ok(())
}

/// The correlation matrix as a heat map: blue negative, white zero, red positive, the
/// value written in each cell; grey where the fitter gave no finite value.
pub fn heat_map(names: &[String], m: &[Vec<Option<f64>>]) -> String {
    let n = names.len();
    let cell = 56.0;
    let label_w = 10.0 + 8.0 * names.iter().map(|s| s.chars().count()).max().unwrap_or(1) as f64;
    let (w, h) = (
        label_w + cell * n as f64 + 10.0,
        label_w + cell * n as f64 + 10.0,
    );
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" role=\"img\" \
         aria-label=\"correlation matrix\" font-family=\"sans-serif\" font-size=\"12\">"
    );
    for (i, name) in names.iter().enumerate() {
        let c = label_w + cell * (i as f64 + 0.5);
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{c}\" text-anchor=\"end\" dominant-baseline=\"middle\">{}</text>",
            label_w - 6.0,
            esc(name)
        );
        let _ = write!(
            s,
            "<text x=\"{c}\" y=\"{}\" text-anchor=\"start\" transform=\"rotate(-45 {c} {})\">{}</text>",
            label_w - 6.0,
            label_w - 6.0,
            esc(name)
        );
    }
    for i in 0..n {
        for j in 0..n {
            let v = m.get(i).and_then(|r| r.get(j)).copied().flatten();
            let (x, y) = (label_w + cell * j as f64, label_w + cell * i as f64);
            let (fill, text, ink) = match v {
                None => ("rgb(200,200,200)".to_string(), "n/a".to_string(), "black"),
                Some(r) => {
                    let a = r.clamp(-1.0, 1.0).abs();
                    let fade = |c: f64| (255.0 - a * (255.0 - c)).round() as u8;
                    let fill = if r >= 0.0 {
                        format!("rgb({},{},{})", fade(200.0), fade(30.0), fade(30.0))
                    } else {
                        format!("rgb({},{},{})", fade(30.0), fade(70.0), fade(200.0))
                    };
                    (
                        fill,
                        format!("{r:.2}"),
                        if a > 0.6 { "white" } else { "black" },
                    )
                }
            };
            let _ = write!(
                s,
                "<rect x=\"{x}\" y=\"{y}\" width=\"{cell}\" height=\"{cell}\" fill=\"{fill}\" \
                 stroke=\"white\"/><text x=\"{}\" y=\"{}\" text-anchor=\"middle\" \
                 dominant-baseline=\"middle\" fill=\"{ink}\">{text}</text>",
                x + cell / 2.0,
                y + cell / 2.0
            );
        }
    }
    s.push_str("</svg>");
    s
}

/// One rig's value of a parameter for [`comparison`].
pub struct Point {
    /// Group id.
    pub group: String,
    /// Estimate.
    pub value: f64,
    /// 95 % interval (whisker), if finite.
    pub ci: Option<(f64, f64)>,
    /// Drawn in red and bold: an outlier among the rigs.
    pub outlier: bool,
    /// Drawn hollow: the fit did not converge.
    pub unconverged: bool,
}

/// "Nice" tick values covering `[lo, hi]`.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = hi - lo;
    if span <= 0.0 || !span.is_finite() {
        return vec![lo];
    }
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| span / s <= 6.0)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// The cross-rig comparison of one parameter: a row per rig with a dot at the estimate and
/// a whisker over the 95 % interval; a dashed line at the median of the rigs, a dotted one
/// at the start value. Outliers are red, unconverged fits hollow.
pub fn comparison(param: &str, unit: &str, start: Option<f64>, pts: &[Point]) -> String {
    let row_h = 22.0;
    let (left, right, top) = (170.0, 30.0, 30.0);
    let width = 760.0;
    let plot_w = width - left - right;
    let height = top + row_h * pts.len().max(1) as f64 + 40.0;
    let vals = pts
        .iter()
        .flat_map(|p| {
            let (lo, hi) = p.ci.unwrap_or((p.value, p.value));
            [p.value, lo, hi]
        })
        .chain(start);
    let (lo, hi) = range(vals).unwrap_or((0.0, 1.0));
    let xp = |v: f64| left + (v - lo) / (hi - lo) * plot_w;
    let mut s = String::new();
    let _ = write!(
        s,
        "<svg width=\"{width}\" height=\"{height}\" viewBox=\"0 0 {width} {height}\" role=\"img\" \
         aria-label=\"{} across rigs\" font-family=\"sans-serif\" font-size=\"12\">",
        esc(param)
    );
    let _ = write!(
        s,
        "<text x=\"{left}\" y=\"16\" font-weight=\"bold\">{} [{}] — estimate and 95 % interval \
         per rig</text>",
        esc(param),
        esc(unit)
    );
    let bottom = top + row_h * pts.len().max(1) as f64;
    for t in ticks(lo, hi) {
        let x = xp(t);
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\" stroke=\"#eee\"/>\
             <text x=\"{x:.1}\" y=\"{}\" text-anchor=\"middle\" fill=\"#555\">{}</text>",
            bottom + 16.0,
            sig(t, 3)
        );
    }
    if let Some(st) = start {
        let x = xp(st);
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\" stroke=\"#888\" \
             stroke-dasharray=\"1 3\"/><text x=\"{x:.1}\" y=\"{}\" text-anchor=\"middle\" \
             fill=\"#888\">start</text>",
            bottom + 32.0
        );
    }
    if pts.len() >= 2 {
        let med = median(&pts.iter().map(|p| p.value).collect::<Vec<_>>());
        let x = xp(med);
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{top}\" x2=\"{x:.1}\" y2=\"{bottom}\" stroke=\"#2a6\" \
             stroke-dasharray=\"5 3\"/><text x=\"{x:.1}\" y=\"{}\" text-anchor=\"middle\" \
             fill=\"#2a6\">median</text>",
            top - 4.0
        );
    }
    for (i, p) in pts.iter().enumerate() {
        let y = top + row_h * (i as f64 + 0.5);
        let color = if p.outlier { "#c00" } else { "#123" };
        let weight = if p.outlier { "bold" } else { "normal" };
        let label: String = p.group.chars().take(24).collect();
        let _ = write!(
            s,
            "<text x=\"{}\" y=\"{y:.1}\" text-anchor=\"end\" dominant-baseline=\"middle\" \
             fill=\"{color}\" font-weight=\"{weight}\">{}</text>",
            left - 8.0,
            esc(&label)
        );
        if let Some((a, b)) = p.ci {
            let _ = write!(
                s,
                "<line x1=\"{:.1}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{y:.1}\" stroke=\"{color}\" \
                 stroke-width=\"2\"/><line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" \
                 stroke=\"{color}\"/><line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" \
                 stroke=\"{color}\"/>",
                xp(a),
                xp(b),
                xp(a),
                y - 5.0,
                xp(a),
                y + 5.0,
                xp(b),
                y - 5.0,
                xp(b),
                y + 5.0
            );
        }
        let fill = if p.unconverged { "white" } else { color };
        let _ = write!(
            s,
            "<circle cx=\"{:.1}\" cy=\"{y:.1}\" r=\"4.5\" fill=\"{fill}\" stroke=\"{color}\" \
             stroke-width=\"1.5\"><title>{}: {} {}</title></circle>",
            xp(p.value),
            esc(&p.group),
            sig(p.value, 5),
            esc(unit)
        );
    }
    s.push_str("</svg>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_have_no_url_and_are_deterministic() {
        let t: Vec<f64> = (0..50).map(|i| i as f64 * 0.01).collect();
        let tc = TraceCurves {
            file: "a.csv".into(),
            t: t.clone(),
            channels: vec![
                ChannelCurve {
                    name: "position".into(),
                    measured: t.iter().map(|x| Some(0.02 + 0.1 * x)).collect(),
                    simulated: t.iter().map(|x| Some(0.02 + 0.1 * x + 1e-6)).collect(),
                },
                ChannelCurve {
                    name: "p_h1".into(),
                    measured: t.iter().map(|_| None).collect(),
                    simulated: t.iter().map(|_| Some(5e5)).collect(),
                },
            ],
            note: None,
        };
        let a = trace_figure(&tc);
        assert!(a.starts_with("<svg") && a.contains("</svg>"), "{a:.200}");
        assert!(!a.contains("http"));
        assert_eq!(a, trace_figure(&tc));
        let h = heat_map(
            &["a".into(), "b".into()],
            &[vec![Some(1.0), Some(-0.5)], vec![Some(-0.5), None]],
        );
        assert!(h.contains("-0.50") && h.contains("n/a"));
        let c = comparison(
            "c_eta",
            "N s/m",
            Some(300.0),
            &[Point {
                group: "A<".into(),
                value: 310.0,
                ci: Some((300.0, 320.0)),
                outlier: true,
                unconverged: false,
            }],
        );
        assert!(c.contains("A&lt;") && c.contains("#c00"));
    }

    #[test]
    fn ticks_are_nice() {
        assert_eq!(ticks(0.0, 10.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        assert!(ticks(6.9e8, 7.1e8).len() >= 3);
    }
}
