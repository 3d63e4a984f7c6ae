//! Modal building blocks against closed forms: free–free slab roots, frequencies, orthogonality and
//! free-end values; rail and support-layer sine-mode frequencies in the assembled track; the
//! 10-DOF vehicle matrices against the hand-written classical equations.

use nalgebra::DMatrix;
use slabtrack::model::beam::SineModes;
use slabtrack::model::mortar::gauss_legendre;
use slabtrack::model::slab::{free_free_root, FreeFreeModes};
use slabtrack::model::track::{ModeCounts, TrackModel};
use slabtrack::model::vehicle::VehicleModel;
use slabtrack::params::{Base, Track, Vehicle};
use slabtrack::solve::stability::omega_max_dense;

/// Composite Gauss–Legendre on [a, b]: `panels` panels of `n` points (own wrapper around the
/// engine's nodes; the nodes themselves are checked in `gauss_legendre_is_exact_for_polynomials`).
fn integrate(f: impl Fn(f64) -> f64, a: f64, b: f64, panels: usize, n: usize) -> f64 {
    let (t, w) = gauss_legendre(n);
    let h = (b - a) / panels as f64;
    let mut s = 0.0;
    for p in 0..panels {
        let lo = a + p as f64 * h;
        for (ti, wi) in t.iter().zip(&w) {
            s += 0.5 * h * wi * f(lo + 0.5 * h * (ti + 1.0));
        }
    }
    s
}

#[test]
fn gauss_legendre_is_exact_for_polynomials() {
    // n-point Gauss–Legendre integrates x^k exactly for k ≤ 2n − 1: ∫_{-1}^{1} x^k = 2/(k+1)
    // (even k), 0 (odd k). Tolerance 1e-14: rounding of a 20-term sum of O(1) numbers.
    for n in [4usize, 16, 20] {
        let (x, w) = gauss_legendre(n);
        for k in 0..2 * n {
            let got: f64 = x
                .iter()
                .zip(&w)
                .map(|(xi, wi)| wi * xi.powi(k as i32))
                .sum();
            let want = if k % 2 == 0 {
                2.0 / (k as f64 + 1.0)
            } else {
                0.0
            };
            assert!(
                (got - want).abs() < 1e-14,
                "GL n={n}, ∫x^{k}: got {got:e}, expected {want:e}"
            );
        }
    }
}

#[test]
fn free_free_roots_match_classical_table() {
    // Classical roots of cos x cosh x = 1 (Blevins, Table 8-1), quoted to 6 decimals, so the
    // tolerance is 1e-6 (half an ulp of the table plus margin).
    let table = [4.730041, 7.853205, 10.995608, 14.137165, 17.278760];
    for (j, want) in table.iter().enumerate() {
        let got = free_free_root(j + 1);
        assert!(
            (got - want).abs() < 1e-6,
            "β_{} L: got {got:.9}, expected {want}",
            j + 1
        );
    }
    // Higher roots: residual of the defining equation in the well-conditioned form
    // cos x − sech x = 0 (|d/dx| ≈ 1, so a residual of 1e-13 means the root to ~1e-13), and the
    // asymptote (2j+1)π/2 which they approach like 2(−1)^j e^{−x}.
    for j in 1..=60 {
        let x = free_free_root(j);
        let resid = x.cos() - 1.0 / x.cosh();
        assert!(resid.abs() < 1e-13, "root {j}: residual {resid:e}");
        let asym = (2 * j + 1) as f64 * std::f64::consts::FRAC_PI_2;
        let bound = 2.5 * (-asym).exp() + 1e-13 * asym;
        assert!(
            (x - asym).abs() <= bound,
            "root {j}: {x} vs asymptote {asym}, |diff| {:e} > {bound:e}",
            (x - asym).abs()
        );
    }
}

#[test]
fn free_free_frequencies_match_closed_form() {
    // ω_n = (β_n L)² sqrt(EI/(ρ L⁴)), ρ = M/L; rigid modes 0. Tolerance 1e-12 relative: the
    // engine's β⁴ L/M and the closed form differ only by rounding.
    let (l, m, ei) = (6.45, 4300.0, 4e7);
    let modes = FreeFreeModes::new(l, m, ei, 12);
    let rho = m / l;
    assert_eq!(modes.omega2(0), 0.0, "bounce mode must have ω = 0");
    assert_eq!(modes.omega2(1), 0.0, "pitch mode must have ω = 0");
    for n in 2..12 {
        let bl = free_free_root(n - 1);
        let want = bl * bl * (ei / (rho * l.powi(4))).sqrt();
        let got = modes.omega2(n).sqrt();
        assert!(
            ((got - want) / want).abs() < 1e-12,
            "slab mode {n}: ω = {got} rad/s, expected {want}"
        );
    }
    // Hand value for the paper's slab: 4.730041² · (4e7/(666.67 · 6.45⁴))^½ = 22.373 · 5.887 =
    // 131.7 rad/s = 20.96 Hz (slide-rule accuracy, hence ±0.05 Hz).
    let f1 = modes.omega2(2).sqrt() / (2.0 * std::f64::consts::PI);
    assert!(
        (f1 - 20.96).abs() < 0.05,
        "first slab frequency {f1} Hz, expected 20.96"
    );
}

#[test]
fn free_free_modes_are_orthonormal() {
    // ∫_0^L X_m X_n dx = L δ_mn for 20 modes (2 rigid + 18 elastic, βL up to 58). Composite
    // 20-point Gauss–Legendre on 40 panels: each panel spans at most ~1.5 rad of the fastest
    // product wave (2β·L/40 ≈ 2.9 rad), where 20-point GL is exact to rounding. Tolerance 1e-10
    // as required; the rounding floor is ~1e-14.
    let l = 6.45;
    let modes = FreeFreeModes::new(l, 4300.0, 4e7, 20);
    let mut worst: f64 = 0.0;
    for m in 0..20 {
        for n in 0..=m {
            let got = integrate(|x| modes.shape(m, x) * modes.shape(n, x), 0.0, l, 40, 20) / l;
            let want = if m == n { 1.0 } else { 0.0 };
            worst = worst.max((got - want).abs());
            assert!(
                (got - want).abs() < 1e-10,
                "∫X_{m}X_{n}/L = {got:e}, expected {want}"
            );
        }
    }
    eprintln!("free–free orthonormality: worst deviation {worst:e}");
}

#[test]
fn free_free_end_values_are_exact_for_high_modes() {
    // Hand derivation: with C = (cosh−cos)/(sinh−sin) and cos βL cosh βL = 1,
    //   X(L) = 2 (cos sinh − cosh sin)/(sinh − sin),
    // and sin βL = s·tanh βL with s = sign(sin βL), giving X(L) = 2(1 − s cosh)/(cosh − s) = −2s.
    // sin βL < 0 for the 1st, 3rd, … elastic mode (βL ≈ 3π/2, 7π/2, …), so with the engine's
    // 0-based index n (first elastic mode n = 2): X_n(L) = 2·(−1)^n; X_n(0) = 2 always.
    // Up to n = 41 (βL ≈ 127), where the naive cosh − C sinh loses everything (cosh βL ≈ 1e55).
    // Tolerance 1e-9: the stable form's rounding grows like βL·ε only.
    let l = 6.45;
    let modes = FreeFreeModes::new(l, 4300.0, 4e7, 42);
    for n in 2..42 {
        let x0 = modes.shape(n, 0.0);
        let xl = modes.shape(n, l);
        let want_l = if n % 2 == 0 { 2.0 } else { -2.0 };
        assert!((x0 - 2.0).abs() < 1e-9, "X_{n}(0) = {x0}, expected 2");
        assert!(
            (xl - want_l).abs() < 1e-9,
            "X_{n}(L) = {xl}, expected {want_l} (βL = {})",
            modes.beta[n] * l
        );
        // Bounded everywhere: |X_n(x)| ≤ 2 + small for the stable shapes (max |X| of free–free
        // modes is 2 at the ends); a cancelling form would give values of order 1e40.
        for i in 0..=200 {
            let v = modes.shape(n, l * i as f64 / 200.0);
            assert!(v.abs() <= 2.0 + 1e-9, "X_{n} = {v} at sample {i}");
        }
    }
    // Rigid modes: bounce 1, pitch sqrt(3)(1 − 2x/L) → ±sqrt(3) at the ends.
    assert_eq!(modes.shape(0, 3.0), 1.0);
    assert!((modes.shape(1, 0.0) - 3f64.sqrt()).abs() < 1e-15);
    assert!((modes.shape(1, l) + 3f64.sqrt()).abs() < 1e-15);
}

#[test]
fn rail_modes_are_mass_normalised() {
    // ∫_0^l m Y_k Y_j dx = δ_kj for the sine modes (closed form: ∫ sin² = l/2). Tolerance 1e-12.
    let rail = SineModes::new(20.0, 60.64, 6.624e6, 30);
    for k in [0usize, 7, 29] {
        for j in [0usize, 7, 29] {
            let got = integrate(
                |x| 60.64 * rail.eval(x)[k] * rail.eval(x)[j],
                0.0,
                20.0,
                60,
                20,
            );
            let want = if k == j { 1.0 } else { 0.0 };
            assert!(
                (got - want).abs() < 1e-12,
                "∫ m Y_{k} Y_{j} = {got:e}, expected {want}"
            );
        }
    }
}

#[test]
fn rail_and_support_frequencies_match_closed_form() {
    // Fasteners and mortar at zero stiffness decouple the layers; then the rail modal stiffness is
    // ω_k² = (kπ/l)⁴ EI/m and the support's ω_m² = (k_sg + E_f I_f (mπ/l)⁴)/m_f (docs/model.md §7,
    // the corrected eq. 14), and the whole K is diagonal. Tolerance 1e-12 relative (rounding).
    let mut t = Track {
        length_m: 20.0,
        ..Track::default()
    };
    t.fastener.stiffness_n_per_m = 0.0;
    t.fastener.damping_n_s_per_m = 0.0;
    t.mortar.stiffness_n_per_m2 = 0.0;
    t.mortar.damping_n_s_per_m2 = 0.0;
    let counts = ModeCounts {
        rail: 40,
        slab: 6,
        support: 30,
    };
    let tm = TrackModel::assemble(&t, counts, 0.05).expect("assemble");
    let (l, ei, m) = (
        20.0,
        t.rail.youngs_modulus_pa * t.rail.second_moment_m4,
        t.rail.mass_per_m_kg,
    );
    let pi = std::f64::consts::PI;
    let mut want_max: f64 = 0.0;
    for k in 1..=40 {
        let want = (k as f64 * pi / l).powi(2) * (ei / m).sqrt();
        let got = (tm.stiffness[(k - 1, k - 1)] / tm.mass[k - 1]).sqrt();
        want_max = want_max.max(want);
        assert!(
            ((got - want) / want).abs() < 1e-12,
            "rail mode {k}: ω = {got}, expected {want}"
        );
    }
    let s = &t.support;
    for j in 1..=30 {
        let d = tm.support_dof0 + j - 1;
        let want2 = (s.subgrade_stiffness_n_per_m2
            + s.flexural_rigidity_n_m2 * (j as f64 * pi / l).powi(4))
            / s.mass_per_m_kg;
        let got2 = tm.stiffness[(d, d)] / tm.mass[d];
        want_max = want_max.max(want2.sqrt());
        assert!(
            ((got2 - want2) / want2).abs() < 1e-12,
            "support mode {j}: ω² = {got2}, expected {want2}"
        );
    }
    let offdiag = (0..tm.dof())
        .flat_map(|i| (0..tm.dof()).map(move |j| (i, j)))
        .filter(|(i, j)| i != j)
        .map(|(i, j)| tm.stiffness[(i, j)].abs())
        .fold(0.0, f64::max);
    assert_eq!(offdiag, 0.0, "decoupled track must have a diagonal K");
    // Slab elastic modes are in K too; the largest is below the rail's here, so ω_max of the
    // whole operator is the closed-form rail/support maximum. Dense eigensolver of a diagonal
    // matrix: 1e-12 relative.
    let slab_max = FreeFreeModes::new(6.45, 4300.0, 4e7, 6).omega2(5).sqrt();
    let want = want_max.max(slab_max);
    let got = omega_max_dense(&tm);
    assert!(
        ((got - want) / want).abs() < 1e-12,
        "ω_max dense {got}, expected {want}"
    );
}

#[test]
fn rigid_base_removes_support_layer() {
    // `support.base = rigid` leaves only rail and slab coordinates (docs/model.md §6
    // traditional/rigid).
    let mut t = Track {
        length_m: 20.0,
        ..Track::default()
    };
    t.support.base = Base::Rigid;
    let counts = ModeCounts {
        rail: 10,
        slab: 4,
        support: 30,
    };
    let tm = TrackModel::assemble(&t, counts, 0.05).expect("assemble");
    assert!(tm.support.is_none());
    // 20 m = 3 full slabs (19.35 m) + 0.65 m with 2 + round(2·0.65/6.45) = 2 modes.
    assert_eq!(tm.dof(), 10 + 3 * 4 + 2, "rail + slab coordinates only");
}

/// The classical 10-DOF equations written out by hand (Zhai's vehicle model, docs/model.md §2) with
/// the engine's DOF order [Z_c, β_c, Z_t1, β_t1, Z_t2, β_t2, Z_w1..Z_w4], point displacement Z + eβ
/// (e positive forward), bogie 1 at +l_c, wheelsets front to rear at +l_t, −l_t of each bogie.
fn hand_matrix(ks: f64, kp: f64, lc: f64, lt: f64) -> DMatrix<f64> {
    let mut k = DMatrix::zeros(10, 10);
    // Car body: 2 k_s per bogie. Bounce: 2·2k_s Z_c − 2k_s (Z_t1 + Z_t2).
    k[(0, 0)] = 4.0 * ks;
    k[(0, 2)] = -2.0 * ks;
    k[(0, 4)] = -2.0 * ks;
    // Pitch: 2k_s l_c [(Z_c + l_c β_c − Z_t1) − (Z_c − l_c β_c − Z_t2)] = 4 k_s l_c² β_c − 2 k_s
    // l_c (Z_t1 − Z_t2).
    k[(1, 1)] = 4.0 * ks * lc * lc;
    k[(1, 2)] = -2.0 * ks * lc;
    k[(1, 4)] = 2.0 * ks * lc;
    for (b, sign) in [(0usize, 1.0), (1, -1.0)] {
        let (zt, bt) = (2 + 2 * b, 3 + 2 * b);
        let (wf, wr) = (6 + 2 * b, 7 + 2 * b);
        // Bogie bounce: −2k_s (Z_c ± l_c β_c − Z_t) + 2k_p (2 Z_t − Z_wf − Z_wr).
        k[(zt, zt)] = 2.0 * ks + 4.0 * kp;
        k[(zt, 0)] = -2.0 * ks;
        k[(zt, 1)] = -2.0 * ks * lc * sign;
        k[(zt, wf)] = -2.0 * kp;
        k[(zt, wr)] = -2.0 * kp;
        // Bogie pitch: 2k_p l_t [(Z_t + l_t β_t − Z_wf) − (Z_t − l_t β_t − Z_wr)].
        k[(bt, bt)] = 4.0 * kp * lt * lt;
        k[(bt, wf)] = -2.0 * kp * lt;
        k[(bt, wr)] = 2.0 * kp * lt;
        // Wheelsets: −2k_p (Z_t ± l_t β_t − Z_w).
        for (w, e) in [(wf, lt), (wr, -lt)] {
            k[(w, w)] = 2.0 * kp;
            k[(w, zt)] = -2.0 * kp;
            k[(w, bt)] = -2.0 * kp * e;
        }
    }
    k
}

fn assert_matrix_close(got: &DMatrix<f64>, want: &DMatrix<f64>, what: &str) {
    // Entrywise, relative to the largest entry of the matrix (1e-12): assembly sums at most
    // three products per entry, so only rounding separates the two.
    let scale = want.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    for i in 0..want.nrows() {
        for j in 0..want.ncols() {
            let (g, w) = (got[(i, j)], want[(i, j)]);
            assert!(
                (g - w).abs() <= 1e-12 * scale,
                "{what}[{i},{j}]: assembled {g:e}, closed form {w:e}"
            );
        }
    }
}

#[test]
fn vehicle_matrices_match_closed_form_10_dof() {
    let v = Vehicle::default();
    let g = 9.81;
    let vm = VehicleModel::assemble(&v, g);
    let (lc, lt) = (0.5 * v.bogie_centre_distance_m, 0.5 * v.wheelbase_m);
    assert_eq!(vm.dof(), 10);
    let want_k = hand_matrix(
        v.secondary_stiffness_n_per_m,
        v.primary_stiffness_n_per_m,
        lc,
        lt,
    );
    let want_c = hand_matrix(
        v.secondary_damping_n_s_per_m,
        v.primary_damping_n_s_per_m,
        lc,
        lt,
    );
    assert_matrix_close(&vm.stiffness, &want_k, "K");
    assert_matrix_close(&vm.damping, &want_c, "C");
    let want_m = [
        v.car_body_mass_kg,
        v.car_body_pitch_inertia_kg_m2,
        v.bogie_mass_kg,
        v.bogie_pitch_inertia_kg_m2,
        v.bogie_mass_kg,
        v.bogie_pitch_inertia_kg_m2,
        v.wheelset_mass_kg,
        v.wheelset_mass_kg,
        v.wheelset_mass_kg,
        v.wheelset_mass_kg,
    ];
    for (i, w) in want_m.iter().enumerate() {
        assert_eq!(vm.mass[i], *w, "mass[{i}]");
        let wg = if matches!(i, 1 | 3 | 5) { 0.0 } else { w * g };
        assert!(
            (vm.gravity[i] - wg).abs() <= 1e-12 * wg.abs(),
            "gravity[{i}]"
        );
    }
    // Wheel offsets behind the leading wheelset: a = (0, 2l_t, 2l_c, 2l_c + 2l_t)
    // (docs/model.md §2), wheel dofs 6..9 front to rear. 1e-12 m: sums of two lengths.
    let want_a = [0.0, 2.0 * lt, 2.0 * lc, 2.0 * lc + 2.0 * lt];
    for (j, w) in vm.wheels.iter().enumerate() {
        assert_eq!(w.dof, 6 + j, "wheel {j} dof");
        assert!(
            (w.offset_m - want_a[j]).abs() < 1e-12,
            "wheel {j} offset {} m, expected {}",
            w.offset_m,
            want_a[j]
        );
    }
    // P0 = (M_c + 2 M_t + 4 M_w) g / 8 = 48.68 kN for the CRH2 trailer (docs/model.md §1).
    let p0 = (v.car_body_mass_kg + 2.0 * v.bogie_mass_kg + 4.0 * v.wheelset_mass_kg) * g / 8.0;
    let got = vm.nominal_wheel_load();
    assert!(((got - p0) / p0).abs() < 1e-12, "P0 {got} N, expected {p0}");
    assert!(
        (p0 - 48_680.0).abs() < 10.0,
        "P0 = {p0} N, expected ≈ 48.68 kN"
    );
    // Symmetry of K and C (spring elements give symmetric matrices): exactly.
    assert_eq!(vm.stiffness, vm.stiffness.transpose(), "K symmetric");
    assert_eq!(vm.damping, vm.damping.transpose(), "C symmetric");
}

#[test]
fn two_car_train_is_two_independent_cars() {
    // Two cars without couplers: K is block-diagonal with two copies of the single-car K, and the
    // second car's wheels sit car_spacing behind the first car's (docs/model.md §12).
    let v = Vehicle {
        cars: 2,
        car_spacing_m: 25.0,
        ..Vehicle::default()
    };
    let vm = VehicleModel::assemble(&v, 9.81);
    let one = VehicleModel::assemble(&Vehicle::default(), 9.81);
    for i in 0..20 {
        for j in 0..20 {
            let want = if i / 10 == j / 10 {
                one.stiffness[(i % 10, j % 10)]
            } else {
                0.0
            };
            assert_eq!(vm.stiffness[(i, j)], want, "K[{i},{j}]");
        }
    }
    for j in 0..4 {
        let d = vm.wheels[4 + j].offset_m - vm.wheels[j].offset_m;
        assert!((d - 25.0).abs() < 1e-12, "car 2 wheel {j} offset diff {d}");
    }
}

/// The four-lane evaluation used under the wheels gives the bits of the one-position
/// evaluation (same arithmetic), and both match `a sin(kπx/l)` to 1e-12 of the amplitude: the
/// rotation recurrence's rounding grows like k·ε (≤ 256·2.2e-16 ≈ 6e-14 between anchors), and
/// the reference's own argument kπx/l reaches 1.3e3 rad, whose rounding is ~2e-13; a position
/// off the beam, or NaN for an unused lane, reads as zero.
#[test]
fn lane_evaluation_matches_single_positions_and_closed_form() {
    use slabtrack::model::beam::SineModes;
    let beam = SineModes::new(100.0, 60.64, 6.62e6, 400);
    let xs = [0.0, 37.3, 99.99, 120.0];
    let mut lanes = vec![[0.0; 4]; beam.count];
    beam.eval_lanes(xs, &mut lanes);
    for (w, &x) in xs.iter().enumerate() {
        let single = beam.eval(x);
        for k in 0..beam.count {
            assert_eq!(
                lanes[k][w].to_bits(),
                single[k].to_bits(),
                "x {x} mode {}",
                k + 1
            );
            let exact = if (0.0..=beam.length_m).contains(&x) {
                beam.amplitude() * ((k + 1) as f64 * std::f64::consts::PI * x / beam.length_m).sin()
            } else {
                0.0
            };
            let err = (lanes[k][w] - exact).abs() / beam.amplitude();
            assert!(err <= 1e-12, "x {x} mode {}: {err:e}", k + 1);
        }
    }
    let mut nan_lane = vec![[1.0; 4]; 3];
    beam.eval_lanes([f64::NAN, 1.0, 2.0, 3.0], &mut nan_lane);
    assert!(nan_lane.iter().all(|l| l[0] == 0.0));
}
