//! Features of one window of a measured signal `x_0 … x_{N−1}` sampled every Δt.
//!
//! Time domain (on `x` as measured, no taper), with the population moments
//! `m_k = (1/N) Σ (x_n − x̄)^k`:
//! mean `x̄`, `std = √m_2`, `rms = √((1/N) Σ x_n²)`, `peak = max |x_n|`,
//! `peak_to_peak = max x − min x`, `crest_factor = peak / rms`, `skewness = m_3 / m_2^{3/2}`,
//! `kurtosis = m_4 / m_2²` (**Pearson**: 3 for a Gaussian, 1.5 for a sine, 1.8 for a uniform
//! distribution). Ratios with a zero denominator are `None` (null).
//!
//! Frequency domain: `y_n = w_n (x_n − x̄)` with the taper `w` (Hann by default),
//! `Y_k = Σ y_n e^{−2πi kn/N}`, one-sided bins `k = 0 … ⌊N/2⌋` at `f_k = k / (N Δt)` with
//! weights `c_k = 1` at 0 and at N/2 (N even), else 2. Band energy
//! `E[lo, hi) = Δt / (N U) · Σ_{lo ≤ f_k < hi} c_k |Y_k|²`, `U = (1/N) Σ w_n²`. By Parseval the
//! bands covering 0…Nyquist sum to `Δt Σ y_n² / U`: with no taper, exactly the window's
//! `Δt Σ (x_n − x̄)²`; with a taper, its estimate for a stationary signal (a sine of amplitude
//! A gets `A² T / 2`, T = N Δt). Unit: the signal's unit² × s. `dominant_frequency_hz` is the
//! `f_k` of the largest `|Y_k|` for k ≥ 1 (resolution `1/T`).

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use serde::{Deserialize, Serialize};

/// A frequency band `[lo, hi)` in Hz; `hi = None` reaches the Nyquist frequency, included.
pub type Band = (f64, Option<f64>);

/// Taper applied before the FFT (`dataset.features.taper`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Taper {
    /// Periodic Hann window `w_n = ½ (1 − cos(2π n / N))` (default).
    #[default]
    Hann,
    /// No taper.
    Rectangular,
}

/// Features of one window.
#[derive(Debug, Clone, PartialEq)]
pub struct Features {
    /// Number of samples N.
    pub samples: usize,
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Root mean square (of x, mean included).
    pub rms: f64,
    /// Largest |x|.
    pub peak: f64,
    /// max − min.
    pub peak_to_peak: f64,
    /// peak / rms (None when rms = 0).
    pub crest_factor: Option<f64>,
    /// m3 / m2^1.5 (None for a constant window).
    pub skewness: Option<f64>,
    /// Pearson kurtosis m4 / m2² (None for a constant window).
    pub kurtosis: Option<f64>,
    /// Frequency of the largest spectral line above 0 Hz (None when N < 2 or the spectrum is
    /// zero).
    pub dominant_frequency_hz: Option<f64>,
    /// Energy in each band, in the order given.
    pub band_energy: Vec<f64>,
}

/// Names of the scalar features, in column order (`band_energy` columns follow).
pub const SCALAR_NAMES: [&str; 10] = [
    "mean",
    "std",
    "rms",
    "peak",
    "peak_to_peak",
    "crest_factor",
    "skewness",
    "kurtosis",
    "dominant_frequency_hz",
    "samples",
];

/// Column suffix of a band: `energy_25_50hz`, `energy_800hz_nyquist`; `.` becomes `_`.
pub fn band_name(lo: f64, hi: Option<f64>) -> String {
    let num = |x: f64| format!("{x}").replace('.', "_");
    match hi {
        Some(h) => format!("energy_{}_{}hz", num(lo), num(h)),
        None => format!("energy_{}hz_nyquist", num(lo)),
    }
}

/// Computes the features of windows (reusing FFT plans across calls).
pub struct Extractor {
    planner: FftPlanner<f64>,
    plans: Vec<(usize, Arc<dyn Fft<f64>>)>,
}

impl Default for Extractor {
    fn default() -> Self {
        Extractor {
            planner: FftPlanner::new(),
            plans: Vec::new(),
        }
    }
}

fn taper(kind: Taper, n: usize) -> Vec<f64> {
    match kind {
        Taper::Rectangular => vec![1.0; n],
        Taper::Hann => (0..n)
            .map(|i| 0.5 * (1.0 - (2.0 * std::f64::consts::PI * i as f64 / n as f64).cos()))
            .collect(),
    }
}

impl Extractor {
    fn plan(&mut self, n: usize) -> Arc<dyn Fft<f64>> {
        if let Some((_, p)) = self.plans.iter().find(|(m, _)| *m == n) {
            return p.clone();
        }
        let p = self.planner.plan_fft_forward(n);
        self.plans.push((n, p.clone()));
        p
    }

    /// Features of `x` sampled every `dt_s`.
    pub fn features(&mut self, x: &[f64], dt_s: f64, bands: &[Band], kind: Taper) -> Features {
        let n = x.len();
        let nf = n.max(1) as f64;
        let mean = x.iter().sum::<f64>() / nf;
        let (mut m2, mut m3, mut m4, mut sq) = (0.0, 0.0, 0.0, 0.0);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for &v in x {
            let d = v - mean;
            let d2 = d * d;
            m2 += d2;
            m3 += d2 * d;
            m4 += d2 * d2;
            sq += v * v;
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let (m2, m3, m4) = (m2 / nf, m3 / nf, m4 / nf);
        let rms = (sq / nf).sqrt();
        let peak = if n == 0 { 0.0 } else { lo.abs().max(hi.abs()) };
        let moment = |num: f64, p: f64| (m2 > 0.0).then(|| num / m2.powf(p));
        let (dominant, band_energy) = self.spectrum(x, mean, dt_s, bands, kind);
        Features {
            samples: n,
            mean,
            std: m2.sqrt(),
            rms,
            peak,
            peak_to_peak: if n == 0 { 0.0 } else { hi - lo },
            crest_factor: (rms > 0.0).then(|| peak / rms),
            skewness: moment(m3, 1.5),
            kurtosis: moment(m4, 2.0),
            dominant_frequency_hz: dominant,
            band_energy,
        }
    }

    /// Dominant frequency and band energies (module docs).
    fn spectrum(
        &mut self,
        x: &[f64],
        mean: f64,
        dt_s: f64,
        bands: &[Band],
        kind: Taper,
    ) -> (Option<f64>, Vec<f64>) {
        let n = x.len();
        if n < 2 {
            return (None, vec![0.0; bands.len()]);
        }
        let w = taper(kind, n);
        let u = w.iter().map(|v| v * v).sum::<f64>() / n as f64;
        let mut buf: Vec<Complex<f64>> = x
            .iter()
            .zip(&w)
            .map(|(v, wi)| Complex::new(wi * (v - mean), 0.0))
            .collect();
        self.plan(n).process(&mut buf);
        let half = n / 2;
        let df = 1.0 / (n as f64 * dt_s);
        let mut energy = vec![0.0; bands.len()];
        let (mut best, mut best_k) = (0.0, 0usize);
        for (k, y) in buf.iter().enumerate().take(half + 1) {
            let p = y.norm_sqr();
            if k >= 1 && p > best {
                best = p;
                best_k = k;
            }
            let c = if k == 0 || (n.is_multiple_of(2) && k == half) {
                1.0
            } else {
                2.0
            };
            let f = k as f64 * df;
            for (e, &(lo, hi)) in energy.iter_mut().zip(bands) {
                if f >= lo && hi.is_none_or(|h| f < h) {
                    *e += c * p;
                }
            }
        }
        let scale = dt_s / (n as f64 * u);
        energy.iter_mut().for_each(|e| *e *= scale);
        ((best_k > 0).then_some(best_k as f64 * df), energy)
    }
}
