//! Legends cover no data and no text (docs/calibrate.md), checked on the
//! SVG itself: every figure kind is rendered from real data — `fit --plot` of datasets/A,
//! the report's trace figures from the committed `fits/groups/*/curves.json`, a panel
//! whose data fill every corner — and the committed `fits/report.html` is checked as it
//! is. A legend is the unfilled rectangle with the legend border colour
//! (`plot::legend::BORDER`); inside it (grown by 1 px) no segment of a data polyline, no
//! data dot and no text other than the legend's own labels (`plot::legend::INK`) may lie.
//! `tests/render_report.sh` runs the same check in Python on a report.

use pneuhyd::calibrate::plots::trace_figure;
use pneuhyd::calibrate::store::Curves;
use pneuhyd::plot::{legend, line_chart, svg_grid, Series};
use std::path::Path;

fn hex(c: plotters::style::RGBColor) -> String {
    format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
}

/// The attributes of a tag's text `<name a="b" ...>`.
fn attrs(tag: &str) -> Vec<(String, String)> {
    let mut out = vec![];
    let mut rest = tag;
    while let Some(eq) = rest.find("=\"") {
        let name = rest[..eq]
            .rsplit(|c: char| c.is_whitespace())
            .next()
            .unwrap_or("")
            .to_string();
        let after = &rest[eq + 2..];
        let end = after.find('"').unwrap_or(after.len());
        out.push((name, after[..end].to_string()));
        rest = &after[(end + 1).min(after.len())..];
    }
    out
}

fn get<'a>(a: &'a [(String, String)], k: &str) -> Option<&'a str> {
    a.iter().find(|(n, _)| n == k).map(|(_, v)| v.as_str())
}

fn num(a: &[(String, String)], k: &str) -> f64 {
    get(a, k).and_then(|v| v.parse().ok()).unwrap_or(0.0)
}

#[derive(Clone, Copy, Debug)]
struct Box2 {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Box2 {
    fn meets(&self, o: &Box2) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    fn meets_segment(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let r = legend::Rect {
            x0: self.x0.floor() as i32,
            y0: self.y0.floor() as i32,
            x1: self.x1.ceil() as i32,
            y1: self.y1.ceil() as i32,
        };
        r.meets_segment(a, b)
    }
}

/// The box a text element covers, estimated from its anchor, size and rotation: 0.55 em
/// a character (a sans-serif average), one em high.
fn text_box(a: &[(String, String)], text: &str) -> Box2 {
    let (x, y, fs) = (num(a, "x"), num(a, "y"), num(a, "font-size").max(1.0));
    let w = 0.55 * fs * text.chars().count() as f64;
    let dx0 = match get(a, "text-anchor") {
        Some("middle") => -w / 2.0,
        Some("end") => -w,
        _ => 0.0,
    };
    let (dy0, dy1) = match get(a, "dy") {
        Some("0.76em") => (0.0, fs),
        Some("0.5ex") => (-fs / 2.0, fs / 2.0),
        Some("-0.5ex") => (-fs, 0.0),
        _ => (-0.8 * fs, 0.2 * fs),
    };
    let corners = [(dx0, dy0), (dx0 + w, dy0), (dx0, dy1), (dx0 + w, dy1)];
    let angle = get(a, "transform")
        .and_then(|t| t.strip_prefix("rotate("))
        .and_then(|t| t.split([',', ' ', ')']).next())
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(0.0)
        .to_radians();
    let (s, c) = angle.sin_cos();
    let pts: Vec<(f64, f64)> = corners
        .iter()
        .map(|(dx, dy)| (x + dx * c - dy * s, y + dx * s + dy * c))
        .collect();
    let f = |g: fn(f64, f64) -> f64, i: usize| {
        pts.iter()
            .map(|p| if i == 0 { p.0 } else { p.1 })
            .reduce(g)
            .unwrap()
    };
    Box2 {
        x0: f(f64::min, 0),
        y0: f(f64::min, 1),
        x1: f(f64::max, 0),
        y1: f(f64::max, 1),
    }
}

/// Legends found and what overlaps them, over every `<svg>` of `doc`.
struct Findings {
    legends: usize,
    data: Vec<String>,
    text: Vec<String>,
}

fn check(doc: &str) -> Findings {
    let (border, ink) = (hex(legend::BORDER), hex(legend::INK));
    let mut f = Findings {
        legends: 0,
        data: vec![],
        text: vec![],
    };
    for svg in doc.split("<svg").skip(1) {
        let svg = svg.split("</svg>").next().unwrap_or("");
        let mut legends = vec![];
        let mut lines: Vec<Vec<(f64, f64)>> = vec![];
        let mut texts: Vec<(Box2, String)> = vec![];
        for piece in svg.split('<').skip(1) {
            let (tag, after) = piece.split_once('>').unwrap_or((piece, ""));
            let name = tag.split_whitespace().next().unwrap_or("");
            let a = attrs(tag);
            match name {
                "rect" if get(&a, "fill") == Some("none") && get(&a, "stroke") == Some(&border) => {
                    let (x, y) = (num(&a, "x"), num(&a, "y"));
                    legends.push(Box2 {
                        x0: x - 1.0,
                        y0: y - 1.0,
                        x1: x + num(&a, "width") + 1.0,
                        y1: y + num(&a, "height") + 1.0,
                    });
                }
                "polyline" if get(&a, "stroke") != Some("#E8E8E8") => {
                    let pts = get(&a, "points")
                        .unwrap_or("")
                        .split_whitespace()
                        .filter_map(|p| {
                            let (x, y) = p.split_once(',')?;
                            Some((x.parse().ok()?, y.parse().ok()?))
                        })
                        .collect();
                    lines.push(pts);
                }
                "circle" => lines.push(vec![(num(&a, "cx"), num(&a, "cy"))]),
                "text" if get(&a, "fill") != Some(&ink) => {
                    let t = after
                        .trim()
                        .replace("&lt;", "<")
                        .replace("&gt;", ">")
                        .replace("&amp;", "&");
                    if !t.is_empty() {
                        texts.push((text_box(&a, &t), t));
                    }
                }
                _ => {}
            }
        }
        for l in &legends {
            f.legends += 1;
            for line in &lines {
                let hit = match line.as_slice() {
                    [p] => l.meets_segment(*p, *p),
                    pts => pts.windows(2).any(|w| l.meets_segment(w[0], w[1])),
                };
                if hit {
                    f.data
                        .push(format!("{l:?}: {:?}…", &line[..line.len().min(3)]));
                }
            }
            for (b, t) in &texts {
                if l.meets(b) {
                    f.text.push(format!("{l:?}: text '{t}' at {b:?}"));
                }
            }
        }
    }
    f
}

fn assert_clear(what: &str, doc: &str, min_legends: usize) {
    let f = check(doc);
    assert!(
        f.legends >= min_legends,
        "{what}: {} legends found, expected at least {min_legends}",
        f.legends
    );
    assert!(
        f.data.is_empty() && f.text.is_empty(),
        "{what}: {} legends; {} data series and {} texts overlap one:\n{}\n{}",
        f.legends,
        f.data.len(),
        f.text.len(),
        f.data.join("\n"),
        f.text.join("\n")
    );
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A panel whose data pass through every spot a legend could take inside: the legend must
/// go beside the plotting area, and then covers nothing either.
#[test]
fn a_panel_full_of_data_gets_its_legend_beside_the_plot() {
    let t: Vec<f64> = (0..=400).map(|i| i as f64 / 400.0).collect();
    let zig: Vec<f64> = (0..=400)
        .map(|i| if i % 4 < 2 { -1.0 } else { 1.0 })
        .collect();
    let sine: Vec<f64> = t.iter().map(|x| (40.0 * x).sin()).collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.svg");
    svg_grid(&path, 1, 2, (520, 300), |i, area| {
        let s = [
            Series::measured("measured zigzag", &t, &zig, 6),
            Series::line("model", &t, &sine, 0),
            Series::points("dots", &t, &sine, 1),
        ];
        line_chart(area, &format!("panel {i}"), "t [s]", "y [-]", &s)
    })
    .unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    assert_clear("full panel", &svg, 2);
}

/// `fit --plot` of datasets/A (rig replayed at the reference values): pressures and
/// pressure residuals carry legends over dense data.
#[test]
fn fit_plot_legends_cover_no_data() {
    let mut files: Vec<_> = std::fs::read_dir(root().join("datasets/A"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    files.sort();
    let traces: Vec<pneuhyd::trace::Trace> = files
        .iter()
        .map(|f| pneuhyd::trace::read_trace(f, &Default::default()).unwrap())
        .collect();
    let fits: Vec<pneuhyd::fit::TraceFit> = traces
        .iter()
        .map(|t| pneuhyd::fit::TraceFit {
            y0: t.position[0],
            ..Default::default()
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("fit.svg");
    let rig = pneuhyd::params::Rig::reference();
    pneuhyd::fit::report::plot_fit(&svg, &rig, &traces, &fits, true).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert_clear("fit --plot datasets/A", &text, 2 * (traces.len() - 1));
}

/// The report's trace figures, drawn from the committed batch's curves.
#[test]
fn report_trace_figures_legends_cover_no_data() {
    let mut n = 0;
    for g in ["A", "B", "C", "D", "E"] {
        let p = root().join("fits/groups").join(g).join("curves.json");
        let Ok(text) = std::fs::read_to_string(&p) else {
            continue;
        };
        let curves: Curves = serde_json::from_str(&text).unwrap();
        for tc in &curves.traces {
            assert_clear(&format!("{g}/{}", tc.file), &trace_figure(tc), 0);
            n += check(&trace_figure(tc)).legends;
        }
    }
    assert!(n >= 8, "only {n} legends in the report's figures");
}

/// The committed report as CI renders it.
#[test]
fn committed_report_legends_cover_no_data() {
    let html = std::fs::read_to_string(root().join("fits/report.html")).unwrap();
    assert_clear("fits/report.html", &html, 8);
}
