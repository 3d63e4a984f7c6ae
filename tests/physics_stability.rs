//! Stability analysis (docs/model.md §9): Lanczos ω_max against dense eigenvalues (track alone and
//! the coupled vehicle–track system rebuilt here by hand), refusal of a Δt above the limit with the
//! largest stable Δt in the message, and `dt_s: "auto"`.

mod physics_support;

use nalgebra::{DMatrix, DVector, SymmetricEigen};
use slabtrack::budget::Budget;
use slabtrack::model::track::{ModeCounts, TrackModel};
use slabtrack::params::{Auto, Integrator, IrregularitySource, Track};
use slabtrack::solve::integrator::Zhai;
use slabtrack::solve::stability::{omega_max_dense, stability_limit};
use slabtrack::solve::system::CONTACT_LOAD_MARGIN;
use slabtrack::solve::{prepare, prepare_reusing, RunOutput};
use slabtrack::{Error, RunParams};

#[test]
fn lanczos_omega_max_equals_dense_on_track() {
    // Lanczos stops when the top Ritz value's residual is ≤ 1e-8 λ_max, and a Ritz value's
    // error is at most the residual (Kaniel–Paige/Bauer–Fike for symmetric matrices), so ω_max
    // agrees to ~5e-9 relative; 1e-8 asserted as required.
    let t = Track {
        length_m: 19.35,
        ..Track::default()
    };
    for counts in [
        ModeCounts {
            rail: 40,
            slab: 6,
            support: 30,
        },
        ModeCounts {
            rail: 120,
            slab: 10,
            support: 60,
        },
    ] {
        let tm = TrackModel::assemble(&t, counts, 0.05).expect("assemble");
        let op = &tm;
        let lanczos = stability_limit(op, &Zhai::default()).omega_max;
        let dense = omega_max_dense(op);
        // Third opinion: nalgebra's symmetric eigensolver on M^{-1/2} K M^{-1/2} built here.
        let n = tm.dof();
        let a = DMatrix::from_fn(n, n, |i, j| {
            tm.stiffness[(i, j)] / (tm.mass[i] * tm.mass[j]).sqrt()
        });
        let own = SymmetricEigen::new(a).eigenvalues.max().sqrt();
        eprintln!("{counts:?}: Lanczos {lanczos:.6} rad/s, dense {dense:.6}, own {own:.6}");
        assert!(
            ((lanczos - dense) / dense).abs() < 1e-8,
            "Lanczos ω_max {lanczos} vs dense {dense}"
        );
        assert!(
            ((own - dense) / dense).abs() < 1e-12,
            "dense {dense} vs own {own}"
        );
    }
}

/// The smallest coupled run with the paper's scheme and step pinned (Zhai's method, 1e-4 s):
/// these are its limits.
fn small_params() -> RunParams {
    physics_support::SMALL_COUPLED.params(Auto::Value(1e-4))
}

#[test]
fn coupled_omega_max_equals_hand_built_dense_system() {
    // Rebuild the linearised vehicle–track system from its physics: the vehicle (M_v, K_v), the
    // whole track = two identical half tracks (2 M_t, 2 K_t), and at each wheelset two Hertz
    // springs of tangent stiffness k_H = dP/dδ = 1.5 P^{1/3}/G between the wheelset and the rail
    // under it, taken at P = CONTACT_LOAD_MARGIN (2) × the static load (the limit leaves room for
    // the contact's stiffening under dynamic load). Dense eigenvalues of M^{-1/2} K M^{-1/2}; the
    // engine's Lanczos must agree to 1e-8.
    let mut p = small_params();
    p.run.dt_s = Auto::Auto;
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    let veh = pr.vehicle.as_ref().unwrap();
    let tm = &pr.track;
    let (nv, nt) = (veh.dof(), tm.dof());
    let n = nv + nt;
    let mut m = DVector::zeros(n);
    let mut k = DMatrix::zeros(n, n);
    for i in 0..nv {
        m[i] = veh.mass[i];
        for j in 0..nv {
            k[(i, j)] = veh.stiffness[(i, j)];
        }
    }
    for i in 0..nt {
        m[nv + i] = 2.0 * tm.mass[i];
        for j in 0..nt {
            k[(nv + i, nv + j)] = 2.0 * tm.stiffness[(i, j)];
        }
    }
    let g = pr.hertz.g;
    for (w, pj) in veh.wheels.iter().zip(&pr.static_state.contact_forces) {
        let x = pr.spec.front_start_m() - w.offset_m;
        let kh = 1.5 * (CONTACT_LOAD_MARGIN * pj).powf(1.0 / 3.0) / g;
        let mut b = DVector::zeros(n);
        b[w.dof] = 1.0;
        for (i, y) in tm.rail.eval(x).iter().enumerate() {
            b[nv + i] = -y;
        }
        k += (&b * b.transpose()) * (2.0 * kh);
    }
    let a = DMatrix::from_fn(n, n, |i, j| k[(i, j)] / (m[i] * m[j]).sqrt());
    let dense = SymmetricEigen::new(a).eigenvalues.max().sqrt();
    let engine = pr.stability.omega_max;
    eprintln!("coupled ω_max: engine {engine:.6} rad/s, hand-built dense {dense:.6}");
    assert!(
        ((engine - dense) / dense).abs() < 1e-8,
        "engine ω_max {engine} vs hand-built dense {dense}"
    );
    // The limit can never exceed the undamped ωΔt = 2 bound of the top mode (damping only lowers
    // it): dt_max ω_max ≤ 2 (1 + 1e-9).
    let wdt = pr.stability.dt_max_s * engine;
    assert!(wdt <= 2.0 * (1.0 + 1e-9), "dt_max·ω_max = {wdt} > 2");
}

#[test]
fn dt_above_limit_is_refused_naming_the_largest_stable_dt() {
    let mut p = small_params();
    p.run.dt_s = Auto::Auto;
    let limit = prepare(&p.resolve().unwrap())
        .expect("prepare")
        .stability
        .dt_max_s;
    p.run.dt_s = Auto::Value(1.5 * limit);
    match prepare(&p.resolve().unwrap()) {
        Err(e @ Error::UnstableTimeStep { .. }) => {
            let Error::UnstableTimeStep { dt_s, dt_max_s, .. } = &e else {
                unreachable!()
            };
            // Same assembly and a seeded Lanczos start: the reported limit is the same number.
            assert_eq!(*dt_max_s, limit, "reported limit");
            assert_eq!(*dt_s, 1.5 * limit, "reported request");
            let msg = e.to_string();
            let want = format!("{limit:e}");
            assert!(
                msg.contains("run.dt_s") && msg.contains(&want) && msg.contains("auto"),
                "message must name run.dt_s, the largest stable step {want} and \"auto\": {msg}"
            );
        }
        Err(e) => panic!("expected UnstableTimeStep, got {e}"),
        Ok(_) => panic!("Δt = 1.5 × limit ({:e} s) was accepted", 1.5 * limit),
    }
    // Just below the limit it is accepted.
    p.run.dt_s = Auto::Value(0.999 * limit);
    assert!(
        prepare(&p.resolve().unwrap()).is_ok(),
        "Δt just below the limit must be accepted"
    );
}

#[test]
fn auto_dt_is_safety_times_limit_and_runs() {
    // Fixed mortar unit: the assembly does not depend on Δt, so dt = dt_safety × limit exactly
    // (1e-15 relative: one multiplication).
    let mut p = small_params();
    p.run.dt_s = Auto::Auto;
    p.run.dt_safety = 0.7;
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    let want = 0.7 * pr.stability.dt_max_s;
    assert!(
        ((pr.dt_s - want) / want).abs() < 1e-15,
        "auto dt {:e} vs 0.7 × limit {want:e}",
        pr.dt_s
    );
    let out = pr.run().expect("auto-dt run");
    assert_eq!(out.info.dt_s, pr.dt_s);
    assert!(out.metrics["contact_force_peak"].is_finite());
    // Paper's Δl = v Δt: the limit depends weakly on Δl, so the fixed point is within 1e-3 of
    // safety × limit, and never above the limit.
    p.track.mortar.model = slabtrack::params::MortarModel::Discrete;
    p.track.mortar.unit_length_m = Auto::Auto;
    let pr = prepare(&p.resolve().unwrap()).expect("prepare (auto Δl)");
    let want = 0.7 * pr.stability.dt_max_s;
    assert!(pr.dt_s <= pr.stability.dt_max_s, "auto dt above the limit");
    assert!(
        ((pr.dt_s - want) / want).abs() < 1e-3,
        "auto dt {:e} vs 0.7 × limit {want:e} (auto Δl)",
        pr.dt_s
    );
    let dl = pr.unit_length_m.expect("discrete Δl");
    assert!(
        ((dl - pr.spec.speed_m_s() * pr.dt_s) / dl).abs() < 1e-3,
        "Δl {dl} vs v Δt {}",
        pr.spec.speed_m_s() * pr.dt_s
    );
}

#[test]
fn undamped_track_limit_is_two_over_omega_max() {
    // Rail alone (fasteners at zero stiffness and damping, rigid base, moving force): no damping
    // anywhere on the rail, so the limit is the undamped ωΔt = 2 of its top mode, 2/ω_max
    // (1e-8 relative: bisection accuracy). ω_30 = (30π/20)² sqrt(EI/m) = 7339 rad/s.
    let mut p = RunParams {
        load: slabtrack::params::Load::MovingForce { force_n: 1e3 },
        ..Default::default()
    };
    p.track.length_m = 20.0;
    p.track.fastener.stiffness_n_per_m = 0.0;
    p.track.fastener.damping_n_s_per_m = 0.0;
    p.track.mortar.model = slabtrack::params::MortarModel::Traditional;
    p.track.mortar.damping_n_s_per_m2 = 0.0;
    p.irregularity.source = IrregularitySource::None;
    p.run.modes.rail = Auto::Value(30);
    p.run.modes.slab = Auto::Value(2);
    p.run.speed_kmh = 108.0;
    p.run.integrator = Integrator::Zhai; // Zhai's limit 2/ω_max is what is checked
    p.run.dt_s = Auto::Auto;
    p.run.start_rear_wheel_m = 0.0;
    p.run.end_front_wheel_m = 19.9;
    p.run.window_front_wheel_m = [0.0, 19.9];
    p.run.observe_at_m = Some(vec![10.0]);
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    let wdt = pr.stability.dt_max_s * pr.stability.omega_max;
    assert!(
        (wdt - 2.0).abs() < 1e-8,
        "dt_max = {:e} s, ω_max = {} rad/s: dt_max·ω_max = {wdt}, expected 2",
        pr.stability.dt_max_s,
        pr.stability.omega_max
    );
    p.run.dt_s = Auto::Value(1e-4);
    assert!(
        prepare(&p.resolve().unwrap()).is_ok(),
        "Δt = 1e-4 s (ω_max Δt = 0.73) must be accepted"
    );
}

/// Every metric and history sample of two runs, bit for bit.
fn assert_same_bits(a: &RunOutput, b: &RunOutput, what: &str) {
    assert_eq!(a.metrics.len(), b.metrics.len(), "{what}: metric count");
    assert_eq!(
        a.histories.channels.len(),
        b.histories.channels.len(),
        "{what}"
    );
    assert_eq!(a.histories.time_s, b.histories.time_s, "{what}: time");
    for ((ka, va), (kb, vb)) in a.metrics.iter().zip(&b.metrics) {
        assert_eq!(ka, kb, "{what}");
        assert_eq!(va.to_bits(), vb.to_bits(), "{what}: {ka} {va} vs {vb}");
    }
    for (ca, cb) in a.histories.channels.iter().zip(&b.histories.channels) {
        assert!(
            ca.values
                .iter()
                .zip(&cb.values)
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "{what}: channel {}",
            ca.name
        );
    }
}

/// A preparation reused for another irregularity (seed or spectrum) gives the same bits as a
/// fresh one: nothing it keeps depends on the irregularity. The reuse is real (the same
/// assembled matrices), and a change of anything else (here the speed, which sets the step
/// count and the wheels' course) prepares afresh.
#[test]
fn reused_preparation_equals_fresh_one() {
    let mut p1 = small_params();
    p1.run.dt_s = Auto::Auto;
    p1.irregularity.source = IrregularitySource::GermanLow;
    p1.irregularity.seed = 1;
    let mut p2 = p1.clone();
    p2.irregularity.seed = 2;
    let mut p3 = p1.clone();
    p3.irregularity.source = IrregularitySource::GermanHigh;
    p3.irregularity.seed = 7;
    let mut p4 = p3.clone();
    p4.run.speed_kmh = 250.0;

    let mut slot = None;
    let first = prepare_reusing(&mut slot, &p1.resolve().unwrap(), &Budget::HARD).expect("prepare");
    let matrices = first.track.stiffness.as_ptr();
    assert_same_bits(
        &first.run().unwrap(),
        &prepare(&p1.resolve().unwrap()).unwrap().run().unwrap(),
        "seed 1",
    );
    for (p, what) in [(&p2, "seed 2"), (&p3, "german_high")] {
        let reused =
            prepare_reusing(&mut slot, &p.resolve().unwrap(), &Budget::HARD).expect("reuse");
        assert_eq!(reused.track.stiffness.as_ptr(), matrices, "{what}: reused");
        assert_eq!(reused.spec.params(), p);
        let fresh = prepare(&p.resolve().unwrap()).unwrap();
        assert_same_bits(&reused.run().unwrap(), &fresh.run().unwrap(), what);
    }
    let other = prepare_reusing(&mut slot, &p4.resolve().unwrap(), &Budget::HARD).expect("prepare");
    let fresh = prepare(&p4.resolve().unwrap()).unwrap();
    assert_eq!(other.n_steps, fresh.n_steps);
    assert_ne!(
        other.n_steps,
        prepare(&p3.resolve().unwrap()).unwrap().n_steps,
        "the speed sets the steps"
    );
    assert_same_bits(&other.run().unwrap(), &fresh.run().unwrap(), "250 km/h");
}

#[test]
fn run_just_below_the_reported_limit_stays_bounded() {
    // A run at 0.999× the reported limit must not diverge. On this small system (NM 20, so
    // the rail's own top mode is low) the limit used to be 2.79e-4 s, set by the top twelve
    // frequencies alone, and the run diverged at t = 0.009 s — during the fade-in, so not
    // through the load: the limiting motion is the rail's, localised at a fastener and
    // heavily damped by it, whose frequency is not among the highest. The limit now also
    // checks the top Ritz pairs of the damping (1.83e-4 s here), and takes the Hertz contact
    // at twice the static load (the contact stiffens with the dynamic load). A rough profile
    // (German high) at 300 km/h loads the contact dynamically as well.
    let mut p = small_params();
    p.run.modes.rail = Auto::Value(20);
    p.irregularity.source = IrregularitySource::GermanHigh;
    p.run.dt_s = Auto::Auto;
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    let limit = pr.stability.dt_max_s;
    eprintln!(
        "ω_max = {:.0} rad/s, limit {limit:e} s",
        pr.stability.omega_max
    );
    p.run.dt_s = Auto::Value(0.999 * limit);
    let out = prepare(&p.resolve().unwrap())
        .expect("0.999 × limit accepted")
        .run();
    match out {
        Ok(o) => eprintln!(
            "dynamic factor {:.3}, wheelset acc peak {:.2} m/s²",
            o.metrics["contact_force_dynamic_factor"], o.metrics["wheelset_acc_peak"]
        ),
        Err(e) => panic!("run at 0.999 × the limit failed: {e}"),
    }
}
