//! The checks of a config, section by section: each value against its allowed range,
//! named by file and key.

use super::*;

/// The file a config came from, for errors that name it with the key and its range.
pub(super) struct Check<'a> {
    pub(super) file: &'a str,
}

impl Check<'_> {
    /// `key = value` is out of its range (`allowed`).
    pub(super) fn range(&self, key: &str, value: String, allowed: &str) -> ConfigError {
        ConfigError::Range {
            file: self.file.to_string(),
            key: key.to_string(),
            value,
            allowed: allowed.to_string(),
        }
    }

    /// `key` must be a finite number > 0.
    pub(super) fn pos(&self, key: &str, v: Real) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.range(key, num(v), "must be a finite number > 0"))
        }
    }
}

/// A number as a person reads it in an error: plain, or in exponent form when very large
/// or very small (never 300 digits).
pub(super) fn num(v: Real) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// The version and the geometry; the particle spacing.
pub(super) fn check_geometry(c: &Check, raw: &RawConfig) -> Result<Real, ConfigError> {
    if raw.version != CONFIG_VERSION {
        return Err(c.range(
            "version",
            raw.version.to_string(),
            "this build reads version 1",
        ));
    }
    let g = &raw.geometry;
    c.pos("geometry.length", g.length)?;
    c.pos("geometry.width", g.width)?;
    if !(1..=64).contains(&g.resolution) {
        return Err(c.range(
            "geometry.resolution",
            g.resolution.to_string(),
            "must be an integer in [1, 64]",
        ));
    }
    let spacing = 1.0 / g.resolution as Real;
    for (key, v) in [("geometry.length", g.length), ("geometry.width", g.width)] {
        let cells = v / spacing;
        if (cells - cells.round()).abs() > 1e-9 {
            return Err(c.range(
                key,
                format!("{v}"),
                "must be a whole number of particle spacings (b/resolution)",
            ));
        }
    }
    if g.kind == GeometryKind::Contraction {
        c.pos("geometry.narrow-length", g.narrow_length)?;
        c.pos("geometry.narrow-width", g.narrow_width)?;
        if g.narrow_length >= g.length {
            return Err(c.range(
                "geometry.narrow-length",
                format!("{}", g.narrow_length),
                "must be shorter than geometry.length",
            ));
        }
        if g.narrow_width >= g.width {
            return Err(c.range(
                "geometry.narrow-width",
                format!("{}", g.narrow_width),
                "must be narrower than geometry.width",
            ));
        }
        for (key, v) in [
            ("geometry.narrow-length", 0.5 * (g.length - g.narrow_length)),
            ("geometry.narrow-width", 0.5 * (g.width - g.narrow_width)),
        ] {
            let cells = v / spacing;
            if (cells - cells.round()).abs() > 1e-9 {
                return Err(c.range(
                    key,
                    format!(
                        "{}",
                        if key.ends_with("length") {
                            g.narrow_length
                        } else {
                            g.narrow_width
                        }
                    ),
                    "must leave a whole number of particle spacings to each side",
                ));
            }
        }
    }
    Ok(spacing)
}

/// Physics and SPH parameters, and the box against the kernel support; h.
pub(super) fn check_physics(
    c: &Check,
    raw: &RawConfig,
    spacing: Real,
) -> Result<Real, ConfigError> {
    let g = &raw.geometry;
    let p = &raw.physics;
    c.pos("physics.c1", p.c1)?;
    c.pos("physics.c3", p.c3)?;
    if !(0.0..=1.0).contains(&p.c2) {
        return Err(c.range("physics.c2", format!("{}", p.c2), "must lie in [0, 1]"));
    }
    if !p.force.iter().all(|f| f.is_finite()) {
        return Err(c.range("physics.force", format!("{:?}", p.force), "must be finite"));
    }
    if let Some(u) = p.mean_velocity {
        c.pos("physics.mean-velocity", u)?;
        if p.force[0] <= 0.0 {
            return Err(c.range(
                "physics.force",
                format!("{:?}", p.force),
                "F_x must be > 0 with physics.mean-velocity: it is the drive's starting value",
            ));
        }
    } else if p.drive_time.is_some() {
        return Err(c.range(
            "physics.drive-time",
            format!("{}", p.drive_time.unwrap_or_default()),
            "is the relaxation time of the physics.mean-velocity drive: set that as well",
        ));
    }
    if let Some(t) = p.drive_time {
        c.pos("physics.drive-time", t)?;
    }
    let s = &raw.sph;
    if !(1.0..=2.5).contains(&s.h_factor) {
        return Err(c.range(
            "sph.h-factor",
            format!("{}", s.h_factor),
            "must lie in [1.0, 2.5] (h in particle spacings)",
        ));
    }
    if !(0.0..=1.0).contains(&s.xsph) {
        return Err(c.range("sph.xsph", format!("{}", s.xsph), "must lie in [0, 1]"));
    }
    let (max_shift, allowed) = match s.shifting_law {
        ShiftingLaw::Xu => (1.0, "must lie in [0, 1] for shifting-law = \"xu\""),
        ShiftingLaw::Fickian => (10.0, "must lie in [0, 10] for shifting-law = \"fickian\""),
        ShiftingLaw::FickianMax => (
            10.0,
            "must lie in [0, 10] for shifting-law = \"fickian-max\"",
        ),
    };
    if !(0.0..=max_shift).contains(&s.shifting) {
        return Err(c.range("sph.shifting", format!("{}", s.shifting), allowed));
    }
    if !(s.max_density_deviation > 0.0 && s.max_density_deviation <= 0.5) {
        return Err(c.range(
            "sph.max-density-deviation",
            format!("{}", s.max_density_deviation),
            "must lie in (0, 0.5]",
        ));
    }
    if !(0.0..1.0).contains(&s.min_distance) {
        return Err(c.range(
            "sph.min-distance",
            format!("{}", s.min_distance),
            "must lie in [0, 1) (spacings)",
        ));
    }
    let h = s.h_factor * spacing;
    if g.length < 3.0 * 2.0 * h - 1e-12 {
        return Err(c.range(
            "geometry.length",
            format!("{}", g.length),
            &format!(
                "must be at least 3 kernel supports (3 × 2h = {:.3} b) for the periodic neighbour search",
                6.0 * h
            ),
        ));
    }
    Ok(h)
}

/// The model's parameters and the time step against its limits.
pub(super) fn check_model_and_time(
    c: &Check,
    raw: &RawConfig,
    h: Real,
) -> Result<(StepLimits, Real), ConfigError> {
    raw.model.validate().map_err(|e| match e {
        micro_pool::MicroError::Param {
            key,
            value,
            allowed,
        } => c.range(&format!("model.{key}"), value, allowed),
        other => c.range("model", String::new(), &other.to_string()),
    })?;
    let t = &raw.time;
    c.pos("time.end", t.end)?;
    c.pos("time.output-interval", t.output_interval)?;
    let limits = step_limits(raw, h);
    let (limit_name, limit) = limits.min();
    let dt = match t.dt {
        Some(dt) => {
            c.pos("time.dt", dt)?;
            if dt > limit && !t.allow_unstable {
                return Err(c.range(
                    "time.dt",
                    format!("{dt}"),
                    &format!(
                        "exceeds the {limit_name} stability limit {limit:.4e} τe (SPEC §2.1); lower it, or set time.allow-unstable = true for a stability study"
                    ),
                ));
            }
            dt
        }
        None => 0.8 * limit,
    };
    if t.output_interval < dt {
        return Err(c.range(
            "time.output-interval",
            format!("{}", t.output_interval),
            "must be at least one time step",
        ));
    }
    let steps = (t.end / dt - 1e-9).ceil();
    if steps > MAX_STEPS as Real {
        return Err(c.range(
            "time.end",
            num(t.end),
            &format!(
                "needs {steps:.3e} steps of Δt = {dt:.4e} τe; a run takes at most {MAX_STEPS:.0e} (lower time.end or raise time.dt)"
            ),
        ));
    }
    Ok((limits, dt))
}

/// The most time steps a run takes (1e9 steps of the quickstart's 3304 particles would
/// take about 6 days on 2 cores).
pub const MAX_STEPS: u64 = 1_000_000_000;

/// The most fluid particles a scene has (particle indices cross the wire as u32).
pub const MAX_PARTICLES: u64 = 1 << 31;

/// The particle count of the geometry, before any particle is made.
pub(super) fn check_particles(
    c: &Check,
    raw: &RawConfig,
    spacing: Real,
) -> Result<(), ConfigError> {
    let fp = Footprint::estimate(raw, spacing);
    if fp.fluid > MAX_PARTICLES as Real {
        return Err(c.range(
            "geometry.length",
            num(raw.geometry.length),
            &format!(
                "with geometry.width = {} at resolution {} the scene has {:.3e} fluid particles; at most {MAX_PARTICLES} are allowed",
                raw.geometry.width, raw.geometry.resolution, fp.fluid
            ),
        ));
    }
    Ok(())
}

/// What a scene will hold in memory, estimated from its config before anything is made:
/// particle counts from the geometry's lattice, bytes from per-particle and per-chain
/// costs measured on the quickstart (maximum resident size of `mss run --workers 0`:
/// about 4 kB per SPH particle (fluid or wall) at resolutions 1 and 2, 0.8 kB per
/// slip-link chain, 16 MB of program).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Fluid particles.
    pub fluid: Real,
    /// Wall particles (an upper estimate: three layers along every wall).
    pub wall: Real,
    /// Chains per fluid particle (slip-link and Hookean-dumbbell ensembles; 0 otherwise).
    pub chains: Real,
    /// Estimated bytes of the macro and micro processes together.
    pub bytes: Real,
}

impl Footprint {
    /// The estimate for `raw` at particle spacing `spacing`.
    pub fn estimate(raw: &RawConfig, spacing: Real) -> Footprint {
        let g = &raw.geometry;
        let (nx, ny) = (g.length / spacing, g.width / spacing);
        let (fluid, wall_len) = match g.kind {
            GeometryKind::Channel => (nx * ny, 2.0 * nx),
            GeometryKind::Contraction => {
                let blocked = (g.narrow_length / spacing) * ((g.width - g.narrow_width) / spacing);
                (
                    nx * ny - blocked,
                    2.0 * nx + 2.0 * (g.width - g.narrow_width) / spacing,
                )
            }
        };
        // The config's bodies take their area from the fluid and add wall layers along
        // their outlines (their bounding boxes' perimeters: an upper estimate).
        let (mut fluid, mut wall_len) = (fluid, wall_len);
        for b in &g.bodies {
            let s = b.solid();
            let (lo, hi) = s.bbox();
            fluid -= s.area().abs() / (spacing * spacing);
            wall_len += 2.0 * ((hi.x - lo.x) + (hi.y - lo.y)) / spacing;
        }
        let fluid = fluid.max(0.0);
        let wall = 3.0 * wall_len;
        let chains = match &raw.model {
            ModelParams::SlipLink(p) => p.chains as Real,
            ModelParams::HookeanDumbbell(p) => p.chains as Real,
            _ => 0.0,
        };
        let bytes = 16e6 + 4e3 * (fluid + wall) + 800.0 * chains * fluid;
        Footprint {
            fluid,
            wall,
            chains,
            bytes,
        }
    }
}

/// Coupling rates, analysis, checkpoints and fault handling.
pub(super) fn check_run(c: &Check, raw: &RawConfig, dt: Real) -> Result<(), ConfigError> {
    let t = &raw.time;
    let cp = &raw.coupling;
    if !(1..=1000).contains(&cp.micro_every) {
        return Err(c.range(
            "coupling.micro-every",
            cp.micro_every.to_string(),
            "must be an integer in [1, 1000]",
        ));
    }
    if !(1..=cp.micro_every).contains(&cp.micro_substeps) {
        return Err(c.range(
            "coupling.micro-substeps",
            cp.micro_substeps.to_string(),
            "must be an integer in [1, coupling.micro-every]",
        ));
    }
    if !(cp.step_timeout > 0.0 && cp.step_timeout <= 86400.0) {
        return Err(c.range(
            "coupling.step-timeout",
            format!("{}", cp.step_timeout),
            "must lie in (0, 86400] seconds",
        ));
    }
    let a = &raw.analysis;
    if let Some(f) = a.average_from {
        if !(f >= 0.0 && f < t.end) {
            return Err(c.range(
                "analysis.average-from",
                format!("{f}"),
                "must lie in [0, time.end)",
            ));
        }
        if let Some(to) = a.average_to
            && !(to > f && to <= t.end + 1e-9)
        {
            return Err(c.range(
                "analysis.average-to",
                format!("{to}"),
                "must lie in (average-from, time.end]",
            ));
        }
    }
    if let Some(si) = a.sample_interval
        && (si.is_nan() || si < dt)
    {
        return Err(c.range(
            "analysis.sample-interval",
            format!("{si}"),
            "must be at least one time step",
        ));
    }
    c.pos("analysis.probe-size", a.probe_size)?;
    let half_w = 0.5 * raw.geometry.width;
    for y in a.lines.iter().flatten() {
        if y.is_nan() || y.abs() >= half_w {
            return Err(c.range(
                "analysis.lines",
                format!("{y}"),
                "every line must lie inside the channel, abs(y) < width/2",
            ));
        }
    }
    for p in a.probes.iter().flatten() {
        if !(p[0].abs() <= 0.5 * raw.geometry.length && p[1].abs() <= half_w) {
            return Err(c.range(
                "analysis.probes",
                format!("{p:?}"),
                "every probe must lie in the box abs(x) ≤ length/2, abs(y) ≤ width/2",
            ));
        }
    }
    if let Some(k) = raw.checkpoint.every_steps
        && k == 0
    {
        return Err(c.range(
            "checkpoint.every-steps",
            "0".into(),
            "must be ≥ 1 (leave it out for no step-based checkpoints)",
        ));
    }
    let m = raw.checkpoint.every_minutes;
    if !(m.is_finite() && m >= 0.0) {
        return Err(c.range(
            "checkpoint.every-minutes",
            format!("{m}"),
            "must be a finite number ≥ 0 (0: no time-based checkpoints)",
        ));
    }
    let f = &raw.faults;
    if !(1..=100).contains(&f.max_recoveries) {
        return Err(c.range(
            "faults.max-recoveries",
            f.max_recoveries.to_string(),
            "must lie in [1, 100]",
        ));
    }
    if !(f.backoff.is_finite() && (0.0..=600.0).contains(&f.backoff)) {
        return Err(c.range(
            "faults.backoff",
            format!("{}", f.backoff),
            "must lie in [0, 600] seconds",
        ));
    }
    Ok(())
}

/// Scheduled swaps: in time order, inside the run, each a valid model.
pub(super) fn check_swaps(c: &Check, raw: &RawConfig) -> Result<Vec<ScheduledSwap>, ConfigError> {
    let t = &raw.time;
    let mut swaps: Vec<ScheduledSwap> = Vec::new();
    for (i, sw) in raw.swap.iter().enumerate() {
        if !(sw.at.is_finite() && sw.at >= 0.0 && sw.at < t.end) {
            return Err(c.range(
                &format!("swap[{i}].at"),
                format!("{}", sw.at),
                "must lie in [0, time.end)",
            ));
        }
        if let Some(prev) = swaps.last()
            && sw.at <= prev.at
        {
            return Err(c.range(
                &format!("swap[{i}].at"),
                format!("{}", sw.at),
                "swaps must be in increasing time order",
            ));
        }
        // A bare `rolie-poly` stands in for the slip-link melt in force before the swap.
        let melt = swaps
            .iter()
            .rev()
            .map(|s| &s.model)
            .chain(std::iter::once(&raw.model))
            .find(|m| m.kind() == micro_pool::ModelKind::SlipLink);
        let model = model_from_table(&sw.model, &sw.params, melt)
            .map_err(|why| c.range(&format!("swap[{i}]"), format!("model `{}`", sw.model), &why))?;
        swaps.push(ScheduledSwap { at: sw.at, model });
    }
    Ok(swaps)
}

/// An analytic case needs its model, the channel and a force along x.
pub(super) fn check_analytic(c: &Check, raw: &RawConfig) -> Result<(), ConfigError> {
    match raw.analysis.analytic {
        AnalyticCase::None => {}
        AnalyticCase::PoiseuilleStartup => {
            if raw.model.kind() != micro_pool::ModelKind::Newtonian {
                return Err(c.range(
                    "analysis.analytic",
                    "\"poiseuille-startup\"".into(),
                    "needs model.name = \"newtonian\"",
                ));
            }
        }
        AnalyticCase::GnPoiseuille => {
            if !matches!(raw.model, ModelParams::GeneralizedNewtonian(_)) {
                return Err(c.range(
                    "analysis.analytic",
                    "\"gn-poiseuille\"".into(),
                    "needs model.name = \"generalized-newtonian\"",
                ));
            }
        }
        AnalyticCase::WatersKing => {
            if !matches!(raw.model, ModelParams::OldroydB(_) | ModelParams::Ucm(_)) {
                return Err(c.range(
                    "analysis.analytic",
                    "\"waters-king\"".into(),
                    "needs model.name = \"oldroyd-b\" or \"ucm\"",
                ));
            }
        }
    }
    if raw.analysis.analytic != AnalyticCase::None
        && (raw.geometry.kind != GeometryKind::Channel || !raw.geometry.bodies.is_empty())
    {
        return Err(c.range(
            "analysis.analytic",
            format!("\"{}\"", raw.analysis.analytic.name()),
            "needs geometry.kind = \"channel\" with no [[geometry.body]]",
        ));
    }
    if raw.analysis.analytic != AnalyticCase::None && (raw.physics.force[1] != 0.0) {
        return Err(c.range(
            "physics.force",
            format!("{:?}", raw.physics.force),
            "must be along x for an analytic channel case",
        ));
    }
    if raw.analysis.analytic != AnalyticCase::None && raw.physics.mean_velocity.is_some() {
        return Err(c.range(
            "physics.mean-velocity",
            format!("{}", raw.physics.mean_velocity.unwrap_or_default()),
            "cannot drive an analytic channel case: its solution is for a constant body force",
        ));
    }
    Ok(())
}

/// The scene's bodies (each shape sound, inside the channel, not wider than the periodic
/// length) and its lattice (some fluid, bodies thick enough for the kernel support 2h,
/// fluid across the periodic seam when the force has an x part).
pub(super) fn check_scene(
    c: &Check,
    raw: &RawConfig,
    spacing: Real,
    h: Real,
) -> Result<(), ConfigError> {
    let g = &raw.geometry;
    let key = |k: usize, field: &str| format!("geometry.body[{}].{field}", k + 1);
    let half = 0.5 * g.width;
    for (k, b) in g.bodies.iter().enumerate() {
        b.validate()
            .map_err(|(field, value, allowed)| c.range(&key(k, field), value, &allowed))?;
        let (lo, hi) = b.solid().bbox();
        if hi.x - lo.x > g.length + 1e-9 * spacing {
            return Err(c.range(
                &key(k, "shape"),
                format!("{} spanning x ∈ [{}, {}]", shape_name(b), lo.x, hi.x),
                &format!(
                    "must span at most geometry.length = {} in x: a wider body overlaps its own periodic image",
                    g.length
                ),
            ));
        }
        if hi.y <= -half || lo.y >= half {
            return Err(c.range(
                &key(k, "shape"),
                format!("{} spanning y ∈ [{}, {}]", shape_name(b), lo.y, hi.y),
                &format!(
                    "must reach into the channel, −{half} < y < {half} (geometry.width = {})",
                    g.width
                ),
            ));
        }
    }
    let support = 2.0 * h;
    let all = g.all_bodies();
    let geom = crate::geometry::Geometry::with_bodies(g.length, g.width, &all, spacing, support);
    let blocks = all.len() - g.bodies.len();
    geom.check(support, raw.physics.force[0] != 0.0)
        .map_err(|e| {
            let k = match &e {
                crate::geometry::GeometryError::Thin { body, .. } if *body >= 2 + blocks => {
                    key(body - 2 - blocks, "shape")
                }
                crate::geometry::GeometryError::Thin { .. } => "geometry.narrow-width".to_string(),
                _ => "geometry.body".to_string(),
            };
            let value = match &e {
                crate::geometry::GeometryError::Thin { name, .. } => format!("\"{name}\""),
                _ => match g.bodies.len() + blocks {
                    1 => "1 body".to_string(),
                    n => format!("{n} bodies"),
                },
            };
            c.range(&k, value, &e.to_string())
        })
}

fn shape_name(b: &crate::geometry::Body) -> &'static str {
    match b {
        crate::geometry::Body::Circle { .. } => "a circle",
        crate::geometry::Body::Rectangle { .. } => "a rectangle",
        crate::geometry::Body::Polygon { .. } => "a polygon",
    }
}
