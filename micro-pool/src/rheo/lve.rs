//! Linear viscoelasticity (SPEC §4.2): G(t) from a small step strain and from the
//! equilibrium stress autocorrelation (Green–Kubo, multiple-tau correlator), G′, G″, the
//! terminal time, ⟨τ⟩w, the G′ = G″ crossover, G(0+) and η0.
//!
//! Step strain: two copies of the equilibrated ensembles are sheared by +γ and −γ in one
//! step and then relax at κ = 0 with the SAME random numbers (the streams are keyed on
//! seed, particle and step), and G(t) = (σxy⁺ − σxy⁻)/(2γ): the equilibrium noise and the
//! O(γ²) term cancel, which cuts the statistical error by a large factor.
//!
//! Green–Kubo normalisation: with the per-chain stress σ = σe ⟨Σ r rᵀ/|r|⟩ and
//! σe = 3 ν kT (the tension 3kT/a of a primitive-path strand), G(t) = (V/kT)⟨σxy(t)σxy(0)⟩
//! becomes G(t)/σe = 3 Np ⟨σ̄xy(t) σ̄xy(0)⟩ for an ensemble of Np chains with mean stress
//! σ̄ (per chain). Averaged over the five independent traceless components (xy, xz, yz,
//! (xx − yy)/2, (xx + yy − 2zz)/(2√3)). The dynamics is not exactly fluctuation–
//! dissipation consistent (SPEC §3.1: GK η0 ≈ 20 % below step strain), so η0 for the
//! macro scaling comes from the step strain.

use super::bulk::{Bulk, steps_for};
use super::correlator::Correlator;
use super::maxwell::{Spectrum, fit, log_times};
use super::stats::{mean, sem};
use crate::math::{Mat3, Real};
use crate::models::slip_link::SlipLinkParams;
use serde::{Deserialize, Serialize};

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LveConfig {
    /// Model parameters.
    pub params: SlipLinkParams,
    /// Independent ensembles.
    pub ensembles: usize,
    /// Time step (τe).
    pub dt: Real,
    /// Equilibration (τe).
    pub t_equil: Real,
    /// Step strain γ (small: linear response).
    pub strain: Real,
    /// Relaxation time recorded after the step (τe).
    pub t_step: Real,
    /// Green–Kubo sampling time (τe); 0 skips it.
    pub t_gk: Real,
    /// Sampling interval of the stress for Green–Kubo (τe).
    pub gk_every: Real,
    /// Run seed.
    pub seed: u64,
}

/// G(t) from one method, with its fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Relaxation {
    /// (t, G, standard error) samples (σe per chain).
    pub g: Vec<[Real; 3]>,
    /// Multi-mode Maxwell fit.
    pub spectrum: Spectrum,
    /// η0 = ∫ G dt (σe τe per chain), from the fit.
    pub eta0: Real,
    /// ⟨τ⟩w = ∫ t G / ∫ G (τe).
    pub tau_w: Real,
    /// 1/ω at G′ = G″ (τe).
    pub crossover: Real,
    /// Terminal time: exponential fit of G(t) for t > 2 τR (τe).
    pub tau_terminal: Real,
    /// Jackknife error of η0.
    pub eta0_err: Real,
    /// Jackknife error of ⟨τ⟩w.
    pub tau_w_err: Real,
    /// Jackknife error of the crossover.
    pub crossover_err: Real,
    /// Jackknife error of the terminal time.
    pub tau_terminal_err: Real,
}

/// What it measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LveResult {
    /// The configuration.
    pub config: LveConfig,
    /// Step strain.
    pub step: Relaxation,
    /// G(0+) from the first sample after the step (σe per chain).
    pub g0: Real,
    /// Standard error of G(0+).
    pub g0_err: Real,
    /// Green–Kubo (if run).
    pub gk: Option<Relaxation>,
}

/// The fit of one G(t): (spectrum, η0, ⟨τ⟩w, crossover, terminal time).
fn analyse(g: &[[Real; 3]], tau_r: Real) -> (Spectrum, [Real; 4]) {
    let samples: Vec<(Real, Real, Real)> = g
        .iter()
        .filter(|s| s[0] > 0.0)
        .map(|s| {
            (
                s[0],
                s[1],
                1.0 / (s[2] * s[2] + 1e-6 * s[1].abs().max(1e-3).powi(2)),
            )
        })
        .collect();
    let tmax = g.last().map(|s| s[0]).unwrap_or(1.0);
    let spectrum = fit(&samples, &log_times(0.1, (4.0 * tmax).max(10.0), 3));
    // Terminal fit: weighted regression of ln G on t from 2τR until G first falls
    // below 3 standard errors.
    let term: Vec<(Real, Real, Real)> = g
        .iter()
        .filter(|s| s[0] > 2.0 * tau_r)
        .take_while(|s| s[1] > 3.0 * s[2] && s[1] > 0.0)
        .map(|s| (s[0], s[1].ln(), (s[1] / s[2]).powi(2)))
        .collect();
    let tau_terminal = if term.len() >= 3 {
        let sw: Real = term.iter().map(|s| s.2).sum();
        let mt = term.iter().map(|s| s.2 * s.0).sum::<Real>() / sw;
        let my = term.iter().map(|s| s.2 * s.1).sum::<Real>() / sw;
        let sxy: Real = term.iter().map(|s| s.2 * (s.0 - mt) * (s.1 - my)).sum();
        let sxx: Real = term.iter().map(|s| s.2 * (s.0 - mt).powi(2)).sum();
        -sxx / sxy
    } else {
        Real::NAN
    };
    let v = [
        spectrum.eta0(),
        spectrum.tau_w(),
        spectrum.crossover(),
        tau_terminal,
    ];
    (spectrum, v)
}

/// G(t) from per-ensemble samples `per[e][j]` at `times[j]`: mean, standard error, fit,
/// and jackknife errors (leave one ensemble out) of the fitted numbers.
fn relaxation(times: &[Real], per: &[Vec<Real>], tau_r: Real) -> Relaxation {
    let k = per.len();
    let col = |j: usize| -> Vec<Real> { per.iter().map(|p| p[j]).collect() };
    let g: Vec<[Real; 3]> = (0..times.len())
        .map(|j| [times[j], mean(&col(j)), sem(&col(j))])
        .collect();
    let (spectrum, v) = analyse(&g, tau_r);
    let mut err = [Real::NAN; 4];
    if k >= 3 {
        let jk: Vec<[Real; 4]> = (0..k)
            .map(|e| {
                let ge: Vec<[Real; 3]> = g
                    .iter()
                    .enumerate()
                    .map(|(j, s)| [s[0], (s[1] * k as Real - per[e][j]) / (k - 1) as Real, s[2]])
                    .collect();
                analyse(&ge, tau_r).1
            })
            .collect();
        for (q, e) in err.iter_mut().enumerate() {
            let m = jk.iter().map(|x| x[q]).sum::<Real>() / k as Real;
            *e = ((k - 1) as Real / k as Real
                * jk.iter().map(|x| (x[q] - m).powi(2)).sum::<Real>())
            .sqrt();
        }
    }
    Relaxation {
        eta0: v[0],
        tau_w: v[1],
        crossover: v[2],
        tau_terminal: v[3],
        eta0_err: err[0],
        tau_w_err: err[1],
        crossover_err: err[2],
        tau_terminal_err: err[3],
        spectrum,
        g,
    }
}

/// Log-spaced sample steps: every step up to 20, then ~20 per decade.
fn sample_steps(n: u64) -> Vec<u64> {
    let mut v: Vec<u64> = (1..=20.min(n)).collect();
    let mut x = 20.0f64;
    while (x as u64) < n {
        x *= 10f64.powf(1.0 / 20.0);
        let s = (x as u64).min(n);
        if s > *v.last().expect("non-empty") {
            v.push(s);
        }
    }
    v
}

/// Runs the step strain (and Green–Kubo when `t_gk` > 0).
pub fn run(cfg: &LveConfig, mut log: impl FnMut(&str)) -> LveResult {
    let tau_r = cfg.params.z0 * cfg.params.z0;
    let mut eq = Bulk::new(&cfg.params, cfg.ensembles, cfg.dt, cfg.seed);
    log(&format!(
        "equilibrating {} × {} chains for {} τe",
        cfg.ensembles, cfg.params.chains, cfg.t_equil
    ));
    eq.run(&Mat3::zeros(), steps_for(cfg.t_equil, cfg.dt));
    let k = cfg.ensembles;
    // Step strain ±γ with shared noise.
    let (mut up, mut down) = (eq.fork(), eq.fork());
    let mut kp = Mat3::zeros();
    kp[(0, 1)] = cfg.strain / cfg.dt;
    up.step(&kp);
    down.step(&(-kp));
    let n = steps_for(cfg.t_step, cfg.dt);
    let marks = sample_steps(n);
    let mut times = Vec::with_capacity(marks.len());
    let mut per: Vec<Vec<Real>> = vec![Vec::with_capacity(marks.len()); k];
    let mut record = |t: Real, up: &Bulk, down: &Bulk| {
        times.push(t);
        for (e, p) in per.iter_mut().enumerate() {
            p.push((up.sigma[e][(0, 1)] - down.sigma[e][(0, 1)]) / (2.0 * cfg.strain));
        }
    };
    record(cfg.dt, &up, &down);
    let zero = Mat3::zeros();
    let mut done = 1u64;
    for &m in marks.iter().skip(1) {
        while done < m {
            up.step(&zero);
            down.step(&zero);
            done += 1;
        }
        record(m as Real * cfg.dt, &up, &down);
    }
    let g0: Vec<Real> = per.iter().map(|p| p[0]).collect();
    let (g0m, g0e) = (mean(&g0), sem(&g0));
    log(&format!(
        "step strain γ = {}: G(0+) = {g0m:.4} ± {g0e:.4}",
        cfg.strain
    ));
    let step = relaxation(&times, &per, tau_r);
    log(&format!(
        "step strain: η0 = {:.2} ± {:.2}, ⟨τ⟩w = {:.1} ± {:.1}, 1/ω× = {:.1} ± {:.1}, terminal {:.1} ± {:.1}",
        step.eta0,
        step.eta0_err,
        step.tau_w,
        step.tau_w_err,
        step.crossover,
        step.crossover_err,
        step.tau_terminal,
        step.tau_terminal_err
    ));
    let gk = (cfg.t_gk > 0.0).then(|| {
        let every = steps_for(cfg.gk_every, cfg.dt);
        let np = cfg.params.chains as Real;
        let mut cors: Vec<Correlator> = (0..k).map(|_| Correlator::new(16, 2, 24, 5)).collect();
        let mut b = eq.fork();
        let n = steps_for(cfg.t_gk, cfg.dt);
        let s3 = 1.0 / (2.0 * 3f64.sqrt());
        for i in 0..n {
            b.step(&zero);
            if (i + 1) % every == 0 {
                for (c, s) in cors.iter_mut().zip(&b.sigma) {
                    c.add(&[
                        s[(0, 1)],
                        s[(0, 2)],
                        s[(1, 2)],
                        0.5 * (s[(0, 0)] - s[(1, 1)]),
                        s3 * (s[(0, 0)] + s[(1, 1)] - 2.0 * s[(2, 2)]),
                    ]);
                }
            }
        }
        let res: Vec<Vec<(Real, Real)>> = cors.iter().map(|c| c.result()).collect();
        let tmax = cfg.t_gk / 10.0;
        let keep: Vec<usize> =
            (0..res[0].len()).filter(|&j| res[0][j].0 * every as Real * cfg.dt <= tmax).collect();
        let times: Vec<Real> = keep.iter().map(|&j| res[0][j].0 * every as Real * cfg.dt).collect();
        let per: Vec<Vec<Real>> =
            res.iter().map(|r| keep.iter().map(|&j| 3.0 * np * r[j].1).collect()).collect();
        let r = relaxation(&times, &per, tau_r);
        log(&format!(
            "Green–Kubo: G(0) = {:.4}, η0 = {:.2} ± {:.2}, ⟨τ⟩w = {:.1} ± {:.1}, 1/ω× = {:.1} ± {:.1}, terminal {:.1} ± {:.1}",
            r.g.first().map(|s| s[1]).unwrap_or(Real::NAN),
            r.eta0,
            r.eta0_err,
            r.tau_w,
            r.tau_w_err,
            r.crossover,
            r.crossover_err,
            r.tau_terminal,
            r.tau_terminal_err
        ));
        r
    });
    LveResult {
        config: cfg.clone(),
        g0: g0m,
        g0_err: g0e,
        step,
        gk,
    }
}
