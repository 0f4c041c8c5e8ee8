//! Triangle meshes and solids of revolution as tool surfaces: a tessellated flat must act
//! exactly like an analytic plane (physics.md, "Linear contact": one contact, overlap R minus
//! the distance to the closest surface point, shear history carried), a concave corner gives
//! two contacts and a convex ridge one, a fast blade lets no ball through, and a cone reports
//! the hand-computed closest points and normals.
#![allow(clippy::type_complexity, clippy::needless_range_loop)]

use glam::{DQuat, DVec3};
use soilbin::engine::geometry::{
    MAX_PART_CONTACTS, Plane, PointSet, Revolved, SurfacePoint, TriMesh, select_contacts,
};
use soilbin::engine::*;

/// A small deterministic generator (splitmix64), so the tests need no extra crate.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn f(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [a, b).
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f()
    }
}

const RHO: f64 = 2650.0;
const TOOL_K: f64 = 1e9;

fn series(a: f64, b: f64) -> f64 {
    a * b / (a + b)
}

fn part(name: &str, shape: Shape, kn: f64, ks: f64, mu: f64) -> ToolPart {
    ToolPart {
        name: name.into(),
        shape,
        material: ToolMaterial::new(kn, ks, mu),
    }
}

fn tool(name: &str, parts: Vec<ToolPart>, motion: Motion) -> Tool {
    Tool {
        name: name.into(),
        parts,
        motion,
        reference: DVec3::ZERO,
    }
}

fn rel(a: DVec3, b: DVec3, scale: f64) -> f64 {
    (a - b).length() / scale
}

/// An irregular flat mesh at z = 0 over [0, n h]^2: interior vertices jittered in x and y,
/// each square split along a random diagonal, triangles counter-clockwise seen from +z.
/// `pins` move chosen vertices (i, j) to given (x, y), so that a ball path crosses them.
fn irregular_floor(
    n: usize,
    h: f64,
    seed: u64,
    pins: &[((usize, usize), (f64, f64))],
) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut rng = Rng(seed);
    let idx = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut v = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let interior = i > 0 && i < n && j > 0 && j < n;
            let (dx, dy) = if interior {
                (rng.range(-0.25, 0.25) * h, rng.range(-0.25, 0.25) * h)
            } else {
                (0.0, 0.0)
            };
            v.push(DVec3::new(i as f64 * h + dx, j as f64 * h + dy, 0.0));
        }
    }
    for &((i, j), (x, y)) in pins {
        v[idx(i, j) as usize] = DVec3::new(x, y, 0.0);
    }
    let mut t = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
            if rng.f() < 0.5 {
                t.push([a, b, c]);
                t.push([a, c, d]);
            } else {
                t.push([a, b, d]);
                t.push([b, c, d]);
            }
        }
    }
    (v, t)
}

/// Index of the triangle whose (x, y) projection holds `p`, if any.
fn triangle_under(v: &[DVec3], t: &[[u32; 3]], p: DVec3) -> Option<usize> {
    let cross2 =
        |a: DVec3, b: DVec3, c: DVec3| (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    t.iter().position(|tr| {
        let (a, b, c) = (v[tr[0] as usize], v[tr[1] as usize], v[tr[2] as usize]);
        cross2(a, b, p) >= 0.0 && cross2(b, c, p) >= 0.0 && cross2(c, a, p) >= 0.0
    })
}

/// Distance from `p` (x, y) to the nearest mesh vertex and to the nearest triangle edge.
fn nearest_vertex_and_edge(v: &[DVec3], t: &[[u32; 3]], p: DVec3) -> (f64, f64) {
    let p = DVec3::new(p.x, p.y, 0.0);
    let dv = v
        .iter()
        .map(|q| (*q - p).length())
        .fold(f64::INFINITY, f64::min);
    let mut de = f64::INFINITY;
    for tr in t {
        for k in 0..3 {
            let a = v[tr[k] as usize];
            let b = v[tr[(k + 1) % 3] as usize];
            let ab = b - a;
            let s = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
            de = de.min((a + ab * s - p).length());
        }
    }
    (dv, de)
}

/// A ball pressed onto an irregular 10 x 10 (200 triangle) flat mesh by gravity, sliding and
/// then rolling across it under a horizontal gravity component (so that an elastic, stuck
/// shear force is carried from triangle to triangle), run side by side with the same ball on
/// an analytic Plane. Normal and tangential tool force, ball velocity and spin must agree at
/// every step to 1e-9 relative (a tessellated flat is the same surface; round-off is ~1e-15).
#[test]
fn flat_mesh_matches_plane_across_edges_and_vertices() {
    let r = 0.01;
    let (kn, ks, mu) = (1e4, 1e4, 0.5);
    let mu_tool = 0.4;
    let g = DVec3::new(1.0, 0.3, -9.81);
    let dir = DVec3::new(1.0, 0.3, 0.0).normalize();
    let start = DVec3::new(0.03, 0.03, 0.0);
    // Pin two vertices exactly onto the straight path start + s dir, so the contact point
    // runs over vertices as well as edges.
    let on_path = |x: f64| (x, start.y + (x - start.x) * dir.y / dir.x);
    let pins = [((4, 2), on_path(0.08)), ((7, 3), on_path(0.14))];
    let (verts, tris) = irregular_floor(10, 0.02, 7, &pins);
    for tr in &tris {
        let (a, b, c) = (
            verts[tr[0] as usize],
            verts[tr[1] as usize],
            verts[tr[2] as usize],
        );
        assert!(
            (b - a).cross(c - a).z > 0.0,
            "a triangle of the test mesh is inverted"
        );
    }
    let mesh = TriMesh::new(verts.clone(), tris.clone(), 0.02);

    let mut ball = BallSpec::new(DVec3::ZERO, r, RHO, kn, ks, mu);
    let k_n = series(kn, TOOL_K);
    // Start at the static overlap m g_z / K^n, moving along `dir`, spinning at 0.3 times the
    // rolling rate (so it slides first, then sticks and rolls) plus a twist about z.
    let u0 = ball.mass() * 9.81 / k_n;
    ball.pos = start + DVec3::new(0.0, 0.0, r - u0);
    ball.vel = dir * 0.2;
    ball.omega = DVec3::Z.cross(ball.vel) / r * 0.3 + DVec3::Z * 4.0;
    let params = SimParams {
        gravity: g,
        ..Default::default()
    };
    let plane = Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z));
    let mut wp = World::new(
        params.clone(),
        &[ball],
        vec![tool(
            "floor",
            vec![part("f", plane, TOOL_K, TOOL_K, mu_tool)],
            Motion::fixed(),
        )],
        None,
    )
    .unwrap();
    let mut wm = World::new(
        params,
        &[ball],
        vec![tool(
            "floor",
            vec![part("f", Shape::Mesh(mesh), TOOL_K, TOOL_K, mu_tool)],
            Motion::fixed(),
        )],
        None,
    )
    .unwrap();

    let mut tri_changes = 0;
    let mut last_tri = None;
    let mut min_vertex: f64 = f64::INFINITY;
    let mut min_edge: f64 = f64::INFINITY;
    let (mut stick_steps, mut slip_steps) = (0, 0);
    let (mut worst_n, mut worst_t, mut worst_v): (f64, f64, f64) = (0.0, 0.0, 0.0);
    for step in 0..850 {
        wp.step().unwrap();
        wm.step().unwrap();
        assert_eq!(
            wp.dt_info.dt, wm.dt_info.dt,
            "step {step}: time steps differ"
        );
        let (lp, lm) = (wp.part_loads[0][0], wm.part_loads[0][0]);
        assert_eq!(lp.contacts, 1, "step {step}: plane contacts");
        assert_eq!(
            lm.contacts, 1,
            "step {step}: mesh contacts (duplicates not removed?)"
        );
        let (fp, fm) = (lp.force, lm.force);
        let (fnp, fnm) = (fp.z, fm.z);
        let (ftp, ftm) = (DVec3::new(fp.x, fp.y, 0.0), DVec3::new(fm.x, fm.y, 0.0));
        let en = (fnm - fnp).abs() / fnp.abs();
        let et = (ftm - ftp).length() / ftp.length().max(1e-6 * fnp.abs());
        let vp = wp.balls.vel[0];
        let ev = rel(wm.balls.vel[0], vp, vp.length()).max(rel(
            wm.balls.omega[0],
            wp.balls.omega[0],
            wp.balls.omega[0].length(),
        ));
        worst_n = worst_n.max(en);
        worst_t = worst_t.max(et);
        worst_v = worst_v.max(ev);
        // Tolerance 1e-9 relative, normal and tangential force and velocities.
        assert!(
            en <= 1e-9,
            "step {step}: normal force mesh {fnm} vs plane {fnp} (rel {en:.2e})"
        );
        assert!(
            et <= 1e-9,
            "step {step}: tangential force mesh {ftm} vs plane {ftp} (rel {et:.2e})"
        );
        assert!(
            ev <= 1e-9,
            "step {step}: velocity/spin differ (rel {ev:.2e})"
        );
        if ftp.length() < 0.99 * mu_tool * fnp.abs() {
            stick_steps += 1;
        } else {
            slip_steps += 1;
        }
        let x = wm.balls.pos[0];
        let tri = triangle_under(&verts, &tris, x);
        assert!(tri.is_some(), "step {step}: the ball left the mesh at {x}");
        if last_tri.is_some() && tri != last_tri {
            tri_changes += 1;
        }
        last_tri = tri;
        let (dv, de) = nearest_vertex_and_edge(&verts, &tris, x);
        min_vertex = min_vertex.min(dv);
        min_edge = min_edge.min(de);
    }
    println!(
        "mesh vs plane: worst rel normal {worst_n:.2e}, tangential {worst_t:.2e}, velocity {worst_v:.2e}; \
         {tri_changes} triangle changes, nearest vertex {min_vertex:.2e} m, edge {min_edge:.2e} m, \
         {slip_steps} slipping and {stick_steps} sticking steps"
    );
    // The run must actually exercise what it claims to.
    assert!(tri_changes >= 10, "only {tri_changes} triangle changes");
    assert!(
        min_vertex < 2e-4,
        "the contact never came near a vertex ({min_vertex} m)"
    );
    assert!(
        slip_steps >= 10 && stick_steps >= 500,
        "slip {slip_steps}, stick {stick_steps}"
    );
}

/// Two flat rectangles meeting along y at x = 0, z = 0: a floor (normal +z, x in [0, l]) and
/// a wall (normal +x, z in [0, l]), each tessellated n x n.
fn corner_mesh(l: f64, n: usize) -> (Vec<DVec3>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    let mut t = Vec::new();
    let h = l / n as f64;
    // Floor: (x, y) grid, y in [-l/2, l/2].
    for face in 0..2 {
        let base = v.len() as u32;
        for j in 0..=n {
            for i in 0..=n {
                let (a, b) = (i as f64 * h, -0.5 * l + j as f64 * h);
                v.push(if face == 0 {
                    DVec3::new(a, b, 0.0)
                } else {
                    DVec3::new(0.0, b, a)
                });
            }
        }
        let idx = |i: usize, j: usize| base + (j * (n + 1) + i) as u32;
        for j in 0..n {
            for i in 0..n {
                let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                if face == 0 {
                    // (x, y) counter-clockwise from +z.
                    t.push([a, b, c]);
                    t.push([a, c, d]);
                } else {
                    // (z, y) axes: seen from +x, counter-clockwise is the reverse.
                    t.push([a, c, b]);
                    t.push([a, d, c]);
                }
            }
        }
    }
    (v, t)
}

/// A ball in a concave 90 degree corner of a mesh (floor plus wall) gets two contacts and the
/// force of two plane contacts: at rest, F = -K^n (U_wall x + U_floor z) exactly (1e-12
/// relative); then sliding along the corner under gravity pressing it into both faces, the
/// mesh force equals the sum of a two-plane world's part loads at every step (1e-9).
#[test]
fn concave_corner_gives_two_contacts() {
    let r = 0.01;
    let (kn, ks, mu) = (1e4, 1e4, 0.5);
    let k_n = series(kn, TOOL_K);
    let (v, t) = corner_mesh(0.1, 5);
    for tr in &t {
        let (a, b, c) = (v[tr[0] as usize], v[tr[1] as usize], v[tr[2] as usize]);
        let nrm = (b - a).cross(c - a);
        assert!(nrm.x > 0.0 || nrm.z > 0.0, "corner mesh orientation");
    }
    let mesh = Shape::Mesh(TriMesh::new(v, t, 0.02));
    let (u_wall, u_floor) = (2e-5, 1e-5);
    let mut ball = BallSpec::new(
        DVec3::new(r - u_wall, 0.013, r - u_floor),
        r,
        RHO,
        kn,
        ks,
        mu,
    );
    let p0 = SimParams {
        gravity: DVec3::ZERO,
        ..Default::default()
    };
    let mesh_world = |p: SimParams, b: BallSpec| {
        World::new(
            p,
            &[b],
            vec![tool(
                "corner",
                vec![part("c", mesh.clone(), TOOL_K, TOOL_K, 0.4)],
                Motion::fixed(),
            )],
            None,
        )
        .unwrap()
    };
    let plane_world = |p: SimParams, b: BallSpec| {
        World::new(
            p,
            &[b],
            vec![tool(
                "corner",
                vec![
                    part(
                        "floor",
                        Shape::Plane(Plane::new(DVec3::ZERO, DVec3::Z)),
                        TOOL_K,
                        TOOL_K,
                        0.4,
                    ),
                    part(
                        "wall",
                        Shape::Plane(Plane::new(DVec3::ZERO, DVec3::X)),
                        TOOL_K,
                        TOOL_K,
                        0.4,
                    ),
                ],
                Motion::fixed(),
            )],
            None,
        )
        .unwrap()
    };
    let mut w = mesh_world(p0.clone(), ball);
    w.prime();
    let l = w.part_loads[0][0];
    assert_eq!(
        l.contacts, 2,
        "a ball in a concave corner must have 2 contacts"
    );
    let expect = -k_n * DVec3::new(u_wall, 0.0, u_floor);
    let e = rel(l.force, expect, expect.length());
    println!(
        "corner at rest: force {} vs {} (rel {e:.2e})",
        l.force, expect
    );
    // Tolerance 1e-12 relative.
    assert!(
        e <= 1e-12,
        "corner force {} vs closed form {}",
        l.force,
        expect
    );

    // Sliding along the corner (edges of both faces crossed), pressed by gravity into both.
    ball.vel = DVec3::new(0.0, 0.3, 0.0);
    ball.omega = DVec3::new(2.0, 0.0, 5.0);
    let p1 = SimParams {
        gravity: DVec3::new(-4.0, 0.0, -9.81),
        ..Default::default()
    };
    // Start at the static overlaps m g / K^n of both faces.
    let m = ball.mass();
    ball.pos = DVec3::new(r - m * 4.0 / k_n, 0.013, r - m * 9.81 / k_n);
    let mut wm = mesh_world(p1.clone(), ball);
    let mut wp = plane_world(p1, ball);
    let mut worst: f64 = 0.0;
    for step in 0..300 {
        wm.step().unwrap();
        wp.step().unwrap();
        let lm = wm.part_loads[0][0];
        let (la, lb) = (wp.part_loads[0][0], wp.part_loads[0][1]);
        assert_eq!(
            la.contacts + lb.contacts,
            2,
            "step {step}: two-plane world lost a contact"
        );
        assert_eq!(lm.contacts, 2, "step {step}: mesh corner contacts");
        let fp = la.force + lb.force;
        let e = rel(lm.force, fp, fp.length());
        worst = worst.max(e);
        // Tolerance 1e-9 relative.
        assert!(
            e <= 1e-9,
            "step {step}: corner mesh force {} vs two planes {} (rel {e:.2e})",
            lm.force,
            fp
        );
        let ev = rel(wm.balls.vel[0], wp.balls.vel[0], wp.balls.vel[0].length());
        assert!(ev <= 1e-9, "step {step}: velocities differ (rel {ev:.2e})");
    }
    let y_end = wm.balls.pos[0].y;
    println!("corner sliding: worst rel force {worst:.2e}, ball y 0.013 -> {y_end:.4}");
    assert!(
        y_end > 0.013 + 0.02,
        "the ball did not slide across triangle edges (y = {y_end})"
    );
}

/// A ball resting on the convex ridge of a box mesh (30 degrees off the top face, away from
/// the face diagonals), and one on a box corner: exactly one contact each, F = -K^n U n with n
/// from the ridge (corner) point to the ball centre (1e-12 relative).
#[test]
fn convex_edge_and_vertex_give_one_contact() {
    let r = 0.01;
    let (kn, ks, mu) = (1e4, 1e4, 0.5);
    let k_n = series(kn, TOOL_K);
    let (v, t) =
        soilbin::scenario::build::box_mesh(DVec3::ZERO, DVec3::splat(0.1), DQuat::IDENTITY);
    let shape = Shape::Mesh(TriMesh::new(v, t, 0.02));
    let u = 3e-5;
    let phi = 30f64.to_radians();
    let cases = [
        // (surface point, outward direction)
        (
            DVec3::new(0.05, 0.013, 0.05),
            DVec3::new(phi.cos(), 0.0, phi.sin()),
        ),
        (
            DVec3::new(-0.021, -0.05, 0.05),
            DVec3::new(0.0, -(0.3f64.cos()), 0.3f64.sin()),
        ),
        (DVec3::splat(0.05), DVec3::new(1.0, 2.0, 1.5).normalize()),
    ];
    for (k, (p, n)) in cases.into_iter().enumerate() {
        let ball = BallSpec::new(p + n * (r - u), r, RHO, kn, ks, mu);
        let mut w = World::new(
            SimParams {
                gravity: DVec3::ZERO,
                ..Default::default()
            },
            &[ball],
            vec![tool(
                "box",
                vec![part("b", shape.clone(), TOOL_K, TOOL_K, 0.4)],
                Motion::fixed(),
            )],
            None,
        )
        .unwrap();
        w.prime();
        let l = w.part_loads[0][0];
        let expect = -k_n * u * n;
        let e = rel(l.force, expect, expect.length());
        println!(
            "convex case {k}: contacts {}, force {} vs {} (rel {e:.2e})",
            l.contacts, l.force, expect
        );
        assert_eq!(
            l.contacts, 1,
            "convex case {k}: a ball on a ridge/corner must have 1 contact"
        );
        // Tolerance 1e-12 relative.
        assert!(
            e <= 1e-12,
            "convex case {k}: force {} vs {}",
            l.force,
            expect
        );
    }
}

/// A blade (closed box mesh 0.1 m wide, 0.01 m thick, 0.3 m tall) driven at 5 m/s through a
/// settled bed of ~380 balls in a plane container: no ball centre may ever be inside the blade
/// and no ball may pass from its front to its back through it (an exact, geometric check).
#[test]
fn blade_at_5_m_s_lets_no_ball_through() {
    let r = 0.01;
    let (kn, ks, mu) = (1e5, 1e5, 0.5);
    let (lx, ly) = (0.3, 0.2);
    let mut rng = Rng(11);
    let mut specs = Vec::new();
    let s = 2.1 * r;
    for kz in 0..3 {
        for ky in 0..9 {
            for kx in 0..14 {
                let p = DVec3::new(
                    r + 0.0005 + kx as f64 * s + rng.range(-1e-4, 1e-4),
                    r + 0.0005 + ky as f64 * s + rng.range(-1e-4, 1e-4),
                    r + 0.0005 + kz as f64 * s,
                );
                specs.push(BallSpec::new(p, r * rng.range(0.95, 1.0), RHO, kn, ks, mu));
            }
        }
    }
    let wall = |p: DVec3, n: DVec3, name: &str| {
        part(name, Shape::Plane(Plane::new(p, n)), TOOL_K, TOOL_K, 0.4)
    };
    let container = tool(
        "container",
        vec![
            wall(DVec3::ZERO, DVec3::Z, "floor"),
            wall(DVec3::ZERO, DVec3::X, "x0"),
            wall(DVec3::new(lx, 0.0, 0.0), -DVec3::X, "x1"),
            wall(DVec3::ZERO, DVec3::Y, "y0"),
            wall(DVec3::new(0.0, ly, 0.0), -DVec3::Y, "y1"),
        ],
        Motion::fixed(),
    );
    // Blade: thickness along x, width along y, height along z; starts behind the x = 0 wall.
    let (thick, width, height) = (0.01, 0.1, 0.3);
    let (z_bot, yc) = (0.002, 0.5 * ly);
    let c0 = DVec3::new(-0.002 - 0.5 * thick, yc, z_bot + 0.5 * height);
    let (bv, bt) =
        soilbin::scenario::build::box_mesh(c0, DVec3::new(thick, width, height), DQuat::IDENTITY);
    let settle_s = 0.25;
    let speed = 5.0;
    let blade = tool(
        "blade",
        vec![part(
            "blade",
            Shape::Mesh(TriMesh::new(bv, bt, 0.02)),
            TOOL_K,
            TOOL_K,
            0.4,
        )],
        Motion {
            velocity: DVec3::new(speed, 0.0, 0.0),
            start_s: settle_s,
            ..Motion::fixed()
        },
    );
    let mut w = World::new(
        SimParams {
            local_damping: 0.7,
            ..Default::default()
        },
        &specs,
        vec![container, blade],
        None,
    )
    .unwrap();
    while w.time < settle_s {
        w.step().unwrap();
    }
    let ke_settled = w.balls.kinetic_energy();
    w.params.local_damping = 0.1;
    let n = w.balls.len();
    let blade_x = |t: f64| c0.x + speed * (t - settle_s).max(0.0);
    let in_shadow =
        |p: DVec3| (p.y - yc).abs() < 0.5 * width && p.z > z_bot && p.z < z_bot + height;
    let mut prev: Vec<(bool, f64)> = (0..n)
        .map(|b| {
            (
                in_shadow(w.balls.pos[b]),
                w.balls.pos[b].x - blade_x(w.time),
            )
        })
        .collect();
    let mut max_contacts = 0;
    let mut max_force: f64 = 0.0;
    let mut inside = 0;
    let mut crossed = 0;
    let mut pushed_front = 0;
    let end_x = 0.2;
    while blade_x(w.time) < end_x {
        w.step().unwrap();
        let bx = blade_x(w.time);
        let pose_x = w.pose(1).to_world(c0).x;
        assert!(
            (pose_x - bx).abs() < 1e-12,
            "blade pose {pose_x} vs expected {bx}"
        );
        let l = w.part_loads[1][0];
        max_contacts = max_contacts.max(l.contacts);
        max_force = max_force.max(l.force.length());
        for b in 0..n {
            let p = w.balls.pos[b];
            let sh = in_shadow(p);
            let xr = p.x - bx;
            if sh && xr.abs() < 0.5 * thick {
                inside += 1;
                println!(
                    "step {}: ball {b} centre inside the blade at {p} (blade x {bx})",
                    w.step
                );
            }
            let (psh, pxr) = prev[b];
            if sh && psh && pxr > 0.0 && xr < 0.0 {
                crossed += 1;
                println!(
                    "step {}: ball {b} crossed the blade front to back at {p}",
                    w.step
                );
            }
            prev[b] = (sh, xr);
        }
    }
    for b in 0..n {
        let p = w.balls.pos[b];
        if in_shadow(p) && p.x - blade_x(w.time) > 0.0 {
            pushed_front += 1;
        }
    }
    println!(
        "blade: {n} balls, settled KE {ke_settled:.2e} J, max {max_contacts} contacts, max |F| {max_force:.1} N, \
         {pushed_front} balls ahead in its path at the end; {inside} inside, {crossed} crossings"
    );
    assert!(
        ke_settled < 1e-3,
        "the bed did not settle (KE {ke_settled} J)"
    );
    assert!(
        max_contacts >= 10 && max_force > 1.0,
        "the blade barely touched the bed"
    );
    assert_eq!(inside, 0, "ball centres inside the blade");
    assert_eq!(crossed, 0, "balls passed through the blade");
}

/// Bug: a ball centre exactly on the surface of a solid of revolution (a cylinder's side, a
/// cone's side, an end face) got the segment's inward normal, so the contact pushed the ball
/// into the solid. Each such point now gets the outward normal, at distance 0.
#[test]
fn a_centre_exactly_on_a_revolved_surface_gets_the_outward_normal() {
    let cyl = Revolved::cylinder(DVec3::ZERO, DVec3::Z, 0.02, 0.1);
    let (rb, h) = (0.01, 0.03);
    let cone = Revolved::cone(DVec3::ZERO, DVec3::Z, rb, h, None);
    let side = DVec3::new(h, 0.0, -rb).normalize();
    // (solid, point on its surface, outward normal there)
    let cases = [
        (&cyl, DVec3::new(0.02, 0.0, 0.05), DVec3::X),
        (&cyl, DVec3::new(0.0, 0.01, 0.1), DVec3::Z),
        (&cyl, DVec3::new(0.005, 0.0, 0.0), -DVec3::Z),
        (&cone, DVec3::new(0.5 * rb, 0.0, 0.5 * h), side),
    ];
    for (k, (solid, y, n)) in cases.iter().enumerate() {
        let mut ps = PointSet::default();
        solid.closest(*y, 1e-3, &mut ps);
        let on: Vec<&SurfacePoint> = ps.pts[..ps.len].iter().filter(|p| p.dist == 0.0).collect();
        assert_eq!(on.len(), 1, "case {k}: {:?}", &ps.pts[..ps.len]);
        assert!(
            (on[0].n - *n).length() <= 1e-12,
            "case {k}: normal {} where outward is {n}",
            on[0].n
        );
    }
}

/// Hand-computed closest points of a 30 degree cone (ASABE S313.3 base 20.27 mm, shaft
/// 15.88 mm) with its shaft: points beside the side, beside the apex, above the shoulder,
/// beside the shaft, inside the cone, and in the concave shoulder-shaft corner (two contacts).
/// Points to 1e-12 of the cone height, normals and distances to 1e-12 (relative).
#[test]
fn cone_closest_points_match_hand_values() {
    let (rb, rs) = (0.5 * 20.27e-3, 0.5 * 15.88e-3);
    let th = 15f64.to_radians(); // half angle
    let h = rb / th.tan();
    let len = 0.05;
    for (apex, axis) in [
        (DVec3::ZERO, DVec3::Z),
        (
            DVec3::new(0.1, -0.2, 0.3),
            DVec3::new(1.0, -2.0, 0.5).normalize(),
        ),
    ] {
        let cone = Revolved::cone(apex, axis, rb, h, Some((rs, len)));
        // A unit radial direction at azimuth 40 degrees about the axis.
        let e1 = axis.any_orthonormal_vector();
        let e2 = axis.cross(e1);
        let u = e1 * 40f64.to_radians().cos() + e2 * 40f64.to_radians().sin();
        let at = |a: f64, rho: f64| apex + axis * a + u * rho;
        let n_side = u * th.cos() - axis * th.sin();
        let lside = (h * h + rb * rb).sqrt();
        let g = 0.003;
        // (ball centre, expected [(point, normal, dist)])
        let foot = at(0.5 * lside * th.cos(), 0.5 * lside * th.sin());
        let below = at(-0.004, 0.0011);
        let (a_in, rho_in) = (0.8 * h, 0.001);
        let d_in = a_in * th.sin() - rho_in * th.cos();
        // (ball centre, reach = ball radius, expected [(point, normal, dist)])
        let rim_y = at(h + 0.003, rb + 0.002);
        let cases: Vec<(DVec3, f64, Vec<(DVec3, DVec3, f64)>)> = vec![
            // Beside the cone side, half way up.
            (foot + n_side * g, 0.01, vec![(foot, n_side, g)]),
            // Below and beside the apex.
            (
                below,
                0.01,
                vec![(apex, (below - apex).normalize(), (below - apex).length())],
            ),
            // Just above the shoulder (the shaft is 1.1 mm away: out of reach).
            (
                at(h + 0.0005, 0.5 * (rb + rs)),
                0.001,
                vec![(at(h, 0.5 * (rb + rs)), axis, 0.0005)],
            ),
            // Beside the shaft.
            (
                at(h + 0.5 * len, rs + g),
                0.01,
                vec![(at(h + 0.5 * len, rs), u, g)],
            ),
            // Off the base rim (3.6 mm; the shaft is 4.1 mm away: out of reach).
            (
                rim_y,
                0.0038,
                vec![(
                    at(h, rb),
                    (rim_y - at(h, rb)).normalize(),
                    (0.003f64.powi(2) + 0.002f64.powi(2)).sqrt(),
                )],
            ),
            // Centre inside the cone (overlap > R): the nearest surface point, dist < 0.
            (
                at(a_in, rho_in),
                0.01,
                vec![(at(a_in, rho_in) + n_side * d_in, n_side, -d_in)],
            ),
            // The concave shoulder-shaft corner: two contacts, nearest first.
            (
                at(h + 0.002, rs + 0.001),
                0.01,
                vec![
                    (at(h + 0.002, rs), u, 0.001),
                    (at(h, rs + 0.001), axis, 0.002),
                ],
            ),
        ];
        for (k, (y, reach, expect)) in cases.iter().enumerate() {
            let mut ps = PointSet::default();
            cone.closest(*y, *reach, &mut ps);
            let mut out = [SurfacePoint {
                p: DVec3::ZERO,
                n: DVec3::Z,
                dist: 0.0,
            }; MAX_PART_CONTACTS];
            let m = select_contacts(&ps, 1e-9 * 0.01, &mut out);
            println!(
                "cone case {k}: {} candidates, {m} contacts: {:?}",
                ps.len,
                &out[..m]
            );
            assert_eq!(
                m,
                expect.len(),
                "case {k}: {m} contacts, expected {}: {:?}",
                expect.len(),
                &out[..m]
            );
            for (q, (p, n, d)) in expect.iter().enumerate() {
                let got = out[q];
                // Tolerances: 1e-12 relative (point to the cone height, normal, distance).
                assert!(
                    (got.p - *p).length() <= 1e-12 * h,
                    "case {k}.{q}: point {} vs {}",
                    got.p,
                    p
                );
                assert!(
                    (got.n - *n).length() <= 1e-12,
                    "case {k}.{q}: normal {} vs {}",
                    got.n,
                    n
                );
                assert!(
                    (got.dist - d).abs() <= 1e-12 * d.abs(),
                    "case {k}.{q}: dist {} vs {}",
                    got.dist,
                    d
                );
                assert!(
                    ((*y - got.p) - got.n * got.dist).length() <= 1e-12 * h,
                    "case {k}.{q}: y != p + n d"
                );
            }
        }
    }
}

/// A cone penetrometer (Revolved cone with shaft) pushed down at 0.02 m/s onto three balls at
/// 120 degrees, each held by a floor and an outer wall plane: every contact lies on the cone
/// side with the hand-computed normal and overlap R - dist (1e-12), the part load is minus the
/// sum of the contact forces K^n U n + F^s (1e-12 relative), it pushes the cone up, and its
/// lateral part vanishes by symmetry (1e-9 of the axial force).
#[test]
fn cone_pushed_into_balls_touches_its_surface() {
    let (rb, rs) = (0.5 * 20.27e-3, 0.5 * 15.88e-3);
    let th = 15f64.to_radians();
    let h = rb / th.tan();
    let r = 0.01;
    let (kn, ks, mu) = (1e4, 1e4, 0.5);
    let k_n = series(kn, TOOL_K);
    let apex0 = DVec3::new(0.0, 0.0, 0.05);
    let cone = Revolved::cone(apex0, DVec3::Z, rb, h, Some((rs, 0.05)));
    let v_down = -0.02;
    let rho0 = 0.016;
    let z0 = 0.03;
    let mut specs = Vec::new();
    let mut walls = vec![part(
        "floor",
        Shape::Plane(Plane::new(DVec3::new(0.0, 0.0, z0 - r), DVec3::Z)),
        TOOL_K,
        TOOL_K,
        0.4,
    )];
    for k in 0..3 {
        let a = k as f64 * 120f64.to_radians();
        let u = DVec3::new(a.cos(), a.sin(), 0.0);
        specs.push(BallSpec::new(u * rho0 + DVec3::Z * z0, r, RHO, kn, ks, mu));
        walls.push(part(
            "wall",
            Shape::Plane(Plane::new(u * (rho0 + r), -u)),
            TOOL_K,
            TOOL_K,
            0.4,
        ));
    }
    let mut w = World::new(
        SimParams {
            gravity: DVec3::ZERO,
            ..Default::default()
        },
        &specs,
        vec![
            tool(
                "cone",
                vec![part("cone", Shape::Revolved(cone), TOOL_K, TOOL_K, 0.42)],
                Motion::translation(DVec3::new(0.0, 0.0, v_down)),
            ),
            tool("walls", walls, Motion::fixed()),
        ],
        None,
    )
    .unwrap();
    let mut touching_steps = 0;
    let mut max_overlap: f64 = 0.0;
    for _ in 0..6000 {
        w.step().unwrap();
        let apex = apex0 + DVec3::new(0.0, 0.0, v_down * w.time);
        let load = w.part_loads[0][0];
        if load.contacts == 0 {
            assert!(touching_steps == 0, "the cone lost its contacts");
            continue;
        }
        touching_steps += 1;
        let mut sum = DVec3::ZERO;
        let mut seen = 0;
        for (c, st) in w.tool_list.cands.iter().zip(&w.tool_list.state) {
            if c.tool != 0 {
                continue;
            }
            for q in 0..st.len as usize {
                seen += 1;
                let b = c.ball as usize;
                let x = w.balls.pos[b];
                // Hand value: the cone side in the meridian plane of the ball centre.
                let rel_x = x - apex;
                let a = rel_x.z;
                let w_rad = DVec3::new(rel_x.x, rel_x.y, 0.0);
                let rho = w_rad.length();
                let u = w_rad / rho;
                let t = a * th.cos() + rho * th.sin();
                assert!(
                    t > 0.0 && t < h / th.cos(),
                    "contact off the cone side (t = {t})"
                );
                let dist = -a * th.sin() + rho * th.cos();
                let n = u * th.cos() - DVec3::Z * th.sin();
                assert!(
                    (st.c[q].n_prev - n).length() <= 1e-12,
                    "normal {} vs {}",
                    st.c[q].n_prev,
                    n
                );
                assert!(
                    (st.c[q].overlap - (r - dist)).abs() <= 1e-12 * r,
                    "overlap {} vs {}",
                    st.c[q].overlap,
                    r - dist
                );
                max_overlap = max_overlap.max(st.c[q].overlap);
                sum += n * (k_n * st.c[q].overlap) + st.c[q].hist.fs;
            }
        }
        assert_eq!(seen as u32, load.contacts);
        let e = rel(load.force, -sum, sum.length());
        assert!(
            e <= 1e-12,
            "part load {} vs -sum of contacts {} (rel {e:.2e})",
            load.force,
            -sum
        );
        assert!(load.force.z > 0.0, "the balls must push the cone up");
        let lat = DVec3::new(load.force.x, load.force.y, 0.0).length();
        assert!(
            lat <= 1e-9 * load.force.z,
            "lateral load {lat} vs axial {}",
            load.force.z
        );
        if touching_steps >= 300 {
            break;
        }
    }
    let load = w.part_loads[0][0];
    println!(
        "cone: {touching_steps} steps in contact, {} contacts, axial load {:.3} N, max overlap {max_overlap:.2e} m",
        load.contacts, load.force.z
    );
    assert_eq!(load.contacts, 3);
    assert!(
        touching_steps >= 300,
        "the cone hardly touched the balls ({touching_steps} steps)"
    );
}

/// What the blade test relies on, checked directly: a ball whose centre has crossed 1 mm into
/// a 10 mm thick closed box mesh (a blade) must be pushed back out. The overlap is R minus the
/// signed distance to the closest surface point (physics.md, "Linear contact"; the Revolved
/// shapes use a signed distance too), so one contact with F = +K^n (R + 1 mm) along the face
/// normal (1e-12 relative).
#[test]
fn closed_mesh_pushes_a_penetrated_centre_out() {
    let r = 0.01;
    let (kn, ks, mu) = (1e4, 1e4, 0.5);
    let k_n = series(kn, TOOL_K);
    let (v, t) = soilbin::scenario::build::box_mesh(
        DVec3::ZERO,
        DVec3::new(0.01, 0.1, 0.1),
        DQuat::IDENTITY,
    );
    let shape = Shape::Mesh(TriMesh::new(v, t, 0.02));
    let depth = 0.001;
    let ball = BallSpec::new(DVec3::new(0.005 - depth, 0.01, 0.003), r, RHO, kn, ks, mu);
    let mut w = World::new(
        SimParams {
            gravity: DVec3::ZERO,
            ..Default::default()
        },
        &[ball],
        vec![tool(
            "blade",
            vec![part("b", shape, TOOL_K, TOOL_K, 0.4)],
            Motion::fixed(),
        )],
        None,
    )
    .unwrap();
    w.prime();
    let l = w.part_loads[0][0];
    let on_ball = -l.force;
    let expect = DVec3::X * (k_n * (r + depth));
    println!(
        "penetrated centre: {} contacts, force on ball {on_ball} vs {expect}",
        l.contacts
    );
    assert_eq!(l.contacts, 1, "one contact with the nearest face");
    // Tolerance 1e-12 relative.
    assert!(
        rel(on_ball, expect, expect.length()) <= 1e-12,
        "force on ball {on_ball} vs {expect}"
    );
}

/// Bug: the mesh's search grid listed every triangle in every cell its bounding box met,
/// with only the cell count capped, so a few thousand large triangles listed more than 2^32
/// entries (the u32 offsets wrapped and a lookup panicked), and more of them ran the process
/// out of memory. Coarser cells are now taken until the entries fit; a lookup still finds
/// every triangle near the point.
#[test]
fn many_large_triangles_do_not_overflow_the_mesh_grid() {
    let v = vec![
        DVec3::new(0.0, 0.0, 0.0),
        DVec3::new(1.0, 1.0, 0.0),
        DVec3::new(1.0, 0.0, 1.0),
    ];
    let n = 3000;
    let t = vec![[0u32, 1, 2]; n];
    let mesh = TriMesh::new(v, t, 0.001);
    let mut cands = Vec::new();
    mesh.candidates(DVec3::new(0.5, 0.5, 0.0), 0.01, &mut cands);
    assert_eq!(cands.len(), n, "every copy of the triangle is a candidate");
    let mut ps = PointSet::default();
    mesh.closest(DVec3::new(0.6, 0.4, 0.0), 0.5, &cands, &mut ps);
    assert!(ps.len >= 1, "the triangle is found");
}

/// A ball held against a fixed finite cylinder (radius 0.05 m, length 0.2 m along z) on its
/// side, on an end face and on the rim between them feels the linear contact of physics.md:
/// F = K^n U along the outward normal of the closest surface point (radial, axial, and from
/// the rim circle through the centre), U = R - distance, K^n the series stiffness; the force on
/// the tool is its opposite. Gravity off and the ball at rest, so one step's force is the spring
/// alone. 1e-9 relative.
#[test]
fn a_ball_on_a_finite_cylinder_feels_the_linear_contact_on_its_side_end_and_rim() {
    let (rc, len, r, kn_ball, kn_tool) = (0.05, 0.2, 0.01, 1e5, 1e7);
    let u = 1e-4;
    let rim_dir = DVec3::new(1.0, 0.0, 1.0).normalize();
    // (ball centre, outward normal at the closest point)
    let cases = [
        (DVec3::new(rc + r - u, 0.0, 0.1), DVec3::X),
        (DVec3::new(0.01, 0.02, len + r - u), DVec3::Z),
        (DVec3::new(0.0, 0.0, -(r - u)), -DVec3::Z),
        (DVec3::new(rc, 0.0, len) + rim_dir * (r - u), rim_dir),
    ];
    let k = series(kn_ball, kn_tool);
    for (case, (centre, n)) in cases.iter().enumerate() {
        let params = SimParams {
            gravity: DVec3::ZERO,
            // So short that the ball moves by ~5e-18 m in the step (a = K^n U / m ~ 900
            // m/s^2): the overlap stays U to 1e-13.
            time_step: TimeStep::Fixed(1e-10),
            ..SimParams::default()
        };
        let ball = BallSpec::new(*centre, r, 2650.0, kn_ball, kn_ball, 0.5);
        let cyl = tool(
            "cylinder",
            vec![part(
                "body",
                Shape::Revolved(Revolved::cylinder(DVec3::ZERO, DVec3::Z, rc, len)),
                kn_tool,
                kn_tool,
                0.5,
            )],
            Motion::fixed(),
        );
        let mut w = World::new(params, &[ball], vec![cyl], None).unwrap();
        w.step().unwrap();
        let load = w.part_loads[0][0];
        let want = -*n * (k * u);
        assert_eq!(load.contacts, 1, "case {case}: contacts");
        assert!(
            rel(load.force, want, want.length()) <= 1e-9,
            "case {case}: force on the tool {} where the linear contact gives {want}",
            load.force
        );
        assert!(
            rel(w.balls.force[0], -want, want.length()) <= 1e-9,
            "case {case}: force on the ball {}",
            w.balls.force[0]
        );
    }
}

/// The tool candidates are rebuilt when a tool's surface has moved by the skin, even while no
/// ball moves: a floor mesh rises at 0.5 m/s toward a ball at rest (gravity off) from ten skins
/// below it. The ball first feels it at the first step at which the floor has closed the gap
/// (overlap between 0 and v dt), with the linear contact's K^n U (1e-9 relative); on the way
/// the candidates were rebuilt at least once per skin travelled, the ball-ball lists never.
#[test]
fn a_moving_tool_is_found_by_rebuilding_its_candidates_while_the_balls_rest() {
    let (r, kn, v, dt) = (0.01, 1e4, 0.5, 1e-5);
    let params = SimParams {
        gravity: DVec3::ZERO,
        time_step: TimeStep::Fixed(dt),
        ..SimParams::default()
    };
    // Ten skins and half a step: the floor does not close the gap on a step boundary.
    let gap = 10.0 * params.skin + 0.5 * v * dt;
    let (mut verts, tris) = irregular_floor(4, 0.025, 3, &[]);
    for p in &mut verts {
        p.z = -gap;
    }
    let ball = BallSpec::new(DVec3::new(0.05, 0.05, r), r, RHO, kn, kn, 0.5);
    let floor = tool(
        "floor",
        vec![part(
            "floor",
            Shape::Mesh(TriMesh::new(verts, tris, 0.02)),
            TOOL_K,
            TOOL_K,
            0.5,
        )],
        Motion::translation(DVec3::new(0.0, 0.0, v)),
    );
    let mut w = World::new(params, &[ball], vec![floor], None).unwrap();
    w.prime();
    let builds0 = w.rebuilds;
    let mut first = None;
    for _ in 0..4000 {
        w.step().unwrap();
        if w.balls.force[0].z > 0.0 {
            first = Some((w.time, w.balls.force[0].z));
            break;
        }
        assert_eq!(
            w.balls.pos[0],
            DVec3::new(0.05, 0.05, r),
            "the ball moved untouched"
        );
    }
    let (t, f) = first.expect("the rising floor never touched the ball");
    let overlap = v * t - gap;
    assert!(
        overlap > 0.0 && overlap <= v * dt,
        "first contact at t = {t} s with overlap {overlap} m (one step closes {} m)",
        v * dt
    );
    let want = series(kn, TOOL_K) * overlap;
    assert!(
        (f - want).abs() <= 1e-9 * want,
        "force {f} N where K^n U = {want} N"
    );
    assert!(
        w.tool_rebuilds >= 9,
        "{} candidate builds over ten skins of travel",
        w.tool_rebuilds
    );
    assert_eq!(
        w.rebuilds, builds0,
        "the resting balls needed no pair-list build"
    );
}

/// The candidate rebuild criterion counts a tool's rotation, not only its pivot's travel: a
/// flat mesh bar turns about a fixed pivot at 1 rad/s, and a ball at rest 0.5 m from the
/// pivot, ten skins above the bar, is found when the tilted bar reaches it. The pivot never
/// moves, so only the rotation term can trigger the candidate builds. The first contact's
/// normal force is the linear K^n U on the overlap with the tilted plane (1e-9 relative) at a
/// step where the overlap is below one step's surface travel, and the candidates were rebuilt
/// at least once per skin the bar's surface climbed; the resting ball's pair list never.
#[test]
fn a_turning_tool_is_found_by_rebuilding_its_candidates_from_its_rotation_alone() {
    let (r, kn, omega, lever, dt) = (0.01, 1e4, 1.0, 0.5, 1e-5);
    let params = SimParams {
        gravity: DVec3::ZERO,
        time_step: TimeStep::Fixed(dt),
        ..SimParams::default()
    };
    let gap = 10.0 * params.skin + 0.5 * omega * lever * dt;
    // A strip along x from -0.05 to 0.6 m, 0.1 m wide, counter-clockwise seen from +z.
    let n = 13;
    let mut verts = Vec::new();
    for i in 0..=n {
        let x = -0.05 + 0.05 * i as f64;
        verts.push(DVec3::new(x, -0.05, 0.0));
        verts.push(DVec3::new(x, 0.05, 0.0));
    }
    let mut tris = Vec::new();
    for i in 0..n as u32 {
        let (a, b, c, d) = (2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1);
        tris.push([a, b, c]);
        tris.push([a, c, d]);
    }
    let centre = DVec3::new(lever, 0.0, r + gap);
    let ball = BallSpec::new(centre, r, RHO, kn, kn, 0.5);
    // About -y: the +x end rises at omega x.
    let bar = tool(
        "bar",
        vec![part(
            "bar",
            Shape::Mesh(TriMesh::new(verts, tris, 0.02)),
            TOOL_K,
            TOOL_K,
            0.5,
        )],
        Motion {
            angular_velocity: DVec3::new(0.0, -omega, 0.0),
            ..Motion::fixed()
        },
    );
    let mut w = World::new(params, &[ball], vec![bar], None).unwrap();
    w.prime();
    let builds0 = w.rebuilds;
    let mut first = None;
    for _ in 0..10_000 {
        w.step().unwrap();
        if w.balls.force[0] != DVec3::ZERO {
            first = Some((w.time, w.balls.force[0]));
            break;
        }
        assert_eq!(w.balls.pos[0], centre, "the ball moved untouched");
    }
    let (t, f) = first.expect("the turning bar never touched the ball");
    let theta = omega * t;
    let normal = DVec3::new(-theta.sin(), 0.0, theta.cos());
    let overlap = r - centre.dot(normal);
    assert!(
        overlap > 0.0 && overlap <= omega * lever * dt,
        "first contact at t = {t} s with overlap {overlap} m (one step closes about {} m)",
        omega * lever * dt
    );
    let want = series(kn, TOOL_K) * overlap;
    let fn_ = f.dot(normal);
    assert!(
        (fn_ - want).abs() <= 1e-9 * want,
        "normal force {fn_} N where K^n U = {want} N"
    );
    assert!(
        w.tool_rebuilds >= 9,
        "{} candidate builds over ten skins of surface travel",
        w.tool_rebuilds
    );
    assert_eq!(
        w.rebuilds, builds0,
        "the resting ball needed no pair-list build"
    );
}
