//! Planner contract: exact ranges, cartesian order (first axis slowest) and zip groups, stable
//! run ids across studies, and every refusal naming the study file, the axis and the value.

mod study_support;

use serde_json::{json, Value};
use slabtrack::study::{AxisKind, AxisValue, Plan, PlanOptions};
use study_support::small_base;

const FILE: &str = "studies/test.json";

fn plan(study: Value) -> slabtrack::Result<Plan> {
    plan_with(study, PlanOptions::default())
}

fn plan_with(study: Value, opts: PlanOptions) -> slabtrack::Result<Plan> {
    let study = slabtrack::study::Study::from_json_str(&study.to_string(), FILE)?;
    Plan::new(study, FILE, opts)
}

fn study(axes: Value) -> Value {
    json!({ "name": "t", "base": small_base(), "axes": axes })
}

/// Plans `s`, expects a refusal and checks that its message contains every needle.
fn refused(s: Value, needles: &[&str]) -> String {
    let msg = match plan(s) {
        Ok(p) => panic!("expected a refusal, planned {} runs", p.runs.len()),
        Err(e) => e.to_string(),
    };
    assert!(
        msg.starts_with(FILE),
        "message does not name the file: {msg}"
    );
    for n in needles {
        assert!(msg.contains(n), "message lacks {n:?}: {msg}");
    }
    msg
}

fn floats(p: &Plan, axis: usize) -> Vec<f64> {
    p.runs
        .iter()
        .map(|r| match &r.varied[axis] {
            AxisValue::Float(x) => *x,
            other => panic!("not a float: {other:?}"),
        })
        .collect()
}

#[test]
fn cartesian_order_is_nested_loops_in_file_order() {
    let p = plan(study(json!([
        { "path": "run.speed_kmh", "values": [200, 300] },
        { "path": "track.defects.0.length_m", "values": [0.5, 1.0, 1.5] },
        { "path": "track.mortar.stiffness_n_per_m2", "values": [1e9, 2e9] }
    ])))
    .unwrap();
    let got: Vec<(f64, f64, f64)> = (0..p.runs.len())
        .map(|i| (floats(&p, 0)[i], floats(&p, 1)[i], floats(&p, 2)[i]))
        .collect();
    let mut want = Vec::new();
    for s in [200.0, 300.0] {
        for l in [0.5, 1.0, 1.5] {
            for k in [1e9, 2e9] {
                want.push((s, l, k));
            }
        }
    }
    assert_eq!(got, want);
    assert_eq!(p.shape(), vec![2, 3, 2]);
    for (i, r) in p.runs.iter().enumerate() {
        assert_eq!(r.index, i as u64);
        assert_eq!(r.spec.params().run.speed_kmh, want[i].0);
        assert_eq!(r.spec.params().track.defects[0].length_m, want[i].1);
        assert_eq!(r.spec.params().track.mortar.stiffness_n_per_m2, want[i].2);
    }
}

#[test]
fn zip_group_acts_as_one_axis_at_its_first_member() {
    let mut s = study(json!([
        { "path": "track.defects.0.length_m", "values": [0.0, 0.65, 1.3] },
        { "path": "run.speed_kmh", "values": [200, 300] },
        { "path": "track.defects.0.start_m", "values": [15.0, 14.675, 14.35] }
    ]));
    s["zip"] = json!([["track.defects.0.length_m", "track.defects.0.start_m"]]);
    let p = plan(s).unwrap();
    assert_eq!(p.shape(), vec![3, 2]);
    let rows: Vec<(f64, f64, f64)> = p
        .runs
        .iter()
        .map(|r| {
            let d = &r.spec.params().track.defects[0];
            (d.length_m, r.spec.params().run.speed_kmh, d.start_m)
        })
        .collect();
    assert_eq!(
        rows,
        vec![
            (0.0, 200.0, 15.0),
            (0.0, 300.0, 15.0),
            (0.65, 200.0, 14.675),
            (0.65, 300.0, 14.675),
            (1.3, 200.0, 14.35),
            (1.3, 300.0, 14.35),
        ]
    );
}

#[test]
fn step_ranges_count_steps_exactly() {
    let p = plan(study(json!([
        { "path": "track.defects.0.length_m", "range": { "from": 0, "to": 3.9, "step": 0.65 } }
    ])))
    .unwrap();
    assert_eq!(floats(&p, 0), vec![0.0, 0.65, 1.3, 1.95, 2.6, 3.25, 3.9]);
    let p = plan(study(json!([
        { "path": "run.speed_kmh", "range": { "from": 200, "to": 400, "step": 50 } }
    ])))
    .unwrap();
    assert_eq!(floats(&p, 0), vec![200.0, 250.0, 300.0, 350.0, 400.0]);
}

#[test]
fn count_ranges_include_both_ends_and_may_descend() {
    let p = plan(study(json!([
        { "path": "track.mortar.stiffness_n_per_m2",
          "range": { "from": 0.625e9, "to": 1.875e9, "count": 3 } }
    ])))
    .unwrap();
    assert_eq!(floats(&p, 0), vec![0.625e9, 1.25e9, 1.875e9]);
    let p = plan(study(json!([
        { "path": "track.defects.0.start_m", "range": { "from": 15, "to": 14.35, "count": 3 } }
    ])))
    .unwrap();
    assert_eq!(floats(&p, 0), vec![15.0, 14.675, 14.35]);
    let p = plan(study(json!([
        { "path": "run.speed_kmh", "range": { "from": 300, "to": 300, "count": 1 } }
    ])))
    .unwrap();
    assert_eq!(floats(&p, 0), vec![300.0]);
}

#[test]
fn axis_kinds_follow_the_field() {
    let p = plan(study(json!([
        { "path": "irregularity.seed", "range": { "from": 1, "to": 3, "step": 1 } },
        { "path": "track.mortar.model", "values": ["discrete", "continuous"] },
        { "path": "track.fastener.stiffness_n_per_m", "values": [6e7] }
    ])))
    .unwrap();
    let kinds: Vec<AxisKind> = p.axes.iter().map(|a| a.kind).collect();
    assert_eq!(kinds, vec![AxisKind::UInt, AxisKind::Str, AxisKind::Float]);
    assert_eq!(p.axes[0].values[2], AxisValue::UInt(3));
    assert_eq!(p.runs[5].spec.params().irregularity.seed, 3);
    assert_eq!(
        p.runs[5].spec.params().track.mortar.model.to_string(),
        "continuous"
    );
    assert_eq!(p.axes[2].unit, Some("N/m"));
    assert_eq!(p.axes[0].unit, None);
}

#[test]
fn same_point_in_two_studies_has_the_same_id() {
    let a = plan(study(json!([
        { "path": "run.speed_kmh", "values": [250, 300] }
    ])))
    .unwrap();
    let mut base = small_base();
    base["run"]["speed_kmh"] = json!(300.0);
    let b = plan(json!({
        "name": "other",
        "base": base,
        "axes": [{ "path": "track.defects.0.length_m", "range": { "from": 0.5, "to": 1.0, "step": 0.5 } }]
    }))
    .unwrap();
    // a[1] = speed 300, length 1.0 (base); b[1] = length 1.0, speed 300 (base).
    assert_eq!(a.runs[1].run_id, b.runs[1].run_id);
    assert_eq!(a.runs[1].params_json, b.runs[1].params_json);
    assert_ne!(a.runs[0].run_id, a.runs[1].run_id);
    assert_ne!(b.runs[0].run_id, b.runs[1].run_id);
    assert_eq!(a.runs[1].run_id.len(), 16);
    assert!(a.runs[1].run_id.chars().all(|c| c.is_ascii_hexdigit()));
    // Planning twice gives the same ids.
    let again = plan(study(json!([
        { "path": "run.speed_kmh", "values": [250, 300] }
    ])))
    .unwrap();
    assert_eq!(again.digest(), a.digest());
}

#[test]
fn refuses_an_empty_axis() {
    refused(
        study(json!([{ "path": "run.speed_kmh", "values": [] }])),
        &["axis 'run.speed_kmh'", "no values"],
    );
    refused(
        study(
            json!([{ "path": "run.speed_kmh", "range": { "from": 300, "to": 200, "step": 50 } }]),
        ),
        &["axis 'run.speed_kmh'", "from 300 to 200", "empty range"],
    );
    refused(
        study(
            json!([{ "path": "run.speed_kmh", "range": { "from": 200, "to": 300, "count": 0 } }]),
        ),
        &["axis 'run.speed_kmh'", "count 0", "empty range"],
    );
}

#[test]
fn refuses_zero_and_negative_steps() {
    refused(
        study(json!([{ "path": "run.speed_kmh", "range": { "from": 200, "to": 300, "step": 0 } }])),
        &["axis 'run.speed_kmh' value step 0", "above zero"],
    );
    refused(
        study(
            json!([{ "path": "run.speed_kmh", "range": { "from": 300, "to": 200, "step": -50 } }]),
        ),
        &["axis 'run.speed_kmh' value step -50", "above zero"],
    );
}

#[test]
fn refuses_an_inexact_step() {
    refused(
        study(json!([{ "path": "track.defects.0.length_m",
                        "range": { "from": 0, "to": 1, "step": 0.3 } }])),
        &[
            "axis 'track.defects.0.length_m'",
            "step 0.3",
            "not a whole number",
        ],
    );
}

#[test]
fn refuses_a_range_with_both_or_neither_of_step_and_count() {
    refused(
        study(json!([{ "path": "run.speed_kmh",
                        "range": { "from": 200, "to": 300, "step": 50, "count": 3 } }])),
        &["axis 'run.speed_kmh'", "exactly one of `step` or `count`"],
    );
}

#[test]
fn refuses_a_duplicate_axis() {
    refused(
        study(json!([
            { "path": "run.speed_kmh", "values": [200] },
            { "path": "run.speed_kmh", "values": [300] }
        ])),
        &["axis 'run.speed_kmh'", "given twice"],
    );
}

#[test]
fn refuses_duplicate_values() {
    refused(
        study(json!([{ "path": "run.speed_kmh", "values": [200, 300, 200.0] }])),
        &["axis 'run.speed_kmh' value 200", "listed twice"],
    );
}

#[test]
fn refuses_unknown_field_paths() {
    refused(
        study(json!([{ "path": "track.mortar.stifness", "values": [1e9] }])),
        &[
            "axis 'track.mortar.stifness'",
            "unknown field path",
            "no field `stifness`",
            "stiffness_n_per_m2",
        ],
    );
    refused(
        study(json!([{ "path": "track.defects.1.start_m", "values": [3.0] }])),
        &[
            "axis 'track.defects.1.start_m'",
            "unknown field path",
            "index 1 does not exist",
        ],
    );
    refused(
        study(json!([{ "path": "track.mortar", "values": [1e9] }])),
        &["axis 'track.mortar'", "an object"],
    );
}

#[test]
fn refuses_values_the_field_cannot_take() {
    refused(
        study(json!([{ "path": "track.mortar.model", "values": ["discrete", "spongy"] }])),
        &[
            "axis 'track.mortar.model' value \"spongy\"",
            "unknown variant",
        ],
    );
    refused(
        study(json!([{ "path": "irregularity.seed", "values": [1, 2.5] }])),
        &["axis 'irregularity.seed' value 2.5", "whole numbers"],
    );
    refused(
        study(json!([{ "path": "run.speed_kmh", "values": [300, -10] }])),
        &["axis 'run.speed_kmh' value -10", "above zero"],
    );
}

#[test]
fn refuses_a_defect_outside_the_track() {
    refused(
        study(json!([{ "path": "track.defects.0.length_m", "values": [1.0, 120] }])),
        &[
            "axis 'track.defects.0.length_m' value 120",
            "must lie inside the computed track",
        ],
    );
    // The refused field is not an axis: every varied value of the point is named.
    refused(
        study(json!([
            { "path": "run.speed_kmh", "values": [200, 300] },
            { "path": "track.defects.0.start_m", "values": [14.5, 29.5] }
        ])),
        &[
            "run 1 (run.speed_kmh = 200, track.defects.0.start_m = 29.5)",
            "`track.defects.0.length_m` = 1",
            "must lie inside",
        ],
    );
}

#[test]
fn refuses_a_grid_over_its_cap_unless_allowed() {
    let mut s = study(json!([
        { "path": "run.speed_kmh", "values": [200, 300] },
        { "path": "track.defects.0.length_m", "values": [0.5, 1.0, 1.5] }
    ]));
    s["max_runs"] = json!(5);
    refused(
        s.clone(),
        &[
            "run.speed_kmh (2) × track.defects.0.length_m (3)",
            "6 runs",
            "cap of 5",
            "--allow-large",
        ],
    );
    let p = plan_with(s, PlanOptions { allow_large: true }).unwrap();
    assert_eq!(p.runs.len(), 6);
    // The default cap is 100 000.
    refused(
        study(json!([
            { "path": "run.speed_kmh", "range": { "from": 1, "to": 1000, "step": 1 } },
            { "path": "irregularity.seed", "range": { "from": 1, "to": 1000, "step": 1 } }
        ])),
        &[
            "run.speed_kmh (1000) × irregularity.seed (1000)",
            "1000000 runs",
            "cap of 100000",
        ],
    );
}

#[test]
fn refuses_zip_groups_of_unequal_length_or_unknown_members() {
    let axes = json!([
        { "path": "track.defects.0.length_m", "values": [0.5, 1.0] },
        { "path": "track.defects.0.start_m", "values": [14.0, 14.5, 15.0] }
    ]);
    let mut s = study(axes.clone());
    s["zip"] = json!([["track.defects.0.length_m", "track.defects.0.start_m"]]);
    refused(
        s,
        &[
            "zip group 1",
            "axis 'track.defects.0.length_m' has 2 values",
            "axis 'track.defects.0.start_m' has 3",
            "equal lengths",
        ],
    );
    let mut s = study(axes);
    s["zip"] = json!([["track.defects.0.length_m", "run.speed_kmh"]]);
    refused(
        s,
        &["zip group 1", "'run.speed_kmh' is not the path of an axis"],
    );
}

#[test]
fn refuses_unknown_study_fields_and_bad_base() {
    let mut s = study(json!([{ "path": "run.speed_kmh", "values": [200] }]));
    s["axis"] = json!([]);
    refused(s, &["unknown field `axis`"]);
    let mut s = study(json!([{ "path": "run.speed_kmh", "values": [200] }]));
    s["base"]["track"]["mortar"]["stifness"] = json!(1);
    refused(s, &["base.track.mortar", "unknown field `stifness`"]);
}

#[test]
fn bundled_studies_plan() {
    let root = env!("CARGO_MANIFEST_DIR");
    let smoke = Plan::from_file(
        &std::path::Path::new(root).join("studies/smoke.json"),
        PlanOptions::default(),
    )
    .unwrap();
    assert!(smoke.runs.len() <= 10);
    let sens = Plan::from_file(
        &std::path::Path::new(root).join("studies/sensitivity.json"),
        PlanOptions::default(),
    )
    .unwrap();
    assert_eq!(sens.runs.len(), 105);
    assert_eq!(sens.shape(), vec![5, 7, 3]);
    for r in &sens.runs {
        let d = &r.spec.params().track.defects[0];
        assert!(
            (d.centre_m() - 50.0).abs() < 1e-9,
            "defect centred at mid-track"
        );
    }
    let summary = sens.summary(5);
    assert!(summary.contains("105 run(s) (5 × 7 × 3)"), "{summary}");
    assert!(summary.contains("… 100 more run(s)"), "{summary}");
}

#[test]
fn a_dataset_study_given_to_the_planner_points_to_the_dataset_command() {
    let mut s = study(json!([{ "path": "run.speed_kmh", "values": [300] }]));
    s["dataset"] = json!({ "wayside": { "positions_m": [15.0] } });
    refused(s, &[FILE, "unknown field `dataset`", "slabtrack dataset"]);
}
