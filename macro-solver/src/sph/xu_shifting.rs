//! Particle shifting (Xu, Stansby & Laurence, J. Comput. Phys. 228 (2009) 6703, eqs 21–23;
//! the paper's eqs 32–35).
//!
//! R_i = Σ_j (r̄_i / r_ij)² n_ij, n_ij = (x_i − x_j)/r_ij, r̄_i the mean neighbour distance:
//! close neighbours push hardest, and on a regular lattice R_i = 0. The shift is Xu's
//! Δx_i = C α R_i with α = U_max Δt, the largest particle displacement of the step, and
//! C = ε2 (the config's `sph.shifting`; Xu et al. use 0.01–0.1). The paper writes the
//! amplitude as ε2 b with its fixed Δt; Xu's α keeps the shift per unit time independent
//! of Δt and proportional to how fast the particles rearrange. Shifts are capped at
//! [`MAX_SHIFT`] spacings so that a crowded cluster cannot throw a particle across the
//! kernel. Wall particles count as neighbours, which keeps fluid off the wall.
//!
//! Measured in the straight channel (poiseuille-newtonian, 10 spacings per half width):
//! a sheared square lattice has R_i ≠ 0 wherever the shear rate changes across a row, so
//! shifting always pushes rows a little; with C = 0.1 the density fluctuation stays
//! ~2e-3, with a fixed amplitude of 1e-2 spacings per step it reached 3e-2.

use super::cells::PairSums;
use micro_pool::math::{Real, Vec2};

/// Largest shift per step, in particle spacings.
pub const MAX_SHIFT: Real = 0.2;

/// Shift of one particle from its neighbour sums; `alpha` = U_max Δt.
#[inline]
pub fn shift(eps: Real, alpha: Real, spacing: Real, sums: &PairSums) -> Vec2 {
    if sums.n == 0 {
        return Vec2::zeros();
    }
    let rbar = sums.r / sums.n as Real;
    // R = Σ (r̄/r)² n_ij = r̄² Σ −d/r³.
    let mut dx = sums.push * (rbar * rbar * eps * alpha);
    let cap = MAX_SHIFT * spacing;
    let len = dx.norm();
    if len > cap {
        dx *= cap / len;
    }
    dx
}
