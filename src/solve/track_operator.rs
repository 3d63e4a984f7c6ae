//! Evaluation of the track's internal generalised forces `K u + C u̇` at every step, three ways:
//!
//! * [`TrackOperator::Structured`] (default): the fastener layer in physical space (rail and
//!   slab displacement at each fastener, fastener force, back-projection, one pass over the
//!   fastener mode table), slab and support blocks dense but only where they couple, and the
//!   mortar damping folded into the stiffness product where it is proportional
//!   (`C = α K` ⇒ `K u + C u̇ = K (u + α u̇)`).
//! * [`TrackOperator::Dense`]: the assembled dense matrices (what a straightforward
//!   implementation does).
//! * [`TrackOperator::Direct`]: the paper's formulation evaluated literally, every fastener
//!   and every mortar spring summed over all modes at every step — the reference the others are
//!   checked against.
//!
//! All three compute the same forces; they differ only in rounding.

use nalgebra::{DMatrix, DVectorView, DVectorViewMut};

use crate::model::track::TrackModel;
use crate::params::{MortarModel, TrackOperator};

/// Dot product. Fixed summation order (eight interleaved partial sums), so results do not
/// depend on threads; on x86-64 with AVX2 and FMA a fused multiply-add version is used (chosen
/// once per process from the CPU, so one machine always computes the same bits).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { dot_fma(a, b) };
        }
    }
    dot_portable(a, b)
}

macro_rules! dot_body {
    ($a:expr, $b:expr, $madd:expr) => {{
        let n = $a.len().min($b.len());
        let (a, b) = (&$a[..n], &$b[..n]);
        let mut acc = [0.0f64; 8];
        let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
        let (ra, rb) = (ca.remainder(), cb.remainder());
        for (x, y) in ca.zip(cb) {
            for k in 0..8 {
                acc[k] = $madd(x[k], y[k], acc[k]);
            }
        }
        let mut s =
            ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        for (x, y) in ra.iter().zip(rb) {
            s = $madd(*x, *y, s);
        }
        s
    }};
}

fn dot_portable(a: &[f64], b: &[f64]) -> f64 {
    dot_body!(a, b, |x: f64, y: f64, z: f64| x * y + z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_fma(a: &[f64], b: &[f64]) -> f64 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    // Four independent 4-lane accumulators hide the FMA latency.
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    let mut acc = [_mm256_setzero_pd(); 4];
    for (x, y) in ca.zip(cb) {
        for (k, slot) in acc.iter_mut().enumerate() {
            // SAFETY: each chunk holds 16 values; unaligned loads are allowed.
            unsafe {
                *slot = _mm256_fmadd_pd(
                    _mm256_loadu_pd(x.as_ptr().add(4 * k)),
                    _mm256_loadu_pd(y.as_ptr().add(4 * k)),
                    *slot,
                );
            }
        }
    }
    let (ca4, cb4) = (ra.chunks_exact(4), rb.chunks_exact(4));
    let (ra4, rb4) = (ca4.remainder(), cb4.remainder());
    for (x, y) in ca4.zip(cb4) {
        // SAFETY: each chunk holds 4 values.
        unsafe {
            acc[0] = _mm256_fmadd_pd(
                _mm256_loadu_pd(x.as_ptr()),
                _mm256_loadu_pd(y.as_ptr()),
                acc[0],
            );
        }
    }
    let sum = _mm256_add_pd(_mm256_add_pd(acc[0], acc[1]), _mm256_add_pd(acc[2], acc[3]));
    let mut lanes = [0.0f64; 4];
    // SAFETY: `lanes` holds four values.
    unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), sum) };
    let mut s = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
    for (x, y) in ra4.iter().zip(rb4) {
        s = x.mul_add(*y, s);
    }
    s
}

/// `y += alpha x` (fused multiply-add where the CPU has it, like [`dot`]).
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { axpy_fma(alpha, x, y) };
        }
    }
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_fma(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = alpha.mul_add(*xi, *yi);
    }
}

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

    /// `y += B x`.
    fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        for (i, yi) in y.iter_mut().enumerate().take(self.rows) {
            *yi += dot(self.row(i), x);
        }
    }

    /// `y_rows += B x_cols` and `y_cols += Bᵀ x_rows` in one pass over B.
    fn mul_add_both(&self, x_cols: &[f64], y_rows: &mut [f64], x_rows: &[f64], y_cols: &mut [f64]) {
        for i in 0..self.rows {
            let r = self.row(i);
            y_rows[i] += dot(r, x_cols);
            axpy(x_rows[i], r, y_cols);
        }
    }
}

/// Mortar coupling of one slab with the support layer.
#[derive(Debug, Clone)]
struct SlabBlocks {
    dof0: usize,
    ns: usize,
    /// Slab–slab stiffness and damping (bending + mortar, no fasteners).
    kss: Block,
    css: Block,
    /// Slab–support stiffness; damping is `alpha ·` it where proportional, else `csf`.
    ksf: Block,
    alpha: Option<f64>,
    csf: Option<Block>,
}

/// The structured evaluation.
#[derive(Debug, Clone)]
pub struct StructuredTrack {
    n: usize,
    nr: usize,
    rail_k_diag: Vec<f64>,
    rail_c_diag: Vec<f64>,
    /// Rail mode values at each fastener, row-major (fastener × rail mode).
    rail_at_fastener: Block,
    /// (slab index, slab mode values) at each fastener.
    slab_at_fastener: Vec<(usize, Vec<f64>)>,
    kf: f64,
    cf: f64,
    slabs: Vec<SlabBlocks>,
    support_dof0: usize,
    nsup: usize,
    /// Support block: diagonal (bending + subgrade) and mortar part.
    sup_k_diag: Vec<f64>,
    sup_c_diag: Vec<f64>,
    sup_k_mortar: Block,
    sup_alpha: Option<f64>,
    sup_c_mortar: Option<Block>,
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
        let rail_at_fastener = {
            let rows: Vec<Vec<f64>> = t.fasteners.iter().map(|f| t.rail.eval(f.x_m)).collect();
            Block::from_fn(rows.len(), nr, |i, j| rows[i][j])
        };
        let slab_at_fastener = t
            .fasteners
            .iter()
            .map(|f| {
                let s = &t.slabs[f.slab];
                let mut w = vec![0.0; s.modes.count()];
                s.modes.eval_into(f.x_m - s.start_m, &mut w);
                (f.slab, w)
            })
            .collect();
        let nsup = t.support.as_ref().map_or(0, |s| s.count);
        let sd = t.support_dof0;
        let slabs: Vec<SlabBlocks> = t
            .slabs
            .iter()
            .zip(&t.mortar_points)
            .map(|(s, pts)| {
                let (d0, ns) = (s.dof0, s.modes.count());
                let ksf = Block::from_fn(ns, nsup, |i, j| k0[(d0 + i, sd + j)]);
                let alpha = proportional_ratio(
                    pts.iter()
                        .map(|p| (p.stiffness_n_per_m, p.damping_n_s_per_m)),
                );
                let csf = match alpha {
                    Some(_) => None,
                    None => Some(Block::from_fn(ns, nsup, |i, j| c0[(d0 + i, sd + j)])),
                };
                SlabBlocks {
                    dof0: d0,
                    ns,
                    kss: Block::from_fn(ns, ns, |i, j| k0[(d0 + i, d0 + j)]),
                    css: Block::from_fn(ns, ns, |i, j| c0[(d0 + i, d0 + j)]),
                    ksf,
                    alpha,
                    csf,
                }
            })
            .collect();
        // Support block: subgrade and bending on the diagonal (as assembled), mortar elsewhere.
        let (mut sup_k_diag, mut sup_c_diag) = (vec![0.0; nsup], vec![0.0; nsup]);
        for j in 0..nsup {
            sup_k_diag[j] = k0[(sd + j, sd + j)];
            sup_c_diag[j] = c0[(sd + j, sd + j)];
        }
        let all_points = t.mortar_points.iter().flatten();
        let sup_alpha =
            proportional_ratio(all_points.map(|p| (p.stiffness_n_per_m, p.damping_n_s_per_m)));
        // The diagonal stays whole in `sup_*_diag`; the mortar block holds the off-diagonal part.
        let sup_k_mortar =
            Block::from_fn(
                nsup,
                nsup,
                |i, j| if i == j { 0.0 } else { k0[(sd + i, sd + j)] },
            );
        let sup_c_mortar = match sup_alpha {
            Some(_) => None,
            None => Some(Block::from_fn(nsup, nsup, |i, j| {
                if i == j {
                    0.0
                } else {
                    c0[(sd + i, sd + j)]
                }
            })),
        };
        StructuredTrack {
            n: t.dof(),
            nr,
            rail_k_diag,
            rail_c_diag,
            rail_at_fastener,
            slab_at_fastener,
            kf: t.fastener_kc.0,
            cf: t.fastener_kc.1,
            slabs,
            support_dof0: sd,
            nsup,
            sup_k_diag,
            sup_c_diag,
            sup_k_mortar,
            sup_alpha,
            sup_c_mortar,
        }
    }

    /// `out = K u + C v`. `scratch` must hold at least `2 n` values.
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64], scratch: &mut [f64]) {
        let (n, nr) = (self.n, self.nr);
        let (comb, comb2) = scratch[..2 * n].split_at_mut(n);
        // Diagonal terms of rail.
        for i in 0..nr {
            out[i] = self.rail_k_diag[i] * u[i] + self.rail_c_diag[i] * v[i];
        }
        out[nr..].iter_mut().for_each(|x| *x = 0.0);
        // Fastener layer: force F_i = k (z_r − z_s) + c (ż_r − ż_s) at each fastener.
        for i in 0..n {
            comb[i] = self.kf * u[i] + self.cf * v[i];
        }
        let (out_rail, out_rest) = out.split_at_mut(nr);
        for (i, (slab, xs)) in self.slab_at_fastener.iter().enumerate() {
            let row = self.rail_at_fastener.row(i);
            let d0 = self.slabs[*slab].dof0;
            let f = dot(row, &comb[..nr]) - dot(xs, &comb[d0..d0 + xs.len()]);
            axpy(f, row, out_rail);
            axpy(-f, xs, &mut out_rest[d0 - nr..d0 - nr + xs.len()]);
        }
        // Slab blocks and slab–support mortar coupling.
        let (sd, ns_sup) = (self.support_dof0, self.nsup);
        let (out_head, out_sup) = out.split_at_mut(sd);
        for b in &self.slabs {
            let (d0, ns) = (b.dof0, b.ns);
            let (us, vs) = (&u[d0..d0 + ns], &v[d0..d0 + ns]);
            let os = &mut out_head[d0..d0 + ns];
            b.kss.mul_add(us, os);
            b.css.mul_add(vs, os);
            if ns_sup == 0 {
                continue;
            }
            let (uf, vf) = (&u[sd..sd + ns_sup], &v[sd..sd + ns_sup]);
            match (b.alpha, &b.csf) {
                (Some(a), _) => {
                    for j in 0..ns_sup {
                        comb2[j] = uf[j] + a * vf[j];
                    }
                    // The fastener pass is done: `comb` is free for the slab combination.
                    for j in 0..ns {
                        comb[j] = us[j] + a * vs[j];
                    }
                    b.ksf
                        .mul_add_both(&comb2[..ns_sup], os, &comb[..ns], out_sup);
                }
                (None, Some(csf)) => {
                    b.ksf.mul_add_both(uf, os, us, out_sup);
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
            match (self.sup_alpha, &self.sup_c_mortar) {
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
    pub fn apply(&self, u: &[f64], v: &[f64], out: &mut [f64], scratch: &mut [f64]) {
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
