//! Objectivity of the stored shear vectors (physics.md, "Linear contact": the stored shear
//! force, and a bond's shear force and bending moment, are rotated with the contact plane in
//! two exact steps and keep their magnitude).
//!
//! Kernel level: a loaded pair (a contact, or a parallel bond) is turned rigidly by 360 deg
//! about its centre, once about the contact normal and once about an axis in the contact
//! plane, by calling `pair_interaction` each step with the rigidly rotated positions, the
//! velocities v = w x r of the rigid rotation and spins w. A rigid motion has no relative
//! motion at the contact, so the stored vectors must turn with the pair:
//! - |F_s| (and for the bond |M_s|, M_n, F_n) constant to 1e-9 relative at every step;
//! - at every step the stored vectors equal the start vectors turned by the same rotation
//!   (1e-9 relative), hence after one turn they are back at their start vectors;
//! - after one turn the force the kernel returns is its start vector (1e-9 relative).
//!
//! Tolerance: 1e-9 relative (the task's figure); the exact rotations should stay near 1e-13.
//! One turn takes 3600 steps.

use glam::{DQuat, DVec3};
use soilbin::engine::balls::BallMaterial;
use soilbin::engine::neighbor::PairState;
use soilbin::engine::pair_kernel::{PairBalls, PairDissipation, PairForce, pair_interaction};
use soilbin::engine::*;
use std::f64::consts::PI;

const R: f64 = 0.01; // [m]
const RHO: f64 = 2650.0; // [kg/m^3]
const K_BALL: f64 = 1e4; // [N/m]
const DT: f64 = 1e-5; // [s]
/// Steps per full turn.
const TURN_STEPS: usize = 3600;
/// Relative tolerance.
const TOL: f64 = 1e-9;

fn material() -> BallMaterial {
    let m = RHO * 4.0 / 3.0 * PI * R.powi(3);
    BallMaterial {
        kn: K_BALL,
        ks: K_BALL,
        mu: 0.5,
        mass: m,
        inertia: 0.4 * m * R * R,
    }
}

/// The state of one pair: positions, the kernel's history, an optional bond.
struct Pair {
    xi: DVec3,
    xj: DVec3,
    st: PairState,
    bond: Option<ParallelBond>,
    mat: BallMaterial,
    law: ContactLaw,
}

impl Pair {
    /// Centres `d` apart along a generic direction.
    fn new(d: f64, bond: Option<BondProps>) -> Pair {
        let n = DVec3::new(2.0, 3.0, 6.0) / 7.0;
        let c = DVec3::new(0.1, -0.2, 0.3);
        Pair {
            xi: c - 0.5 * d * n,
            xj: c + 0.5 * d * n,
            st: PairState::default(),
            bond: bond.map(|p| ParallelBond::new(0, 1, R, R, p)),
            mat: material(),
            law: ContactLaw::default(),
        }
    }

    fn normal(&self) -> DVec3 {
        (self.xj - self.xi).normalize()
    }

    /// One kernel call with the given velocities and spins; positions are advanced by the
    /// velocities over dt first (as the engine's drift does).
    fn step(&mut self, vi: DVec3, vj: DVec3, wi: DVec3, wj: DVec3) -> PairForce {
        self.xi += vi * DT;
        self.xj += vj * DT;
        self.eval(vi, vj, wi, wj)
    }

    /// One kernel call at the current positions.
    fn eval(&mut self, vi: DVec3, vj: DVec3, wi: DVec3, wj: DVec3) -> PairForce {
        let b = PairBalls {
            xi: self.xi,
            xj: self.xj,
            vi,
            vj,
            wi,
            wj,
            ri: R,
            rj: R,
            mi: &self.mat,
            mj: &self.mat,
        };
        let mut diss = PairDissipation::default();
        let (f, brk) = pair_interaction::<false>(
            &mut self.st,
            self.bond.as_mut(),
            None,
            &b,
            &self.law,
            DT,
            &mut diss,
        );
        assert!(brk.is_none(), "the bond must not break");
        f
    }
}

/// What is compared during the turn.
#[derive(Clone, Copy, Debug)]
struct Snapshot {
    /// Stored shear vector (contact history, or the bond's F_s).
    fs: DVec3,
    /// Bond bending moment (zero without a bond).
    ms: DVec3,
    /// Bond twist moment.
    mn: f64,
    /// Bond normal force.
    fn_: f64,
    /// Tangential part of the force the kernel returned.
    f_s: DVec3,
    /// The force the kernel returned.
    f: DVec3,
}

fn snapshot(p: &Pair, f: &PairForce) -> Snapshot {
    let n = p.normal();
    let (fs, ms, mn, fn_) = match &p.bond {
        Some(b) => (b.fs, b.ms, b.mn, b.fn_),
        None => (p.st.hist.fs, DVec3::ZERO, 0.0, 0.0),
    };
    Snapshot {
        fs,
        ms,
        mn,
        fn_,
        f_s: f.f - n * n.dot(f.f),
        f: f.f,
    }
}

fn check_vec(what: &str, step: usize, got: DVec3, want: DVec3) {
    let scale = want.length();
    assert!(scale > 0.0, "{what}: start vector is zero");
    let e_len = (got.length() - scale).abs() / scale;
    let e_vec = (got - want).length() / scale;
    assert!(
        e_len <= TOL,
        "{what}, step {step}: |v| = {:.15e}, start {scale:.15e}, rel. {e_len:.2e}",
        got.length()
    );
    assert!(
        e_vec <= TOL,
        "{what}, step {step}: {got:?}, rigidly turned start {want:?}, rel. {e_vec:.2e}"
    );
}

fn check_scalar(what: &str, step: usize, got: f64, want: f64) {
    let e = (got - want).abs() / want.abs();
    assert!(
        e <= TOL,
        "{what}, step {step}: {got:.15e}, start {want:.15e}, rel. {e:.2e}"
    );
}

/// Turn the pair rigidly by 360 deg about `axis` (unit) through its centre, checking the
/// stored and returned vectors at every step. Returns the largest relative deviation of the
/// stored quantities from the rigidly turned start, and that of the returned force after the
/// turn.
fn turn(p: &mut Pair, start: Snapshot, axis: DVec3) -> (f64, f64) {
    let c = 0.5 * (p.xi + p.xj);
    let (ri0, rj0) = (p.xi - c, p.xj - c);
    let rate = 2.0 * PI / (TURN_STEPS as f64 * DT);
    let w = axis * rate;
    let mut worst: f64 = 0.0;
    let mut last = start;
    for k in 1..=TURN_STEPS {
        let q = DQuat::from_axis_angle(axis, rate * DT * k as f64);
        // Positions of the rigid motion at the new time; v = w x r, spins w.
        p.xi = c + q * ri0;
        p.xj = c + q * rj0;
        let (vi, vj) = (w.cross(p.xi - c), w.cross(p.xj - c));
        let f = p.eval(vi, vj, w, w);
        let s = snapshot(p, &f);
        check_vec("stored F_s", k, s.fs, q * start.fs);
        check_vec("returned F_s", k, s.f_s, q * start.f_s);
        worst = worst.max((s.fs - q * start.fs).length() / start.fs.length());
        if p.bond.is_some() {
            worst = worst
                .max((s.ms - q * start.ms).length() / start.ms.length())
                .max((s.mn - start.mn).abs() / start.mn.abs())
                .max((s.fn_ - start.fn_).abs() / start.fn_.abs());
            check_vec("bond M_s", k, s.ms, q * start.ms);
            check_scalar("bond M_n", k, s.mn, start.mn);
            check_scalar("bond F_n", k, s.fn_, start.fn_);
        }
        last = s;
    }
    // Back where it started.
    check_vec("stored F_s after one turn", TURN_STEPS, last.fs, start.fs);
    check_vec("returned force after one turn", TURN_STEPS, last.f, start.f);
    if p.bond.is_some() {
        check_vec("bond M_s after one turn", TURN_STEPS, last.ms, start.ms);
    }
    let back = (last.f - start.f).length() / start.f.length();
    (worst, back)
}

/// A contact of two balls overlapping by 0.1 mm, with a shear force built by sliding ball j
/// tangentially (in two directions, so the stored force has a generic direction).
fn loaded_contact() -> (Pair, Snapshot) {
    let mut p = Pair::new(2.0 * R - 1e-4, None);
    let n = p.normal();
    let (t1, t2) = n.any_orthonormal_pair();
    let z = DVec3::ZERO;
    let mut f = p.eval(z, z, z, z);
    for _ in 0..100 {
        f = p.step(z, 0.01 * t1, z, z);
    }
    for _ in 0..100 {
        f = p.step(z, -0.006 * t2, z, z);
    }
    let s = snapshot(&p, &f);
    // |F_s| = K^s 100 dt |(0.01 t1 - 0.006 t2)| ~ 0.058 N below mu F_n = 0.25 N: no slip.
    assert!(s.fs.length() > 0.05 && s.fs.length() < 0.5 * 0.5 * K_BALL * 1e-4);
    (p, s)
}

/// A parallel bond across a 0.1 mm gap loaded in tension, shear, bending and twist.
fn loaded_bond() -> (Pair, Snapshot) {
    let props = BondProps {
        kn: 5e7,
        ks: 3e7,
        tensile: 1e12,
        shear: 1e12,
        radius_mult: 0.5,
    };
    let mut p = Pair::new(2.0 * R + 1e-4, Some(props));
    let n = p.normal();
    let (t1, t2) = n.any_orthonormal_pair();
    let z = DVec3::ZERO;
    let mut f = p.eval(z, z, z, z);
    // Tension and shear: move j away and sideways.
    for _ in 0..100 {
        f = p.step(z, 0.002 * n + 0.01 * t1 - 0.004 * t2, z, z);
    }
    // Bending about a generic in-plane axis, and twist: opposite spins, centres fixed.
    let wb = 0.3 * (0.6 * t1 + 0.8 * t2);
    let wt = 0.2 * n;
    for _ in 0..100 {
        f = p.step(z, z, -0.5 * (wb + wt), 0.5 * (wb + wt));
    }
    let s = snapshot(&p, &f);
    let b = p.bond.unwrap();
    assert!(
        p.xj.distance(p.xi) > 2.0 * R,
        "no contact: the force is the bond's"
    );
    assert!(b.fs.length() > 0.0 && b.ms.length() > 0.0 && b.mn != 0.0 && b.fn_ < 0.0);
    // The bending moment is not parallel to the shear force (a generic load).
    assert!(b.ms.normalize().cross(b.fs.normalize()).length() > 0.1);
    (p, s)
}

fn in_plane_axis(n: DVec3) -> DVec3 {
    let a = DVec3::new(1.0, -1.0, 0.5);
    (a - n * n.dot(a)).normalize()
}

#[test]
fn contact_shear_force_invariant_under_rigid_turn_about_normal() {
    let (mut p, s) = loaded_contact();
    let axis = p.normal();
    let (worst, back) = turn(&mut p, s, axis);
    eprintln!("contact, about n: worst stored deviation {worst:.2e}, after one turn {back:.2e}");
}

#[test]
fn contact_shear_force_invariant_under_rigid_turn_about_in_plane_axis() {
    let (mut p, s) = loaded_contact();
    let axis = in_plane_axis(p.normal());
    let (worst, back) = turn(&mut p, s, axis);
    eprintln!("contact, in-plane: worst stored deviation {worst:.2e}, after one turn {back:.2e}");
}

#[test]
fn bond_shear_force_and_moments_invariant_under_rigid_turn_about_normal() {
    let (mut p, s) = loaded_bond();
    let axis = p.normal();
    let (worst, back) = turn(&mut p, s, axis);
    eprintln!("bond, about n: worst stored deviation {worst:.2e}, after one turn {back:.2e}");
}

#[test]
fn bond_shear_force_and_moments_invariant_under_rigid_turn_about_in_plane_axis() {
    let (mut p, s) = loaded_bond();
    let axis = in_plane_axis(p.normal());
    let (worst, back) = turn(&mut p, s, axis);
    eprintln!("bond, in-plane: worst stored deviation {worst:.2e}, after one turn {back:.2e}");
}
