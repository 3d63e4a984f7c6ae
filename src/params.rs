//! Run parameters as the user writes them: serde structs with units and defaults, the bundled
//! presets and loading a run file (preset + overrides). They are checked and resolved into what
//! the engine runs by [`RunParams::resolve`] ([`crate::run_spec`]).
//!
//! Conventions (docs/model.md §1): SI units, displacements positive downward, every track quantity is the
//! value *per rail*, the vehicle carries full masses. Field names carry their unit.

use std::fmt;
use std::path::Path;

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;

use crate::error::{Error, Result};

/// A setting that is either chosen by the engine (`"auto"`) or given explicitly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Auto<T> {
    /// Let the engine choose (documented per field).
    Auto,
    /// Use this value.
    Value(T),
}

impl<T: Serialize> Serialize for Auto<T> {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            Auto::Auto => s.serialize_str("auto"),
            Auto::Value(v) => v.serialize(s),
        }
    }
}

impl<'de, T: serde::de::DeserializeOwned> Deserialize<'de> for Auto<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        match &v {
            Value::String(s) if s == "auto" => Ok(Auto::Auto),
            _ => serde_json::from_value(v.clone())
                .map(Auto::Value)
                .map_err(|e| {
                    serde::de::Error::custom(format!(
                        "expected a number or \"auto\", got {v} ({e})"
                    ))
                }),
        }
    }
}

/// The vehicle: one or more identical cars of a car body, two bogies and four wheelsets
/// (Table 1). Primary values are per axle box, secondary values per bogie side (docs/model.md §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Vehicle {
    /// Car body mass M_c (kg). Default 26 100.
    pub car_body_mass_kg: f64,
    /// Car body pitch inertia J_c (kg m²). Default 1.28e6.
    pub car_body_pitch_inertia_kg_m2: f64,
    /// Bogie frame mass M_t (kg). Default 2 600.
    pub bogie_mass_kg: f64,
    /// Bogie pitch inertia J_t (kg m²). Default 1 424.
    pub bogie_pitch_inertia_kg_m2: f64,
    /// Wheelset mass M_w (kg). Default 2 100.
    pub wheelset_mass_kg: f64,
    /// Primary suspension stiffness per axle box k_p (N/m). Default 1.176e6.
    pub primary_stiffness_n_per_m: f64,
    /// Primary suspension damping per axle box c_p (N s/m). Default 1.02e6 as printed in the
    /// paper (unrealistically high; the `crh2` preset uses 2.0e4).
    pub primary_damping_n_s_per_m: f64,
    /// Secondary suspension stiffness per bogie side k_s (N/m). Default 9.91e5.
    pub secondary_stiffness_n_per_m: f64,
    /// Secondary suspension damping per bogie side c_s (N s/m). Default 1.96e5.
    pub secondary_damping_n_s_per_m: f64,
    /// Distance between bogie centres 2 l_c (m). Default 17.5.
    pub bogie_centre_distance_m: f64,
    /// Bogie wheelbase 2 l_t (m). Default 2.5.
    pub wheelbase_m: f64,
    /// Wheel rolling radius R (m). Default 0.43.
    pub wheel_radius_m: f64,
    /// Number of identical cars in the train (no coupler forces). Default 1.
    pub cars: usize,
    /// Distance between the centres of consecutive cars (m). Default 25.0 (CRH2 car length).
    pub car_spacing_m: f64,
}

impl Vehicle {
    /// Distance of every wheelset behind the train's leading one (m), front to rear: per car
    /// its two bogies at ±l_c and their wheelsets at ±l_t, cars `car_spacing_m` apart. The
    /// order and the arithmetic are those of the assembled vehicle's wheels
    /// (`crate::model::vehicle::VehicleModel`), so the positions agree to the bit.
    pub fn wheel_offsets_m(&self) -> Vec<f64> {
        let (lc, lt) = (0.5 * self.bogie_centre_distance_m, 0.5 * self.wheelbase_m);
        let mut out = Vec::with_capacity(4 * self.cars);
        for car in 0..self.cars {
            for arm in [lc, -lc] {
                for axle_arm in [lt, -lt] {
                    out.push(car as f64 * self.car_spacing_m + (lc + lt) - (arm + axle_arm));
                }
            }
        }
        out
    }
}

impl Default for Vehicle {
    fn default() -> Self {
        Vehicle {
            car_body_mass_kg: 26_100.0,
            car_body_pitch_inertia_kg_m2: 1.28e6,
            bogie_mass_kg: 2_600.0,
            bogie_pitch_inertia_kg_m2: 1_424.0,
            wheelset_mass_kg: 2_100.0,
            primary_stiffness_n_per_m: 1.176e6,
            primary_damping_n_s_per_m: 1.02e6,
            secondary_stiffness_n_per_m: 9.91e5,
            secondary_damping_n_s_per_m: 1.96e5,
            bogie_centre_distance_m: 17.5,
            wheelbase_m: 2.5,
            wheel_radius_m: 0.43,
            cars: 1,
            car_spacing_m: 25.0,
        }
    }
}

/// What loads the rail.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum Load {
    /// The multibody vehicle with Hertz contact (default).
    Vehicle,
    /// One constant vertical force moving with the run speed, applied directly to the rail
    /// (no vehicle, no contact): the classical moving-load problem, used for verification.
    MovingForce {
        /// Force (N), positive downward. It starts at `run.start_rear_wheel_m`.
        force_n: f64,
    },
}

/// Rail: Euler–Bernoulli beam, simply supported over the computed length (Table 2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rail {
    /// Young's modulus E (Pa). Default 2.059e11.
    pub youngs_modulus_pa: f64,
    /// Second moment of area I (m⁴). Default 3.217e-5.
    pub second_moment_m4: f64,
    /// Mass per metre m_r (kg/m). Default 60.64.
    pub mass_per_m_kg: f64,
    /// Beam theory of the rail: `euler` (the paper, default) or `timoshenko`.
    pub beam: RailBeam,
    /// Shear modulus G of the rail steel (Pa), for `timoshenko`. Default 7.9e10.
    pub shear_modulus_pa: f64,
    /// Shear coefficient κ of the rail section, for `timoshenko` (dimensionless). Default 0.4:
    /// the effective shear area of a flat-bottom rail is mostly its web; values used for the
    /// 60 kg/m rail lie between 0.34 (Grassie et al., J. Mech. Eng. Sci. 24, 1982) and 0.4
    /// (Knothe and Grassie, Veh. Syst. Dyn. 22, 1993).
    pub shear_coefficient: f64,
    /// Cross-section area A (m²), for `timoshenko`: the shear stiffness κ G A and the rotary
    /// inertia per metre ρ I = (m_r / A) I. Default 7.745e-3 (60 kg/m rail, 77.45 cm²).
    pub area_m2: f64,
}

impl Default for Rail {
    fn default() -> Self {
        Rail {
            youngs_modulus_pa: 2.059e11,
            second_moment_m4: 3.217e-5,
            mass_per_m_kg: 60.64,
            beam: RailBeam::Euler,
            shear_modulus_pa: 7.9e10,
            shear_coefficient: 0.4,
            area_m2: 7.745e-3,
        }
    }
}

/// Beam theory of the rail.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RailBeam {
    /// Euler–Bernoulli (the paper): bending only.
    #[default]
    Euler,
    /// Timoshenko: shear deformation and rotary inertia, a rotation coordinate per mode.
    Timoshenko,
}

/// Rail pads / fasteners: discrete spring–dampers at a constant spacing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Fastener {
    /// Pad stiffness per fastener k_f (N/m). Default 6e7.
    pub stiffness_n_per_m: f64,
    /// Pad damping per fastener c_f (N s/m). Default 7.5e4.
    pub damping_n_s_per_m: f64,
    /// Fastener spacing d (m); fastener i sits at d/2 + (i−1) d. Default 0.65.
    pub spacing_m: f64,
}

impl Default for Fastener {
    fn default() -> Self {
        Fastener {
            stiffness_n_per_m: 6e7,
            damping_n_s_per_m: 7.5e4,
            spacing_m: 0.65,
        }
    }
}

/// Track slabs: free–free Euler beams laid end to end from x = 0 (values per rail).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Slab {
    /// Slab length L_s (m). Default 6.45.
    pub length_m: f64,
    /// Mass of one full slab per rail M_s (kg). Default 4 300 (half of the 8 600 kg slab).
    pub mass_kg: f64,
    /// Flexural rigidity per rail E_s I_s (N m²). Default 4e7.
    pub flexural_rigidity_n_m2: f64,
    /// Modal damping ratio ζ of every elastic slab mode (dimensionless; the loss factor is
    /// η = 2ζ): each mode gets the damping `2 ζ M ω_n`, the rigid bounce and pitch none.
    /// Default 0 (the paper's slabs are undamped). Measured values for concrete members lie
    /// between about 0.005 and 0.04: prestressed concrete 0.4–0.7 %, uncracked reinforced
    /// concrete 0.7–1.0 %, cracked reinforced concrete 1–4 % (Bachmann et al., *Vibration
    /// Problems in Structures*, Birkhäuser 1995, Table 2.3); 0.02 is a common design value.
    pub damping_ratio: f64,
    /// How adjacent slabs are tied at their ends.
    pub joints: SlabJoints,
}

impl Default for Slab {
    fn default() -> Self {
        Slab {
            length_m: 6.45,
            mass_kg: 4_300.0,
            flexural_rigidity_n_m2: 4e7,
            damping_ratio: 0.0,
            joints: SlabJoints::default(),
        }
    }
}

/// Whether adjacent slabs act on each other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointModel {
    /// Independent free–free slabs (the paper; CRTS I).
    #[default]
    Free,
    /// CRTS II: the wide–narrow joints are cast with concrete around tensioned steel bars, so
    /// each joint is a bending and a shear spring between the slab ends (values in
    /// `crate::model::joint`).
    Connected,
}

/// The wide–narrow joint between CRTS II slabs (values per rail), from which the joint's
/// bending (N m/rad) and shear (N/m) springs are derived (see `crate::model::joint`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlabJoints {
    /// `free` (default) or `connected`.
    pub model: JointModel,
    /// Length a of the cast joint between the slab ends (m): the narrow joint, 0.05 m in
    /// CRTS II. Default 0.05.
    pub width_m: f64,
    /// Shear modulus of the joint concrete G_c (Pa). Default 1.48e10 (C55: E = 3.55e10 Pa,
    /// ν = 0.2, G = E / (2 (1 + ν))).
    pub concrete_shear_modulus_pa: f64,
    /// Concrete cross-section of the joint per rail A_c (m²). Default 0.255 (half of the
    /// 2.55 m × 0.20 m slab section).
    pub concrete_area_m2: f64,
    /// Steel area of the tension bars per rail A_b (m²). Default 9.42e-4 (three of the six
    /// 20 mm bars of a joint).
    pub bar_area_m2: f64,
    /// Shear modulus of the bar steel G_b (Pa). Default 7.9e10.
    pub bar_shear_modulus_pa: f64,
}

impl Default for SlabJoints {
    fn default() -> Self {
        SlabJoints {
            model: JointModel::Free,
            width_m: 0.05,
            concrete_shear_modulus_pa: 1.48e10,
            concrete_area_m2: 0.255,
            bar_area_m2: 9.42e-4,
            bar_shear_modulus_pa: 7.9e10,
        }
    }
}

/// A cracked or opened slab joint: its bending and shear springs multiplied by the factors
/// (0 = open, 1 = intact). Acts only with `track.slab.joints.model = "connected"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointDefect {
    /// Which joint: joint i (1-based) lies between slab i and slab i + 1, at x = i L_s.
    pub joint: usize,
    /// Multiplier on the joint's bending spring, in [0, 1]. Default 0.
    #[serde(default)]
    pub bending_factor: f64,
    /// Multiplier on the joint's shear spring, in [0, 1]. Default 0.
    #[serde(default)]
    pub shear_factor: f64,
}

/// How the CA mortar layer is represented (docs/model.md §6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MortarModel {
    /// The paper's improved model as the paper computes it: point springs at unit centres,
    /// `m0 = round(L/Δl)` per slab. A unit counts wholly inside or outside a defect (by its
    /// centre), so a defect's edges are placed to within a unit: a first-order error in Δl
    /// (±0.8 % in the support displacement under a 1.95 m defect at Δl = vΔt ≈ 7.5 mm,
    /// varying with the defect's length and with v and Δt).
    Discrete,
    /// The same distributed mortar integrated exactly (the Δl → 0 limit of `discrete`), defect
    /// edges included; independent of Δt. The default.
    Continuous,
    /// Zhai–Sun: continuous mortar on a rigid base in the paper's diagonal form (eq. 15).
    Traditional,
}

impl fmt::Display for MortarModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MortarModel::Discrete => "discrete",
            MortarModel::Continuous => "continuous",
            MortarModel::Traditional => "traditional",
        })
    }
}

/// CA mortar layer between slab and support layer (values per rail, per metre of track).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Mortar {
    /// Treatment of the layer. Default `continuous` (the paper's numerics: `discrete`).
    pub model: MortarModel,
    /// Distributed stiffness k_ca (N/m per metre = N/m²). Default 1.25e9.
    pub stiffness_n_per_m2: f64,
    /// Distributed damping c_ca (N s/m per metre). Default 3.458e4.
    pub damping_n_s_per_m2: f64,
    /// Unit length Δl of the `discrete` model (m); `"auto"` = v Δt as in the paper.
    pub unit_length_m: Auto<f64>,
}

impl Default for Mortar {
    fn default() -> Self {
        Mortar {
            model: MortarModel::Continuous,
            stiffness_n_per_m2: 1.25e9,
            damping_n_s_per_m2: 3.458e4,
            unit_length_m: Auto::Auto,
        }
    }
}

/// What lies under the mortar.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Base {
    /// Concrete support layer (simply supported beam) on a distributed subgrade (the paper).
    SupportLayer,
    /// A rigid base: the mortar springs act on fixed ground (Zhai–Sun's assumption).
    Rigid,
}

/// Concrete support layer and subgrade (values per rail).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Support {
    /// What the mortar rests on. Default `support_layer`; `traditional` mortar implies `rigid`.
    pub base: Base,
    /// Flexural rigidity E_f I_f (N m²). Default 4e7.
    pub flexural_rigidity_n_m2: f64,
    /// Mass per metre m_f (kg/m). Default 602.
    pub mass_per_m_kg: f64,
    /// Subgrade distributed stiffness k_sg (N/m²). Default 1.25e9.
    pub subgrade_stiffness_n_per_m2: f64,
    /// Subgrade distributed damping c_sg (N s/m²). Default 1.0e5.
    pub subgrade_damping_n_s_per_m2: f64,
}

impl Default for Support {
    fn default() -> Self {
        Support {
            base: Base::SupportLayer,
            flexural_rigidity_n_m2: 4e7,
            mass_per_m_kg: 602.0,
            subgrade_stiffness_n_per_m2: 1.25e9,
            subgrade_damping_n_s_per_m2: 1.0e5,
        }
    }
}

/// A stretch of deteriorated mortar. Inside it the mortar stiffness and damping are multiplied by
/// the factors (0 = fully deteriorated, 1 = intact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Defect {
    /// Start position along the track (m).
    pub start_m: f64,
    /// Length (m); zero is allowed and equals the intact track.
    pub length_m: f64,
    /// Multiplier on mortar stiffness inside the defect, in [0, 1]. Default 0.
    #[serde(default)]
    pub stiffness_factor: f64,
    /// Multiplier on mortar damping inside the defect, in [0, 1]. Default 0.
    #[serde(default)]
    pub damping_factor: f64,
}

impl Defect {
    /// End position (m).
    pub fn end_m(&self) -> f64 {
        self.start_m + self.length_m
    }
    /// Centre position (m).
    pub fn centre_m(&self) -> f64 {
        self.start_m + 0.5 * self.length_m
    }
}

/// A mortar void with a gap: no mortar contact over the stretch (a defect with both factors 0)
/// until the slab has moved `gap_mm` toward the support layer; then the intact mortar's
/// stiffness and damping act on the further motion (a unilateral spring per mortar unit, or
/// per integration point of the continuous mortar). Displacements count from the track's rest
/// state, so the gap is the one the slab sees at rest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GapVoid {
    /// Start position along the track (m).
    pub start_m: f64,
    /// Length (m).
    pub length_m: f64,
    /// Gap between the slab and the mortar at rest (mm), ≥ 0.
    pub gap_mm: f64,
}

impl GapVoid {
    /// The void as a mortar defect: no contact (both factors 0) over the same stretch.
    pub fn as_defect(&self) -> Defect {
        Defect {
            start_m: self.start_m,
            length_m: self.length_m,
            stiffness_factor: 0.0,
            damping_factor: 0.0,
        }
    }
}

/// The computed track section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Track {
    /// Computed length l (m): rail and support layer are simply supported at 0 and l. Default 100.
    pub length_m: f64,
    /// Rail.
    pub rail: Rail,
    /// Fasteners.
    pub fastener: Fastener,
    /// Track slabs.
    pub slab: Slab,
    /// CA mortar.
    pub mortar: Mortar,
    /// Support layer and subgrade.
    pub support: Support,
    /// Mortar defects (none by default).
    pub defects: Vec<Defect>,
    /// Cracked or opened slab joints (none by default).
    pub joint_defects: Vec<JointDefect>,
    /// Mortar voids with a gap (none by default).
    pub voids: Vec<GapVoid>,
}

impl Track {
    /// Number of slabs laid on the track: full slabs from x = 0 and a last one cut to fit
    /// ([`slab_layout`](Self::slab_layout)).
    pub fn slab_count(&self) -> usize {
        let (full, rest) = self.slab_layout();
        full as usize + usize::from(rest > 0.0)
    }

    /// How the slabs are laid (docs/model.md §5): the number of full slabs from x = 0 (a
    /// whole number, kept as a real so that absurd lengths give huge counts instead of
    /// overflowing) and the length of the last slab cut to fit (m; 0 for none: a rest of at
    /// most 1 µm is no slab). The one rule the track model, the budget and the sensors share.
    pub fn slab_layout(&self) -> (f64, f64) {
        let (l, ls) = (self.length_m, self.slab.length_m);
        let full = (l / ls + 1e-9).floor();
        let rest = l - full * ls;
        (full, if rest > 1e-6 { rest } else { 0.0 })
    }

    /// Modes of a slab cut to `length_m` (m) when a full slab has `nms`:
    /// `2 + round((NMS − 2) L/L_s)` (its two rigid-body modes and its elastic ones in
    /// proportion to its length), as a real like [`slab_layout`](Self::slab_layout).
    pub fn cut_slab_modes(&self, nms: f64, length_m: f64) -> f64 {
        2.0 + ((nms - 2.0) * length_m / self.slab.length_m).round()
    }

    /// Whether the track has a support layer: not the traditional mortar (which ties the
    /// slabs to the ground) and not a rigid base.
    pub fn has_support_layer(&self) -> bool {
        self.mortar.model != MortarModel::Traditional && self.support.base != Base::Rigid
    }

    /// The mortar defects including the voids (as no-contact defects), in that order.
    pub fn mortar_defects(&self) -> Vec<Defect> {
        let voids = self.voids.iter().map(GapVoid::as_defect);
        self.defects.iter().cloned().chain(voids).collect()
    }
}

impl Default for Track {
    fn default() -> Self {
        Track {
            length_m: 100.0,
            rail: Rail::default(),
            fastener: Fastener::default(),
            slab: Slab::default(),
            mortar: Mortar::default(),
            support: Support::default(),
            defects: Vec::new(),
            joint_defects: Vec::new(),
            voids: Vec::new(),
        }
    }
}

/// Source of the vertical track irregularity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IrregularitySource {
    /// Perfectly smooth rail.
    None,
    /// German low-disturbance spectrum (A_v = 4.032e-7 m rad).
    GermanLow,
    /// German high-disturbance spectrum (A_v = 1.080e-6 m rad).
    GermanHigh,
    /// A measured profile from a CSV file of `x_m,z_m` rows (`csv_path`).
    Csv,
}

/// Vertical rail irregularity (docs/model.md §8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Irregularity {
    /// Where the profile comes from. Default `german_low`.
    pub source: IrregularitySource,
    /// Seed of the random phases (ChaCha8); fully determines a sampled profile. Default 1.
    pub seed: u64,
    /// Shortest wavelength of the sampled band (m). Default 1.
    pub min_wavelength_m: f64,
    /// Longest wavelength of the sampled band (m). Default 120.
    pub max_wavelength_m: f64,
    /// CSV profile (`x_m,z_m`, z positive where the rail lies low), for `source = "csv"`.
    pub csv_path: Option<String>,
}

impl Default for Irregularity {
    fn default() -> Self {
        Irregularity {
            source: IrregularitySource::GermanLow,
            seed: 1,
            min_wavelength_m: 1.0,
            max_wavelength_m: 120.0,
            csv_path: None,
        }
    }
}

/// Rail modes per fastener spacing of the default resolution: the rail's shortest modal
/// half-wavelength l/NM is then d/3.25 (0.2 m at the paper's d = 0.65 m, i.e. 5 modes per metre,
/// NM = 500 on 100 m). Fastener passing (v/d) is what shakes the slab, and the rail's flexibility
/// between two fasteners is what the modes must resolve: at 2.6 modes per spacing (NM 400 on
/// 100 m) the rail acceleration over the 1.95 m defect is still 3.5–3.9 % from a converged run
/// with either scheme, at 3.25 every peak is within 2 % of it (docs/validation.md §5).
pub const RAIL_MODES_PER_FASTENER_SPACING: f64 = 3.25;

/// Rail modes per metre of track of the default resolution of the Timoshenko rail: the paper's
/// density (NM = 200 on 100 m). That rail runs with Zhai's method on the dense operator, where
/// the fastener-resolving 500 modes cost 150 s per 100 m run against 17 s at 200 (Δt auto
/// 1.8e-5 s and 3.5e-5 s); its accelerations then carry the paper resolution's error (the slab
/// acceleration about 40 % low on the intact track, docs/validation.md §5).
pub const TIMOSHENKO_RAIL_MODES_PER_M: f64 = 2.0;

/// Support-layer modes per metre of track of the default resolution (NMSS = 300 on 100 m; the
/// paper's count is 200). On intact mortar 2 per metre already leave every peak within 0.4 %,
/// but under a fully voided 1.95 m defect the support displacement (a fifth of the intact one,
/// bent sharply at the void's edges) is 2.2 % above a run with NMS = 40 and NMSS = 800 at 2 per
/// metre and 0.46 % above it at 3 (0.94 % at 4: the approach oscillates), every other peak
/// within 0.4 %; 3 per metre cost about 15 % more than 2 (docs/validation.md §5).
pub const SUPPORT_MODES_PER_M: f64 = 3.0;

/// Largest mode count a run accepts for each layer, and the cap of the default resolution
/// ([`Modes::resolving`]): 20 000 keeps the default's 5 rail modes per metre to 4 km of track
/// (it was 5 000, which clamped 2 km to 2.5 per metre, too few to resolve the fastener
/// spacing). What a run may cost is the budget's to bound, not this cap's.
pub const MODES_MAX: usize = 20_000;

/// Modes per full slab of the default resolution (the paper's NMS): doubling it moves no peak
/// by more than 0.4 % (docs/validation.md §5). A count per slab, so independent of the track
/// length.
pub const SLAB_MODES: usize = 10;

/// Modal truncation. Each count may be a number, or `"auto"`: all modes whose uncoupled natural
/// frequency is at most `auto_cutoff_hz`. A run file that leaves a count out gets the default
/// resolution of its own track ([`Modes::resolving`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Modes {
    /// Rail modes NM. Default: [`RAIL_MODES_PER_FASTENER_SPACING`] per fastener spacing over
    /// the track, rounded up (500 on the default 100 m track; the Timoshenko rail
    /// [`TIMOSHENKO_RAIL_MODES_PER_M`] per metre, 200).
    pub rail: Auto<usize>,
    /// Modes per full slab NMS, rigid modes included (≥ 2). Default [`SLAB_MODES`] (10).
    pub slab: Auto<usize>,
    /// Support-layer modes NMSS. Default: [`SUPPORT_MODES_PER_M`] per metre of track, rounded
    /// up (300 on the default 100 m track).
    pub support: Auto<usize>,
    /// Frequency cutoff for `"auto"` counts (Hz). Default 2 500 (for the rail that is 2.2
    /// modes per metre, coarser than the default resolution; for the slab about 18 modes).
    pub auto_cutoff_hz: f64,
}

impl Modes {
    /// The default resolution of `track`: rail modes by fastener resolution
    /// ([`RAIL_MODES_PER_FASTENER_SPACING`] per spacing d over the length l; the Timoshenko rail
    /// [`TIMOSHENKO_RAIL_MODES_PER_M`] per metre), support-layer
    /// modes by density ([`SUPPORT_MODES_PER_M`]), [`SLAB_MODES`] per slab; counts rounded up
    /// (so that a whole number of modes per metre gives that number times l exactly, despite
    /// rounding in l/d) and kept within the accepted 1–[`MODES_MAX`].
    pub fn resolving(track: &Track) -> Modes {
        let count = |x: f64| ((x * (1.0 - 1e-12)).ceil() as usize).clamp(1, MODES_MAX);
        let l = track.length_m;
        let rail = match track.rail.beam {
            RailBeam::Euler => RAIL_MODES_PER_FASTENER_SPACING * l / track.fastener.spacing_m,
            RailBeam::Timoshenko => TIMOSHENKO_RAIL_MODES_PER_M * l,
        };
        Modes {
            rail: Auto::Value(count(rail)),
            slab: Auto::Value(SLAB_MODES),
            support: Auto::Value(count(SUPPORT_MODES_PER_M * l)),
            ..Modes::default()
        }
    }

    /// The paper's truncation: NM = 200, NMS = 10, NMSS = 200 on its 100 m track.
    pub fn paper() -> Modes {
        Modes {
            rail: Auto::Value(200),
            slab: Auto::Value(10),
            support: Auto::Value(200),
            ..Modes::default()
        }
    }
}

impl Default for Modes {
    /// The default resolution of the default 100 m track: 500/10/300.
    fn default() -> Self {
        Modes {
            rail: Auto::Value(500),
            slab: Auto::Value(SLAB_MODES),
            support: Auto::Value(300),
            auto_cutoff_hz: 2_500.0,
        }
    }
}

/// How the track's internal forces are evaluated at each step (results agree to rounding).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackOperator {
    /// Structure-exploiting evaluation (default, fastest).
    #[default]
    Structured,
    /// Dense assembled matrices.
    Dense,
    /// Every fastener and mortar spring summed over all modes (the paper's equations
    /// literally; reference, slow).
    Direct,
}

/// The time-integration scheme. A run file may also say `"auto"` (or leave it out): the split
/// scheme, or Zhai's where the split scheme cannot run ([`Integrator::for_rail`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Zhai's explicit two-step method (the paper's): its step is capped by the system's
    /// highest frequency, which the rail's bending modes raise as NM².
    Zhai,
    /// Each coordinate's own bending, subgrade and slab stiffness and damping propagated in
    /// closed form over the step, the couplings (fasteners, mortar, vehicle, contacts)
    /// explicit: the step is capped by the couplings alone. The default.
    #[default]
    Split,
}

impl Integrator {
    /// The default scheme for a rail of beam theory `beam`: the split scheme propagates the
    /// Euler rail's diagonal bending stiffness EI (kπ/l)⁴ in closed form, which the Timoshenko
    /// rail's coupled 2 × 2 modal blocks are not, so that rail runs with Zhai's method.
    pub fn for_rail(beam: RailBeam) -> Integrator {
        match beam {
            RailBeam::Euler => Integrator::Split,
            RailBeam::Timoshenko => Integrator::Zhai,
        }
    }
}

/// Run control: speed, time step, positions, recording window and observation points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunControl {
    /// Vehicle speed (km/h). Default 300.
    pub speed_kmh: f64,
    /// Time step Δt (s), or `"auto"` = `dt_safety` × the stability limit of the scheme
    /// (default; the paper's step is 1e-4).
    #[serde(alias = "dt")]
    pub dt_s: Auto<f64>,
    /// Fraction of the stability limit used by `dt_s = "auto"`, in (0, 1]. Default 0.8: the
    /// limits are computed with the contacts linearised at twice the static wheel load, and the
    /// split scheme's observed blow-up lies 1.11–1.46 × above its reported limit, so 0.8 keeps
    /// at least 1.39 × between the step and the observed blow-up for both schemes.
    pub dt_safety: f64,
    /// Modal truncation. Default: the resolution of [`Modes::resolving`] for the track.
    pub modes: Modes,
    /// Position of the trailing wheelset at t = 0 (m). Default 1.
    pub start_rear_wheel_m: f64,
    /// The run ends when the leading wheelset reaches this position (m). Default 80.
    pub end_front_wheel_m: f64,
    /// Vehicle-channel metrics are taken while the leading wheelset is between these two
    /// positions (m). Default [40, 80].
    pub window_front_wheel_m: [f64; 2],
    /// Duration of the raised-cosine fade-in of the irregularity (s). Default 0.1.
    pub fade_in_s: f64,
    /// Observation points of the rail, slab and support channels (m). Default (null): mid-track
    /// and the centre of each defect.
    pub observe_at_m: Option<Vec<f64>>,
    /// Gravitational acceleration g (m/s²). Default 9.81.
    pub gravity_m_s2: f64,
    /// Evaluation of the track forces. Default `structured`.
    pub track_operator: TrackOperator,
    /// Time-integration scheme. Default: [`Integrator::for_rail`] of the track's rail (`split`
    /// for the Euler rail). Always written, so that every record says which scheme ran.
    pub integrator: Integrator,
}

impl Default for RunControl {
    fn default() -> Self {
        RunControl {
            speed_kmh: 300.0,
            dt_s: Auto::Auto,
            dt_safety: 0.8,
            modes: Modes::default(),
            start_rear_wheel_m: 1.0,
            end_front_wheel_m: 80.0,
            window_front_wheel_m: [40.0, 80.0],
            fade_in_s: 0.1,
            observe_at_m: None,
            gravity_m_s2: 9.81,
            track_operator: TrackOperator::Structured,
            integrator: Integrator::Split,
        }
    }
}

impl RunControl {
    /// Speed in m/s.
    pub fn speed_m_s(&self) -> f64 {
        self.speed_kmh / 3.6
    }
}

/// Every parameter of one run, fully resolved. SI units (speed in km/h where the name says so).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunParams {
    /// The vehicle (used when `load.kind = "vehicle"`).
    pub vehicle: Vehicle,
    /// What loads the rail.
    pub load: Load,
    /// The track.
    pub track: Track,
    /// Rail irregularity.
    pub irregularity: Irregularity,
    /// Run control.
    pub run: RunControl,
}

impl Default for RunParams {
    fn default() -> Self {
        RunParams {
            vehicle: Vehicle::default(),
            load: Load::Vehicle,
            track: Track::default(),
            irregularity: Irregularity::default(),
            run: RunControl::default(),
        }
    }
}

/// Which numerics a run file states itself (the others take the default resolution of its
/// track).
#[derive(Debug, Clone, Copy, Default)]
struct StatedNumerics {
    integrator: bool,
    /// `run.modes.rail`, `.slab`, `.support`.
    modes: [bool; 3],
}

impl StatedNumerics {
    /// What the run-file object `value` states; `"integrator": "auto"` counts as not stated and
    /// is taken out of `value` (the scheme field holds a resolved scheme only).
    fn of(value: &mut Value) -> StatedNumerics {
        let Some(run) = value.get_mut("run").and_then(Value::as_object_mut) else {
            return StatedNumerics::default();
        };
        if run.get("integrator").and_then(Value::as_str) == Some("auto") {
            run.remove("integrator");
        }
        let modes = run.get("modes");
        let has = |k: &str| modes.and_then(|m| m.get(k)).is_some();
        StatedNumerics {
            integrator: run.contains_key("integrator"),
            modes: [has("rail"), has("slab"), has("support")],
        }
    }
}

/// Highest accepted run speed (km/h): well above any rail vehicle, low enough that every
/// derived length and time stays representable.
pub const MAX_SPEED_KMH: f64 = 1000.0;

/// Largest accepted magnitude of a physical parameter (SI units); the largest default is a
/// Young's modulus of 2e11 Pa.
pub const MAX_MAGNITUDE: f64 = 1e20;

/// Names of the bundled presets.
pub const PRESETS: [&str; 2] = ["paper", "crh2"];

/// Realistic CRH2 primary damping per axle box (N s/m) used by the `crh2` preset.
pub const CRH2_PRIMARY_DAMPING_N_S_PER_M: f64 = 2.0e4;

impl RunParams {
    /// A bundled preset: `paper` (Tables 1–2 as printed) or `crh2` (the same with the primary
    /// damping corrected to 2.0e4 N s/m per axle box, the order of real CRH2 dampers; the
    /// paper's 1.02e6 N s/m would nearly lock the primary suspension).
    pub fn preset(name: &str) -> Result<RunParams> {
        let mut p = RunParams::default();
        match name {
            "paper" => {}
            "crh2" => p.vehicle.primary_damping_n_s_per_m = CRH2_PRIMARY_DAMPING_N_S_PER_M,
            other => {
                return Err(Error::invalid(
                    "preset",
                    other,
                    format!("unknown preset; choose one of {}", PRESETS.join(", ")),
                ))
            }
        }
        Ok(p)
    }

    /// Reads a run file: a JSON object with an optional `"preset"` (default `paper`) whose other
    /// members override the preset's fields (objects merge recursively, anything else replaces).
    pub fn from_json_file(path: &Path) -> Result<RunParams> {
        let text = crate::store::read_text_capped(path, crate::store::MAX_INPUT_FILE_BYTES)?;
        Self::from_json_str(&text, &path.display().to_string())
    }

    /// Like [`RunParams::from_json_file`] from a string; `origin` names the source in errors.
    pub fn from_json_str(text: &str, origin: &str) -> Result<RunParams> {
        let value: Value = serde_json::from_str(text).map_err(|e| Error::Parse {
            file: origin.to_string(),
            path: format!("line {} column {}", e.line(), e.column()),
            reason: format!("not valid JSON: {e}"),
        })?;
        Self::from_overrides(value, origin)
    }

    /// Resolves a JSON object of `preset` + overrides into parameters (not yet validated).
    pub fn from_overrides(mut value: Value, origin: &str) -> Result<RunParams> {
        let obj = value.as_object_mut().ok_or_else(|| Error::Parse {
            file: origin.to_string(),
            path: "(top level)".into(),
            reason: "a run file must be a JSON object".into(),
        })?;
        let preset = match obj.remove("preset") {
            None => "paper".to_string(),
            Some(Value::String(s)) => s,
            Some(other) => {
                return Err(Error::Parse {
                    file: origin.to_string(),
                    path: "preset".into(),
                    reason: format!("expected a preset name string, got {other}"),
                })
            }
        };
        let base = RunParams::preset(&preset).map_err(|e| Error::Parse {
            file: origin.to_string(),
            path: "preset".into(),
            reason: e.to_string(),
        })?;
        let stated = StatedNumerics::of(&mut value);
        let mut merged = serde_json::to_value(&base).expect("parameters serialise");
        merge_json(&mut merged, value);
        let mut p = Self::from_resolved_value(merged, origin)?;
        p.resolve_default_numerics(stated);
        Ok(p)
    }

    /// Gives the numerics a run file left to the engine their values for this run's track:
    /// the scheme by the rail ([`Integrator::for_rail`]) and the mode counts by
    /// [`Modes::resolving`]; `dt_s` stays `"auto"` unless given (the run records the step it
    /// resolves to). What is resolved here is what every output records.
    fn resolve_default_numerics(&mut self, stated: StatedNumerics) {
        let default = Modes::resolving(&self.track);
        let r = &mut self.run;
        if !stated.integrator {
            r.integrator = Integrator::for_rail(self.track.rail.beam);
        }
        let [rail, slab, support] = stated.modes;
        if !rail {
            r.modes.rail = default.rail;
        }
        if !slab {
            r.modes.slab = default.slab;
        }
        if !support {
            r.modes.support = default.support;
        }
    }

    /// Sets the paper's numerics: Zhai's method, NM/NMS/NMSS = 200/10/200, Δt = 1e-4 s (the run
    /// file's `"run": {"integrator": "zhai", "dt_s": 1e-4, "modes": {"rail": 200, "slab": 10,
    /// "support": 200}}`), and the paper's quadrature of the mortar: a `continuous` mortar
    /// becomes `discrete` with Δl = vΔt (`"track": {"mortar": {"model": "discrete"}}`; the
    /// traditional model and a stated `discrete` unit stay as they are). They give the paper's
    /// results, not converged ones (docs/validation.md §5).
    pub fn set_paper_numerics(&mut self) {
        if self.track.mortar.model == MortarModel::Continuous {
            self.track.mortar.model = MortarModel::Discrete;
            self.track.mortar.unit_length_m = Auto::Auto;
        }
        self.run.integrator = Integrator::Zhai;
        self.run.dt_s = Auto::Value(1e-4);
        self.run.modes = Modes {
            auto_cutoff_hz: self.run.modes.auto_cutoff_hz,
            ..Modes::paper()
        };
    }

    /// Deserialises a complete parameter object, reporting the path of the first bad field.
    pub fn from_resolved_value(value: Value, origin: &str) -> Result<RunParams> {
        serde_path_to_error::deserialize(value).map_err(|e| Error::Parse {
            file: origin.to_string(),
            path: e.path().to_string(),
            reason: e.inner().to_string(),
        })
    }

    /// The resolved parameters as JSON (what every output records).
    pub fn to_json(&self) -> Value {
        serde_json::to_value(self).expect("parameters serialise")
    }

    /// Distance from the trailing to the leading wheelset of the whole train (m).
    pub fn wheel_span_m(&self) -> f64 {
        match self.load {
            Load::Vehicle => {
                let v = &self.vehicle;
                (v.cars - 1) as f64 * v.car_spacing_m + v.bogie_centre_distance_m + v.wheelbase_m
            }
            Load::MovingForce { .. } => 0.0,
        }
    }

    /// Resolves and validates the parameters into the spec the engine runs: see
    /// [`crate::run_spec`].
    pub fn resolve(&self) -> Result<crate::run_spec::RunSpec> {
        crate::run_spec::RunSpec::resolve(self)
    }
}

/// Formats a position for a channel name: `50` → `50m`, `48.375` → `48_375m`.
pub fn position_label(x: f64) -> String {
    let s = format!("{x:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    format!("{}m", s.replace('.', "_"))
}

/// Merges `patch` into `base`: objects merge member by member, anything else replaces.
pub fn merge_json(base: &mut Value, patch: Value) {
    match (base, patch) {
        (Value::Object(b), Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, p) => *slot = p,
    }
}
