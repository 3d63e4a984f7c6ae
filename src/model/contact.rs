//! Hertz wheel–rail contact (docs/model.md §3): `P = (δ/G)^{3/2}` for δ > 0, else 0 (loss of
//! contact).

/// Hertz contact law of one wheel on one rail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hertz {
    /// Contact constant G (m/N^{2/3}).
    pub g: f64,
}

impl Hertz {
    /// `G = 3.86 R^{−0.115} × 10⁻⁸ m/N^{2/3}` for rolling radius R (m).
    pub fn for_wheel_radius(radius_m: f64) -> Self {
        Hertz {
            g: 3.86e-8 * radius_m.powf(-0.115),
        }
    }

    /// Contact force (N) for compression δ (m, positive = wheel pressed into rail).
    pub fn force(&self, delta_m: f64) -> f64 {
        if delta_m > 0.0 {
            // r^{3/2} as r·√r: within two roundings of `powf(1.5)` at a fraction of its cost
            // (it is evaluated for every wheel at every step).
            let r = delta_m / self.g;
            r * r.sqrt()
        } else {
            0.0
        }
    }

    /// Tangent stiffness dP/dδ (N/m) at compression δ.
    pub fn stiffness(&self, delta_m: f64) -> f64 {
        if delta_m > 0.0 {
            1.5 * (delta_m / self.g).sqrt() / self.g
        } else {
            0.0
        }
    }

    /// Compression (m) that carries force P (N).
    pub fn compression(&self, force_n: f64) -> f64 {
        self.g * force_n.max(0.0).powf(2.0 / 3.0)
    }
}
