//! Calibration and loop jobs: their requests (one parser, used before queueing and again at
//! each dispatch) and one dispatch of each.
//!
//! A study is one job for the queue's limits and fairness. Each dispatch runs it from the
//! top on a [`DemSimulator`](crate::study::dem_simulator::DemSimulator) whose memo lives in
//! the job's `memo/` folder, with a budget of new DEM runs (by default as many as the
//! worker has threads; each run is single-threaded): memo hits replay what earlier
//! dispatches did, the budget's runs take it further, and when the budget is spent the job
//! goes back to the fair queue ([`JobStep::More`]), so that its runs interleave with other
//! owners' work. The dispatch that needs no more than its budget writes the study's files
//! with the same functions as `soilbin loop` and `soilbin calibrate`. Runs finished before a
//! restart stay in `memo/` and are not run again.
//!
//! Seeds come from the job's seed (1 when not given, as on the command line) and an index: a
//! loop's packing seeds are `seed`, `seed + 1`, ..., a calibration's `seed`, `seed + 1`, ...
//! for every grid point.

use super::error::{ApiError, ApiResult};
use super::handlers::{field_error, parse_scenario};
use super::job::{Job, JobKind};
use super::limits::{Limits, check_paths, check_scenario_limits};
use super::worker::{ExecEnv, JobStep, StudyProgress};
use crate::runner::Status;
use crate::scenario::Scenario;
use crate::scenario::validate::validate;
use crate::study::Executed;
use crate::study::calibration::{ConeTarget, grid_scenario};
use crate::study::dem_simulator::{
    DemOptions, DemProgress, DemSimulator, ProgressHook, ToolKind, memo_counts,
};
use crate::study::effects::EffectName;
use crate::study::loop_cli::{
    CalibrationStudy, LoopFidelity, LoopStudy, StudyEnd, apply_fidelity, calibration_spec,
    for_each_row_run, loop_options_for_seed, run_calibration_study, run_loop_study,
};
use crate::study::measured::{self, MeasuredData, MeasuredError, Observable};
use crate::study::residual_loop::NumericalKnob;
use crate::study::split::{SplitRule, split};
use serde::Deserialize;
use serde_json::{Value, json};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::Ordering;

/// The fields of `POST /api/jobs` for a calibration.
pub const CALIBRATION_FIELDS: [&str; 9] = [
    "kind", "owner", "seed", "scenario", "measured", "kn", "kn_bar", "seeds", "fidelity",
];

/// The fields of `POST /api/jobs` for a loop.
pub const LOOP_FIELDS: [&str; 7] = [
    "kind", "owner", "seed", "scenario", "measured", "fidelity", "options",
];

/// The fields of a request's `measured`.
pub const MEASURED_FIELDS: [&str; 2] = ["csv", "sidecar"];

/// The most values on one axis of a calibration grid (`kn`, `kn_bar`).
pub const MAX_GRID_VALUES: usize = 20;

/// The most packing seeds of a calibration point or a loop.
pub const MAX_SEEDS: usize = crate::study::residual_loop::MAX_SEEDS;

/// The most DEM runs a calibration grid may ask for (grid points x seeds).
pub const MAX_CALIBRATION_RUNS: usize = 1000;

/// The most rows of a measured CSV sent to the service.
pub const MAX_MEASURED_ROWS: usize = 200;

/// The folder of a study job's memo of DEM runs, inside its result folder.
pub const MEMO_DIR: &str = "memo";

/// The loop settings a request may give (`options`): a subset of
/// [`LoopOptions`](crate::study::residual_loop::LoopOptions), plus the numerical knobs of
/// the adequacy check. Seeds are a count: the job's seed and the ones after it.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoopJobOptions {
    /// Packing seeds (2 to [`MAX_SEEDS`]; default 3).
    pub seeds: Option<usize>,
    /// How many of the seeds the signatures and the fit run on (1 to `seeds`; default all).
    pub trace_seeds: Option<usize>,
    /// How many of the seeds the adequacy check's halved and doubled knobs run on (1 to
    /// `seeds`; default all).
    pub adequacy_seeds: Option<usize>,
    /// The held-out rule (default every third condition from the second, replicates together).
    pub split: Option<SplitRule>,
    /// Effects to try (default the whole catalogue).
    pub effects: Option<Vec<EffectName>>,
    /// Numerical knobs the adequacy check halves and doubles (default every knob the tool
    /// has; `[]`: no check).
    pub knobs: Option<Vec<NumericalKnob>>,
    /// Parameters already calibrated on these data (0 to 20).
    pub calibrated_parameters: Option<usize>,
    /// Monte Carlo draws of the best-of-K null (100 to 100000).
    pub null_draws: Option<usize>,
    /// Most magnitudes the fit simulates (3 to 20).
    pub max_fit_evaluations: Option<usize>,
    /// Times the probes are tripled when the response is too small (0 to 4).
    pub probe_escalations: Option<usize>,
}

/// A checked calibration request.
#[derive(Clone, Debug)]
pub struct CalibrationJob {
    /// The study, ready to run.
    pub study: CalibrationStudy,
}

/// A checked loop request.
#[derive(Clone, Debug)]
pub struct LoopJob {
    /// The study, ready to run.
    pub study: LoopStudy,
    /// The adequacy check's knobs (None: every knob the tool has).
    pub knobs: Option<Vec<NumericalKnob>>,
    /// DEM runs the loop is estimated to take.
    pub runs_estimate: usize,
}

fn first_seed(spec: &Value) -> u64 {
    spec.get("seed").and_then(Value::as_u64).unwrap_or(1)
}

/// The fidelity named by `fidelity` (default `default`).
fn fidelity_of(spec: &Value) -> ApiResult<LoopFidelity> {
    let names: Vec<&str> = LoopFidelity::ALL.iter().map(|f| f.as_str()).collect();
    match spec.get("fidelity") {
        None | Some(Value::Null) => Ok(LoopFidelity::Default),
        Some(v) => v.as_str().and_then(LoopFidelity::parse).ok_or_else(|| {
            ApiError::invalid(
                "fidelity",
                format!(
                    "`fidelity` must be one of {} (as `soilbin loop --fidelity`)",
                    names.join(", ")
                ),
            )
            .allowed(json!(names))
        }),
    }
}

/// The base scenario: parsed and checked as given, its paths inside `inputs`, then at the
/// fidelity (checked again there).
fn base_of(spec: &Value, inputs: &Path, fidelity: LoopFidelity) -> ApiResult<Value> {
    let raw = spec
        .get("scenario")
        .ok_or_else(|| ApiError::invalid("scenario", "missing field `scenario`"))?;
    let sc = parse_scenario(raw, "scenario")?;
    validate(&sc).map_err(|e| field_error("scenario", &e))?;
    check_paths(raw, inputs, "scenario")?;
    let mut base = raw.clone();
    apply_fidelity(&mut base, fidelity).map_err(|e| {
        ApiError::invalid("fidelity", format!("fidelity {}: {e}", fidelity.as_str()))
    })?;
    let at: Scenario = serde_json::from_value(base.clone()).map_err(|e| {
        ApiError::invalid("fidelity", format!("fidelity {}: {e}", fidelity.as_str()))
    })?;
    validate(&at).map_err(|e| {
        let mut err = field_error("scenario", &e);
        err.error = format!("at fidelity {}: {}", fidelity.as_str(), err.error);
        err
    })?;
    Ok(base)
}

/// A measured-data error as an API error naming `measured.csv` or `measured.sidecar.<field>`.
fn measured_error(e: &MeasuredError) -> ApiError {
    if e.file == "measured.sidecar" {
        let field = match &e.field {
            Some(f) => format!("measured.sidecar.{f}"),
            None => "measured.sidecar".to_string(),
        };
        return ApiError::invalid(field, e.to_string());
    }
    let mut err = ApiError::invalid("measured.csv", e.to_string());
    let allowed = measured::allowed_columns();
    if e.field.as_deref().is_some_and(|c| !allowed.contains(&c)) {
        err = err.allowed(json!(allowed));
    }
    err
}

/// `measured: {csv: "...", sidecar: {...}}`: the CSV text and its sidecar (an object, or its
/// JSON text), checked as `soilbin loop` checks files.
fn measured_of(spec: &Value, sidecar_required: bool) -> ApiResult<MeasuredData> {
    let m = spec
        .get("measured")
        .ok_or_else(|| ApiError::invalid("measured", "missing field `measured`"))?;
    let Some(obj) = m.as_object() else {
        return Err(ApiError::invalid(
            "measured",
            "`measured` must be an object {\"csv\": \"<the CSV text>\", \"sidecar\": {...}}",
        )
        .allowed(json!(MEASURED_FIELDS)));
    };
    if let Some(k) = obj.keys().find(|k| !MEASURED_FIELDS.contains(&k.as_str())) {
        return Err(ApiError::invalid(
            format!("measured.{k}"),
            format!("unknown field `{k}` in `measured`"),
        )
        .allowed(json!(MEASURED_FIELDS)));
    }
    let csv = match obj.get("csv") {
        Some(Value::String(s)) => s,
        Some(_) => {
            return Err(ApiError::invalid(
                "measured.csv",
                "`measured.csv` must be the CSV's text (a string)",
            ));
        }
        None => {
            return Err(ApiError::invalid(
                "measured.csv",
                "missing field `csv`: the measured CSV's text",
            ));
        }
    };
    let data = match obj.get("sidecar") {
        None | Some(Value::Null) if sidecar_required => {
            return Err(ApiError::invalid(
                "measured.sidecar",
                "missing field `sidecar`: every data set needs one stating tool, soil, units, source and how each sd was derived",
            ));
        }
        None | Some(Value::Null) => measured::parse_without_sidecar("measured.csv", csv),
        Some(Value::String(text)) => measured::parse("measured.csv", csv, "measured.sidecar", text),
        Some(v @ Value::Object(_)) => {
            measured::parse("measured.csv", csv, "measured.sidecar", &v.to_string())
        }
        Some(_) => {
            return Err(ApiError::invalid(
                "measured.sidecar",
                "`measured.sidecar` must be the sidecar as an object (or its JSON text)",
            ));
        }
    }
    .map_err(|e| measured_error(&e))?;
    if data.rows.len() > MAX_MEASURED_ROWS {
        return Err(ApiError::invalid(
            "measured.csv",
            format!(
                "{} rows; this service takes at most {MAX_MEASURED_ROWS}",
                data.rows.len()
            ),
        )
        .allowed(format!("at most {MAX_MEASURED_ROWS} rows")));
    }
    Ok(data)
}

/// A grid axis: absent (the study's grid) or 1 to [`MAX_GRID_VALUES`] positive numbers.
fn grid_axis(spec: &Value, name: &str, unit: &str) -> ApiResult<Vec<f64>> {
    let allowed = format!("a list of 1 to {MAX_GRID_VALUES} numbers > 0 [{unit}]");
    let bad = |m: String| Err(ApiError::invalid(name, m).allowed(allowed.clone()));
    match spec.get(name) {
        None | Some(Value::Null) => Ok(Vec::new()),
        Some(Value::Array(a)) => {
            if a.is_empty() || a.len() > MAX_GRID_VALUES {
                return bad(format!(
                    "`{name}` has {} values; give 1 to {MAX_GRID_VALUES} (or leave it out for the study's grid)",
                    a.len()
                ));
            }
            let mut out = Vec::with_capacity(a.len());
            for (i, v) in a.iter().enumerate() {
                match v.as_f64() {
                    Some(x) if x.is_finite() && x > 0.0 && x <= 1e15 => out.push(x),
                    _ => {
                        return Err(ApiError::invalid(
                            format!("{name}[{i}]"),
                            format!("`{name}[{i}]` must be a number in (0, 1e15] {unit}, got {v}"),
                        )
                        .allowed(format!("a number in (0, 1e15] {unit}")));
                    }
                }
            }
            Ok(out)
        }
        Some(v) => bad(format!("`{name}` must be a list of numbers, got {v}")),
    }
}

/// A whole number of `name` in `lo..=hi`, or `default` when absent.
fn count_of(
    v: Option<&Value>,
    name: &str,
    lo: usize,
    hi: usize,
    default: usize,
) -> ApiResult<usize> {
    match v {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x
            .as_u64()
            .map(|n| n as usize)
            .filter(|n| (lo..=hi).contains(n))
            .ok_or_else(|| {
                ApiError::invalid(
                    name,
                    format!("`{name}` must be a whole number in [{lo}, {hi}], got {x}"),
                )
                .allowed(format!("an integer in [{lo}, {hi}]"))
            }),
    }
}

fn seed_overflow() -> ApiError {
    ApiError::invalid("seed", "`seed` plus the number of seeds passes 2^64 - 1")
        .allowed("a smaller seed")
}

fn simulator_check(
    base: &Value,
    inputs: &Path,
    knobs: Option<Vec<NumericalKnob>>,
) -> ApiResult<DemSimulator> {
    let mut o = DemOptions::new(inputs);
    o.knobs = knobs;
    DemSimulator::new(base.clone(), inputs, o).map_err(|e| {
        let field = if e.contains("preset") {
            "scenario.tools.0.preset"
        } else if e.contains("soil.packing") {
            "scenario.soil.packing"
        } else {
            "scenario"
        };
        ApiError::invalid(field, e)
    })
}

/// A run's scenario document checked as a run is: it parses, passes validation (errors
/// prefixed with `what`) and fits the operator's limits.
fn check_run_doc(doc: &Value, what: &str, inputs: &Path, limits: Option<&Limits>) -> ApiResult<()> {
    let sc: Scenario = serde_json::from_value(doc.clone())
        .map_err(|e| ApiError::invalid("scenario", format!("{what}: {e}")))?;
    validate(&sc).map_err(|e| {
        let mut err = field_error("scenario", &e);
        err.error = format!("{what}: {}", err.error);
        err
    })?;
    if let Some(l) = limits {
        check_scenario_limits(&sc, l, inputs).map_err(|mut e| {
            e.error = format!("{what}: {}", e.error);
            e
        })?;
    }
    Ok(())
}

/// Parse and check a calibration request (`spec`: the body, or the stored spec); with
/// `limits`, every grid point's run is checked against them too.
pub fn parse_calibration(
    spec: &Value,
    inputs: &Path,
    limits: Option<&Limits>,
) -> ApiResult<CalibrationJob> {
    let fidelity = fidelity_of(spec)?;
    let base = base_of(spec, inputs, fidelity)?;
    let data = measured_of(spec, false)?;
    let target = ConeTarget::from_data(&data).map_err(|e| {
        ApiError::invalid("measured.csv", format!("measured.csv: {e}"))
            .allowed("a cone_index_kpa column with a depth_m or depth_from_m, depth_to_m band")
    })?;
    let kn = grid_axis(spec, "kn", "N/m")?;
    let kn_bar = grid_axis(spec, "kn_bar", "Pa/m")?;
    let seeds = count_of(spec.get("seeds"), "seeds", 1, MAX_SEEDS, 2)?;
    let grid =
        calibration_spec(&kn, &kn_bar, seeds as u64, first_seed(spec)).ok_or_else(seed_overflow)?;
    let runs = grid.kn.len() * grid.kn_bar.len() * grid.seeds.len();
    if runs > MAX_CALIBRATION_RUNS {
        return Err(ApiError::invalid(
            "kn",
            format!(
                "the grid asks for {runs} runs ({} kn x {} kn_bar x {} seeds); this service runs at most {MAX_CALIBRATION_RUNS} per calibration",
                grid.kn.len(),
                grid.kn_bar.len(),
                grid.seeds.len()
            ),
        )
        .allowed(format!("at most {MAX_CALIBRATION_RUNS} grid points x seeds")));
    }
    let sim = simulator_check(&base, inputs, None)?;
    if sim.tool() != ToolKind::Cone {
        return Err(ApiError::invalid(
            "scenario.tools.0.preset.kind",
            "a calibration's base scenario needs a cone penetrometer first",
        )
        .allowed(json!(["cone_penetrometer"])));
    }
    // Every ball stiffness: it enters the bed and the time step.
    for &k in &grid.kn {
        let doc = grid_scenario(&base, k, grid.kn_bar[0], grid.seeds[0], target.to_m)
            .map_err(|e| ApiError::invalid("scenario", e))?;
        check_run_doc(
            &doc,
            &format!("the grid point kn = {k} N/m"),
            inputs,
            limits,
        )?;
    }
    Ok(CalibrationJob {
        study: CalibrationStudy {
            target,
            base,
            base_dir: inputs.to_path_buf(),
            spec: grid,
        },
    })
}

/// The loop's `options`.
fn loop_options_of(spec: &Value) -> ApiResult<LoopJobOptions> {
    let allowed = json!([
        "seeds",
        "trace_seeds",
        "adequacy_seeds",
        "split",
        "effects",
        "knobs",
        "calibrated_parameters",
        "null_draws",
        "max_fit_evaluations",
        "probe_escalations"
    ]);
    let raw = match spec.get("options") {
        None | Some(Value::Null) => return Ok(LoopJobOptions::default()),
        Some(v @ Value::Object(_)) => v.clone(),
        Some(_) => {
            return Err(
                ApiError::invalid("options", "`options` must be an object").allowed(allowed)
            );
        }
    };
    serde_path_to_error::deserialize(raw).map_err(|e| {
        let path = e.path().to_string();
        let field = if path.is_empty() || path == "." {
            "options".to_string()
        } else {
            format!("options.{path}")
        };
        let mut err = ApiError::invalid(field, format!("options: {}", e.inner()));
        let msg = e.inner().to_string();
        if msg.contains("unknown field") {
            err = err.allowed(allowed);
        } else if path.starts_with("effects") {
            err = err.allowed(json!(EffectName::ALL.map(|x| x.as_str())));
        } else if path.starts_with("knobs") {
            err = err.allowed(json!(["bin_width", "particle_size", "pass_length"]));
        }
        err
    })
}

/// DEM runs a loop is estimated to take: the baseline on the fitted rows, the adequacy
/// check on two rows, two probes per effect on the fitted rows and trace seeds, and the
/// held-out baseline (a fit and the rerun with the effect, when an effect wins, come on
/// top).
pub fn loop_runs_estimate(
    fitted: usize,
    held_out: usize,
    seeds: usize,
    trace: usize,
    adequacy: usize,
    knobs: usize,
    effects: usize,
) -> usize {
    fitted * seeds
        + knobs * 2 * fitted.min(2) * adequacy
        + effects * 2 * fitted * trace
        + held_out * seeds
}

/// Parse and check a loop request (`spec`: the body, or the stored spec); with `limits`,
/// every row's run (and the adequacy check's halved and doubled knobs) is checked against
/// them too.
pub fn parse_loop(spec: &Value, inputs: &Path, limits: Option<&Limits>) -> ApiResult<LoopJob> {
    let fidelity = fidelity_of(spec)?;
    let base = base_of(spec, inputs, fidelity)?;
    let data = measured_of(spec, true)?;
    let o = loop_options_of(spec)?;
    let n_seeds = count_of(
        o.seeds.map(|n| json!(n)).as_ref(),
        "options.seeds",
        2,
        MAX_SEEDS,
        3,
    )?;
    let trace = count_of(
        o.trace_seeds.map(|n| json!(n)).as_ref(),
        "options.trace_seeds",
        1,
        n_seeds,
        n_seeds,
    )?;
    let mut lo = loop_options_for_seed(first_seed(spec), n_seeds).ok_or_else(seed_overflow)?;
    lo.trace_seeds = o.trace_seeds.map(|_| trace);
    let adequacy = count_of(
        o.adequacy_seeds.map(|n| json!(n)).as_ref(),
        "options.adequacy_seeds",
        1,
        n_seeds,
        n_seeds,
    )?;
    lo.adequacy_seeds = o.adequacy_seeds.map(|_| adequacy);
    if let Some(s) = &o.split {
        lo.split = s.clone();
    }
    if let Some(e) = &o.effects {
        if e.is_empty() {
            return Err(ApiError::invalid(
                "options.effects",
                "`options.effects` is empty: name at least one effect (or leave it out for all)",
            )
            .allowed(json!(EffectName::ALL.map(|x| x.as_str()))));
        }
        lo.effects = Some(e.clone());
    }
    lo.calibrated_parameters = count_of(
        o.calibrated_parameters.map(|n| json!(n)).as_ref(),
        "options.calibrated_parameters",
        0,
        20,
        0,
    )?;
    lo.null_draws = count_of(
        o.null_draws.map(|n| json!(n)).as_ref(),
        "options.null_draws",
        100,
        100_000,
        lo.null_draws,
    )?;
    lo.max_fit_evaluations = count_of(
        o.max_fit_evaluations.map(|n| json!(n)).as_ref(),
        "options.max_fit_evaluations",
        3,
        20,
        lo.max_fit_evaluations,
    )?;
    lo.probe_escalations = count_of(
        o.probe_escalations.map(|n| json!(n)).as_ref(),
        "options.probe_escalations",
        0,
        4,
        lo.probe_escalations,
    )?;
    let sp = split(&data.conditions(), &lo.split).map_err(|e| {
        let field = e.split(':').next().unwrap_or("split");
        ApiError::invalid(format!("options.{field}"), format!("options.{e}"))
    })?;
    let sim = simulator_check(&base, inputs, o.knobs.clone())?;
    let observables = data.observables();
    let cone = sim.tool() == ToolKind::Cone;
    if let Some(ob) = observables
        .iter()
        .find(|ob| (**ob == Observable::ConeIndex) != cone)
    {
        return Err(ApiError::invalid(
            "measured.csv",
            format!(
                "the CSV's `{}` cannot be simulated with the base's tool ({}): a cone gives cone_index_kpa, a travelling tool draft_n, vertical_n, lateral_n",
                ob.column(),
                if cone {
                    "a cone penetrometer"
                } else {
                    "a travelling tool"
                }
            ),
        ));
    }
    let knobs = crate::study::residual_loop::Simulator::numerical_knobs(&sim);
    // Every row's run, and the halved and doubled knobs, as the runs will be.
    for_each_row_run(
        &sim,
        &data,
        lo.seeds[0],
        |e| ApiError::invalid("measured.csv", e),
        |what, doc| check_run_doc(&doc, what, inputs, limits),
    )?;
    let n_effects = lo.effects.as_ref().map_or(EffectName::ALL.len(), Vec::len);
    let runs_estimate = loop_runs_estimate(
        sp.fitted.len(),
        sp.held_out.len(),
        n_seeds,
        trace,
        adequacy,
        knobs.len(),
        n_effects,
    );
    Ok(LoopJob {
        study: LoopStudy {
            data,
            base,
            base_dir: inputs.to_path_buf(),
            fidelity,
            options: lo,
        },
        knobs: o.knobs,
        runs_estimate,
    })
}

/// The stored spec of a study request: the body without `kind` and `owner`, the seed as
/// given (or null).
pub fn stored_spec(body: &serde_json::Map<String, Value>, seed: Option<u64>) -> Value {
    let mut doc = body.clone();
    doc.remove("kind");
    doc.remove("owner");
    doc.insert("seed".into(), json!(seed));
    Value::Object(doc)
}

/// The loop stage names a study reports, as static strings for the live progress.
fn stage_name(s: &str) -> &'static str {
    [
        "calibration",
        "adequacy",
        "baseline",
        "signatures",
        "fit",
        "rerun",
    ]
    .into_iter()
    .find(|n| *n == s)
    .unwrap_or("study")
}

/// One dispatch of a calibration or loop job: the study from the top, memo hits for what
/// earlier dispatches ran, at most the budget of new runs; [`JobStep::More`] when the
/// budget ran out first, else the study's files and its summary.
pub fn study_step(job: &Job, env: &ExecEnv<'_>) -> Result<JobStep, String> {
    let stored = |e: ApiError| {
        format!(
            "the stored {} no longer parses: {}",
            job.kind.as_str(),
            e.error
        )
    };
    let memo = env.out_dir.join(MEMO_DIR);
    let threads = env.pool.current_num_threads().max(1);
    let mut dem = DemOptions::new(&env.cache_dir);
    dem.threads = threads;
    dem.memo_dir = Some(memo.clone());
    dem.max_new_runs = Some(env.max_new_runs.filter(|&n| n > 0).unwrap_or(threads));
    dem.cancel = Some(env.cancel.clone());
    dem.max_steps = env.max_steps;
    let (total, run) = match job.kind {
        JobKind::Calibration => {
            let c = parse_calibration(&job.spec, &env.inputs, None).map_err(stored)?;
            let s = &c.study.spec;
            let total = s.kn.len() * s.kn_bar.len() * s.seeds.len();
            dem.on_progress = hook(env, total);
            (total, run_calibration_study(&c.study, dem, &env.out_dir)?)
        }
        JobKind::Loop => {
            let l = parse_loop(&job.spec, &env.inputs, None).map_err(stored)?;
            dem.knobs = l.knobs.clone();
            dem.on_progress = hook(env, l.runs_estimate);
            (
                l.runs_estimate,
                run_loop_study(&l.study, dem, &env.out_dir)?,
            )
        }
        JobKind::Run | JobKind::Sweep => {
            return Err(format!("job kind '{}' is not a study", job.kind.as_str()));
        }
    };
    let known = run.runs_executed + run.runs_recalled;
    let cancelled = JobStep::Finished(Executed {
        status: Status::Cancelled,
        doc: json!({}),
        notes: Vec::new(),
    });
    if env.cancel.load(Ordering::Relaxed) {
        return Ok(cancelled);
    }
    let doc = match run.end {
        StudyEnd::Yielded => {
            return Ok(JobStep::More {
                done: known,
                total: total.max(known + 1),
            });
        }
        StudyEnd::Cancelled => return Ok(cancelled),
        StudyEnd::Finished { doc } => doc,
    };
    let (kept, executed) = memo_counts(&memo);
    let runs = json!({
        "dem_runs": known,
        "dem_runs_kept": kept,
        "dem_runs_executed": executed,
        "dem_runs_executed_last_dispatch": run.runs_executed,
    });
    let mut summary = match job.kind {
        JobKind::Calibration => json!({
            "best": doc["best"],
            "valley_points": doc["valley"].as_array().map_or(0, Vec::len),
            "grid_points": doc["grid"].as_array().map_or(0, Vec::len),
            "identifiability": doc["identifiability"],
            "runs": doc["runs"],
            "result": "calibration.json",
        }),
        _ => json!({
            "verdict": doc["verdict"],
            "reason": doc["reason"],
            "effect": doc["effect"],
            "runs": doc["runs"],
            "result": "report.json",
        }),
    };
    if let (Some(o), Some(r)) = (summary.as_object_mut(), runs.as_object()) {
        o.extend(r.clone());
    }
    Ok(JobStep::Finished(Executed {
        status: Status::Done,
        doc: json!({ "summary": summary }),
        notes: Vec::new(),
    }))
}

/// The simulator's progress hook: the environment's study progress with the estimate.
fn hook(env: &ExecEnv<'_>, total: usize) -> Option<ProgressHook> {
    let f = env.study_progress.clone()?;
    Some(ProgressHook(Arc::new(move |p: &DemProgress| {
        f(&StudyProgress {
            stage: stage_name(&p.stage),
            message: &p.message,
            runs_done: p.runs_known,
            runs_total: total.max(p.runs_known + p.runs_running),
            runs_executed: p.runs_executed,
        })
    })))
}
