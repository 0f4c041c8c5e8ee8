//! soilbin: a virtual soil bin. A bonded-particle DEM engine for soil-tool interaction, the
//! scenarios that drive it, and the outputs users read.

pub mod analytics;
pub mod cli;
pub mod engine;
pub mod output;
pub mod runner;
pub mod scenario;
pub mod service;
pub mod study;
