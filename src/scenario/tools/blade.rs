//! The classic soil-bin tool: a flat blade (or narrow tine) of a given width and rake,
//! pulled through the soil at a set depth.
//!
//! # Local frame
//! The blade travels along +x; +z is up; the width lies along y, centred on y = 0. The tip,
//! the lowest front edge, lies on the y axis, so the origin is the middle of the tip and
//! the working depth is measured to it. The front (working) face rises from the tip at the
//! rake angle a from the horizontal (90 deg: vertical; below 90 its top trails behind the
//! tip, as in Reece's wedge), with outward normal (sin a, 0, cos a). The blade is a
//! parallelepiped: `length_m` along the front face, `thickness_m` perpendicular to it
//! behind the face, and horizontal bottom and top faces, so that no part of the blade lies
//! below the tip. At a = 90 deg it is a plain box.

use super::{MeshPart, field_path};
use crate::scenario::FieldError;
use crate::scenario::build::box_mesh;
use crate::scenario::error::{in_range, in_range_open_low};
use glam::{DQuat, DVec3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A flat blade (frame and conventions: see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct FlatBlade {
    /// Width across the travel direction [m] (default 0.05; 0 < w <= 10).
    pub width_m: f64,
    /// Rake angle of the front face from the horizontal [deg] (default 90, vertical;
    /// 1 to 179).
    pub rake_deg: f64,
    /// Thickness perpendicular to the front face [m] (default 0.01; 0 < t <= 1).
    pub thickness_m: f64,
    /// Length of the front face from the tip up along the blade [m] (default 0.3;
    /// 0 < l <= 10).
    pub length_m: f64,
}

impl Default for FlatBlade {
    fn default() -> Self {
        Self {
            width_m: 0.05,
            rake_deg: 90.0,
            thickness_m: 0.01,
            length_m: 0.3,
        }
    }
}

impl FlatBlade {
    /// Check every field; errors name the field as `field_prefix.name`.
    pub fn validate(&self, field_prefix: &str) -> Result<(), FieldError> {
        let f = |n: &str| field_path(field_prefix, n);
        in_range_open_low(&f("width_m"), self.width_m, 0.0, 10.0, "m")?;
        in_range(&f("rake_deg"), self.rake_deg, 1.0, 179.0, "deg")?;
        in_range_open_low(&f("thickness_m"), self.thickness_m, 0.0, 1.0, "m")?;
        in_range_open_low(&f("length_m"), self.length_m, 0.0, 10.0, "m")?;
        Ok(())
    }

    /// Unit outward normal of the front face: (sin a, 0, cos a).
    pub fn face_normal(&self) -> DVec3 {
        let (s, c) = self.rake_deg.to_radians().sin_cos();
        DVec3::new(s, 0.0, c)
    }

    /// Unit direction up the front face from the tip: (-cos a, 0, sin a).
    pub fn face_direction(&self) -> DVec3 {
        let (s, c) = self.rake_deg.to_radians().sin_cos();
        DVec3::new(-c, 0.0, s)
    }

    /// Height of the blade's top above the tip [m]: length sin(a). The working depth must
    /// stay below it.
    pub fn height_m(&self) -> f64 {
        self.length_m * self.rake_deg.to_radians().sin()
    }

    /// Volume [m^3]: length x width x thickness.
    pub fn volume_m3(&self) -> f64 {
        self.length_m * self.width_m * self.thickness_m
    }

    /// The closed, outward-oriented blade mesh (8 vertices, 12 triangles), named `blade`.
    ///
    /// Built from [`box_mesh`]'s unit cube mapped by the affine map taking its x, y and z
    /// edges to `length * face_direction`, `width * y` and `-(thickness / sin a) * x`
    /// (a map with positive determinant, so orientation and closedness are kept).
    pub fn mesh(&self) -> MeshPart {
        let (cube, triangles) = box_mesh(DVec3::splat(0.5), DVec3::ONE, DQuat::IDENTITY);
        let along = self.length_m * self.face_direction();
        let back = -(self.thickness_m / self.rake_deg.to_radians().sin()) * DVec3::X;
        let vertices = cube
            .iter()
            .map(|c| c.x * along + (c.y - 0.5) * self.width_m * DVec3::Y + c.z * back)
            .collect();
        MeshPart {
            name: "blade".to_string(),
            vertices,
            triangles,
        }
    }
}
