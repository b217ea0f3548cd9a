//! Small SVG plotting helpers on plotters (SVG backend only, no system libraries):
//! [`line_chart`] draws one panel of labelled series, [`svg_grid`] lays panels out in a
//! grid and writes the file atomically. Used by `fit --plot` (the batch report draws its
//! own inline SVG, `calibrate::plots`).
//!
//! ```no_run
//! use pneuhyd::plot::{line_chart, svg_grid, Series, Style};
//! let t = [0.0, 1.0, 2.0];
//! let y = [0.0, 1.0, 4.0];
//! svg_grid(std::path::Path::new("out.svg"), 1, 1, (600, 400), |_, area| {
//!     line_chart(area, "title", "t [s]", "y [m]", &[Series::line("y", &t, &y, 0)])
//! })
//! .unwrap();
//! ```

use crate::error::InputError;
use plotters::coord::Shift;
use plotters::prelude::*;

/// A drawing area of the SVG backend (one panel of a grid).
pub type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Style {
    /// A polyline.
    Line,
    /// Small dots (measurements).
    Points,
}

/// One named series `(x, y)` of a chart.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend text.
    pub label: &'a str,
    /// Abscissae.
    pub x: &'a [f64],
    /// Ordinates (same length as `x`; non-finite values are skipped).
    pub y: &'a [f64],
    /// Index into a fixed colour-blind-safe palette.
    pub color: usize,
    /// Line or points.
    pub style: Style,
}

impl<'a> Series<'a> {
    /// A line series.
    pub fn line(label: &'a str, x: &'a [f64], y: &'a [f64], color: usize) -> Self {
        Series {
            label,
            x,
            y,
            color,
            style: Style::Line,
        }
    }

    /// A point series.
    pub fn points(label: &'a str, x: &'a [f64], y: &'a [f64], color: usize) -> Self {
        Series {
            label,
            x,
            y,
            color,
            style: Style::Points,
        }
    }
}

/// Okabe–Ito palette (distinguishable with colour-vision deficiencies).
const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
    RGBColor(0, 0, 0),
];

/// The palette colour `i` (wrapping).
pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn err(e: impl std::fmt::Display) -> InputError {
    InputError::new(format!("plot: {e}"))
}

/// Draws `series` into `area` with a caption, axis labels, a mesh and a legend. The
/// axis ranges cover all finite data (padded by 5%).
pub fn line_chart(
    area: &Area<'_>,
    caption: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), InputError> {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in series {
        for (&x, &y) in s.x.iter().zip(s.y) {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if !(x0.is_finite() && y0.is_finite()) {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = |a: f64, b: f64| {
        let d = if b > a {
            0.05 * (b - a)
        } else {
            0.5 * a.abs().max(1e-12)
        };
        (a - d, b + d)
    };
    let (x0, x1) = pad(x0, x1);
    let (y0, y1) = pad(y0, y1);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 15))
        .margin(6)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 11))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(err)?;
    for s in series {
        let c = color(s.color);
        let pts =
            s.x.iter()
                .zip(s.y)
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .map(|(&x, &y)| (x, y));
        let anno = match s.style {
            Style::Line => chart
                .draw_series(LineSeries::new(pts, c.stroke_width(1)))
                .map_err(err)?,
            Style::Points => chart
                .draw_series(pts.map(|p| Circle::new(p, 1, c.filled())))
                .map_err(err)?,
        };
        anno.label(s.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], c));
    }
    if series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(RGBColor(200, 200, 200))
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// An SVG of `rows × cols` panels, each `panel` pixels, filled by `draw(index, area)`
/// (index row-major), written atomically to `path`.
pub fn svg_grid(
    path: &std::path::Path,
    rows: usize,
    cols: usize,
    panel: (u32, u32),
    mut draw: impl FnMut(usize, &Area<'_>) -> Result<(), InputError>,
) -> Result<(), InputError> {
    let mut text = String::new();
    {
        let size = (panel.0 * cols.max(1) as u32, panel.1 * rows.max(1) as u32);
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let areas = root.split_evenly((rows.max(1), cols.max(1)));
        for (i, a) in areas.iter().enumerate() {
            draw(i, a).map_err(|e| e.in_file(path))?;
        }
        root.present().map_err(err)?;
    }
    crate::trace::write_atomic(path, text.as_bytes())
}

/// At most `n` evenly spaced indices of `0..len` (first and last included), to keep
/// SVG files small.
pub fn thin(len: usize, n: usize) -> Vec<usize> {
    if len <= n || n < 2 {
        return (0..len).collect();
    }
    (0..n).map(|k| k * (len - 1) / (n - 1)).collect()
}
