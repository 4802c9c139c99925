//! SI units beside the reduced ones, for a scene with a `[units]` table: the conversion
//! factors and the summary's main numbers in summary_si.json, the centreline series in
//! centreline_si.csv.
//!
//! Lengths are in b, times in τe, micro stresses in σe, macro stresses and pressures in
//! η0/τe with η0 = η0(p)/(1 − C2) (the melt's η0(p) in σe τe, from the micro model, and
//! the solvent share C2). The density is then fixed by the scene's C1 = ρ0 b²/(τe η0):
//! `rho0_implied` is the ρ0 the scene's inertia stands for, which differs from the
//! melt's own ρ0 wherever C1 was chosen for the numerics (the paper's C1 = 0.01 is a
//! much heavier fluid than polystyrene); both are written, and the velocities, times and
//! stresses do not depend on it.

use crate::config::PhysicalUnits;
use micro_pool::math::Real;
use serde::Serialize;
use std::io::Write;
use std::path::Path;

/// Conversion factors: a reduced value times the factor is the SI value.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Factors {
    /// b, m.
    pub length_m: Real,
    /// τe, s.
    pub time_s: Real,
    /// b/τe, m/s.
    pub velocity_m_per_s: Real,
    /// b²/τe (flow rate per unit depth), m²/s.
    pub flow_rate_m2_per_s: Real,
    /// η0/τe, Pa (macro stresses and pressures).
    pub macro_stress_pa: Real,
    /// σe, Pa (micro stresses).
    pub micro_stress_pa: Real,
    /// η0, Pa s.
    pub eta0_pa_s: Real,
    /// The ρ0 the scene's C1 stands for, kg/m³.
    pub rho0_implied: Real,
}

impl Factors {
    /// The factors of units `u` for a melt of η0(p) = `eta0_p` σe τe in a scene with
    /// `c1`, `c2`.
    pub fn new(u: &PhysicalUnits, eta0_p: Real, c1: Real, c2: Real) -> Factors {
        let eta0 = eta0_p / (1.0 - c2) * u.sigma_e * u.tau_e;
        Factors {
            length_m: u.b,
            time_s: u.tau_e,
            velocity_m_per_s: u.b / u.tau_e,
            flow_rate_m2_per_s: u.b * u.b / u.tau_e,
            macro_stress_pa: eta0 / u.tau_e,
            micro_stress_pa: u.sigma_e,
            eta0_pa_s: eta0,
            rho0_implied: c1 * u.tau_e * eta0 / (u.b * u.b),
        }
    }
}

#[derive(Serialize)]
struct SiSummary<'a> {
    units: &'a PhysicalUnits,
    factors: Factors,
    time_s: Real,
    dt_s: Real,
    flow_rate_m2_per_s: Real,
    flow_rate_avg_m2_per_s: Option<(Real, Real)>,
    centreline_max_m_per_s: Real,
    note: &'static str,
}

/// The reduced numbers of a run's summary that summary_si.json converts.
#[derive(Debug, Clone, Copy)]
pub struct Reduced {
    /// Final time, τe.
    pub time: Real,
    /// Δt, τe.
    pub dt: Real,
    /// Flow rate at the end, b²/τe.
    pub flow_rate: Real,
    /// Mean and standard error of the flow rate over the averaging window.
    pub flow_rate_avg: Option<(Real, Real)>,
    /// Largest centreline velocity, b/τe.
    pub centreline_max: Real,
}

/// Write summary_si.json and centreline_si.csv (`centre`: time, v_x, y, Q as the run
/// keeps them).
pub fn write(
    dir: &Path,
    s: &Reduced,
    u: &PhysicalUnits,
    f: &Factors,
    centre: &[(Real, Real, Real, Real)],
) -> anyhow::Result<()> {
    let si = SiSummary {
        units: u,
        factors: *f,
        time_s: s.time * f.time_s,
        dt_s: s.dt * f.time_s,
        flow_rate_m2_per_s: s.flow_rate * f.flow_rate_m2_per_s,
        flow_rate_avg_m2_per_s: s
            .flow_rate_avg
            .map(|(m, e)| (m * f.flow_rate_m2_per_s, e * f.flow_rate_m2_per_s)),
        centreline_max_m_per_s: s.centreline_max * f.velocity_m_per_s,
        note: "SI = reduced value × factor; rho0_implied is the density the scene's C1 stands for (times, velocities and stresses do not depend on it)",
    };
    let path = dir.join("summary_si.json");
    std::fs::write(&path, serde_json::to_string_pretty(&si)?)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))?;
    let path = dir.join("centreline_si.csv");
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&path)
            .map_err(|e| anyhow::anyhow!("{}: cannot create: {e}", path.display()))?,
    );
    writeln!(w, "time[s],vx[m/s],flow_rate[m^2/s]")?;
    for &(t, v, _, q) in centre {
        writeln!(
            w,
            "{:.9e},{:.9e},{:.9e}",
            t * f.time_s,
            v * f.velocity_m_per_s,
            q * f.flow_rate_m2_per_s
        )?;
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_melt_in_si() {
        let u = crate::config::MELTS[0].1;
        let f = Factors::new(&u, 260.6, 0.01, 0.123);
        // b = 10 mm / 56, τe = 1.6e-5 s: b/τe = 11.16 m/s.
        assert!((f.velocity_m_per_s - 1e-2 / 56.0 / 1.6e-5).abs() < 1e-9);
        // η0 = 260.6/0.877 σe τe = 297.1 × 5.5e5 × 1.6e-5 Pa s = 2614.9 Pa s.
        assert!((f.eta0_pa_s - 2614.91).abs() < 0.01, "{}", f.eta0_pa_s);
        // C1 = 0.01 stands for ρ0 = C1 τe η0/b² = 1.3121e4 kg/m³, 13 × polystyrene's.
        assert!((f.rho0_implied - 13120.6).abs() < 0.1, "{}", f.rho0_implied);
    }
}
