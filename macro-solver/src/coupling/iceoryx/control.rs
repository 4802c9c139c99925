//! The control channel and the workers' health: control messages and their acks,
//! dead or failed workers, shutdown.

use super::*;

impl IceoryxPool {
    pub(super) fn send_control(&self, msg: ControlMsg) -> Result<(), CouplingError> {
        self.control_pub
            .send_copy(msg)
            .map_err(iox("send control message"))?;
        self.wake_workers.notify().map_err(iox("notify workers"))?;
        Ok(())
    }

    pub(super) fn reject(&self, tag: u64, reason: RejectReason) -> Result<(), CouplingError> {
        let mut m = ControlMsg::new(self.run, ControlKind::Reject, tag);
        m.reason = reason as u32;
        self.send_control(m)
    }

    /// A spawned worker that exited, or a worker whose node is dead, ends the run.
    pub(super) fn check_children(&mut self, step: Option<u64>) -> Result<(), CouplingError> {
        let at = step.map_or("before the first step".to_string(), |s| {
            format!("at step {s}")
        });
        for i in 0..self.slots.len() {
            let status = match self.slots[i].child.as_mut() {
                Some(c) => c.try_wait().map_err(|e| err(format!("waitpid: {e}")))?,
                None => None,
            };
            if let Some(status) = status {
                let slot = &mut self.slots[i];
                slot.child = None; // reaped
                let log = slot.log.as_deref().map(log_tail).unwrap_or_default();
                let info = WorkerInfo {
                    external: false,
                    ..slot.info(i)
                };
                ipc::cleanup_dead_nodes(&self.node);
                let msg = format!("{info} {} {at}; {log}", describe_status(status));
                return Err(self.lost(how_ended(status), vec![(i, info.pid)], msg));
            }
        }
        if self.last_node_check.elapsed() >= NODE_CHECK {
            self.last_node_check = Instant::now();
            for i in 0..self.slots.len() {
                let s = &self.slots[i];
                if !s.registered {
                    continue;
                }
                let state = ipc::liveness(&self.config, s.node);
                if state != Liveness::Alive {
                    let info = s.info(i);
                    if let Some(mut child) = self.slots[i].child.take() {
                        // The node outlives the process by a moment at most: reap it and
                        // report how it ended, as the waitpid path above does.
                        let status = child.wait().map_err(|e| err(format!("waitpid: {e}")))?;
                        let log = self.slots[i]
                            .log
                            .as_deref()
                            .map(log_tail)
                            .unwrap_or_default();
                        let msg = format!("{info} {} {at}; {log}", describe_status(status));
                        return Err(self.lost(how_ended(status), vec![(i, info.pid)], msg));
                    }
                    let what = if state == Liveness::Dead {
                        "died"
                    } else {
                        "left the run"
                    };
                    let msg = format!("{info} {what} {at} (its iceoryx2 node is {state:?})");
                    return Err(self.lost(LostHow::NodeGone, vec![(i, info.pid)], msg));
                }
            }
        }
        Ok(())
    }

    pub(super) fn fail(&mut self, msg: String) -> CouplingError {
        self.failed = Some(msg.clone());
        err(msg)
    }

    /// A worker's own error (its Error message, with the code it sent).
    pub(super) fn fail_worker(&mut self, code: ErrorCode, message: String) -> CouplingError {
        self.failed = Some(message.clone());
        CouplingError::Worker { code, message }
    }

    /// A worker is gone: the pool is unusable, but fresh workers can take over.
    pub(super) fn lost(
        &mut self,
        how: LostHow,
        workers: Vec<(usize, u32)>,
        message: String,
    ) -> CouplingError {
        self.failed = Some(message.clone());
        CouplingError::WorkerLost(Lost {
            how,
            workers,
            message,
        })
    }

    pub(super) fn worker_msgs(&mut self, step: u64) -> Result<(), CouplingError> {
        while let Some(s) = self
            .msg_sub
            .receive()
            .map_err(iox("receive worker message"))?
        {
            let m = *s.payload();
            drop(s);
            if m.run_id != self.run.0 {
                continue;
            }
            match WorkerMsgKind::from_code(m.kind) {
                Some(WorkerMsgKind::Error) => {
                    let who = self
                        .slots
                        .iter()
                        .position(|s| s.tag == m.tag)
                        .map_or(format!("worker pid {}", m.pid), |i| {
                            self.slots[i].info(i).to_string()
                        });
                    return Err(self.fail_worker(
                        m.error_code(),
                        format!("{who} failed at step {step}: {}", m.text()),
                    ));
                }
                Some(WorkerMsgKind::Register) => self.refuse_late(&m)?,
                _ => {}
            }
        }
        Ok(())
    }

    pub(super) fn ensure_usable(&self) -> Result<(), CouplingError> {
        match (&self.failed, self.shut_down) {
            (Some(f), _) => Err(err(format!("the worker pool failed earlier: {f}"))),
            (None, true) => Err(err("the worker pool is shut down")),
            _ => Ok(()),
        }
    }

    /// Wait for every worker's Ack of `kind` at `step`; returns each worker's (crc, len).
    pub(super) fn await_acks(
        &mut self,
        kind: ControlKind,
        step: u64,
    ) -> Result<Vec<(u32, u64)>, CouplingError> {
        let mut acked = vec![None; self.slots.len()];
        let start = Instant::now();
        loop {
            while let Some(s) = self
                .msg_sub
                .receive()
                .map_err(iox("receive worker message"))?
            {
                let m = *s.payload();
                drop(s);
                if m.run_id != self.run.0 {
                    continue;
                }
                let idx = self.slots.iter().position(|s| s.tag == m.tag);
                match (WorkerMsgKind::from_code(m.kind), idx) {
                    (Some(WorkerMsgKind::Ack), Some(i))
                        if m.acked == kind as u32 && m.step == step =>
                    {
                        acked[i] = Some((m.crc, m.len))
                    }
                    (Some(WorkerMsgKind::Error), Some(i)) => {
                        let info = self.slots[i].info(i);
                        return Err(self.fail_worker(
                            m.error_code(),
                            format!("{info} failed during {kind:?} at step {step}: {}", m.text()),
                        ));
                    }
                    (Some(WorkerMsgKind::Register), _) => self.refuse_late(&m)?,
                    _ => {}
                }
            }
            if acked.iter().all(|a| a.is_some()) {
                return Ok(acked.into_iter().map(|a| a.expect("all acked")).collect());
            }
            handle_wait(&self.node, ipc::wait_events(&self.wake_me, TICK, |_| {}))?;
            self.check_children(Some(step))?;
            if start.elapsed() > self.step_timeout {
                let who = (0..self.slots.len())
                    .filter(|&i| acked[i].is_none())
                    .map(|i| (i, self.slots[i].info(i).pid))
                    .collect();
                return Err(self.lost(
                    LostHow::Timeout,
                    who,
                    format!("{kind:?} at step {step} not acknowledged within the step timeout"),
                ));
            }
        }
    }

    pub(super) fn shutdown_impl(&mut self) {
        if self.shut_down {
            return;
        }
        self.shut_down = true;
        let _ = self.send_control(ControlMsg::new(self.run, ControlKind::Shutdown, 0));
        let start = Instant::now();
        loop {
            let mut waiting = false;
            for s in &mut self.slots {
                if let Some(c) = s.child.as_mut() {
                    match c.try_wait() {
                        Ok(Some(_)) | Err(_) => s.child = None,
                        Ok(None) => waiting = true,
                    }
                } else if s.registered && s.node != 0 {
                    waiting |= ipc::liveness(&self.config, s.node) == Liveness::Alive;
                }
            }
            if !waiting {
                break;
            }
            if start.elapsed() > SHUTDOWN_GRACE {
                for s in &mut self.slots {
                    if let Some(mut c) = s.child.take() {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        ipc::cleanup_dead_nodes(&self.node);
    }
}

/// How a reaped worker process ended.
fn how_ended(s: std::process::ExitStatus) -> LostHow {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => LostHow::Exited(c),
        (None, Some(sig)) => LostHow::Signal(sig),
        _ => LostHow::NodeGone,
    }
}
