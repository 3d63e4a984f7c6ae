//! Parameter studies: a study file names a base run and axes to vary ([`spec`]); the planner
//! expands it into a validated, fully resolved run list with stable run ids ([`plan`]); the
//! executor runs the list on a thread pool and stores one row per run, incrementally and
//! resumably, as Parquet ([`execute`], [`table`]) in a results directory ([`results`]). A plan
//! can be split into shards run as independent jobs — a Slurm job array ([`shard`], [`slurm`])
//! — and their rows checked and merged into one table ([`status`]).
//!
//! The planner knows nothing of physics internals: it edits the JSON value of the resolved base
//! run at dotted field paths and hands every point to [`crate::RunParams`] to deserialise and
//! validate.

pub mod axis;
pub mod execute;
pub mod plan;
pub mod results;
pub mod sampled;
pub mod shard;
pub mod slurm;
pub mod spec;
pub mod status;
pub mod table;

pub use axis::{Axis, AxisKind, AxisValue};
pub use execute::{
    execute, prepare_single, progress_bar, write_run_histories, write_single_run, CampaignOptions,
    RunOptions, Summary, WrittenRun,
};
pub use plan::{Plan, PlanOptions, PlannedRun, DEFAULT_MAX_RUNS};
pub use shard::{Shard, Split};
pub use spec::Study;
pub use status::{merge, status, CampaignStatus, Merged, ShardStatus};
pub use table::write_points;
