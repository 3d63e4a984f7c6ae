//! CA mortar treatments (docs/model.md §6): `discrete` → `continuous` as Δl → 0 (rate 2 intact by
//! the midpoint rule, rate 1 when a defect edge cuts a unit) on the assembled stiffness and on a
//! static deflection; zero-length and factor-1 defects equal the intact track; the continuous
//! quadrature is converged; `discrete`/`continuous` on a rigid base equal `traditional`.

use nalgebra::DMatrix;
use slabtrack::model::contact::Hertz;
use slabtrack::model::mortar::MortarLayer;
use slabtrack::model::track::{Layer, ModeCounts, TrackModel};
use slabtrack::params::{Auto, Base, Defect, IrregularitySource, MortarModel, Track};
use slabtrack::solve::equilibrium::static_equilibrium;
use slabtrack::solve::prepare;
use slabtrack::RunParams;

const COUNTS: ModeCounts = ModeCounts {
    rail: 20,
    slab: 6,
    support: 20,
};

/// Two full slabs (12.9 m), so every slab has length L_s and Δl = L_s/m0 divides it exactly.
fn track(model: MortarModel, defects: Vec<Defect>) -> Track {
    let mut t = Track {
        length_m: 12.9,
        ..Track::default()
    };
    t.mortar.model = model;
    t.defects = defects;
    t
}

fn frob(a: &DMatrix<f64>) -> f64 {
    a.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// A defect from L_s/3 to 2L_s/3 of the first slab: with m0 = 2^j units its edges sit a third
/// of a unit inside a unit for every j, so the unit-centre rule mis-assigns h/3 at each edge
/// (the sign alternates with j but the magnitude is exactly ∝ h): first-order error.
fn third_defect() -> Vec<Defect> {
    let ls = 6.45;
    vec![Defect {
        start_m: ls / 3.0,
        length_m: ls / 3.0,
        stiffness_factor: 0.0,
        damping_factor: 0.0,
    }]
}

fn sci(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.3e}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn observed_rates(errs: &[f64]) -> Vec<f64> {
    errs.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

/// Static response (rail, slab) at x under a unit-free 50 kN point load at x on the rail.
fn static_response(tm: &TrackModel, x: f64) -> (f64, f64) {
    let st =
        static_equilibrium(None, &Hertz::for_wheel_radius(0.43), tm, &[x], &[5e4]).expect("static");
    let u = st.track.as_slice();
    (
        tm.probe(Layer::Rail, x).read(u),
        tm.probe(Layer::Slab, x).read(u),
    )
}

#[test]
fn discrete_converges_to_continuous_with_rate_two_intact_and_one_with_defect() {
    let ls = 6.45;
    let m0s = [64usize, 128, 256, 512, 1024];
    for (name, defects, want_rate) in [
        ("intact", Vec::new(), 2.0),
        ("defect L/3..2L/3", third_defect(), 1.0),
    ] {
        let kc = TrackModel::assemble(
            &track(MortarModel::Continuous, defects.clone()),
            COUNTS,
            0.1,
        )
        .expect("continuous");
        let mut t0 = track(MortarModel::Continuous, defects.clone());
        t0.mortar.stiffness_n_per_m2 = 0.0;
        t0.mortar.damping_n_s_per_m2 = 0.0;
        let k0 = TrackModel::assemble(&t0, COUNTS, 0.1).expect("no mortar");
        let mortar_norm = frob(&(&kc.stiffness - &k0.stiffness));
        let x_load = 3.0; // inside the defect
        let (rc, sc) = static_response(&kc, x_load);
        let mut k_err = Vec::new();
        let mut r_err = Vec::new();
        let mut s_err = Vec::new();
        for &m0 in &m0s {
            let kd = TrackModel::assemble(
                &track(MortarModel::Discrete, defects.clone()),
                COUNTS,
                ls / m0 as f64,
            )
            .expect("discrete");
            assert_eq!(kd.mortar_points[0].len(), m0, "m0 = round(L/Δl)");
            k_err.push(frob(&(&kd.stiffness - &kc.stiffness)) / mortar_norm);
            let (rd, sd) = static_response(&kd, x_load);
            r_err.push(((rd - rc) / rc).abs());
            s_err.push(((sd - sc) / sc).abs());
        }
        let (rk, rr, rs) = (
            observed_rates(&k_err),
            observed_rates(&r_err),
            observed_rates(&s_err),
        );
        eprintln!(
            "{name}: ‖K_d − K_c‖/‖K_mortar‖ = {}, rates {rk:.3?}",
            sci(&k_err)
        );
        eprintln!(
            "{name}: rail static deflection rel. error {}, rates {rr:.3?}",
            sci(&r_err)
        );
        eprintln!(
            "{name}: slab static deflection rel. error {}, rates {rs:.3?}",
            sci(&s_err)
        );
        // Asymptotic rate over the finest three halvings, ±0.15 (the next-order term at the
        // coarsest level is still visible; the intact midpoint error has no lower-order part).
        for (what, rates) in [("K", &rk), ("rail", &rr), ("slab", &rs)] {
            for r in &rates[1..] {
                assert!(
                    (r - want_rate).abs() < 0.15,
                    "{name}, {what}: observed rate {r:.3}, expected {want_rate} (all: {rates:.3?})"
                );
            }
        }
    }
}

fn assert_rel_close(a: &DMatrix<f64>, b: &DMatrix<f64>, tol: f64, what: &str) {
    let d = frob(&(a - b)) / frob(b);
    assert!(
        d <= tol,
        "{what}: relative Frobenius difference {d:e} > {tol:e}"
    );
}

#[test]
fn zero_length_and_factor_one_defects_equal_intact() {
    let zero = vec![Defect {
        start_m: 5.123,
        length_m: 0.0,
        stiffness_factor: 0.0,
        damping_factor: 0.0,
    }];
    let ones = vec![Defect {
        start_m: 5.5, // spans the slab joint at 6.45 m
        length_m: 1.95,
        stiffness_factor: 1.0,
        damping_factor: 1.0,
    }];
    for defects in [zero, ones] {
        // Discrete: the same unit centres with factor 1 ⇒ bit-identical matrices.
        let a =
            TrackModel::assemble(&track(MortarModel::Discrete, Vec::new()), COUNTS, 0.05).unwrap();
        let b = TrackModel::assemble(&track(MortarModel::Discrete, defects.clone()), COUNTS, 0.05)
            .unwrap();
        assert_eq!(a.stiffness, b.stiffness, "discrete K, defects {defects:?}");
        assert_eq!(a.damping, b.damping, "discrete C, defects {defects:?}");
        // Continuous: the defect edges add quadrature cuts, so the points differ; the integral
        // is the same to rounding (quadrature exact to ~1e-15): 1e-12.
        let a = TrackModel::assemble(&track(MortarModel::Continuous, Vec::new()), COUNTS, 0.05)
            .unwrap();
        let b = TrackModel::assemble(
            &track(MortarModel::Continuous, defects.clone()),
            COUNTS,
            0.05,
        )
        .unwrap();
        assert_rel_close(&b.stiffness, &a.stiffness, 1e-12, "continuous K");
        assert_rel_close(&b.damping, &a.damping, 1e-12, "continuous C");
    }
}

/// The mortar block Σ_p w_p (b_p b_pᵀ) of one layer with quadrature points from
/// `MortarLayer::continuous(…, panel)`, assembled here from the mode shapes (b_p = slab modes at
/// x_p, minus support modes at x_p).
fn mortar_block(tm: &TrackModel, layer: &MortarLayer, panel: f64) -> DMatrix<f64> {
    let n = tm.dof();
    let sup = tm.support.as_ref().expect("support layer");
    let mut k = DMatrix::zeros(n, n);
    for s in &tm.slabs {
        let ns = s.modes.count();
        for p in layer.continuous(s.start_m, s.modes.length_m, panel) {
            let mut idx = Vec::new();
            let mut val = Vec::new();
            for j in 0..ns {
                idx.push(s.dof0 + j);
                val.push(s.modes.shape(j, p.x_m - s.start_m));
            }
            for (j, w) in sup.eval(p.x_m).iter().enumerate() {
                idx.push(tm.support_dof0 + j);
                val.push(-w);
            }
            for (a, &i) in idx.iter().enumerate() {
                for (b, &j) in idx.iter().enumerate() {
                    k[(i, j)] += p.stiffness_n_per_m * val[a] * val[b];
                }
            }
        }
    }
    k
}

#[test]
fn continuous_quadrature_is_converged() {
    // Engine's continuous mortar stiffness (K_continuous − K_without_mortar) against the same
    // integral assembled here with much finer panels (0.05 m and 0.025 m; the products of the
    // slab and support modes have wavenumbers ≤ 7 rad/m, so 16-point GL per 0.05 m panel is exact
    // to rounding). Both differences must be < 1e-12 relative (docs/model.md §6: exact to 1e-12).
    let defects = third_defect();
    let t = track(MortarModel::Continuous, defects.clone());
    let kc = TrackModel::assemble(&t, COUNTS, 0.1).unwrap();
    let mut t0 = t.clone();
    t0.mortar.stiffness_n_per_m2 = 0.0;
    t0.mortar.damping_n_s_per_m2 = 0.0;
    let k0 = TrackModel::assemble(&t0, COUNTS, 0.1).unwrap();
    let engine = &kc.stiffness - &k0.stiffness;
    let layer = MortarLayer {
        stiffness_n_per_m2: t.mortar.stiffness_n_per_m2,
        damping_n_s_per_m2: t.mortar.damping_n_s_per_m2,
        defects: &defects,
    };
    let fine = mortar_block(&kc, &layer, 0.05);
    let finer = mortar_block(&kc, &layer, 0.025);
    let d_fine = frob(&(&fine - &finer)) / frob(&finer);
    let d_engine = frob(&(&engine - &finer)) / frob(&finer);
    eprintln!(
        "continuous quadrature: panel 0.05 vs 0.025 {d_fine:.2e}, engine vs 0.025 {d_engine:.2e}"
    );
    assert!(d_fine < 1e-12, "panel halving changes K by {d_fine:e}");
    assert!(
        d_engine < 1e-12,
        "engine continuous K vs fine quadrature {d_engine:e}"
    );
}

/// Short full run on a rigid base (no support layer).
/// A short run on a rigid base with Zhai's method at Δt = 1e-4 s pinned: the mortar models'
/// equality is checked on the same discrete operator (the split scheme propagates the
/// traditional model's diagonal mortar in closed form but integrates the continuous model's
/// mortar block as a coupling, so there the two differ by that scheme's splitting error, not
/// by rounding: at 1e-4 s from 1e-5 of the peak (car body) to 1.5e-2 (slab acceleration),
/// falling 4× per halving of Δt, see the last test).
fn rigid_params(model: MortarModel, base: Base) -> RunParams {
    let mut p = RunParams::default();
    p.run.integrator = slabtrack::params::Integrator::Zhai;
    p.run.dt_s = Auto::Value(1e-4);
    p.run.modes.support = Auto::Value(200);
    p.track.length_m = 40.0;
    p.track.mortar.model = model;
    p.track.support.base = base;
    p.irregularity.source = IrregularitySource::GermanLow;
    p.run.modes.rail = Auto::Value(80);
    p.run.modes.slab = Auto::Value(10);
    p.run.start_rear_wheel_m = 5.0;
    p.run.end_front_wheel_m = 35.0;
    p.run.window_front_wheel_m = [27.0, 35.0];
    p.run.observe_at_m = Some(vec![20.0]);
    p
}

/// Per channel: max_t |a − b| / peak |b|.
fn channel_differences(
    a: &slabtrack::solve::RunOutput,
    b: &slabtrack::solve::RunOutput,
) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    for cb in &b.histories.channels {
        let ca = a.histories.channel(&cb.name).expect("same channels");
        let peak = cb.values.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let d = ca
            .values
            .iter()
            .zip(&cb.values)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / peak;
        out.push((cb.name.clone(), d));
    }
    out
}

/// Per channel of the first of three refinement levels' [`channel_differences`], its
/// difference at each level (printed with the ratios of successive levels).
fn halvings(diffs: &[Vec<(String, f64)>]) -> Vec<(String, [f64; 3])> {
    let at = |k: usize, name: &str| diffs[k].iter().find(|(n, _)| n == name).unwrap().1;
    diffs[0]
        .iter()
        .map(|(name, d0)| {
            let (d1, d2) = (at(1, name), at(2, name));
            eprintln!(
                "  {name}: {d0:.3e} → {d1:.3e} → {d2:.3e} (ratios {:.2}, {:.2})",
                d0 / d1,
                d1 / d2
            );
            (name.clone(), [*d0, d1, d2])
        })
        .collect()
}

#[test]
fn discrete_and_continuous_on_rigid_base_equal_traditional() {
    let run = |mortar, base| {
        let spec = rigid_params(mortar, base).resolve().unwrap();
        prepare(&spec).unwrap().run().unwrap()
    };
    let trad = run(MortarModel::Traditional, Base::Rigid);
    // Continuous on a rigid base is the same integral as the diagonal Zhai–Sun form (the
    // free–free modes are orthogonal, ∫X_m X_n = L δ_mn), computed by exact quadrature: the runs
    // differ by rounding amplified by the integration; 1e-9 relative to each channel's peak.
    let cont = run(MortarModel::Continuous, Base::Rigid);
    eprintln!("continuous (rigid base) vs traditional:");
    for (ch, d) in channel_differences(&cont, &trad) {
        eprintln!("  {ch}: max |diff| / peak = {d:.3e}");
        assert!(
            d < 1e-9,
            "continuous vs traditional: {ch} differs by {d:e} of its peak"
        );
    }
    // Discrete with Δl: the midpoint rule on ∫X_m X_n, relative error ≈ (β Δl)²/24 per slab
    // mode (≈ 5e-5 for the stiffest of NMS = 10 at the paper's Δl = v Δt = 8.3 mm, far less on
    // the modes that carry the vehicle and rail responses). Measured at Δl = vΔt, vΔt/2, vΔt/4:
    // every channel's difference must fall ≈ 4× per halving (second order: it *is* the
    // discretisation, not a physics difference), vehicle and rail channels must already be
    // within docs/validation.md §4's 1e-5 at Δl = vΔt, and all channels at vΔt/4.
    let dl = rigid_params(MortarModel::Discrete, Base::Rigid)
        .run
        .speed_m_s()
        * 1e-4;
    let mut diffs = Vec::new();
    for f in [1.0, 0.5, 0.25] {
        let mut p = rigid_params(MortarModel::Discrete, Base::Rigid);
        p.track.mortar.unit_length_m = Auto::Value(dl * f);
        let disc = prepare(&p.resolve().unwrap()).unwrap().run().unwrap();
        eprintln!(
            "discrete (rigid base, Δl = {:.4e} m) vs traditional:",
            dl * f
        );
        diffs.push(channel_differences(&disc, &trad));
    }
    for (name, [d0, d1, d2]) in halvings(&diffs) {
        let (r1, r2) = (d0 / d1, d1 / d2);
        // Ratio 4 ± 0.6: second-order, the O(Δl⁴) term and the rounding floor (~1e-13) aside.
        assert!(
            (3.4..=4.6).contains(&r1) && (3.4..=4.6).contains(&r2),
            "{name}: discrete − traditional must fall 4× per Δl halving: ratios {r1:.2}, {r2:.2}"
        );
        assert!(
            d2 < 1e-5,
            "{name}: discrete (Δl = vΔt/4) vs traditional {d2:e} > 1e-5"
        );
        if !name.starts_with("slab_") {
            assert!(
                d0 < 1e-5,
                "{name}: discrete (Δl = vΔt) vs traditional {d0:e} > 1e-5"
            );
        }
    }
}

/// Under the split scheme the traditional model's mortar is part of each slab mode's own
/// diagonal (propagated in closed form), while the continuous model's mortar block is a
/// coupling (explicit): the same equations, split differently. Their difference is then the
/// scheme's splitting error and must vanish at the scheme's order as Δt falls: measured at
/// Δt = 1e-4, 5e-5 and 2.5e-5 s, each channel's difference (max over time / peak) must fall
/// 4× per halving (second order; band 3–5.5 for the higher-order terms; measured 4.0–4.8), so
/// the 1e-5 (car body) to 1.5e-2 (slab acceleration) of a peak at 1e-4 s is the time
/// discretisation, not a difference in the model.
#[test]
fn continuous_on_rigid_base_meets_traditional_under_split_at_second_order() {
    let run = |model: MortarModel, dt: f64| {
        let mut p = rigid_params(model, Base::Rigid);
        p.run.integrator = slabtrack::params::Integrator::Split;
        p.run.dt_s = Auto::Value(dt);
        prepare(&p.resolve().unwrap()).unwrap().run().unwrap()
    };
    let diffs: Vec<Vec<(String, f64)>> = [1e-4, 5e-5, 2.5e-5]
        .iter()
        .map(|&dt| {
            channel_differences(
                &run(MortarModel::Continuous, dt),
                &run(MortarModel::Traditional, dt),
            )
        })
        .collect();
    for (name, [d0, d1, d2]) in halvings(&diffs) {
        let (r1, r2) = (d0 / d1, d1 / d2);
        assert!(
            (3.0..=5.5).contains(&r1) && (3.0..=5.5).contains(&r2),
            "{name}: continuous − traditional under split must fall 4× per Δt halving: \
             ratios {r1:.2}, {r2:.2}"
        );
    }
}

/// A 40 m track on the support layer with a fully deteriorated defect of `length_m` centred at
/// 20.0137 m (observed at 20 m; off every slab end and unit boundary, so that no Δl places the
/// edges exactly), the split scheme at a fixed Δt = 9e-5 s.
fn defect_params(model: MortarModel, length_m: f64, unit_m: Option<f64>) -> RunParams {
    let mut p = rigid_params(model, Base::SupportLayer);
    p.run.integrator = slabtrack::params::Integrator::Split;
    p.run.dt_s = Auto::Value(9e-5);
    p.run.modes.support = Auto::Value(80);
    if let Some(dl) = unit_m {
        p.track.mortar.unit_length_m = Auto::Value(dl);
    }
    p.track.defects = vec![Defect {
        start_m: 20.0137 - 0.5 * length_m,
        length_m,
        stiffness_factor: 0.0,
        damping_factor: 0.0,
    }];
    p
}

/// The defect's response from the exact mortar integral changes smoothly with the defect's
/// length, and the paper's discrete springs converge to it as Δl falls:
/// * continuous, lengths 1.300, 1.302, 1.304 m: the two 2 mm differences of the support and
///   slab displacement peaks under the defect agree to 20 % (locally linear; measured within
///   8 %). The discrete model's response is a staircase instead: a unit lies wholly inside or
///   outside the defect, so at Δl = 8 mm the peak stays put for some 2 mm steps and then
///   jumps by about four steps' worth;
/// * discrete at Δl = 8, 2, 0.5 and 0.1 mm: the same peaks approach the continuous ones, within the
///   first-order bound of their edges' misplacement (below).
#[test]
fn continuous_defect_is_smooth_in_length_and_the_discrete_limit() {
    let peaks = |p: RunParams| {
        let m = prepare(&p.resolve().unwrap())
            .unwrap()
            .run()
            .unwrap()
            .metrics;
        [m["support_disp_at_20m_peak"], m["slab_disp_at_20m_peak"]]
    };
    let cont =
        [1.300, 1.302, 1.304].map(|l| peaks(defect_params(MortarModel::Continuous, l, None)));
    for (k, ((p0, p1), p2)) in cont[0].iter().zip(&cont[1]).zip(&cont[2]).enumerate() {
        let (d1, d2) = (p1 - p0, p2 - p1);
        eprintln!("continuous, channel {k}: 2 mm differences {d1:.4e}, {d2:.4e}");
        assert!(
            (d1 - d2).abs() <= 0.2 * d1.abs().max(d2.abs()) && d1 * d2 > 0.0,
            "channel {k}: differences {d1:e}, {d2:e} are not locally linear"
        );
    }
    // A unit counts by its centre, so each edge of the discrete defect lies within w/2 of the
    // true one (w ≈ Δl, the unit's width): the peaks may be off by at most about w times their
    // slope in the defect's length (from the differences above; ×2 for the two edges' unequal
    // pull and the slope's variation), plus 1e-4 of the peak for the quadrature of the intact
    // mortar (second order in Δl) and the time step's sampling.
    for dl in [8e-3, 2e-3, 5e-4, 1e-4] {
        let disc = peaks(defect_params(MortarModel::Discrete, 1.3, Some(dl)));
        for k in 0..2 {
            let slope = (cont[2][k] - cont[0][k]).abs() / 4e-3;
            let bound = 2.0 * dl * slope + 1e-4 * cont[0][k].abs();
            let e = (disc[k] - cont[0][k]).abs();
            eprintln!(
                "discrete Δl = {dl:e} m, channel {k}: {:.2e} off the exact integral (bound {:.2e})",
                e / cont[0][k].abs(),
                bound / cont[0][k].abs()
            );
            assert!(
                e <= bound,
                "Δl = {dl}: channel {k} is {e:e} off (bound {bound:e})"
            );
        }
    }
}
