//! `pneuhyd check`: traces recorded on the rig running a designed law against what the
//! design predicted (the loop an engineer closes on the shop floor).
//!
//! Per trace: the **stop error** (the mean position over the last [`REST_WINDOW`] of the
//! trace, minus `y_op`: the load is locked there, and averaging takes the sensor noise
//! out), the **settle time** and the **overshoot**, both on the position smoothed by a
//! centred moving mean of [`SMOOTH`] samples (so a 5 µm sensor noise does not cross a
//! 50 µm band edge by chance), and whether the stop lies in the band `±tol`. The
//! prediction comes from the `[design]` table that `pneuhyd design` writes into
//! DESIGN.toml; the design's own figures are on the delayed sensor reading too, so a
//! sensor delay shifts both alike.
//!
//! The table is checked as `design` checks its flags (a hand-edited or damaged file must
//! not be compared against): `tol > 0`, `y_op ± tol` within the stroke (the reference
//! rig's: `check` takes no rig), a `valve` of 1 or −1 that agrees with `[run]`'s valve
//! and with the direction from `[run]`'s `y0` to `y_op`, a non-negative overshoot and
//! settle time.

use crate::error::InputError;
use crate::trace::Trace;
use std::path::Path;

/// Length of the final rest window the stop position is averaged over, s.
pub const REST_WINDOW: f64 = 0.05;
/// Samples of the centred moving mean for the settle time and the overshoot.
pub const SMOOTH: usize = 9;

/// What DESIGN.toml's `[design]` table says.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Prediction {
    /// Target position, m.
    pub y_op: f64,
    /// Half width of the band, m.
    pub tol: f64,
    /// Direction of motion (`1` up, `-1` down).
    pub valve: i8,
    /// Predicted final error on the nominal rig, m.
    pub final_error: f64,
    /// Predicted settle time on the nominal rig, s.
    pub settle_time: Option<f64>,
    /// Predicted overshoot on the nominal rig, m.
    pub overshoot: f64,
    /// Worst final error over the design's scenarios, m.
    pub worst_final_error: f64,
    /// With `design --hold`: the hold asked for, and what the design predicted of it.
    pub hold: Option<HoldPrediction>,
}

/// The `[design]` table's hold keys (`design --hold`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HoldPrediction {
    /// The hold asked for after the lock, s.
    pub hold: f64,
    /// Predicted lock instant on the nominal rig, s (used when a trace has no throttle
    /// column to find its own).
    pub lock_time: f64,
    /// Predicted error at the lock, m.
    pub lock_error: f64,
    /// Predicted error `hold` after the lock, m.
    pub end_error: f64,
    /// Derived creep rate of the nominal rig, m/s.
    pub creep_rate: f64,
}

impl Prediction {
    /// Reads the `[design]` table of a DESIGN.toml (see [`super::report::design_toml`]).
    pub fn from_file(path: &Path) -> Result<Prediction, InputError> {
        let text = crate::input_file::read_input(path, "design file")?;
        Prediction::from_toml_str(&text).map_err(|e| e.in_file(path))
    }

    /// Parses the `[design]` table.
    pub fn from_toml_str(text: &str) -> Result<Prediction, InputError> {
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            InputError::new(format!(
                "malformed TOML: {}",
                crate::params::one_line(&e.to_string())
            ))
        })?;
        let t = match doc.get("design") {
            Some(toml::Value::Table(t)) => t,
            _ => {
                return Err(InputError::new(
                    "no [design] table: this is not a DESIGN.toml written by `pneuhyd design` (make one with `pneuhyd design ... --out DESIGN.toml`)",
                ))
            }
        };
        let num = |k: &str| -> Result<Option<f64>, InputError> {
            match t.get(k) {
                None => Ok(None),
                Some(toml::Value::Float(f)) if f.is_finite() => Ok(Some(*f)),
                Some(toml::Value::Integer(i)) => Ok(Some(*i as f64)),
                Some(v) => Err(InputError::new(format!(
                    "design: '{k}' must be a finite number, found {v}"
                ))),
            }
        };
        let req =
            |k: &str| num(k)?.ok_or_else(|| InputError::new(format!("design: missing key '{k}'")));
        let tol = req("tol")?;
        if tol <= 0.0 {
            return Err(InputError::new(format!("design: tol = {tol} must be > 0")));
        }
        let valve = req("valve")?;
        if valve != 1.0 && valve != -1.0 {
            return Err(InputError::new(format!(
                "design: valve = {valve} must be 1 or -1"
            )));
        }
        let p = Prediction {
            y_op: req("y_op")?,
            tol,
            valve: valve as i8,
            final_error: req("final_error_m")?,
            settle_time: num("settle_time_s")?,
            overshoot: num("overshoot_m")?.unwrap_or(0.0),
            worst_final_error: num("worst_final_error_m")?.unwrap_or(f64::NAN),
            hold: match num("hold_s")? {
                None => None,
                Some(h) if h > 0.0 => Some(HoldPrediction {
                    hold: h,
                    lock_time: req("lock_time_s")?,
                    lock_error: req("lock_error_m")?,
                    end_error: req("hold_end_error_m")?,
                    creep_rate: req("creep_rate_m_s")?,
                }),
                Some(h) => {
                    return Err(InputError::new(format!("design: hold_s = {h} must be > 0"))
                        .with_key("hold_s"))
                }
            },
        };
        p.consistent(doc.get("run"))?;
        Ok(p)
    }

    /// The checks `design` makes of its flags, on the table (see the module docs), and
    /// its agreement with the `[run]` table the design wrote next to it.
    fn consistent(&self, run: Option<&toml::Value>) -> Result<(), InputError> {
        let stroke = crate::params::Rig::reference().stroke;
        if !(self.y_op - self.tol >= 0.0 && self.y_op + self.tol <= stroke) {
            return Err(InputError::new(format!(
                "design: y_op ± tol = {} ± {} m lies outside the stroke [0, {stroke}] m of the \
                 reference rig; `pneuhyd design` writes no such target",
                self.y_op, self.tol
            ))
            .with_key("y_op"));
        }
        for (key, v) in [
            ("overshoot_m", Some(self.overshoot)),
            ("settle_time_s", self.settle_time),
        ] {
            if let Some(v) = v.filter(|v| *v < 0.0) {
                return Err(
                    InputError::new(format!("design: {key} = {v} must be >= 0")).with_key(key)
                );
            }
        }
        let Some(run) = run.and_then(toml::Value::as_table) else {
            return Ok(());
        };
        if let Some(v) = run.get("valve") {
            let same = v.as_integer() == Some(i64::from(self.valve))
                || v.as_float() == Some(f64::from(self.valve));
            if !same {
                return Err(InputError::new(format!(
                    "design: valve = {} contradicts [run] valve = {v}; `pneuhyd design` writes \
                     the same valve into both",
                    self.valve
                ))
                .with_key("valve"));
            }
        }
        let y0 = run
            .get("y0")
            .and_then(|v| v.as_float().or(v.as_integer().map(|i| i as f64)));
        if let Some(y0) = y0 {
            if f64::from(self.valve) * (self.y_op - y0) < 0.0 {
                return Err(InputError::new(format!(
                    "design: valve = {} moves the load {} but y_op = {} m lies {} [run] y0 = \
                     {y0} m",
                    self.valve,
                    if self.valve > 0 { "up" } else { "down" },
                    self.y_op,
                    if self.valve > 0 { "below" } else { "above" },
                ))
                .with_key("valve"));
            }
        }
        Ok(())
    }
}

/// What one recorded trace achieved.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Achieved {
    /// The trace's source.
    pub source: String,
    /// Mean position of the final rest window minus `y_op`, m.
    pub stop_error: f64,
    /// Standard deviation of the position in that window, m (the sensor noise, if the
    /// load is at rest).
    pub rest_noise: f64,
    /// Settle time of the smoothed position (band `±tol`), s; `None`: it ends outside.
    pub settle_time: Option<f64>,
    /// Largest excursion of the smoothed position beyond `y_op`, m.
    pub overshoot: f64,
    /// Whether the stop lies within `±tol`.
    pub within: bool,
    /// With a hold in the design: how the trace held the band after its lock.
    pub hold: Option<HoldAchieved>,
}

/// How a recorded trace held the band after its lock (a design with `--hold`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HoldAchieved {
    /// The lock: the first sample after which the trace's throttle stays at 0, or the
    /// design's predicted lock instant when the trace has no throttle column, s.
    pub lock_time: f64,
    /// Smoothed position error at the lock, m.
    pub lock_error: f64,
    /// Time from the lock until the smoothed position first leaves `±tol`, s; without an
    /// exit, the trace's span after the lock (then `to_end` is set).
    pub held: f64,
    /// Whether the load was still in the band at the end of the trace.
    pub to_end: bool,
    /// The creep rate the trace shows: the least-squares slope of the position from
    /// 0.1 s after the lock to the end, m/s.
    pub creep: f64,
    /// Whether the trace shows the hold asked for: in the band from the lock to `hold`
    /// after it.
    pub holds: bool,
}

/// The centred moving mean of `SMOOTH` samples (shorter at the ends).
fn smooth(y: &[f64]) -> Vec<f64> {
    let h = SMOOTH / 2;
    (0..y.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(h), (i + h + 1).min(y.len()));
            y[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

/// Measures one trace against the prediction's target.
pub fn achieved(trace: &Trace, p: &Prediction) -> Result<Achieved, InputError> {
    let (t, y) = (&trace.time, &trace.position);
    let n = t.len().min(y.len());
    if n < 2 {
        return Err(InputError::new(format!(
            "{}: a trace needs at least 2 samples to check a stop",
            trace.source
        )));
    }
    let t_end = t[n - 1];
    let from = t_end - REST_WINDOW;
    let rest: Vec<f64> = (0..n).filter(|&k| t[k] >= from).map(|k| y[k]).collect();
    let mean = rest.iter().sum::<f64>() / rest.len() as f64;
    let var = rest.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / rest.len() as f64;
    let ys = smooth(&y[..n]);
    let out = |v: f64| (v - p.y_op).abs() > p.tol;
    let settle_time = if out(ys[n - 1]) {
        None
    } else {
        Some(match (0..n).rev().find(|&k| out(ys[k])) {
            Some(k) => t[k + 1],
            None => t[0],
        })
    };
    let dir = if p.valve >= 0 { 1.0 } else { -1.0 };
    let overshoot = ys.iter().map(|v| dir * (v - p.y_op)).fold(0.0, f64::max);
    let stop_error = mean - p.y_op;
    let hold = p.hold.map(|h| hold_achieved(trace, &t[..n], &ys, p, &h));
    Ok(Achieved {
        source: trace.source.clone(),
        stop_error,
        rest_noise: var.sqrt(),
        settle_time,
        overshoot,
        // With a hold, the trace runs to horizon + hold, past what the design promises
        // (±tol from the lock to hold after it, and at the horizon): the stop is judged at
        // the lock and over the hold instead of at the trace's end.
        within: match hold {
            Some(h) => h.lock_error.abs() <= p.tol && (h.holds || h.to_end),
            None => stop_error.abs() <= p.tol,
        },
        hold,
    })
}

/// The hold of a trace after its lock (see [`HoldAchieved`]); `ys` is the smoothed
/// position.
fn hold_achieved(
    trace: &Trace,
    t: &[f64],
    ys: &[f64],
    p: &Prediction,
    h: &HoldPrediction,
) -> HoldAchieved {
    let n = t.len();
    // The lock: after the last sample with the throttle open, if the trace records it.
    let lock_time = trace
        .throttle
        .as_ref()
        .and_then(|u| {
            let last_open = (0..n.min(u.len()))
                .rev()
                .find(|&k| u[k].is_some_and(|v| v > 0.0))?;
            Some(t[(last_open + 1).min(n - 1)])
        })
        .unwrap_or(h.lock_time);
    let k0 = t.partition_point(|&s| s < lock_time).min(n - 1);
    let out = |v: f64| (v - p.y_op).abs() > p.tol;
    let exit = (k0..n).find(|&k| out(ys[k]));
    let (held, to_end) = match exit {
        Some(k) => (t[k] - lock_time, false),
        None => (t[n - 1] - lock_time, true),
    };
    // Least-squares slope from 0.1 s after the lock.
    let from = lock_time + crate::design::target::LOCK_MARGIN;
    let pts: Vec<(f64, f64)> = (0..n)
        .filter(|&k| t[k] >= from)
        .map(|k| (t[k], trace.position[k]))
        .collect();
    let creep = if pts.len() >= 2 {
        let m = pts.len() as f64;
        let (st, sy) = pts.iter().fold((0.0, 0.0), |a, q| (a.0 + q.0, a.1 + q.1));
        let (mt, my) = (st / m, sy / m);
        let (num, den) = pts.iter().fold((0.0, 0.0), |a, q| {
            (a.0 + (q.0 - mt) * (q.1 - my), a.1 + (q.0 - mt).powi(2))
        });
        if den > 0.0 {
            num / den
        } else {
            0.0
        }
    } else {
        0.0
    };
    HoldAchieved {
        lock_time,
        lock_error: ys[k0] - p.y_op,
        held,
        to_end,
        creep,
        holds: !out(ys[k0]) && held + 1e-9 >= h.hold,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pred() -> Prediction {
        Prediction::from_toml_str(
            "[law]\nkind = \"speed\"\n[design]\ny_op = 0.1\ntol = 5e-5\nvalve = 1\nfinal_error_m = 1e-6\nsettle_time_s = 0.5\n",
        )
        .unwrap()
    }

    fn trace(f: impl Fn(f64) -> f64) -> Trace {
        let mut tr = Trace::new("t.csv", vec![], vec![]);
        tr.time = (0..=1000).map(|k| k as f64 * 1e-3).collect();
        tr.position = tr.time.iter().map(|&t| f(t)).collect();
        tr
    }

    #[test]
    fn a_ramp_into_the_band_settles_at_its_entry_and_stops_where_it_rests() {
        // A creep of 20 mm/s up to 0.1 + 20 µm (at t = 0.501): enters the band at 0.4975 s.
        let tr = trace(|t| (0.09 + 0.02 * t).min(0.1 + 2e-5));
        let a = achieved(&tr, &pred()).unwrap();
        assert!((a.stop_error - 2e-5).abs() < 1e-12, "{a:?}");
        assert!(a.within && a.rest_noise < 1e-12);
        let ts = a.settle_time.unwrap();
        assert!((ts - 0.4975).abs() < 1e-3, "{ts}");
        assert!((a.overshoot - 2e-5).abs() < 1e-9);
        let far = achieved(&trace(|t| (0.09 + 0.02 * t).min(0.1 + 8e-5)), &pred()).unwrap();
        assert!(!far.within && far.settle_time.is_none());
    }

    #[test]
    fn a_file_without_a_design_table_is_named() {
        let e = Prediction::from_toml_str("[law]\nkind = \"speed\"\n").unwrap_err();
        assert!(e.to_string().contains("[design]"));
        let e =
            Prediction::from_toml_str("[design]\ny_op = 0.1\ntol = -1\nvalve = 1\n").unwrap_err();
        assert!(e.to_string().contains("tol"));
    }

    /// What `design` would refuse as flags is refused in the table too.
    #[test]
    fn a_design_table_no_design_writes_is_refused_with_its_key() {
        let table = |design: &str, run: &str| {
            format!(
                "[run]\ny0 = 0.02\n{run}\n[design]\nfinal_error_m = 1e-6\nvalve = 1\n{design}\n"
            )
        };
        let ok = table("y_op = 0.1\ntol = 5e-5\novershoot_m = 1e-5", "valve = 1");
        assert!(Prediction::from_toml_str(&ok).is_ok());
        for (design, run, key, why) in [
            ("y_op = 0.1\ntol = 1e308", "", "y_op", "outside the stroke"),
            ("y_op = 10.0\ntol = 5e-5", "", "y_op", "outside the stroke"),
            (
                "y_op = 0.1\ntol = 5e-5",
                "valve = -1",
                "valve",
                "contradicts [run] valve = -1",
            ),
            (
                "y_op = 0.01\ntol = 5e-5",
                "",
                "valve",
                "lies below [run] y0 = 0.02 m",
            ),
            (
                "y_op = 0.1\ntol = 5e-5\novershoot_m = -1e-3",
                "",
                "overshoot_m",
                "must be >= 0",
            ),
            (
                "y_op = 0.1\ntol = 5e-5\nsettle_time_s = -1.0",
                "",
                "settle_time_s",
                ">= 0",
            ),
        ] {
            let e = Prediction::from_toml_str(&table(design, run)).unwrap_err();
            assert_eq!(e.key(), Some(key), "{design}: {e}");
            assert!(e.to_string().contains(why), "{design}: {e}");
        }
    }
}
