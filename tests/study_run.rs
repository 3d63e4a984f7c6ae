//! Executor and aggregator contract: one typed, unit-annotated Parquet row per run equal to a
//! direct solve; bit-identical results for any -j; failures become rows; a killed campaign
//! resumes to exactly the uninterrupted result; reruns change nothing; a directory belongs to
//! one study; histories form a dataset keyed by run id.

mod study_support;

use std::path::Path;
use std::process::{Command, Stdio};

use arrow::datatypes::DataType;
use indicatif::ProgressBar;
use serde_json::{json, Value};
use slabtrack::study::{execute, CampaignOptions, Plan, PlanOptions, RunOptions, Study, Summary};
use slabtrack::{solve, RunParams};
use study_support::{
    column_values, f64_bits, finished_before, irregular_study, kill_when, parts_in, read_table,
    scratch, small_base, strings, u64s, write_study,
};

const BIN: &str = env!("CARGO_BIN_EXE_slabtrack");

fn plan_of(path: &Path) -> Plan {
    Plan::from_file(path, PlanOptions::default()).unwrap()
}

fn run_lib(study: &Path, out: &Path, opts: RunOptions) -> Summary {
    execute(&plan_of(study), out, &opts, &ProgressBar::hidden()).unwrap()
}

fn jobs(n: usize) -> RunOptions {
    RunOptions {
        campaign: CampaignOptions {
            jobs: Some(n),
            ..Default::default()
        },
        ..Default::default()
    }
}

/// 2 speeds × 2 seeds × 2 mortar models, German low irregularity: 8 small runs.
fn mixed_study() -> Value {
    let mut base = small_base();
    base["irregularity"] = json!({ "source": "german_low" });
    json!({
        "name": "mixed",
        "base": base,
        "axes": [
            { "path": "run.speed_kmh", "values": [250, 350] },
            { "path": "irregularity.seed", "range": { "from": 1, "to": 2, "step": 1 } },
            { "path": "track.mortar.model", "values": ["discrete", "continuous"] }
        ]
    })
}

#[test]
fn metrics_file_has_every_column_typed_with_units_and_equal_to_a_direct_solve() {
    let dir = scratch("columns");
    let study = write_study(&dir, "mixed.json", &mixed_study());
    let out = dir.join("out");
    let s = run_lib(&study, &out, jobs(2));
    assert_eq!((s.total, s.ran, s.ok, s.failed), (8, 8, 8, 0));
    let plan = plan_of(&study);
    let path = out.join("metrics.parquet");
    let (schema, cols, rows) = read_table(&path);
    assert_eq!(rows, 8);

    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let fixed = [
        "run_id",
        "plan_index",
        "run.speed_kmh",
        "irregularity.seed",
        "track.mortar.model",
        "status",
        "reason",
        "wall_time_s",
        "engine_version",
        "params_json",
    ];
    assert_eq!(&names[..fixed.len()], &fixed);
    let metric_names = &names[fixed.len()..];
    let mut sorted = metric_names.to_vec();
    sorted.sort_unstable();
    assert_eq!(metric_names, &sorted[..], "metric columns sorted");
    let ty = |n: &str| schema.field_with_name(n).unwrap().data_type().clone();
    let unit = |n: &str| {
        schema
            .field_with_name(n)
            .unwrap()
            .metadata()
            .get("unit")
            .cloned()
    };
    assert_eq!(ty("run_id"), DataType::Utf8);
    assert_eq!(ty("plan_index"), DataType::UInt64);
    assert_eq!(ty("run.speed_kmh"), DataType::Float64);
    assert_eq!(ty("irregularity.seed"), DataType::UInt64);
    assert_eq!(ty("track.mortar.model"), DataType::Utf8);
    assert_eq!(ty("wall_time_s"), DataType::Float64);
    assert!(schema.field_with_name("reason").unwrap().is_nullable());
    assert_eq!(unit("run.speed_kmh").as_deref(), Some("km/h"));
    assert_eq!(unit("wall_time_s").as_deref(), Some("s"));
    for (metric, u) in [
        ("contact_force_peak", "N"),
        ("contact_force_rms", "N"),
        ("car_body_acc_max", "m/s^2"),
        ("wheelset_acc_min", "m/s^2"),
        ("rail_disp_at_mid_max", "m"),
        ("slab_acc_at_defect1_peak", "m/s^2"),
        ("support_disp_at_defect1_std", "m"),
        ("contact_force_dynamic_factor", "1"),
        ("contact_force_unloading_rate", "1"),
        ("contact_loss_steps", "steps"),
    ] {
        assert_eq!(ty(metric), DataType::Float64, "{metric}");
        assert_eq!(unit(metric).as_deref(), Some(u), "{metric}");
    }
    for m in metric_names {
        assert!(unit(m).is_some(), "{m} has a unit");
    }

    let ids = strings(&cols, "run_id");
    let idx = u64s(&cols, "plan_index");
    let speeds = f64_bits(&cols, "run.speed_kmh");
    let seeds = u64s(&cols, "irregularity.seed");
    let models = strings(&cols, "track.mortar.model");
    let params = strings(&cols, "params_json");
    for (i, run) in plan.runs.iter().enumerate() {
        assert_eq!(idx[i], i as u64);
        assert_eq!(ids[i].as_deref(), Some(run.run_id.as_str()));
        assert_eq!(speeds[i], Some(run.spec.params().run.speed_kmh.to_bits()));
        assert_eq!(seeds[i], run.spec.params().irregularity.seed);
        assert_eq!(
            models[i].as_deref(),
            Some(run.spec.params().track.mortar.model.to_string().as_str())
        );
        let back: Value = serde_json::from_str(params[i].as_deref().unwrap()).unwrap();
        assert_eq!(
            RunParams::from_resolved_value(back, "row").unwrap(),
            *run.spec.params()
        );
        // The stored metrics are those of a direct solve, bit for bit.
        let direct = solve::prepare(&run.spec).unwrap().run().unwrap();
        assert_eq!(direct.metrics.len(), metric_names.len());
        for (name, value) in &direct.metrics {
            assert_eq!(f64_bits(&cols, name)[i], Some(value.to_bits()), "{name}");
        }
    }
    assert!(strings(&cols, "status")
        .iter()
        .all(|s| s.as_deref() == Some("ok")));
    assert!(strings(&cols, "reason").iter().all(Option::is_none));
    assert!(strings(&cols, "engine_version")
        .iter()
        .all(|v| v.as_deref() == Some(slabtrack::ENGINE_VERSION)));
    assert!(f64_bits(&cols, "wall_time_s")
        .iter()
        .all(|b| f64::from_bits(b.unwrap()) > 0.0));

    // Compressed, complete, and nothing half-written left around.
    let file = std::fs::File::open(&path).unwrap();
    let reader = parquet::file::serialized_reader::SerializedFileReader::new(file).unwrap();
    use parquet::file::reader::FileReader;
    let rg = reader.metadata().row_group(0);
    assert!(matches!(
        rg.column(0).compression(),
        parquet::basic::Compression::ZSTD(_)
    ));
    assert!(
        !out.join("parts").exists(),
        "parts removed after compaction"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .filter(|n| n.contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    assert_eq!(manifest["name"], "mixed");
    assert_eq!(manifest["runs"], 8);
    assert_eq!(manifest["engine_version"], slabtrack::ENGINE_VERSION);
}

#[test]
fn results_are_bit_identical_with_one_and_two_threads() {
    let dir = scratch("threads");
    let study = write_study(&dir, "mixed.json", &mixed_study());
    run_lib(&study, &dir.join("j1"), jobs(1));
    run_lib(&study, &dir.join("j2"), jobs(2));
    let a = column_values(&dir.join("j1/metrics.parquet"));
    let b = column_values(&dir.join("j2/metrics.parquet"));
    assert!(a.len() > 60);
    assert_eq!(a, b);
}

#[test]
fn rerun_after_completion_changes_nothing() {
    let dir = scratch("rerun");
    let study = write_study(&dir, "mixed.json", &mixed_study());
    let out = dir.join("out");
    run_lib(&study, &out, jobs(2));
    let path = out.join("metrics.parquet");
    let (bytes, mtime) = (
        std::fs::read(&path).unwrap(),
        std::fs::metadata(&path).unwrap().modified().unwrap(),
    );
    let s = run_lib(&study, &out, jobs(2));
    assert!(s.unchanged);
    assert_eq!((s.ran, s.skipped, s.ok), (0, 8, 8));
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    assert_eq!(std::fs::metadata(&path).unwrap().modified().unwrap(), mtime);
}

#[test]
fn failed_runs_become_rows_and_the_exit_code_says_so() {
    let dir = scratch("failures");
    let study = json!({
        "name": "failures",
        "base": small_base(),
        "axes": [
            { "path": "run.speed_kmh", "values": [250, 350] },
            { "path": "run.dt_s", "values": [1e-4, 5e-3] }
        ]
    });
    let study = write_study(&dir, "failures.json", &study);
    let out = dir.join("out");
    let run = |extra: &[&str]| {
        let o = Command::new(BIN)
            .arg("run")
            .arg(&study)
            .arg("--out")
            .arg(&out)
            .args(["-j", "2", "--flush-rows", "1"])
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let (code, err) = run(&[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("2 ok, 2 failed"), "{err}");
    assert!(err.contains("2 run(s) failed"), "{err}");
    assert!(err.contains("metrics.parquet"), "{err}");
    assert!(err.contains("--retry-failed"), "{err}");

    let (_, cols, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 4);
    let status = strings(&cols, "status");
    let reason = strings(&cols, "reason");
    let peak = f64_bits(&cols, "contact_force_peak");
    for i in 0..4 {
        let failed = i % 2 == 1; // dt = 5e-3
        assert_eq!(
            status[i].as_deref(),
            Some(if failed { "failed" } else { "ok" })
        );
        assert_eq!(reason[i].is_some(), failed);
        assert_eq!(peak[i].is_none(), failed, "failed rows have null metrics");
        if failed {
            let r = reason[i].as_deref().unwrap();
            assert!(
                r.contains("stability limit") && r.contains("run.dt_s"),
                "{r}"
            );
        }
    }
    // Failed runs count as finished…
    let (code, err) = run(&[]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("already finished"), "{err}");
    // …unless retried.
    let (code, err) = run(&["--retry-failed"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("(2 run now, 2 already finished)"), "{err}");
    assert_eq!(read_table(&out.join("metrics.parquet")).2, 4);
}

#[test]
fn a_directory_belongs_to_one_study() {
    let dir = scratch("manifest");
    let mut s = mixed_study();
    let a = write_study(&dir, "a.json", &s);
    let out = dir.join("out");
    run_lib(&a, &out, jobs(2));

    s["axes"][0]["values"] = json!([250, 300]);
    let changed = write_study(&dir, "changed.json", &s);
    let err = execute(&plan_of(&changed), &out, &jobs(2), &ProgressBar::hidden())
        .unwrap_err()
        .to_string();
    assert!(err.contains("study.json"), "{err}");
    assert!(err.contains("planned differently"), "{err}");
    assert!(err.contains("`axes` differs"), "{err}");

    s["name"] = json!("other");
    let other = write_study(&dir, "other.json", &s);
    let err = execute(&plan_of(&other), &out, &jobs(2), &ProgressBar::hidden())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("\"mixed\"") && err.contains("not \"other\""),
        "{err}"
    );
    assert!(err.contains("another --out directory"), "{err}");
}

#[test]
fn histories_form_a_dataset_keyed_by_run_id() {
    let dir = scratch("histories");
    let study = write_study(&dir, "mixed.json", &mixed_study());
    let out = dir.join("out");
    run_lib(&study, &out, jobs(2));
    assert!(!out.join("histories").exists());
    // Asking for histories later runs the ok runs again (same metrics) to write them.
    let before = column_values(&out.join("metrics.parquet"));
    let s = run_lib(
        &study,
        &out,
        RunOptions {
            histories: true,
            ..jobs(2)
        },
    );
    assert_eq!(s.ran, 8);
    assert_eq!(column_values(&out.join("metrics.parquet")), before);
    for run in &plan_of(&study).runs {
        let path = out
            .join("histories")
            .join(format!("run_id={}", run.run_id))
            .join("data.parquet");
        let (schema, _, rows) = read_table(&path);
        assert!(rows > 100);
        assert_eq!(schema.field(0).name(), "time_s");
        assert!(schema.field_with_name("contact_force").is_ok());
        assert_eq!(schema.metadata()["run_id"], run.run_id);
    }
}

#[test]
fn plan_command_prints_the_table_and_refusals_exit_2() {
    let dir = scratch("plan-cli");
    let study = write_study(&dir, "mixed.json", &mixed_study());
    let o = Command::new(BIN)
        .args(["plan", study.to_str().unwrap(), "--rows", "3"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0));
    assert!(text.contains("8 run(s) (2 × 2 × 2)"), "{text}");
    assert!(text.contains("… 5 more run(s)"), "{text}");
    assert!(!dir.join("out").exists());

    let mut bad = mixed_study();
    bad["axes"][0]["values"] = json!([]);
    let bad = write_study(&dir, "bad.json", &bad);
    for cmd in [vec!["plan"], vec!["run", "--out", "unused"]] {
        let o = Command::new(BIN).args(&cmd).arg(&bad).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("bad.json: axis 'run.speed_kmh'"), "{err}");
    }
}

#[test]
fn a_killed_campaign_resumes_to_exactly_the_uninterrupted_result() {
    let dir = scratch("resume");
    let study = write_study(&dir, "resume.json", &irregular_study("resume", 10));
    let out = dir.join("killed");
    let mut child = Command::new(BIN)
        .arg("run")
        .arg(&study)
        .arg("--out")
        .arg(&out)
        .args(["-j", "1", "--flush-rows", "2"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    kill_when(&mut child, || parts_in(&out) >= 2);
    assert!(
        !out.join("metrics.parquet").exists(),
        "the campaign was not interrupted"
    );
    let parts = parts_in(&out);
    assert!(parts >= 2);

    // Resume: only the missing runs are run.
    let o = Command::new(BIN)
        .arg("run")
        .arg(&study)
        .arg("--out")
        .arg(&out)
        .args(["-j", "2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let done_before = finished_before(&err);
    assert!(done_before >= 2 * parts, "{err}");
    assert!(done_before < 40, "{err}");

    let plan = plan_of(&study);
    let (_, cols, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 40);
    let ids = strings(&cols, "run_id");
    let want: Vec<Option<String>> = plan.runs.iter().map(|r| Some(r.run_id.clone())).collect();
    assert_eq!(ids, want, "every planned run exactly once, in plan order");

    let reference = dir.join("reference");
    let s = run_lib(&study, &reference, jobs(2));
    assert_eq!(s.ok, 40);
    assert_eq!(
        column_values(&out.join("metrics.parquet")),
        column_values(&reference.join("metrics.parquet"))
    );
    assert!(!out.join("parts").exists());
}

#[test]
fn study_files_refuse_unknown_fields_with_their_path() {
    let err = Study::from_json_str(
        r#"{"name": "x", "axes": [{"path": "run.speed_kmh", "value": [1]}]}"#,
        "studies/x.json",
    )
    .unwrap_err()
    .to_string();
    assert!(err.starts_with("studies/x.json: axes[0]"), "{err}");
    assert!(err.contains("unknown field `value`"), "{err}");
}
