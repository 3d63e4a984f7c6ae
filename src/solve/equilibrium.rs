//! Static equilibrium of the whole system with the vehicle at its start position (docs/model.md §9),
//! solved with Newton's method on the Hertz contacts after condensing the linear track onto the
//! wheel positions: up to [`ITERATIVE_DOF`] track coordinates by one Cholesky factorisation of
//! the track stiffness (by panels that skip the zero blocks of the track's coupling pattern),
//! above by preconditioned conjugate gradients on the track operator's products, one solve per
//! wheel (memory linear in the coordinates instead of the factor's n²).

use nalgebra::{DMatrix, DVector};

use super::track_operator::TrackForces;
use crate::error::{Error, Result};
use crate::model::contact::Hertz;
use crate::model::track::{TrackModel, DENSE_ASSEMBLY_DOF};
use crate::model::vehicle::VehicleModel;
use crate::numerics::kernels::{axpy, dot};

/// Track coordinates above which [`static_equilibrium_for`] solves iteratively: the size above
/// which a structured run's track has no dense K ([`DENSE_ASSEMBLY_DOF`]). The paper's 100 m
/// track at the default numerics (956 coordinates) stays on the dense factorisation and its
/// bits; 110 m (1 060) and longer go iterative.
pub const ITERATIVE_DOF: usize = DENSE_ASSEMBLY_DOF;

/// Relative residual `‖K x − b‖ / ‖b‖` at which the conjugate gradients stop.
pub const CG_TOLERANCE: f64 = 1e-12;

/// Largest true relative residual `‖b − K x‖ / ‖b‖` a conjugate-gradient solve is accepted
/// with, once its recursive residual has reached [`CG_TOLERANCE`]: 100 times that, above the
/// drift of the recursion by rounding (measured up to 8e-12 at 2 km).
pub const CG_TRUE_RESIDUAL: f64 = 1e-10;

/// Times a conjugate-gradient solve restarts from its true residual before it is refused.
const CG_REPLACEMENTS: usize = 3;

/// Most conjugate-gradient iterations per wheel before the solve is refused.
const CG_MAX_ITERATIONS: usize = 20_000;

/// The static state.
#[derive(Debug, Clone)]
pub struct StaticState {
    /// Vehicle coordinates (empty without a vehicle).
    pub vehicle: DVector<f64>,
    /// Track coordinates.
    pub track: DVector<f64>,
    /// Contact force of each wheel on the rail (N).
    pub contact_forces: Vec<f64>,
    /// Newton iterations used.
    pub iterations: usize,
}

/// Solves the static equilibrium. `wheel_x` are the wheel positions (m); with `vehicle = None`
/// the wheel forces are the given `fixed_forces` (moving-load problem).
pub fn static_equilibrium(
    vehicle: Option<&VehicleModel>,
    hertz: &Hertz,
    track: &TrackModel,
    wheel_x: &[f64],
    fixed_forces: &[f64],
) -> Result<StaticState> {
    let condensed = Condensed::dense(track, wheel_x)?;
    solve_contacts(vehicle, hertz, &condensed, fixed_forces)
}

/// How [`static_equilibrium_for`] condenses the track onto the wheels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StaticSolve {
    /// [`StaticSolve::Iterative`] above [`ITERATIVE_DOF`] track coordinates on the structured
    /// operator, else [`StaticSolve::Dense`].
    Auto,
    /// The dense Cholesky factorisation of K (as [`static_equilibrium`]).
    Dense,
    /// `K x_i = b_i` (`b_i` the rail mode values at wheel i) by conjugate gradients on the
    /// products of the track operator (`K u` as `forces.apply(u, 0)`), preconditioned by the
    /// track's block diagonal ([`BlockJacobi`]), to [`CG_TOLERANCE`].
    Iterative,
}

/// [`static_equilibrium`] for a prepared run whose track operator is `forces`, condensed as
/// `solve` says.
pub fn static_equilibrium_for(
    vehicle: Option<&VehicleModel>,
    hertz: &Hertz,
    track: &TrackModel,
    forces: &TrackForces,
    wheel_x: &[f64],
    fixed_forces: &[f64],
    solve: StaticSolve,
) -> Result<StaticState> {
    let iterative = match solve {
        StaticSolve::Auto => {
            matches!(forces, TrackForces::Structured(_)) && track.dof() > ITERATIVE_DOF
        }
        StaticSolve::Dense => false,
        StaticSolve::Iterative => true,
    };
    let condensed = if iterative {
        Condensed::iterative(track, forces, wheel_x)?
    } else {
        Condensed::dense(track, wheel_x)?
    };
    solve_contacts(vehicle, hertz, &condensed, fixed_forces)
}

/// The linear track condensed onto the wheels: the compliance `A_ij = b_i · K⁻¹ b_j` (m/N)
/// and the track's displacement under wheel forces p, `K⁻¹ Σ_j p_j b_j`.
enum Condensed {
    /// With K = L Lᵀ: `y_i = L⁻¹ b_i`, `A_ij = y_i · y_j`, the track `L⁻ᵀ Σ_j p_j y_j`.
    Dense {
        chol: Cholesky,
        reduced: Vec<Vec<f64>>,
        a: DMatrix<f64>,
    },
    /// `x_i = K⁻¹ b_i` (conjugate gradients), `A_ij = b_i · x_j`, the track `Σ_j p_j x_j`.
    Iterative { x: Vec<Vec<f64>>, a: DMatrix<f64> },
}

/// The refusal of a track whose stiffness is not positive definite.
fn not_positive_definite() -> Error {
    Error::invalid(
        "track",
        "(assembled)",
        "the track's stiffness matrix is not positive definite in double precision: \
         either nothing supports the track (give the fasteners or the mortar a stiffness \
         above zero) or the stiffnesses span too many orders of magnitude (a stiffness \
         such as 1e300 N/m; keep every stiffness within a few orders of the defaults)",
    )
}

/// The rail mode values at each wheel, zero off the rail coordinates.
fn wheel_loads(track: &TrackModel, wheel_x: &[f64]) -> Vec<Vec<f64>> {
    let nr = track.rail.count;
    wheel_x
        .iter()
        .map(|&x| {
            let mut y = vec![0.0; track.dof()];
            track.rail.eval_into(x, &mut y[..nr]);
            y
        })
        .collect()
}

impl Condensed {
    fn dense(track: &TrackModel, wheel_x: &[f64]) -> Result<Self> {
        if !track.has_dense() {
            return Err(Error::invalid(
                "run.track_operator",
                "structured",
                "the dense static start needs the track's dense stiffness, which a track \
                 assembled for the structured operator above the dense size does not form: \
                 solve it iteratively (the default for such a track)",
            ));
        }
        let chol = Cholesky::new(&track.stiffness).ok_or_else(not_positive_definite)?;
        let mut reduced = wheel_loads(track, wheel_x);
        chol.forward(&mut reduced);
        let nw = wheel_x.len();
        let a = DMatrix::from_fn(nw, nw, |i, j| dot(&reduced[i], &reduced[j]));
        Ok(Condensed::Dense { chol, reduced, a })
    }

    fn iterative(track: &TrackModel, forces: &TrackForces, wheel_x: &[f64]) -> Result<Self> {
        let pre = BlockJacobi::new(track).ok_or_else(not_positive_definite)?;
        let b = wheel_loads(track, wheel_x);
        let x = b
            .iter()
            .map(|bi| conjugate_gradients(forces, &pre, bi))
            .collect::<Result<Vec<_>>>()?;
        let nw = wheel_x.len();
        let a = DMatrix::from_fn(nw, nw, |i, j| dot(&b[i], &x[j]));
        // K is symmetric; its solves' products agree to the tolerance, and the Newton
        // iteration wants the symmetric part.
        let a = 0.5 * (&a + a.transpose());
        Ok(Condensed::Iterative { x, a })
    }

    fn compliance(&self) -> &DMatrix<f64> {
        match self {
            Condensed::Dense { a, .. } | Condensed::Iterative { a, .. } => a,
        }
    }

    fn track_for(&self, p: &[f64]) -> DVector<f64> {
        match self {
            Condensed::Dense { chol, reduced, .. } => {
                let mut u = vec![0.0; reduced.first().map_or(0, Vec::len)];
                for (y, pj) in reduced.iter().zip(p) {
                    axpy(*pj, y, &mut u);
                }
                chol.backward(&mut u);
                DVector::from_vec(u)
            }
            Condensed::Iterative { x, .. } => {
                let mut u = vec![0.0; x.first().map_or(0, Vec::len)];
                for (xj, pj) in x.iter().zip(p) {
                    axpy(*pj, xj, &mut u);
                }
                DVector::from_vec(u)
            }
        }
    }
}

/// Solves `K x = b` by preconditioned conjugate gradients, `K u` from `forces.apply(u, 0)`
/// (see [`preconditioned_cg`]).
fn conjugate_gradients(forces: &TrackForces, pre: &BlockJacobi, b: &[f64]) -> Result<Vec<f64>> {
    let zeros = vec![0.0; b.len()];
    let mut scratch = forces.scratch();
    preconditioned_cg(
        |u, out| forces.apply(u, &zeros, out, &mut scratch),
        |r| pre.solve(r),
        b,
    )
}

/// Solves `K x = b` by conjugate gradients with the products `apply(u, K u)` and the
/// preconditioner `precondition(r) = M⁻¹ r`.
///
/// The iteration updates its residual by recursion (`r -= α K d`), which drifts from the
/// true `b − K x` by the rounding of the products. When the recursive residual reaches
/// [`CG_TOLERANCE`] of the load, the true one is computed: it must be within
/// [`CG_TRUE_RESIDUAL`], or the iteration restarts from it (at most [`CG_REPLACEMENTS`] times;
/// the restarts' iterations count against [`CG_MAX_ITERATIONS`]). Measured on the track: 1e-12
/// to 8e-12 of the load from 150 m to 2 km. An operator that is not linear to rounding leaves
/// a gap far above that (the structured one did, by up to 3e-3, before a sine-grid series of
/// zeros was taken back exactly; see `numerics::sine_grid`): it is refused, not solved. A zero
/// load has the solution zero.
fn preconditioned_cg(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    precondition: impl Fn(&[f64]) -> Vec<f64>,
    b: &[f64],
) -> Result<Vec<f64>> {
    let n = b.len();
    let mut x = vec![0.0; n];
    let b_norm = dot(b, b).sqrt();
    if b_norm == 0.0 {
        return Ok(x);
    }
    let mut r = b.to_vec();
    let mut z = precondition(&r);
    let mut d = z.clone();
    let mut kd = vec![0.0; n];
    let mut rz = dot(&r, &z);
    let mut replacements = 0;
    for _ in 0..CG_MAX_ITERATIONS {
        if dot(&r, &r).sqrt() <= CG_TOLERANCE * b_norm {
            // The true residual, into `r`.
            apply(&x, &mut kd);
            for ((ri, bi), ki) in r.iter_mut().zip(b).zip(&kd) {
                *ri = bi - ki;
            }
            let true_residual = dot(&r, &r).sqrt() / b_norm;
            if true_residual <= CG_TRUE_RESIDUAL {
                return Ok(x);
            }
            if replacements == CG_REPLACEMENTS {
                return Err(Error::Diverged {
                    time_s: 0.0,
                    reason: format!(
                        "static equilibrium: the track operator's true residual stays at \
                         {true_residual:.1e} of the load where its recursion reached \
                         {CG_TOLERANCE:e}, after {CG_REPLACEMENTS} restarts (its products are \
                         not linear to rounding): run it with run.track_operator = \"dense\" \
                         (with --allow-large on a long track) and please report the track"
                    ),
                });
            }
            replacements += 1;
            z = precondition(&r);
            d.copy_from_slice(&z);
            rz = dot(&r, &z);
            continue;
        }
        apply(&d, &mut kd);
        let dkd = dot(&d, &kd);
        // Zero, negative or NaN curvature: not positive definite.
        if dkd.is_nan() || dkd <= 0.0 {
            return Err(not_positive_definite());
        }
        let alpha = rz / dkd;
        axpy(alpha, &d, &mut x);
        axpy(-alpha, &kd, &mut r);
        z = precondition(&r);
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for (di, zi) in d.iter_mut().zip(&z) {
            *di = zi + beta * *di;
        }
    }
    Err(Error::Diverged {
        time_s: 0.0,
        reason: format!(
            "static equilibrium: the conjugate gradients did not reach {CG_TOLERANCE:e} of the \
             load in {CG_MAX_ITERATIONS} iterations"
        ),
    })
}

/// The track stiffness's block diagonal, factored: the rail's and the support's modes one by
/// one (bending and subgrade, plus the fasteners' and the mortar's share as if spread evenly:
/// `k_f/(d m_r)` and `k_m/m_f`), each slab's modes as one block (bending, mortar springs and
/// the fasteners on it, exactly as in K). Positive definite when K is.
pub struct BlockJacobi {
    /// Inverse of the rail's and the support's diagonal (zero on the slab coordinates).
    inverse_diagonal: Vec<f64>,
    /// Each slab's first coordinate and its block's Cholesky factor.
    slabs: Vec<(usize, nalgebra::Cholesky<f64, nalgebra::Dyn>)>,
}

impl BlockJacobi {
    /// The preconditioner of `track`, or `None` if a slab's block is not positive definite.
    pub fn new(track: &TrackModel) -> Option<Self> {
        let n = track.dof();
        let (k_diag, _) = track.modal_diagonal();
        let mut inverse_diagonal = vec![0.0; n];
        let nr = track.rail.count;
        let (kf, _) = track.fastener_kc;
        let spacing = track.length_m / track.fasteners.len().max(1) as f64;
        let m_r = track.rail.mass_per_m;
        for (j, inv) in inverse_diagonal.iter_mut().enumerate().take(nr) {
            *inv = 1.0 / (k_diag[j] + kf / (spacing * m_r));
        }
        if let Some(sup) = &track.support {
            let spread = match track.mortar_model {
                crate::params::MortarModel::Traditional => 0.0,
                _ => track.traditional_mortar.0 / sup.mass_per_m,
            };
            for m in 0..sup.count {
                let d = track.support_dof0 + m;
                inverse_diagonal[d] = 1.0 / (k_diag[d] + spread);
            }
        }
        let mut slabs = Vec::with_capacity(track.slabs.len());
        let mut phi = Vec::new();
        for (s, piece) in track.slabs.iter().enumerate() {
            let m = piece.modes.count();
            let d0 = piece.dof0;
            let mut block = track
                .slab_mortar
                .get(s)
                .map_or_else(|| DMatrix::zeros(m, m), |b| b[0].clone());
            for j in 0..m {
                block[(j, j)] += k_diag[d0 + j];
            }
            phi.resize(m, 0.0);
            for f in track.fasteners.iter().filter(|f| f.slab == s) {
                piece.modes.eval_into(f.x_m - piece.start_m, &mut phi);
                for a in 0..m {
                    for b in 0..m {
                        block[(a, b)] += kf * phi[a] * phi[b];
                    }
                }
            }
            slabs.push((d0, block.cholesky()?));
        }
        Some(BlockJacobi {
            inverse_diagonal,
            slabs,
        })
    }

    /// `M⁻¹ r`.
    pub fn solve(&self, r: &[f64]) -> Vec<f64> {
        let mut z: Vec<f64> = r
            .iter()
            .zip(&self.inverse_diagonal)
            .map(|(a, b)| a * b)
            .collect();
        for (d0, chol) in &self.slabs {
            let m = chol.l_dirty().nrows();
            let x = chol.solve(&DVector::from_column_slice(&r[*d0..*d0 + m]));
            z[*d0..*d0 + m].copy_from_slice(x.as_slice());
        }
        z
    }
}

/// Newton's method on the Hertz contacts of the vehicle standing on the condensed track (or
/// the fixed wheel forces of a moving load).
fn solve_contacts(
    vehicle: Option<&VehicleModel>,
    hertz: &Hertz,
    condensed: &Condensed,
    fixed_forces: &[f64],
) -> Result<StaticState> {
    let a = condensed.compliance();
    let nw = a.nrows();
    let track_for = |p: &[f64]| condensed.track_for(p);
    let Some(veh) = vehicle else {
        return Ok(StaticState {
            vehicle: DVector::zeros(0),
            track: track_for(fixed_forces),
            contact_forces: fixed_forces.to_vec(),
            iterations: 0,
        });
    };

    let nv = veh.dof();
    let r = veh.rails_per_wheelset;
    let p0 = veh.nominal_wheel_load();
    let mut p = vec![p0; nw];
    let mut z = DVector::zeros(nv);
    // Initial guess: wheels at the compression of P0 on the deflected rail, the rest of the
    // vehicle in equilibrium on them.
    let ap = a * DVector::from_column_slice(&p);
    let wheel_dofs: Vec<usize> = veh.wheels.iter().map(|w| w.dof).collect();
    for (j, &d) in wheel_dofs.iter().enumerate() {
        z[d] = hertz.compression(p0) + ap[j];
    }
    let rest: Vec<usize> = (0..nv).filter(|i| !wheel_dofs.contains(i)).collect();
    if !rest.is_empty() {
        let krr = DMatrix::from_fn(rest.len(), rest.len(), |i, j| {
            veh.stiffness[(rest[i], rest[j])]
        });
        let rhs = DVector::from_fn(rest.len(), |i, _| {
            veh.gravity[rest[i]]
                - wheel_dofs
                    .iter()
                    .map(|&d| veh.stiffness[(rest[i], d)] * z[d])
                    .sum::<f64>()
        });
        let sol = krr.lu().solve(&rhs).ok_or_else(|| {
            Error::invalid(
                "vehicle",
                "(assembled)",
                "the suspension has no static stiffness",
            )
        })?;
        for (i, &d) in rest.iter().enumerate() {
            z[d] = sol[i];
        }
    }
    let n = nv + nw;
    for it in 1..=60 {
        let pv = DVector::from_column_slice(&p);
        let ap = a * &pv;
        let mut f = DVector::zeros(n);
        let mut jac = DMatrix::zeros(n, n);
        let kz = &veh.stiffness * &z;
        for i in 0..nv {
            f[i] = kz[i] - veh.gravity[i];
            for j in 0..nv {
                jac[(i, j)] = veh.stiffness[(i, j)];
            }
        }
        for (j, &d) in wheel_dofs.iter().enumerate() {
            f[d] += r * p[j];
            jac[(d, nv + j)] = r;
            let delta = z[d] - ap[j];
            let kh = hertz.stiffness(delta);
            f[nv + j] = p[j] - hertz.force(delta);
            jac[(nv + j, d)] = -kh;
            for k in 0..nw {
                jac[(nv + j, nv + k)] = if j == k { 1.0 } else { 0.0 } + kh * a[(j, k)];
            }
        }
        let step = jac.lu().solve(&(-&f)).ok_or_else(|| Error::Diverged {
            time_s: 0.0,
            reason: "static equilibrium: singular Newton matrix (a wheel lost contact at rest?)"
                .into(),
        })?;
        for i in 0..nv {
            z[i] += step[i];
        }
        for j in 0..nw {
            p[j] += step[nv + j];
        }
        let dp = (0..nw).map(|j| step[nv + j].abs()).fold(0.0, f64::max);
        if dp <= 1e-13 * p0 {
            return Ok(StaticState {
                vehicle: z,
                track: track_for(&p),
                contact_forces: p,
                iterations: it,
            });
        }
    }
    Err(Error::Diverged {
        time_s: 0.0,
        reason: "static equilibrium did not converge in 60 Newton iterations".into(),
    })
}

/// Cholesky factor `K = L Lᵀ` of a symmetric positive definite matrix, computed by panels of
/// columns: column by column within a panel, then one matrix product (a fused multiply–add
/// kernel) for the part of the matrix to its lower right. Each panel stops at its last nonzero
/// row, so the factorisation follows the matrix's profile: in the track's order [rail | slabs |
/// support] the rail couples to the support layer only through the slabs, so the support rows
/// below the rail columns are zero in K and stay exactly zero in L, and that block is skipped.
struct Cholesky {
    /// L in the lower triangle; the strict upper triangle is scratch.
    l: DMatrix<f64>,
    /// Per column j: one past the last row where L may be nonzero.
    end: Vec<usize>,
}

impl Cholesky {
    /// Columns per panel.
    const PANEL: usize = 32;

    /// The factor of `a` (its lower triangle is read), or `None` if `a` is not positive definite.
    fn new(a: &DMatrix<f64>) -> Option<Self> {
        let n = a.nrows();
        let mut l = a.clone();
        let mut end = vec![n; n];
        let mut k0 = 0;
        while k0 < n {
            let k1 = (k0 + Self::PANEL).min(n);
            let m_end = (k1..n)
                .rev()
                .find(|&r| (k0..k1).any(|c| l[(r, c)] != 0.0))
                .map_or(k1, |r| r + 1);
            let data = l.as_mut_slice();
            for j in k0..k1 {
                let (left, right) = data.split_at_mut(j * n);
                let col_j = &mut right[..n];
                for k in k0..j {
                    let col_k = &left[k * n..(k + 1) * n];
                    let f = col_k[j];
                    if f != 0.0 {
                        axpy(-f, &col_k[j..m_end], &mut col_j[j..m_end]);
                    }
                }
                let d = col_j[j];
                // Zero, negative or NaN pivot: not positive definite.
                if d.is_nan() || d <= 0.0 {
                    return None;
                }
                let d = d.sqrt();
                col_j[j] = d;
                col_j[j + 1..m_end].iter_mut().for_each(|x| *x /= d);
                end[j] = m_end;
            }
            // A[k1.., k1..] −= L_panel L_panelᵀ on the lower triangle, a block column at a time.
            let (panel, mut rest) = l.columns_range_pair_mut(k0..k1, k1..);
            let mut c0 = k1;
            while c0 < m_end {
                let c1 = (c0 + Self::PANEL).min(m_end);
                let right = panel.rows_range(c0..c1).transpose();
                rest.view_mut((c0, c0 - k1), (m_end - c0, c1 - c0)).gemm(
                    -1.0,
                    &panel.rows_range(c0..m_end),
                    &right,
                    1.0,
                );
                c0 = c1;
            }
            k0 = k1;
        }
        Some(Cholesky { l, end })
    }

    /// Overwrites each `b` with `L⁻¹ b` (forward substitution, all right-hand sides per column).
    fn forward(&self, bs: &mut [Vec<f64>]) {
        let n = self.l.nrows();
        let l = self.l.as_slice();
        for j in 0..n {
            let col = &l[j * n..(j + 1) * n];
            let below = &col[j + 1..self.end[j]];
            for b in bs.iter_mut() {
                b[j] /= col[j];
                let f = b[j];
                if f != 0.0 {
                    axpy(-f, below, &mut b[j + 1..self.end[j]]);
                }
            }
        }
    }

    /// Overwrites `y` with `L⁻ᵀ y` (back substitution).
    fn backward(&self, y: &mut [f64]) {
        let n = self.l.nrows();
        let l = self.l.as_slice();
        for j in (0..n).rev() {
            let col = &l[j * n..(j + 1) * n];
            let e = self.end[j];
            y[j] = (y[j] - dot(&col[j + 1..e], &y[j + 1..e])) / col[j];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A symmetric positive definite matrix with the track's pattern: a dense "rail" block, a
    /// "slab" block coupled to both, a "support" block not coupled to the rail.
    fn patterned(nr: usize, ns: usize, nsup: usize) -> DMatrix<f64> {
        let n = nr + ns + nsup;
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let g = DMatrix::from_fn(n, n, |i, j| {
            let rail = |k: usize| k < nr;
            let sup = |k: usize| k >= nr + ns;
            if (rail(i) && sup(j)) || (sup(i) && rail(j)) {
                0.0
            } else {
                rnd()
            }
        });
        // The symmetric part of G (G Gᵀ would fill the zero blocks), made positive definite by
        // a dominant diagonal.
        let mut a = DMatrix::zeros(n, n);
        for i in 0..n {
            for j in 0..n {
                a[(i, j)] = 0.5 * (g[(i, j)] + g[(j, i)]);
            }
            // Diagonal dominance with scales over six decades, like rail and slab modes.
            a[(i, i)] = (n as f64) * 10f64.powf(6.0 * (i % 7) as f64 / 6.0);
        }
        a
    }

    #[test]
    fn factor_reproduces_the_matrix_and_solves() {
        for (nr, ns, nsup) in [(40, 30, 50), (1, 2, 0), (70, 5, 33)] {
            let a = patterned(nr, ns, nsup);
            let n = a.nrows();
            let ch = Cholesky::new(&a).expect("positive definite");
            let l = DMatrix::from_fn(n, n, |i, j| if i >= j { ch.l[(i, j)] } else { 0.0 });
            // L Lᵀ = A to rounding: entries ~ n · ε · max|A| (backward stability of Cholesky).
            let r = &l * l.transpose() - &a;
            let scale = a.amax();
            assert!(r.amax() <= 1e-13 * scale, "‖LLᵀ − A‖ = {:e}", r.amax());
            // The pattern: rows beyond `end` are exactly zero in L.
            for j in 0..n {
                for i in ch.end[j]..n {
                    assert_eq!(ch.l[(i, j)], 0.0);
                }
            }
            if nsup > 0 && nr >= Cholesky::PANEL {
                assert!(
                    ch.end[0] <= nr + ns,
                    "the support rows under the rail are skipped"
                );
            }
            // Solve A x = b through forward and back substitution; residual to rounding.
            let b: Vec<f64> = (0..n).map(|i| ((i * 7 % 11) as f64) - 5.0).collect();
            let mut y = vec![b.clone()];
            ch.forward(&mut y);
            let mut x = y.pop().unwrap();
            ch.backward(&mut x);
            let res = &a * DVector::from_column_slice(&x) - DVector::from_column_slice(&b);
            let bn = DVector::from_column_slice(&b).amax();
            assert!(res.amax() <= 1e-12 * bn, "residual {:e}", res.amax());
        }
    }

    /// An SPD tridiagonal system (the 1-D Laplacian plus a shift, condition ~4e3) solved by
    /// the conjugate gradients with a Jacobi preconditioner: to 1e-10 of the largest value of
    /// the solution from the dense LU (the acceptance is a true residual of 1e-10 of the load
    /// times a condition of at most 4e3 in the relative error: measured far below); a zero
    /// load gives zero at once.
    #[test]
    fn conjugate_gradients_solve_a_spd_system_and_a_zero_load() {
        let n = 200;
        let a = DMatrix::from_fn(n, n, |i, j| match i.abs_diff(j) {
            0 => 2.001,
            1 => -1.0,
            _ => 0.0,
        });
        let b: Vec<f64> = (0..n).map(|i| ((i * 7 + 1) as f64).sin()).collect();
        let apply = |u: &[f64], out: &mut [f64]| {
            out.copy_from_slice((&a * DVector::from_column_slice(u)).as_slice())
        };
        let jacobi = |r: &[f64]| r.iter().map(|v| v / 2.001).collect::<Vec<_>>();
        let x = preconditioned_cg(apply, jacobi, &b).unwrap();
        let want = a
            .clone()
            .lu()
            .solve(&DVector::from_column_slice(&b))
            .unwrap();
        let err = (DVector::from_column_slice(&x) - &want).amax();
        assert!(err <= 1e-10 * want.amax(), "{err:e} of {:e}", want.amax());
        let zero = preconditioned_cg(apply, jacobi, &vec![0.0; n]).unwrap();
        assert!(zero.iter().all(|v| *v == 0.0));
    }

    /// Products that are not the linear map to rounding (each rounded to single precision,
    /// ~6e-8 of its size, as the sine grid's crosstalk once put an error on them that did not
    /// scale with the input) let the recursion converge but not the true residual: refused,
    /// naming the true residual, after the restarts. The same products in double precision
    /// pass (the refusal is the rounding's).
    #[test]
    fn conjugate_gradients_refuse_products_that_are_not_linear() {
        let n = 50;
        let b: Vec<f64> = (0..n).map(|i| 1.0 + (i as f64).cos()).collect();
        let solve = |single: bool| {
            let apply = |u: &[f64], out: &mut [f64]| {
                for (i, o) in out.iter_mut().enumerate() {
                    let left = if i > 0 { u[i - 1] } else { 0.0 };
                    let right = if i + 1 < n { u[i + 1] } else { 0.0 };
                    let v = (2.0 + i as f64 / n as f64) * u[i] - 0.5 * (left + right);
                    *o = if single { v as f32 as f64 } else { v };
                }
            };
            preconditioned_cg(apply, |r: &[f64]| r.to_vec(), &b)
        };
        assert!(solve(false).is_ok());
        let err = solve(true).unwrap_err().to_string();
        assert!(
            err.contains("true residual") && err.contains("not linear"),
            "{err}"
        );
    }

    #[test]
    fn singular_or_indefinite_matrix_is_refused() {
        let mut a = patterned(10, 5, 8);
        for j in 0..a.ncols() {
            a[(12, j)] = 0.0;
            a[(j, 12)] = 0.0;
        }
        assert!(Cholesky::new(&a).is_none(), "zero row");
        let mut b = patterned(10, 5, 8);
        b[(3, 3)] = -1.0;
        assert!(Cholesky::new(&b).is_none(), "negative pivot");
    }

    #[test]
    fn track_without_static_support_is_refused() {
        // No fastener or mortar stiffness: the slabs' rigid modes have zero stiffness.
        let mut t = crate::params::Track {
            length_m: 13.0,
            ..Default::default()
        };
        t.fastener.stiffness_n_per_m = 0.0;
        t.mortar.stiffness_n_per_m2 = 0.0;
        let counts = crate::model::track::ModeCounts {
            rail: 10,
            slab: 4,
            support: 8,
        };
        let tm = TrackModel::assemble(&t, counts, 0.05).expect("assemble");
        let err = static_equilibrium(None, &Hertz::for_wheel_radius(0.43), &tm, &[5.0], &[5e4])
            .expect_err("singular stiffness");
        assert!(
            err.to_string().contains("nothing supports the track"),
            "{err}"
        );
    }
}
