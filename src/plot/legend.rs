//! Legends that cover no data, for every chart of `fit --plot` and of the batch report.
//!
//! plotters puts a legend at a fixed spot and draws it over whatever is there. Here the
//! chart is first laid out on a scratch SVG of the panel's size, where the data's pixel
//! positions are known; the legend goes into the first of eight spots inside the plotting
//! area (the four corners, the middle of the right and left sides, then top and bottom
//! centre) whose box no polyline segment or point of a series crosses, and when every
//! spot holds data, into room reserved to the right of the plotting area. The legend is drawn by [`draw`] with its own colours
//! ([`BORDER`], [`INK`]) so that the render checks (`tests/legends.rs`,
//! `tests/render_report.sh`) can find the box and its labels in the SVG and assert that
//! nothing else lies inside.

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

/// The legend box's border colour (`#C8C8C8`): the render checks find legends by it, so no
/// other unfilled rectangle of a chart uses it.
pub const BORDER: RGBColor = RGBColor(200, 200, 200);
/// The legend labels' colour (`#333333`): the render checks tell the legend's own text
/// from tick labels and captions by it.
pub const INK: RGBColor = RGBColor(51, 51, 51);
/// Font size given to plotters for the labels (plotters writes `font-size` = size / 1.24).
const FONT: f64 = 11.0;
/// Width of a label character, px, at that font: an upper bound of a sans-serif glyph's
/// advance (0.62 em of the 8.9 px SVG font size), so the box holds the text in any browser.
const CHAR_W: f64 = 0.62 * FONT / 1.24;
/// Height of one legend row, px.
const ROW_H: i32 = 14;
/// Padding inside the box, px.
const PAD: i32 = 5;
/// Length of the colour swatch before a label, px.
const SWATCH: i32 = 16;
/// Distance of the box from the plotting area's edge (inside) or its right side
/// (outside), px.
const INSET: i32 = 6;
/// Clearance around the box that data must keep, px: the widest series stroke is 3 px.
const CLEAR: i32 = 3;

/// One legend row: a label and the colour and stroke width of its series.
#[derive(Debug, Clone)]
pub struct Entry {
    /// Label text.
    pub label: String,
    /// Series colour.
    pub color: RGBColor,
    /// Swatch thickness, px.
    pub width: u32,
}

/// A pixel rectangle `[x0, x1] × [y0, y1]`, relative to the panel's top left corner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    /// Left.
    pub x0: i32,
    /// Top.
    pub y0: i32,
    /// Right.
    pub x1: i32,
    /// Bottom.
    pub y1: i32,
}

impl Rect {
    fn grown(self, d: i32) -> Rect {
        Rect {
            x0: self.x0 - d,
            y0: self.y0 - d,
            x1: self.x1 + d,
            y1: self.y1 + d,
        }
    }

    fn contains(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x0 as f64 && x <= self.x1 as f64 && y >= self.y0 as f64 && y <= self.y1 as f64
    }

    /// Whether the segment `a`–`b` meets the rectangle (Liang–Barsky clipping).
    pub fn meets_segment(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for (p, q) in [
            (-dx, a.0 - self.x0 as f64),
            (dx, self.x1 as f64 - a.0),
            (-dy, a.1 - self.y0 as f64),
            (dy, self.y1 as f64 - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }

    /// Whether any segment of any polyline (a one-point polyline: its point) meets it.
    fn meets_any(&self, lines: &[Vec<(f64, f64)>]) -> bool {
        lines.iter().any(|l| match l.as_slice() {
            [p] => self.contains(*p),
            l => l.windows(2).any(|w| self.meets_segment(w[0], w[1])),
        })
    }
}

/// Size of the legend box of `entries`, px.
pub fn size(entries: &[Entry]) -> (i32, i32) {
    let chars = entries
        .iter()
        .map(|e| e.label.chars().count())
        .max()
        .unwrap_or(0);
    let w = 2 * PAD + SWATCH + 4 + (CHAR_W * chars as f64).ceil() as i32;
    let h = 2 * PAD + ROW_H * entries.len() as i32;
    (w, h)
}

/// The axes frame of a chart: what both chart kinds share, so that the scratch layout and
/// the drawn chart are built by one function.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'c> {
    /// Caption text.
    pub caption: &'c str,
    /// Caption font size.
    pub caption_size: u32,
    /// Width of the y label area, px.
    pub y_label_area: u32,
    /// Abscissa range.
    pub x: (f64, f64),
    /// Ordinate range.
    pub y: (f64, f64),
}

/// A chart of `f64` axes on a panel.
pub type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

impl Frame<'_> {
    /// Builds the chart on `area` with `right` px reserved right of the plotting area
    /// (room for a legend that fits nowhere inside).
    pub fn build<'a, DB: DrawingBackend>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
        right: u32,
    ) -> Result<Chart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
        let mut b = ChartBuilder::on(area);
        b.caption(self.caption, ("sans-serif", self.caption_size))
            .margin(6)
            .x_label_area_size(30)
            .y_label_area_size(self.y_label_area);
        if right > 0 {
            // A margin, not a label area: plotters labels the axis of a label area.
            b.margin_right(6 + right);
        }
        b.build_cartesian_2d(self.x.0..self.x.1, self.y.0..self.y.1)
    }
}

/// Where the legend of `entries` goes on a panel of `dim` px whose chart `frame` builds
/// with at least `min_room` px reserved on the right (panels stacked on one time axis
/// share the widest one's room, so their axes line up), given the data `lines`
/// (polylines in data coordinates; a one-point line is a dot): the room to reserve right
/// of the plotting area (`min_room` when the box fits inside) and the box, relative to
/// the panel.
pub fn place(
    frame: &Frame<'_>,
    dim: (u32, u32),
    entries: &[Entry],
    lines: &[Vec<(f64, f64)>],
    min_room: u32,
) -> Result<(u32, Rect), Box<dyn std::error::Error>> {
    let (w, h) = size(entries);
    let mut scratch = String::new();
    let root = SVGBackend::with_string(&mut scratch, dim).into_drawing_area();
    let (plot, px) = {
        let chart = frame.build(&root, min_room).map_err(|e| e.to_string())?;
        let (xr, yr) = chart.plotting_area().get_pixel_range();
        let px: Vec<Vec<(f64, f64)>> = lines
            .iter()
            .map(|l| {
                l.iter()
                    .map(|p| {
                        let (x, y) = chart.backend_coord(p);
                        (x as f64, y as f64)
                    })
                    .collect()
            })
            .collect();
        (
            Rect {
                x0: xr.start,
                y0: yr.start,
                x1: xr.end,
                y1: yr.end,
            },
            px,
        )
    };
    let (left, right) = (plot.x0 + INSET, plot.x1 - INSET - w);
    let (top, bottom) = (plot.y0 + INSET, plot.y1 - INSET - h);
    let centre = (plot.x0 + plot.x1 - w) / 2;
    let middle = (plot.y0 + plot.y1 - h) / 2;
    for (x, y) in [
        (right, top),
        (left, top),
        (right, bottom),
        (left, bottom),
        (right, middle),
        (left, middle),
        (centre, top),
        (centre, bottom),
    ] {
        let r = Rect {
            x0: x,
            y0: y,
            x1: x + w,
            y1: y + h,
        };
        if x >= plot.x0 && y >= plot.y0 && !r.grown(CLEAR).meets_any(&px) {
            return Ok((min_room, r));
        }
    }
    // No free spot: beside the plotting area, which shrinks to make room.
    let room = ((w + 2 * INSET) as u32).max(min_room);
    let chart = frame.build(&root, room).map_err(|e| e.to_string())?;
    let (xr, yr) = chart.plotting_area().get_pixel_range();
    let x0 = xr.end + INSET;
    Ok((
        room,
        Rect {
            x0,
            y0: yr.start,
            x1: x0 + w,
            y1: yr.start + h,
        },
    ))
}

/// Draws the legend box `r` (from [`place`]) with `entries` on the panel `area`.
pub fn draw<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    r: Rect,
    entries: &[Entry],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    area.draw(&Rectangle::new(
        [(r.x0, r.y0), (r.x1, r.y1)],
        WHITE.filled(),
    ))?;
    area.draw(&Rectangle::new([(r.x0, r.y0), (r.x1, r.y1)], BORDER))?;
    for (i, e) in entries.iter().enumerate() {
        let yc = r.y0 + PAD + ROW_H * i as i32 + ROW_H / 2;
        let half = (e.width.max(2) / 2) as i32;
        area.draw(&Rectangle::new(
            [
                (r.x0 + PAD, yc - half),
                (r.x0 + PAD + SWATCH, yc + half.max(1)),
            ],
            e.color.filled(),
        ))?;
        area.draw(&Text::new(
            e.label.clone(),
            (r.x0 + PAD + SWATCH + 4, yc),
            ("sans-serif", FONT).into_font().color(&INK).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Left,
                    plotters::style::text_anchor::VPos::Center,
                ),
            ),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_meet_a_rectangle_only_where_they_cross_it() {
        let r = Rect {
            x0: 10,
            y0: 10,
            x1: 20,
            y1: 20,
        };
        assert!(r.meets_segment((0.0, 15.0), (30.0, 15.0)), "through");
        assert!(r.meets_segment((12.0, 12.0), (13.0, 13.0)), "inside");
        assert!(!r.meets_segment((0.0, 0.0), (30.0, 5.0)), "above");
        assert!(!r.meets_segment((0.0, 30.0), (30.0, 25.0)), "below");
        assert!(r.meets_segment((0.0, 0.0), (30.0, 30.0)), "diagonal");
        assert!(!r.meets_segment((0.0, 9.0), (9.0, 0.0)), "past the corner");
    }

    #[test]
    fn a_free_corner_is_used_and_a_full_panel_puts_the_legend_beside_it() {
        let frame = Frame {
            caption: "c",
            caption_size: 15,
            y_label_area: 60,
            x: (0.0, 1.0),
            y: (-1.0, 1.0),
        };
        let entries = [Entry {
            label: "p_h1".into(),
            color: BLACK,
            width: 1,
        }];
        // A line along the bottom leaves the top right corner free.
        let low = vec![vec![(0.0, -0.9), (1.0, -0.9)]];
        let (room, r) = place(&frame, (500, 300), &entries, &low, 0).unwrap();
        assert_eq!(room, 0);
        assert!(r.x0 > 250 && r.y0 < 100, "{r:?}");
        // A dense zigzag over the whole range leaves no spot: outside, right.
        let zig: Vec<(f64, f64)> = (0..=200)
            .map(|i| (i as f64 / 200.0, if i % 2 == 0 { -1.0 } else { 1.0 }))
            .collect();
        let (room, r) = place(&frame, (500, 300), &entries, std::slice::from_ref(&zig), 0).unwrap();
        assert!(room > 0);
        assert!(r.x1 <= 500, "{r:?}");
        // A wider room asked for is kept, and the box still lies beside the plot.
        let (wide, r2) = place(&frame, (500, 300), &entries, &[zig], room + 40).unwrap();
        assert_eq!(wide, room + 40);
        assert!(r2.x0 < r.x0 && r2.x1 <= 500, "{r2:?} vs {r:?}");
    }
}
