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

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::kernels::{axpy, dot};

/// A seeded stream of numbers uniform on [−½, ½) (53-bit), the same on every machine: the
/// random start vectors and probes of the Krylov and subspace iterations.
pub fn seeded_uniform(seed: u64) -> impl FnMut() -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// The largest eigenvalue of the symmetric operator `apply` (n × n, positive semi-definite) and
/// its top twelve Ritz pairs (eigenvalue ≥ 0, unit vector), those converged to 1e-6 of the
/// largest: Lanczos with full re-orthogonalisation from a seeded random start, the basis
/// extended from `first` vectors, doubling, until the top Ritz value's residual is 1e-8 of it
/// (or the basis spans an invariant subspace). An extended basis is the one a fresh start
/// with that many vectors would build (the same start vector), so `first` changes only how
/// much is computed, not which basis gives the answer.
pub fn top_ritz_pairs(
    n: usize,
    first: usize,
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
            for _ in 0..2 {
                for q in &basis {
                    axpy(-dot(&w, q), q, &mut w);
                }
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
        let lam_max = eig.eigenvalues[order[0]].max(0.0);
        let residual = |i: usize| (beta[m - 1] * eig.eigenvectors[(m - 1, i)]).abs();
        let converged_top = residual(order[0]) <= 1e-8 * lam_max.max(1e-300);
        if !converged_top && !invariant && m_max < n {
            m_max = (2 * m_max).min(n);
            continue;
        }
        let mut pairs = Vec::new();
        for &i in order.iter().take(12) {
            let lam = eig.eigenvalues[i].max(0.0);
            if residual(i) > 1e-6 * lam_max.max(1e-300) {
                continue;
            }
            let s: DVector<f64> = eig.eigenvectors.column(i).into_owned();
            let mut y = vec![0.0; n];
            for (k, q) in basis.iter().enumerate().take(m) {
                axpy(s[k], q, &mut y);
            }
            pairs.push((lam, y));
        }
        return (lam_max, pairs);
    }
}
