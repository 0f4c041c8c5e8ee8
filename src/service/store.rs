//! Where jobs live: the [`JobStore`] seam and its embedded SQLite implementation.
//!
//! SQLite runs in WAL mode with `synchronous=FULL`, so a job the API has acknowledged is on
//! disk before the reply leaves, and a `kill -9` loses nothing that was committed. A shared
//! queue for several worker nodes (PostgreSQL with `FOR UPDATE SKIP LOCKED`) would be a
//! second implementation of the same trait.

use super::job::{Job, JobKind, JobState};
use rusqlite::{Connection, OptionalExtension, params};
use serde_json::Value;
use std::path::Path;
use std::sync::Mutex;
use uuid::Uuid;

/// A store failure (the database could not be read or written).
#[derive(Clone, Debug, PartialEq)]
pub struct StoreError(pub String);

impl std::fmt::Display for StoreError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "job store: {}", self.0)
    }
}

impl std::error::Error for StoreError {}

impl From<rusqlite::Error> for StoreError {
    fn from(e: rusqlite::Error) -> Self {
        StoreError(e.to_string())
    }
}

/// Store result.
pub type StoreResult<T> = Result<T, StoreError>;

/// A job about to be stored.
#[derive(Clone, Debug, PartialEq)]
pub struct NewJob {
    /// Id.
    pub id: Uuid,
    /// Owner.
    pub owner: String,
    /// Kind.
    pub kind: JobKind,
    /// The accepted request.
    pub spec: Value,
    /// Submitted [ms].
    pub created_ms: i64,
}

/// Which jobs to list.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JobFilter {
    /// Only this owner's.
    pub owner: Option<String>,
    /// Only in this state.
    pub state: Option<JobState>,
    /// At most this many, newest first (None: all, oldest first).
    pub limit: Option<usize>,
}

/// How a job ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Finish {
    /// `done`, `failed` or `cancelled`.
    pub state: JobState,
    /// When.
    pub finished_ms: i64,
    /// `result.json`'s summary.
    pub summary: Option<Value>,
    /// Why it failed.
    pub reason: Option<String>,
    /// A note for the owner (kept if None).
    pub note: Option<String>,
    /// Bytes of the result folder.
    pub disk_bytes: u64,
}

/// Persistent job records. Every method is one transaction.
pub trait JobStore: Send + Sync {
    /// Store a new queued job and return it with its submission order.
    fn insert(&self, job: &NewJob) -> StoreResult<Job>;
    /// One job.
    fn get(&self, id: Uuid) -> StoreResult<Option<Job>>;
    /// Jobs matching `filter`.
    fn list(&self, filter: &JobFilter) -> StoreResult<Vec<Job>>;
    /// Queued -> running. False when the job was no longer queued.
    fn mark_running(&self, id: Uuid, started_ms: i64, start_seq: i64) -> StoreResult<bool>;
    /// Running -> queued, for a sweep or study between its steps: it waits for its next
    /// turn off any worker, so a stop of the server then does not count as one under it.
    /// False when it was not running (it had ended).
    fn pause(&self, id: Uuid) -> StoreResult<bool>;
    /// Queued or running -> a terminal state. False when it had already ended (a cancel won).
    fn finish(&self, id: Uuid, f: &Finish) -> StoreResult<bool>;
    /// At start-up: every job left `running` goes back to `queued`, with `requeued`
    /// incremented and a note saying so, unless it was re-queued [`MAX_REQUEUES`] times
    /// already: then it fails with the reason. Returns the jobs re-queued.
    fn requeue_running(&self, note: &str) -> StoreResult<Vec<Job>>;
    /// Remove a job's record.
    fn delete(&self, id: Uuid) -> StoreResult<()>;
    /// Terminal jobs finished before `ms`.
    fn finished_before(&self, ms: i64) -> StoreResult<Vec<Uuid>>;
    /// Bytes of result folders an owner holds.
    fn disk_used(&self, owner: &str) -> StoreResult<u64>;
    /// The largest `start_seq` so far (0 when nothing has run).
    fn max_start_seq(&self) -> StoreResult<i64>;
    /// Record the bytes of a job's result folder.
    fn set_disk_bytes(&self, id: Uuid, bytes: u64) -> StoreResult<()>;
}

/// Times a running job is queued again after the server stopped under it; the next time it
/// fails.
pub const MAX_REQUEUES: i64 = 3;

/// The embedded SQLite store (`jobs.sqlite3` in the data directory).
pub struct SqliteStore {
    conn: Mutex<Connection>,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS jobs (
    seq         INTEGER PRIMARY KEY AUTOINCREMENT,
    id          TEXT NOT NULL UNIQUE,
    owner       TEXT NOT NULL,
    kind        TEXT NOT NULL,
    state       TEXT NOT NULL,
    spec        TEXT NOT NULL,
    created_ms  INTEGER NOT NULL,
    started_ms  INTEGER,
    finished_ms INTEGER,
    summary     TEXT,
    reason      TEXT,
    requeued    INTEGER NOT NULL DEFAULT 0,
    note        TEXT,
    disk_bytes  INTEGER NOT NULL DEFAULT 0,
    start_seq   INTEGER
);
CREATE INDEX IF NOT EXISTS jobs_owner_state ON jobs(owner, state);
CREATE INDEX IF NOT EXISTS jobs_state ON jobs(state);
";

const COLUMNS: &str = "seq, id, owner, kind, state, spec, created_ms, started_ms, finished_ms, \
                       summary, reason, requeued, note, disk_bytes, start_seq";

impl SqliteStore {
    /// Open (or create) the database at `path`.
    pub fn open(path: &Path) -> StoreResult<SqliteStore> {
        let conn = Connection::open(path)
            .map_err(|e| StoreError(format!("cannot open {}: {e}", path.display())))?;
        conn.busy_timeout(std::time::Duration::from_secs(10))?;
        let mode: String = conn.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError(format!(
                "{} cannot use WAL mode (got {mode})",
                path.display()
            )));
        }
        conn.execute_batch("PRAGMA synchronous=FULL; PRAGMA foreign_keys=ON;")?;
        conn.execute_batch(SCHEMA)?;
        Ok(SqliteStore {
            conn: Mutex::new(conn),
        })
    }

    fn with<T>(&self, f: impl FnOnce(&mut Connection) -> rusqlite::Result<T>) -> StoreResult<T> {
        // A panic while the lock was held leaves the connection usable: SQLite rolls back
        // any open transaction when its statement handles drop.
        let mut c = self.conn.lock().unwrap_or_else(|p| p.into_inner());
        f(&mut c).map_err(StoreError::from)
    }
}

fn row_to_job(r: &rusqlite::Row<'_>) -> rusqlite::Result<Job> {
    let bad = |col: usize, what: String| {
        rusqlite::Error::FromSqlConversionFailure(
            col,
            rusqlite::types::Type::Text,
            Box::new(StoreError(what)),
        )
    };
    let id: String = r.get(1)?;
    let kind: String = r.get(3)?;
    let state: String = r.get(4)?;
    let spec: String = r.get(5)?;
    let summary: Option<String> = r.get(9)?;
    Ok(Job {
        seq: r.get(0)?,
        id: Uuid::parse_str(&id).map_err(|e| bad(1, e.to_string()))?,
        owner: r.get(2)?,
        kind: JobKind::parse(&kind).ok_or_else(|| bad(3, format!("unknown kind {kind}")))?,
        state: JobState::parse(&state).ok_or_else(|| bad(4, format!("unknown state {state}")))?,
        spec: serde_json::from_str(&spec).map_err(|e| bad(5, e.to_string()))?,
        created_ms: r.get(6)?,
        started_ms: r.get(7)?,
        finished_ms: r.get(8)?,
        summary: match summary {
            Some(s) => Some(serde_json::from_str(&s).map_err(|e| bad(9, e.to_string()))?),
            None => None,
        },
        reason: r.get(10)?,
        requeued: r.get(11)?,
        note: r.get(12)?,
        disk_bytes: r.get::<_, i64>(13)?.max(0) as u64,
        start_seq: r.get(14)?,
    })
}

impl JobStore for SqliteStore {
    fn insert(&self, job: &NewJob) -> StoreResult<Job> {
        let spec = job.spec.to_string();
        let id = job.id;
        self.with(|c| {
            c.execute(
                "INSERT INTO jobs (id, owner, kind, state, spec, created_ms) \
                 VALUES (?1, ?2, ?3, 'queued', ?4, ?5)",
                params![
                    id.to_string(),
                    job.owner,
                    job.kind.as_str(),
                    spec,
                    job.created_ms
                ],
            )?;
            Ok(())
        })?;
        self.get(id)?
            .ok_or_else(|| StoreError("a job vanished right after it was stored".into()))
    }

    fn get(&self, id: Uuid) -> StoreResult<Option<Job>> {
        self.with(|c| {
            c.query_row(
                &format!("SELECT {COLUMNS} FROM jobs WHERE id = ?1"),
                params![id.to_string()],
                row_to_job,
            )
            .optional()
        })
    }

    fn list(&self, f: &JobFilter) -> StoreResult<Vec<Job>> {
        let mut sql = format!("SELECT {COLUMNS} FROM jobs WHERE 1=1");
        let mut args: Vec<String> = Vec::new();
        if let Some(o) = &f.owner {
            args.push(o.clone());
            sql.push_str(&format!(" AND owner = ?{}", args.len()));
        }
        if let Some(s) = f.state {
            args.push(s.as_str().to_string());
            sql.push_str(&format!(" AND state = ?{}", args.len()));
        }
        match f.limit {
            Some(n) => sql.push_str(&format!(" ORDER BY seq DESC LIMIT {n}")),
            None => sql.push_str(" ORDER BY seq ASC"),
        }
        self.with(|c| {
            let mut st = c.prepare(&sql)?;
            let rows = st.query_map(rusqlite::params_from_iter(args.iter()), row_to_job)?;
            rows.collect()
        })
    }

    fn mark_running(&self, id: Uuid, started_ms: i64, start_seq: i64) -> StoreResult<bool> {
        self.with(|c| {
            let n = c.execute(
                "UPDATE jobs SET state = 'running', started_ms = ?2, start_seq = ?3 \
                 WHERE id = ?1 AND state = 'queued'",
                params![id.to_string(), started_ms, start_seq],
            )?;
            Ok(n == 1)
        })
    }

    fn pause(&self, id: Uuid) -> StoreResult<bool> {
        self.with(|c| {
            let n = c.execute(
                "UPDATE jobs SET state = 'queued' WHERE id = ?1 AND state = 'running'",
                params![id.to_string()],
            )?;
            Ok(n == 1)
        })
    }

    fn finish(&self, id: Uuid, f: &Finish) -> StoreResult<bool> {
        let summary = f.summary.as_ref().map(|s| s.to_string());
        self.with(|c| {
            let n = c.execute(
                "UPDATE jobs SET state = ?2, finished_ms = ?3, summary = ?4, reason = ?5, \
                 note = COALESCE(?6, note), disk_bytes = ?7 \
                 WHERE id = ?1 AND state IN ('queued', 'running')",
                params![
                    id.to_string(),
                    f.state.as_str(),
                    f.finished_ms,
                    summary,
                    f.reason,
                    f.note,
                    f.disk_bytes.min(i64::MAX as u64) as i64
                ],
            )?;
            Ok(n == 1)
        })
    }

    fn requeue_running(&self, note: &str) -> StoreResult<Vec<Job>> {
        let now = super::job::now_ms();
        let ids: Vec<String> = self.with(|c| {
            let tx = c.transaction()?;
            // A job the server stopped under MAX_REQUEUES times already (one that may itself
            // bring the server down) fails instead of running again.
            tx.execute(
                "UPDATE jobs SET state = 'failed', finished_ms = ?2, \
                 reason = 'the server stopped while this job ran, ' || (requeued + 1) || \
                 ' times: not run again (a job that brings the server down?)' \
                 WHERE state = 'running' AND requeued >= ?1",
                params![MAX_REQUEUES, now],
            )?;
            let ids = {
                let mut st = tx.prepare("SELECT id FROM jobs WHERE state = 'running'")?;
                let rows = st.query_map([], |r| r.get::<_, String>(0))?;
                rows.collect::<rusqlite::Result<Vec<_>>>()?
            };
            tx.execute(
                "UPDATE jobs SET state = 'queued', requeued = requeued + 1, \
                 note = ?1 || ' (re-queued ' || (requeued + 1) || ' time' || \
                 CASE WHEN requeued + 1 = 1 THEN '' ELSE 's' END || ')' \
                 WHERE state = 'running'",
                params![note],
            )?;
            tx.commit()?;
            Ok(ids)
        })?;
        let mut out = Vec::new();
        for id in ids {
            if let Ok(u) = Uuid::parse_str(&id)
                && let Some(j) = self.get(u)?
            {
                out.push(j);
            }
        }
        Ok(out)
    }

    fn delete(&self, id: Uuid) -> StoreResult<()> {
        self.with(|c| {
            c.execute("DELETE FROM jobs WHERE id = ?1", params![id.to_string()])?;
            Ok(())
        })
    }

    fn finished_before(&self, ms: i64) -> StoreResult<Vec<Uuid>> {
        let ids: Vec<String> = self.with(|c| {
            let mut st = c.prepare(
                "SELECT id FROM jobs WHERE state IN ('done', 'failed', 'cancelled') \
                 AND finished_ms IS NOT NULL AND finished_ms < ?1",
            )?;
            let rows = st.query_map(params![ms], |r| r.get::<_, String>(0))?;
            rows.collect()
        })?;
        Ok(ids.iter().filter_map(|s| Uuid::parse_str(s).ok()).collect())
    }

    fn disk_used(&self, owner: &str) -> StoreResult<u64> {
        self.with(|c| {
            c.query_row(
                "SELECT COALESCE(SUM(disk_bytes), 0) FROM jobs WHERE owner = ?1",
                params![owner],
                |r| r.get::<_, i64>(0),
            )
        })
        .map(|n| n.max(0) as u64)
    }

    fn set_disk_bytes(&self, id: Uuid, bytes: u64) -> StoreResult<()> {
        self.with(|c| {
            c.execute(
                "UPDATE jobs SET disk_bytes = ?2 WHERE id = ?1",
                params![id.to_string(), bytes.min(i64::MAX as u64) as i64],
            )?;
            Ok(())
        })
    }

    fn max_start_seq(&self) -> StoreResult<i64> {
        self.with(|c| {
            c.query_row("SELECT COALESCE(MAX(start_seq), 0) FROM jobs", [], |r| {
                r.get(0)
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// A new run job of `owner`, created at `created_ms`.
    fn run_job(owner: &str, spec: serde_json::Value, created_ms: i64) -> NewJob {
        NewJob {
            id: Uuid::new_v4(),
            owner: owner.into(),
            kind: JobKind::Run,
            spec,
            created_ms,
        }
    }

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!(
            "soilbin-store-{name}-{}-{}",
            std::process::id(),
            super::super::job::now_ms()
        ));
        std::fs::create_dir_all(&d).expect("temp dir");
        d
    }

    /// Bug: a job the server stopped under was queued again at every start with no limit, so
    /// a job that brings the server down did so at every restart. After MAX_REQUEUES
    /// re-queues it fails with the reason.
    #[test]
    fn a_job_the_server_keeps_stopping_under_fails_after_max_requeues() {
        let d = tmp("requeue-cap");
        let s = SqliteStore::open(&d.join("jobs.sqlite3")).expect("open");
        let a = s.insert(&run_job("alice", json!({}), 1)).expect("insert");
        for k in 0..MAX_REQUEUES {
            assert!(s.mark_running(a.id, 5, k + 1).expect("run"));
            let back = s.requeue_running("the server stopped").expect("requeue");
            assert_eq!(back.len(), 1, "re-queue {}", k + 1);
        }
        assert!(s.mark_running(a.id, 5, MAX_REQUEUES + 1).expect("run"));
        let back = s.requeue_running("the server stopped").expect("requeue");
        assert!(back.is_empty());
        let j = s.get(a.id).expect("get").expect("kept");
        assert_eq!(j.state, JobState::Failed);
        assert!(
            j.reason
                .as_deref()
                .is_some_and(|r| r.contains("not run again")),
            "{:?}",
            j.reason
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn insert_run_finish_requeue() {
        let d = tmp("basic");
        let s = SqliteStore::open(&d.join("jobs.sqlite3")).expect("open");
        let a = s
            .insert(&run_job("ann", json!({"scenario": {}, "seed": null}), 1))
            .expect("insert");
        let b = s.insert(&run_job("bob", json!({}), 2)).expect("insert");
        assert!(b.seq > a.seq);
        assert!(s.mark_running(a.id, 5, 1).expect("run"));
        assert!(!s.mark_running(a.id, 5, 1).expect("run twice"));
        let back = s.requeue_running("the server stopped").expect("requeue");
        assert_eq!(back.len(), 1);
        assert_eq!(back[0].requeued, 1);
        assert_eq!(back[0].state, JobState::Queued);
        assert!(
            back[0]
                .note
                .as_deref()
                .is_some_and(|n| n.contains("1 time"))
        );
        assert!(
            s.finish(
                b.id,
                &Finish {
                    state: JobState::Done,
                    finished_ms: 9,
                    summary: Some(json!({"balls": 3})),
                    reason: None,
                    note: None,
                    disk_bytes: 100,
                }
            )
            .expect("finish")
        );
        let got = s.get(b.id).expect("get").expect("there");
        assert_eq!(got.summary, Some(json!({"balls": 3})));
        assert_eq!(s.disk_used("bob").expect("disk"), 100);
        let only = s
            .list(&JobFilter {
                owner: Some("ann".into()),
                state: Some(JobState::Queued),
                limit: None,
            })
            .expect("list");
        assert_eq!(only.len(), 1);
        assert_eq!(s.finished_before(10).expect("old"), vec![b.id]);
        let _ = std::fs::remove_dir_all(d);
    }
}
