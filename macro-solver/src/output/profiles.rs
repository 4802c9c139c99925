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

/// Header of profiles.csv.
pub const HEADER: &str = "time,y,count,vx,vx_exact,sxy,n1,rho";

/// Append one output time's bins.
pub fn write(
    out: &mut impl Write,
    time: Real,
    bins: &[Bin],
    exact: Option<&[Real]>,
) -> std::io::Result<()> {
    for (k, b) in bins.iter().enumerate() {
        let ex = exact.map(|e| format!("{:.9e}", e[k])).unwrap_or_default();
        writeln!(
            out,
            "{time:.9e},{:.6e},{},{:.9e},{ex},{:.9e},{:.9e},{:.9e}",
            b.y, b.count, b.vx, b.sxy, b.n1, b.rho
        )?;
    }
    Ok(())
}
