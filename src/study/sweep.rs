//! Sweeps: one base scenario run over lists of values of any of its parameters (depth,
//! speed, offset angle, a stiffness, ...), each point optionally on several packing seeds,
//! as one job with one combined result.
//!
//! A parameter is named by its path in the scenario JSON, dots between keys and indices:
//! `tools.0.depth_m`, `soil.kn_n_m`, `contact.dashpot.beta_n` (`tools[0].depth_m` works
//! too). Every point is a complete scenario, validated like any other.

use super::execute::{ExecOptions, Executed, execute_scenario};
use crate::runner::{Control, Observer, Progress, Status};
use crate::scenario::Scenario;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use std::path::Path;

/// How the lists of a sweep combine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Combine {
    /// Every combination (the Cartesian product), the first parameter varying slowest.
    #[default]
    Grid,
    /// The lists side by side (all the same length): point k takes the k-th of each.
    Zip,
}

fn one() -> u32 {
    1
}

/// A sweep file (`"kind": "sweep"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Always `sweep`.
    #[schemars(extend("const" = "sweep"))]
    pub kind: String,
    /// Free text name.
    #[serde(default)]
    pub name: String,
    /// The base scenario, inline (a Scenario, though `vary` may supply some of its leaves) ...
    #[serde(default)]
    #[schemars(with = "Option<Map<String, Value>>")]
    pub base: Option<Value>,
    /// ... or a path to it, relative to the sweep file.
    #[serde(default)]
    pub base_path: Option<String>,
    /// Parameter path -> list of values, in the order given.
    pub vary: Map<String, Value>,
    /// How the lists combine.
    #[serde(default)]
    pub combine: Combine,
    /// Packing seeds per point: the base seed, base seed + 1, ... (default 1).
    #[serde(default = "one")]
    pub replicates: u32,
}

/// One run of a sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepRun {
    /// Point index.
    pub point: usize,
    /// Replicate index (0-based).
    pub replicate: u32,
    /// The parameter values of the point.
    pub params: Map<String, Value>,
    /// The complete scenario.
    pub scenario: Scenario,
}

/// Is this JSON document a sweep file?
pub fn is_sweep(doc: &Value) -> bool {
    doc.get("kind").and_then(Value::as_str) == Some("sweep")
}

/// The keys and indices of a dotted path (`tools[0].preset.depth_m` or `tools.0.preset.depth_m`);
/// None when a key is empty (`run..duration_s`, a trailing dot) or a bracket is unmatched.
fn path_parts(path: &str) -> Option<Vec<String>> {
    let mut dotted = String::with_capacity(path.len());
    let mut open = false;
    for ch in path.chars() {
        match ch {
            '[' if !open => {
                open = true;
                dotted.push('.');
            }
            ']' if open => open = false,
            '[' | ']' => return None,
            c => dotted.push(c),
        }
    }
    if open || path.is_empty() {
        return None;
    }
    let parts: Vec<String> = dotted.split('.').map(str::to_string).collect();
    (!parts.iter().any(String::is_empty)).then_some(parts)
}

/// Set `value` at `path` inside `doc`; the path must exist up to its last key (a missing
/// last key of an object is added: an optional field).
pub fn set_path(doc: &mut Value, path: &str, value: Value) -> Result<(), String> {
    let Some(parts) = path_parts(path) else {
        return Err(format!(
            "vary: `{path}` is not a parameter path (keys joined by dots, list indices as \
             `.0` or `[0]`, no key empty)"
        ));
    };
    let mut cur = doc;
    for (k, p) in parts.iter().enumerate() {
        let last = k + 1 == parts.len();
        cur = match cur {
            Value::Object(m) => {
                if last {
                    m.insert(p.clone(), value);
                    return Ok(());
                }
                m.get_mut(p).ok_or_else(|| {
                    format!(
                        "vary: `{path}`: the base scenario has no `{}`",
                        parts[..=k].join(".")
                    )
                })?
            }
            Value::Array(a) => {
                let i: usize = p
                    .parse()
                    .map_err(|_| format!("vary: `{path}`: `{p}` must be an index into a list"))?;
                let len = a.len();
                let slot = a.get_mut(i).ok_or_else(|| {
                    format!("vary: `{path}`: index {i} is past the end of a list of {len}")
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => {
                return Err(format!(
                    "vary: `{path}`: `{}` is not an object or a list",
                    parts[..k].join(".")
                ));
            }
        };
    }
    Ok(())
}

impl SweepSpec {
    /// The checks its types cannot make: exactly one of `base` and `base_path`, and an
    /// inline base that is an object.
    pub fn check_base(&self) -> Result<(), String> {
        match (&self.base, &self.base_path) {
            (Some(Value::Object(_)), None) | (None, Some(_)) => Ok(()),
            (Some(_), None) => Err("base: must be a scenario object".into()),
            _ => Err("give exactly one of `base` (inline) and `base_path`".into()),
        }
    }
}

/// Load a sweep's base scenario as JSON.
pub fn base_document(spec: &SweepSpec, dir: &Path) -> Result<Value, String> {
    spec.check_base()?;
    match (&spec.base, &spec.base_path) {
        (Some(b), None) => Ok(b.clone()),
        (None, Some(p)) => {
            let path = dir.join(p);
            let text = std::fs::read_to_string(&path)
                .map_err(|e| format!("base_path: cannot read {}: {e}", path.display()))?;
            let doc: Value = crate::scenario::error::parse_json(&text)
                .map_err(|e| format!("base_path: {}: {e}", path.display()))?;
            // A sweep file (its own, or another) in place of a scenario.
            if is_sweep(&doc) || doc.get("vary").is_some() || doc.get("base_path").is_some() {
                return Err(format!(
                    "base_path: {} is a sweep file (`kind` sweep, `vary` or `base_path`), not a \
                     scenario; give the scenario the sweep varies",
                    path.display()
                ));
            }
            Ok(doc)
        }
        _ => Err("give exactly one of `base` (inline) and `base_path`".into()),
    }
}

/// Largest number of runs one sweep may expand to.
pub const MAX_SWEEP_RUNS: usize = 10_000;

/// Every run of a sweep, points in order, replicates within a point.
pub fn expand(spec: &SweepSpec, base: &Value) -> Result<Vec<SweepRun>, String> {
    if spec.kind != "sweep" {
        return Err(format!("kind: must be `sweep`, got `{}`", spec.kind));
    }
    if spec.vary.is_empty() {
        return Err("vary: give at least one parameter with a list of values".into());
    }
    if !(1..=100).contains(&spec.replicates) {
        return Err(format!(
            "replicates: must be in [1, 100], got {}",
            spec.replicates
        ));
    }
    let mut lists = Vec::new();
    for (k, v) in &spec.vary {
        let a = v
            .as_array()
            .filter(|a| !a.is_empty())
            .ok_or_else(|| format!("vary.{k}: must be a non-empty list of values"))?;
        lists.push((k.clone(), a.clone()));
    }
    let combos: Vec<Vec<usize>> = match spec.combine {
        Combine::Zip => {
            let n = lists[0].1.len();
            if let Some((k, a)) = lists.iter().find(|(_, a)| a.len() != n) {
                return Err(format!(
                    "vary.{k}: has {} values; with combine = zip every list needs {n}",
                    a.len()
                ));
            }
            (0..n).map(|i| vec![i; lists.len()]).collect()
        }
        Combine::Grid => {
            // Saturating: many lists multiply past usize (a wrapped product would pass).
            let total = lists
                .iter()
                .fold(1usize, |n, (_, a)| n.saturating_mul(a.len()));
            if total.saturating_mul(spec.replicates as usize) > MAX_SWEEP_RUNS {
                let points = if total == usize::MAX {
                    "more than 2^64".to_string()
                } else {
                    total.to_string()
                };
                return Err(format!(
                    "vary: {points} points x {} replicates is more than {MAX_SWEEP_RUNS} runs",
                    spec.replicates
                ));
            }
            let mut out = vec![vec![]];
            for (_, a) in &lists {
                out = out
                    .into_iter()
                    .flat_map(|c| {
                        (0..a.len()).map(move |i| {
                            let mut c = c.clone();
                            c.push(i);
                            c
                        })
                    })
                    .collect();
            }
            out
        }
    };
    if combos.len().saturating_mul(spec.replicates as usize) > MAX_SWEEP_RUNS {
        return Err(format!("vary: more than {MAX_SWEEP_RUNS} runs"));
    }
    let mut runs = Vec::new();
    for (p, c) in combos.iter().enumerate() {
        let mut doc = base.clone();
        let mut params = Map::new();
        for (l, &i) in c.iter().enumerate() {
            let (k, a) = &lists[l];
            set_path(&mut doc, k, a[i].clone())?;
            params.insert(k.clone(), a[i].clone());
        }
        let point_seed = point_seed(&doc, spec.replicates)
            .map_err(|e| format!("point {p} ({}): {e}", Value::Object(params.clone())))?;
        for r in 0..spec.replicates {
            let mut d = doc.clone();
            set_path(&mut d, "seed", json!(point_seed + u64::from(r)))?;
            let sc: Scenario = serde_json::from_value(d)
                .map_err(|e| format!("point {p} ({}): {e}", Value::Object(params.clone())))?;
            crate::scenario::validate::validate(&sc)
                .map_err(|e| format!("point {p} ({}): {e}", Value::Object(params.clone())))?;
            runs.push(SweepRun {
                point: p,
                replicate: r,
                params: params.clone(),
                scenario: sc,
            });
        }
    }
    Ok(runs)
}

/// The packing seed of one sweep point: its scenario's `seed` (1 when left out, as in a
/// scenario), which a `vary` list may set; its replicates take seed .. seed + replicates - 1.
fn point_seed(doc: &Value, replicates: u32) -> Result<u64, String> {
    let seed = match doc.get("seed") {
        None => 1,
        Some(v) => v
            .as_u64()
            .ok_or_else(|| format!("seed: must be an integer in [0, {}], got {v}", u64::MAX))?,
    };
    if seed.checked_add(u64::from(replicates - 1)).is_none() {
        return Err(format!(
            "seed: with {replicates} replicates (seeds seed .. seed + {}) must be at most {}, got {seed}",
            replicates - 1,
            u64::MAX - u64::from(replicates - 1)
        ));
    }
    Ok(seed)
}

/// The folder of one run inside the sweep's output folder.
pub fn run_dir(out: &Path, run: &SweepRun, replicates: u32) -> std::path::PathBuf {
    let p = out.join("points").join(format!("{:04}", run.point));
    if replicates > 1 {
        p.join(format!("seed_{}", run.scenario.seed))
    } else {
        p
    }
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

/// Combine the replicates of one point: the mean of each force over seeds, the mean
/// between-pass std, the total passes, and the between-seed std.
pub fn combine_replicates(docs: &[&Value]) -> (Value, Value) {
    let first = docs
        .first()
        .map(|d| d["summary"].clone())
        .unwrap_or(Value::Null);
    let mut summary = first.clone();
    let mut reps = Map::new();
    reps.insert("n".into(), json!(docs.len()));
    reps.insert(
        "seeds".into(),
        json!(
            docs.iter()
                .map(|d| d["provenance"]["seed"].clone())
                .collect::<Vec<_>>()
        ),
    );
    let keys = [
        "draft_n",
        "vertical_n",
        "lateral_n",
        "torque_nm",
        "draft_power_kw",
        "draft_per_m_n_m",
    ];
    for key in keys {
        let means: Vec<f64> = docs
            .iter()
            .filter_map(|d| d["summary"][key]["mean"].as_f64())
            .collect();
        if means.len() != docs.len() || means.is_empty() {
            continue;
        }
        let stds: Vec<f64> = docs
            .iter()
            .filter_map(|d| d["summary"][key]["std"].as_f64())
            .collect();
        let passes: u64 = docs
            .iter()
            .filter_map(|d| d["summary"][key]["passes"].as_u64())
            .sum();
        let (m, s) = mean_std(&means);
        let pass_std = if stds.is_empty() {
            Value::Null
        } else {
            json!(stds.iter().sum::<f64>() / stds.len() as f64)
        };
        summary[key] = json!({"mean": m, "std": pass_std, "passes": passes});
        // What the means are over, when every replicate says the same.
        let over = &docs[0]["summary"][key]["over"];
        if over.is_string() && docs.iter().all(|d| &d["summary"][key]["over"] == over) {
            summary[key]["over"] = over.clone();
        }
        reps.insert(key.into(), json!({"between_seed_std": s, "means": means}));
    }
    if let Some(ci) = first.get("cone_index").and_then(Value::as_array) {
        // Cone index per depth: mean and between-seed std over the replicates.
        let mut rows = Vec::new();
        for (k, row) in ci.iter().enumerate() {
            let v: Vec<f64> = docs
                .iter()
                .filter_map(|d| d["summary"]["cone_index"][k]["kpa"].as_f64())
                .collect();
            let (m, s) = mean_std(&v);
            rows.push(json!({"depth_m": row["depth_m"], "kpa": m, "between_seed_std_kpa": s}));
        }
        summary["cone_index"] = json!(rows);
    }
    (summary, Value::Object(reps))
}

/// The combined result of a sweep from its runs' result documents (in run order).
pub fn combine(spec: &SweepSpec, runs: &[SweepRun], docs: &[Value], wall_s: f64) -> Value {
    let mut points = Vec::new();
    let mut statuses = Vec::new();
    // Runs that did not finish, and each distinct warning with the number of runs giving it.
    let mut unfinished: Vec<String> = Vec::new();
    let mut warned: Vec<(String, usize)> = Vec::new();
    let npoints = runs.iter().map(|r| r.point + 1).max().unwrap_or(0);
    for p in 0..npoints {
        let idx: Vec<usize> = (0..runs.len()).filter(|&k| runs[k].point == p).collect();
        let pd: Vec<&Value> = idx.iter().filter_map(|&k| docs.get(k)).collect();
        let (summary, reps) = combine_replicates(&pd);
        // A run without a result document did not finish either.
        let run_status: Vec<&str> = idx
            .iter()
            .map(|&k| {
                docs.get(k)
                    .and_then(|d| d["status"].as_str())
                    .unwrap_or("missing")
            })
            .collect();
        let status = sweep_status(run_status.iter().copied());
        statuses.push(status);
        for (&k, &st) in idx.iter().zip(&run_status) {
            if st != "done" {
                let why = docs
                    .get(k)
                    .and_then(|d| d["reason"].as_str())
                    .unwrap_or("no result");
                unfinished.push(format!(
                    "point {p} ({}), seed {}: {st}: {why}",
                    Value::Object(runs[k].params.clone()),
                    runs[k].scenario.seed
                ));
            }
        }
        for d in &pd {
            for w in d["sanity"]["warnings"].as_array().into_iter().flatten() {
                if let Some(w) = w.as_str() {
                    match warned.iter_mut().find(|(x, _)| x == w) {
                        Some(seen) => seen.1 += 1,
                        None => warned.push((w.to_string(), 1)),
                    }
                }
            }
        }
        let mut pt = json!({
            "params": runs[idx[0]].params,
            "status": status,
            "summary": summary,
            "runs": idx.iter().map(|&k| json!({
                "seed": runs[k].scenario.seed,
                "status": docs.get(k).map(|d| d["status"].clone()).unwrap_or(Value::Null),
                "reason": docs.get(k).map(|d| d["reason"].clone()).unwrap_or(Value::Null),
            })).collect::<Vec<_>>(),
        });
        if spec.replicates > 1 {
            pt["replicates"] = reps;
        }
        points.push(pt);
    }
    let status = sweep_status(statuses.iter().copied());
    let reason = (!unfinished.is_empty()).then(|| {
        let shown = unfinished.len().min(3);
        format!(
            "{} of {} runs did not finish: {}{}",
            unfinished.len(),
            runs.len(),
            unfinished[..shown].join("; "),
            if unfinished.len() > shown {
                "; ..."
            } else {
                ""
            }
        )
    });
    let first = docs.first();
    json!({
        "schema_version": crate::output::RESULT_SCHEMA_VERSION,
        "kind": "sweep",
        "status": status,
        "reason": reason,
        "name": spec.name,
        "summary": {
            "points": npoints,
            "runs": runs.len(),
            "replicates": spec.replicates,
            "wall_time_s": wall_s,
        },
        "points": points,
        "sanity": {
            "runs": runs.len(),
            "warnings": warned
                .iter()
                .map(|(w, n)| format!("{w} (in {n} of {} runs)", runs.len()))
                .collect::<Vec<_>>(),
        },
        "provenance": {
            "version": env!("CARGO_PKG_VERSION"),
            "commit": option_env!("SOILBIN_COMMIT").unwrap_or("unknown"),
            "physics_version": crate::engine::PHYSICS_VERSION,
            "seed": runs.first().map(|r| r.scenario.seed),
            "threads": first.map(|d| d["provenance"]["threads"].clone()),
            "scenario": spec,
            "sweep": spec,
            // One hash over the runs' own, in run order: equal hashes, bitwise-equal sweeps.
            "state_hash": format!("{:016x}", crate::scenario::bed::fnv1a64(
                docs.iter()
                    .map(|d| d["provenance"]["state_hash"].as_str().unwrap_or("none"))
                    .collect::<Vec<_>>()
                    .join(",")
                    .as_bytes(),
            )),
        },
    })
}

/// A sweep's (or a point's) status from its runs': `done` when all are, `cancelled` when any
/// was, else `unstable` (a run that stopped, with its reason in the sweep's `reason`).
fn sweep_status<'a>(runs: impl Iterator<Item = &'a str>) -> &'static str {
    let mut all_done = true;
    let mut cancelled = false;
    for s in runs {
        all_done &= s == "done";
        cancelled |= s == "cancelled";
    }
    if all_done {
        "done"
    } else if cancelled {
        "cancelled"
    } else {
        "unstable"
    }
}

/// Progress of run `k` of `n` scaled to the whole sweep; cancellation passes through.
pub struct SubRunProgress<'a> {
    /// The sweep's observer.
    pub inner: &'a mut (dyn Observer + Send),
    /// Index of this run.
    pub k: usize,
    /// Runs in the sweep.
    pub n: usize,
}

impl Observer for SubRunProgress<'_> {
    fn progress(&mut self, p: &Progress) -> Control {
        let mut q = *p;
        q.fraction = (self.k as f64 + p.fraction) / self.n as f64;
        self.inner.progress(&q)
    }
    fn cancelled(&self) -> bool {
        self.inner.cancelled()
    }
}

/// Run a whole sweep, one run after another, into `out` (each run in its own folder, the
/// combined `result.json` and plots at the top).
pub fn execute_sweep(
    spec: &SweepSpec,
    dir: &Path,
    out: &Path,
    pool: &rayon::ThreadPool,
    obs: &mut (dyn Observer + Send),
    opts: &ExecOptions,
) -> Result<Executed, String> {
    let start = std::time::Instant::now();
    let base = base_document(spec, dir)?;
    let runs = expand(spec, &base)?;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut docs = Vec::new();
    let mut status = Status::Done;
    for (k, r) in runs.iter().enumerate() {
        let mut share = SubRunProgress {
            inner: obs,
            k,
            n: runs.len(),
        };
        let ex = execute_scenario(
            &r.scenario,
            dir,
            &run_dir(out, r, spec.replicates),
            pool,
            &mut share,
            opts,
        )?;
        docs.push(ex.doc);
        match ex.status {
            Status::Done => {}
            Status::Cancelled => {
                status = Status::Cancelled;
                break;
            }
            Status::Unstable(reason) => {
                if status == Status::Done {
                    status = Status::Unstable(format!("point {}: {reason}", r.point));
                }
            }
        }
    }
    let doc = combine(
        spec,
        &runs[..docs.len()],
        &docs,
        start.elapsed().as_secs_f64(),
    );
    crate::output::write_result(out, &doc)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    crate::output::sweep_plots::write_sweep_plots(&out.join("plots"), &doc)
        .map_err(|e| format!("cannot write plots: {e}"))?;
    Ok(Executed {
        status,
        doc,
        notes: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::{SweepSpec, base_document, expand, set_path, sweep_status};
    use serde_json::json;

    /// Bug: a sweep with a run that stopped said `failed`, a status the result contract and
    /// schema do not have (`done`, `unstable`, `cancelled`).
    #[test]
    fn a_sweep_with_a_stopped_run_is_unstable_or_cancelled_never_failed() {
        assert_eq!(sweep_status(["done", "done"].into_iter()), "done");
        assert_eq!(sweep_status(["done", "unstable"].into_iter()), "unstable");
        // A run with no result document at all (`combine` calls it missing) did not finish.
        assert_eq!(sweep_status(["done", "missing"].into_iter()), "unstable");
        assert_eq!(
            sweep_status(["unstable", "cancelled", "done"].into_iter()),
            "cancelled"
        );
    }

    /// Bug: the grid's point count was a plain product, which wraps past usize: 64 lists of
    /// two values gave 0 points, passed the run cap, and the expansion then tried to build
    /// all 2^64 combinations (the process ran out of memory).
    #[test]
    fn a_grid_sweep_whose_lists_multiply_past_usize_is_refused() {
        let mut vary = serde_json::Map::new();
        for k in 0..64 {
            vary.insert(format!("p{k}"), json!([0, 1]));
        }
        let spec: SweepSpec =
            serde_json::from_value(json!({"kind": "sweep", "vary": vary})).unwrap();
        let e = expand(&spec, &json!({"seed": 1})).expect_err("2^64 points");
        assert!(e.contains("more than 2^64 points"), "{e}");
    }

    /// Bug: the replicates' seeds wrapped past u64 (seed u64::MAX, 2 replicates: seeds
    /// u64::MAX and 0) without a word.
    #[test]
    fn a_sweep_whose_replicate_seeds_pass_u64_is_refused() {
        let spec: SweepSpec = serde_json::from_value(
            json!({"kind": "sweep", "vary": {"run.duration_s": [0.1]}, "replicates": 2}),
        )
        .unwrap();
        let mut base = study_tine();
        base["seed"] = json!(u64::MAX);
        let e = expand(&spec, &base).expect_err("wrapped seed");
        assert!(e.contains("seed: with 2 replicates"), "{e}");
    }

    fn study_tine() -> serde_json::Value {
        serde_json::from_str(include_str!("../../examples/study-tine.json")).unwrap()
    }

    /// Bug: every run's seed was forced to the base's seed plus the replicate, so a sweep
    /// over `seed` ran the same packing at every point while its points reported seeds 3
    /// and 5. A point's seed is now its own (a `vary` list may set it).
    #[test]
    fn a_sweep_that_varies_the_seed_runs_each_seed() {
        let spec: SweepSpec = serde_json::from_value(
            json!({"kind": "sweep", "vary": {"seed": [3, 5]}, "replicates": 2}),
        )
        .unwrap();
        let runs = expand(&spec, &study_tine()).unwrap();
        let seeds: Vec<u64> = runs.iter().map(|r| r.scenario.seed).collect();
        assert_eq!(seeds, [3, 4, 5, 6]);
        assert_eq!(runs[2].params["seed"], json!(5));
    }

    /// Bug: a base scenario whose seed was not a whole number (-5, 2.5, "x") ran on seed 1
    /// without a word on the command line (the service refused it). It is refused, naming
    /// the field.
    #[test]
    fn a_sweep_base_with_a_seed_that_is_not_a_whole_number_is_refused() {
        let spec: SweepSpec =
            serde_json::from_value(json!({"kind": "sweep", "vary": {"soil.mu": [0.4]}})).unwrap();
        for bad in [json!(-5), json!(2.5), json!("x")] {
            let mut base = study_tine();
            base["seed"] = bad.clone();
            let e = expand(&spec, &base).expect_err("a bad seed");
            assert!(e.contains("seed: must be an integer in [0, "), "{bad}: {e}");
        }
    }

    /// Bug: a sweep whose `base_path` named the sweep file itself said "the base scenario
    /// has no `run`", which sent the user looking in the wrong file.
    #[test]
    fn a_sweep_whose_base_is_a_sweep_file_says_so() {
        let dir = std::env::temp_dir().join(format!("soilbin-sweep-self-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let sweep = json!({"kind": "sweep", "base_path": "sweep.json",
                           "vary": {"run.duration_s": [0.1, 0.2]}});
        std::fs::write(dir.join("sweep.json"), sweep.to_string()).unwrap();
        let spec: SweepSpec = serde_json::from_value(sweep).unwrap();
        let e = base_document(&spec, &dir).expect_err("a sweep as its own base");
        let _ = std::fs::remove_dir_all(&dir);
        assert!(e.contains("is a sweep file"), "{e}");
    }

    /// Bug: `run..duration_s` was read as `run.duration_s` (empty keys were dropped), so a
    /// mistyped path silently varied another parameter's neighbour.
    #[test]
    fn a_sweep_path_with_an_empty_key_is_refused() {
        let base = json!({"run": {"duration_s": 1.0}, "tools": [{"depth_m": 0.1}]});
        for bad in [
            "run..duration_s",
            "run.",
            ".run",
            "",
            "tools[0",
            "tools]0[",
            "[0]",
        ] {
            let mut d = base.clone();
            let e = set_path(&mut d, bad, json!(2.0)).expect_err(bad);
            assert!(e.contains("is not a parameter path"), "{bad}: {e}");
            assert_eq!(d, base, "{bad} changed the scenario");
        }
        let mut d = base.clone();
        set_path(&mut d, "tools[0].depth_m", json!(0.2)).unwrap();
        set_path(&mut d, "run.duration_s", json!(2.0)).unwrap();
        assert_eq!(
            d,
            json!({"run": {"duration_s": 2.0}, "tools": [{"depth_m": 0.2}]})
        );
    }
}
