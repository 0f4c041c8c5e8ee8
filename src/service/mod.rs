//! The team service: `soilbin serve`. A REST API for jobs (scenarios to run) on a worker
//! pool shared fairly between owners, live progress over server-sent events, an embedded
//! SQLite job store that survives any stop, and a static page to submit and watch jobs.
//!
//! The pieces, one per file: [`job`] (a job and its states), [`store`] (the [`JobStore`]
//! seam and SQLite), [`queue`] (fair scheduling), [`worker`] (the pool and the one dispatch of
//! job kinds), [`study_jobs`] (calibration and loop jobs: their requests and dispatches),
//! [`events`] (SSE), [`auth`] (tokens), [`limits`] (the operator's limits and the checks
//! before queueing), [`error`] (the JSON error), [`handlers`] (the routes).
//!
//! Layout of the data directory: `jobs.sqlite3` (with its WAL files), `jobs/<id>/` (each
//! job's result folder: `result.json`, `timeseries.csv`, `plots/`, `vtk/` for a run;
//! `calibration.json`, `calibration.md` or `report.json`, `report.md`, with `plots/` and the
//! DEM runs' memo `memo/` for a study), `inputs/` (files that scenarios may name by relative
//! path), `cache/` (the bed cache), `soilbin.lock`.

pub mod auth;
pub mod error;
pub mod events;
pub mod handlers;
pub mod job;
pub mod limits;
pub mod queue;
pub mod store;
pub mod study_jobs;
pub mod worker;

use auth::Auth;
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::routing::get;
use error::{ApiError, ApiResult};
use events::{Hub, JobEvent};
use job::{Job, JobKind, JobState, LiveProgress, now_ms};
use limits::Limits;
use queue::FairQueue;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
pub use store::JobStore;
use store::{Finish, JobFilter, NewJob, SqliteStore};
use tower_http::compression::CompressionLayer;
use uuid::Uuid;
use worker::Executor;

/// How the service runs.
#[derive(Clone, Debug)]
pub struct Config {
    /// The data directory.
    pub data_dir: PathBuf,
    /// Jobs run at once.
    pub workers: usize,
    /// Threads of each worker (None: the cores divided among the workers).
    pub threads_per_worker: Option<usize>,
    /// Who may submit.
    pub auth: Auth,
    /// The operator's limits.
    pub limits: Limits,
    /// New DEM runs one dispatch of a calibration or loop may execute before the job goes
    /// back to the queue (None: as many as a worker has threads, one batch).
    pub runs_per_dispatch: Option<usize>,
}

impl Config {
    /// One worker using every core, no tokens, the default limits.
    pub fn new(data_dir: impl Into<PathBuf>) -> Self {
        Config {
            data_dir: data_dir.into(),
            workers: 1,
            threads_per_worker: None,
            auth: Auth::Anonymous,
            limits: Limits::default(),
            runs_per_dispatch: None,
        }
    }

    /// Threads each worker's pool gets.
    pub fn threads(&self) -> usize {
        self.threads_per_worker
            .filter(|&n| n > 0)
            .unwrap_or_else(|| {
                let cores = std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1);
                (cores / self.workers.max(1)).max(1)
            })
    }
}

/// A job on a worker, as workers and handlers share it.
struct Live {
    cancel: Arc<AtomicBool>,
}

/// The service's state, shared by handlers and workers.
pub struct Shared {
    /// Configuration.
    pub config: Config,
    /// Job records.
    pub store: Arc<dyn JobStore>,
    /// Live events.
    pub hub: Hub,
    /// Runs one job ([`worker::execute_job`] unless a test put in another).
    pub executor: Executor,
    queue: Mutex<FairQueue>,
    wake: Condvar,
    live: Mutex<HashMap<Uuid, Live>>,
    /// Last progress of every running job (a sweep's between its sub-runs too).
    progress: Mutex<HashMap<Uuid, LiveProgress>>,
    started: Instant,
    shutdown: AtomicBool,
    _lock: Option<std::fs::File>,
}

/// The state handlers get.
pub type AppState = Arc<Shared>;

/// An admitted job.
pub struct Submitted {
    /// The stored job.
    pub job: Job,
    /// Its place in the queue.
    pub position: Option<usize>,
}

/// Every route: (method, path as in `api/openapi.yaml`). The router is built from the same
/// list of paths, and a test checks both against the spec.
pub const ROUTES: &[(&str, &str)] = &[
    ("post", "/api/jobs"),
    ("get", "/api/jobs"),
    ("get", "/api/jobs/{id}"),
    ("delete", "/api/jobs/{id}"),
    ("get", "/api/jobs/{id}/events"),
    ("get", "/api/jobs/{id}/result"),
    ("get", "/api/jobs/{id}/timeseries.csv"),
    ("get", "/api/jobs/{id}/files"),
    ("get", "/api/jobs/{id}/files/{name}"),
    ("get", "/api/health"),
    ("get", "/api/examples"),
    ("get", "/"),
    ("get", "/app.js"),
    ("get", "/style.css"),
];

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// The note on a job that was running when the server stopped.
pub const REQUEUE_NOTE: &str =
    "the server stopped while this job was running; it was queued again and starts over";

/// A job a worker took off the queue.
pub(crate) struct Taken {
    /// The job.
    pub id: Uuid,
    /// Its owner.
    pub owner: String,
    /// Its submission order.
    pub seq: i64,
    /// Its dispatch number.
    pub dispatch: i64,
    /// Set to cancel it.
    pub cancel: Arc<AtomicBool>,
}

impl Shared {
    /// Open the data directory: its lock, the store (re-queueing jobs that were running when
    /// the server last stopped) and the queue. Workers start with [`Shared::start_workers`].
    pub fn open(config: Config, executor: Option<Executor>) -> Result<Arc<Shared>, String> {
        Shared::open_with_store(config, executor, |s| s)
    }

    /// [`Shared::open`], with the store passed through `wrap` once it is opened and the jobs
    /// left running are queued again (tests put one in front that fails on purpose).
    pub fn open_with_store(
        config: Config,
        executor: Option<Executor>,
        wrap: impl FnOnce(Arc<dyn JobStore>) -> Arc<dyn JobStore>,
    ) -> Result<Arc<Shared>, String> {
        let d = &config.data_dir;
        for sub in ["", "jobs", "inputs", "cache"] {
            let p = d.join(sub);
            std::fs::create_dir_all(&p)
                .map_err(|e| format!("cannot create {}: {e}", p.display()))?;
        }
        let lock_path = d.join("soilbin.lock");
        let lock_file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|e| format!("cannot open {}: {e}", lock_path.display()))?;
        lock_file.try_lock().map_err(|e| {
            format!(
                "another soilbin serve uses the data directory {} ({e})",
                d.display()
            )
        })?;
        let store = SqliteStore::open(&d.join("jobs.sqlite3")).map_err(|e| e.to_string())?;
        let requeued = store
            .requeue_running(REQUEUE_NOTE)
            .map_err(|e| e.to_string())?;
        if !requeued.is_empty() {
            eprintln!(
                "soilbin serve: {} job(s) were running when the server stopped; queued again: {}",
                requeued.len(),
                requeued
                    .iter()
                    .map(|j| j.id.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let mut queue = FairQueue::new(store.max_start_seq().map_err(|e| e.to_string())?);
        for j in store
            .list(&JobFilter::default())
            .map_err(|e| e.to_string())?
        {
            if let Some(s) = j.start_seq {
                queue.set_last_served(&j.owner, s);
            }
            if j.state == JobState::Queued {
                queue.push(&j.owner, j.seq, j.id, false);
            }
        }
        Ok(Arc::new(Shared {
            config,
            store: wrap(Arc::new(store)),
            hub: Hub::default(),
            executor: executor.unwrap_or_else(|| Arc::new(worker::execute_job)),
            queue: Mutex::new(queue),
            wake: Condvar::new(),
            live: Mutex::new(HashMap::new()),
            progress: Mutex::new(HashMap::new()),
            started: Instant::now(),
            shutdown: AtomicBool::new(false),
            _lock: Some(lock_file),
        }))
    }

    /// Start the workers (each with its own thread pool) and the retention sweep.
    pub fn start_workers(self: &Arc<Self>) -> Result<(), String> {
        let threads = self.config.threads();
        for k in 0..self.config.workers.max(1) {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(move |t| format!("soilbin-w{k}-t{t}"))
                .build()
                .map_err(|e| format!("cannot start worker {k}: {e}"))?;
            let me = self.clone();
            std::thread::Builder::new()
                .name(format!("soilbin-worker-{k}"))
                .spawn(move || worker::worker_loop(me, pool))
                .map_err(|e| format!("cannot start worker {k}: {e}"))?;
        }
        if self.config.limits.retention_days > 0.0 {
            let me = self.clone();
            let keep_ms = self.config.limits.retention_days * 86_400_000.0;
            let every = Duration::from_millis((keep_ms / 10.0).clamp(500.0, 3_600_000.0) as u64);
            std::thread::Builder::new()
                .name("soilbin-retention".into())
                .spawn(move || {
                    while !me.shutdown.load(Ordering::Relaxed) {
                        me.sweep_retention(now_ms());
                        std::thread::sleep(every);
                    }
                })
                .map_err(|e| format!("cannot start the retention sweep: {e}"))?;
        }
        Ok(())
    }

    /// Stop the workers taking new jobs and end every event stream. A job still running stays
    /// `running` in the store and is re-queued at the next start.
    pub fn shutdown(&self) {
        self.shutdown.store(true, Ordering::Relaxed);
        self.wake.notify_all();
        self.hub.close_all();
    }

    /// Delete the records and results of jobs that ended more than the retention time before
    /// `now`. Returns how many went.
    pub fn sweep_retention(&self, now: i64) -> usize {
        let days = self.config.limits.retention_days;
        if days <= 0.0 {
            return 0;
        }
        let cutoff = now - (days * 86_400_000.0) as i64;
        let Ok(ids) = self.store.finished_before(cutoff) else {
            return 0;
        };
        let mut n = 0;
        for id in ids {
            let dir = self.job_dir(id);
            match std::fs::remove_dir_all(&dir) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => {
                    eprintln!("soilbin serve: cannot remove {}: {e}", dir.display());
                    continue;
                }
            }
            if self.store.delete(id).is_ok() {
                n += 1;
            }
        }
        n
    }

    /// A job's result folder.
    pub fn job_dir(&self, id: Uuid) -> PathBuf {
        self.config.data_dir.join("jobs").join(id.to_string())
    }

    /// Where scenarios' relative paths resolve.
    pub fn inputs_dir(&self) -> PathBuf {
        self.config.data_dir.join("inputs")
    }

    /// The bed cache.
    pub fn cache_dir(&self) -> PathBuf {
        self.config.data_dir.join("cache")
    }

    /// Admit a checked job: a place in the owner's queue (429 past the limit), the store,
    /// then the queue.
    pub async fn admit(
        self: Arc<Self>,
        owner: String,
        kind: JobKind,
        spec: Value,
    ) -> ApiResult<Submitted> {
        let limit = self.config.limits.max_queued_per_owner;
        if !lock(&self.queue).try_reserve(&owner, limit) {
            return Err(ApiError::new(
                axum::http::StatusCode::TOO_MANY_REQUESTS,
                format!(
                    "owner `{owner}` already has {limit} jobs queued, the most this service allows (--max-queued-per-owner); wait for some to run"
                ),
            )
            .field("owner")
            .allowed(format!("at most {limit} queued jobs per owner")));
        }
        let new = NewJob {
            id: Uuid::new_v4(),
            owner: owner.clone(),
            kind,
            spec,
            created_ms: now_ms(),
        };
        // The store and the queue in one blocking task: it runs to its end even when the
        // client hangs up and this future is dropped, so a stored job is always queued.
        let me = self.clone();
        let res = tokio::task::spawn_blocking(move || match me.store.insert(&new) {
            Ok(job) => {
                let position = {
                    let mut q = lock(&me.queue);
                    q.push(&job.owner, job.seq, job.id, true);
                    q.positions().get(&job.id).copied()
                };
                me.wake.notify_one();
                Ok(Submitted { job, position })
            }
            Err(e) => {
                lock(&me.queue).release(&new.owner);
                Err(e.to_string())
            }
        })
        .await;
        match res {
            Ok(Ok(s)) => Ok(s),
            Ok(Err(e)) => Err(ApiError::internal(format!(
                "the job could not be stored: {e}"
            ))),
            Err(e) => {
                lock(&self.queue).release(&owner);
                Err(ApiError::internal(format!(
                    "the job could not be stored: {e}"
                )))
            }
        }
    }

    /// Cancel a queued or running job (blocking: the store is written).
    pub fn cancel(&self, id: Uuid) -> ApiResult<()> {
        let job = self
            .store
            .get(id)
            .map_err(|e| ApiError::internal(e.to_string()))?
            .ok_or_else(|| ApiError::not_found(format!("no job {id}")).field("id"))?;
        let was_queued = {
            let mut q = lock(&self.queue);
            let removed = q.remove(id);
            if !removed && let Some(l) = lock(&self.live).get(&id) {
                l.cancel.store(true, Ordering::Relaxed);
            }
            removed
        };
        let fin = Finish {
            state: JobState::Cancelled,
            finished_ms: now_ms(),
            summary: None,
            reason: Some("cancelled by its owner".into()),
            note: None,
            disk_bytes: worker::dir_size(&self.job_dir(id)),
        };
        match self.store.finish(id, &fin) {
            Ok(true) => {}
            Ok(false) => {
                // Its worker recorded its end first: that end stands, and its own final
                // event is still to come, so the stream is left open for it.
                let state = self
                    .store
                    .get(id)
                    .ok()
                    .flatten()
                    .map_or("ended", |j| j.state.as_str());
                return Err(ApiError::new(
                    axum::http::StatusCode::CONFLICT,
                    format!("job {id} has already ended ({state})"),
                )
                .field("id"));
            }
            Err(e) => {
                // Not recorded: a job taken off the queue goes back on it (a running one
                // keeps its cancel flag and ends as cancelled on its worker).
                if was_queued {
                    lock(&self.queue).push(&job.owner, job.seq, id, false);
                    self.wake.notify_one();
                }
                return Err(ApiError::internal(e.to_string()));
            }
        }
        lock(&self.progress).remove(&id);
        if let Ok(Some(job)) = self.store.get(id) {
            let view = self.job_view(&job);
            self.hub.publish(id, JobEvent::new("state", &view).last());
        }
        self.hub.close(id);
        Ok(())
    }

    /// The next job for a worker (blocks; None once the service shuts down).
    pub(crate) fn next_job(&self) -> Option<Taken> {
        let mut q = lock(&self.queue);
        loop {
            if self.shutdown.load(Ordering::Relaxed) {
                return None;
            }
            if let Some((owner, id, dispatch, seq)) = q.pop() {
                let cancel = Arc::new(AtomicBool::new(false));
                lock(&self.live).insert(
                    id,
                    Live {
                        cancel: cancel.clone(),
                    },
                );
                return Some(Taken {
                    id,
                    owner,
                    seq,
                    dispatch,
                    cancel,
                });
            }
            q = self
                .wake
                .wait_timeout(q, Duration::from_secs(1))
                .map(|r| r.0)
                .unwrap_or_else(|p| p.into_inner().0);
        }
    }

    /// A job left its worker.
    pub(crate) fn end_live(&self, id: Uuid) {
        lock(&self.live).remove(&id);
    }

    /// A store error kept a job from starting: put it back after a pause.
    pub(crate) fn requeue_after_store_error(&self, owner: &str, seq: i64, id: Uuid) {
        std::thread::sleep(Duration::from_secs(1));
        lock(&self.queue).push(owner, seq, id, false);
        self.wake.notify_one();
    }

    /// True while a worker holds the job.
    pub fn is_live(&self, id: Uuid) -> bool {
        lock(&self.live).contains_key(&id)
    }

    /// Record a running job's progress.
    pub fn set_progress(&self, id: Uuid, p: LiveProgress) {
        lock(&self.progress).insert(id, p);
    }

    /// A running job's last progress.
    pub fn progress_of(&self, id: Uuid) -> Option<LiveProgress> {
        lock(&self.progress).get(&id).cloned()
    }

    /// Every running job's last progress.
    pub fn all_progress(&self) -> HashMap<Uuid, LiveProgress> {
        lock(&self.progress).clone()
    }

    /// A sweep finished one sub-run and has more: back to its owner's queue, so that other
    /// owners get their turns in between, stored as queued while it waits (a store error
    /// leaves it running, which a restart then counts as a stop under it).
    pub(crate) fn continue_later(&self, job: &Job, done: usize, total: usize) {
        if let Err(e) = self.store.pause(job.id) {
            eprintln!(
                "soilbin serve: job {}: cannot store it as waiting: {e}",
                job.id
            );
        }
        self.end_live(job.id);
        lock(&self.queue).push(&job.owner, job.seq, job.id, false);
        self.wake.notify_one();
        if let Ok(Some(j)) = self.store.get(job.id) {
            let mut view = self.job_view(&j);
            if let Some(o) = view.as_object_mut() {
                o.insert("sub_runs".into(), json!({"done": done, "total": total}));
            }
            self.hub.publish(job.id, JobEvent::new("state", &view));
        }
    }

    /// Queue positions.
    pub fn positions(&self) -> HashMap<Uuid, usize> {
        lock(&self.queue).positions()
    }

    /// The API's view of a job, with its queue position or live progress.
    pub fn job_view(&self, job: &Job) -> Value {
        let pos = match job.state {
            JobState::Queued | JobState::Running => {
                lock(&self.queue).positions().get(&job.id).copied()
            }
            _ => None,
        };
        let prog = match job.state {
            JobState::Running => self.progress_of(job.id),
            _ => None,
        };
        job.to_json(pos, prog.as_ref())
    }

    /// The last event of an ended job (None for a cancelled one: its `state` is the last).
    pub fn final_event(&self, job: &Job) -> Option<JobEvent> {
        let id = job.id;
        match job.state {
            JobState::Done => {
                let mut data = json!({
                    "id": id.to_string(),
                    "state": "done",
                    "summary": job.summary,
                    "result": format!("/api/jobs/{id}/result"),
                    "files": format!("/api/jobs/{id}/files"),
                });
                // A study leaves documents and plots, no time series.
                if matches!(job.kind, JobKind::Run | JobKind::Sweep)
                    && let Some(o) = data.as_object_mut()
                {
                    o.insert(
                        "timeseries".into(),
                        format!("/api/jobs/{id}/timeseries.csv").into(),
                    );
                }
                Some(JobEvent::new("done", &data))
            }
            JobState::Failed => Some(JobEvent::new(
                "failed",
                &json!({
                    "id": id.to_string(),
                    "state": "failed",
                    "reason": job.reason,
                    "summary": job.summary,
                }),
            )),
            _ => None,
        }
    }

    /// Tell subscribers the job's state.
    pub fn publish_state(&self, job: &Job) {
        self.hub
            .publish(job.id, JobEvent::new("state", &self.job_view(job)));
    }

    /// Record how a job ended and tell its subscribers. When the store refuses the end five
    /// times (a full disk), a thread keeps trying, at growing intervals, and the job's event
    /// stream stays open until the end is stored: the job is never left ended on its worker
    /// and running in the store with a stream that closed without its end.
    pub(crate) fn finish(self: &Arc<Self>, job: &Job, fin: Finish) {
        let mut recorded = None;
        for attempt in 0..5 {
            match self.store.finish(job.id, &fin) {
                Ok(r) => {
                    recorded = Some(r);
                    break;
                }
                Err(e) => {
                    eprintln!(
                        "soilbin serve: job {}: cannot record its end (try {}): {e}",
                        job.id,
                        attempt + 1
                    );
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        }
        self.end_live(job.id);
        lock(&self.progress).remove(&job.id);
        match recorded {
            Some(r) => self.announce_end(job, &fin, r),
            None => {
                let me = self.clone();
                let job = job.clone();
                std::thread::spawn(move || {
                    let mut wait = Duration::from_millis(500);
                    loop {
                        std::thread::sleep(wait);
                        match me.store.finish(job.id, &fin) {
                            Ok(r) => {
                                eprintln!("soilbin serve: job {}: its end is recorded", job.id);
                                me.announce_end(&job, &fin, r);
                                return;
                            }
                            Err(e) if !me.shutdown.load(Ordering::Relaxed) => {
                                eprintln!(
                                    "soilbin serve: job {}: still cannot record its end \
                                     (next try in {:.0} s): {e}",
                                    job.id,
                                    (2 * wait).min(Duration::from_secs(30)).as_secs_f64()
                                );
                                wait = (2 * wait).min(Duration::from_secs(30));
                            }
                            // Stopping: the next start queues it again (it is still running
                            // in the store).
                            Err(_) => return,
                        }
                    }
                });
            }
        }
    }

    /// Tell a job's subscribers how it ended (`recorded`: the store took this end; false:
    /// another end, a cancel, was there first) and close its stream.
    fn announce_end(&self, job: &Job, fin: &Finish, recorded: bool) {
        match recorded {
            true => {
                let ended = self.store.get(job.id).ok().flatten().unwrap_or_else(|| {
                    let mut j = job.clone();
                    j.state = fin.state;
                    j.reason = fin.reason.clone();
                    j.summary = fin.summary.clone();
                    j.finished_ms = Some(fin.finished_ms);
                    j
                });
                let view = self.job_view(&ended);
                match self.final_event(&ended) {
                    Some(last) => {
                        self.hub.publish(job.id, JobEvent::new("state", &view));
                        self.hub.publish(job.id, last);
                    }
                    None => self
                        .hub
                        .publish(job.id, JobEvent::new("state", &view).last()),
                }
            }
            false => {
                // Cancelled meanwhile: keep the cancel, count the files. The canceller
                // publishes the end and closes the channel, but this close may come first:
                // say the end here too, so that no subscriber's stream ends without it.
                let _ = self.store.set_disk_bytes(job.id, fin.disk_bytes);
                if let Ok(Some(ended)) = self.store.get(job.id) {
                    let view = self.job_view(&ended);
                    self.hub
                        .publish(job.id, JobEvent::new("state", &view).last());
                }
            }
        }
        self.hub.close(job.id);
    }

    /// `GET /api/health`.
    pub fn health(&self) -> Value {
        let queued = lock(&self.queue).len();
        let running = lock(&self.live).len();
        let l = &self.config.limits;
        json!({
            "status": "ok",
            "version": env!("CARGO_PKG_VERSION"),
            "workers": self.config.workers.max(1),
            "threads_per_worker": self.config.threads(),
            "queued": queued,
            "running": running,
            "auth": if self.config.auth.required() { "tokens" } else { "anonymous" },
            "uptime_s": self.started.elapsed().as_secs_f64(),
            "limits": {
                "max_queued_per_owner": l.max_queued_per_owner,
                "max_balls": l.max_balls,
                "max_steps": l.max_steps,
                "max_disk_per_owner_mb": l.max_disk_per_owner_bytes as f64 / 1048576.0,
                "retention_days": l.retention_days,
                "max_body_bytes": l.max_body_bytes,
            },
            "kinds": worker::runnable_kinds().iter().map(|k| k.as_str()).collect::<Vec<_>>(),
        })
    }
}

/// The router: every route of [`ROUTES`], the static page, and JSON errors for the rest.
pub fn app(state: AppState) -> Router {
    use handlers as h;
    let body_limit = state.config.limits.max_body_bytes;
    Router::new()
        .route("/api/jobs", get(h::list).post(h::submit))
        .route("/api/jobs/{id}", get(h::get_job).delete(h::cancel_job))
        .route("/api/jobs/{id}/events", get(events::job_events))
        .route("/api/jobs/{id}/result", get(h::get_result))
        .route("/api/jobs/{id}/timeseries.csv", get(h::get_timeseries))
        .route("/api/jobs/{id}/files", get(h::list_files))
        .route("/api/jobs/{id}/files/{*name}", get(h::get_file))
        .route("/api/health", get(h::health))
        .route("/api/examples", get(h::examples))
        .route("/", get(h::index))
        .route("/app.js", get(h::app_js))
        .route("/style.css", get(h::style_css))
        .fallback(h::fallback)
        .method_not_allowed_fallback(h::method_not_allowed)
        .layer(DefaultBodyLimit::max(body_limit))
        // Results, time series and VTK files shrink several times under gzip for clients that
        // ask for it; the event stream and tiny replies go as they are.
        .layer(CompressionLayer::new().gzip(true))
        .with_state(state)
}

/// What `soilbin serve` was asked for.
#[derive(Clone, Debug)]
pub struct ServeOptions {
    /// Address to listen on (`127.0.0.1:8080`; port 0 picks a free one).
    pub addr: String,
    /// Data directory (None: the per-user default, [`default_data_dir`]).
    pub data_dir: Option<PathBuf>,
    /// Jobs at once.
    pub workers: usize,
    /// Tokens file.
    pub tokens: Option<PathBuf>,
    /// Serve a non-loopback address without tokens.
    pub allow_anonymous: bool,
    /// Limits.
    pub limits: Limits,
}

/// `$XDG_DATA_HOME/soilbin`, else `~/.local/share/soilbin`, else `./soilbin-data`.
pub fn default_data_dir() -> PathBuf {
    if let Some(x) = std::env::var_os("XDG_DATA_HOME").filter(|x| !x.is_empty()) {
        return Path::new(&x).join("soilbin");
    }
    if let Some(h) = std::env::var_os("HOME").filter(|x| !x.is_empty()) {
        return Path::new(&h).join(".local/share/soilbin");
    }
    PathBuf::from("soilbin-data")
}

/// The tokens of `--tokens FILE`, else of `SOILBIN_TOKENS`, else none.
pub fn load_auth(tokens: Option<&Path>) -> Result<Auth, String> {
    if let Some(p) = tokens {
        let text = std::fs::read_to_string(p)
            .map_err(|e| format!("cannot read the tokens file {}: {e}", p.display()))?;
        return Auth::parse(&text, &p.display().to_string());
    }
    match std::env::var("SOILBIN_TOKENS") {
        Ok(v) if !v.trim().is_empty() => Auth::parse(&v, "SOILBIN_TOKENS"),
        _ => Ok(Auth::Anonymous),
    }
}

/// Run the service until SIGINT or SIGTERM.
pub async fn serve(opts: ServeOptions) -> Result<(), String> {
    let auth = load_auth(opts.tokens.as_deref())?;
    // Refuse before binding: a non-loopback address without tokens is open to anyone.
    let resolved: Vec<std::net::SocketAddr> = tokio::net::lookup_host(&opts.addr)
        .await
        .map_err(|e| format!("cannot resolve the address {}: {e}", opts.addr))?
        .collect();
    if resolved.is_empty() {
        return Err(format!("the address {} resolves to nothing", opts.addr));
    }
    if resolved.iter().any(|a| !a.ip().is_loopback()) && !auth.required() && !opts.allow_anonymous {
        return Err(format!(
            "refusing to serve {} without tokens: anyone who can reach it could run jobs. \
             Give --tokens FILE (or SOILBIN_TOKENS), listen on 127.0.0.1, or pass --allow-anonymous",
            opts.addr
        ));
    }
    let listener = tokio::net::TcpListener::bind(&resolved[..])
        .await
        .map_err(|e| format!("cannot listen on {}: {e}", opts.addr))?;
    let addr = listener
        .local_addr()
        .map_err(|e| format!("cannot read the address: {e}"))?;
    let data_dir = opts.data_dir.clone().unwrap_or_else(default_data_dir);
    let config = Config {
        data_dir: data_dir.clone(),
        workers: opts.workers.max(1),
        threads_per_worker: None,
        auth,
        limits: opts.limits.clone(),
        runs_per_dispatch: None,
    };
    let shared = Shared::open(config, None)?;
    shared.start_workers()?;
    let owners = auth::owners(&shared.config.auth);
    let host = if addr.ip().is_unspecified() {
        format!("127.0.0.1:{}", addr.port())
    } else {
        addr.to_string()
    };
    println!("soilbin serve: open http://{host}/");
    println!(
        "  data {} | {} worker(s) x {} thread(s) | {} | queued {}",
        data_dir.display(),
        shared.config.workers,
        shared.config.threads(),
        if shared.config.auth.required() {
            format!("tokens for {}", owners.join(", "))
        } else {
            "no tokens: one local owner".into()
        },
        shared.health()["queued"]
    );
    {
        use std::io::Write;
        let _ = std::io::stdout().flush();
    }
    let server = axum::serve(listener, app(shared.clone()));
    let stop = shared.clone();
    let stopped = Arc::new(tokio::sync::Notify::new());
    let stopped2 = stopped.clone();
    let graceful = server.with_graceful_shutdown(async move {
        shutdown_signal().await;
        eprintln!("soilbin serve: stopping (running jobs are queued again at the next start)");
        stop.shutdown();
        stopped2.notify_one();
    });
    // Open connections get a few seconds to finish after the signal.
    tokio::select! {
        r = graceful => r.map_err(|e| format!("server error: {e}")),
        _ = async {
            stopped.notified().await;
            tokio::time::sleep(Duration::from_secs(3)).await;
        } => Ok(()),
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
}

/// `soilbin serve`: the service on a tokio runtime of its own.
pub fn serve_command(opts: ServeOptions) -> Result<std::process::ExitCode, String> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("soilbin-http")
        .build()
        .map_err(|e| format!("cannot start the runtime: {e}"))?;
    rt.block_on(serve(opts))?;
    // Workers may be mid-run: leave without waiting for them.
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(std::process::ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bug: a worker that found its job cancelled meanwhile closed the job's channel without
    /// a word; when that came between the canceller's store write and its last event, a
    /// subscriber's stream ended on a progress event, never hearing `cancelled` (seen as a
    /// rare failure of `cancel_stops_queued_and_running_jobs_within_a_second` on a loaded
    /// host). Here the two halves run in that order by hand.
    #[test]
    fn a_cancel_that_a_worker_closes_first_still_ends_the_stream_with_its_state() {
        let d = std::env::temp_dir().join(format!("soilbin-cancel-race-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        let shared = Shared::open(Config::new(&d), None).expect("open");
        let job = shared
            .store
            .insert(&NewJob {
                id: Uuid::new_v4(),
                owner: "ann".into(),
                kind: JobKind::Run,
                spec: json!({"scenario": {}, "seed": null}),
                created_ms: 1,
            })
            .expect("insert");
        assert!(shared.store.mark_running(job.id, 2, 1).expect("run"));
        let mut rx = shared.hub.subscribe(job.id);
        // The canceller records the end first ...
        let cancelled = Finish {
            state: JobState::Cancelled,
            finished_ms: 3,
            summary: None,
            reason: Some("cancelled by its owner".into()),
            note: None,
            disk_bytes: 0,
        };
        assert!(shared.store.finish(job.id, &cancelled).expect("finish"));
        // ... then the worker, seeing the flag, ends its run and lets go of the channel.
        shared.finish(
            &job,
            Finish {
                reason: Some("cancelled".into()),
                finished_ms: 4,
                ..cancelled
            },
        );
        let ev = rx.try_recv().expect("an event before the channel closes");
        assert!(ev.terminal, "the event ends the stream");
        assert_eq!(ev.name, "state");
        let data: Value = serde_json::from_str(&ev.data).expect("json");
        assert_eq!(data["state"], "cancelled");
        let _ = std::fs::remove_dir_all(&d);
    }
}
