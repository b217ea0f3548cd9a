//! A small seeded random-number generator, written out here rather than taken from a
//! crate so that the bytes of the shipped datasets can never change with a dependency
//! update: SplitMix64 (Steele, Lea & Flood 2014) expands the seed, xoshiro256**
//! (Blackman & Vigna 2018) generates, Box–Muller turns uniforms into normals.
//!
//! Every sensor draws from its own stream ([`Rng::stream`]), so that changing one
//! sensor's settings (or dropping its column) leaves the noise of the others unchanged.
//! The sensors' resolution is [`quantise`].

use crate::random::splitmix64;

/// xoshiro256** with a Box–Muller normal generator on top.
#[derive(Debug, Clone)]
pub struct Rng {
    s: [u64; 4],
    /// The second normal of the last Box–Muller pair, not yet handed out.
    spare: Option<f64>,
}

impl Rng {
    /// A generator whose state is the first four SplitMix64 outputs from `seed`.
    pub fn new(seed: u64) -> Rng {
        let mut sm = seed;
        let s = [
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
            splitmix64(&mut sm),
        ];
        Rng { s, spare: None }
    }

    /// Independent stream `k` of a seed: the generator of `splitmix64(seed) + k`, so that
    /// nearby seeds and nearby streams do not share state.
    pub fn stream(seed: u64, k: u64) -> Rng {
        let mut sm = seed;
        Rng::new(splitmix64(&mut sm).wrapping_add(k.wrapping_mul(0xD1B5_4A32_D192_ED03)))
    }

    /// The next 64 random bits (xoshiro256**).
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// A uniform number in `(0, 1]` with 53 random bits (never 0, so its log is finite).
    #[inline]
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A standard normal number (Box–Muller: `sqrt(-2 ln u1) (cos, sin)(2 pi u2)`, the
    /// two values of a pair handed out in turn).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let r = (-2.0 * self.uniform().ln()).sqrt();
        let theta = std::f64::consts::TAU * self.uniform();
        self.spare = Some(r * theta.sin());
        r * theta.cos()
    }
}

/// `x` rounded to the nearest multiple of `step` (`step = 0`: unchanged), computed as
/// `k / (1 / step)` when `1 / step` is a whole number so that decimal steps give short
/// decimal output (`1e-6` gives `0.020027`, not `0.020027000000000002`).
pub fn quantise(x: f64, step: f64) -> f64 {
    if step <= 0.0 {
        return x;
    }
    let k = (x / step).round();
    let inv = (1.0 / step).round();
    if inv >= 1.0 && (inv * step - 1.0).abs() < 1e-12 {
        k / inv
    } else {
        k * step
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xoshiro_matches_its_reference_outputs() {
        // xoshiro256** from state [1, 2, 3, 4] (reference implementation's outputs).
        let mut r = Rng {
            s: [1, 2, 3, 4],
            spare: None,
        };
        let want = [
            11520u64,
            0,
            1509978240,
            1215971899390074240,
            1216172134540287360,
        ];
        for w in want {
            assert_eq!(r.next_u64(), w);
        }
    }

    #[test]
    fn same_seed_same_numbers_different_seed_or_stream_different() {
        let draw = |seed: u64| {
            let mut r = Rng::new(seed);
            (0..8).map(|_| r.next_u64()).collect::<Vec<_>>()
        };
        let (a, b, c) = (draw(7), draw(7), draw(8));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut s0 = Rng::stream(7, 0);
        let mut s1 = Rng::stream(7, 1);
        assert_ne!(s0.next_u64(), s1.next_u64());
    }

    #[test]
    fn normals_have_unit_variance_and_zero_mean() {
        let mut r = Rng::new(42);
        let n = 200_000;
        let (mut sum, mut sq) = (0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            sum += z;
            sq += z * z;
        }
        let mean = sum / n as f64;
        let var = sq / n as f64 - mean * mean;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "variance {var}");
        let u: Vec<f64> = (0..1000).map(|_| r.uniform()).collect();
        assert!(u.iter().all(|&x| x > 0.0 && x <= 1.0));
    }

    #[test]
    fn quantiser_honours_the_step() {
        assert_eq!(quantise(0.020_027_4, 1e-6), 0.020027);
        assert_eq!(format!("{}", quantise(0.020_027_4, 1e-6)), "0.020027");
        assert_eq!(quantise(534_900.500_1, 1.0), 534_901.0);
        assert_eq!(quantise(0.3, 0.0), 0.3);
        let q = 0.5 / (1u64 << 19) as f64;
        for x in [0.0, 0.1234567, 0.4999, 1e-7] {
            let v = quantise(x, q);
            assert!((v / q - (v / q).round()).abs() == 0.0 && (v - x).abs() <= 0.5 * q);
        }
    }
}
