//! The refinement loop behind `validate --convergence`, run by the engine on a tiny track (30 m,
//! few modes, ~0.1–1 s a run): it stops at the first level whose peaks all moved by less than
//! the tolerance, stops at the cap on NM and says it did not converge, and the errors it prints
//! are (row − reference)/reference of the channels named in the header, computed here from the
//! runs' own metrics.

use slabtrack::params::{Auto, Integrator};
use slabtrack::validate::{refine, CaseStudy, ConvergenceRow, Reference, Refinement};
use slabtrack::RunParams;

/// The tiny track of the campaign tests, with the split scheme (its step is capped by the
/// couplings, so Δt = 1e-4 s is stable at every level here).
fn tiny() -> RunParams {
    RunParams::from_json_str(
        r#"{"preset": "paper",
            "track": {"length_m": 30, "defects": [{"start_m": 14.5, "length_m": 1.0}]},
            "irregularity": {"source": "german_low", "seed": 1},
            "run": {"end_front_wheel_m": 25, "window_front_wheel_m": [21.5, 25],
                    "integrator": "split"}}"#,
        "tiny",
    )
    .expect("valid run")
}

/// From NM/NMS/NMSS 20/2/20 at Δt 1e-4 s, up to NM `cap`, NMS up to 6.
fn refinement(cap: usize, tolerance: f64) -> Refinement {
    Refinement {
        modes: (20, 2, 20),
        dt_s: 1e-4,
        max_rail_modes: cap,
        max_slab_support_modes: (6, 1000),
        tolerance,
    }
}

/// Largest |b / a − 1| over the peaks of two levels (same channels, same order).
fn largest_change(a: &ConvergenceRow, b: &ConvergenceRow) -> f64 {
    a.peaks
        .iter()
        .zip(&b.peaks)
        .map(|((na, va), (nb, vb))| {
            assert_eq!(na, nb);
            (vb / va - 1.0).abs()
        })
        .fold(0.0, f64::max)
}

/// The study of a reference with no rows.
fn alone(reference: Reference) -> CaseStudy {
    CaseStudy {
        case: "tiny".into(),
        reference,
        rows: Vec::new(),
    }
}

#[test]
fn refinement_stops_at_the_tolerance_or_at_the_cap() {
    let base = tiny();
    // Tolerance 0: no refinement moves every peak by less than nothing, so the cap stops it:
    // levels at NM 20, 40, 80, and not 160 > 80.
    let capped = refine(&base, &refinement(80, 0.0)).unwrap();
    assert!(!capped.converged);
    let modes: Vec<_> = capped.levels.iter().map(|l| l.modes).collect();
    // The slab modes stop growing at their ceiling of 6.
    assert_eq!(modes, [(20, 2, 20), (40, 4, 40), (80, 6, 80)]);
    let dts: Vec<f64> = capped.levels.iter().map(|l| l.dt_s).collect();
    assert_eq!(dts, [1e-4, 5e-5, 2.5e-5]);
    // Every level a real run with finite peaks.
    for l in &capped.levels {
        assert!(
            l.peaks.iter().all(|(_, v)| v.is_finite() && *v > 0.0),
            "{l:?}"
        );
    }
    // Tolerance = the first refinement's largest change: that one does not pass (it needs
    // every change strictly below), so the loop goes on to the first later level that does,
    // or to the cap. The levels are the same runs, bit for bit.
    let m: Vec<f64> = capped
        .levels
        .windows(2)
        .map(|w| largest_change(&w[0], &w[1]))
        .collect();
    assert!(m[0] > 0.0, "{m:?}");
    let stops = m.iter().position(|&c| c < m[0]);
    let r = refine(&base, &refinement(80, m[0])).unwrap();
    match stops {
        Some(j) => {
            assert!(r.converged, "{m:?}");
            assert_eq!(r.levels.len(), j + 2, "{m:?}");
        }
        None => {
            assert!(!r.converged, "{m:?}");
            assert_eq!(r.levels.len(), 3, "{m:?}");
        }
    }
    for (a, b) in r.levels.iter().zip(&capped.levels) {
        assert_eq!(
            a.peaks.iter().map(|(_, v)| v.to_bits()).collect::<Vec<_>>(),
            b.peaks.iter().map(|(_, v)| v.to_bits()).collect::<Vec<_>>()
        );
    }
    // A tolerance above every change stops at the first refinement, converged.
    let loose = refine(&base, &refinement(80, 2.0 * m[0] + 1.0)).unwrap();
    assert!(loose.converged);
    assert_eq!(loose.levels.len(), 2);
    // A cap below the second level: one level, not converged, no last change.
    let one = refine(&base, &refinement(30, 1.0)).unwrap();
    assert!(!one.converged && one.levels.len() == 1 && one.last_change().is_empty());
    let single = alone(one);
    assert!(
        single
            .to_string()
            .contains("reference: level 0: NOT CONVERGED: the cap of NM 30 allows no refinement"),
        "{single}"
    );
    // The reference's last change is finest / next-finest − 1, channel by channel.
    let change = capped.last_change();
    let [.., a, b] = capped.levels.as_slice() else {
        unreachable!()
    };
    for (k, c) in change.iter().enumerate() {
        assert_eq!(*c, b.peaks[k].1 / a.peaks[k].1 - 1.0);
    }
    let study = alone(capped);
    assert!(
        study
            .to_string()
            .contains("reference: level 2: NOT CONVERGED: the cap of NM 80"),
        "{study}"
    );
}

#[test]
fn printed_errors_are_each_rows_relative_error_per_named_channel() {
    let base = tiny();
    let reference: Reference = refine(&base, &refinement(40, 0.0)).unwrap();
    // A row run here: Zhai's method at the coarsest resolution.
    let mut p = base.clone();
    p.run.integrator = Integrator::Zhai;
    p.run.modes.rail = Auto::Value(20);
    p.run.modes.slab = Auto::Value(2);
    p.run.modes.support = Auto::Value(20);
    p.run.dt_s = Auto::Value(5e-5);
    let row = ConvergenceRow::run("zhai row", &p).unwrap();
    // The metrics of the same two runs, straight from the engine.
    let metrics = |p: &RunParams| {
        slabtrack::solve::prepare(&p.resolve().unwrap())
            .unwrap()
            .run()
            .unwrap()
            .metrics
    };
    let row_metrics = metrics(&p);
    let mut q = base.clone();
    q.run.modes.rail = Auto::Value(40);
    q.run.modes.slab = Auto::Value(4);
    q.run.modes.support = Auto::Value(40);
    q.run.dt_s = Auto::Value(5e-5);
    let reference_metrics = metrics(&q);
    let study = CaseStudy {
        case: "tiny".into(),
        reference,
        rows: vec![row],
    };
    let text = study.to_string();
    // The column header of the error table, and the row.
    let lines: Vec<&str> = text.lines().collect();
    let at = lines
        .iter()
        .position(|l| l.starts_with("tiny: error against the reference, %"))
        .expect("error table");
    let header: Vec<&str> = lines[at + 1].split_whitespace().collect();
    let values: Vec<&str> = lines[at + 2]
        .trim_start_matches("zhai row")
        .split_whitespace()
        .collect();
    // setting, scheme, NM/NMS/NMSS, dt, dt_max, the channels, cost s.
    assert_eq!(
        header[..5],
        ["setting", "scheme", "NM/NMS/NMSS", "dt", "dt_max"]
    );
    assert_eq!(values[..2], ["zhai", "20/2/20"]);
    let channels = &header[5..header.len() - 2];
    // Each printed name is the metric it stands for (independent of the library's naming).
    let metric_of = |name: &str| match name {
        "car_body_acc" | "bogie_acc" | "wheelset_acc" | "contact_force" => format!("{name}_peak"),
        "contact_force_std" => name.to_string(),
        _ => format!("{name}_at_mid_peak"),
    };
    assert_eq!(channels.len(), 10, "{header:?}");
    for (k, name) in channels.iter().enumerate() {
        let m = metric_of(name);
        let expected = 100.0 * (row_metrics[&m] - reference_metrics[&m]) / reference_metrics[&m];
        assert_eq!(values[4 + k], format!("{expected:+.2}"), "{name}: {text}");
    }
    // The cost column is preparation + integration of the row's run.
    let r = &study.rows[0];
    assert_eq!(
        *values.last().unwrap(),
        format!("{:.2}", r.times_s.preparation + r.times_s.integration)
    );
}
