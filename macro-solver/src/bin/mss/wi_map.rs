//! `mss stability --wi`: where each constitutive method fails as the Weissenberg number
//! grows. Oldroyd-B in its three conformation formulations (`direct`: exact congruent
//! deformation; `log`, `sqrt`: explicit Heun steps of the log- and square-root
//! formulations) and the slip-link melt (no tensor to lose) in the confined-cylinder scene
//! and the 4:1:4 contraction, at one resolution, each run for a few relaxation times or
//! until a detector stops it ([`classify`]: lost positive definiteness, blow-up, density
//! drift, clustering). Outputs `wi_map.csv`, `wi_map.png`; the table gives the largest
//! stable Wi per method and, in the cylinder, K(Wi) beside the published values.

use crate::stability::quote;
use macro_solver::config::{Config, ShiftingLaw};
use macro_solver::failure::{Class, Verdict, classify};
use macro_solver::run::run;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// A constitutive method of the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Oldroyd-B, `formulation = "direct"`.
    Direct,
    /// Oldroyd-B, `formulation = "log"`.
    Log,
    /// Oldroyd-B, `formulation = "sqrt"`.
    Sqrt,
    /// The slip-link melt (Z0 = 7, 4 chains per particle, τd = 249 τe).
    SlipLink,
}

impl Method {
    /// Every method, in table order.
    pub const ALL: [Method; 4] = [Method::Direct, Method::Log, Method::Sqrt, Method::SlipLink];

    /// The name on the command line (`--methods`).
    pub fn key(self) -> &'static str {
        match self {
            Method::Direct => "direct",
            Method::Log => "log",
            Method::Sqrt => "sqrt",
            Method::SlipLink => "slip-link",
        }
    }

    /// The name in the CSV.
    pub fn name(self) -> &'static str {
        match self {
            Method::Direct => "oldroyd-b direct",
            Method::Log => "oldroyd-b log",
            Method::Sqrt => "oldroyd-b sqrt",
            Method::SlipLink => "slip-link",
        }
    }
}

/// The scene of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scene {
    /// R = 5 b in a channel 4R wide, 12R long (configs/cylinder-*.toml); Wi = λ U/R.
    Cylinder,
    /// The paper's 4:1:4 channel; Wi = λ U/(ly/2), U the mean velocity in the narrow
    /// section.
    Contraction,
}

impl Scene {
    /// The name in the CSV.
    pub fn name(self) -> &'static str {
        match self {
            Scene::Cylinder => "cylinder",
            Scene::Contraction => "contraction",
        }
    }
}

/// τd of the slip-link melt (τe; micro-pool/data/slip_link_cache.json, Z0 = 7).
const TAU_D_SLIP_LINK: f64 = 249.0;

/// Mean velocity per unit body force of the Newtonian flow (η0 = 1) at resolution 2:
/// the cylinder's channel (Q/width at F = 5e-4: U = 0.002813) and the contraction's narrow
/// section (Q/ly at F = 7.5e-4: 0.3514/14 = 0.0251).
fn mobility(scene: Scene) -> f64 {
    match scene {
        Scene::Cylinder => 0.002813 / 5e-4,
        Scene::Contraction => 0.3514 / 14.0 / 7.5e-4,
    }
}

/// The length scale of Wi: R, or ly/2.
fn length(scene: Scene) -> f64 {
    match scene {
        Scene::Cylinder => 5.0,
        Scene::Contraction => 7.0,
    }
}

/// One run of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct WiCase {
    /// Scene.
    pub scene: Scene,
    /// Method.
    pub method: Method,
    /// The nominal Wi (from the Newtonian mean velocity at the case's force).
    pub wi: f64,
    /// Resolution r (spacing b/r).
    pub resolution: u32,
    /// Run length in relaxation times (λ, or τd for the slip-link melt).
    pub relaxation_times: f64,
    /// The particle-shifting law ([`default_shifting`] unless `--shifting-law` names one).
    pub shifting: ShiftingLaw,
}

/// The shifting law of a scene's cases unless `--shifting-law` names one: `fickian-max`
/// in the cylinder (the particle-speed form vanishes at the stagnation points, and the
/// particles arriving there close up, docs/validation.md), the paper's `fickian` in the
/// contraction.
pub fn default_shifting(scene: Scene) -> ShiftingLaw {
    match scene {
        Scene::Cylinder => ShiftingLaw::FickianMax,
        Scene::Contraction => ShiftingLaw::Fickian,
    }
}

impl WiCase {
    /// Relaxation time λ (Oldroyd-B) or τd (slip-link).
    pub fn relaxation_time(&self) -> f64 {
        match self.method {
            Method::SlipLink => TAU_D_SLIP_LINK,
            _ => self.wi * length(self.scene) / self.velocity(),
        }
    }

    /// The nominal mean velocity: a fixed one for Oldroyd-B (the cylinder at F = 0.05,
    /// the contraction at F = 7.5e-3), Wi L/τd for the slip-link melt.
    fn velocity(&self) -> f64 {
        match (self.method, self.scene) {
            (Method::SlipLink, s) => self.wi * length(s) / TAU_D_SLIP_LINK,
            (_, Scene::Cylinder) => 0.05 * mobility(Scene::Cylinder),
            (_, Scene::Contraction) => 7.5e-3 * mobility(Scene::Contraction),
        }
    }

    /// The body force that gives the nominal velocity in Newtonian flow of viscosity η0.
    pub fn force(&self) -> f64 {
        self.velocity() / mobility(self.scene)
    }

    /// A path-safe name.
    pub fn id(&self) -> String {
        format!(
            "{}-{}-wi{}-r{}",
            self.scene.name(),
            self.method.name().replace(' ', "-"),
            self.wi,
            self.resolution
        )
    }

    /// The config text.
    pub fn toml(&self) -> String {
        let r = self.resolution;
        let geometry = match self.scene {
            Scene::Cylinder => format!(
                "kind = \"channel\"\nlength = 60.0\nwidth = 20.0\nresolution = {r}\n[[geometry.body]]\nname = \"cylinder\"\nshape = \"circle\"\ncentre = [0.0, 0.0]\nradius = 5.0\n"
            ),
            Scene::Contraction => format!(
                "kind = \"contraction\"\nlength = 80.0\nwidth = 56.0\nnarrow-length = 28.0\nnarrow-width = 14.0\nresolution = {r}\n"
            ),
        };
        let t = self.relaxation_time();
        let end = self.relaxation_times * t;
        let (c2, model) = match self.method {
            Method::SlipLink => (
                0.123,
                "name = \"slip-link\"\nz0 = 7.0\nchains = 4\n".to_string(),
            ),
            m => {
                let f = match m {
                    Method::Log => "log",
                    Method::Sqrt => "sqrt",
                    _ => "direct",
                };
                let beta = if self.scene == Scene::Cylinder {
                    0.59
                } else {
                    0.123
                };
                (
                    beta,
                    format!("name = \"oldroyd-b\"\nlambda = {t:e}\nformulation = \"{f}\"\n"),
                )
            }
        };
        // The cylinder's pressure across the body needs a stiff EOS (docs/validation.md);
        // the contraction keeps the paper's C3.
        let c3 = match (self.scene, self.method) {
            (Scene::Cylinder, Method::SlipLink) => 100.0,
            (Scene::Cylinder, _) => 400.0,
            (Scene::Contraction, _) => 25.0,
        };
        let sph = format!("[sph]\nshifting-law = \"{}\"\n", self.shifting.name());
        format!(
            "version = 1\nname = \"{name}\"\n[geometry]\n{geometry}[physics]\nc1 = 0.01\nc2 = {c2}\nc3 = {c3}\nforce = [{f:e}, 0.0]\n{sph}[time]\nend = {end:e}\noutput-interval = {half:e}\n[model]\n{model}[analysis]\naverage-from = {half:e}\nsample-interval = {si:e}\nlines = [0.0]\nprobes = []\n",
            name = self.id(),
            f = self.force(),
            half = 0.5 * end,
            si = end / 40.0,
        )
    }
}

/// The outcome of one case.
#[derive(Debug, Clone)]
pub struct WiOutcome {
    /// The case.
    pub case: WiCase,
    /// How it ended.
    pub verdict: Verdict,
    /// The detector's message ("" when stable).
    pub message: String,
    /// Steps done and planned.
    pub steps: (u64, u64),
    /// Wall seconds.
    pub wall_seconds: f64,
    /// The realised Wi (from the run's mean velocity; stable runs).
    pub wi_realised: Option<f64>,
    /// The cylinder's drag factor K (mean, standard error; stable cylinder runs).
    pub k: Option<(f64, f64)>,
    /// max abs(ρ − 1) (stable runs).
    pub density_max: Option<f64>,
}

/// Run one case in-process into `dir`.
pub fn run_case(case: &WiCase, dir: &Path) -> anyhow::Result<WiOutcome> {
    let cfg = Config::from_str(&case.toml(), "Wi sweep")?;
    let opts = crate::stability::sweep_options(&cfg, dir);
    let start = Instant::now();
    let r = run(&cfg, &opts);
    let wall_seconds = start.elapsed().as_secs_f64();
    let planned = cfg.steps();
    Ok(match r {
        Ok(s) => {
            let width = match case.scene {
                Scene::Cylinder => cfg.raw.geometry.width,
                Scene::Contraction => cfg.raw.geometry.narrow_width,
            };
            let u = s.flow_rate_avg.map(|q| q.0 / width);
            WiOutcome {
                case: case.clone(),
                verdict: Verdict {
                    class: Class::Stable,
                    detector: "",
                    step: None,
                },
                message: String::new(),
                steps: (s.steps, planned),
                wall_seconds,
                wi_realised: u.map(|u| case.relaxation_time() * u / length(case.scene)),
                k: s.bodies
                    .iter()
                    .find(|b| b.name == "cylinder")
                    .and_then(|b| b.drag_factor),
                density_max: Some(s.density_fluctuation_max),
            }
        }
        Err(e) => {
            let verdict = classify(&e);
            WiOutcome {
                case: case.clone(),
                steps: (verdict.step.unwrap_or(0), planned),
                message: format!("{e:#}"),
                verdict,
                wall_seconds,
                wi_realised: None,
                k: None,
                density_max: None,
            }
        }
    })
}

/// Scene names for `--scene`.
pub fn scenes(name: &str) -> anyhow::Result<Vec<Scene>> {
    Ok(match name {
        "cylinder" => vec![Scene::Cylinder],
        "contraction" => vec![Scene::Contraction],
        "both" => vec![Scene::Cylinder, Scene::Contraction],
        other => anyhow::bail!("--scene {other}: allowed are cylinder, contraction, both"),
    })
}

/// The sweep at `resolution` in `scenes`: Wi 0.25, 0.5, 1, 2, 4 for Oldroyd-B (3 λ each) and
/// 0.5, 1, 2, 4 for the slip-link melt (1 τd each). `quick`: the cylinder, Wi = 0.25 and
/// 0.5, direct and log, 1 λ.
pub fn cases(quick: bool, resolution: u32, scenes: &[Scene]) -> Vec<WiCase> {
    let mut v = Vec::new();
    if quick {
        for method in [Method::Direct, Method::Log] {
            for wi in [0.25, 0.5] {
                v.push(WiCase {
                    scene: Scene::Cylinder,
                    method,
                    wi,
                    resolution,
                    relaxation_times: 1.0,
                    shifting: default_shifting(Scene::Cylinder),
                });
            }
        }
        return v;
    }
    select(resolution, scenes, &Selection::default())
}

/// A part of the sweep (`mss stability --wi --methods … --wi-values … --relaxation-times …`):
/// `None` keeps the default of [`cases`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Selection {
    /// Methods, in table order.
    pub methods: Option<Vec<Method>>,
    /// Nominal Wi values, for every method.
    pub wis: Option<Vec<f64>>,
    /// Run length in relaxation times.
    pub relaxation_times: Option<f64>,
    /// The shifting law of every case (None: [`default_shifting`] per scene).
    pub shifting: Option<ShiftingLaw>,
}

impl Selection {
    /// From the command line's lists (comma-separated; empty strings keep the defaults).
    pub fn parse(
        methods: &str,
        wis: &str,
        relaxation_times: Option<f64>,
        shifting: &str,
    ) -> anyhow::Result<Self> {
        let methods = if methods.is_empty() {
            None
        } else {
            Some(
                methods
                    .split(',')
                    .map(|m| {
                        Method::ALL
                            .into_iter()
                            .find(|x| x.key() == m.trim())
                            .ok_or_else(|| {
                                anyhow::anyhow!(
                                    "--methods: `{m}`: allowed are direct, log, sqrt, slip-link"
                                )
                            })
                    })
                    .collect::<anyhow::Result<Vec<_>>>()?,
            )
        };
        let wis = if wis.is_empty() {
            None
        } else {
            Some(
                wis.split(',')
                    .map(|w| {
                        w.trim()
                            .parse::<f64>()
                            .ok()
                            .filter(|x| x.is_finite() && *x > 0.0 && *x <= 1e3)
                            .ok_or_else(|| {
                                anyhow::anyhow!("--wi-values: `{w}`: each must lie in (0, 1000]")
                            })
                    })
                    .collect::<anyhow::Result<Vec<_>>>()?,
            )
        };
        if let Some(n) = relaxation_times
            && !(n.is_finite() && n > 0.0 && n <= 100.0)
        {
            anyhow::bail!("--relaxation-times {n}: must lie in (0, 100]");
        }
        // Xu's law takes a coefficient C in [0, 1] with no default, not the Fickian A = 2
        // of the sweep's configs.
        let shifting = match shifting.trim() {
            "" => None,
            s => Some(
                [ShiftingLaw::Fickian, ShiftingLaw::FickianMax]
                    .into_iter()
                    .find(|l| l.name() == s)
                    .ok_or_else(|| {
                        anyhow::anyhow!(
                            "--shifting-law `{s}`: allowed are fickian, fickian-max (xu needs its own sph.shifting coefficient in [0, 1]; run such a case with mss run)"
                        )
                    })?,
            ),
        };
        Ok(Selection {
            methods,
            wis,
            relaxation_times,
            shifting,
        })
    }
}

/// The cases of `selection` at `resolution` in `scenes` (defaults as in [`cases`]).
pub fn select(resolution: u32, scenes: &[Scene], selection: &Selection) -> Vec<WiCase> {
    let mut v = Vec::new();
    for &scene in scenes {
        for method in Method::ALL {
            if selection
                .methods
                .as_ref()
                .is_some_and(|m| !m.contains(&method))
            {
                continue;
            }
            let (wis, n): (&[f64], f64) = match method {
                Method::SlipLink => (&[0.5, 1.0, 2.0, 4.0], 1.0),
                _ => (&[0.25, 0.5, 1.0, 2.0, 4.0], 3.0),
            };
            for &wi in selection.wis.as_deref().unwrap_or(wis) {
                v.push(WiCase {
                    scene,
                    method,
                    wi,
                    resolution,
                    relaxation_times: selection.relaxation_times.unwrap_or(n),
                    shifting: selection.shifting.unwrap_or(default_shifting(scene)),
                });
            }
        }
    }
    v
}

/// Run the cases into `out/cases/<id>`; `wi_map.csv` after each, `wi_map.png` at the end.
/// Within a scene and method, a Wi above one that failed is not run (recorded as
/// skipped: the map's failure boundary is the first failure).
pub fn sweep(cases: &[WiCase], out: &Path) -> anyhow::Result<Vec<WiOutcome>> {
    std::fs::create_dir_all(out)?;
    let mut all: Vec<WiOutcome> = Vec::new();
    for (k, c) in cases.iter().enumerate() {
        let failed_below = all.iter().any(|o| {
            o.case.scene == c.scene
                && o.case.method == c.method
                && o.case.wi < c.wi
                && o.verdict.class != Class::Stable
        });
        if failed_below {
            eprintln!(
                "[{}/{}] {}: skipped (failed at a lower Wi)",
                k + 1,
                cases.len(),
                c.id()
            );
            continue;
        }
        let o = run_case(c, &out.join("cases").join(c.id()))?;
        eprintln!(
            "[{}/{}] {}: {} ({} of {} steps, {:.1} s){}",
            k + 1,
            cases.len(),
            c.id(),
            o.verdict.class.name(),
            o.steps.0,
            o.steps.1,
            o.wall_seconds,
            o.k.map_or(String::new(), |k| format!(", K = {:.2}", k.0))
        );
        all.push(o);
        std::fs::write(out.join("wi_map.csv"), csv(&all))?;
    }
    plot(&all, &out.join("wi_map.png"))?;
    Ok(all)
}

/// The CSV of the outcomes.
pub fn csv(all: &[WiOutcome]) -> String {
    let mut s = String::from(
        "scene,method,resolution,shifting_law,wi,relaxation_time,force,class,detector,message,steps,steps_planned,wall_seconds,wi_realised,k,k_se,density_max\n",
    );
    for o in all {
        let c = &o.case;
        let opt = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.6e}"));
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:.6e},{:.6e},{},{},{},{},{},{:.1},{},{},{},{}",
            c.scene.name(),
            c.method.name(),
            c.resolution,
            c.shifting.name(),
            c.wi,
            c.relaxation_time(),
            c.force(),
            o.verdict.class.name(),
            quote(o.verdict.detector),
            quote(&o.message),
            o.steps.0,
            o.steps.1,
            o.wall_seconds,
            opt(o.wi_realised),
            opt(o.k.map(|k| k.0)),
            opt(o.k.map(|k| k.1)),
            opt(o.density_max),
        );
    }
    s
}

/// The published drag factor of the confined cylinder, Oldroyd-B β = 0.59 (Alves, Pinho
/// & Oliveira 2001; Hulsen, Fattal & Kupferman 2005), at Wi = 0, 0.1, …, 0.6.
pub const K_PUBLISHED: [(f64, f64); 7] = [
    (0.0, 132.358),
    (0.1, 130.363),
    (0.2, 126.626),
    (0.3, 123.193),
    (0.4, 120.596),
    (0.5, 118.836),
    (0.6, 117.775),
];

/// The published K at `wi` (linear between the tabulated points), None outside them.
pub fn k_published(wi: f64) -> Option<f64> {
    K_PUBLISHED.windows(2).find_map(|w| {
        let ((a, ka), (b, kb)) = (w[0], w[1]);
        (wi >= a && wi <= b).then(|| ka + (kb - ka) * (wi - a) / (b - a))
    })
}

/// A Markdown table: per scene and method, the largest stable Wi, the first failure, and
/// (cylinder) K at each stable Wi with the published value where it exists.
pub fn table(all: &[WiOutcome]) -> String {
    let mut t = String::from(
        "| scene | method | resolution | shifting | largest stable Wi | first failure | K(Wi) (published) |\n|---|---|---|---|---|---|---|\n",
    );
    for scene in [Scene::Cylinder, Scene::Contraction] {
        for m in Method::ALL {
            let rows: Vec<&WiOutcome> = all
                .iter()
                .filter(|o| o.case.scene == scene && o.case.method == m)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let stable = rows
                .iter()
                .filter(|o| o.verdict.class == Class::Stable)
                .map(|o| o.case.wi)
                .fold(None, |a: Option<f64>, w| Some(a.map_or(w, |a| a.max(w))));
            let fail = rows
                .iter()
                .find(|o| o.verdict.class != Class::Stable)
                .map_or("none".to_string(), |o| {
                    format!(
                        "{} at Wi {} (step {} of {})",
                        o.verdict.class.name(),
                        o.case.wi,
                        o.steps.0,
                        o.steps.1
                    )
                });
            let ks: Vec<String> = rows
                .iter()
                .filter_map(|o| {
                    let (k, _) = o.k?;
                    let w = o.wi_realised?;
                    Some(match k_published(w) {
                        Some(p) => format!("{w:.2}: {k:.1} ({p:.1})"),
                        None => format!("{w:.2}: {k:.1}"),
                    })
                })
                .collect();
            let _ = writeln!(
                t,
                "| {} | {} | {} | {} | {} | {} | {} |",
                scene.name(),
                m.name(),
                rows[0].case.resolution,
                rows[0].case.shifting.name(),
                stable.map_or("–".into(), |w| w.to_string()),
                fail,
                if ks.is_empty() {
                    "–".into()
                } else {
                    ks.join("; ")
                }
            );
        }
    }
    t
}

/// The map: one panel per scene, x = Wi (log), y = method, marker colour = class.
pub fn plot(all: &[WiOutcome], path: &Path) -> anyhow::Result<()> {
    macro_solver::output::plot::register();
    let scenes: Vec<Scene> = [Scene::Cylinder, Scene::Contraction]
        .into_iter()
        .filter(|s| all.iter().any(|o| o.case.scene == *s))
        .collect();
    let height = 100 + 320 * scenes.len().max(1) as u32;
    let root = BitMapBackend::new(path, (1620, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(50);
    title.draw(&Text::new(
        "Where each method fails: outcome by Weissenberg number".to_string(),
        (20, 14),
        ("sans-serif", 24).into_font(),
    ))?;
    let (panels, legend_area) = body.split_horizontally(1100);
    let panels = panels.split_evenly((scenes.len().max(1), 1));
    let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
    for (area, &scene) in panels.iter().zip(&scenes) {
        let mut c = ChartBuilder::on(area)
            .caption(
                format!(
                    "{} (nominal Wi; resolution {}; shifting {})",
                    scene.name(),
                    all[0].case.resolution,
                    all.iter()
                        .find(|o| o.case.scene == scene)
                        .map_or("", |o| o.case.shifting.name())
                ),
                ("sans-serif", 18),
            )
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(150)
            .build_cartesian_2d((0.15f64.log10())..(6f64.log10()), -0.5..3.5)?;
        let lab = names.clone();
        c.configure_mesh()
            .x_desc("Wi")
            .x_label_formatter(&|x| format!("{:.2}", 10f64.powf(*x)))
            .y_labels(4)
            .y_label_formatter(&move |y: &f64| {
                let k = y.round();
                if (y - k).abs() < 1e-6 && k >= 0.0 {
                    lab.get(k as usize)
                        .map(|s| s.to_string())
                        .unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 14))
            .disable_y_mesh()
            .draw()?;
        c.draw_series(all.iter().filter(|o| o.case.scene == scene).map(|o| {
            let y = Method::ALL
                .iter()
                .position(|m| *m == o.case.method)
                .unwrap_or(0) as f64;
            Circle::new(
                (o.case.wi.log10(), y),
                10,
                crate::stability::colour(o.verdict.class).filled(),
            )
        }))?;
    }
    crate::stability::legend(&legend_area)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every case of the full sweep is a valid scene with the Wi it names: λ U/L for
    /// Oldroyd-B at the sweep's force, τd U/L at the slip-link case's force.
    #[test]
    fn every_case_is_a_valid_scene_of_its_wi() {
        let all = cases(false, 1, &[Scene::Cylinder, Scene::Contraction]);
        assert_eq!(all.len(), 2 * (3 * 5 + 4));
        for c in &all {
            let cfg =
                Config::from_str(&c.toml(), "test").unwrap_or_else(|e| panic!("{}: {e}", c.id()));
            let wi = c.relaxation_time() * c.force() * mobility(c.scene) / length(c.scene);
            assert!((wi - c.wi).abs() < 1e-9 * c.wi, "{}: Wi {wi}", c.id());
            let end = cfg.raw.time.end;
            assert!((end - c.relaxation_times * c.relaxation_time()).abs() < 1e-6 * end);
        }
    }

    /// `--methods`, `--wi-values` and `--relaxation-times` pick a part of the sweep, and
    /// refuse what they cannot mean.
    #[test]
    fn a_selection_picks_methods_wi_and_length() {
        let sel = Selection::parse("log,direct", "8, 16", Some(1.5), "").unwrap();
        let c = select(2, &[Scene::Cylinder], &sel);
        let got: Vec<(Method, f64)> = c.iter().map(|c| (c.method, c.wi)).collect();
        assert_eq!(
            got,
            [
                (Method::Direct, 8.0),
                (Method::Direct, 16.0),
                (Method::Log, 8.0),
                (Method::Log, 16.0)
            ]
        );
        assert!(c.iter().all(|c| c.resolution == 2
            && c.relaxation_times == 1.5
            && c.shifting == ShiftingLaw::FickianMax));
        // Each law's name is the config's: it reaches the case's config as that law.
        for law in [ShiftingLaw::Fickian, ShiftingLaw::FickianMax] {
            let sel = Selection::parse("direct", "2", None, law.name()).unwrap();
            let c = select(1, &[Scene::Contraction], &sel);
            assert_eq!(c.len(), 1);
            assert_eq!(c[0].shifting, law);
            let cfg = Config::from_str(&c[0].toml(), "test").unwrap();
            assert_eq!(cfg.raw.sph.shifting_law, law, "{}", law.name());
        }
        let c = select(1, &[Scene::Contraction], &Selection::default());
        assert!(c.iter().all(|c| c.shifting == ShiftingLaw::Fickian));
        assert_eq!(
            select(
                1,
                &[Scene::Cylinder, Scene::Contraction],
                &Selection::default()
            ),
            cases(false, 1, &[Scene::Cylinder, Scene::Contraction])
        );
        for (m, w, n, s) in [
            ("cubic", "", None, ""),
            ("", "0", None, ""),
            ("", "x", None, ""),
            ("", "", Some(0.0), ""),
            ("", "", None, "lind"),
            ("", "", None, "xu"),
        ] {
            assert!(
                Selection::parse(m, w, n, s).is_err(),
                "{m:?} {w:?} {n:?} {s:?}"
            );
        }
    }

    #[test]
    fn published_drag_interpolates_between_the_tabulated_points() {
        assert_eq!(k_published(0.0), Some(132.358));
        assert!((k_published(0.45).unwrap() - 0.5 * (120.596 + 118.836)).abs() < 1e-9);
        assert_eq!(k_published(0.7), None);
    }
}
