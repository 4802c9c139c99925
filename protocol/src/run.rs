//! Run identity and the run file `RUN_DIR/run.json` that lets a worker attach to a run.

use crate::StatePlace;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The id of one run: 64 random bits, written as 16 hex digits in names and files.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RunId(pub u64);

impl RunId {
    /// A fresh id from the clock, the process id and a per-process counter, so two runs
    /// started in the same instant (tests, job arrays) still differ.
    pub fn generate() -> Self {
        use std::sync::atomic::{AtomicU64, Ordering};
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        let c = COUNTER.fetch_add(1, Ordering::Relaxed);
        let mut z = nanos ^ (u64::from(std::process::id()) << 40) ^ c.rotate_left(20);
        // SplitMix64 finaliser spreads the bits.
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        RunId(z ^ (z >> 31))
    }
}

impl std::fmt::Display for RunId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:016x}", self.0)
    }
}

impl std::str::FromStr for RunId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s.len() != 16 {
            return Err(format!("run id `{s}` must be 16 hex digits"));
        }
        u64::from_str_radix(s, 16)
            .map(RunId)
            .map_err(|e| format!("run id `{s}`: {e}"))
    }
}

impl Serialize for RunId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> Deserialize<'de> for RunId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// `RUN_DIR/run.json`: what a worker needs to attach to a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub struct RunInfo {
    /// The run id inside every service name.
    pub run_id: RunId,
    /// The iceoryx2 `global.prefix` of the run.
    pub prefix: String,
    /// [`crate::PROTOCOL_VERSION`] of the macro that wrote the file.
    pub protocol_version: u32,
    /// The iceoryx2 version (every process of a run must use the same one).
    pub iceoryx2_version: String,
    /// The model parameters of epoch 0, relative to the run directory.
    pub model_file: String,
    /// Number of fluid particles.
    pub particles: u64,
    /// Number of workers the macro waits for.
    pub workers: u32,
    /// Process id of the macro.
    pub macro_pid: u32,
}

/// The name of the run file inside a run directory.
pub const RUN_FILE: &str = "run.json";

/// The model parameter file of `epoch` inside a run directory (a swap writes a new one).
pub fn model_file_name(epoch: u32) -> String {
    format!("model-epoch-{epoch}.json")
}

/// The directory name of a state set: `step-SSSSSSSSSS-eEEE` (the step the state is at,
/// i.e. the next step to run, and the model epoch of the state).
pub fn state_dir_name(step: u64, epoch: u32) -> String {
    format!("step-{step:010}-e{epoch:03}")
}

/// The (step, epoch) of a state directory name written by [`state_dir_name`].
pub fn parse_state_dir_name(name: &str) -> Option<(u64, u32)> {
    let rest = name.strip_prefix("step-")?;
    let (s, e) = rest.split_once("-e")?;
    if s.len() != 10 || e.len() < 3 || !s.bytes().chain(e.bytes()).all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((s.parse().ok()?, e.parse().ok()?))
}

/// The directory of the state set of `place` at (`step`, `epoch`) in a run directory:
/// `checkpoints/step-…-e…` or `handover/step-…-e…`.
pub fn state_dir(run_dir: &Path, place: StatePlace, step: u64, epoch: u32) -> PathBuf {
    let parent = match place {
        StatePlace::Initial | StatePlace::Checkpoint => "checkpoints",
        StatePlace::Handover => "handover",
    };
    run_dir.join(parent).join(state_dir_name(step, epoch))
}

/// The directory a state set is written into before it is complete (then renamed to
/// [`state_dir`]): the same name with `.partial`.
pub fn partial_dir(dir: &Path) -> PathBuf {
    let mut name = dir.file_name().unwrap_or_default().to_os_string();
    name.push(".partial");
    dir.with_file_name(name)
}

/// The micro state file of the particle range starting at `first` in a state directory.
pub fn micro_file_name(first: u64) -> String {
    format!("micro-{first:09}.bin")
}

/// The first particle of a micro state file name written by [`micro_file_name`].
pub fn parse_micro_file_name(name: &str) -> Option<u64> {
    let d = name.strip_prefix("micro-")?.strip_suffix(".bin")?;
    (d.len() >= 9 && d.bytes().all(|b| b.is_ascii_digit()))
        .then(|| d.parse().ok())
        .flatten()
}

/// The macro state file in a checkpoint directory.
pub const MACRO_FILE: &str = "macro.bin";

/// Errors reading or writing the run file.
#[derive(Debug, thiserror::Error)]
pub enum RunFileError {
    /// I/O.
    #[error("{}: {err}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        err: std::io::Error,
    },
    /// Malformed content.
    #[error("{}: malformed run file: {err}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The error.
        err: serde_json::Error,
    },
    /// A run written by another protocol version.
    #[error("{}: written by protocol version {found}, this binary speaks version {}", path.display(), crate::PROTOCOL_VERSION)]
    Version {
        /// Path of the file.
        path: PathBuf,
        /// The version found.
        found: u32,
    },
}

impl RunInfo {
    /// Write `RUN_DIR/run.json` (through a temporary file, so a reader never sees half).
    pub fn write(&self, run_dir: &Path) -> Result<(), RunFileError> {
        let path = run_dir.join(RUN_FILE);
        let tmp = run_dir.join(".run.json.tmp");
        let text = serde_json::to_string_pretty(self).expect("RunInfo serializes");
        std::fs::write(&tmp, text).map_err(|e| RunFileError::Io {
            path: tmp.clone(),
            err: e,
        })?;
        std::fs::rename(&tmp, &path).map_err(|e| RunFileError::Io { path, err: e })
    }

    /// Read `RUN_DIR/run.json` and check its protocol version.
    pub fn read(run_dir: &Path) -> Result<Self, RunFileError> {
        let path = run_dir.join(RUN_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| RunFileError::Io {
            path: path.clone(),
            err: e,
        })?;
        let info: RunInfo = serde_json::from_str(&text).map_err(|e| RunFileError::Parse {
            path: path.clone(),
            err: e,
        })?;
        if info.protocol_version != crate::PROTOCOL_VERSION {
            return Err(RunFileError::Version {
                path,
                found: info.protocol_version,
            });
        }
        Ok(info)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn state_names_round_trip() {
        let n = state_dir_name(1234, 2);
        assert_eq!(n, "step-0000001234-e002");
        assert_eq!(parse_state_dir_name(&n), Some((1234, 2)));
        assert_eq!(parse_state_dir_name("step-0000001234-e002.partial"), None);
        assert_eq!(parse_state_dir_name("step-12-e002"), None);
        let f = micro_file_name(100);
        assert_eq!(f, "micro-000000100.bin");
        assert_eq!(parse_micro_file_name(&f), Some(100));
        assert_eq!(parse_micro_file_name("micro-000000100.bin.tmp"), None);
        let d = state_dir(Path::new("/r"), StatePlace::Checkpoint, 5, 1);
        assert_eq!(d, Path::new("/r/checkpoints/step-0000000005-e001"));
        assert_eq!(
            partial_dir(&d),
            Path::new("/r/checkpoints/step-0000000005-e001.partial")
        );
    }
}
