//! The text report of a fit for the terminal: the parameter table (value, standard error,
//! 95% interval, unit), RMSE per trace and channel against the noise level, the work
//! done, and the warnings.

use super::outcome::{FitOutcome, TraceFit};
use std::fmt::Write;

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6e}")
    } else {
        "-".to_string()
    }
}

fn unit_of(channel: &str) -> &'static str {
    if channel == "position" {
        "m"
    } else {
        "Pa"
    }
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
        "  {:<w$}  {:<8}  {:>13}  {:>13}  {:>7}",
        "trace", "channel", "RMSE", "noise", "RMSE/σ"
    );
    for t in rows {
        for (c, r) in &t.rmse {
            let s = t.noise.get(c).copied().unwrap_or(f64::NAN);
            let _ = writeln!(
                out,
                "  {:<w$}  {:<8}  {:>11} {:<2}{:>11} {:<2}  {:>6.2}",
                t.source,
                c,
                num(*r),
                unit_of(c),
                num(s),
                unit_of(c),
                r / s
            );
        }
        let _ = writeln!(
            out,
            "  {:<w$}  {:<8}  {:>11} m   ± {}",
            t.source,
            "y0",
            num(t.y0),
            num(t.y0_stderr)
        );
    }
}

/// The report text. `wall_s` (printed only here, never in FIT.json) is the wall time.
pub fn text(out: &FitOutcome, wall_s: Option<f64>) -> String {
    let mut s = String::new();
    let names = &out.correlation.names;
    let w = names.iter().map(|n| n.len()).max().unwrap_or(9).max(9);
    let _ = writeln!(
        s,
        "{:<w$}  {:>13}  {:>13}  {:>29}  unit",
        "parameter", "value", "stderr", "95% interval"
    );
    for n in names {
        let p = &out.params[n];
        let _ = writeln!(
            s,
            "{:<w$}  {:>13}  {:>13}  [{:>13}, {:>13}]  {}{}",
            n,
            num(p.value),
            num(p.stderr),
            num(p.ci95[0]),
            num(p.ci95[1]),
            p.unit,
            match (p.log_space, p.ci95_method == "likelihood") {
                (true, true) => "  (log; interval from the likelihood)",
                (true, false) => "  (log)",
                (false, true) => "  (interval from the likelihood)",
                (false, false) => "",
            }
        );
    }
    if !out.profiles.is_empty() {
        let _ = writeln!(s, "profile-likelihood 95% intervals:");
        for (n, p) in &out.profiles {
            let _ = writeln!(s, "  {n}: [{}, {}]", num(p.ci95[0]), num(p.ci95[1]));
        }
    }
    if names.len() > 1 {
        let _ = writeln!(s, "correlation:");
        for (i, n) in names.iter().enumerate() {
            let row: Vec<String> = out.correlation.matrix[i]
                .iter()
                .map(|v| format!("{v:>7.3}"))
                .collect();
            let _ = writeln!(s, "  {n:<w$} {}", row.join(" "));
        }
    }
    let _ = writeln!(s, "fitted traces:");
    trace_rows(&mut s, &out.traces);
    if !out.validation.is_empty() {
        let _ = writeln!(s, "validation traces (rig fixed, only y0 fitted):");
        trace_rows(&mut s, &out.validation);
    }
    let _ = writeln!(
        s,
        "position RMSE {} m; residual variance {:.4} (1 = noise level), {} residuals, {} dof",
        num(out.rmse_position_m),
        out.residual_variance,
        out.n_residuals,
        out.dof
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

/// `fit --plot`: one row per trace — measured vs model position, position residual,
/// measured vs model pressures (those present), pressure residuals — replaying each trace
/// on the fitted rig from its fitted `y0` (`fits[k]` belongs to `traces[k]`).
pub fn plot_fit(
    path: &std::path::Path,
    fitted: &crate::params::Rig,
    traces: &[crate::trace::Trace],
    fits: &[TraceFit],
) -> Result<(), crate::error::Error> {
    use crate::plot::{line_chart, svg_grid, thin, Series};
    use crate::trace::Channel;
    const PRESSURES: [Channel; 4] = [Channel::PH1, Channel::PH2, Channel::PP1, Channel::PP2];
    let mut models = vec![];
    for (tr, f) in traces.iter().zip(fits) {
        models.push(super::replay::replay(fitted, tr, f.y0)?);
    }
    let cols = 4;
    svg_grid(path, traces.len(), cols, (520, 300), |i, area| {
        let (k, panel) = (i / cols, i % cols);
        let tr = &traces[k];
        let sim = &models[k];
        let idx = thin(tr.len(), 500);
        let t: Vec<f64> = idx.iter().map(|&i| tr.time[i]).collect();
        let name = std::path::Path::new(&tr.source)
            .file_name()
            .map_or(tr.source.clone(), |n| n.to_string_lossy().into_owned());
        let model = |c: Channel, i: usize| {
            super::replay::channel_value(c, &sim.samples.x[i]).unwrap_or(f64::NAN)
        };
        let meas = |c: Channel, i: usize| tr.value(c, i).unwrap_or(f64::NAN);
        match panel {
            0 | 1 => {
                let ym: Vec<f64> = idx
                    .iter()
                    .map(|&i| meas(Channel::Position, i) * 1e3)
                    .collect();
                let ys: Vec<f64> = idx
                    .iter()
                    .map(|&i| model(Channel::Position, i) * 1e3)
                    .collect();
                if panel == 0 {
                    line_chart(
                        area,
                        &format!("{name}: position"),
                        "t [s]",
                        "y [mm]",
                        &[
                            Series::points("measured", &t, &ym, 6),
                            Series::line("model", &t, &ys, 0),
                        ],
                    )
                } else {
                    let r: Vec<f64> = ym.iter().zip(&ys).map(|(m, s)| (s - m) * 1e3).collect();
                    line_chart(
                        area,
                        &format!("{name}: position residual"),
                        "t [s]",
                        "model - measured [µm]",
                        &[Series::points("", &t, &r, 0)],
                    )
                }
            }
            _ => {
                let present: Vec<Channel> =
                    PRESSURES.iter().copied().filter(|c| tr.has(*c)).collect();
                let data: Vec<(String, Vec<f64>, Vec<f64>)> = present
                    .iter()
                    .map(|&c| {
                        let m: Vec<f64> = idx.iter().map(|&i| meas(c, i) / 1e5).collect();
                        let s: Vec<f64> = idx.iter().map(|&i| model(c, i) / 1e5).collect();
                        (c.name().to_string(), m, s)
                    })
                    .collect();
                let labels: Vec<(String, String)> = data
                    .iter()
                    .map(|d| (format!("{} measured", d.0), format!("{} model", d.0)))
                    .collect();
                let resid: Vec<Vec<f64>> = data
                    .iter()
                    .map(|d| d.1.iter().zip(&d.2).map(|(m, s)| (s - m) * 100.0).collect())
                    .collect();
                let mut series = vec![];
                for (j, d) in data.iter().enumerate() {
                    if panel == 2 {
                        series.push(Series::points(&labels[j].0, &t, &d.1, 6));
                        series.push(Series::line(&labels[j].1, &t, &d.2, j));
                    } else {
                        series.push(Series::points(&d.0, &t, &resid[j], j));
                    }
                }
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
                        &format!("{name}: pressure residuals"),
                        "t [s]",
                        "model - measured [kPa]",
                        &series,
                    )
                }
            }
        }
    })?;
    Ok(())
}
