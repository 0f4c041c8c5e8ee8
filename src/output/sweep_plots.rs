//! Plots of a sweep: each force (and the cone index) against each varied numeric parameter,
//! with the between-seed std as error bars when the sweep has replicates.

use super::svg::{ErrorSeries, error_plot};
use serde_json::Value;
use std::path::Path;

fn file_name(param: &str) -> String {
    param
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect()
}

/// Write `<param>.svg` (forces against the parameter) for every varied numeric parameter
/// of the combined sweep result `doc`.
pub fn write_sweep_plots(dir: &Path, doc: &Value) -> std::io::Result<()> {
    let Some(points) = doc["points"].as_array() else {
        return Ok(());
    };
    let Some(first) = points.first().and_then(|p| p["params"].as_object()) else {
        return Ok(());
    };
    std::fs::create_dir_all(dir)?;
    for param in first.keys() {
        if !points.iter().all(|p| p["params"][param].is_number()) {
            continue;
        }
        let mut series = Vec::new();
        for (key, label) in [
            ("draft_n", "draft"),
            ("vertical_n", "vertical"),
            ("lateral_n", "lateral"),
        ] {
            let pts: Vec<(f64, f64, f64)> = points
                .iter()
                .filter_map(|p| {
                    let x = p["params"][param].as_f64()?;
                    let y = p["summary"][key]["mean"].as_f64()?;
                    let e = p["replicates"][key]["between_seed_std"]
                        .as_f64()
                        .unwrap_or(0.0);
                    Some((x, y, e))
                })
                .collect();
            if !pts.is_empty() {
                series.push(ErrorSeries { label, points: pts });
            }
        }
        if series.is_empty() {
            continue;
        }
        let svg = error_plot(
            &format!("Forces against {param}"),
            param,
            "force [N] (mean over passes; bars: between-seed std)",
            &series,
        );
        std::fs::write(dir.join(format!("forces_vs_{}.svg", file_name(param))), svg)?;
    }
    Ok(())
}
