//! Solving one run: stability, static start, time integration, observation and metrics.

pub mod equilibrium;
pub mod implicit_contact;
pub mod implicit_joints;
pub mod integrator;
pub mod kinematics;
pub mod metrics;
pub mod stability;
pub mod system;
mod taps;
pub mod track_operator;
mod workspace;

pub use kinematics::Kinematics;
pub use system::{
    preparation_key, prepare, prepare_reusing, prepare_within, Channel, Histories, Observe,
    Prepared, RunInfo, RunOutput,
};
