//! The three evaluations of the track forces (structured default, dense matrices, the paper's
//! per-spring equations) give the same run to rounding, for every mortar model and base.

use slabtrack::params::{merge_json, TrackOperator};
use slabtrack::solve::{prepare, RunOutput};
use slabtrack::RunParams;

/// A short track with German irregularity and a defect across a slab joint; with different
/// stiffness and damping factors the mortar damping is not proportional to its stiffness (the
/// structured path then keeps separate damping blocks), with equal factors it is.
fn params(op: TrackOperator, mortar: &str, base: &str, factors: (f64, f64)) -> RunParams {
    let mut v = serde_json::json!({
        "track": {
            "length_m": 30,
            "mortar": if mortar == "discrete" {
                serde_json::json!({ "model": mortar, "unit_length_m": 0.05 })
            } else {
                serde_json::json!({ "model": mortar })
            },
            "support": { "base": base },
            "defects": if mortar == "traditional" {
                serde_json::json!([])
            } else {
                serde_json::json!([{ "start_m": 12.0, "length_m": 1.7, "stiffness_factor": factors.0, "damping_factor": factors.1 }])
            }
        },
        "run": {
            "end_front_wheel_m": 26.0,
            "window_front_wheel_m": [22.0, 26.0],
            "modes": { "rail": 60, "slab": 6, "support": 60 },
            "observe_at_m": [12.9, 15.0]
        }
    });
    merge_json(
        &mut v,
        serde_json::json!({ "run": { "track_operator": serde_json::to_value(op).unwrap() } }),
    );
    RunParams::from_overrides(v, "test").expect("valid test parameters")
}

/// Largest |a − b| over all channels, relative to each channel's peak in b; the two runs must
/// have the same channels.
fn max_rel_diff(a: &RunOutput, b: &RunOutput) -> f64 {
    let names = |o: &RunOutput| {
        o.histories
            .channels
            .iter()
            .map(|c| c.name.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(names(a), names(b));
    a.histories.max_relative_difference(&b.histories)
}

#[test]
fn structured_dense_and_direct_agree_to_rounding() {
    // The three paths sum the same terms in different orders; over ~1 600 steps the rounding
    // differences (1e-16 per operation) grow to ~1e-12 of a peak. 1e-9 is the benchmark's
    // stated equality and leaves three decades of margin while still catching any missing or
    // misplaced coupling term (which would show at the 1e-3 level or above).
    for (mortar, base, factors) in [
        ("discrete", "support_layer", (0.3, 0.6)),
        ("discrete", "support_layer", (0.0, 0.0)),
        ("continuous", "support_layer", (0.3, 0.6)),
        ("continuous", "support_layer", (0.5, 0.5)),
        ("discrete", "rigid", (0.3, 0.6)),
        ("traditional", "rigid", (1.0, 1.0)),
    ] {
        let run = |op| {
            prepare(&params(op, mortar, base, factors).resolve().unwrap())
                .expect("prepare")
                .run()
                .expect("run")
        };
        let structured = run(TrackOperator::Structured);
        for op in [TrackOperator::Dense, TrackOperator::Direct] {
            let other = run(op);
            let d = max_rel_diff(&structured, &other);
            eprintln!("{mortar}/{base}/{factors:?}: structured vs {op:?}: {d:.3e}");
            assert!(
                d < 1e-9,
                "{mortar}/{base}/{factors:?}: structured vs {op:?} differ by {d:e} of a peak"
            );
        }
    }
}

/// The structured path writes the mortar's part of the support block as `σ I` plus a low-rank
/// correction. For intact mortar of evenly spaced springs covering the whole support length
/// (unit length 0.05 m divides every slab here, the 4.2 m last one included) the sine modes
/// are orthogonal under the discrete sum — `Σ_p sin(jπx_p/l) sin(mπx_p/l) = (P/2) δ_jm` at the
/// midpoints `x_p = (p + ½) l/P` (the DST-II orthogonality) — so the correction must vanish
/// (rank 0). A 1.7 m defect changes the block over 1.7 m of 30 m only: its rank must be well
/// below the mode count (the modes resolve 1.7 m with ~2·1.7/(2l/NMSS) ≈ 7 half-waves, plus the
/// tail down to 1e-14), and the operator must still agree with the dense matrices.
#[test]
fn support_mortar_block_is_identity_plus_low_rank() {
    use slabtrack::solve::track_operator::TrackForces;
    let rank = |factors: (f64, f64), defect: bool| {
        let mut p = params(
            TrackOperator::Structured,
            "discrete",
            "support_layer",
            factors,
        );
        if !defect {
            p.track.defects.clear();
        }
        let prep = prepare(&p.resolve().unwrap()).expect("prepared");
        match TrackForces::new(TrackOperator::Structured, &prep.track).expect("structured") {
            TrackForces::Structured(s) => s.support_mortar_rank(),
            _ => unreachable!("asked for the structured operator"),
        }
    };
    let (k, c, n) = rank((1.0, 1.0), false);
    assert_eq!((k, c, n), (0, None, 60), "intact uniform mortar");
    let (k, c, n) = rank((0.3, 0.6), true);
    assert!(k > 0 && k < n / 2, "defect: stiffness rank {k} of {n}");
    let c = c.expect("damping not proportional with unequal factors");
    assert!(c > 0 && c < n / 2, "defect: damping rank {c} of {n}");
}

/// Above 512 support modes the structured path finds the mortar's low-rank part on a random
/// subspace instead of decomposing the whole support block: its forces must still equal the
/// dense matrices' `K u + C v` (held to 1e-9 of the largest force, the operator's stated
/// equality; rounding is ~1e-13), on a track whose defect gives the block a real correction.
#[test]
fn structured_forces_match_dense_with_many_support_modes() {
    use slabtrack::solve::track_operator::TrackForces;
    let (track, structured) = structured_track(60.0, (120, 6, 600));
    let track = &track;
    let TrackForces::Structured(s) = &structured else {
        unreachable!("asked for the structured operator")
    };
    let (k, c, n) = s.support_mortar_rank();
    eprintln!("support mortar rank: {k}, {c:?} of {n}");
    assert_eq!(n, 600);
    assert!(k > 0 && k < n / 4, "stiffness correction rank {k}");
    assert!(c.is_some_and(|c| c > 0 && c < n / 4), "damping rank {c:?}");
    let worst = structured_vs_dense(&structured, track);
    eprintln!("structured vs dense, 600 support modes: {worst:.3e}");
    assert!(worst <= 1e-9, "differ by {worst:e} of the largest force");
}

/// The defect track of [`params`] at `length_m` with (rail, slab, support) mode counts, discrete
/// mortar at 5 cm, and its structured track operator.
fn structured_track(
    length_m: f64,
    (rail, slab, support): (usize, usize, usize),
) -> (
    slabtrack::model::track::TrackModel,
    slabtrack::solve::track_operator::TrackForces,
) {
    use slabtrack::model::track::{ModeCounts, TrackModel};
    use slabtrack::solve::track_operator::TrackForces;
    let mut p = params(
        TrackOperator::Structured,
        "discrete",
        "support_layer",
        (0.3, 0.6),
    );
    p.track.length_m = length_m;
    let counts = ModeCounts {
        rail,
        slab,
        support,
    };
    let track = TrackModel::assemble(&p.track, counts, 0.05).expect("assembled");
    let structured =
        TrackForces::new(TrackOperator::Structured, &track).expect("structured operator");
    (track, structured)
}

/// Largest |difference| of one evaluation of `K u + C v` by `structured` and by the dense
/// matrices of `track`, relative to the largest force, at a fixed spread-out state.
fn structured_vs_dense(
    structured: &slabtrack::solve::track_operator::TrackForces,
    track: &slabtrack::model::track::TrackModel,
) -> f64 {
    use slabtrack::solve::track_operator::TrackForces;
    let dense = TrackForces::new(TrackOperator::Dense, track).expect("dense operator");
    let n = track.dof();
    let u: Vec<f64> = (0..n)
        .map(|i| 1e-4 * (((i * 37) % 101) as f64 - 50.0) / 50.0)
        .collect();
    let v: Vec<f64> = (0..n)
        .map(|i| 1e-2 * (((i * 53) % 97) as f64 - 48.0) / 48.0)
        .collect();
    let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
    structured.apply(&u, &v, &mut a, &mut structured.scratch());
    dense.apply(&u, &v, &mut b, &mut dense.scratch());
    let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let worst = a
        .iter()
        .zip(&b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    worst / scale
}

/// A long, finely resolved rail: at the smallest oversampling the sine grid's maps miss the
/// 1e-10 the operator requires on such a track (1.7e-10 with 1 000 rail modes on 200 m, against
/// 3.7e-11 with 1 600 on 60 m: the error grows with the grid's size, not the mode count
/// alone). The operator must then take a larger oversampling, reproduce the exact point sums to
/// 1e-10, and give the dense matrices' forces to 1e-9 of the largest (the operator's stated
/// equality), instead of refusing the track (the default numerics give a 200 m track 1 000
/// rail modes).
#[test]
fn structured_operator_takes_a_finer_grid_for_many_rail_modes() {
    use slabtrack::solve::track_operator::TrackForces;
    let (track, structured) = structured_track(200.0, (1000, 4, 120));
    let track = &track;
    let TrackForces::Structured(s) = &structured else {
        unreachable!("asked for the structured operator")
    };
    let (intervals, width) = s.grid_shape();
    let (fasteners, coupling) = s.grid_error();
    eprintln!(
        "1 000 rail modes: {intervals} intervals, {width} nodes per window; grid error \
         {fasteners:.2e} (fasteners), {coupling:.2e} (slab-support)"
    );
    assert!(fasteners <= 1e-10 && coupling <= 1e-10);
    assert!(
        intervals >= 2 * 1000,
        "the grid kept the smallest oversampling ({intervals} intervals for 1 000 modes)"
    );
    let worst = structured_vs_dense(&structured, track);
    eprintln!("structured vs dense, 1 000 rail modes: {worst:.3e}");
    assert!(worst <= 1e-9, "differ by {worst:e} of the largest force");
}

/// The prepared operator is read only (each run brings its own work space), so one prepared
/// model serves several runs at once by reference: two threads running the same `Prepared`
/// side by side, and a run after them, must give the same bits as a run of a fresh
/// preparation, for the split scheme and Zhai's, with a defect whose mortar damping is not
/// proportional (the structured path's every block in use). A shared buffer would mix the
/// threads' states and move the results far above rounding.
#[test]
fn one_prepared_operator_serves_concurrent_runs() {
    let channels = |o: &RunOutput| o.histories.channels.clone();
    for integrator in ["split", "zhai"] {
        let mut p = params(
            TrackOperator::Structured,
            "discrete",
            "support_layer",
            (0.3, 0.6),
        );
        p.run.integrator = serde_json::from_value(serde_json::json!(integrator)).expect("scheme");
        let fresh = prepare(&p.resolve().unwrap())
            .expect("prepare")
            .run()
            .expect("run");
        let shared = prepare(&p.resolve().unwrap()).expect("prepare");
        let (a, b) = std::thread::scope(|s| {
            let a = s.spawn(|| shared.run().expect("run"));
            let b = s.spawn(|| shared.run().expect("run"));
            (a.join().expect("thread"), b.join().expect("thread"))
        });
        let after = shared.run().expect("run");
        for (name, o) in [("thread 1", &a), ("thread 2", &b), ("after", &after)] {
            assert!(
                channels(o) == channels(&fresh) && o.metrics == fresh.metrics,
                "{integrator}: {name} differs from a fresh preparation's run"
            );
        }
    }
}
