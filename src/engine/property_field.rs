//! Properties that vary with position, such as stiffness or bond strength growing with depth.

use glam::DVec3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A scalar property as a function of position.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields, tag = "kind")]
pub enum PropertyField {
    /// The same value everywhere.
    Constant {
        /// Value (in the property's unit).
        value: f64,
    },
    /// value = at_surface + per_m * (surface_z - z): grows with depth below `surface_z`.
    /// Above the surface the surface value holds.
    LinearDepth {
        /// Value at the surface.
        at_surface: f64,
        /// Change per metre of depth (property unit per m).
        per_m: f64,
        /// Height of the surface [m].
        surface_z: f64,
    },
    /// Piecewise-linear in depth below `surface_z` through the listed (depth [m], value)
    /// points, held constant beyond the first and last.
    DepthTable {
        /// Height of the surface [m].
        surface_z: f64,
        /// (depth, value) points with increasing depth.
        points: Vec<(f64, f64)>,
    },
}

impl PropertyField {
    /// A constant field.
    pub fn constant(value: f64) -> Self {
        PropertyField::Constant { value }
    }

    /// The value at `p`.
    pub fn at(&self, p: DVec3) -> f64 {
        match self {
            PropertyField::Constant { value } => *value,
            PropertyField::LinearDepth {
                at_surface,
                per_m,
                surface_z,
            } => at_surface + per_m * (surface_z - p.z).max(0.0),
            PropertyField::DepthTable { surface_z, points } => {
                let d = (surface_z - p.z).max(0.0);
                match points.iter().position(|&(pd, _)| pd >= d) {
                    None => points.last().map(|p| p.1).unwrap_or(0.0),
                    Some(0) => points[0].1,
                    Some(k) => {
                        let (d0, v0) = points[k - 1];
                        let (d1, v1) = points[k];
                        if d1 > d0 {
                            v0 + (v1 - v0) * (d - d0) / (d1 - d0)
                        } else {
                            v1
                        }
                    }
                }
            }
        }
    }
}
