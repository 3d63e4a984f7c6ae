//! Sampling designs: the Sobol' sequence against its known first points, scrambled Sobol'
//! points in [0, 1) and stratified, one Latin-hypercube point per stratum per dimension, the
//! Saltelli and Morris structures, and sampled studies planned and refused like grids.

mod study_support;

use serde_json::{json, Value};
use slabtrack::sampling::{
    self, latin_hypercube, morris, morris_delta, saltelli, sobol::Sobol, Distribution, SaltelliBase,
};
use slabtrack::study::{AxisValue, Plan, PlanOptions, Study};
use study_support::small_base;

#[test]
fn unscrambled_sobol_starts_with_the_known_points() {
    let mut s = Sobol::new(3);
    let pts = s.points(8);
    // Joe & Kuo's gray-code order: dimension 1 van der Corput, dimension 2 with m = 1,
    // dimension 3 with s = 2, a = 1, m = (1, 3).
    let expected = [
        [0.0, 0.0, 0.0],
        [0.5, 0.5, 0.5],
        [0.75, 0.25, 0.25],
        [0.25, 0.75, 0.75],
        [0.375, 0.375, 0.625],
        [0.875, 0.875, 0.125],
        [0.625, 0.125, 0.875],
        [0.125, 0.625, 0.375],
    ];
    for (p, e) in pts.iter().zip(&expected) {
        assert_eq!(&p[..], &e[..]);
    }
}

/// Every dyadic interval of length 2^-k, k ≤ log2 n, holds exactly n / 2^k points.
fn assert_dyadic_strata(points: &[Vec<f64>]) {
    let n = points.len();
    let m = n.trailing_zeros();
    for dim in 0..points[0].len() {
        for k in 0..=m {
            let mut counts = vec![0usize; 1 << k];
            for p in points {
                assert!((0.0..1.0).contains(&p[dim]), "{} outside [0, 1)", p[dim]);
                counts[(p[dim] * (1u64 << k) as f64) as usize] += 1;
            }
            assert!(
                counts.iter().all(|&c| c == n >> k),
                "dimension {dim}, 2^{k} intervals: {counts:?}"
            );
        }
    }
}

#[test]
fn scrambled_sobol_is_stratified_in_unit_interval_and_seeded() {
    for seed in [0, 1, 12345] {
        let pts = Sobol::scrambled(sampling::sobol::MAX_DIMS, seed).points(1024);
        assert_dyadic_strata(&pts);
        // The first 2^k points are balanced for every k, not only the whole set.
        assert_dyadic_strata(&pts[..256]);
    }
    assert_dyadic_strata(&Sobol::new(sampling::sobol::MAX_DIMS).points(512));
    let a = Sobol::scrambled(4, 1).points(16);
    let b = Sobol::scrambled(4, 2).points(16);
    assert_ne!(a, b, "a seed must change the sample");
    assert_eq!(
        a,
        Sobol::scrambled(4, 1).points(16),
        "same seed, same sample"
    );
}

#[test]
fn latin_hypercube_has_exactly_one_point_per_stratum_per_dimension() {
    for (n, d, seed) in [(1, 3, 0), (7, 5, 1), (100, 4, 2), (1000, 2, 3)] {
        let s = latin_hypercube(n, d, seed);
        assert_eq!(s.unit.len(), n);
        for dim in 0..d {
            let mut hits = vec![0; n];
            for p in &s.unit {
                assert!((0.0..1.0).contains(&p[dim]));
                hits[(p[dim] * n as f64).floor() as usize] += 1;
            }
            assert!(hits.iter().all(|&h| h == 1), "n {n} dim {dim}: {hits:?}");
        }
    }
    assert_ne!(latin_hypercube(10, 2, 1), latin_hypercube(10, 2, 2));
}

#[test]
fn saltelli_rows_are_a_b_and_a_with_one_column_of_b() {
    for base in [SaltelliBase::Sobol, SaltelliBase::Latin] {
        let (n, d) = (8, 3);
        let s = saltelli(n, d, base, 7);
        assert_eq!(s.unit.len(), n * (d + 2));
        for j in 0..n {
            let g = &s.unit[j * (d + 2)..(j + 1) * (d + 2)];
            let labels: Vec<&str> = s.labels[j * (d + 2)..(j + 1) * (d + 2)]
                .iter()
                .map(|l| {
                    assert_eq!(l.index, j as u64);
                    l.block.as_str()
                })
                .collect();
            assert_eq!(labels, ["A", "B", "AB1", "AB2", "AB3"]);
            for (i, ab) in g[2..].iter().enumerate() {
                for (k, x) in ab.iter().enumerate() {
                    let want = if k == i { g[1][k] } else { g[0][k] };
                    assert_eq!(*x, want);
                }
            }
        }
    }
}

#[test]
fn morris_trajectories_move_each_parameter_once_by_delta_on_the_grid() {
    let (r, d, p) = (20, 4, 4);
    let s = morris(r, d, p, 3);
    let delta = morris_delta(p);
    assert!((delta - 2.0 / 3.0).abs() < 1e-15);
    for t in 0..r {
        let traj = &s.unit[t * (d + 1)..(t + 1) * (d + 1)];
        let mut moved = Vec::new();
        for k in 1..=d {
            let label = &s.labels[t * (d + 1) + k];
            assert_eq!((label.index, label.step), (t as u64, k as u64));
            let changed: Vec<usize> = (0..d).filter(|&i| traj[k][i] != traj[k - 1][i]).collect();
            assert_eq!(changed.len(), 1);
            let i = changed[0];
            let step = traj[k][i] - traj[k - 1][i];
            assert!((step.abs() - delta).abs() < 1e-12);
            let sign = if step > 0.0 { '+' } else { '-' };
            assert_eq!(label.block, format!("X{}{sign}", i + 1));
            moved.push(i);
        }
        moved.sort_unstable();
        assert_eq!(moved, (0..d).collect::<Vec<_>>());
        for x in traj.iter().flatten() {
            let level = x * (p - 1) as f64;
            assert!((level - level.round()).abs() < 1e-12 && (0.0..=1.0).contains(x));
        }
    }
}

#[test]
fn distributions_map_probabilities_to_values() {
    let n = Distribution::Normal {
        mean: 10.0,
        std: 2.0,
        clip: None,
    };
    // Φ⁻¹(0.975) = 1.959963984540054, Φ⁻¹(0.001) = −3.090232306167813.
    assert!((n.quantile(0.975) - (10.0 + 2.0 * 1.959_963_984_540_054)).abs() < 1e-8);
    assert!((n.quantile(0.001) - (10.0 - 2.0 * 3.090_232_306_167_813)).abs() < 1e-8);
    assert!(n.quantile(0.0).is_finite() && n.quantile(1.0).is_finite());
    let clipped = Distribution::Normal {
        mean: 0.0,
        std: 1.0,
        clip: Some([-1.0, 2.0]),
    };
    assert_eq!((clipped.quantile(0.0), clipped.quantile(1.0)), (-1.0, 2.0));
    let lu = Distribution::LogUniform {
        low: 1e6,
        high: 1e8,
    };
    assert!((lu.quantile(0.5) - 1e7).abs() < 1e-3);
    assert_eq!((lu.quantile(0.0), lu.quantile(1.0)), (1e6, 1e8));
    let u = Distribution::Uniform {
        low: 2.0,
        high: 4.0,
    };
    assert_eq!(u.quantile(0.25), 2.5);
}

fn sampled(parameters: Value, sampling: Value) -> Value {
    json!({ "name": "sampled", "base": small_base(), "sampling": sampling, "parameters": parameters })
}

fn plan(study: &Value) -> Result<Plan, String> {
    let s = Study::from_json_str(&study.to_string(), "s.json").map_err(|e| e.to_string())?;
    Plan::new(s, "s.json", PlanOptions::default()).map_err(|e| e.to_string())
}

#[test]
fn sampled_study_is_resolved_with_run_ids_and_derived_fields() {
    let study = json!({
        "name": "sampled",
        "base": small_base(),
        "sampling": { "method": "saltelli", "samples": 4, "seed": 3 },
        "parameters": [
            { "path": "run.speed_kmh", "distribution": "uniform", "low": 250, "high": 350 },
            { "path": "track.defects.0.length_m", "distribution": "uniform", "low": 0, "high": 2 }
        ],
        "derived": [{ "path": "track.defects.0.start_m", "of": "track.defects.0.length_m",
                      "scale": -0.5, "offset": 15 }]
    });
    let p = plan(&study).unwrap();
    assert_eq!(p.runs.len(), 4 * 4);
    assert_eq!(p.labels.len(), 16);
    for run in &p.runs {
        let d = &run.spec.params().track.defects[0];
        assert!((d.centre_m() - 15.0).abs() < 1e-9, "defect centred: {d:?}");
        let AxisValue::Float(v) = run.varied[0] else {
            panic!()
        };
        assert_eq!(v, run.spec.params().run.speed_kmh);
        assert!((250.0..=350.0).contains(&v));
        assert_eq!(run.run_id, slabtrack::study::plan::run_id(&run.params_json));
    }
    // The same design twice gives the same ids; another seed another design.
    assert_eq!(plan(&study).unwrap().digest(), p.digest());
    let mut other = study.clone();
    other["sampling"]["seed"] = json!(4);
    assert_ne!(plan(&other).unwrap().digest(), p.digest());
    assert!(p.summary(3).contains("design saltelli"));
}

#[test]
fn bad_sampled_studies_are_refused_naming_file_parameter_and_value() {
    let speed = |extra: Value| {
        let mut p = json!({ "path": "run.speed_kmh", "distribution": "uniform" });
        p.as_object_mut()
            .unwrap()
            .extend(extra.as_object().unwrap().clone());
        p
    };
    let lhs = json!({ "method": "latin", "samples": 5 });
    let cases = [
        (
            sampled(
                json!([speed(json!({"low": 300, "high": 300}))]),
                lhs.clone(),
            ),
            "low = 300 ≥ high = 300",
        ),
        (
            sampled(
                json!([{ "path": "run.speed_kmh", "distribution": "normal", "mean": 300, "std": 0 }]),
                lhs.clone(),
            ),
            "std = 0",
        ),
        (
            sampled(
                json!([{ "path": "track.mortar.stiffness_n_per_m2", "distribution": "log_uniform", "low": 0, "high": 1e9 }]),
                lhs.clone(),
            ),
            "low = 0",
        ),
        (
            sampled(
                json!([{ "path": "run.speed_kmh", "distribution": "normal", "mean": 300, "std": 10 }]),
                json!({ "method": "morris", "trajectories": 4 }),
            ),
            "clip",
        ),
        (
            sampled(
                json!([speed(json!({"low": 1, "high": 2, "std": 3}))]),
                lhs.clone(),
            ),
            "`std` does not apply",
        ),
        (
            sampled(
                json!([speed(json!({"low": 250, "high": 350}))]),
                json!({ "method": "sobol", "samples": 10 }),
            ),
            "power of two",
        ),
        (
            sampled(
                json!([speed(json!({"low": 250, "high": 350}))]),
                json!({ "method": "morris", "trajectories": 3, "levels": 5 }),
            ),
            "even number",
        ),
        (
            sampled(
                json!([speed(json!({"low": 250, "high": 350}))]),
                json!({ "method": "saltelli" }),
            ),
            "needs `samples`",
        ),
        (
            sampled(
                json!([{ "path": "irregularity.seed", "distribution": "uniform", "low": 1, "high": 5 }]),
                lhs.clone(),
            ),
            "whole numbers",
        ),
        (
            sampled(
                json!([{ "path": "run.nope", "distribution": "uniform", "low": 1, "high": 5 }]),
                lhs.clone(),
            ),
            "unknown field path",
        ),
        // A defect pushed past the 30 m track end is refused at plan time.
        (
            sampled(
                json!([{ "path": "track.defects.0.start_m", "distribution": "uniform", "low": 10, "high": 40 }]),
                lhs.clone(),
            ),
            "track.defects.0.start_m",
        ),
    ];
    for (study, needle) in cases {
        let err = plan(&study).expect_err(needle);
        assert!(err.starts_with("s.json: "), "{err}");
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
    let mut mixed = sampled(json!([speed(json!({"low": 250, "high": 350}))]), lhs);
    mixed["axes"] = json!([{ "path": "track.defects.0.length_m", "values": [0, 1] }]);
    let err = plan(&mixed).unwrap_err();
    assert!(
        err.contains("either grids `axes` or samples `parameters`"),
        "{err}"
    );
}

/// A design above its cap is refused in one sentence naming the cap and the three ways out
/// (the message once carried a lost line continuation's 22 spaces).
#[test]
fn a_design_above_its_cap_is_refused_in_one_readable_sentence() {
    let mut study = sampled(
        json!([{ "path": "run.speed_kmh", "distribution": "uniform", "low": 250, "high": 350 }]),
        json!({ "method": "latin", "samples": 4, "seed": 1 }),
    );
    study["max_runs"] = json!(3);
    let e = plan(&study).unwrap_err();
    assert!(
        e.contains(
            "the design has 4 runs, above the cap of 3; reduce the samples, raise `max_runs`, \
             or pass --allow-large (at most 10000000)"
        ),
        "{e}"
    );
    assert!(!e.contains("  "), "{e}");
}
