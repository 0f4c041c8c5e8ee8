//! One scenario, start to finish: build, run, write `result.json`, `timeseries.csv`, plots
//! and VTK frames into an output folder. `soilbin run` and the service's workers both call
//! [`execute_scenario`], so a job and a command-line run of the same scenario give the same
//! files.

use crate::engine::World;
use crate::output::{Provenance, vtk::VtkSeries, write_outputs};
use crate::runner::{self, Control, Observer, Progress, Status};
use crate::scenario::{self, Scenario};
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
}

impl Observer for WithVtk<'_> {
    fn progress(&mut self, p: &Progress) -> Control {
        self.inner.progress(p)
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
    let threads = pool.current_num_threads();
    let built = scenario::build_world(sc, base).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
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
    };
    let doc = write_outputs(out, &res, &prov)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))?;
    Ok(Executed {
        status: res.status,
        doc,
        notes,
    })
}
