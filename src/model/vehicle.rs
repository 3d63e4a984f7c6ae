//! The multibody vehicle (docs/model.md §2), assembled from spring–damper elements between rigid
//! bodies so that the same code serves one car or a train of several.
//!
//! Degrees of freedom per car, in order: car body bounce `Z_c` (m) and pitch `β_c` (rad), bogie 1
//! (front) bounce and pitch, bogie 2 bounce and pitch, wheelsets 1–4 bounce (front to rear).
//! A body point at longitudinal offset `e` (m, positive forward) moves `Z + e β` (downward).

use nalgebra::{DMatrix, DVector};

use crate::params::Vehicle;

/// Degrees of freedom of one car.
pub const DOF_PER_CAR: usize = 10;

/// One wheel–rail contact of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wheel {
    /// Index of the wheelset bounce DOF.
    pub dof: usize,
    /// Distance behind the leading wheelset of the train (m): `a_j` of docs/model.md §2.
    pub offset_m: f64,
}

/// Assembled linear vehicle: `M Z̈ + C Ż + K Z = F_g − Σ_j 2 P_j e_j`.
#[derive(Debug, Clone)]
pub struct VehicleModel {
    /// Diagonal of the mass matrix (kg or kg m²).
    pub mass: DVector<f64>,
    /// Stiffness matrix (N/m, N, N m).
    pub stiffness: DMatrix<f64>,
    /// Damping matrix.
    pub damping: DMatrix<f64>,
    /// Gravity load (N; zero on pitch DOFs).
    pub gravity: DVector<f64>,
    /// Wheel contacts, leading first.
    pub wheels: Vec<Wheel>,
    /// Each wheelset stands on two rails; the half-track rail carries one of them
    /// (docs/model.md §1).
    pub rails_per_wheelset: f64,
}

/// A point on a body: (bounce dof, pitch dof if the body pitches, lever arm e in m).
type BodyPoint = (usize, Option<usize>, f64);

fn add_element(
    k: &mut DMatrix<f64>,
    c: &mut DMatrix<f64>,
    a: BodyPoint,
    b: BodyPoint,
    kk: f64,
    cc: f64,
) {
    let mut entries: Vec<(usize, f64)> = vec![(a.0, 1.0), (b.0, -1.0)];
    if let Some(p) = a.1 {
        entries.push((p, a.2));
    }
    if let Some(p) = b.1 {
        entries.push((p, -b.2));
    }
    for &(i, bi) in &entries {
        for &(j, bj) in &entries {
            k[(i, j)] += kk * bi * bj;
            c[(i, j)] += cc * bi * bj;
        }
    }
}

impl VehicleModel {
    /// Assembles the train described by `v` under gravity `g` (m/s²).
    pub fn assemble(v: &Vehicle, g: f64) -> Self {
        let n = DOF_PER_CAR * v.cars;
        let mut mass = DVector::zeros(n);
        let mut k = DMatrix::zeros(n, n);
        let mut c = DMatrix::zeros(n, n);
        let mut wheels = Vec::with_capacity(4 * v.cars);
        let lc = 0.5 * v.bogie_centre_distance_m;
        let lt = 0.5 * v.wheelbase_m;
        for car in 0..v.cars {
            let o = DOF_PER_CAR * car;
            let (zc, bc) = (o, o + 1);
            mass[zc] = v.car_body_mass_kg;
            mass[bc] = v.car_body_pitch_inertia_kg_m2;
            for (bogie, arm) in [(0usize, lc), (1, -lc)] {
                let (zt, bt) = (o + 2 + 2 * bogie, o + 3 + 2 * bogie);
                mass[zt] = v.bogie_mass_kg;
                mass[bt] = v.bogie_pitch_inertia_kg_m2;
                // Secondary suspension: two sides per bogie.
                add_element(
                    &mut k,
                    &mut c,
                    (zc, Some(bc), arm),
                    (zt, Some(bt), 0.0),
                    2.0 * v.secondary_stiffness_n_per_m,
                    2.0 * v.secondary_damping_n_s_per_m,
                );
                for (axle, axle_arm) in [(0usize, lt), (1, -lt)] {
                    let zw = o + 6 + 2 * bogie + axle;
                    mass[zw] = v.wheelset_mass_kg;
                    // Primary suspension: two axle boxes per wheelset.
                    add_element(
                        &mut k,
                        &mut c,
                        (zt, Some(bt), axle_arm),
                        (zw, None, 0.0),
                        2.0 * v.primary_stiffness_n_per_m,
                        2.0 * v.primary_damping_n_s_per_m,
                    );
                    let behind_front = car as f64 * v.car_spacing_m + (lc + lt) - (arm + axle_arm);
                    wheels.push(Wheel {
                        dof: zw,
                        offset_m: behind_front,
                    });
                }
            }
        }
        let gravity = DVector::from_iterator(
            n,
            (0..n).map(|i| match i % DOF_PER_CAR {
                1 | 3 | 5 => 0.0,
                _ => mass[i] * g,
            }),
        );
        VehicleModel {
            mass,
            stiffness: k,
            damping: c,
            gravity,
            wheels,
            rails_per_wheelset: 2.0,
        }
    }

    /// Number of degrees of freedom.
    pub fn dof(&self) -> usize {
        self.mass.len()
    }

    /// Static load of one wheel on one rail if the weight is shared equally (N):
    /// `P0 = (M_c + 2 M_t + 4 M_w) g / 8` for one car (docs/model.md §1).
    pub fn nominal_wheel_load(&self) -> f64 {
        self.gravity.sum() / (self.rails_per_wheelset * self.wheels.len() as f64)
    }
}
