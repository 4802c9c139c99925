//! Analysis of a run (SPEC §4.1, §6 rung 5): per-particle derived fields, time averages
//! over a window, line samples, probes with standard errors, binned field maps.
//!
//! - Derived fields per particle: D = (κ + κᵀ)/2, γ̇ = sqrt(2 D:D), Wi(s) = abs(Dxy) τd,
//!   Wi(e) = abs(Dxx) τd (τd the micro model's own), PSD = sqrt(4σxy² + N1²) of the total
//!   deviatoric stress and the direction of its larger principal stress, Z̄, the
//!   orientation tensor S = W/tr W with its largest eigenvalue λmax and the angle θ of
//!   that eigenvector (degrees in [−90, 90], eq 14), n(s/L).
//! - Lines: the fields SPH-interpolated (Shepard) at points one spacing apart along
//!   y = const; λmax and θ come from the interpolated S, PSD from the interpolated σ.
//! - Probes: the mean over the fluid particles inside a square box centred on the point
//!   (a box on a wall holds only the fluid side), at every sample time; the mean over the
//!   window and its standard error by block averaging (10 blocks, so correlated samples
//!   do not understate the error; with fewer than 10 samples one block per sample).
//! - Maps: particle values binned on a grid of 1 b cells, averaged over the window.

use crate::output::units;
use crate::solver::Solver;
use micro_pool::math::{Mat3, Real, Vec2};
use protocol::{Diagnostics, NS_BINS};
use std::io::Write;
use std::path::Path;

/// Per-particle fields interpolated along lines and averaged in probes and maps.
pub const FIELDS: [&str; 18] = [
    "vx",
    "vy",
    "p",
    "p_tot",
    "sigma_xx",
    "sigma_xy",
    "sigma_yy",
    "gamma_dot",
    "wi_s",
    "wi_e",
    "z",
    "orient_xx",
    "orient_yy",
    "orient_zz",
    "orient_xy",
    "orient_xz",
    "orient_yz",
    "coarse",
];
const NF: usize = FIELDS.len();
const P: usize = 2;
const P_TOT: usize = 3;

/// Derived per-particle values at one time.
pub struct Derived {
    /// The FIELDS values.
    pub f: Vec<[Real; NF]>,
    /// n(s/L) per particle.
    pub n_s: Vec<[Real; NS_BINS]>,
    /// ρ per particle, for P(tot) at a line point (see [`Analysis::sample`]).
    pub rho: Vec<Real>,
    /// The body force F_x of P(tot) = P − ρ F_x x.
    pub force_x: Real,
}

pub use micro_pool::math::orientation;

/// PSD and the angle (degrees) of the larger principal stress of (σxx, σxy, σyy).
pub fn principal(s: &[Real; 3]) -> (Real, Real) {
    let n1 = s[0] - s[2];
    (
        (4.0 * s[1] * s[1] + n1 * n1).sqrt(),
        0.5 * (2.0 * s[1]).atan2(n1).to_degrees(),
    )
}

/// Derived fields of every fluid particle.
pub fn derive(solver: &Solver, diag: &[Diagnostics], tau_d: Real, force_x: Real) -> Derived {
    let n = solver.fluid_count();
    let mut f = vec![[0.0; NF]; n];
    let mut n_s = vec![[0.0; NS_BINS]; n];
    for i in 0..n {
        let k: &Mat3 = &solver.kappa[i];
        let d = 0.5 * (k + k.transpose());
        let gamma = (2.0 * d.component_mul(&d).sum()).sqrt();
        let sg = solver.sigma[i];
        let dg = &diag[i];
        let tr = dg.w[0] + dg.w[1] + dg.w[2];
        let s: [Real; 6] = if tr > 0.0 {
            dg.w.map(|w| w / tr)
        } else {
            [Real::NAN; 6]
        };
        let (x, v) = (solver.x[i], solver.v[i]);
        f[i] = [
            v.x,
            v.y,
            solver.p[i],
            solver.p[i] - solver.rho[i] * force_x * x.x,
            sg[0],
            sg[1],
            sg[2],
            gamma,
            d[(0, 1)].abs() * tau_d,
            d[(0, 0)].abs() * tau_d,
            dg.z_mean,
            s[0],
            s[1],
            s[2],
            s[3],
            s[4],
            s[5],
            dg.coarse,
        ];
        n_s[i] = dg.n_s;
    }
    Derived {
        f,
        n_s,
        rho: solver.rho.clone(),
        force_x,
    }
}

/// Mean and standard error of a series by block averaging.
pub fn mean_se(x: &[Real]) -> (Real, Real) {
    let n = x.len();
    if n == 0 {
        return (Real::NAN, Real::NAN);
    }
    let mean = x.iter().sum::<Real>() / n as Real;
    let blocks = n.min(10);
    if blocks < 2 {
        return (mean, Real::NAN);
    }
    let per = n / blocks;
    let bm: Vec<Real> = (0..blocks)
        .map(|b| x[b * per..(b + 1) * per].iter().sum::<Real>() / per as Real)
        .collect();
    let bmean = bm.iter().sum::<Real>() / blocks as Real;
    let var = bm.iter().map(|m| (m - bmean).powi(2)).sum::<Real>() / (blocks - 1) as Real;
    (mean, (var / blocks as Real).sqrt())
}

type Line = (Real, Vec<Vec2>, Vec<Vec<[Real; NF]>>);

#[derive(serde::Serialize, serde::Deserialize)]
struct Probe {
    centre: Vec2,
    /// Per sample: box mean of FIELDS and n(s), and the particle count.
    samples: Vec<([Real; NF], [Real; NS_BINS], usize)>,
}

/// Accumulates samples over the averaging window (a checkpoint carries it whole).
#[derive(serde::Serialize, serde::Deserialize)]
pub struct Analysis {
    window: (Real, Real),
    interval: Real,
    next: Real,
    half_box: Real,
    /// Per line: y, sample points, and per sample the interpolated FIELDS at each point.
    lines: Vec<Line>,
    probes: Vec<Probe>,
    grid: Grid,
    /// Number of samples taken.
    pub samples: usize,
    /// Flow rate at each sample.
    pub flow: Vec<Real>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Grid {
    x0: Vec2,
    nx: usize,
    ny: usize,
    cell: Real,
    sum: Vec<[Real; NF]>,
    count: Vec<usize>,
}

impl Analysis {
    /// An analysis over `window` sampling every `interval`.
    pub fn new(cfg: &crate::config::Config, window: (Real, Real), interval: Real) -> Self {
        let g = &cfg.raw.geometry;
        let lines = cfg
            .lines()
            .into_iter()
            .map(|y| {
                (
                    y,
                    crate::output::profiles::line_points(y, g.length, cfg.spacing),
                    Vec::new(),
                )
            })
            .collect();
        let probes = cfg
            .probes()
            .into_iter()
            .map(|p| Probe {
                centre: Vec2::new(p[0], p[1]),
                samples: Vec::new(),
            })
            .collect();
        let (nx, ny) = (g.length.round() as usize, g.width.round() as usize);
        Analysis {
            window,
            interval,
            next: window.0,
            half_box: 0.5 * cfg.raw.analysis.probe_size,
            lines,
            probes,
            grid: Grid {
                x0: Vec2::new(-0.5 * g.length, -0.5 * g.width),
                nx,
                ny,
                cell: 1.0,
                sum: vec![[0.0; NF]; nx * ny],
                count: vec![0; nx * ny],
            },
            samples: 0,
            flow: Vec::new(),
        }
    }

    /// Whether the solver's time calls for a sample.
    pub fn due(&self, time: Real, dt: Real) -> bool {
        time >= self.next - 0.5 * dt && time <= self.window.1 + 0.5 * dt
    }

    /// Take a sample.
    pub fn sample(&mut self, solver: &Solver, d: &Derived, flow_rate: Real) {
        while self.next <= solver.time + 1e-9 {
            self.next += self.interval;
        }
        self.samples += 1;
        self.flow.push(flow_rate);
        // The fields and ρ, interpolated together. P(tot) = P − ρ F_x x is not periodic
        // in x: near the seam the kernel reaches particles of the other end, whose own
        // P(tot) carries x ∓ Lx. So at a line point it is P − ρ F_x x of the interpolated
        // P and ρ at the point's own x.
        let with_rho: Vec<[Real; NF + 1]> =
            d.f.iter()
                .zip(&d.rho)
                .map(|(f, r)| std::array::from_fn(|k| if k < NF { f[k] } else { *r }))
                .collect();
        for (_, pts, acc) in &mut self.lines {
            let vals = solver.interpolate(pts, &with_rho);
            acc.push(
                vals.into_iter()
                    .zip(pts.iter())
                    .map(|((_, v), q)| {
                        let mut f: [Real; NF] = std::array::from_fn(|k| v[k]);
                        f[P_TOT] = v[P] - v[NF] * d.force_x * q.x;
                        f
                    })
                    .collect(),
            );
        }
        let lx = solver.geom.lx;
        for p in &mut self.probes {
            let (mut sum, mut ns, mut n) = ([0.0; NF], [0.0; NS_BINS], 0usize);
            for (i, x) in solver.x.iter().enumerate() {
                let dx = crate::sph::cells::min_image(x.x - p.centre.x, lx);
                if dx.abs() <= self.half_box && (x.y - p.centre.y).abs() <= self.half_box {
                    n += 1;
                    sum.iter_mut().zip(&d.f[i]).for_each(|(s, f)| *s += f);
                    ns.iter_mut().zip(&d.n_s[i]).for_each(|(s, f)| *s += f);
                }
            }
            if n > 0 {
                sum.iter_mut().for_each(|s| *s /= n as Real);
                ns.iter_mut().for_each(|s| *s /= n as Real);
            }
            p.samples.push((sum, ns, n));
        }
        let g = &mut self.grid;
        for (i, x) in solver.x.iter().enumerate() {
            let cx = ((x.x - g.x0.x) / g.cell).floor();
            let cy = ((x.y - g.x0.y) / g.cell).floor();
            if cx < 0.0 || cy < 0.0 || cx >= g.nx as Real || cy >= g.ny as Real {
                continue;
            }
            let c = cy as usize * g.nx + cx as usize;
            g.count[c] += 1;
            for k in 0..NF {
                g.sum[c][k] += d.f[i][k];
            }
        }
    }

    /// Probe table: for each probe, the mean and standard error of the main quantities.
    pub fn probe_table(&self) -> Vec<ProbeResult> {
        self.probes
            .iter()
            .map(|p| {
                let col = |c: usize| -> Vec<Real> {
                    p.samples
                        .iter()
                        .filter(|s| s.2 > 0)
                        .map(|s| s.0[c])
                        .collect()
                };
                let field = |name: &str| {
                    mean_se(&col(FIELDS.iter().position(|f| *f == name).expect("field")))
                };
                // λmax and θ per sample from the box-mean S, then mean ± SE over samples.
                let (mut lam, mut th) = (Vec::new(), Vec::new());
                for s in p.samples.iter().filter(|s| s.2 > 0) {
                    let (l, t) =
                        orientation(&[s.0[11], s.0[12], s.0[13], s.0[14], s.0[15], s.0[16]]);
                    lam.push(l);
                    th.push(t);
                }
                let mean_s: [Real; 6] = std::array::from_fn(|k| mean_se(&col(11 + k)).0);
                let (lmax, theta) = orientation(&mean_s);
                let n_s: Vec<(Real, Real)> = (0..NS_BINS)
                    .map(|b| {
                        mean_se(
                            &p.samples
                                .iter()
                                .filter(|s| s.2 > 0)
                                .map(|s| s.1[b])
                                .collect::<Vec<_>>(),
                        )
                    })
                    .collect();
                let counts: Vec<Real> = p.samples.iter().map(|s| s.2 as Real).collect();
                ProbeResult {
                    x: p.centre.x,
                    y: p.centre.y,
                    particles: mean_se(&counts).0,
                    samples: p.samples.iter().filter(|s| s.2 > 0).count(),
                    vx: field("vx"),
                    z: field("z"),
                    wi_s: field("wi_s"),
                    wi_e: field("wi_e"),
                    s_xx: field("orient_xx"),
                    s_yy: field("orient_yy"),
                    s_xy: field("orient_xy"),
                    lambda_max: (lmax, mean_se(&lam).1),
                    theta: (theta, mean_se(&th).1),
                    n_s,
                }
            })
            .collect()
    }

    /// The window-mean v_x at the points of the line y = `y` (`None` without that line or
    /// without samples).
    pub fn mean_vx(&self, y: Real) -> Option<Vec<Real>> {
        let (_, pts, acc) = self.lines.iter().find(|l| l.0 == y)?;
        if acc.is_empty() {
            return None;
        }
        Some(
            (0..pts.len())
                .map(|k| mean_se(&acc.iter().map(|s| s[k][0]).collect::<Vec<_>>()).0)
                .collect(),
        )
    }

    /// Write avg_line_y*.csv, probes.csv, probe_ns.csv, fields_avg.csv and fields_avg.vti.
    pub fn write(&self, dir: &Path) -> anyhow::Result<(Vec<ProbeResult>, Vec<Extreme>)> {
        for (y, pts, acc) in &self.lines {
            let name = format!("avg_line_y{}.csv", fmt_y(*y));
            let mut f = crate::output::create(&dir.join(&name))?;
            let mut names = vec!["x".to_string(), "y".to_string()];
            for n in FIELDS {
                names.extend([n.to_string(), format!("{n}_se")]);
            }
            names.extend(["psd", "psd_angle", "lambda_max", "theta"].map(String::from));
            writeln!(f, "{}", units::header(names.iter().map(String::as_str)))?;
            for (k, q) in pts.iter().enumerate() {
                let mut row = format!("{:.6},{:.6}", q.x, q.y);
                let mut mean = [0.0; NF];
                for c in 0..NF {
                    let series: Vec<Real> = acc.iter().map(|s| s[k][c]).collect();
                    let (m, se) = mean_se(&series);
                    mean[c] = m;
                    row.push_str(&format!(",{m:.9e},{se:.3e}"));
                }
                let (psd, ang) = principal(&[mean[4], mean[5], mean[6]]);
                let (l, t) =
                    orientation(&[mean[11], mean[12], mean[13], mean[14], mean[15], mean[16]]);
                row.push_str(&format!(",{psd:.9e},{ang:.4},{l:.6},{t:.4}"));
                writeln!(f, "{row}")?;
            }
        }
        let table = self.probe_table();
        let mut f = crate::output::create(&dir.join("probes.csv"))?;
        writeln!(
            f,
            "{}",
            units::header(
                "x,y,particles,samples,vx,vx_se,z,z_se,wi_s,wi_s_se,wi_e,wi_e_se,orient_xx,orient_xx_se,orient_yy,orient_yy_se,orient_xy,orient_xy_se,lambda_max,lambda_max_se,theta,theta_se"
                    .split(',')
            )
        )?;
        for p in &table {
            let pair = |v: (Real, Real)| format!("{:.6e},{:.3e}", v.0, v.1);
            writeln!(
                f,
                "{},{},{:.1},{},{},{},{},{},{},{},{},{},{}",
                p.x,
                p.y,
                p.particles,
                p.samples,
                pair(p.vx),
                pair(p.z),
                pair(p.wi_s),
                pair(p.wi_e),
                pair(p.s_xx),
                pair(p.s_yy),
                pair(p.s_xy),
                pair(p.lambda_max),
                pair(p.theta)
            )?;
        }
        let mut f = crate::output::create(&dir.join("probe_ns.csv"))?;
        writeln!(f, "{}", units::header(["x", "y", "s_over_l", "n", "n_se"]))?;
        for p in &table {
            for (b, (n, se)) in p.n_s.iter().enumerate() {
                writeln!(
                    f,
                    "{},{},{:.4},{n:.6e},{se:.3e}",
                    p.x,
                    p.y,
                    (b as Real + 0.5) / NS_BINS as Real
                )?;
            }
        }
        // Maps.
        let g = &self.grid;
        let mut f = crate::output::create(&dir.join("fields_avg.csv"))?;
        writeln!(
            f,
            "{}",
            units::header(["x", "y", "count"].into_iter().chain(FIELDS).chain([
                "psd",
                "psd_angle",
                "lambda_max",
                "theta"
            ]))
        )?;
        // Every cell's averages once (NaN where no particle came): the CSV lists the
        // visited cells, the extremes and the image take them all.
        let centre = |c: usize| {
            let (cx, cy) = (c % g.nx, c / g.nx);
            g.x0 + Vec2::new((cx as Real + 0.5) * g.cell, (cy as Real + 0.5) * g.cell)
        };
        let mut cols: Vec<Vec<Real>> = (0..NF + 4)
            .map(|_| Vec::with_capacity(g.nx * g.ny))
            .collect();
        for c in 0..g.nx * g.ny {
            let n = g.count[c];
            let m: [Real; NF] = std::array::from_fn(|k| {
                if n == 0 {
                    Real::NAN
                } else {
                    g.sum[c][k] / n as Real
                }
            });
            let (psd, ang) = principal(&[m[4], m[5], m[6]]);
            let (l, t) = orientation(&[m[11], m[12], m[13], m[14], m[15], m[16]]);
            for (k, v) in m.into_iter().chain([psd, ang, l, t]).enumerate() {
                cols[k].push(if n == 0 { Real::NAN } else { v });
            }
            if n > 0 {
                let p = centre(c);
                let vals: Vec<String> = m.iter().map(|v| format!("{v:.6e}")).collect();
                writeln!(
                    f,
                    "{:.3},{:.3},{},{},{psd:.6e},{ang:.3},{l:.6},{t:.3}",
                    p.x,
                    p.y,
                    n,
                    vals.join(",")
                )?;
            }
        }
        let mut extremes = Vec::new();
        for (name, k, largest) in [
            ("wi_s", 8, true),
            ("wi_e", 9, true),
            ("gamma_dot", 7, true),
            ("psd", NF, true),
            ("lambda_max", NF + 2, true),
            ("z", 10, false),
        ] {
            let best = cols[k]
                .iter()
                .enumerate()
                .filter(|(_, v)| v.is_finite() && (name != "z" || **v > 0.0))
                .fold(None, |b: Option<(usize, Real)>, (i, v)| match b {
                    Some((_, bv)) if (largest && bv >= *v) || (!largest && bv <= *v) => b,
                    _ => Some((i, *v)),
                });
            if let Some((i, v)) = best {
                extremes.push(Extreme {
                    field: name.to_string(),
                    largest,
                    value: v,
                    x: centre(i).x,
                    y: centre(i).y,
                });
            }
        }
        // The same averages on the whole grid as an image ParaView can contour: NaN in
        // a cell no particle visited (walls, the corners of the contraction), `count` 0.
        let names = FIELDS
            .iter()
            .copied()
            .chain(["psd", "psd_angle", "lambda_max", "theta"]);
        let mut fields = vec![crate::output::vtk::Field::Scalar(
            "count",
            g.count.iter().map(|&n| n as Real).collect(),
        )];
        for (name, v) in names.zip(cols) {
            fields.push(crate::output::vtk::Field::Scalar(name, v));
        }
        crate::output::vtk::write_vti(
            &dir.join("fields_avg.vti"),
            "time-averaged fields",
            &crate::output::vtk::Grid {
                origin: g.x0,
                nx: g.nx,
                ny: g.ny,
                cell: g.cell,
            },
            fields,
        )?;
        Ok((table, extremes))
    }
}

fn fmt_y(y: Real) -> String {
    let s = format!("{y}");
    s.replace('-', "m").replace('.', "p")
}

/// The largest (or smallest) time-averaged value of a field on the 1 b map, and where.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Extreme {
    /// Field name.
    pub field: String,
    /// Largest (true) or smallest (false).
    pub largest: bool,
    /// Value.
    pub value: Real,
    /// Cell centre x (b).
    pub x: Real,
    /// Cell centre y (b).
    pub y: Real,
}

/// One probe's results: (mean, standard error) pairs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ProbeResult {
    /// Probe x (b).
    pub x: Real,
    /// Probe y (b).
    pub y: Real,
    /// Mean number of fluid particles in the box.
    pub particles: Real,
    /// Samples with particles in the box.
    pub samples: usize,
    /// v_x.
    pub vx: (Real, Real),
    /// Z̄.
    pub z: (Real, Real),
    /// Wi(s).
    pub wi_s: (Real, Real),
    /// Wi(e).
    pub wi_e: (Real, Real),
    /// S_xx.
    pub s_xx: (Real, Real),
    /// S_yy.
    pub s_yy: (Real, Real),
    /// S_xy.
    pub s_xy: (Real, Real),
    /// λmax of the mean S; SE from the per-sample λmax.
    pub lambda_max: (Real, Real),
    /// θ (degrees) of the mean S; SE from the per-sample θ.
    pub theta: (Real, Real),
    /// n(s/L) per bin.
    pub n_s: Vec<(Real, Real)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_of_sheared_tensor() {
        let iso = [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0, 0.0, 0.0, 0.0];
        let (l, _) = orientation(&iso);
        assert!((l - 1.0 / 3.0).abs() < 1e-12);
        // Stretched along 30° in the xy-plane.
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        let a = 0.5;
        let m = [
            0.5 * (1.0 - a) + a * c * c,
            0.5 * (1.0 - a) + a * s * s,
            0.0,
            a * c * s,
            0.0,
            0.0,
        ];
        let (l, t) = orientation(&m);
        assert!(
            (t - 30.0).abs() < 1e-9 && (l - (0.5 * (1.0 - a) + a)).abs() < 1e-12,
            "{l} {t}"
        );
        let (psd, ang) = principal(&[1.0, 0.0, -1.0]);
        assert!((psd - 2.0).abs() < 1e-12 && ang.abs() < 1e-12);
    }

    #[test]
    fn block_standard_error_of_white_noise() {
        // 1000 samples of a ±1 alternating series: mean 0; block means are exactly 0.
        let x: Vec<Real> = (0..1000)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let (m, se) = mean_se(&x);
        assert!(m.abs() < 1e-12 && se < 1e-12);
        let y: Vec<Real> = (0..1000).map(|i| i as Real).collect();
        let (m, se) = mean_se(&y);
        assert!((m - 499.5).abs() < 1e-9 && se > 10.0);
    }
}
