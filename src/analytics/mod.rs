//! Analytical soil-tool forces, independent of the DEM engine: a sanity envelope to print
//! beside the simulated forces (physics.md, "Analytical cross-checks").
//!
//! - [`reece`](mod@reece): Reece's (1964) wedge for a wide blade, with the failure-plane
//!   angle that minimises the force, and the speed (inertia) term.
//! - [`godwin_spoor`]: Godwin & Spoor's (1977) narrow tine: the crescent with its effective
//!   width above a critical depth, lateral failure below it.
//!
//! Angles in the inputs are degrees; forces are newtons; SI throughout.

pub mod godwin_spoor;
pub mod reece;

pub use godwin_spoor::{
    CriticalDepthRule, CriticalDepthSource, NarrowTineInput, NarrowTineResult, effective_width_m,
    lateral_factors, narrow_tine,
};
pub use reece::{
    GRAVITY_M_S2, ReeceInput, ReeceResult, WedgeFactors, reece, speed_term_n, wedge_factors,
};
