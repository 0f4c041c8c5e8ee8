//! A tool turning about an axis: contacts see the surface velocity omega x r at the contact
//! point, and the moment on the tool is taken about its moving reference point.

use glam::DVec3;
use soilbin::engine::geometry::Plane;
use soilbin::engine::*;

#[test]
fn turntable_drags_a_ball_with_its_surface_velocity_and_feels_the_moment() {
    let (r, mu, g, omega, x0): (f64, f64, f64, f64, f64) = (0.01, 0.4, 9.81, 2.0, 0.2);
    let params = SimParams {
        gravity: DVec3::new(0.0, 0.0, -g),
        time_step: TimeStep::Fixed(2e-6),
        ..SimParams::default()
    };
    let kn = 1e6;
    let ball = BallSpec::new(
        DVec3::new(
            x0,
            0.0,
            r - 2650.0 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) * g / (0.5 * kn),
        ),
        r,
        2650.0,
        kn,
        kn,
        mu,
    );
    // A plane z = 0 spinning about the z axis through the origin: surface speed omega x0 in +y.
    let table = Tool {
        name: "turntable".into(),
        parts: vec![ToolPart {
            name: "table".into(),
            shape: Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
            material: ToolMaterial::new(kn, kn, mu),
        }],
        motion: Motion {
            angular_velocity: DVec3::new(0.0, 0.0, omega),
            ..Motion::fixed()
        },
        reference: DVec3::ZERO,
    };
    let mut w = World::new(params, &[ball], vec![table], None).unwrap();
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
