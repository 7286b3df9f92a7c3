//! The checkpoint file format shared by the learner and the discriminator, and the folder of
//! checkpoints a process keeps.
//!
//! A file is a 24-byte header (magic `MAGCKPT1`, format version u32, kind u32, body length u64)
//! followed by the body and its CRC32 (u32, little endian). The body is bincode of
//! [`Checkpoint`]: named binary sections (network and optimizer records, normaliser, RNG
//! states, counters) that the owner encodes and decodes itself, plus the config as TOML text.
//!
//! Durability (see `reliability.md`): files are written with [`crate::atomic_file`], named by
//! update count, and the newest `keep` are kept; loading takes the newest file that passes its
//! checks and reports the damaged ones it skipped, so a crash or a bad disk block in the newest
//! checkpoint falls back to the previous one.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::atomic_file;

const MAGIC: &[u8; 8] = b"MAGCKPT1";
/// Version of the container layout; bump on any change to [`Checkpoint`] or the header.
pub const FORMAT_VERSION: u32 = 1;
const HEADER: usize = 24;
const EXTENSION: &str = "ckpt";
/// Largest body a checkpoint may declare: a sanity bound against corrupt length fields.
const MAX_BODY: u64 = 1 << 31;

/// Which process wrote a checkpoint; a learner never loads a discriminator's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CheckpointKind {
    Ppo = 1,
    Sac = 2,
    Discriminator = 3,
}

impl CheckpointKind {
    fn from_u32(v: u32) -> Option<Self> {
        [Self::Ppo, Self::Sac, Self::Discriminator].into_iter().find(|k| *k as u32 == v)
    }
}

impl std::fmt::Display for CheckpointKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Ppo => "ppo",
            Self::Sac => "sac",
            Self::Discriminator => "discriminator",
        })
    }
}

/// The contents of one checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Updates done when it was written; also its file name.
    pub updates: u64,
    /// The owner's resolved config, as TOML.
    pub config: String,
    /// Named sections in the owner's own encodings.
    pub sections: Vec<(String, Vec<u8>)>,
}

impl Checkpoint {
    /// The section called `name`.
    pub fn section(&self, name: &str) -> Result<&[u8], CheckpointError> {
        self.sections
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
            .ok_or_else(|| CheckpointError::MissingSection(name.to_owned()))
    }
}

/// Why a checkpoint could not be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("checkpoint {}: {problem}", path.display())]
    Damaged { path: PathBuf, problem: String },
    #[error("checkpoint {}: format version {found}, this build reads version {FORMAT_VERSION}", path.display())]
    Version { path: PathBuf, found: u32 },
    #[error("checkpoint {}: written by a {found} process, expected {expected}", path.display())]
    Kind { path: PathBuf, found: String, expected: CheckpointKind },
    #[error("checkpoint has no section '{0}'")]
    MissingSection(String),
    #[error("checkpoint section '{section}': {problem}")]
    Section { section: String, problem: String },
    #[error("checkpoint does not fit this run: {0}")]
    Mismatch(String),
    #[error("no loadable checkpoint in {}: {}", dir.display(), damaged.join("; "))]
    NoneLoadable { dir: PathBuf, damaged: Vec<String> },
}

/// Encodes a checkpoint into its file bytes.
pub fn encode(kind: CheckpointKind, ck: &Checkpoint) -> Vec<u8> {
    let body = bincode::serde::encode_to_vec(ck, bincode::config::standard()).expect("checkpoint encodes");
    let mut out = Vec::with_capacity(HEADER + body.len() + 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(kind as u32).to_le_bytes());
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32fast::hash(&body).to_le_bytes());
    out
}

/// Decodes file bytes, checking magic, version, kind, length and CRC.
pub fn decode(path: &Path, kind: CheckpointKind, bytes: &[u8]) -> Result<Checkpoint, CheckpointError> {
    let damaged = |problem: String| CheckpointError::Damaged { path: path.to_owned(), problem };
    if bytes.len() < HEADER + 4 || &bytes[..8] != MAGIC {
        return Err(damaged("not a mag checkpoint (bad magic or too short)".into()));
    }
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
    let version = u32_at(8);
    if version != FORMAT_VERSION {
        return Err(CheckpointError::Version { path: path.to_owned(), found: version });
    }
    let found = u32_at(12);
    if found != kind as u32 {
        let found =
            CheckpointKind::from_u32(found).map_or_else(|| format!("unknown ({found})"), |k| k.to_string());
        return Err(CheckpointError::Kind { path: path.to_owned(), found, expected: kind });
    }
    let len = u64::from_le_bytes(bytes[16..24].try_into().expect("8 bytes"));
    if len > MAX_BODY || bytes.len() as u64 != HEADER as u64 + len + 4 {
        return Err(damaged(format!("declares {len} body bytes, the file holds {}", bytes.len())));
    }
    let body = &bytes[HEADER..HEADER + len as usize];
    let crc = u32_at(HEADER + len as usize);
    // Under the fuzzer the checksum is not enforced, so that it reaches the body decoder.
    if crc32fast::hash(body) != crc && !cfg!(fuzzing) {
        return Err(damaged("checksum mismatch".into()));
    }
    let config = bincode::config::standard().with_limit::<{ MAX_BODY as usize }>();
    let (ck, used): (Checkpoint, usize) =
        bincode::serde::decode_from_slice(body, config).map_err(|e| damaged(format!("body: {e}")))?;
    if used != body.len() {
        return Err(damaged("trailing bytes after the body".into()));
    }
    Ok(ck)
}

/// A folder of checkpoints of one kind, newest kept and `keep - 1` before it.
#[derive(Debug, Clone)]
pub struct CheckpointDir {
    dir: PathBuf,
    kind: CheckpointKind,
    keep: usize,
}

/// A checkpoint loaded from a folder, with the newer files that had to be skipped.
#[derive(Debug)]
pub struct Loaded {
    pub checkpoint: Checkpoint,
    pub path: PathBuf,
    /// Newer files that failed their checks, each with why.
    pub skipped: Vec<String>,
}

impl CheckpointDir {
    /// `keep` is at least 2, so that a damaged newest file has a predecessor.
    pub fn new(dir: impl Into<PathBuf>, kind: CheckpointKind, keep: usize) -> Self {
        Self { dir: dir.into(), kind, keep: keep.max(2) }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path_of(&self, updates: u64) -> PathBuf {
        self.dir.join(format!("{}-{updates:010}.{EXTENSION}", self.kind))
    }

    /// Checkpoint files of this kind, oldest first.
    pub fn list(&self) -> Result<Vec<PathBuf>, CheckpointError> {
        let io = |source| CheckpointError::Io { path: self.dir.clone(), source };
        let entries = match std::fs::read_dir(&self.dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(io(e)),
        };
        let prefix = format!("{}-", self.kind);
        let mut files = Vec::new();
        for entry in entries {
            let path = entry.map_err(io)?.path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default();
            if name.starts_with(&prefix) && name.ends_with(&format!(".{EXTENSION}")) {
                files.push(path);
            }
        }
        files.sort();
        Ok(files)
    }

    /// Writes `ck` crash-safely, then removes all but the newest `keep` files. Returns the path.
    pub fn save(&self, ck: &Checkpoint) -> Result<PathBuf, CheckpointError> {
        let path = self.path_of(ck.updates);
        atomic_file::write(&path, &encode(self.kind, ck))
            .map_err(|source| CheckpointError::Io { path: path.clone(), source })?;
        let files = self.list()?;
        for old in files.iter().take(files.len().saturating_sub(self.keep)) {
            std::fs::remove_file(old).map_err(|source| CheckpointError::Io { path: old.clone(), source })?;
        }
        Ok(path)
    }

    /// The newest checkpoint that loads, or `None` when the folder holds none at all.
    /// Version and kind mismatches are errors at once: falling back would silently resume an
    /// older run state from a file that is not damaged but foreign.
    pub fn load_latest(&self) -> Result<Option<Loaded>, CheckpointError> {
        let files = self.list()?;
        if files.is_empty() {
            return Ok(None);
        }
        let mut skipped = Vec::new();
        for path in files.iter().rev() {
            let result = std::fs::read(path)
                .map_err(|source| CheckpointError::Io { path: path.clone(), source })
                .and_then(|bytes| decode(path, self.kind, &bytes));
            match result {
                Ok(checkpoint) => return Ok(Some(Loaded { checkpoint, path: path.clone(), skipped })),
                Err(e @ (CheckpointError::Version { .. } | CheckpointError::Kind { .. })) => return Err(e),
                Err(e) => skipped.push(e.to_string()),
            }
        }
        Err(CheckpointError::NoneLoadable { dir: self.dir.clone(), damaged: skipped })
    }

    /// What a process resumes from: the newest loadable checkpoint, with a warning for every
    /// damaged file passed over and a line naming the one used (`who resumes from PATH`).
    pub fn resume(&self, who: &str) -> Result<Option<Checkpoint>, CheckpointError> {
        let Some(l) = self.load_latest()? else { return Ok(None) };
        for s in &l.skipped {
            tracing::warn!("skipped a damaged checkpoint: {s}");
        }
        tracing::info!("{who} resumes from {}", l.path.display());
        Ok(Some(l.checkpoint))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(updates: u64) -> Checkpoint {
        Checkpoint {
            updates,
            config: "x = 1\n".into(),
            sections: vec![("weights".into(), vec![1, 2, 3]), ("rng".into(), vec![9; 40])],
        }
    }

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mag-ckpt-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn round_trip_keeps_every_section() {
        let bytes = encode(CheckpointKind::Ppo, &sample(7));
        let back = decode(Path::new("x"), CheckpointKind::Ppo, &bytes).unwrap();
        assert_eq!(back, sample(7));
        assert_eq!(back.section("rng").unwrap(), &[9; 40][..]);
        assert!(matches!(back.section("nope"), Err(CheckpointError::MissingSection(_))));
    }

    #[test]
    fn every_flipped_bit_is_detected() {
        let bytes = encode(CheckpointKind::Sac, &sample(3));
        for i in 0..bytes.len() {
            for bit in [0, 5] {
                let mut b = bytes.clone();
                b[i] ^= 1 << bit;
                assert!(decode(Path::new("x"), CheckpointKind::Sac, &b).is_err(), "byte {i} bit {bit}");
            }
        }
        for cut in [0, 10, HEADER, bytes.len() - 1] {
            assert!(decode(Path::new("x"), CheckpointKind::Sac, &bytes[..cut]).is_err());
        }
    }

    #[test]
    fn other_version_or_kind_is_named_in_the_error() {
        let mut bytes = encode(CheckpointKind::Ppo, &sample(1));
        let e = decode(Path::new("a.ckpt"), CheckpointKind::Sac, &bytes).unwrap_err().to_string();
        assert!(e.contains("a.ckpt") && e.contains("ppo") && e.contains("sac"), "{e}");
        bytes[8] = 9;
        let e = decode(Path::new("a.ckpt"), CheckpointKind::Ppo, &bytes).unwrap_err().to_string();
        assert!(e.contains("format version 9") && e.contains(&FORMAT_VERSION.to_string()), "{e}");
    }

    #[test]
    fn folder_keeps_the_newest_and_falls_back_past_a_damaged_file() {
        let d = tmp("dir");
        let dir = CheckpointDir::new(&d, CheckpointKind::Ppo, 2);
        assert!(dir.load_latest().unwrap().is_none());
        for u in [1, 2, 3] {
            dir.save(&sample(u)).unwrap();
        }
        let files = dir.list().unwrap();
        assert_eq!(files.len(), 2);
        assert_eq!(dir.load_latest().unwrap().unwrap().checkpoint.updates, 3);
        // Damage the newest: the previous one is used, and the skip is reported.
        let mut bytes = std::fs::read(&files[1]).unwrap();
        let n = bytes.len();
        bytes[n / 2] ^= 0xff;
        std::fs::write(&files[1], &bytes).unwrap();
        let loaded = dir.load_latest().unwrap().unwrap();
        assert_eq!(loaded.checkpoint.updates, 2);
        assert_eq!(loaded.skipped.len(), 1);
        assert!(loaded.skipped[0].contains("checksum"), "{:?}", loaded.skipped);
        // Both damaged: a clear error naming the folder.
        std::fs::write(&files[0], b"junk").unwrap();
        let e = dir.load_latest().unwrap_err().to_string();
        assert!(e.contains("no loadable checkpoint"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
