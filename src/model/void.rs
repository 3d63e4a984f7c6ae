//! Mortar voids with a gap: over the void the slab has no mortar contact until it has moved the
//! gap toward the support layer; then the intact mortar acts on the further motion. Each mortar
//! point of the void (unit centre of the `discrete` mortar, quadrature point of the
//! `continuous` one) is a unilateral spring–damper:
//! `F = k_p (d − g) + c_p ḋ` while `d > g`, else 0, with `d` the slab's displacement minus the
//! support's (positive toward the support) and `g` the gap. The linear track keeps the void
//! open (a defect with both factors 0); these forces are added at every step.

use std::collections::BTreeMap;

use super::track::ModalSpring;

/// One void: its gap and the unilateral springs at its mortar points.
#[derive(Debug, Clone, PartialEq)]
pub struct VoidContact {
    /// Gap g (m).
    pub gap_m: f64,
    /// The intact mortar's springs at the void's points (k_p, c_p of the point's share).
    pub springs: Vec<ModalSpring>,
}

impl VoidContact {
    /// Adds the closed springs' forces to `out` (generalised forces, the `K u + C u̇` side) and
    /// says whether any point was closed.
    pub fn add_forces(&self, u: &[f64], v: &[f64], out: &mut [f64]) -> bool {
        let mut closed = false;
        for s in &self.springs {
            closed |= s.apply_beyond(self.gap_m, u, v, out);
        }
        closed
    }
}

/// The voids of a run and how many steps each has been closed (at any of its points).
#[derive(Debug, Clone, PartialEq)]
pub struct VoidContacts {
    voids: Vec<VoidContact>,
    closed_steps: Vec<usize>,
}

impl VoidContacts {
    /// Contacts of `voids`, none closed yet.
    pub fn new(voids: &[VoidContact]) -> Self {
        VoidContacts {
            voids: voids.to_vec(),
            closed_steps: vec![0; voids.len()],
        }
    }

    /// Adds every void's contact forces at one step to `out` and counts the closed voids.
    pub fn add_forces(&mut self, u: &[f64], v: &[f64], out: &mut [f64]) {
        for (void, n) in self.voids.iter().zip(&mut self.closed_steps) {
            if void.add_forces(u, v, out) {
                *n += 1;
            }
        }
    }

    /// Steps each void was closed, in `track.voids` order.
    pub fn closed_steps(&self) -> &[usize] {
        &self.closed_steps
    }

    /// Records `void<i>_closed_steps` (i from 1, in `track.voids` order) into `metrics`.
    pub fn record(&self, metrics: &mut BTreeMap<String, f64>) {
        for (i, n) in self.closed_steps.iter().enumerate() {
            metrics.insert(format!("void{}_closed_steps", i + 1), *n as f64);
        }
    }
}
