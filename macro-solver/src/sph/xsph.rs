//! XSPH transport velocity (Monaghan, J. Comput. Phys. 82 (1989) 1; the paper's eq 31):
//! dx_i/dt = v_i + ε1 Σ_j V_j (v_j − v_i) W_ij.
//!
//! Both sums it needs, Σ_j V_j v_j W_ij and Σ_j V_j W_ij, are entries of the MSPH system
//! and right-hand side of the velocity gradient, so it costs no pass of its own.

use micro_pool::math::{Real, Vec2};

/// ε1 (Σ_j V_j v_j W_ij − v_i Σ_j V_j W_ij).
#[inline]
pub fn correction(eps: Real, sum_vw: Vec2, sum_w: Real, v_i: Vec2) -> Vec2 {
    (sum_vw - v_i * sum_w) * eps
}
