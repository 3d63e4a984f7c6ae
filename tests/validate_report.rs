//! What `slabtrack validate` prints, on known inputs computed by hand: Table 3 aggregated over
//! irregularity seeds (median and range of each seed's |σa/σb − 1|, σa/σb and
//! std(a−b)/std(b)), the seed count and seeds named in the printed table, and the convergence
//! study's errors against its refined reference, the reference's last change, and whether it
//! says it converged.
//! No run is made: the report types are filled with hand-chosen numbers.

use slabtrack::params::Integrator;
use slabtrack::validate::{
    table3_set, CaseStudy, ConvergenceRow, Reference, Refinement, RunTimes, Spread, Table3Row,
    Table3Sample, TABLE3_SEEDS,
};

/// The decimal inputs below are not exact in binary, and each ratio, difference from 1 and
/// median adds a rounding: a few 1e-16 at most, so 1e-15 (absolute up to 1, relative above).
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-15 * b.abs().max(1.0)
}

#[test]
fn spread_is_median_and_range() {
    // Odd count: the middle value of the sorted list (0.1, 0.2, 0.3).
    let s = Spread::of(&[0.3, 0.1, 0.2]);
    assert_eq!((s.median, s.min, s.max), (0.2, 0.1, 0.3));
    // Even count: the mean of the two middle values of (1, 2, 3, 4).
    let s = Spread::of(&[4.0, 1.0, 3.0, 2.0]);
    assert_eq!((s.median, s.min, s.max), (2.5, 1.0, 4.0));
    // One value is its own median and range.
    assert_eq!(
        Spread::of(&[7.0]),
        Spread {
            median: 7.0,
            min: 7.0,
            max: 7.0
        }
    );
    // None: NaN, not a panic.
    let s = Spread::of(&[]);
    assert!(s.median.is_nan() && s.min.is_nan() && s.max.is_nan());
}

/// Four seeds with σ_traditional = 2 and σ_improved / σ_traditional = 1.02, 0.97, 1.005, 0.99.
fn four_seeds() -> Vec<Table3Sample> {
    [(1.02, 0.2), (0.97, 0.4), (1.005, 0.6), (0.99, 0.8)]
        .iter()
        .map(|&(ratio, diff)| Table3Sample {
            sigma_improved: 2.0 * ratio,
            sigma_traditional: 2.0,
            std_of_difference: diff,
        })
        .collect()
}

#[test]
fn table3_row_aggregates_each_seeds_ratio() {
    let r = Table3Row::from_samples(
        "Acceleration of wheelset",
        "wheelset_acc",
        0.0024,
        &four_seeds(),
    );
    // |r − 1| per seed: 0.02, 0.03, 0.005, 0.01 → sorted 0.005, 0.01, 0.02, 0.03: median 0.015.
    // (|median r − 1| would be |0.9975 − 1| = 0.0025: the row must aggregate per seed.)
    assert!(
        close(r.sigma_ratio_dev.median, 0.015),
        "{:?}",
        r.sigma_ratio_dev
    );
    assert!(
        close(r.sigma_ratio_dev.min, 0.005),
        "{:?}",
        r.sigma_ratio_dev
    );
    assert!(
        close(r.sigma_ratio_dev.max, 0.03),
        "{:?}",
        r.sigma_ratio_dev
    );
    // r sorted 0.97, 0.99, 1.005, 1.02: median 0.9975.
    assert!(close(r.sigma_ratio.median, 0.9975), "{:?}", r.sigma_ratio);
    assert!(close(r.sigma_ratio.min, 0.97) && close(r.sigma_ratio.max, 1.02));
    // std(a−b)/std(b) = 0.1, 0.2, 0.3, 0.4: median 0.25.
    assert!(close(r.std_diff.median, 0.25) && close(r.std_diff.min, 0.1));
    assert!(close(r.std_diff.max, 0.4), "{:?}", r.std_diff);
    assert_eq!(
        (r.response, r.channel.as_str(), r.paper),
        ("Acceleration of wheelset", "wheelset_acc", 0.0024)
    );
}

#[test]
fn table3_set_prints_the_aggregate_and_names_the_seeds() {
    // Eight responses per seed, in Table 3's order; the last one missing for the second seed.
    let samples: Vec<Vec<Option<Table3Sample>>> = four_seeds()
        .into_iter()
        .enumerate()
        .map(|(k, s)| (0..8).map(|i| (k != 1 || i != 7).then_some(s)).collect())
        .collect();
    let set = table3_set("paper parameters", &[1, 2, 3, 4], &samples);
    // A response that a seed lacks is left out rather than aggregated over fewer seeds.
    assert_eq!(set.rows.len(), 7);
    assert_eq!(set.rows[0].response, "Acceleration of car body");
    assert_eq!(set.rows[6].response, "Displacement of track plate");
    let text = set.to_string();
    assert!(
        text.starts_with(
            "Table 3 — improved (paper parameters) vs traditional (Zhai–Sun): median and range \
             over 4 irregularity seeds (1–4)"
        ),
        "{text}"
    );
    // Each row: paper value, median and range of |σa/σb − 1|, of σa/σb, median std(a−b)/std(b).
    let wheelset = text
        .lines()
        .find(|l| l.starts_with("Acceleration of wheelset"))
        .expect("wheelset row");
    let fields: Vec<&str> = wheelset
        .trim_start_matches("Acceleration of wheelset")
        .split_whitespace()
        .collect();
    assert_eq!(
        fields,
        [
            "0.0024",
            "0.0150",
            "0.0050–0.0300",
            "0.9975",
            "0.9700–1.0200",
            "0.2500"
        ],
        "{wheelset}"
    );
    // Seeds that are not a run are listed.
    let set = table3_set("x", &[2, 5, 9], &samples[..3]);
    assert!(set
        .to_string()
        .contains("over 3 irregularity seeds (2, 5, 9)"));
    let set = table3_set("x", &[5], &samples[..1]);
    assert!(set.to_string().contains("over 1 irregularity seed (5)"));
}

#[test]
fn the_documented_seed_set() {
    // docs/validation.md §2 states seeds 1–20.
    assert_eq!(
        TABLE3_SEEDS.collect::<Vec<u64>>(),
        (1..=20).collect::<Vec<u64>>()
    );
}

fn row(setting: &str, peaks: [f64; 2], seconds: f64) -> ConvergenceRow {
    ConvergenceRow {
        setting: setting.into(),
        integrator: Integrator::Split,
        modes: (200, 10, 200),
        dt_s: 1e-4,
        dt_limit_s: 1.3e-4,
        peaks: vec![
            ("wheelset_acc_peak".into(), peaks[0]),
            ("slab_acc_at_mid_peak".into(), peaks[1]),
        ],
        times_s: RunTimes {
            preparation: 0.25,
            integration: seconds - 0.25,
        },
    }
}

fn case(converged: bool) -> CaseStudy {
    CaseStudy {
        case: "intact".into(),
        reference: Reference {
            refinement: Refinement::STUDY,
            levels: vec![
                row("level 0", [40.5, 3.2], 2.0),
                row("level 1", [40.0, 4.0], 8.0),
            ],
            converged,
        },
        rows: vec![row("coarse", [39.0, 2.0], 1.0)],
    }
}

#[test]
fn convergence_errors_against_the_refined_reference() {
    let study = case(true);
    let reference = &study.reference;
    assert_eq!(reference.row().setting, "level 1");
    // coarse / reference − 1 = 39/40 − 1 = −0.025 and 2/4 − 1 = −0.5.
    let e = reference.errors(&study.rows[0]);
    assert!(close(e[0], -0.025) && close(e[1], -0.5), "{e:?}");
    assert_eq!(reference.errors(reference.row()), [0.0, 0.0]);
    // Last change of the reference: 40/40.5 − 1 = −1/81 and 4/3.2 − 1 = 0.25.
    let c = reference.last_change();
    assert!(
        (c[0] + 1.0 / 81.0).abs() < 1e-15 && (c[1] - 0.25).abs() < 1e-15,
        "{c:?}"
    );
    // A channel the reference lacks is NaN, not another channel's value.
    let mut other = study.rows[0].clone();
    other.peaks.reverse();
    other.peaks[0].0 = "bogie_acc_peak".into();
    let e = reference.errors(&other);
    assert!(e[0].is_nan() && close(e[1], -0.025), "{e:?}");
    let text = study.to_string();
    let line = |start: &str| -> Vec<String> {
        text.lines()
            .rfind(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no line {start}: {text}"))
            .trim_start_matches(start)
            .split_whitespace()
            .map(String::from)
            .collect()
    };
    // Each row: scheme, modes, dt, dt limit, its errors in % and its cost (preparation +
    // integration, s).
    assert_eq!(
        line("coarse"),
        [
            "split",
            "200/10/200",
            "1.00e-4",
            "1.30e-4",
            "-2.50",
            "-50.00",
            "1.00"
        ]
    );
    assert_eq!(line("reference's last change, %"), ["-1.235", "+25.000"]);
    assert!(text.contains("reference: level 1: converged"), "{text}");
    assert!(!text.contains("NOT CONVERGED"), "{text}");
    // Stopped by the cap, the reference says so.
    let text = case(false).to_string();
    assert!(
        text.contains("reference: level 1: NOT CONVERGED: the cap of NM 3200"),
        "{text}"
    );
}
