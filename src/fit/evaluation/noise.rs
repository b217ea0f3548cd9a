//! Noise level of a measured channel, estimated from the data themselves.
//!
//! The weights of the least-squares problem are `1/σ` per trace and channel, so that a
//! position in metres and a pressure in pascals contribute according to how precisely
//! each was measured. Without a given `σ`, it is estimated as follows:
//!
//! 1. **Second differences.** `d_i = x_{i+1} − 2 x_i + x_{i−1}` removes any signal that is
//!    locally linear in time; for white noise of standard deviation `σ`, `var(d) = 6 σ²`.
//!    At 1 kHz the smooth motion of the rig contributes far less than the sensor noise
//!    (an acceleration of 1 m/s² adds 1 µm), except in short transients.
//! 2. **Robust scale.** `σ = 1.4826 · MAD(d) / √6` (MAD = median absolute deviation from
//!    the median), so transients (the start, the ringing after the lock) and outliers do
//!    not inflate the estimate.
//! 3. **Floors.** A quantised signal (an encoder with 1 µm steps, a 12-bit converter) whose
//!    noise is below one step has mostly zero differences and a MAD of 0; its error is
//!    then the quantisation error, `q/√12` with `q` the smallest non-zero difference
//!    between consecutive samples. Finally `σ ≥ 1e-9 · max|x|` so that noise-free
//!    (simulated) data never get an infinite weight.
//!
//! Gaps (`None`) are skipped: differences are formed only over three consecutive samples
//! that are all present.

use crate::stats::median;

/// Robust white-noise standard deviation of a uniformly sampled signal with gaps, with
/// the floors described in the module documentation. `None` if fewer than 3 consecutive
/// present samples exist.
pub fn estimate_sigma(x: &[Option<f64>]) -> Option<f64> {
    let mut d = Vec::with_capacity(x.len());
    let mut q = f64::INFINITY;
    let mut big = 0.0_f64;
    for w in x.windows(2) {
        if let (Some(a), Some(b)) = (w[0], w[1]) {
            let s = (b - a).abs();
            if s > 0.0 {
                q = q.min(s);
            }
        }
    }
    for v in x.iter().flatten() {
        big = big.max(v.abs());
    }
    for w in x.windows(3) {
        if let (Some(a), Some(b), Some(c)) = (w[0], w[1], w[2]) {
            d.push(c - 2.0 * b + a);
        }
    }
    if d.is_empty() {
        return None;
    }
    let med = median(&d);
    let mad = crate::stats::mad(&d, med);
    let sigma = 1.482_602_218_505_602 * mad / 6f64.sqrt();
    let quant = if q.is_finite() { q / 12f64.sqrt() } else { 0.0 };
    let floor = 1e-9 * big;
    let s = sigma.max(quant).max(floor);
    if s > 0.0 && s.is_finite() {
        Some(s)
    } else {
        // A constant signal of zeros: any positive weight will do.
        Some(f64::MIN_POSITIVE.sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::random::SplitMix64;

    #[test]
    fn recovers_white_noise_on_a_smooth_signal() {
        let mut rng = SplitMix64(7);
        let x: Vec<Option<f64>> = (0..4000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                Some(0.02 + 0.06 * t + 0.01 * (3.0 * t).sin() + 5e-6 * rng.normal())
            })
            .collect();
        let s = estimate_sigma(&x).unwrap();
        assert!((s / 5e-6 - 1.0).abs() < 0.06, "{s}");
    }

    #[test]
    fn quantised_and_noise_free_signals_get_floors() {
        // 1 µm steps, no noise: the quantisation error.
        let x: Vec<Option<f64>> = (0..1000)
            .map(|i| Some((i as f64 * 0.02).round() * 1e-6))
            .collect();
        let s = estimate_sigma(&x).unwrap();
        assert!((s - 1e-6 / 12f64.sqrt()).abs() < 1e-9, "{s}");
        // constant
        let s = estimate_sigma(&vec![Some(5e5); 100]).unwrap();
        assert!(s > 0.0 && s <= 1e-3, "{s}");
        // gaps everywhere
        assert!(estimate_sigma(&[Some(1.0), None, Some(2.0), None]).is_none());
    }
}
