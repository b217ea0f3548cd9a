//! ASAM MDF4 files, read with the `mdf4-rs` crate (0.3.0: the newest release that builds
//! on Rust 1.95; 0.4–0.6 need 1.97).
//!
//! The crate's index (`MdfIndex`, read through a byte-range reader over the file's bytes)
//! walks data groups, channel groups and channels, decodes records (also data lists) and
//! applies the channels' conversions (linear, rational, algebraic, tables); its values are
//! the physical ones. Here each channel group's master channel (channel type master or
//! virtual master, synchronised on time) becomes the time base of that group's other
//! channels; a group's name is its acquisition name (`group/channel` in `--map`), or
//! `groupN` (1-based) without one. The header comment's `<common_properties>` entries
//! (`<e name="rig">A</e>`) are the trace's metadata, as asammdf and most loggers write them.
//!
//! Before the crate sees the file, [`layout`] walks the same links itself
//! (`layout.rs`): every block inside the file and of the kind its link promises, no link
//! chain that loops, no channel group of 0-byte records over data, the decoded values
//! within the reader's budget. What it finds lets this reader go beyond the crate:
//! - **DZ blocks** (asammdf's `compression=1|2`) are inflated here, within the budget and
//!   checked against the size they declare, and handed to the crate as plain DT blocks
//!   appended to a copy of the file (0.3.0 reads DZ only in its index, without a bound on
//!   the inflated size, and transposes the last partial row wrongly).
//! - **MDF 4.00–4.09** files are handed over as 4.10 (0.3.0 refuses every version below
//!   4.10, although the blocks it reads are laid out alike).

mod layout;

use super::{RawFile, Signal, TimeBase};
use crate::error::InputError;
use mdf4_rs::index::ByteRangeReader;
use mdf4_rs::{DecodedValue, MdfIndex};

/// Channel types of the MDF4 standard (CN block `cn_type`).
const MASTER: u8 = 2;
const VIRTUAL_MASTER: u8 = 3;
const VLSD: u8 = 1;
/// `cn_sync_type` of a master synchronised on time.
const SYNC_TIME: u8 = 1;

pub(super) fn read(bytes: &[u8], source: &str) -> Result<RawFile, InputError> {
    let fail = |why: String| InputError::for_file(source, why);
    let layout = layout::Layout::of(bytes).map_err(fail)?;
    let view = layout.view(bytes);
    let mut reader = Slice(&view);
    let index = MdfIndex::from_reader(&mut reader, view.len() as u64)
        .map_err(|e| fail(format!("not a readable MDF4 file: {e}")))?;
    if index.channel_groups.len() != layout.groups.len() {
        return Err(fail(format!(
            "the MDF4 reader found {} channel groups where the file links {}; damaged file?",
            index.channel_groups.len(),
            layout.groups.len()
        )));
    }
    let mut raw = RawFile {
        meta: common_properties(&header_comment(bytes)),
        ..RawFile::default()
    };
    for (gi, (g, lg)) in index.channel_groups.iter().zip(&layout.groups).enumerate() {
        let gname = g
            .name
            .as_deref()
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .map(str::to_string)
            .unwrap_or_else(|| format!("group{}", gi + 1));
        if g.channels.len() != lg.channels.len() {
            return Err(fail(format!(
                "group '{gname}': the MDF4 reader found {} channels where the file links {}; damaged file?",
                g.channels.len(),
                lg.channels.len()
            )));
        }
        let first = raw.signals.len();
        let mut master = None;
        for (ci, (ch, lc)) in g.channels.iter().zip(&lg.channels).enumerate() {
            let name = ch
                .name
                .clone()
                .unwrap_or_else(|| format!("channel{}", ci + 1));
            if (lc.channel_type == MASTER || lc.channel_type == VIRTUAL_MASTER)
                && lc.sync_type == SYNC_TIME
                && master.is_none()
            {
                master = Some(raw.signals.len());
            }
            let values = if lc.channel_type == VLSD {
                Err("is a variable-length channel (text or bytes), not numbers".to_string())
            } else {
                match index.read_channel_values(gi, ci, &mut reader) {
                    Ok(v) => numbers(&v, lg.cycle_count),
                    Err(e) => Err(format!("cannot be decoded: {e}")),
                }
            };
            raw.signals.push(Signal {
                name: format!("{gname}/{}", name.trim()),
                values,
                unit: ch.unit.clone(),
                time: TimeBase::Unstated,
            });
        }
        if let Some(m) = master {
            for (i, s) in raw.signals.iter_mut().enumerate().skip(first) {
                if i != m {
                    s.time = TimeBase::Master(m);
                }
            }
        }
    }
    Ok(raw)
}

/// The file's bytes as the crate reads them: every range inside them, or an error (the
/// crate trusts the links it follows; here a link past the end is an error, not a panic).
struct Slice<'a>(&'a [u8]);

impl ByteRangeReader for Slice<'_> {
    type Error = mdf4_rs::Error;

    fn read_range(&mut self, offset: u64, length: u64) -> Result<Vec<u8>, mdf4_rs::Error> {
        usize::try_from(offset)
            .ok()
            .zip(usize::try_from(length).ok())
            .and_then(|(at, n)| self.0.get(at..at.checked_add(n)?))
            .map(<[u8]>::to_vec)
            .ok_or_else(|| {
                mdf4_rs::Error::BlockSerializationError(format!(
                    "a block of {length} bytes at byte {offset} runs past the end of the file \
                     ({} bytes)",
                    self.0.len()
                ))
            })
    }
}

/// The header block's comment (an MD block's XML or a TX block's text), empty if none.
fn header_comment(bytes: &[u8]) -> String {
    use mdf4_rs::blocks::{BlockParse, MetadataBlock, TextBlock};
    let Some(at) = layout::link(bytes, 64, 5).and_then(|a| usize::try_from(a).ok()) else {
        return String::new();
    };
    let Some(len) = layout::block_len(bytes, at as u64) else {
        return String::new();
    };
    let Some(block) = bytes.get(at..at + len).filter(|_| at > 0) else {
        return String::new();
    };
    match &block[..4] {
        b"##MD" => MetadataBlock::from_bytes(block)
            .map(|b| b.xml)
            .unwrap_or_default(),
        b"##TX" => TextBlock::from_bytes(block)
            .map(|b| b.text)
            .unwrap_or_default(),
        _ => String::new(),
    }
}

/// Physical values as numbers, as many as the group declares records; an invalid sample
/// (invalidation bit) or a text value makes the signal unusable, with the reason.
fn numbers(v: &[Option<DecodedValue>], records: u64) -> Result<Vec<f64>, String> {
    if (v.len() as u64) < records {
        return Err(format!(
            "its group declares {records} records but its data blocks hold {} (truncated file?)",
            v.len()
        ));
    }
    v.iter()
        .take(records as usize)
        .enumerate()
        .map(|(k, x)| match x {
            Some(DecodedValue::Float(f)) => Ok(*f),
            Some(DecodedValue::SignedInteger(i)) => Ok(*i as f64),
            Some(DecodedValue::UnsignedInteger(u)) => Ok(*u as f64),
            Some(DecodedValue::String(_)) => Err("is a text channel, not numbers".to_string()),
            Some(_) => Err("is not a numeric channel".to_string()),
            None => Err(format!("sample {} is marked invalid in the file", k + 1)),
        })
        .collect()
}

/// `<e name="KEY">VALUE</e>` entries of an MDF4 comment's XML, in order, XML entities
/// decoded; entries that cannot be metadata lines are left out.
fn common_properties(xml: &str) -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = Vec::new();
    let mut rest = xml;
    while let Some(i) = rest.find("<e name=\"") {
        rest = &rest[i + 9..];
        let Some(q) = rest.find('"') else { break };
        let key = unescape(&rest[..q]);
        let Some(gt) = rest[q..].find('>') else { break };
        let body = &rest[q + gt + 1..];
        let Some(end) = body.find("</e>") else { break };
        let value = unescape(&body[..end]);
        rest = &body[end..];
        let (k, v) = (key.trim(), value.trim());
        if k.is_empty() || k.contains('=') || k.contains(['\n', '\r']) || v.contains(['\n', '\r']) {
            continue;
        }
        if !out.iter().any(|(ok, _)| ok == k) {
            out.push((k.to_string(), v.to_string()));
        }
    }
    out
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn common_properties_are_read_in_order_with_entities() {
        let xml = r#"<HDcomment><TX>x</TX><common_properties><e name="rig">A &amp; B</e><e name="valve" type="integer">-1</e><e name="bad=key">1</e><e name="rig">again</e></common_properties></HDcomment>"#;
        assert_eq!(
            common_properties(xml),
            vec![
                ("rig".to_string(), "A & B".to_string()),
                ("valve".to_string(), "-1".to_string())
            ]
        );
        assert!(common_properties("<e name=\"open").is_empty());
    }
}
