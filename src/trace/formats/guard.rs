//! What every binary reader runs under: a byte budget checked before each allocation, and
//! a barrier that turns a panic inside a third-party parser into one line.
//!
//! The readers parse files that loggers wrote, copies that were cut or damaged, and
//! sometimes files made to hurt. A length field read from the file is a promise, not a
//! fact: a 146 kB MAT file can inflate to gigabytes, a TDMS lead-in can claim 2^62 bytes.
//! So every size a reader is about to allocate is first taken from a [`Budget`] of
//! [`MAX_DECODED_BYTES`] (docs/limits.md), and a refusal names that limit.
//!
//! The `tdms` and `mdf4-rs` crates index slices with offsets read from the file; a
//! damaged file can make them panic (an out-of-range link, a record size of 0). The
//! readers check what they can before the crate sees the bytes, and [`barrier`] catches
//! what is left, so that one bad file is one error line (and, in a batch, one error row),
//! never the end of the process.

use crate::error::InputError;
use crate::limits::MAX_DECODED_BYTES;
use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

/// Bytes a reader may still allocate for one file.
#[derive(Debug)]
pub(crate) struct Budget {
    left: usize,
}

impl Budget {
    /// The whole budget of one file, [`MAX_DECODED_BYTES`].
    pub fn new() -> Budget {
        Budget {
            left: MAX_DECODED_BYTES,
        }
    }

    /// Takes `bytes` for `what` (e.g. "the variable 'run'"), or says that the file asks
    /// for more than the limit allows.
    pub fn take(&mut self, bytes: usize, what: &str) -> Result<(), String> {
        if bytes > self.left {
            return Err(format!(
                "{what} needs {bytes} bytes, more than the {} MB a trace reader may decode \
                 from one file (a limit of pneuhyd, see docs/limits.md; a damaged length field \
                 or a decompression bomb?)",
                MAX_DECODED_BYTES >> 20
            ));
        }
        self.left -= bytes;
        Ok(())
    }

    /// Whether `bytes` more would still fit, for `what`, without taking them: a size the
    /// file declares for later, checked before the work that leads there.
    pub fn fits(&self, bytes: usize, what: &str) -> Result<(), String> {
        Budget { left: self.left }.take(bytes, what)
    }

    /// `count` items of `size` bytes each, for `what`, without overflow.
    pub fn take_items(&mut self, count: u64, size: usize, what: &str) -> Result<(), String> {
        let bytes = usize::try_from(count)
            .ok()
            .and_then(|c| c.checked_mul(size))
            .unwrap_or(usize::MAX);
        self.take(bytes, what)
    }
}

/// Inflates the zlib stream `data` into at most `size` bytes, allocated once (an
/// inflater that grows its buffer by doubling holds up to twice the limit). The bytes and
/// whether the stream ended within them; an error says why it does not inflate.
pub(crate) fn inflate_zlib(data: &[u8], size: usize) -> Result<(Vec<u8>, bool), String> {
    use flate2::{Decompress, FlushDecompress, Status};
    let mut out = Vec::with_capacity(size);
    let mut z = Decompress::new(true);
    loop {
        let (was_in, was_out) = (z.total_in(), out.len());
        let rest = &data[(z.total_in() as usize).min(data.len())..];
        let status = z
            .decompress_vec(rest, &mut out, FlushDecompress::Finish)
            .map_err(|e| format!("does not inflate ({e}); the file is damaged or truncated"))?;
        if status == Status::StreamEnd {
            return Ok((out, true));
        }
        if out.len() == size {
            return Ok((out, false));
        }
        if z.total_in() == was_in && out.len() == was_out {
            return Err("its compressed data ends early; the file is damaged or truncated".into());
        }
    }
}

thread_local! {
    /// Whether this thread is inside [`barrier`]: its panics are reported as a line of
    /// the error, not also printed by the panic hook.
    static INSIDE: Cell<bool> = const { Cell::new(false) };
}

/// Runs `read` (a reader of the format `format`, e.g. "MDF4") on the file `source`; a
/// panic inside it becomes "damaged or unsupported MDF4 file" with the panic's message.
pub(crate) fn barrier<T>(
    format: &str,
    crate_name: &str,
    source: &str,
    read: impl FnOnce() -> Result<T, InputError>,
) -> Result<T, InputError> {
    quiet_hook();
    let was = INSIDE.with(|i| i.replace(true));
    let r = catch_unwind(AssertUnwindSafe(read));
    INSIDE.with(|i| i.set(was));
    r.unwrap_or_else(|payload| {
        let why = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        let why = why.split_whitespace().collect::<Vec<_>>().join(" ");
        Err(InputError::for_file(
            source,
            format!("damaged or unsupported {format} file (the {crate_name} parser failed: {why})"),
        ))
    })
}

/// Installs, once, a panic hook that stays silent for panics inside [`barrier`] and
/// hands every other panic to the hook that was there before.
fn quiet_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let before = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !INSIDE.with(Cell::get) {
                before(info);
            }
        }));
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_budget_refuses_before_it_runs_out_and_names_the_limit() {
        let mut b = Budget::new();
        assert!(b.take(MAX_DECODED_BYTES - 10, "most").is_ok());
        let e = b.take(11, "the variable 'x'").unwrap_err();
        assert!(e.starts_with("the variable 'x' needs 11 bytes"), "{e}");
        assert!(e.contains("docs/limits.md"), "{e}");
        assert!(b.take_items(u64::MAX, 8, "all").is_err());
        assert!(b.fits(11, "x").is_err() && b.fits(10, "x").is_ok());
        assert!(b.take(10, "the rest").is_ok());
    }

    #[test]
    fn inflating_stops_at_the_size_and_says_whether_the_stream_ended() {
        let zipped = miniz_oxide::deflate::compress_to_vec_zlib(&[7u8; 1000], 6);
        let (all, ended) = inflate_zlib(&zipped, 1000).unwrap();
        assert!(ended && all == vec![7u8; 1000]);
        let (head, ended) = inflate_zlib(&zipped, 8).unwrap();
        assert!(!ended && head == vec![7u8; 8]);
        assert!(inflate_zlib(&zipped[..zipped.len() / 2], 1000).is_err());
        assert!(inflate_zlib(b"not zlib", 10).is_err());
    }

    #[test]
    fn a_panic_inside_the_barrier_is_one_line_naming_the_file() {
        let e = barrier("MDF4", "mdf4-rs", "x.mf4", || -> Result<(), InputError> {
            let v: Vec<u8> = Vec::new();
            let i = v.len() + 3;
            Err(InputError::new(format!("{}", v[i])))
        })
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("x.mf4: damaged or unsupported MDF4 file (the mdf4-rs parser failed:"),
            "{e}"
        );
        assert!(!e.contains('\n'));
        // Outside a barrier, errors pass through unchanged.
        let ok = barrier("TDMS", "tdms", "t.tdms", || Ok::<_, InputError>(7));
        assert_eq!(ok.unwrap(), 7);
    }
}
