//! Generated beds (porosity, surface, coordination, the cache), sweeps and the preset tools'
//! placement, through the library and through the `soilbin` binary.

mod result_schema;

use glam::DVec3;
use serde_json::{Value, json};
use soilbin::runner::bed_metrics::{ball_box_volume, slab_volume};
use soilbin::scenario::presets::{Placement, ToolPreset};
use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("soilbin-bed-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Asserts that one of a result's sanity warnings contains `text`.
fn assert_warns(result: &Value, text: &str) {
    let warnings = &result["sanity"]["warnings"];
    let found = warnings
        .as_array()
        .unwrap()
        .iter()
        .any(|w| w.as_str().unwrap().contains(text));
    assert!(found, "no warning with {text:?} in {warnings}");
}

/// A small bed: 0.12 x 0.12 m bin, radii 5-7.5 mm, levelled at 0.08 m.
fn small_bed(seed: u64) -> Value {
    json!({
        "name": "small bed",
        "seed": seed,
        "soil": {
            "packing": {"kind": "bed", "radius_m": {"min": 0.005, "max": 0.0075}, "depth_m": 0.08},
            "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5
        },
        "contact": {"dashpot": {"kind": "critical", "beta_n": 0.3}},
        "container": {"lo_m": [0, 0, 0], "hi_m": [0.12, 0.12, 0.4],
                      "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}},
        "run": {"steps": 200}
    })
}

fn run_cli(v: &Value, dir: &Path, out: &str, extra: &[&str]) -> Value {
    let f = dir.join(format!("{out}.json"));
    std::fs::write(&f, serde_json::to_string_pretty(v).unwrap()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .arg("run")
        .arg(&f)
        .arg("--out")
        .arg(dir.join(out))
        .arg("--quiet")
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "soilbin run failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(dir.join(out).join("result.json")).unwrap())
        .unwrap()
}

#[test]
fn slab_and_box_volumes_match_closed_forms() {
    // Tolerance: 1e-12 relative for the exact slab formula, 1e-6 for the quadrature.
    let r = 0.01;
    let v = 4.0 / 3.0 * PI * r * r * r;
    let total: f64 = (0..10)
        .map(|k| slab_volume(0.3, r, 0.29 + 0.002 * k as f64, 0.292 + 0.002 * k as f64))
        .sum();
    assert!((total - v).abs() < 1e-12 * v, "{total} vs {v}");
    // Cap of height h: pi h^2 (3r - h) / 3.
    let h = 0.004;
    let cap = PI * h * h * (3.0 * r - h) / 3.0;
    assert!((slab_volume(0.0, r, r - h, 1.0) - cap).abs() < 1e-12 * cap);
    let lo = DVec3::ZERO;
    let hi = DVec3::splat(1.0);
    // Balls cut by the box: 20-point Gauss-Legendre over integrands with square-root ends,
    // within 1e-4 of the ball's volume.
    let half = ball_box_volume(DVec3::new(0.0, 0.5, 0.5), r, lo, hi);
    assert!(
        (half - 0.5 * v).abs() < 1e-4 * v,
        "half {half} vs {}",
        0.5 * v
    );
    let quarter = ball_box_volume(DVec3::new(0.0, 0.0, 0.5), r, lo, hi);
    assert!((quarter - 0.25 * v).abs() < 1e-4 * v, "quarter {quarter}");
    let eighth = ball_box_volume(DVec3::ZERO, r, lo, hi);
    assert!((eighth - 0.125 * v).abs() < 1e-4 * v, "eighth {eighth}");
    let inside = ball_box_volume(DVec3::splat(0.5), r, lo, hi);
    assert!((inside - v).abs() < 1e-12 * v);
}

#[test]
fn settled_bed_reports_porosity_coordination_and_surface_in_the_published_range() {
    let dir = tmp("porosity");
    let doc = run_cli(&small_bed(3), &dir, "bed", &["--no-cache"]);
    let b = &doc["summary"]["bed"];
    let n = b["interior_porosity"].as_f64().unwrap();
    // Gravity-settled frictional spheres (mu 0.5): random loose packing, porosity about
    // 0.40-0.44 (physics.md "Soil bed"); a small bin widens it: accept 0.37-0.47.
    assert!((0.37..=0.47).contains(&n), "porosity {n}");
    let rho = b["bulk_density_kg_m3"].as_f64().unwrap();
    assert!(((1.0 - n) * 2650.0 - rho).abs() < 1e-9);
    // Coordination of loose frictional packings: about 4-6 contacts per ball.
    let z = b["coordination_number"].as_f64().unwrap();
    assert!((3.5..=6.5).contains(&z), "coordination {z}");
    // Levelled at 0.08 m: the half-solid-fraction surface lies within a mean radius of it.
    let depth = b["depth_m"].as_f64().unwrap();
    assert!((depth - 0.08).abs() < 0.00625, "surface depth {depth}");
    assert!(b["converged"].as_bool().unwrap());
    assert_eq!(
        b["balls"].as_u64().unwrap() + b["deleted"].as_u64().unwrap(),
        b["poured"].as_u64().unwrap()
    );
    assert_eq!(doc["summary"]["balls"], b["balls"]);
}

#[test]
fn unreachable_target_porosity_is_reported_not_faked() {
    let dir = tmp("target");
    let mut v = small_bed(4);
    v["soil"]["packing"]["target_porosity"] = json!(0.6);
    let doc = run_cli(&v, &dir, "bed", &["--no-cache"]);
    let b = &doc["summary"]["bed"];
    assert_eq!(b["target_met"], json!(false));
    let n = b["interior_porosity"].as_f64().unwrap();
    assert!((n - 0.6).abs() > 0.02, "porosity {n} claims to meet 0.6");
    assert_warns(&doc, "unreachable");
}

#[test]
fn cached_bed_gives_bit_identical_results_in_a_second_process() {
    let dir = tmp("cache");
    let cache = dir.join("cache");
    let c = cache.to_str().unwrap();
    let v = small_bed(5);
    let a = run_cli(&v, &dir, "a", &["--cache-dir", c]);
    let b = run_cli(&v, &dir, "b", &["--cache-dir", c]);
    let f = run_cli(&v, &dir, "f", &["--no-cache"]);
    assert_eq!(a["provenance"]["bed_from_cache"], json!(false));
    assert_eq!(b["provenance"]["bed_from_cache"], json!(true));
    assert_eq!(a["provenance"]["bed_hash"], b["provenance"]["bed_hash"]);
    assert_eq!(a["provenance"]["state_hash"], b["provenance"]["state_hash"]);
    assert_eq!(a["provenance"]["state_hash"], f["provenance"]["state_hash"]);
    // A different seed is a different bed.
    let d = run_cli(&small_bed(6), &dir, "d", &["--cache-dir", c]);
    assert_ne!(a["provenance"]["bed_hash"], d["provenance"]["bed_hash"]);
    let list = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["cache", "list", "--cache-dir", c])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&list.stdout);
    assert!(text.contains("2 beds"), "{text}");
    assert!(text.contains(a["provenance"]["bed_hash"].as_str().unwrap()));
    let clear = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["cache", "clear", "--cache-dir", c])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&clear.stdout).contains("removed 2"));
    let e = run_cli(&v, &dir, "e", &["--cache-dir", c]);
    assert_eq!(e["provenance"]["bed_from_cache"], json!(false));
}

#[test]
fn concurrent_runs_build_the_same_bed_once() {
    let dir = tmp("concurrent");
    let cache = dir.join("cache");
    let v = small_bed(7);
    let f = dir.join("s.json");
    std::fs::write(&f, v.to_string()).unwrap();
    let kids: Vec<_> = (0..2)
        .map(|k| {
            Command::new(env!("CARGO_BIN_EXE_soilbin"))
                .arg("run")
                .arg(&f)
                .arg("--out")
                .arg(dir.join(format!("o{k}")))
                .arg("--quiet")
                .arg("--cache-dir")
                .arg(&cache)
                .arg("--threads")
                .arg("1")
                .spawn()
                .unwrap()
        })
        .collect();
    for mut k in kids {
        assert!(k.wait().unwrap().success());
    }
    let docs: Vec<Value> = (0..2)
        .map(|k| {
            serde_json::from_str(
                &std::fs::read_to_string(dir.join(format!("o{k}")).join("result.json")).unwrap(),
            )
            .unwrap()
        })
        .collect();
    let built = docs
        .iter()
        .filter(|d| d["provenance"]["bed_from_cache"] == json!(false))
        .count();
    assert_eq!(built, 1, "exactly one process builds the bed");
    assert_eq!(
        docs[0]["provenance"]["state_hash"],
        docs[1]["provenance"]["state_hash"]
    );
}

#[test]
fn sweep_runs_every_point_and_seed_into_one_result() {
    let dir = tmp("sweep");
    let mut base = small_bed(8);
    base["container"]["hi_m"] = json!([0.3, 0.12, 0.4]);
    base["soil"]["packing"]["depth_m"] = json!(0.06);
    base["tools"] = json!([{"name": "blade", "preset": {
        "kind": "blade", "blade": {"width_m": 0.04, "rake_deg": 90, "thickness_m": 0.01, "length_m": 0.1},
        "depth_m": 0.03, "speed_m_s": 0.5, "entry_m": 0.03, "pass_length_m": 0.02, "travel_m": 0.06}}]);
    base["run"] = json!({});
    std::fs::write(dir.join("base.json"), base.to_string()).unwrap();
    let sweep = json!({"kind": "sweep", "name": "depths", "base_path": "base.json",
                       "vary": {"tools.0.preset.depth_m": [0.02, 0.035]}, "replicates": 2});
    let doc = run_cli(
        &sweep,
        &dir,
        "sw",
        &["--cache-dir", dir.join("c").to_str().unwrap()],
    );
    assert_eq!(doc["kind"], "sweep");
    let errors = result_schema::result_schema_errors(&doc);
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(doc["status"], "done");
    assert_eq!(doc["reason"], Value::Null);
    assert_eq!(doc["provenance"]["seed"], 8);
    assert!(doc["sanity"]["warnings"].is_array());
    let pts = doc["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    for (p, d) in pts.iter().zip([0.02, 0.035]) {
        assert_eq!(p["params"]["tools.0.preset.depth_m"], json!(d));
        assert_eq!(p["runs"].as_array().unwrap().len(), 2);
        let seeds: Vec<u64> = p["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["seed"].as_u64().unwrap())
            .collect();
        assert_eq!(seeds, vec![8, 9]);
        let means = p["replicates"]["draft_n"]["means"].as_array().unwrap();
        assert_eq!(means.len(), 2);
        let (a, b) = (means[0].as_f64().unwrap(), means[1].as_f64().unwrap());
        let m = 0.5 * (a + b);
        assert!((p["summary"]["draft_n"]["mean"].as_f64().unwrap() - m).abs() < 1e-12);
        // The sample std of two seed means is |a - b| / sqrt(2) (n - 1 in the denominator).
        let want = (a - b).abs() / 2f64.sqrt();
        let got = p["replicates"]["draft_n"]["between_seed_std"]
            .as_f64()
            .unwrap();
        assert!(
            (got - want).abs() <= 1e-12 * want.max(1e-300),
            "between-seed std {got} against {want} from the seed means {a} and {b}"
        );
        assert!(want > 0.0, "two packings gave the same draft {a}");
    }
    // Deeper cuts need more draft (mean over seeds).
    let d0 = pts[0]["summary"]["draft_n"]["mean"].as_f64().unwrap();
    let d1 = pts[1]["summary"]["draft_n"]["mean"].as_f64().unwrap();
    assert!(d1 > d0, "draft at 35 mm {d1} vs 20 mm {d0}");
    assert!(
        dir.join("sw/plots/forces_vs_tools_0_preset_depth_m.svg")
            .exists()
    );
    assert!(dir.join("sw/points/0001/seed_9/result.json").exists());
}

#[test]
fn sweep_errors_name_the_parameter() {
    let base = small_bed(1);
    let spec: soilbin::study::sweep::SweepSpec = serde_json::from_value(json!({
        "kind": "sweep", "base": base, "vary": {"soil.nothing.here": [1, 2]}}))
    .unwrap();
    let e = soilbin::study::sweep::expand(&spec, spec.base.as_ref().unwrap()).unwrap_err();
    assert!(e.contains("soil.nothing.here"), "{e}");
    let spec: soilbin::study::sweep::SweepSpec = serde_json::from_value(json!({
        "kind": "sweep", "base": base, "vary": {"soil.mu": [0.5, -1.0]}}))
    .unwrap();
    let e = soilbin::study::sweep::expand(&spec, spec.base.as_ref().unwrap()).unwrap_err();
    assert!(e.contains("soil.mu") && e.contains("point 1"), "{e}");
}

/// A walled bin 2 m long and 0.4 m wide with its bed surface at 0.3 m, as tools are placed.
fn two_metre_bin() -> Placement {
    Placement {
        surface_z: 0.3,
        bin_lo: [0.0, 0.0],
        bin_hi: [2.0, 0.4],
        periodic_x: false,
    }
}

#[test]
fn rolling_tine_is_placed_at_depth_and_rolls_at_v_over_r_star() {
    let preset: ToolPreset = serde_json::from_value(json!({
        "kind": "rolling_tine", "depth_m": 0.12, "speed_m_s": 0.4, "offset_deg": 5.0
    }))
    .unwrap();
    let at = two_metre_bin();
    let placed = preset.place(&at, 0.03);
    let ToolPreset::RollingTine(t) = &preset else {
        unreachable!()
    };
    let g = &t.geometry;
    // The deepest any tine point reaches over a revolution (hub height minus the largest
    // distance of a mesh vertex from the axle) is the surface minus the depth.
    let omega = placed.motion.angular_velocity;
    let (hub, axle) = (placed.motion.pivot, omega.normalize());
    let mut reach: f64 = 0.0;
    let mut zmin = f64::INFINITY;
    for (name, shape) in &placed.parts {
        if let soilbin::engine::Shape::Mesh(m) = shape {
            assert!(name.starts_with("tine_"));
            for v in &m.vertices {
                let d = *v - hub;
                reach = reach.max((d - d.dot(axle) * axle).length());
                zmin = zmin.min(v.z);
            }
        }
    }
    // Tolerance 1e-9 m: placement is exact arithmetic on the mesh's own reach.
    assert!(
        (hub.z - reach - (0.3 - 0.12)).abs() < 1e-9,
        "deepest reach {}",
        hub.z - reach
    );
    // At t = 0 tine 0 points down: its tip is within a millimetre of that depth.
    assert!((zmin - 0.18).abs() < 1e-3, "lowest point at t = 0: {zmin}");
    let r_star = g.effective_rolling_radius_m();
    let expect = 0.4 * 5f64.to_radians().cos() / r_star;
    assert!((omega.length() - expect).abs() < 1e-12 * expect);
    // The axle is turned by the offset angle about the vertical.
    let axle = omega.normalize();
    assert!((axle.dot(DVec3::Y) - 5f64.to_radians().cos()).abs() < 1e-12);
    assert!(axle.z.abs() < 1e-15);
    // One pass is one tine period of travel: V (2 pi / 4) / omega.
    let period_travel = 0.4 * (2.0 * PI / 4.0) / expect;
    assert!((placed.pass_length_m - period_travel).abs() < 1e-12);
    // It starts ahead of the bed and counts passes from a tine pointing straight down.
    assert!(placed.motion.pivot.x < 0.0);
    let turned = expect * placed.pass_start_s;
    let k = turned / (2.0 * PI / 4.0);
    assert!(
        (k - k.round()).abs() < 1e-9,
        "a tine points down at the pass start"
    );
    assert_eq!(placed.parts.len(), 5);
}

/// `auto_phase` turns the wheel so that a tine points straight down at the earliest pass
/// start (the hub a half chord past the bed's front end): the pass begins there, not up to a
/// tine period later. Tolerance 1e-9 s / 1e-9 of a period: exact placement arithmetic.
#[test]
fn auto_phase_starts_the_first_pass_at_the_geometric_entry() {
    let at = two_metre_bin();
    for (depth, speed) in [(0.12, 0.4), (0.1, 0.8), (0.2, 1.3)] {
        let place = |auto: bool| {
            let preset: ToolPreset = serde_json::from_value(json!({
                "kind": "rolling_tine", "depth_m": depth, "speed_m_s": speed, "auto_phase": auto
            }))
            .unwrap();
            preset.place(&at, 0.03)
        };
        let (fixed, auto) = (place(false), place(true));
        let half_chord = auto.facts["surface_half_chord_m"].as_f64().unwrap();
        let t_in = (half_chord - auto.motion.pivot.x) / speed;
        assert!(
            (auto.pass_start_s - t_in).abs() < 1e-9,
            "{depth} m, {speed} m/s: pass starts at {} s, entry at {t_in} s",
            auto.pass_start_s
        );
        assert!(fixed.pass_start_s >= t_in - 1e-9);
        assert!(auto.pass_start_s <= fixed.pass_start_s + 1e-9);
        // Same wheel, same start, same speed: only the phase differs.
        assert_eq!(auto.motion.pivot, fixed.motion.pivot);
        assert_eq!(auto.pass_length_m, fixed.pass_length_m);
        let phase = auto.facts["phase_deg"].as_f64().unwrap();
        assert!((0.0..90.0).contains(&phase), "phase {phase}");
        let w = auto.motion.angular_velocity.length();
        let k = (phase.to_radians() + w * auto.pass_start_s) / (2.0 * PI / 4.0);
        assert!(
            (k - k.round()).abs() < 1e-9,
            "a tine points down at the pass start: {k}"
        );
        // The mesh is built turned by that phase: its lowest point at t = 0 is higher than
        // the fixed wheel's (tine 0 straight down) unless the phase is a multiple of 90 deg.
        let lowest = |p: &soilbin::scenario::presets::PlacedTool| {
            p.parts
                .iter()
                .filter_map(|(_, s)| match s {
                    soilbin::engine::Shape::Mesh(m) => {
                        Some(m.vertices.iter().map(|v| v.z).fold(f64::INFINITY, f64::min))
                    }
                    _ => None,
                })
                .fold(f64::INFINITY, f64::min)
        };
        // A tine turned by min(phase, 90 - phase) from the vertical lifts its tip by about
        // reach (1 - cos); half of that, against the mesh's lean and twist.
        let off = phase.min(90.0 - phase).to_radians();
        let reach = auto.facts["reach_radius_m"].as_f64().unwrap();
        let lift = lowest(&auto) - lowest(&fixed);
        println!(
            "{depth} m, {speed} m/s: phase {phase:.2} deg, pass start {:.3} s (fixed {:.3} s), lowest point lifted {lift:.4} m",
            auto.pass_start_s, fixed.pass_start_s
        );
        assert!(
            lift > 0.5 * reach * (1.0 - off.cos()) - 1e-9,
            "{depth} m, {speed} m/s: phase {phase} deg lifts the lowest point by {lift} m"
        );
    }
}

/// A blade's offset (yaw) angle turns its mesh about the vertical through the middle of its
/// tip; it still travels along +x, starts clear of the bed and keeps its working depth.
/// Tolerance 1e-12: exact rotation of the mesh vertices.
#[test]
fn blade_offset_angle_turns_the_blade_about_the_vertical_through_its_tip() {
    let spec = |offset: f64| {
        json!({"kind": "blade", "blade": {"width_m": 0.04, "rake_deg": 60, "thickness_m": 0.01,
               "length_m": 0.1}, "depth_m": 0.03, "speed_m_s": 0.5, "offset_deg": offset})
    };
    let at = Placement {
        surface_z: 0.06,
        bin_lo: [0.0, 0.0],
        bin_hi: [0.3, 0.2],
        periodic_x: false,
    };
    let mesh_of = |p: &soilbin::scenario::presets::PlacedTool| match &p.parts[0].1 {
        soilbin::engine::Shape::Mesh(m) => m.vertices.clone(),
        _ => panic!("a blade is a mesh"),
    };
    let straight: ToolPreset = serde_json::from_value(spec(0.0)).unwrap();
    let turned: ToolPreset = serde_json::from_value(spec(20.0)).unwrap();
    let (a, b) = (straight.place(&at, 0.03), turned.place(&at, 0.03));
    assert_eq!(b.motion.velocity, DVec3::new(0.5, 0.0, 0.0));
    assert_eq!(b.motion.angular_velocity, DVec3::ZERO);
    let (va, vb) = (mesh_of(&a), mesh_of(&b));
    let rot = glam::DQuat::from_rotation_z(20f64.to_radians());
    // Each vertex, taken about its placed tip centre, is the straight blade's turned by 20 deg.
    for (p, q) in va.iter().zip(&vb) {
        let want = rot * (*p - a.reference);
        assert!((*q - b.reference - want).length() < 1e-12);
    }
    // Same depth, and the front-most point still starts clear of the bed.
    let zmin = vb.iter().map(|v| v.z).fold(f64::INFINITY, f64::min);
    assert!((zmin - (0.06 - 0.03)).abs() < 1e-12, "lowest point {zmin}");
    let xmax = vb.iter().map(|v| v.x).fold(f64::NEG_INFINITY, f64::max);
    assert!(
        xmax < 0.0,
        "front-most point {xmax} inside the bed at the start"
    );
    assert_eq!(b.facts["offset_deg"], json!(20.0));
    // Out of range: the error names the field and the range.
    let bad: ToolPreset = serde_json::from_value(spec(50.0)).unwrap();
    let e = bad.validate("tools[0].preset").unwrap_err().to_string();
    assert!(
        e.contains("tools[0].preset.offset_deg") && e.contains("45"),
        "{e}"
    );
}

#[test]
fn stl_tool_in_millimetres_is_read_scaled_and_its_bounding_box_echoed() {
    let dir = tmp("stl");
    let (v, t) = soilbin::scenario::build::box_mesh(
        DVec3::new(50.0, 0.0, 20.0),
        DVec3::new(10.0, 40.0, 40.0),
        glam::DQuat::IDENTITY,
    );
    let bytes = soilbin::scenario::tools::stl::write_binary_stl(&v, &t);
    std::fs::write(dir.join("blade.stl"), bytes).unwrap();
    let sc = json!({
        "name": "stl tool",
        "soil": {"packing": {"kind": "list", "balls": [
            {"pos_m": [0.0, 0.0, 0.01], "radius_m": 0.005}]},
            "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
        "tools": [{"name": "probe", "parts": [{"name": "stl_blade",
            "shape": {"kind": "stl", "path": "blade.stl", "units": "mm", "offset_m": [0.0, 0.0, 0.1]},
            "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}}],
            "motion": {"velocity_m_s": [-0.1, 0.0, 0.0]}}],
        "run": {"steps": 20}
    });
    let doc = run_cli(&sc, &dir, "stl", &["--no-cache"]);
    let m = &doc["summary"]["stl_meshes"][0];
    assert_eq!(m["triangles"], json!(12));
    // mm -> m, then the offset: x 45..55 mm, y -20..20 mm, z 0..40 mm + 0.1 m (1e-9 m: f32 file).
    let lo: Vec<f64> = m["bbox_min_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let hi: Vec<f64> = m["bbox_max_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (a, b) in lo.iter().zip([0.045, -0.02, 0.1]) {
        assert!((a - b).abs() < 1e-6, "{lo:?}");
    }
    for (a, b) in hi.iter().zip([0.055, 0.02, 0.14]) {
        assert!((a - b).abs() < 1e-6, "{hi:?}");
    }
    // A missing file is an error naming the field.
    let mut bad = sc.clone();
    bad["tools"][0]["parts"][0]["shape"]["path"] = json!("nothere.stl");
    let f = dir.join("bad.json");
    std::fs::write(&f, bad.to_string()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .arg("run")
        .arg(&f)
        .arg("--out")
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("shape.path"));
}

#[test]
fn field_bulk_density_label_does_not_change_the_bed_hash() {
    let a: soilbin::scenario::Scenario = serde_json::from_value(small_bed(3)).unwrap();
    let mut v = small_bed(3);
    v["soil"]["field_bulk_density_kg_m3"] = json!(900.0);
    let b: soilbin::scenario::Scenario = serde_json::from_value(v).unwrap();
    let ha = soilbin::scenario::bed::bed_hash(&a).unwrap();
    assert_eq!(ha, soilbin::scenario::bed::bed_hash(&b).unwrap());
    // What shapes settling still does.
    let mut c = small_bed(3);
    c["soil"]["mu"] = json!(0.3);
    let c: soilbin::scenario::Scenario = serde_json::from_value(c).unwrap();
    assert_ne!(ha, soilbin::scenario::bed::bed_hash(&c).unwrap());
}

/// The time step's dashpot-factor rule: `largest` written out is the default left out (the
/// same bed and cache key, so beds cached before the rule existed are still found), while
/// `per_term` settles the bed with another step and so keys another bed.
#[test]
fn the_default_dashpot_factor_rule_keeps_the_bed_hash() {
    let hash = |rule: Option<&str>| {
        let mut v = small_bed(3);
        if let Some(r) = rule {
            v["run"]["time_step"] = json!({"kind": "auto", "safety": 0.8, "dashpot_factor": r});
        }
        let s: soilbin::scenario::Scenario = serde_json::from_value(v).unwrap();
        soilbin::scenario::bed::bed_hash(&s).unwrap()
    };
    let none = hash(None);
    assert_eq!(none, hash(Some("largest")));
    assert_ne!(none, hash(Some("per_term")));
    // Written back as before the rule existed (the bed's key hashes this form).
    let s: soilbin::scenario::Scenario = serde_json::from_value(small_bed(3)).unwrap();
    assert_eq!(
        serde_json::to_value(s.run.time_step).unwrap(),
        json!({"kind": "auto", "safety": 0.8})
    );
}

/// With `auto_phase` on, a stated `geometry.phase_deg` is refused by name rather than
/// silently replaced; with it off (the default) the phase is taken as given.
#[test]
fn a_stated_phase_with_auto_phase_on_is_refused() {
    let at = two_metre_bin();
    let preset = |auto: Option<bool>| -> ToolPreset {
        let mut doc = json!({"kind": "rolling_tine", "depth_m": 0.12, "speed_m_s": 0.4,
                             "geometry": {"phase_deg": 10.0}});
        if let Some(a) = auto {
            doc["auto_phase"] = json!(a);
        }
        serde_json::from_value(doc).unwrap()
    };
    let err = preset(Some(true))
        .validate("tools.0.preset")
        .expect_err("a phase with auto_phase on");
    assert_eq!(err.field, "tools.0.preset.geometry.phase_deg");
    assert!(
        err.message.contains("auto_phase") && err.message.contains("10 deg"),
        "{}",
        err.message
    );
    for auto in [None, Some(false)] {
        let p = preset(auto);
        p.validate("tools.0.preset")
            .expect("a phase with auto_phase off");
        assert_eq!(p.place(&at, 0.03).facts["phase_deg"], json!(10.0));
    }
}

/// Pinned bug: a bed poured with rolling resistance stood in the columns of the lattice it
/// was poured from (examples/tine-small.json on packing seed 9007 with `contact.rolling_mu`
/// 0.1: coordination 2.0 and porosity 0.63, against 5.1 and 0.42 without), so a run's rolling resistance also
/// changed its soil's packing. The bed now settles without it unless `settle_rolling_mu`
/// asks, and a bed left that loose is reported.
#[test]
fn a_bed_with_rolling_resistance_no_longer_stands_in_its_pour_columns() {
    let dir = tmp("rolling");
    let plain = run_cli(&small_bed(5), &dir, "plain", &["--no-cache"]);
    let mut v = small_bed(5);
    v["contact"]["rolling_mu"] = json!(0.1);
    let rolling = run_cli(&v, &dir, "rolling", &["--no-cache"]);
    let (a, b) = (&plain["summary"]["bed"], &rolling["summary"]["bed"]);
    // The same bed, bit for bit: the same balls and measures, and one cache key.
    for key in [
        "balls",
        "interior_porosity",
        "coordination_number",
        "surface_z_m",
    ] {
        assert_eq!(a[key], b[key], "{key}");
    }
    let z = b["coordination_number"].as_f64().unwrap();
    assert!((3.5..=6.5).contains(&z), "coordination {z}");
    let sc =
        |v: &Value| -> soilbin::scenario::Scenario { serde_json::from_value(v.clone()).unwrap() };
    let key = soilbin::scenario::bed::bed_hash(&sc(&v)).unwrap();
    assert_eq!(
        key,
        soilbin::scenario::bed::bed_hash(&sc(&small_bed(5))).unwrap()
    );
    // Asked to settle with it, the bed keeps its columns and says so.
    let mut w = v.clone();
    w["soil"]["packing"]["settle_rolling_mu"] = json!(0.1);
    assert_ne!(key, soilbin::scenario::bed::bed_hash(&sc(&w)).unwrap());
    let loose = run_cli(&w, &dir, "loose", &["--no-cache"]);
    let z = loose["summary"]["bed"]["coordination_number"]
        .as_f64()
        .unwrap();
    assert!(
        z < 3.0,
        "coordination {z} with rolling resistance while settling"
    );
    assert_warns(&loose, "coordination number");
    // Out of range, by name.
    w["soil"]["packing"]["settle_rolling_mu"] = json!(-0.1);
    let e = soilbin::scenario::validate::validate(&sc(&w))
        .unwrap_err()
        .to_string();
    assert!(e.contains("settle_rolling_mu"), "{e}");
}

/// A settling rolling resistance stated as 0 is the default, so it is the same bed under the
/// same cache key (it was a second key, and a needless rebuild).
#[test]
fn a_settling_rolling_resistance_stated_as_zero_reuses_the_default_bed() {
    let sc =
        |v: &Value| -> soilbin::scenario::Scenario { serde_json::from_value(v.clone()).unwrap() };
    let absent = small_bed(5);
    let mut zero = absent.clone();
    zero["soil"]["packing"]["settle_rolling_mu"] = json!(0.0);
    let mut some = absent.clone();
    some["soil"]["packing"]["settle_rolling_mu"] = json!(0.05);
    let key = |v: &Value| soilbin::scenario::bed::bed_hash(&sc(v)).unwrap();
    assert_eq!(key(&absent), key(&zero));
    assert_ne!(key(&absent), key(&some));
}

/// The tools list of a 40 mm, 60 deg blade at 30 mm depth and 0.5 m/s, entering over 30 mm,
/// averaging passes of `pass_m` over `travel_m` of travel.
fn small_blade(pass_m: f64, travel_m: f64) -> Value {
    json!([{"name": "blade", "preset": {"kind": "blade",
        "blade": {"width_m": 0.04, "rake_deg": 60, "thickness_m": 0.008, "length_m": 0.08},
        "depth_m": 0.03, "speed_m_s": 0.5, "entry_m": 0.03, "pass_length_m": pass_m,
        "travel_m": travel_m}}])
}

/// With no pass complete (a travel shorter than one pass), the reported means are over the
/// travel after the first pass's start, not over the whole run: they were diluted by the
/// lead-in, when the tool is still outside the soil or entering it.
#[test]
fn a_run_shorter_than_a_pass_reports_means_after_entry_not_over_the_lead_in() {
    let dir = tmp("short-pass");
    let mut v = small_bed(3);
    v["run"] = json!({});
    v["tools"] = small_blade(0.1, 0.04);
    let r = run_cli(&v, &dir, "short", &["--no-cache"]);
    let s = &r["summary"];
    assert_eq!(s["draft_n"]["passes"], 0);
    assert_eq!(s["draft_n"]["over"], "after_entry", "{}", s["draft_n"]);
    let start = s["pass_start_s"].as_f64().unwrap();
    let csv = std::fs::read_to_string(dir.join("short").join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "draft_n").unwrap();
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (c[0], c[col])
        })
        .collect();
    // Rows are means over equal numbers of steps; those wholly after the start stand for
    // the steps after it (the one across the start is left out: a few percent of them).
    let row_dt = rows[1].0 - rows[0].0;
    let after: Vec<f64> = rows
        .iter()
        .filter(|(t, _)| *t - row_dt >= start)
        .map(|(_, d)| *d)
        .collect();
    assert!(after.len() >= 10, "{} rows after the start", after.len());
    let after_mean = after.iter().sum::<f64>() / after.len() as f64;
    let whole_mean = rows.iter().map(|(_, d)| d).sum::<f64>() / rows.len() as f64;
    let mean = s["draft_n"]["mean"].as_f64().unwrap();
    assert!(
        after_mean > 0.0 && whole_mean < 0.8 * after_mean,
        "{whole_mean} {after_mean}"
    );
    assert!(
        (mean - after_mean).abs() <= 0.1 * after_mean,
        "reported {mean}, rows after entry {after_mean}, whole run {whole_mean}"
    );
    assert_warns(&r, "after the first pass's start");
}

/// The loop's simulator notes when its runs hold no whole pass (their means then depend on
/// where in the period the run stops), and says nothing when every run held one; a halved
/// pass-length knob that leaves no whole pass of a one-pass travel is declared not
/// comparable with the base (part of a pass against a whole one), a doubled one is not.
#[test]
fn the_loop_notes_runs_that_held_no_whole_pass() {
    use soilbin::study::dem_simulator::{DemOptions, DemSimulator};
    use soilbin::study::measured::{Condition, Depth, Observable};
    use soilbin::study::residual_loop::{NumericalKnob, NumericsChange, RunRequest, Simulator};
    let dir = tmp("loop-window");
    let req = |numerics: Option<f64>| RunRequest {
        row: 0,
        condition: Condition {
            depth: Depth::At { depth_m: 0.03 },
            speed_m_s: None,
            offset_deg: None,
        },
        observables: vec![Observable::Draft],
        effect: None,
        seed: 3,
        numerics: numerics.map(|factor| NumericsChange {
            knob: NumericalKnob::PassLength,
            factor,
        }),
    };
    let sim_for = |travel: f64| {
        let mut v = small_bed(3);
        v["run"] = json!({});
        v["tools"] = small_blade(0.02, travel);
        let mut o = DemOptions::new(dir.join("cache"));
        o.threads = 1;
        o.knobs = Some(Vec::new());
        let mut sim = DemSimulator::new(v, &dir, o).expect("valid base");
        let out = sim.simulate(&[req(None)]);
        assert!(out[0].is_ok(), "{:?}", out[0]);
        sim
    };
    let short = sim_for(0.012).notes();
    assert_eq!(short.len(), 1, "{short:?}");
    assert!(
        short[0].starts_with("1 of 1 runs") && short[0].contains("travel_m is 0.012 m"),
        "{}",
        short[0]
    );
    let mut sim = sim_for(0.025);
    assert!(sim.notes().is_empty());
    for f in [0.5, 2.0] {
        let out = sim.simulate(&[req(Some(f))]);
        assert!(out[0].is_ok(), "{:?}", out[0]);
    }
    let why = sim
        .not_comparable(&req(Some(0.5)))
        .expect("halved: part of a pass");
    assert!(why.contains("pass_length x0.5"), "{why}");
    assert_eq!(sim.not_comparable(&req(Some(2.0))), None);
    // Knob runs stay out of the count of runs without a whole pass.
    assert!(sim.notes().is_empty(), "{:?}", sim.notes());
}

/// With `run.steps` or `run.duration_s` stated the travel does not set the run's length, so
/// the pass-length knob would change only the bin: the loop is not offered it then.
#[test]
fn the_pass_length_knob_is_not_offered_when_the_run_length_is_fixed() {
    use soilbin::study::dem_simulator::{DemOptions, DemSimulator};
    use soilbin::study::residual_loop::{NumericalKnob, Simulator};
    let dir = tmp("knobs-fixed-run");
    let knobs = |run: Value| {
        let mut v = small_bed(3);
        v["run"] = run;
        v["tools"] = small_blade(0.02, 0.05);
        DemSimulator::new(v, &dir, DemOptions::new(dir.join("cache")))
            .expect("valid base")
            .numerical_knobs()
    };
    assert!(knobs(json!({})).contains(&NumericalKnob::PassLength));
    assert!(!knobs(json!({"steps": 500})).contains(&NumericalKnob::PassLength));
    assert!(!knobs(json!({"duration_s": 0.2})).contains(&NumericalKnob::PassLength));
}

/// A small four-tine wheel (hub 20 mm, tines 50 mm) rolled 0.22 m through a small bed at
/// 30 mm and 0.5 m/s: the derived outputs are the arithmetic of the forces they come from.
/// Draft power = draft x speed / 1000 and draft per metre = draft / tine spacing (1e-12
/// relative); the per-part (per-tine and hub) pass means sum to the whole tool's (1e-9
/// relative); the shaft torque of every row of `timeseries.csv` is the sum of the parts'
/// moments about the axle (here the y axis), and the whole tool's draft and vertical force the
/// sums of the parts' -fx and fz, to the CSV's ten digits; the analytical envelope beside the
/// DEM result is the narrow-tine formula (Reece wedge, Godwin-Spoor width, speed term) at
/// the run's own blade width, depth, speed and bed unit weight (1e-12 relative).
#[test]
fn a_rolling_tine_runs_outputs_are_the_arithmetic_of_its_forces() {
    let dir = tmp("tine-outputs");
    let mut v = small_bed(4);
    v["container"]["hi_m"] = json!([0.36, 0.12, 0.4]);
    v["soil"]["packing"]["depth_m"] = json!(0.06);
    v["soil"]["field_bulk_density_kg_m3"] = json!(900.0);
    v["run"] = json!({});
    v["tools"] = json!([{"name": "wheel", "preset": {"kind": "rolling_tine",
        "geometry": {"tine_length_m": 0.05, "hub_radius_m": 0.02, "hub_width_m": 0.02,
                     "blade_width_m": 0.012, "blade_thickness_m": 0.004, "root_inset_m": 0.005},
        "depth_m": 0.03, "speed_m_s": 0.5, "travel_m": 0.22, "tine_spacing_m": 0.15,
        "auto_phase": true}}]);
    let r = run_cli(
        &v,
        &dir,
        "wheel",
        &["--cache-dir", dir.join("c").to_str().unwrap()],
    );
    let s = &r["summary"];
    let num = |x: &Value| x.as_f64().unwrap_or_else(|| panic!("not a number: {x}"));
    let close = |a: f64, b: f64, tol: f64, what: &str| {
        assert!(
            (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-300),
            "{what}: {a} against {b}"
        );
    };
    let draft = num(&s["draft_n"]["mean"]);
    assert!(
        s["draft_n"]["passes"].as_u64().unwrap() >= 2,
        "{}",
        s["draft_n"]
    );
    assert!(draft > 0.0, "draft {draft}");
    close(
        num(&s["draft_power_kw"]["mean"]),
        draft * 0.5 / 1000.0,
        1e-12,
        "draft power",
    );
    close(
        num(&s["draft_per_m_n_m"]["mean"]),
        draft / 0.15,
        1e-12,
        "draft per metre",
    );
    let parts = s["per_part"].as_object().unwrap();
    assert_eq!(parts.len(), 5, "four tines and the hub: {:?}", parts.keys());
    for key in ["draft_n", "vertical_n", "lateral_n"] {
        let sum: f64 = parts.values().map(|p| num(&p[key]["mean"])).sum();
        close(sum, num(&s[key]["mean"]), 1e-9, key);
    }
    assert!(s["torque_nm"]["mean"].is_number());

    // Row by row in the time series.
    let csv = std::fs::read_to_string(dir.join("wheel").join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        head.iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name}"))
    };
    let names: Vec<&String> = parts.keys().collect();
    let mut rows = 0;
    for l in lines {
        let c: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        let sum = |suffix: &str| -> (f64, f64) {
            names.iter().fold((0.0, 0.0), |(s, m), n| {
                let x = c[col(&format!("{n}_{suffix}"))];
                (s + x, m.max(x.abs()))
            })
        };
        for (total, suffix, sign) in [
            ("shaft_torque_nm", "ty_nm", 1.0),
            ("draft_n", "fx_n", -1.0),
            ("vertical_n", "fz_n", 1.0),
        ] {
            let (s, scale) = sum(suffix);
            let want = sign * s;
            let got = c[col(total)];
            assert!(
                (got - want).abs() <= 1e-8 * scale.max(got.abs()) + 1e-12,
                "{total} {got} against the parts' {want} at t = {} s",
                c[0]
            );
        }
        rows += 1;
    }
    assert!(rows > 10, "{rows} rows");

    // The analytical envelope, recomputed from the run's own inputs.
    use soilbin::analytics::godwin_spoor::{NarrowTineInput, narrow_tine};
    use soilbin::analytics::reece::ReeceInput;
    let gamma = num(&s["bed"]["bulk_density_kg_m3"]) * 9.81;
    let an = narrow_tine(&NarrowTineInput {
        wedge: ReeceInput {
            rake_deg: 90.0,
            phi_deg: 28.0,
            delta_deg: 0.42f64.atan().to_degrees(),
            gamma_n_m3: gamma,
            cohesion_pa: 0.0,
            adhesion_pa: 0.0,
            surcharge_pa: 0.0,
            depth_m: 0.03,
            width_m: 0.012,
            speed_m_s: 0.5,
        },
        ..NarrowTineInput::default()
    })
    .unwrap();
    close(
        num(&s["analytical"]["cohesionless_phi28"]["draft_n"]),
        an.draft_n,
        1e-12,
        "analytical draft",
    );

    // The sanity checks that need the run's placement and bed: the failure zone (half the
    // blade plus the rupture distance) against the bin's half-width, the blade against the
    // mean particle diameter, the bed's unit weight against the field's; each warned of here
    // (0.084 m against 0.06 m; about one diameter; about 1.7 times).
    let warned = |what: &str| {
        r["sanity"]["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|m| m.as_str().unwrap().contains(what))
    };
    let zone = 0.006 + an.rupture_distance_m;
    close(
        num(&s["analytical"]["failure_zone_half_width_m"]),
        zone,
        1e-12,
        "failure zone",
    );
    close(
        num(&s["analytical"]["bin_half_width_m"]),
        0.06,
        1e-12,
        "bin half-width",
    );
    assert!(zone > 0.06 && warned("the analytical failure zone reaches"));
    // Radii uniform in 5-7.5 mm: a mean diameter of 12.5 mm, the sample's within 3%.
    close(
        num(&s["analytical"]["tool_width_over_particle_diameter"]),
        0.012 / 0.0125,
        0.03,
        "tool over particle size",
    );
    assert!(warned("mean particle diameters wide"));
    let bulk = num(&s["bed"]["bulk_density_kg_m3"]);
    close(
        num(&r["sanity"]["bed_unit_weight_n_m3"]),
        bulk * 9.81,
        1e-12,
        "unit weight",
    );
    let ratio = bulk / 900.0;
    close(
        num(&r["sanity"]["bed_over_field_unit_weight"]),
        ratio,
        1e-12,
        "over the field's",
    );
    assert!(
        ratio > 1.25 && warned("times the field's"),
        "unit weight ratio {ratio}: warned of above 1.25"
    );
}

/// The disturbance measures on a bed of known shape: a cubic lattice of balls of diameter
/// u = 1/64 m (24 x 8 x 8, solid fraction pi/6), with a trench two balls wide and two deep cut
/// along the whole bin (columns 3-4) and a ridge of one ball on column 0, and the tool's
/// reference 22 u along (so the measured stretch is 2 u to 22 u). Against the hand count:
/// the surface profile rises by u on the ridge, falls by 2 u over the trench and is level
/// elsewhere; the loosened cross-section is the trench's 4 u^2; the worked zone (half the
/// width plus the depth to each side, the working depth down) holds 12 cells of which the
/// trench empties 4, a bulk density change of -100/3 %; each cell's solid fraction is pi/6 or
/// 0. Tolerance 1e-12 (exact binary arithmetic but for pi).
#[test]
fn disturbance_measures_match_the_hand_count_on_a_lattice_with_a_trench_and_a_ridge() {
    use soilbin::engine::geometry::Plane;
    use soilbin::engine::*;
    let u = 1.0 / 64.0;
    let r = 0.5 * u;
    let mut specs = Vec::new();
    for ix in 0..24 {
        for iy in 0..8 {
            let layers = if iy == 0 { 9 } else { 8 };
            for iz in 0..layers {
                if (iy == 3 || iy == 4) && iz >= 6 {
                    continue;
                }
                let p = DVec3::new(
                    (ix as f64 + 0.5) * u,
                    (iy as f64 + 0.5) * u,
                    (iz as f64 + 0.5) * u,
                );
                specs.push(BallSpec::new(p, r, 2650.0, 1e4, 1e4, 0.5));
            }
        }
    }
    let far = Tool {
        name: "tool".into(),
        parts: vec![ToolPart {
            name: "plate".into(),
            shape: Shape::Plane(Plane::new(DVec3::new(0.0, 0.0, 1.0), -DVec3::Z)),
            material: ToolMaterial::new(1e9, 1e9, 0.4),
        }],
        motion: Motion {
            pivot: DVec3::new(22.0 * u, 4.0 * u, 1.0),
            ..Motion::fixed()
        },
        reference: DVec3::ZERO,
    };
    let params = SimParams {
        gravity: DVec3::ZERO,
        ..SimParams::default()
    };
    let w = World::new(params, &specs, vec![far], None).unwrap();
    let facts = json!({"surface_z_m": 8.0 * u, "depth_m": 2.0 * u, "bin_lo_m": [0.0, 0.0],
                       "bin_hi_m": [24.0 * u, 8.0 * u], "lateral_position_m": 4.0 * u,
                       "width_m": 2.0 * u, "reach_radius_m": 0.0});
    let bulk = PI / 6.0;
    let d = soilbin::output::disturbance::disturbance(&w, 0, &facts, bulk).expect("a stretch");
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() <= 1e-12 * b.abs().max(u),
            "{what}: {a} against {b}"
        );
    };
    assert_eq!(d["stretch_x_m"], json!([2.0 * u, 22.0 * u]));
    let profile = d["surface_profile"].as_array().unwrap();
    assert_eq!(profile.len(), 8);
    for (iy, p) in profile.iter().enumerate() {
        close(p[0].as_f64().unwrap(), (iy as f64 + 0.5) * u, "profile y");
        let want = match iy {
            0 => u,
            3 | 4 => -2.0 * u,
            _ => 0.0,
        };
        close(
            p[1].as_f64().unwrap(),
            want,
            &format!("surface rise of column {iy}"),
        );
    }
    close(
        d["loosened_area_m2"].as_f64().unwrap(),
        4.0 * u * u,
        "loosened area",
    );
    let zone = &d["worked_zone"];
    close(
        zone["half_width_m"].as_f64().unwrap(),
        3.0 * u,
        "zone half-width",
    );
    close(
        zone["solid_fraction"].as_f64().unwrap(),
        bulk * 8.0 / 12.0,
        "zone solid fraction",
    );
    close(
        zone["bulk_density_change_pct"].as_f64().unwrap(),
        -100.0 / 3.0,
        "bulk density change",
    );
    for c in d["cross_section"]["cells"].as_array().unwrap() {
        let (y, z, sf) = (
            c[0].as_f64().unwrap(),
            c[1].as_f64().unwrap(),
            c[2].as_f64().unwrap(),
        );
        let (iy, iz) = ((y / u - 0.5).round() as i64, (z / u - 0.5).round() as i64);
        let filled = if iy == 0 {
            iz <= 8
        } else if iy == 3 || iy == 4 {
            iz <= 5
        } else {
            iz <= 7
        };
        close(
            sf,
            if filled { bulk } else { 0.0 },
            &format!("cell ({y}, {z})"),
        );
    }
}

/// The working depth's reference, the bed surface, is where the slice solid fraction falls to
/// half its bulk value. On a simple cubic lattice (12 x 12 x 8 balls of radius r, touching)
/// a slice at height delta above the top layer's centres holds pi (r^2 - delta^2) / (2r)^2,
/// the bulk pi / 6, so the surface lies r sqrt(2/3) above the top centres: within 0.1 r (the
/// profile's slices are r / 2 thick and interpolated linearly). Interior balls have the
/// lattice's 6 contacts exactly.
#[test]
fn the_surface_of_a_cubic_lattice_is_where_its_slices_fall_to_half_the_bulk_solid_fraction() {
    use soilbin::engine::*;
    let r = 0.005;
    let s = 2.0 * r * (1.0 - 1e-6);
    let mut specs = Vec::new();
    for ix in 0..12 {
        for iy in 0..12 {
            for iz in 0..8 {
                let p = DVec3::new(r + ix as f64 * s, r + iy as f64 * s, r + iz as f64 * s);
                specs.push(BallSpec::new(p, r, 2650.0, 1e4, 1e4, 0.5));
            }
        }
    }
    let params = SimParams {
        gravity: DVec3::ZERO,
        ..SimParams::default()
    };
    let w = World::new(params, &specs, vec![], None).unwrap();
    let side = 12.0 * s;
    let m = soilbin::runner::bed_metrics::measure(&w, [0.0, 0.0], [side, side], 0.0);
    let top = r + 7.0 * s;
    let want = top + r * (2.0f64 / 3.0).sqrt();
    assert!(
        (m.surface_z - want).abs() <= 0.1 * r,
        "surface {} m against {want} m (top centres at {top} m)",
        m.surface_z
    );
    assert_eq!(m.coordination, 6.0, "interior coordination");
}

/// A bed generated with periodic sides across the bin (y) settles into the same random loose
/// packing as a walled one (porosity 0.37-0.47, 3.5-6.5 contacts per ball, the surface within
/// a mean radius of its level), has no side walls in y (no `wall_y_*` columns in the time
/// series, where the walled bed has them), and is another bed under another cache key.
#[test]
fn a_bed_with_periodic_sides_settles_like_a_walled_one_without_its_side_walls() {
    let dir = tmp("periodic");
    let mut v = small_bed(6);
    v["periodic"] = json!({"y": true, "lo_m": [0, 0, 0], "hi_m": [0.12, 0.12, 0.4]});
    let doc = run_cli(&v, &dir, "p", &["--no-cache"]);
    let b = &doc["summary"]["bed"];
    let n = b["interior_porosity"].as_f64().unwrap();
    assert!((0.37..=0.47).contains(&n), "porosity {n}");
    let z = b["coordination_number"].as_f64().unwrap();
    assert!((3.5..=6.5).contains(&z), "coordination {z}");
    let depth = b["depth_m"].as_f64().unwrap();
    assert!((depth - 0.08).abs() < 0.00625, "surface depth {depth}");
    let head = |name: &str| {
        std::fs::read_to_string(dir.join(name).join("timeseries.csv"))
            .unwrap()
            .lines()
            .next()
            .unwrap()
            .to_string()
    };
    assert!(!head("p").contains("wall_y_lo"), "{}", head("p"));
    assert!(head("p").contains("wall_x_lo"), "{}", head("p"));
    run_cli(&small_bed(6), &dir, "w", &["--no-cache"]);
    assert!(head("w").contains("wall_y_lo"), "{}", head("w"));
    let sc =
        |v: &Value| -> soilbin::scenario::Scenario { serde_json::from_value(v.clone()).unwrap() };
    assert_ne!(
        soilbin::scenario::bed::bed_hash(&sc(&v)).unwrap(),
        soilbin::scenario::bed::bed_hash(&sc(&small_bed(6))).unwrap()
    );
}

/// The bed cache key is a hash of the bed's whole definition, which carries the engine's
/// physics version and the bed format's version beside the seed (so a new physics version
/// changes the hashed text of every bed): the key recomputed from the definition's text
/// matches, and another seed gives another key.
#[test]
fn the_bed_cache_key_hashes_a_definition_that_carries_the_physics_version() {
    use soilbin::scenario::bed::{BED_FORMAT_VERSION, bed_definition, bed_hash, fnv1a64};
    let sc =
        |v: &Value| -> soilbin::scenario::Scenario { serde_json::from_value(v.clone()).unwrap() };
    let s = sc(&small_bed(3));
    let def = bed_definition(&s).expect("a generated bed");
    assert_eq!(
        def["physics_version"],
        json!(soilbin::engine::PHYSICS_VERSION)
    );
    assert_eq!(def["bed_format"], json!(BED_FORMAT_VERSION));
    assert_eq!(def["seed"], json!(3));
    let text = serde_json::to_string(&def).unwrap();
    let mut salted = b"soilbin-bed:".to_vec();
    salted.extend_from_slice(text.as_bytes());
    let want = format!("{:016x}{:016x}", fnv1a64(text.as_bytes()), fnv1a64(&salted));
    assert_eq!(bed_hash(&s).unwrap(), want);
    assert_ne!(bed_hash(&sc(&small_bed(4))), bed_hash(&s));
}

/// The study's cone scenario (`examples/study-cone.json`).
fn study_cone() -> Value {
    serde_json::from_str(include_str!("../examples/study-cone.json")).expect("example")
}

/// The loop's simulator on `base`, one thread, its bed cache in a fresh folder `name`.
fn loop_simulator(name: &str, base: Value) -> soilbin::study::dem_simulator::DemSimulator {
    use soilbin::study::dem_simulator::{DemOptions, DemSimulator};
    let dir = tmp(name);
    let mut o = DemOptions::new(dir.join("cache"));
    o.threads = 1;
    DemSimulator::new(base, &dir, o).expect("valid base")
}

/// A cone data set from `csv`, its sidecar's units those of the columns' suffixes.
fn cone_data(csv: &str) -> soilbin::study::measured::MeasuredData {
    use soilbin::study::measured;
    let units: Vec<String> = csv
        .lines()
        .next()
        .expect("a header")
        .split(',')
        .map(|c| {
            format!(
                r#""{c}": "{}""#,
                measured::column_unit(c).expect("a known column")
            )
        })
        .collect();
    let side = format!(
        r#"{{"tool": "cone", "soil": "clay", "source": "test", "units": {{{}}}}}"#,
        units.join(", ")
    );
    measured::parse("c.csv", csv, "c.json", &side).expect("loads")
}

/// Bug: a cone data set with an `offset_deg` column was taken, and the angle silently
/// ignored (a cone is pushed straight down); the loop now refuses it before any run, as it
/// refuses a force column for a cone.
#[test]
fn an_offset_angle_for_a_cone_is_refused() {
    use soilbin::study::residual_loop::Simulator;
    let sim = loop_simulator("cone-offset", study_cone());
    let with = cone_data("depth_m,offset_deg,cone_index_kpa\n0.05,5,500\n0.1,5,520\n");
    let why = sim.check_data(&with).expect("refused");
    assert!(why.contains("line 2: `offset_deg`"), "{why}");
    let without = cone_data("depth_m,cone_index_kpa\n0.05,500\n0.1,520\n");
    assert_eq!(sim.check_data(&without), None);
}

/// Bug: a cone row with no reading of its own (a surface reading at 0 m, or a band between
/// two readings: the cone reads every 25 mm from 25 mm, each over +- 12.5 mm) passed the
/// loop's checks, and its base run then failed for want of a reading, stopping the loop
/// with no report (at its very end for a held-out row). It is refused before any run.
#[test]
fn a_cone_row_without_a_reading_is_refused_before_any_run() {
    use soilbin::study::residual_loop::Simulator;
    let sim = loop_simulator("cone-no-reading", study_cone());
    let check = |csv: &str| sim.check_data(&cone_data(csv));
    let why = check("depth_m,cone_index_kpa\n0.05,500\n0,300\n").expect("refused");
    assert!(why.starts_with("line 3: `depth_m`: 0 m"), "{why}");
    assert!(check("depth_m,cone_index_kpa\n0.011,300\n").is_some());
    assert_eq!(
        check("depth_m,cone_index_kpa\n0.012,300\n0.0625,400\n0.3,700\n"),
        None
    );
    let why = check("depth_from_m,depth_to_m,cone_index_kpa\n0.03,0.045,500\n").expect("refused");
    assert!(
        why.contains("line 2") && why.contains("0.03-0.045 m"),
        "{why}"
    );
    assert_eq!(
        check("depth_from_m,depth_to_m,cone_index_kpa\n0.03,0.05,500\n0,0.025,300\n"),
        None
    );
}

/// Bug: a cone row deeper than the base's push and between two readings (0.07 m against a
/// push of 0.05 m: readings at 0.025 and 0.05 m) had the cone pushed to the row's depth only,
/// so its nearest reading, 0.075 m, was never taken and the run failed for want of one. The
/// cone now goes down to a depth's nearest reading where that lies deeper. A small cone bed,
/// one run.
#[test]
fn a_cone_row_between_readings_below_the_base_push_is_read() {
    use soilbin::study::dem_simulator::{ToolKind, apply_condition};
    use soilbin::study::measured::{Condition, Depth, Observable};
    use soilbin::study::residual_loop::{RunRequest, Simulator};
    let at = |d: f64| Condition {
        depth: Depth::At { depth_m: d },
        speed_m_s: None,
        offset_deg: None,
    };
    let mut base = study_cone();
    base["soil"]["packing"]["radius_m"] = json!({"min": 0.008, "max": 0.012});
    base["soil"]["packing"]["depth_m"] = json!(0.15);
    base["container"]["hi_m"] = json!([0.12, 0.12, 0.3]);
    let cone = &mut base["tools"][0]["preset"]["cone"];
    cone["depth_m"] = json!(0.05);
    cone["push_speed_m_s"] = json!(0.1);
    cone["shaft_length_m"] = json!(0.1);
    let push = |c: &Condition| {
        let mut doc = base.clone();
        apply_condition(&mut doc, ToolKind::Cone, c).expect("applies");
        doc["tools"][0]["preset"]["cone"]["depth_m"]
            .as_f64()
            .unwrap()
    };
    assert_eq!(push(&at(0.04)), 0.05, "shallower rows keep the base's push");
    assert!((push(&at(0.07)) - 0.075).abs() < 1e-12);
    assert!((push(&at(0.075)) - 0.075).abs() < 1e-12);
    let band = Condition {
        depth: Depth::Band {
            from_m: 0.05,
            to_m: 0.06,
        },
        ..at(0.0)
    };
    assert!(
        (push(&band) - 0.06).abs() < 1e-12,
        "a band reads inside itself"
    );
    assert!(
        (push(&at(0.06)) - 0.06).abs() < 1e-12,
        "0.06 m reads at 0.05 m"
    );
    let mut sim = loop_simulator("cone-deep-row", base.clone());
    let out = sim.simulate(&[RunRequest {
        row: 0,
        condition: at(0.07),
        observables: vec![Observable::ConeIndex],
        effect: None,
        seed: 1,
        numerics: None,
    }]);
    let kpa = out[0]
        .as_ref()
        .expect("the run reads the cone at 0.075 m")
        .get(Observable::ConeIndex)
        .expect("a cone index");
    assert!(kpa.is_finite() && kpa >= 0.0, "{kpa}");
}
