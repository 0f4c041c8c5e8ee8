//! Runs of scenarios as a user submits them: one scenario written to an output folder
//! (the path the CLI and the service share), and later sweeps and studies of many runs.

pub mod bed_cache;
pub mod execute;
pub mod reproduction;
pub mod sweep;

pub use execute::{ExecOptions, Executed, execute_scenario};
pub mod effects;
pub mod loop_stats;
pub mod measured;
pub mod report;
pub mod residual_loop;
pub mod split;
