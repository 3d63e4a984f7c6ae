//! German-spectrum irregularity (docs/model.md §8): the closed-form band variance against an
//! independent quadrature of the density, the sampled profile's variance against ∫S dΩ within the
//! Riemann-sum error of ΔΩ = 2π/L_p, Parseval for the FFT grid, seed determinism, and the cubic
//! interpolation between grid points against the exact cosine sum.

use std::f64::consts::PI;

use slabtrack::model::irregularity::{GermanSpectrum, Profile, SpectralSample};
use slabtrack::model::mortar::gauss_legendre;

/// ∫_a^b f by composite 20-point Gauss–Legendre on `panels` geometrically graded panels (the
/// density varies over four decades of Ω, so equal-ratio panels keep each panel smooth).
fn integrate_log(f: impl Fn(f64) -> f64, a: f64, b: f64, panels: usize) -> f64 {
    let (t, w) = gauss_legendre(20);
    let r = (b / a).powf(1.0 / panels as f64);
    let mut s = 0.0;
    let mut lo = a;
    for i in 0..panels {
        let hi = if i + 1 == panels { b } else { lo * r };
        let h = hi - lo;
        for (ti, wi) in t.iter().zip(&w) {
            s += 0.5 * h * wi * f(lo + 0.5 * h * (ti + 1.0));
        }
        lo = hi;
    }
    s
}

#[test]
fn band_variance_closed_form_matches_quadrature() {
    // Independent numerical integral of S(Ω) written out here (not the engine's density): 200
    // graded panels of 20-point GL integrate this rational function to ~1e-15 relative; 1e-12
    // asserted.
    for (name, sp) in [("low", GermanSpectrum::LOW), ("high", GermanSpectrum::HIGH)] {
        let s = |w: f64| {
            sp.a_v * sp.omega_c * sp.omega_c
                / ((w * w + sp.omega_r * sp.omega_r) * (w * w + sp.omega_c * sp.omega_c))
        };
        for (lmin, lmax) in [(1.0, 120.0), (0.5, 80.0), (5.0, 120.0), (2.0, 200.0)] {
            let (a, b) = (2.0 * PI / lmax, 2.0 * PI / lmin);
            let want = integrate_log(s, a, b, 200);
            let got = sp.band_variance(a, b);
            assert!(
                ((got - want) / want).abs() < 1e-12,
                "{name} {lmin}–{lmax} m: band_variance {got:e}, quadrature {want:e}"
            );
            // The engine's density is the same function.
            let w = 0.3;
            assert!(((sp.density(w) - s(w)) / s(w)).abs() < 1e-15);
        }
    }
    // Order of magnitude by hand (low, 1–120 m): A_v Ω_c²/(Ω_c² − Ω_r²)·[atan(Ω/Ω_r)/Ω_r −
    // atan(Ω/Ω_c)/Ω_c] between 0.0524 and 6.283 rad/m = 4.035e-7 · (74.35 − 57.99) = 6.60e-6 m²
    // (σ ≈ 2.57 mm); ±1 % for the hand arithmetic.
    let v = GermanSpectrum::LOW.band_variance(2.0 * PI / 120.0, 2.0 * PI);
    assert!(
        (v / 6.60e-6 - 1.0).abs() < 0.01,
        "low 1–120 m variance {v:e} m²"
    );
}

/// Total variation of S' over [a, b] (∫|S''| dΩ) by fine finite differences, for the midpoint-rule
/// error bound.
fn total_variation_of_slope(sp: &GermanSpectrum, a: f64, b: f64) -> f64 {
    let n = 200_000;
    let h = (b - a) / n as f64;
    let d = |w: f64| (sp.density(w + 1e-6 * h) - sp.density(w - 1e-6 * h)) / (2e-6 * h);
    let mut tv = 0.0;
    let mut prev = d(a);
    for i in 1..=n {
        let cur = d(a + i as f64 * h);
        tv += (cur - prev).abs();
        prev = cur;
    }
    tv
}

#[test]
fn sampled_variance_matches_band_integral_within_riemann_error() {
    for (lmin, lmax, track) in [(1.0, 120.0, 100.0), (5.0, 120.0, 100.0), (0.5, 80.0, 40.0)] {
        let sp = GermanSpectrum::LOW;
        let sample = SpectralSample::german(&sp, 7, lmin, lmax, track);
        let (a, b) = (2.0 * PI / lmax, 2.0 * PI / lmin);
        let h = 2.0 * PI / sample.period_m;
        let want = sp.band_variance(a, b);
        let got = sample.variance();
        // Σ_k S(kh) h over k_lo..k_hi is the midpoint rule on [(k_lo − ½)h, (k_hi + ½)h]. Its
        // error against ∫_a^b S is bounded by the two end slivers, |a − (k_lo − ½)h|·S(a − h) +
        // |(k_hi + ½)h − b|·S(b − h), plus the midpoint error h²/24 · ∫|S''| dΩ.
        let k_lo = sample.components.first().unwrap().0 as f64;
        let k_hi = sample.components.last().unwrap().0 as f64;
        let slivers = (a - (k_lo - 0.5) * h).abs() * sp.density(a - h)
            + ((k_hi + 0.5) * h - b).abs() * sp.density(b - h);
        let midpoint = h * h / 24.0 * total_variation_of_slope(&sp, a - h, b + h);
        let tol = slivers + midpoint;
        eprintln!(
            "{lmin}–{lmax} m: Σ a²/2 = {got:.6e}, ∫S = {want:.6e}, diff {:.2e} ({:.2e} rel), bound \
             {tol:.2e} (period {} m)",
            got - want,
            (got - want) / want,
            sample.period_m
        );
        assert!(
            (got - want).abs() <= tol,
            "{lmin}–{lmax} m: sample variance {got:e} vs ∫S {want:e}: |diff| {:e} > bound {tol:e}",
            (got - want).abs()
        );
        // Σ a_k²/2 is the variance of the cosine sum over one period (orthogonality of cosines):
        // the grid profile (one inverse FFT, k_hi far below Nyquist) must reproduce it by
        // Parseval, to rounding of a 65 536-point FFT (1e-10 relative).
        let Profile::Grid { dx, values } = sample.to_profile() else {
            panic!("german sample must give a grid profile")
        };
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        assert!(
            ((var - got) / got).abs() < 1e-10,
            "grid variance {var:e} vs Σ a²/2 {got:e}"
        );
        assert!(
            mean.abs() < 1e-12 * got.sqrt(),
            "no zero-frequency component: mean {mean:e}"
        );
        assert!(
            (n * dx - sample.period_m).abs() < 1e-9,
            "grid spans one period"
        );
    }
}

#[test]
fn grid_values_equal_the_cosine_sum_and_interpolation_is_accurate() {
    let sample = SpectralSample::german(&GermanSpectrum::LOW, 3, 1.0, 120.0, 100.0);
    let profile = sample.to_profile();
    let Profile::Grid { dx, values } = &profile else {
        panic!("grid profile expected")
    };
    let sigma = sample.variance().sqrt();
    // At grid points the FFT is the exact sum: rounding of ~1000 terms, 1e-12 σ.
    for i in [0usize, 1, 777, 6400, 12_345, values.len() - 1] {
        let x = i as f64 * dx;
        let (g, e) = (values[i], sample.eval_exact(x));
        assert!(
            (g - e).abs() < 1e-12 * sigma.max(1e-3),
            "grid point {i}: FFT {g:e}, exact sum {e:e}"
        );
        assert_eq!(profile.at(x), g, "at() on a grid point returns the sample");
    }
    // Between grid points: 4-point Lagrange error ≤ max|Π(t − t_i)|/4! · dx⁴ · max|Z⁽⁴⁾|, with
    // nodes −1, 0, 1, 2 (max |(t+1)t(t−1)(t−2)| on [0,1] is 9/16 at t = ½) and
    // |Z⁽⁴⁾| ≤ Σ a_k Ω_k⁴ — a rigorous bound independent of the code.
    let d_omega = 2.0 * PI / sample.period_m;
    let z4: f64 = sample
        .components
        .iter()
        .map(|&(k, a, _)| a * (k as f64 * d_omega).powi(4))
        .sum();
    let bound = 9.0 / 16.0 / 24.0 * dx.powi(4) * z4;
    let mut worst: f64 = 0.0;
    for i in 0..2000 {
        let x = 1.0 + 0.0371 * i as f64 + 0.123 * (i as f64).sin().abs() * dx;
        let err = (profile.at(x) - sample.eval_exact(x)).abs();
        worst = worst.max(err);
    }
    eprintln!(
        "cubic interpolation: worst error {worst:.2e} m, bound {bound:.2e} m (σ = {sigma:.2e} m)"
    );
    assert!(
        worst <= bound,
        "interpolation error {worst:e} m exceeds the Lagrange bound {bound:e} m"
    );
    assert!(bound < 1e-5 * sigma, "bound is small against σ");
    // Periodicity: the grid profile repeats after one period.
    let x = 12.3456;
    assert!((profile.at(x) - profile.at(x + sample.period_m)).abs() < 1e-12 * sigma);
}

#[test]
fn seed_determines_the_profile() {
    let bits = |seed: u64| -> Vec<u64> {
        let s = SpectralSample::german(&GermanSpectrum::LOW, seed, 1.0, 120.0, 100.0);
        match s.to_profile() {
            Profile::Grid { values, .. } => values.iter().map(|v| v.to_bits()).collect(),
            _ => unreachable!(),
        }
    };
    let a = bits(42);
    assert_eq!(a, bits(42), "same seed must give bit-identical profiles");
    let b = bits(43);
    let differing = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert!(
        differing > a.len() / 2,
        "different seeds must give different profiles ({differing} of {} samples differ)",
        a.len()
    );
    // The band does not depend on the track length (period ≥ 1024 m for tracks up to 1 km):
    // a 40 m and a 100 m track see the same profile under the same seed.
    let s40 = SpectralSample::german(&GermanSpectrum::LOW, 42, 1.0, 120.0, 40.0);
    let s100 = SpectralSample::german(&GermanSpectrum::LOW, 42, 1.0, 120.0, 100.0);
    assert_eq!(s40, s100, "profile must not depend on the track length");
}
