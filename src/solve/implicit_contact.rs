//! The wheel–rail contacts of the split scheme, solved implicitly each step.
//!
//! With the rail's bending propagated in closed form, what limits an explicit step is the Hertz
//! contact against the rail's point mass under the wheel, which shrinks as NM grows (the
//! contact's frequency rises like √NM), together with the fastener damping on that localised
//! motion. So the split scheme takes the contact forces in its position update as the average
//! of their values at the step's start and end (the trapezoidal, Newmark β = ¼ treatment):
//! `x_{n+1} = x_{n+1}^explicit + ½ P (c(λ_{n+1}) − c(λ_n))`, where `c(λ)` is the contact's
//! acceleration on the rail modes (`Σ_j λ_j Y_k(x_j)`) and on the wheels (`−r λ_j / m_j`, r rails
//! per wheelset) and `P` each coordinate's held-force response. The wheels' compressions are
//! then linear in the new forces, `δ(λ) = δ* − W λ` with the symmetric positive definite
//! `W = Σ_k ½ P_k Y_k(x_i) Y_k(x_j) + diag(½ P r / m)`, and `λ = H(δ* − W λ)` (H the Hertz
//! law) is solved by Newton's method: one small dense system per step (4 × 4 for one car).
//! The velocity update keeps its weights `Q0 c(λ_n) + Q1 c(λ_{n+1})`. The step stays second
//! order (the average is the trapezoidal rule). The stability limit still counts the contacts
//! (linearised at [`super::system::CONTACT_LOAD_MARGIN`] times the static load) with the
//! explicit part: without them it came out 1.11× the observed blow-up Δt of a vehicle run
//! when this was written (the coupled modes of contact and rail are outside the scalar bound),
//! and at engine 0.3.0 it is the wheelsets' primary-damping cap (c Δt = 1 on a free
//! coordinate: 1.835e-4 s on the paper's track and on the short vehicle system), which the
//! observed blow-up matches to 0.999–1.005× (smooth rail): no margin either way. With them it
//! is 1/1.32–1/1.42 of the blow-up (tests/physics_split.rs). So on the paper's track the
//! implicit contacts make the run stable at the steps the limit allows, rather than raising
//! the limit. (Unlike the joints' held average, `implicit_joints`, the velocity keeps the
//! weights `Q0, Q1`: the derivation there, by which an implicit stiffness drops out of the
//! stability condition, does not apply to the contacts.)

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};
use crate::model::contact::Hertz;
use crate::numerics::kernels::lanes_cross;

/// What the implicit contact solve needs of the step: each rail mode's and each wheel's share
/// of a contact force in the position update.
#[derive(Debug, Clone)]
pub struct ImplicitContacts {
    /// ½ P_k of each rail mode (s², per unit modal mass).
    half_p_rail: Vec<f64>,
    /// Per wheel: its vehicle DOF and ½ P r / m of that DOF (s²/kg).
    wheels: Vec<(usize, f64)>,
    /// Work space of the Newton solve, sized once for the wheels: `W`, the compressions, the
    /// residual (then the Newton step), the Jacobian (then its LU factors) and the LU's row
    /// swaps.
    wmat: DMatrix<f64>,
    delta: Vec<f64>,
    resid: DVector<f64>,
    jac: DMatrix<f64>,
    swaps: Vec<usize>,
}

impl ImplicitContacts {
    /// For rail modes with held-force responses `p_rail` (s²) and wheels `(dof, P, mass)` on
    /// `rails` rails per wheelset.
    pub fn new(p_rail: &[f64], wheels: &[(usize, f64, f64)], rails: f64) -> Self {
        ImplicitContacts {
            half_p_rail: p_rail.iter().map(|p| 0.5 * p).collect(),
            wheels: wheels
                .iter()
                .map(|&(d, p, m)| (d, 0.5 * p * rails / m))
                .collect(),
            wmat: DMatrix::zeros(wheels.len(), wheels.len()),
            delta: vec![0.0; wheels.len()],
            resid: DVector::zeros(wheels.len()),
            jac: DMatrix::zeros(wheels.len(), wheels.len()),
            swaps: vec![0; wheels.len()],
        }
    }

    /// Adds `sign ½ P c(forces)` to the rail modes `x_rail` and the vehicle coordinates `xv`,
    /// with the rail mode values under the wheels in `shapes` (four wheels per group,
    /// mode-major, as the run keeps them). Inlined, so that the step loop's vector build
    /// runs it four modes to a vector.
    #[inline(always)]
    pub fn shift(
        &self,
        sign: f64,
        forces: &[f64],
        shapes: &[Vec<[f64; 4]>],
        x_rail: &mut [f64],
        xv: &mut [f64],
    ) {
        for (g, sh) in shapes.iter().enumerate() {
            let f: [f64; 4] =
                std::array::from_fn(|l| sign * forces.get(4 * g + l).copied().unwrap_or(0.0));
            for ((x, s), hp) in x_rail.iter_mut().zip(sh).zip(&self.half_p_rail) {
                *x += hp * ((s[0] * f[0] + s[1] * f[1]) + (s[2] * f[2] + s[3] * f[3]));
            }
        }
        for (&(d, w), f) in self.wheels.iter().zip(forces) {
            xv[d] -= sign * w * f;
        }
    }

    /// Solves `λ = H(δ* − W λ)` for the wheels' forces `lambda` (N; on entry the starting
    /// guess, the last step's forces), given the compressions `delta_star` (m) without the new
    /// forces' share and the mode values `shapes` under the wheels at the new positions.
    /// Newton's method on `F(λ) = λ − H(δ* − W λ)`, Jacobian `I + diag H′ W`; converged when
    /// every force changes by less than 1e-12 of the largest (or 1e-9 N). H is monotone and W
    /// positive definite, so the solution is unique; a solve that does not converge in 50
    /// iterations is reported as a divergence at `time_s`. Inlined into the step loop's vector
    /// build, as [`shift`](Self::shift).
    #[inline(always)]
    pub fn solve(
        &mut self,
        hertz: &Hertz,
        delta_star: &[f64],
        shapes: &[Vec<[f64; 4]>],
        lambda: &mut [f64],
        time_s: f64,
    ) -> Result<()> {
        let nw = lambda.len();
        let wmat = &mut self.wmat;
        // W_ij = Σ_k Y_k(x_i) (½ P_k Y_k(x_j)), four wheels by four at a time.
        for (gj, shj) in shapes.iter().enumerate() {
            for (g, sh) in shapes.iter().enumerate() {
                let block = lanes_cross(sh, shj, &self.half_p_rail);
                for (lj, col) in block.iter().enumerate() {
                    for (l, c) in col.iter().enumerate() {
                        if 4 * g + l < nw && 4 * gj + lj < nw {
                            wmat[(4 * g + l, 4 * gj + lj)] = *c;
                        }
                    }
                }
            }
        }
        for (j, wheel) in self.wheels.iter().enumerate() {
            wmat[(j, j)] += wheel.1;
        }
        let (delta, resid, jac) = (&mut self.delta, &mut self.resid, &mut self.jac);
        for _ in 0..50 {
            for i in 0..nw {
                delta[i] = delta_star[i] - (0..nw).map(|j| wmat[(i, j)] * lambda[j]).sum::<f64>();
            }
            for i in 0..nw {
                resid[i] = lambda[i] - hertz.force(delta[i]);
                for j in 0..nw {
                    jac[(i, j)] =
                        f64::from(u8::from(i == j)) + hertz.stiffness(delta[i]) * wmat[(i, j)];
                }
            }
            if !lu_solve_in_place(jac, &mut self.swaps, resid) {
                return Err(Error::Diverged {
                    time_s,
                    reason: "the implicit wheel–rail contact system is singular".into(),
                });
            }
            let scale = lambda.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let mut done = true;
            for (l, s) in lambda.iter_mut().zip(resid.iter()) {
                *l -= s;
                done &= s.abs() <= (1e-12 * scale).max(1e-9);
            }
            if done {
                return Ok(());
            }
        }
        Err(Error::Diverged {
            time_s,
            reason: "the implicit wheel–rail contact solve did not converge in 50 Newton \
                     iterations: the integration is unstable or the parameters are unphysical"
                .into(),
        })
    }
}

/// Solves `a x = b` in place (`b` becomes x, `a` its LU factors, `swaps` the row swaps) by
/// Gaussian elimination with partial pivoting, written out with the operations of `nalgebra`'s
/// `LU::new(a).solve(b)` in its order (so the same bits), without its allocations: the pivot
/// is the first row of largest |a_ri| (a zero column is skipped, no swap recorded), the
/// multipliers are `a_ri · (1 / a_ii)`, each later column is updated as `a_rc − a_ic l_r`,
/// then the swaps are applied to b, the unit lower factor solved forward and the upper
/// backward (`b_i / u_ii`). False if `a` is singular (a zero on U's diagonal).
fn lu_solve_in_place(a: &mut DMatrix<f64>, swaps: &mut [usize], b: &mut DVector<f64>) -> bool {
    let n = a.nrows();
    for i in 0..n {
        let (mut piv, mut largest) = (i, a[(i, i)].abs());
        for r in i + 1..n {
            if a[(r, i)].abs() > largest {
                (piv, largest) = (r, a[(r, i)].abs());
            }
        }
        let diag = a[(piv, i)];
        swaps[i] = if diag == 0.0 { i } else { piv };
        if diag == 0.0 {
            continue;
        }
        if piv != i {
            a.swap_rows(i, piv);
        }
        let inv_diag = 1.0 / diag;
        for r in i + 1..n {
            a[(r, i)] *= inv_diag;
        }
        for c in i + 1..n {
            let pivot_row = a[(i, c)];
            for r in i + 1..n {
                a[(r, c)] -= pivot_row * a[(r, i)];
            }
        }
    }
    for (i, &piv) in swaps.iter().enumerate() {
        if piv != i {
            b.swap_rows(i, piv);
        }
    }
    for i in 0..n {
        for r in i + 1..n {
            b[r] -= b[i] * a[(r, i)];
        }
    }
    for i in (0..n).rev() {
        if a[(i, i)] == 0.0 {
            return false;
        }
        b[i] /= a[(i, i)];
        for r in 0..i {
            b[r] -= b[i] * a[(r, i)];
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::numerics::lanczos::seeded_uniform;

    #[test]
    fn lu_solve_gives_nalgebras_lu_bits() {
        // Seeded random systems of 1 to 9 unknowns (rows scaled over six decades, so that
        // the pivots move), one with a repeated largest entry (the first one is the pivot)
        // and a Jacobian-like I + diag(h) W: the same bits as nalgebra's public
        // `LU::new(a).solve(b)`, which performs the same operations.
        let mut uniform = seeded_uniform(0x1u64);
        let mut cases: Vec<DMatrix<f64>> = (1..10)
            .map(|n| DMatrix::from_fn(n, n, |i, _| uniform() * 10f64.powi((i % 7) as i32 - 3)))
            .collect();
        cases.push(DMatrix::from_row_slice(
            3,
            3,
            &[1.0, 2.0, 3.0, -4.0, 5.0, 6.0, 4.0, 8.0, 9.0],
        ));
        let w = DMatrix::from_fn(4, 4, |i, j| 1e-9 / (1.0 + (i as f64 - j as f64).abs()));
        cases.push(DMatrix::from_fn(4, 4, |i, j| {
            f64::from(u8::from(i == j)) + 1e9 * (1.0 + i as f64) * w[(i, j)]
        }));
        for a in cases {
            let n = a.nrows();
            let b = DVector::from_fn(n, |i, _| (i as f64 * 0.7).cos());
            let want = a.clone().lu().solve(&b).expect("regular");
            let (mut lu, mut x, mut swaps) = (a.clone(), b.clone(), vec![0; n]);
            assert!(lu_solve_in_place(&mut lu, &mut swaps, &mut x));
            for i in 0..n {
                assert_eq!(x[i].to_bits(), want[i].to_bits(), "n = {n}, row {i}");
            }
        }
        // Singular: refused, as nalgebra refuses it.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 4.0]);
        let b = DVector::from_column_slice(&[1.0, 1.0]);
        assert!(a.clone().lu().solve(&b).is_none());
        let (mut lu, mut x, mut swaps) = (a, b, vec![0; 2]);
        assert!(!lu_solve_in_place(&mut lu, &mut swaps, &mut x));
    }
}
