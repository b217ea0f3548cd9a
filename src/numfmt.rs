//! Numbers as people read them: the one place that decides how many digits a value
//! shows, for the fit summary, the report and messages (FIT.json and summary.csv keep
//! full precision).
//!
//! The rules:
//! - a value with a standard error shows the digits the error supports: the error with
//!   two significant digits and the value to the same decimal place, then the relative
//!   error, as lmfit does: `260.006 ± 0.012 (0.0046 %)`;
//! - units that take an engineering prefix (Pa, N, m, s) get one, so the mantissa lies
//!   in [1, 1000): `900.3 ± 1.2 MPa`; compound units (m³, N s/m) stay SI with a power of
//!   ten;
//! - a value whose standard error is larger than the value itself is not rounded to
//!   the error (which would print `0 ± 0.20` for 4.0e-5): it shows two significant
//!   digits of its own and the error one, in the error's prefix, and says what that
//!   means: `4.0e-5 ± 0.2 m^3, undetermined` ([`undetermined`]);
//! - an interval shows enough digits for its ends to differ;
//! - zero is `0`, never `0.000000e0`; trailing zeros are dropped (except in
//!   [`sig_zeros`], the fixed-width form of the batch report's tables).
//!
//! Every place that rounds a value to its standard error goes through [`value_pm`],
//! [`value_to`] or [`value_pm_unit`], so the rule above holds everywhere at once.

/// `x` with at most `digits` significant digits, trailing zeros dropped: plain for
/// 1e-3 <= |x| < 1e6 (`260.01`, `0.0123`), otherwise `m.mme±x` (`5.2e-5`, `7e8`); `0`
/// for zero and `n/a` when not finite.
pub fn sig(x: f64, digits: usize) -> String {
    if !x.is_finite() {
        return "n/a".into();
    }
    if x == 0.0 {
        return "0".into();
    }
    let digits = digits.clamp(1, 17);
    // The exponent after rounding to `digits` (9.9996 to 4 digits is 10.00).
    let e = exponent_after_rounding(x, digits);
    if (-3..6).contains(&e) {
        let decimals = (digits as i32 - 1 - e).max(0) as usize;
        // More integer digits than significant ones: round them away too (505846 to two
        // digits is 510000, not 505846).
        let x = if e + 1 > digits as i32 {
            let unit = 10f64.powi(e + 1 - digits as i32);
            (x / unit).round() * unit
        } else {
            x
        };
        trim(&format!("{x:.decimals$}"))
    } else {
        scientific(x, digits)
    }
}

/// `x` with `digits` significant digits, trailing zeros **kept** (`300.0`, `7.000e8`,
/// `4.0e-5`): plain notation for 1e-3 <= |x| < 1e5, otherwise scientific; `0` for zero,
/// `n/a` when not finite. The columns of the batch report use it (the digits say how
/// precisely a number is known, `1.50` is not `1.5`), and so does an undetermined value.
pub fn sig_zeros(x: f64, digits: usize) -> String {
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

/// Whether a value is undetermined by its standard error: the error is larger than the
/// value (a zero value is never: `0 ± 0.5 N` is a friction known to be small). Such a
/// value is printed with its own digits, not rounded to the error (module docs).
pub fn undetermined(value: f64, stderr: f64) -> bool {
    value != 0.0 && value.is_finite() && stderr.is_finite() && stderr > value.abs()
}

/// An undetermined value and its error: two significant digits of the value, one of
/// the error (`4.0e-5 ± 0.2`).
fn undetermined_pm(value: f64, stderr: f64) -> String {
    format!("{} ± {}", sig_zeros(value, 2), sig(stderr, 1))
}

/// `x` to `decimals` decimal places (plain notation), trailing zeros kept: the value of a
/// `value ± stderr` pair, whose last digit is the error's.
fn fixed(x: f64, decimals: usize) -> String {
    let s = format!("{x:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".into()
    } else {
        s
    }
}

fn exponent_after_rounding(x: f64, digits: usize) -> i32 {
    let s = format!("{:.prec$e}", x.abs(), prec = digits - 1);
    s.split_once('e')
        .and_then(|(_, e)| e.parse().ok())
        .unwrap_or(0)
}

/// `5.2e-5`: Rust's scientific form with `digits` significant digits, mantissa zeros
/// trimmed.
fn scientific(x: f64, digits: usize) -> String {
    let s = format!("{x:.prec$e}", prec = digits.max(1) - 1);
    match s.split_once('e') {
        Some((m, e)) => format!("{}e{e}", trim(m)),
        None => s,
    }
}

/// Drops trailing zeros after a decimal point (and the point itself).
fn trim(s: &str) -> String {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s.to_string()
    }
}

/// The power of ten of the leading digit of `x` (`x` finite, non-zero).
fn magnitude(x: f64) -> i32 {
    exponent_after_rounding(x, 17)
}

/// Units that take an engineering prefix (a compound or powered unit does not: µm³ is
/// not 1e-6 m³).
const PREFIXABLE: [&str; 4] = ["Pa", "N", "m", "s"];

/// The engineering prefix for `x` in `unit`: (factor to divide by, prefix), so that the
/// mantissa lies in [1, 1000); (1, "") for units that take none.
pub fn prefix(x: f64, unit: &str) -> (f64, &'static str) {
    if !PREFIXABLE.contains(&unit) || !x.is_finite() || x == 0.0 {
        return (1.0, "");
    }
    const PREFIXES: [(i32, &str); 7] = [
        (9, "G"),
        (6, "M"),
        (3, "k"),
        (0, ""),
        (-3, "m"),
        (-6, "µ"),
        (-9, "n"),
    ];
    let e = magnitude(x);
    let (p, name) = PREFIXES
        .iter()
        .find(|(p, _)| e >= *p)
        .copied()
        .unwrap_or(PREFIXES[PREFIXES.len() - 1]);
    // A unit prefix past kilo on metres (Mm) or seconds (ks) helps nobody.
    if p > 0 && unit != "Pa" && unit != "N" {
        return (1.0, "");
    }
    (10f64.powi(p), name)
}

/// `x unit` with [`sig`] digits and an engineering prefix where the unit takes one
/// (`900 MPa`, `52 µm`, `5.2e-5 m^3`).
pub fn quantity(x: f64, digits: usize, unit: &str) -> String {
    let (f, p) = prefix(x, unit);
    join_unit(sig(x / f, digits), p, unit)
}

fn join_unit(number: String, prefix: &str, unit: &str) -> String {
    if unit.is_empty() || unit == "-" {
        number
    } else {
        format!("{number} {prefix}{unit}")
    }
}

/// `value ± stderr` with the digits the error supports: the error to two significant
/// digits, the value to the same decimal place (`260.006 ± 0.012`). Scientific values
/// share one exponent: `(5.213 ± 0.012)e-5`. An error that is not finite or not positive
/// gives the value with six digits and `± n/a`.
pub fn value_pm(value: f64, stderr: f64) -> String {
    if !value.is_finite() {
        return "n/a".into();
    }
    if !(stderr.is_finite() && stderr > 0.0) {
        return format!("{} ± n/a", sig(value, 6));
    }
    if undetermined(value, stderr) {
        return undetermined_pm(value, stderr);
    }
    let es = magnitude(stderr);
    let ev = if value == 0.0 { es } else { magnitude(value) };
    let top = ev.max(es);
    if (-3..6).contains(&top) {
        let decimals = (1 - es).max(0) as usize;
        format!("{} ± {}", fixed(value, decimals), fixed(stderr, decimals))
    } else {
        let scale = 10f64.powi(top);
        let decimals = (top - es + 1).max(1) as usize;
        format!(
            "({} ± {})e{top}",
            fixed(value / scale, decimals),
            fixed(stderr / scale, decimals)
        )
    }
}

/// The value alone as [`value_pm`] shows it, to the decimal place of the error's second
/// significant digit (`260.006`, `5.213e-5`), for a table whose error has its own column.
pub fn value_to(value: f64, stderr: f64) -> String {
    if !value.is_finite() {
        return "n/a".into();
    }
    if !(stderr.is_finite() && stderr > 0.0) || value == 0.0 {
        return sig(value, 6);
    }
    if undetermined(value, stderr) {
        return sig_zeros(value, 2);
    }
    let es = magnitude(stderr);
    let ev = magnitude(value);
    if (-3..6).contains(&ev.max(es)) {
        fixed(value, (1 - es).max(0) as usize)
    } else {
        let digits = (ev - es + 2).clamp(2, 17) as usize;
        let s = format!("{value:.prec$e}", prec = digits - 1);
        s
    }
}

/// [`value_pm`] in `unit` with its engineering prefix, and the relative error:
/// `900.3 ± 1.2 MPa (0.13 %)`; an undetermined value says so instead of a relative
/// error of thousands of per cent: `4.0e-5 ± 0.2 m^3, undetermined`.
pub fn value_pm_unit(value: f64, stderr: f64, unit: &str) -> String {
    let (f, p) = pm_prefix(value, stderr, unit);
    let mut s = join_unit(value_pm(value / f, stderr / f), p, unit);
    if undetermined(value, stderr) {
        s.push_str(", undetermined");
    } else if value != 0.0 && value.is_finite() && stderr.is_finite() && stderr > 0.0 {
        s.push_str(&format!(" ({})", percent(stderr / value.abs())));
    }
    s
}

/// The engineering prefix [`value_pm_unit`] shows a value and its error in: the
/// value's, or the error's when the value is undetermined (so `40 µm ± 0.2 m` reads
/// `0.040 ± 200 mm`). A table that puts the interval beside it uses the same.
pub fn pm_prefix(value: f64, stderr: f64, unit: &str) -> (f64, &'static str) {
    if undetermined(value, stderr) {
        prefix(stderr, unit)
    } else {
        prefix(value, unit)
    }
}

/// A fraction as a percentage with two significant digits (`12 %`, `0.0046 %`).
pub fn percent(fraction: f64) -> String {
    format!("{} %", sig(100.0 * fraction, 2))
}

/// The ends of an interval with the fewest significant digits (at least `min_digits`)
/// at which they read differently: `[259.995, 260.017]`, never `[260.0, 260.0]`.
pub fn interval(lo: f64, hi: f64, min_digits: usize) -> [String; 2] {
    let mut d = min_digits.max(1);
    loop {
        let (a, b) = (sig(lo, d), sig(hi, d));
        if a != b || d >= 17 || lo == hi || !(lo.is_finite() && hi.is_finite()) {
            return [a, b];
        }
        d += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_digits_without_trailing_zeros() {
        assert_eq!(sig(0.0, 6), "0");
        assert_eq!(sig(-0.0, 6), "0");
        assert_eq!(sig(300.0, 4), "300");
        assert_eq!(sig(260.00612, 6), "260.006");
        assert_eq!(sig(7.0e8, 4), "7e8");
        assert_eq!(sig(7.0123e8, 3), "7.01e8");
        assert_eq!(sig(4.0e-5, 3), "4e-5");
        assert_eq!(sig(5.2134e-5, 3), "5.21e-5");
        assert_eq!(sig(0.0123456, 3), "0.0123");
        assert_eq!(sig(-12.345, 3), "-12.3");
        // Rounding that carries into a new digit keeps the digit count.
        assert_eq!(sig(9.9996, 4), "10");
        assert_eq!(sig(999_999.6, 6), "1e6");
        assert_eq!(sig(f64::NAN, 4), "n/a");
    }

    #[test]
    fn values_show_the_digits_their_error_supports() {
        assert_eq!(value_pm(260.00612, 0.01213), "260.006 ± 0.012");
        assert_eq!(value_pm(380.4, 12.6), "380 ± 13");
        assert_eq!(value_pm(12345.0, 150.0), "12345 ± 150");
        assert_eq!(value_pm(0.5, 0.25), "0.50 ± 0.25");
        assert_eq!(value_pm(5.2134e-5, 1.23e-7), "(5.213 ± 0.012)e-5");
        assert_eq!(value_pm(9.01e8, 1.2e6), "(9.010 ± 0.012)e8");
        // A zero value is not undetermined: two digits of its error.
        assert_eq!(value_pm(0.0, 0.031), "0 ± 0.031");
        assert_eq!(value_pm(1.5, f64::NAN), "1.5 ± n/a");
        assert_eq!(
            value_pm_unit(260.00612, 0.01213, "N s/m"),
            "260.006 ± 0.012 N s/m (0.0047 %)"
        );
        assert_eq!(
            value_pm_unit(9.0034e8, 1.2e6, "Pa"),
            "900.3 ± 1.2 MPa (0.13 %)"
        );
        assert_eq!(value_pm_unit(0.0, 0.5, "N"), "0 ± 0.50 N");
    }

    #[test]
    fn a_value_smaller_than_its_error_keeps_its_own_digits() {
        // The fit that printed `v_p0 0 ± 0.20 m^3 (505846 %)` for a value of 4.0e-5.
        assert_eq!(
            value_pm_unit(3.954e-5, 0.2, "m^3"),
            "4.0e-5 ± 0.2 m^3, undetermined"
        );
        assert_eq!(value_pm(3.954e-5, 0.2), "4.0e-5 ± 0.2");
        assert_eq!(value_to(3.954e-5, 0.2), "4.0e-5");
        assert_eq!(value_pm(0.3, 4.5), "0.30 ± 4");
        assert_eq!(value_pm(-0.3, 0.31), "-0.30 ± 0.3");
        // A prefixed unit takes the error's prefix: 40 µm ± 0.2 m reads in millimetres.
        assert_eq!(
            value_pm_unit(4.0e-5, 0.2, "m"),
            "0.040 ± 200 mm, undetermined"
        );
        assert_eq!(pm_prefix(4.0e-5, 0.2, "m"), (1e-3, "m"));
        assert_eq!(
            value_pm_unit(2.0e6, 3.0e9, "Pa"),
            "0.0020 ± 3 GPa, undetermined"
        );
        // At the boundary an error equal to the value is still rounded to: 100 %.
        assert!(!undetermined(0.5, 0.5) && undetermined(0.5, 0.51));
        assert_eq!(value_pm_unit(0.5, 0.5, "-"), "0.50 ± 0.50 (100 %)");
        // Zero and non-finite errors are never undetermined.
        assert!(!undetermined(0.0, 1.0) && !undetermined(1.0, f64::NAN));
        assert_eq!(value_pm_unit(0.0, 0.5, "N"), "0 ± 0.50 N");
    }

    #[test]
    fn large_plain_numbers_are_rounded_to_their_significant_digits() {
        assert_eq!(sig(505_846.0, 2), "510000");
        assert_eq!(sig(12_345.0, 3), "12300");
        assert_eq!(sig(300.0, 2), "300");
        assert_eq!(sig(-98_765.0, 1), "-100000");
        assert_eq!(percent(5058.46), "510000 %");
    }

    #[test]
    fn the_fixed_width_form_keeps_its_trailing_zeros() {
        assert_eq!(sig_zeros(300.0, 4), "300.0");
        assert_eq!(sig_zeros(7.0e8, 4), "7.000e8");
        assert_eq!(sig_zeros(4.0e-5, 3), "4.00e-5");
        assert_eq!(sig_zeros(0.0123456, 3), "0.0123");
        assert_eq!(sig_zeros(-12.345, 3), "-12.3");
        assert_eq!(sig_zeros(9.9996, 4), "10.00");
        assert_eq!(sig_zeros(0.0099996, 3), "0.0100");
        assert_eq!(sig_zeros(12345.0, 3), "12345");
        assert_eq!(sig_zeros(f64::INFINITY, 4), "n/a");
    }

    #[test]
    fn a_value_alone_keeps_the_digits_of_its_error() {
        assert_eq!(value_to(260.00612, 0.01213), "260.006");
        assert_eq!(value_to(5.2134e-5, 1.23e-7), "5.213e-5");
        assert_eq!(value_to(9.0034e8, 1.2e6), "9.003e8");
        assert_eq!(value_to(0.0, 0.5), "0");
        assert_eq!(value_to(3.5, f64::NAN), "3.5");
    }

    #[test]
    fn engineering_prefixes_only_on_simple_units() {
        assert_eq!(quantity(9.0e8, 4, "Pa"), "900 MPa");
        assert_eq!(quantity(5.2e-5, 3, "m"), "52 µm");
        assert_eq!(quantity(0.02, 3, "m"), "20 mm");
        assert_eq!(quantity(2.0, 3, "m"), "2 m");
        assert_eq!(quantity(2500.0, 3, "m"), "2500 m");
        assert_eq!(quantity(5.2e-5, 3, "m^3"), "5.2e-5 m^3");
        assert_eq!(quantity(0.0, 3, "N"), "0 N");
        assert_eq!(quantity(0.7, 3, "-"), "0.7");
    }

    #[test]
    fn interval_ends_always_differ_in_text() {
        assert_eq!(interval(259.9931, 260.0174, 4), ["259.99", "260.02"]);
        assert_eq!(interval(1.0, 2.0, 4), ["1", "2"]);
        assert_eq!(interval(5.21e-5, 5.23e-5, 3), ["5.21e-5", "5.23e-5"]);
        assert_eq!(interval(3.0, 3.0, 4), ["3", "3"]);
    }
}
