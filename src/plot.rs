//! Small SVG plotting helpers on plotters (SVG backend only, no system libraries):
//! [`line_chart`] draws one panel of labelled series, [`svg_grid`] lays panels out in a
//! grid and writes the file atomically; [`decimate`] keeps a long signal's peaks in a
//! few hundred points. Used by `fit --plot` (the batch report draws its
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

pub mod legend;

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
    /// Small dots.
    Points,
    /// Measurements: a wide, light polyline under the model's thin one (a tenth of the
    /// bytes of dots, and the model stays visible on top).
    Measured,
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

    /// A measured series (see [`Style::Measured`]).
    pub fn measured(label: &'a str, x: &'a [f64], y: &'a [f64], color: usize) -> Self {
        Series {
            label,
            x,
            y,
            color,
            style: Style::Measured,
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

    /// The drawable points: `(x, y)` pairs with both finite (what the legend placement
    /// avoids and what is drawn, from one place).
    fn finite_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.x
            .iter()
            .zip(self.y)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(&x, &y)| (x, y))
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

/// Draws `series` into `area` with a caption, axis labels, a mesh and a legend where it
/// covers no data ([`legend::place`]). The axis ranges cover all finite data (padded by
/// 5%).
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
    let frame = legend::Frame {
        caption,
        caption_size: 15,
        y_label_area: 60,
        x: (x0, x1),
        y: (y0, y1),
    };
    let entries: Vec<legend::Entry> = series
        .iter()
        .filter(|s| !s.label.is_empty())
        .map(|s| legend::Entry {
            label: s.label.to_string(),
            color: match s.style {
                Style::Measured => mix_white(color(s.color), 0.35),
                _ => color(s.color),
            },
            width: if s.style == Style::Measured { 3 } else { 2 },
        })
        .collect();
    let placed = if entries.is_empty() {
        None
    } else {
        let lines: Vec<Vec<(f64, f64)>> = series
            .iter()
            .flat_map(|s| {
                let pts = s.finite_points();
                match s.style {
                    Style::Points => pts.map(|p| vec![p]).collect::<Vec<_>>(),
                    _ => vec![pts.collect()],
                }
            })
            .collect();
        Some(legend::place(&frame, area.dim_in_pixel(), &entries, &lines, 0).map_err(err)?)
    };
    let mut chart = frame.build(area, placed.map_or(0, |p| p.0)).map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style(("sans-serif", 11))
        .max_light_lines(0)
        .bold_line_style(RGBColor(232, 232, 232))
        .draw()
        .map_err(err)?;
    for s in series {
        let c = color(s.color);
        let pts = s.finite_points();
        match s.style {
            Style::Line => chart
                .draw_series(LineSeries::new(pts, c.stroke_width(1)))
                .map_err(err)?,
            Style::Points => chart
                .draw_series(pts.map(|p| Circle::new(p, 1, c.filled())))
                .map_err(err)?,
            Style::Measured => chart
                .draw_series(LineSeries::new(pts, c.mix(0.35).stroke_width(3)))
                .map_err(err)?,
        };
    }
    if let Some((_, r)) = placed {
        legend::draw(area, r, &entries).map_err(err)?;
    }
    Ok(())
}

/// `c` at opacity `a` over white, as an opaque colour (the legend swatch of a
/// translucent series).
fn mix_white(c: RGBColor, a: f64) -> RGBColor {
    let f = |v: u8| (255.0 - a * (255.0 - v as f64)).round() as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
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

/// `(x, y)` reduced for display to the first and last sample and, in each of `buckets`
/// equal runs of samples, the lowest and the highest (in time order): a polyline through
/// them has every peak of the full one, at most `2·buckets + 2` points. Non-finite
/// samples are dropped.
pub fn decimate(x: &[f64], y: &[f64], buckets: usize) -> (Vec<f64>, Vec<f64>) {
    let pts: Vec<(f64, f64)> = x
        .iter()
        .zip(y)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(&a, &b)| (a, b))
        .collect();
    let n = pts.len();
    if buckets == 0 || n <= 2 * buckets + 2 {
        return pts.into_iter().unzip();
    }
    let mut keep: Vec<usize> = vec![0];
    for b in 0..buckets {
        let (lo, hi) = (b * n / buckets, ((b + 1) * n / buckets).min(n));
        if lo >= hi {
            continue;
        }
        let by_y = |i: &usize, j: &usize| pts[*i].1.total_cmp(&pts[*j].1);
        let min = (lo..hi).min_by(by_y).unwrap_or(lo);
        let max = (lo..hi).max_by(by_y).unwrap_or(lo);
        keep.push(min.min(max));
        keep.push(min.max(max));
    }
    keep.push(n - 1);
    keep.dedup();
    keep.into_iter().map(|i| pts[i]).unzip()
}

/// At most `n` evenly spaced indices of `0..len` (first and last included), to keep
/// SVG files small.
pub fn thin(len: usize, n: usize) -> Vec<usize> {
    if len <= n || n < 2 {
        return (0..len).collect();
    }
    (0..n).map(|k| k * (len - 1) / (n - 1)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_every_peak_and_the_ends() {
        // A 10 kHz chirp with one-sample spikes: the decimated polyline has the same
        // extremes per bucket, so no spike is lost.
        let n = 20_001;
        let x: Vec<f64> = (0..n).map(|i| i as f64 * 1e-4).collect();
        let mut y: Vec<f64> = x.iter().map(|t| (40.0 * t * t).sin()).collect();
        y[777] = 5.0;
        y[15_000] = -7.0;
        let (dx, dy) = decimate(&x, &y, 200);
        assert!(dx.len() <= 402, "{}", dx.len());
        assert_eq!((dx[0], *dx.last().unwrap()), (x[0], x[n - 1]));
        assert!(dx.windows(2).all(|w| w[0] < w[1]), "time order");
        assert!(dy.contains(&5.0) && dy.contains(&-7.0));
        for b in 0..200 {
            let (lo, hi) = (b * n / 200, (b + 1) * n / 200);
            let max = y[lo..hi].iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(dy.contains(&max), "bucket {b}");
        }
        // Short series pass through; NaN is dropped.
        let (sx, sy) = decimate(&[0.0, 1.0, 2.0], &[1.0, f64::NAN, 3.0], 200);
        assert_eq!((sx, sy), (vec![0.0, 2.0], vec![1.0, 3.0]));
    }
}
