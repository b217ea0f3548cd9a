//! Number formatting for the report and the summary: fixed rules, so that the same numbers
//! always give the same text.

/// `x` with `digits` significant digits: plain notation for 1e-3 <= |x| < 1e5, otherwise
/// scientific (`7.012e8`); `0` for zero, `n/a` for non-finite values.
pub fn sig(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return "n/a".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let digits = digits.max(1);
    let mag = x.abs().log10().floor() as i32;
    if (-3..5).contains(&mag) {
        let decimals = (digits as i32 - 1 - mag).max(0) as usize;
        let s = format!("{x:.decimals$}");
        // Rounding can carry into a new digit (9.9996 -> 10.000): one decimal fewer.
        let r: f64 = s.parse().unwrap_or(x);
        if r != 0.0 && r.abs().log10().floor() as i32 > mag && decimals > 0 {
            return format!("{x:.prec$}", prec = decimals - 1);
        }
        s
    } else {
        format!("{x:.prec$e}", prec = digits - 1)
    }
}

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
    fn significant_digits() {
        assert_eq!(sig(300.0, 4), "300.0");
        assert_eq!(sig(7.0e8, 4), "7.000e8");
        assert_eq!(sig(4.0e-5, 3), "4.00e-5");
        assert_eq!(sig(0.0123456, 3), "0.0123");
        assert_eq!(sig(-12.345, 3), "-12.3");
        assert_eq!(sig(9.9996, 4), "10.00");
        assert_eq!(sig(0.0099996, 3), "0.0100");
        assert_eq!(sig(12345.0, 3), "12345");
        assert_eq!(sig(f64::INFINITY, 4), "n/a");
        assert_eq!(pct(0.1234), "12 %");
    }
}
