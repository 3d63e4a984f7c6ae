//! The dataset campaign: every planned run on a thread pool, its windows written as one file
//! per run and table, a ledger row per run (ok or failed with its reason), resumable.
//!
//! Layout of `DIR`:
//! - `study.json` — the study as read, the `dataset` section, the resolved base run, the plan
//!   digest, the partition keys and the engine version; a rerun into `DIR` must plan the same.
//! - `onboard/<key>=<value>/…/run-<run_id>.parquet`, `wayside/…` — the tables
//!   ([`super::table`]); each file is written to a temporary name and renamed into place by the
//!   worker that ran the run, before the run's ledger row exists.
//! - `parts/part-<seq>-<pid>.parquet` — ledger rows flushed while the campaign runs.
//! - `runs.parquet` — the ledger, one row per run in plan order, in the format of `run`'s
//!   `metrics.parquet` (run id, axes, status, reason, wall time, engine version, full
//!   parameters, the solver's metrics) plus the window counts `{table}_windows` and
//!   `{table}_defect_windows`; written atomically when the campaign completes, then the parts
//!   are removed.
//!
//! A run is finished when the ledger has its row (and, if ok, its files exist). A file is named
//! by its run id, so a run that is run again (killed before its row was flushed, or its file
//! removed) replaces its file instead of adding rows: no row is lost or duplicated.
//!
//! The machinery is the study engine's: `DIR/.lock` is its `Lock`, the ledger its row
//! `Store` (parts, resume, compaction) under another file name, and the runs go through its
//! worker pool (`run_pool`) and guarded single run (`run_guarded`), all in [`crate::study`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use indicatif::ProgressBar;
use serde_json::{json, Value};

use super::sensors::extract;
use super::spec::DatasetPlan;
use super::table::{onboard_batch, run_file, wayside_batch, TABLES};
use crate::error::{Error, Result};
use crate::study::execute::{run_guarded, run_pool, CampaignOptions, Failures};
use crate::study::results::{Lock, Store};
use crate::study::table::{metric_units, Row, Status, Units};
use crate::study::PlannedRun;
use crate::{store, ENGINE_VERSION};

/// Options of a dataset campaign: those of every campaign (threads, retries, flushing of the
/// ledger rows, cancellation).
pub type DatasetOptions = CampaignOptions;

/// Windows of one table over the ok runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Balance {
    /// `onboard` or `wayside`.
    pub table: &'static str,
    /// Rows.
    pub windows: u64,
    /// Rows with `defect_present`.
    pub defect: u64,
}

/// What a dataset campaign did.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Runs in the plan.
    pub total: usize,
    /// Runs found finished in `DIR`.
    pub skipped: usize,
    /// Runs executed by this call.
    pub ran: usize,
    /// Ok runs in the ledger.
    pub ok: usize,
    /// Failed runs in the ledger.
    pub failed: usize,
    /// The first failed runs: (plan index, run id, reason).
    pub failures: Vec<(u64, String, String)>,
    /// Stopped by [`CampaignOptions::cancel`] before every run finished (rerun to resume).
    pub interrupted: bool,
    /// Everything was already done; no file was touched.
    pub unchanged: bool,
    /// `DIR/runs.parquet`.
    pub runs_path: PathBuf,
    /// Class balance of each table.
    pub balance: Vec<Balance>,
}

/// What `dataset` prints when its campaign returns: how to resume an interrupted one, or the
/// counts, where the tables are, each table's class balance and the failures.
pub struct DatasetReport<'a> {
    /// The study file, as the user named it.
    pub study: &'a Path,
    /// The output directory.
    pub out: &'a Path,
    /// What the campaign did.
    pub summary: &'a DatasetSummary,
}

impl std::fmt::Display for DatasetReport<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self.summary;
        if s.interrupted {
            return writeln!(
                f,
                "interrupted: {} of {} runs finished ({} now); rerun the same command to resume.",
                s.skipped + s.ran,
                s.total,
                s.ran
            );
        }
        writeln!(
            f,
            "{}: {} runs ({} run now, {} already finished): {} ok, {} failed; tables in {}",
            self.study.display(),
            s.total,
            s.ran,
            s.skipped,
            s.ok,
            s.failed,
            self.out.display()
        )?;
        for line in s.balance_lines() {
            writeln!(f, "  {line}")?;
        }
        write!(
            f,
            "{}",
            Failures {
                failed: s.failed,
                first: &s.failures,
                table: &s.runs_path,
            }
        )
    }
}

impl DatasetSummary {
    /// One line per table: rows, defect and intact windows with their shares.
    pub fn balance_lines(&self) -> Vec<String> {
        self.balance
            .iter()
            .map(|b| {
                let share = |k: u64| {
                    if b.windows == 0 {
                        0.0
                    } else {
                        100.0 * k as f64 / b.windows as f64
                    }
                };
                format!(
                    "{}: {} windows, {} with a defect ({:.1} %), {} intact ({:.1} %)",
                    b.table,
                    b.windows,
                    b.defect,
                    share(b.defect),
                    b.windows - b.defect,
                    share(b.windows - b.defect)
                )
            })
            .collect()
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The tables this dataset writes.
fn tables(ds: &DatasetPlan) -> Vec<&'static str> {
    let on = [ds.spec.onboard.is_some(), ds.spec.wayside.is_some()];
    TABLES
        .iter()
        .zip(on)
        .filter(|(_, o)| *o)
        .map(|(t, _)| *t)
        .collect()
}

fn manifest(ds: &DatasetPlan) -> Value {
    let keys: Vec<Value> = ds
        .partitions
        .iter()
        .map(|(a, key)| json!({ "path": ds.plan.axes[*a].path, "key": key }))
        .collect();
    json!({
        "engine_version": ENGINE_VERSION,
        "study_file": ds.plan.file,
        "name": ds.plan.study.name,
        "runs": ds.plan.runs.len(),
        "plan_digest": ds.plan.digest(),
        "study": ds.plan.study.to_json(),
        "dataset": ds.spec,
        "partitions": keys,
        "tables": tables(ds),
        "base_resolved": ds.plan.base_json,
    })
}

/// Writes `DIR/study.json`, or checks that the one there describes the same dataset.
fn check_manifest(ds: &DatasetPlan, dir: &Path) -> Result<()> {
    let path = dir.join("study.json");
    let mine = manifest(ds);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return store::write_json_atomic(&path, &mine)
        }
        Err(source) => return Err(Error::Io { path, source }),
    };
    let refuse = |reason: String| Error::Store {
        path: path.clone(),
        reason: format!(
            "{reason}; use another --out directory, or rerun the study that made this one"
        ),
    };
    let theirs: Value = serde_json::from_str(&text)
        .map_err(|e| refuse(format!("not a slabtrack study record ({e})")))?;
    if theirs.get("dataset").is_none() {
        return Err(refuse(
            "this directory holds a `run` campaign, not a dataset".into(),
        ));
    }
    let differs: Vec<&str> = [
        "name",
        "plan_digest",
        "dataset",
        "partitions",
        "engine_version",
    ]
    .into_iter()
    .filter(|k| theirs[*k] != mine[*k])
    .collect();
    if differs.is_empty() {
        return Ok(());
    }
    Err(refuse(format!(
        "the dataset in this directory (study {}, {}) differs from {} in {}",
        theirs["name"],
        theirs["study_file"],
        ds.plan.file,
        differs.join(", ")
    )))
}

/// The ledger's compacted file in `DIR`.
const LEDGER_FILE: &str = "runs.parquet";

/// Whether an ok row's files are all there.
fn files_present(ds: &DatasetPlan, dir: &Path, run: &PlannedRun, row: &Row) -> bool {
    tables(ds).iter().all(|t| {
        let n = row
            .metrics
            .get(&format!("{t}_windows"))
            .copied()
            .unwrap_or(0.0);
        n == 0.0 || run_file(ds, dir, t, run).exists()
    })
}

/// Runs one point and writes its files; never fails: a refused or diverging run, or one whose
/// files cannot be written, becomes a `failed` row (and leaves no file).
fn run_one(ds: &DatasetPlan, run: &PlannedRun, dir: &Path) -> (Row, Units) {
    run_guarded(run, || {
        let ex = extract(&ds.spec, run)?;
        let mut metrics = ex.output.metrics.clone();
        let mut units = metric_units(&metrics, &ex.output.histories);
        let mut files: Vec<(PathBuf, arrow::array::RecordBatch)> = Vec::new();
        for t in tables(ds) {
            let path = run_file(ds, dir, t, run);
            let batch = match t {
                "onboard" => onboard_batch(ds, run, &ex, &path)?,
                _ => wayside_batch(ds, run, &ex, &path)?,
            };
            let Some(batch) = batch else { continue };
            let defect = match t {
                "onboard" => ex
                    .onboard
                    .as_ref()
                    .map_or(0, |(_, r)| r.iter().filter(|w| w.labels.present).count()),
                _ => ex
                    .wayside
                    .as_ref()
                    .map_or(0, |(_, r)| r.iter().filter(|w| w.labels.present).count()),
            };
            metrics.insert(format!("{t}_windows"), batch.num_rows() as f64);
            metrics.insert(format!("{t}_defect_windows"), defect as f64);
            units.insert(format!("{t}_windows"), "windows".into());
            units.insert(format!("{t}_defect_windows"), "windows".into());
            if batch.num_rows() > 0 {
                files.push((path, batch));
            }
        }
        let mut written: Vec<&Path> = Vec::new();
        for (path, batch) in &files {
            let result = path
                .parent()
                .map_or(Ok(()), |p| std::fs::create_dir_all(p).map_err(io_err(p)))
                .and_then(|()| {
                    store::write_parquet_atomic(path, batch.schema(), std::slice::from_ref(batch))
                });
            if let Err(e) = result {
                for w in written {
                    let _ = std::fs::remove_file(w);
                }
                return Err(e);
            }
            written.push(path);
        }
        Ok((metrics, units))
    })
}

/// Runs every point of the dataset not yet finished in `dir`, then compacts the ledger into
/// `dir/runs.parquet`. Failed runs do not make this an error: see [`DatasetSummary::failed`].
pub fn execute(
    ds: &DatasetPlan,
    dir: &Path,
    opts: &DatasetOptions,
    progress: &ProgressBar,
) -> Result<DatasetSummary> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let mut lock = Lock::take_dir(dir)?;
    check_manifest(ds, dir)?;
    let mut ledger = Store::open_ledger(&ds.plan, dir, LEDGER_FILE)?;
    ledger.remove_temporaries();
    for t in tables(ds) {
        store::remove_temporaries(&dir.join(t), true);
    }
    let pending: Vec<&PlannedRun> = ds
        .plan
        .runs
        .iter()
        .filter(|run| match ledger.rows.get(&run.index) {
            None => true,
            Some(row) => match row.status {
                Status::Failed => opts.retry_failed,
                Status::Ok => !files_present(ds, dir, run, row),
            },
        })
        .collect();
    let total = ds.plan.runs.len();
    let skipped = total - pending.len();
    let unchanged = pending.is_empty() && ledger.is_compacted();
    progress.set_length(total as u64);
    progress.set_position(skipped as u64);
    // Every planned run is run on its own, a repeated point too: its windows carry its plan
    // index.
    let no_repeats = BTreeMap::new();
    let done_now = run_pool(
        &pending,
        &no_repeats,
        opts,
        dir,
        &mut ledger,
        &mut lock,
        progress,
        |run| run_one(ds, run, dir),
    )?;
    let interrupted = done_now < pending.len();
    if !unchanged && !interrupted {
        ledger.compact()?;
    }
    let failures = ledger.failures();
    let count = |name: String| -> u64 {
        ledger
            .rows
            .values()
            .filter(|r| r.status == Status::Ok)
            .map(|r| r.metrics.get(&name).copied().unwrap_or(0.0) as u64)
            .sum()
    };
    let balance = tables(ds)
        .into_iter()
        .map(|t| Balance {
            table: t,
            windows: count(format!("{t}_windows")),
            defect: count(format!("{t}_defect_windows")),
        })
        .collect();
    Ok(DatasetSummary {
        total,
        skipped,
        ran: done_now,
        ok: ledger.rows.len() - failures.len(),
        failed: failures.len(),
        failures: failures.into_iter().take(5).collect(),
        interrupted,
        unchanged,
        runs_path: ledger.compacted_path(),
        balance,
    })
}
