//! One scenario, start to finish: build, run, write `result.json`, `timeseries.csv`, plots
//! and VTK frames into an output folder. `soilbin run` and the service's workers both call
//! [`execute_scenario`], so a job and a command-line run of the same scenario give the same
//! files.

use crate::engine::World;
use crate::output::{Provenance, vtk::VtkSeries, write_outputs};
use crate::runner::bed::{BedOutcome, generate_bed};
use crate::runner::{self, Control, Observer, Progress, Status};
use crate::scenario::bed::{BedSnapshot, bed_definition, bed_hash};
use crate::scenario::{self, Scenario};
use crate::study::bed_cache::BedCache;
use serde_json::Value;
use std::path::Path;

/// How a scenario is executed, beyond the scenario itself.
#[derive(Clone, Debug, Default)]
pub struct ExecOptions {
    /// Folder of the soil-bed cache (None: no cache; beds are always built afresh).
    pub cache_dir: Option<std::path::PathBuf>,
}

/// What a finished (or stopped) scenario left behind.
#[derive(Clone, Debug)]
pub struct Executed {
    /// How the run ended.
    pub status: Status,
    /// The `result.json` document (also written to the output folder).
    pub doc: Value,
    /// Non-fatal problems met on the way (a VTK series that stopped, ...).
    pub notes: Vec<String>,
}

struct WithVtk<'a> {
    inner: &'a mut (dyn Observer + Send),
    vtk: Option<VtkSeries>,
    error: Option<String>,
    /// Share of the job already done before the run (a freshly built bed).
    done_before: f64,
}

impl Observer for WithVtk<'_> {
    fn progress(&mut self, p: &Progress) -> Control {
        let mut q = *p;
        q.fraction = self.done_before + (1.0 - self.done_before) * p.fraction;
        self.inner.progress(&q)
    }

    fn frame(&mut self, world: &World) {
        if let Some(v) = &mut self.vtk
            && let Err(e) = v.frame(world, world.time)
        {
            self.error = Some(e.to_string());
            self.vtk = None;
        }
        self.inner.frame(world);
    }

    fn cancelled(&self) -> bool {
        self.inner.cancelled()
    }
}

/// Build and run `sc` inside `pool`, writing every output into `out`.
///
/// `base` resolves relative paths in the scenario (packing files, STL meshes). An invalid
/// scenario is an `Err` naming the field; an unstable or cancelled run is an `Ok` whose
/// `status` says so (its partial results are still written).
pub fn execute_scenario(
    sc: &Scenario,
    base: &Path,
    out: &Path,
    pool: &rayon::ThreadPool,
    obs: &mut (dyn Observer + Send),
    opts: &ExecOptions,
) -> Result<Executed, String> {
    let _ = &opts.cache_dir;
    // Everything is checked before anything runs: the bed stage relies on it (a generated
    // bed needs its bin) as much as the run does.
    scenario::validate::validate(sc).map_err(|e| e.to_string())?;
    let threads = pool.current_num_threads();
    let started = std::time::Instant::now();
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut bed_from_cache = None;
    let bed = match prepare_bed(sc, pool, obs, opts)? {
        BedStage::None => None,
        BedStage::Ready(b, cached) => {
            bed_from_cache = Some(cached);
            Some(*b)
        }
        BedStage::Stopped(status) => {
            return stopped(out, status, sc, threads, started.elapsed().as_secs_f64());
        }
    };
    let built =
        scenario::build::build_world_on_bed(sc, base, bed.as_ref()).map_err(|e| e.to_string())?;
    // A generated bed is named by its cache key; any other (a lattice, a data file) by a hash
    // of its starting balls.
    let bed_hash = match &bed {
        Some(b) => b.hash.clone(),
        None => format!("{:016x}", built.world.ball_set_hash()),
    };
    let vtk = match sc.run.vtk_every {
        Some(_) => {
            let size = sc
                .container
                .map(|c| (c.hi_m[0] - c.lo_m[0]).max(c.hi_m[1] - c.lo_m[1]))
                .unwrap_or(1.0);
            Some(
                VtkSeries::new(&out.join("vtk"), size)
                    .map_err(|e| format!("cannot write {}: {e}", out.display()))?,
            )
        }
        None => None,
    };
    let mut watch = WithVtk {
        inner: obs,
        vtk,
        error: None,
        done_before: if bed_from_cache == Some(false) {
            BED_PROGRESS_SHARE
        } else {
            0.0
        },
    };
    let res = pool.install(|| runner::run(built, &mut watch));
    let mut notes = Vec::new();
    if let Some(e) = &watch.error {
        notes.push(format!("VTK frames stopped: {e}"));
    }
    if let Some(v) = &watch.vtk {
        v.finish(!res.world.bonds.is_empty(), !res.world.tools.is_empty())
            .map_err(|e| format!("cannot write the VTK series: {e}"))?;
    }
    let prov = Provenance {
        threads,
        scenario: sc.clone(),
        bed_hash: Some(bed_hash),
        bed_from_cache,
    };
    let doc = write_outputs(out, &res, &prov)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    Ok(Executed {
        status: res.status,
        doc,
        notes,
    })
}

enum BedStage {
    None,
    Ready(Box<BedSnapshot>, bool),
    Stopped(Status),
}

/// Share of a job's progress the bed stage stands for.
const BED_PROGRESS_SHARE: f64 = 0.3;

fn prepare_bed(
    sc: &Scenario,
    pool: &rayon::ThreadPool,
    obs: &mut (dyn Observer + Send),
    opts: &ExecOptions,
) -> Result<BedStage, String> {
    let (Some(hash), Some(def)) = (bed_hash(sc), bed_definition(sc)) else {
        return Ok(BedStage::None);
    };
    let mut stop = None;
    let mut build = || -> Result<Option<BedSnapshot>, String> {
        match pool
            .install(|| generate_bed(sc, obs, BED_PROGRESS_SHARE))
            .map_err(|e| e.to_string())?
        {
            BedOutcome::Ready(b) => Ok(Some(*b)),
            BedOutcome::Stopped(s) => {
                stop = Some(s);
                Ok(None)
            }
        }
    };
    let got = match &opts.cache_dir {
        Some(dir) => BedCache::new(dir).get_or_build(&hash, &def, &sc.name, &mut build)??,
        None => build()?.map(|b| (b, false)),
    };
    Ok(match (got, stop) {
        (Some((b, cached)), _) => BedStage::Ready(Box::new(b), cached),
        (None, Some(s)) => BedStage::Stopped(s),
        (None, None) => BedStage::Stopped(Status::Cancelled),
    })
}

/// The result of a job stopped before its run began (in the bed stage): the result's keys
/// all there, with no balls, no steps and no time step or final state to give.
fn stopped(
    out: &Path,
    status: Status,
    sc: &Scenario,
    threads: usize,
    wall_s: f64,
) -> Result<Executed, String> {
    let (st, reason) = match &status {
        Status::Done => ("done", String::new()),
        Status::Unstable(r) => ("unstable", r.clone()),
        Status::Cancelled => ("cancelled", "cancelled by the user".to_string()),
    };
    let doc = serde_json::json!({
        "schema_version": crate::output::RESULT_SCHEMA_VERSION,
        "status": st,
        "reason": reason,
        "summary": {
            "stopped_in": "bed",
            "balls": 0,
            "steps": 0,
            "dt_s": null,
            "wall_time_s": wall_s,
            "tools": {},
        },
        "sanity": {
            "dt_s": null,
            "dt_term": null,
            "balls": 0,
            "warnings": [format!("stopped while its bed was built: {reason}")],
        },
        "provenance": {
            "version": env!("CARGO_PKG_VERSION"),
            "commit": option_env!("SOILBIN_COMMIT").unwrap_or("unknown"),
            "physics_version": crate::engine::PHYSICS_VERSION,
            "seed": sc.seed,
            "threads": threads,
            "state_hash": null,
            "scenario": sc,
        },
    });
    crate::output::write_result(out, &doc)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    Ok(Executed {
        status,
        doc,
        notes: Vec::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bug: a run stopped while its bed was built (cancelled, or its bed unstable) wrote a
    /// result.json of three keys, without the summary, sanity and provenance that the result
    /// contract and schema require.
    #[test]
    fn a_run_stopped_in_its_bed_stage_writes_a_whole_result() {
        let sc: Scenario = serde_json::from_value(serde_json::json!({
            "name": "stopped", "seed": 5,
            "soil": {"packing": {"kind": "bed", "radius_m": {"min": 0.005, "max": 0.008},
                                 "depth_m": 0.05},
                     "kn_n_m": 1e4, "ks_n_m": 1e4, "mu": 0.5},
            "container": {"lo_m": [0, 0, 0], "hi_m": [0.1, 0.1, 0.2],
                          "material": {"kn_n_m": 1e6, "ks_n_m": 1e6, "mu": 0.5}},
            "run": {"duration_s": 0.01}
        }))
        .unwrap();
        let dir = std::env::temp_dir().join(format!("soilbin-stopped-{}", std::process::id()));
        let status = Status::Unstable("a ball velocity became NaN or infinite".into());
        let ex = stopped(&dir, status, &sc, 2, 0.5).unwrap();
        let text = std::fs::read_to_string(dir.join("result.json")).unwrap();
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(doc, ex.doc);
        let schema: serde_json::Value = serde_json::from_str(include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/api/result.schema.json"
        )))
        .unwrap();
        let v = jsonschema::validator_for(&schema).unwrap();
        let errors: Vec<String> = v.iter_errors(&doc).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "{errors:?}");
        assert_eq!(doc["status"], "unstable");
        assert_eq!(doc["summary"]["stopped_in"], "bed");
        assert_eq!(doc["provenance"]["seed"], 5);
        assert!(
            doc["sanity"]["warnings"][0]
                .as_str()
                .unwrap()
                .contains("NaN")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
