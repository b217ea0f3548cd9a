//! The text report of a fit for the terminal: the parameter table (value, standard error,
//! 95% interval, unit), RMSE per trace and channel against the noise level, the work
//! done, and the warnings.

use super::outcome::{Ci95Method, FitOutcome, TraceFit};
use crate::numfmt::{self, interval, quantity, sig, value_pm_unit};
use crate::trace::Channel;
use std::fmt::Write;

/// |correlation| from which a pair of parameters is listed (lmfit's default).
pub const CORRELATION_SHOWN: f64 = 0.1;

/// A channel's quantity (RMSE, noise) with three digits and its prefixed SI unit
/// (`10.2 µm`, `1.95 kPa`).
fn channel_quantity(channel: &str, v: f64) -> String {
    let unit = Channel::from_name(channel).map_or("", Channel::si_symbol);
    quantity(v, 3, unit)
}

/// The command phase of a trace's isolated jumps (docs/formats.md, "How a fit reads the
/// throttle"): fitted with its standard error, or the fixed one its replay named; `None`
/// for a trace without jumps.
fn phase_line(t: &TraceFit) -> Option<String> {
    if !t.command_phase.is_finite() {
        return None;
    }
    let jumps = match t.command_jumps {
        1 => "1 jump".to_string(),
        n => format!("{n} jumps"),
    };
    Some(if t.command_phase_stderr.is_finite() {
        format!(
            "{} of a sample period before the first sample logging each jump (fitted, \
             {jumps})",
            numfmt::value_pm(t.command_phase, t.command_phase_stderr)
        )
    } else {
        format!(
            "{} of a sample period ({}, fixed, {jumps})",
            sig(t.command_phase, 3),
            t.throttle_replay
        )
    })
}

fn trace_rows(out: &mut String, rows: &[TraceFit]) {
    let w = rows
        .iter()
        .map(|t| t.source.len())
        .max()
        .unwrap_or(5)
        .max(5);
    let _ = writeln!(
        out,
        "  {:<w$}  {:<8}  {:>10}  {:>10}  {:>7}",
        "trace", "channel", "RMSE", "noise", "RMSE/σ"
    );
    for t in rows {
        for (c, r) in &t.rmse {
            let s = t.noise.get(c).copied().unwrap_or(f64::NAN);
            let _ = writeln!(
                out,
                "  {:<w$}  {:<8}  {:>10}  {:>10}  {:>7.2}",
                t.source,
                c,
                channel_quantity(c, *r),
                channel_quantity(c, s),
                r / s
            );
        }
        let _ = writeln!(
            out,
            "  {:<w$}  {:<8}  {}",
            t.source,
            "y0",
            value_pm_unit(t.y0, t.y0_stderr, "m")
        );
        if let Some(line) = phase_line(t) {
            let _ = writeln!(out, "  {:<w$}  {:<8}  {line}", t.source, "phase");
        }
        // The eliminated sensor offsets (measured − model): a reading kPa off hints at a
        // drifting or mis-zeroed transducer, which the RMSEs above cannot show.
        if !t.sensor_offset.is_empty() {
            let list: Vec<String> = t
                .sensor_offset
                .iter()
                .map(|(c, v)| format!("{c} {}", channel_quantity(c, *v)))
                .collect();
            let _ = writeln!(
                out,
                "  {:<w$}  {:<8}  {}",
                t.source,
                "offsets",
                list.join(", ")
            );
        }
    }
}

/// One parameter's line parts: `value ± stderr unit (rel)`, the 95 % interval in the
/// same prefixed unit, and the notes (`init = 300`, log space, how the interval came).
fn param_cells(p: &super::outcome::ParamEstimate) -> [String; 3] {
    let (f, prefix) = numfmt::pm_prefix(p.value, p.stderr, &p.unit);
    let unit = if p.unit == "-" {
        String::new()
    } else {
        format!(" {prefix}{}", p.unit)
    };
    let [lo, hi] = interval(p.ci95[0] / f, p.ci95[1] / f, 4);
    let mut notes = vec![format!("init = {}", quantity(p.start, 6, &p.unit))];
    if p.log_space {
        notes.push("log".into());
    }
    match p.ci95_method {
        Ci95Method::Likelihood => notes.push("interval from the likelihood".into()),
        Ci95Method::Coloured => notes.push("interval for coloured residuals".into()),
        _ => {}
    }
    [
        value_pm_unit(p.value, p.stderr, &p.unit),
        format!("[{lo}, {hi}]{unit}"),
        format!("({})", notes.join("; ")),
    ]
}

/// The pairs of parameters with |correlation| >= [`CORRELATION_SHOWN`], strongest first
/// (ties: in name order), as `a, b: +0.981`.
fn correlated_pairs(out: &FitOutcome) -> Vec<String> {
    let names = &out.correlation.names;
    let mut pairs: Vec<(f64, &str, &str)> = vec![];
    for (i, a) in names.iter().enumerate() {
        for (j, b) in names.iter().enumerate().skip(i + 1) {
            let r = out
                .correlation
                .matrix
                .get(i)
                .and_then(|row| row.get(j))
                .copied()
                .unwrap_or(f64::NAN);
            if r.abs() >= CORRELATION_SHOWN {
                pairs.push((r, a, b));
            }
        }
    }
    pairs.sort_by(|x, y| y.0.abs().total_cmp(&x.0.abs()));
    pairs
        .into_iter()
        .map(|(r, a, b)| format!("{a}, {b}: {r:+.3}"))
        .collect()
}

/// The per-trace values of each parameter that differs by trace, their mean and their
/// spread (docs/effects.md, "Per-trace parameters").
fn per_trace_rows(s: &mut String, out: &FitOutcome) {
    for (name, p) in &out.per_trace {
        let how = if p.kind == "thermal" {
            format!(
                "per trace by the thermal law at each run's oil temperature (reference {} °C)",
                crate::thermal::T_REF_C
            )
        } else {
            "fitted per trace".to_string()
        };
        let _ = writeln!(s, "{name}, {how}:");
        let w = p.traces.iter().map(|t| t.source.len()).max().unwrap_or(5);
        for t in &p.traces {
            let [lo, hi] = interval(t.ci95[0], t.ci95[1], 4);
            let temp = t
                .oil_temp_c
                .map_or(String::new(), |c| format!("  at {} °C", numfmt::sig(c, 4)));
            let _ = writeln!(
                s,
                "  {:<w$}  {}  [{lo}, {hi}]{temp}",
                t.source,
                value_pm_unit(t.value, t.stderr, &p.unit)
            );
        }
        let _ = writeln!(
            s,
            "  mean {}; spread (sd across traces) {}; half range {} %; homogeneity χ² {} on {} dof (1 % critical {})",
            value_pm_unit(p.mean, p.mean_stderr, &p.unit),
            value_pm_unit(p.sd, p.sd_stderr, &p.unit),
            numfmt::sig(100.0 * p.half_range_rel, 3),
            numfmt::sig(p.homogeneity, 4),
            p.homogeneity_dof,
            numfmt::sig(p.homogeneity_crit_1pct, 4)
        );
    }
}

/// AIC and BIC of the fit, `‖r‖² + 2k` and `‖r‖² + k ln n` with `k = n − dof` (every
/// fitted coordinate: parameters, initial positions, eliminated offsets), as the
/// structure selection defines them (docs/effects.md).
pub fn information_criteria(out: &FitOutcome) -> (f64, f64, usize) {
    let n = out.n_residuals;
    let k = n.saturating_sub(out.dof);
    let rr = 2.0 * out.cost;
    (
        rr + 2.0 * k as f64,
        rr + k as f64 * (n.max(1) as f64).ln(),
        k,
    )
}

/// The report text. `wall_s` (printed only here, never in FIT.json) is the wall time.
pub fn text(out: &FitOutcome, wall_s: Option<f64>) -> String {
    let mut s = String::new();
    let names = &out.correlation.names;
    let w = names.iter().map(|n| n.len()).max().unwrap_or(9).max(9);
    let cells: Vec<[String; 3]> = names.iter().map(|n| param_cells(&out.params[n])).collect();
    let wv = cells
        .iter()
        .map(|c| c[0].chars().count())
        .max()
        .unwrap_or(0);
    let wi = cells
        .iter()
        .map(|c| c[1].chars().count())
        .max()
        .unwrap_or(0);
    let head = format!(
        "{:<w$}  {:<wv$}  95% interval",
        "parameter", "value ± stderr (relative)"
    );
    let _ = writeln!(s, "{head}");
    for (n, c) in names.iter().zip(&cells) {
        let _ = writeln!(
            s,
            "{n:<w$}  {}{}  {}{}  {}",
            c[0],
            " ".repeat(wv - c[0].chars().count()),
            c[1],
            " ".repeat(wi - c[1].chars().count()),
            c[2]
        );
    }
    per_trace_rows(&mut s, out);
    if !out.profiles.is_empty() {
        let _ = writeln!(s, "profile-likelihood 95% intervals:");
        for (n, p) in &out.profiles {
            let [lo, hi] = interval(p.ci95[0], p.ci95[1], 4);
            let unit = out.params.get(n).map_or("", |p| p.unit.as_str());
            let _ = writeln!(s, "  {n}: [{lo}, {hi}] {unit}");
        }
    }
    if names.len() > 1 {
        let pairs = correlated_pairs(out);
        if pairs.is_empty() {
            let _ = writeln!(s, "correlations: none with |r| >= {CORRELATION_SHOWN}");
        } else {
            let _ = writeln!(
                s,
                "correlations (|r| >= {CORRELATION_SHOWN}, strongest first):"
            );
            for p in pairs {
                let _ = writeln!(s, "  {p}");
            }
        }
    }
    let _ = writeln!(s, "fitted traces:");
    trace_rows(&mut s, &out.traces);
    if !out.validation.is_empty() {
        let _ = writeln!(
            s,
            "validation traces (rig fixed, only y0 and a command phase fitted):"
        );
        trace_rows(&mut s, &out.validation);
    }
    let (aic, bic, k) = information_criteria(out);
    let _ = writeln!(
        s,
        "position RMSE {}; residual variance {} (1 = noise level), {} residuals, {} dof",
        quantity(out.rmse_position_m, 3, "m"),
        sig(out.residual_variance, 4),
        out.n_residuals,
        out.dof
    );
    let _ = writeln!(
        s,
        "AIC {aic:.1}, BIC {bic:.1} ({k} fitted coordinates: parameters, initial positions, offsets)"
    );
    let _ = write!(
        s,
        "{}; {} iterations, {} simulations",
        out.reason, out.iterations, out.simulations
    );
    if let Some(t) = wall_s {
        let _ = write!(s, ", wall time {t:.3} s");
    }
    let _ = writeln!(s);
    for w in &out.warnings {
        let _ = writeln!(s, "warning: {w}");
    }
    s
}

/// Buckets of [`crate::plot::decimate`] per series of `fit --plot`: at most 202 points a
/// series (about one per 2 px of a panel), every peak kept; the eight traces of
/// datasets/A plot to about 460 kB (the limit tested is 500 kB; 4.1 MB before).
pub const PLOT_BUCKETS: usize = 100;

/// `fit --plot`: one row per trace — measured vs model position, position residual,
/// measured vs model pressures, pressure residuals (the panels of channels the trace has;
/// residuals are measured − model, pressures less the eliminated sensor offset, i.e.
/// each channel's mean residual, when offsets are eliminated) — replaying each trace on
/// the fitted rig from its fitted `y0` (`fits[k]` belongs to `traces[k]`). Every series is
/// decimated for display with its peaks kept.
pub fn plot_fit(
    path: &std::path::Path,
    fitted: &crate::params::Rig,
    traces: &[crate::trace::Trace],
    fits: &[TraceFit],
    offsets_eliminated: bool,
) -> Result<(), crate::error::Error> {
    use crate::plot::{decimate, line_chart, svg_grid, Series};
    let mut models = vec![];
    for (tr, f) in traces.iter().zip(fits) {
        models.push(crate::fit::evaluation::replay::replay_fitted(
            fitted, tr, f,
        )?);
    }
    // Panels of a row: position, its residual, then (when the trace has pressures) the
    // pressures and their residuals.
    let panels = |tr: &crate::trace::Trace| -> usize {
        if Channel::PRESSURES.iter().any(|c| tr.has(*c)) {
            4
        } else {
            2
        }
    };
    let cols = traces.iter().map(panels).max().unwrap_or(2);
    svg_grid(path, traces.len(), cols, (520, 300), |i, area| {
        let (k, panel) = (i / cols, i % cols);
        let tr = &traces[k];
        if panel >= panels(tr) {
            return Ok(());
        }
        let sim = &models[k];
        let name = std::path::Path::new(&tr.source)
            .file_name()
            .map_or(tr.source.clone(), |n| n.to_string_lossy().into_owned());
        // Measured, model and residual of a channel at full resolution, scaled by `f`.
        let curves = |c: Channel, f: f64| {
            let m: Vec<f64> = (0..tr.len())
                .map(|i| tr.value(c, i).unwrap_or(f64::NAN) * f)
                .collect();
            let s: Vec<f64> = (0..tr.len())
                .map(|i| {
                    sim.samples
                        .x
                        .get(i)
                        .and_then(|x| crate::fit::evaluation::replay::channel_value(c, x))
                        .unwrap_or(f64::NAN)
                        * f
                })
                .collect();
            let mut r: Vec<f64> = m.iter().zip(&s).map(|(m, s)| m - s).collect();
            if c.is_pressure() && offsets_eliminated {
                let fin: Vec<f64> = r.iter().copied().filter(|x| x.is_finite()).collect();
                if !fin.is_empty() {
                    let mean = fin.iter().sum::<f64>() / fin.len() as f64;
                    r.iter_mut().for_each(|x| *x -= mean);
                }
            }
            (m, s, r)
        };
        let dec = |y: &[f64]| decimate(&tr.time, y, PLOT_BUCKETS);
        if panel < 2 {
            let (m, s, r) = curves(Channel::Position, 1e3);
            if panel == 0 {
                let (tm, ym) = dec(&m);
                let (ts, ys) = dec(&s);
                line_chart(
                    area,
                    &format!("{name}: position"),
                    "t [s]",
                    "y [mm]",
                    &[
                        Series::measured("measured", &tm, &ym, 6),
                        Series::line("model", &ts, &ys, 0),
                    ],
                )
            } else {
                let r: Vec<f64> = r.iter().map(|x| x * 1e3).collect();
                let (tr_, yr) = dec(&r);
                line_chart(
                    area,
                    &format!("{name}: position residual"),
                    "t [s]",
                    "measured - model [µm]",
                    &[Series::line("", &tr_, &yr, 0)],
                )
            }
        } else {
            let present: Vec<Channel> = Channel::PRESSURES
                .iter()
                .copied()
                .filter(|c| tr.has(*c))
                .collect();
            let mut owned: Vec<(String, Vec<f64>, Vec<f64>)> = vec![];
            for &c in &present {
                let (m, s, r) = curves(c, 1e-5);
                if panel == 2 {
                    let (tm, ym) = dec(&m);
                    let (ts, ys) = dec(&s);
                    owned.push((format!("{c} measured"), tm, ym));
                    owned.push((format!("{c} model"), ts, ys));
                } else {
                    let r: Vec<f64> = r.iter().map(|x| x * 100.0).collect();
                    let (t, y) = dec(&r);
                    owned.push((c.name().to_string(), t, y));
                }
            }
            let series: Vec<Series> = owned
                .iter()
                .enumerate()
                .map(|(n, (label, t, y))| {
                    if panel == 2 {
                        if n % 2 == 0 {
                            Series::measured(label, t, y, n / 2)
                        } else {
                            Series::line(label, t, y, n / 2)
                        }
                    } else {
                        Series::line(label, t, y, n)
                    }
                })
                .collect();
            if panel == 2 {
                line_chart(
                    area,
                    &format!("{name}: pressures"),
                    "t [s]",
                    "p [bar]",
                    &series,
                )
            } else {
                line_chart(
                    area,
                    &format!(
                        "{name}: pressure residuals{}",
                        if offsets_eliminated {
                            " (offsets eliminated)"
                        } else {
                            ""
                        }
                    ),
                    "t [s]",
                    "measured - model [kPa]",
                    &series,
                )
            }
        }
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::outcome::{Correlation, ParamEstimate};

    fn outcome() -> FitOutcome {
        let mut out = FitOutcome::default();
        let p = |value, stderr, lo, hi, unit: &str, start| ParamEstimate {
            value,
            stderr,
            ci95: [lo, hi],
            unit: unit.into(),
            start,
            log_space: true,
            ci95_method: Ci95Method::Linear,
            ..ParamEstimate::default()
        };
        out.params.insert(
            "c_eta".into(),
            p(260.00612, 0.01213, 259.9823, 260.0299, "N s/m", 300.0),
        );
        out.params.insert(
            "e_oil".into(),
            p(9.0034e8, 1.2e6, 8.98e8, 9.027e8, "Pa", 7e8),
        );
        let mut f_c = p(0.0, 0.5, 0.0, 0.98, "N", 10.0);
        f_c.log_space = false;
        out.params.insert("f_c".into(), f_c);
        out.correlation = Correlation {
            names: vec!["c_eta".into(), "e_oil".into(), "f_c".into()],
            matrix: vec![
                vec![1.0, -0.05, 0.62],
                vec![-0.05, 1.0, -0.981],
                vec![0.62, -0.981, 1.0],
            ],
        };
        out.cost = 1000.0;
        out.n_residuals = 2010;
        out.dof = 2000;
        out.residual_variance = 1.0;
        out.rmse_position_m = 1.02e-5;
        out
    }

    #[test]
    fn parameters_show_the_digits_their_error_supports() {
        let t = text(&outcome(), None);
        let line = |name: &str| {
            t.lines()
                .find(|l| l.starts_with(name))
                .unwrap_or_else(|| panic!("{name} in\n{t}"))
                .to_string()
        };
        let c = line("c_eta");
        assert!(c.contains("260.006 ± 0.012 N s/m (0.0047 %)"), "{c}");
        assert!(c.contains("[259.98, 260.03] N s/m"), "{c}");
        assert!(c.contains("(init = 300 N s/m; log)"), "{c}");
        let e = line("e_oil");
        assert!(e.contains("900.3 ± 1.2 MPa (0.13 %)"), "{e}");
        assert!(e.contains("[898, 902.7] MPa"), "{e}");
        assert!(e.contains("(init = 700 MPa; log)"), "{e}");
        let f = line("f_c");
        assert!(
            f.contains("0 ± 0.50 N") && f.contains("(init = 10 N)"),
            "{f}"
        );
        assert!(!t.contains("e0"), "no 0.000000e0 style numbers:\n{t}");
    }

    #[test]
    fn a_parameter_its_error_does_not_determine_shows_its_own_digits() {
        // The fit that printed `v_p0 0 ± 0.20 m^3 (505846 %)` for a value of 4.0e-5, and a
        // sensor delay of 0.4 ms ± 3 ms, whose interval is in the error's prefix too.
        let mut out = outcome();
        let mut p = out.params["c_eta"].clone();
        p.value = 3.954e-5;
        p.stderr = 0.2;
        p.ci95 = [2.4e-7, 2.4e-3];
        p.unit = "m^3".into();
        p.start = 2e-5;
        out.params.insert("v_p0".into(), p.clone());
        p.value = 4.0e-4;
        p.stderr = 3.0e-3;
        p.ci95 = [0.0, 6.3e-3];
        p.unit = "s".into();
        p.log_space = false;
        out.params.insert("sensor_delay".into(), p);
        out.correlation = Correlation {
            names: vec!["v_p0".into(), "sensor_delay".into()],
            matrix: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
        };
        let t = text(&out, None);
        let line = |name: &str| t.lines().find(|l| l.starts_with(name)).unwrap().to_string();
        let v = line("v_p0");
        assert!(v.contains("4.0e-5 ± 0.2 m^3, undetermined"), "{v}");
        assert!(!v.contains('%') && !v.contains(" 0 ±"), "{v}");
        let d = line("sensor_delay");
        assert!(
            d.contains("0.40 ± 3 ms, undetermined") && d.contains("[0, 6.3] ms"),
            "{d}"
        );
    }

    #[test]
    fn correlations_are_sorted_pairs_and_the_criteria_are_printed() {
        let t = text(&outcome(), None);
        let i = t
            .find("correlations (|r| >= 0.1, strongest first):")
            .expect(&t);
        let rest: Vec<&str> = t[i..].lines().skip(1).take(2).collect();
        assert_eq!(
            rest,
            ["  e_oil, f_c: -0.981", "  c_eta, f_c: +0.620"],
            "{t}"
        );
        assert!(!t.contains("c_eta, e_oil"), "{t}");
        // ‖r‖² = 2000, k = 10: AIC = 2020, BIC = 2000 + 10 ln 2010.
        let (aic, bic, k) = information_criteria(&outcome());
        assert_eq!((aic, k), (2020.0, 10));
        assert!((bic - (2000.0 + 10.0 * 2010f64.ln())).abs() < 1e-9);
        assert!(t.contains("AIC 2020.0, BIC 2076.1 (10 fitted"), "{t}");
    }

    #[test]
    fn the_fit_plot_of_a_dataset_is_small_and_has_the_panels_of_its_channels() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/A");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        files.sort();
        let traces: Vec<crate::trace::Trace> = files
            .iter()
            .map(|f| crate::trace::read_trace(f, &Default::default()).unwrap())
            .collect();
        let fits: Vec<TraceFit> = traces
            .iter()
            .map(|t| TraceFit {
                y0: t.position[0],
                ..TraceFit::default()
            })
            .collect();
        let tmp = tempfile::tempdir().unwrap();
        let svg = tmp.path().join("fit.svg");
        plot_fit(&svg, &crate::params::Rig::reference(), &traces, &fits, true).unwrap();
        let text = std::fs::read_to_string(&svg).unwrap();
        eprintln!("fit --plot of datasets/A: {} bytes", text.len());
        assert!(text.len() < 500_000, "{} bytes", text.len());
        assert!(text.contains("speed_u060.csv: pressure residuals (offsets eliminated)"));
        assert!(text.contains("measured - model [kPa]"));
        assert!(text.contains("sequence_no_pressures.csv: position residual"));
        assert!(!text.contains("sequence_no_pressures.csv: pressures"));
    }
}
