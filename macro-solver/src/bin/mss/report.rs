//! Text a person reads: `mss check` output and the one-screen summary after a run.

use macro_solver::config::Config;
use macro_solver::run::summary::Summary;
use std::fmt::Write;
use std::path::Path;

/// What `mss check` prints.
pub fn check(cfg: &Config) -> String {
    let mut s = String::new();
    let l = &cfg.limits;
    let (name, min) = l.min();
    let _ = writeln!(
        s,
        "{}: valid (scene `{}`, config hash {})",
        cfg.source,
        cfg.name(),
        cfg.hash()
    );
    let geom = macro_solver::run::geometry(cfg);
    let _ = writeln!(
        s,
        "particles: {} fluid, {} wall; spacing {} b; h = {} b (Wendland C2, support {} b)",
        geom.fluid.len(),
        geom.wall.len(),
        cfg.spacing,
        cfg.h,
        2.0 * cfg.h
    );
    let _ = writeln!(
        s,
        "memory: about {:.0} MB estimated for the macro and micro processes together",
        cfg.footprint().bytes / 1e6
    );
    let _ = writeln!(s, "time-step limits (SPEC §2.1), τe:");
    let _ = writeln!(s, "  acoustic     0.25 h/c            = {:.4e}", l.acoustic);
    let _ = writeln!(
        s,
        "  viscous      0.125 h² C1/η_eff   = {:.4e}   (η_eff = {})",
        l.viscous,
        cfg.eta_eff()
    );
    let _ = writeln!(s, "  body force   0.25 sqrt(h/|a|)    = {:.4e}", l.force);
    let _ = writeln!(s, "  elastic      0.25 h/c_e          = {:.4e}", l.elastic);
    let _ = writeln!(
        s,
        "Δt = {:.4e} τe ({}), smallest limit: {name} = {min:.4e}; {} steps to t = {}",
        cfg.dt,
        if cfg.raw.time.dt.is_some() {
            "from the config"
        } else {
            "auto: 0.8 × smallest limit"
        },
        cfg.steps(),
        cfg.raw.time.end
    );
    if cfg.dt > min {
        let _ = writeln!(
            s,
            "WARNING: Δt exceeds the {name} limit; allowed by time.allow-unstable = true"
        );
    }
    let _ = writeln!(s, "\nresolved config:\n{}", cfg.resolved_toml());
    s
}

/// The summary printed at the end of `mss run`.
pub fn one_screen(sm: &Summary, dir: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "scene {} ({}), model {}",
        sm.scene, sm.provenance.config_source, sm.model
    );
    let _ = writeln!(
        s,
        "{} steps to t = {:.3} τe in {:.2} s: {:.2} M particle-steps/s ({} fluid particles)",
        sm.steps,
        sm.time,
        sm.wall_seconds,
        sm.particle_steps_per_second / 1e6,
        sm.particles
    );
    let _ = writeln!(
        s,
        "density fluctuation: max {:.3e}, rms {:.3e} (target < 1e-2)",
        sm.density_fluctuation_max, sm.density_fluctuation_rms
    );
    if let Some(e) = sm.l2_error {
        let _ = writeln!(
            s,
            "against {}: l2 error {:.4} pooled over output times, {:.4} at the end",
            sm.analytic_case,
            e,
            sm.l2_error_final.unwrap_or(f64::NAN)
        );
    }
    if let Some(o) = &sm.overshoot {
        let _ = writeln!(
            s,
            "velocity overshoot: peak {:.4} at t = {:.3} τe; exact {:.4} at t = {:.3} τe (errors {:.2} % in height, {:.2} % in time)",
            o.peak_value,
            o.peak_time,
            o.exact_peak_value,
            o.exact_peak_time,
            100.0 * o.value_error,
            100.0 * o.time_error
        );
    }
    if sm.chains_per_particle > 0 {
        let _ = writeln!(
            s,
            "micro: {} chains per particle, {:.3e} chain-steps/s; η0(p) = {:.4} σe τe, τd = {:.1} τe (measured, used for Wi)",
            sm.chains_per_particle, sm.chain_steps_per_second, sm.eta0_p, sm.tau_d
        );
    }
    if let (Some((q, se)), Some((t0, t1))) = (sm.flow_rate_avg, sm.average_window) {
        let _ = writeln!(
            s,
            "averages over {t0}–{t1} τe ({} samples): flow rate Q = {q:.5} ± {se:.5} b²/τe",
            sm.average_samples
        );
    }
    for e in &sm.extremes {
        let what = match e.field.as_str() {
            "wi_s" => "largest Wi(s) = |Dxy| τd",
            "wi_e" => "largest Wi(e) = |Dxx| τd",
            "gamma_dot" => "largest shear rate γ̇",
            "psd" => "largest PSD",
            "lambda_max" => "strongest chain orientation λmax",
            "z" => "fewest entanglements Z̄",
            _ => continue,
        };
        let _ = writeln!(s, "  {what}: {:.4} at ({:.1}, {:.1}) b", e.value, e.x, e.y);
    }
    if !sm.probes.is_empty() && sm.chains_per_particle > 0 {
        let _ = writeln!(s, "  probe (b)        λmax            θ (deg)         Z̄");
        for p in &sm.probes {
            let _ = writeln!(
                s,
                "  {:<14} {:.4} ± {:.4}  {:>6.1} ± {:<5.1}  {:.3} ± {:.3}",
                format!("({}, {})", p.x, p.y),
                p.lambda_max.0,
                p.lambda_max.1,
                p.theta.0,
                p.theta.1,
                p.z.0,
                p.z.1
            );
        }
        let _ = writeln!(
            s,
            "  (isotropic: λmax = 1/3; θ is the angle of the main orientation to the flow direction)"
        );
    }
    let figs = dir.join("figures");
    if figs.exists() {
        let _ = writeln!(
            s,
            "figures: {} (maps, centreline, lines, n(s/L), probe table)",
            figs.display()
        );
    }
    let _ = write!(
        s,
        "outputs in {}: summary.json, profiles.csv, centreline.csv, line and probe CSVs, fluid.pvd (ParaView), run.log",
        dir.display()
    );
    s
}
