//! The SVG plot of a design: opening, position and speed over time for every scenario,
//! and the final approach (position error in mm against the ±tol band), so one look
//! shows that every rig stops in the band and how the phases line up.
//!
//! plotters runs with its SVG backend only (no font libraries): text is SVG `<text>`.

use super::{trace, Design};
use crate::error::Error;
use plotters::coord::types::RangedCoordf64;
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

/// A curve over `[x0, x1]` as a plot of [`crate::limits::PLOT_COLUMNS`] columns can show
/// it: within each column its first, lowest, highest and last point, in time order, so
/// every peak and the line between the columns survive (a min/max decimation). A curve
/// that has no more points than that is kept whole. A 600 s horizon at 1 kHz is 600,001
/// points per curve; thinned it is at most 4000.
pub fn thin(points: impl Iterator<Item = (f64, f64)>, x0: f64, x1: f64) -> Vec<(f64, f64)> {
    let columns = crate::limits::PLOT_COLUMNS;
    let points: Vec<(f64, f64)> = points.collect();
    if points.len() <= 4 * columns || x1 <= x0 {
        return points;
    }
    let column = |x: f64| (((x - x0) / (x1 - x0) * columns as f64) as usize).min(columns - 1);
    let mut out = Vec::with_capacity(4 * columns);
    let mut start = 0;
    while start < points.len() {
        let c = column(points[start].0);
        let mut end = start + 1;
        while end < points.len() && column(points[end].0) == c {
            end += 1;
        }
        let run = &points[start..end];
        let by_y = |a: &&(f64, f64), b: &&(f64, f64)| a.1.total_cmp(&b.1);
        let lo = run
            .iter()
            .enumerate()
            .min_by(|a, b| by_y(&a.1, &b.1))
            .map(|p| p.0);
        let hi = run
            .iter()
            .enumerate()
            .max_by(|a, b| by_y(&a.1, &b.1))
            .map(|p| p.0);
        let mut keep: Vec<usize> = [Some(0), lo, hi, Some(run.len() - 1)]
            .into_iter()
            .flatten()
            .collect();
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|k| run[k]));
        start = end;
    }
    out
}

fn plot_err<E: std::fmt::Debug>(e: E) -> Error {
    Error::Render(format!("plot: {e:?}"))
}

/// A panel's legend at `at`, in the one style of this figure.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    at: SeriesLabelPosition,
) -> Result<(), Error> {
    chart
        .configure_series_labels()
        .position(at)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 11))
        .draw()
        .map_err(plot_err)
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
    // The nominal and the worst scenario (largest |final error|) in detail.
    let worst = (0..d.outcomes.len())
        .max_by(|&a, &b| {
            d.outcomes[a]
                .metrics
                .final_error
                .abs()
                .total_cmp(&d.outcomes[b].metrics.final_error.abs())
        })
        .unwrap_or(0);
    let mut picked = vec![(0usize, BLACK)];
    if worst != 0 {
        picked.push((worst, RED));
    }
    let details: Vec<(String, RGBColor, Detail)> = picked
        .iter()
        .map(|&(i, c)| {
            detail(&d.scenarios[i].rig, &d.law, &target).map(|x| {
                let role = if i == 0 { "nominal" } else { "worst" };
                (format!("{role} ({})", d.scenarios[i].name), c, x)
            })
        })
        .collect::<Result<_, _>>()?;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 1500)).into_drawing_area();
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
        let panels = rest.split_evenly((5, 1));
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
            if which == 1 {
                // The spool opening the oil sees, next to the commands.
                for (name, color, dt) in &details {
                    let pts = thin(
                        dt.t.iter()
                            .zip(&dt.opening)
                            .filter(|p| *p.0 >= x0 && *p.0 <= x1)
                            .map(|(&t, &u)| (t, u)),
                        x0,
                        x1,
                    );
                    chart
                        .draw_series(LineSeries::new(pts, color.stroke_width(3)))
                        .map_err(plot_err)?
                        .label(format!("spool opening, {name}"))
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
                        });
                }
                legend(&mut chart, SeriesLabelPosition::UpperRight)?;
            }
            if which == 0 {
                for b in [-target.tol * 1e3, target.tol * 1e3] {
                    chart
                        .draw_series(LineSeries::new(vec![(x0, b), (x1, b)], BLACK.mix(0.6)))
                        .map_err(plot_err)?;
                }
            }
            for (i, (name, tr)) in traces.iter().enumerate() {
                let color = Palette99::pick(i).to_rgba();
                let pts = thin(
                    tr.iter()
                        .filter(|p| p.0 >= x0 && p.0 <= x1)
                        .map(|p| (p.0, pick(p).clamp(lo, hi))),
                    x0,
                    x1,
                );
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
                let pts: Vec<(f64, f64)> = thin(
                    b.iter()
                        .filter(|p| p.0 >= x0 && p.0 <= x1)
                        .map(|p| (p.0, pick(p).clamp(lo, hi))),
                    x0,
                    x1,
                );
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
                legend(&mut chart, SeriesLabelPosition::LowerRight)?;
            }
        }
        close_panel(&panels[4], &details, &target)?;
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// The last panel: around the close trigger, the sensor reading (thick) and the true
/// position (thin) of the nominal and worst scenarios relative to `y_op`, with the
/// instants the triggers fired marked on both (circle: what the sensor read, cross: where
/// the plant was).
fn close_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    details: &[(String, RGBColor, Detail)],
    target: &super::Target,
) -> Result<(), Error> {
    let last_fire = details
        .iter()
        .filter_map(|(_, _, d)| d.triggers.last().map(|f| f.t))
        .fold(f64::NAN, f64::max);
    let (x0, x1) = if last_fire.is_finite() {
        (last_fire - 0.03, (last_fire + 0.06).min(target.horizon))
    } else {
        (0.0, target.horizon)
    };
    let err = |y: f64| (y - target.y_op) * 1e3;
    let mut lo = -target.tol * 1e3;
    let mut hi = target.tol * 1e3;
    for (_, _, d) in details {
        for (k, &t) in d.t.iter().enumerate() {
            if t >= x0 && t <= x1 {
                lo = lo.min(err(d.reading[k])).min(err(d.truth[k]));
                hi = hi.max(err(d.reading[k])).max(err(d.truth[k]));
            }
        }
    }
    let pad = 0.05 * (hi - lo);
    let mut chart = ChartBuilder::on(area)
        .caption(
            "the close: sensor reading (thick) vs true position (thin); o = trigger as read, x = plant at the fire",
            ("sans-serif", 14),
        )
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, (lo - pad)..(hi + pad))
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("y - y_op (mm)")
        .draw()
        .map_err(plot_err)?;
    for b in [-target.tol * 1e3, target.tol * 1e3] {
        chart
            .draw_series(LineSeries::new(vec![(x0, b), (x1, b)], BLACK.mix(0.4)))
            .map_err(plot_err)?;
    }
    for (name, color, d) in details {
        let pts = |ys: &[f64]| -> Vec<(f64, f64)> {
            let pts =
                d.t.iter()
                    .zip(ys)
                    .filter(|p| *p.0 >= x0 && *p.0 <= x1)
                    .map(|(&t, &y)| (t, err(y)));
            thin(pts, x0, x1)
        };
        chart
            .draw_series(LineSeries::new(pts(&d.reading), color.stroke_width(3)))
            .map_err(plot_err)?
            .label(format!("reading, {name}"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(3))
            });
        chart
            .draw_series(LineSeries::new(pts(&d.truth), color.stroke_width(1)))
            .map_err(plot_err)?;
        for f in d.triggers.iter().filter(|f| f.t >= x0 && f.t <= x1) {
            chart
                .draw_series([Circle::new(
                    (f.t, err(f.reading_m)),
                    5,
                    color.stroke_width(2),
                )])
                .map_err(plot_err)?;
            chart
                .draw_series([Cross::new((f.t, err(f.true_m)), 5, color.stroke_width(2))])
                .map_err(plot_err)?;
        }
    }
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    Ok(())
}

/// A position trigger of the law as it fired: when, what the (delayed) sensor read, and
/// where the plant truly was at that instant.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TriggerFire {
    /// Fire time, s.
    pub t: f64,
    /// The sensor reading at the fire (the trigger's level), m.
    pub reading_m: f64,
    /// The plant's true position at the fire, m (`sensor_delay` further on).
    pub true_m: f64,
}

/// One run in detail: the command, the spool opening the oil sees, the sensor reading and
/// the true position at the 1 kHz samples, and the position triggers as they fired.
#[derive(Debug, Clone, PartialEq)]
pub struct Detail {
    /// Sample times, s.
    pub t: Vec<f64>,
    /// Logged command.
    pub command: Vec<f64>,
    /// The opening the oil sees (the command through the spool, held at the seat and at
    /// 1, and through the port's overlap).
    pub opening: Vec<f64>,
    /// Sensor reading (the plant `sensor_delay` late), m.
    pub reading: Vec<f64>,
    /// True position, m.
    pub truth: Vec<f64>,
    /// Position triggers as they fired.
    pub triggers: Vec<TriggerFire>,
}

/// Linear interpolation of `(t, y)` samples at `x` (held at the ends), `t` increasing.
/// The bracket is found by
/// bisection: the plot asks for every sample, and a scan from the start made the plot of
/// a 600 s horizon (600,001 samples) take minutes.
fn interp(t: &[f64], y: &[f64], x: f64) -> f64 {
    match Some(t.partition_point(|&tk| tk < x)).filter(|&k| k < t.len()) {
        None => *y.last().unwrap_or(&f64::NAN),
        Some(0) => y[0],
        Some(k) => y[k - 1] + (y[k] - y[k - 1]) * (x - t[k - 1]) / (t[k] - t[k - 1]),
    }
}

/// The opening the oil sees at `times` for the command `ramps` (see
/// [`super::metrics::opening_history`]): the spool's closed form over each linear piece
/// of the command, seated at the closed seat as in the simulation, through the port's
/// overlap ([`crate::model::port_opening`], the model's own law).
pub fn spool_opening(
    rig: &crate::params::Rig,
    ramps: &[super::metrics::Ramp],
    times: &[f64],
) -> Vec<f64> {
    use crate::spool::{Contact, Spool, SpoolPiece, SpoolState};
    let cmd = |t: f64| {
        ramps
            .iter()
            .rev()
            .find(|r| r.t0 <= t)
            .map_or(0.0, |r| r.at(t))
            .clamp(0.0, 1.0)
    };
    let mut knots: Vec<f64> = ramps.iter().flat_map(|r| [r.t0, r.t1]).collect();
    knots.push(times.last().copied().unwrap_or(0.0));
    knots.retain(|k| k.is_finite() && *k >= 0.0);
    knots.sort_by(f64::total_cmp);
    knots.dedup();
    let spool = Spool::of(rig);
    let mut state = SpoolState::at_rest(cmd(0.0));
    let mut out = Vec::with_capacity(times.len());
    let mut k = 0;
    let mut t0 = 0.0;
    for &t1 in knots.iter().filter(|&&k| k > 0.0) {
        let a = cmd(t0);
        let b = (cmd(t1) - a) / (t1 - t0);
        let mut piece = SpoolPiece::new(spool, t0, a, b, state);
        let mut seat = piece.next_contact(t0, t1).filter(|c| c.1 == Contact::Seat);
        while k < times.len() && times[k] <= t1 {
            if let Some((tc, _)) = seat.filter(|c| times[k] >= c.0) {
                piece = SpoolPiece::new(spool, tc, a + b * (tc - t0), b, SpoolState::SEATED);
                seat = piece
                    .next_contact(tc, t1)
                    .filter(|c| c.1 == Contact::Seat && c.0 > tc);
            }
            out.push(crate::model::port_opening(
                piece.opening(times[k]).0,
                rig.spool_overlap,
            ));
            k += 1;
        }
        state = match seat {
            Some(_) => SpoolState::SEATED,
            None => piece.state(t1),
        };
        t0 = t1;
    }
    while out.len() < times.len() {
        out.push(*out.last().unwrap_or(&0.0));
    }
    out
}

/// Simulates `law` on `rig` at the verifying tolerance and returns it in [`Detail`].
pub fn detail(
    rig: &crate::params::Rig,
    law: &crate::law::Law,
    target: &super::Target,
) -> Result<Detail, Error> {
    use crate::model::Y;
    use crate::simulate::{EventKind, SimOptions};
    let opts = SimOptions {
        rtol: super::VERIFY_RTOL,
        ..Default::default()
    };
    let (_, r) = super::metrics::evaluate(rig, law, target, &opts)?;
    let s = &r.samples;
    let d = rig.sensor_delay;
    let reading: Vec<f64> = s.x.iter().map(|x| x[Y]).collect();
    // The sample at t holds the plant at t - d: the plant at t is the reading at t + d.
    let truth: Vec<f64> =
        s.t.iter()
            .map(|&t| {
                if t + d <= *s.t.last().unwrap_or(&0.0) {
                    interp(&s.t, &reading, t + d)
                } else {
                    r.final_state[Y]
                }
            })
            .collect();
    let triggers = r
        .events
        .iter()
        .filter(|e| e.kind == EventKind::Step && e.t > 0.0)
        .map(|e| TriggerFire {
            t: e.t,
            reading_m: interp(&s.t, &reading, e.t),
            true_m: interp(&s.t, &truth, e.t),
        })
        .collect();
    let ramps = super::metrics::opening_history(law, &r);
    Ok(Detail {
        opening: spool_opening(rig, &ramps, &s.t),
        command: s.u.clone(),
        t: s.t.clone(),
        reading,
        truth,
        triggers,
    })
}

#[cfg(test)]
mod thin_tests {
    use super::thin;

    #[test]
    fn a_long_curve_keeps_its_extremes_and_ends_in_at_most_four_points_per_column() {
        // 600 s at 1 kHz of a 50 Hz ringing that decays, with one spike in the middle.
        let n = 600_001;
        let pts = (0..n).map(|k| {
            let t = k as f64 * 1e-3;
            let y = (-t / 100.0).exp() * (2.0 * std::f64::consts::PI * 50.0 * t).sin()
                + if k == 300_123 { 5.0 } else { 0.0 };
            (t, y)
        });
        let all: Vec<(f64, f64)> = pts.clone().collect();
        let th = thin(pts, 0.0, 600.0);
        assert!(th.len() <= 4 * crate::limits::PLOT_COLUMNS, "{}", th.len());
        assert_eq!((th[0], *th.last().unwrap()), (all[0], all[n - 1]));
        assert!(th.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        // Every column keeps the curve's own lowest and highest sample: the spike and the
        // envelope are there.
        assert!(th.contains(&all[300_123]));
        let column = |t: f64| ((t / 600.0 * 1000.0) as usize).min(999);
        for col in [0usize, 1, 499, 999] {
            let seg: Vec<f64> = all
                .iter()
                .filter(|p| column(p.0) == col)
                .map(|p| p.1)
                .collect();
            assert!(seg.len() >= 600);
            let max = seg.iter().copied().fold(f64::MIN, f64::max);
            let min = seg.iter().copied().fold(f64::MAX, f64::min);
            let kept: Vec<f64> = th
                .iter()
                .filter(|p| column(p.0) == col)
                .map(|p| p.1)
                .collect();
            assert!(kept.contains(&max) && kept.contains(&min), "column {col}");
        }
        // A short curve is kept whole.
        let short: Vec<(f64, f64)> = (0..3001).map(|k| (k as f64 * 1e-3, k as f64)).collect();
        assert_eq!(thin(short.iter().copied(), 0.0, 3.0), short);
    }
}

#[cfg(test)]
mod opening_tests {
    use super::spool_opening;
    use crate::design::metrics::Ramp;
    use crate::model::{port_opening, Model};
    use crate::params::Rig;

    #[test]
    fn the_plotted_opening_is_the_model_s_port_through_the_overlap() {
        // A direct command ramping 0 → 0.5 over 0.1 s on a rig with 3 % overlap: the port
        // stays shut until the command passes 0.03, then opens along (u − o)/(1 − o), as
        // the model's right-hand side sees it.
        let mut rig = Rig::reference();
        rig.spool_overlap = 0.03;
        let ramps = [Ramp {
            t0: 0.0,
            u0: 0.0,
            t1: 0.1,
            u1: 0.5,
        }];
        let times: Vec<f64> = (0..=200).map(|k| k as f64 * 1e-3).collect();
        let shown = spool_opening(&rig, &ramps, &times);
        let model = Model::new(rig, 1);
        for (t, v) in times.iter().zip(&shown) {
            // The command as the ramp gives it (the spool's closed form rounds it its way).
            let u = ramps[0].at(*t);
            assert!((*v - model.port(u).0).abs() <= 1e-14, "t {t}");
            assert!((*v - port_opening(u, 0.03)).abs() <= 1e-14, "t {t}");
            if u <= 0.03 {
                assert_eq!(*v, 0.0, "shut inside the overlap at t {t}");
            }
        }
        assert!((shown[200] - (0.5 - 0.03) / 0.97).abs() < 1e-15);
        // Without an overlap the plot is the command, as before.
        let plain = spool_opening(&Rig::reference(), &ramps, &times);
        for (t, v) in times.iter().zip(&plain) {
            assert!((*v - ramps[0].at(*t)).abs() <= 1e-14);
        }
    }
}
