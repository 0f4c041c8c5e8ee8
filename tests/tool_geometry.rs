//! Tool geometry measured back from the generated meshes and shapes, not from the
//! parameters: the AerWay rolling tine's length, tip radius, tine spacing, twist, lean and
//! bevel; closed, outward-oriented meshes with the analytic volume; the ASABE S313.3 cone's
//! areas, angle and contact overlap; the flat blade's rake, width and tip; STL round trips
//! and errors.

use glam::{DQuat, DVec3};
use soilbin::engine::Shape;
use soilbin::engine::geometry::{
    MAX_PART_CONTACTS, PointSet, SurfacePoint, TriMesh, select_contacts,
};
use soilbin::scenario::build::box_mesh;
use soilbin::scenario::tools::{
    ConePenetrometer, ConeSize, FlatBlade, MeshPart, RollingTine, StlError, StlFormat, StlUnits,
    read_stl, write_ascii_stl, write_binary_stl,
};

const ANGLE_TOL_DEG: f64 = 0.1;
const LENGTH_TOL_M: f64 = 1e-4;

// ---------------------------------------------------------------------------------------
// Mesh measurements, implemented here independently of the library's helpers.

/// Every directed edge appears once and its reverse once.
fn closed_and_oriented(tris: &[[u32; 3]]) -> bool {
    use std::collections::HashMap;
    let mut count: HashMap<(u32, u32), i32> = HashMap::new();
    for t in tris {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *count.entry((a, b)).or_default() += 1;
        }
    }
    count
        .iter()
        .all(|(&(a, b), &n)| n == 1 && count.get(&(b, a)) == Some(&1))
}

fn volume(v: &[DVec3], tris: &[[u32; 3]]) -> f64 {
    tris.iter()
        .map(|t| v[t[0] as usize].dot(v[t[1] as usize].cross(v[t[2] as usize])) / 6.0)
        .sum()
}

fn normal(v: &[DVec3], t: [u32; 3]) -> DVec3 {
    let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
    (b - a).cross(c - a).normalize()
}

fn deg(x: f64) -> f64 {
    x.to_degrees()
}

fn rho(v: DVec3) -> f64 {
    (v.x * v.x + v.z * v.z).sqrt()
}

/// What we can measure of one tine from its vertices and triangles.
struct TineMeasure {
    root_centre: DVec3,
    tip: DVec3,
    axis: DVec3,
    length_from_rim: f64,
    tip_radius: f64,
    lean_deg: f64,
    twist_deg: f64,
    bevel_deg: f64,
}

fn measure_tine(m: &MeshPart, hub_radius: f64) -> TineMeasure {
    let v = &m.vertices;
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| rho(v[a]).total_cmp(&rho(v[b])));
    // The root cap: the four vertices nearest the axle; the tip edge: the two farthest.
    let root_centre = idx[..4].iter().map(|&k| v[k]).sum::<DVec3>() / 4.0;
    let (t0, t1) = (v[idx[idx.len() - 2]], v[idx[idx.len() - 1]]);
    let tip = 0.5 * (t0 + t1);
    let axis = (tip - root_centre).normalize();
    // Where the centre line leaves the hub cylinder: |(root + s axis)_xz| = hub radius.
    let (p, d) = (
        glam::DVec2::new(root_centre.x, root_centre.z),
        glam::DVec2::new(axis.x, axis.z),
    );
    let (qa, qb, qc) = (
        d.length_squared(),
        2.0 * p.dot(d),
        p.length_squared() - hub_radius * hub_radius,
    );
    let s = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
    let rim = root_centre + s * axis;
    // Twist: the tip edge (thickness direction) against its untwisted direction.
    let radial = DVec3::new(axis.x, 0.0, axis.z).normalize();
    let tangent = DVec3::Y.cross(radial);
    let untwisted = axis.cross(tangent);
    let mut e_t = (t1 - t0).normalize();
    if e_t.dot(untwisted) < 0.0 {
        e_t = -e_t;
    }
    let twist = untwisted.cross(e_t).dot(axis).atan2(untwisted.dot(e_t));
    // Bevel: the faces touching the tip edge whose normals are not along the thickness.
    let e_w = e_t.cross(axis);
    let tip_ids = [idx[idx.len() - 2] as u32, idx[idx.len() - 1] as u32];
    let (mut plus, mut minus) = (Vec::new(), Vec::new());
    for &t in &m.triangles {
        if !t.iter().any(|k| tip_ids.contains(k)) {
            continue;
        }
        let n = normal(v, t);
        if n.dot(e_t).abs() > 0.5 {
            continue;
        }
        if n.dot(e_w) > 0.0 {
            plus.push(n)
        } else {
            minus.push(n)
        }
    }
    assert!(
        !plus.is_empty() && !minus.is_empty(),
        "bevel faces not found"
    );
    let n1 = plus.iter().sum::<DVec3>().normalize();
    let n2 = minus.iter().sum::<DVec3>().normalize();
    for n in &plus {
        assert!(n.dot(n1) > 1.0 - 1e-12, "a bevel face is not planar");
    }
    TineMeasure {
        root_centre,
        tip,
        axis,
        length_from_rim: (tip - rim).length(),
        tip_radius: rho(tip),
        lean_deg: deg(axis.y.asin()),
        twist_deg: deg(twist),
        bevel_deg: 180.0 - deg(n1.dot(n2).clamp(-1.0, 1.0).acos()),
    }
}

fn check_rolling_tine(rt: &RollingTine) {
    rt.validate("tool").expect("valid parameters");
    let parts = rt.parts();
    assert_eq!(parts.len(), rt.tines as usize + 1);
    let n = rt.tines as usize;
    let mut measures = Vec::new();
    for (k, part) in parts.iter().take(n).enumerate() {
        assert_eq!(part.name, format!("tine_{k}"));
        assert!(
            closed_and_oriented(&part.triangles),
            "tine {k} is not closed and consistently oriented"
        );
        let m = measure_tine(part, rt.hub_radius_m);
        // Closed forms from the parameters.
        let lean = rt.lean_deg.to_radians();
        let r_tip = rt.hub_radius_m + rt.tine_length_m * lean.cos();
        assert!(
            (m.length_from_rim - rt.tine_length_m).abs() < LENGTH_TOL_M,
            "tine {k} length {} vs {}",
            m.length_from_rim,
            rt.tine_length_m
        );
        assert!(
            (m.tip_radius - r_tip).abs() < LENGTH_TOL_M,
            "tine {k} tip radius {} vs {r_tip}",
            m.tip_radius
        );
        assert!((rt.tip_radius_m() - m.tip_radius).abs() < LENGTH_TOL_M);
        assert!((rt.tip_positions_m()[k] - m.tip).length() < LENGTH_TOL_M);
        assert!(
            (m.lean_deg - rt.lean_deg).abs() < ANGLE_TOL_DEG,
            "lean {} vs {}",
            m.lean_deg,
            rt.lean_deg
        );
        assert!(
            (m.twist_deg - rt.twist_deg).abs() < ANGLE_TOL_DEG,
            "twist {} vs {}",
            m.twist_deg,
            rt.twist_deg
        );
        assert!(
            (m.bevel_deg - rt.bevel_deg).abs() < ANGLE_TOL_DEG,
            "bevel {} vs {}",
            m.bevel_deg,
            rt.bevel_deg
        );
        // Volume: a prism w t (length + inset) less the two ground-off corners of the taper.
        let w = rt.blade_width_m;
        let t = rt.blade_thickness_m;
        let taper = 0.5 * w / (0.5 * rt.bevel_deg.to_radians()).tan();
        let v_exact = w * t * (rt.tine_length_m + rt.root_inset_m - 0.5 * taper);
        let v = volume(&part.vertices, &part.triangles);
        assert!(v > 0.0, "tine {k} faces inward (volume {v})");
        assert!(
            ((v - v_exact) / v_exact).abs() < 0.01,
            "tine {k} volume {v} vs {v_exact}"
        );
        // The engine accepts it, and its centre line is inside.
        let mesh = TriMesh::new(part.vertices.clone(), part.triangles.clone(), 0.02);
        for j in 1..50 {
            let f = j as f64 / 50.0;
            let p = m.root_centre + f * (m.tip - m.root_centre);
            assert!(
                mesh.contains(p),
                "tine {k}: centre-line point {f} not inside"
            );
        }
        assert!(
            !mesh.contains(m.tip + 0.005 * m.axis),
            "beyond the tip is inside"
        );
        assert!(
            !mesh.contains(
                m.root_centre + 0.5 * (m.tip - m.root_centre) + w * DVec3::Y.cross(m.axis)
            ),
            "beside the blade is inside"
        );
        measures.push(m);
    }
    // Neighbouring tines: equal angles about the axle.
    for k in 0..n {
        let a = measures[k].axis;
        let b = measures[(k + 1) % n].axis;
        let ang = (a.z * b.x - a.x * b.z).atan2(a.x * b.x + a.z * b.z);
        let ang = deg(ang).rem_euclid(360.0);
        let expect = 360.0 / n as f64;
        assert!(
            (ang - expect).abs() < ANGLE_TOL_DEG,
            "tines {k} and {}: {ang} deg apart, expected {expect}",
            (k + 1) % n
        );
    }
    // Tine 0 at the phase angle from straight down, turned about +y.
    let a0 = measures[0].axis;
    let phase = deg((-a0.x).atan2(-a0.z));
    assert!(
        (phase - rt.phase_deg).abs() < ANGLE_TOL_DEG,
        "phase {phase}"
    );
    // The hub mesh: closed, outward, the prism volume.
    let hub = &parts[n];
    assert_eq!(hub.name, "hub");
    assert!(closed_and_oriented(&hub.triangles));
    let segs = 48.0;
    let v_hub = 0.5
        * segs
        * rt.hub_radius_m.powi(2)
        * (2.0 * std::f64::consts::PI / segs).sin()
        * rt.hub_width_m;
    let v = volume(&hub.vertices, &hub.triangles);
    assert!(
        ((v - v_hub) / v_hub).abs() < 1e-9,
        "hub volume {v} vs {v_hub}"
    );
    // The exact hub cylinder contains the tine roots.
    let hub_shape = rt.hub();
    for m in &measures {
        assert!(hub_shape.contains(m.root_centre));
    }
    assert!(rt.reach_radius_m() >= rt.tip_radius_m());
    assert!(rt.reach_radius_m() < rt.tip_radius_m() + rt.blade_thickness_m);
}

#[test]
fn rolling_tine_defaults_measured_from_the_mesh() {
    let rt = RollingTine::default();
    assert_eq!(rt.tines, 4);
    assert_eq!(rt.tine_length_m, 0.2017);
    check_rolling_tine(&rt);
    // r* defaults to the tip radius; omega = V / r*.
    assert_eq!(rt.effective_rolling_radius_m(), rt.tip_radius_m());
    assert!((rt.angular_velocity_rad_s(0.4) - 0.4 / rt.tip_radius_m()).abs() < 1e-15);
}

#[test]
fn rolling_tine_non_default_measured_from_the_mesh() {
    let rt = RollingTine {
        tines: 3,
        twist_deg: 15.0,
        lean_deg: 5.0,
        bevel_deg: 45.0,
        tine_length_m: 0.18,
        hub_radius_m: 0.08,
        blade_width_m: 0.04,
        blade_thickness_m: 0.01,
        root_inset_m: 0.025,
        phase_deg: 10.0,
        rolling_radius_m: Some(0.25),
        ..RollingTine::default()
    };
    check_rolling_tine(&rt);
    assert_eq!(rt.effective_rolling_radius_m(), 0.25);
    // Negative twist and lean, six tines.
    check_rolling_tine(&RollingTine {
        tines: 6,
        twist_deg: -12.0,
        lean_deg: -4.0,
        ..RollingTine::default()
    });
}

#[test]
fn rolling_tine_rolls_forward_about_plus_y() {
    // With omega about +y and travel along +x, the lowest tip moves backward relative to the
    // hub at omega r_tip, so it is at rest on the ground when r* = r_tip.
    let rt = RollingTine {
        lean_deg: 0.0,
        ..RollingTine::default()
    };
    let v = 1.3;
    let omega = DVec3::Y * rt.angular_velocity_rad_s(v);
    let tip = rt.tip_positions_m()[0];
    let ground_speed = DVec3::X * v + omega.cross(tip);
    assert!(
        ground_speed.length() < 1e-12,
        "tip slides at {ground_speed}"
    );
}

#[test]
fn rolling_tine_validation_names_fields() {
    let bad = RollingTine {
        tines: 0,
        ..RollingTine::default()
    };
    assert_eq!(
        bad.validate("tool.rolling_tine").unwrap_err().field,
        "tool.rolling_tine.tines"
    );
    let bad = RollingTine {
        bevel_deg: 5.0,
        blade_width_m: 0.1,
        ..RollingTine::default()
    };
    let e = bad.validate("t").unwrap_err();
    assert_eq!(e.field, "t.bevel_deg", "{e}");
    let bad = RollingTine {
        root_inset_m: 0.07,
        ..RollingTine::default()
    };
    assert_eq!(bad.validate("").unwrap_err().field, "root_inset_m");
    let bad = RollingTine {
        twist_deg: f64::NAN,
        ..RollingTine::default()
    };
    assert_eq!(bad.validate("").unwrap_err().field, "twist_deg");
    // JSON: defaults fill in, unknown fields are rejected.
    let rt: RollingTine = serde_json::from_str(r#"{"tines": 3}"#).unwrap();
    assert_eq!(rt.tines, 3);
    assert_eq!(rt.twist_deg, 8.0);
    assert!(serde_json::from_str::<RollingTine>(r#"{"tine_length": 0.2}"#).is_err());
    let back: RollingTine = serde_json::from_str(&serde_json::to_string(&rt).unwrap()).unwrap();
    assert_eq!(back, rt);
}

// ---------------------------------------------------------------------------------------
// Cone penetrometer.

#[test]
fn cone_areas_and_angle_per_asabe_s313() {
    let in2 = 0.0254f64 * 0.0254;
    // (size, nominal area mm^2, tolerance, exact inch area m^2)
    for (size, nominal_mm2, tol, exact_m2) in [
        (ConeSize::Large, 323.0, 0.005, 0.5 * in2),
        // S313.3's 130 mm^2 is 1/5 in^2 = 129.03 mm^2 rounded up; the 12.83 mm diameter gives
        // 129.28 mm^2, 0.55 % below 130: hence 0.6 % against the rounded value.
        (ConeSize::Small, 130.0, 0.006, 0.2 * in2),
    ] {
        let c = ConePenetrometer {
            size,
            ..ConePenetrometer::default()
        };
        c.validate("cone").unwrap();
        let shape = c.shape();
        // Measure from the profile: apex, base, shaft.
        let p = &shape.profile;
        assert_eq!(p[0], glam::DVec2::ZERO, "apex at the origin");
        assert_eq!(shape.axis, DVec3::Z);
        let (h, r) = (p[1].x, p[1].y);
        let area_mm2 = std::f64::consts::PI * r * r * 1e6;
        assert!(
            ((area_mm2 - nominal_mm2) / nominal_mm2).abs() < tol,
            "{size:?}: {area_mm2} mm^2"
        );
        assert!((c.base_area_m2() - exact_m2).abs() / exact_m2 < 0.005);
        let included = 2.0 * deg((r / h).atan());
        assert!((included - 30.0).abs() < 1e-9, "{included}");
        assert!((2.0 * p[2].y - size.shaft_diameter_m()).abs() < 1e-15);
        assert!((p[3].x - p[2].x - c.shaft_length_m).abs() < 1e-15);
        assert!((c.cone_height_m() - h).abs() < 1e-15);
        assert!((c.cone_index_pa(100.0) - 100.0 / (std::f64::consts::PI * r * r)).abs() < 1e-6);
        assert!((c.stroke_m() - (c.depth_m + h)).abs() < 1e-15);
        assert!((c.duration_s() - c.stroke_m() / 0.03).abs() < 1e-12);
    }
    let bad = ConePenetrometer {
        shaft_length_m: 0.1,
        depth_m: 0.2,
        ..ConePenetrometer::default()
    };
    assert_eq!(
        bad.validate("cone").unwrap_err().field,
        "cone.shaft_length_m"
    );
    let c: ConePenetrometer = serde_json::from_str(r#"{"size": "small"}"#).unwrap();
    assert_eq!(c.size, ConeSize::Small);
    assert!(serde_json::from_str::<ConePenetrometer>(r#"{"size": "medium"}"#).is_err());
}

#[test]
fn ball_on_the_cone_side_has_the_closed_form_overlap() {
    for size in [ConeSize::Large, ConeSize::Small] {
        let c = ConePenetrometer {
            size,
            ..ConePenetrometer::default()
        };
        let h = c.cone_height_m();
        let half = 15f64.to_radians();
        let radius = 0.25 * c.base_radius_m();
        let az = 40f64.to_radians();
        let radial = DVec3::new(az.cos(), az.sin(), 0.0);
        // A point on the side at 60 % of the height, and the side's outward normal there.
        let a0 = 0.6 * h;
        let p = DVec3::Z * a0 + radial * (a0 * half.tan());
        let n = (-half.sin() * DVec3::Z + half.cos() * radial).normalize();
        for overlap in [0.0, 0.05 * radius, 0.3 * radius] {
            let y = p + (radius - overlap) * n;
            let rv = c.shape();
            let mut ps = PointSet::default();
            rv.closest(y, radius, &mut ps);
            let mut out = [SurfacePoint {
                p: DVec3::ZERO,
                n: DVec3::Z,
                dist: 0.0,
            }; MAX_PART_CONTACTS];
            let k = select_contacts(&ps, 1e-12, &mut out);
            if overlap == 0.0 {
                // Just touching: no contact, no overlap.
                assert!(k == 0 || (radius - out[0].dist).abs() < 1e-12);
                continue;
            }
            assert_eq!(k, 1, "{size:?}: one contact");
            assert!(
                ((radius - out[0].dist) - overlap).abs() < 1e-12,
                "{size:?}: overlap {} vs {overlap}",
                radius - out[0].dist
            );
            assert!((out[0].p - p).length() < 1e-12);
            assert!((out[0].n - n).length() < 1e-12);
            assert!(Shape::Revolved(rv).overlaps_ball(y, radius));
        }
        // A gap of 1 % of the radius: no overlap.
        let y = p + 1.01 * radius * n;
        assert!(!Shape::Revolved(c.shape()).overlaps_ball(y, radius));
    }
}

// ---------------------------------------------------------------------------------------
// Flat blade.

#[test]
fn flat_blade_rake_width_and_tip_from_the_mesh() {
    for rake in [90.0, 30.0, 45.0, 110.0] {
        let b = FlatBlade {
            width_m: 0.08,
            rake_deg: rake,
            thickness_m: 0.012,
            length_m: 0.25,
        };
        b.validate("blade").unwrap();
        let m = b.mesh();
        assert_eq!(m.name, "blade");
        assert!(closed_and_oriented(&m.triangles));
        let v = volume(&m.vertices, &m.triangles);
        let v_exact = 0.25 * 0.08 * 0.012;
        assert!(
            ((v - v_exact) / v_exact).abs() < 1e-9,
            "rake {rake}: volume {v}"
        );
        // The front face: the triangles facing most forward.
        let normals: Vec<DVec3> = m
            .triangles
            .iter()
            .map(|&t| normal(&m.vertices, t))
            .collect();
        let front = normals
            .iter()
            .copied()
            .max_by(|a, b| a.x.total_cmp(&b.x))
            .unwrap();
        let measured = deg(front.x.atan2(front.z));
        assert!(
            (measured - rake).abs() < ANGLE_TOL_DEG,
            "rake {measured} vs {rake}"
        );
        assert!(front.y.abs() < 1e-12);
        // Width along y.
        let (lo, hi) = m.bbox_m();
        assert!(((hi.y - lo.y) - 0.08).abs() < 1e-12);
        assert!((hi.y + lo.y).abs() < 1e-12, "centred on y = 0");
        // Tip: nothing below z = 0; the lowest front edge is the y axis.
        assert!(lo.z.abs() < 1e-15, "lowest point {}", lo.z);
        let lowest: Vec<DVec3> = m
            .vertices
            .iter()
            .copied()
            .filter(|p| p.z.abs() < 1e-12)
            .collect();
        let front_x = lowest.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
        let tip: Vec<DVec3> = lowest
            .into_iter()
            .filter(|p| (p.x - front_x).abs() < 1e-12)
            .collect();
        assert_eq!(tip.len(), 2);
        let mid = 0.5 * (tip[0] + tip[1]);
        assert!(mid.length() < 1e-15, "tip midpoint {mid}");
        // The height of the top; a point just behind the face at mid-height is inside.
        assert!((hi.z - 0.25 * rake.to_radians().sin()).abs() < 1e-12);
        let mesh = TriMesh::new(m.vertices.clone(), m.triangles.clone(), 0.02);
        let q = 0.125 * b.face_direction() - 0.006 * b.face_normal();
        assert!(mesh.contains(q));
        assert!(!mesh.contains(0.125 * b.face_direction() + 0.001 * b.face_normal()));
    }
    let bad = FlatBlade {
        rake_deg: 0.0,
        ..FlatBlade::default()
    };
    assert_eq!(bad.validate("blade").unwrap_err().field, "blade.rake_deg");
}

// ---------------------------------------------------------------------------------------
// STL.

fn sample_box() -> (Vec<DVec3>, Vec<[u32; 3]>) {
    box_mesh(
        DVec3::new(0.1, -0.2, 0.3),
        DVec3::new(0.3, 0.2, 0.1),
        DQuat::from_rotation_z(0.3) * DQuat::from_rotation_x(0.2),
    )
}

fn same_mesh(m: &soilbin::scenario::tools::StlMesh, v: &[DVec3], t: &[[u32; 3]], tol: f64) {
    assert_eq!(m.vertices.len(), v.len(), "vertices merged exactly");
    assert_eq!(m.triangles.len(), t.len());
    for (a, b) in m.triangles.iter().zip(t) {
        for j in 0..3 {
            let (p, q) = (m.vertices[a[j] as usize], v[b[j] as usize]);
            assert!((p - q).length() <= tol, "{p} vs {q}");
        }
    }
    assert!(closed_and_oriented(&m.triangles));
    let (lo, hi) = v.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(l, h), p| (l.min(*p), h.max(*p)),
    );
    assert!((m.bbox_min - lo).length() <= tol && (m.bbox_max - hi).length() <= tol);
}

#[test]
fn stl_binary_and_ascii_round_trip() {
    let (v, t) = sample_box();
    let bin = write_binary_stl(&v, &t);
    assert_eq!(bin.len(), 84 + 50 * 12);
    let m = read_stl(&bin, StlUnits::M).unwrap();
    assert_eq!(m.format, StlFormat::Binary);
    same_mesh(&m, &v, &t, 1e-7);
    assert_eq!(m.degenerate_dropped, 0);
    let ascii = write_ascii_stl("box", &v, &t);
    let m = read_stl(ascii.as_bytes(), StlUnits::M).unwrap();
    assert_eq!(m.format, StlFormat::Ascii);
    same_mesh(&m, &v, &t, 0.0);
    // A binary file whose header begins with "solid" is still binary.
    let mut tricky = bin.clone();
    tricky[..11].copy_from_slice(b"solid thing");
    let m = read_stl(&tricky, StlUnits::M).unwrap();
    assert_eq!(m.format, StlFormat::Binary);
    same_mesh(&m, &v, &t, 1e-7);
}

#[test]
fn stl_millimetres_are_scaled() {
    let (v, t) = sample_box();
    let mm: Vec<DVec3> = v.iter().map(|p| *p * 1000.0).collect();
    let m = read_stl(write_ascii_stl("mm", &mm, &t).as_bytes(), StlUnits::Mm).unwrap();
    same_mesh(&m, &v, &t, 1e-15);
    let m = read_stl(&write_binary_stl(&mm, &t), StlUnits::Mm).unwrap();
    same_mesh(&m, &v, &t, 1e-7);
}

#[test]
fn stl_errors_are_clear() {
    let (v, t) = sample_box();
    let bin = write_binary_stl(&v, &t);
    match read_stl(&bin[..bin.len() - 10], StlUnits::M) {
        Err(StlError::Truncated {
            expected_bytes,
            actual_bytes,
            ..
        }) => {
            assert_eq!(expected_bytes, 684);
            assert_eq!(actual_bytes, 674);
        }
        other => panic!("expected a truncation error, got {other:?}"),
    }
    assert!(matches!(
        read_stl(&bin[..40], StlUnits::M),
        Err(StlError::Truncated { .. })
    ));
    // ASCII cut at a line end inside a facet.
    let ascii = write_ascii_stl("box", &v, &t);
    let cut: String = ascii.lines().take(12).map(|l| format!("{l}\n")).collect();
    let e = read_stl(cut.as_bytes(), StlUnits::M).unwrap_err();
    assert!(matches!(e, StlError::Truncated { .. }), "{e}");
    assert!(e.to_string().contains("truncated"));
    // NaN.
    let mut nan = v.clone();
    nan[3].y = f64::NAN;
    assert_eq!(
        read_stl(&write_binary_stl(&nan, &t), StlUnits::M),
        Err(StlError::NonFinite { triangle: 1 })
    );
    let ascii_nan = write_ascii_stl("n", &nan, &t);
    assert!(matches!(
        read_stl(ascii_nan.as_bytes(), StlUnits::M),
        Err(StlError::NonFinite { .. })
    ));
    // No triangles.
    assert_eq!(
        read_stl(&write_binary_stl(&v, &[]), StlUnits::M),
        Err(StlError::NoTriangles)
    );
    assert_eq!(
        read_stl(b"solid empty\nendsolid empty\n", StlUnits::M),
        Err(StlError::NoTriangles)
    );
    // Degenerate triangles are dropped and counted.
    let mut t2 = t.clone();
    t2.push([0, 0, 1]);
    let mut v2 = v.clone();
    v2.extend([DVec3::ZERO, DVec3::X, 2.0 * DVec3::X]);
    t2.push([8, 9, 10]);
    let m = read_stl(&write_binary_stl(&v2, &t2), StlUnits::M).unwrap();
    assert_eq!(m.triangles_read, 14);
    assert_eq!(m.degenerate_dropped, 2);
    assert_eq!(m.triangles.len(), 12);
    assert_eq!(m.vertices.len(), 8, "unused vertices are not kept");
    // Syntax.
    assert!(matches!(
        read_stl(
            b"solid x\n facet normal 0 0 1\n outer loop\n vertex 1 2 z\n",
            StlUnits::M
        ),
        Err(StlError::Syntax { line: 4, .. })
    ));
}

/// Bug: an STL file was held only to finite coordinates and exactly zero areas, where an
/// inline mesh is held to 1e4 m and refuses slivers: a vertex at 1e300 m reached the mesh's
/// grid (whose cell grew to infinity), and a CAD sliver kept an arbitrary normal for the
/// inside test. A vertex beyond 1e4 m (after the units) is refused, naming the triangle; a
/// sliver (twice its area at most 1e-12 of the mesh's squared size) is dropped and counted
/// with the degenerate ones.
#[test]
fn stl_far_vertices_are_refused_and_slivers_dropped() {
    let (v, t) = sample_box();
    let mut far = v.clone();
    // Binary STL holds f32: 1e6 m; ASCII keeps 1e300 m.
    far[5].x = 1e6;
    let e = read_stl(&write_binary_stl(&far, &t), StlUnits::M).unwrap_err();
    assert!(
        matches!(e, StlError::OutOfRange { triangle, .. } if t[triangle].contains(&5)),
        "{e:?}"
    );
    assert!(e.to_string().contains("check `units`"), "{e}");
    far[5].x = 1e300;
    assert!(matches!(
        read_stl(write_ascii_stl("far", &far, &t).as_bytes(), StlUnits::M),
        Err(StlError::OutOfRange { .. })
    ));
    // The limit is on metres, after the units: the box (within 0.4 m of the origin) scaled
    // by 5e7 and read as millimetres reaches about 1.8e4 m.
    let mm: Vec<DVec3> = v.iter().map(|p| *p * 5e7).collect();
    assert!(matches!(
        read_stl(write_ascii_stl("big", &mm, &t).as_bytes(), StlUnits::Mm),
        Err(StlError::OutOfRange { .. })
    ));
    // A sliver 1e-13 m high on a 0.4 m base beside the box (ASCII keeps it exact).
    let mut v2 = v.clone();
    v2.extend([
        DVec3::new(1.0, 0.0, 0.0),
        DVec3::new(1.4, 0.0, 0.0),
        DVec3::new(1.2, 1e-13, 0.0),
    ]);
    let mut t2 = t.clone();
    t2.push([8, 9, 10]);
    let m = read_stl(write_ascii_stl("s", &v2, &t2).as_bytes(), StlUnits::M).unwrap();
    assert_eq!((m.triangles_read, m.degenerate_dropped), (13, 1));
    // 1e-3 m high it is a thin triangle, kept.
    v2[10].y = 1e-3;
    let m = read_stl(write_ascii_stl("s", &v2, &t2).as_bytes(), StlUnits::M).unwrap();
    assert_eq!((m.triangles_read, m.degenerate_dropped), (13, 0));
}
