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
use super::mortar::{MortarLayer, MortarPoint};
use super::slab::FreeFreeModes;
use crate::error::{Error, Result};
use crate::params::{Base, MortarModel, Track};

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
        crate::kernels::dot(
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
    /// Stiffness matrix.
    pub stiffness: DMatrix<f64>,
    /// Damping matrix.
    pub damping: DMatrix<f64>,
    /// Stiffness matrix without the fastener layer (bending, mortar, subgrade).
    pub stiffness_without_fasteners: DMatrix<f64>,
    /// Damping matrix without the fastener layer.
    pub damping_without_fasteners: DMatrix<f64>,
}

/// Lays out the slabs of the track (SPEC §5): full slabs from x = 0 and a last slab cut to fit
/// with `2 + round((NMS − 2) L/L_s)` modes.
pub fn lay_slabs(track: &Track, nms: usize) -> Vec<(f64, f64, usize)> {
    let (l, ls) = (track.length_m, track.slab.length_m);
    let full = (l / ls + 1e-9).floor() as usize;
    let mut out: Vec<(f64, f64, usize)> = (0..full).map(|i| (i as f64 * ls, ls, nms)).collect();
    let rest = l - full as f64 * ls;
    if rest > 1e-6 {
        let n = 2 + ((nms - 2) as f64 * rest / ls).round() as usize;
        out.push((full as f64 * ls, rest, n));
    }
    out
}

impl TrackModel {
    /// Assembles the track. `unit_length_m` is the `discrete` mortar's Δl (ignored otherwise).
    pub fn assemble(track: &Track, counts: ModeCounts, unit_length_m: f64) -> Result<Self> {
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
        let rigid_base =
            track.mortar.model == MortarModel::Traditional || track.support.base == Base::Rigid;
        let support = (!rigid_base).then(|| {
            SineModes::new(
                l,
                track.support.mass_per_m_kg,
                track.support.flexural_rigidity_n_m2,
                counts.support,
            )
        });
        let support_dof0 = dof;
        let n = dof + support.as_ref().map_or(0, |s| s.count);

        let mut mass = DVector::from_element(n, 1.0);
        let mut k = DMatrix::zeros(n, n);
        let mut c = DMatrix::zeros(n, n);
        for i in 0..rail.count {
            k[(i, i)] = rail.bending_omega2(i + 1);
        }
        for s in &slabs {
            for j in 0..s.modes.count() {
                let d = s.dof0 + j;
                mass[d] = s.modes.mass_kg;
                k[(d, d)] = s.modes.mass_kg * s.modes.omega2(j);
            }
        }
        if let Some(sup) = &support {
            let m = track.support.mass_per_m_kg;
            for j in 0..sup.count {
                let d = support_dof0 + j;
                k[(d, d)] =
                    sup.bending_omega2(j + 1) + track.support.subgrade_stiffness_n_per_m2 / m;
                c[(d, d)] = track.support.subgrade_damping_n_s_per_m2 / m;
            }
        }

        // Mortar.
        let layer = MortarLayer {
            stiffness_n_per_m2: track.mortar.stiffness_n_per_m2,
            damping_n_s_per_m2: track.mortar.damping_n_s_per_m2,
            defects: &track.defects,
        };
        let mut mortar_points = Vec::with_capacity(slabs.len());
        let beta_max = slabs
            .iter()
            .flat_map(|s| s.modes.beta.iter().copied())
            .fold(0.0, f64::max);
        let k_max = beta_max + support.as_ref().map_or(0.0, |s| s.wavenumber(s.count));
        let max_panel = (3.0 / k_max.max(1e-9)).min(0.5);
        let nsup_all = support.as_ref().map_or(0, |m| m.count);
        // Σ_p k_p cos(jπx_p/l) and Σ_p c_p cos(jπx_p/l), j = 0..=2 NMSS, for the support block.
        let mut support_sums = (vec![0.0; 2 * nsup_all + 1], vec![0.0; 2 * nsup_all + 1]);
        for s in &slabs {
            let len = s.modes.length_m;
            let points = match track.mortar.model {
                MortarModel::Traditional => {
                    for j in 0..s.modes.count() {
                        let dd = s.dof0 + j;
                        k[(dd, dd)] += layer.stiffness_n_per_m2 * len;
                        c[(dd, dd)] += layer.damping_n_s_per_m2 * len;
                    }
                    Vec::new()
                }
                MortarModel::Discrete => layer.discrete(s.start_m, len, unit_length_m),
                MortarModel::Continuous => layer.continuous(s.start_m, len, max_panel),
            };
            if !points.is_empty() {
                add_mortar(
                    &mut k,
                    &mut c,
                    s,
                    support.as_ref(),
                    support_dof0,
                    &points,
                    &mut support_sums,
                );
            }
            mortar_points.push(points);
        }
        if let Some(sup) = &support {
            // W_m W_n = (a²/2) [cos((m−n)θ) − cos((m+n)θ)]: the support block is Toeplitz minus
            // Hankel in the cosine sums of the mortar forces.
            let h = 0.5 * sup.amplitude().powi(2);
            let (ck, cc) = &support_sums;
            for i in 0..nsup_all {
                for j in 0..nsup_all {
                    let (dm, sm) = (i.abs_diff(j), i + j + 2);
                    k[(support_dof0 + i, support_dof0 + j)] += h * (ck[dm] - ck[sm]);
                    c[(support_dof0 + i, support_dof0 + j)] += h * (cc[dm] - cc[sm]);
                }
            }
        }
        // Everything but the fasteners, kept for the structured operator that evaluates the
        // fastener layer in physical space.
        let stiffness_without_fasteners = k.clone();
        let damping_without_fasteners = c.clone();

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
        {
            let dofs: Vec<usize> = (0..support_dof0).collect();
            let mut b = DMatrix::zeros(fasteners.len(), dofs.len());
            let mut buf = vec![0.0; rail.count];
            for (p, f) in fasteners.iter().enumerate() {
                rail.eval_into(f.x_m, &mut buf);
                for (j, y) in buf.iter().enumerate() {
                    b[(p, j)] = *y;
                }
                let s = &slabs[f.slab];
                for j in 0..s.modes.count() {
                    b[(p, s.dof0 + j)] = -s.modes.shape(j, f.x_m - s.start_m);
                }
            }
            let kw = vec![fastener_kc.0; fasteners.len()];
            let cw = vec![fastener_kc.1; fasteners.len()];
            add_springs(&mut k, &mut c, &dofs, &b, &kw, &cw);
        }

        if !k.iter().all(|x| x.is_finite()) {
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
            stiffness_without_fasteners,
            damping_without_fasteners,
        })
    }

    /// Number of generalised coordinates.
    pub fn dof(&self) -> usize {
        self.mass.len()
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

/// Adds the mortar under one slab: the slab–slab and slab–support blocks by one product each,
/// and the point forces' cosine sums for the support–support block (added once for all slabs).
fn add_mortar(
    k: &mut DMatrix<f64>,
    c: &mut DMatrix<f64>,
    s: &SlabPiece,
    support: Option<&SineModes>,
    support_dof0: usize,
    points: &[MortarPoint],
    sums: &mut (Vec<f64>, Vec<f64>),
) {
    let ns = s.modes.count();
    let nsup = support.map_or(0, |m| m.count);
    let np = points.len();
    let mut b = DMatrix::zeros(np, ns + nsup);
    let mut bufs = vec![vec![0.0; nsup]; 4];
    for (c, chunk) in points.chunks(4).enumerate() {
        if let Some(sup) = support {
            let xs: Vec<f64> = chunk.iter().map(|pt| pt.x_m).collect();
            sup.eval_many_into(&xs, &mut bufs[..chunk.len()]);
        }
        for (q, pt) in chunk.iter().enumerate() {
            let p = 4 * c + q;
            for j in 0..ns {
                b[(p, j)] = s.modes.shape(j, pt.x_m - s.start_m);
            }
            if support.is_some() {
                for (j, w) in bufs[q].iter().enumerate() {
                    b[(p, ns + j)] = -w;
                }
            }
        }
    }
    let x = b.columns(0, ns);
    let weighted = |weights: &mut dyn Iterator<Item = f64>| {
        let mut wx = x.clone_owned();
        for (p, w) in weights.enumerate() {
            wx.row_mut(p).scale_mut(w);
        }
        wx.tr_mul(&b) // ns × (ns + nsup)
    };
    let local_k = weighted(&mut points.iter().map(|p| p.stiffness_n_per_m));
    // Damping proportional to stiffness spring by spring (intact mortar, or a defect with equal
    // factors) gives the damping block as the same multiple of the stiffness block.
    let ratio = points[0].damping_n_s_per_m / points[0].stiffness_n_per_m;
    let proportional = points[0].stiffness_n_per_m != 0.0
        && points
            .iter()
            .all(|p| p.damping_n_s_per_m == ratio * p.stiffness_n_per_m);
    let local_c = if proportional {
        &local_k * ratio
    } else {
        weighted(&mut points.iter().map(|p| p.damping_n_s_per_m))
    };
    for (target, local) in [(&mut *k, local_k), (&mut *c, local_c)] {
        for i in 0..ns {
            for j in 0..ns {
                target[(s.dof0 + i, s.dof0 + j)] += local[(i, j)];
            }
            for j in 0..nsup {
                let v = local[(i, ns + j)];
                target[(s.dof0 + i, support_dof0 + j)] += v;
                target[(support_dof0 + j, s.dof0 + i)] += v;
            }
        }
    }
    if let Some(sup) = support {
        // Four points at a time (a short last group padded with weightless points): their
        // rotation recurrences are independent, so they run side by side in vector lanes
        // (a fixed order, so fixed bits).
        let jmax = sums.0.len();
        for chunk in points.chunks(4) {
            let lane = |f: &dyn Fn(&MortarPoint) -> f64| -> [f64; 4] {
                std::array::from_fn(|q| chunk.get(q).map_or(0.0, f))
            };
            let theta = lane(&|pt| std::f64::consts::PI * pt.x_m / sup.length_m);
            let (kq, cq) = (
                lane(&|pt| pt.stiffness_n_per_m),
                lane(&|pt| pt.damping_n_s_per_m),
            );
            let (s1, c1) = (theta.map(f64::sin), theta.map(f64::cos));
            let (mut sj, mut cj) = ([0.0f64; 4], [1.0f64; 4]);
            for j in 0..jmax {
                if j > 0 && j % 64 == 0 {
                    for q in 0..4 {
                        (sj[q], cj[q]) = (j as f64 * theta[q]).sin_cos();
                    }
                }
                sums.0[j] += (kq[0] * cj[0] + kq[1] * cj[1]) + (kq[2] * cj[2] + kq[3] * cj[3]);
                sums.1[j] += (cq[0] * cj[0] + cq[1] * cj[1]) + (cq[2] * cj[2] + cq[3] * cj[3]);
                let s_next: [f64; 4] = std::array::from_fn(|q| sj[q] * c1[q] + cj[q] * s1[q]);
                cj = std::array::from_fn(|q| cj[q] * c1[q] - sj[q] * s1[q]);
                sj = s_next;
            }
        }
    }
}

/// Adds the point springs `Σ_p k_p b_p b_pᵀ` (and dampers) on the coordinates `dofs`, where row
/// p of `b` holds `b_p` over `dofs`. Uses one matrix product per layer; damping reuses the
/// stiffness product when damping is proportional to stiffness point by point.
fn add_springs(
    k: &mut DMatrix<f64>,
    c: &mut DMatrix<f64>,
    dofs: &[usize],
    b: &DMatrix<f64>,
    kw: &[f64],
    cw: &[f64],
) {
    let weighted = |w: &[f64]| {
        let mut bw = b.clone();
        for (p, wp) in w.iter().enumerate() {
            bw.row_mut(p).scale_mut(*wp);
        }
        b.tr_mul(&bw)
    };
    let kl = weighted(kw);
    let ratio = if kw[0] != 0.0 {
        cw[0] / kw[0]
    } else {
        f64::NAN
    };
    let proportional = ratio.is_finite()
        && kw
            .iter()
            .zip(cw)
            .all(|(kp, cp)| (cp - ratio * kp).abs() <= 1e-14 * cp.abs().max(ratio * kp.abs()));
    let cl = if proportional {
        &kl * ratio
    } else {
        weighted(cw)
    };
    for (a, &i) in dofs.iter().enumerate() {
        for (bb, &j) in dofs.iter().enumerate() {
            k[(i, j)] += kl[(a, bb)];
            c[(i, j)] += cl[(a, bb)];
        }
    }
}
