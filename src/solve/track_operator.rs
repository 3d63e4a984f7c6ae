//! Evaluation of the track's internal generalised forces `K u + C u̇` at every step, three ways:
//!
//! * [`TrackOperator::Structured`] (default), which uses the structure of the track:
//!   - the fastener layer in physical space: rail displacement at the evenly spaced fasteners
//!     and the back-projection of the fastener forces by chirp-z FFTs
//!     ([`UniformSineSeries`]), slab displacement from each slab's few modes;
//!   - each slab's fastener and slab–slab blocks, four slabs per vector pass
//!     ([`SlabBlocks`]);
//!   - the mortar's part of the support block as a multiple of the identity plus a low-rank
//!     correction ([`ShiftedLowRank`]; rank 0 for intact uniform mortar);
//!   - the slab–support coupling of all slabs as one stacked block, read once per step for
//!     both directions;
//!   - the mortar damping folded into the stiffness product where it is proportional
//!     (`C = α K` ⇒ `K u + C u̇ = K (u + α u̇)`).
//! * [`TrackOperator::Dense`]: the assembled dense matrices (what a straightforward
//!   implementation does).
//! * [`TrackOperator::Direct`]: the paper's formulation evaluated literally, every fastener
//!   and every mortar spring summed over all modes at every step — the reference the others are
//!   checked against.
//!
//! All three compute the same forces; they differ only in rounding.

use nalgebra::{DMatrix, DVectorView, DVectorViewMut};

use super::sine_series::UniformSineSeries;
use super::slab_blocks::{SlabBlock, SlabBlocks};
use crate::kernels::{axpy, dot, rows};

use crate::model::track::TrackModel;
use crate::params::{MortarModel, TrackOperator};

/// A dense block stored row-major.
#[derive(Debug, Clone)]
struct Block {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl Block {
    fn from_fn(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(f(i, j));
            }
        }
        Block { rows, cols, data }
    }

    fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Rows `i..i+R` in one pass (see [`rows`]): returns their dot products with `x` (`DOT`)
    /// and adds `Σ_r alpha_r row_r` to `y` (`AXPY`).
    fn group<const R: usize, const DOT: bool, const AXPY: bool>(
        &self,
        i: usize,
        x: &[f64],
        alpha: &[f64],
        y: &mut [f64],
    ) -> [f64; R] {
        let rs: [&[f64]; R] = std::array::from_fn(|r| self.row(i + r));
        let a: [f64; R] = std::array::from_fn(|r| if AXPY { alpha[r] } else { 0.0 });
        rows::<R, DOT, AXPY>(rs, x, a, y)
    }

    /// `y_rows += B x_cols` (`DOT`) and `y_cols += Bᵀ x_rows` (`AXPY`) in one pass over B,
    /// four rows at a time.
    fn sweep<const DOT: bool, const AXPY: bool>(
        &self,
        x_cols: &[f64],
        y_rows: &mut [f64],
        x_rows: &[f64],
        y_cols: &mut [f64],
    ) {
        let mut i = 0;
        while i < self.rows {
            let left = self.rows - i;
            let a = if AXPY { &x_rows[i..] } else { &[][..] };
            let d: &[f64] = if left >= 4 {
                &self.group::<4, DOT, AXPY>(i, x_cols, a, y_cols)
            } else if left >= 2 {
                &self.group::<2, DOT, AXPY>(i, x_cols, a, y_cols)
            } else {
                &self.group::<1, DOT, AXPY>(i, x_cols, a, y_cols)
            };
            if DOT {
                for (yr, dr) in y_rows[i..].iter_mut().zip(d) {
                    *yr += dr;
                }
            }
            i += d.len();
        }
    }

    /// `y += B x`.
    fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        self.sweep::<true, false>(x, y, &[], &mut []);
    }

    /// `y_rows += B x_cols` and `y_cols += Bᵀ x_rows` in one pass over B.
    fn mul_add_both(&self, x_cols: &[f64], y_rows: &mut [f64], x_rows: &[f64], y_cols: &mut [f64]) {
        self.sweep::<true, true>(x_cols, y_rows, x_rows, y_cols);
    }
}

/// A symmetric matrix as `σ I + V diag(w) Vᵀ`: the CA mortar's part of the support block.
///
/// Uniform intact mortar under sine modes is a multiple of the identity (the modes are
/// orthogonal under the discrete sum over evenly spaced springs, and under the integral for
/// continuous mortar); a defect, a cut last slab or a different unit length change it only over a
/// short stretch of track, which the modes resolve with a few dozen functions. So the
/// eigenvalues cluster at one value σ (their median) and only the eigenpairs away from it are
/// kept: those within `1e-13` of the largest eigenvalue's magnitude are dropped, which changes a
/// product by less than `n · 1e-13` of its scale (n = 200: 2e-11, inside the 1e-9 the operator
/// is held to; tested against the dense and per-spring paths). The threshold sits above the
/// eigen-solver's own rounding (~`n ε` = 2e-14), so intact mortar keeps none.
#[derive(Debug, Clone)]
struct ShiftedLowRank {
    shift: f64,
    /// Kept eigenvectors as rows.
    vectors: Block,
    /// Their eigenvalues minus the shift.
    weights: Vec<f64>,
    /// Work space: the projections `Vᵀ x`.
    proj: Vec<f64>,
}

impl ShiftedLowRank {
    fn new(m: DMatrix<f64>) -> Self {
        let n = m.nrows();
        if n == 0 {
            return ShiftedLowRank {
                shift: 0.0,
                vectors: Block::from_fn(0, 0, |_, _| 0.0),
                weights: Vec::new(),
                proj: Vec::new(),
            };
        }
        // Already σ I to the threshold (intact evenly spaced mortar)? With E = M − σ I and σ the
        // median diagonal entry, every eigenvalue lies within ‖E‖₂ ≤ ‖E‖_F of σ (Weyl), so
        // ‖E‖_F ≤ 1e-13 · max|M_ii| keeps no eigenpair under the rule below: no need to
        // decompose (that is most of a baseline run's preparation otherwise).
        let mut diag: Vec<f64> = m.diagonal().iter().copied().collect();
        diag.sort_by(f64::total_cmp);
        let sigma = diag[n / 2];
        let diag_scale = diag.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let off = m
            .iter()
            .enumerate()
            .map(|(e, v)| if e % (n + 1) == 0 { v - sigma } else { *v })
            .fold(0.0f64, |a, v| a + v * v)
            .sqrt();
        if off <= 1e-13 * diag_scale {
            return ShiftedLowRank {
                shift: sigma,
                vectors: Block::from_fn(0, n, |_, _| 0.0),
                weights: Vec::new(),
                proj: Vec::new(),
            };
        }
        // Symmetrise the rounding of the assembly before the eigen-decomposition.
        let sym = (&m + m.transpose()) * 0.5;
        let eig = sym.symmetric_eigen();
        let mut sorted: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        let shift = sorted[n / 2];
        let scale = sorted.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let keep: Vec<usize> = (0..n)
            .filter(|&i| (eig.eigenvalues[i] - shift).abs() > 1e-13 * scale)
            .collect();
        let vectors = Block::from_fn(keep.len(), n, |r, j| eig.eigenvectors[(j, keep[r])]);
        let weights: Vec<f64> = keep.iter().map(|&i| eig.eigenvalues[i] - shift).collect();
        ShiftedLowRank {
            shift,
            vectors,
            proj: vec![0.0; weights.len()],
            weights,
        }
    }

    /// `y += (σ I + V diag(w) Vᵀ) x`.
    fn mul_add(&mut self, x: &[f64], y: &mut [f64]) {
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += self.shift * xi;
        }
        if self.weights.is_empty() {
            return;
        }
        self.proj.iter_mut().for_each(|p| *p = 0.0);
        self.vectors.mul_add(x, &mut self.proj);
        for (p, w) in self.proj.iter_mut().zip(&self.weights) {
            *p *= w;
        }
        self.vectors
            .sweep::<false, true>(&[], &mut [], &self.proj, y);
    }

    /// Number of kept eigenpairs.
    fn rank(&self) -> usize {
        self.weights.len()
    }
}

/// The structured evaluation.
#[derive(Debug, Clone)]
pub struct StructuredTrack {
    n: usize,
    nr: usize,
    rail_k_diag: Vec<f64>,
    rail_c_diag: Vec<f64>,
    /// The rail's sine series at the (uniformly spaced) fasteners and its adjoint.
    rail_at_fasteners: UniformSineSeries,
    /// Rail displacement combination `k z + c ż` at each fastener, then the fastener force.
    fastener_force: Vec<f64>,
    kf: f64,
    cf: f64,
    /// Each slab's fastener and slab blocks, four slabs per pass.
    slabs: SlabBlocks,
    support_dof0: usize,
    nsup: usize,
    /// Support block: diagonal (bending + subgrade) and the mortar's part.
    sup_k_diag: Vec<f64>,
    sup_c_diag: Vec<f64>,
    sup_k_mortar: ShiftedLowRank,
    /// Common damping-to-stiffness ratio of every mortar spring, if they share one
    /// (`C = α K` for the mortar, so `K u + C v = K (u + α v)`).
    mortar_alpha: Option<f64>,
    /// Slab–support stiffness of all slabs stacked (slab coordinates × support modes), and the
    /// damping where it is not proportional.
    ksf: Block,
    csf: Option<Block>,
    sup_c_mortar: Option<ShiftedLowRank>,
}

/// Common ratio c/k of a set of springs, if every spring has it (to 1e-12 relative).
fn proportional_ratio(pairs: impl Iterator<Item = (f64, f64)>) -> Option<f64> {
    let mut ratio: Option<f64> = None;
    for (k, c) in pairs {
        if k == 0.0 {
            if c == 0.0 {
                continue;
            }
            return None;
        }
        let r = c / k;
        match ratio {
            None => ratio = Some(r),
            Some(r0) if (r - r0).abs() <= 1e-12 * r0.abs().max(r.abs()) => {}
            Some(_) => return None,
        }
    }
    Some(ratio.unwrap_or(0.0))
}

impl StructuredTrack {
    /// Builds the structured evaluation of an assembled track.
    pub fn new(t: &TrackModel) -> Self {
        let k0 = &t.stiffness_without_fasteners;
        let c0 = &t.damping_without_fasteners;
        let nr = t.rail.count;
        let rail_k_diag = (0..nr).map(|i| k0[(i, i)]).collect();
        let rail_c_diag = (0..nr).map(|i| c0[(i, i)]).collect();
        let nf = t.fasteners.len();
        let (x0, d) = match t.fasteners.as_slice() {
            [] => (0.0, 1.0),
            [f] => (f.x_m, 1.0),
            [f0, f1, ..] => (f0.x_m, f1.x_m - f0.x_m),
        };
        assert!(
            t.fasteners
                .iter()
                .enumerate()
                .all(|(i, f)| (f.x_m - (x0 + i as f64 * d)).abs() <= 1e-9 * t.length_m),
            "the track model lays fasteners at a uniform spacing"
        );
        let rail_at_fasteners =
            UniformSineSeries::new(nr, t.rail.length_m, t.rail.amplitude(), x0, d, nf);
        let nsup = t.support.as_ref().map_or(0, |s| s.count);
        let sd = t.support_dof0;
        let slabs: Vec<SlabBlock> = t
            .slabs
            .iter()
            .enumerate()
            .map(|(si, s)| {
                let (d0, ns) = (s.dof0, s.modes.count());
                let mine: Vec<usize> = (0..nf).filter(|&i| t.fasteners[i].slab == si).collect();
                let fasteners = mine.first().map_or(0..0, |&a| a..a + mine.len());
                assert!(
                    mine.iter().copied().eq(fasteners.clone()),
                    "the track model assigns fasteners to slabs in order along the track"
                );
                let mut w = vec![0.0; ns];
                let mut minus_at_fasteners = Vec::with_capacity(ns * mine.len());
                for i in fasteners.clone() {
                    s.modes.eval_into(t.fasteners[i].x_m - s.start_m, &mut w);
                    minus_at_fasteners.extend(w.iter().map(|v| -v));
                }
                let block = |m: &DMatrix<f64>| {
                    (0..ns * ns)
                        .map(|e| m[(d0 + e / ns, d0 + e % ns)])
                        .collect()
                };
                SlabBlock {
                    dof0: d0,
                    modes: ns,
                    fasteners,
                    minus_at_fasteners,
                    stiffness: block(k0),
                    damping: block(c0),
                }
            })
            .collect();
        let slabs = SlabBlocks::new(&slabs);
        let all_points = t.mortar_points.iter().flatten();
        let mortar_alpha =
            proportional_ratio(all_points.map(|p| (p.stiffness_n_per_m, p.damping_n_s_per_m)));
        // Slab–support coupling of every slab, stacked: rows are the slab coordinates nr..sd.
        let slab_rows = sd - nr;
        let ksf = Block::from_fn(slab_rows, nsup, |i, j| k0[(nr + i, sd + j)]);
        let csf = match mortar_alpha {
            Some(_) => None,
            None => Some(Block::from_fn(slab_rows, nsup, |i, j| c0[(nr + i, sd + j)])),
        };
        // Support block: bending and subgrade on the diagonal, the mortar as identity plus a
        // low-rank correction.
        let (mut sup_k_diag, mut sup_c_diag) = (vec![0.0; nsup], vec![0.0; nsup]);
        if let Some(sup) = &t.support {
            for j in 0..nsup {
                sup_k_diag[j] = sup.bending_omega2(j + 1) + t.subgrade.0 / sup.mass_per_m;
                sup_c_diag[j] = t.subgrade.1 / sup.mass_per_m;
            }
        }
        let mortar_part = |m: &DMatrix<f64>, base: &[f64]| {
            let block = DMatrix::from_fn(nsup, nsup, |i, j| {
                m[(sd + i, sd + j)] - if i == j { base[i] } else { 0.0 }
            });
            ShiftedLowRank::new(block)
        };
        let sup_k_mortar = mortar_part(k0, &sup_k_diag);
        let sup_c_mortar = match mortar_alpha {
            Some(_) => None,
            None => Some(mortar_part(c0, &sup_c_diag)),
        };
        StructuredTrack {
            n: t.dof(),
            nr,
            rail_k_diag,
            rail_c_diag,
            rail_at_fasteners,
            fastener_force: vec![0.0; nf],
            kf: t.fastener_kc.0,
            cf: t.fastener_kc.1,
            slabs,
            support_dof0: sd,
            nsup,
            sup_k_diag,
            sup_c_diag,
            sup_k_mortar,
            mortar_alpha,
            ksf,
            csf,
            sup_c_mortar,
        }
    }

    /// Eigenpairs kept in the support block's mortar part (stiffness, damping if not
    /// proportional) out of the support mode count: the size of its low-rank correction.
    pub fn support_mortar_rank(&self) -> (usize, Option<usize>, usize) {
        (
            self.sup_k_mortar.rank(),
            self.sup_c_mortar.as_ref().map(|c| c.rank()),
            self.nsup,
        )
    }

    /// `out = K u + C v`. `scratch` must hold at least `2 n` values.
    pub fn apply(&mut self, u: &[f64], v: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        crate::kernels::wide(
            #[inline(always)]
            || self.apply_body(u, v, out, scratch),
        )
    }

    #[inline(always)]
    fn apply_body(&mut self, u: &[f64], v: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        let (n, nr) = (self.n, self.nr);
        let (comb, comb2) = scratch[..2 * n].split_at_mut(n);
        // Diagonal terms of rail.
        for i in 0..nr {
            out[i] = self.rail_k_diag[i] * u[i] + self.rail_c_diag[i] * v[i];
        }
        out[nr..].iter_mut().for_each(|x| *x = 0.0);
        // Fastener layer: force F_i = k (z_r − z_s) + c (ż_r − ż_s) at each fastener.
        let (sd, ns_sup) = (self.support_dof0, self.nsup);
        for i in 0..sd {
            comb[i] = self.kf * u[i] + self.cf * v[i];
        }
        let f = &mut self.fastener_force;
        self.rail_at_fasteners.eval(&comb[..nr], f);
        // Each slab's fasteners (f += −S comb) and blocks, then the fastener forces on the rail.
        self.slabs.apply(comb, u, v, f, out);
        self.rail_at_fasteners.adjoint_add(f, &mut out[..nr]);
        let (out_head, out_sup) = out.split_at_mut(sd);
        if ns_sup > 0 {
            let nr = self.nr;
            let (us, vs) = (&u[nr..sd], &v[nr..sd]);
            let (uf, vf) = (&u[sd..], &v[sd..]);
            let os = &mut out_head[nr..];
            match (self.mortar_alpha, &self.csf) {
                (Some(a), _) => {
                    for j in 0..ns_sup {
                        comb2[j] = uf[j] + a * vf[j];
                    }
                    // The fastener pass is done: `comb` is free for the slab combination.
                    for (c, (x, y)) in comb.iter_mut().zip(us.iter().zip(vs)) {
                        *c = x + a * y;
                    }
                    self.ksf
                        .mul_add_both(&comb2[..ns_sup], os, &comb[..us.len()], out_sup);
                }
                (None, Some(csf)) => {
                    self.ksf.mul_add_both(uf, os, us, out_sup);
                    csf.mul_add_both(vf, os, vs, out_sup);
                }
                (None, None) => unreachable!("damping block present when not proportional"),
            }
        }
        if ns_sup > 0 {
            let (uf, vf) = (&u[sd..], &v[sd..]);
            for j in 0..ns_sup {
                out_sup[j] += self.sup_k_diag[j] * uf[j] + self.sup_c_diag[j] * vf[j];
            }
            match (self.mortar_alpha, &mut self.sup_c_mortar) {
                (Some(a), _) => {
                    for j in 0..ns_sup {
                        comb2[j] = uf[j] + a * vf[j];
                    }
                    self.sup_k_mortar.mul_add(&comb2[..ns_sup], out_sup);
                }
                (None, Some(c)) => {
                    self.sup_k_mortar.mul_add(uf, out_sup);
                    c.mul_add(vf, out_sup);
                }
                (None, None) => unreachable!("damping block present when not proportional"),
            }
        }
    }
}

/// One spring–damper between two layers, with the mode values of each side at its position.
#[derive(Debug, Clone)]
struct Spring {
    upper: (usize, Vec<f64>),
    lower: Option<(usize, Vec<f64>)>,
    k: f64,
    c: f64,
}

/// The paper's equations evaluated literally: modal bending terms plus every fastener and every
/// mortar spring summed over all modes at every step (eqs. 3, 13, 14).
#[derive(Debug, Clone)]
pub struct DirectTrack {
    diag_k: Vec<f64>,
    diag_c: Vec<f64>,
    springs: Vec<Spring>,
}

impl DirectTrack {
    /// Builds the per-spring evaluation from the track's layout (not from its matrices).
    pub fn new(t: &TrackModel) -> Self {
        let n = t.dof();
        let (mut diag_k, mut diag_c) = (vec![0.0; n], vec![0.0; n]);
        for (k, d) in diag_k.iter_mut().enumerate().take(t.rail.count) {
            *d = t.rail.bending_omega2(k + 1);
        }
        let mut springs = Vec::new();
        let slab_values = |s: usize, x: f64| {
            let sl = &t.slabs[s];
            let mut w = vec![0.0; sl.modes.count()];
            sl.modes.eval_into(x - sl.start_m, &mut w);
            (sl.dof0, w)
        };
        for (si, s) in t.slabs.iter().enumerate() {
            for j in 0..s.modes.count() {
                diag_k[s.dof0 + j] = s.modes.mass_kg * s.modes.omega2(j);
                if t.mortar_model == MortarModel::Traditional {
                    diag_k[s.dof0 + j] += t.traditional_mortar.0 * s.modes.length_m;
                    diag_c[s.dof0 + j] += t.traditional_mortar.1 * s.modes.length_m;
                }
            }
            for p in &t.mortar_points[si] {
                springs.push(Spring {
                    upper: slab_values(si, p.x_m),
                    lower: t
                        .support
                        .as_ref()
                        .map(|sup| (t.support_dof0, sup.eval(p.x_m))),
                    k: p.stiffness_n_per_m,
                    c: p.damping_n_s_per_m,
                });
            }
        }
        if let Some(sup) = &t.support {
            for m in 0..sup.count {
                diag_k[t.support_dof0 + m] =
                    sup.bending_omega2(m + 1) + t.subgrade.0 / sup.mass_per_m;
                diag_c[t.support_dof0 + m] = t.subgrade.1 / sup.mass_per_m;
            }
        }
        for f in &t.fasteners {
            springs.push(Spring {
                upper: (0, t.rail.eval(f.x_m)),
                lower: Some(slab_values(f.slab, f.x_m)),
                k: t.fastener_kc.0,
                c: t.fastener_kc.1,
            });
        }
        DirectTrack {
            diag_k,
            diag_c,
            springs,
        }
    }

    /// `out = K u + C v`, spring by spring.
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64]) {
        for i in 0..out.len() {
            out[i] = self.diag_k[i] * u[i] + self.diag_c[i] * v[i];
        }
        for s in &self.springs {
            let (o, w) = &s.upper;
            let (mut rel, mut relv) = (dot(w, &u[*o..*o + w.len()]), dot(w, &v[*o..*o + w.len()]));
            if let Some((ol, wl)) = &s.lower {
                rel -= dot(wl, &u[*ol..*ol + wl.len()]);
                relv -= dot(wl, &v[*ol..*ol + wl.len()]);
            }
            let f = s.k * rel + s.c * relv;
            axpy(f, w, &mut out[*o..*o + w.len()]);
            if let Some((ol, wl)) = &s.lower {
                axpy(-f, wl, &mut out[*ol..*ol + wl.len()]);
            }
        }
    }
}

/// The track's internal forces, evaluated by the chosen method.
#[derive(Debug, Clone)]
pub enum TrackForces {
    /// See [`StructuredTrack`].
    Structured(Box<StructuredTrack>),
    /// Dense assembled K and C.
    Dense(DMatrix<f64>, DMatrix<f64>),
    /// See [`DirectTrack`].
    Direct(DirectTrack),
}

impl TrackForces {
    /// Prepares the evaluation of `kind` for a track.
    pub fn new(kind: TrackOperator, t: &TrackModel) -> Self {
        match kind {
            TrackOperator::Structured => TrackForces::Structured(Box::new(StructuredTrack::new(t))),
            TrackOperator::Dense => TrackForces::Dense(t.stiffness.clone(), t.damping.clone()),
            TrackOperator::Direct => TrackForces::Direct(DirectTrack::new(t)),
        }
    }

    /// `out = K u + C v`; `scratch` holds at least `2 n` values.
    pub fn apply(&mut self, u: &[f64], v: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        match self {
            TrackForces::Structured(s) => s.apply(u, v, out, scratch),
            TrackForces::Dense(k, c) => {
                let n = out.len();
                let mut o = DVectorViewMut::from_slice(out, n);
                o.gemv(1.0, k, &DVectorView::from_slice(u, n), 0.0);
                o.gemv(1.0, c, &DVectorView::from_slice(v, n), 1.0);
            }
            TrackForces::Direct(d) => d.apply(u, v, out),
        }
    }
}
