//! Contact-law verification against closed forms (physics.md, "Linear contact", "Dashpots",
//! "Local (Cundall) damping"): free fall with local damping, elastic normal impacts with
//! series springs, restitution with local damping and with normal dashpots, and the stability
//! of a critically damped contact at the automatic time step.
//!
//! Tolerance: 0.5 % relative unless a test says otherwise.

mod common;

use common::*;
use glam::DVec3;
use soilbin::engine::*;
use std::f64::consts::PI;

const TOL: f64 = 0.005;

fn params(gravity: DVec3, alpha: f64, law: ContactLaw, dt: TimeStep) -> SimParams {
    SimParams {
        gravity,
        local_damping: alpha,
        law,
        time_step: dt,
        ..SimParams::default()
    }
}

fn dashpot_law(beta: f64, mode: DashpotMode) -> ContactLaw {
    ContactLaw {
        dashpot: Dashpot::Critical {
            beta_n: beta,
            beta_s: 0.0,
        },
        mode,
        rolling_mu: 0.0,
    }
}

// ---------------------------------------------------------------------------------------
// Free fall with local damping: a = (1 - alpha) g.
// ---------------------------------------------------------------------------------------

/// Drops one ball (no tools) for 1 s; returns (velocity z, drop height) at t = 1 s and the
/// velocity z at t = 0.5 s.
fn free_fall(alpha: f64) -> (f64, f64, f64, f64) {
    let ball = BallSpec::new(DVec3::new(0.0, 0.0, 10.0), CL_R, CL_RHO, CL_KN, CL_KN, 0.5);
    let dt = 1e-4;
    let p = params(
        DVec3::new(0.0, 0.0, -CL_G),
        alpha,
        ContactLaw::default(),
        TimeStep::Fixed(dt),
    );
    let mut w = World::new(p, &[ball], vec![], None).unwrap();
    w.run(5000).unwrap();
    let v_half = w.balls.vel[0].z;
    w.run(5000).unwrap();
    (w.time, w.balls.vel[0].z, 10.0 - w.balls.pos[0].z, v_half)
}

#[test]
fn free_fall_no_damping_matches_g_t() {
    // Tolerance 0.5 %: v = -g t, drop = g t^2 / 2 (velocity Verlet is exact for a constant force).
    let (t, v, drop, _) = free_fall(0.0);
    eprintln!("alpha 0: t {t}, v {v:.6}, drop {drop:.6}");
    assert!((t - 1.0).abs() < 1e-9, "t = {t}");
    assert!(
        cl_rel(v, -CL_G * t) < TOL,
        "v = {v}, expected {}",
        -CL_G * t
    );
    assert!(
        cl_rel(drop, 0.5 * CL_G * t * t) < TOL,
        "drop = {drop}, expected {}",
        0.5 * CL_G * t * t
    );
}

#[test]
fn free_fall_local_damping_alpha_0_5_accelerates_at_half_g() {
    // Tolerance 0.5 %: with alpha = 0.5 the ball falls at (1 - alpha) g = g / 2:
    // v = -g t / 2, drop = g t^2 / 4, and the mean acceleration over [0.5 s, 1 s] is g / 2.
    let (t, v, drop, v_half) = free_fall(0.5);
    let g2 = 0.5 * CL_G;
    assert!(cl_rel(v, -g2 * t) < TOL, "v = {v}, expected {}", -g2 * t);
    assert!(
        cl_rel(drop, 0.5 * g2 * t * t) < TOL,
        "drop = {drop}, expected {}",
        0.5 * g2 * t * t
    );
    let a = -(v - v_half) / 0.5;
    eprintln!("alpha 0.5: t {t}, v {v:.6}, drop {drop:.6}, a {a:.6}");
    assert!(cl_rel(a, g2) < TOL, "a = {a}, expected {g2}");
}

// ---------------------------------------------------------------------------------------
// One normal impact, gravity off.
// ---------------------------------------------------------------------------------------

/// The outcome of one normal impact.
#[derive(Debug)]
struct Impact {
    /// Normal approach speed before the contact [m/s] (> 0).
    v_in: f64,
    /// Normal separation speed after the contact [m/s] (> 0 for a rebound).
    v_out: f64,
    /// Duration of the overlap, from the interpolated zero crossings of the gap [s].
    t_overlap: f64,
    /// Steps with overlap.
    steps: u64,
}

/// Runs until the gap has closed and opened again, sampling `gap(world)` and the normal
/// approach velocity `vn(world)` (positive when closing).
fn run_impact(w: &mut World, gap: impl Fn(&World) -> f64, vn: impl Fn(&World) -> f64) -> Impact {
    let mut g_prev = gap(w);
    let mut t_prev = w.time;
    assert!(g_prev > 0.0, "must start apart");
    let mut v_in = None;
    let mut t_in = 0.0;
    let mut steps = 0;
    let mut v_before = vn(w);
    for _ in 0..2_000_000 {
        w.step().unwrap();
        let g = gap(w);
        if v_in.is_none() && g <= 0.0 {
            // Velocity at the last step before the contact (constant while apart).
            v_in = Some(v_before);
            t_in = cl_cross(t_prev, g_prev, w.time, g);
        }
        if let Some(v_in) = v_in {
            if g <= 0.0 {
                steps += 1;
            } else {
                let t_out = cl_cross(t_prev, g_prev, w.time, g);
                // Velocity at the first step after the contact (constant while apart).
                let v_out = -vn(w);
                return Impact {
                    v_in,
                    v_out,
                    t_overlap: t_out - t_in,
                    steps,
                };
            }
        }
        v_before = vn(w);
        g_prev = g;
        t_prev = w.time;
        assert!(w.step < 2_000_000, "no rebound");
    }
    // With beta >= 1 in full mode the balls may never separate: report no rebound.
    Impact {
        v_in: v_in.unwrap_or(0.0),
        v_out: 0.0,
        t_overlap: f64::INFINITY,
        steps,
    }
}

/// A ball of stiffness `ball_kn` hits a wall of stiffness `wall_kn` (plane z = 0, normal +z)
/// at speed `v0`, gravity off, with `dt` = (elastic contact time) / `steps_per_contact`.
fn wall_impact(
    ball_kn: f64,
    wall_kn: f64,
    v0: f64,
    alpha: f64,
    law: ContactLaw,
    steps_per_contact: f64,
) -> (Impact, f64) {
    let mut ball = BallSpec::new(DVec3::ZERO, CL_R, CL_RHO, ball_kn, ball_kn, 0.5);
    let m = ball.mass();
    let k = ball_kn * wall_kn / (ball_kn + wall_kn);
    let t0 = PI * (m / k).sqrt();
    let dt = t0 / steps_per_contact;
    ball.pos = DVec3::new(0.0, 0.0, CL_R + 20.0 * v0 * dt);
    ball.vel = DVec3::new(0.0, 0.0, -v0);
    let wall = cl_plane(
        DVec3::ZERO,
        DVec3::Z,
        ToolMaterial::new(wall_kn, wall_kn, 0.5),
    );
    let p = params(DVec3::ZERO, alpha, law, TimeStep::Fixed(dt));
    let mut w = World::new(p, &[ball], vec![wall], None).unwrap();
    let imp = run_impact(
        &mut w,
        |w| w.balls.pos[0].z - w.balls.radius[0],
        |w| -w.balls.vel[0].z,
    );
    (imp, t0)
}

/// Two balls A (radius ra, stiffness ka) and B (rb, kb, density rho_b) collide head-on along
/// x at relative speed `v0`, gravity off. Returns the impact, the elastic contact time
/// pi sqrt(m_eff / K) and the total momentum before and after.
#[allow(clippy::too_many_arguments)]
fn ball_ball_impact(
    ra: f64,
    ka: f64,
    rb: f64,
    kb: f64,
    rho_b: f64,
    v0: f64,
    law: ContactLaw,
    time_step: Option<TimeStep>,
    steps_per_contact: f64,
) -> (Impact, f64, DVec3, DVec3) {
    let mut a = BallSpec::new(DVec3::ZERO, ra, CL_RHO, ka, ka, 0.5);
    let mut b = BallSpec::new(DVec3::ZERO, rb, rho_b, kb, kb, 0.5);
    let (ma, mb) = (a.mass(), b.mass());
    let m_eff = ma * mb / (ma + mb);
    let k = ka * kb / (ka + kb);
    let t0 = PI * (m_eff / k).sqrt();
    let dt = t0 / steps_per_contact;
    // Centre-of-mass frame: the total momentum is zero.
    a.vel = DVec3::new(v0 * mb / (ma + mb), 0.0, 0.0);
    b.vel = DVec3::new(-v0 * ma / (ma + mb), 0.0, 0.0);
    let gap0 = 20.0 * v0 * dt;
    a.pos = DVec3::new(-ra - 0.5 * gap0, 0.0, 0.0);
    b.pos = DVec3::new(rb + 0.5 * gap0, 0.0, 0.0);
    let ts = time_step.unwrap_or(TimeStep::Fixed(dt));
    let p = params(DVec3::ZERO, 0.0, law, ts);
    let mut w = World::new(p, &[a, b], vec![], None).unwrap();
    let p0 = w.balls.momentum();
    let imp = run_impact(
        &mut w,
        |w| (w.balls.pos[1] - w.balls.pos[0]).length() - w.balls.radius[0] - w.balls.radius[1],
        |w| (w.balls.vel[0] - w.balls.vel[1]).x,
    );
    let p1 = w.balls.momentum();
    (imp, t0, p0, p1)
}

#[test]
fn normal_impact_ball_wall_series_stiffness_contact_time_and_rebound() {
    // Tolerance 0.5 %: contact time pi sqrt(m / K) with K = kn_ball kn_wall / (kn_ball + kn_wall)
    // (1e4 in series with 4e4: K = 8e3 N/m), rebound speed = impact speed.
    let (imp, t0) = wall_impact(1e4, 4e4, 0.5, 0.0, ContactLaw::default(), 2000.0);
    assert!(imp.steps >= 200, "{} steps per contact", imp.steps);
    eprintln!(
        "contact time {:.6e} s (expected {t0:.6e}), {} steps; speed in {:.6} out {:.6}",
        imp.t_overlap, imp.steps, imp.v_in, imp.v_out
    );
    assert!(
        cl_rel(imp.t_overlap, t0) < TOL,
        "contact time {} s, expected {t0} s",
        imp.t_overlap
    );
    assert!(
        cl_rel(imp.v_out, imp.v_in) < TOL,
        "rebound {} m/s, impact {} m/s",
        imp.v_out,
        imp.v_in
    );
}

#[test]
fn normal_impact_ball_on_stiff_tool_uses_ball_stiffness() {
    // Tolerance 0.5 %: a 1e4 N/m ball on a 1e9 N/m tool: K = 9999.9 N/m, contact time
    // pi sqrt(m / K) (the stiff tool neither changes the physics nor the time step).
    let (imp, t0) = wall_impact(1e4, 1e9, 0.5, 0.0, ContactLaw::default(), 2000.0);
    let m = BallSpec::new(DVec3::ZERO, CL_R, CL_RHO, 1.0, 1.0, 0.5).mass();
    assert!(cl_rel(t0, PI * (m / 1e4).sqrt()) < 1e-4);
    eprintln!(
        "contact time {:.6e} s (expected {t0:.6e}), {} steps; speed in {:.6} out {:.6}",
        imp.t_overlap, imp.steps, imp.v_in, imp.v_out
    );
    assert!(
        cl_rel(imp.t_overlap, t0) < TOL,
        "contact time {} s, expected {t0} s",
        imp.t_overlap
    );
    assert!(
        cl_rel(imp.v_out, imp.v_in) < TOL,
        "rebound {} m/s, impact {} m/s",
        imp.v_out,
        imp.v_in
    );
}

#[test]
fn normal_impact_two_balls_series_stiffness_and_effective_mass() {
    // Tolerance 0.5 %: balls of 1e4 and 3e4 N/m (K = 7500 N/m) and radii 10 and 15 mm:
    // contact time pi sqrt(m_eff / K), m_eff = m_A m_B / (m_A + m_B); relative rebound speed
    // equals the approach speed; momentum conserved.
    let (imp, t0, p0, p1) = ball_ball_impact(
        0.01,
        1e4,
        0.015,
        3e4,
        CL_RHO,
        0.4,
        ContactLaw::default(),
        None,
        2000.0,
    );
    assert!(imp.steps >= 200, "{} steps per contact", imp.steps);
    eprintln!(
        "contact time {:.6e} s (expected {t0:.6e}), {} steps; speed in {:.6} out {:.6}",
        imp.t_overlap, imp.steps, imp.v_in, imp.v_out
    );
    assert!(
        cl_rel(imp.t_overlap, t0) < TOL,
        "contact time {} s, expected {t0} s",
        imp.t_overlap
    );
    assert!(
        cl_rel(imp.v_out, imp.v_in) < TOL,
        "rebound {} m/s, impact {} m/s",
        imp.v_out,
        imp.v_in
    );
    assert!((p1 - p0).length() < 1e-12, "momentum {p0} -> {p1}");
}

// ---------------------------------------------------------------------------------------
// Restitution with local damping: e = sqrt((1 - alpha) / (1 + alpha)).
// ---------------------------------------------------------------------------------------

fn check_local_damping_restitution(alpha: f64, e_published: f64) {
    let e_exact = ((1.0 - alpha) / (1.0 + alpha)).sqrt();
    assert!(
        (e_exact - e_published).abs() < 1e-4,
        "closed form {e_exact}"
    );
    let (imp, _) = wall_impact(1e4, 4e4, 0.5, alpha, ContactLaw::default(), 2000.0);
    assert!(imp.steps >= 200);
    let e = imp.v_out / imp.v_in;
    eprintln!(
        "local damping alpha {alpha}: e = {e:.5}, expected {e_exact:.5}, {} steps",
        imp.steps
    );
    assert!(
        cl_rel(e, e_exact) < TOL,
        "alpha {alpha}: e = {e}, expected {e_exact}"
    );
}

#[test]
fn restitution_local_damping_alpha_0_3() {
    // Tolerance 0.5 %: e = sqrt(0.7 / 1.3) = 0.7338.
    check_local_damping_restitution(0.3, 0.7338);
}

#[test]
fn restitution_local_damping_alpha_0_7() {
    // Tolerance 0.5 %: e = sqrt(0.3 / 1.7) = 0.4201.
    check_local_damping_restitution(0.7, 0.4201);
}

// ---------------------------------------------------------------------------------------
// Restitution with a normal dashpot.
// ---------------------------------------------------------------------------------------

fn e_full(b: f64) -> f64 {
    (-PI * b / (1.0 - b * b).sqrt()).exp()
}

fn e_no_tension(b: f64) -> f64 {
    (-b * (PI - 2.0 * b.asin()) / (1.0 - b * b).sqrt()).exp()
}

#[test]
fn restitution_closed_forms_match_published_values() {
    // The closed forms themselves against physics.md's quoted values (3 digits).
    assert!((e_full(0.2) - 0.527).abs() < 5e-4);
    assert!((e_full(0.5) - 0.163).abs() < 5e-4);
    assert!((e_no_tension(0.2) - 0.572).abs() < 5e-4);
    assert!((e_no_tension(0.5) - 0.298).abs() < 5e-4);
}

fn check_dashpot_wall(beta: f64, mode: DashpotMode) {
    let expected = match mode {
        DashpotMode::Full => e_full(beta),
        DashpotMode::NoTension => e_no_tension(beta),
    };
    let (imp, _) = wall_impact(1e4, 4e4, 0.5, 0.0, dashpot_law(beta, mode), 2000.0);
    assert!(imp.steps >= 200, "{} steps per contact", imp.steps);
    let e = imp.v_out / imp.v_in;
    eprintln!(
        "ball-wall beta {beta} {mode:?}: e = {e:.5}, expected {expected:.5}, {} steps",
        imp.steps
    );
    assert!(
        cl_rel(e, expected) < TOL,
        "ball-wall beta {beta} {mode:?}: e = {e}, expected {expected}"
    );
}

/// The unequal pair of the dashpot tests: radii 10 and 14 mm, densities 2650 and 1500
/// kg/m^3, stiffness 1e4 and 3e4 N/m.
const PAIR: (f64, f64, f64, f64, f64) = (0.01, 1e4, 0.014, 3e4, 1500.0);

/// The unequal pair colliding under `law` rebounds with the closed-form restitution at
/// `beta` in `mode` (0.5 %), with at least 200 steps per contact and momentum kept.
fn check_pair_restitution(law: ContactLaw, beta: f64, mode: DashpotMode, what: &str) {
    let expected = match mode {
        DashpotMode::Full => e_full(beta),
        DashpotMode::NoTension => e_no_tension(beta),
    };
    let (ra, ka, rb, kb, rho_b) = PAIR;
    let (imp, _, p0, p1) = ball_ball_impact(ra, ka, rb, kb, rho_b, 0.4, law, None, 2000.0);
    assert!(imp.steps >= 200, "{} steps per contact", imp.steps);
    let e = imp.v_out / imp.v_in;
    eprintln!(
        "{what} beta {beta} {mode:?}: e = {e:.5}, expected {expected:.5}, {} steps",
        imp.steps
    );
    assert!(
        cl_rel(e, expected) < TOL,
        "{what} beta {beta} {mode:?}: e = {e}, expected {expected}"
    );
    assert!((p1 - p0).length() < 1e-12, "momentum {p0} -> {p1}");
}

fn check_dashpot_pair(beta: f64, mode: DashpotMode) {
    check_pair_restitution(dashpot_law(beta, mode), beta, mode, "ball-ball");
}

#[test]
fn restitution_dashpot_full_beta_0_2_ball_wall() {
    // Tolerance 0.5 %: e = exp(-pi b / sqrt(1 - b^2)) = 0.527.
    check_dashpot_wall(0.2, DashpotMode::Full);
}

#[test]
fn restitution_dashpot_full_beta_0_5_ball_wall() {
    // Tolerance 0.5 %: e = 0.163.
    check_dashpot_wall(0.5, DashpotMode::Full);
}

#[test]
fn restitution_dashpot_no_tension_beta_0_2_ball_wall() {
    // Tolerance 0.5 %: e = exp(-b (pi - 2 asin b) / sqrt(1 - b^2)) = 0.572.
    check_dashpot_wall(0.2, DashpotMode::NoTension);
}

#[test]
fn restitution_dashpot_no_tension_beta_0_5_ball_wall() {
    // Tolerance 0.5 %: e = 0.298.
    check_dashpot_wall(0.5, DashpotMode::NoTension);
}

#[test]
fn restitution_dashpot_full_beta_0_2_unequal_balls() {
    // Tolerance 0.5 %: e = 0.527 with c = 2 beta sqrt(m_eff K).
    check_dashpot_pair(0.2, DashpotMode::Full);
}

#[test]
fn restitution_dashpot_full_beta_0_5_unequal_balls() {
    // Tolerance 0.5 %: e = 0.163.
    check_dashpot_pair(0.5, DashpotMode::Full);
}

#[test]
fn restitution_dashpot_no_tension_beta_0_2_unequal_balls() {
    // Tolerance 0.5 %: e = 0.572.
    check_dashpot_pair(0.2, DashpotMode::NoTension);
}

#[test]
fn restitution_dashpot_no_tension_beta_0_5_unequal_balls() {
    // Tolerance 0.5 %: e = 0.298.
    check_dashpot_pair(0.5, DashpotMode::NoTension);
}

#[test]
fn dashpot_full_contact_time_beta_0_5_ball_wall() {
    // Tolerance 0.5 %: in full mode the overlap lasts pi / (omega0 sqrt(1 - b^2)), i.e. the
    // elastic contact time divided by sqrt(1 - b^2).
    let beta = 0.5;
    let (imp, t0) = wall_impact(
        1e4,
        4e4,
        0.5,
        0.0,
        dashpot_law(beta, DashpotMode::Full),
        2000.0,
    );
    let expected = t0 / (1.0 - beta * beta).sqrt();
    eprintln!(
        "full beta 0.5 contact time {:.6e} s, expected {expected:.6e} s",
        imp.t_overlap
    );
    assert!(
        cl_rel(imp.t_overlap, expected) < TOL,
        "full contact time {} s, expected {expected} s",
        imp.t_overlap
    );
}

// ---------------------------------------------------------------------------------------
// beta = 1 at the automatic time step: bounded.
// ---------------------------------------------------------------------------------------

fn strain_plus_kinetic(w: &World) -> f64 {
    let e = w.energy_state();
    e.kinetic + e.contact_strain + e.bond_strain
}

/// Two unequal balls (radii 10 and 14 mm, densities 2650 and 1500 kg/m^3, 1e4 and 3e4 N/m)
/// start in contact (so the automatic step is evaluated with the contact, K = 7500 N/m) and
/// closing at 0.6 m/s in their centre-of-mass frame, gravity off, critical dashpot beta = 1,
/// for 1e5 steps at `time_step`. Shear stiffness 0, so the translational term sets the step
/// and omega0 dt is as large as the rule allows. Returns (dt, E0, max E, final E) or the
/// instability.
fn beta_1_pair(mode: DashpotMode, time_step: TimeStep) -> Result<(f64, f64, f64, f64), Unstable> {
    let law = dashpot_law(1.0, mode);
    let ra = 0.01;
    let rb = 0.014;
    let u0 = 1e-5;
    let mut a = BallSpec::new(
        DVec3::new(-ra + 0.5 * u0, 0.0, 0.0),
        ra,
        CL_RHO,
        1e4,
        0.0,
        0.5,
    );
    let mut b = BallSpec::new(
        DVec3::new(rb - 0.5 * u0, 0.0, 0.0),
        rb,
        1500.0,
        3e4,
        0.0,
        0.5,
    );
    let (ma, mb) = (a.mass(), b.mass());
    a.vel = DVec3::new(0.6 * mb / (ma + mb), 0.0, 0.0);
    b.vel = DVec3::new(-0.6 * ma / (ma + mb), 0.0, 0.0);
    let p = params(DVec3::ZERO, 0.0, law, time_step);
    let mut w = World::new(p, &[a, b], vec![], None).unwrap();
    let e0 = strain_plus_kinetic(&w);
    let mut e_max: f64 = 0.0;
    for _ in 0..100_000 {
        w.step()?;
        let e = strain_plus_kinetic(&w);
        assert!(e.is_finite());
        e_max = e_max.max(e);
    }
    for k in 0..2 {
        assert!(w.balls.pos[k].is_finite() && w.balls.vel[k].is_finite());
    }
    Ok((w.dt_info.dt, e0, e_max, strain_plus_kinetic(&w)))
}

fn check_beta_1_bounded(mode: DashpotMode) {
    let (dt, e0, e_max, e_end) =
        beta_1_pair(mode, TimeStep::auto(0.8)).unwrap_or_else(|u| panic!("{mode:?}: {u}"));
    // omega0 dt of the contact at the automatic step (stable up to 2 (sqrt(2) - 1) = 0.83).
    let ma = BallSpec::new(DVec3::ZERO, 0.01, CL_RHO, 1.0, 0.0, 0.0).mass();
    let mb = BallSpec::new(DVec3::ZERO, 0.014, 1500.0, 1.0, 0.0, 0.0).mass();
    let omega_dt = (7500.0 / (ma * mb / (ma + mb))).sqrt() * dt;
    eprintln!(
        "beta 1 {mode:?}: dt {dt:.3e} s, omega0 dt {omega_dt:.3}, E0 {e0:.4e} J, max {e_max:.4e} J, end {e_end:.4e} J"
    );
    // No energy growth: kinetic + strain never exceeds the initial energy (0.5 % allowance
    // for the explicit scheme's energy ripple), and most of it is dissipated.
    assert!(
        e_max <= e0 * (1.0 + TOL),
        "{mode:?}: energy grew from {e0} J to {e_max} J"
    );
    assert!(
        e_end < 0.1 * e0,
        "{mode:?}: energy {e_end} J of {e0} J left"
    );
}

#[test]
fn critical_dashpot_beta_1_full_bounded_at_auto_dt() {
    check_beta_1_bounded(DashpotMode::Full);
}

#[test]
fn critical_dashpot_beta_1_no_tension_bounded_at_auto_dt() {
    check_beta_1_bounded(DashpotMode::NoTension);
}

/// A ball B (r 14 mm, 1500 kg/m^3, 3e4 N/m) resting on a ball A (r 10 mm, 2650 kg/m^3,
/// 1e4 N/m) resting on a plane (1e9 N/m), gravity on: permanently loaded contacts with a
/// critical dashpot beta = 1, released at rest with 0.1 um overlaps (so the automatic step is
/// evaluated with both contacts in place), for 1e5 steps. Shear
/// stiffness 0 (no shear load in a vertical stack), so the translational term sets the step.
/// Returns (dt, max (E - E0), E_end - E0, overlap A-B, overlap A-plane) with
/// E = kinetic + strain + m g z.
fn beta_1_stack(
    mode: DashpotMode,
    time_step: TimeStep,
) -> Result<(f64, f64, f64, f64, f64), Unstable> {
    let law = dashpot_law(1.0, mode);
    let (ra, rb) = (0.01, 0.014);
    let u0 = 1e-7;
    let a = BallSpec::new(DVec3::new(0.0, 0.0, ra - u0), ra, CL_RHO, 1e4, 0.0, 0.5);
    let b = BallSpec::new(
        DVec3::new(0.0, 0.0, 2.0 * ra + rb - 2.0 * u0),
        rb,
        1500.0,
        3e4,
        0.0,
        0.5,
    );
    let wall = cl_plane(DVec3::ZERO, DVec3::Z, ToolMaterial::new(1e9, 0.0, 0.5));
    let p = params(DVec3::new(0.0, 0.0, -CL_G), 0.0, law, time_step);
    let mut w = World::new(p, &[a, b], vec![wall], None).unwrap();
    let energy = |w: &World| {
        let pe: f64 = (0..2)
            .map(|k| w.balls.mat[k].mass * CL_G * w.balls.pos[k].z)
            .sum();
        strain_plus_kinetic(w) + pe
    };
    let e0 = energy(&w);
    let mut de_max = f64::NEG_INFINITY;
    for _ in 0..100_000 {
        w.step()?;
        let e = energy(&w);
        assert!(e.is_finite());
        de_max = de_max.max(e - e0);
    }
    let u_ab = ra + rb - (w.balls.pos[1] - w.balls.pos[0]).length();
    let u_aw = ra - w.balls.pos[0].z;
    Ok((w.dt_info.dt, de_max, energy(&w) - e0, u_ab, u_aw))
}

fn check_beta_1_stack(mode: DashpotMode) {
    let (dt, de_max, de_end, u_ab, u_aw) =
        beta_1_stack(mode, TimeStep::auto(0.8)).unwrap_or_else(|u| panic!("{mode:?}: {u}"));
    let ma = BallSpec::new(DVec3::ZERO, 0.01, CL_RHO, 1.0, 0.0, 0.0).mass();
    let mb = BallSpec::new(DVec3::ZERO, 0.014, 1500.0, 1.0, 0.0, 0.0).mass();
    let k_ab = 1e4 * 3e4 / 4e4;
    let k_aw = 1e4 * 1e9 / (1e4 + 1e9);
    let u_ab_exact = mb * CL_G / k_ab;
    let u_aw_exact = (ma + mb) * CL_G / k_aw;
    eprintln!(
        "beta 1 stack {mode:?}: dt {dt:.3e} s, max dE {de_max:.3e} J, end dE {de_end:.3e} J, \
         U_ab {u_ab:.6e} (exact {u_ab_exact:.6e}), U_aw {u_aw:.6e} (exact {u_aw_exact:.6e})"
    );
    // No energy growth: E never rises above its initial value by more than 0.5 % of the
    // energy dissipated while settling.
    assert!(de_end < 0.0);
    assert!(
        de_max <= TOL * de_end.abs(),
        "{mode:?}: energy rose by {de_max} J"
    );
    // Settled at the static overlaps m g / K (0.5 %).
    assert!(
        cl_rel(u_ab, u_ab_exact) < TOL,
        "{mode:?}: U_ab {u_ab}, expected {u_ab_exact}"
    );
    assert!(
        cl_rel(u_aw, u_aw_exact) < TOL,
        "{mode:?}: U_aw {u_aw}, expected {u_aw_exact}"
    );
}

#[test]
fn critical_dashpot_beta_1_full_loaded_stack_bounded_at_auto_dt() {
    check_beta_1_stack(DashpotMode::Full);
}

#[test]
fn critical_dashpot_beta_1_no_tension_loaded_stack_bounded_at_auto_dt() {
    check_beta_1_stack(DashpotMode::NoTension);
}

/// A ball (r 10 mm, 2650 kg/m^3, K^n = K^s = 1e4 N/m) resting on a plane (1e9 N/m both ways),
/// gravity on, friction 1e6 (it never slips, so no Coulomb cap bounds a swing that grows),
/// pushed sideways at 5 mm/s: it rolls on, its normal bounce damped at beta_n = 0.3 and the shear spring's swing against its spin
/// (omega^2 = K^s (1 / m + R^2 / I) = 3.5 K^s / m) with no dashpot at all (beta_s = 0). Runs
/// 1e5 steps at the automatic step with `safety` and `rule`; returns (dt, the largest
/// horizontal force on the ball over the first and over the last 10,000 steps [N]) or the
/// instability.
fn rocking_ball(safety: f64, rule: DashpotRule) -> Result<(f64, f64, f64), Unstable> {
    let mut law = dashpot_law(1.0, DashpotMode::NoTension);
    law.dashpot = Dashpot::Critical {
        beta_n: 0.3,
        beta_s: 0.0,
    };
    let r = 0.01;
    let mut a = BallSpec::new(DVec3::new(0.0, 0.0, r - 1e-7), r, CL_RHO, 1e4, 1e4, 1e6);
    a.vel = DVec3::new(5e-3, 0.0, 0.0);
    let wall = cl_plane(DVec3::ZERO, DVec3::Z, ToolMaterial::new(1e9, 1e9, 1e6));
    let p = params(
        DVec3::new(0.0, 0.0, -CL_G),
        0.0,
        law,
        TimeStep::Auto { safety, rule },
    );
    let mut w = World::new(p, &[a], vec![wall], None).unwrap();
    let (mut first, mut last) = (0.0f64, 0.0f64);
    for k in 0..100_000 {
        w.step()?;
        let f = w.balls.force[0].x.abs();
        assert!(f.is_finite());
        if k < 10_000 {
            first = first.max(f);
        } else if k >= 90_000 {
            last = last.max(f);
        }
    }
    Ok((w.dt_info.dt, first, last))
}

/// The per-term rule's longer step keeps an undamped shear-and-spin swing bounded, and the
/// swing is what bounds it. On the rocking ball (beta_n = 0.3, beta_s = 0) the rotation term
/// sets the step under either rule; the per-term rule drops the normal dashpot's factor
/// f(0.3) = 0.744 from it, a step 1 / 0.744 = 1.34 times the default's, where the swing runs at
/// omega dt = 0.8 sqrt(0.4) sqrt(3.5) = 0.95 (stable to 2: to safety 1.69) and the bounce at
/// 0.8 sqrt(0.4) = 0.51 (stable to 2 f(0.3) = 1.49: to safety 2.35). Over 1e5 steps the
/// swing's force amplitude stays within 1% of its first at either step (it neither grows nor
/// dies away), still does at safety 1.5, and grows at safety 1.9, where only the swing is past
/// its limit.
#[test]
fn the_per_term_step_keeps_an_undamped_rocking_mode_bounded() {
    let (dt_l, first_l, last_l) =
        rocking_ball(0.8, DashpotRule::Largest).unwrap_or_else(|u| panic!("largest: {u}"));
    let (dt_p, first_p, last_p) =
        rocking_ball(0.8, DashpotRule::PerTerm).unwrap_or_else(|u| panic!("per term: {u}"));
    let (_, first_h, last_h) =
        rocking_ball(1.5, DashpotRule::PerTerm).unwrap_or_else(|u| panic!("safety 1.5: {u}"));
    eprintln!(
        "largest: dt {dt_l:.4e} s, swing {first_l:.4e} -> {last_l:.4e} N; per term: dt \
         {dt_p:.4e} s, swing {first_p:.4e} -> {last_p:.4e} N; safety 1.5: {first_h:.4e} -> \
         {last_h:.4e} N"
    );
    let f03 = (1.0f64 + 0.09).sqrt() - 0.3;
    assert!(
        (dt_p / dt_l - 1.0 / f03).abs() < 1e-9,
        "step ratio {}",
        dt_p / dt_l
    );
    for (rule, first, last) in [
        ("largest", first_l, last_l),
        ("per term", first_p, last_p),
        ("per term, safety 1.5", first_h, last_h),
    ] {
        assert!(
            first > 1e-4,
            "{rule}: the push did not swing the ball ({first} N)"
        );
        assert!(
            (last / first - 1.0).abs() < 0.01,
            "{rule}: swing {first} N at first, {last} N at the end"
        );
    }
    let blown = rocking_ball(1.9, DashpotRule::PerTerm);
    let grew = match &blown {
        Err(_) => true,
        Ok((_, f, l)) => *l > 10.0 * f,
    };
    assert!(
        grew,
        "at safety 1.9 the swing should go unstable: {blown:?}"
    );
}

/// Bug: the automatic step read a tool contact's absolute normal dashpot but not its shear
/// one, so a ball damped on a wall in shear alone stepped as if undamped; and with no
/// ball-ball contact it took the ratios of two equal balls touching (twice a wall contact's
/// here) even where tool contacts were in place. A ball (r 10 mm,
/// 2650 kg/m^3, K^n = K^s = 1e4 N/m) resting on a plane (1e9 N/m), with c_n = 0 and c_s set
/// for beta_s = c_s / (2 sqrt(m K^s)) = 0.5: the step is 0.8 f(0.5) sqrt(I / (K^s R^2)),
/// f(0.5) = sqrt(1.25) - 0.5 = 0.618, to 1e-12, and the sanity's beta_s is 0.5.
#[test]
fn the_step_counts_a_tool_contacts_absolute_shear_dashpot() {
    let r = 0.01;
    let a = BallSpec::new(DVec3::new(0.0, 0.0, r - 1e-7), r, CL_RHO, 1e4, 1e4, 0.5);
    let m = a.mass();
    let k = 1e4 * 1e9 / (1e4 + 1e9);
    let cs = 2.0 * 0.5 * (m * k).sqrt();
    let wall = cl_plane(DVec3::ZERO, DVec3::Z, ToolMaterial::new(1e9, 1e9, 0.5));
    let law = ContactLaw {
        dashpot: Dashpot::Absolute { cn: 0.0, cs },
        mode: DashpotMode::NoTension,
        ..ContactLaw::default()
    };
    let p = params(DVec3::new(0.0, 0.0, -CL_G), 0.0, law, TimeStep::auto(0.8));
    let mut w = World::new(p, &[a], vec![wall], None).unwrap();
    w.prime();
    let f = 1.25f64.sqrt() - 0.5;
    let want = 0.8 * f * (0.4 * m * r * r / (k * r * r)).sqrt().min((m / k).sqrt());
    let info = w.dt_info;
    assert!(
        (info.beta_s_max - 0.5).abs() < 1e-12,
        "beta_s {}",
        info.beta_s_max
    );
    assert!(
        (info.dt - want).abs() <= 1e-12 * want,
        "dt {} s, closed form {want} s",
        info.dt
    );
}

#[test]
fn auto_dt_counts_ball_wall_contacts_present_at_start() {
    // Tolerance 0.5 %: physics.md, "Integration and time step": dt = s f min sqrt(m / k_t),
    // k_t the sum of the ball's current series K^n. The stack of
    // `beta_1_stack` starts with both contacts touching (0.1 um overlaps): ball A has
    // k_t = K_ab + K_aw = 7500 + 9999.9 N/m, ball B k_t = K_ab; shear stiffness 0 (no
    // rotational term); beta = 1 gives f = sqrt(2) - 1, s = 0.8. Checked on the step the
    // first step takes (world.time after one step).
    let (ra, rb) = (0.01, 0.014);
    let u0 = 1e-7;
    let a = BallSpec::new(DVec3::new(0.0, 0.0, ra - u0), ra, CL_RHO, 1e4, 0.0, 0.5);
    let b = BallSpec::new(
        DVec3::new(0.0, 0.0, 2.0 * ra + rb - 2.0 * u0),
        rb,
        1500.0,
        3e4,
        0.0,
        0.5,
    );
    let (ma, mb) = (a.mass(), b.mass());
    let wall = cl_plane(DVec3::ZERO, DVec3::Z, ToolMaterial::new(1e9, 0.0, 0.5));
    let law = dashpot_law(1.0, DashpotMode::NoTension);
    let p = params(DVec3::new(0.0, 0.0, -CL_G), 0.0, law, TimeStep::auto(0.8));
    let mut w = World::new(p, &[a, b], vec![wall], None).unwrap();
    // The step the first step actually takes.
    w.step().unwrap();
    let dt1 = w.time;
    let k_ab = 1e4 * 3e4 / 4e4;
    let k_aw = 1e4 * 1e9 / (1e4 + 1e9);
    let f = 2f64.sqrt() - 1.0;
    let expected = 0.8 * f * (ma / (k_ab + k_aw)).sqrt().min((mb / k_ab).sqrt());
    eprintln!(
        "first step dt {dt1:.4e} s (ball {}), expected {expected:.4e} s",
        w.dt_info.ball
    );
    assert!(
        cl_rel(dt1, expected) < TOL,
        "first step dt {dt1} s, expected {expected} s (ball-wall contact not counted?)"
    );
}

/// The dashpot given as an absolute coefficient c [N s/m] (as LIGGGHTS and LAMMPS inputs give
/// it) rather than as a ratio: the unequal pair of the ratio tests with c = 2 beta
/// sqrt(m_eff K) worked out by hand rebounds as the closed form at that beta says, in both
/// modes. Tolerance 0.5 %.
fn check_absolute_dashpot_pair(beta: f64, mode: DashpotMode) {
    let (ra, ka, rb, kb, rho_b) = PAIR;
    let ma = CL_RHO * 4.0 / 3.0 * PI * ra * ra * ra;
    let mb = rho_b * 4.0 / 3.0 * PI * rb * rb * rb;
    let m_eff = ma * mb / (ma + mb);
    let k = ka * kb / (ka + kb);
    let law = ContactLaw {
        dashpot: Dashpot::Absolute {
            cn: 2.0 * beta * (m_eff * k).sqrt(),
            cs: 0.0,
        },
        mode,
        rolling_mu: 0.0,
    };
    check_pair_restitution(law, beta, mode, "absolute dashpot, ball-ball");
}

#[test]
fn restitution_absolute_dashpot_full_unequal_balls() {
    // e = exp(-pi b / sqrt(1 - b^2)) at b = c / (2 sqrt(m_eff K)) = 0.3: 0.372.
    check_absolute_dashpot_pair(0.3, DashpotMode::Full);
}

#[test]
fn restitution_absolute_dashpot_no_tension_unequal_balls() {
    // e = exp(-b (pi - 2 asin b) / sqrt(1 - b^2)) at b = 0.3.
    check_absolute_dashpot_pair(0.3, DashpotMode::NoTension);
}
