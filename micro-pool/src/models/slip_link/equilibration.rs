//! Cheap equilibration: instead of equilibrating every fluid particle
//! for `time` τe, a template ensemble is equilibrated once for `time` τe and then run on,
//! a snapshot taken every `separation` τe; each snapshot, turned by a random rotation,
//! becomes one particle's ensemble. Every snapshot is an exact sample of the equilibrium
//! state (the template is in equilibrium), so one-particle statistics (Z, strand lengths,
//! ends, stress) are unchanged; the rotation makes the orientation of each particle's
//! stress fluctuation independent, and the separation (≈ τd/2 by default) makes the
//! fluctuations of neighbouring snapshots largely decorrelated. Cost per particle:
//! `time`/`per-template` + `separation`, ≈ 6 times less than `time` with the defaults.
//!
//! Determinism: particle p takes snapshot p mod m of template p div m (m =
//! `per-template`), and template j runs on its own streams keyed on (seed,
//! [`DOMAIN_EQUIL`], j): a particle's state depends only on (seed, p), however the
//! particles are split between workers (a template on a range boundary is run by both).

use super::SlipLinkParams;
use super::doi_takimoto::Ensemble;
use crate::math::{Mat3, Real};
use crate::rng::stream;
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Random-number domain of the template runs.
pub const DOMAIN_EQUIL: u64 = 3;
/// Random-number domain of the per-particle rotations.
pub const DOMAIN_ROTATE: u64 = 4;

/// The `[model.equilibration]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct Equilibration {
    /// Equilibration of each template (τe; the paper equilibrates 1500 τe).
    #[serde(default = "default_time")]
    pub time: Real,
    /// Time between snapshots of one template (τe).
    #[serde(default = "default_separation")]
    pub separation: Real,
    /// Particles drawn from one template.
    #[serde(default = "default_per_template")]
    pub per_template: usize,
    /// Time step of the template runs (τe; the equilibrium statistics are the same at
    /// 0.005 and 0.05, SPEC §3.1).
    #[serde(default = "default_dt")]
    pub dt: Real,
}

fn default_time() -> Real {
    1500.0
}
fn default_separation() -> Real {
    150.0
}
fn default_per_template() -> usize {
    16
}
fn default_dt() -> Real {
    0.05
}

impl Default for Equilibration {
    fn default() -> Self {
        Equilibration {
            time: default_time(),
            separation: default_separation(),
            per_template: default_per_template(),
            dt: default_dt(),
        }
    }
}

impl Equilibration {
    /// Range checks.
    pub fn validate(&self) -> Result<(), crate::model::MicroError> {
        super::super::positive("equilibration.time", self.time)?;
        super::super::positive("equilibration.separation", self.separation)?;
        super::super::positive("equilibration.dt", self.dt)?;
        if self.per_template == 0 {
            return Err(crate::model::MicroError::Param {
                key: "equilibration.per-template",
                value: "0".into(),
                allowed: "must be ≥ 1",
            });
        }
        Ok(())
    }
}

/// A uniformly random rotation (Shoemake's quaternion method).
fn rotation(rng: &mut crate::rng::Stream) -> Mat3 {
    let (u1, u2, u3): (Real, Real, Real) = (rng.random(), rng.random(), rng.random());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = nalgebra::Quaternion::new(
        b * (tau * u3).cos(),
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
    );
    nalgebra::UnitQuaternion::from_quaternion(q)
        .to_rotation_matrix()
        .into_inner()
}

/// Equilibrated ensembles for particles `first .. first + count`.
pub fn equilibrated(
    params: &SlipLinkParams,
    eq: &Equilibration,
    first: usize,
    count: usize,
    seed: u64,
) -> Vec<Ensemble> {
    if count == 0 {
        return Vec::new();
    }
    let m = eq.per_template;
    let (j0, j1) = (first / m, (first + count - 1) / m);
    let k = params.consts();
    let z0s = params.z0.round().max(1.0) as usize;
    let n_eq = (eq.time / eq.dt).round() as u64;
    let n_sep = ((eq.separation / eq.dt).round() as u64).max(1);
    let snaps: Vec<Vec<(usize, Ensemble)>> = (j0..=j1)
        .into_par_iter()
        .map(|j| {
            let wanted: Vec<usize> = (j * m..(j + 1) * m)
                .filter(|p| (first..first + count).contains(p))
                .collect();
            let mut rng = stream(seed, DOMAIN_EQUIL, j as u64, u64::MAX);
            let mut e = Ensemble::initial(params.chains, z0s, &mut rng);
            let last = *wanted.last().expect("non-empty") - j * m;
            let mut out = Vec::new();
            let mut step = 0u64;
            let id = Mat3::identity();
            let mut advance = |e: &mut Ensemble, n: u64| {
                for _ in 0..n {
                    if crate::cancel::requested() {
                        return;
                    }
                    let mut r = stream(seed, DOMAIN_EQUIL, j as u64, step);
                    e.step(&id, false, eq.dt, &k, &mut r);
                    step += 1;
                }
            };
            advance(&mut e, n_eq);
            for s in 0..=last {
                if s > 0 {
                    advance(&mut e, n_sep);
                }
                let p = j * m + s;
                if wanted.contains(&p) {
                    let mut c = e.clone();
                    let mut r = stream(seed, DOMAIN_ROTATE, p as u64, 0);
                    c.deform(&rotation(&mut r));
                    c.reset_counters();
                    out.push((p, c));
                }
            }
            out
        })
        .collect();
    let mut all: Vec<(usize, Ensemble)> = snaps.into_iter().flatten().collect();
    all.sort_by_key(|(p, _)| *p);
    all.into_iter().map(|(_, e)| e).collect()
}
