//! The measurement chain: what turns a solver history into what a sensor records.
//!
//! solver samples (Δt) → zero-phase anti-alias low-pass → resampling to `sample_rate_hz` →
//! + white Gaussian noise of the stated RMS → zero-phase band-pass.
//!
//! Filters are Kaiser-windowed sinc FIRs of odd length 2h + 1, applied centred, so their phase
//! is exactly zero and their output at a sample depends only on the inputs within h samples of
//! it. That support is the chain's *margin*: windows closer than the margin to either end of a
//! record are not used (see [`Chain::margin_s`]), so the way the ends are padded never reaches
//! a feature.
//!
//! - Anti-alias: pass band up to [`ANTI_ALIAS_PASS`] × the output Nyquist frequency, stop band
//!   from the output Nyquist frequency on, [`ANTI_ALIAS_DB`] dB: whatever folds back into the
//!   pass band on resampling is attenuated at least that much.
//! - Band-pass: pass band `[low, high]`, stop bands below `low − transition` and above
//!   `high + transition`, [`BAND_PASS_DB`] dB, unit gain at the band centre within the ripple
//!   `10^(−A/20)`; zero gain at 0 Hz.
//! - Noise: ChaCha8 seeded with SHA-256 of (study noise seed, run id, channel name), Gaussian by
//!   Box–Muller: the same run and channel always get the same noise, whatever the thread.

use std::f64::consts::PI;

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sha2::{Digest, Sha256};

/// Stop-band attenuation of the anti-alias filter (dB).
pub const ANTI_ALIAS_DB: f64 = 80.0;
/// Pass-band edge of the anti-alias filter as a fraction of the output Nyquist frequency.
pub const ANTI_ALIAS_PASS: f64 = 0.8;
/// Stop-band attenuation of the band-pass filter (dB).
pub const BAND_PASS_DB: f64 = 60.0;

/// A symmetric FIR filter of odd length, applied centred (zero phase).
#[derive(Debug, Clone, PartialEq)]
pub struct Fir {
    /// Taps h_0 … h_{2m}; the output at sample i is Σ_k h_k x_{i+k−m}.
    pub taps: Vec<f64>,
}

/// Modified Bessel function of the first kind, order 0 (power series, to 1e-17 relative).
fn bessel_i0(x: f64) -> f64 {
    let (mut sum, mut term, q) = (1.0, 1.0, 0.25 * x * x);
    for k in 1..500 {
        term *= q / (k as f64 * k as f64);
        sum += term;
        if term < 1e-17 * sum {
            break;
        }
    }
    sum
}

/// Kaiser's β for a stop-band attenuation of `a_db` dB (Kaiser 1974).
fn kaiser_beta(a_db: f64) -> f64 {
    if a_db > 50.0 {
        0.1102 * (a_db - 8.7)
    } else if a_db >= 21.0 {
        0.5842 * (a_db - 21.0).powf(0.4) + 0.07886 * (a_db - 21.0)
    } else {
        0.0
    }
}

/// Attenuation of each of the band-pass's two low-passes: 6 dB deeper, as their ripples add.
fn band_pass_db_each(a_db: f64) -> f64 {
    a_db + 20.0 * 2f64.log10()
}

/// Half length m of a Kaiser FIR (2m + 1 taps) reaching `a_db` dB with a transition band of
/// `transition` cycles per sample: order `(A − 7.95) / (2.285 · 2π · transition)`.
fn kaiser_half_len(a_db: f64, transition: f64) -> usize {
    let order = (a_db - 7.95) / (2.285 * 2.0 * PI * transition);
    (order / 2.0).ceil().max(1.0) as usize
}

/// Windowed-sinc low-pass taps with cutoff `fc` (cycles per sample), half length m, Kaiser β,
/// scaled to unit gain at 0 Hz.
fn sinc_taps(fc: f64, m: usize, beta: f64) -> Vec<f64> {
    let i0b = bessel_i0(beta);
    let mut h: Vec<f64> = (0..=2 * m)
        .map(|n| {
            let k = n as f64 - m as f64;
            let sinc = if k == 0.0 {
                2.0 * fc
            } else {
                (2.0 * PI * fc * k).sin() / (PI * k)
            };
            let r = k / m as f64;
            sinc * bessel_i0(beta * (1.0 - r * r).max(0.0).sqrt()) / i0b
        })
        .collect();
    let sum: f64 = h.iter().sum();
    h.iter_mut().for_each(|x| *x /= sum);
    h
}

impl Fir {
    /// Low-pass at sample rate `rate_hz`: pass band to `pass_hz`, stop band from `stop_hz`,
    /// `a_db` dB.
    pub fn low_pass(pass_hz: f64, stop_hz: f64, a_db: f64, rate_hz: f64) -> Fir {
        let m = Fir::low_pass_half_len(pass_hz, stop_hz, a_db, rate_hz);
        let fc = 0.5 * (pass_hz + stop_hz) / rate_hz;
        Fir {
            taps: sinc_taps(fc, m, kaiser_beta(a_db)),
        }
    }

    /// Band-pass at `rate_hz`: pass band `[low_hz, high_hz]`, transition bands of
    /// `transition_hz` outside it, `a_db` dB: the difference of two low-passes, each designed
    /// 6 dB deeper because their ripples add.
    pub fn band_pass(
        low_hz: f64,
        high_hz: f64,
        transition_hz: f64,
        a_db: f64,
        rate_hz: f64,
    ) -> Fir {
        let a_each = band_pass_db_each(a_db);
        let m = Fir::band_pass_half_len(transition_hz, a_db, rate_hz);
        let beta = kaiser_beta(a_each);
        let upper = sinc_taps((high_hz + 0.5 * transition_hz) / rate_hz, m, beta);
        let lower = sinc_taps((low_hz - 0.5 * transition_hz) / rate_hz, m, beta);
        Fir {
            taps: upper.iter().zip(&lower).map(|(u, l)| u - l).collect(),
        }
    }

    /// Half length of [`Fir::low_pass`] with these settings, without building it.
    pub fn low_pass_half_len(pass_hz: f64, stop_hz: f64, a_db: f64, rate_hz: f64) -> usize {
        kaiser_half_len(a_db, (stop_hz - pass_hz) / rate_hz)
    }

    /// Half length of [`Fir::band_pass`] with these settings, without building it.
    pub fn band_pass_half_len(transition_hz: f64, a_db: f64, rate_hz: f64) -> usize {
        kaiser_half_len(band_pass_db_each(a_db), transition_hz / rate_hz)
    }

    /// Half length m: the output at a sample uses the inputs within m samples of it.
    pub fn half_len(&self) -> usize {
        self.taps.len() / 2
    }

    /// The filtered value at sample `i` (inputs beyond the ends repeat the end samples).
    pub fn at(&self, x: &[f64], i: usize) -> f64 {
        let m = self.half_len();
        let last = x.len() - 1;
        if i >= m && i + m <= last {
            return self
                .taps
                .iter()
                .zip(&x[i - m..=i + m])
                .map(|(h, v)| h * v)
                .sum();
        }
        self.taps
            .iter()
            .enumerate()
            .map(|(k, h)| h * x[(i + k).saturating_sub(m).min(last)])
            .sum()
    }

    /// The whole filtered signal.
    pub fn apply(&self, x: &[f64]) -> Vec<f64> {
        (0..x.len()).map(|i| self.at(x, i)).collect()
    }
}

/// Samples at `t_m = m / rate_hz` of a signal sampled every `dt_s` (after `filter`, if any),
/// as many as fit in the record. Between solver samples the (filtered) signal is read by 4-point
/// cubic Lagrange interpolation: for a sine of angular frequency ω its gain is off by at most
/// `3 (ω Δt)⁴ / 128` (3e-5 at 300 Hz with Δt = 1e-4 s), far below the anti-alias ripple where
/// the solver oversamples the output band as it does here.
pub fn resample(x: &[f64], dt_s: f64, rate_hz: f64, filter: Option<&Fir>) -> Vec<f64> {
    if x.is_empty() {
        return Vec::new();
    }
    let last = x.len() - 1;
    let value = |i: i64| {
        let i = i.clamp(0, last as i64) as usize;
        filter.map_or(x[i], |f| f.at(x, i))
    };
    let ratio = 1.0 / (rate_hz * dt_s); // solver samples per output sample
    let n = ((last as f64) / ratio + 1e-9).floor() as usize + 1;
    (0..n)
        .map(|m| {
            let r = m as f64 * ratio;
            let i = (r + 1e-9).floor();
            let p = r - i;
            let i = i as i64;
            if p <= 1e-9 {
                return value(i);
            }
            let w = [
                -p * (p - 1.0) * (p - 2.0) / 6.0,
                (p + 1.0) * (p - 1.0) * (p - 2.0) / 2.0,
                -(p + 1.0) * p * (p - 2.0) / 2.0,
                (p + 1.0) * p * (p - 1.0) / 6.0,
            ];
            (0..4).map(|k| w[k] * value(i - 1 + k as i64)).sum()
        })
        .collect()
}

/// The noise seed of one channel of one run.
pub fn noise_seed(seed: u64, run_id: &str, channel: &str) -> [u8; 32] {
    let mut h = Sha256::new();
    h.update(b"slabtrack dataset noise\n");
    h.update(seed.to_le_bytes());
    h.update(run_id.as_bytes());
    h.update(b"\n");
    h.update(channel.as_bytes());
    h.finalize().into()
}

/// Standard normal samples from ChaCha8 with this seed (Box–Muller).
pub fn gaussian(seed: [u8; 32], n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::from_seed(seed);
    let unit = |rng: &mut ChaCha8Rng| (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1 = 1.0 - unit(&mut rng); // (0, 1]
        let u2 = unit(&mut rng);
        let r = (-2.0 * u1.ln()).sqrt();
        out.push(r * (2.0 * PI * u2).cos());
        out.push(r * (2.0 * PI * u2).sin());
    }
    out.truncate(n);
    out
}

/// The configured chain for one run (solver time step known).
#[derive(Debug, Clone)]
pub struct Chain {
    /// Solver time step (s).
    pub solver_dt_s: f64,
    /// Output sample interval (s).
    pub dt_s: f64,
    /// Anti-alias filter at the solver rate (none when not resampling).
    pub anti_alias: Option<Fir>,
    /// Band-pass at the output rate.
    pub band_pass: Option<Fir>,
}

/// A chain's settings checked, before its filters are built (which for a narrow transition
/// band takes millions of taps): what the planner checks for every run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChainDesign {
    /// Solver time step (s).
    pub solver_dt_s: f64,
    /// Output sample interval (s).
    pub dt_s: f64,
    /// Output rate when resampling (Hz).
    resample_hz: Option<f64>,
    /// Band-pass `(low, high, transition)` (Hz).
    band_pass: Option<(f64, f64, f64)>,
}

impl ChainDesign {
    /// Checks the chain for solver step `solver_dt_s`, output rate `rate_hz` (None: the
    /// solver's), band-pass `(low, high, transition)` in Hz. Errors say which setting to
    /// change.
    pub fn new(
        solver_dt_s: f64,
        rate_hz: Option<f64>,
        band_pass: Option<(f64, f64, f64)>,
    ) -> Result<ChainDesign, String> {
        let solver_rate = 1.0 / solver_dt_s;
        let (dt_s, resample_hz) = match rate_hz {
            None => (solver_dt_s, None),
            Some(fs) if fs > solver_rate * (1.0 + 1e-9) => {
                return Err(format!(
                    "`dataset.measurement.sample_rate_hz` = {fs} Hz is above the solver's rate \
                     {solver_rate} Hz (1/run.dt_s); lower it or reduce run.dt_s"
                ))
            }
            Some(fs) if fs >= solver_rate * (1.0 - 1e-9) => (solver_dt_s, None),
            Some(fs) => (1.0 / fs, Some(fs)),
        };
        if let Some((_, hi, tw)) = band_pass {
            let nyquist = 0.5 / dt_s;
            if hi + tw > nyquist {
                return Err(format!(
                    "`dataset.measurement.band_pass`: high_hz + transition_hz = {} Hz is above \
                     the Nyquist frequency {nyquist} Hz of the samples; lower it or raise the \
                     sample rate",
                    hi + tw
                ));
            }
        }
        Ok(ChainDesign {
            solver_dt_s,
            dt_s,
            resample_hz,
            band_pass,
        })
    }

    fn anti_alias(&self) -> Option<(f64, f64)> {
        self.resample_hz
            .map(|fs| (ANTI_ALIAS_PASS * 0.5 * fs, 0.5 * fs))
    }

    /// [`Chain::margin_s`] of the chain this design builds, computed from the filters' half
    /// lengths alone.
    pub fn margin_s(&self) -> f64 {
        let aa = self.anti_alias().map_or(0.0, |(pass, stop)| {
            let m = Fir::low_pass_half_len(pass, stop, ANTI_ALIAS_DB, 1.0 / self.solver_dt_s);
            (m as f64 + 2.0) * self.solver_dt_s
        });
        let bp = self.band_pass.map_or(0.0, |(_, _, tw)| {
            Fir::band_pass_half_len(tw, BAND_PASS_DB, 1.0 / self.dt_s) as f64 * self.dt_s
        });
        aa + bp
    }
}

impl Chain {
    /// The chain for solver step `solver_dt_s`, output rate `rate_hz` (None: the solver's),
    /// band-pass `(low, high, transition)` in Hz. Errors say which setting to change.
    pub fn new(
        solver_dt_s: f64,
        rate_hz: Option<f64>,
        band_pass: Option<(f64, f64, f64)>,
    ) -> Result<Chain, String> {
        let design = ChainDesign::new(solver_dt_s, rate_hz, band_pass)?;
        let anti_alias = design
            .anti_alias()
            .map(|(pass, stop)| Fir::low_pass(pass, stop, ANTI_ALIAS_DB, 1.0 / solver_dt_s));
        let band_pass = design
            .band_pass
            .map(|(lo, hi, tw)| Fir::band_pass(lo, hi, tw, BAND_PASS_DB, 1.0 / design.dt_s));
        Ok(Chain {
            solver_dt_s,
            dt_s: design.dt_s,
            anti_alias,
            band_pass,
        })
    }

    /// Time at each end of a record whose outputs depend on samples beyond the record (s): the
    /// filters' half lengths plus two solver steps of interpolation.
    pub fn margin_s(&self) -> f64 {
        let aa = self
            .anti_alias
            .as_ref()
            .map_or(0.0, |f| (f.half_len() + 2) as f64 * self.solver_dt_s);
        let bp = self
            .band_pass
            .as_ref()
            .map_or(0.0, |f| f.half_len() as f64 * self.dt_s);
        aa + bp
    }

    /// The measured record of a solver history: filtered, resampled, with noise of RMS
    /// `noise_rms` from `seed` (if above 0), band-passed.
    pub fn measure(&self, x: &[f64], noise_rms: f64, seed: [u8; 32]) -> Vec<f64> {
        let mut y = if self.dt_s == self.solver_dt_s {
            x.to_vec()
        } else {
            resample(
                x,
                self.solver_dt_s,
                1.0 / self.dt_s,
                self.anti_alias.as_ref(),
            )
        };
        if noise_rms > 0.0 {
            let noise = gaussian(seed, y.len());
            for (v, z) in y.iter_mut().zip(noise) {
                *v += noise_rms * z;
            }
        }
        match &self.band_pass {
            Some(f) => f.apply(&y),
            None => y,
        }
    }
}
