//! Tools a user names rather than draws: the AerWay rolling tine, a flat blade and the
//! ASABE cone penetrometer, each placed against the measured bed surface (working depth
//! from the surface, start ahead of the bed) and given its motion.
//!
//! World frame: travel along +x, +z up; the bed surface is where the slice solid fraction
//! falls to half its interior value (see the bed report).

use super::MaterialSpec;
use super::error::{FieldError, in_range, in_range_open_low};
use super::tools::blade::FlatBlade;
use super::tools::cone_penetrometer::ConePenetrometer;
use super::tools::rolling_tine::RollingTine;
use crate::engine::geometry::{Revolved, TriMesh};
use crate::engine::{Motion, Shape};
use glam::{DQuat, DVec3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

fn steel() -> MaterialSpec {
    MaterialSpec {
        kn_n_m: 1e9,
        ks_n_m: 1e9,
        mu: 0.42,
        adhesion_pa: 0.0,
        adhesion_gap_m: 0.0,
    }
}
fn default_clearance() -> f64 {
    0.02
}
fn default_spacing() -> f64 {
    0.19
}
fn default_entry() -> f64 {
    0.05
}
fn default_pass() -> f64 {
    0.1
}
fn default_cone_clearance() -> f64 {
    0.005
}

/// A named tool.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ToolPreset {
    /// The AerWay rolling tine.
    RollingTine(RollingTineTool),
    /// A flat blade or narrow tine.
    Blade(BladeTool),
    /// The ASABE S313.3 cone penetrometer.
    ConePenetrometer(ConeTool),
}

/// The AerWay rolling tine, rolling along +x.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RollingTineTool {
    /// Geometry (defaults: the study's tine with documented assumptions).
    #[serde(default)]
    pub geometry: RollingTine,
    /// Surface (default: steel, kn = ks = 1e9 N/m, mu 0.42 as in the study).
    #[serde(default = "steel")]
    pub material: MaterialSpec,
    /// Working depth of the tine tips below the bed surface [m].
    pub depth_m: f64,
    /// Travel speed [m/s].
    pub speed_m_s: f64,
    /// Offset (gang) angle of the roller's plane to the travel direction [deg] (default 0).
    #[serde(default)]
    pub offset_deg: f64,
    /// Rolling slip s [-]: omega = (1 - s) V cos(offset) / r* (default 0; negative: skid
    /// forward, positive: the roller turns slower than it rolls).
    #[serde(default)]
    pub slip: f64,
    /// Hub position across the bin [m] (default: the bin's centre line).
    #[serde(default)]
    pub lateral_position_m: Option<f64>,
    /// Gap between the tip circle and the bed's front end at the start [m] (default 0.02).
    #[serde(default = "default_clearance")]
    pub start_clearance_m: f64,
    /// Travel after the first full tine entry at working depth [m]; sets the run length when
    /// `run` gives neither `duration_s` nor `steps`.
    #[serde(default)]
    pub travel_m: Option<f64>,
    /// Spacing of neighbouring rollers on the gang, for the draft per metre [m]
    /// (default 0.19, an assumption: the study does not state it).
    #[serde(default = "default_spacing")]
    pub tine_spacing_m: f64,
    /// Turn the wheel at the start so that a tine points straight down just when the first
    /// pass may begin (the hub a half chord past the bed's front end), instead of waiting
    /// up to one tine period for the next one (default false: `geometry.phase_deg` as
    /// given; with `auto_phase` true a nonzero `geometry.phase_deg` is refused rather than
    /// replaced). Cuts up to a tine period of approach from every run (measured on
    /// examples/study-tine.json: 35,436 steps instead of 42,219).
    #[serde(default)]
    pub auto_phase: bool,
}

/// A flat blade or narrow tine pulled along +x.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BladeTool {
    /// Geometry.
    #[serde(default)]
    pub blade: FlatBlade,
    /// Surface (default: steel).
    #[serde(default = "steel")]
    pub material: MaterialSpec,
    /// Working depth of the tip below the bed surface [m].
    pub depth_m: f64,
    /// Travel speed [m/s].
    pub speed_m_s: f64,
    /// Blade centre across the bin [m] (default: the centre line).
    #[serde(default)]
    pub lateral_position_m: Option<f64>,
    /// Offset (yaw) angle of the blade to the travel direction [deg] (default 0: the width
    /// square to travel; -45 to 45): the blade is turned about the vertical through the
    /// middle of its tip and still travels along +x, as an angled dozer blade.
    #[serde(default)]
    pub offset_deg: f64,
    /// Gap between the blade and the bed's front end at the start [m] (default 0.02).
    #[serde(default = "default_clearance")]
    pub start_clearance_m: f64,
    /// Travel into the bed before passes are counted [m] (default 0.05).
    #[serde(default = "default_entry")]
    pub entry_m: f64,
    /// Travel per pass [m] (default 0.1).
    #[serde(default = "default_pass")]
    pub pass_length_m: f64,
    /// Travel after the entry [m]; sets the run length when `run` gives neither
    /// `duration_s` nor `steps`.
    #[serde(default)]
    pub travel_m: Option<f64>,
    /// Spacing of neighbouring tines for the draft per metre [m] (default: the width).
    #[serde(default)]
    pub tine_spacing_m: Option<f64>,
}

/// A cone penetrometer pushed down into the bed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ConeTool {
    /// The probe and its push.
    #[serde(default)]
    pub cone: ConePenetrometer,
    /// Surface (default: steel).
    #[serde(default = "steel")]
    pub material: MaterialSpec,
    /// Where it goes in, (x, y) [m] (default: the bin's centre).
    #[serde(default)]
    pub position_m: Option<[f64; 2]>,
    /// Height of the apex above the surface at the start [m] (default 0.005).
    #[serde(default = "default_cone_clearance")]
    pub start_clearance_m: f64,
}

/// Where presets are placed: the bed's surface and bin.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Bed surface height [m].
    pub surface_z: f64,
    /// Bin lower corner (x, y) [m].
    pub bin_lo: [f64; 2],
    /// Bin upper corner (x, y) [m].
    pub bin_hi: [f64; 2],
    /// Whether the bin is periodic along x (then a travelling tool starts inside it).
    pub periodic_x: bool,
}

/// A placed preset: its parts in the world frame and its motion.
#[derive(Clone, Debug)]
pub struct PlacedTool {
    /// Part names and shapes.
    pub parts: Vec<(String, Shape)>,
    /// Motion.
    pub motion: Motion,
    /// Reference point for moments at t = 0 [m].
    pub reference: DVec3,
    /// Travel direction (None: a tool that does not travel).
    pub travel: Option<DVec3>,
    /// Travel speed [m/s].
    pub speed_m_s: f64,
    /// Travel per pass [m].
    pub pass_length_m: f64,
    /// When passes start counting [s].
    pub pass_start_s: f64,
    /// Run length the preset asks for [s].
    pub duration_s: Option<f64>,
    /// Axis of the shaft torque (unit), if the tool turns.
    pub torque_axis: Option<DVec3>,
    /// Spacing for the draft per metre [m].
    pub spacing_m: Option<f64>,
    /// What a cone measures: base area [m^2], cone height [m], apex height at t = 0 [m],
    /// push speed [m/s], surface height [m].
    pub cone: Option<ConeMeta>,
    /// Facts about the placement for the result (hub height, omega, reach, ...).
    pub facts: serde_json::Value,
}

/// Cone penetrometer facts for the cone-index output.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConeMeta {
    /// Base area [m^2].
    pub base_area_m2: f64,
    /// Apex to base [m].
    pub cone_height_m: f64,
    /// Apex height at t = 0 [m].
    pub apex_z0: f64,
    /// Push speed [m/s].
    pub speed_m_s: f64,
    /// Bed surface [m].
    pub surface_z: f64,
    /// Target base depth [m].
    pub depth_m: f64,
    /// Base diameter [m].
    pub base_diameter_m: f64,
}

impl ToolPreset {
    /// Check the preset's fields; errors name them under `prefix`.
    pub fn validate(&self, prefix: &str) -> Result<(), FieldError> {
        match self {
            ToolPreset::RollingTine(t) => {
                t.geometry.validate(&format!("{prefix}.geometry"))?;
                if t.auto_phase && t.geometry.phase_deg != 0.0 {
                    return Err(super::error::field_err(
                        format!("{prefix}.geometry.phase_deg"),
                        format!(
                            "is {} deg, but auto_phase is true and sets the wheel's phase \
                             itself: set {prefix}.auto_phase to false to turn the wheel by \
                             phase_deg, or leave phase_deg at 0",
                            t.geometry.phase_deg
                        ),
                    ));
                }
                in_range_open_low(&format!("{prefix}.depth_m"), t.depth_m, 0.0, 10.0, "m")?;
                if t.depth_m >= t.geometry.tip_radius_m() - t.geometry.hub_radius_m {
                    return Err(super::error::field_err(
                        format!("{prefix}.depth_m"),
                        format!(
                            "must be less than the tine length below the hub ({} m): the hub \
                             would enter the soil",
                            t.geometry.tip_radius_m() - t.geometry.hub_radius_m
                        ),
                    ));
                }
                in_range_open_low(
                    &format!("{prefix}.speed_m_s"),
                    t.speed_m_s,
                    0.0,
                    50.0,
                    "m/s",
                )?;
                in_range(
                    &format!("{prefix}.offset_deg"),
                    t.offset_deg,
                    -45.0,
                    45.0,
                    "deg",
                )?;
                in_range(&format!("{prefix}.slip"), t.slip, -1.0, 0.9, "")?;
                in_range(
                    &format!("{prefix}.start_clearance_m"),
                    t.start_clearance_m,
                    0.0,
                    10.0,
                    "m",
                )?;
                in_range_open_low(
                    &format!("{prefix}.tine_spacing_m"),
                    t.tine_spacing_m,
                    0.0,
                    10.0,
                    "m",
                )?;
                if let Some(x) = t.travel_m {
                    in_range_open_low(&format!("{prefix}.travel_m"), x, 0.0, 1e3, "m")?;
                }
                if let Some(y) = t.lateral_position_m {
                    in_range(&format!("{prefix}.lateral_position_m"), y, -1e4, 1e4, "m")?;
                }
            }
            ToolPreset::Blade(b) => {
                b.blade.validate(&format!("{prefix}.blade"))?;
                in_range_open_low(&format!("{prefix}.depth_m"), b.depth_m, 0.0, 10.0, "m")?;
                in_range_open_low(
                    &format!("{prefix}.speed_m_s"),
                    b.speed_m_s,
                    0.0,
                    50.0,
                    "m/s",
                )?;
                in_range(
                    &format!("{prefix}.start_clearance_m"),
                    b.start_clearance_m,
                    0.0,
                    10.0,
                    "m",
                )?;
                in_range(&format!("{prefix}.entry_m"), b.entry_m, 0.0, 1e3, "m")?;
                in_range(
                    &format!("{prefix}.offset_deg"),
                    b.offset_deg,
                    -45.0,
                    45.0,
                    "deg",
                )?;
                in_range(
                    &format!("{prefix}.pass_length_m"),
                    b.pass_length_m,
                    1e-3,
                    1e3,
                    "m",
                )?;
                if let Some(x) = b.travel_m {
                    in_range_open_low(&format!("{prefix}.travel_m"), x, 0.0, 1e3, "m")?;
                }
                if let Some(s) = b.tine_spacing_m {
                    in_range_open_low(&format!("{prefix}.tine_spacing_m"), s, 0.0, 10.0, "m")?;
                }
                if b.depth_m >= b.blade.height_m() {
                    return Err(super::error::field_err(
                        format!("{prefix}.depth_m"),
                        format!(
                            "must be less than the blade's height ({} m)",
                            b.blade.height_m()
                        ),
                    ));
                }
            }
            ToolPreset::ConePenetrometer(c) => {
                c.cone.validate(&format!("{prefix}.cone"))?;
                in_range(
                    &format!("{prefix}.start_clearance_m"),
                    c.start_clearance_m,
                    0.0,
                    1.0,
                    "m",
                )?;
            }
        }
        Ok(())
    }

    /// The tool's surface.
    pub fn material(&self) -> MaterialSpec {
        match self {
            ToolPreset::RollingTine(t) => t.material,
            ToolPreset::Blade(b) => b.material,
            ToolPreset::ConePenetrometer(c) => c.material,
        }
    }

    /// Whether the preset sets the run length itself.
    pub fn sets_duration(&self) -> bool {
        match self {
            ToolPreset::RollingTine(t) => t.travel_m.is_some(),
            ToolPreset::Blade(b) => b.travel_m.is_some(),
            ToolPreset::ConePenetrometer(_) => true,
        }
    }

    /// Check the tool against the bed it is placed on (`floor_z` the bin's floor [m]): it
    /// must stay above the floor and inside the bin across travel. (A blade may be wider
    /// than the bin: it then spans it, wall to wall or across periodic sides, the plane
    /// strain case.) `prefix` names the preset in errors.
    pub fn check_placement(
        &self,
        prefix: &str,
        at: &Placement,
        floor_z: f64,
    ) -> Result<(), FieldError> {
        let soil = at.surface_z - floor_z;
        let (ylo, yhi) = (at.bin_lo[1], at.bin_hi[1]);
        let inside_y = |field: String, y: f64| -> Result<(), FieldError> {
            if !(y >= ylo && y <= yhi) {
                return Err(super::error::field_err(
                    field,
                    format!("must lie inside the bin across travel, [{ylo}, {yhi}] m, got {y}"),
                ));
            }
            Ok(())
        };
        let above_floor = |field: String, reach: f64, what: &str| -> Result<(), FieldError> {
            if !soil.is_finite() || reach.is_nan() || reach >= soil {
                return Err(super::error::field_err(
                    field,
                    format!(
                        "{what} would reach {reach:.4} m below the surface, but the bed is only \
                         {soil:.4} m deep there (surface at {:.4} m, floor at {floor_z} m): \
                         use a shallower depth or a deeper bed",
                        at.surface_z
                    ),
                ));
            }
            Ok(())
        };
        match self {
            ToolPreset::RollingTine(t) => {
                above_floor(format!("{prefix}.depth_m"), t.depth_m, "the tine tips")?;
                if let Some(y) = t.lateral_position_m {
                    inside_y(format!("{prefix}.lateral_position_m"), y)?;
                }
            }
            ToolPreset::Blade(b) => {
                above_floor(format!("{prefix}.depth_m"), b.depth_m, "the blade's tip")?;
                if let Some(y) = b.lateral_position_m {
                    inside_y(format!("{prefix}.lateral_position_m"), y)?;
                }
            }
            ToolPreset::ConePenetrometer(c) => {
                above_floor(
                    format!("{prefix}.cone.depth_m"),
                    c.cone.depth_m + c.cone.cone_height_m(),
                    "the cone's tip (its base depth plus the cone's height)",
                )?;
                if let Some([x, y]) = c.position_m {
                    let (xlo, xhi) = (at.bin_lo[0], at.bin_hi[0]);
                    if !(x >= xlo && x <= xhi) {
                        return Err(super::error::field_err(
                            format!("{prefix}.position_m[0]"),
                            format!("must lie inside the bin, [{xlo}, {xhi}] m, got {x}"),
                        ));
                    }
                    inside_y(format!("{prefix}.position_m[1]"), y)?;
                }
            }
        }
        Ok(())
    }

    /// Place the tool against the bed; `cell` is the mesh grid cell [m].
    pub fn place(&self, at: &Placement, cell: f64) -> PlacedTool {
        match self {
            ToolPreset::RollingTine(t) => place_tine(t, at, cell),
            ToolPreset::Blade(b) => place_blade(b, at, cell),
            ToolPreset::ConePenetrometer(c) => place_cone(c, at),
        }
    }
}

fn centre_y(at: &Placement) -> f64 {
    0.5 * (at.bin_lo[1] + at.bin_hi[1])
}

fn place_tine(t: &RollingTineTool, at: &Placement, cell: f64) -> PlacedTool {
    let mut geometry = t.geometry.clone();
    let g = &geometry;
    let rot = DQuat::from_rotation_z(t.offset_deg.to_radians());
    let reach = g.reach_radius_m();
    let v = t.speed_m_s;
    let y = t.lateral_position_m.unwrap_or_else(|| centre_y(at));
    let z = at.surface_z + reach - t.depth_m;
    // Half the chord the tip circle cuts at the surface: the tips enter the soil that far
    // ahead of the hub and leave it that far behind.
    let h = reach - t.depth_m;
    let half_x = (reach * reach - h * h).max(0.0).sqrt();
    let x0 = if at.periodic_x {
        at.bin_lo[0] + half_x
    } else {
        at.bin_lo[0] - half_x - t.start_clearance_m
    };
    let hub = DVec3::new(x0, y, z);
    let axle = rot * DVec3::Y;
    let r_star = g.effective_rolling_radius_m();
    let omega = (1.0 - t.slip) * v * t.offset_deg.to_radians().cos() / r_star;
    // The earliest pass start: the soil a tine works on its way down lies wholly inside
    // the bed once the hub is a half chord past the bed's front end.
    let t_in = if at.periodic_x {
        0.0
    } else {
        (at.bin_lo[0] + half_x - x0) / v
    };
    if t.auto_phase {
        // A tine points down when phase + omega t is a multiple of 2 pi / tines.
        let per = 2.0 * PI / (g.tines.max(1) as f64);
        geometry.phase_deg = (-(omega * t_in)).rem_euclid(per).to_degrees();
    }
    let g = &geometry;
    let mut parts = Vec::new();
    for m in g.tine_parts() {
        let verts = m.vertices.iter().map(|&p| hub + rot * p).collect();
        parts.push((
            m.name.clone(),
            Shape::Mesh(TriMesh::new(verts, m.triangles, cell)),
        ));
    }
    parts.push((
        "hub".to_string(),
        Shape::Revolved(Revolved::cylinder(
            hub - 0.5 * g.hub_width_m * axle,
            axle,
            g.hub_radius_m,
            g.hub_width_m,
        )),
    ));
    // Passes: one tine period of travel, from the first tine pointing straight down once
    // the soil it worked on its way down lay wholly inside the bed (the hub a half chord
    // past the bed's front end).
    let n = g.tines.max(1) as f64;
    let period = 2.0 * PI / (n * omega);
    let phase = g.phase_deg.to_radians();
    let j = ((t_in * omega + phase) * n / (2.0 * PI)).ceil();
    let pass_start = ((2.0 * PI * j / n - phase) / omega).max(t_in);
    let pass_len = v * period;
    PlacedTool {
        parts,
        motion: Motion {
            velocity: DVec3::new(v, 0.0, 0.0),
            angular_velocity: omega * axle,
            pivot: hub,
            start_s: 0.0,
            stop_s: f64::INFINITY,
        },
        reference: hub,
        travel: Some(DVec3::X),
        speed_m_s: v,
        pass_length_m: pass_len,
        pass_start_s: pass_start,
        duration_s: t.travel_m.map(|d| pass_start + d / v),
        torque_axis: Some(axle),
        spacing_m: Some(t.tine_spacing_m),
        cone: None,
        facts: serde_json::json!({
            "kind": "rolling_tine",
            "hub_start_m": hub.to_array(),
            "hub_height_above_surface_m": z - at.surface_z,
            "reach_radius_m": reach,
            "surface_half_chord_m": half_x,
            "tip_radius_m": g.tip_radius_m(),
            "rolling_radius_m": r_star,
            "omega_rad_s": omega,
            "tine_period_s": period,
            "pass_start_s": pass_start,
            "phase_deg": g.phase_deg,
            "depth_m": t.depth_m,
            "offset_deg": t.offset_deg,
            "slip": t.slip,
            "tine_spacing_m": t.tine_spacing_m,
            "blade_width_m": g.blade_width_m,
            "lateral_position_m": y,
            "bin_lo_m": at.bin_lo,
            "bin_hi_m": at.bin_hi,
            "surface_z_m": at.surface_z,
            "speed_m_s": v,
        }),
    }
}

fn place_blade(b: &BladeTool, at: &Placement, cell: f64) -> PlacedTool {
    let mut m = b.blade.mesh();
    if b.offset_deg != 0.0 {
        let rot = DQuat::from_rotation_z(b.offset_deg.to_radians());
        for p in &mut m.vertices {
            *p = rot * *p;
        }
    }
    let (lo, hi) = m.bbox_m();
    let y = b.lateral_position_m.unwrap_or_else(|| centre_y(at));
    let z = at.surface_z - b.depth_m;
    // The blade's front-most point starts the clearance ahead of the bed.
    let x0 = if at.periodic_x {
        at.bin_lo[0] - lo.x
    } else {
        at.bin_lo[0] - hi.x - b.start_clearance_m
    };
    let origin = DVec3::new(x0, y, z);
    let verts = m.vertices.iter().map(|&p| origin + p).collect();
    let v = b.speed_m_s;
    // Passes start once the tip has gone `entry_m` into the bed.
    let t_in = ((at.bin_lo[0] + b.entry_m - x0) / v).max(0.0);
    PlacedTool {
        parts: vec![(
            m.name.clone(),
            Shape::Mesh(TriMesh::new(verts, m.triangles, cell)),
        )],
        motion: Motion {
            velocity: DVec3::new(v, 0.0, 0.0),
            angular_velocity: DVec3::ZERO,
            pivot: origin,
            start_s: 0.0,
            stop_s: f64::INFINITY,
        },
        reference: origin,
        travel: Some(DVec3::X),
        speed_m_s: v,
        pass_length_m: b.pass_length_m,
        pass_start_s: t_in,
        duration_s: b.travel_m.map(|d| t_in + d / v),
        torque_axis: None,
        spacing_m: Some(b.tine_spacing_m.unwrap_or(b.blade.width_m)),
        cone: None,
        facts: serde_json::json!({
            "kind": "blade",
            "tip_start_m": origin.to_array(),
            "depth_m": b.depth_m,
            "width_m": b.blade.width_m,
            "rake_deg": b.blade.rake_deg,
            "offset_deg": b.offset_deg,
            "pass_start_s": t_in,
            "lateral_position_m": y,
            "bin_lo_m": at.bin_lo,
            "bin_hi_m": at.bin_hi,
            "surface_z_m": at.surface_z,
            "speed_m_s": v,
        }),
    }
}

fn place_cone(c: &ConeTool, at: &Placement) -> PlacedTool {
    let p = c.position_m.unwrap_or([
        0.5 * (at.bin_lo[0] + at.bin_hi[0]),
        0.5 * (at.bin_lo[1] + at.bin_hi[1]),
    ]);
    let apex = DVec3::new(p[0], p[1], at.surface_z + c.start_clearance_m);
    // The local-frame probe (apex at the origin, axis +z) moved to the apex.
    let shape = Revolved::cone(
        apex,
        DVec3::Z,
        c.cone.base_radius_m(),
        c.cone.cone_height_m(),
        (c.cone.shaft_length_m > 0.0)
            .then_some((0.5 * c.cone.shaft_diameter_m(), c.cone.shaft_length_m)),
    );
    let v = c.cone.push_speed_m_s;
    let duration = (c.start_clearance_m + c.cone.stroke_m()) / v;
    PlacedTool {
        parts: vec![("cone".to_string(), Shape::Revolved(shape))],
        motion: Motion {
            velocity: DVec3::new(0.0, 0.0, -v),
            angular_velocity: DVec3::ZERO,
            pivot: apex,
            start_s: 0.0,
            stop_s: f64::INFINITY,
        },
        reference: apex,
        travel: None,
        speed_m_s: v,
        pass_length_m: 0.1,
        pass_start_s: 0.0,
        duration_s: Some(duration),
        torque_axis: None,
        spacing_m: None,
        cone: Some(ConeMeta {
            base_area_m2: c.cone.base_area_m2(),
            cone_height_m: c.cone.cone_height_m(),
            apex_z0: apex.z,
            speed_m_s: v,
            surface_z: at.surface_z,
            depth_m: c.cone.depth_m,
            base_diameter_m: c.cone.base_diameter_m(),
        }),
        facts: serde_json::json!({
            "kind": "cone_penetrometer",
            "apex_start_m": apex.to_array(),
            "base_area_m2": c.cone.base_area_m2(),
            "base_diameter_m": c.cone.base_diameter_m(),
            "push_speed_m_s": v,
            "depth_m": c.cone.depth_m,
        }),
    }
}
