//! Linearised uncertainty of a least-squares fit: covariance, standard errors, correlation,
//! Student-t confidence intervals and plain-words identifiability warnings.
//!
//! Why linearised: at the optimum the model is replaced by its tangent `r(x) ≈ r* + J·δ`, so
//! the parameter covariance is `s²·(JᵀJ)⁻¹` with the residual variance `s² = ‖r‖²/(n−p)`.
//! That is cheap (no extra simulations) and calibrated when the noise is small compared with
//! the curvature of the model; the test suite checks the coverage on a nonlinear model.
//!
//! Why SVD and not an inverse: `(JᵀJ)⁻¹` is formed from the SVD of the column-equilibrated
//! Jacobian (`J·S⁻¹`, `S` = column norms), so the conditioning is never squared, badly
//! scaled units do not look like rank deficiency, and directions whose singular value falls
//! below a relative cutoff are *reported* (as [`Uncertainty::singular_directions`], infinite
//! standard errors and a warning) instead of producing enormous meaningless numbers.
//!
//! Everything here is in the *fitted* coordinates (whatever parametrisation the solver saw,
//! e.g. logarithms of positive parameters); mapping intervals to natural units is the
//! caller's business, and [`identifiability_warnings`] takes the natural values for that.

use crate::fit::vocabulary::verdict::{Warning, WarningKind};
use crate::numfmt::{interval, sig};
use nalgebra::{DMatrix, DVector};

/// Default relative singular-value cutoff of [`from_jacobian`]: singular values of the
/// column-equilibrated Jacobian below `RCOND·σ_max` count as zero. At a condition number of
/// 1e10 the variance along that direction is 1e20 times the best one — not a measurement.
pub const RCOND: f64 = 1e-10;

/// A parameter whose squared projection onto the singular subspace exceeds this is treated
/// as not identifiable (infinite standard error).
const NULL_TOL: f64 = 1e-8;

/// Above this condition number of the equilibrated Jacobian a full-rank fit still gets an
/// "ill-conditioned" warning.
const COND_WARN: f64 = 1e8;

/// |correlation| above which two parameters are reported as strongly correlated (the fit's
/// warning and the batch report's column use the same figure).
pub const CORRELATION_WARN: f64 = 0.95;

/// Iteration cap of the SVD (it converges in a few sweeps for finite input).
const SVD_MAX_ITER: usize = 10_000;

/// Relative tolerance of runs whose derivative must approximate the exact solution's
/// rather than the discrete one a fit minimises: the plan's predictions
/// ([`crate::plan`]) and the Jacobian accuracy tests. The derivative of the discrete
/// solution differs from the exact one by up to `~1e4·rtol` relative on the lightly
/// damped oil-column dynamics (measured on the test traces: 1.5e-3 at 1e-7, 1.6e-4 at
/// 1e-8, 2e-5 at 1e-9), so 1e-10 gives a few 1e-6.
///
/// The fit's own covariance does not use it: the estimate is the optimum of
/// the discrete problem at the fit's tolerance, so the derivative of *that* problem
/// (exact, from the sensitivities) is the one its covariance needs. Against the old
/// covariance at 1e-10 the committed fits' standard errors moved by at most 2.8e-5 of
/// themselves, and the tight runs had cost over half of a fit.
pub const FINAL_RTOL: f64 = 1e-10;

/// Central-difference step in θ of the covariance's Jacobian where the sensitivities do
/// not cover the problem (a law with position triggers).
pub const FINAL_FD_STEP: f64 = 1e-4;

/// The linearised uncertainty of a fit, in the fitted coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Uncertainty {
    /// Covariance `s²·(JᵀJ)⁻¹`. Entries of parameters touched by a singular direction are
    /// `±inf` (the limit as the singular value goes to zero); all NaN if `dof == 0` (the
    /// noise level cannot be estimated) or the input was not finite.
    pub cov: DMatrix<f64>,
    /// Standard errors `√cov_ii` (`inf` for unidentifiable parameters).
    pub stderr: DVector<f64>,
    /// Correlation matrix. It does not depend on `s²`, so it is finite even when `dof == 0`;
    /// between two parameters on the same singular direction it is the limiting ±1-like
    /// value, between such a parameter and an identifiable one 0.
    pub correlation: DMatrix<f64>,
    /// True if JᵀJ is numerically singular (rank below the number of parameters) or the
    /// input was unusable.
    pub rank_deficient: bool,
    /// `σ_max/σ_min` of the column-equilibrated Jacobian (scale-free; `inf` if singular).
    pub condition_number: f64,
    /// Residual degrees of freedom `n − p` (0 if `n <= p`).
    pub dof: usize,
    /// Residual variance `‖r‖²/(n − p)`; NaN if `dof == 0`.
    pub s2: f64,
    /// Numerical rank of J (number of singular values above the cutoff).
    pub rank: usize,
    /// Unit vectors (fitted coordinates) along which the residuals do not change to first
    /// order: the combinations of parameters the data cannot determine.
    pub singular_directions: Vec<DVector<f64>>,
}

impl Uncertainty {
    /// The result for unusable input (non-finite values, mismatched sizes): all NaN, rank 0,
    /// flagged rank-deficient so that no caller mistakes it for a result.
    fn unusable(p: usize, dof: usize) -> Uncertainty {
        Uncertainty {
            cov: DMatrix::from_element(p, p, f64::NAN),
            stderr: DVector::from_element(p, f64::NAN),
            correlation: DMatrix::from_element(p, p, f64::NAN),
            rank_deficient: true,
            condition_number: f64::INFINITY,
            dof,
            s2: f64::NAN,
            rank: 0,
            singular_directions: Vec::new(),
        }
    }
}

/// Covariance, standard errors and correlation from the Jacobian `j` (rows = residuals,
/// columns = fitted parameters) and the residual vector `r` at the optimum, with the default
/// cutoff [`RCOND`]. Never panics: unusable input gives an all-NaN, rank-deficient result.
pub fn from_jacobian(j: &DMatrix<f64>, r: &DVector<f64>) -> Uncertainty {
    from_jacobian_with_rcond(j, r, RCOND)
}

/// [`from_jacobian`] with an explicit relative singular-value cutoff (for callers who know
/// their Jacobian is only accurate to, say, 1e-6 from finite differences).
pub fn from_jacobian_with_rcond(j: &DMatrix<f64>, r: &DVector<f64>, rcond: f64) -> Uncertainty {
    let (m, p) = j.shape();
    let n = r.len();
    let dof = n.saturating_sub(p);
    // The finiteness check and the column norms (for the equilibration below) in one
    // parallel pass over the columns: on a fit's 40,000-row Jacobian both were serial
    // passes of the calling thread.
    let stats = (m == n && r.iter().all(|v| v.is_finite()) && rcond.is_finite() && rcond >= 0.0)
        .then(|| crate::fit::evaluation::tall::column_stats(j, r))
        .flatten();
    let Some((_, norms)) = stats else {
        return Uncertainty::unusable(p, dof);
    };
    let s2 = if dof > 0 {
        r.norm_squared() / dof as f64
    } else {
        f64::NAN
    };
    if p == 0 {
        return Uncertainty {
            cov: DMatrix::zeros(0, 0),
            stderr: DVector::zeros(0),
            correlation: DMatrix::zeros(0, 0),
            rank_deficient: false,
            condition_number: 1.0,
            dof,
            s2,
            rank: 0,
            singular_directions: Vec::new(),
        };
    }

    // Column equilibration: S = column norms (1 for zero columns, which then give a zero
    // singular value with the unit vector of that parameter).
    let scale: Vec<f64> = norms
        .iter()
        .map(|&v| if v > 0.0 && v.is_finite() { v } else { 1.0 })
        .collect();
    // The SVD of the equilibrated `J S⁻¹` is that of `R S⁻¹`, `R` the (parallel, blocked)
    // QR factor of `J` (`J S⁻¹ = Q (R S⁻¹)`, `Q` orthonormal): a `p × p` SVD instead of one
    // of the tall matrix on the calling thread. At least p rows so that the SVD yields all
    // p right singular vectors; zero rows do not change JᵀJ.
    let r_j = crate::fit::evaluation::tsqr::r_factor(j);
    let mut js = DMatrix::<f64>::zeros(p, p);
    for c in 0..p {
        for i in 0..r_j.nrows() {
            js[(i, c)] = r_j[(i, c)] / scale[c];
        }
    }
    let Some(svd) = js.try_svd(false, true, f64::EPSILON, SVD_MAX_ITER) else {
        return Uncertainty::unusable(p, dof);
    };
    let Some(v_t) = svd.v_t.as_ref() else {
        return Uncertainty::unusable(p, dof);
    };
    let sv = &svd.singular_values;
    let smax = sv.iter().cloned().fold(0.0, f64::max);
    let smin = sv.iter().cloned().fold(f64::INFINITY, f64::min);
    let cutoff = smax * rcond;
    let keep: Vec<bool> = sv.iter().map(|&s| s > cutoff && s > 0.0).collect();
    let rank = keep.iter().filter(|&&k| k).count();
    let condition_number = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };

    // Unit-variance covariance in scaled coordinates (pseudo-inverse over the kept
    // directions) and projector onto the dropped ones.
    let mut cs = DMatrix::<f64>::zeros(p, p);
    let mut nproj = DMatrix::<f64>::zeros(p, p);
    let mut singular_directions = Vec::new();
    for (k, &kept) in keep.iter().enumerate() {
        let v = v_t.row(k).transpose();
        if kept {
            cs += (&v * v.transpose()) / (sv[k] * sv[k]);
        } else {
            nproj += &v * v.transpose();
            let d = DVector::from_iterator(p, (0..p).map(|a| v[a] / scale[a]));
            let dn = d.norm();
            if dn > 0.0 && dn.is_finite() {
                singular_directions.push(d / dn);
            }
        }
    }
    let null: Vec<bool> = (0..p).map(|a| nproj[(a, a)] > NULL_TOL).collect();

    let mut cov_unit = DMatrix::<f64>::zeros(p, p);
    let mut correlation = DMatrix::<f64>::zeros(p, p);
    for a in 0..p {
        for b in 0..p {
            let pinv = cs[(a, b)] / (scale[a] * scale[b]);
            let (cu, corr) = match (null[a], null[b]) {
                (false, false) => {
                    let d = (cs[(a, a)] * cs[(b, b)]).sqrt();
                    let corr = if d > 0.0 { cs[(a, b)] / d } else { 0.0 };
                    (pinv, corr)
                }
                (true, true) => {
                    let d = (nproj[(a, a)] * nproj[(b, b)]).sqrt();
                    let c = nproj[(a, b)] / d;
                    let cu = if a == b || c.abs() > 1e-6 {
                        c.signum() * f64::INFINITY
                    } else {
                        pinv
                    };
                    (cu, c)
                }
                _ => (pinv, 0.0),
            };
            cov_unit[(a, b)] = cu;
            correlation[(a, b)] = if a == b { 1.0 } else { corr.clamp(-1.0, 1.0) };
        }
    }
    let cov = cov_unit.map(|v| {
        if s2.is_nan() {
            f64::NAN
        } else if v.is_infinite() {
            v
        } else {
            v * s2
        }
    });
    let stderr = DVector::from_iterator(p, (0..p).map(|a| cov[(a, a)].max(0.0).sqrt()));
    let stderr = stderr.map(|v| if s2.is_nan() { f64::NAN } else { v });

    Uncertainty {
        cov,
        stderr,
        correlation,
        rank_deficient: rank < p,
        condition_number,
        dof,
        s2,
        rank,
        singular_directions,
    }
}

/// `P(|T| <= t)` for Student's t with `nu` degrees of freedom, by the finite series of
/// Abramowitz & Stegun 26.7.3–26.7.4 (exact for integer `nu`, elementary functions only).
fn t_central_prob(t: f64, nu: usize) -> f64 {
    let nuf = nu as f64;
    let th = (t / nuf.sqrt()).atan();
    let (s, c) = th.sin_cos();
    let c2 = c * c;
    if nu % 2 == 1 {
        let mut sum = 0.0;
        if nu > 1 {
            let mut term = c;
            sum = c;
            for k in 1..=(nu - 3) / 2 {
                let kf = k as f64;
                term *= c2 * (2.0 * kf) / (2.0 * kf + 1.0);
                sum += term;
            }
        }
        std::f64::consts::FRAC_2_PI * (th + s * sum)
    } else {
        let mut term = 1.0;
        let mut sum = 1.0;
        for k in 1..=(nu - 2) / 2 {
            let kf = k as f64;
            term *= c2 * (2.0 * kf - 1.0) / (2.0 * kf);
            sum += term;
        }
        s * sum
    }
}

/// Cornish–Fisher expansion of the t quantile around the normal quantile `z`
/// (Abramowitz & Stegun 26.7.5); error far below 1e-10 for `nu > 1000`.
fn t_cornish_fisher(z: f64, nu: f64) -> f64 {
    let z2 = z * z;
    let g1 = (z2 + 1.0) * z / 4.0;
    let g2 = ((5.0 * z2 + 16.0) * z2 + 3.0) * z / 96.0;
    let g3 = (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) * z / 384.0;
    let g4 = ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) * z / 92160.0;
    z + g1 / nu + g2 / (nu * nu) + g3 / nu.powi(3) + g4 / nu.powi(4)
}

/// Two-sided 95% quantile of Student's t (`P(T <= t) = 0.975`) for `dof` degrees of
/// freedom: the factor between a standard error and the half-width of a 95% confidence
/// interval when `s²` is estimated from the residuals. Exact (bisection on the closed-form
/// distribution function, ~1e-12) for `dof <= 1000`, Cornish–Fisher beyond (→ 1.95996).
/// `dof = 0` gives `inf`: with no residual degrees of freedom there is no interval.
pub fn t_quantile_975(dof: usize) -> f64 {
    const Z975: f64 = 1.959_963_984_540_054;
    match dof {
        0 => f64::INFINITY,
        1 => (0.475 * std::f64::consts::PI).tan(),
        2 => 0.95 / (2.0 * 0.975 * 0.025_f64).sqrt(),
        d if d > 1000 => t_cornish_fisher(Z975, d as f64),
        d => {
            let (mut lo, mut hi) = (Z975, 13.0);
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if t_central_prob(mid, d) < 0.95 {
                    lo = mid;
                } else {
                    hi = mid;
                }
                if hi - lo < 1e-13 {
                    break;
                }
            }
            0.5 * (lo + hi)
        }
    }
}

/// 95% confidence interval `value ± t₀.₉₇₅(dof)·stderr` in the fitted coordinates (map the
/// end points to natural units afterwards; for a log-parametrised value that gives the
/// correct asymmetric interval). Infinite for an infinite stderr or `dof = 0`.
pub fn ci95(value: f64, stderr: f64, dof: usize) -> (f64, f64) {
    let t = t_quantile_975(dof);
    let h = if stderr == 0.0 { 0.0 } else { t * stderr };
    (value - h, value + h)
}

fn fmt_combination(names: &[String], d: &DVector<f64>) -> String {
    let big = d.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
    let mut parts = Vec::new();
    for (i, &v) in d.iter().enumerate() {
        if v.abs() > 1e-3 * big {
            let sign = if v < 0.0 { "-" } else { "+" };
            parts.push(format!("{sign} {:.3}·{}", v.abs(), name_of(names, i)));
        }
    }
    let s = parts.join(" ");
    s.strip_prefix("+ ").map(str::to_string).unwrap_or(s)
}

fn name_of(names: &[String], i: usize) -> String {
    names
        .get(i)
        .cloned()
        .unwrap_or_else(|| format!("parameter {i}"))
}

/// Plain-words warnings a user should read before trusting the fitted values: a singular
/// (rank-deficient) JᵀJ with the parameter combinations the data cannot determine, strong
/// correlations (|ρ| > [`CORRELATION_WARN`], naming both parameters and ρ), 95% intervals
/// wider than the value itself, no residual degrees of freedom, and a very ill-conditioned
/// problem.
///
/// `names`, `values_natural` and `ci_natural` are per parameter (natural units, so the
/// messages show what the user knows); shorter slices are tolerated (missing names become
/// "parameter i", missing values skip the interval test).
pub fn identifiability_warnings(
    names: &[String],
    u: &Uncertainty,
    values_natural: &[f64],
    ci_natural: &[(f64, f64)],
) -> Vec<Warning> {
    let p = u.stderr.len();
    let mut w = Vec::new();
    if u.dof == 0 {
        w.push(Warning::new(
            WarningKind::Undetermined,
            "no residual degrees of freedom (no more observations than fitted parameters): \
             the noise level cannot be estimated, so no uncertainties are available"
                .to_string(),
        ));
    }
    if u.rank_deficient {
        if u.singular_directions.is_empty() {
            w.push(Warning::new(
                WarningKind::Undetermined,
                format!(
                    "the uncertainty analysis failed (non-finite Jacobian or residuals, or \
                 mismatched sizes): JᵀJ treated as singular, rank {} of {p}",
                    u.rank
                ),
            ));
        } else {
            w.push(
                Warning::new(
                    WarningKind::Undetermined,
                    format!(
                "JᵀJ is singular (numerical rank {} of {p}, condition number {}): the data \
                 cannot determine every parameter; fix some of them or add measurements that \
                 separate them",
                u.rank, sig(u.condition_number, 2)
            ),
                )
                .value(u.condition_number),
            );
            for d in &u.singular_directions {
                w.push(Warning::new(
                    WarningKind::Undetermined,
                    format!(
                        "changing the parameters along {} leaves the fit unchanged: these \
                     parameters are not identifiable separately",
                        fmt_combination(names, d)
                    ),
                ));
            }
        }
    } else if u.condition_number > COND_WARN {
        w.push(
            Warning::new(
                WarningKind::IllConditioned,
                format!(
                    "the fit is ill-conditioned (condition number {} of the scaled Jacobian): \
             small changes in the data move the parameters a lot",
                    sig(u.condition_number, 2)
                ),
            )
            .value(u.condition_number),
        );
    }
    for a in 0..p {
        for b in (a + 1)..p {
            let c = u.correlation[(a, b)];
            if c.is_finite() && c.abs() > CORRELATION_WARN {
                w.push(
                    Warning::new(
                        WarningKind::Correlated,
                        format!(
                    "{} and {} are strongly correlated (correlation {c:+.3}): the data mainly \
                     determine a combination of them, not each one",
                    name_of(names, a),
                    name_of(names, b)
                ),
                    )
                    .parameter(name_of(names, a))
                    .value(c),
                );
            }
        }
    }
    for i in 0..p.min(values_natural.len()).min(ci_natural.len()) {
        let v = values_natural[i];
        let (lo, hi) = ci_natural[i];
        let name = name_of(names, i);
        if !(lo.is_finite() && hi.is_finite()) {
            w.push(
                Warning::new(
                    WarningKind::Undetermined,
                    format!(
                        "{name} = {} has no finite 95% confidence interval: it is not determined \
                 by the data",
                        sig(v, 4)
                    ),
                )
                .parameter(name.clone())
                .value(v),
            );
        } else if (hi - lo).abs() > v.abs() {
            w.push(
                Warning::new(
                    WarningKind::Undetermined,
                    format!(
                        "the 95% confidence interval of {name}, [{}, {}], is wider than \
                 the value itself ({}): the data hardly determine {name}",
                        interval(lo, hi, 3)[0],
                        interval(lo, hi, 3)[1],
                        sig(v, 3)
                    ),
                )
                .parameter(name.clone())
                .value(v),
            );
        }
    }
    w
}

/// The uncertainty after `n` further linear nuisance parameters were eliminated from the
/// residuals by projection (the pressure sensor offsets): the residual variance is
/// re-estimated with `n` fewer degrees of freedom and the covariance scaled with it.
pub fn with_eliminated(mut u: Uncertainty, n: usize) -> Uncertainty {
    if n == 0 || u.dof <= n {
        return u;
    }
    let ratio = u.dof as f64 / (u.dof - n) as f64;
    u.dof -= n;
    u.s2 *= ratio;
    u.cov *= ratio;
    u.stderr *= ratio.sqrt();
    u
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_tables() {
        let table = [
            (1, 12.706_204_736),
            (2, 4.302_652_730),
            (3, 3.182_446_305),
            (4, 2.776_445_105),
            (5, 2.570_581_836),
            (10, 2.228_138_852),
            (30, 2.042_272_456),
            (100, 1.983_971_519),
            (1000, 1.962_339_081),
        ];
        for (dof, t) in table {
            let q = t_quantile_975(dof);
            assert!((q - t).abs() < 1e-8, "dof {dof}: {q} vs {t}");
        }
        assert!((t_quantile_975(1_000_000) - 1.959_966).abs() < 1e-5);
        assert!(t_quantile_975(0).is_infinite());
        // the two methods agree where they meet
        for d in [200usize, 500, 1000] {
            let cf = t_cornish_fisher(1.959_963_984_540_054, d as f64);
            assert!((cf - t_quantile_975(d)).abs() < 1e-9, "dof {d}");
        }
        // monotone decreasing
        let mut prev = f64::INFINITY;
        for d in 1..1500 {
            let q = t_quantile_975(d);
            assert!(q < prev, "dof {d}");
            prev = q;
        }
    }

    #[test]
    fn ci_is_symmetric_in_fitted_coordinates() {
        let (lo, hi) = ci95(1.0, 0.1, 5);
        assert!((hi - 1.0 - (1.0 - lo)).abs() < 1e-15);
        assert!((hi - 1.0 - 0.1 * 2.570_581_836).abs() < 1e-8);
        let (lo, hi) = ci95(1.0, 0.0, 0);
        assert_eq!((lo, hi), (1.0, 1.0));
        let (lo, hi) = ci95(1.0, f64::INFINITY, 4);
        assert!(lo == f64::NEG_INFINITY && hi == f64::INFINITY);
    }

    #[test]
    fn full_rank_matches_direct_inverse() {
        let j = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.5]);
        let r = DVector::from_vec(vec![0.1, -0.2, 0.05, 0.02]);
        let u = from_jacobian(&j, &r);
        let s2 = r.norm_squared() / 2.0;
        let direct = (j.transpose() * &j).try_inverse().unwrap() * s2;
        assert!((&u.cov - &direct).norm() < 1e-13 * direct.norm());
        assert!(!u.rank_deficient);
        assert_eq!(u.rank, 2);
        assert_eq!(u.dof, 2);
        assert!(
            (u.correlation[(0, 1)] - direct[(0, 1)] / (direct[(0, 0)] * direct[(1, 1)]).sqrt())
                .abs()
                < 1e-13
        );
    }

    #[test]
    fn bad_input_gives_nan_not_panic() {
        let j = DMatrix::from_row_slice(2, 1, &[1.0, f64::NAN]);
        let u = from_jacobian(&j, &DVector::zeros(2));
        assert!(u.rank_deficient && u.stderr[0].is_nan());
        let u = from_jacobian(&DMatrix::zeros(3, 2), &DVector::zeros(2));
        assert!(u.rank_deficient);
        let w = identifiability_warnings(&[], &u, &[], &[]);
        assert!(!w.is_empty());
        // empty problem
        let u = from_jacobian(&DMatrix::zeros(3, 0), &DVector::zeros(3));
        assert!(!u.rank_deficient && u.stderr.is_empty());
        // all-zero Jacobian
        let u = from_jacobian(
            &DMatrix::zeros(3, 2),
            &DVector::from_vec(vec![1.0, 2.0, 3.0]),
        );
        assert!(u.rank_deficient && u.rank == 0);
        assert!(u.stderr.iter().all(|v| v.is_infinite()));
        assert!(u.correlation.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn no_dof_means_nan_cov_but_finite_correlation() {
        let j = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        let u = from_jacobian(&j, &DVector::from_vec(vec![0.0, 0.0]));
        assert_eq!(u.dof, 0);
        assert!(u.s2.is_nan() && u.stderr.iter().all(|v| v.is_nan()));
        assert!(u.correlation.iter().all(|v| v.is_finite()));
        let w = identifiability_warnings(&["a".into(), "b".into()], &u, &[], &[]);
        assert!(w[0].contains("degrees of freedom"));
        // fewer observations than parameters: still no panic
        let j = DMatrix::from_row_slice(1, 3, &[1.0, 2.0, 3.0]);
        let u = from_jacobian(&j, &DVector::from_vec(vec![0.5]));
        assert!(u.rank_deficient && u.rank == 1 && u.singular_directions.len() == 2);
    }

    #[test]
    fn scaling_does_not_fake_rank_deficiency() {
        // columns differ by 1e12 in scale but are far from parallel
        let j = DMatrix::from_row_slice(3, 2, &[1e-6, 1e6, 2e-6, 0.0, 0.0, 3e6]);
        let u = from_jacobian(&j, &DVector::from_vec(vec![0.1, 0.2, 0.3]));
        assert!(!u.rank_deficient);
        assert!(u.condition_number < 10.0);
    }
}
