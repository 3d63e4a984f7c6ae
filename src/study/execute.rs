//! The executor: runs a [`Plan`] on a thread pool and stores its rows crash-safely.
//!
//! Layout of the output directory `DIR`:
//! - `study.json` — the study as read, its resolved base run, the plan digest and the engine
//!   version; a rerun into `DIR` must plan the same runs.
//! - `parts/part-<seq>-<pid>.parquet` — rows of finished runs, flushed every few seconds or
//!   rows while the campaign runs (each written to a `.tmp-<pid>` name and renamed into place).
//! - `metrics.parquet` — every run exactly once, sorted by plan index; written atomically when
//!   the campaign completes, after which the parts are removed.
//! - `histories/run_id=<id>/data.parquet` — per-run time histories with `--histories`.
//!
//! On start, the rows of `metrics.parquet` and of every part are read back: those runs are done
//! and skipped (failed runs too, unless `retry_failed`). Killing the process at any moment loses
//! at most the rows not yet flushed; rerunning the same command completes the campaign.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde_json::{json, Value};

use super::plan::{Plan, PlannedRun};
use super::table::{self, Row, Status, Units};
use crate::error::{Error, Result};
use crate::{solve, store, ENGINE_VERSION};

/// Options of the executor.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Worker threads; `None` = every core.
    pub jobs: Option<usize>,
    /// Also write per-run time histories (`DIR/histories/run_id=<id>/data.parquet`); finished
    /// ok runs without a histories file are run again (their metrics are identical).
    pub histories: bool,
    /// Run failed runs again instead of counting them as finished.
    pub retry_failed: bool,
    /// Flush finished rows to a part after this many rows…
    pub flush_rows: usize,
    /// …or after this long, whichever comes first.
    pub flush_interval: Duration,
    /// Set from outside (e.g. on SIGINT) to stop: runs in progress finish, no new run starts,
    /// finished rows are flushed to a part, and [`Summary::interrupted`] is set.
    pub cancel: Option<Arc<AtomicBool>>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            jobs: None,
            histories: false,
            retry_failed: false,
            flush_rows: 64,
            flush_interval: Duration::from_secs(2),
            cancel: None,
        }
    }
}

/// What a campaign did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// Runs in the plan.
    pub total: usize,
    /// Runs found finished in `DIR` and skipped.
    pub skipped: usize,
    /// Runs executed by this call.
    pub ran: usize,
    /// Ok rows in the final dataset.
    pub ok: usize,
    /// Failed rows in the final dataset.
    pub failed: usize,
    /// `DIR/metrics.parquet`.
    pub metrics_path: PathBuf,
    /// True when everything was already done and no file was touched.
    pub unchanged: bool,
    /// The first failed rows: (plan index, run id, reason).
    pub failures: Vec<(u64, String, String)>,
    /// True when [`RunOptions::cancel`] stopped the campaign before every run finished: the
    /// finished rows are in `DIR/parts`, `metrics.parquet` is not (re)written; rerun to resume.
    pub interrupted: bool,
}

/// A progress bar for `total` runs on stderr, hidden when stderr is not a terminal.
pub fn progress_bar(total: u64) -> ProgressBar {
    let target = if std::io::stderr().is_terminal() {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    let bar = ProgressBar::with_draw_target(Some(total), target);
    if let Ok(style) = ProgressStyle::with_template(
        "{bar:30} {pos}/{len} runs  {per_sec}  ETA {eta}  {elapsed_precise}  {msg}",
    ) {
        bar.set_style(style);
    }
    bar
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// `DIR/.lock`: one campaign process per directory.
struct Lock(PathBuf);

impl Lock {
    fn take(dir: &Path) -> Result<Lock> {
        let path = dir.join(".lock");
        if let Ok(text) = std::fs::read_to_string(&path) {
            let pid = text.trim();
            if pid != std::process::id().to_string() && process_alive(pid) {
                return Err(Error::Store {
                    path,
                    reason: format!(
                        "another slabtrack process (pid {pid}) is running a campaign into this \
                         directory; wait for it, or delete the lock file if it is not running"
                    ),
                });
            }
        }
        std::fs::write(&path, std::process::id().to_string()).map_err(io_err(&path))?;
        Ok(Lock(path))
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn process_alive(pid: &str) -> bool {
    if cfg!(target_os = "linux") {
        !pid.is_empty() && Path::new("/proc").join(pid).exists()
    } else {
        true
    }
}

fn manifest(plan: &Plan) -> Value {
    let mut m = json!({
        "engine_version": ENGINE_VERSION,
        "study_file": plan.file,
        "name": plan.study.name,
        "runs": plan.runs.len(),
        "plan_digest": plan.digest(),
        "study": plan.study.to_json(),
        "base_resolved": plan.base_json,
    });
    if let Some(p) = &plan.points_file {
        m["points_file"] = json!(p);
    }
    m
}

/// Writes `DIR/study.json`, or checks that the one there describes the same plan.
fn check_manifest(plan: &Plan, dir: &Path) -> Result<()> {
    let path = dir.join("study.json");
    let mine = manifest(plan);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return store::write_json_atomic(&path, &mine)
        }
        Err(source) => return Err(Error::Io { path, source }),
    };
    let theirs: Value = serde_json::from_str(&text).map_err(|e| Error::Store {
        path: path.clone(),
        reason: format!("not a slabtrack study record ({e}); use another --out directory"),
    })?;
    let refuse = |reason: String| Error::Store {
        path: path.clone(),
        reason: format!("{reason}; use another --out directory, or rerun the study that made it"),
    };
    if theirs["name"] != mine["name"] {
        return Err(refuse(format!(
            "this directory holds results of study {} ({}), not {} ({})",
            theirs["name"], theirs["study_file"], mine["name"], plan.file
        )));
    }
    if theirs["plan_digest"] != mine["plan_digest"] {
        let mut diffs: Vec<String> = ["base", "axes", "zip", "sampling", "parameters", "derived"]
            .iter()
            .filter(|k| theirs["study"][**k] != mine["study"][**k])
            .map(|k| format!("`{k}` differs"))
            .collect();
        if theirs["points_file"] != mine["points_file"] {
            diffs.push(format!(
                "points file {} there, {} here",
                theirs["points_file"], mine["points_file"]
            ));
        }
        if theirs["engine_version"] != mine["engine_version"] {
            diffs.push(format!(
                "engine version {} there, {ENGINE_VERSION} here",
                theirs["engine_version"]
            ));
        }
        if diffs.is_empty() {
            diffs.push("the resolved runs differ".into());
        }
        return Err(refuse(format!(
            "study {} in this directory was planned differently from {} ({})",
            theirs["name"],
            plan.file,
            diffs.join(", ")
        )));
    }
    Ok(())
}

/// Rows known to be finished, and where they came from.
struct Store<'a> {
    plan: &'a Plan,
    dir: PathBuf,
    parts_dir: PathBuf,
    rows: BTreeMap<u64, Row>,
    units: Units,
    parts: Vec<PathBuf>,
    next_seq: u64,
}

fn part_seq(name: &str) -> Option<u64> {
    name.strip_prefix("part-")?
        .strip_suffix(".parquet")?
        .split('-')
        .next()?
        .parse()
        .ok()
}

impl<'a> Store<'a> {
    fn open(plan: &'a Plan, dir: &Path) -> Result<Store<'a>> {
        let parts_dir = dir.join("parts");
        let mut store = Store {
            plan,
            dir: dir.to_path_buf(),
            parts_dir: parts_dir.clone(),
            rows: BTreeMap::new(),
            units: Units::new(),
            parts: Vec::new(),
            next_seq: 0,
        };
        let metrics = store.metrics_path();
        if metrics.exists() {
            store.absorb(&metrics)?;
        }
        let mut parts: Vec<(u64, PathBuf)> = Vec::new();
        if parts_dir.is_dir() {
            for entry in std::fs::read_dir(&parts_dir).map_err(io_err(&parts_dir))? {
                let path = entry.map_err(io_err(&parts_dir))?.path();
                let name = path.file_name().unwrap_or_default().to_string_lossy();
                if name.contains(".tmp-") {
                    // Left by a killed process: never renamed, so never counted.
                    let _ = std::fs::remove_file(&path);
                } else if let Some(seq) = part_seq(&name) {
                    parts.push((seq, path));
                }
            }
        }
        parts.sort();
        for (seq, path) in parts {
            store.absorb(&path)?;
            store.next_seq = store.next_seq.max(seq + 1);
            store.parts.push(path);
        }
        Ok(store)
    }

    fn metrics_path(&self) -> PathBuf {
        self.dir.join("metrics.parquet")
    }

    fn absorb(&mut self, path: &Path) -> Result<()> {
        let (rows, units) = table::read_rows(self.plan, path)?;
        self.units.extend(units);
        for row in rows {
            self.rows.insert(row.plan_index, row);
        }
        Ok(())
    }

    fn flush(&mut self, buffer: &mut Vec<(Row, Units)>) -> Result<()> {
        if buffer.is_empty() {
            return Ok(());
        }
        std::fs::create_dir_all(&self.parts_dir).map_err(io_err(&self.parts_dir))?;
        buffer.sort_by_key(|(row, _)| row.plan_index);
        for (_, units) in buffer.iter() {
            self.units
                .extend(units.iter().map(|(k, v)| (k.clone(), v.clone())));
        }
        let path = self.parts_dir.join(format!(
            "part-{:06}-{}.parquet",
            self.next_seq,
            std::process::id()
        ));
        let rows: Vec<&Row> = buffer.iter().map(|(row, _)| row).collect();
        let batch = table::to_batch(self.plan, &rows, &self.units, &path)?;
        store::write_parquet_atomic(&path, batch.schema(), &[batch])?;
        self.next_seq += 1;
        self.parts.push(path);
        for (row, _) in buffer.drain(..) {
            self.rows.insert(row.plan_index, row);
        }
        Ok(())
    }

    /// Writes every row to `metrics.parquet` atomically, then removes the parts.
    fn compact(&mut self) -> Result<()> {
        let path = self.metrics_path();
        let rows: Vec<&Row> = self.rows.values().collect();
        let batch = table::to_batch(self.plan, &rows, &self.units, &path)?;
        store::write_parquet_atomic(&path, batch.schema(), &[batch])?;
        for part in self.parts.drain(..) {
            std::fs::remove_file(&part).map_err(io_err(&part))?;
        }
        let _ = std::fs::remove_dir(&self.parts_dir);
        Ok(())
    }
}

fn histories_path(dir: &Path, run_id: &str) -> PathBuf {
    dir.join("histories")
        .join(format!("run_id={run_id}"))
        .join("data.parquet")
}

/// Runs one point; never fails: a refused or diverging run becomes a `failed` row.
fn run_one(run: &PlannedRun, histories: Option<&Path>) -> (Row, Units) {
    let clock = Instant::now();
    let outcome = catch_unwind(AssertUnwindSafe(
        || -> Result<(BTreeMap<String, f64>, Units)> {
            let prepared = solve::prepare(&run.params)?;
            let output = prepared.run()?;
            if let Some(path) = histories {
                if let Some(parent) = path.parent() {
                    std::fs::create_dir_all(parent).map_err(io_err(parent))?;
                }
                let info = serde_json::to_value(&output.info).expect("run info serialises");
                let meta = BTreeMap::from([
                    ("engine_version".to_string(), ENGINE_VERSION.to_string()),
                    ("run_id".to_string(), run.run_id.clone()),
                    ("params".to_string(), run.params_json.clone()),
                    ("run_info".to_string(), info.to_string()),
                ]);
                store::write_histories(path, &output.histories, meta)?;
            }
            let units = table::metric_units(&output.metrics, &output.histories);
            Ok((output.metrics, units))
        },
    ));
    let (status, reason, metrics, units) = match outcome {
        Ok(Ok((metrics, units))) => (Status::Ok, None, metrics, units),
        Ok(Err(e)) => (
            Status::Failed,
            Some(e.to_string()),
            BTreeMap::new(),
            Units::new(),
        ),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_default();
            let reason = format!("internal error (please report): {msg}");
            (Status::Failed, Some(reason), BTreeMap::new(), Units::new())
        }
    };
    let row = Row {
        plan_index: run.index,
        run_id: run.run_id.clone(),
        status,
        reason,
        wall_time_s: clock.elapsed().as_secs_f64(),
        engine_version: ENGINE_VERSION.to_string(),
        metrics,
    };
    (row, units)
}

/// Runs every point of `plan` not yet finished in `dir` and compacts the rows into
/// `dir/metrics.parquet`. Failed runs do not make this an error: see [`Summary::failed`].
pub fn execute(
    plan: &Plan,
    dir: &Path,
    opts: &RunOptions,
    progress: &ProgressBar,
) -> Result<Summary> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let _lock = Lock::take(dir)?;
    check_manifest(plan, dir)?;
    let mut store = Store::open(plan, dir)?;

    let needs_run = |run: &PlannedRun| match store.rows.get(&run.index) {
        None => true,
        Some(row) => match row.status {
            Status::Failed => opts.retry_failed,
            Status::Ok => opts.histories && !histories_path(dir, &run.run_id).exists(),
        },
    };
    let pending: Vec<&PlannedRun> = plan.runs.iter().filter(|r| needs_run(r)).collect();
    let total = plan.runs.len();
    let skipped = total - pending.len();
    let unchanged = pending.is_empty() && store.parts.is_empty() && store.metrics_path().exists();
    // A point repeated in a design (same run id) is computed once; its row is copied to the
    // repeats' plan indices.
    let mut todo: Vec<&PlannedRun> = Vec::with_capacity(pending.len());
    let mut twins: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
    for run in &pending {
        match twins.get_mut(run.run_id.as_str()) {
            Some(more) => more.push(run.index),
            None => {
                twins.insert(run.run_id.as_str(), Vec::new());
                todo.push(run);
            }
        }
    }
    let cancelled = || {
        opts.cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    };
    let mut done_now = 0usize;

    progress.set_length(total as u64);
    progress.set_position(skipped as u64);
    let mut failed_now = 0usize;
    let mut first_error: Option<Error> = None;
    if !todo.is_empty() {
        let jobs = opts
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs.max(1))
            .build()
            .map_err(|e| Error::Store {
                path: dir.to_path_buf(),
                reason: format!("cannot start {jobs} worker threads: {e}"),
            })?;
        let stop = AtomicBool::new(false);
        let (tx, rx) = mpsc::channel::<(Row, Units)>();
        let hist_dir = opts.histories.then_some(dir);
        std::thread::scope(|scope| {
            let todo = &todo;
            let stop = &stop;
            scope.spawn(move || {
                pool.install(|| {
                    todo.par_iter().for_each_with(tx, |tx, run| {
                        if stop.load(Ordering::Relaxed) || cancelled() {
                            return;
                        }
                        let hist = hist_dir.map(|d| histories_path(d, &run.run_id));
                        let _ = tx.send(run_one(run, hist.as_deref()));
                    })
                })
            });
            let mut buffer: Vec<(Row, Units)> = Vec::new();
            let mut last_flush = Instant::now();
            loop {
                let wait = opts.flush_interval.saturating_sub(last_flush.elapsed());
                let due = match rx.recv_timeout(wait) {
                    Ok(item) => {
                        let copies = &twins[item.0.run_id.as_str()];
                        if item.0.status == Status::Failed {
                            failed_now += 1 + copies.len();
                            progress.set_message(format!("{failed_now} failed"));
                        }
                        progress.inc(1 + copies.len() as u64);
                        done_now += 1 + copies.len();
                        for &index in copies {
                            let mut row = item.0.clone();
                            row.plan_index = index;
                            buffer.push((row, item.1.clone()));
                        }
                        buffer.push(item);
                        buffer.len() >= opts.flush_rows.max(1)
                            || last_flush.elapsed() >= opts.flush_interval
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => true,
                    Err(mpsc::RecvTimeoutError::Disconnected) => break,
                };
                if due && first_error.is_none() {
                    if let Err(e) = store.flush(&mut buffer) {
                        stop.store(true, Ordering::Relaxed);
                        first_error = Some(e);
                    }
                    last_flush = Instant::now();
                }
            }
            if first_error.is_none() {
                if let Err(e) = store.flush(&mut buffer) {
                    first_error = Some(e);
                }
            }
        });
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let interrupted = done_now < pending.len();
    if !unchanged && !interrupted {
        store.compact()?;
    }
    let failures: Vec<(u64, String, String)> = store
        .rows
        .values()
        .filter(|r| r.status == Status::Failed)
        .map(|r| {
            (
                r.plan_index,
                r.run_id.clone(),
                r.reason.clone().unwrap_or_default(),
            )
        })
        .collect();
    Ok(Summary {
        total,
        skipped,
        ran: done_now,
        ok: store.rows.len() - failures.len(),
        failed: failures.len(),
        metrics_path: store.metrics_path(),
        unchanged,
        failures: failures.into_iter().take(5).collect(),
        interrupted,
    })
}
