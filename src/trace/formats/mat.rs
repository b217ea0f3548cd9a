//! MATLAB `.mat` files, level 5 (what MATLAB writes with `-v6` and `-v7`, and
//! `scipy.io.savemat`), read by our own parser.
//!
//! Why not the `matfile` crate (0.5): it reads numeric arrays only and drops structures
//! and character arrays without a word. A lab's file is often `save run.mat run rig` with
//! `run` a struct of vectors, and a wrong variable (a string where the position should be)
//! must be named in the error, not reported as "missing". The level-5 layout is a short,
//! fixed format (a 128-byte header, then tagged data elements, zlib-compressed in v7), so
//! the parser is small; the inflating is `miniz_oxide`'s.
//!
//! What becomes of a variable: a real numeric vector (1×N or N×1, any numeric class or
//! logical) is a signal named by the variable; a 1×1 struct's fields are signals named
//! `struct/field` (nested structs likewise); numeric scalars and strings at either level
//! are also the trace's metadata (`valve = 1`, `rig = 'A'`). Everything else (matrices,
//! complex, cells, objects, sparse) is a signal that says what it is when a map names it.
//! Level-7.3 files are HDF5 and are refused with a hint to save with `-v7`.
//!
//! Every length in the file is checked before it is allocated: inflated variables and
//! decoded numbers are taken from the reader's [`Budget`] (docs/limits.md), field names
//! are at most [`MAX_FIELD_NAME`] bytes, and structs nest at most [`MAX_NESTING`] deep (the
//! parser recurses, and 20,000 levels would overflow its stack).

use super::guard::{inflate_zlib, Budget};
use super::{RawFile, Signal, TimeBase};
use crate::error::InputError;
use crate::limits::MAX_NESTING;
use crate::trace::show;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF16: u32 = 17;

const MX_CELL: u32 = 1;
const MX_STRUCT: u32 = 2;
const MX_OBJECT: u32 = 3;
const MX_CHAR: u32 = 4;
const MX_SPARSE: u32 = 5;

/// Longest struct field name, in bytes with its padding. MATLAB's names are at most 63
/// characters (`namelengthmax`), so MATLAB and scipy pad them to 32 or 64 bytes; a longer
/// one is damage, and a field-name table of one-byte names across a whole variable would
/// cost a `String` per byte.
const MAX_FIELD_NAME: usize = 256;

/// The size of a decoded field name besides its bytes (a `String` and its slot).
const NAME_OVERHEAD: usize = 48;

/// A decoded array.
enum Value {
    Numeric {
        dims: Vec<usize>,
        data: Vec<f64>,
        complex: bool,
    },
    Char {
        dims: Vec<usize>,
        text: String,
    },
    Struct {
        dims: Vec<usize>,
        fields: Vec<(String, Value)>,
    },
    Other(&'static str),
}

pub(super) fn read(bytes: &[u8], source: &str) -> Result<RawFile, InputError> {
    let fail = |why: String| InputError::for_file(source, why);
    if bytes.len() < 128 {
        return Err(fail(
            "not a MAT-file (shorter than its 128-byte header)".into(),
        ));
    }
    let text = String::from_utf8_lossy(&bytes[..116]);
    if text.starts_with("MATLAB 7.3") {
        return Err(fail(
            "a MATLAB 7.3 (HDF5) MAT-file, which is not read; save it with `save(..., '-v7')`"
                .into(),
        ));
    }
    let le = match &bytes[126..128] {
        b"IM" => true,
        b"MI" => false,
        _ => {
            return Err(fail(
                "not a level-5 MAT-file (no 'IM'/'MI' endian mark at byte 126; MATLAB v4 files are not read)"
                    .into(),
            ))
        }
    };
    let mut raw = RawFile::default();
    let mut budget = Budget::new();
    let mut r = Reader {
        b: &bytes[128..],
        at: 0,
        le,
    };
    while r.at < r.b.len() {
        let offset = 128 + r.at;
        let (ty, data) = r
            .element()
            .map_err(|why| fail(format!("damaged data element at byte {offset}: {why}")))?;
        let (name, value) = match ty {
            MI_MATRIX => matrix(data, le, 0, &mut budget),
            MI_COMPRESSED => {
                let inflated = inflate(data, le, &mut budget)
                    .map_err(|why| fail(format!("compressed variable at byte {offset}: {why}")))?;
                let mut inner = Reader {
                    b: &inflated,
                    at: 0,
                    le,
                };
                let (ty, data) = inner
                    .element()
                    .map_err(|why| fail(format!("damaged variable at byte {offset}: {why}")))?;
                if ty != MI_MATRIX {
                    continue;
                }
                matrix(data, le, 0, &mut budget)
            }
            _ => continue,
        }
        .map_err(|why| fail(format!("damaged variable at byte {offset}: {why}")))?;
        add(&mut raw, &name, value, 0);
    }
    Ok(raw)
}

/// A compressed variable inflated: the tag and array header at its start say how long
/// the variable is and how many numbers it holds, and both (the inflated bytes and the
/// decoded numbers) must fit the budget before the rest is inflated, so a bomb is refused
/// by what it declares; the inflater then stops at that length.
fn inflate(data: &[u8], le: bool, budget: &mut Budget) -> Result<Vec<u8>, String> {
    let (head, ended) = inflate_zlib(data, HEAD)?;
    if ended {
        return Ok(head);
    }
    let word = [head[4], head[5], head[6], head[7]];
    let n = if le {
        u32::from_le_bytes(word)
    } else {
        u32::from_be_bytes(word)
    };
    let size = n as usize + 8;
    budget.fits(
        size.saturating_add(declared_numbers(&head[8..], le).saturating_mul(8)),
        "inflating and decoding it",
    )?;
    budget.take(size, "inflating it")?;
    match inflate_zlib(data, size)? {
        (all, true) => Ok(all),
        (_, false) => Err(format!(
            "inflates to more than the {size} bytes its tag declares (damaged file)"
        )),
    }
}

/// Bytes of a compressed variable inflated first, for its tag and array header.
const HEAD: usize = 256;

/// The numbers a (possibly cut) miMATRIX header declares: the product of its dimensions
/// for a numeric class, else 0 (structs and text are charged as they are read).
fn declared_numbers(head: &[u8], le: bool) -> usize {
    let mut r = Reader { b: head, at: 0, le };
    let mut scratch = Budget::new();
    let (Ok((_, flags)), Ok((_, dims))) = (r.numbers(&mut scratch), r.numbers(&mut scratch)) else {
        return 0;
    };
    let class = flags.first().map_or(0, |w| *w as u32 & 0xff);
    if !(6..=15).contains(&class) {
        return 0;
    }
    dims.iter()
        .map(|&d| d.max(0.0) as usize)
        .fold(1usize, usize::saturating_mul)
}

/// Adds a variable (or struct field) as signals and metadata (see the module docs).
fn add(raw: &mut RawFile, name: &str, value: Value, depth: usize) {
    let key = name.rsplit('/').next().unwrap_or(name).to_string();
    let set_meta = |raw: &mut RawFile, v: String| {
        let ok = !key.is_empty() && !v.contains(['\n', '\r']) && !key.contains('=');
        if ok && !raw.meta.iter().any(|(k, _)| *k == key) {
            raw.meta.push((key.clone(), v.trim().to_string()));
        }
    };
    let values = match value {
        Value::Numeric { complex: true, .. } => Err("is complex, not a real vector".to_string()),
        Value::Numeric { dims, data, .. } => {
            if data.len() == 1 && data[0].is_finite() {
                set_meta(raw, data[0].to_string());
            }
            if is_vector(&dims) {
                Ok(data)
            } else {
                Err(format!("is a {} matrix, not a vector", dims_text(&dims)))
            }
        }
        Value::Char { dims, text } => {
            if dims.iter().filter(|&&d| d != 1).count() <= 1 {
                set_meta(raw, text.clone());
            }
            Err(format!(
                "is a string ('{}'), not a numeric vector",
                show(&text)
            ))
        }
        Value::Struct { dims, fields } if dims.iter().all(|&d| d == 1) && depth < 8 => {
            for (f, v) in fields {
                add(raw, &format!("{name}/{f}"), v, depth + 1);
            }
            return;
        }
        Value::Struct { dims, .. } => Err(format!(
            "is a {} struct array, not a numeric vector",
            dims_text(&dims)
        )),
        Value::Other(what) => Err(format!("is {what}, not a numeric vector")),
    };
    raw.signals.push(Signal {
        name: name.to_string(),
        values,
        unit: None,
        time: TimeBase::Unstated,
    });
}

fn is_vector(dims: &[usize]) -> bool {
    dims.iter().filter(|&&d| d != 1).count() <= 1
}

fn dims_text(dims: &[usize]) -> String {
    dims.iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join("×")
}

/// A cursor over data elements.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
    le: bool,
}

impl<'a> Reader<'a> {
    fn u32_at(&self, at: usize) -> Result<u32, String> {
        let s = self
            .b
            .get(at..at + 4)
            .ok_or("the file ends inside an element tag")?;
        let a = [s[0], s[1], s[2], s[3]];
        Ok(if self.le {
            u32::from_le_bytes(a)
        } else {
            u32::from_be_bytes(a)
        })
    }

    /// The next element: its type and data (small elements unpacked, padding skipped).
    fn element(&mut self) -> Result<(u32, &'a [u8]), String> {
        let first = self.u32_at(self.at)?;
        // Small data element: size in the upper half of the first word, data in the second.
        let (ty, n, start, step) = if first >> 16 != 0 {
            let n = (first >> 16) as usize;
            if n > 4 {
                return Err(format!("small element of {n} bytes (at most 4)"));
            }
            (first & 0xffff, n, self.at + 4, 8)
        } else {
            let n = self.u32_at(self.at + 4)? as usize;
            let padded = if first == MI_COMPRESSED {
                n
            } else {
                n.div_ceil(8) * 8
            };
            (first, n, self.at + 8, 8 + padded)
        };
        let data = self.b.get(start..start + n).ok_or_else(|| {
            format!(
                "an element of {n} bytes but only {} left (truncated file?)",
                self.b.len().saturating_sub(start)
            )
        })?;
        self.at = (self.at + step).min(self.b.len());
        Ok((ty, data))
    }

    fn numbers(&mut self, budget: &mut Budget) -> Result<(u32, Vec<f64>), String> {
        let (ty, d) = self.element()?;
        Ok((ty, decode(ty, d, self.le, budget)?))
    }
}

/// Numbers of a numeric element of type `ty`, each taken from the budget as an f64.
fn decode(ty: u32, d: &[u8], le: bool, budget: &mut Budget) -> Result<Vec<f64>, String> {
    macro_rules! each {
        ($t:ty) => {{
            const N: usize = std::mem::size_of::<$t>();
            budget.take_items((d.len() / N) as u64, 8, "decoding its numbers")?;
            d.chunks_exact(N)
                .map(|c| {
                    let a: [u8; N] = c.try_into().expect("chunk of N bytes");
                    (if le {
                        <$t>::from_le_bytes(a)
                    } else {
                        <$t>::from_be_bytes(a)
                    }) as f64
                })
                .collect()
        }};
    }
    Ok(match ty {
        MI_INT8 => each!(i8),
        MI_UINT8 => each!(u8),
        MI_INT16 => each!(i16),
        MI_UINT16 => each!(u16),
        MI_INT32 => each!(i32),
        MI_UINT32 => each!(u32),
        MI_SINGLE => each!(f32),
        MI_DOUBLE => each!(f64),
        MI_INT64 => each!(i64),
        MI_UINT64 => each!(u64),
        other => return Err(format!("data of element type {other} where numbers belong")),
    })
}

/// Decodes an miMATRIX element's data: its name and value. `depth` counts the structs
/// it is nested in.
fn matrix(
    d: &[u8],
    le: bool,
    depth: usize,
    budget: &mut Budget,
) -> Result<(String, Value), String> {
    if d.is_empty() {
        return Ok((String::new(), Value::Other("an empty array")));
    }
    if depth > MAX_NESTING {
        return Err(format!(
            "structs nested more than {MAX_NESTING} levels deep (a limit of pneuhyd, see \
             docs/limits.md)"
        ));
    }
    let mut r = Reader { b: d, at: 0, le };
    let (_, flags) = r.numbers(budget)?;
    let word = *flags.first().ok_or("no array flags")? as u32;
    let class = word & 0xff;
    let complex = word & 0x0800 != 0;
    let (_, dims) = r.numbers(budget)?;
    let dims: Vec<usize> = dims.iter().map(|&x| x.max(0.0) as usize).collect();
    let count = dims
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .ok_or("dimensions whose product overflows")?;
    let (_, name) = r.element()?;
    budget.take(name.len().saturating_mul(3), "its name")?;
    let name = String::from_utf8_lossy(name).into_owned();
    let value = match class {
        MX_CHAR => {
            let (ty, data) = r.element()?;
            budget.take(data.len().saturating_mul(3), "its text")?;
            let text = match ty {
                MI_UTF16 | MI_UINT16 => {
                    let units: Vec<u16> = decode(MI_UINT16, data, le, budget)?
                        .into_iter()
                        .map(|x| x as u16)
                        .collect();
                    String::from_utf16_lossy(&units)
                }
                _ => String::from_utf8_lossy(data).into_owned(),
            };
            Value::Char { dims, text }
        }
        MX_STRUCT => {
            let (_, len) = r.numbers(budget)?;
            let len = *len.first().ok_or("no field name length")? as usize;
            if len > MAX_FIELD_NAME {
                return Err(format!(
                    "field names of {len} bytes (MATLAB writes at most 64, this reader takes \
                     {MAX_FIELD_NAME})"
                ));
            }
            let (_, names) = r.element()?;
            if let Some(n) = names.len().checked_div(len) {
                budget.take_items(n as u64, NAME_OVERHEAD + len, "its field names")?;
            }
            let names: Vec<String> = if len == 0 {
                vec![]
            } else {
                names
                    .chunks(len)
                    .map(|c| {
                        let end = c.iter().position(|&b| b == 0).unwrap_or(c.len());
                        String::from_utf8_lossy(&c[..end]).into_owned()
                    })
                    .collect()
            };
            if count != 1 {
                Value::Struct {
                    dims,
                    fields: vec![],
                }
            } else {
                let mut fields = Vec::new();
                for f in names {
                    let (ty, data) = r.element()?;
                    if ty != MI_MATRIX {
                        return Err(format!("field '{}' is not an array", show(&f)));
                    }
                    fields.push((f, matrix(data, le, depth + 1, budget)?.1));
                }
                Value::Struct { dims, fields }
            }
        }
        MX_CELL => Value::Other("a cell array"),
        MX_OBJECT => Value::Other("an object"),
        MX_SPARSE => Value::Other("a sparse matrix"),
        6..=15 => {
            let (_, data) = r.numbers(budget)?;
            if data.len() != count {
                return Err(format!(
                    "variable '{}' has {} values for dimensions {}",
                    show(&name),
                    data.len(),
                    dims_text(&dims)
                ));
            }
            Value::Numeric {
                dims,
                data,
                complex,
            }
        }
        _ => Value::Other("an array of an unsupported class"),
    };
    Ok((name, value))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn garbage_and_other_versions_are_refused_with_a_reason() {
        let e = read(b"short", "x.mat").unwrap_err();
        assert!(e.to_string().starts_with("x.mat: not a MAT-file"), "{e}");
        let mut h = vec![b' '; 128];
        h[..10].copy_from_slice(b"MATLAB 7.3");
        assert!(read(&h, "x.mat").unwrap_err().to_string().contains("HDF5"));
        h[..10].copy_from_slice(b"MATLAB 5.0");
        assert!(read(&h, "x.mat")
            .unwrap_err()
            .to_string()
            .contains("level-5"));
        h[126..].copy_from_slice(b"IM");
        assert!(read(&h, "x.mat").unwrap().signals.is_empty());
        // A tag that promises more bytes than there are.
        h.extend_from_slice(&[14, 0, 0, 0, 0, 1, 0, 0, 1, 2]);
        let e = read(&h, "x.mat").unwrap_err();
        assert!(e.to_string().contains("truncated"), "{e}");
    }
}
