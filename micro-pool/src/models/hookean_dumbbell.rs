//! Hookean dumbbell ensembles: a stochastic model whose mean obeys UCM exactly.
//! Öttinger, Stochastic Processes in Polymeric Fluids (1996) §4.1; Hulsen, van Heel &
//! van den Brule, JNNFM 70 (1997) 79 (Brownian configuration fields).
//! dQ = (κQ − Q/(2λ)) dt + λ^{-1/2} dW, ⟨QQ⟩eq = I, σ(p) = G (⟨QQ⟩ − I), η0 = G λ.
//!
//! Per step: Q ← exp(κΔt) Q (exact affine part), then the exact Ornstein–Uhlenbeck
//! update Q ← f Q + sqrt(1 − f²) ξ with f = e^{−Δt/(2λ)} and ξ ~ N(0, I). Random numbers
//! come from the (seed, particle, step) stream, so results do not depend on the split.

use super::positive;
use crate::math::{Mat3, Real, Vec3, deformation_step, sym_to_array};
use crate::model::{
    MicroError, MicroModel, ModelState, RelaxationTimes, StatePayload, StepCtx, check_shapes,
};
use crate::rng::{DOMAIN_INIT, DOMAIN_STEP, stream};
use protocol::{Diagnostics, ModelKind};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Dumbbell ensemble parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct DumbbellParams {
    /// Relaxation time λ (τe), > 0.
    pub lambda: Real,
    /// Modulus G (σe), > 0.
    #[serde(default = "one")]
    pub g: Real,
    /// Dumbbells per fluid particle, ≥ 1.
    pub chains: usize,
}

fn one() -> Real {
    1.0
}

impl DumbbellParams {
    /// Range checks.
    pub fn validate(&self) -> Result<(), MicroError> {
        positive("lambda", self.lambda)?;
        positive("g", self.g)?;
        if self.chains == 0 {
            return Err(MicroError::Param {
                key: "chains",
                value: "0".into(),
                allowed: "must be ≥ 1",
            });
        }
        Ok(())
    }
}

/// Dumbbell ensembles for a particle range.
pub struct HookeanDumbbell {
    params: DumbbellParams,
    first: usize,
    count: usize,
    seed: u64,
    q: Vec<Vec3>,
}

fn normal3(rng: &mut crate::rng::Stream) -> Vec3 {
    Vec3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

impl HookeanDumbbell {
    /// Equilibrium ensembles drawn from the (seed, particle) initial stream.
    pub fn new(params: DumbbellParams, first: usize, count: usize, seed: u64) -> Self {
        let n = params.chains;
        let mut q = vec![Vec3::zeros(); count * n];
        q.par_chunks_mut(n).enumerate().for_each(|(p, qs)| {
            let mut rng = stream(seed, DOMAIN_INIT, (first + p) as u64, 0);
            qs.iter_mut().for_each(|x| *x = normal3(&mut rng));
        });
        HookeanDumbbell {
            params,
            first,
            count,
            seed,
            q,
        }
    }

    fn conformation(qs: &[Vec3]) -> Mat3 {
        qs.iter().fold(Mat3::zeros(), |w, x| w + x * x.transpose()) / qs.len() as Real
    }
}

impl MicroModel for HookeanDumbbell {
    fn kind(&self) -> ModelKind {
        ModelKind::HookeanDumbbell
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
        let n = self.params.chains;
        let (first, g, seed) = (self.first, self.params.g, self.seed);
        let f = (-ctx.dt / (2.0 * self.params.lambda)).exp();
        let noise = (1.0 - f * f).sqrt();
        self.q
            .par_chunks_mut(n)
            .zip(kappa.par_iter().zip(sigma.par_iter_mut()))
            .enumerate()
            .try_for_each(|(p, (qs, (k, s)))| {
                let particle = first + p;
                if !k.iter().all(|x| x.is_finite()) {
                    return Err(MicroError::NonFinite {
                        model: ModelKind::HookeanDumbbell,
                        particle,
                        step: ctx.step,
                        what: "κ",
                    });
                }
                let e = deformation_step(k, ctx.dt);
                let mut rng = stream(seed, DOMAIN_STEP, particle as u64, ctx.step);
                for x in qs.iter_mut() {
                    *x = (e * *x) * f + normal3(&mut rng) * noise;
                }
                *s = (Self::conformation(qs) - Mat3::identity()) * g;
                Ok(())
            })
    }
    fn eta0(&self) -> Real {
        self.params.g * self.params.lambda
    }
    fn relaxation_times(&self) -> RelaxationTimes {
        RelaxationTimes {
            tau_d: self.params.lambda,
            tau_r: 0.0,
        }
    }
    fn stress(&self, sigma: &mut [Mat3]) {
        let n = self.params.chains;
        for (s, qs) in sigma.iter_mut().zip(self.q.chunks(n)) {
            *s = (Self::conformation(qs) - Mat3::identity()) * self.params.g;
        }
    }
    fn diagnostics(&self, out: &mut [Diagnostics]) {
        let n = self.params.chains;
        for (d, qs) in out.iter_mut().zip(self.q.chunks(n)) {
            *d = Diagnostics {
                w: sym_to_array(&Self::conformation(qs)),
                ..Diagnostics::default()
            };
        }
    }
    fn export_state(&self) -> ModelState {
        let flat: Vec<u8> = self
            .q
            .iter()
            .flat_map(|x| x.iter().flat_map(|c| c.to_le_bytes()))
            .collect();
        ModelState {
            model: ModelKind::HookeanDumbbell,
            first: self.first,
            count: self.count,
            payload: StatePayload::Native(flat),
        }
    }
    fn export_neutral(&self) -> ModelState {
        let n = self.params.chains;
        ModelState {
            model: ModelKind::HookeanDumbbell,
            first: self.first,
            count: self.count,
            payload: StatePayload::Neutral {
                modulus: self.params.g,
                conformation: self
                    .q
                    .chunks(n)
                    .map(|qs| sym_to_array(&Self::conformation(qs)))
                    .collect(),
            },
        }
    }
    fn import_state(&mut self, state: &ModelState) -> Result<(), MicroError> {
        if state.first != self.first || state.count != self.count {
            return Err(MicroError::Import(format!(
                "state holds particles {}..{}, model holds {}..{}",
                state.first,
                state.first + state.count,
                self.first,
                self.first + self.count
            )));
        }
        let n = self.params.chains;
        match (&state.payload, state.model) {
            // Equilibrium: the dumbbells drawn at construction.
            (StatePayload::None, _) => Ok(()),
            // The held (equilibrium) dumbbells mapped by M = A^{1/2} C^{-1/2}, C their
            // conformation, so that the new conformation M C Mᵀ is exactly A.
            (
                StatePayload::Neutral {
                    modulus,
                    conformation: a,
                },
                _,
            ) if a.len() == self.count => {
                for (p, (qs, t)) in self.q.chunks_mut(n).zip(a).enumerate() {
                    let bad = |why: String| {
                        MicroError::Import(format!("particle {}: {why}", self.first + p))
                    };
                    let target =
                        crate::model::neutral_target(t, *modulus, self.params.g).map_err(bad)?;
                    let root = crate::math::spd_power(&target, 0.5)
                        .ok_or_else(|| bad("not positive definite".into()))?;
                    let m = crate::math::spd_power(&Self::conformation(qs), -0.5)
                        .map_or(root, |c| root * c);
                    qs.iter_mut().for_each(|x| *x = m * *x);
                }
                Ok(())
            }
            (StatePayload::Native(bytes), ModelKind::HookeanDumbbell)
                if state.count == self.count && bytes.len() == self.q.len() * 24 =>
            {
                for (x, c) in self.q.iter_mut().zip(bytes.chunks_exact(24)) {
                    for (i, w) in c.chunks_exact(8).enumerate() {
                        x[i] = Real::from_le_bytes(w.try_into().expect("8 bytes"));
                    }
                }
                Ok(())
            }
            _ => Err(MicroError::Import(format!(
                "hookean-dumbbell cannot import a {} state of {} particles",
                state.model, state.count
            ))),
        }
    }
}
