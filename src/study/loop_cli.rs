//! The command-line faces of the measured-data loop and the calibration:
//! `soilbin loop` (contracts.md) and `soilbin calibrate`.

use super::calibration::{self, CalibrationSpec, ConeTarget};
use super::dem_simulator::{DemOptions, DemSimulator};
use super::measured;
use super::residual_loop::{LoopOptions, run_loop};
use super::sweep::set_path;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// How finely the loop's and the calibration's runs are resolved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LoopFidelity {
    /// The base scenario as given (the study's ball size for the study's examples).
    #[default]
    Default,
    /// The study: the same as `default` (the base as given).
    Study,
    /// Balls 1.5 times larger (radius range x1.5): about 3.4 times fewer balls.
    Coarse,
    /// For tests and quick looks: balls twice as large, the bin across travel halved for a
    /// travelling tool (not below 6 largest diameters), the travel halved.
    Test,
}

impl LoopFidelity {
    /// The name as reports print it.
    pub fn as_str(self) -> &'static str {
        match self {
            LoopFidelity::Default => "default",
            LoopFidelity::Study => "study",
            LoopFidelity::Coarse => "coarse",
            LoopFidelity::Test => "test",
        }
    }

    /// What it changes, in words.
    pub fn describe(self) -> &'static str {
        match self {
            LoopFidelity::Default | LoopFidelity::Study => "the base scenario as given",
            LoopFidelity::Coarse => {
                "radius range x1.5 (about 3.4 times fewer balls), bin and travel as given"
            }
            LoopFidelity::Test => {
                "radius range x2, bin across travel x0.5 (not below 6 largest diameters), travel x0.5"
            }
        }
    }
}

fn num(doc: &Value, ptr: &str) -> Option<f64> {
    doc.pointer(ptr).and_then(Value::as_f64)
}

/// Apply a fidelity preset to a scenario document.
pub fn apply_fidelity(doc: &mut Value, f: LoopFidelity) -> Result<(), String> {
    let radius = match f {
        LoopFidelity::Default | LoopFidelity::Study => return Ok(()),
        LoopFidelity::Coarse => 1.5,
        LoopFidelity::Test => 2.0,
    };
    let a = num(doc, "/soil/packing/radius_m/min").ok_or("soil.packing.radius_m.min missing")?;
    let b = num(doc, "/soil/packing/radius_m/max").ok_or("soil.packing.radius_m.max missing")?;
    set_path(doc, "soil.packing.radius_m.min", json!(a * radius))?;
    set_path(doc, "soil.packing.radius_m.max", json!(b * radius))?;
    if f == LoopFidelity::Test {
        let travelling = matches!(
            doc.pointer("/tools/0/preset/kind").and_then(Value::as_str),
            Some("rolling_tine" | "blade")
        );
        if travelling {
            if let (Some(lo), Some(hi)) =
                (num(doc, "/container/lo_m/1"), num(doc, "/container/hi_m/1"))
            {
                let w = ((hi - lo) * 0.5).max(12.0 * b * radius);
                if w < hi - lo {
                    set_path(doc, "container.hi_m.1", json!(lo + w))?;
                }
            }
            if let Some(t) = num(doc, "/tools/0/preset/travel_m") {
                set_path(doc, "tools.0.preset.travel_m", json!(t * 0.5))?;
            }
        }
    }
    Ok(())
}

/// Read a scenario document.
pub fn read_scenario(path: &Path) -> Result<Value, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// What the loop command is given.
#[derive(Clone, Debug)]
pub struct LoopArgs {
    /// Measured CSV.
    pub measured: PathBuf,
    /// Sidecar (default: beside the CSV).
    pub sidecar: Option<PathBuf>,
    /// Base scenario.
    pub scenario: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// First packing seed (the loop uses seed, seed+1, seed+2).
    pub seed: u64,
    /// Fidelity.
    pub fidelity: LoopFidelity,
    /// Runs at once (0: all cores).
    pub threads: usize,
    /// Bed cache folder.
    pub cache_dir: PathBuf,
}

/// `soilbin loop`: exit 0 for any verdict, an error only when the loop cannot run.
pub fn loop_command(a: &LoopArgs) -> Result<ExitCode, String> {
    let data = measured::load(&a.measured, a.sidecar.as_deref()).map_err(|e| e.to_string())?;
    let mut base = read_scenario(&a.scenario)?;
    apply_fidelity(&mut base, a.fidelity)?;
    let base_dir = a.scenario.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut opts = DemOptions::new(&a.cache_dir);
    opts.threads = a.threads;
    opts.verbose = true;
    let mut sim = DemSimulator::new(base.clone(), &base_dir, opts)?;
    let lo = LoopOptions {
        seeds: vec![a.seed, a.seed + 1, a.seed + 2],
        null_seed: 0x5eed ^ a.seed,
        ..LoopOptions::default()
    };
    let outcome = run_loop(&mut sim, &data, &lo).map_err(|e| e.to_string())?;
    let mut doc = super::report::write_report(&a.out, &outcome, &data)
        .map_err(|e| format!("cannot write {}: {e}", a.out.display()))?;
    let fid = fidelity_json(&base, a.fidelity, sim.runs_executed());
    doc["fidelity"] = fid.clone();
    std::fs::write(
        a.out.join("report.json"),
        serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())? + "\n",
    )
    .map_err(|e| format!("cannot write report.json: {e}"))?;
    let md = a.out.join("report.md");
    let mut text = std::fs::read_to_string(&md).unwrap_or_default();
    text += &fidelity_markdown(&fid);
    std::fs::write(&md, text).map_err(|e| format!("cannot write report.md: {e}"))?;
    eprintln!(
        "verdict: {} ({} runs, {:.0} s); wrote {}",
        outcome.verdict.as_str(),
        outcome.runs,
        outcome.wall_time_s,
        a.out.join("report.json").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The fidelity the runs stood at: ball size, bin, pass length, and the run count.
pub fn fidelity_json(base: &Value, f: LoopFidelity, runs_executed: usize) -> Value {
    json!({
        "name": f.as_str(),
        "default": LoopFidelity::Default.as_str(),
        "description": f.describe(),
        "radius_m": base.pointer("/soil/packing/radius_m"),
        "bin_lo_m": base.pointer("/container/lo_m"),
        "bin_hi_m": base.pointer("/container/hi_m"),
        "travel_m": base.pointer("/tools/0/preset/travel_m"),
        "pass_length_m": base.pointer("/tools/0/preset/pass_length_m"),
        "dem_runs_executed": runs_executed,
    })
}

fn fidelity_markdown(f: &Value) -> String {
    format!(
        "\n## Fidelity\n\nRuns at fidelity `{}` ({}; the default fidelity is `default`, the base as given): radius {} m, bin {} to {} m, travel {} m. DEM scenarios executed: {} (identical runs are run once).\n",
        f["name"].as_str().unwrap_or("?"),
        f["description"].as_str().unwrap_or(""),
        f["radius_m"],
        f["bin_lo_m"],
        f["bin_hi_m"],
        f["travel_m"],
        f["dem_runs_executed"]
    )
}

/// What the calibrate command is given.
#[derive(Clone, Debug)]
pub struct CalibrateArgs {
    /// Measured CSV (a cone index).
    pub measured: PathBuf,
    /// Base cone scenario.
    pub scenario: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// kn values [N/m] (empty: the study grid).
    pub kn: Vec<f64>,
    /// kn_bar values [Pa/m] (empty: the study grid).
    pub kn_bar: Vec<f64>,
    /// Packing seeds per point (seeds 1..=n).
    pub seeds: u64,
    /// Runs at once (0: all cores).
    pub threads: usize,
    /// Fidelity.
    pub fidelity: LoopFidelity,
    /// Bed cache.
    pub cache_dir: PathBuf,
}

/// `soilbin calibrate`.
pub fn calibrate_command(a: &CalibrateArgs) -> Result<ExitCode, String> {
    let data = measured::load(&a.measured, None).map_err(|e| e.to_string())?;
    let target = ConeTarget::from_data(&data)?;
    let mut base = read_scenario(&a.scenario)?;
    apply_fidelity(&mut base, a.fidelity)?;
    let base_dir = a.scenario.parent().unwrap_or(Path::new(".")).to_path_buf();
    let mut opts = DemOptions::new(&a.cache_dir);
    opts.threads = a.threads;
    opts.verbose = true;
    let mut sim = DemSimulator::new(base, &base_dir, opts)?;
    let study = CalibrationSpec::study();
    let spec = CalibrationSpec {
        kn: if a.kn.is_empty() {
            study.kn
        } else {
            a.kn.clone()
        },
        kn_bar: if a.kn_bar.is_empty() {
            study.kn_bar
        } else {
            a.kn_bar.clone()
        },
        seeds: (1..=a.seeds.max(1)).collect(),
    };
    let c = calibration::calibrate(&mut sim, &target, &spec)?;
    calibration::write_calibration(&a.out, &c)
        .map_err(|e| format!("cannot write {}: {e}", a.out.display()))?;
    eprintln!("{}", c.identifiability);
    eprintln!("wrote {}", a.out.join("calibration.json").display());
    Ok(ExitCode::SUCCESS)
}
