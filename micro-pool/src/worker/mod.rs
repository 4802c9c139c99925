//! The micro-worker: attaches to a run, registers, takes a contiguous particle range and
//! advances it in lock-step with the macro solver over iceoryx2 shared memory.
//!
//! Loop: block on a WaitSet (the macro's wake-up event, plus a slow interval tick for
//! liveness checks: no busy spinning) → handle control messages → take κ of step n →
//! advance the range (a model with `advance_wire` reads κ from the received sample and
//! writes σ(p) into the loaned one; others go through the worker's buffers) → publish
//! σ(p) of step n → notify the macro. The worker exits on
//! `Shutdown`, on SIGINT/SIGTERM, and by itself within a second when the macro's node
//! is dead or gone (it then reclaims the dead macro's shared memory).

use crate::ipc::{self, EVENT_DEAD, Ipc, IpcError, Liveness, Mode, Services, iox, iox_full};
use crate::math::Mat3;
use crate::model::{MicroError, MicroModel, StepCtx};
use crate::models::ModelParams;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use protocol::{
    ControlKind, ControlMsg, Diagnostics, ErrorCode, KappaWord, RejectReason, Role, RunId, RunInfo,
    StatePlace, StepHeader, Stress, WorkerMsg, WorkerMsgKind, caps,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What a worker attaches to and how it runs. The binaries that start workers
/// (`micro-worker`, `mss worker`) parse it from their command lines (feature `cli`).
#[derive(Debug, Clone)]
#[cfg_attr(feature = "cli", derive(clap::Args))]
pub struct WorkerOptions {
    /// Run directory of the run to attach to (it holds run.json).
    #[cfg_attr(feature = "cli", arg(long, value_name = "RUN_DIR"))]
    pub run_dir: PathBuf,
    /// Slot of a worker spawned by the macro; hand-started workers take any free slot.
    #[cfg_attr(feature = "cli", arg(long, hide = true))]
    pub slot: Option<u32>,
    /// Threads for the model (default: all cores).
    #[cfg_attr(feature = "cli", arg(long))]
    pub threads: Option<usize>,
    /// Seconds to wait for the run (run.json and its services) to appear.
    #[cfg_attr(feature = "cli", arg(long, default_value_t = WorkerOptions::ATTACH_TIMEOUT))]
    pub attach_timeout: f64,
    /// Print a line per step.
    #[cfg_attr(feature = "cli", arg(long))]
    pub verbose: bool,
}

impl WorkerOptions {
    /// Default seconds to wait for a run to appear.
    pub const ATTACH_TIMEOUT: f64 = 60.0;

    /// A hand-started worker for the run in `run_dir`: any free slot, all cores, the
    /// default attach timeout, quiet.
    pub fn new(run_dir: impl Into<PathBuf>) -> Self {
        WorkerOptions {
            run_dir: run_dir.into(),
            slot: None,
            threads: None,
            attach_timeout: Self::ATTACH_TIMEOUT,
            verbose: false,
        }
    }
}

/// How a worker ended without error.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WorkerExit {
    /// The macro sent `Shutdown`.
    Shutdown,
    /// SIGINT or SIGTERM.
    Terminated,
    /// The macro's process died or left without a shutdown.
    MacroGone {
        /// The last step done.
        last_step: Option<u64>,
    },
}

/// Why a worker stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The run cannot be attached to.
    #[error("cannot attach to the run in {dir}: {why}")]
    Attach {
        /// Run directory.
        dir: PathBuf,
        /// Why.
        why: String,
    },
    /// The shared-memory transport failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The macro refused the registration.
    #[error("the run refused this worker: {0}")]
    Rejected(String),
    /// A message that breaks the protocol (wrong step, epoch, run, shape).
    #[error("protocol error: {0}")]
    Protocol(String),
    /// The model failed.
    #[error(transparent)]
    Micro(#[from] MicroError),
    /// A file of the run directory.
    #[error("{0}")]
    File(String),
}

impl WorkerError {
    /// Its code on the wire (the Error message to the macro), from the variant.
    pub fn code(&self) -> ErrorCode {
        match self {
            WorkerError::Attach { .. } => ErrorCode::Attach,
            WorkerError::Ipc(_) => ErrorCode::Ipc,
            WorkerError::Rejected(_) => ErrorCode::Unspecified,
            WorkerError::Protocol(_) => ErrorCode::Protocol,
            WorkerError::Micro(e) => e.code(),
            WorkerError::File(_) => ErrorCode::File,
        }
    }
}

/// Run a worker until shutdown; errors are also reported to the macro before returning.
pub fn run(args: &WorkerOptions) -> Result<WorkerExit, WorkerError> {
    // The worker's own thread is one of the model threads: a step's parallel loops start
    // on it without a hand-over to a sleeping pool thread (a futex wake-up, tens of µs on
    // a small VM), and a one-thread worker runs its model inline with no pool thread
    // left spinning for work on the cores the macro needs. Fails only when a global
    // pool exists already, which then serves as well.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .use_current_thread()
        .build_global();
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
    let mut w = Worker::attach(args)?;
    let result = w.serve();
    if let Err(e) = &result {
        w.report_error(e);
    }
    result
}

struct Assigned {
    index: u32,
    first: usize,
    count: usize,
    particles: usize,
    seed: u64,
    model: Box<dyn MicroModel>,
    kappa_sub: Subscriber<Ipc, [KappaWord], StepHeader>,
    sigma_pub: Publisher<Ipc, [Stress], StepHeader>,
    diag_pub: Publisher<Ipc, [Diagnostics], StepHeader>,
    kappa: Vec<Mat3>,
    sigma: Vec<Mat3>,
    diag: Vec<Diagnostics>,
    next_step: u64,
    started: bool,
}

struct Worker {
    run_dir: PathBuf,
    run: RunId,
    config: Config,
    params: ModelParams,
    tag: u64,
    slot: Option<u32>,
    verbose: bool,
    epoch: u32,
    macro_node: Option<u128>,
    last_step: Option<u64>,
    // Ports before services before the node: fields drop in declaration order.
    assigned: Option<Assigned>,
    control_sub: Subscriber<Ipc, ControlMsg, ()>,
    msg_pub: Publisher<Ipc, WorkerMsg, ()>,
    wake_listener: Option<Listener<Ipc>>,
    wake_macro: Notifier<Ipc>,
    services: Services,
    node: Node<Ipc>,
    /// The crash-recovery tests' kill hook, read from the environment at start.
    #[cfg(feature = "test-hooks")]
    kill_hook: Option<test_hooks::KillHook>,
}

fn registration_tag() -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    crate::rng::mix64(nanos ^ (u64::from(std::process::id()) << 32)) | 1
}

fn read_params(run_dir: &Path, file: &str) -> Result<ModelParams, WorkerError> {
    let path = run_dir.join(file);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| WorkerError::File(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| WorkerError::File(format!("{}: {e}", path.display())))
}

impl Worker {
    fn attach(args: &WorkerOptions) -> Result<Self, WorkerError> {
        let dir = args.run_dir.clone();
        let attach_err = |why: String| WorkerError::Attach {
            dir: dir.clone(),
            why,
        };
        let deadline = Instant::now() + Duration::from_secs_f64(args.attach_timeout.max(0.0));
        // A hand-started worker may come before the macro: wait for run.json.
        let mut told = false;
        let info = loop {
            match RunInfo::read(&dir) {
                Ok(i) => break i,
                Err(protocol::RunFileError::Io { .. }) if Instant::now() < deadline => {
                    if !told {
                        eprintln!(
                            "micro-worker: waiting up to {:.0} s for {} (written by `mss run ... --external-workers K --out {}`)",
                            args.attach_timeout,
                            dir.join(protocol::RUN_FILE).display(),
                            dir.display()
                        );
                        told = true;
                    }
                    std::thread::sleep(Duration::from_millis(100))
                }
                Err(e) => return Err(attach_err(e.to_string())),
            }
        };
        let run = info.run_id;
        let params = read_params(&dir, &info.model_file)?;
        let config = ipc::config(&info.prefix)?;
        let node = ipc::node(
            &protocol::node_name(
                run,
                Role::Worker {
                    pid: std::process::id(),
                },
            ),
            &config,
        )?;
        // The services are sized for the run's workers and two spares (a surplus worker
        // can still register and be told the run is full); past that there is no port.
        let full = |e: IpcError| -> WorkerError {
            if e.is_full() {
                attach_err(format!(
                    "run {run} has no room for another worker: its services take its {} workers and {} spares ({e})",
                    info.workers,
                    crate::ipc::SPARE
                ))
            } else {
                e.into()
            }
        };
        let services = loop {
            match Services::new(&node, run, info.workers as usize, Mode::Open) {
                Ok(s) => break s,
                Err(e) if e.is_full() => return Err(full(e)),
                Err(_) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(100))
                }
                Err(e) => {
                    return Err(attach_err(format!(
                        "run {run} is not running (its services cannot be opened; is the macro up?): {e}"
                    )));
                }
            }
        };
        let control_sub = services
            .control
            .subscriber_builder()
            .create()
            .map_err(iox_full("control subscriber"))
            .map_err(full)?;
        let msg_pub = services
            .worker_msg
            .publisher_builder()
            .create()
            .map_err(iox_full("worker-msg publisher"))
            .map_err(full)?;
        let wake_listener = services
            .wake_workers
            .listener_builder()
            .create()
            .map_err(iox_full("wake listener"))
            .map_err(full)?;
        let wake_macro = services
            .wake_macro
            .notifier_builder()
            .default_event_id(ipc::EVENT_DATA)
            .create()
            .map_err(iox_full("wake notifier"))
            .map_err(full)?;
        Ok(Worker {
            run_dir: dir.clone(),
            run,
            config,
            params,
            tag: registration_tag(),
            slot: args.slot,
            verbose: args.verbose,
            epoch: 0,
            macro_node: None,
            last_step: None,
            assigned: None,
            control_sub,
            msg_pub,
            wake_listener: Some(wake_listener),
            wake_macro,
            services,
            node,
            #[cfg(feature = "test-hooks")]
            kill_hook: test_hooks::KillHook::from_env(),
        })
    }

    fn send(&self, msg: WorkerMsg) -> Result<(), WorkerError> {
        self.msg_pub
            .send_copy(msg)
            .map_err(iox("send worker message"))?;
        self.wake_macro.notify().map_err(iox("notify macro"))?;
        Ok(())
    }

    fn msg(&self, kind: WorkerMsgKind) -> WorkerMsg {
        let mut m = WorkerMsg::new(self.run, kind, self.tag);
        m.model = self.params.kind() as u32;
        m.capabilities = caps::ALL;
        m.slot = self.slot.unwrap_or(WorkerMsg::ANY_SLOT);
        m.epoch = self.epoch;
        m.node = self.node.id().value();
        if let Some(a) = &self.assigned {
            m.worker = a.index;
        }
        m
    }

    fn report_error(&self, e: &WorkerError) {
        if matches!(e, WorkerError::Rejected(_)) {
            return;
        }
        let mut m = self
            .msg(WorkerMsgKind::Error)
            .with_error_code(e.code())
            .with_text(&e.to_string());
        m.step = self.assigned.as_ref().map(|a| a.next_step).unwrap_or(0);
        let _ = self.send(m);
    }

    fn say(&self, text: &str) {
        eprintln!(
            "micro-worker {} (run {}): {text}",
            std::process::id(),
            self.run
        );
    }

    fn serve(&mut self) -> Result<WorkerExit, WorkerError> {
        self.send(self.msg(WorkerMsgKind::Register))?;
        let registered_at = Instant::now();
        let waitset = WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
            .create::<Ipc>()
            .map_err(iox("create waitset"))?;
        // The WaitSet borrows the listener for the whole loop, so it lives outside `self`.
        let listener = self.wake_listener.take().expect("serve runs once");
        let wake = waitset
            .attach_notification(&listener)
            .map_err(iox("attach listener"))?;
        let tick = waitset
            .attach_interval(Duration::from_millis(250))
            .map_err(iox("attach interval"))?;
        loop {
            let (mut woke, mut ticked) = (false, false);
            let r = waitset
                .wait_and_process_once(|id| {
                    woke |= id.has_event_from(&wake);
                    ticked |= id.has_event_from(&tick);
                    CallbackProgression::Continue
                })
                .map_err(iox("wait"))?;
            // `Interrupt` is any signal that cut the wait short (SIGCONT after a stop,
            // SIGCHLD, SIGWINCH): go on; SIGINT/SIGTERM show up as `TerminationRequest`
            // on this or the next wait.
            if r == WaitSetRunResult::TerminationRequest {
                self.say("terminated by signal");
                return Ok(WorkerExit::Terminated);
            }
            if r == WaitSetRunResult::Interrupt {
                continue;
            }
            let mut macro_died = false;
            if woke {
                listener
                    .try_wait(|e| macro_died |= e.id == EVENT_DEAD)
                    .map_err(iox("drain wake-ups"))?;
            }
            while let Some(sample) = self.control_sub.receive().map_err(iox("receive control"))? {
                let msg = *sample.payload();
                drop(sample);
                if let Some(exit) = self.on_control(&msg)? {
                    return Ok(exit);
                }
            }
            self.take_kappa()?;
            if (macro_died || ticked)
                && let Some(exit) = self.check_macro(registered_at)?
            {
                return Ok(exit);
            }
        }
    }

    /// The macro's node state; before the assignment the macro is found by its node name.
    fn check_macro(&mut self, registered_at: Instant) -> Result<Option<WorkerExit>, WorkerError> {
        let state = match self.macro_node {
            Some(id) => ipc::liveness(&self.config, id),
            None => {
                let name = protocol::node_name(self.run, Role::Macro);
                let mut id = None;
                let _ = Node::<Ipc>::list(&self.config, |s| {
                    let matches = match &s {
                        NodeState::Alive(v) => v
                            .details()
                            .as_ref()
                            .is_some_and(|d| d.name().as_str() == name),
                        NodeState::Dead(v) => v
                            .details()
                            .as_ref()
                            .is_some_and(|d| d.name().as_str() == name),
                        _ => false,
                    };
                    if matches {
                        id = Some(s.node_id().value());
                        CallbackProgression::Stop
                    } else {
                        CallbackProgression::Continue
                    }
                });
                match id {
                    Some(id) => ipc::liveness(&self.config, id),
                    None if registered_at.elapsed() > Duration::from_secs(2) => Liveness::Gone,
                    None => Liveness::Alive,
                }
            }
        };
        if state == Liveness::Alive {
            return Ok(None);
        }
        self.say(&format!(
            "the macro process of run {} is {} (last step done: {}); exiting",
            self.run,
            state.word(),
            self.last_step.map_or("none".to_string(), |s| s.to_string())
        ));
        ipc::cleanup_dead_nodes(&self.node);
        Ok(Some(WorkerExit::MacroGone {
            last_step: self.last_step,
        }))
    }

    fn on_control(&mut self, msg: &ControlMsg) -> Result<Option<WorkerExit>, WorkerError> {
        if msg.run_id != self.run.0 || !msg.is_for(self.tag) {
            return Ok(None);
        }
        let kind = ControlKind::from_code(msg.kind).ok_or_else(|| {
            WorkerError::Protocol(format!("unknown control message kind {}", msg.kind))
        })?;
        match kind {
            ControlKind::Assign => {
                if let Some(exit) = self.on_assign(msg)? {
                    return Ok(Some(exit));
                }
            }
            ControlKind::Reject => {
                let why = RejectReason::from_code(msg.reason)
                    .map_or("unknown reason".into(), |r| r.to_string());
                return Err(WorkerError::Rejected(why));
            }
            ControlKind::Shutdown => {
                if self.verbose {
                    self.say("shutdown");
                }
                return Ok(Some(WorkerExit::Shutdown));
            }
            ControlKind::Checkpoint => self.on_checkpoint(msg)?,
            ControlKind::Diagnostics => self.on_diagnostics(msg)?,
        }
        Ok(None)
    }

    /// Build the assigned range's model and announce it; `Some` when the build was
    /// abandoned (the macro is gone, or a termination signal came).
    fn on_assign(&mut self, msg: &ControlMsg) -> Result<Option<WorkerExit>, WorkerError> {
        if self.assigned.is_some() {
            return Err(WorkerError::Protocol(
                "a second Assign for an assigned worker".into(),
            ));
        }
        let (first, count, particles) = (
            msg.first as usize,
            msg.count as usize,
            msg.particles as usize,
        );
        if count == 0 || first + count > particles {
            return Err(WorkerError::Protocol(format!(
                "assigned range {first}..{} of {particles} particles",
                first + count
            )));
        }
        self.epoch = msg.epoch;
        self.params = read_params(&self.run_dir, &protocol::model_file_name(msg.epoch))?;
        let place = StatePlace::from_code(msg.place).ok_or_else(|| {
            WorkerError::Protocol(format!("unknown state place {} in Assign", msg.place))
        })?;
        // Building the model can take minutes (slip-link equilibration, reading state
        // files); the loop below sees no liveness tick meanwhile, so a watch does.
        let watch = MacroWatch::start(&self.config, msg.macro_node, self.run);
        let model = match place {
            StatePlace::Initial => crate::build_model(&self.params, first, count, msg.seed)?,
            _ => {
                let dir = protocol::state_dir(&self.run_dir, place, msg.step, msg.state_epoch);
                let state = crate::handover::read_range(
                    &dir,
                    first,
                    count,
                    particles,
                    msg.step,
                    msg.state_epoch,
                )
                .map_err(|e| WorkerError::File(e.to_string()))?;
                crate::restore_model(&self.params, first, count, msg.seed, &state)?
            }
        };
        // The watch has said why on stderr.
        if let Some(exit) = watch.finish() {
            ipc::cleanup_dead_nodes(&self.node);
            return Ok(Some(exit));
        }
        let s = &self.services;
        let kappa_sub = s
            .kappa
            .subscriber_builder()
            .create()
            .map_err(iox("κ subscriber"))?;
        let sigma_pub = s
            .sigma
            .publisher_builder()
            .initial_max_slice_len(count)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(iox("σ publisher"))?;
        let diag_pub = s
            .diagnostics
            .publisher_builder()
            .initial_max_slice_len(count)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(iox("diagnostics publisher"))?;
        self.macro_node = Some(msg.macro_node);
        self.assigned = Some(Assigned {
            index: msg.worker,
            first,
            count,
            particles,
            seed: msg.seed,
            model,
            kappa_sub,
            sigma_pub,
            diag_pub,
            kappa: vec![Mat3::zeros(); count],
            sigma: vec![Mat3::zeros(); count],
            diag: vec![Diagnostics::default(); count],
            // The first κ may come at any step ≥ this one. From state files `step` names
            // the files (a macro step), while a multi-rate macro sends micro step ids: any
            // first step goes (the pool's services are new, no stale sample is in them).
            next_step: if place == StatePlace::Initial {
                msg.step
            } else {
                0
            },
            started: false,
        });
        self.say(&format!(
            "worker {} of run {}: {} particles {first}..{} ({} model, epoch {})",
            msg.worker,
            self.run,
            count,
            first + count,
            self.params.kind(),
            self.epoch
        ));
        self.send(self.msg(WorkerMsgKind::Ready))?;
        Ok(None)
    }

    fn assigned(&mut self, what: &str) -> Result<&mut Assigned, WorkerError> {
        self.assigned
            .as_mut()
            .ok_or_else(|| WorkerError::Protocol(format!("{what} before Assign")))
    }

    fn take_kappa(&mut self) -> Result<(), WorkerError> {
        let (run, epoch) = (self.run.0, self.epoch);
        let Some(a) = self.assigned.as_mut() else {
            return Ok(());
        };
        while let Some(sample) = a.kappa_sub.receive().map_err(iox("receive κ"))? {
            let h = *sample.user_header();
            let payload = sample.payload();
            let step_ok = if a.started {
                h.step == a.next_step
            } else {
                h.step >= a.next_step
            };
            let dim = h.dim as usize;
            if h.run_id != run
                || h.epoch != epoch
                || !step_ok
                || h.first != 0
                || !(dim == 2 || dim == 3)
                || h.count as usize != a.particles
                || payload.len() != a.particles * dim * dim
            {
                return Err(WorkerError::Protocol(format!(
                    "κ sample of run {:016x} step {} epoch {} particles {}+{} dim {} (slice {}); expected run {:016x} step {} epoch {} particles 0+{}",
                    h.run_id,
                    h.step,
                    h.epoch,
                    h.first,
                    h.count,
                    h.dim,
                    payload.len(),
                    run,
                    a.next_step,
                    epoch,
                    a.particles
                )));
            }
            #[cfg(feature = "test-hooks")]
            if let Some(hook) = &self.kill_hook {
                hook.check(&self.run_dir, a.index, h.step);
            }
            let ctx = StepCtx {
                step: h.step,
                time: h.time,
                dt: h.dt,
                seed: a.seed,
            };
            a.next_step = h.step;
            let mut out = a
                .sigma_pub
                .loan_slice_uninit(a.count)
                .map_err(iox("loan σ"))?;
            let d2 = dim * dim;
            let words = &payload[a.first * d2..(a.first + a.count) * d2];
            // The model reads κ from the received sample and writes σ(p) into the loaned
            // one as it goes; a model without that path goes through the worker's buffers.
            let t0 = Instant::now();
            let compute_ns = match a.model.wire() {
                Some(w) => {
                    w.advance_wire(&ctx, words, dim, out.payload_mut())?;
                    t0.elapsed().as_nanos() as u64
                }
                None => {
                    protocol::codec::read_kappa(payload, dim, a.first, &mut a.kappa);
                    let t1 = Instant::now();
                    a.model.advance(&ctx, &a.kappa, &mut a.sigma)?;
                    let ns = t1.elapsed().as_nanos() as u64;
                    if let Err(i) = protocol::codec::write_stress(out.payload_mut(), &a.sigma) {
                        return Err(MicroError::NotSymmetric {
                            model: a.model.kind(),
                            particle: a.first + i,
                            step: h.step,
                        }
                        .into());
                    }
                    ns
                }
            };
            drop(sample);
            *out.user_header_mut() = StepHeader {
                first: a.first as u64,
                count: a.count as u64,
                compute_ns,
                worker: a.index,
                seed: a.seed,
                dim: 3,
                ..h
            };
            // SAFETY: advance_wire (on Ok, a `WireAdvance` promise) or write_stress
            // initialised every element.
            let out = unsafe { out.assume_init() };
            out.send().map_err(iox("send σ"))?;
            self.wake_macro.notify().map_err(iox("notify macro"))?;
            a.started = true;
            a.next_step = h.step + 1;
            self.last_step = Some(h.step);
            if self.verbose {
                eprintln!(
                    "worker {}: step {} in {:.3} ms",
                    a.index,
                    h.step,
                    compute_ns as f64 * 1e-6
                );
            }
        }
        Ok(())
    }

    fn on_diagnostics(&mut self, msg: &ControlMsg) -> Result<(), WorkerError> {
        let (run, epoch) = (self.run.0, self.epoch);
        let a = self.assigned("diagnostics request")?;
        let t0 = Instant::now();
        a.model.diagnostics(&mut a.diag);
        let mut out = a
            .diag_pub
            .loan_slice_uninit(a.count)
            .map_err(iox("loan diagnostics"))?;
        *out.user_header_mut() = StepHeader {
            run_id: run,
            step: msg.step,
            time: 0.0,
            dt: 0.0,
            seed: a.seed,
            first: a.first as u64,
            count: a.count as u64,
            compute_ns: t0.elapsed().as_nanos() as u64,
            epoch,
            worker: a.index,
            dim: 3,
            reserved: 0,
        };
        let diag = &a.diag;
        out.write_from_fn(|i| diag[i])
            .send()
            .map_err(iox("send diagnostics"))?;
        self.wake_macro.notify().map_err(iox("notify macro"))?;
        Ok(())
    }

    fn on_checkpoint(&mut self, msg: &ControlMsg) -> Result<(), WorkerError> {
        let dir = self.run_dir.clone();
        let a = self.assigned("checkpoint")?;
        let place = StatePlace::from_code(msg.place)
            .filter(|p| *p != StatePlace::Initial)
            .ok_or_else(|| {
                WorkerError::Protocol(format!("checkpoint to state place {}", msg.place))
            })?;
        let state = if msg.neutral == 1 {
            a.model.export_neutral()
        } else {
            a.model.export_state()
        };
        let target =
            protocol::partial_dir(&protocol::state_dir(&dir, place, msg.step, msg.state_epoch));
        let written = crate::handover::write(&target, &state, msg.step, msg.state_epoch)
            .map_err(|e| WorkerError::File(e.to_string()))?;
        let mut ack = self.msg(WorkerMsgKind::Ack);
        ack.acked = ControlKind::Checkpoint as u32;
        ack.step = msg.step;
        ack.crc = written.crc;
        ack.len = written.len;
        self.send(ack)
    }
}

/// Test hooks of the integration tests, compiled only with the `test-hooks` feature
/// (which tests/ turns on): a production build neither reads nor holds the variable.
#[cfg(feature = "test-hooks")]
mod test_hooks {
    use std::path::Path;

    /// `MSS_TEST_KILL_WORKER=INDEX:STEP` makes worker INDEX kill itself with SIGKILL just
    /// before it advances step STEP, once per run directory (a marker file
    /// `.test-kill-INDEX-STEP` remembers it); `INDEX:STEP:always` does it every time (a
    /// worker that crashes again after every restart). Used by the crash-recovery tests.
    /// Read once, when the worker starts.
    #[derive(Debug, Clone, Copy)]
    pub(super) struct KillHook {
        index: u32,
        step: u64,
        always: bool,
    }

    impl KillHook {
        /// The hook the environment asks for, if any.
        pub(super) fn from_env() -> Option<Self> {
            let spec = std::env::var("MSS_TEST_KILL_WORKER").ok()?;
            let mut it = spec.split(':');
            let index = it.next()?.parse().ok()?;
            let step = it.next()?.parse().ok()?;
            let always = it.next() == Some("always");
            Some(KillHook {
                index,
                step,
                always,
            })
        }

        /// Kill this process if worker `index` is about to advance the hook's step.
        pub(super) fn check(&self, run_dir: &Path, index: u32, step: u64) {
            if index != self.index || step != self.step {
                return;
            }
            let marker = run_dir.join(format!(".test-kill-{index}-{step}"));
            if !self.always {
                if marker.exists() {
                    return;
                }
                let _ = std::fs::write(&marker, b"");
            }
            eprintln!(
                "micro-worker {}: test hook: SIGKILL at step {step}",
                std::process::id()
            );
            // SAFETY: kill(2) on this very process; no memory is touched.
            unsafe {
                libc::kill(libc::getpid(), libc::SIGKILL);
            }
        }
    }
}

/// While a worker is busy outside its wait loop (building its model), a thread checks the
/// macro's node and the termination flag every [`MacroWatch::EVERY`]. If the macro died or
/// left, or SIGINT/SIGTERM came, it asks the build to stop ([`crate::cancel`]): the
/// equilibration returns at once and the worker ends through its normal path
/// ([`MacroWatch::finish`] says why), so its node and the dead macro's resources are
/// released. A build that does not stop within [`MacroWatch::GRACE`] (reading state
/// files) is ended by the thread with the same exit code.
struct MacroWatch {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    why: std::sync::Arc<std::sync::Mutex<Option<WorkerExit>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl MacroWatch {
    const EVERY: Duration = Duration::from_millis(250);
    const GRACE: Duration = Duration::from_secs(5);

    fn start(config: &Config, macro_node: u128, run: RunId) -> Self {
        use std::sync::atomic::{AtomicBool, Ordering};
        let stop = std::sync::Arc::new(AtomicBool::new(false));
        let why = std::sync::Arc::new(std::sync::Mutex::new(None));
        let (flag, config, reason) = (stop.clone(), config.clone(), why.clone());
        let thread = std::thread::spawn(move || {
            let mut asked: Option<std::time::Instant> = None;
            while !flag.load(Ordering::Relaxed) {
                if let Some(t) = asked {
                    if t.elapsed() > Self::GRACE && !flag.load(Ordering::Relaxed) {
                        let exit = reason.lock().expect("watch reason").clone();
                        let exit = exit.unwrap_or(WorkerExit::MacroGone { last_step: None });
                        std::process::exit(exit_code(&Ok(exit)));
                    }
                } else {
                    // SIGINT/SIGTERM land in iceoryx2's handler (installed with the
                    // WaitSet), which only sets a flag: the build would swallow them.
                    let exit = if iceoryx2_bb_posix::signal::SignalHandler::termination_requested()
                    {
                        eprintln!(
                            "micro-worker {} (run {run}): terminated by signal while building its model",
                            std::process::id(),
                        );
                        Some(WorkerExit::Terminated)
                    } else {
                        let state = ipc::liveness(&config, macro_node);
                        (state != Liveness::Alive).then(|| {
                            eprintln!(
                                "micro-worker {} (run {run}): the macro process is {} while this worker builds its model; exiting",
                                std::process::id(),
                                state.word(),
                            );
                            WorkerExit::MacroGone { last_step: None }
                        })
                    };
                    if let Some(e) = exit {
                        *reason.lock().expect("watch reason") = Some(e);
                        crate::cancel::request();
                        asked = Some(std::time::Instant::now());
                    }
                }
                std::thread::park_timeout(Self::EVERY);
            }
        });
        MacroWatch {
            stop,
            why,
            thread: Some(thread),
        }
    }

    /// Stop watching; why the build was abandoned, if it was.
    fn finish(mut self) -> Option<WorkerExit> {
        self.halt();
        self.why.lock().expect("watch reason").take()
    }

    fn halt(&mut self) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

impl Drop for MacroWatch {
    fn drop(&mut self) {
        self.halt();
    }
}

/// Turn a worker's result into a message on stderr and a process exit code.
pub fn exit_code(result: &Result<WorkerExit, WorkerError>) -> i32 {
    match result {
        Ok(WorkerExit::Shutdown) | Ok(WorkerExit::Terminated) => 0,
        Ok(WorkerExit::MacroGone { .. }) => 3,
        Err(e) => {
            eprintln!("micro-worker {}: error: {e}", std::process::id());
            if matches!(e, WorkerError::Rejected(_)) {
                4
            } else {
                1
            }
        }
    }
}
