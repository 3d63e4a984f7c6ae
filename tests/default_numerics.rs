//! The default numerics (docs/guide/run-files.md "Converged numerics"): a run file that states
//! none gets the split scheme, rail modes by fastener resolution, support-layer modes by density
//! and `dt_s: "auto"`, resolved for its own track and recorded in its parameters; the Timoshenko
//! rail falls back to Zhai's method at the paper's NM; the paper's numerics are one stated option
//! that gives the pinned golden runs; study points resolve their own numerics and never share
//! run ids with points run at other numerics; and the default run's peaks stay within the
//! targets when NM is doubled and Δt halved (the rail acceleration's is open: an ignored test).

use std::path::Path;

use serde_json::{json, Value};
use slabtrack::params::{Auto, Integrator, Modes, RailBeam, TrackOperator};
use slabtrack::solve::prepare;
use slabtrack::study::{Plan, PlanOptions, Study};
use slabtrack::RunParams;

/// The issue's run file: the paper's physics, no numerics stated.
const NO_NUMERICS: &str = r#"{"preset": "paper", "irregularity": {"source": "german_low",
    "seed": 1}, "run": {"speed_kmh": 300}}"#;

fn read(text: &str) -> RunParams {
    RunParams::from_json_str(text, "test.json").expect("the run file reads")
}

fn with(value: Value) -> RunParams {
    RunParams::from_overrides(value, "test.json").expect("the run file reads")
}

#[test]
fn run_file_without_numerics_gets_split_fastener_modes_and_auto_dt_in_its_record() {
    let p = read(NO_NUMERICS);
    assert_eq!(p.run.integrator, Integrator::Split);
    // 3.25 modes per 0.65 m fastener spacing over 100 m; 3 support modes per metre; 10 per slab.
    assert_eq!(p.run.modes.rail, Auto::Value(500));
    assert_eq!(p.run.modes.slab, Auto::Value(10));
    assert_eq!(p.run.modes.support, Auto::Value(300));
    assert_eq!(p.run.dt_s, Auto::Auto);
    // What every output records: the resolved scheme and counts, not "auto".
    let rec = p.to_json();
    assert_eq!(rec["run"]["integrator"], json!("split"));
    assert_eq!(rec["run"]["modes"]["rail"], json!(500));
    assert_eq!(rec["run"]["modes"]["support"], json!(300));
    assert_eq!(rec["run"]["dt_s"], json!("auto"));
    // The record reads back to the same parameters (a stored run is re-read as resolved).
    assert_eq!(RunParams::from_resolved_value(rec, "record").unwrap(), p);
    // The step it resolves to is the safety fraction of the split scheme's own limit.
    let pr = prepare(&p.resolve().unwrap()).expect("prepare");
    assert_eq!(pr.spec.integrator(), Integrator::Split);
    assert_eq!(
        (
            pr.spec.modes().rail,
            pr.spec.modes().slab,
            pr.spec.modes().support
        ),
        (500, 10, 300)
    );
    let want = p.run.dt_safety * pr.stability.dt_max_s;
    assert!(
        (pr.dt_s - want).abs() <= 1e-3 * want,
        "Δt {:e} vs 0.8 × limit {want:e}",
        pr.dt_s
    );
    // The Rust default is the same resolution on the default track.
    let d = RunParams::default();
    assert_eq!(
        (d.run.integrator, d.run.modes.clone(), d.run.dt_s),
        (p.run.integrator, p.run.modes.clone(), p.run.dt_s)
    );
}

#[test]
fn default_counts_follow_the_track_and_stated_numerics_are_kept() {
    let long = with(json!({"track": {"length_m": 200}}));
    assert_eq!(long.run.modes.rail, Auto::Value(1000), "5 per metre");
    assert_eq!(long.run.modes.support, Auto::Value(600), "3 per metre");
    assert_eq!(long.run.modes.slab, Auto::Value(10), "per slab");
    // The rail rule is per fastener spacing: d = 0.5 m gives 3.25 × 100 / 0.5 = 650.
    let dense = with(json!({"track": {"fastener": {"spacing_m": 0.5}}}));
    assert_eq!(dense.run.modes.rail, Auto::Value(650));
    assert_eq!(
        Modes::resolving(&dense.track).rail,
        dense.run.modes.rail,
        "one rule"
    );
    // Stated values stay, each on its own; "auto" counts keep their frequency-cutoff meaning.
    let stated = with(json!({"track": {"length_m": 200},
        "run": {"integrator": "zhai", "modes": {"rail": 300, "support": "auto"}}}));
    assert_eq!(stated.run.integrator, Integrator::Zhai);
    assert_eq!(stated.run.modes.rail, Auto::Value(300));
    assert_eq!(stated.run.modes.support, Auto::Auto);
    assert_eq!(stated.run.modes.slab, Auto::Value(10));
    // "integrator": "auto" is the same as leaving it out.
    let auto = with(json!({"run": {"integrator": "auto"}}));
    assert_eq!(auto, read(r#"{}"#));
}

#[test]
fn timoshenko_rail_falls_back_to_zhai_at_the_paper_rail_density() {
    let p = with(json!({"track": {"rail": {"beam": "timoshenko"}},
        "run": {"track_operator": "dense"}}));
    assert_eq!(p.run.integrator, Integrator::Zhai);
    assert_eq!(p.run.modes.rail, Auto::Value(200));
    assert_eq!(p.run.modes.support, Auto::Value(300));
    assert_eq!(p.run.dt_s, Auto::Auto);
    assert_eq!(Integrator::for_rail(RailBeam::Timoshenko), Integrator::Zhai);
    assert_eq!(p.run.track_operator, TrackOperator::Dense);
    p.resolve().expect("the fallback is a valid run");
    // Stating the split scheme with that rail is refused, saying what to change.
    let bad = with(json!({"track": {"rail": {"beam": "timoshenko"}},
        "run": {"integrator": "split", "track_operator": "dense"}}));
    let msg = bad.resolve().unwrap_err().to_string();
    assert!(
        msg.contains("run.integrator") && msg.contains("zhai"),
        "message must say to use zhai: {msg}"
    );
}

#[test]
fn paper_numerics_option_gives_the_golden_runs() {
    // tests/golden.rs pins the metrics' hashes of tests/golden/*.json (the paper's numerics as
    // a run file states them); the bundled studies with `set_paper_numerics` are those runs.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for case in ["improved", "defect", "traditional"] {
        let golden = RunParams::from_json_file(&root.join(format!("tests/golden/{case}.json")))
            .expect("golden run file");
        assert_eq!(golden.run.integrator, Integrator::Zhai, "{case} pins zhai");
        let mut bundled =
            RunParams::from_json_file(&root.join(format!("studies/paper-{case}.json")))
                .expect("bundled study");
        assert_eq!(bundled.run.integrator, Integrator::Split, "{case} default");
        bundled.set_paper_numerics();
        assert_eq!(bundled, golden, "{case}");
    }
}

fn plan(base: Value, axes: Value) -> Plan {
    let study = json!({"name": "t", "base": base, "axes": axes});
    let study = Study::from_json_str(&study.to_string(), "t.json").expect("study");
    Plan::new(study, "t.json", PlanOptions::default()).expect("plan")
}

#[test]
fn study_points_resolve_their_own_numerics_and_never_share_ids_with_other_numerics() {
    let base = json!({"preset": "paper", "irregularity": {"source": "none"},
        "track": {"length_m": 60},
        "run": {"end_front_wheel_m": 50, "window_front_wheel_m": [30, 50]}});
    let p = plan(
        base.clone(),
        json!([{"path": "track.length_m", "values": [60, 80]}]),
    );
    let counts: Vec<_> = p
        .runs
        .iter()
        .map(|r| {
            (
                r.spec.params().run.modes.rail,
                r.spec.params().run.modes.support,
            )
        })
        .collect();
    assert_eq!(
        counts,
        [
            (Auto::Value(300), Auto::Value(180)),
            (Auto::Value(400), Auto::Value(240))
        ],
        "each point's counts follow its own track length"
    );
    // The same points at the paper's numerics (what a study without numerics resolved to before
    // the defaults changed) are other runs: a campaign recorded with them is not resumed.
    let mut paper = base;
    paper["run"]["integrator"] = json!("zhai");
    paper["run"]["dt_s"] = json!(1e-4);
    paper["run"]["modes"] = json!({"rail": 200, "slab": 10, "support": 200});
    let q = plan(
        paper,
        json!([{"path": "track.length_m", "values": [60, 80]}]),
    );
    for (a, b) in p.runs.iter().zip(&q.runs) {
        assert_ne!(a.run_id, b.run_id, "run ids must tell the numerics apart");
    }
    assert_ne!(p.digest(), q.digest(), "the campaign's plan digest differs");
}

/// Peaks the convergence targets name (std for the contact force), by metric; the rail
/// acceleration last.
const PEAKS: [&str; 10] = [
    "car_body_acc_peak",
    "bogie_acc_peak",
    "wheelset_acc_peak",
    "contact_force_peak",
    "contact_force_std",
    "rail_disp_at_30m_peak",
    "slab_disp_at_30m_peak",
    "support_disp_at_30m_peak",
    "slab_acc_at_30m_peak",
    "rail_acc_at_30m_peak",
];

/// A cheap refinement study on a 60 m track at the default numerics (split, NM = 300 = 3.25
/// per fastener spacing, NMSS = 180, NMS = 10, Δt auto), every wheel passing the observation
/// point at 30 m: the runs with NM doubled (Δt auto again) and with Δt halved. Returns, per
/// refinement and metric of `metrics`, the relative change of the peak against the default.
fn refinement_changes(metrics: &[&str]) -> Vec<(String, f64)> {
    let file = json!({"preset": "paper", "track": {"length_m": 60},
        "irregularity": {"source": "german_low", "seed": 1},
        "run": {"speed_kmh": 300, "start_rear_wheel_m": 1, "end_front_wheel_m": 55,
                "window_front_wheel_m": [35, 55], "observe_at_m": [30]}});
    let default = with(file);
    assert_eq!(default.run.modes.rail, Auto::Value(300));
    let run = |p: &RunParams| {
        prepare(&p.resolve().unwrap())
            .and_then(|pr| pr.run())
            .expect("run")
    };
    let base = run(&default);
    let mut finer_nm = default.clone();
    finer_nm.run.modes.rail = Auto::Value(600);
    let mut half_dt = default.clone();
    half_dt.run.dt_s = Auto::Value(0.5 * base.info.dt_s);
    let mut changes = Vec::new();
    for (what, p) in [("NM x 2", finer_nm), ("dt / 2", half_dt)] {
        let out = run(&p);
        for m in metrics {
            let (a, b) = (base.metrics[*m], out.metrics[*m]);
            eprintln!(
                "{what}: {m} {a:.5e} -> {b:.5e} ({:+.2} %)",
                100.0 * (b / a - 1.0)
            );
            changes.push((format!("{what}: {m}"), b / a - 1.0));
        }
    }
    changes
}

/// The changes of [`refinement_changes`] at or above `tol`.
fn above(changes: &[(String, f64)], tol: f64) -> Vec<String> {
    changes
        .iter()
        .filter(|(_, c)| c.abs() >= tol)
        .map(|(what, c)| {
            format!(
                "{what} moved by {:+.2} % (target {} %)",
                100.0 * c,
                100.0 * tol
            )
        })
        .collect()
}

#[test]
fn default_run_peaks_move_less_than_2_percent_under_nm_doubling_and_dt_halving() {
    // Every peak but the rail acceleration must move by less than the 2 % the default was
    // chosen to meet against a converged run: the change under refinement estimates the
    // default's own error.
    let changes = refinement_changes(&PEAKS[..9]);
    let wrong = above(&changes, 0.02);
    assert!(wrong.is_empty(), "{wrong:#?}");
}

/// The rail acceleration, the stiffest channel, within its 3 % (measured +1.7 % for NM × 2,
/// −0.00 % for Δt / 2, with either mortar and NMSS 2 or 3 per metre). Engine 0.2.0 measured
/// +3.2 % here, with the automatic steps of its earlier, more conservative split limit.
#[test]
fn default_run_rail_acceleration_moves_less_than_3_percent_under_refinement() {
    let changes = refinement_changes(&PEAKS[9..]);
    let wrong = above(&changes, 0.03);
    assert!(wrong.is_empty(), "{wrong:#?}");
}
