//! CRTS II as built: slab modal damping, connected slabs with joint springs and joint defects,
//! each against an answer this code did not produce (closed forms, an independent beam finite-
//! element model written here), and the three track-force evaluations agreeing with them.

use nalgebra::{DMatrix, DVector};
use slabtrack::model::joint::intact_stiffness;
use slabtrack::model::track::{ModeCounts, TrackModel};
use slabtrack::params::{
    Base, Defect, GapVoid, JointDefect, JointModel, MortarModel, RailBeam, RunParams, Track,
    TrackOperator,
};
use slabtrack::solve::integrator::Zhai;
use slabtrack::solve::track_operator::TrackForces;

/// `slabs` full default slabs on a rigid base with the traditional (uniform, diagonal) mortar
/// of stiffness `k_mortar` (N/m²) and no fasteners, so the slab layer stands on its own.
fn slab_band(slabs: usize, k_mortar: f64) -> Track {
    let mut t = Track {
        length_m: slabs as f64 * 6.45,
        ..Track::default()
    };
    t.fastener.stiffness_n_per_m = 0.0;
    t.fastener.damping_n_s_per_m = 0.0;
    t.mortar.model = MortarModel::Traditional;
    t.mortar.stiffness_n_per_m2 = k_mortar;
    t.mortar.damping_n_s_per_m2 = 0.0;
    t
}

fn counts(slab: usize) -> ModeCounts {
    ModeCounts {
        rail: 8,
        slab,
        support: 8,
    }
}

/// The slab coordinates' block of a track matrix.
fn slab_block(tm: &TrackModel, m: &DMatrix<f64>) -> DMatrix<f64> {
    let (a, n) = (
        tm.slabs[0].dof0,
        tm.slabs.iter().map(|s| s.modes.count()).sum(),
    );
    m.view((a, a), (n, n)).into_owned()
}

/// The slab layer's deflection at `x` under a unit static load at `x0` (m/N), from the slab
/// block of K (the rail is decoupled: no fasteners).
fn slab_static(tm: &TrackModel, x0: f64, xs: &[f64]) -> Vec<f64> {
    let k = slab_block(tm, &tm.stiffness);
    let a = tm.slabs[0].dof0;
    let load = tm.probe(slabtrack::model::track::Layer::Slab, x0);
    let mut f = DVector::zeros(k.nrows());
    for (i, w) in load.weights.iter().enumerate() {
        f[load.offset - a + i] = *w;
    }
    let u = k
        .lu()
        .solve(&f)
        .expect("slab layer on mortar is non-singular");
    let mut full = vec![0.0; tm.dof()];
    full[a..a + u.len()].copy_from_slice(u.as_slice());
    xs.iter()
        .map(|&x| {
            tm.probe(slabtrack::model::track::Layer::Slab, x)
                .read(&full)
        })
        .collect()
}

/// Independent reference: a free–free Euler beam of length `len` (flexural rigidity `ei`) on a
/// Winkler foundation `kw` (N/m²), `ne` cubic Hermite elements with the consistent foundation
/// matrix, and the deflection at the nodes `xs` (which must be nodes) under a unit load at the
/// node `x0`.
fn fe_beam_on_winkler(len: f64, ei: f64, kw: f64, ne: usize, x0: f64, xs: &[f64]) -> Vec<f64> {
    let h = len / ne as f64;
    let n = 2 * (ne + 1);
    let mut k = DMatrix::zeros(n, n);
    let kb = DMatrix::from_row_slice(
        4,
        4,
        &[
            12.0,
            6.0 * h,
            -12.0,
            6.0 * h,
            6.0 * h,
            4.0 * h * h,
            -6.0 * h,
            2.0 * h * h,
            -12.0,
            -6.0 * h,
            12.0,
            -6.0 * h,
            6.0 * h,
            2.0 * h * h,
            -6.0 * h,
            4.0 * h * h,
        ],
    ) * (ei / h.powi(3));
    let kf = DMatrix::from_row_slice(
        4,
        4,
        &[
            156.0,
            22.0 * h,
            54.0,
            -13.0 * h,
            22.0 * h,
            4.0 * h * h,
            13.0 * h,
            -3.0 * h * h,
            54.0,
            13.0 * h,
            156.0,
            -22.0 * h,
            -13.0 * h,
            -3.0 * h * h,
            -22.0 * h,
            4.0 * h * h,
        ],
    ) * (kw * h / 420.0);
    for e in 0..ne {
        for i in 0..4 {
            for j in 0..4 {
                k[(2 * e + i, 2 * e + j)] += kb[(i, j)] + kf[(i, j)];
            }
        }
    }
    let node = |x: f64| {
        let i = (x / h).round() as usize;
        assert!((i as f64 * h - x).abs() < 1e-9, "{x} is not a node");
        2 * i
    };
    let mut f = DVector::zeros(n);
    f[node(x0)] = 1.0;
    let u = k.cholesky().expect("beam on foundation").solve(&f);
    xs.iter().map(|&x| u[node(x)]).collect()
}

#[test]
fn slab_mode_free_decay_has_the_damped_oscillators_logarithmic_decrement() {
    // A slab mode released from rest decays as x₀ e^{−ζωt}(cos ω_d t + ζ/√(1−ζ²) sin ω_d t), so
    // over every damped period T_d = 2π/(ω√(1−ζ²)) the ratio is e^{−δ}, δ = 2πζ/√(1−ζ²). The
    // slab block of the assembled M, C, K is integrated with Zhai's scheme at 4 000 steps per
    // period (phase and amplitude errors ~ (ωΔt)² ≈ 2.5e-6), so δ over 5 periods must match to
    // 1e-4 relative; the rigid modes must carry no damping.
    let zeta = 0.02;
    let mut t = slab_band(1, 0.0);
    t.slab.damping_ratio = zeta;
    let tm = TrackModel::assemble(&t, counts(6), 0.05).expect("assemble");
    let (m, c, k) = (
        tm.mass.rows(tm.slabs[0].dof0, 6).into_owned(),
        slab_block(&tm, &tm.damping),
        slab_block(&tm, &tm.stiffness),
    );
    assert_eq!(c[(0, 0)], 0.0, "bounce undamped");
    assert_eq!(c[(1, 1)], 0.0, "pitch undamped");
    for mode in 2..6 {
        let omega = (k[(mode, mode)] / m[mode]).sqrt();
        let td = 2.0 * std::f64::consts::PI / (omega * (1.0 - zeta * zeta).sqrt());
        let steps = 4000;
        let dt = td / steps as f64;
        let mut x = vec![0.0; 6];
        x[mode] = 1e-3;
        let mut v = vec![0.0; 6];
        let (mut a, mut a_prev) = (vec![0.0; 6], vec![0.0; 6]);
        let accel = |x: &[f64], v: &[f64], a: &mut [f64]| {
            for i in 0..6 {
                a[i] = -(0..6)
                    .map(|j| k[(i, j)] * x[j] + c[(i, j)] * v[j])
                    .sum::<f64>()
                    / m[i];
            }
        };
        let mut peaks = vec![x[mode]];
        for n in 0..5 * steps {
            accel(&x, &v, &mut a);
            Zhai::default().step(dt, n == 0, &mut x, &mut v, &a, &a_prev);
            a_prev.copy_from_slice(&a);
            if (n + 1) % steps == 0 {
                peaks.push(x[mode]);
            }
        }
        let got = (peaks[0] / peaks[5]).ln() / 5.0;
        let want = 2.0 * std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt();
        assert!(
            ((got - want) / want).abs() < 1e-4,
            "mode {mode}: logarithmic decrement {got}, damped oscillator {want}"
        );
    }
}

/// The lowest elastic frequencies of the slab block (rad/s), ascending, skipping `rigid`.
fn slab_frequencies(tm: &TrackModel, rigid: usize, count: usize) -> Vec<f64> {
    let k = slab_block(tm, &tm.stiffness);
    let n = k.nrows();
    let a = tm.slabs[0].dof0;
    let s = DMatrix::from_fn(n, n, |i, j| {
        k[(i, j)] / (tm.mass[a + i] * tm.mass[a + j]).sqrt()
    });
    let mut ev: Vec<f64> = s.symmetric_eigen().eigenvalues.iter().copied().collect();
    ev.sort_by(f64::total_cmp);
    ev[rigid..rigid + count]
        .iter()
        .map(|x| x.max(0.0).sqrt())
        .collect()
}

/// The slab-mode series of a connected band converges like 1/N in the slab mode count N: the
/// free–free modes all have zero end moment, which the joint's bending spring must supply, so
/// the curvature near a joint is resolved only over a length ~ L/N. From the relative errors
/// at N and 2N this checks that rate (the error halves, ratio 1.6 to 2.4) and that the
/// Richardson extrapolation `2 e(2N) − e(N)` (the 1/N term removed) is below `tol`.
fn assert_first_order(what: &str, e_n: f64, e_2n: f64, tol: f64) {
    let ratio = e_n / e_2n;
    let extrapolated = 2.0 * e_2n - e_n;
    eprintln!(
        "{what}: errors {e_n:.3e}, {e_2n:.3e}, ratio {ratio:.2}, extrapolated {extrapolated:.1e}"
    );
    assert!(
        extrapolated.abs() < tol && (e_n.abs() < tol || (1.6..2.4).contains(&ratio)),
        "{what}: errors {e_n:e} at N, {e_2n:e} at 2N (ratio {ratio}), extrapolated {extrapolated:e}"
    );
}

/// [`assert_first_order`] point by point.
fn assert_all_first_order(what: &str, coarse: &[f64], fine: &[f64], tol: f64) {
    for (i, (c, f)) in coarse.iter().zip(fine).enumerate() {
        assert_first_order(&format!("{what}, point {i}"), *c, *f, tol);
    }
}

#[test]
fn stiff_joints_make_two_slabs_one_free_free_beam() {
    // Two slabs with joints 1e4 times stiffer than the derived ones (joint width 5 µm) must
    // vibrate as one free–free beam of length 2L: ω_n = (β_n 2L)² √(EI/ρ)/(2L)², β_n 2L the
    // roots of cos x cosh x = 1 (Blevins: 4.730041, 7.853205, 10.995608, 14.137165), table
    // precision 1e-6. The Ritz frequencies lie above them (Rayleigh–Ritz bound) and converge
    // like 1/N (see `assert_first_order`) for the symmetric modes, which bend the joint, and
    // faster for the antisymmetric ones, which do not: extrapolated tolerance 5e-4 (the
    // extrapolation leaves the next, 1/N² term: about 3e-4 at 40 and 80 modes).
    let roots = [4.730041, 7.853205, 10.995608, 14.137165];
    let mut t = slab_band(2, 0.0);
    t.slab.joints.model = JointModel::Connected;
    t.slab.joints.width_m = 5e-6;
    let (ei, rho, l2): (f64, f64, f64) = (4e7, 4300.0 / 6.45, 12.9);
    let want: Vec<f64> = roots
        .iter()
        .map(|b: &f64| b * b / (l2 * l2) * (ei / rho).sqrt())
        .collect();
    let err_at = |n: usize| -> Vec<f64> {
        let tm = TrackModel::assemble(&t, counts(n), 0.05).expect("assemble");
        let got = slab_frequencies(&tm, 2, 4);
        got.iter().zip(&want).map(|(g, w)| (g - w) / w).collect()
    };
    let (coarse, fine) = (err_at(40), err_at(80));
    for (i, (c, f)) in coarse.iter().zip(&fine).enumerate() {
        assert!(*f > -1e-6, "mode {i}: below the closed form by {f:e}");
        assert_first_order(&format!("band mode {i}"), *c, *f, 5e-4);
    }
    // Free slabs, by contrast, keep each slab's own first elastic frequency (4.73²/L²·√(EI/ρ)),
    // twice: four times the band's.
    let mut free = t.clone();
    free.slab.joints.model = JointModel::Free;
    let tm = TrackModel::assemble(&free, counts(20), 0.05).expect("assemble");
    let got = slab_frequencies(&tm, 4, 1)[0];
    let single = 4.730041f64.powi(2) / (6.45f64 * 6.45) * (ei / rho).sqrt();
    assert!(
        ((got - single) / single).abs() < 1e-6,
        "free slab {got} vs {single}"
    );
}

#[test]
fn stiff_joints_on_mortar_deflect_as_one_beam_on_winkler_foundation() {
    // Two slabs with stiff joints on the mortar (Winkler k = 1.25e9 N/m²) under a point load,
    // against a free–free beam of length 2L on the same foundation assembled here from 516
    // cubic Hermite elements (element error < 1e-8): loaded at the joint, where the joint
    // carries the largest moment, and 1.25 m from it; read there and at 0.6 m and 1.25 m. The
    // modal series converges like 1/N (at the joint: −38 % at 10 modes a slab, −5 % at 80);
    // extrapolated from 80 and 160 modes, tolerance 1 % of the deflection under the load.
    let mut t = slab_band(2, 1.25e9);
    t.slab.joints.model = JointModel::Connected;
    t.slab.joints.width_m = 5e-6;
    let h = 12.9 / 516.0;
    let models = [80, 160].map(|n| TrackModel::assemble(&t, counts(n), 0.05).expect("assemble"));
    for x0 in [6.45, 6.45 + 50.0 * h] {
        let xs = [x0, x0 - 50.0 * h, x0 + 25.0 * h];
        let want = fe_beam_on_winkler(12.9, 4e7, 1.25e9, 516, x0, &xs);
        let err = |tm: &TrackModel| -> Vec<f64> {
            let got = slab_static(tm, x0, &xs);
            got.iter()
                .zip(&want)
                .map(|(g, w)| (g - w) / want[0])
                .collect()
        };
        let (coarse, fine) = (err(&models[0]), err(&models[1]));
        assert_all_first_order(&format!("load at {x0} m"), &coarse, &fine, 1e-2);
    }
}

#[test]
fn connected_band_under_a_point_load_far_from_the_ends_is_the_infinite_beam_on_winkler() {
    // Five slabs (32.25 m) with stiff joints; a unit load on joint 2 (12.9 m) or mid-slab 3
    // (16.125 m) is ≥ 12 m = 20 decay lengths 1/λ from the band's ends, so the infinite beam
    // on elastic foundation applies: w(x) = P λ/(2k) e^{−λ|x|}(cos λ|x| + sin λ|x|),
    // λ = (k/(4EI))^{1/4} = 1.67 /m (Hetényi). Errors relative to w(0), extrapolated from 80
    // and 160 modes a slab (1/N convergence, see `assert_first_order`), tolerance 1 %. Free
    // slabs loaded at their common end deflect like a semi-infinite beam's end (2Pλ/k, four
    // times as much; 1 %, the series converges like N⁻³ there); the intact derived joints
    // must bring it close to the continuous band's.
    let (k, ei): (f64, f64) = (1.25e9, 4e7);
    let lambda = (k / (4.0 * ei)).powf(0.25);
    let w = |x: f64| {
        let s = lambda * x.abs();
        lambda / (2.0 * k) * (-s).exp() * (s.cos() + s.sin())
    };
    let mut t = slab_band(5, k);
    t.slab.joints.model = JointModel::Connected;
    t.slab.joints.width_m = 5e-6;
    let models = [80, 160].map(|n| TrackModel::assemble(&t, counts(n), 0.05).expect("assemble"));
    for x0 in [12.9, 16.125] {
        let xs = [x0, x0 + 0.5, x0 - 1.0];
        let err = |tm: &TrackModel| -> Vec<f64> {
            let got = slab_static(tm, x0, &xs);
            got.iter()
                .zip(xs)
                .map(|(g, x)| (g - w(x - x0)) / w(0.0))
                .collect()
        };
        let (coarse, fine) = (err(&models[0]), err(&models[1]));
        assert_all_first_order(
            &format!("load at {x0} m, read at {xs:?}"),
            &coarse,
            &fine,
            1e-2,
        );
    }
    let mut free = t.clone();
    free.slab.joints.model = JointModel::Free;
    let tm_free = TrackModel::assemble(&free, counts(40), 0.05).expect("assemble");
    // Loaded just left of the joint: only the left slab's end carries the load.
    let end = slab_static(&tm_free, 12.9 - 1e-9, &[12.9 - 1e-9])[0];
    let semi = 2.0 * lambda / k;
    assert!(
        ((end - semi) / semi).abs() < 1e-2,
        "free slab end {end:e}, semi-infinite beam end {semi:e}"
    );
    let mut intact = t.clone();
    intact.slab.joints.width_m = 0.05;
    let tm_intact = TrackModel::assemble(&intact, counts(160), 0.05).expect("assemble");
    let at_joint = slab_static(&tm_intact, 12.9, &[12.9])[0];
    eprintln!(
        "load at a joint: continuous {:.4e}, derived joint {at_joint:.4e}, free {end:.4e} m/N",
        w(0.0)
    );
    assert!(at_joint < 1.1 * w(0.0), "derived joint {at_joint:e}");
}

/// `K u + C v` by the operator `op` on a fixed, deterministic (u, v) of mixed signs
/// (displacements ~1e-5 m, velocities ~1e-3 m/s in modal units).
fn operator_forces(tm: &TrackModel, op: TrackOperator) -> Vec<f64> {
    let n = tm.dof();
    let u: Vec<f64> = (0..n)
        .map(|i| ((i * 37 % 101) as f64 - 50.0) * 1e-6)
        .collect();
    let v: Vec<f64> = (0..n)
        .map(|i| ((i * 53 % 97) as f64 - 48.0) * 1e-4)
        .collect();
    let f = TrackForces::new(op, tm).expect("operator");
    let (mut out, mut scratch) = (vec![0.0; n], f.scratch());
    f.apply(&u, &v, &mut out, &mut scratch);
    out
}

#[test]
fn zero_joint_stiffness_is_bit_identical_to_free_slabs() {
    // Connected slabs whose every joint is fully opened (both factors 0) add no spring: K, C
    // and every operator's forces must equal those of free slabs to the bit.
    let mut t = slab_band(3, 1.25e9);
    t.fastener = Track::default().fastener;
    t.mortar.model = MortarModel::Discrete;
    t.support.base = Base::SupportLayer;
    let free = TrackModel::assemble(&t, counts(6), 0.05).expect("assemble");
    t.slab.joints.model = JointModel::Connected;
    t.joint_defects = (1..=2)
        .map(|joint| JointDefect {
            joint,
            bending_factor: 0.0,
            shear_factor: 0.0,
        })
        .collect();
    let open = TrackModel::assemble(&t, counts(6), 0.05).expect("assemble");
    assert!(open.joint_springs().is_empty());
    let bits = |m: &DMatrix<f64>| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&free.stiffness), bits(&open.stiffness));
    assert_eq!(bits(&free.damping), bits(&open.damping));
    for op in [
        TrackOperator::Structured,
        TrackOperator::Dense,
        TrackOperator::Direct,
    ] {
        let force = |tm: &TrackModel| {
            let out = operator_forces(tm, op);
            out.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(force(&free), force(&open), "{op:?}");
    }
}

#[test]
fn joint_factor_scales_the_joint_springs() {
    // A cracked joint (factors 0.3 and 0.5) contributes 0.3 and 0.5 of the intact springs:
    // K(cracked) − K(free) = 0.3 Kθ + 0.5 Kv, with Kθ, Kv the intact joint's terms
    // (K(bending only) − K(free), …). Derived values: k_θ = EI/a, k_v = κ(G_c A_c + G_b A_b)/a.
    let t0 = slab_band(2, 1.25e9);
    let (kb, kv) = intact_stiffness(&t0);
    assert!((kb - 4e7 / 0.05).abs() < 1e-6 * kb);
    let want_kv = 5.0 / 6.0 * (1.48e10 * 0.255 + 7.9e10 * 9.42e-4) / 0.05;
    assert!((kv - want_kv).abs() < 1e-9 * want_kv);
    let assemble = |bending: f64, shear: f64, model| {
        let mut t = t0.clone();
        t.slab.joints.model = model;
        if bending < 1.0 || shear < 1.0 {
            t.joint_defects = vec![JointDefect {
                joint: 1,
                bending_factor: bending,
                shear_factor: shear,
            }];
        }
        TrackModel::assemble(&t, counts(6), 0.05)
            .expect("assemble")
            .stiffness
    };
    let free = assemble(1.0, 1.0, JointModel::Free);
    let kb_only = assemble(1.0, 0.0, JointModel::Connected) - &free;
    let kv_only = assemble(0.0, 1.0, JointModel::Connected) - &free;
    let cracked = assemble(0.3, 0.5, JointModel::Connected) - &free;
    let want = &kb_only * 0.3 + &kv_only * 0.5;
    assert!((cracked - &want).norm() < 1e-9 * want.norm());
    // The shear term is k_v b bᵀ with b the slab ends' mode values: its trace is k_v |b|²,
    // |b|² = Σ_n X_n(L)² + X_n(0)² = 2 (1 + 3 + 4 · 4) for 6 free–free modes (ends ±1, ±√3, ±2).
    let trace: f64 = kv_only.diagonal().sum();
    assert!((trace - kv * 40.0).abs() < 1e-9 * trace, "trace {trace:e}");
}

#[test]
fn the_three_operators_agree_with_joints_damping_and_defects() {
    // Structured, dense and direct forces K u + C v on one (u, v) for connected slabs with one
    // cracked joint, slab damping and a mortar defect across a joint, for both mortar models on
    // a support layer: same terms summed in different orders, so 1e-10 of the force scale.
    for model in [MortarModel::Discrete, MortarModel::Continuous] {
        let mut t = slab_band(4, 1.25e9);
        t.length_m = 24.0;
        t.fastener = Track::default().fastener;
        t.mortar = Track::default().mortar;
        t.mortar.model = model;
        t.support.base = Base::SupportLayer;
        t.slab.damping_ratio = 0.02;
        t.slab.joints.model = JointModel::Connected;
        t.joint_defects = vec![JointDefect {
            joint: 2,
            bending_factor: 0.1,
            shear_factor: 0.4,
        }];
        t.defects = vec![Defect {
            start_m: 12.0,
            length_m: 1.95,
            stiffness_factor: 0.2,
            damping_factor: 0.5,
        }];
        let tm = TrackModel::assemble(&t, counts(8), 0.05).expect("assemble");
        assert_eq!(
            tm.joint_springs().len(),
            6,
            "three joints, two springs each"
        );
        let force = |op| operator_forces(&tm, op);
        let dense = force(TrackOperator::Dense);
        let scale = dense.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        for op in [TrackOperator::Structured, TrackOperator::Direct] {
            let other = force(op);
            let d = other
                .iter()
                .zip(&dense)
                .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
            assert!(d < 1e-10 * scale, "{model:?} {op:?}: {d:e} of {scale:e}");
        }
    }
}

#[test]
fn bad_joint_input_is_refused_naming_the_field() {
    for (patch, field) in [
        (
            serde_json::json!({"track": {"joint_defects": [{"joint": 16}]}}),
            "track.joint_defects.0.joint",
        ),
        (
            serde_json::json!({"track": {"joint_defects": [{"joint": 2, "shear_factor": 1.5}]}}),
            "track.joint_defects.0.shear_factor",
        ),
        (
            serde_json::json!({"track": {"slab": {"damping_ratio": -0.1}}}),
            "track.slab.damping_ratio",
        ),
        (
            serde_json::json!({"track": {"slab": {"joints": {"width_m": 0}}}}),
            "track.slab.joints.width_m",
        ),
        // The split scheme's closed-form diagonal is the Euler rail's bending.
        (
            serde_json::json!({"track": {"rail": {"beam": "timoshenko"}},
                               "run": {"integrator": "split"}}),
            "run.integrator",
        ),
    ] {
        let p = RunParams::from_overrides(patch, "test.json").expect("parses");
        let e = p.resolve().expect_err("refused").to_string();
        assert!(e.contains(field), "{e}");
    }
}

/// Static slab response to `f` (generalised forces on the whole track) with the voids' contacts:
/// Newton on `K u + g(u) = f`, g the engine's void forces, the Jacobian K plus the closed
/// springs' `k b bᵀ` (built here from the springs' mode values). Piecewise linear, so it ends
/// once the closed set repeats (at most 20 iterations).
fn static_with_voids(tm: &TrackModel, f: &DVector<f64>) -> DVector<f64> {
    let n = tm.dof();
    let mut u = DVector::zeros(n);
    let zero = vec![0.0; n];
    for _ in 0..20 {
        let mut r = &tm.stiffness * &u - f;
        let mut g = vec![0.0; n];
        let mut jac = tm.stiffness.clone();
        for void in &tm.voids {
            void.add_forces(u.as_slice(), &zero, &mut g);
            for s in &void.springs {
                let mut b = DVector::zeros(n);
                let (o, w) = &s.upper;
                for (i, x) in w.iter().enumerate() {
                    b[o + i] += x;
                }
                if let Some((o, w)) = &s.lower {
                    for (i, x) in w.iter().enumerate() {
                        b[o + i] -= x;
                    }
                }
                if b.dot(&u) > void.gap_m {
                    jac += &b * b.transpose() * s.k;
                }
            }
        }
        r += DVector::from_vec(g);
        let du = jac.lu().solve(&r).expect("non-singular");
        u -= &du;
        if du.norm() <= 1e-14 * u.norm() {
            break;
        }
    }
    u
}

/// One slab on the continuous mortar on a rigid base, no fasteners, a void of length `a` centred
/// on the slab with gap `gap_mm`.
fn slab_with_void(a: f64, gap_mm: f64, modes: usize) -> TrackModel {
    let mut t = slab_band(1, 1.25e9);
    t.mortar.model = MortarModel::Continuous;
    t.support.base = Base::Rigid;
    t.voids = vec![GapVoid {
        start_m: 3.225 - 0.5 * a,
        length_m: a,
        gap_mm,
    }];
    TrackModel::assemble(&t, counts(modes), 0.05).expect("assemble")
}

/// Generalised forces of a load `p` (N) on the slab at x.
fn slab_load(tm: &TrackModel, x: f64, p: f64) -> DVector<f64> {
    let probe = tm.probe(slabtrack::model::track::Layer::Slab, x);
    let mut f = DVector::zeros(tm.dof());
    for (i, w) in probe.weights.iter().enumerate() {
        f[probe.offset + i] = p * w;
    }
    f
}

#[test]
fn a_closing_gap_follows_the_hand_computed_piecewise_linear_static_solution() {
    // A rigid slab (bounce and pitch only) of length L on mortar k (N/m²) with a void of length
    // a centred on it, loaded by P at its centre: by symmetry it sinks uniformly by w. Open:
    // P = k (L − a) w; once w exceeds the gap g: P = k (L − a) w + k a (w − g), so
    // w = (P + k a g)/(k L), with the kink at P* = k (L − a) g. The continuous mortar
    // integrates exactly, so 1e-9 relative (rounding of the Newton solve).
    let (l, a, k, gap) = (6.45, 1.95, 1.25e9, 0.5e-3);
    let tm = slab_with_void(a, 0.5, 2);
    let p_kink = k * (l - a) * gap;
    for p in [0.3 * p_kink, 0.999 * p_kink, 1.5 * p_kink, 4.0 * p_kink] {
        let u = static_with_voids(&tm, &slab_load(&tm, 3.225, p));
        let got = tm
            .probe(slabtrack::model::track::Layer::Slab, 3.225)
            .read(u.as_slice());
        let want = if p <= p_kink {
            p / (k * (l - a))
        } else {
            (p + k * a * gap) / (k * l)
        };
        assert!(
            ((got - want) / want).abs() < 1e-9,
            "P = {p:e} N: w = {got:e}, hand solution {want:e}"
        );
    }
}

#[test]
fn a_zero_gap_void_under_compression_is_intact_mortar() {
    // With no gap the void's contacts close at once; under a downward load whose deflection
    // stays downward over the void (the beam-on-foundation deflection changes sign only
    // 3π/(4λ) = 1.4 m from the load, the void reaches 0.975 m) the elastic slab (10 modes) must
    // deflect as on intact mortar: the same linear problem, so 1e-9 relative.
    let tm = slab_with_void(1.95, 0.0, 10);
    let mut t = slab_band(1, 1.25e9);
    t.mortar.model = MortarModel::Continuous;
    t.support.base = Base::Rigid;
    let intact = TrackModel::assemble(&t, counts(10), 0.05).expect("assemble");
    let f = slab_load(&tm, 3.225, 1e5);
    let u = static_with_voids(&tm, &f);
    let want = intact.stiffness.clone().lu().solve(&f).expect("solve");
    for x in [3.225, 2.5, 4.0, 0.3] {
        let probe = tm.probe(slabtrack::model::track::Layer::Slab, x);
        let (g, w) = (probe.read(u.as_slice()), probe.read(want.as_slice()));
        assert!(
            (g - w).abs() < 1e-9 * want.amax(),
            "at {x}: {g:e} vs intact {w:e}"
        );
    }
}

/// A short vehicle run (30 m track) with `track` overrides.
fn short_run(track: serde_json::Value) -> RunParams {
    let mut v = serde_json::json!({
        "track": { "length_m": 30, "mortar": { "model": "discrete", "unit_length_m": 0.05 } },
        "run": {
            "end_front_wheel_m": 26.0,
            "window_front_wheel_m": [22.0, 26.0],
            "modes": { "rail": 60, "slab": 6, "support": 60 },
            "observe_at_m": [13.0, 15.0]
        }
    });
    slabtrack::params::merge_json(&mut v, serde_json::json!({ "track": track }));
    RunParams::from_overrides(v, "test").expect("valid test parameters")
}

#[test]
fn a_gap_larger_than_any_motion_is_a_zero_stiffness_defect_and_a_small_gap_closes() {
    // A 10 mm gap is never closed (slab deflections are ~0.1 mm): the run must equal the one
    // with a plain defect of factor 0 to the bit, with 0 closed steps. The slab over the void
    // sinks by ~4 µm under the train, so a 1 µm gap closes and stiffens the slab response.
    let run = |track| {
        slabtrack::solve::prepare(&short_run(track).resolve().unwrap())
            .expect("prepare")
            .run()
            .expect("run")
    };
    let void = |gap: f64| serde_json::json!({ "voids": [{ "start_m": 12.0, "length_m": 1.95, "gap_mm": gap }] });
    let defect = run(serde_json::json!({ "defects": [{ "start_m": 12.0, "length_m": 1.95 }] }));
    let wide = run(void(10.0));
    assert_eq!(wide.metrics["void1_closed_steps"], 0.0);
    for (a, b) in wide
        .histories
        .channels
        .iter()
        .zip(&defect.histories.channels)
    {
        assert_eq!(a.name, b.name);
        let bits = |c: &slabtrack::solve::Channel| {
            c.values.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        assert_eq!(bits(a), bits(b), "{}", a.name);
    }
    let narrow = run(void(0.001));
    let closed = narrow.metrics["void1_closed_steps"];
    let key = "slab_disp_at_13m_max";
    eprintln!(
        "1 µm gap closed {closed} steps; slab peak {:.4e} (void open: {:.4e})",
        narrow.metrics[key], defect.metrics[key]
    );
    assert!(closed > 0.0);
    assert!(narrow.metrics[key] < defect.metrics[key]);
}

/// A rail of length `l` on fasteners whose slabs are held (mortar and rail beam as given).
fn timoshenko_track(l: f64, beam: RailBeam) -> Track {
    let mut t = Track {
        length_m: l,
        ..Track::default()
    };
    t.slab.length_m = l.min(6.5);
    t.rail.beam = beam;
    t.mortar.model = MortarModel::Traditional;
    t
}

/// `t` assembled with `rail` rail modes (and 4 slab and support modes, which these tests do
/// not read).
fn with_rail_modes(t: &Track, rail: usize) -> TrackModel {
    let counts = ModeCounts {
        rail,
        slab: 4,
        support: 4,
    };
    TrackModel::assemble(t, counts, 0.05).expect("assemble")
}

/// The rail's (and rotation's) rows and columns of K, in that order.
fn rail_block(tm: &TrackModel) -> (DMatrix<f64>, Vec<usize>) {
    let nr = tm.rail.count;
    let mut idx: Vec<usize> = (0..nr).collect();
    if let Some(r0) = tm.rail_rotation_dof0 {
        idx.extend(r0..r0 + nr);
    }
    let k = DMatrix::from_fn(idx.len(), idx.len(), |i, j| tm.stiffness[(idx[i], idx[j])]);
    (k, idx)
}

#[test]
fn timoshenko_rail_has_two_branches_per_wavenumber_at_the_closed_form_frequencies() {
    // Simply supported Timoshenko beam, w ∝ sin(κx), ψ ∝ cos(κx), κ = kπ/l: the frequency
    // equation m ρI ω⁴ − ω² [m (EI κ² + κGA) + ρI κGA κ²] + κGA EI κ⁴ = 0 (e.g. Han, Benaroya
    // and Wei, J. Sound Vib. 225, 1999) gives a bending and a shear branch for every k. With no
    // fasteners the rail block of K (modal masses 1) must have exactly these eigenvalues:
    // 1e-7 relative (a symmetric eigen-solver on entries from 7e1 to 2e9 rad²/s²: rounding
    // ~ ε ‖K‖ / ω² ≈ 1e-8 for the lowest).
    let mut t = timoshenko_track(20.0, RailBeam::Timoshenko);
    t.fastener.stiffness_n_per_m = 0.0;
    t.fastener.damping_n_s_per_m = 0.0;
    let nm = 40;
    let tm = with_rail_modes(&t, nm);
    let r = &t.rail;
    let (ei, m) = (r.youngs_modulus_pa * r.second_moment_m4, r.mass_per_m_kg);
    let kga = r.shear_coefficient * r.shear_modulus_pa * r.area_m2;
    let rho_i = m / r.area_m2 * r.second_moment_m4;
    let mut want = Vec::new();
    for k in 1..=nm {
        let kk = k as f64 * std::f64::consts::PI / 20.0;
        let (a, b, c) = (
            m * rho_i,
            m * (ei * kk * kk + kga) + rho_i * kga * kk * kk,
            kga * ei * kk.powi(4),
        );
        let disc = (b * b - 4.0 * a * c).sqrt();
        let high = (b + disc) / (2.0 * a);
        want.push(c / (a * high)); // low root by Vieta, without cancellation
        want.push(high);
        // The bending branch tends to Euler's EI κ⁴/m at long wavelengths.
        if k == 1 {
            let euler = ei * kk.powi(4) / m;
            assert!(
                (want[0] / euler - 1.0).abs() < 1e-3,
                "k = 1: {} vs Euler {euler}",
                want[0]
            );
        }
    }
    want.sort_by(f64::total_cmp);
    let (kb, _) = rail_block(&tm);
    let mut got: Vec<f64> = kb.symmetric_eigen().eigenvalues.iter().copied().collect();
    got.sort_by(f64::total_cmp);
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!(
            ((g - w) / w).abs() < 1e-7,
            "eigenvalue {i}: {g:e} vs closed form {w:e}"
        );
    }
}

/// Independent reference: a simply supported Timoshenko beam on discrete springs `kf` at
/// `springs` (m), exact two-node Timoshenko elements (Przemieniecki, Φ = 12 EI/(κGA h²)) between
/// the nodes (ends, springs, load), and its deflection at `xs` under a unit load at `x0`.
fn fe_timoshenko_on_springs(
    l: f64,
    (ei, kga): (f64, f64),
    kf: f64,
    springs: &[f64],
    x0: f64,
    xs: &[f64],
) -> Vec<f64> {
    let mut nodes: Vec<f64> = vec![0.0, l, x0];
    nodes.extend_from_slice(springs);
    nodes.extend_from_slice(xs);
    nodes.sort_by(f64::total_cmp);
    nodes.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    let n = 2 * nodes.len();
    let mut k = DMatrix::zeros(n, n);
    for e in 0..nodes.len() - 1 {
        let h = nodes[e + 1] - nodes[e];
        let phi = 12.0 * ei / (kga * h * h);
        let s = ei / ((1.0 + phi) * h.powi(3));
        let ke = [
            [12.0, 6.0 * h, -12.0, 6.0 * h],
            [6.0 * h, (4.0 + phi) * h * h, -6.0 * h, (2.0 - phi) * h * h],
            [-12.0, -6.0 * h, 12.0, -6.0 * h],
            [6.0 * h, (2.0 - phi) * h * h, -6.0 * h, (4.0 + phi) * h * h],
        ];
        for i in 0..4 {
            for j in 0..4 {
                k[(2 * e + i, 2 * e + j)] += s * ke[i][j];
            }
        }
    }
    let at = |x: f64| {
        2 * nodes
            .iter()
            .position(|y| (y - x).abs() < 1e-12)
            .expect("node")
    };
    for &x in springs {
        k[(at(x), at(x))] += kf;
    }
    // Simply supported: w = 0 at both ends (a stiff spring, 1e12 times the fasteners').
    for x in [0.0, l] {
        k[(at(x), at(x))] += 1e12 * kf;
    }
    let mut f = DVector::zeros(n);
    f[at(x0)] = 1.0;
    let u = k.lu().solve(&f).expect("supported beam");
    xs.iter().map(|&x| u[at(x)]).collect()
}

#[test]
fn timoshenko_rail_on_fasteners_deflects_as_an_independent_finite_element_model() {
    // The rail on the fasteners with the slabs held (the rail block of K), a unit load between
    // two fasteners and on one, against the exact-element FE model above; also the Euler rail
    // against the same FE with κGA → ∞ (1e6 times stiffer). The modal series of the shear
    // deflection converges like 1/N, so errors at N and 2N are extrapolated (see
    // `assert_first_order`): tolerance 5e-3 of the deflection under the load.
    let l = 19.5;
    let springs: Vec<f64> = (0..30).map(|i| 0.325 + 0.65 * i as f64).collect();
    let r = Track::default().rail;
    let ei = r.youngs_modulus_pa * r.second_moment_m4;
    let kga = r.shear_coefficient * r.shear_modulus_pa * r.area_m2;
    let kf = Track::default().fastener.stiffness_n_per_m;
    for (beam, shear) in [(RailBeam::Timoshenko, kga), (RailBeam::Euler, 1e6 * kga)] {
        let t = timoshenko_track(l, beam);
        let models = [300, 600].map(|nm| with_rail_modes(&t, nm));
        for x0 in [9.75, 9.425] {
            let xs = [x0, x0 + 0.325, x0 + 1.3];
            let want = fe_timoshenko_on_springs(l, (ei, shear), kf, &springs, x0, &xs);
            let err = |tm: &TrackModel| -> Vec<f64> {
                let (kb, _) = rail_block(tm);
                let nr = tm.rail.count;
                let mut f = DVector::zeros(kb.nrows());
                let load = tm.rail.eval(x0);
                f.rows_mut(0, nr).copy_from_slice(&load);
                let u = kb.lu().solve(&f).expect("solve");
                xs.iter()
                    .zip(&want)
                    .map(|(&x, w)| {
                        let g: f64 = tm
                            .rail
                            .eval(x)
                            .iter()
                            .zip(u.iter())
                            .map(|(a, b)| a * b)
                            .sum();
                        (g - w) / want[0]
                    })
                    .collect()
            };
            let (coarse, fine) = (err(&models[0]), err(&models[1]));
            assert_all_first_order(&format!("{beam:?} load at {x0} m"), &coarse, &fine, 5e-3);
            eprintln!(
                "{beam:?}: FE deflection under the load at {x0} m: {:.5e} m/N",
                want[0]
            );
        }
    }
}

#[test]
fn timoshenko_rail_refuses_the_structured_operator_naming_dense() {
    let mut t = timoshenko_track(20.0, RailBeam::Timoshenko);
    t.slab.length_m = 6.45;
    let tm = TrackModel::assemble(&t, counts(4), 0.05).expect("assemble");
    for op in [TrackOperator::Structured, TrackOperator::Direct] {
        let e = TrackForces::new(op, &tm).expect_err("refused").to_string();
        assert!(
            e.contains("dense") && e.contains("run.track_operator"),
            "{e}"
        );
    }
    assert!(TrackForces::new(TrackOperator::Dense, &tm).is_ok());
}

#[test]
fn pinned_pinned_resonance_appears_near_the_span_frequency_of_the_fastener_spacing() {
    // Between supports spaced d the rail has its pinned–pinned resonance, a wave of length 2d
    // with nodes at the fasteners: a simply supported span, f_pp = ω(π/d)/(2π) with ω the Euler
    // (EI κ⁴/m)^{1/2} or the Timoshenko bending branch at κ = π/d (frequency equation above).
    // There the point receptance mid-span peaks while the one over a fastener dips, so their
    // ratio |H_mid/H_fastener| peaks. It is computed from the rail block of K and C (slabs
    // held, fastener damping included) on a 19.5 m rail at the middle span, 5 Hz steps over
    // 0.7–1.3 f_pp; the peak must lie within 3 % of f_pp (a finite rail of 30 spans, whose
    // modes are 80 Hz apart there and smeared by the pad damping).
    let (l, d) = (19.5, 0.65);
    let r = Track::default().rail;
    let (ei, m) = (r.youngs_modulus_pa * r.second_moment_m4, r.mass_per_m_kg);
    let kga = r.shear_coefficient * r.shear_modulus_pa * r.area_m2;
    let rho_i = m / r.area_m2 * r.second_moment_m4;
    let kk = std::f64::consts::PI / d;
    let two_pi = 2.0 * std::f64::consts::PI;
    let euler = (ei * kk.powi(4) / m).sqrt() / two_pi;
    let (a, b, c) = (
        m * rho_i,
        m * (ei * kk * kk + kga) + rho_i * kga * kk * kk,
        kga * ei * kk.powi(4),
    );
    let high = (b + (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
    let timo = (c / (a * high)).sqrt() / two_pi;
    for (beam, f_pp) in [(RailBeam::Euler, euler), (RailBeam::Timoshenko, timo)] {
        let t = timoshenko_track(l, beam);
        let tm = with_rail_modes(&t, 120);
        let (kb, idx) = rail_block(&tm);
        let cb = DMatrix::from_fn(idx.len(), idx.len(), |i, j| tm.damping[(idx[i], idx[j])]);
        let n = kb.nrows();
        let nr = tm.rail.count;
        let receptance = |omega: f64, x: f64| {
            // [[K − ω²I, −ωC], [ωC, K − ω²I]] [re; im] = [b; 0].
            let mut big = DMatrix::zeros(2 * n, 2 * n);
            let dyn_k = &kb - DMatrix::identity(n, n) * (omega * omega);
            big.view_mut((0, 0), (n, n)).copy_from(&dyn_k);
            big.view_mut((n, n), (n, n)).copy_from(&dyn_k);
            big.view_mut((0, n), (n, n)).copy_from(&(&cb * -omega));
            big.view_mut((n, 0), (n, n)).copy_from(&(&cb * omega));
            let y = tm.rail.eval(x);
            let mut f = DVector::zeros(2 * n);
            f.rows_mut(0, nr).copy_from_slice(&y);
            let u = big.lu().solve(&f).expect("damped system");
            let re: f64 = y.iter().zip(u.rows(0, nr).iter()).map(|(a, b)| a * b).sum();
            let im: f64 = y.iter().zip(u.rows(n, nr).iter()).map(|(a, b)| a * b).sum();
            re.hypot(im)
        };
        let (mid, fastener) = (9.75, 9.425);
        let mut best = (0.0, 0.0);
        let mut f = 0.7 * f_pp;
        while f < 1.3 * f_pp {
            let ratio = receptance(two_pi * f, mid) / receptance(two_pi * f, fastener);
            if ratio > best.0 {
                best = (ratio, f);
            }
            f += 5.0;
        }
        eprintln!(
            "{beam:?}: f_pp {f_pp:.1} Hz, receptance ratio peaks at {:.1} Hz ({:.1})",
            best.1, best.0
        );
        assert!(
            ((best.1 - f_pp) / f_pp).abs() < 3e-2,
            "{beam:?}: peak at {} Hz, f_pp {f_pp} Hz",
            best.1
        );
    }
}

#[test]
fn the_bundled_as_built_study_plans_joint_void_and_gap_runs() {
    // studies/as-built.json: 3 joint conditions x 2 void lengths x 3 gaps, every void centred
    // at 50 m on the slab 45.15-51.6 m, every run valid.
    use slabtrack::study::{Plan, PlanOptions};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("studies/as-built.json");
    let plan = Plan::from_file(&path, PlanOptions::default()).expect("plans");
    assert_eq!(plan.runs.len(), 18);
    for r in &plan.runs {
        let v = &r.spec.params().track.voids[0];
        assert!((v.start_m + 0.5 * v.length_m - 50.0).abs() < 1e-9);
        assert!(v.start_m >= 45.15 && v.start_m + v.length_m <= 51.6);
        assert_eq!(
            r.spec.params().track.slab.joints.model,
            JointModel::Connected
        );
    }
}
