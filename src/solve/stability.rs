//! Stability limit of a time-integration scheme on the linearised vehicle–track system, given
//! by the products with the K and C that the scheme treats explicitly (the whole system for
//! Zhai's method; for the split scheme, what is left after each coordinate's own diagonal
//! stiffness and damping): the highest natural frequencies by Lanczos iteration, each with its
//! modal damping (Rayleigh quotient of C on the Ritz vector), and the scheme's scalar limit of
//! each ([`StableStep`]).

use nalgebra::{DMatrix, DVector, SymmetricEigen};

use super::integrator::{ReliefWeights, StableStep};
use crate::model::track::DENSE_ASSEMBLY_DOF;
use crate::numerics::kernels::{axpy, dot};
use crate::numerics::lanczos::{top_ritz_pairs, RitzStop};

/// A linear, undamped-symmetric system `M ẍ + C ẋ + K x = 0` with diagonal M, given by its
/// matrix-vector products. The products read the operator only and work in a
/// [`Scratch`](Self::Scratch) the caller owns, so one operator serves several users by
/// reference.
pub trait LinearOperator {
    /// The products' work space (`()` for none).
    type Scratch;
    /// A work space for the products.
    fn scratch(&self) -> Self::Scratch;
    /// Number of coordinates.
    fn dim(&self) -> usize;
    /// Diagonal of M (all positive).
    fn mass(&self) -> &[f64];
    /// y = K x.
    fn stiffness_mul(&self, x: &[f64], y: &mut [f64], scratch: &mut Self::Scratch);
    /// y = C x.
    fn damping_mul(&self, x: &[f64], y: &mut [f64], scratch: &mut Self::Scratch);
}

/// The assembled track alone (no vehicle) as a linear operator.
impl LinearOperator for crate::model::track::TrackModel {
    type Scratch = ();
    fn scratch(&self) {}
    fn dim(&self) -> usize {
        self.dof()
    }
    fn mass(&self) -> &[f64] {
        self.mass.as_slice()
    }
    fn stiffness_mul(&self, x: &[f64], y: &mut [f64], _: &mut ()) {
        let v = &self.stiffness * DVector::from_column_slice(x);
        y.copy_from_slice(v.as_slice());
    }
    fn damping_mul(&self, x: &[f64], y: &mut [f64], _: &mut ()) {
        let v = &self.damping * DVector::from_column_slice(x);
        y.copy_from_slice(v.as_slice());
    }
}

/// A dense matrix with the rows its columns are nonzero on, so that products skip the zero
/// blocks (in the track's K and C: rail against support layer).
pub struct ProfiledMatrix<'a> {
    matrix: &'a DMatrix<f64>,
    /// Per column: the first and one past the last nonzero row.
    rows: Vec<(usize, usize)>,
}

impl<'a> ProfiledMatrix<'a> {
    /// Finds the profile of `matrix`.
    pub fn new(matrix: &'a DMatrix<f64>) -> Self {
        let n = matrix.nrows().max(1);
        let rows = matrix
            .as_slice()
            .chunks(n)
            .map(|col| match col.iter().position(|v| *v != 0.0) {
                None => (0, 0),
                Some(first) => (
                    first,
                    n - col.iter().rev().take_while(|v| **v == 0.0).count(),
                ),
            })
            .collect();
        ProfiledMatrix { matrix, rows }
    }

    /// `y += alpha M x`, column by column over each column's nonzero rows.
    pub fn mul_add(&self, alpha: f64, x: &[f64], y: &mut [f64]) {
        let n = self.matrix.nrows();
        let data = self.matrix.as_slice();
        for (j, (&xj, &(r0, r1))) in x.iter().zip(&self.rows).enumerate() {
            if xj != 0.0 && r0 < r1 {
                axpy(alpha * xj, &data[j * n + r0..j * n + r1], &mut y[r0..r1]);
            }
        }
    }
}

/// Result of the stability analysis.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StabilityLimit {
    /// Highest natural angular frequency ω_max (rad/s) of the explicitly treated part.
    pub omega_max: f64,
    /// Largest stable Δt (s) over the analysed modes, damping included.
    pub dt_max_s: f64,
}

/// Highest eigenpairs of `M^{-1/2} K M^{-1/2}` by Lanczos with full re-orthogonalisation, and the
/// scheme's limit over the top Ritz pairs (those converged to 1e-8 relative), damping included;
/// then the same over the top Ritz pairs of `M^{-1/2} C M^{-1/2}` with their stiffness: an
/// explicit scheme can be limited by a heavily damped motion whose frequency is not among the
/// highest (on the track: the rail's motion localised at a fastener, damped by it).
///
/// A scheme that relieves the explicit stiffness and damping on some coordinates
/// ([`StableStep::relief_weights`], depending on Δt) has them counted as `V K V` and `W C W`
/// (both on the same unit vector: the top Ritz pairs of each, with the other's Rayleigh
/// quotient), with the weights of a step within the reported limit: starting from the limit
/// without relief `d₀`, `d_{k+1} = L(d_k)`, the limit with the weights at `d_k`, for at most
/// [`RELIEF_PASSES`] passes (or until it grows by less than 0.5 %). No weight rises as the
/// step grows, so L rises with d, L(d₀) ≥ d₀ and by induction every `d_{k+1} ≤ L(d_{k+1})`:
/// each reported step lies within the limit its own weights give, and so does every smaller
/// step (a step in `[d_j, d_{j+1}]` has a limit of at least `L(d_j) = d_{j+1}`).
///
/// Each Lanczos run stops by [`RitzStop::Residual`] up to [`DENSE_ASSEMBLY_DOF`] coordinates
/// of the operator (the paper's 100 m track keeps its limit to the bit; the preparation
/// applies the same switch to the track's own coordinates, without the vehicle's, through
/// [`stability_limit_with`]) and by [`RitzStop::Value`] above: on a
/// long track the damping's top is a dense cluster whose vectors need a basis growing with
/// the track to converge (480 vectors at 1 km, 960 at 2 km), where the value rule stops at a
/// fixed size with each value raised by its margin, so the limit is within about 1.2e-3 of
/// the converged one (measured lower; see [`RitzStop::Value`] for why it is not a proof).
pub fn stability_limit<O: LinearOperator + ?Sized>(
    op: &O,
    scheme: &dyn StableStep,
) -> StabilityLimit {
    let stop = if op.dim() > DENSE_ASSEMBLY_DOF {
        RitzStop::Value
    } else {
        RitzStop::Residual
    };
    stability_limit_with(op, scheme, stop)
}

/// [`stability_limit`] with each Lanczos run stopped by `stop` whatever the size (the
/// residual rule is the reference the value rule is tested against).
pub fn stability_limit_with<O: LinearOperator + ?Sized>(
    op: &O,
    scheme: &dyn StableStep,
    stop: RitzStop,
) -> StabilityLimit {
    let n = op.dim();
    let mut products = Products {
        op,
        inv_sqrt_m: op.mass().iter().map(|m| 1.0 / m.sqrt()).collect(),
        tmp: vec![0.0; n],
        wx: vec![0.0; n],
        scratch: op.scratch(),
    };
    let mut other = vec![0.0; n];
    let first = match scheme.relief_weights(0.0) {
        Some(_) => FIRST_BASIS_RELIEVED,
        None => FIRST_BASIS,
    };
    let (lam_max, stiff_pairs) =
        top_ritz_pairs(n, first, stop, |x, y| products.mul(false, None, x, y));
    // The limit with the stiffness counted as V K V and the damping as W C W (none: V = W = I).
    let mut limit_with = |relief: Option<&ReliefWeights>| -> f64 {
        let (v, w) = match relief {
            Some(r) => (Some(r.stiffness.as_slice()), Some(r.damping.as_slice())),
            None => (None, None),
        };
        let relieved_stiff;
        let stiff_pairs = match v {
            Some(_) => {
                relieved_stiff =
                    top_ritz_pairs(n, first, stop, |x, y| products.mul(false, v, x, y)).1;
                &relieved_stiff
            }
            None => &stiff_pairs,
        };
        let mut dt_max = f64::INFINITY;
        for (lam, y) in stiff_pairs {
            products.mul(true, w, y, &mut other);
            let c = dot(y, &other);
            dt_max = dt_max.min(scheme.stable_dt(lam.sqrt(), c.max(0.0)));
        }
        let (_, pairs) = top_ritz_pairs(n, first, stop, |x, y| products.mul(true, w, x, y));
        for (c, y) in &pairs {
            // The same motion's (relieved) stiffness.
            products.mul(false, v, y, &mut other);
            let k = dot(y, &other);
            dt_max = dt_max.min(scheme.stable_dt(k.max(0.0).sqrt(), *c));
        }
        dt_max
    };
    let plain = limit_with(None);
    let mut dt_max = plain;
    if scheme.relief_weights(plain).is_some() {
        // Limits with the weights at a step d, L(d), rise with d (no weight rises), and
        // L(d) ≥ d from d = `plain` on: each L(d) is then a step within its own limit.
        for _ in 0..RELIEF_PASSES {
            let next = limit_with(scheme.relief_weights(dt_max).as_ref());
            let grown = next > (1.0 + 5e-3) * dt_max;
            dt_max = dt_max.max(next);
            if !grown {
                break;
            }
        }
    }
    StabilityLimit {
        omega_max: lam_max.sqrt(),
        dt_max_s: dt_max,
    }
}

/// The mass-normalised products of [`stability_limit`] with their work space.
struct Products<'o, O: LinearOperator + ?Sized> {
    op: &'o O,
    inv_sqrt_m: Vec<f64>,
    tmp: Vec<f64>,
    wx: Vec<f64>,
    scratch: O::Scratch,
}

impl<O: LinearOperator + ?Sized> Products<'_, O> {
    /// `y = V D V x` with D = `M^{-1/2} K M^{-1/2}` (`damping`: C) and V = diag(`weights`)
    /// (none: `y = D x`).
    fn mul(&mut self, damping: bool, weights: Option<&[f64]>, x: &[f64], y: &mut [f64]) {
        let Products {
            op,
            inv_sqrt_m,
            tmp,
            wx,
            scratch,
        } = self;
        let mut apply = |x: &[f64], y: &mut [f64]| {
            for i in 0..x.len() {
                tmp[i] = x[i] * inv_sqrt_m[i];
            }
            if damping {
                op.damping_mul(tmp, y, scratch);
            } else {
                op.stiffness_mul(tmp, y, scratch);
            }
            for i in 0..x.len() {
                y[i] *= inv_sqrt_m[i];
            }
        };
        match weights {
            Some(w) => {
                wx.iter_mut()
                    .zip(x.iter().zip(w))
                    .for_each(|(o, (x, w))| *o = x * w);
                apply(wx, y);
                y.iter_mut().zip(w).for_each(|(y, w)| *y *= w);
            }
            None => apply(x, y),
        }
    }
}

/// Passes of the relieved limit in [`stability_limit`] (each one Lanczos run on the relieved
/// stiffness and one on the relieved damping): on the paper's track at NM = 500 two give
/// 1.292e-4 s from 9.41e-5 s, against the fixed point 1.327e-4 s (five passes).
pub const RELIEF_PASSES: usize = 2;

/// First Lanczos basis (vectors) of [`stability_limit`] for a scheme without relief (Zhai's).
const FIRST_BASIS: usize = 60;

/// First Lanczos basis of [`stability_limit`] for a scheme with relief: its explicit part's
/// stiffness, relieved or not, converges at 30 vectors on the paper's track (the damping
/// extends to 60), so the six runs of Lanczos (three stopping at 30 vectors) re-orthogonalise
/// less than the four of 60 vectors did before the stiffness was relieved (Σm² 13 500 against
/// 14 400; 270 products against 240); the limit is the one of a 60-vector start to 1e-15.
const FIRST_BASIS_RELIEVED: usize = 30;

/// Dense reference: all eigenvalues of `M^{-1/2} K M^{-1/2}` (for tests and small systems).
pub fn omega_max_dense<O: LinearOperator + ?Sized>(op: &O) -> f64 {
    let n = op.dim();
    let mut scratch = op.scratch();
    let mut k = DMatrix::zeros(n, n);
    let mut e = vec![0.0; n];
    let mut col = vec![0.0; n];
    for j in 0..n {
        e.iter_mut().for_each(|x| *x = 0.0);
        e[j] = 1.0;
        op.stiffness_mul(&e, &mut col, &mut scratch);
        for i in 0..n {
            k[(i, j)] = col[i] / (op.mass()[i] * op.mass()[j]).sqrt();
        }
    }
    SymmetricEigen::new(k).eigenvalues.max().max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiled_product_equals_dense_product() {
        // Zero blocks off the diagonal, an all-zero column and zero leading and trailing rows:
        // the product over each column's nonzero rows must equal the full product (the same
        // terms, summed in another order: 1e-14 of the largest term).
        let n = 23;
        let m = DMatrix::from_fn(n, n, |i, j| {
            if (i < 8 && j > 15) || (j < 8 && i > 15) || j == 11 {
                0.0
            } else {
                ((3 * i + 7 * j) % 13) as f64 - 6.0
            }
        });
        let x: Vec<f64> = (0..n).map(|i| (i as f64 - 9.5) * 0.25).collect();
        let want = &m * DVector::from_column_slice(&x) * 2.5;
        let mut got = vec![1.0; n];
        ProfiledMatrix::new(&m).mul_add(2.5, &x, &mut got);
        for i in 0..n {
            assert!(
                (got[i] - 1.0 - want[i]).abs() <= 1e-14 * 6.0 * 2.5 * 3.0 * n as f64,
                "row {i}: {} vs {}",
                got[i] - 1.0,
                want[i]
            );
        }
        let p = ProfiledMatrix::new(&m);
        assert_eq!(p.rows[11], (0, 0), "zero column");
        assert_eq!(
            p.rows[20],
            (8, n),
            "support-like column skips the rail-like rows"
        );
        assert_eq!(
            p.rows[2],
            (0, 16),
            "rail-like column skips the support-like rows"
        );
    }
}
