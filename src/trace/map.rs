//! `--map CHANNEL=COLUMN[:UNIT],...`: reading foreign exports whose columns do not
//! follow the standard names, without first rewriting the file.

use super::{show, Channel, Unit};
use crate::error::InputError;
use crate::params::suggest;

/// One `CHANNEL=COLUMN[:UNIT]` entry of a column map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapEntry {
    /// The channel the column feeds.
    pub channel: Channel,
    /// The column name as it appears in the header (matched exactly, then ignoring
    /// ASCII case).
    pub column: String,
    /// The unit the column's values are in (the channel's SI unit if not given).
    pub unit: Unit,
    /// Whether the entry states the unit (`:UNIT`); a binary file's own unit property
    /// is then checked against it, else it is used.
    pub unit_given: bool,
    /// The entry as the user wrote it, so that errors can quote it.
    pub entry: String,
}

/// Which header column feeds which channel, for files whose column names are not the
/// standard ones. A mapped channel ignores the by-name lookup entirely.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ColumnMap {
    entries: Vec<MapEntry>,
}

impl ColumnMap {
    /// The map that maps nothing: every channel is found by its standard column name.
    pub fn empty() -> ColumnMap {
        ColumnMap::default()
    }

    /// Parses `time=t:ms,throttle=cmd,position=pos:mm,p_h1=PH1:barg`. The unit after the
    /// last `:` must be one allowed for the channel (s, ms; m, mm; m_s; pa, bar, barg;
    /// throttle none or u); omitted, it is the SI unit. Column names may contain `:`
    /// when a unit is given. Errors quote the offending entry.
    pub fn parse(s: &str) -> Result<ColumnMap, InputError> {
        let mut entries: Vec<MapEntry> = Vec::new();
        for raw in s.split(',') {
            let entry = raw.trim();
            if entry.is_empty() {
                continue;
            }
            let fail = |why: String| {
                InputError::at_key(entry, format!("map entry '{}': {why}", show(entry)))
            };
            let Some((ch, rest)) = entry.split_once('=') else {
                return Err(fail(
                    "expected CHANNEL=COLUMN[:UNIT], e.g. 'position=pos:mm'".into(),
                ));
            };
            let ch = ch.trim();
            let channel = Channel::from_name(ch).ok_or_else(|| {
                let names = Channel::ALL.map(Channel::name);
                fail(format!(
                    "unknown channel '{}'{} (expected one of {})",
                    show(ch),
                    suggest(&ch.to_ascii_lowercase(), names.iter().copied()),
                    names.join(", ")
                ))
            })?;
            let (column, unit, unit_given) = match rest.rsplit_once(':') {
                None => (rest.trim(), channel.si_unit(), false),
                Some((col, u)) => {
                    let u = u.trim();
                    let unit = channel
                        .units()
                        .iter()
                        .copied()
                        .find(|x| x.suffix().eq_ignore_ascii_case(u))
                        .ok_or_else(|| {
                            fail(format!(
                                "unit '{}' is not allowed for channel '{channel}' (expected {})",
                                show(u),
                                channel.allowed_units()
                            ))
                        })?;
                    (col.trim(), unit, true)
                }
            };
            if column.is_empty() {
                return Err(fail("the column name is empty".into()));
            }
            if let Some(prev) = entries.iter().find(|e| e.channel == channel) {
                return Err(fail(format!(
                    "channel '{channel}' is already mapped by entry '{}'",
                    show(&prev.entry)
                )));
            }
            if let Some(prev) = entries.iter().find(|e| e.column == column) {
                return Err(fail(format!(
                    "column '{}' is already mapped to channel '{}' by entry '{}'",
                    show(column),
                    prev.channel,
                    show(&prev.entry)
                )));
            }
            entries.push(MapEntry {
                channel,
                column: column.to_string(),
                unit,
                unit_given,
                entry: entry.to_string(),
            });
        }
        Ok(ColumnMap { entries })
    }

    /// The entry for a channel, if mapped.
    pub fn get(&self, c: Channel) -> Option<&MapEntry> {
        self.entries.iter().find(|e| e.channel == c)
    }

    /// All entries, in the order given.
    pub fn entries(&self) -> &[MapEntry] {
        &self.entries
    }

    /// Whether the map maps nothing.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}
