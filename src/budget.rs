//! Resource estimate of one run, computed from its parameters alone (closed forms, nothing
//! assembled or allocated), and the budget a run must fit in.
//!
//! Every run is checked against [`Budget::HARD`] when its parameters are validated, so no input
//! reaches an allocation of terabytes (which aborts the process instead of failing the run).
//! `plan`, `simulate`, `run`, `dataset` and `slurm` check every point against
//! [`Budget::DEFAULT`] at plan time unless `--allow-large` is given, so that a campaign never
//! depends on one point not exhausting the machine.
//!
//! The estimate counts what the engine allocates: the track's dense stiffness and damping
//! matrices and their working copies (`n²` each for `n` generalised coordinates), the mortar
//! points with the slab and support mode values of a slab's points, a sampled irregularity's
//! grid with its FFT's scratch and plan, and the recorded histories (`steps + 1` samples of
//! every channel plus time and position) with what writing them as Parquet holds (their Arrow
//! copy, the encoded and the compressed pages, and each column's writer, also those of the
//! run's metrics columns). Its work is the static solve (`n³/3`) plus, per step, one
//! pass over the coordinates, the mortar points (times the slab modes), the fasteners and the
//! observation points (times the modes they read).
//!
//! `tests/run_budget.rs` runs differently shaped runs in a child process and checks the
//! estimate against the child's measured peak resident memory: an upper bound of it once the
//! process's fixed footprint is added, and not more than twice what the run adds to it.

use std::f64::consts::PI;
use std::fmt;

use crate::error::{Error, Result};
use crate::model::beam::SineModes;
use crate::model::irregularity::SpectralSample;
use crate::model::slab::FreeFreeModes;
use crate::model::track::mortar_bytes;
use crate::model::vehicle::DOF_PER_CAR;
use crate::params::{Auto, Base, IrregularitySource, Load, MortarModel, RunParams};

/// Dense `n × n` matrices of the track alive at once while a run is prepared (stiffness,
/// damping, their mass-scaled copies, the static solve's factor and a spare).
pub const DENSE_COPIES: f64 = 6.0;

/// Gauss–Legendre points per panel of the continuous mortar (as assembled).
const GAUSS_POINTS: f64 = crate::model::mortar::GAUSS_POINTS as f64;

/// Bytes per grid point of a sampled irregularity at its peak: the complex grid (16), the
/// FFT's scratch of the same length (16) and its plan's twiddle factors (at most 16, kept by
/// the process's planner); the real profile (8) is made after the scratch is freed.
const PROFILE_BYTES_PER_POINT: f64 = 48.0;

/// Copies of the recorded histories that writing them as Parquet holds at once (beside the
/// recorded values): the Arrow arrays, the encoded pages, and the compressed pages kept until
/// the row group closes (zstd hardly shrinks noisy floats, so counted at full size).
pub const WRITE_COPIES: f64 = 3.0;

/// State of one column's Parquet writer (encoders, statistics, page and index builders); about
/// 3.4 KB measured per histories column and 6.6 KB per metrics-table column.
const COLUMN_BYTES: f64 = 8192.0;

/// Metrics-table columns per recorded channel (max, min, peak, rms, std).
const METRICS_PER_CHANNEL: f64 = 5.0;

/// The allocator's share on top of the counted bytes (size classes, fragmentation): measured
/// peaks exceed the counted allocations by up to 2 %, so 5 % keeps the estimate an upper bound.
const ALLOCATOR_MARGIN: f64 = 1.05;

/// The most memory (bytes) and work (operations) one run may take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// Memory (bytes).
    pub bytes: f64,
    /// Work (arithmetic operations, counted as described in the module doc).
    pub work: f64,
}

impl Budget {
    /// Without `--allow-large`: 2 GiB and 10¹² operations per run (the paper's baseline is
    /// estimated at 26 MB, 20 MB measured at its peak, and 9 × 10⁸ operations).
    pub const DEFAULT: Budget = Budget {
        bytes: 2.0 * GIB,
        work: 1e12,
    };
    /// With `--allow-large`, and the limit no run ever passes: 64 GiB and 10¹⁴ operations.
    pub const HARD: Budget = Budget {
        bytes: 64.0 * GIB,
        work: 1e14,
    };

    /// [`Budget::HARD`] with `--allow-large`, else [`Budget::DEFAULT`].
    pub fn new(allow_large: bool) -> Budget {
        if allow_large {
            Budget::HARD
        } else {
            Budget::DEFAULT
        }
    }
}

const GIB: f64 = (1u64 << 30) as f64;

/// What one run will take, estimated from its parameters. Counts are reals so that absurd
/// inputs (a unit length of 1e-30 m) give huge numbers instead of overflowing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Generalised coordinates of the track.
    pub track_dof: f64,
    /// Generalised coordinates of the vehicle (0 for a moving force).
    pub vehicle_dof: f64,
    /// Mortar points (discrete springs or quadrature points; 0 for the traditional model).
    pub mortar_points: f64,
    /// Modes of a full slab.
    pub slab_modes: f64,
    /// Memory of the mortar points and their mode values (bytes; see
    /// [`crate::model::track::mortar_bytes`]).
    pub mortar_bytes: f64,
    /// Fasteners.
    pub fasteners: f64,
    /// Time step (s): the given one, or for `"auto"` `dt_safety × 2/ω` of the highest rail
    /// mode: for Zhai's method an upper bound of the engine's choice (the system's highest
    /// frequency is at least that mode's), so the steps below are then a lower bound. The
    /// split scheme's step is not capped by the rail modes and is larger (7.5e-5 s against
    /// this 2.1e-5 s at NM 500 on 100 m), so for it the steps are overcounted; every auto run
    /// is checked again at its resolved step.
    pub dt_s: f64,
    /// Integration steps.
    pub steps: f64,
    /// Recorded channels (vehicle and observation points).
    pub channels: f64,
    /// Bytes of the recorded histories: `(steps + 1) × (channels + 2) × 8` (also about the
    /// size of the run's `--histories` file before compression).
    pub histories_bytes: f64,
    /// Memory of the recorded histories and of writing them and the run's metrics: the
    /// histories and [`WRITE_COPIES`] more, and a writer state per column of the histories
    /// file and of the metrics table.
    pub output_bytes: f64,
    /// Memory (bytes).
    pub bytes: f64,
    /// Work (operations).
    pub work: f64,
    /// Grid points of a sampled irregularity profile (0 for none or a CSV profile).
    pub profile_points: f64,
}

/// Number of modes of the auto truncation of a slab (the engine probes the first 60).
const SLAB_PROBE: usize = 60;

fn mode_count(n: Auto<usize>, auto: impl FnOnce() -> usize) -> f64 {
    match n {
        Auto::Value(n) => n as f64,
        Auto::Auto => auto() as f64,
    }
}

impl Estimate {
    /// The estimate for validated-looking parameters (every field finite; other fields are
    /// not relied on).
    pub fn of(p: &RunParams) -> Estimate {
        let t = &p.track;
        let r = &p.run;
        let wc = 2.0 * PI * r.modes.auto_cutoff_hz;
        let rail_beam = |count| {
            SineModes::new(
                t.length_m,
                t.rail.mass_per_m_kg,
                t.rail.youngs_modulus_pa * t.rail.second_moment_m4,
                count,
            )
        };
        let nm = mode_count(r.modes.rail, || rail_beam(0).count_below(0.0, wc));
        let nms = mode_count(r.modes.slab, || {
            let probe = FreeFreeModes::new(
                t.slab.length_m,
                t.slab.mass_kg,
                t.slab.flexural_rigidity_n_m2,
                SLAB_PROBE,
            );
            (0..SLAB_PROBE)
                .take_while(|&n| probe.omega2(n).sqrt() <= wc)
                .count()
                .max(2)
        });
        let rigid = t.mortar.model == MortarModel::Traditional || t.support.base == Base::Rigid;
        let support_beam = SineModes::new(
            t.length_m,
            t.support.mass_per_m_kg,
            t.support.flexural_rigidity_n_m2,
            0,
        );
        let nmss = if rigid {
            0.0
        } else {
            mode_count(r.modes.support, || {
                support_beam.count_below(
                    t.support.subgrade_stiffness_n_per_m2 / t.support.mass_per_m_kg,
                    wc,
                )
            })
        };
        // Slabs as laid: full ones from x = 0 and a last one cut to fit, with
        // `2 + round((NMS − 2) rest/L_s)` modes.
        let full = (t.length_m / t.slab.length_m + 1e-9).floor();
        let rest = t.length_m - full * t.slab.length_m;
        let cut = rest > 1e-6;
        let cut_modes = if cut {
            2.0 + ((nms - 2.0) * rest / t.slab.length_m).round()
        } else {
            0.0
        };
        let slabs = full + if cut { 1.0 } else { 0.0 };
        let track_dof = nm + full * nms + cut_modes + nmss;
        let vehicle_dof = match p.load {
            Load::Vehicle => (DOF_PER_CAR * p.vehicle.cars.max(1)) as f64,
            Load::MovingForce { .. } => 0.0,
        };
        let speed = r.speed_m_s();
        let dt_s = match r.dt_s {
            Auto::Value(dt) => dt,
            Auto::Auto => {
                let omega = rail_beam(0).bending_omega2(nm.max(1.0) as usize).sqrt();
                r.dt_safety * 2.0 / omega
            }
        };
        let (mortar_points, points_per_slab) = match t.mortar.model {
            MortarModel::Traditional => (0.0, 0.0),
            MortarModel::Discrete => {
                let dl = match t.mortar.unit_length_m {
                    Auto::Value(dl) => dl,
                    Auto::Auto => speed * dt_s,
                };
                let units = |len: f64| (len / dl).round().max(1.0);
                let per_slab = units(t.slab.length_m);
                let total = full * per_slab + if cut { units(rest) } else { 0.0 };
                (total, per_slab)
            }
            MortarModel::Continuous => {
                // Panels no longer than 3/k_max (k_max: the highest slab and support
                // wavenumbers), at most 0.5 m, plus one cut per defect edge.
                let beta = (nms + 0.5) * PI / t.slab.length_m;
                let k_max = beta + support_beam.wavenumber(nmss as usize);
                let panel = (3.0 / k_max.max(1e-9)).min(0.5);
                let per_slab = (t.slab.length_m / panel).ceil() + 2.0 * t.defects.len() as f64;
                let panels =
                    slabs * (t.slab.length_m / panel).ceil() + 2.0 * t.defects.len() as f64;
                (GAUSS_POINTS * panels, GAUSS_POINTS * per_slab)
            }
        };
        // Fasteners at d/2 + i d below the track length.
        let fasteners = (t.length_m / t.fastener.spacing_m - 0.5).ceil().max(0.0);
        let front0 = r.start_rear_wheel_m + p.wheel_span_m();
        let steps = ((r.end_front_wheel_m - front0) / (speed * dt_s))
            .ceil()
            .max(0.0);
        let points = match &r.observe_at_m {
            Some(x) => x.len(),
            None => 1 + t.defects.len(),
        } as f64;
        let per_point = if rigid { 4.0 } else { 5.0 };
        let vehicle_channels = if vehicle_dof > 0.0 { 4.0 } else { 0.0 };
        let channels = vehicle_channels + per_point * points;
        let histories_bytes = (steps + 1.0) * (channels + 2.0) * 8.0;
        let columns = (channels + 2.0) + METRICS_PER_CHANNEL * channels;
        let output_bytes = (1.0 + WRITE_COPIES) * histories_bytes + COLUMN_BYTES * columns;
        // A sampled irregularity: one inverse FFT of complex values on its grid, kept as reals
        // (see PROFILE_BYTES_PER_POINT).
        let irr = &p.irregularity;
        let profile_points = match irr.source {
            IrregularitySource::GermanLow | IrregularitySource::GermanHigh => {
                let (period, dx) =
                    SpectralSample::grid(irr.min_wavelength_m, irr.max_wavelength_m, t.length_m);
                period / dx
            }
            IrregularitySource::None | IrregularitySource::Csv => 0.0,
        };
        let mortar_memory =
            mortar_bytes(mortar_points, points_per_slab, nms as usize, nmss as usize);
        let n = track_dof + vehicle_dof;
        let bytes = ALLOCATOR_MARGIN
            * (8.0 * DENSE_COPIES * n * n
                + mortar_memory
                + 16.0 * fasteners
                + PROFILE_BYTES_PER_POINT * profile_points
                + output_bytes);
        // Each observation point reads the rail, slab and support mode values twice a step.
        let probes = 2.0 * points * (nm + nms + nmss);
        let work = n * n * n / 3.0 + steps * (n + mortar_points * nms + fasteners + probes);
        Estimate {
            track_dof,
            vehicle_dof,
            mortar_points,
            slab_modes: nms,
            mortar_bytes: mortar_memory,
            fasteners,
            dt_s,
            steps,
            channels,
            histories_bytes,
            output_bytes,
            bytes,
            work,
            profile_points,
        }
    }

    /// Refuses the run if it does not fit in `budget`, naming the parameter that costs most and
    /// what to change.
    pub fn check(&self, p: &RunParams, budget: &Budget) -> Result<()> {
        if self.bytes <= budget.bytes && self.work <= budget.work {
            return Ok(());
        }
        let n = self.track_dof + self.vehicle_dof;
        let dense = 8.0 * DENSE_COPIES * n * n;
        let mortar = self.mortar_bytes;
        let profile = PROFILE_BYTES_PER_POINT * self.profile_points;
        let output = self.output_bytes;
        let (path, value, advice): (&str, String, &str) = if profile > dense.max(mortar).max(output)
        {
            (
                "irregularity.min_wavelength_m",
                format!("{}", Shown(p.irregularity.min_wavelength_m)),
                "sample a narrower wavelength band (its grid has period/spacing points)",
            )
        } else if output >= dense && output >= mortar {
            if self.channels > 50.0 {
                (
                    "run.observe_at_m",
                    format!("({} points)", (self.channels / 5.0).round()),
                    "observe fewer points",
                )
            } else {
                (
                    "run.dt_s",
                    format!("{}", Shown(self.dt_s)),
                    "raise the time step or shorten the run",
                )
            }
        } else if mortar > dense {
            match (p.track.mortar.unit_length_m, p.track.mortar.model) {
                (Auto::Value(dl), MortarModel::Discrete) => (
                    "track.mortar.unit_length_m",
                    format!("{}", Shown(dl)),
                    "raise the mortar unit length",
                ),
                _ => (
                    "run.dt_s",
                    format!("{}", Shown(self.dt_s)),
                    "raise the time step (the mortar unit is v·dt) or give a fixed \
                     track.mortar.unit_length_m",
                ),
            }
        } else if self.vehicle_dof > self.track_dof {
            ("vehicle.cars", p.vehicle.cars.to_string(), "run fewer cars")
        } else if p.track.length_m / p.track.slab.length_m > 1000.0 {
            (
                "track.length_m",
                format!("{}", Shown(p.track.length_m)),
                "compute a shorter track",
            )
        } else {
            (
                "run.modes",
                format!("({} coordinates)", Shown(self.track_dof)),
                "state fewer run.modes.rail and .support (default 5 and 2 per metre of \
                 track) or compute a shorter track",
            )
        };
        let large = if *budget == Budget::HARD {
            "no run may exceed it".to_string()
        } else {
            format!(
                "or pass --allow-large to raise it to {} and {} operations",
                Bytes(Budget::HARD.bytes),
                Shown(Budget::HARD.work)
            )
        };
        Err(Error::Invalid {
            path: path.into(),
            value,
            reason: format!(
                "the run would need about {} of memory and {} operations ({self}), above the \
                 budget of {} and {} operations per run; {advice}, {large}",
                Bytes(self.bytes),
                Shown(self.work),
                Bytes(budget.bytes),
                Shown(budget.work)
            ),
        })
    }
}

impl fmt::Display for Estimate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} coordinates, {} mortar points, {} steps × {} channels",
            Shown(self.track_dof + self.vehicle_dof),
            Shown(self.mortar_points),
            Shown(self.steps),
            Shown(self.channels)
        )
    }
}

/// Checks `p` against `budget` (see [`Estimate::check`]).
pub fn check(p: &RunParams, budget: &Budget) -> Result<Estimate> {
    let e = Estimate::of(p);
    e.check(p, budget)?;
    Ok(e)
}

/// A count or quantity: whole numbers below a million as they are, else three digits and an
/// exponent.
pub struct Shown(pub f64);

impl fmt::Display for Shown {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        if x.abs() < 1e6 && (x == 0.0 || x.abs() >= 1e-3) {
            write!(f, "{}", (x * 1e3).round() / 1e3)
        } else {
            write!(f, "{x:.3e}")
        }
    }
}

/// A size in bytes with a binary unit (`1.5 GiB`).
pub struct Bytes(pub f64);

impl fmt::Display for Bytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const UNITS: [&str; 6] = ["B", "KiB", "MiB", "GiB", "TiB", "PiB"];
        let mut x = self.0;
        let mut u = 0;
        while x >= 1024.0 && u + 1 < UNITS.len() {
            x /= 1024.0;
            u += 1;
        }
        if u + 1 == UNITS.len() && x >= 1024.0 {
            return write!(f, "{:.3e} B", self.0);
        }
        write!(f, "{x:.1} {}", UNITS[u])
    }
}

/// Checks a run whose time step is `"auto"` again once the step is known (`dt_s`, s): its
/// plan-time estimate took the largest step the rail allows, so its mortar points (Δl = vΔt)
/// and steps may be many times more than counted. Called before the assembly at that step.
pub fn check_resolved(p: &RunParams, dt_s: f64, budget: &Budget) -> Result<()> {
    let mut resolved = p.clone();
    resolved.run.dt_s = Auto::Value(dt_s);
    Estimate::of(&resolved)
        .check(&resolved, budget)
        .map_err(|e| {
            let why = match e {
                Error::Invalid {
                    path,
                    value,
                    reason,
                } => format!("at it `{path}` = {value}: {reason}"),
                other => other.to_string(),
            };
            Error::invalid(
                "run.dt_s",
                "\"auto\"",
                format!("the stable time step is {dt_s:.3e} s, and {why}"),
            )
        })
}
