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
//! - **Sizes the file declares.** The crate trusts them: a lead-in whose
//!   `next_segment_offset` is 2^62 makes it list a chunk position for every chunk-sized
//!   step up to that offset (gigabytes before it fails), and a segment of one-byte chunks
//!   costs it 16 bytes per byte. Every segment must end inside the file, and its metadata
//!   and chunk index are taken from the reader's [`Budget`] (docs/limits.md) before the
//!   crate parses it; a cut-off segment is parsed, for its channel names, only as far as
//!   the file goes.
//! - **Layouts not read.** Interleaved segments (the crate marks its reader for them
//!   untested, and no third-party writer here produces them to test against) and DAQmx
//!   raw data (not supported by the crate) are refused with a message, never guessed at.
//!
//! Waveform channels (`wf_increment`, `wf_start_offset`) carry their own time base; the
//! NI `unit_string` property is the channel's unit. String and number properties of the
//! file and of the groups (not NI's own `wf_*`, `NI_*`, `name`, `description`) become
//! the trace's metadata, group properties over file ones.

use super::guard::Budget;
use super::{RawFile, Signal, TimeBase};
use crate::error::InputError;
use crate::trace::ReadOptions;
use std::collections::HashMap;
use std::io::Cursor;
use std::path::Path;
use tdms::data_type::{TDMSValue, TdmsDataType};
use tdms::segment::{Channel as TdmsChannel, Endianness, Segment};

const LEAD_IN: u64 = 28;
const TOC_META_DATA: u32 = 1 << 1;
const TOC_RAW_DATA: u32 = 1 << 3;
const TOC_INTERLEAVED: u32 = 1 << 5;
const TOC_DAQMX: u32 = 1 << 7;

pub(super) fn read(
    bytes: &[u8],
    path: &Path,
    source: &str,
    opts: &ReadOptions,
) -> Result<RawFile, InputError> {
    let mut budget = Budget::new();
    let segments = walk_segments(bytes, source, opts, &mut budget)?;
    let file = tdms::TDMSFile::from_path(path)
        .map_err(|e| InputError::for_file(source, format!("not a readable TDMS file: {e}")))?;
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
            let values = channel_values(&file, ch, &segments, &group, &name, &mut budget);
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
    budget: &mut Budget,
) -> Result<Vec<Segment>, InputError> {
    let len = bytes.len() as u64;
    if len < LEAD_IN || &bytes[..4] != b"TDSm" {
        return Err(InputError::for_file(
            source,
            "not a TDMS file (no 'TDSm' lead-in at byte 0)",
        ));
    }
    let mut cur = Cursor::new(bytes);
    let mut segments: Vec<Segment> = Vec::new();
    let mut sizes: HashMap<String, u64> = HashMap::new();
    let mut start = 0u64;
    while start < len {
        if len - start < LEAD_IN || &bytes[start as usize..start as usize + 4] != b"TDSm" {
            return Err(InputError::for_file(
                source,
                format!("the file is truncated or damaged: no segment lead-in at byte {start}"),
            ));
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
        let Some(end) = end else {
            let who = cut_segment(&bytes[start as usize..], big, &sizes, segments.last())
                .and_then(|s| named_channel(&s, opts))
                .map(|c| format!("channel '{c}': "))
                .unwrap_or_default();
            return Err(InputError::for_file(source, format!(
                "{who}the file is truncated: the segment at byte {start} needs {} bytes, the file has {len} (the logger stopped while writing?)",
                if next == u64::MAX {
                    "an unknown number of".to_string()
                } else {
                    (start + LEAD_IN).saturating_add(next).to_string()
                }
            )));
        };
        // The crate loops without end on a segment whose channels declare no data at
        // all; such a segment is refused before the crate sees it, as is one whose
        // metadata or chunk index would exceed the budget.
        if lead_in_has_meta(lead) {
            guard_metadata(&bytes[..end as usize], start, big, &mut sizes, budget)
                .map_err(|why| InputError::for_file(source, why))?;
        }
        cur.set_position(start);
        let seg = Segment::new(&mut cur, segments.last()).map_err(|e| {
            InputError::for_file(source, format!("damaged TDMS segment at byte {start}: {e}"))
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
                    return Err(InputError::for_file(
                        source,
                        format!("channel '{group}/{name}': {what}"),
                    )
                    .with_key(format!("{group}/{name}")));
                }
            }
        }
        segments.push(seg);
        start = end;
    }
    Ok(segments)
}

/// The segment at the start of `rest`, which the file cuts off, parsed as far as the file
/// goes (its lead-in's length set to what is there) for the channel names a message
/// gives; `None` when even that part is damaged.
fn cut_segment(
    rest: &[u8],
    big: bool,
    sizes: &HashMap<String, u64>,
    previous: Option<&Segment>,
) -> Option<Segment> {
    let mut part = rest.to_vec();
    let there = (part.len() as u64).checked_sub(LEAD_IN)?;
    let there = if big {
        there.to_be_bytes()
    } else {
        there.to_le_bytes()
    };
    part[12..20].copy_from_slice(&there);
    if lead_in_has_meta(&part) {
        let mut sizes = sizes.clone();
        guard_metadata(&part, 0, big, &mut sizes, &mut Budget::new()).ok()?;
    }
    Segment::new(&mut Cursor::new(&part[..]), previous).ok()
}

fn lead_in_has_meta(lead: &[u8]) -> bool {
    u32::from_le_bytes([lead[4], lead[5], lead[6], lead[7]]) & TOC_META_DATA != 0
}

/// Reads a segment's metadata (object paths, raw data indexes, properties) with every
/// length checked against the bytes, as the crate would interpret it (an object without
/// an index of its own keeps its previous one, `sizes`: bytes per chunk by path), and
/// refuses the segment when it lists channels but their data add up to nothing. `bytes`
/// ends where the segment ends. What the crate will hold for it (its objects and
/// properties, about three copies of each, and a chunk position per channel and chunk)
/// is taken from `budget`.
fn guard_metadata(
    bytes: &[u8],
    start: u64,
    big: bool,
    sizes: &mut HashMap<String, u64>,
    budget: &mut Budget,
) -> Result<(), String> {
    let mut at = start as usize + LEAD_IN as usize;
    let damaged =
        |what: &str| format!("damaged TDMS metadata in the segment at byte {start}: {what}");
    let take = |n: usize, at: &mut usize| -> Result<&[u8], String> {
        let s = bytes
            .get(
                *at..at
                    .checked_add(n)
                    .ok_or_else(|| damaged("a length overflows"))?,
            )
            .ok_or_else(|| damaged("a length runs past the segment"))?;
        *at += n;
        Ok(s)
    };
    let u32_ = |b: &[u8]| {
        let a = [b[0], b[1], b[2], b[3]];
        if big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    };
    let u64_ = |b: &[u8]| {
        let a: [u8; 8] = b[..8].try_into().expect("8 bytes");
        if big {
            u64::from_be_bytes(a)
        } else {
            u64::from_le_bytes(a)
        }
    };
    let objects = u32_(take(4, &mut at)?);
    let mut channels = 0usize;
    let mut chunk: u64 = 0;
    let mut held = 0usize;
    for _ in 0..objects {
        let len = u32_(take(4, &mut at)?) as usize;
        let path = String::from_utf8_lossy(take(len, &mut at)?).into_owned();
        held = held.saturating_add(OBJECT_BYTES + 3 * len);
        let is_channel = path.contains("'/'");
        let index = u32_(take(4, &mut at)?);
        let own = match index {
            0xFFFF_FFFF | 0 => None,
            0x6912_0000 | 0x6913_0000 => return Ok(()), // DAQmx: refused later, by name
            n if n >= 20 => {
                let body = take(n as usize - 4, &mut at)?;
                let ty = u32_(&body[0..4]);
                let dim = u32_(&body[4..8]) as u64;
                let count = u64_(&body[8..16]);
                let size = if ty == 0x20 {
                    (body.len() >= 24).then(|| u64_(&body[16..24]))
                } else {
                    type_size(ty).map(|s| s * dim * count)
                };
                Some(size.ok_or_else(|| damaged(&format!("unknown data type {ty:#x}")))?)
            }
            _ => return Err(damaged("a raw data index of impossible length")),
        };
        if let Some(sz) = own {
            sizes.insert(path.clone(), sz);
        }
        if is_channel {
            channels += 1;
            chunk = chunk.saturating_add(*sizes.get(&path).unwrap_or(&0));
        }
        let props = u32_(take(4, &mut at)?);
        for _ in 0..props {
            let n = u32_(take(4, &mut at)?) as usize;
            take(n, &mut at)?;
            held = held.saturating_add(PROPERTY_BYTES + 3 * n);
            let ty = u32_(take(4, &mut at)?);
            let n = if ty == 0x20 {
                u32_(take(4, &mut at)?) as usize
            } else {
                type_size(ty)
                    .ok_or_else(|| damaged(&format!("property of unknown type {ty:#x}")))?
                    as usize
            };
            take(n, &mut at)?;
            held = held.saturating_add(3 * n);
        }
    }
    if channels > 0 && chunk == 0 {
        return Err(format!(
            "the segment at byte {start} lists {channels} channels without any data, which the TDMS reader (tdms 0.3) cannot read"
        ));
    }
    let what = format!("the metadata of the segment at byte {start}");
    budget.take(held, &what)?;
    if channels > 0 {
        // The crate lists, per channel, one position per chunk up to the segment's end.
        let chunks = (bytes.len() as u64 - start) / chunk + 1;
        let what = format!("the chunk index of the segment at byte {start}");
        budget.take_items(
            chunks.saturating_mul(channels as u64),
            2 * CHUNK_BYTES,
            &what,
        )?;
    }
    Ok(())
}

/// Bytes the crate holds per metadata object and property besides their text, and per
/// chunk position (two u64); estimates on the safe side, for the budget.
const OBJECT_BYTES: usize = 400;
const PROPERTY_BYTES: usize = 120;
const CHUNK_BYTES: usize = 16;

/// Bytes of one value of a TDMS data type (`None`: unknown or variable length).
fn type_size(ty: u32) -> Option<u64> {
    Some(match ty {
        0x01 | 0x05 | 0x21 => 1,
        0x02 | 0x06 => 2,
        0x03 | 0x07 | 0x09 | 0x19 => 4,
        0x04 | 0x08 | 0x0A | 0x1A | 0x08_000C => 8,
        0x0B | 0x1B | 0x44 | 0x10_000D => 16,
        _ => return None,
    })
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
    budget: &mut Budget,
) -> Result<Vec<f64>, String> {
    let dt = ch.data_type;
    let declared = declared_count(segments, group, name);
    let size = TdmsDataType::get_size(dt).max(1) as u64;
    let file_len = segments.last().map_or(0, |s| s.end_pos);
    if declared.saturating_mul(size) > file_len {
        return Err(format!(
            "its segments declare {declared} values, more than the file holds (damaged file?)"
        ));
    }
    budget.take_items(declared, 8, "its values")?;
    // The crate's iterators can run past a damaged segment; never read more than declared.
    let limit = declared as usize + 1;
    let v: Vec<f64> = match dt {
        TdmsDataType::DoubleFloat(_) => collect(file.channel_data_double_float(ch), limit),
        TdmsDataType::DoubleFloatWithUnit(_) => {
            collect(file.channel_data_double_float_unit(ch), limit)
        }
        TdmsDataType::SingleFloat(_) => collect(file.channel_data_single_float(ch), limit),
        TdmsDataType::SingleFloatWithUnit(_) => {
            collect(file.channel_data_single_float_unit(ch), limit)
        }
        TdmsDataType::I8(_) => collect(file.channel_data_i8(ch), limit),
        TdmsDataType::I16(_) => collect(file.channel_data_i16(ch), limit),
        TdmsDataType::I32(_) => collect(file.channel_data_i32(ch), limit),
        TdmsDataType::I64(_) => collect(file.channel_data_i64(ch), limit),
        TdmsDataType::U8(_) => collect(file.channel_data_u8(ch), limit),
        TdmsDataType::U16(_) => collect(file.channel_data_u16(ch), limit),
        TdmsDataType::U32(_) => collect(file.channel_data_u32(ch), limit),
        TdmsDataType::U64(_) => collect(file.channel_data_u64(ch), limit),
        TdmsDataType::String => return Err("is a string channel, not numbers".into()),
        TdmsDataType::Void => return Err("holds no data".into()),
        other => {
            return Err(format!(
                "has TDMS data type {other:?}, which is not read as numbers"
            ))
        }
    }
    .map_err(|e| format!("cannot be read: {e}"))?;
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
    limit: usize,
) -> Result<Vec<f64>, tdms::TdmsError> {
    Ok(it?.take(limit).map(Sample::to_f64).collect())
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
            .saturating_sub(s.start_pos.saturating_add(s.lead_in.raw_data_offset));
        total = idx
            .number_of_values
            .saturating_mul(raw / s.chunk_size)
            .saturating_add(total);
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A segment that lists a channel without data (LabVIEW writes such segments for
    /// property changes) would make the crate loop for ever: refused instead.
    #[test]
    fn a_segment_of_channels_without_data_is_refused_not_looped_on() {
        let mut b = b"TDSm".to_vec();
        b.extend_from_slice(&[0u8; 24]);
        let path = b"/'g'/'c'";
        b.extend_from_slice(&1u32.to_le_bytes());
        b.extend_from_slice(&(path.len() as u32).to_le_bytes());
        b.extend_from_slice(path);
        b.extend_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        let mut sizes = HashMap::new();
        let e = guard_metadata(&b, 0, false, &mut sizes, &mut Budget::new()).unwrap_err();
        assert!(e.contains("without any data"), "{e}");
        // With an index of 10 doubles it passes; a cut-off index is damage, not a panic.
        let mut ok = b[..b.len() - 8].to_vec();
        ok.extend_from_slice(&20u32.to_le_bytes());
        ok.extend_from_slice(&0x0Au32.to_le_bytes());
        ok.extend_from_slice(&1u32.to_le_bytes());
        ok.extend_from_slice(&10u64.to_le_bytes());
        ok.extend_from_slice(&0u32.to_le_bytes());
        assert!(guard_metadata(&ok, 0, false, &mut HashMap::new(), &mut Budget::new()).is_ok());
        let cut = &ok[..ok.len() - 6];
        assert!(
            guard_metadata(cut, 0, false, &mut HashMap::new(), &mut Budget::new())
                .unwrap_err()
                .contains("damaged")
        );
    }
}
