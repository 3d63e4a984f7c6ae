//! Static equilibrium of the whole system with the vehicle at its start position (SPEC §9),
//! solved with Newton's method on the Hertz contacts after condensing the linear track onto the
//! wheel positions (one Cholesky factorisation of the track stiffness).

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};
use crate::model::contact::Hertz;
use crate::model::track::TrackModel;
use crate::model::vehicle::VehicleModel;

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
    let nt = track.dof();
    let chol = track.stiffness.clone().cholesky().ok_or_else(|| {
        Error::invalid(
            "track",
            "(assembled)",
            "the track has no static support (its stiffness matrix is singular): give the \
             fasteners or the mortar a stiffness above zero",
        )
    })?;
    let nr = track.rail.count;
    let shapes: Vec<Vec<f64>> = wheel_x.iter().map(|&x| track.rail.eval(x)).collect();
    let green: Vec<DVector<f64>> = shapes
        .iter()
        .map(|y| {
            let mut b = DVector::zeros(nt);
            b.rows_mut(0, nr).copy_from_slice(y);
            chol.solve(&b)
        })
        .collect();
    let nw = wheel_x.len();
    // Track compliance at the wheels: A_ij = b_i · K⁻¹ b_j (m/N).
    let a = DMatrix::from_fn(nw, nw, |i, j| {
        shapes[i]
            .iter()
            .zip(green[j].iter())
            .map(|(y, g)| y * g)
            .sum::<f64>()
    });
    let track_for = |p: &[f64]| {
        let mut u = DVector::zeros(nt);
        for (g, pj) in green.iter().zip(p) {
            u.axpy(*pj, g, 1.0);
        }
        u
    };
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
    let ap = &a * DVector::from_column_slice(&p);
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
        let ap = &a * &pv;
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
