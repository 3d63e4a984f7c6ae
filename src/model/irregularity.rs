//! Vertical rail irregularity (docs/model.md §8): German low/high-disturbance spectra sampled from
//! a seed, a smooth rail, or a user profile.
//!
//! A sampled profile is `Z_0(x) = Σ_k sqrt(2 S(Ω_k) ΔΩ) cos(Ω_k x + φ_k)` over the frequencies
//! `Ω_k = k ΔΩ` inside the wavelength band, `ΔΩ = 2π / L_p`, with phases from ChaCha8 seeded by
//! the run's seed. It is evaluated once on a fine periodic grid by an inverse FFT (exactly the
//! sum above at the grid points) and read between grid points by 4-point cubic interpolation.

use std::f64::consts::PI;
use std::path::Path;

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rustfft::num_complex::Complex;

use crate::error::{Error, Result};

/// Largest irregularity CSV accepted (bytes): 256 MiB, about ten million `x_m,z_m` rows (a
/// 10 km profile at 1 mm); anything larger, or an endless device, is refused before it fills
/// the memory.
pub const MAX_CSV_BYTES: u64 = 256 << 20;

/// A German vertical irregularity spectrum `S(Ω) = A_v Ω_c² / ((Ω² + Ω_r²)(Ω² + Ω_c²))`
/// (one-sided, m²/(rad/m)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GermanSpectrum {
    /// Roughness constant A_v (m rad).
    pub a_v: f64,
    /// Cut-off Ω_c (rad/m).
    pub omega_c: f64,
    /// Cut-off Ω_r (rad/m).
    pub omega_r: f64,
}

impl GermanSpectrum {
    /// Low-disturbance line (A_v = 4.032e-7 m rad).
    pub const LOW: GermanSpectrum = GermanSpectrum {
        a_v: 4.032e-7,
        omega_c: 0.8246,
        omega_r: 0.0206,
    };
    /// High-disturbance line (A_v = 1.080e-6 m rad).
    pub const HIGH: GermanSpectrum = GermanSpectrum {
        a_v: 1.080e-6,
        omega_c: 0.8246,
        omega_r: 0.0206,
    };

    /// Spectral density at spatial angular frequency Ω (rad/m).
    pub fn density(&self, omega: f64) -> f64 {
        let w2 = omega * omega;
        self.a_v * self.omega_c.powi(2)
            / ((w2 + self.omega_r.powi(2)) * (w2 + self.omega_c.powi(2)))
    }

    /// `∫_{Ω1}^{Ω2} S dΩ` in closed form (partial fractions), m².
    pub fn band_variance(&self, omega1: f64, omega2: f64) -> f64 {
        let (c, r) = (self.omega_c, self.omega_r);
        let f = |w: f64| (w / r).atan() / r - (w / c).atan() / c;
        self.a_v * c * c / (c * c - r * r) * (f(omega2) - f(omega1))
    }
}

/// An irregularity profile along the track.
#[derive(Debug, Clone, PartialEq)]
pub enum Profile {
    /// Smooth rail.
    Flat,
    /// Periodic samples `values[i] = Z_0(i dx)`, period `values.len() · dx`.
    Grid {
        /// Grid spacing (m).
        dx: f64,
        /// Samples (m).
        values: Vec<f64>,
    },
    /// Measured points, linearly interpolated (x strictly increasing, m).
    Table {
        /// Positions (m).
        x: Vec<f64>,
        /// Irregularity (m), positive where the rail lies low.
        z: Vec<f64>,
    },
}

/// Frequencies and amplitudes of a sampled spectrum: the discrete set behind a [`Profile::Grid`].
#[derive(Debug, Clone, PartialEq)]
pub struct SpectralSample {
    /// Period L_p of the profile (m); ΔΩ = 2π/L_p.
    pub period_m: f64,
    /// Grid spacing (m).
    pub dx_m: f64,
    /// (index k, amplitude a_k in m, phase φ_k in rad) for every Ω_k = k ΔΩ in the band.
    pub components: Vec<(usize, f64, f64)>,
}

impl SpectralSample {
    /// Draws the phases of a German spectrum over the wavelength band [λ_min, λ_max] (m).
    ///
    /// The period is at least 1024 m and four times the longest wavelength, so the profile under
    /// a given seed and band does not depend on the track length (up to 1 km); the grid has at
    /// least 64 points per shortest wavelength.
    pub fn german(
        spectrum: &GermanSpectrum,
        seed: u64,
        lambda_min: f64,
        lambda_max: f64,
        track_length: f64,
    ) -> Self {
        let (period, dx) = Self::grid(lambda_min, lambda_max, track_length);
        let d_omega = 2.0 * PI / period;
        let (w_lo, w_hi) = (2.0 * PI / lambda_max, 2.0 * PI / lambda_min);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let k_lo = (w_lo / d_omega).ceil() as usize;
        let k_hi = (w_hi / d_omega).floor() as usize;
        let components = (k_lo..=k_hi)
            .map(|k| {
                let phase =
                    2.0 * PI * ((rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64));
                let omega = k as f64 * d_omega;
                (k, (2.0 * spectrum.density(omega) * d_omega).sqrt(), phase)
            })
            .collect();
        SpectralSample {
            period_m: period,
            dx_m: dx,
            components,
        }
    }

    /// Period and grid spacing (m) of the profile of [`SpectralSample::german`]: the period a
    /// power of two of at least 1024 m, four longest wavelengths and 1.01 track lengths; the
    /// spacing a power of two of at most 1/64 m and 1/64 of the shortest wavelength. The grid
    /// holds `period / dx` points.
    pub fn grid(lambda_min: f64, lambda_max: f64, track_length: f64) -> (f64, f64) {
        let period = (1024f64)
            .max((4.0 * lambda_max).log2().ceil().exp2())
            .max((track_length * 1.01).log2().ceil().exp2());
        let dx = (1.0 / 64f64).min((lambda_min / 64.0).log2().floor().exp2());
        (period, dx)
    }

    /// The exact sum at x (m) — slow; for checks and plots.
    pub fn eval_exact(&self, x: f64) -> f64 {
        let d_omega = 2.0 * PI / self.period_m;
        self.components
            .iter()
            .map(|&(k, a, p)| a * (k as f64 * d_omega * x + p).cos())
            .sum()
    }

    /// Variance of the profile over one period, `Σ a_k²/2` (m²).
    pub fn variance(&self) -> f64 {
        self.components.iter().map(|&(_, a, _)| 0.5 * a * a).sum()
    }

    /// Evaluates the sum on the periodic grid by one inverse FFT.
    pub fn to_profile(&self) -> Profile {
        let n = (self.period_m / self.dx_m).round() as usize;
        let mut buf = vec![Complex::new(0.0, 0.0); n];
        for &(k, a, p) in &self.components {
            buf[k % n] += Complex::from_polar(a, p);
        }
        crate::numerics::kernels::inverse_fft(n).process(&mut buf);
        Profile::Grid {
            dx: self.dx_m,
            values: buf.iter().map(|c| c.re).collect(),
        }
    }
}

impl Profile {
    /// Reads a CSV profile of `x_m,z_m` rows (a non-numeric first line is a header; `#` starts a
    /// comment). x must increase strictly.
    /// Refusals quote at most a short escaped excerpt of the offending line, since the file
    /// may be anything the user pointed at, and files above [`MAX_CSV_BYTES`] are refused.
    pub fn from_csv(path: &Path) -> Result<Profile> {
        let text = crate::store::read_text_capped(path, MAX_CSV_BYTES)?;
        let bad = |line: usize, reason: String| Error::Parse {
            file: path.display().to_string(),
            path: format!("line {line}"),
            reason,
        };
        let (mut xs, mut zs) = (Vec::new(), Vec::new());
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let parsed: Option<(f64, f64)> = match fields.as_slice() {
                [a, b] => a.parse().ok().zip(b.parse().ok()),
                _ => None,
            };
            match parsed {
                Some((x, z)) if x.is_finite() && z.is_finite() => {
                    if let Some(&last) = xs.last() {
                        if x <= last {
                            return Err(bad(
                                i + 1,
                                format!("x = {x} does not increase (previous {last})"),
                            ));
                        }
                    }
                    xs.push(x);
                    zs.push(z);
                }
                _ if xs.is_empty() && i == 0 => {} // header
                _ => {
                    return Err(bad(
                        i + 1,
                        format!(
                            "expected two numbers `x_m,z_m`, got {}",
                            crate::store::excerpt(raw)
                        ),
                    ))
                }
            }
        }
        if xs.len() < 2 {
            return Err(bad(0, "a profile needs at least two points".into()));
        }
        Ok(Profile::Table { x: xs, z: zs })
    }

    /// The x range (m) where the profile is defined.
    pub fn coverage(&self) -> (f64, f64) {
        match self {
            Profile::Table { x, .. } => (x[0], x[x.len() - 1]),
            _ => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }

    /// Irregularity at x (m).
    pub fn at(&self, x: f64) -> f64 {
        match self {
            Profile::Flat => 0.0,
            Profile::Grid { dx, values } => {
                let n = values.len();
                let s = x / dx;
                let i = s.floor();
                let t = s - i;
                let i = (i as i64).rem_euclid(n as i64) as usize;
                let v = |o: usize| values[(i + n + o - 1) % n];
                let (p0, p1, p2, p3) = (v(0), v(1), v(2), v(3));
                // 4-point Lagrange cubic through i−1, i, i+1, i+2.
                let a = -t * (t - 1.0) * (t - 2.0) / 6.0;
                let b = (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0;
                let c = -(t + 1.0) * t * (t - 2.0) / 2.0;
                let d = (t + 1.0) * t * (t - 1.0) / 6.0;
                a * p0 + b * p1 + c * p2 + d * p3
            }
            Profile::Table { x: xs, z: zs } => {
                let j = xs.partition_point(|&xi| xi <= x);
                if j == 0 {
                    return zs[0];
                }
                if j >= xs.len() {
                    return zs[zs.len() - 1];
                }
                let t = (x - xs[j - 1]) / (xs[j] - xs[j - 1]);
                zs[j - 1] + t * (zs[j] - zs[j - 1])
            }
        }
    }
}

/// Raised-cosine fade-in factor `r(t)` over `fade_s` seconds (1 after).
pub fn fade_in(t: f64, fade_s: f64) -> f64 {
    if t >= fade_s {
        1.0
    } else if t <= 0.0 {
        0.0
    } else {
        0.5 * (1.0 - (PI * t / fade_s).cos())
    }
}
