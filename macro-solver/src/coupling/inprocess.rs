//! In-process coupling: the micro model runs in this process, parallel over particles.

use super::{Coupling, CouplingError, Restore, check_kappa};
use micro_pool::handover::Written;
use micro_pool::math::{Mat3, Real};
use micro_pool::{Diagnostics, MicroModel, ModelKind, ModelParams, RelaxationTimes, StepCtx};
use protocol::StatePlace;
use std::path::Path;

/// The micro model of all fluid particles, held in this process.
pub struct InProcess {
    model: Box<dyn MicroModel>,
}

impl InProcess {
    /// Build the model for `count` fluid particles in equilibrium.
    pub fn new(params: &ModelParams, count: usize, seed: u64) -> Result<Self, CouplingError> {
        Ok(InProcess {
            model: micro_pool::build_model(params, 0, count, seed)?,
        })
    }

    /// Build the model for `count` fluid particles from the state files `from` in
    /// `run_dir` (written by any split of the particles, in-process or by workers).
    pub fn restore(
        params: &ModelParams,
        count: usize,
        seed: u64,
        run_dir: &Path,
        from: Restore,
    ) -> Result<Self, CouplingError> {
        let dir = protocol::state_dir(run_dir, from.place, from.step, from.epoch);
        let state = micro_pool::handover::read_range(&dir, 0, count, count, from.step, from.epoch)
            .map_err(|e| CouplingError::Transport(e.to_string()))?;
        Ok(InProcess {
            model: micro_pool::restore_model(params, 0, count, seed, &state)?,
        })
    }

    /// Wrap an existing model (it must hold all fluid particles).
    pub fn from_model(model: Box<dyn MicroModel>) -> Self {
        InProcess { model }
    }
}

impl Coupling for InProcess {
    fn model(&self) -> ModelKind {
        self.model.kind()
    }
    fn eta0(&self) -> Real {
        self.model.eta0()
    }
    fn relaxation_times(&self) -> RelaxationTimes {
        self.model.relaxation_times()
    }
    fn step_overlapped(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
    ) -> Result<(), CouplingError> {
        overlap();
        check_kappa(self.model.kind(), ctx.step, kappa)?;
        Ok(self.model.advance(ctx, kappa, sigma)?)
    }
    fn diagnostics(&mut self, out: &mut [Diagnostics]) -> Result<(), CouplingError> {
        self.model.diagnostics(out);
        Ok(())
    }
    fn describe(&self) -> String {
        format!(
            "in-process {} model, {} particles",
            self.model.kind(),
            self.model.count()
        )
    }
    fn save_state(
        &mut self,
        run_dir: &Path,
        place: StatePlace,
        step: u64,
        epoch: u32,
        neutral: bool,
    ) -> Result<Vec<Written>, CouplingError> {
        let state = if neutral {
            self.model.export_neutral()
        } else {
            self.model.export_state()
        };
        let dir = protocol::partial_dir(&protocol::state_dir(run_dir, place, step, epoch));
        let w = micro_pool::handover::write(&dir, &state, step, epoch)
            .map_err(|e| CouplingError::Transport(e.to_string()))?;
        Ok(vec![w])
    }
}
