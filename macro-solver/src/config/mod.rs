//! Scene configuration: TOML parsed into a raw struct, then validated into typed values.
//!
//! Every validation error names the file, the key, the value and the allowed range.
//! Units are the dimensionless ones of SPEC §1 (lengths b, times τe, stresses η0/τe).

use micro_pool::ModelParams;
use micro_pool::math::Real;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod check;
pub mod overrides;
mod swap;
use check::{
    Check, check_analytic, check_geometry, check_model_and_time, check_particles, check_physics,
    check_run, check_scene, check_swaps,
};
pub use check::{Footprint, MAX_PARTICLES, MAX_STEPS};
pub use swap::{ScheduledSwap, SwapConfig, model_from_table, rolie_poly_stand_in};

const GIB: Real = 1024.0 * 1024.0 * 1024.0;

/// The config format version this build reads.
pub const CONFIG_VERSION: u32 = 1;

/// The built-in default scene (`mss run` without a config).
pub const DEFAULT_SCENE: &str = include_str!("../../../configs/quickstart.toml");
/// Name of the built-in default scene.
pub const DEFAULT_SCENE_NAME: &str = "configs/quickstart.toml (built in)";

/// A config error: where, what, and what would have been allowed.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read")]
    Io {
        /// File.
        file: String,
        /// Cause.
        source: std::io::Error,
    },
    /// TOML syntax, an unknown key or a value of the wrong type.
    #[error("{file}: {message}")]
    Parse {
        /// File.
        file: String,
        /// The parser's message (it names the key and the line).
        message: String,
    },
    /// A value out of its allowed range.
    #[error("{file}: `{key}` = {value}: {allowed}")]
    Range {
        /// File.
        file: String,
        /// Dotted key, e.g. `physics.c3`.
        key: String,
        /// The value given.
        value: String,
        /// The allowed range or values.
        allowed: String,
    },
    /// A `--set KEY=VALUE` override that cannot be applied.
    #[error("--set {set}: {why}")]
    Override {
        /// The override as given.
        set: String,
        /// Why it cannot be applied.
        why: String,
    },
}

/// The config file as written.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RawConfig {
    /// Config format version (must be 1).
    pub version: u32,
    /// Scene name, used in outputs.
    pub name: String,
    /// Run seed for every random stream.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Geometry.
    pub geometry: GeometryConfig,
    /// Dimensionless groups and body force.
    pub physics: PhysicsConfig,
    /// SPH numerics.
    #[serde(default)]
    pub sph: SphConfig,
    /// Time stepping and outputs.
    pub time: TimeConfig,
    /// The micro model (`name` picks it; the other keys are its parameters).
    pub model: ModelParams,
    /// Analysis against analytic solutions.
    #[serde(default)]
    pub analysis: AnalysisConfig,
    /// How often the run writes checkpoints.
    #[serde(default)]
    pub checkpoint: CheckpointConfig,
    /// What the run does when a micro worker dies.
    #[serde(default)]
    pub faults: FaultsConfig,
    /// Scheduled model swaps (`[[swap]]` tables), in time order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub swap: Vec<SwapConfig>,
    /// How often the micro side is advanced (multi-rate stepping).
    #[serde(default)]
    pub coupling: CouplingConfig,
    /// Physical units of b, τe, σe and ρ0 (a named melt or values): the run then also
    /// writes summary_si.json and centreline_si.csv.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub units: Option<UnitsConfig>,
}

/// The `[checkpoint]` table.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct CheckpointConfig {
    /// A checkpoint every this many steps (none by default).
    pub every_steps: Option<u64>,
    /// A checkpoint after this many minutes of wall time since the last one (0: off).
    pub every_minutes: Real,
    /// Keep the checkpoints of a run that finished (by default they are removed: a
    /// finished run is not resumed, and they served only its rollbacks and resumes).
    pub keep_after_finish: bool,
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        CheckpointConfig {
            every_steps: None,
            every_minutes: 10.0,
            keep_after_finish: false,
        }
    }
}

/// What to do when a worker process dies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnWorkerDeath {
    /// Start fresh workers, roll back to the last checkpoint and continue.
    Recover,
    /// Stop the run with an error naming the worker and the step.
    Fail,
}

/// The `[faults]` table.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct FaultsConfig {
    /// `recover` or `fail`.
    pub on_worker_death: OnWorkerDeath,
    /// Recoveries in a row (without a new checkpoint in between) before the run gives up.
    pub max_recoveries: u32,
    /// Wait before the first restart (s); doubled for every further one in a row.
    pub backoff: Real,
}

impl Default for FaultsConfig {
    fn default() -> Self {
        FaultsConfig {
            on_worker_death: OnWorkerDeath::Recover,
            max_recoveries: 3,
            backoff: 1.0,
        }
    }
}

/// Multi-rate stepping: the micro model advances every `micro-every` macro steps, over
/// `micro-every` Δt in `micro-substeps` substeps, under κ averaged over those steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct CouplingConfig {
    /// Macro steps per micro update k, in [1, 1000].
    pub micro_every: u64,
    /// Micro substeps per update m, in [1, k].
    pub micro_substeps: u64,
    /// Seconds a step waits for the workers' σ(p) before the run stops, naming the
    /// workers it waits for, in (0, 86400]; the log reports a wait every
    /// min(10 s, step-timeout/2).
    pub step_timeout: Real,
}

impl Default for CouplingConfig {
    fn default() -> Self {
        CouplingConfig {
            micro_every: 1,
            micro_substeps: 1,
            step_timeout: 600.0,
        }
    }
}

fn default_seed() -> u64 {
    1
}

/// Geometry of the scene.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct GeometryConfig {
    /// `channel` or `contraction`.
    pub kind: GeometryKind,
    /// Periodic length Lx (b).
    pub length: Real,
    /// Channel width 2H between the walls (b) (the wide sections of a contraction).
    pub width: Real,
    /// Contraction: length of the narrow section lx (b), centred on x = 0.
    #[serde(default = "narrow_length")]
    pub narrow_length: Real,
    /// Contraction: width of the narrow section ly (b), centred on y = 0.
    #[serde(default = "narrow_width")]
    pub narrow_width: Real,
    /// Resolution r: the particle spacing is b/r (SPEC §1).
    #[serde(default = "one_u32")]
    pub resolution: u32,
    /// Solid bodies inside the channel (`[[geometry.body]]`): circles, rectangles,
    /// polygons. The walls are their union with the channel's two walls (and, for a
    /// contraction, its two blocks).
    #[serde(default, rename = "body", skip_serializing_if = "Vec::is_empty")]
    pub bodies: Vec<crate::geometry::Body>,
}

impl GeometryConfig {
    /// Every body of the scene: a contraction's two blocks, then the config's bodies
    /// (unnamed ones named `body-N`, N their place in `[[geometry.body]]` from 1).
    pub fn all_bodies(&self) -> Vec<crate::geometry::Body> {
        use crate::geometry::Body;
        let mut out = match self.kind {
            GeometryKind::Channel => Vec::new(),
            GeometryKind::Contraction => crate::geometry::Geometry::contraction_blocks(
                self.width,
                self.narrow_length,
                self.narrow_width,
            ),
        };
        out.extend(self.bodies.iter().enumerate().map(|(k, b)| {
            let mut b = b.clone();
            let name = format!("body-{}", k + 1);
            match &mut b {
                Body::Circle { name: n, .. }
                | Body::Rectangle { name: n, .. }
                | Body::Polygon { name: n, .. } => {
                    n.get_or_insert(name);
                }
            }
            b
        }));
        out
    }
}

fn one_u32() -> u32 {
    1
}

fn narrow_length() -> Real {
    28.0
}

fn narrow_width() -> Real {
    14.0
}

/// Kinds of geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GeometryKind {
    /// Straight channel, periodic in x, walls at y = ±width/2.
    Channel,
    /// Periodic contraction–expansion channel (SPEC §2): walls at y = ±width/2 for
    /// abs(x) ≥ narrow-length/2 and at y = ±narrow-width/2 for abs(x) < narrow-length/2.
    Contraction,
}

/// Dimensionless groups of SPEC §1 and the body force.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct PhysicsConfig {
    /// C1 = ρ0 b²/(τe η0): inertia.
    pub c1: Real,
    /// C2 = ηd/η0: Newtonian (dissipative) share of η0, in [0, 1].
    pub c2: Real,
    /// C3 = cs² ρ0 τe/η0: EOS stiffness.
    pub c3: Real,
    /// Body force per unit mass F (η0/(ρ0 b τe)); with `mean-velocity`, F_x is the
    /// drive's starting value.
    pub force: [Real; 2],
    /// Drive at this mean velocity U = Q/width (b/τe): F_x is adjusted every step so
    /// that U follows it (integral control, `drive-time`), so that a Weissenberg number
    /// λU/L is fixed before the run. None: the body force is constant.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_velocity: Option<Real>,
    /// Relaxation time of that drive (τe, default 1): F_x changes by
    /// Δt/drive-time · F_x,start · (U* − U)/U* per step.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drive_time: Option<Real>,
}

impl PhysicsConfig {
    /// The mean-velocity drive, if any: (target U*, relaxation time).
    pub fn drive(&self) -> Option<(Real, Real)> {
        self.mean_velocity
            .map(|u| (u, self.drive_time.unwrap_or(1.0)))
    }
}

/// SPH numerics. Every key has a default.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields, default)]
pub struct SphConfig {
    /// Smoothing length h in units of the particle spacing (Wendland C2, support 2h).
    pub h_factor: Real,
    /// XSPH coefficient ε1 (eq 31), in [0, 1].
    pub xsph: Real,
    /// Particle shifting law.
    pub shifting_law: ShiftingLaw,
    /// Shifting coefficient: ε2 = Xu et al.'s C (shift C U_max Δt R), in [0, 1]; or the
    /// Fickian A (shift −A h |v| Δt ∇C, or −A h U_max Δt ∇C), in [0, 10].
    pub shifting: Real,
    /// How wall particles get their velocity from the mirror point.
    pub wall_velocity: WallVelocity,
    /// Operator for the Newtonian (dissipative) part of the stress in the momentum equation.
    pub viscous: ViscousOperator,
    /// Stop when |ρ − 1| of any particle exceeds this, in (0, 0.5].
    pub max_density_deviation: Real,
    /// Stop when two particles come closer than this (spacings), in [0, 1).
    pub min_distance: Real,
}

impl Default for SphConfig {
    fn default() -> Self {
        SphConfig {
            h_factor: 1.3,
            xsph: 0.1,
            shifting_law: ShiftingLaw::Fickian,
            shifting: 2.0,
            wall_velocity: WallVelocity::Msph,
            viscous: ViscousOperator::Morris,
            max_density_deviation: 0.05,
            min_distance: 0.2,
        }
    }
}

/// Discretisations of ∇·(C2 (κ + κᵀ)).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ViscousOperator {
    /// Morris et al. (1997) Laplacian plus the MSPH ∇(∇·v) term.
    Morris,
    /// MSPH divergence of the MSPH stress (the paper's literal scheme).
    Msph,
}

/// Particle shifting laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShiftingLaw {
    /// Xu, Stansby & Laurence (2009), the paper's choice.
    Xu,
    /// Fickian shifting down the concentration gradient (Lind et al. 2012), scaled by
    /// each particle's own speed: no shifting where the fluid is at rest.
    Fickian,
    /// Fickian shifting scaled by the largest fluid speed instead of the particle's own
    /// (as δ⁺-SPH, Sun et al. 2017): it keeps acting at stagnation points, where the
    /// particle-speed form vanishes and particles arriving on the stagnation line cluster.
    FickianMax,
}

impl ShiftingLaw {
    /// Name as in configs (`sph.shifting-law`).
    pub fn name(self) -> &'static str {
        match self {
            ShiftingLaw::Xu => "xu",
            ShiftingLaw::Fickian => "fickian",
            ShiftingLaw::FickianMax => "fickian-max",
        }
    }
}

/// Interpolation of the fluid velocity at a wall particle's mirror point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WallVelocity {
    /// Shepard-normalised basic SPH (the paper's appendix A.3).
    Shepard,
    /// The MSPH value at the mirror point (exact for linear fields).
    Msph,
}

/// Time stepping and outputs.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct TimeConfig {
    /// End time (τe).
    pub end: Real,
    /// Time step (τe); default: 0.8 × the smallest stability limit of SPEC §2.1.
    #[serde(default)]
    pub dt: Option<Real>,
    /// Interval between outputs (profiles, VTK) (τe).
    pub output_interval: Real,
    /// Run even with a Δt past a stability limit (for stability studies).
    #[serde(default)]
    pub allow_unstable: bool,
}

/// Comparison with analytic solutions, time averages, lines and probes.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct AnalysisConfig {
    /// Which analytic solution applies, if any.
    #[serde(default)]
    pub analytic: AnalyticCase,
    /// Start of the time-average window (τe); no averages without it.
    #[serde(default)]
    pub average_from: Option<Real>,
    /// End of the time-average window (τe); default: the end of the run.
    #[serde(default)]
    pub average_to: Option<Real>,
    /// Interval between samples inside the window (τe); default: time.output-interval.
    #[serde(default)]
    pub sample_interval: Option<Real>,
    /// y of the line samples (b); default: 0, and for a contraction also −0.5 and
    /// −(narrow-width/2 − 0.5) (the paper's y = 0, −0.5b, −6.5b).
    #[serde(default)]
    pub lines: Option<Vec<Real>>,
    /// Probe points [x, y] (b); default: the paper's eight points for a contraction.
    #[serde(default)]
    pub probes: Option<Vec<[Real; 2]>>,
    /// Edge of the square probe box (b), clipped to the fluid.
    #[serde(default = "probe_size")]
    pub probe_size: Real,
}

fn probe_size() -> Real {
    2.0
}

impl Default for AnalysisConfig {
    fn default() -> Self {
        AnalysisConfig {
            analytic: AnalyticCase::None,
            average_from: None,
            average_to: None,
            sample_interval: None,
            lines: None,
            probes: None,
            probe_size: probe_size(),
        }
    }
}

/// Analytic solutions the solver can compare with.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AnalyticCase {
    /// None.
    #[default]
    None,
    /// Newtonian start-up of plane Poiseuille flow (series solution).
    PoiseuilleStartup,
    /// Oldroyd-B start-up of plane Poiseuille flow (Waters & King 1970).
    WatersKing,
    /// Steady plane Poiseuille flow of a generalized-Newtonian fluid (compared at every
    /// output time; `l2_error_final` is the steady-state error).
    GnPoiseuille,
}

impl AnalyticCase {
    /// Name as in configs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            AnalyticCase::None => "none",
            AnalyticCase::PoiseuilleStartup => "poiseuille-startup",
            AnalyticCase::WatersKing => "waters-king",
            AnalyticCase::GnPoiseuille => "gn-poiseuille",
        }
    }
}

/// A validated config.
#[derive(Debug, Clone)]
pub struct Config {
    /// Where it came from (file path or the built-in name).
    pub source: String,
    /// The text it was read from.
    pub text: String,
    /// The parsed values, all within range.
    pub raw: RawConfig,
    /// Particle spacing b/r.
    pub spacing: Real,
    /// Smoothing length h (b).
    pub h: Real,
    /// The stability limits of SPEC §2.1.
    pub limits: StepLimits,
    /// The time step in use.
    pub dt: Real,
    /// The scheduled swaps, validated, in time order.
    pub swaps: Vec<ScheduledSwap>,
}

/// Explicit time-step limits (SPEC §2.1), in τe.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepLimits {
    /// Acoustic: 0.25 h / c, c = sqrt(C3/C1).
    pub acoustic: Real,
    /// Viscous: 0.125 h² C1 / η_eff (η_eff = 1 Newtonian, C2 for a melt).
    pub viscous: Real,
    /// Body force: 0.25 sqrt(h / |F/C1|).
    pub force: Real,
    /// Elastic waves: 0.25 h / c_e, c_e = sqrt(G/C1) with the polymer modulus G in
    /// η0/τe units ((1 − C2)/τd); infinite for models without elasticity.
    pub elastic: Real,
}

impl StepLimits {
    /// The smallest limit and its name.
    pub fn min(&self) -> (&'static str, Real) {
        [
            ("acoustic (0.25 h/c)", self.acoustic),
            ("viscous (0.125 h² C1/η_eff)", self.viscous),
            ("body force (0.25 sqrt(h/|a|))", self.force),
            ("elastic wave (0.25 h/c_e)", self.elastic),
        ]
        .into_iter()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("four limits")
    }
}

impl Config {
    /// Read and validate a config file.
    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: file.clone(),
            source,
        })?;
        Config::from_str(&text, &file)
    }

    /// The built-in default scene.
    pub fn default_scene() -> Config {
        Config::from_str(DEFAULT_SCENE, DEFAULT_SCENE_NAME).expect("the built-in scene is valid")
    }

    /// A config file (or the built-in scene for `None`) with `--set KEY=VALUE` overrides
    /// applied before validation; errors name the file and the overrides.
    pub fn load_with(path: Option<&Path>, sets: &[String]) -> Result<Config, ConfigError> {
        let (text, file) = match path {
            Some(p) => {
                let file = p.display().to_string();
                let text = std::fs::read_to_string(p).map_err(|source| ConfigError::Io {
                    file: file.clone(),
                    source,
                })?;
                (text, file)
            }
            None => (DEFAULT_SCENE.to_string(), DEFAULT_SCENE_NAME.to_string()),
        };
        if sets.is_empty() {
            return Config::from_str(&text, &file);
        }
        let text = overrides::apply(&text, &file, sets)?;
        Config::from_str(
            &text,
            &format!("{file} with --set {}", sets.join(" --set ")),
        )
    }

    /// Parse and validate config text; `file` names it in errors.
    pub fn from_str(text: &str, file: &str) -> Result<Config, ConfigError> {
        let raw: RawConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_string(),
            message: parse_message(text, &e),
        })?;
        Config::validate(raw, text, file)
    }

    fn validate(raw: RawConfig, text: &str, file: &str) -> Result<Config, ConfigError> {
        let c = Check { file };
        let spacing = check_geometry(&c, &raw)?;
        check_particles(&c, &raw, spacing)?;
        let h = check_physics(&c, &raw, spacing)?;
        check_scene(&c, &raw, spacing, h)?;
        let (limits, dt) = check_model_and_time(&c, &raw, h)?;
        check_run(&c, &raw, dt)?;
        let swaps = check_swaps(&c, &raw)?;
        check_analytic(&c, &raw)?;
        if let Some(u) = &raw.units {
            u.resolve()
                .map_err(|(key, value, allowed)| c.range(&key, value, &allowed))?;
        }
        Ok(Config {
            source: file.to_string(),
            text: text.to_string(),
            raw,
            spacing,
            h,
            limits,
            dt,
            swaps,
        })
    }

    /// The same scene at another resolution (spacing b/r); an automatic Δt follows the
    /// new limits, an explicit one is kept.
    pub fn with_resolution(&self, r: u32) -> Result<Config, ConfigError> {
        let mut raw = self.raw.clone();
        raw.geometry.resolution = r;
        let mut c = Config::validate(raw, &self.text, &self.source)?;
        c.raw.name = format!("{}-r{r}", self.raw.name);
        Ok(c)
    }

    /// What the scene will hold in memory (estimated from the config).
    pub fn footprint(&self) -> Footprint {
        Footprint::estimate(&self.raw, self.spacing)
    }

    /// Refuse a scene whose estimated memory exceeds this machine's (MemTotal of
    /// /proc/meminfo), with the numbers; where /proc/meminfo cannot be read, nothing is
    /// refused.
    pub fn check_memory(&self) -> anyhow::Result<()> {
        let fp = self.footprint();
        let total = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<Real>().ok())
                .map(|kb| kb * 1024.0)
        });
        if let Some(total) = total
            && fp.bytes > total
        {
            anyhow::bail!(
                "{}: the scene needs about {:.1} GiB ({:.3e} fluid and about {:.3e} wall particles{}) and this machine has {:.1} GiB; lower geometry.resolution, the geometry's size{}",
                self.source,
                fp.bytes / GIB,
                fp.fluid,
                fp.wall,
                if fp.chains > 0.0 {
                    format!(", {} chains each", fp.chains)
                } else {
                    String::new()
                },
                total / GIB,
                if fp.chains > 0.0 {
                    " or model.chains"
                } else {
                    ""
                }
            );
        }
        Ok(())
    }

    /// Number of time steps to reach `time.end`.
    pub fn steps(&self) -> u64 {
        (self.raw.time.end / self.dt - 1e-9).ceil() as u64
    }

    /// Path-safe scene name.
    pub fn name(&self) -> &str {
        &self.raw.name
    }

    /// A short FNV-1a hash of the config text, for provenance.
    pub fn hash(&self) -> String {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in self.text.as_bytes() {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }

    /// The resolved parameters as TOML (what `mss check` prints and a run directory keeps).
    pub fn resolved_toml(&self) -> String {
        let mut raw = self.raw.clone();
        raw.time.dt = Some(self.dt);
        toml::to_string_pretty(&raw).expect("config serialises")
    }

    /// Default output directory for this scene.
    pub fn default_out_dir(&self) -> PathBuf {
        PathBuf::from("runs").join(&self.raw.name)
    }

    /// y of the line samples.
    pub fn lines(&self) -> Vec<Real> {
        let g = &self.raw.geometry;
        self.raw
            .analysis
            .lines
            .clone()
            .unwrap_or_else(|| match g.kind {
                GeometryKind::Channel => vec![0.0],
                GeometryKind::Contraction => vec![0.0, -0.5, -(0.5 * g.narrow_width - 0.5)],
            })
    }

    /// Probe points.
    pub fn probes(&self) -> Vec<[Real; 2]> {
        let g = &self.raw.geometry;
        self.raw
            .analysis
            .probes
            .clone()
            .unwrap_or_else(|| match g.kind {
                GeometryKind::Channel => Vec::new(),
                // The paper's points (Sato et al. 2019, Fig. 12), scaled with the geometry.
                GeometryKind::Contraction => {
                    let (l, n) = (0.5 * g.narrow_length, 0.5 * g.narrow_width);
                    vec![
                        [-30.0 / 14.0 * l, 0.0],
                        [-15.0 / 14.0 * l, 0.0],
                        [0.0, 0.0],
                        [15.0 / 14.0 * l, 0.0],
                        [-l, -n],
                        [0.0, -n],
                        [l, -n],
                        [20.0 / 14.0 * l, -n],
                    ]
                }
            })
    }

    /// The averaging window, if any.
    pub fn window(&self) -> Option<(Real, Real)> {
        let a = &self.raw.analysis;
        a.average_from
            .map(|f| (f, a.average_to.unwrap_or(self.raw.time.end)))
    }

    /// The viscosity the explicit viscous limit sees (η0 units).
    pub fn eta_eff(&self) -> Real {
        eta_eff(&self.raw)
    }
}

fn eta_eff(raw: &RawConfig) -> Real {
    match &raw.model {
        ModelParams::Newtonian(_) => 1.0,
        // Instantaneous too: C2 plus the law's largest share of (1 − C2).
        ModelParams::GeneralizedNewtonian(p) => {
            raw.physics.c2 + (1.0 - raw.physics.c2) * p.max_relative()
        }
        _ => raw.physics.c2.max(1e-12),
    }
}

fn step_limits(raw: &RawConfig, h: Real) -> StepLimits {
    let p = &raw.physics;
    let c = (p.c3 / p.c1).sqrt();
    let accel = (p.force[0].hypot(p.force[1])) / p.c1;
    let tau = raw.model.relaxation_times().tau_d;
    let elastic = if tau > 0.0 && !raw.model.kind().is_stateless() {
        let g = (1.0 - p.c2) / tau;
        let ce = (g / p.c1).sqrt();
        if ce > 0.0 {
            0.25 * h / ce
        } else {
            Real::INFINITY
        }
    } else {
        Real::INFINITY
    };
    StepLimits {
        acoustic: 0.25 * h / c,
        viscous: 0.125 * h * h * p.c1 / eta_eff(raw),
        force: if accel > 0.0 {
            0.25 * (h / accel).sqrt()
        } else {
            Real::INFINITY
        },
        elastic,
    }
}

/// The parser's message, with the caret on the offending key. Errors inside a table the
/// parser reads as a whole (`[model]`, `[[swap]]`: one model enum, tagged by `name`)
/// come with the table header's span; the key is then looked up in that table's lines:
/// the field an "unknown field `k`" names, or the key whose value an "invalid type:
/// string \"v\"" / "invalid value" quotes.
fn parse_message(text: &str, e: &toml::de::Error) -> String {
    let whole = e.to_string().trim_end().to_string();
    let Some(span) = e.span() else { return whole };
    let lines: Vec<&str> = text.lines().collect();
    let at = text[..span.start.min(text.len())].matches('\n').count();
    if !lines
        .get(at)
        .is_some_and(|l| l.trim_start().starts_with('['))
    {
        return whole;
    }
    let msg = e.message();
    let quoted = |open: &str, close: char| {
        msg.find(open)
            .map(|i| &msg[i + open.len()..])
            .and_then(|r| r.find(close).map(|j| r[..j].to_string()))
    };
    let unknown = quoted("unknown field `", '`');
    let value = quoted("string \"", '"').map(|v| format!("\"{v}\""));
    let value = value.or_else(|| quoted("invalid type: integer `", '`'));
    let value = value.or_else(|| quoted("invalid type: floating point `", '`'));
    let end = (at + 1..lines.len())
        .find(|&i| lines[i].trim_start().starts_with('['))
        .unwrap_or(lines.len());
    let found = (at + 1..end).find_map(|i| {
        let (key, val) = lines[i].split_once('=')?;
        let (key, val) = (key.trim(), val.split('#').next().unwrap_or("").trim());
        let hit = unknown.as_deref() == Some(key) || value.as_deref() == Some(val);
        hit.then(|| {
            (
                i,
                key.to_string(),
                lines[i].find(val).unwrap_or(0),
                val.len(),
            )
        })
    });
    let Some((i, key, col, len)) = found else {
        return whole;
    };
    let (caret_col, caret_len) = if unknown.is_some() {
        (lines[i].find(&key).unwrap_or(0), key.len())
    } else {
        (col, len.max(1))
    };
    let table = lines[at].trim();
    let w = (i + 1).to_string().len();
    format!(
        "TOML parse error at line {}, column {}, key `{key}` of {table}\n{:w$} |\n{} | {}\n{:w$} | {}{}\n{msg}",
        i + 1,
        caret_col + 1,
        "",
        i + 1,
        lines[i],
        "",
        " ".repeat(caret_col),
        "^".repeat(caret_len)
    )
}

/// The `[units]` table: a named melt (`preset`) and/or values in SI units, which
/// override the preset's.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct UnitsConfig {
    /// A named melt of [`MELTS`].
    pub preset: Option<String>,
    /// The length unit b, m.
    pub b: Option<Real>,
    /// The entanglement time τe, s.
    pub tau_e: Option<Real>,
    /// The micro stress unit σe, Pa.
    pub sigma_e: Option<Real>,
    /// The melt density ρ0, kg/m³.
    pub rho0: Option<Real>,
}

/// A melt's physical units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PhysicalUnits {
    /// b, m.
    pub b: Real,
    /// τe, s.
    pub tau_e: Real,
    /// σe, Pa.
    pub sigma_e: Real,
    /// ρ0, kg/m³.
    pub rho0: Real,
}

/// The named melts: (name, b, τe, σe, ρ0, where the numbers come from).
pub const MELTS: [(&str, PhysicalUnits, &str); 1] = [(
    "polystyrene-paper",
    PhysicalUnits {
        b: 1e-2 / 56.0,
        tau_e: 1.6e-5,
        sigma_e: 5.5e5,
        rho0: 1.0e3,
    },
    "the paper's polystyrene example (Z0 = 7, about 200 °C): ρ0 ≈ 1.0e3 kg/m³, τe ≈ 1.6e-5 s, σe ≈ 5.5e5 Pa, the 56 b wide channel 10 mm wide",
)];

impl UnitsConfig {
    /// The units, or the key that is wrong and why.
    pub fn resolve(&self) -> Result<PhysicalUnits, (String, String, String)> {
        let base = match &self.preset {
            None => None,
            Some(name) => Some(
                MELTS
                    .iter()
                    .find(|(n, _, _)| n == name)
                    .map(|(_, u, _)| *u)
                    .ok_or_else(|| {
                        let names: Vec<&str> = MELTS.iter().map(|m| m.0).collect();
                        (
                            "units.preset".to_string(),
                            format!("\"{name}\""),
                            format!("must be one of {}", names.join(", ")),
                        )
                    })?,
            ),
        };
        let pick = |key: &str, v: Option<Real>, p: Option<Real>| {
            let x = v.or(p).ok_or_else(|| {
                (
                    format!("units.{key}"),
                    "missing".to_string(),
                    "is needed without a preset that sets it".to_string(),
                )
            })?;
            if x.is_finite() && x > 0.0 {
                Ok(x)
            } else {
                Err((
                    format!("units.{key}"),
                    format!("{x}"),
                    "must be a finite number > 0".into(),
                ))
            }
        };
        Ok(PhysicalUnits {
            b: pick("b", self.b, base.map(|u| u.b))?,
            tau_e: pick("tau-e", self.tau_e, base.map(|u| u.tau_e))?,
            sigma_e: pick("sigma-e", self.sigma_e, base.map(|u| u.sigma_e))?,
            rho0: pick("rho0", self.rho0, base.map(|u| u.rho0))?,
        })
    }
}
