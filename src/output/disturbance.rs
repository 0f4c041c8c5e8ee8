//! Soil disturbance behind a travelling tool, the study's stated purpose (aeration): the
//! surface profile across the bin, the loosened cross-section and the change in bulk density
//! of the worked zone, all over the stretch of bed the tool has passed.

use crate::engine::World;
use serde_json::{Value, json};
use std::f64::consts::PI;

/// The disturbance of the bed behind the tool `tool` whose placement facts are `facts`, or
/// None when the tool has not yet passed enough of the bed. `bulk_solid` is the bed's interior
/// solid fraction before the run (1 - porosity).
pub fn disturbance(world: &World, tool: usize, facts: &Value, bulk_solid: f64) -> Option<Value> {
    let surface = facts["surface_z_m"].as_f64()?;
    let depth = facts["depth_m"].as_f64()?;
    let lo = [
        facts["bin_lo_m"][0].as_f64()?,
        facts["bin_lo_m"][1].as_f64()?,
    ];
    let hi = [
        facts["bin_hi_m"][0].as_f64()?,
        facts["bin_hi_m"][1].as_f64()?,
    ];
    let y_tool = facts["lateral_position_m"].as_f64()?;
    let width = facts["width_m"]
        .as_f64()
        .or_else(|| facts["blade_width_m"].as_f64())?;
    let b = &world.balls;
    if b.is_empty() {
        return None;
    }
    let d = 2.0 * b.radius.iter().sum::<f64>() / b.len() as f64;
    // The stretch behind the tool: from two diameters into the bed to a reach behind the
    // tool's reference point (the hub or the tip).
    let reach = facts["reach_radius_m"].as_f64().unwrap_or(0.0);
    let x_tool = world.pose(tool).pivot.x;
    let (x0, x1) = (lo[0] + 2.0 * d, (x_tool - reach).min(hi[0] - 2.0 * d));
    if x1 - x0 < 2.0 * d {
        return None;
    }
    let ny = (((hi[1] - lo[1]) / d).floor() as usize).max(1);
    let nx = (((x1 - x0) / d).floor() as usize).max(1);
    let dy = (hi[1] - lo[1]) / ny as f64;
    let dx = (x1 - x0) / nx as f64;
    // Surface: the top of the highest ball in each column, averaged along the stretch.
    let mut top = vec![f64::NEG_INFINITY; nx * ny];
    // Cross-section: ball volume by centre in (y, z) cells over the stretch.
    let dz = d;
    let z_lo = surface - depth - 2.0 * d;
    let nz = (((surface + 3.0 * d - z_lo) / dz).ceil() as usize).max(1);
    let mut vol = vec![0.0; ny * nz];
    for k in 0..b.len() {
        let p = b.pos[k];
        let r = b.radius[k];
        if p.x < x0 || p.x >= x1 || p.y < lo[1] || p.y >= hi[1] {
            continue;
        }
        let ix = (((p.x - x0) / dx) as usize).min(nx - 1);
        let iy = (((p.y - lo[1]) / dy) as usize).min(ny - 1);
        let c = &mut top[iy * nx + ix];
        *c = c.max(p.z + r);
        if p.z >= z_lo {
            let iz = ((p.z - z_lo) / dz) as usize;
            if iz < nz {
                vol[iy * nz + iz] += 4.0 / 3.0 * PI * r * r * r;
            }
        }
    }
    let mut profile = Vec::with_capacity(ny);
    for iy in 0..ny {
        let v: Vec<f64> = (0..nx)
            .map(|ix| top[iy * nx + ix])
            .filter(|t| t.is_finite())
            .collect();
        let mean = if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        };
        profile.push(json!([lo[1] + (iy as f64 + 0.5) * dy, mean - surface]));
    }
    // Solid fraction per cell; the loosened area: cells below the original surface whose
    // solid fraction fell under 90% of the bed's.
    let cell_v = (x1 - x0) * dy * dz;
    let mut loosened = 0.0;
    let mut cells = Vec::new();
    let (mut zone_v, mut zone_n) = (0.0, 0usize);
    let half_zone = 0.5 * width + depth;
    for iy in 0..ny {
        let y = lo[1] + (iy as f64 + 0.5) * dy;
        for iz in 0..nz {
            let z = z_lo + (iz as f64 + 0.5) * dz;
            let sf = vol[iy * nz + iz] / cell_v;
            cells.push(json!([y, z, sf]));
            if z + 0.5 * dz <= surface && sf < 0.9 * bulk_solid {
                loosened += dy * dz;
            }
            if (y - y_tool).abs() <= half_zone && z >= surface - depth && z + 0.5 * dz <= surface {
                zone_v += sf;
                zone_n += 1;
            }
        }
    }
    let zone_sf = if zone_n > 0 {
        zone_v / zone_n as f64
    } else {
        f64::NAN
    };
    Some(json!({
        "stretch_x_m": [x0, x1],
        "surface_profile": profile,
        "surface_profile_note": "[y_m, mean rise of the surface above the bed's original surface, m]",
        "loosened_area_m2": loosened,
        "loosened_note": "cross-section area below the original surface whose solid fraction fell below 90% of the bed's",
        "worked_zone": {
            "half_width_m": half_zone,
            "depth_m": depth,
            "solid_fraction": zone_sf,
            "bed_solid_fraction": bulk_solid,
            "bulk_density_change_pct": 100.0 * (zone_sf - bulk_solid) / bulk_solid,
        },
        "cross_section": {"cell_m": [dy, dz], "cells": cells, "cells_note": "[y_m, z_m, solid fraction] by ball centre"},
    }))
}
