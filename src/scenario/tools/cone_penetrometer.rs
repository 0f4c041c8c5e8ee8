//! The cone penetrometer of ASABE S313.3: a 30 deg included-angle cone on a shaft, pushed
//! into the soil at a constant speed; cone index = axial force / cone base area, reported
//! against the depth of the cone base.
//!
//! # Local frame
//! The apex is the origin and points down; the axis is +z, so the cone opens upward to its
//! base at z = [`ConePenetrometer::cone_height_m`] and the shaft continues from there to
//! z = cone height + `shaft_length_m`. The scenario places the apex on the soil surface and
//! moves the probe along -z at `push_speed_m_s` for [`ConePenetrometer::stroke_m`].

use super::field_path;
use crate::engine::geometry::Revolved;
use crate::scenario::FieldError;
use crate::scenario::error::{field_err, in_range_open_low};
use glam::DVec3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The two cone sizes of ASABE S313.3.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum ConeSize {
    /// Base diameter 20.27 mm (base area 323 mm^2 = 1/2 in^2), shaft diameter 15.88 mm;
    /// for soft soils.
    #[default]
    Large,
    /// Base diameter 12.83 mm (base area 130 mm^2, nominally 1/5 in^2), shaft diameter
    /// 9.53 mm; for hard soils.
    Small,
}

impl ConeSize {
    /// Base diameter [m] per S313.3.
    pub fn base_diameter_m(self) -> f64 {
        match self {
            ConeSize::Large => 20.27e-3,
            ConeSize::Small => 12.83e-3,
        }
    }

    /// Shaft diameter [m] per S313.3.
    pub fn shaft_diameter_m(self) -> f64 {
        match self {
            ConeSize::Large => 15.88e-3,
            ConeSize::Small => 9.53e-3,
        }
    }
}

/// Included angle of the S313.3 cone [deg].
pub const CONE_INCLUDED_ANGLE_DEG: f64 = 30.0;

/// A cone penetrometer test (frame and conventions: see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ConePenetrometer {
    /// Cone size, `"large"` (default) or `"small"`.
    pub size: ConeSize,
    /// Shaft length above the cone base [m] (default 0.45; 0: a bare cone; otherwise at
    /// least `depth_m`, so that the shaft's top stays out of the soil).
    pub shaft_length_m: f64,
    /// Push speed [m/s] (default 0.03, the standard's 30 mm/s; 0 < v <= 10).
    pub push_speed_m_s: f64,
    /// Target depth of the cone base below the surface [m] (default 0.2, the study's).
    pub depth_m: f64,
}

impl Default for ConePenetrometer {
    fn default() -> Self {
        Self {
            size: ConeSize::Large,
            shaft_length_m: 0.45,
            push_speed_m_s: 0.03,
            depth_m: 0.2,
        }
    }
}

impl ConePenetrometer {
    /// Check every field; errors name the field as `field_prefix.name`.
    pub fn validate(&self, field_prefix: &str) -> Result<(), FieldError> {
        let f = |n: &str| field_path(field_prefix, n);
        in_range_open_low(&f("depth_m"), self.depth_m, 0.0, 10.0, "m")?;
        in_range_open_low(&f("push_speed_m_s"), self.push_speed_m_s, 0.0, 10.0, "m/s")?;
        let l = self.shaft_length_m;
        if !(l == 0.0 || (self.depth_m..=20.0).contains(&l)) {
            return Err(field_err(
                f("shaft_length_m"),
                format!(
                    "must be 0 (no shaft) or in [depth_m = {}, 20] m, got {l}",
                    self.depth_m
                ),
            ));
        }
        Ok(())
    }

    /// Cone base diameter [m].
    pub fn base_diameter_m(&self) -> f64 {
        self.size.base_diameter_m()
    }

    /// Cone base radius [m].
    pub fn base_radius_m(&self) -> f64 {
        0.5 * self.base_diameter_m()
    }

    /// Cone base (projected) area [m^2]: pi d^2 / 4.
    pub fn base_area_m2(&self) -> f64 {
        std::f64::consts::PI * self.base_radius_m().powi(2)
    }

    /// Shaft diameter [m].
    pub fn shaft_diameter_m(&self) -> f64 {
        self.size.shaft_diameter_m()
    }

    /// Included angle of the cone [deg] (30).
    pub fn included_angle_deg(&self) -> f64 {
        CONE_INCLUDED_ANGLE_DEG
    }

    /// Height of the cone from apex to base [m]: r_base / tan(15 deg).
    pub fn cone_height_m(&self) -> f64 {
        self.base_radius_m() / (0.5 * CONE_INCLUDED_ANGLE_DEG).to_radians().tan()
    }

    /// The engine shape: cone with its apex at the origin, axis +z, and the shaft (when
    /// `shaft_length_m > 0`).
    pub fn shape(&self) -> Revolved {
        Revolved::cone(
            DVec3::ZERO,
            DVec3::Z,
            self.base_radius_m(),
            self.cone_height_m(),
            (self.shaft_length_m > 0.0)
                .then_some((0.5 * self.shaft_diameter_m(), self.shaft_length_m)),
        )
    }

    /// How far the probe travels from apex-on-the-surface until the base reaches `depth_m`
    /// [m]: depth + cone height.
    pub fn stroke_m(&self) -> f64 {
        self.depth_m + self.cone_height_m()
    }

    /// Duration of the push [s]: stroke / speed.
    pub fn duration_s(&self) -> f64 {
        self.stroke_m() / self.push_speed_m_s
    }

    /// Depth of the cone base [m] when the apex is `apex_depth_m` below the surface
    /// (negative while the base is still above it).
    pub fn base_depth_m(&self, apex_depth_m: f64) -> f64 {
        apex_depth_m - self.cone_height_m()
    }

    /// Cone index [Pa] for an axial soil force `axial_force_n` [N]: force / base area.
    pub fn cone_index_pa(&self, axial_force_n: f64) -> f64 {
        axial_force_n / self.base_area_m2()
    }
}
