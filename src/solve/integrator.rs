//! Zhai's explicit two-step integration (SPEC §9):
//! `X_{n+1} = X_n + V_n Δt + (½ + ψ) A_n Δt² − ψ A_{n−1} Δt²`,
//! `V_{n+1} = V_n + (1 + φ) A_n Δt − φ A_{n−1} Δt`, with ψ = φ = 0 on the first step.
//! The state is owned by the caller; this module only advances it.

/// Zhai's method parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Zhai {
    /// ψ (default ½).
    pub psi: f64,
    /// φ (default ½).
    pub phi: f64,
}

impl Default for Zhai {
    fn default() -> Self {
        Zhai { psi: 0.5, phi: 0.5 }
    }
}

impl Zhai {
    /// Advances `x`, `v` by one step of `dt` given the accelerations `a` at this step and
    /// `a_prev` at the previous one; `first` selects ψ = φ = 0 (no history yet).
    #[inline]
    pub fn step(
        &self,
        dt: f64,
        first: bool,
        x: &mut [f64],
        v: &mut [f64],
        a: &[f64],
        a_prev: &[f64],
    ) {
        let (psi, phi) = if first {
            (0.0, 0.0)
        } else {
            (self.psi, self.phi)
        };
        let (cx0, cx1) = ((0.5 + psi) * dt * dt, psi * dt * dt);
        let (cv0, cv1) = ((1.0 + phi) * dt, phi * dt);
        for i in 0..x.len() {
            x[i] += v[i] * dt + cx0 * a[i] - cx1 * a_prev[i];
            v[i] += cv0 * a[i] - cv1 * a_prev[i];
        }
    }

    /// Spectral radius of one step applied to `ẍ + c ẋ + ω² x = 0` (c in 1/s, ω in rad/s).
    ///
    /// The amplification matrix is built on the dimensionless state `(x_n, Δt v_n, Δt² a_{n−1})`
    /// with `Ω = ωΔt` and `ĉ = cΔt`, so its entries are of order one and its eigenvalues are
    /// accurate to rounding (a dimensional matrix spans ten decades and misplaces them by ~1e-8).
    pub fn spectral_radius(&self, omega: f64, c: f64, dt: f64) -> f64 {
        let (w2, ch) = ((omega * dt).powi(2), c * dt);
        let (psi, phi) = (self.psi, self.phi);
        // Δt² a_n = −Ω² x_n − ĉ (Δt v_n)
        let m = nalgebra::Matrix3::new(
            1.0 - (0.5 + psi) * w2,
            1.0 - (0.5 + psi) * ch,
            -psi,
            -(1.0 + phi) * w2,
            1.0 - (1.0 + phi) * ch,
            -phi,
            -w2,
            -ch,
            0.0,
        );
        m.complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }

    /// Largest stable step (s) for `ẍ + c ẋ + ω² x = 0`: bisection on the spectral radius
    /// (≤ 1 + 1e-12), relative accuracy 1e-10, searching upward from `max(ω, c) Δt = 0.25`.
    pub fn stable_dt(&self, omega: f64, c: f64) -> f64 {
        if omega <= 0.0 && c <= 0.0 {
            return f64::INFINITY;
        }
        let rate = omega.max(c);
        let stable = |h: f64| self.spectral_radius(omega, c, h) <= 1.0 + 1e-12;
        let (mut lo, mut hi) = (0.25 / rate, 0.25 / rate);
        if !stable(lo) {
            lo = 0.0;
        }
        while lo > 0.0 && stable(hi) {
            lo = hi;
            hi *= 2.0;
            if hi * rate > 1e3 {
                return hi;
            }
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if stable(mid) {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo <= 1e-10 * lo {
                break;
            }
        }
        lo
    }
}
