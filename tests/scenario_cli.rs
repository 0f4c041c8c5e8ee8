//! The scenario format and the `soilbin run` command: validation messages, outputs, the
//! result schema, instability, property fields and reruns.

mod common_service;
mod result_schema;

use serde_json::{Value, json};
use soilbin::scenario::{self, Scenario};
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("soilbin-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small bed of balls on a floor with a blade moving through it (about 200 balls).
fn small_blade() -> Value {
    json!({
        "name": "small blade",
        "seed": 3,
        "soil": {
            "packing": {"kind": "box", "lo_m": [0.0, 0.0, 0.0], "hi_m": [0.15, 0.06, 0.06],
                        "radius_m": {"min": 0.005, "max": 0.006}},
            "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5
        },
        "contact": {"dashpot": {"kind": "critical", "beta_n": 0.3}},
        "container": {"lo_m": [0.0, 0.0, 0.0], "hi_m": [0.15, 0.06, 0.2],
                      "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.4}},
        "tools": [{
            "name": "blade",
            "parts": [{"name": "blade",
                       "shape": {"kind": "box", "center_m": [0.02, 0.03, 0.05], "size_m": [0.006, 0.04, 0.06]},
                       "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.4}}],
            "motion": {"velocity_m_s": [0.5, 0.0, 0.0], "pivot_m": [0.02, 0.03, 0.05]},
            "pass_length_m": 0.02
        }],
        "settle": {"max_s": 0.15, "local_damping": 0.7},
        "run": {"duration_s": 0.12, "record_every": 20}
    })
}

fn parse(v: Value) -> Result<Scenario, String> {
    serde_json::from_value(v).map_err(|e| e.to_string())
}

fn build_err(v: Value) -> String {
    let sc = parse(v).expect("parses");
    match scenario::build_world(&sc, Path::new(".")) {
        Ok(_) => panic!("expected a validation error"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn unknown_field_is_rejected_with_its_name() {
    let mut v = small_blade();
    v["soil"]["kn_typo"] = json!(1.0);
    let e = parse(v).unwrap_err();
    assert!(e.contains("kn_typo"), "{e}");
}

/// Bug: `soilbin run` on a file whose tool part lacked its `material` said only "missing field
/// `material` at line 4 column 107", not which of the scenario's parts it meant. The message
/// now gives the path of the object the field is missing from, and the line still.
#[test]
fn a_missing_nested_field_is_named_by_its_path() {
    let dir = tmp("missing-nested");
    let mut v = small_blade();
    v["tools"][0]["parts"][0]
        .as_object_mut()
        .unwrap()
        .remove("material");
    let (code, err) = run_cli_err(&v, &dir, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("`tools[0].parts[0]`"), "{err}");
    assert!(err.contains("missing field `material`"), "{err}");
    assert!(err.contains("line "), "{err}");
}

/// Bug: a tool out of contact read a draft of -0 in `timeseries.csv` and the progress line
/// (the draft was the negated dot product). Every row before the blade meets a ball must
/// read a draft of exactly +0.
#[test]
fn a_tool_out_of_contact_has_a_draft_of_zero_not_minus_zero() {
    let dir = tmp("minus-zero");
    let mut v = small_blade();
    // The blade starts 30 mm above the bin and never comes down.
    v["tools"][0]["parts"][0]["shape"]["center_m"] = json!([0.02, 0.03, 0.14]);
    v["tools"][0]["motion"]["pivot_m"] = json!([0.02, 0.03, 0.14]);
    v["run"] = json!({"duration_s": 0.01, "record_every": 5});
    let (code, _doc, csv) = run_cli(&v, &dir, 1);
    assert_eq!(code, 0);
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = head.iter().position(|h| *h == "draft_n").unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert!(rows.len() > 5, "{csv}");
    for r in rows {
        let d = r.split(',').nth(col).unwrap();
        assert!(!d.starts_with('-'), "draft {d} in row {r}");
        assert_eq!(d.parse::<f64>().unwrap(), 0.0, "row {r}");
    }
}

#[test]
fn out_of_range_value_names_field_and_range() {
    let mut v = small_blade();
    v["soil"]["packing"]["radius_m"]["min"] = json!(-0.001);
    let e = build_err(v);
    assert!(e.contains("soil.packing.radius_m.min"), "{e}");
    assert!(e.contains("(0, 10]"), "{e}");

    let mut v = small_blade();
    v["run"]["local_damping"] = json!(1.5);
    let e = build_err(v);
    assert!(
        e.contains("run.local_damping") && e.contains("[0, 1)"),
        "{e}"
    );

    let mut v = small_blade();
    v["tools"][0]["parts"][0]["material"]["mu"] = json!(-1);
    let e = build_err(v);
    assert!(e.contains("tools[0].parts[0].material.mu"), "{e}");

    let mut v = small_blade();
    v["run"]["time_step"] = json!({"kind": "fixed", "dt_s": 0.0});
    let e = build_err(v);
    assert!(e.contains("run.time_step.dt_s"), "{e}");
}

#[test]
fn non_finite_and_huge_numbers_are_rejected() {
    // JSON has no NaN or infinity; a number too large for f64 is a parse error.
    let text = serde_json::to_string(&small_blade())
        .unwrap()
        .replace("\"kn_n_m\":10000.0", "\"kn_n_m\":1e400");
    assert!(serde_json::from_str::<Scenario>(&text).is_err());
    let mut v = small_blade();
    v["soil"]["kn_n_m"] = json!(1e13);
    let e = build_err(v);
    assert!(e.contains("soil.kn_n_m"), "{e}");
}

#[test]
fn a_box_too_small_for_the_requested_count_is_reported() {
    let mut v = small_blade();
    v["soil"]["packing"]["count"] = json!(1_000_000);
    let e = build_err(v);
    assert!(
        e.contains("soil.packing.count") && e.contains("holds at most"),
        "{e}"
    );
}

fn run_cli(v: &Value, dir: &Path, threads: usize) -> (i32, Value, String) {
    let sc = dir.join("scenario.json");
    std::fs::write(&sc, serde_json::to_string_pretty(v).unwrap()).unwrap();
    let out = dir.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args([
            "run",
            sc.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .args(["--threads", &threads.to_string()])
        .output()
        .unwrap();
    let code = o.status.code().unwrap_or(-1);
    let doc = std::fs::read_to_string(out.join("result.json"))
        .map(|t| serde_json::from_str(&t).unwrap())
        .unwrap_or(Value::Null);
    let csv = std::fs::read_to_string(out.join("timeseries.csv")).unwrap_or_default();
    (code, doc, csv)
}

/// Every key the schema marks required, checked in a document.
fn check_required(schema: &Value, doc: &Value, path: &str) {
    if let Some(req) = schema.get("required").and_then(|r| r.as_array()) {
        for k in req {
            let k = k.as_str().unwrap();
            assert!(
                doc.get(k).is_some(),
                "result.json lacks `{path}{k}` required by the schema"
            );
        }
    }
    if let (Some(props), Some(obj)) = (
        schema.get("properties").and_then(|p| p.as_object()),
        doc.as_object(),
    ) {
        for (k, sub) in props {
            if let Some(d) = obj.get(k)
                && d.is_object()
            {
                check_required(sub, d, &format!("{path}{k}."));
            }
        }
    }
}

#[test]
fn run_writes_result_and_timeseries_as_the_schema_says() {
    let dir = tmp("run");
    let (code, doc, csv) = run_cli(&small_blade(), &dir, 2);
    assert_eq!(code, 0, "exit code");
    let schema: Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/api/result.schema.json"
        ))
        .unwrap(),
    )
    .unwrap();
    check_required(&schema, &doc, "");
    let errors = result_schema::result_schema_errors(&doc);
    assert!(errors.is_empty(), "{errors:?}");
    assert_eq!(doc["status"], "done");
    let d = &doc["summary"]["draft_n"];
    assert!(d["passes"].as_u64().unwrap() >= 3, "{d}");
    // The blade pushes soil: the draft is positive and of a plausible size for ~200 balls.
    let draft = d["mean"].as_f64().unwrap();
    assert!(draft > 0.0 && draft < 100.0, "draft {draft}");
    let header = csv.lines().next().unwrap();
    for col in [
        "t_s",
        "blade_fx_n",
        "blade_tz_nm",
        "floor_fz_n",
        "draft_n",
        "vertical_n",
        "lateral_n",
        "ke_j",
        "bonds_broken",
    ] {
        assert!(
            header.split(',').any(|c| c == col),
            "missing column {col} in {header}"
        );
    }
    assert!(csv.lines().count() > 10);
    // Plots people look at rather than read.
    let forces = std::fs::read_to_string(dir.join("out/plots/forces.svg")).unwrap();
    assert!(forces.starts_with("<svg") && forces.matches("<polyline").count() == 3);
    assert!(forces.contains(">draft<") && forces.contains(">vertical<"));
    assert!(dir.join("out/plots/kinetic_energy.svg").exists());
}

#[test]
fn same_scenario_same_result_on_one_and_two_threads_and_on_rerun() {
    let a = run_cli(&small_blade(), &tmp("t1"), 1).1;
    let b = run_cli(&small_blade(), &tmp("t2"), 2).1;
    assert_eq!(a["provenance"]["state_hash"], b["provenance"]["state_hash"]);
    assert_eq!(a["summary"]["draft_n"], b["summary"]["draft_n"]);
    // The resolved scenario in the provenance reruns bit for bit.
    let c = run_cli(&a["provenance"]["scenario"], &tmp("rerun"), 2).1;
    assert_eq!(a["provenance"]["state_hash"], c["provenance"]["state_hash"]);
}

#[test]
fn unstable_run_stops_with_status_and_reason() {
    let mut v = small_blade();
    // A step 50 times the stable one: the contacts explode.
    v["run"]["time_step"] = json!({"kind": "fixed", "dt_s": 0.02});
    v["settle"] = Value::Null;
    let (code, doc, _) = run_cli(&v, &tmp("unstable"), 1);
    assert_eq!(code, 3, "exit code of an unstable run");
    assert_eq!(doc["status"], "unstable");
    let r = doc["reason"].as_str().unwrap();
    assert!(r.contains("runaway") || r.contains("NaN"), "{r}");
}

#[test]
fn property_fields_set_ball_and_bond_properties_by_depth() {
    let balls: Vec<Value> = (0..6)
        .map(|k| json!({"pos_m": [0.0, 0.0, 0.01 + 0.0199 * k as f64], "radius_m": 0.01}))
        .collect();
    let v = json!({
        "soil": {
            "packing": {"kind": "list", "balls": balls},
            "kn_n_m": {"kind": "linear_depth", "at_surface": 1e4, "per_m": 1e5, "surface_z": 0.2},
            "ks_n_m": 1e4,
            "mu": {"kind": "linear_depth", "at_surface": 0.3, "per_m": 2.0, "surface_z": 0.2}
        },
        "bonds": {"kind": "parallel", "kn_pa_m": {"kind": "linear_depth", "at_surface": 1e6, "per_m": 1e7, "surface_z": 0.2},
                  "ks_pa_m": 1e6,
                  "tensile_pa": {"kind": "linear_depth", "at_surface": 1e4, "per_m": 5e5, "surface_z": 0.2},
                  "shear_pa": {"kind": "linear_depth", "at_surface": 2e4, "per_m": 1e5, "surface_z": 0.2},
                  "gap_tol_m": 0.001},
        "run": {"steps": 1}
    });
    let sc = parse(v).unwrap();
    let mut built = scenario::build_world(&sc, Path::new(".")).unwrap();
    for k in 0..6 {
        let z = built.world.balls.pos[k].z;
        let want = 1e4 + 1e5 * (0.2 - z);
        assert!(
            (built.world.balls.mat[k].kn - want).abs() <= 1e-9 * want,
            "ball {k}"
        );
        let want_mu = 0.3 + 2.0 * (0.2 - z);
        assert!(
            (built.world.balls.mat[k].mu - want_mu).abs() <= 1e-9 * want_mu,
            "ball {k}: friction {} where the field gives {want_mu}",
            built.world.balls.mat[k].mu
        );
    }
    scenario::build::install_bonds(&mut built.world, built.bonds.as_ref().unwrap());
    assert_eq!(
        built.world.bonds.len(),
        5,
        "a column of 6 touching balls has 5 bonds"
    );
    for b in &built.world.bonds {
        let zm =
            0.5 * (built.world.balls.pos[b.i as usize].z + built.world.balls.pos[b.j as usize].z);
        let want = 1e6 + 1e7 * (0.2 - zm);
        assert!((b.props.kn - want).abs() <= 1e-9 * want);
        // The strengths at the bond's midpoint too, growing with depth.
        let tensile = 1e4 + 5e5 * (0.2 - zm);
        let shear = 2e4 + 1e5 * (0.2 - zm);
        assert!(
            (b.props.tensile - tensile).abs() <= 1e-9 * tensile,
            "bond at z = {zm}: tensile {} Pa where the field gives {tensile}",
            b.props.tensile
        );
        assert!(
            (b.props.shear - shear).abs() <= 1e-9 * shear,
            "bond at z = {zm}: shear {} Pa where the field gives {shear}",
            b.props.shear
        );
    }
}

#[test]
fn examples_parse_and_validate() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "json") {
            let raw: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            if soilbin::study::sweep::is_sweep(&raw) {
                // A sweep: every point is a valid scenario.
                let spec: soilbin::study::sweep::SweepSpec = serde_json::from_value(raw).unwrap();
                let base = soilbin::study::sweep::base_document(&spec, Path::new(dir)).unwrap();
                let runs = soilbin::study::sweep::expand(&spec, &base)
                    .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert!(!runs.is_empty());
            } else if soilbin::study::soil_tests::spec::is_soil_test(&raw) {
                let _: soilbin::study::soil_tests::spec::SoilTestFile =
                    soilbin::scenario::error::parse_value(raw)
                        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            } else {
                let sc = soilbin::cli::load_scenario(&p).unwrap();
                scenario::validate::validate(&sc)
                    .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            }
            n += 1;
        }
    }
    assert!(n >= 2);
}

#[test]
fn generated_balls_never_start_inside_a_tool() {
    let mut v = small_blade();
    v["tools"][0]["parts"].as_array_mut().unwrap().push(
        json!({"name": "post", "shape": {"kind": "cylinder", "base_m": [0.1, 0.03, 0.0],
                     "axis": [0.0, 0.0, 1.0], "radius_m": 0.012, "length_m": 0.08},
                     "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.4}}),
    );
    let sc = parse(v).unwrap();
    let built = scenario::build_world(&sc, Path::new(".")).unwrap();
    let w = &built.world;
    let tool = &w.tools[1];
    assert!(w.balls.len() > 100);
    for k in 0..w.balls.len() {
        for p in &tool.parts {
            assert!(
                !p.shape.overlaps_ball(w.balls.pos[k], w.balls.radius[k]),
                "ball {k} starts in {}",
                p.name
            );
        }
    }
    // The blade box (6 mm x 40 mm x 60 mm) and the post took the place of some lattice balls.
    let sc_free = parse({
        let mut v = small_blade();
        v["tools"] = json!([]);
        v
    })
    .unwrap();
    let free = scenario::build_world(&sc_free, Path::new(".")).unwrap();
    assert!(free.world.balls.len() > w.balls.len());
}

#[test]
fn vtk_frames_and_pvd_series_for_paraview() {
    let mut v = small_blade();
    v["run"]["vtk_every"] = json!(100);
    let dir = tmp("vtk");
    let (code, doc, _) = run_cli(&v, &dir, 1);
    assert_eq!(code, 0);
    let steps = doc["summary"]["steps"].as_u64().unwrap();
    let balls = doc["summary"]["balls"].as_u64().unwrap() as usize;
    let vtk = dir.join("out").join("vtk");
    let pvd = std::fs::read_to_string(vtk.join("balls.pvd")).unwrap();
    let frames = pvd.matches("<DataSet").count() as u64;
    assert_eq!(
        frames,
        1 + steps / 100,
        "a frame at the start and every 100 steps"
    );
    assert!(vtk.join("tools.pvd").exists());
    assert!(!vtk.join("bonds.pvd").exists(), "no bonds in this scenario");
    let first = std::fs::read_to_string(vtk.join("balls_00000.vtp")).unwrap();
    assert!(first.contains(&format!("NumberOfPoints=\"{balls}\"")));
    // The radius array holds one value per ball.
    let at = first.find("Name=\"radius_m\"").unwrap();
    let body = &first[first[at..].find('>').unwrap() + at + 1..];
    let body = &body[..body.find("</DataArray>").unwrap()];
    assert_eq!(body.split_whitespace().count(), balls);
    assert_eq!(
        first.matches("<DataArray").count(),
        first.matches("</DataArray>").count()
    );
    let tools = std::fs::read_to_string(vtk.join("tools_00000.vtp")).unwrap();
    assert!(tools.contains("<Polys>"));
}

/// Pinned bug (the `box` packing's settling stage, as for generated beds): the balls settled
/// from their lattice with the run's rolling resistance on, and could stay stacked in the
/// lattice's columns. Settling now runs without it unless `settle.rolling_mu` asks, so the
/// settled state is the same with or without the run's rolling resistance.
#[test]
fn box_settling_ignores_the_runs_rolling_resistance_unless_asked() {
    let settle = |v: Value| {
        let sc = parse(v).expect("parses");
        let built = scenario::build_world(&sc, Path::new(".")).expect("builds");
        let out = soilbin::runner::run(built, &mut soilbin::runner::Quiet);
        let st = out.settle.expect("a settling stage");
        (st.steps, st.ke_per_ball_j.to_bits())
    };
    let mut v = small_blade();
    v["run"] = json!({"steps": 1});
    let plain = settle(v.clone());
    v["contact"]["rolling_mu"] = json!(0.1);
    assert_eq!(
        settle(v.clone()),
        plain,
        "the run's rolling resistance changed the settling"
    );
    v["settle"]["rolling_mu"] = json!(0.1);
    assert_ne!(settle(v.clone()), plain, "settle.rolling_mu had no effect");
    v["settle"]["rolling_mu"] = json!(-1.0);
    let e = build_err(v);
    assert!(e.contains("settle.rolling_mu"), "{e}");
}

/// One row of `balls.csv`: (t, ball, position, velocity, spin).
type BallRow = (f64, usize, [f64; 3], [f64; 3], [f64; 3]);

/// The rows of a run's `balls.csv`.
fn ball_rows(dir: &Path) -> Vec<BallRow> {
    let text = std::fs::read_to_string(dir.join("out").join("balls.csv")).expect("balls.csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,ball,x_m,y_m,z_m,vx_m_s,vy_m_s,vz_m_s,wx_rad_s,wy_rad_s,wz_rad_s"
    );
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            let f = |k: usize| v[k].parse::<f64>().unwrap();
            (
                f(0),
                v[1].parse().unwrap(),
                [f(2), f(3), f(4)],
                [f(5), f(6), f(7)],
                [f(8), f(9), f(10)],
            )
        })
        .collect()
}

/// One ball of radius 10 mm (2650 kg/m^3) with a velocity, run through `soilbin run`.
fn one_ball(z0: f64, vel: [f64; 3], gravity: [f64; 3]) -> Value {
    json!({
        "name": "one tracked ball",
        "gravity_m_s2": gravity,
        "soil": {"packing": {"kind": "list", "balls": [
                    {"pos_m": [0.0, 0.0, z0], "radius_m": 0.01, "vel_m_s": vel}]},
                 "kn_n_m": 1e5, "ks_n_m": 1e5, "mu": 0.5},
        "run": {"duration_s": 0.3, "record_every": 1, "track_balls": [0]}
    })
}

/// `run.track_balls` writes the ball's history; a free ball follows the closed form of a
/// throw under gravity, x = v0x t, z = z0 + v0z t - g t^2 / 2, within 1e-9 m (the
/// integrator is exact for a constant force up to rounding), from its first row at t = 0.
#[test]
fn a_tracked_ball_follows_the_closed_form_of_a_throw() {
    let dir = tmp("track-throw");
    let v = one_ball(1.0, [0.3, 0.0, 0.5], [0.0, 0.0, -9.81]);
    let (code, _, _) = run_cli(&v, &dir, 1);
    assert_eq!(code, 0);
    let rows = ball_rows(&dir);
    assert_eq!(rows[0].0, 0.0);
    assert!(rows.len() > 100, "{} rows", rows.len());
    for (t, b, x, vel, w) in rows {
        assert_eq!(b, 0);
        let z = 1.0 + 0.5 * t - 0.5 * 9.81 * t * t;
        assert!((x[0] - 0.3 * t).abs() < 1e-9, "x {} at t {t}", x[0]);
        assert!((x[2] - z).abs() < 1e-9, "z {} against {z} at t {t}", x[2]);
        assert!(
            (vel[2] - (0.5 - 9.81 * t)).abs() < 1e-9,
            "vz {} at t {t}",
            vel[2]
        );
        assert_eq!((x[1], vel[1], w), (0.0, 0.0, [0.0; 3]));
    }
}

/// A ball thrown at 1 m/s onto a plane (gravity off, the ball's and the plane's kn 1e5 N/m:
/// series K 5e4 N/m; m = 0.01110 kg), at a fixed step of 1/400 of the contact time, read from
/// `balls.csv`: without a dashpot the contact lasts pi sqrt(m / K) and the ball leaves at its
/// impact speed; with a critical ratio of 0.2 it leaves at e = 0.527 of it (`full`) and
/// 0.572 (`no_tension`), physics.md's closed forms; all within 0.5%.
#[test]
fn a_tracked_ball_rebounds_from_a_plane_as_the_closed_forms_say() {
    let m = 2650.0 * 4.0 / 3.0 * std::f64::consts::PI * 1e-6;
    let tc = std::f64::consts::PI * (m / 5e4_f64).sqrt();
    let cases = [
        ("none", json!({"kind": "none"}), 1.0, true),
        (
            "full",
            json!({"kind": "critical", "beta_n": 0.2, "beta_s": 0.0}),
            0.527,
            false,
        ),
        (
            "no_tension",
            json!({"kind": "critical", "beta_n": 0.2, "beta_s": 0.0}),
            0.572,
            false,
        ),
    ];
    for (mode, dashpot, e_want, check_time) in cases {
        let dir = tmp(&format!("track-rebound-{mode}"));
        let mut v = one_ball(0.02, [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]);
        v["contact"] = json!({"dashpot": dashpot,
                              "mode": if mode == "full" { "full" } else { "no_tension" }});
        v["tools"] = json!([{"name": "floor", "parts": [{"name": "floor",
            "shape": {"kind": "plane", "point_m": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]},
            "material": {"kn_n_m": 1e5, "ks_n_m": 1e5, "mu": 0.5}}]}]);
        v["run"]["duration_s"] = json!(0.02);
        v["run"]["time_step"] = json!({"kind": "fixed", "dt_s": tc / 400.0});
        let (code, _, _) = run_cli(&v, &dir, 1);
        assert_eq!(code, 0, "{mode}");
        let rows = ball_rows(&dir);
        let touching: Vec<usize> = (0..rows.len()).filter(|&k| rows[k].2[2] < 0.01).collect();
        let (first, last) = (touching[0], *touching.last().unwrap());
        assert_eq!(touching.len(), last - first + 1, "{mode}: one contact");
        let v_in = rows[first - 1].3[2];
        let v_out = rows[last + 1].3[2];
        assert!((v_in + 1.0).abs() < 1e-12, "{mode}: impact {v_in}");
        let e = -v_out / v_in;
        assert!(
            (e - e_want).abs() < 0.005 * e_want,
            "{mode}: restitution {e} against {e_want}"
        );
        if check_time {
            let t = rows[last + 1].0 - rows[first].0;
            assert!(
                (t - tc).abs() < 0.005 * tc,
                "{mode}: contact time {t} against {tc}"
            );
        }
    }
}

/// A tracked ball that the run does not have is refused with the field and the range.
#[test]
fn a_tracked_ball_out_of_range_names_the_field_and_the_range() {
    let dir = tmp("track-range");
    let mut v = one_ball(1.0, [0.0; 3], [0.0, 0.0, -9.81]);
    v["run"]["track_balls"] = json!([0, 3]);
    let (code, err) = run_cli_err(&v, &dir, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("run.track_balls[1]"), "{err}");
    assert!(err.contains("[0, 0]"), "{err}");
    v["run"]["track_balls"] = json!([0, 0]);
    let e = parse(v)
        .map(|s| scenario::build_world(&s, Path::new(".")).err())
        .unwrap()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("run.track_balls[1]") && e.contains("twice"),
        "{e}"
    );
}

/// Run `soilbin run` on `v` with extra arguments: (exit code, stderr).
fn run_cli_err(v: &Value, dir: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let sc = dir.join("scenario.json");
    std::fs::write(&sc, serde_json::to_string_pretty(v).unwrap()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args([
            "run",
            sc.to_str().unwrap(),
            "--quiet",
            "--no-cache",
            "--out",
        ])
        .arg(dir.join("out"))
        .args(extra)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// A 4 x 4 x 2 lattice of balls of radius 5 mm resting on a container's floor (a bed 20 mm
/// deep), for presets and containers without settling.
fn lattice_on_floor() -> Value {
    let mut balls = Vec::new();
    for i in 0..4 {
        for j in 0..4 {
            for k in 0..2 {
                balls.push(
                    json!({"pos_m": [0.01 + 0.0101 * i as f64, 0.01 + 0.0101 * j as f64,
                                             0.005 + 0.0101 * k as f64], "radius_m": 0.005}),
                );
            }
        }
    }
    json!({
        "name": "lattice on a floor",
        "soil": {"packing": {"kind": "list", "balls": balls},
                 "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
        "container": {"lo_m": [0.0, 0.0, 0.0], "hi_m": [0.05, 0.05, 0.1],
                      "material": {"kn_n_m": 1e6, "ks_n_m": 1e6, "mu": 0.5}},
        "run": {"duration_s": 0.002}
    })
}

/// Bugs found by hostile input, each refused now with exit 2 and the field it is about,
/// never a panic: a generated bed without a container panicked; a duration shorter than one
/// step ran nothing and said done, and one of more than 1e9 steps (tiny balls) ran for ever;
/// a preset deeper than the bed went through the floor; a listed ball outside the container
/// was shot in by a wall; a part named like a container wall overwrote its forces; an inline
/// mesh of zero-area triangles was accepted; a quoted number gave serde's "did not match any
/// variant"; a property field beyond a plain number's range was accepted; a periodic box too
/// short was blamed on `scenario`; `--threads 5000` started thousands of threads.
#[test]
fn hostile_inputs_are_refused_with_the_field_named() {
    let mut cases: Vec<(&str, Value, Vec<&str>, &str)> = Vec::new();
    let mut v = lattice_on_floor();
    v["soil"]["packing"] = json!({"kind": "bed", "radius_m": {"min": 0.015, "max": 0.02},
                                  "depth_m": 0.08});
    v.as_object_mut().unwrap().remove("container");
    cases.push(("bed without a container", v, vec![], "`container`"));
    let mut v = lattice_on_floor();
    v["run"]["duration_s"] = json!(1e-7);
    cases.push(("shorter than a step", v, vec![], "`run.duration_s`"));
    let mut v = lattice_on_floor();
    v["run"]["duration_s"] = json!(1e4);
    v["run"]["time_step"] = json!({"kind": "fixed", "dt_s": 1e-9});
    cases.push(("more than 1e9 steps", v, vec![], "`run.duration_s`"));
    let mut v = lattice_on_floor();
    v.as_object_mut().unwrap().remove("run");
    v["run"] = json!({});
    v["tools"] = json!([{"name": "b", "preset": {"kind": "blade", "depth_m": 0.05,
        "speed_m_s": 0.4, "blade": {"width_m": 0.02}, "travel_m": 0.01}}]);
    cases.push((
        "blade deeper than the bed",
        v,
        vec![],
        "`tools[0].preset.depth_m`",
    ));
    let mut v = lattice_on_floor();
    v["soil"]["packing"]["balls"][3]["pos_m"] = json!([-0.009, 0.02, 0.02]);
    cases.push((
        "ball outside the container",
        v,
        vec![],
        "`soil.packing.balls[3].pos_m[0]`",
    ));
    let mut v = lattice_on_floor();
    v["tools"] = json!([{"name": "t", "parts": [{"name": "floor",
        "shape": {"kind": "plane", "point_m": [0, 0, 0.08], "normal": [0, 0, -1]},
        "material": {"kn_n_m": 1e6, "ks_n_m": 1e6, "mu": 0.5}}]}]);
    cases.push((
        "part named like a wall",
        v,
        vec![],
        "`tools[0].parts[0].name`",
    ));
    let mut v = lattice_on_floor();
    v["tools"] = json!([{"name": "t", "parts": [{"name": "m",
        "shape": {"kind": "mesh", "vertices_m": [[0, 0, 0.08], [0, 0, 0.08], [0.01, 0, 0.08]],
                  "triangles": [[0, 1, 2]]},
        "material": {"kn_n_m": 1e6, "ks_n_m": 1e6, "mu": 0.5}}]}]);
    cases.push((
        "degenerate mesh",
        v,
        vec![],
        "`tools[0].parts[0].shape.triangles[0]`",
    ));
    let mut v = lattice_on_floor();
    v["soil"]["mu"] = json!("0.5");
    cases.push((
        "quoted number",
        v,
        vec![],
        "expected a number or a property field",
    ));
    let mut v = lattice_on_floor();
    v["soil"]["mu"] = json!({"kind": "linear_depth", "at_surface": 0.5, "per_m": 1e3,
                             "surface_z": 0.04});
    cases.push(("friction field above 10", v, vec![], "`soil.mu`"));
    let mut v = lattice_on_floor();
    v["periodic"] = json!({"x": true, "lo_m": [0, 0, 0], "hi_m": [0.03, 0.05, 0.1]});
    cases.push(("periodic box too short", v, vec![], "`periodic.hi_m[0]`"));
    cases.push((
        "too many threads",
        lattice_on_floor(),
        vec!["--threads", "5000"],
        "--threads",
    ));
    let mut v = lattice_on_floor();
    v["run"] = json!({"duration_s": 5e-5, "time_step": {"kind": "fixed", "dt_s": 1e-4}});
    cases.push(("exactly half a step", v, vec![], "`run.duration_s`"));
    let mut v = lattice_on_floor();
    v["run"] = json!({"steps": 1_000_000, "record_every": 1, "track_balls": (0..32).collect::<Vec<u32>>()});
    cases.push(("too large a ball history", v, vec![], "`run.track_balls`"));
    for (what, v, extra, want) in cases {
        let dir = tmp(&format!("hostile-{}", what.replace(' ', "-")));
        let (code, err) = run_cli_err(&v, &dir, &extra);
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert_eq!(code, Some(2), "{what}: {err}");
        assert!(err.contains(want), "{what}: wanted {want} in: {err}");
    }
    // The lattice itself runs.
    let dir = tmp("hostile-control");
    let (code, err) = run_cli_err(&lattice_on_floor(), &dir, &[]);
    assert_eq!(code, Some(0), "{err}");
}

/// Two presets of the same kind used to clash on their fixed part names (a second blade's
/// `blade` overwrote the first's forces, then was refused): the later one's parts now take
/// its tool's name as a prefix, and both are reported.
#[test]
fn two_presets_of_a_kind_are_reported_apart() {
    let dir = tmp("two-blades");
    let mut v = lattice_on_floor();
    v["run"] = json!({});
    let blade = |name: &str, y: f64| {
        json!({"name": name, "preset": {"kind": "blade", "depth_m": 0.008, "speed_m_s": 0.4,
            "lateral_position_m": y, "blade": {"width_m": 0.01}, "travel_m": 0.005}})
    };
    v["tools"] = json!([blade("b1", 0.015), blade("b2", 0.035)]);
    let (code, doc, _) = run_cli(&v, &dir, 1);
    assert_eq!(code, 0, "{doc}");
    let tools = doc["summary"]["tools"].as_object().unwrap();
    assert!(tools.contains_key("blade"), "{tools:?}");
    assert!(tools.contains_key("b2_blade"), "{tools:?}");
    assert_eq!(tools["b2_blade"]["tool"], "b2");
}

/// Bug: two listed balls placed on one spot flew apart at about 9 m/s and the run said done,
/// with an overlap figure of 0 (measured at the end). The overlap after the first step is now
/// in the sanity report, with a warning above half a radius.
#[test]
fn balls_placed_inside_each_other_are_warned_of() {
    let dir = tmp("start-overlap");
    let mut v = lattice_on_floor();
    v["soil"]["packing"]["balls"][1]["pos_m"] = v["soil"]["packing"]["balls"][0]["pos_m"].clone();
    let (code, doc, _) = run_cli(&v, &dir, 1);
    assert_eq!(code, 0);
    let s = &doc["sanity"];
    assert!(
        s["overlap_over_radius_max_start"].as_f64().unwrap() > 1.0,
        "{s}"
    );
    let w = s["warnings"].to_string();
    assert!(w.contains("at the first step"), "{w}");
    let dir = tmp("start-overlap-control");
    let (_, doc, _) = run_cli(&lattice_on_floor(), &dir, 1);
    assert!(
        doc["sanity"]["overlap_over_radius_max_start"]
            .as_f64()
            .unwrap()
            < 0.05
    );
    assert!(!doc["sanity"]["warnings"].to_string().contains("first step"));
}

/// Bug: a normal dashpot at or above critical in `full` mode (where, as physics.md says, the
/// balls never separate) ran without a word; the sanity report now warns of it, and of
/// nothing of the kind below critical or in `no_tension` mode.
#[test]
fn a_critical_dashpot_in_full_mode_is_warned_of() {
    let case = std::cell::Cell::new(0);
    let warned = |dashpot: Value, mode: &str| {
        case.set(case.get() + 1);
        let dir = tmp(&format!("full-mode-dashpot-{}", case.get()));
        let mut v = lattice_on_floor();
        v["contact"] = json!({"dashpot": dashpot, "mode": mode});
        let (code, doc, _) = run_cli(&v, &dir, 1);
        assert_eq!(code, 0, "{doc}");
        doc["sanity"]["warnings"]
            .to_string()
            .contains("a contact never separates")
    };
    let critical = |beta: f64| json!({"kind": "critical", "beta_n": beta});
    assert!(warned(critical(1.0), "full"));
    assert!(warned(critical(1.5), "full"));
    assert!(!warned(critical(0.9), "full"));
    assert!(!warned(critical(1.0), "no_tension"));
    // Absolute coefficients: two lattice balls (5 mm, 2650 kg/m^3: m_eff 6.94e-4 kg, K^n
    // 5e3 N/m) are critically damped at c_n = 3.73 N s/m. Only the normal one counts.
    let absolute = |cn: f64, cs: f64| json!({"kind": "absolute", "cn_n_s_m": cn, "cs_n_s_m": cs});
    assert!(warned(absolute(4.0, 0.0), "full"));
    assert!(!warned(absolute(3.0, 50.0), "full"));
}

/// Bugs found by a review of hostile input, each refused now with exit 2 and the field it is
/// about: a `box` packing reaching past the container put balls behind a wall (the run blew
/// up at its first step); a LAMMPS data file's infinite diameter was blamed on the skin, and
/// its atoms outside the container were shot in by a wall; a bond strength falling with
/// depth was checked where the balls started and silently clamped to 0 where they settled;
/// a box `count` in a huge box overflowed the lattice's capacity (a panic in a test build, a
/// wrong "holds at most 0 balls" in a release build).
#[test]
fn inputs_a_review_found_unchecked_are_refused_with_the_field_named() {
    let dir = tmp("review-inputs");
    let mut cases: Vec<(&str, Value, &str)> = Vec::new();
    let mut v = small_blade();
    v["soil"]["packing"]["lo_m"] = json!([0.05, 0.0, 0.0]);
    v["soil"]["packing"]["hi_m"] = json!([0.25, 0.06, 0.06]);
    cases.push(("box past the container", v, "`soil.packing.hi_m[0]`"));
    let data = |name: &str, atoms: &str| -> String {
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!(
                "test\n\n2 atoms\n1 atom types\n\n-0.1 0.2 xlo xhi\n-0.1 0.2 ylo yhi\n\
                 -0.1 0.2 zlo zhi\n\nAtoms\n\n{atoms}\n"
            ),
        )
        .unwrap();
        p.to_string_lossy().into_owned()
    };
    let mut v = small_blade();
    v["soil"]["packing"] = json!({"kind": "lammps_data", "path":
        data("inf.data", "1 1 inf 2500 0.05 0.03 0.02\n2 1 0.01 2500 0.08 0.03 0.02")});
    cases.push(("infinite diameter", v, "diameter must be in (0, 20] m"));
    let mut v = small_blade();
    v["soil"]["packing"] = json!({"kind": "lammps_data", "path":
        data("out.data", "1 1 0.01 2500 0.05 0.03 0.02\n2 1 0.01 2500 0.08 0.09 0.02")});
    cases.push((
        "atom outside the container",
        v,
        "must lie inside the container",
    ));
    // The box starts 30 mm above the floor: the strength (zero 50 mm below z = 0.07 m) is
    // positive where the balls start and negative where they can settle.
    let mut v = small_blade();
    v["soil"]["packing"]["lo_m"] = json!([0.0, 0.0, 0.03]);
    v["soil"]["packing"]["hi_m"] = json!([0.15, 0.06, 0.09]);
    v["bonds"] = json!({"kind": "parallel", "kn_pa_m": 1e6, "ks_pa_m": 1e6,
        "tensile_pa": {"kind": "linear_depth", "at_surface": 1e5, "per_m": -2e6,
                       "surface_z": 0.07},
        "shear_pa": 1e5});
    cases.push((
        "bond strength negative after settling",
        v,
        "`bonds.tensile_pa`",
    ));
    for (what, v, want) in cases {
        let d = tmp(&format!("review-{}", what.replace(' ', "-")));
        let (code, err) = run_cli_err(&v, &d, &[]);
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert_eq!(code, Some(2), "{what}: {err}");
        assert!(err.contains(want), "{what}: wanted {want} in: {err}");
    }
    // A small count in a huge box (no container): ten balls, no overflow.
    let mut v = small_blade();
    v["soil"]["packing"] = json!({"kind": "box", "lo_m": [-1e4, -1e4, -1e4],
        "hi_m": [1e4, 1e4, 1e4], "radius_m": {"min": 0.001, "max": 0.001}, "count": 10});
    let o = v.as_object_mut().unwrap();
    o.remove("container");
    o.remove("tools");
    o.remove("settle");
    let sc = parse(v).expect("parses");
    let built = scenario::build_world(&sc, Path::new(".")).expect("ten balls in a huge box");
    assert_eq!(built.world.balls.len(), 10);
}

/// Bug: flags outside their range were silently clamped: `serve --workers 0` ran one worker,
/// `--retention-days -1` kept results for ever, `--max-disk-per-owner-mb -5` refused every
/// submission, `calibrate --seeds 0` ran one seed (and a huge count ran out of memory). Each
/// is now refused by the command line (exit 2), naming the flag.
/// Run the binary with `args`, which it must refuse as a usage error (exit code 2); its
/// standard error.
fn refused(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    err
}

#[test]
fn command_line_values_out_of_range_are_refused_not_clamped() {
    let cases: [(&[&str], &str); 7] = [
        (&["serve", "--workers", "0"], "--workers"),
        (&["serve", "--retention-days=-1"], "--retention-days"),
        (
            &["serve", "--max-disk-per-owner-mb", "NaN"],
            "--max-disk-per-owner-mb",
        ),
        (
            &[
                "calibrate",
                "--measured",
                "m.csv",
                "--scenario",
                "s.json",
                "--out",
                "o",
                "--seeds",
                "0",
            ],
            "--seeds",
        ),
        (&["reproduce", "--seeds", "100000000000"], "--seeds"),
        (
            &[
                "loop",
                "--measured",
                "m.csv",
                "--scenario",
                "s.json",
                "--out",
                "o",
                "--calibrated-parameters",
                "21",
            ],
            "--calibrated-parameters",
        ),
        (
            &[
                "loop",
                "--measured",
                "m.csv",
                "--scenario",
                "s.json",
                "--out",
                "o",
                "--seeds",
                "17",
            ],
            "--seeds: 17; must be in 2..=16",
        ),
    ];
    for (args, flag) in cases {
        let err = refused(args);
        assert!(err.contains(flag), "{args:?}: wanted {flag} in: {err}");
    }
}

/// A cone run writes the cone index where the result contract names it, at the top level (a
/// list of {depth_m, kpa} at 25 mm steps of base depth, and the full series), the same as the
/// summary's copies, and the document passes the result schema. The study's cone scenario made
/// tiny (`tiny_cone`: about 160 balls, the cone pushed 50 mm).
#[test]
fn a_cone_run_writes_the_cone_index_at_the_top_level_as_the_contract_names_it() {
    let sc = common_service::tiny_cone();
    let dir = tmp("cone");
    let (code, doc, _) = run_cli(&sc, &dir, 2);
    assert_eq!(code, 0, "exit code");
    let errors = result_schema::result_schema_errors(&doc);
    assert!(errors.is_empty(), "{errors:?}");
    let steps = doc["cone_index"]
        .as_array()
        .expect("a top-level cone_index list");
    let depths: Vec<f64> = steps
        .iter()
        .map(|s| s["depth_m"].as_f64().unwrap())
        .collect();
    assert!(!depths.is_empty(), "{doc}");
    for (k, d) in depths.iter().enumerate() {
        assert!(
            (d - 0.025 * (k + 1) as f64).abs() < 1e-9,
            "readings at 25 mm steps: {depths:?}"
        );
        assert!(steps[k]["kpa"].as_f64().unwrap() >= 0.0);
    }
    assert_eq!(doc["cone_index"], doc["summary"]["cone_index"]);
    assert!(!doc["cone_index_series"].as_array().unwrap().is_empty());
    assert_eq!(
        doc["cone_index_series"],
        doc["summary"]["cone_index_series"]
    );
    // The series is the cone's vertical force over its base area, row by row of
    // `timeseries.csv` (to the CSV's ten digits); its depth advances by the push speed times
    // the time between the rows' midpoints (1e-9 m); each 25 mm reading is the mean of the
    // series within +-12.5 mm of its depth (1e-12 relative).
    let area = doc["summary"]["cone"]["base_area_m2"].as_f64().unwrap();
    let speed = doc["summary"]["cone"]["push_speed_m_s"].as_f64().unwrap();
    let series: Vec<(f64, f64)> = doc["cone_index_series"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect();
    let csv = std::fs::read_to_string(dir.join("out/timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let fz = head
        .iter()
        .position(|h| *h == "cone_fz_n")
        .expect("cone_fz_n");
    let rows: Vec<(f64, f64)> = lines
        .map(|l| {
            let c: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            (c[0], c[fz])
        })
        .collect();
    assert_eq!(rows.len(), series.len(), "one reading per row");
    for (&(t, f), &(_, kpa)) in rows.iter().zip(&series) {
        let want = f / area / 1e3;
        assert!(
            (kpa - want).abs() <= 1e-8 * want.abs() + 1e-9,
            "{kpa} kPa against {want} from the row at t = {t} s"
        );
    }
    let mids: Vec<f64> = rows
        .iter()
        .scan(0.0, |p, &(t, _)| {
            let m = 0.5 * (*p + t);
            *p = t;
            Some(m)
        })
        .collect();
    for k in 1..series.len() {
        let want = speed * (mids[k] - mids[k - 1]);
        let got = series[k].0 - series[k - 1].0;
        assert!(
            (got - want).abs() <= 1e-9,
            "depth step {got} against {want}"
        );
    }
    for s in steps {
        let d = s["depth_m"].as_f64().unwrap();
        let v: Vec<f64> = series
            .iter()
            .filter(|(z, _)| (z - d).abs() <= 0.0125)
            .map(|p| p.1)
            .collect();
        let want = v.iter().sum::<f64>() / v.len() as f64;
        let got = s["kpa"].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1e-300),
            "reading at {d} m: {got} against the window mean {want}"
        );
    }
}

/// A bed that is not generated (here a box lattice) has no cache key; its provenance names it
/// by a hash of its starting balls: the same scenario gives the same `bed_hash`, a lattice of
/// other radii another one.
#[test]
fn a_bed_that_is_not_generated_is_named_by_a_hash_of_its_balls() {
    let mut v = small_blade();
    v["settle"]["max_s"] = json!(0.01);
    v["run"]["duration_s"] = json!(0.005);
    let mut other = v.clone();
    other["soil"]["packing"]["radius_m"]["min"] = json!(0.0052);
    let hashes: Vec<String> = [&v, &v, &other]
        .iter()
        .enumerate()
        .map(|(k, sc)| {
            let (code, doc, _) = run_cli(sc, &tmp(&format!("bedhash{k}")), 1);
            assert_eq!(code, 0);
            let h = doc["provenance"]["bed_hash"].as_str().expect("a bed hash");
            assert!(
                h.len() == 16 && h.chars().all(|c| c.is_ascii_hexdigit()),
                "{h}"
            );
            h.to_string()
        })
        .collect();
    assert_eq!(hashes[0], hashes[1]);
    assert_ne!(hashes[0], hashes[2]);
}

/// Bug: the bed profile a preset tool is placed by took slices half the smallest ball
/// thick, so a packing of balls 5 mm and 1e-15 m in radius asked for about 4e13 slices and
/// the process (the service with it) aborted on the allocation. The profile now holds at
/// most `MAX_PROFILE_SLICES` slices and the scenario builds.
#[test]
fn a_listed_packing_with_a_tiny_ball_under_a_preset_tool_does_not_exhaust_memory() {
    let mut v = common_service::tiny_cone();
    v["soil"]["packing"] = json!({"kind": "list", "balls": [
        {"pos_m": [0.06, 0.06, 0.005], "radius_m": 0.005},
        {"pos_m": [0.03, 0.06, 0.005], "radius_m": 1e-15}]});
    let sc = parse(v).expect("parses");
    // Either outcome is an answer; an abort is not.
    let _ = scenario::build_world(&sc, Path::new("."));
    let prof = soilbin::runner::bed_metrics::solid_fraction_profile(
        &[glam::DVec3::new(0.0, 0.0, 1.0)],
        &[0.5],
        [-1.0, -1.0],
        [1.0, 1.0],
        0.0,
        1e-15,
    );
    assert_eq!(prof.len(), soilbin::runner::bed_metrics::MAX_PROFILE_SLICES);
    // The slices still add up to the ball's volume: 4/3 pi 0.5^3 over the 2 x 2 m bin.
    let h = prof[1][0] - prof[0][0];
    let vol: f64 = prof.iter().map(|p| p[1] * 4.0 * h).sum();
    let want = 4.0 / 3.0 * std::f64::consts::PI * 0.125;
    assert!((vol - want).abs() <= 1e-6 * want, "{vol} against {want}");
}

/// Bug: a pass length of 1e-300 m passed its check (it is > 0): the pass index of the
/// first step saturated, `k + 1` wrapped to 0 and the run panicked (1e-9 m instead grew
/// the per-pass sums by about 1e4 slots a step until memory ran out). A pass is at least
/// a millimetre, for a tool's own pass length and a blade preset's.
#[test]
fn a_pass_length_below_a_millimetre_is_refused_with_its_range() {
    let mut v = small_blade();
    v["tools"][0]["pass_length_m"] = json!(1e-300);
    let e = build_err(v);
    assert!(
        e.contains("tools[0].pass_length_m") || e.contains("pass_length_m"),
        "{e}"
    );
    assert!(e.contains("[0.001, 100] m"), "{e}");
}

/// Bug: a rolling tine's rolling radius of 1e-6 m passed (it is > 0), spinning the wheel at
/// 2e6 rad/s at 2 m/s, where a motion given by hand is held to 1e4 rad/s, with a pass of
/// 1.6e-6 m. The rolling radius is at least a centimetre.
#[test]
fn a_rolling_radius_below_a_centimetre_is_refused_with_its_range() {
    let mut v: Value =
        serde_json::from_str(include_str!("../examples/study-tine.json")).expect("example");
    v["tools"][0]["preset"]["geometry"] = json!({"rolling_radius_m": 1e-6});
    let sc = parse(v).expect("parses");
    let e = scenario::validate::validate(&sc)
        .expect_err("refused")
        .to_string();
    assert!(
        e.contains("rolling_radius_m") && e.contains("[0.01, 10] m"),
        "{e}"
    );
}

/// Bug: the study commands' list flags were checked only when their run came up: `reproduce
/// --depths 0.1,-1` failed after every cone run had finished, `loop-report --grid 1000,1000`
/// had no bound and `calibrate --kn 1e13` failed point by point. Each value is checked as
/// the flag is read, the message naming the flag and the range, before anything runs.
#[test]
fn the_study_commands_refuse_a_bad_list_value_before_any_run() {
    let cases: [(&[&str], &str); 5] = [
        (&["reproduce", "--depths", "0.1,-1"], "(0, 10] m"),
        (
            &["reproduce", "--cone-kn", "5000,nan"],
            "(0, 1000000000000] N/m",
        ),
        (&["loop-report", "--grid", "1000,1000"], "[1, 20]"),
        (&["loop-report", "--depths", "0"], "(0, 10] m"),
        (
            &[
                "calibrate",
                "--measured",
                "m.csv",
                "--scenario",
                "s.json",
                "--out",
                "o",
                "--kn-bar",
                "1e16",
            ],
            "(0, 1000000000000000] Pa/m",
        ),
    ];
    for (args, range) in cases {
        let err = refused(args);
        let flag = args.iter().rev().nth(1).unwrap();
        assert!(err.contains(flag) && err.contains(range), "{args:?}: {err}");
    }
}

/// Bug: `soilbin loop` made each row's scenario only when its run came up, so a row the
/// tool cannot take (an offset of 60 deg, where a tine allows 45) failed the loop hours in,
/// at the held-out baseline, with no report. Every row's run (and each adequacy knob's) is
/// checked before the first run; the error names the CSV line.
#[test]
fn the_loop_refuses_a_row_its_tool_cannot_take_before_any_run() {
    let d = tmp("loop-rows");
    let csv = "depth_m,offset_deg,draft_n\n0.05,0,120\n0.08,60,300\n0.10,0,210\n0.12,0,260\n";
    std::fs::write(d.join("m.csv"), csv).unwrap();
    let side = json!({"tool": "rolling tine", "soil": "loam", "source": "test",
        "units": {"depth_m": "m", "offset_deg": "deg", "draft_n": "N"}, "sd": {}});
    std::fs::write(d.join("m.json"), side.to_string()).unwrap();
    let base = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/tine-small.json");
    let t0 = std::time::Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["loop", "--measured"])
        .arg(d.join("m.csv"))
        .args(["--scenario", base, "--out"])
        .arg(d.join("out"))
        .args(["--cache-dir"])
        .arg(d.join("cache"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("m.csv line 3") && err.contains("offset_deg"),
        "{err}"
    );
    assert!(!d.join("cache").exists() || std::fs::read_dir(d.join("cache")).unwrap().count() == 0);
    assert!(t0.elapsed().as_secs() < 60, "refused before any run");
}

/// `soilbin loop` end to end on a small walled blade bin (about 600 balls, four depths, two
/// packing seeds, one effect tried, no adequacy knobs): exit 0, a verdict among the four, the
/// contract's keys in `report.json` (validated against `api/report.schema.json`), runs counted,
/// `report.md` and its plots written.
#[test]
fn soilbin_loop_runs_end_to_end_and_writes_the_contracts_report() {
    let dir = tmp("loop-cli");
    use common_service::{BLADE_CSV, blade_sidecar, tiny_blade_bin};
    std::fs::write(dir.join("base.json"), tiny_blade_bin(0.08).to_string()).unwrap();
    std::fs::write(dir.join("data.csv"), BLADE_CSV).unwrap();
    std::fs::write(dir.join("data.json"), blade_sidecar().to_string()).unwrap();
    let out = dir.join("loop");
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .arg("loop")
        .arg("--measured")
        .arg(dir.join("data.csv"))
        .arg("--scenario")
        .arg(dir.join("base.json"))
        .arg("--out")
        .arg(&out)
        .args([
            "--seeds",
            "2",
            "--trace-seeds",
            "1",
            "--effects",
            "tool_adhesion",
        ])
        .args(["--knobs", "none", "--threads", "2"])
        .arg("--cache-dir")
        .arg(dir.join("cache"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let verdicts = [
        "effect",
        "unexplained",
        "nothing_to_explain",
        "insufficient_data",
    ];
    assert!(
        verdicts.contains(&report["verdict"].as_str().unwrap_or("")),
        "{report}"
    );
    for key in [
        "verdict",
        "effect",
        "ranking",
        "confounded_with",
        "split",
        "error_before",
        "error_after",
        "runs",
        "wall_time_s",
    ] {
        assert!(report.get(key).is_some(), "report.json lacks `{key}`");
    }
    assert!(report["runs"].as_u64().unwrap() >= 8, "{}", report["runs"]);
    let schema: Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/api/report.schema.json"
        ))
        .unwrap(),
    )
    .unwrap();
    let v = jsonschema::validator_for(&schema).expect("the schema compiles");
    let errors: Vec<String> = v.iter_errors(&report).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{errors:?}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains(report["verdict"].as_str().unwrap()), "{md}");
    let svgs = std::fs::read_dir(out.join("plots"))
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "svg"))
                .count()
        })
        .unwrap_or(0);
    assert!(svgs >= 1, "no plots written");
}

/// The study's examples hold its Table 1 (and the text's worked values): ball friction 0.5,
/// kn = ks (ratio 1) at the calibrated 1e4 N/m (the text's 1e4-1.5e4), radii 10-20 mm;
/// parallel bonds with radius multiplier 0.5, tau_bar 2000 Pa, sigma_bar = c cot(phi) at
/// c = 2 kPa and phi = 28 deg (3761 Pa, within 1 Pa; Table 1 rounds it to 3700), kn_bar =
/// ks_bar = the calibrated 1e3; steel tool and walls at 1e9 N/m with friction 0.42.
#[test]
fn the_study_examples_hold_the_studys_table_1() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples");
    let sigma = 2000.0 / 28f64.to_radians().tan();
    for name in ["study-tine", "study-cone"] {
        let d: Value =
            serde_json::from_str(&std::fs::read_to_string(format!("{dir}/{name}.json")).unwrap())
                .unwrap();
        let num = |p: &str| {
            d.pointer(p)
                .and_then(Value::as_f64)
                .unwrap_or_else(|| panic!("{name}: no {p}"))
        };
        assert_eq!(num("/soil/mu"), 0.5, "{name}");
        assert_eq!(num("/soil/kn_n_m"), 1e4, "{name}");
        assert_eq!(num("/soil/ks_n_m"), num("/soil/kn_n_m"), "{name}");
        assert_eq!(num("/soil/packing/radius_m/min"), 0.01, "{name}");
        assert_eq!(num("/soil/packing/radius_m/max"), 0.02, "{name}");
        assert_eq!(d["bonds"]["kind"], "parallel", "{name}");
        assert_eq!(num("/bonds/radius_mult"), 0.5, "{name}");
        assert_eq!(num("/bonds/shear_pa"), 2000.0, "{name}");
        assert!(
            (num("/bonds/tensile_pa") - sigma).abs() <= 1.0,
            "{name}: {sigma}"
        );
        assert_eq!(num("/bonds/kn_pa_m"), 1e3, "{name}");
        assert_eq!(num("/bonds/ks_pa_m"), num("/bonds/kn_pa_m"), "{name}");
        for m in ["/container/material", "/tools/0/preset/material"] {
            assert_eq!(num(&format!("{m}/kn_n_m")), 1e9, "{name}{m}");
            assert_eq!(num(&format!("{m}/ks_n_m")), 1e9, "{name}{m}");
            assert_eq!(num(&format!("{m}/mu")), 0.42, "{name}{m}");
        }
    }
}

/// `run.active_zone`: its distance is range-checked with the field named (at most 100 m, and
/// at least the largest radius plus two Verlet skins of the world as built), a tool
/// travelling along -x and periodic x sides are refused, and a run with it reports the zone and
/// the balls it still held at the end in the sanity report: the blade travels 60 mm of the
/// 150 mm box, so the far end is never reached.
#[test]
fn an_active_zone_is_range_checked_and_reported() {
    for (ahead, want) in [
        (json!(0.0), "must be in (0, 100] m"),
        (json!(1000.0), "must be in (0, 100] m"),
        (json!(1e-4), "plus two skins"),
    ] {
        let mut v = small_blade();
        v["run"]["active_zone"] = json!({ "ahead_m": ahead });
        let e = build_err(v);
        assert!(e.contains("run.active_zone.ahead_m"), "{e}");
        assert!(e.contains(want), "wanted {want} in: {e}");
    }
    let mut v = small_blade();
    v["run"]["active_zone"] = json!({"ahead_m": 0.02});
    v["tools"][0]["motion"]["velocity_m_s"] = json!([-0.5, 0.0, 0.0]);
    let e = build_err(v);
    assert!(e.contains("run.active_zone") && e.contains("-x"), "{e}");
    let mut v = small_blade();
    v["run"]["active_zone"] = json!({"ahead_m": 0.02});
    v["periodic"] = json!({"x": true, "lo_m": [0.0, 0.0, 0.0], "hi_m": [0.15, 0.06, 0.2]});
    let e = build_err(v);
    assert!(
        e.contains("run.active_zone") && e.contains("periodic.x"),
        "{e}"
    );
    let mut v = small_blade();
    v["run"]["active_zone"] = json!({"ahead_m": 0.02, "behind_m": 0.1});
    assert!(parse(v).unwrap_err().contains("behind_m"));
    let mut v = small_blade();
    v["run"]["active_zone"] = json!({"ahead_m": 0.02});
    let dir = tmp("active-zone");
    let (code, doc, _) = run_cli(&v, &dir, 2);
    assert_eq!(code, 0, "{doc}");
    let z = &doc["sanity"]["active_zone"];
    assert_eq!(z["ahead_m"], json!(0.02), "{doc}");
    let held = z["balls_held_at_end"].as_u64().unwrap();
    let balls = doc["summary"]["balls"].as_u64().unwrap();
    assert!(held > 0 && held < balls, "{held} of {balls} held");
    // Without the field the report says so.
    let (code, doc, _) = run_cli(&small_blade(), &tmp("no-active-zone"), 2);
    assert_eq!(code, 0);
    assert_eq!(doc["sanity"]["active_zone"], Value::Null);
}

/// Bug: the broken-bond events (mode, step, position) were kept in the world but never
/// written out, so a user saw only counts. `soilbin run` now writes `bond_breaks.csv`: one
/// line per event, as many as `summary.bonds_broken`, split by mode as the summary splits
/// them, in step order, each at a time within the run and a midpoint inside the container.
#[test]
fn broken_bond_events_are_written_with_mode_step_time_and_position() {
    let mut v = small_blade();
    v["bonds"] = json!({"kind": "parallel", "kn_pa_m": 1e7, "ks_pa_m": 1e7,
                        "tensile_pa": 500, "shear_pa": 500, "radius_mult": 0.5,
                        "gap_tol_m": 0.0005});
    let dir = tmp("breaks");
    let (code, doc, _) = run_cli(&v, &dir, 2);
    assert_eq!(code, 0, "exit code: {doc}");
    let s = &doc["summary"];
    let broken = s["bonds_broken"].as_u64().unwrap() as usize;
    assert!(broken > 10, "the blade should break bonds: {s}");
    let csv = std::fs::read_to_string(dir.join("out/bond_breaks.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "step,t_s,mode,x_m,y_m,z_m,sigma_max_pa,tau_max_pa,bond"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), broken, "one line per broken bond");
    let count = |m: &str| rows.iter().filter(|r| r[2] == m).count() as u64;
    assert_eq!(
        count("tension"),
        s["bonds_broken_tension"].as_u64().unwrap()
    );
    assert_eq!(count("shear"), s["bonds_broken_shear"].as_u64().unwrap());
    // The run's clock starts at 0 after settling and ends at run.duration_s (0.12 s) or one
    // step past it; the step count goes on from the settling's.
    let t_end = 0.12 + 1e-3;
    let mut last = 0u64;
    for r in &rows {
        assert_eq!(r.len(), 9, "{r:?}");
        let step: u64 = r[0].parse().unwrap();
        assert!(step >= last, "events in step order: {step} after {last}");
        last = step;
        let f = |k: usize| r[k].parse::<f64>().unwrap();
        assert!(f(1) > 0.0 && f(1) <= t_end, "time {r:?}");
        let (x, y, z) = (f(3), f(4), f(5));
        assert!(
            (0.0..=0.15).contains(&x) && (0.0..=0.06).contains(&y) && (0.0..=0.2).contains(&z),
            "midpoint outside the container: {r:?}"
        );
        // A bond breaks when a stress reaches its strength (500 Pa either way).
        assert!(
            f(6) >= 500.0 * (1.0 - 1e-9) || f(7) >= 500.0 * (1.0 - 1e-9),
            "{r:?}"
        );
    }
}

/// `soilbin run` without `--quiet` shows its progress on stderr: off a terminal a bar line
/// about every 10% of the whole run (settling and run, one count; 12.5% at most between two
/// lines), the percentage never going back, each line with its stage, time and forces, the
/// last at 100% of the run.
#[test]
fn run_shows_its_progress_on_stderr_with_stage_time_and_forces() {
    let dir = tmp("progress");
    let sc = dir.join("scenario.json");
    std::fs::write(&sc, serde_json::to_string_pretty(&small_blade()).unwrap()).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["run", sc.to_str().unwrap(), "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let err = String::from_utf8_lossy(&o.stderr);
    let bars: Vec<&str> = err.lines().filter(|l| l.starts_with('[')).collect();
    let pct = |l: &str| -> f64 {
        l.split(']')
            .nth(1)
            .unwrap()
            .trim()
            .split('%')
            .next()
            .unwrap()
            .trim()
            .parse()
            .unwrap()
    };
    let p: Vec<f64> = bars.iter().map(|l| pct(l)).collect();
    assert!(p.len() >= 9 && p[0] <= 12.5, "{bars:?}");
    assert!(
        p.windows(2).all(|w| w[1] >= w[0] && w[1] - w[0] <= 12.5),
        "{p:?}"
    );
    assert!(bars.iter().any(|l| l.contains("% settle ")), "{bars:?}");
    let last = bars.last().expect("bar lines");
    assert!(last.contains("100.0% run"), "{last}");
    for key in ["t=", "draft=", "vertical=", "broken=", "eta="] {
        assert!(last.contains(key), "{key} in {last}");
    }
}
