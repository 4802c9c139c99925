//! The iceoryx2 coupling backend: micro models run in worker processes, in lock-step.
//!
//! Per step the macro loans one κ slice holding every fluid particle (the solver writes
//! κ into it as it computes it, `kappa_wire`; other callers hand over κ to be copied in),
//! sends it and notifies the workers; each worker advances its contiguous range and
//! sends σ(p) of that range back with a notification; the macro blocks on its listener (never spins)
//! until every range of the step is in. Every reply's header is checked (run, step,
//! epoch, range, length): a mismatch is an error, never used. Spawned workers are
//! watched through `waitpid` every tick, every worker through iceoryx2's node list, so a
//! killed worker stops the run within a second with an error that names it and the step.

use super::{Coupling, CouplingError, Lost, LostHow, Restore, check_kappa};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use micro_pool::handover::Written;
use micro_pool::ipc::{self, EVENT_DEAD, Ipc, Liveness, Mode, Services, iox};
use micro_pool::math::{Mat3, Real};
use micro_pool::{Diagnostics, ModelKind, ModelParams, RelaxationTimes, StepCtx};
use protocol::{
    ControlKind, ControlMsg, ErrorCode, KappaWord, PROTOCOL_VERSION, RejectReason, Role, RunId,
    RunInfo, StatePlace, StepHeader, Stress, WorkerMsg, WorkerMsgKind,
};
use std::mem::MaybeUninit;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

mod control;
mod exchange;
mod launch;

/// How often at most a long wait for workers is reported to the run's log.
const WAIT_REPORT: Duration = Duration::from_secs(10);

/// How often the macro checks on its workers while it waits.
const TICK: Duration = Duration::from_millis(100);
/// How often the node list is read (external workers, and a second opinion on spawned ones).
const NODE_CHECK: Duration = Duration::from_millis(500);
/// How long workers get to exit after `Shutdown` before they are killed.
const SHUTDOWN_GRACE: Duration = Duration::from_secs(5);

/// Where the workers come from.
#[derive(Debug, Clone)]
pub enum WorkerSource {
    /// Spawn `count` worker processes.
    Spawn {
        /// Number of workers (≥ 1).
        count: usize,
        /// The binary to start: an `mss` (run as `mss worker ...`) or a `micro-worker`.
        /// Default: this process's own executable.
        exe: Option<PathBuf>,
        /// Model threads per worker (default: the cores divided among the workers).
        threads: Option<usize>,
    },
    /// Wait for `count` hand-started `micro-worker --run-dir RUN_DIR` processes.
    External {
        /// Number of workers (≥ 1).
        count: usize,
    },
}

impl WorkerSource {
    fn count(&self) -> usize {
        match self {
            WorkerSource::Spawn { count, .. } | WorkerSource::External { count } => *count,
        }
    }
}

/// Options of [`IceoryxPool::launch`].
#[derive(Debug, Clone)]
pub struct PoolOptions {
    /// The workers.
    pub workers: WorkerSource,
    /// The run directory: run.json, the model files and the worker logs go there.
    pub run_dir: PathBuf,
    /// iceoryx2 prefix (default: `$MSS_IPC_PREFIX`, else the project prefix).
    pub prefix: Option<String>,
    /// How long workers get to register and build their models.
    pub register_timeout: Duration,
    /// How long one step may take before the run stops (a hung worker).
    pub step_timeout: Duration,
    /// The model epoch the pool starts in (its parameter file is `model-epoch-E.json`).
    pub epoch: u32,
    /// The state files the workers start from (else the model's initial state).
    pub restore: Option<Restore>,
}

impl PoolOptions {
    /// Spawn `count` workers of this executable, with default timeouts.
    pub fn spawn(count: usize, run_dir: impl Into<PathBuf>) -> Self {
        PoolOptions {
            workers: WorkerSource::Spawn {
                count,
                exe: None,
                threads: None,
            },
            run_dir: run_dir.into(),
            prefix: None,
            register_timeout: Duration::from_secs(60),
            step_timeout: Duration::from_secs(600),
            epoch: 0,
            restore: None,
        }
    }
}

/// The most workers one run takes.
pub const MAX_WORKERS: usize = 256;

/// Shared memory the services of a pool take (bytes), from their QoS: κ is one segment
/// of `particles` × 9 f64 holding 2 × workers + 1 samples (each subscriber buffers one
/// and borrows one, plus the loan); σ(p) and diagnostics are a segment per worker of 3
/// samples of its range.
pub fn shared_memory_bytes(particles: usize, workers: usize) -> u64 {
    let p = particles as u64;
    let kappa = p * 72 * (2 * workers as u64 + 1);
    let sigma = 3 * p * std::mem::size_of::<Stress>() as u64;
    let diag = 3 * p * std::mem::size_of::<Diagnostics>() as u64;
    kappa + sigma + diag
}

/// Refuse a pool whose segments would not fit into the free space of /dev/shm: the
/// segments are created sparse, so an oversized one would fail only later, when a write
/// touches a page that cannot be backed (SIGBUS), with no message.
fn check_shared_memory(particles: usize, workers: usize) -> Result<(), CouplingError> {
    let need = shared_memory_bytes(particles, workers);
    let Some(free) = shm_free() else {
        return Ok(());
    };
    if need > free {
        return Err(err(format!(
            "shared memory cannot be allocated: {particles} particles with {workers} workers need {:.1} MB of segments (κ {:.1} MB holding 2 × workers + 1 slices of {particles} × 72 B), /dev/shm has {:.1} MB free; use fewer workers or particles, or a larger /dev/shm",
            need as f64 / 1e6,
            (particles as f64 * 72.0 * (2 * workers + 1) as f64) / 1e6,
            free as f64 / 1e6
        )));
    }
    Ok(())
}

/// Free bytes of /dev/shm (where iceoryx2 keeps its segments on Linux), if known.
fn shm_free() -> Option<u64> {
    let path = std::ffi::CString::new("/dev/shm").ok()?;
    // SAFETY: statvfs fills the zeroed struct for a NUL-terminated path.
    unsafe {
        let mut st: libc::statvfs = std::mem::zeroed();
        (libc::statvfs(path.as_ptr(), &mut st) == 0)
            .then(|| st.f_bavail as u64 * st.f_frsize as u64)
    }
}

/// The number of workers that suits this machine: one per core (the macro's own SPH
/// step and the workers' micro step alternate, so they do not compete for cores).
pub fn default_worker_count() -> usize {
    std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .clamp(1, 16)
}

/// A worker of the pool, as the log and error messages name it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct WorkerInfo {
    /// Worker index (its slot).
    pub index: usize,
    /// Process id.
    pub pid: u32,
    /// First particle of its range.
    pub first: usize,
    /// Number of particles.
    pub count: usize,
    /// Started by hand.
    pub external: bool,
}

impl std::fmt::Display for WorkerInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "worker {} (pid {}, particles {}..{})",
            self.index,
            self.pid,
            self.first,
            self.first + self.count
        )
    }
}

/// Timing of the last step, as the coupling benchmark reads it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepTiming {
    /// From loaning κ to the last σ(p) copied in (the overlapped macro work included).
    pub round_trip: Duration,
    /// The macro work run between sending κ and waiting for σ(p)
    /// ([`Coupling::step_overlapped`]); zero for a plain step.
    pub overlapped: Duration,
    /// The slowest worker's time in its model.
    pub max_compute: Duration,
}

struct Slot {
    first: usize,
    count: usize,
    tag: u64,
    pid: u32,
    node: u128,
    ready: bool,
    registered: bool,
    child: Option<Child>,
    log: Option<PathBuf>,
}

impl Slot {
    fn info(&self, index: usize) -> WorkerInfo {
        WorkerInfo {
            index,
            pid: self.pid,
            first: self.first,
            count: self.count,
            external: self.child.is_none(),
        }
    }
}

/// The micro model of all fluid particles, carried by worker processes over iceoryx2.
pub struct IceoryxPool {
    // Ports first, then services, then the node: fields drop in declaration order.
    /// The κ sample handed to the solver by `kappa_wire`, until it is sent (declared
    /// before its publisher, so it is dropped first).
    kappa_loan: Option<KappaLoan>,
    kappa_pub: Publisher<Ipc, [KappaWord], StepHeader>,
    control_pub: Publisher<Ipc, ControlMsg, ()>,
    sigma_sub: Subscriber<Ipc, [Stress], StepHeader>,
    diag_sub: Subscriber<Ipc, [Diagnostics], StepHeader>,
    msg_sub: Subscriber<Ipc, WorkerMsg, ()>,
    wake_workers: Notifier<Ipc>,
    wake_me: Listener<Ipc>,
    _services: Services,
    node: Node<Ipc>,
    config: Config,
    run: RunId,
    run_dir: PathBuf,
    prefix: String,
    params: ModelParams,
    particles: usize,
    seed: u64,
    epoch: u32,
    slots: Vec<Slot>,
    received: Vec<bool>,
    last_node_check: Instant,
    step_timeout: Duration,
    timing: StepTiming,
    failed: Option<String>,
    shut_down: bool,
    restore: Option<Restore>,
    notes: Vec<String>,
}

/// A loaned, not yet written κ sample.
type KappaLoan = SampleMutUninit<Ipc, [MaybeUninit<KappaWord>], StepHeader>;

fn err(msg: impl Into<String>) -> CouplingError {
    CouplingError::Transport(msg.into())
}

impl From<ipc::IpcError> for CouplingError {
    fn from(e: ipc::IpcError) -> Self {
        CouplingError::Transport(e.to_string())
    }
}

/// Contiguous ranges: the first `n % w` ranges hold one particle more.
pub fn split_ranges(n: usize, w: usize) -> Vec<(usize, usize)> {
    let (base, extra) = (n / w, n % w);
    let mut first = 0;
    (0..w)
        .map(|i| {
            let count = base + usize::from(i < extra);
            let r = (first, count);
            first += count;
            r
        })
        .collect()
}

fn log_tail(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let tail = lines[lines.len().saturating_sub(8)..].join("\n    ");
    if tail.is_empty() {
        format!("its log {} is empty", path.display())
    } else {
        format!("its log {} ends:\n    {tail}", path.display())
    }
}

fn describe_status(s: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(9)) => "was killed by signal 9 (SIGKILL)".into(),
        (None, Some(sig)) => format!("was killed by signal {sig}"),
        _ => format!("ended ({s})"),
    }
}

impl IceoryxPool {
    /// The workers, in range order.
    pub fn workers(&self) -> Vec<WorkerInfo> {
        self.slots
            .iter()
            .enumerate()
            .map(|(i, s)| s.info(i))
            .collect()
    }

    /// The run id inside every service name.
    pub fn run_id(&self) -> RunId {
        self.run
    }

    /// The iceoryx2 prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// The run directory.
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// The current model epoch.
    pub fn epoch(&self) -> u32 {
        self.epoch
    }

    /// Timing of the last step.
    pub fn last_timing(&self) -> StepTiming {
        self.timing
    }
}

impl Coupling for IceoryxPool {
    fn model(&self) -> ModelKind {
        self.params.kind()
    }

    fn eta0(&self) -> Real {
        self.params.eta0()
    }

    fn relaxation_times(&self) -> RelaxationTimes {
        self.params.relaxation_times()
    }

    fn step_overlapped(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
    ) -> Result<(), CouplingError> {
        self.exchange(ctx, kappa, sigma, overlap, false)
    }

    fn kappa_wire(&mut self) -> Result<Option<&mut [MaybeUninit<KappaWord>]>, CouplingError> {
        self.ensure_usable()?;
        if self.kappa_loan.is_none() {
            let loan = self.kappa_pub.loan_slice_uninit(self.particles * 4);
            self.kappa_loan = Some(loan.map_err(iox("loan κ"))?);
        }
        Ok(self.kappa_loan.as_mut().map(|l| l.payload_mut()))
    }

    unsafe fn step_overlapped_wired(
        &mut self,
        ctx: &StepCtx,
        kappa: &[Mat3],
        sigma: &mut [Mat3],
        overlap: &mut dyn FnMut(),
    ) -> Result<(), CouplingError> {
        self.exchange(ctx, kappa, sigma, overlap, true)
    }

    fn diagnostics(&mut self, out: &mut [Diagnostics]) -> Result<(), CouplingError> {
        self.ensure_usable()?;
        if out.len() != self.particles {
            return Err(err(format!(
                "diagnostics for {} particles requested from a pool of {}",
                out.len(),
                self.particles
            )));
        }
        // The request is tagged with a step of its own, so a late reply to an older
        // request can never be taken for this one.
        static REQUEST: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
        let req = REQUEST.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mut m = ControlMsg::new(self.run, ControlKind::Diagnostics, 0);
        m.step = req;
        m.epoch = self.epoch;
        self.send_control(m)?;
        self.received.iter_mut().for_each(|r| *r = false);
        self.wait_until(req, "diagnostics", |pool| {
            while let Some(s) = pool
                .diag_sub
                .receive()
                .map_err(iox("receive diagnostics"))?
            {
                let h = *s.user_header();
                let payload = s.payload();
                let i = match pool.check_reply(&h, payload.len(), req, "diagnostics") {
                    Ok(i) => i,
                    Err(msg) => return Err(pool.fail(msg)),
                };
                let first = h.first as usize;
                out[first..first + payload.len()].copy_from_slice(payload);
                pool.received[i] = true;
            }
            Ok(pool.received.iter().all(|r| *r))
        })
    }

    fn save_state(
        &mut self,
        _run_dir: &Path,
        place: StatePlace,
        step: u64,
        epoch: u32,
        neutral: bool,
    ) -> Result<Vec<Written>, CouplingError> {
        self.ensure_usable()?;
        let mut m = ControlMsg::new(self.run, ControlKind::Checkpoint, 0);
        m.step = step;
        m.epoch = self.epoch;
        m.place = place as u32;
        m.state_epoch = epoch;
        m.neutral = u32::from(neutral);
        self.send_control(m)?;
        let acks = self.await_acks(ControlKind::Checkpoint, step)?;
        Ok(self
            .slots
            .iter()
            .zip(acks)
            .map(|(s, (crc, len))| Written {
                first: s.first,
                count: s.count,
                crc,
                len,
            })
            .collect())
    }

    fn workers(&self) -> Vec<WorkerInfo> {
        IceoryxPool::workers(self)
    }

    fn notes(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notes)
    }

    fn describe(&self) -> String {
        let ws: Vec<String> = self.workers().iter().map(|w| w.to_string()).collect();
        format!(
            "iceoryx2 pool: run {} (prefix {}), {} model, {} particles, {} workers: {}",
            self.run,
            self.prefix,
            self.params.kind(),
            self.particles,
            self.slots.len(),
            ws.join(", ")
        )
    }

    fn shutdown(&mut self) -> Result<(), CouplingError> {
        self.shutdown_impl();
        Ok(())
    }
}

impl Drop for IceoryxPool {
    fn drop(&mut self) {
        // No orphans: whatever ended the run, the workers are told to stop and reaped.
        self.shutdown_impl();
    }
}

/// The outcome of a tick's wait for the workers' events. A signal interrupts the wait
/// (`InterruptSignal`): SIGINT/SIGTERM stop the run; any other signal (SIGCONT after a
/// stop, SIGCHLD from a worker, SIGWINCH) only woke us and the wait goes on. Dead
/// workers are found by the callers' checks, not here.
fn handle_wait(
    node: &Node<Ipc>,
    result: Result<u64, iceoryx2::port::listener::ListenerWaitError>,
) -> Result<(), CouplingError> {
    match result {
        Ok(_) => Ok(()),
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {
            match node.wait(Duration::ZERO) {
                Err(iceoryx2::node::NodeWaitFailure::TerminationRequest) => Err(err(
                    "interrupted (SIGINT or SIGTERM) while waiting for the workers".to_string(),
                )),
                _ => Ok(()),
            }
        }
        Err(e) => Err(err(format!("iceoryx2: wait for workers: {e:?}"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_contiguous_and_cover_all() {
        for (n, w) in [(3304, 1), (3304, 2), (3304, 3), (7, 7), (10, 4)] {
            let r = split_ranges(n, w);
            assert_eq!(r.len(), w);
            assert_eq!(r[0].0, 0);
            for k in 1..w {
                assert_eq!(r[k].0, r[k - 1].0 + r[k - 1].1);
            }
            assert_eq!(r[w - 1].0 + r[w - 1].1, n);
            let (lo, hi) = (
                r.iter().map(|x| x.1).min().unwrap(),
                r.iter().map(|x| x.1).max().unwrap(),
            );
            assert!(hi - lo <= 1);
        }
    }
}
