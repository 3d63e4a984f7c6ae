//! The sampled-study commands end to end on tiny runs: `sample` writes the design's points,
//! `run --points` runs them exactly like the study itself, `analyze` reports failed design
//! points and drops their groups explicitly, and Ctrl-C (SIGINT to a real child) stops a
//! campaign cleanly (exit 130) so that a rerun completes it with every run exactly once.

mod study_support;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output, Stdio};

use serde_json::{json, Value};
use study_support::{
    f64_bits, read_table, scratch, send_signal, small_base, strings, u64s, wait_for, write_study,
};

const BIN: &str = env!("CARGO_BIN_EXE_slabtrack");

fn slabtrack(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).to_string()
}

/// Saltelli, N = 4, over speed and time step: time steps above the stability limit
/// (about 2.2e-4 s for this model) fail at run time.
fn failing_study() -> Value {
    let mut base = small_base();
    base["run"]["dt_s"] = json!(1e-4);
    json!({
        "name": "failing",
        "base": base,
        "sampling": { "method": "saltelli", "samples": 4, "seed": 1 },
        "parameters": [
            { "path": "run.speed_kmh", "distribution": "uniform", "low": 250, "high": 350 },
            { "path": "run.dt_s", "distribution": "log_uniform", "low": 1e-5, "high": 1e-3 }
        ]
    })
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

#[test]
fn sample_run_points_and_analyze_with_failed_points() {
    let dir = scratch("sens-cli");
    let study = write_study(&dir, "failing.json", &failing_study());
    let pts = dir.join("points.parquet");
    let o = slabtrack(&["sample", p(&study), "--out", p(&pts)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let (schema, cols, rows) = read_table(&pts);
    assert_eq!(rows, 16);
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    assert_eq!(
        names,
        [
            "run.speed_kmh",
            "run.dt_s",
            "design_block",
            "design_index",
            "design_step",
            "run_id"
        ]
    );
    assert!(schema.metadata().contains_key("design"));

    let a = dir.join("a");
    let o = slabtrack(&["run", p(&study), "--out", p(&a), "-j", "2"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let b = dir.join("b");
    let o = slabtrack(&[
        "run",
        p(&study),
        "--points",
        p(&pts),
        "--out",
        p(&b),
        "-j",
        "2",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    let (_, ca, _) = read_table(&a.join("metrics.parquet"));
    let (_, cb, _) = read_table(&b.join("metrics.parquet"));
    assert_eq!(strings(&ca, "run_id"), strings(&cols, "run_id"));
    for c in ["run_id", "design_block", "status", "params_json"] {
        assert_eq!(strings(&ca, c), strings(&cb, c), "{c}");
    }
    assert_eq!(u64s(&ca, "design_index"), u64s(&cb, "design_index"));
    for c in ["run.dt_s", "contact_force_peak", "slab_acc_at_defect1_peak"] {
        assert_eq!(f64_bits(&ca, c), f64_bits(&cb, c), "{c}");
    }
    let failed = strings(&ca, "status")
        .iter()
        .filter(|s| s.as_deref() == Some("failed"))
        .count();
    assert!(failed > 0 && failed < 16, "{failed} failed");
    // Resume with the same points file changes nothing (and the points are the study's own
    // design, so the study's directory accepts them too); other points are refused.
    for out in [&b, &a] {
        let o = slabtrack(&["run", p(&study), "--points", p(&pts), "--out", p(out)]);
        assert!(text(&o.stderr).contains("unchanged"), "{}", text(&o.stderr));
    }
    let mut other = failing_study();
    other["sampling"]["seed"] = json!(2);
    let other = write_study(&dir, "other.json", &other);
    let pts2 = dir.join("points2.parquet");
    assert!(slabtrack(&["sample", p(&other), "--out", p(&pts2)])
        .status
        .success());
    let o = slabtrack(&["run", p(&study), "--points", p(&pts2), "--out", p(&b)]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(
        err.contains("planned differently") && err.contains("points file"),
        "{err}"
    );

    let o = slabtrack(&[
        "analyze",
        p(&a),
        "--metric",
        "contact_force_peak",
        "--bootstrap",
        "100",
    ]);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    assert!(o.status.success(), "{err}");
    assert!(err.contains(&format!("{failed} run(s) failed")), "{err}");
    assert!(
        err.contains("dropped") && err.contains("incomplete design group"),
        "{err}"
    );
    assert!(out.contains("run.speed_kmh") && out.contains("S1"), "{out}");
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(a.join("sensitivity_contact_force_peak.json")).unwrap(),
    )
    .unwrap();
    let an = &report["analysis"];
    let dropped = an["dropped"].as_array().unwrap();
    assert!(!dropped.is_empty());
    assert_eq!(an["groups"], 4);
    assert_eq!(
        an["groups_used"].as_u64().unwrap() as usize,
        4 - dropped.len()
    );
    let failed_listed: usize = dropped
        .iter()
        .map(|g| g["failed"].as_array().unwrap().len())
        .sum();
    assert_eq!(failed_listed, failed, "every failed point is reported");
    let (_, idx, n) = read_table(&a.join("sensitivity_contact_force_peak.parquet"));
    assert_eq!(n, 2);
    assert_eq!(
        strings(&idx, "parameter"),
        vec![
            Some("run.speed_kmh".to_string()),
            Some("run.dt_s".to_string())
        ]
    );

    // A metric that does not exist is refused, naming the file and the metric.
    let o = slabtrack(&["analyze", p(&a), "--metric", "slab_acc_peak"]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(
        err.contains("metrics.parquet") && err.contains("'slab_acc_peak'"),
        "{err}"
    );
    assert!(
        err.contains("slab_acc_at_defect1_peak"),
        "suggests close names: {err}"
    );
}

#[test]
fn ctrl_c_stops_cleanly_and_a_rerun_completes_every_run_exactly_once() {
    let dir = scratch("sens-sigint");
    let mut study = failing_study();
    study["name"] = json!("sigint");
    study["base"]["run"]["dt_s"] = json!("auto");
    study["sampling"] = json!({ "method": "latin", "samples": 64, "seed": 5 });
    study["parameters"] = json!([
        { "path": "run.speed_kmh", "distribution": "uniform", "low": 250, "high": 350 }
    ]);
    let study = write_study(&dir, "sigint.json", &study);
    let out = dir.join("out");
    let args = [
        "run",
        p(&study),
        "--out",
        p(&out),
        "-j",
        "1",
        "--histories",
        "--flush-rows",
        "1000",
    ];
    let child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for a few finished runs (their histories files), then interrupt.
    let hist = out.join("histories");
    wait_for("histories", || {
        std::fs::read_dir(&hist).map_or(0, |d| d.count()) >= 3
    });
    send_signal(&child, "INT");
    let o = child.wait_with_output().unwrap();
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(err.contains("Rerun the same command to resume"), "{err}");
    assert!(!out.join("metrics.parquet").exists());
    // The finished rows were flushed to a part although --flush-rows was not reached.
    let parts: Vec<_> = std::fs::read_dir(out.join("parts"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let flushed: usize = parts.iter().map(|p| read_table(p).2).sum();
    assert!((3..64).contains(&flushed), "{flushed} rows flushed");

    let o = slabtrack(&args);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let e = text(&o.stderr);
    assert!(
        e.contains(&format!(
            "{} run now, {flushed} already finished",
            64 - flushed
        )),
        "{e}"
    );
    let (_, cols, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 64);
    assert_eq!(u64s(&cols, "plan_index"), (0..64).collect::<Vec<u64>>());
    let ids: BTreeSet<_> = strings(&cols, "run_id").into_iter().collect();
    assert_eq!(ids.len(), 64, "every run exactly once");
    assert!(!out.join("parts").exists());
}
