//! A generated soil bed as it leaves settling and levelling: the balls, what was measured of
//! them, and the key that names the bed in the cache.
//!
//! A bed is defined by everything that shapes its settling: the soil (packing, density,
//! stiffness and friction fields), the contact law, the bin and its periodic sides, gravity,
//! the time-step rule, the seed and the engine's physics version. Bonds and tools are not
//! part of it: bonds are installed on the bed afterwards, so one bed serves every bond
//! stiffness of a calibration.

use super::Scenario;
use serde::{Deserialize, Deserializer, Serialize};

/// A number JSON holds as null, read back as NaN: serde_json writes NaN and the infinities
/// as null, so a report with an undefined measure (no interior ball to count contacts on)
/// must read null as NaN to come back from the bed cache.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One ball of a settled bed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct BedBall {
    /// Centre [m].
    pub pos: [f64; 3],
    /// Velocity [m/s].
    pub vel: [f64; 3],
    /// Spin [rad/s].
    pub omega: [f64; 3],
    /// Radius [m].
    pub radius: f64,
    /// Particle density [kg/m^3].
    pub density: f64,
}

/// What was measured of a bed once it settled and was levelled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BedReport {
    /// Balls in the levelled bed.
    pub balls: usize,
    /// Balls poured before levelling.
    pub poured: usize,
    /// Balls deleted by levelling (centres above the levelling height).
    pub deleted: usize,
    /// Height of the floor [m].
    #[serde(deserialize_with = "f64_or_nan")]
    pub floor_z_m: f64,
    /// Height of the bed surface [m]: where the horizontal-slice solid fraction falls to half
    /// its interior value.
    #[serde(deserialize_with = "f64_or_nan")]
    pub surface_z_m: f64,
    /// Depth of the bed, surface minus floor [m].
    #[serde(deserialize_with = "f64_or_nan")]
    pub depth_m: f64,
    /// Porosity inside the interior region (two largest diameters from walls, floor and
    /// surface) [-].
    #[serde(deserialize_with = "f64_or_nan")]
    pub interior_porosity: f64,
    /// Bulk density of the interior, (1 - porosity) times the particle density [kg/m^3].
    #[serde(deserialize_with = "f64_or_nan")]
    pub bulk_density_kg_m3: f64,
    /// Mean number of ball-ball contacts per interior ball [-].
    #[serde(deserialize_with = "f64_or_nan")]
    pub coordination_number: f64,
    /// The interior region: lower and upper corner [m].
    pub interior_lo_m: [f64; 3],
    /// Upper corner [m].
    pub interior_hi_m: [f64; 3],
    /// Target porosity, if one was set [-].
    pub target_porosity: Option<f64>,
    /// Whether the achieved porosity is within the tolerance of the target (None: no target).
    pub target_met: Option<bool>,
    /// Simulated settling time [s].
    #[serde(deserialize_with = "f64_or_nan")]
    pub settle_time_s: f64,
    /// Settling steps.
    pub settle_steps: u64,
    /// Whether the equilibrium criterion held when settling stopped (false: stopped at
    /// `max_settle_s`).
    pub converged: bool,
    /// Mean kinetic energy per ball at the end of settling [J].
    #[serde(deserialize_with = "f64_or_nan")]
    pub ke_per_ball_j: f64,
    /// Sum of unbalanced force magnitudes over the total weight at the end [-].
    #[serde(deserialize_with = "f64_or_nan")]
    pub unbalanced_ratio: f64,
    /// Wall-clock seconds the bed took to build (0 when it came from the cache).
    #[serde(deserialize_with = "f64_or_nan")]
    pub build_wall_s: f64,
    /// What did not go as asked (a missed porosity target, a bed shallower than asked, a
    /// criterion not met).
    pub warnings: Vec<String>,
    /// The solid fraction in horizontal slices: `[z_m, solid_fraction]` from floor up.
    pub solid_fraction_profile: Vec<[f64; 2]>,
}

/// A settled, levelled bed.
#[derive(Clone, Debug, PartialEq)]
pub struct BedSnapshot {
    /// The cache key (hex) of the bed's definition.
    pub hash: String,
    /// The balls, in a fixed order.
    pub balls: Vec<BedBall>,
    /// What was measured.
    pub report: BedReport,
}

/// The canonical description of what defines the bed of `s` (None: not a generated bed).
pub fn bed_definition(s: &Scenario) -> Option<serde_json::Value> {
    let super::Packing::Bed(bed) = &s.soil.packing else {
        return None;
    };
    // The field's bulk density only labels the soil for the sanity report; a settling
    // rolling resistance stated as 0 is the default's bed (and its key).
    let mut soil = super::Soil {
        field_bulk_density_kg_m3: None,
        ..s.soil.clone()
    };
    if let super::Packing::Bed(b) = &mut soil.packing
        && b.settle_rolling_mu == Some(0.0)
    {
        b.settle_rolling_mu = None;
    }
    Some(serde_json::json!({
        "physics_version": crate::engine::PHYSICS_VERSION,
        "bed_format": BED_FORMAT_VERSION,
        "seed": s.seed,
        "gravity_m_s2": s.gravity_m_s2,
        "soil": soil,
        // The bed settles with its own rolling resistance (none by default), so the run's
        // does not define it: beds that differ only in that are one bed.
        "contact": super::ContactSpec {
            rolling_mu: bed.settle_rolling_mu.unwrap_or(0.0),
            ..s.contact
        },
        "container": s.container,
        "periodic": s.periodic,
        "time_step": s.run.time_step,
        "skin_m": s.run.skin_m,
        "max_speed_m_s": s.run.max_speed_m_s,
    }))
}

/// Version of the bed generation procedure; a change to it invalidates cached beds.
pub const BED_FORMAT_VERSION: u32 = 2;

/// FNV-1a, 64 bit, of a byte string: a stable hash for cache keys.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The cache key of the bed of `s`: 32 hex digits from two independent 64-bit hashes of the
/// canonical definition (None: not a generated bed).
pub fn bed_hash(s: &Scenario) -> Option<String> {
    let text = serde_json::to_string(&bed_definition(s)?).ok()?;
    let a = fnv1a64(text.as_bytes());
    let mut salted = b"soilbin-bed:".to_vec();
    salted.extend_from_slice(text.as_bytes());
    let b = fnv1a64(&salted);
    Some(format!("{a:016x}{b:016x}"))
}
