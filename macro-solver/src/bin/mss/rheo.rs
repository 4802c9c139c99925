//! `mss rheo ...`: bulk rheology of the slip-link melt (SPEC §4), each subcommand writing
//! CSV files and `summary.json` to `--out DIR`.

use anyhow::Context;
use macro_solver::output::plot::{Series, chart};
use micro_pool::models::slip_link::SlipLinkParams;
use micro_pool::rheo::{elongation, equilibrium, lve, shear};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Model and run options every rheology command shares.
#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// Z0.
    #[arg(long, default_value_t = 7.0)]
    pub z0: f64,
    /// a-create (a); 4/3 reproduces the paper's ⟨Z⟩eq, 1 is the literal rule.
    #[arg(long, default_value_t = 4.0 / 3.0)]
    pub a_create: f64,
    /// Give each end half of the CR merge defect.
    #[arg(long)]
    pub cr_defect_to_ends: bool,
    /// A hooking counts in the reported rate once its link has lived this long (τe).
    #[arg(long, default_value_t = 1.0)]
    pub hook_survival: f64,
    /// Parameter set: `literal` (the rules as written) or `paper` (Dc × 3/π²).
    #[arg(long, default_value = "literal", value_parser = ["literal", "paper"])]
    pub preset: String,
    /// Strain since the last strand pass below which a step under flow keeps the
    /// cached contour lengths and stress moment (0: a pass every step).
    #[arg(long, default_value_t = 1e-3)]
    pub strand_strain: f64,
    /// Chains per ensemble.
    #[arg(long, allow_negative_numbers = true, value_parser = crate::count, default_value_t = 500)]
    pub chains: usize,
    /// Independent ensembles.
    #[arg(long, allow_negative_numbers = true, value_parser = crate::count, default_value_t = 8)]
    pub ensembles: usize,
    /// Time step (τe).
    #[arg(long, default_value_t = 0.02)]
    pub dt: f64,
    /// Equilibration before measuring (τe).
    #[arg(long, default_value_t = 1500.0)]
    pub t_equil: f64,
    /// Run seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory.
    #[arg(long, default_value = "runs/rheo")]
    pub out: PathBuf,
}

impl Common {
    fn params(&self) -> anyhow::Result<SlipLinkParams> {
        let mut p = SlipLinkParams::new(self.z0, self.chains);
        p.a_create = self.a_create;
        p.cr_defect_to_ends = self.cr_defect_to_ends;
        p.hook_survival = self.hook_survival;
        p.preset = match self.preset.as_str() {
            "paper" => micro_pool::models::slip_link::Preset::Paper,
            _ => micro_pool::models::slip_link::Preset::Literal,
        };
        p.strand_strain = self.strand_strain;
        p.validate()?;
        Ok(p)
    }
}

/// `mss rheo` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum RheoCommand {
    /// ⟨Z⟩, sd(Z), P(Z) against Poisson, strand lengths, σ_eq, hooking rate.
    Equilibrium(EquilibriumArgs),
    /// Steady simple shear η(γ̇), N1, Z/⟨Z⟩eq, hooking rate and ⟨s_end⟩ against γ̇.
    Shear(ShearArgs),
    /// G(t) by step strain and Green–Kubo, G′, G″, τ, η0, G(0+).
    Lve(LveArgs),
    /// Transient uniaxial elongation η_E+(t) against 3η0+(t) from the LVE.
    Elongation(ElongationArgs),
    /// Rolie-Poly fitted to the slip-link melt: modes from `mss rheo lve`, β from
    /// `mss rheo shear`; writes rp_fit.json and a chart of RP against SL.
    RpFit(RpFitArgs),
}

/// Arguments of `mss rheo equilibrium`.
#[derive(Debug, clap::Args)]
pub struct EquilibriumArgs {
    /// Shared options.
    #[command(flatten)]
    pub common: Common,
    /// Sampling time (τe).
    #[arg(long, default_value_t = 2000.0)]
    pub t_run: f64,
    /// Sampling interval (τe).
    #[arg(long, default_value_t = 5.0)]
    pub sample_every: f64,
    /// Build the ensembles by the cheap equilibration (one template per 16
    /// particles, snapshots 150 τe apart, after --t-equil τe) and sample them with no
    /// further equilibration.
    #[arg(long)]
    pub cheap: bool,
}

/// Arguments of `mss rheo shear`.
#[derive(Debug, clap::Args)]
pub struct ShearArgs {
    /// Shared options.
    #[command(flatten)]
    pub common: Common,
    /// Shear rates γ̇ τe, comma separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1e-4,3e-4,1e-3,3e-3,1e-2,3e-2"
    )]
    pub rates: Vec<f64>,
    /// Minimum run time per rate (τe).
    #[arg(long, default_value_t = 3000.0)]
    pub t_min: f64,
    /// Strain per rate: each rate runs strain/γ̇, clamped to [t-min, t-max].
    #[arg(long, default_value_t = 30.0)]
    pub strain: f64,
    /// Maximum run time per rate (τe).
    #[arg(long, default_value_t = 6000.0)]
    pub t_max: f64,
    /// Fraction of each run discarded before averaging.
    #[arg(long, default_value_t = 0.4)]
    pub discard: f64,
    /// Longest relaxation time τd for Wi = γ̇ τd (τe); default: the cache value.
    #[arg(long)]
    pub tau_d: Option<f64>,
}

/// Arguments of `mss rheo lve`.
#[derive(Debug, clap::Args)]
pub struct LveArgs {
    /// Shared options.
    #[command(flatten)]
    pub common: Common,
    /// Step strain γ.
    #[arg(long, default_value_t = 0.2)]
    pub strain: f64,
    /// Relaxation time recorded after the step (τe).
    #[arg(long, default_value_t = 3000.0)]
    pub t_step: f64,
    /// Green–Kubo sampling time (τe); 0 skips it.
    #[arg(long, default_value_t = 10000.0)]
    pub t_gk: f64,
    /// Green–Kubo sampling interval (τe).
    #[arg(long, default_value_t = 0.2)]
    pub gk_every: f64,
}

/// Arguments of `mss rheo elongation`.
#[derive(Debug, clap::Args)]
pub struct ElongationArgs {
    /// Shared options.
    #[command(flatten)]
    pub common: Common,
    /// Elongation rates ε̇ τe, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "1e-3,5e-3,1e-2,1.5e-2")]
    pub rates: Vec<f64>,
    /// Hencky strain to reach.
    #[arg(long, default_value_t = 4.0)]
    pub strain: f64,
    /// Longest run (τe).
    #[arg(long, default_value_t = 4000.0)]
    pub t_max: f64,
    /// `summary.json` of `mss rheo lve` (its step-strain spectrum gives 3η0+(t)).
    #[arg(long)]
    pub lve: Option<PathBuf>,
}

/// Arguments of `mss rheo rp-fit`.
#[derive(Debug, clap::Args)]
pub struct RpFitArgs {
    /// `summary.json` of `mss rheo lve`.
    #[arg(long)]
    pub lve: PathBuf,
    /// Output directory of `mss rheo shear` (summary.json, startup.csv).
    #[arg(long)]
    pub shear: PathBuf,
    /// Z0 (τR = Z0² τe).
    #[arg(long, default_value_t = 7.0)]
    pub z0: f64,
    /// Output directory.
    #[arg(long, default_value = "runs/rheo-rp")]
    pub out: PathBuf,
}

/// Arguments of `mss rheo`.
#[derive(Debug, clap::Args)]
pub struct RheoArgs {
    /// What to measure.
    #[command(subcommand)]
    pub command: RheoCommand,
}

fn write(dir: &Path, name: &str, text: &str) -> anyhow::Result<()> {
    let p = dir.join(name);
    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))
}

fn progress(what: &'static str) -> impl FnMut(f64) {
    let mut last = -1.0;
    move |f: f64| {
        if f - last >= 0.1 {
            eprintln!("{what}: {:.0} %", 100.0 * f);
            last = f;
        }
    }
}

/// Runs a `mss rheo` command.
pub fn run(args: RheoArgs) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    match args.command {
        RheoCommand::Equilibrium(a) => equilibrium(a, t0)?,
        RheoCommand::Shear(a) => shear(a, t0)?,
        RheoCommand::Lve(a) => lve(a, t0)?,
        RheoCommand::Elongation(a) => elongation(a, t0)?,
        RheoCommand::RpFit(a) => rp_fit(&a.lve, &a.shear, a.z0, &a.out)?,
    }
    Ok(())
}

/// `mss rheo equilibrium`.
fn equilibrium(args: EquilibriumArgs, t0: std::time::Instant) -> anyhow::Result<()> {
    let EquilibriumArgs {
        common,
        t_run,
        sample_every,
        cheap,
    } = args;
    let mut params = common.params()?;
    if cheap {
        params.equilibration = Some(
            micro_pool::models::slip_link::equilibration::Equilibration {
                time: common.t_equil,
                ..Default::default()
            },
        );
    }
    let cfg = equilibrium::EquilibriumConfig {
        params,
        ensembles: common.ensembles,
        dt: common.dt,
        t_equil: if cheap { 0.0 } else { common.t_equil },
        t_run,
        sample_every,
        seed: common.seed,
    };
    std::fs::create_dir_all(&common.out)?;
    let r = equilibrium::run(&cfg, progress("equilibrium"));
    let mut z = String::from("z,p,poisson\n");
    for (i, p) in r.z_hist.iter().enumerate() {
        let _ = writeln!(z, "{i},{p:.6e},{:.6e}", r.poisson[i]);
    }
    write(&common.out, "z_distribution.csv", &z)?;
    let mut s = String::from("length,density\n");
    for (i, d) in r.strand_hist.iter().enumerate() {
        let _ = writeln!(
            s,
            "{:.4},{d:.6e}",
            (i as f64 + 0.5) * equilibrium::STRAND_BIN
        );
    }
    write(&common.out, "strand_lengths.csv", &s)?;
    let summary = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "z_mean": r.z_mean, "z_mean_err": r.z_mean_err,
        "z_sd": r.z_sd, "z_sd_err": r.z_sd_err, "var_over_mean": r.var_over_mean,
        "strand_mean": r.strand_mean, "s_end_mean": r.s_end_mean,
        "l_mean": r.l_mean, "l_sd": r.l_sd,
        "sigma_eq": r.sigma_eq, "sigma_eq_err": r.sigma_eq_err, "s_diag": r.s_diag, "s_diag_err": r.s_diag_err,
        "hooking_raw": r.hooking_raw, "hooking_survived": r.hooking_survived,
        "dehooking": r.dehooking, "samples": r.samples,
        "statistics": format!("{} ensembles × {} chains, {} samples every {} τe after {} τe, Δt = {}",
            cfg.ensembles, cfg.params.chains, r.samples, sample_every, cfg.t_equil, cfg.dt),
        "seconds": t0.elapsed().as_secs_f64(),
    });
    write(
        &common.out,
        "summary.json",
        &serde_json::to_string_pretty(&summary)?,
    )?;
    chart(
        &common.out.join("z_distribution.png"),
        &format!("P(Z), ⟨Z⟩ = {:.2} ± sd {:.2}", r.z_mean, r.z_sd),
        "Z (slip-links per chain)",
        "P(Z)",
        false,
        false,
        &[
            Series::dots(
                "slip-link",
                r.z_hist
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i as f64, *p))
                    .collect(),
            ),
            Series::line(
                "Poisson, same mean",
                r.poisson
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i as f64, *p))
                    .collect(),
            ),
        ],
    )?;
    chart(
        &common.out.join("strand_lengths.png"),
        &format!("strand lengths, mean {:.3} a", r.strand_mean),
        "|r| (a)",
        "density",
        false,
        false,
        &[Series::line(
            "slip-link",
            r.strand_hist
                .iter()
                .enumerate()
                .map(|(i, d)| ((i as f64 + 0.5) * equilibrium::STRAND_BIN, *d))
                .collect(),
        )],
    )?;
    println!(
        "⟨Z⟩ = {:.3} ± {:.3}, sd(Z) = {:.3} ± {:.3}, var/mean = {:.3}; strand {:.3} a, ⟨s_end⟩ = {:.3} a, sd(L) = {:.3} a; σ_eq = {:.4} ± {:.4}; hooking {:.4}/τe (raw {:.3}) → {}",
        r.z_mean,
        r.z_mean_err,
        r.z_sd,
        r.z_sd_err,
        r.var_over_mean,
        r.strand_mean,
        r.s_end_mean,
        r.l_sd,
        r.sigma_eq,
        r.sigma_eq_err,
        r.hooking_survived,
        r.hooking_raw,
        common.out.display()
    );
    Ok(())
}

/// `mss rheo shear`.
fn shear(args: ShearArgs, t0: std::time::Instant) -> anyhow::Result<()> {
    let ShearArgs {
        common,
        rates,
        t_min,
        strain,
        t_max,
        discard,
        tau_d,
    } = args;
    let params = common.params()?;
    let tau_d = tau_d.unwrap_or(params.relaxation_times().tau_d);
    let cfg = shear::ShearConfig {
        params,
        ensembles: common.ensembles,
        dt: common.dt,
        t_equil: common.t_equil,
        rates,
        t_min,
        t_max,
        strain,
        discard,
        sample_every: 5.0,
        seed: common.seed,
    };
    std::fs::create_dir_all(&common.out)?;
    let pts = shear::run(&cfg, |s| eprintln!("{s}"));
    let z_eq = pts[0].z;
    let mut csv = String::from(
        "rate,wi,wi_s,eta,eta_err,n1,n1_err,n2,z,z_err,z_over_zeq,lambda_max,theta,theta_err,s_end,hooking,hooking_raw,t_total,t_avg\n",
    );
    for p in &pts {
        let _ = writeln!(
            csv,
            "{:.4e},{:.4e},{:.4e},{:.5e},{:.3e},{:.5e},{:.3e},{:.4e},{:.5},{:.4},{:.5},{:.5},{:.3},{:.3},{:.5},{:.5},{:.5},{},{}",
            p.rate,
            p.rate * tau_d,
            0.5 * p.rate * tau_d,
            p.eta,
            p.eta_err,
            p.n1,
            p.n1_err,
            p.n2,
            p.z,
            p.z_err,
            p.z / z_eq,
            p.lambda_max,
            p.theta,
            p.theta_err,
            p.s_end,
            p.hooking,
            p.hooking_raw,
            p.t_total,
            p.t_avg
        );
    }
    write(&common.out, "steady_shear.csv", &csv)?;
    // Every rate starts from the same state with the same random numbers as the
    // rate-0 run: σxy − σxy(rest) removes the shared equilibrium fluctuation.
    let mut tr = String::from("rate,t,sxy_minus_rest,sxy,n1,z\n");
    let rest = &pts[0].series;
    for p in &pts {
        for (i, s) in p.series.iter().enumerate() {
            let d = rest.get(i).map(|r| s[1] - r[1]).unwrap_or(f64::NAN);
            let _ = writeln!(
                tr,
                "{:.4e},{},{:.5e},{:.5e},{:.5e},{:.5}",
                p.rate, s[0], d, s[1], s[2], s[3]
            );
        }
    }
    write(&common.out, "startup.csv", &tr)?;
    // η0 from the linear regime: the error-weighted mean of η over the rates with
    // Wi = γ̇ τd ≤ 0.1 (the lowest rate alone when none qualifies).
    let mut linear: Vec<&shear::ShearPoint> = pts
        .iter()
        .filter(|p| p.rate > 0.0 && p.rate * tau_d <= 0.1 && p.eta_err > 0.0)
        .collect();
    if linear.is_empty() {
        linear.extend(pts.iter().find(|p| p.rate > 0.0));
    }
    let w: f64 = linear.iter().map(|p| 1.0 / (p.eta_err * p.eta_err)).sum();
    let eta0 = linear
        .iter()
        .map(|p| p.eta / (p.eta_err * p.eta_err))
        .sum::<f64>()
        / w;
    let eta0_err = 1.0 / w.sqrt();
    println!(
        "η0 from steady shear (rates {:?}): {eta0:.1} ± {eta0_err:.1} per chain, {:.2} per entanglement",
        linear.iter().map(|p| p.rate).collect::<Vec<_>>(),
        eta0 / cfg.params.z0
    );
    let summary = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "tau_d": tau_d,
        "eta0_per_chain": eta0, "eta0_per_chain_err": eta0_err,
        "eta0_per_entanglement": eta0 / cfg.params.z0,
        "eta0_rates": linear.iter().map(|p| p.rate).collect::<Vec<_>>(),
        "z_eq": z_eq,
        "points": pts.iter().map(|p| serde_json::json!({
            "rate": p.rate, "wi": p.rate * tau_d, "eta": p.eta, "eta_err": p.eta_err,
            "n1": p.n1, "n1_err": p.n1_err, "n2": p.n2, "z_over_zeq": p.z / z_eq,
            "wi_s": 0.5 * p.rate * tau_d, "lambda_max": p.lambda_max,
            "theta": p.theta, "theta_err": p.theta_err,
            "hooking": p.hooking, "hooking_raw": p.hooking_raw, "s_end": p.s_end,
        })).collect::<Vec<_>>(),
        "statistics": format!("{} ensembles × {} chains, Δt = {}, each rate max({} τe, {}/γ̇), first {} discarded, errors between ensembles",
            cfg.ensembles, cfg.params.chains, cfg.dt, t_min, strain, discard),
        "seconds": t0.elapsed().as_secs_f64(),
    });
    write(
        &common.out,
        "summary.json",
        &serde_json::to_string_pretty(&summary)?,
    )?;
    shear_charts(&common.out, &pts, tau_d, z_eq)?;
    println!("wrote {}", common.out.display());
    Ok(())
}

/// The charts of `mss rheo shear`: η and N1/γ̇, Z/⟨Z⟩eq against Wi, the hooking rate.
fn shear_charts(
    out: &Path,
    pts: &[shear::ShearPoint],
    tau_d: f64,
    z_eq: f64,
) -> anyhow::Result<()> {
    let sheared: Vec<&shear::ShearPoint> = pts.iter().filter(|p| p.rate > 0.0).collect();
    chart(
        &out.join("steady_shear.png"),
        "steady shear: η and N1/γ̇ per chain",
        "γ̇ τe",
        "σe τe",
        true,
        true,
        &[
            Series::dots("η", sheared.iter().map(|p| (p.rate, p.eta)).collect()),
            Series::dots(
                "N1/γ̇",
                sheared.iter().map(|p| (p.rate, p.n1 / p.rate)).collect(),
            ),
        ],
    )?;
    chart(
        &out.join("z_vs_wi.png"),
        &format!("Z/⟨Z⟩eq against Wi = γ̇ τd (τd = {tau_d:.0} τe)"),
        "Wi",
        "Z/⟨Z⟩eq",
        true,
        false,
        &[Series::dots(
            "slip-link",
            sheared
                .iter()
                .map(|p| (p.rate * tau_d, p.z / z_eq))
                .collect(),
        )],
    )?;
    chart(
        &out.join("hooking.png"),
        "hooking rate (survival-filtered) and ⟨s_end⟩ against γ̇",
        "γ̇ τe",
        "per chain per τe  /  a",
        true,
        false,
        &[
            Series::dots(
                "hooking rate",
                sheared.iter().map(|p| (p.rate, p.hooking)).collect(),
            ),
            Series::dots(
                "⟨s_end⟩",
                sheared.iter().map(|p| (p.rate, p.s_end)).collect(),
            ),
        ],
    )?;
    Ok(())
}

/// `mss rheo lve`.
fn lve(args: LveArgs, t0: std::time::Instant) -> anyhow::Result<()> {
    let LveArgs {
        common,
        strain,
        t_step,
        t_gk,
        gk_every,
    } = args;
    let cfg = lve::LveConfig {
        params: common.params()?,
        ensembles: common.ensembles,
        dt: common.dt,
        t_equil: common.t_equil,
        strain,
        t_step,
        t_gk,
        gk_every,
        seed: common.seed,
    };
    std::fs::create_dir_all(&common.out)?;
    let r = lve::run(&cfg, |s| eprintln!("{s}"));
    let mut g = String::from("method,t,g,g_err,g_fit\n");
    for (name, rel) in
        std::iter::once(("step", &r.step)).chain(r.gk.iter().map(|x| ("green-kubo", x)))
    {
        for s in &rel.g {
            let _ = writeln!(
                g,
                "{name},{:.5e},{:.5e},{:.3e},{:.5e}",
                s[0],
                s[1],
                s[2],
                rel.spectrum.g_t(s[0])
            );
        }
    }
    write(&common.out, "g_t.csv", &g)?;
    let mut d = String::from("method,omega,g1,g2\n");
    for (name, rel) in
        std::iter::once(("step", &r.step)).chain(r.gk.iter().map(|x| ("green-kubo", x)))
    {
        for i in 0..=60 {
            let w = 10f64.powf(-5.0 + 6.0 * i as f64 / 60.0);
            let (a, b) = rel.spectrum.dynamic(w);
            let _ = writeln!(d, "{name},{w:.5e},{a:.5e},{b:.5e}");
        }
    }
    write(&common.out, "dynamic_moduli.csv", &d)?;
    let z0 = cfg.params.z0;
    let rel = |x: &lve::Relaxation| {
        serde_json::json!({
            "eta0": x.eta0, "eta0_err": x.eta0_err, "tau_w": x.tau_w, "tau_w_err": x.tau_w_err,
        "crossover": x.crossover, "crossover_err": x.crossover_err,
        "tau_terminal": x.tau_terminal, "tau_terminal_err": x.tau_terminal_err,
            "modes": x.spectrum,
        })
    };
    let summary = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "tau_longest": r.step.tau_terminal,
        "tau_w": r.step.tau_w, "crossover": r.step.crossover,
        "eta0": r.step.eta0, "eta0_err": r.step.eta0_err,
        "eta0_per_chain": r.step.eta0, "eta0_per_entanglement": r.step.eta0 / z0,
        "g0": r.g0, "g0_err": r.g0_err,
        "step_strain": rel(&r.step),
        "green_kubo": r.gk.as_ref().map(rel),
        "paper_tau_d": 630.0,
        "statistics": format!("{} ensembles × {} chains, Δt = {}, step ±{} with shared noise over {} τe, Green–Kubo {} τe sampled every {} τe; errors between ensembles",
            cfg.ensembles, cfg.params.chains, cfg.dt, strain, t_step, t_gk, gk_every),
        "seconds": t0.elapsed().as_secs_f64(),
    });
    write(
        &common.out,
        "summary.json",
        &serde_json::to_string_pretty(&summary)?,
    )?;
    lve_charts(&common.out, &r)?;
    println!(
        "G(0+) = {:.4} ± {:.4}, η0 = {:.2} ± {:.2} per chain ({:.2} per entanglement), ⟨τ⟩w = {:.1}, 1/ω× = {:.1}, terminal {:.1} τe (paper τd ≈ 630) → {}",
        r.g0,
        r.g0_err,
        r.step.eta0,
        r.step.eta0_err,
        r.step.eta0 / z0,
        r.step.tau_w,
        r.step.crossover,
        r.step.tau_terminal,
        common.out.display()
    );
    Ok(())
}

/// The charts of `mss rheo lve`: G(t) with its Maxwell fit, G′ and G″.
fn lve_charts(out: &Path, r: &lve::LveResult) -> anyhow::Result<()> {
    let mut gs = vec![
        Series::dots(
            "step strain",
            r.step.g.iter().map(|s| (s[0], s[1])).collect(),
        ),
        Series::line(
            "step strain, Maxwell fit",
            r.step
                .g
                .iter()
                .map(|s| (s[0], r.step.spectrum.g_t(s[0])))
                .collect(),
        ),
    ];
    if let Some(gk) = &r.gk {
        gs.push(Series::dots(
            "Green–Kubo",
            gk.g.iter().map(|s| (s[0], s[1])).collect(),
        ));
    }
    chart(
        &out.join("g_t.png"),
        "G(t) per chain",
        "t/τe",
        "G/σe",
        true,
        true,
        &gs,
    )?;
    let ws: Vec<f64> = (0..=60)
        .map(|i| 10f64.powf(-5.0 + 6.0 * i as f64 / 60.0))
        .collect();
    let mut ms = vec![
        Series::line(
            "G′ step",
            ws.iter()
                .map(|w| (*w, r.step.spectrum.dynamic(*w).0))
                .collect(),
        ),
        Series::line(
            "G″ step",
            ws.iter()
                .map(|w| (*w, r.step.spectrum.dynamic(*w).1))
                .collect(),
        ),
    ];
    if let Some(gk) = &r.gk {
        ms.push(Series::line(
            "G′ Green–Kubo",
            ws.iter().map(|w| (*w, gk.spectrum.dynamic(*w).0)).collect(),
        ));
        ms.push(Series::line(
            "G″ Green–Kubo",
            ws.iter().map(|w| (*w, gk.spectrum.dynamic(*w).1)).collect(),
        ));
    }
    chart(
        &out.join("moduli.png"),
        "G′(ω), G″(ω) per chain",
        "ω τe",
        "G/σe",
        true,
        true,
        &ms,
    )?;
    Ok(())
}

/// `mss rheo elongation`.
fn elongation(args: ElongationArgs, t0: std::time::Instant) -> anyhow::Result<()> {
    let ElongationArgs {
        common,
        rates,
        strain,
        t_max,
        lve,
    } = args;
    let spectrum: Option<micro_pool::rheo::maxwell::Spectrum> = match &lve {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            let v: serde_json::Value = serde_json::from_str(&text)?;
            Some(
                serde_json::from_value(v["step_strain"]["modes"].clone())
                    .context("LVE summary without step_strain.modes")?,
            )
        }
        None => None,
    };
    let cfg = elongation::ElongationConfig {
        params: common.params()?,
        ensembles: common.ensembles,
        dt: common.dt,
        t_equil: common.t_equil,
        rates,
        strain,
        t_max,
        sample_every: 5.0,
        seed: common.seed,
    };
    std::fs::create_dir_all(&common.out)?;
    let runs = elongation::run(&cfg, |s| eprintln!("{s}"));
    let mut csv = String::from("rate,t,eta_e,eta_e_err,trouton_lve,z\n");
    for r in &runs {
        for s in &r.series {
            let tl = spectrum
                .as_ref()
                .map(|sp| elongation::trouton_lve(sp, s[0]))
                .unwrap_or(f64::NAN);
            let _ = writeln!(
                csv,
                "{:.4e},{},{:.5e},{:.3e},{:.5e},{:.5}",
                r.rate, s[0], s[1], s[2], tl, s[3]
            );
        }
    }
    write(&common.out, "elongation.csv", &csv)?;
    let summary = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "runs": runs.iter().map(|r| {
            let last = r.series.last().copied().unwrap_or([f64::NAN; 4]);
            serde_json::json!({
                "rate": r.rate, "t_end": last[0], "eta_e_end": last[1], "eta_e_end_err": last[2],
                "trouton_lve_end": spectrum.as_ref().map(|sp| elongation::trouton_lve(sp, last[0])),
                "hooking": r.hooking, "hooking_raw": r.hooking_raw, "s_end": r.s_end,
            })
        }).collect::<Vec<_>>(),
        "statistics": format!("{} ensembles × {} chains, Δt = {}, to Hencky strain {} (at most {} τe); hooking and ⟨s_end⟩ over each run's second half",
            cfg.ensembles, cfg.params.chains, cfg.dt, strain, t_max),
        "seconds": t0.elapsed().as_secs_f64(),
    });
    write(
        &common.out,
        "summary.json",
        &serde_json::to_string_pretty(&summary)?,
    )?;
    let mut es = Vec::new();
    for r in &runs {
        es.push(Series::dots(
            &format!("η_E+ at ε̇ = {:.1e}", r.rate),
            r.series.iter().map(|s| (s[0], s[1])).collect(),
        ));
    }
    if let (Some(sp), Some(r)) = (
        &spectrum,
        runs.iter()
            .max_by(|a, b| a.series.len().cmp(&b.series.len())),
    ) {
        es.push(Series::line(
            "3η0+(t) from LVE",
            r.series
                .iter()
                .map(|s| (s[0], elongation::trouton_lve(sp, s[0])))
                .collect(),
        ));
    }
    chart(
        &common.out.join("elongation.png"),
        "uniaxial start-up: η_E+(t) per chain",
        "t/τe",
        "σe τe",
        true,
        true,
        &es,
    )?;
    println!("wrote {}", common.out.display());
    Ok(())
}

fn read_json(p: &Path) -> anyhow::Result<serde_json::Value> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    Ok(serde_json::from_str(&text)?)
}

fn rp_fit(lve: &Path, shear_dir: &Path, z0: f64, out: &Path) -> anyhow::Result<()> {
    use micro_pool::rheo::rp_fit;
    let spectrum: micro_pool::rheo::maxwell::Spectrum =
        serde_json::from_value(read_json(lve)?["step_strain"]["modes"].clone())
            .context("LVE summary without step_strain.modes")?;
    let sh = read_json(&shear_dir.join("summary.json"))?;
    let pts: Vec<(f64, f64)> = sh["points"]
        .as_array()
        .context("shear summary without points")?
        .iter()
        .filter_map(|p| Some((p["rate"].as_f64()?, p["eta"].as_f64()?)))
        .filter(|(r, e)| *r > 0.0 && *e > 0.0)
        .collect();
    let tau_r = z0 * z0;
    let t_end = 3000.0;
    let (beta, rms) = rp_fit::fit_beta(&spectrum, tau_r, &pts, t_end);
    let p = rp_fit::params(&spectrum, tau_r, beta);
    std::fs::create_dir_all(out)?;
    let rp_eta: Vec<(f64, f64)> = pts
        .iter()
        .map(|(r, _)| (*r, rp_fit::steady_eta(&p, *r, t_end)))
        .collect();
    let mut series = vec![
        Series::dots("slip-link η", pts.clone()),
        Series::line(&format!("Rolie-Poly η (β = {beta:.1})"), rp_eta.clone()),
    ];
    chart(
        &out.join("rp_steady_shear.png"),
        "Rolie-Poly fitted to the slip-link melt: steady shear",
        "γ̇ τe",
        "η (σe τe per chain)",
        true,
        true,
        &series,
    )?;
    // Start-up: slip-link σxy(t) from startup.csv against RP.
    series.clear();
    let text = std::fs::read_to_string(shear_dir.join("startup.csv")).unwrap_or_default();
    let col = text
        .lines()
        .next()
        .unwrap_or("")
        .split(',')
        .position(|h| h == "sxy")
        .unwrap_or(2);
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|x| x.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .filter(|v: &Vec<f64>| v.len() > col)
        .collect();
    let of_rate = |rate: f64| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|v| (v[0] - rate).abs() <= 1e-9 * rate)
            .map(|v| (v[1], v[col]))
            .collect()
    };
    // Every rate starts from the rest run's state with its random numbers: subtract it.
    let rest = of_rate(0.0);
    for rate in [1e-3, 1e-2, 1e-1] {
        let sl: Vec<(f64, f64)> = of_rate(rate)
            .into_iter()
            .zip(&rest)
            .map(|(a, r)| (a.0, a.1 - r.1))
            .collect();
        if sl.is_empty() {
            continue;
        }
        let t_end = sl.last().map(|x| x.0).unwrap_or(1000.0);
        series.push(Series::dots(
            &format!("SL γ̇ = {rate:.0e} (σxy − σxy at rest)"),
            sl,
        ));
        series.push(Series::line(
            &format!("RP γ̇ = {rate:.0e}"),
            rp_fit::startup(&p, rate, t_end, 5.0),
        ));
    }
    chart(
        &out.join("rp_startup.png"),
        "start-up of shear: σxy(t), slip-link against Rolie-Poly",
        "t/τe",
        "σxy (σe per chain)",
        true,
        true,
        &series,
    )?;
    let summary = serde_json::json!({
        "command": std::env::args().collect::<Vec<_>>().join(" "),
        "model": { "name": "rolie-poly", "beta": p.beta, "delta": p.delta, "modes": p.modes },
        "beta": beta, "rms_log_eta_error": rms, "tau_r": tau_r,
        "eta0_rp": p.eta0(), "tau_d_longest_mode": p.relaxation_times(true).tau_d,
        "fit": "modes g_k, tau_d,k = the slip-link step-strain Maxwell spectrum (tau >= 1); tau_R,k = min(Z0^2, tau_d,k/2); beta by least squares in log eta over the slip-link steady-shear points, grid 0..1 step 0.1; delta = -1/2",
        "steady": pts.iter().zip(&rp_eta).map(|(a, b)| serde_json::json!({"rate": a.0, "eta_sl": a.1, "eta_rp": b.1})).collect::<Vec<_>>(),
    });
    write(out, "rp_fit.json", &serde_json::to_string_pretty(&summary)?)?;
    println!(
        "Rolie-Poly fit: β = {beta:.1} (rms log-η error {rms:.3}), {} modes, η0 = {:.1} → {}",
        p.modes.len(),
        p.eta0(),
        out.display()
    );
    Ok(())
}
