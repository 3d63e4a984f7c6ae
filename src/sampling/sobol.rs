//! Sobol' low-discrepancy sequence (gray-code order, 32-bit resolution) with optional random
//! linear matrix scrambling and digital shift (Matoušek's "LMS + shift", as in SciPy's
//! `scipy.stats.qmc.Sobol`), seeded by ChaCha8.
//!
//! Direction numbers: S. Joe and F. Y. Kuo, "Constructing Sobol sequences with better
//! two-dimensional projections", SIAM J. Sci. Comput. 30, 2635–2654 (2008), file
//! `new-joe-kuo-6.21201`, dimensions 2–21 (dimension 1 is van der Corput and needs none).
//! Both scramblings are invertible digital transformations, so every one-dimensional projection
//! of the first 2^m points keeps exactly one point in each dyadic interval of length 2^-m.

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Bits of every coordinate (points are multiples of 2^-32).
const BITS: usize = 32;

/// `(s, a, m_1 … m_s)` of dimensions 2–21 of `new-joe-kuo-6.21201`: degree of the primitive
/// polynomial, its interior coefficients as an integer, and the initial direction integers.
const JOE_KUO: [(u32, u32, &[u32]); 20] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
    (6, 19, &[1, 1, 1, 15, 7, 5]),
    (6, 22, &[1, 3, 1, 15, 13, 25]),
    (6, 25, &[1, 1, 5, 5, 19, 61]),
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),
];

/// Largest number of dimensions this implementation provides.
pub const MAX_DIMS: usize = JOE_KUO.len() + 1;

/// Direction numbers `v_1 … v_32` of dimension `dim` (0-based), as 32-bit fractions.
fn direction_numbers(dim: usize) -> [u32; BITS] {
    let mut v = [0u32; BITS];
    if dim == 0 {
        for (k, vk) in v.iter_mut().enumerate() {
            *vk = 1 << (BITS - 1 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[dim - 1];
    let s = s as usize;
    for k in 0..s {
        v[k] = m[k] << (BITS - 1 - k);
    }
    for k in s..BITS {
        let mut x = v[k - s] ^ (v[k - s] >> s);
        for l in 1..s {
            if (a >> (s - 1 - l)) & 1 == 1 {
                x ^= v[k - l];
            }
        }
        v[k] = x;
    }
    v
}

/// A Sobol' point generator in `dims` dimensions.
#[derive(Debug, Clone)]
pub struct Sobol {
    v: Vec<[u32; BITS]>,
    x: Vec<u32>,
    next: u64,
}

impl Sobol {
    /// The plain (unscrambled) sequence; its first point is the origin. `dims` ≤ [`MAX_DIMS`].
    pub fn new(dims: usize) -> Sobol {
        assert!(
            dims <= MAX_DIMS,
            "Sobol' sequence limited to {MAX_DIMS} dimensions"
        );
        Sobol {
            v: (0..dims).map(direction_numbers).collect(),
            x: vec![0; dims],
            next: 0,
        }
    }

    /// The sequence scrambled by a random lower-triangular binary matrix (unit diagonal) per
    /// dimension and a random digital shift, both drawn from ChaCha8 seeded with `seed`.
    pub fn scrambled(dims: usize, seed: u64) -> Sobol {
        let mut s = Sobol::new(dims);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for (v, x) in s.v.iter_mut().zip(s.x.iter_mut()) {
            // Row r of L (bit 31 − c is column c): random columns c < r, one on the diagonal.
            let rows: Vec<u32> = (0..BITS)
                .map(|r| {
                    let below = if r == 0 { 0 } else { u32::MAX << (BITS - r) };
                    (rng.next_u32() & below) | (1 << (BITS - 1 - r))
                })
                .collect();
            for vk in v.iter_mut() {
                let mut out = 0u32;
                for (r, row) in rows.iter().enumerate() {
                    out |= ((row & *vk).count_ones() & 1) << (BITS - 1 - r);
                }
                *vk = out;
            }
            *x = rng.next_u32();
        }
        s
    }

    /// The next point, coordinates in [0, 1).
    pub fn next_point(&mut self) -> Vec<f64> {
        if self.next > 0 {
            let c = (self.next - 1).trailing_ones() as usize;
            assert!(c < BITS, "Sobol' sequence exhausted after 2^32 points");
            for (x, v) in self.x.iter_mut().zip(&self.v) {
                *x ^= v[c];
            }
        }
        self.next += 1;
        self.x
            .iter()
            .map(|&x| x as f64 * (1.0 / (1u64 << BITS) as f64))
            .collect()
    }

    /// The next `n` points.
    pub fn points(&mut self, n: usize) -> Vec<Vec<f64>> {
        (0..n).map(|_| self.next_point()).collect()
    }
}
