//! Deterministic start points for multi-start fits.
//!
//! Start 0 is the user's start. Starts 1.. are points of a Halton sequence (bases 2, 3, 5,
//! 7, ...: evenly spread in any dimension, unlike random points), shifted by a seeded
//! Cranley–Patterson rotation, in a box around the start: for each free parameter the
//! intersection of its bounds with `start ÷/× 10` for log-scaled parameters and
//! `start ± 1 scale` for the others (in θ: `±ln 10`, `±1`). The nuisance `y0` coordinates
//! keep their data-driven start. The same seed gives the same points on every machine.

use crate::random::splitmix64;
use nalgebra::DVector;

/// Half-width of the multi-start box in θ for log-scaled parameters (a decade).
pub const LOG_SPAN: f64 = std::f64::consts::LN_10;

/// Half-width of the multi-start box in θ for linear parameters (one `scale`).
pub const LIN_SPAN: f64 = 1.0;

const PRIMES: [u64; 24] = [
    2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53, 59, 61, 67, 71, 73, 79, 83, 89,
];

/// Radical inverse of `i` in base `b` (the Halton coordinate).
fn radical_inverse(mut i: u64, b: u64) -> f64 {
    let mut f = 1.0;
    let mut r = 0.0;
    let bf = b as f64;
    while i > 0 {
        f /= bf;
        r += f * (i % b) as f64;
        i /= b;
    }
    r
}

/// `n` start points (the first is `x0`). `free_box[j] = (lo, hi)` is the box of the j-th
/// free coordinate (the first `free_box.len()` entries of `x0`); the rest of `x0` is kept.
pub fn start_points(
    x0: &DVector<f64>,
    free_box: &[(f64, f64)],
    n: usize,
    seed: u64,
) -> Vec<DVector<f64>> {
    let mut out = vec![x0.clone()];
    let d = free_box.len().min(PRIMES.len());
    let mut st = seed;
    let shift: Vec<f64> = (0..d)
        .map(|_| (splitmix64(&mut st) >> 11) as f64 / (1u64 << 53) as f64)
        .collect();
    for i in 1..n.max(1) {
        let mut x = x0.clone();
        for j in 0..d {
            let u = (radical_inverse(i as u64, PRIMES[j]) + shift[j]).fract();
            let (lo, hi) = free_box[j];
            x[j] = lo + u * (hi - lo);
        }
        out.push(x);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_are_deterministic_inside_the_box_and_spread() {
        let x0 = DVector::from_vec(vec![0.0, 10.0, 7.0]);
        let b = [(-1.0, 1.0), (9.0, 12.0)];
        let p = start_points(&x0, &b, 16, 42);
        assert_eq!(p, start_points(&x0, &b, 16, 42));
        assert_ne!(p, start_points(&x0, &b, 16, 43));
        assert_eq!(p[0], x0);
        for x in &p[1..] {
            assert!((-1.0..=1.0).contains(&x[0]) && (9.0..=12.0).contains(&x[1]));
            assert_eq!(x[2], 7.0);
        }
        // both halves of each coordinate are visited
        assert!(p[1..].iter().any(|x| x[0] < 0.0) && p[1..].iter().any(|x| x[0] > 0.0));
        assert_eq!(start_points(&x0, &b, 1, 1).len(), 1);
    }
}
