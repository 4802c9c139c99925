//! The micro models, one file per published model, and their parameters.

pub mod conformation;
pub mod hookean_dumbbell;
pub mod newtonian;
pub mod rolie_poly;
pub mod slip_link;
pub mod ucm;

use crate::math::Real;
use crate::model::{MicroError, MicroModel};
use protocol::ModelKind;
use serde::{Deserialize, Serialize};

/// Parameters of a micro model, as the `[model]` table of a config gives them.
/// All times in τe, moduli in σe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "name", rename_all = "kebab-case")]
pub enum ModelParams {
    /// Newtonian: no micro state.
    Newtonian(newtonian::NewtonianParams),
    /// Oldroyd-B (UCM micro model; the solvent is the macro's C2 share).
    OldroydB(ucm::UcmParams),
    /// Upper-convected Maxwell.
    Ucm(ucm::UcmParams),
    /// Rolie-Poly with stretch.
    RoliePoly(rolie_poly::RoliePolyParams),
    /// Non-stretching Rolie-Poly.
    RoliePolyNonstretch(rolie_poly::RoliePolyParams),
    /// Doi–Takimoto slip-link ensembles.
    SlipLink(slip_link::SlipLinkParams),
    /// Hookean dumbbell ensembles.
    HookeanDumbbell(hookean_dumbbell::DumbbellParams),
}

impl ModelParams {
    /// The model these parameters are for.
    pub fn kind(&self) -> ModelKind {
        match self {
            ModelParams::Newtonian(_) => ModelKind::Newtonian,
            ModelParams::OldroydB(_) => ModelKind::OldroydB,
            ModelParams::Ucm(_) => ModelKind::Ucm,
            ModelParams::RoliePoly(_) => ModelKind::RoliePoly,
            ModelParams::RoliePolyNonstretch(_) => ModelKind::RoliePolyNonstretch,
            ModelParams::SlipLink(_) => ModelKind::SlipLink,
            ModelParams::HookeanDumbbell(_) => ModelKind::HookeanDumbbell,
        }
    }

    /// Check every parameter against its allowed range.
    pub fn validate(&self) -> Result<(), MicroError> {
        match self {
            ModelParams::Newtonian(p) => p.validate(),
            ModelParams::OldroydB(p) | ModelParams::Ucm(p) => p.validate(),
            ModelParams::RoliePoly(p) => p.validate(true),
            ModelParams::RoliePolyNonstretch(p) => p.validate(false),
            ModelParams::SlipLink(p) => p.validate(),
            ModelParams::HookeanDumbbell(p) => p.validate(),
        }
    }

    /// Zero-shear viscosity η0(p) (σe τe) the model will report, without building it.
    pub fn eta0(&self) -> Real {
        match self {
            ModelParams::Newtonian(p) => p.eta0,
            ModelParams::OldroydB(p) | ModelParams::Ucm(p) => p.g * p.lambda,
            ModelParams::RoliePoly(p) | ModelParams::RoliePolyNonstretch(p) => p.eta0(),
            ModelParams::SlipLink(p) => p.eta0(),
            ModelParams::HookeanDumbbell(p) => p.g * p.lambda,
        }
    }

    /// Longest relaxation time τd (τe) and Rouse time τR.
    pub fn relaxation_times(&self) -> crate::model::RelaxationTimes {
        use crate::model::RelaxationTimes as R;
        match self {
            ModelParams::Newtonian(_) => R {
                tau_d: 0.0,
                tau_r: 0.0,
            },
            ModelParams::OldroydB(p) | ModelParams::Ucm(p) => R {
                tau_d: p.lambda,
                tau_r: 0.0,
            },
            ModelParams::RoliePoly(p) => p.relaxation_times(true),
            ModelParams::RoliePolyNonstretch(p) => p.relaxation_times(false),
            ModelParams::SlipLink(p) => p.relaxation_times(),
            ModelParams::HookeanDumbbell(p) => R {
                tau_d: p.lambda,
                tau_r: 0.0,
            },
        }
    }
}

/// Build a model holding particles `first .. first + count`, in its equilibrium state.
pub fn build_model(
    params: &ModelParams,
    first: usize,
    count: usize,
    seed: u64,
) -> Result<Box<dyn MicroModel>, MicroError> {
    params.validate()?;
    Ok(match params {
        ModelParams::Newtonian(p) => Box::new(newtonian::Newtonian::new(p.clone(), first, count)),
        ModelParams::OldroydB(p) => Box::new(conformation::ConformationModel::new(
            ModelKind::OldroydB,
            conformation::Law::Ucm(p.clone()),
            first,
            count,
        )),
        ModelParams::Ucm(p) => Box::new(conformation::ConformationModel::new(
            ModelKind::Ucm,
            conformation::Law::Ucm(p.clone()),
            first,
            count,
        )),
        ModelParams::RoliePoly(p) => Box::new(conformation::ConformationModel::new(
            ModelKind::RoliePoly,
            conformation::Law::RoliePoly(p.clone()),
            first,
            count,
        )),
        ModelParams::RoliePolyNonstretch(p) => Box::new(conformation::ConformationModel::new(
            ModelKind::RoliePolyNonstretch,
            conformation::Law::RoliePolyNonstretch(p.clone()),
            first,
            count,
        )),
        ModelParams::SlipLink(p) => slip_link::build(p, first, count, seed)?,
        ModelParams::HookeanDumbbell(p) => Box::new(hookean_dumbbell::HookeanDumbbell::new(
            p.clone(),
            first,
            count,
            seed,
        )),
    })
}

/// A model for particles `first .. first + count` holding `state`: a checkpoint's
/// native state (continues bit for bit), a handover's neutral summary (a swap from
/// another model), or `None` (equilibrium). A native slip-link state replaces the
/// ensembles entirely, so no initial state is drawn or equilibrated for it first.
pub fn restore_model(
    params: &ModelParams,
    first: usize,
    count: usize,
    seed: u64,
    state: &crate::model::ModelState,
) -> Result<Box<dyn MicroModel>, MicroError> {
    use crate::model::StatePayload;
    if let (ModelParams::SlipLink(p), StatePayload::Native(_), ModelKind::SlipLink) =
        (params, &state.payload, state.model)
    {
        return slip_link::restore(p, first, count, seed, state);
    }
    let mut m = build_model(params, first, count, seed)?;
    m.import_state(state)?;
    Ok(m)
}

/// A positive, finite parameter check shared by the models.
pub(crate) fn positive(key: &'static str, v: Real) -> Result<(), MicroError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(MicroError::Param {
            key,
            value: format!("{v}"),
            allowed: "must be a finite number > 0",
        })
    }
}
