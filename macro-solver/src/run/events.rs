//! RUN_DIR/events.jsonl: what happened to a run, one JSON object per line, for scripts and
//! tests (run.log says the same for a person).
//!
//! Each line is a [`Record`]: wall seconds since the session started, the step and time
//! the run stood at, and the [`Event`] under the key `event`. A resumed run appends to the
//! same file.

use crate::coupling::LostHow;
use micro_pool::math::Real;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One line of events.jsonl.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Wall seconds since this session of the run started.
    pub wall_s: Real,
    /// The step the run stood at (the next step to run).
    pub step: u64,
    /// Its time, τe.
    pub time: Real,
    /// What happened.
    #[serde(flatten)]
    pub event: Event,
}

/// What happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case")]
pub enum Event {
    /// A session began: a fresh run (`resumed` false) or `mss resume`.
    Started {
        /// Scene name.
        scene: String,
        /// A resumed run.
        resumed: bool,
    },
    /// A micro coupling is in place (at the start, after a swap, resize or rollback).
    Micro {
        /// Model kind (`slip-link`, `rolie-poly`, ...).
        model: String,
        /// `in-process` or `iceoryx2`.
        backend: String,
        /// (index, pid) of each worker process; empty in-process.
        workers: Vec<(usize, u32)>,
        /// The coupling in words, as run.log says it.
        description: String,
    },
    /// A checkpoint was written.
    Checkpoint {
        /// Why (`start`, `scheduled`, `before the swap`, ...).
        why: String,
        /// Model epoch.
        epoch: u32,
        /// Its directory.
        dir: String,
    },
    /// The micro model was swapped.
    Swap {
        /// `command` or `scheduled at t = …`.
        reason: String,
        /// Model before.
        from: String,
        /// Model after.
        to: String,
        /// How the state crossed: `native` (same model) or `model-neutral` (a conversion).
        state: String,
        /// The new model epoch.
        epoch: u32,
    },
    /// The worker pool was resized.
    Resized {
        /// Workers now (0: in-process).
        workers: usize,
    },
    /// A user command (`mss swap`, `mss workers`) was answered.
    Command {
        /// Done (true) or refused.
        ok: bool,
        /// The reply.
        text: String,
    },
    /// A worker was lost; the run restarts from its last checkpoint after `wait_s`.
    WorkerLost {
        /// How.
        how: LostHow,
        /// (index, pid) of the workers concerned.
        workers: Vec<(usize, u32)>,
        /// The account of it.
        message: String,
        /// This restart's number since the last checkpoint.
        restart: u32,
        /// `faults.max-recoveries`.
        max: u32,
        /// The back-off before the restart, s.
        wait_s: Real,
        /// The checkpoint step it restarts from.
        from_step: u64,
    },
    /// The run is back at a checkpoint with fresh workers (`step` is the checkpoint's).
    RolledBack,
    /// The run stopped on an error.
    Stopped {
        /// The error's class (as status.json's `failure.class`), or `worker-lost`.
        class: String,
        /// The message.
        message: String,
    },
    /// SIGINT/SIGTERM stopped the run after a final checkpoint.
    Interrupted {
        /// The signal's name.
        signal: String,
    },
    /// The run reached its end time.
    Finished,
}

/// The file's name in a run directory.
pub const FILE: &str = "events.jsonl";

/// Read RUN_DIR/events.jsonl (a missing file is no events; a bad line is an error naming
/// the file and line).
pub fn read(run_dir: &Path) -> anyhow::Result<Vec<Record>> {
    let path = run_dir.join(FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => anyhow::bail!("{}: cannot read: {e}", path.display()),
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map_err(|e| anyhow::anyhow!("{}: line {}: {e}", path.display(), i + 1))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_through_a_line() {
        let r = Record {
            wall_s: 1.5,
            step: 500,
            time: 2.0,
            event: Event::WorkerLost {
                how: LostHow::Signal(9),
                workers: vec![(1, 4242)],
                message: "worker 1 was killed".into(),
                restart: 1,
                max: 2,
                wait_s: 0.05,
                from_step: 500,
            },
        };
        let line = serde_json::to_string(&r).unwrap();
        assert!(line.contains("\"event\":\"worker-lost\""), "{line}");
        assert!(line.contains("\"how\":{\"signal\":9}"), "{line}");
        assert_eq!(serde_json::from_str::<Record>(&line).unwrap(), r);
        let done: Record =
            serde_json::from_str(r#"{"wall_s":3.0,"step":10,"time":0.5,"event":"finished"}"#)
                .unwrap();
        assert_eq!(done.event, Event::Finished);
    }
}
