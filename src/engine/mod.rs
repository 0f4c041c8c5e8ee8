//! The bonded-particle DEM engine: pure physics, no I/O, no clocks.
//!
//! Balls with linear contacts (PFC's linear model), parallel bonds (Potyondy & Cundall 2004)
//! or contact bonds, optional rolling resistance and soil-tool adhesion, and rigid tools with
//! prescribed motions. The order of one step is documented in [`world`].

pub mod active_zone;
pub mod balls;
pub mod contact;
mod drift;
pub mod energy;
pub mod geometry;
#[cfg(target_arch = "x86_64")]
pub mod lanes;
pub mod math;
pub mod neighbor;
pub mod ordering;
pub mod pair_kernel;
pub mod parallel_bond;
pub mod params;
pub mod periodic;
pub mod property_field;
mod region;
pub mod timestep;
pub mod tool;
pub mod tool_contacts;
pub mod world;

pub use active_zone::ActiveZone;
pub use balls::{BallSpec, Balls};
pub use parallel_bond::{BondProps, BreakMode, ContactBondProps, ParallelBond};
pub use params::{ContactLaw, Dashpot, DashpotMode, DashpotRule, SimParams, TimeStep};
pub use periodic::PeriodicBox;
pub use property_field::PropertyField;
pub use tool::{Adhesion, Motion, PartLoad, Pose, Shape, Tool, ToolMaterial, ToolPart};
pub use world::{BondBreak, BondModel, ConfigError, Unstable, World};

/// Version of the engine's physics; part of the bed-cache key.
pub const PHYSICS_VERSION: u32 = 2;
