//! Nothing lost: the real `soilbin serve` binary killed with `kill -9` (and stopped with
//! SIGTERM) while jobs are queued and running, then started again on the same data
//! directory.

mod common_service;

use common_service::*;
use serde_json::{Value, json};
use std::collections::HashMap;
use std::time::{Duration, Instant};

fn submit_as(c: &Client, owner: &str, sc: &Value) -> String {
    let r = c.post(
        "/api/jobs",
        &json!({"kind": "run", "owner": owner, "scenario": sc}),
    );
    assert_eq!(r.status, 201, "{}", r.text());
    r.json()["id"].as_str().expect("id").to_string()
}

fn folder(dir: &std::path::Path) -> HashMap<String, Vec<u8>> {
    let mut out = HashMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p
                    .strip_prefix(dir)
                    .expect("prefix")
                    .to_string_lossy()
                    .into_owned();
                out.insert(rel, std::fs::read(&p).expect("read"));
            }
        }
    }
    out
}

fn wait_progress(c: &Client, id: &str) {
    let t0 = Instant::now();
    while c.job(id)["progress"].is_null() {
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "{id} shows no progress"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn kill_9_with_jobs_queued_and_running_loses_nothing() {
    let d = tmp("restart");
    let mut srv = Binary::spawn(&d, &["--workers", "1"], &[]);
    let c = srv.client();
    // A finished job whose results must come through intact.
    let done = submit_as(&c, "dee", &tiny_blade(0.2));
    let done_before = c.wait_for(&done, &["done"], Duration::from_secs(60));
    let files_before = folder(&d.join("jobs").join(&done));
    let result_before = c.get(&format!("/api/jobs/{done}/result")).body;
    assert!(files_before.contains_key("result.json") && files_before.len() >= 3);
    // One running, three queued, from three owners.
    let long = tiny_box(200.0);
    let running = submit_as(&c, "ann", &long);
    c.wait_for(&running, &["running"], Duration::from_secs(30));
    wait_progress(&c, &running);
    let queued = [
        submit_as(&c, "bob", &long),
        submit_as(&c, "ann", &long),
        submit_as(&c, "cid", &long),
    ];
    for q in &queued {
        assert_eq!(c.job(q)["state"], "queued");
    }
    srv.kill9();
    let t_restart = soilbin::service::job::now_ms();
    let srv = Binary::spawn(&d, &["--workers", "1"], &[]);
    let c = srv.client();
    // Every job is there; the one that was running is queued again and says so.
    let all = c.get("/api/jobs").json();
    assert_eq!(all["count"], 5, "{all}");
    let r = c.job(&running);
    assert_eq!(r["requeued"], 1, "{r}");
    assert!(
        r["note"].as_str().unwrap_or("").contains("queued again"),
        "{r}"
    );
    assert!(
        ["queued", "running"].contains(&r["state"].as_str().unwrap_or("")),
        "{r}"
    );
    let mut now_running = 0;
    for id in queued.iter().chain([&running]) {
        let j = c.job(id);
        match j["state"].as_str() {
            Some("queued") => assert!(j["position"].as_u64().is_some(), "{j}"),
            Some("running") => {
                // Picked next by the restarted server, not left over from before.
                now_running += 1;
                let started = j["started"].as_str().unwrap_or("");
                assert!(
                    started >= soilbin::service::job::rfc3339(t_restart - 1000).as_str(),
                    "{j}"
                );
            }
            other => panic!("job {id} is {other:?} after the restart: {j}"),
        }
        if id != &running {
            assert_eq!(j["requeued"], 0, "{j}");
        }
    }
    assert!(now_running <= 1);
    // Fair after the restart too: bob (never served) goes before ann's second job.
    let bob = c.job(&queued[0]);
    let ann2 = c.job(&queued[1]);
    let rank = |j: &Value| match j["state"].as_str() {
        Some("running") => 0,
        _ => j["position"].as_u64().unwrap_or(99),
    };
    assert!(rank(&bob) < rank(&ann2), "bob {bob} ann {ann2}");
    // The finished job: same state, same summary, same files byte for byte.
    let done_after = c.job(&done);
    assert_eq!(done_after["state"], "done");
    assert_eq!(done_after["summary"], done_before["summary"]);
    assert_eq!(folder(&d.join("jobs").join(&done)), files_before);
    assert_eq!(
        c.get(&format!("/api/jobs/{done}/result")).body,
        result_before
    );
    // SIGTERM while a job runs: the same story, and the process leaves promptly.
    let first = c.get("/api/jobs?state=running").json();
    let t0 = Instant::now();
    while c.get("/api/jobs?state=running").json()["count"] == 0 {
        assert!(t0.elapsed() < Duration::from_secs(30));
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = first;
    let run_now = c.get("/api/jobs?state=running").json()["jobs"][0]["id"]
        .as_str()
        .expect("id")
        .to_string();
    let before = c.job(&run_now)["requeued"].as_u64().unwrap_or(0);
    let mut srv = srv;
    let pid = srv.child.id().to_string();
    let st = std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .expect("kill");
    assert!(st.success());
    let t0 = Instant::now();
    loop {
        if let Ok(Some(s)) = srv.child.try_wait() {
            assert!(s.success(), "exit after SIGTERM: {s}");
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let srv = Binary::spawn(&d, &["--workers", "1"], &[]);
    let c = srv.client();
    assert_eq!(c.get("/api/jobs").json()["count"], 5);
    assert_eq!(c.job(&run_now)["requeued"].as_u64(), Some(before + 1));
    // Clean up: cancel what is left.
    for id in queued.iter().chain([&running]) {
        let r = c.delete(&format!("/api/jobs/{id}"));
        assert!([200, 409].contains(&r.status), "{}", r.text());
    }
    assert_eq!(c.get("/api/jobs?state=cancelled").json()["count"], 4);
}

#[test]
fn a_sweep_keeps_its_finished_sub_runs_across_kill_9() {
    let d = tmp("restart-sweep");
    let mut srv = Binary::spawn(&d, &[], &[]);
    let c = srv.client();
    let sweep = json!({
        "kind": "sweep", "name": "three long durations",
        "base": tiny_box(4.0), "vary": {"run.duration_s": [4.0, 4.1, 4.2]},
    });
    let r = c.post("/api/jobs", &sweep);
    assert_eq!(r.status, 201, "{}", r.text());
    let id = r.json()["id"].as_str().expect("id").to_string();
    let first = d.join("jobs").join(&id).join("points/0000/result.json");
    let t0 = Instant::now();
    while !first.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the first sub-run did not finish"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(100));
    let kept = std::fs::read(&first).expect("read");
    let kept_time = std::fs::metadata(&first)
        .and_then(|m| m.modified())
        .expect("mtime");
    srv.kill9();
    let srv = Binary::spawn(&d, &[], &[]);
    let c = srv.client();
    let j = c.wait_for(&id, &["done", "failed"], Duration::from_secs(120));
    assert_eq!(j["state"], "done", "{j}");
    assert_eq!(j["requeued"], 1);
    assert!(j["note"].as_str().unwrap_or("").contains("queued again"));
    assert_eq!(
        std::fs::read(&first).expect("read"),
        kept,
        "the finished sub-run was kept"
    );
    assert_eq!(
        std::fs::metadata(&first)
            .and_then(|m| m.modified())
            .expect("mtime"),
        kept_time,
        "and not run again"
    );
    let res = c.get(&format!("/api/jobs/{id}/result")).json();
    assert_eq!(res["points"].as_array().map(Vec::len), Some(3));
}
