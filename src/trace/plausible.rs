//! Plausibility checks of a measured trace before it is fitted (docs/formats.md, "Checks
//! before a fit").
//!
//! The reader accepts any well-formed file; a fit of a well-formed file in the wrong units
//! still "converges" — positions in millimetres in a `position_m` column give an RMSE of
//! 100 m, a retract run without `# valve = -1` puts every parameter on a bound. These
//! checks catch the usual slips from what the values themselves say, and name the column
//! and the fix in one line:
//!
//! - the position outside `[−0.01, stroke + 0.01]` m (millimetres?);
//! - a pressure (a chamber's or the logged supply's) outside 1 kPa – 100 MPa absolute
//!   (bar, bar gauge, gauge Pa?), constant or not (0 Pa throughout: an unplugged sensor);
//! - sample intervals that are not seconds (milliseconds?);
//! - motion against the `valve` sign (a retract run without `# valve = -1`?);
//! - a throttle that never opens, and a constant channel: warnings only, since a locked
//!   run from the valve switch or a quantised sensor at rest can be meant.
//!
//! Errors stop `fit` (exit 2) and make a `calibrate` trace an error row; `--no-checks`
//! skips them all. The thresholds are generous: every shipped dataset passes far inside.

use super::{Channel, Trace};
use crate::error::InputError;

/// Margin beyond the stroke that a position may read, m: sensor offset and end-stop
/// overtravel.
pub const POSITION_MARGIN: f64 = 0.01;

/// Lowest plausible absolute pressure, Pa: well below any chamber's (the oil cavitates
/// and air cannot be drawn below a few kPa), well above a value in bar.
pub const PRESSURE_MIN: f64 = 1e3;

/// Highest plausible absolute pressure, Pa: far above any pneumatic supply or hydraulic
/// precharge of such a rig.
pub const PRESSURE_MAX: f64 = 1e8;

/// Longest plausible median sample interval, s. This actuator strokes in well under a
/// second, so a logger for it samples at 100 Hz or faster; a median of 50 ms or more is
/// almost always a time column in milliseconds (1 kHz in ms reads as 1 s).
pub const MAX_MEDIAN_INTERVAL: f64 = 0.05;

/// Net travel against the valve's direction above which a run is refused, m: far above
/// any sensor noise, far below a stroke.
pub const AGAINST_VALVE_TRAVEL: f64 = 1e-3;

/// How bad a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// The trace cannot be fitted as it stands (exit 2, or an error row in a batch).
    Error,
    /// Worth a look, but can be meant; the fit goes on.
    Warning,
}

/// One finding: its severity and the one-line message (file, column, the fix).
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// Error or warning.
    pub severity: Severity,
    /// One line: file, column, what is wrong, the likely fix.
    pub message: String,
}

/// Every finding for `trace` on a rig of the given `stroke` (m), errors first.
pub fn check(trace: &Trace, stroke: f64) -> Vec<Finding> {
    let mut out: Vec<Finding> = [
        time_scale(trace),
        position_range(trace, stroke),
        valve_direction(trace),
    ]
    .into_iter()
    .flatten()
    .collect();
    out.extend(pressure_ranges(trace));
    out.extend(throttle_never_opens(trace));
    out.extend(constant_channels(trace));
    out.sort_by_key(|f| f.severity != Severity::Error);
    out
}

/// The first error as an [`InputError`]; otherwise the warnings' messages.
pub fn require(trace: &Trace, stroke: f64) -> Result<Vec<String>, InputError> {
    let findings = check(trace, stroke);
    if let Some(e) = findings.iter().find(|f| f.severity == Severity::Error) {
        return Err(InputError::new(e.message.clone()));
    }
    Ok(findings.into_iter().map(|f| f.message).collect())
}

fn error(message: String) -> Finding {
    Finding {
        severity: Severity::Error,
        message: format!("{message} (`no_checks` skips this check)"),
    }
}

fn warning(message: String) -> Finding {
    Finding {
        severity: Severity::Warning,
        message,
    }
}

/// The measured values of a channel (gaps left out).
fn values(trace: &Trace, c: Channel) -> Vec<f64> {
    match c {
        Channel::Time => trace.time.clone(),
        Channel::Position => trace.position.clone(),
        _ => trace
            .channel(c)
            .map(|v| v.iter().flatten().copied().collect())
            .unwrap_or_default(),
    }
}

fn min_max(v: &[f64]) -> Option<(f64, f64)> {
    let first = *v.first()?;
    Some(
        v.iter()
            .fold((first, first), |(lo, hi), &x| (lo.min(x), hi.max(x))),
    )
}

/// The median of `v` (empty: `None`).
fn median(v: Vec<f64>) -> Option<f64> {
    (!v.is_empty()).then(|| crate::stats::median(&v))
}

fn time_scale(t: &Trace) -> Option<Finding> {
    let dt = median(t.time.windows(2).map(|w| w[1] - w[0]).collect())?;
    (dt >= MAX_MEDIAN_INTERVAL).then(|| {
        error(format!(
            "{}: column '{}': the median sample interval is {} s ({} Hz), too slow for this \
             rig: milliseconds? name the column {}",
            t.source,
            Channel::Time.si_column(),
            g(dt),
            g(1.0 / dt),
            Channel::Time.column(super::Unit::Ms)
        ))
    })
}

fn position_range(t: &Trace, stroke: f64) -> Option<Finding> {
    let (lo, hi) = min_max(&t.position)?;
    let (a, b) = (-POSITION_MARGIN, stroke + POSITION_MARGIN);
    if lo >= a && hi <= b {
        return None;
    }
    let fix = if lo / 1000.0 >= a && hi / 1000.0 <= b {
        format!(
            "millimetres? name the column {}",
            Channel::Position.column(super::Unit::Mm)
        )
    } else {
        "check the unit, and the rig's stroke (`set` stroke=VALUE)".to_string()
    };
    Some(error(format!(
        "{}: column '{}': values {} .. {} m lie outside the stroke [{}, {}] m: {fix}",
        t.source,
        Channel::Position.si_column(),
        g(lo),
        g(hi),
        g(a),
        g(b)
    )))
}

fn pressure_ranges(t: &Trace) -> Vec<Finding> {
    let mut out = vec![];
    // The logged supply is an absolute pressure like the chambers' (the readers already
    // refuse one at or below 0 Pa, naming the line).
    for c in Channel::PRESSURES.into_iter().chain([Channel::Supply]) {
        let Some((lo, hi)) = min_max(&values(t, c)) else {
            continue;
        };
        // A constant channel gets the same range check as any other: −5e5 Pa or 1e12 Pa
        // throughout is no pressure either (a fit of it "converges", with a sensor
        // offset of 1e12 Pa). Only its message differs: 0 Pa throughout is a sensor that
        // is not plugged in.
        if lo >= PRESSURE_MIN && hi <= PRESSURE_MAX {
            continue;
        }
        if lo == 0.0 && hi == 0.0 {
            out.push(error(format!(
                "{}: channel '{}' reads 0 Pa (absolute) in every sample, which no pressure \
                 is: an unplugged sensor? drop the column (or map it away)",
                t.source,
                c.name()
            )));
            continue;
        }
        let bar = c.column(super::Unit::Bar);
        let barg = c.column(super::Unit::Barg);
        let fix = if hi < PRESSURE_MIN {
            format!("bar? name the column {bar} (absolute) or {barg} (gauge)")
        } else if lo < PRESSURE_MIN {
            format!("gauge pressures? give them absolute, or in bar gauge as {barg}")
        } else {
            "check the unit: pressures are Pa absolute".to_string()
        };
        let values = if lo == hi {
            format!("is constant at {} Pa, outside", g(lo))
        } else {
            format!("values {} .. {} Pa lie outside", g(lo), g(hi))
        };
        out.push(error(format!(
            "{}: column '{}': {values} 1 kPa .. 100 MPa absolute: {fix}",
            t.source,
            c.si_column(),
        )));
    }
    out
}

fn valve_direction(t: &Trace) -> Option<Finding> {
    let valve = t.valve().ok()?;
    let n = t.position.len();
    let k = (n / 20).clamp(1, 50);
    if n < 2 * k {
        return None;
    }
    let start = median(t.position[..k].to_vec())?;
    let end = median(t.position[n - k..].to_vec())?;
    let travel = end - start;
    if f64::from(valve) * travel > -AGAINST_VALVE_TRAVEL {
        return None;
    }
    let (moves, drives, fix) = if valve > 0 {
        (
            "falls",
            "valve = 1 (extend) drives it up",
            "a retract run? add `# valve = -1` to the file, or give `valve` FILE:-1",
        )
    } else {
        (
            "rises",
            "valve = -1 (retract) drives it down",
            "an extend run? set `# valve = 1` in the file, or give `valve` FILE:1",
        )
    };
    Some(error(format!(
        "{}: column '{}': the position {moves} by {} mm, but {drives}: {fix}",
        t.source,
        Channel::Position.si_column(),
        g(travel.abs() * 1e3),
    )))
}

fn throttle_never_opens(t: &Trace) -> Option<Finding> {
    let (_, hi) = min_max(&values(t, Channel::Throttle))?;
    (hi <= 0.0).then(|| {
        warning(format!(
            "{}: column '{}' is 0 throughout: the load stays locked, so this trace informs \
             only the pressures (meant, for a run from the valve switch?)",
            t.source,
            Channel::Throttle.si_column()
        ))
    })
}

fn constant_channels(t: &Trace) -> Vec<Finding> {
    Channel::FITTED
        .into_iter()
        .filter_map(|c| {
            let v = values(t, c);
            let (lo, hi) = min_max(&v)?;
            (v.len() >= 3 && lo == hi).then(|| {
                warning(format!(
                    "{}: column '{}' is constant ({} {} in all {} samples): a sensor that \
                     did not record? its residuals say nothing then; drop the column",
                    t.source,
                    c.si_column(),
                    g(lo),
                    c.si_symbol(),
                    v.len()
                ))
            })
        })
        .collect()
}

/// A value with four significant digits, as a message shows it.
fn g(x: f64) -> String {
    crate::numfmt::sig(x, 4)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 s extend run at 1 kHz: 20 mm to 120 mm, pressures of a few bar.
    fn run() -> Trace {
        let n = 2001;
        let time: Vec<f64> = (0..n).map(|k| k as f64 * 1e-3).collect();
        let position = time.iter().map(|t| 0.02 + 0.05 * t).collect();
        let mut tr = Trace::new("run.csv", time.clone(), position);
        let p = |base: f64| Some(time.iter().map(|t| Some(base + 1e4 * t)).collect());
        tr.throttle = Some(time.iter().map(|t| Some((t / 0.1).min(1.0))).collect());
        tr.p_h1 = p(5.3e5);
        tr.p_h2 = p(2.0e5);
        tr.p_p1 = p(7.0e5);
        tr.p_p2 = p(1.0e5);
        tr
    }

    fn only_error(tr: &Trace) -> String {
        let e = require(tr, 0.5).expect_err("an error");
        let shown = e.to_string();
        assert!(!shown.contains('\n'), "{shown}");
        shown
    }

    #[test]
    fn a_plausible_run_passes_without_findings() {
        assert_eq!(check(&run(), 0.5), vec![]);
    }

    #[test]
    fn a_logged_supply_in_bar_or_gauge_is_named_like_a_chamber_pressure() {
        let mut tr = run();
        tr.p_s = Some(vec![Some(6.8e5); tr.len()]);
        assert_eq!(check(&tr, 0.5), vec![]);
        tr.p_s = Some(vec![Some(6.8); tr.len()]);
        let m = only_error(&tr);
        assert!(
            m.starts_with("run.csv: column 'p_s_pa': is constant at 6.8 Pa"),
            "{m}"
        );
        assert!(
            m.contains("name the column p_s_bar (absolute) or p_s_barg"),
            "{m}"
        );
        tr.p_s = Some((0..tr.len()).map(|k| Some(5e5 + k as f64 * 1e6)).collect());
        assert!(only_error(&tr).contains("lie outside 1 kPa .. 100 MPa"));
    }

    #[test]
    fn millimetres_in_a_metre_column_are_named_with_the_fix() {
        let mut tr = run();
        tr.position.iter_mut().for_each(|y| *y *= 1000.0);
        let m = only_error(&tr);
        assert!(
            m.starts_with("run.csv: column 'position_m': values 20 .. 120 m"),
            "{m}"
        );
        assert!(
            m.contains("millimetres? name the column position_mm"),
            "{m}"
        );
        // Beyond the stroke but not millimetres: the unit and the stroke are questioned.
        let mut tr = run();
        tr.position[7] = 600.0;
        assert!(only_error(&tr).contains("`set` stroke=VALUE"));
        // The margin: 5 mm beyond either end is a sensor offset, not an error.
        let mut tr = run();
        tr.position[7] = -0.005;
        assert!(require(&tr, 0.5).is_ok());
    }

    #[test]
    fn bar_and_gauge_pressures_in_pascal_columns_are_named_with_the_fix() {
        let mut tr = run();
        for v in tr.p_p1.as_mut().unwrap().iter_mut().flatten() {
            *v /= 1e5;
        }
        let m = only_error(&tr);
        assert!(
            m.starts_with("run.csv: column 'p_p1_pa': values 7 .. 7.2 Pa"),
            "{m}"
        );
        assert!(
            m.contains("name the column p_p1_bar (absolute) or p_p1_barg"),
            "{m}"
        );
        let mut tr = run();
        for v in tr.p_p2.as_mut().unwrap().iter_mut().flatten() {
            *v -= 1.013e5;
        }
        let m = only_error(&tr);
        assert!(
            m.contains("'p_p2_pa'") && m.contains("gauge pressures?"),
            "{m}"
        );
        let mut tr = run();
        tr.p_h1.as_mut().unwrap()[3] = Some(2e8);
        assert!(only_error(&tr).contains("'p_h1_pa'"));
        // A gap in a channel is no value.
        let mut tr = run();
        tr.p_h2.as_mut().unwrap()[3] = None;
        assert!(require(&tr, 0.5).is_ok());
    }

    #[test]
    fn milliseconds_in_a_seconds_column_are_named_with_the_fix() {
        let mut tr = run();
        tr.time.iter_mut().for_each(|t| *t *= 1000.0);
        let m = only_error(&tr);
        assert!(
            m.starts_with("run.csv: column 'time_s': the median sample interval is 1 s (1 Hz)"),
            "{m}"
        );
        assert!(m.contains("milliseconds? name the column time_ms"), "{m}");
        // 100 Hz is slow but plausible; one long gap does not move the median.
        let mut tr = run();
        tr.time.iter_mut().for_each(|t| *t *= 10.0);
        assert!(require(&tr, 0.5).is_ok());
    }

    #[test]
    fn motion_against_the_valve_sign_names_the_valve_metadata() {
        let mut tr = run();
        tr.position.reverse();
        let m = only_error(&tr);
        assert!(
            m.contains("the position falls by 97.55 mm, but valve = 1"),
            "{m}"
        );
        assert!(m.contains("add `# valve = -1` to the file"), "{m}");
        tr.set_meta("valve", "-1");
        assert!(require(&tr, 0.5).is_ok());
        let mut tr = run();
        tr.set_meta("valve", "-1");
        assert!(only_error(&tr).contains("set `# valve = 1`"));
        // Noise-sized travel either way is no motion.
        let mut tr = run();
        tr.position.iter_mut().for_each(|y| *y = 0.1);
        tr.position[2000] = 0.0995;
        assert!(check(&tr, 0.5)
            .iter()
            .all(|f| f.severity == Severity::Warning));
    }

    #[test]
    fn a_constant_pressure_gets_the_range_check_of_any_channel() {
        for (v, want) in [
            (
                -5e5,
                "column 'p_h2_pa': is constant at -500000 Pa, outside 1 kPa .. 100 MPa",
            ),
            (1e12, "column 'p_h2_pa': is constant at 1e12 Pa, outside"),
            (0.0, "channel 'p_h2' reads 0 Pa (absolute) in every sample"),
        ] {
            let mut tr = run();
            tr.p_h2 = Some(vec![Some(v); tr.len()]);
            let e = only_error(&tr);
            assert!(e.contains(want), "{v}: {e}");
        }
        // A constant value inside the range stays a warning (a sensor at rest).
        let mut tr = run();
        tr.p_h2 = Some(vec![Some(5e5); tr.len()]);
        let w = require(&tr, 0.5).expect("warnings only");
        assert!(
            w.iter().any(|w| w.contains("'p_h2_pa' is constant")),
            "{w:?}"
        );
    }

    #[test]
    fn a_closed_throttle_and_a_constant_channel_are_warnings() {
        let mut tr = run();
        tr.throttle = Some(vec![Some(0.0); tr.len()]);
        tr.position.iter_mut().for_each(|y| *y = 0.02);
        let w = require(&tr, 0.5).expect("warnings only");
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].contains("column 'throttle_u' is 0 throughout"),
            "{w:?}"
        );
        assert!(
            w[1].contains("column 'position_m' is constant (0.02 m in all 2001 samples)"),
            "{w:?}"
        );
    }
}
