//! A track above the dense size (`DENSE_ASSEMBLY_DOF` coordinates): a structured run assembles
//! no dense K and C there, and builds its operator from the track's structured pieces (the
//! support block's mortar part from the mortar points' cosine sums, the grid's checks by seeded
//! probes). That operator must equal the one built from K and the dense matrices' own forces,
//! and a run on it the run on the operator built from K.

use slabtrack::model::track::{Matrices, TrackModel, DENSE_ASSEMBLY_DOF};
use slabtrack::params::TrackOperator;
use slabtrack::solve::equilibrium::{static_equilibrium_for, StaticSolve};
use slabtrack::solve::prepare;
use slabtrack::solve::track_operator::TrackForces;
use slabtrack::RunParams;

/// 450 m of the paper's track at the default numerics (4 300 coordinates: just above the dense
/// size) with a 1.95 m defect whose stiffness and damping factors differ (so the mortar
/// damping is not proportional and both support-block parts have rank), German irregularity,
/// the run ending at 40 m.
fn params() -> RunParams {
    let v = serde_json::json!({
        "track": {
            "length_m": 450,
            "defects": [{ "start_m": 20.0, "length_m": 1.95,
                          "stiffness_factor": 0.3, "damping_factor": 0.6 }]
        },
        "irregularity": { "source": "german_low", "seed": 1 },
        "run": { "end_front_wheel_m": 40.0, "window_front_wheel_m": [25.0, 40.0],
                 "observe_at_m": [20.9, 30.0] }
    });
    RunParams::from_overrides(v, "test").expect("valid test parameters")
}

/// The seeded state `(u, v)` number `k`: displacements of 1e-4 and velocities of 1e-2 in
/// every coordinate (the scale of a run's), uniform in sign and size.
fn state(n: usize, k: u64) -> (Vec<f64>, Vec<f64>) {
    let mut uniform = slabtrack::numerics::lanczos::seeded_uniform(100 + k);
    let u = (0..n).map(|_| 2e-4 * uniform()).collect();
    let v = (0..n).map(|_| 2e-2 * uniform()).collect();
    (u, v)
}

/// Largest |a − b| over `range`, relative to the largest |b| there.
fn rel(a: &[f64], b: &[f64], range: std::ops::Range<usize>) -> f64 {
    let scale = b[range.clone()].iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let worst = a[range.clone()]
        .iter()
        .zip(&b[range])
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    worst / scale
}

/// The structured operator built without K gives the dense matrices' `K u + C v` to 1e-9 of
/// the largest force (the operator's stated equality with the dense path; rounding is ~1e-13),
/// over the whole vector and over the support rows alone (whose mortar part it now takes from
/// the cosine sums, so a wrong Gram would show there at once), equals the operator built from
/// K to the same bound with the same low-rank sizes, and its probes are the dense block's
/// products.
#[test]
fn structured_operator_without_dense_matrices_equals_the_one_from_them() {
    let p = params();
    let prepared_modes = {
        let m = &p.run.modes;
        let count = |a: &slabtrack::params::Auto<usize>| match a {
            slabtrack::params::Auto::Value(n) => *n,
            slabtrack::params::Auto::Auto => unreachable!("the default numerics give counts"),
        };
        slabtrack::model::track::ModeCounts {
            rail: count(&m.rail),
            slab: count(&m.slab),
            support: count(&m.support),
        }
    };
    let dense = TrackModel::assemble_as(&p.track, prepared_modes, 0.05, Matrices::Dense).unwrap();
    let bare =
        TrackModel::assemble_as(&p.track, prepared_modes, 0.05, Matrices::Structured).unwrap();
    let n = dense.dof();
    eprintln!("{n} coordinates, modes {prepared_modes:?}");
    assert!(n > DENSE_ASSEMBLY_DOF, "a track above the dense size");
    assert!(dense.has_dense() && !bare.has_dense());
    assert_eq!(bare.stiffness.len(), 0, "no n × n matrix formed");

    // The probes are the dense slab–support block's products (to rounding of their scale).
    let (nr, sd) = (dense.rail.count, dense.support_dof0);
    assert!(!bare.coupling_probes.is_empty());
    for probe in &bare.coupling_probes {
        for (b, m) in [&dense.stiffness, &dense.damping].into_iter().enumerate() {
            let z = nalgebra::DVector::from_column_slice(&probe.support);
            let want = m.view((nr, sd), (sd - nr, n - sd)) * &z;
            let worst = want
                .iter()
                .zip(&probe.products[b])
                .fold(0.0f64, |w, (x, y)| w.max((x - y).abs()));
            let norm = z.norm();
            assert!(
                worst <= 1e-13 * probe.scale[b] * norm,
                "probe products differ by {worst:e}"
            );
            let largest = m.view((nr, sd), (sd - nr, n - sd)).amax();
            assert_eq!(probe.scale[b], largest, "the block's largest entry");
        }
    }

    let from_k = TrackForces::new(TrackOperator::Structured, &dense).unwrap();
    let without_k = TrackForces::new(TrackOperator::Structured, &bare).unwrap();
    let matrices = TrackForces::new(TrackOperator::Dense, &dense).unwrap();
    let (TrackForces::Structured(a), TrackForces::Structured(b)) = (&from_k, &without_k) else {
        unreachable!("asked for the structured operator")
    };
    let ranks = (a.support_mortar_rank(), b.support_mortar_rank());
    eprintln!(
        "support mortar rank {:?} / {:?}; grid error {:?} / {:?}",
        ranks.0,
        ranks.1,
        a.grid_error(),
        b.grid_error()
    );
    assert_eq!(ranks.0, ranks.1, "the same low-rank parts");
    assert!(ranks.1 .0 > 0 && ranks.1 .1.is_some_and(|c| c > 0));
    assert!(b.grid_error().0 <= 1e-10 && b.grid_error().1 <= 1e-10);
    assert!(
        TrackForces::new(TrackOperator::Dense, &bare)
            .unwrap_err()
            .to_string()
            .contains("run.track_operator"),
        "the dense operator on a track without its matrices is refused naming the field"
    );

    for k in 0..3 {
        let (u, v) = state(n, k);
        let out = |f: &TrackForces| {
            let mut o = vec![0.0; n];
            f.apply(&u, &v, &mut o, &mut f.scratch());
            o
        };
        let (x, y, z) = (out(&without_k), out(&from_k), out(&matrices));
        let d = [rel(&x, &z, 0..n), rel(&x, &z, sd..n), rel(&x, &y, 0..n)];
        eprintln!("state {k}: against K, C {:.2e} (support rows {:.2e}); against the operator from K {:.2e}", d[0], d[1], d[2]);
        assert!(d.iter().all(|&e| e <= 1e-9), "state {k}: {d:?}");
    }
}

/// A run on the track assembled without K gives the run on the operator built from K (the
/// same preparation otherwise) to 1e-9 of every channel's peak from the same static start: the
/// two operators agree to ~1e-14 of the forces, the integration carries such differences at
/// ~1e-11 (measured 5.6e-12), and a missing or misplaced term would show at 1e-3 or above.
/// Each with its own static start (the same conjugate gradients, to a residual of 1e-12 of the
/// load, on either operator) the static states agree to 1e-11 of the largest displacement
/// (measured 6.7e-14) and the runs to the same 1e-9 (measured 5.7e-12). Before a sine-grid
/// series of zeros was taken back exactly (`numerics::sine_grid`), the first product of each
/// solve carried crosstalk into the slab rows, and the static states were 2.3e-5 apart.
#[test]
fn a_run_without_dense_matrices_matches_the_run_from_them() {
    let p = params();
    let fresh = prepare(&p.resolve().unwrap()).unwrap();
    assert!(
        !fresh.track.has_dense(),
        "the run assembled no dense matrices"
    );
    let mut from_k = fresh.clone();
    from_k.track =
        TrackModel::assemble_as(&p.track, fresh.spec.modes(), 0.05, Matrices::Dense).unwrap();
    from_k.forces = TrackForces::new(TrackOperator::Structured, &from_k.track).unwrap();
    let a = fresh.run().unwrap();
    let same_start = from_k.run().unwrap();
    let d = a.histories.max_relative_difference(&same_start.histories);
    eprintln!(
        "{} steps, the same static start: {d:.2e} of a peak",
        fresh.n_steps
    );
    assert!(d <= 1e-9, "differ by {d:e}");
    let wheel_x: Vec<f64> = fresh
        .spec
        .wheel_offsets_m()
        .iter()
        .map(|a| fresh.spec.front_start_m() - a)
        .collect();
    from_k.static_state = static_equilibrium_for(
        fresh.vehicle.as_ref(),
        &fresh.hertz,
        &from_k.track,
        &from_k.forces,
        &wheel_x,
        &[],
        StaticSolve::Iterative,
    )
    .unwrap();
    let own_start = from_k.run().unwrap();
    let d = a.histories.max_relative_difference(&own_start.histories);
    let ds = (&from_k.static_state.track - &fresh.static_state.track).amax()
        / fresh.static_state.track.amax();
    eprintln!("each with its own static start: {ds:.2e} of the displacement, {d:.2e} of a peak");
    assert!(ds <= 1e-11, "static states differ by {ds:e}");
    assert!(d <= 1e-9, "differ by {d:e}");
}

/// The default resolution keeps its 5 rail modes per metre (3.25 per fastener spacing) and 3
/// support modes per metre to 4 km of track (it capped the rail at 5 000 modes, 2.5 per metre
/// at 2 km), such a count is accepted, and on 2 km (10 000 rail and 6 000 support modes,
/// 19 103 coordinates) the structured operator's grid reproduces the exact point sums to the
/// 1e-10 it requires (probed), with no dense matrix formed.
#[test]
fn the_default_resolution_keeps_its_density_on_2_km() {
    use slabtrack::params::{Auto, Modes, MODES_MAX};
    let mut p = params();
    p.track.length_m = 2000.0;
    let m = Modes::resolving(&p.track);
    assert_eq!(
        (m.rail, m.support),
        (Auto::Value(10_000), Auto::Value(6_000))
    );
    p.track.length_m = 4000.0;
    assert_eq!(Modes::resolving(&p.track).rail, Auto::Value(MODES_MAX));
    p.track.length_m = 5000.0;
    assert_eq!(
        Modes::resolving(&p.track).rail,
        Auto::Value(MODES_MAX),
        "capped"
    );
    p.track.length_m = 2000.0;
    p.run.modes = m;
    p.resolve()
        .expect("the default counts of 2 km are accepted");
    let counts = slabtrack::model::track::ModeCounts {
        rail: 10_000,
        slab: 10,
        support: 6_000,
    };
    let t = TrackModel::assemble_as(&p.track, counts, 0.05, Matrices::Structured).unwrap();
    assert!(!t.has_dense());
    let TrackForces::Structured(s) = TrackForces::new(TrackOperator::Structured, &t).unwrap()
    else {
        unreachable!("asked for the structured operator")
    };
    let (intervals, width) = s.grid_shape();
    let (fasteners, coupling) = s.grid_error();
    eprintln!(
        "2 km, {} coordinates: {intervals} intervals, {width} nodes a window; grid error \
         {fasteners:.2e} (fasteners), {coupling:.2e} (slab-support); support rank {:?}",
        t.dof(),
        s.support_mortar_rank()
    );
    assert!(fasteners <= 1e-10 && coupling <= 1e-10);
}
