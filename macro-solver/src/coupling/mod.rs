//! Coupling backends: how the macro solver gets σ(p) for its fluid particles.
//!
//! One trait, two transports: [`InProcess`] runs the micro model in this process
//! (tests, bulk rheology, `--workers 0`, Newtonian scenes); the iceoryx2 pool runs it in
//! micro-worker processes. The solver only sees [`Coupling`].

pub mod iceoryx;
mod inprocess;
mod multirate;

pub use iceoryx::{IceoryxPool, PoolOptions, WorkerSource};
pub use inprocess::InProcess;
pub use multirate::MultiRate;

use micro_pool::math::{Mat3, Real};
use micro_pool::{Diagnostics, MicroError, ModelKind, RelaxationTimes, StepCtx};

/// Errors of a coupling backend.
#[derive(Debug, thiserror::Error)]
pub enum CouplingError {
    /// The micro model stopped (non-finite values, lost positive definiteness, ...).
    #[error(transparent)]
    Micro(#[from] MicroError),
    /// A transport failure (a worker died, a reply for the wrong step, a timeout, ...).
    #[error("{0}")]
    Transport(String),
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
    /// write σ(p)_{n+1} (σe, relative to equilibrium). Slices hold all fluid particles in
    /// index order.
    fn step(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
    ) -> Result<(), CouplingError>;

    /// Molecular diagnostics of every fluid particle (on output steps).
    fn diagnostics(&mut self, out: &mut [Diagnostics]) -> Result<(), CouplingError>;

    /// A human-readable description for the log (backend, workers, ranges).
    fn describe(&self) -> String;

    /// Stop the backend (workers exit); called once at the end of a run.
    fn shutdown(&mut self) -> Result<(), CouplingError> {
        Ok(())
    }
}
