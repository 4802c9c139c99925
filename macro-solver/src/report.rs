//! Text a person reads: `mss check` output and the one-screen summary after a run.

use crate::config::Config;
use crate::output::summary::Summary;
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
    let geom = crate::run::geometry(cfg);
    let _ = writeln!(
        s,
        "particles: {} fluid, {} wall; spacing {} b; h = {} b (Wendland C2, support {} b)",
        geom.fluid.len(),
        geom.wall.len(),
        cfg.spacing,
        cfg.h,
        2.0 * cfg.h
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
    let _ = write!(
        s,
        "outputs in {}: summary.json, profiles.csv, centreline.csv, fluid.pvd (ParaView), run.log",
        dir.display()
    );
    s
}
