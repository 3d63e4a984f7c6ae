//! Sharded campaigns contract: the split by run id is disjoint, complete and balanced, and the
//! same for equal plans; the Slurm array variables pick the shard (and conflicting or malformed
//! ones are refused); shards run concurrently into one directory (from the generated sbatch
//! script, executed as Slurm would) write disjoint files and merge into exactly the table a
//! single-machine run writes; status counts done, failed and missing per shard; merge refuses a
//! missing run naming the shard; a killed shard resumes without duplicates.

mod study_support;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::Duration;

use arrow::array::{Float64Array, RecordBatch};
use arrow::datatypes::{DataType, Field, Schema};
use indicatif::ProgressBar;
use serde_json::{json, Value};
use slabtrack::study::{
    execute, merge, status, CampaignOptions, Plan, PlanOptions, RunOptions, Shard, Split, Study,
};
use study_support::{
    column_values, finished_before, irregular_study, kill_when, parts_in, read_table, scratch,
    send_signal, small_base, strings, u64s, wait_for, write_study,
};

const BIN: &str = env!("CARGO_BIN_EXE_slabtrack");

fn plan_of(path: &Path) -> Plan {
    Plan::from_file(path, PlanOptions::default()).unwrap()
}

fn shard(k: usize, n: usize) -> Shard {
    Shard::new(k, n, "test").unwrap()
}

fn run_lib(plan: &Plan, out: &Path, shard: Option<Shard>) -> slabtrack::study::Summary {
    let opts = RunOptions {
        campaign: CampaignOptions {
            jobs: Some(1),
            ..Default::default()
        },
        shard,
        ..Default::default()
    };
    execute(plan, out, &opts, &ProgressBar::hidden()).unwrap()
}

/// A `slabtrack` command with no Slurm array variables inherited from the environment.
fn cli() -> Command {
    let mut c = Command::new(BIN);
    for v in ARRAY_VARS {
        c.env_remove(v);
    }
    c
}

const ARRAY_VARS: [&str; 5] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_MAX",
    "SLURM_ARRAY_TASK_STEP",
    "SLURM_ARRAY_TASK_COUNT",
];

fn output(c: &mut Command) -> (Option<i32>, String, String) {
    let o = c.output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// 2 speeds × 3 defect lengths (tiny runs): the size of studies/smoke.json.
fn smoke_study() -> Value {
    json!({
        "name": "shards",
        "base": small_base(),
        "axes": [
            { "path": "run.speed_kmh", "values": [250, 350] },
            { "path": "track.defects.0.length_m", "values": [0.0, 0.65, 1.3] }
        ]
    })
}

/// 3 speeds × 2 time steps; the 5e-3 s step is above the stability limit, so those 3 runs fail.
fn failing_study() -> Value {
    json!({
        "name": "failing",
        "base": small_base(),
        "axes": [
            { "path": "run.speed_kmh", "values": [250, 300, 350] },
            { "path": "run.dt_s", "values": [1e-4, 5e-3] }
        ]
    })
}

/// Every column except `wall_time_s`, as comparable values (floats as bit patterns), and the
/// schema with its metadata.
fn comparable(path: &Path) -> (String, Vec<(String, String)>) {
    let (schema, _, _) = read_table(path);
    (format!("{schema:?}"), column_values(path))
}

/// Every file under `dir`, relative, sorted.
fn files(dir: &Path) -> Vec<String> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                out.push(p.strip_prefix(base).unwrap().display().to_string());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

#[test]
fn the_split_is_disjoint_complete_balanced_and_follows_sorted_run_ids() {
    let dir = scratch("shard-split");
    // 4 × 3 × 2 = 24 runs.
    let study = json!({
        "name": "split",
        "base": small_base(),
        "axes": [
            { "path": "run.speed_kmh", "values": [200, 250, 300, 350] },
            { "path": "track.defects.0.length_m", "values": [0.0, 0.5, 1.0] },
            { "path": "track.mortar.model", "values": ["discrete", "continuous"] }
        ]
    });
    let path = write_study(&dir, "split.json", &study);
    let plan = plan_of(&path);
    assert_eq!(plan.runs.len(), 24);
    // The reference: run ids sorted as strings, dealt round-robin.
    let mut sorted: Vec<&str> = plan.runs.iter().map(|r| r.run_id.as_str()).collect();
    sorted.sort_unstable();
    for n in 1..=24 {
        let split = Split::new(&plan, n).unwrap();
        let mut seen = BTreeSet::new();
        let mut sizes = Vec::new();
        for s in split.shards() {
            let idx = split.indices(s.index);
            sizes.push(idx.len());
            for i in idx {
                assert!(seen.insert(i), "run {i} in two shards (N = {n})");
                let rank = sorted
                    .iter()
                    .position(|id| *id == plan.runs[i as usize].run_id)
                    .unwrap();
                assert_eq!(rank % n, s.index, "run {i}, N = {n}");
            }
        }
        assert_eq!(seen, (0..24).collect(), "complete (N = {n})");
        let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
        assert!(hi - lo <= 1, "sizes {sizes:?} (N = {n})");
    }
    // The same plan made again (another process, another machine) splits the same way.
    assert_eq!(
        Split::new(&plan_of(&path), 7).unwrap(),
        Split::new(&plan, 7).unwrap()
    );
    for bad in [0, 25] {
        let err = Split::new(&plan, bad).unwrap_err().to_string();
        assert!(err.contains("24 distinct run(s)"), "{err}");
        assert!(err.contains("use 1 to 24 shards"), "{err}");
    }
}

/// A points file of 6 speeds of which 2 repeat: 4 distinct runs.
fn points_with_repeats(dir: &Path) -> PathBuf {
    let path = dir.join("points.parquet");
    let schema = Arc::new(Schema::new(vec![Field::new(
        "run.speed_kmh",
        DataType::Float64,
        false,
    )]));
    let speeds = Float64Array::from(vec![250.0, 300.0, 250.0, 350.0, 300.0, 200.0]);
    let batch = RecordBatch::try_new(schema.clone(), vec![Arc::new(speeds)]).unwrap();
    slabtrack::store::write_parquet_atomic(&path, schema, &[batch]).unwrap();
    path
}

#[test]
fn a_repeated_point_belongs_to_one_shard_and_merges_like_a_single_run() {
    let dir = scratch("shard-repeats");
    let study = json!({ "name": "repeats", "base": small_base() });
    let file = write_study(&dir, "repeats.json", &study);
    let points = points_with_repeats(&dir);
    let plan = Plan::with_points_file(
        Study::from_file(&file).unwrap(),
        &file.display().to_string(),
        &points,
        PlanOptions::default(),
    )
    .unwrap();
    assert_eq!((plan.runs.len(), plan.repeated_points()), (6, 2));
    let split = Split::new(&plan, 4).unwrap();
    assert_eq!(
        split.shard_of(0),
        split.shard_of(2),
        "the two 250 km/h points"
    );
    assert_eq!(
        split.shard_of(1),
        split.shard_of(4),
        "the two 300 km/h points"
    );
    // Balanced in distinct runs: each of the 4 shards has one distinct point.
    for s in split.shards() {
        let ids: BTreeSet<&str> = split
            .indices(s.index)
            .iter()
            .map(|&i| plan.runs[i as usize].run_id.as_str())
            .collect();
        assert_eq!(ids.len(), 1, "shard {s}");
    }
    assert!(Split::new(&plan, 5).is_err(), "5 shards of 4 distinct runs");

    let sharded = dir.join("sharded");
    for s in split.shards() {
        let sum = run_lib(&plan, &sharded, Some(s));
        assert_eq!(sum.ran, split.indices(s.index).len());
    }
    merge(&sharded).unwrap();
    let single = dir.join("single");
    run_lib(&plan, &single, None);
    assert_eq!(
        comparable(&sharded.join("metrics.parquet")),
        comparable(&single.join("metrics.parquet"))
    );
}

#[test]
fn slurm_array_variables_pick_the_shard() {
    let env = |vars: &[(&str, &str)]| {
        let map: BTreeMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k: &str| map.get(k).cloned()
    };
    let from = |vars: &[(&str, &str)]| Shard::from_slurm_env(&env(vars));
    let array = |id: &'static str, min: &'static str, max: &'static str| {
        vec![
            ("SLURM_ARRAY_TASK_ID", id),
            ("SLURM_ARRAY_TASK_MIN", min),
            ("SLURM_ARRAY_TASK_MAX", max),
        ]
    };
    assert_eq!(from(&[]).unwrap(), None, "not an array task");
    // --array=0-2, --array=1-3: K = ID - MIN, N = MAX - MIN + 1.
    assert_eq!(from(&array("1", "0", "2")).unwrap(), Some(shard(1, 3)));
    assert_eq!(from(&array("1", "1", "3")).unwrap(), Some(shard(0, 3)));
    assert_eq!(from(&array("3", "1", "3")).unwrap(), Some(shard(2, 3)));
    // --array=0-10:5 gives ids 0, 5, 10: shards 0/3, 1/3, 2/3.
    let mut stepped = array("5", "0", "10");
    stepped.push(("SLURM_ARRAY_TASK_STEP", "5"));
    stepped.push(("SLURM_ARRAY_TASK_COUNT", "3"));
    assert_eq!(from(&stepped).unwrap(), Some(shard(1, 3)));
    // COUNT agreeing with the range is accepted; an uneven list (--array=0,3,7) is refused.
    let mut counted = array("2", "0", "2");
    counted.push(("SLURM_ARRAY_TASK_COUNT", "3"));
    assert_eq!(from(&counted).unwrap(), Some(shard(2, 3)));
    let mut list = array("3", "0", "7");
    list.push(("SLURM_ARRAY_TASK_COUNT", "3"));
    let err = from(&list).unwrap_err().to_string();
    assert!(err.contains("not an evenly spaced range"), "{err}");
    assert!(err.contains("--shard K/3"), "{err}");
    // Broken variables name the variable.
    let err = from(&[("SLURM_ARRAY_TASK_ID", "1")])
        .unwrap_err()
        .to_string();
    assert!(err.contains("SLURM_ARRAY_TASK_MIN"), "{err}");
    let err = from(&array("x", "0", "2")).unwrap_err().to_string();
    assert!(err.contains("SLURM_ARRAY_TASK_ID") && err.contains("not a whole number"));
    let err = from(&array("4", "0", "2")).unwrap_err().to_string();
    assert!(err.contains("not a task of the array 0-2"), "{err}");

    // --shard wins outside an array; inside one it must agree with the task.
    let select = |explicit: Option<&str>, vars: &[(&str, &str)]| {
        Shard::select(explicit, &env(vars)).map_err(|e| e.to_string())
    };
    assert_eq!(select(Some("2/5"), &[]), Ok(Some(shard(2, 5))));
    assert_eq!(select(None, &array("1", "0", "2")), Ok(Some(shard(1, 3))));
    // The generated script: task id = shard index, also when a subset is resubmitted
    // (`sbatch --array=2 FILE` gives MIN = MAX = 2).
    assert_eq!(
        select(Some("2/3"), &array("2", "2", "2")),
        Ok(Some(shard(2, 3)))
    );
    // A hand-written 1-based array passing the derived shard.
    assert_eq!(
        select(Some("2/3"), &array("3", "1", "3")),
        Ok(Some(shard(2, 3)))
    );
    // Every task running shard 0 is refused.
    let err = select(Some("0/3"), &array("1", "0", "2")).unwrap_err();
    assert!(
        err.contains("conflicts with this Slurm array task"),
        "{err}"
    );
    assert!(err.contains("which is shard 1/3"), "{err}");

    for (text, want) in [
        ("3/3", "K must be below N (0 to 2 for N = 3)"),
        ("0/0", "N must be at least 1"),
        ("x", "not of the form K/N"),
        ("1/", "is not a whole number"),
        ("-1/3", "is not a whole number"),
    ] {
        let err = Shard::parse(text).unwrap_err().to_string();
        assert!(
            err.contains("--shard") && err.contains(want),
            "{text}: {err}"
        );
    }
    assert_eq!(Shard::parse(" 1/4 ").unwrap(), shard(1, 4));
}

#[test]
fn shards_from_the_sbatch_script_run_concurrently_and_merge_to_the_single_run_table() {
    let dir = scratch("shard-script");
    let study = write_study(&dir, "shards.json", &smoke_study());
    let out = dir.join("out");
    let (code, stdout, err) = output(cli().arg("slurm").arg(&study).arg("--out").arg(&out).args([
        "--shards",
        "3",
        "--cpus-per-task",
        "2",
        "--time",
        "0-00:20:00",
        "--mem",
        "700M",
        "--partition",
        "debug",
        "--account",
        "rail-lab",
    ]));
    assert_eq!(code, Some(0), "{err}");
    let script = out.join("slurm").join("shards.sbatch");
    assert_eq!(stdout.trim(), format!("sbatch {}", script.display()));
    assert!(err.contains("6 runs in 3 array tasks of 2 runs"), "{err}");
    assert!(
        err.contains(&format!("slabtrack merge {}", out.display())),
        "{err}"
    );
    let text = std::fs::read_to_string(&script).unwrap();
    for line in [
        "#!/bin/bash".to_string(),
        "#SBATCH --array=0-2".into(),
        "#SBATCH --cpus-per-task=2".into(),
        "#SBATCH --time=0-00:20:00".into(),
        "#SBATCH --mem=700M".into(),
        "#SBATCH --partition=debug".into(),
        "#SBATCH --account=rail-lab".into(),
        format!("#SBATCH --output={}/slurm/logs/%A_%a.out", out.display()),
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "no line {line:?} in\n{text}"
        );
    }
    let exec = text.lines().find(|l| l.starts_with("exec ")).unwrap();
    let study_abs = study.canonicalize().unwrap();
    for part in [
        format!("'{BIN}' run '{}'", study_abs.display()),
        format!("--out '{}'", out.display()),
        "--shard \"${SLURM_ARRAY_TASK_ID}/3\"".into(),
        "-j \"${SLURM_CPUS_PER_TASK:-2}\"".into(),
        "\"$@\"".into(),
    ] {
        assert!(exec.contains(&part), "{part:?} not in {exec:?}");
    }
    assert!(out.join("slurm/logs").is_dir(), "sbatch needs the log dir");

    // The three tasks start at the same moment, as an array may, with the variables Slurm sets.
    let tasks: Vec<_> = (0..3)
        .map(|k| {
            let mut c = Command::new("bash");
            c.arg(&script)
                .env("SLURM_ARRAY_TASK_ID", k.to_string())
                .env("SLURM_ARRAY_TASK_MIN", "0")
                .env("SLURM_ARRAY_TASK_MAX", "2")
                .env("SLURM_ARRAY_TASK_COUNT", "3")
                .env("SLURM_CPUS_PER_TASK", "1")
                .stdout(Stdio::null())
                .stderr(Stdio::piped());
            c.spawn().unwrap()
        })
        .collect();
    for (k, t) in tasks.into_iter().enumerate() {
        let o = t.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "task {k}: {err}");
        assert!(
            err.contains(&format!("shard {k}/3: 2 runs (2 run now")),
            "{err}"
        );
    }
    // Each shard wrote only files with its shard in the path.
    let plan = plan_of(&study);
    let split = Split::new(&plan, 3).unwrap();
    let written = files(&out);
    assert_eq!(
        written,
        [
            "shards/0-of-3/metrics.parquet",
            "shards/1-of-3/metrics.parquet",
            "shards/2-of-3/metrics.parquet",
            "slurm/shards.sbatch",
            "study.json",
        ]
    );
    for s in split.shards() {
        let (_, cols, _) = read_table(
            &out.join("shards")
                .join(s.dir_name())
                .join("metrics.parquet"),
        );
        assert_eq!(
            u64s(&cols, "plan_index"),
            split.indices(s.index),
            "shard {s}"
        );
    }

    let (code, _, err) = output(cli().arg("merge").arg(&out));
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("6 rows from 3 shards (6 ok, 0 failed)"),
        "{err}"
    );
    assert_eq!(
        files(&out),
        ["metrics.parquet", "slurm/shards.sbatch", "study.json"]
    );
    let single = dir.join("single");
    run_lib(&plan, &single, None);
    let merged = comparable(&out.join("metrics.parquet"));
    assert_eq!(merged, comparable(&single.join("metrics.parquet")));
    assert!(merged.1.len() > 60, "metric columns compared");

    // Merging again, or rerunning a shard after the merge, changes nothing.
    let bytes = std::fs::read(out.join("metrics.parquet")).unwrap();
    let (code, _, err) = output(cli().arg("merge").arg(&out));
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("already merged"), "{err}");
    let s = run_lib(&plan, &out, Some(shard(1, 3)));
    assert!(s.unchanged, "{s:?}");
    assert_eq!(std::fs::read(out.join("metrics.parquet")).unwrap(), bytes);
    let (code, stdout, _) = output(cli().arg("status").arg(&out));
    assert_eq!(code, Some(0), "{stdout}");
    assert!(
        stdout.contains("6 done (6 ok, 0 failed), 0 missing; merged"),
        "{stdout}"
    );
}

#[test]
fn status_counts_done_failed_and_missing_per_shard_and_merge_names_the_shard_to_rerun() {
    let dir = scratch("shard-status");
    let study = write_study(&dir, "failing.json", &failing_study());
    let plan = plan_of(&study);
    let out = dir.join("out");
    let (code, _, err) = output(
        cli()
            .arg("slurm")
            .arg(&study)
            .arg("--out")
            .arg(&out)
            .args(["--shards", "3"]),
    );
    assert_eq!(code, Some(0), "{err}");
    let split = Split::new(&plan, 3).unwrap();
    // Independent expectation: a run fails exactly when its time step is 5e-3 s.
    let fails = |i: u64| matches!(plan.runs[i as usize].spec.params().run.dt_s, slabtrack::params::Auto::Value(dt) if dt == 5e-3);
    for k in [0, 2] {
        run_lib(&plan, &out, Some(shard(k, 3)));
    }
    let st = status(&out).unwrap();
    assert_eq!(st.total, 6);
    let mut want_failed = 0;
    for s in &st.shards {
        let idx = split.indices(s.shard.index);
        assert_eq!(s.planned, idx.len());
        let failed = idx.iter().filter(|&&i| fails(i)).count();
        if s.shard.index == 1 {
            assert_eq!((s.ok, s.failed, s.missing()), (0, 0, idx.len()));
        } else {
            assert_eq!(
                (s.ok, s.failed, s.missing()),
                (idx.len() - failed, failed, 0)
            );
            want_failed += failed;
        }
    }
    assert_eq!(st.failed, want_failed);
    assert_eq!(st.missing(), split.indices(1).len());
    assert_eq!(st.to_rerun(), vec![shard(1, 3)]);

    let (code, stdout, _) = output(cli().arg("status").arg(&out));
    assert_eq!(code, Some(3), "runs missing: {stdout}");
    let script = out.join("slurm/failing.sbatch");
    assert!(
        stdout.contains(&format!("sbatch --array=1 {}", script.display())),
        "{stdout}"
    );
    assert!(stdout.contains("--shard 1/3"), "{stdout}");

    let err = merge(&out).unwrap_err();
    assert!(
        matches!(err, slabtrack::Error::Incomplete { missing: 2, .. }),
        "{err}"
    );
    let (code, _, err) = output(cli().arg("merge").arg(&out));
    assert_eq!(code, Some(3), "{err}");
    assert!(
        err.contains("2 planned run(s) have no row yet, so nothing was merged"),
        "{err}"
    );
    assert!(
        err.contains(&format!("sbatch --array=1 {}", script.display())),
        "{err}"
    );
    assert!(
        err.contains(&format!("--out {} --shard 1/3", out.display())),
        "{err}"
    );
    assert!(!out.join("metrics.parquet").exists());

    // The missing shard run: every run has a row, 3 failed; status exits 1 and says how to
    // retry them, shard by shard.
    run_lib(&plan, &out, Some(shard(1, 3)));
    let (code, stdout, _) = output(cli().arg("status").arg(&out));
    assert_eq!(code, Some(1), "{stdout}");
    assert!(
        stdout.contains("6 done (3 ok, 3 failed), 0 missing"),
        "{stdout}"
    );
    assert!(stdout.contains("slabtrack merge"), "{stdout}");
    assert!(stdout.contains("--retry-failed"), "{stdout}");
    let (code, _, err) = output(cli().arg("merge").arg(&out));
    assert_eq!(code, Some(1), "merged with failed rows: {err}");
    let (_, cols, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 6);
    let status_col = strings(&cols, "status");
    for i in 0..6 {
        let want = if fails(i) { "failed" } else { "ok" };
        assert_eq!(status_col[i as usize].as_deref(), Some(want), "run {i}");
    }
}

#[test]
fn a_killed_shard_resumes_without_duplicates() {
    let dir = scratch("shard-resume");
    let study = write_study(&dir, "slow.json", &irregular_study("slow", 4));
    let plan = plan_of(&study);
    let out = dir.join("out");
    let parts = out.join("shards/0-of-2/parts");
    let mut child = cli()
        .arg("run")
        .arg(&study)
        .arg("--out")
        .arg(&out)
        .args(["--shard", "0/2", "-j", "1", "--flush-rows", "1"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    kill_when(&mut child, || parts_in(&out.join("shards/0-of-2")) >= 2);
    assert!(
        !out.join("shards/0-of-2/metrics.parquet").exists(),
        "not interrupted"
    );

    // Resume the shard, from the environment of an array task this time (--array=1-2, task 1).
    let (code, _, err) = output(
        cli()
            .arg("run")
            .arg(&study)
            .arg("--out")
            .arg(&out)
            .args(["-j", "2"])
            .env("SLURM_ARRAY_TASK_ID", "1")
            .env("SLURM_ARRAY_TASK_MIN", "1")
            .env("SLURM_ARRAY_TASK_MAX", "2"),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("shard 0/2: 8 runs"), "{err}");
    let done_before = finished_before(&err);
    assert!((2..8).contains(&done_before), "{err}");
    let split = Split::new(&plan, 2).unwrap();
    let (_, cols, _) = read_table(&out.join("shards/0-of-2/metrics.parquet"));
    assert_eq!(u64s(&cols, "plan_index"), split.indices(0), "each run once");
    assert!(!parts.exists(), "parts removed after compaction");

    run_lib(&plan, &out, Some(shard(1, 2)));
    merge(&out).unwrap();
    let single = dir.join("single");
    run_lib(&plan, &single, None);
    assert_eq!(
        comparable(&out.join("metrics.parquet")),
        comparable(&single.join("metrics.parquet"))
    );
}

#[test]
fn bad_shard_input_is_refused_clearly_and_writes_nothing() {
    let dir = scratch("shard-bad");
    let study = write_study(&dir, "shards.json", &smoke_study());
    let out = dir.join("out");
    let run = |args: &[&str], env: &[(&str, &str)]| {
        let mut c = cli();
        c.arg("run").arg(&study).arg("--out").arg(&out).args(args);
        for (k, v) in env {
            c.env(k, v);
        }
        output(&mut c)
    };
    for (args, want) in [
        (
            vec!["--shard", "3/3"],
            "`--shard` = 3/3: shards are numbered from 0",
        ),
        (vec!["--shard", "0/0"], "N must be at least 1"),
        (vec!["--shard", "x"], "not of the form K/N"),
        (
            vec!["--shard", "0/7"],
            "6 distinct run(s): use 1 to 6 shards",
        ),
    ] {
        let (code, _, err) = run(&args, &[]);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    let array = [
        ("SLURM_ARRAY_TASK_ID", "1"),
        ("SLURM_ARRAY_TASK_MIN", "0"),
        ("SLURM_ARRAY_TASK_MAX", "2"),
    ];
    let (code, _, err) = run(&["--shard", "0/3"], &array);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("conflicts with this Slurm array task"),
        "{err}"
    );
    let (code, _, err) = run(
        &[],
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "9"),
        ],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("6 distinct run(s): use 1 to 6 shards"),
        "a 10-task array: {err}"
    );
    assert!(!out.exists(), "nothing written for refused shards");

    let slurm = |args: &[&str]| {
        output(
            cli()
                .arg("slurm")
                .arg(&study)
                .arg("--out")
                .arg(&out)
                .args(args),
        )
    };
    for (args, want) in [
        (vec!["--shards", "7"], "use 1 to 6 shards"),
        (vec!["--shards", "0"], "--shards"),
        (
            vec!["--shards", "2", "--time", "1h"],
            "a Slurm time limit is minutes",
        ),
        (
            vec!["--shards", "2", "--mem", "lots"],
            "Slurm memory is a whole number",
        ),
        (
            vec!["--shards", "2", "--partition", "a b"],
            "`--partition` = a b",
        ),
    ] {
        let (code, _, err) = slurm(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    assert!(!out.exists(), "nothing written for refused scripts");

    // One directory, one split: a 2-way shard refuses a directory prepared for 3.
    let (code, _, err) = slurm(&["--shards", "3"]);
    assert_eq!(code, Some(0), "{err}");
    let (code, _, err) = run(&["--shard", "0/2"], &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("holds shards of a split into 3; this is a split into 2"),
        "{err}"
    );
    let (code, _, err) = output(cli().arg("status").arg(dir.join("nowhere")));
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("study.json: not found"), "{err}");
}

#[test]
fn a_lock_from_another_machine_holds_until_its_lease_expires() {
    let dir = scratch("shard-lock");
    let study = write_study(&dir, "shards.json", &smoke_study());
    let plan = plan_of(&study);
    let out = dir.join("out");
    let own = out.join("shards/1-of-3");
    std::fs::create_dir_all(&own).unwrap();
    // A shard job on another node holds the lock (pid 1 there is not our pid 1).
    let lock = own.join(".lock");
    std::fs::write(&lock, "1 node-elsewhere-17\n").unwrap();
    let opts = RunOptions {
        campaign: CampaignOptions {
            jobs: Some(1),
            ..Default::default()
        },
        shard: Some(shard(1, 3)),
        ..Default::default()
    };
    let err = execute(&plan, &out, &opts, &ProgressBar::hidden())
        .unwrap_err()
        .to_string();
    assert!(err.contains("pid 1 on node-elsewhere-17"), "{err}");
    assert!(
        err.contains("expires 120 s after its last refresh"),
        "{err}"
    );
    // Merge refuses while that shard runs.
    run_lib(&plan, &out, Some(shard(0, 3)));
    let err = merge(&out).unwrap_err().to_string();
    assert!(
        err.contains("shard 1/3 is running (pid 1 on node-elsewhere-17)"),
        "{err}"
    );
    // Not refreshed for longer than the lease: that job is gone, the lock is taken over.
    let stale = std::time::SystemTime::now() - slabtrack::study::results::LOCK_LEASE;
    let f = std::fs::File::options().append(true).open(&lock).unwrap();
    f.set_modified(stale - Duration::from_secs(1)).unwrap();
    let s = execute(&plan, &out, &opts, &ProgressBar::hidden()).unwrap();
    assert_eq!(s.ran, 2);
    assert!(!lock.exists(), "released at the end");
}

#[test]
fn sigterm_at_a_time_limit_stops_a_shard_cleanly_and_a_rerun_completes_it() {
    let dir = scratch("shard-sigterm");
    let study = write_study(&dir, "slow.json", &irregular_study("slow", 4));
    let out = dir.join("out");
    let own = out.join("shards/1-of-2");
    let child = cli()
        .arg("run")
        .arg(&study)
        .arg("--out")
        .arg(&out)
        .args(["--shard", "1/2", "-j", "1", "--flush-rows", "1"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for("parts", || own.join("parts").is_dir());
    // What Slurm sends at the time limit (and scancel): SIGTERM, then SIGKILL after KillWait.
    send_signal(&child, "TERM");
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    if o.status.code() == Some(0) {
        // The shard finished before the signal arrived; nothing to check.
        return;
    }
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(
        err.contains("interrupted:") && err.contains("1-of-2/parts"),
        "{err}"
    );
    assert!(!own.join(".lock").exists(), "lock released on SIGTERM");
    let (code, _, err) = output(
        cli()
            .arg("run")
            .arg(&study)
            .arg("--out")
            .arg(&out)
            .args(["--shard", "1/2"]),
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("already finished)"), "{err}");
}
