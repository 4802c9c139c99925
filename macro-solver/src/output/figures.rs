//! `mss plot RUN_DIR [--newtonian DIR]`: the paper's figures from a run directory's
//! time averages (fields_avg.csv, avg_line_y*.csv, probes.csv, probe_ns.csv, walls.csv):
//! field maps of |v|, Wi(s), Wi(e), PSD with principal-direction arrows, Z̄ and γ̇ with
//! velocity arrows (paper Figs 5, 7–9); centreline v_x, P(tot) and PSD against the
//! Newtonian run (Fig 6); Wi and Z̄ along y = −0.5 b and y = −6.5 b (Figs 8, 9); n(s/L) at
//! four probes (Fig 10); the probe orientation table (Fig 12).

use crate::output::plot::{MapSpec, Series, chart, map, text};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// A CSV file read into columns by header name.
pub struct Table {
    cols: HashMap<String, Vec<f64>>,
    /// Number of rows.
    pub rows: usize,
}

impl Table {
    /// Read a CSV with a header line; non-numeric cells read as NaN. Columns are named by
    /// the header's bare names (`vx[b/tau_e]` is `vx`: [`super::units::base`]).
    pub fn read(path: &Path) -> anyhow::Result<Table> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let mut lines = text.lines();
        let head: Vec<String> = lines
            .next()
            .unwrap_or("")
            .split(',')
            .map(|h| super::units::base(h).to_string())
            .collect();
        let mut cols: HashMap<String, Vec<f64>> =
            head.iter().map(|h| (h.clone(), Vec::new())).collect();
        let mut rows = 0;
        for l in lines.filter(|l| !l.is_empty()) {
            for (h, v) in head.iter().zip(l.split(',')) {
                cols.get_mut(h)
                    .expect("header")
                    .push(v.parse().unwrap_or(f64::NAN));
            }
            rows += 1;
        }
        Ok(Table { cols, rows })
    }

    /// A column (panics with the file's columns listed if absent).
    pub fn col(&self, name: &str) -> &[f64] {
        self.cols
            .get(name)
            .map(Vec::as_slice)
            .unwrap_or_else(|| panic!("no column {name}"))
    }

    /// Whether a column exists.
    pub fn has(&self, name: &str) -> bool {
        self.cols.contains_key(name)
    }
}

/// (file, title, colour-bar label, values, arrows) of one map.
type MapJob<'a> = (
    &'a str,
    &'a str,
    &'a str,
    Vec<f64>,
    &'a [(f64, f64, f64, f64)],
);

fn line_file(dir: &Path, y: f64) -> PathBuf {
    dir.join(format!(
        "avg_line_y{}.csv",
        format!("{y}").replace('-', "m").replace('.', "p")
    ))
}

/// Write every figure for RUN_DIR into RUN_DIR/figures; returns the files written.
pub fn plot(dir: &Path, newtonian: Option<&Path>) -> anyhow::Result<Vec<PathBuf>> {
    let fig = dir.join("figures");
    std::fs::create_dir_all(&fig)?;
    let mut written = Vec::new();
    let fields_path = dir.join("fields_avg.csv");
    if !fields_path.exists() {
        anyhow::bail!(
            "{}: no time averages (fields_avg.csv); run the scene with analysis.average-from set",
            dir.display()
        );
    }
    let f = Table::read(&fields_path)?;
    let micro = maps(dir, &f, &fig, &mut written)?;
    centreline(dir, newtonian, &fig, &mut written)?;
    wall_lines(dir, micro, &fig, &mut written)?;
    if micro {
        probes(dir, &fig, &mut written)?;
    }
    Ok(written)
}

/// The maps of the time-averaged fields (with the micro fields when the run had a micro
/// model); returns whether it had.
fn maps(dir: &Path, f: &Table, fig: &Path, written: &mut Vec<PathBuf>) -> anyhow::Result<bool> {
    let walls = Table::read(&dir.join("walls.csv")).ok();
    let wall_pts: Vec<(f64, f64)> = walls
        .as_ref()
        .map(|w| {
            w.col("x")
                .iter()
                .zip(w.col("y"))
                .map(|(a, b)| (*a, *b))
                .collect()
        })
        .unwrap_or_default();
    let (x, y) = (f.col("x"), f.col("y"));
    let cells = |v: Vec<f64>| -> Vec<(f64, f64, f64)> {
        x.iter()
            .zip(y)
            .zip(v)
            .map(|((a, b), c)| (*a, *b, c))
            .collect()
    };
    let speed: Vec<f64> = f
        .col("vx")
        .iter()
        .zip(f.col("vy"))
        .map(|(a, b)| a.hypot(*b))
        .collect();
    // Arrows every third cell: unit vectors × 1.2 cells.
    let arrows = |angle: &dyn Fn(usize) -> Option<f64>| -> Vec<(f64, f64, f64, f64)> {
        (0..f.rows)
            .filter(|&k| {
                ((x[k] + 0.5).round() as i64).rem_euclid(3) == 0
                    && ((y[k] + 0.5).round() as i64).rem_euclid(3) == 0
            })
            .filter_map(|k| angle(k).map(|a| (x[k], y[k], 1.2 * a.cos(), 1.2 * a.sin())))
            .collect()
    };
    let vel_arrows = arrows(&|k| {
        let (u, v) = (f.col("vx")[k], f.col("vy")[k]);
        (u.hypot(v) > 0.0).then(|| v.atan2(u))
    });
    let psd_arrows = arrows(&|k| Some(f.col("psd_angle")[k].to_radians()));
    let micro = f.has("z") && f.col("z").iter().any(|z| *z > 0.0);
    let mut maps: Vec<MapJob> = vec![
        (
            "map_speed.png",
            "|v| (time average)",
            "|v| (b/τe)",
            speed,
            &[],
        ),
        (
            "map_gamma_dot.png",
            "effective shear rate γ̇ = sqrt(2 D:D), velocity directions",
            "γ̇ (1/τe)",
            f.col("gamma_dot").to_vec(),
            &vel_arrows,
        ),
        (
            "map_psd.png",
            "PSD = sqrt(4σxy² + N1²), principal directions",
            "PSD (η0/τe)",
            f.col("psd").to_vec(),
            &psd_arrows,
        ),
    ];
    if micro {
        maps.push((
            "map_wi_s.png",
            "Wi(s) = |Dxy| τd",
            "Wi(s)",
            f.col("wi_s").to_vec(),
            &[],
        ));
        maps.push((
            "map_wi_e.png",
            "Wi(e) = |Dxx| τd",
            "Wi(e)",
            f.col("wi_e").to_vec(),
            &[],
        ));
        maps.push((
            "map_z.png",
            "mean slip-links per chain Z̄",
            "Z̄",
            f.col("z").to_vec(),
            &[],
        ));
        maps.push((
            "map_lambda_max.png",
            "largest eigenvalue of S = W/tr W",
            "λmax",
            f.col("lambda_max").to_vec(),
            &[],
        ));
        // Under the per-particle policy: where the Rolie-Poly stand-in carried the
        // particles instead of chains (time share).
        if f.has("coarse") && f.col("coarse").iter().any(|c| *c > 0.0) {
            maps.push((
                "map_coarse.png",
                "share of time carried by the Rolie-Poly stand-in (policy)",
                "coarse share",
                f.col("coarse").to_vec(),
                &[],
            ));
        }
    }
    for (file, title, label, values, arr) in maps {
        let path = fig.join(file);
        let c = cells(values);
        map(
            &path,
            &MapSpec {
                title,
                label,
                cells: &c,
                cell: 1.0,
                walls: &wall_pts,
                arrows: arr,
                range: None,
            },
        )?;
        written.push(path);
    }
    Ok(micro)
}

/// Centreline profiles against the Newtonian run.
fn centreline(
    dir: &Path,
    newtonian: Option<&Path>,
    fig: &Path,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let centre = Table::read(&line_file(dir, 0.0))?;
    let newt = newtonian
        .map(|d| Table::read(&line_file(d, 0.0)))
        .transpose()?;
    for (file, col, title, ylab) in [
        (
            "centreline_vx.png",
            "vx",
            "centreline velocity",
            "v_x (b/τe)",
        ),
        (
            "centreline_p_tot.png",
            "p_tot",
            "centreline total pressure P(tot)",
            "P(tot) (η0/τe)",
        ),
        (
            "centreline_psd.png",
            "psd",
            "centreline principal stress difference",
            "PSD (η0/τe)",
        ),
    ] {
        let mut series = vec![Series::line(
            "this run",
            centre
                .col("x")
                .iter()
                .copied()
                .zip(centre.col(col).iter().copied())
                .collect(),
        )];
        if let Some(n) = &newt {
            series.push(Series::line(
                "Newtonian",
                n.col("x")
                    .iter()
                    .copied()
                    .zip(n.col(col).iter().copied())
                    .collect(),
            ));
        }
        let path = fig.join(file);
        chart(&path, title, "x (b)", ylab, false, false, &series)?;
        written.push(path);
    }
    Ok(())
}

/// Lines near the narrow-section wall: y = −0.5 and the one next to it.
fn wall_lines(
    dir: &Path,
    micro: bool,
    fig: &Path,
    written: &mut Vec<PathBuf>,
) -> anyhow::Result<()> {
    let ys: Vec<f64> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|n| {
            n.strip_prefix("avg_line_y")
                .and_then(|r| r.strip_suffix(".csv"))
                .map(str::to_string)
        })
        .filter_map(|s| s.replace('m', "-").replace('p', ".").parse().ok())
        .filter(|y: &f64| *y != 0.0)
        .collect();
    if micro && !ys.is_empty() {
        let tables: Vec<(f64, Table)> = ys
            .iter()
            .filter_map(|y| Table::read(&line_file(dir, *y)).ok().map(|t| (*y, t)))
            .collect();
        for (file, cols, title, ylab) in [
            (
                "lines_wi.png",
                &["wi_s", "wi_e"][..],
                "Weissenberg numbers along the lines",
                "Wi",
            ),
            ("lines_z.png", &["z"][..], "Z̄ along the lines", "Z̄"),
        ] {
            let mut series = Vec::new();
            for (y, t) in &tables {
                for c in cols {
                    series.push(Series::line(
                        &format!("{c}, y = {y} b"),
                        t.col("x")
                            .iter()
                            .copied()
                            .zip(t.col(c).iter().copied())
                            .collect(),
                    ));
                }
            }
            let path = fig.join(file);
            chart(&path, title, "x (b)", ylab, false, false, &series)?;
            written.push(path);
        }
    }
    Ok(())
}

/// n(s/L) at four probes and the probe table.
fn probes(dir: &Path, fig: &Path, written: &mut Vec<PathBuf>) -> anyhow::Result<()> {
    let ns = Table::read(&dir.join("probe_ns.csv"))?;
    let want = [(-30.0, 0.0), (-15.0, 0.0), (0.0, -7.0), (14.0, -7.0)];
    let mut series = Vec::new();
    for (px, py) in want {
        let pts: Vec<(f64, f64)> = (0..ns.rows)
            .filter(|&k| (ns.col("x")[k] - px).abs() < 1e-6 && (ns.col("y")[k] - py).abs() < 1e-6)
            .map(|k| (ns.col("s_over_l")[k], ns.col("n")[k]))
            .collect();
        if !pts.is_empty() {
            series.push(Series::line(&format!("({px}, {py}) b"), pts));
        }
    }
    if !series.is_empty() {
        let path = fig.join("ns_probes.png");
        chart(
            &path,
            "entanglement density along the chain n(s/L)",
            "s/L",
            "n (1/a)",
            false,
            false,
            &series,
        )?;
        written.push(path);
    }
    let p = Table::read(&dir.join("probes.csv"))?;
    let mut lines = vec![format!(
        "{:>14} {:>8} {:>18} {:>16} {:>16}",
        "probe (b)", "samples", "λmax", "θ (deg)", "Z̄"
    )];
    for k in 0..p.rows {
        lines.push(format!(
            "{:>14} {:>8} {:>9.4} ± {:<6.4} {:>8.2} ± {:<5.2} {:>7.3} ± {:<6.3}",
            format!("({}, {})", p.col("x")[k], p.col("y")[k]),
            p.col("samples")[k],
            p.col("lambda_max")[k],
            p.col("lambda_max_se")[k],
            p.col("theta")[k],
            p.col("theta_se")[k],
            p.col("z")[k],
            p.col("z_se")[k]
        ));
    }
    let path = fig.join("probes.png");
    text(
        &path,
        "orientation at the probes (mean ± standard error over the window)",
        &lines,
    )?;
    written.push(path);
    Ok(())
}
