//! Hostile and unlucky input: malformed bodies, unknown fields, NaN and infinities, negative
//! sizes, a bed too large, a body too large, path tricks in ids and file names, file paths
//! that would read the server's files; and jobs that panic, go unstable, meet a full disk or
//! lose their event client. Every rejection is a JSON error; the server stays up.

mod common_service;

use common_service::*;
use serde_json::{Value, json};
use soilbin::service::worker::{Executor, execute_job};
use std::sync::Arc;
use std::time::Duration;

fn assert_error(r: &Resp, status: u16, field: Option<&str>, needle: &str) -> Value {
    assert_eq!(r.status, status, "{}", r.text());
    assert!(
        r.header("content-type")
            .is_some_and(|t| t.starts_with("application/json")),
        "error bodies are JSON: {:?}",
        r.headers
    );
    let e = r.json();
    let msg = e["error"]
        .as_str()
        .unwrap_or_else(|| panic!("no error text: {e}"));
    assert!(
        msg.to_lowercase().contains(&needle.to_lowercase()),
        "`{msg}` should mention `{needle}`"
    );
    if let Some(f) = field {
        assert_eq!(e["field"], json!(f), "{e}");
    }
    assert!(
        e.as_object().is_some_and(|o| o.contains_key("allowed")),
        "{e}"
    );
    e
}

#[test]
fn malformed_and_hostile_submissions_are_rejected_and_nothing_is_stored() {
    let d = tmp("hostile");
    let mut cfg = test_config(&d);
    cfg.limits.max_body_bytes = 64 * 1024;
    cfg.limits.max_balls = 50_000;
    let srv = InProc::start(cfg, None);
    let c = srv.client();
    let raw = |body: &str| c.send("POST", "/api/jobs", Some(body.as_bytes()));
    let sc = tiny_box(0.01).to_string();
    // Not JSON at all, or JSON with what JSON does not have.
    assert_error(&raw("{"), 400, Some("body"), "not valid JSON");
    assert_error(&raw(""), 400, Some("body"), "not valid JSON");
    let with = |from: &str, to: &str| sc.replacen(from, to, 1);
    for bad in ["NaN", "Infinity", "-Infinity", "1e400", "-1e999"] {
        let body = format!(
            r#"{{"kind": "run", "scenario": {}}}"#,
            with("\"duration_s\":0.01", &format!("\"duration_s\":{bad}"))
        );
        assert!(body.contains(bad), "{body}");
        assert_error(&raw(&body), 400, Some("body"), "not valid JSON");
    }
    assert_error(&raw("[1, 2]"), 400, Some("body"), "JSON object");
    assert_error(&raw("\"run\""), 400, Some("body"), "JSON object");
    // Unknown fields, at the top and deep in the scenario.
    let e = assert_error(
        &raw(&format!(
            r#"{{"kind": "run", "scenario": {sc}, "colour": "red"}}"#
        )),
        422,
        Some("colour"),
        "unknown field",
    );
    assert_eq!(e["allowed"], json!(["kind", "owner", "scenario", "seed"]));
    let e = assert_error(
        &raw(&format!(
            r#"{{"kind": "run", "scenario": {}}}"#,
            with("\"mu\":0.5", "\"mu\":0.5,\"glue\":1")
        )),
        422,
        None,
        "unknown field `glue`",
    );
    assert!(
        e["field"]
            .as_str()
            .unwrap_or("")
            .starts_with("scenario.soil"),
        "{e}"
    );
    // Kinds.
    assert_error(
        &raw(&format!(r#"{{"scenario": {sc}}}"#)),
        422,
        Some("kind"),
        "missing",
    );
    // Studies are runnable now; one without its measured data is refused for that.
    for k in ["calibration", "loop"] {
        let r = raw(&format!(r#"{{"kind": "{k}", "scenario": {sc}}}"#));
        assert_error(&r, 422, Some("measured"), "missing field `measured`");
    }
    let e = assert_error(
        &raw(&format!(r#"{{"kind": "bake", "scenario": {sc}}}"#)),
        422,
        Some("kind"),
        "unknown job kind",
    );
    assert_eq!(e["allowed"], json!(["run", "sweep", "calibration", "loop"]));
    // Sweeps: their own fields, their own base, and no way to a server file through `vary`
    // or `base_path`.
    let e = assert_error(
        &raw(&format!(r#"{{"kind": "sweep", "scenario": {sc}}}"#)),
        422,
        Some("scenario"),
        "unknown field",
    );
    assert!(
        e["allowed"]
            .as_array()
            .is_some_and(|a| a.contains(&json!("vary"))),
        "{e}"
    );
    let base = tiny_box(0.01);
    let sweep = |vary: Value| json!({"kind": "sweep", "base": base, "vary": vary});
    assert_error(
        &c.post("/api/jobs", &sweep(json!({}))),
        422,
        Some("vary"),
        "at least one",
    );
    assert_error(
        &c.post("/api/jobs", &sweep(json!({"run.duration_s": [0.01, -1.0]}))),
        422,
        None,
        "duration_s",
    );
    assert_error(
        &c.post(
            "/api/jobs",
            &sweep(json!({"soil.packing": [{"kind": "lammps_data", "path": "/etc/passwd"}]})),
        ),
        422,
        Some("vary.soil.packing[0].path"),
        "absolute",
    );
    assert_error(
        &c.post(
            "/api/jobs",
            &json!({"kind": "sweep", "base_path": "../../etc/passwd", "vary": {"seed": [1]}}),
        ),
        422,
        Some("base_path"),
        "..",
    );
    assert_error(
        &raw(&format!(r#"{{"kind": "bake", "scenario": {sc}}}"#)),
        422,
        Some("kind"),
        "unknown job kind",
    );
    assert_error(
        &raw(&format!(r#"{{"kind": 7, "scenario": {sc}}}"#)),
        422,
        Some("kind"),
        "string",
    );
    // Wrong types and ranges.
    assert_error(
        &raw(r#"{"kind": "run", "scenario": 3}"#),
        422,
        Some("scenario"),
        "object",
    );
    assert_error(
        &raw(&format!(
            r#"{{"kind": "run", "scenario": {sc}, "seed": -1}}"#
        )),
        422,
        Some("seed"),
        "whole number",
    );
    assert_error(
        &raw(&format!(
            r#"{{"kind": "run", "scenario": {sc}, "owner": "../root"}}"#
        )),
        422,
        Some("owner"),
        "letters",
    );
    let mut neg = tiny_box(0.01);
    neg["soil"]["packing"]["radius_m"]["min"] = json!(-0.006);
    let e = assert_error(
        &c.post("/api/jobs", &json!({"kind": "run", "scenario": neg})),
        422,
        Some("scenario.soil.packing.radius_m.min"),
        "must be",
    );
    assert!(
        e["allowed"]
            .as_str()
            .is_some_and(|a| a.starts_with("must be")),
        "{e}"
    );
    let mut neg = tiny_box(0.01);
    neg["container"]["hi_m"] = json!([-0.1, 0.1, 0.2]);
    assert_error(
        &c.post("/api/jobs", &json!({"kind": "run", "scenario": neg})),
        422,
        None,
        "container",
    );
    let mut neg = tiny_box(-1.0);
    neg["name"] = json!("negative duration");
    assert_error(
        &c.post("/api/jobs", &json!({"kind": "run", "scenario": neg})),
        422,
        Some("scenario.run.duration_s"),
        "must be",
    );
    let mut huge = tiny_box(0.01);
    huge["soil"]["packing"]["hi_m"] = json!([1e300, 1e300, 1e300]);
    assert_error(
        &c.post("/api/jobs", &json!({"kind": "run", "scenario": huge})),
        422,
        None,
        "must be",
    );
    // A bed too large for the operator's limit (50,000 balls here) though within the
    // format's own: a metre cube of 4 mm balls (about 1.8 million), and a count beyond it.
    let mut big = tiny_box(0.01);
    big["soil"]["packing"]["hi_m"] = json!([1.0, 1.0, 1.0]);
    big["container"]["hi_m"] = json!([1.0, 1.0, 1.5]);
    big["soil"]["packing"]["radius_m"] = json!({"min": 0.004, "max": 0.004});
    let e = assert_error(
        &c.post("/api/jobs", &json!({"kind": "run", "scenario": big})),
        422,
        Some("scenario.soil.packing"),
        "--max-balls",
    );
    assert_eq!(e["allowed"], "at most 50000 balls");
    let mut tiny_balls = tiny_box(0.01);
    tiny_balls["soil"]["packing"]["radius_m"] = json!({"min": 1e-300, "max": 1e-300});
    let r = c.post("/api/jobs", &json!({"kind": "run", "scenario": tiny_balls}));
    assert_eq!(r.status, 422, "{}", r.text());
    // Files of the server: absolute paths, `..`, and names outside the inputs folder.
    for (p, why) in [
        ("/etc/passwd", "absolute"),
        ("../../etc/passwd", ".."),
        ("beds/../../jobs.sqlite3", ".."),
        ("missing.data", "names no file"),
    ] {
        let mut s = tiny_box(0.01);
        s["soil"]["packing"] = json!({"kind": "lammps_data", "path": p});
        assert_error(
            &c.post("/api/jobs", &json!({"kind": "run", "scenario": s})),
            422,
            Some("scenario.soil.packing.path"),
            why,
        );
    }
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink("/etc/hostname", srv.data_dir.join("inputs/link.data"))
            .expect("symlink");
        let mut s = tiny_box(0.01);
        s["soil"]["packing"] = json!({"kind": "lammps_data", "path": "link.data"});
        assert_error(
            &c.post("/api/jobs", &json!({"kind": "run", "scenario": s})),
            422,
            Some("scenario.soil.packing.path"),
            "symbolic link",
        );
    }
    // A body over the limit: 413, JSON.
    let mut fat = tiny_box(0.01);
    fat["name"] = json!("x".repeat(100 * 1024));
    assert_error(
        &c.post("/api/jobs", &json!({"kind": "run", "scenario": fat})),
        413,
        Some("body"),
        "larger",
    );
    // Nothing was stored, and the server is fine.
    assert_eq!(c.get("/api/jobs").json()["count"], 0);
    assert_eq!(
        std::fs::read_dir(srv.data_dir.join("jobs"))
            .expect("jobs")
            .count(),
        0
    );
    assert_eq!(c.get("/api/health").json()["status"], "ok");
}

#[test]
fn path_tricks_in_ids_and_file_names_get_json_errors() {
    let d = tmp("paths");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let id = c.submit(&tiny_box(0.02));
    c.wait_for(&id, &["done"], Duration::from_secs(30));
    std::fs::write(srv.data_dir.join("secret.txt"), "do not serve").expect("write");
    let other = uuid::Uuid::new_v4();
    let cases: Vec<(String, u16)> = vec![
        ("/api/jobs/../../etc/passwd".into(), 404),
        ("/api/jobs/..%2f..%2fetc%2fpasswd".into(), 400),
        ("/api/jobs/%2e%2e".into(), 400),
        ("/api/jobs/not-a-uuid".into(), 400),
        (format!("/api/jobs/{id}%00"), 400),
        (format!("/api/jobs/{other}"), 404),
        (format!("/api/jobs/{other}/result"), 404),
        (format!("/api/jobs/{id}/files/../x"), 404),
        (format!("/api/jobs/{id}/files/../../secret.txt"), 404),
        (format!("/api/jobs/{id}/files/..%2f..%2fsecret.txt"), 404),
        (format!("/api/jobs/{id}/files/%2fetc%2fpasswd"), 404),
        (format!("/api/jobs/{id}/files//etc/passwd"), 404),
        (format!("/api/jobs/{id}/files/plots/../result.json"), 404),
        (format!("/api/jobs/{id}/files/plots"), 404),
        (format!("/api/jobs/{id}/files/nothing.svg"), 404),
        ("/api/jobs/".into(), 404),
        ("/etc/passwd".into(), 404),
        ("/static/../Cargo.toml".into(), 404),
    ];
    for (path, status) in cases {
        let r = c.get(&path);
        assert_eq!(r.status, status, "{path}: {}", r.text());
        let e = r.json();
        assert!(e["error"].is_string(), "{path}: {e}");
        assert!(
            !r.text().contains("do not serve") && !r.text().contains("root:"),
            "{path}"
        );
    }
    let r = c.get("/api/jobs/not-a-uuid");
    assert_eq!(r.json()["field"], "id");
    // Bug: any `limit` went into the query as written, even past SQLite's 64-bit integers;
    // 0 and an overlong one are now refused, naming the parameter.
    for bad in ["0", "18446744073709551615", "100001"] {
        let r = c.get(&format!("/api/jobs?limit={bad}"));
        assert_error(&r, 400, Some("limit"), "limit must be in [1, 100000]");
    }
    assert_eq!(c.get("/api/jobs?limit=5").status, 200);
    let ok = c.get(&format!("/api/jobs/{id}/files/result.json"));
    assert_eq!(ok.status, 200);
    assert_eq!(ok.header("content-type"), Some("application/json"));
    assert_eq!(c.delete("/api/jobs/not-a-uuid").status, 400);
}

#[test]
fn a_panicking_job_fails_with_its_reason_and_the_server_goes_on() {
    let d = tmp("panic");
    let exec: Executor = Arc::new(|job, env, obs| {
        if job.spec["scenario"]["name"] == "panic please" {
            panic!("the engine met an impossible state");
        }
        execute_job(job, env, obs)
    });
    let srv = InProc::start(test_config(&d), Some(exec));
    let c = srv.client();
    let mut bad = tiny_box(0.02);
    bad["name"] = json!("panic please");
    let id = c.submit(&bad);
    let j = c.wait_for(&id, &["failed", "done"], Duration::from_secs(30));
    assert_eq!(j["state"], "failed");
    let reason = j["reason"].as_str().unwrap_or("");
    assert!(
        reason.contains("panicked") && reason.contains("impossible state"),
        "{reason}"
    );
    let evs = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None).collect(10);
    assert_eq!(evs.last().map(|e| e.name.as_str()), Some("failed"));
    let ok = c.submit(&tiny_box(0.02));
    assert_eq!(
        c.wait_for(&ok, &["done", "failed"], Duration::from_secs(30))["state"],
        "done"
    );
    assert_eq!(c.get("/api/health").json()["status"], "ok");
}

#[test]
fn an_unstable_run_fails_with_its_reason() {
    let d = tmp("unstable");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let mut sc = tiny_box(0.5);
    sc["run"]["time_step"] = json!({"kind": "fixed", "dt_s": 0.02});
    sc["soil"]["packing"]["hi_m"] = json!([0.1, 0.1, 0.05]);
    let id = c.submit(&sc);
    let j = c.wait_for(&id, &["failed", "done"], Duration::from_secs(30));
    assert_eq!(j["state"], "failed", "{j}");
    assert!(
        j["reason"].as_str().unwrap_or("").contains("unstable"),
        "{j}"
    );
    // Its partial result says why, too.
    let r = c.get(&format!("/api/jobs/{id}/result")).json();
    assert_eq!(r["status"], "unstable");
    let ok = c.submit(&tiny_box(0.02));
    assert_eq!(
        c.wait_for(&ok, &["done", "failed"], Duration::from_secs(30))["state"],
        "done"
    );
}

#[cfg(target_os = "linux")]
#[test]
fn a_full_disk_fails_the_job_not_the_server() {
    let d = tmp("full");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let blocker = c.submit(&tiny_box(200.0));
    c.wait_for(&blocker, &["running"], Duration::from_secs(30));
    let victim = c.submit(&tiny_box(0.02));
    // Its result folder sits on a "disk" where every write fails with ENOSPC.
    let dir = srv.data_dir.join("jobs").join(&victim);
    std::fs::create_dir_all(&dir).expect("dir");
    std::os::unix::fs::symlink("/dev/full", dir.join("result.json")).expect("symlink");
    assert_eq!(c.delete(&format!("/api/jobs/{blocker}")).status, 200);
    let j = c.wait_for(&victim, &["failed", "done"], Duration::from_secs(30));
    assert_eq!(j["state"], "failed", "{j}");
    let reason = j["reason"].as_str().unwrap_or("");
    assert!(
        reason.contains("No space left") || reason.contains("cannot write"),
        "{reason}"
    );
    // The link is not listed or served.
    let files = c.get(&format!("/api/jobs/{victim}/files")).json();
    assert!(!files.to_string().contains("result.json"), "{files}");
    assert_eq!(c.get(&format!("/api/jobs/{victim}/result")).status, 404);
    let ok = c.submit(&tiny_box(0.02));
    assert_eq!(
        c.wait_for(&ok, &["done", "failed"], Duration::from_secs(30))["state"],
        "done"
    );
}

#[test]
fn an_event_client_that_disconnects_does_not_disturb_the_job() {
    let d = tmp("sse");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let id = c.submit(&tiny_box(5.0));
    {
        let mut sse = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None);
        let mut seen = 0;
        while seen < 3 {
            sse.next().expect("an event");
            seen += 1;
        }
        // Dropped here, mid-stream.
    }
    for _ in 0..5 {
        let mut sse = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None);
        sse.next().expect("the current state");
    }
    let mut sse = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None);
    let first = sse.next().expect("state");
    assert_eq!(first.name, "state");
    let evs = sse.collect(1_000_000);
    assert_eq!(
        evs.last().map(|e| e.name.as_str()),
        Some("done"),
        "the job finished"
    );
    let j = c.job(&id);
    assert_eq!(j["state"], "done");
    assert!(j["summary"]["steps"].as_u64().unwrap_or(0) > 1000);
    assert_eq!(srv.shared.hub.open_channels(), 0);
}
