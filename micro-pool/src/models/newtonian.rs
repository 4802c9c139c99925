//! Newtonian micro model: σ(p) = η0(p) (κ + κᵀ); no micro state.
//! A Newtonian scene needs no workers: the macro solver evaluates it in-process.

use super::positive;
use crate::ipc::kappa_from_words;
use crate::math::{Mat3, Real};
use crate::model::{
    MicroError, MicroModel, ModelState, RelaxationTimes, StatePayload, StepCtx, WireAdvance,
    check_shapes, check_wire_shapes, wire_stress,
};
use protocol::{Diagnostics, KappaWord, ModelKind, Stress};
use serde::{Deserialize, Serialize};
use std::mem::MaybeUninit;

/// Newtonian parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct NewtonianParams {
    /// Viscosity η0(p) (σe τe), > 0. The macro flow does not depend on it (SPEC §2).
    #[serde(default = "one")]
    pub eta0: Real,
}

fn one() -> Real {
    1.0
}

impl Default for NewtonianParams {
    fn default() -> Self {
        NewtonianParams { eta0: 1.0 }
    }
}

impl NewtonianParams {
    /// Range checks.
    pub fn validate(&self) -> Result<(), MicroError> {
        positive("eta0", self.eta0)
    }
}

/// The Newtonian model over a particle range.
pub struct Newtonian {
    params: NewtonianParams,
    first: usize,
    count: usize,
    last: Vec<Mat3>,
}

impl Newtonian {
    /// A Newtonian model for particles `first .. first + count`.
    pub fn new(params: NewtonianParams, first: usize, count: usize) -> Self {
        Newtonian {
            params,
            first,
            count,
            last: vec![Mat3::zeros(); count],
        }
    }
}

impl Newtonian {
    /// σ = η0 (κ + κᵀ) of one particle; κ must be finite.
    fn stress_of(&self, particle: usize, step: u64, k: &Mat3) -> Result<Mat3, MicroError> {
        if !k.iter().all(|x| x.is_finite()) {
            return Err(MicroError::NonFinite {
                model: ModelKind::Newtonian,
                particle,
                step,
                what: "κ",
            });
        }
        Ok((k + k.transpose()) * self.params.eta0)
    }
}

impl MicroModel for Newtonian {
    fn kind(&self) -> ModelKind {
        ModelKind::Newtonian
    }
    fn first(&self) -> usize {
        self.first
    }
    fn count(&self) -> usize {
        self.count
    }
    fn advance(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
    ) -> Result<(), MicroError> {
        check_shapes(self.count, kappa, sigma)?;
        for (p, (k, s)) in kappa.iter().zip(sigma.iter_mut()).enumerate() {
            *s = self.stress_of(self.first + p, ctx.step, k)?;
        }
        self.last.copy_from_slice(sigma);
        Ok(())
    }
    fn wire(&mut self) -> Option<&mut dyn WireAdvance> {
        Some(self)
    }
    fn eta0(&self) -> Real {
        self.params.eta0
    }
    fn relaxation_times(&self) -> RelaxationTimes {
        RelaxationTimes {
            tau_d: 0.0,
            tau_r: 0.0,
        }
    }
    fn stress(&self, sigma: &mut [Mat3]) {
        sigma[..self.count].copy_from_slice(&self.last);
    }
    fn diagnostics(&self, out: &mut [Diagnostics]) {
        out.iter_mut()
            .take(self.count)
            .for_each(|d| *d = Diagnostics::default());
    }
    fn export_state(&self) -> ModelState {
        ModelState {
            model: ModelKind::Newtonian,
            first: self.first,
            count: self.count,
            payload: StatePayload::None,
        }
    }
    fn export_neutral(&self) -> ModelState {
        self.export_state()
    }
    fn import_state(&mut self, state: &ModelState) -> Result<(), MicroError> {
        if state.count != self.count {
            return Err(MicroError::Import(format!(
                "state holds {} particles, model {}",
                state.count, self.count
            )));
        }
        Ok(())
    }
}

// SAFETY: on Ok, the loop of `advance_wire` ran over every particle (the slices have the
// lengths check_wire_shapes checked, so the zip covers all of `sigma`) and wrote each σ(p).
unsafe impl WireAdvance for Newtonian {
    fn advance_wire(
        &mut self,
        ctx: &StepCtx,
        kappa: &[KappaWord],
        dim: usize,
        sigma: &mut [MaybeUninit<Stress>],
    ) -> Result<(), MicroError> {
        check_wire_shapes(self.count, kappa, dim, sigma)?;
        for (p, (w, s)) in kappa
            .chunks_exact(dim * dim)
            .zip(sigma.iter_mut())
            .enumerate()
        {
            let particle = self.first + p;
            let m = self.stress_of(particle, ctx.step, &kappa_from_words(w, dim))?;
            s.write(wire_stress(ModelKind::Newtonian, particle, ctx.step, &m)?);
            self.last[p] = m;
        }
        Ok(())
    }
}
