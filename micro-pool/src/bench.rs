//! `mss bench micro`: time per chain-step of the slip-link model on a working set of K
//! particles × Np chains, single-threaded and on all threads.
//!
//! The K ensembles are copies of one ensemble equilibrated for `t_equil` (each particle
//! then draws its own random stream, so they decorrelate), which gives the working set
//! the memory layout and Z statistics of a run without equilibrating every particle.

use crate::math::{Mat3, Real};
use crate::model::{MicroModel, StepCtx};
use crate::models::slip_link::{SlipLink, SlipLinkParams};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// What to time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MicroBench {
    /// Model parameters.
    pub params: SlipLinkParams,
    /// Particles K.
    pub particles: usize,
    /// Shear rate γ̇ τe (0: equilibrium).
    pub shear: Real,
    /// Time step (τe).
    pub dt: Real,
    /// Steps per timed repeat.
    pub steps: usize,
    /// Timed repeats (the median is reported).
    pub repeats: usize,
    /// Equilibration of the template ensemble (τe, at Δt = 0.05).
    pub t_equil: Real,
    /// Threads for the parallel timing (0: rayon's default).
    pub threads: usize,
}

/// What it measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MicroBenchResult {
    /// The run.
    pub bench: MicroBench,
    /// Threads of the parallel timing.
    pub threads: usize,
    /// Median ns per chain-step, one thread.
    pub ns_single: Real,
    /// Every repeat, one thread.
    pub ns_single_all: Vec<Real>,
    /// Median ns per chain-step (wall time / chain-steps), all threads.
    pub ns_parallel: Real,
    /// Every repeat, all threads.
    pub ns_parallel_all: Vec<Real>,
    /// ns_single / ns_parallel.
    pub speedup: Real,
    /// Median CPU ns per chain-step on one thread (excludes waiting for a core).
    pub cpu_single: Real,
    /// Median CPU ns per chain-step summed over all threads of the parallel timing.
    pub cpu_parallel: Real,
    /// Heap bytes of the state per chain.
    pub bytes_per_chain: Real,
    /// Mean slip-links per chain of the working set at the end.
    pub z_mean: Real,
}

/// CPU time of this process so far (ns, all threads, from /proc/self/task/*/schedstat;
/// NaN where that is not available). Unlike wall time it does not count the time the
/// threads wait for a core on a shared machine.
pub fn cpu_ns() -> Real {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return Real::NAN;
    };
    let mut total = 0.0;
    for t in dir.flatten() {
        let Ok(s) = std::fs::read_to_string(t.path().join("schedstat")) else {
            return Real::NAN;
        };
        match s
            .split_whitespace()
            .next()
            .and_then(|x| x.parse::<Real>().ok())
        {
            Some(v) => total += v,
            None => return Real::NAN,
        }
    }
    total
}

fn median(v: &[Real]) -> Real {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n == 0 {
        Real::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Builds the working set: one equilibrated ensemble copied into `particles`.
pub fn working_set(
    params: &SlipLinkParams,
    particles: usize,
    t_equil: Real,
    seed: u64,
) -> SlipLink {
    let mut one = SlipLink::new(params.clone(), 0, 1, seed);
    let dt = 0.05;
    let mut s = [Mat3::zeros()];
    for step in 0..(t_equil / dt).round() as u64 {
        let ctx = StepCtx {
            step,
            time: step as Real * dt,
            dt,
            seed,
        };
        one.advance(&ctx, &[Mat3::zeros()], &mut s)
            .expect("equilibration step");
    }
    let template = one.ensembles()[0].clone();
    let mut all = SlipLink::new_empty(params.clone(), 0, seed);
    all.set_ensembles(vec![template; particles]);
    all
}

/// Runs the benchmark.
pub fn micro(b: &MicroBench, mut log: impl FnMut(&str)) -> MicroBenchResult {
    let mut model = working_set(&b.params, b.particles, b.t_equil, 1);
    let mut kappa = vec![Mat3::zeros(); b.particles];
    for k in kappa.iter_mut() {
        k[(0, 1)] = b.shear;
    }
    let mut sigma = vec![Mat3::zeros(); b.particles];
    let chain_steps = (b.steps * b.particles * b.params.chains) as Real;
    let mut step = 0u64;
    let mut time_it = |model: &mut SlipLink, pool: &rayon::ThreadPool| -> (Real, Real) {
        pool.install(|| {
            let c0 = cpu_ns();
            let t0 = Instant::now();
            for _ in 0..b.steps {
                let ctx = StepCtx {
                    step,
                    time: step as Real * b.dt,
                    dt: b.dt,
                    seed: 1,
                };
                model.advance(&ctx, &kappa, &mut sigma).expect("bench step");
                step += 1;
            }
            (
                t0.elapsed().as_secs_f64() * 1e9 / chain_steps,
                (cpu_ns() - c0) / chain_steps,
            )
        })
    };
    let single = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let par = rayon::ThreadPoolBuilder::new()
        .num_threads(b.threads)
        .build()
        .expect("pool");
    let threads = par.current_num_threads();
    // Warm-up (first touch of the pages, the flow's first rebase).
    time_it(&mut model, &par);
    let (mut s1, mut sp, mut c1, mut cp) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for r in 0..b.repeats {
        let (w, c) = time_it(&mut model, &single);
        s1.push(w);
        c1.push(c);
        let (w, c) = time_it(&mut model, &par);
        sp.push(w);
        cp.push(c);
        log(&format!(
            "repeat {}: {:.2} ns/chain-step on 1 thread (CPU {:.2}), {:.2} wall on {threads} (CPU {:.2})",
            r + 1,
            s1[r],
            c1[r],
            sp[r],
            cp[r]
        ));
    }
    let z_mean = model
        .ensembles()
        .iter()
        .map(|e| (0..e.chains()).map(|c| e.links(c) as Real).sum::<Real>() / e.chains() as Real)
        .sum::<Real>()
        / b.particles as Real;
    let (ns_single, ns_parallel) = (median(&s1), median(&sp));
    MicroBenchResult {
        bench: b.clone(),
        threads,
        ns_single,
        ns_single_all: s1,
        ns_parallel,
        ns_parallel_all: sp,
        speedup: ns_single / ns_parallel,
        cpu_single: median(&c1),
        cpu_parallel: median(&cp),
        bytes_per_chain: model.bytes_per_chain(),
        z_mean,
    }
}
