//! Every iceoryx2 service and node name of a run is built here, and nowhere else.
//!
//! All runs share one iceoryx2 `global.prefix` ([`PROJECT_PREFIX`]), so the node of a new
//! run reclaims the shared memory of a crashed run's dead nodes; the run id inside every
//! service name keeps concurrent runs apart (two runs never open each other's services).

use crate::run::RunId;

/// The iceoryx2 `global.prefix` every run of the project uses (file-name safe).
pub const PROJECT_PREFIX: &str = "mss_";

/// Environment variable that overrides [`PROJECT_PREFIX`] (tests isolate themselves with
/// it; a hand-started worker takes the prefix from `run.json` instead).
pub const PREFIX_ENV: &str = "MSS_IPC_PREFIX";

/// The services of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Publish–subscribe `[KappaWord]` with a [`crate::StepHeader`]: macro → all
    /// workers, one slice holding every fluid particle (2×2 or 3×3 each, row-major).
    Kappa,
    /// Publish–subscribe `[Stress]` with a [`crate::StepHeader`]: each worker → macro,
    /// the σ(p) of the worker's range.
    Sigma,
    /// Publish–subscribe `[Diagnostics]` with a [`crate::StepHeader`]: worker → macro,
    /// on request.
    Diagnostics,
    /// Publish–subscribe [`crate::ControlMsg`]: macro → workers (assign, checkpoint,
    /// swap, diagnostics request, shutdown).
    Control,
    /// Publish–subscribe [`crate::WorkerMsg`]: workers → macro (register, ready, ack,
    /// error).
    WorkerMsg,
    /// Event: the macro wakes the workers after it sent κ or a control message; workers
    /// hear the macro's death on it.
    WakeWorkers,
    /// Event: a worker wakes the macro after it sent σ(p), diagnostics or a message;
    /// the macro hears a worker's death on it.
    WakeMacro,
    /// Request–response [`crate::CommandMsg`] → [`crate::CommandReply`]: user commands
    /// (`mss swap`, `mss workers`) → the macro. Named with the macro's session id (in
    /// `RUN_DIR/status.json`), which outlives the worker pools a run starts; every run
    /// has it, in-process runs included.
    Command,
}

impl Channel {
    /// Every channel of a worker pool (the command service is the macro's own).
    pub const ALL: [Channel; 7] = [
        Channel::Kappa,
        Channel::Sigma,
        Channel::Diagnostics,
        Channel::Control,
        Channel::WorkerMsg,
        Channel::WakeWorkers,
        Channel::WakeMacro,
    ];

    fn suffix(self) -> &'static str {
        match self {
            Channel::Kappa => "kappa",
            Channel::Sigma => "sigma",
            Channel::Diagnostics => "diagnostics",
            Channel::Control => "control",
            Channel::WorkerMsg => "worker-msg",
            Channel::WakeWorkers => "wake-workers",
            Channel::WakeMacro => "wake-macro",
            Channel::Command => "command",
        }
    }
}

/// The iceoryx2 service name of `channel` in run `run`: `mss/<run id>/<channel>`.
pub fn service_name(run: RunId, channel: Channel) -> String {
    format!("mss/{run}/{}", channel.suffix())
}

/// The roles a node of a run plays.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The macro solver (one per run).
    Macro,
    /// A micro worker, told apart by its process id.
    Worker {
        /// The worker's process id.
        pid: u32,
    },
    /// A user command (`mss swap`, `mss workers`) talking to the macro.
    Command {
        /// The sender's process id.
        pid: u32,
    },
}

/// The iceoryx2 node name of a process in run `run` (shown by `mss services`).
pub fn node_name(run: RunId, role: Role) -> String {
    match role {
        Role::Macro => format!("mss/{run}/macro"),
        Role::Worker { pid } => format!("mss/{run}/worker/{pid}"),
        Role::Command { pid } => format!("mss/{run}/command/{pid}"),
    }
}

/// The run id inside a node or service name built here, if it is one.
pub fn run_of_name(name: &str) -> Option<RunId> {
    let rest = name.strip_prefix("mss/")?;
    let id = rest.split('/').next()?;
    id.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_the_run_and_are_distinct() {
        let a = RunId(0x1234);
        let b = RunId(0x1235);
        let mut all = Vec::new();
        for run in [a, b] {
            for ch in Channel::ALL.into_iter().chain([Channel::Command]) {
                let n = service_name(run, ch);
                assert!(n.len() < 255);
                assert_eq!(run_of_name(&n), Some(run));
                all.push(n);
            }
        }
        let count = all.len();
        all.sort();
        all.dedup();
        assert_eq!(all.len(), count);
        assert_eq!(node_name(a, Role::Macro), "mss/0000000000001234/macro");
        assert_eq!(run_of_name(&node_name(b, Role::Worker { pid: 7 })), Some(b));
        assert!(node_name(a, Role::Worker { pid: u32::MAX }).len() <= 128);
    }
}
