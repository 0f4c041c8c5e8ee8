//! The HTTP handlers of the API and the static page.

use super::auth::{LOCAL_OWNER, valid_owner};
use super::error::{ApiError, ApiResult};
use super::job::{JobKind, JobState};
use super::limits::{check_paths, check_scenario_limits};
use super::store::JobFilter;
use super::study_jobs;
use super::worker::runnable_kinds;
use super::{AppState, Submitted};
use crate::scenario::Scenario;
use crate::scenario::validate::validate;
use crate::study::sweep::{self, SweepSpec};
use axum::Json;
use axum::body::Bytes;
use axum::extract::rejection::{BytesRejection, PathRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use serde_json::{Value, json};
use uuid::Uuid;

/// Parse a job id from the path: a UUID, or 400.
pub fn parse_id(p: Result<Path<String>, PathRejection>) -> ApiResult<Uuid> {
    let Path(s) = p.map_err(|e| ApiError::bad_request(format!("bad path: {e}")).field("id"))?;
    Uuid::parse_str(&s).map_err(|_| {
        ApiError::bad_request(format!(
            "`{}` is not a job id: ids are UUIDs like 67e55044-10b1-426f-9247-bb680e5fe0c8",
            s.chars().take(80).collect::<String>()
        ))
        .field("id")
        .allowed("a UUID")
    })
}

/// The owner a request acts for (401 without a valid token when tokens are on).
pub fn require_owner(
    state: &AppState,
    headers: &HeaderMap,
    query_token: Option<&str>,
) -> ApiResult<Option<String>> {
    state.config.auth.owner(headers, query_token)
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, super::store::StoreError> + Send + 'static,
) -> ApiResult<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(format!("a store task failed: {e}")))?
        .map_err(|e| ApiError::internal(e.to_string()))
}

/// The fields of `POST /api/jobs` for a run.
const RUN_FIELDS: [&str; 4] = ["kind", "owner", "scenario", "seed"];

/// The fields of `POST /api/jobs` for a sweep: a sweep file's fields plus `owner` and `seed`.
const SWEEP_FIELDS: [&str; 9] = [
    "kind",
    "owner",
    "seed",
    "name",
    "base",
    "base_path",
    "vary",
    "combine",
    "replicates",
];

/// The text of `FieldError::message` after "must be", as the allowed range.
fn allowed_of(message: &str) -> Option<String> {
    let m = message.split(", got ").next().unwrap_or(message);
    m.find("must ").map(|k| m[k..].to_string())
}

/// A scenario's field error as an API error; `prefix` is where the scenario sits.
pub(crate) fn field_error(prefix: &str, e: &crate::scenario::FieldError) -> ApiError {
    let mut err = ApiError::invalid(format!("{prefix}.{}", e.field), e.to_string());
    if let Some(a) = allowed_of(&e.message) {
        err = err.allowed(a);
    }
    err
}

/// Parse and check a scenario given inline at `prefix`.
pub(crate) fn parse_scenario(raw: &Value, prefix: &str) -> ApiResult<Scenario> {
    if !raw.is_object() {
        return Err(ApiError::invalid(
            prefix,
            format!("`{prefix}` must be a JSON object (a scenario file's content)"),
        ));
    }
    if crate::study::soil_tests::spec::is_soil_test(raw) {
        return Err(ApiError::invalid(
            format!("{prefix}.kind"),
            format!(
                "`{prefix}` is a soil test file (`kind` {}): soil tests run with `soilbin run` \
                 only; the service takes runs, sweeps, calibrations and loops",
                raw["kind"]
            ),
        ));
    }
    let sc: Scenario = serde_path_to_error::deserialize(raw.clone()).map_err(|e| {
        let path = e.path().to_string();
        let field = if path.is_empty() || path == "." {
            prefix.to_string()
        } else {
            format!("{prefix}.{path}")
        };
        ApiError::invalid(field, format!("{prefix}: {}", e.inner()))
    })?;
    Ok(sc)
}

/// Parse and check a submission without storing anything.
fn check_submission(
    state: &AppState,
    token_owner: Option<String>,
    body: &[u8],
) -> ApiResult<(String, JobKind, Value)> {
    let v: Value = serde_json::from_slice(body).map_err(|e| {
        ApiError::bad_request(format!(
            "the body is not valid JSON ({e}); JSON has no NaN or Infinity, and numbers must fit in a double"
        ))
        .field("body")
    })?;
    let Value::Object(obj) = v else {
        return Err(ApiError::bad_request(
            "the body must be a JSON object {\"kind\": \"run\", \"scenario\": {...}}",
        )
        .field("body"));
    };
    let runnable: Vec<&str> = runnable_kinds().iter().map(|k| k.as_str()).collect();
    let kind_s = obj
        .get("kind")
        .ok_or_else(|| ApiError::invalid("kind", "missing field `kind`").allowed(json!(runnable)))?
        .as_str()
        .ok_or_else(|| {
            ApiError::invalid("kind", "`kind` must be a string").allowed(json!(runnable))
        })?;
    let Some(kind) = JobKind::parse(kind_s) else {
        return Err(ApiError::invalid(
            "kind",
            format!(
                "unknown job kind '{}'",
                kind_s.chars().take(40).collect::<String>()
            ),
        )
        .allowed(json!(runnable)));
    };
    if !runnable_kinds().contains(&kind) {
        return Err(ApiError::invalid(
            "kind",
            format!("job kind '{kind_s}' is not available in this version"),
        )
        .allowed(json!(runnable)));
    }
    let fields: &[&str] = match kind {
        JobKind::Sweep => &SWEEP_FIELDS,
        JobKind::Calibration => &study_jobs::CALIBRATION_FIELDS,
        JobKind::Loop => &study_jobs::LOOP_FIELDS,
        JobKind::Run => &RUN_FIELDS,
    };
    if let Some(k) = obj.keys().find(|k| !fields.contains(&k.as_str())) {
        return Err(ApiError::invalid(
            k.as_str(),
            format!("unknown field `{k}` for a job of kind '{kind_s}'"),
        )
        .allowed(json!(fields)));
    }
    let owner = match (token_owner, obj.get("owner")) {
        (Some(t), None) => t,
        (Some(t), Some(o)) => {
            if o.as_str() != Some(t.as_str()) {
                return Err(ApiError::new(
                    StatusCode::FORBIDDEN,
                    format!("your token belongs to owner `{t}`; a job cannot be submitted for another owner"),
                )
                .field("owner")
                .allowed(json!([t])));
            }
            t
        }
        (None, None) => LOCAL_OWNER.to_string(),
        (None, Some(o)) => match o.as_str() {
            Some(s) if valid_owner(s) => s.to_string(),
            _ => {
                return Err(ApiError::invalid(
                    "owner",
                    "`owner` must be 1 to 64 letters, digits, `_`, `-` or `.`",
                )
                .allowed("1 to 64 letters, digits, `_`, `-` or `.`"));
            }
        },
    };
    let seed = match obj.get("seed") {
        None | Some(Value::Null) => None,
        Some(s) => Some(s.as_u64().ok_or_else(|| {
            ApiError::invalid("seed", "`seed` must be a whole number in [0, 2^64)")
                .allowed("an integer in [0, 18446744073709551615]")
        })?),
    };
    let inputs = state.inputs_dir();
    let limits = &state.config.limits;
    match kind {
        JobKind::Sweep => {
            let mut doc = obj.clone();
            doc.remove("owner");
            doc.remove("seed");
            let doc = Value::Object(doc);
            check_paths(&doc, &inputs, "")?;
            let spec: SweepSpec = serde_path_to_error::deserialize(doc.clone()).map_err(|e| {
                let path = e.path().to_string();
                let field = if path.is_empty() || path == "." {
                    "body".to_string()
                } else {
                    path
                };
                ApiError::invalid(field, format!("sweep: {}", e.inner()))
            })?;
            let mut base = sweep::base_document(&spec, &inputs).map_err(|e| {
                let field = if spec.base_path.is_some() {
                    "base_path"
                } else {
                    "base"
                };
                ApiError::invalid(field, e)
            })?;
            check_paths(&base, &inputs, "base")?;
            if let (Some(s), Some(o)) = (seed, base.as_object_mut()) {
                o.insert("seed".into(), s.into());
            }
            // The base on its own first, for errors that name its field.
            let base_sc = parse_scenario(&base, "base")?;
            validate(&base_sc).map_err(|e| field_error("base", &e))?;
            let runs = sweep::expand(&spec, &base).map_err(|e| {
                let field = e
                    .split(':')
                    .next()
                    .filter(|f| !f.contains(' '))
                    .unwrap_or("vary");
                ApiError::invalid(field.to_string(), e.clone())
            })?;
            for r in &runs {
                // A path can arrive through `vary` too.
                let expanded = serde_json::to_value(&r.scenario).map_err(|e| {
                    ApiError::internal(format!("cannot re-read a sweep point: {e}"))
                })?;
                check_paths(&expanded, &inputs, "base")?;
                check_scenario_limits(&r.scenario, limits, &inputs).map_err(|mut e| {
                    e.error = format!(
                        "point {} ({}): {}",
                        r.point,
                        Value::Object(r.params.clone()),
                        e.error
                    );
                    e.field = e.field.map(|f| f.replacen("scenario", "base", 1));
                    e
                })?;
            }
            Ok((
                owner,
                kind,
                json!({"sweep": doc, "seed": seed, "runs": runs.len()}),
            ))
        }
        JobKind::Calibration => {
            let spec = study_jobs::stored_spec(&obj, seed);
            study_jobs::parse_calibration(&spec, &inputs, Some(limits))?;
            Ok((owner, kind, spec))
        }
        JobKind::Loop => {
            let spec = study_jobs::stored_spec(&obj, seed);
            study_jobs::parse_loop(&spec, &inputs, Some(limits))?;
            Ok((owner, kind, spec))
        }
        JobKind::Run => {
            let raw = obj
                .get("scenario")
                .ok_or_else(|| ApiError::invalid("scenario", "missing field `scenario`"))?;
            let mut sc = parse_scenario(raw, "scenario")?;
            if let Some(s) = seed {
                sc.seed = s;
            }
            validate(&sc).map_err(|e| field_error("scenario", &e))?;
            check_paths(raw, &inputs, "scenario")?;
            check_scenario_limits(&sc, limits, &inputs)?;
            Ok((owner, kind, json!({"scenario": raw, "seed": seed})))
        }
    }
}

/// `POST /api/jobs`.
pub async fn submit(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: Result<Bytes, BytesRejection>,
) -> ApiResult<Response> {
    let token_owner = require_owner(&state, &headers, None)?;
    let body = body.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!(
                    "the body is larger than this service accepts ({} bytes)",
                    state.config.limits.max_body_bytes
                ),
            )
            .field("body")
            .allowed(format!(
                "at most {} bytes",
                state.config.limits.max_body_bytes
            ))
        } else {
            ApiError::bad_request(format!("cannot read the body: {e}")).field("body")
        }
    })?;
    let st = state.clone();
    let (owner, kind, spec) =
        tokio::task::spawn_blocking(move || check_submission(&st, token_owner, &body))
            .await
            .map_err(|e| {
                ApiError::internal(format!("the check of the submission failed: {e}"))
            })??;
    let quota = state.config.limits.max_disk_per_owner_bytes;
    let used = {
        let st = state.clone();
        let o = owner.clone();
        blocking(move || st.store.disk_used(&o)).await?
    };
    if used >= quota {
        return Err(ApiError::new(
            StatusCode::INSUFFICIENT_STORAGE,
            format!(
                "owner `{owner}` keeps {:.1} MB of results, at the limit of {:.1} MB (--max-disk-per-owner-mb): delete old results or wait for them to expire",
                used as f64 / 1048576.0,
                quota as f64 / 1048576.0
            ),
        )
        .field("owner")
        .allowed(format!("at most {:.1} MB of results per owner", quota as f64 / 1048576.0)));
    }
    let Submitted { job, position } = state.clone().admit(owner, kind, spec).await?;
    let location = format!("/api/jobs/{}", job.id);
    let mut resp = (
        StatusCode::CREATED,
        Json(json!({
            "id": job.id.to_string(),
            "location": location,
            "state": "queued",
            "position": position,
        })),
    )
        .into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        resp.headers_mut().insert(header::LOCATION, v);
    }
    Ok(resp)
}

/// Query of `GET /api/jobs`.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ListQuery {
    /// Only this owner's jobs.
    pub owner: Option<String>,
    /// Only jobs in this state.
    pub state: Option<String>,
    /// At most this many, newest first.
    pub limit: Option<usize>,
}

/// The most jobs one `GET /api/jobs?limit=N` lists.
pub const MAX_LIST_LIMIT: usize = 100_000;

/// `GET /api/jobs`.
pub async fn list(
    State(state): State<AppState>,
    headers: HeaderMap,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> ApiResult<Json<Value>> {
    require_owner(&state, &headers, None)?;
    let Query(q) = q.map_err(|e| {
        ApiError::bad_request(format!("bad query: {}", e.body_text()))
            .allowed(json!(["owner", "state", "limit"]))
    })?;
    let st = match &q.state {
        None => None,
        Some(s) => Some(JobState::parse(s).ok_or_else(|| {
            ApiError::bad_request(format!(
                "unknown state `{}`",
                s.chars().take(40).collect::<String>()
            ))
            .field("state")
            .allowed(json!(JobState::ALL.map(|s| s.as_str())))
        })?),
    };
    if let Some(n) = q.limit
        && !(1..=MAX_LIST_LIMIT).contains(&n)
    {
        return Err(ApiError::bad_request(format!(
            "limit must be in [1, {MAX_LIST_LIMIT}], got {n}"
        ))
        .field("limit")
        .allowed(format!("1 to {MAX_LIST_LIMIT}")));
    }
    let filter = JobFilter {
        owner: q.owner.clone(),
        state: st,
        limit: q.limit,
    };
    let s2 = state.clone();
    let jobs = blocking(move || s2.store.list(&filter)).await?;
    let positions = state.positions();
    let live = state.all_progress();
    let views: Vec<Value> = jobs
        .iter()
        .map(|j| j.to_json(positions.get(&j.id).copied(), live.get(&j.id)))
        .collect();
    Ok(Json(json!({"jobs": views, "count": views.len()})))
}

async fn load_job(state: &AppState, id: Uuid) -> ApiResult<super::job::Job> {
    let st = state.clone();
    blocking(move || st.store.get(id))
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no job {id}")).field("id"))
}

/// `GET /api/jobs/{id}`.
pub async fn get_job(
    State(state): State<AppState>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<Value>> {
    require_owner(&state, &headers, None)?;
    let id = parse_id(id)?;
    let job = load_job(&state, id).await?;
    Ok(Json(state.job_view(&job)))
}

/// `DELETE /api/jobs/{id}`: cancel a queued or running job.
pub async fn cancel_job(
    State(state): State<AppState>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<Value>> {
    let who = require_owner(&state, &headers, None)?;
    let id = parse_id(id)?;
    let job = load_job(&state, id).await?;
    if let Some(w) = &who
        && *w != job.owner
    {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            format!(
                "job {id} belongs to `{}`; you can cancel only your own jobs",
                job.owner
            ),
        )
        .field("id"));
    }
    if job.state.is_terminal() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            format!("job {id} has already ended ({})", job.state.as_str()),
        )
        .field("id"));
    }
    let st = state.clone();
    tokio::task::spawn_blocking(move || st.cancel(id))
        .await
        .map_err(|e| ApiError::internal(format!("cancel failed: {e}")))??;
    // Wait (up to 2 s) until the worker has let go of it, so the reply is the truth.
    for _ in 0..100 {
        if !state.is_live(id) {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    let job = load_job(&state, id).await?;
    Ok(Json(state.job_view(&job)))
}

/// The files of a job's result folder, as relative names with `/`.
fn listing(dir: &std::path::Path) -> Vec<(String, u64)> {
    let mut out = Vec::new();
    let mut stack = vec![(dir.to_path_buf(), String::new(), 0)];
    while let Some((d, prefix, depth)) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd.flatten() {
            let Some(name) = e.file_name().to_str().map(str::to_string) else {
                continue;
            };
            // Links are not followed nor served.
            let Ok(m) = std::fs::symlink_metadata(e.path()) else {
                continue;
            };
            let rel = format!("{prefix}{name}");
            if m.is_dir() && depth < 4 {
                stack.push((e.path(), format!("{rel}/"), depth + 1));
            } else if m.is_file() {
                out.push((rel, m.len()));
            }
        }
    }
    out.sort();
    out
}

/// Content type by extension.
fn content_type(name: &str) -> &'static str {
    let ext = name.rsplit('.').next().unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "svg" => "image/svg+xml",
        "csv" => "text/csv; charset=utf-8",
        "json" => "application/json",
        "vtu" | "vtp" | "pvd" | "vtm" | "xml" => "application/xml",
        "txt" | "log" => "text/plain; charset=utf-8",
        "md" => "text/markdown; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// `GET /api/jobs/{id}/files`.
pub async fn list_files(
    State(state): State<AppState>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
) -> ApiResult<Json<Value>> {
    require_owner(&state, &headers, None)?;
    let id = parse_id(id)?;
    let job = load_job(&state, id).await?;
    let dir = state.job_dir(id);
    let files = tokio::task::spawn_blocking(move || listing(&dir))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    let files: Vec<Value> = files
        .into_iter()
        .map(|(n, b)| {
            json!({
                "name": n, "bytes": b, "content_type": content_type(&n),
                "url": format!("/api/jobs/{id}/files/{n}"),
            })
        })
        .collect();
    Ok(Json(
        json!({"id": id.to_string(), "state": job.state.as_str(), "files": files}),
    ))
}

async fn serve_file(state: &AppState, id: Uuid, name: &str) -> ApiResult<Response> {
    let job = load_job(state, id).await?;
    let dir = state.job_dir(id);
    let d2 = dir.clone();
    let files = tokio::task::spawn_blocking(move || listing(&d2))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    // Only a name from the listing is served: no path of the request reaches the disk.
    let Some((rel, _)) = files.iter().find(|(n, _)| n == name) else {
        let shown: String = name.chars().take(120).collect();
        let err = if job.state.is_terminal() {
            ApiError::not_found(format!("job {id} has no file `{shown}`"))
        } else {
            ApiError::not_found(format!(
                "job {id} has no file `{shown}` yet (it is {})",
                job.state.as_str()
            ))
        };
        return Err(err
            .field("name")
            .allowed(json!(files.iter().map(|f| f.0.clone()).collect::<Vec<_>>())));
    };
    let path = dir.join(rel);
    let bytes = tokio::task::spawn_blocking(move || std::fs::read(path))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?
        .map_err(|e| ApiError::internal(format!("cannot read {rel}: {e}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, content_type(rel)),
            (header::CACHE_CONTROL, "no-store"),
        ],
        bytes,
    )
        .into_response())
}

/// `GET /api/jobs/{id}/files/{*name}`.
pub async fn get_file(
    State(state): State<AppState>,
    headers: HeaderMap,
    p: Result<Path<(String, String)>, PathRejection>,
) -> ApiResult<Response> {
    require_owner(&state, &headers, None)?;
    let Path((id, name)) =
        p.map_err(|e| ApiError::bad_request(format!("bad path: {e}")).field("name"))?;
    let id = parse_id(Ok(Path(id)))?;
    serve_file(&state, id, &name).await
}

/// `GET /api/jobs/{id}/result`: the job's result document (`result.json` of a run or a
/// sweep, `calibration.json` of a calibration, `report.json` of a loop).
pub async fn get_result(
    State(state): State<AppState>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
) -> ApiResult<Response> {
    require_owner(&state, &headers, None)?;
    let id = parse_id(id)?;
    let job = load_job(&state, id).await?;
    serve_file(&state, id, job.kind.result_file()).await
}

/// `GET /api/jobs/{id}/timeseries.csv`.
pub async fn get_timeseries(
    State(state): State<AppState>,
    headers: HeaderMap,
    id: Result<Path<String>, PathRejection>,
) -> ApiResult<Response> {
    require_owner(&state, &headers, None)?;
    let id = parse_id(id)?;
    serve_file(&state, id, "timeseries.csv").await
}

/// `GET /api/health`.
pub async fn health(State(state): State<AppState>) -> Json<Value> {
    Json(state.health())
}

/// The repository's example scenarios and sweeps (`examples/*.json`), embedded at compile
/// time.
pub const EXAMPLES: &[(&str, &str)] = &[
    (
        "blade-bonded",
        include_str!("../../examples/blade-bonded.json"),
    ),
    ("settle-box", include_str!("../../examples/settle-box.json")),
    ("tine-small", include_str!("../../examples/tine-small.json")),
    ("study-cone", include_str!("../../examples/study-cone.json")),
    (
        "study-cone-stiffness",
        include_str!("../../examples/study-cone-stiffness.json"),
    ),
    ("study-tine", include_str!("../../examples/study-tine.json")),
    (
        "study-tine-fast",
        include_str!("../../examples/study-tine-fast.json"),
    ),
    (
        "study-tine-depths",
        include_str!("../../examples/study-tine-depths.json"),
    ),
    (
        "study-tine-field-speeds",
        include_str!("../../examples/study-tine-field-speeds.json"),
    ),
];

/// The examples ready to submit: `{name, kind, description, scenario}`, where `scenario` is
/// the body's scenario (a run) or the sweep document with its `base_path` replaced by the
/// embedded base (a sweep).
pub fn example_list() -> Vec<Value> {
    let parsed: Vec<(&str, Value)> = EXAMPLES
        .iter()
        .filter_map(|(n, t)| serde_json::from_str(t).ok().map(|v| (*n, v)))
        .collect();
    parsed
        .iter()
        .map(|(name, doc)| {
            let mut doc = doc.clone();
            let kind = if sweep::is_sweep(&doc) {
                "sweep"
            } else {
                "run"
            };
            if let Some(bp) = doc
                .get("base_path")
                .and_then(Value::as_str)
                .map(str::to_string)
                && let Some((_, base)) = parsed.iter().find(|(n, _)| format!("{n}.json") == bp)
                && let Some(o) = doc.as_object_mut()
            {
                o.remove("base_path");
                o.insert("base".into(), base.clone());
            }
            json!({
                "name": name,
                "kind": kind,
                "description": doc.get("name").cloned().unwrap_or(Value::Null),
                "scenario": doc,
            })
        })
        .collect()
}

/// `GET /api/examples`.
pub async fn examples() -> Json<Value> {
    Json(json!({"examples": example_list()}))
}

const INDEX_HTML: &str = include_str!("../../static/index.html");
const APP_JS: &str = include_str!("../../static/app.js");
const STYLE_CSS: &str = include_str!("../../static/style.css");

fn static_file(body: &'static str, ctype: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, ctype),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

/// `GET /`.
pub async fn index() -> Response {
    static_file(INDEX_HTML, "text/html; charset=utf-8")
}

/// `GET /app.js`.
pub async fn app_js() -> Response {
    static_file(APP_JS, "text/javascript; charset=utf-8")
}

/// `GET /style.css`.
pub async fn style_css() -> Response {
    static_file(STYLE_CSS, "text/css; charset=utf-8")
}

/// Any other path: a JSON 404.
pub async fn fallback(uri: axum::http::Uri) -> ApiError {
    let p: String = uri.path().chars().take(200).collect();
    ApiError::not_found(format!(
        "no route `{p}`: see /api/health, /api/jobs and /api/examples"
    ))
}

/// A JSON 405 for a known path with the wrong method.
pub async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method not allowed on this route",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every scenario and sweep example is offered by the service (soil test files run with
    /// `soilbin run` only, and are not).
    #[test]
    fn every_example_file_is_embedded() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples");
        let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
            .expect("examples/")
            .flatten()
            .filter(|e| {
                let doc: Value = std::fs::read_to_string(e.path())
                    .ok()
                    .and_then(|t| serde_json::from_str(&t).ok())
                    .unwrap_or(Value::Null);
                !crate::study::soil_tests::spec::is_soil_test(&doc)
            })
            .filter_map(|e| {
                let n = e.file_name().to_string_lossy().into_owned();
                n.strip_suffix(".json").map(str::to_string)
            })
            .collect();
        on_disk.sort();
        let mut embedded: Vec<String> = EXAMPLES.iter().map(|e| e.0.to_string()).collect();
        embedded.sort();
        assert_eq!(
            on_disk, embedded,
            "add each examples/*.json to EXAMPLES in src/service/handlers.rs"
        );
        for e in example_list() {
            let name = e["name"].as_str().unwrap_or("");
            if e["kind"] == "sweep" {
                let spec: SweepSpec = serde_json::from_value(e["scenario"].clone())
                    .unwrap_or_else(|err| panic!("{name}: {err}"));
                assert!(
                    spec.base.is_some() && spec.base_path.is_none(),
                    "{name}: base inlined"
                );
            } else {
                let _: Scenario = serde_json::from_value(e["scenario"].clone())
                    .unwrap_or_else(|err| panic!("{name}: {err}"));
            }
        }
    }

    #[test]
    fn allowed_ranges() {
        assert_eq!(
            allowed_of("must be in [0, 1e4] s, got -1").as_deref(),
            Some("must be in [0, 1e4] s")
        );
        assert_eq!(allowed_of("set x or y"), None);
    }
}
