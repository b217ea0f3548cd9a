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

/// Most `samples × (free parameters + 3)` of one fit (all its traces together). A fit
/// holds, per sample, its replayed states and residuals (about 0.6 kB) and a Jacobian
/// column and its finite-difference runs per free parameter (about 0.23 kB each); this
/// keeps one fit under about 0.8 GB (0.81 GB at 500,000 samples with 3 free parameters; in
/// BENCHMARKS.md, "Limits"). A batch runs `--jobs` fits at a time.
pub const MAX_FIT_WORK: usize = 3_000_000;

/// Longest span of one trace read by `fit` or `calibrate`, in seconds (1,000,000 rows at
/// 1 kHz). A replay steps through a trace at most 50 ms at a time whatever its samples,
/// so a few rows with absurd times (20,000 s) would cost a fit hours.
pub const MAX_TRACE_SECONDS: f64 = 1000.0;

/// Largest trace, profile, experiment or rig file read, in bytes.
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

/// Most bytes a binary trace reader (TDMS, MDF4, MAT) may hold besides the file itself:
/// inflated data (MAT v7 variables, MDF4 DZ blocks), decoded values (8 bytes each, more in
/// the MDF4 crate's decoded form) and the parser's index of the file (the TDMS crate's
/// chunk positions). Each is checked against what is left *before* it is allocated, so a
/// 146 kB decompression bomb or a damaged length field is refused with this limit named
/// instead of taking gigabytes first. 1,000,000 rows of 20 double channels need 160 MB.
pub const MAX_DECODED_BYTES: usize = 512 << 20;

/// Deepest nesting a binary trace reader follows (MAT structs within structs). A real
/// log nests two or three levels; a damaged or hostile file of 20,000 levels would
/// overflow the stack of a recursive parser.
pub const MAX_NESTING: usize = 32;

/// Most worker threads (`--jobs`).
pub const MAX_JOBS: usize = 256;

/// Most start points of a fit (`--multistart`).
pub const MAX_MULTISTART: usize = 1000;

/// Most timed repetitions of `bench --repeat`.
pub const MAX_REPEAT: usize = 100_000;

/// Most Monte-Carlo rigs of a design check (`--monte-carlo`): about 1 ms each.
pub const MAX_MONTE_CARLO: usize = 100_000;

/// Most runs `plan --runs` plans at once (each costs a refinement of ~25 candidates).
pub const MAX_PLAN_RUNS: usize = 20;

/// Most samples of one run `plan` evaluates (`--t-end` × `--rate-hz` + 1): 100 s at
/// 1 kHz. `plan` simulates its 144 candidate runs and their sensitivities, two at a time,
/// and refines the best; it takes about 80 µs and 1.5 kB per sample of a candidate
/// (measured: 20 s at 1 kHz in 5.7 s and 44 MB; 1000 s took 80 s and 1.56 GB), so this
/// keeps it under about 10 s and 0.2 GB.
pub const MAX_PLAN_SAMPLES: usize = 100_000;

/// The samples of one planned run, refused above [`MAX_PLAN_SAMPLES`] with both flags
/// and the budget named.
pub fn plan_samples(t_end: f64, rate_hz: f64) -> Result<usize, InputError> {
    let n = t_end * rate_hz + 1.0;
    if n.is_finite() && n <= MAX_PLAN_SAMPLES as f64 {
        Ok(n as usize)
    } else {
        Err(InputError::new(format!(
            "--t-end {t_end} s at --rate-hz {rate_hz} Hz: {n:.0} samples per candidate run, \
             more than the {MAX_PLAN_SAMPLES} that plan evaluates (a limit of pneuhyd that keeps \
             plan under about 10 s and 0.2 GB: it simulates 144 candidates with their \
             sensitivities, about 80 µs and 1.5 kB per sample; see docs/limits.md); plan \
             shorter runs or a lower rate"
        )))
    }
}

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

/// Refuses a fit of `samples` samples with `free` free parameters above [`MAX_FIT_WORK`].
pub fn fit_size(samples: usize, free: usize) -> Result<(), InputError> {
    let work = samples.saturating_mul(free.saturating_add(3));
    if work > MAX_FIT_WORK {
        Err(InputError::new(format!(
            "{samples} samples with {free} free parameters: a fit takes at most {} samples \
             with that many (samples x (free + 3) <= {MAX_FIT_WORK}, a limit of pneuhyd that \
             keeps a fit under about 0.8 GB, see docs/limits.md); fit fewer or shorter traces, \
             or decimate them",
            MAX_FIT_WORK / (free + 3)
        )))
    } else {
        Ok(())
    }
}

/// Most bytes of one fit's dense Jacobian: residual rows (samples × fitted channels of
/// all its traces) × columns (free parameters + one `y0` per trace) × 8 bytes. A joint
/// fit of many short traces grows as the square of their number here (1000 traces of 150
/// samples: 750,000 rows × 1001 columns, 6 GB), far inside [`MAX_FIT_WORK`]; a fit holds
/// about five such matrices at once (sensitivities, finite differences, the solver's
/// working copies: 200 such traces took 1.35 GB for a 0.24 GB Jacobian), so this keeps
/// the Jacobians of one fit under about 1 GB.
pub const MAX_JACOBIAN_BYTES: usize = 192 << 20;

/// Longest interval between samples that a replayed trace may hold, as a multiple of its
/// (lower) median interval, when it is also longer than [`GAP_MIN_S`]. A replay steps
/// through a gap at most 50 ms at a time, so a 1000 s hole in a 1 kHz log costs the fit
/// minutes for data that is not there; a logger that stalled that long recorded two runs.
pub const GAP_FACTOR: f64 = 1000.0;

/// A gap shorter than this is never refused (slow loggers, short traces).
pub const GAP_MIN_S: f64 = 1.0;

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

/// Longest design horizon, s: a design simulates every scenario to the horizon hundreds
/// of times, and the lock settles within a fraction of a second of the close, so a
/// horizon of minutes only adds locked waiting.
pub const MAX_DESIGN_HORIZON_S: f64 = 600.0;

/// Budget of a design's QP loop: scenarios × horizon, simulated seconds per pass over
/// the scenarios (33 scenarios of 600 s; a pass is repeated a few hundred times, so this
/// is about five minutes on two cores).
pub const MAX_DESIGN_SCENARIO_SECONDS: f64 = 20_000.0;

/// Budget of a design's Monte-Carlo check: draws × horizon, simulated seconds (100,000
/// draws of a 3 s horizon, about 100 s on two cores).
pub const MAX_MONTE_CARLO_SECONDS: f64 = 300_000.0;

/// Points per curve of a design's SVG plot: a curve with more samples is thinned to the
/// first, lowest, highest and last sample of each of [`PLOT_COLUMNS`] columns, which is
/// what a 1000-pixel plot can show (a 600 s horizon at 1 kHz made a 19 MB file).
pub const PLOT_COLUMNS: usize = 1000;

/// A design's budgets ([`MAX_DESIGN_SCENARIO_SECONDS`], [`MAX_MONTE_CARLO_SECONDS`]):
/// `scenarios` over `horizon` s and `draws` Monte-Carlo rigs, refused with the settings
/// that change them named (`` `horizon` ``, spelled by the front end).
pub fn design_work(scenarios: usize, horizon: f64, draws: usize) -> Result<(), InputError> {
    let loop_s = scenarios as f64 * horizon;
    if loop_s > MAX_DESIGN_SCENARIO_SECONDS {
        return Err(InputError::new(format!(
            "design: {scenarios} scenarios x `horizon` {horizon} s = {loop_s:.0} simulated s per \
             pass, above the budget of {MAX_DESIGN_SCENARIO_SECONDS:.0} s (a limit of pneuhyd, see \
             docs/limits.md): shorten `horizon` (the lock settles within a second of the close) \
             or narrow the uncertainty"
        )));
    }
    let mc_s = draws as f64 * horizon;
    if mc_s > MAX_MONTE_CARLO_SECONDS {
        return Err(InputError::new(format!(
            "`monte_carlo` {draws} x `horizon` {horizon} s = {mc_s:.0} simulated s, above the \
             budget of {MAX_MONTE_CARLO_SECONDS:.0} s (a limit of pneuhyd, see docs/limits.md): \
             at this horizon at most {} draws",
            (MAX_MONTE_CARLO_SECONDS / horizon).floor()
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_samples_are_refused_above_their_limit_with_the_flag_named() {
        assert_eq!(count("--jobs", 8, MAX_JOBS), Ok(8));
        let e = count("--jobs", 100_000, MAX_JOBS).unwrap_err();
        assert!(
            e.to_string().starts_with("--jobs 100000: at most 256"),
            "{e}"
        );
        assert_eq!(samples("run", 3.0, 1000.0), Ok(3001));
        assert!(samples("run", 1e9, 1000.0).is_err());
        assert!(samples("run", f64::INFINITY, 1.0).is_err());
        assert!(fit_size(500_000, 3).is_ok());
        let e = fit_size(500_001, 3).unwrap_err();
        assert!(e.to_string().contains("at most 500000 samples"), "{e}");
        assert!(fit_size(usize::MAX, usize::MAX).is_err());
    }
}
