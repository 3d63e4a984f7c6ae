//! Helpers shared by the `study_*` integration tests: tiny study files and reading Parquet back.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

use arrow::array::{Array, ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::{DataType, SchemaRef};
use serde_json::{json, Value};

/// A tiny base run (30 m track, 40/4/40 modes, smooth rail, one 1 m defect at 14.5 m): a run
/// takes milliseconds.
pub fn small_base() -> Value {
    json!({
        "preset": "paper",
        "track": { "length_m": 30, "defects": [{ "start_m": 14.5, "length_m": 1.0 }] },
        "irregularity": { "source": "none" },
        "run": {
            "end_front_wheel_m": 25,
            "window_front_wheel_m": [21.5, 25],
            "modes": { "rail": 40, "slab": 4, "support": 40 }
        }
    })
}

/// `4 × seeds` runs of ~50 ms (long enough to interrupt): the small base on a 60 m track with
/// irregularity, speeds 200–350 km/h × seeds 1..=`seeds`.
pub fn irregular_study(name: &str, seeds: u64) -> Value {
    let mut base = small_base();
    base["track"] = json!({ "length_m": 60, "defects": [{ "start_m": 29.5, "length_m": 1.0 }] });
    base["irregularity"] = json!({ "source": "german_low" });
    base["run"]["end_front_wheel_m"] = json!(55);
    base["run"]["window_front_wheel_m"] = json!([30, 55]);
    json!({
        "name": name,
        "base": base,
        "axes": [
            { "path": "run.speed_kmh", "values": [200, 250, 300, 350] },
            { "path": "irregularity.seed", "range": { "from": 1, "to": seeds, "step": 1 } }
        ]
    })
}

/// The number of runs a resumed campaign found already finished, from its closing line
/// ("… (N run now, M already finished) …").
pub fn finished_before(stderr: &str) -> usize {
    stderr
        .split(" run now, ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no skip count in {stderr:?}"))
}

/// A fresh (emptied) scratch directory for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("study-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Writes `study` as `dir/<file>` and returns the path.
pub fn write_study(dir: &Path, file: &str, study: &Value) -> PathBuf {
    let path = dir.join(file);
    std::fs::write(&path, serde_json::to_string_pretty(study).unwrap()).unwrap();
    path
}

/// Every batch of a Parquet file concatenated column by column: schema and columns by name.
pub fn read_table(path: &Path) -> (SchemaRef, BTreeMap<String, Vec<ArrayRef>>, usize) {
    let file = std::fs::File::open(path).unwrap();
    let builder =
        parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    // The builder's schema carries the file's key-value metadata.
    let schema = builder.schema().clone();
    let batches: Vec<RecordBatch> = builder.build().unwrap().map(|b| b.unwrap()).collect();
    let mut columns: BTreeMap<String, Vec<ArrayRef>> = BTreeMap::new();
    let mut rows = 0;
    for b in &batches {
        rows += b.num_rows();
        for (f, c) in schema.fields().iter().zip(b.columns()) {
            columns.entry(f.name().clone()).or_default().push(c.clone());
        }
    }
    (schema, columns, rows)
}

/// The values of column `name`, downcast to `A`, read with `get` (called on valid slots only).
fn values<A: Array + 'static, T>(
    columns: &BTreeMap<String, Vec<ArrayRef>>,
    name: &str,
    get: impl Fn(&A, usize) -> T,
) -> Vec<Option<T>> {
    columns[name]
        .iter()
        .flat_map(|c| {
            let a = c
                .as_any()
                .downcast_ref::<A>()
                .unwrap_or_else(|| panic!("{name} is not a {}", std::any::type_name::<A>()));
            (0..a.len())
                .map(|i| a.is_valid(i).then(|| get(a, i)))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// The values of a Float64 column as bit patterns (`None` for nulls).
pub fn f64_bits(columns: &BTreeMap<String, Vec<ArrayRef>>, name: &str) -> Vec<Option<u64>> {
    values(columns, name, |a: &Float64Array, i| a.value(i).to_bits())
}

/// The values of a Utf8 column (`None` for nulls).
pub fn strings(columns: &BTreeMap<String, Vec<ArrayRef>>, name: &str) -> Vec<Option<String>> {
    values(columns, name, |a: &StringArray, i| a.value(i).to_string())
}

/// The values of a non-null UInt64 column.
pub fn u64s(columns: &BTreeMap<String, Vec<ArrayRef>>, name: &str) -> Vec<u64> {
    values(columns, name, |a: &UInt64Array, i| a.value(i))
        .into_iter()
        .map(|v| v.unwrap_or_else(|| panic!("{name} has nulls")))
        .collect()
}

/// Every column of a Parquet file except `wall_time_s`, as comparable text (floats as bit
/// patterns): what "bit-identical results" compares.
pub fn column_values(path: &Path) -> Vec<(String, String)> {
    let (schema, cols, _) = read_table(path);
    schema
        .fields()
        .iter()
        .filter(|f| f.name() != "wall_time_s")
        .map(|f| {
            let v = match f.data_type() {
                DataType::Float64 => format!("{:?}", f64_bits(&cols, f.name())),
                DataType::UInt64 => format!("{:?}", u64s(&cols, f.name())),
                _ => format!("{:?}", strings(&cols, f.name())),
            };
            (f.name().clone(), v)
        })
        .collect()
}

/// Number of flushed parts (`parts/part-*.parquet`) in the results directory `dir` of a
/// campaign (or of one shard: `out/shards/K-of-N`).
pub fn parts_in(dir: &Path) -> usize {
    std::fs::read_dir(dir.join("parts")).map_or(0, |rd| {
        rd.filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            let name = name.to_string_lossy();
            name.starts_with("part-") && name.ends_with(".parquet")
        })
        .count()
    })
}

/// Waits (polling every 2 ms) until `ready()` holds; fails naming `what` if it does not within
/// 60 s.
pub fn wait_for(what: &str, mut ready: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ready() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no {what} within 60 s"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Kills a running campaign `child` as soon as `ready()` holds (e.g. two flushed parts exist):
/// the kill-and-resume tests' interruption. Fails if `ready()` does not hold within 60 s or the
/// child finishes first (then nothing was interrupted).
pub fn kill_when(child: &mut Child, mut ready: impl FnMut() -> bool) {
    wait_for("parts", || {
        ready() || {
            assert!(
                child.try_wait().unwrap().is_none(),
                "finished before the kill"
            );
            false
        }
    });
    child.kill().unwrap();
    child.wait().unwrap();
}

/// Sends `signal` (`"INT"`: Ctrl-C; `"TERM"`: Slurm's time limit and `scancel`) to a running
/// child.
pub fn send_signal(child: &Child, signal: &str) {
    let sent = std::process::Command::new("kill")
        .args([format!("-{signal}"), child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success(), "kill -{signal} {}", child.id());
}
