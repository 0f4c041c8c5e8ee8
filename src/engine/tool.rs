//! Rigid tools and walls: shapes, materials and prescribed motions.

use super::geometry::{Plane, Revolved, TriMesh};
use glam::{DQuat, DVec3};

/// A prescribed rigid motion: translation at a constant velocity plus rotation at a constant
/// angular velocity about an axis through a pivot that moves with the translation, active
/// between `start_s` and `stop_s`.
///
/// Shapes are given in the body frame, which is the world frame at time 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motion {
    /// Translation velocity [m/s].
    pub velocity: DVec3,
    /// Angular velocity (axis times rate) [rad/s].
    pub angular_velocity: DVec3,
    /// Pivot of the rotation at time 0 [m].
    pub pivot: DVec3,
    /// Motion starts [s].
    pub start_s: f64,
    /// Motion stops [s] (infinity: never).
    pub stop_s: f64,
}

impl Default for Motion {
    fn default() -> Self {
        Self::fixed()
    }
}

impl Motion {
    /// Whether it moves at all: a velocity or a spin (start and stop times aside).
    pub fn moves(&self) -> bool {
        self.velocity != DVec3::ZERO || self.angular_velocity != DVec3::ZERO
    }

    /// No motion.
    pub fn fixed() -> Self {
        Self {
            velocity: DVec3::ZERO,
            angular_velocity: DVec3::ZERO,
            pivot: DVec3::ZERO,
            start_s: 0.0,
            stop_s: f64::INFINITY,
        }
    }

    /// Pure translation.
    pub fn translation(velocity: DVec3) -> Self {
        Self {
            velocity,
            ..Self::fixed()
        }
    }

    /// Time the motion has been running at time `t` [s].
    #[inline]
    fn active_time(&self, t: f64) -> f64 {
        (t.min(self.stop_s) - self.start_s).max(0.0)
    }

    /// Is the motion running at time `t`?
    #[inline]
    pub fn is_active(&self, t: f64) -> bool {
        t >= self.start_s && t < self.stop_s
    }

    /// The pose at time `t`.
    pub fn pose(&self, t: f64) -> Pose {
        let ta = self.active_time(t);
        let rot = if self.angular_velocity == DVec3::ZERO {
            DQuat::IDENTITY
        } else {
            DQuat::from_scaled_axis(self.angular_velocity * ta)
        };
        let vel_active = self.is_active(t);
        Pose {
            rot,
            inv_rot: rot.conjugate(),
            pivot0: self.pivot,
            pivot: self.pivot + self.velocity * ta,
            velocity: if vel_active {
                self.velocity
            } else {
                DVec3::ZERO
            },
            omega: if vel_active {
                self.angular_velocity
            } else {
                DVec3::ZERO
            },
            identity: ta == 0.0,
        }
    }
}

/// Where a tool is at one instant and how fast its points move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Body-to-world rotation.
    pub rot: DQuat,
    /// World-to-body rotation.
    pub inv_rot: DQuat,
    /// Pivot at time 0 [m].
    pub pivot0: DVec3,
    /// Pivot now [m].
    pub pivot: DVec3,
    /// Translation velocity now [m/s].
    pub velocity: DVec3,
    /// Angular velocity now [rad/s].
    pub omega: DVec3,
    /// Body and world frames coincide (no transform needed).
    pub identity: bool,
}

impl Pose {
    /// Body point to world.
    #[inline(always)]
    pub fn to_world(&self, y: DVec3) -> DVec3 {
        if self.identity {
            return y;
        }
        self.pivot + self.rot * (y - self.pivot0)
    }

    /// World point to body.
    #[inline(always)]
    pub fn to_body(&self, x: DVec3) -> DVec3 {
        if self.identity {
            return x;
        }
        self.pivot0 + self.inv_rot * (x - self.pivot)
    }

    /// Body direction to world.
    #[inline(always)]
    pub fn dir_to_world(&self, v: DVec3) -> DVec3 {
        if self.identity {
            return v;
        }
        self.rot * v
    }

    /// Velocity of the tool's material point at world position `x` [m/s].
    #[inline(always)]
    pub fn velocity_at(&self, x: DVec3) -> DVec3 {
        self.velocity + self.omega.cross(x - self.pivot)
    }

    /// An upper bound of how far any point within `radius` [m] of the pivot has moved
    /// between pose `other` and this one [m].
    pub fn max_displacement_from(&self, other: &Pose, radius: f64) -> f64 {
        let rel = self.rot * other.inv_rot;
        let angle = rel.to_axis_angle().1;
        let angle = angle.min(2.0 * std::f64::consts::PI - angle).abs();
        (self.pivot - other.pivot).length() + 2.0 * (0.5 * angle).sin().abs() * radius
    }
}

/// Soil-tool adhesion: an attraction F_a = c_a pi R^2 that acts while touching and up to a
/// rupture gap.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Adhesion {
    /// Adhesion stress c_a [Pa].
    pub stress: f64,
    /// Rupture gap s_a [m].
    pub rupture_gap: f64,
}

/// Contact properties of a tool surface.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolMaterial {
    /// Normal stiffness [N/m] (in series with the ball's).
    pub kn: f64,
    /// Shear stiffness [N/m].
    pub ks: f64,
    /// Friction coefficient [-].
    pub mu: f64,
    /// Optional adhesion.
    pub adhesion: Option<Adhesion>,
}

impl ToolMaterial {
    /// A surface without adhesion.
    pub fn new(kn: f64, ks: f64, mu: f64) -> Self {
        Self {
            kn,
            ks,
            mu,
            adhesion: None,
        }
    }
}

/// The geometry of a tool part.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Infinite one-sided plane.
    Plane(Plane),
    /// Solid of revolution (cylinder, cone, cone with shaft).
    Revolved(Revolved),
    /// Triangle mesh.
    Mesh(TriMesh),
}

impl Shape {
    /// Whether a ball of radius `r` centred at `y` (body frame) overlaps the solid.
    pub fn overlaps_ball(&self, y: DVec3, r: f64) -> bool {
        use super::geometry::PointSet;
        match self {
            Shape::Plane(p) => p.closest(y, r).is_some(),
            Shape::Revolved(rv) => {
                let mut ps = PointSet::default();
                rv.closest(y, r, &mut ps);
                ps.len > 0 || rv.contains(y)
            }
            Shape::Mesh(m) => {
                let mut tris = Vec::new();
                m.candidates(y, r, &mut tris);
                let mut ps = PointSet::default();
                m.closest(y, r, &tris, &mut ps);
                ps.len > 0 || m.contains(y)
            }
        }
    }

    /// Bounding sphere in the body frame; `None` for unbounded shapes.
    pub fn bounding_sphere(&self) -> Option<(DVec3, f64)> {
        match self {
            Shape::Plane(_) => None,
            Shape::Revolved(r) => Some(r.bounding_sphere()),
            Shape::Mesh(m) => Some(m.bounding_sphere()),
        }
    }
}

/// One rigid part of a tool.
#[derive(Clone, Debug, PartialEq)]
pub struct ToolPart {
    /// Name, used in outputs.
    pub name: String,
    /// Geometry, body frame.
    pub shape: Shape,
    /// Surface properties.
    pub material: ToolMaterial,
}

/// A rigid tool (or a set of walls) of one or more parts sharing one motion.
#[derive(Clone, Debug, PartialEq)]
pub struct Tool {
    /// Name.
    pub name: String,
    /// Parts.
    pub parts: Vec<ToolPart>,
    /// Prescribed motion.
    pub motion: Motion,
    /// Reference point for moments at time 0 (moves with the tool) [m].
    pub reference: DVec3,
}

impl Tool {
    /// The radius [m] about the pivot that holds every bounded part (0 if none is bounded).
    pub fn reach_about_pivot(&self) -> f64 {
        self.parts
            .iter()
            .filter_map(|p| p.shape.bounding_sphere())
            .map(|(c, r)| (c - self.motion.pivot).length() + r)
            .fold(0.0, f64::max)
    }

    /// Whether the tool moves at all.
    pub fn moves(&self) -> bool {
        self.motion.moves()
    }
}

/// Force and moment the balls exert on one tool part in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PartLoad {
    /// Force [N].
    pub force: DVec3,
    /// Moment about the tool's reference point [N m].
    pub torque: DVec3,
    /// Number of ball contacts.
    pub contacts: u32,
}
