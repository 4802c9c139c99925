//! Laplacian of the velocity for the Newtonian (dissipative) stress.
//! Morris, Fox & Zhu, J. Comput. Phys. 136 (1997) 214, eq 29:
//! (∇²v)_i ≈ Σ_j V_j 2 (x_ij·∇_i W_ij)/(r_ij² + η²) (v_i − v_j). Morris' η² only guards
//! r → 0 for kernels whose gradient is singular there; (dW/dr)/r of Wendland C2 is finite,
//! the self pair is skipped, and η² = 0 keeps the normalisation below exact.
//!
//! Why not the nested MSPH gradients for this part: ∇·(C2(κ + κᵀ)) from two first-derivative
//! passes has the particle-scale checkerboard mode in its null space (a central gradient
//! of an odd–even pattern is zero), so nothing damps it. In the 4:1:4 channel the corners
//! excite it: the Newtonian flow carried ±10 % velocity noise and a flow rate wandering by
//! ±15 % with the nested form. The Morris operator is a direct second derivative that
//! damps the highest modes hardest. The stress itself (outputs, PSD) is still
//! C2 (κ + κᵀ) from the MSPH κ; in the momentum equation the solver uses
//! ∇·(C2(κ + κᵀ)) = C2 ∇²v + C2 ∇(∇·v), the second term through MSPH.

use super::cells::Neighbours;
use micro_pool::math::{Real, Vec2};

/// (∇²v)_i at fluid particle i; `v` covers every source particle (fluid, then wall).
#[inline]
pub fn laplacian(i: usize, nb: &Neighbours, vol: &[Real], v: &[[Real; 2]]) -> Vec2 {
    let vi = Vec2::new(v[i][0], v[i][1]);
    let mut acc = Vec2::zeros();
    for k in nb.range(i) {
        let j = nb.j[k] as usize;
        // x_ij·∇_i W_ij / r_ij² = (dW/dr)/r; the self pair adds nothing (v_i − v_i = 0).
        let f = 2.0 * vol[j] * nb.fw[k];
        acc += (vi - Vec2::new(v[j][0], v[j][1])) * f;
    }
    acc
}

/// The scalar correction −2/tr(B), B = Σ_j V_j (dW/dr)/r d dᵀ (= M₁₁ + M₂₂ of MSPH).
#[inline]
pub fn normalisation(trace_b: Real) -> Real {
    if trace_b < 0.0 { -2.0 / trace_b } else { 1.0 }
}
