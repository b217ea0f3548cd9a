//! Are the residuals white, and what are the intervals worth if they are not?
//!
//! The covariance `s² (JᵀJ)⁻¹` assumes independent residuals. A model that is nearly
//! right (a first-order spool fitted to a second-order one, say) leaves residuals close
//! to the noise level but correlated over many samples, and then that covariance is too
//! small by about the residuals' long-run variance ratio: tight intervals that miss the
//! truth without a word. So, per trace and channel (a *block*, contiguous in the
//! residual vector):
//!
//! - **Ljung–Box** `Q = n (n + 2) Σ_{l=1..h} ρ_l² / (n - l)` with `h = 20` lags, against
//!   the 1 % critical value of χ²_h: the block is white or not.
//! - **Coloured-residual covariance**: the sandwich (heteroscedasticity and
//!   autocorrelation consistent, Newey & West 1987) estimator
//!   `A M A` with `A = (JᵀJ)⁻¹` and `M = Σ_blocks Σ_{|l|<=L} w_l Σ_i s_i s_{i+l}ᵀ`,
//!   `s_i = r_i J_i` the score of residual `i` and Bartlett weights `w_l = 1 - |l|/(L+1)`
//!   (which keep `M` positive semi-definite). Blocks are independent of each other
//!   (different sensors and runs). For white residuals `M -> s² JᵀJ` and the sandwich is
//!   the usual covariance. The bandwidth `L` follows each block's own correlation: four
//!   times the first lag at which `|ρ_l|` falls below `2/√n` (the Bartlett weights
//!   shrink the lags near `L`; at twice, an AR(1) with `φ = 0.8` lost a quarter of its
//!   long-run variance), at least Newey–West's `4 (n/100)^(2/9)`, at most
//!   `min(n/10, 400)`.
//!
//! Why this rather than an effective-sample-size factor or a block bootstrap: the factor
//! inflates every parameter alike, though a coloured pressure channel hurts the
//! parameters it informs, not the others; a bootstrap multiplies the fit's cost by its
//! replicates. The sandwich needs only the Jacobian the covariance already has.

use crate::fit::evaluation::problem::Setup;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Lags of the Ljung–Box test.
pub const LB_LAGS: usize = 20;

/// Largest bandwidth of the sandwich, samples.
pub const MAX_BANDWIDTH: usize = 400;

/// The 1 % critical value of χ² with `k` degrees of freedom (tabulated for `k <= 10`,
/// Wilson–Hilferty beyond, good to 0.1 % at `k = 20`).
pub fn chi2_crit_1pct(k: usize) -> f64 {
    match k {
        1 => 6.634_896_601,
        2 => 9.210_340_372,
        3 => 11.344_866_73,
        4 => 13.276_704_14,
        5 => 15.086_272_47,
        6 => 16.811_893_83,
        7 => 18.475_306_91,
        8 => 20.090_235_03,
        9 => 21.665_994_33,
        10 => 23.209_251_16,
        _ => {
            let k = k as f64;
            let z = 2.326_347_874;
            let a = 2.0 / (9.0 * k);
            k * (1.0 - a + z * a.sqrt()).powi(3)
        }
    }
}

/// A trace's channel: where its residuals sit in the residual vector.
#[derive(Debug, Clone, PartialEq)]
pub struct Block {
    /// Trace source.
    pub source: String,
    /// Channel name.
    pub channel: String,
    /// First residual.
    pub start: usize,
    /// Number of residuals.
    pub len: usize,
}

/// The blocks of a fit, in residual order.
pub fn blocks(setup: &Setup) -> Vec<Block> {
    let mut out = vec![];
    for t in &setup.traces {
        let mut at = t.offset;
        for c in &t.channels {
            out.push(Block {
                source: t.source.clone(),
                channel: c.channel.name().to_string(),
                start: at,
                len: c.idx.len(),
            });
            at += c.idx.len();
        }
    }
    out
}

/// The whiteness of one block's residuals (FIT.json `whiteness`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct BlockWhiteness {
    /// Trace source.
    pub source: String,
    /// Channel.
    pub channel: String,
    /// Residuals.
    pub n: usize,
    /// Lag-1 autocorrelation.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub rho1: f64,
    /// Ljung–Box statistic over [`LB_LAGS`] lags.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub ljung_box: f64,
    /// Its 1 % critical value.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub critical_1pct: f64,
    /// `ljung_box < critical_1pct`.
    pub white: bool,
    /// Bandwidth of the sandwich, samples.
    pub bandwidth: usize,
    /// Long-run variance over variance, `1 + 2 Σ w_l ρ_l` (1 for white residuals; the
    /// factor by which the block's information is overstated when it is taken as white).
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub variance_ratio: f64,
}

/// `Σ a_i b_i` with four independent partial sums (combined in a fixed order, so the
/// same bits on every run). Why not `iter().sum()`: one running sum is a chain of
/// dependent additions the compiler may not reorder, so it runs at one addition per
/// floating-point latency; the whiteness statistics take 200 lags of every trace
/// channel and were a tenth of a fit's assessment.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0f64; 4];
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Autocorrelations `ρ_1, ρ_2, …` of a block's residuals (mean removed), computed as far
/// as they are asked for: the test and the bandwidth need 20 lags of white residuals,
/// and the full 200-lag range only where the correlation is slow to die out.
struct Autocorrelation {
    /// The residuals minus their mean.
    d: Vec<f64>,
    /// `Σ d_i²`.
    c0: f64,
    /// `ρ_1..ρ_len` so far.
    rho: Vec<f64>,
    /// The most lags there are (`min(max, n − 1)`).
    limit: usize,
}

impl Autocorrelation {
    fn new(r: &[f64], max: usize) -> Autocorrelation {
        let n = r.len();
        let mean = r.iter().sum::<f64>() / n as f64;
        let d: Vec<f64> = r.iter().map(|x| x - mean).collect();
        let c0: f64 = d.iter().map(|x| x * x).sum();
        Autocorrelation {
            d,
            c0,
            rho: vec![],
            limit: max.min(n.saturating_sub(1)),
        }
    }

    /// `ρ_1..ρ_k` (`k` capped at the limit).
    fn first(&mut self, k: usize) -> &[f64] {
        let n = self.d.len();
        while self.rho.len() < k.min(self.limit) {
            let l = self.rho.len() + 1;
            let v = if self.c0 > 0.0 {
                dot(&self.d[..n - l], &self.d[l..]) / self.c0
            } else {
                0.0
            };
            self.rho.push(v);
        }
        &self.rho[..k.min(self.limit)]
    }
}

/// Whiteness of one block's residuals.
pub fn block_whiteness(b: &Block, r: &[f64]) -> BlockWhiteness {
    let n = r.len();
    let max_l = MAX_BANDWIDTH.min(n / 10).max(1);
    let mut ac = Autocorrelation::new(r, max_l.max(LB_LAGS));
    let rho = ac.first(LB_LAGS);
    let h = rho.len();
    let nf = n as f64;
    let q = nf
        * (nf + 2.0)
        * (0..h)
            .map(|i| rho[i] * rho[i] / (nf - (i + 1) as f64))
            .sum::<f64>();
    let rho1 = rho.first().copied().unwrap_or(0.0);
    let crit = chi2_crit_1pct(h.max(1));
    let band = 2.0 / nf.sqrt();
    // The first lag whose correlation is inside the noise band, extending the lags one
    // at a time only while none is.
    let mut first_small = max_l;
    for k in 1..=ac.limit {
        if ac.first(k)[k - 1].abs() < band {
            first_small = k;
            break;
        }
    }
    let nw = (4.0 * (nf / 100.0).powf(2.0 / 9.0)).floor() as usize;
    let bandwidth = (4 * first_small).max(nw).min(max_l);
    let rho = ac.first(bandwidth);
    let ratio = 1.0
        + 2.0
            * (1..=rho.len())
                .map(|l| (1.0 - l as f64 / (bandwidth + 1) as f64) * rho[l - 1])
                .sum::<f64>();
    BlockWhiteness {
        source: b.source.clone(),
        channel: b.channel.clone(),
        n,
        rho1,
        ljung_box: q,
        critical_1pct: crit,
        white: q < crit,
        bandwidth,
        variance_ratio: ratio,
    }
}

/// The long-run variance of a sum of per-residual scores `score(i)` (`i` the residual's
/// row): `Σ_blocks Σ_{|l|<=L} w_l Σ_i s_i s_{i+l}`, the one-column case of the sandwich's
/// meat, with each block's bandwidth and the Bartlett weights. Computed a block at a time
/// into one reused buffer: the score tests call it once per candidate on tens of
/// thousands of rows, where a whole score vector per call was a fresh allocation.
pub fn long_run_sum(
    blocks: &[Block],
    white: &[BlockWhiteness],
    score: impl Fn(usize) -> f64,
) -> f64 {
    let mut sum = 0.0;
    let mut buf: Vec<f64> = Vec::with_capacity(blocks.iter().map(|b| b.len).max().unwrap_or(0));
    for (b, w) in blocks.iter().zip(white) {
        buf.clear();
        buf.extend((b.start..b.start + b.len).map(&score));
        let x = &buf[..];
        sum += dot(x, x);
        for l in 1..=w.bandwidth.min(b.len.saturating_sub(1)) {
            let wl = 1.0 - l as f64 / (w.bandwidth + 1) as f64;
            let g = dot(&x[..b.len - l], &x[l..]);
            sum += 2.0 * wl * g;
        }
    }
    sum
}

/// The sandwich covariance `A M A` (see the module documentation) from the Jacobian `j`,
/// the residuals `r`, `a = (JᵀJ)⁻¹` (the white covariance divided by `s²`) and each
/// block's bandwidth. All NaN if `a` is not finite (an unidentifiable parameter).
pub fn sandwich(
    j: &DMatrix<f64>,
    r: &DVector<f64>,
    a: &DMatrix<f64>,
    blocks: &[Block],
    white: &[BlockWhiteness],
) -> DMatrix<f64> {
    let p = j.ncols();
    if !a.iter().all(|v| v.is_finite()) {
        return DMatrix::from_element(p, p, f64::NAN);
    }
    // Each block's long-run score covariance on its own worker (they are independent),
    // summed in block order: the same bits for any thread count.
    let parts: Vec<DMatrix<f64>> = blocks
        .par_iter()
        .zip(white.par_iter())
        .map(|(b, w)| {
            // Scores of the block, one row per residual.
            let s = DMatrix::from_fn(b.len, p, |i, c| r[b.start + i] * j[(b.start + i, c)]);
            // `transpose() *`, not `tr_mul`: the product of a materialised transpose goes
            // through matrixmultiply's blocked kernel, several times faster here than
            // `tr_mul`'s column dot products (measured with callgrind on a calibrate batch).
            let st = s.transpose();
            let mut meat = &st * &s;
            for l in 1..=w.bandwidth.min(b.len.saturating_sub(1)) {
                let wl = 1.0 - l as f64 / (w.bandwidth + 1) as f64;
                let g = st.columns(0, b.len - l) * s.rows(l, b.len - l);
                meat += (&g + g.transpose()) * wl;
            }
            meat
        })
        .collect();
    let mut meat = DMatrix::<f64>::zeros(p, p);
    for part in parts {
        meat += part;
    }
    a * meat * a
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The four-way dot product is the plain one up to rounding, for every length's
    /// remainder (0 to 3) and the empty slice.
    #[test]
    fn blocked_dot_is_the_plain_sum() {
        let x = normals(1003, 3);
        let y = normals(1003, 4);
        for n in [0usize, 1, 2, 3, 4, 5, 7, 1000, 1003] {
            let plain: f64 = x[..n].iter().zip(&y[..n]).map(|(a, b)| a * b).sum();
            let scale: f64 = x[..n].iter().zip(&y[..n]).map(|(a, b)| (a * b).abs()).sum();
            let d = dot(&x[..n], &y[..n]);
            assert!(
                (d - plain).abs() <= 1e-14 * scale.max(1e-300),
                "n = {n}: {d} vs {plain}"
            );
        }
    }
    use crate::random::SplitMix64;

    fn normals(n: usize, seed: u64) -> Vec<f64> {
        let mut g = SplitMix64(seed);
        (0..n).map(|_| g.normal()).collect()
    }

    fn block(n: usize) -> Block {
        Block {
            source: "t".into(),
            channel: "position".into(),
            start: 0,
            len: n,
        }
    }

    #[test]
    fn white_noise_passes_and_ar1_noise_fails_with_its_long_run_ratio() {
        let n = 4000;
        let e = normals(n, 7);
        let w = block_whiteness(&block(n), &e);
        assert!(w.white && w.rho1.abs() < 0.05, "{w:?}");
        assert!((w.variance_ratio - 1.0).abs() < 0.15, "{w:?}");
        // AR(1) with phi = 0.8: long-run ratio (1 + phi) / (1 - phi) = 9.
        let mut x = vec![0.0; n];
        for i in 1..n {
            x[i] = 0.8 * x[i - 1] + e[i];
        }
        let c = block_whiteness(&block(n), &x);
        assert!(!c.white && (c.rho1 - 0.8).abs() < 0.05, "{c:?}");
        assert!((c.variance_ratio / 9.0 - 1.0).abs() < 0.25, "{c:?}");
    }

    #[test]
    fn sandwich_of_a_mean_is_the_long_run_variance_over_n() {
        // Fitting a constant to AR(1) data: the variance of the mean is about
        // sigma_lr² / n, the white formula gives sigma² / n, 9 times less for phi = 0.8.
        let n = 4000;
        let e = normals(n, 11);
        let mut x = vec![0.0; n];
        for i in 1..n {
            x[i] = 0.8 * x[i - 1] + e[i];
        }
        let mean = x.iter().sum::<f64>() / n as f64;
        let r = DVector::from_iterator(n, x.iter().map(|v| v - mean));
        let j = DMatrix::from_element(n, 1, 1.0);
        let a = DMatrix::from_element(1, 1, 1.0 / n as f64);
        let b = vec![block(n)];
        let w = vec![block_whiteness(&b[0], r.as_slice())];
        let cov = sandwich(&j, &r, &a, &b, &w);
        let s2 = r.norm_squared() / (n - 1) as f64;
        let white = s2 / n as f64;
        let ratio = cov[(0, 0)] / white;
        assert!((ratio / 9.0 - 1.0).abs() < 0.3, "ratio {ratio}");
        // White residuals: the sandwich is the usual variance.
        let r = DVector::from_vec(normals(n, 3));
        let w = vec![block_whiteness(&b[0], r.as_slice())];
        let cov = sandwich(&j, &r, &a, &b, &w);
        let white = r.norm_squared() / (n - 1) as f64 / n as f64;
        assert!((cov[(0, 0)] / white - 1.0).abs() < 0.2);
    }

    #[test]
    fn critical_values_match_tables() {
        assert!((chi2_crit_1pct(1) - 6.635).abs() < 1e-3);
        assert!((chi2_crit_1pct(5) - 15.086).abs() < 0.02);
        assert!((chi2_crit_1pct(10) - 23.209).abs() < 1e-3);
        // Wilson–Hilferty beyond the table: 37.566 (k = 20), 63.691 (k = 40).
        assert!((chi2_crit_1pct(20) - 37.566).abs() < 0.05);
        assert!((chi2_crit_1pct(40) - 63.691).abs() < 0.05);
    }
}
