//! A run's step loop: advance, outputs, status, the end of the run and its summary.

use super::*;

impl Run {
    /// Record `event` in events.jsonl at the run's current step and time.
    pub(super) fn event(&mut self, event: events::Event) {
        let rec = events::Record {
            wall_s: self.log.elapsed(),
            step: self.solver.step,
            time: self.solver.time,
            event,
        };
        self.log.record(&rec);
    }

    /// Record which coupling is in place (a `micro` event; run.log says it in the line
    /// of the start, swap, resize or rollback).
    pub(super) fn micro_event(&mut self) {
        let description = self.coupling.describe();
        let workers: Vec<(usize, u32)> = self
            .coupling
            .workers()
            .iter()
            .map(|w| (w.index, w.pid))
            .collect();
        let backend = if workers.is_empty() {
            "in-process"
        } else {
            "iceoryx2"
        };
        self.event(events::Event::Micro {
            model: self.coupling.model().to_string(),
            backend: backend.into(),
            workers,
            description,
        });
    }

    pub(super) fn backend(&self) -> Backend {
        Backend::from_flags(self.workers_flag, self.external_flag, self.params.kind())
    }

    pub(super) fn derived(&mut self) -> Result<crate::analysis::Derived, Failure> {
        self.coupling
            .diagnostics(&mut self.diag)
            .map_err(coupling_failure)?;
        Ok(crate::analysis::derive(
            &self.solver,
            &self.diag,
            self.tau_d,
            self.solver.params.force.x,
        ))
    }

    /// One step with its outputs.
    pub(super) fn advance(&mut self) -> Result<(), Failure> {
        let info = match self.solver.step(self.coupling.as_mut()) {
            Ok(i) => i,
            Err(SolverError::Coupling {
                cause: CouplingError::WorkerLost(m),
                step,
            }) => return Err(Failure::Lost(Some(step), m)),
            Err(e) => {
                // The particles as they were when the step failed, for ParaView: where the
                // clusters, strings or escaped particles are.
                let path = self.out.join("failed.vtu");
                let snapshot = match write_failed_vtu(&self.solver, &path) {
                    Ok(()) => format!("; the particles at the failure: {}", path.display()),
                    Err(w) => format!("; failed.vtu not written: {w:#}"),
                };
                let line = format!("stopped: {e}{snapshot}");
                return Err(Failure::Fatal(
                    line,
                    anyhow::Error::new(e)
                        .context(format!("run {} stopped{snapshot}", self.cfg.name())),
                ));
            }
        };
        let nf = self.solver.fluid_count();
        self.acc.dmax = self.acc.dmax.max(info.density_max);
        self.acc.dsq += info.density_rms * info.density_rms;
        self.acc.dmax_mean = self.acc.dmax_mean.max(info.density_max_from_mean);
        self.acc.dsq_mean += info.density_rms_from_mean * info.density_rms_from_mean;
        self.acc.mean_drift = self.acc.mean_drift.max((info.density_mean - 1.0).abs());
        self.acc.fallbacks += info.fallbacks as u64;
        self.acc.min_distance = self.acc.min_distance.min(info.min_distance);
        let solver = &self.solver;
        if solver.step.is_multiple_of(self.every) || solver.step == self.steps {
            self.acc.momentum.push((
                solver.time,
                solver.mass * solver.v.iter().map(|u| u.x).sum::<Real>(),
            ));
            let (v, y) = centreline_mean(solver);
            let q =
                profiles::flow_rate((0..nf).map(|i| solver.volume(i)), &solver.v, solver.geom.lx);
            self.acc.centre.push((solver.time, v, y, q));
        }
        let interval = self.cfg.raw.time.output_interval;
        let dt = self.cfg.dt;
        let t_out = Instant::now();
        if self.solver.time >= self.acc.next_out - 0.5 * dt || self.solver.step == self.steps {
            let derived = self.derived()?;
            self.write_output(&derived)?;
            self.log_output_row(&derived);
            self.record_forces();
            self.note_policy();
            while self.acc.next_out <= self.solver.time + 0.5 * dt {
                self.acc.next_out += interval;
            }
        }
        if self
            .acc
            .analysis
            .as_ref()
            .is_some_and(|a| a.due(self.solver.time, dt))
        {
            let derived = self.derived()?;
            let solver = &self.solver;
            let q =
                profiles::flow_rate((0..nf).map(|i| solver.volume(i)), &solver.v, solver.geom.lx);
            if let Some(a) = self.acc.analysis.as_mut() {
                a.sample(solver, &derived, q);
            }
            self.record_forces();
        }
        self.output_seconds += t_out.elapsed().as_secs_f64();
        self.progress
            .update(self.solver.step, self.solver.time, &mut self.log);
        Ok(())
    }

    /// The force on each body now (once per time).
    fn record_forces(&mut self) {
        let t = self.solver.time;
        if self.acc.forces.last().is_some_and(|(last, _)| *last == t) {
            return;
        }
        let f = self.solver.body_forces();
        self.acc.forces.push((t, f));
        if self.solver.params.drive.is_some() {
            self.acc.drive.push((t, self.solver.params.force.x));
        }
    }

    /// One row of run.log's table of global quantities at an output time.
    pub(super) fn log_output_row(&mut self, d: &crate::analysis::Derived) {
        let s = &self.solver;
        let nf = s.fluid_count();
        let q = profiles::flow_rate((0..nf).map(|i| s.volume(i)), &s.v, s.geom.lx);
        let dmax = s.rho.iter().map(|r| (r - 1.0).abs()).fold(0.0, Real::max);
        let wi = crate::analysis::FIELDS
            .iter()
            .position(|f| *f == "wi_s")
            .map_or(0.0, |k| d.f.iter().map(|f| f[k]).fold(0.0, Real::max));
        let ke = 0.5 * s.mass * s.v.iter().map(|v| v.norm_squared()).sum::<Real>();
        self.log.line(&format!(
            "output: t = {:10.3} τe   Q = {q:11.4e} b²/τe   max |ρ−1| = {dmax:9.3e}   max Wi(s) = {wi:8.3}   E_kin = {ke:11.4e} ρ0 b⁴/τe²",
            s.time
        ));
    }

    /// This session's timing so far.
    pub(super) fn timing(&self) -> summary::Timing {
        let sph = self.solver.times;
        let session = self.session_start.elapsed().as_secs_f64();
        let known = sph.sph() + sph.micro + self.output_seconds + self.checkpoint_seconds;
        summary::Timing {
            startup_seconds: (self.log.elapsed() - session).max(0.0),
            session_seconds: session,
            sph,
            sph_seconds: sph.sph(),
            micro_seconds: sph.micro,
            output_seconds: self.output_seconds,
            checkpoint_seconds: self.checkpoint_seconds,
            other_seconds: session - known,
        }
    }

    pub(super) fn wall_seconds(&self) -> Real {
        self.acc.wall_seconds + self.session_start.elapsed().as_secs_f64()
    }

    pub(super) fn write_status(&mut self, state: &str) {
        let st = Status {
            state: state.to_string(),
            scene: self.cfg.name().to_string(),
            macro_pid: std::process::id(),
            session: self.session.to_string(),
            prefix: self.prefix.clone(),
            step: self.solver.step,
            steps: self.steps,
            time: self.solver.time,
            end: self.cfg.raw.time.end,
            wall_seconds: self.wall_seconds(),
            eta_seconds: self.progress.eta(self.solver.step),
            model: self.params.kind().to_string(),
            epoch: self.epoch,
            coupling: self.coupling.describe(),
            workers: self
                .coupling
                .workers()
                .into_iter()
                .map(|w| WorkerStatus {
                    index: w.index,
                    pid: w.pid,
                    first: w.first,
                    count: w.count,
                })
                .collect(),
            last_checkpoint: self.last_ckpt.as_ref().map(|m| CheckpointStatus {
                step: m.step,
                epoch: m.epoch,
                time: m.time,
                dir: m.dir.display().to_string(),
                written: m.written,
            }),
            recoveries: self.recoveries,
            message: self.message.clone(),
            failure: self.failure.clone(),
            updated: crate::run::status::unix_now(),
        };
        if let Err(e) = st.write(&self.out) {
            self.log.line(&format!("cannot write status.json: {e}"));
        }
        self.last_status = Instant::now();
    }

    pub(super) fn note(&mut self, msg: String) {
        self.log.line(&msg);
        self.message = Some(msg);
    }

    /// Under a per-particle policy: the share of particles the coarse stand-in carries,
    /// recorded and logged at an output time.
    pub(super) fn note_policy(&mut self) {
        let policy = matches!(&self.params, ModelParams::SlipLink(p) if p.policy.is_some());
        if !policy {
            return;
        }
        let n = self.diag.len().max(1);
        let coarse = self.diag.iter().filter(|d| d.coarse > 0.5).count();
        self.acc
            .coarse
            .push((self.solver.time, coarse as Real / n as Real));
        self.log.line(&format!(
            "policy: t = {:.1} τe, {} of {} particles carry chains ({:.1} %)",
            self.solver.time,
            n - coarse,
            n,
            100.0 * (n - coarse) as Real / n as Real
        ));
    }

    pub(super) fn log_coupling_notes(&mut self) {
        for n in self.coupling.notes() {
            self.note(n);
        }
    }

    pub(super) fn stop(&mut self, line: String, e: anyhow::Error) -> anyhow::Error {
        self.progress.finish();
        self.log.line(&line);
        self.message = Some(line);
        let v = crate::failure::classify(&e);
        self.failure = Some(status::FailureStatus {
            class: v.class.name().to_string(),
            detector: v.detector.to_string(),
            step: v.step,
        });
        self.event(events::Event::Stopped {
            class: v.class.name().to_string(),
            message: self.message.clone().unwrap_or_default(),
        });
        self.write_status("failed");
        self.coupling.shutdown().ok();
        e
    }

    pub(super) fn interrupted(&mut self, sig: i32) -> anyhow::Error {
        self.progress.finish();
        let name = crate::signals::name(sig);
        self.log.line(&format!(
            "{name} at step {} (t = {:.4} τe): writing a final checkpoint",
            self.solver.step, self.solver.time
        ));
        let saved = match self.checkpoint(&format!("on {name}")) {
            Ok(()) => format!("checkpoint at step {} written", self.solver.step),
            Err(Failure::Lost(_, Lost { message: m, .. }) | Failure::Fatal(m, _)) => format!(
                "the final checkpoint failed ({m}); the last one is {}",
                self.last_ckpt
                    .as_ref()
                    .map_or("none".into(), |c| format!("at step {}", c.step))
            ),
        };
        let msg = format!(
            "run {} interrupted by {name} at step {} of {} (t = {:.4} τe): {saved}; continue with `mss resume {}`",
            self.cfg.name(),
            self.solver.step,
            self.steps,
            self.solver.time,
            self.out.display()
        );
        self.log.line(&msg);
        self.message = Some(msg.clone());
        self.event(events::Event::Interrupted {
            signal: name.to_string(),
        });
        self.write_status("interrupted");
        self.coupling.shutdown().ok();
        Interrupted {
            signal: sig,
            message: msg,
        }
        .into()
    }

    /// The loop: step boundaries until the end time.
    pub(super) fn go(mut self) -> anyhow::Result<Summary> {
        self.write_status("running");
        while self.solver.step < self.steps {
            if let Some(sig) = crate::signals::requested() {
                return Err(self.interrupted(sig));
            }
            let r = self
                .commands()
                .and_then(|()| self.scheduled_swaps())
                .and_then(|()| self.advance())
                .and_then(|()| {
                    if self.solver.step < self.steps && self.checkpoint_due() {
                        self.checkpoint("scheduled")
                    } else {
                        Ok(())
                    }
                });
            match r {
                Ok(()) => {}
                Err(Failure::Lost(step, why)) => self.recover(step, why)?,
                Err(Failure::Fatal(line, e)) => return Err(self.stop(line, e)),
            }
            if self.last_status.elapsed() >= Duration::from_secs(1) {
                self.log_coupling_notes();
                self.write_status("running");
            }
        }
        self.finish()
    }

    pub(super) fn finish(mut self) -> anyhow::Result<Summary> {
        self.progress.finish();
        let wall = self.wall_seconds();
        self.coupling.shutdown()?;
        let t_finish = Instant::now();
        let cfg = &self.cfg;
        let out = &self.out;
        let exact = self.exact.as_ref();
        let acc = &self.acc;
        let centre = &acc.centre;
        let solver = &self.solver;
        let nf = solver.fluid_count();
        let dmax = acc.dmax;

        // Centreline series and overshoot.
        let y_c =
            centre.iter().skip(1).map(|c| c.2).sum::<Real>() / (centre.len() - 1).max(1) as Real;
        let mut cl = crate::output::create(&out.join("centreline.csv"))?;
        // `vx_exact` only for a scene with an analytic solution.
        let head = crate::output::units::header(
            if exact.is_some() {
                &["time", "vx", "vx_exact", "flow_rate"][..]
            } else {
                &["time", "vx", "flow_rate"][..]
            }
            .iter()
            .copied(),
        );
        writeln!(cl, "{head}")?;
        for &(t, v, _, q) in centre {
            let ex = exact
                .map(|e| format!("{:.9e},", e.velocity(&[y_c], t)[0]))
                .unwrap_or_default();
            writeln!(cl, "{t:.9e},{v:.9e},{ex}{q:.9e}")?;
        }
        cl.flush()?;
        let overshoot = exact.and_then(|e| {
            let (et, ev) = e.first_peak(y_c, cfg.raw.time.end)?;
            let (st, sv) = first_peak(centre)?;
            Some(Overshoot {
                peak_time: st,
                peak_value: sv,
                exact_peak_time: et,
                exact_peak_value: ev,
                time_error: ((st - et) / et).abs(),
                value_error: ((sv - ev) / ev).abs(),
            })
        });

        let (probes, extremes, flow_avg, samples) = match &acc.analysis {
            Some(a) => {
                let (t, e) = a
                    .write(out)
                    .with_context(|| format!("writing the time averages into {}", out.display()))?;
                (t, e, Some(crate::analysis::mean_se(&a.flow)), a.samples)
            }
            None => (Vec::new(), Vec::new(), None, 0),
        };
        let chains = match &self.params {
            ModelParams::SlipLink(p) => p.chains,
            ModelParams::HookeanDumbbell(p) => p.chains,
            _ => 0,
        };
        let drive_force = super::bodies::drive_mean(cfg, &acc.drive);
        let force_x = drive_force.map_or(cfg.raw.physics.force[0], |(f, _)| f);
        let bodies = super::bodies::write(
            out,
            cfg,
            solver,
            &acc.forces,
            force_x,
            flow_avg.map(|f| f.0),
        )?;
        let body = solver.mass * nf as Real * force_x / cfg.raw.physics.c1;
        let momentum_imbalance = momentum_imbalance(&acc.momentum, solver.time, body);
        let summary = Summary {
            scene: cfg.name().to_string(),
            model: self.coupling.model().to_string(),
            coupling: self.coupling.describe(),
            workers: self.coupling.workers().len(),
            timing: {
                // The centreline series and the time averages written above are outputs.
                let mut t = self.timing();
                let f = t_finish.elapsed().as_secs_f64();
                t.output_seconds += f;
                t.other_seconds -= f;
                t
            },
            steps: solver.step,
            time: solver.time,
            dt: cfg.dt,
            wall_seconds: wall,
            particles: nf,
            wall_particles: solver.geom.wall.len(),
            particle_steps_per_second: (nf as Real * solver.step as Real) / wall,
            density_fluctuation_max: dmax,
            density_fluctuation_rms: (acc.dsq / solver.step.max(1) as Real).sqrt(),
            density_fluctuation_from_mean_max: acc.dmax_mean,
            density_fluctuation_from_mean_rms: (acc.dsq_mean / solver.step.max(1) as Real).sqrt(),
            mean_density_drift_max: acc.mean_drift,
            msph_fallbacks: acc.fallbacks,
            min_particle_distance: acc.min_distance,
            step_limits: cfg.limits,
            eta0_p: solver.eta0_p,
            tau_d: self.tau_d,
            analytic_case: cfg.raw.analysis.analytic.name().to_string(),
            l2_error: exact.map(|_| (acc.l2_num / acc.l2_den).sqrt()),
            l2_error_final: acc.l2_final,
            steady_max_exact: exact.map(|e| e.steady_max()),
            flow_rate: centre.last().map(|c| c.3).unwrap_or(0.0),
            flow_rate_avg: flow_avg,
            average_window: cfg.window(),
            average_samples: samples,
            probes,
            extremes,
            chains_per_particle: chains,
            momentum_imbalance,
            bodies,
            drive_force: cfg
                .raw
                .physics
                .mean_velocity
                .map(|u| super::summary::DriveForce {
                    mean_velocity: u,
                    window: drive_force,
                    last: solver.params.force.x,
                }),
            mean_density: solver.rho.iter().sum::<Real>() / nf as Real,
            chain_steps_per_second: (chains as Real * nf as Real * solver.step as Real) / wall,
            coarse_share: acc.coarse.last().map(|last| {
                let n = acc.coarse.len() as Real;
                (acc.coarse.iter().map(|c| c.1).sum::<Real>() / n, last.1)
            }),
            centreline_max: acc
                .last_line
                .iter()
                .map(|b| b.vx)
                .fold(Real::NEG_INFINITY, Real::max),
            centreline_asymmetry: profiles::asymmetry(&acc.last_line),
            centreline_asymmetry_avg: acc
                .analysis
                .as_ref()
                .and_then(|a| a.mean_vx(0.0))
                .map(|v| profiles::asymmetry_of(&v)),
            overshoot,
            epochs: acc.epochs.clone(),
            recoveries: self.recoveries,
            provenance: Provenance::of(cfg),
        };
        crate::output::write(
            &out.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        if let Some(u) = cfg.raw.units.as_ref().and_then(|u| u.resolve().ok()) {
            let p = &cfg.raw.physics;
            let f = crate::output::si::Factors::new(&u, summary.eta0_p, p.c1, p.c2);
            let reduced = crate::output::si::Reduced {
                time: summary.time,
                dt: summary.dt,
                flow_rate: summary.flow_rate,
                flow_rate_avg: summary.flow_rate_avg,
                centreline_max: summary.centreline_max,
            };
            crate::output::si::write(out, &reduced, &u, &f, centre)?;
            self.log.line(&format!(
                "SI units ({:.4e} m, {:.4e} s, {:.4e} Pa): summary_si.json, centreline_si.csv; Q = {:.4e} m²/s per unit depth, the scene's C1 stands for ρ0 = {:.4e} kg/m³ (the melt's: {:.4e})",
                u.b,
                u.tau_e,
                u.sigma_e,
                summary.flow_rate * f.flow_rate_m2_per_s,
                f.rho0_implied,
                u.rho0
            ));
        }
        if acc.analysis.is_some() && cfg.raw.geometry.kind == GeometryKind::Contraction {
            match crate::output::figures::plot(out, None) {
                Ok(files) => self.log.line(&format!(
                    "{} figures in {}",
                    files.len(),
                    out.join("figures").display()
                )),
                Err(e) => self.log.line(&format!("figures not drawn: {e:#}")),
            }
        }
        self.log.line(&format!(
            "done: {} steps in {wall:.2} s ({:.3} M particle-steps/s), max |ρ−1| = {:.3e}{}",
            solver.step,
            summary.particle_steps_per_second / 1e6,
            dmax,
            summary
                .l2_error
                .map(|e| format!(", l2 error {e:.4}"))
                .unwrap_or_default()
        ));
        for l in summary.timing.table() {
            self.log.line(&l);
        }
        if !cfg.raw.checkpoint.keep_after_finish {
            let dir = out.join("checkpoints");
            if std::fs::remove_dir_all(&dir).is_ok() {
                self.last_ckpt = None;
                self.log.line(&format!(
                    "{} removed: the run is finished (checkpoint.keep-after-finish = true keeps them)",
                    dir.display()
                ));
            }
        }
        self.message = Some("done".into());
        self.event(events::Event::Finished);
        self.write_status("finished");
        Ok(summary)
    }
}

/// Momentum balance: the rate of change of the total x-momentum over the last 10 % of
/// the run (least-squares slope of `momentum`, (t, P_x) samples) relative to the body
/// force on the fluid, `body` = M F/C1 in these units. 0 when the walls carry the whole
/// body force (steady), 1 for free fall; `None` without a body force.
fn momentum_imbalance(momentum: &[(Real, Real)], t_end: Real, body: Real) -> Option<Real> {
    (body != 0.0).then(|| {
        let tail: Vec<(Real, Real)> = momentum
            .iter()
            .copied()
            .filter(|m| m.0 >= 0.9 * t_end)
            .collect();
        let n = tail.len() as Real;
        if n < 2.0 {
            return Real::NAN;
        }
        let (mt, mp) = (
            tail.iter().map(|m| m.0).sum::<Real>() / n,
            tail.iter().map(|m| m.1).sum::<Real>() / n,
        );
        let num: Real = tail.iter().map(|m| (m.0 - mt) * (m.1 - mp)).sum();
        let den: Real = tail.iter().map(|m| (m.0 - mt).powi(2)).sum();
        (num / den) / body
    })
}

/// First maximum of a sampled series that stays a maximum over the next few samples
/// (robust to step-to-step noise), refined by a parabola through its neighbours.
fn first_peak(series: &[(Real, Real, Real, Real)]) -> Option<(Real, Real)> {
    let w = 8;
    let n = series.len();
    let i = (1..n.saturating_sub(w)).find(|&i| {
        let u = series[i].1;
        u >= series[i - 1].1 && (i + 1..=i + w).all(|j| series[j].1 <= u)
    })?;
    let (a, b, c) = (series[i - 1].1, series[i].1, series[i + 1].1);
    let (t0, t1) = (series[i - 1].0, series[i].0);
    let denom = a - 2.0 * b + c;
    if denom.abs() < 1e-300 {
        return Some((series[i].0, b));
    }
    let off = 0.5 * (a - c) / denom;
    Some((series[i].0 + off * (t1 - t0), b - 0.25 * (a - c) * off))
}
