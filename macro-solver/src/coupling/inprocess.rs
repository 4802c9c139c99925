//! In-process coupling: the micro model runs in this process, parallel over particles.

use super::{Coupling, CouplingError};
use micro_pool::math::{Mat3, Real};
use micro_pool::{Diagnostics, MicroModel, ModelKind, ModelParams, RelaxationTimes, StepCtx};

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
    fn step(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
    ) -> Result<(), CouplingError> {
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
}
