//! Equation of state of the weakly compressible fluid (paper eq 13, γ = 1):
//! P = C3 (ρ − 1) in units of η0/τe, ρ in units of ρ0.

use micro_pool::math::Real;

/// Pressure from density.
#[inline]
pub fn pressure(c3: Real, rho: Real) -> Real {
    c3 * (rho - 1.0)
}
