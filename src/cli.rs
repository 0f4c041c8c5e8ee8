//! The command-line faces: `run` and `bench`.

use crate::runner::{Control, Observer, Progress, Stage, Status};
use crate::scenario::{self, Scenario};
use std::io::{IsTerminal, Write};
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

/// A worker pool of `threads` threads (0 or None: all cores). Runs are driven from inside
/// it (`pool.install`), so that each parallel stage needs no hand-over between threads.
pub fn thread_pool(threads: Option<usize>) -> Result<rayon::ThreadPool, String> {
    let n = threads.filter(|&n| n > 0).unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| format!("cannot start {n} worker threads: {e}"))
}

/// Read and parse a scenario file.
pub fn load_scenario(path: &Path) -> Result<Scenario, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    crate::scenario::error::parse_json(&text).map_err(|e| format!("{}: {e}", path.display()))
}

struct Bar {
    tty: bool,
    last: f64,
    quiet: bool,
}

impl Observer for Bar {
    fn progress(&mut self, p: &Progress) -> Control {
        if self.quiet {
            return Control::Continue;
        }
        let pct = 100.0 * p.fraction;
        if self.tty || pct - self.last >= 10.0 || p.fraction >= 1.0 {
            self.last = pct;
            let eta = if p.fraction > 0.0 {
                p.elapsed_s * (1.0 - p.fraction) / p.fraction
            } else {
                0.0
            };
            let stage = match p.stage {
                Stage::Settle => "settle",
                Stage::Run => "run",
            };
            let filled = (pct / 5.0) as usize;
            let line = format!(
                "[{}{}] {pct:5.1}% {stage} t={:.4}s draft={:.2}N vertical={:.2}N broken={} eta={:.0}s",
                "#".repeat(filled.min(20)),
                " ".repeat(20 - filled.min(20)),
                p.time_s,
                p.draft_n,
                p.vertical_n,
                p.bonds_broken,
                eta
            );
            let mut e = std::io::stderr();
            if self.tty {
                let _ = write!(e, "\r{line}");
            } else {
                let _ = writeln!(e, "{line}");
            }
        }
        Control::Continue
    }
}

/// `soilbin run`.
pub fn run_command(
    path: &Path,
    out: &Path,
    threads: Option<usize>,
    quiet: bool,
    cache_dir: Option<std::path::PathBuf>,
) -> Result<ExitCode, String> {
    let pool = thread_pool(threads)?;
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let raw: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut bar = Bar {
        tty: std::io::stderr().is_terminal(),
        last: -100.0,
        quiet,
    };
    if crate::study::sweep::is_sweep(&raw) {
        let spec: crate::study::sweep::SweepSpec = crate::scenario::error::parse_value(raw)
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let ex = crate::study::sweep::execute_sweep(
            &spec,
            base,
            out,
            &pool,
            &mut bar,
            &crate::study::ExecOptions { cache_dir },
        )?;
        if bar.tty && !quiet {
            eprintln!();
        }
        for (k, p) in ex.doc["points"]
            .as_array()
            .into_iter()
            .flatten()
            .enumerate()
        {
            let f = |key: &str| {
                let m = &p["summary"][key];
                format!(
                    "{key}={:.4}{}",
                    m["mean"].as_f64().unwrap_or(f64::NAN),
                    p["replicates"][key]["between_seed_std"]
                        .as_f64()
                        .map(|s| format!("+-{s:.4}"))
                        .unwrap_or_default()
                )
            };
            println!(
                "point {k} {} {} {} {}",
                p["params"],
                p["status"].as_str().unwrap_or(""),
                f("draft_n"),
                f("vertical_n")
            );
        }
        println!("wrote {}", out.join("result.json").display());
        return Ok(match ex.status {
            Status::Done => ExitCode::SUCCESS,
            Status::Unstable(r) => {
                eprintln!("error: {r}");
                ExitCode::from(3)
            }
            Status::Cancelled => ExitCode::from(4),
        });
    }
    if crate::study::soil_tests::spec::is_soil_test(&raw) {
        let file: crate::study::soil_tests::spec::SoilTestFile =
            crate::scenario::error::parse_value(raw)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        if !quiet {
            eprintln!("soil test: preparing and running the sample (minutes for large ones)");
        }
        let doc = match pool.install(|| crate::study::soil_tests::spec::run_soil_test(&file, out)) {
            Ok(doc) => doc,
            Err(crate::study::soil_tests::spec::SoilTestRunError::Invalid(m)) => {
                return Err(format!("{}: {m}", path.display()));
            }
            Err(crate::study::soil_tests::spec::SoilTestRunError::Failed(m)) => {
                eprintln!("error: the soil test did not finish: {m}");
                println!("wrote {}", out.join("result.json").display());
                return Ok(ExitCode::from(3));
            }
        };
        let s = &doc["summary"];
        match doc["kind"].as_str() {
            Some("direct_shear") => println!(
                "cohesion_pa={:.1} phi_deg={:.2} r_squared={:.4}",
                s["cohesion_pa"].as_f64().unwrap_or(f64::NAN),
                s["phi_deg"].as_f64().unwrap_or(f64::NAN),
                s["peak_fit"]["r_squared"].as_f64().unwrap_or(f64::NAN)
            ),
            _ => println!(
                "angle_deg={:.2} r_squared={:.4}",
                s["angle_deg"].as_f64().unwrap_or(f64::NAN),
                s["fit_r_squared"].as_f64().unwrap_or(f64::NAN)
            ),
        }
        println!("wrote {}", out.join("result.json").display());
        return Ok(ExitCode::SUCCESS);
    }
    drop(raw);
    let sc: Scenario = crate::scenario::error::parse_json(&text)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let ex = crate::study::execute_scenario(
        &sc,
        base,
        out,
        &pool,
        &mut bar,
        &crate::study::ExecOptions { cache_dir },
    )?;
    if bar.tty && !quiet {
        eprintln!();
    }
    for n in &ex.notes {
        eprintln!("warning: {n}");
    }
    let doc = ex.doc;
    if let Some(ws) = doc["sanity"]["warnings"].as_array() {
        for w in ws {
            eprintln!("warning: {}", w.as_str().unwrap_or(""));
        }
    }
    match &ex.status {
        Status::Done => {
            if let Some(d) = doc["summary"].get("draft_n") {
                println!(
                    "draft_n mean={} std={} passes={}",
                    d["mean"], d["std"], d["passes"]
                );
                let vv = &doc["summary"]["vertical_n"];
                println!(
                    "vertical_n mean={} std={} passes={}",
                    vv["mean"], vv["std"], vv["passes"]
                );
            }
            println!("wrote {}", out.join("result.json").display());
            Ok(ExitCode::SUCCESS)
        }
        Status::Unstable(r) => {
            eprintln!("error: {r}");
            Ok(ExitCode::from(3))
        }
        Status::Cancelled => Ok(ExitCode::from(4)),
    }
}

/// The benchmark scenario of `benches/data/README.md`, through the ordinary scenario path.
pub fn bench_scenario(data: &Path, steps: u64, bonded: bool) -> Scenario {
    let path = data.to_string_lossy().into_owned();
    let mut s: Scenario = serde_json::from_value(serde_json::json!({
        "name": "canonical speed benchmark",
        "soil": {
            "packing": {"kind": "lammps_data", "path": path},
            "kn_n_m": 2e4, "ks_n_m": 2e4, "mu": 0.5
        },
        "contact": {"dashpot": {"kind": "absolute", "cn_n_s_m": 3.463, "cs_n_s_m": 0.0}, "mode": "no_tension"},
        "container": {"lo_m": [0.0, 0.0, 0.0], "hi_m": [0.4, 0.4, 0.6],
                      "material": {"kn_n_m": 2e4, "ks_n_m": 2e4, "mu": 0.5}},
        "run": {"steps": steps, "time_step": {"kind": "fixed", "dt_s": 1e-4}, "skin_m": 0.002,
                "record_every": steps}
    }))
    .expect("the bench scenario is valid JSON for the format");
    if bonded {
        s.bonds = Some(scenario::BondSpec::Parallel {
            kn_pa_m: scenario::Field::Value(1e8),
            ks_pa_m: scenario::Field::Value(1e8),
            tensile_pa: scenario::Field::Value(1e12),
            shear_pa: scenario::Field::Value(1e12),
            radius_mult: 0.5,
            gap_tol_m: Some(0.0),
            stiffness_basis: scenario::StiffnessBasis::PerArea,
        });
    }
    s
}

/// `soilbin bench`.
pub fn bench_command(
    data: &Path,
    steps: u64,
    threads: usize,
    bonded: bool,
) -> Result<ExitCode, String> {
    let pool = thread_pool(Some(threads))?;
    let threads = pool.current_num_threads();
    let sc = bench_scenario(data, steps, bonded);
    let built = scenario::build_world(&sc, Path::new(".")).map_err(|e| e.to_string())?;
    let mut world = built.world;
    if let Some(b) = &built.bonds {
        scenario::build::install_bonds(&mut world, b);
    }
    let contacts = count_contacts(&world);
    println!(
        "law: linear spring, series kn = ks = 2e4 N/m per side (1e4 N/m per contact), absolute normal \
         dashpot 3.463 N s/m, total normal force clipped at 0, Coulomb mu 0.5 on the clipped force, \
         tangential history spring, no tangential dashpot, no local damping, no rolling resistance; \
         5 planes; g = 9.81 m/s^2; dt = 1e-4 s; skin 2 mm{}",
        if bonded {
            "; parallel bonds on every touching pair (lambda 0.5, kn_bar = ks_bar = 1e8 Pa/m, unbreakable)"
        } else {
            ""
        }
    );
    println!(
        "balls={} threads={threads} steps={steps}",
        world.balls.len()
    );
    println!(
        "step0_ball_ball_contacts={contacts} pairs_listed={} bonds={} tool_candidates={}",
        world.pairs.len(),
        world.bonds.len(),
        world.tool_list.cands.len()
    );
    // The first build and force evaluation stay outside the timer.
    pool.install(|| world.prime());
    let t0 = Instant::now();
    pool.install(|| world.run(steps))
        .map_err(|e| e.to_string())?;
    let secs = t0.elapsed().as_secs_f64();
    let ke = world.balls.kinetic_energy();
    println!("kinetic_energy_j={ke:.6e} (after {steps} steps)");
    // The full state, bit for bit: the same on any thread count.
    println!("state_hash={:016x}", world.state_hash());
    println!(
        "neighbour_builds={} tool_candidate_builds={} loop_time_s={secs:.4}",
        world.rebuilds, world.tool_rebuilds
    );
    println!(
        "particle_steps_per_s={:.0}",
        world.balls.len() as f64 * steps as f64 / secs
    );
    Ok(ExitCode::SUCCESS)
}

/// Ball-ball pairs with positive overlap.
pub fn count_contacts(world: &crate::engine::World) -> usize {
    (0..world.pairs.len())
        .filter(|&k| world.pair_overlap(k) > 0.0)
        .count()
}

/// What `soilbin cache` does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CacheAction {
    /// Show the cached beds.
    List,
    /// Delete them all.
    Clear,
}

/// `soilbin cache list|clear`.
pub fn cache_command(action: CacheAction, dir: &Path) -> Result<ExitCode, String> {
    let cache = crate::study::bed_cache::BedCache::new(dir);
    match action {
        CacheAction::List => {
            let list = cache.list()?;
            println!("bed cache {}: {} beds", dir.display(), list.len());
            let mut total = 0;
            for e in &list {
                total += e.bytes;
                let age = e.modified.elapsed().map(|d| d.as_secs()).unwrap_or(0);
                println!(
                    "{}  balls={:<8} {:>9.1} KiB  used {}s ago  {}",
                    e.hash,
                    e.balls,
                    e.bytes as f64 / 1024.0,
                    age,
                    e.scenario
                );
            }
            println!("total {:.1} MiB", total as f64 / (1024.0 * 1024.0));
        }
        CacheAction::Clear => {
            let n = cache.clear()?;
            println!("removed {n} beds from {}", dir.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `soilbin reproduce`.
pub fn reproduce_command(
    o: crate::study::reproduction::ReproOptions,
    threads: Option<usize>,
) -> Result<ExitCode, String> {
    let pool = thread_pool(threads)?;
    let mut bar = Bar {
        tty: std::io::stderr().is_terminal(),
        last: -100.0,
        quiet: true,
    };
    let doc = crate::study::reproduction::reproduce(&o, &pool, &mut bar)?;
    println!("wrote {}", doc.display());
    Ok(ExitCode::SUCCESS)
}
