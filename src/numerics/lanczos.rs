//! The top of the spectrum of a symmetric positive semi-definite operator given only by its
//! products (Lanczos iteration with full re-orthogonalisation), and the seeded random numbers
//! its start vector comes from.
//!
//! Why Lanczos: a stability limit needs the highest few eigenpairs of operators with thousands
//! of coordinates whose products are cheap (the structured operators never form a matrix); a
//! few dozen products give the top eigenvalues to rounding, where a dense eigensolver would
//! cost n³. Full re-orthogonalisation keeps the basis orthogonal, so no spurious copies of a
//! converged eigenvalue appear, at n·m² for a basis of m vectors (m ≪ n). Seeded starts make
//! the result the same on every machine and thread count.
//!
//! Two stop rules ([`RitzStop`]). [`RitzStop::Residual`] doubles the basis until the top Ritz
//! vector's residual is 1e-8 of its value. On a long track (1–2 km) the top of the damping's
//! spectrum is a dense cluster of near-equal values, a local motion repeated along the track
//! (measured at 1 km: the top four within 1e-5 of each other, the top eight within 2e-4), and
//! no Ritz vector of such a cluster has a small residual until the basis resolves the
//! cluster's members one by one: one run there doubled to 480 vectors (960 at 2 km), at n·m²
//! for the re-orthogonalisation, while the top Ritz VALUE was within 5e-5 of its final value
//! at 60 vectors.
//!
//! [`RitzStop::Value`] stops on the value instead and pays for it with an upper margin:
//! - every Ritz value θ is a Rayleigh quotient, so θ ≤ λ_max, and the top one rises with the
//!   basis (nested Krylov spaces: Cauchy interlacing), towards λ_max from below;
//! - for each Ritz pair with residual ρ = ‖A y − θ y‖ (y unit) some eigenvalue of the
//!   symmetric A lies in [θ − ρ, θ + ρ] (Krylov–Bogoliubov), so θ + ρ bounds that eigenvalue
//!   from above;
//! - the run stops when the top value rose by at most [`VALUE_RISE`] of it over the last
//!   doubling with its residual at most [`VALUE_RESIDUAL`] of it (or its residual reaches
//!   1e-8, as the other rule), and reports every value raised by its own residual plus that
//!   last rise δ: `θᵢ + ρᵢ + δ`.
//!
//! So each reported value is above the eigenvalue within ρᵢ of its Ritz value, and the top
//! one exceeds the top Ritz value by ρ₁ + δ. What lies between the top Ritz value and λ_max is
//! bounded by no Krylov method rigorously (a start orthogonal to the top eigenvector never
//! sees it; the seeded random start makes that a zero-probability event); the margin ρ₁ + δ
//! stands for it: in the three damping runs of the 1 km track's limit (stopped at 60 vectors)
//! the top value's remaining distance to the full basis's (6e-6, 5e-5 and 3e-5 of it) was
//! 0.09–0.11 of that margin (7e-5, 4e-4 and 3e-4). Only each pair's own value is raised: the
//! stability limit also reads the other operator's Rayleigh quotient on the pair's vector
//! (the damping on a stiffness pair and back), which a vector of an unresolved cluster may
//! give lower than the true eigenvector would. So the limit from these pairs is within about
//! the margin, at most [`VALUE_RESIDUAL`] + [`VALUE_RISE`] = 1.2e-3, of the converged one,
//! not a proven lower bound of it; measured, it came out lower at 470 m (by 1.8e-4) and at
//! 1 km (1.0e-4), and equal to the bit at 1 and 2 km of the default run, whose limit the
//! vehicle and contact modes set. Pairs are kept down to a
//! residual of [`VALUE_RESIDUAL`] (with their raised values), where the residual rule keeps
//! those within 1e-6: the cluster's vectors are real motions with their own Rayleigh
//! quotients, so more of them can only lower the step.

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::kernels::{axpy, axpy_dot, dot};

/// A seeded stream of numbers uniform on [−½, ½) (53-bit), the same on every machine: the
/// random start vectors and probes of the Krylov and subspace iterations.
pub fn seeded_uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// When [`top_ritz_pairs`] stops doubling its basis, and which pairs with which values it
/// returns (see the module's doc for why the value rule is an honest upper estimate).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RitzStop {
    /// Until the top Ritz value's residual is 1e-8 of it; pairs converged to 1e-6 of the
    /// largest, their Ritz values as they are.
    Residual,
    /// As `Residual`, or until the top Ritz value rose by at most [`VALUE_RISE`] of it over the
    /// last doubling with its residual at most [`VALUE_RESIDUAL`] of it; pairs with residuals
    /// up to [`VALUE_RESIDUAL`] of the largest (the top one always), each value raised by its
    /// residual plus that last rise.
    ///
    /// The rise needs a previous basis, so this rule stops on the value at twice the first
    /// basis at the earliest: 60 vectors from the split scheme's first 30, 120 from the 60
    /// of Zhai's scheme (`crate::solve::stability`), unless the residual rule holds first.
    Value,
}

/// Residual (relative to the largest Ritz value) up to which [`RitzStop::Value`] keeps a pair,
/// and which the top pair must reach before the run stops on its value: so the margin added to
/// a kept value is at most this plus [`VALUE_RISE`] of the largest.
pub const VALUE_RESIDUAL: f64 = 1e-3;

/// Relative rise of the top Ritz value over one doubling at which [`RitzStop::Value`] stops
/// (the rise is added to the values, so a larger one costs margin, not honesty): the damping's
/// runs then stop at 60 vectors on 1 and 2 km (rises 6e-5 to 1.6e-4 from 30 to 60 vectors,
/// residuals 7e-6 to 3e-4 of the value), where the residual rule went to 240–960. At 1e-4,
/// 2 km went on to 120 vectors (rises 1.0–1.6e-4), four times the re-orthogonalisation.
pub const VALUE_RISE: f64 = 2e-4;

/// The largest eigenvalue of the symmetric operator `apply` (n × n, positive semi-definite) and
/// its top twelve Ritz pairs (eigenvalue ≥ 0, unit vector), those converged to 1e-6 of the
/// largest: Lanczos with full re-orthogonalisation from a seeded random start, the basis
/// extended from `first` vectors, doubling, until the top Ritz value's residual is 1e-8 of it
/// (or the basis spans an invariant subspace). An extended basis is the one a fresh start
/// with that many vectors would build (the same start vector), so `first` changes only how
/// much is computed, not which basis gives the answer. `stop`: [`RitzStop::Residual`] is this
/// rule; [`RitzStop::Value`] stops on the top value and raises what it returns (largest value
/// included) by a margin.
pub fn top_ritz_pairs(
    n: usize,
    first: usize,
    stop: RitzStop,
    mut apply: impl FnMut(&[f64], &mut [f64]),
) -> (f64, Vec<(f64, Vec<f64>)>) {
    let mut uniform = seeded_uniform(0x51ab);
    let mut q0: Vec<f64> = (0..n).map(|_| uniform()).collect();
    let norm = dot(&q0, &q0).sqrt();
    q0.iter_mut().for_each(|x| *x /= norm);

    let mut m_max = n.min(first);
    let mut basis: Vec<Vec<f64>> = vec![q0];
    let (mut alpha, mut beta): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    let mut w = vec![0.0; n];
    let mut invariant = false;
    // The top Ritz value at the previous basis size (none yet).
    let mut previous_top: Option<f64> = None;
    loop {
        // Extends the basis to `m_max` vectors: the same vectors a fresh start would give, as
        // the start vector is the same.
        if alpha.len() == basis.len() {
            let b = beta[beta.len() - 1];
            basis.push(w.iter().map(|x| x / b).collect());
        }
        for j in alpha.len()..m_max {
            apply(&basis[j], &mut w);
            let a = dot(&w, &basis[j]);
            alpha.push(a);
            // Modified Gram–Schmidt, twice: each projection on the vector already cleared of
            // the earlier ones; the clearing of one basis vector and the projection on the next
            // in one pass over w (the bits of `axpy(-dot(&w, q), q, &mut w)` in turn).
            for _ in 0..2 {
                let mut c = dot(&w, &basis[0]);
                for k in 1..basis.len() {
                    c = axpy_dot(-c, &basis[k - 1], &mut w, &basis[k]);
                }
                axpy(-c, &basis[basis.len() - 1], &mut w);
            }
            let b = dot(&w, &w).sqrt();
            beta.push(b);
            if b <= 1e-12 * a.abs().max(1e-300) {
                invariant = true;
                break;
            }
            if j + 1 == m_max {
                break;
            }
            basis.push(w.iter().map(|x| x / b).collect());
        }
        let m = alpha.len();
        let mut t = DMatrix::zeros(m, m);
        for i in 0..m {
            t[(i, i)] = alpha[i];
            if i + 1 < m {
                t[(i, i + 1)] = beta[i];
                t[(i + 1, i)] = beta[i];
            }
        }
        let eig = SymmetricEigen::new(t);
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
        let top = eig.eigenvalues[order[0]];
        let lam_max = top.max(0.0);
        let residual = |i: usize| (beta[m - 1] * eig.eigenvectors[(m - 1, i)]).abs();
        let converged_top = residual(order[0]) <= 1e-8 * lam_max.max(1e-300);
        // The rise over the last doubling: none at the first basis, which therefore never
        // stops on its value (see `RitzStop::Value`).
        let rise = previous_top.map_or(0.0, |p| (top - p).max(0.0));
        let settled = stop == RitzStop::Value
            && previous_top.is_some()
            && rise <= VALUE_RISE * lam_max.max(1e-300)
            && residual(order[0]) <= VALUE_RESIDUAL * lam_max.max(1e-300);
        if !converged_top && !settled && !invariant && m_max < n {
            m_max = (2 * m_max).min(n);
            previous_top = Some(top);
            continue;
        }
        // The residual up to which a pair is kept, and the margin its value is raised by.
        let (keep, raise) = match stop {
            RitzStop::Residual => (1e-6, None),
            RitzStop::Value => (VALUE_RESIDUAL, Some(rise)),
        };
        let raised = |i: usize| match raise {
            Some(rise) => eig.eigenvalues[i].max(0.0) + residual(i) + rise,
            None => eig.eigenvalues[i].max(0.0),
        };
        let mut pairs = Vec::new();
        for &i in order.iter().take(12) {
            let lam = raised(i);
            if residual(i) > keep * lam_max.max(1e-300) {
                continue;
            }
            let s: DVector<f64> = eig.eigenvectors.column(i).into_owned();
            let mut y = vec![0.0; n];
            for (k, q) in basis.iter().enumerate().take(m) {
                axpy(s[k], q, &mut y);
            }
            pairs.push((lam, y));
        }
        return (raised(order[0]), pairs);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Products [`top_ritz_pairs`] takes on a diagonal operator whose top is a cluster too
    /// dense for the residual rule to converge on (n = 2 000, the top 400 values spread over
    /// 1e-6 of the largest; the rest far below) from a first basis of `first`.
    fn products(first: usize, stop: RitzStop) -> usize {
        let n = 2000;
        let d: Vec<f64> = (0..n)
            .map(|i| {
                if i < 400 {
                    1.0 - 2.5e-9 * i as f64
                } else {
                    0.5 * i as f64 / n as f64
                }
            })
            .collect();
        let mut count = 0;
        top_ritz_pairs(n, first, stop, |x, y| {
            count += 1;
            for ((y, x), d) in y.iter_mut().zip(x).zip(&d) {
                *y = d * x;
            }
        });
        count
    }

    #[test]
    fn the_value_rule_stops_at_twice_the_first_basis_at_the_earliest() {
        // The value settles at once on a cluster of 1e-6 width (every rise below VALUE_RISE),
        // but the first basis has no previous value to compare with: from 30 vectors the rule
        // stops at 60, from Zhai's 60 at 120, where the residual rule doubles on (the
        // cluster's residuals stay above 1e-8 of the value up to hundreds of vectors).
        assert_eq!(products(30, RitzStop::Value), 60);
        assert_eq!(products(60, RitzStop::Value), 120);
        assert!(products(60, RitzStop::Residual) > 120);
    }
}
