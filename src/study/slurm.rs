//! `sbatch` array scripts: one array task per shard, each running `slabtrack run … --shard
//! $SLURM_ARRAY_TASK_ID/N` into the shared results directory.
//!
//! The task id is the shard index (the array is `0-(N-1)`), passed explicitly rather than
//! derived from the array's bounds, so resubmitting some tasks (`sbatch --array=1,4 FILE`) reruns
//! exactly those shards. Arguments after the script name go to `slabtrack run`
//! (`sbatch --array=2 FILE --retry-failed`).

use std::path::{Path, PathBuf};

use super::plan::Plan;
use super::results::{self, check_manifest, io_err, prepare_split};
use super::shard::Split;
use crate::error::{Error, Result};
use crate::{store, ENGINE_VERSION};

/// What the script asks of Slurm, and how each task runs.
#[derive(Debug, Clone, PartialEq)]
pub struct SbatchOptions {
    /// Number of shards: array tasks `0-(N-1)`.
    pub shards: usize,
    /// `--cpus-per-task`; each task runs `-j $SLURM_CPUS_PER_TASK` worker threads.
    pub cpus_per_task: usize,
    /// `--time` of each task (`minutes`, `HH:MM:SS`, `D-HH:MM:SS`, …).
    pub time: String,
    /// `--mem` of each task (`500M`, `2G`, …).
    pub mem: String,
    /// `--partition`, if any.
    pub partition: Option<String>,
    /// `--account`, if any.
    pub account: Option<String>,
    /// The slabtrack binary the tasks run (absolute; the current one).
    pub program: PathBuf,
    /// The study file (absolute).
    pub study: PathBuf,
    /// `run --points` file (absolute), if any.
    pub points: Option<PathBuf>,
    /// `run --histories`.
    pub histories: bool,
    /// `run --allow-large`.
    pub allow_large: bool,
    /// Where to write the script (default `DIR/slurm/<study>.sbatch`).
    pub script: Option<PathBuf>,
}

/// A written script.
#[derive(Debug, Clone, PartialEq)]
pub struct Sbatch {
    /// The script.
    pub path: PathBuf,
    /// The results directory (absolute).
    pub dir: PathBuf,
    /// Planned runs.
    pub runs: usize,
    /// Runs in the smallest and the largest shard.
    pub shard_sizes: (usize, usize),
}

impl Sbatch {
    /// What `slurm` reports first: the script written for `study` (as the user named it) and
    /// how its runs are split over the array tasks of `o`.
    pub fn written(&self, study: &Path, o: &SbatchOptions) -> String {
        format!(
            "{}: wrote {}: {} runs in {} array tasks of {} runs ({} CPU(s), {} and {} each)",
            study.display(),
            self.path.display(),
            self.runs,
            o.shards,
            match self.shard_sizes {
                (a, b) if a == b => a.to_string(),
                (a, b) => format!("{a} to {b}"),
            },
            o.cpus_per_task,
            o.time,
            o.mem
        )
    }

    /// The command that submits the script.
    pub fn submit_command(&self) -> String {
        format!("sbatch {}", shell_word(&self.path.display().to_string()))
    }

    /// What to do once it is submitted: follow the tasks, then merge their shards.
    pub fn next_steps(&self) -> String {
        let dir = self.dir.display();
        let word = shell_word(&dir.to_string());
        format!(
            "then: `slabtrack status {word}` for progress (logs in {dir}/slurm/logs), \
             `slabtrack merge {word}` when complete"
        )
    }
}

fn refuse(option: &str, value: &str, reason: &str) -> Error {
    Error::invalid(option, value, reason)
}

/// Slurm time limits: `minutes`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM`, `D-HH:MM:SS`.
fn check_time(t: &str) -> Result<()> {
    let (days, rest) = t.split_once('-').unwrap_or(("0", t));
    let fields: Vec<&str> = rest.split(':').collect();
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    if digits(days) && fields.len() <= 3 && fields.iter().all(|f| digits(f)) {
        Ok(())
    } else {
        Err(refuse(
            "--time",
            t,
            "a Slurm time limit is minutes, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS, \
             e.g. 01:00:00",
        ))
    }
}

/// Slurm memory: a whole number with an optional unit K, M, G or T (default M).
fn check_mem(m: &str) -> Result<()> {
    let num = m.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    if !num.is_empty() && num.bytes().all(|b| b.is_ascii_digit()) && m.len() - num.len() <= 1 {
        Ok(())
    } else {
        Err(refuse(
            "--mem",
            m,
            "Slurm memory is a whole number with an optional unit K, M, G or T, e.g. 2G",
        ))
    }
}

fn check_name(option: &str, v: &str) -> Result<()> {
    let ok = !v.is_empty()
        && v.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.,".contains(c));
    if ok {
        Ok(())
    } else {
        Err(refuse(
            option,
            v,
            "use letters, digits and - _ . , only (a name as `sinfo` or `sacctmgr` shows it)",
        ))
    }
}

/// `'text'` for a POSIX shell.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `text` as one word a POSIX shell reads back unchanged: as it is when it holds only
/// characters no shell treats specially, else single-quoted. For the commands printed for the
/// user to paste.
pub fn shell_word(s: &str) -> String {
    let safe = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:=@%+,".contains(c));
    if safe {
        s.to_string()
    } else {
        sh_quote(s)
    }
}

/// Refuses text that goes into a script with a control character (a line break would start a
/// new command line, or end the `#SBATCH` block).
fn check_printable(what: &str, text: &str) -> Result<()> {
    match text.chars().find(|c| c.is_control()) {
        None => Ok(()),
        Some(c) => Err(refuse(
            what,
            &text.escape_debug().to_string(),
            &format!(
                "contains the control character {:?}; names and paths written into an sbatch \
                 script must not (rename it)",
                c
            ),
        )),
    }
}

fn plain(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The text of the array script for `plan` into the (absolute) results directory `dir`, to be
/// written to `script` (named in its comments). Every name and path in it is checked for
/// control characters and shell-quoted where it is substituted.
pub fn sbatch_script(plan: &Plan, dir: &Path, script: &Path, o: &SbatchOptions) -> Result<String> {
    check_time(&o.time)?;
    check_mem(&o.mem)?;
    if let Some(p) = &o.partition {
        check_name("--partition", p)?;
    }
    if let Some(a) = &o.account {
        check_name("--account", a)?;
    }
    if o.cpus_per_task == 0 {
        return Err(refuse("--cpus-per-task", "0", "give at least 1"));
    }
    let split = Split::new(plan, o.shards)?;
    let text = |p: &Path| p.display().to_string();
    check_printable("name", &plan.study.name)?;
    for (what, p) in [
        ("--out", dir),
        ("program", &o.program),
        ("study", &o.study),
        ("--script", script),
    ]
    .into_iter()
    .chain(o.points.as_deref().map(|p| ("--points", p)))
    {
        check_printable(what, &text(p))?;
    }
    let logs = dir.join("slurm").join("logs");
    if text(&logs).contains(|c: char| c.is_whitespace() || "'\"\\".contains(c)) {
        return Err(refuse(
            "--out",
            &text(dir),
            "sbatch cannot write its logs under a path with spaces or quotes; choose a \
             directory without them",
        ));
    }
    let n = o.shards;
    let (min, max) = shard_sizes(&split);
    let mut s = String::from("#!/bin/bash\n");
    let each = if min == max {
        format!("{min}")
    } else {
        format!("{min} to {max}")
    };
    s += &format!(
        "# Written by `slabtrack slurm` (engine {ENGINE_VERSION}): study {}, {} runs in {n} \
         shards of {each} runs.\n",
        sh_quote(&plan.study.name),
        plan.runs.len()
    );
    let script_word = shell_word(&text(script));
    let dir_word = shell_word(&text(dir));
    s += &format!(
        "# Submit: sbatch {script_word}\n# Progress: slabtrack status {dir_word}\n# Merge when \
         complete: slabtrack merge {dir_word}\n"
    );
    s += &format!(
        "# Rerun some shards: sbatch --array=1,4 {script_word} (arguments after the file go to \
         `slabtrack run`, e.g. --retry-failed)\n"
    );
    s += &format!(
        "#SBATCH --job-name={}\n",
        plain(&format!("slabtrack-{}", plan.study.name))
    );
    s += &format!("#SBATCH --array=0-{}\n", n - 1);
    s += "#SBATCH --ntasks=1\n";
    s += &format!("#SBATCH --cpus-per-task={}\n", o.cpus_per_task);
    s += &format!("#SBATCH --time={}\n", o.time);
    s += &format!("#SBATCH --mem={}\n", o.mem);
    if let Some(p) = &o.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(a) = &o.account {
        s += &format!("#SBATCH --account={a}\n");
    }
    // Slurm expands `%` in file names: %A the array job id, %a the task id.
    s += &format!(
        "#SBATCH --output={}/%A_%a.out\n",
        text(&logs).replace('%', "%%")
    );
    s += "set -euo pipefail\n";
    s += "# The array task id is the shard index (0-based).\n";
    let mut cmd = format!(
        "exec {} run {} --out {} --shard \"${{SLURM_ARRAY_TASK_ID}}/{n}\" -j \
         \"${{SLURM_CPUS_PER_TASK:-{}}}\"",
        sh_quote(&text(&o.program)),
        sh_quote(&text(&o.study)),
        sh_quote(&text(dir)),
        o.cpus_per_task
    );
    if let Some(p) = &o.points {
        cmd += &format!(" --points {}", sh_quote(&text(p)));
    }
    if o.histories {
        cmd += " --histories";
    }
    if o.allow_large {
        cmd += " --allow-large";
    }
    s += &cmd;
    s += " \"$@\"\n";
    Ok(s)
}

/// Runs (planned rows) in the smallest and the largest shard.
fn shard_sizes(split: &Split) -> (usize, usize) {
    let sizes: Vec<usize> = split
        .shards()
        .map(|s| split.indices(s.index).len())
        .collect();
    (
        sizes.iter().copied().min().unwrap_or(0),
        sizes.iter().copied().max().unwrap_or(0),
    )
}

/// Prepares `dir` for the shards of `plan` (writes `study.json`, refuses a directory of another
/// study or split, creates `shards/K-of-N/` and `slurm/logs/`) and writes the array script.
pub fn write_sbatch(plan: &Plan, dir: &Path, o: &SbatchOptions) -> Result<Sbatch> {
    let split = Split::new(plan, o.shards)?;
    let dir = std::path::absolute(dir).map_err(io_err(dir))?;
    let path = match &o.script {
        Some(p) => p.clone(),
        None => dir
            .join("slurm")
            .join(format!("{}.sbatch", plain(&plan.study.name))),
    };
    let text = sbatch_script(plan, &dir, &path, o)?;
    std::fs::create_dir_all(&dir).map_err(io_err(&dir))?;
    let logs = dir.join("slurm").join("logs");
    check_manifest(plan, &dir)?;
    prepare_split(&dir, o.shards)?;
    for shard in split.shards() {
        let d = results::shard_dir(&dir, shard);
        std::fs::create_dir_all(&d).map_err(io_err(&d))?;
    }
    std::fs::create_dir_all(&logs).map_err(io_err(&logs))?;
    store::write_text_atomic(&path, &text)?;
    Ok(Sbatch {
        path,
        dir,
        runs: plan.runs.len(),
        shard_sizes: shard_sizes(&split),
    })
}
