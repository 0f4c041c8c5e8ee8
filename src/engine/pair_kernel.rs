//! The ball-ball interaction of one pair: linear contact, parallel or contact bond.

use super::balls::BallMaterial;
use super::contact::{ContactConstants, ContactHistory, ContactMotion, linear_contact};
use super::math::PlaneRotation;
use super::neighbor::PairState;
use super::parallel_bond::{BreakMode, ContactBondProps, ParallelBond};
use super::params::ContactLaw;
use glam::DVec3;

/// What one pair contributes to its two balls in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairForce {
    /// Force on ball j (ball i gets the opposite) [N].
    pub f: DVec3,
    /// Moment on ball i [N m].
    pub ti: DVec3,
    /// Moment on ball j [N m].
    pub tj: DVec3,
}

/// Energy dissipated by one pair in one step [J].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairDissipation {
    /// By slip.
    pub slip: f64,
    /// Dashpot part of the force on j [N]; its loss is taken with the whole-step velocities.
    pub fd: DVec3,
    /// Normal of the contact.
    pub n: DVec3,
    /// Lever from i to the contact point [m].
    pub li: f64,
    /// Lever from j to the contact point [m].
    pub lj: f64,
}

/// The data of the two balls of a pair.
pub struct PairBalls<'a> {
    /// Centre of i [m].
    pub xi: DVec3,
    /// Centre of j, image shift included [m].
    pub xj: DVec3,
    /// Velocities [m/s].
    pub vi: DVec3,
    /// Velocity of j.
    pub vj: DVec3,
    /// Spins [rad/s].
    pub wi: DVec3,
    /// Spin of j.
    pub wj: DVec3,
    /// Radii [m].
    pub ri: f64,
    /// Radius of j.
    pub rj: f64,
    /// Materials.
    pub mi: &'a BallMaterial,
    /// Material of j.
    pub mj: &'a BallMaterial,
}

/// Evaluate one pair. Returns the contribution and, if a bond broke, its mode.
///
/// `bond` is the pair's bond (parallel, or a contact bond when `contact_bond` is set).
#[inline(always)]
pub fn pair_interaction<const ENERGY: bool>(
    st: &mut PairState,
    mut bond: Option<&mut ParallelBond>,
    contact_bond: Option<ContactBondProps>,
    b: &PairBalls,
    law: &ContactLaw,
    dt: f64,
    diss: &mut PairDissipation,
) -> (PairForce, Option<BreakMode>) {
    let d = b.xj - b.xi;
    let dist2 = d.length_squared();
    let sum_r = b.ri + b.rj;
    let bond_intact = bond.as_ref().is_some_and(|bd| bd.broken.is_none());
    if dist2 >= sum_r * sum_r && !bond_intact {
        if st.n_prev != DVec3::ZERO {
            *st = PairState::default();
        }
        return (PairForce::default(), None);
    }
    let dist = dist2.sqrt();
    let n = if dist > 0.0 {
        d * (1.0 / dist)
    } else {
        DVec3::Z
    };
    let overlap = sum_r - dist;
    let li = b.ri - 0.5 * overlap;
    let lj = b.rj - 0.5 * overlap;
    // v_j - w_j x (l_j n) - v_i - w_i x (l_i n), with one cross product.
    let dv = b.vj - b.vi - (b.wi * li + b.wj * lj).cross(n);
    let cm = ContactMotion {
        n,
        overlap,
        dv,
        dw: b.wj - b.wi,
    };
    let rot = if st.n_prev == DVec3::ZERO {
        PlaneRotation::identity(n)
    } else {
        PlaneRotation::new(st.n_prev, n, 0.5 * (b.wi + b.wj).dot(n) * dt)
    };
    st.n_prev = n;

    let mut f = DVec3::ZERO;
    let mut m = DVec3::ZERO;
    let mut broke = None;
    // The contact bond's strengths, while it holds.
    let cb = contact_bond.filter(|_| bond_intact);
    let cb_intact = cb.is_some();
    if overlap > 0.0 || cb_intact {
        let mass_sum = b.mi.mass + b.mj.mass;
        let k = ContactConstants::resolve(
            law,
            b.mi.kn,
            b.mj.kn,
            b.mi.ks,
            b.mj.ks,
            b.mi.mu.min(b.mj.mu),
            || b.mi.mass * b.mj.mass / mass_sum,
            || b.ri * b.rj / sum_r,
        );
        if let Some(props) = cb {
            // Contact bond: elastic in tension and shear, no slip, until its strengths.
            let vn = cm.dv.dot(n);
            let vs = cm.dv - n * vn;
            let fn_ = k.kn * overlap;
            let fs = rot.apply_in_plane(st.hist.fs) - vs * (k.ks * dt);
            if -fn_ >= props.tensile_n {
                broke = Some(BreakMode::Tension);
            } else if fs.length() >= props.shear_n {
                broke = Some(BreakMode::Shear);
            }
            if let (Some(mode), Some(bd)) = (broke, bond.as_deref_mut()) {
                bd.broken = Some(mode);
                st.hist.fs = DVec3::ZERO;
            } else {
                st.hist.fs = fs;
                f = n * fn_ + fs;
            }
        } else if overlap > 0.0 {
            let cf = linear_contact::<ENERGY>(&mut st.hist, &k, law, &cm, &rot, dt, 0.0);
            f = cf.f;
            m = cf.m;
            if ENERGY {
                diss.slip += cf.slip_j;
                diss.fd = cf.f_damp;
                diss.n = n;
                diss.li = li;
                diss.lj = lj;
            }
        }
        if contact_bond.is_none()
            && bond_intact
            && let Some(bd) = bond
        {
            let (fb, mb, mode) = bd.update(n, cm.dv, cm.dw, &rot, dt);
            f += fb;
            m += mb;
            broke = mode;
        }
    } else {
        st.hist = ContactHistory::default();
        if let (true, Some(bd)) = (bond_intact, bond) {
            let (fb, mb, mode) = bd.update(n, cm.dv, cm.dw, &rot, dt);
            f += fb;
            m += mb;
            broke = mode;
        }
    }
    // Moments about the ball centres: lever to the contact point plus the pure moment.
    let nf = n.cross(f);
    let ti = -li * nf - m;
    let tj = -lj * nf + m;
    (PairForce { f, ti, tj }, broke)
}
