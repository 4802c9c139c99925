//! `mss pareto CONFIG`: speed against accuracy. One scene is run in several
//! variants of its fidelity knobs (multi-rate k, chains per particle Np, common random
//! numbers, the model), each is timed and compared with a reference run on what a user
//! reads (centreline v_x and PSD, probe λmax and θ, the Z̄ field), and the wall time and
//! error of every variant go into `pareto.csv` and `pareto.png` with the Pareto front
//! marked.
//!
//! A variant is named by `-`-joined tokens: `k<N>` (coupling.micro-every), `np<N>`
//! (model.chains), `crn` (model.common-streams), `seed<N>`, `rp` (the Rolie-Poly fit to
//! the slip-link melt in place of the chains), `wi<X>` (the per-particle policy, model.policy
//! with wi-up = X) and `ref` (the config as it is). The error
//! score of a variant is the worst of its errors over the tolerances:
//! max(vx_rms / 2 %, psd_rms / 5 %, θ / 3°), each tolerance raised to the seed-to-seed
//! spread where that is larger; a score ≤ 1 meets them. The spread is measured by the runs
//! of the sweep whose configs differ by their seed alone: the reference and its seed twins
//! (`seed<N>` variants or finished runs) when it has any, otherwise the first run that has
//! twins and those twins. With two such runs it is their difference; with more it is the
//! range, quantity by quantity (θ probe by probe): the largest difference between any two
//! of them. The CSV names the runs and every pair's differences.

use macro_solver::config::Config;
use macro_solver::output::figures::Table;
use macro_solver::output::plot::{Layout, Series, chart_with};
use macro_solver::run::{Backend, RunOptions, run};
use plotters::prelude::SeriesLabelPosition;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Tolerances (centreline v_x, PSD: relative rms; θ: degrees).
pub const TOL_VX: f64 = 0.02;
/// PSD tolerance.
pub const TOL_PSD: f64 = 0.05;
/// θ tolerance (degrees) at probes with λmax − 1/3 > [`ORIENTED`].
pub const TOL_THETA: f64 = 3.0;
/// Where a probe counts as oriented.
pub const ORIENTED: f64 = 0.02;

/// One variant of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    /// Its name (the tokens).
    pub label: String,
    /// Macro steps per micro update.
    pub k: Option<u64>,
    /// Chains per particle.
    pub chains: Option<usize>,
    /// Common random numbers.
    pub common: bool,
    /// Seed.
    pub seed: Option<u64>,
    /// The Rolie-Poly stand-in instead of the chains.
    pub rolie_poly: bool,
    /// The per-particle policy: the Rolie-Poly stand-in below this Wi, chains above.
    pub policy: Option<f64>,
}

impl Variant {
    /// Parse `k10-np50-crn` and the like.
    pub fn parse(label: &str) -> Result<Variant, String> {
        let mut v = Variant {
            label: label.to_string(),
            k: None,
            chains: None,
            common: false,
            seed: None,
            rolie_poly: false,
            policy: None,
        };
        let num = |t: &str, p: &str| -> Result<u64, String> {
            t[p.len()..]
                .parse::<u64>()
                .map_err(|_| format!("variant `{label}`: `{t}` needs a whole number after `{p}`"))
        };
        for t in label.split('-') {
            match t {
                "ref" => {}
                "crn" => v.common = true,
                "rp" => v.rolie_poly = true,
                _ if t.starts_with("np") => v.chains = Some(num(t, "np")? as usize),
                _ if t.starts_with("k") => v.k = Some(num(t, "k")?),
                _ if t.starts_with("seed") => v.seed = Some(num(t, "seed")?),
                _ if t.starts_with("wi") => {
                    let x = t[2..]
                        .parse::<f64>()
                        .ok()
                        .filter(|x| *x > 0.0)
                        .ok_or_else(|| {
                            format!(
                                "variant `{label}`: `{t}` needs a Weissenberg number > 0 after `wi`"
                            )
                        })?;
                    v.policy = Some(x);
                }
                _ => {
                    return Err(format!(
                        "variant `{label}`: unknown token `{t}` (allowed: ref, k<N>, np<N>, crn, seed<N>, rp, wi<X>)"
                    ));
                }
            }
        }
        Ok(v)
    }

    /// The config text of this variant of `base` (the run is named `<name>-<label>`).
    pub fn apply(&self, base: &str, name: &str) -> Result<String, String> {
        let mut t: toml::Table = base.parse().map_err(|e| format!("{e}"))?;
        t.insert(
            "name".into(),
            toml::Value::String(format!("{name}-{}", self.label)),
        );
        if let Some(s) = self.seed {
            t.insert("seed".into(), toml::Value::Integer(s as i64));
        }
        let table = |t: &mut toml::Table, key: &str| -> Result<toml::Table, String> {
            match t.remove(key) {
                None => Ok(toml::Table::new()),
                Some(toml::Value::Table(x)) => Ok(x),
                Some(_) => Err(format!("`{key}` is not a table")),
            }
        };
        if let Some(k) = self.k {
            let mut c = table(&mut t, "coupling")?;
            c.insert("micro-every".into(), toml::Value::Integer(k as i64));
            t.insert("coupling".into(), toml::Value::Table(c));
        }
        let mut m = table(&mut t, "model")?;
        let is_chains = matches!(
            m.get("name").and_then(|x| x.as_str()),
            Some("slip-link") | Some("hookean-dumbbell")
        );
        if (self.chains.is_some() || self.common) && !is_chains {
            return Err(format!(
                "variant `{}`: np/crn need a chain model in [model]",
                self.label
            ));
        }
        if let Some(wi) = self.policy {
            if m.get("name").and_then(|x| x.as_str()) != Some("slip-link") {
                return Err(format!(
                    "variant `{}`: wi<X> (the per-particle policy) needs a slip-link [model]",
                    self.label
                ));
            }
            let mut p = toml::Table::new();
            p.insert("wi-up".into(), toml::Value::Float(wi));
            m.insert("policy".into(), toml::Value::Table(p));
        }
        if let Some(n) = self.chains {
            m.insert("chains".into(), toml::Value::Integer(n as i64));
        }
        if self.common {
            m.insert("common-streams".into(), toml::Value::Boolean(true));
        }
        if self.rolie_poly {
            // The Rolie-Poly fit to the slip-link melt of [model] (micro-pool/data/rheo/rp).
            let melt: Option<micro_pool::ModelParams> =
                toml::Value::Table(m.clone()).try_into().ok();
            let fit = macro_solver::config::rolie_poly_stand_in(melt.as_ref())
                .map_err(|e| format!("variant `{}`: {e}", self.label))?;
            let v = toml::Value::try_from(&fit).map_err(|e| e.to_string())?;
            match v {
                toml::Value::Table(x) => m = x,
                _ => return Err("the Rolie-Poly fit is not a table".into()),
            }
        }
        t.insert("model".into(), toml::Value::Table(m));
        toml::to_string(&t).map_err(|e| e.to_string())
    }
}

/// The default sweep around a chain-model config.
pub fn default_variants() -> Vec<String> {
    [
        "ref",
        "seed2",
        "k2",
        "k5",
        "k10",
        "k20",
        "k10-crn",
        "k10-np50",
        "k10-np50-crn",
        "rp",
        "k20-wi0.5",
        "k20-wi1",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// Errors of a run against the reference (NaN where a quantity is missing).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Errors {
    /// Centreline v_x: rms difference over rms of the reference.
    pub vx_rms: f64,
    /// Centreline v_x: largest difference over the largest |v_x| of the reference.
    pub vx_max: f64,
    /// Centreline PSD: rms difference over rms of the reference.
    pub psd_rms: f64,
    /// Probes: largest |Δλmax|.
    pub lambda_max: f64,
    /// Oriented probes (reference λmax − 1/3 > 0.02): largest |Δθ| (degrees, mod 180).
    pub theta_max: f64,
    /// Probes counted for θ.
    pub oriented: usize,
    /// |Δθ| (degrees, mod 180) at each probe, NaN where the reference is not oriented.
    pub theta: Vec<f64>,
    /// Z̄ field: rms of (Z̄ − Z̄_ref)/Z̄_ref over the binned cells both runs filled (NaN
    /// for a model without entanglements, which writes Z̄ = 0).
    pub z_rms: f64,
}

impl Errors {
    /// max(vx/2 %, psd/5 %, θ/3°), ignoring NaN terms.
    #[cfg(test)]
    pub fn score(&self) -> f64 {
        self.score_with(None)
    }

    /// The score with each tolerance raised to the seed-to-seed spread `floor` of the
    /// reference where that is larger (never tighter than that spread). The θ
    /// tolerance is raised probe by probe: at each probe to the spread's |Δθ| there.
    pub fn score_with(&self, floor: Option<&Errors>) -> f64 {
        let f = |tol: f64, n: Option<f64>| n.filter(|x| x.is_finite()).map_or(tol, |x| tol.max(x));
        let theta = match floor {
            Some(fl) if fl.theta.len() == self.theta.len() && !self.theta.is_empty() => self
                .theta
                .iter()
                .zip(&fl.theta)
                .filter(|(t, _)| t.is_finite())
                .map(|(t, n)| t / f(TOL_THETA, Some(*n)))
                .fold(f64::NAN, f64::max),
            _ => self.theta_max / f(TOL_THETA, floor.map(|e| e.theta_max)),
        };
        [
            self.vx_rms / f(TOL_VX, floor.map(|e| e.vx_rms)),
            self.psd_rms / f(TOL_PSD, floor.map(|e| e.psd_rms)),
            theta,
        ]
        .into_iter()
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max)
    }
}

fn rel_rms(a: &[f64], r: &[f64]) -> f64 {
    let (mut d, mut n, mut c) = (0.0, 0.0, 0usize);
    for (x, y) in a.iter().zip(r) {
        if x.is_finite() && y.is_finite() {
            d += (x - y) * (x - y);
            n += y * y;
            c += 1;
        }
    }
    if c == 0 || n == 0.0 {
        f64::NAN
    } else {
        (d / n).sqrt()
    }
}

fn col_or_nan(t: &Table, name: &str) -> Vec<f64> {
    if t.has(name) {
        t.col(name).to_vec()
    } else {
        vec![f64::NAN; t.rows]
    }
}

/// The smallest angle between two directions given in degrees (mod 180).
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(180.0);
    d.min(180.0 - d)
}

/// Compare the time averages of `run` with those of `reference`.
pub fn compare(reference: &Path, run: &Path) -> anyhow::Result<Errors> {
    let line = |d: &Path| Table::read(&d.join("avg_line_y0.csv"));
    let (lr, la) = (line(reference)?, line(run)?);
    anyhow::ensure!(
        lr.rows == la.rows && lr.col("x") == la.col("x"),
        "{} and {}: the centreline samples differ (other geometry?)",
        reference.display(),
        run.display()
    );
    let (vr, va) = (lr.col("vx"), la.col("vx"));
    let vmax = vr.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let vx_max = va
        .iter()
        .zip(vr)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
        / vmax;
    let psd_rms = rel_rms(&col_or_nan(&la, "psd"), &col_or_nan(&lr, "psd"));
    let (pr, pa) = (
        Table::read(&reference.join("probes.csv"))?,
        Table::read(&run.join("probes.csv"))?,
    );
    anyhow::ensure!(pr.rows == pa.rows, "the probe tables differ in length");
    let (lam_r, lam_a) = (col_or_nan(&pr, "lambda_max"), col_or_nan(&pa, "lambda_max"));
    let (th_r, th_a) = (col_or_nan(&pr, "theta"), col_or_nan(&pa, "theta"));
    let mut lambda_max = f64::NAN;
    let mut theta_max = f64::NAN;
    let mut oriented = 0;
    let mut theta = vec![f64::NAN; pr.rows];
    for i in 0..pr.rows {
        if lam_r[i].is_finite() && lam_a[i].is_finite() {
            lambda_max = (lam_a[i] - lam_r[i]).abs().max(lambda_max.max(0.0));
        }
        if lam_r[i] - 1.0 / 3.0 > ORIENTED && th_r[i].is_finite() && th_a[i].is_finite() {
            oriented += 1;
            theta[i] = angle_diff(th_a[i], th_r[i]);
            theta_max = theta[i].max(theta_max.max(0.0));
        }
    }
    let (fr, fa) = (
        Table::read(&reference.join("fields_avg.csv"))?,
        Table::read(&run.join("fields_avg.csv"))?,
    );
    let z_rms = if fr.has("z") && fa.has("z") {
        // Cells by their centre: a cell no particle visited is not written.
        let key = |t: &Table, i: usize| {
            (
                (t.col("x")[i] * 1e3).round() as i64,
                (t.col("y")[i] * 1e3).round() as i64,
            )
        };
        let theirs: std::collections::HashMap<(i64, i64), (f64, f64)> = (0..fa.rows)
            .map(|i| (key(&fa, i), (fa.col("z")[i], fa.col("count")[i])))
            .collect();
        let (mut s, mut n) = (0.0, 0usize);
        for i in 0..fr.rows {
            let (zr, cr) = (fr.col("z")[i], fr.col("count")[i]);
            if let Some(&(za, ca)) = theirs.get(&key(&fr, i))
                && cr > 0.0
                && ca > 0.0
                && zr.is_finite()
                && za.is_finite()
                && zr > 0.0
                && za > 0.0
            {
                s += ((za - zr) / zr).powi(2);
                n += 1;
            }
        }
        if n > 0 {
            (s / n as f64).sqrt()
        } else {
            f64::NAN
        }
    } else {
        f64::NAN
    };
    Ok(Errors {
        vx_rms: rel_rms(va, vr),
        vx_max,
        psd_rms,
        lambda_max,
        theta_max,
        oriented,
        theta,
        z_rms,
    })
}

/// Which points are on the Pareto front of (cost, error), both to be small.
pub fn front(points: &[(f64, f64)]) -> Vec<bool> {
    points
        .iter()
        .map(|&(c, e)| {
            c.is_finite()
                && e.is_finite()
                && !points.iter().any(|&(c2, e2)| {
                    c2.is_finite() && e2.is_finite() && c2 <= c && e2 <= e && (c2 < c || e2 < e)
                })
        })
        .collect()
}

/// One measured variant.
#[derive(Debug, Clone)]
pub struct Row {
    /// The variant.
    pub label: String,
    /// Wall time of the run (s).
    pub wall: f64,
    /// Chain-steps per second of the run.
    pub chain_steps_per_second: f64,
    /// Errors against the reference.
    pub errors: Errors,
    /// The score, against the seed-to-seed floor when the sweep has one.
    pub score: f64,
    /// On the front.
    pub front: bool,
}

/// What a sweep measured.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// One row per variant and finished run, in order.
    pub rows: Vec<Row>,
    /// The run every row is compared with.
    pub reference: PathBuf,
    /// The seed-to-seed spread that raises the tolerances, when the sweep has two or more
    /// runs that differ by their seed alone.
    pub spread: Option<Spread>,
}

/// The seed-to-seed spread of a sweep.
#[derive(Debug, Clone)]
pub struct Spread {
    /// Runs whose configs differ by their seed alone: the reference first and its seed
    /// twins when it has any, otherwise the first run with twins and its twins.
    pub runs: Vec<PathBuf>,
    /// Whether `runs` are the reference and its twins.
    pub of_reference: bool,
    /// The differences of every pair (i < j) of `runs`: (i, j, errors of j against i).
    pub pairs: Vec<(usize, usize, Errors)>,
    /// The range: quantity by quantity (θ probe by probe) the largest of the pairs'
    /// differences (NaN where no pair has the quantity).
    pub range: Errors,
}

impl Spread {
    /// Measure the spread of `runs` (two or more run directories).
    pub fn measure(runs: Vec<PathBuf>, of_reference: bool) -> anyhow::Result<Spread> {
        let mut pairs = Vec::new();
        for i in 0..runs.len() {
            for j in i + 1..runs.len() {
                pairs.push((i, j, compare(&runs[i], &runs[j])?));
            }
        }
        let range = pairs
            .iter()
            .map(|p| p.2.clone())
            .reduce(|a, b| a.largest(&b))
            .unwrap_or_default();
        Ok(Spread {
            runs,
            of_reference,
            pairs,
            range,
        })
    }
}

impl Errors {
    /// Quantity by quantity (θ probe by probe) the larger of two sets of errors, a NaN
    /// giving way to a number.
    pub fn largest(&self, o: &Errors) -> Errors {
        let theta = if self.theta.len() == o.theta.len() {
            self.theta
                .iter()
                .zip(&o.theta)
                .map(|(a, b)| a.max(*b))
                .collect()
        } else if self.theta.len() > o.theta.len() {
            self.theta.clone()
        } else {
            o.theta.clone()
        };
        Errors {
            vx_rms: self.vx_rms.max(o.vx_rms),
            vx_max: self.vx_max.max(o.vx_max),
            psd_rms: self.psd_rms.max(o.psd_rms),
            lambda_max: self.lambda_max.max(o.lambda_max),
            theta_max: self.theta_max.max(o.theta_max),
            oriented: self.oriented.max(o.oriented),
            theta,
            z_rms: self.z_rms.max(o.z_rms),
        }
    }
}

/// Run the sweep: each variant of the config in `base_text` into `out/<name>-<label>`
/// (reusing a finished run there when its config is the same), then the finished runs
/// `extra` as they are, all compared with `reference` (a run directory) or, without it,
/// with the first variant (the first of `extra` when there are no variants).
pub fn sweep(
    base_text: &str,
    file: &str,
    variants: &[String],
    reference: Option<&Path>,
    workers: Option<usize>,
    extra: &[PathBuf],
    out: &Path,
) -> anyhow::Result<Sweep> {
    let base = Config::from_str(base_text, file)?;
    let name = base.name().to_string();
    let parsed: Vec<Variant> = variants
        .iter()
        .map(|v| Variant::parse(v).map_err(anyhow::Error::msg))
        .collect::<anyhow::Result<_>>()?;
    // (variant, run directory, wall, chain-steps/s)
    let mut done: Vec<(Variant, PathBuf, f64, f64)> = Vec::new();
    for v in &parsed {
        let text = v.apply(base_text, &name).map_err(anyhow::Error::msg)?;
        let cfg = Config::from_str(&text, &format!("{file} (variant {})", v.label))?;
        let dir = out.join(cfg.name());
        let summary = dir.join("summary.json");
        let same = std::fs::read_to_string(dir.join("config.toml"))
            .map(|t| t == cfg.resolved_toml())
            .unwrap_or(false);
        if !(same && summary.exists()) {
            eprintln!("pareto: running {} into {} ...", v.label, dir.display());
            let mut opts = RunOptions::for_config(&cfg);
            // The sweep owns its run directories: a new sweep replaces their runs.
            opts.force = true;
            opts.out = dir.clone();
            opts.progress = false;
            opts.backend = Backend::from_flags(workers, None, cfg.raw.model.kind());
            opts.workers = workers;
            run(&cfg, &opts)?;
        } else {
            eprintln!("pareto: {} done before in {}", v.label, dir.display());
        }
        let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary)?)?;
        let wall = s["wall_seconds"].as_f64().unwrap_or(f64::NAN);
        let cps = s["chain_steps_per_second"].as_f64().unwrap_or(f64::NAN);
        done.push((v.clone(), dir, wall, cps));
    }
    for dir in extra {
        let path = dir.join("summary.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            anyhow::anyhow!(
                "--run {}: {e} (a finished run has a summary.json)",
                dir.display()
            )
        })?;
        let s: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let mut label = s["scene"]
            .as_str()
            .map_or_else(|| dir.display().to_string(), |n| n.to_string());
        if done.iter().any(|d| d.0.label == label) {
            // Two runs of one scene: tell them apart by their directories' names.
            label = dir
                .file_name()
                .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into());
        }
        let wall = s["wall_seconds"].as_f64().unwrap_or(f64::NAN);
        let cps = s["chain_steps_per_second"].as_f64().unwrap_or(f64::NAN);
        let v = Variant::parse("ref").map_err(anyhow::Error::msg)?;
        done.push((Variant { label, ..v }, dir.clone(), wall, cps));
    }
    let refdir = match reference {
        Some(r) => r.to_path_buf(),
        None => done
            .first()
            .map(|d| d.1.clone())
            .ok_or_else(|| anyhow::anyhow!("no variants"))?,
    };
    // The seed-to-seed spread: the runs whose configs differ by their seed alone (`seed2`
    // beside `ref`, `k20-seed2` beside `k20`, or finished runs of --run). The reference
    // and its twins are preferred (then it is the reference's spread); otherwise the first
    // run with twins and its twins, named in the CSV.
    let dirs: Vec<PathBuf> = std::iter::once(refdir.clone())
        .chain(done.iter().map(|d| d.1.clone()).filter(|d| *d != refdir))
        .collect();
    let mut family = Vec::new();
    for (i, a) in dirs.iter().enumerate() {
        let mut twins = Vec::new();
        for b in &dirs[i + 1..] {
            if differs_by_seed_only(a, b)? && !twins.contains(b) {
                twins.push(b.clone());
            }
        }
        if !twins.is_empty() {
            family = std::iter::once(a.clone()).chain(twins).collect();
            break;
        }
    }
    let spread = if family.is_empty() {
        None
    } else {
        let of_reference = family[0] == refdir;
        eprintln!(
            "pareto: {} differ by their seed alone: their range is the seed-to-seed spread{}",
            family
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            if of_reference {
                " (the reference's)"
            } else {
                ""
            }
        );
        Some(Spread::measure(family, of_reference)?)
    };
    let floor = spread.as_ref().map(|s| &s.range);
    let mut rows = Vec::new();
    for (v, dir, wall, cps) in done {
        let errors = compare(&refdir, &dir)?;
        rows.push(Row {
            label: v.label,
            errors,
            score: f64::NAN,
            wall,
            chain_steps_per_second: cps,
            front: false,
        });
    }
    for r in rows.iter_mut() {
        r.score = r.errors.score_with(floor);
    }
    let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.wall, r.score)).collect();
    for (r, f) in rows.iter_mut().zip(front(&pts)) {
        r.front = f;
    }
    Ok(Sweep {
        rows,
        reference: refdir,
        spread,
    })
}

/// Whether the configs (`config.toml`) of two run directories differ by their `seed`
/// alone (the scene `name` aside), the seeds being different. Each is read and resolved
/// again by this build, so a key a later build added with its default does not count.
pub fn differs_by_seed_only(a: &Path, b: &Path) -> anyhow::Result<bool> {
    let read = |d: &Path| -> anyhow::Result<toml::Table> {
        let p = d.join("config.toml");
        let text =
            std::fs::read_to_string(&p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?;
        let resolved = Config::from_str(&text, &p.display().to_string())?.resolved_toml();
        resolved
            .parse::<toml::Table>()
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))
    };
    let (mut ta, mut tb) = (read(a)?, read(b)?);
    let (sa, sb) = (ta.remove("seed"), tb.remove("seed"));
    ta.remove("name");
    tb.remove("name");
    Ok(sa != sb && ta == tb)
}

/// `pareto.csv`.
pub fn csv(sweep: &Sweep) -> String {
    let rows = &sweep.rows;
    let mut s = format!(
        "# reference: {}\n# score = max(vx_rms/{TOL_VX}, psd_rms/{TOL_PSD}, theta_max/{TOL_THETA}), each tolerance raised to the seed-to-seed spread (the range of the runs that differ by their seed alone: the largest difference of any two, theta probe by probe) where that is larger; <= 1 meets issue 7's tolerances\n",
        sweep.reference.display()
    );
    let probes = |e: &Errors| {
        e.theta
            .iter()
            .map(|t| format!("{t:.1}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    match &sweep.spread {
        Some(sp) => {
            let e = &sp.range;
            let _ = writeln!(
                s,
                "# seed-to-seed spread: the range of {} runs that differ by their seed alone{}: vx_rms {:.4e}, psd_rms {:.4e}, theta_max {:.3}, theta by probe [{}]",
                sp.runs.len(),
                if sp.of_reference {
                    " (the reference's)"
                } else {
                    " (not the reference's: other runs)"
                },
                e.vx_rms,
                e.psd_rms,
                e.theta_max,
                probes(e)
            );
            for (i, j, e) in &sp.pairs {
                let _ = writeln!(
                    s,
                    "#   {} against {}: vx_rms {:.4e}, psd_rms {:.4e}, theta_max {:.3}, theta by probe [{}]",
                    sp.runs[*j].display(),
                    sp.runs[*i].display(),
                    e.vx_rms,
                    e.psd_rms,
                    e.theta_max,
                    probes(e)
                );
            }
        }
        None => {
            s.push_str("# seed-to-seed spread: none (no two runs differ by their seed alone)\n")
        }
    }
    s.push_str("variant,wall_seconds,chain_steps_per_second,vx_rms,vx_max,psd_rms,lambda_max,theta_max,oriented_probes,z_rms,score,pareto\n");
    for r in rows {
        let e = &r.errors;
        let _ = writeln!(
            s,
            "{},{:.1},{:.4e},{:.4e},{:.4e},{:.4e},{:.4e},{:.3},{},{:.4e},{:.3},{}",
            r.label,
            r.wall,
            r.chain_steps_per_second,
            e.vx_rms,
            e.vx_max,
            e.psd_rms,
            e.lambda_max,
            e.theta_max,
            e.oriented,
            e.z_rms,
            r.score,
            r.front
        );
    }
    s
}

/// `pareto.png`: score against wall time, one marker per variant, the front as a line.
/// The score axis is linear from 0 (the reference sits there) when the other runs' scores
/// lie within a factor of 10 of each other, the legend above them; log10 otherwise.
pub fn png(rows: &[Row], path: &Path, title: &str) -> anyhow::Result<()> {
    let scores: Vec<f64> = rows
        .iter()
        .map(|r| r.score)
        .filter(|s| s.is_finite() && *s > 0.0)
        .collect();
    let (lo, hi) = scores
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), s| (a.min(*s), b.max(*s)));
    let log = scores.is_empty() || hi > 10.0 * lo;
    let y = |s: f64| if log { s.max(1e-3) } else { s };
    let mut series: Vec<Series> = rows
        .iter()
        .map(|r| {
            Series::dots(
                &format!("{} ({:.2})", r.label, r.score),
                vec![(r.wall, y(r.score))],
            )
        })
        .collect();
    let mut f: Vec<(f64, f64)> = rows
        .iter()
        .filter(|r| r.front)
        .map(|r| (r.wall, y(r.score)))
        .collect();
    f.sort_by(|a, b| a.0.total_cmp(&b.0));
    series.push(Series::line("Pareto front", f));
    series.push(Series::line(
        "tolerance (score 1)",
        vec![
            (
                rows.iter().map(|r| r.wall).fold(f64::INFINITY, f64::min),
                1.0,
            ),
            (rows.iter().map(|r| r.wall).fold(0.0, f64::max), 1.0),
        ],
    ));
    let layout = if log {
        Layout::default()
    } else {
        // The runs in the lower 40 % of the height, the legend (a line per series) above.
        let top = hi.max(1.0) * 1.05 * (1.0 + 0.06 * series.len() as f64).max(2.5);
        Layout {
            y_range: Some((0.0, top)),
            legend: SeriesLabelPosition::UpperRight,
        }
    };
    chart_with(
        path,
        title,
        ("wall time (s)", "error score: max(vx/2 %, PSD/5 %, θ/3°)"),
        (true, log),
        &series,
        layout,
    )
}
#[cfg(test)]
mod tests;
