//! The wide–narrow joints between CRTS II slabs: a bending and a shear spring between the ends
//! of adjacent slabs.
//!
//! After laying, CRTS II slabs are tied end to end by tensioned steel bars in the wide–narrow
//! joints, which are then filled with concrete, so the slab layer works as one band. A joint
//! is modelled as a short beam of length a (the narrow joint) between the two slab ends, with
//! the slab's section:
//!
//! * bending: a moment M over a length a of flexural rigidity E I turns the two faces by
//!   `θ = M a / (E I)`, so `k_θ = E_s I_s / a` (N m/rad) with the slab's own `E_s I_s`. The
//!   bars lie near mid-depth, on the section's neutral axis, and add `E_b A_b z²` ≈ 0 to it;
//! * shear: a force V over the same length displaces the faces by `δ = V a / (κ G A)`, with the
//!   concrete and the bars acting in parallel, so `k_v = κ (G_c A_c + G_b A_b) / a` (N/m), with
//!   the rectangular section's shear coefficient κ = 5/6.
//!
//! With the defaults (a = 0.05 m, E_s I_s = 4e7 N m², G_c A_c = 1.48e10 · 0.255 N,
//! G_b A_b = 7.9e10 · 9.42e-4 N): `k_θ` = 8.0e8 N m/rad and `k_v` = 6.4e10 N/m per rail,
//! stiff against the slab itself (`E_s I_s / L_s` = 6.2e6 N m/rad, the mortar under one slab
//! 8e9 N/m), so an intact joint makes the band practically continuous. A crack or an opened
//! joint is a [`JointDefect`] factor on either spring. The springs carry no damping.
//!
//! Accuracy and cost. Every free–free slab mode has zero end moment, so the moment an intact
//! joint carries is built up only over a length ~ L/N near the slab end: near a joint the
//! response converges like 1/N in the slab mode count N (a point load on a stiff joint: the
//! deflection under it −38 % at N = 10, −5 % at N = 80; away from the joints and for the
//! modes that do not bend the joint, much faster). The stiff springs also raise the highest
//! frequency of the track (paper baseline: ω_max 2.4e4 → 3.4e4 rad/s), which caps an explicit
//! step: Zhai's method at the paper's resolution needs 5.9e-5 s instead of 1.3e-4 s
//! (`run.dt_s = "auto"` finds it). The split scheme solves the joints implicitly
//! (`solve::implicit_joints`) and keeps the free slabs' step (1.03e-4 s at the default
//! numerics).

use crate::params::{JointDefect, JointModel, Track};

/// Shear coefficient κ of a rectangular section (Timoshenko; Cowper gives 10(1+ν)/(12+11ν) =
/// 0.85 at ν = 0.2, within 2 %).
pub const RECTANGLE_SHEAR_COEFFICIENT: f64 = 5.0 / 6.0;

/// One joint between slab `left` and slab `left + 1` (indices into the track's slabs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlabJoint {
    /// Index of the slab on the left of the joint.
    pub left: usize,
    /// Position (m): the left slab's end.
    pub x_m: f64,
    /// Bending spring between the slab ends' slopes (N m/rad).
    pub bending_n_m_per_rad: f64,
    /// Shear spring between the slab ends' deflections (N/m).
    pub shear_n_per_m: f64,
}

/// Bending (N m/rad) and shear (N/m) springs of an intact joint of `track` (module doc).
pub fn intact_stiffness(track: &Track) -> (f64, f64) {
    let j = &track.slab.joints;
    let bending = track.slab.flexural_rigidity_n_m2 / j.width_m;
    let shear = RECTANGLE_SHEAR_COEFFICIENT
        * (j.concrete_shear_modulus_pa * j.concrete_area_m2
            + j.bar_shear_modulus_pa * j.bar_area_m2)
        / j.width_m;
    (bending, shear)
}

/// The joints of `track` between slabs whose left ends are `slab_starts` (m, in order; the last
/// slab has no joint on its right): none for `free` slabs. Where several joint defects name
/// one joint, the lowest factors apply.
pub fn joints(track: &Track, slab_starts: &[f64]) -> Vec<SlabJoint> {
    if track.slab.joints.model == JointModel::Free {
        return Vec::new();
    }
    let (kb, kv) = intact_stiffness(track);
    let factors = |i: usize| {
        track
            .joint_defects
            .iter()
            .filter(|d: &&JointDefect| d.joint == i + 1)
            .fold((1.0f64, 1.0f64), |(b, v), d| {
                (b.min(d.bending_factor), v.min(d.shear_factor))
            })
    };
    slab_starts
        .windows(2)
        .enumerate()
        .map(|(i, s)| {
            let (fb, fv) = factors(i);
            SlabJoint {
                left: i,
                x_m: s[1],
                bending_n_m_per_rad: kb * fb,
                shear_n_per_m: kv * fv,
            }
        })
        .collect()
}
