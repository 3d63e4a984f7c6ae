//! Labels of a stretch of track `[a, b)` from the run's defects `[c, d)` (start, start + length).
//!
//! Only *effective* defects count: length above 0 and a stiffness or damping factor below 1 (a
//! defect with both factors 1 is intact mortar). `defect_overlap_m` is the length of the union
//! of their overlaps with `[a, b)` (defects overlapping each other are not counted twice);
//! `defect_stiffness_factor` the lowest stiffness factor among the defects overlapping it (the
//! most deteriorated), 1.0 when none does; `defect_present` is `overlap ≥ threshold` (and
//! overlap > 0); `defect_distance_m` the distance from the stretch's reference point (window
//! centre, or wayside sensor) to the nearest effective defect centre, `None` (null) when the run
//! has no effective defect.

use crate::params::Defect;

/// Labels of one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labels {
    /// Length of track in the window over effective defects (m).
    pub overlap_m: f64,
    /// `overlap_m` / window length.
    pub overlap_fraction: f64,
    /// Lowest stiffness factor among overlapping defects; 1.0 for an intact window.
    pub stiffness_factor: f64,
    /// Overlap at least the threshold.
    pub present: bool,
    /// Distance from the reference point to the nearest effective defect centre (m).
    pub distance_m: Option<f64>,
}

/// Whether a defect changes the mortar.
pub fn is_effective(d: &Defect) -> bool {
    d.length_m > 0.0 && (d.stiffness_factor < 1.0 || d.damping_factor < 1.0)
}

/// Labels of `[a, b)` with reference point `at` (m); `present_min_overlap_m` is the threshold.
pub fn label(defects: &[Defect], a: f64, b: f64, at: f64, present_min_overlap_m: f64) -> Labels {
    let effective: Vec<&Defect> = defects.iter().filter(|d| is_effective(d)).collect();
    let mut pieces: Vec<(f64, f64, f64)> = effective
        .iter()
        .filter_map(|d| {
            let (lo, hi) = (a.max(d.start_m), b.min(d.end_m()));
            (hi > lo).then_some((lo, hi, d.stiffness_factor))
        })
        .collect();
    pieces.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut overlap = 0.0;
    let mut reach = f64::NEG_INFINITY;
    for &(lo, hi, _) in &pieces {
        let from = lo.max(reach);
        if hi > from {
            overlap += hi - from;
        }
        reach = reach.max(hi);
    }
    let stiffness_factor = pieces.iter().map(|p| p.2).fold(1.0, f64::min);
    let distance_m = effective
        .iter()
        .map(|d| (at - d.centre_m()).abs())
        .min_by(f64::total_cmp);
    Labels {
        overlap_m: overlap,
        overlap_fraction: overlap / (b - a),
        stiffness_factor,
        present: overlap > 0.0 && overlap >= present_min_overlap_m,
        distance_m,
    }
}
