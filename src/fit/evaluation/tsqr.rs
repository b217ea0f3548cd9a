//! Tall-skinny QR: the R factor of a fit's Jacobian (tens of thousands of rows, a dozen
//! columns) computed block by block in parallel.
//!
//! Why its own module: the LM's step solve and the covariance both factor the whole
//! Jacobian, and either one done as a single Householder QR (or SVD) was serial work on the
//! calling thread while the other core waited. The blocks are a fixed number of
//! rows, so the result is the same bits for any thread count.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Rows per block of [`blocked_qr`]: a fixed count (not a share of the threads), so the
/// blocks and the order of their reduction, hence every bit of the result, are the same
/// for any thread count. 4096 rows × a dozen columns is a few hundred kB per block: large
/// enough that the final QR of the stacked R factors is negligible.
const QR_BLOCK_ROWS: usize = 4096;

/// `(R, first k entries of Qᵀr)` of the QR factorisation of the columns `cols` of `j`
/// (`k = min(rows, cols)`), as a tall-skinny QR: each block of [`QR_BLOCK_ROWS`] rows is
/// factored in parallel (Householder, `Qᵀr` applied without forming `Q`), the blocks' R
/// factors and reduced right-hand sides are stacked in block order and factored once
/// more. The same R and `Qᵀr` as one QR of the whole matrix up to rounding (an orthogonal
/// transformation of the same least-squares problem): why it exists is that the whole
/// factorisation of a fit's 40,000 × 10 Jacobian was serial main-thread work every
/// accepted LM step.
pub(crate) fn blocked_qr(
    j: &DMatrix<f64>,
    cols: &[usize],
    r: &DVector<f64>,
) -> (DMatrix<f64>, DVector<f64>) {
    let (m, n) = (j.nrows(), cols.len());
    let factor = |a: DMatrix<f64>, mut b: DVector<f64>| {
        let k = a.nrows().min(n);
        let qr = a.qr();
        qr.q_tr_mul(&mut b);
        (qr.r(), b.rows(0, k).into_owned())
    };
    let starts: Vec<usize> = (0..m).step_by(QR_BLOCK_ROWS).collect();
    if starts.len() <= 1 {
        return factor(j.select_columns(cols.iter()), r.clone());
    }
    let parts: Vec<(DMatrix<f64>, DVector<f64>)> = starts
        .par_iter()
        .map(|&s0| {
            let len = QR_BLOCK_ROWS.min(m - s0);
            let mut a = DMatrix::zeros(len, n);
            for (c, &col) in cols.iter().enumerate() {
                a.column_mut(c).copy_from(&j.view((s0, col), (len, 1)));
            }
            factor(a, r.rows(s0, len).into_owned())
        })
        .collect();
    let rows: usize = parts.iter().map(|(rm, _)| rm.nrows()).sum();
    let mut a = DMatrix::zeros(rows, n);
    let mut b = DVector::zeros(rows);
    let mut at = 0;
    for (rm, qb) in &parts {
        a.view_mut((at, 0), (rm.nrows(), n)).copy_from(rm);
        b.rows_mut(at, qb.len()).copy_from(qb);
        at += rm.nrows();
    }
    factor(a, b)
}

/// The R factor (`min(rows, cols) × cols`) of the whole of `j`: [`blocked_qr`] without a
/// right-hand side. `RᵀR = JᵀJ` up to rounding, so `R` has `J`'s singular values and right
/// singular vectors (what a covariance needs) at the cost of a parallel QR and a `p × p`
/// SVD instead of an SVD of the tall matrix.
pub(crate) fn r_factor(j: &DMatrix<f64>) -> DMatrix<f64> {
    let cols: Vec<usize> = (0..j.ncols()).collect();
    blocked_qr(j, &cols, &DVector::zeros(j.nrows())).0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blocked QR is a QR of the whole matrix: `RᵀR = JᵀJ` and `Rᵀ(Qᵀr) = Jᵀr` on the
    /// selected columns (what the step solve depends on; the R factors themselves may
    /// differ in the signs of their rows), for a matrix of several blocks and a ragged
    /// last block shorter than the column count, with a column left out.
    #[test]
    fn blocked_qr_keeps_the_normal_equations() {
        let mut gen = crate::random::SplitMix64(777);
        let mut rnd = move || gen.uniform() * 2.0 - 1.0;
        for m in [3 * QR_BLOCK_ROWS + 2, QR_BLOCK_ROWS, 7] {
            let j = DMatrix::from_fn(m, 5, |i, c| rnd() * (1.0 + c as f64) + (i % 7) as f64);
            let r = DVector::from_fn(m, |_, _| rnd());
            let cols = [0, 2, 3, 4];
            let (rm, qtr) = blocked_qr(&j, &cols, &r);
            let jf = j.select_columns(cols.iter());
            let (ata, atb) = (jf.tr_mul(&jf), jf.tr_mul(&r));
            assert_eq!((rm.nrows(), rm.ncols(), qtr.len()), (4, 4, 4), "m = {m}");
            let e1 = (rm.tr_mul(&rm) - &ata).amax() / ata.amax();
            let e2 = (rm.tr_mul(&qtr) - &atb).amax() / atb.amax();
            assert!(e1 < 1e-12 && e2 < 1e-12, "m = {m}: {e1:e}, {e2:e}");
        }
    }

    /// `r_factor` keeps the Gram matrix of every column, a short matrix included.
    #[test]
    fn r_factor_keeps_the_gram_matrix() {
        let mut gen = crate::random::SplitMix64(31);
        for m in [2 * QR_BLOCK_ROWS + 5, 3] {
            let j = DMatrix::from_fn(m, 4, |i, c| gen.uniform() + (i % (c + 2)) as f64);
            let rm = r_factor(&j);
            assert_eq!(rm.shape(), (m.min(4), 4));
            let ata = j.tr_mul(&j);
            let e = (rm.tr_mul(&rm) - &ata).amax() / ata.amax();
            assert!(e < 1e-12, "m = {m}: {e:e}");
        }
    }
}
