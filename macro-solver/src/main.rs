//! `mss`: the one entry point of the two-scale melt simulation.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

/// Two-scale simulation of entangled polymer melt flow.
#[derive(Debug, Parser)]
#[command(name = "mss", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Serve a particle range of a run's micro model (what `mss run` spawns).
    Worker(micro_pool::worker::WorkerArgs),
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: Bench,
    },
    /// List the iceoryx2 nodes and services of a run.
    Services {
        /// The run directory (holds run.json).
        run_dir: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum Bench {
    /// Per-step cost of the iceoryx2 coupling against the micro compute time.
    Coupling(macro_solver::bench_coupling::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Worker(args) => {
            let r = micro_pool::worker::run(&args);
            std::process::exit(micro_pool::worker::exit_code(&r));
        }
        Command::Bench {
            what: Bench::Coupling(args),
        } => macro_solver::bench_coupling::run(&args),
        Command::Services { run_dir } => {
            macro_solver::services::report(&run_dir).map(|r| print!("{r}"))
        }
    };
    if let Err(e) = result {
        eprintln!("mss: error: {e:#}");
        std::process::exit(1);
    }
}
