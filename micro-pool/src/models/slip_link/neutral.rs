//! The model-neutral summary of a slip-link ensemble and its import (a swap of micro
//! models; DESIGN.md, "Model swap, scaling, faults"; the neutral form is
//! [`crate::StatePayload::Neutral`]).
//!
//! - **Export**: the stress-conformation A = I + σ(p)/G0 per particle, with σ(p) the
//!   per-chain stress relative to equilibrium and G0 = (4/15)⟨Σ|r|⟩eq = (4/5) σ_eq the
//!   ensemble's instantaneous modulus (a small affine step strain γ gives σxy = G0 γ,
//!   SPEC §3.1). A conformation model with modulus G starting from this A carries the
//!   same orientation and stretch (tr A) and the stress G (A − I).
//! - **Import** ("chains sampled so that their conformation matches A"): the model holds
//!   an equilibrium ensemble (its initial, equilibrated state); every strand u of it is
//!   replaced by s |u| B u/|B u|. The length scale s sets the stretch: tr σ_raw = s ⟨Σ|u|⟩,
//!   so s makes tr σ_raw = 3σ_eq + G0 (tr A − 3) exactly. The orientation map B (symmetric
//!   positive definite) is fitted so that the deviatoric stress is G0 (A − I) too, by the
//!   fixed-point iteration C ← C + R/(0.2 tr σ_raw), B = C^{1/2}, R the deviatoric
//!   residual (0.2 tr σ is the linear response of an isotropic ensemble to C − I under
//!   this map: ⟨u_x u_y⟩ = (1/3 − 2/15) ε). So σ(p) right after the import is G0 (A − I)
//!   to a relative 1e-9 (then rounded once to f32 storage, ≈ 1e-7), and an export right
//!   after gives A back. Orientation alone, unlike an affine deformation by A^{1/2}, does
//!   not stretch the strands of a flow-oriented but unstretched state (Wi_R < 1), which
//!   would otherwise retract within τR and take ≈ 1/4 of the stress with it. Links,
//!   ends and pairs are kept. A target the map cannot reach (orientation stress
//!   saturates at full alignment) is approached as far as it goes: the best of 200
//!   iterations is kept.

use super::doi_takimoto::{Consts, Ensemble};
use crate::math::{Mat3, Real, spd_power};
use crate::models::conformation::min_eigenvalue;

/// G0 = (4/5) σ_eq per chain (σe).
pub fn modulus(c: &Consts) -> Real {
    0.8 * c.sigma_eq
}

/// The stress-conformation A = I + (σ_raw − σ_eq I)/G0 of an ensemble.
pub fn conformation(e: &Ensemble, c: &Consts) -> Mat3 {
    let i = Mat3::identity();
    i + (e.raw_stress() - i * c.sigma_eq) / modulus(c)
}

/// How close an import came.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// Iterations used.
    pub iterations: usize,
    /// Largest component of the remaining stress residual, relative to tr σ_raw.
    pub residual: Real,
}

/// Reorients (and stretches) the strands of `e` so that its stress-conformation becomes
/// `a`; `Err` when `a` is not symmetric positive definite.
pub fn impose(e: &mut Ensemble, a: &Mat3, c: &Consts) -> Result<Fit, String> {
    if !a.iter().all(|x| x.is_finite()) || min_eigenvalue(a) <= 0.0 {
        return Err(format!("conformation {a} is not positive definite"));
    }
    let i = Mat3::identity();
    let target = i * c.sigma_eq + (a - i) * modulus(c);
    let tr = target.trace();
    let base = e.raw_stress().trace();
    if !(tr > 0.0 && base > 0.0) {
        return Err(format!(
            "cannot reach the stress trace {tr} from an ensemble of trace {base}"
        ));
    }
    let s = tr / base;
    let dev = |m: &Mat3| m - i * (m.trace() / 3.0);
    let want = dev(&target);
    let mut cm = a * (3.0 / a.trace());
    let mut best = (Real::INFINITY, i, 0usize);
    for it in 0..200 {
        let b = spd_power(&cm, 0.5).ok_or("lost positive definiteness")?;
        let r = want - dev(&e.oriented_stress(&b, s));
        let res = r.amax() / tr;
        if res < best.0 {
            best = (res, b, it);
        }
        if res < 1e-9 {
            break;
        }
        let mut step = r / (0.2 * tr);
        let mut next = cm + step;
        let mut halvings = 0;
        while min_eigenvalue(&next) <= 0.0 && halvings < 60 {
            step *= 0.5;
            next = cm + step;
            halvings += 1;
        }
        if halvings == 60 {
            break;
        }
        cm = next * (3.0 / next.trace());
    }
    e.reorient(&best.1, s);
    Ok(Fit {
        iterations: best.2 + 1,
        residual: best.0,
    })
}
