//! The scenario format: what a user writes to describe a run, its defaults and validation,
//! and the builder that turns it into an engine [`World`](crate::engine::World).
//!
//! Units are SI and appear in the field names (`_m`, `_s`, `_n_m`, ...). Unknown fields
//! are rejected; every value is range-checked with a message naming the field.

pub mod bed;
pub mod build;
pub mod error;
pub mod lammps;
pub mod presets;
pub mod rng;
pub mod schema;
pub mod tools;
pub mod validate;

use crate::engine::PropertyField;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use build::{BuiltScenario, build_world};
pub use error::FieldError;

/// Version of the scenario format.
pub const SCENARIO_SCHEMA_VERSION: u32 = 1;

fn one() -> u32 {
    1
}
fn default_seed() -> u64 {
    1
}
fn default_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}
fn default_density() -> f64 {
    2650.0
}
fn default_lambda() -> f64 {
    0.5
}
fn default_safety() -> f64 {
    0.8
}

/// A scalar given as a plain number or as a property field over position.
#[derive(Clone, Debug, PartialEq, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum Field {
    /// The same value everywhere.
    Value(f64),
    /// A field over position.
    Field(PropertyField),
}

impl<'de> Deserialize<'de> for Field {
    /// A number, or an object read as a property field; anything else is refused with what
    /// is allowed (rather than serde's "did not match any variant").
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        use serde::de::Error;
        let v = serde_json::Value::deserialize(d)?;
        if let Some(x) = v.as_f64() {
            return Ok(Field::Value(x));
        }
        if v.is_object() {
            return PropertyField::deserialize(v)
                .map(Field::Field)
                .map_err(|e| D::Error::custom(format!("a property field: {e}")));
        }
        Err(D::Error::custom(format!(
            "expected a number or a property field object ({{\"kind\": \"linear_depth\", ...}}, \
             {{\"kind\": \"depth_table\", ...}} or {{\"kind\": \"constant\", ...}}), got {v}"
        )))
    }
}

impl Field {
    /// As an engine property field.
    pub fn to_field(&self) -> PropertyField {
        match self {
            Field::Value(v) => PropertyField::constant(*v),
            Field::Field(f) => f.clone(),
        }
    }
}

/// A whole run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Format version (1).
    #[serde(default = "one")]
    pub schema_version: u32,
    /// Free text name.
    #[serde(default)]
    pub name: String,
    /// Packing seed.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Gravity [m/s^2].
    #[serde(default = "default_gravity")]
    pub gravity_m_s2: [f64; 3],
    /// The balls.
    pub soil: Soil,
    /// Bonds installed after settling (or at the start without settling).
    #[serde(default)]
    pub bonds: Option<BondSpec>,
    /// The contact law.
    #[serde(default)]
    pub contact: ContactSpec,
    /// A box of walls: floor and sides (no lid).
    #[serde(default)]
    pub container: Option<ContainerSpec>,
    /// Horizontal periodic sides.
    #[serde(default)]
    pub periodic: Option<PeriodicSpec>,
    /// Tools moving through the soil.
    #[serde(default)]
    pub tools: Vec<ToolSpec>,
    /// Settling under gravity before the run.
    #[serde(default)]
    pub settle: Option<SettleSpec>,
    /// The run itself.
    pub run: RunSpec,
}

/// The balls and their material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Soil {
    /// Where the balls come from.
    pub packing: Packing,
    /// Particle density [kg/m^3] (a data file's own column wins unless `override_density`).
    #[serde(default = "default_density")]
    pub density_kg_m3: f64,
    /// Use `density_kg_m3` even for a data file that gives densities.
    #[serde(default)]
    pub override_density: bool,
    /// Ball normal stiffness kn [N/m].
    pub kn_n_m: Field,
    /// Ball shear stiffness ks [N/m].
    pub ks_n_m: Field,
    /// Ball friction coefficient [-].
    pub mu: Field,
    /// Bulk density of the field soil this bed stands for [kg/m^3], if known: the sanity
    /// report sets the bed's unit weight against it.
    #[serde(default)]
    pub field_bulk_density_kg_m3: Option<f64>,
}

/// Radius range [m], uniform in radius.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RadiusRange {
    /// Smallest radius [m].
    pub min: f64,
    /// Largest radius [m].
    pub max: f64,
}

/// One explicitly placed ball.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BallEntry {
    /// Centre [m].
    pub pos_m: [f64; 3],
    /// Radius [m].
    pub radius_m: f64,
    /// Velocity [m/s].
    #[serde(default)]
    pub vel_m_s: [f64; 3],
    /// Spin [rad/s].
    #[serde(default)]
    pub omega_rad_s: [f64; 3],
}

/// How the balls are made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Packing {
    /// Read from a LAMMPS/LIGGGHTS granular data file (id type diameter density x y z).
    LammpsData {
        /// Path, relative to the scenario file.
        path: String,
    },
    /// Balls on a jittered lattice filling a box, to be settled under gravity.
    Box {
        /// Lower corner [m].
        lo_m: [f64; 3],
        /// Upper corner [m].
        hi_m: [f64; 3],
        /// Radii.
        radius_m: RadiusRange,
        /// Number of balls (default: as many as the lattice holds).
        #[serde(default)]
        count: Option<usize>,
    },
    /// Explicit balls.
    List {
        /// The balls.
        balls: Vec<BallEntry>,
    },
    /// A soil bed generated in the bin (`container`, with `periodic` sides if set), settled
    /// under gravity until its equilibrium criterion holds, levelled to `depth_m` and then
    /// bonded (`bonds`). Built once per definition and reused from the bed cache.
    Bed(BedSpec),
}

fn default_bed_settle_s() -> f64 {
    3.0
}
fn default_ke_per_ball() -> f64 {
    1e-7
}
fn default_unbalanced() -> f64 {
    0.01
}
fn default_settle_damping() -> f64 {
    0.7
}
fn default_porosity_tol() -> f64 {
    0.02
}

/// How a generated bed is made.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BedSpec {
    /// Radii, uniform in radius [m] (PFC's "ball size" is a radius).
    pub radius_m: RadiusRange,
    /// Depth of the levelled bed above the floor [m]: balls whose centres lie higher after
    /// settling are deleted.
    pub depth_m: f64,
    /// Interior porosity aimed at [-]; None: whatever gravity settling gives. It sets how
    /// many balls are poured; the achieved value is measured and reported, and a miss larger
    /// than `porosity_tolerance` is reported as unreachable, never hidden.
    #[serde(default)]
    pub target_porosity: Option<f64>,
    /// Accepted miss of the target porosity [-] (default 0.02).
    #[serde(default = "default_porosity_tol")]
    pub porosity_tolerance: f64,
    /// Ball friction while the bed settles [-] (default: the soil's own). Lower packs denser,
    /// higher looser; the run uses the soil's own friction.
    #[serde(default)]
    pub settle_mu: Option<f64>,
    /// Rolling-resistance coefficient while the bed settles [-] (default 0: off; the run
    /// uses `contact.rolling_mu`). Balls poured from a lattice with rolling resistance can
    /// stay stacked in the lattice's columns (a loose packing that remembers its pour, each
    /// ball touching about two others); without it they topple into a random packing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settle_rolling_mu: Option<f64>,
    /// Longest settling time [s] (default 3).
    #[serde(default = "default_bed_settle_s")]
    pub max_settle_s: f64,
    /// Settled when the mean kinetic energy per ball is below this [J] (default 1e-7) ...
    #[serde(default = "default_ke_per_ball")]
    pub ke_per_ball_j: f64,
    /// ... and the sum of the unbalanced force magnitudes over the total weight is below
    /// this [-] (default 0.01).
    #[serde(default = "default_unbalanced")]
    pub unbalanced_ratio: f64,
    /// Local damping while settling [-] (default 0.7; the run uses `run.local_damping`).
    #[serde(default = "default_settle_damping")]
    pub local_damping: f64,
}

/// Bonds between touching balls.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum BondSpec {
    /// Parallel bonds (Potyondy & Cundall 2004).
    Parallel {
        /// Normal stiffness per area kn_bar [Pa/m].
        kn_pa_m: Field,
        /// Shear stiffness per area ks_bar [Pa/m].
        ks_pa_m: Field,
        /// Tensile strength sigma_bar [Pa].
        tensile_pa: Field,
        /// Shear strength tau_bar [Pa].
        shear_pa: Field,
        /// Radius multiplier lambda [-].
        #[serde(default = "default_lambda")]
        radius_mult: f64,
        /// Largest gap bonded [m] (default 1e-3 of the smallest radius).
        #[serde(default)]
        gap_tol_m: Option<f64>,
        /// How `kn_pa_m` and `ks_pa_m` are read: `per_area` (default, PFC's kn_bar in Pa/m)
        /// or `per_bond` (the numbers are a bond's spring in N/m, divided by each bond's
        /// area A = pi R_bar^2 on installation).
        #[serde(default)]
        stiffness_basis: StiffnessBasis,
    },
    /// Contact bonds: point bonds with strengths in newtons.
    Contact {
        /// Tensile strength [N].
        tensile_n: f64,
        /// Shear strength [N].
        shear_n: f64,
        /// Largest gap bonded [m].
        #[serde(default)]
        gap_tol_m: Option<f64>,
    },
}

/// How a parallel bond's stiffness numbers are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum StiffnessBasis {
    /// Stiffness per unit area [Pa/m] (PFC's pb_kn).
    #[default]
    PerArea,
    /// One bond's spring [N/m].
    PerBond,
}

impl Default for DashpotSpec {
    fn default() -> Self {
        DashpotSpec::None {}
    }
}

/// Contact dashpots.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DashpotSpec {
    /// None. (A struct variant with no fields, not a unit variant: serde would let a unit
    /// variant of this tagged enum take unknown keys, such as `beta_n`, and drop them.)
    None {},
    /// Critical-damping ratios.
    Critical {
        /// Normal ratio [-].
        beta_n: f64,
        /// Shear ratio [-].
        #[serde(default)]
        beta_s: f64,
    },
    /// Absolute coefficients.
    Absolute {
        /// Normal coefficient [N s/m].
        cn_n_s_m: f64,
        /// Shear coefficient [N s/m].
        #[serde(default)]
        cs_n_s_m: f64,
    },
}

/// Dashpot mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum DashpotModeSpec {
    /// Total normal force clipped at zero.
    #[default]
    NoTension,
    /// Tension allowed.
    Full,
}

/// The contact law.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct ContactSpec {
    /// Dashpots.
    #[serde(default)]
    pub dashpot: DashpotSpec,
    /// Dashpot mode.
    #[serde(default)]
    pub mode: DashpotModeSpec,
    /// Rolling-resistance coefficient [-] (0: off).
    #[serde(default)]
    pub rolling_mu: f64,
}

/// Surface properties of a wall or tool.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Normal stiffness [N/m].
    pub kn_n_m: f64,
    /// Shear stiffness [N/m].
    pub ks_n_m: f64,
    /// Friction coefficient [-].
    pub mu: f64,
    /// Adhesion stress c_a [Pa] (0: none).
    #[serde(default)]
    pub adhesion_pa: f64,
    /// Adhesion rupture gap [m].
    #[serde(default)]
    pub adhesion_gap_m: f64,
}

/// Floor and four side walls of a bin.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContainerSpec {
    /// Lower corner [m] (the floor is at `lo_m[2]`).
    pub lo_m: [f64; 3],
    /// Upper corner [m] (only x and y bound the sides).
    pub hi_m: [f64; 3],
    /// Wall material.
    pub material: MaterialSpec,
}

/// Periodic sides.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PeriodicSpec {
    /// Periodic in x.
    #[serde(default)]
    pub x: bool,
    /// Periodic in y.
    #[serde(default)]
    pub y: bool,
    /// Lower corner [m] (x, y used).
    pub lo_m: [f64; 3],
    /// Upper corner [m] (x, y used).
    pub hi_m: [f64; 3],
}

/// A tool part's geometry (body frame = world frame at the start of the run).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// Infinite one-sided plane.
    Plane {
        /// A point on it [m].
        point_m: [f64; 3],
        /// Normal towards the balls.
        normal: [f64; 3],
    },
    /// A box, as a closed triangle mesh, rotated by `rotation_deg` (x, then y, then z).
    Box {
        /// Centre [m].
        center_m: [f64; 3],
        /// Edge lengths [m].
        size_m: [f64; 3],
        /// Rotation angles about x, y, z [deg].
        #[serde(default)]
        rotation_deg: [f64; 3],
    },
    /// Solid finite cylinder.
    Cylinder {
        /// Centre of one end [m].
        base_m: [f64; 3],
        /// Axis direction.
        axis: [f64; 3],
        /// Radius [m].
        radius_m: f64,
        /// Length [m].
        length_m: f64,
    },
    /// Solid cone, optionally with a shaft behind its base.
    Cone {
        /// Apex [m].
        apex_m: [f64; 3],
        /// Axis from apex to base.
        axis: [f64; 3],
        /// Base radius [m].
        base_radius_m: f64,
        /// Apex to base [m].
        height_m: f64,
        /// Shaft radius [m] (0: none).
        #[serde(default)]
        shaft_radius_m: f64,
        /// Shaft length [m].
        #[serde(default)]
        shaft_length_m: f64,
    },
    /// A triangle mesh read from an STL file (binary or ASCII), given in the world frame at
    /// the start of the run after scaling by `units` and shifting by `offset_m`.
    Stl {
        /// Path, relative to the scenario file.
        path: String,
        /// Units of the file's coordinates: `m` (default) or `mm`.
        #[serde(default)]
        units: tools::stl::StlUnits,
        /// Shift added to every vertex after scaling [m].
        #[serde(default)]
        offset_m: [f64; 3],
    },
    /// Triangle mesh.
    Mesh {
        /// Vertices [m].
        vertices_m: Vec<[f64; 3]>,
        /// Triangles (vertex indices).
        triangles: Vec<[u32; 3]>,
    },
}

/// One tool part.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// Name (letters, digits, `_`), used in outputs.
    pub name: String,
    /// Geometry.
    pub shape: ShapeSpec,
    /// Surface.
    pub material: MaterialSpec,
}

/// Prescribed motion, times relative to the start of the run (after settling).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub struct MotionSpec {
    /// Translation velocity [m/s].
    #[serde(default)]
    pub velocity_m_s: [f64; 3],
    /// Angular velocity, axis times rate [rad/s].
    #[serde(default)]
    pub angular_velocity_rad_s: [f64; 3],
    /// Pivot at the start [m].
    #[serde(default)]
    pub pivot_m: [f64; 3],
    /// Start [s].
    #[serde(default)]
    pub start_s: f64,
    /// Stop [s] (default: never).
    #[serde(default)]
    pub stop_s: Option<f64>,
}

/// A rigid tool.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ToolSpec {
    /// Name.
    pub name: String,
    /// A named tool (rolling tine, blade, cone penetrometer) placed against the bed
    /// surface; then leave `parts`, `motion`, `reference_m`, `travel_direction` and
    /// `pass_length_m` out.
    #[serde(default)]
    pub preset: Option<presets::ToolPreset>,
    /// Parts.
    #[serde(default)]
    pub parts: Vec<PartSpec>,
    /// Motion.
    #[serde(default)]
    pub motion: MotionSpec,
    /// Reference point for moments at the start [m] (default: the pivot).
    #[serde(default)]
    pub reference_m: Option<[f64; 3]>,
    /// Travel direction for draft, vertical and lateral force (default: the velocity's).
    #[serde(default)]
    pub travel_direction: Option<[f64; 3]>,
    /// Travel per pass for pass means [m] (default 0.1 m).
    #[serde(default)]
    pub pass_length_m: Option<f64>,
}

/// Settling under gravity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SettleSpec {
    /// Longest settling time [s].
    pub max_s: f64,
    /// Settled when the mean kinetic energy per ball is below this [J].
    #[serde(default)]
    pub ke_per_ball_j: Option<f64>,
    /// Local damping while settling [-].
    #[serde(default)]
    pub local_damping: f64,
    /// Rolling-resistance coefficient while settling [-] (default 0: off; the run uses
    /// `contact.rolling_mu`). Balls settled from a lattice with it on can stay stacked in
    /// the lattice's columns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rolling_mu: Option<f64>,
}

/// Time-step rule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TimeStepSpec {
    /// Automatic with a safety factor.
    Auto {
        /// Safety factor in (0, 1].
        #[serde(default = "default_safety")]
        safety: f64,
        /// Which dashpot ratio's factor f = sqrt(1 + beta^2) - beta scales which term:
        /// `largest` (the largest ratio's on both terms; the default) or `per_term` (the
        /// normal ratio's on the translation, sqrt(3.5) times the shear ratio's on the
        /// rotation, which then also counts the bonds' shear springs on their lever). A
        /// normal dashpot exerts no torque on a sphere: with beta_s well below beta_n and the
        /// rotation setting the step, `per_term` gives a longer one (1.58 times with
        /// beta_n = 1, beta_s = 0 and K^s = K^n); with beta_s near beta_n, a shorter one.
        #[serde(default, skip_serializing_if = "DashpotFactorSpec::is_largest")]
        dashpot_factor: DashpotFactorSpec,
    },
    /// Fixed.
    Fixed {
        /// Step [s].
        dt_s: f64,
    },
}

impl Default for TimeStepSpec {
    fn default() -> Self {
        TimeStepSpec::Auto {
            safety: 0.8,
            dashpot_factor: DashpotFactorSpec::Largest,
        }
    }
}

/// Which dashpot ratio scales which term of the automatic time step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DashpotFactorSpec {
    /// f(beta_max) on both terms, beta_max the largest ratio, normal or shear.
    #[default]
    Largest,
    /// f(beta_n) on the translation, f(sqrt(3.5) beta_s) on the rotation (the bonds' shear
    /// springs on their lever counted in it).
    PerTerm,
}

impl DashpotFactorSpec {
    /// The default rule (left out when a scenario is written back, so that the beds' cache
    /// keys of scenarios without the field stay as they were).
    pub fn is_largest(&self) -> bool {
        *self == DashpotFactorSpec::Largest
    }
}

/// The run after settling.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RunSpec {
    /// Simulated time [s] (or give `steps`).
    #[serde(default)]
    pub duration_s: Option<f64>,
    /// Number of steps (or give `duration_s`).
    #[serde(default)]
    pub steps: Option<u64>,
    /// Time step.
    #[serde(default)]
    pub time_step: TimeStepSpec,
    /// Local damping alpha [-] (0: off; with a moving tool it biases forces: a warning).
    #[serde(default)]
    pub local_damping: f64,
    /// Verlet skin [m] (default: 0.2 of the mean radius).
    #[serde(default)]
    pub skin_m: Option<f64>,
    /// Steps between time-series rows (default: about 1000 rows).
    #[serde(default)]
    pub record_every: Option<u64>,
    /// A ball faster than this is an instability [m/s] (default 100).
    #[serde(default)]
    pub max_speed_m_s: Option<f64>,
    /// Steps between VTK frames for ParaView (default: none).
    #[serde(default)]
    pub vtk_every: Option<u64>,
    /// Balls whose position [m], velocity [m/s] and spin [rad/s] are written to `balls.csv`
    /// at the start of the run and at every time-series row: indices into the balls as
    /// stored, from 0 (a `list` packing keeps the order given; generated beds, lattices and
    /// data files are stored slab by slab), at most 1000 of them, each once. Default: none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub track_balls: Vec<u64>,
    /// Hold the balls far ahead of the moving tools still until the tools come near (default:
    /// none, every ball moves). Saves the steps of the undisturbed bed on a long bin; it is an
    /// approximation, to be checked against a run without it (README, "Active zone").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub active_zone: Option<ActiveZoneSpec>,
}

/// The active zone of a run: a ball whose centre lies more than `ahead_m` beyond the
/// foremost point any moving tool can reach (along +x, the presets' travel direction) is
/// held at rest, and the pairs between two such balls are not evaluated, until the tools
/// come within `ahead_m` of it; from then on it moves freely to the end of the run. Refused
/// with periodic x sides and with a tool travelling along -x.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ActiveZoneSpec {
    /// Distance ahead of the tools' reach beyond which balls are held [m], at least the
    /// largest ball radius plus two Verlet skins and at most 100 m.
    pub ahead_m: f64,
}
