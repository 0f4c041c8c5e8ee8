//! The soil tests as files `soilbin run` reads: `"kind": "direct_shear"` or
//! `"kind": "angle_of_repose"`, a soil in the units of a scenario, and the test's main
//! settings (the rest at the defaults of [`DirectShearConfig`] and [`AngleOfReposeConfig`]).
//! The run writes `result.json` (c and phi, or the angle, with the curves behind them) and
//! SVG plots.

use super::{
    AngleOfReposeConfig, AngleOfReposeResult, DirectShearConfig, DirectShearResult, MohrCoulombFit,
    SoilSpec, angle_of_repose, direct_shear, prepare_shear_sample,
};
use crate::engine::{BondProps, ContactLaw, Dashpot, DashpotMode};
use crate::output::svg::{Series, line_plot};
use crate::scenario::error::{in_range, in_range_open_low};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::Path;

/// Why a soil test file did not give a result.
#[derive(Clone, Debug, PartialEq)]
pub enum SoilTestRunError {
    /// The file asks for something out of range (the message names the field): nothing ran.
    Invalid(String),
    /// The test ran and could not finish (a sample that would not settle, a stage past its
    /// step limit): the message says why.
    Failed(String),
}

impl std::fmt::Display for SoilTestRunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SoilTestRunError::Invalid(m) | SoilTestRunError::Failed(m) => f.write_str(m),
        }
    }
}

/// A library message in the file's terms: its field names, and its fixed limits said to be
/// the test's own.
fn in_file_terms(msg: &str) -> String {
    let m = msg
        .replace("soil.radius_min_m", "soil.radius_m.min")
        .replace("soil.radius_max_m", "soil.radius_m.max")
        .replace("direct_shear.", "")
        .replace("angle_of_repose.", "");
    if m.contains("raise") && (m.contains("max_") || m.contains("ratio")) {
        format!(
            "{m} (step limits and shape ratios other than the file's fields are the test's \
             defaults: a smaller sample, a shorter displacement or a larger inertial number \
             shortens the run)"
        )
    } else {
        m
    }
}

/// Whether a scenario file's JSON is a soil test (by its `kind`).
pub fn is_soil_test(raw: &Value) -> bool {
    matches!(
        raw.get("kind").and_then(Value::as_str),
        Some("direct_shear" | "angle_of_repose")
    )
}

/// Radii drawn uniformly between two bounds [m].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(rename = "SoilTestRadiusRange")]
pub struct RadiusRange {
    /// Smallest radius [m].
    pub min: f64,
    /// Largest radius [m].
    pub max: f64,
}

/// Critical dashpot ratios of the contacts (given without `beta_s`, the shear ratio is 0,
/// as in a scenario's dashpot; the soil's default when `dashpot` is left out is 0.2 and 0.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DashpotRatios {
    /// Normal ratio beta_n [-] (0-1).
    pub beta_n: f64,
    /// Shear ratio beta_s [-] (0-1).
    #[serde(default)]
    pub beta_s: f64,
}

/// Parallel bonds installed once the sample has settled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SoilTestBonds {
    /// Normal stiffness per area kn_bar [Pa/m].
    pub kn_pa_m: f64,
    /// Shear stiffness per area ks_bar [Pa/m].
    pub ks_pa_m: f64,
    /// Tensile strength sigma_bar [Pa].
    pub tensile_pa: f64,
    /// Shear strength tau_bar [Pa].
    pub shear_pa: f64,
    /// Radius multiplier lambda [-] (0-1].
    #[serde(default = "one")]
    pub radius_mult: f64,
}

fn one() -> f64 {
    1.0
}

fn default_density() -> f64 {
    2650.0
}

fn default_dashpot() -> DashpotRatios {
    DashpotRatios {
        beta_n: 0.2,
        beta_s: 0.2,
    }
}

fn default_seed() -> u64 {
    1
}

/// The soil of a soil test.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SoilTestSoil {
    /// Ball radii [m].
    pub radius_m: RadiusRange,
    /// Particle density [kg/m^3] (default 2650).
    #[serde(default = "default_density")]
    pub density_kg_m3: f64,
    /// Ball normal stiffness kn [N/m].
    pub kn_n_m: f64,
    /// Ball shear stiffness ks [N/m] (default kn).
    #[serde(default)]
    pub ks_n_m: Option<f64>,
    /// Ball friction coefficient mu [-].
    pub mu: f64,
    /// Rolling-resistance coefficient mu_r [-] (default 0: none).
    #[serde(default)]
    pub rolling_mu: f64,
    /// Contact dashpots, no-tension mode (default beta_n = beta_s = 0.2).
    #[serde(default = "default_dashpot")]
    pub dashpot: DashpotRatios,
    /// Parallel bonds (default none: cohesionless).
    #[serde(default)]
    pub bonds: Option<SoilTestBonds>,
}

/// A soil test file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SoilTestFile {
    /// A direct shear box under several normal stresses: c and phi from a Mohr-Coulomb fit to
    /// the peak (and the residual) strengths.
    DirectShear {
        /// A name for the run.
        #[serde(default)]
        name: Option<String>,
        /// Packing seed (default 1).
        #[serde(default = "default_seed")]
        seed: u64,
        /// The soil.
        soil: SoilTestSoil,
        /// Normal stresses [Pa] (at least 2; default 1, 2 and 4 kPa).
        #[serde(default)]
        normal_stresses_pa: Option<Vec<f64>>,
        /// Box side in largest ball diameters (default 10).
        #[serde(default)]
        side_diameters: Option<f64>,
        /// Shear displacement over the box side at the end (default 0.15).
        #[serde(default)]
        max_displacement_ratio: Option<f64>,
        /// Inertial number of the shearing at the smallest stress (default 1e-3; quasi-static
        /// below about 1e-2).
        #[serde(default)]
        inertial_number: Option<f64>,
    },
    /// A heap left by lifting a cylinder of soil off a rough floor: its slope.
    AngleOfRepose {
        /// A name for the run.
        #[serde(default)]
        name: Option<String>,
        /// Packing seed (default 1).
        #[serde(default = "default_seed")]
        seed: u64,
        /// The soil.
        soil: SoilTestSoil,
        /// Column diameter in largest ball diameters (default 10).
        #[serde(default)]
        column_diameters: Option<f64>,
    },
}

/// The scenario format's range check (`[lo, hi]`, or `(lo, hi]` with `open_low`), its
/// message naming the field and the range.
fn range(field: &str, v: f64, lo: f64, hi: f64, unit: &str, open_low: bool) -> Result<(), String> {
    let check = if open_low {
        in_range_open_low
    } else {
        in_range
    };
    check(field, v, lo, hi, unit).map_err(|e| e.to_string())
}

impl SoilTestSoil {
    /// The engine's soil, after a range check of every field (the message names it).
    fn to_spec(&self, seed: u64) -> Result<SoilSpec, String> {
        range("soil.radius_m.min", self.radius_m.min, 0.0, 1.0, "m", true)?;
        range("soil.radius_m.max", self.radius_m.max, 0.0, 1.0, "m", true)?;
        if self.radius_m.max < self.radius_m.min {
            return Err(format!(
                "soil.radius_m.max = {} is below soil.radius_m.min = {}",
                self.radius_m.max, self.radius_m.min
            ));
        }
        range(
            "soil.density_kg_m3",
            self.density_kg_m3,
            0.0,
            1e5,
            "kg/m^3",
            true,
        )?;
        range("soil.kn_n_m", self.kn_n_m, 0.0, 1e12, "N/m", true)?;
        let ks = self.ks_n_m.unwrap_or(self.kn_n_m);
        range("soil.ks_n_m", ks, 0.0, 1e12, "N/m", false)?;
        range("soil.mu", self.mu, 0.0, 10.0, "", false)?;
        range("soil.rolling_mu", self.rolling_mu, 0.0, 10.0, "", false)?;
        range(
            "soil.dashpot.beta_n",
            self.dashpot.beta_n,
            0.0,
            1.0,
            "",
            false,
        )?;
        range(
            "soil.dashpot.beta_s",
            self.dashpot.beta_s,
            0.0,
            1.0,
            "",
            false,
        )?;
        let bonds = match &self.bonds {
            None => None,
            Some(b) => {
                range("soil.bonds.kn_pa_m", b.kn_pa_m, 0.0, 1e15, "Pa/m", false)?;
                range("soil.bonds.ks_pa_m", b.ks_pa_m, 0.0, 1e15, "Pa/m", false)?;
                range(
                    "soil.bonds.tensile_pa",
                    b.tensile_pa,
                    0.0,
                    1e12,
                    "Pa",
                    false,
                )?;
                range("soil.bonds.shear_pa", b.shear_pa, 0.0, 1e12, "Pa", false)?;
                range("soil.bonds.radius_mult", b.radius_mult, 0.0, 1.0, "", true)?;
                Some(BondProps {
                    kn: b.kn_pa_m,
                    ks: b.ks_pa_m,
                    tensile: b.tensile_pa,
                    shear: b.shear_pa,
                    radius_mult: b.radius_mult,
                })
            }
        };
        Ok(SoilSpec {
            radius_min_m: self.radius_m.min,
            radius_max_m: self.radius_m.max,
            density_kg_m3: self.density_kg_m3,
            kn_n_m: self.kn_n_m,
            ks_n_m: ks,
            mu: self.mu,
            law: ContactLaw {
                dashpot: Dashpot::Critical {
                    beta_n: self.dashpot.beta_n,
                    beta_s: self.dashpot.beta_s,
                },
                mode: DashpotMode::NoTension,
                rolling_mu: self.rolling_mu,
            },
            bonds,
            bond_gap_tol_m: None,
            seed,
        })
    }
}

fn fit_json(f: &MohrCoulombFit) -> Value {
    json!({
        "cohesion_pa": f.cohesion_pa,
        "phi_deg": f.phi_deg,
        "tan_phi": f.tan_phi,
        "r_squared": f.r_squared,
        "points_pa": f.points.iter().map(|p| [p.0, p.1]).collect::<Vec<_>>(),
    })
}

fn shear_json(r: &DirectShearResult) -> Value {
    json!({
        "cohesion_pa": r.peak_fit.cohesion_pa,
        "phi_deg": r.peak_fit.phi_deg,
        "peak_fit": fit_json(&r.peak_fit),
        "residual_fit": fit_json(&r.residual_fit),
        "side_m": r.side_m,
        "height_m": r.height_m,
        "split_z_m": r.split_z_m,
        "balls": r.ball_count,
        "porosity": r.porosity,
        "bonds": r.bonds,
        "max_inertial_number": r.max_inertial_number,
        "tests": r.tests.iter().map(|t| json!({
            "normal_stress_target_pa": t.normal_stress_target_pa,
            "shear_speed_m_s": t.shear_speed_m_s,
            "inertial_number": t.inertial_number,
            "peak_shear_stress_pa": t.peak.shear_stress_pa,
            "peak_normal_stress_pa": t.peak.normal_stress_pa,
            "peak_displacement_m": t.peak.displacement_m,
            "residual_shear_stress_pa": t.residual_shear_stress_pa,
            "residual_normal_stress_pa": t.residual_normal_stress_pa,
            "consolidation_steps": t.consolidation_steps,
            "shear_steps": t.shear_steps,
            "dt_s": t.dt_s,
            "intact_bonds_at_start": t.intact_bonds_at_start,
            "broken_bonds": t.broken_bonds,
            "curve_note": "[shear displacement m, shear stress Pa, normal stress Pa, platen rise m]",
            "curve": t.points.iter().map(|p| [p.displacement_m, p.shear_stress_pa, p.normal_stress_pa, p.platen_rise_m]).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}

fn repose_json(r: &AngleOfReposeResult) -> Value {
    json!({
        "angle_deg": r.angle_deg,
        "fit_r_squared": r.fit_r_squared,
        "fit_range_m": [r.fit_range_m.0, r.fit_range_m.1],
        "heap_height_m": r.heap_height_m,
        "column_radius_m": r.column_radius_m,
        "column_height_m": r.column_height_m,
        "lift_speed_m_s": r.lift_speed_m_s,
        "balls": r.ball_count,
        "floor_balls": r.floor_balls,
        "escaped": r.escaped,
        "steps": r.steps,
        "method": r.method,
        "profile_note": "[radius from the heap's axis m, heap height m, sectors with balls, used in the fit]",
        "profile": r.profile.iter().map(|b| json!([b.r_m, b.height_m, b.sectors, b.fitted])).collect::<Vec<_>>(),
    })
}

/// Plots of a direct shear test: the Mohr-Coulomb line through the peak strengths, and the
/// shear curves.
fn shear_plots(r: &DirectShearResult) -> Vec<(&'static str, String)> {
    let f = &r.peak_fit;
    let smax = f.points.iter().map(|p| p.0).fold(0.0, f64::max);
    let line: Vec<(f64, f64)> = [0.0, 1.1 * smax]
        .iter()
        .map(|&s| (s / 1e3, (f.cohesion_pa + f.tan_phi * s) / 1e3))
        .collect();
    let pts: Vec<(f64, f64)> = f.points.iter().map(|p| (p.0 / 1e3, p.1 / 1e3)).collect();
    let label = format!(
        "Mohr-Coulomb: c = {:.0} Pa, phi = {:.1} deg",
        f.cohesion_pa, f.phi_deg
    );
    let mc = line_plot(
        "Peak shear strength against normal stress",
        "normal stress [kPa]",
        "shear stress [kPa]",
        &[
            Series {
                label: "peak strengths",
                points: pts,
            },
            Series {
                label: &label,
                points: line,
            },
        ],
    );
    let labels: Vec<String> = r
        .tests
        .iter()
        .map(|t| format!("{:.0} Pa", t.normal_stress_target_pa))
        .collect();
    let curves: Vec<Series> = r
        .tests
        .iter()
        .zip(&labels)
        .map(|(t, l)| Series {
            label: l,
            points: t
                .points
                .iter()
                .map(|p| (1e3 * p.displacement_m, p.shear_stress_pa / 1e3))
                .collect(),
        })
        .collect();
    let sc = line_plot(
        "Shear stress against displacement",
        "shear displacement [mm]",
        "shear stress [kPa]",
        &curves,
    );
    vec![("mohr_coulomb.svg", mc), ("shear_curves.svg", sc)]
}

fn repose_plot(r: &AngleOfReposeResult) -> Vec<(&'static str, String)> {
    let heap: Vec<(f64, f64)> = r.profile.iter().map(|b| (b.r_m, b.height_m)).collect();
    let (a, b) = r.fit_range_m;
    let tan = r.angle_deg.to_radians().tan();
    // The fitted slope drawn through the fitted bins' mean point.
    let fitted: Vec<&super::ProfileBin> = r.profile.iter().filter(|b| b.fitted).collect();
    let mut series = vec![Series {
        label: "heap height",
        points: heap,
    }];
    let label = format!("fitted slope, {:.1} deg", r.angle_deg);
    if !fitted.is_empty() {
        let n = fitted.len() as f64;
        let (rm, hm) = (
            fitted.iter().map(|b| b.r_m).sum::<f64>() / n,
            fitted.iter().map(|b| b.height_m).sum::<f64>() / n,
        );
        series.push(Series {
            label: &label,
            points: vec![(a, hm + tan * (rm - a)), (b, hm - tan * (b - rm))],
        });
    }
    vec![(
        "heap_profile.svg",
        line_plot(
            "Heap profile",
            "radius from the axis [m]",
            "height [m]",
            &series,
        ),
    )]
}

/// Run a soil test file and write `result.json` and its plots into `out`; returns the
/// document written. A test that ran and could not finish writes `result.json` with
/// `status: "failed"` and the reason, and returns [`SoilTestRunError::Failed`].
pub fn run_soil_test(file: &SoilTestFile, out: &Path) -> Result<Value, SoilTestRunError> {
    use SoilTestRunError::{Failed, Invalid};
    let t0 = std::time::Instant::now();
    let write = |doc: &Value, plots: Vec<(&str, String)>| -> Result<(), SoilTestRunError> {
        let io = |p: &Path, e: std::io::Error| Failed(format!("{}: {e}", p.display()));
        let dir = out.join("plots");
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        for (f, svg) in plots {
            let p = dir.join(f);
            std::fs::write(&p, svg).map_err(|e| io(&p, e))?;
        }
        let p = out.join("result.json");
        std::fs::write(
            &p,
            serde_json::to_string_pretty(doc).unwrap_or_default() + "\n",
        )
        .map_err(|e| io(&p, e))
    };
    let doc_of =
        |kind: &str, name: &Option<String>, status: &str, reason: Option<&str>, summary: Value| {
            json!({
                "schema_version": 1,
                "kind": kind,
                "name": name,
                "status": status,
                "reason": reason,
                "summary": summary,
                "wall_time_s": t0.elapsed().as_secs_f64(),
                "provenance": {
                    "version": env!("CARGO_PKG_VERSION"),
                    "physics_version": crate::engine::PHYSICS_VERSION,
                    "input": file,
                },
            })
        };
    let failed = |kind: &str, name: &Option<String>, msg: String| -> SoilTestRunError {
        let msg = in_file_terms(&msg);
        let doc = doc_of(kind, name, "failed", Some(&msg), Value::Null);
        match write(&doc, Vec::new()) {
            Ok(()) => Failed(msg),
            Err(e) => Failed(format!("{msg}; and {e}")),
        }
    };
    let (kind, name, summary, plots) = run_checked(file, &failed).map_err(|e| match e {
        Invalid(m) => Invalid(in_file_terms(&m)),
        f => f,
    })?;
    let doc = doc_of(kind, name, "done", None, summary);
    write(&doc, plots)?;
    Ok(doc)
}

type Checked<'a> = (
    &'static str,
    &'a Option<String>,
    Value,
    Vec<(&'static str, String)>,
);

/// Check the file, run its test; a failure of the run goes through `failed` (which writes
/// the failed result).
fn run_checked<'a>(
    file: &'a SoilTestFile,
    failed: &dyn Fn(&str, &Option<String>, String) -> SoilTestRunError,
) -> Result<Checked<'a>, SoilTestRunError> {
    use SoilTestRunError::Invalid;
    let invalid = |m: String| Invalid(m);
    match file {
        SoilTestFile::DirectShear {
            name,
            seed,
            soil,
            normal_stresses_pa,
            side_diameters,
            max_displacement_ratio,
            inertial_number,
        } => {
            let spec = soil.to_spec(*seed).map_err(invalid)?;
            let mut cfg = DirectShearConfig::default();
            if let Some(s) = normal_stresses_pa {
                if s.len() < 2 {
                    return Err(Invalid(format!(
                        "normal_stresses_pa holds {} value(s): a Mohr-Coulomb fit needs at least 2",
                        s.len()
                    )));
                }
                for (k, &x) in s.iter().enumerate() {
                    range(&format!("normal_stresses_pa[{k}]"), x, 0.0, 1e9, "Pa", true)
                        .map_err(invalid)?;
                }
                cfg.normal_stresses_pa = s.clone();
            }
            if let Some(x) = *side_diameters {
                range(
                    "side_diameters",
                    x,
                    4.0,
                    MAX_DIAMETERS,
                    "largest diameters",
                    false,
                )
                .map_err(invalid)?;
                cfg.side_diameters = x;
            }
            if let Some(x) = *max_displacement_ratio {
                range("max_displacement_ratio", x, 0.0, 0.5, "", true).map_err(invalid)?;
                cfg.max_displacement_ratio = x;
            }
            if let Some(x) = *inertial_number {
                range("inertial_number", x, 0.0, 0.1, "", true).map_err(invalid)?;
                cfg.inertial_number = x;
            }
            spec.validate().map_err(|e| Invalid(e.0))?;
            cfg.validate().map_err(|e| Invalid(e.0))?;
            let kind = "direct_shear";
            let sample = prepare_shear_sample(&spec, &cfg).map_err(|e| failed(kind, name, e.0))?;
            let r = direct_shear(&spec, &sample, &cfg).map_err(|e| failed(kind, name, e.0))?;
            Ok((kind, name, shear_json(&r), shear_plots(&r)))
        }
        SoilTestFile::AngleOfRepose {
            name,
            seed,
            soil,
            column_diameters,
        } => {
            let spec = soil.to_spec(*seed).map_err(invalid)?;
            let mut cfg = AngleOfReposeConfig::default();
            if let Some(x) = *column_diameters {
                range(
                    "column_diameters",
                    x,
                    4.0,
                    MAX_DIAMETERS,
                    "largest diameters",
                    false,
                )
                .map_err(invalid)?;
                cfg.column_diameters = x;
            }
            spec.validate().map_err(|e| Invalid(e.0))?;
            cfg.validate().map_err(|e| Invalid(e.0))?;
            let kind = "angle_of_repose";
            let r = angle_of_repose(&spec, &cfg).map_err(|e| failed(kind, name, e.0))?;
            Ok((kind, name, repose_json(&r), repose_plot(&r)))
        }
    }
}

/// The largest box side or column diameter a file may ask for [largest ball diameters]: at
/// 40, by the tests' own volume estimates, a shear box holds about 37,000 balls of one size
/// (61,000 with radii from 2/3 of the largest up) and a repose column about 58,000 (96,000),
/// under the tests' limit of 200,000.
const MAX_DIAMETERS: f64 = 40.0;
