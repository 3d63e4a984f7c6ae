//! CA mortar under one slab (docs/model.md §6): the distributed spring–damper turned into weighted
//! points.
//!
//! Both the paper's discretised springs and the exact continuous integral are quadratures of the
//! same distributed layer, `∫ k(x) (Z_s − Z_f) φ dx ≈ Σ_p w_p k(x_p) (Z_s − Z_f)(x_p) φ(x_p)`:
//! `discrete` is the midpoint rule on `m0 = round(L/Δl)` units (the paper's model, with its own
//! discretisation error), `continuous` is composite Gauss–Legendre on the pieces between slab
//! ends and defect edges, exact to rounding for the mode products involved. `traditional`
//! bypasses points (diagonal form) and is handled by the track assembly.

use crate::params::Defect;

/// One mortar spring–damper (or quadrature point) under a slab.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MortarPoint {
    /// Position along the track (m): the slab start plus `offset_m`.
    pub x_m: f64,
    /// Position relative to the start of its slab (m). Slabs of the same length with the same
    /// mortar layout have bit-identical offsets, so their mode values are computed once.
    pub offset_m: f64,
    /// Stiffness (N/m).
    pub stiffness_n_per_m: f64,
    /// Damping (N s/m).
    pub damping_n_s_per_m: f64,
    /// Length of mortar the point stands for (m): its quadrature weight.
    pub weight_m: f64,
}

/// Distributed mortar properties with defects.
#[derive(Debug, Clone, Copy)]
pub struct MortarLayer<'a> {
    /// Intact stiffness per metre (N/m²).
    pub stiffness_n_per_m2: f64,
    /// Intact damping per metre (N s/m²).
    pub damping_n_s_per_m2: f64,
    /// Defects; where several overlap, the lowest factors apply.
    pub defects: &'a [Defect],
}

impl MortarLayer<'_> {
    /// (stiffness factor, damping factor) at x: a defect covers [start, end).
    pub fn factors_at(&self, x: f64) -> (f64, f64) {
        self.defects
            .iter()
            .filter(|d| d.length_m > 0.0 && d.start_m <= x && x < d.end_m())
            .fold((1.0, 1.0), |(k, c), d| {
                (k.min(d.stiffness_factor), c.min(d.damping_factor))
            })
    }

    /// The point at `offset` from the slab start `start`, standing for `weight_m` of mortar.
    fn point(&self, start: f64, offset: f64, weight_m: f64) -> MortarPoint {
        let x = start + offset;
        let (fk, fc) = self.factors_at(x);
        MortarPoint {
            x_m: x,
            offset_m: offset,
            stiffness_n_per_m: self.stiffness_n_per_m2 * weight_m * fk,
            damping_n_s_per_m: self.damping_n_s_per_m2 * weight_m * fc,
            weight_m,
        }
    }

    /// The paper's discretisation of the mortar under a slab on [start, start + length]: `m0 =
    /// round(length/Δl)` (at least 1) equal units, a point spring of `k_ca·length/m0` at each unit
    /// centre, scaled by the defect factors at that centre.
    pub fn discrete(&self, start: f64, length: f64, unit_length: f64) -> Vec<MortarPoint> {
        let m0 = ((length / unit_length).round() as usize).max(1);
        let w = length / m0 as f64;
        (0..m0)
            .map(|p| self.point(start, (p as f64 + 0.5) * w, w))
            .collect()
    }

    /// Exact integration of the mortar under a slab: composite Gauss–Legendre with sub-intervals
    /// no longer than `max_panel_m` on every piece between the slab ends and the defect edges.
    /// The pieces are laid out from the slab start (local coordinates), so slabs of one length
    /// without defect edges get the same offsets.
    pub fn continuous(&self, start: f64, length: f64, max_panel_m: f64) -> Vec<MortarPoint> {
        let mut cuts = vec![0.0, length];
        for d in self.defects {
            for e in [d.start_m - start, d.end_m() - start] {
                if e > 0.0 && e < length {
                    cuts.push(e);
                }
            }
        }
        cuts.sort_by(f64::total_cmp);
        cuts.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        let (nodes, weights) = gauss_legendre(GAUSS_POINTS);
        let mut out = Vec::new();
        for piece in cuts.windows(2) {
            let (a, b) = (piece[0], piece[1]);
            let panels = ((b - a) / max_panel_m).ceil().max(1.0) as usize;
            let h = (b - a) / panels as f64;
            for j in 0..panels {
                let lo = a + j as f64 * h;
                for (t, w) in nodes.iter().zip(&weights) {
                    out.push(self.point(start, lo + 0.5 * h * (t + 1.0), 0.5 * h * w));
                }
            }
        }
        out
    }
}

/// Gauss–Legendre points per panel of the continuous mortar.
pub const GAUSS_POINTS: usize = 16;

/// Nodes and weights of n-point Gauss–Legendre quadrature on [−1, 1] (Newton on P_n).
pub fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut x = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n.div_ceil(2) {
        let mut z = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, z);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * z * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            let pn = if n == 1 { z } else { p1 };
            let pm = if n == 1 { 1.0 } else { p0 };
            dp = n as f64 * (z * pn - pm) / (z * z - 1.0);
            let dz = pn / dp;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        x[i] = -z;
        x[n - 1 - i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
        w[n - 1 - i] = w[i];
    }
    (x, w)
}
