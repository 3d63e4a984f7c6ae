//! The one validated boundary between what a user wrote and what the engine runs.
//!
//! A [`RunParams`] is the run file as written (a preset, overrides, defaults); nothing in it is
//! checked. [`RunSpec::resolve`] (also [`RunParams::resolve`]) is the only place that checks it
//! (every field's physical range and the model's limits, with the field's path in the run
//! file, and the run budget [`Budget::HARD`]) and resolves what the engine needs from it, in SI
//! units: the speed (m/s), the time-step rule, the mode counts, the mortar unit rule, the wheel
//! offsets, the leading wheel's start and end, the metrics window, the observation points,
//! the integrator and the track operator. The preparation ([`crate::solve::prepare`]), the
//! budget ([`crate::budget`]), the planner and the executor take a `RunSpec` and read these
//! values instead of deriving them again. A spec cannot be edited: its fields are private and
//! read through methods, so every spec in the engine is one that passed the checks.
//!
//! The spec keeps the parameters it was resolved from ([`RunSpec::params`], read only): the
//! physics sections (vehicle, track, irregularity) are read from there, and they are what every
//! output records ([`RunSpec::canonical_json`], what a run id hashes).

use std::f64::consts::PI;

use serde_json::Value;

use crate::budget::Budget;
use crate::error::{Error, Result};
use crate::model::beam::SineModes;
use crate::model::slab::FreeFreeModes;
use crate::model::track::ModeCounts;
use crate::params::{
    position_label, Auto, Integrator, IrregularitySource, Load, MortarModel, RailBeam, RunControl,
    RunParams, Track, TrackOperator, MAX_MAGNITUDE, MAX_SPEED_KMH, MODES_MAX,
};

/// How a run's time step Δt is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    /// This step (s), checked against the stability limit of the assembled system.
    Fixed(f64),
    /// `safety` × the stability limit of the assembled system (`safety` in (0, 1]).
    Auto {
        /// Fraction of the limit.
        safety: f64,
    },
}

/// The unit length Δl of the mortar's springs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MortarUnit {
    /// No units: the continuous mortar (integrated exactly) or the traditional one.
    Exact,
    /// Discrete springs of this unit length (m).
    Fixed(f64),
    /// Discrete springs of unit Δl = v Δt (the paper's rule): the assembly follows the step.
    FollowsStep,
}

impl MortarUnit {
    /// Δl (m) at speed `speed_m_s` and step `dt_s`, or `None` without units.
    pub fn length_m(self, speed_m_s: f64, dt_s: f64) -> Option<f64> {
        match self {
            MortarUnit::Exact => None,
            MortarUnit::Fixed(dl) => Some(dl),
            MortarUnit::FollowsStep => Some(speed_m_s * dt_s),
        }
    }
}

/// A run resolved and validated: see the module doc. Built only by [`RunSpec::resolve`].
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    params: RunParams,
    speed_m_s: f64,
    time_step: TimeStep,
    modes: ModeCounts,
    mortar_unit: MortarUnit,
    wheel_offsets_m: Vec<f64>,
    front_start_m: f64,
    front_end_m: f64,
    window_front_wheel_m: [f64; 2],
    observation_points: Vec<(String, f64)>,
}

impl RunSpec {
    /// Checks `params` and resolves them: the one place where a run is validated. A refusal
    /// names the field (its path in the run file), the value and what to change; a run above
    /// [`Budget::HARD`] is refused here, so that no spec reaches an allocation that would abort
    /// the process. The stability of a fixed step is checked on the assembled model
    /// ([`crate::solve::prepare`]).
    pub fn resolve(params: &RunParams) -> Result<RunSpec> {
        validate(params)?;
        let r = &params.run;
        let front_start_m = r.start_rear_wheel_m + params.wheel_span_m();
        let m = &params.track.mortar;
        let modes = resolve_modes(params);
        check_auto_counts(params, modes)?;
        let spec = RunSpec {
            speed_m_s: r.speed_m_s(),
            time_step: match r.dt_s {
                Auto::Value(dt) => TimeStep::Fixed(dt),
                Auto::Auto => TimeStep::Auto {
                    safety: r.dt_safety,
                },
            },
            modes,
            mortar_unit: match (m.model, m.unit_length_m) {
                (MortarModel::Discrete, Auto::Value(dl)) => MortarUnit::Fixed(dl),
                (MortarModel::Discrete, Auto::Auto) => MortarUnit::FollowsStep,
                _ => MortarUnit::Exact,
            },
            wheel_offsets_m: match params.load {
                Load::Vehicle => params.vehicle.wheel_offsets_m(),
                Load::MovingForce { .. } => vec![0.0],
            },
            front_start_m,
            front_end_m: r.end_front_wheel_m,
            window_front_wheel_m: r.window_front_wheel_m,
            observation_points: observation_points(params),
            params: params.clone(),
        };
        crate::budget::check(&spec, &Budget::HARD)?;
        Ok(spec)
    }

    /// The same run at the fixed step `dt_s` (s): what an automatic step resolved to, for the
    /// budget's second check ([`crate::budget::check_resolved`]).
    pub(crate) fn at_step(&self, dt_s: f64) -> RunSpec {
        let mut spec = self.clone();
        spec.params.run.dt_s = Auto::Value(dt_s);
        spec.time_step = TimeStep::Fixed(dt_s);
        spec
    }

    /// The parameters the spec was resolved from (validated; read only).
    pub fn params(&self) -> &RunParams {
        &self.params
    }

    /// The canonical serialisation of the run: the compact JSON of its parameters, what every
    /// output records and what a campaign's run id hashes (`crate::study::run_id`). Equal specs
    /// give equal strings, and [`RunParams::from_resolved_value`] of it resolves to the same spec.
    pub fn canonical_json(&self) -> String {
        serde_json::to_string(&self.to_json()).expect("parameters serialise")
    }

    /// The parameters as a JSON value (what `metrics.json` records).
    pub fn to_json(&self) -> Value {
        self.params.to_json()
    }

    /// Vehicle speed (m/s).
    pub fn speed_m_s(&self) -> f64 {
        self.speed_m_s
    }

    /// How the time step is chosen.
    pub fn time_step(&self) -> TimeStep {
        self.time_step
    }

    /// Modal truncation: the counts given, or for `"auto"` every mode below the cutoff.
    pub fn modes(&self) -> ModeCounts {
        self.modes
    }

    /// The mortar's unit rule.
    pub fn mortar_unit(&self) -> MortarUnit {
        self.mortar_unit
    }

    /// Distance of every wheel (contact point) behind the leading one (m), front to rear; one
    /// zero for a moving force.
    pub fn wheel_offsets_m(&self) -> &[f64] {
        &self.wheel_offsets_m
    }

    /// Position of the leading wheel at t = 0 (m).
    pub fn front_start_m(&self) -> f64 {
        self.front_start_m
    }

    /// Position of the leading wheel at which the run ends (m).
    pub fn front_end_m(&self) -> f64 {
        self.front_end_m
    }

    /// Duration of the run (s): the leading wheel from its start to its end.
    pub fn duration_s(&self) -> f64 {
        (self.front_end_m - self.front_start_m) / self.speed_m_s
    }

    /// Leading-wheel positions [start, end] over which the vehicle channels are reduced to
    /// metrics (m).
    pub fn window_front_wheel_m(&self) -> [f64; 2] {
        self.window_front_wheel_m
    }

    /// Observation points of the rail, slab and support channels: (label used in channel
    /// names, position in m). Given points are labelled by position (`50m`, `48_375m`); by
    /// default they are mid-track (`mid`) and the centre of each defect (`defect1`,
    /// `defect2`, …, also for a zero-length defect), so that every run of a study has the same
    /// channel names.
    pub fn observation_points(&self) -> &[(String, f64)] {
        &self.observation_points
    }

    /// Time-integration scheme.
    pub fn integrator(&self) -> Integrator {
        self.params.run.integrator
    }

    /// Evaluation of the track's internal forces.
    pub fn track_operator(&self) -> TrackOperator {
        self.params.run.track_operator
    }

    /// Duration of the irregularity's fade-in from t = 0 (s).
    pub fn fade_in_s(&self) -> f64 {
        self.params.run.fade_in_s
    }

    /// Gravitational acceleration (m/s²).
    pub fn gravity_m_s2(&self) -> f64 {
        self.params.run.gravity_m_s2
    }

    /// Whether the track has a support layer (not the traditional mortar, not a rigid base).
    pub fn has_support_layer(&self) -> bool {
        self.params.track.has_support_layer()
    }
}

/// Refuses an automatic mode count above [`MODES_MAX`] (a stated count is checked by
/// `validate`): a cutoff far above the track's frequencies would otherwise ask for billions of
/// modes, whose arrays the budget's own bounds would allocate before refusing them.
fn check_auto_counts(p: &RunParams, modes: ModeCounts) -> Result<()> {
    let m = &p.run.modes;
    for (layer, stated, count) in [
        ("rail", m.rail, modes.rail),
        ("slab", m.slab, modes.slab),
        ("support", m.support, modes.support),
    ] {
        if matches!(stated, Auto::Auto) && count > MODES_MAX {
            return Err(Error::invalid(
                "run.modes.auto_cutoff_hz",
                m.auto_cutoff_hz,
                format!(
                    "gives {count} automatic {layer} modes, more than the {MODES_MAX} a run \
                     accepts: lower the cutoff or state run.modes.{layer}"
                ),
            ));
        }
    }
    Ok(())
}

/// The mode counts of a run: each count as given, or for `"auto"` the modes whose uncoupled
/// natural frequency is at most `run.modes.auto_cutoff_hz` (of the first 60 of a slab, at
/// least its two rigid modes).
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

/// Checks that every parameter is physically possible and inside what the model supports (the
/// run budget and the stability of the time step are checked by the caller: the budget on the
/// resolved spec, the step on the assembled model). Field paths as in the run file.
fn validate(p: &RunParams) -> Result<()> {
    let v = &p.vehicle;
    let t = &p.track;
    let r = &p.run;
    let positive: [(&str, f64); 26] = [
        ("vehicle.car_body_mass_kg", v.car_body_mass_kg),
        (
            "vehicle.car_body_pitch_inertia_kg_m2",
            v.car_body_pitch_inertia_kg_m2,
        ),
        ("vehicle.bogie_mass_kg", v.bogie_mass_kg),
        (
            "vehicle.bogie_pitch_inertia_kg_m2",
            v.bogie_pitch_inertia_kg_m2,
        ),
        ("vehicle.wheelset_mass_kg", v.wheelset_mass_kg),
        (
            "vehicle.primary_stiffness_n_per_m",
            v.primary_stiffness_n_per_m,
        ),
        (
            "vehicle.secondary_stiffness_n_per_m",
            v.secondary_stiffness_n_per_m,
        ),
        ("vehicle.bogie_centre_distance_m", v.bogie_centre_distance_m),
        ("vehicle.wheelbase_m", v.wheelbase_m),
        ("vehicle.wheel_radius_m", v.wheel_radius_m),
        ("track.length_m", t.length_m),
        ("track.rail.youngs_modulus_pa", t.rail.youngs_modulus_pa),
        ("track.rail.second_moment_m4", t.rail.second_moment_m4),
        ("track.rail.mass_per_m_kg", t.rail.mass_per_m_kg),
        ("track.fastener.spacing_m", t.fastener.spacing_m),
        ("track.slab.length_m", t.slab.length_m),
        ("track.slab.mass_kg", t.slab.mass_kg),
        (
            "track.slab.flexural_rigidity_n_m2",
            t.slab.flexural_rigidity_n_m2,
        ),
        (
            "track.support.flexural_rigidity_n_m2",
            t.support.flexural_rigidity_n_m2,
        ),
        ("track.support.mass_per_m_kg", t.support.mass_per_m_kg),
        ("run.speed_kmh", r.speed_kmh),
        ("run.dt_safety", r.dt_safety),
        ("run.modes.auto_cutoff_hz", r.modes.auto_cutoff_hz),
        ("run.gravity_m_s2", r.gravity_m_s2),
        (
            "irregularity.min_wavelength_m",
            p.irregularity.min_wavelength_m,
        ),
        (
            "irregularity.max_wavelength_m",
            p.irregularity.max_wavelength_m,
        ),
    ];
    for (path, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(Error::invalid(
                path,
                value,
                "must be a finite number above zero",
            ));
        }
    }
    if r.speed_kmh > MAX_SPEED_KMH {
        return Err(Error::invalid(
            "run.speed_kmh",
            r.speed_kmh,
            format!("must be at most {MAX_SPEED_KMH} km/h (a rail vehicle's speed)"),
        ));
    }
    let non_negative: [(&str, f64); 9] = [
        (
            "vehicle.primary_damping_n_s_per_m",
            v.primary_damping_n_s_per_m,
        ),
        (
            "vehicle.secondary_damping_n_s_per_m",
            v.secondary_damping_n_s_per_m,
        ),
        (
            "track.fastener.stiffness_n_per_m",
            t.fastener.stiffness_n_per_m,
        ),
        (
            "track.fastener.damping_n_s_per_m",
            t.fastener.damping_n_s_per_m,
        ),
        (
            "track.mortar.stiffness_n_per_m2",
            t.mortar.stiffness_n_per_m2,
        ),
        (
            "track.mortar.damping_n_s_per_m2",
            t.mortar.damping_n_s_per_m2,
        ),
        (
            "track.support.subgrade_stiffness_n_per_m2",
            t.support.subgrade_stiffness_n_per_m2,
        ),
        (
            "track.support.subgrade_damping_n_s_per_m2",
            t.support.subgrade_damping_n_s_per_m2,
        ),
        ("run.fade_in_s", r.fade_in_s),
    ];
    for (path, value) in non_negative {
        if !(value.is_finite() && value >= 0.0) {
            return Err(Error::invalid(
                path,
                value,
                "must be a finite number, zero or above",
            ));
        }
    }
    for (path, value) in positive.iter().chain(&non_negative) {
        if *value > MAX_MAGNITUDE {
            return Err(Error::invalid(
                *path,
                value,
                format!(
                    "is above {MAX_MAGNITUDE:e} (SI units): far outside physical values, the \
                     assembled matrices would lose all precision in double arithmetic"
                ),
            ));
        }
    }
    if v.cars == 0 {
        return Err(Error::invalid(
            "vehicle.cars",
            0,
            "a train needs at least one car",
        ));
    }
    if v.cars > 1 {
        let overall = v.bogie_centre_distance_m + v.wheelbase_m;
        if !(v.car_spacing_m.is_finite() && v.car_spacing_m > overall) {
            return Err(Error::invalid(
                "vehicle.car_spacing_m",
                v.car_spacing_m,
                format!("must exceed the wheelset span of one car ({overall} m)"),
            ));
        }
    }
    if v.wheelbase_m >= v.bogie_centre_distance_m {
        return Err(Error::invalid(
            "vehicle.wheelbase_m",
            v.wheelbase_m,
            "must be shorter than vehicle.bogie_centre_distance_m",
        ));
    }
    if r.dt_safety > 1.0 {
        return Err(Error::invalid(
            "run.dt_safety",
            r.dt_safety,
            "must be at most 1 (a fraction of the stability limit)",
        ));
    }
    if let Auto::Value(dt) = r.dt_s {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::invalid(
                "run.dt_s",
                dt,
                "must be above zero, or \"auto\"",
            ));
        }
    }
    if let Auto::Value(dl) = t.mortar.unit_length_m {
        if !(dl.is_finite() && dl > 0.0 && dl <= t.slab.length_m) {
            return Err(Error::invalid(
                "track.mortar.unit_length_m",
                dl,
                "must be above zero and at most the slab length, or \"auto\" (= v dt)",
            ));
        }
    }
    if let (Auto::Value(dl), false) = (
        t.mortar.unit_length_m,
        t.mortar.model == MortarModel::Discrete,
    ) {
        // A stated unit length means the discrete springs; run files written when they
        // were the default must not turn silently into another mortar.
        return Err(Error::invalid(
            "track.mortar.unit_length_m",
            dl,
            format!(
                "is used only by the discrete mortar, and the mortar is {} (the default \
                 since engine 0.3: the exact integral, the Δl → 0 limit of the discrete \
                 springs); add \"model\": \"discrete\" to track.mortar, or remove \
                 unit_length_m",
                t.mortar.model
            ),
        ));
    }
    for (path, n, min) in [
        ("run.modes.rail", r.modes.rail, 1usize),
        ("run.modes.slab", r.modes.slab, 2),
        ("run.modes.support", r.modes.support, 1),
    ] {
        if let Auto::Value(n) = n {
            if n < min || n > MODES_MAX {
                return Err(Error::invalid(
                    path,
                    n,
                    format!("must be between {min} and {MODES_MAX}, or \"auto\""),
                ));
            }
        }
    }
    let l = t.length_m;
    if t.slab.length_m > l {
        return Err(Error::invalid(
            "track.slab.length_m",
            t.slab.length_m,
            format!("longer than the computed track ({l} m)"),
        ));
    }
    if t.fastener.spacing_m > t.slab.length_m {
        return Err(Error::invalid(
            "track.fastener.spacing_m",
            t.fastener.spacing_m,
            "must not exceed the slab length",
        ));
    }
    for (i, d) in t.defects.iter().enumerate() {
        let field = |f: &str| format!("track.defects.{i}.{f}");
        if !(d.start_m.is_finite() && d.start_m >= 0.0 && d.start_m <= l) {
            return Err(Error::invalid(
                field("start_m"),
                d.start_m,
                format!("the defect must start on the computed track [0, {l}] m"),
            ));
        }
        if !(d.length_m.is_finite() && d.length_m >= 0.0 && d.end_m() <= l + 1e-9) {
            return Err(Error::invalid(
                field("length_m"),
                d.length_m,
                format!(
                    "the defect ({} to {} m) must lie inside the computed track [0, {l}] m",
                    d.start_m,
                    d.end_m()
                ),
            ));
        }
        for (f, x) in [
            ("stiffness_factor", d.stiffness_factor),
            ("damping_factor", d.damping_factor),
        ] {
            if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
                return Err(Error::invalid(field(f), x, "must lie in [0, 1]"));
            }
        }
        if t.mortar.model == MortarModel::Traditional && d.length_m > 0.0 {
            return Err(Error::invalid(
                field("length_m"),
                d.length_m,
                "the traditional (Zhai–Sun) mortar cannot represent a local defect; use \
                 track.mortar.model = \"discrete\" or \"continuous\"",
            ));
        }
    }
    validate_as_built(t)?;
    if t.rail.beam == RailBeam::Timoshenko && r.integrator == Integrator::Split {
        // The split scheme propagates the Euler rail's bending EI (kπ/l)⁴ in closed form;
        // the Timoshenko rail's 2 × 2 modal blocks are not that diagonal.
        return Err(Error::invalid(
            "run.integrator",
            "split",
            "the split scheme needs the Euler rail; with track.rail.beam = \"timoshenko\" \
             use run.integrator = \"zhai\" (or leave run.integrator out or \"auto\": that \
             rail's default is zhai)",
        ));
    }
    let irr = &p.irregularity;
    if irr.min_wavelength_m >= irr.max_wavelength_m {
        return Err(Error::invalid(
            "irregularity.min_wavelength_m",
            irr.min_wavelength_m,
            "must be below irregularity.max_wavelength_m",
        ));
    }
    if irr.source == IrregularitySource::Csv && irr.csv_path.is_none() {
        return Err(Error::invalid(
            "irregularity.csv_path",
            "null",
            "source \"csv\" needs a csv_path to a file of x_m,z_m rows",
        ));
    }
    let span = p.wheel_span_m();
    let front0 = r.start_rear_wheel_m + span;
    if !(r.start_rear_wheel_m.is_finite() && r.start_rear_wheel_m >= 0.0) {
        return Err(Error::invalid(
            "run.start_rear_wheel_m",
            r.start_rear_wheel_m,
            "the trailing wheelset must start on the track (≥ 0 m)",
        ));
    }
    if !(r.end_front_wheel_m.is_finite() && r.end_front_wheel_m > front0 && r.end_front_wheel_m < l)
    {
        return Err(Error::invalid(
            "run.end_front_wheel_m",
            r.end_front_wheel_m,
            format!(
                "must lie after the leading wheelset's start ({front0} m) and before the end \
                 of the track ({l} m)"
            ),
        ));
    }
    let [w0, w1] = r.window_front_wheel_m;
    if !(w0.is_finite() && w1.is_finite() && front0 <= w0 && w0 < w1 && w1 <= r.end_front_wheel_m) {
        return Err(Error::invalid(
            "run.window_front_wheel_m",
            format!("[{w0}, {w1}]"),
            format!(
                "needs start < end inside the run [{front0}, {}] m",
                r.end_front_wheel_m
            ),
        ));
    }
    if w1 - w0 < t.fastener.spacing_m {
        return Err(Error::invalid(
            "run.window_front_wheel_m",
            format!("[{w0}, {w1}]"),
            format!(
                "the metrics window is shorter than one fastener spacing ({} m); make it \
                 at least that long",
                t.fastener.spacing_m
            ),
        ));
    }
    let duration_s = (r.end_front_wheel_m - front0) / r.speed_m_s();
    // The default fade-in is always accepted; a longer one must fit in the run.
    let fade_max_s = duration_s.max(RunControl::default().fade_in_s);
    if irr.source != IrregularitySource::None && r.fade_in_s > fade_max_s {
        return Err(Error::invalid(
            "run.fade_in_s",
            r.fade_in_s,
            format!(
                "longer than the whole run ({duration_s:.3} s): the irregularity would \
                 never be fully applied; give at most {fade_max_s:.3} s"
            ),
        ));
    }
    if let Some(points) = &r.observe_at_m {
        for (i, &x) in points.iter().enumerate() {
            if !(x.is_finite() && x > 0.0 && x < l) {
                return Err(Error::invalid(
                    format!("run.observe_at_m.{i}"),
                    x,
                    format!("observation points must lie inside (0, {l}) m"),
                ));
            }
        }
    }
    if let Load::MovingForce { force_n } = p.load {
        if !force_n.is_finite() {
            return Err(Error::invalid("load.force_n", force_n, "must be finite"));
        }
    }
    Ok(())
}

/// Checks the as-built options of the track (slab damping, joints, joint defects); field
/// paths as in the run file.
fn validate_as_built(track: &Track) -> Result<()> {
    let s = &track.slab;
    if !(s.damping_ratio.is_finite() && (0.0..1.0).contains(&s.damping_ratio)) {
        return Err(Error::invalid(
            "track.slab.damping_ratio",
            s.damping_ratio,
            "must lie in [0, 1) (concrete: about 0.005 to 0.04)",
        ));
    }
    if track.rail.beam == RailBeam::Timoshenko {
        for (path, value) in [
            ("track.rail.shear_modulus_pa", track.rail.shear_modulus_pa),
            ("track.rail.shear_coefficient", track.rail.shear_coefficient),
            ("track.rail.area_m2", track.rail.area_m2),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(Error::invalid(
                    path,
                    value,
                    "must be a finite number above zero",
                ));
            }
        }
    }
    let j = &s.joints;
    for (path, value) in [
        ("track.slab.joints.width_m", j.width_m),
        (
            "track.slab.joints.concrete_shear_modulus_pa",
            j.concrete_shear_modulus_pa,
        ),
        ("track.slab.joints.concrete_area_m2", j.concrete_area_m2),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(Error::invalid(
                path,
                value,
                "must be a finite number above zero",
            ));
        }
    }
    for (path, value) in [
        ("track.slab.joints.bar_area_m2", j.bar_area_m2),
        (
            "track.slab.joints.bar_shear_modulus_pa",
            j.bar_shear_modulus_pa,
        ),
    ] {
        if !(value.is_finite() && value >= 0.0) {
            return Err(Error::invalid(
                path,
                value,
                "must be a finite number, zero or above",
            ));
        }
    }
    if j.model == crate::params::JointModel::Connected {
        // Each input is finite, but a tiny width makes the springs overflow: the structured
        // assembly of a long track would then carry inf (and NaN where a factor is 0).
        let (bending, shear) = crate::model::joint::intact_stiffness(track);
        for (what, value) in [("bending", bending), ("shear", shear)] {
            if !(value.is_finite() && value <= MAX_MAGNITUDE) {
                return Err(Error::invalid(
                    "track.slab.joints.width_m",
                    j.width_m,
                    format!(
                        "gives an intact joint {what} stiffness of {value:e} (E I / a, κ G A / a), \
                         above {MAX_MAGNITUDE:e}: far outside physical values; check the joint's \
                         width, moduli and areas"
                    ),
                ));
            }
        }
    }
    let joints = track.slab_count() - 1;
    for (i, d) in track.joint_defects.iter().enumerate() {
        let p = |f: &str| format!("track.joint_defects.{i}.{f}");
        if !(1..=joints).contains(&d.joint) {
            return Err(Error::invalid(
                p("joint"),
                d.joint,
                format!(
                    "the track has joints 1 to {joints} (joint i lies between slab i and \
                     slab i + 1)"
                ),
            ));
        }
        for (f, x) in [
            ("bending_factor", d.bending_factor),
            ("shear_factor", d.shear_factor),
        ] {
            if !(x.is_finite() && (0.0..=1.0).contains(&x)) {
                return Err(Error::invalid(p(f), x, "must lie in [0, 1]"));
            }
        }
    }
    let l = track.length_m;
    for (i, v) in track.voids.iter().enumerate() {
        let p = |f: &str| format!("track.voids.{i}.{f}");
        if !(v.start_m.is_finite()
            && v.length_m.is_finite()
            && v.start_m >= 0.0
            && v.length_m > 0.0
            && v.start_m + v.length_m <= l + 1e-9)
        {
            return Err(Error::invalid(
                p("length_m"),
                v.length_m,
                format!(
                    "the void ({} m long from {} m) must have a length above zero and lie \
                     inside the computed track [0, {l}] m",
                    v.length_m, v.start_m
                ),
            ));
        }
        if !(v.gap_mm.is_finite() && v.gap_mm >= 0.0) {
            return Err(Error::invalid(
                p("gap_mm"),
                v.gap_mm,
                "must be a finite gap in mm, zero or above",
            ));
        }
        if track.mortar.model == MortarModel::Traditional {
            return Err(Error::invalid(
                p("length_m"),
                v.length_m,
                "the traditional (Zhai–Sun) mortar cannot represent a local void; use \
                 track.mortar.model = \"discrete\" or \"continuous\"",
            ));
        }
    }
    Ok(())
}

/// Observation points as (label, position in m). Given points are labelled by position
/// (`50m`, `48_375m`); by default they are mid-track (`mid`) and the centre of each defect
/// (`defect1`, `defect2`, …, also for a zero-length defect), so that every run of a study
/// has the same channel names.
fn observation_points(p: &RunParams) -> Vec<(String, f64)> {
    match &p.run.observe_at_m {
        Some(p) => p.iter().map(|&x| (position_label(x), x)).collect(),
        None => std::iter::once(("mid".to_string(), 0.5 * p.track.length_m))
            .chain(
                p.track
                    .defects
                    .iter()
                    .enumerate()
                    .map(|(i, d)| (format!("defect{}", i + 1), d.centre_m())),
            )
            .collect(),
    }
}
