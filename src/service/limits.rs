//! What the operator allows (`--max-*` flags) and the checks a submission passes before it is
//! queued: its ball count, its run length and the files it may read.

use super::error::ApiError;
use crate::scenario::{Field, Packing, Scenario, TimeStepSpec};
use axum::http::StatusCode;
use serde_json::Value;
use std::path::{Component, Path, PathBuf};

/// The operator's limits.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Queued jobs one owner may have (429 past it).
    pub max_queued_per_owner: usize,
    /// Balls in one run.
    pub max_balls: usize,
    /// Steps in one run, settling included.
    pub max_steps: u64,
    /// Bytes of results one owner may keep.
    pub max_disk_per_owner_bytes: u64,
    /// Days a finished job's record and results are kept (0: for ever; fractions allowed).
    pub retention_days: f64,
    /// Largest request body [bytes] (413 past it).
    pub max_body_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_queued_per_owner: 50,
            max_balls: 200_000,
            max_steps: 5_000_000,
            max_disk_per_owner_bytes: 2048 << 20,
            retention_days: 30.0,
            max_body_bytes: 4 << 20,
        }
    }
}

/// The ball count of a scenario, estimated before anything is built: the lattice a `box`
/// packing fills (or its `count`), a list's length, the `N atoms` line of a data file, and
/// for a generated bed the bin's floor area times its depth times the solid fraction over the
/// mean ball volume (`scenario::validate::estimated_ball_count`). `inputs` is the folder that
/// data files are read from.
pub fn estimate_balls(sc: &Scenario, inputs: &Path) -> Result<f64, ApiError> {
    match &sc.soil.packing {
        Packing::Box {
            lo_m,
            hi_m,
            radius_m,
            count,
        } => Ok(match count {
            Some(n) => *n as f64,
            None => {
                // In floating point: a hostile box of tiny balls must not overflow.
                let spacing = 2.0 * radius_m.max * 1.02;
                (0..3)
                    .map(|k| ((hi_m[k] - lo_m[k]) / spacing).floor().max(0.0))
                    .product()
            }
        }),
        Packing::LammpsData { path } => {
            let file = resolve_input(path, inputs, "scenario.soil.packing.path")?;
            data_file_atoms(&file).ok_or_else(|| {
                ApiError::invalid(
                    "scenario.soil.packing.path",
                    format!("`{path}` has no `N atoms` line in its header"),
                )
            })
        }
        _ => Ok(crate::scenario::validate::estimated_ball_count(sc)
            .map(|n| n as f64)
            .unwrap_or(f64::INFINITY)),
    }
}

/// The `N atoms` count in the header of a LAMMPS data file (first 64 lines).
fn data_file_atoms(path: &Path) -> Option<f64> {
    use std::io::{BufRead, BufReader};
    let f = std::fs::File::open(path).ok()?;
    for line in BufReader::new(f).lines().take(64) {
        let line = line.ok()?;
        let mut it = line.split('#').next().unwrap_or("").split_whitespace();
        if let (Some(n), Some("atoms")) = (it.next(), it.next()) {
            return n.parse::<u64>().ok().map(|n| n as f64);
        }
    }
    None
}

/// The run length of a scenario in steps, estimated before anything is built: `run.steps`,
/// or (`settle.max_s` + `run.duration_s`) over the time step. An automatic step is estimated
/// as `safety * sqrt(m_min / kn)` (the smallest ball alone against its own stiffness, an
/// upper bound on the step for a packed bed); None when that cannot be told beforehand (a
/// data file's radii). The worker enforces the limit on the steps actually taken as well.
pub fn estimate_steps(sc: &Scenario) -> Option<(f64, Option<f64>)> {
    let dt = match sc.run.time_step {
        TimeStepSpec::Fixed { dt_s } => Some(dt_s),
        TimeStepSpec::Auto { safety, .. } => {
            let r_min = match &sc.soil.packing {
                Packing::Box { radius_m, .. } => Some(radius_m.min),
                Packing::List { balls } => balls.iter().map(|b| b.radius_m).reduce(f64::min),
                _ => {
                    let v = serde_json::to_value(&sc.soil.packing).ok()?;
                    v.pointer("/radius_m/min").and_then(Value::as_f64)
                }
            }?;
            let kn = match &sc.soil.kn_n_m {
                Field::Value(v) => *v,
                Field::Field(f) => {
                    let (z0, z1) = sc
                        .container
                        .map(|c| (c.lo_m[2], c.hi_m[2]))
                        .unwrap_or((-10.0, 10.0));
                    (0..=16)
                        .map(|k| f.at(glam::DVec3::new(0.0, 0.0, z0 + (z1 - z0) * k as f64 / 16.0)))
                        .fold(0.0, f64::max)
                }
            };
            let m = sc.soil.density_kg_m3 * 4.0 / 3.0 * std::f64::consts::PI * r_min.powi(3);
            (kn > 0.0 && m > 0.0).then(|| safety * (m / kn).sqrt())
        }
    };
    match (sc.run.steps, sc.run.duration_s) {
        (Some(n), _) => {
            let settle = match (sc.settle, dt) {
                (Some(s), Some(dt)) => s.max_s / dt,
                _ => 0.0,
            };
            Some((n as f64 + settle, dt))
        }
        (None, Some(d)) => {
            let dt = dt?;
            let settle = sc.settle.map(|s| s.max_s).unwrap_or(0.0);
            Some(((d + settle) / dt, Some(dt)))
        }
        _ => None,
    }
}

/// Check a scenario against the operator's ball and step limits.
pub fn check_scenario_limits(
    sc: &Scenario,
    limits: &Limits,
    inputs: &Path,
) -> Result<(), ApiError> {
    let balls = estimate_balls(sc, inputs)?;
    if balls.is_nan() || balls > limits.max_balls as f64 {
        let shown = if balls.is_finite() && balls < 1e15 {
            format!("{balls:.0}")
        } else {
            format!("{balls:.3e}")
        };
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "the bed would hold about {shown} balls; this service runs at most {} (--max-balls): use larger balls or a smaller bin",
                limits.max_balls
            ),
        )
        .field("scenario.soil.packing")
        .allowed(format!("at most {} balls", limits.max_balls)));
    }
    if let Some((steps, dt)) = estimate_steps(sc)
        && (steps.is_nan() || steps > limits.max_steps as f64)
    {
        let field = if sc.run.steps.is_some() {
            "scenario.run.steps"
        } else {
            "scenario.run.duration_s"
        };
        let how = match dt {
            Some(dt) => format!(" (time step about {dt:.3e} s)"),
            None => String::new(),
        };
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            format!(
                "the run would take about {steps:.3e} steps, settling included{how}; this service runs at most {} steps (--max-steps)",
                limits.max_steps
            ),
        )
        .field(field)
        .allowed(format!("at most {} steps", limits.max_steps)));
    }
    Ok(())
}

/// Check every `path` field of a submitted scenario (data files, meshes): relative, without
/// `..`, naming a file inside the service's `inputs` folder (symbolic links included). A
/// submitted scenario may not read arbitrary files of the server.
/// `prefix` names where `doc` sits in the request (`scenario`, `base`, or "" for the body).
pub fn check_paths(doc: &Value, inputs: &Path, prefix: &str) -> Result<(), ApiError> {
    let mut found = Vec::new();
    collect_paths(doc, prefix, &mut found);
    for (field, p) in found {
        resolve_input(&p, inputs, &field)?;
    }
    Ok(())
}

fn collect_paths(v: &Value, at: &str, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let here = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                if (k == "path" || k.ends_with("_path")) && x.is_string() {
                    out.push((here, x.as_str().unwrap_or_default().to_string()));
                } else {
                    collect_paths(x, &here, out);
                }
            }
        }
        Value::Array(a) => {
            for (k, x) in a.iter().enumerate() {
                collect_paths(x, &format!("{at}[{k}]"), out);
            }
        }
        _ => {}
    }
}

/// Resolve a scenario's file path inside `inputs`, refusing anything that could leave it.
pub fn resolve_input(p: &str, inputs: &Path, field: &str) -> Result<PathBuf, ApiError> {
    let refuse = |why: &str| {
        ApiError::invalid(
            field,
            format!(
                "path `{p}` {why}: a submitted scenario reads files only from the service's inputs folder ({}), by a relative path without `..`",
                inputs.display()
            ),
        )
        .allowed("a relative path without `..` to a file in the inputs folder")
    };
    if p.is_empty() {
        return Err(refuse("is empty"));
    }
    if p.contains('\0') || p.contains('\\') {
        return Err(refuse("contains a NUL or a backslash"));
    }
    let path = Path::new(p);
    if path.is_absolute() || p.starts_with('/') || p.as_bytes().get(1) == Some(&b':') {
        return Err(refuse("is absolute"));
    }
    if path
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
    {
        return Err(refuse("contains `..`"));
    }
    let joined = inputs.join(path);
    let (Ok(real), Ok(root)) = (joined.canonicalize(), inputs.canonicalize()) else {
        return Err(refuse("names no file in the inputs folder"));
    };
    if !real.starts_with(&root) {
        return Err(refuse("leads out of the inputs folder (a symbolic link)"));
    }
    if !real.is_file() {
        return Err(refuse("is not a file"));
    }
    Ok(real)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn paths_stay_inside_inputs() {
        let d = std::env::temp_dir().join(format!("soilbin-limits-{}", std::process::id()));
        std::fs::create_dir_all(d.join("beds")).expect("dir");
        std::fs::write(d.join("beds/a.data"), "3 atoms\n").expect("file");
        assert!(resolve_input("beds/a.data", &d, "f").is_ok());
        assert!(resolve_input("./beds/a.data", &d, "f").is_ok());
        for bad in [
            "/etc/passwd",
            "../x",
            "beds/../../x",
            "",
            "beds\\a.data",
            "C:x",
            "missing",
        ] {
            let e = resolve_input(bad, &d, "f").expect_err(bad);
            assert_eq!(e.field.as_deref(), Some("f"));
        }
        let sc = json!({"soil": {"packing": {"kind": "lammps_data", "path": "/etc/passwd"}},
                        "tools": [{"parts": [{"shape": {"kind": "stl", "path": "../secret.stl"}}]}]});
        let e = check_paths(&sc, &d, "scenario").expect_err("absolute");
        assert_eq!(e.field.as_deref(), Some("scenario.soil.packing.path"));
        assert!(e.error.contains("absolute"));
        assert_eq!(data_file_atoms(&d.join("beds/a.data")), Some(3.0));
        let _ = std::fs::remove_dir_all(d);
    }
}
