//! Verification of the sensitivity analyzer against closed forms, through the same
//! `sensitivity::analyze` that `slabtrack analyze` calls: Ishigami (a = 7, b = 0.1) and the
//! Sobol' G-function with a Saltelli design of N = 2^13 scrambled Sobol' base samples (every
//! index within ±0.02, about four times the estimators' standard error at this N), Morris on a
//! linear function (μ* = |β_i| × range, exactly), and explicit handling of failed or missing
//! design points.

use std::f64::consts::PI;

use slabtrack::sampling::{DesignInfo, Distribution, Method, Parameter, SaltelliBase};
use slabtrack::sensitivity::{analyze, Analysis, Bootstrap, Indices, Observation};

fn design(method: Method, samples: u64, ranges: &[(f64, f64)]) -> DesignInfo {
    DesignInfo {
        method,
        samples,
        seed: 2024,
        base: (method == Method::Saltelli).then_some(SaltelliBase::Sobol),
        levels: (method == Method::Morris).then_some(4),
        parameters: ranges
            .iter()
            .enumerate()
            .map(|(i, &(low, high))| Parameter {
                path: format!("x{}", i + 1),
                distribution: Distribution::Uniform { low, high },
            })
            .collect(),
    }
}

/// Evaluates `f` at every design point; `fail(k)` marks point k as a failed run.
fn observe(
    d: &DesignInfo,
    f: impl Fn(&[f64]) -> f64,
    fail: impl Fn(usize) -> bool,
) -> Vec<Observation> {
    let s = d.generate();
    s.unit
        .iter()
        .zip(s.labels)
        .enumerate()
        .map(|(k, (u, label))| {
            let x: Vec<f64> = u
                .iter()
                .zip(&d.parameters)
                .map(|(u, p)| p.distribution.quantile(*u))
                .collect();
            Observation {
                label,
                value: (!fail(k)).then(|| f(&x)),
            }
        })
        .collect()
}

fn sobol(a: &Analysis) -> Vec<(f64, f64, f64, f64, f64, f64)> {
    let Indices::Sobol { indices, .. } = &a.indices else {
        panic!("not a Sobol' analysis")
    };
    indices
        .iter()
        .map(|x| (x.s1, x.s1_low, x.s1_high, x.st, x.st_low, x.st_high))
        .collect()
}

fn check_sobol(a: &Analysis, s1: &[f64], st: &[f64], tol: f64) {
    for (i, got) in sobol(a).iter().enumerate() {
        println!(
            "x{}: S1 {:.4} [{:.4}, {:.4}] (exact {:.4})   ST {:.4} [{:.4}, {:.4}] (exact {:.4})",
            i + 1,
            got.0,
            got.1,
            got.2,
            s1[i],
            got.3,
            got.4,
            got.5,
            st[i]
        );
        assert!(
            (got.0 - s1[i]).abs() < tol,
            "S1 of x{}: {} vs {}",
            i + 1,
            got.0,
            s1[i]
        );
        assert!(
            (got.3 - st[i]).abs() < tol,
            "ST of x{}: {} vs {}",
            i + 1,
            got.3,
            st[i]
        );
        assert!(got.1 <= got.0 && got.0 <= got.2 && got.4 <= got.3 && got.3 <= got.5);
    }
}

const N: u64 = 1 << 13;

#[test]
fn ishigami_indices_match_the_closed_form() {
    let (a, b) = (7.0, 0.1);
    let f = |x: &[f64]| x[0].sin() + a * x[1].sin().powi(2) + b * x[2].powi(4) * x[0].sin();
    let pi4 = PI.powi(4);
    let v1 = 0.5 * (1.0 + b * pi4 / 5.0).powi(2);
    let v2 = a * a / 8.0;
    let v13 = 8.0 * b * b * PI.powi(8) / 225.0;
    let v = v1 + v2 + v13;
    let s1 = [v1 / v, v2 / v, 0.0];
    let st = [(v1 + v13) / v, v2 / v, v13 / v];
    // The values quoted in the literature.
    for (x, e) in s1
        .iter()
        .chain(&st)
        .zip([0.3139, 0.4424, 0.0, 0.5576, 0.4424, 0.2437])
    {
        assert!((x - e).abs() < 5e-5, "{x} vs {e}");
    }
    let d = design(Method::Saltelli, N, &[(-PI, PI); 3]);
    let obs = observe(&d, f, |_| false);
    let an = analyze(&d, &obs, "ishigami", &Bootstrap::default(), "ishigami").unwrap();
    assert_eq!((an.groups, an.groups_used), (N as usize, N as usize));
    assert!(an.dropped.is_empty());
    check_sobol(&an, &s1, &st, 0.02);
    // The 95 % intervals are informative: a few hundredths wide at this N.
    for x in sobol(&an) {
        assert!(x.2 - x.1 < 0.08 && x.5 - x.4 < 0.08, "{x:?}");
    }
}

#[test]
fn g_function_indices_match_the_closed_form() {
    let a = [0.0, 1.0, 4.5, 9.0, 99.0, 99.0, 99.0, 99.0];
    let g = |x: &[f64]| {
        x.iter()
            .zip(&a)
            .map(|(x, a)| ((4.0 * x - 2.0).abs() + a) / (1.0 + a))
            .product::<f64>()
    };
    let vi: Vec<f64> = a
        .iter()
        .map(|a| 1.0 / (3.0 * (1.0 + a) * (1.0 + a)))
        .collect();
    let prod: f64 = vi.iter().map(|v| 1.0 + v).product();
    let v = prod - 1.0;
    let s1: Vec<f64> = vi.iter().map(|vi| vi / v).collect();
    let st: Vec<f64> = vi.iter().map(|vi| vi * prod / (1.0 + vi) / v).collect();
    let d = design(Method::Saltelli, N, &[(0.0, 1.0); 8]);
    let obs = observe(&d, g, |_| false);
    let an = analyze(
        &d,
        &obs,
        "g",
        &Bootstrap {
            resamples: 200,
            ..Default::default()
        },
        "g",
    )
    .unwrap();
    check_sobol(&an, &s1, &st, 0.02);
}

#[test]
fn morris_recovers_the_coefficients_of_a_linear_function_exactly() {
    let beta = [3.0, -1.5, 0.0, 10.0];
    let ranges = [(0.0, 1.0), (10.0, 14.0), (-5.0, 5.0), (1e6, 3e6)];
    let f = |x: &[f64]| x.iter().zip(&beta).map(|(x, b)| b * x).sum::<f64>() + 7.0;
    let d = design(Method::Morris, 12, &ranges);
    let an = analyze(
        &d,
        &observe(&d, f, |_| false),
        "lin",
        &Bootstrap::default(),
        "lin",
    )
    .unwrap();
    let Indices::Morris { indices, delta } = &an.indices else {
        panic!()
    };
    assert!((delta - 2.0 / 3.0).abs() < 1e-15);
    for ((m, b), (lo, hi)) in indices.iter().zip(beta).zip(ranges) {
        let want = b * (hi - lo);
        let scale = want.abs().max(1.0);
        assert!(
            (m.mu_star - want.abs()).abs() < 1e-9 * scale,
            "{m:?} vs {want}"
        );
        assert!((m.mu - want).abs() < 1e-9 * scale, "{m:?}");
        assert!(m.sigma < 1e-6 * scale, "{m:?}");
        assert!((m.mu_star_low - want.abs()).abs() < 1e-9 * scale);
    }
}

#[test]
fn incomplete_groups_are_dropped_and_reported_never_silently() {
    let f = |x: &[f64]| x[0] + 2.0 * x[1];
    let d = design(Method::Saltelli, 16, &[(0.0, 1.0); 2]);
    // Points 5 (B of row 1; 4 points per row) and 30 (AB1 of row 7) fail; row 3's AB1 has no row at
    // all.
    let mut obs = observe(&d, f, |k| k == 5 || k == 30);
    obs.retain(|o| !(o.label.index == 3 && o.label.block == "AB1"));
    let an = analyze(&d, &obs, "lin", &Bootstrap::default(), "m.parquet").unwrap();
    assert_eq!((an.groups, an.groups_used), (16, 13));
    let dropped: Vec<(u64, Vec<String>, Vec<String>)> = an
        .dropped
        .iter()
        .map(|g| (g.index, g.missing.clone(), g.failed.clone()))
        .collect();
    assert_eq!(
        dropped,
        vec![
            (1, vec![], vec!["B".to_string()]),
            (3, vec!["AB1".to_string()], vec![]),
            (7, vec![], vec!["AB1".to_string()]),
        ]
    );
    assert_eq!((an.failed_points(), an.missing_points()), (2, 1));

    // A point outside the design or given twice is refused, naming it.
    let mut twice = obs.clone();
    twice.push(obs[0].clone());
    let e = analyze(&d, &twice, "lin", &Bootstrap::default(), "m.parquet").unwrap_err();
    assert!(e.to_string().contains("(A, index 0, step 0)") && e.to_string().contains("twice"));
    let mut alien = obs.clone();
    alien[0].label.index = 99;
    let e = analyze(&d, &alien, "lin", &Bootstrap::default(), "m.parquet").unwrap_err();
    assert!(e.to_string().starts_with("m.parquet: "), "{e}");

    // Every group failing is an error, not an empty table.
    let none = observe(&d, f, |_| true);
    let e = analyze(&d, &none, "lin", &Bootstrap::default(), "m.parquet").unwrap_err();
    assert!(e.to_string().contains("no complete design group"), "{e}");

    // Morris drops a trajectory with a failed step.
    let m = design(Method::Morris, 6, &[(0.0, 1.0); 2]);
    let an = analyze(
        &m,
        &observe(&m, f, |k| k == 4),
        "lin",
        &Bootstrap::default(),
        "x",
    )
    .unwrap();
    assert_eq!(
        (an.groups_used, an.dropped.len(), an.dropped[0].index),
        (5, 1, 1)
    );
}

#[test]
fn a_huge_bootstrap_is_refused_before_allocating() {
    // `analyze --bootstrap 1000000000000` used to abort on a failed allocation.
    let d = design(Method::Saltelli, 16, &[(0.0, 1.0); 2]);
    let obs = observe(&d, |x| x[0] + x[1], |_| false);
    let boot = Bootstrap {
        resamples: 1_000_000_000_000,
        ..Bootstrap::default()
    };
    let e = analyze(&d, &obs, "lin", &boot, "m.parquet")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--bootstrap") && e.contains("at most 1000000"),
        "{e}"
    );
}
