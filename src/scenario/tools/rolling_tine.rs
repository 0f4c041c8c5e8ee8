//! The AerWay rolling (shatter) tine of the study: a hub on an axle carrying `tines` flat,
//! pointed blades at equal angles, each twisted, leaned and bevelled.
//!
//! # Local frame
//! The axle lies along +y, the hub centre is the origin, rotation is about +y (right hand).
//! Tine 0 points straight down (-z) at angle 0 (plus [`RollingTine::phase_deg`]); tine k is
//! tine 0 turned by `k * 360 / tines` degrees about +y, so with four tines tine 1 points
//! along -x, tine 2 up, tine 3 along +x.
//!
//! For travel along +x the roller turns at omega = +V / r* about +y
//! ([`RollingTine::angular_velocity_rad_s`]): the lowest tine then moves backward (-x)
//! relative to the hub at speed omega r, and its tip is at rest on the ground when r = r*.
//! The tine about to enter the soil is the one at +x (tine 3 of four at phase 0).
//! The scenario places the roller by turning this frame about the vertical by the offset
//! (gang) angle and lifting the hub centre to `surface + reach - depth`
//! ([`RollingTine::reach_radius_m`]).
//!
//! # One tine, exactly
//! Each tine has an orthonormal right-handed frame ([`TineFrame`]): `axis` (centre line, root
//! to tip), `width_dir` (across the blade's broad face) and `thickness_dir` (normal to the
//! broad face), with `width_dir x thickness_dir = axis`. For tine k, with radial direction
//! r_k = (-sin theta_k, 0, -cos theta_k) and tangential direction t_k = y x r_k (the direction
//! the tine moves under positive rotation):
//! - **lean** lambda tilts the centre line out of the plane of rotation towards +y:
//!   axis = cos(lambda) r_k + sin(lambda) y. Measured as asin(axis . y).
//! - **twist** tau turns the blade about its own centre line (right hand about `axis`):
//!   width_dir = cos(tau) t_k + sin(tau) (axis x t_k). Untwisted, the broad faces are parallel
//!   to the tangent, so the blade enters the soil edge first like a knife; the twist turns
//!   the leading edge towards +y. Measured as the angle of `width_dir` from t_k about `axis`.
//! - **bevel** beta is the included angle of the sharpened tip wedge, in the plane of the
//!   broad face: the two narrow side faces are ground in over the taper length
//!   (w / 2) / tan(beta / 2) and meet in the tip edge, a straight edge of length t along
//!   `thickness_dir` on the centre line. Measured as 180 deg minus the angle between the
//!   two bevel faces' outward normals. (The study does not say in which plane its bevel lies:
//!   this is our reading; a chisel point across the thickness would be the other.)
//!
//! The **tine length** is measured along the centre line from the hub rim (where the centre
//! line leaves the hub cylinder, at the root point `hub_radius * r_k`) to the tip (the
//! midpoint of the tip edge). So the tip radius is r_tip = hub_radius + length cos(lambda).
//! The blade mesh starts `root_inset_m` further in, inside the hub, so that no gap opens
//! between the blade and the hub. The blade is a flat prism of width w and thickness t;
//! each tine is a closed, outward-oriented mesh of 10 vertices and 16 triangles.
//!
//! # What the study leaves open (defaults drawn from the real AerWay 8-inch tine)
//! The study gives the count (4 at 90 deg), length, twist, lean and bevel only. The hub
//! radius (2.5 in), hub width (3 in), blade width (about 2 in), blade thickness (1/2 in),
//! root inset and the effective rolling radius are our documented assumptions.

use super::{MeshPart, field_path};
use crate::engine::geometry::Revolved;
use crate::scenario::FieldError;
use crate::scenario::error::{field_err, in_range, in_range_open_low};
use glam::DVec3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// The rolling tine's parameters (local frame and conventions: see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct RollingTine {
    /// Number of tines at equal angles around the hub (default 4, i.e. 90 deg apart; 1-12).
    pub tines: u32,
    /// Tine length [m] along the centre line from the hub rim to the tip (default 0.2017,
    /// the study's 8 in tine).
    pub tine_length_m: f64,
    /// Twist [deg]: turn of the blade about its own centre line (default 8; -45 to 45).
    pub twist_deg: f64,
    /// Lean [deg]: tilt of the centre line out of the plane of rotation towards +y
    /// (default 2.5; -30 to 30).
    pub lean_deg: f64,
    /// Bevel [deg]: included angle of the tip wedge in the plane of the broad face
    /// (default 36; 5 to 170).
    pub bevel_deg: f64,
    /// Hub radius [m] (default 0.0635 = 2.5 in; assumption).
    pub hub_radius_m: f64,
    /// Hub width along the axle [m] (default 0.0762 = 3 in; assumption).
    pub hub_width_m: f64,
    /// Blade width across the broad face [m] (default 0.05, about 2 in; assumption).
    pub blade_width_m: f64,
    /// Blade thickness [m] (default 0.0127 = 1/2 in; assumption).
    pub blade_thickness_m: f64,
    /// How far the blade mesh continues inside the hub, along the centre line [m]
    /// (default 0.02; it closes the gap between the flat root and the round hub).
    pub root_inset_m: f64,
    /// Angle of tine 0 about +y at time 0 [deg] (default 0: tine 0 straight down).
    pub phase_deg: f64,
    /// Effective rolling radius r* [m]; `None` (default): the tip radius r_tip.
    pub rolling_radius_m: Option<f64>,
}

impl Default for RollingTine {
    fn default() -> Self {
        Self {
            tines: 4,
            tine_length_m: 0.2017,
            twist_deg: 8.0,
            lean_deg: 2.5,
            bevel_deg: 36.0,
            hub_radius_m: 0.0635,
            hub_width_m: 0.0762,
            blade_width_m: 0.05,
            blade_thickness_m: 0.0127,
            root_inset_m: 0.02,
            phase_deg: 0.0,
            rolling_radius_m: None,
        }
    }
}

/// Where one tine is and how it is turned (local frame of the roller).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TineFrame {
    /// Angle of the tine about +y [rad] (0: straight down).
    pub angle_rad: f64,
    /// Root point on the hub rim, `hub_radius * radial` [m].
    pub root_m: DVec3,
    /// Unit centre-line direction, root to tip.
    pub axis: DVec3,
    /// Unit direction across the broad face (the leading side when untwisted).
    pub width_dir: DVec3,
    /// Unit normal of the broad face; `width_dir x thickness_dir = axis`.
    pub thickness_dir: DVec3,
    /// Unit radial direction in the plane of rotation.
    pub radial: DVec3,
    /// Unit tangential direction `y x radial` (the motion under positive rotation).
    pub tangent: DVec3,
}

impl RollingTine {
    /// Check every field; errors name the field as `field_prefix.name`.
    pub fn validate(&self, field_prefix: &str) -> Result<(), FieldError> {
        let f = |n: &str| field_path(field_prefix, n);
        if !(1..=12).contains(&self.tines) {
            return Err(field_err(
                f("tines"),
                format!("must be in [1, 12], got {}", self.tines),
            ));
        }
        in_range_open_low(&f("tine_length_m"), self.tine_length_m, 0.0, 2.0, "m")?;
        in_range(&f("twist_deg"), self.twist_deg, -45.0, 45.0, "deg")?;
        in_range(&f("lean_deg"), self.lean_deg, -30.0, 30.0, "deg")?;
        in_range(&f("bevel_deg"), self.bevel_deg, 5.0, 170.0, "deg")?;
        in_range_open_low(&f("hub_radius_m"), self.hub_radius_m, 0.0, 1.0, "m")?;
        in_range_open_low(&f("hub_width_m"), self.hub_width_m, 0.0, 2.0, "m")?;
        in_range_open_low(&f("blade_width_m"), self.blade_width_m, 0.0, 0.5, "m")?;
        in_range_open_low(
            &f("blade_thickness_m"),
            self.blade_thickness_m,
            0.0,
            0.2,
            "m",
        )?;
        in_range(&f("phase_deg"), self.phase_deg, -360.0, 360.0, "deg")?;
        if !self.root_inset_m.is_finite()
            || self.root_inset_m < 0.0
            || self.root_inset_m >= self.hub_radius_m
        {
            return Err(field_err(
                f("root_inset_m"),
                format!(
                    "must be in [0, hub_radius_m = {}) m, got {}",
                    self.hub_radius_m, self.root_inset_m
                ),
            ));
        }
        if self.taper_length_m() > self.tine_length_m {
            return Err(field_err(
                f("bevel_deg"),
                format!(
                    "the tip taper (blade_width_m / 2) / tan(bevel_deg / 2) = {:.4} m is longer \
                     than tine_length_m = {} m: widen the bevel or narrow the blade",
                    self.taper_length_m(),
                    self.tine_length_m
                ),
            ));
        }
        if let Some(r) = self.rolling_radius_m {
            // At least a hub's radius: below a centimetre the wheel's spin V / r* and its
            // pass 2 pi r* / tines leave any tool's range.
            in_range(&f("rolling_radius_m"), r, 0.01, 10.0, "m")?;
        }
        Ok(())
    }

    /// Tip radius r_tip [m]: distance of the tip (midpoint of the tip edge) from the axle,
    /// `hub_radius + tine_length cos(lean)`.
    pub fn tip_radius_m(&self) -> f64 {
        self.hub_radius_m + self.tine_length_m * self.lean_deg.to_radians().cos()
    }

    /// Effective rolling radius r* [m]: `rolling_radius_m` if set, else the tip radius.
    pub fn effective_rolling_radius_m(&self) -> f64 {
        self.rolling_radius_m.unwrap_or_else(|| self.tip_radius_m())
    }

    /// Angular velocity about +y [rad/s] for travel along +x at `travel_speed_m_s`:
    /// omega = V / r*.
    pub fn angular_velocity_rad_s(&self, travel_speed_m_s: f64) -> f64 {
        travel_speed_m_s / self.effective_rolling_radius_m()
    }

    /// Length of the sharpened tip taper along the centre line [m]:
    /// (blade_width / 2) / tan(bevel / 2).
    pub fn taper_length_m(&self) -> f64 {
        0.5 * self.blade_width_m / (0.5 * self.bevel_deg.to_radians()).tan()
    }

    /// Volume of one blade mesh [m^3], inset included: w t (length + inset - taper / 2).
    pub fn blade_volume_m3(&self) -> f64 {
        self.blade_width_m
            * self.blade_thickness_m
            * (self.tine_length_m + self.root_inset_m - 0.5 * self.taper_length_m())
    }

    /// Angle of tine `k` about +y [rad]: phase + k 2 pi / tines.
    pub fn tine_angle_rad(&self, k: u32) -> f64 {
        self.phase_deg.to_radians() + k as f64 * 2.0 * PI / self.tines.max(1) as f64
    }

    /// The frame of tine `k` (see the module docs for the definitions).
    pub fn tine_frame(&self, k: u32) -> TineFrame {
        let theta = self.tine_angle_rad(k);
        let radial = DVec3::new(-theta.sin(), 0.0, -theta.cos());
        let tangent = DVec3::Y.cross(radial);
        let (sl, cl) = self.lean_deg.to_radians().sin_cos();
        let axis = cl * radial + sl * DVec3::Y;
        let (st, ct) = self.twist_deg.to_radians().sin_cos();
        let normal0 = axis.cross(tangent);
        let width_dir = ct * tangent + st * normal0;
        let thickness_dir = axis.cross(width_dir);
        TineFrame {
            angle_rad: theta,
            root_m: self.hub_radius_m * radial,
            axis,
            width_dir,
            thickness_dir,
            radial,
            tangent,
        }
    }

    /// Tip positions [m] (midpoints of the tip edges), one per tine.
    pub fn tip_positions_m(&self) -> Vec<DVec3> {
        (0..self.tines)
            .map(|k| {
                let f = self.tine_frame(k);
                f.root_m + self.tine_length_m * f.axis
            })
            .collect()
    }

    /// The closed mesh of tine `k`, named `tine_k`.
    ///
    /// Vertex layout (s along `axis` from the mesh root, which lies `root_inset_m` inside
    /// the rim; u along `width_dir`; v along `thickness_dir`): 0-3 the root cap at s = 0,
    /// 4-7 the shoulder where the taper starts, each as (u, v) = (-w/2, -t/2), (+w/2, -t/2),
    /// (+w/2, +t/2), (-w/2, +t/2); 8 and 9 the tip edge (0, -t/2) and (0, +t/2) at
    /// s = inset + length.
    pub fn tine_mesh(&self, k: u32) -> MeshPart {
        let f = self.tine_frame(k);
        let (w2, t2) = (0.5 * self.blade_width_m, 0.5 * self.blade_thickness_m);
        let origin = f.root_m - self.root_inset_m * f.axis;
        let s_tip = self.root_inset_m + self.tine_length_m;
        let s_sh = s_tip - self.taper_length_m();
        let p =
            |s: f64, u: f64, v: f64| origin + s * f.axis + u * f.width_dir + v * f.thickness_dir;
        let corners = [(-w2, -t2), (w2, -t2), (w2, t2), (-w2, t2)];
        let mut vertices = Vec::with_capacity(10);
        for s in [0.0, s_sh] {
            vertices.extend(corners.iter().map(|&(u, v)| p(s, u, v)));
        }
        vertices.push(p(s_tip, 0.0, -t2));
        vertices.push(p(s_tip, 0.0, t2));
        let triangles = vec![
            // root cap (-axis)
            [0, 2, 1],
            [0, 3, 2],
            // broad face -thickness: pentagon 0 1 5 8 4
            [0, 1, 5],
            [0, 5, 8],
            [0, 8, 4],
            // broad face +thickness: pentagon 3 7 9 6 2
            [3, 6, 2],
            [3, 9, 6],
            [3, 7, 9],
            // narrow side +width
            [1, 2, 6],
            [1, 6, 5],
            // narrow side -width
            [0, 4, 7],
            [0, 7, 3],
            // bevel face +width
            [5, 6, 9],
            [5, 9, 8],
            // bevel face -width
            [4, 8, 9],
            [4, 9, 7],
        ];
        MeshPart {
            name: format!("tine_{k}"),
            vertices,
            triangles,
        }
    }

    /// All tine meshes, `tine_0` .. `tine_{n-1}`.
    pub fn tine_parts(&self) -> Vec<MeshPart> {
        (0..self.tines).map(|k| self.tine_mesh(k)).collect()
    }

    /// The tines and the hub as meshes: `tine_0` .. and `hub` (a closed 48-sided prism, see
    /// [`RollingTine::hub_mesh`]). For contact the exact [`RollingTine::hub`] cylinder with
    /// [`RollingTine::tine_parts`] is preferable.
    pub fn parts(&self) -> Vec<MeshPart> {
        let mut v = self.tine_parts();
        v.push(self.hub_mesh(48));
        v
    }

    /// The hub as an exact solid cylinder of radius `hub_radius_m` along +y, centred on the
    /// origin, `hub_width_m` long.
    pub fn hub(&self) -> Revolved {
        Revolved::cylinder(
            DVec3::new(0.0, -0.5 * self.hub_width_m, 0.0),
            DVec3::Y,
            self.hub_radius_m,
            self.hub_width_m,
        )
    }

    /// The hub as a closed prism of `segments` sides (at least 3) with its vertices on the
    /// hub radius, named `hub`.
    pub fn hub_mesh(&self, segments: u32) -> MeshPart {
        let n = segments.max(3);
        let (r, h) = (self.hub_radius_m, 0.5 * self.hub_width_m);
        let mut vertices = Vec::with_capacity(2 * n as usize + 2);
        for y in [-h, h] {
            for j in 0..n {
                let a = j as f64 * 2.0 * PI / n as f64;
                vertices.push(DVec3::new(r * a.sin(), y, r * a.cos()));
            }
        }
        let (c0, c1) = (2 * n, 2 * n + 1);
        vertices.push(DVec3::new(0.0, -h, 0.0));
        vertices.push(DVec3::new(0.0, h, 0.0));
        let mut triangles = Vec::with_capacity(4 * n as usize);
        for j in 0..n {
            let k = (j + 1) % n;
            // The angle a runs from +z towards +x, i.e. clockwise seen from +y.
            triangles.push([c0, k, j]);
            triangles.push([c1, n + j, n + k]);
            triangles.push([j, k, n + j]);
            triangles.push([k, n + k, n + j]);
        }
        MeshPart {
            name: "hub".to_string(),
            vertices,
            triangles,
        }
    }

    /// Largest distance from the axle of any blade point [m] (over the mesh vertices): the
    /// radius to set the working depth from. Slightly above r_tip when the tip edge is tilted
    /// by lean and twist.
    pub fn reach_radius_m(&self) -> f64 {
        (0..self.tines)
            .flat_map(|k| self.tine_mesh(k).vertices)
            .map(|v| (v.x * v.x + v.z * v.z).sqrt())
            .fold(self.hub_radius_m, f64::max)
    }
}
