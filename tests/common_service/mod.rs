//! Helpers for the service tests: a small HTTP/1.1 client over loopback TCP (raw paths, so
//! that path tricks reach the server as written), an SSE reader, the service started
//! in-process on port 0 or as the real `soilbin serve` binary, and small scenarios.
#![allow(dead_code)]

use serde_json::{Value, json};
use soilbin::service::worker::Executor;
use soilbin::service::{Config, Shared, app};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A fresh temporary folder.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "soilbin-svc-{}-{name}-{}",
        std::process::id(),
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// An HTTP response.
#[derive(Debug)]
pub struct Resp {
    /// Status code.
    pub status: u16,
    /// Headers, names lower-cased.
    pub headers: Vec<(String, String)>,
    /// Body.
    pub body: Vec<u8>,
}

impl Resp {
    /// The body as JSON (panics with the body when it is not).
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!(
                "status {}: body is not JSON ({e}): {}",
                self.status,
                String::from_utf8_lossy(&self.body)
            )
        })
    }

    /// A header.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// The body as text.
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

fn read_head(r: &mut BufReader<TcpStream>) -> (u16, Vec<(String, String)>) {
    let mut line = String::new();
    r.read_line(&mut line).expect("status line");
    let status: u16 = line
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("bad status line `{line}`"));
    let mut headers = Vec::new();
    loop {
        let mut h = String::new();
        r.read_line(&mut h).expect("header");
        let h = h.trim_end();
        if h.is_empty() {
            break;
        }
        if let Some((n, v)) = h.split_once(':') {
            headers.push((n.trim().to_ascii_lowercase(), v.trim().to_string()));
        }
    }
    (status, headers)
}

/// Send one request (`Connection: close`) with raw `path` and read the whole reply.
pub fn request(
    addr: SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&[u8]>,
) -> Resp {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(60))).ok();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    for (n, v) in headers {
        req.push_str(&format!("{n}: {v}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).expect("write");
    if let Some(b) = body {
        // A server may answer (413) and close before reading a large body.
        let _ = s.write_all(b);
    }
    let mut r = BufReader::new(s);
    let (status, headers) = read_head(&mut r);
    let chunked = headers
        .iter()
        .any(|(n, v)| n == "transfer-encoding" && v.contains("chunked"));
    let mut body = Vec::new();
    if chunked {
        loop {
            let mut size = String::new();
            if r.read_line(&mut size).unwrap_or(0) == 0 {
                break;
            }
            let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
            if n == 0 {
                break;
            }
            let mut chunk = vec![0; n];
            r.read_exact(&mut chunk).expect("chunk");
            body.extend_from_slice(&chunk);
            let mut crlf = String::new();
            let _ = r.read_line(&mut crlf);
        }
    } else if let Some(len) = headers
        .iter()
        .find(|(n, _)| n == "content-length")
        .and_then(|(_, v)| v.parse::<usize>().ok())
    {
        body.resize(len, 0);
        r.read_exact(&mut body).expect("body");
    } else {
        let _ = r.read_to_end(&mut body);
    }
    Resp {
        status,
        headers,
        body,
    }
}

/// A client bound to one server, with an optional token.
#[derive(Clone)]
pub struct Client {
    /// Server address.
    pub addr: SocketAddr,
    /// Bearer token.
    pub token: Option<String>,
}

impl Client {
    /// A client without a token.
    pub fn new(addr: SocketAddr) -> Self {
        Client { addr, token: None }
    }

    /// The same server with a token.
    pub fn with_token(&self, t: &str) -> Self {
        Client {
            addr: self.addr,
            token: Some(t.to_string()),
        }
    }

    fn auth(&self) -> Vec<(&str, String)> {
        self.token
            .iter()
            .map(|t| ("Authorization", format!("Bearer {t}")))
            .collect()
    }

    /// Any request.
    pub fn send(&self, method: &str, path: &str, body: Option<&[u8]>) -> Resp {
        let a = self.auth();
        let h: Vec<(&str, &str)> = a.iter().map(|(n, v)| (*n, v.as_str())).collect();
        request(self.addr, method, path, &h, body)
    }

    /// GET.
    pub fn get(&self, path: &str) -> Resp {
        self.send("GET", path, None)
    }

    /// POST JSON.
    pub fn post(&self, path: &str, body: &Value) -> Resp {
        self.send("POST", path, Some(body.to_string().as_bytes()))
    }

    /// DELETE.
    pub fn delete(&self, path: &str) -> Resp {
        self.send("DELETE", path, None)
    }

    /// Submit a run and return its id (panics unless 201).
    pub fn submit(&self, scenario: &Value) -> String {
        let r = self.post("/api/jobs", &json!({"kind": "run", "scenario": scenario}));
        assert_eq!(r.status, 201, "submit: {}", r.text());
        r.json()["id"].as_str().expect("id").to_string()
    }

    /// GET a job.
    pub fn job(&self, id: &str) -> Value {
        let r = self.get(&format!("/api/jobs/{id}"));
        assert_eq!(r.status, 200, "{}", r.text());
        r.json()
    }

    /// Wait until a job is in one of `states`; returns it.
    pub fn wait_for(&self, id: &str, states: &[&str], timeout: Duration) -> Value {
        let t0 = Instant::now();
        loop {
            let j = self.job(id);
            if states.contains(&j["state"].as_str().unwrap_or("")) {
                return j;
            }
            assert!(
                t0.elapsed() < timeout,
                "job {id} did not reach {states:?} in {timeout:?}: {j}"
            );
            std::thread::sleep(Duration::from_millis(25));
        }
    }
}

/// One server-sent event.
#[derive(Clone, Debug)]
pub struct SseEvent {
    /// Event name.
    pub name: String,
    /// Data as JSON.
    pub data: Value,
}

/// A connection reading an event stream.
pub struct Sse {
    reader: BufReader<TcpStream>,
}

impl Sse {
    /// Open `path` as an event stream.
    pub fn open(addr: SocketAddr, path: &str, token: Option<&str>) -> Sse {
        let mut s = TcpStream::connect(addr).expect("connect");
        s.set_read_timeout(Some(Duration::from_secs(30))).ok();
        let auth = token
            .map(|t| format!("Authorization: Bearer {t}\r\n"))
            .unwrap_or_default();
        write!(
            s,
            "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n{auth}\r\n"
        )
        .expect("write");
        let mut reader = BufReader::new(s);
        let (status, headers) = read_head(&mut reader);
        assert_eq!(status, 200, "events: status {status}");
        assert!(
            headers
                .iter()
                .any(|(n, v)| n == "content-type" && v.starts_with("text/event-stream")),
            "events: {headers:?}"
        );
        Sse { reader }
    }

    /// The next event (None at the end of the stream). Chunk sizes and comments are skipped.
    pub fn next(&mut self) -> Option<SseEvent> {
        let mut name = String::from("message");
        let mut data = String::new();
        loop {
            let mut line = String::new();
            match self.reader.read_line(&mut line) {
                Ok(0) | Err(_) => return None,
                Ok(_) => {}
            }
            let l = line.trim_end_matches(['\r', '\n']);
            if let Some(v) = l.strip_prefix("event:") {
                name = v.trim().to_string();
            } else if let Some(v) = l.strip_prefix("data:") {
                data.push_str(v.trim_start());
            } else if l.is_empty() && !data.is_empty() {
                let data = serde_json::from_str(&data).unwrap_or(Value::String(data));
                return Some(SseEvent { name, data });
            } else if l == "0" {
                // The last chunk of a chunked body.
                let mut end = String::new();
                let _ = self.reader.read_line(&mut end);
                return None;
            }
        }
    }

    /// Read until the stream ends (or `limit` events).
    pub fn collect(&mut self, limit: usize) -> Vec<SseEvent> {
        let mut out = Vec::new();
        while out.len() < limit {
            match self.next() {
                Some(e) => out.push(e),
                None => break,
            }
        }
        out
    }
}

/// The service running in this process on a loopback port.
pub struct InProc {
    /// Address.
    pub addr: SocketAddr,
    /// Its shared state.
    pub shared: Arc<Shared>,
    /// The data directory.
    pub data_dir: PathBuf,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl InProc {
    /// Start with `config` (and an executor other than the real one, if given).
    pub fn start(config: Config, executor: Option<Executor>) -> InProc {
        InProc::start_shared(Shared::open(config, executor).expect("open the service"))
    }

    /// Start on a service state already opened (with a store of the test's, say).
    pub fn start_shared(shared: Arc<Shared>) -> InProc {
        let data_dir = shared.config.data_dir.clone();
        shared.start_workers().expect("workers");
        let (addr_tx, addr_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let s2 = shared.clone();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .expect("runtime");
            rt.block_on(async move {
                let l = tokio::net::TcpListener::bind("127.0.0.1:0")
                    .await
                    .expect("bind");
                addr_tx.send(l.local_addr().expect("addr")).expect("send");
                let _ = axum::serve(l, app(s2))
                    .with_graceful_shutdown(async move {
                        let _ = stop_rx.await;
                    })
                    .await;
            });
            rt.shutdown_timeout(Duration::from_millis(200));
        });
        let addr = addr_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("server address");
        InProc {
            addr,
            shared,
            data_dir,
            stop: Some(stop_tx),
            thread: Some(thread),
        }
    }

    /// A client without a token.
    pub fn client(&self) -> Client {
        Client::new(self.addr)
    }
}

impl Drop for InProc {
    fn drop(&mut self) {
        self.shared.shutdown();
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        // Keep the data directory of a failed test for a look; tidy up after a passing one.
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.data_dir);
        }
    }
}

/// The real `soilbin serve` binary on a loopback port.
pub struct Binary {
    /// Address.
    pub addr: SocketAddr,
    /// The process.
    pub child: Child,
    data_dir: PathBuf,
}

impl Binary {
    /// Spawn `soilbin serve --addr 127.0.0.1:0 --data-dir DIR ARGS...` and read its URL.
    pub fn spawn(data_dir: &Path, args: &[&str], envs: &[(&str, &str)]) -> Binary {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_soilbin"));
        cmd.args(["serve", "--addr", "127.0.0.1:0", "--data-dir"])
            .arg(data_dir)
            .args(args)
            .env_remove("SOILBIN_TOKENS")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        for (k, v) in envs {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("spawn soilbin serve");
        let out = child.stdout.take().expect("stdout");
        let mut lines = BufReader::new(out).lines();
        let first = lines.next().and_then(|l| l.ok()).unwrap_or_else(|| {
            panic!(
                "soilbin serve printed nothing (exit: {:?})",
                child.try_wait()
            )
        });
        let url = first
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .unwrap_or_else(|| panic!("no URL in `{first}`"));
        let addr: SocketAddr = url
            .trim_start_matches("http://")
            .trim_end_matches('/')
            .parse()
            .unwrap_or_else(|e| panic!("bad URL {url}: {e}"));
        // Keep draining stdout so the server never blocks on it.
        std::thread::spawn(move || for _ in lines {});
        Binary {
            addr,
            child,
            data_dir: data_dir.to_path_buf(),
        }
    }

    /// A client without a token.
    pub fn client(&self) -> Client {
        Client::new(self.addr)
    }

    /// `kill -9`.
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Binary {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.data_dir);
        }
    }
}

/// The settle-box example made small: a 0.1 m box of about 200 balls, no tool, run for
/// `duration_s` of simulated time (0.1 s takes a fraction of a second).
pub fn tiny_box(duration_s: f64) -> Value {
    let mut sc: Value =
        serde_json::from_str(include_str!("../../examples/settle-box.json")).expect("example");
    sc["name"] = json!("a tiny settling box");
    sc["soil"]["packing"]["hi_m"] = json!([0.1, 0.1, 0.1]);
    sc["container"]["hi_m"] = json!([0.1, 0.1, 0.2]);
    sc["run"]["duration_s"] = json!(duration_s);
    sc
}

/// The blade example made small: about 280 balls, a 0.06 m blade travelling 0.12 m, four
/// passes (under a second on two cores).
pub fn tiny_blade(duration_s: f64) -> Value {
    let mut sc: Value =
        serde_json::from_str(include_str!("../../examples/blade-bonded.json")).expect("example");
    sc["name"] = json!("a tiny bonded bed and blade");
    sc["soil"]["packing"]["hi_m"] = json!([0.2, 0.1, 0.08]);
    sc["container"]["hi_m"] = json!([0.2, 0.1, 0.2]);
    let part = &mut sc["tools"][0]["parts"][0]["shape"];
    part["center_m"] = json!([0.03, 0.05, 0.08]);
    part["size_m"] = json!([0.01, 0.06, 0.08]);
    sc["tools"][0]["motion"]["pivot_m"] = json!([0.03, 0.05, 0.08]);
    sc["tools"][0]["pass_length_m"] = json!(0.03);
    sc["settle"]["max_s"] = json!(0.25);
    sc["run"] = json!({"duration_s": duration_s, "record_every": 20});
    sc
}

/// A config for a test: the given data dir, one worker on one thread (tests run side by
/// side on a small machine).
pub fn test_config(data_dir: &Path) -> Config {
    let mut c = Config::new(data_dir);
    c.threads_per_worker = Some(1);
    c
}

/// The study's cone scenario made tiny: a 0.12 m square bin, a 0.1 m bed of 8-12 mm balls
/// (about 160), the cone pushed 50 mm at 0.1 m/s (a quarter of a second per run).
pub fn tiny_cone() -> Value {
    let mut sc: Value =
        serde_json::from_str(include_str!("../../examples/study-cone.json")).expect("example");
    sc["name"] = json!("a tiny cone bed");
    sc["soil"]["packing"]["radius_m"] = json!({"min": 0.008, "max": 0.012});
    sc["soil"]["packing"]["depth_m"] = json!(0.1);
    sc["container"]["hi_m"] = json!([0.12, 0.12, 0.3]);
    let cone = &mut sc["tools"][0]["preset"]["cone"];
    cone["depth_m"] = json!(0.05);
    cone["push_speed_m_s"] = json!(0.1);
    cone["shaft_length_m"] = json!(0.1);
    sc
}

/// A small walled blade bin: 0.25 x 0.1 m, radius 5-8 mm, about 600 balls, `travel_m` of
/// travel.
pub fn tiny_blade_bin(travel_m: f64) -> Value {
    json!({
        "name": "service loop test: small blade bin",
        "seed": 1,
        "soil": {"packing": {"kind": "bed", "radius_m": {"min": 0.005, "max": 0.008}, "depth_m": 0.06},
                 "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
        "contact": {"dashpot": {"kind": "critical", "beta_n": 0.3}},
        "container": {"lo_m": [0, 0, 0], "hi_m": [0.25, 0.1, 0.3],
                      "material": {"kn_n_m": 1e9, "ks_n_m": 1e9, "mu": 0.42}},
        "tools": [{"name": "blade", "preset": {"kind": "blade",
            "blade": {"width_m": 0.04, "rake_deg": 60, "thickness_m": 0.01, "length_m": 0.1},
            "depth_m": 0.03, "speed_m_s": 0.5, "entry_m": 0.03, "pass_length_m": 0.02,
            "travel_m": travel_m}}],
        "run": {}
    })
}

/// Made-up drafts of [`tiny_blade_bin`] at four depths (a loop's measured data).
pub const BLADE_CSV: &str = "depth_m,speed_m_s,draft_n,draft_n_sd\n\
0.02,0.5,3.0,0.4\n0.025,0.5,4.0,0.5\n0.03,0.5,4.8,0.5\n0.035,0.5,6.0,0.6\n";

/// The sidecar of [`BLADE_CSV`].
pub fn blade_sidecar() -> Value {
    json!({
        "tool": "flat blade 40 mm, rake 60 deg (test)",
        "soil": "a small DEM bin (test)",
        "units": {"depth_m": "m", "speed_m_s": "m/s", "draft_n": "N", "draft_n_sd": "N"},
        "source": "tests/common_service: made-up drafts",
        "sd": {"draft_n_sd": {"method": "synthetic", "text": "about a tenth of the value"}}
    })
}
