//! The balls: spheres stored as structure-of-arrays.

use glam::DVec3;
use std::f64::consts::PI;

/// Per-ball material, fixed for the run (set from property fields when the world is built).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallMaterial {
    /// Normal stiffness kn [N/m] (combined with the partner's in series).
    pub kn: f64,
    /// Shear stiffness ks [N/m].
    pub ks: f64,
    /// Friction coefficient mu [-] (the contact uses the smaller of the two).
    pub mu: f64,
    /// Mass [kg].
    pub mass: f64,
    /// Moment of inertia 2/5 m R^2 [kg m^2].
    pub inertia: f64,
}

/// Mass and the reciprocals of mass and moment of inertia, for the integration passes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassProps {
    /// m [kg].
    pub mass: f64,
    /// 1 / m [1/kg].
    pub inv_mass: f64,
    /// 1 / I [1/(kg m^2)].
    pub inv_inertia: f64,
}

/// One ball as given by a builder.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BallSpec {
    /// Centre [m].
    pub pos: DVec3,
    /// Velocity [m/s].
    pub vel: DVec3,
    /// Spin [rad/s].
    pub omega: DVec3,
    /// Radius [m].
    pub radius: f64,
    /// Particle density [kg/m^3].
    pub density: f64,
    /// Normal stiffness [N/m].
    pub kn: f64,
    /// Shear stiffness [N/m].
    pub ks: f64,
    /// Friction coefficient [-].
    pub mu: f64,
}

impl BallSpec {
    /// A ball at rest with the given radius, density and contact properties.
    pub fn new(pos: DVec3, radius: f64, density: f64, kn: f64, ks: f64, mu: f64) -> Self {
        Self {
            pos,
            vel: DVec3::ZERO,
            omega: DVec3::ZERO,
            radius,
            density,
            kn,
            ks,
            mu,
        }
    }

    /// Mass rho 4/3 pi R^3 [kg].
    pub fn mass(&self) -> f64 {
        self.density * 4.0 / 3.0 * PI * self.radius.powi(3)
    }
}

/// All balls of a world, structure-of-arrays.
#[derive(Clone, Debug, Default)]
pub struct Balls {
    /// Centres [m].
    pub pos: Vec<DVec3>,
    /// Velocities at the current full step [m/s].
    pub vel: Vec<DVec3>,
    /// Spins [rad/s].
    pub omega: Vec<DVec3>,
    /// Total force of the last evaluation, gravity and damping included [N].
    pub force: Vec<DVec3>,
    /// Total moment of the last evaluation [N m].
    pub torque: Vec<DVec3>,
    /// Radii [m].
    pub radius: Vec<f64>,
    /// Material and inertia.
    pub mat: Vec<BallMaterial>,
    /// Reciprocals of mass and inertia (kept in step with `mat`).
    pub inv: Vec<MassProps>,
}

impl Balls {
    /// Build from specs.
    pub fn from_specs(specs: &[BallSpec]) -> Self {
        let mut b = Balls::default();
        for s in specs {
            let m = s.mass();
            b.pos.push(s.pos);
            b.vel.push(s.vel);
            b.omega.push(s.omega);
            b.force.push(DVec3::ZERO);
            b.torque.push(DVec3::ZERO);
            b.radius.push(s.radius);
            let inertia = 0.4 * m * s.radius * s.radius;
            b.mat.push(BallMaterial {
                kn: s.kn,
                ks: s.ks,
                mu: s.mu,
                mass: m,
                inertia,
            });
            b.inv.push(MassProps {
                mass: m,
                inv_mass: 1.0 / m,
                inv_inertia: 1.0 / inertia,
            });
        }
        b
    }

    /// Number of balls.
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// True when there are no balls.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Largest radius [m] (0 when empty).
    pub fn max_radius(&self) -> f64 {
        self.radius.iter().copied().fold(0.0, f64::max)
    }

    /// Translational plus rotational kinetic energy [J], summed in ball order.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for i in 0..self.len() {
            let m = &self.mat[i];
            e += 0.5 * m.mass * self.vel[i].length_squared()
                + 0.5 * m.inertia * self.omega[i].length_squared();
        }
        e
    }

    /// Total linear momentum [kg m/s].
    pub fn momentum(&self) -> DVec3 {
        let mut p = DVec3::ZERO;
        for i in 0..self.len() {
            p += self.vel[i] * self.mat[i].mass;
        }
        p
    }
}
