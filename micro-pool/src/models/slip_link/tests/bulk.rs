//! Equilibrium and bulk-rheology statistics of the slip-link model against SPEC §3.1 and
//! the cached bulk numbers (`micro-pool/data/slip_link_cache.json`).
use super::*;
use crate::rheo::equilibrium::{EquilibriumConfig, run};

/// Equilibrium isotropy S = I/3 within the statistical error, and ⟨Z⟩, sd(Z) against the
/// SPEC §3.1 numbers. Δt = 0.05 (SPEC §3.1: same statistics as 0.005 for these rules).
fn equilibrium(
    a_create: Real,
    ensembles: usize,
    chains: usize,
    t_equil: Real,
    t_run: Real,
    dt: Real,
) -> crate::rheo::equilibrium::EquilibriumResult {
    let mut p = SlipLinkParams::new(7.0, chains);
    p.a_create = a_create;
    run(
        &EquilibriumConfig {
            params: p,
            ensembles,
            dt,
            t_equil,
            t_run,
            sample_every: 5.0,
            seed: 77,
        },
        |_| {},
    )
}

fn assert_equilibrium(
    r: &crate::rheo::equilibrium::EquilibriumResult,
    z: Real,
    z_tol: Real,
    sd: Real,
    sd_tol: Real,
) {
    println!(
        "a-create {}: ⟨Z⟩ = {:.3} ± {:.3}, sd {:.3} ± {:.3}, var/mean {:.3}, S diag {:?}",
        r.config.params.a_create,
        r.z_mean,
        r.z_mean_err,
        r.z_sd,
        r.z_sd_err,
        r.var_over_mean,
        r.s_diag
    );
    assert!(
        (r.z_mean - z).abs() <= z_tol,
        "⟨Z⟩ = {} ± {}",
        r.z_mean,
        r.z_mean_err
    );
    assert!(
        (r.z_sd - sd).abs() <= sd_tol,
        "sd(Z) = {} ± {}",
        r.z_sd,
        r.z_sd_err
    );
    // Isotropy: each diagonal of S within 4 standard errors of 1/3 (the error from the
    // off-diagonals' scatter about 0, 3 per ensemble: see `s_diag_err`).
    let err = r.s_diag_err;
    println!("S diag error {err:.2e}");
    assert!(
        err > 0.0 && err < 0.01,
        "S diag error {err}: too few samples"
    );
    for s in r.s_diag {
        assert!(
            (s - 1.0 / 3.0).abs() < 4.0 * err,
            "S diag {:?} (err {err})",
            r.s_diag
        );
    }
}

#[test]
fn equilibrium_statistics_fast() {
    // 8 × 200 chains, 600 τe equilibration and 1200 τe sampling at Δt = 0.05: ⟨Z⟩ is
    // known to ≈ ±0.03 (between-ensemble scatter plus residual drift), each diagonal of S
    // to ≈ ±0.002; the targets are the project's ±0.3 around 8.0 and 2.4.
    let r = equilibrium(4.0 / 3.0, 8, 200, 600.0, 1200.0, 0.05);
    assert_equilibrium(&r, 8.0, 0.3, 2.4, 0.3);
}

#[test]
#[ignore = "statistics: ~1 min release; cargo test --release -p micro-pool slip_link -- --ignored"]
fn equilibrium_statistics_a_create_4_3() {
    // 8 × 250 chains, 1500 τe equilibration, 2000 τe sampling every 5 τe at Δt = 0.005:
    // between-ensemble standard error of ⟨Z⟩ ≈ 0.015, of sd(Z) ≈ 0.02. SPEC §3.1 reference
    // 7.9 ± 2.5; project target 8.0 ± 0.3 and 2.4 ± 0.3.
    let r = equilibrium(4.0 / 3.0, 8, 250, 1500.0, 2000.0, 0.005);
    assert_equilibrium(&r, 8.0, 0.3, 2.4, 0.3);
    assert!((r.z_mean - 7.9).abs() < 0.1, "reference 7.9: {}", r.z_mean);
}

#[test]
#[ignore = "statistics: ~1 min release; cargo test --release -p micro-pool slip_link -- --ignored"]
fn equilibrium_statistics_literal_rules() {
    // a-create = 1 with the CR merge leaving the ends alone: SPEC §3.1 reference
    // ⟨Z⟩ = 10.4 ± 3.1, var/mean 0.93, mean strand 0.61 a, ⟨s_head⟩ 0.50 a, sd(L) 1.52 a.
    // 8 × 250 chains, 1500 + 2000 τe at Δt = 0.005: standard errors ≈ 0.015 (⟨Z⟩),
    // 0.01 (sd); the tolerance 0.1 covers those and the reference's rounding (±0.05).
    let r = equilibrium(1.0, 8, 250, 1500.0, 2000.0, 0.005);
    assert_equilibrium(&r, 10.4, 0.1, 3.1, 0.1);
    assert!(
        (r.strand_mean - 0.61).abs() < 0.02,
        "strand {}",
        r.strand_mean
    );
    assert!((r.s_end_mean - 0.50).abs() < 0.02, "s_end {}", r.s_end_mean);
    assert!((r.l_sd - 1.52).abs() < 0.05, "sd(L) {}", r.l_sd);
}

#[test]
fn literal_rules_fast() {
    // a-create = 1, 8 × 200 chains, 600 + 1200 τe at Δt = 0.05 (standard error of ⟨Z⟩
    // ≈ 0.03): the literal rules give 10.4 ± 3.1 (SPEC §3.1); tolerance 0.3.
    let r = equilibrium(1.0, 8, 200, 600.0, 1200.0, 0.05);
    assert_equilibrium(&r, 10.4, 0.3, 3.1, 0.3);
}

fn cheap_params(
    chains: usize,
    time: Real,
    separation: Real,
    per_template: usize,
) -> SlipLinkParams {
    let mut p = SlipLinkParams::new(7.0, chains);
    p.equilibration = Some(equilibration::Equilibration {
        time,
        separation,
        per_template,
        dt: 0.05,
    });
    p
}

#[test]
fn cheap_equilibration_does_not_depend_on_the_split() {
    let p = cheap_params(40, 30.0, 5.0, 4);
    let whole = SlipLink::new(p.clone(), 0, 7, 5);
    let a = SlipLink::new(p.clone(), 0, 3, 5);
    let b = SlipLink::new(p, 3, 4, 5);
    let joined: Vec<_> = a.ensembles().iter().chain(b.ensembles()).cloned().collect();
    assert_eq!(whole.ensembles(), &joined[..]);
    check_all(&whole);
}

#[test]
fn cheap_equilibration_gives_the_equilibrium_statistics() {
    // 2 templates × 6 snapshots of 200 chains, 600 τe equilibration, 100 τe apart; then
    // the same statistics as individually equilibrated ensembles (SPEC §3.1 numbers at
    // a-create 4/3: ⟨Z⟩ = 7.9, sd 2.5; the project's ±0.3) and isotropy within 2 %.
    let p = cheap_params(200, 600.0, 100.0, 6);
    let m = SlipLink::new(p, 0, 12, 9);
    check_all(&m);
    let (mut z, mut z2, mut n) = (0.0, 0.0, 0.0);
    let mut s = Mat3::zeros();
    for e in m.ensembles() {
        for c in 0..e.chains() {
            let l = e.links(c) as Real;
            z += l;
            z2 += l * l;
            n += 1.0;
        }
        s += e.raw_stress();
    }
    let (zm, sd) = (z / n, (z2 / n - (z / n).powi(2)).sqrt());
    println!("cheap equilibration: ⟨Z⟩ = {zm:.3}, sd {sd:.3}, stress {s}");
    assert!(
        (zm - 8.0).abs() < 0.3 && (sd - 2.4).abs() < 0.3,
        "⟨Z⟩ {zm}, sd {sd}"
    );
    let tr = s.trace();
    for i in 0..3 {
        assert!((s[(i, i)] / tr - 1.0 / 3.0).abs() < 0.02, "S = {}", s / tr);
    }
}

#[test]
fn cache_holds_the_paper_parameter_set() {
    let p = SlipLinkParams::new(7.0, 1000);
    let e = p.cached().expect("cache entry for z0 = 7, a-create = 4/3");
    assert!(e.eta0.is_some() && e.tau_d.is_some() && e.sigma_eq.is_some());
    assert_eq!(p.eta0(), e.eta0.unwrap()[0]);
    assert_eq!(p.relaxation_times().tau_d, e.tau_d.unwrap()[0]);
    assert_eq!(p.sigma_eq(), e.sigma_eq.unwrap()[0]);
}

/// The `paper` preset changes the sliding diffusion alone, by 3/π², and has cache
/// entries of its own: a literal entry never answers for it.
#[test]
fn the_paper_preset_scales_the_sliding_diffusion_only() {
    let lit = SlipLinkParams::new(7.0, 100);
    let paper = SlipLinkParams {
        preset: Preset::Paper,
        ..lit.clone()
    };
    let (a, b) = (lit.consts(), paper.consts());
    assert!((b.dc / a.dc - 3.0 / (std::f64::consts::PI.powi(2))).abs() < 1e-15);
    assert_eq!(
        (a.l0, a.inv_tau_r, a.a_create, a.z0),
        (b.l0, b.inv_tau_r, b.a_create, b.z0)
    );
    let e = paper.cached().expect("a cache entry for the paper preset");
    assert_eq!(e.preset, Preset::Paper);
    assert_ne!(e.eta0, lit.cached().unwrap().eta0);
    // Parsed from a config table.
    let t: SlipLinkParams = toml::from_str("z0 = 7.0\nchains = 10\npreset = \"paper\"").unwrap();
    assert_eq!(t.preset, Preset::Paper);
    assert!(toml::from_str::<SlipLinkParams>("z0 = 7.0\nchains = 10\npreset = \"pape\"").is_err());
    // Each set has its own committed Rolie-Poly stand-in, fitted to its own melt.
    assert!(lit.default_fit_applies() && paper.default_fit_applies());
}

/// `stress-scale = "paper"` divides the macro stress by the paper's stated η0(p), 22.1 σe
/// τe per entanglement = 22.1 Z0 per chain, whatever the preset; `measured` by the
/// cache's value of the set; an explicit `eta0` excludes it.
#[test]
fn the_paper_stress_scale_is_the_papers_eta0_per_chain() {
    let lit = SlipLinkParams::new(7.0, 100);
    assert_eq!(lit.stress_scale, StressScale::Measured);
    assert_eq!(lit.eta0(), lit.cached().unwrap().eta0.unwrap()[0]);
    for preset in [Preset::Literal, Preset::Paper] {
        let p = SlipLinkParams {
            preset,
            stress_scale: StressScale::Paper,
            ..lit.clone()
        };
        assert!((p.eta0() - 154.7).abs() < 1e-9, "{}", p.eta0());
        assert_eq!(p.measured_eta0(), p.cached().unwrap().eta0.unwrap()[0]);
        p.validate().unwrap();
    }
    let t: SlipLinkParams =
        toml::from_str("z0 = 7.0\nchains = 10\nstress-scale = \"paper\"").unwrap();
    assert_eq!(t.stress_scale, StressScale::Paper);
    let both = SlipLinkParams {
        eta0: Some(200.0),
        stress_scale: StressScale::Paper,
        ..lit.clone()
    };
    assert!(both.validate().is_err());
    // The default is not written into resolved configs (their hashes stay as they were).
    assert!(!toml::to_string(&lit).unwrap().contains("stress-scale"));
}

#[test]
fn cached_sigma_eq_matches_a_fresh_measurement() {
    // 2 × 200 chains, 600 + 600 τe at Δt = 0.05 (between-ensemble error ≈ 0.005):
    // within 4 combined standard errors of the cache.
    let p = SlipLinkParams::new(7.0, 200);
    let [c, ce] = p.cached().unwrap().sigma_eq.unwrap();
    let r = equilibrium(4.0 / 3.0, 4, 200, 600.0, 600.0, 0.05);
    let err = (ce * ce + r.sigma_eq_err * r.sigma_eq_err).sqrt();
    assert!(
        (r.sigma_eq - c).abs() < 4.0 * err.max(0.003),
        "σ_eq {} ± {} vs cache {c} ± {ce}",
        r.sigma_eq,
        r.sigma_eq_err
    );
}

/// A fresh step strain (±0.3 with shared noise, 8 × 150 chains at Δt = 0.05, `t_equil`
/// of equilibration, `t_step` after the step) against the cached η0 of `p`'s set: within
/// 3 combined errors.
fn fresh_eta0_matches_the_cache(p: SlipLinkParams, t_equil: Real, t_step: Real) {
    use crate::rheo::lve::{LveConfig, run};
    let [c, ce] = p.cached().unwrap().eta0.unwrap();
    let r = run(
        &LveConfig {
            params: p,
            ensembles: 8,
            dt: 0.05,
            t_equil,
            strain: 0.3,
            t_step,
            t_gk: 0.0,
            gk_every: 1.0,
            seed: 99,
        },
        |_| {},
    );
    let err = (ce * ce + r.step.eta0_err * r.step.eta0_err).sqrt();
    println!(
        "fresh η0 = {} ± {}, cache {c} ± {ce}",
        r.step.eta0, r.step.eta0_err
    );
    assert!(
        (r.step.eta0 - c).abs() < 3.0 * err,
        "η0 {} ± {} vs cache {c} ± {ce}",
        r.step.eta0,
        r.step.eta0_err
    );
}

#[test]
fn cached_eta0_matches_a_fresh_step_strain() {
    // 600 τe equilibration, 2000 τe after the step: jackknife error ≈ 15 % of η0.
    fresh_eta0_matches_the_cache(SlipLinkParams::new(7.0, 150), 600.0, 2000.0);
}

#[test]
fn cached_eta0_of_the_paper_preset_matches_a_fresh_step_strain() {
    // The paper preset's τd ≈ 480 τe needs longer: 1500 τe equilibration, 3000 τe after
    // the step (jackknife error ≈ 20 % of η0).
    let p = SlipLinkParams {
        preset: Preset::Paper,
        ..SlipLinkParams::new(7.0, 150)
    };
    fresh_eta0_matches_the_cache(p, 1500.0, 3000.0);
}

#[test]
fn rheology_does_not_depend_on_strand_storage_precision() {
    // f32 strand storage (24-bit mantissa) against a 10-bit mantissa, 8000× coarser:
    // if steady shear at γ̇τe = 1e-2 (Wi ≈ 2.5: strand pass, rebases, events) and the
    // equilibrium ⟨Z⟩ and σ_eq do not move beyond their statistical errors with the
    // coarse storage, f32 rounding cannot move them either. 6 × 150 chains, 300 τe
    // equilibration, then 400 τe of shear at Δt = 0.05, averaged over the last 200 τe;
    // errors between ensembles; tolerance 4 combined standard errors.
    let a = sheared_statistics(false, 0.0);
    let b = sheared_statistics(true, 0.0);
    compare_statistics(&[
        ("⟨Z⟩", &a.z_rest, &b.z_rest),
        ("σ_eq", &a.sigma_eq, &b.sigma_eq),
        ("σxy at 1e-2", &a.sxy, &b.sxy),
    ]);
}

#[test]
fn rheology_does_not_depend_on_the_lazy_strand_pass() {
    // A strand pass every step against passes only once the strain since the last
    // exceeds 1e-3 (at γ̇τe = 1e-2, Δt = 0.05: every other step), same statistics as the
    // storage-precision test above; tolerance 4 combined standard errors. (The slower,
    // finer comparison over rates 1e-3 to 1e-1 is in the README, "The slip-link model".)
    let a = sheared_statistics(false, 0.0);
    let b = sheared_statistics(false, 1e-3);
    compare_statistics(&[
        ("σxy at 1e-2", &a.sxy, &b.sxy),
        ("N1 at 1e-2", &a.n1, &b.n1),
        ("⟨Z⟩ at 1e-2", &a.z_shear, &b.z_shear),
    ]);
}

/// Per-ensemble results of [`sheared_statistics`].
struct Sheared {
    z_rest: Vec<Real>,
    sigma_eq: Vec<Real>,
    sxy: Vec<Real>,
    n1: Vec<Real>,
    z_shear: Vec<Real>,
}

/// 6 × 150 chains: 300 τe at rest (⟨Z⟩ and σ_eq per ensemble), then 400 τe of shear at
/// γ̇τe = 1e-2, Δt = 0.05, σxy and N1 averaged over the last 200 τe, ⟨Z⟩ at the end.
fn sheared_statistics(coarse: bool, strand_strain: Real) -> Sheared {
    {
        let mut m = lazy_model(150, 6, 61, strand_strain);
        for e in m.ensembles_mut() {
            e.set_coarse_storage(coarse);
        }
        let rest = vec![Mat3::zeros(); 6];
        run_steps(&mut m, 0, 6000, 0.05, &rest);
        let sig: Vec<Real> = m
            .ensembles()
            .iter()
            .map(|e| e.raw_stress().trace() / 3.0)
            .collect();
        let mean_z = |m: &SlipLink| -> Vec<Real> {
            m.ensembles()
                .iter()
                .map(|e| {
                    (0..e.chains()).map(|c| e.links(c) as Real).sum::<Real>() / e.chains() as Real
                })
                .collect()
        };
        let z = mean_z(&m);
        let k = vec![shear(0.01); 6];
        let mut sxy = vec![0.0; 6];
        let mut n1 = vec![0.0; 6];
        let mut s = vec![Mat3::zeros(); 6];
        for step in 6000..14000 {
            let ctx = StepCtx {
                step,
                time: step as Real * 0.05,
                dt: 0.05,
                seed: 11,
            };
            m.advance(&ctx, &k, &mut s).unwrap();
            if step >= 10000 {
                for ((a, b), x) in sxy.iter_mut().zip(n1.iter_mut()).zip(&s) {
                    *a += x[(0, 1)] / 4000.0;
                    *b += (x[(0, 0)] - x[(1, 1)]) / 4000.0;
                }
            }
        }
        if !coarse {
            // (The coarse pieces of a split no longer sum to the cached length within
            // the f32 tolerance of the check.)
            check_all(&m);
        }
        Sheared {
            z_rest: z,
            sigma_eq: sig,
            sxy,
            n1,
            z_shear: mean_z(&m),
        }
    }
}

/// Asserts each pair of per-ensemble samples has the same mean within 4 combined
/// standard errors.
fn compare_statistics(pairs: &[(&str, &Vec<Real>, &Vec<Real>)]) {
    use crate::rheo::stats::{mean, sem};
    for &(name, a, b) in pairs {
        let err = (sem(a).powi(2) + sem(b).powi(2)).sqrt();
        println!(
            "{name}: {:.4} ± {:.4} against {:.4} ± {:.4}",
            mean(a),
            sem(a),
            mean(b),
            sem(b)
        );
        assert!(
            (mean(a) - mean(b)).abs() < 4.0 * err,
            "{name}: {} vs {} (err {err})",
            mean(a),
            mean(b)
        );
    }
}
