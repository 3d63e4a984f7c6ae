//! Track assembly (docs/model.md §5–7): the assembled K and C equal the straightforward
//! spring-by-spring formula `K = diag(bending, subgrade) + Σ_p k_p b_p b_pᵀ`, with `b_p` the upper
//! body's mode values minus the lower body's at each mortar point and each fastener, evaluated here
//! point by point with no reuse between slabs. The engine assembles the fasteners block by block
//! and reuses mode values between slabs of the same layout; this checks both against the formula on
//! a track with a cut last slab, a defect across a slab joint (damping not proportional to
//! stiffness there) and an intact slab that shares its layout with the defective ones.

use nalgebra::DMatrix;
use slabtrack::model::mortar::MortarLayer;
use slabtrack::model::track::{ModeCounts, TrackModel};
use slabtrack::params::{Base, Defect, MortarModel, Track};

const COUNTS: ModeCounts = ModeCounts {
    rail: 24,
    slab: 6,
    support: 18,
};

/// Three full slabs (19.35 m) and a last slab cut to 3.65 m; a defect from 5.5 to 7.45 m spans
/// the joint of slabs 1 and 2 with unequal factors.
fn track(model: MortarModel, base: Base) -> Track {
    let mut t = Track {
        length_m: 23.0,
        ..Track::default()
    };
    t.mortar.model = model;
    t.support.base = base;
    t.defects = vec![Defect {
        start_m: 5.5,
        length_m: 1.95,
        stiffness_factor: 0.3,
        damping_factor: 0.6,
    }];
    t
}

/// `Σ w b bᵀ` added to `m` at the coordinates `idx`.
fn add_outer(m: &mut DMatrix<f64>, idx: &[usize], b: &[f64], w: f64) {
    for (a, &i) in idx.iter().enumerate() {
        for (c, &j) in idx.iter().enumerate() {
            m[(i, j)] += w * b[a] * b[c];
        }
    }
}

/// The spring-by-spring K and C (and the same without the fastener layer).
fn reference(tm: &TrackModel, t: &Track) -> [DMatrix<f64>; 4] {
    let n = tm.dof();
    let (mut k, mut c) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
    for i in 0..tm.rail.count {
        k[(i, i)] = tm.rail.bending_omega2(i + 1);
    }
    for s in &tm.slabs {
        for j in 0..s.modes.count() {
            k[(s.dof0 + j, s.dof0 + j)] = s.modes.mass_kg * s.modes.omega2(j);
        }
    }
    if let Some(sup) = &tm.support {
        let m = t.support.mass_per_m_kg;
        for j in 0..sup.count {
            let d = tm.support_dof0 + j;
            k[(d, d)] = sup.bending_omega2(j + 1) + t.support.subgrade_stiffness_n_per_m2 / m;
            c[(d, d)] = t.support.subgrade_damping_n_s_per_m2 / m;
        }
    }
    for (s, points) in tm.slabs.iter().zip(&tm.mortar_points) {
        for p in points {
            let mut idx: Vec<usize> = (0..s.modes.count()).map(|j| s.dof0 + j).collect();
            let mut b: Vec<f64> = (0..s.modes.count())
                .map(|j| s.modes.shape(j, p.x_m - s.start_m))
                .collect();
            if let Some(sup) = &tm.support {
                idx.extend((0..sup.count).map(|j| tm.support_dof0 + j));
                b.extend(sup.eval(p.x_m).iter().map(|w| -w));
            }
            add_outer(&mut k, &idx, &b, p.stiffness_n_per_m);
            add_outer(&mut c, &idx, &b, p.damping_n_s_per_m);
        }
    }
    let (k0, c0) = (k.clone(), c.clone());
    for f in &tm.fasteners {
        let s = &tm.slabs[f.slab];
        let mut idx: Vec<usize> = (0..tm.rail.count).collect();
        let mut b = tm.rail.eval(f.x_m);
        idx.extend((0..s.modes.count()).map(|j| s.dof0 + j));
        b.extend((0..s.modes.count()).map(|j| -s.modes.shape(j, f.x_m - s.start_m)));
        add_outer(&mut k, &idx, &b, t.fastener.stiffness_n_per_m);
        add_outer(&mut c, &idx, &b, t.fastener.damping_n_s_per_m);
    }
    [k, c, k0, c0]
}

/// `max_ij |a_ij − r_ij| / sqrt(r_ii r_jj)`. Every term of K and C is a positive-weighted sum of
/// `b_i b_j`, so by Cauchy–Schwarz the sum of the terms' magnitudes is at most `sqrt(r_ii r_jj)`:
/// two summation orders differ by about (terms) · ε of it, here < 1e-13.
fn scaled_difference(a: &DMatrix<f64>, r: &DMatrix<f64>) -> f64 {
    let mut worst: f64 = 0.0;
    for i in 0..r.nrows() {
        for j in 0..r.ncols() {
            let scale = (r[(i, i)] * r[(j, j)]).sqrt();
            worst = worst.max((a[(i, j)] - r[(i, j)]).abs() / scale);
        }
    }
    worst
}

#[test]
fn assembly_equals_spring_by_spring_formula() {
    for (model, base) in [
        (MortarModel::Discrete, Base::SupportLayer),
        (MortarModel::Continuous, Base::SupportLayer),
        (MortarModel::Discrete, Base::Rigid),
    ] {
        let t = track(model, base);
        let tm = TrackModel::assemble(&t, COUNTS, 0.05).expect("assemble");
        assert_eq!(tm.slabs.len(), 4, "three full slabs and a cut one");
        assert_eq!(
            tm.slabs[3].modes.count(),
            4,
            "2 + round(4 · 3.65/6.45) modes"
        );
        if model == MortarModel::Discrete {
            // The points are the paper's unit centres (checked against the layer directly).
            let layer = MortarLayer {
                stiffness_n_per_m2: t.mortar.stiffness_n_per_m2,
                damping_n_s_per_m2: t.mortar.damping_n_s_per_m2,
                defects: &t.defects,
            };
            for (s, points) in tm.slabs.iter().zip(&tm.mortar_points) {
                assert_eq!(points, &layer.discrete(s.start_m, s.modes.length_m, 0.05));
            }
        }
        let want = reference(&tm, &t);
        for ((g, w), what) in [&tm.stiffness, &tm.damping]
            .iter()
            .zip(&want)
            .zip(["K", "C"])
        {
            let d = scaled_difference(g, w);
            eprintln!("{model:?} on {base:?}: {what} scaled difference {d:.2e}");
            assert!(d < 1e-12, "{model:?} on {base:?}: {what} differs by {d:e}");
        }
        // Each slab's own mortar blocks: the reference's fastener-free K₀ and C₀ on the slab's
        // coordinates, less the slab's bending diagonal (C₀ has none).
        for (si, s) in tm.slabs.iter().enumerate() {
            let ns = s.modes.count();
            for (e, (w, what)) in [(&want[2], "K"), (&want[3], "C")].into_iter().enumerate() {
                let block = DMatrix::from_fn(ns, ns, |i, j| {
                    let bending = if e == 0 && i == j {
                        s.modes.mass_kg * s.modes.omega2(i)
                    } else {
                        0.0
                    };
                    w[(s.dof0 + i, s.dof0 + j)] - bending
                });
                let d = scaled_difference(&tm.slab_mortar[si][e], &block);
                assert!(
                    d < 1e-12,
                    "{model:?} on {base:?}: slab {si} mortar {what} differs by {d:e}"
                );
            }
        }
    }
}

/// A run on the structured operator above `DENSE_ASSEMBLY_DOF` track coordinates forms no
/// dense K or C (2 × 8n² bytes: what made memory grow with the square of the track length),
/// the dense operator cannot be built from that preparation and says how to get it, and the
/// run integrates. A 100 m track with 3 700 rail modes (4 070
/// coordinates), the front wheel ending 3 m after its start.
#[test]
fn a_large_structured_run_keeps_no_dense_matrices() {
    use slabtrack::params::{Auto, IrregularitySource, TrackOperator};
    use slabtrack::solve::equilibrium::ITERATIVE_DOF;
    use slabtrack::solve::track_operator::TrackForces;
    let mut p = slabtrack::RunParams::default();
    p.irregularity.source = IrregularitySource::None;
    p.run.modes.rail = Auto::Value(3700);
    p.run.start_rear_wheel_m = 40.0;
    p.run.end_front_wheel_m = p.run.start_rear_wheel_m + p.wheel_span_m() + 3.0;
    p.run.window_front_wheel_m = [p.run.end_front_wheel_m - 2.0, p.run.end_front_wheel_m];
    let prepared = slabtrack::solve::prepare(&p.resolve().unwrap()).expect("prepare");
    let track = &prepared.track;
    assert!(track.dof() > ITERATIVE_DOF, "{} coordinates", track.dof());
    assert!(!track.has_dense());
    assert_eq!(track.stiffness.len() + track.damping.len(), 0);
    let Err(err) = TrackForces::new(TrackOperator::Dense, track) else {
        panic!("the dense operator is refused on a released track")
    };
    let err = err.to_string();
    assert!(err.contains("run.track_operator"), "{err}");
    let out = prepared
        .run_observing(slabtrack::solve::Observe::default())
        .expect("run");
    assert!(out.metrics.values().all(|m| m.is_finite()));
    // Started in static equilibrium on a smooth rail: the contact force stays at the static
    // wheel load within a few per cent (a wrong static start would ring at the Hertz
    // contact's frequency).
    let factor = out.metrics["contact_force_dynamic_factor"];
    assert!((factor - 1.0).abs() < 0.03, "dynamic factor {factor}");
}
