//! Parallel bonds (Potyondy & Cundall 2004) acting beside the linear contact, and PFC's
//! contact bond.

use super::math::PlaneRotation;
use glam::DVec3;
use std::f64::consts::PI;

/// Bond properties, taken from the property field at the bond's midpoint when installed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BondProps {
    /// Normal stiffness per unit area kn_bar [Pa/m].
    pub kn: f64,
    /// Shear stiffness per unit area ks_bar [Pa/m].
    pub ks: f64,
    /// Tensile strength sigma_bar [Pa].
    pub tensile: f64,
    /// Shear strength tau_bar [Pa].
    pub shear: f64,
    /// Radius multiplier lambda [-]: R_bar = lambda min(R_A, R_B).
    pub radius_mult: f64,
}

/// Why a bond broke.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BreakMode {
    /// sigma_max reached sigma_bar.
    Tension,
    /// tau_max reached tau_bar.
    Shear,
}

impl BreakMode {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            BreakMode::Tension => "tension",
            BreakMode::Shear => "shear",
        }
    }
}

/// A parallel bond between balls `i < j`: its geometry, properties and state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParallelBond {
    /// First ball.
    pub i: u32,
    /// Second ball.
    pub j: u32,
    /// Properties.
    pub props: BondProps,
    /// Bond radius R_bar [m].
    pub radius: f64,
    /// Normal force, positive in compression [N].
    pub fn_: f64,
    /// Shear force on ball j [N].
    pub fs: DVec3,
    /// Twisting moment on ball j about the normal [N m].
    pub mn: f64,
    /// Bending moment on ball j [N m].
    pub ms: DVec3,
    /// Set when the bond has broken.
    pub broken: Option<BreakMode>,
}

impl ParallelBond {
    /// A fresh, unloaded bond.
    pub fn new(i: u32, j: u32, r_i: f64, r_j: f64, props: BondProps) -> Self {
        Self {
            i,
            j,
            props,
            radius: props.radius_mult * r_i.min(r_j),
            fn_: 0.0,
            fs: DVec3::ZERO,
            mn: 0.0,
            ms: DVec3::ZERO,
            broken: None,
        }
    }

    /// Cross-section area A = pi R_bar^2 [m^2].
    #[inline(always)]
    pub fn area(&self) -> f64 {
        PI * self.radius * self.radius
    }

    /// Second moment I = pi R_bar^4 / 4 [m^4].
    #[inline(always)]
    pub fn inertia(&self) -> f64 {
        let r2 = self.radius * self.radius;
        0.25 * PI * (r2 * r2)
    }

    /// Polar moment J = pi R_bar^4 / 2 [m^4].
    #[inline(always)]
    pub fn polar(&self) -> f64 {
        2.0 * self.inertia()
    }

    /// 1 / A and 1 / I, with one division: I = A^2 / (4 pi), so 1 / I = 4 pi / A^2
    /// [1/m^2, 1/m^4]. The lane path computes them the same way.
    #[inline(always)]
    fn reciprocals(&self) -> (f64, f64) {
        let inv_a = 1.0 / self.area();
        (inv_a, 4.0 * PI * inv_a * inv_a)
    }

    /// Maximum tensile stress sigma_max = -F_n / A + |M_s| R_bar / I [Pa].
    pub fn sigma_max(&self) -> f64 {
        let (inv_a, inv_i) = self.reciprocals();
        -self.fn_ * inv_a + self.ms.length() * self.radius * inv_i
    }

    /// Maximum shear stress tau_max = |F_s| / A + |M_n| R_bar / J [Pa] (J = 2 I).
    pub fn tau_max(&self) -> f64 {
        let (inv_a, inv_i) = self.reciprocals();
        self.fs.length() * inv_a + self.mn.abs() * self.radius * (0.5 * inv_i)
    }

    /// Stored strain energy [J].
    pub fn strain_energy(&self) -> f64 {
        if self.broken.is_some() {
            return 0.0;
        }
        let a = self.area();
        let mut e = 0.0;
        if self.props.kn > 0.0 {
            e += 0.5 * self.fn_ * self.fn_ / (self.props.kn * a)
                + 0.5 * self.ms.length_squared() / (self.props.kn * self.inertia());
        }
        if self.props.ks > 0.0 {
            e += 0.5 * self.fs.length_squared() / (self.props.ks * a)
                + 0.5 * self.mn * self.mn / (self.props.ks * self.polar());
        }
        e
    }

    /// Advance the bond by one step and test it.
    ///
    /// `dv` is the velocity of j's contact point relative to i's, `dw` the spin of j minus
    /// the spin of i, `n` the unit normal from i to j, `rot` the contact-plane rotation.
    /// Returns the force and the pure moment on j (zero once broken) and the break mode
    /// when the bond broke in this step.
    #[inline(always)]
    pub fn update(
        &mut self,
        n: DVec3,
        dv: DVec3,
        dw: DVec3,
        rot: &PlaneRotation,
        dt: f64,
    ) -> (DVec3, DVec3, Option<BreakMode>) {
        let a = self.area();
        let inertia = self.inertia();
        let polar = 2.0 * inertia;
        let vn = dv.dot(n);
        let vs = dv - n * vn;
        let dth = dw * dt;
        let dth_n = dth.dot(n);
        let dth_s = dth - n * dth_n;
        self.fn_ -= self.props.kn * a * vn * dt;
        self.fs = rot.apply_in_plane(self.fs) - vs * (self.props.ks * a * dt);
        self.mn -= self.props.ks * polar * dth_n;
        self.ms = rot.apply_in_plane(self.ms) - dth_s * (self.props.kn * inertia);

        let mode = if self.sigma_max() >= self.props.tensile {
            Some(BreakMode::Tension)
        } else {
            (self.tau_max() >= self.props.shear).then_some(BreakMode::Shear)
        };
        if mode.is_some() {
            self.broken = mode;
            return (DVec3::ZERO, DVec3::ZERO, mode);
        }
        (n * self.fn_ + self.fs, n * self.mn + self.ms, None)
    }

    /// Rotational stiffness terms for the time step: (kn_bar A, kn_bar I + ks_bar J).
    pub fn stiffness_terms(&self) -> (f64, f64) {
        if self.broken.is_some() {
            return (0.0, 0.0);
        }
        (
            self.props.kn * self.area(),
            self.props.kn * self.inertia() + self.props.ks * self.polar(),
        )
    }

    /// The bond's shear stiffness, ks_bar A [N/m] (0 once broken): on its lever, a term of the
    /// per-term time step's rotational stiffness.
    pub fn shear_stiffness_term(&self) -> f64 {
        if self.broken.is_some() {
            return 0.0;
        }
        self.props.ks * self.area()
    }
}

/// Strengths of PFC's contact bond: a point bond with no moment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactBondProps {
    /// Tensile strength [N].
    pub tensile_n: f64,
    /// Shear strength [N].
    pub shear_n: f64,
}
