//! The per-particle model policy: a
//! particle whose flow has stayed below a Weissenberg threshold is carried by a coarse
//! Rolie-Poly stand-in; the first step its Wi exceeds the threshold it is upgraded to
//! slip-link chains, which carry it until its flow has been slow again for a while.
//!
//! - **Wi of a particle's flow history**: Wi = τd · max |eig D̄|, D̄ the rate of
//!   deformation D = (κ + κᵀ)/2 averaged over the last `history` τe (an exponential
//!   filter, D̄ ← D̄ + (D − D̄)(1 − exp(−Δt/history)), D̄ = 0 at the start), τd the
//!   model's measured relaxation time. Frame-invariant; in steady simple shear it is
//!   |Dxy| τd = Wi(s), in planar elongation along x |Dxx| τd = Wi(e) (SPEC §6 field
//!   definitions). The filter is needed: the SPH velocity gradient of one particle is
//!   noisy, and on the unfiltered κ (even averaged over the k macro steps of a micro
//!   step, k = 20) 92 % of the particles of condition II (quick variant) carried chains
//!   after 10 τe at wi-up = 0.5, where the time-averaged Wi is below 0.5 in 69 % of the
//!   channel; with a 10 τe history 52 % did at 60 τe, with 25 τe (the default) 37 %. A
//!   particle approaching the contraction sees its Wi rise over ~100 τe, so a history of
//!   25 τe lags by a fraction of that.
//! - **Coarse model**: Rolie-Poly with stretch, by default the fit to this slip-link
//!   melt (`micro-pool/data/rheo/rp/rp_fit.json` for the literal set,
//!   `rp_fit_paper.json` for the paper set; Z0 = 7, a-create 4/3; its η0 is the
//!   slip-link's per-chain η0 within 0.02 %, so its stress needs no rescaling). Other
//!   melts give their own modes (`[model.policy.coarse]`, the keys of a Rolie-Poly
//!   `[model]` table). Its stress is σ(p) = Σ G_k (A_k − I) per chain, as the chains'.
//! - **Upgrade** ("chains sampled from the conformation"): every particle keeps the
//!   equilibrated ensemble it was built with, unstepped, while it is coarse (an exact
//!   sample of equilibrium, which is stationary); at the upgrade its strands are
//!   reoriented and stretched so that its σ(p) is the Rolie-Poly stress (the model-
//!   neutral import, [`super::neutral::impose`], Newton to 1e-10), and the step goes on
//!   with chains. The chain numbers Z, ends and pairs start from equilibrium: below the
//!   threshold the flow has hardly changed them (Z/⟨Z⟩eq ≥ 0.99 at Wi < 1, paper Fig. 16b).
//! - **Diagnostics of a coarse particle**: Z̄, ⟨s_head⟩, ⟨L⟩ and n(s) of its equilibrium
//!   ensemble; W = (tr W_eq/3) (I + σ(p)/G0), G0 = (4/5) σ_eq, the linear-regime relation
//!   between end-to-end conformation and stress (exact right after an affine step
//!   strain); hooking rate 0 (no chain events are simulated); `coarse` = 1.
//! - **Downgrade** (opt-in): a particle with chains whose Wi has stayed at or below
//!   `wi-down` (> 0, below wi-up: hysteresis, so that a particle near the threshold does
//!   not flip back and forth) for `settle` τe goes back to the stand-in, which starts from the
//!   chains' stress (A = I + σ(p)/ΣG_k, split over the modes by their linear steady
//!   shares, as a swap does; where that is not positive definite the particle keeps its
//!   chains). Its chains wait, unstepped, as they are (relaxed by then: its flow was
//!   slow for `settle` τe) and are reoriented to the stand-in's stress at the next
//!   upgrade. Without downgrades (the default) the share of particles with chains only
//!   grows as particles pass the contraction (condition II, full size, wi-up 0.5: 37 %
//!   at 50 τe, 61 % at 750 τe, 66 % at 1500 τe). Tested on single particles; its effect
//!   on a full run has not been measured, hence off by default.
//! - **Not done**: an import of another model's state (a swap) starts every particle
//!   with chains.

use crate::math::{Mat3, Real};
use crate::model::MicroError;
use crate::models::conformation::Law;
use crate::models::rolie_poly::RoliePolyParams;
use serde::{Deserialize, Serialize};

/// The `[model.policy]` table of a slip-link model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Policy {
    /// A particle carries chains from the first step its Wi = τd max|eig D̄| exceeds this.
    pub wi_up: Real,
    /// Time over which D is averaged into D̄ (τe).
    #[serde(default = "default_history")]
    pub history: Real,
    /// A particle with chains goes back to the stand-in once its Wi has stayed at or
    /// below this for `settle` τe (default 0: never).
    #[serde(default)]
    pub wi_down: Option<Real>,
    /// See `wi_down` (τe).
    #[serde(default = "default_settle")]
    pub settle: Real,
    /// The coarse Rolie-Poly model (with stretch); default: the fit to the slip-link melt
    /// at Z0 = 7, a-create 4/3.
    #[serde(default)]
    pub coarse: Option<RoliePolyParams>,
}

fn default_history() -> Real {
    25.0
}

fn default_settle() -> Real {
    50.0
}

impl Policy {
    /// Range checks; `fit_applies`: whether the default coarse model (a fit to one melt
    /// only) describes the slip-link model's melt.
    pub fn validate(&self, fit_applies: bool) -> Result<(), MicroError> {
        if !(self.wi_up.is_finite() && self.wi_up > 0.0 && self.wi_up <= 100.0) {
            return Err(MicroError::Param {
                key: "policy.wi-up",
                value: format!("{}", self.wi_up),
                allowed: "must lie in (0, 100]",
            });
        }
        if !(self.history.is_finite() && self.history > 0.0 && self.history <= 1000.0) {
            return Err(MicroError::Param {
                key: "policy.history",
                value: format!("{}", self.history),
                allowed: "must lie in (0, 1000] (τe)",
            });
        }
        let down = self.wi_down();
        if !(down.is_finite() && down >= 0.0 && down < self.wi_up) {
            return Err(MicroError::Param {
                key: "policy.wi-down",
                value: format!("{down}"),
                allowed: "must lie in [0, wi-up) (0: no downgrades)",
            });
        }
        if !(self.settle.is_finite() && self.settle > 0.0 && self.settle <= 1e5) {
            return Err(MicroError::Param {
                key: "policy.settle",
                value: format!("{}", self.settle),
                allowed: "must lie in (0, 1e5] (τe)",
            });
        }
        match &self.coarse {
            Some(rp) => rp.validate(true),
            None if fit_applies => Ok(()),
            None => Err(MicroError::Param {
                key: "policy.coarse",
                value: "(the Rolie-Poly fit to z0 = 7, a-create = 4/3)".into(),
                allowed: "the committed coarse models fit only z0 = 7, a-create = 4/3, cr-defect-to-ends = false (presets literal and paper); give [model.policy.coarse] with beta and modes for this melt",
            }),
        }
    }

    /// The downgrade threshold (0, no downgrades, unless given).
    pub fn wi_down(&self) -> Real {
        self.wi_down.unwrap_or(0.0)
    }

    /// The coarse model's law: the given one, or the committed fit to the melt of `preset`.
    pub fn law(&self, preset: super::Preset) -> Law {
        let p = match &self.coarse {
            Some(p) => p.clone(),
            None => match crate::models::rolie_poly::slip_link_fit_of(preset) {
                crate::ModelParams::RoliePoly(p) => p,
                other => unreachable!("the committed fit is a Rolie-Poly model, not {other:?}"),
            },
        };
        Law::RoliePoly(p)
    }
}

/// Wi = τd · max |eig D| of a symmetric rate of deformation D.
pub fn weissenberg(d: &Mat3, tau_d: Real) -> Real {
    use crate::math::min_eigenvalue;
    // max |eig| = max(largest, −smallest) = max(−min eig(−D), −min eig(D)).
    tau_d * (-min_eigenvalue(&(-d))).max(-min_eigenvalue(d))
}

/// The stand-in's mode tensors for a particle whose chains have the (excess) stress
/// `stress`: A = I + σ/ΣG_k split over the modes; `None` where A is not positive definite.
pub fn downgrade(law: &Law, stress: &Mat3) -> Option<Vec<Mat3>> {
    let g: Real = (0..law.modes()).map(|k| law.modulus(k)).sum();
    let a = Mat3::identity() + stress / g;
    law.split(&a).ok()
}

/// D̄ after a step of `dt` under κ (the exponential filter over `history`).
pub fn filtered_rate(dbar: &Mat3, kappa: &Mat3, dt: Real, history: Real) -> Mat3 {
    let d = 0.5 * (kappa + kappa.transpose());
    dbar + (d - dbar) * (-(-dt / history).exp_m1())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weissenberg_of_shear_and_elongation_is_the_field_definition() {
        let (rate, tau) = (0.01, 250.0);
        let mut shear = Mat3::zeros();
        shear[(0, 1)] = rate; // κ[0][1] = ∂v_x/∂y
        let steady = |k: &Mat3| {
            // 2000 τe of a steady flow through a 10 τe filter: D̄ = D.
            (0..20_000).fold(Mat3::zeros(), |d, _| filtered_rate(&d, k, 0.1, 10.0))
        };
        assert!((weissenberg(&steady(&shear), tau) - 0.5 * rate * tau).abs() < 1e-12);
        let ext = Mat3::from_diagonal(&nalgebra::Vector3::new(rate, -rate, 0.0));
        assert!((weissenberg(&steady(&ext), tau) - rate * tau).abs() < 1e-12);
        // Rotation alone has no Wi.
        let mut rot = Mat3::zeros();
        rot[(0, 1)] = rate;
        rot[(1, 0)] = -rate;
        assert!(weissenberg(&steady(&rot), tau).abs() < 1e-15);
        // One history after a start-up, D̄ = (1 − 1/e) D.
        let d = (0..100).fold(Mat3::zeros(), |d, _| filtered_rate(&d, &ext, 0.1, 10.0));
        assert!((d[(0, 0)] / rate - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
    }

    #[test]
    fn policy_checks_name_the_key_and_range() {
        let p = Policy {
            wi_up: 0.0,
            history: 10.0,
            wi_down: None,
            settle: 50.0,
            coarse: None,
        };
        let e = p.validate(true).unwrap_err().to_string();
        assert!(e.contains("policy.wi-up") && e.contains("(0, 100]"), "{e}");
        let p = Policy {
            wi_up: 0.5,
            history: 0.0,
            wi_down: None,
            settle: 50.0,
            coarse: None,
        };
        let e = p.validate(true).unwrap_err().to_string();
        assert!(e.contains("policy.history"), "{e}");
        let p = Policy {
            wi_up: 0.5,
            history: 10.0,
            wi_down: None,
            settle: 50.0,
            coarse: None,
        };
        assert!(p.validate(true).is_ok());
        assert_eq!(p.wi_down(), 0.0);
        let high = Policy {
            wi_down: Some(0.5),
            ..p.clone()
        };
        let e = high.validate(true).unwrap_err().to_string();
        assert!(
            e.contains("policy.wi-down") && e.contains("[0, wi-up)"),
            "{e}"
        );
        let e = p.validate(false).unwrap_err().to_string();
        assert!(e.contains("policy.coarse") && e.contains("z0 = 7"), "{e}");
        assert!(
            matches!(p.law(super::super::Preset::Literal), Law::RoliePoly(ref rp) if rp.modes.len() == 6)
        );
        // Each parameter set's stand-in is the fit to its own melt: η0 = the set's η0(p).
        for (preset, eta0) in [
            (super::super::Preset::Literal, 260.57),
            (super::super::Preset::Paper, 510.15),
        ] {
            match p.law(preset) {
                Law::RoliePoly(rp) => assert!((rp.eta0() - eta0).abs() / eta0 < 1e-3),
                other => panic!("{other:?}"),
            }
        }
    }
}
