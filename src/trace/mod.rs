//! Trace files (docs/model.md): measured or simulated time series of the rig's channels.
//!
//! Measured traces are what the fitter identifies parameters from, and they come from
//! many data loggers, so the reader is forgiving about layout (any column order, comma,
//! semicolon or tab, CRLF, BOM, foreign column names through a [`ColumnMap`]) but strict
//! about content: a bad value is never guessed at, it is an [`InputError`] naming file,
//! line and column. Simulated traces are written in one fixed SI layout that reads back
//! bit for bit, so a simulation can be refitted without loss.
#![warn(missing_docs)]

mod dialect;
pub mod formats;
pub mod limits;
mod map;
pub mod overrides;
pub mod plausible;
mod read;
pub mod supply;
mod write;

#[cfg(test)]
mod tests;

pub use dialect::Dialect;
pub use formats::{read_trace, Format};
pub use map::{ColumnMap, MapEntry};
pub use read::parse_trace;
pub use write::write_atomic;

/// The metadata key (and column name) of a run's oil temperature (docs/effects.md, "Oil
/// temperature"). It is the trace's vocabulary, so it lives here; `crate::thermal` reads
/// it to set the rig at the run's temperature.
pub const OIL_TEMP_KEY: &str = "oil_temp_c";
pub use write::{format_trace, write_trace};

use crate::error::InputError;
use crate::model::Chambers;
use crate::params::Rig;

/// One signal of a trace. The fitter, the plots and the reader all address channels by
/// this enum so that the column names live in one place.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// Sample time, s (required).
    Time,
    /// Relative throttle opening `u` in `[0, 1]`: the input a fit replays.
    Throttle,
    /// Rod position `y`, m (required).
    Position,
    /// Rod velocity `v`, m/s.
    Velocity,
    /// Hydraulic chamber H1 pressure, Pa absolute.
    PH1,
    /// Hydraulic chamber H2 pressure, Pa absolute.
    PH2,
    /// Pneumatic chamber P1 pressure, Pa absolute.
    PP1,
    /// Pneumatic chamber P2 pressure, Pa absolute.
    PP2,
    /// Supply pressure at the valve, Pa absolute: an input a fit replays like the
    /// throttle (docs/effects.md, "Supply droop"), not a state it compares.
    Supply,
}

impl Channel {
    /// All channels in the fixed column order of a written trace, so that iteration
    /// order is the file order everywhere.
    pub const ALL: [Channel; 9] = [
        Channel::Time,
        Channel::Throttle,
        Channel::Position,
        Channel::Velocity,
        Channel::PH1,
        Channel::PH2,
        Channel::PP1,
        Channel::PP2,
        Channel::Supply,
    ];

    /// The channels a fit compares with the model, in file order: the position and every
    /// pressure. The velocity is left out: a logger usually derives it from the position,
    /// so it would count the same information twice. The fitter, the batch's checks,
    /// summary.csv, the report's tables and plots all take their channel lists from here.
    pub const FITTED: [Channel; 5] = [
        Channel::Position,
        Channel::PH1,
        Channel::PH2,
        Channel::PP1,
        Channel::PP2,
    ];

    /// The chamber pressure channels, in file order (the supply is an input, not a
    /// chamber: [`Channel::Supply`]).
    pub const PRESSURES: [Channel; 4] = [Channel::PH1, Channel::PH2, Channel::PP1, Channel::PP2];

    /// Whether a fit compares this channel with the model (see [`Channel::FITTED`]).
    pub fn is_fitted(self) -> bool {
        Channel::FITTED.contains(&self)
    }

    /// Whether this is a chamber pressure (absolute, Pa in SI).
    pub fn is_pressure(self) -> bool {
        Channel::PRESSURES.contains(&self)
    }

    /// Index of the model state this channel measures (`None` for time, throttle and
    /// supply, which are no state).
    pub fn state_index(self) -> Option<usize> {
        use crate::model::{PH1, PH2, PP1, PP2, V, Y};
        match self {
            Channel::Time | Channel::Throttle | Channel::Supply => None,
            Channel::Position => Some(Y),
            Channel::Velocity => Some(V),
            Channel::PH1 => Some(PH1),
            Channel::PH2 => Some(PH2),
            Channel::PP1 => Some(PP1),
            Channel::PP2 => Some(PP2),
        }
    }

    /// How a person reads residuals of this channel: (factor from SI, unit), µm for the
    /// position and kPa for pressures, whose errors are that small.
    pub fn display_unit(self) -> (f64, &'static str) {
        match self {
            Channel::Time => (1.0, "s"),
            Channel::Throttle => (1.0, "-"),
            Channel::Position => (1e6, "µm"),
            Channel::Velocity => (1e3, "mm/s"),
            Channel::PH1 | Channel::PH2 | Channel::PP1 | Channel::PP2 | Channel::Supply => {
                (1e-3, "kPa")
            }
        }
    }

    /// The symbol of the SI unit, as text shows it (`m`, `Pa`).
    pub fn si_symbol(self) -> &'static str {
        match self {
            Channel::Time => "s",
            Channel::Throttle => "-",
            Channel::Position => "m",
            Channel::Velocity => "m/s",
            Channel::PH1 | Channel::PH2 | Channel::PP1 | Channel::PP2 | Channel::Supply => "Pa",
        }
    }

    /// The summary.csv column of this channel's RMSE (`rmse_position_m`, `rmse_p_h1_pa`).
    pub fn rmse_column(self) -> String {
        format!("rmse_{}", self.si_column())
    }

    /// The channel's name as used in column names (before the unit suffix) and in
    /// `--map`, so messages and maps use the same words as the files.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Time => "time",
            Channel::Throttle => "throttle",
            Channel::Position => "position",
            Channel::Velocity => "velocity",
            Channel::PH1 => "p_h1",
            Channel::PH2 => "p_h2",
            Channel::PP1 => "p_p1",
            Channel::PP2 => "p_p2",
            Channel::Supply => "p_s",
        }
    }

    /// The channel named `name` (ASCII case-insensitive), for parsing maps and options.
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(name))
    }

    /// Units a file may give this channel in; the first is the SI unit the writer uses.
    pub fn units(self) -> &'static [Unit] {
        match self {
            Channel::Time => &[Unit::S, Unit::Ms],
            Channel::Throttle => &[Unit::U],
            Channel::Position => &[Unit::M, Unit::Mm],
            Channel::Velocity => &[Unit::MPerS],
            Channel::PH1 | Channel::PH2 | Channel::PP1 | Channel::PP2 | Channel::Supply => {
                &[Unit::Pa, Unit::Bar, Unit::Barg]
            }
        }
    }

    /// The SI unit the trace holds values in (and the writer writes).
    pub fn si_unit(self) -> Unit {
        self.units()[0]
    }

    /// The column name `NAME_UNIT` for this channel in `unit`.
    pub fn column(self, unit: Unit) -> String {
        format!("{}_{}", self.name(), unit.suffix())
    }

    /// The SI column name the writer uses (`time_s`, `p_h1_pa`, ...).
    pub fn si_column(self) -> String {
        self.column(self.si_unit())
    }

    /// Whether every measured trace must carry this channel (time and position).
    pub fn is_required(self) -> bool {
        matches!(self, Channel::Time | Channel::Position)
    }

    /// `"time_s or time_ms"`: the column names a message can suggest for this channel.
    pub fn allowed_columns(self) -> String {
        let names: Vec<String> = self.units().iter().map(|u| self.column(*u)).collect();
        join_or(&names)
    }

    /// `"s or ms"`: the unit suffixes a message can suggest for this channel.
    pub fn allowed_units(self) -> String {
        let names: Vec<String> = self
            .units()
            .iter()
            .map(|u| u.suffix().to_string())
            .collect();
        join_or(&names)
    }

    /// Index of an optional channel in [`Trace`]'s optional fields (throttle = 0 ...).
    fn optional_index(self) -> Option<usize> {
        match self {
            Channel::Time | Channel::Position => None,
            Channel::Throttle => Some(0),
            Channel::Velocity => Some(1),
            Channel::PH1 => Some(2),
            Channel::PH2 => Some(3),
            Channel::PP1 => Some(4),
            Channel::PP2 => Some(5),
            Channel::Supply => Some(6),
        }
    }

    /// Why an SI value cannot be a sample of this channel, whatever the rig: a throttle
    /// outside `[0, 1]`, a supply pressure at or below 0 Pa absolute. The readers and
    /// [`Trace::validate`] ask here, so the rule is written once.
    pub fn reject(self, si: f64) -> Option<String> {
        match self {
            Channel::Throttle if !(0.0..=1.0).contains(&si) => {
                Some("is outside the relative opening range [0, 1]".into())
            }
            Channel::Supply if si <= 0.0 => {
                Some("is no absolute supply pressure (at or below 0 Pa): gauge values? name the column p_s_barg".into())
            }
            _ => None,
        }
    }
}

impl std::fmt::Display for Channel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The unit a column is given in (its name suffix, or the `:UNIT` of a map entry).
/// Kept as an enum so that conversion to SI is one audited function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Unit {
    /// Seconds.
    S,
    /// Milliseconds.
    Ms,
    /// Metres.
    M,
    /// Millimetres.
    Mm,
    /// Metres per second.
    MPerS,
    /// Relative opening (dimensionless, 0–1).
    U,
    /// Pascal, absolute.
    Pa,
    /// Bar absolute (1 bar = 1e5 Pa).
    Bar,
    /// Bar gauge: above the atmospheric pressure `p_0`.
    Barg,
}

impl Unit {
    /// The suffix of the unit in column names and maps (`s`, `ms`, `m_s`, `barg`, ...).
    pub fn suffix(self) -> &'static str {
        match self {
            Unit::S => "s",
            Unit::Ms => "ms",
            Unit::M => "m",
            Unit::Mm => "mm",
            Unit::MPerS => "m_s",
            Unit::U => "u",
            Unit::Pa => "pa",
            Unit::Bar => "bar",
            Unit::Barg => "barg",
        }
    }

    /// Converts a value in this unit to SI (absolute pressures use `p_0` for `barg`).
    /// Divisions rather than multiplications by 1e-3 keep the result correctly rounded.
    pub fn to_si(self, value: f64, p_0: f64) -> f64 {
        match self {
            Unit::S | Unit::M | Unit::MPerS | Unit::U | Unit::Pa => value,
            Unit::Ms | Unit::Mm => value / 1000.0,
            Unit::Bar => value * 1e5,
            Unit::Barg => value * 1e5 + p_0,
        }
    }
}

/// `a`, `a or b`, `a, b or c`.
pub(crate) fn join_or(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// A string fit to quote in a one-line message: control characters escaped, long
/// text cut, so that garbage input cannot break the message format.
pub fn show(s: &str) -> String {
    const MAX: usize = 40;
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i >= MAX {
            out.push_str("...");
            break;
        }
        if ch.is_control() {
            out.extend(ch.escape_default());
        } else {
            out.push(ch);
        }
    }
    out
}

/// One trace: the samples of a run, in SI units with absolute pressures, plus the
/// file's metadata. Optional channels keep per-sample gaps (`None`) because loggers
/// often sample some channels only part of the time, and a fit must not invent values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// Where the trace came from (file path), for messages and reports.
    pub source: String,
    /// The `# key = value` metadata lines, in file order.
    pub meta: Vec<(String, String)>,
    /// Sample times, s; finite and strictly increasing.
    pub time: Vec<f64>,
    /// Rod position, m (required in every trace).
    pub position: Vec<f64>,
    /// Relative throttle opening 0–1; `None` = column absent, `Some(None)` entries =
    /// not measured at that sample.
    pub throttle: Option<Vec<Option<f64>>>,
    /// Rod velocity, m/s (gaps as for `throttle`).
    pub velocity: Option<Vec<Option<f64>>>,
    /// Pressure in H1, Pa absolute (gaps as for `throttle`).
    pub p_h1: Option<Vec<Option<f64>>>,
    /// Pressure in H2, Pa absolute (gaps as for `throttle`).
    pub p_h2: Option<Vec<Option<f64>>>,
    /// Pressure in P1, Pa absolute (gaps as for `throttle`).
    pub p_p1: Option<Vec<Option<f64>>>,
    /// Pressure in P2, Pa absolute (gaps as for `throttle`).
    pub p_p2: Option<Vec<Option<f64>>>,
    /// Supply pressure at the valve, Pa absolute (gaps as for `throttle`): where logged,
    /// the fit replays it as the supply (docs/effects.md, "Supply droop").
    pub p_s: Option<Vec<Option<f64>>>,
}

impl Trace {
    /// A trace with only the required channels, for simulators and tests to fill in.
    pub fn new(source: impl Into<String>, time: Vec<f64>, position: Vec<f64>) -> Trace {
        Trace {
            source: source.into(),
            time,
            position,
            ..Trace::default()
        }
    }

    /// The first metadata value under `key`, if any (keys are unique in a valid file).
    pub fn meta(&self, key: &str) -> Option<&str> {
        self.meta
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// Sets (replaces or appends) a metadata value, so writers need not search `meta`.
    pub fn set_meta(&mut self, key: impl Into<String>, value: impl Into<String>) {
        let key = key.into();
        let value = value.into();
        match self.meta.iter_mut().find(|(k, _)| *k == key) {
            Some(slot) => slot.1 = value,
            None => self.meta.push((key, value)),
        }
    }

    /// A numeric metadata value (`# y0 = 0.02`); absent = `Ok(None)`. A value that is
    /// not a finite number is an error naming the file and the key, never a silent default.
    pub fn meta_f64(&self, key: &str) -> Result<Option<f64>, InputError> {
        match self.meta(key) {
            None => Ok(None),
            Some(v) => match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(InputError::for_file(
                    &*self.source,
                    format!(
                        "metadata '{}' = '{}' is not a finite number",
                        show(key),
                        show(v)
                    ),
                )
                .with_key(key)),
            },
        }
    }

    /// The directional-valve position of the run from `# valve` (docs/model.md): 1 (extend,
    /// the default when absent) or -1 (retract); anything else is an error.
    pub fn valve(&self) -> Result<i8, InputError> {
        let Some(v) = self.meta("valve") else {
            return Ok(1);
        };
        match v.trim().parse::<f64>() {
            Ok(1.0) => Ok(1),
            Ok(-1.0) => Ok(-1),
            _ => Err(InputError::for_file(
                &*self.source,
                format!(
                    "metadata 'valve' = '{}': expected 1 (extend) or -1 (retract)",
                    show(v)
                ),
            )
            .with_key("valve")),
        }
    }

    /// How the pneumatic chambers stood at the start, from `# chambers` (`settled`, the
    /// default when absent, `reversed` or `exhausted`; see [`Chambers`]).
    pub fn chambers(&self) -> Result<Chambers, InputError> {
        let Some(v) = self.meta("chambers") else {
            return Ok(Chambers::Settled);
        };
        Chambers::from_name(v.trim()).ok_or_else(|| {
            InputError::for_file(
                &*self.source,
                format!(
                    "metadata 'chambers' = '{}': expected {}",
                    show(v),
                    Chambers::ALL.map(Chambers::name).join(", ")
                ),
            )
            .with_key("chambers")
        })
    }

    /// The samples of an optional channel (`None` for absent channels and for the
    /// required `Time`/`Position`, which are plain vectors).
    pub fn channel(&self, c: Channel) -> Option<&Vec<Option<f64>>> {
        self.optionals()[c.optional_index()?].as_ref()
    }

    /// Mutable access to an optional channel's slot, so that code can add or drop a
    /// channel generically (`None` for `Time`/`Position`).
    pub fn channel_slot_mut(&mut self, c: Channel) -> Option<&mut Option<Vec<Option<f64>>>> {
        let i = c.optional_index()?;
        let slots = [
            &mut self.throttle,
            &mut self.velocity,
            &mut self.p_h1,
            &mut self.p_h2,
            &mut self.p_p1,
            &mut self.p_p2,
            &mut self.p_s,
        ];
        slots.into_iter().nth(i)
    }

    /// Sample `i` of any channel: `None` if the channel is absent, not measured at that
    /// sample, or `i` is out of range. Lets consumers treat all channels alike.
    pub fn value(&self, c: Channel, i: usize) -> Option<f64> {
        match c {
            Channel::Time => self.time.get(i).copied(),
            Channel::Position => self.position.get(i).copied(),
            _ => self.channel(c)?.get(i).copied().flatten(),
        }
    }

    /// Whether the trace carries channel `c` at all.
    pub fn has(&self, c: Channel) -> bool {
        c.is_required() || self.channel(c).is_some()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether the trace has no samples (never true for a trace that was read).
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    /// Checks the invariants the reader guarantees (equal lengths, finite values, times
    /// strictly increasing, throttle in [0, 1], metadata that can be written and read
    /// back). The writer calls it so that it never writes a file it could not read.
    pub fn validate(&self) -> Result<(), InputError> {
        let src = &self.source;
        let n = self.time.len();
        if n == 0 {
            return Err(InputError::for_file(
                src,
                format!(
                    "column '{}': the trace has no samples",
                    Channel::Time.si_column()
                ),
            )
            .with_key(Channel::Time.si_column()));
        }
        if self.position.len() != n {
            return Err(InputError::for_file(
                src,
                format!(
                    "column '{}' has {} samples but '{}' has {n}",
                    Channel::Position.si_column(),
                    self.position.len(),
                    Channel::Time.si_column()
                ),
            )
            .with_key(Channel::Position.si_column()));
        }
        for c in Channel::ALL {
            if let Some(ch) = self.channel(c) {
                if ch.len() != n {
                    return Err(InputError::for_file(
                        src,
                        format!(
                            "column '{}' has {} samples but '{}' has {n}",
                            c.si_column(),
                            ch.len(),
                            Channel::Time.si_column()
                        ),
                    )
                    .with_key(c.si_column()));
                }
            }
        }
        for i in 0..n {
            for c in Channel::ALL {
                let Some(v) = self.value(c, i) else {
                    continue;
                };
                let bad = if !v.is_finite() {
                    Some(format!("{v} is not a finite number"))
                } else if let Some(why) = c.reject(v) {
                    Some(format!("{v} {why}"))
                } else if c == Channel::Time && i > 0 && v <= self.time[i - 1] {
                    Some(format!(
                        "time {v} s is not after the previous sample's {} s",
                        self.time[i - 1]
                    ))
                } else {
                    None
                };
                if let Some(why) = bad {
                    return Err(InputError::for_file(
                        src,
                        format!("sample {}: column '{}': {why}", i + 1, c.si_column()),
                    )
                    .with_key(c.si_column()));
                }
            }
        }
        let mut seen: Vec<&str> = Vec::new();
        for (k, v) in &self.meta {
            let why = if k.is_empty() {
                Some("is empty")
            } else if k.contains('=') {
                Some("contains '='")
            } else if k.contains(['\n', '\r']) || v.contains(['\n', '\r']) {
                Some("or its value contains a line break")
            } else if k.trim() != k || v.trim() != v {
                Some("or its value has leading or trailing white space")
            } else if seen.contains(&k.as_str()) {
                Some("appears twice")
            } else {
                None
            };
            if let Some(why) = why {
                return Err(
                    InputError::for_file(src, format!("metadata key '{}' {why}", show(k)))
                        .with_key(k.as_str()),
                );
            }
            seen.push(k);
        }
        Ok(())
    }

    fn optionals(&self) -> [&Option<Vec<Option<f64>>>; 7] {
        [
            &self.throttle,
            &self.velocity,
            &self.p_h1,
            &self.p_h2,
            &self.p_p1,
            &self.p_p2,
            &self.p_s,
        ]
    }
}

/// How to read a trace: the atmospheric pressure for gauge (`barg`) columns, the
/// column map, CSV dialect and format for foreign exports. Passed explicitly because
/// they depend on the rig and the command line, not on the file.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOptions {
    /// Atmospheric pressure, Pa: `barg` values become `value * 1e5 + p_0`.
    pub p_0: f64,
    /// Column map from `--map`; empty = columns by their standard names.
    pub map: ColumnMap,
    /// How a CSV file is laid out where it differs from the standard trace CSV (`--delimiter`, ...).
    pub dialect: Dialect,
    /// The reader to use (`--format`); `None` = by the file's extension.
    pub format: Option<Format>,
}

impl ReadOptions {
    /// Options with the rig's `p_0` and no column map.
    pub fn for_rig(rig: &Rig) -> ReadOptions {
        ReadOptions {
            p_0: rig.p_0,
            map: ColumnMap::empty(),
            dialect: Dialect::default(),
            format: None,
        }
    }
}

impl Default for ReadOptions {
    /// The reference rig's `p_0` (1.013e5 Pa) and no column map.
    fn default() -> Self {
        ReadOptions::for_rig(&Rig::reference())
    }
}
