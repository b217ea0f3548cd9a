//! Small order statistics shared by the trace checks, the fit's noise estimate and the
//! batch report: one median, so that every robust figure of the toolkit means the same.

/// The median of `x`: the middle value, or the mean of the two middle values for an even
/// length; `NaN` for an empty slice. Not-a-number entries sort last (`f64::total_cmp`).
pub fn median(x: &[f64]) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The median absolute deviation of `x` about `centre`, unscaled (multiply by
/// 1.4826 for the standard deviation of a normal sample).
pub fn mad(x: &[f64], centre: f64) -> f64 {
    median(&x.iter().map(|v| (v - centre).abs()).collect::<Vec<_>>())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odd_even_and_empty() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn deviation_about_the_median() {
        // 1, 2, 3, 4, 100: median 3, deviations 2, 1, 0, 1, 97 -> 1.
        let x = [1.0, 2.0, 3.0, 4.0, 100.0];
        assert_eq!(mad(&x, median(&x)), 1.0);
    }
}
