//! Cross-channel profiles: fluid particles binned in y (bins one spacing wide), with the
//! analytic velocity at the bin centre where the scene has one. One CSV row per bin and
//! output time, in RUN_DIR/profiles.csv.

use micro_pool::math::{Real, Vec2};
use std::io::Write;

/// One bin of a profile.
#[derive(Debug, Clone, Copy, Default)]
pub struct Bin {
    /// Bin centre.
    pub y: Real,
    /// Particles in the bin.
    pub count: usize,
    /// Mean v_x.
    pub vx: Real,
    /// Mean σxy (total deviatoric).
    pub sxy: Real,
    /// Mean N1 = σxx − σyy.
    pub n1: Real,
    /// Mean density.
    pub rho: Real,
}

/// Bin particles across [−half, half].
pub fn bin(
    half: Real,
    spacing: Real,
    x: &[Vec2],
    v: &[Vec2],
    sigma: &[[Real; 3]],
    rho: &[Real],
) -> Vec<Bin> {
    let n = ((2.0 * half) / spacing).round() as usize;
    let mut bins: Vec<Bin> = (0..n)
        .map(|k| Bin {
            y: -half + (k as Real + 0.5) * spacing,
            ..Bin::default()
        })
        .collect();
    for i in 0..x.len() {
        let k = (((x[i].y + half) / spacing).floor() as i64).clamp(0, n as i64 - 1) as usize;
        let b = &mut bins[k];
        b.count += 1;
        b.vx += v[i].x;
        b.sxy += sigma[i][1];
        b.n1 += sigma[i][0] - sigma[i][2];
        b.rho += rho[i];
    }
    for b in &mut bins {
        if b.count > 0 {
            let c = b.count as Real;
            b.vx /= c;
            b.sxy /= c;
            b.n1 /= c;
            b.rho /= c;
        }
    }
    bins
}

/// Header of profiles.csv; `vx_exact` only for a scene with an analytic solution.
pub fn header(exact: bool) -> String {
    let names: &[&str] = if exact {
        &[
            "time", "y", "count", "vx", "vx_exact", "sigma_xy", "n1", "rho",
        ]
    } else {
        &["time", "y", "count", "vx", "sigma_xy", "n1", "rho"]
    };
    super::units::header(names.iter().copied())
}

/// Append one output time's bins (with `vx_exact` where the scene has it).
pub fn write(
    out: &mut impl Write,
    time: Real,
    bins: &[Bin],
    exact: Option<&[Real]>,
) -> std::io::Result<()> {
    for (k, b) in bins.iter().enumerate() {
        let ex = exact.map(|e| format!("{:.9e},", e[k])).unwrap_or_default();
        writeln!(
            out,
            "{time:.9e},{:.6e},{},{:.9e},{ex}{:.9e},{:.9e},{:.9e}",
            b.y, b.count, b.vx, b.sxy, b.n1, b.rho
        )?;
    }
    Ok(())
}

/// One sample of a line along x (SPH-interpolated at the point).
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct LineBin {
    /// Bin centre.
    pub x: Real,
    /// Shepard weight of the sample (0: no fluid there).
    pub weight: Real,
    /// Mean v_x.
    pub vx: Real,
    /// Mean pressure P(d).
    pub p: Real,
    /// Mean total pressure P(tot) = P(d) + P(h), ∇P(h) = −ρF (SPEC §2).
    pub p_tot: Real,
    /// Mean σxy.
    pub sxy: Real,
    /// Mean N1.
    pub n1: Real,
    /// Principal stress difference sqrt(4σxy² + N1²) of the mean stress.
    pub psd: Real,
}

/// Header of a line-sample CSV.
pub fn line_header() -> String {
    super::units::header([
        "time", "x", "weight", "vx", "p", "p_tot", "sigma_xy", "n1", "psd",
    ])
}

/// Sample points along y = `y0`, one per spacing over [−lx/2, lx/2).
pub fn line_points(y0: Real, lx: Real, spacing: Real) -> Vec<Vec2> {
    let n = (lx / spacing).round() as usize;
    (0..n)
        .map(|k| Vec2::new(-0.5 * lx + (k as Real + 0.5) * spacing, y0))
        .collect()
}

/// Line bins from interpolated samples; P(tot) = P(d) − ρ F_x x.
pub fn line_bins(
    points: &[Vec2],
    samples: &[crate::solver::Sample],
    force_x: Real,
) -> Vec<LineBin> {
    points
        .iter()
        .zip(samples)
        .map(|(q, s)| {
            let n1 = s.sigma[0] - s.sigma[2];
            LineBin {
                x: q.x,
                weight: s.weight,
                vx: s.v.x,
                p: s.p,
                p_tot: s.p - s.rho * force_x * q.x,
                sxy: s.sigma[1],
                n1,
                psd: (4.0 * s.sigma[1] * s.sigma[1] + n1 * n1).sqrt(),
            }
        })
        .collect()
}

/// Append a line sample.
pub fn write_line(out: &mut impl Write, time: Real, bins: &[LineBin]) -> std::io::Result<()> {
    for b in bins {
        writeln!(
            out,
            "{time:.9e},{:.6e},{:.4},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e}",
            b.x, b.weight, b.vx, b.p, b.p_tot, b.sxy, b.n1, b.psd
        )?;
    }
    Ok(())
}

/// max_x abs(v(x) − v(−x)) / max_x abs(v): mirror asymmetry of a line sample about x = 0.
pub fn asymmetry(bins: &[LineBin]) -> Real {
    asymmetry_of(&bins.iter().map(|b| b.vx).collect::<Vec<_>>())
}

/// max abs(v(x) − v(−x)) / max abs(v) of values at points placed symmetrically about
/// x = 0 (as [`line_points`] places them).
pub fn asymmetry_of(v: &[Real]) -> Real {
    let n = v.len();
    let vmax = v.iter().map(|x| x.abs()).fold(0.0, Real::max);
    let d = (0..n)
        .map(|k| (v[k] - v[n - 1 - k]).abs())
        .fold(0.0, Real::max);
    if vmax > 0.0 { d / vmax } else { 0.0 }
}

/// Flow rate per unit depth Q = Σ_i V_i v_x,i / Lx.
pub fn flow_rate(vol: impl Iterator<Item = Real>, v: &[Vec2], lx: Real) -> Real {
    vol.zip(v).map(|(w, u)| w * u.x).sum::<Real>() / lx
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn asymmetry_compares_mirror_points_against_the_largest_speed() {
        assert_eq!(asymmetry_of(&[1.0, 2.0, 4.0, 2.0, 1.0]), 0.0);
        // v(−x) − v(x) = 0.4 at the outer pair, largest |v| 4.
        assert!((asymmetry_of(&[1.4, 2.0, 4.0, 2.0, 1.0]) - 0.1).abs() < 1e-12);
        assert_eq!(asymmetry_of(&[0.0, 0.0]), 0.0);
    }
}
