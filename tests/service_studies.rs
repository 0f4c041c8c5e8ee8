//! Calibration and loop jobs over real HTTP on loopback: a calibration on a tiny cone bed
//! through several dispatches that matches a direct `calibration::calibrate` bit for bit, a
//! loop on a tiny blade bin that ends with a verdict, hostile study requests refused before
//! anything is stored, a running loop cancelled within a second, and a restart (kill -9)
//! that keeps a study's finished DEM runs.

mod common_service;

use common_service::*;
use serde_json::{Value, json};
use soilbin::service::worker::{Executor, JobStep, execute_job};
use soilbin::study::Executed;
use soilbin::study::calibration::{CalibrationSpec, ConeTarget, calibrate, calibration_json};
use soilbin::study::dem_simulator::{DemOptions, DemSimulator};
use soilbin::study::measured;
use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant, SystemTime};

const CONE_CSV: &str = "depth_from_m,depth_to_m,cone_index_kpa\n0,0.05,45\n";

fn cone_sidecar() -> Value {
    json!({
        "tool": "ASABE large cone, 0.1 m/s (test)",
        "soil": "a tiny DEM bed (test)",
        "units": {"depth_from_m": "m", "depth_to_m": "m", "cone_index_kpa": "kPa"},
        "source": "tests/service_studies.rs: a made-up target",
        "sd": {"cone_index_kpa_sd": {"method": "none", "text": "only a range is stated"}},
        "ranges": [{"observable": "cone_index_kpa", "depth_from_m": 0.0, "depth_to_m": 0.05,
                    "min": 30.0, "max": 60.0}]
    })
}

fn calibration_body() -> Value {
    json!({
        "kind": "calibration", "scenario": tiny_cone(),
        "measured": {"csv": CONE_CSV, "sidecar": cone_sidecar()},
        "kn": [1e4, 2e4], "kn_bar": [1e3, 1e5], "seeds": 2, "seed": 1,
    })
}

/// A loop on four depths with two seeds, one effect and no adequacy knobs.
fn loop_body(travel_m: f64) -> Value {
    json!({
        "kind": "loop", "scenario": tiny_blade_bin(travel_m),
        "measured": {"csv": BLADE_CSV, "sidecar": blade_sidecar()},
        "options": {"seeds": 2, "trace_seeds": 1, "effects": ["tool_adhesion"], "knobs": [],
                    "null_draws": 1000},
    })
}

fn submit(c: &Client, body: &Value) -> String {
    let r = c.post("/api/jobs", body);
    assert_eq!(r.status, 201, "{}", r.text());
    r.json()["id"].as_str().expect("id").to_string()
}

fn without_wall_time(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("wall_time_s");
    }
    v
}

fn memo_files(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".json") && !n.starts_with('.'))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn a_calibration_job_runs_over_several_dispatches_and_matches_a_direct_calibration() {
    let d = tmp("calibration");
    let dispatches = Arc::new(AtomicUsize::new(0));
    let n = dispatches.clone();
    let exec: Executor = Arc::new(move |job, env, obs| {
        n.fetch_add(1, Ordering::SeqCst);
        execute_job(job, env, obs)
    });
    // One worker on one thread: one new DEM run per dispatch.
    let srv = InProc::start(test_config(&d), Some(exec));
    let c = srv.client();
    let t0 = Instant::now();
    let id = submit(&c, &calibration_body());
    let events = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None).collect(100_000);
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(60));
    eprintln!("calibration job: {:.1} s", t0.elapsed().as_secs_f64());
    assert_eq!(j["state"], "done", "{j}");
    assert_eq!(dispatches.load(Ordering::SeqCst), 8, "one dispatch per run");
    // Progress: runs done of 8, a percent, the stage's message; between dispatches the job
    // shows its runs in its state events.
    let prog: Vec<&Value> = events
        .iter()
        .filter(|e| e.name == "progress")
        .map(|e| &e.data)
        .collect();
    assert!(!prog.is_empty(), "{events:?}");
    for p in &prog {
        assert_eq!(p["stage"], "calibration", "{p}");
        assert_eq!(p["runs_total"], 8, "{p}");
        assert!(
            p["percent"]
                .as_f64()
                .is_some_and(|x| (0.0..100.0).contains(&x))
        );
        assert!(
            p["message"]
                .as_str()
                .is_some_and(|m| m.contains("8 cone runs"))
        );
    }
    assert!(prog.iter().any(|p| p["runs_done"] == 8), "{prog:?}");
    assert!(
        events
            .iter()
            .any(|e| e.name == "state" && e.data["sub_runs"]["total"].as_u64() >= Some(8)),
        "{events:?}"
    );
    assert_eq!(events.last().map(|e| e.name.as_str()), Some("done"));
    // The summary: the best point and its error, and the runs.
    let s = &j["summary"];
    assert!(s["best"]["kn_n_m"].as_f64().is_some(), "{s}");
    assert!(s["best"]["rel_err"].as_f64().is_some(), "{s}");
    assert_eq!(s["dem_runs"], 8, "{s}");
    assert_eq!(s["dem_runs_executed"], 8, "{s}");
    assert_eq!(s["dem_runs_executed_last_dispatch"], 1, "{s}");
    // The files, as `soilbin calibrate` writes them.
    let files = c.get(&format!("/api/jobs/{id}/files")).json();
    let names: Vec<&str> = files["files"]
        .as_array()
        .expect("files")
        .iter()
        .filter_map(|f| f["name"].as_str())
        .collect();
    for f in [
        "calibration.json",
        "calibration.md",
        "plots/error_surface.svg",
    ] {
        assert!(names.contains(&f), "{f} in {names:?}");
        assert_eq!(
            c.get(&format!("/api/jobs/{id}/files/{f}")).status,
            200,
            "{f}"
        );
    }
    let served = c.get(&format!("/api/jobs/{id}/result"));
    assert_eq!(served.status, 200);
    let served = served.json();
    assert_eq!(
        served,
        c.get(&format!("/api/jobs/{id}/files/calibration.json"))
            .json()
    );
    // The same calibration called directly (the service's bed cache, so beds are not
    // settled again): the same numbers, bit for bit.
    let (direct, runs) = direct_calibration(&d);
    assert_eq!(runs, 8);
    assert_eq!(without_wall_time(served), without_wall_time(direct));
}

/// [`calibration_body`]'s calibration called directly on one thread, with the service's bed
/// cache and inputs under `d`: its JSON and the runs it executed.
fn direct_calibration(d: &Path) -> (Value, usize) {
    let data = measured::parse(
        "measured.csv",
        CONE_CSV,
        "measured.sidecar",
        &cone_sidecar().to_string(),
    )
    .expect("data");
    let target = ConeTarget::from_data(&data).expect("target");
    let mut o = DemOptions::new(d.join("cache"));
    o.threads = 1;
    let mut sim = DemSimulator::new(tiny_cone(), &d.join("inputs"), o).expect("simulator");
    let spec = CalibrationSpec {
        kn: vec![1e4, 2e4],
        kn_bar: vec![1e3, 1e5],
        seeds: vec![1, 2],
    };
    let direct = calibrate(&mut sim, &target, &spec).expect("calibrate");
    (calibration_json(&direct), sim.runs_executed())
}

/// A worker with two threads takes a study's runs two at a time: the 8 cone runs of the
/// calibration go in 4 dispatches of 2 runs side by side, and the result is the same, bit for
/// bit, as the same calibration called directly on one thread (each run is deterministic on
/// any thread count).
#[test]
fn a_worker_with_two_threads_runs_a_studys_runs_two_at_a_time_with_the_same_result() {
    let d = tmp("calibration-2");
    let dispatches = Arc::new(AtomicUsize::new(0));
    let n = dispatches.clone();
    let exec: Executor = Arc::new(move |job, env, obs| {
        n.fetch_add(1, Ordering::SeqCst);
        execute_job(job, env, obs)
    });
    let mut config = test_config(&d);
    config.threads_per_worker = Some(2);
    let srv = InProc::start(config, Some(exec));
    let c = srv.client();
    let id = submit(&c, &calibration_body());
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(60));
    assert_eq!(j["state"], "done", "{j}");
    assert_eq!(
        dispatches.load(Ordering::SeqCst),
        4,
        "two runs per dispatch"
    );
    let s = &j["summary"];
    assert_eq!(s["dem_runs_executed"], 8, "{s}");
    assert_eq!(s["dem_runs_executed_last_dispatch"], 2, "{s}");
    let served = c.get(&format!("/api/jobs/{id}/result")).json();
    let (direct, _) = direct_calibration(&d);
    assert_eq!(without_wall_time(served), without_wall_time(direct));
}

#[test]
fn a_loop_job_on_a_tiny_blade_bin_ends_with_a_verdict() {
    let d = tmp("loop");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    let t0 = Instant::now();
    let id = submit(&c, &loop_body(0.08));
    let events = Sse::open(srv.addr, &format!("/api/jobs/{id}/events"), None).collect(100_000);
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(90));
    eprintln!(
        "loop job: {:.1} s, {}",
        t0.elapsed().as_secs_f64(),
        j["summary"]
    );
    assert_eq!(j["state"], "done", "{j}");
    let report = c.get(&format!("/api/jobs/{id}/result"));
    assert_eq!(report.status, 200);
    let report = report.json();
    let verdicts = [
        "effect",
        "unexplained",
        "nothing_to_explain",
        "insufficient_data",
    ];
    assert!(
        verdicts.contains(&report["verdict"].as_str().unwrap_or("")),
        "{report}"
    );
    let s = &j["summary"];
    assert_eq!(s["verdict"], report["verdict"]);
    assert_eq!(s["runs"], report["runs"]);
    assert_eq!(report["fidelity"]["dem_runs_executed"], s["dem_runs"]);
    assert_eq!(s["dem_runs_executed"], s["dem_runs"], "no run twice: {s}");
    assert!(s["dem_runs"].as_u64().unwrap_or(0) >= 8, "{s}");
    assert_eq!(report["options"]["seeds"], json!([1, 2]), "{report}");
    let md = c.get(&format!("/api/jobs/{id}/files/report.md"));
    assert_eq!(md.status, 200);
    assert!(md.text().contains("## Fidelity"), "{}", md.text());
    // Progress named the loop's stages and counted runs.
    let prog: Vec<&Value> = events
        .iter()
        .filter(|e| e.name == "progress")
        .map(|e| &e.data)
        .collect();
    assert!(prog.iter().any(|p| p["stage"] == "baseline"), "{prog:?}");
    assert!(
        prog.iter().all(
            |p| p["runs_total"].as_u64() >= p["runs_done"].as_u64() && p["message"].is_string()
        ),
        "{prog:?}"
    );
    let done = events.last().expect("events");
    assert_eq!(done.name, "done");
    assert!(done.data.get("timeseries").is_none(), "{}", done.data);
}

/// An executor that runs nothing: the hostile checks happen before it.
fn idle() -> Executor {
    Arc::new(|_job, _env, _obs| {
        Ok(JobStep::Finished(Executed {
            status: soilbin::runner::Status::Done,
            doc: json!({"summary": {}}),
            notes: vec![],
        }))
    })
}

fn err_of(r: &Resp, status: u16, field: &str, needle: &str) -> Value {
    assert_eq!(r.status, status, "{}", r.text());
    let e = r.json();
    assert_eq!(e["field"], json!(field), "{e}");
    let msg = e["error"].as_str().unwrap_or("");
    assert!(
        msg.to_lowercase().contains(&needle.to_lowercase()),
        "`{msg}` should mention `{needle}`"
    );
    e
}

#[test]
fn hostile_study_requests_are_refused_naming_the_field_and_nothing_is_stored() {
    let d = tmp("studies-hostile");
    let srv = InProc::start(test_config(&d), Some(idle()));
    let c = srv.client();
    let post = |b: &Value| c.post("/api/jobs", b);
    let with = |mut b: Value, k: &str, v: Value| {
        b[k] = v;
        b
    };
    let lp = loop_body(0.08);
    let cal = calibration_body();
    // The measured data.
    let mut b = lp.clone();
    b.as_object_mut().map(|o| o.remove("measured"));
    err_of(&post(&b), 422, "measured", "missing");
    err_of(
        &post(&with(lp.clone(), "measured", json!("a,b"))),
        422,
        "measured",
        "object",
    );
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"sidecar": blade_sidecar()}),
        )),
        422,
        "measured.csv",
        "missing",
    );
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": 3, "sidecar": blade_sidecar()}),
        )),
        422,
        "measured.csv",
        "string",
    );
    let e = err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": "depth_m,drift_n\n0.02,3\n", "sidecar": blade_sidecar()}),
        )),
        422,
        "measured.csv",
        "unknown column",
    );
    assert!(
        e["allowed"]
            .as_array()
            .is_some_and(|a| a.contains(&json!("draft_n"))),
        "{e}"
    );
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": BLADE_CSV.replace("4.8", "lots"), "sidecar": blade_sidecar()}),
        )),
        422,
        "measured.csv",
        ":4",
    );
    err_of(
        &post(&with(lp.clone(), "measured", json!({"csv": BLADE_CSV}))),
        422,
        "measured.sidecar",
        "sidecar",
    );
    let mut side = blade_sidecar();
    side["units"].as_object_mut().map(|u| u.remove("draft_n"));
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": BLADE_CSV, "sidecar": side}),
        )),
        422,
        "measured.sidecar.units.draft_n",
        "missing",
    );
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": BLADE_CSV, "sidecar": blade_sidecar(), "notes": "x"}),
        )),
        422,
        "measured.notes",
        "unknown field",
    );
    // Cone data on a blade; depth bands for a travelling tool.
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": CONE_CSV, "sidecar": cone_sidecar()}),
        )),
        422,
        "measured.csv",
        "cone_index_kpa",
    );
    let bands = "depth_from_m,depth_to_m,draft_n\n0.01,0.02,3\n0.02,0.03,4\n0.03,0.04,5\n";
    let mut side = blade_sidecar();
    side["units"] = json!({"depth_from_m": "m", "depth_to_m": "m", "draft_n": "N"});
    side["sd"] = json!({});
    err_of(
        &post(&with(
            lp.clone(),
            "measured",
            json!({"csv": bands, "sidecar": side}),
        )),
        422,
        "measured.csv",
        "not a band",
    );
    // Unknown fields, for each kind its own list.
    let e = err_of(
        &post(&with(lp.clone(), "kn", json!([1e4]))),
        422,
        "kn",
        "unknown field",
    );
    assert!(
        e["allowed"]
            .as_array()
            .is_some_and(|a| a.contains(&json!("options"))),
        "{e}"
    );
    err_of(
        &post(&with(cal.clone(), "options", json!({}))),
        422,
        "options",
        "unknown field",
    );
    // The loop's options.
    let opt = |o: Value| with(lp.clone(), "options", o);
    let e = err_of(
        &post(&opt(json!({"turbo": true}))),
        422,
        "options.turbo",
        "unknown field",
    );
    assert!(
        e["allowed"]
            .as_array()
            .is_some_and(|a| a.contains(&json!("effects"))),
        "{e}"
    );
    let e = err_of(
        &post(&opt(json!({"effects": ["gravity"]}))),
        422,
        "options.effects[0]",
        "gravity",
    );
    assert!(
        e["allowed"]
            .as_array()
            .is_some_and(|a| a.contains(&json!("tool_adhesion"))),
        "{e}"
    );
    err_of(
        &post(&opt(json!({"effects": []}))),
        422,
        "options.effects",
        "empty",
    );
    err_of(
        &post(&opt(json!({"seeds": 1}))),
        422,
        "options.seeds",
        "[2, 16]",
    );
    err_of(
        &post(&opt(json!({"seeds": 17}))),
        422,
        "options.seeds",
        "[2, 16]",
    );
    err_of(
        &post(&opt(json!({"seeds": 3, "trace_seeds": 5}))),
        422,
        "options.trace_seeds",
        "[1, 3]",
    );
    err_of(
        &post(&opt(json!({"null_draws": 5}))),
        422,
        "options.null_draws",
        "[100, 100000]",
    );
    err_of(
        &post(&opt(
            json!({"split": {"kind": "every_kth", "k": 1, "offset": 0}}),
        )),
        422,
        "options.split.k",
        ">= 2",
    );
    err_of(
        &post(&opt(json!({"knobs": ["mesh"]}))),
        422,
        "options.knobs[0]",
        "mesh",
    );
    let e = err_of(
        &post(&with(lp.clone(), "fidelity", json!("ultra"))),
        422,
        "fidelity",
        "one of",
    );
    assert_eq!(e["allowed"], json!(["default", "study", "coarse", "test"]));
    err_of(
        &post(&with(lp.clone(), "seed", json!(u64::MAX))),
        422,
        "seed",
        "2^64",
    );
    // The calibration's grid.
    err_of(
        &post(&with(cal.clone(), "kn", json!([]))),
        422,
        "kn",
        "1 to 20",
    );
    let e = err_of(
        &post(&with(cal.clone(), "kn", json!([1e4, -5]))),
        422,
        "kn[1]",
        "(0, 1e15]",
    );
    assert!(e["allowed"].is_string(), "{e}");
    err_of(
        &post(&with(cal.clone(), "kn_bar", json!("many"))),
        422,
        "kn_bar",
        "list",
    );
    err_of(
        &post(&with(cal.clone(), "seeds", json!(0))),
        422,
        "seeds",
        "[1, 16]",
    );
    err_of(
        &post(&with(cal.clone(), "seeds", json!(2.5))),
        422,
        "seeds",
        "whole number",
    );
    let many: Vec<f64> = (1..=20).map(|k| 1e3 * k as f64).collect();
    let big = with(
        with(with(cal.clone(), "kn", json!(many)), "kn_bar", json!(many)),
        "seeds",
        json!(10),
    );
    err_of(&post(&big), 422, "kn", "at most 1000");
    err_of(
        &post(&with(
            cal.clone(),
            "measured",
            json!({"csv": BLADE_CSV, "sidecar": blade_sidecar()}),
        )),
        422,
        "measured.csv",
        "cone_index_kpa",
    );
    err_of(
        &post(&with(
            cal.clone(),
            "measured",
            json!({"csv": "depth_m,cone_index_kpa,cone_index_kpa_sd\n0.05,45,5\n"}),
        )),
        422,
        "measured.csv",
        "sidecar",
    );
    err_of(
        &post(&with(cal.clone(), "scenario", tiny_blade_bin(0.08))),
        422,
        "scenario.tools.0.preset.kind",
        "cone",
    );
    let mut unbonded = tiny_cone();
    unbonded.as_object_mut().map(|o| o.remove("bonds"));
    err_of(
        &post(&with(cal.clone(), "scenario", unbonded)),
        422,
        "scenario",
        "parallel bonds",
    );
    let mut neg = tiny_cone();
    neg["soil"]["packing"]["radius_m"]["min"] = json!(-0.008);
    err_of(
        &post(&with(cal.clone(), "scenario", neg)),
        422,
        "scenario.soil.packing.radius_m.min",
        "must be",
    );
    // A fidelity that makes the bed too shallow for its balls.
    err_of(
        &post(&with(lp.clone(), "fidelity", json!("test"))),
        422,
        "scenario.soil.packing.depth_m",
        "at fidelity test",
    );
    // Nothing of that was stored.
    assert_eq!(c.get("/api/jobs").json()["count"], 0);
    // A calibration without a sidecar is accepted (the sidecar is optional there).
    let ok = with(cal.clone(), "measured", json!({"csv": CONE_CSV}));
    submit(&c, &ok);
    assert_eq!(c.get("/api/jobs").json()["count"], 1);
    drop(srv);
    // The operator's ball limit applies to every row's run.
    let d = tmp("studies-limits");
    let mut cfg = test_config(&d);
    cfg.limits.max_balls = 300;
    let srv = InProc::start(cfg, Some(idle()));
    let c = srv.client();
    err_of(
        &c.post("/api/jobs", &lp),
        422,
        "scenario.soil.packing",
        "at most 300",
    );
    assert_eq!(c.get("/api/jobs").json()["count"], 0);
}

#[test]
fn a_running_loop_job_is_cancelled_within_a_second() {
    let d = tmp("loop-cancel");
    let srv = InProc::start(test_config(&d), None);
    let c = srv.client();
    // Three metres of travel: each DEM run takes several seconds.
    let id = submit(&c, &loop_body(3.0));
    let t0 = Instant::now();
    while c.job(&id)["progress"]["stage"] != "baseline" {
        assert!(t0.elapsed() < Duration::from_secs(30), "{}", c.job(&id));
        std::thread::sleep(Duration::from_millis(20));
    }
    // The bed settles (a second or two), then the first run is under way.
    std::thread::sleep(Duration::from_millis(2500));
    assert_eq!(c.job(&id)["state"], "running");
    let t = Instant::now();
    let r = c.delete(&format!("/api/jobs/{id}"));
    let took = t.elapsed();
    assert_eq!(r.status, 200, "{}", r.text());
    assert_eq!(r.json()["state"], "cancelled");
    assert!(took < Duration::from_secs(1), "cancel took {took:?}");
    assert!(
        !srv.shared.is_live(id.parse().expect("uuid")),
        "the worker let go"
    );
    // The stopped run left nothing in the memo (a cancelled run is never kept).
    let memo = d.join("jobs").join(&id).join("memo");
    assert!(memo_files(&memo).is_empty(), "{:?}", memo_files(&memo));
    // The worker is free for the next job.
    let next = c.submit(&tiny_box(0.02));
    c.wait_for(&next, &["done"], Duration::from_secs(30));
    assert_eq!(c.job(&id)["state"], "cancelled");
}

#[test]
fn a_restart_keeps_a_studys_finished_runs_and_does_not_run_them_again() {
    let d = tmp("studies-restart");
    let mut srv = Binary::spawn(&d, &["--workers", "1"], &[]);
    let c = srv.client();
    let id = submit(&c, &calibration_body());
    let memo = d.join("jobs").join(&id).join("memo");
    let t0 = Instant::now();
    while memo_files(&memo).len() < 3 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no runs finished: {}",
            c.job(&id)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    srv.kill9();
    let kept: HashMap<String, (Vec<u8>, SystemTime)> = memo_files(&memo)
        .into_iter()
        .map(|n| {
            let p = memo.join(&n);
            let bytes = std::fs::read(&p).expect("read");
            let t = std::fs::metadata(&p)
                .and_then(|m| m.modified())
                .expect("mtime");
            (n, (bytes, t))
        })
        .collect();
    assert!(kept.len() >= 3 && kept.len() < 8, "{}", kept.len());
    let srv = Binary::spawn(&d, &["--workers", "1"], &[]);
    let c = srv.client();
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(90));
    assert_eq!(j["state"], "done", "{j}");
    // 1 when the kill met a batch of runs under way; 0 when it met the study waiting between
    // two batches, stored as queued then (`a_sweep_waiting_between_sub_runs_is_stored_as_queued`),
    // which a restart does not count against it.
    let requeued = j["requeued"].as_u64().expect("requeued");
    assert!(requeued <= 1, "{j}");
    for (n, (bytes, t)) in &kept {
        let p = memo.join(n);
        assert_eq!(&std::fs::read(&p).expect("read"), bytes, "{n} kept");
        assert_eq!(
            &std::fs::metadata(&p)
                .and_then(|m| m.modified())
                .expect("mtime"),
            t,
            "{n} not run again"
        );
    }
    // Every run executed once: the log of executions has no name twice.
    let log = std::fs::read_to_string(memo.join("executed.log")).expect("log");
    let lines: Vec<&str> = log.lines().collect();
    let distinct: HashSet<&str> = lines.iter().copied().collect();
    assert_eq!(distinct.len(), lines.len(), "{log}");
    let s = &j["summary"];
    assert_eq!(s["dem_runs"], 8, "{s}");
    assert_eq!(s["dem_runs_kept"], 8, "{s}");
    assert_eq!(
        s["dem_runs_executed"].as_u64(),
        Some(lines.len() as u64),
        "{s}"
    );
    assert!(s["dem_runs_executed"].as_u64() <= Some(8), "{s}");
    assert!(c.get(&format!("/api/jobs/{id}/result")).status == 200);
}
