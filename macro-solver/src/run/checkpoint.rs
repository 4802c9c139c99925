//! Checkpoints: the full state of a run in `RUN_DIR/checkpoints/step-S-eE/`,
//! from which `mss resume`, crash recovery, a pool resize and a model swap continue.
//!
//! A checkpoint directory holds `macro.bin` (positions, velocities, step, time, the model
//! of the epoch and every accumulator of the run loop: centreline series, l2 sums,
//! density statistics, time averages, the VTK series index, the byte lengths of the
//! appended CSV files) and one `micro-FFFFFFFFF.bin` per particle range (each range's
//! native model state, written by the worker that holds it, or by the macro for an
//! in-process model). Every file is a `micro_pool::state_file` (format version, CRC-32,
//! written then renamed); the macro file lists the micro files with their checksums.
//! The set is written into `step-S-eE.partial/` and that directory is renamed when
//! complete, so a directory without `.partial` is always whole. The last [`KEEP`]
//! complete checkpoints stay; older ones and leftover partial ones are removed.
//!
//! Reading checks everything before anything is used: the file headers (kind, version,
//! step, epoch), every checksum, the manifest against the files present, the particle
//! ranges (contiguous from 0 to the particle count) and that the checkpoint belongs to
//! this run directory (its resolved config equals `RUN_DIR/config.toml`). A checkpoint
//! that fails any check is reported and the previous one is used.

use crate::coupling::{Coupling, CouplingError};
use micro_pool::math::{Real, Vec2};
use micro_pool::state_file::{self, FileKind};
use protocol::{MACRO_FILE, StatePlace};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Complete checkpoints a run keeps.
pub const KEEP: usize = 2;

/// One micro state file of a checkpoint, as the macro file lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct MicroFile {
    /// First particle of the range.
    pub first: usize,
    /// Particles in the range.
    pub count: usize,
    /// CRC-32 of the file body.
    pub crc: u32,
    /// Body length (bytes).
    pub len: u64,
}

impl From<micro_pool::handover::Written> for MicroFile {
    fn from(w: micro_pool::handover::Written) -> Self {
        MicroFile {
            first: w.first,
            count: w.count,
            crc: w.crc,
            len: w.len,
        }
    }
}

/// The macro side of a checkpoint (`macro.bin`, bincode).
#[derive(Serialize, Deserialize)]
pub struct MacroState {
    /// The config text the run was started from.
    pub config_text: String,
    /// Where that text came from.
    pub config_source: String,
    /// The resolved config (`RUN_DIR/config.toml` of the run that wrote it).
    pub resolved_config: String,
    /// Fluid particles.
    pub particles: usize,
    /// The next step to run.
    pub step: u64,
    /// Its time t_step (τe).
    pub time: Real,
    /// Model epoch.
    pub epoch: u32,
    /// The model of the epoch, as JSON (its serde form is internally tagged).
    pub model: String,
    /// `--workers` as the run last used it.
    pub workers: Option<usize>,
    /// `--external-workers` as the run last used it.
    pub external_workers: Option<usize>,
    /// Fluid positions.
    pub x: Vec<Vec2>,
    /// Fluid velocities.
    pub v: Vec<Vec2>,
    /// The run loop's accumulators.
    pub acc: crate::run::Accumulators,
    /// What the coupling keeps on the macro side (multi-rate windows), encoded.
    pub coupling_state: Option<Vec<u8>>,
    /// The micro state files.
    pub micro: Vec<MicroFile>,
}

/// A complete checkpoint on disk.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// Its step (the next step to run).
    pub step: u64,
    /// Its model epoch.
    pub epoch: u32,
    /// Its directory.
    pub dir: PathBuf,
}

/// Why a checkpoint or handover could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// The directory or a file could not be written.
    #[error("cannot write {}: {err}", path.display())]
    Io {
        /// Where.
        path: PathBuf,
        /// Why.
        err: std::io::Error,
    },
    /// A state file could not be written.
    #[error(transparent)]
    File(#[from] micro_pool::state_file::StateFileError),
    /// The micro side failed to write its files.
    #[error("writing the micro state: {0}")]
    Coupling(#[from] CouplingError),
}

/// Complete checkpoints in `run_dir`, newest first.
pub fn list(run_dir: &Path) -> Vec<Found> {
    let parent = run_dir.join("checkpoints");
    let mut v: Vec<Found> = std::fs::read_dir(&parent)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .filter(|e| e.path().is_dir())
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let (step, epoch) = protocol::parse_state_dir_name(&name)?;
                    Some(Found {
                        step,
                        epoch,
                        dir: e.path(),
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    v.sort_by_key(|f| std::cmp::Reverse((f.step, f.epoch)));
    v
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |err| WriteError::Io {
        path: path.to_path_buf(),
        err,
    }
}

/// Write the micro state of `coupling` as the state set of `place` at (`step`, `epoch`):
/// into the partial directory, then `finish` (which may add files to it, like the macro
/// file), then the rename. Returns the final directory and the micro files.
pub fn write_set(
    run_dir: &Path,
    coupling: &mut dyn Coupling,
    place: StatePlace,
    step: u64,
    epoch: u32,
    neutral: bool,
    finish: impl FnOnce(&Path, &[MicroFile]) -> Result<(), WriteError>,
) -> Result<(PathBuf, Vec<MicroFile>), WriteError> {
    let dir = protocol::state_dir(run_dir, place, step, epoch);
    let partial = protocol::partial_dir(&dir);
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
    }
    std::fs::create_dir_all(&partial).map_err(io(&partial))?;
    let micro: Vec<MicroFile> = coupling
        .save_state(run_dir, place, step, epoch, neutral)?
        .into_iter()
        .map(MicroFile::from)
        .collect();
    finish(&partial, &micro)?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::rename(&partial, &dir).map_err(io(&dir))?;
    Ok((dir, micro))
}

/// Write a checkpoint at (`step`, `epoch`): the micro files, then `macro.bin` from
/// `state` (its `micro` list filled in here), then the rename; then prune to [`KEEP`].
pub fn write(
    run_dir: &Path,
    coupling: &mut dyn Coupling,
    mut state: MacroState,
) -> Result<Found, WriteError> {
    let (step, epoch) = (state.step, state.epoch);
    let (dir, _) = write_set(
        run_dir,
        coupling,
        StatePlace::Checkpoint,
        step,
        epoch,
        false,
        |partial, micro| {
            state.micro = micro.to_vec();
            let body = state_file::encode(&state).expect("the macro state encodes");
            state_file::write(
                &partial.join(MACRO_FILE),
                FileKind::Macro,
                step,
                epoch,
                &body,
            )?;
            Ok(())
        },
    )?;
    prune(run_dir);
    Ok(Found { step, epoch, dir })
}

/// Remove all but the newest [`KEEP`] complete checkpoints, and partial ones.
pub fn prune(run_dir: &Path) {
    for old in list(run_dir).into_iter().skip(KEEP) {
        let _ = std::fs::remove_dir_all(&old.dir);
    }
    if let Ok(rd) = std::fs::read_dir(run_dir.join("checkpoints")) {
        for e in rd.filter_map(|e| e.ok()) {
            if e.file_name().to_string_lossy().ends_with(".partial") {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
}

/// Read and check one checkpoint: every file, checksum and range, and (when given) that
/// its resolved config is `expect_config`. The error says what is wrong.
pub fn read(found: &Found, expect_config: Option<&str>) -> Result<MacroState, String> {
    let path = found.dir.join(MACRO_FILE);
    let (h, body) = state_file::read(&path, FileKind::Macro).map_err(|e| e.to_string())?;
    let ms: MacroState =
        state_file::decode(&body).map_err(|e| format!("{}: cannot decode: {e}", path.display()))?;
    if let Some(cfg) = expect_config
        && cfg != ms.resolved_config
    {
        return Err(format!(
            "{}: belongs to another run (its config differs from config.toml in the run directory)",
            path.display()
        ));
    }
    if (h.step, h.epoch) != (found.step, found.epoch) {
        return Err(format!(
            "{}: written at step {} epoch {}, its directory says step {} epoch {}",
            path.display(),
            h.step,
            h.epoch,
            found.step,
            found.epoch
        ));
    }
    if (ms.step, ms.epoch) != (h.step, h.epoch) {
        return Err(format!("{}: inconsistent macro state", path.display()));
    }
    if ms.x.len() != ms.particles || ms.v.len() != ms.particles {
        return Err(format!(
            "{}: {} positions and {} velocities for {} particles",
            path.display(),
            ms.x.len(),
            ms.v.len(),
            ms.particles
        ));
    }
    let mut next = 0;
    for m in &ms.micro {
        if m.first != next || m.count == 0 {
            return Err(format!(
                "{}: micro ranges are not contiguous at particle {next}",
                path.display()
            ));
        }
        next = m.first + m.count;
        let p = found.dir.join(protocol::micro_file_name(m.first as u64));
        let (mh, _) = state_file::read(&p, FileKind::Micro).map_err(|e| e.to_string())?;
        if (mh.step, mh.epoch) != (found.step, found.epoch) {
            return Err(format!(
                "{}: written at step {} epoch {}, the checkpoint is at step {} epoch {}",
                p.display(),
                mh.step,
                mh.epoch,
                found.step,
                found.epoch
            ));
        }
        if (mh.crc, mh.len) != (m.crc, m.len) {
            return Err(format!(
                "{}: not the file the checkpoint was written with (checksum {:08x}, {} bytes; expected {:08x}, {} bytes)",
                p.display(),
                mh.crc,
                mh.len,
                m.crc,
                m.len
            ));
        }
    }
    if next != ms.particles {
        return Err(format!(
            "{}: micro ranges cover {next} of {} particles",
            path.display(),
            ms.particles
        ));
    }
    let on_disk = micro_pool::handover::files(&found.dir).map_err(|e| e.to_string())?;
    if on_disk.len() != ms.micro.len() {
        return Err(format!(
            "{}: {} micro state files, the checkpoint lists {}",
            found.dir.display(),
            on_disk.len(),
            ms.micro.len()
        ));
    }
    Ok(ms)
}

/// The newest usable checkpoint of `run_dir` (see [`read`]), with a line for every newer
/// one that was refused and why.
pub fn latest(
    run_dir: &Path,
    expect_config: Option<&str>,
) -> Result<(MacroState, Found, Vec<String>), String> {
    let mut refused = Vec::new();
    for f in list(run_dir) {
        match read(&f, expect_config) {
            Ok(ms) => return Ok((ms, f, refused)),
            Err(why) => refused.push(format!(
                "checkpoint {} refused: {why}",
                f.dir.file_name().unwrap_or_default().to_string_lossy()
            )),
        }
    }
    Err(if refused.is_empty() {
        format!("no checkpoint in {}", run_dir.join("checkpoints").display())
    } else {
        format!(
            "no usable checkpoint in {}: {}",
            run_dir.join("checkpoints").display(),
            refused.join("; ")
        )
    })
}
