//! NI TDMS files, read with the `tdms` crate (0.3).
//!
//! The crate parses segments, metadata, properties and contiguous raw data of every
//! numeric type, little or big endian, over any number of segments. Around it this
//! module adds what a measured trace needs and the crate does not check:
//!
//! - **Truncation.** A logger that stops mid-write leaves a last segment whose lead-in
//!   promises more bytes than the file has. The crate would either fail with a bare
//!   "invalid segment" or return a short channel; the segments are walked here first, and
//!   a cut-off segment is an error naming the channel whose data it held.
//! - **Sample counts.** The crate's value iterators end quietly on a read error; every
//!   channel's count is checked against what its segments declare.
//! - **Layouts not read.** Interleaved segments (the crate marks its reader for them
//!   untested, and no third-party writer here produces them to test against) and DAQmx
//!   raw data (not supported by the crate) are refused with a message, never guessed at.
//!
//! Waveform channels (`wf_increment`, `wf_start_offset`) carry their own time base; the
//! NI `unit_string` property is the channel's unit. String and number properties of the
//! file and of the groups (not NI's own `wf_*`, `NI_*`, `name`, `description`) become
//! the trace's metadata, group properties over file ones.

use super::{RawFile, Signal, TimeBase};
use crate::error::InputError;
use crate::trace::ReadOptions;
use std::io::Cursor;
use std::path::Path;
use tdms::data_type::{TDMSValue, TdmsDataType};
use tdms::segment::{Channel as TdmsChannel, Endianness, Segment};

const LEAD_IN: u64 = 28;
const TOC_RAW_DATA: u32 = 1 << 3;
const TOC_INTERLEAVED: u32 = 1 << 5;
const TOC_DAQMX: u32 = 1 << 7;

pub(super) fn read(
    bytes: &[u8],
    path: &Path,
    source: &str,
    opts: &ReadOptions,
) -> Result<RawFile, InputError> {
    let segments = walk_segments(bytes, source, opts)?;
    let file = tdms::TDMSFile::from_path(path)
        .map_err(|e| InputError::new(format!("{source}: not a readable TDMS file: {e}")))?;
    let mut raw = RawFile::default();
    for (path, props) in object_properties(&segments) {
        // The file object is `/`, a group `/'name'`; only channels have `'/'` in the path.
        if !path.contains("'/'") {
            for p in props {
                if let Some((k, v)) = meta_property(p) {
                    set(&mut raw.meta, k, v);
                }
            }
        }
    }
    for group in file.groups() {
        for (name, ch) in file.channels(&group) {
            let full = format!("{group}/{name}");
            let unit = property(&ch.properties, "unit_string").and_then(value_text);
            let num = |n: &str| property(&ch.properties, n).and_then(value_f64);
            let time = match num("wf_increment") {
                Some(step) => TimeBase::Uniform {
                    start: num("wf_start_offset").unwrap_or(0.0),
                    step,
                },
                None => TimeBase::Unstated,
            };
            let values = channel_values(&file, ch, &segments, &group, &name);
            raw.signals.push(Signal {
                name: full,
                values,
                unit,
                time,
            });
        }
    }
    Ok(raw)
}

/// Walks the segments of the bytes as the crate does, checking that each one fits in the
/// file; a cut-off segment names the channel (the mapped one if it is there).
fn walk_segments(
    bytes: &[u8],
    source: &str,
    opts: &ReadOptions,
) -> Result<Vec<Segment>, InputError> {
    let len = bytes.len() as u64;
    if len < LEAD_IN || &bytes[..4] != b"TDSm" {
        return Err(InputError::new(format!(
            "{source}: not a TDMS file (no 'TDSm' lead-in at byte 0)"
        )));
    }
    let mut cur = Cursor::new(bytes);
    let mut segments: Vec<Segment> = Vec::new();
    let mut start = 0u64;
    while start < len {
        if len - start < LEAD_IN || &bytes[start as usize..start as usize + 4] != b"TDSm" {
            return Err(InputError::new(format!(
                "{source}: the file is truncated or damaged: no segment lead-in at byte {start}"
            )));
        }
        let lead = &bytes[start as usize..start as usize + LEAD_IN as usize];
        let big = u32::from_le_bytes([lead[4], lead[5], lead[6], lead[7]]) & (1 << 6) != 0;
        let next = if big {
            u64::from_be_bytes(lead[12..20].try_into().expect("8 bytes"))
        } else {
            u64::from_le_bytes(lead[12..20].try_into().expect("8 bytes"))
        };
        let end = start
            .checked_add(LEAD_IN)
            .and_then(|s| s.checked_add(next))
            .filter(|&e| e <= len && next != u64::MAX);
        cur.set_position(start);
        let seg = Segment::new(&mut cur, segments.last());
        let Some(end) = end else {
            let who = seg
                .ok()
                .and_then(|s| named_channel(&s, opts))
                .map(|c| format!("channel '{c}': "))
                .unwrap_or_default();
            return Err(InputError::new(format!(
                "{source}: {who}the file is truncated: the segment at byte {start} needs {} bytes, the file has {len} (the logger stopped while writing?)",
                if next == u64::MAX {
                    "an unknown number of".to_string()
                } else {
                    (start + LEAD_IN).saturating_add(next).to_string()
                }
            )));
        };
        let seg = seg.map_err(|e| {
            InputError::new(format!(
                "{source}: damaged TDMS segment at byte {start}: {e}"
            ))
        })?;
        for (group, chans) in &seg.groups {
            for name in chans.iter().flat_map(|c| c.keys()) {
                let what = if seg.lead_in.table_of_contents & TOC_DAQMX != 0 {
                    Some("holds DAQmx raw data, which the TDMS reader (tdms 0.3) does not decode; log scaled values")
                } else if seg.lead_in.table_of_contents & TOC_INTERLEAVED != 0 {
                    Some("is stored interleaved, which this reader refuses (the tdms crate's interleaved reader is untested); log it non-interleaved")
                } else {
                    None
                };
                if let Some(what) = what {
                    return Err(InputError::new(format!(
                        "{source}: channel '{group}/{name}': {what}"
                    )));
                }
            }
        }
        segments.push(seg);
        start = end;
    }
    Ok(segments)
}

/// The channel of a segment to name in a message: one a map entry names, else the first.
fn named_channel(seg: &Segment, opts: &ReadOptions) -> Option<String> {
    let all: Vec<String> = seg
        .groups
        .iter()
        .flat_map(|(g, chans)| {
            chans
                .iter()
                .flat_map(|c| c.keys())
                .map(move |n| format!("{g}/{n}"))
        })
        .collect();
    opts.map
        .entries()
        .iter()
        .find_map(|e| {
            all.iter()
                .find(|n| **n == e.column || n.rsplit('/').next() == Some(e.column.as_str()))
        })
        .or(all.first())
        .cloned()
}

/// The properties of the file object (`/`) and group objects (`/'g'`), in file order.
fn object_properties(segments: &[Segment]) -> Vec<(String, &Vec<tdms::segment::MetadataProperty>)> {
    segments
        .iter()
        .flat_map(|s| s.metadata.iter().flat_map(|m| m.objects.iter()))
        .filter(|o| !o.properties.is_empty())
        .map(|o| (o.object_path.clone(), &o.properties))
        .collect()
}

fn set(meta: &mut Vec<(String, String)>, k: String, v: String) {
    match meta.iter_mut().find(|(mk, _)| *mk == k) {
        Some(slot) => slot.1 = v,
        None => meta.push((k, v)),
    }
}

/// A file or group property as metadata, unless it is NI's own or cannot be a
/// `# key = value` line.
fn meta_property(p: &tdms::segment::MetadataProperty) -> Option<(String, String)> {
    let k = p.name.trim();
    let own = k.starts_with("wf_") || k.starts_with("NI_") || k == "name" || k == "description";
    if own || k.is_empty() || k.contains(['=', '\n', '\r']) {
        return None;
    }
    let v = value_text(&p.value)?;
    (!v.contains(['\n', '\r'])).then(|| (k.to_string(), v.trim().to_string()))
}

fn property<'a>(props: &'a [tdms::segment::MetadataProperty], name: &str) -> Option<&'a TDMSValue> {
    props
        .iter()
        .rev()
        .find(|p| p.name == name)
        .map(|p| &p.value)
}

/// A property value as text: strings as they are, numbers as Rust prints them.
fn value_text(v: &TDMSValue) -> Option<String> {
    match v.data_type {
        TdmsDataType::String => String::from_utf8(v.value.clone()?).ok(),
        _ => value_f64(v).map(|x| x.to_string()),
    }
}

fn value_f64(v: &TDMSValue) -> Option<f64> {
    let b = v.value.as_deref()?;
    let le = matches!(v.endianness, Endianness::Little);
    macro_rules! num {
        ($t:ty) => {{
            let a: [u8; std::mem::size_of::<$t>()] =
                b.get(..std::mem::size_of::<$t>())?.try_into().ok()?;
            (if le {
                <$t>::from_le_bytes(a)
            } else {
                <$t>::from_be_bytes(a)
            }) as f64
        }};
    }
    Some(match v.data_type {
        TdmsDataType::I8(_) => num!(i8),
        TdmsDataType::I16(_) => num!(i16),
        TdmsDataType::I32(_) => num!(i32),
        TdmsDataType::I64(_) => num!(i64),
        TdmsDataType::U8(_) => num!(u8),
        TdmsDataType::U16(_) => num!(u16),
        TdmsDataType::U32(_) => num!(u32),
        TdmsDataType::U64(_) => num!(u64),
        TdmsDataType::SingleFloat(_) | TdmsDataType::SingleFloatWithUnit(_) => num!(f32),
        TdmsDataType::DoubleFloat(_) | TdmsDataType::DoubleFloatWithUnit(_) => num!(f64),
        _ => return None,
    })
}

/// A channel's values as f64, checked against the count its segments declare.
fn channel_values(
    file: &tdms::TDMSFile,
    ch: &TdmsChannel,
    segments: &[Segment],
    group: &str,
    name: &str,
) -> Result<Vec<f64>, String> {
    let dt = ch.data_type;
    let v: Vec<f64> = match dt {
        TdmsDataType::DoubleFloat(_) => collect(file.channel_data_double_float(ch)),
        TdmsDataType::DoubleFloatWithUnit(_) => collect(file.channel_data_double_float_unit(ch)),
        TdmsDataType::SingleFloat(_) => collect(file.channel_data_single_float(ch)),
        TdmsDataType::SingleFloatWithUnit(_) => collect(file.channel_data_single_float_unit(ch)),
        TdmsDataType::I8(_) => collect(file.channel_data_i8(ch)),
        TdmsDataType::I16(_) => collect(file.channel_data_i16(ch)),
        TdmsDataType::I32(_) => collect(file.channel_data_i32(ch)),
        TdmsDataType::I64(_) => collect(file.channel_data_i64(ch)),
        TdmsDataType::U8(_) => collect(file.channel_data_u8(ch)),
        TdmsDataType::U16(_) => collect(file.channel_data_u16(ch)),
        TdmsDataType::U32(_) => collect(file.channel_data_u32(ch)),
        TdmsDataType::U64(_) => collect(file.channel_data_u64(ch)),
        TdmsDataType::String => return Err("is a string channel, not numbers".into()),
        TdmsDataType::Void => return Err("holds no data".into()),
        other => {
            return Err(format!(
                "has TDMS data type {other:?}, which is not read as numbers"
            ))
        }
    }
    .map_err(|e| format!("cannot be read: {e}"))?;
    let declared = declared_count(segments, group, name);
    if v.len() as u64 != declared {
        return Err(format!(
            "{} values read but its segments declare {declared} (damaged file?)",
            v.len()
        ));
    }
    Ok(v)
}

/// A sample type of the crate's iterators, as f64 (64-bit integers beyond 2^53 round,
/// as they would in any f64 trace).
trait Sample {
    fn to_f64(self) -> f64;
}

macro_rules! sample {
    ($($t:ty),*) => {$(impl Sample for $t {
        fn to_f64(self) -> f64 {
            self as f64
        }
    })*};
}
sample!(f64, f32, i8, i16, i32, i64, u8, u16, u32, u64);

fn collect<T: Sample, I: Iterator<Item = T>>(
    it: Result<I, tdms::TdmsError>,
) -> Result<Vec<f64>, tdms::TdmsError> {
    Ok(it?.map(Sample::to_f64).collect())
}

/// Values of `group/name` the segments declare: per segment that lists it with raw
/// data, its count per chunk times the number of chunks in the segment.
fn declared_count(segments: &[Segment], group: &str, name: &str) -> u64 {
    let mut total = 0;
    for s in segments {
        if s.lead_in.table_of_contents & TOC_RAW_DATA == 0 || s.chunk_size == 0 {
            continue;
        }
        let Some(ch) = s
            .groups
            .get(group)
            .and_then(|g| g.as_ref())
            .and_then(|g| g.get(name))
        else {
            continue;
        };
        let Some(idx) = &ch.raw_data_index else {
            continue;
        };
        // The crate's raw_data_offset counts from the segment start (lead-in included).
        let raw = s
            .end_pos
            .saturating_sub(s.start_pos + s.lead_in.raw_data_offset);
        total += idx.number_of_values * (raw / s.chunk_size);
    }
    total
}
