//! Shared helpers for the integration tests. Each test file uses only part of this module.
#![allow(dead_code)]

// ===== Section: contact-law and friction/rolling helpers (contact_laws.rs, friction_rolling.rs) =====

use glam::DVec3;
use soilbin::engine::*;

/// Ball radius [m], density [kg/m^3] and stiffness [N/m] used by the single-ball tests.
pub const CL_R: f64 = 0.01;
pub const CL_RHO: f64 = 2650.0;
pub const CL_KN: f64 = 1e4;
pub const CL_G: f64 = 9.81;

/// A fixed, infinite plane wall through `point` with unit `normal` and the given material.
pub fn cl_plane(point: DVec3, normal: DVec3, material: ToolMaterial) -> Tool {
    cl_plane_moving(point, normal, material, Motion::fixed())
}

/// A plane wall with a prescribed motion.
pub fn cl_plane_moving(
    point: DVec3,
    normal: DVec3,
    material: ToolMaterial,
    motion: Motion,
) -> Tool {
    Tool {
        name: "plane".into(),
        parts: vec![ToolPart {
            name: "plane".into(),
            shape: Shape::Plane(geometry::Plane::new(point, normal)),
            material,
        }],
        motion,
        reference: point,
    }
}

/// Gravity of magnitude g tilted by `theta` [rad] about y: the slope runs down along +x on
/// a horizontal plane (normal +z).
pub fn cl_tilted_gravity(theta: f64) -> DVec3 {
    DVec3::new(CL_G * theta.sin(), 0.0, -CL_G * theta.cos())
}

/// Relative difference |a - b| / |b|.
pub fn cl_rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Linear interpolation of the time at which a sampled quantity crosses zero between
/// (t0, y0) and (t1, y1).
pub fn cl_cross(t0: f64, y0: f64, t1: f64, y1: f64) -> f64 {
    t0 + (t1 - t0) * y0 / (y0 - y1)
}

// ===== End of section: contact-law and friction/rolling helpers =====
