//! The worker pool: each worker takes the next job from the fair queue, runs it on its own
//! rayon pool through the same code path as `soilbin run`, and records how it ended. A job
//! that panics, goes unstable or cannot write its files fails with its reason; the worker
//! and the server go on.

use super::Shared;
use super::events::JobEvent;
use super::job::{Job, JobKind, JobState, LiveProgress, now_ms};
use super::store::Finish;
use crate::runner::{Control, Observer, Progress, Stage, Status};
use crate::scenario::Scenario;
use crate::study::sweep::{self, SweepRun, SweepSpec};
use crate::study::{ExecOptions, Executed, execute_scenario};
use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Where a calibration or loop job stands, for [`ExecEnv::study_progress`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StudyProgress<'a> {
    /// A loop stage (`adequacy`, `baseline`, `signatures`, `fit`, `rerun`) or `calibration`.
    pub stage: &'static str,
    /// What is happening, in words.
    pub message: &'a str,
    /// Distinct DEM runs done (in this dispatch or earlier ones).
    pub runs_done: usize,
    /// DEM runs the study is estimated to take (exact for a calibration).
    pub runs_total: usize,
    /// DEM runs this dispatch executed.
    pub runs_executed: usize,
}

/// A receiver of [`StudyProgress`], called from the threads that run the DEM runs.
pub type StudyProgressFn = Arc<dyn Fn(&StudyProgress<'_>) + Send + Sync>;

/// What a job runs with, besides itself.
pub struct ExecEnv<'a> {
    /// The job's result folder.
    pub out_dir: PathBuf,
    /// Where relative paths in scenarios resolve (the data directory's `inputs/`).
    pub inputs: PathBuf,
    /// The bed cache (the data directory's `cache/`).
    pub cache_dir: PathBuf,
    /// The worker's threads.
    pub pool: &'a rayon::ThreadPool,
    /// The job's cancel flag (set by `DELETE`): a study's DEM runs poll it themselves.
    pub cancel: Arc<AtomicBool>,
    /// Where a study job reports its progress (None: nowhere).
    pub study_progress: Option<StudyProgressFn>,
    /// New DEM runs one dispatch of a study may execute (None or 0: the pool's threads).
    pub max_new_runs: Option<usize>,
    /// Steps one DEM run of a study may take, settling included (None: no limit).
    pub max_steps: Option<u64>,
}

/// What one dispatch of a job achieved.
#[derive(Clone, Debug)]
pub enum JobStep {
    /// The job has ended (a run, a sweep's last sub-run and its combined result, or a study
    /// that wrote its files).
    Finished(Executed),
    /// One sub-run of a sweep (or a batch of a study's DEM runs) is done and more remain: the
    /// job goes back to the queue, so that its runs interleave fairly with other owners'
    /// work.
    More {
        /// Sub-runs (a study's DEM runs) done so far.
        done: usize,
        /// Sub-runs in all (for a loop, an estimate).
        total: usize,
    },
}

/// Runs one dispatch of a job: the real one is [`execute_job`]; tests put in others (one that
/// panics).
pub type Executor = Arc<
    dyn Fn(&Job, &ExecEnv<'_>, &mut (dyn Observer + Send)) -> Result<JobStep, String> + Send + Sync,
>;

/// The job kinds this version can run. A kind the API names but this list lacks is refused
/// at submission (422, `allowed` lists these).
pub fn runnable_kinds() -> &'static [JobKind] {
    &JobKind::ALL
}

/// Run one dispatch of a job: the one place where each job kind is dispatched. A run runs
/// whole; a sweep runs its next unfinished sub-run (sub-runs finished before a restart are
/// kept), and after the last one writes the combined result; a calibration or a loop runs
/// from the top on its memo with a budget of new DEM runs ([`super::study_jobs`]).
pub fn execute_job(
    job: &Job,
    env: &ExecEnv<'_>,
    obs: &mut (dyn Observer + Send),
) -> Result<JobStep, String> {
    match job.kind {
        JobKind::Run => {
            let sc = run_scenario(job)?;
            execute_scenario(
                &sc,
                &env.inputs,
                &env.out_dir,
                env.pool,
                obs,
                &ExecOptions {
                    cache_dir: Some(env.cache_dir.clone()),
                },
            )
            .map(JobStep::Finished)
        }
        JobKind::Sweep => sweep_step(job, env, obs),
        JobKind::Calibration | JobKind::Loop => super::study_jobs::study_step(job, env),
    }
}

/// A sweep job's spec and its expanded runs (the job's seed, if given, is the base seed).
pub fn sweep_runs(job: &Job, inputs: &Path) -> Result<(SweepSpec, Vec<SweepRun>), String> {
    let spec: SweepSpec = serde_json::from_value(job.spec["sweep"].clone())
        .map_err(|e| format!("the stored sweep no longer parses: {e}"))?;
    let mut base = sweep::base_document(&spec, inputs)?;
    if let Some(seed) = job.spec.get("seed").and_then(|s| s.as_u64())
        && let Some(o) = base.as_object_mut()
    {
        o.insert("seed".into(), seed.into());
    }
    let runs = sweep::expand(&spec, &base)?;
    Ok((spec, runs))
}

/// The result of a finished sub-run, if it finished (done or unstable) with this scenario.
fn finished_sub_run(dir: &Path, run: &SweepRun) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("result.json")).ok()?;
    let doc: serde_json::Value = serde_json::from_str(&text).ok()?;
    let ended = matches!(doc["status"].as_str(), Some("done" | "unstable"));
    let same = doc["provenance"]["seed"].as_u64() == Some(run.scenario.seed);
    (ended && same).then_some(doc)
}

fn sweep_step(
    job: &Job,
    env: &ExecEnv<'_>,
    obs: &mut (dyn Observer + Send),
) -> Result<JobStep, String> {
    let (spec, runs) = sweep_runs(job, &env.inputs)?;
    let n = runs.len();
    let dirs: Vec<PathBuf> = runs
        .iter()
        .map(|r| sweep::run_dir(&env.out_dir, r, spec.replicates))
        .collect();
    let next = (0..n).find(|&k| finished_sub_run(&dirs[k], &runs[k]).is_none());
    if let Some(k) = next {
        let mut sub = crate::study::sweep::SubRunProgress { inner: obs, k, n };
        let ex = execute_scenario(
            &runs[k].scenario,
            &env.inputs,
            &dirs[k],
            env.pool,
            &mut sub,
            &ExecOptions {
                cache_dir: Some(env.cache_dir.clone()),
            },
        )?;
        if ex.status == Status::Cancelled {
            return Ok(JobStep::Finished(ex));
        }
        if k + 1 < n {
            return Ok(JobStep::More {
                done: k + 1,
                total: n,
            });
        }
    }
    let docs: Vec<serde_json::Value> = (0..n)
        .map(|k| {
            finished_sub_run(&dirs[k], &runs[k])
                .ok_or_else(|| format!("sub-run {k} left no result in {}", dirs[k].display()))
        })
        .collect::<Result<_, _>>()?;
    let wall: f64 = docs
        .iter()
        .filter_map(|d| d["summary"]["wall_time_s"].as_f64())
        .sum();
    let doc = sweep::combine(&spec, &runs, &docs, wall);
    crate::output::write_result(&env.out_dir, &doc)
        .map_err(|e| format!("cannot write {}: {e}", env.out_dir.display()))?;
    crate::output::sweep_plots::write_sweep_plots(&env.out_dir.join("plots"), &doc)
        .map_err(|e| format!("cannot write the sweep's plots: {e}"))?;
    let status = match runs.iter().zip(&docs).find(|(_, d)| d["status"] != "done") {
        None => Status::Done,
        Some((r, d)) => Status::Unstable(format!(
            "point {}: {}",
            r.point,
            d["reason"].as_str().unwrap_or("unstable")
        )),
    };
    Ok(JobStep::Finished(Executed {
        status,
        doc,
        notes: Vec::new(),
    }))
}

/// The scenario of a `run` job, with the job's seed applied.
pub fn run_scenario(job: &Job) -> Result<Scenario, String> {
    let mut sc: Scenario = serde_json::from_value(job.spec["scenario"].clone())
        .map_err(|e| format!("the stored scenario no longer parses: {e}"))?;
    if let Some(seed) = job.spec.get("seed").and_then(|s| s.as_u64()) {
        sc.seed = seed;
    }
    Ok(sc)
}

/// The message of a caught panic.
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// Bytes under `dir` (files only, links not followed).
pub fn dir_size(dir: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let Ok(m) = e.metadata() else { continue };
            if m.is_dir() {
                stack.push(e.path());
            } else if m.is_file() {
                total += m.len();
            }
        }
    }
    total
}

/// Watches a job's run: live progress to the API and the event stream, cancellation, and
/// the run-length and disk limits.
struct JobObserver<'a> {
    shared: &'a Shared,
    job: &'a Job,
    out_dir: &'a Path,
    cancel: Arc<AtomicBool>,
    /// Cancellation polls seen (one every `runner::CANCEL_POLL_STEPS` steps).
    polls: Cell<u64>,
    /// Why the service stopped the run (a limit), if it did.
    stop: Cell<Option<&'static str>>,
    settle_steps: u64,
    last_disk_check: Instant,
    disk_base: u64,
    id_text: String,
}

impl JobObserver<'_> {
    fn steps_taken(&self) -> u64 {
        self.polls.get() * crate::runner::CANCEL_POLL_STEPS
    }
}

impl Observer for JobObserver<'_> {
    fn progress(&mut self, p: &Progress) -> Control {
        let (stage, total_steps) = match p.stage {
            Stage::Settle => {
                self.settle_steps = p.step;
                ("settle", p.step)
            }
            Stage::Run => ("run", self.settle_steps + p.step),
        };
        let eta_s = (p.fraction > 1e-9).then(|| p.elapsed_s * (1.0 - p.fraction) / p.fraction);
        let live = LiveProgress {
            stage,
            step: p.step,
            time_s: p.time_s,
            percent: (100.0 * p.fraction).clamp(0.0, 100.0),
            eta_s,
            draft_n: p.draft_n,
            vertical_n: p.vertical_n,
            lateral_n: p.lateral_n,
            bonds_broken: p.bonds_broken,
            ke_j: p.ke_j,
            runs: None,
            message: None,
        };
        let mut pj = live.to_json();
        self.shared.set_progress(self.job.id, live);
        let id = &self.id_text;
        if let Some(o) = pj.as_object_mut() {
            o.insert("id".into(), id.clone().into());
        }
        self.shared
            .hub
            .publish(self.job.id, JobEvent::new("progress", &pj));
        if p.stage == Stage::Run {
            self.shared.hub.publish(
                self.job.id,
                JobEvent::new(
                    "forces",
                    &serde_json::json!({
                        "id": id,
                        // `t_s` as in timeseries.csv (`time_s` kept for existing clients).
                        "t_s": super::job::finite(p.time_s),
                        "time_s": super::job::finite(p.time_s),
                        "draft_n": super::job::finite(p.draft_n),
                        "vertical_n": super::job::finite(p.vertical_n),
                        "lateral_n": super::job::finite(p.lateral_n),
                        "bonds_broken": p.bonds_broken,
                    }),
                ),
            );
        }
        if self.cancel.load(Ordering::Relaxed) || self.stop.get().is_some() {
            return Control::Cancel;
        }
        if total_steps > self.shared.config.limits.max_steps {
            self.stop.set(Some("steps"));
            return Control::Cancel;
        }
        if self.last_disk_check.elapsed() > Duration::from_secs(2) {
            self.last_disk_check = Instant::now();
            let used = self.disk_base + dir_size(self.out_dir);
            if used > self.shared.config.limits.max_disk_per_owner_bytes {
                self.stop.set(Some("disk"));
                return Control::Cancel;
            }
        }
        Control::Continue
    }

    fn cancelled(&self) -> bool {
        self.polls.set(self.polls.get() + 1);
        if self.steps_taken() > self.shared.config.limits.max_steps {
            self.stop.set(Some("steps"));
        }
        self.cancel.load(Ordering::Relaxed) || self.stop.get().is_some()
    }
}

/// A study job's progress to the API and the event stream: runs done of estimated, the
/// percent, an ETA from the time since the job first started, and the stage's message.
fn study_progress(shared: Arc<Shared>, job: &Job) -> StudyProgressFn {
    let id = job.id;
    let started = job.started_ms.unwrap_or_else(now_ms);
    Arc::new(move |p: &StudyProgress<'_>| {
        let total = p.runs_total.max(1);
        let fraction = (p.runs_done as f64 / total as f64).min(0.999);
        let elapsed_s = (now_ms() - started).max(0) as f64 / 1000.0;
        let eta_s = (p.runs_done > 0)
            .then(|| elapsed_s / p.runs_done as f64 * total.saturating_sub(p.runs_done) as f64);
        // A study has no simulated time or tool forces of its own: those are null.
        let live = LiveProgress {
            stage: p.stage,
            step: p.runs_done as u64,
            time_s: f64::NAN,
            percent: 100.0 * fraction,
            eta_s,
            draft_n: f64::NAN,
            vertical_n: f64::NAN,
            lateral_n: f64::NAN,
            bonds_broken: 0,
            ke_j: f64::NAN,
            runs: Some((p.runs_done, p.runs_total)),
            message: Some(p.message.to_string()),
        };
        let mut pj = live.to_json();
        shared.set_progress(id, live);
        if let Some(o) = pj.as_object_mut() {
            o.insert("id".into(), id.to_string().into());
            o.insert("runs_executed".into(), p.runs_executed.into());
        }
        shared.hub.publish(id, JobEvent::new("progress", &pj));
    })
}

/// One worker: take jobs until the service shuts down.
pub fn worker_loop(shared: Arc<Shared>, pool: rayon::ThreadPool) {
    while let Some(taken) = shared.next_job() {
        run_one(&shared, &pool, taken);
    }
}

fn run_one(shared: &Arc<Shared>, pool: &rayon::ThreadPool, taken: crate::service::Taken) {
    let (id, dispatch) = (taken.id, taken.dispatch);
    let cancel = taken.cancel.clone();
    let started = now_ms();
    let job = match shared.store.get(id) {
        Ok(Some(j)) => j,
        Ok(None) => {
            shared.end_live(id);
            return;
        }
        Err(e) => {
            // Back on the queue after a pause: a store error must not lose the job.
            eprintln!("soilbin serve: job {id}: cannot read it, queued again: {e}");
            shared.end_live(id);
            shared.requeue_after_store_error(&taken.owner, taken.seq, id);
            return;
        }
    };
    let mut job = job;
    // A sweep or study back for its next step keeps the time it first started.
    let started = job
        .started_ms
        .filter(|_| job.kind != JobKind::Run)
        .unwrap_or(started);
    match job.state {
        JobState::Queued => match shared.store.mark_running(id, started, dispatch) {
            Ok(true) => {
                job.state = JobState::Running;
                job.started_ms = Some(started);
                shared.publish_state(&job);
                if job.requeued > 0 && job.kind == JobKind::Run {
                    // A run cut short by a stop of the server: its partial files are stale.
                    // (A sweep keeps the sub-runs it finished.)
                    let _ = std::fs::remove_dir_all(shared.job_dir(id));
                }
            }
            Ok(false) => {
                // Cancelled between the queue and the worker.
                shared.end_live(id);
                return;
            }
            Err(e) => {
                eprintln!("soilbin serve: job {id}: cannot mark it running: {e}");
                shared.end_live(id);
                shared.requeue_after_store_error(&job.owner, job.seq, job.id);
                return;
            }
        },
        // The next sub-run of a sweep that is under way (stored as waiting failed).
        JobState::Running => {}
        // Ended (cancelled) while it waited for its next turn.
        _ => {
            shared.end_live(id);
            return;
        }
    }
    let out_dir = shared.job_dir(id);
    let env = ExecEnv {
        out_dir: out_dir.clone(),
        inputs: shared.inputs_dir(),
        cache_dir: shared.cache_dir(),
        pool,
        cancel: cancel.clone(),
        study_progress: Some(study_progress(shared.clone(), &job)),
        max_new_runs: shared.config.runs_per_dispatch,
        max_steps: Some(shared.config.limits.max_steps),
    };
    let disk_base = shared.store.disk_used(&job.owner).unwrap_or(0);
    let mut obs = JobObserver {
        shared,
        job: &job,
        out_dir: &out_dir,
        cancel: cancel.clone(),
        polls: Cell::new(0),
        stop: Cell::new(None),
        settle_steps: 0,
        last_disk_check: Instant::now(),
        disk_base,
        id_text: id.to_string(),
    };
    let exec = shared.executor.clone();
    let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| exec(&job, &env, &mut obs)));
    let mut limit_hit = obs.stop.get();
    let limits = &shared.config.limits;
    // A study's batches write no steps through the observer: its disk is checked between
    // its steps, as a run's is during its steps.
    if limit_hit.is_none()
        && matches!(res, Ok(Ok(JobStep::More { .. })))
        && disk_base + dir_size(&out_dir) > limits.max_disk_per_owner_bytes
    {
        limit_hit = Some("disk");
    }
    let (state, summary, reason, note) = match res {
        Err(p) => (
            JobState::Failed,
            None,
            Some(format!("the run panicked: {}", panic_message(p.as_ref()))),
            None,
        ),
        Ok(Err(e)) => (JobState::Failed, None, Some(e), None),
        Ok(Ok(JobStep::More { done, total })) => match limit_hit {
            None => {
                shared.continue_later(&job, done, total);
                return;
            }
            Some(why) => (
                JobState::Failed,
                None,
                Some(format!(
                    "the {} was stopped after {done} of {total} {}: {}",
                    job.kind.as_str(),
                    if job.kind == JobKind::Sweep {
                        "sub-runs"
                    } else {
                        "runs"
                    },
                    if why == "disk" {
                        format!(
                            "its owner's results passed the disk limit of {} MB (--max-disk-per-owner-mb)",
                            limits.max_disk_per_owner_bytes as f64 / 1048576.0
                        )
                    } else {
                        format!(
                            "this service runs at most {} steps (--max-steps)",
                            limits.max_steps
                        )
                    }
                )),
                None,
            ),
        },
        Ok(Ok(JobStep::Finished(ex))) => {
            let note = (!ex.notes.is_empty()).then(|| ex.notes.join("; "));
            let summary = ex.doc.get("summary").cloned();
            match (&ex.status, limit_hit) {
                (Status::Done, _) => (JobState::Done, summary, None, note),
                (Status::Unstable(r), _) => (
                    JobState::Failed,
                    summary,
                    Some(format!("the run went unstable: {r}")),
                    note,
                ),
                (Status::Cancelled, Some("steps")) => (
                    JobState::Failed,
                    summary,
                    Some(format!(
                        "the run was stopped after {} steps: this service runs at most {} steps (--max-steps)",
                        obs.steps_taken().max(limits.max_steps),
                        limits.max_steps
                    )),
                    note,
                ),
                (Status::Cancelled, Some(_)) => (
                    JobState::Failed,
                    summary,
                    Some(format!(
                        "the run was stopped: its owner's results passed the disk limit of {} MB (--max-disk-per-owner-mb)",
                        limits.max_disk_per_owner_bytes as f64 / 1048576.0
                    )),
                    note,
                ),
                (Status::Cancelled, None) => (
                    JobState::Cancelled,
                    summary,
                    Some("cancelled by its owner".to_string()),
                    note,
                ),
            }
        }
    };
    let fin = Finish {
        state,
        finished_ms: now_ms(),
        summary,
        reason,
        note,
        disk_bytes: dir_size(&out_dir),
    };
    shared.finish(&job, fin);
}
