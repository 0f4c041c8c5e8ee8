//! The `soilbin` command line.

use clap::{Parser, Subcommand};
use soilbin::cli;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "soilbin",
    version,
    about = "A virtual soil bin: bonded-particle DEM of soil-tool interaction"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one scenario and write result.json and timeseries.csv.
    Run {
        /// Scenario JSON file.
        scenario: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long, value_parser = parse_threads)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Bed cache folder (default: $SOILBIN_CACHE_DIR, $XDG_CACHE_HOME/soilbin or
        /// ~/.cache/soilbin).
        #[arg(long)]
        cache_dir: Option<PathBuf>,
        /// Build every generated bed afresh, without reading or writing the cache.
        #[arg(long)]
        no_cache: bool,
    },
    /// Print the JSON Schema of a scenario file (as api/scenario.schema.json holds it), or
    /// with `--sidecar` of a measured data set's sidecar (api/sidecar.schema.json).
    Schema {
        /// The measured-data sidecar's schema instead.
        #[arg(long)]
        sidecar: bool,
    },
    /// Rerun the reference study and write docs/reproduction.md with its plots.
    Reproduce {
        /// The Markdown to write (plots and runs go into a folder of the same name).
        #[arg(long, default_value = "docs/reproduction.md")]
        out: PathBuf,
        /// The examples folder with study-tine.json and study-cone.json.
        #[arg(long, default_value = "examples")]
        examples: PathBuf,
        /// Packing seeds per point (1 to 16).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=MAX_SEEDS as i64))]
        seeds: u32,
        /// `study` (the study's ball size) or `coarse` (1.5 times larger balls).
        #[arg(long, value_enum, default_value_t = soilbin::study::reproduction::Fidelity::Study)]
        fidelity: soilbin::study::reproduction::Fidelity,
        /// Tine depths [m], comma separated.
        #[arg(
            long,
            value_delimiter = ',',
            value_parser = tool_depth_m,
            default_value = "0.075,0.1,0.125,0.15,0.175,0.2"
        )]
        depths: Vec<f64>,
        /// Ball stiffnesses of the cone runs [N/m], comma separated.
        #[arg(
            long,
            value_delimiter = ',',
            value_parser = ball_stiffness_n_m,
            default_value = "5000,10000,15000,25000,50000"
        )]
        cone_kn: Vec<f64>,
        /// Worker threads (default: all cores).
        #[arg(long, value_parser = parse_threads)]
        threads: Option<usize>,
        /// Bed cache folder.
        #[arg(long)]
        cache_dir: Option<PathBuf>,
    },
    /// The bed cache: list or clear the settled beds kept for reuse.
    Cache {
        /// `list` or `clear`.
        #[arg(value_enum)]
        action: cli::CacheAction,
        /// Bed cache folder (default as for `run`).
        #[arg(long)]
        cache_dir: Option<PathBuf>,
    },
    /// The team service: a REST API for jobs, live progress and a page to submit them.
    Serve {
        /// Address to listen on (port 0: any free port).
        #[arg(long, default_value = "127.0.0.1:8080")]
        addr: String,
        /// Data directory: the job store and results (default: $XDG_DATA_HOME/soilbin or
        /// ~/.local/share/soilbin).
        #[arg(long)]
        data_dir: Option<PathBuf>,
        /// Jobs run at once (each gets the cores divided among the workers; 1 to 256).
        #[arg(long, default_value_t = 1,
              value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=256))]
        workers: usize,
        /// API tokens file, lines TOKEN=OWNER (or set SOILBIN_TOKENS="TOKEN=OWNER,...").
        #[arg(long)]
        tokens: Option<PathBuf>,
        /// Serve a non-loopback address without tokens.
        #[arg(long)]
        allow_anonymous: bool,
        /// Queued jobs one owner may have (429 past it).
        #[arg(long, default_value_t = 50)]
        max_queued_per_owner: usize,
        /// Balls in one run.
        #[arg(long, default_value_t = 200_000)]
        max_balls: usize,
        /// Steps in one run, settling included.
        #[arg(long, default_value_t = 5_000_000)]
        max_steps: u64,
        /// Megabytes of results one owner may keep.
        #[arg(long, default_value_t = 2048.0, value_parser = non_negative_finite)]
        max_disk_per_owner_mb: f64,
        /// Days finished jobs and their results are kept (0: for ever).
        #[arg(long, default_value_t = 30.0, value_parser = non_negative_finite)]
        retention_days: f64,
        /// Largest request body in kilobytes.
        #[arg(long, default_value_t = 4096)]
        max_body_kb: usize,
    },
    /// The measured-data loop: residual, the missing effect, the error before and after.
    Loop {
        /// Measured CSV (contracts.md columns).
        #[arg(long)]
        measured: PathBuf,
        /// Sidecar JSON (default: beside the CSV).
        #[arg(long)]
        sidecar: Option<PathBuf>,
        /// Base scenario JSON (first tool a preset).
        #[arg(long)]
        scenario: PathBuf,
        /// Output folder (report.json, report.md, plots/).
        #[arg(long)]
        out: PathBuf,
        /// First packing seed (seeds S, S+1, ..., `--seeds` of them).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// `default` (the base as given), `coarse` (balls x1.5) or `test`.
        #[arg(long, value_enum, default_value_t = soilbin::study::loop_cli::LoopFidelity::Default)]
        fidelity: soilbin::study::loop_cli::LoopFidelity,
        /// Packing seeds: seed, seed + 1, ... (2 to 16; 3 recommended).
        #[arg(long, default_value_t = 3)]
        seeds: usize,
        /// How many of the seeds the signatures and the fit run on (default: all).
        #[arg(long)]
        trace_seeds: Option<usize>,
        /// How many of the seeds the adequacy check's halved and doubled knobs run on
        /// (default: all).
        #[arg(long)]
        adequacy_seeds: Option<usize>,
        /// Effects to try, comma separated (default: the whole catalogue).
        #[arg(long, value_delimiter = ',')]
        effects: Option<Vec<String>>,
        /// Parameters of the base that were calibrated on these same data (0 to 20; default
        /// 0): each takes a degree of freedom from the chi^2 tests and counts towards the
        /// points the data need.
        #[arg(long, default_value_t = 0,
              value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=20))]
        calibrated_parameters: usize,
        /// Numerical knobs the adequacy check halves and doubles, comma separated
        /// (`bin_width`, `particle_size`, `pass_length`; default: every knob the tool has, and
        /// a knob it lacks, such as a cone's pass length, is left out; `none` alone: no check).
        #[arg(long, value_delimiter = ',')]
        knobs: Option<Vec<String>>,
        /// Runs at once, one thread each (default: all cores).
        #[arg(long, default_value_t = 0, value_parser = parse_threads)]
        threads: usize,
        /// Bed cache folder.
        #[arg(long)]
        cache_dir: Option<PathBuf>,
    },
    /// The loop applied to the study, written up as docs/loop-report.md: the calibration on
    /// the field cone index, the loop on it, and which effects move the tine's draft by 13-60%.
    LoopReport {
        /// The Markdown to write (its runs' reports go into a folder of the same stem).
        #[arg(long, default_value = "docs/loop-report.md")]
        out: PathBuf,
        /// The examples folder with study-cone.json and study-tine.json.
        #[arg(long, default_value = "examples")]
        examples: PathBuf,
        /// The field cone-index summary (its sidecar beside it).
        #[arg(long, default_value = "data/field-cone-index-summary.csv")]
        data: PathBuf,
        /// `default` (the study's ball size), `coarse` (balls x1.5) or `test`.
        #[arg(long, value_enum, default_value_t = soilbin::study::loop_cli::LoopFidelity::Coarse)]
        fidelity: soilbin::study::loop_cli::LoopFidelity,
        /// Packing seeds per point (1 to 16).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=MAX_SEEDS))]
        seeds: u64,
        /// Calibration grid: kn points, kn_bar points (at least 5 x 6).
        #[arg(long, value_delimiter = ',', value_parser = grid_points, default_values_t = vec![5usize, 6])]
        grid: Vec<usize>,
        /// Tine depths of the sensitivity table [m].
        #[arg(long, value_delimiter = ',', value_parser = tool_depth_m, default_values_t = vec![0.075, 0.125, 0.2])]
        depths: Vec<f64>,
        /// Runs at once, one thread each (default: all cores).
        #[arg(long, default_value_t = 0, value_parser = parse_threads)]
        threads: usize,
        /// Bed cache folder.
        #[arg(long)]
        cache_dir: Option<PathBuf>,
    },
    /// Calibrate ball and bond stiffness on a log grid against a measured cone index.
    Calibrate {
        /// Measured CSV with a cone_index_kpa row (and its sidecar beside it).
        #[arg(long)]
        measured: PathBuf,
        /// Base cone scenario JSON.
        #[arg(long)]
        scenario: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Ball stiffnesses kn = ks [N/m], comma separated (default 5 from 5e3 to 5e4).
        #[arg(long, value_delimiter = ',', value_parser = ball_stiffness_n_m)]
        kn: Vec<f64>,
        /// Bond stiffnesses kn_bar = ks_bar [Pa/m], comma separated (default 8 from 1e2 to 1e9).
        #[arg(long, value_delimiter = ',', value_parser = bond_stiffness_pa_m)]
        kn_bar: Vec<f64>,
        /// Packing seeds per grid point (1 to 16).
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..=MAX_SEEDS))]
        seeds: u64,
        /// Runs at once, one thread each (default: all cores).
        #[arg(long, default_value_t = 0, value_parser = parse_threads)]
        threads: usize,
        /// `study` (as given) or `coarse` (balls x1.5).
        #[arg(long, value_enum, default_value_t = soilbin::study::loop_cli::LoopFidelity::Study)]
        fidelity: soilbin::study::loop_cli::LoopFidelity,
        /// Bed cache folder.
        #[arg(long)]
        cache_dir: Option<PathBuf>,
    },
    /// The canonical speed benchmark (see benches/data/README.md).
    Bench {
        /// LAMMPS granular data file of the bed.
        #[arg(long)]
        data: PathBuf,
        /// Timed steps.
        #[arg(long, default_value_t = 5000)]
        steps: u64,
        /// Threads.
        #[arg(long, default_value_t = 1, value_parser = parse_threads)]
        threads: usize,
        /// Bond every touching pair with a parallel bond.
        #[arg(long)]
        bonded: bool,
    },
}

/// The most worker threads a command may start.
const MAX_THREADS: usize = 1024;

/// The most packing seeds a command takes (the loop's, the calibration's and the service's
/// bound, [`soilbin::study::residual_loop::MAX_SEEDS`]).
const MAX_SEEDS: u64 = soilbin::study::residual_loop::MAX_SEEDS as u64;

/// `--threads N`: 0 (all cores) up to [`MAX_THREADS`].
fn parse_threads(s: &str) -> Result<usize, String> {
    let n: usize = s.parse().map_err(|_| {
        format!("must be a whole number in [0, {MAX_THREADS}] (0: all cores), got `{s}`")
    })?;
    if n > MAX_THREADS {
        return Err(format!(
            "must be in [0, {MAX_THREADS}] (0: all cores), got {n}"
        ));
    }
    Ok(n)
}

/// A value of a comma-separated list in (`lo`, `hi`], checked as the flag is read (so a
/// bad value is refused before the first run, not when its run comes up).
fn in_open_range(s: &str, lo: f64, hi: f64, unit: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > lo && x <= hi => Ok(x),
        _ => Err(format!(
            "each value must be a number in ({lo}, {hi}] {unit}, got `{s}`"
        )),
    }
}

/// A tool's working depth [m].
fn tool_depth_m(s: &str) -> Result<f64, String> {
    in_open_range(s, 0.0, 10.0, "m")
}

/// A ball stiffness [N/m], as `soil.kn_n_m` allows.
fn ball_stiffness_n_m(s: &str) -> Result<f64, String> {
    in_open_range(s, 0.0, 1e12, "N/m")
}

/// A bond stiffness [Pa/m], as the service's calibration grid allows.
fn bond_stiffness_pa_m(s: &str) -> Result<f64, String> {
    in_open_range(s, 0.0, 1e15, "Pa/m")
}

/// Points on one axis of the calibration grid (as the service allows).
fn grid_points(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_GRID_POINTS).contains(&n) => Ok(n),
        _ => Err(format!(
            "each count must be a whole number in [1, {MAX_GRID_POINTS}], got `{s}`"
        )),
    }
}

/// Points on one axis of a calibration grid at most (the service's limit).
const MAX_GRID_POINTS: usize = soilbin::service::study_jobs::MAX_GRID_VALUES;

/// A number >= 0 and finite (a size limit or a retention time; 0 has the option's meaning).
fn non_negative_finite(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("must be a finite number >= 0, got `{s}`")),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let res = match cli.cmd {
        Cmd::Run {
            scenario,
            out,
            threads,
            quiet,
            cache_dir,
            no_cache,
        } => cli::run_command(
            &scenario,
            &out,
            threads,
            quiet,
            (!no_cache).then(|| cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir)),
        ),
        Cmd::Reproduce {
            out,
            examples,
            seeds,
            fidelity,
            depths,
            cone_kn,
            threads,
            cache_dir,
        } => cli::reproduce_command(
            soilbin::study::reproduction::ReproOptions {
                examples,
                doc: out,
                seeds,
                fidelity,
                depths_m: depths,
                cone_kn_n_m: cone_kn,
                cache_dir: Some(cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir)),
            },
            threads,
        ),
        Cmd::Schema { sidecar } => {
            if sidecar {
                print!("{}", soilbin::scenario::schema::sidecar_schema_text());
            } else {
                print!("{}", soilbin::scenario::schema::scenario_file_schema_text());
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Cache { action, cache_dir } => cli::cache_command(
            action,
            &cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir),
        ),
        Cmd::Serve {
            addr,
            data_dir,
            workers,
            tokens,
            allow_anonymous,
            max_queued_per_owner,
            max_balls,
            max_steps,
            max_disk_per_owner_mb,
            retention_days,
            max_body_kb,
        } => soilbin::service::serve_command(soilbin::service::ServeOptions {
            addr,
            data_dir,
            workers,
            tokens,
            allow_anonymous,
            limits: soilbin::service::limits::Limits {
                max_queued_per_owner,
                max_balls,
                max_steps,
                max_disk_per_owner_bytes: (max_disk_per_owner_mb * 1048576.0) as u64,
                retention_days,
                max_body_bytes: max_body_kb.saturating_mul(1024),
            },
        }),
        Cmd::Loop {
            measured,
            sidecar,
            scenario,
            out,
            seed,
            fidelity,
            seeds,
            trace_seeds,
            adequacy_seeds,
            effects,
            calibrated_parameters,
            knobs,
            threads,
            cache_dir,
        } => soilbin::study::loop_cli::loop_command(&soilbin::study::loop_cli::LoopArgs {
            measured,
            sidecar,
            scenario,
            out,
            seed,
            fidelity,
            seeds,
            trace_seeds,
            adequacy_seeds,
            effects,
            calibrated_parameters,
            knobs,
            threads,
            cache_dir: cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir),
        }),
        Cmd::LoopReport {
            out,
            examples,
            data,
            fidelity,
            seeds,
            grid,
            depths,
            threads,
            cache_dir,
        } => {
            if grid.len() != 2 || grid.contains(&0) {
                Err(format!(
                    "--grid: two positive counts (kn points, kn_bar points), got {grid:?}"
                ))
            } else {
                soilbin::study::loop_report::loop_report(
                    &soilbin::study::loop_report::LoopReportOptions {
                        examples,
                        field_data: data,
                        doc: out.clone(),
                        fidelity,
                        seeds,
                        grid: (grid[0], grid[1]),
                        depths_m: depths,
                        threads,
                        cache_dir: cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir),
                    },
                )
                .map(|_| {
                    eprintln!("wrote {}", out.display());
                    ExitCode::SUCCESS
                })
            }
        }
        Cmd::Calibrate {
            measured,
            scenario,
            out,
            kn,
            kn_bar,
            seeds,
            threads,
            fidelity,
            cache_dir,
        } => {
            soilbin::study::loop_cli::calibrate_command(&soilbin::study::loop_cli::CalibrateArgs {
                measured,
                scenario,
                out,
                kn,
                kn_bar,
                seeds,
                threads,
                fidelity,
                cache_dir: cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir),
            })
        }
        Cmd::Bench {
            data,
            steps,
            threads,
            bonded,
        } => cli::bench_command(&data, steps, threads, bonded),
    };
    match res {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
