//! The SVG plot of a design: opening, position and speed over time for every scenario,
//! and the final approach (position error in mm against the ±tol band), so one look
//! shows that every rig stops in the band and how the phases line up.
//!
//! plotters runs with its SVG backend only (no font libraries): text is SVG `<text>`.

use super::{trace, Design};
use crate::error::Error;
use plotters::prelude::*;

type Trace = Vec<(f64, f64, f64, f64)>;

/// One panel: caption, y label, x range, y range, which channel (0: error in mm,
/// 1: opening, 2: position, 3: speed).
struct Panel<'a> {
    caption: &'a str,
    ylab: &'a str,
    x: (f64, f64),
    y: (f64, f64),
    which: usize,
}

fn plot_err<E: std::fmt::Debug>(e: E) -> Error {
    Error::Io(format!("plot: {e:?}"))
}

/// Renders the plot as SVG text (re-simulates every scenario at the verifying
/// tolerance). `with_baseline` adds the baseline's nominal run, dashed.
pub fn design_svg(d: &Design, with_baseline: bool) -> Result<String, Error> {
    let target = d.request.target;
    let traces: Vec<(String, Trace)> = d
        .scenarios
        .iter()
        .map(|s| trace(&s.rig, &d.law, &target).map(|t| (s.name.clone(), t)))
        .collect::<Result<_, _>>()?;
    let base: Option<Trace> = match (&d.baseline, with_baseline) {
        (Some(b), true) => match &b.law {
            Some(law) => Some(trace(&d.nominal_rig, law, &target)?),
            None => None,
        },
        _ => None,
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 1200)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let (title, rest) = root.split_vertically(40);
        title
            .titled(
                &format!(
                    "pneuhyd design: y0 = {} m -> y_op = {} m, tol = {} mm, {} scenarios",
                    target.y0,
                    target.y_op,
                    target.tol * 1e3,
                    traces.len()
                ),
                ("sans-serif", 20),
            )
            .map_err(plot_err)?;
        let panels = rest.split_evenly((4, 1));
        let t_end = target.horizon;
        let t_settle = d.worst_settle_time().unwrap_or(t_end);
        let t_close = d
            .outcomes
            .iter()
            .filter_map(|o| o.metrics.t_close)
            .fold(f64::INFINITY, f64::min);
        let zoom = if t_close.is_finite() {
            (
                (t_close - 0.05).max(0.0),
                (t_settle + 0.1).min(t_end).max(t_close + 0.02),
            )
        } else {
            (0.0, t_end)
        };
        let v_max = traces
            .iter()
            .flat_map(|(_, t)| t.iter().map(|p| p.3.abs()))
            .fold(1e-6, f64::max);
        let (y_lo, y_hi) = {
            let (a, b) = (target.y0.min(target.y_op), target.y0.max(target.y_op));
            let pad = 0.05 * (b - a);
            (a - pad, b + pad)
        };
        let e_lim = 3.0 * target.tol * 1e3;
        let panel = |caption, ylab, x, y, which| Panel {
            caption,
            ylab,
            x,
            y,
            which,
        };
        let specs = [
            panel("throttle opening", "u", (0.0, t_end), (-0.02, 1.05), 1),
            panel("position", "y (m)", (0.0, t_end), (y_lo, y_hi), 2),
            panel(
                "speed",
                "v (m/s)",
                (0.0, t_end),
                (-0.1 * v_max, 1.1 * v_max),
                3,
            ),
            panel(
                "final approach: y - y_op (band ±tol)",
                "mm",
                zoom,
                (-e_lim, e_lim),
                0,
            ),
        ];
        for (area, spec) in panels.iter().zip(specs) {
            let Panel {
                caption,
                ylab,
                x: (x0, x1),
                y: (lo, hi),
                which,
            } = spec;
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, lo..hi)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .y_desc(ylab)
                .draw()
                .map_err(plot_err)?;
            let pick = |p: &(f64, f64, f64, f64)| -> f64 {
                match which {
                    1 => p.1,
                    2 => p.2,
                    3 => p.3,
                    _ => (p.2 - target.y_op) * 1e3,
                }
            };
            if which == 0 {
                for b in [-target.tol * 1e3, target.tol * 1e3] {
                    chart
                        .draw_series(LineSeries::new(vec![(x0, b), (x1, b)], BLACK.mix(0.6)))
                        .map_err(plot_err)?;
                }
            }
            for (i, (name, tr)) in traces.iter().enumerate() {
                let color = Palette99::pick(i).to_rgba();
                let pts = tr
                    .iter()
                    .filter(|p| p.0 >= x0 && p.0 <= x1)
                    .map(|p| (p.0, pick(p).clamp(lo, hi)));
                let s = chart
                    .draw_series(LineSeries::new(
                        pts,
                        color.stroke_width(if i == 0 { 2 } else { 1 }),
                    ))
                    .map_err(plot_err)?;
                if which == 2 {
                    s.label(name.clone())
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
                }
            }
            if let Some(b) = &base {
                let pts: Vec<(f64, f64)> = b
                    .iter()
                    .filter(|p| p.0 >= x0 && p.0 <= x1)
                    .map(|p| (p.0, pick(p).clamp(lo, hi)))
                    .collect();
                // Dashed: every other pair of samples.
                let dashes = pts.chunks(6).step_by(2).map(|c| c.to_vec());
                for (k, dash) in dashes.enumerate() {
                    let s = chart
                        .draw_series(LineSeries::new(dash, BLACK.stroke_width(1)))
                        .map_err(plot_err)?;
                    if k == 0 && which == 2 {
                        s.label("baseline (paper law), nominal")
                            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
                    }
                }
            }
            if which == 2 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::LowerRight)
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 11))
                    .draw()
                    .map_err(plot_err)?;
            }
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}
