//! The split integrator (`run.integrator: "split"`) against independent answers: a single
//! modal oscillator under constant and harmonic force (closed forms), the scalar stability
//! limit (hand-derived), the limit the engine reports against the observed blow-up Δt, a
//! moving force on the bare rail against Fryba's series at NM = 800 and Δt = 1e-4, and the
//! coupled scheme's convergence order against Zhai's method at a very fine Δt.

use std::f64::consts::PI;

mod physics_support;

const BACKWARD: CouplingVelocity = CouplingVelocity::Backward;

use slabtrack::model::track::Layer;
use slabtrack::params::{Auto, Integrator, IrregularitySource, JointModel, Load};
use slabtrack::solve::equilibrium::static_equilibrium;
use slabtrack::solve::integrator::{
    largest_stable, BackwardVelocity, CouplingVelocity, Split, SplitStability, StableStep,
};
use slabtrack::solve::prepare;
use slabtrack::{Error, RunParams};

/// Integrates `ẍ + c ẋ + ω² x = f(t)` from x = x0, ẋ = 0 with the split scheme (the whole
/// stiffness and damping on the diagonal, `f` as the coupling) for `n` steps of `dt`; returns
/// the positions and velocities at every step.
fn split_oscillator(
    omega: f64,
    c: f64,
    x0: f64,
    f: impl Fn(f64) -> f64,
    dt: f64,
    n: usize,
) -> (Vec<f64>, Vec<f64>) {
    let (w2, cc) = ([omega * omega], [c]);
    let s = Split::new(&w2, &cc, dt);
    let (mut x, mut vp, mut vh) = ([x0], [0.0], [0.0]);
    let (mut xs, mut vs) = (vec![x0], vec![0.0]);
    let accel = |x: f64, v: f64, t: f64| f(t) - omega * omega * x - c * v;
    for i in 0..n {
        let a = [accel(x[0], vh[0], i as f64 * dt)];
        s.step(i == 0, &mut x, &mut vp, &mut vh, &a);
        let a1 = [accel(x[0], vh[0], (i + 1) as f64 * dt)];
        let v = s.finish_velocity(&x, &vp, &vh, &a1)[0];
        xs.push(x[0]);
        vs.push(v);
    }
    (xs, vs)
}

/// Closed form of `ẍ + 2ζω ẋ + ω² x = F` (ζ < 1) from x0, ẋ = 0: x = F/ω² + e^{−ζωt}(A cos
/// ω_d t + B sin ω_d t).
fn constant_force_exact(omega: f64, zeta: f64, force: f64, x0: f64, t: f64) -> (f64, f64) {
    let xs = force / (omega * omega);
    let wd = omega * (1.0 - zeta * zeta).sqrt();
    let (a, sw) = (x0 - xs, zeta * omega);
    let b = sw * a / wd;
    let e = (-sw * t).exp();
    let (s, co) = (wd * t).sin_cos();
    let x = xs + e * (a * co + b * s);
    let v = e * (-sw * (a * co + b * s) + wd * (-a * s + b * co));
    (x, v)
}

#[test]
fn constant_force_is_exact_on_the_exact_branch_for_any_step() {
    // ω = 2π·50 rad/s; ωΔt from 0.01 to 1 (the exact branch, up to `Split::XI_EXACT`),
    // undamped and ζ = 0.05, 0.7: the coefficients are a 3×3 matrix exponential and the force
    // enters only through its exact held-force response, so every step is exact up to
    // rounding. Tolerance over 2000 steps: 1e-12 of the response scale, plus 1e-15 × ωt for
    // the closed form's own rounding of its phase ωt.
    let omega = 2.0 * PI * 50.0;
    let (force, x0) = (3.0, 1e-3);
    for zeta in [0.0, 0.05, 0.7] {
        for wdt in [0.01, 0.3, 0.999] {
            let dt = wdt / omega;
            let n = 2000;
            let (xs, vs) = split_oscillator(omega, 2.0 * zeta * omega, x0, |_| force, dt, n);
            let scale = force / (omega * omega) + x0;
            let mut worst = 0.0f64;
            for (i, (x, v)) in xs.iter().zip(&vs).enumerate() {
                let (xe, ve) = constant_force_exact(omega, zeta, force, x0, i as f64 * dt);
                let tol = 1e-12 + 1e-15 * wdt * i as f64;
                worst = worst.max((x - xe).abs() / scale / tol);
                worst = worst.max((v - ve).abs() / (omega * scale) / tol);
            }
            eprintln!("ζ = {zeta}, ωΔt = {wdt}: worst error / tolerance {worst:.2e}");
            assert!(
                worst < 1.0,
                "ζ = {zeta}, ωΔt = {wdt}: error {worst:e} × the tolerance against the closed form"
            );
        }
    }
}

#[test]
fn far_above_two_over_omega_statics_are_exact_and_the_response_bounded() {
    // ωΔt = 5, 50, 500 (θ-method branch, above `Split::XI_EXACT`). Exact statics: started at
    // x = F/ω² the mode stays there to rounding (1e-13). Started from rest, the undamped
    // response is the hand solution of the θ-method's two-step recurrence
    // x_{n+1} − tr x_n + det x_{n−1} = const: with L = [[0, 1], [−ξ², 0]] its propagator has
    // D = 1 + θ²ξ², tr = 2 (1 − θ(1 − θ)ξ²)/D and det = (1 + (1 − θ)²ξ²)/D, so
    // x_n − x* = ρⁿ (A cos nφ + B sin nφ) with ρ = √det, cos φ = tr/(2ρ), A = −x* and B from
    // the first step x_1 = P F = θΔt² F/D (to 1e-10): it decays (ρ < 1 for θ > ½), so it
    // stays within [0, 2x*]; and the damped one (ζ = 0.5) settles on x* at the rate its roots
    // give.
    let omega = 2.0 * PI * 50.0;
    let force = 3.0;
    let xs_exact = force / (omega * omega);
    let th = Split::THETA;
    for wdt in [5.0, 50.0, 500.0] {
        let dt = wdt / omega;
        let (xs, _) = split_oscillator(omega, 0.0, xs_exact, |_| force, dt, 400);
        let drift = xs
            .iter()
            .fold(0.0f64, |m, x| m.max((x - xs_exact).abs() / xs_exact));
        assert!(drift < 1e-13, "ωΔt = {wdt}: static state drifts {drift:e}");
        let (xs, _) = split_oscillator(omega, 0.0, 0.0, |_| force, dt, 400);
        let xi2 = wdt * wdt;
        let d = 1.0 + th * th * xi2;
        let tr = 2.0 * (1.0 - th * (1.0 - th) * xi2) / d;
        let rho = ((1.0 + (1.0 - th).powi(2) * xi2) / d).sqrt();
        let phi = (tr / (2.0 * rho)).acos();
        let e1 = th * xi2 / d * xs_exact - xs_exact;
        let (ca, cb) = (-xs_exact, (e1 / rho + xs_exact * phi.cos()) / phi.sin());
        let worst = xs.iter().enumerate().fold(0.0f64, |m, (i, x)| {
            let n = i as f64;
            let hand =
                xs_exact + rho.powi(i as i32) * (ca * (n * phi).cos() + cb * (n * phi).sin());
            m.max((x - hand).abs() / xs_exact)
        });
        assert!(
            worst < 1e-10,
            "ωΔt = {wdt}: θ-method response off its hand solution by {worst:e}"
        );
        assert!(
            xs.iter()
                .all(|x| *x >= -1e-12 * xs_exact && *x <= 2.0 * xs_exact),
            "ωΔt = {wdt}: response leaves [0, 2x*]"
        );
        // Damped (c = ω): the θ-method's roots have
        // |z|² = det = (1 − (1 − θ)ĉ + (1 − θ)²ξ²)/(1 + θĉ + θ²ξ²) (complex pair: the product
        // of its characteristic polynomial's roots), so x_n − x* falls like |z|^n from an
        // initial offset x*: at most 4 x* |z|^n (the factor covers the non-normal transient)
        // plus rounding.
        let (xi, ch) = (wdt, wdt);
        let z = ((1.0 - (1.0 - th) * ch + (1.0 - th).powi(2) * xi * xi)
            / (1.0 + th * ch + th * th * xi * xi))
            .sqrt();
        let (xs, _) = split_oscillator(omega, omega, 0.0, |_| force, dt, 400);
        for (n, x) in xs.iter().enumerate() {
            let off = (x - xs_exact).abs() / xs_exact;
            let bound = 4.0 * z.powi(n as i32) + 1e-12;
            assert!(
                off <= bound,
                "ωΔt = {wdt}, ζ = 0.5, step {n}: off x* by {off:e} > {bound:e}"
            );
        }
        eprintln!(
            "ωΔt = {wdt}: damped offset after 400 steps {:.2e} (|z|^400 = {:.2e})",
            (xs[400] - xs_exact).abs() / xs_exact,
            z.powi(400)
        );
    }
}

#[test]
fn harmonic_force_converges_at_second_order_and_stays_bounded() {
    // ẍ + 2ζω ẋ + ω² x = F cos(Ω t), ω = 2π·50, Ω = 0.6 ω, from rest; closed form by the
    // particular solution plus the homogeneous one matching x(0) = ẋ(0) = 0. The scheme
    // samples the force at the steps (held for x, linear for v), so it is not exact for a
    // harmonic force: its error is O(Δt²). Checked: order 2 ± 0.15 over ωΔt 0.2 → 0.05, and at
    // ωΔt = 0.2 below 5e-3 of the amplitude; at ωΔt = 20 the response stays below 2× the
    // amplitude bound F/|ω² − Ω²| + 2 x_static (no growth).
    let omega = 2.0 * PI * 50.0;
    let big = 0.6 * omega;
    let force = 2.0;
    for zeta in [0.0, 0.1] {
        let c = 2.0 * zeta * omega;
        // Particular solution X cos Ωt + Y sin Ωt.
        let (re, im) = (omega * omega - big * big, c * big);
        let den = re * re + im * im;
        let (xp, yp) = (force * re / den, force * im / den);
        let exact = |t: f64| {
            // Homogeneous part with x(0) = −xp, ẋ(0) = −Ω yp.
            let (x0, v0) = (-xp, -big * yp);
            let sw = zeta * omega;
            let wd = omega * (1.0 - zeta * zeta).sqrt();
            let e = (-sw * t).exp();
            let h = e * (x0 * (wd * t).cos() + (v0 + sw * x0) / wd * (wd * t).sin());
            xp * (big * t).cos() + yp * (big * t).sin() + h
        };
        let t_end = 0.2;
        let amp = (xp * xp + yp * yp).sqrt();
        let errs: Vec<f64> = [0.2, 0.1, 0.05]
            .iter()
            .map(|wdt| {
                let dt = wdt / omega;
                let n = (t_end / dt).round() as usize;
                let (xs, _) = split_oscillator(omega, c, 0.0, |t| force * (big * t).cos(), dt, n);
                xs.iter()
                    .enumerate()
                    .fold(0.0f64, |m, (i, x)| m.max((x - exact(i as f64 * dt)).abs()))
                    / amp
            })
            .collect();
        eprintln!("ζ = {zeta}: errors {errs:.3?}");
        for i in 1..errs.len() {
            let order = (errs[i - 1] / errs[i]).log2();
            assert!(
                (order - 2.0).abs() < 0.15,
                "ζ = {zeta}: order {order:.3} between ωΔt levels {i}"
            );
        }
        assert!(
            errs[0] < 5e-3,
            "ζ = {zeta}: error {:e} at ωΔt = 0.2",
            errs[0]
        );
        let dt = 20.0 / omega;
        let (xs, _) = split_oscillator(omega, c, 0.0, |t| force * (big * t).cos(), dt, 2000);
        let bound = force / (omega * omega - big * big) + 2.0 * force / (omega * omega);
        let peak = xs.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            peak < 2.0 * bound,
            "ζ = {zeta}, ωΔt = 20: |x| reaches {peak:e} against the bound {bound:e}"
        );
    }
}

/// Integrates `ẍ + ω² x = F cos(Ω t) − c ẋ` with ω² on the split scheme's diagonal and the
/// damping `c` as an explicit coupling evaluated at `velocity`, for `n` steps of `dt` from rest;
/// returns per step the position, the velocity the damping saw (`w_n`, the one the force at
/// step n used) and the positions' second difference (the run's acceleration read-out).
fn split_explicit_damping(
    omega: f64,
    c: f64,
    big: f64,
    dt: f64,
    n: usize,
    velocity: CouplingVelocity,
) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let s = Split::new(&[omega * omega], &[0.0], dt);
    let mut back = BackwardVelocity::new(1, dt);
    let (mut x, mut vp, mut w) = ([0.0], [0.0], [0.0]);
    let (mut xs, mut ws) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for i in 0..n {
        xs.push(x[0]);
        ws.push(w[0]);
        let a = [(big * i as f64 * dt).cos() - omega * omega * x[0] - c * w[0]];
        back.remember(&x);
        s.step(i == 0, &mut x, &mut vp, &mut w, &a);
        if velocity == CouplingVelocity::Backward {
            back.velocity(&x, &mut w);
        }
    }
    // Aligned with the steps; the first and last (no central difference) are left at zero
    // and kept out of the amplitude fits.
    let mut acc = vec![0.0; n];
    for i in 1..n - 1 {
        acc[i] = (xs[i + 1] - 2.0 * xs[i] + xs[i - 1]) / (dt * dt);
    }
    (xs, ws, acc)
}

/// Complex amplitude (cosine, sine parts) of `y` at `ωΔt = 2π/period` over its last `periods`
/// whole periods.
fn amplitude(y: &[f64], period: usize, periods: usize) -> (f64, f64) {
    let n = period * periods;
    let start = y.len() - n;
    let (mut re, mut im) = (0.0, 0.0);
    for (k, v) in y[start..].iter().enumerate() {
        let ph = 2.0 * PI * ((start + k) % period) as f64 / period as f64;
        re += v * ph.cos();
        im += v * ph.sin();
    }
    (2.0 * re / n as f64, 2.0 * im / n as f64)
}

#[test]
fn stiff_mode_velocity_under_explicit_damping_is_the_closed_form() {
    // A mode far stiffer than its load (ωΔt = 0.5, 3, 30; load at ΩΔt = 2π/128) follows it
    // quasi-statically; the damping is an explicit coupling with cΔt = 0.5 (the fasteners' on
    // the rail's fastener-scale motion at NM = 400, Δt = 1e-4). Steady state by the closed
    // form X = F/(ω² − Ω² + iΩc). The backward-difference velocity the damping sees must be
    // the velocity iΩX at t_n: measured 1.0e-3–1.4e-3 off (as the hand analysis of the
    // discrete transfer function gives, an O((ΩΔt)²) error), asserted to 1 %, as are the
    // position and the second-difference acceleration −Ω²X. The predicted velocity
    // `v⁻ + Q1 g` (the vehicle's) is off by 2.25 and 225 times the amplitude at ωΔt = 3 and
    // 30 (complex difference; same analysis and measured): asserted off by more than 20 %, so
    // that this test tells the two apart.
    let (period, dt) = (128usize, 1e-4);
    let big = 2.0 * PI / (period as f64 * dt);
    let c = 0.5 / dt;
    for xi in [0.5, 3.0, 30.0] {
        let omega = xi / dt;
        let (re, im) = (omega * omega - big * big, big * c);
        let den = re * re + im * im;
        // The exact complex amplitude X = xr + i xim of x = Re(X e^{iΩt}), and iΩX.
        let (xr, xim) = (re / den, -im / den);
        let (vr, vi) = (-big * xim, big * xr);
        let amp = |y: &[f64]| {
            let (a, b) = amplitude(y, period, 20);
            (a, -b)
        };
        let rel = |(a, b): (f64, f64), (ea, eb): (f64, f64)| {
            ((a - ea).powi(2) + (b - eb).powi(2)).sqrt() / (ea * ea + eb * eb).sqrt()
        };
        let n = period * 60;
        let (xs, ws, acc) = split_explicit_damping(omega, c, big, dt, n, BACKWARD);
        // On the θ branch (ξ > 1) the mode lags its load: X_θ ≈ X / (1 + i(2θ − 1)ΩΔt) far
        // above the step (hand expansion of its two-step form, 1 − det = (2θ − 1)ξ²/D against
        // 1 − tr + det = ξ²/D), 2.45 % at ΩΔt = 2π/128; the velocity and the acceleration
        // must then be those of the scheme's own position, iΩX_θ and −Ω²X_θ, to 1 %.
        let lag = if xi > Split::XI_EXACT {
            (2.0 * Split::THETA - 1.0) * big * dt
        } else {
            0.0
        };
        let (ax, bx) = amp(&xs);
        let e_x = rel((ax, bx), (xr, xim));
        let e_w = rel(amp(&ws), (-big * bx, big * ax));
        let e_a = rel(amp(&acc[..n - 1]), (-big * big * ax, -big * big * bx));
        eprintln!("ωΔt = {xi}: errors x {e_x:.2e} (lag {lag:.2e}), w {e_w:.2e}, a {e_a:.2e}");
        assert!(
            (e_x - lag).abs() < 1e-2 && e_w < 1e-2 && e_a < 1e-2,
            "ωΔt = {xi}: errors x {e_x} (lag {lag}), w {e_w}, a {e_a}"
        );
        if xi > 1.0 {
            let (_, ws, _) =
                split_explicit_damping(omega, c, big, dt, n, CouplingVelocity::Predicted);
            let e_p = rel(amp(&ws), (vr, vi));
            eprintln!("ωΔt = {xi}: predicted velocity off by {e_p:.2e}");
            assert!(
                e_p > 0.2,
                "ωΔt = {xi}: predicted velocity off by only {e_p}"
            );
        }
    }
}

#[test]
fn damping_cap_above_the_band_is_the_observed_blow_up_and_grows_with_xi() {
    // The θ-method above ξ = 1 damps a stiff mode's free motion, so an explicit damping on a
    // coordinate far above the step may exceed the exact branch's ĉ ≈ 1 (module doc). For
    // coordinates at ξ = 1.5, 5 and 20, the cap that `damping_cap` finds from the spectral
    // radius must be where a time-stepped run (constant unit force, from rest, 20 000 steps)
    // turns from bounded (within 10× its static displacement) at 0.97 × the cap to growing
    // (beyond 1e3×) at 1.03 ×: an observation independent of the eigenvalues.
    let dt = 1e-4;
    let mut last = 0.0;
    for xi in [1.5, 5.0, 20.0] {
        let cap = SplitStability::damping_cap(xi);
        let omega = xi / dt;
        let stat = 1.0 / (omega * omega);
        let peak = |factor: f64| {
            let (xs, _, _) =
                split_explicit_damping(omega, factor * cap / dt, 0.0, dt, 20_000, BACKWARD);
            xs.iter().fold(0.0f64, |m, x| m.max(x.abs())) / stat
        };
        let (inside, outside) = (peak(0.97), peak(1.03));
        eprintln!(
            "ξ = {xi}: cap ĉ = {cap:.4}; peak/static {inside:.3e} inside, {outside:.3e} outside"
        );
        assert!(
            inside < 10.0 && (outside.is_nan() || outside >= 1e3),
            "ξ = {xi}: cap {cap}, peak/static {inside} at 0.97×, {outside} at 1.03×"
        );
        assert!(cap > last, "the cap must grow with ξ: {cap} at ξ = {xi}");
        last = cap;
    }
    // Far above the step it exceeds the exact branch's ĉ = 1 many times over.
    assert!(last > 10.0, "cap {last} at ξ = 20");
}

#[test]
fn damping_relief_is_one_on_the_exact_branch_and_falls_with_xi() {
    // The relief is a lower bound of the cap taken at the grid point below ξ: that needs the
    // cap to rise along the grid (checked point by point), so the relief falls with ξ; and a
    // coordinate at ξ must count its damping at most by its own cap's ratio to the worst
    // checked one (the reference, below one: 0.84 at ξ = 1). A free coordinate (ξ = 0 at
    // every step, the vehicle's) counts it by exactly that ratio, reference / cap(0), with
    // cap(0) = 1 (the hand derivation in `explicit_damping_limit_matches_the_hand_derivation`);
    // the rest of the exact branch by one, so that no coordinate's factor rises with Δt.
    let reference = Split::XI_CHECKED
        .iter()
        .map(|&x| SplitStability::damping_cap(x))
        .fold(f64::INFINITY, f64::min);
    assert!(
        reference > 0.5 && reference <= 1.0,
        "reference cap {reference}"
    );
    let free = SplitStability::damping_relief(0.0);
    assert!(
        (free - reference).abs() <= 1e-9 && (SplitStability::damping_cap(0.0) - 1.0).abs() < 1e-9,
        "free coordinate: relief {free}, reference {reference}"
    );
    for xi in [1e-6, 0.3, 1.0] {
        assert_eq!(SplitStability::damping_relief(xi), 1.0, "ξ = {xi}");
    }
    let mut prev_cap = 0.0;
    let mut prev_relief = 1.0;
    for &g in &SplitStability::RELIEF_GRID {
        let cap = SplitStability::damping_cap(g * (1.0 + 1e-12));
        assert!(cap > prev_cap, "cap {cap} at ξ = {g} below {prev_cap}");
        prev_cap = cap;
        for xi in [g * 1.0001, g * 1.1] {
            let r = SplitStability::damping_relief(xi);
            assert!(
                r <= prev_relief + 1e-15,
                "relief {r} at ξ = {xi} above {prev_relief}"
            );
            assert!(
                r * SplitStability::damping_cap(xi) >= reference * (1.0 - 1e-9),
                "ξ = {xi}: relief {r} counts the damping below its own cap"
            );
            prev_relief = r;
        }
    }
}

#[test]
fn stiffness_cap_is_the_spectral_radius_boundary_and_its_relief_exact_alone() {
    // The closed form r(ξ) of `stiffness_cap` (ξ² cot²(ξ/2) on the exact branch, 4 at ξ = 0,
    // 4 + (2θ − 1)² ξ² on the θ-method) against the scalar step's spectral radius, just
    // inside (1 − 1e-6) and just outside (1 + 1e-3) in ω_cΔt, with no explicit damping.
    for xi in [0.0, 0.3, 0.7, 1.0, 1.0001, 2.0, 5.0, 30.0] {
        let want = SplitStability::stiffness_cap(xi).sqrt();
        let inside = Split::spectral_radius(xi, 0.0, want * (1.0 - 1e-6), 0.0, BACKWARD);
        let outside = Split::spectral_radius(xi, 0.0, want * (1.0 + 1e-3), 0.0, BACKWARD);
        assert!(
            inside <= 1.0 + 1e-9 && outside > 1.0 + 1e-6,
            "ξ = {xi}: radius {inside} inside, {outside} outside ω_cΔt = {want}"
        );
    }
    // A stiffness acting on one coordinate alone, counted with its relief, must be limited by
    // the scalar check exactly where that coordinate's own cap puts it (below it on the rest
    // of the exact branch, where the relief is one): the relieved count never allows more than
    // the coordinate takes. Free coordinate: exactly its cap, 2/ω_c.
    let scheme = SplitStability::default();
    for xi in [0.0, 0.5, 1.0, 1.5, 3.0, 10.0, 30.0] {
        let relief = SplitStability::stiffness_relief(xi);
        let omega = 1e3;
        let limit = scheme.stable_dt(omega * relief.sqrt(), 0.0) * omega;
        let own = SplitStability::stiffness_cap(xi).sqrt();
        eprintln!(
            "ξ = {xi}: relief {relief:.4}, relieved limit ω_cΔt {limit:.4}, own cap {own:.4}"
        );
        assert!(
            limit <= own * (1.0 + 1e-8),
            "ξ = {xi}: relieved limit {limit} above the coordinate's own {own}"
        );
        if xi == 0.0 || xi > Split::XI_EXACT {
            assert!(
                (limit / own - 1.0).abs() < 1e-8,
                "ξ = {xi}: {limit} vs {own}"
            );
        }
    }
}

#[test]
fn relieved_count_stays_inside_each_coordinates_own_region() {
    // The relief scales stiffness and damping separately (each to its own cap), but a
    // coordinate carries both at once. For a single coordinate at a fixed ξ with an explicit
    // stiffness ω_c and damping c_c in ratios c_c/ω_c from 0.05 to 20, the relieved scalar check
    // (`stable_dt` on (V ω_c, W² c_c)) must allow no larger Δt than that coordinate's own
    // spectral radius does (bisected on the radius itself, an observation of the step map
    // independent of the relief tables; tolerance 1e-6, the bisections are to 1e-10).
    let scheme = SplitStability::default();
    let mut worst = 0.0f64;
    for xi in [0.0, 1.5, 2.5, 5.0, 10.0, 30.0] {
        let (v2, w2) = (
            SplitStability::stiffness_relief(xi),
            SplitStability::damping_relief(xi),
        );
        for ratio in [0.05, 0.2, 0.5, 1.0, 2.0, 5.0, 20.0] {
            let (omega, c): (f64, f64) = (1e3, 1e3 * ratio);
            let own = slabtrack::solve::integrator::largest_stable(omega.max(c), |h| {
                Split::spectral_radius(xi, 0.0, omega * h, c * h, BACKWARD)
            });
            let relieved = scheme.stable_dt(omega * v2.sqrt(), c * w2);
            worst = worst.max(relieved / own);
            assert!(
                relieved <= own * (1.0 + 1e-6),
                "ξ = {xi}, c/ω = {ratio}: relieved check allows {relieved}, the coordinate {own}"
            );
        }
    }
    eprintln!("largest relieved / own limit: {worst:.4}");
}

#[test]
fn explicit_damping_limit_matches_the_hand_derivation() {
    // Pure explicit damping ĉ = cΔt on a free coordinate (ξ = 0, velocity Verlet; Δt = 1).
    // With the backward difference w_n = (3 d_n − d_{n−1})/2 of the position increments
    // d_n = x_n − x_{n−1}, Verlet gives d_{n+1} = d_n + g_n, so
    // d_{n+1} = (1 − 3ĉ/2) d_n + (ĉ/2) d_{n−1}; with the predicted velocity
    // v̂_{n+1} = v_n + g_n the state (v, g) maps by [[1 − ĉ/2, (1 − ĉ)/2], [−ĉ, −ĉ]]. Both
    // have the characteristic polynomial λ² − (1 − 3ĉ/2) λ − ĉ/2, stable (Jury:
    // |trace| ≤ 1 + determinant) iff ĉ ≤ 1. Just inside and just outside, for both.
    for velocity in [BACKWARD, CouplingVelocity::Predicted] {
        let inside = Split::spectral_radius(0.0, 0.0, 0.0, 1.0 - 1e-6, velocity);
        let outside = Split::spectral_radius(0.0, 0.0, 0.0, 1.0 + 1e-3, velocity);
        assert!(
            inside <= 1.0 + 1e-9 && outside > 1.0 + 1e-6,
            "{velocity:?}: radius {inside} inside, {outside} outside ĉ = 1"
        );
    }
}

#[test]
fn scalar_stability_limit_matches_the_hand_derivation() {
    // Undamped, with the coupling κ = ω_c² explicit: the two-step form
    // x_{n+1} − 2c(ξ) x_n + x_{n−1} = −Δt² ψ(ξ) κ x_n is stable iff (ω_c Δt)² ≤ 2(1 + c)/ψ:
    // ξ = 0 (Verlet): 4; exact propagator (ξ ≤ 1) ξ cot(ξ/2) squared. On the θ-method the
    // two-step form is x_{n+1} − tr x_n + det x_{n−1} = −Δt² κ x_n / D (D = 1 + θ²ξ², tr and
    // det as in `far_above_two_over_omega_statics_are_exact_and_the_response_bounded`), stable
    // iff 1 + tr + det ≥ κΔt²/D: (ω_c Δt)² ≤ 4 + (2θ − 1)²ξ² (4 on the trapezoid, 6.25 at
    // θ = ¾, ξ = 3). So the limit over the checked diagonal parts is
    // ω_c Δt = 1·cot(½) = 1.830487… (ξ = 1), to the bisection's 1e-9.
    let theta_limit = |xi: f64| (4.0 + (2.0 * Split::THETA - 1.0).powi(2) * xi * xi).sqrt();
    for omega in [1.0, 1e3, 6.8e3, 5e4] {
        let wdt = SplitStability::default().stable_dt(omega, 0.0) * omega;
        let want = 1.0 / (0.5f64).tan();
        assert!(
            (wdt - want).abs() < 1e-8,
            "ω = {omega}: ω_c Δt_max = {wdt}, expected cot(1/2) = {want}"
        );
    }
    for (xi, want) in [
        (0.0, 2.0),
        (0.5, 0.5 / (0.25f64).tan()),
        (1.0, 1.0 / (0.5f64).tan()),
        (3.0, theta_limit(3.0)),
        (30.0, theta_limit(30.0)),
    ] {
        // Just inside and just outside the hand limit.
        let inside = Split::spectral_radius(xi, 0.0, want * (1.0 - 1e-6), 0.0, BACKWARD);
        let outside = Split::spectral_radius(xi, 0.0, want * (1.0 + 1e-3), 0.0, BACKWARD);
        assert!(
            inside <= 1.0 + 1e-9 && outside > 1.0 + 1e-6,
            "ξ = {xi}: radius {inside} inside, {outside} outside the limit ω_cΔt = {want}"
        );
    }
    // The exact propagator's resonance at ξ = π (why the branch switches at ξ = 1): any
    // coupling at all is unstable there.
    let r = Split::spectral_radius(PI, 0.0, 0.05, 0.0, BACKWARD);
    assert!(r <= 1.0 + 1e-9, "ξ = π uses the θ-method: radius {r}");
}

/// A short linear system: moving force on a 12 m track with fasteners, slabs, mortar and
/// support (no vehicle, no contacts), the split integrator, 60 rail modes.
fn small_linear(dt: Auto<f64>) -> RunParams {
    let mut p = RunParams {
        load: Load::MovingForce { force_n: 1e5 },
        ..Default::default()
    };
    p.track.length_m = 12.9;
    p.track.mortar.model = slabtrack::params::MortarModel::Discrete;
    p.track.mortar.unit_length_m = Auto::Value(0.05);
    p.irregularity.source = IrregularitySource::None;
    p.run.integrator = Integrator::Split;
    p.run.modes.rail = Auto::Value(60);
    p.run.modes.slab = Auto::Value(4);
    p.run.modes.support = Auto::Value(30);
    p.run.speed_kmh = 100.0;
    p.run.dt_s = dt;
    p.run.start_rear_wheel_m = 2.0;
    p.run.end_front_wheel_m = 10.0;
    p.run.window_front_wheel_m = [2.0, 10.0];
    p.run.observe_at_m = Some(vec![6.0]);
    p
}

#[test]
fn reported_limit_brackets_the_observed_blow_up() {
    // The reported limit is the scalar bound on the explicit part's top Ritz pairs, taken at
    // the worst diagonal part (ξ = 1), with the stiffness and the damping on each coordinate
    // relieved by its own diagonal part (its own cap over the worst one: free coordinates and
    // the θ-method above ξ = 1). On this system the damping sets it (ω_max Δt = 0.55), and
    // the relieved count still adds the damping of coordinates on both branches as if they
    // were one, so the limit is conservative: the observed blow-up must lie in [1, 1.4] × the
    // reported limit (measured 1.307–1.311; 1.326–1.332 before the stiffness relief and the
    // free coordinates' own cap, 1.110–1.115 with the trapezoid above ξ = 1 and no relief),
    // so that a limit grown far too conservative fails too.
    observed_blow_up(
        &small_linear(Auto::Auto),
        "rail_disp_at_6m_peak",
        0.999,
        1.4,
    );
}

/// Observed blow-up of a prepared run, as a multiple of its reported limit: bisection to
/// 0.5 % between `lo` (must be stable) and `hi` (must blow up). The prepared system is run at
/// trial steps (its mortar unit is fixed, so nothing but Δt depends on the trial); a run is
/// unstable if it diverges or `channel`'s peak exceeds 10× that of the run at 0.9× the limit.
/// Asserts the bracket: bounded at `lo`, blown up at `hi`.
fn observed_blow_up(params: &RunParams, channel: &str, lo: f64, hi: f64) -> (f64, f64) {
    let mut pr = prepare(&params.resolve().unwrap()).expect("prepare");
    let limit = pr.stability.dt_max_s;
    eprintln!(
        "explicit-part ω_max = {:.1} rad/s, reported limit {limit:e} s (ω_max·Δt = {:.4})",
        pr.stability.omega_max,
        pr.stability.omega_max * limit
    );
    let duration = pr.n_steps as f64 * pr.dt_s;
    let mut peak_at = |factor: f64| -> Option<f64> {
        pr.dt_s = factor * limit;
        pr.n_steps = (duration / pr.dt_s).ceil() as usize;
        match pr.run() {
            Ok(out) => Some(out.metrics[channel]).filter(|v| v.is_finite()),
            Err(Error::Diverged { .. }) => None,
            Err(e) => panic!("unexpected error {e}"),
        }
    };
    let reference = peak_at(0.9).expect("0.9 × the limit must run");
    let mut stable = |f: f64| peak_at(f).is_some_and(|v| v < 10.0 * reference);
    assert!(stable(lo), "{lo} × the reported limit must stay bounded");
    assert!(!stable(hi), "{hi} × the reported limit must blow up");
    let (mut lo, mut hi) = (lo, hi);
    while hi / lo > 1.005 {
        let mid = (lo * hi).sqrt();
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    eprintln!("observed blow-up between {lo:.4} and {hi:.4} × the reported limit");
    (lo, hi)
}

#[test]
fn reported_limit_holds_with_a_vehicle_on_implicit_contacts() {
    // The vehicle's contacts are solved implicitly, but the limit keeps them, linearised at
    // twice the static load, in the explicit part: left out, the reported limit was 1.11×
    // the observed blow-up on this system (the contact-coupled modes are not covered by the
    // scalar bound). With them it must be conservative: bounded at 0.999×; the observed
    // blow-up is 1.32× (printed; 1.52× before the stiffness relief and the free coordinates'
    // own damping cap, 1.46× with the trapezoid above ξ = 1 and no damping relief, 1.38× with
    // the damping at the predicted velocity), asserted within [1, 1.45]× so that a limit
    // grown far too conservative fails too.
    observed_blow_up(
        &vehicle_smooth(JointModel::Free),
        "wheelset_acc_peak",
        0.999,
        1.45,
    );
}

/// The short coupled run with the split scheme on a smooth rail, 160 rail modes, slab joints
/// `joints` and Δt auto.
fn vehicle_smooth(joints: JointModel) -> RunParams {
    let mut p = coupled(Integrator::Split, 1e-4);
    p.track.slab.joints.model = joints;
    p.irregularity.source = IrregularitySource::None;
    p.run.modes.rail = Auto::Value(160);
    p.run.dt_s = Auto::Auto;
    p
}

#[test]
fn reported_limit_holds_on_the_paper_track_at_the_default_resolution() {
    // The default run (paper physics, no numerics: split, NM 500 on 100 m, the discrete
    // mortar with its unit v·Δt fixed at the prepared one) with a smooth rail, at trial steps:
    // bounded at 0.999× the reported limit (1.292e-4 s), blown up at 1.5× (measured: between
    // 1.417× and 1.422×, 1.83e-4 s, where the vehicle test above blows up too: 1.63× the
    // limit reported before the stiffness relief and the free coordinates' own damping cap).
    observed_blow_up(
        &paper_track_smooth(JointModel::Free),
        "wheelset_acc_peak",
        0.999,
        1.5,
    );
}

/// The default run (paper physics, no numerics) on a smooth rail with slab joints `joints`,
/// the discrete mortar with its unit v·Δt fixed at the prepared one, half the run (the leading
/// wheelset to 50 m: a blow-up shows within it).
fn paper_track_smooth(joints: JointModel) -> RunParams {
    let file = r#"{"preset": "paper", "track": {"mortar": {"model": "discrete",
        "unit_length_m": "auto"}}, "irregularity": {"source": "none"},
        "run": {"speed_kmh": 300}}"#;
    let mut p = RunParams::from_json_str(file, "test").expect("run file");
    p.track.slab.joints.model = joints;
    p.run.end_front_wheel_m = 50.0;
    p.run.window_front_wheel_m = [40.0, 50.0];
    let auto = prepare(&p.resolve().unwrap()).expect("prepare");
    p.track.mortar.unit_length_m = Auto::Value(p.run.speed_m_s() * auto.dt_s);
    p
}

#[test]
fn moving_force_on_bare_rail_matches_fryba_at_nm_800_and_dt_1e_4() {
    // As tests/physics_moving_load.rs (20 m undamped rail, fasteners off, 30 m/s) but with
    // NM = 800 and Δt = 1e-4: ω_800 Δt = 520, far beyond Zhai's limit (2/ω_800 = 3.8e-7 s).
    // The rail modes are uncoupled here, so each follows its own held-force step: the 35
    // lowest (ωΔt ≤ 1) exactly up to the O(Δt²) force sampling (Ω_k Δt = 4.7e-4 k), the rest
    // with exact statics. The series has the same 800 modes. The displacement is carried by
    // the low modes, whose sampling error is ~(Ω_k Δt)² ≈ 2e-7 k²; the stiff modes' phase
    // error multiplies free-vibration terms of relative size (Ω_k/ω_k)/ω_k² ≪ 1e-6. Measured
    // 1.0e-7; tolerance 1e-5 of the peak.
    const NM: usize = 800;
    let (force, speed, x_obs, x_end) = (1.0e3, 30.0, 10.0, 19.9);
    let mut p = physics_support::bare_rail(20.0, NM, force, speed, x_end, x_obs, 1e-4);
    p.run.integrator = Integrator::Split;
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    let out = pr.run().expect("run");
    let fryba = |t: f64| physics_support::fryba(&p, NM, force, speed, x_obs, t);
    let h = &out.histories;
    let ch = h.channel("rail_disp_at_10m").expect("channel");
    let (mut err, mut peak) = (0.0f64, 0.0f64);
    for (t, w) in h.time_s.iter().zip(&ch.values) {
        let want = fryba(*t);
        err = err.max((w - want).abs());
        peak = peak.max(want.abs());
    }
    eprintln!(
        "NM = {NM}, Δt = 1e-4: max |w − Fryba| / peak = {:.3e}",
        err / peak
    );
    assert!(err / peak < 1e-5, "error {:e} of the peak", err / peak);
}

/// The short full vehicle–track run of tests/physics_integrator.rs with `integrator`.
fn coupled(integrator: Integrator, dt: f64) -> RunParams {
    let mut p = physics_support::short_coupled(dt);
    p.run.integrator = integrator;
    p
}

/// Largest |a − b| over the times of `a` (b sampled `stride` times finer), relative to the peak
/// |b|, for channel `name`.
fn history_error(
    a: &slabtrack::solve::Histories,
    b: &slabtrack::solve::Histories,
    stride: usize,
    name: &str,
) -> f64 {
    let (ca, cb) = (a.channel(name).unwrap(), b.channel(name).unwrap());
    let peak = cb.values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    ca.values
        .iter()
        .enumerate()
        .filter(|(i, _)| i * stride < cb.values.len())
        .fold(0.0f64, |m, (i, v)| m.max((v - cb.values[i * stride]).abs()))
        / peak
}

#[test]
fn coupled_scheme_converges_at_second_order_to_zhai_at_a_fine_step() {
    // Reference: Zhai's method at Δt = 2.5e-6 s (ω_max Δt ≈ 0.05: its own O(Δt²) error is
    // ~1e-3 of the split scheme's at 2.5e-5 if the constants are alike). The split scheme at
    // Δt = 1e-4, 5e-5, 2.5e-5 s against it, whole histories compared at the coarse steps:
    // displacements, contact force and vehicle accelerations must agree to 2e-2 of their peak
    // at 1e-4 s, and every channel, the track accelerations (second differences of the
    // positions) included, must converge at order 2: 2 ± 0.3 over the finer halving, at least
    // 1.5 over the coarser one, where the next-order term still shows (measured: the wheelset
    // acceleration and the contact force 1.61 and 1.62 there, 1.89 and 1.90 on the finer
    // halving, with errors below those of the predicted coupling velocity at every level:
    // 3.5e-3 against 4.0e-3 and 7.2e-4 against 1.0e-3 at 1e-4 s). The track accelerations'
    // errors at 1e-4 s on this short, lightly resolved track (rail 0.21, slab 0.043 of their
    // peaks) are printed, not asserted.
    let zhai = prepare(&coupled(Integrator::Zhai, 2.5e-6).resolve().unwrap()).expect("zhai");
    eprintln!(
        "Zhai reference: ω_max = {:.0} rad/s, limit {:e} s",
        zhai.stability.omega_max, zhai.stability.dt_max_s
    );
    let reference = zhai.run().expect("zhai run").histories;
    let dts = [1e-4, 5e-5, 2.5e-5];
    let runs: Vec<_> = dts
        .iter()
        .map(|&dt| {
            let pr = prepare(&coupled(Integrator::Split, dt).resolve().unwrap()).expect("split");
            eprintln!(
                "split Δt = {dt:e}: explicit-part ω_max = {:.0} rad/s, limit {:e} s",
                pr.stability.omega_max, pr.stability.dt_max_s
            );
            pr.run().expect("split run").histories
        })
        .collect();
    let checked = [
        "car_body_acc",
        "bogie_acc",
        "wheelset_acc",
        "contact_force",
        "rail_disp_at_20m",
        "slab_disp_at_20m",
        "support_disp_at_20m",
    ];
    let reported = ["rail_acc_at_20m", "slab_acc_at_20m"];
    let mut failures = Vec::new();
    for name in checked.iter().chain(&reported) {
        let errs: Vec<f64> = dts
            .iter()
            .zip(&runs)
            .map(|(dt, h)| history_error(h, &reference, (dt / 2.5e-6).round() as usize, name))
            .collect();
        let orders: Vec<f64> = errs.windows(2).map(|e| (e[0] / e[1]).log2()).collect();
        eprintln!("{name}: errors {errs:.3?}, orders {orders:.2?}");
        if checked.contains(name) && errs[0] >= 2e-2 {
            failures.push(format!("{name}: error {:e} at Δt = 1e-4", errs[0]));
        }
        if orders[0] < 1.5 || !(1.7..=2.5).contains(&orders[1]) {
            failures.push(format!("{name}: orders {orders:.2?} (errors {errs:?})"));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// [`small_linear`] on connected slabs (one joint, at 6.45 m), with ten slab modes, so that the
/// joint's springs bend and shear the slab ends far above the slabs' own modes.
fn small_connected(dt: Auto<f64>) -> RunParams {
    let mut p = small_linear(dt);
    p.track.slab.joints.model = JointModel::Connected;
    p.run.modes.slab = Auto::Value(10);
    p.run.observe_at_m = Some(vec![6.0, 6.4, 6.5]);
    p
}

/// Highest frequency (rad/s) of the joint springs alone on the track's masses: the top
/// eigenvalue of `M^{-1/2} (Σ k b bᵀ) M^{-1/2}`, built here from the springs.
fn joint_omega(tm: &slabtrack::model::track::TrackModel) -> f64 {
    let n = tm.dof();
    let mut k = nalgebra::DMatrix::<f64>::zeros(n, n);
    for s in tm.joint_springs() {
        let mut b = vec![0.0; n];
        let (o, w) = &s.upper;
        w.iter().enumerate().for_each(|(i, v)| b[o + i] += v);
        let (o, w) = s.lower.as_ref().expect("a joint has two sides");
        w.iter().enumerate().for_each(|(i, v)| b[o + i] -= v);
        for i in 0..n {
            for j in 0..n {
                k[(i, j)] += s.k * b[i] * b[j] / (tm.mass[i] * tm.mass[j]).sqrt();
            }
        }
    }
    nalgebra::SymmetricEigen::new(k).eigenvalues.max().sqrt()
}

#[test]
fn connected_slabs_take_the_free_slabs_step_and_the_limit_brackets_the_blow_up() {
    // The joints are solved implicitly and left out of the explicit part (src/solve/
    // implicit_joints.rs derives why the limit is then the rest's). Held explicit, the joint
    // springs alone (their frequency on the slabs' masses, built here) would cap the step at
    // 1.83/ω_J (the split scheme's undamped scalar bound): the reported limit must be at least
    // twice that, within 10 % of the free slabs' (measured: equal to the bit: the same
    // explicit remainder), bounded at 0.999× the limit and blown up at 1.4× (the free slabs'
    // bracket on this system, reported_limit_brackets_the_observed_blow_up; measured
    // 1.267–1.270).
    let mut free = small_connected(Auto::Auto);
    free.track.slab.joints.model = JointModel::Free;
    let free = prepare(&free.resolve().unwrap())
        .expect("free")
        .stability
        .dt_max_s;
    let connected = prepare(&small_connected(Auto::Auto).resolve().unwrap()).expect("connected");
    let omega_j = joint_omega(&connected.track);
    let limit = connected.stability.dt_max_s;
    eprintln!(
        "joint springs alone: ω_J = {omega_j:.0} rad/s (1.83/ω_J = {:e} s); reported limit \
         {limit:e} s, free slabs {free:e} s",
        1.83 / omega_j
    );
    assert!(
        limit > 2.0 * 1.83 / omega_j,
        "the joints must not cap the step"
    );
    assert!(
        (limit / free - 1.0).abs() < 0.1,
        "{limit:e} vs free {free:e}"
    );
    observed_blow_up(
        &small_connected(Auto::Auto),
        "slab_disp_at_6_4m_peak",
        0.999,
        1.4,
    );
}

#[test]
fn connected_slabs_limit_holds_with_a_vehicle_and_on_the_paper_track() {
    // With a vehicle on implicit contacts (as reported_limit_holds_with_a_vehicle_on_implicit_
    // contacts, three joints on its 40 m track) and on the paper's track at the default
    // numerics with its smooth rail (half the run, as reported_limit_holds_on_the_paper_
    // track_at_the_default_resolution): bounded at 0.999× the reported limit, blown up at
    // 1.45× and 1.5×, the free slabs' brackets (measured: 1.321–1.325× and 1.417–1.421×,
    // the free slabs' own to 1e-3: both blow up where the wheelsets' primary damping does).
    let p = vehicle_smooth(JointModel::Connected);
    observed_blow_up(&p, "wheelset_acc_peak", 0.999, 1.45);
    let p = paper_track_smooth(JointModel::Connected);
    observed_blow_up(&p, "wheelset_acc_peak", 0.999, 1.5);
}

#[test]
fn connected_slabs_follow_a_slow_force_quasi_statically() {
    // A 1e5 N force crossing the joint at 1 km/h: the split scheme at its reported step
    // (with the joints implicit) must follow the static deflection K⁻¹ f of the force's
    // position (dense Cholesky of the assembled track, joints in K: what the joints carry in
    // balance) at the slab ends on both sides of the joint and mid-slab. The dynamic part is
    // of order (Ω/ω₁)² with the fastener-passing Ω = 2.7 rad/s against the track's lowest
    // ω₁ ≈ 500 rad/s: < 1e-4; the damped start-up transient of the fade-free start is nil
    // (the run starts in the static state). Tolerance 1e-3 of the peak deflection. The
    // joint's shear spring is what makes the two ends move together (their static
    // deflections must be within 2 % of each other here: 6.4 and 6.5 m, 0.1 m apart).
    let mut p = small_connected(Auto::Auto);
    p.run.speed_kmh = 1.0;
    p.run.start_rear_wheel_m = 5.5;
    p.run.end_front_wheel_m = 7.5;
    p.run.window_front_wheel_m = [5.5, 7.5];
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    let out = pr.run().expect("run");
    let h = &out.histories;
    let stride = pr.n_steps / 40;
    let hertz = slabtrack::model::contact::Hertz::for_wheel_radius(0.43);
    for (name, x) in [("6m", 6.0), ("6_4m", 6.4), ("6_5m", 6.5)] {
        let ch = h.channel(&format!("slab_disp_at_{name}")).expect("channel");
        let probe = pr.track.probe(Layer::Slab, x);
        let (mut err, mut peak) = (0.0f64, 0.0f64);
        for n in (0..=pr.n_steps).step_by(stride) {
            let st = static_equilibrium(None, &hertz, &pr.track, &[h.front_wheel_m[n]], &[1e5])
                .expect("static");
            let want: f64 = (0..probe.weights.len())
                .map(|i| probe.weights[i] * st.track[probe.offset + i])
                .sum();
            err = err.max((ch.values[n] - want).abs());
            peak = peak.max(want.abs());
        }
        eprintln!(
            "slab at {x} m: quasi-static error {:.2e} of the peak {peak:.3e} m",
            err / peak
        );
        assert!(err / peak < 1e-3, "slab at {x} m: error {:e}", err / peak);
    }
    let at = |name: &str| h.channel(name).expect("channel").values[pr.n_steps / 2];
    let (left, right) = (at("slab_disp_at_6_4m"), at("slab_disp_at_6_5m"));
    assert!(
        (left / right - 1.0).abs() < 0.02,
        "joint ends {left:e} and {right:e} m"
    );
}

#[test]
fn connected_slabs_at_the_auto_step_match_zhai_at_a_fine_step() {
    // The paper's track as built with the 1.95 m defect (joint 8 at 51.6 m next to it), the
    // default numerics (split, Δt auto ≈ 1.03e-4 s with the joints implicit), against Zhai's
    // method at Δt = 5e-6 s on the same modes (its limit is 2.4e-5 s; at 1e-5 s it differs
    // from 5e-6 s by at most 4e-4 in these peaks, so the reference is converged in Δt far
    // below the tolerances). Every peak within 2 % (the rail's
    // acceleration 3 %), as the default's accuracy targets; the contact force's std too.
    // Measured: at most 0.72 % (the slab acceleration 0.4 m from the joint), the rail
    // acceleration 0.4 %.
    let file = |integrator: &str, dt: &str| {
        format!(
            r#"{{"preset": "paper", "track": {{"slab": {{"joints": {{"model": "connected"}}}},
            "defects": [{{"start_m": 49.025, "length_m": 1.95, "stiffness_factor": 0,
            "damping_factor": 0}}]}}, "irregularity": {{"source": "german_low", "seed": 1}},
            "run": {{"speed_kmh": 300, "integrator": "{integrator}", "dt_s": {dt},
            "observe_at_m": [45.2, 50, 51.6, 51.7]}}}}"#
        )
    };
    let run = |integrator: &str, dt: &str| {
        let p = RunParams::from_json_str(&file(integrator, dt), "test").expect("run file");
        let pr = prepare(&p.resolve().unwrap()).expect("prepare");
        eprintln!("{integrator}: Δt = {:e} s", pr.dt_s);
        pr.run().expect("run").metrics
    };
    let split = run("split", "\"auto\"");
    let zhai = run("zhai", "5e-6");
    let mut failures = Vec::new();
    for (key, want) in zhai
        .iter()
        .filter(|(k, _)| k.ends_with("_peak") || k.as_str() == "contact_force_std")
    {
        let err = (split[key] - want).abs() / want.abs();
        let tol = if key.starts_with("rail_acc") {
            3e-2
        } else {
            2e-2
        };
        eprintln!("{key}: {:+.4} %", 100.0 * (split[key] / want - 1.0));
        if err.is_nan() || err > tol {
            failures.push(format!("{key}: {} vs {want} ({err:e})", split[key]));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Spectral radius of the engine's own split step (`Split::step`, the joints'
/// `ImplicitJoints::correct`, the coupling damping at `BackwardVelocity`) on one coordinate
/// with diagonal part ξ_d = ω_d Δt (`cd_dt` = c_d Δt), an implicit joint spring to ground of
/// stiffness `xi_j²/Δt²` (none at 0) and the explicit coupling (κ = `kc_dt2`/Δt², c =
/// `cc_dt`/Δt) at Δt = 1: the step is linear in the state (x_n, v⁻_n, x_{n−1}, x_{n−2}), so
/// its matrix is built column by column from unit states.
fn joint_step_radius(xi_d: f64, cd_dt: f64, xi_j: f64, kc_dt2: f64, cc_dt: f64) -> f64 {
    use slabtrack::model::track::ModalSpring;
    use slabtrack::solve::implicit_joints::ImplicitJoints;
    let split = Split::new(&[xi_d * xi_d], &[cd_dt], 1.0);
    let kj = xi_j * xi_j;
    let spring = ModalSpring {
        upper: (0, vec![1.0]),
        lower: None,
        k: kj,
        c: 0.0,
    };
    let mut joints = ImplicitJoints::new(&[spring], split.steps(), &[1.0]).expect("a spring");
    let mut column = |state: [f64; 4]| -> [f64; 4] {
        let [x, vp, x0, x00] = state;
        let mut backward = BackwardVelocity::new(1, 1.0);
        backward.remember(&[x00]);
        backward.remember(&[x0]);
        let mut w = [0.0];
        backward.velocity(&[x], &mut w);
        // The operator's acceleration at x_n, the joint included (as the track's forces are).
        let a = [-(kc_dt2 + kj) * x - cc_dt * w[0] - xi_d * xi_d * x - cd_dt * w[0]];
        backward.remember(&[x]);
        let (mut xs, mut v_part) = ([x], [vp]);
        split.step(false, &mut xs, &mut v_part, &mut w, &a);
        joints.correct(backward.previous(), &mut xs, &mut v_part);
        [xs[0], v_part[0], x, x0]
    };
    let cols = [
        column([1.0, 0.0, 0.0, 0.0]),
        column([0.0, 1.0, 0.0, 0.0]),
        column([0.0, 0.0, 1.0, 0.0]),
        column([0.0, 0.0, 0.0, 1.0]),
    ];
    let m = nalgebra::Matrix4::from_fn(|i, j| cols[j][i]);
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

#[test]
fn an_implicit_joint_of_any_stiffness_leaves_the_explicit_caps_unchanged() {
    // The claim the limit rests on (src/solve/implicit_joints.rs): with the joint's force held
    // at its mid-step average, the joint drops out of the stability condition. On the
    // engine's own step on one coordinate, the largest stable explicit stiffness κΔt² and
    // explicit damping cΔt (backward-difference velocity) must be those without the joint,
    // for joints from ξ_j = 0.3 to 30 (the paper track's reach about 3.4) and diagonal parts
    // on the exact branch (ξ_d = 0, 0.5, 1, also damped) and on the θ branch (3, 10); both
    // caps found by the same bisection (1e-10), so they must agree to 1e-6 (measured: to the
    // bisection's resolution). Without the joint they are the caps of `SplitStability` (4,
    // cot²½ = 3.35 at ξ = 1, …), and the joint alone (no coupling) is stable: its mode is
    // neutral (|z| = 1), computed to a rounding of order ξ_j² ε, so radius ≤ 1 + 1e-9. (From
    // ξ_j ≈ 100 on that rounding, ~2e-12 and more, exceeds the bisection's 1 + 1e-12 test of
    // growth on the undamped coordinates, whose modes are all neutral below the caps.)
    for (xi_d, cd) in [
        (0.0, 0.0),
        (0.5, 0.0),
        (1.0, 0.0),
        (0.5, 0.1),
        (3.0, 0.0),
        (10.0, 0.0),
    ] {
        let caps = |xi_j: f64| {
            let k = largest_stable(1.0, |h| joint_step_radius(xi_d, cd, xi_j, h * h, 0.0));
            let c = largest_stable(1.0, |h| joint_step_radius(xi_d, cd, xi_j, 0.0, h));
            (k * k, c)
        };
        let (k0, c0) = caps(0.0);
        for xi_j in [0.3, 1.0, 3.0, 10.0, 30.0] {
            let (k, c) = caps(xi_j);
            let alone = joint_step_radius(xi_d, cd, xi_j, 0.0, 0.0);
            assert!(
                alone <= 1.0 + 1e-9,
                "ξ_d {xi_d}, ξ_j {xi_j}: radius {alone}"
            );
            assert!(
                (k / k0 - 1.0).abs() < 1e-6 && (c / c0 - 1.0).abs() < 1e-6,
                "ξ_d {xi_d} (ĉ_d {cd}), ξ_j {xi_j}: caps κΔt² {k} (without {k0}), cΔt {c} \
                 (without {c0})"
            );
        }
        eprintln!("ξ_d = {xi_d} (ĉ_d {cd}): caps κΔt² {k0:.4}, cΔt {c0:.4} with any joint");
    }
}

/// Spectral radius of the engine's split step on `n` coordinates of masses `mass` (Δt = 1):
/// diagonal parts ξ_d (`xi_d`, ω_d Δt) with damping `cd` (c_d Δt), the joint springs `joints`
/// (i, j, k: a spring k between coordinates i and j, `b = e_i − e_j`) taken implicitly by
/// `ImplicitJoints`, and the explicit coupling stiffness `kc` and damping `cc` (n × n, the
/// damping at `BackwardVelocity`). The step is linear in the state (x_n, v⁻_n, x_{n−1},
/// x_{n−2}), so its 4n × 4n matrix is built column by column from unit states, as
/// [`joint_step_radius`] does for one coordinate.
fn chain_step_radius(
    xi_d: &[f64],
    cd: &[f64],
    mass: &[f64],
    joints: &[(usize, usize, f64)],
    kc: &nalgebra::DMatrix<f64>,
    cc: &nalgebra::DMatrix<f64>,
) -> f64 {
    use slabtrack::model::track::ModalSpring;
    use slabtrack::solve::implicit_joints::ImplicitJoints;
    let n = xi_d.len();
    let w2: Vec<f64> = xi_d.iter().map(|x| x * x).collect();
    let split = Split::new(&w2, cd, 1.0);
    let springs: Vec<ModalSpring> = joints
        .iter()
        .map(|&(i, j, k)| ModalSpring {
            upper: (i, vec![1.0]),
            lower: Some((j, vec![1.0])),
            k,
            c: 0.0,
        })
        .collect();
    let inv_mass: Vec<f64> = mass.iter().map(|m| 1.0 / m).collect();
    let mut implicit = ImplicitJoints::new(&springs, split.steps(), &inv_mass);
    // The operator's stiffness, the joints included (as the track's forces are).
    let mut stiffness = kc.clone();
    for &(i, j, k) in joints {
        stiffness[(i, i)] += k;
        stiffness[(j, j)] += k;
        stiffness[(i, j)] -= k;
        stiffness[(j, i)] -= k;
    }
    let mut step = nalgebra::DMatrix::<f64>::zeros(4 * n, 4 * n);
    for col in 0..4 * n {
        let mut state = vec![0.0; 4 * n];
        state[col] = 1.0;
        let (x, vp, x0, x00) = (
            &state[..n],
            &state[n..2 * n],
            &state[2 * n..3 * n],
            &state[3 * n..],
        );
        let mut backward = BackwardVelocity::new(n, 1.0);
        backward.remember(x00);
        backward.remember(x0);
        let mut w = vec![0.0; n];
        backward.velocity(x, &mut w);
        let xv = nalgebra::DVector::from_column_slice(x);
        let wv = nalgebra::DVector::from_column_slice(&w);
        let force = &stiffness * &xv + cc * &wv;
        let a: Vec<f64> = (0..n)
            .map(|i| -force[i] * inv_mass[i] - w2[i] * x[i] - cd[i] * w[i])
            .collect();
        backward.remember(x);
        let (mut xs, mut v_part) = (x.to_vec(), vp.to_vec());
        split.step(false, &mut xs, &mut v_part, &mut w, &a);
        if let Some(j) = implicit.as_mut() {
            j.correct(backward.previous(), &mut xs, &mut v_part);
        }
        for (r, value) in xs.iter().chain(&v_part).chain(x).chain(x0).enumerate() {
            step[(r, col)] = *value;
        }
    }
    step.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// A fixed positive definite 3 × 3 shape of an explicit coupling (full: every coordinate
/// coupled to every other), `G Gᵀ + 0.1 I`.
fn coupling_shape(seed: f64) -> nalgebra::DMatrix<f64> {
    let g = nalgebra::DMatrix::from_fn(3, 3, |i, j| ((i * 3 + j) as f64 * seed).sin());
    &g * g.transpose() + nalgebra::DMatrix::identity(3, 3) * 0.1
}

#[test]
fn implicit_joints_between_three_slabs_leave_the_explicit_caps_unchanged() {
    // The module's claim (src/solve/implicit_joints.rs) beyond one coordinate: three
    // coordinates of different masses (1, 2.5, 0.7 kg at Δt = 1) joined in a chain by two
    // joint springs of ξ_j² = k/m from 0.3² to 30², an explicit coupling that ties every
    // coordinate to every other (a full positive definite shape K̂ for the stiffness, another
    // Ĉ for the damping), the engine's own step and joint correction.
    //
    // On the undamped exact branch (ξ_d = 0.2, 0.5, 0.9) the derivation gives the cap in
    // closed form: the step is stable iff Δt² M^{−½} s K̂ M^{−½} ≤ diag r(ξ_i), with
    // r(ξ) = ξ² cot²(ξ/2) (the joints drop out), so the largest stable s is
    // 1/λ_max(R^{−½} M^{−½} K̂ M^{−½} R^{−½}), computed here by nalgebra's symmetric eigen
    // decomposition. The bisection on the step's eigenvalues (to 1e-10) must find it with and
    // without the joints to 1e-6 (the boundary is a double eigenvalue at −1, which rounding
    // splits by ~1e-8; the one-coordinate test measured agreement to the bisection's
    // resolution).
    //
    // On the θ branch (ξ_d = 0.5, 3, 10) and with damping (c_d Δt = 0, 0.1, 0.05) the form is
    // not symmetric and has no closed form; there the caps of the stiffness scale s and of
    // the damping scale (the explicit damping s Ĉ alone) with the joints must equal those
    // without them to 1e-6, as the module states for one coordinate.
    //
    // Joints to ξ_j = 10 (the paper track's reach about 3.4): at 30 the step's neutral modes
    // come out of the 12 × 12 eigenvalue problem at 1 + 1e-11 (rounding of order ξ_j² ε),
    // above the bisection's 1 + 1e-12 test of growth, so the cap there would measure rounding
    // (measured: 0.156 against 0.868, with |z| − 1 between −3e-14 and 3e-11 at every s tried,
    // where a real instability grows by 1e-2 and more). Alone (no coupling) the chain's
    // joints are stable to 1 + 1e-9 up to ξ_j = 30.
    let mass = [1.0, 2.5, 0.7];
    let (k_shape, c_shape) = (coupling_shape(0.7), coupling_shape(1.9));
    let zero = nalgebra::DMatrix::<f64>::zeros(3, 3);
    let chain = |xi_j: f64| -> Vec<(usize, usize, f64)> {
        if xi_j == 0.0 {
            Vec::new()
        } else {
            vec![(0, 1, xi_j * xi_j * 1.0), (1, 2, xi_j * xi_j * 0.7)]
        }
    };
    let caps = |xi_d: &[f64], cd: &[f64], xi_j: f64| {
        let joints = chain(xi_j);
        let k = largest_stable(1.0, |h| {
            chain_step_radius(xi_d, cd, &mass, &joints, &(&k_shape * (h * h)), &zero)
        });
        let c = largest_stable(1.0, |h| {
            chain_step_radius(xi_d, cd, &mass, &joints, &zero, &(&c_shape * h))
        });
        (k * k, c)
    };
    for xi_j in [0.3, 3.0, 10.0, 30.0] {
        for xi_d in [[0.2, 0.5, 0.9], [0.5, 3.0, 10.0]] {
            let alone = chain_step_radius(&xi_d, &[0.0; 3], &mass, &chain(xi_j), &zero, &zero);
            assert!(
                alone <= 1.0 + 1e-9,
                "ξ_d {xi_d:?}, ξ_j {xi_j}: radius {alone}"
            );
        }
    }
    // The exact branch, undamped: against the closed form.
    let xi_d = [0.2, 0.5, 0.9];
    let r: Vec<f64> = xi_d
        .iter()
        .map(|x: &f64| (x / (0.5 * x).tan()).powi(2))
        .collect();
    let scaled = nalgebra::DMatrix::from_fn(3, 3, |i, j| {
        k_shape[(i, j)] / (mass[i] * mass[j] * r[i] * r[j]).sqrt()
    });
    let lambda = scaled
        .symmetric_eigenvalues()
        .iter()
        .copied()
        .fold(0.0, f64::max);
    let closed = 1.0 / lambda;
    for xi_j in [0.0, 0.3, 3.0, 10.0] {
        let (k, _) = caps(&xi_d, &[0.0; 3], xi_j);
        eprintln!("exact branch, ξ_j {xi_j}: cap s {k:.8} (closed form {closed:.8})");
        assert!(
            (k / closed - 1.0).abs() < 1e-6,
            "ξ_j {xi_j}: {k} against {closed}"
        );
    }
    // The θ branch and damping: with the joints as without.
    for (xi_d, cd) in [
        ([0.5, 3.0, 10.0], [0.0; 3]),
        ([0.5, 3.0, 10.0], [0.0, 0.1, 0.05]),
        ([0.2, 0.5, 0.9], [0.1, 0.0, 0.05]),
    ] {
        let (k0, c0) = caps(&xi_d, &cd, 0.0);
        for xi_j in [0.3, 3.0, 10.0] {
            let (k, c) = caps(&xi_d, &cd, xi_j);
            eprintln!(
                "ξ_d {xi_d:?}, c_d {cd:?}, ξ_j {xi_j}: caps s {k:.6} (without {k0:.6}), \
                 damping {c:.6} (without {c0:.6})"
            );
            assert!(
                (k / k0 - 1.0).abs() < 1e-6 && (c / c0 - 1.0).abs() < 1e-6,
                "ξ_d {xi_d:?}, c_d {cd:?}, ξ_j {xi_j}: {k}, {c} against {k0}, {c0}"
            );
        }
    }
}
