//! Number formatting for the report and the summary: fixed rules, so that the same numbers
//! always give the same text.

/// `x` with `digits` significant digits, trailing zeros kept (`300.0`, `7.000e8`):
/// the one implementation is [`crate::numfmt::sig_zeros`], which also formats an
/// undetermined value; the batch report's tables use it under this name.
pub use crate::numfmt::sig_zeros as sig;

/// An optional number with [`sig`], empty text for `None`.
pub fn sig_opt(x: Option<f64>, digits: usize) -> String {
    x.map(|x| sig(x, digits)).unwrap_or_else(|| "n/a".into())
}

/// `x` rounded to 9 significant digits (for stored plot data: far below what a plot
/// resolves, and a third of the text).
pub fn round9(x: f64) -> f64 {
    if !x.is_finite() || x == 0.0 {
        return x;
    }
    format!("{x:.8e}").parse().unwrap_or(x)
}

/// A fraction as a percentage with two significant digits (`12 %`, `0.35 %`).
pub fn pct(f: f64) -> String {
    format!("{} %", sig(100.0 * f, 2))
}

/// A number for summary.csv: Rust's shortest round-trip form (`{:?}`: scientific for very
/// small or large magnitudes, `4e-5`, `7e8`...), empty for none/non-finite.
pub fn csv_num(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:?}"),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_keeps_the_digits_of_the_table() {
        assert_eq!(pct(0.1234), "12 %");
        assert_eq!(pct(0.01), "1.0 %");
        assert_eq!(sig_opt(None, 3), "n/a");
    }
}
