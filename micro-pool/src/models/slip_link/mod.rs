//! Doi–Takimoto dual slip-link model (SPEC §3). Not implemented yet: see issue 4.

use crate::math::Real;
use crate::model::{MicroError, MicroModel, RelaxationTimes};
use serde::{Deserialize, Serialize};

/// Slip-link parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SlipLinkParams {
    /// Equilibrium number of strands per chain Z0.
    pub z0: Real,
    /// Chains per fluid particle Np.
    pub chains: usize,
    /// Length of a newly created end strand, in a (default 4/3: SPEC §3.1).
    #[serde(default = "default_a_create")]
    pub a_create: Real,
}

fn default_a_create() -> Real {
    4.0 / 3.0
}

impl SlipLinkParams {
    /// Range checks.
    pub fn validate(&self) -> Result<(), MicroError> {
        Ok(())
    }
    /// η0(p) (σe τe).
    pub fn eta0(&self) -> Real {
        Real::NAN
    }
    /// Relaxation times.
    pub fn relaxation_times(&self) -> RelaxationTimes {
        RelaxationTimes {
            tau_d: Real::NAN,
            tau_r: self.z0 * self.z0,
        }
    }
}

/// Build a slip-link model.
pub fn build(
    _p: &SlipLinkParams,
    _first: usize,
    _count: usize,
    _seed: u64,
) -> Result<Box<dyn MicroModel>, MicroError> {
    Err(MicroError::Param {
        key: "name",
        value: "slip-link".into(),
        allowed: "the slip-link model is not implemented yet",
    })
}
