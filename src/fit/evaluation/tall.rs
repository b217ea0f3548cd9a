//! The products of a tall Jacobian (tens of thousands of rows, a few columns) that the
//! Levenberg–Marquardt iteration takes every step, split across the threads.
//!
//! Why: on rig A's 4-trace fit they were most of what the calling thread did between
//! the parallel simulations (`Jᵀr`, `J p`, the column norms, the finiteness check: a
//! few 38,020 × 8 passes per iteration), so on two threads the second waited for them.
//! Each result is bit for bit nalgebra's serial one, so a fit's bytes do not depend on
//! the thread count (nor did they change): a column's dot product or norm is the same
//! call on the same column, and a row block of `J p` is the same product on those rows
//! (each row's sum runs over the columns in the same order whatever the block).

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Rows per task of [`mul`]: a fixed split (so the work does not depend on the thread
/// count), long enough that a task is worth handing out.
const ROW_BLOCK: usize = 4096;

/// What the iteration needs of each new Jacobian, in one pass over each column: `Jᵀ r`
/// and the column norms (bit for bit nalgebra's `tr_mul` and column `norm`), or `None`
/// if an entry is not finite. Why one pass: the finiteness check, the gradient and the
/// norms were three parallel calls over the whole matrix per accepted step, each with
/// its own hand-out and wait; a column's three reads now follow each other while it is
/// in cache.
pub fn column_stats(j: &DMatrix<f64>, r: &DVector<f64>) -> Option<(DVector<f64>, DVector<f64>)> {
    let per_column: Vec<Option<(f64, f64)>> = (0..j.ncols())
        .into_par_iter()
        .map(|c| {
            let col = j.column(c);
            col.iter()
                .all(|v| v.is_finite())
                .then(|| (col.dot(r), col.norm()))
        })
        .collect();
    let (g, cn): (Vec<f64>, Vec<f64>) = per_column
        .into_iter()
        .collect::<Option<Vec<_>>>()?
        .into_iter()
        .unzip();
    Some((DVector::from_vec(g), DVector::from_vec(cn)))
}

/// `J p`, a block of [`ROW_BLOCK`] rows per task.
pub fn mul(j: &DMatrix<f64>, p: &DVector<f64>) -> DVector<f64> {
    let m = j.nrows();
    let mut out = vec![0.0; m];
    out.par_chunks_mut(ROW_BLOCK)
        .enumerate()
        .for_each(|(b, chunk)| {
            let rows = j.rows(b * ROW_BLOCK, chunk.len());
            chunk.copy_from_slice((rows * p).as_slice());
        });
    DVector::from_vec(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_split_products_are_nalgebras_bit_for_bit() {
        // Uneven sizes: a last row block shorter than the others, columns of many scales.
        let (m, n) = (3 * ROW_BLOCK + 1234, 7);
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let j = DMatrix::from_fn(m, n, |_, c| next() * 10f64.powi(c as i32 - 3));
        let r = DVector::from_fn(m, |_, _| next());
        let p = DVector::from_fn(n, |_, _| next());
        assert_eq!(mul(&j, &p), &j * &p);
        let norms: Vec<f64> = j.column_iter().map(|c| c.norm()).collect();
        let (g, cn) = column_stats(&j, &r).expect("finite");
        assert_eq!((g, cn.as_slice()), (j.tr_mul(&r), norms.as_slice()));
    }

    /// A single non-finite entry anywhere (NaN, ±∞) makes the statistics `None`; a zero
    /// column is finite (norm 0).
    #[test]
    fn column_stats_refuse_any_non_finite_entry() {
        let (m, n) = (ROW_BLOCK + 17, 4);
        let mut j = DMatrix::from_fn(m, n, |i, c| (i as f64 + 1.0) * (c as f64));
        let r = DVector::from_element(m, 0.5);
        let (g, cn) = column_stats(&j, &r).expect("finite");
        assert_eq!((g[0], cn[0]), (0.0, 0.0));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let keep = j[(m - 1, 3)];
            j[(m - 1, 3)] = bad;
            assert!(column_stats(&j, &r).is_none(), "{bad}");
            j[(m - 1, 3)] = keep;
        }
    }
}
