//! Demonstration files: the expert's state-action trajectories that GAIL imitates.
//!
//! Layout (all integers and floats little-endian):
//!
//! | field | bytes |
//! |---|---|
//! | magic `MAGDEMO\0` | 8 |
//! | format version (u32) | 4 |
//! | observation size, action size (u32 each) | 8 |
//! | scene config hash (u64) | 8 |
//! | scene name length (u16) and UTF-8 bytes | 2 + n |
//! | episodes, steps (u64 each) | 16 |
//! | per step: observation (f32 x obs), action (f32 x act), reward (f32), flags (u8: bit 0 terminated, bit 1 truncated) | steps x (4 (obs + act + 1) + 1) |
//! | CRC32 of everything before it (u32) | 4 |
//!
//! A file holds whole episodes only: its last step is terminated or truncated. Reading checks the
//! magic, version, sizes, exact length, checksum and every value before anything is returned, so a
//! truncated, corrupted or foreign file is an error that names the file and the problem.

use std::path::{Path, PathBuf};

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

const MAGIC: &[u8; 8] = b"MAGDEMO\0";
/// Observation and action sizes above this are refused before any size arithmetic.
const MAX_DIM: u32 = 4096;
const FLAG_TERMINATED: u8 = 1;
const FLAG_TRUNCATED: u8 = 2;

/// What a demonstration file says about itself.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DemoHeader {
    /// Floats per observation.
    pub obs_dim: usize,
    /// Floats per action.
    pub act_dim: usize,
    /// Name of the scene the demonstrations were recorded in.
    pub scene: String,
    /// Hash of the resolved scene config (see `mag_protocol::hash`).
    pub scene_hash: u64,
}

/// A set of demonstrations, stored step by step in flat arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstrations {
    pub header: DemoHeader,
    /// `len() * obs_dim` observations.
    pub observations: Vec<f32>,
    /// `len() * act_dim` actions.
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
}

/// What is wrong with the bytes of a demonstration file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DemoProblem {
    #[error("not a mag demonstration file (bad magic bytes)")]
    BadMagic,
    #[error("format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion { found: u32, supported: u32 },
    #[error("the file is truncated: {needed} bytes needed, {found} present")]
    Truncated { needed: u64, found: u64 },
    #[error("{extra} unexpected bytes after the last step")]
    TrailingBytes { extra: u64 },
    #[error("checksum mismatch (stored {stored:#010x}, computed {computed:#010x}): the file is corrupted")]
    Checksum { stored: u32, computed: u32 },
    #[error("the scene name is not valid UTF-8")]
    SceneName,
    #[error("{what} size {found} is out of range (1..={MAX_DIM})")]
    DimOutOfRange { what: &'static str, found: u32 },
    #[error("observation size {found} differs from the expected {expected}")]
    ObsDim { found: usize, expected: usize },
    #[error("action size {found} differs from the expected {expected}")]
    ActDim { found: usize, expected: usize },
    #[error(
        "recorded in scene '{scene}' with config hash {found:#018x}, but this run's scene config hashes to {expected:#018x}"
    )]
    SceneHash { scene: String, found: u64, expected: u64 },
    #[error("the header counts {header} episodes but the steps close {found}")]
    EpisodeCount { header: u64, found: u64 },
    #[error("the file holds no steps")]
    Empty,
    #[error("the last episode is not closed (its final step is neither terminated nor truncated)")]
    Unclosed,
    #[error("step {step} has invalid flags {flags:#04x}")]
    Flags { step: u64, flags: u8 },
    #[error("step {step} holds a non-finite value")]
    NonFinite { step: u64 },
    #[error("a step of {found} floats does not fit the header's {expected}")]
    StepShape { found: usize, expected: usize },
}

/// A demonstration file that could not be read or written, with the file named.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("demonstration file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("demonstration file {}: {problem}", path.display())]
    Invalid { path: PathBuf, problem: DemoProblem },
}

impl Demonstrations {
    /// An empty set for the given header.
    pub fn new(header: DemoHeader) -> Self {
        Self {
            header,
            observations: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
        }
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Number of episodes (steps that end one).
    pub fn episodes(&self) -> u64 {
        self.terminated.iter().zip(&self.truncated).filter(|(t, u)| **t || **u).count() as u64
    }

    /// Appends one step.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        terminated: bool,
        truncated: bool,
    ) -> Result<(), DemoProblem> {
        if obs.len() != self.header.obs_dim {
            return Err(DemoProblem::StepShape { found: obs.len(), expected: self.header.obs_dim });
        }
        if action.len() != self.header.act_dim {
            return Err(DemoProblem::StepShape { found: action.len(), expected: self.header.act_dim });
        }
        let step = self.len() as u64;
        if !(obs.iter().chain(action).all(|v| v.is_finite()) && reward.is_finite()) {
            return Err(DemoProblem::NonFinite { step });
        }
        self.observations.extend_from_slice(obs);
        self.actions.extend_from_slice(action);
        self.rewards.push(reward);
        self.terminated.push(terminated);
        self.truncated.push(truncated);
        Ok(())
    }

    /// Observation of step `i`.
    pub fn observation(&self, i: usize) -> &[f32] {
        let d = self.header.obs_dim;
        &self.observations[i * d..(i + 1) * d]
    }

    /// Action of step `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        let d = self.header.act_dim;
        &self.actions[i * d..(i + 1) * d]
    }

    /// Refuses demonstrations recorded for another observation or action size or scene config.
    pub fn check_matches(&self, obs_dim: usize, act_dim: usize, scene_hash: u64) -> Result<(), DemoProblem> {
        let h = &self.header;
        if h.obs_dim != obs_dim {
            return Err(DemoProblem::ObsDim { found: h.obs_dim, expected: obs_dim });
        }
        if h.act_dim != act_dim {
            return Err(DemoProblem::ActDim { found: h.act_dim, expected: act_dim });
        }
        if h.scene_hash != scene_hash {
            return Err(DemoProblem::SceneHash {
                scene: h.scene.clone(),
                found: h.scene_hash,
                expected: scene_hash,
            });
        }
        Ok(())
    }

    /// The file's bytes. Fails on an empty set or an unclosed last episode, which a reader would
    /// refuse.
    pub fn encode(&self) -> Result<Vec<u8>, DemoProblem> {
        self.check_closed()?;
        let h = &self.header;
        let name = h.scene.as_bytes();
        let name_len = u16::try_from(name.len()).map_err(|_| DemoProblem::SceneName)?;
        let step_bytes = 4 * (h.obs_dim + h.act_dim + 1) + 1;
        let mut out = Vec::with_capacity(64 + name.len() + self.len() * step_bytes);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(h.obs_dim as u32).to_le_bytes());
        out.extend_from_slice(&(h.act_dim as u32).to_le_bytes());
        out.extend_from_slice(&h.scene_hash.to_le_bytes());
        out.extend_from_slice(&name_len.to_le_bytes());
        out.extend_from_slice(name);
        out.extend_from_slice(&self.episodes().to_le_bytes());
        out.extend_from_slice(&(self.len() as u64).to_le_bytes());
        for i in 0..self.len() {
            for v in self.observation(i).iter().chain(self.action(i)) {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&self.rewards[i].to_le_bytes());
            let flags =
                u8::from(self.terminated[i]) * FLAG_TERMINATED + u8::from(self.truncated[i]) * FLAG_TRUNCATED;
            out.push(flags);
        }
        let crc = crc32fast::hash(&out);
        out.extend_from_slice(&crc.to_le_bytes());
        Ok(out)
    }

    /// Parses a file's bytes, checking everything before returning.
    pub fn decode(bytes: &[u8]) -> Result<Self, DemoProblem> {
        let mut r = Reader { bytes, pos: 0 };
        if r.take(MAGIC.len())? != MAGIC {
            return Err(DemoProblem::BadMagic);
        }
        let version = r.u32()?;
        if version != FORMAT_VERSION {
            return Err(DemoProblem::UnsupportedVersion { found: version, supported: FORMAT_VERSION });
        }
        let obs_dim = dim(r.u32()?, "observation")?;
        let act_dim = dim(r.u32()?, "action")?;
        let scene_hash = r.u64()?;
        let name_len = usize::from(r.u16()?);
        let scene = std::str::from_utf8(r.take(name_len)?).map_err(|_| DemoProblem::SceneName)?.to_owned();
        let episodes = r.u64()?;
        let steps = r.u64()?;
        let step_bytes = 4 * (obs_dim as u64 + act_dim as u64 + 1) + 1;
        let needed =
            steps.checked_mul(step_bytes).and_then(|b| b.checked_add(r.pos as u64 + 4)).unwrap_or(u64::MAX);
        let found = bytes.len() as u64;
        if found < needed {
            return Err(DemoProblem::Truncated { needed, found });
        }
        if found > needed {
            return Err(DemoProblem::TrailingBytes { extra: found - needed });
        }
        let body_end = bytes.len() - 4;
        let stored = u32::from_le_bytes(bytes[body_end..].try_into().expect("4 bytes"));
        let computed = crc32fast::hash(&bytes[..body_end]);
        // Under the fuzzer the checksum is not enforced, so that it reaches the step decoder.
        if stored != computed && !cfg!(fuzzing) {
            return Err(DemoProblem::Checksum { stored, computed });
        }
        // The length check above bounds `steps` by the real file size, so these allocations are
        // backed by bytes that exist.
        let n = steps as usize;
        let header = DemoHeader { obs_dim, act_dim, scene, scene_hash };
        let mut demos = Demonstrations {
            header,
            observations: Vec::with_capacity(n * obs_dim),
            actions: Vec::with_capacity(n * act_dim),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
        };
        for step in 0..steps {
            for _ in 0..obs_dim {
                demos.observations.push(r.f32()?);
            }
            for _ in 0..act_dim {
                demos.actions.push(r.f32()?);
            }
            demos.rewards.push(r.f32()?);
            let flags = r.u8()?;
            if flags & !(FLAG_TERMINATED | FLAG_TRUNCATED) != 0 {
                return Err(DemoProblem::Flags { step, flags });
            }
            demos.terminated.push(flags & FLAG_TERMINATED != 0);
            demos.truncated.push(flags & FLAG_TRUNCATED != 0);
            let s = step as usize;
            let finite = demos.observation(s).iter().chain(demos.action(s)).all(|v| v.is_finite())
                && demos.rewards[s].is_finite();
            if !finite {
                return Err(DemoProblem::NonFinite { step });
            }
        }
        demos.check_closed()?;
        let closed = demos.episodes();
        if closed != episodes {
            return Err(DemoProblem::EpisodeCount { header: episodes, found: closed });
        }
        Ok(demos)
    }

    /// Writes the file crash-safely (see [`crate::atomic_file`]).
    pub fn write(&self, path: &Path) -> Result<(), DemoError> {
        let bytes = self.encode().map_err(|problem| DemoError::Invalid { path: path.to_owned(), problem })?;
        crate::atomic_file::write(path, &bytes)
            .map_err(|source| DemoError::Io { path: path.to_owned(), source })
    }

    /// Reads and checks a file.
    pub fn read(path: &Path) -> Result<Self, DemoError> {
        let bytes = std::fs::read(path).map_err(|source| DemoError::Io { path: path.to_owned(), source })?;
        Self::decode(&bytes).map_err(|problem| DemoError::Invalid { path: path.to_owned(), problem })
    }

    fn check_closed(&self) -> Result<(), DemoProblem> {
        let last = self.len().checked_sub(1).ok_or(DemoProblem::Empty)?;
        if self.terminated[last] || self.truncated[last] { Ok(()) } else { Err(DemoProblem::Unclosed) }
    }
}

fn dim(v: u32, what: &'static str) -> Result<usize, DemoProblem> {
    if (1..=MAX_DIM).contains(&v) {
        Ok(v as usize)
    } else {
        Err(DemoProblem::DimOutOfRange { what, found: v })
    }
}

/// A cursor over the file's bytes; every read is bounds-checked.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], DemoProblem> {
        let end =
            self.pos.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or(DemoProblem::Truncated {
                needed: (self.pos + n) as u64,
                found: self.bytes.len() as u64,
            })?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], DemoProblem> {
        Ok(self.take(N)?.try_into().expect("take returns N bytes"))
    }

    fn u8(&mut self) -> Result<u8, DemoProblem> {
        Ok(self.array::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, DemoProblem> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    fn u32(&mut self) -> Result<u32, DemoProblem> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64, DemoProblem> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn f32(&mut self) -> Result<f32, DemoProblem> {
        Ok(f32::from_le_bytes(self.array()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample(episodes: usize, steps_per: usize) -> Demonstrations {
        let mut d = Demonstrations::new(DemoHeader {
            obs_dim: 3,
            act_dim: 2,
            scene: "scene1".into(),
            scene_hash: 0xdead_beef,
        });
        for e in 0..episodes {
            for s in 0..steps_per {
                let x = (e * 100 + s) as f32;
                let last = s + 1 == steps_per;
                d.push(&[x, -x, 0.5], &[0.1, -0.2], -0.001, last && e % 2 == 0, last && e % 2 == 1).unwrap();
            }
        }
        d
    }

    #[test]
    fn round_trip_preserves_every_step() {
        let d = sample(3, 5);
        let back = Demonstrations::decode(&d.encode().unwrap()).unwrap();
        assert_eq!(back, d);
        assert_eq!(back.episodes(), 3);
    }

    #[test]
    fn file_round_trip_and_errors_name_the_file() {
        let dir = std::env::temp_dir().join(format!("mag-demo-test-{}", std::process::id()));
        let path = dir.join("x.demo");
        let d = sample(2, 4);
        d.write(&path).unwrap();
        assert_eq!(Demonstrations::read(&path).unwrap(), d);
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.truncate(bytes.len() - 7);
        std::fs::write(&path, &bytes).unwrap();
        let err = Demonstrations::read(&path).unwrap_err().to_string();
        assert!(err.contains("x.demo") && err.contains("truncated"), "{err}");
        let missing = Demonstrations::read(&dir.join("missing.demo")).unwrap_err().to_string();
        assert!(missing.contains("missing.demo"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn another_version_is_refused_with_both_versions_named() {
        let mut bytes = sample(1, 2).encode().unwrap();
        bytes[8..12].copy_from_slice(&7u32.to_le_bytes());
        let err = Demonstrations::decode(&bytes).unwrap_err();
        assert_eq!(err, DemoProblem::UnsupportedVersion { found: 7, supported: FORMAT_VERSION });
        assert!(err.to_string().contains('7') && err.to_string().contains('1'));
    }

    #[test]
    fn a_flipped_bit_in_a_step_is_a_checksum_error() {
        let mut bytes = sample(2, 3).encode().unwrap();
        let i = bytes.len() - 20;
        bytes[i] ^= 0x10;
        assert!(matches!(Demonstrations::decode(&bytes), Err(DemoProblem::Checksum { .. })));
    }

    #[test]
    fn mismatched_sizes_and_scene_are_refused() {
        let d = sample(1, 2);
        assert_eq!(d.check_matches(3, 2, 0xdead_beef), Ok(()));
        assert!(matches!(d.check_matches(23, 2, 0xdead_beef), Err(DemoProblem::ObsDim { .. })));
        assert!(matches!(d.check_matches(3, 1, 0xdead_beef), Err(DemoProblem::ActDim { .. })));
        let err = d.check_matches(3, 2, 1).unwrap_err().to_string();
        assert!(err.contains("scene1"), "{err}");
    }

    #[test]
    fn unclosed_or_empty_sets_are_not_written() {
        let mut d = sample(1, 2);
        d.push(&[0.0; 3], &[0.0; 2], 0.0, false, false).unwrap();
        assert_eq!(d.encode(), Err(DemoProblem::Unclosed));
        let empty = Demonstrations::new(d.header.clone());
        assert_eq!(empty.encode(), Err(DemoProblem::Empty));
    }

    #[test]
    fn non_finite_steps_are_refused_on_push() {
        let mut d = sample(1, 1);
        assert_eq!(
            d.push(&[f32::NAN, 0.0, 0.0], &[0.0; 2], 0.0, true, false),
            Err(DemoProblem::NonFinite { step: 1 })
        );
    }

    #[test]
    fn a_huge_step_count_is_a_truncation_not_an_allocation() {
        let mut bytes = sample(1, 1).encode().unwrap();
        let steps_at = 8 + 4 + 8 + 8 + 2 + "scene1".len() + 8;
        bytes[steps_at..steps_at + 8].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(Demonstrations::decode(&bytes), Err(DemoProblem::Truncated { .. })));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = Demonstrations::decode(&bytes);
        }

        #[test]
        fn every_truncation_is_an_error(cut in 0usize..200) {
            let bytes = sample(2, 3).encode().unwrap();
            let cut = cut.min(bytes.len() - 1);
            prop_assert!(Demonstrations::decode(&bytes[..cut]).is_err());
        }

        #[test]
        fn every_single_bit_flip_is_detected(byte in 0usize..10_000, bit in 0u8..8) {
            let mut bytes = sample(2, 3).encode().unwrap();
            let i = byte % bytes.len();
            bytes[i] ^= 1 << bit;
            prop_assert!(Demonstrations::decode(&bytes).is_err());
        }
    }
}
