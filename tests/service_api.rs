//! The service's API over real HTTP on loopback: the spec and the router agree, a run from
//! submission to result through the same code path as `soilbin run`, live events, cancel,
//! the fair queue under 200 concurrent submissions with tokens, filters, and the limits.

mod common_service;

use common_service::*;
use serde_json::{Value, json};
use soilbin::runner::Status;
use soilbin::service::auth::Auth;
use soilbin::service::worker::{Executor, JobStep};
use soilbin::study::Executed;
use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn spec_routes() -> BTreeSet<(String, String)> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/api/openapi.yaml"))
        .expect("api/openapi.yaml");
    let doc: Value = serde_yaml::from_str(&text).expect("openapi.yaml parses as YAML");
    assert!(doc["openapi"].as_str().is_some_and(|v| v.starts_with("3.")));
    let mut out = BTreeSet::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for (k, _) in item.as_object().expect("path item") {
            if ["get", "post", "put", "delete", "patch"].contains(&k.as_str()) {
                out.insert((k.clone(), path.clone()));
            }
        }
    }
    out
}

#[test]
fn openapi_spec_and_router_agree() {
    let spec = spec_routes();
    let routes: BTreeSet<(String, String)> = soilbin::service::ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    assert_eq!(spec, routes, "api/openapi.yaml and service::ROUTES differ");
    // Every listed route is served by the router (not its fallback), and nothing else is.
    let d = tmp("routes");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let fake = uuid::Uuid::new_v4().to_string();
    for (m, p) in &routes {
        let path = p
            .replace("{id}", &fake)
            .replace("{name}", "plots/forces.svg");
        let body = (m == "post").then(|| b"{}".to_vec());
        let r = c.send(&m.to_uppercase(), &path, body.as_deref());
        assert_ne!(r.status, 405, "{m} {path}: {}", r.text());
        if r.status == 404 {
            let e = r.json();
            assert!(
                !e["error"].as_str().unwrap_or("").starts_with("no route"),
                "{m} {path} is not routed: {e}"
            );
        }
    }
    let r = c.get("/api/nothing-here");
    assert_eq!(r.status, 404);
    assert!(
        r.json()["error"]
            .as_str()
            .unwrap_or("")
            .starts_with("no route")
    );
    let r = c.send("PUT", "/api/jobs", Some(b"{}"));
    assert_eq!(r.status, 405);
    assert!(r.json()["error"].is_string());
}

#[test]
fn a_run_from_submission_to_result_matches_soilbin_run() {
    let d = tmp("lifecycle");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let sc = tiny_blade(0.3);
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": sc, "owner": "ann"}),
    );
    assert_eq!(r.status, 201, "{}", r.text());
    let body = r.json();
    let id = body["id"].as_str().expect("id").to_string();
    assert_eq!(body["location"], json!(format!("/api/jobs/{id}")));
    assert_eq!(
        r.header("location"),
        Some(format!("/api/jobs/{id}").as_str())
    );
    let mut sse = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None);
    let first = sse.next().expect("a first event");
    assert_eq!(first.name, "state", "the current state comes first");
    assert_eq!(first.data["id"], json!(id));
    let events = sse.collect(100_000);
    let names: BTreeSet<&str> = events.iter().map(|e| e.name.as_str()).collect();
    for n in ["progress", "forces", "done"] {
        assert!(names.contains(n), "no `{n}` event in {names:?}");
    }
    let last = events.last().expect("events");
    assert_eq!(last.name, "done");
    let forces: Vec<&Value> = events
        .iter()
        .filter(|e| e.name == "forces")
        .map(|e| &e.data)
        .collect();
    assert!(forces.len() > 5, "forces stream in as the run goes");
    assert!(
        forces
            .iter()
            .all(|f| f["draft_n"].is_number() && f["vertical_n"].is_number())
    );
    // Named as in result.json and timeseries.csv: the time as `t_s`, the lateral force too.
    assert!(
        forces
            .iter()
            .all(|f| f["t_s"].is_number() && f["lateral_n"].is_number()),
        "{:?}",
        forces.first()
    );
    let prog: Vec<&Value> = events
        .iter()
        .filter(|e| e.name == "progress")
        .map(|e| &e.data)
        .collect();
    for k in ["step", "time_s", "percent", "bonds_broken", "stage"] {
        assert!(!prog[0][k].is_null(), "progress has {k}: {}", prog[0]);
    }
    assert!(prog.iter().any(|p| p["eta_s"].is_number()));
    let job = c.job(&id);
    assert_eq!(job["state"], "done", "{job}");
    assert_eq!(job["owner"], "ann");
    assert_eq!(job["kind"], "run");
    for k in ["created", "started", "finished"] {
        assert!(job[k].is_string(), "{k}: {job}");
    }
    let result = c.get(&format!("/api/jobs/{id}/result"));
    assert_eq!(result.status, 200);
    assert_eq!(result.header("content-type"), Some("application/json"));
    let result = result.json();
    assert_eq!(result["status"], "done");
    assert_eq!(job["summary"], result["summary"]);
    assert_eq!(last.data["summary"], result["summary"]);
    assert!(result["summary"]["draft_n"]["mean"].is_number());
    // The same scenario through `soilbin run` gives the same numbers and the same series.
    let out = d.join("cli");
    std::fs::write(d.join("sc.json"), sc.to_string()).expect("write");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["run", "--quiet", "--threads", "1", "--out"])
        .arg(&out)
        .arg(d.join("sc.json"))
        .env("SOILBIN_CACHE_DIR", d.join("cli-cache"))
        .status()
        .expect("soilbin run");
    assert!(st.success());
    let cli: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("result.json")).expect("cli result"),
    )
    .expect("json");
    for k in [
        "draft_n",
        "vertical_n",
        "lateral_n",
        "balls",
        "steps",
        "dt_s",
    ] {
        assert_eq!(cli["summary"][k], result["summary"][k], "summary.{k}");
    }
    let csv = c.get(&format!("/api/jobs/{id}/timeseries.csv"));
    assert_eq!(csv.status, 200);
    assert!(
        csv.header("content-type")
            .is_some_and(|t| t.starts_with("text/csv"))
    );
    assert_eq!(
        csv.text(),
        std::fs::read_to_string(out.join("timeseries.csv")).expect("csv"),
        "the service's time series is the CLI's"
    );
    let files = c.get(&format!("/api/jobs/{id}/files")).json();
    let names: Vec<&str> = files["files"]
        .as_array()
        .expect("files")
        .iter()
        .filter_map(|f| f["name"].as_str())
        .collect();
    assert!(names.contains(&"plots/forces.svg"), "{names:?}");
    let svg = c.get(&format!("/api/jobs/{id}/files/plots/forces.svg"));
    assert_eq!(svg.status, 200);
    assert_eq!(svg.header("content-type"), Some("image/svg+xml"));
    assert!(svg.text().contains("<svg"));
    // A late subscriber gets the state, then the final event, and the stream ends.
    let late = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None).collect(10);
    assert_eq!(late.len(), 2, "{late:?}");
    assert_eq!(
        (late[0].name.as_str(), &late[0].data["state"]),
        ("state", &json!("done"))
    );
    assert_eq!(late[1].name, "done");
    // The list filters.
    let all = c.get("/api/jobs?owner=ann&state=done").json();
    assert_eq!(all["count"], 1);
    assert_eq!(c.get("/api/jobs?owner=bob").json()["count"], 0);
    assert_eq!(c.get("/api/jobs?state=queued").json()["count"], 0);
    let bad = c.get("/api/jobs?state=sleeping");
    assert_eq!(bad.status, 400);
    assert_eq!(bad.json()["field"], "state");
}

#[test]
fn vtk_frames_are_listed_and_served() {
    let d = tmp("vtk");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let mut sc = tiny_blade(0.1);
    sc["run"]["vtk_every"] = json!(200);
    let id = c.submit(&sc);
    c.wait_for(&id, &["done"], Duration::from_secs(60));
    let files = c.get(&format!("/api/jobs/{id}/files")).json();
    let vtk: Vec<&Value> = files["files"]
        .as_array()
        .expect("files")
        .iter()
        .filter(|f| f["name"].as_str().is_some_and(|n| n.starts_with("vtk/")))
        .collect();
    assert!(vtk.len() > 2, "{files}");
    let pvd = vtk
        .iter()
        .find(|f| f["name"].as_str().is_some_and(|n| n.ends_with(".pvd")))
        .expect("a .pvd series");
    let r = c.get(pvd["url"].as_str().expect("url"));
    assert_eq!(r.status, 200);
    assert_eq!(r.header("content-type"), Some("application/xml"));
    assert!(r.text().contains("VTKFile"));
}

#[test]
fn cancel_stops_queued_and_running_jobs_within_a_second() {
    let d = tmp("cancel");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let long = c.submit(&tiny_box(200.0));
    let queued = c.submit(&tiny_box(200.0));
    let j = c.wait_for(&long, &["running"], Duration::from_secs(30));
    assert_eq!(j["position"], Value::Null);
    let q = c.job(&queued);
    assert_eq!(
        (q["state"].as_str(), q["position"].as_u64()),
        (Some("queued"), Some(1))
    );
    // Wait until it really runs (progress reported).
    let t0 = Instant::now();
    while c.job(&long)["progress"].is_null() {
        assert!(t0.elapsed() < Duration::from_secs(30), "no progress");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut sse = Sse::open(srv.addr, &format!("/api/jobs/{long}/events"), None);
    let t = Instant::now();
    let r = c.delete(&format!("/api/jobs/{queued}"));
    assert_eq!(r.status, 200, "{}", r.text());
    assert_eq!(r.json()["state"], "cancelled");
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "queued cancel took {:?}",
        t.elapsed()
    );
    let t = Instant::now();
    let r = c.delete(&format!("/api/jobs/{long}"));
    let took = t.elapsed();
    assert_eq!(r.status, 200, "{}", r.text());
    let j = r.json();
    assert_eq!(j["state"], "cancelled");
    assert!(
        took < Duration::from_secs(1),
        "running cancel took {took:?}"
    );
    assert!(
        !srv.shared.is_live(long.parse().expect("uuid")),
        "the worker let go"
    );
    assert_eq!(srv.shared.health()["running"], 0);
    let evs = sse.collect(100_000);
    let end = evs.last().expect("events");
    assert_eq!(
        (end.name.as_str(), &end.data["state"]),
        ("state", &json!("cancelled"))
    );
    // Cancelling again is a conflict; the worker is free for the next job.
    assert_eq!(c.delete(&format!("/api/jobs/{long}")).status, 409);
    let next = c.submit(&tiny_box(0.02));
    c.wait_for(&next, &["done"], Duration::from_secs(30));
    assert_eq!(c.job(&long)["state"], "cancelled");
}

/// An executor that holds every job until the gate opens and records the order jobs ran in.
fn gated(gate: Arc<AtomicBool>, order: Arc<Mutex<Vec<String>>>) -> Executor {
    Arc::new(move |job, _env, obs| {
        while !gate.load(Ordering::Relaxed) {
            if obs.cancelled() {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        order.lock().expect("order").push(job.id.to_string());
        Ok(JobStep::Finished(Executed {
            status: Status::Done,
            doc: json!({"summary": {"owner": job.owner}}),
            notes: vec![],
        }))
    })
}

#[test]
fn two_hundred_concurrent_submissions_from_four_owners_are_all_served_fairly() {
    let d = tmp("fair");
    let mut cfg = test_config(&d);
    cfg.auth = Auth::parse(
        "tok-ann-0001=ann\ntok-bob-0002=bob\ntok-cid-0003=cid\ntok-dee-0004=dee",
        "test",
    )
    .expect("tokens");
    cfg.limits.max_queued_per_owner = 200;
    let gate = Arc::new(AtomicBool::new(false));
    let order = Arc::new(Mutex::new(Vec::new()));
    let srv = InProc::start(cfg, Some(gated(gate.clone(), order.clone())));
    let anon = srv.client();
    let sc = tiny_box(0.01);
    let body = json!({"kind": "run", "scenario": sc});
    // Without a token, or with a wrong one: 401, nothing stored.
    assert_eq!(anon.post("/api/jobs", &body).status, 401);
    assert_eq!(anon.get("/api/jobs").status, 401);
    let wrong = anon.with_token("tok-nobody-9");
    let r = wrong.post("/api/jobs", &body);
    assert_eq!(r.status, 401);
    assert!(r.json()["error"].as_str().unwrap_or("").contains("token"));
    // Submitting for another owner: 403.
    let ann = anon.with_token("tok-ann-0001");
    let r = ann.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": sc, "owner": "bob"}),
    );
    assert_eq!(r.status, 403);
    assert_eq!(r.json()["field"], "owner");
    let plan = [
        ("tok-ann-0001", "ann", 110),
        ("tok-bob-0002", "bob", 50),
        ("tok-cid-0003", "cid", 30),
        ("tok-dee-0004", "dee", 10),
    ];
    let mut work: Vec<(String, String)> = Vec::new();
    for (tok, owner, n) in plan {
        for _ in 0..n {
            work.push((tok.to_string(), owner.to_string()));
        }
    }
    // Interleave the owners' requests over 20 threads, all at once.
    let work = Arc::new(Mutex::new(work));
    let ids: Arc<Mutex<Vec<(String, String)>>> = Arc::new(Mutex::new(Vec::new()));
    let t0 = Instant::now();
    let threads: Vec<_> = (0..20)
        .map(|_| {
            let work = work.clone();
            let ids = ids.clone();
            let c = anon.clone();
            let body = body.clone();
            std::thread::spawn(move || {
                loop {
                    let Some((tok, owner)) = work.lock().expect("work").pop() else {
                        break;
                    };
                    let r = c.with_token(&tok).post("/api/jobs", &body);
                    assert_eq!(r.status, 201, "{}", r.text());
                    let id = r.json()["id"].as_str().expect("id").to_string();
                    ids.lock().expect("ids").push((id, owner));
                }
            })
        })
        .collect();
    for t in threads {
        t.join().expect("submitter");
    }
    let submit_time = t0.elapsed();
    let ids = ids.lock().expect("ids").clone();
    assert_eq!(ids.len(), 200);
    let owner_of: HashMap<String, String> = ids.iter().cloned().collect();
    assert_eq!(owner_of.len(), 200, "ids are unique");
    // Every job is accounted for: one running (held by the gate), 199 queued with positions
    // 1..199.
    let list = ann.get("/api/jobs").json();
    assert_eq!(list["count"], 200);
    let queued = ann.get("/api/jobs?state=queued").json();
    assert_eq!(queued["count"], 199);
    assert_eq!(ann.get("/api/jobs?state=running").json()["count"], 1);
    for (owner, n) in [("ann", 110), ("bob", 50), ("cid", 30), ("dee", 10)] {
        assert_eq!(
            ann.get(&format!("/api/jobs?owner={owner}")).json()["count"],
            n
        );
    }
    // An owner cancels only their own jobs.
    let bobs: Vec<&Value> = queued["jobs"]
        .as_array()
        .expect("jobs")
        .iter()
        .filter(|j| j["owner"] == "bob")
        .collect();
    let victim = bobs[bobs.len() - 1]["id"].as_str().expect("id").to_string();
    let r = ann.delete(&format!("/api/jobs/{victim}"));
    assert_eq!(r.status, 403, "{}", r.text());
    let r = anon
        .with_token("tok-bob-0002")
        .delete(&format!("/api/jobs/{victim}"));
    assert_eq!(r.status, 200);
    // The predicted order from the queue positions.
    let queued = ann.get("/api/jobs?state=queued").json();
    let mut by_pos: Vec<(u64, String)> = queued["jobs"]
        .as_array()
        .expect("jobs")
        .iter()
        .map(|j| {
            (
                j["position"].as_u64().expect("position"),
                j["id"].as_str().expect("id").to_string(),
            )
        })
        .collect();
    by_pos.sort();
    let positions: Vec<u64> = by_pos.iter().map(|p| p.0).collect();
    assert_eq!(positions, (1..=198).collect::<Vec<u64>>());
    let predicted: Vec<String> = by_pos.into_iter().map(|p| p.1).collect();
    gate.store(true, Ordering::Relaxed);
    let t1 = Instant::now();
    while ann.get("/api/jobs?state=done").json()["count"] != 199 {
        assert!(t1.elapsed() < Duration::from_secs(60), "not all jobs ran");
        std::thread::sleep(Duration::from_millis(50));
    }
    let ran = order.lock().expect("order").clone();
    assert_eq!(ran.len(), 199);
    assert_eq!(
        ran[1..],
        predicted[..],
        "jobs ran in the announced fair order"
    );
    // Round robin: dee's ten jobs all ran within the first 4 x 10 + 1 dispatches, and at
    // every point no owner with jobs left fell more than one turn behind another.
    let dee_last = ran
        .iter()
        .rposition(|id| owner_of[id] == "dee")
        .expect("dee ran");
    assert!(dee_last <= 40, "dee's last job ran {}th", dee_last + 1);
    let mut total: HashMap<&str, usize> = HashMap::new();
    for id in &ran[1..] {
        *total.entry(owner_of[id].as_str()).or_default() += 1;
    }
    let mut served: HashMap<&str, usize> = HashMap::new();
    for id in &ran[1..] {
        *served.entry(owner_of[id].as_str()).or_default() += 1;
        let active: Vec<usize> = total
            .iter()
            .filter(|(o, n)| served.get(*o).copied().unwrap_or(0) < **n)
            .map(|(o, _)| served.get(o).copied().unwrap_or(0))
            .collect();
        if let (Some(lo), Some(hi)) = (active.iter().min(), active.iter().max()) {
            assert!(hi - lo <= 1, "unfair at {served:?}");
        }
    }
    eprintln!("200 submissions in {submit_time:?}");
}

#[test]
fn operator_limits_queue_balls_steps_and_body() {
    let d = tmp("limits");
    let mut cfg = test_config(&d);
    cfg.limits.max_queued_per_owner = 3;
    cfg.limits.max_balls = 1000;
    cfg.limits.max_steps = 20_000;
    let gate = Arc::new(AtomicBool::new(false));
    let srv = InProc::start(
        cfg,
        Some(gated(gate.clone(), Arc::new(Mutex::new(Vec::new())))),
    );
    let c = srv.client();
    let sc = tiny_box(0.01);
    let first = c.submit(&sc);
    c.wait_for(&first, &["running"], Duration::from_secs(10));
    for _ in 0..3 {
        c.submit(&sc);
    }
    let r = c.post("/api/jobs", &json!({"kind": "run", "scenario": sc}));
    assert_eq!(r.status, 429, "{}", r.text());
    let e = r.json();
    assert_eq!(e["field"], "owner");
    assert!(
        e["error"]
            .as_str()
            .unwrap_or("")
            .contains("--max-queued-per-owner")
    );
    // Another owner still gets in.
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": sc, "owner": "other"}),
    );
    assert_eq!(r.status, 201);
    // The full-size blade example holds more balls than this service allows.
    let examples = c.get("/api/examples").json();
    let blade = examples["examples"]
        .as_array()
        .expect("examples")
        .iter()
        .find(|e| e["name"] == "blade-bonded")
        .expect("blade example")["scenario"]
        .clone();
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": blade, "owner": "x"}),
    );
    assert_eq!(r.status, 422, "{}", r.text());
    let e = r.json();
    assert_eq!(e["field"], "scenario.soil.packing");
    assert!(
        e["error"].as_str().unwrap_or("").contains("--max-balls"),
        "{e}"
    );
    assert_eq!(e["allowed"], "at most 1000 balls");
    // Too many steps, by count and by duration.
    let mut long = tiny_box(0.01);
    long["run"] = json!({"steps": 20_001});
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": long, "owner": "x"}),
    );
    assert_eq!(r.status, 422);
    assert_eq!(r.json()["field"], "scenario.run.steps");
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": tiny_box(100.0), "owner": "x"}),
    );
    assert_eq!(r.status, 422);
    let e = r.json();
    assert_eq!(e["field"], "scenario.run.duration_s");
    assert!(e["error"].as_str().unwrap_or("").contains("--max-steps"));
    // A soil test file sent as a run's scenario: refused, saying where soil tests run.
    let soil_test: Value =
        serde_json::from_str(include_str!("../examples/soil-direct-shear.json")).unwrap();
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": soil_test, "owner": "x"}),
    );
    assert_eq!(r.status, 422, "{}", r.text());
    let e = r.json();
    assert_eq!(e["field"], "scenario.kind");
    assert!(
        e["error"].as_str().unwrap_or("").contains("soilbin run"),
        "{e}"
    );
    gate.store(true, Ordering::Relaxed);
}

#[test]
fn run_length_is_enforced_on_the_steps_taken() {
    // A data-file bed's time step cannot be told before the run: the worker stops it.
    let d = tmp("steps");
    let mut cfg = test_config(&d);
    cfg.limits.max_steps = 3000;
    let srv = InProc::start(cfg, None);
    let c = srv.client();
    let mut data = String::from(
        "LAMMPS data file\n\n27 atoms\n1 atom types\n\n0 0.06 xlo xhi\n0 0.06 ylo yhi\n0 0.1 zlo zhi\n\nAtoms\n\n",
    );
    let mut n = 0;
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                n += 1;
                data.push_str(&format!(
                    "{n} 1 0.012 2650 {} {} {}\n",
                    0.01 + 0.02 * i as f64,
                    0.01 + 0.02 * j as f64,
                    0.01 + 0.021 * k as f64
                ));
            }
        }
    }
    std::fs::create_dir_all(srv.data_dir.join("inputs/beds")).expect("inputs");
    std::fs::write(srv.data_dir.join("inputs/beds/tiny.data"), data).expect("data file");
    let mut sc = tiny_box(50.0);
    sc["soil"]["packing"] = json!({"kind": "lammps_data", "path": "beds/tiny.data"});
    sc["container"]["hi_m"] = json!([0.06, 0.06, 0.2]);
    let id = c.submit(&sc);
    let j = c.wait_for(&id, &["failed", "done"], Duration::from_secs(60));
    assert_eq!(j["state"], "failed", "{j}");
    assert!(
        j["reason"].as_str().unwrap_or("").contains("--max-steps"),
        "{j}"
    );
}

#[test]
fn disk_quota_and_retention() {
    let d = tmp("disk");
    let mut cfg = test_config(&d);
    cfg.limits.max_disk_per_owner_bytes = 20_000;
    cfg.limits.retention_days = 3.0 / 86_400.0;
    let srv = InProc::start(cfg, None);
    let c = srv.client();
    let id = c.submit(&tiny_box(0.02));
    let j = c.wait_for(&id, &["done"], Duration::from_secs(30));
    assert!(j["disk_bytes"].as_u64().unwrap_or(0) > 20_000, "{j}");
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": tiny_box(0.02)}),
    );
    assert_eq!(r.status, 507, "{}", r.text());
    let e = r.json();
    assert_eq!(e["field"], "owner");
    assert!(
        e["error"]
            .as_str()
            .unwrap_or("")
            .contains("--max-disk-per-owner-mb")
    );
    // Another owner is not held back by this one's results.
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": tiny_box(0.02), "owner": "eve"}),
    );
    assert_eq!(r.status, 201);
    // Three seconds of retention: the finished job and its folder go.
    let dir = srv.data_dir.join("jobs").join(&id);
    assert!(dir.exists());
    let t0 = Instant::now();
    while c.get(&format!("/api/jobs/{id}")).status != 404 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "retention did not remove the job"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(!dir.exists());
    // With the results gone, the owner may submit again.
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "scenario": tiny_box(0.02)}),
    );
    assert_eq!(r.status, 201, "{}", r.text());
}

#[test]
fn examples_health_and_the_page() {
    let d = tmp("misc");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let h = c.get("/api/health");
    assert_eq!(h.status, 200);
    let h = h.json();
    assert_eq!(h["status"], "ok");
    assert_eq!(h["kinds"], json!(["run", "sweep", "calibration", "loop"]));
    let ex = c.get("/api/examples").json();
    let list = ex["examples"].as_array().expect("examples");
    assert!(list.len() >= 2);
    for e in list {
        assert!(e["name"].is_string() && e["description"].is_string());
        match e["kind"].as_str() {
            Some("run") => {
                let _: soilbin::scenario::Scenario = serde_json::from_value(e["scenario"].clone())
                    .expect("a run example is a scenario");
            }
            Some("sweep") => {
                let _: soilbin::study::sweep::SweepSpec =
                    serde_json::from_value(e["scenario"].clone()).expect("a sweep example");
                assert!(
                    e["scenario"]["base"].is_object(),
                    "the base is inline: {}",
                    e["name"]
                );
            }
            other => panic!("kind {other:?}"),
        }
    }
    let page = c.get("/");
    assert_eq!(page.status, 200);
    assert!(
        page.header("content-type")
            .is_some_and(|t| t.starts_with("text/html"))
    );
    assert!(page.text().contains("app.js"));
    let js = c.get("/app.js");
    assert!(
        js.header("content-type")
            .is_some_and(|t| t.contains("javascript"))
    );
    assert!(js.text().contains("EventSource"));
    assert!(
        c.get("/style.css")
            .header("content-type")
            .is_some_and(|t| t.starts_with("text/css"))
    );
}

#[test]
fn the_binary_takes_tokens_from_the_environment_and_refuses_open_non_loopback() {
    let d = tmp("bin-tokens");
    let srv = Binary::spawn(
        &d,
        &[],
        &[("SOILBIN_TOKENS", "env-token-1=ann,env-token-2=bob")],
    );
    let c = srv.client();
    assert_eq!(c.get("/api/health").status, 200, "health needs no token");
    assert_eq!(c.get("/api/jobs").status, 401);
    let ann = c.with_token("env-token-1");
    let id = ann.submit(&tiny_box(0.02));
    assert_eq!(ann.job(&id)["owner"], "ann");
    // A non-loopback address without tokens is refused before anything listens.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["serve", "--addr", "0.0.0.0:0", "--data-dir"])
        .arg(d.join("other"))
        .env_remove("SOILBIN_TOKENS")
        .output()
        .expect("run");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("refusing") && err.contains("--allow-anonymous"),
        "{err}"
    );
    // A second server on the same data directory is refused too.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_soilbin"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
        .arg(&d)
        .env_remove("SOILBIN_TOKENS")
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another soilbin serve"));
}

fn mtime_ms(p: &std::path::Path) -> i64 {
    std::fs::metadata(p)
        .and_then(|m| m.modified())
        .expect("mtime")
        .duration_since(std::time::UNIX_EPOCH)
        .expect("epoch")
        .as_millis() as i64
}

#[test]
fn a_sweep_is_one_job_whose_sub_runs_take_turns_with_other_owners() {
    let d = tmp("sweep");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let sweep = json!({
        "kind": "sweep", "owner": "ann", "name": "three durations", "seed": 5,
        "base": tiny_box(0.3), "vary": {"run.duration_s": [0.3, 0.31, 0.32]},
    });
    let r = c.post("/api/jobs", &sweep);
    assert_eq!(r.status, 201, "{}", r.text());
    let id = r.json()["id"].as_str().expect("id").to_string();
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "owner": "bob", "scenario": tiny_box(0.05)}),
    );
    let bob = r.json()["id"].as_str().expect("id").to_string();
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(120));
    assert_eq!(j["state"], "done", "{j}");
    assert_eq!(j["kind"], "sweep");
    let b = c.wait_for(&bob, &["done"], Duration::from_secs(60));
    // Bob's run went between the sweep's sub-runs, not after all of them.
    let dir = srv.data_dir.join("jobs").join(&id).join("points");
    let first = mtime_ms(&dir.join("0000/result.json"));
    let last = mtime_ms(&dir.join("0002/result.json"));
    let started = b["started"].as_str().expect("started");
    let finished = b["finished"].as_str().expect("finished");
    assert!(
        soilbin::service::job::rfc3339(first - 1).as_str() <= started
            && finished <= soilbin::service::job::rfc3339(last + 1).as_str(),
        "bob ran {started}..{finished}; the sweep's first sub-run ended at {}, its last at {}",
        soilbin::service::job::rfc3339(first),
        soilbin::service::job::rfc3339(last)
    );
    let res = c.get(&format!("/api/jobs/{id}/result")).json();
    assert_eq!(res["kind"], "sweep");
    let points = res["points"].as_array().expect("points");
    assert_eq!(points.len(), 3);
    for (k, p) in points.iter().enumerate() {
        assert_eq!(p["params"]["run.duration_s"], json!([0.3, 0.31, 0.32][k]));
        assert_eq!(p["status"], "done");
        assert_eq!(p["runs"][0]["seed"], 5, "seeded from the job's seed");
    }
    assert_eq!(j["summary"], res["summary"]);
    let files = c.get(&format!("/api/jobs/{id}/files")).json().to_string();
    assert!(files.contains("points/0001/result.json"), "{files}");
}

#[test]
fn more_workers_run_jobs_side_by_side() {
    let d = tmp("workers");
    let mut cfg = test_config(&d);
    cfg.workers = 2;
    let srv = InProc::start(cfg, None);
    let c = srv.client();
    assert_eq!(c.get("/api/health").json()["workers"], 2);
    let a = c.submit(&tiny_box(200.0));
    let b = c.submit(&tiny_box(200.0));
    let third = c.submit(&tiny_box(200.0));
    c.wait_for(&a, &["running"], Duration::from_secs(30));
    c.wait_for(&b, &["running"], Duration::from_secs(30));
    let t = c.job(&third);
    assert_eq!(
        (t["state"].as_str(), t["position"].as_u64()),
        (Some("queued"), Some(1))
    );
    for id in [&a, &b, &third] {
        assert_eq!(c.delete(&format!("/api/jobs/{id}")).status, 200);
    }
    assert_eq!(c.get("/api/jobs?state=cancelled").json()["count"], 3);
}

fn gunzip(b: &[u8]) -> Vec<u8> {
    use std::io::Read;
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(b)
        .read_to_end(&mut out)
        .expect("a gzip body");
    out
}

/// The page, results and time series go gzipped to a client that sends `Accept-Encoding:
/// gzip` (the same bytes once unpacked) and plain to one that does not; the live event
/// stream is never compressed (a proxy or browser would hold the events back).
#[test]
fn replies_are_gzipped_for_clients_that_ask_and_events_never_are() {
    use std::io::{BufRead, BufReader, Write};
    let d = tmp("gzip");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let gz = [("Accept-Encoding", "gzip")];
    let plain = c.get("/app.js");
    assert_eq!(plain.header("content-encoding"), None);
    let packed = request(srv.addr, "GET", "/app.js", &gz, None);
    assert_eq!(packed.status, 200);
    assert_eq!(packed.header("content-encoding"), Some("gzip"));
    assert!(
        packed.body.len() * 2 < plain.body.len(),
        "gzip shrinks the script"
    );
    assert_eq!(gunzip(&packed.body), plain.body);

    let id = c.submit(&tiny_box(0.02));
    let job = c.wait_for(&id, &["done", "failed"], Duration::from_secs(120));
    assert_eq!(job["state"], "done", "{job}");
    for path in [
        format!("/api/jobs/{id}/result"),
        format!("/api/jobs/{id}/timeseries.csv"),
    ] {
        let plain = c.get(&path);
        assert_eq!(plain.status, 200, "{path}");
        let packed = request(srv.addr, "GET", &path, &gz, None);
        assert_eq!(packed.header("content-encoding"), Some("gzip"), "{path}");
        assert_eq!(gunzip(&packed.body), plain.body, "{path}");
    }

    // The event stream's head, asked for with gzip allowed.
    let mut s = std::net::TcpStream::connect(srv.addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(30))).ok();
    write!(
        s,
        "GET /api/jobs/{id}/events HTTP/1.1\r\nHost: x\r\nAccept-Encoding: gzip\r\n\r\n"
    )
    .expect("write");
    let mut r = BufReader::new(s);
    let mut head = Vec::new();
    loop {
        let mut line = String::new();
        r.read_line(&mut line).expect("head");
        if line.trim_end().is_empty() {
            break;
        }
        head.push(line.trim_end().to_ascii_lowercase());
    }
    assert!(head[0].contains(" 200"), "{head:?}");
    assert!(
        head.iter()
            .any(|h| h.starts_with("content-type: text/event-stream")),
        "{head:?}"
    );
    assert!(
        !head.iter().any(|h| h.starts_with("content-encoding")),
        "the event stream must not be compressed: {head:?}"
    );
}

/// Bug: a cancel that lost the race to its job's end ignored that the store kept the end
/// (`finish` returned false), published the end state as the stream's last event and
/// closed the stream, which could cut off the worker's own `done` event, and answered as
/// if it had cancelled. It now answers 409 and leaves the end and its stream alone. Here
/// the cancel comes after the end, past the handler's check, as it does in the race.
#[test]
fn a_cancel_that_loses_the_race_to_the_end_is_a_conflict() {
    let d = tmp("cancel-race");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "owner": "ann", "scenario": tiny_box(0.05)}),
    );
    assert_eq!(r.status, 201, "{}", r.text());
    let id = r.json()["id"].as_str().expect("id").to_string();
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(60));
    assert_eq!(j["state"], "done", "{j}");
    let uuid = uuid::Uuid::parse_str(&id).unwrap();
    let e = srv.shared.cancel(uuid).expect_err("the job has ended");
    assert_eq!(e.status.as_u16(), 409, "{e:?}");
    assert!(e.error.contains("already ended (done)"), "{}", e.error);
    assert_eq!(c.get(&format!("/api/jobs/{id}")).json()["state"], "done");
}

/// Bug: a submit whose client hung up while the job was being stored dropped the handler
/// after the insert but before the push onto the queue: the job stayed `queued` with no
/// worker to take it until a restart, and its owner's queue place was never given back.
/// The store and the queue are now written in one task that runs to its end. Here the
/// submit's future is polled once (it then waits on the store) and dropped, as a hang-up
/// does; the job still runs.
#[test]
fn a_submit_whose_client_hangs_up_still_queues_the_job() {
    let d = tmp("hangup");
    let srv = InProc::start(test_config(&d), None);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let spec = json!({"scenario": tiny_box(0.05), "seed": null});
    let _in_runtime = rt.enter();
    let mut submit = Box::pin(srv.shared.clone().admit(
        "ann".into(),
        soilbin::service::job::JobKind::Run,
        spec,
    ));
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    let first = std::future::Future::poll(submit.as_mut(), &mut cx);
    assert!(first.is_pending(), "the submit waits on the store");
    drop(submit);
    let c = srv.client();
    let deadline = Instant::now() + Duration::from_secs(60);
    let id = loop {
        let jobs = c.get("/api/jobs?owner=ann").json();
        let list = jobs["jobs"].as_array().cloned().unwrap_or_default();
        if let Some(j) = list.first() {
            break j["id"].as_str().expect("id").to_string();
        }
        assert!(
            Instant::now() < deadline,
            "the job was never stored: {jobs}"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(60));
    assert_eq!(j["state"], "done", "{j}");
}

/// Bug: a sweep waiting in the queue between its sub-runs stayed `running` in the store, so a
/// restart of the server then counted as a stop under it (`requeued` went up), and three
/// ordinary restarts failed it as "a job that brings the server down". It is stored as
/// queued while it waits and keeps the time it first started. Here one worker runs ann's
/// sweep's first sub-run, then bob's job (held open) while the sweep waits.
#[test]
fn a_sweep_waiting_between_sub_runs_is_stored_as_queued() {
    let d = tmp("sweep-wait");
    let mut cfg = test_config(&d);
    cfg.workers = 1;
    let first_gate = Arc::new(AtomicBool::new(false));
    let bob_gate = Arc::new(AtomicBool::new(false));
    let steps = Arc::new(Mutex::new(0usize));
    let (g1, g2, st) = (first_gate.clone(), bob_gate.clone(), steps.clone());
    let exec: Executor = Arc::new(move |job, _env, obs| {
        let hold = |g: &AtomicBool| {
            while !g.load(Ordering::Relaxed) && !obs.cancelled() {
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        if job.owner == "bob" {
            hold(&g2);
        } else {
            let mut n = st.lock().expect("steps");
            *n += 1;
            if *n == 1 {
                drop(n);
                hold(&g1);
                return Ok(JobStep::More { done: 1, total: 2 });
            }
        }
        Ok(JobStep::Finished(Executed {
            status: Status::Done,
            doc: json!({"summary": {"owner": job.owner}}),
            notes: vec![],
        }))
    });
    let srv = InProc::start(cfg, Some(exec));
    let c = srv.client();
    let sweep = json!({"kind": "sweep", "owner": "ann", "base": tiny_box(0.02),
                       "vary": {"run.duration_s": [0.02, 0.03]}});
    let r = c.post("/api/jobs", &sweep);
    assert_eq!(r.status, 201, "{}", r.text());
    let id = r.json()["id"].as_str().expect("id").to_string();
    let j = c.wait_for(&id, &["running"], Duration::from_secs(30));
    let started = j["started"].clone();
    assert!(started.is_string(), "{j}");
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "owner": "bob", "scenario": tiny_box(0.02)}),
    );
    let bob = r.json()["id"].as_str().expect("id").to_string();
    first_gate.store(true, Ordering::Relaxed);
    c.wait_for(&bob, &["running"], Duration::from_secs(30));
    let uuid = uuid::Uuid::parse_str(&id).unwrap();
    let stored = srv.shared.store.get(uuid).unwrap().expect("stored");
    assert_eq!(stored.state.as_str(), "queued", "waiting for its next turn");
    bob_gate.store(true, Ordering::Relaxed);
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(30));
    assert_eq!(j["state"], "done", "{j}");
    assert_eq!(j["requeued"], 0);
    assert_eq!(j["started"], started, "the first start is kept");
}

/// A store that refuses the first `fail` ends it is asked to record (a full disk) and the
/// first `fail_worker_gets` reads from a worker thread, and passes everything else to the
/// real one.
struct RefusingStore {
    inner: Arc<dyn soilbin::service::JobStore>,
    fail: Mutex<usize>,
    fail_worker_gets: Mutex<usize>,
}

/// A service on a [`RefusingStore`] (`fail` ends, `fail_worker_gets` worker reads) that has
/// run one small job to its end, which must be `done`; and that job's id.
fn one_job_on_a_refusing_store(
    name: &str,
    fail: usize,
    fail_worker_gets: usize,
) -> (InProc, String) {
    let d = tmp(name);
    let shared = soilbin::service::Shared::open_with_store(test_config(&d), None, |inner| {
        Arc::new(RefusingStore {
            inner,
            fail: Mutex::new(fail),
            fail_worker_gets: Mutex::new(fail_worker_gets),
        })
    })
    .expect("open");
    let srv = InProc::start_shared(shared);
    let c = srv.client();
    let id = c.submit(&tiny_box(0.02));
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(30));
    assert_eq!(j["state"], "done", "{j}");
    (srv, id)
}

mod refusing_ends {
    use super::RefusingStore;
    use soilbin::service::job::Job;
    use soilbin::service::store::{Finish, JobFilter, NewJob, StoreError, StoreResult};
    use uuid::Uuid;

    impl soilbin::service::JobStore for RefusingStore {
        fn insert(&self, job: &NewJob) -> StoreResult<Job> {
            self.inner.insert(job)
        }
        fn get(&self, id: Uuid) -> StoreResult<Option<Job>> {
            let worker = std::thread::current()
                .name()
                .is_some_and(|n| n.starts_with("soilbin-worker-"));
            let mut n = self.fail_worker_gets.lock().expect("count");
            if worker && *n > 0 {
                *n -= 1;
                return Err(StoreError("database is locked".into()));
            }
            drop(n);
            self.inner.get(id)
        }
        fn list(&self, filter: &JobFilter) -> StoreResult<Vec<Job>> {
            self.inner.list(filter)
        }
        fn mark_running(&self, id: Uuid, started_ms: i64, start_seq: i64) -> StoreResult<bool> {
            self.inner.mark_running(id, started_ms, start_seq)
        }
        fn pause(&self, id: Uuid) -> StoreResult<bool> {
            self.inner.pause(id)
        }
        fn finish(&self, id: Uuid, f: &Finish) -> StoreResult<bool> {
            let mut n = self.fail.lock().expect("count");
            if *n > 0 {
                *n -= 1;
                return Err(StoreError("database or disk is full".into()));
            }
            self.inner.finish(id, f)
        }
        fn requeue_running(&self, note: &str) -> StoreResult<Vec<Job>> {
            self.inner.requeue_running(note)
        }
        fn delete(&self, id: Uuid) -> StoreResult<()> {
            self.inner.delete(id)
        }
        fn finished_before(&self, ms: i64) -> StoreResult<Vec<Uuid>> {
            self.inner.finished_before(ms)
        }
        fn disk_used(&self, owner: &str) -> StoreResult<u64> {
            self.inner.disk_used(owner)
        }
        fn max_start_seq(&self) -> StoreResult<i64> {
            self.inner.max_start_seq()
        }
        fn set_disk_bytes(&self, id: Uuid, bytes: u64) -> StoreResult<()> {
            self.inner.set_disk_bytes(id, bytes)
        }
    }
}

/// Bug: when the store refused a job's end five times (a full disk), the worker let go of
/// the job and closed its event stream without an end: the job stayed `running` with no
/// worker until a restart ran it again, and a browser's stream reconnected to one that never
/// ended. The end is now retried off the worker until it is stored, and only then is the
/// stream told and closed. Here the store refuses the first seven ends.
#[test]
fn a_job_whose_end_the_store_refuses_at_first_ends_once_it_is_stored() {
    let (srv, id) = one_job_on_a_refusing_store("refused-end", 7, 0);
    let c = srv.client();
    // The stream of an ended job replays its end and closes.
    let events = c.get(&format!("/api/jobs/{id}/events")).text();
    assert!(events.contains("event: done"), "{events}");
}

/// Bug: the disk limit was checked only through a run's steps, which a calibration's or a
/// loop's batches do not report, so a study's files could grow past its owner's limit
/// step after step. A job that returns for another step is checked between its steps. Here
/// a stand-in executor's steps (for a three-step job) each write 4 kB into the job's folder
/// against a limit of 1 kB: the job fails after its first step, naming the limit.
#[test]
fn a_study_past_the_disk_limit_is_stopped_between_its_steps() {
    let d = tmp("study-disk");
    let mut cfg = test_config(&d);
    cfg.limits.max_disk_per_owner_bytes = 1024;
    let steps = Arc::new(Mutex::new(0usize));
    let st = steps.clone();
    let exec: Executor = Arc::new(move |_job, env, _obs| {
        let mut n = st.lock().expect("steps");
        *n += 1;
        std::fs::create_dir_all(env.out_dir.join("memo")).map_err(|e| e.to_string())?;
        std::fs::write(env.out_dir.join(format!("memo/{n}.json")), vec![b' '; 4096])
            .map_err(|e| e.to_string())?;
        Ok(if *n < 3 {
            JobStep::More { done: *n, total: 3 }
        } else {
            JobStep::Finished(Executed {
                status: Status::Done,
                doc: json!({}),
                notes: vec![],
            })
        })
    });
    let srv = InProc::start(cfg, Some(exec));
    let c = srv.client();
    let sweep = json!({"kind": "sweep", "owner": "ann", "base": tiny_box(0.02),
                       "vary": {"run.duration_s": [0.02, 0.03, 0.04]}});
    let r = c.post("/api/jobs", &sweep);
    assert_eq!(r.status, 201, "{}", r.text());
    let id = r.json()["id"].as_str().expect("id").to_string();
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(30));
    assert_eq!(j["state"], "failed", "{j}");
    let reason = j["reason"].as_str().unwrap_or("");
    assert!(
        reason.contains("after 1 of 3") && reason.contains("disk limit"),
        "{reason}"
    );
    assert_eq!(*steps.lock().unwrap(), 1);
}

/// Bug: a worker that could not read the job it took off the queue (a store error) let go
/// of it without a word: the job stayed `queued` in the store and in no queue, so no worker
/// ever ran it until a restart. It is put back on the queue after a pause. Here the store
/// refuses the worker's first two reads.
#[test]
fn a_job_its_worker_cannot_read_at_first_is_queued_again() {
    one_job_on_a_refusing_store("refused-get", 0, 2);
}
