//! The limits that need a whole trace to check: what a replay or a fit of these traces
//! would cost, refused before any work with the budget named. The budgets themselves are
//! constants of [`crate::limits`], which knows no traces (it sits below the readers that
//! use its sizes).

use super::{Channel, Trace};
use crate::error::InputError;
use crate::limits::{GAP_FACTOR, GAP_MIN_S, MAX_JACOBIAN_BYTES, MAX_TRACE_SECONDS};

/// Refuses, before any work, a fit of `traces` whose Jacobian would exceed
/// [`MAX_JACOBIAN_BYTES`], with the estimate and the budget named.
pub fn fit_memory(traces: &[Trace], free: usize) -> Result<(), InputError> {
    let rows: usize = traces
        .iter()
        .map(|t| {
            let channels = Channel::FITTED.iter().filter(|c| t.has(**c)).count();
            t.len().saturating_mul(channels)
        })
        .fold(0, usize::saturating_add);
    let columns = free.saturating_add(traces.len());
    let bytes = rows.saturating_mul(columns).saturating_mul(8);
    if bytes <= MAX_JACOBIAN_BYTES {
        return Ok(());
    }
    Err(InputError::new(format!(
        "{} traces, {rows} residual rows, {free} free parameters: the joint fit's Jacobian \
         would take {rows} x {columns} x 8 bytes = {} MB, more than the {} MB one fit may \
         hold (a limit of pneuhyd that keeps a fit under about 1 GB; a joint fit carries one \
         y0 column per trace, see docs/limits.md); fit fewer or shorter traces at once, or \
         split them into several groups",
        traces.len(),
        bytes >> 20,
        MAX_JACOBIAN_BYTES >> 20
    )))
}

/// Refuses a trace that a replay would spend unbounded work on: one spanning more than
/// [`MAX_TRACE_SECONDS`], or with a gap of more than [`GAP_FACTOR`] median intervals and
/// [`GAP_MIN_S`]. Checked where a trace is about to be fitted (`fit`, each trace of
/// `calibrate`), not by the reader: a trace file with such times is well formed.
pub fn replay_span(trace: &Trace) -> Result<(), InputError> {
    let t = &trace.time;
    let (Some(first), Some(last)) = (t.first(), t.last()) else {
        return Ok(());
    };
    if let Some((k, gap, median)) = long_gap(t) {
        return Err(InputError::new(format!(
            "{}: a gap of {gap:.6e} s between samples {k} and {} (t = {} s and {} s; {:.0} times \
             the median sample interval {median:.3e} s): a trace is one continuous recording; \
             split the file at the gap (see docs/limits.md)",
            trace.source,
            k + 1,
            t[k - 1],
            t[k],
            gap / median
        )));
    }
    let span = last - first;
    if span > MAX_TRACE_SECONDS {
        return Err(InputError::new(format!(
            "{}: the trace spans {span:.6e} s, more than the {MAX_TRACE_SECONDS} s that pneuhyd \
             replays (a limit, see docs/limits.md): are the times in seconds?",
            trace.source
        )));
    }
    Ok(())
}

/// The first sample (index `k`) that follows a gap longer than [`GAP_FACTOR`] median
/// intervals and [`GAP_MIN_S`], with the gap and the median.
fn long_gap(time: &[f64]) -> Option<(usize, f64, f64)> {
    if time.len() < 3 {
        return None;
    }
    let mut dts: Vec<f64> = time.windows(2).map(|w| w[1] - w[0]).collect();
    // The lower median: with two intervals, the short one is the sampling interval.
    let mid = (dts.len() - 1) / 2;
    let median = *dts.select_nth_unstable_by(mid, f64::total_cmp).1;
    let limit = (GAP_FACTOR * median).max(GAP_MIN_S);
    time.windows(2)
        .position(|w| w[1] - w[0] > limit)
        .map(|i| (i + 1, time[i + 1] - time[i], median))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fit_too_large_for_memory_and_a_trace_with_a_gap_are_refused() {
        // The Jacobian estimate: rows (samples x channels) x (free + traces) x 8 bytes.
        let short = |n: usize| {
            let mut t = Trace::new(
                "t.csv",
                (0..n).map(|k| k as f64 * 1e-3).collect(),
                vec![0.02; n],
            );
            t.p_h1 = Some(vec![Some(2e5); n]);
            t
        };
        assert!(fit_memory(&vec![short(150); 100], 3).is_ok());
        let e = fit_memory(&vec![short(150); 1000], 3)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("300000 x 1003 x 8 bytes = 2295 MB, more than the 192 MB"),
            "{e}"
        );
        assert!(fit_memory(&[short(500_000)], 3).is_ok());
        let trace = |time: Vec<f64>| Trace {
            source: "t.csv".into(),
            time,
            ..Default::default()
        };
        assert!(replay_span(&trace((0..2000).map(|k| k as f64 * 1e-3).collect())).is_ok());
        let e = replay_span(&trace(vec![0.0, 0.01, 20000.0])).unwrap_err();
        assert!(
            e.to_string()
                .contains("a gap of 1.999999e4 s between samples 2 and 3"),
            "{e}"
        );
        let e = replay_span(&trace((0..20).map(|k| k as f64 * 100.0).collect())).unwrap_err();
        assert!(e.to_string().contains("spans 1.900000e3 s"), "{e}");
    }
}
