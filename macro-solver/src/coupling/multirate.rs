//! Multi-rate coupling (DESIGN.md, "Multi-rate"): the micro side advances once every k
//! macro steps, over kΔt, under κ averaged over the last k macro steps, in m substeps of
//! kΔt/m; σ(p) is held between updates.
//!
//! Why it is sound: the macro Δt is set by the artificial sound speed (Δt = 0.005 τe at
//! c = 50 b/τe), while the micro dynamics is set by τe, τR = 49 τe and τd ≈ 250 τe, and the
//! flow changes κ on the time a particle takes to cross the contraction (≫ 1 τe). The
//! slip-link equilibrium statistics are the same at Δt = 0.005 and 0.05 (SPEC §3.1).
//! What it costs: σ(p) lags the flow by up to kΔt, and κ is smoothed over kΔt.
//!
//! Determinism: the micro step counter passed on is n/k·m + j (macro step n at the start of
//! the window, substep j), so random streams stay keyed on (seed, particle, micro step),
//! independent of the worker split.

use super::{Coupling, CouplingError, WorkerInfo};
use micro_pool::handover::Written;
use micro_pool::math::{Mat3, Real};
use micro_pool::{Diagnostics, ModelKind, RelaxationTimes, StepCtx};
use protocol::StatePlace;
use std::path::Path;

/// A coupling that calls its inner coupling every `every` macro steps.
pub struct MultiRate {
    inner: Box<dyn Coupling>,
    every: u64,
    substeps: u64,
    sum: Vec<Mat3>,
    count: u64,
    held: Vec<Mat3>,
}

impl MultiRate {
    /// Wrap `inner`: micro update every `every` macro steps in `substeps` substeps.
    pub fn new(inner: Box<dyn Coupling>, every: u64, substeps: u64, particles: usize) -> Self {
        MultiRate {
            inner,
            every: every.max(1),
            substeps: substeps.max(1),
            sum: vec![Mat3::zeros(); particles],
            count: 0,
            held: vec![Mat3::zeros(); particles],
        }
    }
}

impl Coupling for MultiRate {
    fn model(&self) -> ModelKind {
        self.inner.model()
    }
    fn eta0(&self) -> Real {
        self.inner.eta0()
    }
    fn relaxation_times(&self) -> RelaxationTimes {
        self.inner.relaxation_times()
    }
    fn step_overlapped(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
    ) -> Result<(), CouplingError> {
        for (s, k) in self.sum.iter_mut().zip(kappa) {
            *s += k;
        }
        self.count += 1;
        if ctx.step.is_multiple_of(self.every) {
            // κ averaged over the steps since the last update (just κ_0 at the start).
            let n = self.count as Real;
            let avg: Vec<Mat3> = self.sum.iter().map(|s| s / n).collect();
            self.sum.iter_mut().for_each(|s| *s = Mat3::zeros());
            self.count = 0;
            let dt = ctx.dt * self.every as Real / self.substeps as Real;
            let first = ctx.step / self.every * self.substeps;
            // The macro work overlaps the first substep's exchange.
            let mut pending = Some(overlap);
            for j in 0..self.substeps {
                let sub = StepCtx {
                    step: first + j,
                    time: ctx.time + j as Real * dt,
                    dt,
                    seed: ctx.seed,
                };
                match pending.take() {
                    Some(o) => self.inner.step_overlapped(&sub, &avg, &mut self.held, o)?,
                    None => self.inner.step(&sub, &avg, &mut self.held)?,
                }
            }
        } else {
            overlap();
        }
        sigma.copy_from_slice(&self.held);
        Ok(())
    }
    fn diagnostics(&mut self, out: &mut [Diagnostics]) -> Result<(), CouplingError> {
        self.inner.diagnostics(out)
    }
    fn describe(&self) -> String {
        format!(
            "{}; micro every {} macro steps in {} substep(s)",
            self.inner.describe(),
            self.every,
            self.substeps
        )
    }
    fn shutdown(&mut self) -> Result<(), CouplingError> {
        self.inner.shutdown()
    }
    fn save_state(
        &mut self,
        run_dir: &Path,
        place: StatePlace,
        step: u64,
        epoch: u32,
        neutral: bool,
    ) -> Result<Vec<Written>, CouplingError> {
        self.inner.save_state(run_dir, place, step, epoch, neutral)
    }
    fn workers(&self) -> Vec<WorkerInfo> {
        self.inner.workers()
    }
    fn notes(&mut self) -> Vec<String> {
        self.inner.notes()
    }
    // A window may be open at a step boundary: its κ sum and count, and the σ(p) held
    // since the last update, go into checkpoints so a resumed run continues bit for bit.
    fn macro_side(&self) -> Option<Vec<u8>> {
        Some(
            micro_pool::state_file::encode(&(self.count, &self.sum, &self.held))
                .expect("multi-rate state encodes"),
        )
    }
    fn set_macro_side(&mut self, bytes: &[u8]) -> Result<(), CouplingError> {
        type State = (u64, Vec<Mat3>, Vec<Mat3>);
        let (count, sum, held): State = micro_pool::state_file::decode(bytes)
            .map_err(|e| CouplingError::Transport(format!("multi-rate state: {e}")))?;
        if sum.len() != self.sum.len() || held.len() != self.held.len() {
            return Err(CouplingError::Transport(format!(
                "multi-rate state of {} particles for a coupling of {}",
                sum.len(),
                self.sum.len()
            )));
        }
        (self.count, self.sum, self.held) = (count, sum, held);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coupling::InProcess;
    use micro_pool::ModelParams;
    use micro_pool::models::hookean_dumbbell::DumbbellParams;

    /// With constant κ and k substeps of Δt, one multi-rate update is exactly k plain
    /// steps (same micro step ids, so the same random numbers): σ held over window j
    /// equals the plain σ after step 5j + 4.
    #[test]
    fn window_of_k_substeps_equals_k_plain_steps() {
        let p = ModelParams::HookeanDumbbell(DumbbellParams {
            lambda: 1.0,
            g: 1.0,
            chains: 20,
        });
        let n = 3;
        let mut kap = vec![Mat3::zeros(); n];
        kap.iter_mut().for_each(|k| k[(0, 1)] = 0.7);
        let (mut plain, mut multi) = (
            InProcess::new(&p, n, 9).unwrap(),
            MultiRate::new(Box::new(InProcess::new(&p, n, 9).unwrap()), 5, 5, n),
        );
        let (mut sp, mut sm) = (vec![Mat3::zeros(); n], vec![Mat3::zeros(); n]);
        let mut plain_hist = Vec::new();
        let mut multi_hist = Vec::new();
        for step in 0..20u64 {
            let ctx = StepCtx {
                step,
                time: step as Real * 0.01,
                dt: 0.01,
                seed: 9,
            };
            plain.step(&ctx, &kap, &mut sp).unwrap();
            multi.step(&ctx, &kap, &mut sm).unwrap();
            plain_hist.push(sp.clone());
            multi_hist.push(sm.clone());
        }
        for (s, held) in multi_hist.iter().enumerate() {
            assert_eq!(held, &plain_hist[s / 5 * 5 + 4], "step {s}");
        }
    }
}
