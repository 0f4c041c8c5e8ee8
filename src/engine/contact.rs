//! The linear contact (PFC's linear model): series springs, incremental shear force,
//! Coulomb slip on the clipped normal force, optional dashpots and rolling resistance.

use super::math::{PlaneRotation, tangential};
use super::params::{ContactLaw, Dashpot, DashpotMode};
use glam::DVec3;

/// What a contact remembers between steps.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactHistory {
    /// Shear spring force acting on side B [N].
    pub fs: DVec3,
    /// Rolling-resistance moment acting on side B [N m].
    pub mr: DVec3,
}

/// Per-contact constants, resolved from the two sides' materials.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactConstants {
    /// Series normal stiffness K^n [N/m].
    pub kn: f64,
    /// Series shear stiffness K^s [N/m].
    pub ks: f64,
    /// Friction coefficient [-].
    pub mu: f64,
    /// Normal dashpot coefficient [N s/m].
    pub cn: f64,
    /// Shear dashpot coefficient [N s/m].
    pub cs: f64,
    /// Effective radius R_A R_B / (R_A + R_B) (R for a wall) [m].
    pub r_eff: f64,
}

/// Series combination of two spring constants; a zero side gives zero.
#[inline(always)]
pub fn series(a: f64, b: f64) -> f64 {
    if a == b {
        return 0.5 * a;
    }
    let s = a + b;
    if s > 0.0 { a * b / s } else { 0.0 }
}

impl ContactConstants {
    /// Resolve from the two sides. `m_eff` gives m_A m_B / (m_A + m_B) (m for a wall) [kg]
    /// and `r_eff` gives R_A R_B / (R_A + R_B) [m]; each is evaluated only when the law
    /// needs it.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn resolve(
        law: &ContactLaw,
        kn_a: f64,
        kn_b: f64,
        ks_a: f64,
        ks_b: f64,
        mu: f64,
        m_eff: impl FnOnce() -> f64,
        r_eff: impl FnOnce() -> f64,
    ) -> Self {
        let kn = series(kn_a, kn_b);
        let ks = series(ks_a, ks_b);
        let (cn, cs) = match law.dashpot {
            Dashpot::None => (0.0, 0.0),
            Dashpot::Absolute { cn, cs } => (cn, cs),
            Dashpot::Critical { beta_n, beta_s } => {
                let m = m_eff();
                (
                    2.0 * beta_n * (m * kn).sqrt(),
                    2.0 * beta_s * (m * ks).sqrt(),
                )
            }
        };
        let r_eff = if law.rolling_mu > 0.0 { r_eff() } else { 0.0 };
        Self {
            kn,
            ks,
            mu,
            cn,
            cs,
            r_eff,
        }
    }
}

/// Relative motion at a contact point, B relative to A.
#[derive(Clone, Copy, Debug)]
pub struct ContactMotion {
    /// Unit normal from A to B.
    pub n: DVec3,
    /// Overlap U [m] (negative: a gap).
    pub overlap: f64,
    /// Velocity of B's material point at the contact minus A's [m/s].
    pub dv: DVec3,
    /// Spin of B minus spin of A [rad/s].
    pub dw: DVec3,
}

/// The result of one contact evaluation.
#[derive(Clone, Copy, Debug, Default)]
pub struct ContactForce {
    /// Total force on B (on A: the opposite) [N].
    pub f: DVec3,
    /// Pure moment on B that is not a lever arm of `f` (rolling resistance) [N m].
    pub m: DVec3,
    /// Normal force after clipping [N].
    pub fn_: f64,
    /// Energy dissipated this step by slip (shear and rolling) [J].
    pub slip_j: f64,
    /// Dashpot part of the force on B [N] (ENERGY only).
    pub f_damp: DVec3,
}

/// Evaluate one linear contact that is touching (overlap > 0, or a gap held by adhesion).
///
/// `rot` carries the stored vectors from the last contact plane to this one; `dt` [s] is the
/// increment of relative displacement (0 for a force evaluation that must not advance
/// history). `extra_normal` [N] is added to the spring force before clipping (adhesion
/// passes -F_a). `energy` asks for the dissipation figures.
#[inline(always)]
pub fn linear_contact<const ENERGY: bool>(
    h: &mut ContactHistory,
    k: &ContactConstants,
    law: &ContactLaw,
    cm: &ContactMotion,
    rot: &PlaneRotation,
    dt: f64,
    extra_normal: f64,
) -> ContactForce {
    let n = cm.n;
    let vn = cm.dv.dot(n);
    let vs = cm.dv - n * vn;

    // Normal: spring plus dashpot (vn > 0 is separation).
    let f_spring = k.kn * cm.overlap.max(0.0) + extra_normal;
    let f_dash_n = -k.cn * vn;
    let mut fn_total = f_spring + f_dash_n;
    if law.mode == DashpotMode::NoTension && fn_total < 0.0 && extra_normal >= 0.0 {
        fn_total = 0.0;
    }
    if law.mode == DashpotMode::NoTension && extra_normal < 0.0 {
        // With adhesion only the attraction may pull: the dashpot never adds tension.
        let floor = f_spring.min(0.0);
        if fn_total < floor {
            fn_total = floor;
        }
    }

    // Shear: rotate the stored force with the contact plane, then the increment.
    let fs_rot = rot.apply_in_plane(h.fs);
    let mut fs = fs_rot - vs * (k.ks * dt);
    let cap = k.mu * fn_total.max(0.0);
    let fs2 = fs.length_squared();
    let mut slip_j = 0.0;
    let sliding = fs2 > cap * cap;
    if sliding {
        let scale = if fs2 > 0.0 { cap / fs2.sqrt() } else { 0.0 };
        let fs_new = fs * scale;
        if ENERGY && k.ks > 0.0 {
            // Slip displacement = total increment minus the elastic part.
            let du = vs * dt;
            let du_el = -(fs_new - fs_rot) / k.ks;
            slip_j = -(0.5 * (fs_new + fs_rot)).dot(du - du_el);
        }
        fs = fs_new;
    }
    h.fs = fs;
    // The shear dashpot acts only while sticking, and never takes the total shear force
    // past the Coulomb limit.
    let fs_dash = if sliding {
        DVec3::ZERO
    } else {
        let d = -vs * k.cs;
        let tot = fs + d;
        let t2 = tot.length_squared();
        if t2 > cap * cap {
            tot * (cap / t2.sqrt()) - fs
        } else {
            d
        }
    };

    let mut m = DVec3::ZERO;
    if law.rolling_mu > 0.0 {
        let kr = k.ks * k.r_eff * k.r_eff;
        let dtheta = tangential(cm.dw, n) * dt;
        let mr_rot = rot.apply_in_plane(h.mr);
        let mut mr = mr_rot - dtheta * kr;
        let cap_r = law.rolling_mu * k.r_eff * fn_total.max(0.0);
        let mr2 = mr.length_squared();
        if mr2 > cap_r * cap_r {
            let mr_new = mr * if mr2 > 0.0 { cap_r / mr2.sqrt() } else { 0.0 };
            if ENERGY && kr > 0.0 {
                let dth_el = -(mr_new - mr_rot) / kr;
                slip_j += -(0.5 * (mr_new + mr_rot)).dot(dtheta - dth_el);
            }
            mr = mr_new;
        }
        h.mr = mr;
        m = mr;
    }

    ContactForce {
        f: n * fn_total + fs + fs_dash,
        m,
        fn_: fn_total,
        slip_j,
        f_damp: if ENERGY {
            n * (fn_total - f_spring) + fs_dash
        } else {
            DVec3::ZERO
        },
    }
}
