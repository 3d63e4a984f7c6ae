//! `status` and `merge` of a campaign directory: how many planned runs have a row (ok or failed)
//! and how many are missing, per shard and in total; and the merge of every shard's rows into
//! `DIR/metrics.parquet`, the same file a single-machine `run` writes.
//!
//! Both plan the study again from `DIR/study.json` (checked against its digest), so they know
//! every planned run and the shard it belongs to without any list of ids being stored.

use std::fmt;
use std::path::{Path, PathBuf};

use super::plan::Plan;
use super::results::{self, claim, lock_holder, read_plan, Store};
use super::shard::Shard;
use super::slurm::shell_word;
use super::table::Status;
use crate::error::{Error, Result};

/// Progress of one shard.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShardStatus {
    /// The shard.
    pub shard: Shard,
    /// Planned runs of the shard.
    pub planned: usize,
    /// Runs with an ok row.
    pub ok: usize,
    /// Runs with a failed row.
    pub failed: usize,
    /// The process writing the shard now, if one is (`pid … on host`).
    pub running: Option<String>,
}

impl ShardStatus {
    /// Planned runs without a row.
    pub fn missing(&self) -> usize {
        self.planned - self.ok - self.failed
    }
}

/// Progress of the campaign in a results directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CampaignStatus {
    /// The results directory.
    pub dir: PathBuf,
    /// Study name.
    pub name: String,
    /// The study file, as recorded in `DIR/study.json`.
    pub study_file: String,
    /// The points file of `run --points`, if any.
    pub points_file: Option<String>,
    /// Planned runs.
    pub total: usize,
    /// Runs with an ok row.
    pub ok: usize,
    /// Runs with a failed row.
    pub failed: usize,
    /// Every shard of the split found in `DIR/shards` (empty when the campaign is not sharded,
    /// or its shards were merged).
    pub shards: Vec<ShardStatus>,
    /// A whole-plan `run` or `merge` writing the directory now, if one is.
    pub running: Option<String>,
    /// Every row is in `DIR/metrics.parquet` (no parts or shard files left to merge).
    pub compacted: bool,
    /// The one `DIR/slurm/*.sbatch` script, if there is exactly one.
    pub script: Option<PathBuf>,
}

impl CampaignStatus {
    /// Planned runs without a row.
    pub fn missing(&self) -> usize {
        self.total - self.ok - self.failed
    }

    /// Shards with missing runs: the ones to run (again).
    pub fn to_rerun(&self) -> Vec<Shard> {
        self.shards
            .iter()
            .filter(|s| s.missing() > 0)
            .map(|s| s.shard)
            .collect()
    }

    fn run_command(&self, shard: Option<Shard>, extra: &str) -> String {
        let mut cmd = format!(
            "slabtrack run {} --out {}",
            shell_word(&self.study_file),
            shell_word(&self.dir.display().to_string())
        );
        if let Some(p) = &self.points_file {
            cmd += &format!(" --points {}", shell_word(p));
        }
        if let Some(s) = shard {
            cmd += &format!(" --shard {s}");
        }
        cmd + extra
    }

    /// What to do next, with the exact commands.
    pub fn advice(&self) -> String {
        let mut out = String::new();
        let rerun = self.to_rerun();
        let failed: Vec<Shard> = self
            .shards
            .iter()
            .filter(|s| s.failed > 0)
            .map(|s| s.shard)
            .collect();
        let commands = |out: &mut String, shards: &[Shard], extra: &str| {
            if let Some(script) = &self.script {
                *out += &format!(
                    "  sbatch --array={} {}{extra}\n",
                    array_list(shards),
                    shell_word(&script.display().to_string())
                );
                *out += "  or on any machine sharing the directory:\n";
            }
            for s in shards.iter().take(5) {
                *out += &format!("  {}\n", self.run_command(Some(*s), extra));
            }
            if shards.len() > 5 {
                *out += &format!(
                    "  … and the same for the other {} shards\n",
                    shards.len() - 5
                );
            }
        };
        if self.missing() > 0 {
            if self.shards.is_empty() {
                out += "runs missing; resume the campaign (finished runs are skipped):\n";
                out += &format!("  {}\n", self.run_command(None, ""));
            } else {
                let running = self.shards.iter().filter(|s| s.running.is_some()).count();
                if running > 0 {
                    out += &format!("{running} shard(s) are running now; when they end, ");
                }
                out += &format!(
                    "run the shard(s) with missing runs ({}); each resumes where it stopped:\n",
                    array_list(&rerun)
                );
                commands(&mut out, &rerun, "");
            }
        } else if !self.compacted {
            out += &format!(
                "every run has a row; merge them into {}:\n  slabtrack merge {}\n",
                self.dir.join("metrics.parquet").display(),
                shell_word(&self.dir.display().to_string())
            );
        }
        if self.failed > 0 {
            out += &format!(
                "{} run(s) failed (see the `reason` column); to try them again:\n",
                self.failed
            );
            if failed.is_empty() {
                out += &format!("  {}\n", self.run_command(None, " --retry-failed"));
            } else {
                commands(&mut out, &failed, " --retry-failed");
            }
        }
        out
    }
}

/// `0-3,7,9-10`: shard indices as a Slurm `--array` list.
pub fn array_list(shards: &[Shard]) -> String {
    let mut ids: Vec<usize> = shards.iter().map(|s| s.index).collect();
    ids.sort_unstable();
    ids.dedup();
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        out.push(if j > i {
            format!("{}-{}", ids[i], ids[j])
        } else {
            ids[i].to_string()
        });
        i = j + 1;
    }
    out.join(",")
}

impl fmt::Display for CampaignStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{}: study '{}' ({}): {} runs: {} done ({} ok, {} failed), {} missing{}",
            self.dir.display(),
            self.name,
            self.study_file,
            self.total,
            self.ok + self.failed,
            self.ok,
            self.failed,
            self.missing(),
            if self.compacted && self.missing() == 0 {
                "; merged into metrics.parquet"
            } else {
                ""
            }
        )?;
        if let Some(holder) = &self.running {
            writeln!(f, "  a whole-study run or merge is writing it ({holder})")?;
        }
        let width = self
            .shards
            .iter()
            .map(|s| s.shard.to_string().len() + 7)
            .max()
            .unwrap_or(0);
        for s in &self.shards {
            let state = match (&s.running, s.missing()) {
                (Some(h), _) => format!("running ({h})"),
                (None, 0) => "complete".to_string(),
                (None, _) => "incomplete".to_string(),
            };
            writeln!(
                f,
                "  {:<width$} {:>6} runs {:>6} ok {:>6} failed {:>6} missing  {state}",
                format!("shard {}:", s.shard),
                s.planned,
                s.ok,
                s.failed,
                s.missing()
            )?;
        }
        write!(f, "{}", self.advice())
    }
}

/// Counts the rows of `store` against the plan, per shard of the split found.
fn summarize(plan: &Plan, dir: &Path, store: &Store) -> Result<CampaignStatus> {
    let mut shards: Vec<ShardStatus> = Vec::new();
    if let Some(split) = &store.split {
        shards = split
            .shards()
            .map(|shard| ShardStatus {
                shard,
                planned: 0,
                ok: 0,
                failed: 0,
                running: lock_holder(&results::shard_dir(dir, shard).join(".lock")),
            })
            .collect();
        for run in &plan.runs {
            let s = &mut shards[split.shard_of(run.index)];
            s.planned += 1;
            match store.rows.get(&run.index).map(|r| r.status) {
                Some(Status::Ok) => s.ok += 1,
                Some(Status::Failed) => s.failed += 1,
                None => {}
            }
        }
    }
    let failed = store
        .rows
        .values()
        .filter(|r| r.status == Status::Failed)
        .count();
    let scripts: Vec<PathBuf> = std::fs::read_dir(dir.join("slurm"))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|e| e == "sbatch"))
                .collect()
        })
        .unwrap_or_default();
    Ok(CampaignStatus {
        dir: dir.to_path_buf(),
        name: plan.study.name.clone(),
        study_file: plan.file.clone(),
        points_file: plan.points_file.clone(),
        total: plan.runs.len(),
        ok: store.rows.len() - failed,
        failed,
        shards,
        running: lock_holder(&dir.join(".lock")),
        compacted: store.is_compacted(),
        script: (scripts.len() == 1).then(|| scripts[0].clone()),
    })
}

/// The progress of the campaign in `dir`; reads only, so it may run while shards write (a file
/// that a shard's compaction removes while it is read is read again from its replacement).
pub fn status(dir: &Path) -> Result<CampaignStatus> {
    let plan = read_plan(dir)?;
    let mut attempt = 0;
    loop {
        match Store::open(&plan, dir, None) {
            Ok(store) => return summarize(&plan, dir, &store),
            Err(Error::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound && attempt < 5 =>
            {
                attempt += 1;
            }
            Err(e) => return Err(e),
        }
    }
}

/// What a merge did.
#[derive(Debug, Clone, PartialEq)]
pub struct Merged {
    /// `DIR/metrics.parquet`.
    pub path: PathBuf,
    /// Rows written: every planned run once.
    pub total: usize,
    /// Ok rows.
    pub ok: usize,
    /// Failed rows.
    pub failed: usize,
    /// Number of shards of the split merged (0: the rows were not sharded).
    pub shards: usize,
    /// True when everything was merged already and no file was touched.
    pub unchanged: bool,
}

impl fmt::Display for Merged {
    /// What `merge` prints: the table written (or found merged already) and its counts.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.unchanged {
            return writeln!(
                f,
                "{}: already merged, every planned run once ({} ok, {} failed); unchanged",
                self.path.display(),
                self.ok,
                self.failed
            );
        }
        let from = match self.shards {
            0 => String::new(),
            n => format!(" from {n} shards"),
        };
        writeln!(
            f,
            "wrote {}: every planned run once, {} rows{from} ({} ok, {} failed)",
            self.path.display(),
            self.total,
            self.ok,
            self.failed
        )
    }
}

/// Merges every row in `dir` — shards, parts, an earlier `metrics.parquet` — into
/// `dir/metrics.parquet`, in plan order, exactly as a single-machine `run` writes it, then removes
/// the shard files. Refuses (with [`Error::Incomplete`], naming the shards to run) unless every
/// planned run has a row, and while any shard is running.
pub fn merge(dir: &Path) -> Result<Merged> {
    let plan = read_plan(dir)?;
    let _lock = claim(&plan, dir, None)?;
    let mut store = Store::open(&plan, dir, None)?;
    let st = summarize(&plan, dir, &store)?;
    if st.missing() > 0 {
        return Err(Error::Incomplete {
            path: dir.to_path_buf(),
            missing: st.missing(),
            advice: st
                .to_string()
                .lines()
                .skip(1)
                .collect::<Vec<_>>()
                .join("\n"),
        });
    }
    // Rows are keyed by plan index and every key is a planned index, so a complete store holds
    // each planned run exactly once; check it rather than trust it.
    for (i, (&index, row)) in store.rows.iter().enumerate() {
        if index != i as u64 || row.run_id != plan.runs[i].run_id {
            return Err(Error::Store {
                path: dir.to_path_buf(),
                reason: format!(
                    "internal error (please report): row {i} is run {} at plan index {index}",
                    row.run_id
                ),
            });
        }
    }
    let unchanged = store.is_compacted();
    if !unchanged {
        store.compact()?;
    }
    Ok(Merged {
        path: dir.join("metrics.parquet"),
        total: st.total,
        ok: st.ok,
        failed: st.failed,
        shards: st.shards.len(),
        unchanged,
    })
}
