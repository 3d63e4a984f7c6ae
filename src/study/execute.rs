//! The executor: runs a [`Plan`] — or one shard of it — on a thread pool and stores its rows
//! crash-safely in the results directory (layout in [`super::results`]).
//!
//! On start, the finished rows in `DIR` are read back: those runs are done and skipped (failed
//! runs too, unless `retry_failed`). Killing the process at any moment loses at most the rows not
//! yet flushed; rerunning the same command completes the campaign (or the shard).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fmt;
use std::hash::{Hash, Hasher};
use std::io::IsTerminal;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;

use super::plan::{Plan, PlannedRun};
use super::results::{claim, io_err, Lock, Store};
use super::shard::Shard;
use super::slurm::shell_word;
use super::table::{self, Row, Status, Units};
use crate::budget::Budget;
use crate::error::{Error, Result};
use crate::run_spec::RunSpec;
use crate::{solve, store, ENGINE_VERSION};

/// What every campaign (`run` and `dataset`) is driven by: worker threads, whether failed runs
/// are run again, how often finished rows are flushed, and the flag that stops it.
#[derive(Debug, Clone)]
pub struct CampaignOptions {
    /// Worker threads; `None` = every core.
    pub jobs: Option<usize>,
    /// Run failed runs again instead of counting them as finished.
    pub retry_failed: bool,
    /// Flush finished rows to a part after this many rows (default 64)…
    pub flush_rows: usize,
    /// …or after this long (default 2 s), whichever comes first.
    pub flush_interval: Duration,
    /// Set from outside (e.g. on SIGINT) to stop: runs in progress finish, no new run starts,
    /// finished rows are flushed to a part, and the summary says the campaign was interrupted.
    pub cancel: Option<Arc<AtomicBool>>,
}

impl Default for CampaignOptions {
    fn default() -> Self {
        CampaignOptions {
            jobs: None,
            retry_failed: false,
            flush_rows: 64,
            flush_interval: Duration::from_secs(2),
            cancel: None,
        }
    }
}

/// Options of the executor.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Threads, retries, flushing and cancellation.
    pub campaign: CampaignOptions,
    /// Also write per-run time histories (`DIR/histories/run_id=<id>/data.parquet`); finished
    /// ok runs without a histories file are run again (their metrics are identical).
    pub histories: bool,
    /// Run only this shard of the plan (its files go to `DIR/shards/K-of-N`); `None` = all.
    pub shard: Option<Shard>,
}

/// What a campaign did.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    /// The shard run, if any.
    pub shard: Option<Shard>,
    /// Runs in the plan (in the shard, when one is run).
    pub total: usize,
    /// Runs found finished in `DIR` and skipped.
    pub skipped: usize,
    /// Runs executed by this call.
    pub ran: usize,
    /// Ok rows in the final dataset.
    pub ok: usize,
    /// Failed rows in the final dataset.
    pub failed: usize,
    /// `DIR/metrics.parquet`, or the shard's `DIR/shards/K-of-N/metrics.parquet`.
    pub metrics_path: PathBuf,
    /// True when everything was already done and no file was touched.
    pub unchanged: bool,
    /// The first failed rows: (plan index, run id, reason).
    pub failures: Vec<(u64, String, String)>,
    /// With [`RunOptions::histories`]: ok runs of the scope whose histories file is missing
    /// (it could not be written; rerun to write it).
    pub histories_missing: usize,
    /// True when [`CampaignOptions::cancel`] stopped the campaign before every run finished: the
    /// finished rows are in the scope's `parts/`, `metrics.parquet` is not (re)written; rerun
    /// to resume.
    pub interrupted: bool,
}

/// The first failed runs of a campaign (plan index, run id, reason) and the table where all of
/// them are recorded, as `run` and `dataset` print them after their summary line; nothing when
/// none failed.
pub struct Failures<'a> {
    /// Failed runs in all.
    pub failed: usize,
    /// The first of them.
    pub first: &'a [(u64, String, String)],
    /// The table that records every run's status and reason.
    pub table: &'a Path,
}

impl fmt::Display for Failures<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.failed == 0 {
            return Ok(());
        }
        for (index, id, reason) in self.first {
            writeln!(f, "  failed: run {index} ({id}): {reason}")?;
        }
        writeln!(
            f,
            "{} run(s) failed; see the `status` and `reason` columns of {} (rerun with \
             --retry-failed to try them again)",
            self.failed,
            self.table.display()
        )
    }
}

/// What `run` prints when its campaign returns: how to resume an interrupted one, or the counts
/// and the table written, how to follow a shard, the failures and the ok runs whose histories
/// could not be written.
pub struct RunReport<'a> {
    /// The study file, as the user named it.
    pub study: &'a Path,
    /// The results directory.
    pub out: &'a Path,
    /// What the campaign did.
    pub summary: &'a Summary,
}

impl fmt::Display for RunReport<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = self.summary;
        let (what, scope) = match s.shard {
            Some(shard) => (
                format!("{} shard {shard}", self.study.display()),
                super::results::shard_dir(self.out, shard),
            ),
            None => (self.study.display().to_string(), self.out.to_path_buf()),
        };
        if s.interrupted {
            return writeln!(
                f,
                "interrupted: {} of {} runs finished ({} now); their rows are in {}/parts. Rerun \
                 the same command to resume.",
                s.skipped + s.ran,
                s.total,
                s.ran,
                scope.display()
            );
        }
        if s.unchanged {
            writeln!(
                f,
                "{what}: all {} runs already finished; {} unchanged",
                s.total,
                s.metrics_path.display()
            )?;
        } else {
            writeln!(
                f,
                "{what}: {} runs ({} run now, {} already finished): {} ok, {} failed; wrote {}",
                s.total,
                s.ran,
                s.skipped,
                s.ok,
                s.failed,
                s.metrics_path.display()
            )?;
        }
        if s.shard.is_some() {
            writeln!(
                f,
                "`slabtrack status {0}` shows every shard; `slabtrack merge {0}` merges them when \
                 all are complete",
                shell_word(&self.out.display().to_string())
            )?;
        }
        write!(
            f,
            "{}",
            Failures {
                failed: s.failed,
                first: &s.failures,
                table: &s.metrics_path,
            }
        )?;
        if s.histories_missing > 0 {
            writeln!(
                f,
                "{} ok run(s) have no histories file: it could not be written (the `reason` \
                 column of {} says why); their metrics are kept. Free the space and rerun the \
                 same command to write them.",
                s.histories_missing,
                s.metrics_path.display()
            )?;
        }
        Ok(())
    }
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

fn histories_path(dir: &Path, run_id: &str) -> PathBuf {
    dir.join("histories")
        .join(format!("run_id={run_id}"))
        .join("data.parquet")
}

/// Removes the temporary files a killed process left in the histories folders of this scope's
/// runs (`DIR/histories/run_id=<id>/`), so that a Hive reader of `DIR/histories` sees only
/// complete files; other shards' folders are left alone (they may be writing now).
fn remove_history_temporaries(plan: &Plan, dir: &Path, store: &Store) {
    let root = dir.join("histories");
    let Ok(entries) = std::fs::read_dir(&root) else {
        return;
    };
    let mine: std::collections::BTreeSet<&str> = plan
        .runs
        .iter()
        .filter(|r| store.owns(r.index))
        .map(|r| r.run_id.as_str())
        .collect();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let owned = name
            .to_string_lossy()
            .strip_prefix("run_id=")
            .is_some_and(|id| mine.contains(id));
        if owned {
            store::remove_temporaries(&entry.path(), false);
        }
    }
}

thread_local! {
    /// The worker thread's last preparation, for [`with_prepared`].
    static LAST_PREPARED: RefCell<Option<solve::Prepared>> = const { RefCell::new(None) };
}

/// Calls `f` with the preparation of `spec`: the worker's last one when only the
/// irregularity differs ([`solve::prepare_reusing`]; [`run_pool`] runs such points one after
/// another), a fresh one otherwise. The preparation is taken out of the thread's slot while `f`
/// runs, so a nested call (or rayon work stolen onto this thread) prepares afresh instead of
/// finding the slot borrowed; a panic in `f` only loses the slot's content.
pub(crate) fn with_prepared<R>(
    spec: &RunSpec,
    budget: &Budget,
    f: impl FnOnce(&solve::Prepared) -> Result<R>,
) -> Result<R> {
    let mut slot = LAST_PREPARED.take();
    let result = solve::prepare_reusing(&mut slot, spec, budget).and_then(f);
    LAST_PREPARED.set(slot);
    result
}

/// Prepares one stand-alone run, as `simulate` makes it on the command line and in Python:
/// refused by its plan-time estimate above `budget` (before anything is assembled), then, for
/// `dt_s = "auto"`, checked again at its stable step before its track is assembled there.
pub fn prepare_single(spec: &RunSpec, budget: &Budget) -> Result<solve::Prepared> {
    crate::budget::check(spec, budget)?;
    solve::prepare_within(spec, budget)
}

/// Runs one point; never fails: a refused or diverging run becomes a `failed` row. When only
/// its histories cannot be written (a full disk), the row stays `ok` with its metrics and a
/// `reason` saying so; the next `run` of the campaign runs the point again to write them.
fn run_one(run: &PlannedRun, histories: Option<&Path>) -> (Row, Units) {
    let mut unwritten: Option<Error> = None;
    let (mut row, units) = run_guarded(run, || {
        let output = with_prepared(&run.spec, &run.budget, |prepared| prepared.run())?;
        if let Some(path) = histories {
            unwritten =
                write_run_histories(path, Some(&run.run_id), &run.params_json, &output).err();
        }
        let units = table::metric_units(&output.metrics, &output.histories);
        Ok((output.metrics, units))
    });
    if let Some(e) = unwritten.filter(|_| row.status == Status::Ok) {
        row.reason = Some(format!(
            "{HISTORIES_NOT_WRITTEN}: {e}; the metrics are kept, rerun the same command to \
             write them"
        ));
    }
    (row, units)
}

/// The start of the `reason` of an ok row whose histories could not be written.
pub const HISTORIES_NOT_WRITTEN: &str = "histories not written";

/// Writes a run's time histories to `path` (its folder created) with the metadata that readers
/// of the file (`plot`, Python) rely on: the engine version, the run id (campaign runs), the
/// run's parameters and its run info, each as JSON. `simulate` and campaigns both write
/// through here.
pub fn write_run_histories(
    path: &Path,
    run_id: Option<&str>,
    params_json: &str,
    output: &solve::RunOutput,
) -> Result<()> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io_err(parent))?;
    }
    let info = serde_json::to_value(&output.info).expect("run info serialises");
    let mut meta = BTreeMap::from([
        ("engine_version".to_string(), ENGINE_VERSION.to_string()),
        ("params".to_string(), params_json.to_string()),
        ("run_info".to_string(), info.to_string()),
    ]);
    if let Some(id) = run_id {
        meta.insert("run_id".to_string(), id.to_string());
    }
    store::write_histories(path, &output.histories, meta)
}

/// Writes one stand-alone run into the folder `dir` (created), as `simulate` does:
/// `histories.parquet` (through [`write_run_histories`]) and `metrics.json` (the engine
/// version, the full resolved parameters, the run info and the metrics).
pub fn write_single_run(
    dir: &Path,
    spec: &RunSpec,
    output: &solve::RunOutput,
) -> Result<WrittenRun> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    let params_json = spec.to_json();
    write_run_histories(
        &dir.join("histories.parquet"),
        None,
        &params_json.to_string(),
        output,
    )?;
    let record = serde_json::json!({
        "engine_version": ENGINE_VERSION,
        "params": params_json,
        "run_info": serde_json::to_value(&output.info).expect("run info serialises"),
        "metrics": output.metrics,
    });
    store::write_json_atomic(&dir.join("metrics.json"), &record)?;
    Ok(WrittenRun {
        dir: dir.to_path_buf(),
        preparation_time_s: output.info.preparation_time_s,
        integration_time_s: output.info.integration_time_s,
    })
}

/// What [`write_single_run`] wrote, and the run's cost; its `Display` is the line `simulate`
/// prints.
#[derive(Debug, Clone)]
pub struct WrittenRun {
    /// The folder holding `histories.parquet` and `metrics.json`.
    pub dir: PathBuf,
    /// Wall time of the preparation (s).
    pub preparation_time_s: f64,
    /// Wall time of the integration (s).
    pub integration_time_s: f64,
}

impl fmt::Display for WrittenRun {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "wrote {}/histories.parquet and metrics.json: {:.3} s of preparation, {:.3} s of \
             integration",
            self.dir.display(),
            self.preparation_time_s,
            self.integration_time_s
        )
    }
}

/// The row of one planned run: `work` computes its metrics (and writes whatever files the
/// campaign keeps for it); an error or a panic in `work` becomes a `failed` row with the reason
/// (a panic is reported as an internal error) and no metrics. Records the wall time [s] and the
/// engine version. Shared by `run` and `dataset` campaigns.
pub(crate) fn run_guarded(
    run: &PlannedRun,
    work: impl FnOnce() -> Result<(BTreeMap<String, f64>, Units)>,
) -> (Row, Units) {
    let clock = Instant::now();
    let (status, reason, metrics, units) = match catch_unwind(AssertUnwindSafe(work)) {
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

/// A pool of `jobs` worker threads (`None`: one per core), or why it could not be started.
pub(crate) fn worker_pool(jobs: Option<usize>) -> std::result::Result<rayon::ThreadPool, String> {
    let jobs = jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| format!("cannot start {jobs} worker threads: {e}"))
}

/// Runs `todo` with `work` on a pool of worker threads, flushing the rows to `store` as they
/// finish (and keeping `lock` fresh) until every run is done, the campaign is cancelled, or a
/// flush fails (then no new run starts and the error is returned). A run whose id has
/// `repeats` (plan indices of the same point repeated in a design) is run once; its row is
/// copied to them. Returns the number of rows finished, repeats included.
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_pool(
    todo: &[&PlannedRun],
    repeats: &BTreeMap<&str, Vec<u64>>,
    drive: &CampaignOptions,
    dir: &Path,
    store: &mut Store,
    lock: &mut Lock,
    progress: &ProgressBar,
    work: impl Fn(&PlannedRun) -> (Row, Units) + Sync,
) -> Result<usize> {
    if todo.is_empty() {
        return Ok(0);
    }
    // Points that share a preparation (they differ only in the irregularity) one after
    // another, so that a worker reuses it; otherwise in plan order. Rows are stored by plan
    // index, so the order changes no result.
    // Keys are hashed (a collision only places two groups together: `prepare_reusing` compares
    // the parameters themselves).
    let mut group_of: BTreeMap<u64, usize> = BTreeMap::new();
    let mut order: Vec<(usize, &PlannedRun)> = todo
        .iter()
        .map(|run| {
            let mut hasher = std::hash::DefaultHasher::new();
            serde_json::to_string(&solve::preparation_key(&run.spec))
                .expect("parameters serialise")
                .hash(&mut hasher);
            let key = hasher.finish();
            let next = group_of.len();
            (*group_of.entry(key).or_insert(next), *run)
        })
        .collect();
    order.sort_by_key(|(group, _)| *group);
    let todo: Vec<&PlannedRun> = order.into_iter().map(|(_, run)| run).collect();
    let cancelled = || {
        drive
            .cancel
            .as_deref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    };
    let pool = worker_pool(drive.jobs).map_err(|reason| Error::Store {
        path: dir.to_path_buf(),
        reason,
    })?;
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<(Row, Units)>();
    let mut done_now = 0usize;
    let mut failed_now = 0usize;
    let mut first_error: Option<Error> = None;
    std::thread::scope(|scope| {
        let (stop, work) = (&stop, &work);
        scope.spawn(move || {
            pool.install(|| {
                todo.par_iter().for_each_with(tx, |tx, &run| {
                    if stop.load(Ordering::Relaxed) || cancelled() {
                        return;
                    }
                    let _ = tx.send(work(run));
                })
            })
        });
        let mut buffer: Vec<(Row, Units)> = Vec::new();
        let mut last_flush = Instant::now();
        loop {
            let wait = drive.flush_interval.saturating_sub(last_flush.elapsed());
            let due = match rx.recv_timeout(wait) {
                Ok(item) => {
                    let copies = repeats
                        .get(item.0.run_id.as_str())
                        .map_or(&[][..], Vec::as_slice);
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
                    buffer.len() >= drive.flush_rows.max(1)
                        || last_flush.elapsed() >= drive.flush_interval
                }
                Err(mpsc::RecvTimeoutError::Timeout) => true,
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            };
            lock.refresh();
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
    match first_error {
        Some(e) => Err(e),
        None => Ok(done_now),
    }
}

/// Runs every point of `plan` (or of [`RunOptions::shard`]) not yet finished in `dir` and
/// compacts the rows into `dir/metrics.parquet` (a shard's into its own file). Failed runs do not
/// make this an error: see [`Summary::failed`].
pub fn execute(
    plan: &Plan,
    dir: &Path,
    opts: &RunOptions,
    progress: &ProgressBar,
) -> Result<Summary> {
    let mut lock = claim(plan, dir, opts.shard)?;
    let mut store = Store::open(plan, dir, opts.shard)?;
    store.remove_temporaries();
    remove_history_temporaries(plan, dir, &store);

    let needs_run = |run: &PlannedRun| match store.rows.get(&run.index) {
        None => true,
        Some(row) => match row.status {
            Status::Failed => opts.campaign.retry_failed,
            Status::Ok => opts.histories && !histories_path(dir, &run.run_id).exists(),
        },
    };
    let mine: Vec<&PlannedRun> = plan.runs.iter().filter(|r| store.owns(r.index)).collect();
    let pending: Vec<&PlannedRun> = mine.iter().copied().filter(|r| needs_run(r)).collect();
    let total = mine.len();
    let skipped = total - pending.len();
    let unchanged = pending.is_empty() && store.is_compacted();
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
    progress.set_length(total as u64);
    progress.set_position(skipped as u64);
    let hist_dir = opts.histories.then_some(dir);
    let work = |run: &PlannedRun| {
        let hist = hist_dir.map(|d| histories_path(d, &run.run_id));
        run_one(run, hist.as_deref())
    };
    let done_now = run_pool(
        &todo,
        &twins,
        &opts.campaign,
        dir,
        &mut store,
        &mut lock,
        progress,
        work,
    )?;
    let interrupted = done_now < pending.len();
    if !unchanged && !interrupted {
        store.compact()?;
    }
    let failures = store.failures();
    let histories_missing = if opts.histories {
        mine.iter()
            .filter(|r| {
                store
                    .rows
                    .get(&r.index)
                    .is_some_and(|row| row.status == Status::Ok)
                    && !histories_path(dir, &r.run_id).exists()
            })
            .count()
    } else {
        0
    };
    let mut metrics_path = store.compacted_path();
    if !metrics_path.exists() && unchanged {
        metrics_path = dir.join("metrics.parquet");
    }
    Ok(Summary {
        shard: opts.shard,
        total,
        skipped,
        ran: done_now,
        ok: store.rows.len() - failures.len(),
        failed: failures.len(),
        metrics_path,
        unchanged,
        failures: failures.into_iter().take(5).collect(),
        histories_missing,
        interrupted,
    })
}
