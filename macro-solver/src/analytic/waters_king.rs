//! Start-up of plane Poiseuille flow, Newtonian and Oldroyd-B.
//! Waters & King, Rheol. Acta 9 (1970) 345; the Newtonian limit is the classic series
//! (e.g. Bird, Stewart & Lightfoot, §4.1).
//!
//! Channel −H < y < H, no slip, body force f per unit volume switched on at t = 0 from
//! rest, density ρ, solvent viscosity ηs, polymer viscosity ηp, relaxation time λ:
//!   ρ u_t = ηs u_yy + τ_y + f,   λ τ_t + τ = ηp u_y   (τ = polymer shear stress).
//! In start-up of a unidirectional flow the Oldroyd-B shear stress obeys exactly this
//! linear equation (the upper-convected terms only feed the normal stresses), so the
//! solution is an eigenfunction expansion. With η0 = ηs + ηp the steady state is
//! u_ss = f (H² − y²)/(2 η0). Writing u = u_ss − Σ a_n(t) cos(k_n y), k_n = (2n+1)π/(2H),
//! and τ = τ_ss + Σ k_n c_n(t) sin(k_n y), each mode obeys
//!   a' = −(ηs k²/ρ) a − (k²/ρ) c,   c' = (ηp a − c)/λ,
//! with a_n(0) = 16 f H² (−1)ⁿ / (η0 (2n+1)³ π³) and c_n(0) = ηp a_n(0): a 2×2 linear
//! system solved exactly by its matrix exponential. In the macro units of SPEC §2,
//! ρ = C1, ηs = C2, ηp = 1 − C2 and f = F (η0 = 1).

use micro_pool::math::Real;
use std::f64::consts::PI;

/// Start-up of plane Poiseuille flow.
#[derive(Debug, Clone, Copy)]
pub struct Startup {
    /// Half width H.
    pub h: Real,
    /// Body force per unit volume f.
    pub f: Real,
    /// Density ρ.
    pub rho: Real,
    /// Solvent viscosity ηs.
    pub eta_s: Real,
    /// Polymer viscosity ηp (0 for a Newtonian fluid).
    pub eta_p: Real,
    /// Relaxation time λ (ignored when ηp = 0).
    pub lambda: Real,
}

/// Terms of the series: the velocity coefficients fall as (2n+1)⁻³, so 1000 terms leave
/// a truncation error below 1e-7 of the steady centreline velocity.
const MODES: usize = 1000;

impl Startup {
    /// Steady centreline velocity f H²/(2 η0).
    pub fn steady_max(&self) -> Real {
        self.f * self.h * self.h / (2.0 * (self.eta_s + self.eta_p))
    }

    /// a_n(t) for n < MODES.
    fn coefficients(&self, t: Real) -> Vec<Real> {
        let eta0 = self.eta_s + self.eta_p;
        (0..MODES)
            .map(|n| {
                let m = (2 * n + 1) as Real;
                let k = m * PI / (2.0 * self.h);
                let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
                let a0 = 16.0 * self.f * self.h * self.h * sign / (eta0 * m * m * m * PI * PI * PI);
                if self.eta_p == 0.0 {
                    return a0 * (-self.eta_s * k * k * t / self.rho).exp();
                }
                // M = [[p, q], [r, s]] applied to (a, c).
                let (p, q) = (-self.eta_s * k * k / self.rho, -k * k / self.rho);
                let (r, s) = (self.eta_p / self.lambda, -1.0 / self.lambda);
                let (c0, tr, det) = (self.eta_p * a0, p + s, p * s - q * r);
                let disc = 0.25 * tr * tr - det;
                // exp(Mt) = α(t) I + β(t) (M − tr/2 I), evaluated without overflow.
                let half = 0.5 * tr * t;
                let (alpha, beta) = if disc > 0.0 {
                    let w = disc.sqrt();
                    let (ep, em) = ((half + w * t).exp(), (half - w * t).exp());
                    (
                        0.5 * (ep + em),
                        if w * t > 1e-8 {
                            (ep - em) / (2.0 * w)
                        } else {
                            t * half.exp()
                        },
                    )
                } else {
                    let w = (-disc).sqrt();
                    let e = half.exp();
                    (
                        e * (w * t).cos(),
                        if w * t > 1e-8 {
                            e * (w * t).sin() / w
                        } else {
                            t * e
                        },
                    )
                };
                alpha * a0 + beta * ((p - 0.5 * tr) * a0 + q * c0)
            })
            .collect()
    }

    /// u(y, t) at the given y.
    pub fn velocity(&self, ys: &[Real], t: Real) -> Vec<Real> {
        let a = self.coefficients(t);
        let eta0 = self.eta_s + self.eta_p;
        ys.iter()
            .map(|&y| {
                let ss = self.f * (self.h * self.h - y * y) / (2.0 * eta0);
                let dev: Real = a
                    .iter()
                    .enumerate()
                    .map(|(n, an)| an * ((2 * n + 1) as Real * PI * y / (2.0 * self.h)).cos())
                    .sum();
                ss - dev
            })
            .collect()
    }

    /// Centreline velocity u(0, t).
    pub fn centreline(&self, t: Real) -> Real {
        self.velocity(&[0.0], t)[0]
    }

    /// The first maximum of u(y, t) on (0, t_end]: (time, value).
    pub fn first_peak(&self, y: Real, t_end: Real) -> Option<(Real, Real)> {
        let n = 4000;
        let dt = t_end / n as Real;
        let u: Vec<Real> = (0..=n)
            .map(|i| self.velocity(&[y], i as Real * dt)[0])
            .collect();
        let i = (1..n).find(|&i| u[i] >= u[i - 1] && u[i] > u[i + 1])?;
        // Parabolic refinement of the sampled maximum.
        let (a, b, c) = (u[i - 1], u[i], u[i + 1]);
        let off = 0.5 * (a - c) / (a - 2.0 * b + c);
        Some(((i as Real + off) * dt, b - 0.25 * (a - c) * off))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newtonian_starts_at_rest_and_reaches_the_parabola() {
        let s = Startup {
            h: 10.0,
            f: 0.02,
            rho: 0.01,
            eta_s: 1.0,
            eta_p: 0.0,
            lambda: 0.0,
        };
        let ys = [-9.5, -3.0, 0.0, 4.0, 9.9];
        for u in s.velocity(&ys, 0.0) {
            assert!(u.abs() < 1e-8, "{u}");
        }
        for (u, y) in s.velocity(&ys, 50.0).iter().zip(ys) {
            assert!((u - 0.01 * (100.0 - y * y)).abs() < 1e-9);
        }
        // The slowest mode decays as exp(−π² t/(4 H² ρ/η)).
        let t = 1.0;
        let gap = s.steady_max() - s.centreline(t);
        let expect =
            16.0 * 0.02 * 100.0 / PI.powi(3) * (-(PI * PI / 4.0) * t / (100.0 * 0.01)).exp();
        assert!((gap - expect).abs() < 1e-3 * expect, "{gap} vs {expect}");
    }

    #[test]
    fn oldroyd_b_overshoots_and_tends_to_newtonian_as_lambda_vanishes() {
        let wk = Startup {
            h: 10.0,
            f: 0.02,
            rho: 0.01,
            eta_s: 1.0 / 9.0,
            eta_p: 8.0 / 9.0,
            lambda: 1.0,
        };
        let (tp, up) = wk.first_peak(0.0, 10.0).expect("a peak");
        assert!(up > 1.2 * wk.steady_max(), "overshoot {up}");
        assert!(tp > 0.0 && tp < 5.0);
        assert!((wk.centreline(200.0) - 1.0).abs() < 1e-6);
        let fast = Startup { lambda: 1e-6, ..wk };
        let newt = Startup {
            eta_s: 1.0,
            eta_p: 0.0,
            ..wk
        };
        for t in [0.1, 0.5, 2.0] {
            assert!((fast.centreline(t) - newt.centreline(t)).abs() < 1e-4);
        }
    }
}
