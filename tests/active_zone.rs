//! The active zone ([`soilbin::engine::ActiveZone`]): balls far ahead of the moving tools are
//! held still, their wall loads still counted, and released once the tools come near.

use glam::DVec3;
use soilbin::engine::geometry::{Plane, Revolved};
use soilbin::engine::*;

/// Ball radius [m], density [kg/m^3], ball and wall stiffness [N/m].
const R: f64 = 0.01;
const RHO: f64 = 2650.0;
const KN: f64 = 1e6;
/// Verlet skin [m].
const SKIN: f64 = 1e-3;
/// Tool speed along +x [m/s].
const V: f64 = 1.0;

fn floor() -> Tool {
    Tool {
        name: "floor".into(),
        parts: vec![ToolPart {
            name: "floor".into(),
            shape: Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
            material: ToolMaterial::new(KN, KN, 0.5),
        }],
        motion: Motion::fixed(),
        reference: DVec3::ZERO,
    }
}

/// A roller (cylinder of radius 0.02 m across y, centred at (0, 0, 0.3)) moving at V along
/// +x, well above every ball: it touches none, it only drives the zone. Its foremost reach
/// is x(t) plus its bounding sphere's radius.
fn roller() -> Tool {
    let c = DVec3::new(0.0, 0.0, 0.3);
    Tool {
        name: "roller".into(),
        parts: vec![ToolPart {
            name: "drum".into(),
            shape: Shape::Revolved(Revolved::cylinder(
                c - DVec3::new(0.0, 0.05, 0.0),
                DVec3::Y,
                0.02,
                0.1,
            )),
            material: ToolMaterial::new(KN, KN, 0.5),
        }],
        motion: Motion {
            pivot: c,
            ..Motion::translation(DVec3::new(V, 0.0, 0.0))
        },
        reference: c,
    }
}

fn params() -> SimParams {
    SimParams {
        gravity: DVec3::ZERO,
        skin: SKIN,
        ..SimParams::default()
    }
}

/// A ball pressed `delta` [m] into the floor at `x` [m], at rest (gravity off, so the floor
/// pushes it up with K delta, K the series stiffness KN / 2).
fn pressed_ball(x: f64, delta: f64) -> BallSpec {
    BallSpec::new(DVec3::new(x, 0.0, R - delta), R, RHO, KN, KN, 0.5)
}

/// A held ball stays where it is, bit for bit, and the floor still carries its contact force
/// (K delta, closed form, to 1e-9 relative) at every step while it is held; it is released
/// once the roller's reach plus the zone's distance comes within a skin of it, and the floor
/// then pushes it up. A ball near the roller is never held.
#[test]
fn a_held_ball_keeps_its_place_and_its_wall_load_until_the_tool_comes_near() {
    let delta = 1e-6;
    let (x_near, x_far) = (0.0, 0.6);
    let ahead = 0.2;
    let balls = [pressed_ball(x_near, delta), pressed_ball(x_far, delta)];
    let mut w = World::new(params(), &balls, vec![floor(), roller()], None).unwrap();
    // The drum's bounding sphere: half its length and its radius.
    let reach = (0.05f64 * 0.05 + 0.02 * 0.02).sqrt();
    let (c, r) = w.tools[1].parts[0].shape.bounding_sphere().unwrap();
    assert!((r - reach).abs() < 1e-12 && (c - DVec3::new(0.0, 0.0, 0.3)).length() < 1e-12);
    w.set_active_zone(Some(ahead)).unwrap();
    let z0 = w.balls.pos[1];
    let k = 0.5 * KN;
    // The roller's reach plus the zone meets the far ball after this long [s].
    let t_release = (x_far - reach - ahead) / V;
    assert!(t_release > 0.2, "{t_release}");
    let mut held_steps = 0;
    let mut released_at = None;
    while w.time < t_release + 0.05 {
        w.step().unwrap();
        let front = w.time * V + reach + ahead;
        let held = w.active_zone().unwrap().held(2) == 1;
        if front < x_far - 2.0 * SKIN {
            assert!(held, "released at t = {} s, front {front} m", w.time);
            assert_eq!(w.balls.pos[1], z0, "a held ball moved");
            // Both balls press the floor; the near one has moved, the far one has not.
            let near_load = k * (R - w.balls.pos[0].z).max(0.0);
            let fz = -w.part_loads[0][0].force.z;
            let far_load = fz - near_load;
            let err = (far_load - k * delta).abs() / (k * delta);
            // The near ball's own load is K times its overlap (no dashpot here).
            assert!(
                err < 1e-9,
                "floor load of the held ball {far_load} N, K delta {}",
                k * delta
            );
            held_steps += 1;
        } else if front > x_far + 2.0 * SKIN {
            assert!(!held, "still held at t = {} s, front {front} m", w.time);
            released_at.get_or_insert(w.time);
        }
    }
    assert!(held_steps > 1000, "{held_steps} steps held");
    assert!(released_at.is_some());
    // Released, the floor pushes it up; the near ball was free from the start and is rising
    // (it has moved off its start).
    assert!(w.balls.pos[1].z > z0.z, "the released ball did not rise");
    assert!(w.balls.pos[0].z > R - delta, "the near ball did not rise");
}

/// Balls that feel nothing (apart from one another by less than the skin, so that their
/// pairs are listed, at rest, gravity off) held by the zone for a whole run change no bit of
/// anything else: the state hash, which covers every ball, pair and tool contact, is the same
/// with and without the zone, while a cluster of pressed balls near the start pushes itself
/// apart, and the zone held the far balls to the end.
#[test]
fn holding_balls_that_feel_nothing_changes_no_bit_of_the_rest() {
    let mut balls = Vec::new();
    // Near: a row of balls overlapping by 1 um, pressed into the floor too.
    for k in 0..8 {
        balls.push(pressed_ball(k as f64 * (2.0 * R - 1e-6), 1e-6));
    }
    // Far: a row with gaps of a fifth of the skin, clear of the floor, stored after the near
    // row (balls are stored along x).
    for k in 0..8 {
        let x = 1.0 + k as f64 * (2.0 * R + 0.2 * SKIN);
        balls.push(BallSpec::new(
            DVec3::new(x, 0.0, R + 0.2 * SKIN),
            R,
            RHO,
            KN,
            KN,
            0.5,
        ));
    }
    let run = |zone: Option<f64>| {
        let mut w = World::new(params(), &balls, vec![floor(), roller()], None).unwrap();
        w.set_active_zone(zone).unwrap();
        w.run(3000).unwrap();
        (
            w.state_hash(),
            w.active_zone().map(|z| z.held(w.balls.len())),
            w,
        )
    };
    let (h_free, _, free) = run(None);
    let (h_zone, held, zoned) = run(Some(0.3));
    // The near row moved: the test has something to compare.
    let moved = (free.balls.pos[0] - balls[0].pos).length();
    assert!(moved > 1e-7, "the near row moved {moved} m");
    assert_eq!(held, Some(8), "the zone held {held:?} balls at the end");
    assert!(free.pairs.len() >= 14, "{} pairs listed", free.pairs.len());
    assert_eq!(free.time, zoned.time);
    assert_eq!(h_free, h_zone, "holding idle balls changed the state");
}

/// Bad settings are refused with the reason: less than the largest radius plus two skins
/// ahead (a tool moving a skin between the zone's updates could then reach a held ball), not
/// finite, a tool travelling along -x, and periodic x sides.
#[test]
fn an_active_zone_too_short_against_travel_or_on_periodic_x_is_refused() {
    let balls = [pressed_ball(0.0, 0.0)];
    let mut w = World::new(params(), &balls, vec![floor(), roller()], None).unwrap();
    let min = R + 2.0 * SKIN;
    assert_eq!(ActiveZone::min_ahead(R, SKIN), min);
    for bad in [0.0, 2.0 * SKIN, 0.999 * min, f64::NAN, f64::INFINITY] {
        let e = w.set_active_zone(Some(bad)).unwrap_err();
        assert!(e.0.contains("plus two skins"), "{}", e.0);
    }
    assert!(w.set_active_zone(Some(min)).is_ok());
    assert!(w.set_active_zone(None).is_ok());
    assert!(w.active_zone().is_none());
    let pbc = PeriodicBox {
        lo: DVec3::new(-0.1, -0.1, 0.0),
        hi: DVec3::new(0.1, 0.1, 1.0),
        x: true,
        y: false,
    };
    let mut p = World::new(params(), &balls, vec![floor(), roller()], Some(pbc)).unwrap();
    let e = p.set_active_zone(Some(0.1)).unwrap_err();
    assert!(e.0.contains("periodic"), "{}", e.0);
    let mut back = roller();
    back.motion.velocity = DVec3::new(-V, 0.0, 0.0);
    let b = World::new(params(), &balls, vec![floor(), back], None).unwrap();
    let e = b.check_active_zone(0.1).unwrap_err();
    assert!(e.0.contains("-x") && e.0.contains("roller"), "{}", e.0);
}

/// A free ball meets a held one as a fixed neighbour: pressed `delta` into a held ball
/// (gravity off, no dashpot), it feels K delta before the first step (K the series stiffness
/// KN / 2, to 1e-9 relative) and leaves at the speed a ball pushed off a fixed spring gets,
/// delta sqrt(K / m) (within 0.5%), while the held ball keeps its place bit for bit.
#[test]
fn a_free_ball_meets_a_held_one_as_a_fixed_neighbour() {
    let delta = 1e-5;
    let ahead = 0.1;
    // The roller's reach plus the zone ends at x = 0.054 + 0.1; the free ball's centre lies
    // behind that, its neighbour's beyond it.
    let front = (0.05f64 * 0.05 + 0.02 * 0.02).sqrt() + ahead;
    let xa = front - 0.5 * R;
    let xb = xa + 2.0 * R - delta;
    assert!(xb > front + 2.0 * SKIN);
    let up = DVec3::new(0.0, 0.0, 0.1);
    let balls = [
        BallSpec::new(DVec3::new(xa, 0.0, 0.0) + up, R, RHO, KN, KN, 0.5),
        BallSpec::new(DVec3::new(xb, 0.0, 0.0) + up, R, RHO, KN, KN, 0.5),
    ];
    let mut slow = roller();
    slow.motion.velocity = DVec3::new(0.01, 0.0, 0.0);
    let k = 0.5 * KN;
    let m = RHO * 4.0 / 3.0 * std::f64::consts::PI * R.powi(3);
    // About 500 steps over the contact's half period pi sqrt(m / K).
    let fine = SimParams {
        time_step: TimeStep::Fixed(std::f64::consts::PI * (m / k).sqrt() / 500.0),
        ..params()
    };
    let mut w = World::new(fine, &balls, vec![floor(), slow], None).unwrap();
    w.set_active_zone(Some(ahead)).unwrap();
    assert_eq!(w.active_zone().unwrap().n_move, 1);
    // The forces of the state before the first step.
    w.prime();
    let f = w.balls.force[0];
    assert!(
        (f.x + k * delta).abs() < 1e-9 * k * delta,
        "force {f} N, K delta {}",
        k * delta
    );
    let xb0 = w.balls.pos[1];
    // A quarter period of sqrt(K / m) closes the contact; run well past it.
    let quarter = 0.5 * std::f64::consts::PI * (m / k).sqrt();
    while w.time < 4.0 * quarter {
        w.step().unwrap();
        assert_eq!(w.balls.pos[1], xb0, "the held ball moved");
        assert_eq!(w.active_zone().unwrap().n_move, 1, "released too early");
    }
    let v = w.balls.vel[0];
    let want = delta * (k / m).sqrt();
    assert!(
        (v.x + want).abs() < 5e-3 * want,
        "left at {} m/s, closed form {want}",
        v.x
    );
}
