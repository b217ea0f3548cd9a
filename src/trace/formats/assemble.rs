//! From what a binary file holds ([`RawFile`]) to a [`Trace`]: the rules every binary
//! format shares.
//!
//! - **Binding.** A `--map` entry names a signal by its full name (`group/channel`,
//!   `struct/field`) or, when that is unique in the file, by its last part. Channels
//!   without a map entry are found by their standard column names (`position_mm`, ...).
//! - **Units.** A map entry's `:UNIT` must agree with the unit the file states; without
//!   `:UNIT` the file's unit is used (SI when the file states none). A stated unit this
//!   reader does not know is an error unless the map says what it is.
//! - **Time.** A signal's time base is its own (TDMS waveform timing, an MDF4 group's
//!   master channel) or the mapped time channel; the trace's time is the position's.
//!   Every other channel on another time base is resampled onto it by linear
//!   interpolation (no extrapolation: outside its own span a channel has gaps), and the
//!   trace's metadata says so (`source.resampled`).

use super::{Format, RawFile, Signal, TimeBase};
use crate::error::InputError;
use crate::trace::{show, Channel, MapEntry, ReadOptions, Trace, Unit};

/// A channel's signal and the unit its values are in.
struct Bound<'a> {
    index: usize,
    unit: Unit,
    entry: Option<&'a MapEntry>,
}

pub(super) fn assemble(
    raw: RawFile,
    format: Format,
    source: &str,
    opts: &ReadOptions,
) -> Result<Trace, InputError> {
    let a = Assembler {
        raw: &raw,
        source,
        opts,
    };
    let mut bound: Vec<Option<Bound>> = Channel::ALL.iter().map(|_| None).collect();
    for e in opts.map.entries() {
        let index = a.find(e)?;
        if let Some(other) = bound.iter().flatten().find(|b| b.index == index) {
            return Err(a.err(
                e.channel,
                index,
                format!(
                    "is mapped to two channels (also by map entry '{}')",
                    show(other.entry.map_or("", |x| &x.entry))
                ),
            ));
        }
        let unit = a.unit_of(e.channel, index, Some(e))?;
        bound[e.channel as usize] = Some(Bound {
            index,
            unit,
            entry: Some(e),
        });
    }
    for c in Channel::ALL {
        if bound[c as usize].is_some() || opts.map.get(c).is_some() {
            continue;
        }
        if let Some((index, unit)) = a.by_spec_name(c)? {
            let unit = a.check_file_unit(c, index, unit)?;
            bound[c as usize] = Some(Bound {
                index,
                unit,
                entry: None,
            });
        }
    }
    let Some(pos) = bound[Channel::Position as usize].as_ref() else {
        return Err(InputError::for_file(source, format!(
            "channel 'position': no signal for it in the file (name one with `map` position=NAME[:UNIT]; the file has {})",
            a.listing()
        ))
        .with_key(Channel::Position.name()));
    };
    let time_signal = bound[Channel::Time as usize].as_ref();

    // The trace's time base: the position's.
    let position = a.values(Channel::Position, pos)?;
    let (time, time_note) = a.time_of(Channel::Position, pos.index, time_signal)?;
    let mut trace = Trace {
        source: source.to_string(),
        ..Trace::default()
    };
    for (k, v) in &raw.meta {
        trace.set_meta(k.clone(), v.clone());
    }
    trace.set_meta("source.format", format.name());
    trace.set_meta("source.time", time_note);
    trace.position = position;
    if trace.position.len() != time.len() {
        return Err(a.err(
            Channel::Position,
            pos.index,
            format!(
                "has {} samples but its time base has {}",
                trace.position.len(),
                time.len()
            ),
        ));
    }
    let mut resampled = Vec::new();
    for c in Channel::ALL {
        if matches!(c, Channel::Time | Channel::Position) {
            continue;
        }
        let Some(b) = bound[c as usize].as_ref() else {
            continue;
        };
        let values = a.values(c, b)?;
        let (own, _) = a.time_of(c, b.index, time_signal)?;
        if own.len() != values.len() {
            return Err(a.err(
                c,
                b.index,
                format!(
                    "has {} samples but its time base has {}",
                    values.len(),
                    own.len()
                ),
            ));
        }
        let samples = if own == time {
            values.into_iter().map(Some).collect()
        } else {
            resampled.push(format!("{c} ('{}')", raw.signals[b.index].name));
            resample(&own, &values, &time)
        };
        if let Some(slot) = trace.channel_slot_mut(c) {
            *slot = Some(samples);
        }
    }
    if !resampled.is_empty() {
        trace.set_meta(
            "source.resampled",
            format!(
                "{} linearly interpolated onto the position's time base",
                resampled.join(", ")
            ),
        );
    }
    trace.time = time;
    trace.validate()?;
    Ok(trace)
}

struct Assembler<'a> {
    raw: &'a RawFile,
    source: &'a str,
    opts: &'a ReadOptions,
}

impl Assembler<'_> {
    fn err(&self, c: Channel, index: usize, why: impl std::fmt::Display) -> InputError {
        InputError::for_file(
            self.source,
            format!(
                "channel '{c}' ('{}'): {why}",
                show(&self.raw.signals[index].name)
            ),
        )
        .with_key(c.name())
    }

    /// The first signal names of the file, for messages.
    fn listing(&self) -> String {
        if self.raw.signals.is_empty() {
            return "no signals".into();
        }
        let names: Vec<String> = self
            .raw
            .signals
            .iter()
            .take(12)
            .map(|s| format!("'{}'", show(&s.name)))
            .collect();
        let more = if self.raw.signals.len() > 12 {
            ", ..."
        } else {
            ""
        };
        format!("{}{more}", names.join(", "))
    }

    /// The signal a map entry names (see the module docs).
    fn find(&self, e: &MapEntry) -> Result<usize, InputError> {
        let sigs = &self.raw.signals;
        let want = e.column.as_str();
        let last = |s: &Signal| s.name.rsplit('/').next().unwrap_or(&s.name).to_string();
        let tries: [&dyn Fn(&Signal) -> bool; 4] = [
            &|s| s.name == want,
            &|s| s.name.eq_ignore_ascii_case(want),
            &|s| !want.contains('/') && last(s) == want,
            &|s| !want.contains('/') && last(s).eq_ignore_ascii_case(want),
        ];
        for t in tries {
            let found: Vec<usize> = (0..sigs.len()).filter(|&i| t(&sigs[i])).collect();
            match found.as_slice() {
                [] => continue,
                [i] => return Ok(*i),
                many => {
                    let names: Vec<String> = many
                        .iter()
                        .map(|&i| format!("'{}'", show(&sigs[i].name)))
                        .collect();
                    return Err(InputError::for_file(self.source, format!(
                        "channel '{}': map entry '{}' matches {} signals ({}); name it as group/channel",
                        e.channel,
                        show(&e.entry),
                        many.len(),
                        names.join(", ")
                    ))
                    .with_key(e.channel.name()));
                }
            }
        }
        Err(InputError::for_file(
            self.source,
            format!(
                "channel '{}': '{}' (map entry '{}') is not in the file{}; the file has {}",
                e.channel,
                show(want),
                show(&e.entry),
                crate::params::suggest(want, sigs.iter().map(|s| s.name.as_str())),
                self.listing()
            ),
        )
        .with_key(e.channel.name()))
    }

    /// A signal named by the standard column name of `c` (`position_mm`), if exactly one.
    fn by_spec_name(&self, c: Channel) -> Result<Option<(usize, Unit)>, InputError> {
        let mut hit: Option<(usize, Unit)> = None;
        for (i, s) in self.raw.signals.iter().enumerate() {
            let last = s.name.rsplit('/').next().unwrap_or(&s.name);
            let Some(unit) = c
                .units()
                .iter()
                .copied()
                .find(|u| c.column(*u).eq_ignore_ascii_case(last))
            else {
                continue;
            };
            if let Some((j, _)) = hit {
                return Err(InputError::for_file(self.source, format!(
                    "channel '{c}': both '{}' and '{}' are named for it; choose one with `map` {c}=NAME",
                    show(&self.raw.signals[j].name),
                    show(&s.name)
                ))
                .with_key(c.name()));
            }
            hit = Some((i, unit));
        }
        Ok(hit)
    }

    /// The unit of a mapped signal: the map's, checked against the file's (module docs).
    fn unit_of(&self, c: Channel, index: usize, e: Option<&MapEntry>) -> Result<Unit, InputError> {
        match e {
            Some(e) if e.unit_given => self.check_file_unit(c, index, e.unit),
            _ => match self.file_unit(c, index)? {
                Some(u) => Ok(u),
                None => Ok(c.si_unit()),
            },
        }
    }

    /// `expected` unless the file states a different known unit.
    fn check_file_unit(
        &self,
        c: Channel,
        index: usize,
        expected: Unit,
    ) -> Result<Unit, InputError> {
        match parse_unit(c, self.raw.signals[index].unit.as_deref()) {
            FileUnit::Known(u) if u != expected => Err(self.err(
                c,
                index,
                format!(
                    "the file gives the unit '{}' ({}) but the map or name says '{}'",
                    show(self.raw.signals[index].unit.as_deref().unwrap_or("")),
                    u.suffix(),
                    expected.suffix()
                ),
            )),
            _ => Ok(expected),
        }
    }

    /// The file's stated unit of a signal, if it states one; an unknown one is an error.
    fn file_unit(&self, c: Channel, index: usize) -> Result<Option<Unit>, InputError> {
        let text = self.raw.signals[index].unit.as_deref();
        match parse_unit(c, text) {
            FileUnit::Unstated => Ok(None),
            FileUnit::Known(u) if c.units().contains(&u) => Ok(Some(u)),
            FileUnit::Known(u) => Err(self.err(
                c,
                index,
                format!(
                    "the file gives the unit '{}' ({}), which is not a unit of this channel (expected {})",
                    show(text.unwrap_or("")),
                    u.suffix(),
                    c.allowed_units()
                ),
            )),
            FileUnit::Unknown => Err(self.err(
                c,
                index,
                format!(
                    "the file's unit '{}' is not one of {} for this channel (say which with `map` {c}=NAME:UNIT)",
                    show(text.unwrap_or("")),
                    c.allowed_units()
                ),
            )),
        }
    }

    /// The values of a bound signal in SI, checked finite (and the throttle in [0, 1]).
    fn values(&self, c: Channel, b: &Bound) -> Result<Vec<f64>, InputError> {
        let sig = &self.raw.signals[b.index];
        let vals = sig
            .values
            .as_ref()
            .map_err(|why| self.err(c, b.index, why))?;
        vals.iter()
            .enumerate()
            .map(|(k, &v)| {
                let si = b.unit.to_si(v, self.opts.p_0);
                if !si.is_finite() {
                    Err(self.err(
                        c,
                        b.index,
                        format!("sample {}: {v} is not a finite number", k + 1),
                    ))
                } else if let Some(why) = c.reject(si) {
                    Err(self.err(c, b.index, format!("sample {}: {v} {why}", k + 1)))
                } else {
                    Ok(si)
                }
            })
            .collect()
    }

    /// The sample times of signal `index` (feeding channel `c`), in s, strictly
    /// increasing, and a note of where they came from.
    fn time_of(
        &self,
        c: Channel,
        index: usize,
        time: Option<&Bound>,
    ) -> Result<(Vec<f64>, String), InputError> {
        let sigs = &self.raw.signals;
        let sig = &sigs[index];
        let n = sig.values.as_ref().map_or(0, Vec::len);
        let group = |s: &Signal| s.name.rsplit_once('/').map(|x| x.0.to_string());
        if let Some(t) = time {
            let ts = &sigs[t.index];
            let tn = ts.values.as_ref().map_or(0, Vec::len);
            let applies = t.index != index
                && (sig.time == TimeBase::Unstated || group(sig) == group(ts))
                && tn == n;
            if applies {
                let v = self.values(Channel::Time, t)?;
                self.check_increasing(Channel::Time, t.index, &v)?;
                return Ok((v, format!("channel '{}'", ts.name)));
            }
        }
        match &sig.time {
            TimeBase::Uniform { start, step } => {
                if !(step.is_finite() && *step > 0.0 && start.is_finite()) {
                    return Err(self.err(
                        c,
                        index,
                        format!("waveform timing wf_increment = {step}, wf_start_offset = {start} is not a valid time base"),
                    ));
                }
                // A DAQ rate of a whole number of hertz: sample k at k / rate, as a
                // CSV logger writes it (as `simulate` does), correctly rounded, rather than the
                // accumulated rounding of k * increment.
                let rate = (1.0 / step).round();
                let v = if rate >= 1.0 && (rate * step - 1.0).abs() < 1e-12 {
                    (0..n).map(|k| start + k as f64 / rate).collect()
                } else {
                    (0..n).map(|k| start + k as f64 * step).collect()
                };
                Ok((
                    v,
                    format!(
                        "waveform timing of '{}' (wf_start_offset + k wf_increment)",
                        sig.name
                    ),
                ))
            }
            TimeBase::Master(m) => {
                let ms = &sigs[*m];
                let unit = match parse_unit(Channel::Time, ms.unit.as_deref()) {
                    FileUnit::Known(u) => u,
                    _ => Unit::S,
                };
                let b = Bound {
                    index: *m,
                    unit,
                    entry: None,
                };
                let v = self.values(Channel::Time, &b)?;
                self.check_increasing(Channel::Time, *m, &v)?;
                Ok((v, format!("master channel '{}'", ms.name)))
            }
            TimeBase::Unstated => {
                let why = match time {
                    Some(t) => format!(
                        "has {n} samples and no time base of its own, the time channel '{}' has {}",
                        show(&sigs[t.index].name),
                        sigs[t.index].values.as_ref().map_or(0, Vec::len)
                    ),
                    None => "has no time base: map a time channel with `map` time=NAME[:UNIT]"
                        .to_string(),
                };
                Err(self.err(c, index, why))
            }
        }
    }

    fn check_increasing(&self, c: Channel, index: usize, t: &[f64]) -> Result<(), InputError> {
        if t.is_empty() {
            return Err(self.err(c, index, "has no samples"));
        }
        for k in 1..t.len() {
            if t[k] <= t[k - 1] {
                return Err(self.err(
                    c,
                    index,
                    format!(
                        "sample {}: time {} s is not after the previous sample's {} s",
                        k + 1,
                        t[k],
                        t[k - 1]
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// A unit as a file states it.
enum FileUnit {
    Unstated,
    Known(Unit),
    Unknown,
}

/// Reads a file's unit text for channel `c`: SI and the trace CSV's units under their usual
/// spellings (`m/s`, `bar(g)`, an empty or `-` unit for the relative throttle opening).
fn parse_unit(c: Channel, text: Option<&str>) -> FileUnit {
    let Some(t) = text.map(str::trim) else {
        return FileUnit::Unstated;
    };
    let lower = t.to_ascii_lowercase();
    let unit = match lower.as_str() {
        "" => return FileUnit::Unstated,
        "s" | "sec" => Some(Unit::S),
        "ms" => Some(Unit::Ms),
        "m" => Some(Unit::M),
        "mm" => Some(Unit::Mm),
        "m/s" | "m_s" | "m s^-1" | "m*s^-1" => Some(Unit::MPerS),
        "pa" => Some(Unit::Pa),
        "bar" | "bara" | "bar(a)" => Some(Unit::Bar),
        "barg" | "bar(g)" => Some(Unit::Barg),
        "-" | "1" | "u" | "relative" => Some(Unit::U),
        _ => None,
    };
    // A unit that exists but not for this channel (a position in bar) stays `Known`: the
    // caller reports it as the clash it is.
    let _ = c;
    match unit {
        Some(u) => FileUnit::Known(u),
        None => FileUnit::Unknown,
    }
}

/// Linear interpolation of `(t, v)` at `at`; `None` outside `[t[0], t[last]]`. At a
/// sample time the sample itself is returned, so a channel on a finer grid that contains
/// the target times comes back unchanged.
pub(crate) fn resample(t: &[f64], v: &[f64], at: &[f64]) -> Vec<Option<f64>> {
    at.iter()
        .map(|&x| {
            let (first, last) = (*t.first()?, *t.last()?);
            if !(x >= first && x <= last) {
                return None;
            }
            // First index with t[k] >= x.
            let k = t.partition_point(|&s| s < x);
            if t[k] == x || k == 0 {
                return Some(v[k]);
            }
            let (t0, t1, v0, v1) = (t[k - 1], t[k], v[k - 1], v[k]);
            Some(v0 + (v1 - v0) * ((x - t0) / (t1 - t0)))
        })
        .collect()
}
