//! One coupled step over shared memory: κ out, σ(p) of every range back, every reply's
//! header checked.

use super::*;
use protocol::codec;

impl IceoryxPool {
    /// Block until `done` says so, watching the workers; `step` names the step in errors.
    pub(super) fn wait_until(
        &mut self,
        step: u64,
        what: &str,
        mut done: impl FnMut(&mut Self) -> Result<bool, CouplingError>,
    ) -> Result<(), CouplingError> {
        let start = Instant::now();
        let every = self.step_timeout.div_f64(2.0).min(WAIT_REPORT);
        let mut next_report = every;
        loop {
            self.worker_msgs(step)?;
            if done(self)? {
                return Ok(());
            }
            let mut dead = false;
            handle_wait(
                &self.node,
                ipc::wait_events(&self.wake_me, TICK, |e| dead |= e.id == EVENT_DEAD),
            )?;
            if done(self)? {
                return Ok(());
            }
            if dead {
                self.last_node_check = Instant::now() - NODE_CHECK;
            }
            if dead || start.elapsed() >= TICK {
                self.check_children(Some(step))?;
            }
            let waited = start.elapsed();
            if waited >= next_report && waited <= self.step_timeout {
                next_report += every;
                crate::coupling::report_wait(&format!(
                    "step {step}: waiting {:.0} s for the {what} of {} (coupling.step-timeout = {:.0} s)",
                    waited.as_secs_f64(),
                    self.missing().join(", "),
                    self.step_timeout.as_secs_f64()
                ));
            }
            if waited > self.step_timeout {
                let missing = self.missing();
                let who = (0..self.slots.len())
                    .filter(|&i| !self.received[i])
                    .map(|i| (i, self.slots[i].info(i).pid))
                    .collect();
                let msg = format!(
                    "no {what} for step {step} from {} within {:.0} s",
                    missing.join(", "),
                    self.step_timeout.as_secs_f64()
                );
                return Err(self.lost(LostHow::Timeout, who, msg));
            }
        }
    }

    /// The workers whose reply to the current step has not come.
    fn missing(&self) -> Vec<String> {
        (0..self.slots.len())
            .filter(|&i| !self.received[i])
            .map(|i| self.slots[i].info(i).to_string())
            .collect()
    }

    pub(super) fn check_reply(
        &self,
        h: &StepHeader,
        len: usize,
        step: u64,
        what: &str,
    ) -> Result<usize, String> {
        let i = h.worker as usize;
        let expected = self.slots.get(i).map(|s| (s.first as u64, s.count as u64));
        let ok = h.run_id == self.run.0
            && h.step == step
            && h.epoch == self.epoch
            && expected == Some((h.first, h.count))
            && len as u64 == h.count
            && h.dim == 3
            && !self.received[i];
        if ok {
            return Ok(i);
        }
        let (ef, ec) = expected.unwrap_or((0, 0));
        Err(format!(
            "{what} from worker {i} for run {:016x} step {} epoch {} particles {}..{} (slice {len}{}); expected run {} step {step} epoch {} particles {ef}..{}",
            h.run_id,
            h.step,
            h.epoch,
            h.first,
            h.first + h.count,
            if i < self.received.len() && self.received[i] {
                ", a second reply"
            } else {
                ""
            },
            self.run,
            self.epoch,
            ef + ec
        ))
    }

    /// The header of the κ sample of step `ctx`.
    pub(super) fn kappa_header(&self, ctx: &StepCtx, dim: usize) -> StepHeader {
        StepHeader {
            run_id: self.run.0,
            step: ctx.step,
            time: ctx.time,
            dt: ctx.dt,
            seed: ctx.seed,
            first: 0,
            count: self.particles as u64,
            compute_ns: 0,
            epoch: self.epoch,
            worker: StepHeader::FROM_MACRO,
            dim: dim as u32,
            reserved: 0,
        }
    }

    pub(super) fn check_lengths(&self, kappa: usize, sigma: usize) -> Result<(), CouplingError> {
        let n = self.particles;
        if kappa != n || sigma != n {
            return Err(err(format!(
                "the pool holds {n} particles but got κ for {kappa} and room for {sigma} stresses",
            )));
        }
        Ok(())
    }

    /// Loan κ of every particle, write it, send it and wake the workers.
    pub(super) fn send_kappa(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma_len: usize,
    ) -> Result<(), CouplingError> {
        self.ensure_usable()?;
        self.check_lengths(kappa.len(), sigma_len)?;
        // A loan the solver took but did not send (its step failed) is given back.
        self.kappa_loan = None;
        check_kappa(self.params.kind(), ctx.step, kappa)?;
        let dim = if codec::is_planar(kappa) { 2 } else { 3 };
        let mut sample = self
            .kappa_pub
            .loan_slice_uninit(self.particles * dim * dim)
            .map_err(iox("loan κ"))?;
        *sample.user_header_mut() = self.kappa_header(ctx, dim);
        codec::write_kappa(sample.payload_mut(), kappa, dim);
        // SAFETY: codec::write_kappa initialised every element of the loaned slice.
        self.send_written(ctx, unsafe { sample.assume_init() })
    }

    /// Send the κ sample the solver wrote through `kappa_wire` and wake the workers.
    pub(super) fn send_wired(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma_len: usize,
    ) -> Result<(), CouplingError> {
        self.ensure_usable()?;
        self.check_lengths(kappa.len(), sigma_len)?;
        let Some(mut sample) = self.kappa_loan.take() else {
            return Err(err(format!(
                "step {}: the solver sent κ written in place without a loaned κ sample",
                ctx.step
            )));
        };
        check_kappa(self.params.kind(), ctx.step, kappa)?;
        debug_assert!(codec::is_planar(kappa), "κ written in place must be planar");
        *sample.user_header_mut() = self.kappa_header(ctx, 2);
        // SAFETY: the caller of `step_overlapped_wired` wrote every element (its contract).
        self.send_written(ctx, unsafe { sample.assume_init() })
    }

    pub(super) fn send_written(
        &mut self,
        ctx: &StepCtx,
        sample: iceoryx2::sample_mut::SampleMut<Ipc, [KappaWord], StepHeader>,
    ) -> Result<(), CouplingError> {
        let delivered = sample.send().map_err(iox("send κ"))?;
        if delivered < self.slots.len() {
            let msg = format!(
                "κ of step {} reached {delivered} of {} workers",
                ctx.step,
                self.slots.len()
            );
            return Err(self.lost(LostHow::Undelivered, Vec::new(), msg));
        }
        self.wake_workers.notify().map_err(iox("notify workers"))?;
        Ok(())
    }

    /// One exchange: send κ (`wired`: the sample the solver wrote through `kappa_wire`,
    /// otherwise copied from `kappa`), run the overlapped macro work, collect σ(p), keep
    /// the timings.
    pub(super) fn exchange(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
        wired: bool,
    ) -> Result<(), CouplingError> {
        let t0 = Instant::now();
        if wired {
            self.send_wired(ctx, kappa, sigma.len())?;
        } else {
            self.send_kappa(ctx, kappa, sigma.len())?;
        }
        let t1 = Instant::now();
        overlap();
        let overlapped = t1.elapsed();
        let max_compute = self.collect_sigma(ctx.step, sigma)?;
        self.timing = StepTiming {
            round_trip: t0.elapsed(),
            overlapped,
            max_compute,
        };
        Ok(())
    }

    /// Wait for σ(p) of `step` from every worker and copy it into `sigma`; returns the
    /// slowest worker's compute time.
    pub(super) fn collect_sigma(
        &mut self,
        step: u64,
        sigma: &mut [Mat3],
    ) -> Result<Duration, CouplingError> {
        self.received.iter_mut().for_each(|r| *r = false);
        let mut max_compute = 0u64;
        self.wait_until(step, "σ(p)", |pool| {
            while let Some(s) = pool.sigma_sub.receive().map_err(iox("receive σ"))? {
                let h = *s.user_header();
                let payload = s.payload();
                let i = match pool.check_reply(&h, payload.len(), step, "σ(p)") {
                    Ok(i) => i,
                    Err(msg) => return Err(pool.fail(msg)),
                };
                let first = h.first as usize;
                codec::read_stress(payload, &mut sigma[first..first + payload.len()]);
                pool.received[i] = true;
                max_compute = max_compute.max(h.compute_ns);
            }
            Ok(pool.received.iter().all(|r| *r))
        })?;
        Ok(Duration::from_nanos(max_compute))
    }
}
