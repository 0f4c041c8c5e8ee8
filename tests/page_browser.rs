//! The page in a real browser: headless Chromium driven through chromedriver's W3C
//! WebDriver HTTP API on loopback. Pick an example, paste a small scenario, submit, watch
//! it finish, and read the draft and vertical force off the page against the job's
//! `result.json`. Needs Debian's `chromium` and `chromium-driver`
//! (`apt-get install -y chromium chromium-driver`); without them this test fails and says so.

mod common_service;

use common_service::*;
use serde_json::{Value, json};
use std::net::{SocketAddr, TcpListener};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

struct Driver {
    addr: SocketAddr,
    child: Child,
    session: String,
}

impl Driver {
    fn start(profile: &std::path::Path) -> Driver {
        for (p, what) in [(CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")] {
            assert!(
                std::path::Path::new(p).exists(),
                "{p} is missing: the page test needs headless Chromium. Install it with \
                 `apt-get update && apt-get install -y chromium chromium-driver` ({what})"
            );
        }
        let port = TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .expect("a free port")
            .port();
        let child = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let addr: SocketAddr = format!("127.0.0.1:{port}").parse().expect("addr");
        let t0 = Instant::now();
        loop {
            if std::net::TcpStream::connect(addr).is_ok() {
                let r = request(addr, "GET", "/status", &[], None);
                if r.status == 200 && r.json()["value"]["ready"] == json!(true) {
                    break;
                }
            }
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "chromedriver did not start"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu",
                         "--disable-dev-shm-usage", "--window-size=1280,1400",
                         format!("--user-data-dir={}", profile.display())]
            }
        }}});
        let mut d = Driver {
            addr,
            child,
            session: String::new(),
        };
        let r = d.call("POST", "/session", Some(caps));
        d.session = r["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no session: {r}"))
            .to_string();
        d
    }

    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let b = body.map(|b| b.to_string());
        let r = request(
            self.addr,
            method,
            path,
            &[],
            b.as_deref().map(str::as_bytes),
        );
        let v = r.json();
        assert_eq!(r.status, 200, "{method} {path}: {v}");
        v["value"].clone()
    }

    fn s(&self, rest: &str) -> String {
        format!("/session/{}{rest}", self.session)
    }

    fn go(&self, url: &str) {
        self.call("POST", &self.s("/url"), Some(json!({"url": url})));
    }

    fn find(&self, css: &str) -> String {
        let v = self.call(
            "POST",
            &self.s("/element"),
            Some(json!({"using": "css selector", "value": css})),
        );
        v[ELEMENT].as_str().expect("element id").to_string()
    }

    fn click(&self, css: &str) {
        let e = self.find(css);
        self.call(
            "POST",
            &self.s(&format!("/element/{e}/click")),
            Some(json!({})),
        );
    }

    fn type_into(&self, css: &str, text: &str) {
        let e = self.find(css);
        self.call(
            "POST",
            &self.s(&format!("/element/{e}/clear")),
            Some(json!({})),
        );
        self.call(
            "POST",
            &self.s(&format!("/element/{e}/value")),
            Some(json!({"text": text})),
        );
    }

    fn text(&self, css: &str) -> String {
        let e = self.find(css);
        self.call("GET", &self.s(&format!("/element/{e}/text")), None)
            .as_str()
            .unwrap_or("")
            .to_string()
    }

    fn js(&self, script: &str) -> Value {
        self.call(
            "POST",
            &self.s("/execute/sync"),
            Some(json!({"script": script, "args": []})),
        )
    }

    fn wait_js(&self, script: &str, timeout: Duration) -> Value {
        let t0 = Instant::now();
        loop {
            let v = self.js(script);
            if !v.is_null() && v != json!(false) {
                return v;
            }
            assert!(t0.elapsed() < timeout, "timed out waiting for `{script}`");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn screenshot(&self, path: &std::path::Path) {
        let b64 = self.call("GET", &self.s("/screenshot"), None);
        if let Some(s) = b64.as_str()
            && let Some(bytes) = base64_decode(s)
        {
            let _ = std::fs::write(path, bytes);
        }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let _ = request(
                self.addr,
                "DELETE",
                &format!("/session/{}", self.session),
                &[],
                None,
            );
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => Some(c - b'A'),
        b'a'..=b'z' => Some(c - b'a' + 26),
        b'0'..=b'9' => Some(c - b'0' + 52),
        b'+' => Some(62),
        b'/' => Some(63),
        _ => None,
    };
    let clean: Vec<u8> = s
        .bytes()
        .filter(|c| !c.is_ascii_whitespace() && *c != b'=')
        .collect();
    let mut out = Vec::with_capacity(clean.len() * 3 / 4);
    for chunk in clean.chunks(4) {
        let v: Vec<u8> = chunk.iter().map(|&c| val(c)).collect::<Option<_>>()?;
        let n = v
            .iter()
            .enumerate()
            .fold(0u32, |a, (k, &x)| a | (u32::from(x) << (18 - 6 * k)));
        out.push((n >> 16) as u8);
        if v.len() > 2 {
            out.push((n >> 8) as u8);
        }
        if v.len() > 3 {
            out.push(n as u8);
        }
    }
    Some(out)
}

fn number(s: &str) -> f64 {
    s.trim()
        .parse()
        .unwrap_or_else(|_| panic!("`{s}` on the page is not a number"))
}

#[test]
fn submit_watch_and_read_the_forces_off_the_page() {
    let d = tmp("page");
    let srv = InProc::start(test_config(&d), None);
    let drv = Driver::start(&d.join("chromium-profile"));
    drv.go(&format!("http://{}/", srv.addr));
    // The examples load into the picker, and picking one fills the editor.
    drv.wait_js(
        "return document.querySelectorAll('#example option').length > 2",
        Duration::from_secs(20),
    );
    drv.click("#example option[value='settle-box']");
    let filled = drv.wait_js(
        "const v = document.getElementById('scenario').value; return v.length > 0 ? v : null",
        Duration::from_secs(5),
    );
    assert!(
        filled
            .as_str()
            .unwrap_or("")
            .contains("a box of balls settling")
    );
    // Paste a small blade scenario instead, and submit it.
    let sc = tiny_blade(0.3);
    drv.type_into(
        "#scenario",
        &serde_json::to_string_pretty(&sc).expect("json"),
    );
    drv.type_into("#owner", "pat");
    drv.click("#submit");
    let id = drv
        .wait_js(
            "const t = document.getElementById('job-id').textContent; return t.length == 36 ? t : null",
            Duration::from_secs(20),
        )
        .as_str()
        .expect("job id")
        .to_string();
    // It shows up in the queue, runs, and ends with its summary.
    drv.wait_js(
        &format!("return !!document.querySelector(\"#queue tr[data-id='{id}']\")"),
        Duration::from_secs(20),
    );
    drv.wait_js(
        "return document.getElementById('result').dataset.ready === '1'",
        Duration::from_secs(90),
    );
    drv.screenshot(&d.join("page.png"));
    assert_eq!(drv.text("#job-state"), "done");
    let result = srv.client().get(&format!("/api/jobs/{id}/result")).json();
    let s = &result["summary"];
    let close = |page: f64, want: f64, what: &str| {
        assert!(
            (page - want).abs() <= 1e-5 * want.abs().max(1e-9),
            "{what}: page {page}, result.json {want}"
        );
    };
    let draft = s["draft_n"]["mean"].as_f64().expect("draft");
    let vertical = s["vertical_n"]["mean"].as_f64().expect("vertical");
    close(number(&drv.text("#draft-mean")), draft, "draft");
    close(number(&drv.text("#vertical-mean")), vertical, "vertical");
    // The std is shown to three digits.
    let std_page = number(&drv.text("#draft-std"));
    let std_want = s["draft_n"]["std"].as_f64().expect("std");
    assert!(
        (std_page - std_want).abs() <= 5e-3 * std_want.abs().max(1e-9),
        "std {std_page} vs {std_want}"
    );
    assert_eq!(drv.text("#sum-balls"), s["balls"].to_string());
    // The live forces were streamed and plotted: the last one shown is the last row of the
    // time series.
    let plotted: usize = drv
        .js("return Number(document.getElementById('chart').dataset.points)")
        .as_u64()
        .unwrap_or(0) as usize;
    let csv = srv
        .client()
        .get(&format!("/api/jobs/{id}/timeseries.csv"))
        .text();
    let rows = csv.lines().count() - 1;
    // One point per recorded row (and one at the start of the run stage).
    assert!(
        plotted > 10 && plotted >= rows / 2 && plotted <= rows + 1,
        "plotted {plotted} of {rows} rows"
    );
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let last: Vec<&str> = csv.lines().last().expect("row").split(',').collect();
    let col = |name: &str| -> f64 {
        let k = header
            .iter()
            .position(|h| h.starts_with(name))
            .unwrap_or_else(|| panic!("no {name} column"));
        last[k].parse().expect("number")
    };
    let live_d = number(&drv.text("#live-draft"));
    let live_v = number(&drv.text("#live-vertical"));
    assert!(
        (live_d - col("draft_n")).abs() <= 1e-3 * col("draft_n").abs().max(1e-6),
        "live draft {live_d}"
    );
    assert!(
        (live_v - col("vertical_n")).abs() <= 1e-3 * col("vertical_n").abs().max(1e-6),
        "live vertical {live_v}"
    );
    let line = drv.js("return document.getElementById('draft-line').getAttribute('points').trim().split(' ').length");
    assert!(
        line.as_u64().unwrap_or(0) > 10,
        "the draft line has points: {line}"
    );
    // Plots and downloads.
    let imgs = drv.js("return Array.from(document.querySelectorAll('#plots img')).filter(i => i.complete && i.naturalWidth > 0).length");
    assert!(imgs.as_u64().unwrap_or(0) >= 1, "plots shown: {imgs}");
    let links = drv
        .js("return Array.from(document.querySelectorAll('#downloads a')).map(a => a.textContent)");
    let links: Vec<&str> = links
        .as_array()
        .expect("links")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    for f in ["result.json", "timeseries.csv", "plots/forces.svg"] {
        assert!(links.contains(&f), "download {f} in {links:?}");
    }
    // A bad scenario is refused on the page with the field named.
    drv.type_into("#scenario", "{\"soil\": 1}");
    drv.click("#submit");
    let msg = drv.wait_js(
        "const t = document.getElementById('submit-msg').textContent; return t.includes('field') ? t : null",
        Duration::from_secs(10),
    );
    assert!(msg.as_str().unwrap_or("").contains("scenario"), "{msg}");
}
