//! Features and measurement chain against known signals: a sine's RMS, peak, crest factor and
//! kurtosis, a uniform grid's and a Gaussian sample's kurtosis, Parseval for the band energies,
//! the anti-alias filter and band-pass on in-band and out-of-band sines, and the sensor noise's
//! RMS and determinism.

use std::f64::consts::PI;

use rand_chacha::rand_core::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use slabtrack::dataset::features::{Extractor, Features, Taper};
use slabtrack::dataset::signal::{
    gaussian, noise_seed, Chain, ChainDesign, ANTI_ALIAS_DB, BAND_PASS_DB,
};

fn sine(amp: f64, f_hz: f64, dt: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| amp * (2.0 * PI * f_hz * i as f64 * dt).sin())
        .collect()
}

fn feats(x: &[f64], dt: f64, bands: &[(f64, Option<f64>)], taper: Taper) -> Features {
    Extractor::default().features(x, dt, bands, taper)
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    println!("{what}: {a} (expected {b})");
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
}

#[test]
fn a_sine_has_its_closed_form_statistics() {
    // 20 whole periods of 50 Hz at 10 kHz: the sample moments of a sine over whole periods are
    // exact (discrete orthogonality), so only rounding separates them from the closed form.
    let (amp, f, dt, n) = (3.0, 50.0, 1e-4, 4000);
    let x = sine(amp, f, dt, n);
    let s = feats(&x, dt, &[], Taper::Hann);
    close(s.mean, 0.0, 1e-12, "mean");
    close(s.rms, amp / 2f64.sqrt(), 1e-12, "rms = A/√2");
    close(s.std, amp / 2f64.sqrt(), 1e-12, "std");
    close(s.peak, amp, 1e-12, "peak = A (a sample falls on the crest)");
    close(s.peak_to_peak, 2.0 * amp, 1e-12, "peak-to-peak = 2A");
    close(
        s.crest_factor.unwrap(),
        2f64.sqrt(),
        1e-12,
        "crest factor = √2",
    );
    close(s.skewness.unwrap(), 0.0, 1e-12, "skewness = 0");
    close(
        s.kurtosis.unwrap(),
        1.5,
        1e-12,
        "Pearson kurtosis of a sine = 3/2",
    );
    // The sine sits on bin 20 = 20 / (N dt) = 50 Hz.
    close(
        s.dominant_frequency_hz.unwrap(),
        f,
        1e-9,
        "dominant frequency",
    );
    assert_eq!(s.samples, n);
}

#[test]
fn kurtosis_is_pearson_uniform_and_gaussian() {
    // A uniform grid of N points: Pearson kurtosis 3 − 6(N² + 1)/(5(N² − 1)) exactly
    // (→ 1.8), skewness 0.
    let n = 1001;
    let x: Vec<f64> = (0..n).map(|i| i as f64 / (n - 1) as f64).collect();
    let s = feats(&x, 1e-3, &[], Taper::Rectangular);
    let nn = (n * n) as f64;
    let exact = 3.0 - 6.0 * (nn + 1.0) / (5.0 * (nn - 1.0));
    close(s.kurtosis.unwrap(), exact, 1e-12, "uniform grid kurtosis");
    close(s.skewness.unwrap(), 0.0, 1e-12, "uniform grid skewness");

    // A Gaussian sample (Box–Muller on ChaCha8, written here independently of the engine's
    // noise): kurtosis 3 and skewness 0 within 5 standard errors √(24/N) and √(6/N).
    let n = 200_000;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut u = || ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let x: Vec<f64> = (0..n)
        .map(|_| (-2.0 * u().ln()).sqrt() * (2.0 * PI * u()).cos())
        .collect();
    let s = feats(&x, 1e-3, &[], Taper::Rectangular);
    close(
        s.kurtosis.unwrap(),
        3.0,
        5.0 * (24.0 / n as f64).sqrt(),
        "Gaussian kurtosis",
    );
    close(
        s.skewness.unwrap(),
        0.0,
        5.0 * (6.0 / n as f64).sqrt(),
        "Gaussian skewness",
    );
    // A constant window has no shape: null moments and no dominant frequency.
    let s = feats(&[2.0; 64], 1e-3, &[(0.0, None)], Taper::Hann);
    assert_eq!(
        (s.skewness, s.kurtosis, s.dominant_frequency_hz),
        (None, None, None)
    );
    close(s.crest_factor.unwrap(), 1.0, 1e-15, "constant crest factor");
    close(s.band_energy[0], 0.0, 0.0, "constant band energy");
}

#[test]
fn band_energies_are_parseval_consistent() {
    let dt = 5e-4; // 2 kHz, Nyquist 1 kHz
    for n in [1000usize, 777] {
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let x: Vec<f64> = (0..n)
            .map(|_| 3.0 + (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
            .collect();
        let mean = x.iter().sum::<f64>() / n as f64;
        let bands = [(0.0, Some(137.0)), (137.0, Some(600.0)), (600.0, None)];
        // No taper: the bands covering 0…Nyquist sum to Δt Σ (x − x̄)² (Parseval), to rounding.
        let s = feats(&x, dt, &bands, Taper::Rectangular);
        let energy: f64 = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() * dt;
        close(
            s.band_energy.iter().sum::<f64>() / energy,
            1.0,
            1e-12,
            &format!("Σ bands / Δt Σ(x − x̄)², N = {n}"),
        );
        // Hann: they sum to Δt Σ (w (x − x̄))² / U with U the mean of w².
        let w: Vec<f64> = (0..n)
            .map(|i| 0.5 * (1.0 - (2.0 * PI * i as f64 / n as f64).cos()))
            .collect();
        let u = w.iter().map(|v| v * v).sum::<f64>() / n as f64;
        let tapered: f64 = x
            .iter()
            .zip(&w)
            .map(|(v, wi)| (wi * (v - mean)).powi(2))
            .sum::<f64>()
            * dt
            / u;
        let s = feats(&x, dt, &bands, Taper::Hann);
        close(
            s.band_energy.iter().sum::<f64>() / tapered,
            1.0,
            1e-12,
            &format!("Hann: Σ bands / (Δt Σ (w(x − x̄))² / U), N = {n}"),
        );
    }
    // A bin-centred sine (100 Hz, T = 0.5 s): Hann leaks it into bins f0 ± 1/T only, so the band
    // around it holds A² T / 2 and the others nothing (to rounding).
    let (amp, n) = (2.0, 1000);
    let x = sine(amp, 100.0, dt, n);
    let bands = [(0.0, Some(90.0)), (90.0, Some(110.0)), (110.0, None)];
    let s = feats(&x, dt, &bands, Taper::Hann);
    let t = n as f64 * dt;
    close(
        s.band_energy[1],
        amp * amp * t / 2.0,
        1e-12,
        "sine band = A² T / 2",
    );
    close(
        s.band_energy[0] + s.band_energy[2],
        0.0,
        1e-12,
        "other bands",
    );
}

/// Amplitude of `y` at `f_hz` over samples `[from, to)` (least squares on sin and cos, exact for
/// a pure sine of that frequency).
fn amplitude(y: &[f64], f_hz: f64, dt: f64, from: usize, to: usize) -> f64 {
    let (mut ss, mut sc, mut cc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, &v) in y.iter().enumerate().take(to).skip(from) {
        let (s, c) = (2.0 * PI * f_hz * i as f64 * dt).sin_cos();
        ss += s * s;
        sc += s * c;
        cc += c * c;
        ys += v * s;
        yc += v * c;
    }
    let det = ss * cc - sc * sc;
    let a = (ys * cc - yc * sc) / det;
    let b = (yc * ss - ys * sc) / det;
    (a * a + b * b).sqrt()
}

/// The samples of a measured record outside the chain's margin at each end.
fn interior(chain: &Chain, n: usize) -> (usize, usize) {
    let m = (chain.margin_s() / chain.dt_s).ceil() as usize + 1;
    (m, n - m)
}

#[test]
fn anti_alias_filter_passes_the_band_and_stops_what_would_alias() {
    // Solver 10 kHz → 2 kHz: pass band to 0.8 × 1 kHz, stop band from 1 kHz at 80 dB.
    let dt = 1e-4;
    let chain = Chain::new(dt, Some(2000.0), None).unwrap();
    let n = 20_000;
    for (f, alias) in [(1500.0, 500.0), (1050.0, 950.0), (2300.0, 300.0)] {
        let y = chain.measure(&sine(1.0, f, dt, n), 0.0, [0; 32]);
        let (a, b) = interior(&chain, y.len());
        let db = -20.0 * amplitude(&y, alias, chain.dt_s, a, b).log10();
        println!("{f} Hz (folds to {alias} Hz): attenuated {db:.1} dB (design {ANTI_ALIAS_DB})");
        // Kaiser's order formula meets the attenuation to within about 1 dB; the stop band
        // ripples are below it almost everywhere. 75 dB leaves that margin.
        assert!(db >= 75.0, "{f} Hz attenuated only {db:.1} dB");
    }
    for f in [10.0, 300.0, 790.0] {
        let y = chain.measure(&sine(1.0, f, dt, n), 0.0, [0; 32]);
        let (a, b) = interior(&chain, y.len());
        let gain = amplitude(&y, f, chain.dt_s, a, b);
        println!("{f} Hz in band: gain {gain:.6}");
        // Pass-band ripple of an 80 dB Kaiser design is 1e-4.
        close(gain, 1.0, 2e-4, "pass-band gain");
    }
    // A rate that is not a whole fraction of the solver's: cubic interpolation between
    // filtered samples adds at most 3 (ω Δt)⁴ / 128 = 3e-5 at 300 Hz and 6.5e-4 at 650 Hz (the
    // pass band ends at 0.8 × 866.5 = 693 Hz); the tolerances add the 1e-4 filter ripple.
    let chain = Chain::new(dt, Some(1733.0), None).unwrap();
    for (f, tol) in [(300.0, 2e-4), (650.0, 8e-4)] {
        let y = chain.measure(&sine(1.0, f, dt, n), 0.0, [0; 32]);
        let (a, b) = interior(&chain, y.len());
        close(
            amplitude(&y, f, chain.dt_s, a, b),
            1.0,
            tol,
            &format!("1733 Hz: {f} Hz gain"),
        );
    }
}

#[test]
fn band_pass_keeps_its_band_and_removes_the_rest() {
    // At 2 kHz, pass band 40–400 Hz, 20 Hz transitions, 60 dB.
    let dt = 5e-4;
    let chain = Chain::new(dt, None, Some((40.0, 400.0, 20.0))).unwrap();
    let n = 40_000;
    for f in [45.0, 150.0, 395.0] {
        let y = chain.measure(&sine(1.0, f, dt, n), 0.0, [0; 32]);
        let (a, b) = interior(&chain, y.len());
        // Ripple of a 60 dB design is 1e-3 per low-pass; the band-pass is the difference of two.
        close(
            amplitude(&y, f, dt, a, b),
            1.0,
            2e-3,
            &format!("{f} Hz in band"),
        );
    }
    for f in [5.0, 15.0, 430.0, 800.0] {
        let y = chain.measure(&sine(1.0, f, dt, n), 0.0, [0; 32]);
        let (a, b) = interior(&chain, y.len());
        let db = -20.0 * amplitude(&y, f, dt, a, b).log10();
        println!("{f} Hz out of band: {db:.1} dB (design {BAND_PASS_DB})");
        assert!(db >= 58.0, "{f} Hz attenuated only {db:.1} dB");
    }
    // A constant (a static load) is removed exactly, up to rounding.
    let y = chain.measure(&vec![48_680.0; n], 0.0, [0; 32]);
    let (a, b) = interior(&chain, y.len());
    let worst = y[a..b].iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(worst < 1e-9 * 48_680.0, "static part left: {worst}");
}

#[test]
fn sensor_noise_has_the_stated_rms_and_comes_from_the_seed() {
    let chain = Chain::new(1e-4, Some(2000.0), None).unwrap();
    let zero = vec![0.0; 200_001];
    let seed = noise_seed(1, "0123456789abcdef", "wheelset2_acc");
    let y = chain.measure(&zero, 0.25, seed);
    let n = y.len() as f64;
    let rms = (y.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    // The RMS of N Gaussian samples has a standard error σ/√(2N); 4 of them.
    close(rms, 0.25, 4.0 * 0.25 / (2.0 * n).sqrt(), "noise RMS");
    // Same seed, same bits; another channel, run or study seed, another sample.
    assert_eq!(y, chain.measure(&zero, 0.25, seed));
    for other in [
        noise_seed(1, "0123456789abcdef", "wheelset3_acc"),
        noise_seed(1, "fedcba9876543210", "wheelset2_acc"),
        noise_seed(2, "0123456789abcdef", "wheelset2_acc"),
    ] {
        assert_ne!(gaussian(seed, 8), gaussian(other, 8));
    }
}

#[test]
fn the_planners_margin_equals_the_built_chains_without_building_it() {
    // The planner refuses settings that leave no window from the design's margin; it must be
    // the margin of the filters the run then builds.
    let cases = [
        (1e-4, None, None),
        (1e-4, Some(2000.0), None),
        (1e-4, Some(2000.0), Some((40.0, 700.0, 20.0))),
        (5e-5, None, Some((10.0, 3000.0, 5.0))),
        (2e-4, Some(1000.0), Some((5.0, 300.0, 1.0))),
    ];
    for (dt, rate, band) in cases {
        let design = ChainDesign::new(dt, rate, band).unwrap();
        let chain = Chain::new(dt, rate, band).unwrap();
        assert_eq!(design.dt_s, chain.dt_s);
        assert_eq!(
            design.margin_s().to_bits(),
            chain.margin_s().to_bits(),
            "dt {dt}, rate {rate:?}, band {band:?}"
        );
    }
    // The refusals are the same too.
    for (dt, rate, band) in [
        (1e-3, Some(2000.0), None),
        (1e-4, Some(2000.0), Some((40.0, 990.0, 20.0))),
    ] {
        assert_eq!(
            ChainDesign::new(dt, rate, band).unwrap_err(),
            Chain::new(dt, rate, band).unwrap_err()
        );
    }
}
