//! Runs of scenarios as a user submits them: one scenario written to an output folder
//! (the path the CLI and the service share), sweeps, the bed cache, the reproduction of the
//! study, measured data, calibration and the residual loop.

pub mod bed_cache;
pub mod calibration;
pub mod dem_simulator;
pub mod effects;
pub mod execute;
pub mod loop_cli;
pub mod loop_report;
pub mod loop_stats;
pub mod measured;
pub mod published;
pub mod report;
pub mod reproduction;
pub mod residual_loop;
pub mod soil_tests;
pub mod split;
pub mod sweep;

pub use execute::{ExecOptions, Executed, execute_scenario};
