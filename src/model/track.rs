//! The linear track: rail on discrete fasteners, free–free slabs, CA mortar, support layer on
//! subgrade, assembled once into `M ü + C u̇ + K u = f` over the generalised coordinates
//! `u = [rail modes q_k | slab modes T_n of every slab | support modes s_m]`.
//!
//! Rail and support coordinates are mass-normalised (modal mass 1); slab coordinates are the
//! paper's `T_n` with modal mass M (the slab's mass). Every spring layer enters as
//! `K += Σ_p k_p b_p b_pᵀ`, with `b_p` the mode values of the upper body minus those of the lower
//! body at the spring's position, so K and C are symmetric.

use nalgebra::{DMatrix, DVector};

use super::beam::SineModes;
use super::joint::{joints, SlabJoint};
use super::mortar::{MortarLayer, MortarPoint};
use super::slab::FreeFreeModes;
use super::void::VoidContact;
use crate::error::{Error, Result};
use crate::params::{MortarModel, RailBeam, Track};

/// Resolved modal truncation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ModeCounts {
    /// Rail modes NM.
    pub rail: usize,
    /// Modes of a full slab NMS (a cut slab gets proportionally fewer).
    pub slab: usize,
    /// Support-layer modes NMSS (unused on a rigid base).
    pub support: usize,
}

/// One slab of the track.
#[derive(Debug, Clone)]
pub struct SlabPiece {
    /// Left end (m).
    pub start_m: f64,
    /// Modes of this slab.
    pub modes: FreeFreeModes,
    /// Index of its first coordinate in `u`.
    pub dof0: usize,
}

impl SlabPiece {
    /// Right end (m).
    pub fn end_m(&self) -> f64 {
        self.start_m + self.modes.length_m
    }
}

/// A fastener and the slab it is tied to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastenerSite {
    /// Position (m).
    pub x_m: f64,
    /// Index into [`TrackModel::slabs`].
    pub slab: usize,
}

/// Which layer a probe reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// The rail.
    Rail,
    /// The track slab.
    Slab,
    /// The support layer.
    Support,
}

/// A linear read-out `Σ_i w_i u[offset + i]` of one layer at one position.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// First coordinate read.
    pub offset: usize,
    /// Weights (mode values at the position).
    pub weights: Vec<f64>,
}

impl Probe {
    /// The read-out of a coordinate vector (displacement, velocity or acceleration).
    pub fn read(&self, u: &[f64]) -> f64 {
        crate::numerics::kernels::dot(
            &self.weights,
            &u[self.offset..self.offset + self.weights.len()],
        )
    }
}

/// The assembled linear track.
#[derive(Debug, Clone)]
pub struct TrackModel {
    /// Computed length l (m).
    pub length_m: f64,
    /// Rail modes.
    pub rail: SineModes,
    /// Slabs, left to right.
    pub slabs: Vec<SlabPiece>,
    /// Support-layer modes; `None` on a rigid base.
    pub support: Option<SineModes>,
    /// First support coordinate.
    pub support_dof0: usize,
    /// Fasteners, left to right.
    pub fasteners: Vec<FastenerSite>,
    /// Fastener stiffness (N/m) and damping (N s/m).
    pub fastener_kc: (f64, f64),
    /// Mortar springs (or quadrature points) under each slab; empty for `traditional`.
    pub mortar_points: Vec<Vec<MortarPoint>>,
    /// Mortar treatment.
    pub mortar_model: MortarModel,
    /// Distributed mortar stiffness (N/m²) and damping (N s/m²) of the `traditional` model.
    pub traditional_mortar: (f64, f64),
    /// Subgrade stiffness (N/m²) and damping (N s/m²).
    pub subgrade: (f64, f64),
    /// Diagonal mass matrix.
    pub mass: DVector<f64>,
    /// Stiffness matrix; empty (0 × 0) when the track was assembled without its dense
    /// matrices ([`has_dense`](Self::has_dense)).
    pub stiffness: DMatrix<f64>,
    /// Damping matrix; empty (0 × 0) likewise.
    pub damping: DMatrix<f64>,
    /// The mortar points' cosine sums `Σ_p k_p cos(jπx_p/l)` (stiffness) and `Σ_p c_p
    /// cos(jπx_p/l)` (damping), j = 0..=2 NMSS: the support block's mortar part is their
    /// Gram `(a²/2) (s_{|i−j|} − s_{i+j+2})` over support modes i, j = 0..NMSS (Toeplitz minus
    /// Hankel; see [`add_mortar`]). Empty on a rigid base.
    pub support_mortar_sums: [Vec<f64>; 2],
    /// Without the dense matrices: the exact products of the slab–support block of K and of C
    /// with a few seeded random support vectors, from the mortar points' sums (what the
    /// structured operator checks its grid against instead of the block itself). Empty with
    /// them.
    pub coupling_probes: Vec<CouplingProbe>,
    /// The mortar springs' stiffness (N/m) and damping (N s/m) blocks on each slab's own
    /// modes, modes × modes: what the mortar adds to the slab's diagonal block of `stiffness`
    /// and `damping` (zero for `traditional`, whose uniform mortar is diagonal, see
    /// [`slab_diagonal`](Self::slab_diagonal)). The structured operator keeps them per slab.
    pub slab_mortar: Vec<[DMatrix<f64>; 2]>,
    /// Modal damping ratio ζ of the slabs' elastic modes.
    pub slab_damping_ratio: f64,
    /// Joints between adjacent slabs (empty for free slabs).
    pub joints: Vec<SlabJoint>,
    /// The mortar voids' unilateral contacts, in `track.voids` order (not in K and C: the
    /// linear track has them open).
    pub voids: Vec<VoidContact>,
    /// First of the Timoshenko rail's rotation coordinates (one per rail mode, after the
    /// support's; mass-normalised), `None` for the Euler rail.
    pub rail_rotation_dof0: Option<usize>,
}

/// Track coordinates up to which [`TrackModel::assemble_as`] forms the dense K and C for
/// every run. The paper's 100 m track at the default numerics (956 coordinates; every bundled
/// study) stays on them and their bits; above, a run on the structured operator assembles only
/// the structured pieces (memory linear in the track length instead of the 2 × 8n² bytes of K
/// and C, and the n³/3 of their factorisation: measured at 110 m, 1 060 coordinates, 0.31 s and
/// 15 MB against 0.35 s and 40 MB, at 400 m 0.62 s and 20 MB against 1.3 s and 357 MB).
pub const DENSE_ASSEMBLY_DOF: usize = 1000;

/// Which matrices [`TrackModel::assemble_as`] forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Matrices {
    /// The dense K and C and the structured pieces (what the dense and per-spring operators,
    /// the dense static start and the tests read).
    Dense,
    /// The structured pieces only, above [`DENSE_ASSEMBLY_DOF`] coordinates (up to it, as
    /// [`Matrices::Dense`]).
    Structured,
}

/// Seeded random support vectors the slab–support block is probed with when it is not formed
/// ([`TrackModel::coupling_probes`]).
pub const COUPLING_PROBES: usize = 2;

/// The exact products of the slab–support block with one support vector z.
#[derive(Debug, Clone, PartialEq)]
pub struct CouplingProbe {
    /// z: one value per support mode, uniform in [−1/2, 1/2) (seeded).
    pub support: Vec<f64>,
    /// `B z` over the slab coordinates (index: coordinate minus the first slab coordinate),
    /// for the stiffness (N/m) and the damping (N s/m) block B.
    pub products: [Vec<f64>; 2],
    /// The block's largest entry `|B_ij|` (stiffness, damping): the scale its products'
    /// errors are measured against (per unit of `‖z‖₂`).
    pub scale: [f64; 2],
}

/// A spring between two layers (or two slabs) in modal coordinates: force `k (wᵤ·u[oᵤ..] −
/// wₗ·u[oₗ..])` on the upper side, its reaction on the lower side; `K += k b bᵀ` with
/// `b = [wᵤ | −wₗ]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ModalSpring {
    /// First coordinate and mode values of the upper (or left) side.
    pub upper: (usize, Vec<f64>),
    /// First coordinate and mode values of the lower (or right) side; `None` for fixed ground.
    pub lower: Option<(usize, Vec<f64>)>,
    /// Stiffness (N/m, or N m/rad for a rotation spring).
    pub k: f64,
    /// Damping (N s/m, or N m s/rad).
    pub c: f64,
}

impl ModalSpring {
    /// Adds the spring's force to `out`: `out += b (k bᵀu + c bᵀv)`.
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64]) {
        use crate::numerics::kernels::{axpy, dot};
        let (o, w) = &self.upper;
        let (mut rel, mut relv) = (dot(w, &u[*o..*o + w.len()]), dot(w, &v[*o..*o + w.len()]));
        if let Some((ol, wl)) = &self.lower {
            rel -= dot(wl, &u[*ol..*ol + wl.len()]);
            relv -= dot(wl, &v[*ol..*ol + wl.len()]);
        }
        let f = self.k * rel + self.c * relv;
        axpy(f, w, &mut out[*o..*o + w.len()]);
        if let Some((ol, wl)) = &self.lower {
            axpy(-f, wl, &mut out[*ol..*ol + wl.len()]);
        }
    }

    /// Adds the force of the spring as a unilateral contact that closes once the extension
    /// `bᵀu` exceeds `gap` (m): `out += b (k (bᵀu − gap) + c bᵀv)` if closed; says whether it
    /// was.
    pub fn apply_beyond(&self, gap: f64, u: &[f64], v: &[f64], out: &mut [f64]) -> bool {
        use crate::numerics::kernels::{axpy, dot};
        let (o, w) = &self.upper;
        let mut rel = dot(w, &u[*o..*o + w.len()]);
        if let Some((ol, wl)) = &self.lower {
            rel -= dot(wl, &u[*ol..*ol + wl.len()]);
        }
        if rel <= gap {
            return false;
        }
        let mut relv = dot(w, &v[*o..*o + w.len()]);
        if let Some((ol, wl)) = &self.lower {
            relv -= dot(wl, &v[*ol..*ol + wl.len()]);
        }
        let f = self.k * (rel - gap) + self.c * relv;
        axpy(f, w, &mut out[*o..*o + w.len()]);
        if let Some((ol, wl)) = &self.lower {
            axpy(-f, wl, &mut out[*ol..*ol + wl.len()]);
        }
        true
    }

    /// Adds `k b bᵀ` to `k_mat` and `c b bᵀ` to `c_mat`.
    fn add_to(&self, k_mat: &mut DMatrix<f64>, c_mat: &mut DMatrix<f64>) {
        let mut sides = vec![(self.upper.0, self.upper.1.clone())];
        if let Some((o, w)) = &self.lower {
            sides.push((*o, w.iter().map(|x| -x).collect()));
        }
        for (target, g) in [(k_mat, self.k), (c_mat, self.c)] {
            if g == 0.0 {
                continue;
            }
            for (oi, wi) in &sides {
                for (oj, wj) in &sides {
                    for (j, b) in wj.iter().enumerate() {
                        for (i, a) in wi.iter().enumerate() {
                            target[(oi + i, oj + j)] += g * a * b;
                        }
                    }
                }
            }
        }
    }
}

/// Lays out the slabs of the track (docs/model.md §5): full slabs from x = 0 and a last slab cut to
/// fit with `2 + round((NMS − 2) L/L_s)` modes ([`Track::slab_layout`],
/// [`Track::cut_slab_modes`]): (start, length, modes) of each.
pub fn lay_slabs(track: &Track, nms: usize) -> Vec<(f64, f64, usize)> {
    let ls = track.slab.length_m;
    let (full, rest) = track.slab_layout();
    let full = full as usize;
    let mut out: Vec<(f64, f64, usize)> = (0..full).map(|i| (i as f64 * ls, ls, nms)).collect();
    if rest > 0.0 {
        let n = track.cut_slab_modes(nms as f64, rest) as usize;
        out.push((full as f64 * ls, rest, n));
    }
    out
}

impl TrackModel {
    /// Assembles the track with its dense matrices ([`Matrices::Dense`]). `unit_length_m` is
    /// the `discrete` mortar's Δl (ignored otherwise).
    pub fn assemble(track: &Track, counts: ModeCounts, unit_length_m: f64) -> Result<Self> {
        Self::assemble_as(track, counts, unit_length_m, Matrices::Dense)
    }

    /// Assembles the track, forming the dense K and C as `matrices` says.
    pub fn assemble_as(
        track: &Track,
        counts: ModeCounts,
        unit_length_m: f64,
        matrices: Matrices,
    ) -> Result<Self> {
        let l = track.length_m;
        let rail = SineModes::new(
            l,
            track.rail.mass_per_m_kg,
            track.rail.youngs_modulus_pa * track.rail.second_moment_m4,
            counts.rail,
        );
        let mut dof = counts.rail;
        let rho_s = track.slab.mass_kg / track.slab.length_m;
        let slabs: Vec<SlabPiece> = lay_slabs(track, counts.slab)
            .into_iter()
            .map(|(start, len, n)| {
                let piece = SlabPiece {
                    start_m: start,
                    modes: FreeFreeModes::new(
                        len,
                        rho_s * len,
                        track.slab.flexural_rigidity_n_m2,
                        n,
                    ),
                    dof0: dof,
                };
                dof += n;
                piece
            })
            .collect();
        let support = track.has_support_layer().then(|| {
            SineModes::new(
                l,
                track.support.mass_per_m_kg,
                track.support.flexural_rigidity_n_m2,
                counts.support,
            )
        });
        let support_dof0 = dof;
        let timoshenko = track.rail.beam == RailBeam::Timoshenko;
        let rail_rotation_dof0 =
            timoshenko.then(|| support_dof0 + support.as_ref().map_or(0, |s| s.count));
        let n = rail_rotation_dof0.map_or(
            support_dof0 + support.as_ref().map_or(0, |s| s.count),
            |r| r + rail.count,
        );

        let dense = matrices == Matrices::Dense || n <= DENSE_ASSEMBLY_DOF;
        let size = if dense { n } else { 0 };
        let mut mass = DVector::from_element(n, 1.0);
        let mut k = DMatrix::zeros(size, size);
        let mut c = DMatrix::zeros(size, size);
        for i in 0..size.min(rail.count) {
            k[(i, i)] = rail.bending_omega2(i + 1);
        }
        if let Some(r0) = rail_rotation_dof0.filter(|_| dense) {
            let r = &track.rail;
            let kga = r.shear_coefficient * r.shear_modulus_pa * r.area_m2;
            let rho_i = r.mass_per_m_kg / r.area_m2 * r.second_moment_m4;
            for i in 0..rail.count {
                let [qq, qr, rr] = rail.timoshenko_stiffness(i + 1, kga, rho_i);
                k[(i, i)] = qq;
                k[(i, r0 + i)] = qr;
                k[(r0 + i, i)] = qr;
                k[(r0 + i, r0 + i)] = rr;
            }
        }
        let zeta = track.slab.damping_ratio;
        for s in &slabs {
            for j in 0..s.modes.count() {
                let d = s.dof0 + j;
                mass[d] = s.modes.mass_kg;
                if dense {
                    k[(d, d)] = s.modes.mass_kg * s.modes.omega2(j);
                    c[(d, d)] = s.modes.damping(j, zeta);
                }
            }
        }
        if let Some(sup) = support.as_ref().filter(|_| dense) {
            let m = track.support.mass_per_m_kg;
            for j in 0..sup.count {
                let d = support_dof0 + j;
                k[(d, d)] =
                    sup.bending_omega2(j + 1) + track.support.subgrade_stiffness_n_per_m2 / m;
                c[(d, d)] = track.support.subgrade_damping_n_s_per_m2 / m;
            }
        }

        // Mortar (voids are defects without contact; their contact springs follow below).
        let mortar_defects = track.mortar_defects();
        let layer = MortarLayer {
            stiffness_n_per_m2: track.mortar.stiffness_n_per_m2,
            damping_n_s_per_m2: track.mortar.damping_n_s_per_m2,
            defects: &mortar_defects,
        };
        let beta_max = slabs
            .iter()
            .flat_map(|s| s.modes.beta.iter().copied())
            .fold(0.0, f64::max);
        let k_max = beta_max + support.as_ref().map_or(0.0, |s| s.wavenumber(s.count));
        let max_panel = (3.0 / k_max.max(1e-9)).min(0.5);
        if track.mortar.model == MortarModel::Discrete {
            // Δl = v·Δt comes from the stability limit when Δt is "auto", after the parameters
            // were checked: refuse a unit that would need more memory than any run may hold,
            // rather than abort on the allocation.
            let units: Vec<f64> = slabs
                .iter()
                .map(|s| (s.modes.length_m / unit_length_m).round().max(1.0))
                .collect();
            let total: f64 = units.iter().sum();
            let per_slab = units.iter().copied().fold(0.0, f64::max);
            let nsup = support.as_ref().map_or(0, |s| s.count);
            let bytes = mortar_bytes(total, per_slab, counts.slab, nsup);
            if bytes.is_nan() || bytes > crate::budget::Budget::HARD.bytes {
                return Err(Error::invalid(
                    "track.mortar.unit_length_m",
                    unit_length_m,
                    format!(
                        "the mortar would need {total:.3e} points (about {}); give a longer \
                         unit length or a larger time step",
                        crate::budget::Bytes(bytes)
                    ),
                ));
            }
        }
        let mortar_points: Vec<Vec<MortarPoint>> = slabs
            .iter()
            .map(|s| {
                let len = s.modes.length_m;
                match track.mortar.model {
                    MortarModel::Traditional => {
                        for j in (0..s.modes.count()).filter(|_| dense) {
                            let dd = s.dof0 + j;
                            k[(dd, dd)] += layer.stiffness_n_per_m2 * len;
                            c[(dd, dd)] += layer.damping_n_s_per_m2 * len;
                        }
                        Vec::new()
                    }
                    MortarModel::Discrete => layer.discrete(s.start_m, len, unit_length_m),
                    MortarModel::Continuous => layer.continuous(s.start_m, len, max_panel),
                }
            })
            .collect();
        let voids = void_contacts(
            track,
            &slabs,
            &mortar_points,
            support.as_ref(),
            support_dof0,
        );
        let mortar = add_mortar(
            dense.then_some([&mut k, &mut c]),
            &slabs,
            &mortar_points,
            support.as_ref(),
            support_dof0,
        );
        // Fasteners: rail minus slab at each fastener.
        let d = track.fastener.spacing_m;
        let fasteners: Vec<FastenerSite> = (0..)
            .map(|i| 0.5 * d + i as f64 * d)
            .take_while(|&x| x < l)
            .map(|x| FastenerSite {
                x_m: x,
                slab: slabs
                    .iter()
                    .position(|s| x < s.end_m())
                    .unwrap_or(slabs.len() - 1),
            })
            .collect();
        let fastener_kc = (
            track.fastener.stiffness_n_per_m,
            track.fastener.damping_n_s_per_m,
        );
        let starts: Vec<f64> = slabs.iter().map(|s| s.start_m).collect();
        let joints = joints(track, &starts);
        if dense {
            add_fasteners(&mut k, &mut c, &rail, &slabs, &fasteners, fastener_kc);
            for spring in joint_springs(&slabs, &joints) {
                spring.add_to(&mut k, &mut c);
            }
        }
        let finite = |x: &[f64]| x.iter().all(|v| v.is_finite());
        // Without K: what it would sum (the mortar's blocks and sums, the fasteners' and the
        // layers' own constants; the diagonal is checked by the structured operator's users
        // through the same constants).
        let structured_finite = || {
            finite(&mortar.support_sums[0])
                && mortar.slab.iter().all(|[a, _]| finite(a.as_slice()))
                && finite(&[fastener_kc.0, rail.bending_omega2(rail.count.max(1))])
                && support
                    .as_ref()
                    .is_none_or(|s| finite(&[s.bending_omega2(s.count.max(1))]))
        };
        if !(if dense {
            finite(k.as_slice())
        } else {
            structured_finite()
        }) {
            return Err(Error::invalid(
                "track",
                "(assembled)",
                "the assembled track stiffness is not finite",
            ));
        }
        Ok(TrackModel {
            length_m: l,
            rail,
            slabs,
            support,
            support_dof0,
            fasteners,
            fastener_kc,
            mortar_points,
            mortar_model: track.mortar.model,
            traditional_mortar: (
                track.mortar.stiffness_n_per_m2,
                track.mortar.damping_n_s_per_m2,
            ),
            subgrade: (
                track.support.subgrade_stiffness_n_per_m2,
                track.support.subgrade_damping_n_s_per_m2,
            ),
            mass,
            stiffness: k,
            damping: c,
            support_mortar_sums: mortar.support_sums,
            coupling_probes: mortar.probes,
            slab_mortar: mortar.slab,
            slab_damping_ratio: zeta,
            joints,
            voids,
            rail_rotation_dof0,
        })
    }

    /// The joints' springs (those above zero): per joint, a shear spring between the slab
    /// ends' deflections and a bending spring between their slopes.
    pub fn joint_springs(&self) -> Vec<ModalSpring> {
        joint_springs(&self.slabs, &self.joints)
    }

    /// Number of generalised coordinates.
    pub fn dof(&self) -> usize {
        self.mass.len()
    }

    /// Whether the dense `stiffness` and `damping` were formed (see [`Matrices`]).
    pub fn has_dense(&self) -> bool {
        self.stiffness.nrows() == self.dof()
    }

    /// The diagonal of the slab coordinates' stiffness (N/m) and damping (N s/m) apart from
    /// the mortar springs and joints: each mode's bending `m ω²` and modal damping
    /// `2 ζ m ω`, plus the traditional model's uniform
    /// mortar `k L`, `c L` (diagonal under free–free modes). Slab by slab, mode by mode, in
    /// coordinate order.
    pub fn slab_diagonal(&self) -> (Vec<f64>, Vec<f64>) {
        let (mut k, mut c) = (Vec::new(), Vec::new());
        let traditional = self.mortar_model == MortarModel::Traditional;
        for s in &self.slabs {
            let len = s.modes.length_m;
            for j in 0..s.modes.count() {
                let (kt, ct) = if traditional {
                    (
                        self.traditional_mortar.0 * len,
                        self.traditional_mortar.1 * len,
                    )
                } else {
                    (0.0, 0.0)
                };
                k.push(s.modes.mass_kg * s.modes.omega2(j) + kt);
                c.push(s.modes.damping(j, self.slab_damping_ratio) + ct);
            }
        }
        (k, c)
    }

    /// Each coordinate's own stiffness (N/m) and damping (N s/m), the part of K and C that
    /// acts mode by mode: the rail's bending `EI (kπ/l)⁴ / m` (undamped; modal mass 1), the
    /// slabs' [`slab_diagonal`](Self::slab_diagonal), the support layer's bending plus subgrade
    /// `(EI_f (mπ/l)⁴ + k_sg)/m_f` and subgrade damping `c_sg/m_f` (modal mass 1). Everything
    /// else in K and C couples coordinates (fasteners, mortar springs).
    pub fn modal_diagonal(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.dof();
        let (mut k, mut c) = (vec![0.0; n], vec![0.0; n]);
        for (j, d) in k.iter_mut().enumerate().take(self.rail.count) {
            *d = self.rail.bending_omega2(j + 1);
        }
        let nr = self.rail.count;
        let (slab_k, slab_c) = self.slab_diagonal();
        k[nr..nr + slab_k.len()].copy_from_slice(&slab_k);
        c[nr..nr + slab_c.len()].copy_from_slice(&slab_c);
        if let Some(sup) = &self.support {
            for m in 0..sup.count {
                k[self.support_dof0 + m] =
                    sup.bending_omega2(m + 1) + self.subgrade.0 / sup.mass_per_m;
                c[self.support_dof0 + m] = self.subgrade.1 / sup.mass_per_m;
            }
        }
        (k, c)
    }

    /// Index of the slab that contains x (the right-hand slab at a joint).
    pub fn slab_at(&self, x: f64) -> usize {
        self.slabs
            .iter()
            .position(|s| x < s.end_m())
            .unwrap_or(self.slabs.len() - 1)
    }

    /// Read-out of `layer` at position x (m). The support read-out of a rigid base is empty (0).
    pub fn probe(&self, layer: Layer, x: f64) -> Probe {
        match layer {
            Layer::Rail => Probe {
                offset: 0,
                weights: self.rail.eval(x),
            },
            Layer::Slab => {
                let s = &self.slabs[self.slab_at(x)];
                let mut w = vec![0.0; s.modes.count()];
                s.modes.eval_into(x - s.start_m, &mut w);
                Probe {
                    offset: s.dof0,
                    weights: w,
                }
            }
            Layer::Support => Probe {
                offset: self.support_dof0,
                weights: self.support.as_ref().map_or(Vec::new(), |s| s.eval(x)),
            },
        }
    }
}

/// The unilateral contacts of the track's voids: at every mortar point inside a void
/// (`start ≤ x < end`, as for the defect factors), the intact mortar's share `k_ca w_p`,
/// `c_ca w_p` between the slab and the support layer (or the rigid base).
fn void_contacts(
    track: &Track,
    slabs: &[SlabPiece],
    points: &[Vec<MortarPoint>],
    support: Option<&SineModes>,
    support_dof0: usize,
) -> Vec<VoidContact> {
    let (k, c) = (
        track.mortar.stiffness_n_per_m2,
        track.mortar.damping_n_s_per_m2,
    );
    track
        .voids
        .iter()
        .map(|void| {
            let end = void.start_m + void.length_m;
            let mut springs = Vec::new();
            for (s, pts) in slabs.iter().zip(points) {
                for p in pts.iter().filter(|p| void.start_m <= p.x_m && p.x_m < end) {
                    let mut w = vec![0.0; s.modes.count()];
                    s.modes.eval_into(p.offset_m, &mut w);
                    springs.push(ModalSpring {
                        upper: (s.dof0, w),
                        lower: support.map(|sup| (support_dof0, sup.eval(p.x_m))),
                        k: k * p.weight_m,
                        c: c * p.weight_m,
                    });
                }
            }
            VoidContact {
                gap_m: 1e-3 * void.gap_mm,
                springs,
            }
        })
        .collect()
}

/// The springs of `joints` between `slabs` that are above zero: the shear spring on the mode
/// values, the bending spring on the mode slopes, left slab's right end minus right slab's left
/// end.
fn joint_springs(slabs: &[SlabPiece], joints: &[SlabJoint]) -> Vec<ModalSpring> {
    let mut out = Vec::new();
    for j in joints {
        let (a, b) = (&slabs[j.left], &slabs[j.left + 1]);
        let la = a.modes.length_m;
        let end = |s: &SlabPiece, x: f64, f: &dyn Fn(&FreeFreeModes, usize, f64) -> f64| {
            (0..s.modes.count()).map(|n| f(&s.modes, n, x)).collect()
        };
        let value = |m: &FreeFreeModes, n, x| m.shape(n, x);
        let slope = |m: &FreeFreeModes, n, x| m.slope(n, x);
        for (k, f) in [
            (
                j.shear_n_per_m,
                &value as &dyn Fn(&FreeFreeModes, usize, f64) -> f64,
            ),
            (j.bending_n_m_per_rad, &slope),
        ] {
            if k > 0.0 {
                out.push(ModalSpring {
                    upper: (a.dof0, end(a, la, f)),
                    lower: Some((b.dof0, end(b, 0.0, f))),
                    k,
                    c: 0.0,
                });
            }
        }
    }
    out
}

/// Whether two slabs have the same mortar layout — slab length, mode count and point offsets
/// from the slab start, to the bit (every full slab) — so their mode values at the points
/// are the same.
pub fn same_mortar_layout(
    a: (&FreeFreeModes, &[MortarPoint]),
    b: (&FreeFreeModes, &[MortarPoint]),
) -> bool {
    let ((ma, pa), (mb, pb)) = (a, b);
    ma.length_m.to_bits() == mb.length_m.to_bits()
        && ma.count() == mb.count()
        && pa.len() == pb.len()
        && pa
            .iter()
            .zip(pb)
            .all(|(p, q)| p.offset_m.to_bits() == q.offset_m.to_bits())
}

/// Memory (bytes) the assembly holds for a mortar of `total` points, at most `per_slab` under
/// one slab: the points themselves and, for a slab's layout, the values of its `slab_modes` at
/// its points and their weighted copy while its blocks are formed, the `support_modes`' cosines
/// and sines there, and the points' angles.
pub fn mortar_bytes(total: f64, per_slab: f64, slab_modes: usize, support_modes: usize) -> f64 {
    std::mem::size_of::<MortarPoint>() as f64 * total
        + 8.0 * per_slab * (2 * slab_modes + 2 * support_modes + 1) as f64
}

/// What [`add_mortar`] gives besides its terms in K and C.
struct MortarParts {
    /// Each slab's own mortar blocks (stiffness, damping), as added to K and C.
    slab: Vec<[DMatrix<f64>; 2]>,
    /// The support block's cosine sums ([`TrackModel::support_mortar_sums`]).
    support_sums: [Vec<f64>; 2],
    /// Without K and C: the slab–support block's products with seeded probes
    /// ([`TrackModel::coupling_probes`]).
    probes: Vec<CouplingProbe>,
}

/// Adds the mortar under every slab (docs/model.md §6) to `dense` = [K, C] if given: the
/// slab–slab and slab–support blocks, and the point forces' cosine sums that give the
/// support–support block. Without them, the slab–support block is only multiplied by the
/// seeded probes of [`CouplingProbe`].
///
/// Slabs with the same layout (length, mode count and point offsets from the slab start: all full
/// slabs) share their mode values at the points, and those that also share the point weights (all
/// intact ones) share their blocks. A support mode `a sin(jπ(s₀+ξ)/l)` under a slab starting at
/// s₀ follows from `cos(jπξ/l)` and `sin(jπξ/l)` at the offsets ξ by angle addition, so each
/// distinct (layout, weights) costs one set of products and each slab only a rotation.
fn add_mortar(
    mut dense: Option<[&mut DMatrix<f64>; 2]>,
    slabs: &[SlabPiece],
    points: &[Vec<MortarPoint>],
    support: Option<&SineModes>,
    support_dof0: usize,
) -> MortarParts {
    let mut own: Vec<[DMatrix<f64>; 2]> = slabs
        .iter()
        .map(|s| {
            let ns = s.modes.count();
            [DMatrix::zeros(ns, ns), DMatrix::zeros(ns, ns)]
        })
        .collect();
    let nsup = support.map_or(0, |m| m.count);
    // Σ_p k_p cos(jπx_p/l) and Σ_p c_p cos(jπx_p/l), j = 0..=2 NMSS, for the support block.
    let mut sums = (vec![0.0; 2 * nsup + 1], vec![0.0; 2 * nsup + 1]);
    let slab_coords =
        slabs.last().map_or(0, |s| s.dof0 + s.modes.count()) - slabs.first().map_or(0, |s| s.dof0);
    let mut probes: Vec<CouplingProbe> = if dense.is_none() && nsup > 0 {
        let mut uniform = crate::numerics::lanczos::seeded_uniform(0xc0de);
        (0..COUPLING_PROBES)
            .map(|_| CouplingProbe {
                support: (0..nsup).map(|_| uniform()).collect(),
                products: [vec![0.0; slab_coords], vec![0.0; slab_coords]],
                scale: [0.0; 2],
            })
            .collect()
    } else {
        Vec::new()
    };
    let same_layout = |a: usize, b: usize| {
        same_mortar_layout((&slabs[a].modes, &points[a]), (&slabs[b].modes, &points[b]))
    };
    let same_weights = |a: usize, b: usize| {
        points[a].iter().zip(&points[b]).all(|(p, q)| {
            p.stiffness_n_per_m.to_bits() == q.stiffness_n_per_m.to_bits()
                && p.damping_n_s_per_m.to_bits() == q.damping_n_s_per_m.to_bits()
        })
    };
    let mut done: Vec<bool> = points.iter().map(|p| p.is_empty()).collect();
    // Work space of the slab-by-slab rotation and blocks.
    let (mut rot, mut rows) = (Vec::new(), Vec::new());
    for first in 0..slabs.len() {
        if done[first] {
            continue;
        }
        let layout_members: Vec<usize> = (first..slabs.len())
            .filter(|&i| !done[i] && same_layout(first, i))
            .collect();
        let layout = MortarLayout::new(&slabs[first], &points[first], support);
        for &lead in &layout_members {
            if done[lead] {
                continue;
            }
            let blocks = layout.blocks(&points[lead]);
            for &i in &layout_members {
                if !done[i] && same_weights(lead, i) {
                    let at = slabs[i].dof0 - slabs[0].dof0;
                    let targets = dense.as_mut().map(|[k, c]| [&mut **k, &mut **c]);
                    let a = MortarBlocks::rotation(&slabs[i], support, &mut rot);
                    let (s, sd) = (&slabs[i], support_dof0);
                    let rotation = (a, &rot[..]);
                    blocks.add_to(targets, &mut probes, at, s, rotation, nsup, sd, &mut rows);
                    if support.is_some() {
                        blocks.add_sums(&rot, &mut sums);
                    }
                    own[i] = blocks.slab.clone();
                    done[i] = true;
                }
            }
        }
    }
    if let (Some(sup), Some([k, c])) = (support, dense) {
        let h = 0.5 * sup.amplitude().powi(2);
        add_sine_gram([(k, h), (c, h)], support_dof0, nsup, [&sums.0, &sums.1]);
    }
    MortarParts {
        slab: own,
        support_sums: if support.is_some() {
            [sums.0, sums.1]
        } else {
            [Vec::new(), Vec::new()]
        },
        probes,
    }
}

/// Adds the Gram `w Σ_p g_p W_i(x_p) W_j(x_p)` of sine modes `W_i = a sin((i+1)πx/l)`, i, j < n,
/// at `target[(at + i, at + j)]` for each (target, w) from the cosine sums `c[m] = Σ_p g_p
/// cos(mπx_p/l)`, m = 0..=2n: since `W_i W_j = (a²/2) [cos((i−j)θ) − cos((i+j+2)θ)]`, the Gram
/// is Toeplitz minus Hankel in them, and `w` carries `a²/2` and the spring constant. O(n²)
/// instead of the O(n² points) product.
fn add_sine_gram<const T: usize>(
    targets: [(&mut DMatrix<f64>, f64); T],
    at: usize,
    n: usize,
    sums: [&[f64]; T],
) {
    for ((target, w), c) in targets.into_iter().zip(sums) {
        // Column by column (the matrices are column-major).
        for j in 0..n {
            for i in 0..n {
                target[(at + i, at + j)] += w * (c[i.abs_diff(j)] - c[i + j + 2]);
            }
        }
    }
}

/// Cosine and sine sums `Σ_p g_p cos(jθ_p)`, `Σ_p g_p sin(jθ_p)`, j = 0..jmax, for each of the
/// W weights `g = weight(p)`: four points at a time in the lanes of [`rotations4`] (a short last
/// group padded with weightless points), in a fixed order.
fn trig_sums<const W: usize>(
    theta: &[f64],
    weight: impl Fn(usize) -> [f64; W],
    jmax: usize,
) -> [(Vec<f64>, Vec<f64>); W] {
    let mut sums: [(Vec<f64>, Vec<f64>); W] =
        std::array::from_fn(|_| (vec![0.0; jmax], vec![0.0; jmax]));
    for (g, chunk) in theta.chunks(4).enumerate() {
        let lanes: [f64; 4] = std::array::from_fn(|q| chunk.get(q).copied().unwrap_or(0.0));
        let w: [[f64; W]; 4] = std::array::from_fn(|q| {
            if q < chunk.len() {
                weight(4 * g + q)
            } else {
                [0.0; W]
            }
        });
        rotations4(lanes, jmax, |j, cj, sj| {
            for (v, (cs, sn)) in sums.iter_mut().enumerate() {
                let wq: [f64; 4] = std::array::from_fn(|q| w[q][v]);
                cs[j] += (wq[0] * cj[0] + wq[1] * cj[1]) + (wq[2] * cj[2] + wq[3] * cj[3]);
                sn[j] += (wq[0] * sj[0] + wq[1] * sj[1]) + (wq[2] * sj[2] + wq[3] * sj[3]);
            }
        });
    }
    sums
}

/// Calls `f(j, cos jθ, sin jθ)` for j = 0..jmax at four angles at once: rotation recurrences
/// (independent, so they run side by side in vector lanes), re-anchored every 64 steps so
/// rounding never accumulates over many modes.
fn rotations4(theta: [f64; 4], jmax: usize, mut f: impl FnMut(usize, [f64; 4], [f64; 4])) {
    let (s1, c1) = (theta.map(f64::sin), theta.map(f64::cos));
    let (mut sj, mut cj) = ([0.0f64; 4], [1.0f64; 4]);
    for j in 0..jmax {
        if j > 0 && j % 64 == 0 {
            for q in 0..4 {
                (sj[q], cj[q]) = (j as f64 * theta[q]).sin_cos();
            }
        }
        f(j, cj, sj);
        let s_next: [f64; 4] = std::array::from_fn(|q| sj[q] * c1[q] + cj[q] * s1[q]);
        cj = std::array::from_fn(|q| cj[q] * c1[q] - sj[q] * s1[q]);
        sj = s_next;
    }
}

/// Mode values at the mortar points of one slab layout, in slab-local coordinates.
struct MortarLayout {
    /// Slab mode values `X_n(ξ_p)`, points × slab modes.
    slab_modes: DMatrix<f64>,
    /// `cos(jπξ_p/l)` for j = 1..=NMSS, then `sin(jπξ_p/l)` likewise: 2 NMSS × points.
    support_trig: DMatrix<f64>,
    /// `πξ_p/l` (rad).
    theta: Vec<f64>,
}

/// The mortar blocks of one (layout, weights) pair before the rotation to a slab's position.
struct MortarBlocks {
    /// Slab–slab stiffness (N/m) and damping (N s/m), slab modes × slab modes.
    slab: [DMatrix<f64>; 2],
    /// `Σ_p w_p cos(jπξ_p/l) X_n(ξ_p)` (rows j = 1..=NMSS), then the same with sin, for
    /// stiffness and damping weights: 2 NMSS × slab modes.
    cross: [DMatrix<f64>; 2],
    /// `Σ_p w_p cos(jπξ_p/l)` and `Σ_p w_p sin(jπξ_p/l)`, j = 0..=2 NMSS, stiffness then damping.
    sums: [(Vec<f64>, Vec<f64>); 2],
}

impl MortarLayout {
    fn new(slab: &SlabPiece, points: &[MortarPoint], support: Option<&SineModes>) -> Self {
        let (np, ns) = (points.len(), slab.modes.count());
        let mut slab_modes = DMatrix::zeros(np, ns);
        let mut buf = vec![0.0; ns];
        for (p, pt) in points.iter().enumerate() {
            slab.modes.eval_into(pt.offset_m, &mut buf);
            for (n, y) in buf.iter().enumerate() {
                slab_modes[(p, n)] = *y;
            }
        }
        let nsup = support.map_or(0, |m| m.count);
        let theta: Vec<f64> = support.map_or(Vec::new(), |sup| {
            points
                .iter()
                .map(|pt| std::f64::consts::PI * pt.offset_m / sup.length_m)
                .collect()
        });
        let mut support_trig = DMatrix::zeros(2 * nsup, np);
        for (g, chunk) in theta.chunks(4).enumerate() {
            let lanes: [f64; 4] = std::array::from_fn(|q| chunk.get(q).copied().unwrap_or(0.0));
            rotations4(lanes, nsup + 1, |j, cj, sj| {
                if j > 0 {
                    for q in 0..chunk.len() {
                        support_trig[(j - 1, 4 * g + q)] = cj[q];
                        support_trig[(nsup + j - 1, 4 * g + q)] = sj[q];
                    }
                }
            });
        }
        MortarLayout {
            slab_modes,
            support_trig,
            theta,
        }
    }

    /// The blocks for the weights of `points` (which have this layout).
    fn blocks(&self, points: &[MortarPoint]) -> MortarBlocks {
        let x = &self.slab_modes;
        let product = |w: &dyn Fn(&MortarPoint) -> f64| {
            let wx = DMatrix::from_fn(x.nrows(), x.ncols(), |p, n| w(&points[p]) * x[(p, n)]);
            (x.tr_mul(&wx), &self.support_trig * &wx)
        };
        let (slab_k, cross_k) = product(&|p| p.stiffness_n_per_m);
        // Damping proportional to stiffness spring by spring (intact mortar, or a defect with
        // equal factors) gives the damping blocks as the same multiple of the stiffness blocks.
        let ratio = points[0].damping_n_s_per_m / points[0].stiffness_n_per_m;
        let proportional = points[0].stiffness_n_per_m != 0.0
            && points
                .iter()
                .all(|p| p.damping_n_s_per_m == ratio * p.stiffness_n_per_m);
        let (slab_c, cross_c) = if proportional {
            (&slab_k * ratio, &cross_k * ratio)
        } else {
            product(&|p| p.damping_n_s_per_m)
        };
        // Cosine and sine sums of the point forces, for the support block and the rotation.
        let jmax = self.support_trig.nrows() + 1; // j = 0..=2 NMSS
        let sums = trig_sums(
            &self.theta,
            |p| [points[p].stiffness_n_per_m, points[p].damping_n_s_per_m],
            jmax,
        );
        MortarBlocks {
            slab: [slab_k, slab_c],
            cross: [cross_k, cross_c],
            sums,
        }
    }
}

impl MortarBlocks {
    /// The sines and cosines `(sin jφ, cos jφ)`, j = 0..=2 NMSS, of the rotation to slab `s`,
    /// φ = πs₀/l, and the support amplitude.
    /// They are written into `rot` (its earlier contents replaced), which the caller keeps
    /// from slab to slab: on a long track a fresh vector per slab (190 KB at 6 000 support
    /// modes) would be fresh pages each time.
    fn rotation(s: &SlabPiece, support: Option<&SineModes>, rot: &mut Vec<(f64, f64)>) -> f64 {
        let nsup = support.map_or(0, |m| m.count);
        let (a, phi) = support.map_or((0.0, 0.0), |sup| {
            (
                sup.amplitude(),
                std::f64::consts::PI * s.start_m / sup.length_m,
            )
        });
        rot.clear();
        rot.extend((0..=2 * nsup).map(|j| (j as f64 * phi).sin_cos()));
        a
    }

    /// Adds the blocks to `dense` = [K, C] (if given) at slab `s`, rotated to its position:
    /// with φ = πs₀/l, `sin(j(φ+θ)) = sin jφ cos jθ + cos jφ sin jθ` and `cos(j(φ+θ)) = cos jφ
    /// cos jθ − sin jφ sin jθ`; and the slab–support block's products with each probe's
    /// support vector to its products at the slab's rows (`at`: the slab's first coordinate
    /// among the slab coordinates). `rows`: a work space the caller keeps from slab to slab.
    #[allow(clippy::too_many_arguments)]
    fn add_to(
        &self,
        mut dense: Option<[&mut DMatrix<f64>; 2]>,
        probes: &mut [CouplingProbe],
        at: usize,
        s: &SlabPiece,
        (a, rot): (f64, &[(f64, f64)]),
        nsup: usize,
        support_dof0: usize,
        rows: &mut Vec<f64>,
    ) {
        let ns = s.modes.count();
        // The block's rows, slab mode by slab mode (`rows[i nsup + j]`), each written in full
        // below before it is read.
        rows.resize(ns * nsup, 0.0);
        for m in 0..2 {
            let (slab, cross) = (&self.slab[m], &self.cross[m]);
            let mut target = dense.as_mut().map(|t| &mut *t[m]);
            for i in 0..ns {
                // (Empty on a rigid base, where only the slab block is added.)
                let row = &mut rows[i * nsup..(i + 1) * nsup];
                // Column i of `cross`: the cosine rows j = 1..=NMSS, then the sine rows.
                let col = &cross.as_slice()[i * 2 * nsup..(i + 1) * 2 * nsup];
                let (by_cos, by_sin) = col.split_at(nsup);
                for ((r, (sin, cos)), (xc, xs)) in row
                    .iter_mut()
                    .zip(&rot[1..=nsup])
                    .zip(by_cos.iter().zip(by_sin))
                {
                    // Slab mode minus support mode: b_p = [X(ξ_p) | −W(x_p)].
                    *r = -a * (sin * xc + cos * xs);
                }
                if let Some(target) = target.as_mut() {
                    for j in 0..ns {
                        target[(s.dof0 + i, s.dof0 + j)] += slab[(i, j)];
                    }
                    for (j, v) in row.iter().enumerate() {
                        target[(s.dof0 + i, support_dof0 + j)] += v;
                        target[(support_dof0 + j, s.dof0 + i)] += v;
                    }
                }
                if !probes.is_empty() {
                    let largest = crate::numerics::kernels::largest_magnitude(row);
                    for probe in probes.iter_mut() {
                        probe.scale[m] = probe.scale[m].max(largest);
                    }
                }
            }
            for probe in probes.iter_mut() {
                let sums = row_sums(&rows[..ns * nsup], ns, &probe.support);
                for (p, sum) in probe.products[m][at..at + ns].iter_mut().zip(sums) {
                    *p += sum;
                }
            }
        }
    }

    /// Adds the blocks' cosine sums, rotated to a slab by `rot` ([`rotation`](Self::rotation)),
    /// to the track's (`sums`).
    fn add_sums(&self, rot: &[(f64, f64)], sums: &mut (Vec<f64>, Vec<f64>)) {
        for (total, (cs, sn)) in [(&mut sums.0, &self.sums[0]), (&mut sums.1, &self.sums[1])] {
            for (j, t) in total.iter_mut().enumerate() {
                let (sin, cos) = rot[j];
                *t += cos * cs[j] - sin * sn[j];
            }
        }
    }
}

/// `Σ_j rows[i][j] z_j` for each of the `ns` rows i of a block stored row by row
/// (`rows[i n + j]`, n = `z.len()`), each summed over j in increasing order from −0.0: the bits
/// of `row_i.iter().zip(z).map(|(v, z)| v * z).sum()` per row, with the rows' sums as
/// independent chains side by side instead of one addition's latency per term (a 2 km track
/// has 310 slabs × 10 rows × 6 000 support modes per probe).
fn row_sums(rows: &[f64], ns: usize, z: &[f64]) -> Vec<f64> {
    let n = z.len();
    let mut acc = vec![-0.0f64; ns];
    for (j, zj) in z.iter().enumerate() {
        for (i, a) in acc.iter_mut().enumerate() {
            *a += rows[i * n + j] * zj;
        }
    }
    acc
}

/// Adds the fastener layer `Σ_f b_f b_fᵀ` (times k, and c for damping) with `b_f` the rail modes
/// at fastener f minus the modes of the one slab it is tied to. It splits into the rail–rail
/// Gram `Σ_f r_f r_fᵀ` (one product over all fasteners) and, slab by slab over its fasteners,
/// `−Σ r_f s_fᵀ` and `Σ s_f s_fᵀ`: the same sums as the dense product, without its zeros.
fn add_fasteners(
    k: &mut DMatrix<f64>,
    c: &mut DMatrix<f64>,
    rail: &SineModes,
    slabs: &[SlabPiece],
    fasteners: &[FastenerSite],
    (kf, cf): (f64, f64),
) {
    let nr = rail.count;
    // Column f: the rail modes at fastener f.
    let mut rail_at = DMatrix::zeros(nr, fasteners.len());
    for (f, site) in fasteners.iter().enumerate() {
        rail.eval_into(site.x_m, &mut rail_at.as_mut_slice()[f * nr..(f + 1) * nr]);
    }
    // The rail–rail Gram Σ_f r_f r_fᵀ from the fasteners' cosine sums.
    let theta: Vec<f64> = fasteners
        .iter()
        .map(|f| std::f64::consts::PI * f.x_m / rail.length_m)
        .collect();
    let [(cos_sums, _)] = trig_sums(&theta, |_| [1.0], 2 * nr + 1);
    let h = 0.5 * rail.amplitude().powi(2);
    add_sine_gram(
        [(&mut *k, h * kf), (&mut *c, h * cf)],
        0,
        nr,
        [&cos_sums, &cos_sums],
    );
    for (si, s) in slabs.iter().enumerate() {
        let on: Vec<usize> = (0..fasteners.len())
            .filter(|&f| fasteners[f].slab == si)
            .collect();
        if on.is_empty() {
            continue;
        }
        let ns = s.modes.count();
        let mut slab_at = DMatrix::zeros(on.len(), ns);
        let mut buf = vec![0.0; ns];
        for (q, &f) in on.iter().enumerate() {
            s.modes.eval_into(fasteners[f].x_m - s.start_m, &mut buf);
            for (n, y) in buf.iter().enumerate() {
                slab_at[(q, n)] = *y;
            }
        }
        let rail_on = DMatrix::from_fn(nr, on.len(), |i, q| rail_at[(i, on[q])]);
        let cross = &rail_on * &slab_at; // Σ_f r_f s_fᵀ, rail modes × slab modes
        let slab_gram = slab_at.tr_mul(&slab_at);
        for (target, w) in [(&mut *k, kf), (&mut *c, cf)] {
            add_scaled(target, (0, s.dof0), -w, &cross);
            add_scaled(target, (s.dof0, 0), -w, &cross.transpose());
            add_scaled(target, (s.dof0, s.dof0), w, &slab_gram);
        }
    }
}

/// `target[at + (i, j)] += w · block[(i, j)]`.
fn add_scaled(target: &mut DMatrix<f64>, at: (usize, usize), w: f64, block: &DMatrix<f64>) {
    for j in 0..block.ncols() {
        for i in 0..block.nrows() {
            target[(at.0 + i, at.1 + j)] += w * block[(i, j)];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The probes' row sums and row maxima, computed as side-by-side chains, are the plain
    /// sequential `sum` and `fold` to the bit (the same additions in the same order per row),
    /// for row lengths that are and are not multiples of four, rows of one to eleven, signed
    /// zeros and a zero row (whose sum keeps the sign `sum` gives it).
    #[test]
    fn row_sums_and_maxima_are_the_sequential_ones_to_the_bit() {
        let mut uniform = crate::numerics::lanczos::seeded_uniform(42);
        for (ns, n) in [(1usize, 1usize), (10, 6000), (7, 13), (11, 4), (3, 0)] {
            let mut rows: Vec<f64> = (0..ns * n).map(|_| 1e6 * uniform()).collect();
            if n > 2 {
                rows[..n].iter_mut().for_each(|v| *v = -0.0 * v.signum());
            }
            let z: Vec<f64> = (0..n).map(|_| uniform()).collect();
            let got = row_sums(&rows, ns, &z);
            for (i, g) in got.iter().enumerate() {
                let row = &rows[i * n..(i + 1) * n];
                let want: f64 = row.iter().zip(&z).map(|(v, z)| v * z).sum();
                assert_eq!(g.to_bits(), want.to_bits(), "ns {ns}, n {n}, row {i}");
                let max = row.iter().fold(0.0f64, |a, v| a.max(v.abs()));
                assert_eq!(
                    crate::numerics::kernels::largest_magnitude(row).to_bits(),
                    max.to_bits()
                );
            }
        }
    }
}
