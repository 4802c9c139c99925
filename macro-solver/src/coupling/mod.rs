//! Coupling backends: how the macro solver gets σ(p) for its fluid particles.
//!
//! One trait, two transports: [`InProcess`] runs the micro model in this process
//! (tests, bulk rheology, `--workers 0`, Newtonian scenes); the iceoryx2 pool runs it in
//! micro-worker processes. The solver only sees [`Coupling`].

pub mod iceoryx;
mod inprocess;
mod multirate;
pub mod synthetic;

pub use iceoryx::{IceoryxPool, PoolOptions, WorkerInfo, WorkerSource};
pub use inprocess::InProcess;
pub use multirate::MultiRate;

use micro_pool::handover::Written;
use micro_pool::math::{Mat3, Real};
use micro_pool::{Diagnostics, MicroError, ModelKind, RelaxationTimes, StepCtx};
use protocol::{ErrorCode, KappaWord, StatePlace};
use std::mem::MaybeUninit;
use std::path::Path;

/// Errors of a coupling backend.
#[derive(Debug, thiserror::Error)]
pub enum CouplingError {
    /// The micro model stopped (non-finite values, lost positive definiteness, ...).
    #[error(transparent)]
    Micro(#[from] MicroError),
    /// A transport failure (a reply for the wrong step, a file that cannot be written,
    /// ...): not cured by a restart.
    #[error("{0}")]
    Transport(String),
    /// A worker's own error (its Error message): `code` says what failed there (its
    /// model, by the `MicroError` variant, or its transport, files, protocol), `message`
    /// is the worker's text with the worker and step it came from. Not cured by a restart.
    #[error("{message}")]
    Worker {
        /// What failed, as the worker sent it.
        code: ErrorCode,
        /// The human-readable message.
        message: String,
    },
    /// A worker process died, left, or stopped answering: the run can roll back to its
    /// last checkpoint with fresh workers.
    #[error("{0}")]
    WorkerLost(Lost),
}

/// How a worker was lost, as a run records it (RUN_DIR/events.jsonl) and decides on it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LostHow {
    /// The process exited with this code.
    Exited(i32),
    /// The process was killed by this signal.
    Signal(i32),
    /// Its iceoryx2 node is dead or left the run while the process (if ours) is gone.
    NodeGone,
    /// No reply within `coupling.step-timeout`.
    Timeout,
    /// A message reached fewer workers than the pool has.
    Undelivered,
}

/// A lost worker (or workers): how, which (index and pid), and the message for the log.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Lost {
    /// How it was lost.
    pub how: LostHow,
    /// (worker index, pid) of each worker concerned; empty when the pool cannot tell.
    pub workers: Vec<(usize, u32)>,
    /// The human-readable account.
    pub message: String,
}

impl std::fmt::Display for Lost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// Where a coupling's micro state starts from: the state files of `place` at (`step`,
/// `epoch`) in the run directory (`protocol::state_dir`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Restore {
    /// Checkpoint or handover.
    pub place: StatePlace,
    /// Step of the state (the next step to run).
    pub step: u64,
    /// Epoch of the state files.
    pub epoch: u32,
}

/// κ must be finite before any particle is advanced: a refused step leaves the micro
/// state as it was (no particle half a step ahead), so the run can stop cleanly.
pub fn check_kappa(model: ModelKind, step: u64, kappa: &[Mat3]) -> Result<(), CouplingError> {
    match kappa.iter().position(|k| !k.iter().all(|x| x.is_finite())) {
        None => Ok(()),
        Some(particle) => Err(CouplingError::Micro(MicroError::NonFinite {
            model,
            particle,
            step,
            what: "κ",
        })),
    }
}

/// A source of polymer stress for every fluid particle.
pub trait Coupling {
    /// The micro model behind it.
    fn model(&self) -> ModelKind;

    /// η0(p) of that model (σe τe), for the stress scaling of SPEC §2, eq 12.
    fn eta0(&self) -> Real;

    /// Its relaxation times (τd for the Wi fields).
    fn relaxation_times(&self) -> RelaxationTimes;

    /// Advance every fluid particle's micro state over [t_n, t_n + Δt] under κ_n and
    /// write σ(p)_{n+1} (σe, relative to equilibrium), running `overlap` while the micro
    /// side computes: the macro work of the step that needs no σ(p) (the viscous
    /// Laplacian). A transport that waits for other processes sends κ, runs `overlap`,
    /// then waits, so the workers' wake-up and compute hide behind it; an in-process one
    /// runs it first. Either way the numbers are those of `overlap(); step(..)`. Slices
    /// hold all fluid particles in index order.
    fn step_overlapped(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
    ) -> Result<(), CouplingError>;

    /// A slice of `4 ·` particles words where the solver may write κ_n of the coming step
    /// as it computes it, in the wire's 2×2 row-major blocks (κ_xx, κ_xy, κ_yx, κ_yy per
    /// particle: a planar κ, whose z row and column are +0.0); it then calls
    /// [`Self::step_overlapped_wired`] instead of [`Self::step_overlapped`]. A transport
    /// through shared memory hands out its loaned κ sample, so κ is written once, while the
    /// solver computes it, instead of copied into the sample afterwards; `None` (the
    /// default, and every in-process backend): the solver does not write it.
    fn kappa_wire(&mut self) -> Result<Option<&mut [MaybeUninit<KappaWord>]>, CouplingError> {
        Ok(None)
    }

    /// [`Self::step_overlapped`] after the solver wrote the 2×2 blocks of `kappa` (planar)
    /// into every element of the slice [`Self::kappa_wire`] gave it.
    ///
    /// # Safety
    /// Every element of the slice the last `kappa_wire` call returned must have been
    /// written since (the sample is sent as it is; an element left uninitialised would be
    /// read by the workers).
    unsafe fn step_overlapped_wired(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
    ) -> Result<(), CouplingError> {
        self.step_overlapped(ctx, kappa, sigma, overlap)
    }

    /// [`Self::step_overlapped`] with nothing to overlap.
    fn step(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
    ) -> Result<(), CouplingError> {
        self.step_overlapped(ctx, kappa, sigma, &mut || {})
    }

    /// Molecular diagnostics of every fluid particle (on output steps).
    fn diagnostics(&mut self, out: &mut [Diagnostics]) -> Result<(), CouplingError>;

    /// A human-readable description for the log (backend, workers, ranges).
    fn describe(&self) -> String;

    /// Write the state of every particle range into the partial state directory of
    /// `place` at (`step`, `epoch`) in `run_dir` (`protocol::partial_dir` of
    /// `protocol::state_dir`, which must exist): the native state, or the model-neutral
    /// summary when `neutral`. Returns what each file holds.
    fn save_state(
        &mut self,
        run_dir: &Path,
        place: StatePlace,
        step: u64,
        epoch: u32,
        neutral: bool,
    ) -> Result<Vec<Written>, CouplingError>;

    /// The worker processes, in range order (none in-process).
    fn workers(&self) -> Vec<WorkerInfo> {
        Vec::new()
    }

    /// Things worth a log line that happened since the last call (a refused worker).
    fn notes(&mut self) -> Vec<String> {
        Vec::new()
    }

    /// What the coupling keeps on the macro side between steps (multi-rate: the κ sum of
    /// the window and the held σ(p)), encoded, for checkpoints and handovers; `None` when
    /// it keeps nothing.
    fn macro_side(&self) -> Option<Vec<u8>> {
        None
    }

    /// Take back what [`Self::macro_side`] gave (from a checkpoint or the coupling
    /// before a swap or resize).
    fn set_macro_side(&mut self, _bytes: &[u8]) -> Result<(), CouplingError> {
        Ok(())
    }

    /// Stop the backend (workers exit); called once at the end of a run.
    fn shutdown(&mut self) -> Result<(), CouplingError> {
        Ok(())
    }
}

/// A line writer of the run's log.
pub type WaitLog = Box<dyn Fn(&str) + Send>;

/// Where a coupling reports a long wait for its workers: the log of the run this process
/// drives (set by the run, cleared when it ends).
static WAIT_LOG: std::sync::Mutex<Option<WaitLog>> = std::sync::Mutex::new(None);

/// Sets the log that long waits for workers are reported to, until the guard drops.
pub fn install_wait_log(sink: Option<WaitLog>) -> WaitLogGuard {
    *WAIT_LOG.lock().unwrap_or_else(|p| p.into_inner()) = sink;
    WaitLogGuard(())
}

/// Clears the wait log of [`install_wait_log`] when dropped.
#[derive(Debug)]
pub struct WaitLogGuard(());

impl Drop for WaitLogGuard {
    fn drop(&mut self) {
        *WAIT_LOG.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }
}

/// Reports a long wait for workers to the run's log (nowhere when no run set one).
pub(crate) fn report_wait(msg: &str) {
    if let Some(line) = WAIT_LOG.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
        line(msg);
    }
}
