//! Friction, rolling, rolling resistance and soil-tool adhesion against closed forms
//! (physics.md, "Linear contact" slip rule, "Rolling resistance", "Soil-tool adhesion").
//!
//! Inclines are made by tilting gravity by theta about y over a horizontal plane (normal +z):
//! the slope runs down along +x. Tolerances are stated per test (0.5 % unless stated).

mod common;

use common::*;
use glam::DVec3;
use soilbin::engine::*;
use std::f64::consts::PI;

const TOL: f64 = 0.005;

/// Critical dashpots, no_tension, with an optional rolling resistance. The shear dashpot is
/// off while a contact slides (so it never biases sliding friction) and sees no relative
/// velocity in rolling without slip; it only damps the elastic start-up ripple.
fn law(beta_n: f64, beta_s: f64, rolling_mu: f64) -> ContactLaw {
    ContactLaw {
        dashpot: Dashpot::Critical { beta_n, beta_s },
        mode: DashpotMode::NoTension,
        rolling_mu,
    }
}

fn params(gravity: DVec3, law: ContactLaw) -> SimParams {
    SimParams {
        gravity,
        law,
        ..SimParams::default()
    }
}

/// Steel-like floor (plane z = 0, normal +z) with friction `mu`.
fn floor(mu: f64) -> Tool {
    cl_plane(DVec3::ZERO, DVec3::Z, ToolMaterial::new(1e9, 1e9, mu))
}

/// Series stiffness of a 1e4 N/m ball on the 1e9 N/m floor.
fn k_floor() -> f64 {
    CL_KN * 1e9 / (CL_KN + 1e9)
}

/// One ball (R 10 mm, 2650 kg/m^3, 1e4 N/m, mu) on the floor at its static overlap under a
/// normal load of m g cos(theta).
fn ball_on_floor(mu: f64, theta: f64) -> BallSpec {
    let mut b = BallSpec::new(DVec3::ZERO, CL_R, CL_RHO, CL_KN, CL_KN, mu);
    let u = b.mass() * CL_G * theta.cos() / k_floor();
    b.pos = DVec3::new(0.0, 0.0, CL_R - u);
    b
}

/// Run until `world.time >= t` [s].
fn run_to(w: &mut World, t: f64) {
    while w.time < t {
        w.step().unwrap();
    }
}

/// Run until `t` while tilting gravity linearly from `theta0` (at `t0`) to `theta1` (at `t1`).
fn ramp_tilt(w: &mut World, t0: f64, t1: f64, theta0: f64, theta1: f64, t: f64) {
    while w.time < t {
        let s = ((w.time - t0) / (t1 - t0)).clamp(0.0, 1.0);
        w.params.gravity = cl_tilted_gravity(theta0 + s * (theta1 - theta0));
        w.step().unwrap();
    }
    w.params.gravity = cl_tilted_gravity(theta1);
}

fn deg(d: f64) -> f64 {
    d.to_radians()
}

// ---------------------------------------------------------------------------------------
// Sliding of a rigid bonded block: holds at tan(theta) < mu, slides at g (sin - mu cos).
// ---------------------------------------------------------------------------------------

/// A 2 x 2 block of bonded balls (R 10 mm, mu 0.5) on the floor (mu 0.5). Parallel bonds
/// with kn_bar = ks_bar = kn / A and unbreakable strengths make it rigid. Gravity is tilted
/// from 0 to `theta` over [0.05 s, 0.25 s]. Returns the world at t = 0.25 s.
fn bonded_block(theta: f64) -> World {
    let mu = 0.5;
    let mut specs = Vec::new();
    for ix in [-1.0, 1.0] {
        for iy in [-1.0, 1.0] {
            specs.push(BallSpec::new(
                DVec3::new(ix * CL_R, iy * CL_R, CL_R),
                CL_R,
                CL_RHO,
                CL_KN,
                CL_KN,
                mu,
            ));
        }
    }
    let p = params(cl_tilted_gravity(0.0), law(0.3, 0.3, 0.0));
    let mut w = World::new(p, &specs, vec![floor(mu)], None).unwrap();
    let a = PI * CL_R * CL_R;
    w.install_parallel_bonds(1e-6, |_| BondProps {
        kn: CL_KN / a,
        ks: CL_KN / a,
        tensile: 1e12,
        shear: 1e12,
        radius_mult: 1.0,
    });
    assert_eq!(w.bonds.len(), 4, "the four edge bonds of the square");
    ramp_tilt(&mut w, 0.05, 0.25, 0.0, theta, 0.25);
    w
}

fn mean_x(w: &World) -> (f64, f64) {
    let n = w.balls.len() as f64;
    let x = w.balls.pos.iter().map(|p| p.x).sum::<f64>() / n;
    let v = w.balls.vel.iter().map(|v| v.x).sum::<f64>() / n;
    (x, v)
}

#[test]
fn bonded_block_holds_at_25_deg_with_mu_0_5() {
    // tan 25 deg = 0.466 < mu = 0.5: the block stays put. Over the 1 s after the tilt it
    // moves less than 1e-6 m and ends slower than 1e-5 m/s (sliding at 28 deg covers 0.14 m
    // in that time).
    let mut w = bonded_block(deg(25.0));
    let (x0, _) = mean_x(&w);
    run_to(&mut w, 1.25);
    let (x1, v1) = mean_x(&w);
    let speed = w.balls.vel.iter().map(|v| v.length()).fold(0.0, f64::max);
    eprintln!(
        "block at 25 deg: creep {:.3e} m, v_x {v1:.3e} m/s, max speed {speed:.3e} m/s",
        x1 - x0
    );
    assert!((x1 - x0).abs() < 1e-6, "the block crept {} m", x1 - x0);
    assert!(speed < 1e-5, "speed {speed} m/s");
    assert_eq!(w.intact_bonds(), 4);
}

#[test]
fn bonded_block_slides_at_28_deg_at_g_sin_minus_mu_cos() {
    // Tolerance 1 %: a = g (sin t - mu cos t) = 0.2749 m/s^2 at 28 deg, mu = 0.5 (ball and
    // wall, the contact using the smaller).
    let theta = deg(28.0);
    let mut w = bonded_block(theta);
    run_to(&mut w, 0.45);
    let (t1, (_, v1)) = (w.time, mean_x(&w));
    run_to(&mut w, 1.25);
    let (t2, (_, v2)) = (w.time, mean_x(&w));
    let a = (v2 - v1) / (t2 - t1);
    let expected = CL_G * (theta.sin() - 0.5 * theta.cos());
    eprintln!("block at 28 deg: a = {a:.5} m/s^2, expected {expected:.5}");
    assert!(cl_rel(a, expected) < 0.01, "a = {a}, expected {expected}");
    assert_eq!(w.intact_bonds(), 4);
}

// ---------------------------------------------------------------------------------------
// Rolling without slip.
// ---------------------------------------------------------------------------------------

#[test]
fn ball_rolls_without_slip_on_10_deg_at_five_sevenths_g_sin() {
    // Tolerance 0.5 %: a = (5/7) g sin t on a 10 deg incline (mu 0.5 >> (2/7) tan t: no slip),
    // and the contact point does not slip: v = omega R.
    let theta = deg(10.0);
    let b = ball_on_floor(0.5, theta);
    let p = params(cl_tilted_gravity(theta), law(0.3, 0.3, 0.0));
    let mut w = World::new(p, &[b], vec![floor(0.5)], None).unwrap();
    run_to(&mut w, 0.2);
    let (t1, v1) = (w.time, w.balls.vel[0].x);
    run_to(&mut w, 1.0);
    let (t2, v2) = (w.time, w.balls.vel[0].x);
    let a = (v2 - v1) / (t2 - t1);
    let expected = 5.0 / 7.0 * CL_G * theta.sin();
    let roll = w.balls.omega[0].y * CL_R;
    eprintln!(
        "rolling at 10 deg: a = {a:.5} m/s^2, expected {expected:.5}; v {v2:.5}, omega R {roll:.5}"
    );
    assert!(cl_rel(a, expected) < TOL, "a = {a}, expected {expected}");
    assert!(cl_rel(roll, v2) < TOL, "omega R = {roll}, v = {v2}");
}

/// A ball (mu) set at rest without spin, at its static overlap, on a plate (mu) moving at
/// `u` along x, gravity -z, with a shear dashpot ratio `beta_s`. With t* = 2u / (7 mu g):
/// - the friction impulse never exceeds the Coulomb bound: v <= mu g t at every step up to t*
///   (tolerance 0.5 %);
/// - it slides at mu g: (v(t*/2) - v(t*/4)) / (t*/4) = mu g (0.5 %);
/// - v(t*) = 2u/7 (0.5 %), and at 2, 5 and 10 t* it still rolls at 2u/7 with its contact point
///   moving with the plate (0.5 %).
fn check_moving_plane(u: f64, mu: f64, beta_s: f64) {
    let b = ball_on_floor(mu, 0.0);
    let plate = cl_plane_moving(
        DVec3::ZERO,
        DVec3::Z,
        ToolMaterial::new(1e9, 1e9, mu),
        Motion::translation(DVec3::new(u, 0.0, 0.0)),
    );
    let p = params(DVec3::new(0.0, 0.0, -CL_G), law(0.3, beta_s, 0.0));
    let mut w = World::new(p, &[b], vec![plate], None).unwrap();
    let t_star = 2.0 * u / (7.0 * mu * CL_G);
    let v_roll = 2.0 * u / 7.0;
    let tag = format!("moving plane u {u}, beta_s {beta_s}");
    let mut samples = Vec::new();
    for frac in [0.25, 0.5, 1.0] {
        while w.time < frac * t_star {
            w.step().unwrap();
            let v = w.balls.vel[0].x;
            let bound = mu * CL_G * w.time;
            assert!(
                v <= bound * (1.0 + TOL),
                "{tag}: step {} (t = {:.3e} s): v = {v} m/s above the Coulomb bound mu g t = {bound}",
                w.step,
                w.time
            );
        }
        samples.push((w.time, w.balls.vel[0].x));
    }
    let a = (samples[1].1 - samples[0].1) / (samples[1].0 - samples[0].0);
    eprintln!(
        "{tag}: sliding acceleration {a:.5} m/s^2, expected {:.5}",
        mu * CL_G
    );
    assert!(
        cl_rel(a, mu * CL_G) < TOL,
        "{tag}: sliding acceleration {a}, expected {}",
        mu * CL_G
    );
    let v_star = samples[2].1;
    eprintln!("{tag}: v(t*) = {v_star:.6} m/s, expected {v_roll:.6}");
    assert!(
        cl_rel(v_star, v_roll) < TOL,
        "{tag}: v(t*) = {v_star}, expected {v_roll}"
    );
    for frac in [2.0, 5.0, 10.0] {
        run_to(&mut w, frac * t_star);
        let v = w.balls.vel[0].x;
        let vc = v - w.balls.omega[0].y * CL_R;
        eprintln!("{tag}: t = {frac} t*: v = {v:.6} m/s, contact point {vc:.6} m/s");
        assert!(
            cl_rel(v, v_roll) < TOL,
            "{tag}: t = {frac} t*: v = {v}, expected {v_roll}"
        );
        assert!(
            cl_rel(vc, u) < TOL,
            "{tag}: contact point at {vc} m/s, plate at {u} m/s"
        );
    }
}

#[test]
fn ball_on_moving_plane_reaches_two_sevenths_u_at_2u_over_7_mu_g() {
    // Tolerance 0.5 %: a ball set at rest without spin on a plane moving at u = 5 m/s (mu 0.5)
    // slides, gaining speed at mu g, until t* = 2u / (7 mu g) = 0.291 s, where it rolls at
    // 2u/7 and keeps that speed. Without a shear dashpot the shear spring keeps an undamped
    // ripple after sticking of about mu g / omega_s = 2.8 mm/s (omega_s = sqrt(K_s 7 / 2m));
    // u = 5 m/s keeps it at 0.2 % of 2u/7.
    check_moving_plane(5.0, 0.5, 0.0);
}

#[test]
fn ball_on_moving_plane_with_shear_dashpot_respects_coulomb_limit() {
    // Tolerance 0.5 %: the same with a shear dashpot (beta_s = 0.3). The total shear force
    // stays within mu F_n (physics.md, "Slip"), so the sliding phase is unchanged.
    check_moving_plane(1.0, 0.5, 0.3);
}

// ---------------------------------------------------------------------------------------
// Rolling resistance: holds for tan t <= mu_r, rolls at (5/7) g (sin - mu_r cos) above,
// decelerates at (5/7) mu_r g on a flat.
// ---------------------------------------------------------------------------------------

/// A ball on the floor (mu 0.5, mu_r 0.1) with gravity tilted from 0 to `theta` over
/// [0 s, 0.1 s]. Returns the world at t = 0.1 s.
fn rolling_resistance_incline(theta: f64) -> World {
    let b = ball_on_floor(0.5, theta);
    let p = params(cl_tilted_gravity(0.0), law(0.3, 0.3, 0.1));
    let mut w = World::new(p, &[b], vec![floor(0.5)], None).unwrap();
    ramp_tilt(&mut w, 0.0, 0.1, 0.0, theta, 0.1);
    w
}

#[test]
fn rolling_resistance_mu_r_0_1_holds_ball_at_5_deg() {
    // tan 5 deg = 0.0875 < mu_r = 0.1: the ball stays at rest. Over 1 s after the tilt it moves
    // less than 1e-6 m and its speed stays below 1e-5 m/s (at 6.5 deg it covers 0.05 m).
    let mut w = rolling_resistance_incline(deg(5.0));
    let x0 = w.balls.pos[0].x;
    run_to(&mut w, 1.1);
    let dx = w.balls.pos[0].x - x0;
    let speed = w.balls.vel[0].length();
    eprintln!(
        "mu_r 0.1 at 5 deg: creep {dx:.3e} m, speed {speed:.3e} m/s, omega {:.3e}",
        w.balls.omega[0].y
    );
    assert!(dx.abs() < 1e-6, "the ball crept {dx} m");
    assert!(speed < 1e-5, "speed {speed} m/s");
}

#[test]
fn rolling_resistance_mu_r_0_1_lets_ball_roll_at_6_5_deg() {
    // Tolerance 1 %: tan 6.5 deg = 0.114 > mu_r = 0.1, so the ball rolls, at
    // a = (5/7) g (sin t - mu_r cos t) = 0.0970 m/s^2 (the rolling moment at its cap
    // mu_r R F_n, F_n = m g cos t).
    let theta = deg(6.5);
    let mut w = rolling_resistance_incline(theta);
    run_to(&mut w, 0.3);
    let (t1, v1) = (w.time, w.balls.vel[0].x);
    run_to(&mut w, 1.3);
    let (t2, v2) = (w.time, w.balls.vel[0].x);
    let a = (v2 - v1) / (t2 - t1);
    let expected = 5.0 / 7.0 * CL_G * (theta.sin() - 0.1 * theta.cos());
    eprintln!("mu_r 0.1 at 6.5 deg: a = {a:.6} m/s^2, expected {expected:.6}, v {v2:.4} m/s");
    assert!(v2 > 0.05, "the ball did not roll: v = {v2}");
    assert!(cl_rel(a, expected) < 0.01, "a = {a}, expected {expected}");
}

#[test]
fn rolling_resistance_mu_r_0_1_decelerates_rolling_ball_at_five_sevenths_mu_r_g() {
    // Tolerance 1 %: a ball rolling at 1 m/s on a flat decelerates at (5/7) mu_r g = 0.7007 m/s^2.
    let mut b = ball_on_floor(0.5, 0.0);
    b.vel = DVec3::new(1.0, 0.0, 0.0);
    b.omega = DVec3::new(0.0, 1.0 / CL_R, 0.0);
    let p = params(DVec3::new(0.0, 0.0, -CL_G), law(0.3, 0.3, 0.1));
    let mut w = World::new(p, &[b], vec![floor(0.5)], None).unwrap();
    run_to(&mut w, 0.1);
    let (t1, v1) = (w.time, w.balls.vel[0].x);
    run_to(&mut w, 0.9);
    let (t2, v2) = (w.time, w.balls.vel[0].x);
    let decel = -(v2 - v1) / (t2 - t1);
    let expected = 5.0 / 7.0 * 0.1 * CL_G;
    eprintln!("mu_r 0.1 on a flat: deceleration {decel:.5} m/s^2, expected {expected:.5}");
    assert!(
        cl_rel(decel, expected) < 0.01,
        "deceleration {decel}, expected {expected}"
    );
    let roll = w.balls.omega[0].y * CL_R;
    assert!(
        cl_rel(roll, v2) < TOL,
        "still rolling: omega R = {roll}, v = {v2}"
    );
}

// ---------------------------------------------------------------------------------------
// Adhesion: F_a = c_a pi R^2.
// ---------------------------------------------------------------------------------------

fn adhesive(c_a: f64, rupture_gap: f64) -> ToolMaterial {
    ToolMaterial {
        adhesion: Some(Adhesion {
            stress: c_a,
            rupture_gap,
        }),
        ..ToolMaterial::new(1e9, 1e9, 0.5)
    }
}

#[test]
fn adhesion_pull_off_force_equals_c_a_pi_r_squared() {
    // Tolerance 0.5 %: a ball stuck to a plate (plane z = 0, normal +z) is pulled off by a body
    // force ramped slowly from 0 to 2 F_a over 2 s (gravity along +z, away from the plate).
    // The pull-off force (body force when the overlap first reaches zero) and the largest
    // tensile load on the plate both equal F_a = c_a pi R^2.
    let c_a = 1000.0;
    let gap = 5e-4;
    let f_a = c_a * PI * CL_R * CL_R;
    let mut b = BallSpec::new(DVec3::ZERO, CL_R, CL_RHO, CL_KN, CL_KN, 0.5);
    let m = b.mass();
    b.pos = DVec3::new(0.0, 0.0, CL_R - f_a / k_floor()); // equilibrium K U = F_a
    let plate = cl_plane(DVec3::ZERO, DVec3::Z, adhesive(c_a, gap));
    let p = params(DVec3::ZERO, law(0.3, 0.3, 0.0));
    let mut w = World::new(p, &[b], vec![plate], None).unwrap();
    let ramp = 2.0 * f_a / m / 2.0; // [m/s^2 per s]
    let mut pull_off = None;
    let mut max_tension: f64 = 0.0;
    while w.time < 2.0 {
        w.params.gravity = DVec3::new(0.0, 0.0, ramp * w.time);
        w.step().unwrap();
        max_tension = max_tension.max(w.part_loads[0][0].force.z);
        if pull_off.is_none() && w.balls.pos[0].z >= CL_R {
            pull_off = Some(m * w.params.gravity.z);
        }
    }
    let pull_off = pull_off.expect("the ball never came off");
    eprintln!(
        "adhesion: pull-off {pull_off:.5} N, max plate tension {max_tension:.5} N, F_a {f_a:.5} N"
    );
    assert!(
        cl_rel(pull_off, f_a) < 0.005,
        "pull-off {pull_off} N, F_a {f_a} N"
    );
    assert!(
        cl_rel(max_tension, f_a) < 0.005,
        "max tension {max_tension} N, F_a {f_a} N"
    );
    // Past the rupture gap the plate lets go.
    assert!(w.balls.pos[0].z > CL_R + gap);
    assert_eq!(w.part_loads[0][0].contacts, 0);
}

/// A ball touching a plate from below (plane z = 0, normal -z), gravity -z, with adhesion
/// c_a such that m g = `ratio` F_a, released at rest at zero overlap; 0.5 s.
fn hanging(ratio: f64) -> (World, f64) {
    let mut b = BallSpec::new(DVec3::new(0.0, 0.0, -CL_R), CL_R, CL_RHO, CL_KN, CL_KN, 0.5);
    let m = b.mass();
    let f_a = m * CL_G / ratio;
    let c_a = f_a / (PI * CL_R * CL_R);
    b.pos.z = -CL_R;
    let plate = cl_plane(DVec3::ZERO, -DVec3::Z, adhesive(c_a, 5e-4));
    let p = params(DVec3::new(0.0, 0.0, -CL_G), law(0.3, 0.3, 0.0));
    let mut w = World::new(p, &[b], vec![plate], None).unwrap();
    run_to(&mut w, 0.5);
    (w, f_a)
}

#[test]
fn adhesion_ball_hangs_under_plate_when_weight_is_0_9_f_a() {
    // m g = 0.9 F_a < F_a: the ball hangs, at the overlap U = (F_a - m g) / K (1 %), at rest.
    let (w, f_a) = hanging(0.9);
    let m = w.balls.mat[0].mass;
    let u = CL_R + w.balls.pos[0].z;
    let expected = (f_a - m * CL_G) / k_floor();
    eprintln!(
        "hang 0.9: overlap {u:.5e} m, expected {expected:.5e}, speed {:.2e}",
        w.balls.vel[0].length()
    );
    assert!(
        cl_rel(u, expected) < 0.01,
        "overlap {u} m, expected {expected} m"
    );
    assert!(w.balls.vel[0].length() < 1e-5);
    assert_eq!(w.part_loads[0][0].contacts, 1);
}

#[test]
fn adhesion_ball_falls_from_plate_when_weight_is_1_1_f_a() {
    // m g = 1.1 F_a > F_a: no equilibrium; the ball leaves past the rupture gap and falls
    // freely (after 0.5 s it is at least 0.5 m below, with no contact).
    let (w, _) = hanging(1.1);
    let z = w.balls.pos[0].z;
    eprintln!("hang 1.1: z {z:.4} m, v {:.4} m/s", w.balls.vel[0].z);
    assert!(z < -CL_R - 0.5, "z = {z}");
    assert_eq!(w.part_loads[0][0].contacts, 0);
}
