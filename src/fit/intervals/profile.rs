//! Profile-likelihood interval of one parameter: fix it on a grid around the optimum,
//! refit all others (warm-started from the neighbouring grid point), and report where
//! `Δ = (‖r‖² − ‖r̂‖²)/s² <= 3.84` (the 95% point of χ²₁).
//!
//! Unlike the linearised interval it follows the curvature of the model, so a lopsided
//! or open-ended interval shows up as such. The grid is `θ̂ ± τ·stderr_θ` with `τ` = 0.5,
//! 1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 12 on each side (stopping a side once Δ exceeds 3.84 or
//! a bound is reached); the end points are interpolated linearly in `√Δ`, which is linear
//! in θ for a linear model. The two sides run in parallel.

use super::uncertainty::Uncertainty;
use crate::fit::evaluation::problem::{Evaluator, Setup};
use crate::fit::solver::search::solve;
use crate::fit::vocabulary::records::Profile;
use crate::fit::vocabulary::settings::{FitSettings, Method};
use nalgebra::DVector;
use std::sync::atomic::AtomicU64;

const TAUS: [f64; 11] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 12.0];

/// χ²₁ 95% quantile.
pub const CHI2_95: f64 = 3.841_458_820_694_124;

/// The profile of free parameter `i` around the optimum `theta_hat`.
pub(crate) fn profile(
    setup: &Setup,
    sims: &AtomicU64,
    progress: Option<&indicatif::ProgressBar>,
    theta_hat: &DVector<f64>,
    i: usize,
    u: &Uncertainty,
    settings: &FitSettings,
) -> Profile {
    let p = &setup.free[i];
    let ev0 = Evaluator::new(setup, sims, progress);
    let r_hat = match ev0.residuals(theta_hat) {
        Ok(r) => r.norm_squared(),
        Err(_) => f64::NAN,
    };
    let s2 = u.s2;
    let se = if u.stderr[i].is_finite() && u.stderr[i] > 0.0 {
        u.stderr[i]
    } else {
        0.1
    };
    let side = |dir: f64| -> Vec<(f64, f64)> {
        let mut pts = vec![];
        let mut th = theta_hat.clone();
        for &tau in &TAUS {
            let v = theta_hat[i] + dir * tau * se;
            let at_bound = v <= p.lo || v >= p.hi;
            th[i] = v.clamp(p.lo, p.hi);
            let ev = Evaluator::with_fixed(setup, sims, progress, th.clone(), i);
            let delta = match solve(ev, &th, Method::LevenbergMarquardt, settings.max_iters) {
                Ok(run) => {
                    th = run.theta;
                    (2.0 * run.cost - r_hat) / s2
                }
                Err(_) => f64::NAN,
            };
            pts.push((th[i], delta));
            if delta.is_nan() || delta > CHI2_95 || at_bound {
                break;
            }
        }
        pts
    };
    let (down, up) = rayon::join(|| side(-1.0), || side(1.0));
    let end = |pts: &[(f64, f64)]| -> f64 {
        let mut prev = (theta_hat[i], 0.0_f64);
        for &(t, d) in pts {
            if d.is_nan() {
                return f64::NAN;
            }
            if d > CHI2_95 {
                let (a, b) = (prev.1.max(0.0).sqrt(), d.sqrt());
                let f = (CHI2_95.sqrt() - a) / (b - a);
                return prev.0 + f * (t - prev.0);
            }
            prev = (t, d);
        }
        f64::NAN
    };
    let (lo, hi) = (end(&down), end(&up));
    let mut grid: Vec<(f64, f64)> = down.iter().rev().copied().collect();
    grid.push((theta_hat[i], 0.0));
    grid.extend(up.iter().copied());
    let nat = |t: f64| {
        if t.is_nan() {
            f64::NAN
        } else {
            p.from_theta(t)
        }
    };
    Profile {
        values: grid.iter().map(|g| p.from_theta(g.0)).collect(),
        delta: grid.iter().map(|g| g.1).collect(),
        ci95: [nat(lo), nat(hi)],
    }
}

/// The column space of a tall matrix `A` (rank-revealing), for the squared norm of a
/// vector's projection onto it. `A = QR` (Householder), and the directions kept are the
/// left singular vectors `U_R` of the small `R` whose singular values exceed `1e-10` of
/// the largest (those of `A`): the projection is `‖U_Rᵀ (Qᵀ r)‖²`, with `Qᵀ r` applied
/// from the reflectors. Why not the SVD of `A` with its `m × k` left vectors: it costs
/// several times the QR on 10⁴–10⁵ rows, once per parameter checked.
struct Span {
    /// The QR of `A` and the kept directions in its `Q` coordinates (`k × kept`); `None`
    /// for an empty `A` (nothing to project onto).
    qr: Option<(
        nalgebra::linalg::QR<f64, nalgebra::Dyn, nalgebra::Dyn>,
        nalgebra::DMatrix<f64>,
    )>,
}

impl Span {
    /// The span of `a`'s columns (taken by value: the QR works in its storage, where a
    /// copy of the 40,000-row matrix per parameter checked was pure cost).
    fn of(a: nalgebra::DMatrix<f64>) -> Span {
        // nalgebra's decompositions panic on an empty matrix, so they are not asked; a fit
        // has more residuals than coordinates (`dof > 0`), so `A` is never wide.
        if a.is_empty() || a.nrows() < a.ncols() {
            return Span { qr: None };
        }
        let qr = a.qr();
        let Some(svd) = qr.r().try_svd(true, false, f64::EPSILON, 10_000) else {
            return Span { qr: None };
        };
        let smax = svd.singular_values.iter().cloned().fold(0.0, f64::max);
        let u = svd.u.expect("asked for");
        let keep: Vec<usize> = (0..svd.singular_values.len())
            .filter(|&i| svd.singular_values[i] > 1e-10 * smax)
            .collect();
        Span {
            qr: Some((qr, u.select_columns(keep.iter()))),
        }
    }

    /// `‖P r‖²`, `P` the orthogonal projector onto the span.
    fn projected_norm2(&self, r: &DVector<f64>) -> f64 {
        let Some((qr, u)) = &self.qr else {
            return 0.0;
        };
        let mut y = r.clone();
        qr.q_tr_mul(&mut y);
        u.tr_mul(&y.rows(0, u.nrows())).norm_squared()
    }
}

/// The 95% interval of one parameter after checking the linear approximation.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Checked {
    /// Interval end points in θ.
    pub lo: f64,
    /// Upper end in θ.
    pub hi: f64,
    /// Whether the linearised interval passed the check on both sides (and is returned).
    pub linear_ok: bool,
    /// The interval reaches the lower (upper) bound without the likelihood closing it.
    pub open: [bool; 2],
    /// Residual evaluations spent.
    pub evaluations: usize,
}

/// Checks the linearised interval of free parameter `k` against the likelihood along it,
/// and replaces it where the quadratic approximation fails.
///
/// `Δ(a) = (‖r(a)‖² − ‖r̂‖²)/s²` is evaluated with θ_k = a and the other coordinates
/// re-optimised to first order: `‖r(a)‖²` is replaced by the squared distance of `r(a)`
/// from the span of the other Jacobian columns (a "one-step profile", exact when the model
/// is linear in the others; one set of simulations per point). At each end of the
/// linearised interval the quadratic approximation predicts `Δ = 3.84`; if `Δ` lies in
/// `[1.92, 7.68]` there, that end is kept. Otherwise (or when the standard error is
/// infinite, or the interval leaves the bounds) the end is searched: expanding or
/// bisecting until `Δ` brackets 3.84, then interpolating in `√Δ`. A side on which `Δ`
/// stays below 3.84 up to the bound is reported open, at the bound.
#[allow(clippy::too_many_arguments)]
pub(crate) fn check_interval(
    ev: &Evaluator<'_>,
    theta_hat: &DVector<f64>,
    r_hat: &DVector<f64>,
    s2: f64,
    jac: &nalgebra::DMatrix<f64>,
    k: usize,
    se: f64,
    t: f64,
) -> Checked {
    let p = &ev.setup.free[k];
    // The span of the other columns (rank-revealing); coordinates held at a bound stay
    // there.
    let (lo_b, hi_b) = (ev.setup.lower(), ev.setup.upper());
    let movable: Vec<usize> = (0..jac.ncols())
        .filter(|&j| {
            let w = 1e-9 * (hi_b[j] - lo_b[j]).abs().max(1.0);
            j != k && theta_hat[j] > lo_b[j] + w && theta_hat[j] < hi_b[j] - w
        })
        .collect();
    let span = Span::of(jac.select_columns(movable.iter()));
    // The same first-order re-optimisation applied at the optimum, so that Δ(θ̂) = 0.
    let base = r_hat.norm_squared() - span.projected_norm2(r_hat);
    let mut evaluations = 0usize;
    let mut delta = |a: f64| -> f64 {
        evaluations += 1;
        let mut th = theta_hat.clone();
        th[k] = a;
        match ev.residuals(&th) {
            Ok(r) => (r.norm_squared() - span.projected_norm2(&r) - base) / s2,
            Err(_) => f64::INFINITY,
        }
    };
    let th0 = theta_hat[k];
    let lin = |dir: f64| th0 + dir * t * se;
    let mut ends = [f64::NAN; 2];
    let mut ok = [false; 2];
    let mut open = [false; 2];
    for (side, dir) in [(0usize, -1.0), (1usize, 1.0)] {
        let bound = if dir < 0.0 { p.lo } else { p.hi };
        let inside = |a: f64| a.is_finite() && (a - bound) * dir < 0.0;
        let a1 = lin(dir);
        // Bracket: a_in with Δ <= χ², a_out with Δ > χ².
        let (mut a_in, mut d_in) = (th0, 0.0_f64);
        let mut out: Option<(f64, f64)> = None;
        if inside(a1) && se > 0.0 {
            let d1 = delta(a1);
            if (0.5 * CHI2_95..=2.0 * CHI2_95).contains(&d1) {
                ends[side] = a1;
                ok[side] = true;
                continue;
            }
            if d1 > CHI2_95 {
                out = Some((a1, d1));
            } else {
                (a_in, d_in) = (a1, d1.max(0.0));
                let mut step = t * se;
                for _ in 0..12 {
                    step *= 2.0;
                    let a = th0 + dir * step;
                    if !inside(a) {
                        break;
                    }
                    let d = delta(a);
                    if d > CHI2_95 {
                        out = Some((a, d));
                        break;
                    }
                    (a_in, d_in) = (a, d.max(0.0));
                }
            }
        }
        if out.is_none() {
            let d = delta(bound);
            if d <= CHI2_95 {
                ends[side] = bound;
                open[side] = true;
                continue;
            }
            out = Some((bound, d));
        }
        let (mut a_out, mut d_out) = out.unwrap();
        // Refine: interpolate in √Δ (linear in θ for a linear model), then bisect-safe.
        for _ in 0..5 {
            let (si, so) = (d_in.sqrt(), d_out.min(1e6).sqrt());
            let f = ((CHI2_95.sqrt() - si) / (so - si)).clamp(0.1, 0.9);
            let a = a_in + f * (a_out - a_in);
            let d = delta(a);
            if d > CHI2_95 {
                (a_out, d_out) = (a, d);
            } else {
                (a_in, d_in) = (a, d.max(0.0));
            }
            if (a_out - a_in).abs() < 1e-3 * (t * se).min(1.0) {
                break;
            }
        }
        let (si, so) = (d_in.sqrt(), d_out.min(1e6).sqrt());
        let f = ((CHI2_95.sqrt() - si) / (so - si)).clamp(0.0, 1.0);
        ends[side] = a_in + f * (a_out - a_in);
    }
    Checked {
        lo: ends[0],
        hi: ends[1],
        linear_ok: ok[0] && ok[1],
        open,
        evaluations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// `‖P r‖²` against the normal equations' fit `‖A (AᵀA)⁻¹ Aᵀ r‖²` on a well-posed
    /// matrix, and a repeated column (rank 2 of 3) that must not count twice.
    #[test]
    fn span_projects_like_least_squares_and_reveals_rank() {
        let m = 200;
        let a = DMatrix::from_fn(m, 3, |i, j| {
            let t = i as f64 / m as f64;
            [1.0, t, (7.0 * t).sin()][j]
        });
        let r = DVector::from_fn(m, |i, _| ((i * 37 % 11) as f64 - 5.0) + 0.3 * i as f64);
        let ata = a.transpose() * &a;
        let fit = &a * ata.try_inverse().unwrap() * (a.transpose() * &r);
        let want = fit.norm_squared();
        let got = Span::of(a.clone()).projected_norm2(&r);
        assert!((got - want).abs() < 1e-12 * want, "{got} vs {want}");
        // The second column repeated: the same span, rank 2 + the sine.
        let dup = DMatrix::from_fn(m, 4, |i, j| a[(i, [0, 1, 1, 2][j])]);
        let got_dup = Span::of(dup).projected_norm2(&r);
        assert!((got_dup - want).abs() < 1e-10 * want, "{got_dup} vs {want}");
        // Nothing to project onto.
        assert_eq!(Span::of(DMatrix::zeros(m, 0)).projected_norm2(&r), 0.0);
    }
}
