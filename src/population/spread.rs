//! The 95 % interval of one parameter's population spread `ω`: the restricted
//! (REML) profile likelihood of the marginal model `y_j ~ N(μ, ω² + c_j)` over the rigs
//! that fitted it, `{ω : 2 (ℓ_max − ℓ(ω)) ≤ χ²₁(0.95)}`. Unlike `ω̂ ± 1.96·se` it
//! stays non-negative, reaches zero when the data allow no spread, and is asymmetric as
//! a spread's interval is (a spread from 12 rigs can be twice as large, hardly half).

/// χ²₁ 95 % point.
const CHI2_95: f64 = 3.841_458_820_694_124;

/// The restricted log-likelihood at spread `w`, the mean profiled out.
fn reml(ys: &[f64], cs: &[f64], w: f64) -> f64 {
    let v: Vec<f64> = cs.iter().map(|c| w * w + c).collect();
    let sw: f64 = v.iter().map(|x| 1.0 / x).sum();
    let mu = ys.iter().zip(&v).map(|(y, x)| y / x).sum::<f64>() / sw;
    let mut l = -0.5 * sw.ln();
    for (y, x) in ys.iter().zip(&v) {
        l -= 0.5 * (x.ln() + (y - mu).powi(2) / x);
    }
    l
}

/// The interval `[lo, hi]` of the module docs (`[NaN, NaN]` with fewer than two rigs).
pub fn sd_interval(ys: &[f64], cs: &[f64]) -> [f64; 2] {
    let n = ys.len();
    if n < 2 {
        return [f64::NAN, f64::NAN];
    }
    let m = ys.iter().sum::<f64>() / n as f64;
    let s = (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let c_mean = (cs.iter().sum::<f64>() / n as f64).sqrt();
    let scale = s.max(c_mean).max(1e-300);
    // a log grid from 1e-4 to 1e2 of the scale, then bisection on each side
    const N: usize = 600;
    let grid: Vec<f64> = (0..N)
        .map(|i| scale * 10f64.powf(-4.0 + 6.0 * i as f64 / (N - 1) as f64))
        .collect();
    let ls: Vec<f64> = grid.iter().map(|&w| reml(ys, cs, w)).collect();
    let (imax, &lmax) = ls
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .expect("a non-empty grid");
    let cut = lmax - 0.5 * CHI2_95;
    let bisect = |mut inside: f64, mut outside: f64| {
        for _ in 0..100 {
            let mid = 0.5 * (inside + outside);
            if reml(ys, cs, mid) >= cut {
                inside = mid;
            } else {
                outside = mid;
            }
        }
        0.5 * (inside + outside)
    };
    let w_hat = grid[imax];
    let lo = if reml(ys, cs, 0.0) >= cut {
        0.0
    } else {
        let j = (0..imax).rev().find(|&j| ls[j] < cut).unwrap_or(0);
        bisect(w_hat, if ls[j] < cut { grid[j] } else { 0.0 })
    };
    let hi = match (imax..N).find(|&j| ls[j] < cut) {
        Some(j) => bisect(w_hat, grid[j]),
        None => f64::INFINITY,
    };
    [lo, hi]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::SplitMix64;

    /// Coverage over 400 simulated fleets of 12 rigs with measurement errors of the
    /// spread's size: the interval holds the true spread at its stated 95 % (within
    /// the binomial error of 400 fleets, ±2.2 %, and the likelihood interval's own
    /// small-sample slack).
    #[test]
    fn the_spread_interval_covers_at_its_rate() {
        let mut g = SplitMix64(11);
        let (w, fleets, n) = (0.1, 400, 12);
        let mut hits = 0;
        for _ in 0..fleets {
            let mut ys = vec![];
            let mut cs = vec![];
            for j in 0..n {
                let e = 0.1 * (j % 3) as f64 / 2.0;
                ys.push(2.0 + w * g.normal() + e * g.normal());
                cs.push(e * e + 1e-12);
            }
            let [lo, hi] = sd_interval(&ys, &cs);
            assert!(lo <= hi && lo >= 0.0);
            if lo <= w && w <= hi {
                hits += 1;
            }
        }
        let rate = hits as f64 / fleets as f64;
        assert!((0.91..=0.985).contains(&rate), "coverage {rate}");
    }
}
