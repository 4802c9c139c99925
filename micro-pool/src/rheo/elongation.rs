//! Transient uniaxial elongation (SPEC §4.4, §4.5): κ = diag(ε̇, −ε̇/2, −ε̇/2) from rest,
//! η_E+(t) = (σxx − (σyy + σzz)/2)/ε̇ against 3η0+(t) = 3∫0^t G from the LVE spectrum,
//! with the hooking rate and ⟨s_end⟩ over the run's last part.

use super::bulk::{Bulk, steps_for};
use super::maxwell::Spectrum;
use super::stats::{mean, sem};
use crate::math::{Mat3, Real};
use crate::models::slip_link::SlipLinkParams;
use serde::{Deserialize, Serialize};

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ElongationConfig {
    /// Model parameters.
    pub params: SlipLinkParams,
    /// Independent ensembles.
    pub ensembles: usize,
    /// Time step (τe).
    pub dt: Real,
    /// Equilibration (τe).
    pub t_equil: Real,
    /// Elongation rates ε̇ τe.
    pub rates: Vec<Real>,
    /// Hencky strain to reach (the run lasts strain/ε̇, at most `t_max`).
    pub strain: Real,
    /// Longest run (τe).
    pub t_max: Real,
    /// Sampling interval (τe).
    pub sample_every: Real,
    /// Run seed.
    pub seed: u64,
}

/// One rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ElongationRun {
    /// ε̇ τe.
    pub rate: Real,
    /// (t, η_E+, standard error, ⟨Z⟩) samples.
    pub series: Vec<[Real; 4]>,
    /// Survived hookings per chain per τe over the second half.
    pub hooking: Real,
    /// Raw hookings per chain per τe over the second half.
    pub hooking_raw: Real,
    /// ⟨s_end⟩ over the second half.
    pub s_end: Real,
}

/// 3η0+(t) = 3 Σ g τ (1 − e^{−t/τ}).
pub fn trouton_lve(s: &Spectrum, t: Real) -> Real {
    3.0 * s
        .g
        .iter()
        .zip(&s.tau)
        .map(|(g, tau)| g * tau * (1.0 - (-t / tau).exp()))
        .sum::<Real>()
}

/// Runs every rate from one equilibrated state.
pub fn run(cfg: &ElongationConfig, mut log: impl FnMut(&str)) -> Vec<ElongationRun> {
    let mut eq = Bulk::new(&cfg.params, cfg.ensembles, cfg.dt, cfg.seed);
    log(&format!(
        "equilibrating {} × {} chains for {} τe",
        cfg.ensembles, cfg.params.chains, cfg.t_equil
    ));
    eq.run(&Mat3::zeros(), steps_for(cfg.t_equil, cfg.dt));
    let k = cfg.ensembles;
    let mut out = Vec::new();
    for &rate in cfg.rates.iter().filter(|r| **r > 0.0) {
        let mut b = eq.fork();
        let kappa = Mat3::from_diagonal(&nalgebra::Vector3::new(rate, -0.5 * rate, -0.5 * rate));
        let t_total = (cfg.strain / rate).min(cfg.t_max);
        let n = steps_for(t_total, cfg.dt);
        let every = steps_for(cfg.sample_every, cfg.dt);
        let mut series = Vec::new();
        let (mut h0, mut se, mut ns): ((u64, u64), Real, Real) = ((0, 0), 0.0, 0.0);
        for i in 0..n {
            b.step(&kappa);
            if i + 1 == n / 2 {
                h0 = b.hook_counts();
            }
            if (i + 1) % every == 0 || i + 1 == n {
                let eta: Vec<Real> = b
                    .sigma
                    .iter()
                    .map(|s| (s[(0, 0)] - 0.5 * (s[(1, 1)] + s[(2, 2)])) / rate)
                    .collect();
                series.push([
                    (i + 1) as Real * cfg.dt,
                    mean(&eta),
                    sem(&eta),
                    mean(&b.z_per_ensemble()),
                ]);
                if i + 1 > n / 2 {
                    se += mean(&b.s_end_per_ensemble());
                    ns += 1.0;
                }
            }
        }
        let h1 = b.hook_counts();
        let norm = (k * cfg.params.chains) as Real * (n - n / 2) as Real * cfg.dt;
        let r = ElongationRun {
            rate,
            series,
            hooking: (h1.1 - h0.1) as Real / norm,
            hooking_raw: (h1.0 - h0.0) as Real / norm,
            s_end: se / ns.max(1.0),
        };
        log(&format!(
            "ε̇ = {rate:.2e}: η_E+(t = {:.0}) = {:.1}, hooking {:.4}, ⟨s_end⟩ = {:.3}",
            t_total,
            r.series.last().map(|s| s[1]).unwrap_or(Real::NAN),
            r.hooking,
            r.s_end
        ));
        out.push(r);
    }
    out
}
