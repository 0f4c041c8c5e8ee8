//! One parallel bond (Potyondy & Cundall 2004) between two balls, loaded quasi-statically by
//! prescribing the balls' motion in a full `World`, checked against the closed forms of
//! physics.md ("Parallel bond"):
//!
//! - stiffness laws dF_n = -kn_bar A dU_n, dF_s = -ks_bar A dU_s, dM_n = -ks_bar J dtheta_n,
//!   dM_s = -kn_bar I dtheta_s;
//! - break loads: tension sigma_bar A, shear tau_bar A, bending sigma_bar I / R_bar, twist
//!   tau_bar J / R_bar, tension plus bending F/A + M R_bar / I = sigma_bar, compression plus
//!   bending M = (sigma_bar + F_c / A) I / R_bar;
//! - the break record (mode, step, position) and a bond that carries nothing afterwards.
//!
//! Tolerance: 0.5 % relative on every closed form (the task's figure). Each load takes
//! about 2000 steps to failure, so one step adds 0.05 % of the break load and the last intact
//! state lies within 0.05 % below the strength.
//!
//! How the motion is prescribed: before every step the velocity (spin) of each ball is set to
//! `target - F h / m` (`target - T h / I`), h = dt / 2, with F, T the forces of the last
//! evaluation. The engine's first half-kick then yields exactly the target velocity, which
//! drives both the drift of the position and the bond increments of that step. Ball i gets
//! a zero target velocity and stays where it is; gravity is off.

use glam::DVec3;
use soilbin::engine::*;
use std::f64::consts::PI;

const R: f64 = 0.01; // ball radius [m]
const RHO: f64 = 2650.0; // [kg/m^3]
const K_BALL: f64 = 1e4; // ball kn = ks [N/m]
const KN_BAR: f64 = 5e7; // [Pa/m]
const KS_BAR: f64 = 3e7; // [Pa/m], different from KN_BAR so that a swap shows
const SIGMA_BAR: f64 = 3761.0; // [Pa] (the study's c cot(phi))
const TAU_BAR: f64 = 2000.0; // [Pa] (the study's c)
const LAMBDA: f64 = 0.5;
const DT: f64 = 1e-5; // [s]
/// Steps a load takes to reach its break value.
const STEPS_TO_BREAK: f64 = 2000.0;
/// Relative tolerance on every closed form.
const TOL: f64 = 5e-3;

const R_BAR: f64 = LAMBDA * R;
fn area() -> f64 {
    PI * R_BAR * R_BAR
}
fn inertia() -> f64 {
    0.25 * PI * R_BAR.powi(4)
}
fn polar() -> f64 {
    0.5 * PI * R_BAR.powi(4)
}

fn rel(measured: f64, expected: f64) -> f64 {
    (measured - expected).abs() / expected.abs()
}

fn assert_rel(what: &str, measured: f64, expected: f64, tol: f64) {
    let e = rel(measured, expected);
    eprintln!("{what}: measured {measured:.6e}, expected {expected:.6e}, rel. error {e:.2e}");
    assert!(
        e <= tol,
        "{what}: measured {measured:.6e}, expected {expected:.6e}, rel. error {e:.3e} > {tol:.1e}"
    );
}

fn assert_vec_rel(what: &str, measured: DVec3, expected: DVec3, tol: f64) {
    let e = (measured - expected).length() / expected.length();
    eprintln!(
        "{what}: |measured| {:.6e}, |expected| {:.6e}, rel. error {e:.2e}",
        measured.length(),
        expected.length()
    );
    assert!(
        e <= tol,
        "{what}: measured {measured:?}, expected {expected:?}, rel. error {e:.3e} > {tol:.1e}"
    );
}

/// Two balls with one parallel bond; the normal is a generic direction.
struct Rig {
    w: World,
    /// Normal from ball 0 (i) to ball 1 (j) at installation.
    n: DVec3,
    /// A unit vector in the bond plane.
    t: DVec3,
    /// Centre distance at installation [m].
    d0: f64,
    xi0: DVec3,
    xj0: DVec3,
}

impl Rig {
    /// Balls of radius R whose surfaces are `gap` apart.
    fn new(gap: f64) -> Rig {
        let n = DVec3::new(2.0, 3.0, 6.0) / 7.0;
        let (t, _) = n.any_orthonormal_pair();
        let d0 = 2.0 * R + gap;
        let xi0 = DVec3::new(0.05, -0.02, 0.1);
        let xj0 = xi0 + n * d0;
        let params = SimParams {
            gravity: DVec3::ZERO,
            time_step: TimeStep::Fixed(DT),
            ..SimParams::default()
        };
        let balls = [
            BallSpec::new(xi0, R, RHO, K_BALL, K_BALL, 0.5),
            BallSpec::new(xj0, R, RHO, K_BALL, K_BALL, 0.5),
        ];
        let mut w = World::new(params, &balls, vec![], None).unwrap();
        w.install_parallel_bonds(2.0 * gap + 1e-6, |_| BondProps {
            kn: KN_BAR,
            ks: KS_BAR,
            tensile: SIGMA_BAR,
            shear: TAU_BAR,
            radius_mult: LAMBDA,
        });
        assert_eq!(w.bonds.len(), 1, "one bond installed");
        assert_eq!((w.bonds[0].i, w.bonds[0].j), (0, 1));
        assert!((w.bonds[0].radius - R_BAR).abs() < 1e-15);
        assert_eq!(w.dt_info.dt, DT);
        Rig {
            w,
            n,
            t,
            d0,
            xi0,
            xj0,
        }
    }

    /// One step with ball i at rest (spinning at `wi`) and ball j moving at `vj`, spinning at
    /// `wj`. Returns the break recorded in this step, if any.
    fn drive(&mut self, vj: DVec3, wi: DVec3, wj: DVec3) -> Option<BondBreak> {
        let h = 0.5 * self.w.dt_info.dt;
        let b = &mut self.w.balls;
        for (k, v, om) in [(0usize, DVec3::ZERO, wi), (1usize, vj, wj)] {
            let m = b.mat[k];
            b.vel[k] = v - b.force[k] * (h / m.mass);
            b.omega[k] = om - b.torque[k] * (h / m.inertia);
        }
        let nb = self.w.breaks.len();
        self.w.step().unwrap();
        assert_eq!(self.w.balls.pos[0], self.xi0, "ball i must stay put");
        assert!(self.w.breaks.len() <= nb + 1);
        self.w.breaks.get(nb).copied()
    }

    /// Drive `steps` steps without a break.
    fn hold(&mut self, steps: usize, vj: DVec3, wi: DVec3, wj: DVec3) {
        for k in 0..steps {
            if let Some(b) = self.drive(vj, wi, wj) {
                panic!("bond broke early, in loading step {k}: {b:?}");
            }
        }
    }

    /// Drive until the bond breaks. Returns the bond's last intact state, the break and the
    /// number of steps this loading took.
    fn drive_to_break(
        &mut self,
        vj: DVec3,
        wi: DVec3,
        wj: DVec3,
    ) -> (ParallelBond, BondBreak, usize) {
        let mut last = self.w.bonds[0];
        for k in 1..=(3 * STEPS_TO_BREAK as usize) {
            let step_before = self.w.step;
            if let Some(b) = self.drive(vj, wi, wj) {
                self.check_record(&b, step_before);
                return (last, b, k);
            }
            last = self.w.bonds[0];
        }
        panic!("bond did not break; last state {last:?}");
    }

    /// The break record: bond 0, the bond flagged, the balls' midpoint then. (The step
    /// number is checked in `break_is_recorded_...` only, so that the other tests report the
    /// break loads independently of it.)
    fn check_record(&self, b: &BondBreak, step_before: u64) {
        assert_eq!(b.bond, 0);
        assert_eq!(self.w.breaks.len(), 1, "exactly one break recorded");
        assert_eq!(
            self.w.bonds[0].broken,
            Some(b.mode),
            "bond flagged with its mode"
        );
        assert_eq!(self.w.intact_bonds(), 0);
        assert_eq!(self.w.step, step_before + 1);
        let mid = 0.5 * (self.w.balls.pos[0] + self.w.balls.pos[1]);
        assert!(
            (b.position - mid).length() <= 1e-12,
            "break position {:?} vs midpoint {:?}",
            b.position,
            mid
        );
    }

    /// After the break: keep driving the same way for 200 steps; the balls must feel only the
    /// linear contact (nothing when they do not overlap) and the bond no longer changes.
    fn check_carries_nothing(&mut self, vj: DVec3, wi: DVec3, wj: DVec3) {
        let frozen = self.w.bonds[0];
        assert_eq!(frozen.strain_energy(), 0.0, "broken bond stores no energy");
        assert_eq!(
            frozen.stiffness_terms(),
            (0.0, 0.0),
            "broken bond has no stiffness"
        );
        for _ in 0..200 {
            assert!(
                self.drive(vj, wi, wj).is_none(),
                "a broken bond broke again"
            );
            let (xi, xj) = (self.w.balls.pos[0], self.w.balls.pos[1]);
            let d = xj - xi;
            let n = d.normalize();
            let overlap = 2.0 * R - d.length();
            // Series K^n = K_BALL / 2 of two equal balls; no shear motion at the contact in
            // any loading used here after the break, so only the normal spring remains.
            let fc = if overlap > 0.0 {
                0.5 * K_BALL * overlap
            } else {
                0.0
            };
            let f_on_j = self.w.balls.force[1];
            let f_on_i = self.w.balls.force[0];
            let scale = 1e-9 * (fc + 1e-6);
            assert!(
                (f_on_j - n * fc).length() <= scale && (f_on_i + n * fc).length() <= scale,
                "after the break: force on j {f_on_j:?}, on i {f_on_i:?}, contact alone {:?}",
                n * fc
            );
            let tq = self.w.balls.torque[0]
                .length()
                .max(self.w.balls.torque[1].length());
            assert!(
                tq <= 1e-9 * (fc * R + 1e-8),
                "after the break: torque {tq:e} N m"
            );
        }
        let b = self.w.bonds[0];
        assert_eq!(b.broken, frozen.broken);
        assert_eq!(
            (b.fn_, b.fs, b.mn, b.ms),
            (frozen.fn_, frozen.fs, frozen.mn, frozen.ms)
        );
        assert_eq!(self.w.breaks.len(), 1);
    }
}

/// The constant rate that covers `amount` (a displacement or an angle) in `steps` steps.
fn rate(amount: f64, steps: f64) -> f64 {
    amount / (steps * DT)
}

// ---------------------------------------------------------------------------------------
// Stiffness laws (0.5 %), read at 25, 50 and 75 % of the break load.

#[test]
fn stiffness_normal_force_is_kn_bar_a_du_n() {
    let mut r = Rig::new(2e-4);
    let v = rate(SIGMA_BAR / KN_BAR, STEPS_TO_BREAK);
    for _ in 0..3 {
        r.hold(500, r.n * v, DVec3::ZERO, DVec3::ZERO);
        let b = r.w.bonds[0];
        let du_n = (r.w.balls.pos[1] - r.w.balls.pos[0]).length() - r.d0;
        assert!(du_n > 0.0);
        // F_n = -kn_bar A dU_n with F_n > 0 in compression.
        assert_rel("F_n", b.fn_, -KN_BAR * area() * du_n, TOL);
        assert!(b.fs.length() <= 1e-9 * b.fn_.abs() && b.ms.length() == 0.0 && b.mn == 0.0);
    }
}

#[test]
fn stiffness_shear_force_is_ks_bar_a_du_s() {
    let mut r = Rig::new(2e-4);
    let v = rate(TAU_BAR / KS_BAR, STEPS_TO_BREAK);
    for _ in 0..3 {
        r.hold(500, r.t * v, DVec3::ZERO, DVec3::ZERO);
        let b = r.w.bonds[0];
        let (xi, xj) = (r.w.balls.pos[0], r.w.balls.pos[1]);
        let n = (xj - xi).normalize();
        let du = (xj - r.xj0) - (xi - r.xi0);
        let du_s = du - n * du.dot(n);
        // F_s = -ks_bar A dU_s (on ball j).
        assert_vec_rel("F_s", b.fs, -KS_BAR * area() * du_s, TOL);
        assert!(
            b.fs.dot(n).abs() <= 1e-12 * b.fs.length(),
            "F_s lies in the bond plane"
        );
    }
}

#[test]
fn stiffness_twist_moment_is_ks_bar_j_dtheta_n() {
    let mut r = Rig::new(2e-4);
    let w = rate(TAU_BAR / (KS_BAR * R_BAR), STEPS_TO_BREAK);
    let (wi, wj) = (-0.5 * w * r.n, 0.5 * w * r.n);
    let mut theta_n = 0.0;
    for _ in 0..3 {
        r.hold(500, DVec3::ZERO, wi, wj);
        theta_n += 500.0 * (wj - wi).dot(r.n) * DT;
        let b = r.w.bonds[0];
        assert_rel("M_n", b.mn, -KS_BAR * polar() * theta_n, TOL);
        assert!(b.ms.length() <= 1e-9 * b.mn.abs() && b.fs.length() <= 1e-12);
    }
}

#[test]
fn stiffness_bending_moment_is_kn_bar_i_dtheta_s() {
    let mut r = Rig::new(2e-4);
    let w = rate(SIGMA_BAR / (KN_BAR * R_BAR), STEPS_TO_BREAK);
    let (wi, wj) = (-0.5 * w * r.t, 0.5 * w * r.t);
    let mut theta_s = DVec3::ZERO;
    for _ in 0..3 {
        r.hold(500, DVec3::ZERO, wi, wj);
        theta_s += 500.0 * (wj - wi) * DT;
        let b = r.w.bonds[0];
        assert_vec_rel("M_s", b.ms, -KN_BAR * inertia() * theta_s, TOL);
        assert!(b.mn.abs() <= 1e-9 * b.ms.length() && b.fs.length() <= 1e-12);
    }
}

// ---------------------------------------------------------------------------------------
// Break loads (0.5 %).

#[test]
fn pure_tension_breaks_at_sigma_bar_area() {
    let mut r = Rig::new(2e-4);
    let vj = r.n * rate(SIGMA_BAR / KN_BAR, STEPS_TO_BREAK);
    let (last, brk, steps) = r.drive_to_break(vj, DVec3::ZERO, DVec3::ZERO);
    assert!(steps >= 1000, "{steps} steps to failure");
    assert_eq!(brk.mode, BreakMode::Tension);
    assert_rel("tensile force at break", -last.fn_, SIGMA_BAR * area(), TOL);
    r.check_carries_nothing(vj, DVec3::ZERO, DVec3::ZERO);
}

#[test]
fn pure_shear_breaks_at_tau_bar_area() {
    let mut r = Rig::new(2e-4);
    let vj = r.t * rate(TAU_BAR / KS_BAR, STEPS_TO_BREAK);
    let (last, brk, steps) = r.drive_to_break(vj, DVec3::ZERO, DVec3::ZERO);
    assert!(steps >= 1000, "{steps} steps to failure");
    assert_eq!(brk.mode, BreakMode::Shear);
    assert_rel(
        "shear force at break",
        last.fs.length(),
        TAU_BAR * area(),
        TOL,
    );
    assert!(
        last.sigma_max() < 0.01 * SIGMA_BAR,
        "shear loading stays nearly tension-free"
    );
    r.check_carries_nothing(vj, DVec3::ZERO, DVec3::ZERO);
}

#[test]
fn pure_bending_breaks_at_sigma_bar_i_over_r_bar() {
    let mut r = Rig::new(2e-4);
    let w = rate(SIGMA_BAR / (KN_BAR * R_BAR), STEPS_TO_BREAK);
    let (wi, wj) = (-0.5 * w * r.t, 0.5 * w * r.t);
    let (last, brk, steps) = r.drive_to_break(DVec3::ZERO, wi, wj);
    assert!(steps >= 1000, "{steps} steps to failure");
    assert_eq!(brk.mode, BreakMode::Tension);
    assert_rel(
        "bending moment at break",
        last.ms.length(),
        SIGMA_BAR * inertia() / R_BAR,
        TOL,
    );
    assert!(last.fn_.abs() <= 1e-9 * SIGMA_BAR * area());
    r.check_carries_nothing(DVec3::ZERO, wi, wj);
}

#[test]
fn pure_twist_breaks_at_tau_bar_j_over_r_bar() {
    let mut r = Rig::new(2e-4);
    let w = rate(TAU_BAR / (KS_BAR * R_BAR), STEPS_TO_BREAK);
    let (wi, wj) = (-0.5 * w * r.n, 0.5 * w * r.n);
    let (last, brk, steps) = r.drive_to_break(DVec3::ZERO, wi, wj);
    assert!(steps >= 1000, "{steps} steps to failure");
    assert_eq!(brk.mode, BreakMode::Shear);
    assert_rel(
        "twist moment at break",
        last.mn.abs(),
        TAU_BAR * polar() / R_BAR,
        TOL,
    );
    r.check_carries_nothing(DVec3::ZERO, wi, wj);
}

#[test]
fn tension_plus_bending_breaks_at_f_over_a_plus_m_r_over_i_equal_sigma_bar() {
    let mut r = Rig::new(2e-4);
    // Phase 1: pull to half the tensile strength in 1000 steps, then hold the stretch.
    let stretch = 0.5 * SIGMA_BAR / KN_BAR;
    r.hold(1000, r.n * rate(stretch, 1000.0), DVec3::ZERO, DVec3::ZERO);
    let f_t = -r.w.bonds[0].fn_;
    assert_rel("pre-tension", f_t, KN_BAR * area() * stretch, TOL);
    // Phase 2: bend to failure (closed form: the remaining half of sigma_bar).
    let m_expected = (SIGMA_BAR - f_t / area()) * inertia() / R_BAR;
    let w = rate(m_expected / (KN_BAR * inertia()), STEPS_TO_BREAK);
    let (wi, wj) = (-0.5 * w * r.t, 0.5 * w * r.t);
    let (last, brk, steps) = r.drive_to_break(DVec3::ZERO, wi, wj);
    assert!(steps >= 1000, "{steps} steps to failure");
    assert_eq!(brk.mode, BreakMode::Tension);
    let f = -last.fn_;
    let m = last.ms.length();
    assert_rel("tension held while bending", f, f_t, 1e-9);
    assert_rel(
        "F/A + M R_bar / I at break",
        f / area() + m * R_BAR / inertia(),
        SIGMA_BAR,
        TOL,
    );
    assert_rel("bending moment at break", m, m_expected, TOL);
    r.check_carries_nothing(DVec3::ZERO, wi, wj);
}

#[test]
fn compressed_bond_bends_to_failure_at_sigma_bar_plus_fc_over_a() {
    // The balls start 10 um apart and are pushed 37.6 um together, so the linear contact
    // carries a force of the same order as the bond's: the bond's own state must exclude it.
    let mut r = Rig::new(1e-5);
    let squeeze = 0.5 * SIGMA_BAR / KN_BAR;
    r.hold(1000, -r.n * rate(squeeze, 1000.0), DVec3::ZERO, DVec3::ZERO);
    let f_c = r.w.bonds[0].fn_;
    let overlap = 2.0 * R - (r.w.balls.pos[1] - r.w.balls.pos[0]).length();
    assert!(overlap > 1e-5, "the balls overlap: {overlap:e} m");
    assert_rel("bond compression", f_c, KN_BAR * area() * squeeze, TOL);
    let m_expected = (SIGMA_BAR + f_c / area()) * inertia() / R_BAR;
    let w = rate(m_expected / (KN_BAR * inertia()), STEPS_TO_BREAK);
    let (wi, wj) = (-0.5 * w * r.t, 0.5 * w * r.t);
    let (last, brk, steps) = r.drive_to_break(DVec3::ZERO, wi, wj);
    assert!(steps >= 1000, "{steps} steps to failure");
    assert_eq!(brk.mode, BreakMode::Tension);
    assert_rel("compression held while bending", last.fn_, f_c, 1e-9);
    assert_rel("bending moment at break", last.ms.length(), m_expected, TOL);
    // The linear contact remains after the break.
    r.check_carries_nothing(DVec3::ZERO, wi, wj);
}

#[test]
fn break_is_recorded_with_mode_step_position_and_bond_carries_nothing_afterwards() {
    // Tension, then shear, in one world each; `to_break` checks the record (bond, mode flag,
    // midpoint), `check_carries_nothing` the forces after it.
    for (mode, tension) in [(BreakMode::Tension, true), (BreakMode::Shear, false)] {
        let mut r = Rig::new(2e-4);
        let vj = if tension {
            r.n * rate(SIGMA_BAR / KN_BAR, STEPS_TO_BREAK)
        } else {
            r.t * rate(TAU_BAR / KS_BAR, STEPS_TO_BREAK)
        };
        let (_, brk, steps) = r.drive_to_break(vj, DVec3::ZERO, DVec3::ZERO);
        let step_after = r.w.step;
        assert_eq!(brk.mode, mode);
        assert_eq!(r.w.breaks[0], brk);
        assert!(steps >= 1000);
        // The break happens where the stiffness law reaches the strength.
        let expected_steps = STEPS_TO_BREAK;
        assert!(
            (steps as f64 - expected_steps).abs() <= TOL * expected_steps,
            "broke after {steps} steps, expected about {expected_steps}"
        );
        let mid = 0.5 * (r.xi0 + r.xj0) + 0.5 * vj * DT * steps as f64;
        assert!(
            (brk.position - mid).length() <= 1e-9,
            "{:?} vs {mid:?}",
            brk.position
        );
        r.check_carries_nothing(vj, DVec3::ZERO, DVec3::ZERO);
        // The step that broke it is step number `world.step` after it (world.step counts the
        // steps taken; world.time = world.step dt is the time of the recorded position).
        assert_eq!(
            brk.step,
            step_after,
            "break step: recorded {}, but the breaking step was number {} (world.step was {} \
             before it and {} after; the recorded position is at time {} dt)",
            brk.step,
            step_after,
            step_after - 1,
            step_after,
            step_after
        );
    }
}
