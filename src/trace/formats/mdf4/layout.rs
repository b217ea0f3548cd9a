//! The block links of an MDF4 file, walked and checked before the crate follows them.
//!
//! `mdf4-rs` 0.3.0 follows every link it reads: a data group at `u64::MAX`, a channel
//! whose next link points past the end, a chain that loops back on itself or a channel
//! group of 0-byte records over a data block make it panic (an out-of-range slice, a
//! division by zero) or run for ever. Here each link of the chains it walks (data groups,
//! channel groups, channels, data blocks) must point inside the file at a block of the
//! kind the standard puts there, each block is visited once, and what decoding will cost
//! (inflated DZ blocks, one decoded value per record and channel) is taken from the
//! reader's [`Budget`] first. The crate is then given a view of the file it can read
//! ([`Layout::view`]): DZ blocks inflated into plain DT blocks, a 4.0x version as 4.10.
//!
//! Block layouts (ASAM MDF 4.1): every block starts with a 24-byte header (`##XX` id, 4
//! reserved bytes, the block's length and its link count, u64 little endian), then its
//! links (u64 each), then its data. The crate reads each block kind at a fixed size (DG
//! 64 bytes, CG 104, CN 160), so each must be at least that long.

use super::super::guard::Budget;
use std::collections::HashSet;

const HEADER: u64 = 24;
const DG_SIZE: u64 = 64;
const CG_SIZE: u64 = 104;
const CN_SIZE: u64 = 160;
/// A DZ block's fixed part: its header, then its original block type, zip type, zip
/// parameter, original and compressed lengths.
const DZ_FIXED: u64 = 48;

/// Bytes one decoded value costs while the crate and this reader hold it: the crate's
/// `Option<DecodedValue>` and the f64 kept.
const VALUE_BYTES: usize = std::mem::size_of::<Option<mdf4_rs::DecodedValue>>() + 8;

/// What the crate will find, in its order, and the changes its view of the file needs.
#[derive(Debug)]
pub(super) struct Layout {
    /// Channel groups, data group by data group.
    pub groups: Vec<Group>,
    /// The version to hand over as 4.10 (a 4.00–4.09 file).
    old_version: bool,
    /// DZ blocks inflated: where the link to each is, and the inflated data.
    inflated: Vec<(usize, Vec<u8>)>,
}

/// A channel group as the file links it.
#[derive(Debug)]
pub(super) struct Group {
    /// Records the group declares (`cg_cycle_count`).
    pub cycle_count: u64,
    /// Each channel's type and synchronisation type, in chain order.
    pub channels: Vec<Channel>,
}

/// A channel's `cn_type` and `cn_sync_type`, which the crate's index does not keep.
#[derive(Debug, Clone, Copy)]
pub(super) struct Channel {
    pub channel_type: u8,
    pub sync_type: u8,
}

/// The `i`-th link of the block at `at`, if the block holds it inside `b`.
pub(super) fn link(b: &[u8], at: u64, i: u64) -> Option<u64> {
    u64_at(b, at.checked_add(HEADER)?.checked_add(i.checked_mul(8)?)?)
}

/// The length a block's header declares, if the block lies inside `b`.
pub(super) fn block_len(b: &[u8], at: u64) -> Option<usize> {
    let len = u64_at(b, at.checked_add(8)?)?;
    let end = at.checked_add(len)?;
    (len >= HEADER && end <= b.len() as u64).then_some(len as usize)
}

fn u64_at(b: &[u8], at: u64) -> Option<u64> {
    let at = usize::try_from(at).ok()?;
    let s = b.get(at..at.checked_add(8)?)?;
    Some(u64::from_le_bytes(s.try_into().ok()?))
}

fn u32_at(b: &[u8], at: u64) -> Option<u32> {
    let at = usize::try_from(at).ok()?;
    let s = b.get(at..at.checked_add(4)?)?;
    Some(u32::from_le_bytes(s.try_into().ok()?))
}

fn u8_at(b: &[u8], at: u64) -> Option<u8> {
    b.get(usize::try_from(at).ok()?).copied()
}

/// The walk over one file's blocks.
struct Walk<'a> {
    b: &'a [u8],
    seen: HashSet<u64>,
}

impl Walk<'_> {
    /// The block at `at`, which the link `what` names: inside the file, at least `min`
    /// bytes long, one of the kinds `ids`, and not visited before. Its id and length.
    fn block(
        &mut self,
        at: u64,
        ids: &[&str],
        min: u64,
        what: &str,
    ) -> Result<(String, u64), String> {
        let len = self.b.len() as u64;
        let end = at.checked_add(HEADER).filter(|&e| at >= 64 && e <= len);
        if end.is_none() {
            return Err(format!(
                "{what} links to byte {at}, outside the file ({len} bytes; damaged or truncated?)"
            ));
        }
        let id = String::from_utf8_lossy(&self.b[at as usize..at as usize + 4]).into_owned();
        if !ids.iter().any(|i| id == format!("##{i}")) {
            return Err(format!(
                "{what} links to byte {at}, where a {} block belongs but '{}' is (damaged file?)",
                ids.join("/"),
                crate::trace::show(&id)
            ));
        }
        let blen = u64_at(self.b, at + 8).unwrap_or(0);
        if blen < min.max(HEADER) || at.checked_add(blen).is_none_or(|e| e > len) {
            return Err(format!(
                "the {id} block at byte {at} declares {blen} bytes, which {} (damaged or \
                 truncated file?)",
                if blen < min.max(HEADER) {
                    format!("is shorter than its {} fixed bytes", min.max(HEADER))
                } else {
                    format!("run past the end of the file ({len} bytes)")
                }
            ));
        }
        if !self.seen.insert(at) {
            return Err(format!(
                "{what} links back to the {id} block at byte {at}: the file's links loop \
                 (damaged file)"
            ));
        }
        Ok((id, blen))
    }

    /// The `i`-th link of the block at `at` (checked inside the file by [`Walk::block`]).
    fn link(&self, at: u64, i: u64) -> u64 {
        link(self.b, at, i).unwrap_or(0)
    }
}

impl Layout {
    /// Walks the file's links (see the module docs); an error names what is wrong.
    pub fn of(b: &[u8]) -> Result<Layout, String> {
        let old_version = identification(b)?;
        let mut w = Walk {
            b,
            seen: HashSet::new(),
        };
        let mut budget = Budget::new();
        w.block(64, &["HD"], 104, "the identification block")
            .map_err(|e| format!("not a readable MDF4 file: {e}"))?;
        let mut groups = Vec::new();
        let mut inflated = Vec::new();
        let mut dg = w.link(64, 0);
        let mut what = "the header's first data group".to_string();
        while dg != 0 {
            w.block(dg, &["DG"], DG_SIZE, &what)?;
            let record_id = u64::from(u8_at(b, dg + 56).unwrap_or(0));
            let data = data_chain(&mut w, dg, &mut inflated, &mut budget)?;
            let mut cg = w.link(dg, 1);
            let mut cg_what = format!("the data group at byte {dg}");
            let first = groups.len();
            while cg != 0 {
                w.block(cg, &["CG"], CG_SIZE, &cg_what)?;
                let group = channel_group(&mut w, cg)?;
                let record = record_id
                    + u64::from(u32_at(b, cg + 96).unwrap_or(0))
                    + u64::from(u32_at(b, cg + 100).unwrap_or(0));
                if data > 0 && record == 0 {
                    return Err(format!(
                        "the channel group at byte {cg} has records of 0 bytes over {data} bytes \
                         of data (damaged file)"
                    ));
                }
                if data > 0 {
                    let what = format!("the values of the channel group at byte {cg}");
                    let values = (data / record).saturating_mul(group.channels.len() as u64);
                    budget.take_items(values, VALUE_BYTES, &what)?;
                }
                groups.push(group);
                cg_what = format!("the channel group at byte {cg}");
                cg = w.link(cg, 0);
            }
            if groups.len() - first > 1 {
                return Err(format!(
                    "the data group at byte {dg} holds {} channel groups (an unsorted file), \
                     which this reader does not read; sort it first (asammdf: \
                     MDF(file).save(new))",
                    groups.len() - first
                ));
            }
            what = format!("the data group at byte {dg}");
            dg = w.link(dg, 0);
        }
        Ok(Layout {
            groups,
            old_version,
            inflated,
        })
    }

    /// The bytes the crate is given: the file itself, or a copy whose version reads 4.10
    /// and whose DZ blocks are inflated into DT blocks appended at its end (the links
    /// to them moved there).
    pub fn view<'a>(&self, b: &'a [u8]) -> std::borrow::Cow<'a, [u8]> {
        if !self.old_version && self.inflated.is_empty() {
            return std::borrow::Cow::Borrowed(b);
        }
        let extra: usize = self.inflated.iter().map(|(_, d)| d.len() + 32).sum();
        let mut v = Vec::with_capacity(b.len() + extra);
        v.extend_from_slice(b);
        if self.old_version {
            v[8..16].copy_from_slice(b"4.10    ");
        }
        for (link_at, data) in &self.inflated {
            while !v.len().is_multiple_of(8) {
                v.push(0);
            }
            let at = v.len() as u64;
            v[*link_at..*link_at + 8].copy_from_slice(&at.to_le_bytes());
            v.extend_from_slice(b"##DT\0\0\0\0");
            v.extend_from_slice(&(HEADER + data.len() as u64).to_le_bytes());
            v.extend_from_slice(&0u64.to_le_bytes());
            v.extend_from_slice(data);
        }
        std::borrow::Cow::Owned(v)
    }
}

/// Checks the identification block; `true` for a 4.00–4.09 file.
fn identification(b: &[u8]) -> Result<bool, String> {
    let not = "not an MDF4 file (no 'MDF' identification with version 4.x at byte 0)";
    if b.len() < 64 + 104 || !(b.starts_with(b"MDF     ") || b.starts_with(b"UnFinMF ")) {
        return Err(not.into());
    }
    let version = String::from_utf8_lossy(&b[8..16]);
    let version = version.trim_end_matches(['\0', ' ']);
    let minor = version
        .strip_prefix("4.")
        .and_then(|m| m.parse::<u16>().ok())
        .ok_or_else(|| format!("{not}; its version is '{}'", crate::trace::show(version)))?;
    Ok(minor < 10)
}

/// The channels of the channel group at `cg`.
fn channel_group(w: &mut Walk, cg: u64) -> Result<Group, String> {
    let b = w.b;
    let cycle_count = u64_at(b, cg + 80).unwrap_or(0);
    let mut channels = Vec::new();
    let mut cn = w.link(cg, 1);
    let mut what = format!("the channel group at byte {cg}");
    while cn != 0 {
        w.block(cn, &["CN"], CN_SIZE, &what)?;
        channels.push(Channel {
            channel_type: u8_at(b, cn + 88).unwrap_or(0),
            sync_type: u8_at(b, cn + 89).unwrap_or(0),
        });
        what = format!("the channel at byte {cn}");
        cn = w.link(cn, 0);
    }
    Ok(Group {
        cycle_count,
        channels,
    })
}

/// Walks the data chain of the data group at `dg` (DT, DV, DZ, DL, HL blocks); each DZ
/// block is inflated into `inflated` with the place of the link to it. The bytes of
/// record data the chain holds.
fn data_chain(
    w: &mut Walk,
    dg: u64,
    inflated: &mut Vec<(usize, Vec<u8>)>,
    budget: &mut Budget,
) -> Result<u64, String> {
    let b = w.b;
    let mut total = 0u64;
    let mut at = w.link(dg, 2);
    let mut link_at = dg + HEADER + 16;
    let mut what = format!("the data group at byte {dg}");
    while at != 0 {
        let (id, len) = w.block(at, &["DT", "DV", "DZ", "DL", "HL"], HEADER, &what)?;
        match id.as_str() {
            "##DT" | "##DV" => {
                total = total.saturating_add(len - HEADER);
                at = 0;
            }
            "##DZ" => {
                let data = inflate(b, at, len, budget)?;
                total = total.saturating_add(data.len() as u64);
                inflated.push((link_at as usize, data));
                at = 0;
            }
            "##DL" => {
                let links = u64_at(b, at + 16).unwrap_or(0);
                if links == 0 || links.saturating_mul(8).saturating_add(HEADER) > len {
                    return Err(format!(
                        "the data list at byte {at} declares {links} links in {len} bytes \
                         (damaged file)"
                    ));
                }
                for i in 1..links {
                    let frag = w.link(at, i);
                    if frag == 0 {
                        continue;
                    }
                    let fwhat = format!("the data list at byte {at}");
                    let (fid, flen) = w.block(frag, &["DT", "DV", "DZ"], HEADER, &fwhat)?;
                    if fid == "##DZ" {
                        let data = inflate(b, frag, flen, budget)?;
                        total = total.saturating_add(data.len() as u64);
                        inflated.push(((at + HEADER + 8 * i) as usize, data));
                    } else {
                        total = total.saturating_add(flen - HEADER);
                    }
                }
                what = format!("the data list at byte {at}");
                link_at = at + HEADER;
                at = w.link(at, 0);
            }
            _ => {
                // HL: its first link is the data list it heads.
                what = format!("the header list at byte {at}");
                link_at = at + HEADER;
                at = w.link(at, 0);
            }
        }
    }
    Ok(total)
}

/// The data of the DZ block at `at` (`len` bytes), inflated within the budget, checked
/// against the length it declares, and transposed back if it was stored transposed.
fn inflate(b: &[u8], at: u64, len: u64, budget: &mut Budget) -> Result<Vec<u8>, String> {
    let dz = &b[at as usize..(at + len) as usize];
    let damaged = |why: String| format!("the compressed (DZ) block at byte {at}: {why}");
    if len < DZ_FIXED {
        return Err(damaged(format!(
            "{len} bytes, shorter than its {DZ_FIXED} fixed bytes"
        )));
    }
    let org_type = &dz[24..26];
    if org_type != b"DT" && org_type != b"DV" {
        return Err(damaged(format!(
            "it holds a '{}' block, where record data belongs",
            String::from_utf8_lossy(org_type)
        )));
    }
    let zip_type = dz[26];
    let columns = u32::from_le_bytes(dz[28..32].try_into().expect("4 bytes")) as usize;
    let org_len = u64::from_le_bytes(dz[32..40].try_into().expect("8 bytes"));
    let data_len = u64::from_le_bytes(dz[40..48].try_into().expect("8 bytes"));
    if data_len > len - DZ_FIXED {
        return Err(damaged(format!(
            "{data_len} compressed bytes declared in a block of {len} (damaged file)"
        )));
    }
    budget
        .take_items(org_len, 1, &format!("the compressed block at byte {at}"))
        .map_err(damaged)?;
    let zipped = &dz[DZ_FIXED as usize..(DZ_FIXED + data_len) as usize];
    // The inflater stops at the declared size: a block that inflates further is damaged.
    let data = match super::super::guard::inflate_zlib(zipped, org_len as usize).map_err(damaged)? {
        (data, true) if data.len() as u64 == org_len => data,
        (data, _) => {
            return Err(damaged(format!(
                "it inflates to {} bytes, not the {org_len} it declares (damaged file)",
                if data.len() as u64 == org_len {
                    "more".to_string()
                } else {
                    data.len().to_string()
                }
            )))
        }
    };
    match zip_type {
        0 => Ok(data),
        1 if columns > 0 => Ok(untranspose(data, columns)),
        1 => Err(damaged("a transposition over 0 columns".into())),
        z => Err(damaged(format!(
            "zip type {z}, which is not deflate (0) or transposed deflate (1)"
        ))),
    }
}

/// Undoes the DZ transposition: the whole rows (`columns` bytes each) were stored column
/// by column; the bytes after the last whole row are stored as they were.
fn untranspose(data: Vec<u8>, columns: usize) -> Vec<u8> {
    let rows = data.len() / columns;
    let mut out = data.clone();
    for c in 0..columns {
        for r in 0..rows {
            out[r * columns + c] = data[c * rows + r];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn untransposing_restores_rows_and_keeps_the_tail() {
        // Three rows of four bytes stored column by column, then a tail of two bytes.
        let stored = vec![1, 5, 9, 2, 6, 10, 3, 7, 11, 4, 8, 12, 13, 14];
        assert_eq!(
            untranspose(stored, 4),
            vec![1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]
        );
    }

    #[test]
    fn versions_other_than_4x_are_refused_and_4_0x_is_handed_over_as_4_10() {
        let mut b = vec![0u8; 200];
        b[..16].copy_from_slice(b"MDF     4.00    ");
        assert_eq!(identification(&b), Ok(true));
        b[8..16].copy_from_slice(b"4.11    ");
        assert_eq!(identification(&b), Ok(false));
        b[8..16].copy_from_slice(b"3.30    ");
        assert!(identification(&b).unwrap_err().contains("'3.30'"));
    }
}
