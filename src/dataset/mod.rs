//! Detection training tables: labelled windows of measured vibration for CA-mortar defect
//! detection, built on the study engine (`slabtrack dataset STUDY.json --out DIR`).
//!
//! A dataset study is a study file with a `dataset` section ([`spec`]). It is planned like any
//! study; every run is solved with every vehicle body recorded, its channels pass through the
//! measurement chain ([`signal`]: anti-alias filter and resampling, sensor noise, band-pass),
//! are cut into windows ([`windows`]: stretches of track for on-board sensors, passages for
//! wayside sensors), labelled from the run's defects ([`labels`]) and described by features
//! ([`features`]); [`sensors`] ties these together for one run, [`table`] turns the rows into
//! Arrow batches and [`execute`] runs the campaign, crash-safe and resumable.
//!
//! Nothing below this module knows that datasets exist: the solver is asked for its channels
//! through [`crate::solve::Observe`], the planner and the study table are reused as they are.

pub mod execute;
pub mod features;
pub mod labels;
pub mod sensors;
pub mod signal;
pub mod spec;
pub mod table;
pub mod windows;

pub use execute::{execute, Balance, DatasetOptions, DatasetSummary};
pub use spec::{DatasetPlan, DatasetSpec, Sensor};
