//! Zhai's explicit scheme (docs/model.md §9): second-order convergence on a damped oscillator
//! against the exact solution, the undamped stability limit ωΔt = 2 (hand-derived characteristic
//! polynomial), and Δt-halving convergence of a short full vehicle–track run.

mod physics_support;

use slabtrack::solve::integrator::Zhai;
use slabtrack::solve::prepare;
use slabtrack::RunParams;

/// Integrates ẍ + 2ζω ẋ + ω² x = 0 from x = 1, ẋ = 0 with Zhai's `step` for n steps of T/n;
/// returns (x, v) at T.
fn oscillator(omega: f64, zeta: f64, t_end: f64, n: usize) -> (f64, f64) {
    let zhai = Zhai::default();
    let dt = t_end / n as f64;
    let (mut x, mut v) = ([1.0], [0.0]);
    let mut a_prev = [0.0];
    for i in 0..n {
        let a = [-2.0 * zeta * omega * v[0] - omega * omega * x[0]];
        zhai.step(dt, i == 0, &mut x, &mut v, &a, &a_prev);
        a_prev = a;
    }
    (x[0], v[0])
}

fn exact(omega: f64, zeta: f64, t: f64) -> (f64, f64) {
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    let e = (-zeta * omega * t).exp();
    let (s, c) = (wd * t).sin_cos();
    let x = e * (c + zeta * omega / wd * s);
    let v = -e * omega * omega / wd * s;
    (x, v)
}

#[test]
fn second_order_convergence_on_damped_oscillator() {
    // ω = 2π rad/s, ζ = 0.05, 3 periods; ωΔt from 0.094 down to 0.012 (asymptotic range).
    let (omega, zeta, t_end) = (2.0 * std::f64::consts::PI, 0.05, 3.0);
    let (xe, ve) = exact(omega, zeta, t_end);
    let ns = [200usize, 400, 800, 1600];
    let errs: Vec<(f64, f64)> = ns
        .iter()
        .map(|&n| {
            let (x, v) = oscillator(omega, zeta, t_end, n);
            ((x - xe).abs(), (v - ve).abs() / omega)
        })
        .collect();
    for i in 1..ns.len() {
        for (what, e0, e1) in [
            ("x", errs[i - 1].0, errs[i].0),
            ("v", errs[i - 1].1, errs[i].1),
        ] {
            let order = (e0 / e1).log2();
            eprintln!(
                "{what}: n {} → {}: error {e0:.3e} → {e1:.3e}, order {order:.3}",
                ns[i - 1],
                ns[i]
            );
            // Second order (Taylor: the ψ, φ = ½ terms make both updates exact to O(Δt²)
            // locally in v and O(Δt³) in x); 2 ± 0.1 over each halving.
            assert!(
                (order - 2.0).abs() < 0.1,
                "{what}: observed order {order:.3} for n {} → {}, expected 2 ± 0.1",
                ns[i - 1],
                ns[i]
            );
        }
    }
}

#[test]
fn undamped_stability_limit_is_omega_dt_two() {
    // Hand derivation: with a_n = −ω² x_n, ψ = φ = ½ and s = (ωΔt)², eliminating v gives the
    // characteristic polynomial z (z² − (2 − s) z + 1) = 0 — the central-difference polynomial.
    // Its roots lie on the unit circle iff |2 − s| ≤ 2, i.e. ωΔt ≤ 2; above, one root is real
    // and below −1.
    let zhai = Zhai::default();
    // spectral_radius at ω = 1 (well scaled); 1e-9 covers the eigenvalue solver's rounding
    // near the double root.
    for wdt in [0.1, 0.5, 1.0, 1.5, 1.9, 1.99] {
        let r = zhai.spectral_radius(1.0, 0.0, wdt);
        assert!(r <= 1.0 + 1e-9, "ωΔt = {wdt}: spectral radius {r} > 1");
    }
    let r = zhai.spectral_radius(1.0, 0.0, 2.01);
    // Root of z² − (2 − s) z + 1 at s = 2.01² : |z| = (|2−s| + sqrt((2−s)² − 4))/2 = 1.2052.
    let s: f64 = 2.01 * 2.01;
    let want = ((s - 2.0) + ((s - 2.0).powi(2) - 4.0).sqrt()) / 2.0;
    assert!(
        (r - want).abs() < 1e-9,
        "ωΔt = 2.01: spectral radius {r}, expected {want}"
    );
    let dt = zhai.stable_dt(1.0, 0.0);
    assert!(
        (dt - 2.0).abs() < 1e-8,
        "stable_dt(ω = 1, c = 0) = {dt}, expected 2"
    );
    // Independent of the eigenvalue routine: step the scheme itself 20 000 times. Just below the
    // limit the amplitude stays bounded (central difference amplifies the displacement by at
    // most 1/sqrt(1 − (ωΔt/2)²) ≈ 10 at ωΔt = 1.99, so |x| < 100); just above it grows like
    // 1.2052^n (> 1e6 well before 20 000 steps).
    for (wdt, stable) in [(1.99, true), (2.01, false)] {
        let mut peak: f64 = 0.0;
        let (mut x, mut v, mut ap) = ([1.0], [0.0], [0.0]);
        for i in 0..20_000 {
            let a = [-x[0]];
            zhai.step(wdt, i == 0, &mut x, &mut v, &a, &ap);
            ap = a;
            peak = peak.max(x[0].abs());
            if peak > 1e6 {
                break;
            }
        }
        if stable {
            assert!(peak < 100.0, "ωΔt = {wdt}: |x| reached {peak:e}");
        } else {
            assert!(peak > 1e6, "ωΔt = {wdt}: |x| only reached {peak:e}");
        }
    }
}

#[test]
fn stable_dt_of_undamped_high_frequency_mode() {
    // The scheme depends only on ωΔt and cΔt, so stable_dt(ω, c)·ω must equal stable_dt(1, c/ω)
    // = 2 for c = 0 at every ω (hand derivation above). Tolerance 1e-8 (bisection accuracy).
    let zhai = Zhai::default();
    for omega in [1.0, 100.0, 2e3, 6858.0, 1e4, 2e4, 5e4] {
        let wdt = zhai.stable_dt(omega, 0.0) * omega;
        assert!(
            (wdt - 2.0).abs() < 1e-8,
            "stable_dt(ω = {omega}, c = 0)·ω = {wdt}, expected 2"
        );
        for x in [0.25, 1.0, 1.9] {
            let r = zhai.spectral_radius(omega, 0.0, x / omega);
            assert!(
                r <= 1.0 + 1e-12,
                "spectral_radius(ω = {omega}, c = 0, ωΔt = {x}) − 1 = {:e} > 1e-12",
                r - 1.0
            );
        }
    }
}

fn full_params(dt: f64) -> RunParams {
    physics_support::short_coupled(dt)
}

#[test]
fn full_model_peaks_converge_under_dt_halving() {
    // Δt = 1e-4, 5e-5, 2.5e-5 s with everything else fixed (Δl = 0.05 m). The change of a peak
    // between two levels estimates the coarser level's error (Richardson, second order:
    // e(Δt) ≈ 4/3 · change). A priori, Zhai's phase error for content at ω is ≈ (ωΔt)²/12:
    //  * displacements, vehicle accelerations, contact force — carried by content below
    //    ~150 Hz: (2π·150·1e-4)²/12 ≈ 7e-4 → first change < 1e-3, second < 3e-4;
    //  * slab acceleration — content up to ~300 Hz: (0.19)²/12 ≈ 3e-3 → 5e-3 then 2e-3;
    //  * rail acceleration — its peak is set near ω_max (ω_max Δt ≈ 1.3 at 1e-4 s):
    //    (1.3)²/12 ≈ 0.14 → 0.1 then 0.04, and it must shrink by at least 2× per halving.
    // Every change above 1e-5 (the peak-sampling noise of a max over discrete samples) must
    // shrink when Δt halves.
    let dts = [1e-4, 5e-5, 2.5e-5];
    let mut omega_max = 0.0;
    let runs: Vec<_> = dts
        .iter()
        .map(|&dt| {
            let pr = prepare(&full_params(dt).resolve().unwrap()).expect("prepare");
            omega_max = pr.stability.omega_max;
            pr.run().expect("run").metrics
        })
        .collect();
    eprintln!(
        "ω_max = {omega_max:.1} rad/s, ω_max Δt = {:.3} at Δt = 1e-4 s",
        omega_max * 1e-4
    );
    let names: Vec<&String> = runs[0].keys().filter(|k| k.ends_with("_peak")).collect();
    assert!(
        names.len() >= 9,
        "expected vehicle and point channels: {names:?}"
    );
    for name in names {
        let p: Vec<f64> = runs.iter().map(|m| m[name]).collect();
        let d1 = (p[0] - p[1]).abs() / p[2].abs();
        let d2 = (p[1] - p[2]).abs() / p[2].abs();
        eprintln!(
            "{name}: {:.6e} / {:.6e} / {:.6e}; change {d1:.3e} then {d2:.3e} (ratio {:.2})",
            p[0],
            p[1],
            p[2],
            d1 / d2
        );
        let (t1, t2) = if name.starts_with("rail_acc") {
            (0.1, 0.04)
        } else if name.starts_with("slab_acc") {
            (5e-3, 2e-3)
        } else {
            (1e-3, 3e-4)
        };
        assert!(
            d1 < t1 && d2 < t2,
            "{name}: peak changes {d1:.3e} (1e-4 → 5e-5 s), {d2:.3e} (5e-5 → 2.5e-5 s); \
             tolerances {t1:e}, {t2:e}"
        );
        if d1 > 1e-5 {
            assert!(
                d2 < d1,
                "{name}: peak change must shrink with Δt: {d1:.3e} → {d2:.3e}"
            );
        }
        if name.starts_with("rail_acc") {
            assert!(
                d2 < 0.5 * d1,
                "{name}: {d1:.3e} → {d2:.3e}, expected ≥ 2× reduction"
            );
        }
    }
}
