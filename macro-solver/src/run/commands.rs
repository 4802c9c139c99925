//! User commands of a running run (`mss swap`, `mss workers`) and scheduled swaps.

use super::*;

impl Run {
    /// Swap the micro model at this step boundary (a new epoch): the old model's state
    /// goes through a handover directory (native for the same model, else model-neutral)
    /// to the new coupling, then a checkpoint of the new epoch.
    pub(super) fn swap(&mut self, new: ModelParams, why: &str) -> Result<(), Failure> {
        new.validate()
            .map_err(|e| Failure::from(anyhow::anyhow!("swap to {}: {e}", new.kind())))?;
        // The way back, should the new model fail to start.
        self.checkpoint("before the swap")?;
        let (step, old_epoch) = (self.solver.step, self.epoch);
        let same = new == self.params;
        let old_kind = self.params.kind();
        let (dir, _) = checkpoint::write_set(
            &self.out,
            self.coupling.as_mut(),
            StatePlace::Handover,
            step,
            old_epoch,
            !same,
            |_, _| Ok(()),
        )
        .map_err(write_failure)?;
        let side = self.coupling.macro_side();
        self.coupling.shutdown().ok();
        let epoch = old_epoch + 1;
        let file = self.out.join(protocol::model_file_name(epoch));
        std::fs::write(
            &file,
            serde_json::to_string_pretty(&new).expect("serializes"),
        )
        .with_context(|| format!("{}: cannot write", file.display()))?;
        let backend = Backend::from_flags(self.workers_flag, self.external_flag, new.kind());
        let built = self.build(
            &new,
            &backend,
            epoch,
            Some(Restore {
                place: StatePlace::Handover,
                step,
                epoch: old_epoch,
            }),
        );
        let _ = std::fs::remove_dir_all(&dir);
        let coupling = match built {
            Ok(c) => c,
            Err(e) => {
                // Back to the old model from the checkpoint just written.
                let backend = self.backend();
                self.coupling = self
                    .build(
                        &self.params,
                        &backend,
                        old_epoch,
                        Some(Restore {
                            place: StatePlace::Checkpoint,
                            step,
                            epoch: old_epoch,
                        }),
                    )
                    .context("restarting the old model after a failed swap")?;
                self.carry(&side)?;
                return Err(Failure::from(e.context(format!(
                    "swap from {old_kind} to {} at step {step} failed; the run goes on with {old_kind}",
                    new.kind()
                ))));
            }
        };
        self.coupling = coupling;
        self.carry(&side)?;
        self.log_coupling_notes();
        self.params = new;
        self.epoch = epoch;
        self.solver.eta0_p = self.coupling.eta0();
        self.tau_d = self.coupling.relaxation_times().tau_d;
        self.acc.epochs.push(EpochRecord {
            epoch,
            step,
            time: self.solver.time,
            model: self.params.kind().to_string(),
        });
        let state = if same { "native" } else { "model-neutral" };
        self.note(format!(
            "swap ({why}) at step {step} (t = {:.4} τe): {old_kind} → {} ({state} state), epoch {epoch}; micro: {}",
            self.solver.time,
            self.params.kind(),
            self.coupling.describe()
        ));
        self.event(events::Event::Swap {
            reason: why.to_string(),
            from: old_kind.to_string(),
            to: self.params.kind().to_string(),
            state: state.into(),
            epoch,
        });
        self.micro_event();
        self.checkpoint("after the swap")
    }

    /// Resize the pool at this step boundary: checkpoint, then a pool of `n` workers (0:
    /// in-process) that starts from it.
    pub(super) fn resize(&mut self, n: usize) -> Result<(), Failure> {
        self.checkpoint("before the resize")?;
        let (step, epoch) = (self.solver.step, self.epoch);
        let (old_w, old_e) = (self.workers_flag, self.external_flag);
        let side = self.coupling.macro_side();
        self.coupling.shutdown().ok();
        self.workers_flag = Some(n);
        self.external_flag = None;
        let restore = Some(Restore {
            place: StatePlace::Checkpoint,
            step,
            epoch,
        });
        match self.build(&self.params, &self.backend(), epoch, restore) {
            Ok(c) => {
                self.coupling = c;
                self.carry(&side)?;
            }
            Err(e) => {
                self.workers_flag = old_w;
                self.external_flag = old_e;
                self.coupling = self
                    .build(&self.params, &self.backend(), epoch, restore)
                    .context("restarting the old pool after a failed resize")?;
                self.carry(&side)?;
                return Err(Failure::from(
                    e.context(format!("resize to {n} workers at step {step} failed")),
                ));
            }
        }
        self.log_coupling_notes();
        self.note(format!(
            "pool resized at step {step} (t = {:.4} τe): {}",
            self.solver.time,
            self.coupling.describe()
        ));
        self.event(events::Event::Resized { workers: n });
        self.micro_event();
        self.write_status("running");
        Ok(())
    }

    /// Apply the user commands that came since the last step.
    pub(super) fn commands(&mut self) -> Result<(), Failure> {
        loop {
            let Some(req) = self.commands.as_ref().and_then(|c| c.poll()) else {
                return Ok(());
            };
            let step = self.solver.step;
            // A bare `rolie-poly` stands in for the running slip-link melt, else the
            // config's.
            let melt = [&self.params, &self.cfg.raw.model]
                .into_iter()
                .find(|m| m.kind() == micro_pool::ModelKind::SlipLink);
            let parsed = crate::run::control::parse(&req.msg, self.session, &self.out, melt);
            let result = match parsed {
                Err(why) => Err(why),
                Ok(Command::Workers(n)) => {
                    let now = self.coupling.workers().len();
                    if n == now && self.external_flag.is_none() {
                        Ok(format!("the run has {n} workers already"))
                    } else {
                        match self.resize(n) {
                            Ok(()) => Ok(format!("{n} workers from step {step}")),
                            Err(Failure::Fatal(line, _)) => Err(line),
                            Err(lost) => {
                                req.reply(CommandReply::new(
                                    false,
                                    step,
                                    self.epoch,
                                    now as u32,
                                    "a worker was lost during the resize; the run rolls back",
                                ));
                                return Err(lost);
                            }
                        }
                    }
                }
                Ok(Command::Swap(p)) => {
                    let kind = p.kind();
                    match self.swap(*p, "command") {
                        Ok(()) => Ok(format!(
                            "swapped to {kind} at step {step}, epoch {}",
                            self.epoch
                        )),
                        Err(Failure::Fatal(line, _)) => Err(line),
                        Err(lost) => {
                            req.reply(CommandReply::new(
                                false,
                                step,
                                self.epoch,
                                self.coupling.workers().len() as u32,
                                "a worker was lost during the swap; the run rolls back",
                            ));
                            return Err(lost);
                        }
                    }
                }
            };
            let workers = self.coupling.workers().len() as u32;
            match result {
                Ok(text) => {
                    self.note(format!("command done: {text}"));
                    self.event(events::Event::Command {
                        ok: true,
                        text: text.clone(),
                    });
                    req.reply(CommandReply::new(true, step, self.epoch, workers, &text));
                }
                Err(why) => {
                    self.note(format!("command refused: {why}"));
                    self.event(events::Event::Command {
                        ok: false,
                        text: why.clone(),
                    });
                    req.reply(CommandReply::new(false, step, self.epoch, workers, &why));
                }
            }
        }
    }

    /// The swaps of the config that are due at this step boundary.
    pub(super) fn scheduled_swaps(&mut self) -> Result<(), Failure> {
        while let Some(sw) = self.cfg.swaps.get(self.acc.swaps_done).cloned() {
            if self.solver.time < sw.at - 0.5 * self.cfg.dt {
                break;
            }
            self.acc.swaps_done += 1;
            match self.swap(sw.model, &format!("scheduled at t = {}", sw.at)) {
                Ok(()) => {}
                Err(Failure::Fatal(line, e)) => {
                    return Err(Failure::Fatal(
                        format!("stopped: scheduled {line}"),
                        e.context(format!("run {} stopped", self.cfg.name())),
                    ));
                }
                Err(lost) => return Err(lost),
            }
        }
        Ok(())
    }
}
