//! The logged supply pressure as a replay's input (docs/effects.md, "A measured supply").
//!
//! A fit replays a trace's `p_s` channel as the pressure that feeds the fed chamber, and
//! the model takes whatever it is given as the plant's own supply. The reading, though,
//! carries its sensor's noise, and through the open valve the chamber follows the supply
//! within a millisecond or two near rest: fed the raw reading, the model's chamber
//! pressure carries that noise too, on top of the chamber sensor's own, and the residual
//! variance of a run rises above the noise (1.25 on a valve switch with 500 Pa sensors)
//! by an error that is the input's, not the model's.
//!
//! So the reading is smoothed before it is replayed, by a zero-phase moving average whose
//! half-width is chosen at every sample by the intersection-of-confidence-intervals rule
//! (Goldenshluger & Nemirovski 1997; Katkovnik 1999) from the reading's own noise level:
//! the half-width doubles from 0 (the raw sample) up to [`MAX_HALF_WIDTH`] while the
//! means of all windows so far agree within [`GAMMA`] of their standard errors. Where the
//! supply rests, the windows grow to 257 samples and the replayed noise falls sixteen-fold;
//! where it moves (the choked fill of a valve switch droops the supply by its full
//! `supply_droop` for a few milliseconds and recovers within some 15 ms), the
//! means of wider windows leave the narrow ones' intervals and the window stays at a few
//! samples, down to the raw reading, so the droop's dynamics (the valve flow's, as fast as
//! the fed chamber fills) pass at the log's own bandwidth. The windows are symmetric, so
//! the smoothing shifts nothing in time, and shrink at the trace's ends rather than lean
//! one way.
//!
//! The noise level is estimated from the reading itself, by the median absolute first
//! difference: a moving supply changes little from one sample to the next beside the
//! noise except in a few samples, which the median ignores. A reading without noise (a
//! perfect sensor, a simulated supply) has an estimate at the size of its own increments,
//! and its windows stay at the raw samples wherever it moves.

/// The widest half-width the rule tries, samples: 257-sample windows, a quarter second at
/// 1 kHz, beyond which a supply line's slow wander (a regulator's drift) would begin to
/// count as noise.
pub const MAX_HALF_WIDTH: usize = 128;

/// The half-widths of the confidence intervals in standard errors: wide enough that a
/// window on a resting supply is not cut by chance (a miss per window and sample of about
/// 5 %), narrow enough that a change of a few noise standard deviations is kept.
pub const GAMMA: f64 = 2.0;

/// The noise standard deviation of a reading sampled at a steady rate: the median
/// absolute first difference over `0.6745 √2` (the median absolute value of a standard
/// normal difference of two independent samples). 0 for fewer than two samples.
pub fn noise_sd(values: &[f64]) -> f64 {
    if values.len() < 2 {
        return 0.0;
    }
    let d: Vec<f64> = values.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    let median = crate::stats::median(&d);
    median / (0.674_489_750_196_081_7 * std::f64::consts::SQRT_2)
}

/// A smoothed reading: the values, one per sample, the noise level the windows were
/// chosen from, and the half-width chosen at each sample.
#[derive(Debug, Clone)]
pub struct Smoothed {
    /// The smoothed values, one per input sample.
    pub values: Vec<f64>,
    /// The reading's noise standard deviation ([`noise_sd`]).
    pub noise_sd: f64,
    /// The half-width (samples each side) of the window that gave each value.
    pub half_widths: Vec<usize>,
}

/// `values` smoothed by the zero-phase adaptive moving average of the module's doc.
pub fn smooth(values: &[f64]) -> Smoothed {
    let n = values.len();
    let sd = noise_sd(values);
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    let mut acc = 0.0;
    for v in values {
        acc += v;
        prefix.push(acc);
    }
    let mut out = Vec::with_capacity(n);
    let mut widths = Vec::with_capacity(n);
    for k in 0..n {
        let reach = k.min(n - 1 - k).min(MAX_HALF_WIDTH);
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        let (mut best, mut best_h) = (values[k], 0);
        let mut h = 0;
        loop {
            let w = 2 * h + 1;
            let mean = (prefix[k + h + 1] - prefix[k - h]) / w as f64;
            let half = GAMMA * sd / (w as f64).sqrt();
            lo = lo.max(mean - half);
            hi = hi.min(mean + half);
            if lo > hi {
                break;
            }
            (best, best_h) = (mean, h);
            if h == reach {
                break;
            }
            h = if h == 0 { 1 } else { (2 * h).min(reach) };
        }
        out.push(best);
        widths.push(best_h);
    }
    Smoothed {
        values: out,
        noise_sd: sd,
        half_widths: widths,
    }
}

/// The reading's level where the supply is at rest (no flow through the valve, so no
/// droop): what the replay takes as the rig's `p_a`, since a supply sensor reads with an
/// offset like every pressure sensor.
///
/// A run from **settled** chambers (`settled`) starts at rest by construction (the fed
/// chamber sits at the supply), so the level is the mean of its leading samples, the
/// window doubling from 1 sample to 257 while the means of all windows so far agree
/// within [`GAMMA`] of their standard errors ([`smooth`]'s rule, one-sided): it ends
/// where the droop of the starting motion shows above the noise. Any other start (a
/// valve switch fills a chamber from the first sample, so it starts in full droop) takes
/// the median, the level where the supply rests for most of the run, as on a positioning
/// rig. Why not the median always: a speed run draws flow for all but its first
/// milliseconds, and its median then sits at the drooped level (on rig E's fastest run
/// 0.7 kPa below rest, which biased that run's c_eta by 0.13 %).
pub fn rest_level(values: &[f64], settled: bool) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    if !settled {
        return crate::stats::median(values);
    }
    let sd = noise_sd(values);
    let reach = values.len().min(2 * MAX_HALF_WIDTH + 1);
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let (mut best, mut sum, mut used) = (values[0], 0.0, 0);
    let mut w = 1;
    loop {
        for v in &values[used..w] {
            sum += v;
        }
        used = w;
        let mean = sum / w as f64;
        let half = GAMMA * sd / (w as f64).sqrt();
        lo = lo.max(mean - half);
        hi = hi.min(mean + half);
        if lo > hi {
            break;
        }
        best = mean;
        if w == reach {
            break;
        }
        w = (2 * w).min(reach);
    }
    best
}

/// The logged supply `(t, p)` with its pressures smoothed ([`smooth`]), at the same
/// times: what a replay feeds the fed chamber from.
pub fn smoothed(logged: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    let p: Vec<f64> = logged.iter().map(|k| k.1).collect();
    let s = smooth(&p);
    logged
        .iter()
        .zip(s.values)
        .map(|(&(t, _), v)| (t, v))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seeded normal numbers (SplitMix64 and Box–Muller): the tests' own noise.
    fn normals(seed: u64, n: usize) -> Vec<f64> {
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| {
                let (u1, u2) = (next().max(1e-300), next());
                (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            })
            .collect()
    }

    /// A valve switch's supply: 25 kPa of droop from the first sample, recovering over
    /// some 15 ms, then resting at 7 bar for 2 s (1 kHz).
    fn supply(k: usize) -> f64 {
        let t = k as f64 * 1e-3;
        7e5 - 2.5e4 * (-(t / 0.006).powi(2)).exp()
    }

    /// On a resting reading the noise estimate is within 5 % of the truth over seeds, and
    /// the smoothed values keep less than a tenth of the noise's variance.
    #[test]
    fn a_resting_supply_is_smoothed_far_below_its_noise() {
        for seed in 1..=5 {
            let noise = normals(seed, 2001);
            let p: Vec<f64> = noise.iter().map(|z| 7e5 + 500.0 * z).collect();
            let s = smooth(&p);
            assert!((s.noise_sd / 500.0 - 1.0).abs() < 0.05, "{}", s.noise_sd);
            let inner = &s.values[MAX_HALF_WIDTH..2001 - MAX_HALF_WIDTH];
            let var = inner.iter().map(|v| (v - 7e5).powi(2)).sum::<f64>() / inner.len() as f64;
            assert!(var < 0.1 * 500.0f64.powi(2), "seed {seed}: {var}");
        }
    }

    /// The valve switch's droop passes: over its first 30 ms, where the supply moves by
    /// 50 noise standard deviations, the smoothed reading is hardly further from the true
    /// supply than the raw one (RMS error at most 1.25 σ, worst error under 4 σ: the
    /// windows stay at a few samples), and over the whole run it is closer to the truth
    /// than the raw reading by a factor of 3 in variance, at 500 Pa and at 5 kPa of noise.
    #[test]
    fn a_valve_switch_droop_keeps_its_shape() {
        for (seed, sigma) in [(11, 500.0), (12, 500.0), (13, 5000.0), (14, 5000.0)] {
            let noise = normals(seed, 2001);
            let truth: Vec<f64> = (0..2001).map(supply).collect();
            let p: Vec<f64> = truth
                .iter()
                .zip(&noise)
                .map(|(t, z)| t + sigma * z)
                .collect();
            let s = smooth(&p);
            let err: Vec<f64> = s.values.iter().zip(&truth).map(|(a, b)| a - b).collect();
            let rms30 = (err[..30].iter().map(|e| e * e).sum::<f64>() / 30.0).sqrt();
            let worst30 = err[..30].iter().fold(0.0f64, |m, e| m.max(e.abs()));
            assert!(rms30 < 1.25 * sigma, "sigma {sigma}: rms {rms30}");
            assert!(worst30 < 4.0 * sigma, "sigma {sigma}: worst {worst30}");
            let var = err.iter().map(|e| e * e).sum::<f64>() / err.len() as f64;
            assert!(var < sigma * sigma / 3.0, "sigma {sigma}: {var}");
        }
    }

    /// Zero phase: smoothing the reading backwards in time gives the forward result
    /// backwards (the windows are symmetric, so nothing is shifted), and a reading without
    /// noise where it moves keeps its raw samples there.
    #[test]
    fn the_smoothing_shifts_nothing_and_keeps_a_clean_reading() {
        let noise = normals(21, 1001);
        let p: Vec<f64> = (0..1001)
            .map(|k| {
                let t = (k as f64 - 500.0) * 1e-3;
                7e5 - 2e4 * (-(t / 0.02).powi(2)).exp()
            })
            .collect();
        let noisy: Vec<f64> = p.iter().zip(&noise).map(|(a, z)| a + 500.0 * z).collect();
        let s = smooth(&noisy);
        let mut back: Vec<f64> = noisy.iter().rev().copied().collect();
        back = smooth(&back).values;
        back.reverse();
        for (k, (a, b)) in s.values.iter().zip(&back).enumerate() {
            assert!((a - b).abs() < 1e-6, "{k}: {a} against {b}");
        }
        let clean = smooth(&p);
        for (k, (a, b)) in clean.values.iter().zip(&p).enumerate().take(560).skip(440) {
            assert!((a - b).abs() < 1.0, "{k}");
        }
    }

    /// The level at rest: from a settled start, within the noise's 3 standard errors of
    /// the resting level when the droop begins after 30 ms and grows (a speed run), where
    /// the median of a run that droops for most of its samples is off by the droop; from
    /// a valve switch, the median.
    #[test]
    fn the_level_at_rest_comes_from_the_start_of_a_settled_run() {
        for (seed, sigma) in [(31, 500.0), (32, 500.0), (33, 5000.0)] {
            let noise = normals(seed, 2001);
            let p: Vec<f64> = (0..2001)
                .map(|k| {
                    let t = k as f64 * 1e-3;
                    let droop = 700.0 * ((t - 0.03).max(0.0) / 0.1).min(1.0);
                    7e5 - droop + sigma * noise[k]
                })
                .collect();
            let level = rest_level(&p, true);
            // At least the 31 leading samples: their mean's standard error.
            let se = sigma / 31f64.sqrt();
            assert!((level - 7e5).abs() < 3.0 * se, "sigma {sigma}: {level}");
            let median = rest_level(&p, false);
            // The median's own standard error, 1.2533 σ/√n, and the leading samples'
            // lesser droop.
            let tol = 3.0 * 1.2533 * sigma / 2001f64.sqrt() + 50.0;
            assert!((median - (7e5 - 700.0)).abs() < tol, "{median}");
        }
        let switch: Vec<f64> = (0..2001).map(supply).collect();
        assert_eq!(rest_level(&switch, false), 7e5);
        assert!(rest_level(&[], true).is_nan());
    }

    #[test]
    fn short_readings_pass_unchanged() {
        assert_eq!(smooth(&[]).values, Vec::<f64>::new());
        assert_eq!(smooth(&[6.9e5]).values, vec![6.9e5]);
        assert_eq!(noise_sd(&[6.9e5]), 0.0);
    }
}
