//! Micro models for the two-scale melt simulation.
//!
//! Every model implements [`MicroModel`]: it advances the micro state of a contiguous
//! range of fluid particles by Δt under their velocity gradients κ and returns the
//! polymer stress σ(p) in σe units, relative to its equilibrium mean (SPEC §2). The same
//! code runs in-process (tests, bulk rheology, `--workers 0`) and inside micro workers.
#![warn(missing_docs)]

pub mod bench;
pub mod cancel;
pub mod handover;
pub mod ipc;
pub mod math;
pub mod model;
pub mod models;
pub mod rheo;
pub mod rng;
pub mod state_file;
pub mod worker;

pub use model::{MicroError, MicroModel, ModelState, RelaxationTimes, StatePayload, StepCtx};
pub use models::{ModelParams, build_model, restore_model};
pub use protocol::{Diagnostics, ModelKind};
