//! slabtrack: vertical dynamics of a high-speed vehicle on CRTS II ballastless slab track with
//! CA-mortar deterioration, after "An improved method for dynamic modelling of a slab track on a
//! high-speed railway" (model and conventions: docs/model.md).
//!
//! Data flows one way: parameters as written ([`params`]) → the validated, resolved run
//! ([`run_spec`]) → model assembly ([`model`]) → integration and observation ([`solve`]).
//! Nothing here knows of studies or files beyond reading a run file.

pub mod bench;
pub mod budget;
pub mod dataset;
pub mod error;
pub mod model;
pub mod numerics;
pub mod params;
pub mod plot;
pub mod run_spec;
pub mod sampling;
pub mod sensitivity;
pub mod solve;
pub mod store;
pub mod study;
pub mod validate;

pub use error::{Error, Result};
pub use params::RunParams;
pub use run_spec::RunSpec;

/// Engine version recorded in every output.
pub const ENGINE_VERSION: &str = env!("CARGO_PKG_VERSION");
