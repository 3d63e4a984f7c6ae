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
//! matrices and their working copies (`n²` each for `n` generalised coordinates) or, for a run
//! on the structured operator above `DENSE_ASSEMBLY_DOF` coordinates, which forms none, the
//! operator's pieces and work vectors (linear in n) and a bound of its support block, the mortar
//! points with the slab and support mode values of a slab's points, a sampled irregularity's
//! grid with its FFT's scratch and plan, and the recorded histories (`steps + 1` samples of
//! every channel plus time and position) with what writing them as Parquet holds (their Arrow
//! copy, the encoded and the compressed pages, and each column's writer, also those of the
//! run's metrics columns). Its work is the static solve (`n³/3`; above the dense size the
//! conjugate gradients and the stability limit's Lanczos iteration) plus, per step, one pass
//! over the coordinates, the mortar points (times the slab modes; above the dense size the
//! structured operator's transforms and bands instead), the fasteners and the observation
//! points (times the modes they read).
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
use crate::model::track::{mortar_bytes, DENSE_ASSEMBLY_DOF};
use crate::model::vehicle::DOF_PER_CAR;
use crate::params::{IrregularitySource, Load, MortarModel, RailBeam, RunParams, TrackOperator};
use crate::run_spec::{MortarUnit, RunSpec, TimeStep};

/// Dense `n × n` matrices of the track alive at once while a run is prepared (stiffness,
/// damping, the static solve's factor and a working copy), per assembly alive at once
/// ([`dense_copies`]).
pub const DENSE_COPIES: f64 = 4.0;

/// Dense `n × n` matrices alive at once while `spec` is prepared: [`DENSE_COPIES`], two more
/// on the dense operator (its forces hold their own K and C beside the track's), and all of it
/// twice over when the discrete mortar's unit follows an automatic step (the preparation then
/// assembles the track again at the stable step while the first assembly is alive).
pub fn dense_copies(spec: &RunSpec) -> f64 {
    let per_assembly = if spec.track_operator() == TrackOperator::Dense {
        DENSE_COPIES + 2.0
    } else {
        DENSE_COPIES
    };
    if spec.mortar_unit() == MortarUnit::FollowsStep
        && matches!(spec.time_step(), TimeStep::Auto { .. })
    {
        2.0 * per_assembly
    } else {
        per_assembly
    }
}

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
    /// Without `--allow-large`: 2 GiB and 10¹³ operations per run (the paper's baseline is
    /// estimated at 26 MB, 20 MB measured at its peak, and 9 × 10⁸ operations, which take
    /// 0.06 s: 1.5 × 10¹⁰ counted a second, so 10¹³ is about 11 min of one core; a whole traverse
    /// of 2 km at the default numerics, counted at 3.9 × 10¹² at its step's lower bound, took
    /// 2.5 min, 2.6 × 10¹⁰ a second). That traverse fits; 3 km does not (its support block's
    /// bound, 2.9 GiB).
    pub const DEFAULT: Budget = Budget {
        bytes: 2.0 * GIB,
        work: 1e13,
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
    /// Time step the cost is counted at (s): the given one, or for `"auto"` a lower bound of
    /// the step the engine will resolve ([`auto_step_bounds`]), so that the steps, the mortar
    /// points of a unit `vΔt` and the work below are upper bounds (at NM 500 on 100 m with the
    /// split scheme 3.1e-5 s against the resolved 9.0e-5 s). Every auto run is checked again
    /// at its resolved step ([`check_resolved`]). For the cases the bounds are not derived for
    /// (Timoshenko rail; connected slabs under Zhai), `dt_safety × 2/ω` of the
    /// highest rail mode, as [`dt_upper_s`](Self::dt_upper_s).
    pub dt_s: f64,
    /// An upper bound of the step the run will use (s): the given one, or for `"auto"` the
    /// scheme's step at a Rayleigh quotient of its explicit part ([`auto_step_bounds`]). A
    /// measurement chain designed at this step is accepted at any smaller one (the solver's
    /// rate only rises), so the dataset planner checks its filters here.
    pub dt_upper_s: f64,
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
    /// Memory of the track's matrices (bytes): the dense K, C and their working copies
    /// ([`dense_copies`] of n × n), or on the structured path above
    /// [`DENSE_ASSEMBLY_DOF`](crate::model::track::DENSE_ASSEMBLY_DOF) coordinates its pieces
    /// (see [`Structured`]).
    pub track_bytes: f64,
    /// Memory (bytes).
    pub bytes: f64,
    /// Work (operations).
    pub work: f64,
    /// Grid points of a sampled irregularity profile (0 for none or a CSV profile).
    pub profile_points: f64,
}

impl Estimate {
    /// The estimate for a run (its mode counts, speed, step rule, mortar unit, positions and
    /// observation points as the spec resolved them).
    pub fn of(spec: &RunSpec) -> Estimate {
        let p = spec.params();
        let t = &p.track;
        let rail_beam = |count| {
            SineModes::new(
                t.length_m,
                t.rail.mass_per_m_kg,
                t.rail.youngs_modulus_pa * t.rail.second_moment_m4,
                count,
            )
        };
        let modes = spec.modes();
        let (nm, nms) = (modes.rail as f64, modes.slab as f64);
        let rigid = !spec.has_support_layer();
        let support_beam = SineModes::new(
            t.length_m,
            t.support.mass_per_m_kg,
            t.support.flexural_rigidity_n_m2,
            0,
        );
        let nmss = if rigid { 0.0 } else { modes.support as f64 };
        // Slabs as laid: full ones from x = 0 and a last one cut to fit.
        let (full, rest) = t.slab_layout();
        let cut = rest > 0.0;
        let cut_modes = if cut {
            t.cut_slab_modes(nms, rest)
        } else {
            0.0
        };
        let slabs = full + if cut { 1.0 } else { 0.0 };
        let track_dof = nm + full * nms + cut_modes + nmss;
        let vehicle_dof = match p.load {
            Load::Vehicle => (DOF_PER_CAR * p.vehicle.cars.max(1)) as f64,
            Load::MovingForce { .. } => 0.0,
        };
        let speed = spec.speed_m_s();
        let (dt_s, dt_upper_s) = match spec.time_step() {
            TimeStep::Fixed(dt) => (dt, dt),
            TimeStep::Auto { safety } => {
                let resolved = Resolved {
                    nm,
                    nms,
                    nmss,
                    rigid,
                    rest,
                };
                cached_auto_step_bounds(spec, &resolved).unwrap_or_else(|| {
                    let omega = rail_beam(0).bending_omega2(nm.max(1.0) as usize).sqrt();
                    let dt = safety * 2.0 / omega;
                    (dt, dt)
                })
            }
        };
        let (mortar_points, points_per_slab) = match t.mortar.model {
            MortarModel::Traditional => (0.0, 0.0),
            MortarModel::Discrete => {
                let Some(dl) = spec.mortar_unit().length_m(speed, dt_s) else {
                    unreachable!("the discrete mortar has a unit length")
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
        let front0 = spec.front_start_m();
        let steps = ((spec.front_end_m() - front0) / (speed * dt_s))
            .ceil()
            .max(0.0);
        let points = spec.observation_points().len() as f64;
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
        // Each observation point reads the rail, slab and support mode values twice a step.
        let probes = 2.0 * points * (nm + nms + nmss);
        let (track_bytes, static_work, step_work) = if structured_only(spec, track_dof) {
            let s = Structured::count(p, nm, nms, nmss, slabs, fasteners, n, vehicle_dof);
            (s.bytes, s.static_work, s.step_work + probes)
        } else {
            (
                8.0 * dense_copies(spec) * n * n,
                n * n * n / 3.0,
                n + mortar_points * nms + fasteners + probes,
            )
        };
        let bytes = ALLOCATOR_MARGIN
            * (track_bytes
                + mortar_memory
                + 16.0 * fasteners
                + PROFILE_BYTES_PER_POINT * profile_points
                + output_bytes);
        let work = static_work + steps * step_work;
        Estimate {
            track_dof,
            vehicle_dof,
            mortar_points,
            slab_modes: nms,
            mortar_bytes: mortar_memory,
            fasteners,
            dt_s,
            dt_upper_s,
            steps,
            channels,
            histories_bytes,
            output_bytes,
            track_bytes,
            bytes,
            work,
            profile_points,
        }
    }

    /// Refuses the run if it does not fit in `budget`, naming the parameter that costs most and
    /// what to change.
    pub fn check(&self, spec: &RunSpec, budget: &Budget) -> Result<()> {
        if self.bytes <= budget.bytes && self.work <= budget.work {
            return Ok(());
        }
        let p = spec.params();
        let dense = self.track_bytes;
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
            match (spec.mortar_unit(), p.track.mortar.model) {
                (MortarUnit::Fixed(dl), _) => (
                    "track.mortar.unit_length_m",
                    format!("{}", Shown(dl)),
                    "raise the mortar unit length",
                ),
                (_, MortarModel::Continuous) => (
                    "run.modes.slab",
                    format!("{}", Shown(self.slab_modes)),
                    "state fewer slab modes (the continuous mortar's quadrature points follow \
                     the highest slab mode)",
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
        } else if spec.track_operator() != TrackOperator::Structured
            && self.track_dof > DENSE_ASSEMBLY_DOF as f64
        {
            (
                "run.track_operator",
                format!("{:?}", spec.track_operator()).to_lowercase(),
                "the dense and direct operators hold the track's n × n matrices and factorise \
                 one; set run.track_operator = \"structured\" (the default, whose memory grows \
                 linearly with the track) or compute a shorter track",
            )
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
                "state fewer run.modes.rail and .support (their defaults grow with the \
                 track's length) or compute a shorter track",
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

/// Whether `p`'s track is assembled without its dense matrices: the structured operator (on
/// the Euler rail, the only one it takes) above [`DENSE_ASSEMBLY_DOF`] track coordinates.
fn structured_only(spec: &RunSpec, track_dof: f64) -> bool {
    spec.track_operator() == TrackOperator::Structured
        && spec.params().track.rail.beam == RailBeam::Euler
        && track_dof > DENSE_ASSEMBLY_DOF as f64
}

/// Copies of the support block (NMSS × NMSS) the structured path may hold at once: when its
/// mortar part's rank is too high for the subspace decomposition (above NMSS/4: long defects),
/// the block and the eigen-solver's vectors and working matrix; the subspace's own largest
/// blocks (NMSS × NMSS/2: basis, its orthonormal copy, their product and the Ritz vectors)
/// stay below that. A bound: short defects keep a rank of a few dozen and none of it.
const SUPPORT_BLOCK_COPIES: f64 = 3.0;

/// Lanczos vectors counted for the stability limit, at least, and per coordinate: its basis
/// starts at 30 or 60 and doubles until its stop rule holds. Above the dense size the rule is
/// on the top Ritz value (`crate::numerics::lanczos`), which stopped at 60 vectors at 1 and
/// 2 km of the default numerics (the residual rule before it needed 480 and 960: the top of
/// the explicit damping is a dense cluster there). Nothing bounds the doublings a priori, so
/// the count stays generous: the larger of 1 024 and n/16 (1 194 at 2 km).
const LANCZOS_VECTORS: (f64, f64) = (1024.0, 1.0 / 16.0);

/// Conjugate-gradient iterations per wheel counted for the static start (34–36 measured at
/// 600 m and 1 km of the default numerics, preconditioned by the track's block diagonal).
const CG_ITERATIONS: f64 = 200.0;

/// Largest oversampling of the structured operator's sine grid (nodes per mode).
const GRID_OVERSAMPLING_MAX: f64 = 4.0;

/// What the structured path holds and does above the dense size, counted from the
/// parameters: memory linear in the coordinates apart from the support block's bound
/// ([`SUPPORT_BLOCK_COPIES`]), the static start's conjugate gradients ([`CG_ITERATIONS`]) and
/// the stability limit's Lanczos iteration ([`LANCZOS_VECTORS`]), and one step's operations
/// (the grid at its largest oversampling).
struct Structured {
    bytes: f64,
    static_work: f64,
    step_work: f64,
}

impl Structured {
    #[allow(clippy::too_many_arguments)]
    fn count(
        p: &RunParams,
        nm: f64,
        nms: f64,
        nmss: f64,
        slabs: f64,
        fasteners: f64,
        n: f64,
        vehicle_dof: f64,
    ) -> Self {
        let t = &p.track;
        let slab_coords = slabs * nms;
        // The grid's nodes at an oversampling σ, and nodes under a slab (plus a window).
        let nodes = |sigma: f64| sigma * nm.max(nmss) + 64.0;
        let slab_nodes = |nodes: f64| t.slab.length_m * nodes / t.length_m + 32.0;
        // Memory at the largest oversampling.
        let (nodes_max, slab_nodes_max) = (
            nodes(GRID_OVERSAMPLING_MAX),
            slab_nodes(nodes(GRID_OVERSAMPLING_MAX)),
        );
        // Node arrays (inputs, accumulators, the transforms' scratch and plan) of the
        // operator's users at once (the run, the stability analysis, the static start).
        let grid = 3.0 * 16.0 * 8.0 * nodes_max;
        // Fastener windows (≤ 32 nodes a row) and the slab rows' bands (stiffness, damping).
        let rows = 8.0 * (32.0 * fasteners + 2.0 * slab_coords * slab_nodes_max);
        // Per-slab blocks (fasteners, mortar), the track model's mode values.
        let blocks = 8.0 * slabs * (4.0 * nms * nms + 2.0 * nms * (t.slab.length_m + 1.0));
        let support = 8.0 * SUPPORT_BLOCK_COPIES * nmss * nmss;
        // Lanczos basis, the static start's solutions and work vectors, the run's state.
        let lanczos = LANCZOS_VECTORS.0.max(LANCZOS_VECTORS.1 * n);
        let vectors = 8.0 * n * (lanczos + 64.0);
        let bytes = grid + rows + blocks + support + vectors;
        // One product with the operator: three DST pairs, the fastener and slab bands both
        // ways, the slab blocks, the low-rank corrections (rank counted from the defects'
        // length: a few modes per support half-wavelength over each), the diagonals; the grid
        // at the smallest oversampling, which the default numerics keep at 1 and 2 km (the
        // work is a count, the memory above a bound).
        let (nodes, slab_nodes) = (
            nodes(crate::numerics::sine_grid::MIN_OVERSAMPLING),
            slab_nodes(nodes(crate::numerics::sine_grid::MIN_OVERSAMPLING)),
        );
        let defects: f64 = t.defects.iter().map(|d| d.length_m).sum::<f64>()
            + t.voids.iter().map(|v| v.length_m).sum::<f64>();
        // The support velocity's own transform where a defect may make the mortar damping
        // not proportional.
        let transforms = if defects > 0.0 { 3.0 } else { 2.0 };
        let fft = transforms * 5.0 * nodes * nodes.log2();
        let rank = 8.0 + 4.0 * defects * nmss / t.length_m;
        let product = fft
            + 2.0 * 32.0 * fasteners
            + 4.0 * slab_coords * slab_nodes
            + 4.0 * slabs * nms * nms
            + 4.0 * 2.0 * rank.min(nmss) * nmss
            + 20.0 * n;
        let wheels = (vehicle_dof / DOF_PER_CAR as f64 * 4.0).max(1.0);
        // The static start, and the stability limit's products and re-orthogonalisation.
        let static_work =
            wheels * CG_ITERATIONS * (product + 20.0 * n) + lanczos * (product + 4.0 * lanczos * n);
        // The step: the product, the split step and the wheels' modes and contacts.
        let step_work = product + 20.0 * n + 8.0 * wheels * nm;
        Structured {
            bytes,
            static_work,
            step_work,
        }
    }
}

/// Checks `spec` against `budget` (see [`Estimate::check`]).
pub fn check(spec: &RunSpec, budget: &Budget) -> Result<Estimate> {
    let e = Estimate::of(spec);
    e.check(spec, budget)?;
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
pub fn check_resolved(spec: &RunSpec, dt_s: f64, budget: &Budget) -> Result<()> {
    let resolved = spec.at_step(dt_s);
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

/// Cap on the step the plan-time bounds of an automatic step assume for the mortar unit
/// `Δl = vΔt` (s). The bound on the explicit frequencies grows with Δl; with Δl taken at this
/// step, a run whose step resolves below it has its step bounded from below as computed, and a
/// run whose step resolves above it takes fewer steps than the bound anyway.
const STEP_CAP_S: f64 = 1e-3;

/// The static contact load of a wheel relative to its car's nominal load lies within
/// `[1/NOMINAL_LOAD_SPREAD, NOMINAL_LOAD_SPREAD]` (the wheels of a car stand on a smooth rail
/// whose static slope differs by far less than this between them; `tests/run_budget.rs` checks
/// the static loads against it).
const NOMINAL_LOAD_SPREAD: f64 = 1.25;

/// Slab-mode shapes `X_n` normalised to `∫ X_n² dx = L` stay within |X_n| ≤ 2 (free ends: 2;
/// the rigid pitch: √3).
const SLAB_SHAPE_MAX: f64 = 2.0;

/// Mortar points per slab up to which the slab side of the mortar is bounded by the row sums
/// of its Gram matrix (above: by its trace, which needs no loop over the points).
const GRAM_POINTS_MAX: f64 = 4096.0;

/// Upper bound of `Σ_r w(x_r)² / ∫ m w² dx` over the fields `w = Σ_{k ≤ count} a_k sin(kπx/l)`
/// of a beam of mass `m` per metre and length `l`, for points `x_r` in (0, l) whose mirror
/// set `{x_r} ∪ {2l − x_r}` (on the circle of length 2l) is at least `sep` apart: w extends
/// to an odd, 2l-periodic field, so `2 Σ_r w(x_r)²` is its sum over the mirror set; with
/// `α = x/(2l)` it is a trigonometric polynomial of `2 count + 1` frequencies with
/// `Σ|c_n|² = Σ a_k²/2`, and the large sieve inequality (`Σ_r |S(α_r)|² ≤ (N − 1 + 1/δ)
/// Σ|c_n|²` for δ-separated points, δ = sep/(2l)) gives `Σ_r w(x_r)² ≤ (count + l/sep) Σ a_k²/2`,
/// against `∫ m w² = m l/2 Σ a_k²`. For evenly spaced points this is within 10 % of the largest
/// eigenvalue (an alias count of the sampled modes).
fn sieve(count: f64, length: f64, mass_per_m: f64, sep: f64) -> f64 {
    (count + length / sep) / (mass_per_m * length)
}

/// The separation of the mirror set of `xs` (sorted, in (0, l); see [`sieve`]).
fn mirror_separation(xs: &[f64], length: f64) -> f64 {
    let inner = xs.windows(2).map(|w| w[1] - w[0]);
    let ends = [2.0 * xs[0], 2.0 * (length - xs[xs.len() - 1])];
    inner.chain(ends).fold(f64::INFINITY, f64::min)
}

/// Largest eigenvalue of `M^{-1/2} A M^{-1/2}` for a small symmetric matrix.
fn top_eigenvalue(a: &nalgebra::DMatrix<f64>, mass: &nalgebra::DVector<f64>) -> f64 {
    let n = a.nrows();
    let s = nalgebra::DMatrix::from_fn(n, n, |i, j| a[(i, j)] / (mass[i] * mass[j]).sqrt());
    s.symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(0.0, f64::max)
}

/// Products up to which the fasteners' slab side is summed slab by slab (above: by the trace).
const GRAM_WORK_MAX: f64 = 1e8;

/// Slab modes up to which a slab's Gram matrix is formed and its eigenvalues found (above,
/// its trace bounds them).
const SLAB_MODES_EXACT: usize = 64;

/// Largest eigenvalue of `Σ_i w_i φ(x_i) φ(x_i)ᵀ / m` over a slab's modes `φ` (modal mass m)
/// for `count` points `x_i` (local, m) of weight `w_i` summing to `total`; by the trace,
/// `total · NMS · max φ_j²` with |φ_j| ≤ [`SLAB_SHAPE_MAX`], when the points or modes are too
/// many to sum.
fn slab_quotient(
    s: &FreeFreeModes,
    count: f64,
    total: f64,
    points: impl Iterator<Item = (f64, f64)>,
) -> f64 {
    let n = s.count();
    if n > SLAB_MODES_EXACT || count > GRAM_POINTS_MAX {
        return total * SLAB_SHAPE_MAX.powi(2) * n as f64 / s.mass_kg;
    }
    let mut gram = nalgebra::DMatrix::zeros(n, n);
    let mut phi = vec![0.0; n];
    for (x, w) in points {
        s.eval_into(x, &mut phi);
        for a in 0..n {
            for b in 0..n {
                gram[(a, b)] += w * phi[a] * phi[b];
            }
        }
    }
    top_eigenvalue(&gram, &nalgebra::DVector::from_element(n, s.mass_kg))
}

/// A spring between two sides whose own quotients (spring constant 1) are bounded by `x` and
/// `y`: `(a − b)² ≤ (1 + ε) a² + (1 + 1/ε) b²` at the best ε gives `(√x + √y)²`.
fn across(x: f64, y: f64) -> f64 {
    (x.sqrt() + y.sqrt()).powi(2)
}

/// The counts an automatic step's bounds need, as [`Estimate::of`] resolves them.
struct Resolved {
    nm: f64,
    nms: f64,
    nmss: f64,
    rigid: bool,
    /// Length of the last, cut slab (0 without one).
    rest: f64,
}

/// Parameters (serialised, irregularity aside) and their step bounds.
type Bounds = (String, Option<(f64, f64)>);

std::thread_local! {
    /// The last run's [`auto_step_bounds`], by its parameters apart from the irregularity
    /// (which they do not depend on): a campaign's seed sweep plans each point at the cost of
    /// one serialisation instead of the bounds' sums (about 2 ms at 100 m).
    static LAST_BOUNDS: std::cell::RefCell<Option<Bounds>> =
        const { std::cell::RefCell::new(None) };
}

/// [`auto_step_bounds`], reusing the last run's when its parameters differ only in the
/// irregularity.
fn cached_auto_step_bounds(spec: &RunSpec, c: &Resolved) -> Option<(f64, f64)> {
    let key = serde_json::to_string(&crate::solve::preparation_key(spec)).unwrap_or_default();
    LAST_BOUNDS.with(|cell| {
        if let Some((k, b)) = &*cell.borrow() {
            if *k == key {
                return *b;
            }
        }
        let b = auto_step_bounds(spec, c);
        *cell.borrow_mut() = Some((key, b));
        b
    })
}

/// Bounds `[lower, upper]` (s) of the step an automatic run resolves to, in closed form (the
/// engine finds it from the top eigenpairs of the assembled system; see
/// `crate::solve::stability`): the lower one from an upper bound of the explicit part's highest
/// frequency and damping rate, the upper one from a Rayleigh quotient of it. `None` for the
/// cases the bounds are not derived for (Timoshenko rail; connected slabs under Zhai's method).
///
/// The explicit part is the whole linearised system (track, vehicle, contacts at
/// `CONTACT_LOAD_MARGIN` times the static load) for Zhai's method, and without the coordinates'
/// own diagonal parts (rail and support bending, subgrade, slab modes) for the split scheme.
/// Its stiffness is a sum of positive semi-definite pieces, so its largest eigenvalue is at most
/// the sum of theirs (a spring between two sides by [`across`]): the fasteners and the mortar
/// points (the rail's and the support's side by [`sieve`], the slab side by
/// [`slab_quotient`]), the contacts (the rail side by [`sieve`] over the wheels, at
/// [`NOMINAL_LOAD_SPREAD`] times the nominal load), the vehicle (one car's exact top
/// eigenvalue), and for Zhai the largest diagonal part. Likewise its damping. The scheme's
/// stable step falls with both (checked in `tests/run_budget.rs` against the engine's resolved
/// steps), so the step at the two bounds is a lower bound of the step at every mode; the
/// engine's relief of the explicit damping by the diagonal parts only raises its limit.
/// Typically a third of the resolved step (3.1e-5 s against 9.0e-5 s at NM 500 on 100 m,
/// mostly from the fasteners' damping taken at the rail's highest modes). The upper bound is the
/// scheme's step for the quotient of one vector of the rail (the projection of a point load
/// at a wheel, or without a vehicle at the mid fastener: the quotient is `k Σ_j Y_j(x)²`),
/// undamped, and for Zhai at least the top rail mode's bending.
/// Unit length (m) at which the step bounds count the continuous mortar as discrete springs
/// ([`auto_step_bounds`]).
const CONTINUOUS_BOUND_UNIT_M: f64 = 1e-3;

fn auto_step_bounds(spec: &RunSpec, c: &Resolved) -> Option<(f64, f64)> {
    use crate::model::contact::Hertz;
    use crate::model::vehicle::VehicleModel;
    use crate::params::{JointModel, RailBeam};
    use crate::solve::integrator::{SplitStability, StableStep, Zhai};
    let p = spec.params();
    let t = &p.track;
    let r = &p.run;
    let zhai = spec.integrator() == crate::params::Integrator::Zhai;
    // The split scheme solves the joint springs implicitly and leaves them out of its explicit
    // part (`crate::solve::implicit_joints`), so connected slabs have the free slabs' bounds
    // there; Zhai's method has the joints in its explicit part, which the bounds do not count.
    if t.rail.beam == RailBeam::Timoshenko || (zhai && t.slab.joints.model == JointModel::Connected)
    {
        return None;
    }
    let l = t.length_m;
    let rail = SineModes::new(
        l,
        t.rail.mass_per_m_kg,
        t.rail.youngs_modulus_pa * t.rail.second_moment_m4,
        c.nm as usize,
    );
    let rho_s = t.slab.mass_kg / t.slab.length_m;
    // A full slab and the cut one (if any: `slab_layout` gives a rest of 0 without one), as laid.
    let pieces: Vec<FreeFreeModes> = [t.slab.length_m, c.rest]
        .into_iter()
        .filter(|&len| len > 0.0)
        .map(|len| {
            let n = if len < t.slab.length_m {
                t.cut_slab_modes(c.nms, len)
            } else {
                c.nms
            };
            FreeFreeModes::new(len, rho_s * len, t.slab.flexural_rigidity_n_m2, n as usize)
        })
        .collect();
    // Fasteners at d/2 + i d: the rail side by the sieve (the last one, if close to the end,
    // on its own), the slab side slab by slab.
    let d = t.fastener.spacing_m;
    let (kf, cf) = (t.fastener.stiffness_n_per_m, t.fastener.damping_n_s_per_m);
    let count = (l / d - 0.5).ceil().max(1.0);
    let last = (count - 0.5) * d;
    let m_r = t.rail.mass_per_m_kg;
    let own = |x: f64| rail.eval(x).iter().map(|a| a * a).sum::<f64>();
    let rail_side =
        sieve(c.nm, l, m_r, d.min(2.0 * (l - last))).min(sieve(c.nm, l, m_r, d) + own(last));
    let slabs = t.slab_count() as f64;
    let per_slab = (t.slab.length_m / d).ceil();
    let gram_work = slabs * per_slab * c.nms * c.nms;
    let fastener_slab = if gram_work <= GRAM_WORK_MAX {
        (0..slabs as usize)
            .map(|k| {
                let x0 = k as f64 * t.slab.length_m;
                let s = if k + 1 == slabs as usize && c.rest > 0.0 {
                    &pieces[pieces.len() - 1]
                } else {
                    &pieces[0]
                };
                let first = (x0 / d - 0.5).ceil().max(0.0);
                let sites = (((x0 + s.length_m) / d - 0.5).ceil().min(count) - first).max(0.0);
                let xs = (0..sites.min(GRAM_POINTS_MAX + 1.0) as usize)
                    .map(|i| ((first + i as f64 + 0.5) * d - x0, 1.0));
                slab_quotient(s, sites, sites, xs)
            })
            .fold(0.0, f64::max)
    } else {
        pieces
            .iter()
            .map(|s| per_slab * SLAB_SHAPE_MAX.powi(2) * s.count() as f64 / s.mass_kg)
            .fold(0.0, f64::max)
    };
    let fastener = across(rail_side, fastener_slab);
    let (mut k_up, mut c_up) = (kf * fastener, cf * fastener);
    // Mortar points at the unit length of a step at the cap (defects only weaken them: their
    // factors lie in [0, 1]).
    let (km, cm) = (t.mortar.stiffness_n_per_m2, t.mortar.damping_n_s_per_m2);
    // The continuous mortar is the exact integral, the limit of the discrete springs' sums
    // as Δl → 0; at `CONTINUOUS_BOUND_UNIT_M` those sums reproduce every mode product to
    // (k Δl)²/24 < 1e-4 (k ≤ 10 /m for the slab and support modes of the default resolutions),
    // far inside the bound's own slack (its step is about a third of the engine's).
    if t.mortar.model != MortarModel::Traditional {
        // (Not traditional, so no unit means the continuous mortar.)
        let dl = spec
            .mortar_unit()
            .length_m(spec.speed_m_s(), STEP_CAP_S)
            .unwrap_or(CONTINUOUS_BOUND_UNIT_M);
        // Per piece: its unit (the points' spacing, and their weight per N/m²) and its slab
        // side; points at the units' centres.
        let mut unit_min = f64::INFINITY;
        let mut unit_max: f64 = 0.0;
        let mut slab_side: f64 = 0.0;
        for s in &pieces {
            let units = (s.length_m / dl).round().max(1.0);
            let w = s.length_m / units;
            unit_min = unit_min.min(w);
            unit_max = unit_max.max(w);
            let xs =
                (0..units.min(GRAM_POINTS_MAX + 1.0) as usize).map(|i| ((i as f64 + 0.5) * w, w));
            slab_side = slab_side.max(slab_quotient(s, units, s.length_m, xs));
        }
        let support_side = if c.rigid {
            0.0
        } else {
            unit_max * sieve(c.nmss, l, t.support.mass_per_m_kg, unit_min)
        };
        let mortar = across(slab_side, support_side);
        k_up += km * mortar;
        c_up += cm * mortar;
    }
    // The vehicle, one car (cars do not act on each other), and its contacts.
    let hertz = Hertz::for_wheel_radius(p.vehicle.wheel_radius_m);
    let margin = crate::solve::system::CONTACT_LOAD_MARGIN;
    let kh = |load: f64| hertz.stiffness(hertz.compression(margin * load));
    let front0 = spec.front_start_m();
    let mut k_low: f64 = 0.0;
    if let Load::Vehicle = p.load {
        let car = crate::params::Vehicle {
            cars: 1,
            ..p.vehicle.clone()
        };
        let v = VehicleModel::assemble(&car, r.gravity_m_s2);
        let nominal = v.nominal_wheel_load();
        let mut xs: Vec<f64> = spec.wheel_offsets_m().iter().map(|a| front0 - a).collect();
        xs.sort_by(f64::total_cmp);
        let m_w = v
            .wheels
            .iter()
            .map(|w| v.mass[w.dof])
            .fold(f64::INFINITY, f64::min);
        let contacts = across(
            v.rails_per_wheelset / m_w,
            sieve(c.nm, l, m_r, mirror_separation(&xs, l)),
        );
        k_up +=
            top_eigenvalue(&v.stiffness, &v.mass) + kh(NOMINAL_LOAD_SPREAD * nominal) * contacts;
        c_up += top_eigenvalue(&v.damping, &v.mass);
        let kh_low = kh(nominal / NOMINAL_LOAD_SPREAD);
        k_low = xs.iter().map(|&x| kh_low * own(x)).fold(0.0, f64::max);
    } else {
        let mid = ((0.5 * l / d - 0.5).round().max(0.0) + 0.5) * d;
        if mid < l {
            k_low = kf * own(mid);
        }
    }
    if zhai {
        // The largest diagonal part: rail, slab and support modes (and the traditional
        // mortar's uniform springs on the slab modes).
        let mut diag_k = rail.bending_omega2(c.nm.max(1.0) as usize);
        let mut diag_c: f64 = 0.0;
        let trad = t.mortar.model == MortarModel::Traditional;
        for s in &pieces {
            let len = s.length_m;
            for j in 0..s.count() {
                let (kt, ct) = if trad {
                    (km * len, cm * len)
                } else {
                    (0.0, 0.0)
                };
                diag_k = diag_k.max(s.omega2(j) + kt / s.mass_kg);
                diag_c = diag_c.max((s.damping(j, t.slab.damping_ratio) + ct) / s.mass_kg);
            }
        }
        if !c.rigid {
            let sup = SineModes::new(
                l,
                t.support.mass_per_m_kg,
                t.support.flexural_rigidity_n_m2,
                0,
            );
            let m_f = t.support.mass_per_m_kg;
            diag_k = diag_k.max(
                sup.bending_omega2(c.nmss.max(1.0) as usize)
                    + t.support.subgrade_stiffness_n_per_m2 / m_f,
            );
            diag_c = diag_c.max(t.support.subgrade_damping_n_s_per_m2 / m_f);
        }
        k_up += diag_k;
        c_up += diag_c;
        k_low = k_low.max(rail.bending_omega2(c.nm.max(1.0) as usize));
    }
    let scheme: Box<dyn StableStep> = if zhai {
        Box::new(Zhai::default())
    } else {
        Box::new(SplitStability::new(Vec::new()))
    };
    let lower = r.dt_safety * scheme.stable_dt(k_up.sqrt(), c_up).min(STEP_CAP_S);
    let upper = r.dt_safety * scheme.stable_dt(k_low.sqrt(), 0.0);
    Some((lower, upper))
}
