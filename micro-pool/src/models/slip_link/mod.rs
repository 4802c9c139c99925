//! Doi–Takimoto dual slip-link model (SPEC §3): per fluid particle an ensemble of Np
//! chains whose slip-links pair chains of the same particle.
//!
//! The rules are SPEC §3 steps 1–5 (the published method is in [`doi_takimoto`]). Every
//! choice SPEC §3.1 leaves open, and why:
//!
//! - **Z counts slip-links**; a chain with Z links has Z − 1 strands and two free ends
//!   (the reference numbers of SPEC §3.1 count the same way).
//! - **New end strand**: when an end exceeds `a-create` (default 4/3 a: the value that
//!   reproduces the paper's ⟨Z⟩eq = 8.0 ± 2.4; 1 a is the paper's literal rule), a strand
//!   of length `a-create` and isotropic random direction is put next to that end and the
//!   end shortens by `a-create` (L conserved, stress-neutral on average); repeated while
//!   the end is longer.
//! - **Partner of a new link**: another chain (never the same one) with probability ∝ its
//!   whole contour length L (strands and ends), drawn by rejection against the largest L
//!   of the step (candidates uniform over all chains, the chain itself rejected; exact
//!   fallback after 64 rejections); only chains with at least one
//!   strand qualify (the rule "then a strand ∝ its length" needs one). Then a strand of it
//!   ∝ strand length, split at a uniform fraction x into x r and (1 − x) r: the partner's
//!   L and stress are unchanged. If no chain qualifies the creation waits a step.
//! - **End removal** (end < 0): the end link goes, the end takes its strand
//!   (s += |r_1|), repeated while negative; its partner is removed too (constraint
//!   release): an end link of the partner gives its strand to that end, an inner link
//!   merges its two strands, r_j + r_{j+1}. The merge **leaves the ends alone** by default
//!   (the −(L − L0)/τR term restores L; this is the setting the SPEC §3.1 reference
//!   numbers use); `cr-defect-to-ends = true` gives each end half the triangle defect.
//! - **A chain with no slip-link** splits its contour equally between its two ends and
//!   re-hooks as usual; a link created on such a chain has no neighbour to open a strand
//!   to, so the `a-create` its end gives up goes to the other end (L conserved).
//! - **Order within a step**: the continuous update (eqs 5–7) of all chains first, then the
//!   events of the chains whose ends it left outside [0, a-create], chain by chain in index
//!   order, each chain's events looped until its ends lie in [0, a-create]. A chain whose
//!   ends a CR step pushed past a-create (CR only lengthens ends) is resolved on the next
//!   step. The OU drift −(L − L0)Δt/τR uses L after the affine
//!   step (a difference of O(Δt²) from the pre-step L).
//! - **Stress** (eq 8): σ(p) = ⟨Σ_k r_k r_kᵀ/(a|r_k|)⟩ averaged **per chain** (σe);
//!   divide by Z0 for the per-entanglement normalisation. What is passed on is relative
//!   to equilibrium: the isotropic equilibrium value σ_eq I is subtracted, σ_eq =
//!   ⟨Σ_k|r_k|⟩eq/3 per chain (an isotropic ensemble has ⟨r rᵀ/|r|⟩ = |r| I/3). σ_eq is
//!   measured per parameter set (cache file `data/slip_link_cache.json`, key
//!   `sigma-eq`), or given as `sigma-eq`; without either it falls back to
//!   (Z0 − a-create)/3 (ends average a-create/2 each), good to a few per cent. A constant
//!   isotropic part does not move the flow (∇·(cI) = 0); only the flow-induced part does.
//! - **Diagnostics**: W = ⟨R Rᵀ⟩ with R = Σ_k r_k the end-to-end vector of the primitive
//!   path between the two end links (the free ends carry no direction); `s_head` is the
//!   mean free-end length over both ends (same distribution by symmetry); n(s/L) bins the
//!   slip-link positions s_j = s_head + Σ_{k<j}|r_k| over s/L ∈ [0, 1], divided by
//!   Np ⟨L⟩/M so that Σ_b n_b ⟨L⟩/M = ⟨Z⟩; `hooking_rate` counts end creations whose link
//!   (the pair) survives `hook-survival` (default 1 τe), per chain per τe since the previous
//!   report: raw creations at small Δt are mostly immediate re-crossings whose number
//!   grows like Δt^-1/2 (SPEC §3.1).
//! - **Storage and precision**: strand vectors in f32 in the particle's reference frame
//!   (u = F r, F in f64, rebased when max|F − I| > 0.25): see [`doi_takimoto`]. A new,
//!   split or merged strand is rounded to f32 once; the flow never rounds small affine
//!   increments away.
//! - **Randomness**: one stream per particle per step, `rng::stream(seed, DOMAIN_STEP,
//!   particle, step)`, drawn in a fixed order (two normals per chain in index order, 32
//!   bits each; then 2 h + 2 words for the partner candidates of the step's h hookings,
//!   drawn ahead so their chains can be prefetched; then the events, whose partner draws
//!   take those words first); the initial state from `DOMAIN_INIT`. Results do not depend on threads
//!   or on how particles are split.
//! - **Initial state** (SPEC §3.1): round(Z0) strands of length a per chain, random
//!   directions, ends uniform in (0, a), random pairing across chains; it must be
//!   equilibrated (several τd at κ = 0) before use.
//! - **Model-neutral import**: `StatePayload::None` restarts from the initial state;
//!   `StatePayload::Conformation(A)` deforms the ensemble the model holds (assumed in
//!   equilibrium) affinely by F = A^{1/2}, so that its W becomes A W_eq;
//!   `StatePayload::Neutral(A)` (a swap from another model) reorients and stretches the
//!   held equilibrium chains so that their stress-conformation is A: see [`neutral`].
//! - **Native state** (checkpoints): per particle its ensemble (bincode) and its
//!   hooking-rate report mark, framed so that a range can be cut out or joined without
//!   decoding ([`native_slice`], [`native_concat`]): importing it continues bit for bit.

//!
//! # Speed
//!
//! `mss bench micro --model slip-link --z0 7 --chains 1000 --particles 3304 [--shear 0.01]`
//! times Δt = 0.005 steps of the paper's working set (3304 × 1000 chains, about 0.93 GB
//! at 280 bytes per chain); the measured figures are in docs/performance.md. Per
//! chain-step the model draws two normals (32-bit ziggurat draws from a xoshiro256++
//! generator that the ChaCha8 stream of the particle and step seeds, `rng::Normals`),
//! updates the ends in a function of its own (its running sums stay in registers) and in
//! the same loop lists the chains with events (no second scan of all chains), runs those
//! events, and under flow makes the strand pass (SSE, 4 strands per lane block, one sqrt
//! and one division per strand) only once the strain since the last pass exceeds
//! `strand-strain` (see [`doi_takimoto`], step 2). At rest (κ = 0) the reference-frame
//! strands, their cached lengths and the stress moment do not change, so only the ends
//! are touched.
//!
//! On the full working set the step is bound by memory *latency*, not bandwidth: the
//! hardware prefetcher restarts at every 4 kB page of the short per-particle streams, and
//! the end events touch the tags and strands of their own and their partners' chains at
//! random. So the code asks for those lines ahead of use: the strand pass
//! [`doi_takimoto::STRAND_AHEAD`] chains ahead, the end arrays
//! [`doi_takimoto::ENDS_AHEAD`] chains ahead, and, before the events run, the events'
//! own lines, the partner chains of their end links and the partner candidates of the
//! step's creations (drawn from the stream ahead of the events, uniform over all chains,
//! the hooking chain rejected like an unfit one). A pair entry and its generation counter
//! share one entry, so one prefetch brings both. What is left is mostly the misses of the
//! event lines, which outrun the line-fill buffers; storing fewer bytes would not shorten
//! it, which is why the ends and the cached lengths stay f64.
//!
//! The bench prints CPU time (from /proc/self/task/*/schedstat) beside the wall time, so
//! that a machine shared with other work still shows the model's own cost.

pub mod doi_takimoto;
pub mod equilibration;
pub mod neutral;
mod params;
pub mod policy;
mod state;

pub use params::{
    CacheEntry, PAPER_ETA0_PER_ENTANGLEMENT, Preset, SlipLinkParams, StressScale, cache,
};
use state::{assemble, frames, import_err};
pub use state::{native_concat, native_slice, restore};

use crate::math::{Mat3, Real, deformation_step};
use crate::model::{
    MicroError, MicroModel, ModelState, RelaxationTimes, StatePayload, StepCtx, check_shapes,
};
use crate::models::conformation::{Law, step_tensors};
use crate::rng::{DOMAIN_INIT, DOMAIN_STEP, stream};
use doi_takimoto::{Consts, Ensemble};
use protocol::{Diagnostics, ModelKind, NS_BINS};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::sync::Mutex;

/// Build a slip-link model holding particles `first .. first + count` in the initial
/// state of SPEC §3.1 (equilibrate it before use).
pub fn build(
    p: &SlipLinkParams,
    first: usize,
    count: usize,
    seed: u64,
) -> Result<Box<dyn MicroModel>, MicroError> {
    p.validate()?;
    Ok(Box::new(SlipLink::new(p.clone(), first, count, seed)))
}

/// The per-particle policy of a model: the coarse law, thresholds, times, τd.
struct Coarse {
    law: Law,
    wi_up: Real,
    wi_down: Real,
    history: Real,
    settle: Real,
    tau_d: Real,
}

/// A particle's place in the policy.
#[derive(Debug, Clone, PartialEq)]
struct Site {
    /// D̄, the rate of deformation averaged over the policy's history.
    dbar: Mat3,
    /// How long its Wi has stayed at or below wi-down while it carried chains (τe).
    calm: Real,
    /// The stand-in's mode tensors while the stand-in carries it; empty with chains.
    a: Vec<Mat3>,
}

impl Site {
    fn chains() -> Site {
        Site {
            dbar: Mat3::zeros(),
            calm: 0.0,
            a: Vec::new(),
        }
    }
}

/// A site as stored: (D̄, calm, mode tensors), tensors as [xx, yy, zz, xy, xz, yz].
type StoredSite = ([Real; 6], Real, Vec<[Real; 6]>);

/// A decoded native state.
#[derive(Default)]
struct Decoded {
    ens: Vec<Ensemble>,
    marks: Vec<Mark>,
    sites: Vec<Site>,
}

/// Report marks for the "since the previous report" hooking rate.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Mark {
    hooks: u64,
    time: Real,
}

/// Slip-link ensembles for a contiguous particle range.
pub struct SlipLink {
    params: SlipLinkParams,
    consts: Consts,
    first: usize,
    seed: u64,
    ens: Vec<Ensemble>,
    marks: Mutex<Vec<Mark>>,
    /// The policy and its coarse law, when a policy is set.
    coarse_law: Option<Coarse>,
    /// Per particle: its place in the policy (D̄ = 0 and no stand-in without a policy).
    sites: Vec<Site>,
}

impl SlipLink {
    /// The initial state for particles `first .. first + count`, each drawn from its own
    /// `(seed, DOMAIN_INIT, particle)` stream.
    pub fn new(params: SlipLinkParams, first: usize, count: usize, seed: u64) -> Self {
        let mut m = Self::new_empty(params, first, seed);
        m.ens = Self::initial(&m.params, first, count, seed);
        m.marks = Mutex::new(vec![Mark::default(); count]);
        m.sites = m.initial_sites(count);
        m
    }

    /// Every particle on the stand-in at equilibrium under a policy, else chains.
    fn initial_sites(&self, count: usize) -> Vec<Site> {
        let a = match &self.coarse_law {
            Some(c) => vec![Mat3::identity(); c.law.modes()],
            None => Vec::new(),
        };
        vec![
            Site {
                a,
                ..Site::chains()
            };
            count
        ]
    }

    /// Particles the coarse stand-in carries now (0 without a policy).
    pub fn coarse_count(&self) -> usize {
        self.sites.iter().filter(|c| !c.a.is_empty()).count()
    }

    /// A model for particles from `first` holding no ensemble yet ([`Self::set_ensembles`]).
    pub fn new_empty(params: SlipLinkParams, first: usize, seed: u64) -> Self {
        let consts = params.consts();
        let coarse_law = params.policy.as_ref().map(|p| Coarse {
            law: p.law(params.preset),
            wi_up: p.wi_up,
            wi_down: p.wi_down(),
            history: p.history,
            settle: p.settle,
            tau_d: params.relaxation_times().tau_d,
        });
        SlipLink {
            params,
            consts,
            first,
            seed,
            ens: Vec::new(),
            marks: Mutex::new(Vec::new()),
            coarse_law,
            sites: Vec::new(),
        }
    }

    /// Replaces the ensembles (one per particle, `first ..`), e.g. by copies of an
    /// equilibrated template. Each must have the model's chain count.
    pub fn set_ensembles(&mut self, ens: Vec<Ensemble>) {
        assert!(
            ens.iter().all(|e| e.chains() == self.params.chains),
            "chain count mismatch"
        );
        *self.marks.lock().expect("marks lock") = ens
            .iter()
            .map(|e| Mark {
                hooks: e.counters().hooks_survived,
                time: e.counters().time,
            })
            .collect();
        self.sites = self.initial_sites(ens.len());
        self.ens = ens;
    }

    fn initial(params: &SlipLinkParams, first: usize, count: usize, seed: u64) -> Vec<Ensemble> {
        if params.common_streams && count > 0 {
            let mut own = params.clone();
            own.common_streams = false;
            let one = Self::initial(&own, 0, 1, seed).remove(0);
            return vec![one; count];
        }
        if let Some(eq) = &params.equilibration {
            return equilibration::equilibrated(params, eq, first, count, seed);
        }
        let z0s = params.z0.round().max(1.0) as usize;
        (0..count)
            .into_par_iter()
            .map(|p| {
                let mut rng = stream(seed, DOMAIN_INIT, (first + p) as u64, 0);
                Ensemble::initial(params.chains, z0s, &mut rng)
            })
            .collect()
    }

    /// The parameters.
    pub fn params(&self) -> &SlipLinkParams {
        &self.params
    }

    /// The ensembles, one per particle.
    pub fn ensembles(&self) -> &[Ensemble] {
        &self.ens
    }

    /// Mutable ensembles (rheology drivers, tests).
    pub fn ensembles_mut(&mut self) -> &mut [Ensemble] {
        &mut self.ens
    }

    /// Heap bytes of the state per chain.
    pub fn bytes_per_chain(&self) -> Real {
        let b: usize = self
            .ens
            .iter()
            .map(|e| e.heap_bytes() + std::mem::size_of::<Ensemble>())
            .sum();
        b as Real / (self.ens.len() * self.params.chains).max(1) as Real
    }

    fn encode(&self) -> Vec<u8> {
        let marks = self.marks.lock().expect("marks lock").clone();
        let frames: Vec<Vec<u8>> = self
            .ens
            .par_iter()
            .zip(marks.par_iter())
            .zip(self.sites.par_iter())
            .map(|((e, m), c)| {
                use crate::math::sym_to_array;
                let c: StoredSite = (
                    sym_to_array(&c.dbar),
                    c.calm,
                    c.a.iter().map(sym_to_array).collect(),
                );
                let body = crate::state_file::encode(&(e, c)).expect("ensembles encode");
                let mut f = Vec::with_capacity(body.len() + 24);
                f.extend_from_slice(&(body.len() as u64 + 16).to_le_bytes());
                f.extend_from_slice(&body);
                f.extend_from_slice(&m.hooks.to_le_bytes());
                f.extend_from_slice(&m.time.to_le_bytes());
                f
            })
            .collect();
        let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
        assemble(self.params.chains, &refs)
    }

    fn decode(&self, bytes: &[u8]) -> Result<Decoded, MicroError> {
        let (np, frames) = frames(bytes)?;
        if np != self.params.chains {
            return Err(MicroError::Import(format!(
                "state has {np} chains per particle, model {}",
                self.params.chains
            )));
        }
        let first = self.first;
        frames
            .par_iter()
            .enumerate()
            .map(|(i, f)| {
                let bad = |what: String| import_err(format!("particle {}: {what}", first + i));
                let body = &f[8..];
                if body.len() < 16 {
                    return Err(bad("frame too short".into()));
                }
                let (ens, mark) = body.split_at(body.len() - 16);
                type Frame = (Ensemble, StoredSite);
                let (e, c): Frame = crate::state_file::decode(ens)
                    .map_err(|e| bad(format!("slip-link state: {e}")))?;
                if e.chains() != np {
                    return Err(bad(format!("ensemble of {} chains", e.chains())));
                }
                e.check().map_err(bad)?;
                let want = self.coarse_law.as_ref().map_or(0, |c| c.law.modes());
                if !(c.2.is_empty() || c.2.len() == want) {
                    return Err(bad(format!(
                        "{} coarse tensors, the model's policy has {want}",
                        c.2.len()
                    )));
                }
                use crate::math::sym_from_array;
                let c = Site {
                    dbar: sym_from_array(&c.0),
                    calm: c.1,
                    a: c.2.iter().map(sym_from_array).collect(),
                };
                let mark = Mark {
                    hooks: u64::from_le_bytes(mark[..8].try_into().expect("8 bytes")),
                    time: Real::from_le_bytes(mark[8..].try_into().expect("8 bytes")),
                };
                Ok((e, mark, c))
            })
            .collect::<Result<Vec<_>, _>>()
            .map(|v| {
                let mut d = Decoded::default();
                for (e, m, c) in v {
                    d.ens.push(e);
                    d.marks.push(m);
                    d.sites.push(c);
                }
                d
            })
    }
}

impl MicroModel for SlipLink {
    fn kind(&self) -> ModelKind {
        ModelKind::SlipLink
    }
    fn first(&self) -> usize {
        self.first
    }
    fn count(&self) -> usize {
        self.ens.len()
    }

    fn advance(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
    ) -> Result<(), MicroError> {
        check_shapes(self.ens.len(), kappa, sigma)?;
        let (first, seed, k) = (self.first, self.seed, self.consts);
        let common = self.params.common_streams;
        let coarse_law = self.coarse_law.as_ref();
        assert_eq!(
            self.sites.len(),
            self.ens.len(),
            "one policy site per particle"
        );
        self.ens
            .par_iter_mut()
            .zip(self.sites.par_iter_mut())
            .zip(kappa.par_iter().zip(sigma.par_iter_mut()))
            .enumerate()
            .try_for_each(|(p, ((e, site), (kap, s)))| {
                let particle = first + p;
                if !kap.iter().all(|x| x.is_finite()) {
                    return Err(MicroError::NonFinite {
                        model: ModelKind::SlipLink,
                        particle,
                        step: ctx.step,
                        what: "κ",
                    });
                }
                // Wi only where it decides something: on the stand-in, or with downgrades.
                let mut wi = 0.0;
                if let Some(c) = coarse_law {
                    site.dbar = policy::filtered_rate(&site.dbar, kap, ctx.dt, c.history);
                    if !site.a.is_empty() || c.wi_down > 0.0 {
                        wi = policy::weissenberg(&site.dbar, c.tau_d);
                    }
                }
                if let (false, Some(c)) = (site.a.is_empty(), coarse_law) {
                    if wi <= c.wi_up {
                        *s = step_tensors(&c.law, &mut site.a, kap, ctx.dt).map_err(|f| {
                            f.error(
                                ModelKind::SlipLink,
                                particle,
                                ctx.step,
                                "coarse (Rolie-Poly) conformation tensor",
                            )
                        })?;
                        return Ok(());
                    }
                    // Upgrade: the chains take the stand-in's stress, then this step.
                    let excess = c.law.stress(&site.a);
                    neutral::impose(e, &excess, &k).map_err(|why| MicroError::Upgrade {
                        particle,
                        step: ctx.step,
                        why,
                    })?;
                    site.a.clear();
                    site.calm = 0.0;
                }
                let moved = kap.iter().any(|x| *x != 0.0);
                let ef = if moved {
                    deformation_step(kap, ctx.dt)
                } else {
                    Mat3::identity()
                };
                let key = if common { 0 } else { particle as u64 };
                let mut rng = stream(seed, DOMAIN_STEP, key, ctx.step);
                *s = e.step(&ef, moved, ctx.dt, &k, &mut rng);
                if !s.iter().all(|x| x.is_finite()) {
                    return Err(MicroError::NonFinite {
                        model: ModelKind::SlipLink,
                        particle,
                        step: ctx.step,
                        what: "stress",
                    });
                }
                if let Some(c) = coarse_law.filter(|c| c.wi_down > 0.0) {
                    site.calm = if wi <= c.wi_down {
                        site.calm + ctx.dt
                    } else {
                        0.0
                    };
                    if site.calm >= c.settle
                        && let Some(a) = policy::downgrade(&c.law, s)
                    {
                        // Downgrade: the stand-in starts from the chains' stress; the
                        // chains wait, as they are, for the next upgrade.
                        site.a = a;
                        site.calm = 0.0;
                    }
                }
                Ok(())
            })
    }

    fn eta0(&self) -> Real {
        self.params.eta0()
    }

    fn relaxation_times(&self) -> RelaxationTimes {
        self.params.relaxation_times()
    }

    fn stress(&self, sigma: &mut [Mat3]) {
        for ((s, e), c) in sigma.iter_mut().zip(&self.ens).zip(&self.sites) {
            *s = match &self.coarse_law {
                Some(p) if !c.a.is_empty() => p.law.stress(&c.a),
                _ => e.raw_stress() - Mat3::identity() * self.consts.sigma_eq,
            };
        }
    }

    fn diagnostics(&self, out: &mut [Diagnostics]) {
        let mut marks = self.marks.lock().expect("marks lock");
        let np = self.params.chains as Real;
        for (((d, e), mark), c) in out
            .iter_mut()
            .zip(&self.ens)
            .zip(marks.iter_mut())
            .zip(&self.sites)
        {
            let mut ns = [0.0; NS_BINS];
            let (z, w, send, l) = e.observe(&mut ns);
            if let (Some(p), false) = (&self.coarse_law, c.a.is_empty()) {
                // The stand-in carries it: equilibrium chain statistics, W from σ(p).
                let g0 = neutral::modulus(&self.consts);
                let a = Mat3::identity() + p.law.stress(&c.a) / g0;
                *d = Diagnostics {
                    z_mean: z,
                    w: crate::math::sym_to_array(&(a * (w.trace() / 3.0))),
                    s_head: send,
                    contour: l,
                    hooking_rate: 0.0,
                    n_s: ns,
                    coarse: 1.0,
                };
                continue;
            }
            let c = e.counters();
            let dt = c.time - mark.time;
            let rate = if dt > 0.0 {
                (c.hooks_survived - mark.hooks) as Real / (np * dt)
            } else {
                0.0
            };
            *mark = Mark {
                hooks: c.hooks_survived,
                time: c.time,
            };
            *d = Diagnostics {
                z_mean: z,
                w: crate::math::sym_to_array(&w),
                s_head: send,
                contour: l,
                hooking_rate: rate,
                n_s: ns,
                coarse: 0.0,
            };
        }
    }

    fn export_state(&self) -> ModelState {
        ModelState {
            model: ModelKind::SlipLink,
            first: self.first,
            count: self.ens.len(),
            payload: StatePayload::Native(self.encode()),
        }
    }

    fn export_neutral(&self) -> ModelState {
        ModelState {
            model: ModelKind::SlipLink,
            first: self.first,
            count: self.ens.len(),
            payload: StatePayload::Neutral {
                modulus: neutral::modulus(&self.consts),
                conformation: self
                    .ens
                    .par_iter()
                    .zip(self.sites.par_iter())
                    .map(|(e, c)| {
                        crate::math::sym_to_array(&match &self.coarse_law {
                            Some(p) if !c.a.is_empty() => {
                                Mat3::identity()
                                    + p.law.stress(&c.a) / neutral::modulus(&self.consts)
                            }
                            _ => neutral::conformation(e, &self.consts),
                        })
                    })
                    .collect(),
            },
        }
    }

    fn import_state(&mut self, state: &ModelState) -> Result<(), MicroError> {
        if state.first != self.first || state.count != self.ens.len() {
            return Err(MicroError::Import(format!(
                "state holds particles {}..{}, model holds {}..{}",
                state.first,
                state.first + state.count,
                self.first,
                self.first + self.ens.len()
            )));
        }
        let mut marks = None;
        match (&state.payload, state.model) {
            (StatePayload::Native(bytes), ModelKind::SlipLink) => {
                let d = self.decode(bytes)?;
                if d.ens.len() != self.ens.len() {
                    return Err(MicroError::Import(format!(
                        "state holds {} ensembles for {} particles",
                        d.ens.len(),
                        state.count
                    )));
                }
                self.ens = d.ens;
                self.sites = d.sites;
                marks = Some(d.marks);
            }
            (StatePayload::None, _) => {
                self.ens = Self::initial(&self.params, self.first, self.ens.len(), self.seed);
                self.sites = self.initial_sites(self.ens.len());
            }
            (StatePayload::Conformation(a), _) if a.len() == self.ens.len() => {
                self.sites.iter_mut().for_each(|c| *c = Site::chains());
                for (i, (e, t)) in self.ens.iter_mut().zip(a).enumerate() {
                    let m = crate::math::sym_from_array(t);
                    let eig = m.symmetric_eigen();
                    if eig.eigenvalues.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
                        return Err(MicroError::Import(format!(
                            "conformation of particle {} is not positive definite",
                            self.first + i
                        )));
                    }
                    let sq = eig.eigenvectors
                        * Mat3::from_diagonal(&eig.eigenvalues.map(|l| l.sqrt()))
                        * eig.eigenvectors.transpose();
                    e.deform(&sq);
                }
            }
            (
                StatePayload::Neutral {
                    modulus,
                    conformation: a,
                },
                _,
            ) if a.len() == self.ens.len() => {
                self.sites.iter_mut().for_each(|c| *c = Site::chains());
                let (first, k, g) = (self.first, self.consts, *modulus);
                self.ens
                    .par_iter_mut()
                    .zip(a.par_iter())
                    .enumerate()
                    .try_for_each(|(i, (e, t))| {
                        let excess = (crate::math::sym_from_array(t) - Mat3::identity()) * g;
                        neutral::impose(e, &excess, &k)
                            .map(|_| ())
                            .map_err(|m| MicroError::Import(format!("particle {}: {m}", first + i)))
                    })?;
            }
            _ => {
                return Err(MicroError::Import(format!(
                    "slip-link cannot start from a {} state of this shape",
                    state.model
                )));
            }
        }
        *self.marks.lock().expect("marks lock") = marks.unwrap_or_else(|| {
            self.ens
                .iter()
                .map(|e| Mark {
                    hooks: e.counters().hooks_survived,
                    time: e.counters().time,
                })
                .collect()
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests;
