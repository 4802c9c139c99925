//! Checkpoint and handover files: a fixed header (magic, format version, kind, step,
//! epoch, CRC-32 and length of the body), then the body.
//!
//! A file is written to a temporary name beside its final one, flushed to disk and then
//! renamed, so a reader sees the whole file or none (a crash mid-write leaves only the
//! temporary, which nobody reads). Reading checks everything the header promises: a file
//! of another kind, another format version, a truncated body or a body whose checksum
//! does not match is refused with a message that names the file and the fault.
//!
//! Header, little endian, 40 bytes: `MSSSTATE`, format version (u32), kind (u32),
//! step (u64), epoch (u32), CRC-32 of the body (u32), body length (u64).

use std::io::Write;
use std::path::{Path, PathBuf};

/// The first bytes of every state file.
pub const MAGIC: [u8; 8] = *b"MSSSTATE";
/// The format version this build writes and reads. Bump it when the header or any
/// body's encoding changes (macro state, model states): older files are then refused
/// with a clear message instead of being misread.
pub const FORMAT_VERSION: u32 = 1;
/// Header length in bytes.
pub const HEADER_LEN: usize = 40;

/// What a state file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum FileKind {
    /// The macro solver's state (positions, velocities, run-loop accumulators).
    Macro = 1,
    /// The micro state of one particle range (a bincode `ModelState`).
    Micro = 2,
}

impl FileKind {
    fn from_code(c: u32) -> Option<Self> {
        [FileKind::Macro, FileKind::Micro]
            .into_iter()
            .find(|k| *k as u32 == c)
    }

    fn name(self) -> &'static str {
        match self {
            FileKind::Macro => "macro state",
            FileKind::Micro => "micro state",
        }
    }
}

/// The header of a state file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// Kind.
    pub kind: FileKind,
    /// Macro step the state belongs to (the next step to run).
    pub step: u64,
    /// Model epoch.
    pub epoch: u32,
    /// CRC-32 of the body.
    pub crc: u32,
    /// Body length.
    pub len: u64,
}

/// Why a state file cannot be written or used.
#[derive(Debug, thiserror::Error)]
pub enum StateFileError {
    /// An I/O error.
    #[error("{}: {err}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        err: std::io::Error,
    },
    /// Not a state file at all.
    #[error("{}: not an mss state file (bad magic)", path.display())]
    NotState {
        /// The file.
        path: PathBuf,
    },
    /// Written by a build with another format.
    #[error("{}: state format version {found}, this build reads version {FORMAT_VERSION}", path.display())]
    Version {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u32,
    },
    /// Another kind of file than expected.
    #[error("{}: holds {found}, expected {expected}", path.display())]
    Kind {
        /// The file.
        path: PathBuf,
        /// What it holds.
        found: String,
        /// What was expected.
        expected: &'static str,
    },
    /// Shorter than its header says.
    #[error("{}: truncated: {got} of {expected} body bytes", path.display())]
    Truncated {
        /// The file.
        path: PathBuf,
        /// Bytes promised.
        expected: u64,
        /// Bytes present.
        got: u64,
    },
    /// The body does not match its checksum.
    #[error("{}: checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is corrupt", path.display())]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The stored CRC.
        stored: u32,
        /// The CRC of the body read.
        computed: u32,
    },
    /// Consistent in itself but not what the reader needs (step, epoch, range, model).
    #[error("{}: {what}", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What does not match.
        what: String,
    },
    /// The body does not decode.
    #[error("{}: cannot decode: {what}", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        what: String,
    },
}

/// CRC-32 (IEEE) of `bytes`.
pub fn checksum(bytes: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(bytes);
    h.finalize()
}

fn encode_header(h: &Header) -> [u8; HEADER_LEN] {
    let mut b = [0u8; HEADER_LEN];
    b[..8].copy_from_slice(&MAGIC);
    b[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
    b[12..16].copy_from_slice(&(h.kind as u32).to_le_bytes());
    b[16..24].copy_from_slice(&h.step.to_le_bytes());
    b[24..28].copy_from_slice(&h.epoch.to_le_bytes());
    b[28..32].copy_from_slice(&h.crc.to_le_bytes());
    b[32..40].copy_from_slice(&h.len.to_le_bytes());
    b
}

fn decode_header(path: &Path, b: &[u8]) -> Result<Header, StateFileError> {
    if b.len() < HEADER_LEN || b[..8] != MAGIC {
        return Err(StateFileError::NotState {
            path: path.to_path_buf(),
        });
    }
    let u32_at = |i: usize| u32::from_le_bytes(b[i..i + 4].try_into().expect("4 bytes"));
    let u64_at = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().expect("8 bytes"));
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(StateFileError::Version {
            path: path.to_path_buf(),
            found: version,
        });
    }
    let kind = FileKind::from_code(u32_at(12)).ok_or_else(|| StateFileError::Kind {
        path: path.to_path_buf(),
        found: format!("unknown kind {}", u32_at(12)),
        expected: "a known kind",
    })?;
    Ok(Header {
        kind,
        step: u64_at(16),
        epoch: u32_at(24),
        crc: u32_at(28),
        len: u64_at(32),
    })
}

/// The temporary name a file is written under before the rename.
pub fn temporary(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Write `body` as a state file of `kind` at `path`, atomically (temporary file, flush
/// to disk, rename). Returns the header written.
pub fn write(
    path: &Path,
    kind: FileKind,
    step: u64,
    epoch: u32,
    body: &[u8],
) -> Result<Header, StateFileError> {
    let header = Header {
        kind,
        step,
        epoch,
        crc: checksum(body),
        len: body.len() as u64,
    };
    let tmp = temporary(path);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |err| StateFileError::Io { path: p, err }
    };
    {
        let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(&encode_header(&header)).map_err(io(&tmp))?;
        f.write_all(body).map_err(io(&tmp))?;
        f.sync_data().map_err(io(&tmp))?;
    }
    std::fs::rename(&tmp, path).map_err(io(path))?;
    Ok(header)
}

/// Read only the header of the state file at `path` (cheap: for listings).
pub fn read_header(path: &Path) -> Result<Header, StateFileError> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|err| StateFileError::Io {
        path: path.to_path_buf(),
        err,
    })?;
    let mut b = [0u8; HEADER_LEN];
    let mut got = 0;
    while got < HEADER_LEN {
        match f.read(&mut b[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(err) => {
                return Err(StateFileError::Io {
                    path: path.to_path_buf(),
                    err,
                });
            }
        }
    }
    decode_header(path, &b[..got])
}

/// Read and check the state file at `path`: it must be of `kind`, of this format
/// version, complete, and match its checksum. Returns the header and the body.
pub fn read(path: &Path, kind: FileKind) -> Result<(Header, Vec<u8>), StateFileError> {
    let mut bytes = std::fs::read(path).map_err(|err| StateFileError::Io {
        path: path.to_path_buf(),
        err,
    })?;
    let h = decode_header(path, &bytes)?;
    if h.kind != kind {
        return Err(StateFileError::Kind {
            path: path.to_path_buf(),
            found: h.kind.name().into(),
            expected: kind.name(),
        });
    }
    let got = (bytes.len() - HEADER_LEN) as u64;
    if got != h.len {
        return Err(StateFileError::Truncated {
            path: path.to_path_buf(),
            expected: h.len,
            got,
        });
    }
    bytes.drain(..HEADER_LEN);
    let computed = checksum(&bytes);
    if computed != h.crc {
        return Err(StateFileError::Checksum {
            path: path.to_path_buf(),
            stored: h.crc,
            computed,
        });
    }
    Ok((h, bytes))
}

/// Encode a state body (or a part a body nests). Every state body of the project goes
/// through [`encode`] and [`decode`], and through nothing else: the encoding (bincode 2,
/// standard configuration) is this one place, so a move to another format (postcard,
/// bitcode) changes these two functions and [`FORMAT_VERSION`], which makes older files
/// refused by name instead of misread.
pub fn encode<T: serde::Serialize>(value: &T) -> Result<Vec<u8>, String> {
    bincode::serde::encode_to_vec(value, bincode::config::standard()).map_err(|e| e.to_string())
}

/// Decode what [`encode`] wrote; bytes left over are an error.
pub fn decode<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let (v, used): (T, usize) =
        bincode::serde::decode_from_slice(bytes, bincode::config::standard())
            .map_err(|e| e.to_string())?;
    if used != bytes.len() {
        return Err(format!(
            "{} bytes left over after the value",
            bytes.len() - used
        ));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mss-state-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn round_trip_and_every_fault_is_named() {
        let d = dir("faults");
        let p = d.join("micro-000000000.bin");
        let body: Vec<u8> = (0..1000u32).flat_map(|i| i.to_le_bytes()).collect();
        let h = write(&p, FileKind::Micro, 12, 3, &body).unwrap();
        assert!(!temporary(&p).exists(), "the temporary is renamed");
        let (h2, b2) = read(&p, FileKind::Micro).unwrap();
        assert_eq!((h, b2.as_slice()), (h2, body.as_slice()));
        assert_eq!(read_header(&p).unwrap(), h);
        // Wrong kind.
        let e = read(&p, FileKind::Macro).unwrap_err().to_string();
        assert!(e.contains("holds micro state, expected macro state"), "{e}");
        // A flipped bit in the body.
        let mut bytes = std::fs::read(&p).unwrap();
        bytes[HEADER_LEN + 17] ^= 0x10;
        std::fs::write(&p, &bytes).unwrap();
        let e = read(&p, FileKind::Micro).unwrap_err().to_string();
        assert!(
            e.contains("checksum mismatch") && e.contains("corrupt"),
            "{e}"
        );
        // Truncated.
        bytes[HEADER_LEN + 17] ^= 0x10;
        std::fs::write(&p, &bytes[..bytes.len() - 5]).unwrap();
        let e = read(&p, FileKind::Micro).unwrap_err().to_string();
        assert!(e.contains("truncated: 3995 of 4000"), "{e}");
        // Another format version.
        bytes[8] = 99;
        std::fs::write(&p, &bytes).unwrap();
        let e = read(&p, FileKind::Micro).unwrap_err().to_string();
        assert!(
            e.contains("state format version 99, this build reads version 1"),
            "{e}"
        );
        // Not a state file.
        std::fs::write(&p, b"hello").unwrap();
        let e = read(&p, FileKind::Micro).unwrap_err().to_string();
        assert!(e.contains("not an mss state file"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
