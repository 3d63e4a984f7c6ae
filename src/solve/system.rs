//! One coupled run: from a validated [`RunSpec`], resolve the step (Δt, and with it the discrete
//! mortar's Δl = vΔt), assemble, solve the static start, check stability, integrate (Zhai's
//! method or the split scheme, see [`super::integrator`]), observe channels and reduce them to
//! metrics. The steps of the integration are methods of the run's workspace (`workspace`), the
//! channels are taps (`taps`), the metrics [`super::metrics::channel_metrics`].

use std::collections::BTreeMap;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::equilibrium::{static_equilibrium_for, StaticSolve, StaticState};
use super::integrator::{SplitStability, StableStep, Zhai};
use super::kinematics::Kinematics;
use super::metrics::channel_metrics;
use super::stability::{stability_limit_with, LinearOperator, StabilityLimit};
use super::taps::Recorder;
use super::track_operator::{TrackForces, TrackScratch};
use super::workspace::Workspace;
use crate::budget::Budget;
use crate::error::{Error, Result};
use crate::model::contact::Hertz;
use crate::model::irregularity::{GermanSpectrum, Profile, SpectralSample};
use crate::model::track::{Matrices, ModalSpring, ModeCounts, TrackModel, DENSE_ASSEMBLY_DOF};
use crate::model::vehicle::VehicleModel;
use crate::numerics::lanczos::RitzStop;
use crate::params::{Integrator, IrregularitySource, Load, RunParams, TrackOperator};
use crate::run_spec::{MortarUnit, RunSpec, TimeStep};

/// A run ready to integrate: the model assembled, the static state solved and the time step
/// resolved and checked against the stability limit.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The validated run (speed, wheel offsets, positions, windows, observation points,
    /// scheme: read from here).
    pub spec: RunSpec,
    /// Time step (s).
    pub dt_s: f64,
    /// Stability analysis of the assembled, linearised system.
    pub stability: StabilityLimit,
    /// Number of steps.
    pub n_steps: usize,
    /// Unit length Δl of the discrete mortar (m), if used.
    pub unit_length_m: Option<f64>,
    /// Vehicle (none for a moving force).
    pub vehicle: Option<VehicleModel>,
    /// Contact law.
    pub hertz: Hertz,
    /// Track.
    pub track: TrackModel,
    /// Irregularity profile.
    pub profile: Profile,
    /// Static state at t = 0.
    pub static_state: StaticState,
    /// The track's internal forces `K u + C u̇`, prepared once for `run.track_operator` and
    /// read only: each run (and the stability analysis) brings its own work space
    /// ([`TrackForces::scratch`]).
    pub forces: TrackForces,
    /// Wall time of the preparation that gave this state (s), as [`RunInfo`] reports it: the
    /// whole [`prepare`], or for a reused one ([`prepare_reusing`]) its profile.
    pub preparation_time_s: f64,
}

/// A recorded time history.
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Name (`car_body_acc`, `slab_acc_at_50m`, …).
    pub name: String,
    /// SI unit.
    pub unit: &'static str,
    /// One value per step.
    pub values: Vec<f64>,
    /// Vehicle channel (metrics over the vehicle window) or point channel (whole run).
    pub vehicle: bool,
}

/// Time histories of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Histories {
    /// Time (s).
    pub time_s: Vec<f64>,
    /// Leading wheel position (m).
    pub front_wheel_m: Vec<f64>,
    /// Channels.
    pub channels: Vec<Channel>,
    /// Steps [first, last] inside the vehicle-channel window.
    pub vehicle_window: (usize, usize),
}

impl Histories {
    /// The channel called `name`.
    pub fn channel(&self, name: &str) -> Option<&Channel> {
        self.channels.iter().find(|c| c.name == name)
    }

    /// Largest |difference| of any channel from the same-named channel of `reference` (over
    /// every step both have), relative to that channel's peak |x| in `reference`.
    pub fn max_relative_difference(&self, reference: &Histories) -> f64 {
        self.channels
            .iter()
            .filter_map(|c| Some((c, reference.channel(&c.name)?)))
            .map(|(ca, cb)| {
                let peak = cb.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let d = ca
                    .values
                    .iter()
                    .zip(&cb.values)
                    .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
                if peak > 0.0 {
                    d / peak
                } else {
                    d
                }
            })
            .fold(0.0, f64::max)
    }

    /// The recording window of a channel.
    pub fn window<'a>(&self, c: &'a Channel) -> &'a [f64] {
        if c.vehicle {
            &c.values[self.vehicle_window.0..=self.vehicle_window.1]
        } else {
            &c.values
        }
    }
}

/// Facts about a run's numerics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunInfo {
    /// Time step used (s).
    pub dt_s: f64,
    /// Largest stable time step (s).
    pub dt_limit_s: f64,
    /// Highest natural angular frequency of the linearised system (rad/s).
    pub omega_max_rad_s: f64,
    /// Steps integrated.
    pub n_steps: usize,
    /// Modal truncation.
    pub modes: ModeCounts,
    /// Discrete-mortar unit length (m).
    pub unit_length_m: Option<f64>,
    /// Degrees of freedom (vehicle + track).
    pub dof: usize,
    /// Steps in which some wheel had lost contact, summed over wheels.
    pub contact_loss_steps: usize,
    /// Wall time of the preparation (s): assembly, track operator, static state and stability
    /// limit (every Δt iteration's, for `dt_s: "auto"`). For a run that reused its worker's
    /// preparation ([`prepare_reusing`]), its profile only.
    pub preparation_time_s: f64,
    /// Wall time of the integration (s): the steps, recording and metrics.
    pub integration_time_s: f64,
}

/// Output of a run.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// Metrics (`{channel}_{max|min|peak|rms|std}`, contact-force factors).
    pub metrics: BTreeMap<String, f64>,
    /// Time histories.
    pub histories: Histories,
    /// Numerics.
    pub info: RunInfo,
}

fn build_profile(spec: &RunSpec) -> Result<Profile> {
    let p = spec.params();
    let irr = &p.irregularity;
    let german = |s: &GermanSpectrum| {
        SpectralSample::german(
            s,
            irr.seed,
            irr.min_wavelength_m,
            irr.max_wavelength_m,
            p.track.length_m,
        )
        .to_profile()
    };
    let profile = match irr.source {
        IrregularitySource::None => Profile::Flat,
        IrregularitySource::GermanLow => german(&GermanSpectrum::LOW),
        IrregularitySource::GermanHigh => german(&GermanSpectrum::HIGH),
        IrregularitySource::Csv => {
            let path = irr.csv_path.as_deref().unwrap_or_default();
            Profile::from_csv(std::path::Path::new(path))?
        }
    };
    let (lo, hi) = profile.coverage();
    let (need_lo, need_hi) = (p.run.start_rear_wheel_m, p.run.end_front_wheel_m);
    if lo > need_lo || hi < need_hi {
        return Err(Error::invalid(
            "irregularity.csv_path",
            irr.csv_path.clone().unwrap_or_default(),
            format!(
                "the profile covers [{lo}, {hi}] m but the wheels run over [{need_lo}, {need_hi}] m"
            ),
        ));
    }
    Ok(profile)
}

/// The wheel load, as a multiple of the static one, at which the stability analysis takes the
/// linearised Hertz stiffness `dP/dδ ∝ P^{1/3}`: the contact stiffens as the dynamic load
/// grows, so the static load would overstate the stable step (a run at 2.15e-4 s against a
/// limit of 2.16e-4 s computed at the static load diverged). Twice the static load covers
/// dynamic factors up to 2 (the contact's frequency rises by 2^{1/6} = 1.12).
pub const CONTACT_LOAD_MARGIN: f64 = 2.0;

/// The coupled vehicle–track system linearised about the static state, in the symmetric form
/// used for the stability analysis: the half track is weighted by the number of rails per
/// wheelset so that the contact coupling is symmetric.
struct Linearised<'a> {
    vehicle: Option<&'a VehicleModel>,
    track: TrackProducts<'a>,
    /// The track's diagonal stiffness and damping ([`TrackModel::modal_diagonal`]) to leave
    /// out: the split scheme propagates it in closed form, so only the rest limits its step.
    exclude_diagonal: Option<&'a (Vec<f64>, Vec<f64>)>,
    /// The slab joints' springs to leave out of the stiffness, negated and weighted (added,
    /// they take the joints off): the split scheme solves them implicitly (see
    /// `implicit_joints`, which derives why the limit is then the one of the rest). Empty for
    /// Zhai's method and for free slabs.
    exclude_joints: Vec<ModalSpring>,
    /// (wheel dof, rail mode values at the wheel, contact stiffness N/m).
    contacts: Vec<(usize, Vec<f64>, f64)>,
    mass: Vec<f64>,
    weight: f64,
}

/// What the split scheme takes out of the explicit coupling: the track's diagonal stiffness
/// and damping ([`TrackModel::modal_diagonal`]), propagated in closed form, and the slab
/// joints' springs, solved implicitly (`implicit_joints`).
struct SplitImplicit<'a> {
    diagonal: &'a (Vec<f64>, Vec<f64>),
    joints: &'a [ModalSpring],
}

/// How the stability analysis multiplies by the track's K and C.
enum TrackProducts<'a> {
    /// The assembled matrices with their zero blocks marked.
    Matrices([super::stability::ProfiledMatrix<'a>; 2]),
    /// The structured operator the run integrates with (`K x` as `K x + C 0`, `C x` as
    /// `K 0 + C x`): several times cheaper than the dense products, and it is the operator
    /// whose stability matters.
    Operator(&'a TrackForces),
}

/// The work space of [`Linearised`]'s products: zeros (the other input of the operator's
/// `K u + C v`), its product and its own scratch (`None` for the matrices, which need none).
struct LinearisedScratch {
    zeros: Vec<f64>,
    out: Vec<f64>,
    track: Option<TrackScratch>,
}

impl TrackProducts<'_> {
    /// `y += w K x` (`damping`: `y += w C x`).
    fn mul_add(
        &self,
        damping: bool,
        w: f64,
        x: &[f64],
        y: &mut [f64],
        scratch: &mut LinearisedScratch,
    ) {
        match self {
            TrackProducts::Matrices(m) => m[usize::from(damping)].mul_add(w, x, y),
            TrackProducts::Operator(op) => {
                let LinearisedScratch { zeros, out, track } = scratch;
                let track = track
                    .as_mut()
                    .expect("the operator's scratch (`Linearised::scratch`)");
                let (u, v) = if damping {
                    (&zeros[..], x)
                } else {
                    (x, &zeros[..])
                };
                op.apply(u, v, out, track);
                for (yi, o) in y.iter_mut().zip(out.iter()) {
                    *yi += w * o;
                }
            }
        }
    }
}

impl<'a> Linearised<'a> {
    /// The system linearised about `st`; `split_implicit`: what the split scheme takes out of
    /// the explicit coupling, left out of the products; `None` for Zhai's method.
    fn new(
        vehicle: Option<&'a VehicleModel>,
        hertz: &Hertz,
        track: &'a TrackModel,
        forces: &'a TrackForces,
        wheel_x: &[f64],
        st: &StaticState,
        split_implicit: Option<SplitImplicit<'a>>,
    ) -> Self {
        let exclude_diagonal = split_implicit.as_ref().map(|s| s.diagonal);
        let exclude_joints = split_implicit.as_ref().map_or(&[][..], |s| s.joints);
        let weight = vehicle.map_or(1.0, |v| v.rails_per_wheelset);
        let mut mass: Vec<f64> = vehicle.map_or(Vec::new(), |v| v.mass.iter().copied().collect());
        mass.extend(track.mass.iter().map(|m| weight * m));
        let contacts = match vehicle {
            None => Vec::new(),
            Some(v) => v
                .wheels
                .iter()
                .zip(wheel_x)
                .zip(&st.contact_forces)
                .map(|((w, &x), &p)| {
                    (
                        w.dof,
                        track.rail.eval(x),
                        hertz.stiffness(hertz.compression(CONTACT_LOAD_MARGIN * p)),
                    )
                })
                .collect(),
        };
        let track_products = match forces {
            TrackForces::Structured(_) => TrackProducts::Operator(forces),
            _ => TrackProducts::Matrices([
                super::stability::ProfiledMatrix::new(&track.stiffness),
                super::stability::ProfiledMatrix::new(&track.damping),
            ]),
        };
        Linearised {
            vehicle,
            track: track_products,
            exclude_diagonal,
            exclude_joints: exclude_joints
                .iter()
                .map(|s| ModalSpring {
                    k: -weight * s.k,
                    ..s.clone()
                })
                .collect(),
            contacts,
            mass,
            weight,
        }
    }

    fn nv(&self) -> usize {
        self.vehicle.map_or(0, |v| v.dof())
    }

    fn mul(
        &self,
        mv: Option<&DMatrix<f64>>,
        damping: bool,
        x: &[f64],
        y: &mut [f64],
        scratch: &mut LinearisedScratch,
    ) {
        let nv = self.nv();
        y[nv..].fill(0.0);
        self.track
            .mul_add(damping, self.weight, &x[nv..], &mut y[nv..], scratch);
        if let Some((k, c)) = self.exclude_diagonal {
            let d = if damping { c } else { k };
            for ((yi, xi), di) in y[nv..].iter_mut().zip(&x[nv..]).zip(d) {
                *yi -= self.weight * di * xi;
            }
        }
        if !damping {
            // The joints carry no damping.
            for minus in &self.exclude_joints {
                minus.apply(&x[nv..], &x[nv..], &mut y[nv..]);
            }
        }
        if let Some(mv) = mv {
            let xv = DVector::from_column_slice(&x[..nv]);
            y[..nv].copy_from_slice((mv * xv).as_slice());
        }
        if !damping {
            for (dof, shape, kh) in &self.contacts {
                let rel = x[*dof] - shape.iter().zip(&x[nv..]).map(|(a, b)| a * b).sum::<f64>();
                let f = self.weight * kh * rel;
                y[*dof] += f;
                for (yi, s) in y[nv..].iter_mut().zip(shape) {
                    *yi -= f * s;
                }
            }
        }
    }
}

impl LinearOperator for Linearised<'_> {
    type Scratch = LinearisedScratch;
    fn scratch(&self) -> LinearisedScratch {
        let nt = self.mass.len() - self.nv();
        LinearisedScratch {
            zeros: vec![0.0; nt],
            out: vec![0.0; nt],
            track: match self.track {
                TrackProducts::Operator(op) => Some(op.scratch()),
                TrackProducts::Matrices(_) => None,
            },
        }
    }
    fn dim(&self) -> usize {
        self.mass.len()
    }
    fn mass(&self) -> &[f64] {
        &self.mass
    }
    fn stiffness_mul(&self, x: &[f64], y: &mut [f64], scratch: &mut LinearisedScratch) {
        self.mul(self.vehicle.map(|v| &v.stiffness), false, x, y, scratch)
    }
    fn damping_mul(&self, x: &[f64], y: &mut [f64], scratch: &mut LinearisedScratch) {
        self.mul(self.vehicle.map(|v| &v.damping), true, x, y, scratch)
    }
}

struct Assembly {
    track: TrackModel,
    forces: TrackForces,
    static_state: StaticState,
    stability: StabilityLimit,
}

fn assemble(
    spec: &RunSpec,
    modes: ModeCounts,
    unit_length: f64,
    vehicle: Option<&VehicleModel>,
    hertz: &Hertz,
    wheel_x: &[f64],
    forces: &[f64],
) -> Result<Assembly> {
    let matrices = match spec.track_operator() {
        TrackOperator::Structured => Matrices::Structured,
        TrackOperator::Dense | TrackOperator::Direct => Matrices::Dense,
    };
    let track = TrackModel::assemble_as(&spec.params().track, modes, unit_length, matrices)?;
    let track_forces = TrackForces::new(spec.track_operator(), &track)?;
    let static_state = static_equilibrium_for(
        vehicle,
        hertz,
        &track,
        &track_forces,
        wheel_x,
        forces,
        StaticSolve::Auto,
    )?;
    let split = spec.integrator() == Integrator::Split;
    let diagonal = split.then(|| track.modal_diagonal());
    let implicit_joints = track.joint_springs();
    let lin = Linearised::new(
        vehicle,
        hertz,
        &track,
        &track_forces,
        wheel_x,
        &static_state,
        diagonal.as_ref().map(|diagonal| SplitImplicit {
            diagonal,
            joints: &implicit_joints,
        }),
    );
    // The split scheme's diagonal frequency of each coordinate of `lin` (vehicle first: none).
    let split_stability = diagonal.as_ref().map(|(k, _)| {
        let nv = vehicle.map_or(0, |v| v.dof());
        let track_omega = k.iter().zip(track.mass.iter()).map(|(k, m)| (k / m).sqrt());
        SplitStability::new(std::iter::repeat_n(0.0, nv).chain(track_omega).collect())
    });
    let scheme: &dyn StableStep = match &split_stability {
        Some(s) => s,
        None => &Zhai::default(),
    };
    // The Lanczos stop rule follows the track's size, not the coupled system's (which adds the
    // vehicle): every track at or below the dense size keeps the residual rule and its bits.
    let stop = if track.dof() > DENSE_ASSEMBLY_DOF {
        RitzStop::Value
    } else {
        RitzStop::Residual
    };
    let stability = stability_limit_with(&lin, scheme, stop);
    drop(lin);
    Ok(Assembly {
        track,
        forces: track_forces,
        static_state,
        stability,
    })
}

/// Resolves Δt (and the discrete mortar's Δl) for `spec`, assembles the model, solves the static
/// start and refuses a time step above the stability limit.
pub fn prepare(spec: &RunSpec) -> Result<Prepared> {
    prepare_within(spec, &Budget::HARD)
}

/// [`prepare`] for a run that must fit in `budget`: a run with `"dt_s": "auto"` is checked
/// against it again before its track is assembled at the stable step (its plan-time estimate
/// could only bound the step from above).
pub fn prepare_within(spec: &RunSpec, budget: &Budget) -> Result<Prepared> {
    let clock = Instant::now();
    let p = spec.params();
    let speed = spec.speed_m_s();
    // Cheap checks of input files come before the assembly.
    let profile = build_profile(spec)?;
    let modes = spec.modes();
    let (vehicle, forces) = match p.load {
        Load::Vehicle => (
            Some(VehicleModel::assemble(&p.vehicle, spec.gravity_m_s2())),
            Vec::new(),
        ),
        Load::MovingForce { force_n } => (None, vec![force_n]),
    };
    let hertz = Hertz::for_wheel_radius(p.vehicle.wheel_radius_m);
    let front_start = spec.front_start_m();
    let wheel_x: Vec<f64> = spec
        .wheel_offsets_m()
        .iter()
        .map(|a| front_start - a)
        .collect();
    let unit = spec.mortar_unit();
    let build = |dt: f64| {
        let dl = unit.length_m(speed, dt);
        if let Some(dl) = dl.filter(|&dl| dl > p.track.slab.length_m) {
            return Err(Error::invalid(
                "track.mortar.unit_length_m",
                dl,
                "the mortar unit v·dt is longer than a slab; give a fixed unit_length_m",
            ));
        }
        // Without units the assembly ignores the length.
        let dl = dl.unwrap_or(speed * dt);
        assemble(spec, modes, dl, vehicle.as_ref(), &hertz, &wheel_x, &forces)
    };
    let unstable = |dt: f64, asm: &Assembly| Error::UnstableTimeStep {
        dt_s: dt,
        dt_max_s: asm.stability.dt_max_s,
        omega_max: asm.stability.omega_max,
        scheme: scheme_name(spec.integrator()),
        load_margin: CONTACT_LOAD_MARGIN,
    };
    let (dt, asm) = match spec.time_step() {
        TimeStep::Fixed(dt) => {
            let asm = build(dt)?;
            if dt > asm.stability.dt_max_s {
                return Err(unstable(dt, &asm));
            }
            (dt, asm)
        }
        TimeStep::Auto { safety } => {
            // Only the discrete mortar's unit Δl = vΔt ties the assembly to the step: then
            // iterate until Δt and Δl agree (the limit hardly depends on Δl). Otherwise nothing
            // assembled depends on Δt, and the first assembly's limit is the run's.
            let follows_step = unit == MortarUnit::FollowsStep;
            let mut dt = 1e-4;
            let mut asm = build(dt)?;
            for _ in 0..4 {
                let next = safety * asm.stability.dt_max_s;
                if follows_step || next != dt {
                    crate::budget::check_resolved(spec, next, budget)?;
                    dt = next;
                    if follows_step {
                        asm = build(dt)?;
                    }
                }
                if dt <= asm.stability.dt_max_s {
                    break;
                }
            }
            if dt > asm.stability.dt_max_s {
                return Err(unstable(dt, &asm));
            }
            (dt, asm)
        }
    };
    let n_steps = ((spec.front_end_m() - front_start) / (speed * dt)).ceil() as usize;
    if n_steps > 50_000_000 {
        return Err(Error::invalid(
            "run.dt_s",
            dt,
            format!("the run would take {n_steps} steps; shorten it or raise the time step"),
        ));
    }
    Ok(Prepared {
        spec: spec.clone(),
        dt_s: dt,
        stability: asm.stability,
        n_steps,
        unit_length_m: unit.length_m(speed, dt),
        vehicle,
        hertz,
        track: asm.track,
        profile,
        static_state: asm.static_state,
        forces: asm.forces,
        preparation_time_s: clock.elapsed().as_secs_f64(),
    })
}

/// How a refusal names the scheme whose stability limit was exceeded.
fn scheme_name(i: Integrator) -> &'static str {
    match i {
        Integrator::Zhai => "Zhai's explicit scheme",
        Integrator::Split => {
            "the split scheme (its couplings: fasteners, mortar, slabs, suspension, contacts)"
        }
    }
}

/// The parameters a preparation depends on: the spec's parameters with the irregularity
/// section set to its default. The track, the static state and the stability limit do not
/// depend on the irregularity (the static state is solved on the smooth rail; the profile is
/// read only while the run integrates), so runs with equal keys share one preparation apart
/// from the profile: see [`prepare_reusing`].
pub fn preparation_key(spec: &RunSpec) -> RunParams {
    RunParams {
        irregularity: Default::default(),
        ..spec.params().clone()
    }
}

/// [`prepare`], reusing the preparation in `slot` when its spec differs from `spec` only in the
/// irregularity (same [`preparation_key`]): then only the profile is built anew, in place, and
/// the run gives the same bits as after a fresh [`prepare`]. Otherwise `slot` gets a fresh
/// preparation (or `None` if it is refused). A campaign's worker keeps its last preparation
/// here: a sweep over irregularity seeds then assembles its track once.
pub fn prepare_reusing<'a>(
    slot: &'a mut Option<Prepared>,
    spec: &RunSpec,
    budget: &Budget,
) -> Result<&'a Prepared> {
    let reusable = slot
        .as_ref()
        .is_some_and(|last| preparation_key(&last.spec) == preparation_key(spec));
    if !reusable {
        *slot = None;
        return Ok(slot.insert(prepare_within(spec, budget)?));
    }
    let clock = Instant::now();
    let profile = build_profile(spec)?;
    let last = slot.as_mut().expect("checked above");
    last.spec = spec.clone();
    last.profile = profile;
    last.preparation_time_s = clock.elapsed().as_secs_f64();
    Ok(last)
}

/// The steps [first, last] of a run of `steps` steps at which the leading wheel (`front`) is in
/// `[w0, w1]` (m), up to rounding, clamped to the run (one step at least).
fn step_window(front: Kinematics, [w0, w1]: [f64; 2], steps: usize) -> (usize, usize) {
    let i0 = (front.first_sample_at_or_after(w0).max(0) as usize).min(steps - 1);
    let i1 = (front.last_sample_at_or_before(w1).max(0) as usize)
        .min(steps - 1)
        .max(i0);
    (i0, i1)
}

/// What a run records besides the standard channels of docs/model.md §10.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Observe {
    /// Also record the acceleration of every car body, bogie and wheelset of the train and the
    /// contact force of every wheel: `car_body{c}_acc`, `bogie{i}_acc`, `wheelset{j}_acc` (m/s²)
    /// and `contact_force{j}` (N), numbered from 1, front to rear (bogies over the whole train).
    /// Default off; the standard channels are the same either way.
    pub every_body: bool,
}

impl Prepared {
    /// The leading wheel's motion: at step n (t = n Δt) it is at `front_start_m + v t`.
    pub fn kinematics(&self) -> Kinematics {
        Kinematics {
            start_m: self.spec.front_start_m(),
            speed_m_s: self.spec.speed_m_s(),
            dt_s: self.dt_s,
        }
    }

    /// Integrates the run from the static state and returns histories and metrics.
    pub fn run(&self) -> Result<RunOutput> {
        self.run_observing(Observe::default())
    }

    /// [`Prepared::run`] with extra channels as `observe` asks.
    pub fn run_observing(&self, observe: Observe) -> Result<RunOutput> {
        crate::numerics::kernels::wide(
            #[inline(always)]
            || self.run_body(observe),
        )
    }

    #[inline(always)]
    fn run_body(&self, observe: Observe) -> Result<RunOutput> {
        let clock = Instant::now();
        let steps = self.n_steps + 1;
        let veh = self.vehicle.as_ref();
        let mut recorder = Recorder::new(
            veh,
            &self.track,
            self.spec.observation_points(),
            observe,
            steps,
        );
        let mut time_s = Vec::with_capacity(steps);
        let mut front_m = Vec::with_capacity(steps);
        let mut ws = Workspace::new(self);
        for n in 0..steps {
            let (t, front) = ws.contact_forces(n)?;
            ws.track_accelerations();
            ws.vehicle_accelerations();
            time_s.push(t);
            front_m.push(front);
            recorder.record(&ws.step_state());
            if n % 64 == 0 {
                ws.check_finite(t)?;
            }
            if n + 1 == steps {
                break;
            }
            ws.advance(n)?;
        }
        let channels = recorder.finish(ws.acc_from_positions(), self.dt_s);
        let histories = Histories {
            time_s,
            front_wheel_m: front_m,
            channels,
            vehicle_window: step_window(self.kinematics(), self.spec.window_front_wheel_m(), steps),
        };
        let nominal_wheel_load = veh.map_or(f64::NAN, |v| v.nominal_wheel_load());
        let mut metrics = channel_metrics(&histories, nominal_wheel_load);
        metrics.insert("contact_loss_steps".into(), ws.contact_loss_steps as f64);
        ws.voids.record(&mut metrics);
        let info = RunInfo {
            dt_s: self.dt_s,
            dt_limit_s: self.stability.dt_max_s,
            omega_max_rad_s: self.stability.omega_max,
            n_steps: self.n_steps,
            modes: self.spec.modes(),
            unit_length_m: self.unit_length_m,
            dof: veh.map_or(0, |v| v.dof()) + self.track.dof(),
            contact_loss_steps: ws.contact_loss_steps,
            preparation_time_s: self.preparation_time_s,
            integration_time_s: clock.elapsed().as_secs_f64(),
        };
        Ok(RunOutput {
            metrics,
            histories,
            info,
        })
    }
}
