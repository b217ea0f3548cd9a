//! Experiment files: a `[law]` table and a `[run]` table, plus the profile
//! CSV a `profile` law points to. Every error names the file, the table and the key.

use crate::error::InputError;
use crate::error::SimError;
use crate::law::{Law, Positioning, SeqStep, StopTrigger, Trigger};
use crate::params::{one_line, suggest, Rig};
use crate::simulate::{sample_times, simulate, Chambers, SimOptions, SimResult, Start};
use std::path::{Path, PathBuf};

/// The `[run]` table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Run {
    /// Initial position, m.
    pub y0: f64,
    /// Directional valve, `1` or `-1`.
    pub valve: i8,
    /// End time, s.
    pub t_end: f64,
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// How the pneumatic chambers stand at the start (`chambers`, default `settled`).
    pub chambers: Chambers,
}

impl Run {
    /// The start of the run.
    pub fn start(&self) -> Start {
        Start::new(self.y0, self.valve).with_chambers(self.chambers)
    }

    /// The output sample times.
    pub fn times(&self) -> Vec<f64> {
        sample_times(self.t_end, self.rate_hz)
    }

    /// Checks the run against the rig (the start must lie on the stroke).
    pub fn validate(&self, rig: &Rig) -> Result<(), InputError> {
        if !(self.y0 >= 0.0 && self.y0 <= rig.stroke) {
            return Err(InputError::at_key(
                "y0",
                format!(
                    "run: 'y0' = {} lies outside the stroke [0, {}]",
                    self.y0, rig.stroke
                ),
            ));
        }
        if !(self.t_end > 0.0 && self.t_end.is_finite()) {
            return Err(InputError::at_key(
                "t_end",
                format!("run: 't_end' = {} must be > 0", self.t_end),
            ));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz.is_finite()) {
            return Err(InputError::at_key(
                "rate_hz",
                format!("run: 'rate_hz' = {} must be > 0", self.rate_hz),
            ));
        }
        crate::limits::samples("run", self.t_end, self.rate_hz)?;
        Ok(())
    }
}

/// A parsed experiment.
#[derive(Debug, Clone, PartialEq)]
pub struct Experiment {
    /// The throttle law.
    pub law: Law,
    /// The run.
    pub run: Run,
    /// The profile file, for a `profile` law.
    pub profile_path: Option<PathBuf>,
}

/// Reads a TOML table of numbers with known keys.
struct Keys<'a> {
    table: &'a toml::Table,
    what: String,
}

impl<'a> Keys<'a> {
    fn new(
        table: &'a toml::Table,
        what: impl Into<String>,
        allowed: &[&str],
    ) -> Result<Self, InputError> {
        let what = what.into();
        for k in table.keys() {
            if !allowed.contains(&k.as_str()) {
                return Err(InputError::at_key(
                    k.as_str(),
                    format!(
                        "{what}: unknown key '{k}'{}",
                        suggest(k, allowed.iter().copied())
                    ),
                ));
            }
        }
        Ok(Keys { table, what })
    }

    fn opt(&self, key: &str) -> Result<Option<f64>, InputError> {
        match self.table.get(key) {
            None => Ok(None),
            Some(toml::Value::Float(f)) => Ok(Some(*f)),
            Some(toml::Value::Integer(i)) => Ok(Some(*i as f64)),
            Some(v) => Err(InputError::at_key(
                key,
                format!(
                    "{}: '{key}' must be a number, found {}",
                    self.what,
                    v.type_str()
                ),
            )),
        }
    }

    fn req(&self, key: &str) -> Result<f64, InputError> {
        self.opt(key)?
            .ok_or_else(|| InputError::at_key(key, format!("{}: missing key '{key}'", self.what)))
    }
}

impl Experiment {
    /// Reads an experiment file; a profile path is resolved relative to it.
    pub fn from_file(path: &Path) -> Result<Experiment, InputError> {
        let text = crate::input_file::read_input(path, "experiment file")?;
        let base = path.parent().unwrap_or(Path::new("."));
        Experiment::from_str_in(&text, base).map_err(|e| e.in_file(path))
    }

    /// Parses an experiment from TOML text; `base` is the folder profile paths are
    /// relative to.
    pub fn from_str_in(text: &str, base: &Path) -> Result<Experiment, InputError> {
        let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            InputError::new(format!("malformed TOML: {}", one_line(&e.to_string())))
        })?;
        for k in doc.keys() {
            // `[design]`: what `pneuhyd design` predicted, read by `pneuhyd check`.
            if k != "law" && k != "run" && k != "design" {
                return Err(InputError::at_key(
                    k.as_str(),
                    format!(
                        "unknown table '{k}'{} (an experiment has [law] and [run])",
                        suggest(k, ["law", "run"].into_iter())
                    ),
                ));
            }
        }
        let law_t = match doc.get("law") {
            Some(toml::Value::Table(t)) => t,
            _ => return Err(InputError::at_key("law", "missing [law] table")),
        };
        let run_t = match doc.get("run") {
            Some(toml::Value::Table(t)) => t,
            _ => return Err(InputError::at_key("run", "missing [run] table")),
        };
        let kind = match law_t.get("kind") {
            Some(toml::Value::String(s)) => s.as_str(),
            Some(_) => return Err(InputError::at_key("kind", "law: 'kind' must be a string")),
            None => {
                return Err(InputError::at_key(
                    "kind",
                    "law: missing key 'kind' (speed, positioning, profile or sequence)",
                ))
            }
        };
        let mut profile_path = None;
        let law = match kind {
            "speed" => {
                let k = Keys::new(law_t, "law", &["kind", "u_p", "t_a"])?;
                Law::Speed {
                    u_p: k.req("u_p")?,
                    t_a: k.req("t_a")?,
                }
            }
            "positioning" => {
                let k = Keys::new(
                    law_t,
                    "law",
                    &[
                        "kind", "u_p", "t_a", "t_r", "u_f", "t_f", "y_op", "tol", "t_c",
                    ],
                )?;
                Law::Positioning(Positioning {
                    u_p: k.req("u_p")?,
                    t_a: k.req("t_a")?,
                    t_r: k.req("t_r")?,
                    u_f: k.req("u_f")?,
                    t_f: k.req("t_f")?,
                    y_op: k.req("y_op")?,
                    tol: k.req("tol")?,
                    t_c: k.opt("t_c")?.unwrap_or(0.0),
                })
            }
            "profile" => {
                let k = Keys::new(
                    law_t,
                    "law",
                    &["kind", "profile", "y_trigger", "y_op", "tol", "t_c"],
                )?;
                let file = match law_t.get("profile") {
                    Some(toml::Value::String(s)) => base.join(s),
                    _ => {
                        return Err(InputError::at_key(
                            "profile",
                            "law: a profile law needs profile = \"FILE.csv\"",
                        ))
                    }
                };
                let prof = read_profile(&file)?;
                let meta = |key: &str| prof.meta_f(key, &file.display().to_string());
                let stop = stop_from(
                    k.opt("y_trigger")?.or(meta("y_trigger")?),
                    k.opt("y_op")?.or(meta("y_op")?),
                    k.opt("tol")?.or(meta("tol")?),
                    k.opt("t_c")?.or(meta("t_c")?),
                    run_valve(run_t)?,
                )?;
                profile_path = Some(file);
                Law::Profile {
                    knots: prof.knots,
                    stop,
                }
            }
            "sequence" => {
                Keys::new(law_t, "law", &["kind", "step", "t_c"])?;
                let t_c = Keys::new(law_t, "law", &["kind", "step", "t_c"])?.opt("t_c")?;
                let steps = match law_t.get("step") {
                    Some(toml::Value::Array(a)) => a,
                    _ => {
                        return Err(InputError::at_key(
                            "step",
                            "law: a sequence needs [[law.step]] tables",
                        ))
                    }
                };
                let mut out = vec![];
                for (i, s) in steps.iter().enumerate() {
                    let what = format!("law.step {}", i + 1);
                    let toml::Value::Table(t) = s else {
                        return Err(InputError::at_key(
                            "step",
                            format!("{what}: must be a table"),
                        ));
                    };
                    let k = Keys::new(t, what.clone(), &["at_t", "at_y", "u", "ramp"])?;
                    let trigger = match (k.opt("at_t")?, k.opt("at_y")?) {
                        (Some(t), None) => Trigger::AtTime(t),
                        (None, Some(y)) => Trigger::AtPosition(y),
                        _ => {
                            return Err(InputError::new(format!(
                                "{what}: give exactly one of 'at_t' and 'at_y'"
                            )))
                        }
                    };
                    out.push(SeqStep {
                        trigger,
                        u: k.req("u")?,
                        ramp: k.opt("ramp")?.unwrap_or(0.0),
                    });
                }
                Law::Sequence { steps: out, t_c }
            }
            other => {
                return Err(InputError::at_key(
                    "kind",
                    format!(
                        "law: unknown kind '{other}'{} (speed, positioning, profile or sequence)",
                        suggest(
                            other,
                            ["speed", "positioning", "profile", "sequence"].into_iter()
                        )
                    ),
                ))
            }
        };
        law.validate()?;
        let k = Keys::new(
            run_t,
            "run",
            &["y0", "valve", "t_end", "rate_hz", "chambers"],
        )?;
        let run = Run {
            y0: k.req("y0")?,
            valve: run_valve(run_t)?,
            t_end: k.req("t_end")?,
            rate_hz: k.opt("rate_hz")?.unwrap_or(1000.0),
            chambers: run_chambers(run_t)?,
        };
        Ok(Experiment {
            law,
            run,
            profile_path,
        })
    }

    /// Runs the experiment on `rig` as the rig would: its law from its start, sampled at
    /// its rate up to `t_end`.
    pub fn simulate(&self, rig: &Rig, opts: &SimOptions) -> Result<SimResult, SimError> {
        simulate(rig, &self.law, self.run.start(), &self.run.times(), opts)
    }

    /// Checks the experiment against a rig.
    pub fn validate(&self, rig: &Rig) -> Result<(), InputError> {
        self.run.validate(rig)
    }

    /// The experiment as TOML text (what `design` writes).
    pub fn to_toml(&self) -> String {
        let mut s = format!("[law]\nkind = \"{}\"\n", self.law.kind());
        if let Law::Profile { .. } = &self.law {
            let p = self
                .profile_path
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default();
            s += &format!("profile = {p:?}\n");
        }
        for (k, v) in self.law.params() {
            s += &format!("{k} = {v:?}\n");
        }
        if let Law::Sequence { steps, .. } = &self.law {
            for st in steps {
                s += "\n[[law.step]]\n";
                for (k, v) in st.params() {
                    s += &format!("{k} = {v:?}\n");
                }
            }
        }
        s += &format!(
            "\n[run]\ny0 = {:?}\nvalve = {}\nt_end = {:?}\nrate_hz = {:?}\n",
            self.run.y0, self.run.valve, self.run.t_end, self.run.rate_hz
        );
        if self.run.chambers != Chambers::Settled {
            s += &format!("chambers = \"{}\"\n", self.run.chambers.name());
        }
        s
    }
}

fn run_chambers(run_t: &toml::Table) -> Result<Chambers, InputError> {
    let names = || Chambers::ALL.map(Chambers::name).join(", ");
    match run_t.get("chambers") {
        None => Ok(Chambers::Settled),
        Some(toml::Value::String(s)) => Chambers::from_name(s).ok_or_else(|| {
            InputError::at_key(
                "chambers",
                format!(
                    "run: 'chambers' = \"{}\" is not a start of the chambers{} ({})",
                    one_line(s),
                    suggest(s, Chambers::ALL.into_iter().map(Chambers::name)),
                    names()
                ),
            )
        }),
        Some(v) => Err(InputError::at_key(
            "chambers",
            format!("run: 'chambers' = {v} must be a string ({})", names()),
        )),
    }
}

fn run_valve(run_t: &toml::Table) -> Result<i8, InputError> {
    match run_t.get("valve") {
        None => Ok(1),
        Some(toml::Value::Integer(1)) => Ok(1),
        Some(toml::Value::Integer(-1)) => Ok(-1),
        Some(v) => Err(InputError::at_key(
            "valve",
            format!("run: 'valve' = {v} must be 1 (extend) or -1 (retract)"),
        )),
    }
}

fn stop_from(
    y_trigger: Option<f64>,
    y_op: Option<f64>,
    tol: Option<f64>,
    t_c: Option<f64>,
    valve: i8,
) -> Result<Option<StopTrigger>, InputError> {
    let t_c = t_c.unwrap_or(0.0);
    match (y_trigger, y_op, tol) {
        (None, None, None) => Ok(None),
        (Some(y), None, None) => Ok(Some(StopTrigger { level: y, t_c })),
        (None, Some(y_op), Some(tol)) => Ok(Some(StopTrigger { level: y_op - f64::from(valve) * tol, t_c })),
        _ => Err(InputError::new(
            "law: a profile's stop takes either 'y_trigger' (with 't_c') or 'y_op' and 'tol' (with 't_c')",
        )),
    }
}

/// A profile file's knots and metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// Knots `(time_s, throttle_u)`.
    pub knots: Vec<(f64, f64)>,
    /// `# key = value` lines.
    pub meta: Vec<(String, String)>,
    /// The 1-based line of each entry of `meta`, for messages.
    pub meta_lines: Vec<usize>,
}

impl Profile {
    /// The number under metadata `key`, if the file gives it. A value that is not a
    /// finite number is an error naming its line: a typo (`0.13O`) must not silently
    /// drop the stop trigger it was meant to set.
    /// `source` names the file in the message.
    fn meta_f(&self, key: &str, source: &str) -> Result<Option<f64>, InputError> {
        let Some(i) = self.meta.iter().position(|(k, _)| k == key) else {
            return Ok(None);
        };
        let v = &self.meta[i].1;
        match v.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(Some(x)),
            _ => Err(InputError::at_line(
                source,
                self.meta_lines[i],
                format!("metadata '{key}' = '{}' is not a number", one_line(v)),
            )
            .with_key(key)),
        }
    }
}

/// Reads a profile CSV: optional `# key = value` lines, a header with `time_s` (or
/// `time_ms`) and `throttle_u`, then knots. Errors name file, line and column.
pub fn read_profile(path: &Path) -> Result<Profile, InputError> {
    let text = crate::input_file::read_input(path, "profile file")?;
    parse_profile(&text, &path.display().to_string())
}

/// Parses profile text, see [`read_profile`]; `source` names it in messages.
pub fn parse_profile(text: &str, source: &str) -> Result<Profile, InputError> {
    let mut meta = vec![];
    let mut meta_lines = vec![];
    let mut lines = text.lines().enumerate().peekable();
    let err = |line: usize, msg: String| InputError::at_line(source, line, msg);
    // An error at field `index` (from 0) of a line; the key is the column's name.
    let err_at = |line: usize, index: usize, name: &str, msg: String| {
        err(line, msg).with_column(index + 1).with_key(name)
    };
    while let Some(&(no, l)) = lines.peek() {
        let l = l.trim();
        if let Some(rest) = l.strip_prefix('#') {
            if let Some((k, v)) = rest.split_once('=') {
                meta.push((k.trim().to_string(), v.trim().to_string()));
                meta_lines.push(no + 1);
            }
            lines.next();
        } else if l.is_empty() {
            lines.next();
        } else {
            break;
        }
    }
    let Some((hl, header)) = lines.next() else {
        return Err(InputError::for_file(
            source,
            "no header row (expected time_s,throttle_u)",
        ));
    };
    let cols: Vec<&str> = header
        .trim_start_matches('\u{feff}')
        .split(',')
        .map(|c| c.trim())
        .collect();
    let (ti, scale) = if let Some(i) = cols.iter().position(|c| *c == "time_s") {
        (i, 1.0)
    } else if let Some(i) = cols.iter().position(|c| *c == "time_ms") {
        (i, 1e-3)
    } else {
        return Err(err(hl + 1, "missing column 'time_s' (or 'time_ms')".into()).with_key("time_s"));
    };
    let ui = cols
        .iter()
        .position(|c| *c == "throttle_u")
        .ok_or_else(|| err(hl + 1, "missing column 'throttle_u'".into()).with_key("throttle_u"))?;
    let mut knots = vec![];
    for (i, l) in lines {
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(|c| c.trim()).collect();
        let get = |idx: usize, name: &str| -> Result<f64, InputError> {
            let s = f.get(idx).copied().unwrap_or("");
            let v: f64 = s.parse().map_err(|_| {
                err_at(
                    i + 1,
                    idx,
                    name,
                    format!("column '{name}': '{s}' is not a number"),
                )
            })?;
            if !v.is_finite() {
                return Err(err_at(
                    i + 1,
                    idx,
                    name,
                    format!("column '{name}': '{s}' is not finite"),
                ));
            }
            Ok(v)
        };
        let t = get(ti, cols[ti])? * scale;
        let u = get(ui, "throttle_u")?;
        if !(0.0..=1.0).contains(&u) {
            return Err(err_at(
                i + 1,
                ui,
                "throttle_u",
                format!("column 'throttle_u': {u} is outside [0, 1]"),
            ));
        }
        if let Some(&(tp, _)) = knots.last() {
            if t < tp {
                return Err(err_at(
                    i + 1,
                    ti,
                    cols[ti],
                    format!(
                        "column '{}': time {t} goes backwards (previous {tp})",
                        cols[ti]
                    ),
                ));
            }
        }
        knots.push((t, u));
    }
    if knots.is_empty() {
        return Err(InputError::for_file(source, "the profile has no knots"));
    }
    Ok(Profile {
        knots,
        meta,
        meta_lines,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const S2: &str = "[law]\nkind = \"positioning\"\nu_p = 0.75\nt_a = 0.1\nt_r = 1.0\nu_f = 0.1\nt_f = 1.2\ny_op = 0.13\ntol = 5e-5\nt_c = 0.03\n[run]\ny0 = 0.02\nt_end = 3\n";

    #[test]
    fn parses_positioning_and_round_trips() {
        let e = Experiment::from_str_in(S2, Path::new(".")).unwrap();
        assert_eq!(e.run.valve, 1);
        assert_eq!(e.run.rate_hz, 1000.0);
        let back = Experiment::from_str_in(&e.to_toml(), Path::new(".")).unwrap();
        assert_eq!(back, e);
    }

    #[test]
    fn sequence_round_trips() {
        let text = "[law]\nkind = \"sequence\"\n[[law.step]]\nat_t = 0\nu = 1\nramp = 0.05\n[[law.step]]\nat_y = 0.1\nu = 0\nramp = 0.03\n[run]\ny0 = 0.02\nt_end = 2\n";
        let e = Experiment::from_str_in(text, Path::new(".")).unwrap();
        assert_eq!(
            Experiment::from_str_in(&e.to_toml(), Path::new(".")).unwrap(),
            e
        );
    }

    #[test]
    fn chambers_parse_default_and_round_trip() {
        let e = Experiment::from_str_in(S2, Path::new(".")).unwrap();
        assert_eq!(e.run.chambers, Chambers::Settled);
        assert!(
            !e.to_toml().contains("chambers"),
            "the default is not written"
        );
        for c in Chambers::ALL {
            let text = S2.replace("[run]\n", &format!("[run]\nchambers = \"{}\"\n", c.name()));
            let e = Experiment::from_str_in(&text, Path::new(".")).unwrap();
            assert_eq!(e.run.chambers, c);
            assert_eq!(e.run.start().chambers, c);
            assert_eq!(
                Experiment::from_str_in(&e.to_toml(), Path::new(".")).unwrap(),
                e
            );
        }
        let bad = S2.replace("[run]\n", "[run]\nchambers = \"reversd\"\n");
        let m = Experiment::from_str_in(&bad, Path::new("."))
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("'chambers' = \"reversd\"") && m.contains("did you mean 'reversed'"),
            "{m}"
        );
        let bad = S2.replace("[run]\n", "[run]\nchambers = 1\n");
        let m = Experiment::from_str_in(&bad, Path::new("."))
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("must be a string (settled, reversed, exhausted)"),
            "{m}"
        );
    }

    #[test]
    fn errors_name_key() {
        let bad = S2.replace("t_r = 1.0", "t_rr = 1.0");
        let e = Experiment::from_str_in(&bad, Path::new(".")).unwrap_err();
        assert_eq!((e.file(), e.key()), (None, Some("t_rr")));
        let m = e.to_string();
        assert!(
            m.contains("unknown key 't_rr'") && m.contains("did you mean 't_r'"),
            "{m}"
        );
        let bad = S2.replace("kind = \"positioning\"", "kind = \"positoning\"");
        assert!(Experiment::from_str_in(&bad, Path::new("."))
            .unwrap_err()
            .to_string()
            .contains("did you mean 'positioning'"));
        let bad = S2.replace("u_p = 0.75", "u_p = 1.75");
        assert!(Experiment::from_str_in(&bad, Path::new("."))
            .unwrap_err()
            .to_string()
            .contains("[0, 1]"));
        let bad = S2.replace("y0 = 0.02", "y0 = \"a\"");
        assert_ne!(bad, S2);
        let e = Experiment::from_str_in(&bad, Path::new(".")).unwrap_err();
        assert_eq!(e.key(), Some("y0"), "{e}");
        assert_eq!(e.to_string(), "run: 'y0' must be a number, found string");
    }

    #[test]
    fn a_profile_error_keeps_its_place_inside_the_experiment_file() {
        let dir = tempfile::tempdir().unwrap();
        let prof = dir.path().join("prof.csv");
        std::fs::write(&prof, "# y_trigger = 0.13O\ntime_s,throttle_u\n0,0\n").unwrap();
        let exp = dir.path().join("e.toml");
        let text =
            "[law]\nkind = \"profile\"\nprofile = \"prof.csv\"\n\n[run]\ny0 = 0.02\nt_end = 0.5\n";
        std::fs::write(&exp, text).unwrap();
        let e = Experiment::from_file(&exp).unwrap_err();
        let prof_name = prof.display().to_string();
        assert_eq!(
            (e.file(), e.line(), e.key()),
            (Some(prof_name.as_str()), Some(1), Some("y_trigger"))
        );
        assert_eq!(e.context, vec![exp.display().to_string()]);
        assert_eq!(
            e.to_string(),
            format!(
                "{}: {prof_name}:1: metadata 'y_trigger' = '0.13O' is not a number",
                exp.display()
            )
        );
    }

    #[test]
    fn profile_errors_name_line_and_column() {
        let e = parse_profile(
            "# t_c = 0.03\ntime_s,throttle_u\n0,0\n0.5,0.5\n0.4,0.5\n",
            "p.csv",
        )
        .unwrap_err();
        assert_eq!(
            (e.file(), e.line(), e.column(), e.key()),
            (Some("p.csv"), Some(5), Some(1), Some("time_s"))
        );
        let m = e.to_string();
        assert!(
            m.starts_with("p.csv:5: column 'time_s'") && m.contains("backwards"),
            "{m}"
        );
        let e = parse_profile("time_s,throttle_u\n0,x\n", "p.csv").unwrap_err();
        assert_eq!(
            (e.line(), e.column(), e.key()),
            (Some(2), Some(2), Some("throttle_u"))
        );
        let m = e.to_string();
        assert!(m.starts_with("p.csv:2: column 'throttle_u'"), "{m}");
        let p = parse_profile(
            "# y_trigger = 0.1\ntime_ms,throttle_u\n0,0\n100,1\n",
            "p.csv",
        )
        .unwrap();
        assert_eq!(p.knots, vec![(0.0, 0.0), (0.1, 1.0)]);
        assert_eq!(p.meta_f("y_trigger", "p.csv"), Ok(Some(0.1)));
        // D3: a typo in a number is an error naming the line, not a dropped stop.
        let p = parse_profile("# y_trigger = 0.13O\ntime_s,throttle_u\n0,0\n", "p.csv").unwrap();
        let e = p.meta_f("y_trigger", "p.csv").unwrap_err();
        assert_eq!((e.line(), e.key()), (Some(1), Some("y_trigger")));
        assert_eq!(
            e.to_string(),
            "p.csv:1: metadata 'y_trigger' = '0.13O' is not a number"
        );
    }
}
