//! A [`Simulator`] that answers the loop's [`RunRequest`]s by running real DEM scenarios.
//!
//! Each request becomes a scenario: the base scenario (a JSON document whose first tool is
//! a preset: `rolling_tine`, `blade` or `cone_penetrometer`) at the request's condition
//! (depth, speed, offset angle set on `tools.0.preset.*`), the request's seed as packing
//! seed, the numerical knob scaled, and the effect's knob turned (see [`apply_effect`] and
//! [`crate::study::effects`]). Observables come from the run's `result.json` summary: the
//! mean draft, vertical and lateral force [N], and for a cone the mean of the cone-index
//! readings [kPa] inside the requested depth band.
//!
//! Beds: every run goes through the settled-bed cache. By default ([`BedReuse::Base`]) a run
//! with an effect switched on runs on the bed of the same scenario *without* the effect
//! (the baseline's own bed for that seed: common random numbers), so that a signature is the
//! effect's response and not a new packing. The knobs that enter the bed's hash are the soil
//! (`soil.*`: stiffness fields of `depth_gradient`, the radius range of `particle_size`),
//! the contact law as the bed settles (`contact.*`: `contact_damping`; not
//! `rolling_resistance`, which a bed settles without) and the bin (`bin_width`, and a
//! doubled `pass_length`, whose longer travel lengthens the bin: a new bed per seed, while
//! a halved one keeps the base's); tool knobs (`tool_adhesion`, `rolling_slip`,
//! `offset_angle`, the condition) and bond knobs (`cohesion`) do not. With [`BedReuse::Own`] each run settles its own bed with its
//! own contact law (a new packing for each effect that enters the bed's hash).
//!
//! A batch runs `threads` requests at once, each on a one-thread pool; identical scenarios
//! (within a batch and across calls) are run once: a memo keyed by the canonical JSON of
//! the final scenario and its bed holds every summary for the life of the simulator.
//!
//! For a caller that runs a study in slices (the service: one slice per dispatch of a job),
//! the memo can also live on disk ([`DemOptions::memo_dir`]: each executed run's summary or
//! error as `<hash of the memo key>.json`, written atomically, holding the key), and the
//! simulator can be given a budget of new runs ([`DemOptions::max_new_runs`]). A batch that
//! needs more new runs than the budget runs as many as the budget allows, fails the rest with
//! [`YIELDED_ERROR`] and marks itself [`DemSimulator::yielded`]: the caller discards what the
//! study concluded and runs it again from the top later, when memo hits make the replay
//! cheap and the same. A cancel flag ([`DemOptions::cancel`]) stops the runs under way at
//! their next poll; cancelled runs are never memoised.

use super::bed_cache::BedCache;
use super::effects::EffectName;
use super::measured::{Condition, Depth, MeasuredData, Observable};
use super::residual_loop::{
    EffectSetting, LoopProgress, NumericalKnob, NumericsChange, Observed, RunRequest, Simulator,
};
use super::sweep::set_path;
use crate::output::{
    CONE_READING_STEP_M, CONE_WINDOW_M, Provenance, cone_reading_depths, result_json,
};
use crate::runner::bed::{BedOutcome, generate_bed};
use crate::runner::{self, CANCEL_POLL_STEPS, Control, Observer, Progress, Status};
use crate::scenario::Scenario;
use crate::scenario::bed::{bed_definition, bed_hash, fnv1a64};
use serde_json::{Value, json};
use std::cell::Cell;
use std::collections::HashMap;
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// The friction angle phi of the cohesion effect's bond strengths, sigma_bar = c cot(phi)
/// [deg] (the study's soil, physics.md).
pub const COHESION_PHI_DEG: f64 = 28.0;

/// The adhesion rupture gap s_a of the `tool_adhesion` effect, as a fraction of the smallest
/// ball radius [-].
pub const ADHESION_GAP_OF_MIN_RADIUS: f64 = 0.2;

/// Which bed a run with an effect switched on stands on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BedReuse {
    /// The bed of the same scenario without the effect (common random numbers).
    #[default]
    Base,
    /// Its own bed, settled with its own soil and contact law (as the bed settles: without
    /// rolling resistance unless `settle_rolling_mu` is set).
    Own,
}

/// The error of a run left out because the simulator's budget of new runs
/// ([`DemOptions::max_new_runs`]) is spent: the simulator has yielded, and the study is to be
/// run again later (the memo keeps what was done).
pub const YIELDED_ERROR: &str =
    "left for a later slice: this slice's budget of new DEM runs is spent";

/// The error of a run stopped, or never started, because the cancel flag was set.
pub const CANCELLED_ERROR: &str = "cancelled";

/// Where a [`DemSimulator`] stands, for a caller that shows progress (a service job).
#[derive(Clone, Debug, PartialEq)]
pub struct DemProgress {
    /// Distinct runs whose result is known: executed, or recalled from the memo.
    pub runs_known: usize,
    /// Runs this simulator executed (memo hits excluded).
    pub runs_executed: usize,
    /// Runs under way now.
    pub runs_running: usize,
    /// What the study is at: a loop stage (`baseline`, `signatures`, ...) or `calibration`.
    pub stage: String,
    /// What is happening, in words.
    pub message: String,
}

/// A callback for [`DemProgress`], called from the thread that ran a run (so it must be
/// `Send + Sync`) and at each stage of the study.
#[derive(Clone)]
pub struct ProgressHook(pub Arc<dyn Fn(&DemProgress) + Send + Sync>);

impl fmt::Debug for ProgressHook {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("ProgressHook")
    }
}

/// Settings of a [`DemSimulator`].
#[derive(Clone, Debug)]
pub struct DemOptions {
    /// Requests run at once, each on one thread (0: all cores).
    pub threads: usize,
    /// The settled-bed cache folder.
    pub cache_dir: PathBuf,
    /// Which bed an effect runs on.
    pub bed_reuse: BedReuse,
    /// The numerical knobs offered to the adequacy check (None: every knob the tool has).
    pub knobs: Option<Vec<NumericalKnob>>,
    /// Progress lines on stderr.
    pub verbose: bool,
    /// A folder for the memo on disk (None: in memory only): each executed run's summary or
    /// error is written there atomically as `<hash of the memo key>.json` (with the key, so
    /// a hash collision is a miss, not a wrong answer), and `executed.log` gets one line per
    /// executed run; lookups read the folder, so a study run again does not rerun what it did.
    pub memo_dir: Option<PathBuf>,
    /// The most new runs (memo misses) this simulator executes in its life (None: no limit).
    /// A batch that needs more runs than remain runs as many as remain, fails the rest with
    /// [`YIELDED_ERROR`] and marks the simulator [`DemSimulator::yielded`].
    pub max_new_runs: Option<usize>,
    /// A cancel flag: once set, the runs under way stop at their next poll (every
    /// [`CANCEL_POLL_STEPS`] steps) and no new run starts; such runs fail with
    /// [`CANCELLED_ERROR`] and are not memoised.
    pub cancel: Option<Arc<AtomicBool>>,
    /// Steps one run may take, bed settling included (None: no limit); a run stopped there
    /// fails with a message that names the limit.
    pub max_steps: Option<u64>,
    /// Called after each executed run and at each stage of the study.
    pub on_progress: Option<ProgressHook>,
}

impl DemOptions {
    /// Defaults: all cores, bed reuse, every knob, quiet, the memo in memory, no budget, no
    /// cancel flag, no step limit.
    pub fn new(cache_dir: impl Into<PathBuf>) -> Self {
        DemOptions {
            threads: 0,
            cache_dir: cache_dir.into(),
            bed_reuse: BedReuse::Base,
            knobs: None,
            verbose: false,
            memo_dir: None,
            max_new_runs: None,
            cancel: None,
            max_steps: None,
            on_progress: None,
        }
    }
}

/// The kind of the base scenario's first tool.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ToolKind {
    /// `rolling_tine`.
    RollingTine,
    /// `blade`.
    Blade,
    /// `cone_penetrometer`.
    Cone,
}

/// What one scenario run left: its summary, or why it failed.
type Memo = HashMap<String, Result<Value, String>>;

/// The DEM-backed simulator.
pub struct DemSimulator {
    base: Value,
    base_dir: PathBuf,
    tool: ToolKind,
    opts: DemOptions,
    memo: Memo,
    runs_executed: usize,
    /// Runs found in the on-disk memo (executed by an earlier simulator).
    runs_recalled: usize,
    /// Runs started (executed or cancelled), against [`DemOptions::max_new_runs`].
    runs_started: usize,
    yielded: bool,
    cancelled: bool,
    /// The first failure to write the on-disk memo.
    memo_error: Option<String>,
    stage: String,
    message: String,
    run_seconds: f64,
    /// The averaging window of every distinct tool run of the current loop, by the hash of
    /// its scenario ([`scenario_key`]).
    windows: HashMap<u64, Window>,
}

/// Over what a tool run's forces were averaged.
struct Window {
    /// The summary's `draft_n.over` (`whole_passes`, `after_entry`, `whole_run`).
    over: String,
    /// Its pass length [m].
    pass_m: f64,
    /// Whether a numerical knob was changed for the run.
    knob: bool,
}

/// The key of a run's scenario document among the windows.
fn scenario_key(doc: &Value) -> u64 {
    fnv1a64(doc.to_string().as_bytes())
}

impl DemSimulator {
    /// A simulator on `base` (a scenario document; relative paths resolve against
    /// `base_dir`). Err when the base is not a valid scenario with a preset tool first and a
    /// generated bed.
    pub fn new(base: Value, base_dir: &Path, opts: DemOptions) -> Result<Self, String> {
        let sc: Scenario = crate::scenario::error::parse_value(base.clone())
            .map_err(|e| format!("base scenario: {e}"))?;
        crate::scenario::validate::validate(&sc).map_err(|e| format!("base scenario: {e}"))?;
        let kind = base
            .pointer("/tools/0/preset/kind")
            .and_then(Value::as_str)
            .ok_or("base scenario: the first tool must be a preset (tools.0.preset.kind)")?;
        let tool = match kind {
            "rolling_tine" => ToolKind::RollingTine,
            "blade" => ToolKind::Blade,
            "cone_penetrometer" => ToolKind::Cone,
            k => {
                return Err(format!(
                    "base scenario: tools.0.preset.kind `{k}` is not supported"
                ));
            }
        };
        if base.pointer("/soil/packing/kind").and_then(Value::as_str) != Some("bed") {
            return Err("base scenario: soil.packing must be a generated `bed`".into());
        }
        if let Some(d) = &opts.memo_dir {
            std::fs::create_dir_all(d)
                .map_err(|e| format!("cannot create the memo folder {}: {e}", d.display()))?;
        }
        Ok(DemSimulator {
            base,
            base_dir: base_dir.to_path_buf(),
            tool,
            opts,
            memo: HashMap::new(),
            runs_executed: 0,
            runs_recalled: 0,
            runs_started: 0,
            yielded: false,
            cancelled: false,
            memo_error: None,
            stage: String::new(),
            message: String::new(),
            run_seconds: 0.0,
            windows: HashMap::new(),
        })
    }

    /// The base scenario document.
    pub fn base(&self) -> &Value {
        &self.base
    }

    /// The base's tool kind.
    pub fn tool(&self) -> ToolKind {
        self.tool
    }

    /// Scenarios actually executed by this simulator (memo hits excluded).
    pub fn runs_executed(&self) -> usize {
        self.runs_executed
    }

    /// Scenarios found in the on-disk memo ([`DemOptions::memo_dir`]): executed before, by
    /// an earlier simulator on the same folder.
    pub fn runs_recalled(&self) -> usize {
        self.runs_recalled
    }

    /// Distinct scenarios whose result this simulator knows (executed or recalled).
    pub fn runs_known(&self) -> usize {
        self.memo.len()
    }

    /// True once a batch needed more new runs than [`DemOptions::max_new_runs`] left: some
    /// results were [`YIELDED_ERROR`], and what the caller concluded from them is void.
    pub fn yielded(&self) -> bool {
        self.yielded
    }

    /// True once a run was stopped (or not started) by the cancel flag.
    pub fn cancelled(&self) -> bool {
        self.cancelled
    }

    /// The first failure to write the on-disk memo, if any (a study that cannot keep its
    /// results cannot be run in slices).
    pub fn memo_error(&self) -> Option<&str> {
        self.memo_error.as_deref()
    }

    /// Say what the study is at (a stage name and a message), for [`DemOptions::on_progress`]:
    /// reported when the next batch starts runs (a batch answered from the memo alone, as
    /// in a replay, reports nothing).
    pub fn announce(&mut self, stage: &str, message: &str) {
        self.stage = stage.to_string();
        self.message = message.to_string();
    }

    fn report(&self, executed_now: usize, running: usize) {
        if let Some(h) = &self.opts.on_progress {
            (h.0)(&DemProgress {
                runs_known: self.memo.len() + executed_now,
                runs_executed: self.runs_executed + executed_now,
                runs_running: running,
                stage: self.stage.clone(),
                message: self.message.clone(),
            });
        }
    }

    fn cancel_set(&self) -> bool {
        self.opts
            .cancel
            .as_ref()
            .is_some_and(|c| c.load(Ordering::Relaxed))
    }

    /// Wall time spent in [`Simulator::simulate`] [s].
    pub fn run_seconds(&self) -> f64 {
        self.run_seconds
    }

    /// The scenario a request runs, and the scenario whose bed it stands on.
    pub fn scenarios_for(&self, r: &RunRequest) -> Result<(Value, Value), String> {
        let mut doc = self.base.clone();
        set_path(&mut doc, "seed", json!(r.seed))?;
        apply_condition(&mut doc, self.tool, &r.condition)?;
        if let Some(n) = r.numerics {
            apply_numerics(&mut doc, self.tool, n)?;
        }
        let bed_doc = doc.clone();
        if let Some(e) = r.effect {
            apply_effect(&mut doc, self.tool, e)?;
        }
        let bed_doc = match self.opts.bed_reuse {
            BedReuse::Base => bed_doc,
            BedReuse::Own => doc.clone(),
        };
        Ok((doc, bed_doc))
    }

    /// Run a list of (run scenario, bed scenario) pairs, memoised; summaries in order.
    /// With a budget ([`DemOptions::max_new_runs`]) the runs past it fail with
    /// [`YIELDED_ERROR`]; with the cancel flag set, with [`CANCELLED_ERROR`].
    pub fn run_scenarios(&mut self, jobs: &[(Value, Value)]) -> Vec<Result<Value, String>> {
        let start = Instant::now();
        let mut keys = Vec::with_capacity(jobs.len());
        let mut todo: Vec<(String, Scenario, Scenario)> = Vec::new();
        let mut out: Vec<Option<Result<Value, String>>> = vec![None; jobs.len()];
        for (i, (run, bed)) in jobs.iter().enumerate() {
            match parse_pair(run, bed) {
                Ok((key, rs, bs)) => {
                    if !self.memo.contains_key(&key) && !todo.iter().any(|t| t.0 == key) {
                        match self.recall(&key) {
                            Some(r) => {
                                self.memo.insert(key.clone(), r);
                                self.runs_recalled += 1;
                            }
                            None => todo.push((key.clone(), rs, bs)),
                        }
                    }
                    keys.push(Some(key));
                }
                Err(e) => {
                    out[i] = Some(Err(e));
                    keys.push(None);
                }
            }
        }
        // Runs that end without a result to keep: past the budget, or cancelled.
        let mut transient: HashMap<String, &'static str> = HashMap::new();
        let room = self
            .opts
            .max_new_runs
            .map_or(usize::MAX, |b| b.saturating_sub(self.runs_started));
        if todo.len() > room {
            self.yielded = true;
            for (key, _, _) in todo.split_off(room) {
                transient.insert(key, YIELDED_ERROR);
            }
        }
        if !todo.is_empty() && self.cancel_set() {
            self.cancelled = true;
            for (key, _, _) in todo.drain(..) {
                transient.insert(key, CANCELLED_ERROR);
            }
        }
        self.runs_started += todo.len();
        if !todo.is_empty() {
            self.report(0, 0);
        }
        let results = self.execute_all(&todo);
        for ((key, _, _), res) in todo.into_iter().zip(results) {
            match res {
                RunEnd::Ended(r) => {
                    self.memo.insert(key, r);
                }
                RunEnd::Cancelled => {
                    self.cancelled = true;
                    transient.insert(key, CANCELLED_ERROR);
                }
            }
        }
        self.run_seconds += start.elapsed().as_secs_f64();
        out.into_iter()
            .zip(keys)
            .map(|(o, k)| match (o, k) {
                (Some(r), _) => r,
                (None, Some(k)) => match (self.memo.get(&k), transient.get(&k)) {
                    (Some(r), _) => r.clone(),
                    (None, Some(e)) => Err((*e).to_string()),
                    (None, None) => Err("internal: run not memoised".into()),
                },
                (None, None) => Err("internal: no key".into()),
            })
            .collect()
    }

    /// A result from the on-disk memo, if it holds this key.
    fn recall(&self, key: &str) -> Option<Result<Value, String>> {
        let dir = self.opts.memo_dir.as_ref()?;
        let text = std::fs::read_to_string(dir.join(memo_file_name(key))).ok()?;
        let doc: Value = serde_json::from_str(&text).ok()?;
        if doc.get("key").and_then(Value::as_str) != Some(key) {
            return None;
        }
        match (doc.get("summary"), doc.get("error").and_then(Value::as_str)) {
            (Some(s), None) => Some(Ok(s.clone())),
            (None, Some(e)) => Some(Err(e.to_string())),
            _ => None,
        }
    }

    fn execute_all(&mut self, todo: &[(String, Scenario, Scenario)]) -> Vec<RunEnd> {
        if todo.is_empty() {
            return Vec::new();
        }
        let workers = if self.opts.threads == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            self.opts.threads
        }
        .clamp(1, todo.len());
        let next = AtomicUsize::new(0);
        let slots: Vec<Mutex<Option<RunEnd>>> = todo.iter().map(|_| Mutex::new(None)).collect();
        let done = AtomicUsize::new(0);
        let running = AtomicUsize::new(0);
        let memo_error: Mutex<Option<String>> = Mutex::new(None);
        let verbose = self.opts.verbose;
        let cache = self.opts.cache_dir.clone();
        let base_dir = self.base_dir.clone();
        let memo_dir = self.opts.memo_dir.clone();
        let cancel = self.opts.cancel.clone();
        let max_steps = self.opts.max_steps;
        let me = &*self;
        let t0 = Instant::now();
        std::thread::scope(|s| {
            for _ in 0..workers {
                s.spawn(|| {
                    let pool = match crate::cli::thread_pool(Some(1)) {
                        Ok(p) => p,
                        Err(e) => {
                            // No pool: every remaining job fails with the reason.
                            loop {
                                let i = next.fetch_add(1, Ordering::SeqCst);
                                let Some(slot) = slots.get(i) else { break };
                                if let Ok(mut g) = slot.lock() {
                                    *g = Some(RunEnd::Ended(Err(e.clone())));
                                }
                            }
                            return;
                        }
                    };
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        let Some((key, run, bed)) = todo.get(i) else {
                            break;
                        };
                        let mut watch = RunWatch {
                            cancel: cancel.as_deref(),
                            max_steps,
                            polls: Cell::new(0),
                            over: Cell::new(false),
                        };
                        let end = if watch.stop() {
                            RunEnd::Cancelled
                        } else {
                            running.fetch_add(1, Ordering::SeqCst);
                            let res = run_watched(run, bed, &base_dir, &cache, &pool, &mut watch);
                            running.fetch_sub(1, Ordering::SeqCst);
                            match res {
                                Err(_) if watch.cancel_seen() => RunEnd::Cancelled,
                                r => RunEnd::Ended(r),
                            }
                        };
                        if let (RunEnd::Ended(r), Some(dir)) = (&end, &memo_dir)
                            && let Err(e) = persist(dir, key, r)
                            && let Ok(mut g) = memo_error.lock()
                        {
                            g.get_or_insert(e);
                        }
                        let ended = matches!(end, RunEnd::Ended(_));
                        if let Ok(mut g) = slots[i].lock() {
                            *g = Some(end);
                        }
                        if ended {
                            let d = done.fetch_add(1, Ordering::SeqCst) + 1;
                            me.report(d, running.load(Ordering::SeqCst));
                            if verbose {
                                eprintln!(
                                    "  dem run {d}/{} done ({:.1} s)",
                                    todo.len(),
                                    t0.elapsed().as_secs_f64()
                                );
                            }
                        }
                    }
                });
            }
        });
        self.runs_executed += done.into_inner();
        if let Some(e) = memo_error.into_inner().ok().flatten() {
            self.memo_error.get_or_insert(e);
        }
        slots
            .into_iter()
            .map(|m| {
                m.into_inner()
                    .ok()
                    .flatten()
                    .unwrap_or_else(|| RunEnd::Ended(Err("run did not finish".into())))
            })
            .collect()
    }
}

/// How one executed run ended.
enum RunEnd {
    /// With a result to keep: its summary, or why it failed.
    Ended(Result<Value, String>),
    /// Stopped or never started by the cancel flag.
    Cancelled,
}

/// The file of a memo key in the memo folder: two FNV-1a 64 hashes (plain and salted).
fn memo_file_name(key: &str) -> String {
    let a = fnv1a64(key.as_bytes());
    let mut salted = b"soilbin-memo:".to_vec();
    salted.extend_from_slice(key.as_bytes());
    format!("{a:016x}{:016x}.json", fnv1a64(&salted))
}

/// Write one run's result into the memo folder (a temporary file renamed into place, so a
/// reader never sees half a file), then note it in `executed.log`.
fn persist(dir: &Path, key: &str, res: &Result<Value, String>) -> Result<(), String> {
    let name = memo_file_name(key);
    let doc = match res {
        Ok(summary) => json!({"schema_version": 1, "key": key, "summary": summary}),
        Err(e) => json!({"schema_version": 1, "key": key, "error": e}),
    };
    let text = serde_json::to_string(&doc).map_err(|e| e.to_string())?;
    let tmp = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let path = dir.join(&name);
    let io = |p: &Path, e: std::io::Error| format!("cannot write {}: {e}", p.display());
    std::fs::write(&tmp, text).map_err(|e| io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| io(&path, e))?;
    let log = dir.join("executed.log");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log)
        .map_err(|e| io(&log, e))?;
    writeln!(f, "{name}").map_err(|e| io(&log, e))
}

/// What the on-disk memo folder holds: (results kept, runs executed into it), from its
/// files and `executed.log`. A run executed twice (its result was not found the second
/// time) shows as more executions than results.
pub fn memo_counts(dir: &Path) -> (usize, usize) {
    let kept = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .filter(|e| {
                    let n = e.file_name();
                    let n = n.to_string_lossy();
                    n.ends_with(".json") && !n.starts_with('.')
                })
                .count()
        })
        .unwrap_or(0);
    let executed = std::fs::read_to_string(dir.join("executed.log"))
        .map(|t| t.lines().filter(|l| !l.trim().is_empty()).count())
        .unwrap_or(0);
    (kept, executed)
}

/// The observer of one run of the simulator: the cancel flag and the step limit.
struct RunWatch<'a> {
    cancel: Option<&'a AtomicBool>,
    max_steps: Option<u64>,
    /// Cancellation polls seen (one every [`CANCEL_POLL_STEPS`] steps).
    polls: Cell<u64>,
    /// The step limit was passed.
    over: Cell<bool>,
}

impl RunWatch<'_> {
    fn cancel_seen(&self) -> bool {
        !self.over.get() && self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }

    fn stop(&self) -> bool {
        self.over.get() || self.cancel.is_some_and(|c| c.load(Ordering::Relaxed))
    }

    fn steps_taken(&self) -> u64 {
        self.polls.get() * CANCEL_POLL_STEPS
    }
}

impl Observer for RunWatch<'_> {
    fn progress(&mut self, _: &Progress) -> Control {
        if self.stop() {
            Control::Cancel
        } else {
            Control::Continue
        }
    }

    fn cancelled(&self) -> bool {
        self.polls.set(self.polls.get() + 1);
        if self.max_steps.is_some_and(|m| self.steps_taken() > m) {
            self.over.set(true);
        }
        self.stop()
    }
}

/// Parse both scenarios and form the memo key (canonical: the typed scenario's serialisation,
/// so field order and defaults never make two equal runs look different).
fn parse_pair(run: &Value, bed: &Value) -> Result<(String, Scenario, Scenario), String> {
    let rs: Scenario = serde_json::from_value(run.clone()).map_err(|e| format!("scenario: {e}"))?;
    let bs: Scenario = serde_json::from_value(bed.clone()).map_err(|e| format!("scenario: {e}"))?;
    crate::scenario::validate::validate(&rs).map_err(|e| format!("scenario: {e}"))?;
    let a = serde_json::to_string(&rs).map_err(|e| e.to_string())?;
    let b = bed_hash(&bs).unwrap_or_default();
    Ok((format!("{a}|bed:{b}"), rs, bs))
}

/// Run `run` on the settled bed of `bed` (from the cache or built now) inside `pool`; the
/// result's `summary`, or why it failed.
pub fn run_on_bed(
    run: &Scenario,
    bed: &Scenario,
    base_dir: &Path,
    cache_dir: &Path,
    pool: &rayon::ThreadPool,
) -> Result<Value, String> {
    let mut watch = RunWatch {
        cancel: None,
        max_steps: None,
        polls: Cell::new(0),
        over: Cell::new(false),
    };
    run_watched(run, bed, base_dir, cache_dir, pool, &mut watch)
}

/// [`run_on_bed`] under a watch (cancel flag, step limit) that sees the settling and the run.
fn run_watched(
    run: &Scenario,
    bed: &Scenario,
    base_dir: &Path,
    cache_dir: &Path,
    pool: &rayon::ThreadPool,
    watch: &mut RunWatch<'_>,
) -> Result<Value, String> {
    let (Some(hash), Some(def)) = (bed_hash(bed), bed_definition(bed)) else {
        return Err("the scenario has no generated bed".into());
    };
    let limit_error = |w: &RunWatch<'_>| {
        format!(
            "stopped after {} steps: a run may take at most {} steps, settling included",
            w.steps_taken(),
            w.max_steps.unwrap_or(0)
        )
    };
    let mut stopped: Option<Status> = None;
    let mut build = || -> Result<Option<crate::scenario::bed::BedSnapshot>, String> {
        match pool
            .install(|| generate_bed(bed, &mut *watch, 0.3))
            .map_err(|e| e.to_string())?
        {
            BedOutcome::Ready(b) => Ok(Some(*b)),
            BedOutcome::Stopped(s) => {
                stopped = Some(s);
                Ok(None)
            }
        }
    };
    let got = BedCache::new(cache_dir).get_or_build(&hash, &def, &bed.name, &mut build)??;
    let Some((snapshot, _cached)) = got else {
        return Err(match stopped {
            Some(Status::Unstable(r)) => format!("bed unstable: {r}"),
            _ if watch.over.get() => limit_error(watch),
            Some(Status::Cancelled) if watch.stop() => CANCELLED_ERROR.into(),
            _ => "bed settling stopped".into(),
        });
    };
    let built = crate::scenario::build::build_world_on_bed(run, base_dir, Some(&snapshot))
        .map_err(|e| e.to_string())?;
    let res = pool.install(|| runner::run(built, &mut *watch));
    match &res.status {
        Status::Unstable(r) => return Err(format!("unstable: {r}")),
        Status::Cancelled if watch.over.get() => return Err(limit_error(watch)),
        Status::Cancelled => return Err(CANCELLED_ERROR.into()),
        Status::Done => {}
    }
    let doc = result_json(
        &res,
        &Provenance {
            threads: 1,
            scenario: run.clone(),
            bed_hash: None,
            bed_from_cache: None,
        },
    );
    Ok(doc.get("summary").cloned().unwrap_or(Value::Null))
}

/// Set the condition on the base: depth (tool depth, or the cone's push depth deep enough for
/// the band), speed, offset angle.
pub fn apply_condition(doc: &mut Value, tool: ToolKind, c: &Condition) -> Result<(), String> {
    match tool {
        ToolKind::RollingTine | ToolKind::Blade => {
            let d = match c.depth {
                Depth::At { depth_m } => depth_m,
                Depth::Band { .. } => {
                    return Err("a travelling tool's data need a depth_m, not a band".into());
                }
            };
            set_path(doc, "tools.0.preset.depth_m", json!(d))?;
            if let Some(v) = c.speed_m_s {
                set_path(doc, "tools.0.preset.speed_m_s", json!(v))?;
            }
            if let Some(a) = c.offset_deg {
                set_path(doc, "tools.0.preset.offset_deg", json!(a))?;
            }
        }
        ToolKind::Cone => {
            // Deep enough for the reading the row takes: a band's bottom, or a depth's
            // nearest reading where that lies below it (0.07 m reads at 0.075 m).
            let needed = match c.depth {
                Depth::At { depth_m } => {
                    let nearest = (depth_m / CONE_READING_STEP_M).round() * CONE_READING_STEP_M;
                    depth_m.max(nearest)
                }
                Depth::Band { to_m, .. } => to_m,
            };
            let cur = doc
                .pointer("/tools/0/preset/cone/depth_m")
                .and_then(Value::as_f64)
                .unwrap_or(0.0);
            if needed > cur + 1e-12 {
                set_path(doc, "tools.0.preset.cone.depth_m", json!(needed))?;
            }
            if let Some(v) = c.speed_m_s {
                set_path(doc, "tools.0.preset.cone.push_speed_m_s", json!(v))?;
            }
        }
    }
    Ok(())
}

fn f64_at(doc: &Value, ptr: &str) -> Result<f64, String> {
    doc.pointer(ptr)
        .and_then(Value::as_f64)
        .ok_or_else(|| format!("the scenario has no number at {ptr}"))
}

/// Scale a numerical knob: the bin's width across travel (and periodic sides), the radius
/// range, or the travel over which forces are averaged (a longer travel lengthens the bin
/// by as much, unless its ends are periodic).
pub fn apply_numerics(doc: &mut Value, tool: ToolKind, n: NumericsChange) -> Result<(), String> {
    if !(n.factor.is_finite() && n.factor > 0.0) {
        return Err(format!("numerics factor {} must be > 0", n.factor));
    }
    match n.knob {
        NumericalKnob::BinWidth => {
            // Across travel (y); the cone's square bin in x and y.
            let axes: &[usize] = if tool == ToolKind::Cone {
                &[0, 1]
            } else {
                &[1]
            };
            for &k in axes {
                for sect in ["container", "periodic"] {
                    if doc.get(sect).is_some_and(|v| !v.is_null()) {
                        let lo = f64_at(doc, &format!("/{sect}/lo_m/{k}"))?;
                        let hi = f64_at(doc, &format!("/{sect}/hi_m/{k}"))?;
                        set_path(
                            doc,
                            &format!("{sect}.hi_m.{k}"),
                            json!(lo + n.factor * (hi - lo)),
                        )?;
                    }
                }
            }
        }
        NumericalKnob::ParticleSize => {
            let a = f64_at(doc, "/soil/packing/radius_m/min")?;
            let b = f64_at(doc, "/soil/packing/radius_m/max")?;
            set_path(doc, "soil.packing.radius_m.min", json!(a * n.factor))?;
            set_path(doc, "soil.packing.radius_m.max", json!(b * n.factor))?;
        }
        NumericalKnob::PassLength => {
            if tool == ToolKind::Cone {
                return Err("a cone has no pass length".into());
            }
            let t = f64_at(doc, "/tools/0/preset/travel_m")?;
            set_path(doc, "tools.0.preset.travel_m", json!(t * n.factor))?;
            // A longer travel needs a longer bin: the bin grows by the extra travel along
            // the travel direction (+x), so the tool ends as far from the end wall as the
            // base's does. Not with periodic ends, which need no room.
            let periodic_x = doc
                .pointer("/periodic/x")
                .and_then(Value::as_bool)
                .unwrap_or(false);
            let extra = t * (n.factor - 1.0);
            if extra > 0.0 && !periodic_x {
                for sect in ["container", "periodic"] {
                    if doc.get(sect).is_some_and(|v| !v.is_null()) {
                        let hi = f64_at(doc, &format!("/{sect}/hi_m/0"))?;
                        set_path(doc, &format!("{sect}.hi_m.0"), json!(hi + extra))?;
                    }
                }
            }
        }
    }
    Ok(())
}

/// The height of the bed's levelled top: the floor (container or periodic lo z) plus
/// `soil.packing.depth_m` [m].
pub fn bed_top_z(doc: &Value) -> Result<f64, String> {
    let floor = doc
        .pointer("/container/lo_m/2")
        .or_else(|| doc.pointer("/periodic/lo_m/2"))
        .and_then(Value::as_f64)
        .unwrap_or(0.0);
    Ok(floor + f64_at(doc, "/soil/packing/depth_m")?)
}

/// A number, or the error naming the field that is not a plain number.
fn plain(doc: &Value, ptr: &str) -> Result<f64, String> {
    doc.pointer(ptr).and_then(Value::as_f64).ok_or_else(|| {
        format!("{ptr} must be a plain number for this effect (a property field cannot be scaled)")
    })
}

/// Turn the effect's knob (effects.rs) on `doc` at the setting's magnitude. Magnitude 0 leaves
/// the scenario unchanged (the catalogue's "0 = absent").
///
/// - `depth_gradient` g [1/m]: soil kn, ks (and a parallel bond's kn_bar, ks_bar, sigma_bar,
///   tau_bar) become `linear_depth` fields with `per_m = g * value`, `surface_z` the bed's
///   levelled top.
/// - `rolling_resistance` mu_r: `contact.rolling_mu`.
/// - `tool_adhesion` c_a [Pa]: `tools.0.preset.material.adhesion_pa`, with the rupture gap
///   [`ADHESION_GAP_OF_MIN_RADIUS`] times the smallest radius.
/// - `cohesion` c [Pa]: parallel bonds sigma_bar = c cot(28 deg), tau_bar = c, per-bond
///   stiffness kn = ks = K^n (each bond's spring equals the ball stiffness, r_k = 1), the
///   base's radius multiplier (0.5 without bonds).
/// - `contact_damping` beta: critical dashpots with the base's ratios plus beta on both the
///   normal and the shear part (the catalogue's dashpot where the base has none).
/// - `rolling_slip` s: `tools.0.preset.slip` plus s (rolling tine only).
/// - `offset_angle` theta [deg]: `tools.0.preset.offset_deg` plus theta (a rolling tine's
///   gang angle, a blade's yaw).
pub fn apply_effect(doc: &mut Value, tool: ToolKind, e: EffectSetting) -> Result<(), String> {
    let m = e.magnitude;
    if !m.is_finite() {
        return Err(format!("{} magnitude {m} is not finite", e.name));
    }
    if m == 0.0 {
        return Ok(());
    }
    match e.name {
        EffectName::DepthGradient => {
            let top = bed_top_z(doc)?;
            let field = |x: f64| json!({"kind": "linear_depth", "at_surface": x, "per_m": m * x, "surface_z": top});
            for key in ["kn_n_m", "ks_n_m"] {
                let x = plain(doc, &format!("/soil/{key}"))?;
                set_path(doc, &format!("soil.{key}"), field(x))?;
            }
            if doc.pointer("/bonds/kind").and_then(Value::as_str) == Some("parallel") {
                for key in ["kn_pa_m", "ks_pa_m", "tensile_pa", "shear_pa"] {
                    let x = plain(doc, &format!("/bonds/{key}"))?;
                    set_path(doc, &format!("bonds.{key}"), field(x))?;
                }
            }
        }
        EffectName::RollingResistance => {
            if m < 0.0 {
                return Err("rolling_resistance must be >= 0".into());
            }
            let base = doc
                .pointer("/contact/rolling_mu")
                .and_then(Value::as_f64)
                .unwrap_or(0.0);
            ensure_object(doc, "contact");
            set_path(doc, "contact.rolling_mu", json!(base + m))?;
        }
        EffectName::ToolAdhesion => {
            if m < 0.0 {
                return Err("tool_adhesion must be >= 0".into());
            }
            if doc.pointer("/tools/0/preset/material").is_none() {
                set_path(
                    doc,
                    "tools.0.preset.material",
                    json!({"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}),
                )?;
            }
            let rmin = f64_at(doc, "/soil/packing/radius_m/min")?;
            set_path(doc, "tools.0.preset.material.adhesion_pa", json!(m))?;
            set_path(
                doc,
                "tools.0.preset.material.adhesion_gap_m",
                json!(ADHESION_GAP_OF_MIN_RADIUS * rmin),
            )?;
        }
        EffectName::Cohesion => {
            if m < 0.0 {
                return Err("cohesion must be >= 0".into());
            }
            // K^n, the series normal stiffness of two soil balls (each of stiffness kn).
            let kn = plain(doc, "/soil/kn_n_m")?;
            let k_series = crate::engine::contact::series(kn, kn);
            let lambda = doc
                .pointer("/bonds/radius_mult")
                .and_then(Value::as_f64)
                .unwrap_or(0.5);
            let cot = 1.0 / COHESION_PHI_DEG.to_radians().tan();
            set_path(
                doc,
                "bonds",
                json!({"kind": "parallel", "kn_pa_m": k_series, "ks_pa_m": k_series,
                       "tensile_pa": m * cot, "shear_pa": m, "radius_mult": lambda,
                       "stiffness_basis": "per_bond"}),
            )?;
        }
        EffectName::ContactDamping => {
            if m < 0.0 {
                return Err("contact_damping must be >= 0".into());
            }
            let (bn, bs) = match doc.pointer("/contact/dashpot/kind").and_then(Value::as_str) {
                Some("critical") => (
                    doc.pointer("/contact/dashpot/beta_n")
                        .and_then(Value::as_f64)
                        .unwrap_or(0.0),
                    doc.pointer("/contact/dashpot/beta_s")
                        .and_then(Value::as_f64)
                        .unwrap_or(0.0),
                ),
                None | Some("none") => (0.0, 0.0),
                Some(k) => {
                    return Err(format!(
                        "contact_damping needs critical (or no) dashpots, not `{k}`"
                    ));
                }
            };
            ensure_object(doc, "contact");
            set_path(
                doc,
                "contact.dashpot",
                json!({"kind": "critical", "beta_n": bn + m, "beta_s": bs + m}),
            )?;
        }
        EffectName::RollingSlip | EffectName::OffsetAngle => {
            let fits = match e.name {
                EffectName::RollingSlip => tool == ToolKind::RollingTine,
                _ => tool != ToolKind::Cone,
            };
            if !fits {
                let what = if e.name == EffectName::RollingSlip {
                    "a rolling tine"
                } else {
                    "a travelling tool (a rolling tine or a blade)"
                };
                return Err(format!("{} needs {what}", e.name));
            }
            let key = if e.name == EffectName::RollingSlip {
                "slip"
            } else {
                "offset_deg"
            };
            let base = doc
                .pointer(&format!("/tools/0/preset/{key}"))
                .and_then(Value::as_f64)
                .unwrap_or(0.0);
            set_path(doc, &format!("tools.0.preset.{key}"), json!(base + m))?;
        }
    }
    Ok(())
}

fn ensure_object(doc: &mut Value, key: &str) {
    if let Some(o) = doc.as_object_mut() {
        let slot = o.entry(key.to_string()).or_insert_with(|| json!({}));
        if !slot.is_object() {
            *slot = json!({});
        }
    }
}

/// The observables of a request from a run's summary. A cone index of a band is the mean of
/// the readings whose depth lies in the band (inclusive, 1 mm tolerance); of one depth, the
/// reading nearest it.
pub fn observed_from_summary(
    summary: &Value,
    c: &Condition,
    observables: &[Observable],
) -> Result<Observed, String> {
    let mut o = Observed::default();
    for &ob in observables {
        let v = match ob {
            Observable::Draft | Observable::Vertical | Observable::Lateral => {
                let key = ob.column();
                summary
                    .pointer(&format!("/{key}/mean"))
                    .and_then(Value::as_f64)
                    .ok_or_else(|| format!("the run gives no {key}"))?
            }
            Observable::ConeIndex => cone_in(summary, &c.depth)?,
        };
        o = o.with(ob, v);
    }
    Ok(o)
}

/// Whether the cone run of a row's condition takes a reading for it: `apply_condition` on
/// `base` sets the push, and [`reading_for`] looks among that push's readings as
/// [`cone_in`] does with the run's.
fn cone_reads(base: &Value, c: &Condition) -> bool {
    let mut doc = base.clone();
    if apply_condition(&mut doc, ToolKind::Cone, c).is_err() {
        return false;
    }
    let push = f64_at(&doc, "/tools/0/preset/cone/depth_m").unwrap_or(0.0);
    let readings: Vec<(f64, f64)> = cone_reading_depths(push)
        .into_iter()
        .map(|d| (d, 0.0))
        .collect();
    reading_for(&readings, &c.depth).is_some()
}

/// How far a reading's depth may miss a row's depth or band [m]: a millimetre.
const CONE_DEPTH_TOL_M: f64 = 1e-3;

/// The cone index [kPa] a row at `depth` takes from `readings` ((depth [m], kPa)): the mean of
/// those inside a band, or the nearest one within the readings' half-window of a depth.
fn reading_for(readings: &[(f64, f64)], depth: &Depth) -> Option<f64> {
    const TOL: f64 = CONE_DEPTH_TOL_M;
    match *depth {
        Depth::Band { from_m, to_m } => {
            let v: Vec<f64> = readings
                .iter()
                .filter(|(d, _)| *d >= from_m - TOL && *d <= to_m + TOL)
                .map(|x| x.1)
                .collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        }
        Depth::At { depth_m } => readings
            .iter()
            .min_by(|a, b| (a.0 - depth_m).abs().total_cmp(&(b.0 - depth_m).abs()))
            .filter(|(d, _)| (d - depth_m).abs() <= CONE_WINDOW_M + TOL)
            .map(|x| x.1),
    }
}

/// The cone index [kPa] of a depth or band from `summary.cone_index`.
pub fn cone_in(summary: &Value, depth: &Depth) -> Result<f64, String> {
    let list: Vec<(f64, f64)> = summary
        .get("cone_index")
        .and_then(Value::as_array)
        .ok_or("the run gives no cone_index")?
        .iter()
        .filter_map(|r| Some((r.get("depth_m")?.as_f64()?, r.get("kpa")?.as_f64()?)))
        .collect();
    if list.is_empty() {
        return Err("the run's cone_index is empty".into());
    }
    reading_for(&list, depth).ok_or_else(|| match *depth {
        Depth::Band { from_m, to_m } => format!("no cone-index reading in {from_m}-{to_m} m"),
        Depth::At { depth_m } => format!("no cone-index reading near {depth_m} m"),
    })
}

impl DemSimulator {
    /// Remember over what a tool run's forces were averaged (its summary's `draft_n.over`).
    fn note_window(&mut self, run: &Value, knob: bool, summary: &Value) {
        let Some(over) = summary.pointer("/draft_n/over").and_then(Value::as_str) else {
            return;
        };
        let pass_m = summary
            .get("pass_length_m")
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN);
        self.windows.insert(
            scenario_key(run),
            Window {
                over: over.to_string(),
                pass_m,
                knob,
            },
        );
    }

    /// The base's travel as a phrase.
    fn base_travel(&self) -> String {
        self.base
            .pointer("/tools/0/preset/travel_m")
            .and_then(Value::as_f64)
            .map_or("not set".to_string(), |t| format!("{t} m"))
    }
}

/// How a summary's `over` reads in a sentence.
fn window_words(over: &str) -> &'static str {
    match over {
        "whole_passes" => "over whole passes",
        "after_entry" => "over the travel after the first pass's start (no whole pass)",
        _ => "over the whole run",
    }
}

impl Simulator for DemSimulator {
    fn start_loop(&mut self) {
        self.windows.clear();
    }

    /// A travelling tool works at one depth and gives forces, a cone gives a cone index.
    fn check_data(&self, data: &MeasuredData) -> Option<String> {
        let travelling = matches!(self.tool, ToolKind::RollingTine | ToolKind::Blade);
        let tool = match self.tool {
            ToolKind::RollingTine => "a rolling tine",
            ToolKind::Blade => "a blade",
            ToolKind::Cone => "a cone penetrometer",
        };
        for o in data.observables() {
            let gives = if travelling {
                o != Observable::ConeIndex
            } else {
                o == Observable::ConeIndex
            };
            if !gives {
                return Some(format!(
                    "column `{}`: the base scenario's tool is {tool}, which does not measure it",
                    o.column()
                ));
            }
        }
        if travelling
            && let Some(r) = data
                .rows
                .iter()
                .find(|r| matches!(r.condition.depth, Depth::Band { .. }))
        {
            return Some(format!(
                "line {}: `depth_from_m`/`depth_to_m`: {tool} works at one depth; give `depth_m`",
                r.line
            ));
        }
        if !travelling
            && let Some(r) = data
                .rows
                .iter()
                .find(|r| !cone_reads(&self.base, &r.condition))
        {
            return Some(format!(
                "line {}: `{}`: {}: the cone gives readings every {} m from {} m, each over +- {} m, and none falls there",
                r.line,
                match r.condition.depth {
                    Depth::At { .. } => "depth_m",
                    Depth::Band { .. } => "depth_from_m`/`depth_to_m",
                },
                r.condition.depth,
                CONE_READING_STEP_M,
                CONE_READING_STEP_M,
                CONE_WINDOW_M
            ));
        }
        if !travelling && let Some(r) = data.rows.iter().find(|r| r.condition.offset_deg.is_some())
        {
            return Some(format!(
                "line {}: `offset_deg`: {tool} is pushed straight down and has no offset angle; drop the column",
                r.line
            ));
        }
        None
    }

    /// A knob run averaged over another kind of window than the base's run at its condition
    /// and seed (a pass-length knob that halves a one-pass travel leaves part of a pass,
    /// whose mean depends on where in the period it stops).
    fn not_comparable(&self, run: &RunRequest) -> Option<String> {
        let what = match (run.numerics, run.effect) {
            (Some(n), _) => format!("{} x{}", n.knob.as_str(), n.factor),
            (None, Some(e)) => format!("{} = {}", e.name, e.magnitude),
            (None, None) => return None,
        };
        let window = |r: &RunRequest| {
            let (doc, _) = self.scenarios_for(r).ok()?;
            self.windows.get(&scenario_key(&doc))
        };
        let changed = window(run)?;
        let base = window(&RunRequest {
            numerics: None,
            effect: None,
            ..run.clone()
        })?;
        (changed.over != base.over).then(|| {
            format!(
                "{what}: this run's forces are averaged {} while the base's travel of {} \
                 averages {} (a pass is {:.3} m): not the same measure",
                window_words(&changed.over),
                self.base_travel(),
                window_words(&base.over),
                changed.pass_m
            )
        })
    }

    fn notes(&self) -> Vec<String> {
        let runs: Vec<&Window> = self.windows.values().filter(|w| !w.knob).collect();
        let short: Vec<f64> = runs
            .iter()
            .filter(|w| w.over != "whole_passes")
            .map(|w| w.pass_m)
            .collect();
        if short.is_empty() {
            return Vec::new();
        }
        let longest = short.iter().copied().fold(f64::NAN, f64::max);
        let travel = self.base_travel();
        vec![format!(
            "{} of {} runs (the numerical checks' halved and doubled knobs aside) ended before \
             completing one whole pass, so their forces are means over the travel after the \
             first pass's start (or over the whole run): such a mean depends on where in the \
             tool's period the run stops, and an effect that changes the pass (rolling slip, \
             offset) moves it for that reason alone. Give the tool a travel of at least one \
             pass (tools.0.preset.travel_m is {travel}; the longest pass among those runs was \
             {longest:.3} m)",
            short.len(),
            runs.len()
        )]
    }

    fn simulate(&mut self, runs: &[RunRequest]) -> Vec<Result<Observed, String>> {
        let mut jobs = Vec::with_capacity(runs.len());
        let mut pre: Vec<Option<String>> = Vec::with_capacity(runs.len());
        for r in runs {
            match self.scenarios_for(r) {
                Ok(p) => {
                    jobs.push(p);
                    pre.push(None);
                }
                Err(e) => {
                    jobs.push((Value::Null, Value::Null));
                    pre.push(Some(e));
                }
            }
        }
        let valid: Vec<usize> = (0..runs.len()).filter(|&i| pre[i].is_none()).collect();
        let sub: Vec<(Value, Value)> = valid.iter().map(|&i| jobs[i].clone()).collect();
        let mut res = self.run_scenarios(&sub).into_iter();
        let mut summaries: Vec<Option<Result<Value, String>>> = vec![None; runs.len()];
        for &i in &valid {
            summaries[i] = res.next();
            if let Some(Ok(summary)) = &summaries[i] {
                self.note_window(&jobs[i].0, runs[i].numerics.is_some(), summary);
            }
        }
        runs.iter()
            .zip(summaries)
            .zip(pre)
            .map(|((r, s), p)| match (p, s) {
                (Some(e), _) => Err(e),
                (None, Some(Ok(summary))) => {
                    observed_from_summary(&summary, &r.condition, &r.observables)
                }
                (None, Some(Err(e))) => Err(e),
                (None, None) => Err("internal: no result".into()),
            })
            .collect()
    }

    fn supports(&self, effect: EffectName) -> bool {
        match effect {
            EffectName::RollingSlip => self.tool == ToolKind::RollingTine,
            EffectName::OffsetAngle => self.tool != ToolKind::Cone,
            EffectName::DepthGradient => {
                self.base
                    .pointer("/soil/kn_n_m")
                    .is_some_and(Value::is_number)
                    && self
                        .base
                        .pointer("/soil/ks_n_m")
                        .is_some_and(Value::is_number)
            }
            EffectName::Cohesion => self
                .base
                .pointer("/soil/kn_n_m")
                .is_some_and(Value::is_number),
            _ => true,
        }
    }

    fn numerical_knobs(&self) -> Vec<NumericalKnob> {
        let all = match self.tool {
            ToolKind::Cone => vec![NumericalKnob::BinWidth, NumericalKnob::ParticleSize],
            _ => {
                let mut v = vec![NumericalKnob::BinWidth, NumericalKnob::ParticleSize];
                // The travel sets the run's length only when `run` states neither a
                // duration nor a step count.
                let run_fixed = ["/run/duration_s", "/run/steps"]
                    .iter()
                    .any(|p| self.base.pointer(p).is_some_and(|v| !v.is_null()));
                if !run_fixed
                    && self
                        .base
                        .pointer("/tools/0/preset/travel_m")
                        .is_some_and(Value::is_number)
                {
                    v.push(NumericalKnob::PassLength);
                }
                v
            }
        };
        match &self.opts.knobs {
            Some(k) => all.into_iter().filter(|x| k.contains(x)).collect(),
            None => all,
        }
    }

    fn progress(&mut self, p: &LoopProgress) {
        self.announce(p.stage.as_str(), p.message);
        if self.opts.verbose {
            eprintln!(
                "[loop] {}: {} runs ({} done so far): {}",
                p.stage.as_str(),
                p.batch,
                p.runs_done,
                p.message
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Value {
        json!({"name": "t", "seed": 1,
            "soil": {"packing": {"kind": "bed", "radius_m": {"min": 0.005, "max": 0.008}, "depth_m": 0.06},
                     "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
            "bonds": {"kind": "parallel", "kn_pa_m": 1e3, "ks_pa_m": 1e3, "tensile_pa": 3761, "shear_pa": 2000},
            "contact": {"dashpot": {"kind": "critical", "beta_n": 0.3}},
            "container": {"lo_m": [0, 0, 0.01], "hi_m": [0.25, 0.1, 0.3],
                          "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}},
            "tools": [{"name": "b", "preset": {"kind": "blade", "depth_m": 0.03, "speed_m_s": 0.5, "travel_m": 0.08}}],
            "run": {}})
    }

    /// Bug: data a tool cannot give (a cone index for a blade, a depth band for a travelling
    /// tool) were found out only when the first baseline run finished, after its bed was
    /// built; they are now refused before any run, naming the column or line.
    #[test]
    fn data_the_tool_cannot_give_are_refused_before_any_run() {
        let dir = std::env::temp_dir().join(format!("soilbin-check-data-{}", std::process::id()));
        let sim = DemSimulator::new(base(), Path::new("."), DemOptions::new(&dir)).unwrap();
        let side = |cols: &str| {
            format!(
                r#"{{"tool": "blade", "soil": "test", "source": "test", "units": {{{cols}}},
                "sd": {{}}}}"#
            )
        };
        let data = |csv: &str, units: &str| {
            crate::study::measured::parse("d.csv", csv, "d.json", &side(units)).unwrap()
        };
        let cone = data(
            "depth_m,cone_index_kpa\n0.02,400\n",
            r#""depth_m": "m", "cone_index_kpa": "kPa""#,
        );
        let e = sim.check_data(&cone).expect("a blade gives no cone index");
        assert!(e.contains("`cone_index_kpa`"), "{e}");
        let band = data(
            "depth_from_m,depth_to_m,draft_n\n0.01,0.02,3\n",
            r#""depth_from_m": "m", "depth_to_m": "m", "draft_n": "N""#,
        );
        let e = sim.check_data(&band).expect("a blade works at one depth");
        assert!(e.contains("line 2") && e.contains("depth_m"), "{e}");
        let ok = data(
            "depth_m,draft_n\n0.02,3\n",
            r#""depth_m": "m", "draft_n": "N""#,
        );
        assert_eq!(sim.check_data(&ok), None);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// The base with one effect applied for a blade.
    fn with_effect(name: EffectName, magnitude: f64) -> Value {
        let mut d = base();
        apply_effect(&mut d, ToolKind::Blade, EffectSetting { name, magnitude }).unwrap();
        d
    }

    /// Bug: the cohesion effect's bonds were given kn_bar A = kn, the stiffness of one ball,
    /// twice the series contact spring K^n = kn / 2 that physics.md's kn_bar = ks_bar =
    /// r_k K^n / A (r_k = 1) asks for.
    #[test]
    fn cohesion_bonds_are_as_stiff_as_the_series_contact_spring() {
        let d = with_effect(EffectName::Cohesion, 2000.0);
        let b = &d["bonds"];
        // Two balls of kn = 1e4 N/m in series: K^n = 5e3 N/m per bond (read per bond and
        // the strengths: `knobs_set_the_documented_fields`).
        assert_eq!(b["kn_pa_m"].as_f64(), Some(5e3));
        assert_eq!(b["ks_pa_m"].as_f64(), Some(5e3));
        assert_eq!(b["shear_pa"].as_f64(), Some(2000.0));
    }

    #[test]
    fn knobs_set_the_documented_fields() {
        let d = with_effect(EffectName::DepthGradient, 4.0);
        assert_eq!(d["soil"]["kn_n_m"]["per_m"], json!(4e4));
        assert!((d["soil"]["kn_n_m"]["surface_z"].as_f64().unwrap() - 0.07).abs() < 1e-12);
        assert_eq!(d["bonds"]["tensile_pa"]["kind"], json!("linear_depth"));
        let s: Scenario = serde_json::from_value(d).unwrap();
        assert!(crate::scenario::validate::validate(&s).is_ok());

        let d = with_effect(EffectName::ContactDamping, 0.2);
        assert!((d["contact"]["dashpot"]["beta_n"].as_f64().unwrap() - 0.5).abs() < 1e-12);
        assert!((d["contact"]["dashpot"]["beta_s"].as_f64().unwrap() - 0.2).abs() < 1e-12);

        let d = with_effect(EffectName::Cohesion, 2000.0);
        assert!((d["bonds"]["tensile_pa"].as_f64().unwrap() - 3761.4).abs() < 1.0);
        assert_eq!(d["bonds"]["stiffness_basis"], json!("per_bond"));

        let d = with_effect(EffectName::ToolAdhesion, 3000.0);
        assert_eq!(
            d["tools"][0]["preset"]["material"]["adhesion_pa"],
            json!(3000.0)
        );
        let s: Scenario = serde_json::from_value(d).unwrap();
        assert!(crate::scenario::validate::validate(&s).is_ok());

        let mut d = base();
        assert!(
            apply_effect(
                &mut d,
                ToolKind::Blade,
                EffectSetting {
                    name: EffectName::RollingSlip,
                    magnitude: 0.1
                }
            )
            .is_err()
        );
        let mut d = base();
        apply_numerics(
            &mut d,
            ToolKind::Blade,
            NumericsChange {
                knob: NumericalKnob::BinWidth,
                factor: 2.0,
            },
        )
        .unwrap();
        assert!((d["container"]["hi_m"][1].as_f64().unwrap() - 0.2).abs() < 1e-12);
    }

    /// The pass-length knob doubled a tine's travel inside the base's bin, so the doubled
    /// run drove into the end wall (examples/tine-small.json: 1.0 m of travel in a 0.9 m
    /// bin); the bin now grows by the extra travel, and a halved travel keeps the base's bin.
    #[test]
    fn pass_length_knob_lengthens_the_bin_with_the_travel() {
        let doc = || {
            json!({"container": {"lo_m": [0, 0, 0], "hi_m": [0.9, 0.3, 0.5]},
                   "tools": [{"name": "t", "preset": {"kind": "rolling_tine", "travel_m": 0.5}}]})
        };
        let knob = |factor| NumericsChange {
            knob: NumericalKnob::PassLength,
            factor,
        };
        let mut d = doc();
        apply_numerics(&mut d, ToolKind::RollingTine, knob(2.0)).unwrap();
        assert_eq!(d["tools"][0]["preset"]["travel_m"], json!(1.0));
        assert!((d["container"]["hi_m"][0].as_f64().unwrap() - 1.4).abs() < 1e-12);
        assert_eq!(d["container"]["hi_m"][1], json!(0.3));
        let mut d = doc();
        apply_numerics(&mut d, ToolKind::RollingTine, knob(0.5)).unwrap();
        assert_eq!(d["tools"][0]["preset"]["travel_m"], json!(0.25));
        assert_eq!(d["container"]["hi_m"][0], json!(0.9));
        // Periodic ends need no room; periodic sides alone move with the container.
        let mut d = doc();
        d["periodic"] = json!({"x": true, "lo_m": [0, 0, 0], "hi_m": [0.9, 0.3, 0.5]});
        apply_numerics(&mut d, ToolKind::RollingTine, knob(2.0)).unwrap();
        assert_eq!(d["container"]["hi_m"][0], json!(0.9));
        let mut d = doc();
        d["periodic"] = json!({"y": true, "lo_m": [0, 0, 0], "hi_m": [0.9, 0.3, 0.5]});
        apply_numerics(&mut d, ToolKind::Blade, knob(2.0)).unwrap();
        assert!((d["periodic"]["hi_m"][0].as_f64().unwrap() - 1.4).abs() < 1e-12);
        assert!((d["container"]["hi_m"][0].as_f64().unwrap() - 1.4).abs() < 1e-12);
    }

    /// The catalogue once stated omega = (1 + s) V / r* while the preset turns the hub at
    /// (1 - slip) V / r*: the text must state the sign the runs apply.
    #[test]
    fn rolling_slip_catalogue_states_the_sign_the_preset_applies() {
        use crate::scenario::presets::{Placement, ToolPreset};
        let doc = json!({"tools": [{"name": "aerway", "preset": {"kind": "rolling_tine",
            "depth_m": 0.1, "speed_m_s": 0.4}}]});
        let omega = |d: &Value| {
            let p: ToolPreset = serde_json::from_value(d["tools"][0]["preset"].clone()).unwrap();
            let at = Placement {
                surface_z: 0.4,
                bin_lo: [0.0, 0.0],
                bin_hi: [2.0, 0.4],
                periodic_x: false,
            };
            p.place(&at, 0.05).motion.angular_velocity.length()
        };
        let mut slipped = doc.clone();
        apply_effect(
            &mut slipped,
            ToolKind::RollingTine,
            EffectSetting {
                name: EffectName::RollingSlip,
                magnitude: 0.1,
            },
        )
        .unwrap();
        let ratio = omega(&slipped) / omega(&doc);
        assert!((ratio - 0.9).abs() < 1e-12, "omega ratio {ratio}");
        let e = EffectName::RollingSlip.effect();
        assert!(e.model.contains("(1 - s)"), "{}", e.model);
    }

    #[test]
    fn cone_bands_average_the_readings_inside() {
        let s = json!({"cone_index": [{"depth_m": 0.0, "kpa": 10.0}, {"depth_m": 0.025, "kpa": 20.0},
                                      {"depth_m": 0.05, "kpa": 40.0}, {"depth_m": 0.075, "kpa": 80.0}]});
        let b = cone_in(
            &s,
            &Depth::Band {
                from_m: 0.025,
                to_m: 0.05,
            },
        )
        .unwrap();
        assert!((b - 30.0).abs() < 1e-12);
        assert_eq!(cone_in(&s, &Depth::At { depth_m: 0.05 }).unwrap(), 40.0);
        assert!(cone_in(&s, &Depth::At { depth_m: 0.3 }).is_err());
        assert!(cone_in(&json!({}), &Depth::At { depth_m: 0.0 }).is_err());
    }
}
