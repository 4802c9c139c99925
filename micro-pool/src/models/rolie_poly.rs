//! Rolie-Poly conformation model, with stretch and in its non-stretching limit.
//! Likhtman & Graham, J. Non-Newtonian Fluid Mech. 114 (2003) 1, eqs 13–14 (SPEC §3.1):
//! DA/Dt = κA + Aκᵀ − (A − I)/τd − 2(1 − 1/λ)/τR [A + β λ^{2δ} (A − I)], λ = sqrt(tr A/3).

use super::formulation::Formulation;
use super::positive;
use crate::math::{Mat3, Real};
use crate::model::{MicroError, RelaxationTimes};
use serde::{Deserialize, Serialize};

/// One Rolie-Poly mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RpMode {
    /// Modulus G_k (σe).
    pub g: Real,
    /// Reptation (orientation) relaxation time τd,k (τe).
    pub tau_d: Real,
    /// Rouse (stretch) relaxation time τR,k (τe); unused by the non-stretching limit.
    #[serde(default)]
    pub tau_r: Real,
}

/// Rolie-Poly parameters: one or more modes sharing β and δ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RoliePolyParams {
    /// Convective constraint release coefficient β ∈ [0, 1].
    #[serde(default)]
    pub beta: Real,
    /// CCR exponent δ (Likhtman & Graham: −1/2), in [−1, 0].
    #[serde(default = "minus_half")]
    pub delta: Real,
    /// The modes; σ(p) = Σ_k G_k (A_k − I).
    pub modes: Vec<RpMode>,
    /// How the A_k are stored and integrated: `direct` (default), `log` or `sqrt`
    /// ([`Formulation`]).
    #[serde(default, skip_serializing_if = "Formulation::is_direct")]
    pub formulation: Formulation,
}

fn minus_half() -> Real {
    -0.5
}

impl RoliePolyParams {
    /// Range checks; the stretching model also needs τR,k > 0 and τR,k < τd,k.
    pub fn validate(&self, stretch: bool) -> Result<(), MicroError> {
        if self.modes.is_empty() {
            return Err(MicroError::Param {
                key: "modes",
                value: "[]".into(),
                allowed: "at least one mode ([[model.modes]] with g, tau-d, tau-r)",
            });
        }
        if !(0.0..=1.0).contains(&self.beta) {
            return Err(MicroError::Param {
                key: "beta",
                value: format!("{}", self.beta),
                allowed: "must lie in [0, 1]",
            });
        }
        if !(-1.0..=0.0).contains(&self.delta) {
            return Err(MicroError::Param {
                key: "delta",
                value: format!("{}", self.delta),
                allowed: "must lie in [-1, 0]",
            });
        }
        for m in &self.modes {
            positive("modes.g", m.g)?;
            positive("modes.tau-d", m.tau_d)?;
            if stretch {
                positive("modes.tau-r", m.tau_r)?;
                if m.tau_r >= m.tau_d {
                    return Err(MicroError::Param {
                        key: "modes.tau-r",
                        value: format!("{}", m.tau_r),
                        allowed: "must be smaller than the mode's tau-d",
                    });
                }
            }
        }
        Ok(())
    }

    /// η0(p) = Σ G_k τd,k.
    pub fn eta0(&self) -> Real {
        self.modes.iter().map(|m| m.g * m.tau_d).sum()
    }

    /// τd = the longest mode's τd; τR = its τR (zero without stretch).
    pub fn relaxation_times(&self, stretch: bool) -> RelaxationTimes {
        let m = self
            .modes
            .iter()
            .max_by(|a, b| a.tau_d.total_cmp(&b.tau_d))
            .expect("validated: at least one mode");
        RelaxationTimes {
            tau_d: m.tau_d,
            tau_r: if stretch { m.tau_r } else { 0.0 },
        }
    }

    /// The non-convective part of dA/dt for mode `m`, with stretch.
    pub fn rhs_stretch(&self, m: &RpMode, a: &Mat3) -> Mat3 {
        let i = Mat3::identity();
        let lam = (a.trace() / 3.0).sqrt();
        let ccr = self.beta * lam.powf(2.0 * self.delta);
        -(a - i) / m.tau_d - (a + (a - i) * ccr) * (2.0 * (1.0 - 1.0 / lam) / m.tau_r)
    }

    /// The non-convective part of dA/dt for mode `m` in the non-stretching limit
    /// (Likhtman & Graham eq 15): −(A − I)/τd − (2/3)(κ:A)[A + β(A − I)]. The second
    /// term removes exactly the stretch the flow adds, so tr A stays 3.
    pub fn rhs_nonstretch(&self, m: &RpMode, a: &Mat3, kappa: &Mat3) -> Mat3 {
        let i = Mat3::identity();
        let k_a = kappa.component_mul(a).sum();
        -(a - i) / m.tau_d - (a + (a - i) * self.beta) * (2.0 / 3.0 * k_a)
    }
}

/// The Rolie-Poly fit to the slip-link melt at Z0 = 7 (`micro-pool/data/rheo/rp/rp_fit.json`,
/// `mss rheo rp-fit`: modes from the step-strain spectrum, β = 0.4): the default
/// parameters of a swap to `rolie-poly` given without parameters.
pub fn slip_link_fit() -> crate::ModelParams {
    slip_link_fit_of(crate::models::slip_link::Preset::Literal)
}

/// The Rolie-Poly fit to the slip-link melt of parameter set `preset` at Z0 = 7
/// (`rp_fit.json` for `literal`, `rp_fit_paper.json` for `paper`, both by `mss rheo rp-fit`).
pub fn slip_link_fit_of(preset: crate::models::slip_link::Preset) -> crate::ModelParams {
    #[derive(serde::Deserialize)]
    struct File {
        model: crate::ModelParams,
    }
    let text = match preset {
        crate::models::slip_link::Preset::Literal => {
            include_str!("../../data/rheo/rp/rp_fit.json")
        }
        crate::models::slip_link::Preset::Paper => {
            include_str!("../../data/rheo/rp/rp_fit_paper.json")
        }
    };
    let f: File = serde_json::from_str(text).expect("the committed fit holds a model");
    f.model
}

#[cfg(test)]
mod fit_tests {
    #[test]
    fn the_slip_link_fit_is_a_valid_rolie_poly_model() {
        let p = super::slip_link_fit();
        assert_eq!(p.kind(), crate::ModelKind::RoliePoly);
        p.validate().unwrap();
        // Its η0 is the slip-link's own (the fit's moduli and times are its spectrum).
        assert!((p.eta0() - 260.57).abs() < 0.01, "{}", p.eta0());
        // The paper set's fit: its η0 is the paper set's cached one (510.15 per chain).
        let q = super::slip_link_fit_of(crate::models::slip_link::Preset::Paper);
        assert_eq!(q.kind(), crate::ModelKind::RoliePoly);
        q.validate().unwrap();
        assert!((q.eta0() - 510.15).abs() / 510.15 < 1e-3, "{}", q.eta0());
    }
}
