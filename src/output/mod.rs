//! What a run writes: `result.json` and `timeseries.csv` (names fixed in the contracts), and
//! VTK frames for ParaView.

pub mod svg;
pub mod sweep_plots;
pub mod vtk;

use crate::runner::{RunOutput, Status, sanity::sanity};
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
}

fn v(x: glam::DVec3) -> Value {
    json!([x.x, x.y, x.z])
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
            summary[*key] = json!({"mean": s.mean, "std": s.std, "passes": s.passes});
            if idx == 0 && s.passes < 3 {
                warnings.push(format!(
                    "only {} complete passes of {} m: the pass std is not reliable",
                    s.passes, out.tools[k].pass_length_m
                ));
            }
        }
        summary["travelling_tool"] = json!(w.tools[k].name);
        summary["pass_length_m"] = json!(out.tools[k].pass_length_m);
        summary["speed_m_s"] = json!(out.tools[k].speed_m_s);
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
    if let Some(b) = &out.bed {
        summary["bed"] = serde_json::to_value(b).unwrap_or(Value::Null);
        for wmsg in &b.warnings {
            warnings.push(format!("bed: {wmsg}"));
        }
    }
    let mut san = sanity(w, out.series.primary.is_some());
    if let Some(arr) = san["warnings"].as_array_mut() {
        for wmsg in warnings {
            arr.push(json!(wmsg));
        }
    }
    json!({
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
    })
}

/// Write (or rewrite) `result.json` into `dir`.
pub fn write_result(dir: &Path, doc: &Value) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    std::fs::write(
        dir.join("result.json"),
        serde_json::to_string_pretty(doc)? + "\n",
    )
}

/// Write `result.json` and `timeseries.csv` into `dir`.
pub fn write_outputs(dir: &Path, out: &RunOutput, prov: &Provenance) -> std::io::Result<Value> {
    std::fs::create_dir_all(dir)?;
    let doc = result_json(out, prov);
    write_result(dir, &doc)?;
    std::fs::write(dir.join("timeseries.csv"), out.series.to_csv())?;
    write_plots(&dir.join("plots"), out)?;
    Ok(doc)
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
