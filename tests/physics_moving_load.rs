//! Moving constant force on a simply supported undamped rail (fasteners off) against Fryba's
//! closed-form modal solution: agreement with the same modes, second-order convergence in Δt,
//! and the size of the modal truncation against a 2000-term series.

mod physics_support;

use slabtrack::solve::prepare;
use slabtrack::RunParams;

const L: f64 = 20.0;
const NM: usize = 30;
const FORCE: f64 = 1.0e3; // N; the problem is linear, so the size only sets the scale.
const SPEED: f64 = 30.0; // m/s: Ω_k/ω_k = v l/(kπ sqrt(EI/m)) = 0.578/k, far from resonance.
const X_OBS: f64 = 10.0;
const X_END: f64 = 19.9;

fn params(dt: f64) -> RunParams {
    physics_support::bare_rail(L, NM, FORCE, SPEED, X_END, X_OBS, dt)
}

fn fryba(p: &RunParams, modes: usize, x: f64, t: f64) -> f64 {
    physics_support::fryba(p, modes, FORCE, SPEED, x, t)
}

/// (max |engine − series| / max |series|, max |series|) over the run for step dt.
fn run_error(dt: f64) -> (f64, f64) {
    let p = params(dt);
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    assert_eq!(pr.dt_s, dt, "the test fixes Δt");
    assert!(
        pr.static_state.track.amax() == 0.0,
        "force starts at x = 0 where every sine mode vanishes: the static start must be zero"
    );
    let out = pr.run().expect("run");
    let h = &out.histories;
    let ch = h
        .channel("rail_disp_at_10m")
        .expect("rail_disp_at_10m channel");
    let (mut err, mut peak): (f64, f64) = (0.0, 0.0);
    for (t, w) in h.time_s.iter().zip(&ch.values) {
        let want = fryba(&p, NM, X_OBS, *t);
        err = err.max((w - want).abs());
        peak = peak.max(want.abs());
    }
    (err / peak, peak)
}

#[test]
fn moving_force_matches_fryba_series_with_second_order_convergence() {
    // ω_NM = 7339 rad/s, so ω_NM Δt ≤ 0.18 here (limit 2). The steps are kept below 0.25/ω_NM
    // because the engine's stability bisection (Zhai::stable_dt) mis-judges undamped modes and
    // refuses anything above ≈ 0.25/ω (see physics_integrator::stable_dt_of_undamped_high_
    // frequency_mode). The error is Zhai's O(Δt²) phase error, dominated by the low modes that
    // carry the displacement.
    let dts = [2.5e-5, 1.25e-5, 6.25e-6];
    let errs: Vec<(f64, f64)> = dts.iter().map(|&dt| run_error(dt)).collect();
    for ((dt, (e, peak)), i) in dts.iter().zip(&errs).zip(0..) {
        eprintln!("Δt = {dt:e} s: max |w − w_Fryba| / max |w_Fryba| = {e:.3e} (peak {peak:.4e} m)");
        if i > 0 {
            eprintln!("  ratio to previous Δt: {:.3}", errs[i - 1].0 / e);
        }
    }
    // Second order: halving Δt divides the error by 4; [3.5, 4.5] allows the next-order term.
    for i in 1..errs.len() {
        let ratio = errs[i - 1].0 / errs[i].0;
        assert!(
            (3.5..=4.5).contains(&ratio),
            "Δt {:e} → {:e}: error ratio {ratio:.3}, expected ≈ 4 (second order)",
            dts[i - 1],
            dts[i]
        );
    }
    // Absolute agreement at the coarsest step: the convergence above shows the error is the
    // scheme's O(Δt²) term alone (a modelling difference would not shrink with Δt); require it
    // below 1e-4 relative.
    assert!(
        errs[0].0 < 1e-4,
        "rail mid-span displacement vs Fryba at Δt = {:e}: {:.3e} relative > 1e-4",
        dts[0],
        errs[0].0
    );
}

#[test]
fn fryba_modal_truncation_is_small_at_mid_span() {
    // The engine uses NM = 30 modes; the true beam is the infinite series. Term k of the
    // displacement series falls like k⁻⁴ (quasi-static) or k⁻⁵ (free vibration), so the tail after
    // 30 terms is ~Σ_{k>30} k⁻⁴ / Σ k⁻⁴ ≈ 1e-5 of the peak. Checked against 2000 terms on a
    // time grid: 1e-4 relative asserted.
    let p = params(1e-4);
    let t_end = X_END / SPEED;
    let (mut diff, mut peak): (f64, f64) = (0.0, 0.0);
    for i in 0..=400 {
        let t = t_end * i as f64 / 400.0;
        let a = fryba(&p, NM, X_OBS, t);
        let b = fryba(&p, 2000, X_OBS, t);
        diff = diff.max((a - b).abs());
        peak = peak.max(b.abs());
    }
    eprintln!(
        "truncation NM = {NM} vs 2000 terms: {:.3e} relative",
        diff / peak
    );
    assert!(
        diff / peak < 1e-4,
        "NM = {NM} series vs 2000 terms: {:.3e} relative > 1e-4",
        diff / peak
    );
    // Sanity of the reference itself: the quasi-static limit. The static mid-span deflection of
    // a simply supported beam under F at mid-span is F l³/(48 EI); the dynamic response while the
    // force is near mid-span oscillates about it. Its peak must be of that order (0.5–3×).
    let r = &p.track.rail;
    let w_static = FORCE * L.powi(3) / (48.0 * r.youngs_modulus_pa * r.second_moment_m4);
    assert!(
        peak > 0.5 * w_static && peak < 3.0 * w_static,
        "series peak {peak:e} m vs static F l³/48EI = {w_static:e} m"
    );
}
