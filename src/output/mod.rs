//! What a run writes: `result.json` and `timeseries.csv` (names fixed in the contracts), and
//! VTK frames for ParaView.

pub mod disturbance;
pub mod svg;
pub mod sweep_plots;
pub mod vtk;

use crate::runner::{MeanWindow, PassStats, RunOutput, Status, sanity::sanity};
use crate::scenario::Scenario;
use serde_json::{Map, Value, json};
use std::path::Path;

/// Version of the result format.
pub const RESULT_SCHEMA_VERSION: u32 = 1;

/// Provenance of a run.
#[derive(Clone, Debug)]
pub struct Provenance {
    /// Threads used.
    pub threads: usize,
    /// The scenario as resolved (reruns bit for bit).
    pub scenario: Scenario,
    /// The bed's name: a generated bed's cache key, else a hash of the starting balls.
    pub bed_hash: Option<String>,
    /// Whether a generated bed came from the cache.
    pub bed_from_cache: Option<bool>,
}

fn v(x: glam::DVec3) -> Value {
    json!([x.x, x.y, x.z])
}

/// A pass statistic as `result.json` writes it, mean and std scaled by `f` (1 for the force
/// itself; a speed or a spacing for power and draft per metre).
fn pass_json(s: &PassStats, f: f64) -> Value {
    json!({"mean": s.mean * f, "std": s.std * f, "passes": s.passes, "over": s.over.as_str()})
}

/// The result document.
pub fn result_json(out: &RunOutput, prov: &Provenance) -> Value {
    let w = &out.world;
    let (status, reason) = match &out.status {
        Status::Done => ("done", Value::Null),
        Status::Unstable(r) => ("unstable", json!(r)),
        Status::Cancelled => ("cancelled", json!("cancelled by the user")),
    };
    let mut tools = Map::new();
    let means = out.series.part_means();
    for (k, name) in out.series.part_names.iter().enumerate() {
        let (t, p) = out.series.part_index[k];
        tools.insert(
            name.clone(),
            json!({
                "tool": w.tools[t].name,
                "force_mean_n": v(means[k].0),
                "torque_mean_nm": v(means[k].1),
                "contacts_last_step": w.part_loads[t][p].contacts,
            }),
        );
    }
    let mut summary = json!({
        "balls": w.balls.len(),
        "steps": out.run_steps,
        "dt_s": w.dt_info.dt,
        "simulated_time_s": w.time,
        "wall_time_s": out.wall_time_s,
        "bonds_installed": out.bonds_installed,
        "bonds_broken": w.breaks.len(),
        "bonds_broken_tension": w.breaks.iter().filter(|b| b.mode == crate::engine::BreakMode::Tension).count(),
        "bonds_broken_shear": w.breaks.iter().filter(|b| b.mode == crate::engine::BreakMode::Shear).count(),
        "kinetic_energy_j": w.balls.kinetic_energy(),
        "tools": tools,
    });
    let mut warnings = Vec::new();
    if let Some(k) = out.series.primary {
        for (idx, key) in ["draft_n", "vertical_n", "lateral_n"].iter().enumerate() {
            let s = out.series.pass_stats(idx);
            summary[*key] = pass_json(&s, 1.0);
            if idx == 0 && s.passes < 3 {
                let over = match s.over {
                    MeanWindow::WholePasses => "",
                    MeanWindow::AfterEntry => {
                        "; the means are over the travel after the first pass's start"
                    }
                    MeanWindow::WholeRun => {
                        "; the run ended before the first pass began: the means are over the \
                         whole run, lead-in included"
                    }
                };
                warnings.push(format!(
                    "only {} complete passes of {} m: the pass std is not reliable{over}",
                    s.passes, out.tools[k].pass_length_m
                ));
            }
        }
        summary["travelling_tool"] = json!(w.tools[k].name);
        summary["pass_length_m"] = json!(out.tools[k].pass_length_m);
        summary["speed_m_s"] = json!(out.tools[k].speed_m_s);
        summary["pass_start_s"] = json!(out.tools[k].pass_start_s);
        let meta = &out.tools[k];
        let d = out.series.pass_stats(0);
        summary["draft_power_kw"] = pass_json(&d, meta.speed_m_s / 1000.0);
        if let Some(sp) = meta.spacing_m {
            summary["draft_per_m_n_m"] = pass_json(&d, 1.0 / sp);
            summary["tine_spacing_m"] = json!(sp);
        }
        if out.series.has_shaft_torque() {
            let t = out.series.pass_stats(crate::runner::series::SHAFT_TORQUE);
            summary["torque_nm"] = pass_json(&t, 1.0);
        }
        let mut per = Map::new();
        for (p, name) in out.series.primary_part_names().iter().enumerate() {
            let mut e = Map::new();
            for (idx, key) in ["draft_n", "vertical_n", "lateral_n"].iter().enumerate() {
                let s = out.series.part_pass_stats(p, idx);
                e.insert(key.to_string(), pass_json(&s, 1.0));
            }
            per.insert(name.to_string(), Value::Object(e));
        }
        summary["per_part"] = Value::Object(per);
        if !meta.facts.is_null() {
            summary["placement"] = meta.facts.clone();
            let gamma = out
                .bed
                .as_ref()
                .map(|b| b.bulk_density_kg_m3)
                .unwrap_or(1500.0)
                * w.params.gravity.length();
            if let Some(b) = &out.bed
                && let Some(dist) =
                    disturbance::disturbance(w, k, &meta.facts, 1.0 - b.interior_porosity)
            {
                summary["disturbance"] = dist;
            }
            if let Some((an, extra)) = analytic_envelope(&meta.facts, gamma, mean_radius(w)) {
                summary["analytical"] = an;
                warnings.extend(extra);
            }
        }
    }
    if let Some((k, cone)) = out
        .tools
        .iter()
        .enumerate()
        .find_map(|(k, m)| m.cone.map(|c| (k, c)))
    {
        let (series, steps) = cone_index(out, k, &cone);
        summary["cone_index"] = json!(
            steps
                .iter()
                .map(|(d, kpa)| json!({"depth_m": d, "kpa": kpa}))
                .collect::<Vec<_>>()
        );
        summary["cone_index_series"] = json!(
            series
                .iter()
                .map(|(d, kpa)| json!([d, kpa]))
                .collect::<Vec<_>>()
        );
        summary["cone"] = json!({
            "base_area_m2": cone.base_area_m2,
            "base_diameter_m": cone.base_diameter_m,
            "push_speed_m_s": cone.speed_m_s,
            "depth_m": cone.depth_m,
            "cone_to_particle_diameter": cone.base_diameter_m / (2.0 * mean_radius(w)),
        });
        if cone.base_diameter_m < 2.0 * mean_radius(w) * 5.0 {
            warnings.push(format!(
                "the cone base ({:.1} mm) is only {:.2} mean particle diameters wide: the cone \
                 index is a particle-scale reading (want >= 5)",
                1e3 * cone.base_diameter_m,
                cone.base_diameter_m / (2.0 * mean_radius(w))
            ));
        }
    }
    if let Some(st) = &out.settle {
        summary["settle"] = json!({
            "time_s": st.time_s, "steps": st.steps,
            "ke_per_ball_j": st.ke_per_ball_j, "converged": st.converged,
        });
        if !st.converged {
            warnings.push("settling stopped at settle.max_s before its criterion held".into());
        }
    }
    let stl: Vec<Value> = out
        .tools
        .iter()
        .filter(|m| m.facts["kind"] == "stl")
        .flat_map(|m| m.facts["meshes"].as_array().cloned().unwrap_or_default())
        .collect();
    if !stl.is_empty() {
        summary["stl_meshes"] = json!(stl);
    }
    if let Some(b) = &out.bed {
        summary["bed"] = serde_json::to_value(b).unwrap_or(Value::Null);
        for wmsg in &b.warnings {
            warnings.push(format!("bed: {wmsg}"));
        }
    }
    let mut san = sanity(w, out.series.primary.is_some());
    san["overlap_over_radius_max_start"] = json!(out.start_overlap_max);
    if out.start_overlap_max > START_OVERLAP_WARN {
        warnings.push(format!(
            "balls overlapped by up to {:.0}% of a radius at the first step: balls placed \
             inside each other are pushed apart violently (place them apart, or settle them \
             first)",
            100.0 * out.start_overlap_max
        ));
    }
    if let Some(b) = &out.bed {
        let g = w.params.gravity.length();
        san["bed_unit_weight_n_m3"] = json!(b.bulk_density_kg_m3 * g);
        if let Some(f) = prov.scenario.soil.field_bulk_density_kg_m3 {
            let ratio = b.bulk_density_kg_m3 / f;
            san["bed_over_field_unit_weight"] = json!(ratio);
            if !(0.8..=1.25).contains(&ratio) {
                warnings.push(format!(
                    "the bed's unit weight ({:.0} N/m^3) is {ratio:.2} times the field's ({:.0} \
                     N/m^3): overburden-driven forces scale with it",
                    b.bulk_density_kg_m3 * g,
                    f * g
                ));
            }
        }
    }
    if let Some(arr) = san["warnings"].as_array_mut() {
        for wmsg in warnings {
            arr.push(json!(wmsg));
        }
    }
    let mut doc = json!({
        "schema_version": RESULT_SCHEMA_VERSION,
        "status": status,
        "reason": reason,
        "summary": summary,
        "sanity": san,
        "provenance": {
            "version": env!("CARGO_PKG_VERSION"),
            "commit": option_env!("SOILBIN_COMMIT").unwrap_or("unknown"),
            "physics_version": crate::engine::PHYSICS_VERSION,
            "seed": prov.scenario.seed,
            "threads": prov.threads,
            "state_hash": format!("{:016x}", w.state_hash()),
            "scenario": prov.scenario,
        },
    });
    if let Some(h) = &prov.bed_hash {
        doc["provenance"]["bed_hash"] = json!(h);
    }
    if let Some(cached) = prov.bed_from_cache {
        doc["provenance"]["bed_from_cache"] = json!(cached);
    }
    // A cone's readings also at the top level, where the result contract names them (the
    // summary keeps its copies for readers that look there).
    for key in ["cone_index", "cone_index_series"] {
        if let Some(v) = doc["summary"].get(key).cloned() {
            doc[key] = v;
        }
    }
    doc
}

/// The analytical draft beside the DEM result (Reece's wedge with the Godwin-Spoor width and
/// the speed term), for the study's soil and for the same soil without cohesion, with the
/// bed's own unit weight; and warnings on the bin's width against the failure zone and on
/// the tool's size against the particles'.
fn analytic_envelope(facts: &Value, gamma_n_m3: f64, mean_r: f64) -> Option<(Value, Vec<String>)> {
    use crate::analytics::godwin_spoor::{NarrowTineInput, narrow_tine};
    use crate::analytics::reece::ReeceInput;
    let kind = facts["kind"].as_str()?;
    let (width, rake) = match kind {
        "blade" => (facts["width_m"].as_f64()?, facts["rake_deg"].as_f64()?),
        "rolling_tine" => (facts["blade_width_m"].as_f64()?, 90.0),
        _ => return None,
    };
    let depth = facts["depth_m"].as_f64()?;
    let speed = facts["speed_m_s"].as_f64()?;
    let mut out = serde_json::Map::new();
    let mut warnings = Vec::new();
    let mut rupture = f64::NAN;
    for (label, c) in [
        ("study_soil_c2000_phi28", 2000.0),
        ("cohesionless_phi28", 0.0),
    ] {
        let input = NarrowTineInput {
            wedge: ReeceInput {
                rake_deg: rake,
                phi_deg: 28.0,
                delta_deg: 0.42f64.atan().to_degrees(),
                gamma_n_m3,
                cohesion_pa: c,
                adhesion_pa: 0.0,
                surcharge_pa: 0.0,
                depth_m: depth,
                width_m: width,
                speed_m_s: speed,
            },
            ..NarrowTineInput::default()
        };
        if let Ok(r) = narrow_tine(&input) {
            rupture = r.rupture_distance_m;
            out.insert(
                label.into(),
                json!({
                    "draft_n": r.draft_n,
                    "vertical_n": -r.vertical_n,
                    "speed_term_n": r.speed_term_n,
                    "effective_width_m": r.effective_width_m,
                    "critical_depth_m": r.critical_depth_m,
                    "rupture_distance_m": r.rupture_distance_m,
                }),
            );
        }
    }
    out.insert(
        "note".into(),
        json!(format!(
            "Reece wedge with the Godwin-Spoor effective width and the speed term (physics.md), \
             width {width} m, rake {rake} deg, depth {depth} m, {speed} m/s, tan(delta) 0.42, \
             the bed's unit weight {gamma_n_m3:.0} N/m^3; vertical positive up; for a rolling \
             tine an envelope of one blade held upright, not a prediction"
        )),
    );
    // The failure zone against the bin: half the tool width plus the rupture distance.
    if let (Some(y), Some(lo), Some(hi)) = (
        facts["lateral_position_m"].as_f64(),
        facts["bin_lo_m"][1].as_f64(),
        facts["bin_hi_m"][1].as_f64(),
    ) {
        let half_bin = (y - lo).min(hi - y);
        let zone = 0.5 * width + rupture;
        out.insert("failure_zone_half_width_m".into(), json!(zone));
        out.insert("bin_half_width_m".into(), json!(half_bin));
        if zone.is_finite() && zone > half_bin {
            warnings.push(format!(
                "the analytical failure zone reaches {zone:.3} m to the side of the tool, beyond \
                 the bin's half-width {half_bin:.3} m: the side walls confine the soil (widen the \
                 bin or use periodic sides)"
            ));
        }
    }
    let ratio = width / (2.0 * mean_r);
    out.insert("tool_width_over_particle_diameter".into(), json!(ratio));
    if ratio < 3.0 {
        warnings.push(format!(
            "the tool is {ratio:.1} mean particle diameters wide: the forces are particle-scale \
             (want >= 3)"
        ));
    }
    Some((Value::Object(out), warnings))
}

fn mean_radius(w: &crate::engine::World) -> f64 {
    let r = &w.balls.radius;
    if r.is_empty() {
        return f64::NAN;
    }
    r.iter().sum::<f64>() / r.len() as f64
}

/// Points (x, y) of a curve.
pub type CurvePoints = Vec<(f64, f64)>;

/// Half-width of the depth window of each cone-index reading [m].
pub const CONE_WINDOW_M: f64 = 0.0125;

/// Depth of the first cone-index reading, and the step between readings [m] (ASABE S313
/// style readings every 25 mm).
pub const CONE_READING_STEP_M: f64 = 0.025;

/// Cone index against the depth of the cone base: the full series `(depth_m, kPa)` from the
/// recorded rows, and the readings at 25 mm steps (means over +-12.5 mm).
pub fn cone_index(
    out: &RunOutput,
    tool: usize,
    cone: &crate::scenario::presets::ConeMeta,
) -> (CurvePoints, CurvePoints) {
    let cols: Vec<usize> = (0..out.series.part_index.len())
        .filter(|&i| out.series.part_index[i].0 == tool)
        .collect();
    let mut series = Vec::new();
    let mut prev_t = 0.0;
    for r in &out.series.rows {
        let tm = 0.5 * (prev_t + r.t_s);
        prev_t = r.t_s;
        let fz: f64 = cols.iter().map(|&c| r.parts[c].0.z).sum();
        let base_z = cone.apex_z0 - cone.speed_m_s * tm + cone.cone_height_m;
        let depth = cone.surface_z - base_z;
        series.push((depth, fz / cone.base_area_m2 / 1e3));
    }
    let mut steps = Vec::new();
    for d in cone_reading_depths(cone.depth_m) {
        let v: Vec<f64> = series
            .iter()
            .filter(|(z, _)| (z - d).abs() <= CONE_WINDOW_M)
            .map(|p| p.1)
            .collect();
        if !v.is_empty() {
            steps.push((d, v.iter().sum::<f64>() / v.len() as f64));
        }
    }
    (series, steps)
}

/// The depths of the cone-index readings of a push whose cone base goes down to `push_m`
/// [m]: every [`CONE_READING_STEP_M`] from that depth on, down to `push_m`.
pub fn cone_reading_depths(push_m: f64) -> Vec<f64> {
    let mut depths = Vec::new();
    let mut d = CONE_READING_STEP_M;
    while d <= push_m + 1e-9 {
        depths.push(d);
        d += CONE_READING_STEP_M;
    }
    depths
}

/// Write (or rewrite) `result.json` into `dir`.
pub fn write_result(dir: &Path, doc: &Value) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join("result.json"),
        serde_json::to_string_pretty(doc)? + "\n",
    )
}

/// The overlap over radius at the first step above which a run warns [-].
const START_OVERLAP_WARN: f64 = 0.5;

/// Write `result.json`, `timeseries.csv`, `bond_breaks.csv` (when bonds were installed) and
/// `balls.csv` (with tracked balls) into `dir`.
pub fn write_outputs(dir: &Path, out: &RunOutput, prov: &Provenance) -> std::io::Result<Value> {
    std::fs::create_dir_all(dir)?;
    let doc = result_json(out, prov);
    write_result(dir, &doc)?;
    std::fs::write(dir.join("timeseries.csv"), out.series.to_csv())?;
    if out.bonds_installed > 0 {
        std::fs::write(dir.join("bond_breaks.csv"), bond_breaks_csv(&out.world))?;
    }
    if !out.track.is_empty() {
        std::fs::write(dir.join("balls.csv"), out.track.to_csv())?;
    }
    write_plots(&dir.join("plots"), out)?;
    Ok(doc)
}

/// The broken-bond events, one line each in the order they broke: step (the world's count,
/// settling included), time [s] (the run's clock, from 0 after settling), mode
/// (`tension` or `shear`), the bond's midpoint then [m], its largest tensile and shear
/// stresses then [Pa] and its index in the world's bond list. Only the header when none broke.
pub fn bond_breaks_csv(w: &crate::engine::World) -> String {
    let mut s = String::from("step,t_s,mode,x_m,y_m,z_m,sigma_max_pa,tau_max_pa,bond\n");
    for e in &w.breaks {
        s += &format!(
            "{},{:e},{},{:e},{:e},{:e},{:e},{:e},{}\n",
            e.step,
            e.time,
            e.mode.as_str(),
            e.position.x,
            e.position.y,
            e.position.z,
            e.sigma_max,
            e.tau_max,
            e.bond
        );
    }
    s
}

/// SVG plots of the time series: the travelling tool's forces, and the kinetic energy.
pub fn write_plots(dir: &Path, out: &RunOutput) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let rows = &out.series.rows;
    if let Some(k) = out.series.primary {
        let pick = |f: fn(&crate::runner::series::Row) -> f64| -> Vec<(f64, f64)> {
            rows.iter().map(|r| (r.t_s, f(r))).collect()
        };
        let plot = svg::line_plot(
            &format!("Forces on {}", out.world.tools[k].name),
            "time [s]",
            "force [N]",
            &[
                svg::Series {
                    label: "draft",
                    points: pick(|r| r.draft_n),
                },
                svg::Series {
                    label: "vertical",
                    points: pick(|r| r.vertical_n),
                },
                svg::Series {
                    label: "lateral",
                    points: pick(|r| r.lateral_n),
                },
            ],
        );
        std::fs::write(dir.join("forces.svg"), plot)?;
    }
    if let Some((k, cone)) = out
        .tools
        .iter()
        .enumerate()
        .find_map(|(k, m)| m.cone.map(|c| (k, c)))
    {
        let (series, steps) = cone_index(out, k, &cone);
        let plot = svg::line_plot(
            "Cone index against depth of the cone base",
            "depth of the cone base [m]",
            "cone index [kPa]",
            &[
                svg::Series {
                    label: "cone index",
                    points: series.into_iter().filter(|p| p.0 >= 0.0).collect(),
                },
                svg::Series {
                    label: "25 mm readings",
                    points: steps,
                },
            ],
        );
        std::fs::write(dir.join("cone_index.svg"), plot)?;
    }
    let ke: Vec<(f64, f64)> = rows.iter().map(|r| (r.t_s, r.ke_j)).collect();
    let plot = svg::line_plot(
        "Kinetic energy of the balls",
        "time [s]",
        "kinetic energy [J]",
        &[svg::Series {
            label: "translational + rotational",
            points: ke,
        }],
    );
    std::fs::write(dir.join("kinetic_energy.svg"), plot)
}
