//! One coupled run: resolve settings (modes, Δt, Δl), assemble, solve the static start, check
//! stability, integrate (Zhai's method or the split scheme, see [`super::integrator`]), observe
//! channels and reduce them to metrics. The steps of the integration are methods of the run's
//! workspace (`workspace`), the channels are taps (`taps`), the metrics
//! [`super::metrics::channel_metrics`].

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::equilibrium::{static_equilibrium_for, StaticSolve, StaticState};
use super::integrator::{SplitStability, StableStep, Zhai};
use super::kinematics::Kinematics;
use super::metrics::channel_metrics;
use super::stability::{stability_limit, LinearOperator, StabilityLimit};
use super::taps::Recorder;
use super::track_operator::{TrackForces, TrackScratch};
use super::workspace::Workspace;
use crate::budget::Budget;
use crate::error::{Error, Result};
use crate::model::beam::SineModes;
use crate::model::contact::Hertz;
use crate::model::irregularity::{GermanSpectrum, Profile, SpectralSample};
use crate::model::slab::FreeFreeModes;
use crate::model::track::{Matrices, ModeCounts, TrackModel};
use crate::model::vehicle::VehicleModel;
use crate::params::{
    Auto, Base, Integrator, IrregularitySource, Load, MortarModel, RunParams, TrackOperator,
};

/// A run ready to integrate: every setting resolved, the model assembled, the static state
/// solved and the time step checked against the stability limit.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// The parameters as given.
    pub params: RunParams,
    /// Speed (m/s).
    pub speed_m_s: f64,
    /// Time step (s).
    pub dt_s: f64,
    /// Stability analysis of the assembled, linearised system.
    pub stability: StabilityLimit,
    /// Number of steps.
    pub n_steps: usize,
    /// Unit length Δl of the discrete mortar (m), if used.
    pub unit_length_m: Option<f64>,
    /// Modal truncation.
    pub modes: ModeCounts,
    /// Vehicle (none for a moving force).
    pub vehicle: Option<VehicleModel>,
    /// Contact law.
    pub hertz: Hertz,
    /// Track.
    pub track: TrackModel,
    /// Irregularity profile.
    pub profile: Profile,
    /// Offset of each wheel behind the leading one (m).
    pub wheel_offsets_m: Vec<f64>,
    /// Leading wheel position at t = 0 (m).
    pub front_start_m: f64,
    /// Observation points: (label used in channel names, position in m).
    pub observation_points: Vec<(String, f64)>,
    /// Time integration scheme.
    pub integrator: Integrator,
    /// Duration of the irregularity's fade-in from t = 0 (s).
    pub fade_in_s: f64,
    /// Leading-wheel positions [start, end] over which the vehicle channels are reduced to
    /// metrics (m).
    pub window_front_wheel_m: [f64; 2],
    /// Static state at t = 0.
    pub static_state: StaticState,
    /// The track's internal forces `K u + C u̇`, prepared once for `run.track_operator` and
    /// read only: each run (and the stability analysis) brings its own work space
    /// ([`TrackForces::scratch`]).
    pub forces: TrackForces,
    /// Wall time of the preparation that gave this state (s), as [`RunInfo`] reports it: the
    /// whole [`prepare`], or for a reused one ([`prepare_reusing`]) its check and profile.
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
    /// preparation ([`prepare_reusing`]), the check of its parameters and its profile only.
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

fn resolve_modes(p: &RunParams) -> ModeCounts {
    let t = &p.track;
    let wc = 2.0 * PI * p.run.modes.auto_cutoff_hz;
    let rail = match p.run.modes.rail {
        Auto::Value(n) => n,
        Auto::Auto => SineModes::new(
            t.length_m,
            t.rail.mass_per_m_kg,
            t.rail.youngs_modulus_pa * t.rail.second_moment_m4,
            0,
        )
        .count_below(0.0, wc),
    };
    let slab = match p.run.modes.slab {
        Auto::Value(n) => n,
        Auto::Auto => {
            let probe = FreeFreeModes::new(
                t.slab.length_m,
                t.slab.mass_kg,
                t.slab.flexural_rigidity_n_m2,
                60,
            );
            (0..60)
                .take_while(|&n| probe.omega2(n).sqrt() <= wc)
                .count()
                .max(2)
        }
    };
    let support = match p.run.modes.support {
        Auto::Value(n) => n,
        Auto::Auto => SineModes::new(
            t.length_m,
            t.support.mass_per_m_kg,
            t.support.flexural_rigidity_n_m2,
            0,
        )
        .count_below(
            t.support.subgrade_stiffness_n_per_m2 / t.support.mass_per_m_kg,
            wc,
        ),
    };
    ModeCounts {
        rail,
        slab,
        support,
    }
}

fn build_profile(p: &RunParams) -> Result<Profile> {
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
    /// (wheel dof, rail mode values at the wheel, contact stiffness N/m).
    contacts: Vec<(usize, Vec<f64>, f64)>,
    mass: Vec<f64>,
    weight: f64,
}

/// How the stability analysis multiplies by the track's K and C.
enum TrackProducts<'a> {
    /// The assembled matrices with their zero blocks marked.
    Matrices([super::stability::ProfiledMatrix<'a>; 2]),
    /// The structured operator the run integrates with (`K x` as `K x + C 0`, `C x` as
    /// `K 0 + C x`), with its work space (zeros, the product, the operator's scratch; in a
    /// cell: [`LinearOperator`]'s products take `&self`): several times cheaper than the dense
    /// products, and it is the operator whose stability matters.
    Operator(&'a TrackForces, RefCell<(Vec<f64>, Vec<f64>, TrackScratch)>),
}

impl TrackProducts<'_> {
    /// `y += w K x` (`damping`: `y += w C x`).
    fn mul_add(&self, damping: bool, w: f64, x: &[f64], y: &mut [f64]) {
        match self {
            TrackProducts::Matrices(m) => m[usize::from(damping)].mul_add(w, x, y),
            TrackProducts::Operator(op, cell) => {
                let (zeros, out, scratch) = &mut *cell.borrow_mut();
                let (u, v) = if damping {
                    (&zeros[..], x)
                } else {
                    (x, &zeros[..])
                };
                op.apply(u, v, out, scratch);
                for (yi, o) in y.iter_mut().zip(out.iter()) {
                    *yi += w * o;
                }
            }
        }
    }
}

impl<'a> Linearised<'a> {
    fn new(
        vehicle: Option<&'a VehicleModel>,
        hertz: &Hertz,
        track: &'a TrackModel,
        forces: &'a TrackForces,
        wheel_x: &[f64],
        st: &StaticState,
        exclude_diagonal: Option<&'a (Vec<f64>, Vec<f64>)>,
    ) -> Self {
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
        let nt = track.dof();
        let track_products = match forces {
            TrackForces::Structured(_) => TrackProducts::Operator(
                forces,
                RefCell::new((vec![0.0; nt], vec![0.0; nt], forces.scratch())),
            ),
            _ => TrackProducts::Matrices([
                super::stability::ProfiledMatrix::new(&track.stiffness),
                super::stability::ProfiledMatrix::new(&track.damping),
            ]),
        };
        Linearised {
            vehicle,
            track: track_products,
            exclude_diagonal,
            contacts,
            mass,
            weight,
        }
    }

    fn nv(&self) -> usize {
        self.vehicle.map_or(0, |v| v.dof())
    }

    fn mul(&self, mv: Option<&DMatrix<f64>>, damping: bool, x: &[f64], y: &mut [f64]) {
        let nv = self.nv();
        y[nv..].fill(0.0);
        self.track
            .mul_add(damping, self.weight, &x[nv..], &mut y[nv..]);
        if let Some((k, c)) = self.exclude_diagonal {
            let d = if damping { c } else { k };
            for ((yi, xi), di) in y[nv..].iter_mut().zip(&x[nv..]).zip(d) {
                *yi -= self.weight * di * xi;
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
    fn dim(&self) -> usize {
        self.mass.len()
    }
    fn mass(&self) -> &[f64] {
        &self.mass
    }
    fn stiffness_mul(&self, x: &[f64], y: &mut [f64]) {
        self.mul(self.vehicle.map(|v| &v.stiffness), false, x, y)
    }
    fn damping_mul(&self, x: &[f64], y: &mut [f64]) {
        self.mul(self.vehicle.map(|v| &v.damping), true, x, y)
    }
}

struct Assembly {
    track: TrackModel,
    forces: TrackForces,
    static_state: StaticState,
    stability: StabilityLimit,
}

fn assemble(
    p: &RunParams,
    modes: ModeCounts,
    unit_length: f64,
    vehicle: Option<&VehicleModel>,
    hertz: &Hertz,
    wheel_x: &[f64],
    forces: &[f64],
) -> Result<Assembly> {
    let matrices = match p.run.track_operator {
        TrackOperator::Structured => Matrices::Structured,
        TrackOperator::Dense | TrackOperator::Direct => Matrices::Dense,
    };
    let track = TrackModel::assemble_as(&p.track, modes, unit_length, matrices)?;
    let track_forces = TrackForces::new(p.run.track_operator, &track)?;
    let static_state = static_equilibrium_for(
        vehicle,
        hertz,
        &track,
        &track_forces,
        wheel_x,
        forces,
        StaticSolve::Auto,
    )?;
    let split = p.run.integrator == Integrator::Split;
    let diagonal = split.then(|| track.modal_diagonal());
    let lin = Linearised::new(
        vehicle,
        hertz,
        &track,
        &track_forces,
        wheel_x,
        &static_state,
        diagonal.as_ref(),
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
    let stability = stability_limit(&lin, scheme);
    drop(lin);
    Ok(Assembly {
        track,
        forces: track_forces,
        static_state,
        stability,
    })
}

/// Validates the parameters, resolves modes, Δt and Δl, assembles the model, solves the static
/// start and refuses a time step above the stability limit.
pub fn prepare(params: &RunParams) -> Result<Prepared> {
    prepare_within(params, &Budget::HARD)
}

/// [`prepare`] for a run that must fit in `budget`: a run with `"dt_s": "auto"` is checked
/// against it again before its track is assembled at the stable step (its plan-time estimate
/// could only bound the step from above).
pub fn prepare_within(params: &RunParams, budget: &Budget) -> Result<Prepared> {
    let clock = Instant::now();
    params.validate()?;
    let p = params;
    let speed = p.run.speed_m_s();
    // Cheap checks of input files come before the assembly.
    let profile = build_profile(p)?;
    let modes = resolve_modes(p);
    let (vehicle, wheel_offsets, forces) = match p.load {
        Load::Vehicle => {
            let v = VehicleModel::assemble(&p.vehicle, p.run.gravity_m_s2);
            let offsets: Vec<f64> = v.wheels.iter().map(|w| w.offset_m).collect();
            (Some(v), offsets, Vec::new())
        }
        Load::MovingForce { force_n } => (None, vec![0.0], vec![force_n]),
    };
    let hertz = Hertz::for_wheel_radius(p.vehicle.wheel_radius_m);
    let front_start = p.run.start_rear_wheel_m + p.wheel_span_m();
    let wheel_x: Vec<f64> = wheel_offsets.iter().map(|a| front_start - a).collect();
    let discrete = p.track.mortar.model == MortarModel::Discrete;
    let unit_for = |dt: f64| match p.track.mortar.unit_length_m {
        Auto::Value(dl) => dl,
        Auto::Auto => speed * dt,
    };
    let check_unit = |dl: f64| -> Result<()> {
        if discrete && dl > p.track.slab.length_m {
            return Err(Error::invalid(
                "track.mortar.unit_length_m",
                dl,
                "the mortar unit v·dt is longer than a slab; give a fixed unit_length_m",
            ));
        }
        Ok(())
    };
    let build = |dt: f64| {
        let dl = unit_for(dt);
        check_unit(dl)?;
        assemble(p, modes, dl, vehicle.as_ref(), &hertz, &wheel_x, &forces)
    };
    let (dt, asm) = match p.run.dt_s {
        Auto::Value(dt) => {
            let asm = build(dt)?;
            if dt > asm.stability.dt_max_s {
                return Err(Error::UnstableTimeStep {
                    dt_s: dt,
                    dt_max_s: asm.stability.dt_max_s,
                    omega_max: asm.stability.omega_max,
                    scheme: scheme_name(p.run.integrator),
                    load_margin: CONTACT_LOAD_MARGIN,
                });
            }
            (dt, asm)
        }
        Auto::Auto => {
            // Only the discrete mortar's unit Δl = vΔt ties the assembly to the step: then
            // iterate until Δt and Δl agree (the limit hardly depends on Δl). Otherwise nothing
            // assembled depends on Δt, and the first assembly's limit is the run's.
            let follows_step = p.track.mortar.unit_follows_step();
            let mut dt = 1e-4;
            let mut asm = build(dt)?;
            for _ in 0..4 {
                let next = p.run.dt_safety * asm.stability.dt_max_s;
                if follows_step || next != dt {
                    crate::budget::check_resolved(p, next, budget)?;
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
                return Err(Error::UnstableTimeStep {
                    dt_s: dt,
                    dt_max_s: asm.stability.dt_max_s,
                    omega_max: asm.stability.omega_max,
                    scheme: scheme_name(p.run.integrator),
                    load_margin: CONTACT_LOAD_MARGIN,
                });
            }
            (dt, asm)
        }
    };
    let n_steps = ((p.run.end_front_wheel_m - front_start) / (speed * dt)).ceil() as usize;
    if n_steps > 50_000_000 {
        return Err(Error::invalid(
            "run.dt_s",
            dt,
            format!("the run would take {n_steps} steps; shorten it or raise the time step"),
        ));
    }
    Ok(Prepared {
        params: p.clone(),
        speed_m_s: speed,
        dt_s: dt,
        stability: asm.stability,
        n_steps,
        unit_length_m: discrete.then(|| unit_for(dt)),
        modes,
        vehicle,
        hertz,
        track: asm.track,
        profile,
        wheel_offsets_m: wheel_offsets,
        front_start_m: front_start,
        observation_points: p.observation_points(),
        integrator: p.run.integrator,
        fade_in_s: p.run.fade_in_s,
        window_front_wheel_m: p.run.window_front_wheel_m,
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

/// The parameters a preparation depends on: `params` with the irregularity section set to its
/// default. The track, the static state and the stability limit do not depend on the
/// irregularity (the static state is solved on the smooth rail; the profile is read only while
/// the run integrates), so runs with equal keys share one preparation apart from the profile:
/// see [`prepare_reusing`].
pub fn preparation_key(params: &RunParams) -> RunParams {
    RunParams {
        irregularity: Default::default(),
        ..params.clone()
    }
}

/// [`prepare`], reusing the preparation in `slot` when its parameters differ from `params` only
/// in the irregularity (same [`preparation_key`]): then only the parameters are checked and the
/// profile is built anew, in place, and the run gives the same bits as after a fresh
/// [`prepare`]. Otherwise `slot` gets a fresh preparation (or `None` if it is refused). A
/// campaign's worker keeps its last preparation here: a sweep over irregularity seeds then
/// assembles its track once.
pub fn prepare_reusing<'a>(
    slot: &'a mut Option<Prepared>,
    params: &RunParams,
    budget: &Budget,
) -> Result<&'a Prepared> {
    let reusable = slot
        .as_ref()
        .is_some_and(|last| preparation_key(&last.params) == preparation_key(params));
    if !reusable {
        *slot = None;
        return Ok(slot.insert(prepare_within(params, budget)?));
    }
    let clock = Instant::now();
    params.validate()?;
    let profile = build_profile(params)?;
    let last = slot.as_mut().expect("checked above");
    last.params = params.clone();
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
            start_m: self.front_start_m,
            speed_m_s: self.speed_m_s,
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
        let mut recorder =
            Recorder::new(veh, &self.track, &self.observation_points, observe, steps);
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
            vehicle_window: step_window(self.kinematics(), self.window_front_wheel_m, steps),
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
            modes: self.modes,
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

/// Whether a run has a support layer (for callers that label channels).
pub fn has_support_layer(p: &RunParams) -> bool {
    p.track.mortar.model != MortarModel::Traditional && p.track.support.base != Base::Rigid
}
