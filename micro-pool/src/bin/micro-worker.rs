//! A hand-started micro worker: `micro-worker --run-dir RUN_DIR` attaches to a running
//! (or starting) `mss run ... --external-workers K` and serves one particle range.

use clap::Parser;

/// Serve one particle range of a run's micro model over iceoryx2 shared memory.
#[derive(Debug, Parser)]
#[command(name = "micro-worker", version)]
struct Cli {
    #[command(flatten)]
    worker: micro_pool::worker::WorkerArgs,
}

fn main() {
    let cli = Cli::parse();
    let result = micro_pool::worker::run(&cli.worker);
    std::process::exit(micro_pool::worker::exit_code(&result));
}
