//! The slip-link model's parameters (the `[model]` table), its parameter sets and the
//! cache of measured bulk numbers per set.

use super::*;

/// Slip-link parameters (the `[model]` table with `name = "slip-link"`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct SlipLinkParams {
    /// Equilibrium number of strands per chain Z0 (L0 = Z0 a, τR = Z0² τe, τd0 = 3 Z0³ τe).
    pub z0: Real,
    /// Which reading of the paper's sliding diffusion Dc: [`Preset::Literal`] (default)
    /// or [`Preset::Paper`].
    #[serde(default)]
    pub preset: Preset,
    /// Chains per fluid particle Np, ≥ 2.
    pub chains: usize,
    /// Length of a newly created end strand, in a (default 4/3: SPEC §3.1).
    #[serde(default = "default_a_create")]
    pub a_create: Real,
    /// Give each end half of the CR merge defect (default false: ends left alone).
    #[serde(default)]
    pub cr_defect_to_ends: bool,
    /// A hooking counts in the reported rate once its link has lived this long (τe).
    #[serde(default = "default_survival")]
    pub hook_survival: Real,
    /// Isotropic equilibrium stress per chain to subtract (σe); default: cache or estimate.
    #[serde(default)]
    pub sigma_eq: Option<Real>,
    /// η0(p) per chain (σe τe); default: the measured cache value.
    #[serde(default)]
    pub eta0: Option<Real>,
    /// Which η0(p) scales the macro stress when `eta0` is not given:
    /// [`StressScale::Measured`] (default) or [`StressScale::Paper`].
    #[serde(default, skip_serializing_if = "StressScale::is_measured")]
    pub stress_scale: StressScale,
    /// Longest relaxation time τd (τe); default: the measured cache value.
    #[serde(default)]
    pub tau_d: Option<Real>,
    /// Equilibrate when the model is built (`[model.equilibration]`, see
    /// [`equilibration`]); without it the model starts from the initial state.
    #[serde(default)]
    pub equilibration: Option<equilibration::Equilibration>,
    /// Variance reduction by common random numbers (as Brownian configuration fields do):
    /// every particle starts from the same equilibrated ensemble and draws, at step n,
    /// the same stream (that of particle 0). Particles with the same flow history then
    /// carry the same chains, so the noise of σ(p) is correlated in space and its
    /// gradient, which drives the flow, is far less noisy; the ensemble mean keeps the
    /// statistical error of one particle's Np chains. Default false.
    #[serde(default)]
    pub common_streams: bool,
    /// Under flow, redo the strand pass (lsum and the stress moment from every strand)
    /// only once the strain since the last pass exceeds this; in between the cached
    /// values stand (default 1e-3; 0: a pass every step). See [`doi_takimoto`], step 2.
    #[serde(default = "default_strand_strain")]
    pub strand_strain: Real,
    /// The per-particle model policy (`[model.policy]`, see [`policy`]): a Rolie-Poly
    /// stand-in below a Weissenberg threshold, chains from the first step above it.
    #[serde(default)]
    pub policy: Option<policy::Policy>,
}

/// The reading of the paper's equations a parameter set follows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The rules as SPEC §3 writes them: Dc = L0²/(π² τd0) with τd0 = 3 Z0³ τe, the
    /// Doi–Edwards curvilinear diffusion kT/(Nζ) with τe = ζ Ne² b²/(3π² kT).
    #[default]
    Literal,
    /// Dc × 3/π², i.e. Dc = L0²/(π² τd0) with τd0 = π² Z0³ τe in place of 3 Z0³ τe
    /// (3/π² is the factor between the two common conventions for the entanglement
    /// time, with and without the 3 of τe = ζ Ne² b²/(3π² kT), met in the reptation time
    /// τd0 = 3 Z0 τR = 3 Z0³ τe). Everything else (τR, the contour-length noise, a-create)
    /// as in `literal`. See docs/validation.md for what each set gives against the paper.
    Paper,
}

impl Preset {
    /// Name as in configs.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Literal => "literal",
            Preset::Paper => "paper",
        }
    }

    /// The factor on the literal Dc.
    pub fn dc_factor(self) -> Real {
        match self {
            Preset::Literal => 1.0,
            Preset::Paper => 3.0 / (std::f64::consts::PI * std::f64::consts::PI),
        }
    }
}

/// The η0(p) the macro stress C2-share is divided by (SPEC §2, eq 12).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StressScale {
    /// This melt's own zero-shear viscosity, measured by step strain (the cache entry of
    /// its parameter set).
    #[default]
    Measured,
    /// The value the paper states for its melt, η0(p) = 22.1 σe τe per entanglement,
    /// read with the per-entanglement average = per chain ÷ Z0 (SPEC §3, step 5): 22.1 Z0
    /// per chain (154.7 at Z0 = 7), whatever the melt's own η0(p).
    Paper,
}

/// The paper's η0(p) per entanglement (σe τe), Table 1.
pub const PAPER_ETA0_PER_ENTANGLEMENT: Real = 22.1;

impl StressScale {
    /// Name as in configs.
    pub fn name(self) -> &'static str {
        match self {
            StressScale::Measured => "measured",
            StressScale::Paper => "paper",
        }
    }

    fn is_measured(&self) -> bool {
        *self == StressScale::Measured
    }
}

fn default_a_create() -> Real {
    4.0 / 3.0
}

fn default_survival() -> Real {
    1.0
}

fn default_strand_strain() -> Real {
    1e-3
}

/// One measured parameter set in the cache file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub struct CacheEntry {
    /// Z0.
    pub z0: Real,
    /// a-create.
    pub a_create: Real,
    /// Preset (absent: literal).
    #[serde(default)]
    pub preset: Preset,
    /// CR defect to ends.
    #[serde(default)]
    pub cr_defect_to_ends: bool,
    /// σ_eq per chain (σe) and its standard error.
    pub sigma_eq: Option<[Real; 2]>,
    /// η0(p) per chain (σe τe) and its standard error.
    pub eta0: Option<[Real; 2]>,
    /// τd (τe) and its standard error.
    pub tau_d: Option<[Real; 2]>,
    /// The command that measured it.
    #[serde(default)]
    pub command: String,
    /// The statistics behind it.
    #[serde(default)]
    pub statistics: String,
}

/// The committed cache of measured model constants (`micro-pool/data/slip_link_cache.json`).
pub fn cache() -> Vec<CacheEntry> {
    serde_json::from_str(include_str!("../../../data/slip_link_cache.json"))
        .expect("slip_link_cache.json parses")
}

impl SlipLinkParams {
    /// Parameters with every default.
    pub fn new(z0: Real, chains: usize) -> Self {
        SlipLinkParams {
            z0,
            chains,
            preset: Preset::Literal,
            a_create: default_a_create(),
            cr_defect_to_ends: false,
            hook_survival: default_survival(),
            sigma_eq: None,
            eta0: None,
            stress_scale: StressScale::Measured,
            tau_d: None,
            equilibration: None,
            common_streams: false,
            strand_strain: default_strand_strain(),
            policy: None,
        }
    }

    /// Range checks.
    pub fn validate(&self) -> Result<(), MicroError> {
        if !(self.z0.is_finite() && self.z0 >= 1.0 && self.z0 <= 200.0) {
            return Err(MicroError::Param {
                key: "z0",
                value: format!("{}", self.z0),
                allowed: "must lie in [1, 200]",
            });
        }
        if self.chains < 2 {
            return Err(MicroError::Param {
                key: "chains",
                value: format!("{}", self.chains),
                allowed: "must be ≥ 2 (slip-links pair different chains)",
            });
        }
        // Pair tags are u16: the live pairs of a particle (≈ chains × ⟨Z⟩/2, ⟨Z⟩ ≲ Z0 + 4
        // with room for fluctuations and flow) must stay below 65535.
        if self.chains as Real * (self.z0 + 8.0) / 2.0 > 65_000.0 {
            return Err(MicroError::Param {
                key: "chains",
                value: format!("{}", self.chains),
                allowed: "must be at most 130000/(z0 + 8), 8666 at z0 = 7: a particle holds at most 65000 entanglements",
            });
        }
        if !(self.a_create.is_finite() && self.a_create > 0.0 && self.a_create <= self.z0) {
            return Err(MicroError::Param {
                key: "a-create",
                value: format!("{}", self.a_create),
                allowed: "must lie in (0, z0]",
            });
        }
        crate::models::positive("hook-survival", self.hook_survival)?;
        if !(self.strand_strain.is_finite() && (0.0..=0.05).contains(&self.strand_strain)) {
            return Err(MicroError::Param {
                key: "strand-strain",
                value: format!("{}", self.strand_strain),
                allowed: "must lie in [0, 0.05]",
            });
        }
        if let Some(e) = &self.equilibration {
            e.validate()?;
        }
        if let Some(p) = &self.policy {
            p.validate(self.default_fit_applies())?;
            if self.common_streams {
                return Err(MicroError::Param {
                    key: "policy",
                    value: "with common-streams = true".into(),
                    allowed: "the per-particle policy and common random numbers exclude each other (particles upgraded at different steps no longer share chains)",
                });
            }
        }
        if self.eta0.is_some() && self.stress_scale != StressScale::Measured {
            return Err(MicroError::Param {
                key: "stress-scale",
                value: format!("\"{}\" with eta0 given", self.stress_scale.name()),
                allowed: "give either eta0 (an explicit η0(p)) or stress-scale, not both",
            });
        }
        for (key, v) in [("eta0", self.eta0), ("tau-d", self.tau_d)] {
            if let Some(v) = v {
                crate::models::positive(key, v)?;
            }
        }
        if let Some(v) = self.sigma_eq
            && !v.is_finite()
        {
            return Err(MicroError::Param {
                key: "sigma-eq",
                value: format!("{v}"),
                allowed: "must be finite",
            });
        }
        Ok(())
    }

    /// The cache entry for these parameters, if measured.
    pub fn cached(&self) -> Option<CacheEntry> {
        cache().into_iter().find(|e| {
            (e.z0 - self.z0).abs() < 1e-9
                && (e.a_create - self.a_create).abs() < 1e-6
                && e.cr_defect_to_ends == self.cr_defect_to_ends
                && e.preset == self.preset
        })
    }

    /// Whether a committed Rolie-Poly fit (`models::rolie_poly::slip_link_fit_of`, fitted
    /// to Z0 = 7, a-create = 4/3, ends left alone, one per preset) describes this melt.
    pub fn default_fit_applies(&self) -> bool {
        self.z0 == 7.0 && (self.a_create - 4.0 / 3.0).abs() < 1e-12 && !self.cr_defect_to_ends
    }

    /// σ_eq per chain (σe): given, cached, or (Z0 − a-create)/3.
    pub fn sigma_eq(&self) -> Real {
        self.sigma_eq
            .or_else(|| self.cached().and_then(|e| e.sigma_eq.map(|v| v[0])))
            .unwrap_or((self.z0 - self.a_create) / 3.0)
    }

    /// η0(p) per chain (σe τe) that scales the macro stress: given, the paper's
    /// (`stress-scale = "paper"`), or cached; NaN when none (measure it with `mss rheo lve`).
    pub fn eta0(&self) -> Real {
        if let Some(v) = self.eta0 {
            return v;
        }
        match self.stress_scale {
            StressScale::Paper => PAPER_ETA0_PER_ENTANGLEMENT * self.z0,
            StressScale::Measured => self.measured_eta0(),
        }
    }

    /// This melt's own η0(p) per chain (σe τe) from the cache; NaN when not measured.
    pub fn measured_eta0(&self) -> Real {
        self.cached()
            .and_then(|e| e.eta0.map(|v| v[0]))
            .unwrap_or(Real::NAN)
    }

    /// Relaxation times: τd given or cached (NaN when neither), τR = Z0² τe.
    pub fn relaxation_times(&self) -> RelaxationTimes {
        let tau_d = self
            .tau_d
            .or_else(|| self.cached().and_then(|e| e.tau_d.map(|v| v[0])))
            .unwrap_or(Real::NAN);
        RelaxationTimes {
            tau_d,
            tau_r: self.z0 * self.z0,
        }
    }

    /// The step constants.
    pub fn consts(&self) -> Consts {
        let l0 = self.z0;
        let tau_d0 = 3.0 * self.z0.powi(3);
        Consts {
            l0,
            inv_tau_r: 1.0 / (self.z0 * self.z0),
            z0: self.z0,
            dc: l0 * l0 / (std::f64::consts::PI.powi(2) * tau_d0) * self.preset.dc_factor(),
            a_create: self.a_create,
            defect_to_ends: self.cr_defect_to_ends,
            survival: self.hook_survival,
            sigma_eq: self.sigma_eq(),
            strand_strain: self.strand_strain,
        }
    }
}
