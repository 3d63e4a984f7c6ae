//! The `dataset` command end to end: Hive-partitioned, typed, unit-annotated tables whose labels
//! match the defects' geometry and whose files carry the engine version and full parameters;
//! bit-identical for any thread count and reproducible from the seed; failed runs recorded with
//! their reason; a killed campaign resumes without losing or duplicating rows; bad `dataset`
//! sections refused naming the file and field.

mod study_support;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use arrow::array::{Array, BooleanArray};
use arrow::datatypes::DataType;
use indicatif::ProgressBar;
use serde_json::{json, Value};
use slabtrack::dataset::{execute, DatasetOptions, DatasetPlan, DatasetSummary};
use slabtrack::study::PlanOptions;
use slabtrack::RunParams;
use study_support::{
    column_values, f64_bits, finished_before, kill_when, parts_in, read_table, scratch, strings,
    u64s, write_study,
};

const BIN: &str = env!("CARGO_BIN_EXE_slabtrack");

/// 90 m track, 60/4/60 modes at a fixed Δt = 1e-4 s (the 2 kHz chain is designed at plan time
/// for a known step; an automatic one is only bounded there), German irregularity, a 1.3 m void across the joint at 38.7 m;
/// on-board sensors and two wayside sensors; realistic measurement (the band-pass needs 0.1 s
/// of record at either end). Runs of ~0.15 s.
fn study(speeds: &[f64], seeds: u64) -> Value {
    json!({
        "name": "dataset-test",
        "base": {
            "preset": "paper",
            "track": { "length_m": 90, "defects": [{ "start_m": 38, "length_m": 1.3 }] },
            "irregularity": { "source": "german_low" },
            "run": { "end_front_wheel_m": 86, "window_front_wheel_m": [30, 86], "dt_s": 1e-4,
                     "modes": { "rail": 60, "slab": 4, "support": 60 } }
        },
        "axes": [
            { "path": "run.speed_kmh", "values": speeds },
            { "path": "irregularity.seed", "range": { "from": 1, "to": seeds, "step": 1 } }
        ],
        "dataset": {
            "onboard": {},
            "wayside": { "positions_m": [35.475, 48.375] },
            "measurement": {
                "sample_rate_hz": 2000,
                "band_pass": { "low_hz": 40, "high_hz": 700, "transition_hz": 20 },
                "noise_rms": { "axle_box_acc": 0.5, "slab_acc": 0.05 },
                "seed": 7
            }
        }
    })
}

/// The planner's refusal of the test study (as `studies/bad.json`) after `edit`.
fn refused_with(edit: &dyn Fn(&mut Value)) -> String {
    let mut s = study(&[250.0], 1);
    edit(&mut s);
    DatasetPlan::from_json_str(&s.to_string(), "studies/bad.json", PlanOptions::default())
        .unwrap_err()
        .to_string()
}

fn plan(path: &Path) -> DatasetPlan {
    DatasetPlan::from_file(path, PlanOptions::default()).unwrap()
}

fn build(path: &Path, out: &Path, jobs: usize) -> DatasetSummary {
    let opts = DatasetOptions {
        jobs: Some(jobs),
        ..Default::default()
    };
    execute(&plan(path), out, &opts, &ProgressBar::hidden()).unwrap()
}

/// Every table file under `dir` (relative path → bytes).
fn table_files(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, at: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for e in std::fs::read_dir(at).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(
                    p.strip_prefix(root).unwrap().into(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    let mut out = BTreeMap::new();
    for t in ["onboard", "wayside"] {
        if dir.join(t).is_dir() {
            walk(dir, &dir.join(t), &mut out);
        }
    }
    out
}

fn bools(cols: &BTreeMap<String, Vec<arrow::array::ArrayRef>>, name: &str) -> Vec<bool> {
    cols[name]
        .iter()
        .flat_map(|c| {
            let a = c.as_any().downcast_ref::<BooleanArray>().unwrap();
            (0..a.len()).map(|i| a.value(i)).collect::<Vec<_>>()
        })
        .collect()
}

fn f64s(cols: &BTreeMap<String, Vec<arrow::array::ArrayRef>>, name: &str) -> Vec<Option<f64>> {
    f64_bits(cols, name)
        .into_iter()
        .map(|b| b.map(f64::from_bits))
        .collect()
}

#[test]
fn tables_are_partitioned_typed_and_labelled_from_the_defect_geometry() {
    let dir = scratch("dataset-schema");
    let path = write_study(&dir, "ds.json", &study(&[250.0, 350.0], 2));
    let out = dir.join("out");
    let s = build(&path, &out, 2);
    assert_eq!((s.total, s.ran, s.ok, s.failed), (4, 4, 4, 0));
    let ds = plan(&path);
    // The wayside positions became observation points of every run.
    assert_eq!(
        ds.plan.runs[0].spec.params().run.observe_at_m,
        Some(vec![35.475, 48.375])
    );
    let (mut onboard_rows, mut defect_rows) = (0, 0);
    for run in &ds.plan.runs {
        let part = format!(
            "speed_kmh={}/seed={}/run-{}.parquet",
            run.spec.params().run.speed_kmh,
            run.spec.params().irregularity.seed,
            run.run_id
        );
        // --- on-board ---
        let file = out.join("onboard").join(&part);
        let (schema, cols, rows) = read_table(&file);
        assert!(rows >= 2, "{rows} on-board windows in {}", file.display());
        onboard_rows += rows;
        let ty = |n: &str| schema.field_with_name(n).unwrap().data_type().clone();
        let unit = |n: &str| {
            schema
                .field_with_name(n)
                .unwrap()
                .metadata()
                .get("unit")
                .cloned()
        };
        for (n, t) in [
            ("run_id", DataType::Utf8),
            ("plan_index", DataType::UInt64),
            ("run.speed_kmh", DataType::Float64),
            ("irregularity.seed", DataType::UInt64),
            ("channel_set", DataType::Utf8),
            ("window_index", DataType::UInt64),
            ("window_start_m", DataType::Float64),
            ("defect_overlap_m", DataType::Float64),
            ("defect_present", DataType::Boolean),
            ("defect_distance_m", DataType::Float64),
            ("axle_box4_acc_kurtosis", DataType::Float64),
            ("contact_force2_energy_25_50hz", DataType::Float64),
            ("car_body1_acc_samples", DataType::UInt64),
        ] {
            assert_eq!(ty(n), t, "{n}");
        }
        for f in schema.fields() {
            if *f.data_type() == DataType::Float64 {
                assert!(unit(f.name()).is_some(), "{} has a unit", f.name());
            }
        }
        assert_eq!(unit("axle_box1_acc_rms").as_deref(), Some("m/s^2"));
        assert_eq!(unit("contact_force1_peak").as_deref(), Some("N"));
        assert_eq!(
            unit("axle_box1_acc_energy_800hz_nyquist").as_deref(),
            Some("(m/s^2)^2 s")
        );
        assert_eq!(
            unit("bogie1_acc_dominant_frequency_hz").as_deref(),
            Some("Hz")
        );
        assert!(schema
            .field_with_name("defect_distance_m")
            .unwrap()
            .is_nullable());
        // Engine version, run id and the full resolved parameters travel with the file.
        let meta = schema.metadata();
        assert_eq!(meta["engine_version"], slabtrack::ENGINE_VERSION);
        assert_eq!(meta["run_id"], run.run_id);
        let back: Value = serde_json::from_str(&meta["params"]).unwrap();
        assert_eq!(
            RunParams::from_resolved_value(back, "meta").unwrap(),
            *run.spec.params()
        );
        // The partition values are also columns inside the file.
        assert!(f64s(&cols, "run.speed_kmh")
            .iter()
            .all(|v| *v == Some(run.spec.params().run.speed_kmh)));
        assert!(u64s(&cols, "irregularity.seed")
            .iter()
            .all(|v| *v == run.spec.params().irregularity.seed));
        // Labels from the defect [38, 39.3) with factor 0, computed here from the geometry.
        let a = f64s(&cols, "window_start_m");
        let b = f64s(&cols, "window_end_m");
        let overlap = f64s(&cols, "defect_overlap_m");
        let factor = f64s(&cols, "defect_stiffness_factor");
        let dist = f64s(&cols, "defect_distance_m");
        let present = bools(&cols, "defect_present");
        let index = u64s(&cols, "window_index");
        for i in 0..rows {
            let (a, b) = (a[i].unwrap(), b[i].unwrap());
            assert!((b - a - 6.45).abs() < 1e-12 && (a / 6.45 - index[i] as f64).abs() < 1e-9);
            let want = (b.min(39.3) - a.max(38.0)).max(0.0);
            assert!(
                (overlap[i].unwrap() - want).abs() < 1e-12,
                "window {}",
                index[i]
            );
            assert_eq!(present[i], want >= 0.1);
            assert_eq!(factor[i], Some(if want > 0.0 { 0.0 } else { 1.0 }));
            let d = (0.5 * (a + b) - 38.65).abs();
            assert!((dist[i].unwrap() - d).abs() < 1e-12);
            defect_rows += present[i] as usize;
        }
        // Window 7 [45.15, 51.6) is next to window 6 (over the defect) and intact.
        let k6 = index.iter().position(|&k| k == 6).unwrap();
        let k7 = index
            .iter()
            .position(|&k| k == 7)
            .expect("window 7 is recorded");
        assert!(present[k6] && !present[k7]);
        assert_eq!((overlap[k7], factor[k7]), (Some(0.0), Some(1.0)));

        // --- wayside ---
        let (schema, cols, rows) = read_table(&out.join("wayside").join(&part));
        assert_eq!(rows, 8, "4 axles × 2 sensors");
        assert_eq!(
            schema.field_with_name("slab_acc_rms").unwrap().metadata()["unit"],
            "m/s^2"
        );
        let sets = strings(&cols, "channel_set");
        let zone0 = f64s(&cols, "zone_start_m");
        let over = f64s(&cols, "defect_overlap_m");
        for i in 0..rows {
            // The label zone is the slab under the sensor: slab 5 [32.25, 38.7) holds 0.7 m of
            // the defect, slab 7 [45.15, 51.6) none.
            match sets[i].as_deref() {
                Some("wayside_35_475m") => {
                    assert_eq!(zone0[i], Some(32.25));
                    assert!((over[i].unwrap() - 0.7).abs() < 1e-12);
                }
                Some("wayside_48_375m") => {
                    assert!((zone0[i].unwrap() - 45.15).abs() < 1e-12);
                    assert_eq!(over[i], Some(0.0));
                }
                other => panic!("unexpected channel set {other:?}"),
            }
        }
        assert_eq!(u64s(&cols, "window_index")[..4], [1, 2, 3, 4]);
    }
    // The ledger: one ok row per run with its window counts; the balance adds them up.
    let (_, cols, rows) = read_table(&out.join("runs.parquet"));
    assert_eq!(rows, 4);
    assert!(strings(&cols, "status")
        .iter()
        .all(|s| s.as_deref() == Some("ok")));
    let counted: f64 = f64s(&cols, "onboard_windows")
        .iter()
        .map(|v| v.unwrap())
        .sum();
    assert_eq!(counted as usize, onboard_rows);
    assert_eq!(s.balance[0].windows as usize, onboard_rows);
    assert_eq!(s.balance[0].defect as usize, defect_rows);
    assert_eq!((s.balance[1].windows, s.balance[1].defect), (32, 16));
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    assert_eq!(manifest["engine_version"], slabtrack::ENGINE_VERSION);
    assert_eq!(manifest["dataset"]["measurement"]["seed"], 7);
    assert!(!out.join("parts").exists());
    // The directory belongs to this dataset: another `dataset` section is refused.
    let mut changed = study(&[250.0, 350.0], 2);
    changed["dataset"]["features"]["raw"] = json!(true);
    let changed = write_study(&dir, "changed.json", &changed);
    let err = execute(
        &plan(&changed),
        &out,
        &DatasetOptions::default(),
        &ProgressBar::hidden(),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("study.json") && err.contains("differs from"),
        "{err}"
    );
    assert!(
        err.contains("dataset") && err.contains("another --out directory"),
        "{err}"
    );
}

#[test]
fn tables_are_bit_identical_for_any_thread_count_and_follow_the_noise_seed() {
    let dir = scratch("dataset-threads");
    let path = write_study(&dir, "ds.json", &study(&[250.0, 350.0], 2));
    build(&path, &dir.join("j1"), 1);
    build(&path, &dir.join("j2"), 2);
    let (a, b) = (table_files(&dir.join("j1")), table_files(&dir.join("j2")));
    assert_eq!(a.len(), 8);
    assert!(a == b, "table files differ between -j 1 and -j 2");
    assert_eq!(
        column_values(&dir.join("j1/runs.parquet")),
        column_values(&dir.join("j2/runs.parquet"))
    );

    // Another noise seed: other noise, the same labels and solver metrics.
    let mut other = study(&[250.0, 350.0], 2);
    other["dataset"]["measurement"]["seed"] = json!(8);
    let path2 = write_study(&dir, "ds8.json", &other);
    build(&path2, &dir.join("seed8"), 2);
    let c = table_files(&dir.join("seed8"));
    assert_eq!(
        a.keys().collect::<Vec<_>>(),
        c.keys().collect::<Vec<_>>(),
        "same runs, same files"
    );
    let file = |root: &str, k: &PathBuf| read_table(&dir.join(root).join(k)).1;
    for k in a.keys().filter(|k| k.starts_with("onboard")) {
        let (x, y) = (file("j1", k), file("seed8", k));
        assert_eq!(
            f64_bits(&x, "defect_overlap_m"),
            f64_bits(&y, "defect_overlap_m")
        );
        // Axle boxes carry noise, contact forces none.
        assert_ne!(
            f64_bits(&x, "axle_box1_acc_rms"),
            f64_bits(&y, "axle_box1_acc_rms")
        );
        assert_eq!(
            f64_bits(&x, "contact_force1_rms"),
            f64_bits(&y, "contact_force1_rms")
        );
    }
    let metrics = |root: &str| {
        let (_, cols, _) = read_table(&dir.join(root).join("runs.parquet"));
        f64_bits(&cols, "wheelset4_acc_peak")
    };
    assert_eq!(metrics("j1"), metrics("seed8"));
}

#[test]
fn failed_runs_are_recorded_with_their_reason_and_the_campaign_goes_on() {
    let dir = scratch("dataset-failures");
    let mut s = study(&[250.0], 1);
    s["axes"] = json!([
        { "path": "run.speed_kmh", "values": [250, 350] },
        { "path": "run.dt_s", "values": [1e-4, 4e-4] }
    ]);
    let path = write_study(&dir, "ds.json", &s);
    let out = dir.join("out");
    let o = Command::new(BIN)
        .arg("dataset")
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args(["-j", "2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("2 ok, 2 failed"), "{err}");
    assert!(
        err.contains("onboard:") && err.contains("with a defect"),
        "{err}"
    );
    assert!(err.contains("--retry-failed"), "{err}");
    let (_, cols, rows) = read_table(&out.join("runs.parquet"));
    assert_eq!(rows, 4);
    let status = strings(&cols, "status");
    let reason = strings(&cols, "reason");
    let ds = plan(&path);
    for (i, run) in ds.plan.runs.iter().enumerate() {
        let failed = i % 2 == 1; // dt = 4e-4: above the stability limit, not above 1/2000 Hz
        assert_eq!(
            status[i].as_deref(),
            Some(if failed { "failed" } else { "ok" })
        );
        if failed {
            assert!(
                reason[i].as_deref().unwrap().contains("stability limit"),
                "{reason:?}"
            );
        }
        let file = slabtrack::dataset::table::run_file(&ds, &out, "onboard", run);
        assert_eq!(file.exists(), !failed, "{}", file.display());
    }
}

#[test]
fn a_killed_dataset_resumes_without_losing_or_duplicating_rows() {
    let dir = scratch("dataset-resume");
    let path = write_study(&dir, "ds.json", &study(&[200.0, 250.0, 300.0, 350.0], 4));
    let out = dir.join("killed");
    let mut child = Command::new(BIN)
        .arg("dataset")
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args(["-j", "1", "--flush-rows", "1"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    kill_when(&mut child, || parts_in(&out) >= 2);
    assert!(
        !out.join("runs.parquet").exists(),
        "the campaign was not interrupted"
    );

    let o = Command::new(BIN)
        .arg("dataset")
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .args(["-j", "2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    let before = finished_before(&err);
    assert!((2..16).contains(&before), "{err}");

    let reference = dir.join("reference");
    assert_eq!(build(&path, &reference, 2).ok, 16);
    assert!(
        table_files(&out) == table_files(&reference),
        "tables differ after resume"
    );
    assert_eq!(
        column_values(&out.join("runs.parquet")),
        column_values(&reference.join("runs.parquet"))
    );
    // Every window exactly once: as many rows as the ledger counts, no stray files.
    let files = table_files(&out);
    assert_eq!(files.len(), 32);
    let rows: usize = files
        .keys()
        .filter(|k| k.starts_with("onboard"))
        .map(|k| read_table(&out.join(k)).2)
        .sum();
    let (_, cols, _) = read_table(&out.join("runs.parquet"));
    let counted: f64 = f64s(&cols, "onboard_windows")
        .iter()
        .map(|v| v.unwrap())
        .sum();
    assert_eq!(rows, counted as usize);
    assert!(!out.join("parts").exists());
    // A rerun changes nothing.
    let s = build(&path, &out, 2);
    assert!(s.unchanged && s.ran == 0);
}

/// An edit of a study file.
type Edit = Box<dyn Fn(&mut Value)>;

/// The dataset directory's `.lock` (shared with `run`): a live holder on this machine makes a
/// second process refuse before touching anything; a lock left by a dead process is taken
/// over; the lock is released at the end.
#[test]
fn a_dataset_directory_is_written_by_one_process_at_a_time() {
    let dir = scratch("dataset-lock");
    let path = write_study(&dir, "ds.json", &study(&[250.0], 1));
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    let lock = out.join(".lock");
    // pid 1 (init) is alive on every Linux machine; a lock without a host is this machine's.
    std::fs::write(&lock, "1").unwrap();
    let opts = DatasetOptions::default();
    let err = execute(&plan(&path), &out, &opts, &ProgressBar::hidden())
        .unwrap_err()
        .to_string();
    assert!(err.contains("another slabtrack process (pid 1"), "{err}");
    assert!(err.contains(".lock"), "names the lock file: {err}");
    assert!(!out.join("study.json").exists(), "refused before writing");
    // A pid above Linux's largest (2^22) belongs to no process: the lock is stale.
    std::fs::write(&lock, "4194305").unwrap();
    let s = build(&path, &out, 1);
    assert_eq!((s.total, s.ok, s.failed), (1, 1, 0));
    assert!(out.join("runs.parquet").exists());
    assert!(!lock.exists(), "released at the end");
}

#[test]
fn bad_dataset_sections_are_refused_naming_the_file_and_the_field() {
    let refuse = refused_with;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            Box::new(|s| {
                s.as_object_mut().unwrap().remove("dataset");
            }),
            "studies/bad.json: dataset",
            "needs a \"dataset\" section",
        ),
        (
            Box::new(|s| s["dataset"]["onboard"] = json!({ "window": {} })),
            "dataset.onboard",
            "unknown field `window`",
        ),
        (
            Box::new(|s| s["dataset"]["wayside"]["sensors"] = json!(["slab_acc", "bogie_acc"])),
            "dataset.wayside.sensors.1",
            "not a wayside sensor",
        ),
        (
            Box::new(|s| s["dataset"]["measurement"]["band_pass"]["high_hz"] = json!(990)),
            "dataset.measurement.band_pass.high_hz",
            "above the Nyquist frequency",
        ),
        (
            Box::new(|s| s["dataset"]["partition_by"] = json!(["track.length_m"])),
            "dataset.partition_by.0",
            "not an axis of the study",
        ),
        (
            Box::new(|s| s["dataset"]["measurement"]["noise_rms"] = json!({ "rail_disp": -1 })),
            "dataset.measurement.noise_rms.rail_disp",
            "must be ≥ 0",
        ),
        (
            Box::new(|s| s["dataset"]["wayside"]["positions_m"] = json!([35, 95])),
            "dataset.wayside.positions_m.1",
            "not on the track",
        ),
        (
            Box::new(|s| s["dataset"]["features"]["bands_hz"] = json!([[100, 50]])),
            "dataset.features.bands_hz.0",
            "0 ≤ low < high",
        ),
        (
            Box::new(|s| s["dataset"]["onboard"]["sensors"] = json!(["axle_box"])),
            "dataset.onboard.sensors[0]",
            "unknown variant `axle_box`",
        ),
    ];
    for (edit, at, why) in cases {
        let err = refuse(&*edit);
        assert!(
            err.contains(at) && err.contains(why),
            "expected `{at}` … `{why}`: {err}"
        );
        assert!(err.starts_with("studies/bad.json: "), "{err}");
    }
    // The command exits with 2 and names the file; nothing is written.
    let dir = scratch("dataset-refusal");
    let mut s = study(&[250.0], 1);
    s["dataset"]["onboard"]["sensors"] = json!([]);
    let path = write_study(&dir, "bad.json", &s);
    let o = Command::new(BIN)
        .arg("dataset")
        .arg(&path)
        .args(["--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("bad.json: dataset.onboard.sensors: empty"),
        "{err}"
    );
    assert!(!dir.join("out").exists());
}

#[test]
fn settings_that_leave_no_window_are_refused_at_plan_time() {
    let refuse = refused_with;
    // transition 1 Hz: the band-pass needs about 1.8 s of record at either end of a 0.8 s run;
    // it used to yield 0 windows and exit 0 (0.001 Hz took 374 s per run).
    for tw in [1.0, 0.001] {
        let err =
            refuse(&|s| s["dataset"]["measurement"]["band_pass"]["transition_hz"] = json!(tw));
        assert!(
            err.contains("run 0: dataset.onboard") && err.contains("no window fits"),
            "{err}"
        );
        assert!(err.contains("transition_hz"), "{err}");
    }
    let err = refuse(&|s| {
        s["dataset"].as_object_mut().unwrap().remove("onboard");
        s["dataset"]["measurement"]["noise_rms"] = json!({ "slab_acc": 0.05 });
        s["dataset"]["measurement"]["band_pass"]["transition_hz"] = json!(1.0)
    });
    assert!(
        err.contains("run 0: dataset.wayside") && err.contains("no window fits"),
        "{err}"
    );
    // A sample rate above the solver's (1/dt) is refused at plan time, not in every run.
    let err = refuse(&|s| {
        s["axes"] = json!([{ "path": "run.dt_s", "values": [1e-4, 1e-3] }]);
    });
    assert!(
        err.contains("run 1: dataset.measurement") && err.contains("above the solver's rate"),
        "{err}"
    );
}

#[test]
fn resume_removes_temporaries_left_in_the_hive_folders() {
    let dir = scratch("dataset-stale-tmp");
    let path = write_study(&dir, "ds.json", &study(&[250.0], 1));
    let out = dir.join("out");
    build(&path, &out, 1);
    let before = table_files(&out);
    // What SIGKILL leaves: zero-byte temporaries beside the tables and the ledger.
    let file = before.keys().next().unwrap().clone();
    let folder = out.join(file.parent().unwrap());
    std::fs::write(folder.join("run-x.parquet.tmp-4194301"), b"").unwrap();
    std::fs::write(out.join("wayside").join("run-y.parquet.tmp-4194302"), b"").unwrap();
    std::fs::write(out.join("runs.parquet.tmp-4194303"), b"").unwrap();
    let s = build(&path, &out, 1);
    assert_eq!((s.total, s.ok), (1, 1));
    // Only the complete tables are left, unchanged.
    assert_eq!(table_files(&out), before);
    assert!(!out.join("runs.parquet.tmp-4194303").exists());
}
