//! The measured-data loop and the calibration as studies that write their files: one
//! function each ([`run_loop_study`], [`run_calibration_study`]) shared by the command line
//! (`soilbin loop` (contracts.md) and `soilbin calibrate`) and the service's jobs.

use super::calibration::{self, CalibrationSpec, ConeTarget};
use super::dem_simulator::{DemOptions, DemSimulator};
use super::effects::EffectName;
use super::measured::{self, MeasuredData};
use super::residual_loop::{LoopOptions, NumericalKnob, run_loop};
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
    /// Every fidelity, as `--fidelity` and the service name them.
    pub const ALL: [LoopFidelity; 4] = [
        LoopFidelity::Default,
        LoopFidelity::Study,
        LoopFidelity::Coarse,
        LoopFidelity::Test,
    ];

    /// The fidelity of a name (`default`, `study`, `coarse`, `test`).
    pub fn parse(name: &str) -> Option<LoopFidelity> {
        LoopFidelity::ALL.into_iter().find(|f| f.as_str() == name)
    }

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
    crate::scenario::error::parse_json(&text).map_err(|e| format!("{}: {e}", path.display()))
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
    /// First packing seed (the loop uses seed, seed + 1, ..., `seeds` of them).
    pub seed: u64,
    /// Fidelity.
    pub fidelity: LoopFidelity,
    /// Number of packing seeds (seed, seed + 1, ...).
    pub seeds: usize,
    /// Seeds the signatures and the fit run on (None: all).
    pub trace_seeds: Option<usize>,
    /// Seeds the adequacy check's knobs run on (None: all).
    pub adequacy_seeds: Option<usize>,
    /// Effect names to try (None: all).
    pub effects: Option<Vec<String>>,
    /// Parameters of the base calibrated on these data (0 to 20).
    pub calibrated_parameters: usize,
    /// Knob names for the adequacy check (None: all the tool has; `none`: no check).
    pub knobs: Option<Vec<String>>,
    /// Runs at once (0: all cores).
    pub threads: usize,
    /// Bed cache folder.
    pub cache_dir: PathBuf,
}

/// A loop ready to run: the measured data, the base scenario at its fidelity, the options.
#[derive(Clone, Debug)]
pub struct LoopStudy {
    /// The measured data set.
    pub data: MeasuredData,
    /// The base scenario document, the fidelity already applied ([`apply_fidelity`]).
    pub base: Value,
    /// Where the base's relative paths resolve.
    pub base_dir: PathBuf,
    /// The fidelity applied (for the report).
    pub fidelity: LoopFidelity,
    /// The loop's settings.
    pub options: LoopOptions,
}

/// The loop's options for a first packing seed `seed`: seeds `seed`, `seed + 1`, ...
/// (`count` of them, 3 by default on the command line) and the null draws seeded from it too; the rest
/// as [`LoopOptions::default`]. None when the seeds would pass 2^64 - 1.
pub fn loop_options_for_seed(seed: u64, count: usize) -> Option<LoopOptions> {
    let seeds = (0..count as u64)
        .map(|k| seed.checked_add(k))
        .collect::<Option<Vec<u64>>>()?;
    Some(LoopOptions {
        seeds,
        null_seed: 0x5eed ^ seed,
        ..LoopOptions::default()
    })
}

/// How a study run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum StudyEnd {
    /// It ran to its end and wrote its files; `doc` is what `report.json` (a loop) or
    /// `calibration.json` (a calibration) holds.
    Finished {
        /// The written document.
        doc: Value,
    },
    /// Its simulator spent its budget of new runs ([`DemOptions::max_new_runs`]) before the
    /// end: nothing was written, and the study is to be run again (the memo keeps its runs).
    Yielded,
    /// The cancel flag stopped it; nothing was written.
    Cancelled,
}

/// A study run: how it ended and what its simulator did.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyRun {
    /// How it ended.
    pub end: StudyEnd,
    /// DEM runs executed by this call (memo hits excluded).
    pub runs_executed: usize,
    /// DEM runs recalled from the on-disk memo (executed by an earlier call).
    pub runs_recalled: usize,
}

impl StudyRun {
    fn of(end: StudyEnd, sim: &DemSimulator) -> Self {
        StudyRun {
            end,
            runs_executed: sim.runs_executed(),
            runs_recalled: sim.runs_recalled(),
        }
    }
}

/// Why a simulator stopped short, if it did: a memo it could not write (an error), the
/// cancel flag, or a spent budget.
fn stopped_short(sim: &DemSimulator) -> Result<Option<StudyEnd>, String> {
    if let Some(e) = sim.memo_error() {
        return Err(format!("the DEM runs' memo cannot be kept: {e}"));
    }
    if sim.cancelled() {
        return Ok(Some(StudyEnd::Cancelled));
    }
    if sim.yielded() {
        return Ok(Some(StudyEnd::Yielded));
    }
    Ok(None)
}

/// Run the loop and write `report.json`, `report.md` and `plots/` into `out`, with the
/// fidelity section (the DEM runs counted include those recalled from an on-disk memo).
pub fn run_loop_study(study: &LoopStudy, dem: DemOptions, out: &Path) -> Result<StudyRun, String> {
    let mut sim = DemSimulator::new(study.base.clone(), &study.base_dir, dem)?;
    let res = run_loop(&mut sim, &study.data, &study.options);
    if let Some(end) = stopped_short(&sim)? {
        return Ok(StudyRun::of(end, &sim));
    }
    let outcome = res.map_err(|e| e.to_string())?;
    let mut doc = super::report::write_report(out, &outcome, &study.data)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    let fid = fidelity_json(
        &study.base,
        study.fidelity,
        sim.runs_executed() + sim.runs_recalled(),
    );
    doc["fidelity"] = fid.clone();
    std::fs::write(
        out.join("report.json"),
        serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())? + "\n",
    )
    .map_err(|e| format!("cannot write report.json: {e}"))?;
    let md = out.join("report.md");
    let mut text = std::fs::read_to_string(&md).unwrap_or_default();
    text += &fidelity_markdown(&fid);
    std::fs::write(&md, text).map_err(|e| format!("cannot write report.md: {e}"))?;
    Ok(StudyRun::of(StudyEnd::Finished { doc }, &sim))
}

/// The loop's options from the command line's flags (checked by the loop itself too).
fn cli_loop_options(a: &LoopArgs) -> Result<LoopOptions, String> {
    let max = super::residual_loop::MAX_SEEDS;
    if !(2..=max).contains(&a.seeds) {
        return Err(format!(
            "--seeds: {}; must be in 2..={max} (3 recommended)",
            a.seeds
        ));
    }
    let mut o = loop_options_for_seed(a.seed, a.seeds)
        .ok_or_else(|| format!("--seed: must be at most 2^64 - {}", a.seeds))?;
    for (flag, k) in [
        ("--trace-seeds", a.trace_seeds),
        ("--adequacy-seeds", a.adequacy_seeds),
    ] {
        if let Some(k) = k
            && !(1..=a.seeds).contains(&k)
        {
            return Err(format!("{flag}: {k}; must be in 1..={} (--seeds)", a.seeds));
        }
    }
    o.trace_seeds = a.trace_seeds;
    o.adequacy_seeds = a.adequacy_seeds;
    if a.calibrated_parameters > 20 {
        return Err(format!(
            "--calibrated-parameters: {}; must be in 0..=20",
            a.calibrated_parameters
        ));
    }
    o.calibrated_parameters = a.calibrated_parameters;
    if let Some(names) = &a.effects {
        let mut v = Vec::new();
        for n in names {
            v.push(EffectName::parse(n.trim()).ok_or_else(|| {
                format!(
                    "--effects: unknown effect `{n}`; allowed: {}",
                    EffectName::ALL.map(|e| e.as_str()).join(", ")
                )
            })?);
        }
        if v.is_empty() {
            return Err("--effects: name at least one effect".into());
        }
        o.effects = Some(v);
    }
    Ok(o)
}

/// The adequacy check's knobs from `--knobs` (None: every knob the tool has).
fn cli_knobs(names: Option<&[String]>) -> Result<Option<Vec<NumericalKnob>>, String> {
    let Some(names) = names else {
        return Ok(None);
    };
    if names.iter().any(|n| n.trim() == "none") {
        return if names.len() == 1 {
            Ok(Some(Vec::new()))
        } else {
            Err("--knobs: `none` stands alone (no adequacy check); drop it or the others".into())
        };
    }
    let mut v = Vec::new();
    for n in names {
        let n = n.trim();
        // The knob names as reports and the service spell them (serde's snake_case names).
        v.push(serde_json::from_value(json!(n)).map_err(|_| {
            let allowed: Vec<&str> = NumericalKnob::ALL.iter().map(|k| k.as_str()).collect();
            format!(
                "--knobs: unknown knob `{n}`; allowed: {}, none",
                allowed.join(", ")
            )
        })?);
    }
    Ok(Some(v))
}

/// `soilbin loop`: exit 0 for any verdict, an error only when the loop cannot run.
pub fn loop_command(a: &LoopArgs) -> Result<ExitCode, String> {
    // The flags first: a value out of range is refused before any file is read.
    let options = cli_loop_options(a)?;
    let data = measured::load(&a.measured, a.sidecar.as_deref()).map_err(|e| e.to_string())?;
    let mut base = read_scenario(&a.scenario)?;
    apply_fidelity(&mut base, a.fidelity)?;
    let study = LoopStudy {
        data,
        base,
        base_dir: a.scenario.parent().unwrap_or(Path::new(".")).to_path_buf(),
        fidelity: a.fidelity,
        options,
    };
    let mut opts = DemOptions::new(&a.cache_dir);
    opts.knobs = cli_knobs(a.knobs.as_deref())?;
    opts.threads = a.threads;
    opts.verbose = true;
    check_every_row(&study, &opts)?;
    let run = run_loop_study(&study, opts, &a.out)?;
    let StudyEnd::Finished { doc } = run.end else {
        return Err("the loop stopped before its end".into());
    };
    eprintln!(
        "verdict: {} ({} runs, {:.0} s); wrote {}",
        doc["verdict"].as_str().unwrap_or("?"),
        doc["runs"],
        doc["wall_time_s"].as_f64().unwrap_or(f64::NAN),
        a.out.join("report.json").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Every row's run, and each adequacy knob halved and doubled, as the loop will make them
/// (on packing seed `seed`): `check` gets each run's scenario document with a label naming
/// its CSV line (and knob); a run that cannot be made is `made_err(label: reason)`. The first
/// error stops it.
pub fn for_each_row_run<E>(
    sim: &DemSimulator,
    data: &MeasuredData,
    seed: u64,
    made_err: impl Fn(String) -> E,
    mut check: impl FnMut(&str, Value) -> Result<(), E>,
) -> Result<(), E> {
    use super::residual_loop::{NumericsChange, RunRequest, Simulator};
    let observables = data.observables();
    let mut changes: Vec<Option<NumericsChange>> = vec![None];
    for knob in sim.numerical_knobs() {
        for factor in [0.5, 2.0] {
            changes.push(Some(NumericsChange { knob, factor }));
        }
    }
    for (row, r) in data.rows.iter().enumerate() {
        for n in &changes {
            let req = RunRequest {
                row,
                condition: r.condition,
                observables: observables.clone(),
                effect: None,
                seed,
                numerics: *n,
            };
            let what = match n {
                None => format!("{} line {} ({})", data.csv_name, r.line, r.condition),
                Some(c) => format!(
                    "{} line {} ({}) with {} x{}",
                    data.csv_name,
                    r.line,
                    r.condition,
                    c.knob.as_str(),
                    c.factor
                ),
            };
            let (doc, _) = sim
                .scenarios_for(&req)
                .map_err(|e| made_err(format!("{what}: {e}")))?;
            check(&what, doc)?;
        }
    }
    Ok(())
}

/// [`for_each_row_run`] for the command line: each run parses and passes validation, or the
/// loop is refused before its first run (a held-out row's run is first made near its end).
pub fn check_every_row(study: &LoopStudy, opts: &DemOptions) -> Result<(), String> {
    let sim = DemSimulator::new(study.base.clone(), &study.base_dir, opts.clone())?;
    let seed = study.options.seeds.first().copied().unwrap_or(1);
    for_each_row_run(
        &sim,
        &study.data,
        seed,
        |e| e,
        |what, doc| {
            let sc: crate::scenario::Scenario =
                serde_json::from_value(doc).map_err(|e| format!("{what}: {e}"))?;
            crate::scenario::validate::validate(&sc).map_err(|e| format!("{what}: {e}"))
        },
    )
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

/// A calibration ready to run: the target, the base cone scenario at its fidelity, the grid.
#[derive(Clone, Debug)]
pub struct CalibrationStudy {
    /// What the grid aims at.
    pub target: ConeTarget,
    /// The base cone scenario document, the fidelity already applied.
    pub base: Value,
    /// Where the base's relative paths resolve.
    pub base_dir: PathBuf,
    /// The grid and the seeds.
    pub spec: CalibrationSpec,
}

/// The grid of a calibration: the given kn [N/m] and kn_bar [Pa/m] values (empty: the
/// study's), and `seeds` packing seeds from `first_seed` on (the command line's 1, 2, ...).
/// None when the seeds would pass 2^64 - 1.
pub fn calibration_spec(
    kn: &[f64],
    kn_bar: &[f64],
    seeds: u64,
    first_seed: u64,
) -> Option<CalibrationSpec> {
    let study = CalibrationSpec::study();
    Some(CalibrationSpec {
        kn: if kn.is_empty() { study.kn } else { kn.to_vec() },
        kn_bar: if kn_bar.is_empty() {
            study.kn_bar
        } else {
            kn_bar.to_vec()
        },
        seeds: (0..seeds.max(1))
            .map(|k| first_seed.checked_add(k))
            .collect::<Option<Vec<u64>>>()?,
    })
}

/// Run the calibration grid and write `calibration.json`, `calibration.md` and
/// `plots/error_surface.svg` into `out`.
pub fn run_calibration_study(
    study: &CalibrationStudy,
    dem: DemOptions,
    out: &Path,
) -> Result<StudyRun, String> {
    let mut sim = DemSimulator::new(study.base.clone(), &study.base_dir, dem)?;
    let res = calibration::calibrate(&mut sim, &study.target, &study.spec);
    if let Some(end) = stopped_short(&sim)? {
        return Ok(StudyRun::of(end, &sim));
    }
    let c = res?;
    calibration::write_calibration(out, &c)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    Ok(StudyRun::of(
        StudyEnd::Finished {
            doc: calibration::calibration_json(&c),
        },
        &sim,
    ))
}

/// `soilbin calibrate`.
pub fn calibrate_command(a: &CalibrateArgs) -> Result<ExitCode, String> {
    let data = measured::load(&a.measured, None).map_err(|e| e.to_string())?;
    let target = ConeTarget::from_data(&data)?;
    let mut base = read_scenario(&a.scenario)?;
    apply_fidelity(&mut base, a.fidelity)?;
    let study = CalibrationStudy {
        target,
        base,
        base_dir: a.scenario.parent().unwrap_or(Path::new(".")).to_path_buf(),
        spec: calibration_spec(&a.kn, &a.kn_bar, a.seeds, 1).ok_or("--seeds: too many")?,
    };
    let mut opts = DemOptions::new(&a.cache_dir);
    opts.threads = a.threads;
    opts.verbose = true;
    let run = run_calibration_study(&study, opts, &a.out)?;
    let StudyEnd::Finished { doc } = run.end else {
        return Err("the calibration stopped before its end".into());
    };
    eprintln!("{}", doc["identifiability"].as_str().unwrap_or(""));
    eprintln!("wrote {}", a.out.join("calibration.json").display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn knob_flags_parse_by_their_report_names_and_none_stands_alone() {
        assert_eq!(cli_knobs(None), Ok(None));
        assert_eq!(
            cli_knobs(Some(&names(&["bin_width", " pass_length"]))),
            Ok(Some(vec![
                NumericalKnob::BinWidth,
                NumericalKnob::PassLength
            ]))
        );
        assert_eq!(cli_knobs(Some(&names(&["none"]))), Ok(Some(Vec::new())));
        let e = cli_knobs(Some(&names(&["none", "bin_width"]))).unwrap_err();
        assert!(e.contains("stands alone"), "{e}");
        let e = cli_knobs(Some(&names(&["particle"]))).unwrap_err();
        assert!(e.contains("unknown knob `particle`"), "{e}");
        // Every knob parses back from the name reports print, and the message lists it.
        for k in NumericalKnob::ALL {
            assert_eq!(cli_knobs(Some(&names(&[k.as_str()]))), Ok(Some(vec![k])));
            assert!(e.contains(k.as_str()), "{e}");
        }
    }
}
