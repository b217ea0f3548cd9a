//! Bounds on every size a user can ask for, in one place.
//!
//! A count from a flag or a file decides how much memory is allocated or how many
//! threads are started. Unbounded, a typo (`--close-ramp 1e9`, `--monte-carlo 1e19`)
//! aborts the process (an 8 TB allocation, a capacity overflow) instead of saying what is
//! wrong. Each limit is far above any real use and keeps the largest run of a command
//! under about 1 GB of memory (BENCHMARKS.md, "Limits"); a request beyond it is an
//! [`InputError`] (exit 2) that names the flag or the file and the limit.

use crate::error::InputError;

/// Most samples in one simulated or emulated trace (`t_end * rate_hz + 1`): 2000 s at
/// 1 kHz. A sample costs about 300 bytes while a run is written (state, output rows,
/// text), so this is about 0.6 GB at most.
pub const MAX_SAMPLES: usize = 2_000_000;

/// Most data rows in one trace file read by `fit` or `calibrate`, and in all traces of
/// one fit together (the fit holds residual vectors and Jacobians over every sample).
pub const MAX_TRACE_ROWS: usize = 1_000_000;

/// Largest trace, profile, experiment or rig file read, in bytes.
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

/// Most worker threads (`--jobs`).
pub const MAX_JOBS: usize = 256;

/// Most start points of a fit (`--multistart`).
pub const MAX_MULTISTART: usize = 1000;

/// Most Monte-Carlo rigs of a design check (`--monte-carlo`): about 1 ms each.
pub const MAX_MONTE_CARLO: usize = 100_000;

/// A count `n` given with `flag`, refused above `max`.
pub fn count(flag: &str, n: usize, max: usize) -> Result<usize, InputError> {
    if n > max {
        Err(InputError::new(format!(
            "{flag} {n}: at most {max} (a limit of pneuhyd, see docs/limits.md)"
        )))
    } else {
        Ok(n)
    }
}

/// The number of samples at `rate_hz` from 0 to `t_end`, refused above [`MAX_SAMPLES`];
/// `what` names the source of the times (a file and table, or a flag).
pub fn samples(what: &str, t_end: f64, rate_hz: f64) -> Result<usize, InputError> {
    let n = t_end * rate_hz + 1.0;
    if n.is_finite() && n <= MAX_SAMPLES as f64 {
        Ok(n as usize)
    } else {
        Err(InputError::new(format!(
            "{what}: t_end * rate_hz = {t_end:e} s * {rate_hz:e} Hz asks for more than \
             {MAX_SAMPLES} samples (a limit of pneuhyd, see docs/limits.md)"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_samples_are_refused_above_their_limit_with_the_flag_named() {
        assert_eq!(count("--jobs", 8, MAX_JOBS), Ok(8));
        let e = count("--jobs", 100_000, MAX_JOBS).unwrap_err();
        assert!(e.message.starts_with("--jobs 100000: at most 256"), "{e}");
        assert_eq!(samples("run", 3.0, 1000.0), Ok(3001));
        assert!(samples("run", 1e9, 1000.0).is_err());
        assert!(samples("run", f64::INFINITY, 1.0).is_err());
    }
}
