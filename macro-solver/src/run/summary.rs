//! RUN_DIR/summary.json: what a run did and how well, for people and for tests.

use crate::config::StepLimits;
use micro_pool::math::Real;
use serde::Serialize;

/// Where a result came from.
#[derive(Debug, Clone, Serialize)]
pub struct Provenance {
    /// mss version.
    pub version: String,
    /// Git commit of the build, if known.
    pub git_commit: Option<String>,
    /// FNV-1a hash of the config text.
    pub config_hash: String,
    /// The config's source (file or built-in).
    pub config_source: String,
    /// Run seed.
    pub seed: u64,
}

impl Provenance {
    /// Provenance of this build for a config.
    pub fn of(cfg: &crate::config::Config) -> Self {
        Provenance {
            version: env!("CARGO_PKG_VERSION").to_string(),
            git_commit: option_env!("MSS_GIT_COMMIT")
                .filter(|s| !s.is_empty())
                .map(str::to_string),
            config_hash: cfg.hash(),
            config_source: cfg.source.clone(),
            seed: cfg.raw.seed,
        }
    }
}

/// Velocity overshoot of a start-up flow, simulated against exact.
#[derive(Debug, Clone, Serialize)]
pub struct Overshoot {
    /// Time of the first centreline maximum (τe).
    pub peak_time: Real,
    /// Its centreline velocity.
    pub peak_value: Real,
    /// Exact time.
    pub exact_peak_time: Real,
    /// Exact value.
    pub exact_peak_value: Real,
    /// |peak_time − exact| / exact.
    pub time_error: Real,
    /// |peak_value − exact| / exact.
    pub value_error: Real,
}

/// The run summary.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// Micro model name.
    pub model: String,
    /// How σ(p) was computed.
    pub coupling: String,
    /// Micro-worker processes at the end (0: in-process).
    pub workers: usize,
    /// Where this session's wall time went.
    pub timing: Timing,
    /// Steps taken.
    pub steps: u64,
    /// Final time (τe).
    pub time: Real,
    /// Δt (τe).
    pub dt: Real,
    /// Wall-clock seconds of the run.
    pub wall_seconds: Real,
    /// Fluid particles.
    pub particles: usize,
    /// Wall particles.
    pub wall_particles: usize,
    /// Fluid particle-steps per wall-clock second.
    pub particle_steps_per_second: Real,
    /// max over particles and steps of |ρ − 1|.
    pub density_fluctuation_max: Real,
    /// rms over particles and steps of |ρ − 1|.
    pub density_fluctuation_rms: Real,
    /// max over particles and steps of |ρ − ⟨ρ⟩| (⟨ρ⟩ the step's mean density): the
    /// fluctuation without the uniform rise of the summation density that the
    /// arrangement's disorder causes.
    pub density_fluctuation_from_mean_max: Real,
    /// rms over particles and steps of |ρ − ⟨ρ⟩|.
    pub density_fluctuation_from_mean_rms: Real,
    /// max over steps of |⟨ρ⟩ − 1|.
    pub mean_density_drift_max: Real,
    /// MSPH systems that fell back to plain SPH, summed over steps.
    pub msph_fallbacks: u64,
    /// Smallest particle distance seen over the run (spacings).
    pub min_particle_distance: Real,
    /// The time-step limits of SPEC §2.1.
    pub step_limits: StepLimits,
    /// η0(p) of the micro model (σe τe).
    pub eta0_p: Real,
    /// τd of the micro model (τe), used for Wi.
    pub tau_d: Real,
    /// Analytic case compared with ("none" if none).
    pub analytic_case: String,
    /// ‖v_x − v_exact‖₂/‖v_exact‖₂ over fluid particles, pooled over output times t > 0.
    pub l2_error: Option<Real>,
    /// The same at the last output time only.
    pub l2_error_final: Option<Real>,
    /// Exact steady centreline velocity.
    pub steady_max_exact: Option<Real>,
    /// Flow rate per unit depth Q = Σ V_i v_x,i / Lx at the end (b²/τe).
    pub flow_rate: Real,
    /// Flow rate averaged over the window: (mean, standard error).
    pub flow_rate_avg: Option<(Real, Real)>,
    /// The averaging window (τe).
    pub average_window: Option<(Real, Real)>,
    /// Samples taken in the window.
    pub average_samples: usize,
    /// Probe table (time averages with standard errors).
    pub probes: Vec<crate::analysis::ProbeResult>,
    /// Extremes of the time-averaged maps (where Wi, PSD, λmax peak and Z̄ dips).
    pub extremes: Vec<crate::analysis::Extreme>,
    /// d(total x-momentum)/dt over the last 10 % of the run relative to the body force
    /// M F/C1: 0 when the walls carry the body force (steady flow), 1 for free fall.
    pub momentum_imbalance: Option<Real>,
    /// The force on each body of the scene (walls included): at the end and averaged over
    /// the analysis window.
    pub bodies: Vec<super::bodies::BodySummary>,
    /// The mean-velocity drive's F_x over the analysis window (mean, standard error) and
    /// at the end; absent for a constant body force.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub drive_force: Option<DriveForce>,
    /// Mean density of the fluid particles at the end (mass conservation: 1).
    pub mean_density: Real,
    /// Chains per fluid particle (chain-ensemble models; 0 otherwise).
    pub chains_per_particle: usize,
    /// Chain-steps per wall-clock second over the flow (chains × particles × steps / s,
    /// counted as if every particle carried chains, also under a per-particle policy).
    pub chain_steps_per_second: Real,
    /// Under a per-particle policy: the share of particles the coarse stand-in carried,
    /// (mean over the output times, at the end); `None` without one.
    pub coarse_share: Option<(Real, Real)>,
    /// Largest mean v_x along the centreline y = 0 at the end (bins one spacing wide).
    pub centreline_max: Real,
    /// Mirror asymmetry of the centreline v_x about x = 0 at the end:
    /// max abs(v(x) − v(−x)) / max abs(v).
    pub centreline_asymmetry: Real,
    /// The same of the window-mean v_x along y = 0 (`analysis.lines` holding 0; `None`
    /// without it or without samples): the steady flow's asymmetry, without the last
    /// frame's fluctuation.
    pub centreline_asymmetry_avg: Option<Real>,
    /// Velocity overshoot (start-up flows with one).
    pub overshoot: Option<Overshoot>,
    /// The model epochs (one without swaps): epoch, first step, its time, model.
    pub epochs: Vec<crate::run::EpochRecord>,
    /// Worker crashes the run recovered from (in its last session).
    pub recoveries: u32,
    /// Provenance.
    pub provenance: Provenance,
}

/// Where a session's wall time went (the session that finished the run: a resumed run
/// counts from its resume).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Timing {
    /// Wall seconds before the first step of the session: the scene, the micro model
    /// (equilibration) and its workers, or the checkpoint a resume reads.
    pub startup_seconds: Real,
    /// Wall seconds of the session, from its start to the summary (the figures drawn
    /// after it are not counted).
    pub session_seconds: Real,
    /// Each stage of the steps (`micro` is the wait for the micro model, the others are
    /// the SPH stages).
    pub sph: crate::solver::StageTimes,
    /// The SPH stages together.
    pub sph_seconds: Real,
    /// Waiting for the micro model (in-process: computing it).
    pub micro_seconds: Real,
    /// Outputs: frames, CSV files, samples of the time averages.
    pub output_seconds: Real,
    /// Writing checkpoints.
    pub checkpoint_seconds: Real,
    /// The rest of the session: swaps, resizes, rollbacks, status files, progress.
    pub other_seconds: Real,
}

impl Timing {
    /// run.log's table of the timing, one line per entry, with shares of the session.
    pub fn table(&self) -> Vec<String> {
        let t = self.session_seconds.max(1e-12);
        let row = |name: &str, s: Real| format!("  {name:<28} {s:10.2} s {:6.1} %", 100.0 * s / t);
        let p = &self.sph;
        vec![
            format!(
                "timing of this session: {:.2} s of steps after {:.2} s of start-up",
                self.session_seconds, self.startup_seconds
            ),
            row("SPH, all stages", self.sph_seconds),
            row("  neighbours and density", p.density),
            row("  wall velocities", p.walls),
            row("  velocity gradient", p.gradient),
            row("  stress divergence", p.stress),
            row("  motion and shifting", p.motion),
            row("  field checks", p.checks),
            row("micro model (wait)", self.micro_seconds),
            row("outputs", self.output_seconds),
            row("checkpoints", self.checkpoint_seconds),
            row("other (swaps, status, ...)", self.other_seconds),
        ]
    }
}

/// The body force of a run driven at a mean velocity.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveForce {
    /// The target mean velocity U* (b/τe).
    pub mean_velocity: Real,
    /// F_x over the analysis window: mean and standard error (None without a window).
    pub window: Option<(Real, Real)>,
    /// F_x at the end.
    pub last: Real,
}
