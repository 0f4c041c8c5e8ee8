// The soilbin page: submit a scenario, watch the queue, follow one job live over
// server-sent events, then show its summary, plots and downloads. No libraries.
"use strict";

const $ = (id) => document.getElementById(id);
const state = { examples: [], selected: null, source: null, points: [], drawPending: false, lastJob: null };

function token() { return $("token").value.trim(); }

function headers(extra) {
  const h = Object.assign({}, extra || {});
  if (token()) h["Authorization"] = "Bearer " + token();
  return h;
}

async function api(path, opts) {
  const o = Object.assign({}, opts || {});
  o.headers = headers(o.headers);
  const r = await fetch(path, o);
  const text = await r.text();
  let body = null;
  try { body = text ? JSON.parse(text) : null; } catch (_) { body = text; }
  if (!r.ok) {
    const e = new Error((body && body.error) || ("HTTP " + r.status));
    e.body = body; e.status = r.status;
    throw e;
  }
  return body;
}

function fmt(x, digits) {
  if (x === null || x === undefined || !isFinite(x)) return "\u2013";
  const d = digits || 6;
  const a = Math.abs(x);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return Number(x).toExponential(d - 1);
  return String(Number(Number(x).toPrecision(d)));
}

function setNum(id, x, digits) {
  const el = $(id);
  el.textContent = fmt(x, digits);
  if (x !== null && x !== undefined) el.dataset.value = String(x);
}

function errorText(e) {
  let s = e.message;
  if (e.body && e.body.field) s += " (field " + e.body.field + ")";
  if (e.body && e.body.allowed) s += "\nallowed: " + (Array.isArray(e.body.allowed) ? e.body.allowed.join(", ") : e.body.allowed);
  return s;
}

// ---- examples and submission ------------------------------------------------------------

async function loadExamples() {
  try {
    const r = await api("/api/examples");
    state.examples = r.examples;
    const sel = $("example");
    for (const ex of r.examples) {
      const o = document.createElement("option");
      o.value = ex.name;
      o.textContent = ex.name + " \u2014 " + (ex.description || "");
      sel.appendChild(o);
    }
  } catch (e) {
    $("submit-msg").textContent = "cannot load the examples: " + e.message;
  }
}

function pickExample() {
  const ex = state.examples.find((e) => e.name === $("example").value);
  if (ex) $("scenario").value = JSON.stringify(ex.scenario, null, 2);
}

async function submit() {
  const msg = $("submit-msg");
  msg.className = ""; msg.textContent = "";
  let scenario;
  try { scenario = JSON.parse($("scenario").value); } catch (e) {
    msg.className = "error"; msg.textContent = "the scenario is not valid JSON: " + e.message; return;
  }
  // A sweep, calibration or loop document (its `kind` set) is its own body; anything else is
  // a run's scenario.
  const own = scenario && ["sweep", "calibration", "loop"].includes(scenario.kind);
  const body = own ? Object.assign({}, scenario) : { kind: "run", scenario: scenario };
  const owner = $("owner").value.trim();
  if (owner) body.owner = owner;
  $("submit").disabled = true;
  try {
    const r = await api("/api/jobs", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    msg.className = "ok";
    msg.textContent = "queued as " + r.id.slice(0, 8) + (r.position ? " (position " + r.position + ")" : "");
    select(r.id);
    refreshQueue();
  } catch (e) {
    msg.className = "error"; msg.textContent = errorText(e);
  } finally {
    $("submit").disabled = false;
  }
}

// ---- the queue --------------------------------------------------------------------------

function where(j) {
  if (j.state === "queued") return j.position ? "#" + j.position + " in queue" : "queued";
  if (j.state === "running" && j.progress) return fmt(j.progress.percent, 3) + "% " + j.progress.stage;
  if (j.state === "failed") return (j.reason || "").slice(0, 60);
  if (j.state === "done" && j.summary && j.summary.draft_n) return "draft " + fmt(j.summary.draft_n.mean, 4) + " N";
  if (j.state === "done" && j.summary && j.summary.verdict) return "verdict " + j.summary.verdict;
  if (j.state === "done" && j.summary && j.summary.best) return "best error " + fmt(100 * j.summary.best.rel_err, 3) + "%";
  return "";
}

async function refreshQueue() {
  try {
    const r = await api("/api/jobs?limit=50");
    const tb = $("queue").querySelector("tbody");
    tb.textContent = "";
    for (const j of r.jobs) {
      const tr = document.createElement("tr");
      tr.dataset.id = j.id;
      if (j.id === state.selected) tr.className = "selected";
      const cells = [j.id.slice(0, 8), j.owner, j.state, where(j), (j.created || "").replace("T", " ").slice(0, 19)];
      cells.forEach((c, k) => {
        const td = document.createElement("td");
        if (k === 2) { const s = document.createElement("span"); s.className = "state " + c; s.textContent = c; td.appendChild(s); }
        else td.textContent = c;
        tr.appendChild(td);
      });
      tr.addEventListener("click", () => select(j.id));
      tb.appendChild(tr);
    }
    $("queue-empty").hidden = r.jobs.length > 0;
  } catch (e) {
    $("queue-empty").hidden = false;
    $("queue-empty").textContent = e.status === 401 ? "Enter an API token to see the queue." : "Cannot load the queue: " + e.message;
  }
}

async function refreshHealth() {
  try {
    const h = await api("/api/health");
    $("health").textContent = "soilbin " + h.version + " \u00b7 " + h.workers + " worker(s) \u00b7 " + h.running + " running \u00b7 " + h.queued + " queued";
  } catch (e) {
    $("health").textContent = "service unreachable";
  }
}

// ---- one job ----------------------------------------------------------------------------

function select(id) {
  if (state.source) { state.source.close(); state.source = null; }
  state.selected = id;
  state.points = [];
  state.lastJob = null;
  $("job-panel").hidden = false;
  $("job-id").textContent = id;
  $("result").hidden = true;
  $("job-reason").hidden = true;
  $("job-note").hidden = true;
  $("progress-bar").style.width = "0";
  $("progress-text").textContent = "";
  for (const k of ["live-draft", "live-vertical", "live-bonds"]) $(k).textContent = "\u2013";
  draw();
  for (const tr of $("queue").querySelectorAll("tbody tr")) tr.className = tr.dataset.id === id ? "selected" : "";
  let url = "/api/jobs/" + id + "/events";
  if (token()) url += "?access_token=" + encodeURIComponent(token());
  const es = new EventSource(url);
  state.source = es;
  es.addEventListener("state", (ev) => showJob(JSON.parse(ev.data)));
  es.addEventListener("progress", (ev) => showProgress(JSON.parse(ev.data)));
  es.addEventListener("forces", (ev) => addForces(JSON.parse(ev.data)));
  es.addEventListener("done", (ev) => { es.close(); finished(JSON.parse(ev.data)); });
  es.addEventListener("failed", (ev) => { es.close(); failed(JSON.parse(ev.data)); });
  es.onerror = () => {
    // The stream ends after a cancelled job's last state; otherwise the browser retries.
    if (state.lastJob && ["done", "failed", "cancelled"].includes(state.lastJob.state)) es.close();
  };
}

function showJob(j) {
  if (j.id !== state.selected) return;
  state.lastJob = j;
  const s = $("job-state");
  s.textContent = j.state; s.className = "state " + j.state;
  $("cancel").hidden = !(j.state === "queued" || j.state === "running");
  if (j.state === "queued") $("progress-text").textContent = j.position ? "queued, position " + j.position : "queued";
  if (j.progress) showProgress(j.progress);
  if (j.note) { $("job-note").hidden = false; $("job-note").textContent = j.note; }
  if (j.reason && j.state !== "done") { $("job-reason").hidden = false; $("job-reason").textContent = j.reason; }
  if (j.state === "cancelled" && state.source) { state.source.close(); state.source = null; }
  refreshQueue();
}

function showProgress(p) {
  const pct = Math.max(0, Math.min(100, p.percent || 0));
  $("progress-bar").style.width = pct + "%";
  // A calibration or a loop counts DEM runs; a run counts steps and simulated time.
  let t = p.runs_total !== undefined
    ? p.stage + " \u00b7 DEM runs " + p.runs_done + " of " + p.runs_total + (p.message ? " \u00b7 " + p.message : "") + " \u00b7 " + fmt(pct, 3) + "%"
    : p.stage + " \u00b7 step " + p.step + " \u00b7 t = " + fmt(p.time_s, 4) + " s \u00b7 " + fmt(pct, 3) + "%";
  if (p.eta_s !== null && p.eta_s !== undefined && pct < 100) t += " \u00b7 ETA " + (p.eta_s < 10 ? p.eta_s.toFixed(1) : Math.round(p.eta_s)) + " s";
  $("progress-text").textContent = t;
  $("live-bonds").textContent = String(p.bonds_broken);
}

function addForces(f) {
  if (f.time_s === null || f.draft_n === null || f.vertical_n === null) return;
  state.points.push([f.time_s, f.draft_n, f.vertical_n]);
  setNum("live-draft", f.draft_n, 5);
  setNum("live-vertical", f.vertical_n, 5);
  $("live-bonds").textContent = String(f.bonds_broken);
  if (!state.drawPending) {
    state.drawPending = true;
    requestAnimationFrame(() => { state.drawPending = false; draw(); });
  }
}

function draw() {
  const pts = state.points;
  $("chart").dataset.points = String(pts.length);
  if (pts.length === 0) {
    $("draft-line").setAttribute("points", "");
    $("vertical-line").setAttribute("points", "");
    for (const k of ["y-max", "y-min", "x-max"]) $(k).textContent = "";
    return;
  }
  let t1 = 0, lo = 0, hi = 0;
  for (const [t, d, v] of pts) { t1 = Math.max(t1, t); lo = Math.min(lo, d, v); hi = Math.max(hi, d, v); }
  if (hi - lo < 1e-12) { hi += 1; lo -= 1; }
  if (t1 <= 0) t1 = 1;
  const X = (t) => 50 + 580 * t / t1;
  const Y = (y) => 210 - 200 * (y - lo) / (hi - lo);
  const step = Math.max(1, Math.floor(pts.length / 1500));
  let d = "", v = "";
  for (let k = 0; k < pts.length; k += step) {
    const [t, a, b] = pts[k];
    d += X(t).toFixed(1) + "," + Y(a).toFixed(1) + " ";
    v += X(t).toFixed(1) + "," + Y(b).toFixed(1) + " ";
  }
  $("draft-line").setAttribute("points", d);
  $("vertical-line").setAttribute("points", v);
  const z = Y(0);
  $("zero-line").setAttribute("y1", z); $("zero-line").setAttribute("y2", z);
  $("y-max").textContent = fmt(hi, 3);
  $("y-min").textContent = fmt(lo, 3);
  $("x-max").textContent = fmt(t1, 3);
}

async function finished(ev) {
  $("progress-bar").style.width = "100%";
  $("cancel").hidden = true;
  const s = $("job-state"); s.textContent = "done"; s.className = "state done";
  await showResult(ev.id);
  refreshQueue();
}

async function failed(ev) {
  const s = $("job-state"); s.textContent = "failed"; s.className = "state failed";
  $("cancel").hidden = true;
  $("job-reason").hidden = false;
  $("job-reason").textContent = ev.reason || "failed";
  refreshQueue();
  if (ev.summary) await showResult(ev.id);
}

function passStats(prefix, ps) {
  setNum(prefix + "-mean", ps ? ps.mean : null);
  setNum(prefix + "-std", ps ? ps.std : null, 3);
  const p = $(prefix + "-passes");
  const over = {
    after_entry: ", mean over the travel after entry",
    whole_run: ", mean over the whole run",
  };
  if (p) p.textContent = ps ? "(" + ps.passes + " passes" + (over[ps.over] || "") + ")" : "";
}

async function showResult(id) {
  let r;
  try { r = await api("/api/jobs/" + id + "/result"); } catch (e) {
    $("job-reason").hidden = false; $("job-reason").textContent = "no result: " + e.message; return;
  }
  if (id !== state.selected) return;
  showPoints(r);
  showStudy(r);
  const s = r.summary || {};
  passStats("draft", s.draft_n);
  passStats("vertical", s.vertical_n);
  passStats("lateral", s.lateral_n);
  $("sum-balls").textContent = s.balls;
  $("sum-steps").textContent = s.steps;
  $("sum-dt").textContent = fmt(s.dt_s, 4);
  $("sum-wall").textContent = fmt(s.wall_time_s, 3);
  $("sum-bonds").textContent = s.bonds_broken === undefined ? "\u2013" : s.bonds_broken + " of " + s.bonds_installed;
  const w = $("warnings");
  w.textContent = "";
  for (const text of ((r.sanity || {}).warnings || [])) {
    const p = document.createElement("p"); p.className = "error"; p.textContent = "warning: " + text; w.appendChild(p);
  }
  const files = await api("/api/jobs/" + id + "/files");
  const plots = $("plots"); plots.textContent = "";
  const dl = $("downloads"); dl.textContent = "";
  for (const f of files.files) {
    if (f.name.endsWith(".svg")) {
      const img = document.createElement("img");
      img.alt = f.name; img.src = f.url;
      plots.appendChild(img);
    }
    const li = document.createElement("li");
    const a = document.createElement("a");
    a.href = f.url; a.textContent = f.name; a.setAttribute("download", f.name.split("/").pop());
    li.appendChild(a);
    li.appendChild(document.createTextNode(" (" + fmt(f.bytes / 1024, 3) + " kB)"));
    dl.appendChild(li);
  }
  $("result").hidden = false;
  $("result").dataset.ready = "1";
}

// A sweep's points: parameters and the forces of each.
function showPoints(r) {
  const box = $("points");
  box.textContent = "";
  if (r.kind !== "sweep" || !Array.isArray(r.points)) { box.hidden = true; return; }
  box.hidden = false;
  const t = document.createElement("table");
  const head = document.createElement("tr");
  for (const h of ["point", "parameters", "status", "draft [N]", "vertical [N]"]) {
    const th = document.createElement("th"); th.textContent = h; head.appendChild(th);
  }
  t.appendChild(head);
  r.points.forEach((p, k) => {
    const tr = document.createElement("tr");
    const s = p.summary || {};
    const cells = [String(k), JSON.stringify(p.params), p.status,
      s.draft_n ? fmt(s.draft_n.mean) : "\u2013", s.vertical_n ? fmt(s.vertical_n.mean) : "\u2013"];
    for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
    t.appendChild(tr);
  });
  box.appendChild(t);
}

// A loop's verdict and errors, or a calibration's best point, in the same box as a sweep's
// points.
function studyErrorText(e) {
  if (!e || (e.mape_pct == null && e.rmse == null)) return "\u2013 (no points)";
  return fmt(e.mape_pct, 3) + "% mean abs. error, RMSE " + fmt(e.rmse, 4) + " " + (e.unit || "");
}

function showStudy(r) {
  let rows = null;
  if (r.verdict !== undefined) {
    const e = r.effect;
    const eb = r.error_before || {}, ea = r.error_after || {};
    rows = [
      ["verdict", r.verdict],
      ["why", r.reason || ""],
      ["effect", e ? e.name + " = " + fmt(e.magnitude, 4) + " \u00b1 " + fmt(e.std, 3) + " " + (e.unit || "") +
        " (confidence " + fmt(e.confidence, 2) + ")" : "none"],
      ["error before, fitted", studyErrorText(eb.fitted)],
      ["error after, fitted", studyErrorText(ea.fitted)],
      ["error before, held out", studyErrorText(eb.held_out)],
      ["error after, held out", studyErrorText(ea.held_out)],
      ["runs", String(r.runs)],
    ];
    for (const n of r.notes || []) rows.push(["note", n]);
  } else if (r.grid !== undefined && r.best !== undefined) {
    const b = r.best || {};
    rows = [
      ["best kn [N/m]", fmt(b.kn_n_m, 4)],
      ["best kn_bar [Pa/m]", fmt(b.kn_bar_pa_m, 4)],
      ["cone index [kPa]", fmt(b.mean_kpa, 4)],
      ["relative error", fmt(100 * b.rel_err, 3) + "%"],
      ["what the data identify", r.identifiability || ""],
    ];
  }
  if (!rows) return;
  const box = $("points");
  box.textContent = "";
  box.hidden = false;
  const t = document.createElement("table");
  for (const [k, v] of rows) {
    const tr = document.createElement("tr");
    const th = document.createElement("th"); th.textContent = k; tr.appendChild(th);
    const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
    t.appendChild(tr);
  }
  box.appendChild(t);
}

async function cancel() {
  if (!state.selected) return;
  try {
    const j = await api("/api/jobs/" + state.selected, { method: "DELETE" });
    showJob(j);
  } catch (e) {
    $("job-reason").hidden = false; $("job-reason").textContent = errorText(e);
  }
}

// ---- start ------------------------------------------------------------------------------

document.addEventListener("DOMContentLoaded", () => {
  const saved = window.localStorage ? localStorage.getItem("soilbin-token") : null;
  if (saved) $("token").value = saved;
  $("token").addEventListener("change", () => { if (window.localStorage) localStorage.setItem("soilbin-token", token()); refreshQueue(); });
  $("example").addEventListener("change", pickExample);
  $("submit").addEventListener("click", submit);
  $("refresh").addEventListener("click", refreshQueue);
  $("cancel").addEventListener("click", cancel);
  loadExamples();
  refreshQueue();
  refreshHealth();
  setInterval(refreshQueue, 3000);
  setInterval(refreshHealth, 5000);
});
