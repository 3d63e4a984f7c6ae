//! One run's working state, built per run from a [`Prepared`] (which it only reads): the
//! coordinates, velocities and accelerations of track and vehicle, the contact forces, the rail's
//! mode values under the wheels, and the steps of one time step as methods: contact forces,
//! track accelerations, vehicle accelerations, advance (Zhai's method or the split scheme).

use nalgebra::{DMatrix, DVector};

use super::implicit_contact::ImplicitContacts;
use super::implicit_joints::ImplicitJoints;
use super::integrator::{BackwardVelocity, Split, Zhai};
use super::kinematics::Kinematics;
use super::system::Prepared;
use super::taps::StepState;
use super::track_operator::TrackScratch;
use crate::error::{Error, Result};
use crate::model::irregularity::fade_in;
use crate::model::void::VoidContacts;
use crate::numerics::kernels::{lanes_combine, lanes_dot};
use crate::params::Integrator;

/// The split scheme's per-run parts: each coordinate's diagonal steps (track and vehicle), the
/// track velocities' backward difference, the implicit contacts (see `implicit_contact`) and
/// the implicit slab joints (see `implicit_joints`).
/// Under it `vt` and `vv` hold the velocities the forces are evaluated at (the track's: the
/// positions' backward difference; the vehicle's: predicted), and `at_prev`, `av_prev` the
/// partial velocities (see `Split::step`).
struct SplitParts {
    track: Split,
    vehicle: Split,
    backward: BackwardVelocity,
    implicit: Option<ImplicitContacts>,
    joints: Option<ImplicitJoints>,
}

/// A run's state and scratch; see the module doc.
pub(crate) struct Workspace<'a> {
    p: &'a Prepared,
    kinematics: Kinematics,
    /// Rail modes.
    nr: usize,
    /// `1 / m` of every track coordinate.
    inv_mass: Vec<f64>,
    /// The work space of the prepared track operator's `K u + C u̇` (the operator itself is
    /// shared, read only).
    scratch: TrackScratch,
    /// Mortar voids with a gap: unilateral contact forces, added to `K u + C u̇` each step.
    pub voids: VoidContacts,
    /// The vehicle's `M⁻¹K`, `M⁻¹C` and `M⁻¹F_g`.
    kv: DMatrix<f64>,
    cv: DMatrix<f64>,
    gv: DVector<f64>,
    wheel_dofs: Vec<usize>,
    rails: f64,
    split: Option<SplitParts>,
    xt: DVector<f64>,
    vt: DVector<f64>,
    at: DVector<f64>,
    at_prev: DVector<f64>,
    xv: DVector<f64>,
    vv: DVector<f64>,
    av: DVector<f64>,
    av_prev: DVector<f64>,
    /// Rail mode values under the wheels, four wheels per group side by side (mode-major).
    shapes: Vec<Vec<[f64; 4]>>,
    next_shapes: Vec<Vec<[f64; 4]>>,
    /// Whether `shapes` already holds this step's mode values (the implicit contact solve of
    /// the step before evaluated them at the same wheel positions).
    shapes_ready: bool,
    rail_under: Vec<[f64; 4]>,
    /// Contact force of every wheel (N).
    forces: Vec<f64>,
    wheel_x: Vec<f64>,
    delta_star: Vec<f64>,
    /// Steps in which some wheel had lost contact, summed over wheels.
    pub contact_loss_steps: usize,
}

impl<'a> Workspace<'a> {
    /// The static state at t = 0 of `p`, ready for step 0.
    pub fn new(p: &'a Prepared) -> Workspace<'a> {
        let dt = p.dt_s;
        let track = &p.track;
        let nr = track.rail.count;
        let nt = track.dof();
        let inv_mass: Vec<f64> = track.mass.iter().map(|m| 1.0 / m).collect();
        let veh = p.vehicle.as_ref();
        let nv = veh.map_or(0, |v| v.dof());
        let (kv, cv, gv) = match veh {
            Some(vm) => (
                row_scaled(&vm.stiffness, &vm.mass),
                row_scaled(&vm.damping, &vm.mass),
                vm.gravity.component_div(&vm.mass),
            ),
            None => (
                DMatrix::zeros(0, 0),
                DMatrix::zeros(0, 0),
                DVector::zeros(0),
            ),
        };
        let wheel_dofs: Vec<usize> =
            veh.map_or(Vec::new(), |v| v.wheels.iter().map(|w| w.dof).collect());
        let rails = veh.map_or(1.0, |v| v.rails_per_wheelset);
        let split = (p.spec.integrator() == Integrator::Split).then(|| {
            let (k, c) = track.modal_diagonal();
            let w2: Vec<f64> = k.iter().zip(&inv_mass).map(|(k, im)| k * im).collect();
            let cm: Vec<f64> = c.iter().zip(&inv_mass).map(|(c, im)| c * im).collect();
            let steps = Split::new(&w2, &cm, dt);
            let vehicle_zeros = vec![0.0; nv];
            let vehicle = Split::new(&vehicle_zeros, &vehicle_zeros, dt);
            let implicit = veh.map(|vm| {
                let p_rail: Vec<f64> = steps.steps()[..nr].iter().map(|s| s.p).collect();
                let wheels: Vec<(usize, f64, f64)> = wheel_dofs
                    .iter()
                    .map(|&d| (d, vehicle.steps()[d].p, vm.mass[d]))
                    .collect();
                ImplicitContacts::new(&p_rail, &wheels, rails)
            });
            let joints = ImplicitJoints::new(&track.joint_springs(), steps.steps(), &inv_mass);
            SplitParts {
                joints,
                track: steps,
                vehicle,
                backward: BackwardVelocity::new(nt, dt),
                implicit,
            }
        });
        let nw = p.spec.wheel_offsets_m().len();
        let shapes = vec![vec![[0.0; 4]; nr]; nw.div_ceil(4)];
        Workspace {
            p,
            kinematics: p.kinematics(),
            nr,
            inv_mass,
            scratch: p.forces.scratch(),
            voids: VoidContacts::new(&track.voids),
            kv,
            cv,
            gv,
            wheel_dofs,
            rails,
            split,
            xt: p.static_state.track.clone(),
            vt: DVector::zeros(nt),
            at: DVector::zeros(nt),
            at_prev: DVector::zeros(nt),
            xv: p.static_state.vehicle.clone(),
            vv: DVector::zeros(nv),
            av: DVector::zeros(nv),
            av_prev: DVector::zeros(nv),
            rail_under: vec![[0.0; 4]; shapes.len()],
            next_shapes: shapes.clone(),
            shapes,
            shapes_ready: false,
            forces: vec![0.0; nw],
            wheel_x: vec![0.0; nw],
            delta_star: vec![0.0; nw],
            contact_loss_steps: 0,
        }
    }

    /// Places the wheels at step `n`; returns the time (s), the leading wheel's position (m)
    /// and the fade-in factor.
    #[inline(always)]
    fn wheels_at(&mut self, n: usize) -> (f64, f64, f64) {
        let (t, front) = self.kinematics.at(n);
        for (xw, off) in self.wheel_x.iter_mut().zip(self.p.spec.wheel_offsets_m()) {
            *xw = front - off;
        }
        (t, front, fade_in(t, self.p.spec.fade_in_s()))
    }

    /// Rail mode values under the wheels at `wheel_x`, four per group.
    #[inline(always)]
    fn rail_shapes(&self, wheel_x: &[f64], shapes: &mut [Vec<[f64; 4]>]) {
        for (g, sh) in shapes.iter_mut().enumerate() {
            let x4 = std::array::from_fn(|l| wheel_x.get(4 * g + l).copied().unwrap_or(f64::NAN));
            self.p.track.rail.eval_lanes(x4, sh);
        }
    }

    /// A wheel's compression into the rail (m) from its displacement, the rail's under it,
    /// the fade-in factor and its position.
    #[inline(always)]
    fn compression(&self, wheel: f64, rail: f64, fade: f64, x: f64) -> f64 {
        wheel - rail - fade * self.p.profile.at(x)
    }

    /// Step `n`'s wheel positions and contact forces (the fixed forces of a moving load);
    /// returns the time and the leading wheel's position. Refuses a rail displacement under a
    /// wheel that is not finite or beyond 0.1 m.
    #[inline(always)]
    pub fn contact_forces(&mut self, n: usize) -> Result<(f64, f64)> {
        let (t, front, fade) = self.wheels_at(n);
        if !self.shapes_ready {
            let mut shapes = std::mem::take(&mut self.shapes);
            self.rail_shapes(&self.wheel_x, &mut shapes);
            self.shapes = shapes;
        }
        self.shapes_ready = false;
        let Some(_) = &self.p.vehicle else {
            let nw = self.forces.len();
            self.forces
                .copy_from_slice(&self.p.static_state.contact_forces[..nw]);
            return Ok((t, front));
        };
        let nr = self.nr;
        for (sh, zr) in self.shapes.iter().zip(&mut self.rail_under) {
            *zr = lanes_dot(sh, &self.xt.as_slice()[..nr]);
        }
        for j in 0..self.forces.len() {
            let zr = self.rail_under[j / 4][j % 4];
            if zr.is_nan() || zr.abs() >= 0.1 {
                return Err(Error::Diverged {
                    time_s: t,
                    reason: format!("rail displacement under wheel {} is {zr:e} m: the integration is unstable or the parameters are unphysical", j + 1),
                });
            }
            let delta = self.compression(self.xv[self.wheel_dofs[j]], zr, fade, self.wheel_x[j]);
            let p = self.p.hertz.force(delta);
            if p == 0.0 {
                self.contact_loss_steps += 1;
            }
            self.forces[j] = p;
        }
        Ok((t, front))
    }

    /// Track accelerations: `a = M⁻¹ (f − K u − C u̇)`.
    #[inline(always)]
    pub fn track_accelerations(&mut self) {
        self.p.forces.apply(
            self.xt.as_slice(),
            self.vt.as_slice(),
            self.at.as_mut_slice(),
            &mut self.scratch,
        );
        self.voids.add_forces(
            self.xt.as_slice(),
            self.vt.as_slice(),
            self.at.as_mut_slice(),
        );
        let nr = self.nr;
        for (g, sh) in self.shapes.iter().enumerate() {
            let f4 = std::array::from_fn(|l| -self.forces.get(4 * g + l).copied().unwrap_or(0.0));
            lanes_combine(sh, f4, &mut self.at.as_mut_slice()[..nr]);
        }
        for (a, im) in self.at.as_mut_slice().iter_mut().zip(&self.inv_mass) {
            *a *= -im;
        }
    }

    /// Vehicle accelerations: `Z̈ = M⁻¹ (F_g − K Z − C Ż − rails Σ_j P_j e_j)`.
    #[inline(always)]
    pub fn vehicle_accelerations(&mut self) {
        if let Some(vm) = &self.p.vehicle {
            self.av.copy_from(&self.gv);
            self.av.gemv(-1.0, &self.kv, &self.xv, 1.0);
            self.av.gemv(-1.0, &self.cv, &self.vv, 1.0);
            for j in 0..self.forces.len() {
                let d = self.wheel_dofs[j];
                self.av[d] -= self.rails * self.forces[j] / vm.mass[d];
            }
        }
    }

    /// What the channels read at this step. The split scheme's track accelerations are the
    /// positions' second differences, taken after the run (see `Recorder::finish`): its taps
    /// read positions.
    #[inline(always)]
    pub fn step_state(&self) -> StepState<'_> {
        StepState {
            vehicle_acc: self.av.as_slice(),
            contact_forces: &self.forces,
            track_disp: self.xt.as_slice(),
            track_acc: if self.split.is_some() {
                self.xt.as_slice()
            } else {
                self.at.as_slice()
            },
        }
    }

    /// Whether the track's accelerations are recorded as positions (the split scheme).
    pub fn acc_from_positions(&self) -> bool {
        self.split.is_some()
    }

    /// Refuses a state with a NaN or an infinity (at time `t`, s).
    pub fn check_finite(&self, t: f64) -> Result<()> {
        let bad = self
            .xt
            .iter()
            .chain(self.vt.iter())
            .chain(self.xv.iter())
            .chain(self.vv.iter())
            .any(|x| !x.is_finite())
            || self.at.iter().any(|x| !x.is_finite());
        if bad {
            return Err(Error::Diverged {
                time_s: t,
                reason: "non-finite state (NaN or infinity)".into(),
            });
        }
        Ok(())
    }

    /// Advances from step `n` to `n + 1` (Zhai's method or the split scheme).
    #[inline(always)]
    pub fn advance(&mut self, n: usize) -> Result<()> {
        let first = n == 0;
        match self.split.take() {
            Some(mut parts) => {
                let out = self.advance_split(&mut parts, n);
                self.split = Some(parts);
                out
            }
            None => {
                self.advance_zhai(first);
                Ok(())
            }
        }
    }

    #[inline(always)]
    fn advance_zhai(&mut self, first: bool) {
        let zhai = Zhai::default();
        let dt = self.p.dt_s;
        zhai.step(
            dt,
            first,
            self.xt.as_mut_slice(),
            self.vt.as_mut_slice(),
            self.at.as_slice(),
            self.at_prev.as_slice(),
        );
        zhai.step(
            dt,
            first,
            self.xv.as_mut_slice(),
            self.vv.as_mut_slice(),
            self.av.as_slice(),
            self.av_prev.as_slice(),
        );
        std::mem::swap(&mut self.at, &mut self.at_prev);
        std::mem::swap(&mut self.av, &mut self.av_prev);
    }

    #[inline(always)]
    fn advance_split(&mut self, s: &mut SplitParts, n: usize) -> Result<()> {
        let first = n == 0;
        s.backward.remember(self.xt.as_slice());
        s.track.step(
            first,
            self.xt.as_mut_slice(),
            self.at_prev.as_mut_slice(),
            self.vt.as_mut_slice(),
            self.at.as_slice(),
        );
        if let Some(j) = &mut s.joints {
            let (x, v_part) = (self.xt.as_mut_slice(), self.at_prev.as_mut_slice());
            j.correct(s.backward.previous(), x, v_part);
        }
        s.vehicle.step(
            first,
            self.xv.as_mut_slice(),
            self.av_prev.as_mut_slice(),
            self.vv.as_mut_slice(),
            self.av.as_slice(),
        );
        if let Some(ic) = &mut s.implicit {
            // Trade the contact forces' share at t_n in the position update for the average
            // of those at t_n and t_{n+1}, solved for.
            let nr = self.nr;
            let mut next_shapes = std::mem::take(&mut self.next_shapes);
            {
                let (xr, xvs) = (&mut self.xt.as_mut_slice()[..nr], self.xv.as_mut_slice());
                ic.shift(-1.0, &self.forces, &self.shapes, xr, xvs);
            }
            let (t1, _, fade1) = self.wheels_at(n + 1);
            self.rail_shapes(&self.wheel_x, &mut next_shapes);
            let nw = self.forces.len();
            for (g, sh) in next_shapes.iter().enumerate() {
                let zr = lanes_dot(sh, &self.xt.as_slice()[..nr]);
                for (l, z) in zr.iter().enumerate().filter(|(l, _)| 4 * g + l < nw) {
                    let j = 4 * g + l;
                    self.delta_star[j] =
                        self.compression(self.xv[self.wheel_dofs[j]], *z, fade1, self.wheel_x[j]);
                }
            }
            let solved = ic.solve(
                &self.p.hertz,
                &self.delta_star,
                &next_shapes,
                &mut self.forces,
                t1,
            );
            if let Err(e) = solved {
                self.next_shapes = next_shapes;
                return Err(e);
            }
            {
                let (xr, xvs) = (&mut self.xt.as_mut_slice()[..nr], self.xv.as_mut_slice());
                ic.shift(1.0, &self.forces, &next_shapes, xr, xvs);
            }
            self.next_shapes = std::mem::replace(&mut self.shapes, next_shapes);
            self.shapes_ready = true;
        }
        s.backward
            .velocity(self.xt.as_slice(), self.vt.as_mut_slice());
        Ok(())
    }
}

fn row_scaled(m: &DMatrix<f64>, mass: &DVector<f64>) -> DMatrix<f64> {
    let mut out = m.clone();
    for (i, mi) in mass.iter().enumerate() {
        out.row_mut(i).scale_mut(1.0 / mi);
    }
    out
}
