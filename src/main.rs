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
        #[arg(long)]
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
    /// The bed cache: list or clear the settled beds kept for reuse.
    Cache {
        /// `list` or `clear`.
        #[arg(value_enum)]
        action: cli::CacheAction,
        /// Bed cache folder (default as for `run`).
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
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Bond every touching pair with a parallel bond.
        #[arg(long)]
        bonded: bool,
    },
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
        Cmd::Cache { action, cache_dir } => cli::cache_command(
            action,
            &cache_dir.unwrap_or_else(soilbin::study::bed_cache::default_dir),
        ),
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
