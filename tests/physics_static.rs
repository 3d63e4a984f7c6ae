//! Static start (docs/model.md §9, docs/validation.md §4): vehicle force balance, equal wheel loads
//! of the statically determinate car, force and moment balance of every free–free slab, and the
//! static rail deflection against an exact discretely supported beam and the beam on elastic
//! foundation.

use nalgebra::{DMatrix, DVector};
use slabtrack::model::track::{Layer, Matrices, TrackModel};
use slabtrack::params::{Auto, Base, Defect, IrregularitySource, MortarModel};
use slabtrack::solve::{prepare, Prepared};
use slabtrack::RunParams;

/// A 40 m track with the car between 10 m (trailing wheelset) and 30 m (leading), no
/// irregularity, NM = 200 (≥ 3 l/d = 185, so modal truncation of the static deflection is small),
/// and Δt "auto" (only the static state is used here).
fn params(base: Base, model: MortarModel) -> RunParams {
    let mut p = RunParams::default();
    p.track.length_m = 40.0;
    p.track.support.base = base;
    p.track.mortar.model = model;
    if model == MortarModel::Discrete {
        p.track.mortar.unit_length_m = Auto::Value(0.05);
    }
    p.irregularity.source = IrregularitySource::None;
    p.run.modes.rail = Auto::Value(200);
    p.run.modes.slab = Auto::Value(10);
    p.run.modes.support = Auto::Value(120);
    p.run.dt_s = Auto::Auto;
    p.run.start_rear_wheel_m = 10.0;
    p.run.end_front_wheel_m = 35.0;
    p.run.window_front_wheel_m = [30.0, 35.0];
    p
}

/// Slab displacement of slab `s` at x (m) from track coordinates `u`.
fn slab_disp(tm: &TrackModel, s: usize, x: f64, u: &[f64]) -> f64 {
    let sl = &tm.slabs[s];
    (0..sl.modes.count())
        .map(|j| sl.modes.shape(j, x - sl.start_m) * u[sl.dof0 + j])
        .sum()
}

fn support_disp(tm: &TrackModel, x: f64, u: &[f64]) -> f64 {
    tm.probe(Layer::Support, x).read(u)
}

fn wheel_positions(pr: &Prepared) -> Vec<f64> {
    pr.spec
        .wheel_offsets_m()
        .iter()
        .map(|a| pr.spec.front_start_m() - a)
        .collect()
}

#[test]
fn vehicle_force_balance_and_equal_wheel_loads() {
    for (base, model) in [
        (Base::SupportLayer, MortarModel::Discrete),
        (Base::Rigid, MortarModel::Traditional),
    ] {
        let pr = prepare(&params(base, model).resolve().unwrap()).expect("prepare");
        let v = &pr.spec.params().vehicle;
        let g = pr.spec.params().run.gravity_m_s2;
        let weight = (v.car_body_mass_kg + 2.0 * v.bogie_mass_kg + 4.0 * v.wheelset_mass_kg) * g;
        let p = &pr.static_state.contact_forces;
        // Each wheelset stands on two rails: Σ 2 P_j = total weight. Newton stops at |ΔP| ≤
        // 1e-13 P0; 1e-9 relative leaves room for the linear solves.
        let total: f64 = p.iter().map(|x| 2.0 * x).sum();
        assert!(
            ((total - weight) / weight).abs() < 1e-9,
            "{model}: Σ 2P_j = {total} N, weight {weight} N"
        );
        // The car on two bogies on two wheelsets each is statically determinate with symmetric
        // lever arms, so every wheel carries P0 = W/8 whatever the track stiffness (hand
        // derivation: 2P = M_w g + (M_t g + M_c g/2)/2). Tolerance 1e-9 relative as above.
        let p0 = weight / 8.0;
        for (j, pj) in p.iter().enumerate() {
            assert!(
                ((pj - p0) / p0).abs() < 1e-9,
                "{model}: P_{} = {pj} N, expected P0 = {p0} N",
                j + 1
            );
        }
        // Static vehicle equations: K z + 2 P e_w = g (residual relative to the weight).
        let veh = pr.vehicle.as_ref().unwrap();
        let mut r = &veh.stiffness * &pr.static_state.vehicle - &veh.gravity;
        for (w, pj) in veh.wheels.iter().zip(p) {
            r[w.dof] += 2.0 * pj;
        }
        let rmax = r.amax();
        assert!(
            rmax < 1e-9 * weight,
            "{model}: vehicle static residual {rmax:e} N (weight {weight} N)"
        );
    }
}

#[test]
fn every_slab_is_in_force_and_moment_balance() {
    // A free–free slab at rest: its bounce equation (X_1 = 1) says Σ fastener forces on it =
    // Σ mortar forces under it, its pitch equation (X_2) the same for moments — exact for the
    // discretised system, because the rigid modes carry no elastic stiffness. Tolerance 1e-9
    // relative to the most loaded slab: the linear solve's backward error is ~1e-15 · ‖K‖‖u‖.
    let cases: Vec<(String, RunParams)> = {
        let mut out = Vec::new();
        for model in [MortarModel::Discrete, MortarModel::Continuous] {
            out.push((model.to_string(), params(Base::SupportLayer, model)));
            let mut p = params(Base::SupportLayer, model);
            // A defect spanning the joint at 12.9 m under the leading bogie's slab neighbours,
            // partly deteriorated so stiffness and damping factors differ.
            p.track.defects = vec![Defect {
                start_m: 11.7,
                length_m: 1.95,
                stiffness_factor: 0.2,
                damping_factor: 0.5,
            }];
            out.push((format!("{model}+defect"), p));
        }
        out
    };
    for (name, p) in cases {
        let pr = prepare(&p.resolve().unwrap()).expect("prepare");
        let tm = &pr.track;
        let u = pr.static_state.track.as_slice();
        let (kf, _) = tm.fastener_kc;
        let n = tm.slabs.len();
        let (mut f_up, mut f_dn) = (vec![0.0; n], vec![0.0; n]);
        let (mut m_up, mut m_dn) = (vec![0.0; n], vec![0.0; n]);
        for f in &tm.fasteners {
            let zr = tm.probe(Layer::Rail, f.x_m).read(u);
            let zs = slab_disp(tm, f.slab, f.x_m, u);
            let force = kf * (zr - zs);
            let sl = &tm.slabs[f.slab];
            f_up[f.slab] += force;
            m_up[f.slab] += force * sl.modes.shape(1, f.x_m - sl.start_m);
        }
        for (s, pts) in tm.mortar_points.iter().enumerate() {
            let sl = &tm.slabs[s];
            for pt in pts {
                let force = pt.stiffness_n_per_m
                    * (slab_disp(tm, s, pt.x_m, u) - support_disp(tm, pt.x_m, u));
                f_dn[s] += force;
                m_dn[s] += force * sl.modes.shape(1, pt.x_m - sl.start_m);
            }
        }
        let scale = f_up.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        assert!(scale > 1e4, "{name}: slabs carry load ({scale} N)");
        for s in 0..n {
            assert!(
                (f_up[s] - f_dn[s]).abs() < 1e-9 * scale,
                "{name}: slab {s}: fasteners push {} N, mortar carries {} N",
                f_up[s],
                f_dn[s]
            );
            assert!(
                (m_up[s] - m_dn[s]).abs() < 1e-9 * scale,
                "{name}: slab {s}: fastener moment {} N, mortar moment {} N (×X_2)",
                m_up[s],
                m_dn[s]
            );
        }
        // The rail's total fastener force ≈ Σ P_j: not exact (the simply supported sine basis
        // has end reactions and is truncated), but the wheels are ≥ 10 m = 13/β from the ends,
        // so the end reactions are ~e^{−13}; the truncated Galerkin balance is within 1e-3.
        let total_p: f64 = pr.static_state.contact_forces.iter().sum();
        let total_f: f64 = f_up.iter().sum();
        assert!(
            ((total_f - total_p) / total_p).abs() < 1e-3,
            "{name}: Σ fastener forces {total_f} N vs Σ P_j {total_p} N"
        );
    }
}

/// Static deflection at x of a simply supported Euler beam (length l, EI) under a unit load at a.
fn ss_green(x: f64, a: f64, l: f64, ei: f64) -> f64 {
    let (x, a) = if x <= a { (x, a) } else { (l - x, l - a) };
    let b = l - a;
    b * x * (l * l - b * b - x * x) / (6.0 * ei * l)
}

/// Worst relative deviation of the engine's static rail deflection under the wheels from (exact
/// discrete-support beam, BOEF + slab), and of the exact discrete beam from BOEF + slab.
fn rail_deflection_deviations(nm: usize) -> (f64, f64, f64) {
    let mut par = params(Base::Rigid, MortarModel::Discrete);
    par.run.modes.rail = Auto::Value(nm);
    let pr = prepare(&par.resolve().unwrap()).expect("prepare");
    let tm = &pr.track;
    let u = pr.static_state.track.as_slice();
    let p = &pr.static_state.contact_forces;
    let xw = wheel_positions(&pr);
    let r = &pr.spec.params().track.rail;
    let ei = r.youngs_modulus_pa * r.second_moment_m4;
    let l = tm.length_m;
    let (kf, _) = tm.fastener_kc;
    let d = pr.spec.params().track.fastener.spacing_m;

    // (a) Exact reference for the rail alone: a simply supported Euler beam (closed-form Green's
    // function, no modal truncation) on point springs k_f at the fasteners, whose lower ends
    // move with the model's static slab deflection s_i. Fastener forces F solve
    //   F_i/k_f + Σ_i' G(x_i, x_i') F_i' = Σ_j G(x_i, x_wj) P_j − s_i.
    let xs: Vec<f64> = tm.fasteners.iter().map(|f| f.x_m).collect();
    let s: Vec<f64> = tm
        .fasteners
        .iter()
        .map(|f| slab_disp(tm, f.slab, f.x_m, u))
        .collect();
    let nf = xs.len();
    let a = DMatrix::from_fn(nf, nf, |i, j| {
        ss_green(xs[i], xs[j], l, ei) + if i == j { 1.0 / kf } else { 0.0 }
    });
    let rhs = DVector::from_fn(nf, |i, _| {
        xw.iter()
            .zip(p)
            .map(|(x, pj)| ss_green(xs[i], *x, l, ei) * pj)
            .sum::<f64>()
            - s[i]
    });
    let f = a.lu().solve(&rhs).expect("solve");
    // (b) Beam on elastic foundation k = k_f/d, β = (k/(4EI))^¼, superposed over the four wheels,
    // plus the model's slab settlement under the wheel.
    let k = kf / d;
    let beta = (k / (4.0 * ei)).powf(0.25);
    let boef = |x: f64| {
        xw.iter()
            .zip(p)
            .map(|(xj, pj)| {
                let bx = beta * (x - xj).abs();
                pj * beta / (2.0 * k) * (-bx).exp() * (bx.cos() + bx.sin())
            })
            .sum::<f64>()
    };
    let mut worst_exact: f64 = 0.0;
    let mut worst_boef: f64 = 0.0;
    let mut worst_ref_boef: f64 = 0.0;
    for (j, &x) in xw.iter().enumerate() {
        let engine = tm.probe(Layer::Rail, x).read(u);
        let exact = xw
            .iter()
            .zip(p)
            .map(|(xk, pk)| ss_green(x, *xk, l, ei) * pk)
            .sum::<f64>()
            - xs.iter()
                .zip(f.iter())
                .map(|(xi, fi)| ss_green(x, *xi, l, ei) * fi)
                .sum::<f64>();
        let slab = tm.probe(Layer::Slab, x).read(u);
        let bo = boef(x) + slab;
        let e1 = (engine - exact) / exact;
        let e2 = (engine - bo) / bo;
        let e3 = (exact - bo) / bo;
        eprintln!(
            "NM {nm}, wheel {}: x = {x:.3} m, engine {:.5} mm, exact discrete beam {:.5} mm, BOEF+slab \
             {:.5} mm (slab {:.5} mm); engine/exact − 1 = {e1:.2e}, engine/BOEF − 1 = {e2:.2e}, \
             exact/BOEF − 1 = {e3:.2e}",
            j + 1,
            engine * 1e3,
            exact * 1e3,
            bo * 1e3,
            slab * 1e3
        );
        worst_exact = worst_exact.max(e1.abs());
        worst_boef = worst_boef.max(e2.abs());
        worst_ref_boef = worst_ref_boef.max(e3.abs());
    }
    (worst_exact, worst_boef, worst_ref_boef)
}

#[test]
fn static_rail_deflection_matches_exact_discrete_beam_and_boef() {
    let (worst_exact, worst_boef, worst_ref_boef) = rail_deflection_deviations(200);
    let (worst_exact_2, _, _) = rail_deflection_deviations(400);
    // Engine vs exact discrete beam: only modal truncation separates them. The tail of the point-
    // load series beyond NM is ≈ P l³/(3 EI π⁴ NM³) ≈ 5.5e-4 of the deflection at NM = 200 on
    // 40 m (the fastener reactions are truncated alike), so 2e-3 relative; and it must fall like
    // NM⁻³ (×8 per doubling; ≥ ×5 asserted, leaving room for the oscillating sin² terms).
    assert!(
        worst_exact < 2e-3,
        "engine vs exact discrete-support beam at NM = 200: worst {worst_exact:e} > 2e-3"
    );
    assert!(
        worst_exact / worst_exact_2 > 5.0,
        "truncation error must fall ~8× from NM 200 to 400: {worst_exact:e} → {worst_exact_2:e}"
    );
    // BOEF vs the discrete reality: the continuous foundation smears k_f over d = 0.65 m while
    // β d ≈ 0.89 is not small, and the slab settlement is not uniform under the rail's bending
    // length. The exact discrete beam itself differs from BOEF by `worst_ref_boef`; the engine must
    // agree with BOEF to within that plus the truncation allowance, and both are "a few per cent"
    // (docs/validation.md §4) — 5 % is asserted.
    assert!(
        worst_boef <= worst_ref_boef + 2e-3 && worst_boef < 0.05,
        "engine vs BOEF: worst {worst_boef:e} (exact discrete beam vs BOEF {worst_ref_boef:e})"
    );
}

/// The static start by conjugate gradients (what tracks above `ITERATIVE_DOF` coordinates use)
/// against the dense Cholesky solve, on a 120 m track at the default mode densities (1 027
/// coordinates, the car in the middle) with a voided and a weakened mortar defect under it.
/// On the dense K's products the solver alone agrees with the factorisation to 1e-10 of the
/// largest displacement (it stops at a residual of 1e-12 of the load; the rest is the
/// condition of K scaled by its block diagonal). On the structured operator (what the runs
/// integrate with) to the same 1e-10, and the contact forces to 1e-10: the operator equals
/// K's products to ~1e-14 and is linear to rounding (measured 1.7e-14 of the displacement and
/// 1.5e-16 of the forces; before a sine-grid series of zeros was taken back exactly, its
/// crosstalk left this solve 9e-6 off, see `numerics::sine_grid`).
///
/// Then the static balance of the iterative solution, from the vehicle's weight down to the
/// mortar: the contact forces carry the car's weight (two rails), the mortar under every slab
/// carries the fastener forces on it (the slab's rigid heave mode is in its basis, so its
/// equation is that balance),
/// and the fasteners carry the wheel loads to 1e-3 (as for the dense solve in
/// `every_slab_is_in_force_and_moment_balance`: the rail's sine basis is truncated and has
/// end reactions, the wheels being ≥ 48 m from the ends).
#[test]
fn iterative_static_start_matches_the_dense_solve_and_balances_the_load() {
    use slabtrack::params::TrackOperator;
    use slabtrack::solve::equilibrium::{static_equilibrium, static_equilibrium_for, StaticSolve};
    use slabtrack::solve::track_operator::TrackForces;
    let mut p = RunParams::default();
    p.track.length_m = 120.0;
    p.track.defects = vec![
        Defect {
            start_m: 52.0,
            length_m: 1.95,
            stiffness_factor: 0.0,
            damping_factor: 0.0,
        },
        Defect {
            start_m: 62.0,
            length_m: 3.0,
            stiffness_factor: 0.4,
            damping_factor: 0.4,
        },
    ];
    p.irregularity.source = IrregularitySource::None;
    p.run.modes = slabtrack::params::Modes::resolving(&p.track);
    p.run.start_rear_wheel_m = 48.0;
    p.run.end_front_wheel_m = 80.0;
    p.run.window_front_wheel_m = [75.0, 80.0];
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    // The prepared track is above the dense size and has no K: the same track with it.
    let unit = pr.unit_length_m.unwrap_or(pr.spec.speed_m_s() * pr.dt_s);
    let dense_track =
        TrackModel::assemble_as(&p.track, pr.spec.modes(), unit, Matrices::Dense).unwrap();
    let tm = &dense_track;
    assert!(tm.dof() > 1000, "{} coordinates", tm.dof());
    let x = wheel_positions(&pr);
    let v = pr.vehicle.as_ref();
    let dense = static_equilibrium(v, &pr.hertz, tm, &x, &[]).unwrap();
    // The solver alone: conjugate gradients on the dense K's products.
    let dense_products = TrackForces::new(TrackOperator::Dense, tm).unwrap();
    let iterative = StaticSolve::Iterative;
    let cgd =
        static_equilibrium_for(v, &pr.hertz, tm, &dense_products, &x, &[], iterative).unwrap();
    let scale = dense.track.amax();
    let diff = (&cgd.track - &dense.track).amax();
    assert!(
        diff <= 1e-10 * scale,
        "CG on dense K: {diff:e} of {scale:e}"
    );
    // On the structured operator, what the runs use.
    let forces = TrackForces::new(TrackOperator::Structured, tm).unwrap();
    let cg = static_equilibrium_for(v, &pr.hertz, tm, &forces, &x, &[], iterative).unwrap();
    for (a, b) in cg.contact_forces.iter().zip(&dense.contact_forces) {
        assert!(
            (a - b).abs() <= 1e-10 * b.abs(),
            "contact force {a} N against {b} N"
        );
    }
    let all = (&cg.track - &dense.track).amax();
    assert!(
        all <= 1e-10 * scale,
        "displacement differs by {all:e} of {scale:e}"
    );
    // Static balance of both iterative solutions to 1e-9 of the most loaded slab (the solve's
    // accuracy).
    for (state, tol) in [(&cgd, 1e-9), (&cg, 1e-9)] {
        static_balance(tm, state, pr.spec.params(), tol);
    }
}

/// The static balance of `state` (see the test above), slabs to `tol` of the most loaded one.
fn static_balance(
    tm: &TrackModel,
    state: &slabtrack::solve::equilibrium::StaticState,
    p: &RunParams,
    tol: f64,
) {
    let cg = state;
    let u = cg.track.as_slice();
    let (kf, _) = tm.fastener_kc;
    let rail = |x: f64| tm.probe(Layer::Rail, x).read(u);
    let mut on_slab = vec![0.0; tm.slabs.len()];
    let mut total = 0.0;
    for f in &tm.fasteners {
        let force = kf * (rail(f.x_m) - slab_disp(tm, f.slab, f.x_m, u));
        on_slab[f.slab] += force;
        total += force;
    }
    let load: f64 = cg.contact_forces.iter().sum();
    let car = &p.vehicle;
    let weight = (car.car_body_mass_kg + 2.0 * car.bogie_mass_kg + 4.0 * car.wheelset_mass_kg)
        * p.run.gravity_m_s2;
    assert!(
        (2.0 * load - weight).abs() <= 1e-9 * weight,
        "wheels carry {load} N per rail of {weight} N"
    );
    assert!(
        (total - load).abs() <= 1e-3 * load,
        "fasteners carry {total} N of {load} N"
    );
    let most = on_slab.iter().fold(0.0f64, |a, f| a.max(f.abs()));
    for (s, points) in tm.mortar_points.iter().enumerate() {
        let mortar: f64 = points
            .iter()
            .map(|q| {
                q.stiffness_n_per_m * (slab_disp(tm, s, q.x_m, u) - support_disp(tm, q.x_m, u))
            })
            .sum();
        assert!(
            (mortar - on_slab[s]).abs() <= tol * most,
            "slab {s}: mortar {mortar} N against fasteners {} N",
            on_slab[s]
        );
    }
}

/// The structured track operator is linear to rounding on vectors with a layer at rest: a
/// single rail mode displaced by 1 m, 1e-12 m and 1e-24 m (the rest of the track at rest, as
/// the conjugate gradients' first direction is), and a single rail mode's velocity alone (as
/// the stability limit's damping products are), give the dense K's and C's forces, scaled, to
/// 1e-12 of their largest value (rounding of the structured sums is ~1e-14). Before a
/// sine-grid series of zeros was taken back by 0, the support at rest read ~1e-16 m of
/// crosstalk whatever the input's size, and the 1e-12 m mode gave slab forces 9 % off.
#[test]
fn the_structured_operator_is_linear_with_a_layer_at_rest() {
    use slabtrack::params::TrackOperator;
    use slabtrack::solve::track_operator::TrackForces;
    let mut p = RunParams::default();
    p.track.length_m = 120.0;
    p.track.defects = vec![Defect {
        start_m: 52.0,
        length_m: 1.95,
        stiffness_factor: 0.3,
        damping_factor: 0.6,
    }];
    let counts = p.resolve().unwrap().modes();
    let t = TrackModel::assemble_as(&p.track, counts, 0.05, Matrices::Dense).unwrap();
    let n = t.dof();
    let forces = TrackForces::new(TrackOperator::Structured, &t).unwrap();
    let mut scratch = forces.scratch();
    let zeros = vec![0.0; n];
    for mode in [0, 2, 101] {
        for size in [1.0, 1e-12, 1e-24] {
            let mut e = vec![0.0; n];
            e[mode] = size;
            for (matrix, velocity) in [(&t.stiffness, false), (&t.damping, true)] {
                let (u, v) = if velocity { (&zeros, &e) } else { (&e, &zeros) };
                let mut out = vec![0.0; n];
                forces.apply(u, v, &mut out, &mut scratch);
                let want = matrix.column(mode) * size;
                let largest = want.amax();
                let worst = out
                    .iter()
                    .zip(want.iter())
                    .fold(0.0f64, |w, (a, b)| w.max((a - b).abs()));
                assert!(
                    worst <= 1e-12 * largest,
                    "rail mode {mode} at {size:e} ({}): {worst:e} of {largest:e}",
                    if velocity { "velocity" } else { "displacement" }
                );
            }
        }
    }
}
