//! A track above the dense size (`DENSE_ASSEMBLY_DOF` coordinates): a structured run assembles
//! no dense K and C there, and builds its operator from the track's structured pieces (the
//! support block's mortar part from the mortar points' cosine sums, the grid's checks by seeded
//! probes). That operator must equal the one built from K and the dense matrices' own forces,
//! and a run on it the run on the operator built from K.

use slabtrack::model::track::{Matrices, ModeCounts, TrackModel, DENSE_ASSEMBLY_DOF};
use slabtrack::params::{Auto, TrackOperator};
use slabtrack::solve::equilibrium::{static_equilibrium_for, StaticSolve};
use slabtrack::solve::prepare;
use slabtrack::solve::track_operator::TrackForces;
use slabtrack::RunParams;

/// 450 m of the paper's track at the default numerics (4 300 coordinates: above the dense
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

/// The default numerics' mode counts of `p`, as the run resolves them.
fn counts(p: &RunParams) -> ModeCounts {
    p.resolve().expect("valid test parameters").modes()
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

/// Largest difference (relative to the largest exact force on a layer's rows) of the
/// structured operator's forces on a run-like state from the forces summed here
/// ([`point_sum_errors`]). Measured 4e-14 to 6e-14 at 450 m and 7e-14 to 2.5e-13 at 2 km: the
/// grid's maps round at ~1e-11 of their scale and their errors (up to 4.1e-10 of the fastener
/// block's largest entry at 450 m, in few entries) enter a state's forces far below that; a
/// missing, doubled or misplaced term shows at 1e-3 and above. 1e-11: forty times the largest
/// measured, a decade inside what the grid's construction requires of its maps.
const POINT_SUM_TOLERANCE: f64 = 1e-11;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The forces `Σ k b bᵀ x` (stiffness) and `Σ c b bᵀ x` (damping) of every fastener and
/// every mortar point of `t` (b: its upper body's mode values minus its lower body's at the
/// point), summed here spring by spring for each of `xs`: no sine grid, no assembled matrix,
/// no probes, only the mode values at the points.
fn point_sums(t: &TrackModel, xs: &[Vec<f64>]) -> [Vec<Vec<f64>>; 2] {
    let n = t.dof();
    let mut out = [vec![vec![0.0; n]; xs.len()], vec![vec![0.0; n]; xs.len()]];
    let mut spring = |(o_up, up): (usize, &[f64]), (o_low, low): (usize, &[f64]), kc: [f64; 2]| {
        for (k, x) in xs.iter().enumerate() {
            let extension = dot(up, &x[o_up..]) - dot(low, &x[o_low..]);
            for (y, g) in out.iter_mut().zip(kc) {
                let (y, f) = (&mut y[k], g * extension);
                for (i, w) in up.iter().enumerate() {
                    y[o_up + i] += f * w;
                }
                for (i, w) in low.iter().enumerate() {
                    y[o_low + i] -= f * w;
                }
            }
        }
    };
    let mut rail = vec![0.0; t.rail.count];
    for f in &t.fasteners {
        let s = &t.slabs[f.slab];
        let mut phi = vec![0.0; s.modes.count()];
        s.modes.eval_into(f.x_m - s.start_m, &mut phi);
        t.rail.eval_into(f.x_m, &mut rail);
        spring(
            (0, &rail),
            (s.dof0, &phi),
            [t.fastener_kc.0, t.fastener_kc.1],
        );
    }
    if let Some(sup) = &t.support {
        let mut psi = vec![0.0; sup.count];
        for (s, points) in t.slabs.iter().zip(&t.mortar_points) {
            let mut phi = vec![0.0; s.modes.count()];
            for p in points {
                s.modes.eval_into(p.x_m - s.start_m, &mut phi);
                sup.eval_into(p.x_m, &mut psi);
                spring(
                    (s.dof0, &phi),
                    (t.support_dof0, &psi),
                    [p.stiffness_n_per_m, p.damping_n_s_per_m],
                );
            }
        }
    }
    out
}

/// The structured operator's forces `K u + C v` on seeded states (`seeds`, every coordinate
/// at a run's scale, as [`state`]) against the same forces summed here: each coordinate's
/// modal diagonal (bending, subgrade, slab modes; `TrackModel::modal_diagonal`) plus
/// [`point_sums`] of u (stiffness) and of v (damping). Per layer (rail, slab and support
/// rows), the largest difference over the seeds relative to the largest exact force on that
/// layer's rows: the rail's part of the fastener sums shows on the rail rows, the slabs' part
/// of both maps on the slab rows, the mortar's on the support rows.
fn point_sum_errors(t: &TrackModel, f: &TrackForces, seeds: &[u64]) -> [f64; 3] {
    assert!(t.joints.is_empty() && t.rail_rotation_dof0.is_none());
    let (n, nr, sd) = (t.dof(), t.rail.count, t.support_dof0);
    let (diag_k, diag_c) = t.modal_diagonal();
    let mut worst = [0.0f64; 3];
    let mut scratch = f.scratch();
    for &seed in seeds {
        let (u, v) = state(n, seed);
        let [ku, _] = point_sums(t, std::slice::from_ref(&u));
        let [_, cv] = point_sums(t, std::slice::from_ref(&v));
        let exact: Vec<f64> = (0..n)
            .map(|i| diag_k[i] * u[i] + diag_c[i] * v[i] + ku[0][i] + cv[0][i])
            .collect();
        let mut y = vec![0.0; n];
        f.apply(&u, &v, &mut y, &mut scratch);
        for (w, rows) in worst.iter_mut().zip([0..nr, nr..sd, sd..n]) {
            *w = w.max(rel(&y, &exact, rows));
        }
    }
    worst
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
    let prepared_modes = counts(&p);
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
/// 19 103 coordinates) the structured operator is built (its grid passing the probes) with no
/// dense matrix formed, and its forces on seeded states agree with the point sums summed here
/// to [`POINT_SUM_TOLERANCE`].
#[test]
fn the_default_resolution_keeps_its_density_on_2_km() {
    use slabtrack::params::{Modes, MODES_MAX};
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
    let counts = ModeCounts {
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
    // The operator's forces against the point sums summed here, on seeded states (none of
    // them the probes the construction checked).
    let worst = point_sum_errors(&t, &TrackForces::Structured(s), &[7, 8]);
    eprintln!("2 km: against the exact point sums {worst:?}");
    assert!(worst.iter().all(|&e| e <= POINT_SUM_TOLERANCE), "{worst:?}");
}

/// The structured operator of the track assembled without K (its grid checked by the probes
/// alone) against the slab–support and rail–slab blocks entry by entry: every column of them
/// (one product per rail or support mode, stiffness and damping) against the blocks summed
/// here from the mode values at the fasteners and mortar points, relative to each block's
/// largest entry; and its forces on seeded run-like states against the point sums to
/// [`POINT_SUM_TOLERANCE`]. The slab–support blocks are held to the 1e-10 the construction
/// requires entry by entry on the dense path (`coupling_error`'s measure; measured 8.2e-13).
/// The fastener block is not: the probes, a root mean square per row, pass the smallest
/// oversampling here, whose fastener block misses by 4.1e-10 (the operator from K, checked
/// entry by entry, takes the next one); held to 1e-9, so a grid a decade coarser still fails.
/// Its forces on a run's state agree with the exact sums to 6e-14 all the same.
#[test]
fn the_operator_without_dense_matrices_reproduces_the_point_sums_entry_by_entry() {
    let p = params();
    let t = TrackModel::assemble_as(&p.track, counts(&p), 0.05, Matrices::Structured).unwrap();
    assert!(!t.has_dense());
    let f = TrackForces::new(TrackOperator::Structured, &t).unwrap();
    let (n, nr, sd) = (t.dof(), t.rail.count, t.support_dof0);
    let sup = t.support.as_ref().expect("a support layer");
    let nsup = sup.count;
    let slab_rows = sd - nr;
    // The exact blocks (slab rows): −k_f Σ_f φ(x_f) Y(x_f)ᵀ over each slab's fasteners and
    // −Σ_p g_p φ(ξ_p) ψ(x_p)ᵀ over its mortar points (stiffness, damping).
    let mut fastener_block = nalgebra::DMatrix::<f64>::zeros(slab_rows, nr);
    let mut mortar_blocks = [
        nalgebra::DMatrix::<f64>::zeros(slab_rows, nsup),
        nalgebra::DMatrix::<f64>::zeros(slab_rows, nsup),
    ];
    let mut rail = vec![0.0; nr];
    let mut psi = vec![0.0; nsup];
    for site in &t.fasteners {
        let s = &t.slabs[site.slab];
        let mut phi = vec![0.0; s.modes.count()];
        s.modes.eval_into(site.x_m - s.start_m, &mut phi);
        t.rail.eval_into(site.x_m, &mut rail);
        for (i, a) in phi.iter().enumerate() {
            for (j, b) in rail.iter().enumerate() {
                fastener_block[(s.dof0 - nr + i, j)] -= t.fastener_kc.0 * a * b;
            }
        }
    }
    for (s, points) in t.slabs.iter().zip(&t.mortar_points) {
        let mut phi = vec![0.0; s.modes.count()];
        for pt in points {
            s.modes.eval_into(pt.x_m - s.start_m, &mut phi);
            sup.eval_into(pt.x_m, &mut psi);
            for (block, g) in mortar_blocks
                .iter_mut()
                .zip([pt.stiffness_n_per_m, pt.damping_n_s_per_m])
            {
                for (j, b) in psi.iter().enumerate() {
                    for (i, a) in phi.iter().enumerate() {
                        block[(s.dof0 - nr + i, j)] -= g * a * b;
                    }
                }
            }
        }
    }
    // The operator's columns: a unit displacement (or velocity) of one mode, read on the slab
    // rows.
    let mut scratch = f.scratch();
    let zero = vec![0.0; n];
    let mut column_error = |block: &nalgebra::DMatrix<f64>, first: usize, velocity: bool| {
        let scale = block.amax();
        let mut worst = 0.0f64;
        let mut e = vec![0.0; n];
        let mut y = vec![0.0; n];
        for j in 0..block.ncols() {
            e[first + j] = 1.0;
            let (u, v) = if velocity { (&zero, &e) } else { (&e, &zero) };
            f.apply(u, v, &mut y, &mut scratch);
            e[first + j] = 0.0;
            for i in 0..slab_rows {
                worst = worst.max((y[nr + i] - block[(i, j)]).abs() / scale);
            }
        }
        worst
    };
    let errors = [
        column_error(&fastener_block, 0, false),
        column_error(&mortar_blocks[0], sd, false),
        column_error(&mortar_blocks[1], sd, true),
    ];
    let seeded = point_sum_errors(&t, &f, &[7, 8, 9]);
    let TrackForces::Structured(s) = &f else {
        unreachable!("asked for the structured operator")
    };
    eprintln!(
        "entry by entry: fasteners {:.2e}, slab-support stiffness {:.2e}, damping {:.2e} \
         (the probes measured {:?}); seeded products {seeded:?}",
        errors[0],
        errors[1],
        errors[2],
        s.grid_error()
    );
    assert!(
        errors[0] <= 1e-9 && errors[1] <= 1e-10 && errors[2] <= 1e-10,
        "{errors:?}"
    );
    assert!(
        seeded.iter().all(|&e| e <= POINT_SUM_TOLERANCE),
        "{seeded:?}"
    );
}

/// The probes' check refuses a grid whose maps miss the exact products by more than 1e-10 and
/// accepts one that misses them by less. A grid coarser than its target cannot be forced from
/// outside (the construction picks the oversampling itself, 1.25 to 4, and the grid its window
/// for an aliasing of 2e-13), so the exact side is moved instead: one probe's product on one
/// slab row shifted by δ of the measure's unit (the block's largest entry times ‖z‖₂) makes the
/// grid miss it by δ (plus its own ~1e-12) at every oversampling. δ = 3e-10 must be refused
/// naming the field, δ = 3e-11 accepted with the measured coupling error δ to within 1e-11.
#[test]
fn the_probe_check_refuses_a_grid_that_misses_the_exact_products() {
    let p = params();
    let t = TrackModel::assemble_as(&p.track, counts(&p), 0.05, Matrices::Structured).unwrap();
    let shifted = |delta: f64| {
        let mut t = t.clone();
        let probe = &mut t.coupling_probes[1];
        let norm = probe.support.iter().map(|z| z * z).sum::<f64>().sqrt();
        let row = probe.products[0].len() / 2;
        probe.products[0][row] += delta * probe.scale[0] * norm;
        TrackForces::new(TrackOperator::Structured, &t)
    };
    let refused = shifted(3e-10).expect_err("a miss of 3e-10 is refused");
    assert!(
        refused.to_string().contains("run.track_operator"),
        "{refused}"
    );
    let Ok(TrackForces::Structured(s)) = shifted(3e-11) else {
        panic!("a miss of 3e-11 is accepted")
    };
    eprintln!("a miss of 3e-11 measured as {:.3e}", s.grid_error().1);
    assert!(
        (s.grid_error().1 - 3e-11).abs() <= 1e-11,
        "{:?}",
        s.grid_error()
    );
}
