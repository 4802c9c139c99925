//! Wendland C2 kernel in 2D.
//! Wendland, Adv. Comput. Math. 4 (1995) 389; Dehnen & Aly, MNRAS 425 (2012) 1068, Table 1.
//! W(r, h) = 7/(4π h²) (1 − q/2)⁴ (2q + 1), q = r/h, support radius 2h.
//!
//! Wendland kernels are free of the pairing instability, which matters here: MSPH and
//! particle shifting keep the particles near a lattice, and a cubic spline would let
//! them pair up at the ~20 neighbours a 2.6-spacing support holds.

use micro_pool::math::Real;

/// The kernel for a given smoothing length.
#[derive(Debug, Clone, Copy)]
pub struct Wendland {
    /// Smoothing length h.
    pub h: Real,
    inv_h: Real,
    alpha: Real,
}

impl Wendland {
    /// Kernel of smoothing length h (support radius 2h).
    pub fn new(h: Real) -> Self {
        Wendland {
            h,
            inv_h: 1.0 / h,
            alpha: 7.0 / (4.0 * std::f64::consts::PI * h * h),
        }
    }

    /// Support radius 2h.
    pub fn support(&self) -> Real {
        2.0 * self.h
    }

    /// W(r) and (dW/dr)/r together (the neighbour search needs both).
    #[inline]
    pub fn w_and_dw_over_r(&self, r: Real) -> (Real, Real) {
        let q = r * self.inv_h;
        if q >= 2.0 {
            return (0.0, 0.0);
        }
        let t = 1.0 - 0.5 * q;
        let t3 = self.alpha * t * t * t;
        (
            t3 * t * (2.0 * q + 1.0),
            -5.0 * t3 * self.inv_h * self.inv_h,
        )
    }

    /// W(r).
    #[inline]
    pub fn w(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        if q >= 2.0 {
            return 0.0;
        }
        let t = 1.0 - 0.5 * q;
        let t2 = t * t;
        self.alpha * t2 * t2 * (2.0 * q + 1.0)
    }

    /// (dW/dr)/r, so that ∇W = (dW/dr)/r · (x − x').  Finite at r = 0.
    #[inline]
    pub fn dw_over_r(&self, r: Real) -> Real {
        let q = r * self.inv_h;
        if q >= 2.0 {
            return 0.0;
        }
        let t = 1.0 - 0.5 * q;
        -5.0 * self.alpha * t * t * t / (self.h * self.h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫ W dA = 1, checked on a fine lattice; (dW/dr)/r agrees with a finite difference.
    #[test]
    fn normalised_and_consistent() {
        let k = Wendland::new(1.3);
        let d = 0.01;
        let n = (2.0 * k.support() / d) as i64;
        let mut sum = 0.0;
        for i in -n..=n {
            for j in -n..=n {
                sum += k.w(((i as Real * d).powi(2) + (j as Real * d).powi(2)).sqrt()) * d * d;
            }
        }
        assert!((sum - 1.0).abs() < 1e-4, "∫W = {sum}");
        for r in [0.1, 0.7, 1.5, 2.4] {
            let fd = (k.w(r + 1e-6) - k.w(r - 1e-6)) / 2e-6;
            assert!((fd / r - k.dw_over_r(r)).abs() < 1e-6 * k.dw_over_r(r).abs().max(1.0));
            let (w, fw) = k.w_and_dw_over_r(r);
            assert!((w - k.w(r)).abs() < 1e-15 && (fw - k.dw_over_r(r)).abs() < 1e-15);
        }
        assert_eq!(k.w(2.6), 0.0);
    }
}
