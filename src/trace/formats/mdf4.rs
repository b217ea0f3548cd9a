//! ASAM MDF4 files, read with the `mdf4-rs` crate (0.3.0: the newest release that builds
//! on Rust 1.95; 0.4–0.6 need 1.97).
//!
//! The crate walks data groups, channel groups and channels, decodes records (also data
//! lists and, with its `compression` feature, DZ blocks) and applies the channels'
//! conversions (linear, rational, algebraic, tables); its values are the physical ones.
//! Here each channel group's master channel (channel type master or virtual master,
//! synchronised on time) becomes the time base of that group's other channels; a group's
//! name is its acquisition name (`group/channel` in `--map`), or `groupN` (1-based)
//! without one. The header comment's `<common_properties>` entries (`<e name="rig">A</e>`)
//! are the trace's metadata, as asammdf and most loggers write them.

use super::{RawFile, Signal, TimeBase};
use crate::error::InputError;
use mdf4_rs::DecodedValue;
use std::path::Path;

/// Channel types of the MDF4 standard (CN block `cn_type`) that give a group's time.
const MASTER: u8 = 2;
const VIRTUAL_MASTER: u8 = 3;
/// `cn_sync_type` of a master synchronised on time.
const SYNC_TIME: u8 = 1;

pub(super) fn read(bytes: &[u8], path: &Path, source: &str) -> Result<RawFile, InputError> {
    // The identification and header blocks are 64 + 104 bytes; the crate indexes them
    // without a length check.
    if bytes.len() < 168 || &bytes[..3] != b"MDF" || bytes.get(8) != Some(&b'4') {
        return Err(InputError::for_file(
            source,
            "not an MDF4 file (no 'MDF' identification with version 4.x at byte 0)",
        ));
    }
    let p = path.to_str().ok_or_else(|| {
        InputError::for_file(
            source,
            "the MDF4 reader needs a UTF-8 path to open the file",
        )
    })?;
    let mdf = mdf4_rs::MDF::from_file(p)
        .map_err(|e| InputError::for_file(source, format!("not a readable MDF4 file: {e}")))?;
    let mut raw = RawFile {
        meta: common_properties(&header_comment(&mdf)),
        ..RawFile::default()
    };
    for (gi, g) in mdf.channel_groups().iter().enumerate() {
        let gname = g
            .name()
            .ok()
            .flatten()
            .map(|n| n.trim().to_string())
            .filter(|n| !n.is_empty())
            .unwrap_or_else(|| format!("group{}", gi + 1));
        let first = raw.signals.len();
        let mut master = None;
        for ch in g.channels() {
            let b = ch.block();
            let name = ch
                .name()
                .ok()
                .flatten()
                .unwrap_or_else(|| format!("channel{}", raw.signals.len() - first + 1));
            if (b.channel_type == MASTER || b.channel_type == VIRTUAL_MASTER)
                && b.sync_type == SYNC_TIME
                && master.is_none()
            {
                master = Some(raw.signals.len());
            }
            let values = match ch.values() {
                Ok(v) => numbers(&v),
                Err(e) => Err(format!("cannot be decoded: {e}")),
            };
            raw.signals.push(Signal {
                name: format!("{gname}/{}", name.trim()),
                values,
                unit: ch.unit().ok().flatten(),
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

/// The header block's comment (an MD block's XML or a TX block's text), empty if none.
fn header_comment(mdf: &mdf4_rs::MDF) -> String {
    use mdf4_rs::blocks::{BlockParse, MetadataBlock, TextBlock};
    let raw = mdf.raw();
    let Ok(at) = usize::try_from(raw.header.comment_addr) else {
        return String::new();
    };
    let Some(block) = raw.mmap.get(at..).filter(|b| at > 0 && b.len() >= 24) else {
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

/// Physical values as numbers; an invalid sample (invalidation bit) or a text value
/// makes the signal unusable, with the reason.
fn numbers(v: &[Option<DecodedValue>]) -> Result<Vec<f64>, String> {
    v.iter()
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
