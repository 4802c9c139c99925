//! `mss`: the one entry point: run a scene, check a config, benchmark. Each command's own
//! code (arguments, sweeps, studies, benchmarks, figures, reports) is a module of this
//! binary; the solver, its coupling, runs and outputs are the `macro_solver` library.

mod bench;
mod nprofile;
mod pareto;
mod project;
mod report;
mod rheo;
mod services;
mod stability;
mod study;
mod wi_map;

use clap::{Parser, Subcommand};
use macro_solver::config::Config;
use macro_solver::run::{Interrupted, ResumeOptions, RunOptions, run};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

#[derive(Parser)]
#[command(
    name = "mss",
    version,
    about = "Two-scale simulation of entangled polymer melt flows (SPH + slip-link)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene (default: the built-in quickstart scene).
    Run {
        /// Scene config (TOML). Without it: configs/quickstart.toml, built in.
        config: Option<PathBuf>,
        /// Run directory (default: runs/<scene name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Plain log lines instead of a progress bar.
        #[arg(long)]
        no_progress: bool,
        /// Replace an earlier run in the run directory (its files are removed first).
        #[arg(long)]
        force: bool,
        /// Override a config key: `--set time.end=16 --set model.chains=100` (VALUE is
        /// TOML; repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Threads of this process (the SPH step and in-process models; default: all
        /// cores). Spawned workers take their own.
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, value_name = "N")]
        threads: Option<usize>,
        /// Micro workers to spawn (0: the model runs in this process; default: one per
        /// core for chain ensembles, in-process for conformation models, none for a
        /// Newtonian scene).
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, value_name = "N")]
        workers: Option<usize>,
        /// Wait for K hand-started workers (`micro-worker --run-dir RUN_DIR`) instead.
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, value_name = "K", conflicts_with = "workers")]
        external_workers: Option<usize>,
    },
    /// Validate a config; print the resolved parameters and the time-step limits.
    Check {
        /// Scene config (TOML).
        config: PathBuf,
        /// Override a config key: `--set time.end=16 --set model.chains=100` (VALUE is
        /// TOML; repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Draw the scene's particles before any step (fluid, walls by body, mirror
        /// lines) to this PNG.
        #[arg(long, value_name = "PNG")]
        plot: Option<PathBuf>,
    },
    /// Run a scene at several resolutions and print the error table (analytic scenes).
    Converge {
        /// Scene config (TOML) with an analytic solution.
        config: PathBuf,
        /// Resolutions r (particle spacing b/r).
        #[arg(long, num_args = 1.., default_values_t = [1, 2, 4])]
        resolutions: Vec<u32>,
        /// Parent directory of the runs.
        #[arg(long, default_value = "runs/converge")]
        out: PathBuf,
    },
    /// Stability map: short in-process runs over Δt/limit, shifting, C3 and
    /// force for each model; stability.csv and stability.png in the output directory.
    Stability {
        /// Output directory (the cases' run directories go to DIR/cases).
        #[arg(long, default_value = "runs/stability")]
        out: PathBuf,
        /// Two Newtonian channel cases only (a stable and an unstable Δt); with `--wi`,
        /// four short cylinder cases.
        #[arg(long)]
        quick: bool,
        /// The Weissenberg axis instead: Oldroyd-B in its three formulations and the
        /// slip-link melt over Wi in the confined cylinder and the 4:1:4 channel
        /// (wi_map.csv, wi_map.png, the table of the largest stable Wi per method).
        #[arg(long)]
        wi: bool,
        /// Resolution of the `--wi` sweep.
        #[arg(long, default_value_t = 1, requires = "wi")]
        resolution: u32,
        /// Scenes of the `--wi` sweep: cylinder, contraction or both.
        #[arg(long, default_value = "both", requires = "wi")]
        scene: String,
        /// Methods of the `--wi` sweep, comma-separated: direct, log, sqrt, slip-link
        /// (default: all four).
        #[arg(long, default_value = "", requires = "wi")]
        methods: String,
        /// Nominal Wi values of the `--wi` sweep for every method, comma-separated
        /// (default: 0.25, 0.5, 1, 2, 4 for Oldroyd-B, 0.5, 1, 2, 4 for the slip-link melt).
        #[arg(long, default_value = "", requires = "wi")]
        wi_values: String,
        /// Run length of each `--wi` case in relaxation times (default: 3 λ for
        /// Oldroyd-B, 1 τd for the slip-link melt).
        #[arg(long, requires = "wi")]
        relaxation_times: Option<f64>,
        /// Particle shifting of every `--wi` case: fickian or fickian-max (default:
        /// fickian-max in the cylinder, fickian in the contraction).
        #[arg(long, default_value = "", requires = "wi")]
        shifting_law: String,
    },
    /// Solve the model equation for n(s) (SPEC §5): Table 3 sets numerically, the closed
    /// form against the numerical solution of the averaged equation.
    Nprofile {
        /// Output directory.
        #[arg(long, default_value = "runs/nprofile")]
        out: PathBuf,
        /// Finite-volume cells on [0, L/2].
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, default_value_t = 2000)]
        cells: usize,
        /// Also compare with the slip-link model under steady shear at these rates (1/τe;
        /// include 0 for the quiescent hooking rate), e.g. `--compare-rates 0,0.01,0.03`.
        #[arg(long, value_delimiter = ',')]
        compare_rates: Vec<f64>,
        /// Chains per ensemble for the comparison.
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, default_value_t = 250)]
        chains: usize,
        /// Independent ensembles for the comparison.
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, default_value_t = 8)]
        ensembles: usize,
        /// Averaging time of the comparison runs (τe), after 300 τe of flow.
        #[arg(long, default_value_t = 600.0)]
        t_run: f64,
    },
    /// Draw the figures of a run (maps, centreline, lines, n(s/L), probe table) into
    /// RUN_DIR/figures from its time averages.
    Plot {
        /// Run directory.
        run_dir: PathBuf,
        /// Run directory of the Newtonian comparison flow (same geometry and η0).
        #[arg(long)]
        newtonian: Option<PathBuf>,
    },
    /// Project the wall time of a run from step times measured at full size.
    Project {
        /// Scene config (TOML).
        config: PathBuf,
        /// Coupled steps to time.
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, default_value_t = 20)]
        steps: usize,
        /// Micro workers (default as for `mss run`).
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count)]
        workers: Option<usize>,
        /// Scratch run directory for the workers.
        #[arg(long, default_value = "runs/project")]
        out: PathBuf,
    },
    /// Speed against accuracy: run a scene in variants (multi-rate k, chains, common random
    /// numbers, Rolie-Poly stand-in), time them, compare with a reference, chart the front.
    Pareto {
        /// Scene config (TOML) with a chain model.
        config: PathBuf,
        /// Variants (`-`-joined tokens: ref, k<N>, np<N>, crn, seed<N>, rp, wi<X>); default: ref seed2 k2 k5 k10 k20 k10-crn k10-np50 k10-np50-crn rp k20-wi0.5 k20-wi1, or none when --run is given (then the first --run is the reference unless --reference names one).
        #[arg(long = "variant", value_name = "V")]
        variants: Vec<String>,
        /// A finished run to compare with (default: the first variant).
        #[arg(long, value_name = "RUN_DIR")]
        reference: Option<PathBuf>,
        /// Micro workers per run (default as for `mss run`).
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count)]
        workers: Option<usize>,
        /// A finished run of the same scene to add to the chart as it is (labelled by its
        /// scene name, never rerun); repeatable.
        #[arg(long = "run", value_name = "RUN_DIR")]
        runs: Vec<PathBuf>,
        /// Where the runs, pareto.csv and pareto.png go.
        #[arg(long, default_value = "runs/pareto")]
        out: PathBuf,
    },
    /// Benchmarks that print figures.
    #[command(subcommand)]
    Bench(crate::bench::BenchCommand),
    /// Bulk rheology of the slip-link melt (equilibrium, shear, LVE).
    Rheo(crate::rheo::RheoArgs),
    /// Serve a particle range of a run's micro model (what `mss run` spawns; the same as
    /// `micro-worker`).
    Worker(micro_pool::worker::WorkerOptions),
    /// List the iceoryx2 nodes and services of a run.
    Services {
        /// The run directory (holds run.json).
        run_dir: PathBuf,
    },
    /// Continue a stopped or killed run from its last checkpoint.
    Resume {
        /// The run directory.
        run_dir: PathBuf,
        /// Plain log lines instead of a progress bar.
        #[arg(long)]
        no_progress: bool,
        /// Micro workers to spawn from now on (0: in-process; default: as the run had).
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, value_name = "N")]
        workers: Option<usize>,
        /// Wait for K hand-started workers instead.
        #[arg(long, allow_negative_numbers = true, value_parser = crate::count, value_name = "K", conflicts_with = "workers")]
        external_workers: Option<usize>,
    },
    /// Step, time, ETA, workers, model and epoch, last checkpoint of a run.
    Status {
        /// The run directory.
        run_dir: PathBuf,
    },
    /// Swap the micro model of a running run (at its next step boundary).
    Swap {
        /// The run directory.
        run_dir: PathBuf,
        /// The new model: newtonian, oldroyd-b, ucm, rolie-poly, rolie-poly-nonstretch,
        /// hookean-dumbbell, slip-link.
        #[arg(long)]
        model: String,
        /// Its parameters: a TOML file with the keys of a config's [model] table
        /// (without them rolie-poly is the fit to the slip-link melt).
        #[arg(long, value_name = "FILE")]
        params: Option<PathBuf>,
        /// Seconds to wait for the run to answer.
        #[arg(long, default_value_t = 600.0)]
        timeout: f64,
    },
    /// Resize the worker pool of a running run (0: the model moves into the macro).
    Workers {
        /// The run directory.
        run_dir: PathBuf,
        /// The new number of workers.
        #[arg(allow_negative_numbers = true, value_parser = crate::count)]
        count: usize,
        /// Seconds to wait for the run to answer.
        #[arg(long, default_value_t = 600.0)]
        timeout: f64,
    },
}

/// A count on the command line (workers, chains, particles, steps): a whole number ≥ 0,
/// with a message that says so (not the parser's "invalid digit").
fn count(s: &str) -> Result<usize, String> {
    s.trim()
        .parse::<usize>()
        .map_err(|_| format!("`{s}` is not a count: expected a whole number ≥ 0"))
}

fn main_inner(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Run {
            config,
            out,
            no_progress,
            force,
            sets,
            threads,
            workers,
            external_workers,
        } => {
            let _ = threads; // set up in `main`, before the pool starts
            let cfg = Config::load_with(config.as_deref(), &sets)?;
            let mut opts = RunOptions::for_config(&cfg).with_flags(
                workers,
                external_workers,
                cfg.raw.model.kind(),
            );
            if let Some(o) = out {
                opts.out = o;
            }
            opts.progress = opts.progress && !no_progress;
            opts.force = force;
            macro_solver::signals::install();
            let s = run(&cfg, &opts)?;
            println!("{}", crate::report::one_screen(&s, &opts.out));
        }
        Command::Check { config, sets, plot } => {
            let cfg = Config::load_with(Some(&config), &sets)?;
            cfg.check_memory()?;
            println!("{}", crate::report::check(&cfg));
            if let Some(png) = plot {
                let geom = macro_solver::run::geometry(&cfg);
                let title = format!("{}: the particles before the first step", cfg.name());
                macro_solver::output::scene_plot::draw(&png, &title, &geom)?;
                println!("scene: {}", png.display());
            }
        }
        Command::Converge {
            config,
            resolutions,
            out,
        } => {
            let cfg = Config::load_with(Some(&config), &[])?;
            let s = crate::study::converge(&cfg, &resolutions, &out)?;
            println!("{}", crate::study::table(&cfg, &resolutions, &s));
        }
        Command::Stability {
            out,
            quick,
            wi: true,
            resolution,
            scene,
            methods,
            wi_values,
            relaxation_times,
            shifting_law,
        } => {
            let scenes = crate::wi_map::scenes(&scene)?;
            let selection = crate::wi_map::Selection::parse(
                &methods,
                &wi_values,
                relaxation_times,
                &shifting_law,
            )?;
            let cases = if quick {
                crate::wi_map::cases(true, resolution, &scenes)
            } else {
                crate::wi_map::select(resolution, &scenes, &selection)
            };
            let all = crate::wi_map::sweep(&cases, &out)?;
            println!("{}", crate::wi_map::table(&all));
            println!(
                "{} cases; {}/wi_map.csv, {}/wi_map.png",
                all.len(),
                out.display(),
                out.display()
            );
        }
        Command::Stability { out, quick, .. } => {
            let cases = crate::stability::cases(quick);
            let all = crate::stability::sweep(&cases, &out)?;
            println!("{}", crate::stability::table(&all));
            println!(
                "{} cases; {}/stability.csv, {}/stability.png",
                all.len(),
                out.display(),
                out.display()
            );
        }
        Command::Nprofile {
            out,
            cells,
            compare_rates,
            chains,
            ensembles,
            t_run,
        } => nprofile_command(out, cells, compare_rates, chains, ensembles, t_run)?,
        Command::Plot { run_dir, newtonian } => {
            for f in macro_solver::output::figures::plot(&run_dir, newtonian.as_deref())? {
                println!("{}", f.display());
            }
        }
        Command::Project {
            config,
            steps,
            workers,
            out,
        } => project_command(config, steps, workers, out)?,
        Command::Pareto {
            config,
            variants,
            reference,
            workers,
            runs,
            out,
        } => pareto_command(config, variants, reference, workers, runs, out)?,
        Command::Bench(b) => crate::bench::run(b)?,
        Command::Rheo(r) => crate::rheo::run(r)?,
        Command::Worker(args) => {
            let r = micro_pool::worker::run(&args);
            std::process::exit(micro_pool::worker::exit_code(&r));
        }
        Command::Services { run_dir } => print!("{}", crate::services::report(&run_dir)?),
        Command::Resume {
            run_dir,
            no_progress,
            workers,
            external_workers,
        } => {
            let opts = ResumeOptions {
                progress: std::io::IsTerminal::is_terminal(&std::io::stderr()) && !no_progress,
                workers,
                external_workers,
            };
            macro_solver::signals::install();
            let s = macro_solver::run::resume(&run_dir, &opts)?;
            println!("{}", crate::report::one_screen(&s, &run_dir));
        }
        Command::Status { run_dir } => print!("{}", macro_solver::run::status::report(&run_dir)?),
        Command::Swap {
            run_dir,
            model,
            params,
            timeout,
        } => {
            let r = macro_solver::run::control::swap(
                &run_dir,
                &model,
                params.as_deref(),
                Duration::from_secs_f64(timeout.max(0.0)),
            )?;
            reply(r)?;
        }
        Command::Workers {
            run_dir,
            count,
            timeout,
        } => {
            let r = macro_solver::run::control::workers(
                &run_dir,
                count,
                Duration::from_secs_f64(timeout.max(0.0)),
            )?;
            reply(r)?;
        }
    }
    Ok(())
}

/// `mss nprofile`: the model equation for n(s), and the slip-link model against it.
fn nprofile_command(
    out: PathBuf,
    cells: usize,
    compare_rates: Vec<f64>,
    chains: usize,
    ensembles: usize,
    t_run: f64,
) -> anyhow::Result<()> {
    let checks = crate::nprofile::write(&out, cells)?;
    println!("n(s/L) written to {}/nprofile.csv", out.display());
    println!(
        "closed form (eqs 51–58) against the numerical solution of the same averaged equation:"
    );
    for (name, diff, norm) in checks {
        println!("  {name}: max relative difference {diff:.2e}; ∫n ds / Z = {norm:.5}");
    }
    if !compare_rates.is_empty() {
        let cmp = crate::nprofile::compare(&out, &compare_rates, chains, ensembles, t_run)?;
        println!(
            "slip-link model under steady shear against the model equation (D0 = 0.05, ΔsH = ⟨s_head⟩):"
        );
        println!(
            "{:>8} {:>7} {:>7} {:>8} {:>9} {:>16} {:>16}",
            "rate", "Z", "L", "s_head", "Ṅ", "rms ΔsCR=s_head", "rms ΔsCR=0"
        );
        for (m, e1, e2) in &cmp {
            println!(
                "{:>8.4} {:>7.3} {:>7.3} {:>8.4} {:>9.4} {:>16.3} {:>16.3}",
                m.rate, m.z, m.l, m.s_head, m.n_dot, e1, e2
            );
        }
    }
    for f in crate::nprofile::plot(&out)? {
        println!("{}", f.display());
    }
    Ok(())
}

/// `mss project`: a full run's time from measured steps.
fn project_command(
    config: PathBuf,
    steps: usize,
    workers: Option<usize>,
    out: PathBuf,
) -> anyhow::Result<()> {
    let cfg = Config::load_with(Some(&config), &[])?;
    let backend = macro_solver::run::Backend::from_flags(workers, None, cfg.raw.model.kind());
    let p = crate::project::project(&cfg, &backend, steps, &out)?;
    let h = |s: f64| s / 3600.0;
    println!(
        "{}: {} fluid particles × {} chains, backend {backend:?}",
        cfg.source, p.particles, p.chains
    );
    println!(
        "measured: {:.1} ms per coupled step (mean over {} steps), {:.3e} chain-steps/s",
        p.step_seconds * 1e3,
        p.samples,
        p.chain_steps_per_second
    );
    println!(
        "projected: flow {} steps = {:.2} h, equilibration {:.2} h, total {:.2} h on this machine",
        p.steps,
        h(p.flow_seconds),
        h(p.equilibration_seconds),
        h(p.flow_seconds + p.equilibration_seconds)
    );
    Ok(())
}

/// `mss pareto`: speed against accuracy of model variants.
fn pareto_command(
    config: PathBuf,
    variants: Vec<String>,
    reference: Option<PathBuf>,
    workers: Option<usize>,
    runs: Vec<PathBuf>,
    out: PathBuf,
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&config)
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.display()))?;
    let variants = if variants.is_empty() && runs.is_empty() {
        crate::pareto::default_variants()
    } else {
        variants
    };
    let file = config.display().to_string();
    let sweep = crate::pareto::sweep(
        &text,
        &file,
        &variants,
        reference.as_deref(),
        workers,
        &runs,
        &out,
    )?;
    let csv = crate::pareto::csv(&sweep);
    std::fs::create_dir_all(&out).map_err(|e| anyhow::anyhow!("--out {}: {e}", out.display()))?;
    std::fs::write(out.join("pareto.csv"), &csv)?;
    crate::pareto::png(
        &sweep.rows,
        &out.join("pareto.png"),
        &format!("{file}: error against wall time"),
    )?;
    print!("{csv}");
    println!("wrote {0}/pareto.csv and {0}/pareto.png", out.display());
    Ok(())
}

fn reply(r: protocol::CommandReply) -> anyhow::Result<()> {
    if r.accepted == 1 {
        println!(
            "{} (step {}, epoch {}, {} workers)",
            r.text(),
            r.step,
            r.epoch,
            r.workers
        );
        Ok(())
    } else {
        anyhow::bail!("the run refused the command: {}", r.text())
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if matches!(
        cli.command,
        Command::Check { .. }
            | Command::Plot { .. }
            | Command::Status { .. }
            | Command::Nprofile { .. }
            | Command::Rheo(_)
    ) {
        // Commands that only compute and print, with no worker processes: a closed
        // stdout (`mss check CONFIG | head`) ends them quietly, as for any filter,
        // instead of a panic in `println!`. Commands with workers keep Rust's default
        // (SIGPIPE ignored, EPIPE an error the run handles).
        // SAFETY: called once at start-up, before the thread pool starts or any
        // signal handler is installed.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    // The main thread is one of the model and SPH threads: the solver's parallel loops
    // (about ten per step) start on it instead of being handed to a sleeping pool thread
    // and waited for, which would cost a futex round trip each, a sizeable share of a
    // millisecond step. Fails only if a pool exists, which then serves.
    let mut pool = rayon::ThreadPoolBuilder::new().use_current_thread();
    if let Command::Run {
        threads: Some(n), ..
    } = &cli.command
    {
        if !(1..=1024).contains(n) {
            eprintln!("error: --threads {n}: must lie in [1, 1024]");
            return ExitCode::FAILURE;
        }
        pool = pool.num_threads(*n);
    }
    let _ = pool.build_global();
    match main_inner(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            match e.downcast_ref::<Interrupted>() {
                Some(i) => ExitCode::from((128 + i.signal).clamp(0, 255) as u8),
                None => ExitCode::FAILURE,
            }
        }
    }
}
