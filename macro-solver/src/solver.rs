//! The macro time step (SPEC §2): summation density, EOS, mirrored walls, MSPH κ, micro
//! stress, MSPH ∇·(σ − P I), symplectic Euler with XSPH, then particle shifting.
//!
//! One stress evaluation per step, as the paper does it: κ_n from (x_n, v_n); the micro
//! models advance over [t_n, t_n+1] under κ_n and return σ(p)_{n+1}; v_{n+1} uses that
//! stress and the pressure of x_n; x_{n+1} = x_n + Δt (v_{n+1} + XSPH); then shifting.
//!
//! Density: summation, ρ_i = m Σ_j W_ij over fluid and wall particles, with the particle
//! mass m chosen so that the initial lattice has ρ = 1 exactly. Summation cannot drift
//! (continuity would accumulate round-off and shifting errors over 10⁵ steps) and the
//! walls fill every support, so it has no free-surface deficit here.

use crate::config::{Config, WallVelocity};
use crate::coupling::{Coupling, CouplingError};
use crate::geometry::{Geometry, wrap};
use crate::sph::cells::{CellList, Neighbours};
use crate::sph::kernel::Wendland;
use crate::sph::msph::Msph;
use crate::sph::{eos, walls, xsph, xu_shifting};
use micro_pool::StepCtx;
use micro_pool::math::{Mat3, Real, Vec2};
use rayon::prelude::*;

/// Why a run stopped.
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    /// A field became NaN or infinite.
    #[error(
        "step {step} (t = {time:.4} τe): {quantity} of fluid particle {particle} is not finite ({value}); the run is unstable (check Δt against `mss check`)"
    )]
    NonFinite {
        /// Step.
        step: u64,
        /// Time.
        time: Real,
        /// Particle.
        particle: usize,
        /// Which field.
        quantity: &'static str,
        /// Its value.
        value: String,
    },
    /// Density left the weakly compressible regime.
    #[error(
        "step {step} (t = {time:.4} τe): density of fluid particle {particle} is {rho:.5}, |ρ − 1| = {dev:.3e} exceeds sph.max-density-deviation = {bound}; raise C3 or lower the flow rate"
    )]
    DensityDrift {
        /// Step.
        step: u64,
        /// Time.
        time: Real,
        /// Particle.
        particle: usize,
        /// Its density.
        rho: Real,
        /// |ρ − 1|.
        dev: Real,
        /// The bound.
        bound: Real,
    },
    /// A particle went through a wall.
    #[error(
        "step {step} (t = {time:.4} τe): fluid particle {particle} left the fluid region at ({x:.3}, {y:.3}); the run is unstable"
    )]
    Escaped {
        /// Step.
        step: u64,
        /// Time.
        time: Real,
        /// Particle.
        particle: usize,
        /// Position.
        x: Real,
        /// Position.
        y: Real,
    },
    /// The micro side failed.
    #[error("step {step}: {source}")]
    Coupling {
        /// Step.
        step: u64,
        /// Cause.
        source: CouplingError,
    },
}

/// Per-step figures the run loop records.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepInfo {
    /// max_i |ρ_i − 1| of this step.
    pub density_max: Real,
    /// rms_i |ρ_i − 1| of this step.
    pub density_rms: Real,
    /// MSPH systems that fell back to plain SPH (fluid and mirror points).
    pub fallbacks: usize,
}

/// Numerical parameters the step needs.
#[derive(Debug, Clone)]
pub struct Params {
    /// C1.
    pub c1: Real,
    /// C2.
    pub c2: Real,
    /// C3.
    pub c3: Real,
    /// Body force.
    pub force: Vec2,
    /// XSPH ε1.
    pub xsph: Real,
    /// Shifting ε2.
    pub shifting: Real,
    /// Wall velocity interpolation.
    pub wall_velocity: WallVelocity,
    /// Density bound.
    pub max_density_deviation: Real,
    /// Time step.
    pub dt: Real,
    /// Seed.
    pub seed: u64,
}

impl Params {
    /// From a validated config.
    pub fn from_config(c: &Config) -> Self {
        let r = &c.raw;
        Params {
            c1: r.physics.c1,
            c2: r.physics.c2,
            c3: r.physics.c3,
            force: Vec2::new(r.physics.force[0], r.physics.force[1]),
            xsph: r.sph.xsph,
            shifting: r.sph.shifting,
            wall_velocity: r.sph.wall_velocity,
            max_density_deviation: r.sph.max_density_deviation,
            dt: c.dt,
            seed: r.seed,
        }
    }
}

/// The macro state (structure of arrays) and the step's work arrays.
pub struct Solver {
    /// Parameters.
    pub params: Params,
    /// Kernel.
    pub kernel: Wendland,
    /// Geometry (walls and mirrors fixed).
    pub geom: Geometry,
    /// Particle mass (per unit depth), set so the initial lattice has ρ = 1.
    pub mass: Real,
    /// Fluid positions.
    pub x: Vec<Vec2>,
    /// Fluid velocities.
    pub v: Vec<Vec2>,
    /// Fluid densities (of the last step's positions).
    pub rho: Vec<Real>,
    /// Fluid pressures.
    pub p: Vec<Real>,
    /// Velocity gradient κ (3×3, zero z row and column).
    pub kappa: Vec<Mat3>,
    /// Polymer stress σ(p) from the micro model (σe, relative to equilibrium).
    pub sigma_p: Vec<Mat3>,
    /// Total deviatoric stress σ of eq 12 (xx, xy, yy), η0/τe units.
    pub sigma: Vec<[Real; 3]>,
    /// Wall velocities.
    pub wall_v: Vec<Vec2>,
    /// Wall total stress σ − P I.
    pub wall_t: Vec<[Real; 3]>,
    /// Step counter n.
    pub step: u64,
    /// Time t_n.
    pub time: Real,
    /// η0(p) of the coupled micro model.
    pub eta0_p: Real,
    all_x: Vec<Vec2>,
    vol: Vec<Real>,
    nb: Neighbours,
    nb_mirror: Neighbours,
    msph: Msph,
    msph_mirror: Msph,
    vel_all: Vec<[Real; 2]>,
    vel_vec: Vec<Vec2>,
    t_all: Vec<[Real; 3]>,
    grad_v: Vec<[(Real, Vec2); 2]>,
    grad_t: Vec<[(Real, Vec2); 3]>,
    xsph_dv: Vec<Vec2>,
    shift: Vec<Vec2>,
}

impl Solver {
    /// A solver at rest on the geometry's lattice.
    pub fn new(params: Params, geom: Geometry, h: Real, eta0_p: Real) -> Self {
        let kernel = Wendland::new(h);
        let nf = geom.fluid.len();
        let nw = geom.wall.len();
        // Mass from the lattice sum at an interior lattice point.
        let s = geom.spacing;
        let n = (kernel.support() / s).ceil() as i64 + 1;
        let mut wsum = 0.0;
        for i in -n..=n {
            for j in -n..=n {
                wsum += kernel.w(((i * i + j * j) as Real).sqrt() * s);
            }
        }
        let mass = 1.0 / wsum;
        let mut all_x = geom.fluid.clone();
        all_x.extend_from_slice(&geom.wall);
        Solver {
            params,
            kernel,
            mass,
            x: geom.fluid.clone(),
            v: vec![Vec2::zeros(); nf],
            rho: vec![1.0; nf],
            p: vec![0.0; nf],
            kappa: vec![Mat3::zeros(); nf],
            sigma_p: vec![Mat3::zeros(); nf],
            sigma: vec![[0.0; 3]; nf],
            wall_v: vec![Vec2::zeros(); nw],
            wall_t: vec![[0.0; 3]; nw],
            step: 0,
            time: 0.0,
            eta0_p,
            all_x,
            vol: vec![mass; nf + nw],
            nb: Neighbours::default(),
            nb_mirror: Neighbours::default(),
            msph: Msph::default(),
            msph_mirror: Msph::default(),
            vel_all: vec![[0.0; 2]; nf + nw],
            vel_vec: vec![Vec2::zeros(); nf + nw],
            t_all: vec![[0.0; 3]; nf + nw],
            grad_v: vec![[(0.0, Vec2::zeros()); 2]; nf],
            grad_t: vec![[(0.0, Vec2::zeros()); 3]; nf],
            xsph_dv: vec![Vec2::zeros(); nf],
            shift: vec![Vec2::zeros(); nf],
            geom,
        }
    }

    /// Number of fluid particles.
    pub fn fluid_count(&self) -> usize {
        self.x.len()
    }

    /// Volume V_i = m/ρ_i of fluid particle i.
    pub fn volume(&self, i: usize) -> Real {
        self.vol[i]
    }

    /// Advance one step, taking σ(p) from `coupling`.
    pub fn step(&mut self, coupling: &mut dyn Coupling) -> Result<StepInfo, SolverError> {
        let nf = self.x.len();
        let nw = self.geom.wall.len();
        let lx = self.geom.lx;
        let prm = self.params.clone();
        let (step, time) = (self.step, self.time);

        // Neighbours of fluid particles (fluid + wall) and of mirror points (fluid only).
        self.all_x[..nf].copy_from_slice(&self.x);
        let cells = CellList::new(&self.all_x, lx, self.geom.y_range, self.kernel.support());
        self.nb
            .search(&cells, &self.all_x, nf + nw, &self.x, &self.kernel);
        self.nb_mirror
            .search(&cells, &self.all_x, nf, &self.geom.mirror, &self.kernel);

        // Summation density, EOS, volumes.
        let (nb, mass) = (&self.nb, self.mass);
        self.rho.par_iter_mut().enumerate().for_each(|(i, r)| {
            *r = mass * nb.range(i).map(|k| nb.w[k]).sum::<Real>();
        });
        let (mut dmax, mut dsum, mut worst) = (0.0, 0.0, 0);
        for (i, r) in self.rho.iter().enumerate() {
            let d = (r - 1.0).abs();
            dsum += d * d;
            if d > dmax || d.is_nan() {
                dmax = d;
                worst = i;
            }
        }
        if !dmax.is_finite() || dmax > prm.max_density_deviation {
            if !dmax.is_finite() {
                return Err(SolverError::NonFinite {
                    step,
                    time,
                    particle: worst,
                    quantity: "density",
                    value: format!("{}", self.rho[worst]),
                });
            }
            return Err(SolverError::DensityDrift {
                step,
                time,
                particle: worst,
                rho: self.rho[worst],
                dev: dmax,
                bound: prm.max_density_deviation,
            });
        }
        for i in 0..nf {
            self.vol[i] = mass / self.rho[i];
            self.p[i] = eos::pressure(prm.c3, self.rho[i]);
        }

        // MSPH systems.
        let mut fallbacks = self.msph.build(&self.nb, &self.vol);
        fallbacks += self.msph_mirror.build(&self.nb_mirror, &self.vol);

        // Wall velocities, then κ.
        for i in 0..nf {
            self.vel_all[i] = [self.v[i].x, self.v[i].y];
        }
        walls::velocity(
            prm.wall_velocity,
            &self.nb_mirror,
            &self.msph_mirror,
            &self.vol,
            &self.vel_all[..nf],
            &mut self.wall_v,
        );
        for w in 0..nw {
            self.vel_all[nf + w] = [self.wall_v[w].x, self.wall_v[w].y];
        }
        let own: Vec<[Real; 2]> = self.vel_all[..nf].to_vec();
        self.msph.solve(
            &self.nb,
            &self.vol,
            &self.vel_all,
            Some(&own),
            &mut self.grad_v,
        );
        for (k, g) in self.kappa.iter_mut().zip(&self.grad_v) {
            *k = Mat3::new(
                g[0].1.x, g[0].1.y, 0.0, g[1].1.x, g[1].1.y, 0.0, 0.0, 0.0, 0.0,
            );
        }
        for i in 0..nf {
            self.vel_vec[i] = self.v[i];
        }
        self.vel_vec[nf..].copy_from_slice(&self.wall_v);
        xsph::correction(
            prm.xsph,
            &self.nb,
            &self.vol,
            &self.vel_vec,
            &mut self.xsph_dv,
        );
        let umax = self.v.iter().map(|v| v.norm()).fold(0.0, Real::max);
        xu_shifting::shifts(
            prm.shifting,
            umax * prm.dt,
            self.geom.spacing,
            &self.nb,
            &mut self.shift,
        );

        // Micro stress under κ_n, then the total stress of eq 12.
        let ctx = StepCtx {
            step,
            time,
            dt: prm.dt,
            seed: prm.seed,
        };
        coupling
            .step(&ctx, &self.kappa, &mut self.sigma_p)
            .map_err(|source| SolverError::Coupling { step, source })?;
        let scale = (1.0 - prm.c2) / self.eta0_p;
        for i in 0..nf {
            let (sp, k) = (&self.sigma_p[i], &self.kappa[i]);
            let s = [
                scale * sp[(0, 0)] + prm.c2 * 2.0 * k[(0, 0)],
                scale * 0.5 * (sp[(0, 1)] + sp[(1, 0)]) + prm.c2 * (k[(0, 1)] + k[(1, 0)]),
                scale * sp[(1, 1)] + prm.c2 * 2.0 * k[(1, 1)],
            ];
            self.sigma[i] = s;
            self.t_all[i] = [s[0] - self.p[i], s[1], s[2] - self.p[i]];
        }
        walls::stress(
            &self.nb_mirror,
            &self.msph_mirror,
            &self.vol,
            &self.t_all[..nf],
            &self.geom,
            &mut self.wall_t,
        );
        self.t_all[nf..].copy_from_slice(&self.wall_t);
        let own_t: Vec<[Real; 3]> = self.t_all[..nf].to_vec();
        self.msph.solve(
            &self.nb,
            &self.vol,
            &self.t_all,
            Some(&own_t),
            &mut self.grad_t,
        );

        // Momentum, positions, shifting.
        let dt = prm.dt;
        for i in 0..nf {
            let g = &self.grad_t[i];
            let div = Vec2::new(g[0].1.x + g[1].1.y, g[1].1.x + g[2].1.y);
            let acc = (div / self.rho[i] + prm.force) / prm.c1;
            let vn = self.v[i] + acc * dt;
            let mut xn = self.x[i] + (vn + self.xsph_dv[i]) * dt;
            let sh = self.shift[i];
            xn += sh;
            let k = &self.kappa[i];
            let dv = Vec2::new(
                k[(0, 0)] * sh.x + k[(0, 1)] * sh.y,
                k[(1, 0)] * sh.x + k[(1, 1)] * sh.y,
            );
            self.v[i] = vn + dv;
            xn.x = wrap(xn.x, lx);
            self.x[i] = xn;
        }
        self.check_fields(step + 1, time + dt)?;
        self.step += 1;
        self.time = time + dt;
        Ok(StepInfo {
            density_max: dmax,
            density_rms: (dsum / nf as Real).sqrt(),
            fallbacks,
        })
    }

    fn check_fields(&self, step: u64, time: Real) -> Result<(), SolverError> {
        for i in 0..self.x.len() {
            let (x, v) = (self.x[i], self.v[i]);
            if !(v.x.is_finite() && v.y.is_finite()) {
                return Err(SolverError::NonFinite {
                    step,
                    time,
                    particle: i,
                    quantity: "velocity",
                    value: format!("({}, {})", v.x, v.y),
                });
            }
            if !(x.x.is_finite() && x.y.is_finite()) {
                return Err(SolverError::NonFinite {
                    step,
                    time,
                    particle: i,
                    quantity: "position",
                    value: format!("({}, {})", x.x, x.y),
                });
            }
            let s = self.sigma[i];
            if !s.iter().all(|c| c.is_finite()) {
                return Err(SolverError::NonFinite {
                    step,
                    time,
                    particle: i,
                    quantity: "stress",
                    value: format!("{s:?}"),
                });
            }
            if !self.geom.inside_fluid(x) {
                return Err(SolverError::Escaped {
                    step,
                    time,
                    particle: i,
                    x: x.x,
                    y: x.y,
                });
            }
        }
        Ok(())
    }
}
