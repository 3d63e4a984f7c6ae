//! Shards: a deterministic, balanced split of a plan's runs for running one campaign as several
//! independent jobs (a Slurm job array, or any set of machines sharing `DIR`).
//!
//! Shard `K/N` is 0-based: `0/3`, `1/3`, `2/3`. The distinct run ids of the plan are sorted (as
//! strings) and dealt round-robin: the i-th id goes to shard `i mod N`. Run ids are hashes of
//! the resolved parameters, so each shard gets a spread of every axis (cost-balanced), shard
//! sizes differ by at most one distinct run, and the split depends only on the plan — the same on
//! every machine and every build of the same engine version. A point repeated in a sampled
//! design (one run id at several plan indices) belongs to one shard, where it is run once.

use std::fmt;

use super::plan::Plan;
use crate::error::{Error, Result};

/// Shard `index` of `count` (0 ≤ index < count).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Shard {
    /// 0-based index.
    pub index: usize,
    /// Number of shards of the split.
    pub count: usize,
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

fn bad(what: &str, value: impl ToString, reason: impl Into<String>) -> Error {
    Error::invalid(what, value, reason)
}

impl Shard {
    /// A checked shard: `count` ≥ 1 and `index` < `count`; `what` names the source in errors.
    pub fn new(index: usize, count: usize, what: &str) -> Result<Shard> {
        let shown = format!("{index}/{count}");
        if count == 0 {
            return Err(bad(
                what,
                shown,
                "the number of shards N must be at least 1",
            ));
        }
        if index >= count {
            return Err(bad(
                what,
                shown,
                format!(
                    "shards are numbered from 0: K must be below N (0 to {} for N = {count})",
                    count - 1
                ),
            ));
        }
        Ok(Shard { index, count })
    }

    /// Parses `K/N` (as given to `run --shard`).
    pub fn parse(text: &str) -> Result<Shard> {
        let what = "--shard";
        let form = "write K/N: shard K (0-based) of N, e.g. 0/3, 1/3, 2/3";
        let (k, n) = text
            .split_once('/')
            .ok_or_else(|| bad(what, text, format!("not of the form K/N; {form}")))?;
        let num = |s: &str| {
            s.trim()
                .parse::<usize>()
                .map_err(|_| bad(what, text, format!("`{s}` is not a whole number; {form}")))
        };
        Shard::new(num(k)?, num(n)?, what)
    }

    /// The shard of a Slurm array task, from `SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_MIN`,
    /// `SLURM_ARRAY_TASK_MAX`, `SLURM_ARRAY_TASK_STEP` (default 1) and `SLURM_ARRAY_TASK_COUNT`
    /// (checked when set), read with `env`: `K = (ID − MIN) / STEP`, `N = (MAX − MIN) / STEP + 1`.
    /// So `--array=0-2`, `--array=1-3` and `--array=0-10:5` all give shards 0/3, 1/3, 2/3.
    /// `None` outside an array task; an error for an array that is not an evenly spaced range
    /// (`--array=0,3,7`), whose shards cannot be told from the task's own variables.
    pub fn from_slurm_env(env: &dyn Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        let Some(id) = env("SLURM_ARRAY_TASK_ID") else {
            return Ok(None);
        };
        let var = |name: &str| -> Result<Option<u64>> {
            match env(name) {
                None => Ok(None),
                Some(v) => v.trim().parse::<u64>().map(Some).map_err(|_| {
                    bad(
                        name,
                        &v,
                        "not a whole number; is this a Slurm array task? Pass --shard K/N \
                         to choose the shard yourself",
                    )
                }),
            }
        };
        let need = |name: &str| -> Result<u64> {
            var(name)?.ok_or_else(|| {
                bad(
                    name,
                    "(unset)",
                    "SLURM_ARRAY_TASK_ID is set but this is not; pass --shard K/N",
                )
            })
        };
        let id_n = var("SLURM_ARRAY_TASK_ID")?.unwrap_or_default();
        let (min, max) = (need("SLURM_ARRAY_TASK_MIN")?, need("SLURM_ARRAY_TASK_MAX")?);
        let step = var("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
        let array = format!("the array {min}-{max}:{step}, task {id}");
        if !(min..=max).contains(&id_n) || (id_n - min) % step != 0 {
            return Err(bad(
                "SLURM_ARRAY_TASK_ID",
                id,
                format!("not a task of {array}; pass --shard K/N"),
            ));
        }
        let count = (max - min) / step + 1;
        if let Some(c) = var("SLURM_ARRAY_TASK_COUNT")? {
            if c != count {
                return Err(bad(
                    "SLURM_ARRAY_TASK_COUNT",
                    c,
                    format!(
                        "{array} has {count} evenly spaced ids but the array has {c} tasks: its \
                         ids are not an evenly spaced range, so the shard of a task cannot be \
                         told; submit --array=0-{} or pass --shard K/{c} explicitly",
                        c.saturating_sub(1)
                    ),
                ));
            }
        }
        Shard::new(
            ((id_n - min) / step) as usize,
            count as usize,
            "SLURM_ARRAY_TASK_ID",
        )
        .map(Some)
    }

    /// The shard to run: `--shard` if given, else the Slurm array task's ([`from_slurm_env`]),
    /// else `None` (the whole plan).
    ///
    /// Inside an array task an explicit `--shard K/N` must agree with the task: K equal to
    /// `SLURM_ARRAY_TASK_ID` (the task id is the shard index, as in the scripts `slabtrack
    /// slurm` writes, so that `sbatch --array=1,4 FILE` reruns exactly shards 1 and 4), or
    /// `K/N` equal to the shard derived from the array variables. Anything else would make
    /// several tasks run the same shard, and is refused.
    ///
    /// [`from_slurm_env`]: Shard::from_slurm_env
    pub fn select(
        explicit: Option<&str>,
        env: &dyn Fn(&str) -> Option<String>,
    ) -> Result<Option<Shard>> {
        let Some(text) = explicit else {
            return Shard::from_slurm_env(env);
        };
        let shard = Shard::parse(text)?;
        let Some(id) = env("SLURM_ARRAY_TASK_ID") else {
            return Ok(Some(shard));
        };
        if id.trim() == shard.index.to_string() {
            return Ok(Some(shard));
        }
        match Shard::from_slurm_env(env) {
            Ok(Some(derived)) if derived == shard => Ok(Some(shard)),
            derived => Err(bad(
                "--shard",
                text,
                format!(
                    "conflicts with this Slurm array task (SLURM_ARRAY_TASK_ID = {id}{}): every \
                     task of the array would run the same shard; write --shard \
                     $SLURM_ARRAY_TASK_ID/N with --array=0-(N-1), or leave --shard out to take \
                     the shard from the array",
                    match derived {
                        Ok(Some(d)) => format!(", which is shard {d}"),
                        _ => String::new(),
                    }
                ),
            )),
        }
    }

    /// The directory name of the shard's files under `DIR/shards`: `K-of-N`.
    pub fn dir_name(&self) -> String {
        format!("{}-of-{}", self.index, self.count)
    }

    /// Parses a [`dir_name`](Shard::dir_name).
    pub fn from_dir_name(name: &str) -> Option<Shard> {
        let (k, n) = name.split_once("-of-")?;
        let (k, n) = (k.parse().ok()?, n.parse().ok()?);
        (k < n).then_some(Shard { index: k, count: n })
    }
}

/// The split of a plan into `count` shards: the shard of every plan index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Split {
    /// Number of shards.
    pub count: usize,
    /// Shard index of each run, by plan index.
    of_run: Vec<usize>,
}

impl Split {
    /// Splits `plan` into `count` shards; refuses 0 shards and more shards than distinct runs.
    pub fn new(plan: &Plan, count: usize) -> Result<Split> {
        let mut ids: Vec<(&str, usize)> = plan
            .runs
            .iter()
            .map(|r| (r.run_id.as_str(), r.index as usize))
            .collect();
        ids.sort_unstable();
        let distinct = ids.windows(2).filter(|w| w[0].0 != w[1].0).count() + 1;
        let distinct = if ids.is_empty() { 0 } else { distinct };
        if count == 0 || count > distinct {
            let repeated = if distinct < plan.runs.len() {
                format!(" ({} planned, some repeated)", plan.runs.len())
            } else {
                String::new()
            };
            return Err(bad(
                "number of shards",
                count,
                format!(
                    "study '{}' has {distinct} distinct run(s){repeated}: use 1 to {distinct} \
                     shards",
                    plan.study.name
                ),
            ));
        }
        let mut of_run = vec![0; plan.runs.len()];
        let mut dealt = 0usize;
        for (i, &(id, index)) in ids.iter().enumerate() {
            if i > 0 && ids[i - 1].0 != id {
                dealt += 1;
            }
            of_run[index] = dealt % count;
        }
        Ok(Split { count, of_run })
    }

    /// The shard index of the run at `plan_index`.
    pub fn shard_of(&self, plan_index: u64) -> usize {
        self.of_run[plan_index as usize]
    }

    /// The plan indices of shard `index`, in plan order.
    pub fn indices(&self, index: usize) -> Vec<u64> {
        (0..self.of_run.len() as u64)
            .filter(|&i| self.shard_of(i) == index)
            .collect()
    }

    /// Every shard of the split.
    pub fn shards(&self) -> impl Iterator<Item = Shard> + '_ {
        (0..self.count).map(|index| Shard {
            index,
            count: self.count,
        })
    }
}
