//! The slab joints' springs in the split scheme, solved implicitly each step.
//!
//! **Why.** A connected joint ties two slab ends by a shear spring `k_v` (6.4e10 N/m) and a
//! bending spring `k_θ` (8e8 N m/rad) against modal masses of the order of the slab's: the
//! motions that bend or shear a joint reach ω ≈ 3.4e4 rad/s, far above the slab's own modes,
//! and as an explicit coupling that stiffness brought the split scheme's Δt auto down to
//! 4.36e-5 s on the paper's track (1.03e-4 s with free slabs). But the joints are few (two
//! springs per joint), constant and linear, so the scheme takes them implicitly, which leaves
//! its limit to the rest of the explicit coupling.
//!
//! **The treatment.** Write the joints' acceleration on the track's coordinates as
//! `j(x) = −M⁻¹ B K_J Bᵀ x`, with one column `b_a` of B per spring (its mode values or slopes
//! on the left slab's end, minus the right slab's) and `K_J = diag(k_a)`. The split step of each
//! coordinate (`Split::step`: `x_{n+1} = E11 x_n + E12 v_n + P g_n`,
//! `v_{n+1} = E21 x_n + E22 v_n + Q0 g_n + Q1 g_{n+1}`) holds the coupling acceleration `g`
//! over the step; for the joints' share this module holds instead the average of its values at
//! the step's two ends, `j̄ = ½ (j_n + j_{n+1})`, in the position and in the velocity: the step
//! moves `x_{n+1}` by `½ P (j_{n+1} − j_n)` and the partial velocity by
//! `½ (Q1 − Q0) (j_n − j_{n+1})` after the explicit step (whose `g_n` has the joints at `x_n`,
//! and whose next `g_{n+1}` has them at `x_{n+1}`). With the joint forces `λ = K_J Bᵀ x` and
//! `Δλ = λ_{n+1} − λ_n` that is
//!
//! ```text
//! x_{n+1} = x* − ½ P M⁻¹ B Δλ,   v⁻_{n+1} = v⁻* + ½ (Q1 − Q0) M⁻¹ B Δλ,
//! (K_J⁻¹ + Bᵀ ½ P M⁻¹ B) Δλ = Bᵀ (x* − x_n)
//! ```
//!
//! (`x*`, `v⁻*`: the explicit step's), one constant symmetric positive definite system of one
//! row per spring, banded (a spring shares coordinates only with the springs of its own and
//! the two neighbouring joints), factored once per run ([`BandCholesky`]).
//!
//! **What is exact.** The statics (a constant joint force is held exactly), and the scheme is
//! second order in the joints (the average of the two ends is the trapezoidal rule). The
//! joints' own motion far above the step (ωΔt ≫ 1) is not resolved: it keeps its static
//! flexibility, but it oscillates undamped at an aliased frequency `2 atan(ωΔt/2)/Δt` on a
//! free coordinate, as under the trapezoidal rule, which is why the accuracy is checked against
//! a converged reference (tests/physics_split.rs) rather than assumed.
//!
//! **Why the limit still holds.** Eliminating the velocities as in `integrator`'s module doc,
//! the held average gives each coordinate i the two-step form
//! `x_{n+1} − tr E_i x_n + det E_i x_{n−1} = a_i g_n + ½ P_i (j_{n+1} + j_n)_i + ½ b_i (j_n + j_{n−1})_i`
//! with `a_i = P_i + E12 Q1` (the explicit coupling's weight) and `b_i = E12 (Q0 + Q1) − E22 P`;
//! on the undamped exact branch `a_i = 2 P_i` and `b_i = P_i`, with `P_i = (1 − cos ξ_i)/ω_i²`.
//! There, with `Ψ = diag(P_i/Δt²)`, `C = diag(cos ξ_i)`,
//! `K̂_J = M^{−½} B K_J Bᵀ M^{−½}` and the explicit coupling `K̂_c`, the recurrence is
//! `A x_{n+1} − (2 Ψ⁻¹ C − Δt² K̂_J − 2 Δt² K̂_c) x_n + A x_{n−1} = 0` with
//! `A = Ψ⁻¹ + ½ Δt² K̂_J` (mass-normalised coordinates), symmetric and palindromic: stable iff
//! `−2A ≤ 2 Ψ⁻¹ C − Δt² K̂_J − 2 Δt² K̂_c ≤ 2A`, i.e. iff `Δt² K̂_c ≤ Ψ⁻¹ (C + I) = diag r(ξ_i)`
//! (r = 4 at ξ → 0 and cot²(½) = 3.35 at ξ = 1; the upper bound holds for any
//! `K̂_J, K̂_c ≥ 0`): `K̂_J` drops out, and the condition is the
//! one the split limit already checks on the explicit remainder without the joints. On the
//! θ branch and with damping the form is not symmetric; there the scheme's caps on an explicit
//! stiffness and an explicit damping on one coordinate are unchanged by an implicit joint
//! stiffness from (0.3/Δt)² to (30/Δt)² (ξ_d from 0 to 10, with and without diagonal damping;
//! `an_implicit_joint_of_any_stiffness_leaves_the_explicit_caps_unchanged`, on this code), and
//! so are the caps of a full explicit coupling on three coordinates of different masses joined
//! by two joints up to (10/Δt)², on the exact branch equal to the closed form above and on
//! mixed branches with damping equal to those without the joints
//! (`implicit_joints_between_three_slabs_leave_the_explicit_caps_unchanged`); the limit is
//! held against the observed blow-up of connected-slab systems (tests/physics_split.rs). So the stability limit leaves the joint springs out of the
//! explicit part (`system.rs`), with no other change.

use crate::model::track::ModalSpring;

use super::integrator::ModalStep;

/// The joints' implicit step (module doc): the springs, each coordinate's share of a joint
/// force in the position and in the velocity update, and the factored system.
#[derive(Debug, Clone)]
pub struct ImplicitJoints {
    /// Per spring: its nonzero entries of `b` as (coordinate, value), by coordinate.
    springs: Vec<Vec<(usize, f64)>>,
    /// Per track coordinate: `½ P / m` (s²/kg) and `½ (Q1 − Q0) / m` (s/kg).
    half_p: Vec<f64>,
    half_dq: Vec<f64>,
    /// `K_J⁻¹ + Bᵀ ½ P M⁻¹ B`, factored.
    system: BandCholesky,
    /// The right-hand side `Bᵀ (x* − x_n)`, then `Δλ`.
    rhs: Vec<f64>,
}

impl ImplicitJoints {
    /// For the joint springs `springs` (none: `None`) on track coordinates whose split steps are
    /// `steps` and whose masses have the inverses `inv_mass` (1/kg).
    pub fn new(springs: &[ModalSpring], steps: &[ModalStep], inv_mass: &[f64]) -> Option<Self> {
        if springs.is_empty() {
            return None;
        }
        let entries = |s: &ModalSpring| {
            let mut e: Vec<(usize, f64)> = Vec::new();
            let (o, w) = &s.upper;
            e.extend(w.iter().enumerate().map(|(i, v)| (o + i, *v)));
            if let Some((o, w)) = &s.lower {
                e.extend(w.iter().enumerate().map(|(i, v)| (o + i, -v)));
            }
            e.sort_by_key(|p| p.0);
            e
        };
        let b: Vec<Vec<(usize, f64)>> = springs.iter().map(entries).collect();
        let half_p: Vec<f64> = steps
            .iter()
            .zip(inv_mass)
            .map(|(s, im)| 0.5 * s.p * im)
            .collect();
        let half_dq: Vec<f64> = steps
            .iter()
            .zip(inv_mass)
            .map(|(s, im)| 0.5 * (s.q[1] - s.q[0]) * im)
            .collect();
        // G_ab = Σ_c b_a(c) ½ P_c / m_c b_b(c) over the coordinates both springs touch.
        let g = |a: &[(usize, f64)], c: &[(usize, f64)]| {
            let (mut i, mut j, mut sum) = (0, 0, 0.0);
            while i < a.len() && j < c.len() {
                match a[i].0.cmp(&c[j].0) {
                    std::cmp::Ordering::Less => i += 1,
                    std::cmp::Ordering::Greater => j += 1,
                    std::cmp::Ordering::Equal => {
                        sum += a[i].1 * half_p[a[i].0] * c[j].1;
                        i += 1;
                        j += 1;
                    }
                }
            }
            sum
        };
        let span = |e: &[(usize, f64)]| (e[0].0, e[e.len() - 1].0);
        let overlap = |a: usize, c: usize| {
            let ((a0, a1), (c0, c1)) = (span(&b[a]), span(&b[c]));
            a0 <= c1 && c0 <= a1
        };
        let m = b.len();
        let band = (0..m)
            .flat_map(|a| (a + 1..m).map(move |c| (a, c)))
            .filter(|&(a, c)| overlap(a, c))
            .map(|(a, c)| c - a)
            .max()
            .unwrap_or(0);
        let system = BandCholesky::new(m, band, |a, c| {
            let diag = if a == c { 1.0 / springs[a].k } else { 0.0 };
            diag + g(&b[a], &b[c])
        })
        .expect("K_J⁻¹ + Bᵀ ½ P M⁻¹ B is positive definite: k > 0, P > 0");
        Some(ImplicitJoints {
            springs: b,
            half_p,
            half_dq,
            system,
            rhs: vec![0.0; m],
        })
    }

    /// After the explicit step from `x_prev` (x_n) to `x` (x*, with partial velocities
    /// `v_part`): solves for the joint forces' change Δλ and moves `x` to x_{n+1} and `v_part`
    /// to the partial velocity of the held average (module doc).
    #[inline(always)]
    pub fn correct(&mut self, x_prev: &[f64], x: &mut [f64], v_part: &mut [f64]) {
        for (r, b) in self.rhs.iter_mut().zip(&self.springs) {
            *r = b.iter().map(|&(c, v)| v * (x[c] - x_prev[c])).sum();
        }
        self.system.solve(&mut self.rhs);
        for (dl, b) in self.rhs.iter().zip(&self.springs) {
            for &(c, v) in b {
                x[c] -= self.half_p[c] * v * dl;
                v_part[c] += self.half_dq[c] * v * dl;
            }
        }
    }
}

/// The Cholesky factor `L` (`A = L Lᵀ`) of a symmetric positive definite band matrix with
/// `band` nonzero diagonals on each side of the main one, stored by rows (row i: columns
/// `i − band ..= i`, the ones before column 0 zero).
#[derive(Debug, Clone)]
pub struct BandCholesky {
    n: usize,
    band: usize,
    l: Vec<f64>,
}

impl BandCholesky {
    /// Factors the `n × n` matrix with entries `a(i, j)` (read for `i − band ≤ j ≤ i` only);
    /// `None` if it is not positive definite.
    pub fn new(n: usize, band: usize, a: impl Fn(usize, usize) -> f64) -> Option<Self> {
        let w = band + 1;
        let mut l = vec![0.0; n * w];
        // l[i * w + band − (i − j)] = L_ij.
        let at = |i: usize, j: usize| i * w + band - (i - j);
        for i in 0..n {
            let j0 = i.saturating_sub(band);
            for j in j0..=i {
                let k0 = j0.max(j.saturating_sub(band));
                let mut s = a(i, j);
                for k in k0..j {
                    s -= l[at(i, k)] * l[at(j, k)];
                }
                if i == j {
                    if s.is_nan() || s <= 0.0 {
                        return None;
                    }
                    l[at(i, i)] = s.sqrt();
                } else {
                    l[at(i, j)] = s / l[at(j, j)];
                }
            }
        }
        Some(BandCholesky { n, band, l })
    }

    /// Solves `A x = b` in place (`b` becomes x).
    pub fn solve(&self, b: &mut [f64]) {
        let (n, band, w) = (self.n, self.band, self.band + 1);
        let at = |i: usize, j: usize| i * w + band - (i - j);
        for i in 0..n {
            let k0 = i.saturating_sub(band);
            let s = (k0..i).fold(b[i], |s, k| s - self.l[at(i, k)] * b[k]);
            b[i] = s / self.l[at(i, i)];
        }
        for i in (0..n).rev() {
            let k1 = n.min(i + band + 1);
            let s = (i + 1..k1).fold(b[i], |s, k| s - self.l[at(k, i)] * b[k]);
            b[i] = s / self.l[at(i, i)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_cholesky_solves_a_banded_spd_system() {
        // A pentadiagonal SPD matrix (diagonally dominant), solved against the dense LU of the
        // same matrix: agreement to 1e-13 relative (both backward stable, condition ~3).
        let n = 17;
        let a = |i: usize, j: usize| match i.abs_diff(j) {
            0 => 6.0 + i as f64 * 0.1,
            1 => -1.5 + 0.01 * (i + j) as f64,
            2 => 0.7,
            _ => 0.0,
        };
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let dense = nalgebra::DMatrix::from_fn(n, n, a);
        let want = dense
            .lu()
            .solve(&nalgebra::DVector::from_column_slice(&b))
            .expect("regular");
        let chol = BandCholesky::new(n, 2, a).expect("positive definite");
        let mut x = b.clone();
        chol.solve(&mut x);
        for i in 0..n {
            assert!((x[i] - want[i]).abs() <= 1e-13 * want.amax(), "row {i}");
        }
        // Not positive definite: refused.
        assert!(BandCholesky::new(3, 1, |i, j| if i == j { 1.0 } else { 2.0 }).is_none());
    }
}
