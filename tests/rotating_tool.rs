//! A tool turning about an axis: contacts see the surface velocity omega x r at the contact
//! point, and the moment on the tool is taken about its moving reference point.

use glam::DVec3;
use soilbin::engine::geometry::Plane;
use soilbin::engine::*;

/// Ball radius [m], friction, gravity [m/s^2], table spin [rad/s], the ball's distance from
/// the spin axis at the start [m] and both stiffnesses [N/m].
const R: f64 = 0.01;
const MU: f64 = 0.4;
const G: f64 = 9.81;
const OMEGA: f64 = 2.0;
const X0: f64 = 0.2;
const KN: f64 = 1e6;

/// A ball (2650 kg/m^3) resting at its static overlap at (X0, 0) on a table, the plane z = 0,
/// that moves as `motion`, its moments taken about `reference`; gravity on, step `dt`.
fn ball_on_table(dt: f64, motion: Motion, reference: DVec3) -> World {
    let params = SimParams {
        gravity: DVec3::new(0.0, 0.0, -G),
        time_step: TimeStep::Fixed(dt),
        ..SimParams::default()
    };
    let m = 2650.0 * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    let ball = BallSpec::new(
        DVec3::new(X0, 0.0, R - m * G / (0.5 * KN)),
        R,
        2650.0,
        KN,
        KN,
        MU,
    );
    let table = Tool {
        name: "table".into(),
        parts: vec![ToolPart {
            name: "top".into(),
            shape: Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
            material: ToolMaterial::new(KN, KN, MU),
        }],
        motion,
        reference,
    };
    World::new(params, &[ball], vec![table], None).unwrap()
}

#[test]
fn turntable_drags_a_ball_with_its_surface_velocity_and_feels_the_moment() {
    let (r, mu, g) = (R, MU, G);
    // A plane z = 0 spinning about the z axis through the origin: surface speed omega x0 in +y.
    let motion = Motion {
        angular_velocity: DVec3::new(0.0, 0.0, OMEGA),
        ..Motion::fixed()
    };
    let mut w = ball_on_table(2e-6, motion, DVec3::ZERO);
    // Let the normal contact settle in a few steps, then measure the sliding acceleration over
    // 2 ms, while the ball still slides (it needs ~ 2 omega x0 / (7 mu g) = 29 ms to stick).
    w.run(200).unwrap();
    let v0 = w.balls.vel[0];
    let t0 = w.time;
    for _ in 0..1000 {
        w.step().unwrap();
        let load = w.part_loads[0][0];
        // Moment about the axis point: r_contact x F, r_contact ~ (x, y, 0); tolerance 1e-6
        // relative (the contact point sits half an overlap inside the ball).
        let xc = w.balls.pos[0] - DVec3::Z * (r - 0.5 * (r - w.balls.pos[0].z));
        let want = xc.cross(load.force);
        assert!(
            (load.torque - want).length() <= 1e-6 * want.length().max(1e-12),
            "moment {:?} vs {:?}",
            load.torque,
            want
        );
    }
    let a = (w.balls.vel[0] - v0) / (w.time - t0);
    // Sliding friction mu m g along the surface velocity (+y at (x0, 0)), 0.5%.
    let want = mu * g;
    assert!(
        (a.y - want).abs() <= 5e-3 * want,
        "a_y = {} vs mu g = {want}",
        a.y
    );
    assert!(a.x.abs() <= 2e-2 * want, "a_x = {}", a.x);
    // The table is pushed back: the force on it points along -y, of size mu m g.
    let m = w.balls.mat[0].mass;
    let f = w.part_loads[0][0].force;
    assert!(
        (f.y + mu * m * g).abs() <= 5e-3 * mu * m * g,
        "table force {f:?}"
    );
}

/// A table that translates and turns at once (translation u along x, rotation omega about the
/// vertical through a pivot that moves with it): a ball resting on it slides toward the
/// table's surface velocity u + omega x (x - pivot(t)) at the contact point, relative to the
/// ball's own contact-point velocity (spin included), with the sliding friction mu F_n; and
/// the table's moment is taken about its reference point, which moves and turns with it.
///
/// Checks: the ball's change of velocity over 1000 steps against the sum of mu g dt along the
/// closed-form slip direction at each step (1e-4 relative: the sum tracks the
/// step's own leapfrog velocities); the horizontal force on the table equal
/// to mu times its normal force at every step (1e-9 relative); its moment equal to
/// (x_c - ref(t)) x F with x_c half an overlap inside the ball and ref(t) = pivot0 + u t +
/// R_z(omega t) (ref0 - pivot0), at the step's new time (1e-10 relative: a pose a step old,
/// or the radius for the lever, is off by 3e-6 and 1.4e-7).
#[test]
fn a_translating_turntable_drags_a_ball_along_its_surface_velocity_about_a_moving_pivot() {
    let (r, mu, g, omega) = (R, MU, G, OMEGA);
    let u = DVec3::new(0.3, 0.0, 0.0);
    let (pivot0, ref0) = (DVec3::new(0.05, -0.02, 0.0), DVec3::new(-0.1, 0.05, 0.0));
    let dt = 2e-6;
    let motion = Motion {
        velocity: u,
        angular_velocity: DVec3::new(0.0, 0.0, omega),
        pivot: pivot0,
        ..Motion::fixed()
    };
    let mut w = ball_on_table(dt, motion, ref0);
    w.run(200).unwrap();
    let v0 = w.balls.vel[0];
    let mut dv_want = DVec3::ZERO;
    for _ in 0..1000 {
        // The slip direction at the start of the step: the surface velocity at the contact
        // point minus the ball's contact-point velocity.
        let (x, v, w_b, t) = (w.balls.pos[0], w.balls.vel[0], w.balls.omega[0], w.time);
        let lever = r - 0.5 * (r - x.z);
        let xc = x - DVec3::Z * lever;
        let pivot = pivot0 + u * t;
        let surface = u + DVec3::new(0.0, 0.0, omega).cross(xc - pivot);
        let ball_point = v + w_b.cross(-DVec3::Z * lever);
        let slip = (surface - ball_point) * DVec3::new(1.0, 1.0, 0.0);
        dv_want += slip.normalize() * (mu * g * dt);
        w.step().unwrap();

        let load = w.part_loads[0][0];
        let f_h = (load.force * DVec3::new(1.0, 1.0, 0.0)).length();
        let f_n = -load.force.z;
        assert!(
            (f_h - mu * f_n).abs() <= 1e-9 * mu * f_n,
            "horizontal force {f_h} N against mu F_n = {} N",
            mu * f_n
        );
        let t = w.time;
        let x = w.balls.pos[0];
        let xc = x - DVec3::Z * (r - 0.5 * (r - x.z));
        let (s, c) = (omega * t).sin_cos();
        let d = ref0 - pivot0;
        let reference = pivot0 + u * t + DVec3::new(c * d.x - s * d.y, s * d.x + c * d.y, d.z);
        let want = (xc - reference).cross(load.force);
        assert!(
            (load.torque - want).length() <= 1e-10 * want.length(),
            "moment {} about the moving reference where (x_c - ref) x F = {want}",
            load.torque
        );
    }
    let dv = w.balls.vel[0] - v0;
    println!(
        "change of velocity {dv}, closed form {dv_want}: {:.2e} relative",
        (dv - dv_want).length() / dv_want.length()
    );
    assert!(
        (dv - dv_want).length() <= 1e-4 * dv_want.length(),
        "change of velocity {dv} where sliding toward the surface velocity gives {dv_want}"
    );
}
