//! The design criteria, on an information matrix `M` in relative coordinates
//! ([`super::information`]) and the target parameters `T`:
//!
//! * `a` (A-optimal): `Σ_{j∈T} var_j` — the sum of the targets' squared relative
//!   standard errors, `tr(Kᵀ M⁻¹ K)` with `K` the target columns of the identity;
//! * `c` (c-optimal): the same for exactly one target, `cᵀ M⁻¹ c`;
//! * `d` (D_s-optimal): `ln det(Kᵀ M⁻¹ K)`, the log-volume of the targets' joint
//!   confidence ellipsoid with the other free parameters unknown (D-optimal when every
//!   free parameter is a target).
//!
//! All three are convex in the weights of a design (`M` linear in them); smaller is better.
//! A target direction that `M` does not inform at all makes the criterion infinite.

use nalgebra::{DMatrix, SymmetricEigen};

/// Relative eigenvalue cutoff below which an information direction counts as empty.
pub const RCOND: f64 = 1e-12;

/// The criterion of a design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criterion {
    /// A-optimal: sum of the targets' relative variances.
    A,
    /// c-optimal: one target's relative variance.
    C,
    /// D_s-optimal: log det of the targets' relative covariance.
    D,
}

impl Criterion {
    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Criterion::A => "a",
            Criterion::C => "c",
            Criterion::D => "d",
        }
    }

    /// The criterion by its command-line name.
    pub fn from_name(s: &str) -> Option<Criterion> {
        match s {
            "a" => Some(Criterion::A),
            "c" => Some(Criterion::C),
            "d" => Some(Criterion::D),
            _ => None,
        }
    }

    /// Its value on the targets' covariance block `kmk = Kᵀ M⁻¹ K` (see the module docs).
    pub fn value_of(self, kmk: &DMatrix<f64>) -> f64 {
        if kmk.iter().any(|v| !v.is_finite()) {
            return f64::INFINITY;
        }
        match self {
            Criterion::A | Criterion::C => kmk.trace(),
            Criterion::D => match kmk.clone().cholesky() {
                Some(ch) => 2.0 * ch.l().diagonal().iter().map(|d| d.ln()).sum::<f64>(),
                None => f64::INFINITY,
            },
        }
    }

    /// Its value at information `m` for the targets `t` (indices of free parameters).
    pub fn value(self, m: &DMatrix<f64>, t: &[usize]) -> f64 {
        self.value_of(&target_covariance(m, t))
    }
}

/// The covariance of everything, `M⁻¹`, with `inf` on the diagonal (and NaN off it) of
/// every parameter touched by a direction that `m` does not inform.
pub fn covariance(m: &DMatrix<f64>) -> DMatrix<f64> {
    let (mut cov, blind) = inverse_and_blind(m);
    let p = m.nrows();
    for i in 0..p {
        for j in 0..p {
            if blind[i] || blind[j] {
                cov[(i, j)] = if i == j { f64::INFINITY } else { f64::NAN };
            }
        }
    }
    cov
}

/// `Kᵀ M⁻¹ K` for the targets `t`: their block of [`covariance`].
pub fn target_covariance(m: &DMatrix<f64>, t: &[usize]) -> DMatrix<f64> {
    let cov = covariance(m);
    DMatrix::from_fn(t.len(), t.len(), |a, b| cov[(t[a], t[b])])
}

/// Pseudo-inverse of a symmetric positive semi-definite matrix (eigenvalues below
/// [`RCOND`] of the largest count as zero), after equilibration.
pub fn pseudo_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    inverse_and_blind(m).0
}

/// [`pseudo_inverse`] and, per parameter, whether a direction `m` does not inform (an
/// eigenvalue dropped) touches it: what [`covariance`] marks as unknown.
fn inverse_and_blind(m: &DMatrix<f64>) -> (DMatrix<f64>, Vec<bool>) {
    let p = m.nrows();
    let (d, ms) = equilibrate(m);
    let eig = SymmetricEigen::new(ms);
    let lmax = eig.eigenvalues.iter().cloned().fold(0.0_f64, f64::max);
    let mut inv = DMatrix::zeros(p, p);
    let mut blind = vec![false; p];
    for (k, &l) in eig.eigenvalues.iter().enumerate() {
        let v = eig.eigenvectors.column(k);
        if l > RCOND * lmax && lmax > 0.0 {
            inv += v * v.transpose() / l;
        } else {
            for i in 0..p {
                if v[i].abs() > 1e-6 {
                    blind[i] = true;
                }
            }
        }
    }
    for i in 0..p {
        for j in 0..p {
            inv[(i, j)] *= d[i] * d[j];
        }
    }
    (inv, blind)
}

/// `(d, D M D)` with `D = diag(d)`, `d_i = 1/√M_ii` (1 where `M_ii = 0`): unit diagonal,
/// so that the eigenvalue cutoff is scale-free.
pub(super) fn equilibrate(m: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    let p = m.nrows();
    let d: Vec<f64> = (0..p)
        .map(|i| {
            let v = m[(i, i)];
            if v > 0.0 && v.is_finite() {
                1.0 / v.sqrt()
            } else {
                1.0
            }
        })
        .collect();
    let ms = DMatrix::from_fn(p, p, |i, j| m[(i, j)] * d[i] * d[j]);
    (d, ms)
}

/// Correlation matrix of a covariance (NaN where a variance is not finite).
pub fn correlation(cov: &DMatrix<f64>) -> DMatrix<f64> {
    let p = cov.nrows();
    DMatrix::from_fn(p, p, |i, j| {
        let (a, b) = (cov[(i, i)], cov[(j, j)]);
        if i == j && a.is_finite() {
            1.0
        } else if a.is_finite() && b.is_finite() && a > 0.0 && b > 0.0 {
            cov[(i, j)] / (a * b).sqrt()
        } else {
            f64::NAN
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_uninformed_direction_has_infinite_variance() {
        // Parameters 0 and 1 enter only as their sum: the information is singular.
        let m = DMatrix::from_row_slice(3, 3, &[1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 4.0]);
        let cov = covariance(&m);
        assert!(cov[(0, 0)].is_infinite() && cov[(1, 1)].is_infinite());
        assert!((cov[(2, 2)] - 0.25).abs() < 1e-14);
        assert!(Criterion::A.value(&m, &[0]).is_infinite());
        assert!((Criterion::C.value(&m, &[2]) - 0.25).abs() < 1e-14);
    }

    #[test]
    fn d_criterion_is_the_log_det_of_the_target_block() {
        let m: DMatrix<f64> = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let inv = m.clone().try_inverse().unwrap();
        let want = inv.determinant().ln();
        assert!((Criterion::D.value(&m, &[0, 1]) - want).abs() < 1e-12);
        // One target: ln of its variance with the other parameter unknown.
        assert!((Criterion::D.value(&m, &[0]) - inv[(0, 0)].ln()).abs() < 1e-12);
    }
}

/// How the criterion is taken over the samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Aggregate {
    /// Its mean over the samples.
    Expected,
    /// Its largest value over the samples.
    Minimax,
}

impl Aggregate {
    /// The name on the command line and in PLAN.json.
    pub fn name(self) -> &'static str {
        match self {
            Aggregate::Expected => "expected",
            Aggregate::Minimax => "minimax",
        }
    }

    /// By its name.
    pub fn from_name(s: &str) -> Option<Aggregate> {
        match s {
            "expected" => Some(Aggregate::Expected),
            "minimax" => Some(Aggregate::Minimax),
            _ => None,
        }
    }

    /// The aggregate of per-sample values.
    pub fn of(self, values: impl IntoIterator<Item = f64>) -> f64 {
        let mut n = 0usize;
        let mut acc = match self {
            Aggregate::Expected => 0.0,
            Aggregate::Minimax => f64::NEG_INFINITY,
        };
        for v in values {
            n += 1;
            acc = match self {
                Aggregate::Expected => acc + v,
                Aggregate::Minimax => acc.max(v),
            };
        }
        match self {
            Aggregate::Expected if n > 0 => acc / n as f64,
            _ => acc,
        }
    }
}
