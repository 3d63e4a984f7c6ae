//! The results directory `DIR` of a campaign: its files, the study record, the locks, and the
//! rows stored so far. Shared by the executor ([`super::execute`]), `status` and `merge`
//! ([`super::status`]); the lock and the row store also serve a dataset's directory and its
//! `runs.parquet` ledger ([`crate::dataset`]).
//!
//! Layout:
//! - `study.json` — the study as read, its resolved base run, the plan digest and the engine
//!   version; every process writing into `DIR` must plan the same runs. Created once, atomically
//!   even when shards on several machines start at the same moment ([`store::write_json_once`]).
//! - `metrics.parquet` — every run exactly once, sorted by plan index: written by a whole-plan
//!   `run` when it completes and by `merge`.
//! - `parts/part-<seq>-<pid>.parquet` — rows flushed by a whole-plan `run` while it runs.
//! - `shards/K-of-N/` — everything shard K of N writes: its `parts/`, its compacted
//!   `metrics.parquet` (the shard's runs, in plan order) and its `.lock`. Shards never write the
//!   same file. `merge` (or a whole-plan `run`) folds them into `metrics.parquet` and removes
//!   them.
//! - `histories/run_id=<id>/data.parquet` — per-run time histories (disjoint between shards).
//! - `.lock` — held by a whole-plan `run` or `merge`.
//!
//! The rows of `DIR` are read in this order, a later row replacing an earlier one of the same
//! run: `metrics.parquet`, `parts/`, then each shard's `metrics.parquet` and `parts/`. A shard
//! sees only its own runs. Every file is written under a temporary name and renamed into place
//! (the one primitive that is atomic on NFS too); locks are plain files, not `flock`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use serde_json::{json, Value};

use super::plan::{Plan, PlanOptions};
use super::shard::{Shard, Split};
use super::spec::Study;
use super::table::{self, Row, Status, Units};
use crate::error::{Error, Result};
use crate::{store, ENGINE_VERSION};

/// Subdirectory of `DIR` holding the shards' files.
pub const SHARDS_DIR: &str = "shards";

/// A lock held by a process on another machine counts as live while its file was refreshed
/// within this time (the holder refreshes it every [`LOCK_REFRESH`]); generous, for NFS
/// attribute caches and clock skew between nodes.
pub const LOCK_LEASE: Duration = Duration::from_secs(120);

/// How often a running campaign refreshes its lock file.
pub const LOCK_REFRESH: Duration = Duration::from_secs(10);

pub(super) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The directory of shard `shard`'s files.
pub fn shard_dir(dir: &Path, shard: Shard) -> PathBuf {
    dir.join(SHARDS_DIR).join(shard.dir_name())
}

/// The lock file of a whole-plan process (`None`) or of a shard.
fn lock_path(dir: &Path, shard: Option<Shard>) -> PathBuf {
    match shard {
        None => dir.join(".lock"),
        Some(s) => shard_dir(dir, s).join(".lock"),
    }
}

/// A lock file: one writer per directory (whole plan) or per shard. It records the holder's
/// pid, host and a token unique to the acquisition; a holder on this host is alive while its
/// pid is, one on another host while it refreshes the file within [`LOCK_LEASE`], and one in
/// this very process while the lock with that token is held (see [`HELD`]), so two campaigns
/// started from threads of one process (the library, the Python front) exclude each other as
/// two processes do. Also the lock of a dataset directory ([`crate::dataset`]).
///
/// Taken atomically, also on NFS: the holder's record is written to a file of a unique name,
/// hard-linked to the lock's name (which fails when the lock exists), and the link count of the
/// unique file decides (2 = this process won, whatever the reply to the link said). The lock's
/// name is never opened or written through, so a symbolic link planted there cannot redirect a
/// write; it is refused. The holder keeps its file open and refreshes the lease through that
/// handle.
pub struct Lock {
    path: PathBuf,
    file: std::fs::File,
    refreshed: std::time::Instant,
    token: String,
}

/// The tokens of the locks this process holds. A lock file naming this process's pid is live
/// only while its token is here: the pid alone cannot tell another thread's lock (live) from
/// one an earlier process of the same pid left behind (stale; pids are reused, in containers
/// soon), so the token decides.
static HELD: std::sync::Mutex<std::collections::BTreeSet<String>> =
    std::sync::Mutex::new(std::collections::BTreeSet::new());

/// Whether this process holds the lock of token `token`.
fn held_here(token: &str) -> bool {
    HELD.lock()
        .unwrap_or_else(|e| e.into_inner())
        .contains(token)
}

/// Marks `token` held (`true`) or released by this process.
fn set_held(token: &str, held: bool) {
    let mut set = HELD.lock().unwrap_or_else(|e| e.into_inner());
    if held {
        set.insert(token.to_string());
    } else {
        set.remove(token);
    }
}

/// Who holds a lock, if a live process does: `pid <pid> on <host>`. A holder on another host
/// is live while the lock's modification time is less than [`LOCK_LEASE`] old; a time up to
/// [`LOCK_LEASE`] in the future (the holder's clock ahead of ours) counts as fresh, a time
/// further ahead as stale, so that a skewed clock cannot block the directory forever. A holder
/// of this process's pid is live only while this process holds the lock's token (another
/// thread's campaign); without it the file is an earlier process's, stale.
pub fn lock_holder(path: &Path) -> Option<String> {
    let meta = std::fs::symlink_metadata(path).ok()?;
    if !meta.is_file() {
        return None;
    }
    let text = std::fs::read_to_string(path).ok()?;
    let mut words = text.split_whitespace();
    let pid = words.next().unwrap_or_default().to_string();
    let host = words.next().map(str::to_string);
    let token = words.next();
    let here = store::host_name();
    let mine = pid == std::process::id().to_string();
    let alive = match &host {
        Some(h) if *h != here => meta.modified().ok().is_some_and(lease_fresh),
        _ if mine => token.is_some_and(held_here),
        _ => process_alive(&pid),
    };
    let which = if mine {
        ", a campaign in another thread of this process"
    } else {
        ""
    };
    alive.then(|| format!("pid {pid} on {}{which}", host.unwrap_or(here)))
}

/// Whether a lease last refreshed at `refreshed` (by the holder's clock) is still live.
fn lease_fresh(refreshed: SystemTime) -> bool {
    match SystemTime::now().duration_since(refreshed) {
        Ok(age) => age < LOCK_LEASE,
        Err(ahead) => ahead.duration() <= LOCK_LEASE,
    }
}

impl Lock {
    /// Takes `DIR/.lock` of a directory written by one process at a time (a whole-plan run, a
    /// merge, a dataset); released when dropped.
    pub fn take_dir(dir: &Path) -> Result<Lock> {
        Lock::take(lock_path(dir, None))
    }

    fn take(path: PathBuf) -> Result<Lock> {
        use std::io::Write;
        use std::os::unix::fs::MetadataExt;
        static NONCE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let held = |holder: &str, path: PathBuf| Error::Store {
            reason: format!(
                "another slabtrack process ({holder}) is writing here; wait for it, or delete \
                 this lock file if that process is gone (a lock from another machine also \
                 expires {} s after its last refresh)",
                LOCK_LEASE.as_secs()
            ),
            path,
        };
        // Unique to this acquisition: the clock (so that a later process reusing the pid
        // does not repeat it) and a counter (so that threads of one process never share it).
        let clock = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        for _ in 0..8 {
            let n = NONCE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let token = format!("{clock:x}-{n}");
            let record = format!("{} {} {token}\n", std::process::id(), store::host_name());
            let unique = path.with_file_name(format!(
                ".lock-{}-{}-{n}",
                store::host_name(),
                std::process::id()
            ));
            let mut file = std::fs::File::options()
                .read(true)
                .write(true)
                .create_new(true)
                .open(&unique)
                .map_err(io_err(&unique))?;
            let written = file
                .write_all(record.as_bytes())
                .and_then(|()| file.sync_all());
            if let Err(source) = written {
                let _ = std::fs::remove_file(&unique);
                return Err(Error::Io {
                    path: unique,
                    source,
                });
            }
            // Held before the record can be seen, so that a thread reading it finds it live.
            set_held(&token, true);
            let linked = std::fs::hard_link(&unique, &path);
            let mut won = file.metadata().is_ok_and(|m| m.nlink() == 2);
            if !won {
                if let Err(e) = &linked {
                    // A file system without hard links: an exclusive create instead.
                    if e.kind() != std::io::ErrorKind::AlreadyExists
                        && std::fs::symlink_metadata(&path).is_err()
                    {
                        if let Ok(mut own) = std::fs::File::options()
                            .write(true)
                            .create_new(true)
                            .open(&path)
                        {
                            let _ = own.write_all(record.as_bytes());
                            let _ = std::fs::remove_file(&unique);
                            return Ok(Lock {
                                path,
                                file: own,
                                refreshed: std::time::Instant::now(),
                                token,
                            });
                        }
                    }
                }
            }
            let _ = std::fs::remove_file(&unique);
            if won {
                won = std::fs::symlink_metadata(&path)
                    .is_ok_and(|m| file.metadata().is_ok_and(|f| f.ino() == m.ino()));
            }
            if won {
                let _ = store::sync_dir(path.parent().unwrap_or(Path::new(".")));
                return Ok(Lock {
                    path,
                    file,
                    refreshed: std::time::Instant::now(),
                    token,
                });
            }
            set_held(&token, false);
            match std::fs::symlink_metadata(&path) {
                Err(_) => continue, // released in the meantime: try again
                Ok(m) if !m.is_file() => {
                    return Err(Error::Store {
                        path,
                        reason: "is not a regular file (a symbolic link or a folder); slabtrack \
                                 never writes through it: remove it and start again"
                            .into(),
                    })
                }
                Ok(_) => {}
            }
            if let Some(holder) = lock_holder(&path) {
                return Err(held(&holder, path));
            }
            // A stale lock: move it aside under a unique name (one process succeeds), check
            // that what was moved is still stale, and try again.
            let aside = path.with_file_name(format!(
                ".lock-stale-{}-{}-{n}",
                store::host_name(),
                std::process::id()
            ));
            if std::fs::rename(&path, &aside).is_ok() {
                if let Some(holder) = lock_holder(&aside) {
                    // Another process took the lock between our look and the move: give it
                    // back.
                    let _ = std::fs::hard_link(&aside, &path);
                    let _ = std::fs::remove_file(&aside);
                    return Err(held(&holder, path));
                }
                let _ = std::fs::remove_file(&aside);
            }
        }
        Err(Error::Store {
            reason: "the lock changed hands repeatedly while slabtrack tried to take it; \
                     another process is starting here: wait for it and try again"
                .into(),
            path,
        })
    }

    /// Refreshes the lock's modification time if [`LOCK_REFRESH`] has passed (through the
    /// holder's open file, never through the lock's name).
    pub(crate) fn refresh(&mut self) {
        if self.refreshed.elapsed() >= LOCK_REFRESH {
            let _ = self.file.set_modified(SystemTime::now());
            self.refreshed = std::time::Instant::now();
        }
    }
}

impl Drop for Lock {
    /// Removes the lock if its name still refers to this holder's file.
    fn drop(&mut self) {
        use std::os::unix::fs::MetadataExt;
        let mine = self.file.metadata().map(|m| m.ino()).ok();
        let there = std::fs::symlink_metadata(&self.path).map(|m| m.ino()).ok();
        if mine.is_some() && mine == there {
            let _ = std::fs::remove_file(&self.path);
        }
        set_held(&self.token, false);
    }
}

fn process_alive(pid: &str) -> bool {
    if cfg!(target_os = "linux") {
        !pid.is_empty() && Path::new("/proc").join(pid).exists()
    } else {
        true
    }
}

/// The shard directories in `DIR/shards`, sorted.
pub fn shard_dirs(dir: &Path) -> Result<Vec<(Shard, PathBuf)>> {
    let root = dir.join(SHARDS_DIR);
    let mut out = Vec::new();
    if root.is_dir() {
        for entry in std::fs::read_dir(&root).map_err(io_err(&root))? {
            let path = entry.map_err(io_err(&root))?.path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            if let Some(s) = Shard::from_dir_name(&name).filter(|_| path.is_dir()) {
                out.push((s, path));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The number of shards of the split whose files are in `DIR/shards`, if any; refuses a
/// directory holding files of two different splits.
pub fn split_count(dir: &Path) -> Result<Option<usize>> {
    let mut counts: Vec<usize> = shard_dirs(dir)?.iter().map(|(s, _)| s.count).collect();
    counts.dedup();
    match counts[..] {
        [] => Ok(None),
        [n] => Ok(Some(n)),
        _ => Err(Error::Store {
            path: dir.join(SHARDS_DIR),
            reason: format!(
                "holds shards of splits into {} shards; one directory takes one split: keep \
                 the split you mean to finish and move the other `*-of-N` directories away",
                counts
                    .iter()
                    .map(|n| n.to_string())
                    .collect::<Vec<_>>()
                    .join(" and ")
            ),
        }),
    }
}

/// The study record written to `DIR/study.json`.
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

fn read_manifest(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    serde_json::from_str(&text).map_err(|e| Error::Store {
        path: path.to_path_buf(),
        reason: format!("not a slabtrack study record ({e}); use another --out directory"),
    })
}

/// Writes `DIR/study.json`, or checks that the one there describes the same plan.
pub(super) fn check_manifest(plan: &Plan, dir: &Path) -> Result<()> {
    let path = dir.join("study.json");
    let mine = manifest(plan);
    if store::write_json_once(&path, &mine)? {
        return Ok(());
    }
    let theirs = read_manifest(&path)?;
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

/// The plan of the campaign in `DIR`, planned again from `DIR/study.json` (the study as read and,
/// for `run --points`, the points file it names) and checked against the recorded digest.
pub fn read_plan(dir: &Path) -> Result<Plan> {
    let path = dir.join("study.json");
    let m = read_manifest(&path).map_err(|e| match e {
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => Error::Store {
            path: path.clone(),
            reason: "not found: no campaign was started in this directory (`slabtrack run` \
                         or `slabtrack slurm` writes it)"
                .into(),
        },
        other => other,
    })?;
    let broken = |what: &str| Error::Store {
        path: path.clone(),
        reason: format!("{what}; this is not a study record written by slabtrack"),
    };
    let study: Study =
        serde_json::from_value(m["study"].clone()).map_err(|e| broken(&format!("`study`: {e}")))?;
    let file = m["study_file"]
        .as_str()
        .ok_or_else(|| broken("no `study_file`"))?;
    let opts = PlanOptions { allow_large: true };
    let plan = match m["points_file"].as_str() {
        None => Plan::new(study, file, opts)?,
        Some(points) => Plan::with_points_file(study, file, Path::new(points), opts)?,
    };
    if m["plan_digest"] != json!(plan.digest()) {
        return Err(Error::Store {
            path,
            reason: format!(
                "the study recorded here no longer plans the same runs with this engine \
                 ({ENGINE_VERSION}; the record says {}): use the slabtrack build that ran the \
                 campaign",
                m["engine_version"]
            ),
        });
    }
    Ok(plan)
}

/// Takes the lock of a whole-plan process (`shard` = `None`) or of one shard, after checking
/// that `DIR` belongs to the plan and that nothing conflicting runs: a shard refuses a split
/// into another number of shards and a running whole-plan process; a whole-plan process refuses
/// running shards.
pub(super) fn claim(plan: &Plan, dir: &Path, shard: Option<Shard>) -> Result<Lock> {
    if let Some(s) = shard {
        Split::new(plan, s.count)?;
    }
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    match shard {
        None => {
            let lock = Lock::take(lock_path(dir, None))?;
            check_manifest(plan, dir)?;
            for (s, _) in shard_dirs(dir)? {
                let path = lock_path(dir, Some(s));
                if let Some(holder) = lock_holder(&path) {
                    return Err(Error::Store {
                        path,
                        reason: format!(
                            "shard {s} is running ({holder}); wait until every shard has \
                             finished (`slabtrack status {}`)",
                            super::slurm::shell_word(&dir.display().to_string())
                        ),
                    });
                }
            }
            Ok(lock)
        }
        Some(s) => {
            check_manifest(plan, dir)?;
            prepare_split(dir, s.count)?;
            let own = shard_dir(dir, s);
            std::fs::create_dir_all(&own).map_err(io_err(&own))?;
            let lock = Lock::take(lock_path(dir, Some(s)))?;
            let whole = lock_path(dir, None);
            if let Some(holder) = lock_holder(&whole) {
                return Err(Error::Store {
                    path: whole,
                    reason: format!(
                        "a whole-study run or merge is writing this directory ({holder}); wait \
                         for it before running shards"
                    ),
                });
            }
            Ok(lock)
        }
    }
}

/// Checks that `DIR` holds no shards of a split into another number of shards than `count`.
pub(super) fn prepare_split(dir: &Path, count: usize) -> Result<()> {
    match split_count(dir)? {
        Some(n) if n != count => Err(Error::Store {
            path: dir.join(SHARDS_DIR),
            reason: format!(
                "holds shards of a split into {n}; this is a split into {count}. Finish that \
                 split (shards K/{n}) and `slabtrack merge {}` first, or use another --out \
                 directory",
                super::slurm::shell_word(&dir.display().to_string())
            ),
        }),
        _ => Ok(()),
    }
}

fn part_seq(name: &str) -> Option<u64> {
    name.strip_prefix("part-")?
        .strip_suffix(".parquet")?
        .split('-')
        .next()?
        .parse()
        .ok()
}

/// The finished parts in `parts_dir`, by sequence number (temporary files skipped).
fn parts_in(parts_dir: &Path) -> Result<Vec<(u64, PathBuf)>> {
    let mut parts = Vec::new();
    if parts_dir.is_dir() {
        for entry in std::fs::read_dir(parts_dir).map_err(io_err(parts_dir))? {
            let path = entry.map_err(io_err(parts_dir))?.path();
            let name = path.file_name().unwrap_or_default().to_string_lossy();
            if let Some(seq) = part_seq(&name).filter(|_| !name.contains(".tmp-")) {
                parts.push((seq, path));
            }
        }
    }
    parts.sort();
    Ok(parts)
}

/// The compacted file of a `run` campaign (and of each shard's directory).
pub const METRICS_FILE: &str = "metrics.parquet";

/// The rows known to be finished for one scope (the whole plan, or one shard), and where they
/// came from. Also the ledger of a dataset directory ([`Store::open_ledger`]).
pub(crate) struct Store<'a> {
    plan: &'a Plan,
    dir: PathBuf,
    /// The name of the compacted file in `DIR` (and in each shard directory):
    /// [`METRICS_FILE`], or a dataset's `runs.parquet`.
    compacted: &'static str,
    /// The shard this store writes for, and the split it belongs to; `None` = the whole plan.
    shard: Option<(Shard, Split)>,
    /// Where this scope writes: `DIR` or `DIR/shards/K-of-N`.
    own: PathBuf,
    /// Finished rows by plan index.
    pub rows: BTreeMap<u64, Row>,
    units: Units,
    /// This scope's parts (removed by [`Store::compact`]).
    pub parts: Vec<PathBuf>,
    /// Files read that this scope does not own and does not remove (a shard reading the parts
    /// of an interrupted whole-plan run).
    foreign_parts: usize,
    /// Shard directories read by a whole-plan store (removed by [`Store::compact`]).
    shard_dirs: Vec<PathBuf>,
    /// Files read from those directories (0: they are empty, nothing to merge).
    shard_files: usize,
    /// The split of the shards read by a whole-plan store.
    pub split: Option<Split>,
    next_seq: u64,
}

impl<'a> Store<'a> {
    /// Reads every finished row of the scope (see the module doc for the order).
    pub(super) fn open(plan: &'a Plan, dir: &Path, shard: Option<Shard>) -> Result<Store<'a>> {
        Store::open_in(plan, dir, shard, METRICS_FILE)
    }

    /// Reads the rows of a directory written by one process that compacts them into
    /// `DIR/<compacted>` (a dataset's `runs.parquet`), with the same parts, resume and
    /// compaction as a whole-plan `run`.
    pub(crate) fn open_ledger(
        plan: &'a Plan,
        dir: &Path,
        compacted: &'static str,
    ) -> Result<Store<'a>> {
        Store::open_in(plan, dir, None, compacted)
    }

    fn open_in(
        plan: &'a Plan,
        dir: &Path,
        shard: Option<Shard>,
        compacted: &'static str,
    ) -> Result<Store<'a>> {
        let own = shard.map_or_else(|| dir.to_path_buf(), |s| shard_dir(dir, s));
        let mut store = Store {
            plan,
            dir: dir.to_path_buf(),
            compacted,
            shard: shard
                .map(|s| Split::new(plan, s.count).map(|split| (s, split)))
                .transpose()?,
            own,
            rows: BTreeMap::new(),
            units: Units::new(),
            parts: Vec::new(),
            foreign_parts: 0,
            shard_dirs: Vec::new(),
            shard_files: 0,
            split: None,
            next_seq: 0,
        };
        let merged = dir.join(compacted);
        if merged.exists() {
            store.absorb(&merged, None)?;
        }
        for (seq, path) in parts_in(&dir.join("parts"))? {
            store.absorb(&path, None)?;
            if shard.is_none() {
                store.next_seq = store.next_seq.max(seq + 1);
                store.parts.push(path);
            } else {
                store.foreign_parts += 1;
            }
        }
        match shard {
            None => {
                if let Some(count) = split_count(dir)? {
                    let split = Split::new(plan, count)?;
                    for (s, path) in shard_dirs(dir)? {
                        store.absorb_shard(&path, s, &split)?;
                        store.shard_dirs.push(path);
                    }
                    store.split = Some(split);
                }
            }
            Some(s) => {
                let split = store.shard.as_ref().map(|(_, split)| split.clone());
                let own = store.own.clone();
                if let Some(split) = split {
                    store.absorb_shard(&own, s, &split)?;
                }
            }
        }
        Ok(store)
    }

    /// Reads a shard directory's compacted file and parts; a row of another shard there means
    /// the directory mixes splits, and is refused.
    fn absorb_shard(&mut self, path: &Path, s: Shard, split: &Split) -> Result<()> {
        let compacted = path.join(self.compacted);
        if compacted.exists() {
            self.absorb(&compacted, Some((s, split)))?;
            self.shard_files += 1;
        }
        for (seq, part) in parts_in(&path.join("parts"))? {
            self.absorb(&part, Some((s, split)))?;
            self.shard_files += 1;
            if self.shard.is_some() {
                self.next_seq = self.next_seq.max(seq + 1);
                self.parts.push(part);
            }
        }
        Ok(())
    }

    /// This scope's compacted file: `DIR/metrics.parquet` or `DIR/shards/K-of-N/metrics.parquet`
    /// (a dataset's `DIR/runs.parquet`).
    pub(crate) fn compacted_path(&self) -> PathBuf {
        self.own.join(self.compacted)
    }

    /// Whether the scope's rows all sit in compacted files already (nothing to compact).
    pub(crate) fn is_compacted(&self) -> bool {
        self.parts.is_empty()
            && self.foreign_parts == 0
            && (self.shard.is_some() || self.shard_files == 0)
            && (self.compacted_path().exists() || self.dir.join(self.compacted).exists())
    }

    /// Whether the run at `plan_index` belongs to this scope.
    pub(super) fn owns(&self, plan_index: u64) -> bool {
        self.shard
            .as_ref()
            .is_none_or(|(s, split)| split.shard_of(plan_index) == s.index)
    }

    /// Reads the rows of one file; `from_shard` = the shard whose own file this is (its rows
    /// must all belong to it). Rows of runs outside this scope are skipped.
    fn absorb(&mut self, path: &Path, from_shard: Option<(Shard, &Split)>) -> Result<()> {
        let (rows, units) = table::read_rows(self.plan, path)?;
        self.units.extend(units);
        for row in rows {
            if let Some((s, split)) = from_shard {
                let theirs = split.shard_of(row.plan_index);
                if theirs != s.index {
                    return Err(Error::Store {
                        path: path.to_path_buf(),
                        reason: format!(
                            "holds run {} (plan index {}) of shard {theirs}/{}, not of shard {s}: \
                             files of another split were copied here; move this file away and \
                             rerun shard {s}",
                            row.run_id, row.plan_index, s.count
                        ),
                    });
                }
            }
            if self.owns(row.plan_index) {
                self.rows.insert(row.plan_index, row);
            }
        }
        Ok(())
    }

    /// The failed rows of the scope, in plan order: (plan index, run id, reason).
    pub(crate) fn failures(&self) -> Vec<(u64, String, String)> {
        self.rows
            .values()
            .filter(|r| r.status == Status::Failed)
            .map(|r| {
                let reason = r.reason.clone().unwrap_or_default();
                (r.plan_index, r.run_id.clone(), reason)
            })
            .collect()
    }

    /// Removes temporary files a killed process left in this scope's parts and beside its
    /// compacted file (a compaction cut short by a full disk); call with the scope's lock held:
    /// they are never counted, they are garbage.
    pub(crate) fn remove_temporaries(&self) {
        store::remove_temporaries(&self.own.join("parts"), false);
        if let Ok(entries) = std::fs::read_dir(&self.own) {
            let prefix = format!("{}.tmp-", self.compacted);
            for entry in entries.flatten() {
                let name = entry.file_name();
                if name.to_string_lossy().starts_with(&prefix) && store::is_temporary(&name) {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
    }

    /// Writes finished rows to a new part of this scope.
    pub(crate) fn flush(&mut self, buffer: &mut Vec<(Row, Units)>) -> Result<()> {
        if buffer.is_empty() {
            return Ok(());
        }
        let parts_dir = self.own.join("parts");
        std::fs::create_dir_all(&parts_dir).map_err(io_err(&parts_dir))?;
        buffer.sort_by_key(|(row, _)| row.plan_index);
        for (_, units) in buffer.iter() {
            self.units
                .extend(units.iter().map(|(k, v)| (k.clone(), v.clone())));
        }
        let path = parts_dir.join(format!(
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

    /// Writes every row of the scope to its compacted file atomically, then removes what it
    /// replaces: the scope's parts and, for the whole plan, the shard directories read.
    pub(crate) fn compact(&mut self) -> Result<()> {
        let path = self.compacted_path();
        let rows: Vec<&Row> = self.rows.values().collect();
        let batch = table::to_batch(self.plan, &rows, &self.units, &path)?;
        store::write_parquet_atomic(&path, batch.schema(), &[batch])?;
        for part in self.parts.drain(..) {
            std::fs::remove_file(&part).map_err(io_err(&part))?;
        }
        let _ = std::fs::remove_dir(self.own.join("parts"));
        for dir in self.shard_dirs.drain(..) {
            std::fs::remove_dir_all(&dir).map_err(io_err(&dir))?;
        }
        let _ = std::fs::remove_dir(self.dir.join(SHARDS_DIR));
        Ok(())
    }
}
