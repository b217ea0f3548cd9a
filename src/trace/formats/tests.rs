use super::assemble::resample;

#[test]
fn resampling_is_exact_for_linear_signals_and_leaves_gaps_outside() {
    // A linear signal on an irregular grid is reproduced exactly (to rounding) anywhere
    // inside it; outside its span there is no value rather than an extrapolated one.
    let t = [0.0, 0.1, 0.25, 0.7, 1.0];
    let f = |x: f64| 3.0 - 2.5 * x;
    let v: Vec<f64> = t.iter().map(|&x| f(x)).collect();
    let at = [-0.1, 0.0, 0.05, 0.25, 0.5, 0.99, 1.0, 1.01];
    let got = resample(&t, &v, &at);
    for (x, g) in at.iter().zip(&got) {
        if (0.0..=1.0).contains(x) {
            let g = g.expect("inside the span");
            assert!((g - f(*x)).abs() <= 1e-15 * 3.0, "{x}: {g}");
        } else {
            assert!(g.is_none(), "{x}");
        }
    }
    // At a sample time the sample itself comes back, bit for bit.
    assert_eq!(got[3], Some(v[2]));
}
