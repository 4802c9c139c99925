//! `mss run`: a scene from config to run directory.
//!
//! RUN_DIR holds the resolved config (config.toml), run.log, summary.json,
//! profiles.csv (cross-channel bins at output times), centreline.csv (centreline velocity
//! every few steps, with the exact value where known), fluid.pvd + fluid_NNNNN.vtu
//! (particles at output times) and walls.vtu.

use crate::analytic::Startup;
use crate::config::{AnalyticCase, Config, GeometryKind};
use crate::coupling::{Coupling, InProcess};
use crate::geometry::Geometry;
use crate::output::log::Log;
use crate::output::profiles;
use crate::output::summary::{Overshoot, Provenance, Summary};
use crate::output::vtk::{Field, Series, write_vtu};
use crate::solver::{Params, Solver};
use anyhow::Context;
use micro_pool::math::Real;
use micro_pool::{Diagnostics, ModelKind, ModelParams};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How the micro model is run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Backend {
    /// In this process.
    InProcess,
    /// In `N` spawned `mss worker` processes over iceoryx2 (`--workers N`; 0 means
    /// in-process).
    Workers(usize),
    /// In `K` hand-started `micro-worker --run-dir RUN_DIR` processes
    /// (`--external-workers K`).
    ExternalWorkers(usize),
}

impl Backend {
    /// The backend for the `--workers` / `--external-workers` flags. Neither given: what
    /// suits the machine and the model. Chain ensembles (slip-link, dumbbells) cost
    /// 10²–10³ times an SPH step and get one worker per core; a conformation-tensor model
    /// costs less than the iceoryx2 round trip and the cores it would take from the SPH
    /// (quickstart: 2.76 s in-process against 3.57 s with 2 workers), so it runs
    /// in-process; a Newtonian scene never starts workers.
    pub fn from_flags(workers: Option<usize>, external: Option<usize>, model: ModelKind) -> Self {
        match (workers, external) {
            (_, Some(k)) => Backend::ExternalWorkers(k),
            (Some(0), None) => Backend::InProcess,
            (Some(n), None) => Backend::Workers(n),
            (None, None) if model.is_stochastic() => {
                Backend::Workers(crate::coupling::iceoryx::default_worker_count())
            }
            (None, None) => Backend::InProcess,
        }
    }
}

/// Options of a run beyond the config.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Run directory.
    pub out: PathBuf,
    /// Show a progress bar (when stderr is a terminal) instead of log lines.
    pub progress: bool,
    /// Micro backend.
    pub backend: Backend,
}

impl RunOptions {
    /// Defaults for a config: RUN_DIR = runs/<name>, progress bar on a terminal.
    pub fn for_config(cfg: &Config) -> Self {
        RunOptions {
            out: cfg.default_out_dir(),
            progress: std::io::stderr().is_terminal(),
            backend: Backend::InProcess,
        }
    }
}

/// Build the scene geometry.
pub fn geometry(cfg: &Config) -> Geometry {
    let g = &cfg.raw.geometry;
    match g.kind {
        GeometryKind::Channel => Geometry::channel(g.length, g.width, cfg.spacing, 2.0 * cfg.h),
        GeometryKind::Contraction => Geometry::contraction(
            g.length,
            g.width,
            g.narrow_length,
            g.narrow_width,
            cfg.spacing,
            2.0 * cfg.h,
        ),
    }
}

/// The analytic solution of the scene, if any.
pub fn analytic(cfg: &Config) -> Option<Startup> {
    let r = &cfg.raw;
    let base = Startup {
        h: 0.5 * r.geometry.width,
        f: r.physics.force[0],
        rho: r.physics.c1,
        eta_s: 1.0,
        eta_p: 0.0,
        lambda: 0.0,
    };
    match (r.analysis.analytic, &r.model) {
        (AnalyticCase::None, _) => None,
        (AnalyticCase::PoiseuilleStartup, _) => Some(base),
        (AnalyticCase::WatersKing, ModelParams::OldroydB(p) | ModelParams::Ucm(p)) => {
            Some(Startup {
                eta_s: r.physics.c2,
                eta_p: 1.0 - r.physics.c2,
                lambda: p.lambda,
                ..base
            })
        }
        (AnalyticCase::WatersKing, _) => None,
    }
}

/// Build the coupling backend for a config; worker pools keep their run files
/// (run.json, model files, worker logs) in `out`. A Newtonian scene starts no workers.
pub fn coupling(
    cfg: &Config,
    fluid: usize,
    backend: &Backend,
    out: &Path,
) -> anyhow::Result<Box<dyn Coupling>> {
    use crate::coupling::{IceoryxPool, PoolOptions, WorkerSource};
    let newtonian = matches!(cfg.raw.model, ModelParams::Newtonian(_));
    let workers = match backend {
        _ if newtonian => None,
        Backend::InProcess | Backend::Workers(0) => None,
        Backend::Workers(n) => Some(WorkerSource::Spawn {
            count: *n,
            exe: None,
            threads: None,
        }),
        Backend::ExternalWorkers(k) => Some(WorkerSource::External { count: *k }),
    };
    let inner: Box<dyn Coupling> = match workers {
        None => Box::new(InProcess::new(&cfg.raw.model, fluid, cfg.raw.seed)?),
        Some(source) => {
            let mut opts = PoolOptions::spawn(1, out);
            opts.workers = source;
            Box::new(IceoryxPool::launch(
                &cfg.raw.model,
                fluid,
                cfg.raw.seed,
                opts,
            )?)
        }
    };
    let cp = &cfg.raw.coupling;
    Ok(if cp.micro_every > 1 || cp.micro_substeps > 1 {
        Box::new(crate::coupling::MultiRate::new(
            inner,
            cp.micro_every,
            cp.micro_substeps,
            fluid,
        ))
    } else {
        inner
    })
}

fn create_dir(dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("{}: cannot create the run directory", dir.display()))?;
    let probe = dir.join(".write-test");
    std::fs::write(&probe, b"")
        .with_context(|| format!("{}: the run directory is not writable", dir.display()))?;
    std::fs::remove_file(probe).ok();
    Ok(())
}

/// Centreline particles: |y| < one spacing.
fn centreline_mean(solver: &Solver) -> (Real, Real) {
    let s = solver.geom.spacing;
    let (mut n, mut v, mut y) = (0usize, 0.0, 0.0);
    for (x, u) in solver.x.iter().zip(&solver.v) {
        if x.y.abs() < s {
            n += 1;
            v += u.x;
            y += x.y.abs();
        }
    }
    if n == 0 {
        (Real::NAN, 0.0)
    } else {
        (v / n as Real, y / n as Real)
    }
}

fn fields(solver: &Solver, d: &crate::analysis::Derived, micro: bool) -> Vec<Field> {
    let eta = solver.eta0_p;
    let c2 = solver.params.c2;
    let scale = if eta > 0.0 { (1.0 - c2) / eta } else { 0.0 };
    vec![
        Field::Vector(
            "velocity",
            solver.v.iter().map(|v| [v.x, v.y, 0.0]).collect(),
        ),
        Field::Scalar("pressure", solver.p.clone()),
        Field::Scalar("density", solver.rho.clone()),
        Field::Tensor(
            "stress",
            solver
                .sigma
                .iter()
                .map(|s| [s[0], s[1], 0.0, s[1], s[2], 0.0, 0.0, 0.0, 0.0])
                .collect(),
        ),
        Field::Tensor(
            "polymer_stress",
            solver
                .sigma_p
                .iter()
                .map(|m| {
                    let t = m.transpose() * scale;
                    std::array::from_fn(|k| t.as_slice()[k])
                })
                .collect(),
        ),
        Field::Scalar(
            "shear_rate",
            solver
                .kappa
                .iter()
                .map(|k| {
                    let d = 0.5 * (k + k.transpose());
                    (2.0 * d.component_mul(&d).sum()).sqrt()
                })
                .collect(),
        ),
        Field::Scalar("p_tot", d.f.iter().map(|f| f[3]).collect()),
        Field::Scalar("wi_s", d.f.iter().map(|f| f[8]).collect()),
        Field::Scalar("wi_e", d.f.iter().map(|f| f[9]).collect()),
        Field::Scalar(
            "psd",
            solver
                .sigma
                .iter()
                .map(|s| crate::analysis::principal(s).0)
                .collect(),
        ),
        Field::Vector(
            "psd_direction",
            solver
                .sigma
                .iter()
                .map(|s| {
                    let a = crate::analysis::principal(s).1.to_radians();
                    [a.cos(), a.sin(), 0.0]
                })
                .collect(),
        ),
    ]
    .into_iter()
    .chain(
        micro
            .then(|| {
                let orient: Vec<(Real, Real)> = d
                    .f
                    .iter()
                    .map(|f| {
                        crate::analysis::orientation(&[f[11], f[12], f[13], f[14], f[15], f[16]])
                    })
                    .collect();
                [
                    Field::Scalar("z_mean", d.f.iter().map(|f| f[10]).collect()),
                    Field::Scalar("lambda_max", orient.iter().map(|o| o.0).collect()),
                    Field::Scalar("theta", orient.iter().map(|o| o.1).collect()),
                ]
            })
            .into_iter()
            .flatten(),
    )
    .collect()
}

struct Progress {
    bar: Option<indicatif::ProgressBar>,
    next_report: u64,
    total: u64,
    start: Instant,
}

impl Progress {
    fn new(total: u64, show_bar: bool) -> Self {
        let bar = show_bar.then(|| {
            let b = indicatif::ProgressBar::new(total);
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:40.cyan/blue}] {pos}/{len} steps, ETA {eta} {msg}",
                )
                .expect("valid template")
                .progress_chars("=> "),
            );
            b
        });
        Progress {
            bar,
            next_report: total / 10,
            total,
            start: Instant::now(),
        }
    }

    fn update(&mut self, step: u64, time: Real, log: &mut Log) {
        if let Some(b) = &self.bar {
            if step.is_multiple_of(16) || step == self.total {
                b.set_position(step);
                b.set_message(format!("t = {time:.3} τe"));
            }
        } else if step >= self.next_report && self.total > 0 {
            let el = self.start.elapsed().as_secs_f64();
            let eta = el * (self.total - step) as Real / step.max(1) as Real;
            log.line(&format!(
                "step {step}/{} ({:.0} %), t = {time:.3} τe, elapsed {el:.1} s, ETA {eta:.1} s",
                self.total,
                100.0 * step as Real / self.total as Real
            ));
            self.next_report += (self.total / 10).max(1);
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

/// Run a scene; returns its summary (also written to RUN_DIR/summary.json).
pub fn run(cfg: &Config, opts: &RunOptions) -> anyhow::Result<Summary> {
    let out = &opts.out;
    create_dir(out)?;
    let show_bar = opts.progress && std::io::stderr().is_terminal();
    std::fs::write(out.join("config.toml"), cfg.resolved_toml()).context("writing config.toml")?;
    let mut log = Log::create(out, !show_bar)?;
    let geom = geometry(cfg);
    let nf = geom.fluid.len();
    log.line(&format!("scene {} from {}", cfg.name(), cfg.source));
    log.line(&format!(
        "{} fluid and {} wall particles, spacing {} b, h = {} b, Δt = {:.4e} τe, {} steps",
        nf,
        geom.wall.len(),
        cfg.spacing,
        cfg.h,
        cfg.dt,
        cfg.steps()
    ));
    let mut coupling = coupling(cfg, nf, &opts.backend, out)?;
    log.line(&format!("micro: {}", coupling.describe()));
    let eta0_p = coupling.eta0();
    let tau_d = coupling.relaxation_times().tau_d;
    write_vtu(&out.join("walls.vtu"), "walls", &geom.wall, vec![])?;
    let walls_csv: String = std::iter::once("x,y".to_string())
        .chain(geom.wall.iter().map(|w| format!("{},{}", w.x, w.y)))
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(out.join("walls.csv"), walls_csv + "\n")?;
    let mut solver = Solver::new(Params::from_config(cfg), geom, cfg.h, eta0_p);
    let exact = analytic(cfg);
    let half = 0.5 * cfg.raw.geometry.width;

    let mut prof = std::io::BufWriter::new(std::fs::File::create(out.join("profiles.csv"))?);
    writeln!(prof, "{}", profiles::HEADER)?;
    let mut line = std::io::BufWriter::new(std::fs::File::create(out.join("line_y0.csv"))?);
    writeln!(line, "{}", profiles::LINE_HEADER)?;
    let mut last_line = Vec::new();
    let mut series = Series::new(out, "fluid");
    let (mut l2_num, mut l2_den) = (0.0, 0.0);
    let mut l2_final = None;
    let force_x = cfg.raw.physics.force[0];
    let line_pts = profiles::line_points(0.0, cfg.raw.geometry.length, cfg.spacing);
    // Orientation and Z̄ fields where the model has a conformation (every model but Newtonian).
    let micro = cfg.raw.model.kind() != ModelKind::Newtonian;
    let mut diag = vec![Diagnostics::default(); nf];
    let mut write_output = |solver: &Solver,
                            d: &crate::analysis::Derived,
                            prof: &mut std::io::BufWriter<std::fs::File>,
                            series: &mut Series|
     -> anyhow::Result<()> {
        let t = solver.time;
        let lb = profiles::line_bins(&line_pts, &solver.sample(&line_pts), force_x);
        profiles::write_line(&mut line, t, &lb)?;
        line.flush()?;
        last_line = lb;
        let bins = profiles::bin(
            half,
            solver.geom.spacing,
            &solver.x,
            &solver.v,
            &solver.sigma,
            &solver.rho,
        );
        let ex_bins = exact.map(|e| e.velocity(&bins.iter().map(|b| b.y).collect::<Vec<_>>(), t));
        profiles::write(prof, t, &bins, ex_bins.as_deref())?;
        prof.flush()?;
        if let Some(e) = exact.filter(|_| t > 0.0) {
            let ys: Vec<Real> = solver.x.iter().map(|x| x.y).collect();
            let ev = e.velocity(&ys, t);
            let (mut num, mut den) = (0.0, 0.0);
            for (u, ue) in solver.v.iter().zip(&ev) {
                num += (u.x - ue) * (u.x - ue);
                den += ue * ue;
            }
            l2_num += num;
            l2_den += den;
            l2_final = Some((num / den).sqrt());
        }
        series.write(t, &solver.x, fields(solver, d, micro))
    };
    coupling.diagnostics(&mut diag)?;
    let derived = crate::analysis::derive(&solver, &diag, tau_d, force_x);
    write_output(&solver, &derived, &mut prof, &mut series)?;

    let steps = cfg.steps();
    let mut analysis = cfg.window().map(|w| {
        let interval = cfg
            .raw
            .analysis
            .sample_interval
            .unwrap_or(cfg.raw.time.output_interval);
        crate::analysis::Analysis::new(cfg, w, interval)
    });
    let interval = cfg.raw.time.output_interval;
    let mut next_out = interval;
    let every = (steps / 2000).max(1);
    let mut centre: Vec<(Real, Real, Real, Real)> = vec![(0.0, 0.0, 0.5 * cfg.spacing, 0.0)];
    let mut momentum: Vec<(Real, Real)> = vec![(0.0, 0.0)];
    let (mut dmax, mut dsq, mut fallbacks) = (0.0 as Real, 0.0, 0u64);
    let mut min_distance = Real::INFINITY;
    let mut progress = Progress::new(steps, show_bar);
    let start = Instant::now();
    for _ in 0..steps {
        let info = match solver.step(coupling.as_mut()) {
            Ok(i) => i,
            Err(e) => {
                progress.finish();
                log.line(&format!("stopped: {e}"));
                coupling.shutdown().ok();
                return Err(anyhow::Error::new(e).context(format!("run {} stopped", cfg.name())));
            }
        };
        dmax = dmax.max(info.density_max);
        dsq += info.density_rms * info.density_rms;
        fallbacks += info.fallbacks as u64;
        min_distance = min_distance.min(info.min_distance);
        if solver.step.is_multiple_of(every) || solver.step == steps {
            let (v, y) = centreline_mean(&solver);
            let q =
                profiles::flow_rate((0..nf).map(|i| solver.volume(i)), &solver.v, solver.geom.lx);
            centre.push((solver.time, v, y, q));
            momentum.push((
                solver.time,
                solver.mass * solver.v.iter().map(|u| u.x).sum::<Real>(),
            ));
        }
        if solver.time >= next_out - 0.5 * cfg.dt || solver.step == steps {
            coupling.diagnostics(&mut diag)?;
            let derived = crate::analysis::derive(&solver, &diag, tau_d, force_x);
            write_output(&solver, &derived, &mut prof, &mut series)?;
            while next_out <= solver.time + 0.5 * cfg.dt {
                next_out += interval;
            }
        }
        if let Some(a) = analysis.as_mut().filter(|a| a.due(solver.time, cfg.dt)) {
            coupling.diagnostics(&mut diag)?;
            let derived = crate::analysis::derive(&solver, &diag, tau_d, force_x);
            let q =
                profiles::flow_rate((0..nf).map(|i| solver.volume(i)), &solver.v, solver.geom.lx);
            a.sample(&solver, &derived, q);
        }
        progress.update(solver.step, solver.time, &mut log);
    }
    progress.finish();
    let wall = start.elapsed().as_secs_f64();
    coupling.shutdown()?;

    // Centreline series and overshoot.
    let y_c = centre.iter().skip(1).map(|c| c.2).sum::<Real>() / (centre.len() - 1).max(1) as Real;
    let mut cl = std::io::BufWriter::new(std::fs::File::create(out.join("centreline.csv"))?);
    writeln!(cl, "time,vx,vx_exact,flow_rate")?;
    for &(t, v, _, q) in &centre {
        let ex = exact
            .map(|e| format!("{:.9e}", e.velocity(&[y_c], t)[0]))
            .unwrap_or_default();
        writeln!(cl, "{t:.9e},{v:.9e},{ex},{q:.9e}")?;
    }
    cl.flush()?;
    let overshoot = exact.and_then(|e| {
        let (et, ev) = e.first_peak(y_c, cfg.raw.time.end)?;
        let (st, sv) = first_peak(&centre)?;
        Some(Overshoot {
            peak_time: st,
            peak_value: sv,
            exact_peak_time: et,
            exact_peak_value: ev,
            time_error: ((st - et) / et).abs(),
            value_error: ((sv - ev) / ev).abs(),
        })
    });

    let (probes, extremes, flow_avg, samples) = match &analysis {
        Some(a) => {
            let (t, e) = a.write(out)?;
            (t, e, Some(crate::analysis::mean_se(&a.flow)), a.samples)
        }
        None => (Vec::new(), Vec::new(), None, 0),
    };
    let chains = match &cfg.raw.model {
        ModelParams::SlipLink(p) => p.chains,
        ModelParams::HookeanDumbbell(p) => p.chains,
        _ => 0,
    };
    // Momentum balance: the rate of change of the total x-momentum over the last 10 % of
    // the run (least-squares slope) relative to the body force on the fluid, M F/C1 in
    // these units. 0 when the walls carry the whole body force (steady), 1 for free fall.
    let body = solver.mass * nf as Real * cfg.raw.physics.force[0] / cfg.raw.physics.c1;
    let momentum_imbalance = (body != 0.0).then(|| {
        let t_end = solver.time;
        let tail: Vec<(Real, Real)> = momentum
            .iter()
            .copied()
            .filter(|m| m.0 >= 0.9 * t_end)
            .collect();
        let n = tail.len() as Real;
        if n < 2.0 {
            return Real::NAN;
        }
        let (mt, mp) = (
            tail.iter().map(|m| m.0).sum::<Real>() / n,
            tail.iter().map(|m| m.1).sum::<Real>() / n,
        );
        let num: Real = tail.iter().map(|m| (m.0 - mt) * (m.1 - mp)).sum();
        let den: Real = tail.iter().map(|m| (m.0 - mt).powi(2)).sum();
        (num / den) / body
    });
    let summary = Summary {
        scene: cfg.name().to_string(),
        model: coupling.model().to_string(),
        coupling: coupling.describe(),
        steps: solver.step,
        time: solver.time,
        dt: cfg.dt,
        wall_seconds: wall,
        particles: nf,
        wall_particles: solver.geom.wall.len(),
        particle_steps_per_second: (nf as Real * solver.step as Real) / wall,
        density_fluctuation_max: dmax,
        density_fluctuation_rms: (dsq / solver.step.max(1) as Real).sqrt(),
        msph_fallbacks: fallbacks,
        min_particle_distance: min_distance,
        step_limits: cfg.limits,
        eta0_p,
        tau_d,
        analytic_case: cfg.raw.analysis.analytic.name().to_string(),
        l2_error: exact.map(|_| (l2_num / l2_den).sqrt()),
        l2_error_final: l2_final,
        steady_max_exact: exact.map(|e| e.steady_max()),
        flow_rate: centre.last().map(|c| c.3).unwrap_or(0.0),
        flow_rate_avg: flow_avg,
        average_window: cfg.window(),
        average_samples: samples,
        probes,
        extremes,
        chains_per_particle: chains,
        momentum_imbalance,
        mean_density: solver.rho.iter().sum::<Real>() / nf as Real,
        chain_steps_per_second: (chains as Real * nf as Real * solver.step as Real) / wall,
        centreline_max: last_line
            .iter()
            .map(|b| b.vx)
            .fold(Real::NEG_INFINITY, Real::max),
        centreline_asymmetry: profiles::asymmetry(&last_line),
        overshoot,
        provenance: Provenance::of(cfg),
    };
    std::fs::write(
        out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    if analysis.is_some() && cfg.raw.geometry.kind == GeometryKind::Contraction {
        match crate::figures::plot(out, None) {
            Ok(files) => log.line(&format!(
                "{} figures in {}",
                files.len(),
                out.join("figures").display()
            )),
            Err(e) => log.line(&format!("figures not drawn: {e:#}")),
        }
    }
    log.line(&format!(
        "done: {} steps in {wall:.2} s ({:.3} M particle-steps/s), max |ρ−1| = {:.3e}{}",
        solver.step,
        summary.particle_steps_per_second / 1e6,
        dmax,
        summary
            .l2_error
            .map(|e| format!(", l2 error {e:.4}"))
            .unwrap_or_default()
    ));
    Ok(summary)
}

/// First maximum of a sampled series that stays a maximum over the next few samples
/// (robust to step-to-step noise), refined by a parabola through its neighbours.
fn first_peak(series: &[(Real, Real, Real, Real)]) -> Option<(Real, Real)> {
    let w = 8;
    let n = series.len();
    let i = (1..n.saturating_sub(w)).find(|&i| {
        let u = series[i].1;
        u >= series[i - 1].1 && (i + 1..=i + w).all(|j| series[j].1 <= u)
    })?;
    let (a, b, c) = (series[i - 1].1, series[i].1, series[i + 1].1);
    let (t0, t1) = (series[i - 1].0, series[i].0);
    let denom = a - 2.0 * b + c;
    if denom.abs() < 1e-300 {
        return Some((series[i].0, b));
    }
    let off = 0.5 * (a - c) / denom;
    Some((series[i].0 + off * (t1 - t0), b - 0.25 * (a - c) * off))
}
