//! How much of what the fit knows about each rig parameter comes from each trace: the
//! traces' **leverage** (share of the information), from the per-trace blocks of `JᵀJ`.
//!
//! **Each trace's information, its own nuisances profiled out.** A trace's residuals
//! depend on the rig parameters (the first `nf` Jacobian columns) and on coordinates of
//! its own: its initial position, and any other per-trace column (whatever the problem
//! adds: a [`TraceRows`] lists them; the pressure offsets are already projected out of
//! the residuals and the Jacobian). Those columns touch no other trace's rows, so the
//! fit's information about the rig parameters with *every* nuisance profiled out is the
//! exact sum of per-trace terms `H = Σ_t H_t`, with
//!
//! `H_t = J_gᵀJ_g − J_gᵀN (NᵀN)⁺ NᵀJ_g` over the rows of trace `t`
//!
//! (`J_g` its rig columns, `N` its nuisance columns): what trace `t` says about the rig
//! parameters once its own start position and the like are fitted. Counting `J_gᵀJ_g`
//! alone would credit a trace with information its nuisances absorb (a trace that only
//! tells where it started would count as informing the rig).
//!
//! **What "share" means.** Information about one parameter is taken with the other rig
//! parameters profiled out too (`1/(H⁻¹)_ii`, computed as a Schur complement with a
//! pseudo-inverse so that it stays defined when some other direction is not informed):
//! that is what its standard error is made of. The share of trace `t` in parameter `i` is
//! the part of that information lost without it,
//!
//! `share_ti = 1 − info_i(H − H_t) / info_i(H)`,
//!
//! so that without trace `t` the parameter's variance grows by `1/(1 − share_ti)`. A share
//! of 1 means the other traces cannot determine the parameter at all (the valve-switch
//! run and `v_p0`); shares of different traces need not add up to 1 (two traces that
//! each repeat the other have small shares; two that each fix one half of a correlated
//! pair have large ones).
//!
//! **Dominated parameters.** A parameter one trace informs for at least
//! [`DOMINANT_SHARE`] is *dominated* by it: a leave-one-out estimate without that trace
//! is an extrapolation by a factor of ten or more in variance, and the spread of such
//! estimates measures nothing about how the traces agree. The between-trace intervals
//! ([`super::between`]) leave dominated parameters out, and the leave-one-out estimate
//! without the dominating trace holds them at the fit's values. Holding a parameter
//! changes the others' shares of that trace (its correlations no longer cost them
//! information), so each trace's shares are recomputed with the parameters it dominates
//! held until no new one appears; each parameter keeps the share of the round that
//! judged it.

use nalgebra::{DMatrix, DVector};

/// Share of one trace in a parameter's information at and above which the parameter is
/// dominated by that trace (its variance would grow tenfold without it).
pub const DOMINANT_SHARE: f64 = 0.9;

/// Relative eigenvalue cutoff (of a matrix scaled to a unit diagonal) below which a
/// direction counts as not informed.
pub const RCOND: f64 = 1e-10;

/// The rows of one trace in the residual vector and its own Jacobian columns.
#[derive(Debug, Clone)]
pub struct TraceRows {
    /// First residual.
    pub start: usize,
    /// Number of residuals.
    pub len: usize,
    /// The trace's own (nuisance) columns: its initial position and any other per-trace
    /// coordinate of the problem.
    pub nuisance_cols: Vec<usize>,
}

/// Each trace's information about the rig parameters and its score, its own nuisance
/// columns profiled out.
#[derive(Debug, Clone)]
pub struct TraceInformation {
    /// `H_t` (`nf × nf`, fitted coordinates) per trace.
    pub info: Vec<DMatrix<f64>>,
    /// The projected score `J̃_gᵀ r` per trace (`Σ_t` is zero at an interior optimum).
    pub score: Vec<DVector<f64>>,
}

impl TraceInformation {
    /// The per-trace blocks of the Jacobian `jac` (first `nf` columns the rig
    /// parameters) at residuals `r`.
    pub fn new(
        jac: &DMatrix<f64>,
        r: &DVector<f64>,
        nf: usize,
        traces: &[TraceRows],
    ) -> TraceInformation {
        let mut info = vec![];
        let mut score = vec![];
        for t in traces {
            let jg = jac.view((t.start, 0), (t.len, nf));
            let rt = r.rows(t.start, t.len);
            let mut h = jg.tr_mul(&jg);
            let mut s = jg.tr_mul(&rt);
            if !t.nuisance_cols.is_empty() {
                let q = t.nuisance_cols.len();
                let n = DMatrix::from_fn(t.len, q, |i, j| jac[(t.start + i, t.nuisance_cols[j])]);
                let nn_pinv = pseudo_inverse(&n.tr_mul(&n));
                let b = jg.tr_mul(&n);
                let nr = n.tr_mul(&rt);
                h -= &b * &nn_pinv * b.transpose();
                s -= &b * (&nn_pinv * nr);
            }
            // Symmetric by construction up to rounding; keep it exactly so.
            let h = (&h + h.transpose()) * 0.5;
            info.push(h);
            score.push(s);
        }
        TraceInformation { info, score }
    }

    /// `H = Σ_t H_t`.
    pub fn total(&self) -> DMatrix<f64> {
        let nf = self.info.first().map_or(0, |h| h.nrows());
        self.info.iter().fold(DMatrix::zeros(nf, nf), |a, h| a + h)
    }
}

/// Who informs which parameter ([`TraceInformation`] → shares and dominated parameters).
#[derive(Debug, Clone)]
pub struct Leverage {
    /// `share[t][i]`: the share of trace `t` in parameter `i`'s information (NaN where
    /// the fit has no information about `i` at all).
    pub share: Vec<Vec<f64>>,
    /// The trace that dominates parameter `i`, if one does.
    pub dominant: Vec<Option<usize>>,
}

impl Leverage {
    /// Shares and dominated parameters of per-trace informations `info`.
    pub fn new(info: &TraceInformation) -> Leverage {
        let g = info.info.len();
        let nf = info.info.first().map_or(0, |h| h.nrows());
        let total = info.total();
        let mut share = vec![vec![f64::NAN; nf]; g];
        let mut dominant: Vec<Option<usize>> = vec![None; nf];
        for (t, h) in info.info.iter().enumerate() {
            let without = &total - h;
            // What trace `t` alone determines, found round by round with the earlier
            // rounds' parameters held (as the leave-one-out estimate without `t` holds
            // them).
            let mut held = vec![false; nf];
            loop {
                let keep: Vec<usize> = (0..nf).filter(|&i| !held[i]).collect();
                let mut new = vec![];
                for &i in &keep {
                    let full = profiled_information(&total, i, &keep);
                    share[t][i] = if full > 0.0 {
                        let rest = profiled_information(&without, i, &keep);
                        (1.0 - rest / full).clamp(0.0, 1.0)
                    } else {
                        f64::NAN
                    };
                    if share[t][i] >= DOMINANT_SHARE {
                        new.push(i);
                    }
                }
                if new.is_empty() {
                    break;
                }
                for i in new {
                    held[i] = true;
                }
            }
        }
        // A parameter two traces each dominate (each fixes one half of a correlated
        // pair) goes to the one with the larger share.
        for (i, d) in dominant.iter_mut().enumerate() {
            *d = (0..g)
                .filter(|&t| share[t][i] >= DOMINANT_SHARE)
                .max_by(|&a, &b| share[a][i].total_cmp(&share[b][i]).then(b.cmp(&a)));
        }
        Leverage { share, dominant }
    }

    /// The parameters no trace dominates, in order: the ones a between-trace interval
    /// is computed for.
    pub fn undominated(&self) -> Vec<usize> {
        (0..self.dominant.len())
            .filter(|&i| self.dominant[i].is_none())
            .collect()
    }
}

/// Information about parameter `i` in `m` with the other parameters of `keep` profiled
/// out (the rest held): `m_ii − m_iOᵀ m_OO⁺ m_Oi`, never below 0.
pub fn profiled_information(m: &DMatrix<f64>, i: usize, keep: &[usize]) -> f64 {
    let others: Vec<usize> = keep.iter().copied().filter(|&j| j != i).collect();
    let mii = m[(i, i)];
    if others.is_empty() {
        return mii.max(0.0);
    }
    let moo = DMatrix::from_fn(others.len(), others.len(), |a, b| m[(others[a], others[b])]);
    let mio = DVector::from_fn(others.len(), |a, _| m[(i, others[a])]);
    let explained = mio.dot(&(pseudo_inverse(&moo) * &mio));
    (mii - explained).max(0.0)
}

/// Pseudo-inverse of a symmetric positive semi-definite matrix: scaled to a unit
/// diagonal (the θ coordinates differ in size), eigenvalues below [`RCOND`] of the
/// largest dropped. NaN throughout for a matrix with a non-finite entry.
pub fn pseudo_inverse(m: &DMatrix<f64>) -> DMatrix<f64> {
    let n = m.nrows();
    if !m.iter().all(|x| x.is_finite()) {
        // No eigen-decomposition of a NaN (it would not converge): nothing is known.
        return DMatrix::from_element(n, n, f64::NAN);
    }
    let d: Vec<f64> = (0..n)
        .map(|i| {
            let v = m[(i, i)];
            if v > 0.0 {
                1.0 / v.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let ms = DMatrix::from_fn(n, n, |i, j| m[(i, j)] * d[i] * d[j]);
    let eig = ms.symmetric_eigen();
    let top = eig.eigenvalues.iter().cloned().fold(0.0, f64::max);
    let mut inv = DMatrix::zeros(n, n);
    for k in 0..n {
        let lam = eig.eigenvalues[k];
        if lam > RCOND * top && lam > 0.0 {
            let v = eig.eigenvectors.column(k);
            inv += v * v.transpose() / lam;
        }
    }
    DMatrix::from_fn(n, n, |i, j| inv[(i, j)] * d[i] * d[j])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two rig parameters `a`, `b` and three traces with a start column each: trace 0
    /// informs `a` and `b`, traces 1 and 2 `a` only.
    fn blocks() -> (DMatrix<f64>, DVector<f64>, Vec<TraceRows>) {
        let n = 20;
        let g = 3;
        let mut j = DMatrix::zeros(g * n, 2 + g);
        for t in 0..g {
            for k in 0..n {
                let x = k as f64 / n as f64;
                let row = t * n + k;
                j[(row, 2 + t)] = 1.0;
                j[(row, 0)] = x;
                if t == 0 {
                    j[(row, 1)] = (x * 7.0).sin();
                }
            }
        }
        let r = DVector::zeros(g * n);
        let rows = (0..g)
            .map(|t| TraceRows {
                start: t * n,
                len: n,
                nuisance_cols: vec![2 + t],
            })
            .collect();
        (j, r, rows)
    }

    #[test]
    fn a_parameter_one_trace_alone_informs_is_dominated_by_it() {
        let (j, r, rows) = blocks();
        let info = TraceInformation::new(&j, &r, 2, &rows);
        let lev = Leverage::new(&info);
        // b: only trace 0 has its column.
        assert_eq!(lev.dominant[1], Some(0));
        assert!((lev.share[0][1] - 1.0).abs() < 1e-9, "{:?}", lev.share);
        // a: its column is the same in all three traces. Without trace 0, b is held
        // (only trace 0 informs it) and trace 0 had a third of a's information. Without
        // trace 1 or 2, b stays free and takes some of trace 0's information about a, so
        // each of those two has more than a third, equally.
        assert_eq!(lev.dominant[0], None);
        assert!(
            (lev.share[0][0] - 1.0 / 3.0).abs() < 1e-9,
            "{:?}",
            lev.share
        );
        assert!((lev.share[1][0] - lev.share[2][0]).abs() < 1e-9);
        assert!(lev.share[1][0] > 1.0 / 3.0 + 0.01 && lev.share[1][0] < 0.5);
        assert_eq!(lev.undominated(), vec![0]);
    }

    #[test]
    fn a_column_the_nuisance_absorbs_carries_no_information() {
        // Trace 0's column of `a` is constant: its start position explains it entirely, so
        // that trace has no information about `a`, and the others share it.
        let n = 30;
        let mut j = DMatrix::zeros(3 * n, 4);
        for t in 0..3 {
            for k in 0..n {
                let row = t * n + k;
                j[(row, 1 + t)] = 1.0;
                j[(row, 0)] = if t == 0 { 2.5 } else { k as f64 };
            }
        }
        let r = DVector::zeros(3 * n);
        let rows: Vec<TraceRows> = (0..3)
            .map(|t| TraceRows {
                start: t * n,
                len: n,
                nuisance_cols: vec![1 + t],
            })
            .collect();
        let info = TraceInformation::new(&j, &r, 1, &rows);
        assert!(info.info[0][(0, 0)].abs() < 1e-9, "{}", info.info[0]);
        let lev = Leverage::new(&info);
        assert!(lev.share[0][0] < 1e-9);
        assert!((lev.share[1][0] - 0.5).abs() < 1e-9);
        // Without the profiling, J_gᵀJ_g would have given trace 0 a share of
        // 30·2.5² / (30·2.5² + 2 Σ k²) = 0.0103: it must not count.
        assert_eq!(lev.dominant[0], None);
    }

    #[test]
    fn a_jacobian_with_a_nan_gives_no_shares_and_no_dominance() {
        let (mut j, r, rows) = blocks();
        j[(3, 0)] = f64::NAN;
        let lev = Leverage::new(&TraceInformation::new(&j, &r, 2, &rows));
        assert!(
            lev.dominant.iter().all(|d| d.is_none()),
            "{:?}",
            lev.dominant
        );
    }

    #[test]
    fn correlated_halves_each_lose_the_pair_without_their_trace() {
        // Trace 0 informs a + b, trace 1 informs a − b: neither parameter is determined
        // without either trace, so each trace has a share of 1 in both, although each
        // parameter is informed by both traces.
        let n = 10;
        let mut j = DMatrix::zeros(2 * n, 4);
        for t in 0..2 {
            for k in 0..n {
                let row = t * n + k;
                let x = (k as f64 + 1.0) / n as f64;
                j[(row, 0)] = x;
                j[(row, 1)] = if t == 0 { x } else { -x };
                j[(row, 2 + t)] = (k as f64 * 1.3).cos();
            }
        }
        let rows: Vec<TraceRows> = (0..2)
            .map(|t| TraceRows {
                start: t * n,
                len: n,
                nuisance_cols: vec![2 + t],
            })
            .collect();
        let info = TraceInformation::new(&j, &DVector::zeros(2 * n), 2, &rows);
        let lev = Leverage::new(&info);
        for t in 0..2 {
            for i in 0..2 {
                assert!(lev.share[t][i] > 0.999, "{:?}", lev.share);
            }
        }
        assert!(lev.dominant.iter().all(|d| d.is_some()));
    }
}
